//! The torch-free part of the `selfsense` command line: the commands that
//! record, inspect, recover, label and build datasets, the shared argument
//! types, the Rerun viewer, and the output and logging set-up that both
//! executables use. Nothing here links libtorch: the model commands live in
//! `selfsense-torch`, which this crate's binary runs for them (see
//! [`commands::MODEL_COMMANDS`]).
//!
//! Exit codes, the same in both executables:
//!
//! | code | meaning |
//! |---|---|
//! | 0 | success |
//! | 1 | error (message on stderr says what to do) |
//! | 2 | usage error |
//! | 3 | `recover`: a file was rebuilt but something was lost |
//!
//! Output goes through [`output`]: the `print!`, `println!`, `eprint!` and
//! `eprintln!` macros exported here shadow std's (textually in this crate;
//! `use selfsense::{println, ...}` in the other), so no command panics when
//! its reader goes away (`selfsense info --json S | head -1`).

/// std's `print!`, without the panic when stdout is closed: see [`output::stdout`].
#[macro_export]
macro_rules! print {
    ($($arg:tt)*) => {
        $crate::output::stdout(format_args!($($arg)*))
    };
}

/// std's `println!`, without the panic when stdout is closed: see [`output::stdout`].
#[macro_export]
macro_rules! println {
    () => {
        $crate::output::stdout(format_args!("\n"))
    };
    ($($arg:tt)*) => {
        $crate::output::stdout(format_args!("{}\n", format_args!($($arg)*)))
    };
}

/// std's `eprint!`, without the panic when stderr is closed: see [`output::stderr`].
#[macro_export]
macro_rules! eprint {
    ($($arg:tt)*) => {
        $crate::output::stderr(format_args!($($arg)*))
    };
}

/// std's `eprintln!`, without the panic when stderr is closed: see [`output::stderr`].
#[macro_export]
macro_rules! eprintln {
    () => {
        $crate::output::stderr(format_args!("\n"))
    };
    ($($arg:tt)*) => {
        $crate::output::stderr(format_args!("{}\n", format_args!($($arg)*)))
    };
}

pub mod commands;
pub mod viewer;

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
pub mod output {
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

/// Logs to stderr at the level `-v` asks for; `SELFSENSE_LOG` overrides.
pub fn init_logging(verbose: u8) {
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

/// The exit code for a command's result, once its output is flushed: an
/// error's message (with its causes) goes to stderr and gives 1, as does
/// output that could not be written.
#[must_use]
pub fn finish(result: anyhow::Result<std::process::ExitCode>) -> std::process::ExitCode {
    let code = match result {
        Ok(code) => code,
        Err(error) => {
            eprintln!("error: {error:#}");
            std::process::ExitCode::from(1)
        }
    };
    match output::finish() {
        Ok(()) => code,
        Err(error) => {
            eprintln!("error: writing to standard output failed: {error}");
            std::process::ExitCode::from(1)
        }
    }
}
