//! `selfsense dataset`.

use std::path::PathBuf;
use std::process::ExitCode;

use selfsense_labeler::Label;
use selfsense_labeler::dataset::{self, DatasetConfig};

/// `selfsense dataset sessions/*.mcap -o dataset/`: build the paper's
/// leave-one-scene-out groups and confounding cases from labelled sessions,
/// with images pre-processed for training.
///
/// Every session must be labelled (`selfsense label SESSION --auto`). The
/// directory gets `images.u8` (RGB, SIZE×SIZE each), `proprio.f32` (51
/// values a sample: velocity, effort, position of Baxter's 17 joints) and
/// `manifest.json` (provenance of every item, the four groups' splits,
/// statistics). The same inputs and seed give the same bytes.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Labelled session files, of several scenes.
    #[arg(required = true)]
    sessions: Vec<PathBuf>,
    /// Output directory.
    #[arg(short, long)]
    output: PathBuf,
    /// Side of the square training images.
    #[arg(long, default_value_t = 224)]
    size: u32,
    /// Seed of the case permutations and the 80/20 splits.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Keep only samples whose arm joints move slower than this (rad/s), like
    /// the paper's samples taken at motion goals.
    #[arg(long)]
    stationary: Option<f64>,
    /// Leave out samples whose label confidence is below this (0.5 … 1).
    /// Automatic labels are least certain near the coverage threshold (a
    /// gripper tip at the edge of the frame); 0.95 drops coverage between
    /// about 0.06 % and 1.5 % of the image.
    #[arg(long)]
    min_confidence: Option<f32>,
    /// Let confounding pairs take their partner from another scene.
    #[arg(long)]
    cross_scene_pairs: bool,
    /// Also build case 5: a self image with self proprioception of another pose (environment).
    #[arg(long)]
    case5: bool,
    /// Also store each sample's arm silhouette from the kinematics
    /// (`masks.u8`, one byte a pixel), for `train --paste`.
    #[arg(long)]
    masks: bool,
}

/// Runs `selfsense dataset`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    if let Some(c) = args.min_confidence {
        anyhow::ensure!(
            (Label::MIN_CONFIDENCE..=Label::MAX_CONFIDENCE).contains(&c),
            "--min-confidence {c} is outside {} … {} (label confidences run from a coin toss to certain)",
            Label::MIN_CONFIDENCE,
            Label::MAX_CONFIDENCE
        );
    }
    let config = DatasetConfig {
        size: args.size,
        seed: args.seed,
        stationary_max_speed: args.stationary,
        min_confidence: args.min_confidence,
        cross_scene_pairs: args.cross_scene_pairs,
        case5: args.case5,
        masks: args.masks,
        ..DatasetConfig::default()
    };
    let started = std::time::Instant::now();
    let manifest = dataset::build(&args.sessions, &args.output, &config)?;
    println!(
        "dataset {}: {} samples from {} sessions, {} items, {:.1} s",
        args.output.display(),
        manifest.samples.len(),
        manifest.sessions.len(),
        manifest.items.len(),
        started.elapsed().as_secs_f64()
    );
    for (scene, cases) in &manifest.statistics {
        let cells: Vec<String> = cases.iter().map(|(c, n)| format!("{c} {n}")).collect();
        println!("  {scene}: {}", cells.join(", "));
    }
    for g in &manifest.groups {
        println!(
            "  group {} (unseen {}): {} train, {} validation, {} test",
            g.number,
            g.test_scene,
            g.train.len(),
            g.validation.len(),
            g.test.len()
        );
    }
    Ok(ExitCode::SUCCESS)
}
