//! An experiment: the leave-one-scene-out protocol for one or more trained
//! rows (recipes and ablations), measured on the same items as the trivial
//! baselines, with an optional recipe chosen on the training scenes only,
//! saliency for every case, and the final-layer mutual information beside
//! its null; all of it as `report.md` and `results.json`.
//!
//! * Baselines ([`Baseline`]) need no training: "always environment", and
//!   the kinematic rule "self iff the proprioception puts an arm in view"
//!   (the automatic labeller's decision on the item's proprioception,
//!   through each session's recorded camera).
//! * Each [`Row`] is trained on every group and scored on the group's
//!   test items (the unseen scene's confounding cases) and on the unseen
//!   scene's samples as recorded (the group's `unpaired` items).
//! * A [`Selection`] picks, for each group, the candidate recipe with the
//!   best mean balanced accuracy over nested leave-one-scene-out folds of
//!   that group's training scenes: the unseen scene is never read.
//! * Every trained row runs once per seed ([`Protocol::seeds`]: the row's
//!   seed, then the next ones), and the report gives each figure's mean,
//!   sample standard deviation and minimum over the seeds ([`spread`]).
//!   The first seed's runs are the row's own (`ROW/groupN/`, with their
//!   weights, saliency and mutual information); every other seed's are in
//!   `ROW/seedS/groupN/`, their weights removed once scored.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use serde::Serialize;

use selfsense_body::rng::Rng;
use selfsense_labeler::dataset::{DatasetReader, Group};

use crate::checkpoint::Model;
use crate::config::{Inputs, Recipe, TrainConfig};
use crate::error::{Error, Result};
use crate::eval::{Confusion, Prediction, Split, case_description, evaluate, predict, tally};
use crate::figures;
use crate::train::{RunOptions, TrainReport};
use resume::Resume;

pub mod resume;
pub mod spread;

pub use spread::{GroupSpread, RowSpread, SeedScores, Spread};

/// The paper's unseen-scene accuracies (Table I), groups 1–4.
pub const PAPER_ACCURACY: [f64; 4] = [88.1, 90.0, 82.1, 94.7];
/// Their mean.
pub const PAPER_MEAN: f64 = 88.7;
/// The image side the paper trains at.
pub const PAPER_IMAGE_SIZE: u32 = 224;
/// Batch of the batch-norm adaptation (`--adapt-bn`).
pub const ADAPT_BATCH: usize = 64;
/// Test items evaluated per batch.
const EVAL_BATCH: usize = 64;
/// Share of a nested fold's training items kept to validate on.
const NESTED_VALIDATION: f64 = 0.2;

/// One trained row of the table.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// Its directory under the output and its key in `results.json`.
    pub name: String,
    /// What it is, for the table.
    pub description: String,
    /// Its settings (the group is set per group).
    pub config: TrainConfig,
}

impl Row {
    /// A recipe's row, with `config` (the recipe's settings and any
    /// overrides).
    #[must_use]
    pub fn recipe(config: TrainConfig) -> Self {
        let recipe = config.recipe;
        let description = match recipe {
            Recipe::Paper => "paper recipe".to_owned(),
            Recipe::ReferenceCode => "reference-code recipe".to_owned(),
            Recipe::SelfsenseNoMask => {
                "selfsense-no-mask recipe (beyond the paper: crops, balance, scene batches)"
                    .to_owned()
            }
            Recipe::Selfsense => {
                "selfsense recipe (beyond the paper: the kinematic forward model as a mask plane, paste, jitter)"
                    .to_owned()
            }
        };
        let name = match config.inputs {
            Inputs::Both => recipe.name().to_owned(),
            Inputs::ImageOnly => format!("{}-image-only", recipe.name()),
            Inputs::ProprioOnly => format!("{}-proprio-only", recipe.name()),
        };
        let description = match config.inputs {
            Inputs::Both => description,
            Inputs::ImageOnly => format!("image only ({description}, proprioception zeroed)"),
            Inputs::ProprioOnly => format!("proprioception only ({description}, image zeroed)"),
        };
        Self {
            name,
            description,
            config,
        }
    }
}

/// A row whose recipe is chosen, group by group, on the training scenes.
#[derive(Debug, Clone, PartialEq)]
pub struct Selection {
    /// The row's name.
    pub name: String,
    /// The candidates.
    pub candidates: Vec<Row>,
    /// Epochs of each nested run (`None`: each candidate's own).
    pub epochs: Option<usize>,
}

/// One run of an experiment.
pub struct Protocol<'a> {
    /// A dataset with leave-one-scene-out groups.
    pub dataset: &'a Path,
    /// Where each row's `ROW/groupN/`, `ROW/seedS/groupN/`,
    /// `ROW/saliency/`, `ROW/mi/`, `selection/`, `report.md` and
    /// `results.json` go.
    pub output: &'a Path,
    /// The trained rows, in table order.
    pub rows: Vec<Row>,
    /// A row chosen on the training scenes, placed after the fixed rows
    /// without the mask.
    pub selection: Option<Selection>,
    /// Seeds each trained row runs with (at least 1): the row's own seed
    /// `s`, then `s + 1`, …, `s + seeds − 1`. The selection's choice is
    /// made once, with the first seed.
    pub seeds: usize,
    /// Saliency figures per case and group (the first seed's runs).
    pub saliency_per_case: usize,
    /// Also evaluate each group with its batch-norm statistics re-estimated
    /// from the unseen scene's other footage (beyond the paper).
    pub adapt_bn: bool,
    /// Device and checkpoint options of every run.
    pub options: RunOptions,
    /// The robot and camera mount of the kinematic rule; the built-in
    /// Baxter and ZED when `None`.
    pub setup: Option<Arc<selfsense_body::Setup>>,
    /// Continue an experiment stopped part-way in `output`: read each run
    /// it finished back from its `scores.json` (see [`resume`]).
    pub resume: bool,
}

impl Protocol<'_> {
    /// Bytes of weights the experiment leaves in `output` for a dataset of
    /// `groups` groups: `best` and `last` of every row's first-seed run and
    /// of the chosen row, plus one run's worth while a run that is later
    /// removed (a nested fold, another seed) is written.
    #[must_use]
    pub fn weight_bytes(&self, groups: usize) -> u64 {
        let run = |c: &TrainConfig| {
            2 * crate::net::weight_bytes(c.arch, if c.proprio_mask { 4 } else { 3 })
        };
        let mut kept: u64 = self.rows.iter().map(|r| run(&r.config)).sum();
        let mut largest = self.rows.iter().map(|r| run(&r.config)).max().unwrap_or(0);
        if let Some(s) = &self.selection {
            let chosen = s
                .candidates
                .iter()
                .map(|r| run(&r.config))
                .max()
                .unwrap_or(0);
            kept += chosen;
            largest = largest.max(chosen);
        }
        kept * groups as u64 + largest
    }
}

/// How the protocol trains a group (the caller shows progress) and where
/// it says what it reached.
pub trait Observer {
    /// Trains `config` on `dataset` into `run_dir`; `label` names the run.
    ///
    /// # Errors
    /// Training fails.
    fn train(
        &mut self,
        dataset: &Path,
        run_dir: &Path,
        config: &TrainConfig,
        options: &RunOptions,
        label: &str,
    ) -> Result<TrainReport>;
    /// One line of progress.
    fn say(&mut self, line: &str);
}

/// One group's figures for one row.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct GroupScores {
    /// Group number.
    pub group: u8,
    /// Its unseen scene.
    pub scene: String,
    /// The test items (the unseen scene's confounding cases).
    pub test: Confusion,
    /// The test items per case.
    pub cases: BTreeMap<String, Confusion>,
    /// The unseen scene's samples as recorded; `None` for a dataset that
    /// does not list them.
    pub unpaired: Option<Confusion>,
    /// Training seconds (0 for a baseline).
    pub train_secs: f64,
    /// Best epoch's validation accuracy (trained rows).
    pub validation_accuracy: Option<f64>,
    /// With the batch norm adapted to the unseen scene (`--adapt-bn`).
    pub adapted: Option<Confusion>,
    /// Per case, adapted.
    pub adapted_cases: Option<BTreeMap<String, Confusion>>,
    /// The recipe chosen for this group (a selected row).
    pub chosen: Option<String>,
}

/// One row of the table: a baseline or a trained row.
#[derive(Debug, Clone, Serialize)]
pub struct RowResult {
    /// Its name.
    pub name: String,
    /// What it is.
    pub description: String,
    /// Its settings (trained rows; the first group's for a selected row),
    /// with the first seed.
    pub config: Option<TrainConfig>,
    /// Settings that differ from its recipe's.
    pub overrides: Vec<String>,
    /// Per group (a trained row's: its first seed's runs).
    pub groups: Vec<GroupScores>,
    /// Every seed's runs, the first included (trained rows; empty for a
    /// baseline, which is deterministic).
    pub seeds: Vec<SeedScores>,
    /// The figures over the seeds (trained rows).
    pub spread: Option<RowSpread>,
    /// The MI section's Markdown (trained rows).
    #[serde(skip)]
    pub mi_markdown: Option<String>,
    /// The saliency index's Markdown (trained rows).
    #[serde(skip)]
    pub saliency_markdown: Option<String>,
}

impl RowResult {
    /// The mean over groups of `f`.
    fn mean(&self, f: impl Fn(&GroupScores) -> Option<f64>) -> Option<f64> {
        spread::mean_over_groups(&self.groups, f)
    }

    /// The lowest per-case accuracy over every group and case (and, with
    /// several seeds, every seed).
    fn lowest_case(&self) -> Option<(f64, String)> {
        let of = |groups: &[GroupScores], seed: Option<u64>| {
            groups
                .iter()
                .flat_map(|g| {
                    g.cases.iter().map(move |(case, c)| {
                        let seed = seed.map_or(String::new(), |s| format!(", seed {s}"));
                        (c.accuracy(), format!("{case}, group {}{seed}", g.group))
                    })
                })
                .collect::<Vec<_>>()
        };
        let all = if self.seeds.len() > 1 {
            self.seeds
                .iter()
                .flat_map(|s| of(&s.groups, Some(s.seed)))
                .collect()
        } else {
            of(&self.groups, None)
        };
        all.into_iter().min_by(|a, b| a.0.total_cmp(&b.0))
    }
}

/// The trivial baselines every table starts with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Baseline {
    /// Always "environment".
    AlwaysEnvironment,
    /// Self iff the item's proprioception puts an arm in view (the
    /// automatic labeller's rule on the proprioception), no learning.
    KinematicRule,
}

/// What one nested fold of a selection reached.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct NestedFold {
    /// The outer group.
    pub group: u8,
    /// The candidate's name.
    pub candidate: String,
    /// The training scene held out.
    pub held_out_scene: String,
    /// Items trained on, validated on and scored.
    pub items: [usize; 3],
    /// Accuracy on the held-out training scene's items.
    pub accuracy: f64,
    /// Balanced accuracy on the same.
    pub balanced_accuracy: f64,
}

/// Everything an experiment measured (`results.json`).
#[derive(Debug, Clone, Serialize)]
pub struct Results {
    /// Every row, baselines first.
    pub rows: Vec<RowResult>,
    /// Every nested fold of the selection.
    pub selection: Vec<NestedFold>,
    /// Seconds in all (this invocation's, with `--resume`).
    pub seconds: f64,
    /// Runs read back from an earlier invocation (`--resume`) instead of
    /// trained; their training seconds are those they took then.
    pub resumed_runs: usize,
}

/// Runs the experiment; returns the report's Markdown (also written to
/// `report.md`) and what it measured (also `results.json`).
///
/// # Errors
/// The dataset cannot be read, has no leave-one-scene-out groups, or a run
/// fails.
pub fn run_protocol(
    protocol: &Protocol<'_>,
    observer: &mut dyn Observer,
) -> Result<(String, Results)> {
    if protocol.seeds == 0 {
        return Err(Error::InvalidArgument(
            "an experiment needs at least one seed; give --seeds 1 or more".to_owned(),
        ));
    }
    let reader = Arc::new(DatasetReader::open(protocol.dataset)?);
    std::fs::create_dir_all(protocol.output)
        .map_err(|e| Error::io("creating the output directory", protocol.output, e))?;
    let started = Instant::now();
    let groups: Vec<u8> = reader.manifest().groups.iter().map(|g| g.number).collect();
    if groups.is_empty() {
        return Err(Error::InvalidArgument(format!(
            "{} has no groups; build it with `selfsense dataset`",
            protocol.dataset.display()
        )));
    }
    let mut resume = Resume::new(
        protocol.dataset,
        protocol.options.pretrained.as_deref(),
        protocol.resume,
    )?;
    let mut rows = vec![
        baseline(&reader, Baseline::AlwaysEnvironment, None)?,
        baseline(&reader, Baseline::KinematicRule, protocol.setup.as_deref())?,
    ];
    for row in &protocol.rows {
        rows.push(trained_row(
            protocol,
            &reader,
            row,
            &groups,
            &mut resume,
            observer,
        )?);
    }
    let mut folds = Vec::new();
    if let Some(selection) = &protocol.selection {
        let (row, nested) = selected_row(
            protocol,
            &reader,
            selection,
            &groups,
            &rows,
            &mut resume,
            observer,
        )?;
        folds = nested;
        // After the last fixed row without the mask.
        let at = rows
            .iter()
            .rposition(|r| r.config.as_ref().is_some_and(|c| !c.proprio_mask))
            .map_or(rows.len(), |i| i + 1);
        rows.insert(at, row);
    }
    if protocol.resume {
        observer.say(&format!(
            "resumed: {} runs read back from their scores, {} unfinished runs trained again (what they had written is kept beside them as *.interrupted)",
            resume.reused,
            resume.restarted.len()
        ));
    }
    let results = Results {
        rows,
        selection: folds,
        seconds: started.elapsed().as_secs_f64(),
        resumed_runs: resume.reused,
    };
    let md = report(protocol, &reader, &results);
    let path = protocol.output.join("report.md");
    std::fs::write(&path, &md).map_err(|e| Error::io("writing the report", &path, e))?;
    let json = serde_json::to_vec_pretty(&results)
        .map_err(|e| Error::InvalidArgument(format!("the results do not serialise: {e}")))?;
    let path = results_path(protocol.output);
    std::fs::write(&path, json).map_err(|e| Error::io("writing the results", &path, e))?;
    Ok((md, results))
}

/// A baseline's predictions (`p_self` 0 or 1) for `items`.
///
/// # Errors
/// An item is outside the dataset, or the kinematic rule cannot project
/// (a session without its camera in the manifest).
pub fn baseline_predictions(
    reader: &DatasetReader,
    items: &[usize],
    baseline: Baseline,
    rule: Option<&mut selfsense_labeler::kinematic::KinematicRule>,
) -> Result<Vec<Prediction>> {
    let m = reader.manifest();
    let mut rule = rule;
    let mut out = Vec::with_capacity(items.len());
    for &i in items {
        let item = crate::data::item(reader, i)?;
        let says_self = match baseline {
            Baseline::AlwaysEnvironment => false,
            Baseline::KinematicRule => {
                let rule = rule.as_deref_mut().ok_or_else(|| {
                    Error::InvalidArgument("the kinematic rule needs its camera model".to_owned())
                })?;
                let session = m.samples.get(item.proprio).map_or(0, |s| s.session);
                rule.self_in_view(session, reader.proprio(item.proprio))?
            }
        };
        out.push(Prediction {
            item: i,
            p_self: if says_self { 1.0 } else { 0.0 },
            label_self: item.tag == selfsense_labeler::Tag::SelfInView,
        });
    }
    Ok(out)
}

fn baseline(
    reader: &DatasetReader,
    which: Baseline,
    setup: Option<&selfsense_body::Setup>,
) -> Result<RowResult> {
    let mut rule = match which {
        Baseline::AlwaysEnvironment => None,
        Baseline::KinematicRule => Some(selfsense_labeler::kinematic::KinematicRule::for_dataset(
            reader, setup,
        )?),
    };
    let mut groups = Vec::new();
    for g in &reader.manifest().groups {
        let predictions = baseline_predictions(reader, &g.test, which, rule.as_mut())?;
        let (test, cases) = tally(reader, &predictions)?;
        let unpaired = if g.unpaired.is_empty() {
            None
        } else {
            let predictions = baseline_predictions(reader, &g.unpaired, which, rule.as_mut())?;
            Some(tally(reader, &predictions)?.0)
        };
        groups.push(GroupScores {
            group: g.number,
            scene: g.test_scene.clone(),
            test,
            cases,
            unpaired,
            train_secs: 0.0,
            validation_accuracy: None,
            adapted: None,
            adapted_cases: None,
            chosen: None,
        });
    }
    let (name, description) = match which {
        Baseline::AlwaysEnvironment => ("always-environment", "always environment (baseline)"),
        Baseline::KinematicRule => (
            "kinematic-rule",
            "kinematic rule: self iff the proprioception puts an arm in view (baseline, no learning)",
        ),
    };
    Ok(RowResult {
        name: name.to_owned(),
        description: description.to_owned(),
        config: None,
        overrides: Vec::new(),
        groups,
        seeds: Vec::new(),
        spread: None,
        mi_markdown: None,
        saliency_markdown: None,
    })
}

/// The seeds of a row whose own seed is `first`: `first`, `first + 1`, …
///
/// # Errors
/// The seeds run past `u64::MAX`.
fn seeds_from(first: u64, count: usize) -> Result<Vec<u64>> {
    (0..count as u64)
        .map(|k| {
            first.checked_add(k).ok_or_else(|| {
                Error::InvalidArgument(format!(
                    "seed {first} and {count} seeds run past the largest seed; give a smaller --seed"
                ))
            })
        })
        .collect()
}

/// The directory of a row's runs with its `index`-th seed `seed`: the
/// row's own for the first, `ROW/seedS/` for the others.
fn seed_dir(row_dir: &Path, index: usize, seed: u64) -> PathBuf {
    if index == 0 {
        row_dir.to_path_buf()
    } else {
        row_dir.join(format!("seed{seed}"))
    }
}

/// The progress label of a row's run: with the seed when there are several.
fn run_label(name: &str, seed: u64, seeds: usize, group: u8, groups: usize) -> String {
    if seeds > 1 {
        format!("{name}, seed {seed}, group {group}/{groups}")
    } else {
        format!("{name}, group {group}/{groups}")
    }
}

/// Trains `config` on group `group` into `run_dir` and scores it.
fn train_and_score(
    protocol: &Protocol<'_>,
    reader: &Arc<DatasetReader>,
    config: &TrainConfig,
    run_dir: &Path,
    label: &str,
    resume: &mut Resume,
    observer: &mut dyn Observer,
) -> Result<GroupScores> {
    let group = config.group;
    let options = &protocol.options;
    if let Some(scores) = resume.finished::<GroupScores>(run_dir, config)? {
        observer.say(&format!(
            "{label}: finished earlier, its figures read back from {}",
            run_dir.join(resume::SCORES_FILE).display()
        ));
        return Ok(scores);
    }
    let t = Instant::now();
    let report = observer.train(protocol.dataset, run_dir, config, options, label)?;
    let train_secs = t.elapsed().as_secs_f64();
    let model = Model::load(run_dir, options.device)?;
    let eval = evaluate(&model, reader, group, Split::Test, EVAL_BATCH)?;
    figures::write_report(&eval, &run_dir.join("eval"))?;
    let g = crate::train::group(reader, group)?;
    let unpaired = if g.unpaired.is_empty() {
        None
    } else {
        let eval = evaluate(&model, reader, group, Split::Unpaired, EVAL_BATCH)?;
        figures::write_report(&eval, &run_dir.join("eval-unpaired"))?;
        Some(eval.overall)
    };
    observer.say(&format!(
        "{label} (unseen {}): {:.1} % on its {} test items, balanced {:.1} %{} ({train_secs:.0} s training)",
        eval.test_scene,
        100.0 * eval.overall.accuracy(),
        eval.overall.total(),
        100.0 * eval.overall.balanced_accuracy(),
        unpaired.map_or(String::new(), |u| format!(
            ", {:.1} % on its samples as recorded",
            100.0 * u.accuracy()
        )),
    ));
    let (adapted, adapted_cases) = if protocol.adapt_bn {
        let mut adapted_model = Model::load(run_dir, options.device)?;
        let samples = crate::eval::adaptation_samples(reader, group, ADAPT_BATCH)?;
        crate::eval::adapt_batch_norm(&mut adapted_model, reader, &samples, ADAPT_BATCH)?;
        let eval = evaluate(&adapted_model, reader, group, Split::Test, EVAL_BATCH)?;
        figures::write_report(&eval, &run_dir.join("eval-adapted"))?;
        observer.say(&format!(
            "{label}, batch norm adapted to the unseen scene: {:.1} %",
            100.0 * eval.overall.accuracy()
        ));
        (Some(eval.overall), Some(eval.cases))
    } else {
        (None, None)
    };
    drop(model);
    let scores = GroupScores {
        group,
        scene: eval.test_scene.clone(),
        test: eval.overall,
        cases: eval.cases,
        unpaired,
        train_secs,
        validation_accuracy: Some(report.best_validation_accuracy),
        adapted,
        adapted_cases,
        chosen: None,
    };
    resume.record(run_dir, config, &scores)?;
    Ok(scores)
}

fn trained_row(
    protocol: &Protocol<'_>,
    reader: &Arc<DatasetReader>,
    row: &Row,
    groups: &[u8],
    resume: &mut Resume,
    observer: &mut dyn Observer,
) -> Result<RowResult> {
    let dir = protocol.output.join(&row.name);
    let mut seeds = Vec::new();
    let mut models = Vec::new();
    let mut saliency_md = String::new();
    for (index, seed) in seeds_from(row.config.seed, protocol.seeds)?
        .into_iter()
        .enumerate()
    {
        let runs = seed_dir(&dir, index, seed);
        let mut scores = Vec::new();
        for &group in groups {
            let config = TrainConfig {
                group,
                seed,
                ..row.config.clone()
            };
            let label = run_label(&row.name, seed, protocol.seeds, group, groups.len());
            let run_dir = runs.join(format!("group{group}"));
            let s = train_and_score(
                protocol, reader, &config, &run_dir, &label, resume, observer,
            )?;
            scores.push(s);
            if index > 0 {
                // Only the first seed's networks are looked into again.
                remove_run_weights(&run_dir)?;
                continue;
            }
            let model = Model::load(&run_dir, protocol.options.device)?;
            let g = crate::train::group(reader, group)?;
            let items = crate::saliency::saliency_items(
                &model,
                reader,
                &g.test,
                protocol.saliency_per_case,
                config.seed,
            )?;
            let entries = figures::write_saliency_figures(
                &model,
                reader,
                &items,
                &figures::SaliencyFigures {
                    methods: &[
                        crate::saliency::Method::Vanilla,
                        crate::saliency::Method::Guided,
                    ],
                    target: crate::saliency::Target::Predicted,
                    opacity: 0.5,
                },
                &dir.join("saliency").join(format!("group{group}")),
            )?;
            let mut by_case: BTreeMap<u8, usize> = BTreeMap::new();
            for e in &entries {
                *by_case.entry(e.case).or_default() += 1;
            }
            let cases: Vec<String> = by_case
                .iter()
                .map(|(case, n)| format!("case {case} ×{n}"))
                .collect();
            let _ = writeln!(
                saliency_md,
                "- group {group}: [`{0}/saliency/group{group}/saliency.md`]({0}/saliency/group{group}/saliency.md), {1} items ({2}; {3} environment items the network calls self)",
                row.name,
                entries.len(),
                cases.join(", "),
                entries.iter().filter(|e| e.false_positive()).count()
            );
            models.push(model);
        }
        seeds.push(SeedScores {
            seed,
            groups: scores,
        });
    }
    let names: Vec<String> = groups.iter().map(|g| format!("group {g}")).collect();
    let (mi, _) = figures::mi_table(&models, &names, &dir.join("mi"))?;
    Ok(RowResult {
        name: row.name.clone(),
        description: row.description.clone(),
        config: Some(row.config.clone()),
        overrides: overrides(&row.config, reader.manifest().size),
        groups: seeds.first().map(|s| s.groups.clone()).unwrap_or_default(),
        spread: RowSpread::of(&seeds),
        seeds,
        mi_markdown: Some(mi),
        saliency_markdown: Some(saliency_md),
    })
}

/// A config's overrides of its recipe, with the image size when it is not
/// the paper's.
fn overrides(config: &TrainConfig, size: u32) -> Vec<String> {
    let mut out = Vec::new();
    if size != PAPER_IMAGE_SIZE {
        out.push(format!(
            "image size {size}² (recipe: {PAPER_IMAGE_SIZE}²; the dataset's)"
        ));
    }
    out.extend(config.overrides());
    out
}

/// The scene of sample `s`.
fn scene_of(reader: &DatasetReader, sample: usize) -> &str {
    let m = reader.manifest();
    m.samples
        .get(sample)
        .and_then(|s| m.sessions.get(s.session))
        .map_or("", |s| s.scene.as_str())
}

/// The nested folds of group `g`: for each of its training scenes, the
/// group's training and validation items of the other training scenes
/// (image and proprioception both) to train and validate on, and the items
/// of that scene alone (image and proprioception both) to score. Items
/// that mix the held-out scene with another are left out of both.
///
/// # Errors
/// The group has fewer than two training scenes.
pub fn nested_folds(reader: &DatasetReader, g: &Group, seed: u64) -> Result<Vec<Group>> {
    let m = reader.manifest();
    let pool: Vec<usize> = g.train.iter().chain(&g.validation).copied().collect();
    let scenes_of = |i: usize| {
        let item = &m.items[i];
        (scene_of(reader, item.image), scene_of(reader, item.proprio))
    };
    let scenes = selfsense_labeler::dataset::group_order(
        pool.iter()
            .flat_map(|&i| {
                let (a, b) = scenes_of(i);
                [a, b]
            })
            .filter(|s| *s != g.test_scene),
    );
    if scenes.len() < 2 {
        return Err(Error::InvalidArgument(format!(
            "group {} trains on {} scene(s), and choosing a recipe on the training scenes needs at least two; record more scenes or leave out --select-on",
            g.number,
            scenes.len()
        )));
    }
    let mut rng = Rng::new(seed, 0x0E57 + u64::from(g.number));
    let mut folds = Vec::new();
    for held_out in &scenes {
        let test: Vec<usize> = pool
            .iter()
            .copied()
            .filter(|&i| scenes_of(i) == (held_out.as_str(), held_out.as_str()))
            .collect();
        let mut rest: Vec<usize> = pool
            .iter()
            .copied()
            .filter(|&i| {
                let (a, b) = scenes_of(i);
                a != held_out && b != held_out
            })
            .collect();
        rest.sort_unstable();
        selfsense_labeler::dataset::shuffle(&mut rest, &mut rng);
        let n_val = (rest.len() as f64 * NESTED_VALIDATION).round() as usize;
        let validation = rest[..n_val].to_vec();
        let train = rest[n_val..].to_vec();
        folds.push(Group {
            number: g.number,
            test_scene: held_out.clone(),
            train,
            validation,
            test,
            ..g.clone()
        });
    }
    Ok(folds)
}

fn selected_row(
    protocol: &Protocol<'_>,
    reader: &Arc<DatasetReader>,
    selection: &Selection,
    groups: &[u8],
    fixed: &[RowResult],
    resume: &mut Resume,
    observer: &mut dyn Observer,
) -> Result<(RowResult, Vec<NestedFold>)> {
    if selection.candidates.is_empty() {
        return Err(Error::InvalidArgument(
            "choosing a recipe needs at least one candidate".to_owned(),
        ));
    }
    let dir = protocol.output.join("selection");
    let mut nested = Vec::new();
    let mut first_config = None;
    let seeds = seeds_from(selection.candidates[0].config.seed, protocol.seeds)?;
    let mut per_seed: Vec<Vec<GroupScores>> = vec![Vec::new(); seeds.len()];
    for &group in groups {
        let g = crate::train::group(reader, group)?;
        let folds = nested_folds(reader, g, selection.candidates[0].config.seed)?;
        let mut best: Option<(f64, &Row)> = None;
        for candidate in &selection.candidates {
            let mut sum = 0.0;
            for fold in &folds {
                let config = TrainConfig {
                    group,
                    epochs: selection.epochs.unwrap_or(candidate.config.epochs),
                    ..candidate.config.clone()
                };
                let run_dir = dir
                    .join(format!("group{group}"))
                    .join(&candidate.name)
                    .join(&fold.test_scene);
                let options = RunOptions {
                    items: Some(fold.clone()),
                    ..protocol.options.clone()
                };
                let label = format!(
                    "choosing, group {group}: {} without {}",
                    candidate.name, fold.test_scene
                );
                let scored = if let Some(done) = resume.finished::<NestedFold>(&run_dir, &config)? {
                    observer.say(&format!(
                        "{label}: finished earlier, balanced {:.1} % read back",
                        100.0 * done.balanced_accuracy
                    ));
                    done
                } else {
                    observer.train(protocol.dataset, &run_dir, &config, &options, &label)?;
                    let model = Model::load(&run_dir, options.device)?;
                    let (predictions, _) = predict(&model, reader, &fold.test, EVAL_BATCH)?;
                    drop(model);
                    let (c, _) = tally(reader, &predictions)?;
                    remove_run_weights(&run_dir)?;
                    observer.say(&format!(
                        "{label}: balanced {:.1} % on {} items",
                        100.0 * c.balanced_accuracy(),
                        c.total()
                    ));
                    let done = NestedFold {
                        group,
                        candidate: candidate.name.clone(),
                        held_out_scene: fold.test_scene.clone(),
                        items: [fold.train.len(), fold.validation.len(), fold.test.len()],
                        accuracy: c.accuracy(),
                        balanced_accuracy: c.balanced_accuracy(),
                    };
                    resume.record(&run_dir, &config, &done)?;
                    done
                };
                sum += scored.balanced_accuracy;
                nested.push(scored);
            }
            let mean = sum / folds.len() as f64;
            if best.is_none_or(|(b, _)| mean > b) {
                best = Some((mean, candidate));
            }
        }
        let Some((_, chosen)) = best else {
            continue;
        };
        first_config.get_or_insert_with(|| chosen.config.clone());
        for (index, &seed) in seeds.iter().enumerate() {
            // A fixed row trained the same settings already: its figures
            // with this seed.
            let same = fixed.iter().find_map(|r| {
                (r.config.as_ref() == Some(&chosen.config))
                    .then(|| r.seeds.get(index))
                    .flatten()
                    .and_then(|s| s.groups.iter().find(|s| s.group == group))
            });
            let mut s = if let Some(s) = same {
                s.clone()
            } else {
                let config = TrainConfig {
                    group,
                    seed,
                    ..chosen.config.clone()
                };
                let label = run_label(
                    &format!("{} ({})", selection.name, chosen.name),
                    seed,
                    protocol.seeds,
                    group,
                    groups.len(),
                );
                let run_dir = seed_dir(&protocol.output.join(&selection.name), index, seed)
                    .join(format!("group{group}"));
                let s = train_and_score(
                    protocol, reader, &config, &run_dir, &label, resume, observer,
                )?;
                if index > 0 {
                    remove_run_weights(&run_dir)?;
                }
                s
            };
            s.chosen = Some(chosen.name.clone());
            if let Some(scores) = per_seed.get_mut(index) {
                scores.push(s);
            }
        }
        observer.say(&format!(
            "group {group}: {} chosen on the training scenes",
            chosen.name
        ));
    }
    let names: Vec<&str> = selection
        .candidates
        .iter()
        .map(|c| c.name.as_str())
        .collect();
    let seeds: Vec<SeedScores> = seeds
        .into_iter()
        .zip(per_seed)
        .map(|(seed, groups)| SeedScores { seed, groups })
        .collect();
    Ok((
        RowResult {
            name: selection.name.clone(),
            description: format!(
                "best without the mask, chosen per group on its training scenes among {}",
                names.join(", ")
            ),
            overrides: first_config
                .as_ref()
                .map(|c| overrides(c, reader.manifest().size))
                .unwrap_or_default(),
            config: first_config,
            groups: seeds.first().map(|s| s.groups.clone()).unwrap_or_default(),
            spread: RowSpread::of(&seeds),
            seeds,
            mi_markdown: None,
            saliency_markdown: None,
        },
        nested,
    ))
}

/// Removes the weights a run wrote (each checkpoint is the size of the
/// network, and a selection trains many nested folds, an experiment of
/// several seeds many runs): a nested fold, or a run of a seed after the
/// first, is scored once and never loaded again. Its log, curves,
/// evaluations and checkpoint descriptions stay.
fn remove_run_weights(run_dir: &Path) -> Result<()> {
    let entries = std::fs::read_dir(run_dir).map_err(|e| Error::io("list", run_dir, e))?;
    for entry in entries {
        let path = entry.map_err(|e| Error::io("list", run_dir, e))?.path();
        if path.extension().is_some_and(|x| x == "safetensors") {
            std::fs::remove_file(&path).map_err(|e| Error::io("remove", &path, e))?;
        }
    }
    Ok(())
}

fn pct(v: f64) -> String {
    format!("{:.1} %", 100.0 * v)
}

/// "random, 64² RGB" / "ImageNet, 64² RGB + mask".
fn init_and_input(config: &TrainConfig, options: &RunOptions, size: u32) -> String {
    format!(
        "{}, {size}² {}",
        if options.pretrained.is_some() {
            "ImageNet"
        } else {
            "random"
        },
        match (config.inputs, config.proprio_mask) {
            (Inputs::ProprioOnly, _) => "proprioception only",
            (Inputs::ImageOnly, true) => "RGB + mask, no proprioception",
            (Inputs::ImageOnly, false) => "RGB, no proprioception",
            (Inputs::Both, true) => "RGB + mask + proprioception",
            (Inputs::Both, false) => "RGB + proprioception",
        }
    )
}

/// Whether the run is the paper's protocol: one paper-recipe row without
/// overrides (at the paper's image size), and nothing else trained.
fn is_papers_protocol(protocol: &Protocol<'_>, size: u32) -> bool {
    protocol.selection.is_none()
        && protocol.rows.len() == 1
        && protocol.rows[0].config.recipe == Recipe::Paper
        && overrides(&protocol.rows[0].config, size).is_empty()
        && !protocol.adapt_bn
}

fn report(protocol: &Protocol<'_>, reader: &DatasetReader, results: &Results) -> String {
    let m = reader.manifest();
    let size = m.size;
    let mut s = String::new();
    if is_papers_protocol(protocol, size) {
        s.push_str("# selfsense experiment — the paper's protocol\n\n");
    } else {
        let names: Vec<&str> = protocol.rows.iter().map(|r| r.name.as_str()).collect();
        let _ = writeln!(
            s,
            "# selfsense experiment — leave-one-scene-out: {}{}\n",
            names.join(", "),
            if protocol.selection.is_some() {
                ", and a recipe chosen on the training scenes"
            } else {
                ""
            }
        );
        s.push_str("Not the paper's protocol as it stands: every row's departures from its recipe are listed below it.\n\n");
    }
    let _ = writeln!(
        s,
        "Dataset `{}`: {} samples of {} sessions, {} items, {size}×{size} images, cases built as {}, labels {}. Run on {}, {:.0} s in all.\n",
        protocol.dataset.display(),
        m.samples.len(),
        m.sessions.len(),
        m.items.len(),
        m.cases.description(),
        m.labels.description(),
        crate::runtime_summary_for(protocol.options.device),
        results.seconds
    );
    if results.resumed_runs > 0 {
        let _ = writeln!(
            s,
            "Resumed (`--resume`): {} runs finished by an earlier invocation were read back from their `scores.json`, not trained again; their training seconds are those they took then, and the seconds above are this invocation's. Every run is seeded and starts from nothing, so the figures are those of an uninterrupted experiment.\n",
            results.resumed_runs
        );
    }
    headline(&mut s, protocol, results, size);
    s.push_str("\n## Which figure compares with the paper's\n\nThe paper reports one accuracy per unseen scene (Table I) without saying over which items. Its authors' code scores a 25 % self / 75 % environment mix of cases 1–4 (its active test set), but the same code's comments give case-4 accuracies of 18 % and 28 % in two groups, which cannot average to the paper's 88.1 % over that mix; and its training and validation sizes fit the real, unpaired samples. So the paper's figure is most likely the accuracy on the unseen scene's samples as recorded (the *as recorded* column): inferred, not proven. On the case mix, read every figure against the baselines: \"always environment\" scores 75 %, and so does the kinematic rule, which is right on cases 1–3 and wrong on case 4. Balanced accuracy puts any constant answer at 50 %. On the samples as recorded, with labels from the automatic labeller, the kinematic rule is the labeller's own decision and scores (nearly) 100 %: that column then measures agreement with the labeller, and a network below the rule there has learned less than the rule knows; with labels from people (`--labels session` or a reviewed sidecar) it measures more.\n\nThe simulator's figures are the simulator's: its images, its automatic labels, the kinematic masks and the ground truth come from one kinematic and camera model, so they are upper bounds that say nothing about a real ZED on a real Baxter, and they do not compare with the paper's real-data numbers.\n");
    for row in results.rows.iter().filter(|r| r.config.is_some()) {
        row_section(&mut s, row);
    }
    seed_table(&mut s, results);
    if !results.selection.is_empty() {
        selection_section(&mut s, results);
    }
    s
}

fn headline(s: &mut String, protocol: &Protocol<'_>, results: &Results, size: u32) {
    let groups: Vec<u8> = results
        .rows
        .first()
        .map(|r| r.groups.iter().map(|g| g.group).collect())
        .unwrap_or_default();
    let _ = write!(
        s,
        "## Every row on the same items\n\nEach group's test items are its unseen scene's confounding cases; *as recorded* is the same scene's samples, each with its own proprioception and label. Accuracy on the case mix per group, then its mean, the mean balanced accuracy, the mean accuracy as recorded, and the lowest case.{}\n\n| row | init, input |",
        if protocol.seeds > 1 {
            " A trained row's figures are over its seeds: the mean ± the sample standard deviation, the mean's lowest seed in brackets, and the lowest case of every seed's runs."
        } else {
            ""
        }
    );
    for g in &groups {
        let _ = write!(s, " G{g} |");
    }
    s.push_str(" mean | balanced | as recorded | lowest case |\n|---|---|");
    s.push_str(&"---|".repeat(groups.len() + 4));
    s.push('\n');
    let _ = write!(
        s,
        "| the paper (real ZED + Baxter, Table I) | ImageNet, 224² |"
    );
    for g in &groups {
        match PAPER_ACCURACY.get(usize::from(*g).wrapping_sub(1)) {
            Some(a) => {
                let _ = write!(s, " {a:.1} % |");
            }
            None => s.push_str(" — |"),
        }
    }
    let _ = writeln!(s, " {PAPER_MEAN:.1} % | — | — | — |");
    for row in &results.rows {
        let input = row.config.as_ref().map_or_else(
            || "—".to_owned(),
            |c| init_and_input(c, &protocol.options, size),
        );
        let _ = write!(s, "| {} | {input} |", row.description);
        let lowest = row
            .lowest_case()
            .map_or_else(|| "—".to_owned(), |(a, w)| format!("{} ({w})", pct(a)));
        // Over seeds: a trained row of several.
        if let Some(spread) = row.spread.as_ref().filter(|_| row.seeds.len() > 1) {
            for g in &groups {
                match spread.groups.iter().find(|x| x.group == *g) {
                    Some(x) => {
                        let _ = write!(s, " {} |", x.accuracy.percent());
                    }
                    None => s.push_str(" — |"),
                }
            }
            let _ = writeln!(
                s,
                " **{}** | {} | {} | {lowest} |",
                spread.accuracy.percent_with_min(),
                spread.balanced.percent(),
                spread
                    .recorded
                    .map_or_else(|| "—".to_owned(), |r| r.percent()),
            );
            continue;
        }
        for g in &groups {
            match row.groups.iter().find(|x| x.group == *g) {
                Some(x) => {
                    let _ = write!(s, " {} |", pct(x.test.accuracy()));
                }
                None => s.push_str(" — |"),
            }
        }
        let mean = row.mean(|g| Some(g.test.accuracy()));
        let balanced = row.mean(|g| Some(g.test.balanced_accuracy()));
        let recorded = row.mean(|g| g.unpaired.map(|u| u.accuracy()));
        let _ = writeln!(
            s,
            " **{}** | {} | {} | {lowest} |",
            mean.map_or_else(|| "—".to_owned(), pct),
            balanced.map_or_else(|| "—".to_owned(), pct),
            recorded.map_or_else(|| "—".to_owned(), pct),
        );
    }
    s.push('\n');
    seeds_paragraph(s, protocol, results);
    if results.rows.iter().any(|r| {
        r.config
            .as_ref()
            .is_some_and(|c| c.recipe.beyond_the_paper())
    }) {
        s.push_str("Rows named selfsense go beyond the paper. The `selfsense` recipe gives the network the kinematic forward model (the arms where the proprioception puts them, drawn through the camera model, as a fourth image plane): a different method from the paper's, which wants the network to learn that link. On the simulator that mask comes from the same model as the images and labels.\n");
    }
    if protocol.selection.is_none()
        && results.rows.iter().any(|r| {
            r.config
                .as_ref()
                .is_some_and(|c| c.recipe.beyond_the_paper())
        })
    {
        s.push_str("\nThe selfsense recipes were fixed before this run; they were tuned in earlier work by comparing unseen-scene accuracy on simulator data of this kind, so their figures here are not free of that choice. `--select-on training-scenes` chooses among recipes on the training scenes only.\n");
    }
}

/// What the trained figures are: one run each, or a spread over seeds with
/// each row's headline.
fn seeds_paragraph(s: &mut String, protocol: &Protocol<'_>, results: &Results) {
    let trained: Vec<&RowResult> = results.rows.iter().filter(|r| r.config.is_some()).collect();
    let Some(first) = trained.first() else {
        return;
    };
    let seeds: Vec<u64> = first.seeds.iter().map(|x| x.seed).collect();
    if protocol.seeds <= 1 {
        let _ = writeln!(
            s,
            "Each trained figure is one run of a noisy process: one seed ({}) per row and group, and a run with another seed can land several points away (a single group or case further). `selfsense experiment --seeds N` trains every row with N seeds and gives each figure's mean ± standard deviation and its minimum.",
            seeds.first().map_or_else(|| "—".to_owned(), u64::to_string)
        );
        return;
    }
    let _ = writeln!(
        s,
        "Every trained row ran with {} seeds ({}): each figure is the mean over the seeds ± their sample standard deviation (n − 1), with the lowest seed's figure as *min*; the baselines are deterministic and ran once. Over the seeds, on the case mix:\n",
        seeds.len(),
        seeds
            .iter()
            .map(u64::to_string)
            .collect::<Vec<_>>()
            .join(", ")
    );
    for row in trained {
        let Some(spread) = &row.spread else {
            continue;
        };
        let _ = writeln!(
            s,
            "- {} (`{}`): {} over {} seeds; balanced {}{}",
            row.description,
            row.name,
            spread.accuracy.percent_with_min(),
            spread.accuracy.n,
            spread.balanced.percent_with_min(),
            spread.recorded.map_or(String::new(), |r| format!(
                "; as recorded {}",
                r.percent_with_min()
            )),
        );
    }
    s.push_str("\nThe seed table (below) gives every seed's figures.\n");
}

/// Every trained row's figures seed by seed, then their mean ± standard
/// deviation and minimum.
fn seed_table(s: &mut String, results: &Results) {
    let trained: Vec<&RowResult> = results
        .rows
        .iter()
        .filter(|r| r.config.is_some() && r.seeds.len() > 1)
        .collect();
    let Some(first) = trained.first() else {
        return;
    };
    let groups: Vec<u8> = first.groups.iter().map(|g| g.group).collect();
    s.push_str("\n## Seed by seed\n\nEach trained row's figures with every seed: accuracy on the case mix per group, its mean over the groups, the mean balanced accuracy and the mean accuracy as recorded; then, over the seeds, their mean ± sample standard deviation (n − 1) and their minimum.\n\n| row | seed |");
    for g in &groups {
        let _ = write!(s, " G{g} |");
    }
    s.push_str(" mean | balanced | as recorded |\n|---|---|");
    s.push_str(&"---|".repeat(groups.len() + 3));
    s.push('\n');
    let or_dash = |v: Option<f64>| v.map_or_else(|| "—".to_owned(), pct);
    for row in trained {
        for seed in &row.seeds {
            let _ = write!(s, "| {} | {} |", row.name, seed.seed);
            for g in &groups {
                let a = seed.groups.iter().find(|x| x.group == *g);
                let _ = write!(s, " {} |", or_dash(a.map(|x| x.test.accuracy())));
            }
            let mean = |f: fn(&GroupScores) -> Option<f64>| {
                or_dash(spread::mean_over_groups(&seed.groups, f))
            };
            let _ = writeln!(
                s,
                " {} | {} | {} |",
                mean(|g| Some(g.test.accuracy())),
                mean(|g| Some(g.test.balanced_accuracy())),
                mean(|g| g.unpaired.map(|u| u.accuracy())),
            );
        }
        let Some(spread) = &row.spread else {
            continue;
        };
        for (what, cell) in [
            ("mean ± std", Spread::percent as fn(&Spread) -> String),
            ("min", |x: &Spread| pct(x.min)),
        ] {
            let _ = write!(s, "| {} | {what} |", row.name);
            for g in &groups {
                let x = spread.groups.iter().find(|x| x.group == *g);
                let _ = write!(
                    s,
                    " {} |",
                    x.map_or_else(|| "—".to_owned(), |x| cell(&x.accuracy))
                );
            }
            let _ = writeln!(
                s,
                " {} | {} | {} |",
                cell(&spread.accuracy),
                cell(&spread.balanced),
                spread
                    .recorded
                    .as_ref()
                    .map_or_else(|| "—".to_owned(), cell),
            );
        }
    }
}

/// A row's figures over its seeds, per group and per case.
fn row_spread_section(s: &mut String, row: &RowResult, spread: &RowSpread) {
    let seeds: Vec<String> = spread.seeds.iter().map(u64::to_string).collect();
    let _ = writeln!(
        s,
        "Over {} seeds ({}), mean ± sample standard deviation (min):\n",
        spread.seeds.len(),
        seeds.join(", ")
    );
    s.push_str(
        "| group | unseen scene | accuracy | balanced | as recorded |\n|---|---|---|---|---|\n",
    );
    for g in &spread.groups {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} |",
            g.group,
            g.scene,
            g.accuracy.percent_with_min(),
            g.balanced.percent_with_min(),
            g.recorded
                .map_or_else(|| "—".to_owned(), |r| r.percent_with_min()),
        );
    }
    let _ = writeln!(
        s,
        "| mean | | **{}** | {} | {} |",
        spread.accuracy.percent_with_min(),
        spread.balanced.percent_with_min(),
        spread
            .recorded
            .map_or_else(|| "—".to_owned(), |r| r.percent_with_min()),
    );
    if let Some(adapted) = &spread.adapted {
        let _ = writeln!(
            s,
            "\nWith the batch norm adapted to the unseen scene (`--adapt-bn`): {} over the seeds.",
            adapted.percent_with_min()
        );
    }
    s.push_str("\nPer case over the seeds (accuracy on the unseen scene; *all groups*: each seed's mean over the groups that have the case):\n\n| case | what |");
    for g in &spread.groups {
        let _ = write!(s, " group {} |", g.group);
    }
    s.push_str(" all groups |\n|---|---|");
    s.push_str(&"---|".repeat(spread.groups.len() + 1));
    s.push('\n');
    for (case, all) in &spread.cases {
        let _ = write!(s, "| {case} | {} |", case_description(case));
        for g in &spread.groups {
            let _ = write!(
                s,
                " {} |",
                g.cases
                    .get(case)
                    .map_or_else(|| "—".to_owned(), Spread::percent_with_min)
            );
        }
        let _ = writeln!(s, " {} |", all.percent_with_min());
    }
    let others: Vec<String> = spread
        .seeds
        .iter()
        .skip(1)
        .map(|seed| format!("`{}/seed{seed}/groupN/`", row.name))
        .collect();
    let first = spread.seeds.first().map_or(0, |x| *x);
    if row.mi_markdown.is_some() {
        let _ = writeln!(
            s,
            "\nSeed {first}'s runs follow (`{}/groupN/`): the confusion matrices, saliency and mutual information are theirs. The other seeds' runs ({}) keep their logs, curves and evaluations; their weights were removed once scored.\n",
            row.name,
            others.join(", ")
        );
    } else {
        // A selected row: its runs are its own or a fixed row's.
        let _ = writeln!(s, "\nSeed {first}'s runs follow.\n");
    }
}

fn row_section(s: &mut String, row: &RowResult) {
    let _ = writeln!(s, "\n## {} (`{}/`)\n", row.description, row.name);
    if let Some(c) = &row.config {
        let _ = writeln!(
            s,
            "Recipe `{}`{}; {} epochs, batch {}, learning rate {}, optimiser {}, {}, flips {}, proprioception {}, inputs {}.\n",
            c.recipe.name(),
            if row.overrides.is_empty() {
                " as it stands".to_owned()
            } else {
                format!(", overridden: {}", row.overrides.join("; "))
            },
            c.epochs,
            c.batch_size,
            c.learning_rate,
            crate::config::kebab(&c.optimiser),
            match row.seeds.len() {
                0 | 1 => format!("seed {}", c.seed),
                n => format!("seeds {}–{}", c.seed, c.seed + n as u64 - 1),
            },
            if c.flip { "on" } else { "off" },
            crate::config::kebab(&c.proprio_input),
            crate::config::kebab(&c.inputs),
        );
    }
    if let Some(spread) = row.spread.as_ref().filter(|_| row.seeds.len() > 1) {
        row_spread_section(s, row, spread);
    }
    s.push_str("| group | unseen scene | test items | accuracy | balanced | as recorded | validation (best epoch) | training s | chosen |\n|---|---|---|---|---|---|---|---|---|\n");
    for g in &row.groups {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {:.0} | {} |",
            g.group,
            g.scene,
            g.test.total(),
            pct(g.test.accuracy()),
            pct(g.test.balanced_accuracy()),
            g.unpaired
                .map_or_else(|| "—".to_owned(), |u| pct(u.accuracy())),
            g.validation_accuracy.map_or_else(|| "—".to_owned(), pct),
            g.train_secs,
            g.chosen.as_deref().unwrap_or("—"),
        );
    }
    s.push_str("\nPer case (accuracy on the unseen scene, items):\n\n");
    let plain: Vec<_> = row.groups.iter().map(|g| (g.group, &g.cases)).collect();
    s.push_str(&case_table(&plain));
    let adapted: Vec<_> = row
        .groups
        .iter()
        .filter_map(|g| g.adapted_cases.as_ref().map(|c| (g.group, c)))
        .collect();
    if !adapted.is_empty() {
        s.push_str("\nWith the batch-norm statistics re-estimated from the unseen scene's other footage (labels unread; `--adapt-bn`, test-time adaptation beyond the paper):\n\n");
        s.push_str(&case_table(&adapted));
    }
    if row.mi_markdown.is_some() || row.saliency_markdown.is_some() {
        let _ = writeln!(
            s,
            "\nConfusion matrices: `{0}/groupN/eval/confusion.png`; training curves: `{0}/groupN/curves.png`.",
            row.name
        );
    }
    if let Some(mi) = &row.mi_markdown {
        s.push_str("\nFinal-layer mutual information between the groups' networks:\n\n");
        s.push_str(mi);
    }
    if let Some(sal) = &row.saliency_markdown {
        s.push_str("\nSaliency:\n\n");
        s.push_str(sal);
    }
}

fn selection_section(s: &mut String, results: &Results) {
    s.push_str("\n## How the recipe was chosen\n\nFor each group, every candidate was trained on nested folds of that group's training scenes (each training scene held out in turn, items mixing it with another scene left out) and scored by balanced accuracy on the held-out training scene; the candidate with the best mean was trained on the whole group. The choice saw only these figures; the unseen scene was not read.\n\n| group | candidate | held-out training scene | train / validation / scored items | accuracy | balanced |\n|---|---|---|---|---|---|\n");
    for f in &results.selection {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} / {} / {} | {} | {} |",
            f.group,
            f.candidate,
            f.held_out_scene,
            f.items[0],
            f.items[1],
            f.items[2],
            pct(f.accuracy),
            pct(f.balanced_accuracy)
        );
    }
}

/// Per-case accuracies, a column per group.
fn case_table(groups: &[(u8, &BTreeMap<String, Confusion>)]) -> String {
    let mut s = String::from("| case | what |");
    for (group, _) in groups {
        let _ = write!(s, " group {group} |");
    }
    s.push_str("\n|---|---|");
    s.push_str(&"---|".repeat(groups.len()));
    s.push('\n');
    let mut cases: Vec<&String> = groups.iter().flat_map(|(_, c)| c.keys()).collect();
    cases.sort();
    cases.dedup();
    for case in cases {
        let _ = write!(s, "| {case} | {} |", case_description(case));
        for (_, by_case) in groups {
            match by_case.get(case) {
                Some(c) => {
                    let _ = write!(s, " {} ({}) |", pct(c.accuracy()), c.total());
                }
                None => s.push_str(" — |"),
            }
        }
        s.push('\n');
    }
    s
}

/// The results file of an experiment directory.
#[must_use]
pub fn results_path(output: &Path) -> PathBuf {
    output.join("results.json")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_recipe_row_is_named_for_its_inputs() {
        let row = Row::recipe(TrainConfig {
            inputs: Inputs::ImageOnly,
            ..Recipe::Paper.config()
        });
        assert_eq!(row.name, "paper-image-only");
        assert!(row.description.starts_with("image only"));
        assert_eq!(Row::recipe(Recipe::Selfsense.config()).name, "selfsense");
    }

    #[test]
    fn seeds_follow_the_row_s_own_and_all_but_the_first_run_apart() {
        assert_eq!(seeds_from(5, 3).unwrap(), [5, 6, 7]);
        assert_eq!(seeds_from(u64::MAX, 1).unwrap(), [u64::MAX]);
        let e = seeds_from(u64::MAX, 2).unwrap_err().to_string();
        assert!(e.contains("smaller --seed"), "{e}");
        let row = Path::new("exp/paper");
        assert_eq!(seed_dir(row, 0, 5), row);
        assert_eq!(seed_dir(row, 1, 6), Path::new("exp/paper/seed6"));
    }

    /// A trained row of two groups whose test items are `right[seed][group]`
    /// of 4 right, seed by seed.
    fn trained(name: &str, right: &[[u64; 2]]) -> RowResult {
        let seeds: Vec<SeedScores> = right
            .iter()
            .enumerate()
            .map(|(k, groups)| SeedScores {
                seed: 3 + k as u64,
                groups: groups
                    .iter()
                    .enumerate()
                    .map(|(g, &r)| GroupScores {
                        group: g as u8 + 1,
                        scene: format!("scene{g}"),
                        test: Confusion {
                            counts: [[r, 4 - r], [0, 0]],
                        },
                        cases: BTreeMap::new(),
                        unpaired: None,
                        train_secs: 0.0,
                        validation_accuracy: None,
                        adapted: None,
                        adapted_cases: None,
                        chosen: None,
                    })
                    .collect(),
            })
            .collect();
        RowResult {
            name: name.to_owned(),
            description: name.to_owned(),
            config: Some(Recipe::Paper.config()),
            overrides: Vec::new(),
            groups: seeds[0].groups.clone(),
            spread: RowSpread::of(&seeds),
            seeds,
            mi_markdown: None,
            saliency_markdown: None,
        }
    }

    #[test]
    fn the_seed_table_gives_every_seed_then_the_mean_deviation_and_minimum() {
        let results = Results {
            // Seed 3: 100 % and 50 %, mean 75 %; seed 4: 50 % and 50 %,
            // mean 50 %.
            rows: vec![trained("paper", &[[4, 2], [2, 2]])],
            selection: Vec::new(),
            seconds: 0.0,
            resumed_runs: 0,
        };
        let mut s = String::new();
        seed_table(&mut s, &results);
        for line in [
            "| paper | 3 | 100.0 % | 50.0 % | 75.0 % |",
            "| paper | 4 | 50.0 % | 50.0 % | 50.0 % |",
            // Group 1: 75 ± 35.4 (0.5/√2); the mean: 62.5 ± 17.7.
            "| paper | mean ± std | 75.0 ± 35.4 % | 50.0 ± 0.0 % | 62.5 ± 17.7 % |",
            "| paper | min | 50.0 % | 50.0 % | 50.0 % |",
        ] {
            assert!(s.contains(line), "{line:?} missing:\n{s}");
        }
        // One seed: no seed table.
        let one = Results {
            rows: vec![trained("paper", &[[4, 2]])],
            selection: Vec::new(),
            seconds: 0.0,
            resumed_runs: 0,
        };
        let mut s = String::new();
        seed_table(&mut s, &one);
        assert!(s.is_empty(), "{s}");
        assert_eq!(one.rows[0].spread.as_ref().unwrap().accuracy.std, None);
    }

    #[test]
    fn overrides_name_the_image_size_and_every_changed_setting() {
        let config = TrainConfig {
            epochs: 4,
            ..Recipe::Paper.config()
        };
        let o = overrides(&config, 64);
        assert_eq!(o.len(), 2, "{o:?}");
        assert!(o[0].contains("image size 64²"), "{o:?}");
        assert!(o[1].contains("epochs 4 (recipe: 24)"), "{o:?}");
        assert!(overrides(&Recipe::Paper.config(), PAPER_IMAGE_SIZE).is_empty());
    }
}
