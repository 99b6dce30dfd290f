//! The automatic labeller: each sample's joint positions through the
//! robot's forward kinematics and the recorded camera model.
//!
//! *image-self*: the arms and grippers, rendered at low resolution through
//! the recorded intrinsics (`CameraInfo`) from the camera's mount (the ZED
//! on Baxter's head unless [`AutoConfig::setup`] says otherwise), cover at
//! least `coverage_threshold` of the image (occlusion counted). The arms'
//! collision shapes can be grown by a margin first
//! ([`AutoConfig::arm_margin_m`]), for a robot whose covers are wider than
//! its collision model.
//! *proprio-self*: some point of an arm projects inside the image. The sample
//! is *self* when it is image-self: the robot's arms are in view.
//!
//! The robot and camera used are recorded with the labels
//! ([`crate::store::Change::setup`]): each file's name and SHA-256.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use selfsense_body::math::{Pose, Vec3};
use selfsense_body::probe::RobotProbe;
use selfsense_body::{CameraModel, Eye, RobotModel, Setup, SetupOrigin};
use selfsense_recorder::ros2msg::CameraInfo;
use selfsense_recorder::session::SampleJoin;

use crate::error::{Error, Result};
use crate::label::{Label, Provenance, Tag};
use crate::resize::span;
use crate::store::Change;

/// The `camera_info` topic beside an image topic (the recorder's).
pub use selfsense_recorder::topics::camera_info_topic;

/// Settings of the automatic labeller.
#[derive(Debug, Clone)]
pub struct AutoConfig {
    /// Fraction of the image the robot must cover for *image-self* (the
    /// simulator's ground truth uses the same default).
    pub coverage_threshold: f64,
    /// Width of the coverage render, pixels.
    pub probe_width: u32,
    /// The robot and the camera's mount (`--robot`, `--camera`); the
    /// built-in Baxter and ZED when `None`. The recorded intrinsics are
    /// used either way.
    pub setup: Option<Arc<Setup>>,
    /// How far, metres, every collision shape of the arms (not the
    /// grippers) is grown on every side before it is projected
    /// (`--arm-margin`): room for covers, housings and cables wider than
    /// the collision model. 0 projects the collision model as it is.
    pub arm_margin_m: f64,
}

/// The widest [`AutoConfig::arm_margin_m`] accepted, metres: wider than
/// any of Baxter's covers stands off its collision model.
pub const MAX_ARM_MARGIN_M: f64 = 0.2;

/// The highest confidence of an automatic label that the arm margin
/// decided (the collision model as it is would have said the other tag):
/// below the review window's default stop, so `N` visits it.
pub const MARGIN_DECIDED_CONFIDENCE: f32 = 0.6;

impl Default for AutoConfig {
    fn default() -> Self {
        Self {
            coverage_threshold: selfsense_body::probe::DEFAULT_SELF_VISIBLE_FRACTION,
            probe_width: 320,
            setup: None,
            arm_margin_m: 0.0,
        }
    }
}

impl AutoConfig {
    /// Checks the threshold and the margin.
    ///
    /// # Errors
    /// The threshold is not between 0 and 1, or the margin is not from 0
    /// to [`MAX_ARM_MARGIN_M`].
    pub fn validate(&self) -> Result<()> {
        if !(self.coverage_threshold > 0.0 && self.coverage_threshold < 1.0) {
            return Err(Error::InvalidArgument(format!(
                "the coverage threshold must be between 0 and 1, got {}",
                self.coverage_threshold
            )));
        }
        if !(0.0..=MAX_ARM_MARGIN_M).contains(&self.arm_margin_m) {
            return Err(Error::InvalidArgument(format!(
                "the arm margin must be from 0 to {MAX_ARM_MARGIN_M} m, got {} m",
                self.arm_margin_m
            )));
        }
        Ok(())
    }

    /// The margins, metres, of each part (indexed like
    /// [`selfsense_body::Part::ALL`]) that the probe grows the shapes by.
    fn part_margins_m(&self) -> [f64; 4] {
        selfsense_body::Part::ALL.map(|part| match part {
            selfsense_body::Part::LeftArm | selfsense_body::Part::RightArm => self.arm_margin_m,
            selfsense_body::Part::LeftGripper | selfsense_body::Part::RightGripper => 0.0,
        })
    }
}

/// `setup`, or the built-in one.
fn setup_or_built_in(setup: Option<&Arc<Setup>>) -> Result<Arc<Setup>> {
    match setup {
        Some(setup) => Ok(Arc::clone(setup)),
        None => Ok(Arc::new(Setup::built_in()?)),
    }
}

/// Where automatic labels and the simulator's ground truth disagree.
#[derive(Debug, Clone, PartialEq)]
pub struct Disagreement {
    /// The sample's image stamp.
    pub stamp_nanos: u64,
    /// What the labeller said.
    pub label: Tag,
    /// Coverage the labeller computed.
    pub coverage: f64,
    /// Fraction the simulator rendered.
    pub truth_fraction: f64,
}

/// Agreement with ground truth (simulated sessions).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Agreement {
    /// Samples that had ground truth.
    pub compared: usize,
    /// Of those, how many agreed.
    pub agreed: usize,
    /// The others.
    pub disagreements: Vec<Disagreement>,
}

impl Agreement {
    /// Agreed over compared (1.0 when nothing was compared).
    #[must_use]
    pub fn rate(&self) -> f64 {
        if self.compared == 0 {
            1.0
        } else {
            self.agreed as f64 / self.compared as f64
        }
    }
}

/// The labeller's output for one session.
#[derive(Debug, Clone)]
pub struct AutoReport {
    /// One label per synchronised sample, in stamp order.
    pub labels: Vec<Label>,
    /// Agreement with the simulator's ground truth, when the session has it.
    pub agreement: Option<Agreement>,
    /// The robot and camera files the labels were computed with.
    pub setup: SetupOrigin,
}

impl AutoReport {
    /// The labels as one change for the label store, with the robot and
    /// camera they were computed with.
    #[must_use]
    pub fn change(&self) -> Change {
        Change::new(
            Provenance::AutoKinematics,
            &format!(
                "automatic labels from kinematics (robot {}, camera {})",
                self.setup.robot.file, self.setup.camera.file
            ),
            self.labels.clone(),
        )
        .with_setup(self.setup.clone())
    }
}

/// Labels `session` as [`auto_label`] does and saves the labels to its
/// sidecar as one change (what `selfsense label --auto` does); returns the
/// report.
pub fn auto_label_and_save(session: &Path, config: &AutoConfig) -> Result<AutoReport> {
    let report = auto_label(session, config)?;
    let _ = crate::store::LabelStore::open_for(session)?.apply(report.change())?;
    Ok(report)
}

/// Labels every synchronised sample of `session`: one streaming pass of its
/// sample join, image payloads passed over — not the sample table, for the
/// joint positions at full precision and the ground truth's visible
/// fractions, which the table does not keep.
pub fn auto_label(session: &Path, config: &AutoConfig) -> Result<AutoReport> {
    config.validate()?;
    let mut join = SampleJoin::stream(session)?;
    join.require_description()?;
    let samples = join.by_ref().collect::<std::result::Result<Vec<_>, _>>()?;
    let unmatched = join.unmatched().clone();
    if samples.is_empty() && unmatched.samples == 0 {
        return Err(Error::Unlabellable {
            problem: "the session has no synchronised samples (/selfsense/samples); record it with `selfsense record`, which pairs images with joint states".to_owned(),
            path: session.to_owned(),
        });
    }
    let info_topic = camera_info_topic(join.image_topic().unwrap_or_default());
    let info = join.camera_info()?.ok_or_else(|| Error::Unlabellable {
        problem: format!("the session has no camera info on {info_topic}, needed to project the arms; record that topic too (`--camera-info-topic`)"),
        path: session.to_owned(),
    })?;
    if let Some(first) = unmatched.first {
        return Err(Error::Unlabellable {
            problem: format!("{first}; run `selfsense recover` on it"),
            path: session.to_owned(),
        });
    }

    let setup = setup_or_built_in(config.setup.as_ref())?;
    let mut arms = ArmCoverage::new(&setup, &info, config)?.checking_the_margin();
    let robot = &setup.robot;
    let arm_links: Vec<usize> = robot
        .links()
        .iter()
        .enumerate()
        .filter(|(_, l)| {
            (l.name.starts_with("left_") || l.name.starts_with("right_"))
                && !l.name.ends_with("arm_mount")
        })
        .map(|(i, _)| i)
        .collect();

    let mut labels = Vec::with_capacity(samples.len());
    let mut agreement = Agreement::default();
    for sample in &samples {
        let joint_state = &sample.joints;
        let named = joint_state
            .name
            .iter()
            .map(String::as_str)
            .zip(joint_state.position.iter().copied());
        let Measured {
            coverage,
            image_self,
            margin_decided,
            poses,
            camera_from_base,
        } = arms.measure(named)?;
        let camera = &arms.camera;
        let proprio_self = arm_links.iter().any(|&i| {
            let p = camera_from_base.transform_point(poses[i].transform_point(Vec3::default()));
            p.z > 0.1 && camera.project(p).is_some_and(|px| camera.contains(px))
        });
        let tag = if image_self {
            Tag::SelfInView
        } else {
            Tag::Environment
        };
        let stamp = sample.stamp_nanos;
        labels.push(Label {
            stamp_nanos: stamp,
            tag,
            confidence: if margin_decided {
                confidence(coverage, config.coverage_threshold).min(MARGIN_DECIDED_CONFIDENCE)
            } else {
                confidence(coverage, config.coverage_threshold)
            },
            provenance: Provenance::AutoKinematics,
            image_self: Some(image_self),
            proprio_self: Some(proprio_self),
            coverage: Some(coverage),
        });
        if let Some(is_self) = sample.truth {
            agreement.compared += 1;
            if is_self == image_self {
                agreement.agreed += 1;
            } else {
                agreement.disagreements.push(Disagreement {
                    stamp_nanos: stamp,
                    label: tag,
                    coverage,
                    truth_fraction: sample.visible_fraction.unwrap_or_default(),
                });
            }
        }
    }
    labels.sort_by_key(|l| l.stamp_nanos);
    Ok(AutoReport {
        labels,
        agreement: (agreement.compared > 0).then_some(agreement),
        setup: setup.origin.clone(),
    })
}

/// The labeller's *image-self* decision, made once for [`auto_label`] and
/// for [`crate::kinematic::KinematicRule`]: the robot posed by named joint
/// positions, rendered by a [`RobotProbe`] of the configured width through
/// the recorded camera model (the arms' shapes grown by the configured
/// margin), its arms' and grippers' coverage of the image against the
/// configured threshold.
pub(crate) struct ArmCoverage {
    robot: RobotModel,
    camera: CameraModel,
    probe: RobotProbe,
    /// The collision model as it is, when the arms are grown and
    /// [`ArmCoverage::checking_the_margin`] asked for it.
    bare: Option<RobotProbe>,
    /// Whether the arms are grown.
    grown: bool,
    threshold: f64,
}

/// One pose as [`ArmCoverage`] measured it.
pub(crate) struct Measured {
    /// The share of the image the arms and grippers cover.
    pub coverage: f64,
    /// Whether that is at least the threshold: the arms are in view.
    pub image_self: bool,
    /// Whether the collision model as it is, without the arm margin, says
    /// otherwise (only when [`ArmCoverage::checking_the_margin`]).
    pub margin_decided: bool,
    /// The links' poses.
    pub poses: Vec<Pose>,
    /// The transform from the robot's base into the camera's frame.
    pub camera_from_base: Pose,
}

impl ArmCoverage {
    /// `setup`'s robot with the camera described by `info` on its mount,
    /// the probe width and threshold of `config`.
    pub(crate) fn new(setup: &Setup, info: &CameraInfo, config: &AutoConfig) -> Result<Self> {
        let camera = camera_from_info(&setup.camera, info)?;
        let probe = RobotProbe::with_margins(
            &setup.robot,
            &camera,
            config.probe_width,
            config.part_margins_m(),
        );
        Ok(Self {
            robot: setup.robot.clone(),
            camera,
            probe,
            bare: None,
            grown: config.part_margins_m().iter().any(|&m| m > 0.0),
            threshold: config.coverage_threshold,
        })
    }

    /// Also renders the collision model without the margin, where there
    /// is one, so that [`Measured::margin_decided`] says whether the
    /// margin changed the decision.
    pub(crate) fn checking_the_margin(mut self) -> Self {
        if self.grown {
            let width = self.probe.size().0 as u32;
            self.bare = Some(RobotProbe::with_width(&self.robot, &self.camera, width));
        }
        self
    }

    /// Measures the pose of the named joint positions (joints the robot
    /// does not have are passed over; those not named are at zero).
    pub(crate) fn measure<'a>(
        &mut self,
        positions: impl IntoIterator<Item = (&'a str, f64)>,
    ) -> Result<Measured> {
        let mut q = self.robot.zero_positions();
        for (name, position) in positions {
            if let Some(j) = self.robot.joint(name) {
                q[j] = position;
            }
        }
        let (poses, camera_from_base) = posed(&self.robot, &self.camera, &q)?;
        let share = |probe: &mut RobotProbe| {
            let (counts, total) = probe.visible(&camera_from_base, &poses);
            f64::from(counts.iter().sum::<u32>()) / f64::from(total)
        };
        let coverage = share(&mut self.probe);
        let image_self = coverage >= self.threshold;
        let margin_decided = self
            .bare
            .as_mut()
            .is_some_and(|bare| (share(bare) >= self.threshold) != image_self);
        Ok(Measured {
            coverage,
            image_self,
            margin_decided,
            poses,
            camera_from_base,
        })
    }
}

/// The links' poses for joint positions `q`, and the transform from the
/// robot's base into the left eye's frame (what the labeller projects with).
fn posed(robot: &RobotModel, camera: &CameraModel, q: &[f64]) -> Result<(Vec<Pose>, Pose)> {
    let poses = robot.forward(q);
    let camera_from_base = camera.base_from_eye(robot, &poses, Eye::Left)?.inverse();
    Ok((poses, camera_from_base))
}

/// `mounted` (its mount) with the recorded intrinsics, once they are
/// checked (`CameraInfo::validate`): the image size and focal lengths size
/// every buffer the projection and masks allocate.
fn camera_from_info(mounted: &CameraModel, info: &CameraInfo) -> Result<CameraModel> {
    info.validate().map_err(|e| {
        Error::InvalidArgument(format!(
            "the recorded camera model cannot be used ({e}); fix or drop the camera_info messages of camera frame {:?}",
            info.header.frame_id
        ))
    })?;
    let mut camera = mounted.clone();
    camera.width = info.width;
    camera.height = info.height;
    camera.fx = info.k[0];
    camera.fy = info.k[4];
    camera.cx = info.k[2];
    camera.cy = info.k[5];
    Ok(camera)
}

/// One projected link of an arm: `(left_arm, from, to)`, image pixels.
pub type ArmSegment = (bool, [f64; 2], [f64; 2]);

/// Draws the arms as the kinematics see them: each arm joint's parent and
/// child link origins through the forward kinematics and the recorded
/// camera model, as image-pixel segments (what the review window overlays).
pub struct ArmProjector {
    robot: RobotModel,
    camera: CameraModel,
    /// Joints of the arms and grippers, with their side.
    arm_joints: Vec<usize>,
}

impl ArmProjector {
    /// Baxter with the camera described by `info`, on the ZED's mount.
    pub fn new(info: &CameraInfo) -> Result<Self> {
        Self::with_setup(info, &Setup::built_in()?)
    }

    /// `setup`'s robot, with the camera described by `info` on `setup`'s mount.
    pub fn with_setup(info: &CameraInfo, setup: &Setup) -> Result<Self> {
        let robot = setup.robot.clone();
        let camera = camera_from_info(&setup.camera, info)?;
        let is_arm = |name: &str| {
            (name.starts_with("left_") || name.starts_with("right_"))
                && !name.ends_with("arm_mount")
        };
        let arm_joints = robot
            .joints()
            .iter()
            .enumerate()
            .filter(|(_, j)| {
                is_arm(&robot.links()[j.parent].name) && is_arm(&robot.links()[j.child].name)
            })
            .map(|(i, _)| i)
            .collect();
        Ok(Self {
            robot,
            camera,
            arm_joints,
        })
    }

    /// The image size the segments are in.
    #[must_use]
    pub fn image_size(&self) -> (u32, u32) {
        (self.camera.width, self.camera.height)
    }

    /// Segments `(left_arm, from, to)` in pixels for the named joint
    /// positions, only where both ends are in front of the camera.
    pub fn segments<'a>(
        &self,
        positions: impl IntoIterator<Item = (&'a str, f64)>,
    ) -> Result<Vec<ArmSegment>> {
        let mut q = self.robot.zero_positions();
        for (name, position) in positions {
            if let Some(j) = self.robot.joint(name) {
                q[j] = position;
            }
        }
        let (poses, camera_from_base) = posed(&self.robot, &self.camera, &q)?;
        let project = |link: usize| {
            let p = camera_from_base.transform_point(poses[link].transform_point(Vec3::default()));
            if p.z > 0.05 {
                self.camera.project(p).map(|(x, y)| [x, y])
            } else {
                None
            }
        };
        Ok(self
            .arm_joints
            .iter()
            .filter_map(|&j| {
                let joint = &self.robot.joints()[j];
                let left = self.robot.links()[joint.child].name.starts_with("left_");
                Some((left, project(joint.parent)?, project(joint.child)?))
            })
            .collect())
    }
}

/// The arms' silhouettes as the kinematics see them, at a training image's
/// size: the robot rendered alone through the recorded camera model (from
/// the ZED's left eye, as the labeller renders it), each output pixel the
/// share of its box the arms and grippers cover, 0 to 255. The dataset
/// builder stores them (`selfsense dataset --masks`) so that training can
/// paste a self image's arms onto another scene's background.
pub struct ArmMasks {
    robot: RobotModel,
    camera: CameraModel,
    probe: RobotProbe,
    size: usize,
    /// The robot's joint for each of `topics::BAXTER_JOINT_NAMES`.
    joints: Vec<Option<usize>>,
}

impl ArmMasks {
    /// Masks of `size × size` for the camera described by `info`, on
    /// Baxter with the ZED's mount.
    ///
    /// # Errors
    /// The robot description does not load.
    pub fn new(info: &CameraInfo, size: u32) -> Result<Self> {
        Self::with_setup(info, size, &Setup::built_in()?)
    }

    /// Masks of `size × size` for the camera described by `info`, on
    /// `setup`'s robot and mount.
    ///
    /// # Errors
    /// The recorded camera model cannot be used.
    pub fn with_setup(info: &CameraInfo, size: u32, setup: &Setup) -> Result<Self> {
        let robot = setup.robot.clone();
        let camera = camera_from_info(&setup.camera, info)?;
        // Twice the output's columns: the squeezed rows still get more than
        // one probe row each at the ZED's 16:9.
        let probe = RobotProbe::with_width(&robot, &camera, (2 * size).clamp(64, 1024));
        let joints = selfsense_recorder::topics::BAXTER_JOINT_NAMES
            .iter()
            .map(|name| robot.joint(name))
            .collect();
        Ok(Self {
            robot,
            camera,
            probe,
            size: size as usize,
            joints,
        })
    }

    /// The same masks with every collision shape of the arms (not the
    /// grippers) grown by `arm_margin_m` metres on every side, as
    /// [`AutoConfig::arm_margin_m`] grows them for the labels.
    ///
    /// # Errors
    /// The margin is not from 0 to [`MAX_ARM_MARGIN_M`].
    pub fn with_arm_margin(mut self, arm_margin_m: f64) -> Result<Self> {
        let config = AutoConfig {
            arm_margin_m,
            ..AutoConfig::default()
        };
        config.validate()?;
        let width = self.probe.size().0 as u32;
        self.probe =
            RobotProbe::with_margins(&self.robot, &self.camera, width, config.part_margins_m());
        Ok(self)
    }

    /// The mask (`size²` bytes, row-major) for joint `positions` given in
    /// `topics::BAXTER_JOINT_NAMES` order.
    ///
    /// # Errors
    /// The camera's mount is not in the robot description.
    pub fn mask(&mut self, positions: &[f64]) -> Result<Vec<u8>> {
        let mut q = self.robot.zero_positions();
        for (joint, &position) in self.joints.iter().zip(positions) {
            if let Some(j) = *joint {
                q[j] = position;
            }
        }
        let (poses, camera_from_base) = posed(&self.robot, &self.camera, &q)?;
        let (width, height) = self.probe.size();
        let parts = self.probe.parts(&camera_from_base, &poses);
        let n = self.size;
        let columns: Vec<(usize, usize)> = (0..n).map(|i| span(i, n, width)).collect();
        let mut out = vec![0u8; n * n];
        for (oy, row) in out.chunks_exact_mut(n).enumerate() {
            let (y0, y1) = span(oy, n, height);
            for (&(x0, x1), px) in columns.iter().zip(row.iter_mut()) {
                let covered = (y0..y1)
                    .flat_map(|y| &parts[y * width + x0..y * width + x1])
                    .filter(|&&id| (1..=4).contains(&id))
                    .count();
                let total = (x1 - x0) * (y1 - y0);
                *px = ((255 * covered + total / 2) / total) as u8;
            }
        }
        Ok(out)
    }
}

/// 0.5 at the threshold, towards 1.0 an order of magnitude away; 0.99 with nothing in view.
fn confidence(coverage: f64, threshold: f64) -> f32 {
    if coverage <= 0.0 {
        return 0.99;
    }
    (0.5 + 0.49 * (coverage / threshold).ln().abs().tanh()) as f32
}

/// Per-tag counts of labels, for reports.
#[must_use]
pub fn tag_counts(labels: &[Label]) -> BTreeMap<Tag, usize> {
    let mut out = BTreeMap::new();
    for l in labels {
        *out.entry(l.tag).or_insert(0) += 1;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn confidence_is_lowest_at_the_threshold() {
        assert!((confidence(0.003, 0.003) - 0.5).abs() < 1e-6);
        assert!(confidence(0.03, 0.003) > 0.9);
        assert!(confidence(0.0003, 0.003) > 0.9);
        assert!(confidence(0.0, 0.003) > 0.98);
    }
}
