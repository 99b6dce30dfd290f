//! `selfsense infer`: its command line, and the run that feeds a source
//! through the live engine ([`crate::engine`]).

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Instant;

use selfsense_model::checkpoint::Model;

use crate::engine::{Session, adapt_to_stream, percentile, serve_until_stopped};
use crate::live::{self, Pace};
use selfsense::commands::args::{Checked, Modes, OnlyWith, SetupArgs, SimArgs, ViewerArgs};
use selfsense::viewer::{self, Target};
use selfsense::{eprintln, print, println};

/// `selfsense infer --model runs/g1 --source sim`: run the network on every
/// synchronised sample and stream the frame, a saliency overlay, the
/// prediction beside the truth or label, the joints, a running confusion
/// matrix and the latency to Rerun — by default the web viewer, served on
/// 127.0.0.1 (the URL is printed); `--viewer spawn|connect|none`, `--save FILE.rrd`.
///
/// Sources: `sim` (the simulated robot, in real time; the simulator's flags
/// as `selfsense sim` takes them, `--scene-file`, `--robot` and `--camera`
/// included), `mcap FILE` (a recording, in real time or
/// `--as-fast-as-possible`), `ros2` (live topics, as `selfsense record`
/// subscribes them: loopback unless `--discovery-range subnet`). A flag of
/// one source given with another is a usage error. When inference is slower
/// than the camera, frames are skipped and counted, never queued without
/// bound.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// A checkpoint (`best.safetensors`) or a run directory.
    #[arg(long)]
    model: PathBuf,
    /// Where samples come from.
    #[arg(long, value_enum, default_value_t = SourceArg::Sim)]
    source: SourceArg,
    /// The recording, for `--source mcap`.
    #[arg(required_if_eq("source", "mcap"))]
    file: Option<PathBuf>,
    /// Run the simulator or replay the recording as fast as inference goes
    /// (nothing skipped) instead of in real time.
    #[arg(long)]
    as_fast_as_possible: bool,
    /// Stop after this many samples.
    #[arg(long)]
    max_samples: Option<u64>,
    /// Saliency every Nth sample (0: never).
    #[arg(long, default_value_t = 4)]
    saliency_stride: u64,
    /// Also write every prediction to FILE (.csv or .ndjson, the label
    /// export format: stamp, tag, confidence, provenance `model`), for
    /// `selfsense label --predictions` and `selfsense review --predictions`.
    #[arg(long, value_name = "FILE")]
    predictions: Option<PathBuf>,
    /// Adapt the network to the scene first: re-estimate its batch-norm
    /// statistics from the first N frames of the stream (labels unread;
    /// as `eval --adapt-bn`, beyond the paper), then predict every frame,
    /// those N included. E.g. 64 (about 4 s at 15 fps).
    #[arg(long, value_name = "N", default_value_t = 0)]
    adapt_bn: usize,
    /// libtorch threads of the saliency thread (the prediction thread keeps
    /// libtorch's default): on two cores one leaves a core to predictions.
    #[arg(long, default_value_t = 1)]
    saliency_threads: usize,
    /// Compute saliency on the network's input shrunk to N×N (by averaging
    /// areas), from 32 to the model's size: a forward and a backward pass
    /// at N, cheaper than the backward pass at full size for small N; the
    /// overlay is coarser and explains what the network sees at N, for the
    /// class it predicted at full size [default: the model's size, the
    /// exact gradient of the prediction].
    #[arg(long, value_name = "N")]
    saliency_size: Option<u32>,
    #[command(flatten, next_help_heading = "Simulator (--source sim)")]
    sim: SimArgs,
    #[command(flatten, next_help_heading = "Robot and camera (every source)")]
    setup: SetupArgs,
    /// Simulated seconds.
    #[arg(long, default_value = "600", value_parser = selfsense::commands::args::parse_seconds)]
    duration: std::time::Duration,
    /// Image topic to pair with joint states.
    #[arg(
        long,
        default_value = selfsense_recorder::topics::LEFT_IMAGE,
        help_heading = "ROS 2 (--source ros2)"
    )]
    image_topic: String,
    /// Joint-state topic.
    #[arg(
        long,
        default_value = selfsense_recorder::topics::JOINT_STATES,
        help_heading = "ROS 2 (--source ros2)"
    )]
    joint_topic: String,
    #[command(flatten, next_help_heading = "ROS 2 (--source ros2)")]
    dds: selfsense::commands::args::DdsArgs,
    #[command(flatten, next_help_heading = "Viewer")]
    out: Checked<ViewerArgs>,
    /// Exit when the source ends instead of serving the web viewer until Ctrl-C.
    #[arg(long)]
    exit_when_done: bool,
}

impl Modes for Args {
    const MODES: &'static [OnlyWith] = &[
        OnlyWith {
            flags: &["SimArgs", "duration"],
            mode: "source",
            values: &["sim"],
        },
        OnlyWith {
            flags: &["file"],
            mode: "source",
            values: &["mcap"],
        },
        OnlyWith {
            flags: &["as_fast_as_possible"],
            mode: "source",
            values: &["sim", "mcap"],
        },
        OnlyWith {
            flags: &["image_topic", "joint_topic", "DdsArgs"],
            mode: "source",
            values: &["ros2"],
        },
        OnlyWith {
            flags: &["exit_when_done"],
            mode: "viewer",
            values: &["web"],
        },
    ];
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SourceArg {
    /// The simulated Baxter + ZED, in-process.
    Sim,
    /// A recorded session.
    Mcap,
    /// Live ROS 2 topics.
    Ros2,
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let target = args.out.target()?;
    if target == Target::None && args.out.save.is_none() && args.predictions.is_none() {
        anyhow::bail!(
            "nowhere to send the stream: give --viewer, --save FILE.rrd or --predictions FILE"
        );
    }
    let stop = selfsense::commands::args::stop_flag()?;
    let mut model = Model::load(&args.model, selfsense_model::default_device())?;
    if let Some(side) = args.saliency_size {
        selfsense_model::inference::check_trace_side(side, model.info.image_size)
            .map_err(|e| anyhow::anyhow!("--saliency-size: {e}"))?;
    }
    let pace = if args.as_fast_as_possible {
        Pace::AsFastAsPossible
    } else {
        Pace::RealTime
    };
    let setup = args.setup.load()?;
    let source = match args.source {
        SourceArg::Sim => live::sim(
            // The network sees the left eye only.
            args.sim.config(
                args.duration.as_secs_f64(),
                false,
                selfsense_recorder::sim::SimConfig::default().start_nanos,
                Arc::clone(&setup),
            )?,
            pace,
            Arc::clone(&stop),
            args.max_samples,
        )?,
        SourceArg::Mcap => {
            let file = args
                .file
                .clone()
                .ok_or_else(|| anyhow::anyhow!("--source mcap needs the recording: selfsense infer --model M --source mcap FILE"))?;
            live::session(&file, pace, Arc::clone(&stop), args.max_samples)?
        }
        SourceArg::Ros2 => {
            let topics = selfsense_recorder::record::dds::DdsTopics {
                images: vec![args.image_topic.clone()],
                compressed_images: Vec::new(),
                // The camera model, for a model that draws where it feels its arms.
                camera_infos: vec![selfsense_labeler::auto::camera_info_topic(
                    &args.image_topic,
                )],
                joint_states: args.joint_topic.clone(),
                ground_truth: Some(selfsense_recorder::topics::GROUND_TRUTH.to_owned()),
            };
            live::ros2(
                args.dds.options()?,
                topics,
                Arc::clone(&stop),
                args.max_samples,
            )?
        }
    };
    let first = if args.adapt_bn > 0 {
        adapt_to_stream(&mut model, &source, args.adapt_bn, Some(Arc::clone(&setup)))?
    } else {
        Vec::new()
    };
    let viewer = viewer::open("selfsense_infer", &target, args.out.save.as_deref())?;
    if let Some(url) = &viewer.url {
        println!("web viewer: {url}");
    }
    let mut session = Session::with_saliency_size(
        &viewer.rec,
        Some(&model),
        args.saliency_stride,
        args.saliency_threads,
        crate::engine::InferencePath::default(),
        args.saliency_size,
    )?;
    session.use_setup(setup);
    let started = Instant::now();
    let streamed = (|| {
        for sample in &first {
            session.log(sample, source.skipped.load(Ordering::Relaxed))?;
        }
        // Their latency is the adaptation's wait, not inference's.
        session.latencies.clear();
        for sample in &source.samples {
            session.log(&sample, source.skipped.load(Ordering::Relaxed))?;
            if stop.load(Ordering::Relaxed) {
                break;
            }
        }
        anyhow::Ok(())
    })();
    if let Err(e) = streamed {
        // What was predicted before the failure is kept.
        if let Some(file) = &args.predictions {
            export_predictions(&session, file)?;
        }
        return Err(e);
    }
    let skipped = source.skipped.load(Ordering::Relaxed);
    source.finish()?;
    let (overlays, busy) = session.finish_overlays()?;
    session.log_disagreements()?;
    viewer.rec.flush_blocking()?;
    eprintln!(
        "{} samples in {:.1} s, {skipped} skipped; latency p50 {:.1} ms, p95 {:.1} ms",
        session.count,
        started.elapsed().as_secs_f64(),
        1000.0 * percentile(&session.latencies, 0.5),
        1000.0 * percentile(&session.latencies, 0.95)
    );
    if session.without_camera > 0 {
        eprintln!(
            "{} frames shown without a prediction: no camera info had arrived for them, and the model draws the arms through the camera model",
            session.without_camera
        );
    }
    if session.bad_frames > 0 {
        eprintln!(
            "{} frames left out: their image or joint state could not be used",
            session.bad_frames
        );
    }
    if session.non_finite > 0 {
        eprintln!(
            "{} frames got no prediction: the network's output was not a number",
            session.non_finite
        );
    }
    if !overlays.is_empty() || busy > 0 {
        eprintln!(
            "{} saliency overlays{} ({busy} left out while the saliency thread was busy); overlay latency p50 {:.1} ms, p95 {:.1} ms",
            overlays.len(),
            session
                .shrunk_saliency()
                .map_or_else(String::new, |side| format!(
                    " on the input shrunk to {side}×{side}"
                )),
            1000.0 * percentile(&overlays, 0.5),
            1000.0 * percentile(&overlays, 0.95)
        );
    }
    print!("{}", session.confusion_markdown());
    if let Some(file) = &args.predictions {
        export_predictions(&session, file)?;
    }
    if let (Some(url), false) = (&viewer.url, args.exit_when_done) {
        serve_until_stopped(url, &stop);
    }
    Ok(ExitCode::SUCCESS)
}

/// Writes every prediction `session` made to `file` (the label exchange
/// format) and says so.
fn export_predictions(session: &Session<'_>, file: &std::path::Path) -> anyhow::Result<()> {
    selfsense_labeler::exchange::export(&session.predictions, file)?;
    println!(
        "{} predictions written to {}",
        session.predictions.len(),
        file.display()
    );
    Ok(())
}
