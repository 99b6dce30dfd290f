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
//!
//! Output goes through [`output`]: the `print!`, `println!`, `eprint!` and
//! `eprintln!` below shadow std's in every module of the crate, so no
//! command panics when its reader goes away (`selfsense info --json S |
//! head -1`).

/// std's `print!`, without the panic when stdout is closed: see [`output::stdout`].
macro_rules! print {
    ($($arg:tt)*) => {
        $crate::output::stdout(format_args!($($arg)*))
    };
}

/// std's `println!`, without the panic when stdout is closed: see [`output::stdout`].
macro_rules! println {
    () => {
        $crate::output::stdout(format_args!("\n"))
    };
    ($($arg:tt)*) => {
        $crate::output::stdout(format_args!("{}\n", format_args!($($arg)*)))
    };
}

/// std's `eprint!`, without the panic when stderr is closed: see [`output::stderr`].
macro_rules! eprint {
    ($($arg:tt)*) => {
        $crate::output::stderr(format_args!($($arg)*))
    };
}

/// std's `eprintln!`, without the panic when stderr is closed: see [`output::stderr`].
macro_rules! eprintln {
    () => {
        $crate::output::stderr(format_args!("\n"))
    };
    ($($arg:tt)*) => {
        $crate::output::stderr(format_args!("{}\n", format_args!($($arg)*)))
    };
}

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
    let code = match commands::run(cli) {
        Ok(code) => code,
        Err(error) => {
            eprintln!("error: {error:#}");
            ExitCode::from(1)
        }
    };
    match output::finish() {
        Ok(()) => code,
        Err(error) => {
            eprintln!("error: writing to standard output failed: {error}");
            ExitCode::from(1)
        }
    }
}

/// Standard output and error that never panic.
///
/// A reader that closes the pipe early (`| head -1`) has all it wants: the
/// rest of the output is dropped, and the command carries on to its end and
/// its usual exit code, so the files it writes are finished (`infer` writes
/// `--predictions` after printing its summary, `record` finishes its file
/// before). Rust ignores SIGPIPE so that a write to a closed socket is an
/// error instead of death; restoring the default would let a browser that
/// goes away kill `infer`'s web viewer, so stdout is handled here instead.
/// Any other write error (a full disk under `> file`) is kept and reported
/// once, at exit, with exit code 1.
mod output {
    use std::io::Write as _;
    use std::sync::Mutex;
    use std::sync::atomic::{AtomicBool, Ordering};

    /// Set once stdout failed: nothing more is written to it.
    static STDOUT_CLOSED: AtomicBool = AtomicBool::new(false);
    /// Its failure when it was not a closed pipe, for [`finish`].
    static STDOUT_ERROR: Mutex<Option<std::io::Error>> = Mutex::new(None);

    /// Writes to stdout; on failure stops writing to it (see the module).
    pub fn stdout(args: std::fmt::Arguments<'_>) {
        if STDOUT_CLOSED.load(Ordering::Relaxed) {
            return;
        }
        if let Err(error) = std::io::stdout().lock().write_fmt(args) {
            failed(error);
        }
    }

    /// Writes to stderr; a failure is ignored, as there is nowhere left to
    /// say so.
    pub fn stderr(args: std::fmt::Arguments<'_>) {
        let _nowhere_to_report = std::io::stderr().lock().write_fmt(args);
    }

    fn failed(error: std::io::Error) {
        STDOUT_CLOSED.store(true, Ordering::Relaxed);
        if error.kind() != std::io::ErrorKind::BrokenPipe {
            STDOUT_ERROR
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .get_or_insert(error);
        }
    }

    /// Flushes stdout; the first write error other than a closed pipe.
    pub fn finish() -> std::io::Result<()> {
        if !STDOUT_CLOSED.load(Ordering::Relaxed)
            && let Err(error) = std::io::stdout().lock().flush()
        {
            failed(error);
        }
        STDOUT_ERROR
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .take()
            .map_or(Ok(()), Err)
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
