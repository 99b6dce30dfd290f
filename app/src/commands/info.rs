//! `selfsense info`.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use selfsense_recorder::session::SessionOverview;

/// `selfsense info session.mcap --json`: channels with types, counts, rates,
/// duration, size, compression, synchronised samples with their skew
/// p50/p99/max, the recorder's drop counts and the session description.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The session file.
    file: PathBuf,
    /// Print JSON on stdout instead of text.
    #[arg(long)]
    json: bool,
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let overview = SessionOverview::scan(&args.file)?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&overview).context("serialising the overview")?
        );
    } else {
        print!("{}", render(&args.file, &overview));
    }
    Ok(ExitCode::SUCCESS)
}

fn megabytes(bytes: u64) -> f64 {
    bytes as f64 / 1e6
}

fn millis(nanos: u64) -> f64 {
    nanos as f64 / 1e6
}

fn render(path: &std::path::Path, o: &SessionOverview) -> String {
    let mut out = String::new();
    let state = match &o.layout {
        Some(layout) => {
            let compression = if layout.compressions.is_empty() {
                "no chunks".to_owned()
            } else {
                layout
                    .compressions
                    .iter()
                    .map(|c| if c.is_empty() { "none" } else { c.as_str() })
                    .collect::<Vec<_>>()
                    .join("+")
            };
            let mut checksums = match layout.checksummed_chunks {
                n if n == layout.chunks => "with checksums".to_owned(),
                0 => "no chunk checksums".to_owned(),
                n => format!("{n} with checksums"),
            };
            if layout.data_section_crc {
                checksums.push_str(", data section checksummed");
            }
            format!(
                "finished, {compression}, {} chunks, {checksums}",
                layout.chunks
            )
        }
        None => "NOT FINISHED (no summary: run `selfsense recover`)".to_owned(),
    };
    let _ = writeln!(
        out,
        "file:      {} ({:.1} MB, {state})",
        path.display(),
        megabytes(o.file_bytes)
    );
    match &o.description {
        Some(d) => {
            let _ = writeln!(
                out,
                "session:   {} · scene {} · class {} · robot {} · camera {}",
                d.session_id, d.scene, d.class, d.robot, d.camera_model
            );
            if !d.note.is_empty() {
                let _ = writeln!(out, "note:      {}", d.note);
            }
            for (k, v) in &d.meta {
                let _ = writeln!(out, "meta:      {k}={v}");
            }
            let _ = writeln!(out, "written by {}", d.tool_version);
        }
        None => {
            let _ = writeln!(
                out,
                "session:   no selfsense description (not recorded by selfsense)"
            );
        }
    }
    let _ = writeln!(
        out,
        "duration:  {:.2} s, {} messages",
        o.duration_secs, o.message_count
    );
    let width = o
        .channels
        .iter()
        .map(|c| c.topic.len())
        .max()
        .unwrap_or(5)
        .max(5);
    let _ = writeln!(out, "channels:");
    let _ = writeln!(
        out,
        "  {:width$}  {:34} {:>8} {:>9} {:>10}",
        "topic", "type", "count", "rate Hz", "MB"
    );
    for c in &o.channels {
        let _ = writeln!(
            out,
            "  {:width$}  {:34} {:>8} {:>9.1} {:>10.2}",
            c.topic,
            c.schema_name,
            c.count,
            c.rate_hz,
            megabytes(c.payload_bytes)
        );
    }
    match &o.skew {
        Some(s) => {
            let _ = writeln!(
                out,
                "samples:   {} synchronised; skew p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
                o.sample_count,
                millis(s.p50_nanos),
                millis(s.p99_nanos),
                millis(s.max_nanos)
            );
        }
        None => {
            let _ = writeln!(out, "samples:   none synchronised");
        }
    }
    match &o.statistics {
        Some(stats) => {
            let _ = writeln!(
                out,
                "recorder:  {} dropped, {} malformed, {} published but never received",
                stats.total_dropped(),
                stats.total_malformed(),
                stats.total_lost()
            );
            for (topic, c) in &stats.topics {
                if c.dropped > 0 || c.malformed > 0 || c.lost > 0 {
                    let _ = writeln!(
                        out,
                        "  {topic}: {} received, {} dropped, {} malformed, {} lost upstream",
                        c.received, c.dropped, c.malformed, c.lost
                    );
                }
            }
        }
        None => {
            let _ = writeln!(
                out,
                "recorder:  no statistics stored (file not closed by the recorder)"
            );
        }
    }
    out
}
