//! Recording the simulator in-process, without DDS.

use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::error::{Error, Result};
use crate::record::{Feeder, Incoming, Payload, RecordConfig, RecordSummary, Recording};
use crate::session::SessionDescription;
use crate::sim::source::{SimConfig, SimEvent, SimSource};
use crate::topics;

/// How fast the in-process simulator runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pace {
    /// As a robot would: each message when it would be received. A writer
    /// that cannot keep up drops messages, as it would live.
    RealTime,
    /// As fast as the writer takes messages; nothing is dropped (the
    /// simulator waits), stamps stay those of a real-time session.
    AsFastAsPossible,
}

fn topic(name: &str) -> Arc<str> {
    Arc::from(name)
}

/// The description a simulated session is recorded with: its scene and
/// class, a `source` entry naming the seeds, rate and size, and its rig by
/// name and SHA-256 (`rig`, `rig_sha256`: [`crate::sim::rig::Rig::meta`]).
#[must_use]
pub fn description(config: &SimConfig) -> SessionDescription {
    let mut description = SessionDescription::new(config.scene_name(), config.class);
    description.meta.extend(config.rig.meta());
    description.meta.insert(
        "source".to_owned(),
        format!(
            "sim seed={} layout={} fps={} {}x{}",
            config.seed, config.layout_seed, config.fps, config.width, config.height
        ),
    );
    description
}

/// Records `source` into `config.output` in this process: the simulator
/// feeds the recorder from a thread of its own until it ends or the
/// recording stops (`config.duration`, `config.max_samples`); returns what
/// was written.
pub fn record(source: SimSource, config: RecordConfig, pace: Pace) -> Result<RecordSummary> {
    let recording = Recording::start(config)?;
    let feeder = recording.feeder();
    let fed = std::thread::Builder::new()
        .name("sim-feed".to_owned())
        .spawn(move || feed(source, &feeder, pace))
        .map_err(|e| Error::io("starting the simulator's thread", "sim-feed", e))?;
    let fed = fed.join();
    let summary = recording.finish()?;
    match fed {
        Ok(result) => result.map(|()| summary),
        Err(_) => Err(Error::InvalidArgument(
            "the simulator's thread panicked".to_owned(),
        )),
    }
}

/// Feeds every event of `source` to the recorder until it ends or the
/// recording stops.
pub fn feed(source: SimSource, feeder: &Feeder, pace: Pace) -> Result<()> {
    let start_nanos = source.config().start_nanos;
    let wall_start = Instant::now();
    let (left, right) = (topic(topics::LEFT_IMAGE), topic(topics::RIGHT_IMAGE));
    let (left_info, right_info) = (
        topic(topics::LEFT_CAMERA_INFO),
        topic(topics::RIGHT_CAMERA_INFO),
    );
    let (joints, truth) = (topic(topics::JOINT_STATES), topic(topics::GROUND_TRUTH));
    let send = |incoming: Incoming| match pace {
        Pace::RealTime => feeder.offer(incoming),
        Pace::AsFastAsPossible => feeder.offer_waiting(incoming),
    };
    for event in source {
        if feeder.stopping() {
            break;
        }
        let receive_nanos = event.receive_nanos();
        if pace == Pace::RealTime {
            let due = wall_start + Duration::from_nanos(receive_nanos.saturating_sub(start_nanos));
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
        }
        let emit = |topic: &Arc<str>, payload: Payload| {
            send(Incoming {
                topic: Arc::clone(topic),
                receive_nanos,
                payload,
            });
        };
        match event {
            SimEvent::Joints(t) | SimEvent::Gripper(t) => {
                emit(&joints, Payload::JointState(t.message));
            }
            SimEvent::Frame(frame) => {
                let frame = *frame;
                emit(&left_info, Payload::CameraInfo(frame.left_info));
                emit(&left, Payload::Image(frame.left));
                if let Some(image) = frame.right {
                    emit(&right_info, Payload::CameraInfo(frame.right_info));
                    emit(&right, Payload::Image(image));
                }
                emit(&truth, Payload::GroundTruth(frame.ground_truth));
            }
        }
    }
    Ok(())
}
