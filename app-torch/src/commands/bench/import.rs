//! `selfsense bench import`: importing a recording against reading the same
//! file from start to end, in the same run, both from the disk: before each
//! measurement the input's pages are dropped from the page cache
//! (`posix_fadvise(DONTNEED)`, which needs no privileges), so neither side
//! reads from memory. The recordings come from the
//! independent writer the tests use (`tests/python/foreign_bags.py`, with
//! `rosbags`): 720p bgr8 at 15 Hz with Baxter's joint states at 100 Hz, as a
//! ROS 1 bag and as rosbag2 bags in MCAP and sqlite3.

use std::io::Read as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context as _;
use selfsense::println;
use selfsense_import::session::{ImportConfig, import};
use selfsense_recorder::session::{SessionClass, SessionDescription};

use super::{Args, baseline_python, tempfile_dir};

/// The speed an import must keep, as a share of the sequential read.
const GOAL_RATIO: f64 = 0.5;
/// Rounds when `--rounds` is not given.
const ROUNDS: usize = 3;

/// Bytes of every file under `path` (a file, or a bag directory).
fn files(path: &Path) -> anyhow::Result<Vec<PathBuf>> {
    if path.is_file() {
        return Ok(vec![path.to_path_buf()]);
    }
    let mut out: Vec<PathBuf> = std::fs::read_dir(path)
        .with_context(|| format!("listing {}", path.display()))?
        .map(|e| e.map(|e| e.path()))
        .collect::<Result<_, _>>()?;
    out.sort();
    Ok(out)
}

/// Drops the input's pages from the page cache.
fn evict(path: &Path) -> anyhow::Result<()> {
    for file in files(path)? {
        let f =
            std::fs::File::open(&file).with_context(|| format!("opening {}", file.display()))?;
        f.sync_all()
            .with_context(|| format!("syncing {}", file.display()))?;
        rustix::fs::fadvise(&f, 0, None, rustix::fs::Advice::DontNeed)
            .with_context(|| format!("dropping {} from the page cache", file.display()))?;
    }
    Ok(())
}

/// Reads every byte of `path` once, in 1 MiB reads; returns seconds and bytes.
fn sequential_read(path: &Path) -> anyhow::Result<(f64, u64)> {
    let mut buffer = vec![0_u8; 1 << 20];
    let started = Instant::now();
    let mut total = 0_u64;
    for file in files(path)? {
        let mut f =
            std::fs::File::open(&file).with_context(|| format!("opening {}", file.display()))?;
        loop {
            let n = f.read(&mut buffer)?;
            if n == 0 {
                break;
            }
            total += n as u64;
        }
    }
    std::hint::black_box(&buffer);
    Ok((started.elapsed().as_secs_f64(), total))
}

/// Copies every byte of `path` into `to` (1 MiB reads and writes, then
/// `fsync`): the least any importer that writes a session must do.
fn copy(path: &Path, to: &Path) -> anyhow::Result<f64> {
    use std::io::Write as _;
    let mut buffer = vec![0_u8; 1 << 20];
    let started = Instant::now();
    let mut out =
        std::fs::File::create_new(to).with_context(|| format!("creating {}", to.display()))?;
    for file in files(path)? {
        let mut f =
            std::fs::File::open(&file).with_context(|| format!("opening {}", file.display()))?;
        loop {
            let n = f.read(&mut buffer)?;
            if n == 0 {
                break;
            }
            out.write_all(&buffer[..n])?;
        }
    }
    out.sync_all()?;
    let secs = started.elapsed().as_secs_f64();
    drop(out);
    std::fs::remove_file(to).with_context(|| format!("removing {}", to.display()))?;
    Ok(secs)
}

pub(super) fn import_bench(args: &Args) -> anyhow::Result<ExitCode> {
    let python = baseline_python(args.python.as_deref())?;
    let checkout = Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")));
    let writer = checkout.join("tests/python/foreign_bags.py");
    anyhow::ensure!(
        writer.is_file(),
        "bench import writes its recordings with the test suite's independent writer, which is not in the checkout this binary was built from: {}",
        writer.display()
    );
    let rounds = args.rounds.unwrap_or(ROUNDS);
    let seconds = args.seconds.as_secs_f64().max(1.0);
    let dir = tempfile_dir()?;
    let mut rows = Vec::new();
    for (format, name) in [
        ("ros1", "recording.bag"),
        ("rosbag2-mcap", "recording-mcap"),
        ("rosbag2-sqlite3", "recording-db3"),
    ] {
        let input = dir.join(name);
        let status = std::process::Command::new(&python)
            .arg(&writer)
            .args(["--format", format, "--camera"])
            .arg(if format == "ros1" {
                "zed-ros1"
            } else {
                "zed-ros2"
            })
            .args(["--encoding", "bgr8", "--width", "1280", "--height", "720"])
            .arg("--seconds")
            .arg(format!("{seconds}"))
            .arg(&input)
            .status()
            .with_context(|| format!("running {}", python.display()))?;
        anyhow::ensure!(status.success(), "the fixture writer failed for {format}");
        let mut bytes = 0;
        let mut read_secs = Vec::new();
        let mut copy_secs = Vec::new();
        let mut import_secs = Vec::new();
        for round in 0..rounds {
            evict(&input)?;
            copy_secs.push(copy(&input, &dir.join(format!("copy-{round}")))?);
            evict(&input)?;
            let (secs, read) = sequential_read(&input)?;
            read_secs.push(secs);
            bytes = read;
            evict(&input)?;
            let output = dir.join(format!("{format}-{round}.mcap"));
            let mut bag = selfsense_import::open(&input)?;
            evict(&input)?;
            let config = ImportConfig::new(
                output.clone(),
                SessionDescription::new("bench", SessionClass::SelfInView),
            );
            let started = Instant::now();
            let report = import(bag.as_mut(), &config, &mut |_| {})?;
            import_secs.push(started.elapsed().as_secs_f64());
            drop(bag);
            anyhow::ensure!(report.status.samples > 0, "the import paired no samples");
            std::fs::remove_file(&output)
                .with_context(|| format!("removing {}", output.display()))?;
        }
        let read = median(&mut read_secs);
        let copied = median(&mut copy_secs);
        let imported = median(&mut import_secs);
        rows.push((format, bytes, read, copied, imported));
    }
    println!(
        "## selfsense bench import — 720p bgr8 at 15 Hz, {seconds:.0} s, median of {rounds} rounds, input read from the disk\n"
    );
    println!(
        "| input | size | sequential read | copy (read, write, fsync) | import | import vs read (goal ≥ {GOAL_RATIO:.1}×) | import vs copy |"
    );
    println!("|---|---|---|---|---|---|---|");
    let mb_s = |bytes: u64, secs: f64| bytes as f64 / 1e6 / secs;
    for (format, bytes, read, copied, imported) in rows {
        let ratio = read / imported;
        println!(
            "| {format} | {:.0} MB | {:.0} MB/s | {:.0} MB/s | {:.0} MB/s | {ratio:.2}× ({}) | {:.2}× |",
            bytes as f64 / 1e6,
            mb_s(bytes, read),
            mb_s(bytes, copied),
            mb_s(bytes, imported),
            if ratio >= GOAL_RATIO { "met" } else { "missed" },
            copied / imported
        );
    }
    println!("\n`selfsense bench import --seconds {seconds:.0}`");
    Ok(ExitCode::SUCCESS)
}

fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}
