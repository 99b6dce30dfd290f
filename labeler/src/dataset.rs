//! The dataset builder: labelled sessions of several scenes → the paper's
//! leave-one-scene-out groups (one per scene the sessions hold) and
//! confounding cases, with images pre-processed once; or, for sessions of
//! too few scenes, one seeded random split ([`Split::Random`]).
//!
//! The cases are drawn by the authors' reference code's mechanics
//! ([`Cases::Reference`], the default: pools per group — the unseen scene's
//! samples to test, the others' split into training and validation — and
//! one permutation shared by both classes inside each) or by one shuffle of
//! each class per scene ([`Cases::Shuffled`]); [`crate::cases`] has both.
//! Every group also lists its unseen scene's samples as recorded (case 0,
//! [`Group::unpaired`]).
//!
//! Layout of a dataset directory:
//!
//! * `images.u8` — every used sample's image, resized to `size × size`, RGB,
//!   row-major, one after another (memory-mappable, no decoding at training);
//! * `proprio.f32` — 51 little-endian `f32` per sample, the layout of
//!   [`crate::proprio::Proprio`] (for each of Baxter's 17 joints in
//!   `topics::BAXTER_JOINT_NAMES` order, velocity, effort and position: the
//!   reference code's 51 values);
//! * `masks.u8` (built with [`DatasetConfig::masks`]) — every used sample's
//!   arm silhouette from the kinematics ([`crate::auto::ArmMasks`]),
//!   `size × size` bytes, 0 (no arm) to 255 (all arm);
//! * `manifest.json` — the sessions (with their class and camera), every
//!   sample's provenance (session, image stamp, joint stamp, label), the
//!   pools the cases were drawn from, the items of each case (image sample,
//!   proprioception sample, label, pool, position, partner), the groups'
//!   train/validation/test/unpaired item lists, statistics, the mechanics
//!   and label source used, and `split`: which [`Split`] made the groups.
//!
//! With [`DatasetConfig::shard_bytes`] the three data files are cut into
//! shards instead ([`Shard`], the manifest's `shards`): shard k holds the
//! consecutive samples after those of the shards before it, in its own
//! `images-*.u8`, `proprio-*.f32` and `masks-*.u8` (k in five digits:
//! `images-00000.u8`, …), each with the single file's layout for those
//! samples, and all of a shard's files together at most that many bytes;
//! no single files are written then. Manifests of format 2
//! ([`MANIFEST_FORMAT`]) give the sessions' paths relative to the dataset
//! directory ([`DatasetReader::session_path`] resolves them), so a dataset
//! can be moved with its sessions; format 1 gave them as the builder was
//! given them, and had no shards.
//!
//! Same inputs and seed, same bytes, sharded or not: the shards'
//! files put one after another are the single files.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use selfsense_body::rng::Rng;
use selfsense_recorder::ros2msg::sensor_msgs::ImageMessage;
use selfsense_recorder::ros2msg::{CameraInfo, JointState};
use selfsense_recorder::session::{RawMessage, SampleJoin, SessionClass};
use selfsense_recorder::topics;

use crate::resize::area_resize_rgb;

pub use crate::cases::{Cases, shuffle};
use crate::cases::{reference_cases, reference_pool, shuffled_cases};
use crate::error::{Error, Result};
use crate::label::Tag;
use crate::proprio::{MissingJoint, Proprio};
use crate::store::{LabelStore, sidecar_path};

pub use crate::proprio::PROPRIO_LEN;

/// The manifest format this builder writes: sessions' paths relative to
/// the dataset directory, data files single or in shards.
pub const MANIFEST_FORMAT: u32 = 2;

/// The oldest manifest format [`DatasetReader`] reads: single data files,
/// sessions' paths as the builder was given them.
pub const OLDEST_MANIFEST_FORMAT: u32 = 1;

/// The single image file of a dataset built without shards.
pub const IMAGES_FILE: &str = "images.u8";

/// The single proprioception file of a dataset built without shards.
pub const PROPRIO_FILE: &str = "proprio.f32";

/// The single mask file of a dataset built without shards, with masks.
pub const MASKS_FILE: &str = "masks.u8";

/// Smallest image side the builder makes (`selfsense dataset --size`).
pub const MIN_IMAGE_SIZE: u32 = 16;

/// Largest image side the builder makes.
pub const MAX_IMAGE_SIZE: u32 = 1024;

/// Confounding cases are numbered 1 to this (see [`crate::cases`]); case
/// 0 is a sample as recorded ([`AS_RECORDED`]).
pub const CASES: u8 = 5;

/// The case of an item that is a sample as recorded: its own image, its
/// own proprioception, its own label ([`Group::unpaired`]); no confounding
/// case.
pub const AS_RECORDED: u8 = 0;

/// Settings of the builder.
#[derive(Debug, Clone)]
pub struct DatasetConfig {
    /// Side of the square training images, pixels.
    pub size: u32,
    /// Seed of the permutations and splits.
    pub seed: u64,
    /// Keep only samples whose arm joints all move slower than this (rad/s);
    /// `None` keeps every sample.
    pub stationary_max_speed: Option<f64>,
    /// Leave out samples whose label is less certain than this (0.5 … 1):
    /// automatic labels near the coverage threshold, an arm just entering or
    /// leaving view. `None` keeps every sample.
    pub min_confidence: Option<f32>,
    /// Whether confounding pairs may take their partner from another scene
    /// ([`Cases::Shuffled`] only: the reference mechanics' training pools
    /// hold every other scene already).
    pub cross_scene_pairs: bool,
    /// Build case 5 (self image with self proprioception of another pose → environment).
    pub case5: bool,
    /// How the confounding cases are drawn.
    pub cases: Cases,
    /// Where each sample's label comes from.
    pub labels: LabelSource,
    /// Fraction of each training group kept for validation.
    pub validation_fraction: f64,
    /// Also write each sample's arm silhouette (`masks.u8`, or each
    /// shard's mask file), for training with pasted backgrounds (`train
    /// --paste`).
    pub masks: bool,
    /// How the items are split into groups.
    pub split: Split,
    /// The robot and camera mount the masks are drawn with; the built-in
    /// Baxter and ZED when `None`.
    pub setup: Option<std::sync::Arc<selfsense_body::Setup>>,
    /// Cut the data files into shards of at most this many bytes each (a
    /// shard's images, proprioception and masks together); `None` writes
    /// the single files. At least [`sample_bytes`] ([`samples_per_shard`]).
    pub shard_bytes: Option<u64>,
}

/// How a dataset's items are split into train, validation and test.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// One group per scene the sessions hold, testing on that scene's items
    /// and training on the others' (the paper's protocol); needs sessions
    /// of at least two scenes.
    #[default]
    LeaveOneSceneOut,
    /// One group: a seeded [`RANDOM_TEST_FRACTION`] of the items to test,
    /// the rest to train and validate on. No scene is unseen, so it measures
    /// less than the paper's protocol does.
    Random,
}

/// The share of the items ([`Cases::Shuffled`]) or samples
/// ([`Cases::Reference`]) [`Split::Random`] tests on.
pub const RANDOM_TEST_FRACTION: f64 = 0.2;

/// Where the dataset takes each sample's label from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LabelSource {
    /// Each sample's own label, from the session's label sidecar
    /// (`selfsense label`): with automatic labels, whether the arms are in
    /// view in that frame.
    #[default]
    Frame,
    /// The class the session was recorded as (`selfsense record --class
    /// self|environment`) for every sample of it, as the reference code
    /// took it from its folder names; no sidecar is read. A session
    /// recorded as `mixed` has no such class and is refused.
    Session,
}

impl LabelSource {
    /// The label source in words, for reports ("labels …").
    #[must_use]
    pub fn description(self) -> &'static str {
        match self {
            Self::Frame => "per frame, from the label sidecars (`--labels frame`)",
            Self::Session => "per session, its recorded class (`--labels session`)",
        }
    }
}

impl Default for DatasetConfig {
    fn default() -> Self {
        Self {
            size: 224,
            seed: 0,
            stationary_max_speed: None,
            min_confidence: None,
            cross_scene_pairs: false,
            case5: false,
            cases: Cases::Reference,
            labels: LabelSource::Frame,
            validation_fraction: 0.2,
            masks: false,
            split: Split::LeaveOneSceneOut,
            setup: None,
            shard_bytes: None,
        }
    }
}

/// One used sample: where its image and proprioception came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampleRecord {
    /// Index into the sessions list.
    pub session: usize,
    /// Image header stamp (the label key).
    pub image_stamp_nanos: u64,
    /// Joint-state header stamp.
    pub joint_stamp_nanos: u64,
    /// Its label.
    pub tag: Tag,
}

/// One training item: an image and a proprioception vector (possibly from
/// different samples), a label, and the case that built it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Item {
    /// Sample whose image is used.
    pub image: usize,
    /// Sample whose proprioception is used.
    pub proprio: usize,
    /// Label for training.
    pub tag: Tag,
    /// Confounding case, 1 to 5; 0 for a sample as recorded
    /// ([`AS_RECORDED`]).
    pub case: u8,
    /// The pool (index into [`Manifest::pools`]) the case drew it from;
    /// none for a sample as recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pool: Option<usize>,
    /// Its position k in that pool: its samples are the pool's self and
    /// environment samples at `permutation[k]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position: Option<usize>,
    /// The sample of the other class at its position: case 1 the
    /// environment sample, case 2 the self sample, cases 3 and 4 the
    /// proprioception's sample; case 5 the proprioception's sample (a self
    /// sample of another pose).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub partner: Option<usize>,
}

impl Item {
    /// Sample `sample` as recorded ([`AS_RECORDED`]): its own image,
    /// proprioception and label `tag`.
    #[must_use]
    pub fn as_recorded(sample: usize, tag: Tag) -> Self {
        Self {
            image: sample,
            proprio: sample,
            tag,
            case: AS_RECORDED,
            pool: None,
            position: None,
            partner: None,
        }
    }
}

/// A pool of samples the confounding cases were drawn from, as the
/// manifest records it: enough to check every item's samples from it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Pool {
    /// `groupN/train`, `groupN/validation` or `groupN/test`
    /// ([`Cases::Reference`]); the scene, or `all` with cross-scene pairs
    /// ([`Cases::Shuffled`]).
    pub name: String,
    /// Its self samples S, in pool order (sample indices).
    pub self_samples: Vec<usize>,
    /// Its environment samples E, in pool order.
    pub environment_samples: Vec<usize>,
    /// The permutation of positions 0..m shared by both classes: an item
    /// at position k takes `S[permutation[k]]` and `E[permutation[k]]`
    /// ([`Cases::Shuffled`] records its shuffled lists as S and E, and the
    /// identity here).
    pub permutation: Vec<usize>,
    /// min(|S|, |E|).
    pub m: usize,
    /// m / 4: each case's count.
    pub q: usize,
}

/// Train, validation and test items of one group.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Group {
    /// 1 to the number of groups; the paper's four scenes, when the
    /// sessions hold them, in its Table I order first.
    pub number: u8,
    /// The unseen scene; empty for a random split ([`Split::Random`]).
    pub test_scene: String,
    /// Item indices.
    pub train: Vec<usize>,
    /// Item indices.
    pub validation: Vec<usize>,
    /// Item indices.
    pub test: Vec<usize>,
    /// Item indices of the samples held out from training, as recorded
    /// (case 0), in capture order, each sample once: the unseen scene's;
    /// for a random split the test pool's ([`Cases::Reference`]) or the
    /// samples no train or validation item reads ([`Cases::Shuffled`]). In
    /// none of the other lists.
    #[serde(default)]
    pub unpaired: Vec<usize>,
}

/// A built dataset's manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Format version.
    pub format: u32,
    /// Image side.
    pub size: u32,
    /// Seed used.
    pub seed: u64,
    /// Session files and their ids and scenes.
    pub sessions: Vec<SessionEntry>,
    /// Every used sample.
    pub samples: Vec<SampleRecord>,
    /// Every item of every case.
    pub items: Vec<Item>,
    /// The groups.
    pub groups: Vec<Group>,
    /// Items per scene and case.
    pub statistics: BTreeMap<String, BTreeMap<String, usize>>,
    /// Whether the dataset holds every sample's arm silhouette (in
    /// `masks.u8`, or in its shards' mask files).
    #[serde(default)]
    pub masks: bool,
    /// How the confounding cases were drawn (shuffled in manifests older
    /// than this field).
    #[serde(default = "Cases::before_recorded")]
    pub cases: Cases,
    /// Where the samples' labels came from.
    #[serde(default)]
    pub labels: LabelSource,
    /// The pools the cases were drawn from (items' [`Item::pool`]).
    #[serde(default)]
    pub pools: Vec<Pool>,
    /// The data files' shards, in sample order; none when the data are in
    /// the single files (`images.u8`, `proprio.f32`, `masks.u8`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub shards: Vec<Shard>,
}

/// One shard of a sharded dataset: consecutive samples (after those of
/// the shards before it) in files of the single files' layout.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// How many samples it holds (at least one).
    pub samples: usize,
    /// Its images' file name, in the dataset directory.
    pub images: String,
    /// Its proprioception's file name, in the dataset directory.
    pub proprio: String,
    /// Its masks' file name, in the dataset directory; none when the
    /// dataset has no masks.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub masks: Option<String>,
}

impl Shard {
    /// Shard `index`'s files (`images-00000.u8`, …) for `samples` samples,
    /// with a mask file when `masks`.
    #[must_use]
    pub fn numbered(index: usize, samples: usize, masks: bool) -> Self {
        Self {
            samples,
            images: format!("images-{index:05}.u8"),
            proprio: format!("proprio-{index:05}.f32"),
            masks: masks.then(|| format!("masks-{index:05}.u8")),
        }
    }

    /// Its file names: images, proprioception, then masks if any.
    pub fn files(&self) -> impl Iterator<Item = &str> {
        [Some(&self.images), Some(&self.proprio), self.masks.as_ref()]
            .into_iter()
            .flatten()
            .map(String::as_str)
    }
}

/// Bytes one sample takes in a dataset's files: its `size × size` RGB
/// image, its 51 proprioception values and, with `masks`, its mask.
#[must_use]
pub fn sample_bytes(size: u32, masks: bool) -> u64 {
    let pixels = u64::from(size) * u64::from(size);
    pixels * 3 + (PROPRIO_LEN * 4) as u64 + if masks { pixels } else { 0 }
}

/// How many samples each shard of at most `shard_bytes` bytes holds, for
/// images of side `size` (and masks, with `masks`).
///
/// # Errors
/// Not even one sample fits; the message names the smallest shard size that
/// works, in gigabytes as `selfsense dataset --shard-size` takes it.
pub fn samples_per_shard(size: u32, masks: bool, shard_bytes: u64) -> Result<usize> {
    let one = sample_bytes(size, masks);
    let n = shard_bytes / one;
    if n == 0 {
        return Err(Error::InvalidArgument(format!(
            "a shard of {shard_bytes} bytes holds no sample: one sample of {size}×{size} takes {one} bytes ({}), so the smallest shard size that works is {} GB (`--shard-size {}`)",
            if masks {
                "image, proprioception and mask"
            } else {
                "image and proprioception"
            },
            decimal_gigabytes(one),
            decimal_gigabytes(one)
        )));
    }
    Ok(usize::try_from(n).unwrap_or(usize::MAX))
}

/// `bytes` in decimal gigabytes, written exactly (150732 → `0.000150732`).
fn decimal_gigabytes(bytes: u64) -> String {
    let (whole, fraction) = (bytes / 1_000_000_000, bytes % 1_000_000_000);
    if fraction == 0 {
        return whole.to_string();
    }
    let digits = format!("{fraction:09}");
    format!("{whole}.{}", digits.trim_end_matches('0'))
}

impl Manifest {
    /// Checks what the manifest says against itself: its format, its image
    /// side, every sample's session, every item's image and proprioception
    /// sample and case, and every group's number and items, so indexing by
    /// any of them cannot go out of range. Returns the first problem,
    /// naming the item, the field, the value and the bound.
    ///
    /// # Errors
    /// The first index or value out of range, as a sentence.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if !(OLDEST_MANIFEST_FORMAT..=MANIFEST_FORMAT).contains(&self.format) {
            return Err(format_refusal(self.format));
        }
        if !(MIN_IMAGE_SIZE..=MAX_IMAGE_SIZE).contains(&self.size) {
            return Err(format!(
                "the manifest's image size is {}, outside {MIN_IMAGE_SIZE} to {MAX_IMAGE_SIZE}",
                self.size
            ));
        }
        let sessions = self.sessions.len();
        for (i, sample) in self.samples.iter().enumerate() {
            if sample.session >= sessions {
                return Err(format!(
                    "sample {i}'s session is {}, {}",
                    sample.session,
                    past_the_end(sessions, "session")
                ));
            }
        }
        let samples = self.samples.len();
        for pool in &self.pools {
            let listed = pool.self_samples.iter().chain(&pool.environment_samples);
            if let Some(&sample) = listed.into_iter().find(|&&s| s >= samples) {
                return Err(format!(
                    "pool {} lists sample {sample}, {}",
                    pool.name,
                    past_the_end(samples, "sample")
                ));
            }
        }
        let pools = self.pools.len();
        for (i, item) in self.items.iter().enumerate() {
            let partner = item.partner.map(|p| ("partner", p));
            for (field, sample) in [("image", item.image), ("proprio", item.proprio)]
                .into_iter()
                .chain(partner)
            {
                if sample >= samples {
                    return Err(format!(
                        "item {i}'s {field} is sample {sample}, {}",
                        past_the_end(samples, "sample")
                    ));
                }
            }
            if !(AS_RECORDED..=CASES).contains(&item.case) {
                return Err(format!(
                    "item {i}'s case is {}, and cases are {AS_RECORDED} to {CASES}",
                    item.case
                ));
            }
            if let Some(pool) = item.pool.filter(|&p| p >= pools) {
                return Err(format!(
                    "item {i}'s pool is {pool}, {}",
                    past_the_end(pools, "pool")
                ));
            }
        }
        self.validate_shards()?;
        let items = self.items.len();
        let groups = self.groups.len();
        for group in &self.groups {
            let number = group.number;
            if !(1..=groups).contains(&usize::from(number)) {
                return Err(format!(
                    "a group is numbered {number}, and groups are 1 to {groups}"
                ));
            }
            for (split, list) in [
                ("train", &group.train),
                ("validation", &group.validation),
                ("test", &group.test),
                ("unpaired", &group.unpaired),
            ] {
                if let Some(&item) = list.iter().find(|&&item| item >= items) {
                    return Err(format!(
                        "group {number}'s {split} split lists item {item}, {}",
                        past_the_end(items, "item")
                    ));
                }
            }
        }
        Ok(())
    }
}

impl Manifest {
    /// Checks the shards: only in format 2, each of at least one sample,
    /// together exactly the samples; each file a bare name in the dataset
    /// directory, named once; masks exactly when the dataset has them.
    fn validate_shards(&self) -> std::result::Result<(), String> {
        if self.shards.is_empty() {
            return Ok(());
        }
        if self.format < 2 {
            return Err(format!(
                "the manifest is of format {} and lists shards, which only format 2 has",
                self.format
            ));
        }
        let mut total = 0usize;
        let mut names = HashSet::new();
        for (k, shard) in self.shards.iter().enumerate() {
            if shard.samples == 0 {
                return Err(format!("shard {k} holds no samples"));
            }
            total = total.saturating_add(shard.samples);
            if shard.masks.is_some() != self.masks {
                return Err(format!(
                    "shard {k} {} mask file, and the manifest says the dataset {} masks",
                    if shard.masks.is_some() {
                        "has a"
                    } else {
                        "has no"
                    },
                    if self.masks { "has" } else { "has no" }
                ));
            }
            for name in shard.files() {
                if !is_bare_file_name(name) {
                    return Err(format!(
                        "shard {k}'s file {name:?} is not a file name in the dataset directory"
                    ));
                }
                if !names.insert(name) {
                    return Err(format!("shard {k}'s file {name:?} is named twice"));
                }
            }
        }
        if total != self.samples.len() {
            return Err(format!(
                "the shards hold {total} samples, and the manifest lists {}",
                self.samples.len()
            ));
        }
        Ok(())
    }

    /// Where session entry `entry` of this manifest is, for a dataset in
    /// directory `dir`: format 2 gives paths relative to the dataset
    /// directory (absolute ones stay as they are); format 1 gave them as
    /// the builder was given them, so they stay as they are.
    #[must_use]
    pub fn session_path(&self, dir: &Path, entry: &SessionEntry) -> PathBuf {
        if self.format >= 2 {
            dir.join(&entry.path)
        } else {
            entry.path.clone()
        }
    }
}

/// Whether `name` is one plain file name: no directory, not `.` or `..`.
fn is_bare_file_name(name: &str) -> bool {
    !name.is_empty() && Path::new(name).file_name() == Some(std::ffi::OsStr::new(name))
}

/// The refusal of a manifest of another format.
fn format_refusal(format: u32) -> String {
    format!(
        "the manifest's format is {format}, and this selfsense reads format {OLDEST_MANIFEST_FORMAT} or {MANIFEST_FORMAT}"
    )
}

/// "but the dataset has only 3 samples (0 to 2)", for an index ≥ `len`.
fn past_the_end(len: usize, what: &str) -> String {
    match len {
        0 => format!("but the dataset has no {what}s"),
        1 => format!("but the dataset has only one {what} (0)"),
        _ => format!("but the dataset has only {len} {what}s (0 to {})", len - 1),
    }
}

/// A session in the manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SessionEntry {
    /// The session file: in format 2, relative to the dataset directory
    /// where a relative path exists (absolute otherwise); in format 1 as
    /// the builder was given it. [`DatasetReader::session_path`] resolves
    /// either.
    pub path: PathBuf,
    /// Session id.
    pub session_id: String,
    /// Scene name.
    pub scene: String,
    /// The class it was recorded as (`selfsense record --class`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub class: Option<SessionClass>,
    /// Its camera's intrinsics, from its first camera info (what the
    /// labeller projects the arms with, [`crate::kinematic::KinematicRule`]);
    /// none when the session has no camera info.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<CameraIntrinsics>,
}

/// The part of a recorded camera model the labeller projects with: image
/// size and pinhole intrinsics, pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CameraIntrinsics {
    /// Image columns.
    pub width: u32,
    /// Image rows.
    pub height: u32,
    /// Focal length along x.
    pub fx: f64,
    /// Focal length along y.
    pub fy: f64,
    /// Principal point, x.
    pub cx: f64,
    /// Principal point, y.
    pub cy: f64,
}

impl CameraIntrinsics {
    /// The intrinsics of a recorded camera model.
    #[must_use]
    pub fn of(info: &CameraInfo) -> Self {
        let [fx, _, cx, _, fy, cy, ..] = info.k;
        Self {
            width: info.width,
            height: info.height,
            fx,
            fy,
            cx,
            cy,
        }
    }

    /// A camera model with these intrinsics and no distortion, which the
    /// labeller projects exactly as it projects the one they came from.
    #[must_use]
    pub fn to_camera_info(&self) -> CameraInfo {
        let Self {
            width,
            height,
            fx,
            fy,
            cx,
            cy,
        } = *self;
        CameraInfo {
            width,
            height,
            k: [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
            ..CameraInfo::default()
        }
    }
}

/// The paper's four scenes in its Table I order of unseen scenes: group 1
/// tests on front computers, 2 front towel, 3 in lab, 4 front glass. A
/// dataset's groups take the scenes its sessions hold: these first, in this
/// order, then any others by name.
pub const GROUP_TEST_SCENES: [&str; 4] =
    ["front_computers", "front_towel", "in_lab", "front_glass"];

/// The scenes `scenes` names, once each, in group order (see
/// [`GROUP_TEST_SCENES`]).
#[must_use]
pub fn group_order<'a>(scenes: impl IntoIterator<Item = &'a str>) -> Vec<String> {
    let mut found: Vec<String> = scenes.into_iter().map(str::to_owned).collect();
    found.sort();
    found.dedup();
    let rank = |s: &String| {
        GROUP_TEST_SCENES
            .iter()
            .position(|g| g == s)
            .unwrap_or(GROUP_TEST_SCENES.len())
    };
    found.sort_by_key(|s| rank(s));
    found
}

/// The most groups a dataset has (group numbers are a byte).
pub const MAX_GROUPS: usize = 255;

struct Loaded {
    records: Vec<SampleRecord>,
    positions: Vec<Vec<f64>>,
}

/// A sample whose messages were found, before the stationary filter.
struct Found {
    stamp: u64,
    joint_stamp: u64,
    proprio: Proprio,
    positions: Vec<f64>,
    speed: f64,
}

/// A dataset file written in place as `NAME.partial`, renamed on commit.
struct PartialFile {
    tmp: PathBuf,
    path: PathBuf,
    w: BufWriter<std::fs::File>,
}

impl PartialFile {
    fn create(path: PathBuf) -> Result<Self> {
        let tmp = path.with_extension("partial");
        let file =
            std::fs::File::create(&tmp).map_err(|e| Error::io("writing the dataset", &tmp, e))?;
        Ok(Self {
            w: BufWriter::with_capacity(1 << 20, file),
            tmp,
            path,
        })
    }

    fn write(&mut self, bytes: &[u8]) -> Result<()> {
        self.w
            .write_all(bytes)
            .map_err(|e| Error::io("writing the dataset", &self.tmp, e))
    }

    /// Flushes, syncs and closes the file, still under its temporary name.
    fn finish(self) -> Result<Finished> {
        let file = self
            .w
            .into_inner()
            .map_err(|e| Error::io("writing the dataset", &self.tmp, e.into_error()))?;
        file.sync_all()
            .map_err(|e| Error::io("writing the dataset", &self.tmp, e))?;
        Ok(Finished {
            tmp: self.tmp,
            path: self.path,
        })
    }

    fn commit(self) -> Result<()> {
        self.finish()?.rename()
    }
}

/// A dataset file written and synced under its temporary name, closed.
struct Finished {
    tmp: PathBuf,
    path: PathBuf,
}

impl Finished {
    fn rename(self) -> Result<()> {
        std::fs::rename(&self.tmp, &self.path)
            .map_err(|e| Error::io("moving the dataset file into place", &self.path, e))
    }
}

/// The builder's data files: the single files, or shards of at most
/// `per_shard` samples opened one after another. Every file is written
/// under its temporary name and renamed into place by [`Self::commit`]
/// only when the whole build is done; a finished shard's files are
/// closed, so open files stay three whatever the number of shards.
struct DataFiles {
    out: PathBuf,
    /// Samples a shard holds; `None` for the single files.
    per_shard: Option<usize>,
    masks: bool,
    /// The files being written, their shard (names and samples so far).
    open: Option<(Shard, OpenFiles)>,
    /// The shards written, and their files awaiting renaming.
    done: Vec<(Shard, Vec<Finished>)>,
}

/// One shard's (or the single files') files being written.
struct OpenFiles {
    images: PartialFile,
    proprio: PartialFile,
    masks: Option<PartialFile>,
}

impl DataFiles {
    /// The data files of a dataset in `out`: the single files (created
    /// now, so a dataset of no samples has them, empty), or shards of
    /// `per_shard` samples (created as samples come).
    fn new(out: &Path, per_shard: Option<usize>, masks: bool) -> Result<Self> {
        let mut files = Self {
            out: out.to_owned(),
            per_shard,
            masks,
            open: None,
            done: Vec::new(),
        };
        if per_shard.is_none() {
            let single = Shard {
                samples: 0,
                images: IMAGES_FILE.to_owned(),
                proprio: PROPRIO_FILE.to_owned(),
                masks: masks.then(|| MASKS_FILE.to_owned()),
            };
            files.open = Some(files.create(single)?);
        }
        Ok(files)
    }

    fn create(&self, shard: Shard) -> Result<(Shard, OpenFiles)> {
        let files = OpenFiles {
            images: PartialFile::create(self.out.join(&shard.images))?,
            proprio: PartialFile::create(self.out.join(&shard.proprio))?,
            masks: match &shard.masks {
                Some(name) => Some(PartialFile::create(self.out.join(name))?),
                None => None,
            },
        };
        Ok((shard, files))
    }

    /// Whether the files take masks.
    fn masks(&self) -> bool {
        self.masks
    }

    /// Appends one sample: its resized image, proprioception and (when the
    /// dataset has masks) mask.
    fn write(&mut self, image: &[u8], proprio: &Proprio, mask: Option<&[u8]>) -> Result<()> {
        let full = match (&self.open, self.per_shard) {
            (None, _) => true,
            (Some((shard, _)), Some(per_shard)) => shard.samples >= per_shard,
            (Some(_), None) => false,
        };
        if full {
            self.close_shard()?;
            let next = Shard::numbered(self.done.len(), 0, self.masks);
            self.open = Some(self.create(next)?);
        }
        let Some((shard, files)) = self.open.as_mut() else {
            return Err(Error::InvalidArgument(
                "the dataset's files were closed before every sample was written".to_owned(),
            ));
        };
        files.images.write(image)?;
        let values: Vec<u8> = proprio
            .values()
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        files.proprio.write(&values)?;
        match (files.masks.as_mut(), mask) {
            (Some(file), Some(mask)) => file.write(mask)?,
            (None, None) => {}
            _ => {
                return Err(Error::InvalidArgument(
                    "a sample's mask does not match whether the dataset keeps masks".to_owned(),
                ));
            }
        }
        shard.samples += 1;
        Ok(())
    }

    /// Finishes the files being written, if any.
    fn close_shard(&mut self) -> Result<()> {
        if let Some((shard, files)) = self.open.take() {
            let mut finished = vec![files.images.finish()?, files.proprio.finish()?];
            if let Some(masks) = files.masks {
                finished.push(masks.finish()?);
            }
            self.done.push((shard, finished));
        }
        Ok(())
    }

    /// Renames every file into place, removes the data files of an earlier
    /// build that this one did not write (so none passes for this one's),
    /// and returns the shards for the manifest (none for the single files).
    fn commit(mut self) -> Result<Vec<Shard>> {
        self.close_shard()?;
        if self.per_shard.is_some() && self.done.is_empty() {
            // Every shard holds a sample, and a manifest without shards
            // would read as single files, which a sharded build never writes.
            return Err(Error::InvalidArgument(
                "no sample was kept, so there is nothing to cut into shards; keep more samples (check `--stationary` and `--min-confidence`)".to_owned(),
            ));
        }
        let mut shards = Vec::with_capacity(self.done.len());
        let mut written = HashSet::new();
        for (shard, finished) in self.done {
            for file in finished {
                file.rename()?;
            }
            written.extend(shard.files().map(str::to_owned));
            shards.push(shard);
        }
        let entries = std::fs::read_dir(&self.out)
            .map_err(|e| Error::io("listing the dataset directory", &self.out, e))?;
        for entry in entries {
            let entry =
                entry.map_err(|e| Error::io("listing the dataset directory", &self.out, e))?;
            let name = entry.file_name();
            let Some(name) = name.to_str() else { continue };
            if is_data_file_name(name) && !written.contains(name) {
                let stale = entry.path();
                std::fs::remove_file(&stale)
                    .map_err(|e| Error::io("removing an earlier build's data file", &stale, e))?;
            }
        }
        Ok(if self.per_shard.is_some() {
            shards
        } else {
            Vec::new()
        })
    }
}

/// Whether `name` is one the builder gives a data file: a single file, or
/// a shard's (`images-00000.u8`, `proprio-00000.f32`, `masks-00000.u8`).
fn is_data_file_name(name: &str) -> bool {
    if [IMAGES_FILE, PROPRIO_FILE, MASKS_FILE].contains(&name) {
        return true;
    }
    [("images-", ".u8"), ("proprio-", ".f32"), ("masks-", ".u8")]
        .iter()
        .any(|(prefix, suffix)| {
            name.strip_prefix(prefix)
                .and_then(|rest| rest.strip_suffix(suffix))
                .is_some_and(|digits| {
                    digits.len() >= 5 && digits.bytes().all(|b| b.is_ascii_digit())
                })
        })
}

/// The samples of one session in reading order, written out (image to
/// `images.u8`, the rest to `loaded`) as soon as every earlier one's image is
/// resized, so memory holds only the images in flight.
struct InOrder<'a> {
    session: usize,
    path: &'a Path,
    tags: Tags<'a>,
    stationary_max_speed: Option<f64>,
    min_confidence: Option<f32>,
    waiting: std::collections::VecDeque<Found>,
    ready: HashMap<usize, std::result::Result<Vec<u8>, String>>,
    next: usize,
    queued: usize,
    /// Renders the samples' arm silhouettes, when the dataset keeps them.
    masks: Option<crate::auto::ArmMasks>,
}

impl InOrder<'_> {
    fn emit(&mut self, files: &mut DataFiles, loaded: &mut Loaded) -> Result<()> {
        while let Some(out) = self.ready.remove(&self.next) {
            self.next += 1;
            let pixels = out.map_err(|problem| Error::Unlabellable {
                problem,
                path: self.path.to_owned(),
            })?;
            let Some(f) = self.waiting.pop_front() else {
                break;
            };
            if self.stationary_max_speed.is_some_and(|max| f.speed > max) {
                continue;
            }
            let tag = match self.tags {
                Tags::Frame(labels) => {
                    let label = labels.get(&f.stamp).ok_or_else(|| Error::Unlabellable {
                        problem: format!("sample at {} has no label", f.stamp),
                        path: self.path.to_owned(),
                    })?;
                    if self
                        .min_confidence
                        .is_some_and(|min| label.confidence < min)
                    {
                        continue;
                    }
                    label.tag
                }
                Tags::Session(tag) => tag,
            };
            let mask = if files.masks() {
                let renderer = self.masks.as_mut().ok_or_else(|| Error::Unlabellable {
                    problem: "the arms' masks were asked for without a camera model".to_owned(),
                    path: self.path.to_owned(),
                })?;
                Some(renderer.mask(&f.positions)?)
            } else {
                None
            };
            files.write(&pixels, &f.proprio, mask.as_deref())?;
            loaded.records.push(SampleRecord {
                session: self.session,
                image_stamp_nanos: f.stamp,
                joint_stamp_nanos: f.joint_stamp,
                tag,
            });
            loaded.positions.push(f.positions);
        }
        Ok(())
    }
}

/// Where one session's samples take their labels from.
#[derive(Clone, Copy)]
enum Tags<'a> {
    /// Its label sidecar's labels, by image stamp.
    Frame(&'a BTreeMap<u64, crate::label::Label>),
    /// Its recorded class, for every sample.
    Session(Tag),
}

/// The label every sample of a session recorded as `class` takes with
/// [`LabelSource::Session`].
fn session_tag(class: SessionClass, path: &Path) -> Result<Tag> {
    match class {
        SessionClass::SelfInView => Ok(Tag::SelfInView),
        SessionClass::Environment => Ok(Tag::Environment),
        SessionClass::Mixed => Err(Error::Unlabellable {
            problem: "the session was recorded as mixed, not as self or environment, so it has no class to label its samples with; build with `--labels frame` (each sample's own label), or leave it out".to_owned(),
            path: path.to_owned(),
        }),
    }
}

/// Reads one labelled session in a single pass: each synchronised sample
/// with the image and joint state it names (the session's sample join),
/// images resized on worker threads while reading goes on, and the used
/// samples appended to `files` in order.
fn load_session(
    index: usize,
    path: &Path,
    config: &DatasetConfig,
    files: &mut DataFiles,
    loaded: &mut Loaded,
) -> Result<(SessionEntry, Vec<String>)> {
    let mut join = SampleJoin::with_images(path)?;
    let description = join.require_description()?;
    let mut entry = SessionEntry {
        path: path.to_owned(),
        session_id: description.session_id.clone(),
        scene: description.scene.clone(),
        class: Some(description.class),
        camera: None,
    };
    let stored;
    let tags = match config.labels {
        LabelSource::Frame => {
            // The session is open already: its labels by its id, not a second open.
            stored = LabelStore::read(&sidecar_path(path), &entry.session_id)?.current();
            Tags::Frame(&stored)
        }
        LabelSource::Session => Tags::Session(session_tag(description.class, path)?),
    };
    let workers = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
    let size = config.size;
    let mut joint_names: Option<Vec<String>> = None;
    let mut order = InOrder {
        session: index,
        path,
        tags,
        stationary_max_speed: config.stationary_max_speed,
        min_confidence: config.min_confidence,
        waiting: std::collections::VecDeque::new(),
        ready: HashMap::new(),
        next: 0,
        queued: 0,
        masks: None,
    };
    let stopped = || {
        Error::io(
            "resizing images",
            path,
            std::io::Error::other("a resize thread stopped"),
        )
    };
    std::thread::scope(|scope| -> Result<()> {
        // Both channels are bounded by the jobs in flight: results are
        // drained after every sample read.
        let (job_tx, job_rx) = std::sync::mpsc::sync_channel::<(usize, RawMessage)>(2 * workers);
        let job_rx = std::sync::Arc::new(std::sync::Mutex::new(job_rx));
        let (done_tx, done_rx) = std::sync::mpsc::channel();
        for w in 0..workers {
            let job_rx = std::sync::Arc::clone(&job_rx);
            let done_tx = done_tx.clone();
            std::thread::Builder::new()
                .name(format!("dataset-resize-{w}"))
                .spawn_scoped(scope, move || {
                    loop {
                        let job = job_rx.lock().map_or(None, |rx| rx.recv().ok());
                        let Some((i, raw)) = job else { break };
                        // Any image message: raw in any encoding, or JPEG/PNG.
                        let out = ImageMessage::from_cdr(&raw.channel.schema_name, &raw.payload)
                            .and_then(|image| area_resize_rgb(&image.rows()?, size))
                            .map_err(|e| {
                                format!(
                                    "image {} on {} cannot be used: {e}",
                                    raw.sequence, raw.channel.topic
                                )
                            });
                        if done_tx.send((i, out)).is_err() {
                            break;
                        }
                    }
                })
                .map_err(|e| Error::io("starting a resize thread", path, e))?;
        }
        drop(done_tx);
        loop {
            let sample = join.next().transpose()?;
            if let Some(unmatched) = &join.unmatched().first {
                return Err(Error::Unlabellable {
                    problem: format!("{unmatched}; run `selfsense recover`"),
                    path: path.to_owned(),
                });
            }
            let Some(sample) = sample else { break };
            let stamp = sample.stamp_nanos;
            if files.masks() && order.masks.is_none() {
                // The camera beside the samples' image topic, as the labeller projects with.
                let info = sample.camera.as_deref().ok_or_else(|| Error::Unlabellable {
                    problem: format!("no camera info on {} comes before its first sample, and the arms' masks need it; record that topic too, or build without --masks", topics::camera_info_topic(join.image_topic().unwrap_or_default())),
                    path: path.to_owned(),
                })?;
                order.masks = Some(match &config.setup {
                    Some(setup) => crate::auto::ArmMasks::with_setup(info, size, setup)?,
                    None => crate::auto::ArmMasks::new(info, size)?,
                });
            }
            if let Tags::Frame(labels) = tags
                && !labels.contains_key(&stamp)
            {
                return Err(Error::Unlabellable {
                    problem: format!(
                        "sample at {stamp} has no label; run `selfsense label {} --auto` (or label it by hand) first",
                        path.display()
                    ),
                    path: sidecar_path(path),
                });
            }
            let joints = &sample.joints;
            let names = joint_names.get_or_insert_with(|| joints.name.clone());
            if *names != joints.name && sorted(names.clone()) != sorted(joints.name.clone()) {
                return Err(Error::Unlabellable {
                    problem: format!(
                        "its joint states change their joint names mid-session ({:?} then {:?}); record each robot configuration as its own session",
                        names, joints.name
                    ),
                    path: path.to_owned(),
                });
            }
            order
                .waiting
                .push_back(proprioception(stamp, joints, path)?);
            let image = sample.image.ok_or_else(|| Error::Unlabellable {
                problem: format!("sample at {stamp} came without its image"),
                path: path.to_owned(),
            })?;
            job_tx.send((order.queued, image)).map_err(|_| stopped())?;
            order.queued += 1;
            order.ready.extend(done_rx.try_iter());
            order.emit(files, loaded)?;
        }
        drop(job_tx);
        // The workers finish what is queued, then their senders drop.
        for (i, out) in &done_rx {
            order.ready.insert(i, out);
            order.emit(files, loaded)?;
        }
        Ok(())
    })?;
    if order.queued == 0 {
        return Err(Error::Unlabellable {
            problem: "the session has no synchronised samples; record it with `selfsense record`"
                .to_owned(),
            path: path.to_owned(),
        });
    }
    if order.next != order.queued {
        return Err(stopped());
    }
    // The first camera model, as the labeller reads it.
    entry.camera = join.camera_info()?.as_ref().map(CameraIntrinsics::of);
    Ok((entry, joint_names.unwrap_or_default()))
}

fn sorted(mut v: Vec<String>) -> Vec<String> {
    v.sort();
    v
}

/// One sample's proprioception, its joint positions at full precision (for
/// the masks and the pose comparison) and the arms' top joint speed.
fn proprioception(stamp: u64, joints: &JointState, path: &Path) -> Result<Found> {
    let proprio = Proprio::from_joint_state(joints).map_err(|MissingJoint(name)| Error::Unlabellable {
        problem: format!("its joint states lack {name:?}: every session must carry Baxter's 17 joints, in any order"),
        path: path.to_owned(),
    })?;
    // Every joint is there (checked above).
    let value = |series: &[f64], name: &str| {
        joints
            .index_of(name)
            .and_then(|k| series.get(k))
            .copied()
            .unwrap_or(0.0)
    };
    let positions = topics::BAXTER_JOINT_NAMES
        .iter()
        .map(|name| value(&joints.position, name))
        .collect();
    let speed = topics::BAXTER_JOINT_NAMES
        .iter()
        .filter(|name| name.starts_with("left_") || name.starts_with("right_"))
        .map(|name| value(&joints.velocity, name).abs())
        .fold(0f64, f64::max);
    Ok(Found {
        stamp,
        joint_stamp: joints.header.stamp.as_nanos(),
        proprio,
        positions,
        speed,
    })
}

/// Builds the dataset from labelled `sessions` into `out` (created; must be
/// empty or new, or an earlier build's, whose data files this one replaces).
///
/// # Errors
/// A setting is out of range (an image side outside
/// [`MIN_IMAGE_SIZE`]…[`MAX_IMAGE_SIZE`], a shard size below one sample's
/// bytes, contradicting choices), a session cannot be read or lacks what
/// the dataset needs, or a file cannot be written.
pub fn build(sessions: &[PathBuf], out: &Path, config: &DatasetConfig) -> Result<Manifest> {
    if sessions.is_empty() {
        return Err(Error::InvalidArgument(
            "give at least one labelled session".to_owned(),
        ));
    }
    if !(MIN_IMAGE_SIZE..=MAX_IMAGE_SIZE).contains(&config.size) {
        return Err(Error::InvalidArgument(format!(
            "image size {} is out of range ({MIN_IMAGE_SIZE}..={MAX_IMAGE_SIZE})",
            config.size
        )));
    }
    if config.cases == Cases::Reference && config.cross_scene_pairs {
        return Err(Error::InvalidArgument(
            "cross-scene pairs are a choice of the shuffled mechanics: the reference mechanics pair across the training scenes already, and never with the unseen scene; drop `--cross-scene-pairs`, or build with `--cases shuffled`".to_owned(),
        ));
    }
    if config.labels == LabelSource::Session && config.min_confidence.is_some() {
        return Err(Error::InvalidArgument(
            "`--min-confidence` filters by the label sidecar's confidences, and `--labels session` reads no sidecar; drop one of them".to_owned(),
        ));
    }
    let per_shard = config
        .shard_bytes
        .map(|bytes| samples_per_shard(config.size, config.masks, bytes))
        .transpose()?;
    if config.split == Split::LeaveOneSceneOut {
        check_scenes(sessions)?;
    }
    std::fs::create_dir_all(out)
        .map_err(|e| Error::io("creating the dataset directory", out, e))?;
    let mut files = DataFiles::new(out, per_shard, config.masks)?;
    let mut loaded = Loaded {
        records: Vec::new(),
        positions: Vec::new(),
    };
    let mut entries: Vec<SessionEntry> = Vec::new();
    let mut first_names: Option<(Vec<String>, PathBuf)> = None;
    for (i, path) in sessions.iter().enumerate() {
        let (entry, names) = load_session(i, path, config, &mut files, &mut loaded)?;
        match &first_names {
            None => first_names = Some((sorted(names), path.clone())),
            Some((first, first_path)) => {
                let names = sorted(names);
                if names != *first {
                    let only_here: Vec<&String> =
                        names.iter().filter(|n| !first.contains(n)).collect();
                    let only_there: Vec<&String> =
                        first.iter().filter(|n| !names.contains(n)).collect();
                    return Err(Error::Unlabellable {
                        problem: format!(
                            "its joint names differ from those of {} (only here: {only_here:?}; only there: {only_there:?}); build a dataset from sessions of one robot configuration",
                            first_path.display()
                        ),
                        path: path.clone(),
                    });
                }
            }
        }
        entries.push(entry);
    }
    let mut ids = HashSet::new();
    for e in &entries {
        if !ids.insert(e.session_id.clone()) {
            return Err(Error::InvalidArgument(format!(
                "session {} is given twice ({})",
                e.session_id,
                e.path.display()
            )));
        }
    }
    let positions = &loaded.positions;
    let poses_differ = |a: usize, b: usize| {
        positions[a]
            .iter()
            .zip(&positions[b])
            .any(|(x, y)| (x - y).abs() > 0.2)
    };
    let Drawn {
        pools,
        mut items,
        mut groups,
        held_out,
        statistics,
    } = match config.cases {
        Cases::Reference => reference_groups(config, &entries, &loaded.records, &poses_differ),
        Cases::Shuffled => shuffled_groups(config, &entries, &loaded.records, &poses_differ),
    };
    add_unpaired(&mut items, &mut groups, held_out, &loaded.records);
    let shards = files.commit()?;
    for entry in &mut entries {
        entry.path = relative_to_dataset(out, &entry.path);
    }
    let manifest = Manifest {
        format: MANIFEST_FORMAT,
        size: config.size,
        seed: config.seed,
        sessions: entries,
        samples: loaded.records,
        items,
        groups,
        statistics,
        masks: config.masks,
        cases: config.cases,
        labels: config.labels,
        pools,
        shards,
    };
    // The split beside the manifest's fields (read back by
    // `DatasetReader::split`).
    let json = serde_json::to_value(&manifest)
        .and_then(|mut value| {
            if let Some(fields) = value.as_object_mut() {
                fields.insert("split".to_owned(), serde_json::to_value(config.split)?);
            }
            serde_json::to_vec_pretty(&value)
        })
        .map_err(|e| Error::InvalidArgument(e.to_string()))?;
    write_file(&out.join("manifest.json"), &json)?;
    Ok(manifest)
}

/// What drawing the cases made.
#[derive(Default)]
struct Drawn {
    pools: Vec<Pool>,
    items: Vec<Item>,
    groups: Vec<Group>,
    /// Each group's samples held out from training, in capture order.
    held_out: Vec<Vec<usize>>,
    statistics: BTreeMap<String, BTreeMap<String, usize>>,
}

/// Counts `items` into `statistics` under `key`, case by case (samples as
/// recorded left out).
fn count_cases<'a>(
    statistics: &mut BTreeMap<String, BTreeMap<String, usize>>,
    items: impl IntoIterator<Item = (&'a Item, String)>,
) {
    for (item, key) in items {
        if item.case != AS_RECORDED {
            *statistics
                .entry(key)
                .or_default()
                .entry(format!("case{}", item.case))
                .or_insert(0) += 1;
        }
    }
}

/// The samples in capture order: by image stamp, then session, then index.
fn stamp_order(records: &[SampleRecord]) -> Vec<usize> {
    stamp_sorted(&(0..records.len()).collect::<Vec<_>>(), records)
}

/// `samples` in capture order.
fn stamp_sorted(samples: &[usize], records: &[SampleRecord]) -> Vec<usize> {
    let mut sorted = samples.to_vec();
    sorted.sort_by_key(|&i| (records[i].image_stamp_nanos, records[i].session, i));
    sorted
}

/// `head`'s first `round(len · fraction)` entries, and the rest.
fn cut(mut head: Vec<usize>, fraction: f64) -> (Vec<usize>, Vec<usize>) {
    let n = ((head.len() as f64 * fraction).round() as usize).min(head.len());
    let tail = head.split_off(n);
    (head, tail)
}

/// The generator stream of the reference mechanics' shuffle of group g's
/// samples before they are split: this plus g, with the dataset's seed.
const SPLIT_STREAM: u64 = 0x5B17_0000;

/// The cases and groups by [`Cases::Reference`]. Group g with unseen scene
/// X: its test pool is X's samples in capture order; the other scenes'
/// samples in capture order, shuffled once (stream [`SPLIT_STREAM`] + g),
/// give the first `round(n · (1 − validation_fraction))` to the train
/// pool and the rest to the validation pool, each in that order; the cases
/// are drawn inside each pool ([`reference_cases`]) and go to the list of
/// that name. A random split shuffles all samples once and gives the first
/// [`RANDOM_TEST_FRACTION`] to test, then cuts the rest the same way.
fn reference_groups(
    config: &DatasetConfig,
    entries: &[SessionEntry],
    records: &[SampleRecord],
    poses_differ: &impl Fn(usize, usize) -> bool,
) -> Drawn {
    let order = stamp_order(records);
    let mut drawn = Drawn::default();
    let draw = |drawn: &mut Drawn, name: String, samples: &[usize]| -> Vec<usize> {
        let (selfs, envs): (Vec<usize>, Vec<usize>) = samples
            .iter()
            .partition(|&&i| records[i].tag == Tag::SelfInView);
        let pool = reference_pool(name, selfs, envs, config.seed);
        let items = reference_cases(&pool, drawn.pools.len(), config.case5, poses_differ);
        count_cases(
            &mut drawn.statistics,
            items.iter().map(|it| (it, pool.name.clone())),
        );
        let first = drawn.items.len();
        drawn.items.extend(items);
        drawn.pools.push(pool);
        (first..drawn.items.len()).collect()
    };
    let group = |drawn: &mut Drawn,
                 number: usize,
                 test_scene: &str,
                 [train, validation, test]: [Vec<usize>; 3]| {
        let train = draw(drawn, format!("group{number}/train"), &train);
        let validation = draw(drawn, format!("group{number}/validation"), &validation);
        let held_out = stamp_sorted(&test, records);
        let test = draw(drawn, format!("group{number}/test"), &test);
        drawn.held_out.push(held_out);
        drawn.groups.push(Group {
            number: number as u8,
            test_scene: test_scene.to_owned(),
            train,
            validation,
            test,
            unpaired: Vec::new(),
        });
    };
    let shuffled = |mut samples: Vec<usize>, number: usize| {
        shuffle(
            &mut samples,
            &mut Rng::new(config.seed, SPLIT_STREAM + number as u64),
        );
        samples
    };
    let train_fraction = 1.0 - config.validation_fraction;
    match config.split {
        Split::LeaveOneSceneOut => {
            let scene_of = |i: usize| entries[records[i].session].scene.as_str();
            let scenes = group_order(entries.iter().map(|e| e.scene.as_str()));
            for (g, scene) in scenes.iter().enumerate() {
                let (test, rest): (Vec<usize>, Vec<usize>) =
                    order.iter().partition(|&&i| scene_of(i) == scene);
                let (train, validation) = cut(shuffled(rest, g + 1), train_fraction);
                group(&mut drawn, g + 1, scene, [train, validation, test]);
            }
        }
        Split::Random => {
            let (test, rest) = cut(shuffled(order, 1), RANDOM_TEST_FRACTION);
            let (train, validation) = cut(rest, train_fraction);
            group(&mut drawn, 1, "", [train, validation, test]);
        }
    }
    drawn
}

/// The cases and groups by [`Cases::Shuffled`]: cases per scene (or over
/// all scenes when pairs may cross scenes, [`shuffled_cases`]); each group
/// tests on the items whose image is of its scene and splits the others,
/// shuffled, into validation (the first `validation_fraction`) and train.
fn shuffled_groups(
    config: &DatasetConfig,
    entries: &[SessionEntry],
    records: &[SampleRecord],
    poses_differ: &impl Fn(usize, usize) -> bool,
) -> Drawn {
    let mut rng = Rng::new(config.seed, 0xDA7A);
    let scene_of = |sample: usize| entries[records[sample].session].scene.clone();
    let mut scenes: Vec<String> = entries.iter().map(|e| e.scene.clone()).collect();
    scenes.sort();
    scenes.dedup();
    let scene_pools: Vec<(String, Vec<usize>)> = if config.cross_scene_pairs {
        vec![("all".to_owned(), (0..records.len()).collect())]
    } else {
        scenes
            .iter()
            .map(|s| {
                (
                    s.clone(),
                    (0..records.len()).filter(|&i| scene_of(i) == *s).collect(),
                )
            })
            .collect()
    };
    let mut drawn = Drawn::default();
    for (name, pool) in scene_pools {
        let selfs: Vec<usize> = pool
            .iter()
            .copied()
            .filter(|&i| records[i].tag == Tag::SelfInView)
            .collect();
        let envs: Vec<usize> = pool
            .iter()
            .copied()
            .filter(|&i| records[i].tag == Tag::Environment)
            .collect();
        let (pool, items) = shuffled_cases(
            name,
            drawn.pools.len(),
            &selfs,
            &envs,
            &mut rng,
            config.case5,
            poses_differ,
        );
        drawn.pools.push(pool);
        drawn.items.extend(items);
    }
    let items = &drawn.items;
    // An item belongs to the scene of its image.
    let item_scene: Vec<String> = items.iter().map(|it| scene_of(it.image)).collect();
    let mut groups = Vec::new();
    let mut group =
        |rng: &mut Rng, number: usize, test_scene: &str, test: Vec<usize>, mut rest: Vec<usize>| {
            shuffle(&mut rest, rng);
            let n_val = (rest.len() as f64 * config.validation_fraction).round() as usize;
            let validation = rest[..n_val].to_vec();
            let train = rest[n_val..].to_vec();
            groups.push(Group {
                number: number as u8,
                test_scene: test_scene.to_owned(),
                train,
                validation,
                test,
                unpaired: Vec::new(),
            });
        };
    match config.split {
        Split::LeaveOneSceneOut => {
            let order = group_order(entries.iter().map(|e| e.scene.as_str()));
            for (g, test_scene) in order.iter().enumerate() {
                let (test, rest): (Vec<usize>, Vec<usize>) =
                    (0..items.len()).partition(|&i| item_scene[i] == *test_scene);
                group(&mut rng, g + 1, test_scene, test, rest);
            }
        }
        Split::Random => {
            let mut all: Vec<usize> = (0..items.len()).collect();
            shuffle(&mut all, &mut rng);
            let n_test = (all.len() as f64 * RANDOM_TEST_FRACTION).round() as usize;
            let rest = all.split_off(n_test);
            all.sort_unstable();
            group(&mut rng, 1, "", all, rest);
        }
    }
    count_cases(&mut drawn.statistics, items.iter().zip(item_scene));
    // Held out: the unseen scene's samples; for a random split, those no
    // train or validation item reads.
    let order = stamp_order(records);
    drawn.held_out = groups
        .iter()
        .map(|group| match config.split {
            Split::LeaveOneSceneOut => order
                .iter()
                .copied()
                .filter(|&s| entries[records[s].session].scene == group.test_scene)
                .collect(),
            Split::Random => {
                let read: HashSet<usize> = group
                    .train
                    .iter()
                    .chain(&group.validation)
                    .flat_map(|&i| [items[i].image, items[i].proprio])
                    .collect();
                order
                    .iter()
                    .copied()
                    .filter(|s| !read.contains(s))
                    .collect()
            }
        })
        .collect();
    drawn.groups = groups;
    drawn
}

/// Adds each group's `held_out` samples as recorded (case 0,
/// [`Item::as_recorded`]) to `items` and lists them in the group's
/// [`Group::unpaired`].
fn add_unpaired(
    items: &mut Vec<Item>,
    groups: &mut [Group],
    held_out: Vec<Vec<usize>>,
    records: &[SampleRecord],
) {
    for (group, samples) in groups.iter_mut().zip(held_out) {
        for sample in samples {
            group.unpaired.push(items.len());
            items.push(Item::as_recorded(sample, records[sample].tag));
        }
    }
}

/// Refuses sessions of fewer scenes than a leave-one-scene-out group needs
/// (one to test on, another to train on), from their descriptions alone,
/// before anything is read or written.
fn check_scenes(sessions: &[PathBuf]) -> Result<()> {
    let mut scenes = Vec::new();
    for path in sessions {
        let reader = selfsense_recorder::session::SessionReader::open(path)?;
        scenes.push(reader.require_description()?.scene.clone());
    }
    let order = group_order(scenes.iter().map(String::as_str));
    if order.len() > MAX_GROUPS {
        return Err(Error::InvalidArgument(format!(
            "the sessions hold {} scenes, and a dataset has at most {MAX_GROUPS} groups; build it from fewer scenes, or with `--split random`",
            order.len()
        )));
    }
    match order.as_slice() {
        [only] => Err(Error::InvalidArgument(format!(
            "the sessions hold only one scene ({only:?}), and a leave-one-scene-out group needs two: one unseen, to test on, and another to train on; add sessions of another scene, or build with `--split random` (a seeded 80/20 split of the items, with no unseen scene)"
        ))),
        _ => Ok(()),
    }
}

/// `session`'s path relative to the dataset directory `out`, from the
/// real (canonical) paths of both, so that it still leads to the session
/// when the dataset and its sessions move together; the session's absolute
/// path where no relative one can be found.
fn relative_to_dataset(out: &Path, session: &Path) -> PathBuf {
    let (Ok(base), Ok(target)) = (std::fs::canonicalize(out), std::fs::canonicalize(session))
    else {
        return std::path::absolute(session).unwrap_or_else(|_| session.to_owned());
    };
    let (base, target): (Vec<_>, Vec<_>) =
        (base.components().collect(), target.components().collect());
    let common = base.iter().zip(&target).take_while(|(a, b)| a == b).count();
    if common == 0 {
        // Nothing shared, not even the root.
        return target.iter().collect();
    }
    let mut relative = PathBuf::new();
    for _ in common..base.len() {
        relative.push("..");
    }
    for part in &target[common..] {
        relative.push(part);
    }
    relative
}

/// Opens the dataset's file `name` in `dir` (its `what`) and checks that it
/// holds exactly `expected` bytes, as the manifest says.
fn open_sized(dir: &Path, name: &str, what: &str, expected: u64) -> Result<std::fs::File> {
    let path = dir.join(name);
    let file =
        std::fs::File::open(&path).map_err(|e| Error::io("opening a dataset file", &path, e))?;
    let bytes = file
        .metadata()
        .map_err(|e| Error::io("reading a dataset file", &path, e))?
        .len();
    if bytes != expected {
        return Err(Error::Unlabellable {
            problem: format!(
                "the dataset's {what} file {name} holds {bytes} bytes, and its manifest says {expected}: it is damaged or from another build; rebuild the dataset with `selfsense dataset`"
            ),
            path,
        });
    }
    Ok(file)
}

/// Writes atomically: a temporary file renamed into place.
fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut file = PartialFile::create(path.to_owned())?;
    file.write(bytes)?;
    file.commit()
}

/// Reads a built dataset for training: the manifest in memory, the
/// proprioception in memory (51 floats a sample), images and masks read on
/// demand with positioned reads from the file (the single file or its
/// shard's) that holds the sample, so memory stays small whatever the
/// dataset's size. Every data file is opened once, at [`Self::open`].
pub struct DatasetReader {
    manifest: Manifest,
    split: Split,
    /// The data files in sample order: one for single files.
    parts: Vec<Part>,
    proprio: Vec<f32>,
    dir: PathBuf,
}

/// The image and mask files of consecutive samples (a shard, or the
/// single files).
struct Part {
    /// Its first sample.
    first: usize,
    images: std::fs::File,
    images_name: String,
    masks: Option<(std::fs::File, String)>,
}

impl DatasetReader {
    /// Opens `dir` (as written by [`build`]) and checks it once, so that no
    /// later read can go out of range: the manifest's format and image
    /// side, every sample's session, every item's image and proprioception
    /// sample and case, every group's items, the shards
    /// ([`Manifest::validate`]); every data file's size against the
    /// manifest; and that every proprioception value is a finite number.
    ///
    /// # Errors
    /// A file is missing or unreadable, or the dataset fails a check; the
    /// message names the item, field, bound or file, and says to rebuild it.
    pub fn open(dir: &Path) -> Result<Self> {
        /// Just the version of a manifest.
        #[derive(Deserialize)]
        struct Format {
            format: u32,
        }
        /// The split beside the manifest's fields (absent: the paper's).
        #[derive(Deserialize)]
        struct SplitKey {
            #[serde(default)]
            split: Split,
        }
        let manifest_path = dir.join("manifest.json");
        let bytes = std::fs::read(&manifest_path)
            .map_err(|e| Error::io("reading the dataset manifest", &manifest_path, e))?;
        let rebuild = |problem: String| Error::Unlabellable {
            problem: format!("{problem}; rebuild the dataset with `selfsense dataset`"),
            path: manifest_path.clone(),
        };
        // The format first: another version's manifest may not parse as
        // this one, and then its version is what to report.
        if let Ok(Format { format }) = serde_json::from_slice::<Format>(&bytes)
            && !(OLDEST_MANIFEST_FORMAT..=MANIFEST_FORMAT).contains(&format)
        {
            return Err(rebuild(format_refusal(format)));
        }
        let manifest: Manifest = serde_json::from_slice(&bytes)
            .map_err(|e| rebuild(format!("the manifest does not parse ({e})")))?;
        let SplitKey { split } = serde_json::from_slice(&bytes)
            .map_err(|e| rebuild(format!("the manifest's split does not parse ({e})")))?;
        manifest.validate().map_err(rebuild)?;
        let layout = if manifest.shards.is_empty() {
            vec![Shard {
                samples: manifest.samples.len(),
                images: IMAGES_FILE.to_owned(),
                proprio: PROPRIO_FILE.to_owned(),
                masks: manifest.masks.then(|| MASKS_FILE.to_owned()),
            }]
        } else {
            manifest.shards.clone()
        };
        let pixels = u64::from(manifest.size) * u64::from(manifest.size);
        let mut parts = Vec::with_capacity(layout.len());
        let mut proprio = Vec::with_capacity(manifest.samples.len() * PROPRIO_LEN);
        let mut first = 0;
        for shard in &layout {
            let samples = shard.samples as u64;
            let images = open_sized(dir, &shard.images, "images", samples * pixels * 3)?;
            let masks = match &shard.masks {
                Some(name) => Some((
                    open_sized(dir, name, "masks", samples * pixels)?,
                    name.clone(),
                )),
                None => None,
            };
            let proprio_path = dir.join(&shard.proprio);
            let mut file = open_sized(
                dir,
                &shard.proprio,
                "proprioception",
                samples * (PROPRIO_LEN * 4) as u64,
            )?;
            // Its size is the manifest's samples' (checked above); read
            // exactly that, whatever happens to the file meanwhile.
            let mut raw = vec![0u8; shard.samples * PROPRIO_LEN * 4];
            std::io::Read::read_exact(&mut file, &mut raw)
                .map_err(|e| Error::io("reading the dataset proprioception", &proprio_path, e))?;
            let values = raw
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]));
            for (k, value) in values.enumerate() {
                if !value.is_finite() {
                    return Err(Error::Unlabellable {
                        problem: format!(
                            "sample {}'s proprioception value {} is {value}, not a finite number; rebuild the dataset with `selfsense dataset`",
                            first + k / PROPRIO_LEN,
                            k % PROPRIO_LEN,
                        ),
                        path: proprio_path,
                    });
                }
                proprio.push(value);
            }
            parts.push(Part {
                first,
                images,
                images_name: shard.images.clone(),
                masks,
            });
            first += shard.samples;
        }
        Ok(Self {
            manifest,
            split,
            parts,
            proprio,
            dir: dir.to_owned(),
        })
    }

    /// How the dataset's groups were made (the manifest's `split`).
    #[must_use]
    pub fn split(&self) -> Split {
        self.split
    }

    /// The manifest.
    #[must_use]
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// The dataset's directory, as it was opened.
    #[must_use]
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Where session `entry` of the manifest is, resolved against the
    /// dataset's directory ([`Manifest::session_path`]).
    #[must_use]
    pub fn session_path(&self, entry: &SessionEntry) -> PathBuf {
        self.manifest.session_path(&self.dir, entry)
    }

    /// The image files in sample order (one, or one a shard): read one
    /// after another, they are every sample's image in order.
    #[must_use]
    pub fn image_files(&self) -> Vec<PathBuf> {
        self.parts
            .iter()
            .map(|part| self.dir.join(&part.images_name))
            .collect()
    }

    /// Bytes of one image.
    #[must_use]
    pub fn image_bytes(&self) -> usize {
        self.manifest.size as usize * self.manifest.size as usize * 3
    }

    /// Proprioception of sample `i`.
    ///
    /// # Panics
    /// `sample` is not below the number of samples. Every sample index in
    /// the manifest was checked when the dataset was opened.
    #[must_use]
    pub fn proprio(&self, sample: usize) -> &[f32] {
        &self.proprio[sample * PROPRIO_LEN..(sample + 1) * PROPRIO_LEN]
    }

    /// Reads the image of sample `i` into `out` (`image_bytes()` long).
    ///
    /// # Errors
    /// `sample` is out of range, `out` is not one image long, or the file
    /// cannot be read.
    pub fn read_image(&self, sample: usize, out: &mut [u8]) -> Result<()> {
        let (part, index) = self.part_of(sample, "images")?;
        let file = (&part.images, part.images_name.as_str());
        self.read_record(file, self.image_bytes(), index, out)
    }

    /// The part holding `sample`, and the sample's index in it.
    fn part_of(&self, sample: usize, what: &str) -> Result<(&Part, usize)> {
        let samples = self.manifest.samples.len();
        let at = self.parts.partition_point(|part| part.first <= sample);
        match at.checked_sub(1).and_then(|k| self.parts.get(k)) {
            Some(part) if sample < samples => Ok((part, sample - part.first)),
            _ => Err(Error::InvalidArgument(format!(
                "sample {sample} of the dataset's {what} is out of range, {}: {}",
                past_the_end(samples, "sample"),
                self.dir.display()
            ))),
        }
    }

    /// Reads record `index` of `len` bytes from `file` (the dataset's file
    /// of that name) into `out`.
    fn read_record(
        &self,
        (file, name): (&std::fs::File, &str),
        len: usize,
        index: usize,
        out: &mut [u8],
    ) -> Result<()> {
        use std::os::unix::fs::FileExt as _;
        if out.len() != len {
            return Err(Error::InvalidArgument(format!(
                "a record of {name} is {len} bytes, not {}",
                out.len()
            )));
        }
        file.read_exact_at(out, (index * len) as u64)
            .map_err(|e| Error::io("reading the dataset", self.dir.join(name), e))
    }

    /// Whether the dataset holds the samples' arm silhouettes.
    #[must_use]
    pub fn has_masks(&self) -> bool {
        self.manifest.masks
    }

    /// Reads the arm silhouette of sample `i` into `out` (`size²` bytes,
    /// 0 no arm … 255 all arm).
    ///
    /// # Errors
    /// The dataset was built without masks, or `sample` is out of range.
    pub fn read_mask(&self, sample: usize, out: &mut [u8]) -> Result<()> {
        let (part, index) = self.part_of(sample, "masks")?;
        let (file, name) = part.masks.as_ref().ok_or_else(|| {
            Error::InvalidArgument(format!(
                "the dataset {} has no arm masks; rebuild it with `selfsense dataset --masks`",
                self.dir.display()
            ))
        })?;
        let len = self.image_bytes() / 3;
        self.read_record((file, name), len, index, out)
    }

    /// A batch of items: images (RGB, HWC, concatenated), proprioception
    /// (51 per item, concatenated) and labels (1 = self, 0 = environment).
    pub fn batch(&self, items: &[usize]) -> Result<(Vec<u8>, Vec<f32>, Vec<u8>)> {
        let len = self.image_bytes();
        let mut images = vec![0u8; items.len() * len];
        let mut proprio = Vec::with_capacity(items.len() * PROPRIO_LEN);
        let mut labels = Vec::with_capacity(items.len());
        for (k, &i) in items.iter().enumerate() {
            let item = self
                .manifest
                .items
                .get(i)
                .ok_or_else(|| Error::InvalidArgument(format!("item {i} out of range")))?;
            self.read_image(item.image, &mut images[k * len..(k + 1) * len])?;
            proprio.extend_from_slice(self.proprio(item.proprio));
            labels.push(u8::from(item.tag == Tag::SelfInView));
        }
        Ok((images, proprio, labels))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn groups_take_the_papers_scenes_in_its_order_then_others_by_name() {
        let order = group_order(["kitchen", "in_lab", "atrium", "front_computers", "in_lab"]);
        assert_eq!(order, ["front_computers", "in_lab", "atrium", "kitchen"]);
        assert_eq!(
            group_order(GROUP_TEST_SCENES.iter().rev().copied()),
            GROUP_TEST_SCENES
        );
    }

    /// A valid 16×16 dataset of three samples and three items (cases 1, 2
    /// and 4) in one group, written into `dir` with `edit` applied to its
    /// manifest first.
    fn write_dataset(dir: &Path, edit: impl FnOnce(&mut Manifest)) {
        let sample = |tag| SampleRecord {
            session: 0,
            image_stamp_nanos: 0,
            joint_stamp_nanos: 0,
            tag,
        };
        let item = |image, proprio, tag, case| Item {
            image,
            proprio,
            tag,
            case,
            pool: None,
            position: None,
            partner: None,
        };
        let mut manifest = Manifest {
            format: MANIFEST_FORMAT,
            size: 16,
            seed: 0,
            sessions: vec![SessionEntry {
                path: PathBuf::from("s.mcap"),
                session_id: "s".to_owned(),
                scene: "in_lab".to_owned(),
                class: None,
                camera: None,
            }],
            samples: vec![
                sample(Tag::SelfInView),
                sample(Tag::Environment),
                sample(Tag::Environment),
            ],
            items: vec![
                item(0, 0, Tag::SelfInView, 1),
                item(1, 1, Tag::Environment, 2),
                item(2, 0, Tag::Environment, 4),
            ],
            groups: vec![Group {
                number: 1,
                test_scene: "front_computers".to_owned(),
                train: vec![0, 1],
                validation: vec![2],
                test: Vec::new(),
                unpaired: Vec::new(),
            }],
            statistics: BTreeMap::new(),
            masks: true,
            cases: Cases::Shuffled,
            labels: LabelSource::Frame,
            pools: Vec::new(),
            shards: Vec::new(),
        };
        edit(&mut manifest);
        let n = manifest.samples.len();
        std::fs::write(dir.join("images.u8"), vec![7u8; n * 16 * 16 * 3]).unwrap();
        std::fs::write(dir.join("masks.u8"), vec![0u8; n * 16 * 16]).unwrap();
        std::fs::write(dir.join("proprio.f32"), vec![0u8; n * PROPRIO_LEN * 4]).unwrap();
        std::fs::write(
            dir.join("manifest.json"),
            serde_json::to_vec(&manifest).unwrap(),
        )
        .unwrap();
    }

    /// The message of opening a dataset whose manifest `edit` damaged.
    fn refusal(edit: impl FnOnce(&mut Manifest)) -> String {
        let dir = tempfile::tempdir().unwrap();
        write_dataset(dir.path(), edit);
        match DatasetReader::open(dir.path()) {
            Ok(_) => panic!("the damaged dataset was opened"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn a_valid_dataset_opens_and_reads_every_item() {
        let dir = tempfile::tempdir().unwrap();
        write_dataset(dir.path(), |_| {});
        let reader = DatasetReader::open(dir.path()).unwrap();
        let (images, proprio, labels) = reader.batch(&[0, 1, 2]).unwrap();
        assert_eq!(images.len(), 3 * 16 * 16 * 3);
        assert_eq!(proprio.len(), 3 * PROPRIO_LEN);
        assert_eq!(labels, [1, 0, 0]);
    }

    #[test]
    fn manifest_indices_past_the_end_are_refused_at_open_with_the_item_and_bound() {
        for (edit, expected) in [
            (
                Box::new(|m: &mut Manifest| m.items[1].image = 2405)
                    as Box<dyn FnOnce(&mut Manifest)>,
                "item 1's image is sample 2405, but the dataset has only 3 samples (0 to 2)",
            ),
            (
                Box::new(|m: &mut Manifest| m.items[2].proprio = 3),
                "item 2's proprio is sample 3, but the dataset has only 3 samples (0 to 2)",
            ),
            (
                Box::new(|m: &mut Manifest| m.groups[0].validation = vec![999_999]),
                "group 1's validation split lists item 999999, but the dataset has only 3 items (0 to 2)",
            ),
            (
                Box::new(|m: &mut Manifest| m.groups[0].train.push(3)),
                "group 1's train split lists item 3",
            ),
            (
                Box::new(|m: &mut Manifest| m.samples[2].session = 99),
                "sample 2's session is 99, but the dataset has only one session (0)",
            ),
            (
                Box::new(|m: &mut Manifest| m.items[0].case = 200),
                "item 0's case is 200, and cases are 0 to 5",
            ),
            (
                Box::new(|m: &mut Manifest| m.groups[0].number = 9),
                "a group is numbered 9",
            ),
        ] {
            let err = refusal(edit);
            assert!(err.contains(expected), "{err}");
            assert!(
                err.contains("rebuild the dataset with `selfsense dataset`")
                    && err.ends_with("manifest.json"),
                "{err}"
            );
        }
    }

    #[test]
    fn another_manifest_format_is_refused_even_when_it_does_not_parse() {
        let err = refusal(|m| m.format = 999);
        assert!(
            err.contains("format is 999, and this selfsense reads format 1 or 2"),
            "{err}"
        );
        // A future format with another layout: its version is what is reported.
        let dir = tempfile::tempdir().unwrap();
        write_dataset(dir.path(), |_| {});
        std::fs::write(
            dir.path().join("manifest.json"),
            br#"{"format": 3, "tensors": []}"#,
        )
        .unwrap();
        let err = DatasetReader::open(dir.path()).err().unwrap().to_string();
        assert!(err.contains("format is 3"), "{err}");
    }

    #[test]
    fn an_image_size_outside_the_builders_range_is_refused() {
        for size in [0, 8, 60_000] {
            let err = refusal(|m| m.size = size);
            assert!(
                err.contains(&format!("image size is {size}, outside 16 to 1024")),
                "{err}"
            );
        }
    }

    #[test]
    fn non_finite_proprioception_is_refused_with_its_sample() {
        let dir = tempfile::tempdir().unwrap();
        write_dataset(dir.path(), |_| {});
        let mut raw = std::fs::read(dir.path().join("proprio.f32")).unwrap();
        let at = (PROPRIO_LEN + 7) * 4;
        raw[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
        std::fs::write(dir.path().join("proprio.f32"), raw).unwrap();
        let err = DatasetReader::open(dir.path()).err().unwrap().to_string();
        assert!(
            err.contains("sample 1's proprioception value 7 is NaN")
                && err.ends_with("proprio.f32"),
            "{err}"
        );
    }

    #[test]
    fn samples_as_recorded_and_pools_are_checked_too() {
        let dir = tempfile::tempdir().unwrap();
        write_dataset(dir.path(), |m| {
            m.items.push(Item::as_recorded(1, Tag::Environment));
            m.groups[0].unpaired = vec![3];
        });
        let reader = DatasetReader::open(dir.path()).unwrap();
        assert_eq!(reader.batch(&[3]).unwrap().2, [0]);
        for (edit, expected) in [
            (
                Box::new(|m: &mut Manifest| m.groups[0].unpaired = vec![3])
                    as Box<dyn FnOnce(&mut Manifest)>,
                "group 1's unpaired split lists item 3",
            ),
            (
                Box::new(|m: &mut Manifest| m.items[0].pool = Some(0)),
                "item 0's pool is 0, but the dataset has no pools",
            ),
            (
                Box::new(|m: &mut Manifest| m.items[0].partner = Some(7)),
                "item 0's partner is sample 7",
            ),
            (
                Box::new(|m: &mut Manifest| {
                    m.pools.push(Pool {
                        name: "group1/test".to_owned(),
                        self_samples: vec![0],
                        environment_samples: vec![1, 5],
                        permutation: vec![0],
                        m: 1,
                        q: 0,
                    });
                }),
                "pool group1/test lists sample 5",
            ),
        ] {
            let err = refusal(edit);
            assert!(err.contains(expected), "{err}");
        }
    }

    #[test]
    fn a_manifest_from_before_pools_and_cases_were_recorded_reads_as_shuffled_frame_labels() {
        let dir = tempfile::tempdir().unwrap();
        write_dataset(dir.path(), |_| {});
        let path = dir.path().join("manifest.json");
        let mut json: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
        let fields = json.as_object_mut().unwrap();
        for key in ["cases", "labels", "pools"] {
            assert!(fields.remove(key).is_some(), "{key}");
        }
        for group in fields["groups"].as_array_mut().unwrap() {
            assert!(group.as_object_mut().unwrap().remove("unpaired").is_some());
        }
        std::fs::write(&path, serde_json::to_vec(&json).unwrap()).unwrap();
        let reader = DatasetReader::open(dir.path()).unwrap();
        let manifest = reader.manifest();
        assert_eq!(
            (manifest.cases, manifest.labels),
            (Cases::Shuffled, LabelSource::Frame)
        );
        assert!(manifest.pools.is_empty() && manifest.groups[0].unpaired.is_empty());
        assert_eq!(manifest.items[0].pool, None);
    }

    /// Rewrites the dataset `write_dataset` left in `dir` as shards of
    /// `counts` samples, sample s's image bytes all `s`, its mask bytes all
    /// `100 + s`, its proprioception values all `s`; the single files
    /// removed.
    fn shard_dataset(dir: &Path, counts: &[usize]) {
        let path = dir.join("manifest.json");
        let mut manifest: Manifest =
            serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
        manifest.format = MANIFEST_FORMAT;
        manifest.shards.clear();
        let mut sample = 0u8;
        for (k, &n) in counts.iter().enumerate() {
            let shard = Shard::numbered(k, n, true);
            let (mut images, mut masks, mut proprio) = (Vec::new(), Vec::new(), Vec::new());
            for _ in 0..n {
                images.extend([sample; 16 * 16 * 3]);
                masks.extend([100 + sample; 16 * 16]);
                for _ in 0..PROPRIO_LEN {
                    proprio.extend(f32::from(sample).to_le_bytes());
                }
                sample += 1;
            }
            std::fs::write(dir.join(&shard.images), images).unwrap();
            std::fs::write(dir.join(shard.masks.as_ref().unwrap()), masks).unwrap();
            std::fs::write(dir.join(&shard.proprio), proprio).unwrap();
            manifest.shards.push(shard);
        }
        for name in [IMAGES_FILE, PROPRIO_FILE, MASKS_FILE] {
            std::fs::remove_file(dir.join(name)).unwrap();
        }
        std::fs::write(&path, serde_json::to_vec(&manifest).unwrap()).unwrap();
    }

    #[test]
    fn every_sample_is_read_from_its_own_shard() {
        let dir = tempfile::tempdir().unwrap();
        write_dataset(dir.path(), |_| {});
        shard_dataset(dir.path(), &[2, 1]);
        let reader = DatasetReader::open(dir.path()).unwrap();
        let (mut image, mut mask) = (vec![0u8; 16 * 16 * 3], vec![0u8; 16 * 16]);
        for s in 0..3u8 {
            reader.read_image(usize::from(s), &mut image).unwrap();
            reader.read_mask(usize::from(s), &mut mask).unwrap();
            assert!(image.iter().all(|&b| b == s), "image of sample {s}");
            assert!(mask.iter().all(|&b| b == 100 + s), "mask of sample {s}");
            assert_eq!(reader.proprio(usize::from(s)), [f32::from(s); PROPRIO_LEN]);
        }
        let err = reader.read_image(3, &mut image).unwrap_err().to_string();
        assert!(
            err.contains("sample 3") && err.contains("only 3 samples"),
            "{err}"
        );
        assert_eq!(
            reader.image_files(),
            [
                dir.path().join("images-00000.u8"),
                dir.path().join("images-00001.u8")
            ]
        );
    }

    #[test]
    fn a_shard_of_the_wrong_size_is_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        write_dataset(dir.path(), |_| {});
        shard_dataset(dir.path(), &[1, 2]);
        for name in ["images-00001.u8", "proprio-00001.f32", "masks-00000.u8"] {
            let path = dir.path().join(name);
            let good = std::fs::read(&path).unwrap();
            std::fs::write(&path, &good[..good.len() - 1]).unwrap();
            let err = DatasetReader::open(dir.path()).err().unwrap().to_string();
            assert!(
                err.contains(&format!("file {name} holds {} bytes", good.len() - 1))
                    && err.contains("rebuild the dataset")
                    && err.ends_with(name),
                "{err}"
            );
            std::fs::write(&path, good).unwrap();
        }
        std::fs::remove_file(dir.path().join("images-00000.u8")).unwrap();
        let err = DatasetReader::open(dir.path()).err().unwrap().to_string();
        assert!(err.ends_with("images-00000.u8"), "{err}");
    }

    #[test]
    fn shards_that_do_not_fit_the_manifest_are_refused() {
        let shards = |counts: &[usize], masks: bool| -> Vec<Shard> {
            counts
                .iter()
                .enumerate()
                .map(|(k, &n)| Shard::numbered(k, n, masks))
                .collect()
        };
        for (edit, expected) in [
            (
                Box::new(|m: &mut Manifest| {
                    m.format = 2;
                    m.shards = shards(&[1, 1], true);
                }) as Box<dyn FnOnce(&mut Manifest)>,
                "the shards hold 2 samples, and the manifest lists 3",
            ),
            (
                Box::new(|m: &mut Manifest| {
                    m.format = 2;
                    m.shards = shards(&[3, 0], true);
                }),
                "shard 1 holds no samples",
            ),
            (
                Box::new(|m: &mut Manifest| {
                    m.format = 2;
                    m.shards = shards(&[3], false);
                }),
                "shard 0 has no mask file, and the manifest says the dataset has masks",
            ),
            (
                Box::new(|m: &mut Manifest| {
                    m.format = 2;
                    m.shards = shards(&[3], true);
                    m.shards[0].proprio = "../elsewhere.f32".to_owned();
                }),
                "shard 0's file \"../elsewhere.f32\" is not a file name in the dataset directory",
            ),
            (
                Box::new(|m: &mut Manifest| {
                    m.format = 2;
                    m.shards = shards(&[2, 1], true);
                    m.shards[1].images = "images-00000.u8".to_owned();
                }),
                "shard 1's file \"images-00000.u8\" is named twice",
            ),
            (
                Box::new(|m: &mut Manifest| {
                    m.format = 1;
                    m.shards = shards(&[3], true);
                }),
                "the manifest is of format 1 and lists shards",
            ),
        ] {
            let err = refusal(edit);
            assert!(err.contains(expected), "{err}");
        }
    }

    #[test]
    fn session_paths_resolve_against_the_dataset_directory_from_format_2() {
        let dir = tempfile::tempdir().unwrap();
        write_dataset(dir.path(), |m| {
            m.format = 2;
            m.sessions[0].path = PathBuf::from("../sessions/s.mcap");
        });
        let reader = DatasetReader::open(dir.path()).unwrap();
        let entry = &reader.manifest().sessions[0];
        assert_eq!(
            reader.session_path(entry),
            dir.path().join("../sessions/s.mcap")
        );
        let absolute = SessionEntry {
            path: PathBuf::from("/data/s.mcap"),
            ..entry.clone()
        };
        assert_eq!(reader.session_path(&absolute), Path::new("/data/s.mcap"));
        // Format 1: the path as the builder was given it.
        let old = tempfile::tempdir().unwrap();
        write_dataset(old.path(), |m| {
            m.format = 1;
            m.sessions[0].path = PathBuf::from("sessions/s.mcap");
        });
        let reader = DatasetReader::open(old.path()).unwrap();
        assert_eq!(
            reader.session_path(&reader.manifest().sessions[0]),
            Path::new("sessions/s.mcap")
        );
    }

    #[test]
    fn a_session_beside_the_dataset_is_reached_through_the_parent() {
        let dir = tempfile::tempdir().unwrap();
        let (out, sessions) = (dir.path().join("runs/dataset"), dir.path().join("sessions"));
        std::fs::create_dir_all(&out).unwrap();
        std::fs::create_dir_all(&sessions).unwrap();
        let session = sessions.join("a.mcap");
        std::fs::write(&session, b"").unwrap();
        assert_eq!(
            relative_to_dataset(&out, &session),
            Path::new("../../sessions/a.mcap")
        );
        let inside = out.join("a.mcap");
        std::fs::write(&inside, b"").unwrap();
        assert_eq!(relative_to_dataset(&out, &inside), Path::new("a.mcap"));
        // One that is not there has no real path: its absolute path.
        let gone = relative_to_dataset(&out, Path::new("no/such.mcap"));
        assert!(
            gone.is_absolute() && gone.ends_with("no/such.mcap"),
            "{}",
            gone.display()
        );
    }

    #[test]
    fn a_shard_smaller_than_one_sample_names_the_smallest_that_works() {
        let one = sample_bytes(224, true);
        assert_eq!(one, 224 * 224 * 4 + 204);
        assert_eq!(samples_per_shard(224, true, one).unwrap(), 1);
        assert_eq!(samples_per_shard(224, true, 3 * one - 1).unwrap(), 2);
        let err = samples_per_shard(224, true, one - 1)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("smallest shard size that works is 0.000200908 GB"),
            "{err}"
        );
        assert_eq!(decimal_gigabytes(2_500_000_000), "2.5");
        assert_eq!(decimal_gigabytes(3_000_000_000), "3");
    }

    #[test]
    fn only_the_builders_data_file_names_count_as_data_files() {
        for name in [
            "images.u8",
            "proprio.f32",
            "masks.u8",
            "images-00000.u8",
            "proprio-00012.f32",
            "masks-123456.u8",
        ] {
            assert!(is_data_file_name(name), "{name}");
        }
        for name in [
            "manifest.json",
            "images-1.u8",
            "images-0000a.u8",
            "proprio-00000.u8",
            "notes-00000.u8",
        ] {
            assert!(!is_data_file_name(name), "{name}");
        }
    }

    #[test]
    fn camera_intrinsics_give_back_the_projection_they_came_from() {
        let info = CameraInfo {
            width: 1280,
            height: 720,
            k: [700.5, 0.0, 640.25, 0.0, 701.0, 360.5, 0.0, 0.0, 1.0],
            ..CameraInfo::default()
        };
        let intrinsics = CameraIntrinsics::of(&info);
        let back = intrinsics.to_camera_info();
        assert_eq!(
            (back.width, back.height, back.k),
            (info.width, info.height, info.k)
        );
        assert!(back.validate().is_ok());
        let json = serde_json::to_string(&intrinsics).unwrap();
        assert_eq!(
            serde_json::from_str::<CameraIntrinsics>(&json).unwrap(),
            intrinsics
        );
    }
}
