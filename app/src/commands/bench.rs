//! `selfsense bench`.

use std::process::ExitCode;

/// `selfsense bench sim`: measure a stage against a baseline taken in the same run (sim, record, dataset, model, infer) and print the ratios that BENCHMARKS.md reports.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Arguments of the finished command (not built yet).
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
    rest: Vec<String>,
}

pub fn run(_args: &Args) -> anyhow::Result<ExitCode> {
    super::not_built("bench", 3)
}
