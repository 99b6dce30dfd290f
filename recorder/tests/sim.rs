//! The simulated Baxter + ZED — determinism, ground truth against
//! pixels and against an independent projection, joint streams, timing.

#![allow(
    clippy::unwrap_used,
    clippy::float_cmp,
    reason = "test helpers panic on purpose"
)]

use selfsense_body::math::Vec3;
use selfsense_recorder::ros2msg::JointState;
use selfsense_recorder::session::SessionClass;
use selfsense_recorder::sim::render::Renderer;
use selfsense_recorder::sim::scene::Scene;
use selfsense_recorder::sim::{
    CameraModel, Eye, Part, RobotModel, SceneKind, SimConfig, SimEvent, SimSource,
};
use selfsense_recorder::topics;

fn small(scene: SceneKind, class: SessionClass, seed: u64, secs: f64) -> SimConfig {
    SimConfig {
        scene,
        class,
        seed,
        fps: 15,
        duration_secs: secs,
        width: 320,
        height: 180,
        ..SimConfig::default()
    }
}

fn events(config: SimConfig) -> Vec<SimEvent> {
    SimSource::new(config).unwrap().collect()
}

#[test]
fn same_seed_gives_the_same_bytes() {
    let config = small(SceneKind::InLab, SessionClass::Mixed, 42, 2.0);
    let a = events(config.clone());
    let b = events(config.clone());
    assert_eq!(a.len(), b.len());
    let mut frames = 0;
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.receive_nanos(), y.receive_nanos());
        match (x, y) {
            (SimEvent::Frame(f), SimEvent::Frame(g)) => {
                assert_eq!(f.left.data, g.left.data);
                assert_eq!(
                    f.right.as_ref().unwrap().data,
                    g.right.as_ref().unwrap().data
                );
                assert_eq!(f.ground_truth, g.ground_truth);
                frames += 1;
            }
            (SimEvent::Joints(j), SimEvent::Joints(k))
            | (SimEvent::Gripper(j), SimEvent::Gripper(k)) => {
                assert_eq!(j.message, k.message);
            }
            _ => panic!("event kinds differ"),
        }
    }
    assert_eq!(frames, 30);
    let other = events(SimConfig { seed: 43, ..config });
    let differs = a.iter().zip(&other).any(|(x, y)| match (x, y) {
        (SimEvent::Frame(f), SimEvent::Frame(g)) => f.left.data != g.left.data,
        _ => false,
    });
    assert!(differs, "another seed must give other frames");
}

/// Sessions of one scene see the same place whatever their seed; only
/// `layout_seed` moves the furniture and clutter. Compared on the first
/// frame of environment sessions, where no arm is in view.
#[test]
fn sessions_of_a_scene_share_its_layout_until_it_is_changed() {
    let first_frame = |config: SimConfig| -> Vec<u8> {
        SimSource::new(config)
            .unwrap()
            .find_map(|e| match e {
                SimEvent::Frame(f) => {
                    assert_eq!(f.ground_truth.visible_pixels.iter().sum::<u32>(), 0);
                    Some(f.left.data.clone())
                }
                _ => None,
            })
            .unwrap()
    };
    // Pearson correlation of the pixels: blind to the exposure drift that
    // differs between sessions, not to moved furniture and clutter.
    let correlation = |a: &[u8], b: &[u8]| {
        let n = a.len() as f64;
        let mean = |v: &[u8]| v.iter().map(|&x| f64::from(x)).sum::<f64>() / n;
        let (ma, mb) = (mean(a), mean(b));
        let (mut ab, mut aa, mut bb) = (0.0, 0.0, 0.0);
        for (&x, &y) in a.iter().zip(b) {
            let (x, y) = (f64::from(x) - ma, f64::from(y) - mb);
            ab += x * y;
            aa += x * x;
            bb += y * y;
        }
        ab / (aa * bb).sqrt()
    };
    let base = small(SceneKind::FrontComputers, SessionClass::Environment, 1, 0.5);
    let a = first_frame(base.clone());
    let other_session = first_frame(SimConfig {
        seed: 2,
        ..base.clone()
    });
    let other_layout = first_frame(SimConfig {
        layout_seed: 5,
        ..base
    });
    let same_place = correlation(&a, &other_session);
    let moved = correlation(&a, &other_layout);
    eprintln!("correlation: same layout {same_place:.4}, other layout {moved:.4}");
    assert!(same_place > 0.98, "{same_place}");
    assert!(
        1.0 - moved > 10.0 * (1.0 - same_place),
        "{moved} vs {same_place}"
    );
}

#[test]
fn streams_have_baxter_rates_names_and_latency() {
    let config = small(SceneKind::FrontComputers, SessionClass::SelfInView, 1, 3.0);
    let all = events(config.clone());
    let mut last_receive = 0;
    let (mut joints, mut grippers, mut frames) = (Vec::new(), 0, Vec::new());
    for e in &all {
        assert!(e.receive_nanos() >= last_receive, "events in receive order");
        last_receive = e.receive_nanos();
        match e {
            SimEvent::Joints(j) => joints.push(j.message.clone()),
            SimEvent::Gripper(g) => {
                assert_eq!(g.message.name.len(), 2);
                assert!(g.message.name[0].ends_with("_gripper_l_finger_joint"));
                grippers += 1;
            }
            SimEvent::Frame(f) => frames.push((f.capture_nanos, f.receive_nanos)),
        }
    }
    assert_eq!(joints.len(), 300, "100 Hz for 3 s");
    assert_eq!(grippers, 60, "each gripper at 10 Hz");
    assert_eq!(frames.len(), 45, "15 fps for 3 s");
    let names: Vec<&str> = joints[0].name.iter().map(String::as_str).collect();
    assert_eq!(names, topics::BAXTER_JOINT_NAMES);
    for (capture, receive) in &frames {
        let latency_ms = (receive - capture) as f64 / 1e6;
        assert!((10.0..50.0).contains(&latency_ms), "{latency_ms}");
    }
    for pair in joints.windows(2) {
        assert_eq!(
            pair[1].header.stamp.as_nanos() - pair[0].header.stamp.as_nanos(),
            10_000_000
        );
    }
    check_velocity_and_effort(&joints);
}

/// Reported velocity matches the derivative of position; efforts carry the
/// gravity load (the shoulder works hardest) and are never constant.
fn check_velocity_and_effort(joints: &[JointState]) {
    let s1 = joints[0].index_of("left_s1").unwrap();
    let w2 = joints[0].index_of("left_w2").unwrap();
    let mut moving = 0;
    for name in &joints[0].name {
        let j = joints[0].index_of(name).unwrap();
        for w in joints.windows(3) {
            let finite = (w[2].position[j] - w[0].position[j]) / 0.02;
            let reported = w[1].velocity[j];
            if reported.abs() > 0.05 {
                moving += 1;
                assert!(
                    (finite - reported).abs() < 0.08, // position noise σ 2e-4 rad: the 20 ms difference has σ 0.014 rad/s
                    "{name}: finite {finite} vs reported {reported}"
                );
            }
        }
    }
    assert!(moving > 20, "the arm moves during the session");
    let mean =
        |j: usize| joints.iter().map(|m| m.effort[j].abs()).sum::<f64>() / joints.len() as f64;
    assert!(mean(s1) > 5.0 * mean(w2), "s1 {} w2 {}", mean(s1), mean(w2));
    let first = joints[0].effort[s1];
    assert!(joints.iter().any(|m| (m.effort[s1] - first).abs() > 0.5));
}

#[test]
fn self_sessions_see_the_arms_and_environment_sessions_do_not() {
    for scene in SceneKind::ALL {
        let mut selfish = SimSource::new(small(scene, SessionClass::SelfInView, 5, 12.0)).unwrap();
        let mut env = SimSource::new(small(scene, SessionClass::Environment, 5, 12.0)).unwrap();
        let goal_times = |s: &SimSource| -> Vec<f64> {
            s.segments()
                .iter()
                .take(4)
                .map(|g| g.start_secs + g.move_secs + g.pause_secs / 2.0)
                .collect()
        };
        for t in goal_times(&selfish) {
            let f = selfish.frame_at(t);
            assert!(
                f.ground_truth.is_self,
                "{scene} self goal at {t} s not self: {:?}",
                f.ground_truth
            );
            let grippers = f.ground_truth.visible_pixels[1] + f.ground_truth.visible_pixels[3];
            assert!(grippers > 0, "{scene}: a self goal shows a gripper");
        }
        for t in goal_times(&env) {
            let f = env.frame_at(t);
            assert!(
                !f.ground_truth.is_self,
                "{scene} environment goal at {t} s is self"
            );
            assert_eq!(f.ground_truth.visible_pixels, vec![0; 4]);
        }
    }
}

/// Where the id buffer says a part is, the pixels differ from the same frame
/// rendered without the robot in view; elsewhere they are identical.
#[test]
fn ground_truth_agrees_with_the_pixels() {
    let robot = RobotModel::baxter().unwrap();
    let camera = CameraModel::zed().unwrap().scaled(320, 180);
    let scene = Scene::build(SceneKind::FrontTowel, 3).unwrap();
    let mut renderer = Renderer::new(&robot, &camera, &scene, 3).unwrap();
    let source = SimSource::new(small(
        SceneKind::FrontTowel,
        SessionClass::SelfInView,
        3,
        10.0,
    ))
    .unwrap();
    let goal = source.segments()[0];
    let t = goal.start_secs + goal.move_secs + 0.1;
    let poses_in_view = robot.forward(&source.model_positions(t));
    let far = robot.forward(&source.model_positions(0.0)); // rest pose: out of view
    let with = renderer.render(Eye::Left, &poses_in_view, 1.0, 77);
    let without = renderer.render(Eye::Left, &far, 1.0, 77);
    assert!(without.ids.iter().all(|&i| i == 0));
    let (mut robot_px, mut changed) = (0, 0);
    for (i, &id) in with.ids.iter().enumerate() {
        let a = &with.bgra[i * 4..i * 4 + 3];
        let b = &without.bgra[i * 4..i * 4 + 3];
        if id == 0 {
            assert_eq!(a, b, "pixel {i} changed without a robot part there");
        } else {
            robot_px += 1;
            changed += usize::from(a != b);
        }
    }
    assert_eq!(robot_px as u32, with.visible_pixels.iter().sum::<u32>());
    assert!(robot_px > 200, "{robot_px}");
    assert!(
        changed as f64 > 0.97 * robot_px as f64,
        "{changed} of {robot_px}"
    );
    // Each part's pixels carry that part's colours: grippers grey, arms red or black.
    for (i, &id) in with.ids.iter().enumerate() {
        let (b, g, r) = (with.bgra[i * 4], with.bgra[i * 4 + 1], with.bgra[i * 4 + 2]);
        if id == Part::LeftArm.id() || id == Part::RightArm.id() {
            let red = r > g.saturating_add(40);
            let dark = r < 110 && g < 110 && b < 110;
            assert!(
                red || dark,
                "arm pixel ({r},{g},{b}) is neither red nor black"
            );
        }
    }
}

/// Hands projected through the camera model by hand land on pixels the
/// renderer marked as that hand's gripper part.
#[test]
fn ground_truth_agrees_with_an_independent_projection() {
    let robot = RobotModel::baxter().unwrap();
    let camera = CameraModel::zed().unwrap().scaled(320, 180);
    let scene = Scene::build(SceneKind::FrontGlass, 9).unwrap();
    let mut renderer = Renderer::new(&robot, &camera, &scene, 9).unwrap();
    let source = SimSource::new(small(
        SceneKind::FrontGlass,
        SessionClass::SelfInView,
        9,
        120.0,
    ))
    .unwrap();
    let rest = robot.forward(&robot.zero_positions());
    // Built here from the camera description, not taken from the renderer.
    let left_from_base = camera
        .base_from_eye(&robot, &rest, Eye::Left)
        .unwrap()
        .inverse();
    let (mut checked, mut exact) = (0, 0);
    for segment in source.segments().iter().take(24) {
        let t = segment.start_secs + segment.move_secs + 0.1;
        let poses = robot.forward(&source.model_positions(t));
        let image = renderer.render(Eye::Left, &poses, 1.0, 1);
        for (link, part) in [
            ("left_gripper_base", Part::LeftGripper),
            ("right_gripper_base", Part::RightGripper),
        ] {
            // The gripper body's centre, beyond the wrist's cuff.
            let centre = poses[robot.link(link).unwrap()].transform_point(Vec3::new(0.0, 0.0, 0.0));
            let Some((u, v)) = camera.project(left_from_base.transform_point(centre)) else {
                continue;
            };
            if !(2.0..318.0).contains(&u) || !(2.0..178.0).contains(&v) {
                continue;
            }
            let ids: Vec<u8> = (-1..=1)
                .flat_map(|dv: i32| (-1..=1).map(move |du: i32| (du, dv)))
                .map(|(du, dv)| {
                    image.ids[(v as i32 + dv) as usize * 320 + (u as i32 + du) as usize]
                })
                .collect();
            assert!(
                ids.iter().any(|&i| i != 0),
                "{link} projects to ({u:.1}, {v:.1}) on no robot pixel"
            );
            checked += 1;
            exact += usize::from(ids.contains(&part.id()));
        }
    }
    assert!(checked >= 6, "only {checked} hands were in view");
    // A hand can be hidden behind its own forearm; most of the time it is seen.
    assert!(
        exact * 4 >= checked * 3,
        "{exact} of {checked} projections hit their own gripper"
    );
}
