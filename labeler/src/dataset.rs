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
//! Same inputs and seed, same bytes.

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

/// The manifest format this builder writes and [`DatasetReader`] reads.
pub const MANIFEST_FORMAT: u32 = 1;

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
    /// Also write each sample's arm silhouette (`masks.u8`), for training
    /// with pasted backgrounds (`train --paste`).
    pub masks: bool,
    /// How the items are split into groups.
    pub split: Split,
    /// The robot and camera mount the masks are drawn with; the built-in
    /// Baxter and ZED when `None`.
    pub setup: Option<std::sync::Arc<selfsense_body::Setup>>,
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
    /// Whether `masks.u8` holds every sample's arm silhouette.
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
        if self.format != MANIFEST_FORMAT {
            return Err(format!(
                "the manifest's format is {}, and this selfsense reads format {MANIFEST_FORMAT}",
                self.format
            ));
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
    /// File path as given.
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
    proprio: Vec<Proprio>,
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

    fn commit(self) -> Result<()> {
        let file = self
            .w
            .into_inner()
            .map_err(|e| Error::io("writing the dataset", &self.tmp, e.into_error()))?;
        file.sync_all()
            .map_err(|e| Error::io("writing the dataset", &self.tmp, e))?;
        std::fs::rename(&self.tmp, &self.path)
            .map_err(|e| Error::io("moving the dataset file into place", &self.path, e))
    }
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
    fn emit(
        &mut self,
        images: &mut PartialFile,
        mut masks: Option<&mut PartialFile>,
        loaded: &mut Loaded,
    ) -> Result<()> {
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
            images.write(&pixels)?;
            if let Some(file) = masks.as_deref_mut() {
                let renderer = self.masks.as_mut().ok_or_else(|| Error::Unlabellable {
                    problem: "the arms' masks were asked for without a camera model".to_owned(),
                    path: self.path.to_owned(),
                })?;
                file.write(&renderer.mask(&f.positions)?)?;
            }
            loaded.records.push(SampleRecord {
                session: self.session,
                image_stamp_nanos: f.stamp,
                joint_stamp_nanos: f.joint_stamp,
                tag,
            });
            loaded.proprio.push(f.proprio);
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
/// samples' resized images appended to `images` in order.
fn load_session(
    index: usize,
    path: &Path,
    config: &DatasetConfig,
    images: &mut PartialFile,
    mut masks: Option<&mut PartialFile>,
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
            if masks.is_some() && order.masks.is_none() {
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
            order.emit(images, masks.as_deref_mut(), loaded)?;
        }
        drop(job_tx);
        // The workers finish what is queued, then their senders drop.
        for (i, out) in &done_rx {
            order.ready.insert(i, out);
            order.emit(images, masks.as_deref_mut(), loaded)?;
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

/// Builds the dataset from labelled `sessions` into `out` (created; must be empty or new).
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
    if config.split == Split::LeaveOneSceneOut {
        check_scenes(sessions)?;
    }
    std::fs::create_dir_all(out)
        .map_err(|e| Error::io("creating the dataset directory", out, e))?;
    let mut images = PartialFile::create(out.join("images.u8"))?;
    let mut masks = if config.masks {
        Some(PartialFile::create(out.join("masks.u8"))?)
    } else {
        None
    };
    let mut loaded = Loaded {
        records: Vec::new(),
        proprio: Vec::new(),
        positions: Vec::new(),
    };
    let mut entries: Vec<SessionEntry> = Vec::new();
    let mut first_names: Option<(Vec<String>, PathBuf)> = None;
    for (i, path) in sessions.iter().enumerate() {
        let (entry, names) =
            load_session(i, path, config, &mut images, masks.as_mut(), &mut loaded)?;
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
    };
    images.commit()?;
    if let Some(masks) = masks {
        masks.commit()?;
    } else {
        // A stale file from an earlier build must not pass for this one's.
        let stale = out.join("masks.u8");
        if stale.exists() {
            std::fs::remove_file(&stale)
                .map_err(|e| Error::io("removing an earlier build's masks", &stale, e))?;
        }
    }
    let proprio_bytes: Vec<u8> = loaded
        .proprio
        .iter()
        .flat_map(|p| p.values().iter().flat_map(|v| v.to_le_bytes()))
        .collect();
    write_file(&out.join("proprio.f32"), &proprio_bytes)?;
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

/// Writes atomically: a temporary file renamed into place.
fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut file = PartialFile::create(path.to_owned())?;
    file.write(bytes)?;
    file.commit()
}

/// Reads a built dataset for training: the manifest in memory, the
/// proprioception in memory (51 floats a sample), images read on demand
/// with positioned reads, so memory stays small whatever the dataset's size.
pub struct DatasetReader {
    manifest: Manifest,
    split: Split,
    images: std::fs::File,
    masks: Option<std::fs::File>,
    proprio: Vec<f32>,
    dir: PathBuf,
}

impl DatasetReader {
    /// Opens `dir` (as written by [`build`]) and checks it once, so that no
    /// later read can go out of range: the manifest's format and image
    /// side, every sample's session, every item's image and proprioception
    /// sample and case, every group's items ([`Manifest::validate`]); the
    /// files' sizes against the manifest; and that every proprioception
    /// value is a finite number.
    ///
    /// # Errors
    /// A file is missing or unreadable, or the dataset fails a check; the
    /// message names the item, field and bound, and says to rebuild it.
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
            && format != MANIFEST_FORMAT
        {
            return Err(rebuild(format!(
                "the manifest's format is {format}, and this selfsense reads format {MANIFEST_FORMAT}"
            )));
        }
        let manifest: Manifest = serde_json::from_slice(&bytes)
            .map_err(|e| rebuild(format!("the manifest does not parse ({e})")))?;
        let SplitKey { split } = serde_json::from_slice(&bytes)
            .map_err(|e| rebuild(format!("the manifest's split does not parse ({e})")))?;
        manifest.validate().map_err(rebuild)?;
        let n = manifest.samples.len();
        let images_path = dir.join("images.u8");
        let images = std::fs::File::open(&images_path)
            .map_err(|e| Error::io("opening the dataset images", &images_path, e))?;
        let image_bytes = images
            .metadata()
            .map_err(|e| Error::io("reading the dataset images", &images_path, e))?
            .len();
        let expected = (n * manifest.size as usize * manifest.size as usize * 3) as u64;
        let proprio_path = dir.join("proprio.f32");
        let raw = std::fs::read(&proprio_path)
            .map_err(|e| Error::io("reading the dataset proprioception", &proprio_path, e))?;
        if image_bytes != expected || raw.len() != n * PROPRIO_LEN * 4 {
            return Err(Error::Unlabellable {
                problem: format!(
                    "the dataset files do not match its manifest ({image_bytes} image bytes for {expected}, {} proprioception bytes for {}); rebuild it",
                    raw.len(),
                    n * PROPRIO_LEN * 4
                ),
                path: dir.to_owned(),
            });
        }
        let proprio: Vec<f32> = raw
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        if let Some(k) = proprio.iter().position(|v| !v.is_finite()) {
            return Err(Error::Unlabellable {
                problem: format!(
                    "sample {}'s proprioception value {} is {}, not a finite number; rebuild the dataset with `selfsense dataset`",
                    k / PROPRIO_LEN,
                    k % PROPRIO_LEN,
                    proprio[k]
                ),
                path: proprio_path,
            });
        }
        let masks = if manifest.masks {
            let masks_path = dir.join("masks.u8");
            let masks = std::fs::File::open(&masks_path)
                .map_err(|e| Error::io("opening the dataset's masks", &masks_path, e))?;
            let bytes = masks
                .metadata()
                .map_err(|e| Error::io("reading the dataset's masks", &masks_path, e))?
                .len();
            let expected = (n * manifest.size as usize * manifest.size as usize) as u64;
            if bytes != expected {
                return Err(Error::Unlabellable {
                    problem: format!(
                        "the masks do not match the manifest ({bytes} bytes for {expected}); rebuild the dataset with `selfsense dataset --masks`"
                    ),
                    path: masks_path,
                });
            }
            Some(masks)
        } else {
            None
        };
        Ok(Self {
            manifest,
            split,
            images,
            masks,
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
    pub fn read_image(&self, sample: usize, out: &mut [u8]) -> Result<()> {
        self.read_record(&self.images, "images.u8", self.image_bytes(), sample, out)
    }

    /// Reads record `sample` of `len` bytes from `file` (the dataset's
    /// `name`) into `out`.
    fn read_record(
        &self,
        file: &std::fs::File,
        name: &str,
        len: usize,
        sample: usize,
        out: &mut [u8],
    ) -> Result<()> {
        use std::os::unix::fs::FileExt as _;
        let samples = self.manifest.samples.len();
        if sample >= samples {
            return Err(Error::InvalidArgument(format!(
                "sample {sample} of {name} is out of range, {}: {}",
                past_the_end(samples, "sample"),
                self.dir.display()
            )));
        }
        if out.len() != len {
            return Err(Error::InvalidArgument(format!(
                "a record of {name} is {len} bytes, not {}",
                out.len()
            )));
        }
        file.read_exact_at(out, (sample * len) as u64)
            .map_err(|e| Error::io("reading the dataset", self.dir.join(name), e))
    }

    /// Whether the dataset holds the samples' arm silhouettes.
    #[must_use]
    pub fn has_masks(&self) -> bool {
        self.masks.is_some()
    }

    /// Reads the arm silhouette of sample `i` into `out` (`size²` bytes,
    /// 0 no arm … 255 all arm).
    ///
    /// # Errors
    /// The dataset was built without masks, or `sample` is out of range.
    pub fn read_mask(&self, sample: usize, out: &mut [u8]) -> Result<()> {
        let masks = self.masks.as_ref().ok_or_else(|| {
            Error::InvalidArgument(format!(
                "the dataset {} has no arm masks; rebuild it with `selfsense dataset --masks`",
                self.dir.display()
            ))
        })?;
        let len = self.image_bytes() / 3;
        self.read_record(masks, "masks.u8", len, sample, out)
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
            err.contains("format is 999, and this selfsense reads format 1"),
            "{err}"
        );
        // A future format with another layout: its version is what is reported.
        let dir = tempfile::tempdir().unwrap();
        write_dataset(dir.path(), |_| {});
        std::fs::write(
            dir.path().join("manifest.json"),
            br#"{"format": 2, "tensors": []}"#,
        )
        .unwrap();
        let err = DatasetReader::open(dir.path()).err().unwrap().to_string();
        assert!(err.contains("format is 2"), "{err}");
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
