//! A robot's kinematic tree, forward kinematics and gravity load: Baxter's
//! from `assets/robot/baxter.toml` (figures of Baxter's public URDF), or any
//! robot from a description in that TOML form ([`RobotModel::from_toml`]) or
//! a URDF ([`crate::urdf`]).

use std::collections::HashMap;

use serde::Deserialize;

use crate::error::{Error, Result};
use crate::math::{Mat3, Pose, Vec3};

const BAXTER_TOML: &str = include_str!("../../assets/robot/baxter.toml");

/// The arm joints of one side, in chain order, without the side prefix.
pub const ARM_JOINT_SUFFIXES: [&str; 7] = ["s0", "s1", "e0", "e1", "w0", "w1", "w2"];

/// Standard gravity, m/s².
pub const GRAVITY: f64 = 9.81;

/// A part of the robot whose visibility the simulator reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Part {
    /// Left arm links (shoulder to wrist).
    LeftArm = 1,
    /// Left hand and gripper.
    LeftGripper = 2,
    /// Right arm links.
    RightArm = 3,
    /// Right hand and gripper.
    RightGripper = 4,
}

impl Part {
    /// All parts, in id order.
    pub const ALL: [Self; 4] = [
        Self::LeftArm,
        Self::LeftGripper,
        Self::RightArm,
        Self::RightGripper,
    ];

    /// The name used in ground truth.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::LeftArm => "left_arm",
            Self::LeftGripper => "left_gripper",
            Self::RightArm => "right_arm",
            Self::RightGripper => "right_gripper",
        }
    }

    /// Pixel id in the renderer's id buffer (0 is the background).
    #[must_use]
    pub fn id(self) -> u8 {
        self as u8
    }

    fn parse(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|p| p.name() == name)
    }
}

/// Kind of joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// Rigid.
    Fixed,
    /// Rotates about its axis (radians).
    Revolute,
    /// Slides along its axis (metres).
    Prismatic,
}

/// A joint of the tree.
#[derive(Debug, Clone)]
pub struct Joint {
    /// URDF name.
    pub name: String,
    /// Kind.
    pub kind: JointKind,
    /// Parent link index.
    pub parent: usize,
    /// Child link index.
    pub child: usize,
    /// `parent_from_joint` at zero position.
    pub origin: Pose,
    /// Axis in the joint frame.
    pub axis: Vec3,
    /// Lower limit.
    pub lower: f64,
    /// Upper limit.
    pub upper: f64,
    /// Effort limit, N m (or N).
    pub effort_limit: f64,
    /// Velocity limit, rad/s (or m/s).
    pub velocity_limit: f64,
}

/// A rendered solid attached to a link.
#[derive(Debug, Clone)]
pub struct Shape {
    /// Geometry.
    pub geometry: Geometry,
    /// `link_from_shape`; cylinders run along the shape's z axis.
    pub origin: Pose,
    /// sRGB colour.
    pub color: [u8; 3],
    /// Which part it belongs to.
    pub part: Part,
}

/// Shape geometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Geometry {
    /// A cylinder centred on the origin along z.
    Cylinder {
        /// Radius, m.
        radius: f64,
        /// Length, m.
        length: f64,
    },
    /// A box centred on the origin.
    Cuboid {
        /// Edge lengths along x, y, z, m.
        size: [f64; 3],
    },
    /// A sphere centred on the origin.
    Sphere {
        /// Radius, m.
        radius: f64,
    },
}

impl Geometry {
    /// Half the shape's extent along its own z axis, m (how far it reaches
    /// from its centre along a cylinder's axis).
    #[must_use]
    pub fn half_length(&self) -> f64 {
        match *self {
            Self::Cylinder { length, .. } => length / 2.0,
            Self::Cuboid { size } => size[2] / 2.0,
            Self::Sphere { radius } => radius,
        }
    }
}

/// A link of the tree.
#[derive(Debug, Clone)]
pub struct Link {
    /// URDF name.
    pub name: String,
    /// Mass, kg.
    pub mass: f64,
    /// Centre of mass in the link frame.
    pub com: Vec3,
    /// Solids to render.
    pub shapes: Vec<Shape>,
}

/// A robot: links, joints in parent-before-child order, and lookups.
#[derive(Debug, Clone)]
pub struct RobotModel {
    name: String,
    links: Vec<Link>,
    joints: Vec<Joint>,
    joint_index: HashMap<String, usize>,
    link_index: HashMap<String, usize>,
    /// For each joint, the links it moves.
    subtree: Vec<Vec<usize>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRobot {
    #[serde(default = "unnamed")]
    name: String,
    root: String,
    colors: HashMap<String, [u8; 3]>,
    joint: Vec<RawJoint>,
    link: Vec<RawLink>,
}

fn unnamed() -> String {
    "robot".to_owned()
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawJoint {
    name: String,
    kind: String,
    parent: String,
    child: String,
    xyz: [f64; 3],
    rpy: [f64; 3],
    axis: Option<[f64; 3]>,
    lower: Option<f64>,
    upper: Option<f64>,
    effort: Option<f64>,
    velocity: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLink {
    name: String,
    mass: f64,
    com: [f64; 3],
    #[serde(default)]
    shape: Vec<RawShape>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawShape {
    kind: String,
    radius: Option<f64>,
    length: Option<f64>,
    size: Option<[f64; 3]>,
    xyz: [f64; 3],
    rpy: [f64; 3],
    color: String,
    part: String,
}

/// A joint of a description before the tree is built: its links by name.
#[derive(Debug, Clone)]
pub(crate) struct JointSpec {
    pub name: String,
    pub kind: JointKind,
    pub parent: String,
    pub child: String,
    pub origin: Pose,
    pub axis: Vec3,
    pub lower: f64,
    pub upper: f64,
    pub effort_limit: f64,
    pub velocity_limit: f64,
}

/// How a description names its links.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum LinkNames {
    /// A joint may name a link that has no entry of its own (our TOML lists
    /// only links with a mass or shapes).
    FromJoints,
    /// Every link a joint names must be declared (URDF).
    Declared,
}

pub(crate) fn asset_error(problem: impl Into<String>) -> Error {
    Error::Asset {
        name: "robot description".to_owned(),
        problem: problem.into(),
    }
}

/// Refuses a link whose figures cannot be used: a mass or centre of mass
/// that is not a finite number (or a negative mass), a shape whose size is
/// not positive and finite, or whose placement is not finite.
fn check_link(l: &Link) -> Result<()> {
    if !(l.mass.is_finite() && l.mass >= 0.0) {
        return Err(asset_error(format!(
            "link {:?}: mass {} is not a number of kilograms of at least 0",
            l.name, l.mass
        )));
    }
    if !finite(l.com) {
        return Err(asset_error(format!(
            "link {:?}: its centre of mass is not finite",
            l.name
        )));
    }
    for shape in &l.shapes {
        let sizes: Vec<f64> = match shape.geometry {
            Geometry::Cylinder { radius, length } => vec![radius, length],
            Geometry::Cuboid { size } => size.to_vec(),
            Geometry::Sphere { radius } => vec![radius],
        };
        // Larger than a building is a unit mistake (millimetres for metres).
        if !sizes
            .iter()
            .all(|v| v.is_finite() && *v > 0.0 && *v <= 100.0)
        {
            return Err(asset_error(format!(
                "link {:?}: a shape's size {sizes:?} is not a positive number of metres (at most 100)",
                l.name
            )));
        }
        if !pose_is_finite(&shape.origin) {
            return Err(asset_error(format!(
                "link {:?}: a shape's origin is not finite",
                l.name
            )));
        }
    }
    Ok(())
}

/// Refuses a joint whose origin, axis or limits cannot be used.
fn check_joint(j: &JointSpec) -> Result<()> {
    if !pose_is_finite(&j.origin) {
        return Err(asset_error(format!(
            "joint {:?}: its origin is not finite",
            j.name
        )));
    }
    if !finite(j.axis) || j.axis.length() < 1e-9 {
        let axis = [j.axis.x, j.axis.y, j.axis.z];
        return Err(asset_error(format!(
            "joint {:?}: its axis {axis:?} is not a direction",
            j.name
        )));
    }
    let limits = [j.lower, j.upper, j.effort_limit, j.velocity_limit];
    if !limits.iter().all(|v| v.is_finite()) || j.lower > j.upper {
        return Err(asset_error(format!(
            "joint {:?}: its limits (lower {}, upper {}, effort {}, velocity {}) are not finite with lower at most upper",
            j.name, j.lower, j.upper, j.effort_limit, j.velocity_limit
        )));
    }
    Ok(())
}

fn finite(v: Vec3) -> bool {
    v.x.is_finite() && v.y.is_finite() && v.z.is_finite()
}

fn pose_is_finite(p: &Pose) -> bool {
    finite(p.translation) && p.rotation.0.iter().flatten().all(|v| v.is_finite())
}

impl RobotModel {
    /// Baxter, from the embedded `assets/robot/baxter.toml`.
    pub fn baxter() -> Result<Self> {
        Self::from_toml(BAXTER_TOML)
    }

    /// The text of the built-in robot description (`assets/robot/baxter.toml`).
    #[must_use]
    pub fn baxter_toml() -> &'static str {
        BAXTER_TOML
    }

    /// Parses a robot description in selfsense's TOML form (the layout of
    /// `assets/robot/baxter.toml`: `name`, `root`, `[colors]`, `[[joint]]`,
    /// `[[link]]` with `[[link.shape]]`).
    pub fn from_toml(text: &str) -> Result<Self> {
        let raw: RawRobot = toml::from_str(text).map_err(|e| asset_error(e.to_string()))?;
        let mut joints = Vec::with_capacity(raw.joint.len());
        for j in &raw.joint {
            let kind = match j.kind.as_str() {
                "fixed" => JointKind::Fixed,
                "revolute" => JointKind::Revolute,
                "prismatic" => JointKind::Prismatic,
                other => {
                    return Err(asset_error(format!(
                        "joint {}: unknown kind {other:?} (use fixed, revolute or prismatic)",
                        j.name
                    )));
                }
            };
            joints.push(JointSpec {
                name: j.name.clone(),
                kind,
                parent: j.parent.clone(),
                child: j.child.clone(),
                origin: Pose::from_xyz_rpy(j.xyz, j.rpy),
                axis: Vec3::from_array(j.axis.unwrap_or([0.0, 0.0, 1.0])),
                lower: j.lower.unwrap_or(0.0),
                upper: j.upper.unwrap_or(0.0),
                effort_limit: j.effort.unwrap_or(0.0),
                velocity_limit: j.velocity.unwrap_or(0.0),
            });
        }
        let mut links = Vec::with_capacity(raw.link.len());
        for l in raw.link {
            let mut shapes = Vec::new();
            for s in l.shape {
                let geometry = match (s.kind.as_str(), s.radius, s.length, s.size) {
                    ("cylinder", Some(radius), Some(length), _) => {
                        Geometry::Cylinder { radius, length }
                    }
                    ("box", _, _, Some(size)) => Geometry::Cuboid { size },
                    ("sphere", Some(radius), _, _) => Geometry::Sphere { radius },
                    _ => {
                        return Err(asset_error(format!(
                            "link {}: bad shape {:?} (a cylinder needs radius and length, a box size, a sphere radius)",
                            l.name, s.kind
                        )));
                    }
                };
                let color = *raw.colors.get(&s.color).ok_or_else(|| {
                    asset_error(format!("link {}: unknown colour {:?}", l.name, s.color))
                })?;
                let part = Part::parse(&s.part).ok_or_else(|| {
                    asset_error(format!(
                        "link {}: unknown part {:?} (use left_arm, left_gripper, right_arm or right_gripper)",
                        l.name, s.part
                    ))
                })?;
                shapes.push(Shape {
                    geometry,
                    origin: Pose::from_xyz_rpy(s.xyz, s.rpy),
                    color,
                    part,
                });
            }
            links.push(Link {
                name: l.name,
                mass: l.mass,
                com: Vec3::from_array(l.com),
                shapes,
            });
        }
        Self::assemble(raw.name, &raw.root, joints, links, LinkNames::FromJoints)
    }

    /// Builds the tree from joints and links named by their links: checks
    /// every name, every number and that the joints form one tree rooted at
    /// `root`, and orders the joints parent before child.
    pub(crate) fn assemble(
        name: String,
        root: &str,
        joint_specs: Vec<JointSpec>,
        link_specs: Vec<Link>,
        names: LinkNames,
    ) -> Result<Self> {
        let mut link_index: HashMap<String, usize> = HashMap::new();
        let mut links: Vec<Link> = Vec::new();
        let blank = |name: &str| Link {
            name: name.to_owned(),
            mass: 0.0,
            com: Vec3::default(),
            shapes: Vec::new(),
        };
        if names == LinkNames::FromJoints {
            link_index.insert(root.to_owned(), 0);
            links.push(blank(root));
        }
        for l in link_specs {
            check_link(&l)?;
            match link_index.get(&l.name) {
                Some(_) if names == LinkNames::Declared => {
                    return Err(asset_error(format!("link {:?} is declared twice", l.name)));
                }
                Some(&i) => links[i] = l,
                None => {
                    link_index.insert(l.name.clone(), links.len());
                    links.push(l);
                }
            }
        }
        let Some(&root_index) = link_index.get(root) else {
            return Err(asset_error(format!(
                "the root link {root:?} is not declared"
            )));
        };
        let mut joints = Vec::with_capacity(joint_specs.len());
        let mut joint_index = HashMap::new();
        for j in joint_specs {
            check_joint(&j)?;
            if joint_index.insert(j.name.clone(), joints.len()).is_some() {
                return Err(asset_error(format!("joint {:?} is declared twice", j.name)));
            }
            let mut find = |role: &str, link: &str| -> Result<usize> {
                if let Some(&i) = link_index.get(link) {
                    return Ok(i);
                }
                if names == LinkNames::Declared {
                    return Err(asset_error(format!(
                        "joint {:?} names {link:?} as its {role}, and no link has that name; add the link or fix the joint",
                        j.name
                    )));
                }
                link_index.insert(link.to_owned(), links.len());
                links.push(blank(link));
                Ok(links.len() - 1)
            };
            let parent = find("parent", &j.parent)?;
            let child = find("child", &j.child)?;
            joints.push(Joint {
                name: j.name,
                kind: j.kind,
                parent,
                child,
                origin: j.origin,
                axis: j.axis.normalized(),
                lower: j.lower,
                upper: j.upper,
                effort_limit: j.effort_limit,
                velocity_limit: j.velocity_limit,
            });
        }
        // Order joints parent-before-child and check the tree.
        let mut by_child: Vec<Option<usize>> = vec![None; links.len()];
        for (i, j) in joints.iter().enumerate() {
            if j.child == root_index {
                return Err(asset_error(format!(
                    "joint {:?} makes the root link {root:?} a child",
                    j.name
                )));
            }
            if let Some(other) = by_child[j.child].replace(i) {
                return Err(asset_error(format!(
                    "link {:?} has two parents (joints {:?} and {:?})",
                    links[j.child].name, joints[other].name, j.name
                )));
            }
        }
        // Passes over the joints in their order, each taking those whose
        // parent is placed.
        let mut ordered = Vec::with_capacity(joints.len());
        let mut taken = vec![false; joints.len()];
        let mut placed = vec![false; links.len()];
        placed[root_index] = true;
        while ordered.len() < joints.len() {
            let before = ordered.len();
            for (i, j) in joints.iter().enumerate() {
                if !taken[i] && placed[j.parent] {
                    taken[i] = true;
                    placed[j.child] = true;
                    ordered.push(i);
                }
            }
            if ordered.len() == before {
                let stray = joints
                    .iter()
                    .zip(&taken)
                    .find(|(_, t)| !**t)
                    .map_or_else(String::new, |(j, _)| format!(" (joint {:?})", j.name));
                return Err(asset_error(format!(
                    "the joints do not form one tree rooted at the root link {root:?}{stray}: a loop, or a part not joined to the root"
                )));
            }
        }
        if let Some(stray) = (0..links.len()).find(|&l| l != root_index && by_child[l].is_none()) {
            return Err(asset_error(format!(
                "link {:?} is joined to nothing: give it a joint, or remove it",
                links[stray].name
            )));
        }
        let joints: Vec<Joint> = ordered.into_iter().map(|i| joints[i].clone()).collect();
        let joint_index = joints
            .iter()
            .enumerate()
            .map(|(i, j)| (j.name.clone(), i))
            .collect();
        let mut children: Vec<Vec<usize>> = vec![Vec::new(); links.len()];
        for j in &joints {
            children[j.parent].push(j.child);
        }
        let subtree = joints
            .iter()
            .map(|j| {
                let mut out = vec![j.child];
                let mut i = 0;
                while i < out.len() {
                    out.extend(children[out[i]].iter().copied());
                    i += 1;
                }
                out
            })
            .collect();
        Ok(Self {
            name,
            links,
            joints,
            joint_index,
            link_index,
            subtree,
        })
    }

    /// The robot's name (`baxter`).
    #[must_use]
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Links, indexed as in [`Self::forward`]'s output.
    #[must_use]
    pub fn links(&self) -> &[Link] {
        &self.links
    }

    /// Joints, parent before child.
    #[must_use]
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }

    /// Index of a joint by name.
    #[must_use]
    pub fn joint(&self, name: &str) -> Option<usize> {
        self.joint_index.get(name).copied()
    }

    /// Index of a link by name.
    #[must_use]
    pub fn link(&self, name: &str) -> Option<usize> {
        self.link_index.get(name).copied()
    }

    /// A position vector (one entry per joint) with every joint at zero.
    #[must_use]
    pub fn zero_positions(&self) -> Vec<f64> {
        vec![0.0; self.joints.len()]
    }

    /// `base_from_link` for every link, given one position per joint (fixed ones ignored).
    #[must_use]
    pub fn forward(&self, positions: &[f64]) -> Vec<Pose> {
        let mut poses = vec![Pose::IDENTITY; self.links.len()];
        for (i, j) in self.joints.iter().enumerate() {
            let q = positions.get(i).copied().unwrap_or(0.0);
            let motion = match j.kind {
                JointKind::Fixed => Pose::IDENTITY,
                JointKind::Revolute => Pose {
                    rotation: Mat3::from_axis_angle(j.axis, q),
                    translation: Vec3::default(),
                },
                JointKind::Prismatic => Pose {
                    rotation: Mat3::IDENTITY,
                    translation: j.axis * q,
                },
            };
            poses[j.child] = poses[j.parent] * j.origin * motion;
        }
        poses
    }

    /// Torque (N m) each revolute joint must exert to hold the links it
    /// moves against gravity, given the link poses from [`Self::forward`];
    /// zero for other joints.
    #[must_use]
    pub fn gravity_torques(&self, poses: &[Pose]) -> Vec<f64> {
        let weight = Vec3::new(0.0, 0.0, -GRAVITY);
        self.joints
            .iter()
            .enumerate()
            .map(|(i, j)| {
                if j.kind != JointKind::Revolute {
                    return 0.0;
                }
                let joint_frame = poses[j.parent] * j.origin;
                let axis = joint_frame.transform_vector(j.axis);
                let pivot = joint_frame.translation;
                let moment: Vec3 = self.subtree[i]
                    .iter()
                    .map(|&k| {
                        let link = &self.links[k];
                        let com = poses[k].transform_point(link.com);
                        (com - pivot).cross(weight * link.mass)
                    })
                    .fold(Vec3::default(), |a, b| a + b);
                -moment.dot(axis)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn baxter() -> RobotModel {
        RobotModel::baxter().unwrap()
    }

    fn close(a: Vec3, b: [f64; 3], tol: f64) -> bool {
        (a - Vec3::from_array(b)).length() < tol
    }

    #[test]
    fn has_the_fourteen_arm_joints_with_limits() {
        let robot = baxter();
        for side in ["left", "right"] {
            for suffix in ARM_JOINT_SUFFIXES {
                let j = &robot.joints()[robot.joint(&format!("{side}_{suffix}")).unwrap()];
                assert_eq!(j.kind, JointKind::Revolute);
                assert!(j.lower < j.upper);
            }
        }
        let s1 = &robot.joints()[robot.joint("left_s1").unwrap()];
        assert_eq!(
            (s1.lower, s1.upper, s1.effort_limit),
            (-2.147, 1.047, 100.0)
        );
    }

    /// End-effector positions computed independently (numpy, straight from
    /// Baxter's URDF, chaining each joint's `origin` and z-axis rotation).
    #[test]
    fn gripper_positions_match_an_independent_computation() {
        let robot = baxter();
        let cases: [(&[(&str, f64)], [f64; 3]); 3] = [
            (&[], [0.882_314_45, 1.077_317_6, 0.320_976]),
            (
                &[("left_s0", 0.7), ("left_e1", 1.2), ("left_w1", 0.4)],
                [0.110_897_26, 0.806_545_43, -0.370_876_45],
            ),
            (
                &[
                    ("left_s1", -0.5),
                    ("left_e0", 0.3),
                    ("left_e1", 1.5),
                    ("left_w0", -0.8),
                    ("left_w1", 1.0),
                    ("left_w2", 0.5),
                ],
                [0.475_944_05, 0.646_065_52, -0.105_477_57],
            ),
        ];
        for (joints, expected) in cases {
            let mut q = robot.zero_positions();
            for (name, value) in joints {
                q[robot.joint(name).unwrap()] = *value;
            }
            let tip = robot.forward(&q)[robot.link("left_gripper").unwrap()].translation;
            assert!(
                close(tip, expected, 1e-6),
                "{joints:?}: {tip:?} vs {expected:?}"
            );
        }
        let poses = robot.forward(&robot.zero_positions());
        let right = poses[robot.link("right_gripper").unwrap()].translation;
        assert!(
            close(right, [0.882_314_45, -1.077_317_6, 0.320_976], 1e-6),
            "{right:?}"
        );
        let elbow = poses[robot.link("left_lower_elbow").unwrap()].translation;
        assert!(
            close(elbow, [0.370_500_9, 0.565_502_17, 0.330_976], 1e-6),
            "{elbow:?}"
        );
    }

    /// s0 rotates the whole arm about the mount's vertical axis.
    #[test]
    fn s0_swings_the_arm_about_the_vertical() {
        let robot = baxter();
        let mut q = robot.zero_positions();
        let base = robot.forward(&q)[robot.link("left_gripper").unwrap()].translation;
        q[robot.joint("left_s0").unwrap()] = std::f64::consts::FRAC_PI_4;
        let swung = robot.forward(&q)[robot.link("left_gripper").unwrap()].translation;
        let pivot = robot.forward(&q)[robot.link("left_upper_shoulder").unwrap()].translation;
        // Same height, same distance from the pivot, turned by 45° about z.
        assert!((swung.z - base.z).abs() < 1e-9);
        let (a, b) = (base - pivot, swung - pivot);
        let ra = a.x.hypot(a.y);
        assert!((ra - b.x.hypot(b.y)).abs() < 1e-9);
        let turned = (b.y.atan2(b.x) - a.y.atan2(a.x)).rem_euclid(std::f64::consts::TAU);
        assert!(
            (turned - std::f64::consts::FRAC_PI_4).abs() < 1e-9,
            "{turned}"
        );
    }

    /// e1 = 90° folds the forearm down: the tip ends up below the elbow.
    #[test]
    fn e1_folds_the_forearm_down() {
        let robot = baxter();
        let mut q = robot.zero_positions();
        q[robot.joint("left_e1").unwrap()] = std::f64::consts::FRAC_PI_2;
        let poses = robot.forward(&q);
        let elbow = poses[robot.link("left_lower_elbow").unwrap()].translation;
        let tip = poses[robot.link("left_gripper").unwrap()].translation;
        let forearm = 0.10359 + 0.2707 + 0.115975 + 0.11355 + 0.025 + 0.095;
        assert!(
            (elbow.z - tip.z - forearm).abs() < 1e-6,
            "{elbow:?} {tip:?}"
        );
    }

    #[test]
    fn gravity_load_is_largest_at_the_shoulder_when_outstretched() {
        let robot = baxter();
        let poses = robot.forward(&robot.zero_positions());
        let tau = robot.gravity_torques(&poses);
        let s1 = tau[robot.joint("left_s1").unwrap()].abs();
        let e1 = tau[robot.joint("left_e1").unwrap()].abs();
        let w1 = tau[robot.joint("left_w1").unwrap()].abs();
        // ~20 kg of arm, centre of mass ~0.4 m out: tens of N m at s1.
        assert!(s1 > 20.0 && s1 < 100.0, "{s1}");
        assert!(s1 > e1 && e1 > w1, "{s1} {e1} {w1}");
        // s0's axis is vertical: gravity exerts no torque about it.
        assert!(tau[robot.joint("left_s0").unwrap()].abs() < 1e-9);
    }
}
