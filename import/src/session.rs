//! A recording turned into a session, exactly as `selfsense record` writes
//! one: every message goes through the recorder's own writer thread
//! ([`selfsense_recorder::record::Recording`]), which pairs the camera's
//! images with full joint states by the same approximate-time rule and
//! tolerance, writes the sample table, and stores the statistics.
//!
//! ```text
//! Bag::read ──► per topic: ROS 1 → CDR (the connection's own definition)
//!                 camera topic     → Image / CompressedImage (decoded, checked)
//!                 joint topic      → JointState (decoded, checked against the robot)
//!                 camera_info      → CameraInfo (on the image topic's sibling)
//!                 everything else  → stored as it came, with its schema
//!           ──► Feeder::offer_waiting ──► session-writer ──► .NAME.PID.partial ──rename──► NAME
//! ```
//!
//! The recording is only read. The session is written under a temporary
//! name beside the output and renamed only when complete; on any error the
//! temporary file is removed and nothing is left at the output path.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use selfsense_recorder::record::{
    ForeignMessage, Incoming, Payload, RecordConfig, Recording, StatusSnapshot, StopReason,
};
use selfsense_recorder::ros2msg::{
    CameraInfo, CompressedImage, EncodedImage, Image, JointState, RosMessage,
};
use selfsense_recorder::session::{ForeignSchema, SessionDescription, WriterOptions};
use selfsense_recorder::topics;

use crate::bag::{Bag, Serialization, Topic};
use crate::error::{Error, Result};
use crate::presets::{self, Preset};
use crate::ros1::Ros1ToCdr;

/// What to import and how.
#[derive(Debug, Clone)]
pub struct ImportConfig {
    /// The session file to write (must not exist).
    pub output: PathBuf,
    /// Scene, class, note and free keys of the session.
    pub description: SessionDescription,
    /// A preset named with `--preset` (else recognised from the topics).
    pub preset: Option<String>,
    /// The camera topic (`sensor_msgs/Image` or `CompressedImage`), overriding the preset.
    pub image_topic: Option<String>,
    /// The calibration topic, overriding the preset.
    pub camera_info_topic: Option<String>,
    /// The joint-state topic, overriding the preset.
    pub joint_topic: Option<String>,
    /// Calibration to store when the recording has none.
    pub camera_info: Option<CameraInfo>,
    /// Joints a full joint state must name (the robot's movable joints).
    pub robot_joints: Vec<String>,
    /// Largest stamp difference between an image and its joint state.
    pub max_interval_nanos: u64,
    /// Leave out (and count) camera or joint messages that do not decode,
    /// instead of stopping at the first.
    pub skip_malformed: bool,
    /// Chunk compression and checksums of the session.
    pub writer: WriterOptions,
    /// Refuse to start, or stop, when the output's disk has less free space.
    pub min_free_bytes: u64,
}

impl ImportConfig {
    /// Defaults (those of `selfsense record`) for writing `output`.
    #[must_use]
    pub fn new(output: PathBuf, description: SessionDescription) -> Self {
        let record = RecordConfig::new(output.clone(), description.clone());
        Self {
            output,
            description,
            preset: None,
            image_topic: None,
            camera_info_topic: None,
            joint_topic: None,
            camera_info: None,
            robot_joints: topics::BAXTER_JOINT_NAMES
                .iter()
                .map(|&n| n.to_owned())
                .collect(),
            max_interval_nanos: record.max_interval_nanos,
            skip_malformed: false,
            writer: record.writer,
            min_free_bytes: record.min_free_bytes,
        }
    }
}

/// The topics an import uses.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Selection {
    /// The preset that chose them, if one did.
    pub preset: Option<&'static str>,
    /// The camera topic as the recording names it.
    pub image_topic: String,
    /// Whether its images are compressed.
    pub compressed: bool,
    /// The recording's calibration topic, when it has one.
    pub camera_info_topic: Option<String>,
    /// Where the session stores the calibration: beside the image topic,
    /// where every reader looks for it.
    pub stored_camera_info_topic: String,
    /// The joint-state topic.
    pub joint_topic: String,
}

/// What an import wrote.
#[derive(Debug, Clone)]
pub struct ImportReport {
    /// The session file.
    pub output: PathBuf,
    /// What the input was ("ROS 1 bag", …).
    pub format: &'static str,
    /// The topics it used.
    pub selection: Selection,
    /// Other topics, stored as they came.
    pub carried: Vec<String>,
    /// Whether the calibration came from the command line.
    pub camera_info_supplied: bool,
    /// Counts per topic, samples, unpaired images and skew.
    pub status: StatusSnapshot,
    /// Bytes of the input read.
    pub bytes_read: u64,
}

/// Picks the camera, calibration and joint topics of `bag` (see [`ImportConfig`]).
pub fn select(bag: &dyn Bag, config: &ImportConfig) -> Result<Selection> {
    let path = bag.path();
    let all = bag.topics();
    let preset: Option<&'static Preset> = match &config.preset {
        Some(name) => Some(presets::named(name).ok_or_else(|| {
            Error::input(
                path,
                format!(
                    "unknown preset {name:?}: use one of {} (or name the topics with --image-topic and --joint-topic)",
                    presets::names()
                ),
            )
        })?),
        None => presets::recognise(all),
    };
    let image = match (&config.image_topic, preset) {
        (Some(name), _) => {
            let topic = find(all, name).ok_or_else(|| {
                Error::input(
                    path,
                    format!(
                        "has no topic {name} (--image-topic); its image topics: {}",
                        listing(all, &[presets::IMAGE_TYPE, presets::COMPRESSED_IMAGE_TYPE])
                    ),
                )
            })?;
            if topic.type_name != presets::IMAGE_TYPE
                && topic.type_name != presets::COMPRESSED_IMAGE_TYPE
            {
                return Err(Error::input(
                    path,
                    format!(
                        "topic {name} carries {}, not sensor_msgs/Image or CompressedImage; pick the camera topic with --image-topic (image topics: {})",
                        topic.type_name,
                        listing(all, &[presets::IMAGE_TYPE, presets::COMPRESSED_IMAGE_TYPE])
                    ),
                ));
            }
            topic
        }
        (None, Some(preset)) => presets::image_topic(preset, all).ok_or_else(|| {
            Error::input(
                path,
                format!(
                    "has none of preset {}'s image topics ({}); its image topics: {}. Name one with --image-topic",
                    preset.name,
                    preset.image_topics.join(", "),
                    listing(all, &[presets::IMAGE_TYPE, presets::COMPRESSED_IMAGE_TYPE])
                ),
            )
        })?,
        (None, None) => {
            return Err(Error::input(
                path,
                format!(
                    "holds none of the known set-ups' camera topics ({}); its image topics: {}. Name the camera with --image-topic (and --joint-topic), or a set-up with --preset",
                    presets::names(),
                    listing(all, &[presets::IMAGE_TYPE, presets::COMPRESSED_IMAGE_TYPE])
                ),
            ));
        }
    };
    let joint_name = config
        .joint_topic
        .clone()
        .or_else(|| preset.map(|p| p.joint_topic.to_owned()))
        .unwrap_or_else(|| presets::BAXTER_JOINT_TOPIC.to_owned());
    match find(all, &joint_name) {
        Some(t) if t.type_name == presets::JOINT_STATE_TYPE => {}
        Some(t) => {
            return Err(Error::input(
                path,
                format!(
                    "topic {joint_name} carries {}, not sensor_msgs/JointState; pick the joint topic with --joint-topic (joint-state topics: {})",
                    t.type_name,
                    listing(all, &[presets::JOINT_STATE_TYPE])
                ),
            ));
        }
        None => {
            return Err(Error::input(
                path,
                format!(
                    "has no joint-state topic {joint_name}; name it with --joint-topic (joint-state topics: {})",
                    listing(all, &[presets::JOINT_STATE_TYPE])
                ),
            ));
        }
    }
    let compressed = image.type_name == presets::COMPRESSED_IMAGE_TYPE;
    let stored_camera_info_topic = topics::camera_info_topic(&image.name);
    let camera_info_topic = match &config.camera_info_topic {
        Some(name) => match find(all, name) {
            Some(t) if t.type_name == presets::CAMERA_INFO_TYPE => Some(name.clone()),
            Some(t) => {
                return Err(Error::input(
                    path,
                    format!(
                        "topic {name} carries {}, not sensor_msgs/CameraInfo (--camera-info-topic); calibration topics: {}",
                        t.type_name,
                        listing(all, &[presets::CAMERA_INFO_TYPE])
                    ),
                ));
            }
            None => {
                return Err(Error::input(
                    path,
                    format!(
                        "has no topic {name} (--camera-info-topic); calibration topics: {}",
                        listing(all, &[presets::CAMERA_INFO_TYPE])
                    ),
                ));
            }
        },
        None => [
            preset.map(|p| p.camera_info_topic.to_owned()),
            Some(stored_camera_info_topic.clone()),
        ]
        .into_iter()
        .flatten()
        .find(|name| find(all, name).is_some_and(|t| t.type_name == presets::CAMERA_INFO_TYPE)),
    };
    if camera_info_topic.is_none() && config.camera_info.is_none() {
        return Err(Error::input(
            path,
            format!(
                "has no camera calibration for {} (no sensor_msgs/CameraInfo on {stored_camera_info_topic}); give it with --camera-info FILE (a ROS camera calibration YAML) or --intrinsics FX,FY,CX,CY, or name the topic with --camera-info-topic",
                image.name
            ),
        ));
    }
    Ok(Selection {
        preset: preset.map(|p| p.name),
        image_topic: image.name.clone(),
        compressed,
        camera_info_topic,
        stored_camera_info_topic,
        joint_topic: joint_name,
    })
}

fn find<'a>(topics: &'a [Topic], name: &str) -> Option<&'a Topic> {
    topics.iter().find(|t| t.name == name)
}

fn listing(topics: &[Topic], types: &[&str]) -> String {
    let names: Vec<&str> = topics
        .iter()
        .filter(|t| types.contains(&t.type_name.as_str()))
        .map(|t| t.name.as_str())
        .collect();
    if names.is_empty() {
        "none".to_owned()
    } else {
        names.join(", ")
    }
}

/// What a topic becomes in the session.
enum Role {
    Camera,
    Joints,
    Calibration,
    Other(Arc<ForeignSchema>),
    /// Recomputed by the importer (a selfsense session's own samples).
    Dropped,
}

struct Route {
    role: Role,
    /// Set for a ROS 1 topic: turns its payloads into CDR.
    converter: Option<Ros1ToCdr>,
    /// The topic the session stores it on.
    stored: Arc<str>,
}

/// The schema a carried-over topic is stored with: its definition as the
/// source gave it (ROS 1 definitions rewritten for ROS 2), else ours for a
/// type we know, else empty.
fn foreign_schema(topic: &Topic, converter: Option<&Ros1ToCdr>) -> ForeignSchema {
    let data = match converter {
        Some(c) => c.ros2_schema(),
        None if !topic.definition.is_empty() => topic.definition.clone(),
        None => known_definition(&topic.type_name).unwrap_or_default(),
    };
    ForeignSchema {
        name: topic.type_name.clone(),
        encoding: "ros2msg".to_owned(),
        data: data.into_bytes(),
    }
}

fn known_definition(type_name: &str) -> Option<String> {
    Some(match type_name {
        Image::TYPE_NAME => Image::schema_text(),
        CompressedImage::TYPE_NAME => CompressedImage::schema_text(),
        CameraInfo::TYPE_NAME => CameraInfo::schema_text(),
        JointState::TYPE_NAME => JointState::schema_text(),
        _ => return None,
    })
}

/// `pkg/msg/Type` → `pkg/Type`.
fn ros1_type_name(ros2: &str) -> String {
    ros2.replacen("/msg/", "/", 1)
}

fn routes(bag: &dyn Bag, selection: &Selection) -> Result<Vec<Route>> {
    bag.topics()
        .iter()
        .map(|topic| {
            let converter = match topic.serialization {
                Serialization::Cdr => None,
                Serialization::Ros1 => Some(
                    Ros1ToCdr::new(&ros1_type_name(&topic.type_name), &topic.definition).map_err(
                        |e| {
                            Error::input(
                                bag.path(),
                                format!(
                                    "topic {}: its message definition ({}) cannot be read: {e}",
                                    topic.name, topic.type_name
                                ),
                            )
                        },
                    )?,
                ),
            };
            let (role, stored) = if topic.name == selection.image_topic {
                (Role::Camera, topic.name.clone())
            } else if topic.name == selection.joint_topic {
                (Role::Joints, topic.name.clone())
            } else if selection.camera_info_topic.as_deref() == Some(topic.name.as_str()) {
                (
                    Role::Calibration,
                    selection.stored_camera_info_topic.clone(),
                )
            } else if topic.name == topics::SAMPLES {
                (Role::Dropped, topic.name.clone())
            } else {
                let schema = Arc::new(foreign_schema(topic, converter.as_ref()));
                (Role::Other(schema), topic.name.clone())
            };
            Ok(Route {
                role,
                converter,
                stored: Arc::from(stored),
            })
        })
        .collect()
}

/// The temporary name the session is written under, beside `output`.
fn partial_path(output: &Path) -> PathBuf {
    let name = output.file_name().map_or_else(
        || "session.mcap".into(),
        |n| n.to_string_lossy().into_owned(),
    );
    output.with_file_name(format!(".{name}.{}.partial", std::process::id()))
}

/// Imports `bag` into a new session (see the module documentation);
/// `progress` is called with the input bytes read so far.
pub fn import(
    bag: &mut dyn Bag,
    config: &ImportConfig,
    progress: &mut dyn FnMut(u64),
) -> Result<ImportReport> {
    if config.output.exists() {
        return Err(Error::input(
            &config.output,
            "already exists: choose another output with -o, or move that file away first",
        ));
    }
    let selection = select(bag, config)?;
    let routes = routes(bag, &selection)?;
    let partial = partial_path(&config.output);
    let mut description = config.description.clone();
    description
        .meta
        .insert("source".to_owned(), "import".to_owned());
    description
        .meta
        .insert("import.format".to_owned(), bag.format().to_owned());
    if let Some(name) = bag.path().file_name() {
        description.meta.insert(
            "import.from".to_owned(),
            name.to_string_lossy().into_owned(),
        );
    }
    if let Some(preset) = selection.preset {
        description
            .meta
            .insert("import.preset".to_owned(), preset.to_owned());
    }
    if let Some(topic) = &selection.camera_info_topic
        && *topic != selection.stored_camera_info_topic
    {
        description
            .meta
            .insert("import.camera_info_topic".to_owned(), topic.clone());
    }
    let mut record = RecordConfig::new(partial.clone(), description);
    record.writer = config.writer.clone();
    record.sync_image_topic.clone_from(&selection.image_topic);
    record.joint_topic.clone_from(&selection.joint_topic);
    record.max_interval_nanos = config.max_interval_nanos;
    record.min_free_bytes = config.min_free_bytes;
    let recording = Recording::start(record)?;
    let feeder = recording.feeder();
    let wanted: Vec<bool> = routes
        .iter()
        .map(|r| !matches!(r.role, Role::Dropped))
        .collect();
    let mut state = Feed {
        path: bag.path().to_owned(),
        topics: bag.topics().to_vec(),
        routes: &routes,
        selection: &selection,
        config,
        feeder: &feeder,
        last_supplied_info: None,
        malformed: BTreeMap::new(),
        full_joint_states: 0,
    };
    let mut bytes_read = 0;
    let read = bag.read(&wanted, &mut |message| {
        bytes_read = message.bytes_read;
        progress(message.bytes_read);
        state.message(message.topic, message.log_time_nanos, message.data)
    });
    let full_joint_states = state.full_joint_states;
    drop(state);
    drop(feeder);
    if read.is_err() {
        recording.request_stop();
    }
    let summary = recording.finish();
    let outcome = read.and_then(|()| {
        let summary = summary?;
        match &summary.stop_reason {
            StopReason::SourceEnded
            | StopReason::Requested
            | StopReason::Duration
            | StopReason::MaxSamples => {}
            StopReason::LowDiskSpace { free_bytes } => {
                return Err(Error::input(
                    &config.output,
                    format!(
                        "stopped: the disk has {:.0} MB free, under --min-free-space; free some space and import again",
                        *free_bytes as f64 / 1e6
                    ),
                ));
            }
            StopReason::WriteFailed(why) => {
                return Err(Error::input(&config.output, format!("writing failed: {why}")));
            }
        }
        if full_joint_states == 0 {
            return Err(Error::input(
                bag.path(),
                format!(
                    "no joint state on {} names all of the robot's joints ({}); give the robot's description with --robot, or pick the topic with --joint-topic",
                    selection.joint_topic,
                    config.robot_joints.join(", ")
                ),
            ));
        }
        if summary.status.samples == 0 {
            return Err(Error::input(
                bag.path(),
                format!(
                    "no image on {} has a full joint state on {} within {:.0} ms of its stamp; check the topics, or raise --max-interval-ms",
                    selection.image_topic,
                    selection.joint_topic,
                    config.max_interval_nanos as f64 / 1e6
                ),
            ));
        }
        Ok(summary)
    });
    let summary = match outcome {
        Ok(summary) => summary,
        Err(e) => {
            remove_partial(&partial);
            return Err(e);
        }
    };
    if let Err(e) = publish(&partial, &config.output) {
        remove_partial(&partial);
        return Err(e);
    }
    let carried = routes
        .iter()
        .zip(bag.topics())
        .filter(|(r, _)| matches!(r.role, Role::Other(_)))
        .map(|(_, t)| t.name.clone())
        .collect();
    Ok(ImportReport {
        output: config.output.clone(),
        format: bag.format(),
        selection,
        carried,
        camera_info_supplied: config.camera_info.is_some(),
        status: summary.status,
        bytes_read,
    })
}

/// Removes the temporary file this import created (and nothing else).
fn remove_partial(partial: &Path) {
    if let Err(e) = std::fs::remove_file(partial)
        && e.kind() != std::io::ErrorKind::NotFound
    {
        tracing::warn!("could not remove {}: {e}", partial.display());
    }
}

/// Moves the finished file to its name, never over an existing file.
fn publish(partial: &Path, output: &Path) -> Result<()> {
    match std::fs::hard_link(partial, output) {
        Ok(()) => std::fs::remove_file(partial)
            .map_err(|e| Error::io("removing the temporary file", partial, e)),
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Err(Error::input(
            output,
            "appeared while importing: the import was kept out of it; choose another -o",
        )),
        Err(_) => {
            if output.exists() {
                return Err(Error::input(
                    output,
                    "appeared while importing: the import was kept out of it; choose another -o",
                ));
            }
            std::fs::rename(partial, output)
                .map_err(|e| Error::io("renaming the finished session to", output, e))
        }
    }
}

/// The per-message work of one import.
struct Feed<'a> {
    path: PathBuf,
    topics: Vec<Topic>,
    routes: &'a [Route],
    selection: &'a Selection,
    config: &'a ImportConfig,
    feeder: &'a selfsense_recorder::record::Feeder,
    /// Log time of the last calibration written from the command line.
    last_supplied_info: Option<u64>,
    malformed: BTreeMap<String, u64>,
    full_joint_states: u64,
}

impl Feed<'_> {
    fn message(&mut self, topic: usize, log_time_nanos: u64, data: &[u8]) -> Result<()> {
        let Some(route) = self.routes.get(topic) else {
            return Err(Error::input(
                &self.path,
                format!("a message names topic #{topic}, which the file does not list"),
            ));
        };
        let cdr: std::borrow::Cow<'_, [u8]> = match &route.converter {
            Some(converter) => match converter.convert(data) {
                Ok(bytes) => bytes.into(),
                Err(e) => return self.bad(topic, log_time_nanos, &e),
            },
            None => data.into(),
        };
        let payload = match &route.role {
            Role::Camera => {
                let decoded = if self.selection.compressed {
                    CompressedImage::from_cdr(&cdr).map(Payload::CompressedImage)
                } else {
                    // Kept in its CDR form: the pixels are copied at most
                    // once (out of the bag), never decoded and re-encoded.
                    EncodedImage::from_cdr(cdr.into_owned()).and_then(|image| {
                        image.validate()?;
                        Ok(Payload::EncodedImage(image))
                    })
                };
                match decoded {
                    Ok(payload) => {
                        self.supply_camera_info(&payload, log_time_nanos);
                        payload
                    }
                    Err(e) => return self.bad(topic, log_time_nanos, &e.to_string()),
                }
            }
            Role::Joints => match JointState::from_cdr(&cdr)
                .and_then(|joints| joints.validate().map(|()| joints))
            {
                Ok(joints) => {
                    self.check_joints(&joints)?;
                    Payload::JointState(joints)
                }
                Err(e) => return self.bad(topic, log_time_nanos, &e.to_string()),
            },
            Role::Calibration => match CameraInfo::from_cdr(&cdr) {
                Ok(info) => Payload::CameraInfo(info),
                Err(e) => return self.bad(topic, log_time_nanos, &e.to_string()),
            },
            Role::Other(schema) => Payload::Foreign(ForeignMessage {
                schema: Arc::clone(schema),
                cdr: cdr.into_owned(),
                publish_time_nanos: log_time_nanos,
            }),
            Role::Dropped => return Ok(()),
        };
        self.feeder.offer_waiting(Incoming {
            topic: Arc::clone(&route.stored),
            receive_nanos: log_time_nanos,
            payload,
        });
        Ok(())
    }

    /// A camera, joint or calibration message that does not decode: an
    /// error, or counted and left out with `--skip-malformed`.
    fn bad(&mut self, topic: usize, log_time_nanos: u64, why: &str) -> Result<()> {
        let name = self.topics.get(topic).map_or("?", |t| t.name.as_str());
        let carried = matches!(
            self.routes.get(topic).map(|r| &r.role),
            Some(Role::Other(_))
        );
        if self.config.skip_malformed || carried {
            *self.malformed.entry(name.to_owned()).or_default() += 1;
            self.feeder.malformed(name);
            return Ok(());
        }
        Err(Error::input(
            &self.path,
            format!(
                "topic {name}: the message recorded at {log_time_nanos} ns does not decode ({why}); nothing was written. --skip-malformed leaves such messages out and counts them"
            ),
        ))
    }

    /// Joint states must name the robot's joints (Baxter's short gripper
    /// messages between the full ones are fine).
    fn check_joints(&mut self, joints: &JointState) -> Result<()> {
        let robot = &self.config.robot_joints;
        let full = robot
            .iter()
            .all(|name| joints.name.iter().any(|n| n == name));
        if full {
            self.full_joint_states += 1;
            return Ok(());
        }
        if self.full_joint_states == 0 && joints.name.len() >= robot.len() {
            let missing: Vec<&str> = robot
                .iter()
                .filter(|name| !joints.name.contains(name))
                .map(String::as_str)
                .collect();
            return Err(Error::input(
                &self.path,
                format!(
                    "topic {}: joint states name {} joints but not the robot's {}; give the robot's description with --robot FILE, or pick the topic with --joint-topic",
                    self.selection.joint_topic,
                    joints.name.len(),
                    missing.join(", ")
                ),
            ));
        }
        Ok(())
    }

    /// Writes the command line's calibration beside the camera, once a
    /// second of log time, stamped like the image it precedes.
    fn supply_camera_info(&mut self, image: &Payload, log_time_nanos: u64) {
        let Some(info) = &self.config.camera_info else {
            return;
        };
        if self.selection.camera_info_topic.is_some()
            || self
                .last_supplied_info
                .is_some_and(|last| log_time_nanos.saturating_sub(last) < 1_000_000_000)
        {
            return;
        }
        let header = match image {
            Payload::Image(m) => m.header.clone(),
            Payload::EncodedImage(m) => m.header.clone(),
            Payload::CompressedImage(m) => m.header.clone(),
            _ => return,
        };
        let mut info = info.clone();
        if info.width == 0 || info.height == 0 {
            let Some((width, height)) = image_size(image) else {
                return;
            };
            info.width = width;
            info.height = height;
        }
        info.header = header;
        self.feeder.offer_waiting(Incoming {
            topic: Arc::from(self.selection.stored_camera_info_topic.as_str()),
            receive_nanos: log_time_nanos,
            payload: Payload::CameraInfo(info),
        });
        self.last_supplied_info = Some(log_time_nanos);
    }
}

/// An image's size: from its fields, or a compressed image's header.
fn image_size(image: &Payload) -> Option<(u32, u32)> {
    match image {
        Payload::Image(m) => Some((m.width, m.height)),
        Payload::EncodedImage(m) => Some((m.width, m.height)),
        Payload::CompressedImage(m) => image::ImageReader::new(std::io::Cursor::new(&m.data))
            .with_guessed_format()
            .ok()?
            .into_dimensions()
            .ok(),
        _ => None,
    }
}
