//! `selfsense experiment`.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Instant;

use selfsense_labeler::dataset::DatasetReader;
use selfsense_model::checkpoint::Model;
use selfsense_model::eval::{Confusion, Split, case_description, evaluate};
use selfsense_model::saliency::Method;

use super::train::{TrainArgs, train_with_progress};
use selfsense::{eprintln, print, println};

/// The paper's unseen-scene accuracies (Table I), groups 1–4.
pub const PAPER_ACCURACY: [f64; 4] = [88.1, 90.0, 82.1, 94.7];
/// Their mean.
pub const PAPER_MEAN: f64 = 88.7;

/// `selfsense experiment dataset/ -o exp/ --epochs 3`: the paper's whole
/// protocol — for each of the four leave-one-scene-out groups train, then
/// evaluate on the unseen scene — with the per-group and per-case table
/// beside the paper's figures, saliency for a few test samples, and the
/// final-layer mutual information, as `exp/report.md` with its figures.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// A dataset built by `selfsense dataset` (four scenes).
    dataset: PathBuf,
    /// Output directory: `groupN/` runs, `saliency/`, `mi/`, `report.md`.
    #[arg(short, long)]
    output: PathBuf,
    /// Saliency figures per group.
    #[arg(long, default_value_t = 2)]
    saliency: usize,
    /// Also evaluate each group after re-estimating its batch-norm
    /// statistics from the unseen scene's other footage, labels unread
    /// (test-time adaptation, as `eval --adapt-bn`; beyond the paper). The
    /// report gives both figures.
    #[arg(long)]
    adapt_bn: bool,
    #[command(flatten)]
    train: TrainArgs,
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

/// Runs the protocol; returns the report's Markdown (also written).
pub fn run_protocol(args: &Args) -> anyhow::Result<(String, Vec<GroupResult>)> {
    std::fs::create_dir_all(&args.output)?;
    let reader = Arc::new(DatasetReader::open(&args.dataset)?);
    let options = args.train.options(false);
    let started = Instant::now();
    let mut results = Vec::new();
    let mut models = Vec::new();
    for group in 1..=4u8 {
        let config = args.train.config(group)?;
        let run_dir = args.output.join(format!("group{group}"));
        let t = Instant::now();
        let report = train_with_progress(
            &args.dataset,
            &run_dir,
            &config,
            &options,
            &format!("group {group}/4"),
        )?;
        let train_secs = t.elapsed().as_secs_f64();
        let model = Model::load(&run_dir, options.device)?;
        let eval = evaluate(&model, &reader, group, Split::Test, 64)?;
        super::eval::write_report(&eval, &run_dir.join("eval"))?;
        eprintln!(
            "group {group} (unseen {}): {:.1} % ({} test items, {:.0} s training)",
            eval.test_scene,
            100.0 * eval.overall.accuracy(),
            eval.overall.total(),
            train_secs
        );
        let g = selfsense_model::train::group(&reader, group)?;
        let adapted = if args.adapt_bn {
            let mut adapted_model = Model::load(&run_dir, options.device)?;
            let samples = selfsense_model::eval::adaptation_samples(
                &reader,
                group,
                super::eval::ADAPT_BATCH,
            )?;
            let _ = selfsense_model::eval::adapt_batch_norm(
                &mut adapted_model,
                &reader,
                &samples,
                super::eval::ADAPT_BATCH,
            )?;
            let eval = evaluate(&adapted_model, &reader, group, Split::Test, 64)?;
            super::eval::write_report(&eval, &run_dir.join("eval-adapted"))?;
            eprintln!(
                "group {group}, batch norm adapted to the unseen scene: {:.1} %",
                100.0 * eval.overall.accuracy()
            );
            Some(Adapted {
                overall: eval.overall,
                cases: eval.cases,
            })
        } else {
            None
        };
        let items = super::saliency::spread(&g.test, args.saliency);
        super::saliency::write_saliency(
            &model,
            &reader,
            &items,
            &[Method::Vanilla, Method::Guided],
            0.7,
            &args.output.join("saliency").join(format!("group{group}")),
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
    let (mi, _) = super::weights_mi::mi_table(&models, &names, &args.output.join("mi"))?;
    let md = report(
        args,
        &reader,
        &results,
        &mi,
        started.elapsed().as_secs_f64(),
    );
    std::fs::write(args.output.join("report.md"), &md)?;
    Ok((md, results))
}

fn report(
    args: &Args,
    reader: &DatasetReader,
    results: &[GroupResult],
    mi: &str,
    secs: f64,
) -> String {
    let m = reader.manifest();
    let mut s = String::from("# selfsense experiment — the paper's protocol\n\n");
    let _ = writeln!(
        s,
        "Dataset `{}`: {} samples, {} items, {}×{} images. Network `{:?}`, {} epochs, batch {}, learning rate {}, optimiser {:?}, seed {}; flips {}, colour jitter {}, crops {}, balanced classes {}, weight average {}, auxiliary image loss {}, scene-by-scene batches {}, arms pasted onto other backgrounds {}, the arms where the proprioception puts them as a fourth image channel {}; {}; total {:.0} s.\n",
        args.dataset.display(),
        m.samples.len(),
        m.items.len(),
        m.size,
        m.size,
        args.train.arch,
        args.train.epochs,
        args.train.batch_size,
        args.train.lr,
        args.train.optimiser,
        args.train.seed,
        if args.train.no_flip { "off" } else { "on" },
        args.train.jitter,
        args.train.crop,
        if args.train.balance { "yes" } else { "no" },
        if args.train.ema > 0.0 {
            format!("decay {}", args.train.ema)
        } else {
            "off".to_owned()
        },
        if args.train.image_loss > 0.0 {
            format!("weight {}", args.train.image_loss)
        } else {
            "off".to_owned()
        },
        if args.train.scene_batches {
            "yes"
        } else {
            "no"
        },
        if args.train.paste > 0.0 {
            format!("with probability {}", args.train.paste)
        } else {
            "no".to_owned()
        },
        if args.train.proprio_mask { "yes" } else { "no" },
        selfsense_model::runtime_summary_for(args.train.options(false).device),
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
        s.push_str(&selfsense_model::eval::confusion_markdown(&r.overall));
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

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let (md, _) = run_protocol(args)?;
    print!("{md}");
    println!("\nreport: {}", args.output.join("report.md").display());
    Ok(ExitCode::SUCCESS)
}
