//! `selfsense infer`.

use std::process::ExitCode;

/// `selfsense infer --model runs/group1/best.safetensors --source sim`: run the network on every synchronised sample and stream frames, saliency overlays, predictions and joints to the Rerun web viewer on 127.0.0.1.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Arguments of the finished command (not built yet).
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
    rest: Vec<String>,
}

pub fn run(_args: &Args) -> anyhow::Result<ExitCode> {
    super::not_built("infer", 8)
}
