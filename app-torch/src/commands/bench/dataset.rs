//! `selfsense bench dataset`.

use std::hint::black_box;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use selfsense::{eprintln, println};
use selfsense_recorder::sim::SceneKind;

use selfsense_recorder::session::{ChunkCompression, SessionClass};

use super::{Args, labelled_sim_session, tempfile_dir};

/// Samples recorded when no `--samples` is given.
pub(super) const DEFAULT_SAMPLES: u64 = 30_000;

/// Records `--samples` (default [`DEFAULT_SAMPLES`]) simulator samples (eight sessions: four scenes,
/// self and environment), labels them, and times the dataset build against a
/// sequential read of the same recordings in the same run; then the reads.
pub(super) fn dataset_build(args: &Args) -> anyhow::Result<ExitCode> {
    use std::io::Read as _;

    use selfsense_labeler::dataset::{DatasetConfig, build};

    const FPS: u64 = 30;
    let dir = tempfile_dir()?;
    let per_session = args.samples.unwrap_or(DEFAULT_SAMPLES).div_ceil(8).max(1);
    let mut sessions = Vec::new();
    let started = Instant::now();
    for scene in SceneKind::ALL {
        for class in [SessionClass::SelfInView, SessionClass::Environment] {
            let path = dir.join(format!("{}_{}.mcap", scene.name(), class.as_str()));
            labelled_sim_session(
                &path,
                scene,
                class,
                FPS as u32,
                per_session,
                args.resolution,
                ChunkCompression::None,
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

/// Training-time reads: random batches of 64 items against a sequential
/// read of the image file, in the same run.
pub(super) fn dataset_reads(dir: &std::path::Path, budget: Duration) -> anyhow::Result<ExitCode> {
    use std::io::Read as _;

    use selfsense_body::rng::Rng;
    use selfsense_labeler::dataset::{DatasetReader, shuffle};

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
    // The single file, or the shards' in sample order.
    let paths = reader.image_files();
    let mut buf = vec![0u8; 1 << 20];
    let mut done = 0usize;
    let started = Instant::now();
    while done < target_bytes {
        for path in &paths {
            let mut file = std::fs::File::open(path)?;
            loop {
                let n = file.read(&mut buf)?;
                if n == 0 || done >= target_bytes {
                    break;
                }
                done += n;
            }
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
        "| random batches of 64 (image, proprioception, label) | {reads_per_sec:.0} | sequential read of the image files: {raw_per_sec:.0} samples/s | {:.2}× |",
        reads_per_sec / raw_per_sec
    );
    Ok(ExitCode::SUCCESS)
}
