//! `selfsense experiment`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use selfsense::commands::args::SetupArgs;
use selfsense_model::config::{Inputs, Recipe, TrainConfig};
use selfsense_model::experiment::{Observer, Protocol, Row, Selection, run_protocol};
use selfsense_model::train::{RunOptions, TrainReport};

use super::train::{RecipeArg, TrainArgs, train_with_progress};
use selfsense::{eprintln, print, println};

/// `selfsense experiment dataset/ -o exp/ --recipe paper,selfsense --epochs 4`: the
/// leave-one-scene-out protocol — for each group train, then evaluate on
/// the unseen scene — for every recipe given, measured on the same items as
/// the trivial baselines ("always environment" and the kinematic rule),
/// with saliency for every case and the final-layer mutual information
/// beside its null, as `exp/report.md` and `exp/results.json`.
///
/// Training options given with it (e.g. `--epochs 4`) override every
/// recipe's settings, and the report names each override. `--ablations`
/// adds the first recipe with the image only and with the proprioception
/// only. `--select-on training-scenes` adds a row whose recipe is chosen,
/// per group, among `--candidates` on nested folds of that group's
/// training scenes, without reading the unseen scene. `--seeds 3` trains
/// every row with 3 seeds (`--seed` and the next two) and reports each
/// figure's mean ± standard deviation and minimum over them.
#[derive(Debug, clap::Args)]
#[expect(
    clippy::struct_excessive_bools,
    reason = "independent command-line switches"
)]
pub struct Args {
    /// A dataset built by `selfsense dataset` (leave-one-scene-out).
    dataset: PathBuf,
    /// Output directory: `ROW/groupN/` runs (the first seed's),
    /// `ROW/seedS/groupN/` (every other seed's), `ROW/saliency/`,
    /// `ROW/mi/`, `selection/`, `report.md`, `results.json`.
    #[arg(short, long)]
    output: PathBuf,
    /// Train every row with this many seeds: `--seed`, then the next ones.
    /// The report gives each figure's mean ± sample standard deviation and
    /// minimum over them; saliency and mutual information come from the
    /// first seed's runs, and the other seeds' weights are removed once
    /// scored. `--select-on` chooses once, with the first seed.
    #[arg(long, default_value_t = 1, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
    seeds: usize,
    /// The recipes to train, in table order (comma-separated or repeated):
    /// `paper`, `reference-code`, `selfsense-no-mask`, `selfsense`
    /// (docs/experiment.md lists each one's settings).
    #[arg(long, value_enum, value_delimiter = ',', default_value = "paper")]
    recipe: Vec<RecipeArg>,
    /// Measure only the baselines (no training): the floor of a dataset's
    /// test items before any recipe runs.
    #[arg(long, conflicts_with_all = ["recipe", "ablations", "select_on"])]
    baselines_only: bool,
    /// Also train the first recipe with the image only and with the
    /// proprioception only (each zeroed at training and at test).
    #[arg(long)]
    ablations: bool,
    /// Add a row whose recipe is chosen on the training scenes only.
    #[arg(long, value_enum)]
    select_on: Option<SelectOn>,
    /// The recipes `--select-on` chooses among.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "paper,reference-code,selfsense-no-mask",
        requires = "select_on"
    )]
    candidates: Vec<RecipeArg>,
    /// Epochs of each nested run of `--select-on` (default: the candidate's).
    #[arg(long, requires = "select_on")]
    select_epochs: Option<usize>,
    /// Saliency figures per case and group.
    #[arg(long, default_value_t = 2)]
    saliency: usize,
    /// Also evaluate each group after re-estimating its batch-norm
    /// statistics from the unseen scene's other footage, labels unread
    /// (test-time adaptation, as `eval --adapt-bn`; beyond the paper). The
    /// report gives both figures.
    #[arg(long)]
    adapt_bn: bool,
    /// Continue an experiment stopped part-way in `-o`: each run it
    /// finished is read back from its `scores.json` (refused if its
    /// settings or the dataset differ), and a run it had started is moved
    /// aside to `groupN.interrupted` and trained again from the start, so
    /// the figures are those of an uninterrupted experiment.
    #[arg(long)]
    resume: bool,
    /// The robot and camera mount the kinematic rule projects with.
    #[command(flatten)]
    setup: SetupArgs,
    #[command(flatten)]
    train: TrainArgs,
}

/// `--select-on`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SelectOn {
    /// Nested leave-one-scene-out folds inside each group's training scenes.
    TrainingScenes,
}

/// Trains with a progress bar on stderr and says each result there.
pub struct Terminal;

impl Observer for Terminal {
    fn train(
        &mut self,
        dataset: &std::path::Path,
        run_dir: &std::path::Path,
        config: &TrainConfig,
        options: &RunOptions,
        label: &str,
    ) -> selfsense_model::Result<TrainReport> {
        train_with_progress(dataset, run_dir, config, options, label)
    }

    fn say(&mut self, line: &str) {
        eprintln!("{line}");
    }
}

/// The rows `args` asks for.
fn rows(args: &Args) -> anyhow::Result<Vec<Row>> {
    let mut rows = Vec::new();
    if args.baselines_only {
        return Ok(rows);
    }
    let mut seen = std::collections::HashSet::new();
    for &recipe in &args.recipe {
        anyhow::ensure!(
            seen.insert(recipe),
            "--recipe names {:?} twice; give each recipe once",
            Recipe::from(recipe).name()
        );
        let config = args.train.config_for(recipe.into(), 1)?;
        anyhow::ensure!(
            config.inputs == Inputs::Both,
            "--inputs is for `selfsense train`; an experiment's ablations come from --ablations"
        );
        rows.push(Row::recipe(config));
    }
    if args.ablations {
        let first = rows
            .first()
            .map(|r| r.config.clone())
            .ok_or_else(|| anyhow::anyhow!("--ablations needs a recipe"))?;
        // Ablations first: image only, then proprioception only.
        let ablations = [Inputs::ImageOnly, Inputs::ProprioOnly].map(|inputs| {
            Row::recipe(TrainConfig {
                inputs,
                ..first.clone()
            })
        });
        rows.splice(0..0, ablations);
    }
    Ok(rows)
}

/// Runs `selfsense experiment`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let selection = match args.select_on {
        None => None,
        Some(SelectOn::TrainingScenes) => {
            let candidates = args
                .candidates
                .iter()
                .map(|&r| args.train.config_for(r.into(), 1).map(Row::recipe))
                .collect::<anyhow::Result<Vec<_>>>()?;
            anyhow::ensure!(
                !candidates.is_empty(),
                "--candidates needs at least one recipe"
            );
            if let Some(e) = args.select_epochs {
                anyhow::ensure!(e > 0, "--select-epochs must be at least 1");
            }
            Some(Selection {
                name: "chosen-on-training-scenes".to_owned(),
                candidates,
                epochs: args.select_epochs,
            })
        }
    };
    let setup = match (&args.setup.robot, &args.setup.camera) {
        (None, None) => None,
        _ => Some(args.setup.load()?),
    };
    let protocol = Protocol {
        dataset: &args.dataset,
        output: &args.output,
        rows: rows(args)?,
        selection,
        seeds: args.seeds,
        saliency_per_case: args.saliency,
        adapt_bn: args.adapt_bn,
        options: args.train.options(false),
        setup,
        resume: args.resume,
    };
    check_space(&protocol)?;
    let (md, _) = run_protocol(&protocol, &mut Terminal)?;
    print!("{md}");
    println!("\nreport: {}", args.output.join("report.md").display());
    Ok(ExitCode::SUCCESS)
}

/// Refuses to start an experiment whose weights would fill the output's
/// disk part-way through: a long run that stops at its last group loses
/// every figure it had measured.
fn check_space(protocol: &Protocol<'_>) -> anyhow::Result<()> {
    let groups = selfsense_labeler::dataset::DatasetReader::open(protocol.dataset)?
        .manifest()
        .groups
        .len();
    // Weights already there (a resumed experiment's) are part of the total.
    let needed = protocol
        .weight_bytes(groups)
        .saturating_sub(weights_in(protocol.output));
    // The nearest directory that exists holds the output once made.
    let dir = protocol
        .output
        .ancestors()
        .map(|d| {
            if d.as_os_str().is_empty() {
                Path::new(".")
            } else {
                d
            }
        })
        .find(|d| d.is_dir())
        .unwrap_or(Path::new("."));
    let stat = rustix::fs::statvfs(dir)
        .map_err(|e| anyhow::anyhow!("checking free space on {}: {e}", dir.display()))?;
    let free = stat.f_bavail.saturating_mul(stat.f_frsize);
    anyhow::ensure!(
        free >= needed,
        "the experiment keeps about {:.1} GB of checkpoints in {} ({} groups: `best` and `last` of each row's first seed) and that disk has {:.1} GB free; free some space or give -o a directory on a roomier disk, then rerun",
        needed as f64 / 1e9,
        protocol.output.display(),
        groups,
        free as f64 / 1e9
    );
    Ok(())
}

/// Bytes of the `.safetensors` files under `dir` (none when it is absent).
fn weights_in(dir: &Path) -> u64 {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    entries
        .flatten()
        .map(|e| {
            let path = e.path();
            match e.file_type() {
                Ok(t) if t.is_dir() => weights_in(&path),
                Ok(t) if t.is_file() && path.extension().is_some_and(|x| x == "safetensors") => {
                    e.metadata().map_or(0, |m| m.len())
                }
                _ => 0,
            }
        })
        .sum()
}
