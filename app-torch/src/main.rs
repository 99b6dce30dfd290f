//! `selfsense-torch`, the model part of the command line: `train`, `eval`,
//! `saliency`, `weights-mi`, `experiment`, `infer`, `review`, `demo` and
//! `bench`, linked with libtorch. `selfsense` runs it for those commands
//! with the same arguments; it runs the torch-free commands too, so either
//! executable takes any command line. Output goes through the `selfsense`
//! library's non-panicking macros, imported in every module.

mod commands;
mod engine;
mod live;

use std::process::ExitCode;

use clap::FromArgMatches as _;

fn main() -> ExitCode {
    // 720p frames are allocated and freed dozens of times a second by the
    // DDS stack and the writer: keep them in the heap.
    selfsense_recorder::tuning::keep_large_blocks_in_heap();
    let matches = commands::command().get_matches();
    let cli = match commands::Cli::from_arg_matches(&matches) {
        Ok(cli) => cli,
        Err(error) => selfsense::commands::exit_with_usage(error, commands::command(), &matches),
    };
    selfsense::init_logging(cli.verbose);
    selfsense::finish(commands::run(cli.command))
}
