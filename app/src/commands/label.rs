//! `selfsense label`.

use std::collections::HashSet;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, Stdio};
use std::time::Duration;

use anyhow::Context;

use selfsense_labeler::auto::{self, AutoConfig};
use selfsense_labeler::exchange;
use selfsense_labeler::store::{Change, LabelStore};
use selfsense_labeler::ui;
use selfsense_labeler::{Provenance, Tag};

use super::args::{Checked, SetupArgs, ViewerArg, ViewerArgs};

/// `selfsense label session.mcap --auto`: label every synchronised sample as
/// self or environment from the robot's kinematics (headless), or open the
/// keyboard-first review window without `--auto`; labels go to a sidecar,
/// never into the recording.
///
/// The window: `S`/`E` tag, `Shift`+arrows extend and tag, arrows or `J`/`K`
/// step, `[`/`]` jump between segments, `N` goes to the next sample to check,
/// `Ctrl+Z`/`Ctrl+Shift+Z` undo/redo, `O` opens the session in Rerun, `?`
/// shows every key. Each change is saved as it is made.
///
/// The sidecar is `SESSION.labels.ndjson`: every change is appended with its
/// provenance and time, so `--undo`/`--redo` step through the history and
/// `--history` lists it. `--export`/`--import` take `.csv` or `.ndjson`.
/// These and `--auto` run without the window, so the window's flags are
/// refused beside them.
///
/// `--auto` computes the labels with the built-in Baxter and ZED mount, or
/// with `--robot FILE` and `--camera FILE` (a lab's own description or a
/// corrected mount): run it again with them to relabel, and the change
/// records which files (name and SHA-256) it was computed with.
#[derive(Debug, clap::Args)]
#[command(group(
    clap::ArgGroup::new("headless")
        .multiple(true)
        .args(["auto", "undo", "redo", "export", "import", "history"])
        .conflicts_with_all(WINDOW_FLAGS)
))]
#[command(mut_arg("robot", |a| a.requires("auto")))]
#[command(mut_arg("camera", |a| a.requires("auto")))]
#[command(mut_arg("web_port", |a| a.default_value("0")))]
#[command(mut_arg("grpc_port", |a| a.default_value("0")))]
#[command(mut_arg("save", |a| a.required_if_eq("viewer", "none")))]
#[expect(
    clippy::struct_excessive_bools,
    reason = "independent command-line switches"
)]
pub struct Args {
    /// The session file.
    session: PathBuf,
    /// Label automatically from kinematics (headless).
    #[arg(long)]
    auto: bool,
    /// Fraction of the image the robot must cover to count as self (with `--auto`).
    #[arg(long, default_value_t = AutoConfig::default().coverage_threshold, requires = "auto")]
    threshold: f64,
    /// Grow every collision shape of the arms (not the grippers) by this
    /// many metres on every side before projecting it (with `--auto`):
    /// room for covers, housings and cables wider than the collision
    /// model. 0 projects the collision model as it is.
    #[arg(long, value_name = "METRES", default_value_t = AutoConfig::default().arm_margin_m, requires = "auto", value_parser = parse_arm_margin)]
    arm_margin: f64,
    // The robot and camera `--auto` computes with.
    #[command(flatten, next_help_heading = "With --auto: the robot and camera")]
    setup: SetupArgs,
    /// Write the current labels to FILE (.csv or .ndjson); needs no write
    /// access to the session's folder.
    #[arg(long, value_name = "FILE")]
    export: Option<PathBuf>,
    /// Add labels from FILE (.csv or .ndjson) as one change; every row must
    /// name a sample of this session and a confidence from 0.5 to 1.
    #[arg(long, value_name = "FILE")]
    import: Option<PathBuf>,
    /// Undo the most recent change.
    #[arg(long)]
    undo: bool,
    /// Redo the most recently undone change.
    #[arg(long)]
    redo: bool,
    /// List every change in the sidecar, oldest first: its id, whether it
    /// is in effect, its time, provenance, note and label count, and for
    /// automatic labels the robot and camera files with their SHA-256.
    #[arg(long)]
    history: bool,
    /// Window: a model's predictions to show beside the labels (.csv or
    /// .ndjson in the export format, e.g. from `selfsense infer --predictions`).
    #[arg(long, value_name = "FILE")]
    predictions: Option<PathBuf>,
    /// Window: `N` stops at automatic labels below this confidence (above 0, at most 1).
    #[arg(
        long,
        default_value_t = selfsense_labeler::ui::review::DEFAULT_LOW_CONFIDENCE,
        value_parser = parse_low_confidence
    )]
    low_confidence: f32,
    /// Window: `O` passes this checkpoint or run to `selfsense review`, so
    /// Rerun shows the model's predictions too.
    #[arg(long, value_name = "RUN")]
    model: Option<PathBuf>,
    /// Window: start this many seconds into the session (default: where
    /// the last review of it left off).
    #[arg(long, value_name = "SECONDS")]
    at: Option<f64>,
    /// Window: save a screenshot of the window to this PNG once the first
    /// frame is shown, then close (for CI and bug reports).
    #[arg(long, value_name = "FILE.png")]
    screenshot: Option<PathBuf>,
    // Where `O` shows the session: `selfsense review` with these flags (the
    // web viewer's address is shown in the window; free ports unless given).
    #[command(flatten, next_help_heading = "Window: the viewer `O` opens")]
    viewer: Checked<ViewerArgs>,
}

/// The flags only the window takes.
const WINDOW_FLAGS: [&str; 12] = [
    "predictions",
    "low_confidence",
    "model",
    "at",
    "screenshot",
    ViewerArgs::IDS[0],
    ViewerArgs::IDS[1],
    ViewerArgs::IDS[2],
    ViewerArgs::IDS[3],
    ViewerArgs::IDS[4],
    ViewerArgs::IDS[5],
    ViewerArgs::IDS[6],
];

fn parse_arm_margin(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(m) if (0.0..=auto::MAX_ARM_MARGIN_M).contains(&m) => Ok(m),
        _ => Err(format!(
            "{s:?} is not a margin from 0 to {} metres",
            auto::MAX_ARM_MARGIN_M
        )),
    }
}

fn parse_low_confidence(s: &str) -> Result<f32, String> {
    match s.parse::<f32>() {
        Ok(c) if c > 0.0 && c <= 1.0 => Ok(c),
        _ => Err(format!("{s:?} is not a confidence above 0 and at most 1")),
    }
}

/// Runs `selfsense label`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    if !(args.auto
        || args.undo
        || args.redo
        || args.history
        || args.export.is_some()
        || args.import.is_some())
    {
        return window(args);
    }
    // The robot and camera files are checked before anything is read.
    let setup = if args.auto {
        Some(args.setup.load()?)
    } else {
        None
    };
    // An import is checked whole before anything is saved.
    let imported = match &args.import {
        Some(file) => {
            let index = ui::index::SampleIndex::build(&args.session)?;
            let stamps: HashSet<u64> = index.samples.iter().map(|s| s.stamp_nanos).collect();
            Some((file, exchange::import_for(file, &stamps)?))
        }
        None => None,
    };
    // Only exporting reads: no write access needed, nothing created or cut.
    let mut store = if args.auto || args.undo || args.redo || args.import.is_some() {
        LabelStore::open_for(&args.session)?
    } else {
        LabelStore::read_for(&args.session)?
    };
    if let Some(file) = &args.export {
        store.check_export_target(file)?;
    }
    if args.auto {
        let config = AutoConfig {
            coverage_threshold: args.threshold,
            arm_margin_m: args.arm_margin,
            setup,
            ..AutoConfig::default()
        };
        let report = auto::auto_label(&args.session, &config)?;
        let counts = auto::tag_counts(&report.labels);
        let id = store.apply(report.change())?;
        println!(
            "labelled {} samples automatically (change {id}): {} self, {} environment",
            report.labels.len(),
            counts.get(&Tag::SelfInView).copied().unwrap_or(0),
            counts.get(&Tag::Environment).copied().unwrap_or(0)
        );
        println!(
            "  robot {}, camera {}",
            report.setup.robot, report.setup.camera
        );
        if let Some(agreement) = &report.agreement {
            println!(
                "agreement with the simulator's ground truth: {:.2} % ({} of {})",
                agreement.rate() * 100.0,
                agreement.agreed,
                agreement.compared
            );
            for d in agreement.disagreements.iter().take(10) {
                println!(
                    "  disagrees at {}: labelled {} (coverage {:.3} %), ground truth {:.3} %",
                    d.stamp_nanos,
                    d.label,
                    d.coverage * 100.0,
                    d.truth_fraction * 100.0
                );
            }
        }
    }
    if let Some((file, labels)) = imported {
        let n = labels.len();
        let id = store.apply(Change::new(
            Provenance::Imported,
            &format!("imported {}", file.display()),
            labels,
        ))?;
        println!("imported {n} labels from {} (change {id})", file.display());
    }
    if args.undo {
        println!("undid change {}", store.undo()?);
    }
    if args.redo {
        println!("redid change {}", store.redo()?);
    }
    if let Some(file) = &args.export {
        let n = store.export(file)?;
        println!("exported {n} labels to {}", file.display());
    }
    if args.history {
        print_history(&store);
    }
    println!("labels: {}", store.path().display());
    Ok(ExitCode::SUCCESS)
}

/// Every change of the sidecar, one line each (and one per set-up file).
fn print_history(store: &LabelStore) {
    let history = store.history();
    if history.is_empty() {
        println!("no changes yet");
    }
    for item in history {
        let change = &item.change;
        let secs = change.time_unix_nanos / 1_000_000_000;
        println!(
            "change {} ({}): {}, {} labels, Unix time {secs} s: {}",
            item.id,
            if item.applied { "in effect" } else { "undone" },
            change.provenance.as_str(),
            change.labels.len(),
            change.note
        );
        if let Some(setup) = &change.setup {
            println!(
                "  robot  {} sha256 {}",
                setup.robot.file, setup.robot.sha256
            );
            println!(
                "  camera {} sha256 {}",
                setup.camera.file, setup.camera.sha256
            );
        }
    }
}

fn window(args: &Args) -> anyhow::Result<ExitCode> {
    let rerun = ReviewProcess {
        viewer: args.viewer.0.clone(),
        model: args.model.clone(),
        child: None,
    };
    let options = ui::LabelOptions {
        predictions: args.predictions.clone(),
        low_confidence: Some(args.low_confidence),
        start_at_s: args.at,
        window: ui::WindowOptions {
            cache_frames: None,
            open_in_rerun: Some(Box::new(rerun.into_opener())),
            screenshot: args.screenshot.clone(),
        },
    };
    ui::run(&args.session, options)?;
    println!(
        "labels: {}",
        selfsense_labeler::store::sidecar_path(&args.session).display()
    );
    if let Some(shot) = &args.screenshot {
        println!("screenshot: {}", shot.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// `O` in the window: `selfsense review SESSION` in a child process (the
/// labels it shows are the saved ones, which is every change made), stopped
/// when the window closes or `O` is pressed again.
struct ReviewProcess {
    viewer: ViewerArgs,
    model: Option<PathBuf>,
    child: Option<std::process::Child>,
}

impl ReviewProcess {
    fn into_opener(mut self) -> impl FnMut(&Path) -> Result<String, String> {
        move |session| self.open(session).map_err(|e| format!("{e:#}"))
    }

    fn open(&mut self, session: &Path) -> anyhow::Result<String> {
        self.stop();
        let exe = std::env::current_exe()?;
        let mut command = Command::new(exe);
        command.arg("review").arg(session);
        if let Some(model) = &self.model {
            command.arg("--model").arg(model);
        }
        command.args(self.viewer.to_flags());
        let mut child = command
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .stdin(Stdio::null())
            .spawn()?;
        let stdout = child
            .stdout
            .take()
            .context("no stdout from selfsense review")?;
        self.child = Some(child);
        match self.viewer.viewer {
            ViewerArg::Web => {}
            ViewerArg::Spawn => return Ok("the native viewer".to_owned()),
            ViewerArg::Connect => return Ok(self.viewer.connect_url.clone()),
            ViewerArg::None => {
                return Ok(self
                    .viewer
                    .save
                    .as_ref()
                    .map_or_else(String::new, |f| f.display().to_string()));
            }
        }
        // The web viewer's address is the review's first line of output.
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                if let Some(url) = line.strip_prefix("web viewer: ") {
                    let _ = tx.send(url.to_owned());
                }
            }
        });
        rx.recv_timeout(Duration::from_secs(30))
            .context("selfsense review did not start its web viewer within 30 s")
    }

    fn stop(&mut self) {
        if let Some(mut child) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

impl Drop for ReviewProcess {
    fn drop(&mut self) {
        self.stop();
    }
}
