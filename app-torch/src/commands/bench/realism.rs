//! `selfsense bench realism`: how far the automatic labels fall from the
//! simulator's ground truth as the simulated robot stops sharing the
//! labeller's model, one imperfection at a time.
//!
//! The baseline is the simulator as the labeller assumes it (the ideal rig,
//! the robot drawn as its collision primitives): the labeller then measures
//! its own model. Every other row changes one thing — the robot's look, the
//! camera's true mount, the frames' stamps — or all of them (the realistic
//! rig with the mesh look), and gives its agreement beside the baseline's.
//!
//! The last rows label the realistic rig with the mesh look again with the
//! arms' collision shapes grown by a margin (`label --auto --arm-margin`):
//! the margin is chosen among [`CANDIDATE_ARM_MARGINS_M`] on the
//! [`CHOOSING_SCENES`] alone, and the other two scenes give its agreement
//! held out; the baseline labelled with the same margin shows what it
//! costs on a robot drawn as its collision model.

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

/// The arm margins, metres, the benchmark chooses from.
const CANDIDATE_ARM_MARGINS_M: [f64; 7] = [0.0, 0.01, 0.02, 0.03, 0.04, 0.05, 0.06];

/// The scenes the arm margin is chosen on; the others are held out.
const CHOOSING_SCENES: [SceneKind; 2] = [SceneKind::FrontComputers, SceneKind::FrontGlass];

/// The labeller's figures on one condition, over some scenes.
#[derive(Default, Clone)]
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

    /// This tally and `other`, summed.
    fn absorb(&mut self, other: &Tally) {
        self.compared += other.compared;
        self.agreed += other.agreed;
        self.missed_self += other.missed_self;
        self.false_self += other.false_self;
        self.truly_self += other.truly_self;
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

/// One condition's tallies: for each arm margin labelled with, one per
/// scene of [`SceneKind::ALL`].
struct Scores {
    by_margin: Vec<(f64, Vec<Tally>)>,
}

impl Scores {
    /// The tally at `margin_m` over the scenes `keep` keeps.
    fn tally(&self, margin_m: f64, keep: impl Fn(SceneKind) -> bool) -> Tally {
        let mut out = Tally::default();
        if let Some((_, scenes)) = self
            .by_margin
            .iter()
            .find(|(m, _)| (*m - margin_m).abs() < 1e-9)
        {
            for (scene, tally) in SceneKind::ALL.into_iter().zip(scenes) {
                if keep(scene) {
                    out.absorb(tally);
                }
            }
        }
        out
    }

    /// The margin with the best agreement on [`CHOOSING_SCENES`] (the
    /// smallest of equals).
    fn chosen_margin_m(&self) -> f64 {
        let mut best = (0.0, -1.0);
        for &(margin_m, _) in &self.by_margin {
            let rate = self.tally(margin_m, choosing).rate();
            if rate > best.1 {
                best = (margin_m, rate);
            }
        }
        best.0
    }
}

fn choosing(scene: SceneKind) -> bool {
    CHOOSING_SCENES.contains(&scene)
}

fn every(_: SceneKind) -> bool {
    true
}

/// Records `seconds` of a mixed session of each scene under `condition`,
/// labels it with the nominal set-up (as a user would) once for each of
/// `margins_m`, and tallies the labels against the ground truth.
fn score(
    condition: &Condition,
    args: &Args,
    dir: &std::path::Path,
    margins_m: &[f64],
) -> anyhow::Result<Scores> {
    let mut by_margin: Vec<(f64, Vec<Tally>)> =
        margins_m.iter().map(|&m| (m, Vec::new())).collect();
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
        for (arm_margin_m, tallies) in &mut by_margin {
            let config = AutoConfig {
                arm_margin_m: *arm_margin_m,
                ..AutoConfig::default()
            };
            let report = auto_label(&path, &config)
                .with_context(|| format!("labelling {}", path.display()))?;
            let agreement = report
                .agreement
                .with_context(|| format!("{} has no ground truth", path.display()))?;
            let truly_self = truly_self(&report.labels, &agreement);
            let mut tally = Tally::default();
            tally.add(&agreement, truly_self);
            tallies.push(tally);
        }
        std::fs::remove_file(&path)
            .with_context(|| format!("removing the benchmark's {}", path.display()))?;
    }
    Ok(Scores { by_margin })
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

fn cm(margin_m: f64) -> String {
    format!("{:.0} cm", 100.0 * margin_m)
}

fn scene_names(keep: impl Fn(SceneKind) -> bool) -> String {
    SceneKind::ALL
        .into_iter()
        .filter(|&s| keep(s))
        .map(SceneKind::name)
        .collect::<Vec<_>>()
        .join(", ")
}

fn print_row(name: &str, tally: &Tally, base: f64) {
    println!(
        "| {name} | {} | {} | {} | {} | {} | {:.3} |",
        tally.compared,
        pct(tally.rate()),
        pct(tally.balanced()),
        tally.missed_self,
        tally.false_self,
        tally.rate() / base
    );
}

pub(super) fn realism(args: &Args) -> anyhow::Result<ExitCode> {
    let dir = super::tempfile_dir()?;
    let conditions = conditions()?;
    let held_out = |scene: SceneKind| !choosing(scene);
    println!(
        "bench realism: the automatic labels against the simulator's ground truth, {} s of a mixed session in each of the four scenes at {}x{} per row, labelled with the nominal robot and camera",
        args.seconds.as_secs_f64(),
        args.resolution.width,
        args.resolution.height
    );
    println!(
        "the last rows grow the arms' collision shapes by the margin (`label --auto --arm-margin`) with the best agreement on {} of the realistic rig with the mesh look, among {}; {} are held out",
        scene_names(choosing),
        CANDIDATE_ARM_MARGINS_M
            .iter()
            .map(|&m| cm(m))
            .collect::<Vec<_>>()
            .join(", "),
        scene_names(held_out)
    );
    println!();
    println!(
        "| set-up | frames | agreement | balanced | self missed | environment called self | agreement ÷ baseline |"
    );
    println!("|---|---|---|---|---|---|---|");
    // The baseline (first) and the realistic rig with the mesh look (last)
    // are labelled with every candidate margin too.
    let mut baseline: Option<Scores> = None;
    let mut realistic: Option<Scores> = None;
    for (i, condition) in conditions.iter().enumerate() {
        let last = i + 1 == conditions.len();
        let margins: &[f64] = if i == 0 || last {
            &CANDIDATE_ARM_MARGINS_M
        } else {
            &[0.0]
        };
        let scores = score(condition, args, &dir, margins)?;
        let tally = scores.tally(0.0, every);
        let base = baseline
            .as_ref()
            .map_or(tally.rate(), |b| b.tally(0.0, every).rate());
        print_row(
            &format!("{} (rig {})", condition.name, condition.rig.name()),
            &tally,
            base,
        );
        if i == 0 {
            baseline = Some(scores);
        } else if last {
            realistic = Some(scores);
        }
    }
    let (Some(baseline), Some(realistic)) = (baseline, realistic) else {
        anyhow::bail!("bench realism has no baseline or no realistic rig to choose a margin on");
    };
    let base = baseline.tally(0.0, every).rate();
    let margin_m = realistic.chosen_margin_m();
    let rig = conditions[conditions.len() - 1].rig.name();
    let grown = format!("arms grown by {}", cm(margin_m));
    print_row(
        &format!("realistic rig, mesh look, {grown} (rig {rig})"),
        &realistic.tally(margin_m, every),
        base,
    );
    for (what, m) in [("no margin", 0.0), (grown.as_str(), margin_m)] {
        print_row(
            &format!(
                "held out ({}): realistic rig, mesh look, {what}",
                scene_names(held_out)
            ),
            &realistic.tally(m, held_out),
            base,
        );
    }
    print_row(
        &format!("baseline, {grown} (rig {})", conditions[0].rig.name()),
        &baseline.tally(margin_m, every),
        base,
    );
    Ok(ExitCode::SUCCESS)
}
