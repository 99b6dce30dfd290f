//! `selfsense bench pytorch`: the Python package's PyTorch reading of a
//! dataset against the Rust loader, and its trainer on one process and on
//! two (`DistributedDataParallel` over gloo) against the Rust trainer, each
//! measured in the same run on the same dataset.

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use selfsense::{eprintln, println};
use selfsense_labeler::dataset::DatasetReader;
use selfsense_model::config::{Recipe, TrainConfig};

use super::{Args, baseline_python, labelled_sim_session, tempfile_dir};

/// Samples recorded when no `--samples` is given.
const DEFAULT_SAMPLES: u64 = 4_000;
/// The global batch every measurement uses (the paper's).
const BATCH: usize = 64;
/// Training steps of each trainer's measured epoch.
const TRAIN_STEPS: usize = 6;

/// Runs the benchmark: the dataset given or one recorded here, then the
/// loader and trainer tables.
pub(super) fn pytorch(args: &Args) -> anyhow::Result<ExitCode> {
    let python = baseline_python(args.python.as_deref())?;
    let package = package_dir()?;
    let scratch = tempfile_dir()?;
    let dataset = match &args.dataset {
        Some(dir) => dir.clone(),
        None => record_dataset(args, &scratch)?,
    };
    let reader = Arc::new(DatasetReader::open(&dataset)?);
    let m = reader.manifest();
    println!(
        "## selfsense bench pytorch — {} samples at {}², {} items, group 1\n",
        m.samples.len(),
        m.size,
        m.items.len()
    );
    println!(
        "Reading a group's training items as training reads them (augmented, normalised, in batches of {BATCH}), {:.0} s each:\n",
        args.seconds.as_secs_f64()
    );
    println!(
        "| recipe | Rust `data::Loader` (one thread) | PyTorch `DataLoader`, no worker | PyTorch, 1 worker process | ratio PyTorch (best) / Rust |"
    );
    println!("|---|---|---|---|---|");
    let mut recipes = vec![Recipe::Paper];
    if reader.has_masks() {
        recipes.push(Recipe::Selfsense);
    }
    for recipe in recipes {
        let rust = rust_loader(&reader, recipe, args.seconds)?;
        let inline = python_loader(&python, &package, &dataset, recipe, args.seconds, 0)?;
        let worker = python_loader(&python, &package, &dataset, recipe, args.seconds, 1)?;
        println!(
            "| {} | {rust:.0} items/s | {inline:.0} items/s | {worker:.0} items/s | {:.2}× |",
            recipe.name(),
            inline.max(worker) / rust
        );
    }
    println!();
    println!(
        "Training the paper's recipe, one epoch of {TRAIN_STEPS} steps of {BATCH} (training time only, not validation):\n"
    );
    println!("| trainer | samples/s | ratio to one PyTorch process |");
    println!("|---|---|---|");
    let rust = rust_trainer(&dataset, &scratch.join("rust-run"))?;
    let one = python_trainer(&python, &package, &dataset, &scratch.join("py-1"), 1)?;
    let two = python_trainer(&python, &package, &dataset, &scratch.join("py-2"), 2)?;
    println!(
        "| `selfsense train` (tch, libtorch's threads) | {rust:.1} | {:.2}× |",
        rust / one
    );
    println!("| `python -m selfsense.train`, 1 process (torch's threads) | {one:.1} | 1.00× |");
    println!(
        "| `torchrun --nproc_per_node 2`, DDP over gloo, 1 thread each | {two:.1} | {:.2}× |",
        two / one
    );
    println!();
    println!(
        "(On one machine the two processes share its cores; this measures DDP's overhead there, not a cluster's scaling.)"
    );
    Ok(ExitCode::SUCCESS)
}

/// The checkout's `python/` package directory (the source of the installed
/// editable package), put on `PYTHONPATH` so a Python without it installed
/// still finds it.
fn package_dir() -> anyhow::Result<PathBuf> {
    let checkout = Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")));
    let package = checkout.join("python");
    anyhow::ensure!(
        package.join("selfsense").is_dir(),
        "bench pytorch runs the Python package of the checkout this binary was built from, and it has none: {}",
        package.display()
    );
    Ok(package)
}

/// Eight labelled simulator sessions (four scenes, self and environment)
/// and their dataset with masks at `--size`.
fn record_dataset(args: &Args, scratch: &Path) -> anyhow::Result<PathBuf> {
    use selfsense_labeler::dataset::{DatasetConfig, build};
    use selfsense_recorder::session::{ChunkCompression, SessionClass};
    use selfsense_recorder::sim::SceneKind;

    let per_session = args.samples.unwrap_or(DEFAULT_SAMPLES).div_ceil(8).max(1);
    let started = Instant::now();
    let mut sessions = Vec::new();
    for scene in SceneKind::ALL {
        for class in [SessionClass::SelfInView, SessionClass::Environment] {
            let path = scratch.join(format!("{}_{}.mcap", scene.name(), class.as_str()));
            labelled_sim_session(
                &path,
                scene,
                class,
                30,
                per_session,
                args.resolution,
                ChunkCompression::None,
            )?;
            sessions.push(path);
        }
    }
    let out = scratch.join("dataset");
    let _ = build(
        &sessions,
        &out,
        &DatasetConfig {
            size: args.size,
            masks: true,
            ..DatasetConfig::default()
        },
    )?;
    eprintln!(
        "recorded, labelled and built the dataset in {:.0} s",
        started.elapsed().as_secs_f64()
    );
    Ok(out)
}

/// The recipe's configuration with the benchmark's batch.
fn config_for(recipe: Recipe) -> TrainConfig {
    TrainConfig {
        batch_size: BATCH,
        ..recipe.config()
    }
}

/// Items a second through the trainer's own epoch plan and loader, epoch
/// after epoch for `budget`.
fn rust_loader(
    reader: &Arc<DatasetReader>,
    recipe: Recipe,
    budget: Duration,
) -> anyhow::Result<f64> {
    use selfsense_model::data::{Loader, Normaliser};
    use selfsense_model::train::{epoch_plan, group, paste_for};

    let config = config_for(recipe);
    let train = group(reader, config.group)?.train.clone();
    anyhow::ensure!(
        !train.is_empty(),
        "group {} of the dataset has no training items: record more samples (--samples) or give a larger --dataset",
        config.group
    );
    let normaliser = Arc::new(Normaliser::for_config(reader, &train, &config)?);
    let paste = paste_for(reader, &train, &config);
    let (mut read, mut epoch) = (0usize, 0usize);
    let started = Instant::now();
    'epochs: while started.elapsed() < budget {
        epoch += 1;
        let plan = epoch_plan(reader, &train, &config, paste.clone(), epoch)?;
        let loader = Loader::start_planned(Arc::clone(reader), plan, Arc::clone(&normaliser))?;
        for batch in loader {
            read += std::hint::black_box(batch?).items.len();
            if started.elapsed() >= budget {
                break 'epochs;
            }
        }
    }
    Ok(read as f64 / started.elapsed().as_secs_f64())
}

/// `python -m selfsense.bench loader`'s items a second.
fn python_loader(
    python: &Path,
    package: &Path,
    dataset: &Path,
    recipe: Recipe,
    budget: Duration,
    workers: usize,
) -> anyhow::Result<f64> {
    let out = run_python(
        Command::new(python)
            .env("PYTHONPATH", package)
            .args(["-m", "selfsense.bench", "loader"])
            .arg(dataset)
            .args([
                "--recipe",
                recipe.name(),
                "--batch-size",
                &BATCH.to_string(),
            ])
            .args(["--seconds", &budget.as_secs_f64().to_string()])
            .args(["--workers", &workers.to_string()]),
        "the PyTorch loader",
    )?;
    let line: serde_json::Value = serde_json::from_str(out.trim())
        .with_context(|| format!("the PyTorch loader printed {out:?}, not its JSON line"))?;
    line["items_per_sec"]
        .as_f64()
        .context("the PyTorch loader's JSON line has no items_per_sec")
}

/// The Rust trainer's samples a second over one epoch of the paper's recipe.
fn rust_trainer(dataset: &Path, run: &Path) -> anyhow::Result<f64> {
    use selfsense_model::train::{RunOptions, train};

    let config = TrainConfig {
        epochs: 1,
        max_steps_per_epoch: TRAIN_STEPS,
        ..config_for(Recipe::Paper)
    };
    let report = train(
        dataset,
        run,
        &config,
        &RunOptions::fresh(selfsense_model::Device::Cpu),
        &mut |_| {},
    )?;
    report
        .epochs
        .first()
        .map(|e| e.samples_per_sec)
        .context("the Rust trainer logged no epoch")
}

/// The PyTorch trainer's samples a second over the same epoch, on
/// `processes` processes (`torchrun` on 127.0.0.1 for more than one).
fn python_trainer(
    python: &Path,
    package: &Path,
    dataset: &Path,
    run: &Path,
    processes: usize,
) -> anyhow::Result<f64> {
    let mut command = Command::new(python);
    command.env("PYTHONPATH", package);
    if processes > 1 {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .context("finding a free port on 127.0.0.1 for torchrun")?
            .port();
        command
            .env("GLOO_SOCKET_IFNAME", "lo")
            .args(["-m", "torch.distributed.run", "--nproc_per_node"])
            .arg(processes.to_string())
            .args(["--master_addr", "127.0.0.1", "--master_port"])
            .arg(port.to_string());
    }
    let _ = run_python(
        command
            .args(["-m", "selfsense.train"])
            .arg(dataset)
            .arg("-o")
            .arg(run)
            .args(["--epochs", "1", "--batch-size", &BATCH.to_string()])
            .args(["--max-steps-per-epoch", &TRAIN_STEPS.to_string()]),
        "the PyTorch trainer",
    )?;
    let log = std::fs::read_to_string(run.join("train.jsonl"))
        .with_context(|| format!("reading the PyTorch trainer's log in {}", run.display()))?;
    let first: serde_json::Value = serde_json::from_str(log.lines().next().unwrap_or_default())
        .with_context(|| {
            format!(
                "the PyTorch trainer's log in {} has no epoch line",
                run.display()
            )
        })?;
    first["samples_per_sec"]
        .as_f64()
        .context("the PyTorch trainer's epoch line has no samples_per_sec")
}

/// Runs a Python command to completion: its stdout, or an error with its
/// stderr's end.
fn run_python(command: &mut Command, what: &str) -> anyhow::Result<String> {
    let out = command
        .output()
        .with_context(|| format!("starting {what} ({})", command.get_program().display()))?;
    if !out.status.success() {
        let stderr = String::from_utf8_lossy(&out.stderr);
        let tail: Vec<&str> = stderr.lines().rev().take(15).collect();
        anyhow::bail!(
            "{what} failed ({}):\n{}",
            out.status,
            tail.into_iter().rev().collect::<Vec<_>>().join("\n")
        );
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}
