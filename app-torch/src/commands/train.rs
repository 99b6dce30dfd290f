//! `selfsense train`.

use std::path::PathBuf;
use std::process::ExitCode;

use selfsense::{eprintln, println};
use selfsense_model::config::{Arch, OptimiserKind, TrainConfig};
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
    #[command(flatten)]
    train: TrainArgs,
}

/// Training settings shared by `train` and `experiment`.
#[derive(Debug, Clone, clap::Args)]
#[expect(
    clippy::struct_excessive_bools,
    reason = "independent command-line switches"
)]
pub struct TrainArgs {
    /// Network layout.
    #[arg(long, value_enum, default_value_t = ArchArg::Paper)]
    pub arch: ArchArg,
    /// Passes over the training split (the paper: 24).
    #[arg(long, default_value_t = 24)]
    pub epochs: usize,
    /// Items per step (the paper: 64).
    #[arg(long, default_value_t = 64)]
    pub batch_size: usize,
    /// Learning rate (the paper: 0.001).
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f64,
    /// Optimiser.
    #[arg(long, value_enum, default_value_t = OptimiserArg::Adam)]
    pub optimiser: OptimiserArg,
    /// Seed of initialisation, shuffling and flips.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Do not mirror training images at random.
    #[arg(long)]
    pub no_flip: bool,
    /// Colour jitter of training images, e.g. 0.3 (beyond the paper; 0: none).
    #[arg(long, default_value_t = 0.0)]
    pub jitter: f32,
    /// Random crops of training images: keep a square window of side
    /// 1 - CROP … 1 of the image, e.g. 0.3 (beyond the paper; 0: none).
    #[arg(long, default_value_t = 0.0)]
    pub crop: f32,
    /// Weigh both classes alike in the loss (self items are a fifth of a
    /// dataset built with case 5; beyond the paper).
    #[arg(long)]
    pub balance: bool,
    /// Judge, keep and evaluate an exponential moving average of the weights
    /// with this decay a step, e.g. 0.99 (beyond the paper; 0: off).
    #[arg(long, default_value_t = 0.0)]
    pub ema: f64,
    /// Weight of an auxiliary loss that teaches the image pathway whether
    /// each item's image shows the arms, e.g. 0.5 (beyond the paper; 0: off).
    #[arg(long, default_value_t = 0.0, value_name = "WEIGHT")]
    pub image_loss: f32,
    /// Draw each training batch from one scene, so batch normalisation
    /// learns scene by scene (pairs with `eval --adapt-bn`; beyond the paper).
    #[arg(long)]
    pub scene_batches: bool,
    /// Chance that a training image showing the arms has them pasted onto
    /// another training image of no arm, cut out by the kinematic masks of
    /// a dataset built with `selfsense dataset --masks`, e.g. 0.5 (beyond
    /// the paper; 0: off).
    #[arg(long, default_value_t = 0.0, value_name = "P")]
    pub paste: f32,
    /// Give the network, beside the image, the arms where the
    /// proprioception puts them (its kinematic mask from a dataset built
    /// with `selfsense dataset --masks`, as a fourth image channel), so it
    /// compares what it feels with what it sees pixel by pixel (beyond the
    /// paper). Such a model needs the camera model wherever it runs: `eval`
    /// reads the dataset's masks, and `infer` draws them from each frame's
    /// joint states and camera info.
    #[arg(long)]
    pub proprio_mask: bool,
    /// Refuse a dataset whose images are not SIZE×SIZE (the size is the dataset's, `selfsense dataset --size`).
    #[arg(long, value_name = "SIZE")]
    pub image_size: Option<u32>,
    /// torchvision ResNet18 ImageNet weights as safetensors (docs/model.md shows the conversion).
    #[arg(long, value_name = "FILE")]
    pub pretrained: Option<PathBuf>,
    /// At most this many steps an epoch (0: all), for quick runs.
    #[arg(long, default_value_t = 0)]
    pub max_steps: usize,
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

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum OptimiserArg {
    /// Adam, constant rate.
    Adam,
    /// SGD momentum 0.9, rate ×0.1 every 7 epochs (the reference code).
    SgdStep,
}

impl TrainArgs {
    /// The validated configuration for `group`.
    pub fn config(&self, group: u8) -> anyhow::Result<TrainConfig> {
        anyhow::ensure!(self.epochs > 0, "--epochs must be at least 1");
        anyhow::ensure!(self.batch_size > 0, "--batch-size must be at least 1");
        anyhow::ensure!(
            self.lr > 0.0 && self.lr.is_finite(),
            "--lr must be positive"
        );
        anyhow::ensure!(
            (0.0..1.0).contains(&self.jitter),
            "--jitter must be at least 0 and below 1, e.g. 0.3"
        );
        anyhow::ensure!(
            (0.0..=0.9).contains(&self.crop),
            "--crop must be between 0 and 0.9, e.g. 0.3"
        );
        anyhow::ensure!(
            (0.0..1.0).contains(&self.ema),
            "--ema must be at least 0 and below 1, e.g. 0.99"
        );
        anyhow::ensure!(
            self.image_loss >= 0.0 && self.image_loss.is_finite(),
            "--image-loss must be 0 (off) or positive, e.g. 0.5"
        );
        anyhow::ensure!(
            (0.0..=1.0).contains(&self.paste),
            "--paste must be between 0 (off) and 1, e.g. 0.5"
        );
        if let Some(file) = &self.pretrained {
            anyhow::ensure!(
                file.is_file(),
                "--pretrained {} does not exist",
                file.display()
            );
        }
        Ok(TrainConfig {
            arch: match self.arch {
                ArchArg::Paper => Arch::Paper,
                ArchArg::ReferenceCode => Arch::ReferenceCode,
            },
            group,
            epochs: self.epochs,
            batch_size: self.batch_size,
            learning_rate: self.lr,
            optimiser: match self.optimiser {
                OptimiserArg::Adam => OptimiserKind::Adam,
                OptimiserArg::SgdStep => OptimiserKind::SgdStep,
            },
            seed: self.seed,
            flip: !self.no_flip,
            jitter: self.jitter,
            crop: self.crop,
            balance: self.balance,
            ema: self.ema,
            image_loss: self.image_loss,
            scene_batches: self.scene_batches,
            paste: self.paste,
            proprio_mask: self.proprio_mask,
            max_steps_per_epoch: self.max_steps,
        })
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
    let config = args.train.config(args.group)?;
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
