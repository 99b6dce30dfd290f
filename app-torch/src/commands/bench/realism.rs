//! `selfsense bench realism`: how far the automatic labels fall from the
//! simulator's ground truth as the simulated robot stops sharing the
//! labeller's model, one imperfection at a time.
//!
//! The baseline is the simulator as the labeller assumes it (the ideal rig,
//! the robot drawn as its collision primitives): the labeller then measures
//! its own model. Every other row changes one thing — the robot's look, the
//! camera's true mount, the frames' stamps — or all of them (the realistic
//! rig with the mesh look), and gives its agreement beside the baseline's.
//! The realistic rig's operator judges the view by what the camera shows;
//! one more row has it judge by the labeller's model instead, so that
//! covers wider than the model can show at the image's edge.
//!
//! The last rows label that one again with the arms' collision shapes
//! grown by a margin (`label --auto --arm-margin`):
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
use selfsense_model::config::{Recipe, TrainConfig};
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
    // The realistic rig whose operator put the arms out of view by the
    // labeller's model instead of by what the camera shows: covers wider
    // than the model may show at the image's edge. The arm margin is
    // chosen on this one.
    let realistic = Rig::preset_toml("realistic").context("the realistic preset")?;
    let judged_by_model =
        realistic.replace("judges_view_by = \"camera\"", "judges_view_by = \"model\"");
    anyhow::ensure!(
        judged_by_model != realistic,
        "the realistic preset no longer names its operator's judges_view_by"
    );
    out.push(Condition {
        name: "realistic rig, mesh look, view judged by the model".to_owned(),
        look: RobotLook::Meshes,
        rig: rig("realistic-judged-by-model", &judged_by_model)?,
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
    // Checked before the labels' half runs, not after it.
    if args.experiment {
        anyhow::ensure!(
            args.seconds.as_secs_f64() >= 8.0,
            "bench realism --experiment needs --seconds 8 or more (the arms need a few seconds to reach the view)"
        );
        anyhow::ensure!(args.epochs > 0, "--epochs must be at least 1");
    }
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
        "the last rows grow the arms' collision shapes by the margin (`label --auto --arm-margin`) with the best agreement on {} of the realistic rig with the mesh look and the view judged by the model, among {}; {} are held out",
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
    // The baseline (first) and the realistic rig judged by the model
    // (last) are labelled with every candidate margin too.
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
    let last = &conditions[conditions.len() - 1];
    let grown = format!("arms grown by {}", cm(margin_m));
    print_row(
        &format!("{}, {grown} (rig {})", last.name, last.rig.name()),
        &realistic.tally(margin_m, every),
        base,
    );
    for (what, m) in [("no margin", 0.0), (grown.as_str(), margin_m)] {
        print_row(
            &format!(
                "held out ({}): {}, {what}",
                scene_names(held_out),
                last.name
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
    if args.experiment {
        experiment(args, &dir)?;
    }
    Ok(ExitCode::SUCCESS)
}

/// The recipes `bench realism --experiment` trains: the paper's, the best
/// without the mask and the kinematic mask (beyond the paper).
const EXPERIMENT_RECIPES: [Recipe; 3] = [Recipe::Paper, Recipe::SelfsenseNoMask, Recipe::Selfsense];

/// One simulated set-up's experiment: each row's mean accuracy and mean
/// balanced accuracy on the case mix over the four groups, by row name.
struct Measured {
    rows: Vec<(String, String, f64, f64)>,
    samples: usize,
}

/// Records, labels and builds a dataset of `look` on `rig` and runs the
/// leave-one-scene-out protocol on it with [`EXPERIMENT_RECIPES`].
fn run_experiment(
    args: &Args,
    dir: &std::path::Path,
    name: &str,
    rig: &Rig,
    look: RobotLook,
) -> anyhow::Result<Measured> {
    use selfsense_labeler::auto::auto_label_and_save;
    use selfsense_labeler::dataset::DatasetConfig;
    use selfsense_model::experiment::{Protocol, Row, run_protocol};
    use selfsense_model::train::RunOptions;

    let root = dir.join(slug(name));
    std::fs::create_dir_all(&root).with_context(|| format!("creating {}", root.display()))?;
    let rig = Arc::new(rig.clone());
    let mut files = Vec::new();
    for (i, scene) in SceneKind::ALL.into_iter().enumerate() {
        for (k, class) in [SessionClass::SelfInView, SessionClass::Environment]
            .into_iter()
            .enumerate()
        {
            let config = SimConfig {
                scene,
                class,
                seed: (100 + 2 * i + k) as u64,
                fps: 15,
                duration_secs: args.seconds.as_secs_f64(),
                width: args.resolution.width,
                height: args.resolution.height,
                stereo: false,
                rig: Arc::clone(&rig),
                look,
                ..SimConfig::default()
            };
            let path = root.join(format!("{}_{}.mcap", scene.name(), class.as_str()));
            let mut record = RecordConfig::new(path.clone(), sim::description(&config));
            record.max_interval_nanos = rig.pairing_slop_nanos();
            let _ = sim::record(SimSource::new(config)?, record, sim::Pace::AsFastAsPossible)
                .with_context(|| format!("recording {}", path.display()))?;
            let _ = auto_label_and_save(&path, &AutoConfig::default())
                .with_context(|| format!("labelling {}", path.display()))?;
            files.push(path);
        }
    }
    let dataset = root.join("dataset");
    let built = selfsense_labeler::dataset::build(
        &files,
        &dataset,
        &DatasetConfig {
            size: 64,
            masks: true,
            ..DatasetConfig::default()
        },
    )?;
    let rows = EXPERIMENT_RECIPES
        .iter()
        .map(|&recipe| {
            Row::recipe(TrainConfig {
                epochs: args.epochs,
                batch_size: 32,
                ..recipe.config()
            })
        })
        .collect();
    let output = root.join("experiment");
    let protocol = Protocol {
        dataset: &dataset,
        output: &output,
        rows,
        selection: None,
        seeds: 1,
        saliency_per_case: 0,
        adapt_bn: false,
        setup: None,
        options: RunOptions::fresh(selfsense_model::default_device()),
        resume: false,
    };
    let (_, results) = run_protocol(&protocol, &mut crate::commands::experiment::Terminal)?;
    let mean = |groups: &[selfsense_model::experiment::GroupScores],
                f: &dyn Fn(&selfsense_model::eval::Confusion) -> f64| {
        groups.iter().map(|g| f(&g.test)).sum::<f64>() / groups.len().max(1) as f64
    };
    let measured = Measured {
        rows: results
            .rows
            .iter()
            .map(|r| {
                (
                    r.name.clone(),
                    r.description.clone(),
                    mean(&r.groups, &|c| c.accuracy()),
                    mean(&r.groups, &|c| c.balanced_accuracy()),
                )
            })
            .collect(),
        samples: built.samples.len(),
    };
    std::fs::remove_dir_all(&root)
        .with_context(|| format!("removing the benchmark's {}", root.display()))?;
    Ok(measured)
}

/// `--experiment`: each recipe's accuracy on the ideal rig with the
/// primitives look and on the realistic rig with the mesh look, beside the
/// baselines measured on the same items.
fn experiment(args: &Args, dir: &std::path::Path) -> anyhow::Result<()> {
    let setups = [
        (
            "ideal rig, primitives look",
            Rig::ideal(),
            RobotLook::Primitives,
        ),
        (
            "realistic rig, mesh look",
            Rig::realistic(),
            RobotLook::Meshes,
        ),
    ];
    let mut measured = Vec::new();
    for (name, rig, look) in &setups {
        measured.push(run_experiment(args, dir, name, rig, *look)?);
    }
    let (ideal, realistic) = (&measured[0], &measured[1]);
    println!(
        "
bench realism --experiment: the leave-one-scene-out protocol on a dataset of each set-up ({} s a session, four scenes × self/environment at {}x{}, 64² images, reference cases, labels from the automatic labeller; {} and {} samples), each recipe trained {} epochs a group from random initialisation with batch 32 (overrides of each recipe), one seed; accuracy on the case mix, mean of the four groups (balanced accuracy in brackets); every row on the same items as its set-up's baselines",
        args.seconds.as_secs_f64(),
        args.resolution.width,
        args.resolution.height,
        ideal.samples,
        realistic.samples,
        args.epochs
    );
    println!();
    println!(
        "| row | {} | {} | realistic ÷ ideal |",
        setups[0].0, setups[1].0
    );
    println!("|---|---|---|---|");
    for (name, description, accuracy, balanced) in &ideal.rows {
        let other = realistic
            .rows
            .iter()
            .find(|r| &r.0 == name)
            .with_context(|| format!("the realistic set-up has no row {name}"))?;
        println!(
            "| {description} | {} ({}) | {} ({}) | {:.3} |",
            pct(*accuracy),
            pct(*balanced),
            pct(other.2),
            pct(other.3),
            other.2 / accuracy
        );
    }
    Ok(())
}
