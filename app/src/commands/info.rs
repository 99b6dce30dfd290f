//! `selfsense info`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context as _;
use selfsense_recorder::session::SessionOverview;

use super::shown;

/// `selfsense info session.mcap --json`: channels with types, counts, rates,
/// start and end times (UTC), duration, size, compression, synchronised
/// samples with their skew p50/p99/max, the recorder's drop counts and the
/// session description.
///
/// Takes several files at once, and rosbag2 bag directories: each `.mcap`
/// in one, in the order its `metadata.yaml` lists them (sorted by name
/// without one). A ROS 1 bag or a rosbag2 sqlite3 bag is not MCAP:
/// `selfsense import` reads those and makes a session of them. A file that
/// cannot be shown is said so on stderr and the rest are still shown; the
/// exit code is the worst of them. With `--json`, one file prints one
/// object; several (or a directory) print an array of them, each with its
/// `file`, and `error` in place of the figures for a file that could not be
/// read.
///
/// A damaged or unfinished file is read up to the damage and said to be so,
/// first, with the `selfsense recover` command that rebuilds it. Text from
/// the file is printed with its control characters escaped.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Session files, rosbag2 `.mcap` files or rosbag2 bag directories.
    #[arg(required = true, value_name = "FILE")]
    files: Vec<PathBuf>,
    /// Print JSON on stdout instead of text.
    #[arg(long)]
    json: bool,
}

/// One file to show, or why an input gave none.
enum Input {
    /// A file to scan.
    File(PathBuf),
    /// An input (a bag directory) that could not be listed.
    Failed(PathBuf, anyhow::Error),
}

/// Runs `selfsense info`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let inputs: Vec<Input> = args.files.iter().flat_map(|p| expand(p)).collect();
    let single = args.files.len() == 1 && !args.files[0].is_dir();
    if single && let [Input::File(path)] = inputs.as_slice() {
        // One file: its overview, or its error, as always.
        let overview = SessionOverview::scan(path)?;
        if args.json {
            println!(
                "{}",
                serde_json::to_string_pretty(&overview).context("serialising the overview")?
            );
        } else {
            print!("{}", render(path, &overview));
        }
        return Ok(ExitCode::SUCCESS);
    }
    let mut failed = false;
    let mut objects = Vec::new();
    for (n, input) in inputs.iter().enumerate() {
        let (path, result) = match input {
            Input::File(path) => (
                path,
                SessionOverview::scan(path).map_err(anyhow::Error::from),
            ),
            Input::Failed(path, error) => (path, Err(anyhow::anyhow!("{error:#}"))),
        };
        match result {
            Ok(overview) => {
                if args.json {
                    let mut object =
                        serde_json::to_value(&overview).context("serialising the overview")?;
                    if let serde_json::Value::Object(fields) = &mut object {
                        fields.insert("file".to_owned(), path.display().to_string().into());
                    }
                    objects.push(object);
                } else {
                    if n > 0 {
                        println!();
                    }
                    print!("{}", render(path, &overview));
                }
            }
            Err(error) => {
                failed = true;
                eprintln!("error: {error:#}");
                if args.json {
                    objects.push(serde_json::json!({
                        "file": path.display().to_string(),
                        "error": format!("{error:#}"),
                    }));
                }
            }
        }
    }
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&objects).context("serialising the overviews")?
        );
    }
    Ok(if failed {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// The files an input names: itself, or a bag directory's `.mcap` files
/// (`.db3` files too, which [`SessionOverview::scan`] then refuses with
/// what reads them).
fn expand(path: &Path) -> Vec<Input> {
    if !path.is_dir() {
        return vec![Input::File(path.to_owned())];
    }
    match bag_files(path) {
        Ok(files) => files.into_iter().map(Input::File).collect(),
        Err(error) => vec![Input::Failed(path.to_owned(), error)],
    }
}

/// A rosbag2 directory's storage files: those its `metadata.yaml` lists in
/// `relative_file_paths`, in that order; without one, its `.mcap` and `.db3`
/// files sorted by name.
fn bag_files(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let metadata = dir.join("metadata.yaml");
    if metadata.is_file() {
        let text = std::fs::read_to_string(&metadata)
            .with_context(|| format!("reading the bag's metadata {}", metadata.display()))?;
        let listed = relative_file_paths(&text);
        if !listed.is_empty() {
            return listed
                .iter()
                .map(|name| {
                    // Plain names only: the bag never points outside itself.
                    let plain = Path::new(name)
                        .components()
                        .all(|c| matches!(c, std::path::Component::Normal(_)));
                    anyhow::ensure!(
                        plain,
                        "metadata.yaml lists the storage file `{name}`, which is not a plain name inside the bag directory; fix relative_file_paths or run `ros2 bag reindex`: {}",
                        metadata.display()
                    );
                    let beside = dir.join(name);
                    // Older rosbag2 versions list `BAG/BAG_0.db3`, relative
                    // to the directory above the bag.
                    Ok(match Path::new(name).file_name() {
                        Some(file) if !beside.exists() => dir.join(file),
                        _ => beside,
                    })
                })
                .collect();
        }
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("listing the bag directory {}", dir.display()))?
        .filter_map(Result::ok)
        .map(|entry| entry.path())
        .filter(|p| {
            p.is_file()
                && p.extension().is_some_and(|e| {
                    e.eq_ignore_ascii_case("mcap") || e.eq_ignore_ascii_case("db3")
                })
        })
        .collect();
    files.sort();
    anyhow::ensure!(
        !files.is_empty(),
        "the directory holds no `.mcap` or `.db3` files and no metadata.yaml naming any; give a session file or a rosbag2 bag directory: {}",
        dir.display()
    );
    Ok(files)
}

/// The entries of `relative_file_paths` in rosbag2's `metadata.yaml`: a
/// block sequence (`- name` lines under the key) or a flow one (`[a, b]`).
/// Only this key is read, so the rest of the YAML needs no parser.
fn relative_file_paths(yaml: &str) -> Vec<String> {
    fn unquoted(value: &str) -> String {
        let value = value.trim();
        value
            .strip_prefix('\'')
            .and_then(|v| v.strip_suffix('\''))
            .or_else(|| value.strip_prefix('"').and_then(|v| v.strip_suffix('"')))
            .unwrap_or(value)
            .to_owned()
    }
    let mut lines = yaml.lines();
    let Some(key_line) = lines.find(|l| l.trim_start().starts_with("relative_file_paths:")) else {
        return Vec::new();
    };
    let indent = key_line.len() - key_line.trim_start().len();
    let inline = key_line.trim_start()["relative_file_paths:".len()..].trim();
    if let Some(flow) = inline.strip_prefix('[').and_then(|v| v.strip_suffix(']')) {
        return flow
            .split(',')
            .map(unquoted)
            .filter(|v| !v.is_empty())
            .collect();
    }
    let mut names = Vec::new();
    for line in lines {
        let trimmed = line.trim_start();
        if trimmed.is_empty() {
            continue;
        }
        let this_indent = line.len() - trimmed.len();
        match trimmed.strip_prefix("- ") {
            // A block sequence may sit at its key's indentation or deeper.
            Some(item) if this_indent >= indent => names.push(unquoted(item)),
            _ => break,
        }
    }
    names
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
                "{}",
                if o.description.is_some() {
                    "NOT FINISHED: the recorder did not close the file (killed or cut short), so it has no summary or statistics"
                } else {
                    "NOT FINISHED: the file has no summary (its writer was stopped before closing it)"
                }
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
                "session:   not recorded by selfsense (no selfsense.session metadata); `{}` makes a session of it",
                import_command(&shown_path)
            );
        }
    }
    let _ = writeln!(
        out,
        "duration:  {:.2} s, {} messages",
        o.duration_secs, o.message_count
    );
    if let (Some(start), Some(end), Some(start_nanos), Some(end_nanos)) = (
        &o.start_time,
        &o.end_time,
        o.start_time_nanos,
        o.end_time_nanos,
    ) {
        let _ = writeln!(out, "start:     {start} ({})", unix_seconds(start_nanos));
        let _ = writeln!(out, "end:       {end} ({})", unix_seconds(end_nanos));
    }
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
        // One message, or all at one time, have no rate.
        let rate = c
            .rate()
            .map_or_else(|| "\u{2013}".to_owned(), |r| format!("{r:.1}"));
        let marked = if c.has_definition == Some(false) {
            format!("{schema} *")
        } else {
            schema.to_string()
        };
        let _ = writeln!(
            out,
            "  {topic:width$}  {marked:34} {:>8} {rate:>9} {:>10.2}",
            c.count,
            megabytes(c.payload_bytes)
        );
    }
    if channels
        .iter()
        .any(|(_, _, c)| c.has_definition == Some(false))
    {
        let _ = writeln!(
            out,
            "  * no message definition stored: recorded from DDS, whose discovery names a type but does not describe it; a reader that decodes it needs the definition from its own type store"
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
        None if o.description.is_none() => {
            let _ = writeln!(
                out,
                "recorder:  no selfsense statistics (not recorded by selfsense)"
            );
        }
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

/// The `selfsense import` command line that makes a session of `shown_path`.
fn import_command(shown_path: &str) -> String {
    format!("selfsense import {shown_path} --scene SCENE --class CLASS")
}

/// Nanoseconds since the Unix epoch as seconds with nine decimals.
fn unix_seconds(nanos: u64) -> String {
    format!("{}.{:09}", nanos / 1_000_000_000, nanos % 1_000_000_000)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relative_file_paths_are_read_from_block_and_flow_sequences() {
        let block = "rosbag2_bagfile_information:\n  relative_file_paths:\n  - b_0.mcap\n  - 'a_1.mcap'\n  starting_time:\n    nanoseconds_since_epoch: 1\n";
        assert_eq!(relative_file_paths(block), ["b_0.mcap", "a_1.mcap"]);
        let deeper = "x:\n  relative_file_paths:\n    - \"only.mcap\"\n\n  version: 9\n";
        assert_eq!(relative_file_paths(deeper), ["only.mcap"]);
        let flow = "x:\n  relative_file_paths: [one.db3, 'two.db3']\n";
        assert_eq!(relative_file_paths(flow), ["one.db3", "two.db3"]);
        assert!(relative_file_paths("x:\n  relative_file_paths: []\n").is_empty());
        assert!(relative_file_paths("x: 1\n").is_empty());
    }
}
