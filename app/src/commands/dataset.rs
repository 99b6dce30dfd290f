//! `selfsense dataset`.

use std::process::ExitCode;

/// `selfsense dataset sessions/*.mcap -o dataset/`: build the paper's leave-one-scene-out groups and confounding cases from labelled sessions, with images pre-processed for training.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Arguments of the finished command (not built yet).
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
    rest: Vec<String>,
}

pub fn run(_args: &Args) -> anyhow::Result<ExitCode> {
    super::not_built("dataset", 5)
}
