//! `selfsense weights-mi`.

use std::path::PathBuf;
use std::process::ExitCode;

use selfsense::{print, println};
use selfsense_model::checkpoint::Model;

/// `selfsense weights-mi runs/group1 runs/group2 runs/group3 runs/group4 -o mi/`:
/// the paper's comparison of the group models — mutual information (nats)
/// between their final-layer weights from 20-bin joint histograms — as a
/// table (`mi.md`, `mi.json`) and the joint histograms of every ordered pair
/// (`hist-A-B.png`, titled with the pair's MI), beside two nulls, each mean
/// ± standard deviation: untrained networks initialised from different
/// seeds, and trained weights against a random permutation of another's.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Checkpoints or run directories, in group order.
    #[arg(required = true, num_args = 2..)]
    models: Vec<PathBuf>,
    /// Output directory.
    #[arg(short, long)]
    output: PathBuf,
    /// Draws of each null: pairs of untrained networks, and permutations.
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u16).range(2..=1000))]
    null_draws: u16,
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
    let null = selfsense_model::mi::NullOptions {
        draws: usize::from(args.null_draws),
        ..selfsense_model::mi::NullOptions::default()
    };
    let report = selfsense_model::figures::write_mi(&models, &names, null, &args.output)?;
    print!("{}", report.markdown());
    println!("\nwritten to {}", args.output.display());
    Ok(ExitCode::SUCCESS)
}
