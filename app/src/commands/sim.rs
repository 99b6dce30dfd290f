//! `selfsense sim`.

use std::process::ExitCode;

/// `selfsense sim --scene front_towel --class self --fps 30 --duration 60`: publish the simulated Baxter + ZED over ROS 2 (loopback) on the standard topics; `--snapshot DIR` writes PNG frames of every scene instead.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Arguments of the finished command (not built yet).
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
    rest: Vec<String>,
}

pub fn run(_args: &Args) -> anyhow::Result<ExitCode> {
    super::not_built("sim", 3)
}
