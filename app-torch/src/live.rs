//! Sources of synchronised samples for live inference and review: the
//! simulator (in-process), a recorded session, or ROS 2. Each runs on a
//! named thread and hands samples over a bounded channel; a live source
//! never waits for the consumer — when the channel is full the sample is
//! skipped and counted.

use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender, TrySendError};

use selfsense_labeler::Tag;
use selfsense_recorder::ros2msg::sensor_msgs::ImageMessage;
use selfsense_recorder::ros2msg::{CameraInfo, JointState};
use selfsense_recorder::session::{SampleJoin, is_full_joint_state};
use selfsense_recorder::sim::{SimConfig, SimEvent, SimSource};
use selfsense_recorder::topics::camera_info_topic;

/// One synchronised sample.
#[derive(Debug, Clone)]
pub struct LiveSample {
    /// 0, 1, 2, … in source order.
    pub index: u64,
    /// Image header stamp.
    pub stamp_nanos: u64,
    /// When the source produced it (frame arrival).
    pub arrival: Instant,
    /// The camera frame: raw in any encoding, or JPEG/PNG, decoded when
    /// it is used ([`ImageMessage::rows`]).
    pub image: ImageMessage,
    /// The paired joint state.
    pub joints: JointState,
    /// The image's camera model, when one has arrived (the camera info
    /// beside the image topic; the simulator's own).
    pub camera: Option<Arc<CameraInfo>>,
    /// Ground truth (simulator sessions).
    pub truth: Option<bool>,
    /// The label store's tag, when the session is labelled.
    pub label: Option<Tag>,
}

/// A running source.
pub struct Source {
    /// Samples, in order.
    pub samples: Receiver<LiveSample>,
    /// Samples skipped because the consumer was busy.
    pub skipped: Arc<AtomicU64>,
    worker: Option<std::thread::JoinHandle<anyhow::Result<()>>>,
}

impl Source {
    /// Waits for the source thread and returns its error, if any.
    pub fn finish(mut self) -> anyhow::Result<()> {
        match self.worker.take().map(std::thread::JoinHandle::join) {
            Some(Ok(result)) => result,
            Some(Err(_)) => anyhow::bail!("the sample source thread panicked"),
            None => Ok(()),
        }
    }
}

/// How a source paces itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pace {
    /// As the data arrived (live, or a recording replayed in real time);
    /// samples are skipped when the consumer is busy.
    RealTime,
    /// As fast as the consumer takes them; nothing is skipped.
    AsFastAsPossible,
}

struct Handoff {
    tx: Sender<LiveSample>,
    skipped: Arc<AtomicU64>,
    pace: Pace,
    stop: Arc<AtomicBool>,
    started: Instant,
    first_nanos: Option<u64>,
    max_samples: Option<u64>,
    sent: u64,
}

impl Handoff {
    /// Waits until `nanos` (source time) in real time; `false` when stopping.
    fn wait_until(&mut self, nanos: u64) -> bool {
        if self.pace == Pace::RealTime {
            let first = *self.first_nanos.get_or_insert(nanos);
            let due = self.started + Duration::from_nanos(nanos.saturating_sub(first));
            while Instant::now() < due {
                if self.stop.load(Ordering::Relaxed) {
                    return false;
                }
                std::thread::sleep((due - Instant::now()).min(Duration::from_millis(20)));
            }
        }
        !self.stop.load(Ordering::Relaxed)
    }

    /// Hands a sample over; `false` when the source should stop.
    fn send(&mut self, mut sample: LiveSample) -> bool {
        if self.max_samples.is_some_and(|max| self.sent >= max) || self.stop.load(Ordering::Relaxed)
        {
            return false;
        }
        sample.index = self.sent;
        sample.arrival = Instant::now();
        // `--max-samples` counts samples handed over, not skipped ones.
        match self.pace {
            Pace::AsFastAsPossible => {
                self.sent += 1;
                self.tx.send(sample).is_ok()
            }
            Pace::RealTime => match self.tx.try_send(sample) {
                Ok(()) => {
                    self.sent += 1;
                    true
                }
                Err(TrySendError::Full(_)) => {
                    self.skipped.fetch_add(1, Ordering::Relaxed);
                    true
                }
                Err(TrySendError::Disconnected(_)) => false,
            },
        }
    }
}

fn spawn(
    name: &str,
    pace: Pace,
    stop: Arc<AtomicBool>,
    max_samples: Option<u64>,
    skipped: Arc<AtomicU64>,
    body: impl FnOnce(&mut Handoff) -> anyhow::Result<()> + Send + 'static,
) -> anyhow::Result<Source> {
    // Two samples in flight: enough to overlap, small enough that a busy
    // consumer sees recent frames.
    let (tx, rx) = crossbeam_channel::bounded(2);
    let mut handoff = Handoff {
        tx,
        skipped: Arc::clone(&skipped),
        pace,
        stop,
        started: Instant::now(),
        first_nanos: None,
        max_samples,
        sent: 0,
    };
    let worker = std::thread::Builder::new()
        .name(name.to_owned())
        .spawn(move || body(&mut handoff))?;
    Ok(Source {
        samples: rx,
        skipped,
        worker: Some(worker),
    })
}

/// The simulator, pairing each frame with the latest full joint state.
pub fn sim(
    config: SimConfig,
    pace: Pace,
    stop: Arc<AtomicBool>,
    max_samples: Option<u64>,
) -> anyhow::Result<Source> {
    let source = SimSource::new(config)?;
    spawn(
        "infer-sim",
        pace,
        stop,
        max_samples,
        Arc::default(),
        move |h| {
            let mut joints: Option<JointState> = None;
            let mut camera: Option<Arc<CameraInfo>> = None;
            for event in source {
                if !h.wait_until(event.receive_nanos()) {
                    break;
                }
                match event {
                    SimEvent::Joints(j) => joints = Some(j.message),
                    SimEvent::Gripper(_) => {}
                    SimEvent::Frame(frame) => {
                        let Some(j) = joints.clone() else { continue };
                        let frame = *frame;
                        let camera = match &camera {
                            Some(c) if **c == frame.left_info => Arc::clone(c),
                            _ => camera.insert(Arc::new(frame.left_info)).clone(),
                        };
                        let sample = LiveSample {
                            index: 0,
                            stamp_nanos: frame.capture_nanos,
                            arrival: Instant::now(),
                            image: ImageMessage::Raw(frame.left),
                            joints: j,
                            camera: Some(camera),
                            truth: Some(frame.ground_truth.is_self),
                            label: None,
                        };
                        if !h.send(sample) {
                            break;
                        }
                    }
                }
            }
            Ok(())
        },
    )
}

/// A recorded session: its synchronised samples (the session's sample
/// join, each with its image, joint state, camera model and ground truth)
/// with their labels, when a label sidecar exists.
pub fn session(
    path: &std::path::Path,
    pace: Pace,
    stop: Arc<AtomicBool>,
    max_samples: Option<u64>,
) -> anyhow::Result<Source> {
    let mut join = SampleJoin::with_images(path)?;
    let id = join.require_description()?.session_id.clone();
    // A missing sidecar reads as no labels.
    let labels = selfsense_labeler::store::LabelStore::read(
        &selfsense_labeler::store::sidecar_path(path),
        &id,
    )?
    .current();
    let path = path.to_owned();
    spawn(
        "infer-session",
        pace,
        stop,
        max_samples,
        Arc::default(),
        move |h| {
            for s in join.by_ref() {
                let s = s?;
                let Some(image) = s.image else { continue };
                if !h.wait_until(s.image_log_time) {
                    break;
                }
                let sample = LiveSample {
                    index: 0,
                    stamp_nanos: s.stamp_nanos,
                    arrival: Instant::now(),
                    image: ImageMessage::from_cdr(&image.channel.schema_name, &image.payload)
                        .map_err(|e| {
                            anyhow::anyhow!(
                                "image {} on {} does not decode ({e}); `selfsense recover` rebuilds a damaged file: {}",
                                image.sequence,
                                image.channel.topic,
                                path.display()
                            )
                        })?,
                    joints: s.joints,
                    camera: s.camera,
                    truth: s.truth,
                    label: labels.get(&s.stamp_nanos).map(|l| l.tag),
                };
                if !h.send(sample) {
                    break;
                }
            }
            Ok(())
        },
    )
}

/// What the ROS 2 readers hand to [`ros2`]: a bounded channel that drops
/// (and counts) when full, so the DDS readers never wait.
struct ChannelSink {
    tx: Sender<selfsense_recorder::record::Incoming>,
    /// Ctrl-C.
    stop: Arc<AtomicBool>,
    /// The pairing thread has finished (e.g. `--max-samples`).
    done: Arc<AtomicBool>,
    /// The source's skip count: a message dropped here is a skipped sample too.
    skipped: Arc<AtomicU64>,
}

impl selfsense_recorder::record::dds::MessageSink for ChannelSink {
    fn offer(&self, incoming: selfsense_recorder::record::Incoming) {
        if self.tx.try_send(incoming).is_err() {
            self.skipped.fetch_add(1, Ordering::Relaxed);
        }
    }

    fn malformed(&self, topic: &str) {
        tracing::warn!("a message on {topic} did not decode; skipped");
    }

    fn lost(&self, topic: &str, messages: u64) {
        tracing::debug!("{messages} message(s) on {topic} were published but never arrived");
    }

    fn stopping(&self) -> bool {
        self.stop.load(Ordering::Relaxed) || self.done.load(Ordering::Relaxed)
    }
}

/// Live ROS 2 topics, subscribed as `selfsense record` subscribes them
/// (`options`, the left image and the joint states): each image of the
/// sync topic is paired with the latest full joint state; ground truth is
/// attached when the simulator publishes it.
pub fn ros2(
    options: selfsense_recorder::ros2::DdsOptions,
    topics: selfsense_recorder::record::dds::DdsTopics,
    stop: Arc<AtomicBool>,
    max_samples: Option<u64>,
) -> anyhow::Result<Source> {
    use selfsense_recorder::record::Payload;
    let (tx, rx) = crossbeam_channel::bounded(64);
    let done = Arc::new(AtomicBool::new(false));
    let skipped = Arc::new(AtomicU64::new(0));
    let sink = ChannelSink {
        tx,
        stop: Arc::clone(&stop),
        done: Arc::clone(&done),
        skipped: Arc::clone(&skipped),
    };
    let sync_topic = topics.images.first().cloned().unwrap_or_default();
    let camera_topic = camera_info_topic(&sync_topic);
    let joint_topic = topics.joint_states.clone();
    let readers = std::thread::Builder::new()
        .name("dds-reader".into())
        .spawn(move || selfsense_recorder::record::dds::feed(&options, &topics, &sink))?;
    spawn(
        "infer-ros2",
        Pace::RealTime,
        stop,
        max_samples,
        skipped,
        move |h| {
            let mut joints: Option<JointState> = None;
            let mut camera: Option<Arc<CameraInfo>> = None;
            let mut truth: HashMap<u64, bool> = HashMap::new();
            loop {
                let incoming = match rx.recv_timeout(Duration::from_millis(100)) {
                    Ok(m) => m,
                    Err(crossbeam_channel::RecvTimeoutError::Timeout) => {
                        if h.stop.load(Ordering::Relaxed) {
                            break;
                        }
                        continue;
                    }
                    Err(crossbeam_channel::RecvTimeoutError::Disconnected) => break,
                };
                match incoming.payload {
                    Payload::JointState(j)
                        if *incoming.topic == *joint_topic && is_full_joint_state(&j.name) =>
                    {
                        joints = Some(j);
                    }
                    Payload::CameraInfo(info)
                        if *incoming.topic == *camera_topic && camera.as_deref() != Some(&info) =>
                    {
                        camera = Some(Arc::new(info));
                    }
                    Payload::GroundTruth(t) => {
                        truth.insert(t.header.stamp.as_nanos(), t.is_self);
                        if truth.len() > 256 {
                            truth.clear();
                        }
                    }
                    payload @ (Payload::EncodedImage(_) | Payload::CompressedImage(_))
                        if *incoming.topic == *sync_topic =>
                    {
                        let Some(j) = joints.clone() else { continue };
                        // Decoded here, off the DDS readers' thread; one that
                        // does not decode was counted malformed nowhere else.
                        // Its pixels are decoded (and a bad frame counted)
                        // where it is used.
                        let image = match payload {
                            Payload::EncodedImage(encoded) => {
                                let Ok(image) = encoded.decode() else {
                                    continue;
                                };
                                ImageMessage::Raw(image)
                            }
                            Payload::CompressedImage(image) => ImageMessage::Compressed(image),
                            _ => continue,
                        };
                        let stamp = image.stamp_nanos();
                        let sample = LiveSample {
                            index: 0,
                            stamp_nanos: stamp,
                            arrival: Instant::now(),
                            image,
                            joints: j,
                            camera: camera.clone(),
                            truth: truth.get(&stamp).copied(),
                            label: None,
                        };
                        if !h.send(sample) {
                            break;
                        }
                    }
                    _ => {}
                }
            }
            done.store(true, Ordering::Relaxed);
            match readers.join() {
                Ok(result) => Ok(result?),
                Err(_) => anyhow::bail!("the DDS reader thread panicked"),
            }
        },
    )
}
