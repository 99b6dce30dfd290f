//! The simulator's looks: Baxter's visual meshes against the primitives.

#![allow(
    clippy::unwrap_used,
    clippy::naive_bytecount,
    reason = "test code panics on purpose and counts plainly"
)]

use std::sync::Arc;

use selfsense_body::Setup;
use selfsense_body::meshes::{RobotLook, look_shapes};
use selfsense_body::probe::UNCOUNTED_ID;
use selfsense_recorder::session::SessionClass;
use selfsense_recorder::sim::render::{CYLINDER_SEGMENTS, Renderer};
use selfsense_recorder::sim::scene::Scene;
use selfsense_recorder::sim::{
    CameraModel, Eye, RobotModel, SceneKind, SimConfig, SimFrame, SimSource,
};

fn config(look: RobotLook, seed: u64) -> SimConfig {
    SimConfig {
        scene: SceneKind::FrontTowel,
        class: SessionClass::SelfInView,
        seed,
        fps: 15,
        duration_secs: 6.0,
        width: 320,
        height: 180,
        look,
        ..SimConfig::default()
    }
}

/// Frames at the first two goals (the arms in view).
fn frames(config: SimConfig) -> Vec<SimFrame> {
    let mut source = SimSource::new(config).unwrap();
    let times: Vec<f64> = source
        .segments()
        .iter()
        .take(2)
        .map(|s| s.start_secs + s.move_secs + s.pause_secs / 2.0)
        .collect();
    times.into_iter().map(|t| source.frame_at(t)).collect()
}

#[test]
fn the_mesh_look_gives_the_same_bytes_for_the_same_seed() {
    let a = frames(config(RobotLook::Meshes, 5));
    let b = frames(config(RobotLook::Meshes, 5));
    for (a, b) in a.iter().zip(&b) {
        assert_eq!(a.left.data, b.left.data);
        assert_eq!(
            a.right.as_ref().map(|r| &r.data),
            b.right.as_ref().map(|r| &r.data)
        );
        assert_eq!(a.ground_truth.visible_pixels, b.ground_truth.visible_pixels);
    }
}

#[test]
fn the_mesh_look_changes_the_pixels_and_the_ground_truth() {
    let meshes = frames(config(RobotLook::Meshes, 8));
    let primitives = frames(config(RobotLook::Primitives, 8));
    for (m, p) in meshes.iter().zip(&primitives) {
        assert!(m.ground_truth.is_self && p.ground_truth.is_self);
        assert_ne!(m.ground_truth.visible_pixels, p.ground_truth.visible_pixels);
        let differ = m
            .left
            .data
            .chunks_exact(4)
            .zip(p.left.data.chunks_exact(4))
            .filter(|(a, b)| a != b)
            .count();
        let robot: u32 = p.ground_truth.visible_pixels.iter().sum();
        // The sensor noise is the seed's in both: only the robot differs.
        assert!(
            differ as f64 > 0.3 * f64::from(robot),
            "{differ} of {robot}"
        );
        assert!(robot > 200, "{robot}");
        // The same motion: both show the robot in roughly as many pixels.
        let mesh_robot: u32 = m.ground_truth.visible_pixels.iter().sum();
        let ratio = f64::from(mesh_robot) / f64::from(robot);
        assert!((0.7..2.5).contains(&ratio), "{mesh_robot} vs {robot}");
    }
}

/// A camera on the head looking straight down sees the torso: drawn in the
/// mesh look, with no part's id, and counted in no part's pixels.
#[test]
fn the_torso_is_drawn_and_counted_as_no_part() {
    let robot = RobotModel::baxter().unwrap();
    let toml = CameraModel::zed_toml()
        .replace("mount_pitch_down_rad = 0.55", "mount_pitch_down_rad = 1.45");
    let camera = CameraModel::from_toml(&toml).unwrap().scaled(320, 180);
    let scene = Scene::build(SceneKind::InLab, 1).unwrap();
    let shapes = look_shapes(&robot, RobotLook::Meshes, CYLINDER_SEGMENTS).unwrap();
    let mut renderer = Renderer::with_shapes(&robot, &camera, &scene, shapes, 1).unwrap();
    let rest = robot.forward(&robot.zero_positions());
    let image = renderer.render(Eye::Left, &rest, 1.0, 3);
    let torso = image.ids.iter().filter(|&&id| id == UNCOUNTED_ID).count();
    let parts = image
        .ids
        .iter()
        .filter(|&&id| (1..=4).contains(&id))
        .count();
    assert!(torso > 1000, "{torso} torso pixels");
    assert_eq!(image.visible_pixels.iter().sum::<u32>() as usize, parts);
    // The primitives have no torso: those pixels are the scene there.
    let mut plain = Renderer::new(&robot, &camera, &scene, 1).unwrap();
    let without = plain.render(Eye::Left, &rest, 1.0, 3);
    let changed = image
        .ids
        .iter()
        .enumerate()
        .filter(|&(i, &id)| {
            id == UNCOUNTED_ID && image.bgra[4 * i..4 * i + 3] != without.bgra[4 * i..4 * i + 3]
        })
        .count();
    assert!(changed as f64 > 0.9 * torso as f64, "{changed} of {torso}");
}

#[test]
fn a_robot_without_baxters_links_is_refused_in_the_mesh_look() {
    let toml = RobotModel::baxter_toml().replace("left_lower_elbow", "left_forearm_root");
    let robot = RobotModel::from_toml(&toml).unwrap();
    let setup = Setup {
        camera: CameraModel::zed().unwrap(),
        robot,
        origin: Setup::built_in().unwrap().origin,
        warnings: Vec::new(),
    };
    let setup = Arc::new(setup);
    let refused = SimSource::new(SimConfig {
        setup: Some(setup.clone()),
        ..config(RobotLook::Meshes, 1)
    })
    .err()
    .unwrap()
    .to_string();
    assert!(refused.contains("left_lower_elbow"), "{refused}");
    assert!(refused.contains("--robot-look primitives"), "{refused}");
    assert!(
        SimSource::new(SimConfig {
            setup: Some(setup),
            ..config(RobotLook::Primitives, 1)
        })
        .is_ok()
    );
}
