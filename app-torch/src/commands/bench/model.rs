//! `selfsense bench model`.

use std::process::ExitCode;

use selfsense::println;

use super::{Args, baseline_python, tempfile_dir};

/// A row of `bench model`: what, which figure, and whether lower is better.
type ModelRow = (
    &'static str,
    fn(&selfsense_model::bench::Figures) -> f64,
    bool,
);

/// The network against PyTorch eager (same torch, architecture, batch,
/// image size and thread count), one after the other in the same run, and
/// the inference copy live inference runs (batch norms folded into the
/// convolutions, in each weight layout) against both; then training fed
/// by the data loader against compute alone.
pub(super) fn model(args: &Args) -> anyhow::Result<ExitCode> {
    use selfsense_model::bench::{Figures, Network, compute, latency_p50_ms, train_from_dataset};
    use selfsense_model::config::Arch;
    use selfsense_model::inference::Layout;

    /// The inference copy's layouts, `infer`'s (the CPU's default) first.
    const FOLDED: [(Layout, &str); 2] = [
        (
            Layout::Mkldnn,
            "batch norms folded, oneDNN weights (`infer`'s)",
        ),
        (Layout::ChannelsLast, "batch norms folded, channels last"),
    ];

    const SCRIPT: &str = include_str!("../../../../assets/bench/pytorch_model.py");
    let python = baseline_python(args.python.as_deref())?;
    let dir = tempfile_dir()?;
    let script = dir.join("pytorch_model.py");
    std::fs::write(&script, SCRIPT)?;
    let budget = args.seconds;
    println!(
        "## selfsense bench model — paper network, {0}×{0} images, CPU\n",
        args.size
    );
    println!("| threads | measurement | selfsense (tch) | PyTorch eager | ratio |");
    println!("|---|---|---|---|---|");
    let rounds = args.rounds.unwrap_or(3);
    let pytorch = |threads: usize| -> anyhow::Result<Figures> {
        let out = std::process::Command::new(&python)
            .arg(&script)
            .args(["--arch", "paper"])
            .arg(format!("--size={}", args.size))
            .arg(format!("--threads={threads}"))
            .arg(format!("--seconds={}", args.seconds.as_secs_f64()))
            .output()?;
        anyhow::ensure!(
            out.status.success(),
            "the PyTorch baseline failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let theirs: serde_json::Value = serde_json::from_slice(&out.stdout)?;
        let field = |k: &str| theirs[k].as_f64().unwrap_or(f64::NAN);
        Ok(Figures {
            latency_p50_ms: field("latency_p50_ms"),
            inference_samples_per_sec: field("inference_samples_per_sec"),
            train_samples_per_sec: field("train_samples_per_sec"),
        })
    };
    let mut best_train = (0usize, 0.0f64);
    for &threads in &args.threads {
        anyhow::ensure!(threads > 0, "--threads must be positive");
        selfsense_model::set_threads(threads);
        // Both sides run the same libtorch kernels, so what separates them
        // is small beside the machine's drift between windows: each round
        // measures both, taking turns at going first, and the figure is the
        // median of the rounds' ratios (the medians of each side beside it).
        let peak = selfsense_model::bench::gemm_gflops(budget);
        let (mut ours, mut theirs, mut folded) = (Vec::new(), Vec::new(), Vec::new());
        let ours_now = |folded: &mut Vec<Vec<f64>>| -> anyhow::Result<Figures> {
            let plain = compute(Arch::Paper, args.size, budget)?;
            folded.push(
                FOLDED
                    .iter()
                    .map(|(layout, _)| {
                        latency_p50_ms(Arch::Paper, args.size, Network::Folded(*layout), budget)
                    })
                    .collect::<selfsense_model::Result<_>>()?,
            );
            Ok(plain)
        };
        for round in 0..rounds {
            if round % 2 == 0 {
                ours.push(ours_now(&mut folded)?);
                theirs.push(pytorch(threads)?);
            } else {
                theirs.push(pytorch(threads)?);
                ours.push(ours_now(&mut folded)?);
            }
        }
        let rows: [ModelRow; 3] = [
            (
                "inference latency, batch 1 (p50 ms; ratio = PyTorch / ours)",
                |f| f.latency_p50_ms,
                true,
            ),
            (
                "inference, batch 64 (samples/s)",
                |f| f.inference_samples_per_sec,
                false,
            ),
            (
                "training, batch 64, Adam (samples/s)",
                |f| f.train_samples_per_sec,
                false,
            ),
        ];
        for (what, figure, lower_is_better) in rows {
            let ratios: Vec<f64> = ours
                .iter()
                .zip(&theirs)
                .map(|(a, b)| {
                    if lower_is_better {
                        figure(b) / figure(a)
                    } else {
                        figure(a) / figure(b)
                    }
                })
                .collect();
            let median = |values: Vec<f64>| crate::engine::percentile(&values, 0.5);
            let a = median(ours.iter().map(figure).collect());
            let b = median(theirs.iter().map(figure).collect());
            let (low, high) = (
                crate::engine::percentile(&ratios, 0.0),
                crate::engine::percentile(&ratios, 1.0),
            );
            println!(
                "| {threads} | {what} | {a:.1} | {b:.1} | {:.2}× (median of {} rounds' ratios, {low:.2}–{high:.2}) |",
                median(ratios.clone()),
                ratios.len()
            );
        }
        // The inference copy, batch 1: against PyTorch eager and against
        // the network as trained, each round's ratios from the same round.
        for (k, (_, what)) in FOLDED.iter().enumerate() {
            let latency: Vec<f64> = folded.iter().map(|f| f[k]).collect();
            let against = |other: &dyn Fn(usize) -> f64| -> Vec<f64> {
                latency
                    .iter()
                    .enumerate()
                    .map(|(round, ms)| other(round) / ms)
                    .collect()
            };
            let pytorch_ratios = against(&|round| theirs[round].latency_p50_ms);
            let plain_ratios = against(&|round| ours[round].latency_p50_ms);
            let median = |values: &[f64]| crate::engine::percentile(values, 0.5);
            let range = |values: &[f64]| {
                format!(
                    "{:.2}–{:.2}",
                    crate::engine::percentile(values, 0.0),
                    crate::engine::percentile(values, 1.0)
                )
            };
            println!(
                "| {threads} | inference latency, batch 1, {what} (p50 ms; ratio = PyTorch / ours, then the network as trained / ours) | {:.1} | {:.1} | {:.2}× ({}); {:.2}× the network as trained ({}) |",
                median(&latency),
                median(&theirs.iter().map(|f| f.latency_p50_ms).collect::<Vec<_>>()),
                median(&pytorch_ratios),
                range(&pytorch_ratios),
                median(&plain_ratios),
                range(&plain_ratios),
            );
        }
        // The machine's limit for one forward: its operations at the
        // matrix-product peak measured just before.
        let gflop = selfsense_model::bench::forward_gflop(args.size);
        let floor_ms = 1000.0 * gflop / peak;
        let infer_ms =
            crate::engine::percentile(&folded.iter().map(|f| f[0]).collect::<Vec<_>>(), 0.5);
        println!(
            "| {threads} | inference latency, batch 1, {} (p50 ms) against the fp32 floor: {gflop:.2} GFLOP at the matrix-product peak ({peak:.0} GFLOP/s, 1024² products) | {infer_ms:.1} | — | {:.2}× the floor ({floor_ms:.1} ms; goal ≤ 1.1×) |",
            FOLDED[0].1,
            infer_ms / floor_ms
        );
        let train = crate::engine::percentile(
            &ours
                .iter()
                .map(|f| f.train_samples_per_sec)
                .collect::<Vec<_>>(),
            0.5,
        );
        if train > best_train.1 {
            best_train = (threads, train);
        }
    }
    if let Some(dataset) = &args.dataset {
        selfsense_model::set_threads(best_train.0);
        let fed = train_from_dataset(Arch::Paper, dataset, budget)?;
        let compute_only = compute(
            Arch::Paper,
            selfsense_labeler::dataset::DatasetReader::open(dataset)?
                .manifest()
                .size,
            budget,
        )?
        .train_samples_per_sec;
        println!(
            "\n| threads | training fed by the loader from {} | compute only (random tensors) | ratio |\n|---|---|---|---|\n| {} | {fed:.1} samples/s | {compute_only:.1} samples/s | {:.2}× |",
            dataset.display(),
            best_train.0,
            fed / compute_only
        );
    }
    std::fs::remove_dir_all(&dir)?;
    Ok(ExitCode::SUCCESS)
}
