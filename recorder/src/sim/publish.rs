//! Publishing the simulator over ROS 2, in real time, on the topics the ZED
//! ROS 2 wrapper and Baxter use.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use ros2_client::{Node, Publisher};

use crate::error::{Error, Result};
use crate::ros2::{self, DdsOptions};
use crate::ros2msg::{CameraInfo, GroundTruth, Image, JointState};
use crate::sim::camera::Eye;
use crate::sim::source::{SimEvent, SimSource};
use crate::topics;

/// Publishers for every simulated topic.
pub struct SimPublisher {
    node: Node,
    /// Whether the node's spinner runs (it keeps the matched-subscriber
    /// counts current; it stops when the node is dropped).
    spinning: bool,
    images: [Publisher<Image>; 2],
    infos: [Publisher<CameraInfo>; 2],
    joints: Publisher<JointState>,
    ground_truth: Publisher<GroundTruth>,
}

/// What has been published so far.
#[derive(Debug, Clone, Copy, Default)]
pub struct PublishCounts {
    /// Camera frames (each with its camera info and ground truth).
    pub frames: u64,
    /// Full joint states.
    pub joint_states: u64,
    /// Gripper-only joint states.
    pub gripper_states: u64,
    /// Events that were late by more than a frame period (the simulator could not keep up).
    pub late: u64,
}

/// A publisher's wait for its first subscriber, as one type for all topics.
type SubscriberWait<'a> = std::pin::Pin<Box<dyn std::future::Future<Output = ()> + Send + 'a>>;

fn boxed<'a>(wait: impl std::future::Future<Output = ()> + Send + 'a) -> SubscriberWait<'a> {
    Box::pin(wait)
}

fn publish_error(topic: &str, e: impl std::fmt::Debug) -> Error {
    Error::InvalidArgument(format!("publishing on {topic} failed: {e:?}"))
}

impl SimPublisher {
    /// Creates the node `selfsense_sim` and its publishers.
    pub fn new(options: &DdsOptions) -> Result<Self> {
        let mut node = ros2::node("selfsense_sim", options)?;
        let images = [
            ros2::publisher::<Image>(&mut node, topics::LEFT_IMAGE, options)?,
            ros2::publisher::<Image>(&mut node, topics::RIGHT_IMAGE, options)?,
        ];
        let infos = [
            ros2::publisher::<CameraInfo>(&mut node, topics::LEFT_CAMERA_INFO, options)?,
            ros2::publisher::<CameraInfo>(&mut node, topics::RIGHT_CAMERA_INFO, options)?,
        ];
        let joints = ros2::publisher::<JointState>(&mut node, topics::JOINT_STATES, options)?;
        let ground_truth =
            ros2::publisher::<GroundTruth>(&mut node, topics::GROUND_TRUTH, options)?;
        Ok(Self {
            node,
            spinning: false,
            images,
            infos,
            joints,
            ground_truth,
        })
    }

    /// Waits until the left image and the joint states each have a matched
    /// subscriber (and the right image too when `stereo`), so that a
    /// recorder started first gets every message from the first on; a
    /// reliable, volatile writer sends nothing to a reader it has not
    /// matched yet. Returns the time it took; an error after `timeout`.
    pub fn wait_for_subscribers(&mut self, stereo: bool, timeout: Duration) -> Result<Duration> {
        if !self.spinning {
            ros2::spin_in_background(&mut self.node, "sim-spinner")?;
            self.spinning = true;
        }
        let started = Instant::now();
        let mut wanted = vec![(
            topics::LEFT_IMAGE,
            boxed(self.images[Eye::Left as usize].wait_for_subscription(&self.node)),
        )];
        if stereo {
            wanted.push((
                topics::RIGHT_IMAGE,
                boxed(self.images[Eye::Right as usize].wait_for_subscription(&self.node)),
            ));
        }
        wanted.push((
            topics::JOINT_STATES,
            boxed(self.joints.wait_for_subscription(&self.node)),
        ));
        let names: Vec<&str> = wanted.iter().map(|(topic, _)| *topic).collect();
        let matched = std::sync::Mutex::new(Vec::new());
        let all = futures::future::join_all(wanted.into_iter().map(|(topic, wait)| {
            let matched = &matched;
            async move {
                wait.await;
                matched.lock().expect("not poisoned").push(topic);
            }
        }));
        if ros2::block_on_for(all, timeout).is_some() {
            return Ok(started.elapsed());
        }
        let matched = matched.lock().expect("not poisoned");
        let missing: Vec<&str> = names
            .into_iter()
            .filter(|topic| !matched.contains(topic))
            .collect();
        Err(Error::InvalidArgument(format!(
            "no subscriber on {} after {:.0} s: start the recorder first (same ROS_DOMAIN_ID and discovery range), or publish without --wait-for-subscribers",
            missing.join(", "),
            timeout.as_secs_f64()
        )))
    }

    /// Publishes one event's messages.
    pub fn publish(&self, event: SimEvent, counts: &mut PublishCounts) -> Result<()> {
        match event {
            SimEvent::Joints(t) => {
                self.joints
                    .publish(t.message)
                    .map_err(|e| publish_error(topics::JOINT_STATES, e))?;
                counts.joint_states += 1;
            }
            SimEvent::Gripper(t) => {
                self.joints
                    .publish(t.message)
                    .map_err(|e| publish_error(topics::JOINT_STATES, e))?;
                counts.gripper_states += 1;
            }
            SimEvent::Frame(frame) => {
                let frame = *frame;
                self.infos[Eye::Left as usize]
                    .publish(frame.left_info)
                    .map_err(|e| publish_error(topics::LEFT_CAMERA_INFO, e))?;
                self.images[Eye::Left as usize]
                    .publish(frame.left)
                    .map_err(|e| publish_error(topics::LEFT_IMAGE, e))?;
                if let Some(right) = frame.right {
                    self.infos[Eye::Right as usize]
                        .publish(frame.right_info)
                        .map_err(|e| publish_error(topics::RIGHT_CAMERA_INFO, e))?;
                    self.images[Eye::Right as usize]
                        .publish(right)
                        .map_err(|e| publish_error(topics::RIGHT_IMAGE, e))?;
                }
                self.ground_truth
                    .publish(frame.ground_truth)
                    .map_err(|e| publish_error(topics::GROUND_TRUTH, e))?;
                counts.frames += 1;
            }
        }
        Ok(())
    }
}

/// Events rendered ahead of their due time: about a quarter of a second
/// at 60 fps and 200 joint messages a second (at most 16 frames in memory).
const RENDER_AHEAD_EVENTS: usize = 64;

/// Runs `source` in real time: each event is published when a subscriber
/// would receive it, relative to now. Stops at the end of the session or
/// when `stop` is set; `progress` is called after every frame.
///
/// Frames are rendered ahead on a `sim-render` thread, so the publishing
/// thread only waits and publishes: joint states go out on time while a
/// frame renders, and a frame's rendering never delays its own publication.
pub fn run_realtime(
    source: SimSource,
    publisher: &SimPublisher,
    stop: &AtomicBool,
    mut progress: impl FnMut(&PublishCounts),
) -> Result<PublishCounts> {
    let start_nanos = source.config().start_nanos;
    let frame_period = Duration::from_secs_f64(1.0 / f64::from(source.config().fps));
    let (events, rendered) = std::sync::mpsc::sync_channel::<SimEvent>(RENDER_AHEAD_EVENTS);
    std::thread::scope(|scope| {
        std::thread::Builder::new()
            .name("sim-render".into())
            .spawn_scoped(scope, move || {
                // Rendering runs ahead of the clock; publishing and the DDS
                // threads must not wait behind it (see `tuning`).
                crate::tuning::lower_thread_priority(crate::tuning::BACKGROUND_NICE);
                for event in source {
                    if stop.load(Ordering::Relaxed) || events.send(event).is_err() {
                        break;
                    }
                }
            })
            .map_err(|e| Error::InvalidArgument(format!("starting the render thread: {e}")))?;
        let wall_start = Instant::now();
        let mut counts = PublishCounts::default();
        for event in rendered {
            if stop.load(Ordering::Relaxed) {
                break;
            }
            let due = wall_start
                + Duration::from_nanos(event.receive_nanos().saturating_sub(start_nanos));
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            } else if now - due > frame_period {
                counts.late += 1;
            }
            let is_frame = matches!(event, SimEvent::Frame(_));
            publisher.publish(event, &mut counts)?;
            if is_frame {
                progress(&counts);
            }
        }
        Ok(counts)
    })
}
