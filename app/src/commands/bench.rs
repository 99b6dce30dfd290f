//! `selfsense bench`.

use std::hint::black_box;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use selfsense_recorder::ros2msg::EncodedImage;
use selfsense_recorder::session::SessionClass;
use selfsense_recorder::sim::{SceneKind, SimConfig, SimSource};

/// `selfsense bench sim`: measure a stage against a baseline taken in the
/// same run (sim, record, dataset, model, infer) and print the ratios that
/// BENCHMARKS.md reports.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// What to measure.
    #[arg(value_enum)]
    target: Target,
    /// Seconds to spend on each measurement.
    #[arg(long, default_value = "5", value_parser = super::args::parse_seconds)]
    seconds: Duration,
    /// A built dataset, for `bench dataset`: measure reads only. Without it,
    /// `bench dataset` records `--samples` simulator samples over the four
    /// scenes, labels them, times the build, then measures reads.
    #[arg(long)]
    dataset: Option<std::path::PathBuf>,
    /// Samples to record for `bench dataset` (spread over 4 scenes × self/environment).
    #[arg(long, default_value_t = 30_000)]
    samples: u64,
    /// Frame size of those recordings (the build reads every frame once).
    #[arg(long, default_value = "320x180")]
    resolution: super::args::Resolution,
    /// Side of the dataset's images (`bench dataset`) or of the network's
    /// input (`bench model`).
    #[arg(long, default_value_t = 224)]
    size: u32,
    /// libtorch CPU thread counts to measure (`bench model`).
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    threads: Vec<usize>,
    /// libtorch threads of the saliency thread (`bench infer`).
    #[arg(long, default_value_t = 1)]
    saliency_threads: usize,
    /// The Python with torch for `bench model`'s PyTorch baseline [default:
    /// `SELFSENSE_PYTHON`, else the `.venv` of the checkout this binary was
    /// built from].
    #[arg(long, value_name = "PYTHON")]
    python: Option<std::path::PathBuf>,
    /// Rounds of `bench model` (default 3) and of `bench record`'s writer
    /// comparison (default 27), each measuring both sides (taking turns at
    /// going first); the figure is the median of the rounds' ratios. More
    /// rounds narrow it on a machine whose disk or CPU drifts.
    #[arg(long)]
    rounds: Option<usize>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Target {
    /// The simulator's renderer at 1280×720, one core.
    Sim,
    /// The writer against a raw write, and `selfsense sim` → `selfsense record` over DDS (issue 4).
    Record,
    /// Building and reading a dataset (issue 5).
    Dataset,
    /// Training and inference against `PyTorch` (issue 7).
    Model,
    /// Live inference latency (issue 8).
    Infer,
    /// The review window: opening a long session, stepping through 720p
    /// frames (issue 6).
    Label,
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(args.rounds != Some(0), "--rounds must be positive");
    match args.target {
        Target::Sim => sim(args.seconds),
        Target::Record => record(args.seconds, args.rounds.unwrap_or(WRITE_ROUNDS)),
        Target::Dataset => match &args.dataset {
            Some(dir) => dataset_reads(dir, args.seconds),
            None => dataset_build(args),
        },
        Target::Model => model(args),
        Target::Infer => infer(args),
        Target::Label => label(args),
    }
}

/// Runs `step` repeatedly for about `budget`; returns calls per second.
fn rate(budget: Duration, mut step: impl FnMut(u64)) -> f64 {
    step(0); // warm-up
    let start = Instant::now();
    let mut n = 0;
    while start.elapsed() < budget {
        n += 1;
        step(n);
    }
    n as f64 / start.elapsed().as_secs_f64()
}

fn sim(budget: Duration) -> anyhow::Result<ExitCode> {
    const GOAL_FPS: f64 = 60.0;
    let (width, height) = (1280u32, 720u32);
    // Baseline: the least any renderer must do per frame — fill a 720p
    // BGRA buffer and copy it once (what publishing or writing costs).
    let frame_bytes = (width * height * 4) as usize;
    let mut source_buf = vec![0u8; frame_bytes];
    let baseline = rate(budget, |n| {
        source_buf.fill(n as u8);
        let copy = source_buf.clone();
        black_box(copy);
    });
    let mut rows = Vec::new();
    for (label, stereo) in [("left eye", false), ("stereo pair", true)] {
        let mut source = SimSource::new(SimConfig {
            scene: SceneKind::FrontComputers,
            class: SessionClass::SelfInView,
            seed: 7,
            fps: 60,
            duration_secs: 60.0,
            width,
            height,
            stereo,
            ..SimConfig::default()
        })?;
        // Frames across moves and goals, so arm coverage varies as in a session.
        let fps = rate(budget, |n| {
            let frame = source.frame_at((n % 3000) as f64 / 50.0);
            black_box(frame);
        });
        rows.push((label, fps));
    }
    println!("## selfsense bench sim — 1280×720 bgra8, one core\n");
    println!("| measurement | frames/s | vs 60 fps goal | vs fill+copy baseline |");
    println!("|---|---|---|---|");
    println!("| baseline: fill + copy one 720p frame | {baseline:.0} | — | 1.00× |");
    for (label, fps) in rows {
        println!(
            "| simulator, {label} (render, exposure, noise, ground truth) | {fps:.1} | {:.2}× | {:.3}× |",
            fps / GOAL_FPS,
            fps / baseline
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// Rounds of the writer-throughput comparison unless `--rounds` says: the
/// machine's disk throughput drifts by a fifth within minutes, so each
/// round's writer is compared with that round's raw writes, and the ratios'
/// median reported. On the 2-vCPU reference machine the medians of 9-round
/// runs spread over 0.87–0.99× (BENCHMARKS.md, session 14); 27 rounds
/// (about 11 minutes and 150 GB written there) narrow that to a few points.
const WRITE_ROUNDS: usize = 27;

/// Writer throughput against a raw sequential write of the same bytes, then
/// the simulator over DDS (loopback) into the recorder: losses and skew.
fn record(seconds: Duration, rounds: usize) -> anyhow::Result<ExitCode> {
    use std::io::Write;
    use std::sync::Arc;

    use selfsense_recorder::record::{Incoming, Payload, RecordConfig, Recording};
    use selfsense_recorder::session::{
        Checksums, DEFAULT_WINDOW_BYTES, SessionDescription, StreamingFile,
    };
    use selfsense_recorder::topics;

    let dir = tempfile_dir()?;
    let description = SessionDescription::new("front_computers", SessionClass::SelfInView);

    // 1. Writer throughput: 720p frames offered as fast as the writer takes
    // them, against a raw sequential write of as many bytes to the same
    // directory (written plainly, and a window behind as the session writer
    // streams), all timed until the bytes are on the disk (fsync), so the
    // page cache does not decide. `rounds` rounds, rotating which
    // goes first; the median of each round's ratio.
    let mut sim = SimSource::new(SimConfig {
        width: 1280,
        height: 720,
        stereo: false,
        ..SimConfig::default()
    })?;
    let frames: Vec<_> = (0..8).map(|i| sim.frame_at(f64::from(i) * 0.7)).collect();
    let frame_count = 300usize;
    // Each round gets its own copies of the frames, made before the clock
    // starts, as a recorder gets a fresh buffer for every message it
    // receives: both sides read the same amount of memory that is not in
    // the cache. The writer's copies are what the recorder's DDS readers
    // hand it, each message in its received CDR form.
    let fresh_image = |i: usize| {
        let mut image = frames[i % frames.len()].left.clone();
        image.header.stamp =
            selfsense_recorder::ros2msg::Time::from_nanos(1_000_000_000 + i as u64 * 16_666_667);
        image
    };
    let fresh_images = || -> Vec<selfsense_recorder::ros2msg::Image> {
        (0..frame_count).map(fresh_image).collect()
    };
    let writer_run = |checksums: Checksums| -> anyhow::Result<(u64, f64, u64)> {
        let path = dir.join("writer.mcap");
        // Each image is encoded and its decoded copy freed at once, so the
        // heap holds what the raw side's holds: freeing all decoded copies
        // after encoding would leave twice the memory for the writer's last
        // free to hand back to the system (glibc trims the heap's top then),
        // which measured 0.14–0.18 s of the writer's 0.8 s against the raw
        // side's 0.06–0.10 s (`strace -f -T`, 2026-12-13).
        let images: Vec<EncodedImage> = (0..frame_count)
            .map(|i| EncodedImage::from_image(&fresh_image(i)))
            .collect();
        let mut config = RecordConfig::new(path.clone(), description.clone());
        config.writer.checksums = checksums;
        let started = Instant::now();
        let recording = Recording::start(config)?;
        let feeder = recording.feeder();
        let left: Arc<str> = Arc::from(topics::LEFT_IMAGE);
        for (i, image) in images.into_iter().enumerate() {
            feeder.offer_waiting(Incoming {
                topic: Arc::clone(&left),
                receive_nanos: 1_000_000_000 + i as u64 * 16_666_667,
                payload: Payload::EncodedImage(image),
            });
        }
        drop(feeder);
        let summary = recording.finish()?;
        std::fs::File::open(&path)?.sync_all()?;
        let secs = started.elapsed().as_secs_f64();
        let bytes = std::fs::metadata(&path)?.len();
        std::fs::remove_file(&path)?;
        let written = summary
            .status
            .topics
            .get(topics::LEFT_IMAGE)
            .map_or(0, |t| t.written);
        Ok((bytes, secs, written))
    };
    let raw_run = |bytes: u64, streamed: bool| -> anyhow::Result<f64> {
        // The frames' pixel buffers, as a recorder that did nothing but
        // write what it receives would, until as many bytes as the writer's
        // file holds are written: plainly, one system call per buffer
        // straight to the file, or through the session writer's file
        // (pushed to the disk and dropped from the page cache a window
        // behind).
        let raw_path = dir.join("raw.bin");
        let images = fresh_images();
        // The writer's file holds a little more than the pixels (CDR and
        // MCAP framing, the summary): written from one more buffer.
        let pixels: usize = images.iter().map(|image| image.data.len()).sum();
        let tail = vec![0u8; (bytes as usize).saturating_sub(pixels)];
        let started = Instant::now();
        {
            let file = std::fs::File::create(&raw_path)?;
            let mut out: Box<dyn Write> = if streamed {
                Box::new(StreamingFile::new(file, DEFAULT_WINDOW_BYTES))
            } else {
                Box::new(file)
            };
            let mut left_to_write = bytes as usize;
            // Each buffer is freed once written, as the writer frees every
            // message it has written.
            for image in images {
                let n = left_to_write.min(image.data.len());
                out.write_all(&image.data[..n])?;
                left_to_write -= n;
            }
            out.write_all(&tail[..left_to_write.min(tail.len())])?;
            out.flush()?;
            drop(out);
            std::fs::File::open(&raw_path)?.sync_all()?;
        }
        let secs = started.elapsed().as_secs_f64();
        std::fs::remove_file(&raw_path)?;
        Ok(secs)
    };
    // Per round: the recorder's writer with each `record --checksums`
    // (the default first), and the two raw writes.
    let writers: [(Checksums, &str); 3] = [
        (Checksums::Chunks, "the default, `--checksums chunks`"),
        (Checksums::All, "`--checksums all`"),
        (Checksums::None, "`--checksums none`"),
    ];
    let mut writer_rates = vec![Vec::new(); writers.len()];
    let mut ratios = vec![Vec::new(); writers.len()];
    let (mut plain_rates, mut streamed_rates) = (Vec::new(), Vec::new());
    let mut bytes = 0;
    let mut written = 0;
    let turns = writers.len() + 2;
    for round in 0..rounds {
        // Rotate which goes first, so none always follows another's flush.
        let mut this_round = vec![None; writers.len()];
        let mut raw = (None, None);
        for turn in 0..turns {
            match (round + turn) % turns {
                w if w < writers.len() => {
                    let (b, secs, n) = writer_run(writers[w].0)?;
                    if w == 0 {
                        (bytes, written) = (b, n);
                    }
                    this_round[w] = Some(b as f64 / secs / 1e6);
                }
                // The raw writes take their size from the default writer's
                // file: a round that starts with them skips them.
                _ if bytes == 0 => {}
                w if w == writers.len() => {
                    raw.0 = Some(bytes as f64 / raw_run(bytes, false)? / 1e6);
                }
                _ => raw.1 = Some(bytes as f64 / raw_run(bytes, true)? / 1e6),
            }
        }
        for (w, rate) in this_round.iter().enumerate() {
            writer_rates[w].extend(*rate);
        }
        plain_rates.extend(raw.0);
        streamed_rates.extend(raw.1);
        if let (Some(plain), Some(streamed)) = raw {
            for (w, rate) in this_round.iter().enumerate() {
                ratios[w].push(rate.expect("every writer ran") / plain.max(streamed));
            }
        }
    }
    let median = |rates: &[f64]| super::infer::percentile(rates, 0.5);
    let range = |ratios: &[f64]| {
        (
            super::infer::percentile(ratios, 0.0),
            super::infer::percentile(ratios, 1.0),
        )
    };
    let plain_mb_s = median(&plain_rates);
    let streamed_mb_s = median(&streamed_rates);
    // Against the faster way of writing the raw bytes: round by round (the
    // figure), and the medians' ratio (shown beside it).
    let raw_mb_s = plain_mb_s.max(streamed_mb_s);

    println!("## selfsense bench record\n");
    println!("| measurement | value | baseline (same run) | ratio |");
    println!("|---|---|---|---|");
    for (w, (_, name)) in writers.iter().enumerate() {
        let writer_mb_s = median(&writer_rates[w]);
        let (low, high) = range(&ratios[w]);
        let what = if w == 0 {
            format!(
                "writer throughput ({name}), {written} × 1280×720 bgra8 ({:.0} MB), to disk (fsync), median of {}",
                bytes as f64 / 1e6,
                writer_rates[w].len()
            )
        } else {
            format!(
                "… the same writer with {name}, median of {}",
                writer_rates[w].len()
            )
        };
        let baseline = if w == 0 {
            format!(
                "raw sequential write of as many bytes (the frames' buffers) to disk, the faster of one `write` per buffer ({plain_mb_s:.0} MB/s, median of {}) and through the writer's file, pushed to disk a window behind ({streamed_mb_s:.0} MB/s, median of {})",
                plain_rates.len(),
                streamed_rates.len()
            )
        } else {
            "the same raw writes".to_owned()
        };
        println!(
            "| {what} | {writer_mb_s:.0} MB/s | {baseline} | {:.2}× (median of {} rounds' ratios, {low:.2}–{high:.2}; the medians' ratio {:.2}×) |",
            median(&ratios[w]),
            ratios[w].len(),
            writer_mb_s / raw_mb_s
        );
    }

    // 2. End to end over DDS: `selfsense sim` publishing and `selfsense
    // record` recording, two processes as on a robot (the camera driver and
    // the recorder), once with the recorder's default subscription and once
    // best-effort with a deep history (the publisher is reliable both times).
    let exe = std::env::current_exe()?;
    for (label, flags) in [
        ("reliable, depth 10 (default)", &[][..]),
        (
            "best-effort, depth 100",
            &["--best-effort", "--qos-depth", "100"][..],
        ),
    ] {
        let run = dds_record_processes(&exe, &dir, seconds, flags)?;
        println!(
            "| DDS loopback, `selfsense sim` → `selfsense record` {label}, 60 fps 720p + 100 Hz joints for {:.0} s: frames lost | {} of {} | 0 | — |",
            seconds.as_secs_f64(),
            run.lost_frames,
            run.frames
        );
        println!(
            "| … joint states lost | {} of {} | 0 | — |",
            run.lost_joints, run.joints
        );
        println!(
            "| … lost as the recorder counted them (DDS sequence gaps) | {} | the two lines above: {} | — |",
            run.counted_lost,
            run.lost_frames + run.lost_joints
        );
        println!(
            "| … UDP datagrams the kernel dropped (receive buffers full) | {} | 0 | — |",
            run.rcvbuf_errors
                .map_or_else(|| "unknown".to_owned(), |n| n.to_string())
        );
        println!(
            "| … messages dropped by the recorder's queue | {} | 0 | — |",
            run.dropped
        );
        println!(
            "| … simulator events published late by more than a frame | {} | 0 | — |",
            run.late
        );
        println!(
            "| … sync skew p50 / p99 against true capture times | {:.2} / {:.2} ms | reference tolerance 100 ms | p99 {:.3}× |",
            run.skew.p50_nanos as f64 / 1e6,
            run.skew.p99_nanos as f64 / 1e6,
            run.skew.p99_nanos as f64 / 1e8
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// What one end-to-end DDS run measured.
struct DdsRun {
    frames: u64,
    lost_frames: u64,
    joints: u64,
    lost_joints: u64,
    counted_lost: u64,
    rcvbuf_errors: Option<u64>,
    dropped: u64,
    late: u64,
    skew: selfsense_recorder::session::SkewOverview,
}

/// The kernel's count of UDP datagrams dropped for full receive buffers
/// (`RcvbufErrors` in `/proc/net/snmp`; this network namespace).
fn udp_rcvbuf_errors() -> Option<u64> {
    let snmp = std::fs::read_to_string("/proc/net/snmp").ok()?;
    let mut udp = snmp.lines().filter(|l| l.starts_with("Udp:"));
    let names: Vec<&str> = udp.next()?.split_whitespace().collect();
    let values: Vec<&str> = udp.next()?.split_whitespace().collect();
    let at = names.iter().position(|n| *n == "RcvbufErrors")?;
    values.get(at)?.parse().ok()
}

/// What `selfsense sim` says it published: its last line,
/// `published F frames, J joint states, G gripper states (L late)`.
fn parse_published(stdout: &str) -> Option<(u64, u64, u64, u64)> {
    let line = stdout.lines().rev().find(|l| l.starts_with("published "))?;
    let numbers: Vec<u64> = line
        .split(|c: char| !c.is_ascii_digit())
        .filter_map(|w| w.parse().ok())
        .collect();
    match numbers[..] {
        [frames, joints, grippers, late] => Some((frames, joints, grippers, late)),
        _ => None,
    }
}

/// `selfsense record FLAGS` started, then `selfsense sim` publishing the
/// left eye at 1280×720, 60 fps, and joint states at 100 Hz for `seconds`;
/// the recorder is stopped with SIGINT 2 s after the simulator ends and its
/// file is read back.
fn dds_record_processes(
    exe: &std::path::Path,
    dir: &std::path::Path,
    seconds: Duration,
    recorder_flags: &[&str],
) -> anyhow::Result<DdsRun> {
    use std::process::{Command, Stdio};

    use selfsense_recorder::session::SessionOverview;
    use selfsense_recorder::topics;

    let out = dir.join("dds.mcap");
    let recorder = Command::new(exe)
        .args(["record", "--quiet", "--scene", "front_computers", "-o"])
        .arg(&out)
        .args(recorder_flags)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()?;
    std::thread::sleep(Duration::from_secs(2)); // its participant is up
    let rcvbuf_before = udp_rcvbuf_errors();
    let sim = Command::new(exe)
        .args([
            "sim",
            "--mono",
            "--fps",
            "60",
            "--resolution",
            "1280x720",
            // Nothing published before the recorder has matched the
            // simulator's writers: what is missing afterwards was lost.
            "--wait-for-subscribers",
            "20",
            "--duration",
        ])
        .arg(seconds.as_secs_f64().to_string())
        .stderr(Stdio::null())
        .output()?;
    std::thread::sleep(Duration::from_secs(2)); // let the last messages land
    let rcvbuf_after = udp_rcvbuf_errors();
    rustix::process::kill_process(
        rustix::process::Pid::from_child(&recorder),
        rustix::process::Signal::INT,
    )?;
    let recorded = recorder.wait_with_output()?;
    anyhow::ensure!(
        sim.status.success() && recorded.status.success(),
        "the simulator ({}) or the recorder ({}: {}) failed",
        sim.status,
        recorded.status,
        String::from_utf8_lossy(&recorded.stderr).trim()
    );
    let (frames, joint_states, gripper_states, late) =
        parse_published(&String::from_utf8_lossy(&sim.stdout))
            .ok_or_else(|| anyhow::anyhow!("`selfsense sim` did not say what it published"))?;
    let overview = SessionOverview::scan(&out)?;
    std::fs::remove_file(&out)?;
    let got = |topic: &str| {
        overview
            .channels
            .iter()
            .find(|c| c.topic == topic)
            .map_or(0, |c| c.count)
    };
    let statistics = overview.statistics.unwrap_or_default();
    let joints = joint_states + gripper_states;
    Ok(DdsRun {
        frames,
        lost_frames: frames.saturating_sub(got(topics::LEFT_IMAGE)),
        joints,
        lost_joints: joints.saturating_sub(got(topics::JOINT_STATES)),
        counted_lost: statistics.topics.values().map(|c| c.lost).sum(),
        rcvbuf_errors: rcvbuf_before
            .zip(rcvbuf_after)
            .map(|(b, a)| a.saturating_sub(b)),
        dropped: statistics.total_dropped(),
        late,
        skew: overview.skew.unwrap_or_default(),
    })
}

/// A bench's scratch directory, removed when the bench ends, also on an
/// error (a failed 60 s recording leaves gigabytes behind otherwise).
struct BenchDir(std::path::PathBuf);

impl std::ops::Deref for BenchDir {
    type Target = std::path::Path;

    fn deref(&self) -> &std::path::Path {
        &self.0
    }
}

impl AsRef<std::path::Path> for BenchDir {
    fn as_ref(&self) -> &std::path::Path {
        &self.0
    }
}

impl Drop for BenchDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A new directory under the system's temp dir, made by this call: `mkdir`
/// of a name no one could have prepared (it fails on anything already
/// there, a planted directory or link included), readable by this user only.
fn tempfile_dir() -> anyhow::Result<BenchDir> {
    use std::os::unix::fs::DirBuilderExt as _;
    let base = std::env::temp_dir();
    let pid = std::process::id();
    for attempt in 0u32..64 {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.subsec_nanos());
        let dir = base.join(format!("selfsense-bench-{pid}-{nanos:08x}-{attempt}"));
        match std::fs::DirBuilder::new().mode(0o700).create(&dir) {
            Ok(()) => return Ok(BenchDir(dir)),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
            Err(e) => {
                return Err(anyhow::Error::new(e).context(format!(
                    "creating a directory for the bench in {}",
                    base.display()
                )));
            }
        }
    }
    anyhow::bail!(
        "could not create a fresh directory for the bench in {} (every name tried exists); set TMPDIR to another directory",
        base.display()
    )
}

/// The Python that runs `bench model`'s PyTorch baseline: `--python` (or
/// `SELFSENSE_PYTHON`), else the `.venv` of the checkout this binary was
/// built from, never one found from the current directory.
fn baseline_python(flag: Option<&std::path::Path>) -> anyhow::Result<std::path::PathBuf> {
    let given = flag.map(std::path::Path::to_path_buf).or_else(|| {
        std::env::var_os("SELFSENSE_PYTHON")
            .filter(|v| !v.is_empty())
            .map(std::path::PathBuf::from)
    });
    if let Some(python) = given {
        anyhow::ensure!(
            python.is_file(),
            "no Python at the path --python (or SELFSENSE_PYTHON) gives; give the Python with torch that the PyTorch baseline runs on: {}",
            python.display()
        );
        return Ok(python);
    }
    let checkout = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap_or_else(|| std::path::Path::new(env!("CARGO_MANIFEST_DIR")));
    let python = checkout.join(".venv/bin/python");
    anyhow::ensure!(
        python.is_file(),
        "the PyTorch baseline needs a Python with torch, and the checkout this binary was built from has none; give --python PATH or set SELFSENSE_PYTHON (`source scripts/env.sh` sets it): {}",
        python.display()
    );
    Ok(python)
}

/// Records `args.samples` simulator samples (eight sessions: four scenes,
/// self and environment), labels them, and times the dataset build against a
/// sequential read of the same recordings in the same run; then the reads.
fn dataset_build(args: &Args) -> anyhow::Result<ExitCode> {
    use std::io::Read as _;

    use selfsense_labeler::dataset::{DatasetConfig, build};

    const FPS: u64 = 30;
    let dir = tempfile_dir()?;
    let exe = std::env::current_exe()?;
    let per_session = args.samples.div_ceil(8).max(1);
    let mut sessions = Vec::new();
    let started = Instant::now();
    for scene in SceneKind::ALL {
        for class in ["self", "environment"] {
            let path = dir.join(format!("{}_{class}.mcap", scene.name()));
            let run = |what: &str, cmd: &mut std::process::Command| -> anyhow::Result<()> {
                let status = cmd.status()?;
                anyhow::ensure!(
                    status.success(),
                    "{what} {} failed ({status})",
                    path.display()
                );
                Ok(())
            };
            run(
                "recording",
                sim_record(&exe)
                    .args(["--scene", scene.name(), "--class", class])
                    .arg(format!("--fps={FPS}"))
                    .arg(format!(
                        "--duration={}",
                        per_session as f64 / FPS as f64 + 1.0
                    ))
                    .arg(format!("--max-samples={per_session}"))
                    .arg(format!(
                        "--resolution={}x{}",
                        args.resolution.width, args.resolution.height
                    ))
                    .arg("-o")
                    .arg(&path)
                    .stdout(std::process::Stdio::null()),
            )?;
            run(
                "labelling",
                std::process::Command::new(&exe)
                    .args(["label", "--auto"])
                    .arg(&path)
                    .stdout(std::process::Stdio::null()),
            )?;
            sessions.push(path);
        }
    }
    eprintln!(
        "recorded and labelled {} sessions in {:.0} s",
        sessions.len(),
        started.elapsed().as_secs_f64()
    );
    // Baseline: every recording read once, sequentially, in 1 MiB blocks.
    let mut buf = vec![0u8; 1 << 20];
    let mut bytes = 0u64;
    let started = Instant::now();
    for path in &sessions {
        let mut file = std::fs::File::open(path)?;
        loop {
            let n = file.read(&mut buf)?;
            if n == 0 {
                break;
            }
            bytes += n as u64;
        }
    }
    let read_secs = started.elapsed().as_secs_f64();
    let out = dir.join("dataset");
    let started = Instant::now();
    let manifest = build(
        &sessions,
        &out,
        &DatasetConfig {
            size: args.size,
            case5: true,
            ..DatasetConfig::default()
        },
    )?;
    let build_secs = started.elapsed().as_secs_f64();
    let samples = manifest.samples.len();
    // Second baseline: writing the dataset's bytes sequentially (and syncing,
    // as the build does) to the same disk.
    let out_bytes: u64 = ["images.u8", "proprio.f32", "manifest.json"]
        .iter()
        .map(|f| std::fs::metadata(out.join(f)).map_or(0, |m| m.len()))
        .sum();
    let write_secs = {
        use std::io::Write as _;
        let path = dir.join("raw-write.bin");
        let block = vec![0x5au8; 1 << 20];
        let started = Instant::now();
        let mut file = std::fs::File::create(&path)?;
        let mut left = out_bytes;
        while left > 0 {
            let n = left.min(block.len() as u64) as usize;
            file.write_all(&block[..n])?;
            left -= n as u64;
        }
        file.sync_all()?;
        let secs = started.elapsed().as_secs_f64();
        std::fs::remove_file(&path)?;
        secs
    };
    println!(
        "## selfsense bench dataset — build: {samples} samples of {}×{} into {}² ({} items)\n",
        args.resolution.width,
        args.resolution.height,
        args.size,
        manifest.items.len()
    );
    println!("| measurement | seconds | samples/s | baseline (same run) | ratio |");
    println!("|---|---|---|---|---|");
    println!(
        "| build: read {:.1} GB of recordings, write {:.1} GB of dataset | {build_secs:.1} | {:.0} | sequential read of the recordings {read_secs:.1} s + sequential write of the dataset's bytes {write_secs:.1} s | {:.2}× the raw I/O time |",
        bytes as f64 / 1e9,
        out_bytes as f64 / 1e9,
        samples as f64 / build_secs,
        build_secs / (read_secs + write_secs)
    );
    println!();
    let code = dataset_reads(&out, args.seconds);
    std::fs::remove_dir_all(&dir)?;
    code
}

/// Records and labels one simulator session for a bench: `samples` at
/// 30 fps, `resolution`, zstd chunks when `compressed`.
fn recorded_session(
    path: &std::path::Path,
    samples: u64,
    resolution: super::args::Resolution,
    compression: &str,
) -> anyhow::Result<()> {
    let exe = std::env::current_exe()?;
    let status = sim_record(&exe)
        .args([
            "--scene",
            "in_lab",
            "--class",
            "self",
            "--fps=30",
            "--compression",
            compression,
        ])
        .arg(format!("--duration={}", samples as f64 / 30.0 + 1.0))
        .arg(format!("--max-samples={samples}"))
        .arg(format!(
            "--resolution={}x{}",
            resolution.width, resolution.height
        ))
        .arg("-o")
        .arg(path)
        .stdout(std::process::Stdio::null())
        .status()?;
    anyhow::ensure!(
        status.success(),
        "recording {} failed ({status})",
        path.display()
    );
    let status = std::process::Command::new(&exe)
        .args(["label", "--auto"])
        .arg(path)
        .stdout(std::process::Stdio::null())
        .status()?;
    anyhow::ensure!(
        status.success(),
        "labelling {} failed ({status})",
        path.display()
    );
    Ok(())
}

/// `bench label`: opening a `--samples` session in the review window (what
/// it reads before its first frame) against a sequential read of the file,
/// and stepping through 720p frames as a held arrow key does.
fn label(args: &Args) -> anyhow::Result<ExitCode> {
    use std::io::Read as _;

    use selfsense_labeler::ui::{self, frames::FrameCache};

    let dir = tempfile_dir()?;
    println!(
        "## selfsense bench label — a {}-sample session of {}×{}, then 720p frames\n",
        args.samples, args.resolution.width, args.resolution.height
    );
    println!("| measurement | result | baseline (same run) | ratio |");
    println!("|---|---|---|---|");
    for compression in ["none", "zstd"] {
        let path = dir.join(format!("long-{compression}.mcap"));
        recorded_session(&path, args.samples, args.resolution, compression)?;
        let bytes = std::fs::metadata(&path)?.len();
        // Baseline: the file read once, sequentially (page cache warm, as
        // for the opens after it).
        let mut buf = vec![0u8; 1 << 20];
        let read_secs = {
            let started = Instant::now();
            let mut file = std::fs::File::open(&path)?;
            while file.read(&mut buf)? > 0 {}
            started.elapsed().as_secs_f64()
        };
        let mut opens = Vec::new();
        let mut samples = 0;
        for _ in 0..3 {
            let (review, secs) = ui::open(&path, &ui::LabelOptions::default())?;
            samples = review.len();
            opens.push(secs);
        }
        opens.sort_by(f64::total_cmp);
        let open = opens[1];
        println!(
            "| open {samples} samples ({:.1} GB, chunks {compression}), median of 3 | {open:.2} s | sequential read of the file {read_secs:.2} s | {:.2}× |",
            bytes as f64 / 1e9,
            open / read_secs
        );
        // Files without the recorder's sample table (recovered ones) are
        // read once, image payloads passed over.
        let started = Instant::now();
        let scanned = selfsense_labeler::ui::index::SampleIndex::scan(&path)?;
        let scan = started.elapsed().as_secs_f64();
        println!(
            "| the same without the sample table (read through once) | {scan:.2} s ({} samples) | sequential read of the file {read_secs:.2} s | {:.2}× |",
            scanned.len(),
            scan / read_secs
        );
        std::fs::remove_file(&path)?;
        let _ = std::fs::remove_file(selfsense_labeler::store::sidecar_path(&path));
    }

    // Stepping: 720p frames asked for one after the other, as the window
    // does while an arrow key is held, at a display's 60 Hz and at the
    // typical 30 Hz key repeat; a stall is a frame not decoded when due.
    let hd = super::args::Resolution {
        width: 1280,
        height: 720,
    };
    let path = dir.join("hd.mcap");
    let frames = 300u64;
    recorded_session(&path, frames, hd, "zstd")?;
    let (review, _) = ui::open(&path, &ui::LabelOptions::default())?;
    let index = review.index();
    let log_times: Vec<u64> = index.samples.iter().map(|s| s.image_log_time).collect();
    let n = log_times.len();
    for rate in [60.0, 30.0] {
        let mut cache = FrameCache::start(&path, &index.image_topic, log_times.clone(), 48, || {})?;
        let period = Duration::from_secs_f64(1.0 / rate);
        let mut stalls = 0;
        let mut waits = Vec::with_capacity(n);
        let started = Instant::now();
        for i in 0..n {
            let due = started + period * i as u32;
            while Instant::now() < due {
                cache.poll();
                cache.want(i, 1);
                std::thread::sleep(Duration::from_micros(500));
            }
            let asked = Instant::now();
            cache.want(i, 1);
            cache.poll();
            if cache.get(i).is_none() {
                stalls += 1;
            }
            while cache.get(i).is_none() {
                anyhow::ensure!(
                    cache.failure(i).is_none(),
                    "frame {i}: {}",
                    cache.failure(i).unwrap_or_default()
                );
                std::thread::sleep(Duration::from_micros(200));
                cache.poll();
            }
            waits.push(asked.elapsed().as_secs_f64() * 1e3);
        }
        waits.sort_by(f64::total_cmp);
        let p99 = waits[(waits.len() * 99 / 100).min(waits.len() - 1)];
        println!(
            "| step through {n} frames of 1280×720 at {rate:.0} Hz | {stalls} frames late, p99 wait {p99:.1} ms | a frame every {:.1} ms | {:.1} % on time |",
            1e3 / rate,
            100.0 * (n - stalls) as f64 / n as f64
        );
    }
    drop(review);
    std::fs::remove_dir_all(&dir)?;
    Ok(ExitCode::SUCCESS)
}

/// Training-time reads: random batches of 64 items against a sequential
/// read of the image file, in the same run.
fn dataset_reads(dir: &std::path::Path, budget: Duration) -> anyhow::Result<ExitCode> {
    use std::io::Read as _;

    use selfsense_labeler::dataset::{DatasetReader, shuffle};
    use selfsense_recorder::sim::rng::Rng;

    let reader = DatasetReader::open(dir)?;
    let m = reader.manifest();
    anyhow::ensure!(!m.items.is_empty(), "the dataset has no items");
    let mut order: Vec<usize> = (0..m.items.len()).collect();
    let mut rng = Rng::new(1, 2);
    let mut read = 0usize;
    let started = Instant::now();
    while started.elapsed() < budget {
        shuffle(&mut order, &mut rng);
        for batch in order.chunks(64) {
            let (images, proprio, labels) = reader.batch(batch)?;
            black_box((images, proprio, labels));
            read += batch.len();
        }
    }
    let reads_per_sec = read as f64 / started.elapsed().as_secs_f64();
    // Baseline: the image file read sequentially in 1 MiB blocks, as many bytes as the batches read.
    let image_bytes = reader.image_bytes();
    let target_bytes = read * image_bytes;
    let path = dir.join("images.u8");
    let mut buf = vec![0u8; 1 << 20];
    let mut done = 0usize;
    let started = Instant::now();
    while done < target_bytes {
        let mut file = std::fs::File::open(&path)?;
        loop {
            let n = file.read(&mut buf)?;
            if n == 0 || done >= target_bytes {
                break;
            }
            done += n;
        }
    }
    let raw_per_sec = (done / image_bytes) as f64 / started.elapsed().as_secs_f64();
    println!(
        "## selfsense bench dataset — {} ({} samples, {} items, {}×{})\n",
        dir.display(),
        m.samples.len(),
        m.items.len(),
        m.size,
        m.size
    );
    println!("| measurement | samples/s | baseline (same run) | ratio |");
    println!("|---|---|---|---|");
    println!(
        "| random batches of 64 (image, proprioception, label) | {reads_per_sec:.0} | sequential read of images.u8: {raw_per_sec:.0} samples/s | {:.2}× |",
        reads_per_sec / raw_per_sec
    );
    Ok(ExitCode::SUCCESS)
}

/// A row of `bench model`: what, which figure, and whether lower is better.
type ModelRow = (
    &'static str,
    fn(&selfsense_model::bench::Figures) -> f64,
    bool,
);

/// The network against PyTorch eager (same torch, architecture, batch,
/// image size and thread count), one after the other in the same run; then
/// training fed by the data loader against compute alone.
fn model(args: &Args) -> anyhow::Result<ExitCode> {
    use selfsense_model::bench::{Figures, compute, train_from_dataset};
    use selfsense_model::config::Arch;

    const SCRIPT: &str = include_str!("../../../assets/bench/pytorch_model.py");
    let python = baseline_python(args.python.as_deref())?;
    let dir = tempfile_dir()?;
    let script = dir.join("pytorch_model.py");
    std::fs::write(&script, SCRIPT)?;
    let budget = args.seconds;
    println!(
        "## selfsense bench model — paper network, {0}×{0} images, CPU\n",
        args.size
    );
    println!("| threads | measurement | selfsense (tch) | PyTorch eager | ratio |");
    println!("|---|---|---|---|---|");
    let rounds = args.rounds.unwrap_or(3);
    let pytorch = |threads: usize| -> anyhow::Result<Figures> {
        let out = std::process::Command::new(&python)
            .arg(&script)
            .args(["--arch", "paper"])
            .arg(format!("--size={}", args.size))
            .arg(format!("--threads={threads}"))
            .arg(format!("--seconds={}", args.seconds.as_secs_f64()))
            .output()?;
        anyhow::ensure!(
            out.status.success(),
            "the PyTorch baseline failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let theirs: serde_json::Value = serde_json::from_slice(&out.stdout)?;
        let field = |k: &str| theirs[k].as_f64().unwrap_or(f64::NAN);
        Ok(Figures {
            latency_p50_ms: field("latency_p50_ms"),
            inference_samples_per_sec: field("inference_samples_per_sec"),
            train_samples_per_sec: field("train_samples_per_sec"),
        })
    };
    let mut best_train = (0usize, 0.0f64);
    for &threads in &args.threads {
        anyhow::ensure!(threads > 0, "--threads must be positive");
        selfsense_model::set_threads(threads);
        // Both sides run the same libtorch kernels, so what separates them
        // is small beside the machine's drift between windows: each round
        // measures both, taking turns at going first, and the figure is the
        // median of the rounds' ratios (the medians of each side beside it).
        let (mut ours, mut theirs) = (Vec::new(), Vec::new());
        for round in 0..rounds {
            if round % 2 == 0 {
                ours.push(compute(Arch::Paper, args.size, budget)?);
                theirs.push(pytorch(threads)?);
            } else {
                theirs.push(pytorch(threads)?);
                ours.push(compute(Arch::Paper, args.size, budget)?);
            }
        }
        let rows: [ModelRow; 3] = [
            (
                "inference latency, batch 1 (p50 ms; ratio = PyTorch / ours)",
                |f| f.latency_p50_ms,
                true,
            ),
            (
                "inference, batch 64 (samples/s)",
                |f| f.inference_samples_per_sec,
                false,
            ),
            (
                "training, batch 64, Adam (samples/s)",
                |f| f.train_samples_per_sec,
                false,
            ),
        ];
        for (what, figure, lower_is_better) in rows {
            let ratios: Vec<f64> = ours
                .iter()
                .zip(&theirs)
                .map(|(a, b)| {
                    if lower_is_better {
                        figure(b) / figure(a)
                    } else {
                        figure(a) / figure(b)
                    }
                })
                .collect();
            let median = |values: Vec<f64>| super::infer::percentile(&values, 0.5);
            let a = median(ours.iter().map(figure).collect());
            let b = median(theirs.iter().map(figure).collect());
            let (low, high) = (
                super::infer::percentile(&ratios, 0.0),
                super::infer::percentile(&ratios, 1.0),
            );
            println!(
                "| {threads} | {what} | {a:.1} | {b:.1} | {:.2}× (median of {} rounds' ratios, {low:.2}–{high:.2}) |",
                median(ratios.clone()),
                ratios.len()
            );
        }
        let train = super::infer::percentile(
            &ours
                .iter()
                .map(|f| f.train_samples_per_sec)
                .collect::<Vec<_>>(),
            0.5,
        );
        if train > best_train.1 {
            best_train = (threads, train);
        }
    }
    if let Some(dataset) = &args.dataset {
        selfsense_model::set_threads(best_train.0);
        let fed = train_from_dataset(Arch::Paper, dataset, budget)?;
        let compute_only = compute(
            Arch::Paper,
            selfsense_labeler::dataset::DatasetReader::open(dataset)?
                .manifest()
                .size,
            budget,
        )?
        .train_samples_per_sec;
        println!(
            "\n| threads | training fed by the loader from {} | compute only (random tensors) | ratio |\n|---|---|---|---|\n| {} | {fed:.1} samples/s | {compute_only:.1} samples/s | {:.2}× |",
            dataset.display(),
            best_train.0,
            fed / compute_only
        );
    }
    std::fs::remove_dir_all(&dir)?;
    Ok(ExitCode::SUCCESS)
}

/// Live inference latency, frame arrival → everything logged, with the
/// simulator in real time at 15 and 30 Hz, with and without saliency (every
/// 4th frame), into an `.rrd` in the temp directory.
fn infer(args: &Args) -> anyhow::Result<ExitCode> {
    use std::sync::atomic::{AtomicBool, Ordering};

    use selfsense_model::checkpoint::Model;
    use selfsense_model::config::{Arch, CheckpointInfo, TrainConfig};

    use super::infer::{Session, percentile};
    use crate::live::{self, Pace};
    use crate::viewer::{self, Target};

    let model = Model::new(
        CheckpointInfo {
            format: selfsense_model::config::CHECKPOINT_FORMAT,
            arch: Arch::Paper,
            image_size: args.size,
            proprio_mean: vec![0.0; 51],
            proprio_std: vec![1.0; 51],
            train: TrainConfig::default(),
            epoch: 0,
            validation_accuracy: 0.0,
            test_scene: String::new(),
        },
        selfsense_model::Device::Cpu,
        0,
    );
    if let Some(&threads) = args.threads.first() {
        selfsense_model::set_threads(threads);
    }
    let dir = tempfile_dir()?;
    println!(
        "## selfsense bench infer — simulator 1280×720 in real time, network input {0}×{0}, {1} s each, libtorch threads {2} (saliency thread {3})\n",
        args.size,
        args.seconds.as_secs_f64(),
        selfsense_model::threads_here(),
        args.saliency_threads
    );
    println!(
        "| rate | saliency | samples | skipped | frame logged p50 | p95 | overlays (left out) | saliency compute p50 | overlay logged p50 | p95 | goal p95 ≤ 50 ms (15 Hz, saliency every 4th) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    for fps in [15u32, 30] {
        for stride in [0u64, 4] {
            let stop = std::sync::Arc::new(AtomicBool::new(false));
            let source = live::sim(
                SimConfig {
                    class: SessionClass::Mixed,
                    fps,
                    duration_secs: args.seconds.as_secs_f64() + 1.0,
                    width: 1280,
                    height: 720,
                    stereo: false,
                    ..SimConfig::default()
                },
                Pace::RealTime,
                stop,
                Some((f64::from(fps) * args.seconds.as_secs_f64()) as u64),
            )?;
            let rrd = dir.join(format!("infer-{fps}-{stride}.rrd"));
            let viewer = viewer::open("selfsense_bench", &Target::None, Some(&rrd))?;
            let mut session =
                Session::new(&viewer.rec, Some(&model), stride, args.saliency_threads)?;
            for sample in &source.samples {
                session.log(&sample, source.skipped.load(Ordering::Relaxed))?;
            }
            let skipped = source.skipped.load(Ordering::Relaxed);
            source.finish()?;
            let (overlays, busy) = session.finish_overlays()?;
            viewer.rec.flush_blocking()?;
            let p95 = 1000.0 * percentile(&session.latencies, 0.95);
            let overlay_p95 = 1000.0 * percentile(&overlays, 0.95);
            let goal = if fps == 15 && stride == 4 {
                if p95 <= 50.0 && overlay_p95 <= 50.0 && busy == 0 {
                    "**met**"
                } else {
                    "**not met**"
                }
            } else {
                "—"
            };
            let ms = |v: f64| {
                if v.is_nan() {
                    "—".to_owned()
                } else {
                    format!("{v:.1} ms")
                }
            };
            println!(
                "| {fps} Hz | {} | {} | {skipped} | {:.1} ms | {p95:.1} ms | {} ({busy}) | {} | {} | {} | {goal} |",
                if stride == 0 {
                    "off".to_owned()
                } else {
                    format!("every {stride}th")
                },
                session.count,
                1000.0 * percentile(&session.latencies, 0.5),
                overlays.len(),
                ms(1000.0 * percentile(&session.saliency_compute, 0.5)),
                ms(1000.0 * percentile(&overlays, 0.5)),
                ms(overlay_p95),
            );
        }
    }
    std::fs::remove_dir_all(&dir)?;
    Ok(ExitCode::SUCCESS)
}

/// `selfsense record` of the in-process simulator, mono, as fast as possible
/// and quietly: the bench recordings' common part.
fn sim_record(exe: &std::path::Path) -> std::process::Command {
    let mut cmd = std::process::Command::new(exe);
    cmd.args([
        "record",
        "--source",
        "sim",
        "--quiet",
        "--mono",
        "--as-fast-as-possible",
    ]);
    cmd
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_what_the_simulator_says_it_published() {
        let stdout = "published 3600 frames, 6000 joint states, 1200 gripper states (17 late)\n";
        assert_eq!(parse_published(stdout), Some((3600, 6000, 1200, 17)));
        assert_eq!(parse_published("published 3 frames\n"), None);
        assert_eq!(parse_published(""), None);
    }

    #[test]
    fn each_bench_directory_is_new_and_private() {
        use std::os::unix::fs::PermissionsExt as _;
        let (a, b) = (tempfile_dir().unwrap(), tempfile_dir().unwrap());
        assert_ne!(a.0, b.0);
        for dir in [&a, &b] {
            let meta = std::fs::symlink_metadata(&dir.0).unwrap();
            assert!(meta.is_dir());
            assert_eq!(meta.permissions().mode() & 0o777, 0o700);
            assert_eq!(std::fs::read_dir(&dir.0).unwrap().count(), 0);
        }
        let path = a.0.clone();
        drop(a);
        assert!(!path.exists(), "removed when dropped");
    }
}
