//! `selfsense bench startup`: how long the torch-free `selfsense` takes to
//! start and to summarise a demo-sized session, and how much memory it
//! holds, against `true` and a Python MCAP summary in the same run.

use std::process::ExitCode;

use anyhow::Context as _;
use selfsense::println;
use serde::Deserialize;

use selfsense_body::stats::percentile;
use selfsense_recorder::record::{self, RecordConfig};
use selfsense_recorder::sim::{SimConfig, SimSource};

use super::{Args, baseline_python, tempfile_dir};

/// `selfsense info` on a demo session: wall time, seconds.
const INFO_GOAL_SECS: f64 = 0.050;
/// `selfsense info` on a demo session: peak resident memory, bytes.
const INFO_GOAL_BYTES: u64 = 30 * 1024 * 1024;
/// `selfsense --help`: wall time, seconds.
const HELP_GOAL_SECS: f64 = 0.020;
/// Rounds when `--rounds` is not given.
const ROUNDS: usize = 15;

/// Spawns each command line in turn, `rounds` times (the cases taking
/// turns), and reports each run's wall time and peak resident memory from
/// `os.wait4`, the kernel's own account of that one child. Python drives
/// every case alike, so its fork and exec cost is in each figure, `true`'s
/// included.
const DRIVER: &str = r#"
import json, os, subprocess, sys, time
cases = json.load(open(sys.argv[1]))
rounds = int(sys.argv[2])
runs = {name: [] for name, _ in cases}
for _ in range(rounds):
    for name, argv in cases:
        start = time.perf_counter()
        child = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        _, status, usage = os.wait4(child.pid, 0)
        wall = time.perf_counter() - start
        err = child.stderr.read().decode(errors="replace")
        code = os.waitstatus_to_exitcode(status)
        if code != 0:
            sys.exit(f"{name} exited {code}: {err.strip()}")
        runs[name].append({"wall_secs": wall, "max_rss_bytes": usage.ru_maxrss * 1024})
json.dump(runs, sys.stdout)
"#;

/// Summarises an MCAP file's summary section: what a user reaches for
/// instead of `selfsense info`.
const PYTHON_SUMMARY: &str = r"
import sys
from mcap.reader import make_reader
with open(sys.argv[1], 'rb') as f:
    summary = make_reader(f).get_summary()
    stats = summary.statistics
    print(stats.message_count, (stats.message_end_time - stats.message_start_time) / 1e9)
    for channel_id, count in stats.channel_message_counts.items():
        print(summary.channels[channel_id].topic, count)
";

#[derive(Debug, Deserialize)]
struct Run {
    wall_secs: f64,
    max_rss_bytes: u64,
}

/// The median of each figure over a case's rounds.
#[derive(Debug, Clone, Copy)]
struct Figures {
    wall_secs: f64,
    max_rss_bytes: u64,
}

fn median(runs: &[Run]) -> Figures {
    let walls: Vec<f64> = runs.iter().map(|r| r.wall_secs).collect();
    let rss: Vec<u64> = runs.iter().map(|r| r.max_rss_bytes).collect();
    Figures {
        wall_secs: percentile(&walls, 0.5).unwrap_or(f64::NAN),
        max_rss_bytes: percentile(&rss, 0.5).unwrap_or(0),
    }
}

pub(super) fn startup(args: &Args) -> anyhow::Result<ExitCode> {
    let rounds = args.rounds.unwrap_or(ROUNDS);
    let python = baseline_python(args.python.as_deref())?;
    let selfsense = super::torch_free_selfsense()?;
    let dir = tempfile_dir()?;
    // The demo's session size: 320×180 stereo at 15 fps for 20 s.
    let session = dir.join("demo-size.mcap");
    let sim = SimConfig {
        fps: 15,
        duration_secs: 20.0,
        width: 320,
        height: 180,
        start_nanos: selfsense_recorder::session::unix_nanos_now(),
        ..SimConfig::default()
    };
    let config = RecordConfig::new(session.clone(), record::sim::description(&sim));
    let _ = record::sim::record(
        SimSource::new(sim)?,
        config,
        record::sim::Pace::AsFastAsPossible,
    )
    .context("recording the demo-size session")?;
    let session_bytes = std::fs::metadata(&session)?.len();
    let script = dir.join("summary.py");
    std::fs::write(&script, PYTHON_SUMMARY)?;
    let driver = dir.join("driver.py");
    std::fs::write(&driver, DRIVER)?;

    let text = |p: &std::path::Path| p.to_string_lossy().into_owned();
    let cases: Vec<(&str, Vec<String>)> = vec![
        ("true", vec!["true".to_owned()]),
        (
            "python mcap summary",
            vec![text(&python), text(&script), text(&session)],
        ),
        (
            "selfsense --help",
            vec![text(&selfsense), "--help".to_owned()],
        ),
        (
            "selfsense info",
            vec![text(&selfsense), "info".to_owned(), text(&session)],
        ),
    ];
    let cases_file = dir.join("cases.json");
    std::fs::write(&cases_file, serde_json::to_vec(&cases)?)?;
    let out = std::process::Command::new(&python)
        .arg(&driver)
        .arg(&cases_file)
        .arg(rounds.to_string())
        .output()
        .with_context(|| format!("running {}", python.display()))?;
    anyhow::ensure!(
        out.status.success(),
        "the timing driver failed: {}",
        String::from_utf8_lossy(&out.stderr).trim()
    );
    let runs: std::collections::BTreeMap<String, Vec<Run>> =
        serde_json::from_slice(&out.stdout).context("reading the timing driver's output")?;
    let figures = |name: &str| {
        runs.get(name)
            .map(|r| median(r))
            .context("a case is missing")
    };
    let truth = figures("true")?;
    let summary = figures("python mcap summary")?;
    let help = figures("selfsense --help")?;
    let info = figures("selfsense info")?;

    println!(
        "Startup of the torch-free selfsense ({}), median of {rounds} rounds; a {:.0} MB demo-size session (320×180 stereo, 15 fps, 20 s)",
        selfsense.display(),
        session_bytes as f64 / 1e6
    );
    println!();
    println!("| case | wall ms | × true | × python summary | peak RSS MB | × python summary |");
    println!("|---|---|---|---|---|---|");
    for (name, f) in [
        ("true", truth),
        ("python mcap summary", summary),
        ("selfsense --help", help),
        ("selfsense info", info),
    ] {
        println!(
            "| {name} | {:.1} | {:.2} | {:.2} | {:.1} | {:.2} |",
            f.wall_secs * 1e3,
            f.wall_secs / truth.wall_secs,
            f.wall_secs / summary.wall_secs,
            f.max_rss_bytes as f64 / 1_048_576.0,
            f.max_rss_bytes as f64 / summary.max_rss_bytes as f64,
        );
    }
    println!();
    println!(
        "Peak RSS is the kernel's high-water mark for the child, which counts the Python launcher's pages it was forked with before exec: `true`'s figure is that floor, and the goals are checked on the figures as measured."
    );
    println!();
    let goals = [
        ("selfsense info ≤ 50 ms", info.wall_secs <= INFO_GOAL_SECS),
        (
            "selfsense info ≤ 30 MB resident",
            info.max_rss_bytes <= INFO_GOAL_BYTES,
        ),
        ("selfsense --help ≤ 20 ms", help.wall_secs <= HELP_GOAL_SECS),
    ];
    for (goal, met) in goals {
        println!("goal {goal}: {}", if met { "met" } else { "NOT met" });
    }
    Ok(ExitCode::SUCCESS)
}
