//! `selfsense label`.

use std::process::ExitCode;

/// `selfsense label session.mcap --auto`: label every synchronised sample as self or environment from the robot's kinematics (headless), or open the keyboard-first review window without `--auto`; labels go to a sidecar, never into the recording.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Arguments of the finished command (not built yet).
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
    rest: Vec<String>,
}

pub fn run(_args: &Args) -> anyhow::Result<ExitCode> {
    super::not_built("label", 5)
}
