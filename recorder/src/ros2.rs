//! ROS 2 over DDS (`ros2-client` / `RustDDS`, no ROS install): the participant
//! set-up shared by the simulator's publisher and the recorder, kept on
//! loopback unless the user widens discovery.

use std::net::{IpAddr, Ipv4Addr};

use ros2_client::dds::rustdds::{DomainParticipant, DomainParticipantBuilder};
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{
    Context, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher, QosProfile,
};
use serde::Serialize;

use crate::error::{Error, Result};

/// How far DDS discovery reaches.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DiscoveryRange {
    /// This machine only (127.0.0.1): the default.
    #[default]
    Localhost,
    /// Every network this machine is on (multicast discovery on the LAN).
    Subnet,
}

impl DiscoveryRange {
    /// Parses `ROS_AUTOMATIC_DISCOVERY_RANGE` (`LOCALHOST`, `SUBNET`; `OFF`
    /// and `SYSTEM_DEFAULT` keep discovery on this machine).
    #[must_use]
    pub fn from_ros_env(value: &str) -> Option<Self> {
        match value.trim().to_ascii_uppercase().as_str() {
            "SUBNET" => Some(Self::Subnet),
            "LOCALHOST" | "OFF" | "SYSTEM_DEFAULT" => Some(Self::Localhost),
            _ => None,
        }
    }
}

/// Reliability of a topic.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Reliability {
    /// Retransmit lost samples (what `ros2 bag record` asks for by default).
    #[default]
    Reliable,
    /// Never retransmit (what sensor drivers often offer).
    BestEffort,
}

/// DDS settings of a node.
#[derive(Debug, Clone)]
pub struct DdsOptions {
    /// `ROS_DOMAIN_ID`.
    pub domain_id: u16,
    /// How far discovery reaches.
    pub discovery: DiscoveryRange,
    /// Reliability of the topics.
    pub reliability: Reliability,
    /// History depth (samples kept per topic).
    pub depth: usize,
}

impl Default for DdsOptions {
    fn default() -> Self {
        Self {
            domain_id: 0,
            discovery: DiscoveryRange::Localhost,
            reliability: Reliability::Reliable,
            depth: 10,
        }
    }
}

impl DdsOptions {
    /// Defaults overridden by `ROS_DOMAIN_ID` and `ROS_AUTOMATIC_DISCOVERY_RANGE`.
    pub fn from_env() -> Result<Self> {
        let mut options = Self::default();
        if let Ok(id) = std::env::var("ROS_DOMAIN_ID") {
            options.domain_id = id
                .trim()
                .parse()
                .ok()
                .filter(|d| *d <= 232)
                .ok_or_else(|| {
                    Error::InvalidArgument(format!(
                        "ROS_DOMAIN_ID={id:?} is not a domain id (0..=232)"
                    ))
                })?;
        }
        if let Ok(range) = std::env::var("ROS_AUTOMATIC_DISCOVERY_RANGE") {
            options.discovery = DiscoveryRange::from_ros_env(&range).ok_or_else(|| {
                Error::InvalidArgument(format!(
                    "ROS_AUTOMATIC_DISCOVERY_RANGE={range:?} is not LOCALHOST, SUBNET, OFF or SYSTEM_DEFAULT"
                ))
            })?;
        }
        Ok(options)
    }

    /// The quality-of-service profile of these options.
    #[must_use]
    pub fn qos(&self) -> QosProfile {
        let profile = QosProfile::subscription_default()
            .durability(Durability::Volatile)
            .history(History::KeepLast { depth: self.depth });
        match self.reliability {
            Reliability::Reliable => profile.reliability_reliable(WhenFull::DEFAULT),
            Reliability::BestEffort => profile.reliability_best_effort(),
        }
    }
}

fn dds_error(what: &str, e: impl std::fmt::Display) -> Error {
    Error::InvalidArgument(format!("ROS 2 {what} failed: {e}"))
}

/// Receive buffer each participant asks the kernel for: about 150 ms of raw
/// 720p at 60 fps. Linux grants at most twice `net.core.rmem_max` (4 MiB
/// on many systems, so 8 MiB); raising that ceiling is what lets the request
/// through (docs/recording.md, "Recording large images over DDS").
pub const SOCKET_RECEIVE_BUFFER_BYTES: usize = 32 << 20;

/// A ROS 2 node on a participant restricted as `options` says.
pub fn node(name: &str, options: &DdsOptions) -> Result<Node> {
    node_and_participant(name, options).map(|(node, _)| node)
}

/// [`node`], with its DDS participant: what discovery found
/// ([`DomainParticipant::discovered_writers`]) and readers of topics
/// whose type is known only by name ([`crate::record::dds`]).
pub fn node_and_participant(name: &str, options: &DdsOptions) -> Result<(Node, DomainParticipant)> {
    let mut builder = DomainParticipantBuilder::new(options.domain_id)
        .socket_receive_buffer_size(SOCKET_RECEIVE_BUFFER_BYTES);
    if options.discovery == DiscoveryRange::Localhost {
        builder = builder.with_only_networks([IpAddr::V4(Ipv4Addr::LOCALHOST)]);
    }
    let participant = builder
        .build()
        .map_err(|e| dds_error("creating a DDS participant", e))?;
    let context = Context::from_domain_participant(participant.clone())
        .map_err(|e| dds_error("creating a context", e))?;
    let node_name =
        NodeName::new("/selfsense", name).map_err(|e| dds_error("naming the node", e))?;
    let node = context
        .new_node(node_name, NodeOptions::new().enable_rosout(false))
        .map_err(|e| dds_error("creating the node", e))?;
    Ok((node, participant))
}

/// The ROS 2 topic a DDS topic carries: `rt/a/b` → `/a/b`; `None` for
/// DDS topics that are not ROS topics (services `rq/`, `rr/`, DDS's own).
#[must_use]
pub fn ros_topic_of_dds(dds_topic: &str) -> Option<&str> {
    dds_topic
        .strip_prefix("rt")
        .filter(|t| t.len() > 1 && t.starts_with('/'))
}

/// The DDS topic of a ROS 2 topic: `/a/b` → `rt/a/b`.
#[must_use]
pub fn dds_topic_of_ros(topic: &str) -> String {
    format!("rt{topic}")
}

/// rosbag2's name of a DDS type: `std_msgs::msg::dds_::String_` →
/// `std_msgs/msg/String`; `None` for a type not named as ROS 2 names them.
#[must_use]
pub fn ros_type_of_dds(dds_type: &str) -> Option<String> {
    let parts: Vec<&str> = dds_type.split("::").collect();
    let [package, kind @ .., "dds_", name] = parts.as_slice() else {
        return None;
    };
    let name = name.strip_suffix('_')?;
    let valid = |s: &str| !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
    (valid(package) && valid(name) && !kind.is_empty() && kind.iter().all(|k| valid(k)))
        .then(|| format!("{package}/{}/{name}", kind.join("/")))
}

/// Splits `/a/b/c` into ROS namespace `/a/b` and base name `c`.
pub fn topic_name(topic: &str) -> Result<Name> {
    let (namespace, base) = topic
        .rsplit_once('/')
        .ok_or_else(|| Error::InvalidArgument(format!("topic {topic:?} must start with '/'")))?;
    let namespace = if namespace.is_empty() { "/" } else { namespace };
    Name::new(namespace, base).map_err(|e| dds_error(&format!("naming topic {topic}"), e))
}

/// `sensor_msgs/msg/Image` → DDS type name parts `("sensor_msgs", "Image")`.
#[must_use]
pub fn message_type(type_name: &str) -> MessageTypeName {
    let mut parts = type_name.split('/');
    let package = parts.next().unwrap_or_default();
    let name = parts.next_back().unwrap_or_default();
    MessageTypeName::new(package, name)
}

/// Runs `node`'s spinner on a thread named `thread`: it keeps the node's
/// matched-subscriber counts current, and stops when the node is dropped.
pub fn spin_in_background(node: &mut Node, thread: &str) -> Result<()> {
    let spinner = node
        .spinner()
        .map_err(|e| Error::InvalidArgument(format!("starting the ROS 2 node's spinner: {e:?}")))?;
    std::thread::Builder::new()
        .name(thread.into())
        .spawn(move || {
            if let Err(e) = futures::executor::block_on(spinner.spin()) {
                tracing::warn!("the ROS 2 node's spinner stopped: {e:?}");
            }
        })
        .map_err(|e| Error::InvalidArgument(format!("starting the spinner thread: {e}")))?;
    Ok(())
}

/// Waits for `future` on this thread for at most `timeout`: its output, or
/// `None` when the time ran out first.
pub fn block_on_for<F: std::future::Future>(
    future: F,
    timeout: std::time::Duration,
) -> Option<F::Output> {
    // No timer in `futures`: a thread that sleeps ends the wait.
    let (expired, expiry) = futures::channel::oneshot::channel::<()>();
    std::thread::spawn(move || {
        std::thread::sleep(timeout);
        let _ = expired.send(());
    });
    match futures::executor::block_on(futures::future::select(Box::pin(future), expiry)) {
        futures::future::Either::Left((output, _)) => Some(output),
        futures::future::Either::Right(_) => None,
    }
}

/// A publisher of `M` on `topic`.
pub fn publisher<M: Serialize + crate::ros2msg::RosMessage>(
    node: &mut Node,
    topic: &str,
    options: &DdsOptions,
) -> Result<Publisher<M>> {
    let qos = options.qos();
    let t = node
        .create_topic(&topic_name(topic)?, message_type(M::TYPE_NAME), &qos)
        .map_err(|e| dds_error(&format!("creating topic {topic}"), e))?;
    node.create_publisher::<M>(&t, Some(qos))
        .map_err(|e| dds_error(&format!("creating a publisher on {topic}"), e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn topic_names_split_into_namespace_and_base() {
        assert!(topic_name("/zed/zed_node/left/image_rect_color").is_ok());
        assert!(topic_name("/robot/joint_states").is_ok());
        assert!(topic_name("joint_states").is_err());
    }

    #[test]
    fn dds_names_map_to_ros_names() {
        assert_eq!(ros_topic_of_dds("rt/chatter"), Some("/chatter"));
        assert_eq!(
            ros_topic_of_dds("rt/robot/joint_states"),
            Some("/robot/joint_states")
        );
        assert_eq!(ros_topic_of_dds("rq/add_two_intsRequest"), None);
        assert_eq!(ros_topic_of_dds("DCPSParticipant"), None);
        assert_eq!(ros_topic_of_dds("rt/"), None);
        assert_eq!(dds_topic_of_ros("/chatter"), "rt/chatter");
        assert_eq!(
            ros_type_of_dds("std_msgs::msg::dds_::String_").as_deref(),
            Some("std_msgs/msg/String")
        );
        assert_eq!(
            ros_type_of_dds("geometry_msgs::msg::dds_::PoseStamped_").as_deref(),
            Some("geometry_msgs/msg/PoseStamped")
        );
        assert_eq!(ros_type_of_dds("MyPlainDdsType"), None);
        assert_eq!(ros_type_of_dds("std_msgs::msg::String"), None);
        assert_eq!(ros_type_of_dds("pkg::msg::dds_::Bad-Name_"), None);
    }

    #[test]
    fn discovery_range_follows_ros_conventions() {
        assert_eq!(
            DiscoveryRange::from_ros_env("subnet"),
            Some(DiscoveryRange::Subnet)
        );
        assert_eq!(
            DiscoveryRange::from_ros_env("LOCALHOST"),
            Some(DiscoveryRange::Localhost)
        );
        assert_eq!(DiscoveryRange::from_ros_env("everywhere"), None);
    }
}
