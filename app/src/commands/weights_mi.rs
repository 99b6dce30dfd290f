//! `selfsense weights-mi`.

use std::process::ExitCode;

/// `selfsense weights-mi runs/group*/best.safetensors -o mi/`: mutual information between the four group models' final-layer weights, as a 4×4 table and joint-histogram plots.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Arguments of the finished command (not built yet).
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
    rest: Vec<String>,
}

pub fn run(_args: &Args) -> anyhow::Result<ExitCode> {
    super::not_built("weights-mi", 7)
}
