//! `selfsense eval`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;

use selfsense::{eprintln, print, println};
use selfsense_labeler::dataset::DatasetReader;
use selfsense_model::checkpoint::Model;
use selfsense_model::eval::{Split, evaluate};

/// `selfsense eval --model runs/group1 dataset/ -o runs/group1/eval`:
/// accuracy on the group's unseen scene, and confusion matrices overall and
/// per confounding case, as `eval.json`, `eval.md` and PNGs
/// (`confusion.png`, `confusion-caseN.png`: rows actual self/environment,
/// columns predicted, colour the row's fraction, dark blue 0 to dark red 1).
///
/// A network whose outputs are NaN or infinite gives no accuracy: the
/// command fails (exit 1), saying how many predictions were not numbers,
/// and writes no report.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// A checkpoint (`best.safetensors`) or a run directory.
    #[arg(long)]
    model: PathBuf,
    /// The dataset it was trained from.
    dataset: PathBuf,
    /// Group to test (default: the one the model was trained on).
    #[arg(long, value_parser = clap::value_parser!(u8).range(1..=4))]
    group: Option<u8>,
    /// Which items: the unseen scene's confounding cases (test), its
    /// samples as recorded (unpaired), or the validation split.
    #[arg(long, value_enum, default_value_t = SplitArg::Test)]
    split: SplitArg,
    /// Output directory (default: `eval/` beside the checkpoint).
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// Re-estimate the batch-norm statistics before predicting, from the
    /// unseen scene's other footage (its samples that no test item shows;
    /// labels unread), or from the validation images with `--split
    /// validation`: test-time adaptation to the scene (beyond the paper).
    #[arg(long)]
    adapt_bn: bool,
    /// Evaluate on the CPU even when a GPU is present.
    #[arg(long)]
    cpu: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SplitArg {
    /// The unseen scene.
    Test,
    /// The held-out part of the training scenes.
    Validation,
    /// The unseen scene's samples as recorded, each with its own
    /// proprioception and label.
    Unpaired,
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let device = if args.cpu {
        selfsense_model::Device::Cpu
    } else {
        selfsense_model::default_device()
    };
    let mut model = Model::load(&args.model, device)?;
    let reader = Arc::new(DatasetReader::open(&args.dataset)?);
    anyhow::ensure!(
        reader.manifest().size == model.info.image_size,
        "the model takes {0}×{0} images and the dataset has {1}×{1}; evaluate on the dataset it was trained from",
        model.info.image_size,
        reader.manifest().size
    );
    let group = args.group.unwrap_or(model.info.train.group);
    let split = match args.split {
        SplitArg::Test => Split::Test,
        SplitArg::Validation => Split::Validation,
        SplitArg::Unpaired => Split::Unpaired,
    };
    if args.adapt_bn {
        let samples = match split {
            Split::Test | Split::Unpaired => selfsense_model::eval::adaptation_samples(
                &reader,
                group,
                selfsense_model::experiment::ADAPT_BATCH,
            )?,
            Split::Validation => {
                let g = selfsense_model::train::group(&reader, group)?;
                g.validation
                    .iter()
                    .map(|&i| Ok(selfsense_model::data::item(&reader, i)?.image))
                    .collect::<selfsense_model::Result<_>>()?
            }
        };
        let used = selfsense_model::eval::adapt_batch_norm(
            &mut model,
            &reader,
            &samples,
            selfsense_model::experiment::ADAPT_BATCH,
        )?;
        eprintln!("batch-norm statistics re-estimated from {used} images (labels unread)");
    }
    let report = evaluate(&model, &reader, group, split, 64)?;
    let dir = args.output.clone().unwrap_or_else(|| {
        let base = if args.model.is_dir() {
            args.model.clone()
        } else {
            args.model.parent().map(Path::to_owned).unwrap_or_default()
        };
        base.join("eval")
    });
    selfsense_model::figures::write_report(&report, &dir)?;
    print!("{}", report.markdown());
    println!("\nwritten to {}", dir.display());
    Ok(ExitCode::SUCCESS)
}
