//! `selfsense bench label`.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use selfsense::println;

use selfsense_recorder::session::{ChunkCompression, SessionClass};
use selfsense_recorder::sim::SceneKind;

use super::{Args, labelled_sim_session, tempfile_dir};
use crate::engine::percentile;

/// `bench label`: opening a `--samples` session in the review window (what
/// it reads before its first frame) against a sequential read of the file,
/// and stepping through 720p frames as a held arrow key does.
pub(super) fn label(args: &Args) -> anyhow::Result<ExitCode> {
    use std::io::Read as _;

    use selfsense_labeler::ui::{self, frames::FrameCache};

    let dir = tempfile_dir()?;
    println!(
        "## selfsense bench label — a {}-sample session of {}×{}, then 720p frames\n",
        args.samples.unwrap_or(super::dataset::DEFAULT_SAMPLES),
        args.resolution.width,
        args.resolution.height
    );
    println!("| measurement | result | baseline (same run) | ratio |");
    println!("|---|---|---|---|");
    for (compression, name) in [
        (ChunkCompression::None, "none"),
        (ChunkCompression::Zstd, "zstd"),
    ] {
        let path = dir.join(format!("long-{name}.mcap"));
        labelled_sim_session(
            &path,
            SceneKind::InLab,
            SessionClass::SelfInView,
            30,
            args.samples.unwrap_or(super::dataset::DEFAULT_SAMPLES),
            args.resolution,
            compression,
        )?;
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
        let open = percentile(&opens, 0.5);
        println!(
            "| open {samples} samples ({:.1} GB, chunks {name}), median of 3 | {open:.2} s | sequential read of the file {read_secs:.2} s | {:.2}× |",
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
    let hd = selfsense::commands::args::Resolution {
        width: 1280,
        height: 720,
    };
    let path = dir.join("hd.mcap");
    let frames = 300u64;
    labelled_sim_session(
        &path,
        SceneKind::InLab,
        SessionClass::SelfInView,
        30,
        frames,
        hd,
        ChunkCompression::Zstd,
    )?;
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
        let p99 = percentile(&waits, 0.99);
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
