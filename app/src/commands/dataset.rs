//! `selfsense dataset`.

use std::path::PathBuf;
use std::process::ExitCode;

use selfsense_labeler::Label;
use selfsense_labeler::dataset::{self, Cases, DatasetConfig, Split};

use super::args::{LabelsArg, SetupArgs};

/// `selfsense dataset sessions/*.mcap -o dataset/`: build the paper's
/// leave-one-scene-out groups and confounding cases from labelled sessions,
/// with images pre-processed for training.
///
/// Every session must be labelled (`selfsense label SESSION --auto`),
/// unless `--labels session` labels each sample by its session's class. The
/// directory gets `images.u8` (RGB, SIZE×SIZE each), `proprio.f32` (51
/// values a sample: velocity, effort, position of Baxter's 17 joints) and
/// `manifest.json` (provenance of every item, the groups' splits,
/// statistics, the sessions' paths relative to the directory, so it can
/// move with them). `--shard-size GB` cuts the data files into shards of
/// at most that size instead (`images-00000.u8`, `proprio-00000.f32`, …),
/// for parallel readers and object stores. The same inputs and seed give
/// the same bytes.
///
/// There is one group per scene the sessions hold (scene names are the
/// sessions' own: the paper's four first, in its order, then others by
/// name), each testing on its scene unseen; that needs sessions of at least
/// two scenes. `--split random` makes one group instead, testing on a
/// seeded 20 %, with no unseen scene. The cases are drawn as the authors'
/// reference code draws them (`--cases reference`) or by one shuffle of
/// each class per scene (`--cases shuffled`); each group also lists its
/// unseen scene's samples as recorded (case 0). `--masks` draws the arms
/// with the built-in Baxter and ZED mount, or `--robot FILE` and `--camera
/// FILE`.
#[derive(Debug, clap::Args)]
#[command(mut_arg("robot", |a| a.requires("masks")))]
#[command(mut_arg("camera", |a| a.requires("masks")))]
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
    /// How items are split: `leave-one-scene-out` (one group per scene,
    /// that scene unseen) or `random` (one group, a seeded 80/20 split of
    /// the items, no unseen scene).
    #[arg(long, value_enum, default_value_t = SplitArg::LeaveOneSceneOut)]
    split: SplitArg,
    /// How the confounding cases are drawn: `reference` (the authors'
    /// code: per group, pools of the unseen scene's samples and of the
    /// others' split 80/20, one permutation shared by both classes in each)
    /// or `shuffled` (per scene, one shuffle of each class; the items then
    /// split into the groups).
    #[arg(long, value_enum, default_value_t = CasesArg::Reference)]
    cases: CasesArg,
    /// Where each sample's label comes from: `frame` (its own, from the
    /// label sidecar) or `session` (the class the session was recorded as,
    /// `record --class`; no sidecar needed).
    #[arg(long, value_enum, default_value_t = LabelsArg::Frame)]
    labels: LabelsArg,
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
    /// Let confounding pairs take their partner from another scene (with
    /// `--cases shuffled`).
    #[arg(long)]
    cross_scene_pairs: bool,
    /// Also build case 5: a self image with self proprioception of another pose (environment).
    #[arg(long)]
    case5: bool,
    /// Also store each sample's arm silhouette from the kinematics
    /// (`masks.u8`, one byte a pixel), for `train --paste`.
    #[arg(long)]
    masks: bool,
    /// Cut the data files into shards of at most this many gigabytes
    /// (decimal: 0.5 is 500,000,000 bytes) each, a shard's images,
    /// proprioception and masks together; without it, single files.
    #[arg(long, value_name = "GB", value_parser = parse_shard_size, allow_negative_numbers = true)]
    shard_size: Option<u64>,
    // The robot and camera the masks are drawn with.
    #[command(flatten, next_help_heading = "With --masks: the robot and camera")]
    setup: SetupArgs,
}

/// `--shard-size GB` in bytes: a finite number of gigabytes above zero,
/// at least one byte.
fn parse_shard_size(text: &str) -> Result<u64, String> {
    let gigabytes: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("{text:?} is not a number of gigabytes (e.g. 0.5 or 2)"))?;
    if !gigabytes.is_finite() || gigabytes <= 0.0 {
        return Err(format!(
            "a shard size is a number of gigabytes above 0 (e.g. 0.5 or 2), not {text}"
        ));
    }
    // Saturating: a size beyond any disk is one shard.
    let bytes = (gigabytes * 1e9).round() as u64;
    if bytes == 0 {
        return Err(format!(
            "{text} GB is less than a byte; give a shard size in gigabytes (e.g. 0.5 or 2)"
        ));
    }
    Ok(bytes)
}

/// How `dataset` splits the items, as `--split` takes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum SplitArg {
    /// One group per scene, testing on that scene unseen.
    LeaveOneSceneOut,
    /// One group: a seeded 80/20 split of the items.
    Random,
}

impl From<SplitArg> for Split {
    fn from(s: SplitArg) -> Self {
        match s {
            SplitArg::LeaveOneSceneOut => Self::LeaveOneSceneOut,
            SplitArg::Random => Self::Random,
        }
    }
}

/// How `dataset` draws the cases, as `--cases` takes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum CasesArg {
    /// The authors' reference code's mechanics.
    Reference,
    /// One shuffle of each class per scene.
    Shuffled,
}

impl From<CasesArg> for Cases {
    fn from(c: CasesArg) -> Self {
        match c {
            CasesArg::Reference => Self::Reference,
            CasesArg::Shuffled => Self::Shuffled,
        }
    }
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
    if let Some(bytes) = args.shard_size {
        // A shard too small for one sample: a usage error, before any work.
        if let Err(e) = dataset::samples_per_shard(args.size, args.masks, bytes) {
            clap::Error::raw(
                clap::error::ErrorKind::ValueValidation,
                format!("invalid value for '--shard-size <GB>': {e}\n"),
            )
            .exit();
        }
    }
    let setup = if args.masks {
        Some(args.setup.load()?)
    } else {
        None
    };
    let config = DatasetConfig {
        split: args.split.into(),
        cases: args.cases.into(),
        labels: args.labels.into(),
        setup,
        size: args.size,
        seed: args.seed,
        stationary_max_speed: args.stationary,
        min_confidence: args.min_confidence,
        cross_scene_pairs: args.cross_scene_pairs,
        case5: args.case5,
        masks: args.masks,
        shard_bytes: args.shard_size,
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
    if !manifest.shards.is_empty() {
        println!("  {} shards", manifest.shards.len());
    }
    for (scene, cases) in &manifest.statistics {
        let cells: Vec<String> = cases.iter().map(|(c, n)| format!("{c} {n}")).collect();
        println!("  {scene}: {}", cells.join(", "));
    }
    for g in &manifest.groups {
        let tested = if g.test_scene.is_empty() {
            "random split, no unseen scene".to_owned()
        } else {
            format!("unseen {}", g.test_scene)
        };
        println!(
            "  group {} ({tested}): {} train, {} validation, {} test, {} unpaired",
            g.number,
            g.train.len(),
            g.validation.len(),
            g.test.len(),
            g.unpaired.len()
        );
    }
    Ok(ExitCode::SUCCESS)
}
