//! The simulator's rig: the ideal one gives known bytes; every other
//! setting does what it says, measured in the frames and in recorded
//! sessions; one seed still gives one set of bytes, whenever it starts.

#![allow(
    clippy::unwrap_used,
    clippy::float_cmp,
    reason = "test helpers panic on purpose"
)]

use std::sync::Arc;

use selfsense_body::robot::ARM_JOINT_SUFFIXES;
use selfsense_recorder::record::RecordConfig;
use selfsense_recorder::record::sim::{self, Pace};
use selfsense_recorder::ros2msg::RosMessage as _;
use selfsense_recorder::session::{SampleJoin, SessionClass};
use selfsense_recorder::sim::rig::Rig;
use selfsense_recorder::sim::{SceneKind, SimConfig, SimEvent, SimFrame, SimSource};
use selfsense_recorder::topics;

/// SHA-256 of every event's receive time and CDR payloads, in order.
fn digest(config: SimConfig) -> String {
    relative_digest(config, 0)
}

/// `digest` with every time (receive times and header stamps) taken
/// relative to `start_nanos`, so sessions started at different instants
/// can be compared.
fn relative_digest(config: SimConfig, start_nanos: u64) -> String {
    use selfsense_recorder::ros2msg::Header;
    let relative = |header: &mut Header| {
        *header = Header::new(
            header.stamp.as_nanos() - start_nanos,
            &std::mem::take(&mut header.frame_id),
        );
    };
    let mut bytes = Vec::new();
    for event in SimSource::new(config).unwrap() {
        bytes.extend_from_slice(&(event.receive_nanos() - start_nanos).to_le_bytes());
        match event {
            SimEvent::Joints(mut t) | SimEvent::Gripper(mut t) => {
                relative(&mut t.message.header);
                bytes.extend(t.message.to_cdr());
            }
            SimEvent::Frame(f) => {
                let mut f = *f;
                relative(&mut f.left.header);
                relative(&mut f.left_info.header);
                relative(&mut f.right_info.header);
                relative(&mut f.ground_truth.header);
                bytes.extend(f.left.to_cdr());
                if let Some(mut right) = f.right {
                    relative(&mut right.header);
                    bytes.extend(right.to_cdr());
                }
                bytes.extend(f.left_info.to_cdr());
                bytes.extend(f.right_info.to_cdr());
                bytes.extend(f.ground_truth.to_cdr());
            }
        }
    }
    selfsense_body::setup::sha256_hex(&bytes)
}

fn small(scene: SceneKind, class: SessionClass, seed: u64) -> SimConfig {
    SimConfig {
        scene,
        class,
        seed,
        fps: 15,
        duration_secs: 3.0,
        width: 320,
        height: 180,
        ..SimConfig::default()
    }
}

/// A rig of the ideal one's values but those `toml` sets.
fn rig(toml: &str) -> Arc<Rig> {
    Arc::new(Rig::from_toml("test rig", toml).unwrap())
}

/// What the simulator gives for these two configurations on the ideal rig
/// (`digest`): the simulator before rigs existed, with frame times computed
/// from the start as integers.
const IDEAL_RIG: [(SceneKind, SessionClass, u64, &str); 2] = [
    (
        SceneKind::FrontComputers,
        SessionClass::Mixed,
        5,
        "f8c1f15353719db68206e66a42a219a8e6df382ae79518dc626d24965c965988",
    ),
    (
        SceneKind::InLab,
        SessionClass::SelfInView,
        9,
        "eba161651a1ffdb3bd8646bb8638acaac961b4fca1f1d9da47b345fbd072c576",
    ),
];

#[test]
fn the_ideal_rig_gives_the_simulator_s_known_bytes() {
    for (scene, class, seed, known) in IDEAL_RIG {
        let config = small(scene, class, seed);
        assert_eq!(digest(config.clone()), known, "{scene}: the default config");
        let ideal = SimConfig {
            rig: Arc::new(Rig::ideal()),
            ..config.clone()
        };
        assert_eq!(digest(ideal), known, "{scene}: rig ideal");
        // A rig file of the ideal values under another name renders alike.
        let same = SimConfig {
            rig: rig(""),
            ..config
        };
        assert_eq!(digest(same), known, "{scene}: an empty rig file");
    }
}

/// A session started at another instant gives the same bytes, times
/// aside: nothing the simulator draws or measures depends on the wall
/// clock. The starts differ by amounts a 64-bit float cannot hold at
/// today's Unix times.
#[test]
fn the_bytes_do_not_depend_on_the_start_instant() {
    for rig in [Rig::ideal(), Rig::realistic()] {
        let config = SimConfig {
            rig: Arc::new(rig),
            ..small(SceneKind::FrontGlass, SessionClass::Mixed, 11)
        };
        let base = config.start_nanos;
        let starts = [base, base + 1, base + 12_345_677, 1_765_432_109_876_543_211];
        let digests: Vec<String> = starts
            .iter()
            .map(|&start| {
                relative_digest(
                    SimConfig {
                        start_nanos: start,
                        ..config.clone()
                    },
                    start,
                )
            })
            .collect();
        for (start, d) in starts.iter().zip(&digests) {
            assert_eq!(
                d,
                &digests[0],
                "started at {start} ns, rig {}",
                config.rig.name()
            );
        }
    }
}

#[test]
fn the_realistic_rig_gives_the_same_bytes_twice_and_not_the_ideal_ones() {
    let config = SimConfig {
        rig: Arc::new(Rig::realistic()),
        ..small(SceneKind::FrontTowel, SessionClass::SelfInView, 3)
    };
    let once = digest(config.clone());
    assert_eq!(once, digest(config.clone()));
    let ideal = SimConfig {
        rig: Arc::new(Rig::ideal()),
        ..config
    };
    assert_ne!(once, digest(ideal));
}

/// Every frame of a session, with a rig.
fn frames(config: &SimConfig, rig_toml: &str) -> Vec<SimFrame> {
    SimSource::new(SimConfig {
        rig: rig(rig_toml),
        ..config.clone()
    })
    .unwrap()
    .filter_map(|e| match e {
        SimEvent::Frame(f) => Some(*f),
        _ => None,
    })
    .collect()
}

/// The largest distance an arm link's origin moves in the left image
/// between `t - dt` and `t + dt`, pixels.
fn image_motion(source: &SimSource, t: f64, dt: f64) -> f64 {
    let robot = source.robot();
    let camera = source.camera();
    let rest = robot.forward(&robot.zero_positions());
    let camera_from_base = camera
        .base_from_eye(robot, &rest, selfsense_recorder::sim::Eye::Left)
        .unwrap()
        .inverse();
    let a = robot.forward(&source.model_positions(t - dt));
    let b = robot.forward(&source.model_positions(t + dt));
    a.iter()
        .zip(&b)
        .filter_map(|(p, q)| {
            let origin = selfsense_body::math::Vec3::default();
            let pa = camera.project(camera_from_base.transform_point(p.transform_point(origin)))?;
            let pb = camera.project(camera_from_base.transform_point(q.transform_point(origin)))?;
            (camera.contains(pa) || camera.contains(pb))
                .then(|| ((pa.0 - pb.0).powi(2) + (pa.1 - pb.1).powi(2)).sqrt())
        })
        .fold(0.0, f64::max)
}

#[test]
fn blur_changes_frames_where_the_arms_move_fast_and_not_where_they_are_still() {
    let config = SimConfig {
        duration_secs: 14.0,
        width: 640,
        height: 360,
        stereo: false,
        ..small(SceneKind::InLab, SessionClass::SelfInView, 21)
    };
    let ideal = frames(&config, "");
    let blurred = frames(&config, "[blur]\nexposure_ms = 20.0\n");
    let source = SimSource::new(config.clone()).unwrap();
    let (mut still, mut fast) = (0, 0);
    for (a, b) in ideal.iter().zip(&blurred) {
        let t = (a.true_capture_nanos - config.start_nanos) as f64 / 1e9;
        let motion = image_motion(&source, t, 0.01);
        assert_eq!(
            a.ground_truth, b.ground_truth,
            "the truth is the capture instant's"
        );
        if motion < 0.05 {
            assert_eq!(
                a.left.data, b.left.data,
                "still arms at {t:.2} s blur nothing"
            );
            still += 1;
        } else if motion > 2.0 {
            let changed = a
                .left
                .data
                .chunks_exact(4)
                .zip(b.left.data.chunks_exact(4))
                .filter(|(p, q)| p != q)
                .count();
            assert!(
                changed > 20,
                "moving arms at {t:.2} s ({motion:.1} px) blur: {changed} pixels"
            );
            fast += 1;
        }
    }
    assert!(still > 5 && fast > 5, "{still} still, {fast} fast frames");
}

/// Mean absolute difference of two `bgra8` images' colour bytes, and the largest.
fn difference(a: &[u8], b: &[u8]) -> (f64, u8) {
    let (mut sum, mut most, mut n) = (0u64, 0u8, 0u64);
    for (p, q) in a.chunks_exact(4).zip(b.chunks_exact(4)) {
        for c in 0..3 {
            let d = p[c].abs_diff(q[c]);
            sum += u64::from(d);
            most = most.max(d);
            n += 1;
        }
    }
    (sum as f64 / n as f64, most)
}

#[test]
fn jpeg_changes_every_frame_by_a_bounded_amount_and_more_at_lower_quality() {
    let config = small(SceneKind::FrontComputers, SessionClass::Mixed, 8);
    let ideal = frames(&config, "");
    let mut last = 0.0;
    for quality in [95, 60] {
        let compressed = frames(
            &config,
            &format!("[compression]\njpeg_quality = {quality}\n"),
        );
        let mut mean = 0.0;
        for (a, b) in ideal.iter().zip(&compressed) {
            let (m, most) = difference(&a.left.data, &b.left.data);
            assert!(
                m > 0.2 && m < 6.0 && most < 120,
                "quality {quality}: {m} {most}"
            );
            assert_eq!(a.ground_truth, b.ground_truth);
            assert_eq!(a.left_info, b.left_info);
            mean += m / ideal.len() as f64;
        }
        assert!(mean > last, "quality {quality}: {mean} vs {last}");
        last = mean;
    }
}

/// Mean red over mean green, and blue over green, of a `bgra8` image.
fn channel_ratios(bgra: &[u8]) -> (f64, f64) {
    let mut sum = [0u64; 3];
    for p in bgra.chunks_exact(4) {
        for c in 0..3 {
            sum[c] += u64::from(p[c]);
        }
    }
    (sum[2] as f64 / sum[1] as f64, sum[0] as f64 / sum[1] as f64)
}

fn spread(values: &[f64]) -> f64 {
    let mean = values.iter().sum::<f64>() / values.len() as f64;
    (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / values.len() as f64).sqrt()
}

#[test]
fn white_balance_drift_changes_the_channel_ratios() {
    let config = SimConfig {
        duration_secs: 6.0,
        ..small(SceneKind::FrontGlass, SessionClass::Environment, 4)
    };
    let ratios = |frames: &[SimFrame]| -> (Vec<f64>, Vec<f64>) {
        frames.iter().map(|f| channel_ratios(&f.left.data)).unzip()
    };
    let (ideal_red, ideal_blue) = ratios(&frames(&config, ""));
    let (red, blue) = ratios(&frames(&config, "[exposure]\nwhite_balance_step = 0.01\n"));
    // With the arms out of view, the ideal camera's ratios hold still
    // (exposure scales every channel alike); a drifting white balance moves them.
    assert!(
        spread(&red) > 5.0 * spread(&ideal_red),
        "{} vs {}",
        spread(&red),
        spread(&ideal_red)
    );
    assert!(
        spread(&blue) > 5.0 * spread(&ideal_blue),
        "{} vs {}",
        spread(&blue),
        spread(&ideal_blue)
    );
}

/// Whether a frame's ground truth sees some of the robot.
fn shows_robot(frame: &SimFrame) -> bool {
    frame.ground_truth.visible_pixels.iter().sum::<u32>() > 0
}

#[test]
fn the_arms_shadows_only_darken_the_background_and_leave_the_truth() {
    let config = SimConfig {
        duration_secs: 12.0,
        ..small(SceneKind::FrontComputers, SessionClass::SelfInView, 6)
    };
    let ideal = frames(&config, "");
    let shadowed = frames(&config, "[shadows]\nstrength = 0.9\n");
    let (mut darkened, mut shown) = (0, 0);
    for (a, b) in ideal.iter().zip(&shadowed) {
        assert_eq!(a.ground_truth, b.ground_truth);
        let mut darker = 0;
        for (p, q) in a.left.data.chunks_exact(4).zip(b.left.data.chunks_exact(4)) {
            // The noise is the same: a pixel only ever loses light.
            assert!((0..3).all(|c| q[c] <= p[c]), "{p:?} → {q:?}");
            darker += usize::from((0..3).any(|c| u16::from(q[c]) + 8 < u16::from(p[c])));
        }
        if shows_robot(a) {
            shown += 1;
            darkened += usize::from(darker > 50);
        }
    }
    assert!(
        shown > 20 && darkened * 2 > shown,
        "{darkened} of {shown} frames showing the robot"
    );
}

#[test]
fn an_offset_mount_moves_the_picture_but_not_the_recorded_camera() {
    let config = SimConfig {
        duration_secs: 12.0,
        ..small(SceneKind::InLab, SessionClass::SelfInView, 2)
    };
    let ideal = frames(&config, "");
    let moved = frames(
        &config,
        "[mount]\noffset_xyz_m = [0.0, 0.02, 0.0]\noffset_rpy_deg = [0.0, 2.0, 0.0]\n",
    );
    for (a, b) in ideal.iter().zip(&moved) {
        assert_eq!(a.left_info, b.left_info, "camera info stays nominal");
    }
    let shown = ideal.iter().filter(|f| shows_robot(f)).count();
    let differ = ideal
        .iter()
        .zip(&moved)
        .filter(|(a, b)| {
            shows_robot(a) && a.ground_truth.visible_pixels != b.ground_truth.visible_pixels
        })
        .count();
    assert!(
        shown > 20 && differ * 10 > shown * 9,
        "{differ} of {shown} frames showing the robot"
    );
}

/// The arm joints: each one's place among the published names, and the robot's index of it.
fn arm_joints(source: &SimSource) -> Vec<(usize, usize)> {
    topics::BAXTER_JOINT_NAMES
        .iter()
        .enumerate()
        .filter(|(_, name)| {
            ["left_", "right_"].iter().any(|side| {
                name.strip_prefix(side)
                    .is_some_and(|rest| ARM_JOINT_SUFFIXES.contains(&rest))
            })
        })
        .map(|(i, name)| (i, source.robot().joint(name).unwrap()))
        .collect()
}

/// The instant, seconds after the start, whose motion the positions
/// describe: the best fit in 0.25 ms steps over `around ± 0.15 s`.
fn instant_of(
    source: &SimSource,
    joints: &[(usize, usize)],
    positions: &[f64],
    around: f64,
) -> f64 {
    let error = |t: f64| {
        let q = source.model_positions(t);
        joints
            .iter()
            .map(|&(i, j)| (positions[i] - q[j]).powi(2))
            .sum::<f64>()
    };
    (-600..=600)
        .map(|k| around + f64::from(k) * 0.000_25)
        .min_by(|a, b| error(*a).total_cmp(&error(*b)))
        .unwrap()
}

#[test]
fn clock_settings_move_the_stamps_as_stated_in_a_recorded_session() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("clock.mcap");
    let (latency, jitter, offset, camera_jitter) = (40.0, 2.0, 25.0, 3.0);
    let config = SimConfig {
        duration_secs: 6.0,
        stereo: false,
        rig: rig(&format!(
            "[clock]\njoint_latency_ms = {latency}\njoint_jitter_ms = {jitter}\ncamera_offset_ms = {offset}\ncamera_jitter_ms = {camera_jitter}\npairing_slop_ms = 60.0\n[encoders]\nposition_noise_rad = 0.0\n"
        )),
        ..small(SceneKind::FrontTowel, SessionClass::SelfInView, 12)
    };
    let source = SimSource::new(config.clone()).unwrap();
    let mut record = RecordConfig::new(path.clone(), sim::description(&config));
    record.max_interval_nanos = config.rig.pairing_slop_nanos();
    let _ = sim::record(
        SimSource::new(config.clone()).unwrap(),
        record,
        Pace::AsFastAsPossible,
    )
    .unwrap();

    let joints = arm_joints(&source);
    let secs = |stamp: u64| (stamp as f64 - config.start_nanos as f64) / 1e9;
    let period = 1.0 / f64::from(config.fps);
    let (mut ages, mut offsets, mut moved_skews) = (Vec::new(), Vec::new(), Vec::new());
    for sample in SampleJoin::stream(&path).unwrap() {
        let sample = sample.unwrap();
        // The frame's true capture instant: its place in the frame period
        // (the camera's own capture jitter is small beside the rig's).
        let frame = ((secs(sample.stamp_nanos) - offset / 1e3) / period - 0.5).round();
        let captured = period * (frame + 0.5);
        offsets.push((secs(sample.stamp_nanos) - captured) * 1e3);
        // The joint state's values' instant, where the arms move enough to tell.
        let stamp = secs(sample.joint_stamp_nanos());
        let speed = source
            .arm_state(stamp)
            .qd
            .iter()
            .flatten()
            .map(|v| v * v)
            .sum::<f64>()
            .sqrt();
        if speed < 0.1 {
            continue;
        }
        let measured = instant_of(&source, &joints, &sample.joints.position, stamp);
        ages.push((stamp - measured) * 1e3);
        // What the pairing really put together: the joint values' instant
        // minus the frame's, against the recorded skew.
        moved_skews.push((measured - captured) * 1e3 - sample.skew_nanos as f64 / 1e6);
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    assert!(ages.len() > 30, "{} moving samples", ages.len());
    assert!(
        (mean(&ages) - latency).abs() < 1.5,
        "joint age {} ms",
        mean(&ages)
    );
    assert!(
        (spread(&ages) - jitter).abs() < 1.5,
        "joint jitter {} ms",
        spread(&ages)
    );
    assert!(
        ages.iter()
            .all(|a| (a - latency).abs() <= 3.0 * jitter + 0.5),
        "{ages:?}"
    );
    assert!(
        (mean(&offsets) - offset).abs() < 1.5,
        "camera offset {} ms",
        mean(&offsets)
    );
    assert!(
        (spread(&offsets) - camera_jitter).abs() < 1.5,
        "camera jitter {} ms",
        spread(&offsets)
    );
    // The paired joint state describes an instant latency − offset before
    // the frame's, beyond the recorded skew.
    assert!(
        (mean(&moved_skews) + latency - offset).abs() < 2.0,
        "{} ms",
        mean(&moved_skews)
    );
}

#[test]
fn encoder_noise_is_the_rigs() {
    let quiet = SimConfig {
        rig: rig(
            "[encoders]\nposition_noise_rad = 0.0\nvelocity_noise_rad_per_s = 0.0\neffort_noise_nm = 0.0\n",
        ),
        ..small(SceneKind::InLab, SessionClass::Mixed, 1)
    };
    let loud = SimConfig {
        rig: rig("[encoders]\nposition_noise_rad = 0.005\n"),
        ..quiet.clone()
    };
    let source = SimSource::new(quiet.clone()).unwrap();
    let joints = arm_joints(&source);
    let deviation = |config: SimConfig| {
        let mut worst: f64 = 0.0;
        for event in SimSource::new(config.clone()).unwrap() {
            if let SimEvent::Joints(t) = event {
                let at = (t.message.header.stamp.as_nanos() - config.start_nanos) as f64 / 1e9;
                let q = source.model_positions(at);
                for &(i, j) in &joints {
                    worst = worst.max((t.message.position[i] - q[j]).abs());
                }
            }
        }
        worst
    };
    assert_eq!(deviation(quiet), 0.0);
    let loud = deviation(loud);
    assert!(loud > 0.01 && loud < 0.02, "{loud}");
}

/// Frames of an environment session of `front_glass` (mesh look, 160×90)
/// whose ground truth shows the robot, with the rig's operator judging the
/// view by `judged_by`.
fn environment_frames_showing_the_robot(judged_by: &str) -> (usize, usize) {
    let config = SimConfig {
        look: selfsense_body::meshes::RobotLook::Meshes,
        fps: 15,
        duration_secs: 10.0,
        width: 160,
        height: 90,
        stereo: false,
        ..small(SceneKind::FrontGlass, SessionClass::Environment, 14)
    };
    let frames = frames(
        &config,
        &format!("[operator]\njudges_view_by = \"{judged_by}\"\n"),
    );
    let shown = frames.iter().filter(|f| f.ground_truth.is_self).count();
    (shown, frames.len())
}

/// Judged by the labeller's model, the mesh look's elbow housing shows at
/// the image's edge in environment sessions; judged by what the camera
/// shows, the arms stay out of view.
#[test]
fn an_operator_judging_by_the_camera_keeps_the_arms_out_of_environment_sessions() {
    let (by_model, n) = environment_frames_showing_the_robot("model");
    let (by_camera, m) = environment_frames_showing_the_robot("camera");
    assert_eq!(n, m);
    assert!(n > 100, "{n} frames");
    assert!(
        by_model > 10,
        "{by_model} of {n} frames show the robot judged by the model"
    );
    assert_eq!(
        by_camera, 0,
        "{by_camera} of {m} frames show the robot judged by the camera"
    );
}
