//! `selfsense train`.

use std::process::ExitCode;

/// `selfsense train dataset/ --group 1 -o runs/group1`: train the paper's vision + proprioception network on one leave-one-scene-out group (CUDA when present), keeping the best checkpoint by validation accuracy.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Arguments of the finished command (not built yet).
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
    rest: Vec<String>,
}

pub fn run(_args: &Args) -> anyhow::Result<ExitCode> {
    super::not_built("train", 7)
}
