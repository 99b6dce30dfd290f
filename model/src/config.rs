//! Settings: the architecture, training and the checkpoint's description.

use serde::{Deserialize, Serialize};

/// Which network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Arch {
    /// As the paper describes it: ResNet18 → 19; `fc0` on proprioception →
    /// 76; concatenated 95 → `fc1` 32 → `fc2` 2.
    #[default]
    Paper,
    /// As the authors' published code has it: ResNet18 → 19 concatenated
    /// with the raw 51 proprioception values → `fc1` 50 → `fc2` 2.
    ReferenceCode,
}

impl Arch {
    /// Its name on the command line and in checkpoints.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Paper => "paper",
            Self::ReferenceCode => "reference-code",
        }
    }
}

/// Which optimiser.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OptimiserKind {
    /// Adam at the paper's learning rate, constant (the paper gives the rate,
    /// epochs and batch, not the optimiser).
    #[default]
    Adam,
    /// The reference code's: SGD with momentum 0.9, the rate ×0.1 every 7 epochs.
    SgdStep,
}

/// Training settings; defaults are the paper's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[expect(
    clippy::struct_excessive_bools,
    reason = "independent training switches, as on the command line"
)]
pub struct TrainConfig {
    /// Network.
    pub arch: Arch,
    /// Leave-one-scene-out group, 1 to 4.
    pub group: u8,
    /// Passes over the training split.
    pub epochs: usize,
    /// Items per step.
    pub batch_size: usize,
    /// Initial learning rate.
    pub learning_rate: f64,
    /// Optimiser.
    pub optimiser: OptimiserKind,
    /// Seed for initialisation, shuffling and flips.
    pub seed: u64,
    /// Randomly mirror training images left–right.
    pub flip: bool,
    /// Colour jitter of training images (0: none, the paper; 0.3: ±30 %
    /// brightness and contrast, ±15 % per channel).
    #[serde(default)]
    pub jitter: f32,
    /// Random crops of training images: a square window of side
    /// `1 - crop … 1` of the image, scaled back (0: none, the paper).
    #[serde(default)]
    pub crop: f32,
    /// Weigh the cross-entropy of each class by the inverse of its share of
    /// the training split, so both classes count alike (the paper: off).
    #[serde(default)]
    pub balance: bool,
    /// Keep an exponential moving average of the weights with this decay per
    /// step (0: off, the paper; 0.99 averages over about the last 100
    /// steps); validation, the best checkpoint and evaluation use the
    /// average.
    #[serde(default)]
    pub ema: f64,
    /// Weight of an auxiliary image loss (0: off, the paper): during
    /// training a linear head on the backbone's 19 features predicts
    /// whether the item's *image* shows the arms (its sample's own label),
    /// and its cross-entropy, times this weight, is added to the loss. Every
    /// item then teaches the image pathway, not only those whose
    /// proprioception says the arms are in view. The head is not part of
    /// the network or its checkpoint.
    #[serde(default)]
    pub image_loss: f32,
    /// Draw every training batch from one scene (the scene of its items'
    /// images), so batch normalisation learns with one scene's statistics
    /// at a time, as `eval --adapt-bn` later normalises with the unseen
    /// scene's (the paper: off, batches mixed).
    #[serde(default)]
    pub scene_batches: bool,
    /// Chance that a training item whose image shows the arms has them
    /// pasted onto another training image that shows none (cut out by the
    /// kinematic masks of a dataset built with `--masks`; 0: off, the
    /// paper). The arms are then seen against every training background,
    /// not only the one they were recorded over.
    #[serde(default)]
    pub paste: f32,
    /// Give the network, as a fourth image channel, the arms where the
    /// proprioception puts them: the kinematic mask (a dataset built with
    /// `--masks`) of the sample the proprioception comes from, cropped as
    /// the image is. It can then compare what it feels with what it sees
    /// pixel by pixel, a forward model of its body (beyond the paper: off).
    #[serde(default)]
    pub proprio_mask: bool,
    /// Steps per epoch cap (0: the whole split), for quick runs.
    pub max_steps_per_epoch: usize,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            arch: Arch::Paper,
            group: 1,
            epochs: 24,
            batch_size: 64,
            learning_rate: 1e-3,
            optimiser: OptimiserKind::Adam,
            seed: 0,
            flip: true,
            jitter: 0.0,
            crop: 0.0,
            balance: false,
            ema: 0.0,
            image_loss: 0.0,
            scene_batches: false,
            paste: 0.0,
            proprio_mask: false,
            max_steps_per_epoch: 0,
        }
    }
}

/// What a checkpoint holds besides its weights (`checkpoint.json` beside
/// `checkpoint.safetensors`): enough to rebuild the network and its inputs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointInfo {
    /// Format version.
    pub format: u32,
    /// Network.
    pub arch: Arch,
    /// Image side the network was trained at.
    pub image_size: u32,
    /// Per-value mean of the training split's proprioception.
    pub proprio_mean: Vec<f32>,
    /// Per-value standard deviation (floored) of the same.
    pub proprio_std: Vec<f32>,
    /// Training settings.
    pub train: TrainConfig,
    /// Epoch the weights come from (1-based).
    pub epoch: usize,
    /// Validation accuracy at that epoch.
    pub validation_accuracy: f64,
    /// The dataset's test scene for the group.
    pub test_scene: String,
}

/// The checkpoint description format this version writes and reads.
pub const CHECKPOINT_FORMAT: u32 = 1;

/// Smallest image side a checkpoint may take. The network itself would run
/// on a single pixel (ResNet18 halves the side five times, rounding up, and
/// its adaptive pooling takes whatever is left), but every checkpoint is
/// trained on a dataset, and `selfsense dataset` builds sides from this one.
pub const MIN_IMAGE_SIZE: u32 = selfsense_labeler::dataset::MIN_IMAGE_SIZE;

/// Largest image side a checkpoint may take: the dataset builder's largest.
/// It bounds what live inference allocates for each frame (a side of 60000
/// would ask for about 11 GB a frame).
pub const MAX_IMAGE_SIZE: u32 = selfsense_labeler::dataset::MAX_IMAGE_SIZE;

/// Smallest standard deviation of a proprioception value: training floors
/// each at this (a joint that never moved would divide by zero), so a
/// smaller one in a checkpoint was not written by training.
pub const MIN_PROPRIO_STD: f32 = 1e-3;

impl CheckpointInfo {
    /// Planes of the network's image input: RGB, and the proprioception's
    /// arm mask when trained with it.
    #[must_use]
    pub fn image_channels(&self) -> i64 {
        if self.train.proprio_mask { 4 } else { 3 }
    }

    /// Checks every field against its range before the description is
    /// used: the format; `proprio_mean` and `proprio_std` exactly 51 finite
    /// values each, every deviation at least [`MIN_PROPRIO_STD`];
    /// `image_size` within [`MIN_IMAGE_SIZE`] … [`MAX_IMAGE_SIZE`]; the
    /// validation accuracy a fraction; the training settings within the
    /// ranges `selfsense train` accepts, and their architecture the same
    /// as `arch`. Returns the first problem, naming the field, the value
    /// found and what was expected.
    ///
    /// # Errors
    /// The first field out of range, as a sentence.
    pub fn validate(&self) -> std::result::Result<(), String> {
        use crate::data::PROPRIO_LEN;
        if self.format != CHECKPOINT_FORMAT {
            return Err(format!(
                "format is {}, and this selfsense reads format {CHECKPOINT_FORMAT}",
                self.format
            ));
        }
        for (field, values) in [
            ("proprio_mean", &self.proprio_mean),
            ("proprio_std", &self.proprio_std),
        ] {
            if values.len() != PROPRIO_LEN {
                return Err(format!(
                    "{field} has {} values, and the network takes {PROPRIO_LEN} (one per proprioception value)",
                    values.len()
                ));
            }
            if let Some(k) = values.iter().position(|v| !v.is_finite()) {
                return Err(format!(
                    "{field}[{k}] is {}, not a finite number",
                    values[k]
                ));
            }
        }
        if let Some(k) = self.proprio_std.iter().position(|&v| v < MIN_PROPRIO_STD) {
            return Err(format!(
                "proprio_std[{k}] is {}, below {MIN_PROPRIO_STD}, the floor training gives every deviation (the proprioception is divided by it)",
                self.proprio_std[k]
            ));
        }
        if !(MIN_IMAGE_SIZE..=MAX_IMAGE_SIZE).contains(&self.image_size) {
            return Err(format!(
                "image_size is {}, outside {MIN_IMAGE_SIZE} to {MAX_IMAGE_SIZE} (the sides `selfsense dataset --size` builds)",
                self.image_size
            ));
        }
        if !(0.0..=1.0).contains(&self.validation_accuracy) {
            return Err(format!(
                "validation_accuracy is {}, not a fraction between 0 and 1",
                self.validation_accuracy
            ));
        }
        self.train
            .validate()
            .map_err(|problem| format!("train.{problem}"))
    }
}

impl TrainConfig {
    /// Checks the settings against the ranges `selfsense train` accepts.
    /// Returns the first problem, starting with the field's name.
    ///
    /// # Errors
    /// The first setting out of range, as a sentence.
    pub fn validate(&self) -> std::result::Result<(), String> {
        let groups = selfsense_labeler::dataset::GROUP_TEST_SCENES.len();
        if !(1..=groups).contains(&usize::from(self.group)) {
            return Err(format!(
                "group is {}, and groups are 1 to {groups}",
                self.group
            ));
        }
        if self.epochs == 0 || self.batch_size == 0 {
            return Err(format!(
                "epochs and batch_size are {} and {}, and both must be at least 1",
                self.epochs, self.batch_size
            ));
        }
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            return Err(format!(
                "learning_rate is {}, not a positive number",
                self.learning_rate
            ));
        }
        let fractions: [(&str, f64, f64, bool); 5] = [
            ("jitter", f64::from(self.jitter), 1.0, false),
            ("crop", f64::from(self.crop), 0.9, true),
            ("ema", self.ema, 1.0, false),
            ("paste", f64::from(self.paste), 1.0, true),
            (
                "image_loss",
                f64::from(self.image_loss),
                f64::INFINITY,
                false,
            ),
        ];
        for (field, value, top, inclusive) in fractions {
            let fits = value >= 0.0 && if inclusive { value <= top } else { value < top };
            if !fits {
                let bound = if top.is_infinite() {
                    "0 or more".to_owned()
                } else if inclusive {
                    format!("from 0 to {top}")
                } else {
                    format!("at least 0 and below {top}")
                };
                return Err(format!("{field} is {value}, and it must be {bound}"));
            }
        }
        Ok(())
    }
}
