//! `selfsense recover`.

use std::process::ExitCode;

/// `selfsense recover broken.mcap fixed.mcap`: rebuild a valid session file from whatever a crashed recording left readable; exit code 0 when nothing was lost, 3 when something was.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Arguments of the finished command (not built yet).
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
    rest: Vec<String>,
}

pub fn run(_args: &Args) -> anyhow::Result<ExitCode> {
    super::not_built("recover", 4)
}
