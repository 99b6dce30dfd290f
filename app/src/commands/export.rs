//! `selfsense export`.

#![expect(
    clippy::doc_markdown,
    reason = "LeRobot is a product name in the help text, not code"
)]

use std::path::PathBuf;
use std::process::ExitCode;

use super::args::LabelsArg;
use selfsense_export::lerobot::{self, LeRobotConfig, Progress};

/// `selfsense export --format lerobot sessions/*.mcap -o lerobot/`: labelled
/// sessions as a dataset of another ecosystem.
///
/// `--format lerobot` writes a LeRobot dataset, format v3.0: one episode
/// per session, one frame per synchronised sample (not resampled): the
/// joint positions, velocities and efforts in Baxter's joint order
/// (`observation.state`, `observation.velocity`, `observation.effort`), the
/// label (`label.self`: 1 self, 0 environment; `label.confidence`), the
/// image's stamp, and the camera as H.264 video
/// (`videos/observation.images.CAMERA/…`). See docs/export.md.
///
/// Every session must be labelled (`selfsense label SESSION --auto`),
/// unless `--labels session` labels each frame by its session's class, and
/// all must have one image size and one sample rate. The output directory
/// must be new or empty; the dataset is written beside it and moved into
/// place when complete.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The format to write.
    #[arg(long, value_enum)]
    format: FormatArg,
    /// Session files, one episode each, in this order.
    #[arg(required = true)]
    sessions: Vec<PathBuf>,
    /// Output directory (new or empty).
    #[arg(short, long)]
    output: PathBuf,
    /// The frame rate to state (frames a second); every session's sample
    /// rate must be within 10 % of it. Default: the first session's rate,
    /// rounded.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=1000))]
    fps: Option<u32>,
    /// Where each frame's label comes from: `frame` (its own, from the label
    /// sidecar) or `session` (the class the session was recorded as,
    /// `record --class`; no sidecar needed).
    #[arg(long, value_enum, default_value_t = LabelsArg::Frame)]
    labels: LabelsArg,
    /// The camera's name in the video feature's key
    /// (`observation.images.NAME`). Default: the sessions' camera model.
    #[arg(long, value_name = "NAME")]
    camera_key: Option<String>,
}

/// The formats `export` writes, as `--format` takes them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum FormatArg {
    /// A LeRobot dataset, format v3.0 (Parquet and H.264 MP4).
    Lerobot,
}

/// Runs `selfsense export`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    match args.format {
        FormatArg::Lerobot => run_lerobot(args),
    }
}

fn run_lerobot(args: &Args) -> anyhow::Result<ExitCode> {
    let config = LeRobotConfig {
        fps: args.fps,
        labels: args.labels.into(),
        camera_key: args.camera_key.clone(),
    };
    let started = std::time::Instant::now();
    let mut progress = |p: Progress<'_>| match p {
        Progress::Checking { index, total, path } => {
            eprintln!(
                "checking {}/{total} {}",
                index + 1,
                super::shown(&path.display().to_string())
            );
        }
        Progress::Writing {
            index,
            total,
            path,
            frames,
        } => {
            eprintln!(
                "writing {}/{total} {} ({frames} frames)",
                index + 1,
                super::shown(&path.display().to_string())
            );
        }
    };
    let report = lerobot::export(&args.sessions, &args.output, &config, &mut progress)?;
    println!(
        "lerobot dataset {}: {} episodes, {} frames at {} fps, {} × {} video as {}, {} tasks, {:.1} s",
        args.output.display(),
        report.episodes.len(),
        report.frames(),
        report.fps,
        report.width,
        report.height,
        report.video_key,
        report.tasks.len(),
        started.elapsed().as_secs_f64()
    );
    for (i, e) in report.episodes.iter().enumerate() {
        println!(
            "  episode {i}: {} frames ({} self), task {}: {}",
            e.frames,
            e.self_frames,
            e.task_index,
            e.path.display()
        );
    }
    if !report.left_out.is_empty() {
        println!(
            "  left out (some session has none): {}",
            report.left_out.join(", ")
        );
    }
    Ok(ExitCode::SUCCESS)
}
