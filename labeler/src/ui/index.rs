//! What the review window knows of a session before it shows a frame: every
//! synchronised sample with its stamp, where its image is, the joint state
//! it was paired with and the simulator's ground truth — the session's
//! sample join ([`SampleJoin`]), from the file's sample table or one
//! streaming pass that decodes the small messages and skips image payloads.

use std::path::{Path, PathBuf};

use selfsense_recorder::ros2msg::CameraInfo;
use selfsense_recorder::session::{JoinedSample, SampleJoin, SessionDescription};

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
    /// The samples of `session` (its sample join): from the sample table
    /// the recorder stores in the file's summary when there is one (a few
    /// reads, whatever the file's size), else by reading the file once.
    pub fn build(session: &Path) -> Result<Self> {
        Self::from_join(session, SampleJoin::open(session)?)
    }

    /// Reads `session` once, decoding the small messages (what
    /// [`Self::build`] does for files without a sample table).
    pub fn scan(session: &Path) -> Result<Self> {
        Self::from_join(session, SampleJoin::stream(session)?)
    }

    fn from_join(session: &Path, mut join: SampleJoin) -> Result<Self> {
        let description = join.require_description()?.clone();
        let mut index = Self {
            path: session.to_owned(),
            description,
            image_topic: String::new(),
            joint_names: Vec::new(),
            samples: Vec::new(),
            position: Vec::new(),
            velocity: Vec::new(),
            effort: Vec::new(),
            camera_info: None,
        };
        for sample in join.by_ref() {
            index.push(&sample?);
        }
        if index.samples.is_empty() {
            let missing = join.unmatched().samples;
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
        join.image_topic()
            .unwrap_or_default()
            .clone_into(&mut index.image_topic);
        index.camera_info = join.camera_info()?;
        Ok(index)
    }

    /// Adds one joined sample, its joint values in the first sample's
    /// joint order (0 where a joint or quantity is not recorded).
    fn push(&mut self, sample: &JoinedSample) {
        let state = &sample.joints;
        if self.samples.is_empty() {
            self.joint_names.clone_from(&state.name);
        }
        let width = self.joint_names.len();
        let at = self.position.len();
        for series in [&mut self.position, &mut self.velocity, &mut self.effort] {
            series.resize(at + width, 0.0);
        }
        for (column, name) in self.joint_names.iter().enumerate() {
            // The same order as the first sample's (always, from the table).
            let k = if state.name.get(column) == Some(name) {
                Some(column)
            } else {
                state.index_of(name)
            };
            let Some(k) = k else { continue };
            let value = |v: &[f64]| v.get(k).copied().unwrap_or(0.0) as f32;
            self.position[at + column] = value(&state.position);
            self.velocity[at + column] = value(&state.velocity);
            self.effort[at + column] = value(&state.effort);
        }
        self.samples.push(Sample {
            stamp_nanos: sample.stamp_nanos,
            image_log_time: sample.image_log_time,
            skew_nanos: sample.skew_nanos,
            truth: sample.truth,
        });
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
