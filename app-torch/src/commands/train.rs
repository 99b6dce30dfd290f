//! `selfsense train`.

use std::path::PathBuf;
use std::process::ExitCode;

use selfsense::{eprintln, println};
use selfsense_model::config::{Arch, Inputs, OptimiserKind, ProprioInput, Recipe, TrainConfig};
use selfsense_model::train::{self, RunOptions, Step, TrainReport};

/// `selfsense train dataset/ --group 1 -o runs/group1`: train the paper's
/// vision + proprioception network on one leave-one-scene-out group (CUDA
/// when present), keeping the best checkpoint by validation accuracy.
///
/// The run directory gets `best.safetensors` + `best.json` (the checkpoint
/// `eval`, `saliency` and `infer` take), `last.*` (for `--resume`),
/// `train.jsonl` (an epoch a line) and `curves.png` (loss left, accuracy
/// right; training blue, validation orange).
///
/// A loss that becomes NaN or infinite stops training with an error
/// (exit 1) before the step changes the weights; earlier epochs'
/// checkpoints and log lines stay.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// A dataset built by `selfsense dataset`.
    dataset: PathBuf,
    /// Leave-one-scene-out group: 1 front computers, 2 front towel, 3 in lab, 4 front glass unseen.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u8).range(1..=4))]
    group: u8,
    /// Run directory.
    #[arg(short, long)]
    output: PathBuf,
    /// Continue the run in the output directory from its last epoch (a
    /// last line of `train.jsonl` cut off by a crash is removed, with a
    /// warning, and its epoch trained again).
    #[arg(long)]
    resume: bool,
    /// The recipe: `paper` (the paper's network and hyper-parameters),
    /// `reference-code` (the authors' code's), `selfsense-no-mask` (with
    /// this project's augmentations; beyond the paper) or `selfsense`
    /// (also the kinematic mask; beyond the paper); the options below
    /// override its settings. docs/experiment.md lists each one's settings.
    #[arg(long, value_enum, default_value_t = RecipeArg::Paper)]
    recipe: RecipeArg,
    #[command(flatten)]
    train: TrainArgs,
}

/// Training settings shared by `train` and `experiment`: each overrides the
/// recipe's (the run's description and the experiment's report name every
/// override).
#[derive(Debug, Clone, clap::Args)]
pub struct TrainArgs {
    /// Network layout (overrides the recipe's).
    #[arg(long, value_enum)]
    pub arch: Option<ArchArg>,
    /// Passes over the training split (the paper: 24).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Items per step (the paper: 64).
    #[arg(long)]
    pub batch_size: Option<usize>,
    /// Learning rate (the paper: 0.001).
    #[arg(long)]
    pub lr: Option<f64>,
    /// Optimiser.
    #[arg(long, value_enum)]
    pub optimiser: Option<OptimiserArg>,
    /// Seed of initialisation, shuffling and flips.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Mirror training images at random (`--flip false` turns it off).
    #[arg(long, num_args = 0..=1, default_missing_value = "true", conflicts_with = "no_flip")]
    pub flip: Option<bool>,
    /// Do not mirror training images at random (`--flip false`).
    #[arg(long)]
    pub no_flip: bool,
    /// Colour jitter of training images, e.g. 0.3 (beyond the paper; 0: none).
    #[arg(long)]
    pub jitter: Option<f32>,
    /// Random crops of training images: keep a square window of side
    /// 1 - CROP … 1 of the image, e.g. 0.3 (beyond the paper; 0: none).
    #[arg(long)]
    pub crop: Option<f32>,
    /// Weigh both classes alike in the loss (beyond the paper; `--balance
    /// false` turns it off).
    #[arg(long, num_args = 0..=1, default_missing_value = "true")]
    pub balance: Option<bool>,
    /// Judge, keep and evaluate an exponential moving average of the weights
    /// with this decay a step, e.g. 0.99 (beyond the paper; 0: off).
    #[arg(long)]
    pub ema: Option<f64>,
    /// Weight of an auxiliary loss that teaches the image pathway whether
    /// each item's image shows the arms, e.g. 0.5 (beyond the paper; 0: off).
    #[arg(long, value_name = "WEIGHT")]
    pub image_loss: Option<f32>,
    /// Draw each training batch from one scene, so batch normalisation
    /// learns scene by scene (pairs with `eval --adapt-bn`; beyond the
    /// paper; `--scene-batches false` turns it off).
    #[arg(long, num_args = 0..=1, default_missing_value = "true")]
    pub scene_batches: Option<bool>,
    /// Chance that a training image showing the arms has them pasted onto
    /// another training image of no arm, cut out by the kinematic masks of
    /// a dataset built with `selfsense dataset --masks`, e.g. 0.5 (beyond
    /// the paper; 0: off).
    #[arg(long, value_name = "P")]
    pub paste: Option<f32>,
    /// Give the network, beside the image, the arms where the
    /// proprioception puts them (its kinematic mask from a dataset built
    /// with `selfsense dataset --masks`, as a fourth image channel): a
    /// kinematic forward model of the body, beyond the paper. Such a model
    /// needs the camera model wherever it runs: `eval` reads the dataset's
    /// masks, and `infer` draws them from each frame's joint states and
    /// camera info. `--proprio-mask false` turns it off.
    #[arg(long, num_args = 0..=1, default_missing_value = "true")]
    pub proprio_mask: Option<bool>,
    /// How the proprioception reaches the network: `z-scored` by the
    /// training split, or `raw-blocks` (raw, velocities then efforts then
    /// positions, as the reference code).
    #[arg(long, value_enum)]
    pub proprio_input: Option<ProprioInputArg>,
    /// Which inputs the network gets (an ablation zeroes the other, at
    /// training and evaluation alike).
    #[arg(long, value_enum)]
    pub inputs: Option<InputsArg>,
    /// Refuse a dataset whose images are not SIZE×SIZE (the size is the dataset's, `selfsense dataset --size`).
    #[arg(long, value_name = "SIZE")]
    pub image_size: Option<u32>,
    /// torchvision ResNet18 ImageNet weights as safetensors (docs/model.md shows the conversion).
    #[arg(long, value_name = "FILE")]
    pub pretrained: Option<PathBuf>,
    /// At most this many steps an epoch (0: all), for quick runs.
    #[arg(long)]
    pub max_steps: Option<usize>,
    /// libtorch CPU threads (0: libtorch's default).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Train on the CPU even when a GPU is present.
    #[arg(long)]
    pub cpu: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ArchArg {
    /// As the paper describes: ResNet18→19, fc0 51→76, 95→32→2.
    Paper,
    /// As the authors' code: ResNet18→19 with the raw 51 values, 70→50→2.
    ReferenceCode,
}

/// `--recipe`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, clap::ValueEnum)]
pub enum RecipeArg {
    /// The paper's network and hyper-parameters, flips, nothing else.
    Paper,
    /// The authors' code: its network, raw proprioception in three blocks,
    /// SGD 0.9 with the rate ×0.1 every 7 epochs, 25 epochs, batch 1.
    ReferenceCode,
    /// The paper's network with crops, balanced classes and scene batches
    /// (beyond the paper).
    SelfsenseNoMask,
    /// As `selfsense-no-mask`, plus the kinematic mask, pasted arms and
    /// colour jitter (beyond the paper; needs `dataset --masks`).
    Selfsense,
}

impl From<RecipeArg> for Recipe {
    fn from(arg: RecipeArg) -> Self {
        match arg {
            RecipeArg::Paper => Self::Paper,
            RecipeArg::ReferenceCode => Self::ReferenceCode,
            RecipeArg::SelfsenseNoMask => Self::SelfsenseNoMask,
            RecipeArg::Selfsense => Self::Selfsense,
        }
    }
}

/// `--proprio-input`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ProprioInputArg {
    /// Z-scored by the training split, for each joint velocity, effort, position.
    ZScored,
    /// Raw, in three blocks of 17 (velocities, efforts, positions).
    RawBlocks,
}

/// `--inputs`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum InputsArg {
    /// Image and proprioception.
    Both,
    /// The image only (proprioception zeroed).
    ImageOnly,
    /// The proprioception only (image zeroed).
    ProprioOnly,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum OptimiserArg {
    /// Adam, constant rate.
    Adam,
    /// SGD momentum 0.9, rate ×0.1 every 7 epochs (the reference code).
    SgdStep,
}

impl TrainArgs {
    /// The validated configuration of `recipe` for `group`: the recipe's
    /// settings with every explicit option over them.
    pub fn config_for(&self, recipe: Recipe, group: u8) -> anyhow::Result<TrainConfig> {
        let mut c = recipe.config();
        c.group = group;
        c.seed = self.seed;
        if let Some(arch) = self.arch {
            c.arch = match arch {
                ArchArg::Paper => Arch::Paper,
                ArchArg::ReferenceCode => Arch::ReferenceCode,
            };
        }
        if let Some(v) = self.epochs {
            anyhow::ensure!(v > 0, "--epochs must be at least 1");
            c.epochs = v;
        }
        if let Some(v) = self.batch_size {
            anyhow::ensure!(v > 0, "--batch-size must be at least 1");
            c.batch_size = v;
        }
        if let Some(v) = self.lr {
            anyhow::ensure!(v > 0.0 && v.is_finite(), "--lr must be positive");
            c.learning_rate = v;
        }
        if let Some(v) = self.optimiser {
            c.optimiser = match v {
                OptimiserArg::Adam => OptimiserKind::Adam,
                OptimiserArg::SgdStep => OptimiserKind::SgdStep,
            };
        }
        if self.no_flip {
            c.flip = false;
        }
        if let Some(v) = self.flip {
            c.flip = v;
        }
        if let Some(v) = self.jitter {
            anyhow::ensure!(
                (0.0..1.0).contains(&v),
                "--jitter must be at least 0 and below 1, e.g. 0.3"
            );
            c.jitter = v;
        }
        if let Some(v) = self.crop {
            anyhow::ensure!(
                (0.0..=0.9).contains(&v),
                "--crop must be between 0 and 0.9, e.g. 0.3"
            );
            c.crop = v;
        }
        if let Some(v) = self.balance {
            c.balance = v;
        }
        if let Some(v) = self.ema {
            anyhow::ensure!(
                (0.0..1.0).contains(&v),
                "--ema must be at least 0 and below 1, e.g. 0.99"
            );
            c.ema = v;
        }
        if let Some(v) = self.image_loss {
            anyhow::ensure!(
                v >= 0.0 && v.is_finite(),
                "--image-loss must be 0 (off) or positive, e.g. 0.5"
            );
            c.image_loss = v;
        }
        if let Some(v) = self.scene_batches {
            c.scene_batches = v;
        }
        if let Some(v) = self.paste {
            anyhow::ensure!(
                (0.0..=1.0).contains(&v),
                "--paste must be between 0 (off) and 1, e.g. 0.5"
            );
            c.paste = v;
        }
        if let Some(v) = self.proprio_mask {
            c.proprio_mask = v;
        }
        if let Some(v) = self.proprio_input {
            c.proprio_input = match v {
                ProprioInputArg::ZScored => ProprioInput::ZScored,
                ProprioInputArg::RawBlocks => ProprioInput::RawBlocks,
            };
        }
        if let Some(v) = self.inputs {
            c.inputs = match v {
                InputsArg::Both => Inputs::Both,
                InputsArg::ImageOnly => Inputs::ImageOnly,
                InputsArg::ProprioOnly => Inputs::ProprioOnly,
            };
        }
        if let Some(v) = self.max_steps {
            c.max_steps_per_epoch = v;
        }
        if let Some(file) = &self.pretrained {
            anyhow::ensure!(
                file.is_file(),
                "--pretrained {} does not exist",
                file.display()
            );
        }
        c.validate()
            .map_err(|problem| anyhow::anyhow!("{problem}"))?;
        Ok(c)
    }

    /// How to run.
    pub fn options(&self, resume: bool) -> RunOptions {
        selfsense_model::set_threads(self.threads);
        RunOptions {
            device: if self.cpu {
                selfsense_model::Device::Cpu
            } else {
                selfsense_model::default_device()
            },
            resume,
            pretrained: self.pretrained.clone(),
            image_size_check: self.image_size,
            items: None,
        }
    }
}

/// Trains one group with a progress bar; `label` prefixes the bar.
pub fn train_with_progress(
    dataset: &std::path::Path,
    run_dir: &std::path::Path,
    config: &TrainConfig,
    options: &RunOptions,
    label: &str,
) -> selfsense_model::Result<TrainReport> {
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{prefix} epoch {msg} [{bar:30}] {pos}/{len} steps",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar.set_prefix(label.to_owned());
    let log = run_dir.join("train.jsonl");
    if options.resume && log.is_file() {
        // Said before training starts; `train` would remove it silently.
        let (_, torn) = train::repair_log(&log)?;
        if let Some(torn) = torn {
            eprintln!("warning: {torn}: {}", log.display());
        }
    }
    let epochs = config.epochs;
    let mut on_step = |s: Step| {
        if s.step == 1 {
            bar.set_length(s.steps as u64);
        }
        bar.set_position(s.step as u64);
        bar.set_message(format!(
            "{}/{epochs} loss {:.3} acc {:.1} % {:.0} samples/s",
            s.epoch,
            s.loss,
            100.0 * s.accuracy,
            s.samples_per_sec
        ));
    };
    let report = train::train(dataset, run_dir, config, options, &mut on_step);
    bar.finish_and_clear();
    report
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let config = args.train.config_for(args.recipe.into(), args.group)?;
    let options = args.train.options(args.resume);
    eprintln!(
        "training on {}",
        selfsense_model::runtime_summary_for(options.device)
    );
    let report = train_with_progress(
        &args.dataset,
        &args.output,
        &config,
        &options,
        &format!("group {}", args.group),
    )?;
    for e in &report.epochs {
        println!(
            "epoch {:>2}: train loss {:.4} acc {:.1} % | validation loss {:.4} acc {:.1} % | {:.0} samples/s",
            e.epoch,
            e.train_loss,
            100.0 * e.train_accuracy,
            e.validation_loss,
            100.0 * e.validation_accuracy,
            e.samples_per_sec
        );
    }
    println!(
        "best: epoch {} at {:.1} % validation accuracy → {}",
        report.best_epoch,
        100.0 * report.best_validation_accuracy,
        report.run_dir.join("best.safetensors").display()
    );
    Ok(ExitCode::SUCCESS)
}
