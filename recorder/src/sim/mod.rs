//! The simulated Baxter + ZED, a source of recordings beside DDS. The body
//! it moves (kinematics, camera model, rasteriser, probe) is
//! `selfsense_body`'s.
//!
//! * [`camera`]: the ZED's frames, topics and `CameraInfo` messages;
//! * [`scene`]: scenes with seeded clutter and colour distractors: the
//!   paper's four built in (`assets/scenes/*.toml`), or any scene file in
//!   that format (`--scene-file`);
//! * [`life`]: what moves in a scene file's scene and is not the robot:
//!   people walking past, objects being placed;
//! * [`render`]: the arms drawn as shaded solids over the scene, with
//!   exposure variation and sensor noise, and each part's visible pixels
//!   (the ground truth);
//! * [`motion`]: goals in or out of view, minimum-jerk moves, pauses;
//! * [`source`]: [`SimSource`], the whole robot as a stream of timed ROS
//!   messages, usable in-process or published over DDS;
//! * [`rig`]: how the simulated robot and camera differ from what the
//!   labeller assumes ([`rig::Rig`]: the camera's true mount, clocks,
//!   encoder noise, exposure, and the images' motion blur ([`render`]),
//!   JPEG ([`jpeg`]) and shadows ([`shadow`])).
//!
//! Everything follows from the seed: one seed, the same bytes.

pub mod camera;
pub mod jpeg;
pub mod life;
pub mod motion;
pub mod publish;
pub mod render;
pub mod rig;
pub mod scene;
pub mod shadow;
pub mod source;

pub use camera::{CameraModel, Eye};
pub use scene::SceneKind;
pub use selfsense_body::{Part, RobotModel};
pub use source::{SimConfig, SimEvent, SimFrame, SimSource};
