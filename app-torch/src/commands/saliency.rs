//! `selfsense saliency`.

use std::path::PathBuf;
use std::process::ExitCode;

use selfsense::println;
use selfsense_labeler::dataset::DatasetReader;
use selfsense_model::checkpoint::Model;
use selfsense_model::saliency::Method;

/// `selfsense saliency --model runs/group1 dataset/ -o saliency/`: gradient
/// saliency of the image for the predicted class, for test items of the
/// model's group: `ITEM-vanilla.png` / `ITEM-guided.png` (the map, dark blue
/// 0 to dark red 1) and `ITEM-*-overlay.png` (the map over the frame, alpha
/// growing with saliency — what live inference draws).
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
    /// Items to explain (default: `--count` test items spread over the group's test split).
    #[arg(long, value_delimiter = ',')]
    items: Vec<usize>,
    /// How many test items when `--items` is not given.
    #[arg(long, default_value_t = 4)]
    count: usize,
    /// Which gradients.
    #[arg(long, value_enum, default_value_t = MethodArg::Both)]
    method: MethodArg,
    /// Overlay opacity at full saliency.
    #[arg(long, default_value_t = 0.7)]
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

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let model = Model::load(&args.model, selfsense_model::default_device())?;
    let reader = DatasetReader::open(&args.dataset)?;
    anyhow::ensure!(
        reader.manifest().size == model.info.image_size,
        "the model takes {0}×{0} images and the dataset has {1}×{1}",
        model.info.image_size,
        reader.manifest().size
    );
    let items = if args.items.is_empty() {
        let g = selfsense_model::train::group(&reader, model.info.train.group)?;
        selfsense_model::figures::spread(&g.test, args.count)
    } else {
        args.items.clone()
    };
    let methods: &[Method] = match args.method {
        MethodArg::Vanilla => &[Method::Vanilla],
        MethodArg::Guided => &[Method::Guided],
        MethodArg::Both => &[Method::Vanilla, Method::Guided],
    };
    let written = selfsense_model::figures::write_saliency(
        &model,
        &reader,
        &items,
        methods,
        args.opacity,
        &args.output,
    )?;
    println!(
        "{} figures for items {items:?} in {}",
        written.len(),
        args.output.display()
    );
    Ok(ExitCode::SUCCESS)
}
