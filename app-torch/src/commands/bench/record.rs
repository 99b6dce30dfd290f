//! `selfsense bench record`.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use selfsense::println;
use selfsense_recorder::ros2msg::EncodedImage;
use selfsense_recorder::session::SessionClass;
use selfsense_recorder::sim::{SimConfig, SimSource};

use super::tempfile_dir;

/// Rounds of the writer-throughput comparison unless `--rounds` says: a
/// machine's disk throughput drifts within minutes, so each round's writer
/// is compared with that round's raw writes, and the ratios' median
/// reported. Few rounds leave that median wide (BENCHMARKS.md has the
/// spread measured); more narrow it, at the cost of time and bytes written.
pub(super) const WRITE_ROUNDS: usize = 27;

/// Writer throughput against a raw sequential write of the same bytes, then
/// the simulator over DDS (loopback) into the recorder: losses and skew.
pub(super) fn record(seconds: Duration, rounds: usize) -> anyhow::Result<ExitCode> {
    use std::io::Write;
    use std::sync::Arc;

    use selfsense_recorder::record::{Incoming, Payload, RecordConfig, Recording};
    use selfsense_recorder::session::{
        Checksums, ChunkCompression, DEFAULT_WINDOW_BYTES, SessionDescription, StreamingFile,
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
    let frame_bytes = frames[0].left.data.len() as u64;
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
    let writer_run = |(checksums, compression, threads): (Checksums, ChunkCompression, usize)|
     -> anyhow::Result<(u64, f64, u64)> {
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
        config.writer.compression = compression;
        config.writer.compression_threads = threads;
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
    // (the default first), with lz4 chunks compressed on the writer's
    // thread and beside it, and the two raw writes.
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get().min(8));
    let pooled = format!(
        "lz4 chunks compressed on {cores} threads beside the writer (`--compression lz4`, `record`'s default threads)"
    );
    let writers: [((Checksums, ChunkCompression, usize), &str); 5] = [
        (
            (Checksums::Chunks, ChunkCompression::None, 0),
            "the default, `--checksums chunks`",
        ),
        (
            (Checksums::All, ChunkCompression::None, 0),
            "`--checksums all`",
        ),
        (
            (Checksums::None, ChunkCompression::None, 0),
            "`--checksums none`",
        ),
        (
            (Checksums::Chunks, ChunkCompression::Lz4, 0),
            "lz4 chunks compressed on the writer's thread (`--compression lz4 --compression-threads 0`)",
        ),
        ((Checksums::Chunks, ChunkCompression::Lz4, cores), &pooled),
    ];
    // What a compressing writer took in, against its file's size.
    let mut lz4_file_bytes = vec![0u64; writers.len()];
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
                    // A compressing writer's rate is the frames it took in.
                    let taken_in = if writers[w].0.1 == ChunkCompression::None {
                        b
                    } else {
                        lz4_file_bytes[w] = b;
                        n * frame_bytes
                    };
                    this_round[w] = Some(taken_in as f64 / secs / 1e6);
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
    let median = |rates: &[f64]| crate::engine::percentile(rates, 0.5);
    let range = |ratios: &[f64]| {
        (
            crate::engine::percentile(ratios, 0.0),
            crate::engine::percentile(ratios, 1.0),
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
        } else if lz4_file_bytes[w] > 0 {
            format!(
                "… the same writer with {name}, the frames' bytes taken in a second (the file {:.2}× smaller than the frames), median of {}",
                (written * frame_bytes) as f64 / lz4_file_bytes[w] as f64,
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
    // Then both of the ZED's eyes at 30 fps: the same bytes a second as one
    // eye at 60, in twice the messages, each pair to be kept together.
    let exe = super::torch_free_selfsense()?;
    for (label, flags, eyes) in [
        (
            "reliable, depth 10 (default)",
            &[][..],
            Eyes::Mono { fps: 60 },
        ),
        (
            "best-effort, depth 100",
            &["--best-effort", "--qos-depth", "100"][..],
            Eyes::Mono { fps: 60 },
        ),
        (
            "reliable, depth 10 (default)",
            &[][..],
            Eyes::Stereo { fps: 30 },
        ),
    ] {
        let run = dds_record_processes(&exe, &dir, seconds, flags, eyes)?;
        println!(
            "| DDS loopback, `selfsense sim` → `selfsense record` {label}, {} 720p + 100 Hz joints for {:.0} s: frames lost | {} of {} | 0 | — |",
            eyes.describe(),
            seconds.as_secs_f64(),
            run.lost_frames,
            run.frames
        );
        if let Eyes::Stereo { .. } = eyes {
            println!(
                "| … right-eye frames lost | {} of {} | 0 | — |",
                run.lost_right, run.frames
            );
        }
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

    // 3. The ZED wrapper's compressed topics: both eyes as JPEG at 60 fps,
    // frames encoded ahead and sent in turn (`record_jpeg`).
    let run = super::record_jpeg::jpeg_stereo(&exe, &dir, seconds)?;
    println!(
        "| DDS loopback, JPEG `CompressedImage` both eyes 60 fps 720p ({:.0} kB a frame) + 100 Hz joints for {:.0} s → `selfsense record --compressed-topic …`: left / right frames lost | {} / {} of {} | 0 | — |",
        run.mean_frame_bytes / 1e3,
        seconds.as_secs_f64(),
        run.lost[0],
        run.lost[1],
        run.frames
    );
    println!(
        "| … joint states lost | {} of {} | 0 | — |",
        run.lost_joints, run.joints
    );
    println!(
        "| … lost as the recorder counted them (DDS sequence gaps); dropped by its queue | {}; {} | 0; 0 | — |",
        run.counted_lost, run.dropped
    );
    println!(
        "| … synchronised samples written; frame pairs the publisher sent late | {} of {}; {} | every pair; 0 | — |",
        run.samples, run.frames, run.late
    );
    println!(
        "| … sync skew p50 / p99 | {:.2} / {:.2} ms | reference tolerance 100 ms | p99 {:.3}× |",
        run.skew.p50_nanos as f64 / 1e6,
        run.skew.p99_nanos as f64 / 1e6,
        run.skew.p99_nanos as f64 / 1e8
    );

    // 4. Both eyes raw at 60 fps into lz4 chunks, offered in real time to
    // the recorder in this process: on the writer's thread, then on the
    // pool beside it (`record_paced`).
    let mut frames = super::record_paced::Frames::render()?;
    for (threads, how) in [
        (
            0,
            "on the writer's thread (`--compression-threads 0`)".to_owned(),
        ),
        (
            cores,
            format!("on {cores} threads beside the writer (the default)"),
        ),
    ] {
        let run = super::record_paced::paced_stereo(&mut frames, &dir, seconds, threads)?;
        println!(
            "| in process, both eyes raw 720p 60 fps + 100 Hz joints offered in real time for {:.0} s, lz4 chunks compressed {how}: left / right frames written | {} / {} of {} | every frame | — |",
            seconds.as_secs_f64(),
            run.written[0],
            run.written[1],
            run.pairs
        );
        println!(
            "| … joint states written; dropped by the recorder's queue; synchronised samples; pairs offered late | {} of {}; {}; {}; {} | every one; 0; every pair; 0 | — |",
            run.joints_written, run.joints, run.dropped, run.samples, run.late
        );
        println!(
            "| … offered {:.0} MB/s; the file {:.0} MB, {:.0} MB/s | the written frames' and joint states' bytes, {:.0} MB | {:.2}× smaller |",
            run.payload_bytes as f64 / seconds.as_secs_f64() / 1e6,
            run.file_bytes as f64 / 1e6,
            run.file_bytes as f64 / seconds.as_secs_f64() / 1e6,
            run.written_bytes as f64 / 1e6,
            run.written_bytes as f64 / run.file_bytes.max(1) as f64
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// What `selfsense sim` publishes in an end-to-end DDS run.
#[derive(Debug, Clone, Copy)]
enum Eyes {
    /// The left eye alone.
    Mono { fps: u32 },
    /// Both eyes, a pair a frame.
    Stereo { fps: u32 },
}

impl Eyes {
    fn describe(self) -> String {
        match self {
            Self::Mono { fps } => format!("{fps} fps"),
            Self::Stereo { fps } => format!("stereo (both eyes) {fps} fps"),
        }
    }
}

/// What one end-to-end DDS run measured.
struct DdsRun {
    /// Frames (stereo: pairs) the simulator published.
    frames: u64,
    lost_frames: u64,
    /// Right-eye frames missing (stereo runs).
    lost_right: u64,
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

/// `selfsense record FLAGS` started, then `selfsense sim` publishing
/// `eyes` at 1280×720 and joint states at 100 Hz for `seconds`;
/// the recorder is stopped with SIGINT 2 s after the simulator ends and its
/// file is read back.
fn dds_record_processes(
    exe: &std::path::Path,
    dir: &std::path::Path,
    seconds: Duration,
    recorder_flags: &[&str],
    eyes: Eyes,
) -> anyhow::Result<DdsRun> {
    use std::process::{Command, Stdio};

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
    let (mono, fps) = match eyes {
        Eyes::Mono { fps } => (true, fps),
        Eyes::Stereo { fps } => (false, fps),
    };
    let sim = Command::new(exe)
        .arg("sim")
        .args(mono.then_some("--mono"))
        .args(["--fps", &fps.to_string()])
        .args([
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
    let mut rcvbuf_after = None;
    let overview = stop_and_scan(recorder, &out, || rcvbuf_after = udp_rcvbuf_errors())?;
    anyhow::ensure!(
        sim.status.success(),
        "the simulator failed ({})",
        sim.status
    );
    let (frames, joint_states, gripper_states, late) =
        parse_published(&String::from_utf8_lossy(&sim.stdout))
            .ok_or_else(|| anyhow::anyhow!("`selfsense sim` did not say what it published"))?;
    let got = |topic: &str| messages_on(&overview, topic);
    let statistics = overview.statistics.clone().unwrap_or_default();
    let joints = joint_states + gripper_states;
    Ok(DdsRun {
        frames,
        lost_frames: frames.saturating_sub(got(topics::LEFT_IMAGE)),
        lost_right: if mono {
            0
        } else {
            frames.saturating_sub(got(topics::RIGHT_IMAGE))
        },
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

/// Lets the last messages land (2 s), calls `landed`, stops `recorder`
/// with SIGINT, checks that it exited well, and reads its file `out` back
/// (removing it after).
pub(super) fn stop_and_scan(
    recorder: std::process::Child,
    out: &std::path::Path,
    landed: impl FnOnce(),
) -> anyhow::Result<selfsense_recorder::session::SessionOverview> {
    std::thread::sleep(Duration::from_secs(2));
    landed();
    rustix::process::kill_process(
        rustix::process::Pid::from_child(&recorder),
        rustix::process::Signal::INT,
    )?;
    let recorded = recorder.wait_with_output()?;
    anyhow::ensure!(
        recorded.status.success(),
        "the recorder failed ({}): {}",
        recorded.status,
        String::from_utf8_lossy(&recorded.stderr).trim()
    );
    let overview = selfsense_recorder::session::SessionOverview::scan(out)?;
    std::fs::remove_file(out)?;
    Ok(overview)
}

/// Messages the file holds on `topic`.
pub(super) fn messages_on(
    overview: &selfsense_recorder::session::SessionOverview,
    topic: &str,
) -> u64 {
    overview
        .channels
        .iter()
        .find(|c| c.topic == topic)
        .map_or(0, |c| c.count)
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
}
