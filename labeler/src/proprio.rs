//! The proprioception the network takes, defined once: [`PROPRIO_LEN`]
//! (51) `f32` per sample — for each of Baxter's 17 joints in
//! [`BAXTER_JOINT_NAMES`] order, its velocity, effort and position
//! (the reference code's layout). The dataset builder writes it
//! (`proprio.f32`), the model normalises and takes it, the live engine
//! builds it from each frame's joint state; all of them through
//! [`Proprio`], none by index arithmetic.

use selfsense_recorder::ros2msg::JointState;
use selfsense_recorder::topics::BAXTER_JOINT_NAMES;

/// Joints in the proprioception.
pub const JOINTS: usize = BAXTER_JOINT_NAMES.len();

/// Values per joint: velocity, effort, position.
const PER_JOINT: usize = 3;

/// Proprioception values per sample: 17 joints × (velocity, effort, position).
pub const PROPRIO_LEN: usize = JOINTS * PER_JOINT;

/// Where each quantity sits among a joint's values.
const VELOCITY: usize = 0;
const EFFORT: usize = 1;
const POSITION: usize = 2;

/// One sample's proprioception, in the stored layout.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Proprio([f32; PROPRIO_LEN]);

/// A joint of [`BAXTER_JOINT_NAMES`] that a joint state does not name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MissingJoint(pub &'static str);

/// One joint's values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointReading {
    /// Its name, from [`BAXTER_JOINT_NAMES`].
    pub name: &'static str,
    /// rad/s.
    pub velocity: f32,
    /// N m.
    pub effort: f32,
    /// rad.
    pub position: f32,
}

impl Proprio {
    /// The values of a joint state naming all 17 joints, in any order (a
    /// full joint state, `session::is_full_joint_state`); a quantity the
    /// message does not carry reads 0.
    ///
    /// # Errors
    /// A joint is missing: the first, by name.
    pub fn from_joint_state(joints: &JointState) -> Result<Self, MissingJoint> {
        let mut out = [0f32; PROPRIO_LEN];
        for (j, name) in BAXTER_JOINT_NAMES.iter().enumerate() {
            let k = joints.index_of(name).ok_or(MissingJoint(name))?;
            let value = |v: &[f64]| v.get(k).copied().unwrap_or(0.0) as f32;
            let at = j * PER_JOINT;
            out[at + VELOCITY] = value(&joints.velocity);
            out[at + EFFORT] = value(&joints.effort);
            out[at + POSITION] = value(&joints.position);
        }
        Ok(Self(out))
    }

    /// Stored values (`proprio.f32`'s, a dataset reader's), taken as they are.
    ///
    /// # Errors
    /// Not [`PROPRIO_LEN`] of them; the count found.
    pub fn from_slice(values: &[f32]) -> Result<Self, usize> {
        values.try_into().map(Self).map_err(|_| values.len())
    }

    /// The 51 values in the stored layout.
    #[must_use]
    pub fn values(&self) -> &[f32; PROPRIO_LEN] {
        &self.0
    }

    /// The 51 values in the reference code's layout: three blocks of
    /// [`JOINTS`], every velocity, then every effort, then every position,
    /// joints in [`BAXTER_JOINT_NAMES`] order.
    #[must_use]
    pub fn in_blocks(&self) -> [f32; PROPRIO_LEN] {
        let mut out = [0f32; PROPRIO_LEN];
        for j in 0..JOINTS {
            out[j] = self.velocity(j);
            out[JOINTS + j] = self.effort(j);
            out[2 * JOINTS + j] = self.position(j);
        }
        out
    }

    /// Velocity of joint `j` (index into [`BAXTER_JOINT_NAMES`]), rad/s.
    #[must_use]
    pub fn velocity(&self, j: usize) -> f32 {
        self.0[j * PER_JOINT + VELOCITY]
    }

    /// Effort of joint `j`, N m.
    #[must_use]
    pub fn effort(&self, j: usize) -> f32 {
        self.0[j * PER_JOINT + EFFORT]
    }

    /// Position of joint `j`, rad.
    #[must_use]
    pub fn position(&self, j: usize) -> f32 {
        self.0[j * PER_JOINT + POSITION]
    }

    /// Every joint's position in [`BAXTER_JOINT_NAMES`] order, rad (what the
    /// arm masks are drawn from).
    #[must_use]
    pub fn positions(&self) -> Vec<f64> {
        (0..JOINTS).map(|j| f64::from(self.position(j))).collect()
    }

    /// Every joint with its values, in [`BAXTER_JOINT_NAMES`] order.
    pub fn joints(&self) -> impl Iterator<Item = JointReading> + '_ {
        BAXTER_JOINT_NAMES
            .iter()
            .enumerate()
            .map(|(j, name)| JointReading {
                name,
                velocity: self.velocity(j),
                effort: self.effort(j),
                position: self.position(j),
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(order: impl Iterator<Item = usize>) -> JointState {
        let order: Vec<usize> = order.collect();
        JointState {
            name: order
                .iter()
                .map(|&j| BAXTER_JOINT_NAMES[j].to_owned())
                .collect(),
            position: order.iter().map(|&j| j as f64).collect(),
            velocity: order.iter().map(|&j| j as f64 * 0.5).collect(),
            effort: Vec::new(),
            ..JointState::default()
        }
    }

    #[test]
    #[expect(
        clippy::float_cmp,
        reason = "small integers and halves are exact in f32"
    )]
    fn the_layout_is_velocity_effort_position_per_joint_in_baxter_order() {
        let p = Proprio::from_joint_state(&state((0..JOINTS).rev())).unwrap();
        assert_eq!(PROPRIO_LEN, 51);
        for j in 0..JOINTS {
            assert_eq!(p.values()[3 * j], j as f32 * 0.5);
            assert_eq!(p.values()[3 * j + 1], 0.0, "no efforts: 0");
            assert_eq!(p.values()[3 * j + 2], j as f32);
        }
        let left_e0 = p.joints().find(|r| r.name == "left_e0").unwrap();
        assert_eq!((left_e0.velocity, left_e0.position), (1.0, 2.0));
        assert_eq!(p.positions()[16], 16.0);
        assert_eq!(Proprio::from_slice(p.values()), Ok(p));
        assert_eq!(Proprio::from_slice(&[0.0; 3]), Err(3));
        let blocks = p.in_blocks();
        for j in 0..JOINTS {
            assert_eq!(blocks[j], j as f32 * 0.5, "velocities first");
            assert_eq!(blocks[JOINTS + j], 0.0, "then efforts");
            assert_eq!(blocks[2 * JOINTS + j], j as f32, "then positions");
        }
    }

    #[test]
    fn a_missing_joint_is_named() {
        assert_eq!(
            Proprio::from_joint_state(&state(0..JOINTS - 1)),
            Err(MissingJoint("torso_t0"))
        );
    }
}
