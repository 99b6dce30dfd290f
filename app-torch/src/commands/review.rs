//! `selfsense review`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::Ordering;

use selfsense_model::checkpoint::Model;

use crate::engine::{Session, serve_until_stopped};
use crate::live::{self, Pace};
use selfsense::commands::args::{Checked, Modes, OnlyWith, ViewerArgs};
use selfsense::viewer;
use selfsense::{print, println};

/// `selfsense review session.mcap --model runs/g1`: the recording, its
/// labels, its ground truth (simulator sessions) and, with `--model`, the
/// network's predictions (or `--predictions FILE` from `selfsense infer`), as one recording in Rerun (the web viewer by
/// default); the samples where they disagree are listed with their times in
/// the `disagreements` text view, so you can jump to them.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The session file (its `.labels.ndjson` sidecar is used when present).
    session: PathBuf,
    /// A checkpoint or run directory, to add predictions.
    #[arg(long)]
    model: Option<PathBuf>,
    /// A predictions file (`selfsense infer --predictions`), instead of
    /// running --model.
    #[arg(long, value_name = "FILE", conflicts_with = "model")]
    predictions: Option<PathBuf>,
    /// Saliency every Nth sample (0: never), with --model.
    #[arg(long, default_value_t = 0, requires = "model")]
    saliency_stride: u64,
    #[command(flatten, next_help_heading = "Viewer")]
    out: Checked<ViewerArgs>,
    /// Exit when the recording has been sent instead of serving the web
    /// viewer until Ctrl-C.
    #[arg(long)]
    exit_when_done: bool,
}

impl Modes for Args {
    const MODES: &'static [OnlyWith] = &[OnlyWith {
        flags: &["exit_when_done"],
        mode: "viewer",
        values: &["web"],
    }];
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let stop = selfsense::commands::args::stop_flag()?;
    let model = args
        .model
        .as_ref()
        .map(|m| Model::load(m, selfsense_model::default_device()))
        .transpose()?;
    let source = live::session(
        &args.session,
        Pace::AsFastAsPossible,
        Arc::clone(&stop),
        None,
    )?;
    let viewer = viewer::open(
        "selfsense_review",
        &args.out.target()?,
        args.out.save.as_deref(),
    )?;
    if let Some(url) = &viewer.url {
        println!("web viewer: {url}");
    }
    let mut session = Session::new(&viewer.rec, model.as_ref(), args.saliency_stride, 1)?;
    let given = args.predictions.is_some();
    if let Some(file) = &args.predictions {
        let predictions = selfsense_labeler::exchange::import(file)?;
        anyhow::ensure!(
            !predictions.is_empty(),
            "{} holds no predictions; write one with `selfsense infer --model RUN --source mcap {} --as-fast-as-possible --predictions {}`",
            file.display(),
            args.session.display(),
            file.display()
        );
        session = session.with_predictions(&predictions);
    }
    for sample in &source.samples {
        session.log(&sample, source.skipped.load(Ordering::Relaxed))?;
    }
    source.finish()?;
    let _overlay_latencies = session.finish_overlays()?;
    session.log_disagreements()?;
    viewer.rec.flush_blocking()?;
    println!(
        "{} samples, {} disagreement(s)",
        session.count,
        session.disagreements.len()
    );
    for (t, what) in session.disagreements.iter().take(20) {
        println!("  {t:8.2} s  {what}");
    }
    if model.is_some() || given {
        print!("{}", session.confusion_markdown());
    }
    if let (Some(url), false) = (&viewer.url, args.exit_when_done) {
        serve_until_stopped(url, &stop);
    }
    Ok(ExitCode::SUCCESS)
}
