//! `selfsense eval`.

use std::process::ExitCode;

/// `selfsense eval runs/group1/best.safetensors dataset/ --group 1`: accuracy on the unseen scene and confusion matrices overall and per confounding case, as JSON, Markdown and PNG.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Arguments of the finished command (not built yet).
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
    rest: Vec<String>,
}

pub fn run(_args: &Args) -> anyhow::Result<ExitCode> {
    super::not_built("eval", 7)
}
