//! # selfsense-body
//!
//! The robot's body, shared by the simulator, the labeller and the model:
//!
//! * [`robot`]: Baxter's kinematic tree from its URDF figures
//!   (`assets/robot/baxter.toml`), or another robot's from a file in that
//!   form, forward kinematics, gravity load;
//! * [`urdf`]: a robot read straight from a URDF;
//! * [`camera`]: the ZED and its mount on Baxter's head
//!   (`assets/camera/zed.toml`), or another camera from a file in that
//!   form, projection;
//! * [`setup`]: a robot and camera loaded together (built in or from
//!   files), with each file's name and SHA-256 ([`setup::SetupOrigin`]);
//! * [`math`]: vectors, rotations and poses;
//! * [`meshes`]: Baxter's visual meshes (`assets/robot/baxter-meshes.bin`),
//!   the simulator's mesh look ([`meshes::RobotLook`]);
//! * [`raster`]: a CPU triangle rasteriser with depth and part ids;
//! * [`probe`]: the robot alone at low resolution, each part's visible
//!   pixels (what the automatic labels and the simulator's goals use);
//! * [`rng`]: the seeded generator everything random follows;
//! * [`stats`]: the nearest-rank percentile every report uses.
//!
//! It depends on no other crate of ours.

#![cfg_attr(
    test,
    allow(
        clippy::unwrap_used,
        clippy::naive_bytecount,
        clippy::float_cmp,
        clippy::type_complexity,
        clippy::unreadable_literal,
        reason = "test code favours plain arithmetic and literal figures"
    )
)]

pub mod camera;
pub mod error;
pub mod math;
pub mod meshes;
pub mod probe;
pub mod raster;
pub mod rng;
pub mod robot;
pub mod setup;
pub mod stats;
pub mod urdf;

pub use camera::{CameraModel, Eye};
pub use error::{Error, Result};
pub use rng::splitmix64;
pub use robot::{Part, RobotModel};
pub use setup::{Setup, SetupOrigin};
