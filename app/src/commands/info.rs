//! `selfsense info`.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use selfsense_recorder::session::SessionOverview;

use super::shown;

/// `selfsense info session.mcap --json`: channels with types, counts, rates,
/// duration, size, compression, synchronised samples with their skew
/// p50/p99/max, the recorder's drop counts and the session description.
///
/// A damaged or unfinished file is read up to the damage and said to be so,
/// first, with the `selfsense recover` command that rebuilds it. Text from
/// the file is printed with its control characters escaped.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The session file.
    file: PathBuf,
    /// Print JSON on stdout instead of text.
    #[arg(long)]
    json: bool,
}

/// Runs `selfsense info`.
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
    let shown_path = path.display().to_string();
    let shown_path = shown(&shown_path);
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
                "finished, {}, {} chunks, {checksums}",
                shown(&compression),
                layout.chunks
            )
        }
        None => "NOT FINISHED".to_owned(),
    };
    let _ = writeln!(
        out,
        "file:      {shown_path} ({:.1} MB, {state})",
        megabytes(o.file_bytes)
    );
    let recover = format!("selfsense recover {shown_path} -o {}", recovered_name(path));
    match &o.damaged {
        Some(why) => {
            let _ = writeln!(
                out,
                "DAMAGED:   reading stopped before the end of the file: the figures below cover only what comes before the damage"
            );
            let _ = writeln!(out, "           why: {}", shown(why));
            let _ = writeln!(
                out,
                "           to repair: `{recover}` copies everything readable into a new, finished file"
            );
        }
        None if o.layout.is_none() => {
            let _ = writeln!(
                out,
                "NOT FINISHED: the recorder did not close the file (killed or cut short), so it has no summary or statistics"
            );
            let _ = writeln!(
                out,
                "           to repair: `{recover}` rebuilds it as a finished file"
            );
        }
        None => {}
    }
    match &o.description {
        Some(d) => {
            let _ = writeln!(
                out,
                "session:   {} · scene {} · class {} · robot {} · camera {}",
                shown(&d.session_id),
                shown(&d.scene),
                d.class,
                shown(&d.robot),
                shown(&d.camera_model)
            );
            if !d.note.is_empty() {
                let _ = writeln!(out, "note:      {}", shown(&d.note));
            }
            for (k, v) in &d.meta {
                let _ = writeln!(out, "meta:      {}={}", shown(k), shown(v));
            }
            let _ = writeln!(out, "written by {}", shown(&d.tool_version));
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
    let channels: Vec<_> = o
        .channels
        .iter()
        .map(|c| (shown(&c.topic), shown(&c.schema_name), c))
        .collect();
    let width = channels
        .iter()
        .map(|(topic, _, _)| topic.chars().count())
        .max()
        .unwrap_or(5)
        .max(5);
    let _ = writeln!(out, "channels:");
    let _ = writeln!(
        out,
        "  {:width$}  {:34} {:>8} {:>9} {:>10}",
        "topic", "type", "count", "rate Hz", "MB"
    );
    for (topic, schema, c) in &channels {
        let _ = writeln!(
            out,
            "  {topic:width$}  {schema:34} {:>8} {:>9.1} {:>10.2}",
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
                        "  {}: {} received, {} dropped, {} malformed, {} lost upstream",
                        shown(topic),
                        c.received,
                        c.dropped,
                        c.malformed,
                        c.lost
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

/// A name for `recover`'s output beside `path`: `NAME-recovered.mcap`.
fn recovered_name(path: &std::path::Path) -> String {
    let stem = path
        .file_stem()
        .map_or_else(|| "session".into(), |s| s.to_string_lossy());
    let name = format!("{stem}-recovered.mcap");
    let beside = path.with_file_name(name).display().to_string();
    shown(&beside).into_owned()
}
