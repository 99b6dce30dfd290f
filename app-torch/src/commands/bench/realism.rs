//! `selfsense bench realism`: how far the automatic labels fall from the
//! simulator's ground truth as the simulated robot stops sharing the
//! labeller's model, one imperfection at a time.
//!
//! The baseline is the simulator as the labeller assumes it (the ideal rig,
//! the robot drawn as its collision primitives): the labeller then measures
//! its own model. Every other row changes one thing — the robot's look, the
//! camera's true mount, the frames' stamps — or all of them (the realistic
//! rig with the mesh look), and gives its agreement beside the baseline's.

use std::process::ExitCode;
use std::sync::Arc;

use anyhow::Context as _;

use selfsense::println;
use selfsense_body::meshes::RobotLook;
use selfsense_labeler::auto::{Agreement, AutoConfig, auto_label};
use selfsense_labeler::label::Tag;
use selfsense_recorder::record::{RecordConfig, sim};
use selfsense_recorder::session::SessionClass;
use selfsense_recorder::sim::rig::Rig;
use selfsense_recorder::sim::{SceneKind, SimConfig, SimSource};

use super::Args;

/// One simulated set-up the labeller is scored on.
struct Condition {
    /// What changed from the baseline.
    name: String,
    look: RobotLook,
    rig: Rig,
}

/// The labeller's figures on one condition, over the four scenes.
#[derive(Default)]
struct Tally {
    compared: usize,
    agreed: usize,
    /// Truly self, labelled environment.
    missed_self: usize,
    /// Truly environment, labelled self.
    false_self: usize,
    truly_self: usize,
}

impl Tally {
    fn add(&mut self, agreement: &Agreement, truly_self: usize) {
        self.compared += agreement.compared;
        self.agreed += agreement.agreed;
        self.truly_self += truly_self;
        for d in &agreement.disagreements {
            match d.label {
                Tag::SelfInView => self.false_self += 1,
                Tag::Environment => self.missed_self += 1,
            }
        }
    }

    fn rate(&self) -> f64 {
        ratio(self.agreed, self.compared)
    }

    /// Mean of the agreement on truly-self and on truly-environment frames.
    fn balanced(&self) -> f64 {
        let truly_env = self.compared - self.truly_self;
        let on_self = ratio(self.truly_self - self.missed_self, self.truly_self);
        let on_env = ratio(truly_env - self.false_self, truly_env);
        f64::midpoint(on_self, on_env)
    }
}

fn ratio(a: usize, b: usize) -> f64 {
    if b == 0 { 1.0 } else { a as f64 / b as f64 }
}

fn rig(name: &str, toml: &str) -> anyhow::Result<Rig> {
    Rig::from_toml(name, toml).with_context(|| format!("the benchmark's rig {name}"))
}

fn conditions() -> anyhow::Result<Vec<Condition>> {
    let mut out = vec![
        Condition {
            name: "baseline: ideal rig, primitives look".to_owned(),
            look: RobotLook::Primitives,
            rig: Rig::ideal(),
        },
        Condition {
            name: "mesh look".to_owned(),
            look: RobotLook::Meshes,
            rig: Rig::ideal(),
        },
    ];
    // The mount's error, along one diagonal of the head's frame.
    for cm in [1.0, 2.0, 3.0] {
        let d = cm / 100.0 / 3f64.sqrt();
        out.push(Condition {
            name: format!("mount off by {cm} cm"),
            look: RobotLook::Primitives,
            rig: rig(
                &format!("mount-{cm}cm"),
                &format!("[mount]\noffset_xyz_m = [{d}, {}, {d}]\n", -d),
            )?,
        });
    }
    for deg in [1.0, 2.0, 3.0] {
        out.push(Condition {
            name: format!("mount turned by {deg}°"),
            look: RobotLook::Primitives,
            rig: rig(
                &format!("mount-{deg}deg"),
                &format!("[mount]\noffset_rpy_deg = [0.0, {deg}, 0.0]\n"),
            )?,
        });
    }
    // Frames stamped after they were captured: the joint state they pair
    // with was read that much later than what the frame shows.
    for ms in [20.0, 50.0, 100.0] {
        out.push(Condition {
            name: format!("frames stamped {ms} ms late"),
            look: RobotLook::Primitives,
            rig: rig(
                &format!("stamps-{ms}ms"),
                &format!("[clock]\ncamera_offset_ms = {ms}\npairing_slop_ms = 100.0\n"),
            )?,
        });
    }
    out.push(Condition {
        name: "realistic rig, mesh look".to_owned(),
        look: RobotLook::Meshes,
        rig: Rig::realistic(),
    });
    Ok(out)
}

/// Records `seconds` of a mixed session of each scene under `condition`,
/// labels it with the nominal set-up (as a user would), and tallies the
/// labels against the ground truth.
fn score(condition: &Condition, args: &Args, dir: &std::path::Path) -> anyhow::Result<Tally> {
    let mut tally = Tally::default();
    let rig = Arc::new(condition.rig.clone());
    for (i, scene) in SceneKind::ALL.into_iter().enumerate() {
        let config = SimConfig {
            scene,
            class: SessionClass::Mixed,
            seed: 11 + i as u64,
            fps: 30,
            duration_secs: args.seconds.as_secs_f64(),
            width: args.resolution.width,
            height: args.resolution.height,
            stereo: false,
            rig: Arc::clone(&rig),
            look: condition.look,
            ..SimConfig::default()
        };
        let path = dir.join(format!("{}-{}.mcap", slug(&condition.name), scene.name()));
        let mut record = RecordConfig::new(path.clone(), sim::description(&config));
        record.max_interval_nanos = rig.pairing_slop_nanos();
        let _ = sim::record(SimSource::new(config)?, record, sim::Pace::AsFastAsPossible)
            .with_context(|| format!("recording {}", path.display()))?;
        let report = auto_label(&path, &AutoConfig::default())
            .with_context(|| format!("labelling {}", path.display()))?;
        let agreement = report
            .agreement
            .with_context(|| format!("{} has no ground truth", path.display()))?;
        let truly_self = truly_self(&report.labels, &agreement);
        tally.add(&agreement, truly_self);
        std::fs::remove_file(&path)
            .with_context(|| format!("removing the benchmark's {}", path.display()))?;
    }
    Ok(tally)
}

/// Frames the ground truth calls self: the labels that agreed and said
/// self, and the disagreements that said environment.
fn truly_self(labels: &[selfsense_labeler::label::Label], agreement: &Agreement) -> usize {
    let said_self = labels.iter().filter(|l| l.tag == Tag::SelfInView).count();
    let false_self = agreement
        .disagreements
        .iter()
        .filter(|d| d.label == Tag::SelfInView)
        .count();
    let missed = agreement.disagreements.len() - false_self;
    said_self - false_self + missed
}

fn slug(name: &str) -> String {
    name.chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
        .collect()
}

fn pct(v: f64) -> String {
    format!("{:.1} %", 100.0 * v)
}

pub(super) fn realism(args: &Args) -> anyhow::Result<ExitCode> {
    let dir = super::tempfile_dir()?;
    let conditions = conditions()?;
    println!(
        "bench realism: the automatic labels against the simulator's ground truth, {} s of a mixed session in each of the four scenes at {}x{} per row, labelled with the nominal robot and camera",
        args.seconds.as_secs_f64(),
        args.resolution.width,
        args.resolution.height
    );
    println!();
    println!(
        "| set-up | frames | agreement | balanced | self missed | environment called self | agreement ÷ baseline |"
    );
    println!("|---|---|---|---|---|---|---|");
    let mut baseline = None;
    for condition in &conditions {
        let tally = score(condition, args, &dir)?;
        let base = *baseline.get_or_insert(tally.rate());
        println!(
            "| {} (rig {}) | {} | {} | {} | {} | {} | {:.3} |",
            condition.name,
            condition.rig.name(),
            tally.compared,
            pct(tally.rate()),
            pct(tally.balanced()),
            tally.missed_self,
            tally.false_self,
            tally.rate() / base
        );
    }
    Ok(ExitCode::SUCCESS)
}
