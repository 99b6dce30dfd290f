//! Known camera and robot set-ups: which topics of a recording hold the
//! camera's images, its calibration and the robot's joint states.
//!
//! A preset is recognised from a recording's topics ([`recognise`]) or named
//! with `--preset`; `--image-topic`, `--camera-info-topic` and
//! `--joint-topic` override what it picks.

use crate::bag::{Serialization, Topic};

/// `sensor_msgs/msg/Image`.
pub const IMAGE_TYPE: &str = "sensor_msgs/msg/Image";
/// `sensor_msgs/msg/CompressedImage`.
pub const COMPRESSED_IMAGE_TYPE: &str = "sensor_msgs/msg/CompressedImage";
/// `sensor_msgs/msg/CameraInfo`.
pub const CAMERA_INFO_TYPE: &str = "sensor_msgs/msg/CameraInfo";
/// `sensor_msgs/msg/JointState`.
pub const JOINT_STATE_TYPE: &str = "sensor_msgs/msg/JointState";

/// Baxter's joint states, with its short gripper-only messages between
/// the full ones (every preset's joint topic).
pub const BAXTER_JOINT_TOPIC: &str = "/robot/joint_states";

/// One known set-up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Preset {
    /// Its name for `--preset`.
    pub name: &'static str,
    /// What it is, for `--help` and messages.
    pub summary: &'static str,
    /// Raw image topics it may use, the preferred first; each one's
    /// `…/compressed` sibling is the compressed form.
    pub image_topics: &'static [&'static str],
    /// The calibration topic.
    pub camera_info_topic: &'static str,
    /// The joint-state topic.
    pub joint_topic: &'static str,
    /// The recording format it comes in, when it says (the ZED's ROS 1 and
    /// ROS 2 wrappers share topic names).
    pub serialization: Option<Serialization>,
}

/// Every known set-up, in the order [`recognise`] tries them.
pub const PRESETS: &[Preset] = &[
    Preset {
        name: "zed-ros2",
        summary: "ZED ROS 2 wrapper (zed_wrapper), left eye",
        image_topics: &["/zed/zed_node/left/image_rect_color"],
        camera_info_topic: "/zed/zed_node/left/camera_info",
        joint_topic: BAXTER_JOINT_TOPIC,
        serialization: Some(Serialization::Cdr),
    },
    Preset {
        name: "zed-ros1",
        summary: "ZED ROS 1 wrapper (zed-ros-wrapper 2.x and later), left eye",
        image_topics: &["/zed/zed_node/left/image_rect_color"],
        camera_info_topic: "/zed/zed_node/left/camera_info",
        joint_topic: BAXTER_JOINT_TOPIC,
        serialization: Some(Serialization::Ros1),
    },
    Preset {
        name: "zed-ros1-old",
        summary: "ZED ROS 1 wrapper before 2.x (topics under /zed/left), left eye",
        image_topics: &["/zed/left/image_rect_color"],
        camera_info_topic: "/zed/left/camera_info",
        joint_topic: BAXTER_JOINT_TOPIC,
        serialization: None,
    },
    Preset {
        name: "baxter-head",
        summary: "Baxter's own head camera",
        image_topics: &["/cameras/head_camera/image"],
        camera_info_topic: "/cameras/head_camera/camera_info",
        joint_topic: BAXTER_JOINT_TOPIC,
        serialization: None,
    },
    Preset {
        name: "baxter-left-hand",
        summary: "Baxter's left hand camera",
        image_topics: &["/cameras/left_hand_camera/image"],
        camera_info_topic: "/cameras/left_hand_camera/camera_info",
        joint_topic: BAXTER_JOINT_TOPIC,
        serialization: None,
    },
    Preset {
        name: "baxter-right-hand",
        summary: "Baxter's right hand camera",
        image_topics: &["/cameras/right_hand_camera/image"],
        camera_info_topic: "/cameras/right_hand_camera/camera_info",
        joint_topic: BAXTER_JOINT_TOPIC,
        serialization: None,
    },
];

/// The preset named `name`.
#[must_use]
pub fn named(name: &str) -> Option<&'static Preset> {
    PRESETS.iter().find(|p| p.name == name)
}

/// The names of every preset, for messages.
#[must_use]
pub fn names() -> String {
    PRESETS
        .iter()
        .map(|p| p.name)
        .collect::<Vec<_>>()
        .join(", ")
}

/// The compressed sibling of a raw image topic (`image_transport`'s
/// convention).
#[must_use]
pub fn compressed_topic(image_topic: &str) -> String {
    format!("{image_topic}/compressed")
}

/// The image topic `preset` finds among `topics`: a raw one first, then its
/// compressed sibling, in the preset's order.
#[must_use]
pub fn image_topic<'a>(preset: &Preset, topics: &'a [Topic]) -> Option<&'a Topic> {
    let find = |name: &str, type_name: &str| {
        topics
            .iter()
            .find(|t| t.name == name && t.type_name == type_name)
    };
    preset.image_topics.iter().find_map(|raw| {
        find(raw, IMAGE_TYPE).or_else(|| find(&compressed_topic(raw), COMPRESSED_IMAGE_TYPE))
    })
}

/// The first preset whose image topic is in `topics` (and whose recording
/// format matches, when it names one).
#[must_use]
pub fn recognise(topics: &[Topic]) -> Option<&'static Preset> {
    PRESETS.iter().find(|preset| {
        image_topic(preset, topics).is_some_and(|topic| {
            preset
                .serialization
                .is_none_or(|format| format == topic.serialization)
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn topic(name: &str, type_name: &str, serialization: Serialization) -> Topic {
        Topic {
            name: name.to_owned(),
            type_name: type_name.to_owned(),
            serialization,
            definition: String::new(),
            messages: None,
        }
    }

    #[test]
    fn the_zed_wrappers_are_told_apart_by_format() {
        let ros2 = [topic(
            "/zed/zed_node/left/image_rect_color",
            IMAGE_TYPE,
            Serialization::Cdr,
        )];
        assert_eq!(recognise(&ros2).map(|p| p.name), Some("zed-ros2"));
        let ros1 = [topic(
            "/zed/zed_node/left/image_rect_color",
            IMAGE_TYPE,
            Serialization::Ros1,
        )];
        assert_eq!(recognise(&ros1).map(|p| p.name), Some("zed-ros1"));
    }

    #[test]
    fn a_compressed_sibling_is_found_and_raw_is_preferred() {
        let compressed = [topic(
            "/cameras/head_camera/image/compressed",
            COMPRESSED_IMAGE_TYPE,
            Serialization::Ros1,
        )];
        let preset = recognise(&compressed).expect("recognised");
        assert_eq!(preset.name, "baxter-head");
        assert_eq!(
            image_topic(preset, &compressed).map(|t| t.name.as_str()),
            Some("/cameras/head_camera/image/compressed")
        );
        let both = [
            compressed[0].clone(),
            topic(
                "/cameras/head_camera/image",
                IMAGE_TYPE,
                Serialization::Ros1,
            ),
        ];
        assert_eq!(
            image_topic(preset, &both).map(|t| t.name.as_str()),
            Some("/cameras/head_camera/image")
        );
    }

    #[test]
    fn a_topic_of_the_wrong_type_is_not_an_image() {
        let wrong = [topic(
            "/zed/left/image_rect_color",
            "std_msgs/msg/String",
            Serialization::Ros1,
        )];
        assert_eq!(recognise(&wrong), None);
        assert_eq!(named("nope"), None);
        assert!(names().contains("baxter-head"));
    }
}
