//! `selfsense bench`: one file per benchmark; the helpers they share are here.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Context as _;

mod dataset;
mod import;
mod infer;
mod label;
mod model;
mod pytorch;
mod realism;
mod record;
mod record_jpeg;
mod record_paced;
mod sim;
mod startup;

/// `selfsense bench sim`: measure a stage against a baseline taken in the
/// same run (sim, record, dataset, model, infer) and print the ratios that
/// BENCHMARKS.md reports.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// What to measure.
    #[arg(value_enum)]
    target: Target,
    /// Seconds to spend on each measurement (`bench import`: seconds of
    /// recording to import).
    #[arg(long, default_value = "5", value_parser = selfsense::commands::args::parse_seconds)]
    seconds: Duration,
    /// A built dataset, for `bench dataset`: measure reads only. Without it,
    /// `bench dataset` records `--samples` simulator samples over the four
    /// scenes, labels them, times the build, then measures reads.
    #[arg(long)]
    dataset: Option<std::path::PathBuf>,
    /// Samples to record for `bench dataset` (spread over 4 scenes ×
    /// self/environment) and `bench label` (one session) [default: 30000],
    /// and `bench pytorch` (as `bench dataset`) [default: 4000].
    #[arg(long)]
    samples: Option<u64>,
    /// Frame size of those recordings (the build reads every frame once).
    #[arg(long, default_value = "320x180")]
    resolution: selfsense::commands::args::Resolution,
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
    /// Also measure saliency on the input shrunk to N×N (`bench infer`,
    /// as `infer --saliency-size`).
    #[arg(long, value_name = "N")]
    saliency_size: Option<u32>,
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
    /// `bench realism`: also train and evaluate the paper's, the
    /// selfsense-no-mask and the selfsense recipes on a dataset recorded on
    /// the ideal rig with the primitives look and on one recorded on the
    /// realistic rig with the mesh look (`--seconds` a session, four scenes
    /// × self/environment, `--epochs` epochs a group), and give each
    /// recipe's accuracy on both.
    #[arg(long)]
    experiment: bool,
    /// Epochs of each group's training for `bench realism --experiment`.
    #[arg(long, default_value_t = 2, requires = "experiment")]
    epochs: usize,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Target {
    /// The simulator's renderer at 1280×720, one core.
    Sim,
    /// The writer against a raw write (also with lz4 chunks), `selfsense sim` → `selfsense
    /// record` over DDS, both eyes as the ZED wrapper's JPEG topics at 60 fps into `selfsense
    /// record`, and both eyes raw at 60 fps into lz4 chunks, compressed on the writer's thread
    /// and beside it.
    Record,
    /// Building and reading a dataset.
    Dataset,
    /// Training and inference against `PyTorch`.
    Model,
    /// Live inference latency.
    Infer,
    /// The review window: opening a long session, stepping through 720p
    /// frames.
    Label,
    /// The torch-free `selfsense` starting, and summarising a demo-size
    /// session, against `true` and a Python MCAP summary.
    Startup,
    /// The Python package's PyTorch `DataLoader` against the Rust loader on
    /// the same dataset, and its trainer on one process and on two (DDP
    /// over gloo on 127.0.0.1) against `selfsense train`.
    Pytorch,
    /// Importing a ROS 1 bag and rosbag2 bags (MCAP, sqlite3) of
    /// `--seconds` of 720p against reading the same files sequentially.
    Import,
    /// The automatic labels against the simulator's ground truth as the
    /// simulated robot stops sharing the labeller's model (the mesh look,
    /// the camera's true mount off its nominal one, late frame stamps, the
    /// realistic rig), against the ideal rig with the primitives look:
    /// `--seconds` of a mixed session per scene at `--resolution`.
    Realism,
}

/// Runs `selfsense bench`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(args.rounds != Some(0), "--rounds must be positive");
    match args.target {
        Target::Sim => sim::sim(args.seconds),
        Target::Record => record::record(args.seconds, args.rounds.unwrap_or(record::WRITE_ROUNDS)),
        Target::Dataset => match &args.dataset {
            Some(dir) => dataset::dataset_reads(dir, args.seconds),
            None => dataset::dataset_build(args),
        },
        Target::Model => model::model(args),
        Target::Pytorch => pytorch::pytorch(args),
        Target::Infer => infer::infer(args),
        Target::Label => label::label(args),
        Target::Startup => startup::startup(args),
        Target::Import => import::import_bench(args),
        Target::Realism => realism::realism(args),
    }
}

/// Runs `step` repeatedly for about `budget`; returns calls per second.
pub(super) fn rate(budget: Duration, mut step: impl FnMut(u64)) -> f64 {
    step(0); // warm-up
    let start = Instant::now();
    let mut n = 0;
    while start.elapsed() < budget {
        n += 1;
        step(n);
    }
    n as f64 / start.elapsed().as_secs_f64()
}

/// A bench's scratch directory, removed when the bench ends, also on an
/// error (a failed 60 s recording leaves gigabytes behind otherwise).
pub(super) struct BenchDir(std::path::PathBuf);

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
pub(super) fn tempfile_dir() -> anyhow::Result<BenchDir> {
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
pub(super) fn baseline_python(
    flag: Option<&std::path::Path>,
) -> anyhow::Result<std::path::PathBuf> {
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

/// The torch-free `selfsense` beside this executable (what a robot PC
/// runs), for the benchmarks that time it as a process.
pub(super) fn torch_free_selfsense() -> anyhow::Result<std::path::PathBuf> {
    let exe = std::env::current_exe().context("finding this executable")?;
    let selfsense = exe.with_file_name("selfsense");
    anyhow::ensure!(
        selfsense.is_file(),
        "this benchmark runs the torch-free `selfsense`, which is not beside {}: build it (`cargo build -p selfsense`, same profile)",
        exe.display()
    );
    Ok(selfsense)
}

/// Records one simulator session into `path` in this process (mono, as
/// fast as the writer takes it, the simulator's default seeds): `samples`
/// synchronised samples at `fps`, `resolution`, `compression`; then labels
/// it automatically into its sidecar, as `selfsense label --auto` does.
pub(super) fn labelled_sim_session(
    path: &std::path::Path,
    scene: selfsense_recorder::sim::SceneKind,
    class: selfsense_recorder::session::SessionClass,
    fps: u32,
    samples: u64,
    resolution: selfsense::commands::args::Resolution,
    compression: selfsense_recorder::session::ChunkCompression,
) -> anyhow::Result<()> {
    use selfsense_labeler::auto::{AutoConfig, auto_label_and_save};
    use selfsense_recorder::record::{RecordConfig, sim};
    use selfsense_recorder::sim::{SimConfig, SimSource};
    let config = SimConfig {
        scene,
        class,
        fps,
        duration_secs: samples as f64 / f64::from(fps) + 1.0,
        width: resolution.width,
        height: resolution.height,
        stereo: false,
        start_nanos: selfsense_recorder::session::unix_nanos_now(),
        ..SimConfig::default()
    };
    let mut record = RecordConfig::new(path.to_path_buf(), sim::description(&config));
    record.writer.compression = compression;
    record.max_samples = Some(samples);
    let _ = sim::record(SimSource::new(config)?, record, sim::Pace::AsFastAsPossible)
        .with_context(|| format!("recording {}", path.display()))?;
    let _ = auto_label_and_save(path, &AutoConfig::default())
        .with_context(|| format!("labelling {}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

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
