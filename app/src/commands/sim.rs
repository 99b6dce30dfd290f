//! `selfsense sim`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context as _;
use selfsense_recorder::session::SessionClass;
use selfsense_recorder::sim::{SceneKind, SimConfig, SimFrame, SimSource};

use super::args::{ClockArg, DdsArgs, SetupArgs, SimArgs, parse_seconds};

/// `selfsense sim --scene front_towel --class self --fps 30 --duration 60`:
/// publish the simulated Baxter + ZED over ROS 2 (loopback) on the standard
/// topics; `--snapshot DIR` writes PNG frames of every scene instead.
///
/// `--scene-file FILE` renders a scene of your own (the format of
/// `assets/scenes/*.toml`); `--robot FILE` and `--camera FILE` simulate
/// another robot description or camera mount. `--rig realistic` (or a rig
/// file) simulates an imperfect rig: the camera off its nominal mount,
/// clocks off, blur, shadows; `--write-true-camera FILE` writes its true
/// camera for the labeller.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    sim: SimArgs,
    #[command(flatten)]
    setup: SetupArgs,
    /// Render and publish only the left eye.
    #[arg(long)]
    mono: bool,
    /// Seconds to run.
    #[arg(long, default_value = "60", value_parser = parse_seconds)]
    duration: Duration,
    /// Wait up to SECONDS for a subscriber on the images and the joint
    /// states before the clock starts, so a recorder started first gets
    /// every message (a real camera driver publishes at once, and a reader
    /// discovered later misses what went before).
    #[arg(long, value_name = "SECONDS", value_parser = parse_seconds)]
    wait_for_subscribers: Option<Duration>,
    /// Where the stamps start: `wall`, now, or `sim`, a fixed instant, so
    /// that two runs of the same seeds publish identical messages.
    #[arg(long, value_enum, default_value_t = ClockArg::Wall)]
    clock: ClockArg,
    #[command(flatten)]
    dds: DdsArgs,
    /// Write PNG snapshots of all four built-in scenes, or of the
    /// --scene-file's scene (self and environment), to DIR and exit,
    /// publishing nothing.
    #[arg(
        long,
        value_name = "DIR",
        conflicts_with_all = [
            "scene", "class", "duration", "wait_for_subscribers", "clock",
            "domain_id", "discovery_range", "best_effort", "qos_depth",
        ]
    )]
    snapshot: Option<PathBuf>,
    /// Write the camera the simulator renders through — the camera file
    /// (--camera, else the built-in ZED) on the rig's true mount (--rig) —
    /// to FILE as a camera file (the format of assets/camera/zed.toml) and
    /// exit, publishing nothing: `selfsense label --auto --camera FILE`
    /// then labels with the true mount.
    #[arg(
        long,
        value_name = "FILE",
        conflicts_with_all = [
            "snapshot", "scene", "scene_file", "class", "duration", "wait_for_subscribers", "clock",
            "domain_id", "discovery_range", "best_effort", "qos_depth", "mono",
        ]
    )]
    write_true_camera: Option<PathBuf>,
}

/// How long the publisher stays up after its last message, for reliable
/// subscribers to receive the repairs of what they missed: `RustDDS` sends a
/// heartbeat every 100 ms while something is unacknowledged, and a 720p
/// frame is repaired 64 KB at a time.
const DRAIN: Duration = Duration::from_secs(1);

/// Runs `selfsense sim`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    if let Some(dir) = &args.snapshot {
        snapshot(args, dir)?;
        return Ok(ExitCode::SUCCESS);
    }
    if let Some(path) = &args.write_true_camera {
        write_true_camera(args, path)?;
        return Ok(ExitCode::SUCCESS);
    }
    publish(args)
}

/// The camera file of the rig's true mount.
fn write_true_camera(args: &Args, path: &Path) -> anyhow::Result<()> {
    let setup = args.setup.load()?;
    let rig = args.sim.rig()?;
    let camera = rig.true_camera(&setup.camera);
    let text = format!(
        "# The camera the simulator renders through: {} on the true mount of rig {} (sha256 {}).\n\
         # Give it to `selfsense label --auto --camera FILE` to label with the true mount.\n\n{}",
        setup.origin.camera.file,
        rig.name(),
        rig.sha256(),
        camera.to_toml()?
    );
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
    println!("true camera written to {}", path.display());
    Ok(())
}

fn publish(args: &Args) -> anyhow::Result<ExitCode> {
    use selfsense_recorder::sim::publish::{SimPublisher, run_realtime};
    let options = args.dds.options()?;
    // Files are checked before anything is published.
    let setup = args.setup.load()?;
    args.sim
        .config(1.0, !args.mono, 0, std::sync::Arc::clone(&setup))?;
    let mut publisher = SimPublisher::new(&options)?;
    if let Some(timeout) = args.wait_for_subscribers {
        let waited = publisher.wait_for_subscribers(!args.mono, timeout)?;
        eprintln!(
            "selfsense sim: subscribers matched after {:.2} s",
            waited.as_secs_f64()
        );
    }
    // The clock starts now, after any wait.
    let config = args.sim.config(
        args.duration.as_secs_f64(),
        !args.mono,
        args.clock.start_nanos(),
        setup,
    )?;
    let scene = config.scene_name().to_owned();
    let source = SimSource::new(config)?;
    let stop = super::args::stop_flag()?;
    eprintln!(
        "selfsense sim: publishing {scene} ({}) at {} fps on ROS domain {} ({:?} discovery) for {} s; Ctrl-C stops",
        SessionClass::from(args.sim.class),
        args.sim.fps,
        options.domain_id,
        options.discovery,
        args.duration.as_secs_f64()
    );
    let started = std::time::Instant::now();
    let mut last = 0.0;
    let counts = run_realtime(source, &publisher, &stop, |c| {
        let elapsed = started.elapsed().as_secs_f64();
        if elapsed - last >= 1.0 {
            last = elapsed;
            eprint!(
                "\r{elapsed:6.1} s  {} frames ({:.1} fps)  {} joint states  {} late   ",
                c.frames,
                c.frames as f64 / elapsed,
                c.joint_states,
                c.late
            );
        }
    })?;
    eprintln!();
    // A reliable writer repairs what a subscriber missed only while it is
    // alive: dropped at once, the last frames' missing fragments would never
    // be sent (the subscriber sees no gap, since nothing follows them). RustDDS
    // can wait for acknowledgments, but ros2-client does not expose it; the
    // node stays up for a moment instead.
    std::thread::sleep(DRAIN);
    println!(
        "published {} frames, {} joint states, {} gripper states ({} late)",
        counts.frames, counts.joint_states, counts.gripper_states, counts.late
    );
    Ok(ExitCode::SUCCESS)
}

/// Two frames at rest at a goal per scene and class, and the right eye of
/// the first: the four built-in scenes, or the scene file's.
fn snapshot(args: &Args, dir: &Path) -> anyhow::Result<()> {
    let setup = args.setup.load()?;
    let base = args
        .sim
        .config(20.0, !args.mono, SimConfig::default().start_nanos, setup)?;
    let scenes: Vec<SimConfig> = if base.scene_file.is_some() {
        vec![base]
    } else {
        SceneKind::ALL
            .into_iter()
            .map(|scene| SimConfig {
                scene,
                ..base.clone()
            })
            .collect()
    };
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    for scene_config in scenes {
        let scene = file_stem(scene_config.scene_name());
        for class in [SessionClass::SelfInView, SessionClass::Environment] {
            let mut source = SimSource::new(SimConfig {
                class,
                ..scene_config.clone()
            })?;
            let goals: Vec<f64> = source
                .segments()
                .iter()
                .take(2)
                .map(|s| s.start_secs + s.move_secs + s.pause_secs / 2.0)
                .collect();
            for (n, t) in goals.into_iter().enumerate() {
                let frame = source.frame_at(t);
                let stem = format!("{scene}_{class}_{n}");
                write_png(&dir.join(format!("{stem}_left.png")), &frame, false)?;
                if n == 0 && frame.right.is_some() {
                    write_png(&dir.join(format!("{stem}_right.png")), &frame, true)?;
                }
                eprintln!(
                    "{stem}: robot visible {:.2} % ({})",
                    frame.ground_truth.visible_fraction.iter().sum::<f64>() * 100.0,
                    if frame.ground_truth.is_self {
                        "self"
                    } else {
                        "environment"
                    }
                );
            }
        }
    }
    println!("snapshots written to {}", dir.display());
    Ok(())
}

/// A scene name as part of a file name: characters other than letters,
/// digits, `-` and `_` become `_`.
fn file_stem(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

fn write_png(path: &Path, frame: &SimFrame, right: bool) -> anyhow::Result<()> {
    let image = if right {
        frame.right.as_ref().unwrap_or(&frame.left)
    } else {
        &frame.left
    };
    let rgb = image.to_rgb8()?;
    let png =
        image::RgbImage::from_raw(image.width, image.height, rgb).context("image buffer size")?;
    png.save(path)
        .with_context(|| format!("writing {}", path.display()))
}
