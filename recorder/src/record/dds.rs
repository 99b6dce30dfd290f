//! Recording from ROS 2: one subscription per topic, drained by a named
//! reader thread that never blocks on the writer.
//!
//! The typed topics ([`DdsTopics`]: images, camera models, joint states,
//! ground truth) are decoded and checked as they arrive. Any other topic
//! ([`ExtraTopics`]: named, or every one discovered) is subscribed once
//! DDS discovery finds a publisher on it, by the type name the publisher
//! announces, and stored as it came: the CDR bytes of each message
//! untouched behind a rebuilt encapsulation header
//! ([`Payload::Foreign`]). DDS discovery names a type but does not
//! describe it, so the schema holds selfsense's own definition when the
//! type is one selfsense knows (the types of [`crate::ros2msg`]) and no
//! definition otherwise (an empty schema encoding and data, which
//! `selfsense info` points out); readers that decode such a topic take
//! the definition from their own type store.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::sync::Arc;
use std::time::{Duration, Instant};

use ros2_client::Subscription;
use ros2_client::dds::rustdds::{
    self, DomainParticipant, QosPolicies, RTPSEntity as _, RepresentationIdentifier, TopicKind,
    no_key, policy,
};
use serde::de::DeserializeOwned;

use crate::error::{Error, Result};
use crate::record::{Feeder, ForeignMessage, Incoming, Payload};
use crate::ros2::{self, DdsOptions};
use crate::ros2msg::{
    CameraInfo, CompressedImage, EncodedImage, GroundTruth, Image, JointState, RosMessage,
    SyncedSample,
};
use crate::session::{ForeignSchema, unix_nanos_now};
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

/// Topics recorded as they arrive, whatever their type (`record --topic`,
/// `--all`, `--exclude`), beside the typed ones of [`DdsTopics`] (which
/// these never replace or filter).
#[derive(Debug, Clone, Default)]
pub struct ExtraTopics {
    /// Topics named by the user, subscribed once a publisher on each is
    /// discovered (its type comes from the publisher).
    pub named: Vec<String>,
    /// Every topic a publisher is discovered on, as rosbag2's `--all`
    /// does: hidden topics (a name part starting with `_`) are left out.
    pub all: bool,
    /// Topics left out of [`Self::named`] and [`Self::all`]: those this
    /// matches anywhere in their name, as rosbag2's `--exclude-regex` (anchor
    /// it with `^…$` to match whole names).
    pub exclude: Option<regex::Regex>,
}

impl ExtraTopics {
    /// Whether there is nothing to record beyond the typed topics.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.named.is_empty() && !self.all
    }

    /// Whether `topic` is one of these.
    #[must_use]
    pub fn wants(&self, topic: &str) -> bool {
        if self.exclude.as_ref().is_some_and(|r| r.is_match(topic)) {
            return false;
        }
        self.named.iter().any(|n| n == topic) || (self.all && !is_hidden(topic))
    }
}

/// Whether a part of `topic` starts with `_` (ROS 2's hidden topics).
fn is_hidden(topic: &str) -> bool {
    topic.split('/').any(|part| part.starts_with('_'))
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
    feed_with(options, wanted, &ExtraTopics::default(), feeder)
}

/// [`feed`], and `extra` topics stored as they come (see the module).
pub fn feed_with(
    options: &DdsOptions,
    wanted: &DdsTopics,
    extra: &ExtraTopics,
    feeder: &dyn MessageSink,
) -> Result<()> {
    for topic in &extra.named {
        ros2::topic_name(topic)?;
    }
    let (mut node, participant) = ros2::node_and_participant("selfsense_recorder", options)?;
    let typed: HashSet<&str> = wanted
        .images
        .iter()
        .chain(&wanted.compressed_images)
        .chain(&wanted.camera_infos)
        .chain([&wanted.joint_states])
        .chain(&wanted.ground_truth)
        .map(String::as_str)
        .collect();
    let mut foreign = (!extra.is_empty())
        .then(|| Discovered::new(participant, options.clone(), typed))
        .transpose()?;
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
        if let Some(foreign) = &mut foreign {
            foreign.discover(extra);
            taken += foreign.drain(feeder);
        }
        if taken == 0 {
            std::thread::sleep(Duration::from_micros(500));
        }
    }
    if let Some(foreign) = &foreign {
        for topic in &extra.named {
            let seen = foreign.readers.contains_key(topic.as_str())
                || foreign.typed.contains(topic.as_str())
                || foreign.refused.contains(topic.as_str());
            if extra.wants(topic) && !seen {
                tracing::warn!(
                    "--topic {topic}: no publisher was discovered on it, so nothing of it was recorded; check the name with `ros2 topic list`"
                );
            }
        }
    }
    Ok(())
}

/// How often discovery is asked for new publishers.
const DISCOVERY_INTERVAL: Duration = Duration::from_millis(200);

/// The extra topics: what discovery found, and a raw reader per topic
/// subscribed so far.
struct Discovered {
    participant: DomainParticipant,
    subscriber: rustdds::Subscriber,
    options: DdsOptions,
    /// The typed topics, never subscribed again here.
    typed: HashSet<String>,
    readers: BTreeMap<String, RawReader>,
    /// Topics that could not be subscribed (a type not named as ROS names
    /// them, a refused reader), each warned about once.
    refused: HashSet<String>,
    next_look: Instant,
}

/// What the publishers discovered on one topic offer.
struct Offered {
    dds_type: String,
    /// Some publisher sends best effort (a reliable reader would not match it).
    best_effort: bool,
    /// Every publisher keeps its last messages for late joiners
    /// (`/tf_static`, `/robot_description`).
    transient_local: bool,
}

impl Discovered {
    fn new(
        participant: DomainParticipant,
        options: DdsOptions,
        typed: HashSet<&str>,
    ) -> Result<Self> {
        let subscriber = participant
            .create_subscriber(&QosPolicies::qos_none())
            .map_err(|e| {
                Error::InvalidArgument(format!("ROS 2 creating a DDS subscriber failed: {e}"))
            })?;
        Ok(Self {
            participant,
            subscriber,
            options,
            typed: typed.into_iter().map(str::to_owned).collect(),
            readers: BTreeMap::new(),
            refused: HashSet::new(),
            next_look: Instant::now(),
        })
    }

    /// Subscribes to the wanted topics that publishers have appeared on
    /// since the last look (at most every [`DISCOVERY_INTERVAL`]).
    fn discover(&mut self, extra: &ExtraTopics) {
        let now = Instant::now();
        if now < self.next_look {
            return;
        }
        self.next_look = now + DISCOVERY_INTERVAL;
        let own = self.participant.guid().prefix;
        let mut offered: BTreeMap<String, Offered> = BTreeMap::new();
        for writer in self.participant.discovered_writers() {
            if writer.writer_proxy.remote_writer_guid.prefix == own {
                continue;
            }
            let data = &writer.publication_topic_data;
            let Some(topic) = ros2::ros_topic_of_dds(&data.topic_name) else {
                continue;
            };
            if self.typed.contains(topic)
                || self.readers.contains_key(topic)
                || self.refused.contains(topic)
                || !extra.wants(topic)
            {
                continue;
            }
            let best_effort = matches!(data.reliability, Some(policy::Reliability::BestEffort));
            let transient_local = matches!(
                data.durability,
                Some(
                    policy::Durability::TransientLocal
                        | policy::Durability::Transient
                        | policy::Durability::Persistent
                )
            );
            let entry = offered.entry(topic.to_owned()).or_insert_with(|| Offered {
                dds_type: data.type_name.clone(),
                best_effort,
                transient_local,
            });
            entry.best_effort |= best_effort;
            entry.transient_local &= transient_local;
        }
        for (topic, offer) in offered {
            match self.subscribe(&topic, &offer) {
                Ok(reader) => {
                    tracing::info!("recording {topic} ({}) as it comes", reader.schema.name);
                    self.readers.insert(topic, reader);
                }
                Err(why) => {
                    tracing::warn!("not recording {topic}: {why}");
                    self.refused.insert(topic);
                }
            }
        }
    }

    fn subscribe(&self, topic: &str, offer: &Offered) -> std::result::Result<RawReader, String> {
        let type_name = ros2::ros_type_of_dds(&offer.dds_type).ok_or_else(|| {
            format!(
                "its DDS type {:?} is not named as ROS 2 names message types (pkg::msg::dds_::Type_)",
                offer.dds_type
            )
        })?;
        let mut profile = self.options.qos();
        if offer.best_effort {
            profile = profile.reliability_best_effort();
        }
        if offer.transient_local {
            profile = profile.durability(ros2_client::qos::Durability::TransientLocal);
        }
        let qos = QosPolicies::from(&profile);
        let dds_topic = self
            .participant
            .create_topic(
                ros2::dds_topic_of_ros(topic),
                offer.dds_type.clone(),
                &qos,
                TopicKind::NoKey,
            )
            .map_err(|e| format!("creating its DDS topic failed: {e}"))?;
        let reader = self
            .subscriber
            .create_simple_datareader_no_key::<RawCdr, RawCdrAdapter>(&dds_topic, Some(qos))
            .map_err(|e| format!("subscribing failed: {e}"))?;
        let known = known_definition(&type_name);
        Ok(RawReader {
            topic: Arc::from(topic),
            reader,
            stamped: known.is_some(),
            schema: Arc::new(ForeignSchema {
                name: type_name,
                encoding: if known.is_some() {
                    "ros2msg".to_owned()
                } else {
                    String::new()
                },
                data: known.unwrap_or_default().into_bytes(),
            }),
            sequences: SequenceGaps::default(),
        })
    }

    fn drain(&mut self, feeder: &dyn MessageSink) -> usize {
        self.readers.values_mut().map(|r| r.drain(feeder)).sum()
    }
}

/// selfsense's own definition of `type_name`, when it is a type selfsense
/// knows (each of them starts with a `std_msgs/Header`).
fn known_definition(type_name: &str) -> Option<String> {
    Some(match type_name {
        t if t == <Image as RosMessage>::TYPE_NAME => Image::schema_text(),
        t if t == <CompressedImage as RosMessage>::TYPE_NAME => CompressedImage::schema_text(),
        t if t == <CameraInfo as RosMessage>::TYPE_NAME => CameraInfo::schema_text(),
        t if t == <JointState as RosMessage>::TYPE_NAME => JointState::schema_text(),
        t if t == <GroundTruth as RosMessage>::TYPE_NAME => GroundTruth::schema_text(),
        t if t == <SyncedSample as RosMessage>::TYPE_NAME => SyncedSample::schema_text(),
        _ => return None,
    })
}

/// A reader of one extra topic, handing each message on as it came.
struct RawReader {
    topic: Arc<str>,
    reader: no_key::SimpleDataReader<RawCdr, RawCdrAdapter>,
    schema: Arc<ForeignSchema>,
    /// The type starts with a `std_msgs/Header`, whose stamp is the
    /// publish time; otherwise the receive time is.
    stamped: bool,
    sequences: SequenceGaps,
}

impl RawReader {
    /// Takes every waiting message; returns how many.
    fn drain(&mut self, feeder: &dyn MessageSink) -> usize {
        self.reader.drain_read_notifications();
        let mut n = 0;
        loop {
            match self.reader.try_take_one() {
                Ok(Some(change)) => {
                    let skipped = self.sequences.note(
                        ros2_client::Gid::from(change.writer_guid),
                        i64::from(change.sequence_number),
                    );
                    if skipped > 0 {
                        feeder.lost(&self.topic, skipped);
                    }
                    let receive_nanos = unix_nanos_now();
                    let cdr = change.into_value().0;
                    let publish_time_nanos = if self.stamped {
                        header_stamp_nanos(&cdr).unwrap_or(receive_nanos)
                    } else {
                        receive_nanos
                    };
                    feeder.offer(Incoming {
                        topic: Arc::clone(&self.topic),
                        receive_nanos,
                        payload: Payload::Foreign(ForeignMessage {
                            schema: Arc::clone(&self.schema),
                            cdr,
                            publish_time_nanos,
                        }),
                    });
                    n += 1;
                }
                Ok(None) => return n,
                Err(_) => {
                    // An encoding other than plain CDR: counted, skipped.
                    feeder.malformed(&self.topic);
                    return n + 1;
                }
            }
        }
    }
}

/// The stamp of the `std_msgs/Header` a CDR payload starts with (its
/// first eight bytes after the encapsulation header: seconds as an `int32`,
/// nanoseconds as a `uint32`); `None` when too short or before 1970.
fn header_stamp_nanos(cdr: &[u8]) -> Option<u64> {
    let little = match cdr.get(..2)? {
        [0x00, 0x01] => true,
        [0x00, 0x00] => false,
        _ => return None,
    };
    let word = |at: usize| -> Option<[u8; 4]> { cdr.get(at..at + 4)?.try_into().ok() };
    let (sec, nanosec) = if little {
        (i32::from_le_bytes(word(4)?), u32::from_le_bytes(word(8)?))
    } else {
        (i32::from_be_bytes(word(4)?), u32::from_be_bytes(word(8)?))
    };
    let sec = u64::try_from(sec).ok()?;
    Some(sec * 1_000_000_000 + u64::from(nanosec))
}

/// A message exactly as it arrived: its encapsulation header (plain CDR,
/// little- or big-endian, options zero) and the bytes behind it.
struct RawCdr(Vec<u8>);

/// Hands the payload bytes `RustDDS` received over untouched.
struct RawCdrAdapter;

/// The encapsulations a raw reader takes: plain CDR, as ROS 2 sends.
const RAW_ENCODINGS: [RepresentationIdentifier; 2] = [
    RepresentationIdentifier::CDR_LE,
    RepresentationIdentifier::CDR_BE,
];

impl no_key::DeserializerAdapter<RawCdr> for RawCdrAdapter {
    type Error = std::convert::Infallible;
    type Decoded = RawCdr;

    fn supported_encodings() -> &'static [RepresentationIdentifier] {
        &RAW_ENCODINGS
    }

    fn transform_decoded(decoded: RawCdr) -> RawCdr {
        decoded
    }
}

impl no_key::DefaultDecoder<RawCdr> for RawCdrAdapter {
    type Decoder = RawCdrDecoder;
    const DECODER: Self::Decoder = RawCdrDecoder;
}

/// See [`RawCdrAdapter`].
#[derive(Clone)]
struct RawCdrDecoder;

impl no_key::Decode<'_, RawCdr> for RawCdrDecoder {
    type Error = std::convert::Infallible;

    fn decode_bytes(
        self,
        input_bytes: &[u8],
        encoding: RepresentationIdentifier,
    ) -> std::result::Result<RawCdr, Self::Error> {
        let mut cdr = Vec::with_capacity(4 + input_bytes.len());
        cdr.extend_from_slice(&encoding.to_bytes());
        // RustDDS does not pass on the options; ROS 2's plain CDR has none.
        cdr.extend_from_slice(&[0, 0]);
        cdr.extend_from_slice(input_bytes);
        Ok(RawCdr(cdr))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extra_topics_follow_rosbag2s_selection() {
        let extra = ExtraTopics {
            named: vec!["/chatter".to_owned()],
            all: false,
            exclude: None,
        };
        assert!(extra.wants("/chatter"));
        assert!(!extra.wants("/other"));
        let all = ExtraTopics {
            named: Vec::new(),
            all: true,
            exclude: Some(regex::Regex::new("^/tf").unwrap()),
        };
        assert!(all.wants("/odom"));
        assert!(!all.wants("/tf") && !all.wants("/tf_static"), "excluded");
        assert!(!all.wants("/_hidden/thing"), "hidden topics are left out");
        assert!(ExtraTopics::default().is_empty());
    }

    #[test]
    fn header_stamps_are_read_in_the_payloads_byte_order() {
        let header = crate::ros2msg::Header::new(1_700_000_000_123_456_789, "frame");
        let joints = JointState {
            header,
            name: Vec::new(),
            position: Vec::new(),
            velocity: Vec::new(),
            effort: Vec::new(),
        };
        let cdr = joints.to_cdr();
        assert_eq!(header_stamp_nanos(&cdr), Some(1_700_000_000_123_456_789));
        let mut big = vec![0x00, 0x00, 0, 0];
        big.extend_from_slice(&2_i32.to_be_bytes());
        big.extend_from_slice(&5_u32.to_be_bytes());
        assert_eq!(header_stamp_nanos(&big), Some(2_000_000_005));
        assert_eq!(header_stamp_nanos(&cdr[..7]), None, "too short");
        let mut before_1970 = cdr.clone();
        before_1970[4..8].copy_from_slice(&(-1_i32).to_le_bytes());
        assert_eq!(header_stamp_nanos(&before_1970), None);
    }

    #[test]
    fn raw_payloads_keep_their_bytes_behind_a_rebuilt_header() {
        use no_key::Decode as _;
        let body = [1_u8, 2, 3, 4, 5];
        let RawCdr(le) = RawCdrDecoder
            .decode_bytes(&body, RepresentationIdentifier::CDR_LE)
            .unwrap();
        assert_eq!(le, [0, 1, 0, 0, 1, 2, 3, 4, 5]);
        let RawCdr(be) = RawCdrDecoder
            .decode_bytes(&body, RepresentationIdentifier::CDR_BE)
            .unwrap();
        assert_eq!(&be[..4], &[0, 0, 0, 0]);
        assert_eq!(known_definition("std_msgs/msg/String"), None);
        assert!(
            known_definition(<JointState as RosMessage>::TYPE_NAME)
                .unwrap()
                .contains("MSG: std_msgs/Header")
        );
    }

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
