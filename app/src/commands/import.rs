//! `selfsense import`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use selfsense_import::session::{ImportConfig, ImportReport, import};
use selfsense_import::{calibration, presets};
use selfsense_recorder::ros2msg::CameraInfo;
use selfsense_recorder::session::{SessionClass, SessionDescription, WriterOptions};

use super::args::{CompressionArg, Modes, OnlyWith, SetupArgs, parse_bytes, parse_key_value};

/// `selfsense import run1.bag --scene lab --class self -o run1.mcap`: make a
/// session from a recording selfsense did not write — a ROS 1 bag (format
/// 2.0; uncompressed, bz2 or lz4 chunks), a rosbag2 bag directory
/// (`metadata.yaml` with `.mcap` or sqlite3 `.db3` files) or a bare rosbag2
/// `.mcap` — exactly as `selfsense record` writes one.
///
/// The camera, calibration and joint topics come from a known set-up,
/// recognised from the topics or named with `--preset`; `--image-topic`,
/// `--camera-info-topic` and `--joint-topic` override it. Images are paired
/// with full joint states by the same approximate-time rule and tolerance as
/// `record`; every other topic (`/tf`, `/tf_static`, `/robot_description`,
/// gripper and endpoint states, …) is stored as it came, ROS 1 payloads
/// turned into CDR from their own message definitions.
///
/// `--layout reference` reads the paper authors' own data layout instead
/// (`images_right_<scene><class>/`, `images_left_…`, `pro_…` folders of
/// JPEG images and YAML joint states, `me` and `env` classes): `selfsense
/// import 20190925/ --layout reference -o sessions/` writes one labelled
/// session per scene and class into the output directory, the labels
/// (provenance `imported`) from the folders.
///
/// The recording is only read. The session is written under a temporary
/// name beside the output and renamed when complete, so a failed import
/// leaves nothing behind.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The recording: a ROS 1 `.bag`, a rosbag2 bag directory, or a rosbag2
    /// `.mcap` (with `--layout reference`: the authors' dataset folder).
    input: PathBuf,
    /// The session file to write [default: the input's name with
    /// `.session.mcap`, in the current directory]; with `--layout
    /// reference`, the directory the sessions go into.
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// What the input is.
    #[arg(long, value_enum, default_value = "bag")]
    layout: Layout,
    /// Scene of the recording (free text; the paper's are `front_computers`,
    /// `front_glass`, `front_towel` and `in_lab`).
    #[arg(long, required_if_eq("layout", "bag"))]
    scene: Option<String>,
    /// What the session shows; `from-labels` (stored as `mixed`) when each
    /// sample's class will come from its labels.
    #[arg(long, value_enum, required_if_eq("layout", "bag"))]
    class: Option<ImportClass>,
    /// One of the authors' CSV index files choosing the samples (`--layout
    /// reference`) [default: every sample in the folders].
    #[arg(long, value_name = "CSV")]
    index: Option<PathBuf>,
    /// The eye paired with joint states (`--layout reference`; the other
    /// eye is stored too, unpaired).
    #[arg(long, value_enum, default_value = "right")]
    eye: EyeArg,
    /// Store the images decoded to `rgb8` instead of their JPEG bytes as
    /// they are (`--layout reference`).
    #[arg(long)]
    decode_images: bool,
    /// Free-text note stored in the session.
    #[arg(long, default_value = "")]
    note: String,
    /// Extra KEY=VALUE stored in the session (repeatable).
    #[arg(long, value_parser = parse_key_value)]
    meta: Vec<(String, String)>,
    /// The camera and robot set-up [default: recognised from the topics].
    #[arg(long, value_parser = clap::builder::PossibleValuesParser::new(presets::PRESETS.iter().map(|p| clap::builder::PossibleValue::new(p.name).help(p.summary))))]
    preset: Option<String>,
    /// The camera's topic (`sensor_msgs/Image` or `sensor_msgs/CompressedImage`).
    #[arg(long)]
    image_topic: Option<String>,
    /// The camera's calibration topic (`sensor_msgs/CameraInfo`).
    #[arg(long)]
    camera_info_topic: Option<String>,
    /// The joint-state topic.
    #[arg(long)]
    joint_topic: Option<String>,
    /// The camera's calibration, when the recording has none: a ROS camera
    /// calibration file (the YAML `camera_calibration` writes).
    #[arg(long, value_name = "FILE", conflicts_with = "intrinsics")]
    camera_info: Option<PathBuf>,
    /// The camera's calibration, when the recording has none: pinhole
    /// intrinsics in pixels, no distortion (the size comes from the images).
    #[arg(long, value_name = "FX,FY,CX,CY", value_parser = parse_intrinsics)]
    intrinsics: Option<CameraInfo>,
    #[command(flatten)]
    setup: SetupArgs,
    /// Largest stamp difference between an image and its joint state, ms.
    #[arg(long, default_value_t = 20.0)]
    max_interval_ms: f64,
    /// Leave out camera and joint messages that do not decode, counted,
    /// instead of stopping at the first one.
    #[arg(long)]
    skip_malformed: bool,
    /// Chunk compression of the session (lz4 and zstd chunks are
    /// compressed on the machine's cores, at most 8, beside the writer).
    #[arg(long, value_enum, default_value = "none")]
    compression: CompressionArg,
    /// Refuse to start, or stop, when the disk has less free space than this.
    #[arg(long, value_parser = parse_bytes, default_value = "256MB")]
    min_free_space: u64,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

/// `--layout`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Layout {
    /// A ROS 1 bag, a rosbag2 bag directory or a rosbag2 MCAP file.
    Bag,
    /// The paper authors' dataset folder (cvas-ug/towards-sa).
    Reference,
}

/// `--eye`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum EyeArg {
    /// The right eye: what the authors' network reads.
    Right,
    /// The left eye.
    Left,
}

impl Modes for Args {
    const MODES: &'static [OnlyWith] = &[
        OnlyWith {
            flags: &["index", "eye", "decode_images"],
            mode: "layout",
            values: &["reference"],
        },
        OnlyWith {
            flags: &[
                "scene",
                "class",
                "note",
                "meta",
                "preset",
                "image_topic",
                "camera_info_topic",
                "joint_topic",
                "camera_info",
                "intrinsics",
                "SetupArgs",
                "max_interval_ms",
                "skip_malformed",
                "compression",
                "min_free_space",
            ],
            mode: "layout",
            values: &["bag"],
        },
    ];
}

/// `--class`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum ImportClass {
    /// The arms move inside the camera's view.
    #[value(name = "self")]
    SelfInView,
    /// The arms move outside the camera's view.
    Environment,
    /// Both.
    Mixed,
    /// Decided per sample by its labels (stored as `mixed`).
    FromLabels,
}

impl From<ImportClass> for SessionClass {
    fn from(c: ImportClass) -> Self {
        match c {
            ImportClass::SelfInView => Self::SelfInView,
            ImportClass::Environment => Self::Environment,
            ImportClass::Mixed | ImportClass::FromLabels => Self::Mixed,
        }
    }
}

/// Runs `selfsense import`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    if args.layout == Layout::Reference {
        return run_reference(args);
    }
    let (Some(scene), Some(class)) = (&args.scene, args.class) else {
        anyhow::bail!("--scene and --class describe the recording: give both");
    };
    anyhow::ensure!(
        args.max_interval_ms.is_finite() && args.max_interval_ms > 0.0,
        "--max-interval-ms must be positive"
    );
    anyhow::ensure!(!scene.trim().is_empty(), "--scene must not be empty");
    let output = args
        .output
        .clone()
        .unwrap_or_else(|| default_output(&args.input));
    let setup = args.setup.load()?;
    let mut bag = selfsense_import::open(&args.input)?;
    let mut description = SessionDescription::new(scene.trim(), class.into());
    setup.robot.name().clone_into(&mut description.robot);
    description.camera_model.clone_from(&setup.camera.name);
    description.meta.extend(SetupArgs::meta(&setup.origin));
    description.note.clone_from(&args.note);
    description.meta.extend(args.meta.iter().cloned());
    if class == ImportClass::FromLabels {
        description
            .meta
            .insert("class".to_owned(), "from-labels".to_owned());
    }
    let mut config = ImportConfig::new(output, description);
    // A full joint state names every revolute joint (Baxter's grippers are
    // prismatic and come in their own short messages).
    config.robot_joints = setup
        .robot
        .joints()
        .iter()
        .filter(|j| j.kind == selfsense_body::robot::JointKind::Revolute)
        .map(|j| j.name.clone())
        .collect();
    config.preset.clone_from(&args.preset);
    config.image_topic.clone_from(&args.image_topic);
    config.camera_info_topic.clone_from(&args.camera_info_topic);
    config.joint_topic.clone_from(&args.joint_topic);
    config.camera_info = match (&args.camera_info, &args.intrinsics) {
        (Some(file), _) => Some(calibration::read_calibration_file(file)?),
        (None, intrinsics) => intrinsics.clone(),
    };
    config.max_interval_nanos = (args.max_interval_ms * 1e6) as u64;
    config.skip_malformed = args.skip_malformed;
    config.min_free_bytes = args.min_free_space;
    config.writer = WriterOptions {
        compression: args.compression.into(),
        compression_threads: super::args::default_compression_threads(),
        ..config.writer
    };
    let bar = if args.quiet {
        indicatif::ProgressBar::hidden()
    } else {
        let bar = indicatif::ProgressBar::new(bag.total_bytes());
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "importing {bar:30} {bytes}/{total_bytes} {bytes_per_sec} eta {eta}",
            )
            .expect("valid template"),
        );
        bar
    };
    let report = import(bag.as_mut(), &config, &mut |bytes| bar.set_position(bytes));
    bar.finish_and_clear();
    let report = report?;
    print_summary(&args.input, &report);
    if args.setup.camera.is_none()
        && report
            .selection
            .preset
            .is_some_and(|p| !p.starts_with("zed"))
    {
        eprintln!(
            "warning: the camera here is {} but the built-in camera model is the ZED on Baxter's head: \
             give this camera's model and mount with --camera FILE to `selfsense label --auto` (or here), \
             or its automatic labels will be wrong",
            report.selection.preset.unwrap_or("another camera")
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn run_reference(args: &Args) -> anyhow::Result<ExitCode> {
    use selfsense_import::reference::{self, Eye, ImageForm, ReferenceOptions};
    let output = args.output.clone().unwrap_or_else(|| PathBuf::from("."));
    let mut options = ReferenceOptions::new(output);
    options.index.clone_from(&args.index);
    options.eye = match args.eye {
        EyeArg::Right => Eye::Right,
        EyeArg::Left => Eye::Left,
    };
    if args.decode_images {
        options.images = ImageForm::Raw;
    }
    let bar = if args.quiet {
        indicatif::ProgressBar::hidden()
    } else {
        let bar = indicatif::ProgressBar::new(0);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "importing {bar:30} {pos}/{len} samples eta {eta}",
            )
            .expect("valid template"),
        );
        bar
    };
    let report = reference::import_reference_layout_with(&args.input, &options, &mut |p| {
        bar.set_length(p.samples_total);
        bar.set_position(p.samples_done);
    });
    bar.finish_and_clear();
    let report = report?;
    println!(
        "imported {} ({} samples, the authors' layout) as {} labelled sessions:",
        args.input.display(),
        report.samples(),
        report.sessions.len()
    );
    for s in &report.sessions {
        println!(
            "  {} ({}: scene {}, class {}, {} samples; labels {})",
            s.session.display(),
            s.folder,
            s.scene,
            s.class,
            s.samples,
            s.sidecar.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn parse_intrinsics(s: &str) -> Result<CameraInfo, String> {
    let values: Vec<f64> = s
        .split(',')
        .map(|v| v.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("{s:?} is not four numbers FX,FY,CX,CY"))?;
    let [fx, fy, cx, cy] = values[..] else {
        return Err(format!("{s:?} is not four numbers FX,FY,CX,CY"));
    };
    calibration::pinhole(fx, fy, cx, cy)
}

fn default_output(input: &Path) -> PathBuf {
    let stem = input
        .file_stem()
        .map_or_else(|| "import".into(), |s| s.to_string_lossy().into_owned());
    PathBuf::from(format!("{stem}.session.mcap"))
}

fn print_summary(input: &Path, report: &ImportReport) {
    let s = &report.status;
    let selection = &report.selection;
    println!(
        "imported {} ({}{}) into {}:",
        input.display(),
        report.format,
        selection
            .preset
            .map_or_else(String::new, |p| format!(", set-up {p}")),
        report.output.display()
    );
    println!(
        "  camera {}{}, calibration {}, joints {}",
        selection.image_topic,
        if selection.compressed {
            " (compressed)"
        } else {
            ""
        },
        if report.camera_info_supplied {
            "from the command line".to_owned()
        } else {
            selection
                .camera_info_topic
                .clone()
                .unwrap_or_else(|| "none".to_owned())
        },
        selection.joint_topic
    );
    for (topic, t) in &s.topics {
        println!(
            "  {topic}: {} read, {} written{}",
            t.received,
            t.written,
            if t.malformed > 0 {
                format!(", {} malformed (left out)", t.malformed)
            } else {
                String::new()
            }
        );
    }
    println!("{}", super::record::samples_line(s));
    if !report.carried.is_empty() {
        println!("  stored as they came: {}", report.carried.join(", "));
    }
}
