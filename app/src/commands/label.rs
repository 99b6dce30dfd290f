//! `selfsense label`.

use std::path::PathBuf;
use std::process::ExitCode;

use selfsense_labeler::auto::{self, AutoConfig};
use selfsense_labeler::exchange;
use selfsense_labeler::store::{Change, LabelStore};
use selfsense_labeler::{Provenance, Tag};

/// `selfsense label session.mcap --auto`: label every synchronised sample as
/// self or environment from the robot's kinematics (headless), or open the
/// keyboard-first review window without `--auto`; labels go to a sidecar,
/// never into the recording.
///
/// The sidecar is `SESSION.labels.ndjson`: every change is appended with its
/// provenance and time, so `--undo`/`--redo` step through the history.
/// `--export`/`--import` take `.csv` or `.ndjson`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The session file.
    session: PathBuf,
    /// Label automatically from kinematics (headless).
    #[arg(long)]
    auto: bool,
    /// Fraction of the image the robot must cover to count as self.
    #[arg(long, default_value_t = AutoConfig::default().coverage_threshold)]
    threshold: f64,
    /// Write the current labels to FILE (.csv or .ndjson).
    #[arg(long, value_name = "FILE")]
    export: Option<PathBuf>,
    /// Add labels from FILE (.csv or .ndjson) as one change.
    #[arg(long, value_name = "FILE")]
    import: Option<PathBuf>,
    /// Undo the most recent change.
    #[arg(long)]
    undo: bool,
    /// Redo the most recently undone change.
    #[arg(long)]
    redo: bool,
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    if !(args.auto || args.undo || args.redo || args.export.is_some() || args.import.is_some()) {
        return super::not_built(
            "label (the review window; --auto, --export, --import, --undo and --redo work)",
            6,
        );
    }
    let mut store = LabelStore::open_for(&args.session)?;
    if args.auto {
        let config = AutoConfig {
            coverage_threshold: args.threshold,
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
    if let Some(file) = &args.import {
        let labels = exchange::import(file)?;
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
        let labels: Vec<_> = store.current().into_values().collect();
        exchange::export(&labels, file)?;
        println!("exported {} labels to {}", labels.len(), file.display());
    }
    println!("labels: {}", store.path().display());
    Ok(ExitCode::SUCCESS)
}
