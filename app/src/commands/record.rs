//! `selfsense record`.

use std::process::ExitCode;

/// `selfsense record -o session.mcap --scene in_lab --class self`: record the ZED images, camera info and Baxter joint states from ROS 2 (or `--source sim`) into a rosbag2-compatible MCAP file, pairing each image with its nearest joint state.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Arguments of the finished command (not built yet).
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
    rest: Vec<String>,
}

pub fn run(_args: &Args) -> anyhow::Result<ExitCode> {
    super::not_built("record", 4)
}
