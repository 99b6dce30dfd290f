//! `selfsense recover`.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use selfsense_recorder::session::recover;

/// `selfsense recover broken.mcap -o fixed.mcap`: rebuild a valid session
/// file from whatever a crashed recording left readable; exit code 0 when
/// nothing was lost, 3 when something was.
///
/// The output is read back before success is claimed. The input is never
/// modified.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The damaged (or unfinished) session file.
    broken: PathBuf,
    /// Where to write the rebuilt file (must not exist).
    #[arg(short, long, value_name = "FIXED", required_unless_present = "fixed")]
    output: Option<PathBuf>,
    /// The older spelling of `-o FIXED`, kept for scripts.
    #[arg(value_name = "FIXED", hide = true, conflicts_with = "output")]
    fixed: Option<PathBuf>,
}

/// Runs `selfsense recover`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    // clap requires one of them.
    let output = args
        .output
        .as_deref()
        .or(args.fixed.as_deref())
        .context("give the file to write: selfsense recover BROKEN -o FIXED")?;
    let report = recover(&args.broken, output)?;
    println!(
        "recovered {} messages on {} channels and {} metadata records into {} (verified)",
        report.messages,
        report.channels,
        report.metadata,
        output.display()
    );
    if report.input_was_complete && !report.lost_data() {
        println!("the input was complete: nothing was lost");
    } else if !report.lost_data() {
        println!(
            "the input had no footer (the recorder was stopped abruptly) but ended on a whole chunk: everything it held was recovered"
        );
    }
    if !report.lost_data() {
        return Ok(ExitCode::SUCCESS);
    }
    if report.skipped_chunks > 0 {
        println!(
            "{} damaged chunks were left out ({} messages by the file's own indexes, {} bytes in all)",
            report.skipped_chunks, report.lost_messages, report.lost_bytes
        );
    } else if report.lost_messages > 0 || report.lost_bytes > 0 {
        println!(
            "{} messages and {} bytes could not be used",
            report.lost_messages, report.lost_bytes
        );
    }
    if report.torn_end {
        println!(
            "the input ends inside a chunk; {} whole messages written before the cut were kept (no CRC covers them)",
            report.salvaged_messages
        );
    }
    for problem in &report.problems {
        // They can quote the file (names, damaged bytes).
        println!("  {}", super::shown(problem));
    }
    Ok(ExitCode::from(3))
}
