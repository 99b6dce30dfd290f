//! `selfsense saliency`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use selfsense::println;
use selfsense_labeler::dataset::DatasetReader;
use selfsense_model::checkpoint::Model;
use selfsense_model::plot;
use selfsense_model::saliency::{Input, Method, saliency};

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

/// Writes saliency figures of `items` into `dir`; returns the files written.
pub fn write_saliency(
    model: &Model,
    reader: &DatasetReader,
    items: &[usize],
    methods: &[Method],
    opacity: f32,
    dir: &Path,
) -> anyhow::Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir)?;
    let size = reader.manifest().size;
    let mut written = Vec::new();
    for &i in items {
        let item = reader
            .manifest()
            .items
            .get(i)
            .ok_or_else(|| anyhow::anyhow!("item {i} is not in the dataset"))?
            .clone();
        let mut pixels = vec![0u8; reader.image_bytes()];
        reader.read_image(item.image, &mut pixels)?;
        let proprio = reader.proprio(item.proprio).to_vec();
        let mask = if model.info.train.proprio_mask {
            let mut mask = vec![0u8; reader.image_bytes() / 3];
            reader.read_mask(item.proprio, &mut mask)?;
            Some(mask)
        } else {
            None
        };
        let input = Input {
            pixels: &pixels,
            proprio: &proprio,
            mask: mask.as_deref(),
        };
        let frame = image::RgbImage::from_raw(size, size, input.pixels.to_vec())
            .ok_or_else(|| anyhow::anyhow!("image size mismatch"))?;
        let scale = (448 / size).max(1);
        let frame = image::imageops::resize(
            &frame,
            size * scale,
            size * scale,
            image::imageops::FilterType::Nearest,
        );
        for &method in methods {
            let s = saliency(model, input, method);
            let name = match method {
                Method::Vanilla => "vanilla",
                Method::Guided => "guided",
            };
            let map = plot::saliency_rgba(&s.map, s.size, 1.0);
            let map_path = dir.join(format!("{i}-{name}.png"));
            plot::save_rgba(&map, &map_path)?;
            let overlay = plot::blend(&frame, &plot::saliency_rgba(&s.map, s.size, opacity));
            let overlay_path = dir.join(format!("{i}-{name}-overlay.png"));
            overlay.save(&overlay_path)?;
            written.extend([map_path, overlay_path]);
        }
    }
    Ok(written)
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
        spread(&g.test, args.count)
    } else {
        args.items.clone()
    };
    let methods: &[Method] = match args.method {
        MethodArg::Vanilla => &[Method::Vanilla],
        MethodArg::Guided => &[Method::Guided],
        MethodArg::Both => &[Method::Vanilla, Method::Guided],
    };
    let written = write_saliency(&model, &reader, &items, methods, args.opacity, &args.output)?;
    println!(
        "{} figures for items {items:?} in {}",
        written.len(),
        args.output.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// `count` entries spread evenly over `v`.
pub fn spread(v: &[usize], count: usize) -> Vec<usize> {
    if v.is_empty() || count == 0 {
        return Vec::new();
    }
    let count = count.min(v.len());
    (0..count).map(|k| v[k * v.len() / count]).collect()
}
