//! `selfsense experiment`.

use std::path::PathBuf;
use std::process::ExitCode;

use selfsense_model::config::TrainConfig;
use selfsense_model::experiment::{Observer, Protocol, run_protocol};
use selfsense_model::train::{RunOptions, TrainReport};

use super::train::{TrainArgs, train_with_progress};
use selfsense::{eprintln, print, println};

/// `selfsense experiment dataset/ -o exp/ --epochs 3`: the paper's whole
/// protocol — for each of the four leave-one-scene-out groups train, then
/// evaluate on the unseen scene — with the per-group and per-case table
/// beside the paper's figures, saliency for a few test samples, and the
/// final-layer mutual information, as `exp/report.md` with its figures.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// A dataset built by `selfsense dataset` (four scenes).
    dataset: PathBuf,
    /// Output directory: `groupN/` runs, `saliency/`, `mi/`, `report.md`.
    #[arg(short, long)]
    output: PathBuf,
    /// Saliency figures per group.
    #[arg(long, default_value_t = 2)]
    saliency: usize,
    /// Also evaluate each group after re-estimating its batch-norm
    /// statistics from the unseen scene's other footage, labels unread
    /// (test-time adaptation, as `eval --adapt-bn`; beyond the paper). The
    /// report gives both figures.
    #[arg(long)]
    adapt_bn: bool,
    #[command(flatten)]
    train: TrainArgs,
}

/// Trains with a progress bar on stderr and says each result there.
pub struct Terminal;

impl Observer for Terminal {
    fn train(
        &mut self,
        dataset: &std::path::Path,
        run_dir: &std::path::Path,
        config: &TrainConfig,
        options: &RunOptions,
        label: &str,
    ) -> selfsense_model::Result<TrainReport> {
        train_with_progress(dataset, run_dir, config, options, label)
    }

    fn say(&mut self, line: &str) {
        eprintln!("{line}");
    }
}

/// Runs `selfsense experiment`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let protocol = Protocol {
        dataset: &args.dataset,
        output: &args.output,
        saliency: args.saliency,
        adapt_bn: args.adapt_bn,
        config: args.train.config(1)?,
        options: args.train.options(false),
    };
    let (md, _) = run_protocol(&protocol, &mut Terminal)?;
    print!("{md}");
    println!("\nreport: {}", args.output.join("report.md").display());
    Ok(ExitCode::SUCCESS)
}
