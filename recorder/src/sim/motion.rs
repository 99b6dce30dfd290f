//! Arm motion like the paper's capture: random gripper goals inside the
//! camera's view (*self*) or outside it (*environment*), smooth
//! minimum-jerk moves between them and a pause at each goal.

use crate::sim::camera::CameraModel;
use selfsense_body::math::{Pose, Vec3};
use selfsense_body::probe::RobotProbe;
use selfsense_body::rng::Rng;
use selfsense_body::robot::{ARM_JOINT_SUFFIXES, RobotModel};

/// Height of the robot's table top in the base frame (see `assets/scenes`).
pub const TABLE_TOP_Z: f64 = -0.22;

/// Which arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// Left arm.
    Left,
    /// Right arm.
    Right,
}

impl Side {
    /// The joint-name prefix.
    #[must_use]
    pub fn prefix(self) -> &'static str {
        match self {
            Self::Left => "left",
            Self::Right => "right",
        }
    }

    /// The gripper-message name prefix (`l`/`r`).
    #[must_use]
    pub fn gripper_prefix(self) -> &'static str {
        match self {
            Self::Left => "l",
            Self::Right => "r",
        }
    }
}

/// One arm's seven joint angles, s0 … w2.
pub type ArmAngles = [f64; 7];

/// A goal: both arms' angles and the grippers' openings (0 closed … 1 open).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Goal {
    /// Left arm.
    pub left: ArmAngles,
    /// Right arm.
    pub right: ArmAngles,
    /// Left gripper opening.
    pub left_open: f64,
    /// Right gripper opening.
    pub right_open: f64,
    /// Whether the goal puts an arm in the camera's view.
    pub in_view: bool,
}

/// Ranges goals are drawn from, in the left arm's convention (the right arm mirrors s0, e0, w0, w2).
const SAMPLE_RANGES: [(f64, f64); 7] = [
    (-1.0, 0.6), // s0
    (-1.2, 0.7), // s1
    (-1.4, 1.4), // e0
    (0.0, 2.4),  // e1
    (-1.6, 1.6), // w0
    (-1.2, 2.0), // w1
    (-2.5, 2.5), // w2
];

/// Resting pose, tucked at the robot's sides, out of view.
const REST: ArmAngles = [0.75, -0.55, 0.0, 2.1, 0.0, 0.9, 0.0];

fn mirror(q: ArmAngles) -> ArmAngles {
    [-q[0], q[1], -q[2], q[3], -q[4], q[5], -q[6]]
}

/// Draws goals by rejection: forward kinematics decides visibility.
pub struct GoalSampler<'a> {
    robot: &'a RobotModel,
    camera: &'a CameraModel,
    camera_from_base: Pose,
    arm_joints: [[usize; 7]; 2],
    probe: RobotProbe,
    rng: Rng,
}

impl<'a> GoalSampler<'a> {
    /// A sampler for the camera at `camera_from_base`, judging what shows
    /// by the robot's collision model.
    #[must_use]
    pub fn new(
        robot: &'a RobotModel,
        camera: &'a CameraModel,
        camera_from_base: Pose,
        seed: u64,
    ) -> Self {
        Self::with_probe(
            robot,
            camera,
            camera_from_base,
            RobotProbe::new(robot, camera),
            seed,
        )
    }

    /// A sampler for the camera at `camera_from_base`, judging what shows
    /// by what `probe` draws (the robot as the simulator renders it).
    #[must_use]
    pub fn with_probe(
        robot: &'a RobotModel,
        camera: &'a CameraModel,
        camera_from_base: Pose,
        probe: RobotProbe,
        seed: u64,
    ) -> Self {
        let index = |side: Side| {
            ARM_JOINT_SUFFIXES.map(|s| {
                robot
                    .joint(&format!("{}_{s}", side.prefix()))
                    .expect("Baxter has every arm joint")
            })
        };
        Self {
            robot,
            camera,
            camera_from_base,
            arm_joints: [index(Side::Left), index(Side::Right)],
            probe,
            rng: Rng::new(seed, 0x6_0A15),
        }
    }

    /// The rest pose: both arms at the sides, out of view.
    #[must_use]
    pub fn rest(&self) -> Goal {
        Goal {
            left: REST,
            right: mirror(REST),
            left_open: 1.0,
            right_open: 1.0,
            in_view: false,
        }
    }

    /// Full joint vector (one entry per model joint) for both arms.
    #[must_use]
    pub fn positions(&self, left: &ArmAngles, right: &ArmAngles) -> Vec<f64> {
        let mut q = self.robot.zero_positions();
        for (side, angles) in [(0, left), (1, right)] {
            for (j, &a) in self.arm_joints[side].iter().zip(angles) {
                q[*j] = a;
            }
        }
        q
    }

    fn arm_points(&self, side: Side, poses: &[Pose]) -> Vec<Vec3> {
        // Link origins and shape ends of the arm: enough to tell where it is.
        let prefix = side.prefix();
        let mut points = Vec::new();
        for (i, link) in self.robot.links().iter().enumerate() {
            if !link.name.starts_with(prefix) || link.name.ends_with("arm_mount") {
                continue;
            }
            points.push(poses[i].translation);
            for shape in &link.shapes {
                let centre = shape.origin.translation;
                let axis = shape.origin.transform_vector(Vec3::new(0.0, 0.0, 1.0));
                let half = shape.geometry.half_length();
                points.push(poses[i].transform_point(centre + axis * half));
                points.push(poses[i].transform_point(centre - axis * half));
            }
        }
        points
    }

    /// How many of `points` project inside the image shrunk (`margin_px > 0`)
    /// or grown (`< 0`) by a margin.
    fn visible_count(&self, points: &[Vec3], margin_px: f64) -> usize {
        let (w, h) = (f64::from(self.camera.width), f64::from(self.camera.height));
        points
            .iter()
            .filter(|p| {
                let c = self.camera_from_base.transform_point(**p);
                c.z > 0.1
                    && self.camera.project(c).is_some_and(|(u, v)| {
                        u >= margin_px && v >= margin_px && u < w - margin_px && v < h - margin_px
                    })
            })
            .count()
    }

    /// A margin given in pixels of the ZED's 1280-wide image, at this camera's width.
    fn margin(&self, px_at_1280: f64) -> f64 {
        px_at_1280 * f64::from(self.camera.width) / 1280.0
    }

    fn plausible(&self, side: Side, points: &[Vec3]) -> bool {
        let camera_origin = self.camera_from_base.inverse().translation;
        points.iter().all(|p| {
            let clear_of_table = p.z > TABLE_TOP_Z + 0.04 || p.x < 0.3;
            let own_side = match side {
                Side::Left => p.y > -0.08,
                Side::Right => p.y < 0.08,
            };
            let clear_of_head = (*p - camera_origin).length() > 0.42;
            clear_of_table && own_side && clear_of_head && p.z > -0.9
        })
    }

    fn sample_arm(&mut self, side: Side, want_visible: bool, other: &ArmAngles) -> ArmAngles {
        for _ in 0..20_000 {
            let mut q = [0.0; 7];
            for (x, (lo, hi)) in q.iter_mut().zip(SAMPLE_RANGES) {
                *x = self.rng.range(lo, hi);
            }
            let q = if side == Side::Left { q } else { mirror(q) };
            let (left, right) = if side == Side::Left {
                (q, *other)
            } else {
                (*other, q)
            };
            let poses = self.robot.forward(&self.positions(&left, &right));
            let points = self.arm_points(side, &poses);
            if !self.plausible(side, &points) {
                continue;
            }
            let ok = if want_visible {
                // Gripper tip and wrist well inside the image, at arm's length,
                // and the gripper really seen (not hidden behind the arm).
                let tip = poses[self
                    .robot
                    .link(&format!("{}_gripper", side.prefix()))
                    .expect("gripper link")]
                .translation;
                let wrist = poses[self
                    .robot
                    .link(&format!("{}_wrist", side.prefix()))
                    .expect("wrist link")]
                .translation;
                let depth = self.camera_from_base.transform_point(tip).z;
                if self.visible_count(&[tip, wrist], self.margin(60.0)) < 2 || depth < 0.5 {
                    continue;
                }
                let (counts, total) = self.probe.visible(&self.camera_from_base, &poses);
                let gripper = match side {
                    Side::Left => counts[1],
                    Side::Right => counts[3],
                };
                f64::from(gripper) >= 0.003 * f64::from(total)
            } else {
                // Nothing of the arm near the image (a margin for its girth),
                // and nothing of it rendered.
                self.visible_count(&points, self.margin(-140.0)) == 0 && {
                    let (counts, _) = self.probe.visible(&self.camera_from_base, &poses);
                    let [arm, gripper] = match side {
                        Side::Left => [counts[0], counts[1]],
                        Side::Right => [counts[2], counts[3]],
                    };
                    arm + gripper == 0
                }
            };
            if ok {
                return q;
            }
        }
        // The ranges always admit both kinds; falling through means a broken asset.
        if side == Side::Left {
            REST
        } else {
            mirror(REST)
        }
    }

    /// A goal with an arm in view (`in_view`) or with both out of it.
    pub fn sample(&mut self, in_view: bool) -> Goal {
        let rest = self.rest();
        let (left, right) = if in_view {
            match self.rng.below(3) {
                0 => {
                    let l = self.sample_arm(Side::Left, true, &rest.right);
                    (l, self.sample_arm(Side::Right, false, &l))
                }
                1 => {
                    let r = self.sample_arm(Side::Right, true, &rest.left);
                    (self.sample_arm(Side::Left, false, &r), r)
                }
                _ => {
                    let l = self.sample_arm(Side::Left, true, &rest.right);
                    (l, self.sample_arm(Side::Right, true, &l))
                }
            }
        } else {
            let l = self.sample_arm(Side::Left, false, &rest.right);
            (l, self.sample_arm(Side::Right, false, &l))
        };
        Goal {
            left,
            right,
            left_open: if self.rng.chance(0.5) {
                1.0
            } else {
                self.rng.unit()
            },
            right_open: if self.rng.chance(0.5) {
                1.0
            } else {
                self.rng.unit()
            },
            in_view,
        }
    }

    /// Random in `[lo, hi)` from the sampler's stream.
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        self.rng.range(lo, hi)
    }
}

/// Minimum-jerk profile: position fraction, and its first and second
/// derivatives with respect to normalised time `s` in `[0, 1]`.
#[must_use]
pub fn min_jerk(s: f64) -> (f64, f64, f64) {
    let s = s.clamp(0.0, 1.0);
    let (s2, s3) = (s * s, s * s * s);
    (
        10.0 * s3 - 15.0 * s2 * s2 + 6.0 * s3 * s2,
        30.0 * s2 - 60.0 * s3 + 30.0 * s2 * s2,
        60.0 * s - 180.0 * s2 + 120.0 * s3,
    )
}

/// A move from one goal to the next followed by a pause, in seconds from the session start.
#[derive(Debug, Clone, Copy)]
pub struct Segment {
    /// Where it starts.
    pub from: Goal,
    /// Where it ends.
    pub to: Goal,
    /// Start of the move.
    pub start_secs: f64,
    /// Duration of the move.
    pub move_secs: f64,
    /// Pause at the goal after the move.
    pub pause_secs: f64,
}

/// Joint angles, velocities and accelerations of both arms at one instant.
#[derive(Debug, Clone, Copy)]
pub struct ArmState {
    /// Angles (left, right).
    pub q: [ArmAngles; 2],
    /// Velocities, rad/s.
    pub qd: [ArmAngles; 2],
    /// Accelerations, rad/s².
    pub qdd: [ArmAngles; 2],
    /// Gripper openings (left, right).
    pub open: [f64; 2],
    /// Whether the current segment's goal is in view.
    pub goal_in_view: bool,
    /// Whether the arms are at rest at a goal.
    pub at_goal: bool,
}

impl Segment {
    /// Duration of a move: the slowest joint at a comfortable speed,
    /// never shorter than 1.2 s.
    #[must_use]
    pub fn move_duration(from: &Goal, to: &Goal, speed_rad_per_sec: f64) -> f64 {
        let largest = from
            .left
            .iter()
            .zip(&to.left)
            .chain(from.right.iter().zip(&to.right))
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        // Minimum jerk peaks at 1.875× the mean speed.
        (1.875 * largest / speed_rad_per_sec).max(1.2)
    }

    /// The end of this segment (move plus pause).
    #[must_use]
    pub fn end_secs(&self) -> f64 {
        self.start_secs + self.move_secs + self.pause_secs
    }

    /// State at `t_secs` (clamped into the segment).
    #[must_use]
    pub fn state(&self, t_secs: f64) -> ArmState {
        let s = ((t_secs - self.start_secs) / self.move_secs).clamp(0.0, 1.0);
        let (f, fd, fdd) = min_jerk(s);
        let (fd, fdd) = (fd / self.move_secs, fdd / (self.move_secs * self.move_secs));
        let mut state = ArmState {
            q: [[0.0; 7]; 2],
            qd: [[0.0; 7]; 2],
            qdd: [[0.0; 7]; 2],
            open: [
                self.from.left_open + (self.to.left_open - self.from.left_open) * f,
                self.from.right_open + (self.to.right_open - self.from.right_open) * f,
            ],
            goal_in_view: self.to.in_view,
            at_goal: s >= 1.0,
        };
        for (arm, (a, b)) in [
            (&self.from.left, &self.to.left),
            (&self.from.right, &self.to.right),
        ]
        .into_iter()
        .enumerate()
        {
            for j in 0..7 {
                let d = b[j] - a[j];
                state.q[arm][j] = a[j] + d * f;
                state.qd[arm][j] = d * fd;
                state.qdd[arm][j] = d * fdd;
            }
        }
        state
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn min_jerk_starts_and_ends_at_rest() {
        let (p0, v0, a0) = min_jerk(0.0);
        let (p1, v1, a1) = min_jerk(1.0);
        assert_eq!((p0, v0, a0), (0.0, 0.0, 0.0));
        assert!((p1 - 1.0).abs() < 1e-12 && v1.abs() < 1e-12 && a1.abs() < 1e-9);
        assert!((min_jerk(0.5).1 - 1.875).abs() < 1e-12);
    }
}
