//! The dataset builder: labelled sessions of several scenes → the paper's
//! leave-one-scene-out groups (one per scene the sessions hold) and
//! confounding cases, with images pre-processed once; or, for sessions of
//! too few scenes, one seeded random split of the items
//! ([`Split::Random`]).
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
//! * `manifest.json` — the sessions, every sample's provenance (session,
//!   image stamp, joint stamp, label), the items of each case (image sample,
//!   proprioception sample, label), the groups' train/validation/test item
//!   lists, statistics, and `split`: which [`Split`] made the groups.
//!
//! Same inputs and seed, same bytes.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use selfsense_body::rng::Rng;
use selfsense_recorder::ros2msg::JointState;
use selfsense_recorder::ros2msg::sensor_msgs::ImageMessage;
use selfsense_recorder::session::{RawMessage, SampleJoin};
use selfsense_recorder::topics;

use crate::resize::area_resize_rgb;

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

/// Confounding cases are numbered 1 to this (see [`confounding_cases`]).
pub const CASES: u8 = 5;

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
    /// Whether confounding pairs may take their partner from another scene.
    pub cross_scene_pairs: bool,
    /// Build case 5 (self image with self proprioception of another pose → environment).
    pub case5: bool,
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

/// The share of the items [`Split::Random`] tests on.
pub const RANDOM_TEST_FRACTION: f64 = 0.2;

impl Default for DatasetConfig {
    fn default() -> Self {
        Self {
            size: 224,
            seed: 0,
            stationary_max_speed: None,
            min_confidence: None,
            cross_scene_pairs: false,
            case5: false,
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
    /// Confounding case, 1 to 5.
    pub case: u8,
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
        for (i, item) in self.items.iter().enumerate() {
            for (field, sample) in [("image", item.image), ("proprio", item.proprio)] {
                if sample >= samples {
                    return Err(format!(
                        "item {i}'s {field} is sample {sample}, {}",
                        past_the_end(samples, "sample")
                    ));
                }
            }
            if !(1..=CASES).contains(&item.case) {
                return Err(format!(
                    "item {i}'s case is {}, and cases are 1 to {CASES}",
                    item.case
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
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SessionEntry {
    /// File path as given.
    pub path: PathBuf,
    /// Session id.
    pub session_id: String,
    /// Scene name.
    pub scene: String,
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

/// Builds the confounding cases from one pool of self and environment
/// samples (indices into the samples list), as the paper's reference code
/// does: m = min(#self, #env), q = 25 % of m, one seeded permutation of each
/// class; case 1 the first q self, case 2 the first q environment, case 3
/// the next q environment with their image replaced by the next q self
/// images, case 4 the next q environment with their proprioception replaced
/// by the next q self samples'. Case 5 pairs further self images with self
/// proprioception of a different pose.
#[must_use]
pub fn confounding_cases(
    self_pool: &[usize],
    env_pool: &[usize],
    rng: &mut Rng,
    case5: bool,
    poses_differ: impl Fn(usize, usize) -> bool,
) -> Vec<Item> {
    let m = self_pool.len().min(env_pool.len());
    let q = m / 4;
    let mut s = self_pool.to_vec();
    let mut e = env_pool.to_vec();
    shuffle(&mut s, rng);
    shuffle(&mut e, rng);
    let mut items = Vec::with_capacity(4 * q);
    for &sample in &s[..q] {
        items.push(Item {
            image: sample,
            proprio: sample,
            tag: Tag::SelfInView,
            case: 1,
        });
    }
    for &sample in &e[..q] {
        items.push(Item {
            image: sample,
            proprio: sample,
            tag: Tag::Environment,
            case: 2,
        });
    }
    for k in 0..q {
        items.push(Item {
            image: s[q + k],
            proprio: e[q + k],
            tag: Tag::Environment,
            case: 3,
        });
    }
    for k in 0..q {
        items.push(Item {
            image: e[2 * q + k],
            proprio: s[2 * q + k],
            tag: Tag::Environment,
            case: 4,
        });
    }
    if case5 && q > 1 {
        // Self images of the last quarter, each with the proprioception of
        // the next sample of that quarter whose pose really differs.
        let last = &s[3 * q..4 * q];
        for k in 0..q {
            let partner = (1..q)
                .map(|d| last[(k + d) % q])
                .find(|&p| poses_differ(last[k], p));
            if let Some(p) = partner {
                items.push(Item {
                    image: last[k],
                    proprio: p,
                    tag: Tag::Environment,
                    case: 5,
                });
            }
        }
    }
    items
}

/// Fisher–Yates with the project's seeded generator.
pub fn shuffle<T>(v: &mut [T], rng: &mut Rng) {
    for i in (1..v.len()).rev() {
        let j = rng.below(i + 1);
        v.swap(i, j);
    }
}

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
    labels: &'a BTreeMap<u64, crate::label::Label>,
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
            let label = &self.labels[&f.stamp];
            if self
                .min_confidence
                .is_some_and(|min| label.confidence < min)
            {
                continue;
            }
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
                tag: label.tag,
            });
            loaded.proprio.push(f.proprio);
            loaded.positions.push(f.positions);
        }
        Ok(())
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
    // The session is open already: its labels by its id, not a second open.
    let labels = LabelStore::read(&sidecar_path(path), &description.session_id)?.current();
    let entry = SessionEntry {
        path: path.to_owned(),
        session_id: description.session_id.clone(),
        scene: description.scene.clone(),
    };
    let workers = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
    let size = config.size;
    let mut joint_names: Option<Vec<String>> = None;
    let mut order = InOrder {
        session: index,
        path,
        labels: &labels,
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
            if !labels.contains_key(&stamp) {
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
    // Cases per scene (or over all scenes when pairs may cross scenes).
    let mut rng = Rng::new(config.seed, 0xDA7A);
    let scene_of = |sample: usize| entries[loaded.records[sample].session].scene.clone();
    let mut scenes: Vec<String> = entries.iter().map(|e| e.scene.clone()).collect();
    scenes.sort();
    scenes.dedup();
    let pools: Vec<(String, Vec<usize>)> = if config.cross_scene_pairs {
        vec![("all".to_owned(), (0..loaded.records.len()).collect())]
    } else {
        scenes
            .iter()
            .map(|s| {
                (
                    s.clone(),
                    (0..loaded.records.len())
                        .filter(|&i| scene_of(i) == *s)
                        .collect(),
                )
            })
            .collect()
    };
    let positions = &loaded.positions;
    let poses_differ = |a: usize, b: usize| {
        positions[a]
            .iter()
            .zip(&positions[b])
            .any(|(x, y)| (x - y).abs() > 0.2)
    };
    let mut items = Vec::new();
    for (_, pool) in &pools {
        let selfs: Vec<usize> = pool
            .iter()
            .copied()
            .filter(|&i| loaded.records[i].tag == Tag::SelfInView)
            .collect();
        let envs: Vec<usize> = pool
            .iter()
            .copied()
            .filter(|&i| loaded.records[i].tag == Tag::Environment)
            .collect();
        items.extend(confounding_cases(
            &selfs,
            &envs,
            &mut rng,
            config.case5,
            poses_differ,
        ));
    }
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
    let mut statistics: BTreeMap<String, BTreeMap<String, usize>> = BTreeMap::new();
    for (it, scene) in items.iter().zip(&item_scene) {
        *statistics
            .entry(scene.clone())
            .or_default()
            .entry(format!("case{}", it.case))
            .or_insert(0) += 1;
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
        };
        let mut manifest = Manifest {
            format: MANIFEST_FORMAT,
            size: 16,
            seed: 0,
            sessions: vec![SessionEntry {
                path: PathBuf::from("s.mcap"),
                session_id: "s".to_owned(),
                scene: "in_lab".to_owned(),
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
            }],
            statistics: BTreeMap::new(),
            masks: true,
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
                "item 0's case is 200, and cases are 1 to 5",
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
    fn cases_follow_the_rules() {
        let selfs: Vec<usize> = (0..40).collect();
        let envs: Vec<usize> = (100..130).collect();
        let mut rng = Rng::new(3, 0);
        let items = confounding_cases(&selfs, &envs, &mut rng, true, |a, b| a / 2 != b / 2);
        let q = 30 / 4;
        let count = |c: u8| items.iter().filter(|i| i.case == c).count();
        assert_eq!((count(1), count(2), count(3), count(4)), (q, q, q, q));
        assert!(count(5) > 0);
        for it in &items {
            let (img_self, pro_self) = (it.image < 100, it.proprio < 100);
            match it.case {
                1 => assert!(img_self && pro_self && it.tag == Tag::SelfInView),
                2 => assert!(!img_self && !pro_self && it.tag == Tag::Environment),
                3 => assert!(img_self && !pro_self && it.tag == Tag::Environment),
                4 => assert!(!img_self && pro_self && it.tag == Tag::Environment),
                5 => assert!(
                    img_self
                        && pro_self
                        && it.image / 2 != it.proprio / 2
                        && it.tag == Tag::Environment
                ),
                _ => unreachable!(),
            }
        }
        // No sample is used twice within a case.
        for c in 1..=5 {
            let mut seen = HashSet::new();
            for it in items.iter().filter(|i| i.case == c) {
                assert!(seen.insert(it.image), "case {c} reuses image {}", it.image);
            }
        }
        // One seed, one permutation.
        let again = confounding_cases(&selfs, &envs, &mut Rng::new(3, 0), true, |a, b| {
            a / 2 != b / 2
        });
        assert_eq!(items, again);
    }
}
