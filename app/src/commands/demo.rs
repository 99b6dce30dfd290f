//! `selfsense demo`.

use std::process::ExitCode;

/// `selfsense demo`: the whole product on the simulated robot: record all four scenes, label, build the dataset, train, evaluate, and serve live inference in the Rerun web viewer; `--headless --out DIR` writes everything to DIR instead.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Arguments of the finished command (not built yet).
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
    rest: Vec<String>,
}

pub fn run(_args: &Args) -> anyhow::Result<ExitCode> {
    super::not_built("demo", 9)
}
