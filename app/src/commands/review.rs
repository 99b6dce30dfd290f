//! `selfsense review`.

use std::process::ExitCode;

/// `selfsense review session.mcap --model runs/group1/best.safetensors`: the recording, its labels and the model's predictions as one recording in the Rerun viewer, with the disagreements listed by time.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Arguments of the finished command (not built yet).
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
    rest: Vec<String>,
}

pub fn run(_args: &Args) -> anyhow::Result<ExitCode> {
    super::not_built("review", 8)
}
