//! `selfsense bench`.

use std::hint::black_box;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use selfsense_recorder::session::SessionClass;
use selfsense_recorder::sim::{SceneKind, SimConfig, SimSource};

/// `selfsense bench sim`: measure a stage against a baseline taken in the
/// same run (sim, record, dataset, model, infer) and print the ratios that
/// BENCHMARKS.md reports.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// What to measure.
    #[arg(value_enum)]
    target: Target,
    /// Seconds to spend on each measurement.
    #[arg(long, default_value_t = 5.0)]
    seconds: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Target {
    /// The simulator's renderer at 1280×720, one core.
    Sim,
    /// Recording the simulator over DDS (issue 4).
    Record,
    /// Building and reading a dataset (issue 5).
    Dataset,
    /// Training and inference against `PyTorch` (issue 7).
    Model,
    /// Live inference latency (issue 8).
    Infer,
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(args.seconds > 0.0, "--seconds must be positive");
    match args.target {
        Target::Sim => sim(Duration::from_secs_f64(args.seconds)),
        Target::Record => super::not_built("bench record", 4),
        Target::Dataset => super::not_built("bench dataset", 5),
        Target::Model => super::not_built("bench model", 7),
        Target::Infer => super::not_built("bench infer", 8),
    }
}

/// Runs `step` repeatedly for about `budget`; returns calls per second.
fn rate(budget: Duration, mut step: impl FnMut(u64)) -> f64 {
    step(0); // warm-up
    let start = Instant::now();
    let mut n = 0;
    while start.elapsed() < budget {
        n += 1;
        step(n);
    }
    n as f64 / start.elapsed().as_secs_f64()
}

fn sim(budget: Duration) -> anyhow::Result<ExitCode> {
    const GOAL_FPS: f64 = 60.0;
    let (width, height) = (1280u32, 720u32);
    // Baseline: the least any renderer must do per frame — fill a 720p
    // BGRA buffer and copy it once (what publishing or writing costs).
    let frame_bytes = (width * height * 4) as usize;
    let mut source_buf = vec![0u8; frame_bytes];
    let baseline = rate(budget, |n| {
        source_buf.fill(n as u8);
        let copy = source_buf.clone();
        black_box(copy);
    });
    let mut rows = Vec::new();
    for (label, stereo) in [("left eye", false), ("stereo pair", true)] {
        let mut source = SimSource::new(SimConfig {
            scene: SceneKind::FrontComputers,
            class: SessionClass::SelfInView,
            seed: 7,
            fps: 60,
            duration_secs: 60.0,
            width,
            height,
            stereo,
            ..SimConfig::default()
        })?;
        // Frames across moves and goals, so arm coverage varies as in a session.
        let fps = rate(budget, |n| {
            let frame = source.frame_at((n % 3000) as f64 / 50.0);
            black_box(frame);
        });
        rows.push((label, fps));
    }
    println!("## selfsense bench sim — 1280×720 bgra8, one core\n");
    println!("| measurement | frames/s | vs 60 fps goal | vs fill+copy baseline |");
    println!("|---|---|---|---|");
    println!("| baseline: fill + copy one 720p frame | {baseline:.0} | — | 1.00× |");
    for (label, fps) in rows {
        println!(
            "| simulator, {label} (render, exposure, noise, ground truth) | {fps:.1} | {:.2}× | {:.3}× |",
            fps / GOAL_FPS,
            fps / baseline
        );
    }
    Ok(ExitCode::SUCCESS)
}
