//! The live engine `infer`, `review` and `bench infer` share: each
//! synchronised sample predicted (when there is a model), logged to Rerun
//! with its frame, saliency overlay (computed on a thread of its own, every
//! few frames), truth or label, joints, running confusion and latency, and
//! kept in the label exchange format.
//!
//! The network runs as [`InferencePath`] says: by default the inference
//! copy ([`InferenceNet`]: batch norms folded into the convolutions, weights
//! laid out for oneDNN), built once when the session starts. A frame due
//! for an overlay is then predicted by a traced pass whose graph the
//! saliency thread walks back, so an overlay costs one backward pass there,
//! not a second forward pass; the saliency thread runs at a lower priority,
//! so a prediction never waits behind it for a core.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use selfsense_labeler::input::{Prepared, Preparer};
use selfsense_labeler::proprio::Proprio;
use selfsense_labeler::resize::area_resize_rgb_to;
use selfsense_labeler::{Label, Provenance, Tag};
use selfsense_model::checkpoint::Model;
use selfsense_model::eval::{Confusion, confusion_markdown};
use selfsense_model::inference::{InferenceNet, Traced};
use selfsense_model::saliency::{Method, Target, saliency_given, saliency_traced};
use selfsense_recorder::topics::BAXTER_JOINT_NAMES;

use crate::live::{self, LiveSample};
use selfsense::eprintln;

/// Which network live inference runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum InferencePath {
    /// The inference copy ([`InferenceNet::new`]); overlays from the
    /// prediction's own traced pass.
    #[default]
    Folded,
    /// The network as trained ([`selfsense_model::predict::p_self`]);
    /// overlays from a forward and a backward pass of the saliency thread's
    /// own copy. The baseline `bench infer` measures the default against.
    Plain,
}

/// Running totals and what is logged per sample.
pub struct Session<'a> {
    rec: &'a rerun::RecordingStream,
    model: Option<&'a Model>,
    /// The inference copy of `model`, on [`InferencePath::Folded`].
    folded: Option<InferenceNet>,
    saliency_stride: u64,
    /// The side overlays are computed at when it is smaller than the
    /// model's ([`Work::Shrunk`]).
    shrunk_to: Option<u32>,
    confusion: Confusion,
    last_state: Option<bool>,
    /// (time in seconds, what differs) of each disagreement.
    pub disagreements: Vec<(f64, String)>,
    first_stamp: Option<u64>,
    /// Per-sample latency from arrival to logged, seconds.
    pub latencies: Vec<f64>,
    /// Samples logged.
    pub count: u64,
    saliency_worker: Option<SaliencyWorker>,
    /// Seconds each overlay's saliency took to compute (after `finish_overlays`).
    pub saliency_compute: Vec<f64>,
    /// Predictions given from a file (p(self) by image stamp), used when
    /// there is no model.
    given: HashMap<u64, f32>,
    /// Every prediction made or given, in the label exchange format.
    pub predictions: Vec<Label>,
    /// Makes the model's inputs (with the arms' masks, for a model that takes them).
    preparer: Option<Preparer>,
    /// Frames such a model could not predict: no camera model had arrived.
    pub without_camera: u64,
    /// Frames left out whole: an image or joint state that does not decode.
    pub bad_frames: u64,
    /// Frames whose prediction was not a number (left out of the predictions).
    pub non_finite: u64,
}

/// The most frames `Session::log` names on the terminal when it leaves
/// them out (the count covers all of them).
const NAMED_BAD_FRAMES: u64 = 5;

/// One saliency overlay to compute.
struct SaliencyJob {
    index: u64,
    stamp_nanos: u64,
    arrival: Instant,
    work: Work,
    view: (u32, u32),
}

/// What is left of an overlay's computation.
enum Work {
    /// The backward pass of the prediction's traced pass.
    Backward(Traced),
    /// A traced pass of the worker's own inference copy on the input shrunk
    /// to the saliency size, explaining the prediction made at full size.
    Shrunk {
        /// The network's input, as the prediction took it.
        input: Box<Prepared>,
        /// The prediction thread's p(self) for it (at the model's size).
        p_self: f32,
    },
    /// A forward and a backward pass of the worker's own copy of the network.
    Whole {
        /// The network's input, as the prediction took it.
        input: Box<Prepared>,
        /// The prediction thread's p(self) for it.
        p_self: f32,
    },
}

/// (arrival → overlay logged, saliency computation), seconds.
type OverlayTiming = (f64, f64);

/// Saliency on its own thread (with its own copy of the network, for
/// [`InferencePath::Plain`]), so the prediction path never waits for a
/// backward pass: one job at a time; a frame due for an overlay while the
/// last one is still being computed gets none (counted). The thread runs
/// [`selfsense_recorder::tuning::BACKGROUND_NICE`] nice levels down: on a
/// machine with no core to spare, the prediction takes the core first.
struct SaliencyWorker {
    tx: Option<crossbeam_channel::Sender<SaliencyJob>>,
    handle: Option<std::thread::JoinHandle<anyhow::Result<Vec<OverlayTiming>>>>,
    /// Overlays not computed because the worker was busy.
    busy: u64,
}

impl SaliencyWorker {
    fn start(
        model: &Model,
        rec: rerun::RecordingStream,
        threads: usize,
        path: InferencePath,
        shrunk_to: Option<u32>,
    ) -> anyhow::Result<Self> {
        // Shrunk saliency runs on an inference copy of the worker's own.
        let shrunk = match shrunk_to {
            Some(side) => Some((side, InferenceNet::new(model)?)),
            None => None,
        };
        let copy = match path {
            InferencePath::Folded => None,
            InferencePath::Plain => {
                let mut copy = Model::new(model.info.clone(), model.vs.device(), 0);
                copy.vs.copy(&model.vs)?;
                // Gradients to the image only: none of the weights' are wanted.
                copy.vs.freeze();
                Some(copy)
            }
        };
        // The prediction thread keeps its own thread count.
        let _ = selfsense_model::threads_here();
        let (tx, rx) = crossbeam_channel::bounded::<SaliencyJob>(1);
        let handle = std::thread::Builder::new().name("saliency".into()).spawn(
            move || -> anyhow::Result<Vec<OverlayTiming>> {
                selfsense_model::set_threads(threads);
                selfsense_recorder::tuning::lower_thread_priority(
                    selfsense_recorder::tuning::BACKGROUND_NICE,
                );
                let mut latencies = Vec::new();
                for job in &rx {
                    rec.set_time_sequence("sample", job.index as i64);
                    rec.set_timestamp_nanos_since_epoch("capture", job.stamp_nanos as i64);
                    let computing = Instant::now();
                    let sal = match (job.work, &copy) {
                        (Work::Backward(traced), _) => {
                            saliency_traced(traced, Target::Predicted, None)?
                        }
                        (Work::Whole { input, p_self }, Some(copy)) => saliency_given(
                            copy,
                            (&*input).into(),
                            Method::Vanilla,
                            Target::Predicted,
                            None,
                            p_self,
                        )?,
                        (Work::Whole { .. }, None) => {
                            anyhow::bail!("a saliency job needs a copy of the network and the saliency thread has none")
                        }
                        (Work::Shrunk { input, p_self }, _) => {
                            let Some((side, net)) = &shrunk else {
                                anyhow::bail!("a shrunk saliency job needs the saliency thread's inference copy")
                            };
                            let mut traced = net.p_self_traced_at((&*input).into(), *side)?;
                            // Explain the class predicted at full size.
                            traced.p_self = p_self;
                            saliency_traced(traced, Target::Predicted, None)?
                        }
                    };
                    let compute = computing.elapsed().as_secs_f64();
                    let overlay =
                        selfsense_model::plot::saliency_rgba(&sal.overlay_map(), sal.size, 1.0);
                    let (w, h) = job.view;
                    // Logged at the saliency's resolution and scaled onto the
                    // frame by a transform: the viewer stretches it, we do not.
                    let size = sal.size;
                    rec.log(
                        "camera/saliency",
                        &rerun::Transform3D::from_scale([
                            w as f32 / size as f32,
                            h as f32 / size as f32,
                            1.0,
                        ]),
                    )?;
                    rec.log(
                        "camera/saliency",
                        &rerun::Image::from_rgba32(overlay.into_raw(), [size, size])
                            .with_opacity(0.8)
                            .with_draw_order(1.0),
                    )?;
                    let latency = job.arrival.elapsed().as_secs_f64();
                    rec.log(
                        "metrics/overlay_latency_ms",
                        &rerun::Scalars::single(1000.0 * latency),
                    )?;
                    latencies.push((latency, compute));
                }
                Ok(latencies)
            },
        )?;
        Ok(Self {
            tx: Some(tx),
            handle: Some(handle),
            busy: 0,
        })
    }

    /// Whether a job offered now would be left out.
    fn is_busy(&self) -> bool {
        self.tx
            .as_ref()
            .is_none_or(crossbeam_channel::Sender::is_full)
    }

    fn offer(&mut self, job: SaliencyJob) {
        if let Some(tx) = &self.tx
            && tx.try_send(job).is_err()
        {
            self.busy += 1;
        }
    }

    /// Waits for the last overlay; returns each overlay's latency (arrival →
    /// logged) and its saliency computation time, seconds.
    fn finish(&mut self) -> anyhow::Result<Vec<OverlayTiming>> {
        drop(self.tx.take());
        match self.handle.take().map(std::thread::JoinHandle::join) {
            Some(Ok(result)) => result,
            Some(Err(_)) => anyhow::bail!("the saliency thread panicked"),
            None => Ok(Vec::new()),
        }
    }
}

impl<'a> Session<'a> {
    /// Sends the static parts (series styles) and returns the session, on
    /// the default [`InferencePath`].
    pub fn new(
        rec: &'a rerun::RecordingStream,
        model: Option<&'a Model>,
        saliency_stride: u64,
        saliency_threads: usize,
    ) -> anyhow::Result<Self> {
        Self::with_saliency_size(
            rec,
            model,
            saliency_stride,
            saliency_threads,
            InferencePath::default(),
            None,
        )
    }

    /// [`Session::new`] running the network as `path` says, with overlays
    /// computed on the image shrunk to `saliency_size`² (`None`, or the
    /// model's size: at full size), explaining the prediction made at full
    /// size.
    ///
    /// # Errors
    /// A size the network cannot take, or the viewer or libtorch fails.
    pub fn with_saliency_size(
        rec: &'a rerun::RecordingStream,
        model: Option<&'a Model>,
        saliency_stride: u64,
        saliency_threads: usize,
        path: InferencePath,
        saliency_size: Option<u32>,
    ) -> anyhow::Result<Self> {
        let shrunk_to = match (model, saliency_size) {
            (Some(m), Some(side)) => {
                selfsense_model::inference::check_trace_side(side, m.info.image_size)
                    .map_err(|e| anyhow::anyhow!("--saliency-size: {e}"))?;
                (side < m.info.image_size).then_some(side)
            }
            _ => None,
        };
        let series = |path: &str, name: &str, colour: [u8; 3]| {
            rec.log_static(
                path,
                &rerun::SeriesLines::new()
                    .with_names([name])
                    .with_colors([colour]),
            )
        };
        series("lanes/p_self", "p(self)", [31, 119, 180])?;
        series("lanes/predicted", "predicted self", [255, 127, 14])?;
        series("lanes/truth", "ground truth self", [44, 160, 44])?;
        series("lanes/label", "label self", [148, 103, 189])?;
        series("lanes/agreement", "agreement", [127, 127, 127])?;
        series("metrics/latency_ms", "latency (ms)", [214, 39, 40])?;
        series("metrics/accuracy", "running accuracy", [44, 160, 44])?;
        series("metrics/skipped", "skipped frames", [127, 127, 127])?;
        for name in BAXTER_JOINT_NAMES {
            for kind in ["position", "velocity", "effort"] {
                rec.log_static(
                    format!("joints/{kind}/{name}"),
                    &rerun::SeriesLines::new().with_names([name]),
                )?;
            }
        }
        let folded = match (model, path) {
            (Some(m), InferencePath::Folded) => Some(InferenceNet::new(m)?),
            _ => None,
        };
        Ok(Self {
            rec,
            model,
            folded,
            saliency_stride,
            shrunk_to,
            confusion: Confusion::default(),
            last_state: None,
            disagreements: Vec::new(),
            first_stamp: None,
            latencies: Vec::new(),
            count: 0,
            saliency_worker: match model {
                Some(m) if saliency_stride > 0 => Some(SaliencyWorker::start(
                    m,
                    rec.clone(),
                    saliency_threads,
                    path,
                    shrunk_to,
                )?),
                _ => None,
            },
            saliency_compute: Vec::new(),
            given: HashMap::new(),
            predictions: Vec::new(),
            preparer: model.map(selfsense_model::predict::preparer),
            without_camera: 0,
            bad_frames: 0,
            non_finite: 0,
        })
    }

    /// The side overlays are computed at, when smaller than the model's.
    #[must_use]
    pub fn shrunk_saliency(&self) -> Option<u32> {
        self.shrunk_to
    }

    /// Draws the network's arm masks with `setup`'s robot and camera mount
    /// (`--robot`, `--camera`) instead of the built-in ones.
    pub fn use_setup(&mut self, setup: Arc<selfsense_body::Setup>) {
        self.preparer = self.preparer.take().map(|p| p.with_setup(setup));
    }

    /// Runs the network on `s` (when there is one) and logs everything. A
    /// frame whose image or joint state cannot be used is left out and
    /// counted (`bad_frames`), so one bad frame never ends the run.
    pub fn log(&mut self, s: &LiveSample, skipped: u64) -> anyhow::Result<()> {
        // The frame decoded once (any encoding, or JPEG/PNG), for the view and the network.
        let checked = match (s.image.rows(), Proprio::from_joint_state(&s.joints)) {
            (Err(e), _) => Err(format!("its image cannot be used ({e})")),
            (_, Err(missing)) => Err(format!(
                "its joint state cannot be used (the joint states lack {:?}: Baxter's 17 joints are needed, in any order)",
                missing.0
            )),
            (Ok(rows), Ok(proprio)) => Ok((rows, proprio)),
        };
        let (rows, proprio) = match checked {
            Ok(checked) => checked,
            Err(problem) => {
                self.bad_frames += 1;
                if self.bad_frames <= NAMED_BAD_FRAMES {
                    eprintln!(
                        "frame {} (stamp {} ns): {problem}; left out",
                        s.index, s.stamp_nanos
                    );
                }
                return Ok(());
            }
        };
        let rec = self.rec;
        rec.set_time_sequence("sample", s.index as i64);
        rec.set_timestamp_nanos_since_epoch("capture", s.stamp_nanos as i64);
        let first = *self.first_stamp.get_or_insert(s.stamp_nanos);
        let t_secs = s.stamp_nanos.saturating_sub(first) as f64 * 1e-9;
        // The frame, at most `VIEW_WIDTH` wide: the viewer's copy, not the recording.
        let (w, h) = view_size(rows.width(), rows.height());
        let jpeg = view_jpeg(&rows, w, h)?;
        rec.log(
            "camera/image",
            &rerun::EncodedImage::new(jpeg).with_media_type(rerun::MediaType::JPEG),
        )?;
        for joint in proprio.joints() {
            let name = joint.name;
            rec.log(
                format!("joints/velocity/{name}"),
                &rerun::Scalars::single(f64::from(joint.velocity)),
            )?;
            rec.log(
                format!("joints/effort/{name}"),
                &rerun::Scalars::single(f64::from(joint.effort)),
            )?;
            rec.log(
                format!("joints/position/{name}"),
                &rerun::Scalars::single(f64::from(joint.position)),
            )?;
        }
        let reference = s.truth.or(s.label.map(|t| t == Tag::SelfInView));
        if let Some(truth) = s.truth {
            rec.log(
                "lanes/truth",
                &rerun::Scalars::single(f64::from(u8::from(truth))),
            )?;
        }
        if let Some(label) = s.label {
            rec.log(
                "lanes/label",
                &rerun::Scalars::single(f64::from(u8::from(label == Tag::SelfInView))),
            )?;
        }
        let mut differs = Vec::new();
        if let (Some(truth), Some(label)) = (s.truth, s.label)
            && truth != (label == Tag::SelfInView)
        {
            differs.push(format!(
                "label {} vs truth {}",
                label.as_str(),
                name_of(truth)
            ));
        }
        let p_self = match (self.model, &mut self.preparer) {
            // A model that takes the arms' mask cannot predict a frame whose
            // camera model has not arrived yet (a ROS 2 camera_info a moment
            // behind the first image): shown, not predicted.
            (Some(_), Some(preparer)) if preparer.takes_masks() && s.camera.is_none() => {
                if self.without_camera == 0 {
                    eprintln!(
                        "frame {}: no camera info yet (the image's camera_info topic); frames are shown without a prediction until one arrives",
                        s.index
                    );
                }
                self.without_camera += 1;
                None
            }
            (Some(model), Some(preparer)) => {
                let input = preparer.prepare(s.index, &rows, &s.joints, s.camera.as_ref())?;
                // A frame due for an overlay, with the saliency thread free for it.
                let overlay = self
                    .saliency_worker
                    .as_ref()
                    .is_some_and(|w| s.index.is_multiple_of(self.saliency_stride) && !w.is_busy());
                let (p_self, work) = match &self.folded {
                    Some(net) if overlay && self.shrunk_to.is_none() => {
                        let traced = net.p_self_traced((&input).into())?;
                        (traced.p_self, Some(Work::Backward(traced)))
                    }
                    Some(net) => (net.p_self((&input).into())?, None),
                    None => (
                        selfsense_model::predict::p_self(model, (&input).into()),
                        None,
                    ),
                };
                if !p_self.is_finite() {
                    self.non_finite += 1;
                    if self.non_finite == 1 {
                        eprintln!(
                            "frame {}: the network's output is not a number (its weights or proprioception statistics are broken: retrain or re-export the checkpoint); such frames get no prediction",
                            s.index
                        );
                    }
                    return Ok(());
                }
                if let Some(worker) = &mut self.saliency_worker
                    && s.index.is_multiple_of(self.saliency_stride)
                {
                    let work = match work {
                        Some(work) => Some(work),
                        None if self.shrunk_to.is_some() => overlay.then(|| Work::Shrunk {
                            input: Box::new(input),
                            p_self,
                        }),
                        // The folded path traces only a frame the saliency
                        // thread was free for: this one is left out.
                        None if self.folded.is_some() => None,
                        None => Some(Work::Whole {
                            input: Box::new(input),
                            p_self,
                        }),
                    };
                    match work {
                        Some(work) => worker.offer(SaliencyJob {
                            index: s.index,
                            stamp_nanos: s.stamp_nanos,
                            arrival: s.arrival,
                            work,
                            view: (w, h),
                        }),
                        None => worker.busy += 1,
                    }
                }
                Some(p_self)
            }
            _ => self.given.get(&s.stamp_nanos).copied(),
        };
        if let Some(p_self) = p_self {
            self.predictions.push(Label {
                stamp_nanos: s.stamp_nanos,
                tag: if p_self >= 0.5 {
                    Tag::SelfInView
                } else {
                    Tag::Environment
                },
                confidence: p_self.max(1.0 - p_self),
                provenance: Provenance::Model,
                image_self: None,
                proprio_self: None,
                coverage: None,
            });
            let predicted = p_self >= 0.5;
            rec.log("lanes/p_self", &rerun::Scalars::single(f64::from(p_self)))?;
            rec.log(
                "lanes/predicted",
                &rerun::Scalars::single(f64::from(u8::from(predicted))),
            )?;
            if self.last_state != Some(predicted) {
                rec.log(
                    "state",
                    &rerun::TextLog::new(format!("{} (p(self) = {p_self:.2})", name_of(predicted))),
                )?;
                self.last_state = Some(predicted);
            }
            if let Some(reference) = reference {
                self.confusion.add(reference, predicted);
                rec.log(
                    "lanes/agreement",
                    &rerun::Scalars::single(f64::from(u8::from(reference == predicted))),
                )?;
                if reference != predicted {
                    differs.push(format!(
                        "predicted {} ({p_self:.2}) vs {}",
                        name_of(predicted),
                        name_of(reference)
                    ));
                }
                rec.log(
                    "metrics/accuracy",
                    &rerun::Scalars::single(self.confusion.accuracy()),
                )?;
                rec.log(
                    "confusion",
                    &rerun::TextDocument::from_markdown(self.confusion_markdown()),
                )?;
            }
        }
        if !differs.is_empty() {
            self.disagreements.push((t_secs, differs.join("; ")));
        }
        rec.log("metrics/skipped", &rerun::Scalars::single(skipped as f64))?;
        let latency = s.arrival.elapsed().as_secs_f64();
        rec.log(
            "metrics/latency_ms",
            &rerun::Scalars::single(1000.0 * latency),
        )?;
        self.latencies.push(latency);
        self.count += 1;
        Ok(())
    }

    /// Shows these predictions (a file from `infer --predictions`) instead
    /// of running a model.
    pub fn with_predictions(mut self, predictions: &[Label]) -> Self {
        self.given = predictions
            .iter()
            .map(|l| {
                let p_self = if l.tag == Tag::SelfInView {
                    l.confidence
                } else {
                    1.0 - l.confidence
                };
                (l.stamp_nanos, p_self)
            })
            .collect();
        self
    }

    /// The running confusion matrix as Markdown.
    #[must_use]
    pub fn confusion_markdown(&self) -> String {
        format!(
            "**accuracy {:.1} %** ({} samples)\n\n{}",
            100.0 * self.confusion.accuracy(),
            self.confusion.total(),
            confusion_markdown(&self.confusion)
        )
    }

    /// Waits for the saliency thread; returns each overlay's latency
    /// (arrival → logged) and how many were left out because it was busy.
    pub fn finish_overlays(&mut self) -> anyhow::Result<(Vec<f64>, u64)> {
        match &mut self.saliency_worker {
            Some(worker) => {
                let done = worker.finish()?;
                self.saliency_compute = done.iter().map(|(_, c)| *c).collect();
                Ok((done.iter().map(|(l, _)| *l).collect(), worker.busy))
            }
            None => Ok((Vec::new(), 0)),
        }
    }

    /// Logs the list of disagreements (static, so it shows at any time).
    pub fn log_disagreements(&self) -> anyhow::Result<()> {
        let mut md = format!(
            "**{} disagreement(s)**\n\n| time (s) | what |\n|---|---|\n",
            self.disagreements.len()
        );
        for (t, what) in &self.disagreements {
            let _ = writeln!(md, "| {t:.2} | {what} |");
        }
        self.rec
            .log_static("disagreements", &rerun::TextDocument::from_markdown(md))?;
        Ok(())
    }
}

/// Widest frame sent to the viewer (larger frames are scaled down for it).
pub const VIEW_WIDTH: u32 = 640;

/// JPEG quality of the viewer's copy of each frame.
const VIEW_QUALITY: u8 = 80;

/// The viewer's copy of a frame: `rows` scaled to `w × h` and JPEG-encoded.
fn view_jpeg(
    rows: &selfsense_recorder::ros2msg::sensor_msgs::PixelRows<'_>,
    w: u32,
    h: u32,
) -> anyhow::Result<Vec<u8>> {
    let rgb = area_resize_rgb_to(rows, w, h)?;
    let mut jpeg = Vec::new();
    jpeg_encoder::Encoder::new(&mut jpeg, VIEW_QUALITY).encode(
        &rgb,
        u16::try_from(w)?,
        u16::try_from(h)?,
        jpeg_encoder::ColorType::Rgb,
    )?;
    Ok(jpeg)
}

/// The size a `width × height` frame is shown at.
fn view_size(width: u32, height: u32) -> (u32, u32) {
    if width <= VIEW_WIDTH {
        (width, height)
    } else {
        (
            VIEW_WIDTH,
            (u64::from(height) * u64::from(VIEW_WIDTH) / u64::from(width)).max(1) as u32,
        )
    }
}

fn name_of(is_self: bool) -> &'static str {
    if is_self { "self" } else { "environment" }
}

/// The nearest-rank percentile `q` (0–1) of `v`
/// ([`selfsense_body::stats::percentile`]), NaN when `v` is empty: the
/// figures the commands print.
#[must_use]
pub fn percentile(v: &[f64], q: f64) -> f64 {
    selfsense_body::stats::percentile(v, q).unwrap_or(f64::NAN)
}

/// Waits for Ctrl-C while the web viewer serves.
pub fn serve_until_stopped(url: &str, stop: &AtomicBool) {
    eprintln!("the stream is complete; still serving {url} — Ctrl-C to stop");
    while !stop.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Takes the first `frames` samples of `source`, re-estimates `model`'s
/// batch-norm statistics from their images and returns them, to be
/// predicted like the rest.
pub fn adapt_to_stream(
    model: &mut Model,
    source: &live::Source,
    frames: usize,
    setup: Option<Arc<selfsense_body::Setup>>,
) -> anyhow::Result<Vec<LiveSample>> {
    let size = model.info.image_size;
    let mut preparer = selfsense_model::predict::preparer(model);
    if let Some(setup) = setup {
        preparer = preparer.with_setup(setup);
    }
    let mut first = Vec::with_capacity(frames);
    let mut inputs = Vec::with_capacity(frames);
    while first.len() < frames {
        let Ok(sample) = source.samples.recv() else {
            break;
        };
        // Without its camera model a frame has no mask: not adapted to.
        if !(preparer.takes_masks() && sample.camera.is_none()) {
            inputs.push(preparer.prepare(
                sample.index,
                &sample.image.rows()?,
                &sample.joints,
                sample.camera.as_ref(),
            )?);
        }
        first.push(sample);
    }
    anyhow::ensure!(
        inputs.len() >= 2,
        "the stream ended after {} frames ({} with a camera model where the model needs one), too few to adapt to (--adapt-bn {frames}); record longer or lower --adapt-bn",
        first.len(),
        inputs.len()
    );
    // Whole batches, so each weighs alike.
    let batch = inputs.len().min(selfsense_model::experiment::ADAPT_BATCH);
    let count = inputs.len() / batch * batch;
    let _ = selfsense_model::eval::adapt_batch_norm_to_images(
        model,
        size,
        count,
        batch,
        |k, out, mask| {
            out.copy_from_slice(&inputs[k].pixels);
            if let (Some(mask), Some(drawn)) = (mask, &inputs[k].mask) {
                mask.copy_from_slice(drawn);
            }
            Ok(())
        },
    )?;
    eprintln!(
        "batch-norm statistics adapted to the first {count} frames of the stream (labels unread)"
    );
    Ok(first)
}

#[cfg(test)]
mod tests {
    use super::*;
    use selfsense_recorder::ros2msg::Image;
    use selfsense_recorder::ros2msg::sensor_msgs::PixelRows;

    #[test]
    fn the_view_is_a_jpeg_of_the_scaled_frame() {
        // A 720p bgra8 frame of gradients and an edge.
        let (width, height) = (1280u32, 720u32);
        let mut data = Vec::with_capacity((width * height * 4) as usize);
        for y in 0..height {
            for x in 0..width {
                let edge = if x > 700 { 200 } else { 20 };
                data.extend_from_slice(&[(x / 5) as u8, (y / 3) as u8, edge, 255]);
            }
        }
        let frame = Image {
            width,
            height,
            encoding: "bgra8".to_owned(),
            step: width * 4,
            data,
            ..Image::default()
        };
        let rows = PixelRows::of_image(&frame).unwrap();
        let (w, h) = view_size(width, height);
        assert_eq!((w, h), (VIEW_WIDTH, 360));
        let jpeg = view_jpeg(&rows, w, h).unwrap();
        let decoded = image::load_from_memory(&jpeg).unwrap().to_rgb8();
        assert_eq!(decoded.dimensions(), (w, h));
        let scaled = area_resize_rgb_to(&rows, w, h).unwrap();
        let mean_error = decoded
            .as_raw()
            .iter()
            .zip(&scaled)
            .map(|(a, b)| f64::from(a.abs_diff(*b)))
            .sum::<f64>()
            / scaled.len() as f64;
        assert!(mean_error < 3.0, "mean error {mean_error}");
    }
}
