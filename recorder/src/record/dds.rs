//! Recording from ROS 2: one subscription per topic, drained by a named
//! reader thread that never blocks on the writer.

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Duration;

use ros2_client::Subscription;
use serde::de::DeserializeOwned;

use crate::error::{Error, Result};
use crate::record::{Feeder, Incoming, Payload};
use crate::ros2::{self, DdsOptions};
use crate::ros2msg::{
    CameraInfo, CompressedImage, EncodedImage, GroundTruth, Image, JointState, RosMessage,
};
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
    /// Counts messages a publisher sent that never arrived (a gap in its
    /// DDS sequence numbers).
    fn lost(&self, topic: &str, messages: u64);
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

    fn lost(&self, topic: &str, messages: u64) {
        Feeder::lost(self, topic, messages);
    }

    fn stopping(&self) -> bool {
        Feeder::stopping(self)
    }
}

struct Reader<M> {
    topic: Arc<str>,
    subscription: Subscription<M>,
    wrap: fn(M) -> Payload,
    sequences: SequenceGaps,
}

/// The last DDS sequence number seen from each publisher of a topic: a jump
/// means messages were published that never arrived (dropped by the network
/// stack, or overwritten in a history before anyone read them).
#[derive(Default)]
struct SequenceGaps {
    last: HashMap<ros2_client::Gid, i64>,
}

impl SequenceGaps {
    /// Notes `sequence` from `publisher`; returns how many it skipped.
    /// Messages published before this reader first heard from a publisher
    /// are not counted (the recording had not started for them).
    fn note(&mut self, publisher: ros2_client::Gid, sequence: i64) -> u64 {
        let last = self.last.entry(publisher).or_insert(sequence);
        // An older, reordered message neither counts nor moves the mark back.
        if sequence <= *last {
            return 0;
        }
        let skipped = (sequence - *last - 1) as u64;
        *last = sequence;
        skipped
    }
}

impl<M: 'static + DeserializeOwned> Reader<M> {
    /// Takes every waiting message; returns how many.
    fn drain(&mut self, feeder: &dyn MessageSink) -> usize {
        let mut n = 0;
        loop {
            match self.subscription.take() {
                Ok(Some((message, info))) => {
                    let skipped = self
                        .sequences
                        .note(info.publisher_gid(), info.sequence_number());
                    if skipped > 0 {
                        feeder.lost(&self.topic, skipped);
                    }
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

/// A message type as a DDS reader receives it.
trait Received: DeserializeOwned + 'static {
    /// Its ROS 2 type, e.g. `sensor_msgs/msg/Image`.
    const TYPE_NAME: &'static str;
}

impl<M: RosMessage + DeserializeOwned + 'static> Received for M {
    const TYPE_NAME: &'static str = <M as RosMessage>::TYPE_NAME;
}

impl Received for EncodedImage {
    const TYPE_NAME: &'static str = <Image as RosMessage>::TYPE_NAME;
}

fn reader<M: Received>(
    node: &mut ros2_client::Node,
    topic: &str,
    options: &DdsOptions,
    wrap: fn(M) -> Payload,
) -> Result<Reader<M>> {
    let qos = options.qos();
    let t = node
        .create_topic(
            &ros2::topic_name(topic)?,
            ros2::message_type(<M as Received>::TYPE_NAME),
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
        sequences: SequenceGaps::default(),
    })
}

/// Subscribes and feeds `feeder` (the recorder, or live inference) until it
/// says stop.
pub fn feed(options: &DdsOptions, wanted: &DdsTopics, feeder: &dyn MessageSink) -> Result<()> {
    let mut node = ros2::node("selfsense_recorder", options)?;
    let mut images = wanted
        .images
        .iter()
        .map(|t| reader::<EncodedImage>(&mut node, t, options, Payload::EncodedImage))
        .collect::<Result<Vec<_>>>()?;
    let mut compressed = wanted
        .compressed_images
        .iter()
        .map(|t| reader::<CompressedImage>(&mut node, t, options, Payload::CompressedImage))
        .collect::<Result<Vec<_>>>()?;
    let mut infos = wanted
        .camera_infos
        .iter()
        .map(|t| reader::<CameraInfo>(&mut node, t, options, Payload::CameraInfo))
        .collect::<Result<Vec<_>>>()?;
    let mut joints = reader::<JointState>(
        &mut node,
        &wanted.joint_states,
        options,
        Payload::JointState,
    )?;
    let mut truth = wanted
        .ground_truth
        .as_deref()
        .map(|t| reader::<GroundTruth>(&mut node, t, options, Payload::GroundTruth))
        .transpose()?;
    while !feeder.stopping() {
        let mut taken = joints.drain(feeder);
        taken += images.iter_mut().map(|r| r.drain(feeder)).sum::<usize>();
        taken += compressed
            .iter_mut()
            .map(|r| r.drain(feeder))
            .sum::<usize>();
        taken += infos.iter_mut().map(|r| r.drain(feeder)).sum::<usize>();
        taken += truth.as_mut().map_or(0, |r| r.drain(feeder));
        if taken == 0 {
            std::thread::sleep(Duration::from_micros(500));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sequence_gaps_count_what_never_arrived() {
        let a = ros2_client::Gid::ZERO;
        let mut gaps = SequenceGaps::default();
        // The first message of a publisher starts the count, whatever its number.
        assert_eq!(gaps.note(a, 40), 0);
        assert_eq!(gaps.note(a, 41), 0);
        assert_eq!(gaps.note(a, 45), 3);
        // A late, reordered message is not a gap and does not move the mark back.
        assert_eq!(gaps.note(a, 44), 0);
        assert_eq!(gaps.note(a, 46), 0);
    }
}
