//! Training one leave-one-scene-out group: cross-entropy, the paper's
//! defaults, best-by-validation checkpoint, resume, a JSON-lines log.
//!
//! A run directory holds `best.safetensors` (+ `.json`), `last.safetensors`
//! (+ `.json`, for `--resume`; with a weight average also
//! `last-average.safetensors`), `train.jsonl` (one line an epoch) and
//! `curves.png`.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use serde::{Deserialize, Serialize};
use tch::nn::OptimizerConfig as _;
use tch::{Device, nn};

use selfsense_body::rng::Rng;
use selfsense_labeler::dataset::{DatasetReader, Group};
use selfsense_labeler::label::Tag;

use crate::checkpoint::Model;
use crate::config::{CheckpointInfo, OptimiserKind, TrainConfig};
use crate::data::{AugmentSettings, Loader, Normaliser, Paste, PlannedBatch};
use crate::error::{Error, Result};
use crate::eval::predict;

/// The training split's environment images (each once), as backgrounds for
/// `TrainConfig::paste`.
fn paste_backgrounds(reader: &DatasetReader, train: &[usize], probability: f32) -> Paste {
    let manifest = reader.manifest();
    let mut backgrounds: Vec<usize> = train
        .iter()
        .filter_map(|&i| manifest.items.get(i))
        .map(|item| item.image)
        .filter(|&s| {
            manifest
                .samples
                .get(s)
                .is_some_and(|sample| sample.tag == selfsense_labeler::Tag::Environment)
        })
        .collect();
    backgrounds.sort_unstable();
    backgrounds.dedup();
    Paste {
        probability,
        backgrounds,
    }
}

/// One epoch's figures, a line of `train.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochLog {
    /// 1-based.
    pub epoch: usize,
    /// Mean training loss.
    pub train_loss: f64,
    /// Training accuracy (with augmentation, in training mode).
    pub train_accuracy: f64,
    /// Mean validation loss.
    pub validation_loss: f64,
    /// Validation accuracy.
    pub validation_accuracy: f64,
    /// Learning rate used.
    pub learning_rate: f64,
    /// Training samples per second (compute and loading).
    pub samples_per_sec: f64,
    /// Wall time of the epoch, training and validation.
    pub seconds: f64,
}

impl EpochLog {
    /// The first figure that is not a finite number, by its field name:
    /// JSON has no NaN, and serde would write `null`, which no log reader
    /// (`--resume` included) reads back as a number.
    #[must_use]
    pub fn non_finite_field(&self) -> Option<(&'static str, f64)> {
        [
            ("train_loss", self.train_loss),
            ("train_accuracy", self.train_accuracy),
            ("validation_loss", self.validation_loss),
            ("validation_accuracy", self.validation_accuracy),
            ("learning_rate", self.learning_rate),
            ("samples_per_sec", self.samples_per_sec),
            ("seconds", self.seconds),
        ]
        .into_iter()
        .find(|(_, v)| !v.is_finite())
    }
}

/// A last line of `train.jsonl` that was cut off (a crash while it was
/// written), which [`repair_log`] removed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TornLine {
    /// Its 1-based line number.
    pub line: usize,
    /// Its length in bytes.
    pub bytes: usize,
}

impl std::fmt::Display for TornLine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "line {} of the training log ({} bytes) was cut off, as a crash while writing it leaves it; it is ignored and removed, and its epoch is trained again",
            self.line, self.bytes
        )
    }
}

/// The epochs of a run's `train.jsonl` (for `--resume`), after removing a
/// torn last line: one without its newline that does not parse, which is
/// what a crash while writing leaves (each line is synced before the next
/// epoch starts, so only the last can be torn). A last line that parses
/// but lacks its newline gets one, so the next epoch's line does not join
/// it. Returns the epochs and the line removed, if any.
///
/// # Errors
/// The log cannot be read or rewritten, or a line other than a torn last
/// one does not parse (the message names the line).
pub fn repair_log(path: &Path) -> Result<(Vec<EpochLog>, Option<TornLine>)> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| Error::io("reading the training log to resume", path, e))?;
    let (complete, tail) = match text.rfind('\n') {
        Some(end) => text.split_at(end + 1),
        None => ("", text.as_str()),
    };
    let mut epochs = Vec::new();
    for (k, line) in complete.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        epochs.push(
            serde_json::from_str(line).map_err(|e| Error::Checkpoint {
                problem: format!(
                    "line {} of the training log does not parse ({e}); fix or delete that line (one epoch a line), or start a new run in another -o",
                    k + 1
                ),
                path: path.to_owned(),
            })?,
        );
    }
    let mut torn = None;
    if !tail.trim().is_empty() {
        let line = complete.lines().count() + 1;
        let mut file = std::fs::OpenOptions::new()
            .append(true)
            .open(path)
            .map_err(|e| Error::io("repairing the training log", path, e))?;
        if let Ok(entry) = serde_json::from_str::<EpochLog>(tail) {
            epochs.push(entry);
            file.write_all(b"\n")
        } else {
            torn = Some(TornLine {
                line,
                bytes: tail.len(),
            });
            file.set_len(complete.len() as u64)
        }
        .and_then(|()| file.sync_data())
        .map_err(|e| Error::io("repairing the training log", path, e))?;
    }
    Ok((epochs, torn))
}

/// Progress of a step, for a progress bar.
#[derive(Debug, Clone, Copy)]
pub struct Step {
    /// 1-based epoch.
    pub epoch: usize,
    /// Steps done this epoch.
    pub step: usize,
    /// Steps this epoch.
    pub steps: usize,
    /// Running mean loss this epoch.
    pub loss: f64,
    /// Running accuracy this epoch.
    pub accuracy: f64,
    /// Samples per second this epoch.
    pub samples_per_sec: f64,
}

/// What a finished run reached.
#[derive(Debug, Clone)]
pub struct TrainReport {
    /// The run directory.
    pub run_dir: PathBuf,
    /// Every epoch, including resumed ones.
    pub epochs: Vec<EpochLog>,
    /// Epoch of `best.safetensors`.
    pub best_epoch: usize,
    /// Its validation accuracy.
    pub best_validation_accuracy: f64,
}

/// How to run training (as opposed to what to train, [`TrainConfig`]).
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Where to compute.
    pub device: Device,
    /// Continue the run in the directory.
    pub resume: bool,
    /// torchvision ResNet18 weights (safetensors) for the backbone.
    pub pretrained: Option<PathBuf>,
    /// Refuse a dataset whose images are not this size.
    pub image_size_check: Option<u32>,
    /// Train and validate on these items instead of the dataset's group
    /// `TrainConfig::group` (an experiment's nested folds inside a group's
    /// training scenes); `None` for the dataset's own groups.
    pub items: Option<Group>,
}

impl RunOptions {
    /// A fresh run on `device`: no resume, random initialisation, any image
    /// size, the dataset's own groups.
    #[must_use]
    pub fn fresh(device: Device) -> Self {
        Self {
            device,
            resume: false,
            pretrained: None,
            image_size_check: None,
            items: None,
        }
    }
}

/// The largest image side at which batch 1 cannot train: ResNet18 halves
/// the side five times, so its last feature map is 1×1 up to this side.
pub const BATCH_ONE_MIN_SIZE: u32 = 32;

/// Group `number` (1–4) of the dataset.
///
/// # Errors
/// No such group.
pub fn group(reader: &DatasetReader, number: u8) -> Result<&Group> {
    reader
        .manifest()
        .groups
        .iter()
        .find(|g| g.number == number)
        .ok_or_else(|| {
            Error::InvalidArgument(format!(
                "the dataset has no group {number}; groups are 1 to 4 (test scene front computers, front towel, in lab, front glass)"
            ))
        })
}

/// The learning rate of `epoch` (1-based).
#[must_use]
pub fn learning_rate(config: &TrainConfig, epoch: usize) -> f64 {
    match config.optimiser {
        OptimiserKind::Adam => config.learning_rate,
        OptimiserKind::SgdStep => config.learning_rate * 0.1f64.powi(((epoch - 1) / 7) as i32),
    }
}

/// Cross-entropy weights that make both classes of `items` count alike:
/// `n / (2 n_class)` each, environment first as the logits are (a class
/// absent from the split gets 1).
///
/// # Errors
/// An item index outside the dataset.
pub fn class_weights(reader: &DatasetReader, items: &[usize]) -> Result<tch::Tensor> {
    let mut counts = [0usize; 2];
    for &i in items {
        counts[usize::from(crate::data::item(reader, i)?.tag == Tag::SelfInView)] += 1;
    }
    Ok(tch::Tensor::from_slice(&balanced_weights(counts)))
}

/// `n / (2 n_class)` for each class count (1 for an absent class): the
/// weighted counts are then equal.
#[must_use]
pub fn balanced_weights(counts: [usize; 2]) -> [f32; 2] {
    let n = counts.iter().sum::<usize>() as f32;
    counts.map(|c| if c == 0 { 1.0 } else { n / (2.0 * c as f32) })
}

/// An exponential moving average of a model's variables (Polyak
/// averaging, batch-norm statistics included): after every step
/// `average ← d·average + (1 − d)·weights`, with the decay warmed up as
/// `min(decay, (1 + t) / (10 + t))` at step `t`, so the average forgets the
/// random start and spans about the last tenth of a short run.
struct WeightAverage {
    model: Model,
    pairs: Vec<(tch::Tensor, tch::Tensor)>,
    decay: f64,
    steps: u64,
}

impl WeightAverage {
    /// Averages `source` into `average` (same network), `steps` already taken.
    fn new(source: &Model, average: Model, decay: f64, steps: u64) -> Result<Self> {
        let mut from = source.vs.variables();
        let mut names: Vec<_> = average.vs.variables().into_iter().collect();
        names.sort_by(|a, b| a.0.cmp(&b.0));
        let pairs = names
            .into_iter()
            .map(|(name, avg)| {
                from.remove(&name).map(|w| (w, avg)).ok_or_else(|| {
                    Error::InvalidArgument(format!(
                        "{name} is missing from the network being averaged"
                    ))
                })
            })
            .collect::<Result<_>>()?;
        Ok(Self {
            model: average,
            pairs,
            decay,
            steps,
        })
    }

    /// The decay of the next step.
    fn next_decay(&self) -> f64 {
        let t = self.steps as f64;
        self.decay.min((1.0 + t) / (10.0 + t))
    }

    /// Folds the current weights into the average.
    fn update(&mut self) {
        let d = self.next_decay();
        tch::no_grad(|| {
            for (weights, average) in &mut self.pairs {
                let _ = average.lerp_(weights, 1.0 - d);
            }
        });
        self.steps += 1;
    }
}

/// Trains `config.group` of the dataset in `dataset` into `run_dir`.
/// With `resume`, continues from `run_dir/last.safetensors` and its log
/// (the optimiser's moments restart; weights, epoch count and best
/// checkpoint carry on). `pretrained` loads torchvision ResNet18 weights
/// into the backbone first.
///
/// # Errors
/// Unreadable dataset, bad settings, or files that cannot be written.
pub fn train(
    dataset: &Path,
    run_dir: &Path,
    config: &TrainConfig,
    options: &RunOptions,
    on_step: &mut dyn FnMut(Step),
) -> Result<TrainReport> {
    let RunOptions {
        device,
        resume,
        pretrained,
        image_size_check,
        items: own_items,
    } = options.clone();
    let pretrained = pretrained.as_deref();
    if config.epochs == 0 || config.batch_size == 0 || config.learning_rate <= 0.0 {
        return Err(Error::InvalidArgument(
            "epochs, batch size and learning rate must be positive".to_owned(),
        ));
    }
    if !(config.image_loss >= 0.0 && config.image_loss.is_finite()) {
        return Err(Error::InvalidArgument(format!(
            "the image loss weight must be 0 (off) or positive, e.g. 0.5, not {}",
            config.image_loss
        )));
    }
    if !(0.0..=1.0).contains(&config.paste) {
        return Err(Error::InvalidArgument(format!(
            "the paste probability must be between 0 (off) and 1, e.g. 0.5, not {}",
            config.paste
        )));
    }
    if !(0.0..1.0).contains(&config.ema) {
        return Err(Error::InvalidArgument(format!(
            "the weight average's decay must be at least 0 and below 1 (0.99 is typical), not {}",
            config.ema
        )));
    }
    let reader = Arc::new(DatasetReader::open(dataset)?);
    if let Some(size) = image_size_check
        && size != reader.manifest().size
    {
        return Err(Error::InvalidArgument(format!(
            "the dataset's images are {0}×{0}, not {size}×{size}; rebuild it with `selfsense dataset --size {size}` or leave --image-size out",
            reader.manifest().size
        )));
    }
    if config.batch_size == 1 && reader.manifest().size <= BATCH_ONE_MIN_SIZE {
        return Err(Error::InvalidArgument(format!(
            "batch 1 needs images larger than {BATCH_ONE_MIN_SIZE}², and {} has {1}×{1}: ResNet18's last feature map is then 1×1, and batch normalisation of one value per channel is undefined; pass --batch-size 2 or more, or rebuild the dataset with a larger --size",
            dataset.display(),
            reader.manifest().size
        )));
    }
    if config.paste > 0.0 && !reader.has_masks() {
        return Err(Error::InvalidArgument(format!(
            "pasting arms onto other backgrounds needs the arms' masks, which {} lacks; rebuild it with `selfsense dataset --masks`, or leave --paste out",
            dataset.display()
        )));
    }
    if config.proprio_mask && !reader.has_masks() {
        return Err(Error::InvalidArgument(format!(
            "showing the network where the proprioception puts the arms needs the arms' masks, which {} lacks; rebuild it with `selfsense dataset --masks`, or leave --proprio-mask out",
            dataset.display()
        )));
    }
    let g = match own_items {
        Some(g) => g,
        None => group(&reader, config.group)?.clone(),
    };
    if g.train.is_empty() || g.validation.is_empty() {
        return Err(Error::InvalidArgument(format!(
            "group {} has {} training and {} validation items; build the dataset from more samples",
            g.number,
            g.train.len(),
            g.validation.len()
        )));
    }
    std::fs::create_dir_all(run_dir)
        .map_err(|e| Error::io("creating the run directory", run_dir, e))?;
    let log_path = run_dir.join("train.jsonl");
    let last_path = run_dir.join("last.safetensors");
    let best_path = run_dir.join("best.safetensors");
    let last_average_path = run_dir.join("last-average.safetensors");
    let (mut model, mut epochs) = if resume {
        let model = Model::load(&last_path, device)?;
        // A torn last line is removed here (call `repair_log` first to
        // report it).
        let (epochs, _torn) = repair_log(&log_path)?;
        let epochs: Vec<EpochLog> = epochs.into_iter().take(model.info.epoch).collect();
        (model, epochs)
    } else {
        // A run that stopped before its first epoch's line (a diverged
        // first epoch) leaves only an empty log: nothing to keep.
        let holds_run =
            last_path.exists() || std::fs::metadata(&log_path).is_ok_and(|m| m.len() > 0);
        if holds_run {
            return Err(Error::InvalidArgument(format!(
                "{} already holds a run; pass --resume to continue it or choose another -o",
                run_dir.display()
            )));
        }
        let normaliser = Normaliser::for_config(&reader, &g.train, config)?;
        let info = CheckpointInfo {
            format: crate::config::CHECKPOINT_FORMAT,
            arch: config.arch,
            image_size: reader.manifest().size,
            proprio_mean: normaliser.mean,
            proprio_std: normaliser.std,
            train: config.clone(),
            epoch: 0,
            validation_accuracy: 0.0,
            test_scene: g.test_scene.clone(),
        };
        let mut model = Model::new(info, device, config.seed);
        if let Some(file) = pretrained {
            model.load_backbone(file)?;
        }
        (model, Vec::new())
    };
    let mut best = epochs
        .iter()
        .map(|e| (e.epoch, e.validation_accuracy))
        .fold((0, -1.0), |a, b| if b.1 > a.1 { b } else { a });
    let mut average = if config.ema > 0.0 {
        let copy = if resume && last_average_path.exists() {
            Model::load(&last_average_path, device)?
        } else {
            let mut copy = Model::new(model.info.clone(), device, config.seed);
            copy.vs.copy(&model.vs)?;
            copy
        };
        let steps_done =
            epochs.len() * limit_items(g.train.len(), config).div_ceil(config.batch_size);
        Some(WeightAverage::new(
            &model,
            copy,
            config.ema,
            steps_done as u64,
        )?)
    } else {
        None
    };
    let normaliser = Arc::new(model.normaliser());
    let paste = paste_for(&reader, &g.train, config);
    let mut optimiser = optimiser_for(config, &model.vs)?;
    // The auxiliary image head (`TrainConfig::image_loss`): its own store
    // and optimiser, so the network and its checkpoints stay as they are.
    let image_head_path = run_dir.join("last-image-head.safetensors");
    let mut image_head = if config.image_loss > 0.0 {
        let mut vs = nn::VarStore::new(device);
        let head = nn::linear(
            vs.root() / "image_head",
            crate::net::IMAGE_FEATURES,
            crate::net::CLASSES,
            nn::LinearConfig::default(),
        );
        if resume && image_head_path.exists() {
            vs.load(&image_head_path)?;
        }
        let optimiser = optimiser_for(config, &vs)?;
        Some((vs, head, optimiser))
    } else {
        None
    };
    let class_weights = if config.balance {
        Some(class_weights(&reader, &g.train)?.to_device(device))
    } else {
        None
    };
    let mut log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log_path)
        .map_err(|e| Error::io("opening the training log", &log_path, e))?;
    for epoch in epochs.len() + 1..=config.epochs {
        let started = Instant::now();
        let lr = learning_rate(config, epoch);
        optimiser.set_lr(lr);
        if let Some((_, _, head_optimiser)) = &mut image_head {
            head_optimiser.set_lr(lr);
        }
        let plan = epoch_plan(&reader, &g.train, config, paste.clone(), epoch)?;
        let steps = plan.len();
        let loader = Loader::start_planned(Arc::clone(&reader), plan, Arc::clone(&normaliser))?;
        let (mut seen, mut correct, mut loss_sum) = (0usize, 0i64, 0f64);
        for (step, batch) in loader.enumerate() {
            let batch = batch?;
            // One step's forward and backward pass: a failed allocation in
            // it is an error naming the batch size, not a panic.
            let (loss_value, right) = crate::memory::guard(
                "training",
                config.batch_size.min(g.train.len()),
                device,
                || {
                    let (images, proprio, labels) = batch.to(device);
                    let (features, logits) = model.net.features_and_logits(&images, &proprio, true);
                    let loss = logits.cross_entropy_loss(
                        &labels,
                        class_weights.as_ref(),
                        tch::Reduction::Mean,
                        -100,
                        0.0,
                    );
                    // Checked before the step, so no NaN reaches the weights
                    // (and the checkpoints of earlier epochs stay as they are).
                    let loss_value = loss.double_value(&[]);
                    if !loss_value.is_finite() {
                        return Err(diverged(epoch, step + 1, loss_value, run_dir));
                    }
                    if let Some((_, head, head_optimiser)) = &mut image_head {
                        let shown = image_labels(&reader, &batch.items)?.to_device(device);
                        let image_loss = features.apply(&*head).cross_entropy_for_logits(&shown);
                        optimiser.zero_grad();
                        head_optimiser.zero_grad();
                        (&loss + image_loss * f64::from(config.image_loss)).backward();
                        optimiser.step();
                        head_optimiser.step();
                    } else {
                        optimiser.backward_step(&loss);
                    }
                    let right = logits
                        .argmax(-1, false)
                        .eq_tensor(&labels)
                        .sum(tch::Kind::Int64)
                        .int64_value(&[]);
                    Ok((loss_value, right))
                },
            )?;
            if let Some(average) = &mut average {
                average.update();
            }
            let n = batch.items.len();
            seen += n;
            loss_sum += loss_value * n as f64;
            correct += right;
            on_step(Step {
                epoch,
                step: step + 1,
                steps,
                loss: loss_sum / seen as f64,
                accuracy: correct as f64 / seen as f64,
                samples_per_sec: seen as f64 / started.elapsed().as_secs_f64(),
            });
        }
        let train_secs = started.elapsed().as_secs_f64();
        let judged = average.as_ref().map_or(&model, |a| &a.model);
        let (predictions, validation_loss) =
            predict(judged, &reader, &g.validation, config.batch_size)?;
        let validation_accuracy =
            predictions.iter().filter(|p| p.correct()).count() as f64 / predictions.len() as f64;
        let entry = EpochLog {
            epoch,
            train_loss: loss_sum / seen.max(1) as f64,
            train_accuracy: correct as f64 / seen.max(1) as f64,
            validation_loss,
            validation_accuracy,
            learning_rate: lr,
            samples_per_sec: seen as f64 / train_secs,
            seconds: started.elapsed().as_secs_f64(),
        };
        if let Some((field, value)) = entry.non_finite_field() {
            return Err(Error::NotFinite(format!(
                "epoch {epoch}'s {field} is {value}, which the training log cannot hold; training stopped before this epoch's checkpoints and log line were written: train again with a lower --lr: {}",
                run_dir.display()
            )));
        }
        model.info.epoch = epoch;
        model.info.validation_accuracy = validation_accuracy;
        model.save(&last_path)?;
        if let Some((vs, _, _)) = &image_head {
            vs.save(&image_head_path)?;
        }
        if let Some(average) = &mut average {
            average.model.info.epoch = epoch;
            average.model.info.validation_accuracy = validation_accuracy;
            average.model.save(&last_average_path)?;
        }
        if validation_accuracy > best.1 {
            best = (epoch, validation_accuracy);
            average
                .as_ref()
                .map_or(&model, |a| &a.model)
                .save(&best_path)?;
        }
        let line =
            serde_json::to_string(&entry).map_err(|e| Error::InvalidArgument(e.to_string()))?;
        writeln!(log, "{line}")
            .and_then(|()| log.sync_data())
            .map_err(|e| Error::io("writing the training log", &log_path, e))?;
        epochs.push(entry);
    }
    crate::plot::training_curves(&epochs, &run_dir.join("curves.png"))?;
    Ok(TrainReport {
        run_dir: run_dir.to_owned(),
        epochs,
        best_epoch: best.0,
        best_validation_accuracy: best.1,
    })
}

/// Training stopped on a loss that is not a finite number.
fn diverged(epoch: usize, step: usize, loss: f64, run_dir: &Path) -> Error {
    let kept = if epoch > 1 {
        format!(
            "the checkpoints of the epochs before {epoch} are kept: continue from them with --resume and a lower --lr"
        )
    } else {
        "no checkpoint was written: train again with a lower --lr".to_owned()
    };
    Error::NotFinite(format!(
        "the training loss is {loss} at epoch {epoch}, step {step}: training diverged and was stopped before that step changed the weights; {kept}: {}",
        run_dir.display()
    ))
}

/// The batches of training epoch `epoch` (1-based) of the split `train`
/// and each item's augmentation, as [`train`] trains them: the split cut
/// to `max_steps_per_epoch` batches, then shuffled by the generator of
/// stream `1000 + epoch` and cut into batches ([`crate::data::batches_of`]),
/// or, with `scene_batches`, grouped into scene batches by the generator
/// of stream `2000 + epoch` ([`scene_batches`]); then, batch by batch and
/// item by item, the augmentations drawn from the first generator
/// ([`crate::data::augments_for`]). `paste` is the background list
/// (`paste_backgrounds`) when the configuration pastes.
///
/// # Errors
/// An item index outside the dataset.
pub fn epoch_plan(
    reader: &DatasetReader,
    train: &[usize],
    config: &TrainConfig,
    paste: Option<Arc<Paste>>,
    epoch: usize,
) -> Result<Vec<PlannedBatch>> {
    let mut items = train.to_vec();
    items.truncate(limit_items(items.len(), config));
    let settings = AugmentSettings {
        flip: config.flip,
        jitter: config.jitter,
        crop: config.crop,
        paste,
    };
    let mut rng = Rng::new(config.seed, 1000 + epoch as u64);
    let batches = if config.scene_batches {
        let mut order = Rng::new(config.seed, 2000 + epoch as u64);
        scene_batches(reader, &items, config.batch_size, &mut order)?
    } else {
        selfsense_labeler::dataset::shuffle(&mut items, &mut rng);
        crate::data::batches_of(&items, config.batch_size)
    };
    Ok(batches
        .into_iter()
        .map(|items| {
            let augment = crate::data::augments_for(reader, &items, &settings, &mut rng);
            PlannedBatch { items, augment }
        })
        .collect())
}

/// The training split's backgrounds for pasting under `config` (`None`
/// when it does not paste), as [`train`] uses them.
#[must_use]
pub fn paste_for(
    reader: &DatasetReader,
    train: &[usize],
    config: &TrainConfig,
) -> Option<Arc<Paste>> {
    (config.paste > 0.0).then(|| Arc::new(paste_backgrounds(reader, train, config.paste)))
}

/// The configured optimiser over `vs`'s trainable variables.
fn optimiser_for(config: &TrainConfig, vs: &nn::VarStore) -> Result<nn::Optimizer> {
    Ok(match config.optimiser {
        OptimiserKind::Adam => nn::Adam::default().build(vs, config.learning_rate)?,
        OptimiserKind::SgdStep => nn::Sgd {
            momentum: 0.9,
            ..nn::Sgd::default()
        }
        .build(vs, config.learning_rate)?,
    })
}

/// Batches of `items` that each hold one scene's items (the scene of the
/// item's image): each scene's items shuffled and cut into batches of
/// `batch_size` ([`crate::data::batches_of`]: a lone last item joins the
/// batch before it), then the batches of all scenes shuffled together.
///
/// # Errors
/// An item index outside the dataset.
pub fn scene_batches(
    reader: &DatasetReader,
    items: &[usize],
    batch_size: usize,
    rng: &mut Rng,
) -> Result<Vec<Vec<usize>>> {
    let manifest = reader.manifest();
    let keyed = items
        .iter()
        .map(|&i| {
            let image = crate::data::item(reader, i)?.image;
            manifest
                .samples
                .get(image)
                .and_then(|s| manifest.sessions.get(s.session))
                .map(|s| (s.scene.as_str(), i))
                .ok_or_else(|| {
                    Error::InvalidArgument(format!(
                        "item {i} names image sample {image}, which the dataset does not have; rebuild the dataset"
                    ))
                })
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(batches_by_key(keyed, batch_size, rng))
}

/// Items grouped by key, each group shuffled and cut into batches, the
/// batches of all groups then shuffled together.
fn batches_by_key<K: Ord>(
    keyed: Vec<(K, usize)>,
    batch_size: usize,
    rng: &mut Rng,
) -> Vec<Vec<usize>> {
    let mut groups: std::collections::BTreeMap<K, Vec<usize>> = std::collections::BTreeMap::new();
    for (key, item) in keyed {
        groups.entry(key).or_default().push(item);
    }
    let mut batches = Vec::new();
    for items in groups.values_mut() {
        selfsense_labeler::dataset::shuffle(items, rng);
        batches.extend(crate::data::batches_of(items, batch_size));
    }
    selfsense_labeler::dataset::shuffle(&mut batches, rng);
    batches
}

/// Whether each item's image shows the arms (its image sample's own
/// label: 1 self, 0 environment), for the auxiliary image loss. Cases 3
/// and 4 differ here from the item's label.
///
/// # Errors
/// An item index outside the dataset.
pub fn image_labels(reader: &DatasetReader, items: &[usize]) -> Result<tch::Tensor> {
    let samples = &reader.manifest().samples;
    let shown = items
        .iter()
        .map(|&i| {
            let image = crate::data::item(reader, i)?.image;
            samples
                .get(image)
                .map(|s| i64::from(s.tag == Tag::SelfInView))
                .ok_or_else(|| {
                    Error::InvalidArgument(format!(
                        "item {i} names image sample {image}, which the dataset does not have; rebuild the dataset"
                    ))
                })
        })
        .collect::<Result<Vec<i64>>>()?;
    Ok(tch::Tensor::from_slice(&shown))
}

/// Items of the training split used an epoch (`max_steps_per_epoch`).
fn limit_items(available: usize, config: &TrainConfig) -> usize {
    if config.max_steps_per_epoch > 0 {
        available.min(config.max_steps_per_epoch * config.batch_size)
    } else {
        available
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[allow(clippy::float_cmp, reason = "the weights are exact binary fractions")]
    fn balanced_weights_make_both_classes_count_alike() {
        // A dataset with case 5: four environment items to one self item.
        let w = balanced_weights([400, 100]);
        assert_eq!(w, [0.625, 2.5]);
        assert_eq!(w[0] * 400.0, w[1] * 100.0);
        assert_eq!(balanced_weights([10, 10]), [1.0, 1.0]);
        assert_eq!(balanced_weights([0, 7]), [1.0, 0.5]);
    }

    #[test]
    #[allow(clippy::float_cmp, reason = "Adam's rate is passed through untouched")]
    fn the_reference_codes_rate_falls_tenfold_every_seven_epochs() {
        let sgd = TrainConfig {
            optimiser: OptimiserKind::SgdStep,
            learning_rate: 0.01,
            ..TrainConfig::default()
        };
        for (epoch, rate) in [
            (1, 0.01),
            (7, 0.01),
            (8, 0.001),
            (14, 0.001),
            (15, 1e-4),
            (24, 1e-5),
        ] {
            let got = learning_rate(&sgd, epoch);
            assert!(
                (got - rate).abs() < rate * 1e-9,
                "epoch {epoch}: {got} against {rate}"
            );
        }
        let adam = TrainConfig::default();
        assert_eq!(learning_rate(&adam, 1), adam.learning_rate);
        assert_eq!(learning_rate(&adam, 24), adam.learning_rate);
    }

    #[test]
    fn scene_batches_hold_one_scene_each_and_every_item_once() {
        // Items 0..50 in three "scenes" by item % 3.
        let keyed: Vec<(usize, usize)> = (0..50).map(|i| (i % 3, i)).collect();
        let batches = batches_by_key(keyed.clone(), 8, &mut Rng::new(7, 1));
        for batch in &batches {
            assert!(batch.iter().all(|&i| i % 3 == batch[0] % 3), "{batch:?}");
            assert!(!batch.is_empty() && batch.len() <= 9);
        }
        let mut all: Vec<usize> = batches.iter().flatten().copied().collect();
        all.sort_unstable();
        assert_eq!(all, (0..50).collect::<Vec<_>>());
        // Scenes of 17, 17 and 16 items: 8 + 9 (no lone item), 8 + 9 and
        // 8 + 8, never one batch across two scenes.
        assert_eq!(batches.len(), 6);
        // Scenes are interleaved, not one after another, and the order is
        // the seed's.
        let scenes: Vec<usize> = batches.iter().map(|b| b[0] % 3).collect();
        let changes = scenes.windows(2).filter(|w| w[0] != w[1]).count();
        assert!(changes > 2, "scenes one after another: {scenes:?}");
        assert_eq!(
            batches,
            batches_by_key(keyed.clone(), 8, &mut Rng::new(7, 1))
        );
        assert_ne!(batches, batches_by_key(keyed, 8, &mut Rng::new(8, 1)));
    }

    fn epoch_line(epoch: usize) -> String {
        serde_json::to_string(&EpochLog {
            epoch,
            train_loss: 0.5,
            train_accuracy: 0.75,
            validation_loss: 0.6,
            validation_accuracy: 0.7,
            learning_rate: 1e-3,
            samples_per_sec: 100.0,
            seconds: 2.0,
        })
        .unwrap()
    }

    #[test]
    fn a_torn_last_log_line_is_ignored_and_removed_on_resume() {
        let dir = tempfile::tempdir().unwrap();
        let log = dir.path().join("train.jsonl");
        let good = format!("{}\n{}\n", epoch_line(1), epoch_line(2));
        let torn = &epoch_line(3)[..20];
        std::fs::write(&log, format!("{good}{torn}")).unwrap();
        let (epochs, removed) = repair_log(&log).unwrap();
        assert_eq!(epochs.iter().map(|e| e.epoch).collect::<Vec<_>>(), [1, 2]);
        assert_eq!(removed, Some(TornLine { line: 3, bytes: 20 }));
        assert!(removed.unwrap().to_string().contains("line 3"));
        assert_eq!(
            std::fs::read_to_string(&log).unwrap(),
            good,
            "the fragment is cut, so the next line starts on its own"
        );
        // Nothing torn: nothing changes.
        assert_eq!(repair_log(&log).unwrap().1, None);
        assert_eq!(std::fs::read_to_string(&log).unwrap(), good);
    }

    #[test]
    fn a_whole_last_log_line_without_its_newline_is_kept_and_ended() {
        let dir = tempfile::tempdir().unwrap();
        let log = dir.path().join("train.jsonl");
        std::fs::write(&log, format!("{}\n{}", epoch_line(1), epoch_line(2))).unwrap();
        let (epochs, removed) = repair_log(&log).unwrap();
        assert_eq!(epochs.len(), 2);
        assert_eq!(removed, None);
        assert!(std::fs::read_to_string(&log).unwrap().ends_with("}\n"));
    }

    #[test]
    fn an_unreadable_log_line_before_the_last_is_an_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let log = dir.path().join("train.jsonl");
        let null_loss = epoch_line(2).replace("0.5", "null");
        std::fs::write(
            &log,
            format!("{}\n{null_loss}\n{}\n", epoch_line(1), epoch_line(3)),
        )
        .unwrap();
        let err = repair_log(&log).unwrap_err().to_string();
        assert!(
            err.contains("line 2 of the training log does not parse")
                && err.ends_with("train.jsonl"),
            "{err}"
        );
    }

    #[test]
    fn a_non_finite_figure_is_named_before_it_could_be_logged_as_null() {
        let mut entry: EpochLog = serde_json::from_str(&epoch_line(1)).unwrap();
        assert!(entry.non_finite_field().is_none());
        entry.validation_loss = f64::NAN;
        assert!(matches!(entry.non_finite_field(), Some(("validation_loss", v)) if v.is_nan()));
        entry.validation_loss = 0.1;
        entry.train_loss = f64::INFINITY;
        assert!(matches!(
            entry.non_finite_field(),
            Some(("train_loss", v)) if v.is_infinite()
        ));
    }

    #[test]
    fn a_diverged_loss_stops_training_with_what_to_do() {
        let err = diverged(3, 7, f64::NAN, Path::new("runs/g1")).to_string();
        assert!(
            err.contains("loss is NaN at epoch 3, step 7")
                && err.contains("--lr")
                && err.ends_with("runs/g1"),
            "{err}"
        );
    }

    fn tiny_model(seed: u64) -> Model {
        let info = CheckpointInfo {
            format: 1,
            arch: crate::config::Arch::Paper,
            image_size: 32,
            proprio_mean: vec![0.0; 51],
            proprio_std: vec![1.0; 51],
            train: TrainConfig::default(),
            epoch: 0,
            validation_accuracy: 0.0,
            test_scene: "in_lab".to_owned(),
        };
        Model::new(info, Device::Cpu, seed)
    }

    #[test]
    fn the_weight_average_follows_the_weights_with_a_warmed_up_decay() {
        let source = tiny_model(1);
        let start = tiny_model(2);
        let name = "fc2.weight";
        let before = start.vs.variables()[name].copy();
        let mut average = WeightAverage::new(&source, start, 0.99, 0).unwrap();
        // Batch-norm statistics are averaged too.
        assert!(
            average.pairs.len() > source.vs.trainable_variables().len(),
            "running means and variances are among the averaged variables"
        );
        // Step 0: decay min(0.99, 1/10) = 0.1, so the average is mostly the weights.
        let weights = source.vs.variables()[name].copy();
        average.update();
        let expected = &before * 0.1 + &weights * 0.9;
        let got = average.model.vs.variables()[name].copy();
        assert!(got.allclose(&expected, 1e-6, 1e-6, false));
        // Far into a run the decay is the configured one.
        average.steps = 10_000;
        assert!((average.next_decay() - 0.99).abs() < 1e-12);
        // The source's weights are untouched.
        assert!(source.vs.variables()[name].equal(&weights));
    }
}
