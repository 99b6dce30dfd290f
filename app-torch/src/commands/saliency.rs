//! `selfsense saliency`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use selfsense::println;
use selfsense_labeler::dataset::DatasetReader;
use selfsense_model::checkpoint::Model;
use selfsense_model::figures::SaliencyFigures;
use selfsense_model::saliency::{Method, Target};

/// `selfsense saliency --model runs/group1 dataset/ -o saliency/`: gradient
/// saliency (vanilla and guided) of the image for the predicted class, as
/// maps and overlays.
///
/// The maps are the paper's (FlashTorch's): the gradient of one logit to
/// the image, per pixel its largest signed value over the colour planes,
/// standardised and clipped (dark blue 0 to dark red 1, the map's mean at
/// 0.5). Without `--items`, `--per-case` test items of every confounding
/// case of the model's group, then as many environment items the network
/// calls self. Per item `ITEM-panel.png` (the frame, each method's map and
/// the map over the frame, captioned with the item's case, label,
/// prediction and p(self)), `ITEM-vanilla.png` / `ITEM-guided.png` (the
/// maps) and `ITEM-*-overlay.png`; `saliency.md` lists every panel with its
/// caption, `saliency.json` the same as data.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// A checkpoint or run directory.
    #[arg(long)]
    model: PathBuf,
    /// The dataset.
    dataset: PathBuf,
    /// Output directory.
    #[arg(short, long)]
    output: PathBuf,
    /// Items to explain (default: `--per-case` test items of every case of
    /// the model's group, and as many environment items it calls self).
    #[arg(long, value_delimiter = ',')]
    items: Vec<usize>,
    /// Test items per case, and false positives, when `--items` is not given.
    #[arg(long, default_value_t = 2)]
    per_case: usize,
    /// Seed of the items' draw.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Which class's logit to explain: the predicted one (what FlashTorch
    /// computes, whatever class it is given), the item's label, or a fixed
    /// class.
    #[arg(long, value_enum, default_value_t = ClassArg::Predicted)]
    class: ClassArg,
    /// Which gradients.
    #[arg(long, value_enum, default_value_t = MethodArg::Both)]
    method: MethodArg,
    /// Opacity of the map over the frame (FlashTorch's is 0.5).
    #[arg(long, default_value_t = 0.5)]
    opacity: f32,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MethodArg {
    /// Vanilla gradients.
    Vanilla,
    /// Guided backpropagation.
    Guided,
    /// Both.
    Both,
}

/// `--class`: which logit the maps explain.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ClassArg {
    /// The class the network predicts.
    Predicted,
    /// The item's label.
    True,
    /// Self.
    #[value(name = "self")]
    SelfClass,
    /// Environment.
    Environment,
}

impl From<ClassArg> for Target {
    fn from(c: ClassArg) -> Self {
        match c {
            ClassArg::Predicted => Self::Predicted,
            ClassArg::True => Self::True,
            ClassArg::SelfClass => Self::SelfClass,
            ClassArg::Environment => Self::Environment,
        }
    }
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(
        args.opacity.is_finite() && (0.0..=1.0).contains(&args.opacity),
        "--opacity is {}; give a value from 0 to 1",
        args.opacity
    );
    let model = Model::load(&args.model, selfsense_model::default_device())?;
    let reader = Arc::new(DatasetReader::open(&args.dataset)?);
    anyhow::ensure!(
        reader.manifest().size == model.info.image_size,
        "the model takes {0}×{0} images and the dataset has {1}×{1}",
        model.info.image_size,
        reader.manifest().size
    );
    let items = if args.items.is_empty() {
        let g = selfsense_model::train::group(&reader, model.info.train.group)?;
        selfsense_model::saliency::saliency_items(
            &model,
            &reader,
            &g.test,
            args.per_case,
            args.seed,
        )?
    } else {
        args.items.clone()
    };
    let methods: &[Method] = match args.method {
        MethodArg::Vanilla => &[Method::Vanilla],
        MethodArg::Guided => &[Method::Guided],
        MethodArg::Both => &[Method::Vanilla, Method::Guided],
    };
    let figures = SaliencyFigures {
        methods,
        target: args.class.into(),
        opacity: args.opacity,
    };
    let entries = selfsense_model::figures::write_saliency_figures(
        &model,
        &reader,
        &items,
        &figures,
        &args.output,
    )?;
    let false_positives = entries.iter().filter(|e| e.false_positive()).count();
    println!(
        "{} items ({false_positives} environment items called self) in {}; index {}",
        entries.len(),
        args.output.display(),
        args.output.join("saliency.md").display()
    );
    Ok(ExitCode::SUCCESS)
}
