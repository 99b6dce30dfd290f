//! The arm margin (`AutoConfig::arm_margin_m`): on a session drawn with
//! Baxter's visual meshes, whose elbow housing shows where the collision
//! model does not reach, growing the arms' collision shapes raises the
//! labels' agreement with the simulator's ground truth; the default
//! margin is 0 and keeps the labels of a robot drawn as its collision
//! model where they were.

#![allow(clippy::unwrap_used, reason = "tests panic on failure")]

use std::path::Path;
use std::sync::Arc;

use selfsense_body::meshes::RobotLook;
use selfsense_labeler::auto::{
    AutoConfig, MARGIN_DECIDED_CONFIDENCE, MAX_ARM_MARGIN_M, auto_label,
};
use selfsense_recorder::record::{RecordConfig, sim};
use selfsense_recorder::session::SessionClass;
use selfsense_recorder::sim::rig::Rig;
use selfsense_recorder::sim::{SceneKind, SimConfig, SimSource};

/// Records a small mixed `front_glass` session (the scene whose environment
/// frames show the mesh look's left elbow at the image's edge).
fn record(dir: &Path, name: &str, look: RobotLook) -> std::path::PathBuf {
    let config = SimConfig {
        scene: SceneKind::FrontGlass,
        class: SessionClass::Mixed,
        seed: 14,
        fps: 30,
        duration_secs: 10.0,
        width: 160,
        height: 90,
        stereo: false,
        rig: Arc::new(Rig::ideal()),
        look,
        ..SimConfig::default()
    };
    let path = dir.join(format!("{name}.mcap"));
    let record = RecordConfig::new(path.clone(), sim::description(&config));
    let _ = sim::record(
        SimSource::new(config).unwrap(),
        record,
        sim::Pace::AsFastAsPossible,
    )
    .unwrap();
    path
}

fn report(session: &Path, arm_margin_m: f64) -> selfsense_labeler::auto::AutoReport {
    let config = AutoConfig {
        arm_margin_m,
        ..AutoConfig::default()
    };
    auto_label(session, &config).unwrap()
}

fn agreement(session: &Path, arm_margin_m: f64) -> (f64, usize) {
    let agreement = report(session, arm_margin_m).agreement.unwrap();
    (agreement.rate(), agreement.compared)
}

#[test]
fn growing_the_arms_raises_agreement_on_the_mesh_look_and_the_default_keeps_the_primitives() {
    let dir = tempfile::tempdir().unwrap();
    let meshes = record(dir.path(), "meshes", RobotLook::Meshes);
    let primitives = record(dir.path(), "primitives", RobotLook::Primitives);

    assert!(AutoConfig::default().arm_margin_m.abs() < f64::EPSILON);
    let (bare, compared) = agreement(&meshes, 0.0);
    let (grown, _) = agreement(&meshes, 0.03);
    assert!(compared > 250, "{compared} samples compared");
    eprintln!("agreement on the mesh look: {bare} without the margin, {grown} with");
    // The elbow housing is missed without the margin: the labels fall
    // well short of the truth, and the margin wins most of it back.
    assert!(bare < 0.9, "agreement without the margin {bare}");
    assert!(grown > bare + 0.1, "agreement {bare} without, {grown} with");
    assert!(grown > 0.95, "agreement with the margin {grown}");

    // The labels the margin decided are the uncertain ones.
    let (without, with) = (report(&meshes, 0.0).labels, report(&meshes, 0.03).labels);
    assert_eq!(without.len(), with.len());
    let mut decided = 0;
    for (a, b) in without.iter().zip(&with) {
        assert_eq!(a.stamp_nanos, b.stamp_nanos);
        if a.tag != b.tag {
            decided += 1;
            assert!(b.confidence <= MARGIN_DECIDED_CONFIDENCE, "{b:?}");
            b.validate().unwrap();
        }
    }
    assert!(decided > 10, "{decided} labels decided by the margin");

    // On the robot drawn as its collision model the default labels agree.
    let (default, _) = agreement(&primitives, AutoConfig::default().arm_margin_m);
    assert!(default >= 0.99, "agreement on the primitives {default}");
}

#[test]
fn a_margin_out_of_range_is_refused_before_the_session_is_read() {
    for bad in [-0.01, MAX_ARM_MARGIN_M + 0.01, f64::NAN] {
        let config = AutoConfig {
            arm_margin_m: bad,
            ..AutoConfig::default()
        };
        let err = auto_label(Path::new("/nonexistent/never.mcap"), &config)
            .unwrap_err()
            .to_string();
        assert!(err.contains("arm margin"), "{err}");
    }
}
