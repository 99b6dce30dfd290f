//! The sample join: every synchronised sample of a file with what it
//! names — the joint state it was paired with, its image (when asked for),
//! the simulator's ground truth for that image and the image topic's
//! camera model — the one place that joins them, for the writer's sample
//! table, the automatic labeller, the review window, the dataset builder
//! and the live sources.
//!
//! The rule is [`SampleJoin`]'s.
//!
//! A *full* joint state names all of Baxter's 17 joints
//! ([`is_full_joint_state`]): what the recorder pairs images with.

use std::collections::{HashMap, VecDeque};
use std::fs::File;
use std::io::{BufReader, Read};
use std::path::Path;
use std::sync::Arc;

use crate::error::{Error, Result};
use crate::ros2msg::{
    CameraInfo, CompressedImage, GroundTruth, Header, Image, JointState, RosMessage, SyncedSample,
};
use crate::session::samples::{SampleTable, read_sample_table};
use crate::session::{RawMessage, SessionDescription, SessionReader};
use crate::topics;

/// How long (log time) a message waits for the sample that names it.
pub const JOIN_WINDOW_NANOS: u64 = 5_000_000_000;

/// Whether a joint state with these joint names is *full*: it names every
/// one of Baxter's 17 joints ([`topics::BAXTER_JOINT_NAMES`]), in any
/// order, beside any others. The recorder pairs only full joint states
/// with images (Baxter interleaves short gripper messages on the same
/// topic), the live sources likewise, and the proprioception needs all 17.
#[must_use]
pub fn is_full_joint_state(names: &[String]) -> bool {
    topics::BAXTER_JOINT_NAMES
        .iter()
        .all(|name| names.iter().any(|n| n == name))
}

/// One synchronised sample with what it names.
#[derive(Debug, Clone)]
pub struct JoinedSample {
    /// Header stamp of its image: the key of its label.
    pub stamp_nanos: u64,
    /// When its image was received (the image's MCAP log time).
    pub image_log_time: u64,
    /// Joint-state stamp minus image stamp, nanoseconds.
    pub skew_nanos: i64,
    /// The joint state it was paired with. From the sample table: the
    /// table's joint names, values widened from `f32` (0 where not
    /// recorded), stamped image stamp + skew, no frame id.
    pub joints: JointState,
    /// The simulator's ground truth (`true`: self), when recorded.
    pub truth: Option<bool>,
    /// The simulator's visible share of the robot (its parts' fractions
    /// summed), from a streaming pass only: the sample table keeps the
    /// verdict alone.
    pub visible_fraction: Option<f64>,
    /// The image topic's camera model at the sample, when one was recorded.
    pub camera: Option<Arc<CameraInfo>>,
    /// Its image, not yet decoded ([`SampleJoin::with_images`] only).
    pub image: Option<RawMessage>,
}

impl JoinedSample {
    /// Header stamp of its joint state.
    #[must_use]
    pub fn joint_stamp_nanos(&self) -> u64 {
        self.joints.header.stamp.as_nanos()
    }
}

/// What a sample named that the join did not find.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Piece {
    /// Its joint state.
    JointState,
    /// Its image.
    Image,
}

/// The first sample left out, and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UnmatchedSample {
    /// The sample's image stamp.
    pub stamp_nanos: u64,
    /// What was not found.
    pub piece: Piece,
    /// Its topic.
    pub topic: String,
    /// Its MCAP sequence number.
    pub sequence: u32,
}

impl std::fmt::Display for UnmatchedSample {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let what = match self.piece {
            Piece::JointState => "joint state",
            Piece::Image => "image",
        };
        write!(
            f,
            "sample at {} names {what} {} on {}, which is not in the file",
            self.stamp_nanos, self.sequence, self.topic
        )
    }
}

/// Samples left out because something they name was not found.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Unmatched {
    /// How many.
    pub samples: u64,
    /// The first of them.
    pub first: Option<UnmatchedSample>,
}

/// Messages waiting for their sample, by (topic, sequence), dropped in
/// log-time order once the window has passed them.
struct Pending<T> {
    map: HashMap<(String, u32), (u64, T)>,
    order: VecDeque<(u64, (String, u32))>,
}

impl<T> Default for Pending<T> {
    fn default() -> Self {
        Self {
            map: HashMap::new(),
            order: VecDeque::new(),
        }
    }
}

impl<T> Pending<T> {
    fn insert(&mut self, topic: &str, sequence: u32, log_time: u64, value: T) {
        let key = (topic.to_owned(), sequence);
        self.order.push_back((log_time, key.clone()));
        self.map.insert(key, (log_time, value));
    }

    fn get(&self, topic: &str, sequence: u32) -> Option<&T> {
        // A borrowed key would need a second map type; topics are short.
        self.map.get(&(topic.to_owned(), sequence)).map(|(_, v)| v)
    }

    fn remove(&mut self, topic: &str, sequence: u32) -> Option<T> {
        self.map
            .remove(&(topic.to_owned(), sequence))
            .map(|(_, v)| v)
    }

    /// Drops what was logged before `horizon`.
    fn expire(&mut self, horizon: u64) {
        while let Some((log_time, _)) = self.order.front() {
            if *log_time >= horizon {
                break;
            }
            let Some((log_time, key)) = self.order.pop_front() else {
                break;
            };
            // Only the entry this note is about (a key written again since stays).
            if self.map.get(&key).is_some_and(|(t, _)| *t == log_time) {
                self.map.remove(&key);
            }
        }
    }

    #[cfg(test)]
    fn len(&self) -> usize {
        self.map.len()
    }
}

/// One camera-info topic's models.
#[derive(Default)]
struct Cameras {
    /// The first payload read.
    first: Vec<u8>,
    /// The latest payload, and its decoded model once a sample asked.
    latest: Vec<u8>,
    decoded: Option<Arc<CameraInfo>>,
}

/// The join itself, fed one message at a time in file order: what the
/// streaming reader and the writer's sample table both run.
#[derive(Default)]
pub(crate) struct Joiner {
    /// Whether images are kept for their samples.
    keep_images: bool,
    image_topic: Option<String>,
    joints: Pending<Vec<u8>>,
    images: Pending<RawMessage>,
    truth: Pending<(bool, f64)>,
    cameras: HashMap<String, Cameras>,
    /// The newest log time read, of the messages other than images.
    newest_log_time: u64,
    /// The newest log time of the images read.
    newest_image_log_time: u64,
    unmatched: Unmatched,
    /// The last sample joined, with its image's sequence: handed out (its
    /// ground truth attached) once the next sample is read, or at the end.
    held: Option<(JoinedSample, u32)>,
}

/// One message as the join sees it.
pub(crate) struct Message<'a> {
    pub(crate) schema_name: &'a str,
    pub(crate) topic: &'a str,
    pub(crate) sequence: u32,
    pub(crate) log_time_nanos: u64,
    pub(crate) payload: &'a [u8],
}

impl<'a> Message<'a> {
    fn of(raw: &'a RawMessage) -> Self {
        Self {
            schema_name: &raw.channel.schema_name,
            topic: &raw.channel.topic,
            sequence: raw.sequence,
            log_time_nanos: raw.log_time_nanos,
            payload: &raw.payload,
        }
    }

    fn decode<M: RosMessage>(&self) -> Result<M> {
        M::from_cdr(self.payload).map_err(|source| Error::Cdr {
            topic: self.topic.to_owned(),
            sequence: self.sequence,
            source,
        })
    }
}

impl Joiner {
    pub(crate) fn new(keep_images: bool) -> Self {
        Self {
            keep_images,
            ..Self::default()
        }
    }

    /// The image topic of the samples, once the first is read.
    pub(crate) fn image_topic(&self) -> Option<&str> {
        self.image_topic.as_deref()
    }

    /// The first camera-info payload on `topic`.
    pub(crate) fn first_camera_payload(&self, topic: &str) -> Option<&[u8]> {
        self.cameras.get(topic).map(|c| c.first.as_slice())
    }

    /// Takes one message. A sample is joined and held; the one held before
    /// it comes back, its ground truth attached (`Ok(None)` for any other
    /// message, or when nothing was held). A payload that does not decode
    /// is an error, and the message is passed over.
    pub(crate) fn push(&mut self, m: &Message<'_>) -> Result<Option<JoinedSample>> {
        self.newest_log_time = self.newest_log_time.max(m.log_time_nanos);
        let horizon = self.newest_log_time.saturating_sub(JOIN_WINDOW_NANOS);
        self.joints.expire(horizon);
        self.truth.expire(horizon);
        let name = m.schema_name;
        if name == JointState::TYPE_NAME {
            self.joints
                .insert(m.topic, m.sequence, m.log_time_nanos, m.payload.to_vec());
        } else if name == CameraInfo::TYPE_NAME {
            let cameras = self.cameras.entry(m.topic.to_owned()).or_default();
            if cameras.first.is_empty() {
                cameras.first = m.payload.to_vec();
            }
            if cameras.latest != m.payload {
                cameras.latest = m.payload.to_vec();
                cameras.decoded = None;
            }
        } else if name == GroundTruth::TYPE_NAME {
            let t: GroundTruth = m.decode()?;
            let fraction = t.visible_fraction.iter().sum();
            self.truth.insert(
                &t.image_topic,
                t.image_sequence,
                m.log_time_nanos,
                (t.is_self, fraction),
            );
        } else if name == SyncedSample::TYPE_NAME {
            let sample: SyncedSample = m.decode()?;
            let image_topic = self
                .image_topic
                .get_or_insert_with(|| sample.image_topic.clone());
            if sample.image_topic != *image_topic {
                return Ok(None);
            }
            let joined = self.join(&sample)?;
            let out = self.release();
            self.held = joined.map(|j| (j, sample.image_sequence));
            return Ok(out);
        }
        Ok(None)
    }

    /// The sample still held, at the end of the file.
    pub(crate) fn finish(&mut self) -> Option<JoinedSample> {
        self.release()
    }

    /// The held sample with its ground truth.
    fn release(&mut self) -> Option<JoinedSample> {
        let (mut sample, image_sequence) = self.held.take()?;
        let topic = self.image_topic.as_deref().unwrap_or_default();
        if let Some(&(is_self, fraction)) = self.truth.get(topic, image_sequence) {
            sample.truth = Some(is_self);
            sample.visible_fraction = Some(fraction);
        }
        Some(sample)
    }

    /// Keeps an image for its sample (only when images are kept).
    pub(crate) fn push_image(&mut self, image: RawMessage) {
        if self.keep_images {
            self.newest_image_log_time = self.newest_image_log_time.max(image.log_time_nanos);
            self.images
                .expire(self.newest_image_log_time.saturating_sub(JOIN_WINDOW_NANOS));
            let (topic, sequence, log) = (
                Arc::clone(&image.channel),
                image.sequence,
                image.log_time_nanos,
            );
            self.images.insert(&topic.topic, sequence, log, image);
        }
    }

    /// `sample` with what it names, its ground truth still to come.
    fn join(&mut self, sample: &SyncedSample) -> Result<Option<JoinedSample>> {
        let stamp_nanos = sample.header.stamp.as_nanos();
        let Some(payload) = self.joints.get(&sample.joint_topic, sample.joint_sequence) else {
            self.unmatched(
                stamp_nanos,
                Piece::JointState,
                &sample.joint_topic,
                sample.joint_sequence,
            );
            return Ok(None);
        };
        let joints = JointState::from_cdr(payload).map_err(|source| Error::Cdr {
            topic: sample.joint_topic.clone(),
            sequence: sample.joint_sequence,
            source,
        })?;
        let image = if self.keep_images {
            let Some(image) = self
                .images
                .remove(&sample.image_topic, sample.image_sequence)
            else {
                self.unmatched(
                    stamp_nanos,
                    Piece::Image,
                    &sample.image_topic,
                    sample.image_sequence,
                );
                return Ok(None);
            };
            Some(image)
        } else {
            None
        };
        Ok(Some(JoinedSample {
            stamp_nanos,
            image_log_time: sample.image_log_time,
            skew_nanos: sample.skew_nanos,
            joints,
            truth: None,
            visible_fraction: None,
            camera: self.camera(&topics::camera_info_topic(&sample.image_topic))?,
            image,
        }))
    }

    /// The latest camera model on `topic`, decoded once per change.
    fn camera(&mut self, topic: &str) -> Result<Option<Arc<CameraInfo>>> {
        let Some(cameras) = self.cameras.get_mut(topic) else {
            return Ok(None);
        };
        if cameras.decoded.is_none() {
            let info = CameraInfo::from_cdr(&cameras.latest).map_err(|source| Error::Cdr {
                topic: topic.to_owned(),
                sequence: 0,
                source,
            })?;
            cameras.decoded = Some(Arc::new(info));
        }
        Ok(cameras.decoded.clone())
    }

    fn unmatched(&mut self, stamp_nanos: u64, piece: Piece, topic: &str, sequence: u32) {
        self.unmatched.samples += 1;
        self.unmatched.first.get_or_insert_with(|| UnmatchedSample {
            stamp_nanos,
            piece,
            topic: topic.to_owned(),
            sequence,
        });
    }

    /// Messages waiting for their sample (for tests of the bound).
    #[cfg(test)]
    fn waiting(&self) -> usize {
        self.joints.len() + self.images.len() + self.truth.len()
    }
}

/// The sample table's rows, handed out as joined samples.
struct TableRows {
    rows: std::vec::IntoIter<super::samples::SampleRow>,
    joint_names: Vec<String>,
    camera: Option<Arc<CameraInfo>>,
    image_topic: String,
}

impl TableRows {
    fn new(table: SampleTable) -> Self {
        Self {
            rows: table.rows.into_iter(),
            joint_names: table.joint_names,
            camera: table.camera_info.map(Arc::new),
            image_topic: table.image_topic,
        }
    }

    fn joined(&self, row: &super::samples::SampleRow) -> JoinedSample {
        let n = self.joint_names.len();
        let series = |q: usize| -> Vec<f64> {
            row.values[q * n..(q + 1) * n]
                .iter()
                .map(|v| f64::from(*v))
                .collect()
        };
        let joint_stamp = row.stamp_nanos.saturating_add_signed(row.skew_nanos);
        JoinedSample {
            stamp_nanos: row.stamp_nanos,
            image_log_time: row.image_log_time,
            skew_nanos: row.skew_nanos,
            joints: JointState {
                header: Header::new(joint_stamp, ""),
                name: self.joint_names.clone(),
                position: series(0),
                velocity: series(1),
                effort: series(2),
            },
            truth: row.truth,
            visible_fraction: None,
            camera: self.camera.clone(),
            image: None,
        }
    }
}

/// A streaming pass: the reader and the join it feeds.
struct Streaming<R: Read> {
    reader: SessionReader<R>,
    joiner: Joiner,
}

enum Source<R: Read> {
    Table(TableRows),
    Stream(Box<Streaming<R>>),
}

/// The synchronised samples of one file, joined, in the order they were
/// written.
///
/// # The rule
///
/// * A sample is a [`SyncedSample`] on [`topics::SAMPLES`]; it names its
///   image and its joint state by topic and MCAP sequence number. The
///   recorder writes it after both, so a sample is joined with messages
///   read before it (in file order), never after.
/// * The samples of one image topic are joined: the first sample's.
///   Samples of another image topic are passed over.
/// * Ground truth ([`GroundTruth`]) is keyed by the image it names (image
///   topic and sequence), as the recorder writes it once it knows the
///   image's sequence. It may come just after its sample (the simulator's
///   frames arrive after the joint states that decide their pairing), so
///   a sample is handed out when the next sample is read (or the file
///   ends), with the truth read by then.
/// * The camera model is the latest [`CameraInfo`] read on the camera-info
///   topic beside the image topic ([`topics::camera_info_topic`]).
/// * **Pruning**: an image, joint state or ground truth waits for the
///   sample that names it until the file's log time has gone
///   [`JOIN_WINDOW_NANOS`] past its own; then it is dropped. The clock is
///   the newest log time read: of the images, for images; of the other
///   messages, for the rest (so whether images are read changes nothing
///   else). The recorder names every message it pairs well within that
///   (its pairing keeps 2 s of joint states and decides an image within 64
///   images), so memory holds at most a few seconds of unclaimed messages,
///   however long the file. An image is dropped as soon as its sample
///   takes it.
/// * A sample whose joint state (or, with images, image) is not there —
///   missing from the file or dropped by the rule — is left out and
///   counted ([`SampleJoin::unmatched`]).
///
/// A file with the sample table attachment ([`super::samples`], built by
/// this join as the file was written) is read from it, without reading
/// the data ([`SampleJoin::open`]); the table keeps joint values as `f32`
/// and the truth's verdict only. [`SampleJoin::stream`] reads the data
/// once, passing image payloads over; [`SampleJoin::with_images`] hands
/// each sample its image, holding only the images not yet claimed.
///
/// ```no_run
/// use selfsense_recorder::session::SampleJoin;
///
/// # fn main() -> selfsense_recorder::Result<()> {
/// let mut join = SampleJoin::open("session.mcap".as_ref())?;
/// for sample in join.by_ref() {
///     let sample = sample?;
///     println!("{} {:?}", sample.stamp_nanos, sample.truth);
/// }
/// println!("{} left out", join.unmatched().samples);
/// # Ok(())
/// # }
/// ```
pub struct SampleJoin<R: Read = BufReader<File>> {
    source: Source<R>,
    description: Option<SessionDescription>,
    path: std::path::PathBuf,
}

impl SampleJoin {
    /// The samples of `path`, without images: from the sample table when
    /// the file has one (a few reads, whatever its size), else by one
    /// streaming pass that passes image payloads over.
    ///
    /// # Errors
    /// The file does not open, or its sample table is damaged.
    pub fn open(path: &Path) -> Result<Self> {
        let reader = SessionReader::open(path)?;
        match read_sample_table(path)? {
            Some(table) if !table.rows.is_empty() => Ok(Self {
                description: reader.description().cloned(),
                source: Source::Table(TableRows::new(table)),
                path: path.to_owned(),
            }),
            _ => Ok(Self::streaming(reader, false)),
        }
    }

    /// The samples of `path` by one streaming pass, image payloads passed
    /// over, even when the file has a sample table: joint values at full
    /// precision and the truth's visible fractions.
    ///
    /// # Errors
    /// The file does not open.
    pub fn stream(path: &Path) -> Result<Self> {
        Ok(Self::streaming(SessionReader::open(path)?, false))
    }

    /// The samples of `path` by one streaming pass, each with its image.
    ///
    /// # Errors
    /// The file does not open.
    pub fn with_images(path: &Path) -> Result<Self> {
        Ok(Self::streaming(SessionReader::open(path)?, true))
    }
}

impl<R: Read> SampleJoin<R> {
    /// Joins the samples `reader` reads (streaming), with their images when
    /// `images`.
    pub fn streaming(reader: SessionReader<R>, images: bool) -> Self {
        let reader = if images {
            reader
        } else {
            reader.skipping(&[Image::TYPE_NAME, CompressedImage::TYPE_NAME])
        };
        Self {
            description: reader.description().cloned(),
            path: reader.path().to_owned(),
            source: Source::Stream(Box::new(Streaming {
                reader,
                joiner: Joiner::new(images),
            })),
        }
    }

    /// The session description, if the file has one.
    #[must_use]
    pub fn description(&self) -> Option<&SessionDescription> {
        self.description.as_ref()
    }

    /// The description, or an error telling the user what to do.
    ///
    /// # Errors
    /// The file has no session description.
    pub fn require_description(&self) -> Result<&SessionDescription> {
        super::description::required(self.description.as_ref(), &self.path)
    }

    /// Whether the samples come from the sample table.
    #[must_use]
    pub fn from_table(&self) -> bool {
        matches!(self.source, Source::Table(_))
    }

    /// The image topic of the samples (known from the table, or once the
    /// first sample is read).
    #[must_use]
    pub fn image_topic(&self) -> Option<&str> {
        match &self.source {
            Source::Table(t) => Some(&t.image_topic),
            Source::Stream(s) => s.joiner.image_topic(),
        }
    }

    /// The image topic's camera model: the first recorded on its
    /// camera-info topic (read so far, in a streaming pass).
    ///
    /// # Errors
    /// It does not decode.
    pub fn camera_info(&self) -> Result<Option<CameraInfo>> {
        match &self.source {
            Source::Table(t) => Ok(t.camera.as_deref().cloned()),
            Source::Stream(s) => {
                let joiner = &s.joiner;
                let Some(image_topic) = joiner.image_topic() else {
                    return Ok(None);
                };
                let topic = topics::camera_info_topic(image_topic);
                joiner
                    .first_camera_payload(&topic)
                    .map(|payload| {
                        CameraInfo::from_cdr(payload).map_err(|source| Error::Cdr {
                            topic: topic.clone(),
                            sequence: 0,
                            source,
                        })
                    })
                    .transpose()
            }
        }
    }

    /// The samples left out so far.
    #[must_use]
    pub fn unmatched(&self) -> &Unmatched {
        match &self.source {
            Source::Table(_) => {
                const {
                    &Unmatched {
                        samples: 0,
                        first: None,
                    }
                }
            }
            Source::Stream(s) => &s.joiner.unmatched,
        }
    }
}

impl<R: Read> Iterator for SampleJoin<R> {
    type Item = Result<JoinedSample>;

    fn next(&mut self) -> Option<Self::Item> {
        match &mut self.source {
            Source::Table(table) => {
                let row = table.rows.next()?;
                Some(Ok(table.joined(&row)))
            }
            Source::Stream(s) => loop {
                let Some(raw) = s.reader.next() else {
                    return s.joiner.finish().map(Ok);
                };
                let raw = match raw {
                    Ok(raw) => raw,
                    Err(e) => return Some(Err(e)),
                };
                if raw.is::<Image>() || raw.is::<CompressedImage>() {
                    s.joiner.push_image(raw);
                    continue;
                }
                match s.joiner.push(&Message::of(&raw)) {
                    Ok(Some(sample)) => return Some(Ok(sample)),
                    Ok(None) => {}
                    Err(e) => return Some(Err(e)),
                }
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::session::{SessionClass, SessionWriter, WriterOptions};

    const MS: u64 = 1_000_000;

    fn joints(stamp: u64, names: &[&str], position: f64) -> JointState {
        JointState {
            header: Header::new(stamp, ""),
            name: names.iter().map(|s| (*s).to_owned()).collect(),
            position: vec![position; names.len()],
            velocity: vec![0.25; names.len()],
            effort: vec![-0.5; names.len()],
        }
    }

    fn image(stamp: u64) -> Image {
        Image {
            header: Header::new(stamp, topics::LEFT_OPTICAL_FRAME),
            height: 1,
            width: 1,
            encoding: "rgb8".into(),
            step: 3,
            data: vec![1, 2, 3],
            ..Image::default()
        }
    }

    /// Writes a session: `layout` says, per frame `n` (30 ms apart), the
    /// order of its messages.
    struct Fixture {
        writer: SessionWriter<crate::session::StreamingFile>,
    }

    impl Fixture {
        fn new(path: &Path) -> Self {
            let description =
                crate::session::SessionDescription::new("in_lab", SessionClass::SelfInView);
            Self {
                writer: SessionWriter::create(path, &description, &WriterOptions::default())
                    .unwrap(),
            }
        }

        fn joints(&mut self, stamp: u64, position: f64) -> crate::session::MessageRef {
            self.writer
                .write(
                    topics::JOINT_STATES,
                    &joints(stamp, &topics::BAXTER_JOINT_NAMES, position),
                    stamp + MS / 10,
                )
                .unwrap()
        }

        fn image(&mut self, stamp: u64) -> crate::session::MessageRef {
            self.writer
                .write(topics::LEFT_IMAGE, &image(stamp), stamp + 2 * MS)
                .unwrap()
        }

        fn truth(&mut self, image: &crate::session::MessageRef, is_self: bool) {
            let truth = GroundTruth {
                header: Header::new(image.publish_time_nanos, ""),
                image_topic: image.topic.clone(),
                image_sequence: image.sequence,
                part: vec!["left_arm".into(), "right_arm".into()],
                visible_pixels: vec![1, 2],
                visible_fraction: vec![0.25, 0.5],
                is_self,
            };
            self.writer
                .write(topics::GROUND_TRUTH, &truth, image.log_time_nanos)
                .unwrap();
        }

        fn camera(&mut self, log: u64) {
            let info = CameraInfo {
                header: Header::new(log, topics::LEFT_OPTICAL_FRAME),
                width: 1,
                height: 1,
                ..CameraInfo::default()
            };
            self.writer
                .write(topics::LEFT_CAMERA_INFO, &info, log)
                .unwrap();
        }

        fn sample(
            &mut self,
            image: &crate::session::MessageRef,
            joint: &crate::session::MessageRef,
        ) {
            let sample = SyncedSample {
                header: Header::new(image.publish_time_nanos, ""),
                image_topic: image.topic.clone(),
                image_sequence: image.sequence,
                image_log_time: image.log_time_nanos,
                joint_topic: joint.topic.clone(),
                joint_sequence: joint.sequence,
                joint_log_time: joint.log_time_nanos,
                skew_nanos: joint.publish_time_nanos as i64 - image.publish_time_nanos as i64,
            };
            let log = image.log_time_nanos.max(joint.log_time_nanos);
            self.writer.write(topics::SAMPLES, &sample, log).unwrap();
        }

        fn finish(self) {
            self.writer.finish().unwrap();
        }
    }

    fn temp(name: &str) -> (std::path::PathBuf, std::path::PathBuf) {
        let dir = std::env::temp_dir().join(format!(
            "selfsense-join-{name}-{}-{:?}",
            std::process::id(),
            std::thread::current().id()
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("s.mcap");
        (dir, path)
    }

    fn all<R: Read>(join: SampleJoin<R>) -> Vec<JoinedSample> {
        join.map(Result::unwrap).collect()
    }

    /// The fields the sample table keeps, at its precision.
    fn as_table(s: &JoinedSample) -> (u64, u64, i64, Option<bool>, u64, Vec<f32>) {
        let values = [&s.joints.position, &s.joints.velocity, &s.joints.effort]
            .into_iter()
            .flat_map(|v| v.iter().map(|x| *x as f32))
            .collect();
        (
            s.stamp_nanos,
            s.image_log_time,
            s.skew_nanos,
            s.truth,
            s.joint_stamp_nanos(),
            values,
        )
    }

    #[test]
    fn an_image_before_or_after_its_joint_state_is_joined() {
        let (dir, path) = temp("order");
        let mut f = Fixture::new(&path);
        f.camera(0);
        // Frame 0: image, then its joint state; frame 1: joint state, then image.
        let i0 = f.image(10 * MS);
        let j0 = f.joints(11 * MS, 0.5);
        f.truth(&i0, true);
        f.sample(&i0, &j0);
        let j1 = f.joints(40 * MS, 1.5);
        let i1 = f.image(42 * MS);
        f.sample(&i1, &j1);
        f.finish();

        let joined = all(SampleJoin::with_images(&path).unwrap());
        assert_eq!(joined.len(), 2);
        assert_eq!(joined[0].stamp_nanos, 10 * MS);
        assert_eq!(joined[0].skew_nanos, MS as i64);
        assert_eq!(joined[0].joint_stamp_nanos(), 11 * MS);
        assert_eq!(joined[0].joints.position[0], 0.5);
        assert_eq!(
            (joined[0].truth, joined[0].visible_fraction),
            (Some(true), Some(0.75))
        );
        assert_eq!(joined[1].joints.position[0], 1.5);
        assert_eq!(joined[1].truth, None);
        let image: Image = joined[1].image.as_ref().unwrap().decode().unwrap();
        assert_eq!(image.header.stamp.as_nanos(), 42 * MS);
        assert!(
            joined
                .iter()
                .all(|s| s.camera.as_ref().is_some_and(|c| c.width == 1))
        );
        // Without images: the same samples, no payloads.
        let without = all(SampleJoin::stream(&path).unwrap());
        assert!(without.iter().all(|s| s.image.is_none()));
        assert_eq!(
            without.iter().map(as_table).collect::<Vec<_>>(),
            joined.iter().map(as_table).collect::<Vec<_>>()
        );
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn ground_truth_just_after_its_sample_is_joined_but_not_after_the_next() {
        let (dir, path) = temp("truth");
        let mut f = Fixture::new(&path);
        let mut frames = Vec::new();
        for n in 0..3u64 {
            let j = f.joints(n * 33 * MS, 0.0);
            let i = f.image(n * 33 * MS + MS);
            // Frame 1's truth before its sample, frame 0's just after.
            if n == 1 {
                f.truth(&i, false);
            }
            f.sample(&i, &j);
            if n == 0 {
                f.truth(&i, true);
            }
            frames.push(i);
        }
        // Frame 2's truth after frame 2's sample, at the end: joined too.
        f.truth(&frames[2], true);
        f.finish();
        let truths = |join: SampleJoin| all(join).iter().map(|s| s.truth).collect::<Vec<_>>();
        let expected = vec![Some(true), Some(false), Some(true)];
        assert_eq!(truths(SampleJoin::stream(&path).unwrap()), expected);
        assert_eq!(truths(SampleJoin::with_images(&path).unwrap()), expected);
        assert_eq!(truths(SampleJoin::open(&path).unwrap()), expected);

        // Truth for frame 0 read only after frame 1's sample: not joined.
        let (dir2, late) = temp("late-truth");
        let mut f = Fixture::new(&late);
        let j0 = f.joints(0, 0.0);
        let i0 = f.image(MS);
        f.sample(&i0, &j0);
        let j1 = f.joints(33 * MS, 0.0);
        let i1 = f.image(34 * MS);
        f.sample(&i1, &j1);
        f.truth(&i0, true);
        f.finish();
        assert_eq!(truths(SampleJoin::stream(&late).unwrap()), vec![None, None]);
        assert_eq!(truths(SampleJoin::open(&late).unwrap()), vec![None, None]);
        std::fs::remove_dir_all(dir).unwrap();
        std::fs::remove_dir_all(dir2).unwrap();
    }

    #[test]
    fn a_missing_joint_state_leaves_its_sample_out_and_is_counted() {
        let (dir, path) = temp("missing");
        let mut f = Fixture::new(&path);
        let j0 = f.joints(0, 0.0);
        let i0 = f.image(MS);
        f.sample(&i0, &j0);
        // A sample naming a joint state that was never written.
        let i1 = f.image(31 * MS);
        let ghost = crate::session::MessageRef {
            sequence: 99,
            ..j0.clone()
        };
        f.sample(&i1, &ghost);
        f.finish();

        let mut join = SampleJoin::stream(&path).unwrap();
        let joined: Vec<_> = join.by_ref().map(Result::unwrap).collect();
        assert_eq!(joined.len(), 1);
        assert_eq!(join.unmatched().samples, 1);
        let first = join.unmatched().first.clone().unwrap();
        assert_eq!(
            (first.piece, first.stamp_nanos, first.sequence),
            (Piece::JointState, 31 * MS, 99)
        );
        assert!(
            first
                .to_string()
                .contains("joint state 99 on /robot/joint_states")
        );
        // The writer's table was built by the same join.
        let table = SampleJoin::open(&path).unwrap();
        assert!(table.from_table());
        assert_eq!(all(table).len(), 1);
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn messages_older_than_the_window_are_dropped() {
        let (dir, path) = temp("window");
        let mut f = Fixture::new(&path);
        let early_joint = f.joints(0, 0.0);
        let early_image = f.image(MS);
        // Six seconds of joint states later, a sample names the first ones.
        let mut last = early_joint.clone();
        for k in 1..=600 {
            last = f.joints(k * 10 * MS, 0.0);
        }
        f.sample(&early_image, &early_joint);
        // Within the window: joined.
        let image = f.image(6_000 * MS);
        f.sample(&image, &last);
        f.finish();

        let mut join = SampleJoin::with_images(&path).unwrap();
        let joined: Vec<_> = join.by_ref().map(Result::unwrap).collect();
        assert_eq!(joined.len(), 1);
        assert_eq!(joined[0].stamp_nanos, 6_000 * MS);
        assert_eq!(join.unmatched().samples, 1);
        assert_eq!(
            join.unmatched().first.as_ref().map(|u| u.piece),
            Some(Piece::JointState)
        );
        if let Source::Stream(s) = &join.source {
            // 5 s of 100 Hz joint states at most, nothing else.
            assert!(s.joiner.waiting() <= 502, "{}", s.joiner.waiting());
        }
        // The table, written by the same join, agrees.
        assert_eq!(
            all(SampleJoin::open(&path).unwrap())
                .iter()
                .map(|s| s.stamp_nanos)
                .collect::<Vec<_>>(),
            vec![6_000 * MS]
        );
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn the_sample_table_and_a_streaming_pass_give_the_same_samples() {
        let (dir, path) = temp("table");
        let mut f = Fixture::new(&path);
        f.camera(0);
        for n in 0..40u64 {
            let stamp = n * 33 * MS;
            let j = f.joints(stamp, n as f64 * 0.01);
            // A gripper message between, which is not full.
            f.writer
                .write(
                    topics::JOINT_STATES,
                    &joints(stamp + MS, &topics::LEFT_GRIPPER_JOINT_NAMES, 0.02),
                    stamp + MS,
                )
                .unwrap();
            let i = f.image(stamp + 2 * MS);
            if n % 3 == 0 {
                f.truth(&i, n % 2 == 0);
            }
            f.sample(&i, &j);
        }
        f.finish();

        let table = SampleJoin::open(&path).unwrap();
        assert!(table.from_table());
        assert_eq!(table.image_topic(), Some(topics::LEFT_IMAGE));
        assert_eq!(table.camera_info().unwrap().map(|c| c.width), Some(1));
        let from_table = all(table);
        let mut stream = SampleJoin::stream(&path).unwrap();
        assert!(!stream.from_table());
        let streamed: Vec<_> = stream.by_ref().map(Result::unwrap).collect();
        assert_eq!(stream.image_topic(), Some(topics::LEFT_IMAGE));
        assert_eq!(stream.camera_info().unwrap().map(|c| c.width), Some(1));
        assert_eq!(from_table.len(), 40);
        assert_eq!(
            from_table.iter().map(as_table).collect::<Vec<_>>(),
            streamed.iter().map(as_table).collect::<Vec<_>>()
        );
        assert_eq!(from_table[0].joints.name, streamed[0].joints.name);
        assert_eq!(from_table.iter().filter(|s| s.truth.is_some()).count(), 14);
        assert!(from_table.iter().all(|s| s.visible_fraction.is_none()));
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn a_compressed_image_topic_joins_from_the_table_and_a_stream_alike() {
        let (dir, path) = temp("compressed");
        let topic = "/zed/zed_node/left/image_rect_color/compressed";
        let mut f = Fixture::new(&path);
        // Its camera model is the raw image's, beside `image_rect_color`.
        f.camera(0);
        for n in 0..5u64 {
            let stamp = n * 33 * MS;
            let j = f.joints(stamp, n as f64);
            let image = CompressedImage {
                header: Header::new(stamp + MS, topics::LEFT_OPTICAL_FRAME),
                format: "jpeg".into(),
                data: vec![0xFF, 0xD8, n as u8],
            };
            let i = f.writer.write(topic, &image, stamp + 2 * MS).unwrap();
            f.truth(&i, n % 2 == 0);
            f.sample(&i, &j);
        }
        f.finish();
        let table = SampleJoin::open(&path).unwrap();
        assert!(table.from_table());
        assert_eq!(table.image_topic(), Some(topic));
        assert_eq!(table.camera_info().unwrap().map(|c| c.width), Some(1));
        let from_table = all(table);
        let streamed = all(SampleJoin::with_images(&path).unwrap());
        assert_eq!(from_table.len(), 5);
        assert_eq!(
            from_table.iter().map(as_table).collect::<Vec<_>>(),
            streamed.iter().map(as_table).collect::<Vec<_>>()
        );
        for (n, s) in streamed.iter().enumerate() {
            let image: CompressedImage = s.image.as_ref().unwrap().decode().unwrap();
            assert_eq!(image.data[2], n as u8);
            assert_eq!(s.truth, Some(n % 2 == 0));
            assert!(s.camera.is_some());
        }
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn a_full_joint_state_names_all_of_baxters_joints() {
        let names = |v: &[&str]| v.iter().map(|s| (*s).to_owned()).collect::<Vec<_>>();
        let mut all = names(&topics::BAXTER_JOINT_NAMES);
        assert!(is_full_joint_state(&all));
        all.reverse();
        all.push("head_tilt".into());
        assert!(is_full_joint_state(&all), "any order, others beside");
        all.retain(|n| n != "torso_t0");
        assert!(!is_full_joint_state(&all));
        assert!(!is_full_joint_state(&names(
            &topics::LEFT_GRIPPER_JOINT_NAMES
        )));
    }
}
