//! The paper's protocol: for each of the four leave-one-scene-out groups,
//! train on three scenes and evaluate on the unseen fourth, then saliency
//! for a few test items and the mutual information between the groups'
//! final-layer weights, as `report.md` beside the paper's figures.

use std::fmt::Write as _;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use selfsense_labeler::dataset::DatasetReader;

use crate::checkpoint::Model;
use crate::config::TrainConfig;
use crate::error::{Error, Result};
use crate::eval::{Confusion, Split, case_description, evaluate};
use crate::figures;
use crate::saliency::Method;
use crate::train::{RunOptions, TrainReport};

/// The paper's unseen-scene accuracies (Table I), groups 1–4.
pub const PAPER_ACCURACY: [f64; 4] = [88.1, 90.0, 82.1, 94.7];
/// Their mean.
pub const PAPER_MEAN: f64 = 88.7;
/// Batch of the batch-norm adaptation (`--adapt-bn`).
pub const ADAPT_BATCH: usize = 64;
/// Test items evaluated per batch.
const EVAL_BATCH: usize = 64;

/// One run of the protocol.
pub struct Protocol<'a> {
    /// A dataset of the four scenes.
    pub dataset: &'a Path,
    /// Where `groupN/`, `saliency/`, `mi/` and `report.md` go.
    pub output: &'a Path,
    /// Saliency figures per group.
    pub saliency: usize,
    /// Also evaluate each group with its batch-norm statistics re-estimated
    /// from the unseen scene's other footage (beyond the paper).
    pub adapt_bn: bool,
    /// The training recipe; each group's run takes it with its own group.
    pub config: TrainConfig,
    /// Device and checkpoint options of every run.
    pub options: RunOptions,
}

/// How the protocol trains a group (the caller shows progress) and where
/// it says what it reached.
pub trait Observer {
    /// Trains `config` on `dataset` into `run_dir`; `label` names the run.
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

/// What one group reached.
pub struct GroupResult {
    /// 1–4.
    pub group: u8,
    /// Unseen scene.
    pub scene: String,
    /// Overall.
    pub overall: Confusion,
    /// Per case.
    pub cases: std::collections::BTreeMap<String, Confusion>,
    /// Training seconds.
    pub train_secs: f64,
    /// Best epoch's validation accuracy.
    pub validation_accuracy: f64,
    /// With the batch-norm statistics adapted to the unseen scene (`--adapt-bn`).
    pub adapted: Option<Adapted>,
}

/// A group's figures after test-time batch-norm adaptation.
pub struct Adapted {
    /// Overall.
    pub overall: Confusion,
    /// Per case.
    pub cases: std::collections::BTreeMap<String, Confusion>,
}

/// Runs the protocol; returns the report's Markdown (also written to
/// `report.md`) and each group's figures.
pub fn run_protocol(
    protocol: &Protocol<'_>,
    observer: &mut dyn Observer,
) -> Result<(String, Vec<GroupResult>)> {
    std::fs::create_dir_all(protocol.output)
        .map_err(|e| Error::io("creating the output directory", protocol.output, e))?;
    let reader = Arc::new(DatasetReader::open(protocol.dataset)?);
    let options = &protocol.options;
    let started = Instant::now();
    let mut results = Vec::new();
    let mut models = Vec::new();
    for group in 1..=4u8 {
        let config = TrainConfig {
            group,
            ..protocol.config.clone()
        };
        let run_dir = protocol.output.join(format!("group{group}"));
        let t = Instant::now();
        let report = observer.train(
            protocol.dataset,
            &run_dir,
            &config,
            options,
            &format!("group {group}/4"),
        )?;
        let train_secs = t.elapsed().as_secs_f64();
        let model = Model::load(&run_dir, options.device)?;
        let eval = evaluate(&model, &reader, group, Split::Test, EVAL_BATCH)?;
        figures::write_report(&eval, &run_dir.join("eval"))?;
        observer.say(&format!(
            "group {group} (unseen {}): {:.1} % ({} test items, {:.0} s training)",
            eval.test_scene,
            100.0 * eval.overall.accuracy(),
            eval.overall.total(),
            train_secs
        ));
        let g = crate::train::group(&reader, group)?;
        let adapted = if protocol.adapt_bn {
            let mut adapted_model = Model::load(&run_dir, options.device)?;
            let samples = crate::eval::adaptation_samples(&reader, group, ADAPT_BATCH)?;
            let _ =
                crate::eval::adapt_batch_norm(&mut adapted_model, &reader, &samples, ADAPT_BATCH)?;
            let eval = evaluate(&adapted_model, &reader, group, Split::Test, EVAL_BATCH)?;
            figures::write_report(&eval, &run_dir.join("eval-adapted"))?;
            observer.say(&format!(
                "group {group}, batch norm adapted to the unseen scene: {:.1} %",
                100.0 * eval.overall.accuracy()
            ));
            Some(Adapted {
                overall: eval.overall,
                cases: eval.cases,
            })
        } else {
            None
        };
        let items = figures::spread(&g.test, protocol.saliency);
        figures::write_saliency(
            &model,
            &reader,
            &items,
            &[Method::Vanilla, Method::Guided],
            0.7,
            &protocol
                .output
                .join("saliency")
                .join(format!("group{group}")),
        )?;
        results.push(GroupResult {
            group,
            scene: eval.test_scene.clone(),
            overall: eval.overall,
            cases: eval.cases.clone(),
            train_secs,
            validation_accuracy: report.best_validation_accuracy,
            adapted,
        });
        models.push(model);
    }
    let names: Vec<String> = (1..=4).map(|g| format!("group {g}")).collect();
    let (mi, _) = figures::mi_table(&models, &names, &protocol.output.join("mi"))?;
    let md = report(
        protocol,
        &reader,
        &results,
        &mi,
        started.elapsed().as_secs_f64(),
    );
    let path = protocol.output.join("report.md");
    std::fs::write(&path, &md).map_err(|e| Error::io("writing the report", &path, e))?;
    Ok((md, results))
}

fn report(
    protocol: &Protocol<'_>,
    reader: &DatasetReader,
    results: &[GroupResult],
    mi: &str,
    secs: f64,
) -> String {
    let c = &protocol.config;
    let m = reader.manifest();
    let mut s = String::from("# selfsense experiment — the paper's protocol\n\n");
    let _ = writeln!(
        s,
        "Dataset `{}`: {} samples, {} items, {}×{} images. Network `{:?}`, {} epochs, batch {}, learning rate {}, optimiser {:?}, seed {}; flips {}, colour jitter {}, crops {}, balanced classes {}, weight average {}, auxiliary image loss {}, scene-by-scene batches {}, arms pasted onto other backgrounds {}, the arms where the proprioception puts them as a fourth image channel {}; {}; total {:.0} s.\n",
        protocol.dataset.display(),
        m.samples.len(),
        m.items.len(),
        m.size,
        m.size,
        c.arch,
        c.epochs,
        c.batch_size,
        c.learning_rate,
        c.optimiser,
        c.seed,
        if c.flip { "on" } else { "off" },
        c.jitter,
        c.crop,
        if c.balance { "yes" } else { "no" },
        if c.ema > 0.0 {
            format!("decay {}", c.ema)
        } else {
            "off".to_owned()
        },
        if c.image_loss > 0.0 {
            format!("weight {}", c.image_loss)
        } else {
            "off".to_owned()
        },
        if c.scene_batches { "yes" } else { "no" },
        if c.paste > 0.0 {
            format!("with probability {}", c.paste)
        } else {
            "no".to_owned()
        },
        if c.proprio_mask { "yes" } else { "no" },
        crate::runtime_summary_for(protocol.options.device),
        secs
    );
    s.push_str("## Unseen-scene accuracy\n\n| group | unseen scene | test items | accuracy (this run) | paper | validation (best epoch) | training s |\n|---|---|---|---|---|---|---|\n");
    let mut sum = 0.0;
    for r in results {
        let acc = 100.0 * r.overall.accuracy();
        sum += acc;
        let _ = writeln!(
            s,
            "| {} | {} | {} | **{acc:.1} %** | {:.1} % | {:.1} % | {:.0} |",
            r.group,
            r.scene,
            r.overall.total(),
            PAPER_ACCURACY[usize::from(r.group) - 1],
            100.0 * r.validation_accuracy,
            r.train_secs
        );
    }
    let _ = writeln!(
        s,
        "| mean | | | **{:.1} %** | {PAPER_MEAN:.1} % | | |\n",
        sum / results.len().max(1) as f64
    );
    s.push_str("## Per confounding case (accuracy on the unseen scene)\n\n");
    let plain: Vec<_> = results.iter().map(|r| (r.group, &r.cases)).collect();
    s.push_str(&case_table(&plain));
    let adapted: Vec<_> = results
        .iter()
        .filter_map(|r| r.adapted.as_ref().map(|a| (r, a)))
        .collect();
    if !adapted.is_empty() {
        s.push_str("\n## With the batch-norm statistics adapted to the unseen scene (`--adapt-bn`)\n\nEach group's network unchanged except its batch-norm statistics, re-estimated from the unseen scene's other footage (its samples that no test item shows; labels unread) — test-time adaptation, beyond the paper.\n\n| group | unseen scene | accuracy, adapted | without adaptation |\n|---|---|---|---|\n");
        let mut sum = 0.0;
        for (r, a) in &adapted {
            let acc = 100.0 * a.overall.accuracy();
            sum += acc;
            let _ = writeln!(
                s,
                "| {} | {} | **{acc:.1} %** | {:.1} % |",
                r.group,
                r.scene,
                100.0 * r.overall.accuracy()
            );
        }
        let _ = writeln!(
            s,
            "| mean | | **{:.1} %** | {:.1} % |\n",
            sum / adapted.len() as f64,
            adapted
                .iter()
                .map(|(r, _)| 100.0 * r.overall.accuracy())
                .sum::<f64>()
                / adapted.len() as f64
        );
        let per_case: Vec<_> = adapted.iter().map(|(r, a)| (r.group, &a.cases)).collect();
        s.push_str(&case_table(&per_case));
    }
    s.push_str("\n## Confusion matrices\n\n");
    for r in results {
        let _ = writeln!(s, "Group {} (`{}`):\n", r.group, r.scene);
        s.push_str(&crate::eval::confusion_markdown(&r.overall));
        let _ = writeln!(
            s,
            "\n![group {}](group{}/eval/confusion.png)\n",
            r.group, r.group
        );
    }
    s.push_str("## Final-layer mutual information\n\n");
    s.push_str(mi);
    s.push_str("\nJoint histograms: `mi/hist-A-B.png`.\n\n## Saliency\n\nVanilla and guided gradients for a few test items of each group: `saliency/groupN/ITEM-{vanilla,guided}[-overlay].png`.\n\nTraining curves: `groupN/curves.png` (loss left, accuracy right; training blue, validation orange).\n");
    s
}

/// Per-case accuracies, a column per group.
fn case_table(groups: &[(u8, &std::collections::BTreeMap<String, Confusion>)]) -> String {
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
                    let _ = write!(s, " {:.1} % ({}) |", 100.0 * c.accuracy(), c.total());
                }
                None => s.push_str(" — |"),
            }
        }
        s.push('\n');
    }
    s
}
