//! `selfsense demo`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use selfsense::{eprintln, println};
use selfsense_labeler::Tag;
use selfsense_labeler::auto::{AutoConfig, auto_label_and_save};
use selfsense_labeler::dataset::DatasetConfig;
use selfsense_model::config::{Recipe, TrainConfig};
use selfsense_model::eval::Confusion;
use selfsense_model::experiment::{Protocol, Results, Row, run_protocol};
use selfsense_model::train::RunOptions;
use selfsense_recorder::record::{RecordConfig, sim};
use selfsense_recorder::session::SessionClass;
use selfsense_recorder::sim::{SceneKind, SimConfig, SimSource};

/// `selfsense demo`: the whole product on the simulated robot — record a
/// self and an environment session in each of the paper's four scenes,
/// label them automatically, build the leave-one-scene-out dataset with the
/// confounding cases, train and evaluate every group at a CPU-sized budget,
/// then serve live inference on a fresh simulated session in the Rerun web
/// viewer on 127.0.0.1 until Ctrl-C.
///
/// `--headless -o DIR` runs the same without a viewer and ends with
/// everything in DIR: `sessions/` (recordings and label sidecars),
/// `dataset/`, `experiment/` (checkpoints, evaluations, figures),
/// `predictions.rrd`, and `report.md` (the table beside the baselines and the paper's figures, confusion
/// matrices, timings), exit code 0. It needs no display, robot, GPU or network.
///
/// The demo writes only into a new or empty directory, which it marks as its
/// own (`.selfsense-demo`); a rerun there replaces what the demo made and
/// nothing else. A non-empty directory without the mark is refused.
///
/// Budget (defaults, sized for a laptop's CPU): 8 sessions of 20 s at
/// 15 fps, 320×180 → 2,400 samples; 64×64 images; 3 epochs a group, batch 32.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Run without a viewer and write everything to --output.
    #[arg(long, conflicts_with_all = selfsense::commands::args::ViewerArgs::IDS)]
    headless: bool,
    /// Output directory: new, empty, or an earlier demo's.
    #[arg(
        short,
        long = "output",
        value_name = "DIR",
        // The older spelling, for scripts written before `-o`.
        alias = "out",
        default_value = "out/demo"
    )]
    out: PathBuf,
    /// Simulated seconds per session (at least 8).
    #[arg(long, default_value = "20", value_parser = selfsense::commands::args::parse_seconds)]
    seconds: Duration,
    /// Epochs per group.
    #[arg(long, default_value_t = 3)]
    epochs: usize,
    /// Side of the training images.
    #[arg(long, default_value_t = 64)]
    size: u32,
    /// Samples of the live (or headless) inference session.
    #[arg(long, default_value_t = 150)]
    live_samples: u64,
    // Where the live inference streams (not with --headless).
    #[command(flatten, next_help_heading = "Viewer")]
    viewer: selfsense::commands::args::Checked<selfsense::commands::args::ViewerArgs>,
}

/// The file that marks a directory as the demo's own.
const MARKER: &str = ".selfsense-demo";
/// What the demo makes in its directory, and all a rerun replaces.
const SESSIONS: &str = "sessions";
const DATASET: &str = "dataset";
const EXPERIMENT: &str = "experiment";
const REPORT: &str = "report.md";
const PREDICTIONS: &str = "predictions.rrd";
const MADE_BY_THE_DEMO: [&str; 5] = [SESSIONS, DATASET, EXPERIMENT, REPORT, PREDICTIONS];

/// Makes `out` ready for a run: creates it (or takes it empty) and marks it
/// as the demo's; in a directory already marked, removes what an earlier
/// run made there. Refuses any other non-empty directory, and deletes
/// nothing the demo did not make.
fn prepare_out(out: &Path) -> anyhow::Result<()> {
    let pick = "give --output an empty or new directory";
    match std::fs::metadata(out) {
        Ok(meta) if !meta.is_dir() => {
            anyhow::bail!("--output is not a directory; {pick}: {}", out.display())
        }
        Ok(_) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        }
        Err(e) => {
            return Err(anyhow::Error::new(e).context(format!("reading {}", out.display())));
        }
    }
    let marker = out.join(MARKER);
    if std::fs::symlink_metadata(&marker).is_ok_and(|m| m.is_file()) {
        for name in MADE_BY_THE_DEMO {
            let path = out.join(name);
            let Ok(meta) = std::fs::symlink_metadata(&path) else {
                continue;
            };
            // A link is removed as a link: what it points to is not ours.
            let removed = if meta.is_dir() {
                std::fs::remove_dir_all(&path)
            } else {
                std::fs::remove_file(&path)
            };
            removed.with_context(|| {
                format!("removing the earlier demo's {name} from {}", out.display())
            })?;
        }
        return Ok(());
    }
    let mut entries =
        std::fs::read_dir(out).with_context(|| format!("reading {}", out.display()))?;
    anyhow::ensure!(
        entries.next().is_none(),
        "refusing to write into a directory that is not empty and has no {MARKER} file (it was not \
         made by `selfsense demo`); {pick} (an earlier demo's output from before the mark: delete \
         it yourself first): {}",
        out.display()
    );
    std::fs::write(
        &marker,
        format!(
            "Made by `selfsense demo`. A rerun into this directory replaces its {} and nothing else.\n",
            MADE_BY_THE_DEMO.join(", ")
        ),
    )
    .with_context(|| format!("marking {} as the demo's", out.display()))?;
    Ok(())
}

/// The training recipe: the `selfsense` recipe (beyond the paper: the
/// kinematic mask, paste, jitter; docs/experiment.md) at the demo's budget.
fn recipe(epochs: usize) -> TrainConfig {
    TrainConfig {
        epochs,
        batch_size: 32,
        ..Recipe::Selfsense.config()
    }
}

/// The least per-case accuracy a demo network must reach, and beat both
/// baselines by, to be called clearly above them.
const CLEARLY_ABOVE: f64 = 0.85;

/// Whether the trained row of `results` is clearly above both baselines:
/// its mean accuracy and balanced accuracy on the test items above both
/// baselines', and every case of every group at least [`CLEARLY_ABOVE`]
/// (a case compares with no baseline alone, as each constant answer is
/// perfect on the cases of its class): a sentence either way.
fn verdict(results: &Results) -> String {
    let Some(trained) = results.rows.iter().find(|r| r.config.is_some()) else {
        return "No network was trained.".to_owned();
    };
    let mean = |row: &selfsense_model::experiment::RowResult, f: fn(&Confusion) -> f64| {
        row.groups.iter().map(|g| f(&g.test)).sum::<f64>() / row.groups.len().max(1) as f64
    };
    let baselines: Vec<_> = results.rows.iter().filter(|r| r.config.is_none()).collect();
    let best = |f: fn(&Confusion) -> f64| baselines.iter().map(|b| mean(b, f)).fold(0f64, f64::max);
    let (accuracy, balanced) = (
        mean(trained, Confusion::accuracy),
        mean(trained, Confusion::balanced_accuracy),
    );
    let (best_accuracy, best_balanced) = (
        best(Confusion::accuracy),
        best(Confusion::balanced_accuracy),
    );
    let mut short = Vec::new();
    if accuracy <= best_accuracy {
        short.push(format!(
            "its mean accuracy {:.1} % against the best baseline's {:.1} %",
            100.0 * accuracy,
            100.0 * best_accuracy
        ));
    }
    if balanced <= best_balanced {
        short.push(format!(
            "its mean balanced accuracy {:.1} % against the best baseline's {:.1} %",
            100.0 * balanced,
            100.0 * best_balanced
        ));
    }
    for g in &trained.groups {
        for (case, c) in &g.cases {
            if c.accuracy() < CLEARLY_ABOVE {
                short.push(format!(
                    "{case} of group {} at {:.1} %",
                    g.group,
                    100.0 * c.accuracy()
                ));
            }
        }
    }
    let figures = format!(
        "mean accuracy {:.1} % and balanced accuracy {:.1} % on the test items, against the baselines' best {:.1} % and {:.1} %",
        100.0 * accuracy,
        100.0 * balanced,
        100.0 * best_accuracy,
        100.0 * best_balanced
    );
    if short.is_empty() {
        format!(
            "At this budget the network is clearly above both baselines: {figures}, and every case of every group at least {:.0} %.",
            100.0 * CLEARLY_ABOVE
        )
    } else {
        format!(
            "At this budget the network is **not** clearly above both baselines ({figures}; every case of every group should be at least {:.0} %): {}. A longer run (`--epochs`, `--seconds`) or `scripts/experiment` trains it further.",
            100.0 * CLEARLY_ABOVE,
            short.join("; ")
        )
    }
}

fn stage(n: usize, what: &str) {
    eprintln!("\n== {n}/5 {what}");
}

/// `selfsense infer` with `args`, in this process: parsed and checked as
/// the command line is, then run.
fn infer_here(args: &[&str]) -> anyhow::Result<ExitCode> {
    use clap::FromArgMatches as _;
    let argv = std::iter::once("selfsense").chain(args.iter().copied());
    let matches = super::command()
        .try_get_matches_from(argv)
        .context("the demo's inference arguments")?;
    let cli = super::Cli::from_arg_matches(&matches)?;
    super::run(cli.command)
}

fn path(p: &Path) -> &str {
    p.to_str().unwrap_or_default()
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(
        args.seconds >= Duration::from_secs(8),
        "--seconds must be at least 8 (the arms need a few seconds to reach the view)"
    );
    let out = &args.out;
    prepare_out(out)?;
    let sessions = out.join(SESSIONS);
    let dataset = out.join(DATASET);
    let experiment = out.join(EXPERIMENT);
    std::fs::create_dir_all(&sessions)
        .with_context(|| format!("creating {}", sessions.display()))?;
    let mut timings: Vec<(&str, f64)> = Vec::new();
    let started = Instant::now();

    stage(
        1,
        "recording a self and an environment session in each scene (simulator, in-process)",
    );
    let t = Instant::now();
    let mut files = Vec::new();
    for (i, scene) in SceneKind::ALL.into_iter().enumerate() {
        for (k, class) in [SessionClass::SelfInView, SessionClass::Environment]
            .into_iter()
            .enumerate()
        {
            let file = sessions.join(format!("{}_{}.mcap", scene.name(), class.as_str()));
            let config = SimConfig {
                scene,
                class,
                seed: (2 * i + k + 1) as u64,
                fps: 15,
                duration_secs: args.seconds.as_secs_f64(),
                width: 320,
                height: 180,
                stereo: false,
                start_nanos: selfsense_recorder::session::unix_nanos_now(),
                ..SimConfig::default()
            };
            let mut description = sim::description(&config);
            "selfsense demo".clone_into(&mut description.note);
            let record = RecordConfig::new(file.clone(), description);
            let summary = sim::record(SimSource::new(config)?, record, sim::Pace::AsFastAsPossible)
                .with_context(|| format!("recording {}", file.display()))?;
            eprintln!(
                "  {}: {} synchronised samples",
                file.display(),
                summary.status.samples
            );
            files.push(file);
        }
    }
    timings.push(("record 8 sessions", t.elapsed().as_secs_f64()));

    stage(2, "labelling every sample automatically from kinematics");
    let t = Instant::now();
    for file in &files {
        let report = auto_label_and_save(file, &AutoConfig::default())
            .with_context(|| format!("labelling {}", file.display()))?;
        let selves = report
            .labels
            .iter()
            .filter(|l| l.tag == Tag::SelfInView)
            .count();
        eprintln!(
            "  {}: {} samples, {selves} self, {} environment",
            file.display(),
            report.labels.len(),
            report.labels.len() - selves
        );
    }
    timings.push(("label", t.elapsed().as_secs_f64()));

    stage(
        3,
        "building the leave-one-scene-out dataset with the confounding cases",
    );
    let t = Instant::now();
    // With the arms' masks, which the network is shown (`--proprio-mask`).
    let built = selfsense_labeler::dataset::build(
        &files,
        &dataset,
        &DatasetConfig {
            size: args.size,
            case5: true,
            masks: true,
            ..DatasetConfig::default()
        },
    )?;
    println!(
        "dataset {}: {} samples from {} sessions, {} items",
        dataset.display(),
        built.samples.len(),
        built.sessions.len(),
        built.items.len()
    );
    timings.push(("dataset", t.elapsed().as_secs_f64()));

    stage(
        4,
        "training and evaluating the four groups (leave-one-scene-out, the selfsense recipe: beyond the paper)",
    );
    let t = Instant::now();
    let row = Row::recipe(recipe(args.epochs));
    let row_name = row.name.clone();
    let protocol = Protocol {
        dataset: &dataset,
        output: &experiment,
        rows: vec![row],
        selection: None,
        seeds: 1,
        saliency_per_case: 1,
        adapt_bn: true,
        setup: None,
        options: RunOptions::fresh(selfsense_model::default_device()),
        resume: false,
    };
    let (table, results) = run_protocol(&protocol, &mut super::experiment::Terminal)?;
    let verdict = verdict(&results);
    // The same row with several seeds, for its figures' spread.
    let spread_command = format!(
        "selfsense experiment {} -o {}-seeds --recipe selfsense --epochs {} --batch-size 32 --adapt-bn --seeds 3",
        dataset.display(),
        out.display(),
        args.epochs
    );
    eprintln!("  {verdict}");
    timings.push(("train + evaluate 4 groups", t.elapsed().as_secs_f64()));
    for line in table
        .lines()
        .filter(|l| l.starts_with("| ") && l.contains(" %"))
        .take(5)
    {
        eprintln!("  {line}");
    }

    // The model of group 3 (unseen in_lab) watches a fresh in-lab session.
    let model = experiment.join(&row_name).join("group3");
    let live = args.live_samples.to_string();
    if args.headless {
        stage(
            5,
            "inference on a fresh simulated session, saved as predictions.rrd",
        );
        let t = Instant::now();
        let rrd = out.join(PREDICTIONS);
        let mut infer = live_session(&model, "320x180");
        infer.extend([
            "--max-samples",
            &live,
            "--as-fast-as-possible",
            "--viewer",
            "none",
            "--save",
            path(&rrd),
        ]);
        let _ = infer_here(&infer)?;
        timings.push(("inference", t.elapsed().as_secs_f64()));
        write_report(
            out,
            &table,
            &verdict,
            &spread_command,
            &timings,
            started.elapsed().as_secs_f64(),
        )?;
        println!("\nheadless demo done: {}", out.join(REPORT).display());
        return Ok(ExitCode::SUCCESS);
    }
    write_report(
        out,
        &table,
        &verdict,
        &spread_command,
        &timings,
        started.elapsed().as_secs_f64(),
    )?;
    stage(
        5,
        "live inference on a fresh simulated session in the Rerun web viewer",
    );
    let viewer: Vec<String> = args
        .viewer
        .to_flags()
        .into_iter()
        .map(|f| f.to_string_lossy().into_owned())
        .collect();
    let mut live = live_session(&model, "640x360");
    live.extend(viewer.iter().map(String::as_str));
    let code = infer_here(&live)?;
    anyhow::ensure!(code == ExitCode::SUCCESS, "live inference failed");
    Ok(ExitCode::SUCCESS)
}

/// `infer` on a fresh simulated in-lab session (a seed no recording used)
/// with the model of group 3, whose unseen scene is the lab.
fn live_session<'a>(model: &'a Path, resolution: &'a str) -> Vec<&'a str> {
    vec![
        "infer",
        "--model",
        path(model),
        "--source",
        "sim",
        "--scene",
        "in_lab",
        "--class",
        "mixed",
        "--seed",
        "99",
        "--fps",
        "15",
        "--resolution",
        resolution,
    ]
}

fn write_report(
    out: &Path,
    experiment: &str,
    verdict: &str,
    spread_command: &str,
    timings: &[(&str, f64)],
    total: f64,
) -> anyhow::Result<()> {
    let mut md = format!(
        "# selfsense demo\n\nEverything below was produced by this run of `selfsense demo` on the simulated Baxter + ZED as the labeller assumes it (the ideal rig, the robot drawn as its collision primitives; not the command line's default realistic rig and mesh look): simulator figures with the `selfsense` recipe, which goes beyond the paper.\n\nEach figure is one run of a noisy process: every group trained once, with one seed, and a run with another seed can land several points away (a single group or case further). For a spread, `{spread_command}` trains each group with 3 seeds on this run's dataset and reports the mean ± standard deviation and the minimum.\n\n{verdict}\n\n## Timings\n\n| stage | seconds |\n|---|---|\n",
    );
    for (what, secs) in timings {
        let _ = writeln!(md, "| {what} | {secs:.1} |");
    }
    let _ = writeln!(md, "| total | {total:.1} |\n");
    // The experiment's report, its headings one level down and its figure
    // links pointing into experiment/.
    for line in experiment.lines() {
        let line = line.replace("`selfsense/", "`experiment/selfsense/");
        if let Some(rest) = line.strip_prefix('#') {
            let _ = writeln!(md, "##{rest}");
        } else {
            let _ = writeln!(md, "{line}");
        }
    }
    std::fs::write(out.join(REPORT), md)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A directory of this test's own, empty (the app has no temp-dir crate).
    fn scratch(name: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("selfsense-demo-unit-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn a_new_or_empty_directory_is_taken_and_marked() {
        let dir = scratch("new");
        let new = dir.join("a/b");
        prepare_out(&new).unwrap();
        assert!(new.join(MARKER).is_file());
        let empty = dir.join("empty");
        std::fs::create_dir(&empty).unwrap();
        prepare_out(&empty).unwrap();
        assert!(empty.join(MARKER).is_file());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_foreign_directory_is_refused_untouched() {
        let dir = scratch("foreign");
        std::fs::create_dir(dir.join("sessions")).unwrap();
        std::fs::write(dir.join("sessions/mine.mcap"), b"mine").unwrap();
        let error = prepare_out(&dir).unwrap_err().to_string();
        assert!(error.contains("empty or new directory"), "{error}");
        assert_eq!(
            std::fs::read(dir.join("sessions/mine.mcap")).unwrap(),
            b"mine"
        );
        assert!(!dir.join(MARKER).exists());
        let file = dir.join("sessions/mine.mcap");
        assert!(prepare_out(&file).is_err(), "a file taken as --output");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_rerun_replaces_only_what_the_demo_made() {
        let dir = scratch("rerun");
        prepare_out(&dir).unwrap();
        for made in [SESSIONS, DATASET, EXPERIMENT] {
            std::fs::create_dir(dir.join(made)).unwrap();
            std::fs::write(dir.join(made).join("old"), b"old").unwrap();
        }
        std::fs::write(dir.join(REPORT), b"old").unwrap();
        std::fs::write(dir.join(PREDICTIONS), b"old").unwrap();
        std::fs::write(dir.join("notes.txt"), b"mine").unwrap();
        // A link among the demo's names goes, what it points to stays.
        let elsewhere = scratch("rerun-elsewhere");
        std::fs::remove_dir_all(dir.join(DATASET)).unwrap();
        std::os::unix::fs::symlink(&elsewhere, dir.join(DATASET)).unwrap();
        std::fs::write(elsewhere.join("kept"), b"mine").unwrap();
        prepare_out(&dir).unwrap();
        for made in MADE_BY_THE_DEMO {
            assert!(
                std::fs::symlink_metadata(dir.join(made)).is_err(),
                "{made} left"
            );
        }
        assert_eq!(std::fs::read(dir.join("notes.txt")).unwrap(), b"mine");
        assert_eq!(std::fs::read(elsewhere.join("kept")).unwrap(), b"mine");
        assert!(dir.join(MARKER).is_file());
        std::fs::remove_dir_all(&dir).unwrap();
        std::fs::remove_dir_all(&elsewhere).unwrap();
    }
}
