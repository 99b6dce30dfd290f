//! `selfsense weights-mi`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use selfsense::{print, println};
use selfsense_model::checkpoint::Model;
use selfsense_model::mi::{BINS, final_layer_weights, mutual_information};

/// `selfsense weights-mi runs/group1 runs/group2 runs/group3 runs/group4 -o mi/`:
/// the paper's comparison of the group models — mutual information (nats)
/// between their final-layer weights from 20-bin joint histograms — as a
/// table (`mi.md`, `mi.json`) and the joint histograms (`hist-A-B.png`,
/// dark blue empty to dark red fullest).
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Checkpoints or run directories, in group order.
    #[arg(required = true, num_args = 2..)]
    models: Vec<PathBuf>,
    /// Output directory.
    #[arg(short, long)]
    output: PathBuf,
}

/// The table of mutual information between every pair of `models`
/// (labelled `names`), with histograms written into `dir`; returns Markdown.
pub fn mi_table(
    models: &[Model],
    names: &[String],
    dir: &Path,
) -> anyhow::Result<(String, Vec<Vec<f64>>)> {
    std::fs::create_dir_all(dir)?;
    let weights: Vec<Vec<f32>> = models
        .iter()
        .map(final_layer_weights)
        .collect::<Result<_, _>>()?;
    let n = models.len();
    let mut table = vec![vec![0.0; n]; n];
    for a in 0..n {
        for b in 0..n {
            let (mi, hist) = mutual_information(&weights[a], &weights[b], BINS)?;
            table[a][b] = mi;
            if a < b {
                selfsense_model::plot::histogram(
                    &hist,
                    BINS,
                    &dir.join(format!("hist-{}-{}.png", a + 1, b + 1)),
                )?;
            }
        }
    }
    let mut md = String::from("| MI (nats) |");
    for name in names {
        let _ = write!(md, " {name} |");
    }
    md.push_str("\n|---|");
    md.push_str(&"---|".repeat(n));
    md.push('\n');
    for (a, row) in table.iter().enumerate() {
        let _ = write!(md, "| {} |", names[a]);
        for v in row {
            let _ = write!(md, " {v:.3} |");
        }
        md.push('\n');
    }
    std::fs::write(dir.join("mi.md"), &md)?;
    std::fs::write(dir.join("mi.json"), serde_json::to_vec_pretty(&table)?)?;
    Ok((md, table))
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let models: Vec<Model> = args
        .models
        .iter()
        .map(|p| Model::load(p, selfsense_model::Device::Cpu))
        .collect::<Result<_, _>>()?;
    let names: Vec<String> = models
        .iter()
        .map(|m| format!("group {}", m.info.train.group))
        .collect();
    let (md, _) = mi_table(&models, &names, &args.output)?;
    print!("{md}");
    println!("\nwritten to {}", args.output.display());
    Ok(ExitCode::SUCCESS)
}
