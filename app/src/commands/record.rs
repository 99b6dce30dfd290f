//! `selfsense record`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::Context as _;
use selfsense_recorder::record::dds::{DdsTopics, ExtraTopics};
use selfsense_recorder::record::sim::Pace;
use selfsense_recorder::record::{
    RecordConfig, RecordSummary, Recording, StatusSnapshot, StopReason,
};
use selfsense_recorder::session::{Checksums, SessionDescription, WriterOptions};
use selfsense_recorder::sim::{SimConfig, SimSource};
use selfsense_recorder::topics;

use super::args::{
    Checked, ChecksumsArg, ClockArg, CompressionArg, DdsArgs, Modes, OnlyWith, SetupArgs, SimArgs,
    ViewerArg, ViewerArgs, parse_bytes, parse_key_value, parse_seconds,
};

/// The most `--compression-threads` takes.
const MAX_COMPRESSION_THREADS: usize = 64;

/// `selfsense record -o session.mcap --scene in_lab --class self`: record the
/// ZED images, camera info and Baxter joint states from ROS 2 (or `--source
/// sim`) into a rosbag2-compatible MCAP file, pairing each image with its
/// nearest joint state.
///
/// The simulator's flags (`--seed`, `--fps`, …) go with `--source sim`, the
/// topic and DDS flags with `--source ros2`; `--scene` and `--class` describe
/// the session either way. `--topic NAME` (repeatable) and `--all` record
/// further topics of any type, stored as they come (a type selfsense does
/// not know is stored without a definition: DDS discovery names types but
/// does not describe them); `--exclude REGEX` leaves some of those out.
/// `--viewer web` (or `spawn`, `connect`, `--save
/// FILE.rrd`) shows a live preview in Rerun: the synchronised camera at up
/// to 10 Hz and the joint positions, never slowing the recording (it drops
/// when behind).
///
/// A live status line shows per-topic rates, MB/s, drops, sync skew and file
/// size. Space (on a terminal) or SIGUSR1 pauses and resumes; Ctrl-C or
/// SIGTERM finishes the file properly. Chunks are flushed at least every
/// second, so a crash loses at most about a second (`selfsense recover`).
#[derive(Debug, clap::Args)]
#[command(mut_arg("viewer", |a| a.default_value("none")))]
#[command(group(clap::ArgGroup::new("extra").args(["extra_topics", "all"]).multiple(true)))]
#[expect(
    clippy::struct_excessive_bools,
    reason = "independent command-line switches"
)]
pub struct Args {
    /// Output file (split files become `NAME_0000.mcap`, `NAME_0001.mcap`, …).
    #[arg(short, long)]
    output: PathBuf,
    /// Where messages come from.
    #[arg(long, value_enum, default_value = "ros2")]
    source: SourceArg,
    #[command(flatten)]
    sim: SimArgs,
    #[command(flatten)]
    setup: SetupArgs,
    /// Free-text note stored in the file.
    #[arg(long, default_value = "")]
    note: String,
    /// Extra KEY=VALUE stored in the file (repeatable).
    #[arg(long = "meta", value_parser = parse_key_value)]
    meta: Vec<(String, String)>,
    /// Stop after this many seconds (at most a week; without it, `--source
    /// ros2` records until stopped, `--source sim` simulates 60 s).
    #[arg(long, value_parser = parse_seconds)]
    duration: Option<Duration>,
    /// Stop after this many synchronised samples.
    #[arg(long)]
    max_samples: Option<u64>,
    /// Start a new numbered file after this size, e.g. 2GB.
    #[arg(long, value_parser = parse_bytes)]
    split_size: Option<u64>,
    /// Start a new numbered file after this many seconds.
    #[arg(long, value_parser = parse_seconds)]
    split_duration: Option<Duration>,
    /// Chunk compression: none keeps up with raw 720p stereo on two cores; lz4 and zstd cost CPU.
    #[arg(long, value_enum, default_value = "none")]
    compression: CompressionArg,
    /// Threads that compress lz4 or zstd chunks beside the writer's, so
    /// that compression does not hold up the writing; 0 compresses on the
    /// writer's own thread [default: the machine's cores, at most 8].
    #[arg(long, value_name = "N")]
    compression_threads: Option<usize>,
    /// Leave the written file in the page cache for the kernel to flush when
    /// it likes, instead of sending it to the disk 16 MiB at a time as it is
    /// written: absorbs a burst faster than the disk for as long as memory
    /// lasts, and costs memory and CPU on a long recording.
    #[arg(long)]
    keep_page_cache: bool,
    /// CRC-32s in the file: `chunks` (one per chunk, covering every
    /// message: readers and `selfsense recover` notice a damaged chunk; as
    /// `ros2 bag record -s mcap` writes), `all` (also one over the whole
    /// data section; the MCAP crate then hashes every chunk twice on the
    /// writer's thread, about a tenth of its throughput at 720p), or `none`
    /// (damage goes unnoticed: rosbag2's `fastwrite` trade).
    #[arg(long, value_enum, default_value = "chunks")]
    checksums: ChecksumsArg,
    /// Shorthand for `--checksums none`.
    #[arg(long, conflicts_with = "checksums")]
    no_checksums: bool,
    /// Refuse to start, or stop cleanly, when the disk has less free space than this.
    #[arg(long, value_parser = parse_bytes, default_value = "256MB")]
    min_free_space: u64,
    /// Largest stamp difference between an image and its joint state, ms
    /// [default: 20; with `--source sim`, the rig's pairing slop].
    #[arg(long)]
    max_interval_ms: Option<f64>,
    /// Messages buffered between the source and the writer; beyond, messages are dropped and counted.
    #[arg(long, default_value_t = 4096)]
    queue_depth: usize,
    /// Memory the queue may hold, MB (what a briefly slow disk can borrow
    /// before messages are dropped; 512 MB is about 2 s of raw 720p at 60 fps).
    #[arg(long, default_value_t = 512)]
    queue_mb: u64,
    /// `sensor_msgs/Image` topics (repeatable) [default: both ZED eyes].
    #[arg(long = "image-topic")]
    image_topics: Vec<String>,
    /// `sensor_msgs/CompressedImage` topics (repeatable).
    #[arg(long = "compressed-topic")]
    compressed_topics: Vec<String>,
    /// `sensor_msgs/CameraInfo` topics (repeatable) [default: both ZED eyes].
    #[arg(long = "camera-info-topic")]
    camera_info_topics: Vec<String>,
    /// Joint-state topic.
    #[arg(long, default_value = topics::JOINT_STATES)]
    joint_topic: String,
    /// Image topic paired with joint states [default: the first image topic].
    #[arg(long)]
    sync_topic: Option<String>,
    /// A further topic of any type, stored as it comes (repeatable); its
    /// type is the one its publisher announces.
    #[arg(long = "topic", value_name = "NAME", value_parser = parse_topic)]
    extra_topics: Vec<String>,
    /// Also every other topic discovered, stored as it comes (as `ros2 bag
    /// record --all`; hidden topics, a name part starting with `_`, aside).
    #[arg(long)]
    all: bool,
    /// Leave out of `--topic` and `--all` the topics this regular
    /// expression matches anywhere in their name (as `ros2 bag record
    /// --exclude-regex`); the typed topics are always recorded.
    #[arg(long, value_name = "REGEX", value_parser = parse_regex, requires = "extra")]
    exclude: Option<regex::Regex>,
    #[command(flatten)]
    dds: DdsArgs,
    /// Simulate the left eye only (`--source sim`).
    #[arg(long)]
    mono: bool,
    /// Run the simulator as fast as the writer goes instead of in real time (`--source sim`).
    #[arg(long)]
    as_fast_as_possible: bool,
    /// Where the simulator's stamps start (`--source sim`): `wall`, now,
    /// or `sim`, a fixed instant, so that two recordings of the same seeds
    /// have identical messages, stamps included.
    #[arg(long, value_enum, default_value_t = ClockArg::Wall)]
    clock: ClockArg,
    /// No live status line.
    #[arg(long)]
    quiet: bool,
    #[command(flatten, next_help_heading = "Live preview")]
    viewer: Checked<ViewerArgs>,
}

impl Modes for Args {
    const MODES: &'static [OnlyWith] = &[
        OnlyWith {
            flags: &[
                "seed",
                "layout_seed",
                "fps",
                "resolution",
                "mono",
                "as_fast_as_possible",
                "scene_file",
                "rig",
                "robot_look",
                "clock",
                "SetupArgs",
            ],
            mode: "source",
            values: &["sim"],
        },
        OnlyWith {
            flags: &[
                "image_topics",
                "compressed_topics",
                "camera_info_topics",
                "joint_topic",
                "extra_topics",
                "all",
                "exclude",
                "DdsArgs",
            ],
            mode: "source",
            values: &["ros2"],
        },
    ];
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum SourceArg {
    /// Subscribe over ROS 2 (DDS).
    Ros2,
    /// The built-in simulated Baxter + ZED, in-process.
    Sim,
}

/// Runs `selfsense record`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let (mut config, sim_config) = config(args)?;
    let preview = if args.viewer.viewer != ViewerArg::None || args.viewer.save.is_some() {
        let (tx, rx) = crossbeam_channel::bounded(4);
        config.preview = Some(tx);
        let viewer =
            crate::viewer::open_preview(&args.viewer.target()?, args.viewer.save.as_deref())?;
        if let Some(url) = &viewer.url {
            eprintln!("live preview: {url}");
        }
        Some(
            std::thread::Builder::new()
                .name("rerun-preview".into())
                .spawn(move || crate::viewer::run_preview(&viewer, &rx))?,
        )
    } else {
        None
    };
    let stop = super::args::stop_flag()?;
    let toggle = pause_toggle()?;
    let output = config.output.clone();
    // The simulator is built before the session file exists, so settings
    // it refuses (a robot without the mesh look's links) leave no file.
    let sim = match args.source {
        SourceArg::Sim => Some(SimSource::new(
            sim_config.context("the simulator's settings were made with --source sim")?,
        )?),
        SourceArg::Ros2 => None,
    };
    let recording = Recording::start(config)
        .with_context(|| format!("starting to record {}", output.display()))?;
    let feeder = recording.feeder();
    let source = match args.source {
        SourceArg::Sim => {
            let sim = sim.context("the simulator was built for --source sim")?;
            let pace = if args.as_fast_as_possible {
                Pace::AsFastAsPossible
            } else {
                Pace::RealTime
            };
            std::thread::Builder::new()
                .name("sim-source".into())
                .spawn(move || selfsense_recorder::record::sim::feed(sim, &feeder, pace))?
        }
        SourceArg::Ros2 => {
            let options = args.dds.options()?;
            let topics = dds_topics(args);
            let extra = ExtraTopics {
                named: args.extra_topics.clone(),
                all: args.all,
                exclude: args.exclude.clone(),
            };
            eprintln!(
                "selfsense record: ROS domain {} ({:?} discovery), {} image, {} camera-info topics and {}",
                options.domain_id,
                options.discovery,
                topics.images.len() + topics.compressed_images.len(),
                topics.camera_infos.len(),
                topics.joint_states
            );
            if extra.all {
                eprintln!("selfsense record: also every other topic discovered, as it comes");
            } else if !extra.named.is_empty() {
                eprintln!(
                    "selfsense record: also {}, as they come",
                    extra.named.join(", ")
                );
            }
            std::thread::Builder::new()
                .name("dds-reader".into())
                .spawn(move || {
                    selfsense_recorder::record::dds::feed_with(&options, &topics, &extra, &feeder)
                })?
        }
    };
    let bar = (!args.quiet).then(|| {
        let bar = indicatif::ProgressBar::new_spinner();
        bar.set_style(
            indicatif::ProgressStyle::with_template("{spinner} {msg}").expect("valid template"),
        );
        bar
    });
    let mut previous = recording.status();
    while !recording.is_finished() && !source.is_finished() {
        if stop.load(Ordering::Relaxed) {
            recording.request_stop();
            break;
        }
        if toggle.swap(false, Ordering::Relaxed) {
            recording.set_paused(!recording.paused());
        }
        std::thread::sleep(Duration::from_millis(250));
        let now = recording.status();
        if let Some(bar) = &bar {
            bar.set_message(status_line(&previous, &now));
            bar.tick();
        }
        previous = now;
    }
    let summary = recording.finish()?;
    // The writer has dropped the preview's sender: the preview drains and ends.
    if let Some(preview) = preview {
        match preview.join() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => eprintln!("warning: the live preview stopped early: {e:#}"),
            Err(_) => eprintln!("warning: the live preview thread panicked"),
        }
    }
    let source_result = source
        .join()
        .map_err(|_| anyhow::anyhow!("the source thread panicked"))?;
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    restore_terminal();
    print_summary(&summary);
    source_result?;
    match &summary.stop_reason {
        StopReason::WriteFailed(note) => anyhow::bail!("recording stopped: {note}"),
        StopReason::LowDiskSpace { free_bytes } => anyhow::bail!(
            "recording stopped: only {:.0} MB free on the output's disk (--min-free-space); the file is complete: {}",
            *free_bytes as f64 / 1e6,
            summary
                .files
                .last()
                .map_or_else(String::new, |p| p.display().to_string())
        ),
        _ => Ok(ExitCode::SUCCESS),
    }
}

/// The recording's settings, and the simulator's for `--source sim` (its
/// scene, robot and camera files read and checked, and named in the
/// description: the scene file's name, the robot's and camera's names, each
/// file's name and SHA-256 as `robot_file`, `robot_sha256`, `camera_file`,
/// `camera_sha256`).
fn config(args: &Args) -> anyhow::Result<(RecordConfig, Option<SimConfig>)> {
    let sim = match args.source {
        SourceArg::Sim => {
            let setup = args.setup.load()?;
            Some(args.sim.config(
                args.duration.map_or(60.0, |d| d.as_secs_f64()),
                !args.mono,
                args.clock.start_nanos(),
                setup,
            )?)
        }
        SourceArg::Ros2 => None,
    };
    let mut description = SessionDescription::new(
        sim.as_ref().map_or(&args.sim.scene, |s| s.scene_name()),
        args.sim.class.into(),
    );
    if let Some(setup) = sim.as_ref().and_then(|s| s.setup.as_ref()) {
        setup.robot.name().clone_into(&mut description.robot);
        description.camera_model.clone_from(&setup.camera.name);
        description.meta.extend(SetupArgs::meta(&setup.origin));
    }
    if let Some(sim) = &sim {
        description.meta.extend(sim.rig.meta());
    }
    description.note.clone_from(&args.note);
    description.meta.extend(args.meta.iter().cloned());
    description.meta.insert(
        "source".to_owned(),
        match args.source {
            SourceArg::Ros2 => "ros2".to_owned(),
            SourceArg::Sim => args.sim.summary(),
        },
    );
    let max_interval_nanos = match (args.max_interval_ms, &sim) {
        (Some(ms), _) => {
            anyhow::ensure!(
                ms.is_finite() && ms > 0.0,
                "--max-interval-ms must be positive"
            );
            Some((ms * 1e6) as u64)
        }
        (None, Some(sim)) => Some(sim.rig.pairing_slop_nanos()),
        (None, None) => None,
    };
    let compression_threads = match (args.compression, args.compression_threads) {
        (CompressionArg::None, Some(_)) => anyhow::bail!(
            "--compression-threads compresses chunks: give it with --compression lz4 or zstd"
        ),
        (_, Some(n)) => {
            anyhow::ensure!(
                n <= MAX_COMPRESSION_THREADS,
                "--compression-threads {n} is more than {MAX_COMPRESSION_THREADS}; give at most the machine's cores"
            );
            n
        }
        (_, None) => super::args::default_compression_threads(),
    };
    if let Some(split) = args.split_size {
        anyhow::ensure!(split >= 1_000_000, "--split-size must be at least 1MB");
    }
    let images = dds_topics(args).images;
    let mut config = RecordConfig::new(args.output.clone(), description);
    config.writer = WriterOptions {
        compression: args.compression.into(),
        checksums: if args.no_checksums {
            Checksums::None
        } else {
            args.checksums.into()
        },
        compression_threads,
        ..WriterOptions::default()
    };
    if args.keep_page_cache {
        config.writer.stream_window_bytes = 0;
    }
    config.duration = args.duration;
    config.split_duration = args.split_duration;
    config.split_size_bytes = args.split_size;
    config.max_samples = args.max_samples;
    config.min_free_bytes = args.min_free_space;
    if let Some(nanos) = max_interval_nanos {
        config.max_interval_nanos = nanos;
    }
    config.queue_depth = args.queue_depth;
    anyhow::ensure!(args.queue_mb > 0, "--queue-mb must be at least 1");
    config.queue_bytes = args.queue_mb * 1_000_000;
    config.joint_topic.clone_from(&args.joint_topic);
    config.sync_image_topic = args
        .sync_topic
        .clone()
        .or_else(|| images.first().cloned())
        .or_else(|| args.compressed_topics.first().cloned())
        .unwrap_or_else(|| topics::LEFT_IMAGE.to_owned());
    Ok((config, sim))
}

/// A `--topic` name: a ROS 2 topic name, starting with `/`.
fn parse_topic(text: &str) -> Result<String, String> {
    selfsense_recorder::ros2::topic_name(text)
        .map(|_| text.to_owned())
        .map_err(|e| e.to_string())
}

/// `--exclude`'s regular expression.
fn parse_regex(text: &str) -> Result<regex::Regex, String> {
    regex::Regex::new(text).map_err(|e| format!("not a regular expression: {e}"))
}

fn dds_topics(args: &Args) -> DdsTopics {
    let defaults = DdsTopics::default();
    DdsTopics {
        images: if args.image_topics.is_empty() && args.compressed_topics.is_empty() {
            defaults.images
        } else {
            args.image_topics.clone()
        },
        compressed_images: args.compressed_topics.clone(),
        camera_infos: if args.camera_info_topics.is_empty() {
            defaults.camera_infos
        } else {
            args.camera_info_topics.clone()
        },
        joint_states: args.joint_topic.clone(),
        ground_truth: defaults.ground_truth,
    }
}

fn status_line(previous: &StatusSnapshot, now: &StatusSnapshot) -> String {
    let dt = (now.elapsed_secs - previous.elapsed_secs).max(1e-3);
    let mut parts = vec![format!("{:7.1} s", now.elapsed_secs)];
    for (topic, t) in &now.topics {
        let before = previous.topics.get(topic).map_or(0, |p| p.received);
        let short = topic
            .rsplit('/')
            .take(2)
            .collect::<Vec<_>>()
            .into_iter()
            .rev()
            .collect::<Vec<_>>()
            .join("/");
        parts.push(format!(
            "{short} {:.0} Hz",
            (t.received - before) as f64 / dt
        ));
    }
    let mb_s = (now.written_bytes.saturating_sub(previous.written_bytes)) as f64 / dt / 1e6;
    parts.push(format!("{mb_s:.1} MB/s"));
    if now.queued_bytes > 0 {
        parts.push(format!("queue {:.0} MB", now.queued_bytes as f64 / 1e6));
    }
    parts.push(format!("dropped {}", now.dropped()));
    if now.lost() > 0 {
        parts.push(format!("LOST upstream {}", now.lost()));
    }
    if now.malformed() > 0 {
        parts.push(format!("malformed {}", now.malformed()));
    }
    if let Some(s) = &now.skew {
        parts.push(format!(
            "skew p50 {:.1} p99 {:.1} ms",
            s.p50_nanos as f64 / 1e6,
            s.p99_nanos as f64 / 1e6
        ));
    }
    parts.push(format!("{} samples", now.samples));
    parts.push(format!("file {:.0} MB", now.file_bytes as f64 / 1e6));
    if now.paused {
        parts.push("PAUSED (space or SIGUSR1 resumes)".to_owned());
    }
    parts.join(" · ")
}

/// The summary's line on the synchronised samples: how many, how many
/// images went unpaired, and the skew (`record` and `import` print it).
pub(crate) fn samples_line(s: &StatusSnapshot) -> String {
    let skew = s.skew.as_ref().map_or_else(String::new, |k| {
        format!(
            ", skew p50 {:.2} ms, p99 {:.2} ms",
            k.p50_nanos as f64 / 1e6,
            k.p99_nanos as f64 / 1e6
        )
    });
    format!(
        "  {} synchronised samples ({} images unpaired){skew}",
        s.samples, s.unpaired
    )
}

fn print_summary(summary: &RecordSummary) {
    let s = &summary.status;
    let reason = match &summary.stop_reason {
        StopReason::SourceEnded => "source ended".to_owned(),
        StopReason::Duration => "duration reached".to_owned(),
        StopReason::MaxSamples => "max samples reached".to_owned(),
        StopReason::Requested => "stopped by request".to_owned(),
        StopReason::LowDiskSpace { .. } => "low disk space".to_owned(),
        StopReason::WriteFailed(_) => "write failed".to_owned(),
    };
    println!("recorded {} file(s) ({reason}):", summary.files.len());
    for f in &summary.files {
        println!("  {}", f.display());
    }
    for (topic, t) in &s.topics {
        println!(
            "  {topic}: {} received, {} written, {} dropped, {} malformed{}{}",
            t.received,
            t.written,
            t.dropped,
            t.malformed,
            if t.lost > 0 {
                format!(", {} published but never received", t.lost)
            } else {
                String::new()
            },
            if t.paused > 0 {
                format!(", {} discarded while paused", t.paused)
            } else {
                String::new()
            }
        );
    }
    println!("{}", samples_line(s));
    if s.lost() > 0 {
        eprintln!(
            "warning: {} message(s) were published but never reached the recorder (gaps in the \
             publishers' DDS sequence numbers: the network stack dropped them, or a history \
             overwrote them before they were read). For large uncompressed images try \
             --best-effort --qos-depth 100, raise net.core.rmem_max (see docs/recording.md, \"Recording \
             large images over DDS\"), or record the compressed topic.",
            s.lost()
        );
    }
}

/// Set by SIGUSR1 or a space typed on the terminal: pause or resume.
fn pause_toggle() -> anyhow::Result<Arc<AtomicBool>> {
    let toggle = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGUSR1, Arc::clone(&toggle))?;
    let stdin = std::io::stdin();
    if rustix::termios::isatty(&stdin) && set_raw_terminal() {
        let toggle = Arc::clone(&toggle);
        std::thread::Builder::new()
            .name("keyboard".into())
            .spawn(move || {
                use std::io::Read as _;
                let mut byte = [0u8; 1];
                while std::io::stdin().read(&mut byte).is_ok_and(|n| n == 1) {
                    if byte[0] == b' ' {
                        toggle.store(true, Ordering::Relaxed);
                    }
                }
            })?;
    }
    Ok(toggle)
}

static SAVED_TERMIOS: std::sync::Mutex<Option<rustix::termios::Termios>> =
    std::sync::Mutex::new(None);

/// Reads keys one at a time without echo; returns false if the terminal refused.
fn set_raw_terminal() -> bool {
    use rustix::termios::{LocalModes, OptionalActions, tcgetattr, tcsetattr};
    let stdin = std::io::stdin();
    let Ok(saved) = tcgetattr(&stdin) else {
        return false;
    };
    let mut raw = saved.clone();
    raw.local_modes
        .remove(LocalModes::ICANON | LocalModes::ECHO);
    if tcsetattr(&stdin, OptionalActions::Now, &raw).is_err() {
        return false;
    }
    *SAVED_TERMIOS
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner) = Some(saved);
    true
}

fn restore_terminal() {
    if let Some(saved) = SAVED_TERMIOS
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
        .take()
    {
        let _ignored = rustix::termios::tcsetattr(
            std::io::stdin(),
            rustix::termios::OptionalActions::Now,
            &saved,
        );
    }
}
