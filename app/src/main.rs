//! `selfsense`: record, label, train, evaluate and review a dual-arm robot's
//! sense of self. This file sets up logging, parses the command line, runs
//! the command and maps errors to exit codes, in one place:
//!
//! | code | meaning |
//! |---|---|
//! | 0 | success |
//! | 1 | error (message on stderr says what to do) |
//! | 2 | usage error |
//! | 3 | `recover`: a file was rebuilt but something was lost |

mod commands;
mod live;
mod viewer;

use std::process::ExitCode;

use clap::Parser as _;

fn main() -> ExitCode {
    // 720p frames are allocated and freed dozens of times a second by the
    // DDS stack and the writer: keep them in the heap.
    selfsense_recorder::tuning::keep_large_blocks_in_heap();
    let cli = commands::Cli::parse();
    init_logging(cli.verbose);
    match commands::run(cli) {
        Ok(code) => code,
        Err(error) => {
            eprintln!("error: {error:#}");
            ExitCode::from(1)
        }
    }
}

fn init_logging(verbose: u8) {
    // RustDDS logs routine discovery chatter at warn and error level; keep it
    // out of the user's way unless asked for (`SELFSENSE_LOG=rustdds=warn`).
    let default = match verbose {
        0 => "warn,rustdds=off,ros2_client=error",
        1 => "info,rustdds=error,ros2_client=warn",
        2 => "debug,rustdds=warn",
        _ => "trace",
    };
    let filter = tracing_subscriber::EnvFilter::try_from_env("SELFSENSE_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .init();
}
