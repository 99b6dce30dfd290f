//! Approximate-time pairing of images with joint states: each image gets
//! the nearest full joint-state message by header stamp, within a maximum
//! interval, and each joint state is used at most once.

use std::collections::VecDeque;

use crate::session::MessageRef;

/// A decided pairing.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Pairing {
    /// The image message.
    pub image: MessageRef,
    /// The joint-state message.
    pub joint: MessageRef,
    /// Joint stamp minus image stamp.
    pub skew_nanos: i64,
}

struct Joint {
    stamp: u64,
    message: MessageRef,
    used: bool,
}

/// Online pairing. An image is decided once a joint state stamped at least
/// `max_interval` after it has arrived (no nearer one can come, joint stamps
/// being monotonic), when too many images wait, or at [`Self::finish`].
pub struct ApproximateSync {
    max_interval_nanos: u64,
    joints: VecDeque<Joint>,
    images: VecDeque<MessageRef>,
    latest_joint_stamp: u64,
    unpaired: u64,
}

/// Images waiting longer than this many are decided with what is there.
const MAX_PENDING_IMAGES: usize = 64;

/// How long joint states are kept for images still to come: an image may
/// arrive this much later than the joint states stamped with its time (a
/// camera pipeline's latency, a large message's transfer on a busy
/// machine). 2 s of 100 Hz joint states is 200 small references.
const JOINT_HISTORY_NANOS: u64 = 2_000_000_000;

impl ApproximateSync {
    /// Pairs within `max_interval_nanos` (default 20 ms).
    #[must_use]
    pub fn new(max_interval_nanos: u64) -> Self {
        Self {
            max_interval_nanos,
            joints: VecDeque::new(),
            images: VecDeque::new(),
            latest_joint_stamp: 0,
            unpaired: 0,
        }
    }

    /// Images that found no joint state within the interval.
    #[must_use]
    pub fn unpaired(&self) -> u64 {
        self.unpaired
    }

    /// Adds a full joint-state message; returns the pairings it decides.
    pub fn push_joint(&mut self, message: MessageRef) -> Vec<Pairing> {
        let stamp = message.publish_time_nanos;
        self.latest_joint_stamp = self.latest_joint_stamp.max(stamp);
        // Keep the buffer sorted by stamp (out-of-order arrivals are rare).
        let at = self.joints.partition_point(|j| j.stamp <= stamp);
        self.joints.insert(
            at,
            Joint {
                stamp,
                message,
                used: false,
            },
        );
        self.decide(false)
    }

    /// Adds an image message; returns the pairings it decides.
    pub fn push_image(&mut self, message: MessageRef) -> Vec<Pairing> {
        let at = self
            .images
            .partition_point(|i| i.publish_time_nanos <= message.publish_time_nanos);
        self.images.insert(at, message);
        self.decide(false)
    }

    /// Decides every waiting image (end of recording or of a split file).
    pub fn finish(&mut self) -> Vec<Pairing> {
        let out = self.decide(true);
        self.joints.clear();
        out
    }

    fn decide(&mut self, force: bool) -> Vec<Pairing> {
        let mut out = Vec::new();
        while let Some(image) = self.images.front() {
            let stamp = image.publish_time_nanos;
            let ready = force
                || self.latest_joint_stamp >= stamp.saturating_add(self.max_interval_nanos)
                || self.images.len() > MAX_PENDING_IMAGES;
            if !ready {
                break;
            }
            let image = self.images.pop_front().expect("front exists");
            let best = self
                .joints
                .iter_mut()
                .filter(|j| !j.used && j.stamp.abs_diff(stamp) <= self.max_interval_nanos)
                .min_by_key(|j| j.stamp.abs_diff(stamp));
            match best {
                Some(joint) => {
                    joint.used = true;
                    out.push(Pairing {
                        skew_nanos: joint.stamp as i64 - stamp as i64,
                        joint: joint.message.clone(),
                        image,
                    });
                }
                None => self.unpaired += 1,
            }
        }
        // Joint states too old for any waiting or future image can go.
        let horizon = self
            .images
            .front()
            .map_or(self.latest_joint_stamp, |i| {
                i.publish_time_nanos.min(self.latest_joint_stamp)
            })
            .saturating_sub(JOINT_HISTORY_NANOS.max(2 * self.max_interval_nanos));
        while self.joints.front().is_some_and(|j| j.stamp < horizon) {
            self.joints.pop_front();
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn msg(topic: &str, sequence: u32, stamp_ms: u64) -> MessageRef {
        MessageRef {
            topic: topic.to_owned(),
            sequence,
            log_time_nanos: stamp_ms * 1_000_000 + 500,
            publish_time_nanos: stamp_ms * 1_000_000,
        }
    }

    #[test]
    fn pairs_nearest_and_waits_for_later_joints() {
        let mut sync = ApproximateSync::new(20_000_000);
        assert!(sync.push_joint(msg("j", 0, 100)).is_empty());
        assert!(sync.push_joint(msg("j", 1, 110)).is_empty());
        // Image at 113 ms: 110 is nearer than 100, but 120 might be nearer still.
        assert!(sync.push_image(msg("i", 0, 113)).is_empty());
        assert!(sync.push_joint(msg("j", 2, 120)).is_empty());
        let decided = sync.push_joint(msg("j", 3, 133));
        assert_eq!(decided.len(), 1);
        assert_eq!(decided[0].joint.sequence, 1);
        assert_eq!(decided[0].skew_nanos, -3_000_000);
    }

    #[test]
    fn each_joint_is_used_once_and_far_images_stay_unpaired() {
        let mut sync = ApproximateSync::new(5_000_000);
        sync.push_joint(msg("j", 0, 100));
        sync.push_image(msg("i", 0, 101));
        sync.push_image(msg("i", 1, 102));
        sync.push_image(msg("i", 2, 200));
        let decided = sync.finish();
        assert_eq!(decided.len(), 1, "{decided:?}");
        assert_eq!(decided[0].image.sequence, 0);
        assert_eq!(sync.unpaired(), 2);
    }

    #[test]
    fn an_image_that_arrives_late_still_finds_its_joint_state() {
        let mut sync = ApproximateSync::new(20_000_000);
        // Joint states every 10 ms up to 1 s; the image stamped 500 ms
        // arrives after all of them.
        for i in 0..=100 {
            assert!(sync.push_joint(msg("j", i, u64::from(i) * 10)).is_empty());
        }
        let decided = sync.push_image(msg("i", 0, 503));
        assert_eq!(decided.len(), 1, "decided at once: later joints are in");
        assert_eq!(decided[0].joint.sequence, 50);
        assert_eq!(sync.unpaired(), 0);
        // The history stays bounded: joint states 2 s older than the
        // newest are gone.
        for i in 101..=400 {
            sync.push_joint(msg("j", i, u64::from(i) * 10));
        }
        assert!(sync.joints.len() <= 202, "{}", sync.joints.len());
    }

    #[test]
    fn a_stalled_joint_stream_does_not_hold_images_forever() {
        let mut sync = ApproximateSync::new(20_000_000);
        sync.push_joint(msg("j", 0, 0));
        let mut decided = 0;
        for i in 0..100 {
            decided += sync.push_image(msg("i", i, u64::from(i) * 33)).len();
        }
        assert!(decided >= 1);
        assert!(sync.images.len() <= MAX_PENDING_IMAGES + 1);
    }
}
