//! `selfsense experiment`.

use std::process::ExitCode;

/// `selfsense experiment sessions/ -o report/`: the paper's whole protocol in one command: all four groups trained and evaluated, the per-case table beside the paper's figures, saliency and the mutual-information table.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Arguments of the finished command (not built yet).
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
    rest: Vec<String>,
}

pub fn run(_args: &Args) -> anyhow::Result<ExitCode> {
    super::not_built("experiment", 7)
}
