//! `selfsense demo`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};
use std::time::{Duration, Instant};

use anyhow::Context as _;
use selfsense::{eprintln, print, println};

/// `selfsense demo`: the whole product on the simulated robot — record a
/// self and an environment session in each of the paper's four scenes,
/// label them automatically, build the leave-one-scene-out dataset with the
/// confounding cases, train and evaluate every group at a CPU-sized budget,
/// then serve live inference on a fresh simulated session in the Rerun web
/// viewer on 127.0.0.1 until Ctrl-C.
///
/// `--headless --out DIR` runs the same without a viewer and ends with
/// everything in DIR: `sessions/` (recordings and label sidecars),
/// `dataset/`, `experiment/` (checkpoints, evaluations, figures),
/// `predictions.rrd`, and `report.md` (the paper-style table, confusion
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
    /// Run without a viewer and write everything to --out.
    #[arg(long)]
    headless: bool,
    /// Output directory: new, empty, or an earlier demo's.
    #[arg(long, default_value = "out/demo")]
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
    /// Web viewer port.
    #[arg(long, default_value_t = 9090)]
    web_port: u16,
    /// gRPC proxy port.
    #[arg(long, default_value_t = 9876)]
    grpc_port: u16,
}

const SCENES: [&str; 4] = ["front_computers", "front_towel", "in_lab", "front_glass"];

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
    let pick = "give --out an empty or new directory";
    match std::fs::metadata(out) {
        Ok(meta) if !meta.is_dir() => {
            anyhow::bail!("--out is not a directory; {pick}: {}", out.display())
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

fn stage(n: usize, what: &str) {
    eprintln!("\n== {n}/5 {what}");
}

/// Runs this binary with `args`, its output shown; fails naming the stage.
fn selfsense(args: &[&str], quiet: bool) -> anyhow::Result<String> {
    let exe = std::env::current_exe()?;
    let mut cmd = Command::new(exe);
    cmd.args(args).stderr(std::process::Stdio::inherit());
    let out = cmd.output()?;
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    if !quiet {
        print!("{stdout}");
    }
    anyhow::ensure!(
        out.status.success(),
        "`selfsense {}` failed ({}):\n{stdout}",
        args.join(" "),
        out.status
    );
    Ok(stdout)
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
    let seconds = args.seconds.as_secs_f64().to_string();
    for (i, scene) in SCENES.iter().enumerate() {
        for (k, class) in ["self", "environment"].iter().enumerate() {
            let file = sessions.join(format!("{scene}_{class}.mcap"));
            let seed = (2 * i + k + 1).to_string();
            let summary = selfsense(
                &[
                    "record",
                    "--source",
                    "sim",
                    "--scene",
                    scene,
                    "--class",
                    class,
                    "--seed",
                    &seed,
                    "--resolution",
                    "320x180",
                    "--mono",
                    "--fps",
                    "15",
                    "--duration",
                    &seconds,
                    "--as-fast-as-possible",
                    "--quiet",
                    "--note",
                    "selfsense demo",
                    "-o",
                    path(&file),
                ],
                true,
            )?;
            eprintln!(
                "  {}: {}",
                file.display(),
                summary.lines().last().unwrap_or_default().trim()
            );
            files.push(file);
        }
    }
    timings.push(("record 8 sessions", t.elapsed().as_secs_f64()));

    stage(2, "labelling every sample automatically from kinematics");
    let t = Instant::now();
    for file in &files {
        let report = selfsense(&["label", path(file), "--auto"], true)?;
        eprintln!(
            "  {}: {}",
            file.display(),
            report.lines().take(2).collect::<Vec<_>>().join(" ")
        );
    }
    timings.push(("label", t.elapsed().as_secs_f64()));

    stage(
        3,
        "building the leave-one-scene-out dataset with the confounding cases",
    );
    let t = Instant::now();
    let size = args.size.to_string();
    let mut build = vec!["dataset"];
    build.extend(files.iter().map(|f| path(f)));
    // With the arms' masks, which the network is shown (`--proprio-mask`).
    build.extend(["--size", &size, "--case5", "--masks", "-o", path(&dataset)]);
    selfsense(&build, false)?;
    timings.push(("dataset", t.elapsed().as_secs_f64()));

    stage(
        4,
        "training and evaluating the four groups (the paper's protocol)",
    );
    let t = Instant::now();
    let epochs = args.epochs.to_string();
    selfsense(
        &[
            "experiment",
            path(&dataset),
            "-o",
            path(&experiment),
            "--epochs",
            &epochs,
            "--batch-size",
            "32",
            // What raised unseen-scene accuracy on the simulator (BENCHMARKS.md).
            "--balance",
            "--crop",
            "0.1",
            "--paste",
            "0.5",
            "--jitter",
            "0.2",
            "--no-flip",
            "--scene-batches",
            "--proprio-mask",
            "--adapt-bn",
            "--saliency",
            "2",
        ],
        true,
    )?;
    timings.push(("train + evaluate 4 groups", t.elapsed().as_secs_f64()));
    let table = std::fs::read_to_string(experiment.join("report.md"))?;
    for line in table
        .lines()
        .filter(|l| l.starts_with("| ") && l.contains(" %"))
        .take(5)
    {
        eprintln!("  {line}");
    }

    // The model of group 3 (unseen in_lab) watches a fresh in-lab session.
    let model = experiment.join("group3");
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
        selfsense(&infer, false)?;
        timings.push(("inference", t.elapsed().as_secs_f64()));
        write_report(out, &table, &timings, started.elapsed().as_secs_f64())?;
        println!("\nheadless demo done: {}", out.join(REPORT).display());
        return Ok(ExitCode::SUCCESS);
    }
    write_report(out, &table, &timings, started.elapsed().as_secs_f64())?;
    stage(
        5,
        "live inference on a fresh simulated session in the Rerun web viewer",
    );
    let exe = std::env::current_exe()?;
    let status = Command::new(exe)
        .args(live_session(&model, "640x360"))
        .args([
            "--web-port",
            &args.web_port.to_string(),
            "--grpc-port",
            &args.grpc_port.to_string(),
        ])
        .status()?;
    anyhow::ensure!(status.success(), "live inference failed ({status})");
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
        "--resolution",
        resolution,
    ]
}

fn write_report(
    out: &Path,
    experiment: &str,
    timings: &[(&str, f64)],
    total: f64,
) -> anyhow::Result<()> {
    let mut md = String::from(
        "# selfsense demo\n\nEverything below was produced by this run of `selfsense demo` on the simulated Baxter + ZED.\n\n## Timings\n\n| stage | seconds |\n|---|---|\n",
    );
    for (what, secs) in timings {
        let _ = writeln!(md, "| {what} | {secs:.1} |");
    }
    let _ = writeln!(md, "| total | {total:.1} |\n");
    // The experiment's report, its headings one level down and its figure
    // links pointing into experiment/.
    for line in experiment.lines() {
        let line = line.replace("](group", "](experiment/group");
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
        assert!(prepare_out(&file).is_err(), "a file taken as --out");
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
