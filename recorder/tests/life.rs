//! Scenes with life: walkers and placed objects move with the session's
//! time, hide the robot where they are nearer and are never counted as it;
//! the room textures; the example scene; the scene files' checks.

#![allow(
    clippy::unwrap_used,
    clippy::float_cmp,
    reason = "test helpers panic on purpose"
)]

use std::sync::Arc;

use selfsense_body::math::{Pose, Vec3};
use selfsense_recorder::session::SessionClass;
use selfsense_recorder::sim::life::MOVER_ID;
use selfsense_recorder::sim::render::{FrameLook, RenderedImage, Renderer};
use selfsense_recorder::sim::scene::{Scene, SceneDescription};
use selfsense_recorder::sim::{CameraModel, Eye, RobotModel, SimConfig, SimEvent, SimSource};

const WALKWAY: &str = include_str!("../../assets/scenes/walkway.toml");
const W: u32 = 320;
const H: u32 = 180;

/// A bare room: floor and far wall, no clutter, then `life`.
fn room(life: &str) -> String {
    format!(
        r#"name = "test room"
ambient = 0.35
key_light = [-0.2, 0.3, 1.0]
key_intensity = 0.6
warmth = 0.0

[[object]]
kind = "box"
size = [10.0, 10.0, 0.02]
center = [2.5, 0.0, -0.96]
material = "planks"
color = [160, 120, 80]

[[object]]
kind = "box"
size = [0.1, 8.0, 3.0]
center = [3.4, 0.0, 0.5]
material = "brick"
color = [150, 72, 52]
color2 = [190, 184, 172]

[clutter]
count = [0, 0]
region_min = [0.4, -0.8]
region_max = [1.2, 0.8]
surface_z = -0.22
size = [0.03, 0.1]
palette = []

{life}
"#
    )
}

const WALKER: &str = r"
[[walker]]
from = [2.4, 3.5]
to = [2.4, -3.5]
floor_z = -0.95
speed = 1.4
start_secs = [1.0, 1.0]
";

const CUP: &str = r#"
[[placed]]
kind = "cylinder"
radius = 0.05
height = 0.12
at = [0.9, 0.1]
surface_z = -0.22
drop_m = 0.5
lower_secs = 1.0
start_secs = [1.5, 1.5]
color = [40, 90, 200]
hand = [198, 150, 122]

[[object]] # the table it lands on
kind = "box"
size = [0.9, 1.8, 0.04]
center = [0.8, 0.0, -0.24]
material = "wood"
color = [150, 112, 76]
"#;

fn described(text: &str) -> SceneDescription {
    SceneDescription::from_toml(text).unwrap()
}

fn renderer(text: &str, seed: u64) -> (Renderer, Vec<Pose>) {
    let robot = RobotModel::baxter().unwrap();
    let camera = CameraModel::zed().unwrap().scaled(W, H);
    let scene = Scene::place(&described(text), 0).unwrap();
    let renderer = Renderer::new(&robot, &camera, &scene, seed).unwrap();
    // The rest pose: the arms out of view.
    let source = SimSource::new(SimConfig {
        class: SessionClass::Environment,
        width: W,
        height: H,
        ..SimConfig::default()
    })
    .unwrap();
    let rest = robot.forward(&source.model_positions(0.0));
    (renderer, rest)
}

fn look(scene_secs: f64) -> FrameLook<'static> {
    FrameLook {
        exposure: 1.0,
        white_balance: [1.0; 3],
        blur_poses: &[],
        shadowed: &[],
        jpeg_quality: 0,
        scene_secs,
    }
}

/// The mover's pixels: their count and centroid.
fn movers(image: &RenderedImage) -> (usize, f64, f64) {
    let (mut n, mut sx, mut sy) = (0usize, 0.0, 0.0);
    for (i, &id) in image.ids.iter().enumerate() {
        if id == MOVER_ID {
            n += 1;
            sx += (i % W as usize) as f64;
            sy += (i / W as usize) as f64;
        }
    }
    (n, sx / n.max(1) as f64, sy / n.max(1) as f64)
}

#[test]
fn a_walker_moves_across_the_frames_where_it_is() {
    let (mut renderer, rest) = renderer(&room(WALKER), 5);
    let life = renderer.life().unwrap().clone();
    let before = renderer.render_with(Eye::Left, &rest, &look(0.5), 9);
    assert_eq!(movers(&before).0, 0, "nobody walks before the start");
    assert!(life.walker_position(0, 0.5).is_none());
    let camera = renderer.camera().clone();
    let camera_from_base = renderer.camera_from_base(Eye::Left);
    let mut last_x = f64::NEG_INFINITY;
    let mut previous: Option<RenderedImage> = None;
    for t in [2.6, 3.1, 3.6] {
        let image = renderer.render_with(Eye::Left, &rest, &look(t), 9);
        let (n, x, _) = movers(&image);
        assert!(n > 500, "t {t}: the walker covers {n} pixels");
        assert_eq!(image.visible_pixels, [0; 4], "a walker is not the robot");
        // Walking from the robot's left to its right: rightwards in the image.
        assert!(x > last_x + 10.0, "t {t}: centroid {x} after {last_x}");
        last_x = x;
        // The centroid sits over the walker's place.
        let chest = life.walker_position(0, t).unwrap() + Vec3::new(0.0, 0.0, 1.1);
        let (u, _) = camera
            .project(camera_from_base.transform_point(chest))
            .unwrap();
        assert!((u - x).abs() < 20.0, "t {t}: drawn at {x}, walks at {u}");
        // Same noise: the pixels that change are the walker's, then or now.
        if let Some(prev) = &previous {
            let mut changed = 0;
            for i in 0..image.ids.len() {
                if image.bgra[4 * i..4 * i + 3] != prev.bgra[4 * i..4 * i + 3] {
                    changed += 1;
                    assert!(
                        image.ids[i] == MOVER_ID || prev.ids[i] == MOVER_ID,
                        "t {t}: pixel {i} changed away from the walker"
                    );
                }
            }
            assert!(changed > 500, "t {t}: {changed} pixels changed");
        }
        previous = Some(image);
    }
    // Past the far side the walker has left.
    let after = renderer.render_with(Eye::Left, &rest, &look(7.0), 9);
    assert_eq!(movers(&after).0, 0);
    assert_eq!(after.bgra, before.bgra);
}

/// A walker between the camera and the arms: the arm pixels it hides are
/// not counted, exactly.
#[test]
fn a_walker_hides_the_arm_and_the_truth_counts_fall() {
    let near_walker = r"
[[walker]]
from = [0.5, 3.0]
to = [0.5, -3.0]
floor_z = -0.95
height = 1.8
speed = 0.5
start_secs = [0.0, 0.0]
";
    let config = |text: &str| SimConfig {
        scene_file: Some(Arc::new(described(text))),
        class: SessionClass::SelfInView,
        seed: 4,
        width: W,
        height: H,
        fps: 15,
        duration_secs: 12.0,
        stereo: false,
        ..SimConfig::default()
    };
    let mut with = SimSource::new(config(&room(near_walker))).unwrap();
    let mut without = SimSource::new(config(&room(""))).unwrap();
    let (mut hidden_frames, mut least_ratio) = (0, 1.0f64);
    for step in 0..24 {
        let t = 0.5 * f64::from(step);
        let a = with.frame_at(t);
        let b = without.frame_at(t);
        let (seen, all) = (&a.ground_truth, &b.ground_truth);
        for (p, (x, y)) in seen
            .visible_pixels
            .iter()
            .zip(&all.visible_pixels)
            .enumerate()
        {
            assert!(x <= y, "t {t}: part {p} gained pixels behind a walker");
        }
        let (x, y): (u32, u32) = (
            seen.visible_pixels.iter().sum(),
            all.visible_pixels.iter().sum(),
        );
        if y > 200 && x < y {
            hidden_frames += 1;
            least_ratio = least_ratio.min(f64::from(x) / f64::from(y));
        }
        if !seen.is_self {
            assert!(x < y || !all.is_self, "t {t}: is_self follows the counts");
        }
    }
    assert!(
        hidden_frames >= 2,
        "the walker hid the arms in {hidden_frames} frames"
    );
    assert!(
        least_ratio < 0.7,
        "at most {least_ratio} of the arms hidden"
    );

    // The same, pixel by pixel: what falls is what the walker covers.
    let (mut walked, _) = renderer(&room(near_walker), 4);
    let (mut plain, _) = renderer(&room(""), 4);
    let robot = RobotModel::baxter().unwrap();
    let mut checked = 0;
    for step in 0..24 {
        let t = 0.5 * f64::from(step);
        let poses = robot.forward(&with.model_positions(t));
        let a = walked.render_with(Eye::Left, &poses, &look(t), 3);
        let b = plain.render_with(Eye::Left, &poses, &look(t), 3);
        let mut hidden = [0u32; 4];
        for (i, (&x, &y)) in a.ids.iter().zip(&b.ids).enumerate() {
            if x != 0 && x != MOVER_ID {
                assert_eq!(x, y, "pixel {i}: robot where the plain render has none");
            }
            if x == MOVER_ID && (1..=4).contains(&y) {
                hidden[usize::from(y) - 1] += 1;
            }
        }
        for (p, h) in hidden.iter().enumerate() {
            assert_eq!(
                a.visible_pixels[p] + h,
                b.visible_pixels[p],
                "t {t} part {p}"
            );
        }
        checked += usize::from(hidden.iter().any(|&h| h > 0));
    }
    assert!(checked >= 2, "{checked} frames with hidden arm pixels");
}

#[test]
fn a_placed_object_comes_to_rest_on_the_table() {
    let (mut renderer, rest) = renderer(&room(CUP), 2);
    let life = renderer.life().unwrap().clone();
    assert!(life.placed_pose(0, 1.4).is_none());
    let at_rest = life.placed_at_rest_secs(0).unwrap();
    assert!((at_rest - 2.5).abs() < 1e-9);
    let start = life.placed_pose(0, 1.5).unwrap().translation;
    let mid = life.placed_pose(0, 2.0).unwrap().translation;
    let end = life.placed_pose(0, at_rest).unwrap().translation;
    assert!((start.z - (-0.22 + 0.06 + 0.5)).abs() < 1e-9, "{start:?}");
    assert!(start.z > mid.z && mid.z > end.z);
    // Its bottom on the table's top, and there it stays.
    assert!((end.z - 0.06 - (-0.22)).abs() < 1e-9, "{end:?}");
    for t in [3.0, 10.0, 1000.0] {
        assert_eq!(
            life.placed_pose(0, t).unwrap(),
            life.placed_pose(0, at_rest).unwrap()
        );
    }
    let image = |r: &mut Renderer, t: f64| r.render_with(Eye::Left, &rest, &look(t), 1);
    assert_eq!(movers(&image(&mut renderer, 1.0)).0, 0, "nothing before");
    let (lowering, lowering_y) = {
        let (n, _, y) = movers(&image(&mut renderer, 2.0));
        (n, y)
    };
    // The hand has withdrawn a lowering's time after the cup came to rest.
    let settled = image(&mut renderer, at_rest + 1.1);
    let later = image(&mut renderer, 60.0);
    assert_eq!(settled.ids, later.ids);
    assert_eq!(settled.bgra, later.bgra);
    let (n, _, y) = movers(&later);
    assert!(n > 30, "the cup covers {n} pixels");
    assert!(lowering > n, "the hand is drawn while it lowers");
    assert!(
        lowering_y < y,
        "it is lowered from above: {lowering_y} then {y}"
    );
}

#[test]
fn the_same_seed_gives_the_same_bytes_with_life() {
    let config = |seed: u64| SimConfig {
        scene_file: Some(Arc::new(described(WALKWAY))),
        class: SessionClass::Mixed,
        seed,
        width: 160,
        height: 90,
        fps: 15,
        duration_secs: 4.0,
        ..SimConfig::default()
    };
    let frames = |seed: u64| -> Vec<Vec<u8>> {
        SimSource::new(config(seed))
            .unwrap()
            .filter_map(|e| match e {
                SimEvent::Frame(f) => Some(f.left.data),
                _ => None,
            })
            .collect()
    };
    let a = frames(8);
    assert_eq!(a.len(), 60);
    assert_eq!(a, frames(8));
    // The session's seed draws when the walkers set off.
    let (r1, _) = renderer(WALKWAY, 8);
    let (r2, _) = renderer(WALKWAY, 9);
    let when = |r: &Renderer| {
        (0..200)
            .map(|k| r.life().unwrap().walker_position(0, 0.05 * f64::from(k)))
            .collect::<Vec<_>>()
    };
    assert_ne!(when(&r1), when(&r2));
}

#[test]
fn the_example_scene_loads_from_its_file() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/scenes/walkway.toml");
    let description = SceneDescription::load(&path).unwrap();
    assert_eq!(description.name(), "walkway");
    let scene = Scene::place(&description, 0).unwrap();
    assert!(!scene.life.is_empty());
}

#[test]
fn room_textures_vary_and_follow_the_seed() {
    for material in ["tiles", "brick", "planks", "plaster"] {
        let wall = |material: &str| {
            format!(
                "{}\n[[object]]\nkind = \"box\"\nsize = [0.05, 6.0, 3.0]\ncenter = [2.0, 0.0, 0.0]\nmaterial = \"{material}\"\ncolor = [180, 150, 120]\ncolor2 = [90, 90, 90]\n",
                room("")
                    .replace("material = \"planks\"", "material = \"solid\"")
                    .replace("material = \"brick\"", "material = \"solid\"")
            )
        };
        let camera = CameraModel::zed().unwrap().scaled(W, H);
        let robot = RobotModel::baxter().unwrap();
        let base_from_eye = camera
            .base_from_eye(&robot, &robot.forward(&robot.zero_positions()), Eye::Left)
            .unwrap();
        let k = selfsense_body::raster::Intrinsics {
            fx: camera.fx,
            fy: camera.fy,
            cx: camera.cx,
            cy: camera.cy,
        };
        let render = |text: &str, layout: u64| {
            Scene::place(&described(text), layout)
                .unwrap()
                .render(&base_from_eye, &k, W as usize, H as usize)
                .color
        };
        let textured = render(&wall(material), 1);
        let solid = render(&wall("solid"), 1);
        let mut shades: Vec<[u32; 3]> = textured
            .iter()
            .zip(&solid)
            .filter(|(a, b)| a != b)
            .map(|(a, _)| a.map(|c| c.round() as u32))
            .collect();
        let differing = shades.len();
        shades.sort_unstable();
        shades.dedup();
        assert!(
            differing > 2000,
            "{material}: {differing} pixels differ from solid"
        );
        assert!(shades.len() > 8, "{material}: {} shades", shades.len());
        assert_eq!(
            textured,
            render(&wall(material), 1),
            "{material}: not seeded"
        );
        assert_ne!(
            textured,
            render(&wall(material), 2),
            "{material}: seed changes nothing"
        );
    }
}

#[test]
fn bad_life_values_are_errors_naming_the_key() {
    let good = room(&format!("{WALKER}{CUP}"));
    described(&good);
    for (from, to, words) in [
        (
            "speed = 1.4",
            "speed = 9.0",
            &["[[walker]] 0", "speed", "0.2 to 3"][..],
        ),
        (
            "floor_z = -0.95\nspeed",
            "floor_z = -0.95\nheight = 5.0\nspeed",
            &["height"],
        ),
        (
            "start_secs = [1.0, 1.0]",
            "start_secs = [3.0, 1.0]",
            &["start_secs"],
        ),
        (
            "speed = 1.4",
            "speed = 1.4\nevery_secs = 2.0",
            &["every_secs", "walk"],
        ),
        ("speed = 1.4", "sped = 1.4", &["sped"]),
        ("to = [2.4, -3.5]", "to = [2.4, 3.5]", &["from and to"]),
        (
            "kind = \"cylinder\"\nradius = 0.05",
            "kind = \"sphere\"\nradius = 0.05",
            &["[[placed]] 0", "kind"],
        ),
        ("drop_m = 0.5", "drop_m = -1.0", &["drop_m"]),
        ("lower_secs = 1.0", "lower_secs = 0.0", &["lower_secs"]),
        ("at = [0.9, 0.1]", "at = [0.9, 1e9]", &["at"]),
        (
            "material = \"wood\"",
            "material = \"granite\"",
            &["granite", "tiles"],
        ),
    ] {
        assert_eq!(good.matches(from).count(), 1, "{from}");
        let bad = good.replacen(from, to, 1);
        let err = SceneDescription::from_toml(&bad).unwrap_err().to_string();
        for word in words {
            assert!(err.contains(word), "{to}: {word:?} not in {err}");
        }
    }
    // From a file: the error names it.
    let path = std::env::temp_dir().join(format!("selfsense-life-{}.toml", std::process::id()));
    std::fs::write(&path, good.replace("speed = 1.4", "speed = 0.0")).unwrap();
    let err = SceneDescription::load(&path).unwrap_err().to_string();
    std::fs::remove_file(&path).unwrap();
    assert!(
        err.contains("speed") && err.contains(&path.display().to_string()),
        "{err}"
    );
}
