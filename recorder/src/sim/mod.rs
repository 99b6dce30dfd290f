//! The simulated Baxter + ZED: the embedded default robot.
//!
//! * [`robot`]: Baxter's kinematic tree from its URDF figures
//!   (`assets/robot/baxter.toml`), forward kinematics, gravity load;
//! * [`camera`]: the ZED on Baxter's head (`assets/camera/zed.toml`);
//! * [`scene`]: the paper's four scenes (`assets/scenes/*.toml`) with
//!   seeded clutter and colour distractors;
//! * [`raster`] and [`render`]: a CPU rasteriser drawing the arms as shaded
//!   solids over the scene, with exposure variation and sensor noise, and
//!   counting each part's visible pixels (the ground truth);
//! * [`motion`]: goals in or out of view, minimum-jerk moves, pauses;
//! * [`source`]: [`SimSource`], the whole robot as a stream of timed ROS
//!   messages, usable in-process or published over DDS.
//!
//! Everything follows from the seed: one seed, the same bytes.

pub mod camera;
pub mod math;
pub mod motion;
pub mod publish;
pub mod raster;
pub mod render;
pub mod rng;
pub mod robot;
pub mod scene;
pub mod source;

pub use camera::{CameraModel, Eye};
pub use robot::{Part, RobotModel};
pub use scene::SceneKind;
pub use source::{SimConfig, SimEvent, SimFrame, SimSource};
