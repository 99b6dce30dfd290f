//! `selfsense infer`: its command line, and the run that feeds a source
//! through the live engine ([`crate::engine`]).

use std::net::IpAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Instant;

use selfsense_model::checkpoint::Model;
use selfsense_recorder::session::SessionClass;
use selfsense_recorder::sim::SimConfig;

use crate::engine::{Session, adapt_to_stream, percentile, serve_until_stopped};
use crate::live::{self, Pace};
use selfsense::commands::args::{ClassArg, Resolution, SceneArg};
use selfsense::viewer::{self, Target};
use selfsense::{eprintln, print, println};

/// `selfsense infer --model runs/g1 --source sim`: run the network on every
/// synchronised sample and stream the frame, a saliency overlay, the
/// prediction beside the truth or label, the joints, a running confusion
/// matrix and the latency to Rerun — by default the web viewer, served on
/// 127.0.0.1 (the URL is printed); `--viewer spawn|connect|none`, `--save FILE.rrd`.
///
/// Sources: `sim` (the simulated robot, in real time), `mcap FILE` (a
/// recording, in real time or `--as-fast-as-possible`), `ros2` (live topics,
/// as `selfsense record` subscribes them: loopback unless
/// `--discovery-range subnet`). When inference is slower than the
/// camera, frames are skipped and counted, never queued without bound.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// A checkpoint (`best.safetensors`) or a run directory.
    #[arg(long)]
    model: PathBuf,
    /// Where samples come from.
    #[arg(long, value_enum, default_value_t = SourceArg::Sim)]
    source: SourceArg,
    /// The recording, for `--source mcap`.
    file: Option<PathBuf>,
    #[command(flatten)]
    out: OutputArgs,
    /// Replay a recording as fast as inference goes (nothing skipped).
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
    /// Simulator scene.
    #[arg(long, value_enum, default_value_t = SceneArg::InLab)]
    scene: SceneArg,
    /// Simulator class.
    #[arg(long, value_enum, default_value_t = ClassArg::Mixed)]
    class: ClassArg,
    /// Simulator frame rate.
    #[arg(long, default_value_t = 15)]
    fps: u32,
    /// Simulator frame size.
    #[arg(long, default_value = "640x360")]
    resolution: Resolution,
    /// Simulator seed of the motion and noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Simulator scene layout (furniture, clutter, light).
    #[arg(long, default_value_t = 0)]
    layout_seed: u64,
    /// Simulated seconds.
    #[arg(long, default_value = "600", value_parser = selfsense::commands::args::parse_seconds)]
    duration: std::time::Duration,
    /// Image topic to pair with joint states (`--source ros2`).
    #[arg(long, default_value = selfsense_recorder::topics::LEFT_IMAGE)]
    image_topic: String,
    /// Joint-state topic (`--source ros2`).
    #[arg(long, default_value = selfsense_recorder::topics::JOINT_STATES)]
    joint_topic: String,
    #[command(flatten)]
    dds: selfsense::commands::args::DdsArgs,
}

/// Where the stream goes (shared with `review`).
#[derive(Debug, Clone, clap::Args)]
pub struct OutputArgs {
    /// Viewer: `web` (served here; the default without `--save`), `spawn`
    /// (native viewer), `connect` (`--connect-url`), `none`.
    #[arg(long, value_enum)]
    viewer: Option<ViewerArg>,
    /// Also write the stream to this `.rrd`.
    #[arg(long, value_name = "FILE.rrd")]
    pub save: Option<PathBuf>,
    /// Address the web viewer and gRPC proxy bind.
    #[arg(long, default_value = "127.0.0.1")]
    bind: IpAddr,
    /// Web viewer port.
    #[arg(long, default_value_t = 9090)]
    web_port: u16,
    /// gRPC proxy port.
    #[arg(long, default_value_t = 9876)]
    grpc_port: u16,
    /// The proxy's memory limit (oldest data dropped first), e.g. `25%` or `2GB`.
    #[arg(long, default_value = "25%")]
    server_memory_limit: String,
    /// The viewer to stream to with `--viewer connect`.
    #[arg(long, default_value = "rerun+http://127.0.0.1:9876/proxy")]
    connect_url: String,
    /// Exit when the source ends instead of serving until Ctrl-C (web viewer).
    #[arg(long)]
    exit_when_done: bool,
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

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ViewerArg {
    /// The bundled web viewer, served on --bind.
    Web,
    /// The native viewer (`rerun` from rerun-sdk on PATH).
    Spawn,
    /// A running viewer at --connect-url.
    Connect,
    /// No viewer (write --save).
    None,
}

impl OutputArgs {
    /// Whether to keep serving the web viewer after the stream ends.
    #[must_use]
    pub fn keep_serving(&self) -> bool {
        !self.exit_when_done
    }

    /// The validated target.
    pub fn target(&self) -> Target {
        let viewer = self.viewer.unwrap_or(if self.save.is_some() {
            ViewerArg::None
        } else {
            ViewerArg::Web
        });
        match viewer {
            ViewerArg::Web => Target::Web {
                bind: self.bind,
                web_port: self.web_port,
                grpc_port: self.grpc_port,
                memory_limit: self.server_memory_limit.clone(),
            },
            ViewerArg::Spawn => Target::Spawn,
            ViewerArg::Connect => Target::Connect(self.connect_url.clone()),
            ViewerArg::None => Target::None,
        }
    }
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    if args.out.target() == Target::None && args.out.save.is_none() && args.predictions.is_none() {
        anyhow::bail!(
            "nowhere to send the stream: give --viewer, --save FILE.rrd or --predictions FILE"
        );
    }
    let stop = selfsense::commands::args::stop_flag()?;
    let mut model = Model::load(&args.model, selfsense_model::default_device())?;
    let pace = if args.as_fast_as_possible {
        Pace::AsFastAsPossible
    } else {
        Pace::RealTime
    };
    let source = match args.source {
        SourceArg::Sim => live::sim(
            SimConfig {
                scene: args.scene.into(),
                class: SessionClass::from(args.class),
                seed: args.seed,
                layout_seed: args.layout_seed,
                fps: args.fps,
                duration_secs: args.duration.as_secs_f64(),
                width: args.resolution.width,
                height: args.resolution.height,
                stereo: false,
                ..SimConfig::default()
            },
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
        adapt_to_stream(&mut model, &source, args.adapt_bn)?
    } else {
        Vec::new()
    };
    let target = args.out.target();
    let viewer = viewer::open("selfsense_infer", &target, args.out.save.as_deref())?;
    if let Some(url) = &viewer.url {
        println!("web viewer: {url}");
    }
    let mut session = Session::new(
        &viewer.rec,
        Some(&model),
        args.saliency_stride,
        args.saliency_threads,
    )?;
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
            "{} saliency overlays ({busy} left out while the saliency thread was busy); overlay latency p50 {:.1} ms, p95 {:.1} ms",
            overlays.len(),
            1000.0 * percentile(&overlays, 0.5),
            1000.0 * percentile(&overlays, 0.95)
        );
    }
    print!("{}", session.confusion_markdown());
    if let Some(file) = &args.predictions {
        export_predictions(&session, file)?;
    }
    if let (Some(url), true) = (&viewer.url, args.out.keep_serving()) {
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
