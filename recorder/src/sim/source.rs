//! The simulated robot as a stream of timed messages, in the order a
//! subscriber would receive them: joint states at 100 Hz, gripper-only
//! joint states, and camera frames (both eyes, camera info, ground truth).

use crate::error::{Error, Result};
use crate::ros2msg::{CameraInfo, GroundTruth, Header, Image, JointState};
use crate::session::SessionClass;
use crate::sim::camera;
use crate::sim::motion::{ArmState, Goal, GoalSampler, Segment, Side};
use crate::sim::render::{CYLINDER_SEGMENTS, FrameLook, Renderer};
use crate::sim::rig::{JudgedBy, Rig};
use crate::sim::scene::{Scene, SceneDescription, SceneKind};
use crate::sim::shadow::ShadowCaster;
use crate::topics;
use selfsense_body::camera::{CameraModel, Eye};
use selfsense_body::math::{Pose, Vec3};
use selfsense_body::meshes::{RobotLook, look_shapes};
use selfsense_body::probe::{RobotProbe, visible_fractions};
use selfsense_body::rng::Rng;
use selfsense_body::robot::{ARM_JOINT_SUFFIXES, Part, RobotModel};

/// Settings of a simulated session.
#[derive(Debug, Clone)]
pub struct SimConfig {
    /// Which of the paper's scenes (unless `scene_file` is given).
    pub scene: SceneKind,
    /// A scene read from a file (`--scene-file`), placed instead of `scene`.
    pub scene_file: Option<std::sync::Arc<SceneDescription>>,
    /// The robot and the camera on it; the built-in Baxter and ZED when `None`.
    pub setup: Option<std::sync::Arc<selfsense_body::Setup>>,
    /// Where the arms go: in view, out of view, or both.
    pub class: SessionClass,
    /// Motion, timing and sensor noise follow from this.
    pub seed: u64,
    /// The scene's layout: furniture jitter, optional objects, clutter and
    /// light. Sessions recorded in one scene share it unless it is changed,
    /// as a real place looks the same from one recording to the next (a
    /// layout that followed the session seed would let a network tell self
    /// sessions from environment sessions by their clutter alone).
    pub layout_seed: u64,
    /// Camera frame rate.
    pub fps: u32,
    /// Length of the session.
    pub duration_secs: f64,
    /// Image size (the ZED's intrinsics are scaled to it).
    pub width: u32,
    /// Image size.
    pub height: u32,
    /// Render the right eye as well.
    pub stereo: bool,
    /// Stamp of the session's start.
    pub start_nanos: u64,
    /// Visible robot fraction from which a frame counts as *self*.
    pub self_visible_fraction: f64,
    /// How the simulated robot and camera differ from what the labeller
    /// assumes: the camera's true mount, clocks, encoder noise, exposure,
    /// motion blur, JPEG and shadows ([`Rig`]); the ideal rig by default.
    pub rig: std::sync::Arc<Rig>,
    /// How the robot is drawn: Baxter's visual meshes or the robot model's
    /// primitives. The ground truth counts the pixels of what is drawn; the
    /// labeller projects the primitives whichever look is drawn.
    pub look: RobotLook,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            scene: SceneKind::FrontComputers,
            scene_file: None,
            setup: None,
            class: SessionClass::SelfInView,
            seed: 0,
            layout_seed: 0,
            fps: 30,
            duration_secs: 10.0,
            width: 1280,
            height: 720,
            stereo: true,
            start_nanos: 1_700_000_000_000_000_000,
            self_visible_fraction: DEFAULT_SELF_VISIBLE_FRACTION,
            rig: std::sync::Arc::new(Rig::ideal()),
            look: RobotLook::Primitives,
        }
    }
}

impl SimConfig {
    /// The name of the scene simulated: the scene file's, else the built-in one's.
    #[must_use]
    pub fn scene_name(&self) -> &str {
        self.scene_file
            .as_ref()
            .map_or_else(|| self.scene.name(), |d| d.name())
    }
}

pub use selfsense_body::probe::DEFAULT_SELF_VISIBLE_FRACTION;

/// Joint-state rate, as Baxter publishes.
pub const JOINT_RATE_HZ: u64 = 100;
/// Rate of each gripper's short joint-state messages.
pub const GRIPPER_RATE_HZ: u64 = 10;
/// Comfortable joint speed for goal-to-goal moves.
const MOVE_SPEED_RAD_PER_SEC: f64 = 0.45;
/// Apparent inertia of each arm joint about its axis, kg m², for the effort model.
const JOINT_INERTIA: [f64; 7] = [2.0, 2.5, 0.8, 0.9, 0.1, 0.12, 0.03];

/// A message with the time a subscriber receives it.
#[derive(Debug, Clone)]
pub struct Timed<T> {
    /// Receive time (the MCAP log time).
    pub receive_nanos: u64,
    /// The message.
    pub message: T,
}

/// One camera frame and everything published with it.
#[derive(Debug, Clone)]
pub struct SimFrame {
    /// Frame number in the session.
    pub index: u64,
    /// When the camera says it captured the frame: its header stamp (the
    /// rig's camera clock may put it off the true instant).
    pub capture_nanos: u64,
    /// When the frame was truly captured: the instant its ground truth,
    /// and the middle of its exposure, are at.
    pub true_capture_nanos: u64,
    /// When it reaches the subscriber.
    pub receive_nanos: u64,
    /// Left eye image (`bgra8`).
    pub left: Image,
    /// Right eye image, when stereo.
    pub right: Option<Image>,
    /// Calibration of the left eye.
    pub left_info: CameraInfo,
    /// Calibration of the right eye.
    pub right_info: CameraInfo,
    /// What the left eye shows of the robot.
    pub ground_truth: GroundTruth,
}

/// What the simulator emits.
#[derive(Debug, Clone)]
pub enum SimEvent {
    /// Full 17-joint state.
    Joints(Timed<JointState>),
    /// A gripper's short joint state (same topic).
    Gripper(Timed<JointState>),
    /// A camera frame.
    Frame(Box<SimFrame>),
}

impl SimEvent {
    /// Receive time of the event.
    #[must_use]
    pub fn receive_nanos(&self) -> u64 {
        match self {
            Self::Joints(t) | Self::Gripper(t) => t.receive_nanos,
            Self::Frame(f) => f.receive_nanos,
        }
    }
}

/// The simulated Baxter + ZED, as an iterator of [`SimEvent`]s in receive order.
pub struct SimSource {
    config: SimConfig,
    robot: RobotModel,
    camera: CameraModel,
    renderer: Renderer,
    segments: Vec<Segment>,
    arm_joints: [[usize; 7]; 2],
    /// The fingers' joints, where the robot has them.
    finger_joints: [[Option<usize>; 2]; 2],
    published: Vec<(String, Option<(usize, usize)>)>,
    next_joint: u64,
    next_gripper: u64,
    next_frame: u64,
    /// The next frame's true capture instant, stamp and receive time.
    frame_times: Option<(u64, u64, u64)>,
    exposure_drift: f32,
    session_gain: f32,
    /// The white balance's drift of the red and blue gains.
    white_balance_drift: [f32; 2],
    /// The arms' shadows, when the rig casts them.
    shadows: Option<ShadowCaster>,
    /// This frame's shadowed pixels, per eye.
    shadowed: [Vec<(u32, f32)>; 2],
    end_nanos: u64,
}

impl SimSource {
    /// Builds the scene, renders its background, and plans the arm motion.
    pub fn new(config: SimConfig) -> Result<Self> {
        if !(1..=120).contains(&config.fps) {
            return Err(Error::InvalidArgument(format!(
                "fps {} is out of range: use 15, 30 or 60",
                config.fps
            )));
        }
        if config.width < 16 || config.height < 16 || config.width > 4096 || config.height > 4096 {
            return Err(Error::InvalidArgument(format!(
                "image size {}x{} is out of range (16..4096 per side)",
                config.width, config.height
            )));
        }
        if !config.duration_secs.is_finite() || config.duration_secs <= 0.0 {
            return Err(Error::InvalidArgument(
                "duration must be positive".to_owned(),
            ));
        }
        let (robot, camera) = match &config.setup {
            Some(setup) => (setup.robot.clone(), setup.camera.clone()),
            None => (RobotModel::baxter()?, CameraModel::zed()?),
        };
        // The renderer sees through the rig's true mount, as a real camera
        // does, and what is recorded about the camera (its info) goes by
        // the nominal one. The motion is planned by what the rig's
        // operator judges the view by: the nominal model, or what the
        // camera shows.
        let nominal = camera.scaled(config.width, config.height);
        let camera = config.rig.true_camera(&nominal);
        let scene = match &config.scene_file {
            Some(description) => Scene::place(description, config.layout_seed)?,
            None => Scene::build(config.scene, config.layout_seed)?,
        };
        let shapes = look_shapes(&robot, config.look, CYLINDER_SEGMENTS)?;
        let renderer = Renderer::with_shapes(&robot, &camera, &scene, shapes, config.seed)?;
        let rest = robot.forward(&robot.zero_positions());
        let (judged, probe) = match config.rig.operator.judges_view_by {
            JudgedBy::Model => (&nominal, RobotProbe::new(&robot, &nominal)),
            JudgedBy::Camera => (
                &camera,
                RobotProbe::with_shapes(
                    &camera,
                    RobotProbe::WIDTH,
                    look_shapes(&robot, config.look, RobotProbe::SEGMENTS)?,
                ),
            ),
        };
        let judged_from_base = judged.base_from_eye(&robot, &rest, Eye::Left)?.inverse();
        let segments = plan(&robot, judged, judged_from_base, probe, &config);
        let camera = nominal;
        let shadows = (config.rig.shadows.strength > 0.0)
            .then(|| renderer.shadow_caster(config.rig.shadows.strength));
        let joint = |name: &str| {
            robot.joint(name).ok_or_else(|| Error::Asset {
                name: "robot description".to_owned(),
                problem: format!("no joint {name}"),
            })
        };
        let mut arm_joints = [[0; 7]; 2];
        let mut finger_joints = [[None; 2]; 2];
        for (i, side) in [Side::Left, Side::Right].into_iter().enumerate() {
            for (k, suffix) in ARM_JOINT_SUFFIXES.iter().enumerate() {
                arm_joints[i][k] = joint(&format!("{}_{suffix}", side.prefix()))?;
            }
            for (k, finger) in ["l", "r"].iter().enumerate() {
                finger_joints[i][k] = robot.joint(&format!(
                    "{}_gripper_{finger}_finger_joint",
                    side.gripper_prefix()
                ));
            }
        }
        // Where each published name's value comes from: (arm, joint) or a fixed zero.
        let published = topics::BAXTER_JOINT_NAMES
            .iter()
            .map(|name| {
                let source =
                    [Side::Left, Side::Right]
                        .into_iter()
                        .enumerate()
                        .find_map(|(i, side)| {
                            let suffix = name.strip_prefix(side.prefix())?.strip_prefix('_')?;
                            ARM_JOINT_SUFFIXES
                                .iter()
                                .position(|s| *s == suffix)
                                .map(|k| (i, k))
                        });
                ((*name).to_owned(), source)
            })
            .collect();
        let mut rng = Rng::new(config.seed, 0xE8_9051);
        let end_nanos = config.start_nanos + (config.duration_secs * 1e9) as u64;
        Ok(Self {
            session_gain: rng.range(
                config.rig.exposure.session_gain[0],
                config.rig.exposure.session_gain[1],
            ) as f32,
            robot,
            camera,
            renderer,
            segments,
            arm_joints,
            finger_joints,
            published,
            next_joint: 0,
            next_gripper: 0,
            next_frame: 0,
            frame_times: None,
            exposure_drift: 0.0,
            white_balance_drift: [0.0; 2],
            shadows,
            shadowed: [Vec::new(), Vec::new()],
            end_nanos,
            config,
        })
    }

    /// The settings.
    #[must_use]
    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// The robot model.
    #[must_use]
    pub fn robot(&self) -> &RobotModel {
        &self.robot
    }

    /// The camera, at the configured resolution.
    #[must_use]
    pub fn camera(&self) -> &CameraModel {
        &self.camera
    }

    /// The planned motion.
    #[must_use]
    pub fn segments(&self) -> &[Segment] {
        &self.segments
    }

    /// Arm state at `t_secs` after the start.
    #[must_use]
    pub fn arm_state(&self, t_secs: f64) -> ArmState {
        let i = self.segments.partition_point(|s| s.end_secs() <= t_secs);
        let segment = self
            .segments
            .get(i)
            .or(self.segments.last())
            .expect("plan has segments");
        segment.state(t_secs)
    }

    /// The full joint vector of the model at `t_secs`.
    #[must_use]
    pub fn model_positions(&self, t_secs: f64) -> Vec<f64> {
        let state = self.arm_state(t_secs);
        self.positions_of(&state)
    }

    fn positions_of(&self, state: &ArmState) -> Vec<f64> {
        let mut q = self.robot.zero_positions();
        for arm in 0..2 {
            for k in 0..7 {
                q[self.arm_joints[arm][k]] = state.q[arm][k];
            }
            let travel = 0.020_833 * state.open[arm];
            for (finger, sign) in self.finger_joints[arm].iter().zip([1.0, -1.0]) {
                if let Some(j) = *finger {
                    q[j] = sign * travel;
                }
            }
        }
        q
    }

    fn secs(&self, stamp: u64) -> f64 {
        stamp.saturating_sub(self.config.start_nanos) as f64 / 1e9
    }

    /// How much older a joint message's values are than its stamp, by the
    /// rig's clock, seconds; `stream` picks the jitter's draws.
    fn joint_age_secs(&self, stream: u64, index: u64) -> f64 {
        let clock = &self.config.rig.clock;
        if clock.joint_latency_ms == 0.0 && clock.joint_jitter_ms == 0.0 {
            return 0.0;
        }
        let mut rng = Rng::new(self.config.seed, stream.wrapping_add(index));
        (clock.joint_latency_ms + clock.joint_jitter_ms * rng.normal().clamp(-3.0, 3.0)) / 1e3
    }

    /// The stamp the camera gives a frame truly captured at `capture`, by
    /// the rig's clock.
    fn camera_stamp(&self, capture: u64, index: u64) -> u64 {
        let clock = &self.config.rig.clock;
        if clock.camera_offset_ms == 0.0 && clock.camera_jitter_ms == 0.0 {
            return capture;
        }
        let mut rng = Rng::new(self.config.seed, 0x60_0000_0000_u64.wrapping_add(index));
        let offset_ms =
            clock.camera_offset_ms + clock.camera_jitter_ms * rng.normal().clamp(-3.0, 3.0);
        capture.saturating_add_signed((offset_ms * 1e6).round() as i64)
    }

    fn joint_message(&self, stamp: u64, index: u64) -> JointState {
        let t = self.secs(stamp) - self.joint_age_secs(0x50_0000_0000, index);
        let state = self.arm_state(t);
        let poses = self.robot.forward(&self.positions_of(&state));
        let gravity = self.robot.gravity_torques(&poses);
        let mut rng = Rng::new(self.config.seed, 0x10_0000_0000_u64.wrapping_add(index));
        let n = self.published.len();
        let noise = &self.config.rig.encoders;
        let (mut position, mut velocity, mut effort) = (
            Vec::with_capacity(n),
            Vec::with_capacity(n),
            Vec::with_capacity(n),
        );
        for (_, source) in &self.published {
            if let Some((arm, k)) = *source {
                let j = self.arm_joints[arm][k];
                position.push(state.q[arm][k] + noise.position_noise_rad * rng.normal());
                velocity.push(state.qd[arm][k] + noise.velocity_noise_rad_per_s * rng.normal());
                effort.push(
                    gravity[j]
                        + JOINT_INERTIA[k] * state.qdd[arm][k]
                        + noise.effort_noise_nm * rng.normal(),
                );
            } else {
                position.push(0.5 * noise.position_noise_rad * rng.normal());
                velocity.push(0.0);
                effort.push(0.0);
            }
        }
        JointState {
            header: Header::new(stamp, ""),
            name: self.published.iter().map(|(n, _)| n.clone()).collect(),
            position,
            velocity,
            effort,
        }
    }

    fn gripper_message(&self, stamp: u64, side: usize, index: u64) -> JointState {
        let state = self.arm_state(self.secs(stamp) - self.joint_age_secs(0x58_0000_0000, index));
        let travel = 0.020_833 * state.open[side];
        let names = if side == 0 {
            topics::LEFT_GRIPPER_JOINT_NAMES
        } else {
            topics::RIGHT_GRIPPER_JOINT_NAMES
        };
        JointState {
            header: Header::new(stamp, ""),
            name: names.iter().map(|s| (*s).to_owned()).collect(),
            position: vec![travel, -travel],
            velocity: vec![0.0, 0.0],
            effort: vec![0.0, 0.0],
        }
    }

    /// The next frame's true capture instant, its stamp and its receive time.
    fn frame_times(&mut self) -> (u64, u64, u64) {
        if let Some(times) = self.frame_times {
            return times;
        }
        let f = self.next_frame;
        let mut rng = Rng::new(self.config.seed, 0x20_0000_0000_u64.wrapping_add(f));
        let period = 1e9 / f64::from(self.config.fps);
        // Offsets from the start in floating point, the start added as an
        // integer: an absolute stamp (~1.7e18 ns) as f64 is rounded to
        // 256 ns, which would make the frames depend on the start instant.
        let offset_nanos = (period * (f as f64 + 0.5)
            + self.camera.capture_jitter_ms * 1e6 * rng.normal().clamp(-3.0, 3.0))
        .max(0.0)
        .round() as u64;
        let capture = self.config.start_nanos.saturating_add(offset_nanos);
        let latency_nanos = ((self.camera.latency_ms
            + self.camera.latency_jitter_ms * rng.normal().clamp(-3.0, 3.0))
        .max(1.0)
            * 1e6)
            .round() as u64;
        let times = (
            capture,
            self.camera_stamp(capture, f),
            capture.saturating_add(latency_nanos),
        );
        self.frame_times = Some(times);
        times
    }

    /// Renders the frame the camera would capture `t_secs` after the start
    /// (for snapshots and tests; the stream itself comes from iterating).
    pub fn frame_at(&mut self, t_secs: f64) -> SimFrame {
        let capture = self.config.start_nanos + (t_secs.max(0.0) * 1e9) as u64;
        let latency = (self.camera.latency_ms * 1e6) as u64;
        let index = u64::MAX - 1;
        let stamp = self.camera_stamp(capture, index);
        self.frame(index, capture, stamp, capture + latency)
    }

    /// The robot at the further instants motion blur averages for a frame
    /// truly captured `t_secs` after the start: the centres of the
    /// exposure's first and last thirds (the capture instant is the middle
    /// one's); none without blur, or when no link of the robot in view
    /// moves half a pixel in the image during the exposure.
    fn blur_poses(&self, t_secs: f64) -> Vec<Vec<Pose>> {
        let exposure_secs = self.config.rig.blur.exposure_ms / 1e3;
        if exposure_secs <= 0.0 {
            return Vec::new();
        }
        let early = self
            .robot
            .forward(&self.model_positions(t_secs - exposure_secs / 3.0));
        let late = self
            .robot
            .forward(&self.model_positions(t_secs + exposure_secs / 3.0));
        let camera = self.renderer.camera();
        let camera_from_base = self.renderer.camera_from_base(Eye::Left);
        let pixel = |pose: &Pose| {
            let p = camera_from_base.transform_point(pose.transform_point(Vec3::default()));
            (p.z > 0.05).then(|| camera.project(p)).flatten()
        };
        // The thirds' centres are two thirds of the exposure apart.
        let moved = early
            .iter()
            .zip(&late)
            .filter_map(|(a, b)| {
                let (a, b) = (pixel(a)?, pixel(b)?);
                (camera.contains(a) || camera.contains(b))
                    .then(|| 1.5 * ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt())
            })
            .fold(0.0, f64::max);
        if moved < 0.5 {
            Vec::new()
        } else {
            vec![early, late]
        }
    }

    fn frame(&mut self, index: u64, capture: u64, stamp: u64, receive: u64) -> SimFrame {
        let t = self.secs(capture);
        let poses = self.robot.forward(&self.model_positions(t));
        let mut rng = Rng::new(self.config.seed, 0x30_0000_0000_u64.wrapping_add(index));
        let exposure = &self.config.rig.exposure;
        let (memory, step) = (exposure.drift_memory as f32, exposure.drift_step as f32);
        self.exposure_drift = memory * self.exposure_drift + step * rng.normal() as f32;
        let gain = self.session_gain * (1.0 + self.exposure_drift);
        let noise_seed = rng.next_u64();
        if exposure.white_balance_step > 0.0 {
            let mut rng = Rng::new(self.config.seed, 0x70_0000_0000_u64.wrapping_add(index));
            let step = exposure.white_balance_step as f32;
            for drift in &mut self.white_balance_drift {
                *drift = memory * *drift + step * rng.normal() as f32;
            }
        }
        let [red, blue] = self.white_balance_drift;
        let blur_poses = self.blur_poses(t);
        if let Some(caster) = &mut self.shadows {
            let renderer = &self.renderer;
            caster.cast(|target, k, light_from_base| {
                renderer.draw_ids(target, k, light_from_base, &poses);
            });
            caster.darkened(0, &mut self.shadowed[0]);
            if self.config.stereo {
                caster.darkened(1, &mut self.shadowed[1]);
            }
        }
        let look = |eye: Eye| FrameLook {
            exposure: gain,
            white_balance: [1.0 + red, 1.0, 1.0 + blue],
            blur_poses: &blur_poses,
            shadowed: &self.shadowed[eye as usize],
            jpeg_quality: self.config.rig.compression.jpeg_quality,
            scene_secs: t,
        };
        let (left_look, right_look) = (look(Eye::Left), look(Eye::Right));
        let left = self
            .renderer
            .render_with(Eye::Left, &poses, &left_look, noise_seed);
        let right = self.config.stereo.then(|| {
            self.renderer
                .render_with(Eye::Right, &poses, &right_look, noise_seed ^ 0xA5A5)
        });
        let image = |eye: Eye, bgra: Vec<u8>| Image {
            header: Header::new(stamp, camera::frame_id(eye)),
            height: self.camera.height,
            width: self.camera.width,
            encoding: "bgra8".to_owned(),
            is_bigendian: 0,
            step: self.camera.width * 4,
            data: bgra,
        };
        let fractions =
            visible_fractions(left.visible_pixels, self.camera.width, self.camera.height);
        // What the frame shows at its true capture instant, named by the
        // stamp its image carries.
        let ground_truth = GroundTruth {
            header: Header::new(stamp, camera::frame_id(Eye::Left)),
            image_topic: topics::LEFT_IMAGE.to_owned(),
            image_sequence: index as u32,
            part: Part::ALL.iter().map(|p| p.name().to_owned()).collect(),
            visible_pixels: left.visible_pixels.to_vec(),
            visible_fraction: fractions.to_vec(),
            is_self: fractions.iter().sum::<f64>() >= self.config.self_visible_fraction,
        };
        SimFrame {
            index,
            capture_nanos: stamp,
            true_capture_nanos: capture,
            receive_nanos: receive,
            left: image(Eye::Left, left.bgra),
            right: right.map(|r| image(Eye::Right, r.bgra)),
            left_info: camera::camera_info(&self.camera, Eye::Left, stamp),
            right_info: camera::camera_info(&self.camera, Eye::Right, stamp),
            ground_truth,
        }
    }
}

fn plan(
    robot: &RobotModel,
    camera: &CameraModel,
    camera_from_base: Pose,
    probe: RobotProbe,
    config: &SimConfig,
) -> Vec<Segment> {
    // Each scene gets its own motion for one seed.
    let scene_salt = config
        .scene
        .name()
        .bytes()
        .fold(0u64, |h, b| h.wrapping_mul(131).wrapping_add(u64::from(b)));
    let mut sampler = GoalSampler::with_probe(
        robot,
        camera,
        camera_from_base,
        probe,
        config.seed ^ scene_salt,
    );
    let mut segments = Vec::new();
    let mut from: Goal = sampler.rest();
    let mut t = 0.0;
    let mut class_rng = Rng::new(config.seed, 0xC1A55);
    while t < config.duration_secs + 1.0 {
        let in_view = match config.class {
            SessionClass::SelfInView => true,
            SessionClass::Environment => false,
            SessionClass::Mixed => class_rng.chance(0.5),
        };
        let to = sampler.sample(in_view);
        let move_secs = Segment::move_duration(&from, &to, MOVE_SPEED_RAD_PER_SEC);
        let pause_secs = sampler.range(0.8, 2.0);
        segments.push(Segment {
            from,
            to,
            start_secs: t,
            move_secs,
            pause_secs,
        });
        t += move_secs + pause_secs;
        from = to;
    }
    segments
}

impl Iterator for SimSource {
    type Item = SimEvent;

    fn next(&mut self) -> Option<SimEvent> {
        let start = self.config.start_nanos;
        let joint_stamp = start + self.next_joint * 1_000_000_000 / JOINT_RATE_HZ;
        let joint_receive = joint_stamp
            + 300_000
            + (crate::session::splitmix64(self.config.seed ^ self.next_joint) % 200_000);
        // Grippers alternate: left at 0 ms, right at 50 ms of each 100 ms.
        let gripper_stamp =
            start + 3_000_000 + self.next_gripper * 1_000_000_000 / (2 * GRIPPER_RATE_HZ);
        let gripper_receive = gripper_stamp + 400_000;
        let (capture, stamp, receive) = self.frame_times();
        let live = |stamp: u64| stamp < self.end_nanos;
        let candidates = [
            (live(joint_stamp), joint_receive, 0),
            (live(gripper_stamp), gripper_receive, 1),
            (live(capture), receive, 2),
        ];
        let (_, _, which) = candidates.into_iter().filter(|c| c.0).min_by_key(|c| c.1)?;
        Some(match which {
            0 => {
                let message = self.joint_message(joint_stamp, self.next_joint);
                self.next_joint += 1;
                SimEvent::Joints(Timed {
                    receive_nanos: joint_receive,
                    message,
                })
            }
            1 => {
                let message = self.gripper_message(
                    gripper_stamp,
                    (self.next_gripper % 2) as usize,
                    self.next_gripper,
                );
                self.next_gripper += 1;
                SimEvent::Gripper(Timed {
                    receive_nanos: gripper_receive,
                    message,
                })
            }
            _ => {
                let frame = self.frame(self.next_frame, capture, stamp, receive);
                self.next_frame += 1;
                self.frame_times = None;
                SimEvent::Frame(Box::new(frame))
            }
        })
    }
}
