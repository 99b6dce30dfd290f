//! `selfsense recover`.

use std::path::PathBuf;
use std::process::ExitCode;

use selfsense_recorder::session::recover;

/// `selfsense recover broken.mcap fixed.mcap`: rebuild a valid session file
/// from whatever a crashed recording left readable; exit code 0 when nothing
/// was lost, 3 when something was.
///
/// The output is read back before success is claimed. The input is never
/// modified.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The damaged (or unfinished) session file.
    broken: PathBuf,
    /// Where to write the rebuilt file (must not exist).
    out: PathBuf,
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let report = recover(&args.broken, &args.out)?;
    println!(
        "recovered {} messages on {} channels and {} metadata records into {} (verified)",
        report.messages,
        report.channels,
        report.metadata,
        args.out.display()
    );
    if report.input_was_complete {
        println!("the input was complete: nothing was lost");
    } else if !report.lost_data {
        println!(
            "the input had no footer (the recorder was stopped abruptly) but ended on a whole chunk: everything it held was recovered"
        );
    }
    if report.lost_data {
        println!(
            "some of the input could not be read and is lost: {}",
            report.stopped_at.as_deref().unwrap_or("unreadable records")
        );
        return Ok(ExitCode::from(3));
    }
    Ok(ExitCode::SUCCESS)
}
