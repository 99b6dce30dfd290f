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

/// How the 51 proprioception values reach the network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ProprioInput {
    /// Each value z-scored by the training split's statistics, in the
    /// dataset's order (for each joint: velocity, effort, position).
    #[default]
    ZScored,
    /// The raw values, as the reference code feeds them: three blocks of
    /// 17 (all velocities, then all efforts, then all positions), joints in
    /// the dataset's order.
    RawBlocks,
}

/// Which inputs the network is given (the others are zeroed, at training
/// and at evaluation alike): the ablations of an experiment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Inputs {
    /// Image and proprioception.
    #[default]
    Both,
    /// The image only: the proprioception is zero after normalisation.
    ImageOnly,
    /// The proprioception only: the image (and any mask plane) is zero
    /// after normalisation, i.e. the ImageNet mean colour.
    ProprioOnly,
}

/// A named training recipe: every setting of [`TrainConfig`] but the group
/// and the seed. Explicit settings override a recipe's, and experiments
/// name every override.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Recipe {
    /// The paper's network and hyper-parameters: 24 epochs, batch 64,
    /// learning rate 0.001, random flips, nothing else. Where the paper is
    /// silent: Adam at a constant rate, and z-scored proprioception.
    #[default]
    Paper,
    /// The authors' published code: its network (the raw 51 values joined
    /// to the image features), the values raw in its three-block order,
    /// SGD with momentum 0.9 and the rate ×0.1 every 7 epochs, 25 epochs,
    /// batch 1, random flips.
    ReferenceCode,
    /// The paper's network with this project's augmentations and no
    /// kinematic mask (beyond the paper): no flips, crops of a tenth,
    /// classes balanced, batches scene by scene.
    SelfsenseNoMask,
    /// Beyond the paper: [`Recipe::SelfsenseNoMask`] plus the kinematic
    /// forward model, the arms where the proprioception puts them as a
    /// fourth image plane (`proprio_mask`), arms pasted onto other
    /// backgrounds and colour jitter. Needs a dataset built with `--masks`.
    Selfsense,
}

impl Recipe {
    /// Every recipe, in report order.
    pub const ALL: [Self; 4] = [
        Self::Paper,
        Self::ReferenceCode,
        Self::SelfsenseNoMask,
        Self::Selfsense,
    ];

    /// Its name on the command line and in reports.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Paper => "paper",
            Self::ReferenceCode => "reference-code",
            Self::SelfsenseNoMask => "selfsense-no-mask",
            Self::Selfsense => "selfsense",
        }
    }

    /// Whether the recipe goes beyond the paper and its code.
    #[must_use]
    pub fn beyond_the_paper(self) -> bool {
        matches!(self, Self::SelfsenseNoMask | Self::Selfsense)
    }

    /// Whether it gives the network the kinematic mask.
    #[must_use]
    pub fn uses_mask(self) -> bool {
        self == Self::Selfsense
    }

    /// The recipe's settings (group 1, seed 0).
    #[must_use]
    pub fn config(self) -> TrainConfig {
        let paper = TrainConfig {
            recipe: self,
            ..TrainConfig::default()
        };
        match self {
            Self::Paper => paper,
            Self::ReferenceCode => TrainConfig {
                arch: Arch::ReferenceCode,
                epochs: 25,
                batch_size: 1,
                optimiser: OptimiserKind::SgdStep,
                proprio_input: ProprioInput::RawBlocks,
                ..paper
            },
            Self::SelfsenseNoMask => TrainConfig {
                flip: false,
                crop: 0.1,
                balance: true,
                scene_batches: true,
                ..paper
            },
            Self::Selfsense => TrainConfig {
                flip: false,
                crop: 0.1,
                balance: true,
                scene_batches: true,
                paste: 0.5,
                jitter: 0.2,
                proprio_mask: true,
                ..paper
            },
        }
    }
}

/// Training settings; defaults are the paper's ([`Recipe::Paper`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[expect(
    clippy::struct_excessive_bools,
    reason = "independent training switches, as on the command line"
)]
pub struct TrainConfig {
    /// The recipe these settings started from (overrides are the fields
    /// that differ from [`Recipe::config`]).
    #[serde(default)]
    pub recipe: Recipe,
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
    /// How the proprioception values are normalised and ordered.
    #[serde(default)]
    pub proprio_input: ProprioInput,
    /// Which inputs the network is given (ablations zero the other).
    #[serde(default)]
    pub inputs: Inputs,
    /// Steps per epoch cap (0: the whole split), for quick runs.
    pub max_steps_per_epoch: usize,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            recipe: Recipe::Paper,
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
            proprio_input: ProprioInput::ZScored,
            inputs: Inputs::Both,
            max_steps_per_epoch: 0,
        }
    }
}

/// A setting's name as the command line and the checkpoint spell it
/// (`sgd-step`, `raw-blocks`, `image-only`).
#[must_use]
pub fn kebab(value: &impl Serialize) -> String {
    serde_json::to_value(value)
        .ok()
        .and_then(|v| v.as_str().map(str::to_owned))
        .unwrap_or_default()
}

impl TrainConfig {
    /// Every setting that differs from its recipe's, as `name value`
    /// (the group and the seed are not recipe settings).
    #[must_use]
    pub fn overrides(&self) -> Vec<String> {
        let base = self.recipe.config();
        let mut out = Vec::new();
        let mut differs = |name: &str, here: String, there: String| {
            if here != there {
                out.push(format!("{name} {here} (recipe: {there})"));
            }
        };
        differs(
            "arch",
            self.arch.name().to_owned(),
            base.arch.name().to_owned(),
        );
        differs("epochs", self.epochs.to_string(), base.epochs.to_string());
        differs(
            "batch size",
            self.batch_size.to_string(),
            base.batch_size.to_string(),
        );
        differs(
            "learning rate",
            self.learning_rate.to_string(),
            base.learning_rate.to_string(),
        );
        differs("optimiser", kebab(&self.optimiser), kebab(&base.optimiser));
        differs("flips", self.flip.to_string(), base.flip.to_string());
        differs("jitter", self.jitter.to_string(), base.jitter.to_string());
        differs("crop", self.crop.to_string(), base.crop.to_string());
        differs(
            "balance",
            self.balance.to_string(),
            base.balance.to_string(),
        );
        differs("ema", self.ema.to_string(), base.ema.to_string());
        differs(
            "image loss",
            self.image_loss.to_string(),
            base.image_loss.to_string(),
        );
        differs(
            "scene batches",
            self.scene_batches.to_string(),
            base.scene_batches.to_string(),
        );
        differs("paste", self.paste.to_string(), base.paste.to_string());
        differs(
            "proprio mask",
            self.proprio_mask.to_string(),
            base.proprio_mask.to_string(),
        );
        differs(
            "proprio input",
            kebab(&self.proprio_input),
            kebab(&base.proprio_input),
        );
        differs("inputs", kebab(&self.inputs), kebab(&base.inputs));
        differs(
            "steps per epoch",
            self.max_steps_per_epoch.to_string(),
            base.max_steps_per_epoch.to_string(),
        );
        out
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
