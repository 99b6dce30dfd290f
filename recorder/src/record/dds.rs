//! Recording from ROS 2: one subscription per topic, drained by a named
//! reader thread that never blocks on the writer.

use std::sync::Arc;
use std::time::Duration;

use ros2_client::Subscription;
use serde::de::DeserializeOwned;

use crate::error::{Error, Result};
use crate::record::{Feeder, Incoming, Payload};
use crate::ros2::{self, DdsOptions};
use crate::ros2msg::{CameraInfo, CompressedImage, GroundTruth, Image, JointState, RosMessage};
use crate::session::unix_nanos_now;
use crate::topics;

/// Topics to record.
#[derive(Debug, Clone)]
pub struct DdsTopics {
    /// `sensor_msgs/Image` topics.
    pub images: Vec<String>,
    /// `sensor_msgs/CompressedImage` topics.
    pub compressed_images: Vec<String>,
    /// `sensor_msgs/CameraInfo` topics.
    pub camera_infos: Vec<String>,
    /// The `sensor_msgs/JointState` topic.
    pub joint_states: String,
    /// The simulator's ground truth, recorded when published.
    pub ground_truth: Option<String>,
}

impl Default for DdsTopics {
    fn default() -> Self {
        Self {
            images: vec![
                topics::LEFT_IMAGE.to_owned(),
                topics::RIGHT_IMAGE.to_owned(),
            ],
            compressed_images: Vec::new(),
            camera_infos: vec![
                topics::LEFT_CAMERA_INFO.to_owned(),
                topics::RIGHT_CAMERA_INFO.to_owned(),
            ],
            joint_states: topics::JOINT_STATES.to_owned(),
            ground_truth: Some(topics::GROUND_TRUTH.to_owned()),
        }
    }
}

/// Where the DDS readers hand messages: the recorder's [`Feeder`], or any
/// other consumer (live inference) that must not block the readers either.
pub trait MessageSink {
    /// Takes a received message (dropping and counting it when full).
    fn offer(&self, incoming: Incoming);
    /// Counts a message that did not decode.
    fn malformed(&self, topic: &str);
    /// Whether the readers should stop.
    fn stopping(&self) -> bool;
}

impl MessageSink for Feeder {
    fn offer(&self, incoming: Incoming) {
        Feeder::offer(self, incoming);
    }

    fn malformed(&self, topic: &str) {
        Feeder::malformed(self, topic);
    }

    fn stopping(&self) -> bool {
        Feeder::stopping(self)
    }
}

struct Reader<M> {
    topic: Arc<str>,
    subscription: Subscription<M>,
    wrap: fn(M) -> Payload,
}

impl<M: 'static + DeserializeOwned> Reader<M> {
    /// Takes every waiting message; returns how many.
    fn drain(&self, feeder: &dyn MessageSink) -> usize {
        let mut n = 0;
        loop {
            match self.subscription.take() {
                Ok(Some((message, _info))) => {
                    feeder.offer(Incoming {
                        topic: Arc::clone(&self.topic),
                        receive_nanos: unix_nanos_now(),
                        payload: (self.wrap)(message),
                    });
                    n += 1;
                }
                Ok(None) => return n,
                Err(_) => {
                    // Did not deserialize (truncated, wrong type): counted, skipped.
                    feeder.malformed(&self.topic);
                    return n + 1;
                }
            }
        }
    }
}

fn reader<M: RosMessage + DeserializeOwned + 'static>(
    node: &mut ros2_client::Node,
    topic: &str,
    options: &DdsOptions,
    wrap: fn(M) -> Payload,
) -> Result<Reader<M>> {
    let qos = options.qos();
    let t = node
        .create_topic(
            &ros2::topic_name(topic)?,
            ros2::message_type(M::TYPE_NAME),
            &qos,
        )
        .map_err(|e| Error::InvalidArgument(format!("ROS 2 topic {topic}: {e}")))?;
    let subscription = node
        .create_subscription::<M>(&t, Some(qos))
        .map_err(|e| Error::InvalidArgument(format!("subscribing to {topic}: {e}")))?;
    Ok(Reader {
        topic: Arc::from(topic),
        subscription,
        wrap,
    })
}

/// Subscribes and feeds `feeder` (the recorder, or live inference) until it
/// says stop.
pub fn feed(options: &DdsOptions, wanted: &DdsTopics, feeder: &dyn MessageSink) -> Result<()> {
    let mut node = ros2::node("selfsense_recorder", options)?;
    let images = wanted
        .images
        .iter()
        .map(|t| reader::<Image>(&mut node, t, options, Payload::Image))
        .collect::<Result<Vec<_>>>()?;
    let compressed = wanted
        .compressed_images
        .iter()
        .map(|t| reader::<CompressedImage>(&mut node, t, options, Payload::CompressedImage))
        .collect::<Result<Vec<_>>>()?;
    let infos = wanted
        .camera_infos
        .iter()
        .map(|t| reader::<CameraInfo>(&mut node, t, options, Payload::CameraInfo))
        .collect::<Result<Vec<_>>>()?;
    let joints = reader::<JointState>(
        &mut node,
        &wanted.joint_states,
        options,
        Payload::JointState,
    )?;
    let truth = wanted
        .ground_truth
        .as_deref()
        .map(|t| reader::<GroundTruth>(&mut node, t, options, Payload::GroundTruth))
        .transpose()?;
    while !feeder.stopping() {
        let mut taken = joints.drain(feeder);
        taken += images.iter().map(|r| r.drain(feeder)).sum::<usize>();
        taken += compressed.iter().map(|r| r.drain(feeder)).sum::<usize>();
        taken += infos.iter().map(|r| r.drain(feeder)).sum::<usize>();
        taken += truth.as_ref().map_or(0, |r| r.drain(feeder));
        if taken == 0 {
            std::thread::sleep(Duration::from_micros(500));
        }
    }
    Ok(())
}
