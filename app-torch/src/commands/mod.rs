//! One file per model command; [`run`] dispatches, and hands the torch-free
//! commands to the `selfsense` library.

pub mod bench;
pub mod demo;
pub mod eval;
pub mod experiment;
pub mod infer;
pub mod review;
pub mod saliency;
pub mod train;
pub mod weights_mi;

use std::process::ExitCode;

use clap::{CommandFactory as _, Subcommand};

/// The whole command line: `selfsense`'s top level with every command.
pub type Cli = selfsense::commands::Cli<Command>;

#[derive(Debug, Subcommand)]
#[allow(
    clippy::large_enum_variant,
    reason = "parsed once per process, and a boxed variant would only move the flags to the heap"
)]
pub enum Command {
    #[command(flatten)]
    TorchFree(selfsense::commands::Command),
    Train(train::Args),
    Eval(eval::Args),
    Saliency(saliency::Args),
    WeightsMi(weights_mi::Args),
    Experiment(experiment::Args),
    Infer(selfsense::commands::args::Checked<infer::Args>),
    Review(selfsense::commands::args::Checked<review::Args>),
    Demo(demo::Args),
    Bench(bench::Args),
}

/// The command line, each model command's one-line help taken from
/// [`selfsense::commands::MODEL_COMMANDS`] so both executables list the same.
pub fn command() -> clap::Command {
    selfsense::commands::MODEL_COMMANDS.iter().fold(
        Cli::command().long_version(long_version()),
        |cli, &(name, about)| cli.mut_subcommand(name, |c| c.about(about)),
    )
}

/// Runs the parsed command line.
pub fn run(command: Command) -> anyhow::Result<ExitCode> {
    match command {
        Command::TorchFree(command) => selfsense::commands::run(command),
        Command::Train(args) => train::run(&args),
        Command::Eval(args) => eval::run(&args),
        Command::Saliency(args) => saliency::run(&args),
        Command::WeightsMi(args) => weights_mi::run(&args),
        Command::Experiment(args) => experiment::run(&args),
        Command::Infer(args) => infer::run(&args),
        Command::Review(args) => review::run(&args),
        Command::Demo(args) => demo::run(&args),
        Command::Bench(args) => bench::run(&args),
    }
}

fn long_version() -> String {
    format!(
        "{}\n{}",
        env!("CARGO_PKG_VERSION"),
        selfsense_model::runtime_summary()
    )
}
