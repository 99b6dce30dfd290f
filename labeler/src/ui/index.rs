//! What the review window knows of a session before it shows a frame: every
//! synchronised sample with its stamp, where its image is, the joint state
//! it was paired with and the simulator's ground truth. Built by one
//! streaming pass that decodes the small messages and skips image payloads.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use selfsense_recorder::ros2msg::{
    CameraInfo, CompressedImage, GroundTruth, Image, JointState, RosMessage, SyncedSample,
};
use selfsense_recorder::session::samples::SampleTable;
use selfsense_recorder::session::{SessionDescription, SessionReader};

use crate::error::{Error, Result};

/// One synchronised sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Header stamp of its image: the key of its label.
    pub stamp_nanos: u64,
    /// When its image was received (the image's MCAP log time).
    pub image_log_time: u64,
    /// Image-to-joint-state skew, nanoseconds.
    pub skew_nanos: i64,
    /// The simulator's ground truth (`true`: self), when recorded.
    pub truth: Option<bool>,
}

/// The samples of one session, in recording order.
#[derive(Debug, Clone)]
pub struct SampleIndex {
    /// The session file.
    pub path: PathBuf,
    /// Its description.
    pub description: SessionDescription,
    /// The image topic the samples were paired on.
    pub image_topic: String,
    /// Joint names, in the order of the rows below.
    pub joint_names: Vec<String>,
    /// The samples.
    pub samples: Vec<Sample>,
    /// Joint positions of each sample's joint state, `samples × joints`, rad.
    pub position: Vec<f32>,
    /// Joint velocities, rad/s (0 where not recorded).
    pub velocity: Vec<f32>,
    /// Joint efforts, N m (0 where not recorded).
    pub effort: Vec<f32>,
    /// The image topic's camera model, when recorded.
    pub camera_info: Option<CameraInfo>,
}

impl SampleIndex {
    /// The samples of `session`: from the sample table the recorder stores
    /// in the file's summary when there is one (a few reads, whatever the
    /// file's size), else by reading the file once.
    pub fn build(session: &Path) -> Result<Self> {
        match selfsense_recorder::session::samples::read_sample_table(session)? {
            Some(table) if !table.rows.is_empty() => Self::from_table(session, table),
            _ => Self::scan(session),
        }
    }

    fn from_table(session: &Path, table: SampleTable) -> Result<Self> {
        let description = SessionReader::open(session)?.require_description()?.clone();
        let n = table.rows.len();
        let width = table.joint_names.len();
        let mut index = Self {
            path: session.to_owned(),
            description,
            image_topic: table.image_topic,
            samples: Vec::with_capacity(n),
            position: Vec::with_capacity(n * width),
            velocity: Vec::with_capacity(n * width),
            effort: Vec::with_capacity(n * width),
            camera_info: table.camera_info,
            joint_names: table.joint_names,
        };
        for row in table.rows {
            let (position, rest) = row.values.split_at(width);
            let (velocity, effort) = rest.split_at(width);
            index.position.extend_from_slice(position);
            index.velocity.extend_from_slice(velocity);
            index.effort.extend_from_slice(effort);
            index.samples.push(Sample {
                stamp_nanos: row.stamp_nanos,
                image_log_time: row.image_log_time,
                skew_nanos: row.skew_nanos,
                truth: row.truth,
            });
        }
        Ok(index)
    }

    /// Reads `session` once, decoding the small messages (what
    /// [`Self::build`] does for files without a sample table).
    pub fn scan(session: &Path) -> Result<Self> {
        let reader = SessionReader::open(session)?;
        let description = reader.require_description()?.clone();
        let mut reader = reader.skipping(&[Image::TYPE_NAME, CompressedImage::TYPE_NAME]);
        let mut joints: HashMap<(String, u32), JointState> = HashMap::new();
        let mut infos: HashMap<String, CameraInfo> = HashMap::new();
        let mut truth: HashMap<(String, u32), bool> = HashMap::new();
        let mut paired: Vec<(SyncedSample, JointState)> = Vec::new();
        let mut missing = 0usize;
        for message in reader.by_ref() {
            let message = message?;
            if message.is::<JointState>() {
                joints.insert(
                    (message.channel.topic.clone(), message.sequence),
                    message.decode()?,
                );
            } else if message.is::<SyncedSample>() {
                let sample: SyncedSample = message.decode()?;
                // The writer puts a sample after the joint state it names.
                match joints.get(&(sample.joint_topic.clone(), sample.joint_sequence)) {
                    Some(j) => paired.push((sample.clone(), j.clone())),
                    None => missing += 1,
                }
                // Joint states far older than the newest pairing are never used.
                if joints.len() > 2048 {
                    let keep_from = sample.joint_sequence.saturating_sub(1024);
                    joints.retain(|(_, seq), _| *seq >= keep_from);
                }
            } else if message.is::<GroundTruth>() {
                let t: GroundTruth = message.decode()?;
                truth.insert((t.image_topic.clone(), t.image_sequence), t.is_self);
            } else if message.is::<CameraInfo>() && !infos.contains_key(&message.channel.topic) {
                infos.insert(message.channel.topic.clone(), message.decode()?);
            }
        }
        if paired.is_empty() {
            return Err(Error::Unlabellable {
                problem: if missing > 0 {
                    format!(
                        "none of its {missing} synchronised samples has its joint state in the file; run `selfsense recover` on it"
                    )
                } else {
                    "the session has no synchronised samples (/selfsense/samples); record it with `selfsense record`, which pairs images with joint states".to_owned()
                },
                path: session.to_owned(),
            });
        }
        let image_topic = paired[0].0.image_topic.clone();
        let joint_names = paired[0].1.name.clone();
        let n = paired.len();
        let width = joint_names.len();
        let mut index = Self {
            path: session.to_owned(),
            description,
            camera_info: infos.remove(&crate::auto::camera_info_topic(&image_topic)),
            image_topic,
            samples: Vec::with_capacity(n),
            position: vec![0.0; n * width],
            velocity: vec![0.0; n * width],
            effort: vec![0.0; n * width],
            joint_names,
        };
        for (i, (sample, state)) in paired.iter().enumerate() {
            for (column, name) in index.joint_names.iter().enumerate() {
                let Some(k) = state.index_of(name) else {
                    continue;
                };
                let at = i * width + column;
                index.position[at] = state.position.get(k).copied().unwrap_or(0.0) as f32;
                index.velocity[at] = state.velocity.get(k).copied().unwrap_or(0.0) as f32;
                index.effort[at] = state.effort.get(k).copied().unwrap_or(0.0) as f32;
            }
            index.samples.push(Sample {
                stamp_nanos: sample.header.stamp.as_nanos(),
                image_log_time: sample.image_log_time,
                skew_nanos: sample.skew_nanos,
                truth: truth
                    .get(&(sample.image_topic.clone(), sample.image_sequence))
                    .copied(),
            });
        }
        Ok(index)
    }

    /// Number of samples.
    #[must_use]
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Whether there are none (never, for a built index).
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// Seconds from the first sample to sample `i`.
    #[must_use]
    pub fn time_s(&self, i: usize) -> f64 {
        let first = self.samples.first().map_or(0, |s| s.stamp_nanos);
        self.samples
            .get(i)
            .map_or(0.0, |s| s.stamp_nanos.saturating_sub(first) as f64 * 1e-9)
    }

    /// The sample whose image has this stamp.
    #[must_use]
    pub fn find(&self, stamp_nanos: u64) -> Option<usize> {
        self.samples
            .iter()
            .position(|s| s.stamp_nanos == stamp_nanos)
    }

    /// Joint positions of sample `i`, by name.
    pub fn positions(&self, i: usize) -> impl Iterator<Item = (&str, f64)> {
        let width = self.joint_names.len();
        self.joint_names
            .iter()
            .zip(&self.position[i * width..(i + 1) * width])
            .map(|(name, p)| (name.as_str(), f64::from(*p)))
    }

    /// The session's samples per second, from its first and last stamps.
    #[must_use]
    pub fn rate_hz(&self) -> f64 {
        let span = self.time_s(self.len().saturating_sub(1));
        if span > 0.0 {
            (self.len() - 1) as f64 / span
        } else {
            30.0
        }
    }
}
