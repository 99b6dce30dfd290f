//! `selfsense weights-mi`.

use std::path::PathBuf;
use std::process::ExitCode;

use selfsense::{print, println};
use selfsense_model::checkpoint::Model;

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
    let (md, _) = selfsense_model::figures::mi_table(&models, &names, &args.output)?;
    print!("{md}");
    println!("\nwritten to {}", args.output.display());
    Ok(ExitCode::SUCCESS)
}
