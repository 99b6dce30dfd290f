//! `selfsense bench infer`.

use std::process::ExitCode;

use selfsense::println;
use selfsense_recorder::session::SessionClass;
use selfsense_recorder::sim::SimConfig;

use super::{Args, tempfile_dir};

/// Live inference latency, frame arrival → everything logged, with the
/// simulator in real time at 15 and 30 Hz, with and without saliency (every
/// 4th frame), into an `.rrd` in the temp directory: the network as `infer`
/// runs it (batch norms folded, the overlay from the prediction's traced
/// pass) and, as the baseline in the same run, the network as trained.
pub(super) fn infer(args: &Args) -> anyhow::Result<ExitCode> {
    use std::sync::atomic::{AtomicBool, Ordering};

    use selfsense_model::checkpoint::Model;
    use selfsense_model::config::{Arch, CheckpointInfo, TrainConfig};

    use crate::engine::{InferencePath, Session, percentile};
    use crate::live::{self, Pace};
    use selfsense::viewer::{self, Target};

    let model = Model::new(
        CheckpointInfo {
            format: selfsense_model::config::CHECKPOINT_FORMAT,
            arch: Arch::Paper,
            image_size: args.size,
            proprio_mean: vec![0.0; 51],
            proprio_std: vec![1.0; 51],
            train: TrainConfig::default(),
            epoch: 0,
            validation_accuracy: 0.0,
            test_scene: String::new(),
        },
        selfsense_model::Device::Cpu,
        0,
    );
    if let Some(&threads) = args.threads.first() {
        selfsense_model::set_threads(threads);
    }
    let dir = tempfile_dir()?;
    let policy = match (
        std::env::var("OMP_WAIT_POLICY"),
        std::env::var("GOMP_SPINCOUNT"),
    ) {
        (Ok(policy), _) => format!("OMP_WAIT_POLICY={policy}"),
        (_, Ok(spins)) => format!("GOMP_SPINCOUNT={spins}"),
        _ => "libgomp's default (spin, then sleep)".to_owned(),
    };
    println!(
        "## selfsense bench infer — simulator 1280×720 in real time, network input {0}×{0}, {1} s each, libtorch threads {2} (saliency thread {3}), OpenMP waiting: {policy}\n",
        args.size,
        args.seconds.as_secs_f64(),
        selfsense_model::threads_here(),
        args.saliency_threads
    );
    println!(
        "| rate | saliency | network | samples | skipped | frame logged p50 | p95 | overlays (left out) | saliency compute p50 | overlay logged p50 | p95 | goal |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    let runs = [15u32, 30].into_iter().flat_map(|fps| {
        [0u64, 4].into_iter().flat_map(move |stride| {
            [InferencePath::Folded, InferencePath::Plain]
                .into_iter()
                .map(move |path| (fps, stride, path, None))
        })
    });
    // With `--saliency-size`: the folded network's overlays on the shrunk
    // input too, at 15 Hz every 4th frame, after the full-size one.
    let shrunk = args
        .saliency_size
        .map(|side| (15u32, 4u64, InferencePath::Folded, Some(side)));
    let runs: Vec<_> = runs.collect();
    let at = runs
        .iter()
        .position(|r| r.0 == 15 && r.1 == 4 && r.2 == InferencePath::Folded)
        .map_or(runs.len(), |i| i + 1);
    let runs: Vec<_> = runs[..at]
        .iter()
        .copied()
        .chain(shrunk)
        .chain(runs[at..].iter().copied())
        .collect();
    for (fps, stride, path, side) in runs {
        let stop = std::sync::Arc::new(AtomicBool::new(false));
        let source = live::sim(
            SimConfig {
                class: SessionClass::Mixed,
                fps,
                duration_secs: args.seconds.as_secs_f64() + 1.0,
                width: 1280,
                height: 720,
                stereo: false,
                ..SimConfig::default()
            },
            Pace::RealTime,
            stop,
            Some((f64::from(fps) * args.seconds.as_secs_f64()) as u64),
        )?;
        let rrd = dir.join(format!(
            "infer-{fps}-{stride}-{path:?}-{}.rrd",
            side.unwrap_or(args.size)
        ));
        let viewer = viewer::open("selfsense_bench", &Target::None, Some(&rrd))?;
        let mut session = Session::with_saliency_size(
            &viewer.rec,
            Some(&model),
            stride,
            args.saliency_threads,
            path,
            side,
        )?;
        for sample in &source.samples {
            session.log(&sample, source.skipped.load(Ordering::Relaxed))?;
        }
        let skipped = source.skipped.load(Ordering::Relaxed);
        source.finish()?;
        let (overlays, busy) = session.finish_overlays()?;
        viewer.rec.flush_blocking()?;
        let p95 = 1000.0 * percentile(&session.latencies, 0.95);
        let overlay_p95 = 1000.0 * percentile(&overlays, 0.95);
        let met = |yes: bool| if yes { "met" } else { "**not met**" };
        let goal = match (fps, stride) {
            (15, 4) => format!(
                "p95 ≤ 50 ms, overlays p95 ≤ 120 ms, none skipped or left out: {}",
                met(p95 <= 50.0 && overlay_p95 <= 120.0 && skipped == 0 && busy == 0)
            ),
            (30, 0) => format!("none skipped: {}", met(skipped == 0)),
            _ => "—".to_owned(),
        };
        let ms = |v: f64| {
            if v.is_nan() {
                "—".to_owned()
            } else {
                format!("{v:.1} ms")
            }
        };
        println!(
            "| {fps} Hz | {} | {} | {} | {skipped} | {:.1} ms | {p95:.1} ms | {} ({busy}) | {} | {} | {} | {goal} |",
            match (stride, side) {
                (0, _) => "off".to_owned(),
                (_, Some(side)) => format!("every {stride}th, on the input shrunk to {side}²"),
                _ => format!("every {stride}th"),
            },
            match path {
                InferencePath::Folded => "folded (`infer`'s)",
                InferencePath::Plain => "as trained",
            },
            session.count,
            1000.0 * percentile(&session.latencies, 0.5),
            overlays.len(),
            ms(1000.0 * percentile(&session.saliency_compute, 0.5)),
            ms(1000.0 * percentile(&overlays, 0.5)),
            ms(overlay_p95),
        );
    }
    std::fs::remove_dir_all(&dir)?;
    Ok(ExitCode::SUCCESS)
}
