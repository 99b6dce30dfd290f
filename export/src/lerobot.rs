//! Sessions as a LeRobot dataset, format v3.0.
//!
//! Each session becomes one episode; each of its synchronised samples (the
//! session's sample join, [`SampleJoin`]) one frame, in order, none
//! resampled, dropped or repeated. The directory written:
//!
//! ```text
//! meta/info.json                       format version, fps, features, path templates, totals
//! meta/stats.json                      per-feature min/max/mean/std/count (and quantiles)
//! meta/tasks.parquet                   task (the pandas index) → task_index
//! meta/episodes/chunk-000/file-000.parquet   one row per episode
//! data/chunk-000/file-000.parquet      one row per frame
//! videos/observation.images.<camera>/chunk-000/file-000.mp4   the episodes' frames one after another
//! ```
//!
//! A frame's `timestamp` is `frame_index / fps` (what LeRobot's loader
//! checks and seeks the video by); the image's own stamp is kept beside it
//! as `observation.image_stamp_nanos`. Every session must have the same
//! image size and, within [`RATE_TOLERANCE`], the same sample rate.
//!
//! Writing goes into a temporary directory beside the target, renamed into
//! place when complete; on an error only that directory is removed.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::builder::{Float64Builder, Int64Builder, ListBuilder, StringBuilder};
use arrow_array::{
    ArrayRef, FixedSizeListArray, Float32Array, Float64Array, Int64Array, RecordBatch, StringArray,
};
use arrow_schema::{DataType, Field, Schema};
use parquet::arrow::ArrowWriter;
use selfsense_labeler::Tag;
use selfsense_labeler::dataset::LabelSource;
use selfsense_labeler::store::{LabelStore, sidecar_path};
use selfsense_recorder::ros2msg::JointState;
use selfsense_recorder::ros2msg::sensor_msgs::ImageMessage;
use selfsense_recorder::session::{SampleJoin, SessionClass};
use selfsense_recorder::topics::BAXTER_JOINT_NAMES;
use serde_json::{Value, json};

use crate::error::{Error, Result};
use crate::stats::{ImageStats, Summary};
use crate::video::VideoWriter;

/// The format version written (`codebase_version`).
pub const CODEBASE_VERSION: &str = "v3.0";
/// The robot type written.
pub const ROBOT_TYPE: &str = "baxter";
/// Files per chunk directory (`chunks_size`).
pub const CHUNKS_SIZE: u64 = 1000;
/// The data file size LeRobot starts a new file at, MB.
pub const DATA_FILES_SIZE_IN_MB: u64 = 100;
/// The video file size LeRobot starts a new file at, MB.
pub const VIDEO_FILES_SIZE_IN_MB: u64 = 200;
/// Where the frames' table is, as `info.json` templates it.
pub const DATA_PATH: &str = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";
/// Where a camera's video is, as `info.json` templates it.
pub const VIDEO_PATH: &str = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4";
/// The episodes' table.
pub const EPISODES_FILE: &str = "meta/episodes/chunk-000/file-000.parquet";
/// The frames' table (chunk 0, file 0 of [`DATA_PATH`]).
pub const DATA_FILE: &str = "data/chunk-000/file-000.parquet";
/// How far a session's sample rate may be from the export's fps, as a
/// fraction of it.
pub const RATE_TOLERANCE: f64 = 0.1;
/// The camera key when none is given and the sessions name no camera model.
pub const DEFAULT_CAMERA_KEY: &str = "camera";

/// The feature keys written, beside LeRobot's own (`index`,
/// `episode_index`, `frame_index`, `timestamp`, `task_index`).
pub mod keys {
    /// Joint positions, rad, in [`super::BAXTER_JOINT_NAMES`] order.
    pub const STATE: &str = "observation.state";
    /// Joint velocities, rad/s, same order.
    pub const VELOCITY: &str = "observation.velocity";
    /// Joint efforts, N·m, same order.
    pub const EFFORT: &str = "observation.effort";
    /// The image's header stamp, ns.
    pub const IMAGE_STAMP: &str = "observation.image_stamp_nanos";
    /// 1 when the sample shows the robot's arms (self), 0 environment.
    pub const LABEL_SELF: &str = "label.self";
    /// The label's confidence, 0.5 … 1.
    pub const LABEL_CONFIDENCE: &str = "label.confidence";
    /// The camera's prefix: the key is this followed by the camera's name.
    pub const IMAGES_PREFIX: &str = "observation.images.";
}

/// What to export and how.
#[derive(Debug, Clone, Default)]
pub struct LeRobotConfig {
    /// The frame rate stated; `None`: the first session's sample rate,
    /// rounded. Every session's own rate must be within [`RATE_TOLERANCE`]
    /// of it.
    pub fps: Option<u32>,
    /// Where each frame's label comes from.
    pub labels: LabelSource,
    /// The camera's name in the feature key; `None`: the first session's
    /// camera model (or [`DEFAULT_CAMERA_KEY`]).
    pub camera_key: Option<String>,
}

/// What happened while exporting, for a progress display.
#[derive(Debug, Clone, Copy)]
pub enum Progress<'a> {
    /// A session's samples and labels are being checked.
    Checking {
        /// Its number, from 0.
        index: usize,
        /// The sessions.
        total: usize,
        /// The session.
        path: &'a Path,
    },
    /// A session's frames are being written.
    Writing {
        /// Its number, from 0.
        index: usize,
        /// The sessions.
        total: usize,
        /// The session.
        path: &'a Path,
        /// Its frames.
        frames: u64,
    },
}

/// One exported episode.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    /// The session file.
    pub path: PathBuf,
    /// Its session id.
    pub session_id: String,
    /// Its frames.
    pub frames: u64,
    /// Its task's index.
    pub task_index: u64,
    /// Its samples labelled self.
    pub self_frames: u64,
}

/// What was exported.
#[derive(Debug, Clone, PartialEq)]
pub struct LeRobotReport {
    /// The dataset's directory.
    pub output: PathBuf,
    /// The frame rate stated.
    pub fps: u32,
    /// The video's feature key.
    pub video_key: String,
    /// Frame width, pixels.
    pub width: u32,
    /// Frame height, pixels.
    pub height: u32,
    /// The episodes, one per session, in order.
    pub episodes: Vec<Episode>,
    /// The tasks, by task index.
    pub tasks: Vec<String>,
    /// Features some session lacks and so left out (velocity, effort).
    pub left_out: Vec<&'static str>,
}

impl LeRobotReport {
    /// All frames.
    #[must_use]
    pub fn frames(&self) -> u64 {
        self.episodes.iter().map(|e| e.frames).sum()
    }
}

/// A session's sample stamps and labels, from the check before writing.
struct Checked {
    session_id: String,
    stamps: Vec<u64>,
    labels: Vec<(Tag, f32)>,
    task: String,
    rate_hz: Option<f64>,
    camera_model: String,
    velocity: bool,
    effort: bool,
}

/// The frames' columns, filled session by session.
#[derive(Default)]
struct Columns {
    episode_index: Vec<i64>,
    frame_index: Vec<i64>,
    task_index: Vec<i64>,
    image_stamp: Vec<i64>,
    state: Vec<f32>,
    velocity: Vec<f32>,
    effort: Vec<f32>,
    label_self: Vec<i64>,
    label_confidence: Vec<f32>,
}

/// Exports `sessions` as one LeRobot v3.0 dataset at `output`, which must
/// not exist or be an empty directory; `progress` hears of each session.
///
/// # Errors
/// A session cannot be read, is not fully labelled (with
/// [`LabelSource::Frame`]), differs from the first in rate or image size,
/// or writing fails; nothing is left at `output` then.
pub fn export(
    sessions: &[PathBuf],
    output: &Path,
    config: &LeRobotConfig,
    progress: &mut dyn FnMut(Progress<'_>),
) -> Result<LeRobotReport> {
    if sessions.is_empty() {
        return Err(Error::Config(
            "give at least one session to export".to_owned(),
        ));
    }
    check_target(output)?;
    let total = sessions.len();
    let mut checked = Vec::with_capacity(total);
    for (index, path) in sessions.iter().enumerate() {
        progress(Progress::Checking { index, total, path });
        checked.push(check_session(path, config.labels)?);
    }
    let fps = match config.fps {
        Some(0) => return Err(Error::Config("--fps must be at least 1".to_owned())),
        Some(fps) => fps,
        None => {
            let rate = checked[0].rate_hz.ok_or_else(|| Error::Unexportable {
                problem: "the session has a single sample, so its frame rate is unknown; give it with --fps".to_owned(),
                path: sessions[0].clone(),
            })?;
            (rate.round() as u32).max(1)
        }
    };
    for (c, path) in checked.iter().zip(sessions) {
        if let Some(rate) = c.rate_hz
            && (rate - f64::from(fps)).abs() > RATE_TOLERANCE * f64::from(fps)
        {
            return Err(Error::Unexportable {
                problem: format!(
                    "the session's samples come at {rate:.2} a second, not the export's {fps} (within {:.0} %); frames are not resampled, so export sessions of one rate together (or state the rate with --fps)",
                    RATE_TOLERANCE * 100.0
                ),
                path: path.clone(),
            });
        }
    }
    let camera = match &config.camera_key {
        Some(key) => {
            check_camera_key(key)?;
            key.clone()
        }
        None => camera_key_of(&checked[0].camera_model),
    };
    let video_key = format!("{}{camera}", keys::IMAGES_PREFIX);
    let velocity = checked.iter().all(|c| c.velocity);
    let effort = checked.iter().all(|c| c.effort);

    let parent = match output.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_owned(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&parent)
        .map_err(|e| Error::io("creating the output's parent directory", &parent, e))?;
    let name = output
        .file_name()
        .map_or_else(|| "lerobot".into(), |n| n.to_string_lossy().into_owned());
    // Removed when dropped: on any error below, this directory (ours) goes.
    let staging = tempfile::Builder::new()
        .prefix(&format!(".{name}.partial-"))
        .tempdir_in(&parent)
        .map_err(|e| {
            Error::io(
                "creating a temporary directory beside the output",
                &parent,
                e,
            )
        })?;
    let root = staging.path();

    let mut tasks: Vec<String> = Vec::new();
    let mut task_of = Vec::with_capacity(total);
    for c in &checked {
        let index = tasks.iter().position(|t| *t == c.task).unwrap_or_else(|| {
            tasks.push(c.task.clone());
            tasks.len() - 1
        });
        task_of.push(index as u64);
    }

    let video_dir = root.join("videos").join(&video_key).join("chunk-000");
    mkdir(&video_dir)?;
    let video_path = video_dir.join("file-000.mp4");
    let mut video: Option<VideoWriter> = None;
    let mut size: Option<(u32, u32)> = None;
    let mut image_stats = ImageStats::default();
    let mut columns = Columns::default();
    let mut episodes = Vec::with_capacity(total);
    for (index, (path, c)) in sessions.iter().zip(&checked).enumerate() {
        progress(Progress::Writing {
            index,
            total,
            path,
            frames: c.stamps.len() as u64,
        });
        let task_index = task_of[index];
        let mut join = SampleJoin::with_images(path)?;
        let mut frame = 0usize;
        if let Some(v) = video.as_mut() {
            v.start_episode();
        }
        while let Some(sample) = join.next().transpose()? {
            if c.stamps.get(frame) != Some(&sample.stamp_nanos) {
                return Err(Error::Unexportable {
                    problem: format!(
                        "sample {frame} (stamp {}) is not the one read when the session was checked; was the file changed while exporting? Export it again",
                        sample.stamp_nanos
                    ),
                    path: path.clone(),
                });
            }
            let topic = join.image_topic().unwrap_or_default().to_owned();
            let raw = sample.image.as_ref().ok_or_else(|| Error::Unexportable {
                problem: format!(
                    "sample at {} has no image on {topic}; run `selfsense recover` on it",
                    sample.stamp_nanos
                ),
                path: path.clone(),
            })?;
            let bad_image = |e: &dyn std::fmt::Display| Error::Unexportable {
                problem: format!(
                    "image {} on {} cannot be decoded: {e}",
                    raw.sequence, raw.channel.topic
                ),
                path: path.clone(),
            };
            let image = ImageMessage::from_cdr(&raw.channel.schema_name, &raw.payload)
                .map_err(|e| bad_image(&e))?;
            let rows = image.rows().map_err(|e| bad_image(&e))?;
            let (w, h) = (rows.width(), rows.height());
            match size {
                None => {
                    crate::video::check_size(w, h).map_err(|e| Error::Unexportable {
                        problem: format!("its images on {}: {e}", raw.channel.topic),
                        path: path.clone(),
                    })?;
                    size = Some((w, h));
                    let mut v = VideoWriter::create(&video_path, w, h, fps)?;
                    v.start_episode();
                    video = Some(v);
                }
                Some((w0, h0)) if (w0, h0) != (w, h) => {
                    return Err(Error::Unexportable {
                        problem: format!(
                            "image {} on {} is {w} × {h} pixels, but the export's video is {w0} × {h0} (from the first session); export sessions of one image size together",
                            raw.sequence, raw.channel.topic
                        ),
                        path: path.clone(),
                    });
                }
                Some(_) => {}
            }
            let rgb = rows.to_rgb8();
            image_stats.push(&rgb);
            video
                .as_mut()
                .expect("the video is created with the first frame")
                .push(&rgb)?;

            let joints = &sample.joints;
            columns
                .state
                .extend(ordered(joints, &joints.position, path)?);
            if velocity {
                columns
                    .velocity
                    .extend(ordered(joints, &joints.velocity, path)?);
            }
            if effort {
                columns
                    .effort
                    .extend(ordered(joints, &joints.effort, path)?);
            }
            let (tag, confidence) = c.labels[frame];
            columns.label_self.push(i64::from(tag == Tag::SelfInView));
            columns.label_confidence.push(confidence);
            columns.episode_index.push(index as i64);
            columns.frame_index.push(frame as i64);
            columns.task_index.push(task_index as i64);
            columns
                .image_stamp
                .push(
                    i64::try_from(sample.stamp_nanos).map_err(|_| Error::Unexportable {
                        problem: format!(
                            "sample stamp {} is past the year 2262",
                            sample.stamp_nanos
                        ),
                        path: path.clone(),
                    })?,
                );
            frame += 1;
        }
        if let Some(unmatched) = &join.unmatched().first {
            return Err(Error::Unexportable {
                problem: format!("{unmatched}; run `selfsense recover`"),
                path: path.clone(),
            });
        }
        if frame != c.stamps.len() {
            return Err(Error::Unexportable {
                problem: format!(
                    "{frame} samples were read, not the {} read when the session was checked; was the file changed while exporting? Export it again",
                    c.stamps.len()
                ),
                path: path.clone(),
            });
        }
        episodes.push(Episode {
            path: path.clone(),
            session_id: c.session_id.clone(),
            frames: frame as u64,
            task_index,
            self_frames: c
                .labels
                .iter()
                .filter(|(t, _)| *t == Tag::SelfInView)
                .count() as u64,
        });
    }
    let video = video.ok_or_else(|| Error::Config("the sessions hold no samples".to_owned()))?;
    video.finish()?;
    let (width, height) = size.expect("a video holds at least one frame");

    let mut left_out = Vec::new();
    if !velocity {
        left_out.push(keys::VELOCITY);
    }
    if !effort {
        left_out.push(keys::EFFORT);
    }
    let layout = Layout {
        fps,
        video_key: &video_key,
        width,
        height,
        velocity,
        effort,
    };
    let feature_stats = write_data(root, &layout, &columns)?;
    write_episodes(root, &layout, &episodes, &checked, &tasks, &columns)?;
    write_tasks(root, &tasks)?;
    let mut stats = serde_json::Map::new();
    for (key, summary) in &feature_stats {
        stats.insert((*key).to_owned(), summary.to_json());
    }
    if let Some(image) = image_stats.to_json() {
        stats.insert(video_key.clone(), image);
    }
    write_json(&root.join("meta/stats.json"), &Value::Object(stats))?;
    write_json(
        &root.join("meta/info.json"),
        &info_json(&layout, &episodes, tasks.len()),
    )?;

    // Complete: into place. A target that appeared meanwhile is not replaced.
    let kept = staging.keep();
    if let Err(e) = std::fs::rename(&kept, output) {
        let cleanup = std::fs::remove_dir_all(&kept);
        return Err(Error::io(
            &format!(
                "moving the finished dataset into place{}",
                cleanup.map_or_else(
                    |c| format!(" (and removing {} failed too: {c})", kept.display()),
                    |()| String::new()
                )
            ),
            output,
            e,
        ));
    }
    Ok(LeRobotReport {
        output: output.to_owned(),
        fps,
        video_key,
        width,
        height,
        episodes,
        tasks,
        left_out,
    })
}

/// Refuses a target that exists and is not an empty directory.
fn check_target(output: &Path) -> Result<()> {
    match std::fs::symlink_metadata(output) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(Error::io("looking at the output", output, e)),
        Ok(meta) if meta.is_dir() => {
            let mut entries = std::fs::read_dir(output)
                .map_err(|e| Error::io("looking into the output directory", output, e))?;
            if entries.next().is_some() {
                Err(Error::Config(format!(
                    "refusing to export into {}: it exists and is not empty; give a new directory with -o (nothing was changed)",
                    output.display()
                )))
            } else {
                Ok(())
            }
        }
        Ok(_) => Err(Error::Config(format!(
            "refusing to export to {}: it exists and is not a directory; give a new directory with -o (nothing was changed)",
            output.display()
        ))),
    }
}

fn check_camera_key(key: &str) -> Result<()> {
    let fine = !key.is_empty()
        && key
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'));
    if fine {
        Ok(())
    } else {
        Err(Error::Config(format!(
            "--camera-key {key:?} cannot name a feature: use letters, digits, `_`, `-` and `.` only"
        )))
    }
}

/// A camera model's name as a key: what is not a letter, digit, `_` or
/// `-` becomes `_`.
fn camera_key_of(model: &str) -> String {
    let key: String = model
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if key.is_empty() {
        DEFAULT_CAMERA_KEY.to_owned()
    } else {
        key
    }
}

/// Reads a session's samples (without images) and labels, and checks
/// that every sample is labelled.
fn check_session(path: &Path, labels: LabelSource) -> Result<Checked> {
    let mut join = SampleJoin::open(path)?;
    let description = join.require_description()?.clone();
    let stored = match labels {
        LabelSource::Frame => {
            LabelStore::read(&sidecar_path(path), &description.session_id)?.current()
        }
        LabelSource::Session => BTreeMap::new(),
    };
    let session_tag = match (labels, description.class) {
        (LabelSource::Frame, _) => None,
        (LabelSource::Session, SessionClass::SelfInView) => Some(Tag::SelfInView),
        (LabelSource::Session, SessionClass::Environment) => Some(Tag::Environment),
        (LabelSource::Session, SessionClass::Mixed) => {
            return Err(Error::Unexportable {
                problem: "the session was recorded as mixed, not as self or environment, so it has no class to label its frames with; export with `--labels frame` (each sample's own label, after `selfsense label SESSION --auto`), or leave it out".to_owned(),
                path: path.to_owned(),
            });
        }
    };
    let mut checked = Checked {
        session_id: description.session_id.clone(),
        stamps: Vec::new(),
        labels: Vec::new(),
        task: format!(
            "Baxter moving its arms in scene {} (recorded as {})",
            description.scene, description.class
        ),
        rate_hz: None,
        camera_model: description.camera_model.clone(),
        velocity: true,
        effort: true,
    };
    while let Some(sample) = join.next().transpose()? {
        let stamp = sample.stamp_nanos;
        let label = if let Some(tag) = session_tag {
            (tag, 1.0)
        } else {
            let label = stored.get(&stamp).ok_or_else(|| Error::Unexportable {
                problem: format!(
                    "sample at {stamp} has no label; run `selfsense label {} --auto` (or label it by hand) first, or export with `--labels session` to label every frame by the session's recorded class",
                    path.display()
                ),
                path: sidecar_path(path),
            })?;
            (label.tag, label.confidence)
        };
        let n = sample.joints.name.len();
        checked.velocity &= sample.joints.velocity.len() == n;
        checked.effort &= sample.joints.effort.len() == n;
        checked.stamps.push(stamp);
        checked.labels.push(label);
    }
    if let Some(unmatched) = &join.unmatched().first {
        return Err(Error::Unexportable {
            problem: format!("{unmatched}; run `selfsense recover`"),
            path: path.to_owned(),
        });
    }
    if checked.stamps.is_empty() {
        return Err(Error::Unexportable {
            problem: "the session has no synchronised samples (image with joint state) to export; record one with both the camera and /robot/joint_states".to_owned(),
            path: path.to_owned(),
        });
    }
    if checked.stamps.windows(2).any(|w| w[1] <= w[0]) {
        return Err(Error::Unexportable {
            problem: "its samples' image stamps do not rise strictly, so they cannot be frames in time order; run `selfsense info` on it to see the samples".to_owned(),
            path: path.to_owned(),
        });
    }
    let mut gaps: Vec<u64> = checked.stamps.windows(2).map(|w| w[1] - w[0]).collect();
    if !gaps.is_empty() {
        gaps.sort_unstable();
        let median = selfsense_body::stats::percentile(&gaps, 0.5).unwrap_or(0);
        if median > 0 {
            checked.rate_hz = Some(1e9 / median as f64);
        }
    }
    Ok(checked)
}

/// `values` (one per joint name) in Baxter's joint order, as `f32`.
fn ordered(joints: &JointState, values: &[f64], path: &Path) -> Result<Vec<f32>> {
    BAXTER_JOINT_NAMES
        .iter()
        .map(|name| {
            joints
                .name
                .iter()
                .position(|n| n == name)
                .and_then(|i| values.get(i))
                .map(|&v| v as f32)
                .ok_or_else(|| Error::Unexportable {
                    problem: format!(
                        "the joint state at {} has no value for {name}",
                        joints.header.stamp.as_nanos()
                    ),
                    path: path.to_owned(),
                })
        })
        .collect()
}

/// What the tables and `info.json` describe.
struct Layout<'a> {
    fps: u32,
    video_key: &'a str,
    width: u32,
    height: u32,
    velocity: bool,
    effort: bool,
}

impl Layout<'_> {
    /// The joint-vector features written.
    fn joint_features(&self) -> Vec<&'static str> {
        let mut keys = vec![keys::STATE];
        if self.velocity {
            keys.push(keys::VELOCITY);
        }
        if self.effort {
            keys.push(keys::EFFORT);
        }
        keys
    }
}

fn mkdir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io("creating a directory", dir, e))
}

fn write_json(path: &Path, value: &Value) -> Result<()> {
    if let Some(dir) = path.parent() {
        mkdir(dir)?;
    }
    let mut text = serde_json::to_string_pretty(value).expect("JSON values always serialise");
    text.push('\n');
    std::fs::write(path, text).map_err(|e| Error::io("writing", path, e))
}

fn write_parquet(
    path: &Path,
    columns: Vec<(Field, ArrayRef)>,
    metadata: Option<(&str, String)>,
) -> Result<()> {
    if let Some(dir) = path.parent() {
        mkdir(dir)?;
    }
    let (fields, arrays): (Vec<Field>, Vec<ArrayRef>) = columns.into_iter().unzip();
    let mut schema = Schema::new(fields);
    if let Some((key, value)) = metadata {
        schema = schema.with_metadata(std::iter::once((key.to_owned(), value)).collect());
    }
    let schema = Arc::new(schema);
    let batch =
        RecordBatch::try_new(Arc::clone(&schema), arrays).map_err(|source| Error::Arrow {
            path: path.to_owned(),
            source,
        })?;
    let file = File::create(path).map_err(|e| Error::io("creating", path, e))?;
    let parquet = |source| Error::Parquet {
        path: path.to_owned(),
        source,
    };
    let mut writer = ArrowWriter::try_new(file, schema, None).map_err(parquet)?;
    writer.write(&batch).map_err(parquet)?;
    let file = writer.into_inner().map_err(parquet)?;
    file.sync_all().map_err(|e| Error::io("writing", path, e))
}

fn int64(name: &str, values: Vec<i64>) -> (Field, ArrayRef) {
    (
        Field::new(name, DataType::Int64, false),
        Arc::new(Int64Array::from(values)),
    )
}

fn float32(name: &str, values: Vec<f32>) -> (Field, ArrayRef) {
    (
        Field::new(name, DataType::Float32, false),
        Arc::new(Float32Array::from(values)),
    )
}

fn float64(name: &str, values: Vec<f64>) -> (Field, ArrayRef) {
    (
        Field::new(name, DataType::Float64, false),
        Arc::new(Float64Array::from(values)),
    )
}

/// A column of fixed-length `f32` vectors, `dim` values a row.
fn vectors(name: &str, values: &[f32], dim: usize, path: &Path) -> Result<(Field, ArrayRef)> {
    let item = Arc::new(Field::new("item", DataType::Float32, true));
    let size = i32::try_from(dim).expect("joint vectors are short");
    let array = FixedSizeListArray::try_new(
        Arc::clone(&item),
        size,
        Arc::new(Float32Array::from(values.to_vec())),
        None,
    )
    .map_err(|source| Error::Arrow {
        path: path.to_owned(),
        source,
    })?;
    Ok((
        Field::new(name, DataType::FixedSizeList(item, size), false),
        Arc::new(array),
    ))
}

/// Writes the frames' table; returns the numeric features' statistics.
fn write_data(
    root: &Path,
    layout: &Layout<'_>,
    c: &Columns,
) -> Result<Vec<(&'static str, Summary)>> {
    let path = root.join(DATA_FILE);
    let frames = c.frame_index.len();
    let fps = f64::from(layout.fps);
    let timestamps: Vec<f32> = c
        .frame_index
        .iter()
        .map(|&k| (k as f64 / fps) as f32)
        .collect();
    let dim = BAXTER_JOINT_NAMES.len();
    let mut table = vec![
        int64("index", (0..frames as i64).collect()),
        int64("episode_index", c.episode_index.clone()),
        int64("frame_index", c.frame_index.clone()),
        float32("timestamp", timestamps.clone()),
        int64("task_index", c.task_index.clone()),
        vectors(keys::STATE, &c.state, dim, &path)?,
    ];
    if layout.velocity {
        table.push(vectors(keys::VELOCITY, &c.velocity, dim, &path)?);
    }
    if layout.effort {
        table.push(vectors(keys::EFFORT, &c.effort, dim, &path)?);
    }
    table.push(int64(keys::IMAGE_STAMP, c.image_stamp.clone()));
    table.push(int64(keys::LABEL_SELF, c.label_self.clone()));
    table.push(float32(keys::LABEL_CONFIDENCE, c.label_confidence.clone()));
    write_parquet(&path, table, None)?;
    Ok(summaries(c, layout, &timestamps, 0..frames))
}

/// Every numeric feature's statistics over the frames `range`.
fn summaries(
    c: &Columns,
    layout: &Layout<'_>,
    timestamps: &[f32],
    range: std::ops::Range<usize>,
) -> Vec<(&'static str, Summary)> {
    let dim = BAXTER_JOINT_NAMES.len();
    let scalar_i = |v: &[i64]| {
        v[range.clone()]
            .iter()
            .map(|&x| x as f64)
            .collect::<Vec<_>>()
    };
    let scalar_f = |v: &[f32]| {
        v[range.clone()]
            .iter()
            .map(|&x| f64::from(x))
            .collect::<Vec<_>>()
    };
    let vector = |v: &[f32]| {
        v[range.start * dim..range.end * dim]
            .iter()
            .map(|&x| f64::from(x))
            .collect::<Vec<_>>()
    };
    let index: Vec<f64> = range.clone().map(|i| i as f64).collect();
    let mut out = vec![
        ("index", Summary::of_rows(&index, 1)),
        (
            "episode_index",
            Summary::of_rows(&scalar_i(&c.episode_index), 1),
        ),
        (
            "frame_index",
            Summary::of_rows(&scalar_i(&c.frame_index), 1),
        ),
        ("timestamp", Summary::of_rows(&scalar_f(timestamps), 1)),
        ("task_index", Summary::of_rows(&scalar_i(&c.task_index), 1)),
        (keys::STATE, Summary::of_rows(&vector(&c.state), dim)),
    ];
    if layout.velocity {
        out.push((keys::VELOCITY, Summary::of_rows(&vector(&c.velocity), dim)));
    }
    if layout.effort {
        out.push((keys::EFFORT, Summary::of_rows(&vector(&c.effort), dim)));
    }
    out.push((
        keys::IMAGE_STAMP,
        Summary::of_rows(&scalar_i(&c.image_stamp), 1),
    ));
    out.push((
        keys::LABEL_SELF,
        Summary::of_rows(&scalar_i(&c.label_self), 1),
    ));
    out.push((
        keys::LABEL_CONFIDENCE,
        Summary::of_rows(&scalar_f(&c.label_confidence), 1),
    ));
    out.into_iter()
        .filter_map(|(k, s)| s.map(|s| (k, s)))
        .collect()
}

/// Picks one statistic of a summary.
type Pick = fn(&Summary) -> &[f64];

/// Writes the episodes' table: LeRobot's columns, each numeric feature's
/// statistics over the episode, and the session it came from.
fn write_episodes(
    root: &Path,
    layout: &Layout<'_>,
    episodes: &[Episode],
    checked: &[Checked],
    tasks: &[String],
    c: &Columns,
) -> Result<()> {
    let path = root.join(EPISODES_FILE);
    let fps = f64::from(layout.fps);
    let n = episodes.len();
    let mut from_index = Vec::with_capacity(n);
    let mut to_index = Vec::with_capacity(n);
    let mut from_ts = Vec::with_capacity(n);
    let mut to_ts = Vec::with_capacity(n);
    let mut start = 0u64;
    for e in episodes {
        from_index.push(start as i64);
        to_index.push((start + e.frames) as i64);
        from_ts.push(start as f64 / fps);
        to_ts.push((start + e.frames) as f64 / fps);
        start += e.frames;
    }
    let mut task_lists = ListBuilder::new(StringBuilder::new());
    for e in episodes {
        task_lists
            .values()
            .append_value(&tasks[e.task_index as usize]);
        task_lists.append(true);
    }
    let video = layout.video_key;
    let zeros = || vec![0i64; n];
    let mut table = vec![
        int64("episode_index", (0..n as i64).collect()),
        (
            Field::new(
                "tasks",
                DataType::List(Arc::new(Field::new("item", DataType::Utf8, true))),
                false,
            ),
            Arc::new(task_lists.finish()) as ArrayRef,
        ),
        int64("length", episodes.iter().map(|e| e.frames as i64).collect()),
        int64("data/chunk_index", zeros()),
        int64("data/file_index", zeros()),
        int64("dataset_from_index", from_index.clone()),
        int64("dataset_to_index", to_index.clone()),
        int64(&format!("videos/{video}/chunk_index"), zeros()),
        int64(&format!("videos/{video}/file_index"), zeros()),
        float64(&format!("videos/{video}/from_timestamp"), from_ts),
        float64(&format!("videos/{video}/to_timestamp"), to_ts),
        int64("meta/episodes/chunk_index", zeros()),
        int64("meta/episodes/file_index", zeros()),
    ];
    // Per-episode statistics, as lists.
    let timestamps: Vec<f32> = c
        .frame_index
        .iter()
        .map(|&k| (k as f64 / fps) as f32)
        .collect();
    let per_episode: Vec<Vec<(&'static str, Summary)>> = from_index
        .iter()
        .zip(&to_index)
        .map(|(&a, &b)| summaries(c, layout, &timestamps, a as usize..b as usize))
        .collect();
    if let Some(first) = per_episode.first() {
        for (f, (key, _)) in first.iter().enumerate() {
            let stat_columns: [(&str, Pick); 4] = [
                ("min", |s| &s.min),
                ("max", |s| &s.max),
                ("mean", |s| &s.mean),
                ("std", |s| &s.std),
            ];
            for (stat, pick) in stat_columns {
                let mut list = ListBuilder::new(Float64Builder::new());
                for episode in &per_episode {
                    list.values().append_slice(pick(&episode[f].1));
                    list.append(true);
                }
                table.push((
                    Field::new(
                        format!("stats/{key}/{stat}"),
                        DataType::List(Arc::new(Field::new("item", DataType::Float64, true))),
                        false,
                    ),
                    Arc::new(list.finish()),
                ));
            }
            let mut counts = ListBuilder::new(Int64Builder::new());
            for episode in &per_episode {
                counts.values().append_value(episode[f].1.count as i64);
                counts.append(true);
            }
            table.push((
                Field::new(
                    format!("stats/{key}/count"),
                    DataType::List(Arc::new(Field::new("item", DataType::Int64, true))),
                    false,
                ),
                Arc::new(counts.finish()),
            ));
        }
    }
    let strings = |name: &str, values: Vec<String>| {
        (
            Field::new(name, DataType::Utf8, false),
            Arc::new(StringArray::from(values)) as ArrayRef,
        )
    };
    table.push(strings(
        "selfsense/session_id",
        checked.iter().map(|c| c.session_id.clone()).collect(),
    ));
    table.push(strings(
        "selfsense/session_file",
        episodes
            .iter()
            .map(|e| {
                e.path
                    .file_name()
                    .unwrap_or_default()
                    .to_string_lossy()
                    .into_owned()
            })
            .collect(),
    ));
    write_parquet(&path, table, None)
}

/// Writes the tasks' table as pandas writes a frame indexed by `task`:
/// the column `task_index`, then the index column, and the `pandas`
/// schema metadata that makes `pd.read_parquet` index it by `task`.
fn write_tasks(root: &Path, tasks: &[String]) -> Result<()> {
    let path = root.join("meta/tasks.parquet");
    let pandas = json!({
        "index_columns": ["task"],
        "column_indexes": [{
            "name": null, "field_name": null, "pandas_type": "unicode",
            "numpy_type": "object", "metadata": {"encoding": "UTF-8"}
        }],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
             "numpy_type": "int64", "metadata": null},
            {"name": "task", "field_name": "task", "pandas_type": "unicode",
             "numpy_type": "object", "metadata": null}
        ],
        "creator": {"library": "selfsense", "version": env!("CARGO_PKG_VERSION")},
        "pandas_version": "2.2.3"
    });
    let table = vec![
        int64("task_index", (0..tasks.len() as i64).collect()),
        (
            Field::new("task", DataType::Utf8, false),
            Arc::new(StringArray::from(tasks.to_vec())) as ArrayRef,
        ),
    ];
    write_parquet(&path, table, Some(("pandas", pandas.to_string())))
}

fn scalar_feature(dtype: &str) -> Value {
    json!({"dtype": dtype, "shape": [1], "names": null})
}

/// `meta/info.json`.
fn info_json(layout: &Layout<'_>, episodes: &[Episode], tasks: usize) -> Value {
    let joints: Vec<&str> = BAXTER_JOINT_NAMES.to_vec();
    let mut features = serde_json::Map::new();
    for key in ["index", "episode_index", "frame_index", "task_index"] {
        features.insert(key.to_owned(), scalar_feature("int64"));
    }
    features.insert("timestamp".to_owned(), scalar_feature("float32"));
    for key in layout.joint_features() {
        features.insert(
            key.to_owned(),
            json!({"dtype": "float32", "shape": [joints.len()], "names": joints}),
        );
    }
    features.insert(keys::IMAGE_STAMP.to_owned(), scalar_feature("int64"));
    features.insert(keys::LABEL_SELF.to_owned(), scalar_feature("int64"));
    features.insert(keys::LABEL_CONFIDENCE.to_owned(), scalar_feature("float32"));
    features.insert(
        layout.video_key.to_owned(),
        json!({
            "dtype": "video",
            "shape": [layout.height, layout.width, 3],
            "names": ["height", "width", "channels"],
            "info": {
                "video.height": layout.height,
                "video.width": layout.width,
                "video.codec": "h264",
                "video.pix_fmt": "yuv420p",
                "video.is_depth_map": false,
                "video.fps": layout.fps,
                "video.channels": 3,
                "has_audio": false
            }
        }),
    );
    let frames: u64 = episodes.iter().map(|e| e.frames).sum();
    json!({
        "codebase_version": CODEBASE_VERSION,
        "robot_type": ROBOT_TYPE,
        "total_episodes": episodes.len(),
        "total_frames": frames,
        "total_tasks": tasks,
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": DATA_FILES_SIZE_IN_MB,
        "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB,
        "fps": layout.fps,
        "splits": {"train": format!("0:{}", episodes.len())},
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH,
        "features": Value::Object(features),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_new_or_empty_targets_are_taken() {
        let dir = tempfile::tempdir().unwrap();
        assert!(check_target(&dir.path().join("new")).is_ok());
        let empty = dir.path().join("empty");
        std::fs::create_dir(&empty).unwrap();
        assert!(check_target(&empty).is_ok());
        std::fs::write(empty.join("x"), "keep me").unwrap();
        let message = check_target(&empty).unwrap_err().to_string();
        assert!(
            message.contains("not empty") && message.contains("empty"),
            "{message}"
        );
        let file = dir.path().join("file");
        std::fs::write(&file, "keep me").unwrap();
        assert!(
            check_target(&file)
                .unwrap_err()
                .to_string()
                .contains("not a directory")
        );
        assert_eq!(std::fs::read_to_string(empty.join("x")).unwrap(), "keep me");
    }

    #[test]
    fn camera_keys_are_feature_names() {
        assert_eq!(camera_key_of("zed"), "zed");
        assert_eq!(camera_key_of("ZED 2/i"), "ZED_2_i");
        assert_eq!(camera_key_of(""), DEFAULT_CAMERA_KEY);
        assert!(check_camera_key("left.rgb_1").is_ok());
        for bad in ["", "a/b", "a b"] {
            assert!(check_camera_key(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn joints_come_in_baxters_order() {
        let mut names: Vec<String> = BAXTER_JOINT_NAMES.iter().map(|s| (*s).to_owned()).collect();
        names.reverse();
        names.push("extra".to_owned());
        let values: Vec<f64> = (0..names.len()).map(|i| i as f64).collect();
        let joints = JointState {
            header: selfsense_recorder::ros2msg::Header::new(5, ""),
            name: names,
            position: values.clone(),
            velocity: vec![],
            effort: vec![],
        };
        let path = Path::new("s.mcap");
        let ordered = ordered(&joints, &joints.position, path).unwrap();
        let expected: Vec<f32> = (0..17).rev().map(|i| i as f32).collect();
        assert_eq!(ordered, expected);
        let message = super::ordered(&joints, &joints.velocity, path)
            .unwrap_err()
            .to_string();
        assert!(
            message.contains("no value for") && message.contains("s.mcap"),
            "{message}"
        );
    }

    #[test]
    fn info_json_describes_the_layout() {
        let layout = Layout {
            fps: 15,
            video_key: "observation.images.zed",
            width: 160,
            height: 90,
            velocity: true,
            effort: false,
        };
        let episodes = vec![Episode {
            path: "a.mcap".into(),
            session_id: "s".into(),
            frames: 30,
            task_index: 0,
            self_frames: 3,
        }];
        let info = info_json(&layout, &episodes, 1);
        assert_eq!(info["codebase_version"], "v3.0");
        assert_eq!(info["total_frames"], 30);
        assert_eq!(info["splits"]["train"], "0:1");
        assert_eq!(info["features"]["observation.state"]["shape"], json!([17]));
        assert_eq!(
            info["features"]["observation.state"]["names"][0],
            BAXTER_JOINT_NAMES[0]
        );
        assert!(info["features"].get("observation.effort").is_none());
        assert_eq!(
            info["features"]["observation.images.zed"]["shape"],
            json!([90, 160, 3])
        );
        assert_eq!(
            info["features"]["observation.images.zed"]["info"]["video.fps"],
            15
        );
    }
}
