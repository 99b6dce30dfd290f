//! Command-line choices shared by several subcommands: `clap::ValueEnum`s
//! that map onto the library types, and the flag sets that several commands
//! flatten, each with one set of defaults and one validation — [`SimArgs`]
//! (the simulator), [`SetupArgs`] (the robot and camera files),
//! [`ViewerArgs`] (where a Rerun stream goes), [`DdsArgs`] (ROS 2). Flags that only one mode of a command takes (the simulator's
//! under `--source sim`, the web viewer's under `--viewer web`) are declared
//! with [`Modes`] and checked by [`Checked`] while the command line is
//! parsed, so giving one in another mode is a usage error naming both.

use std::net::IpAddr;
use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Context as _;
use clap::parser::ValueSource;
use selfsense_body::meshes::RobotLook;
use selfsense_body::{Setup, SetupOrigin};
use selfsense_recorder::session::SessionClass;
use selfsense_recorder::sim::rig::Rig;
use selfsense_recorder::sim::scene::{SceneDescription, check_scene_name};
use selfsense_recorder::sim::{SceneKind, SimConfig};

use crate::viewer::Target;

/// A scene name from the command line: free text, one line, not empty.
pub fn parse_scene_name(s: &str) -> Result<String, String> {
    check_scene_name(s).map(|()| s.to_owned())
}

/// What a session shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ClassArg {
    /// The arms move inside the camera's view.
    #[value(name = "self")]
    SelfInView,
    /// The arms move outside the camera's view.
    Environment,
    /// Both.
    Mixed,
}

impl From<ClassArg> for SessionClass {
    fn from(c: ClassArg) -> Self {
        match c {
            ClassArg::SelfInView => Self::SelfInView,
            ClassArg::Environment => Self::Environment,
            ClassArg::Mixed => Self::Mixed,
        }
    }
}

/// Where `dataset` and `export` take each sample's class from, as `--labels`
/// takes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LabelsArg {
    /// Each sample's own label, from the label sidecar.
    Frame,
    /// The session's recorded class.
    Session,
}

impl From<LabelsArg> for selfsense_labeler::dataset::LabelSource {
    fn from(l: LabelsArg) -> Self {
        match l {
            LabelsArg::Frame => Self::Frame,
            LabelsArg::Session => Self::Session,
        }
    }
}

/// How the simulator draws the robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LookArg {
    /// Rethink's visual meshes of Baxter (the built-in robot only).
    Meshes,
    /// The robot model's collision cylinders and boxes, the shapes the
    /// labeller projects.
    Primitives,
}

impl From<LookArg> for RobotLook {
    fn from(l: LookArg) -> Self {
        match l {
            LookArg::Meshes => Self::Meshes,
            LookArg::Primitives => Self::Primitives,
        }
    }
}

/// Where a simulated session's stamps start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ClockArg {
    /// Now, as a live robot's stamps.
    Wall,
    /// A fixed instant (2023-11-14T22:13:20Z), so that two recordings of
    /// the same seeds have the same stamps too: their messages are
    /// identical byte for byte.
    Sim,
}

impl ClockArg {
    /// The instant the simulated session starts at, in nanoseconds since
    /// the Unix epoch.
    #[must_use]
    pub fn start_nanos(self) -> u64 {
        match self {
            Self::Wall => selfsense_recorder::session::unix_nanos_now(),
            Self::Sim => selfsense_recorder::sim::SimConfig::default().start_nanos,
        }
    }
}

/// An image size `WIDTHxHEIGHT`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Resolution {
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
}

impl std::str::FromStr for Resolution {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (w, h) = s
            .split_once('x')
            .ok_or_else(|| format!("{s:?} is not WIDTHxHEIGHT, e.g. 1280x720"))?;
        let parse = |v: &str| {
            v.parse::<u32>()
                .ok()
                .filter(|n| (16..=4096).contains(n))
                .ok_or_else(|| format!("{v:?} in {s:?} is not a size between 16 and 4096"))
        };
        Ok(Self {
            width: parse(w)?,
            height: parse(h)?,
        })
    }
}

impl Resolution {
    /// The ZED's HD720 mode.
    pub const HD720: Self = Self {
        width: 1280,
        height: 720,
    };
}

impl std::fmt::Display for Resolution {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}x{}", self.width, self.height)
    }
}

/// A ZED frame rate: 15, 30 or 60.
pub fn parse_fps(s: &str) -> Result<u32, String> {
    match s.parse::<u32>() {
        Ok(fps @ (15 | 30 | 60)) => Ok(fps),
        _ => Err(format!("{s:?} is not a ZED frame rate: use 15, 30 or 60")),
    }
}

/// The simulated Baxter + ZED, as every command that runs the simulator
/// takes it (`sim`, `record --source sim`, `infer --source sim`): the same
/// flags, defaults and checks everywhere.
#[derive(Debug, Clone, clap::Args)]
pub struct SimArgs {
    /// Scene: the name a recording's description gives it (free text). The
    /// simulator renders the paper's four by name (`front_computers`,
    /// `front_glass`, `front_towel`, `in_lab`); any other scene from its
    /// file, with --scene-file.
    #[arg(long, default_value = "front_computers", value_parser = parse_scene_name)]
    pub scene: String,
    /// A scene file for the simulator to render (the format of
    /// assets/scenes/*.toml); the scene's name is the file's `name`.
    #[arg(long, value_name = "FILE", conflicts_with = "scene")]
    pub scene_file: Option<PathBuf>,
    /// What the session shows: the arms in view (self), out of view
    /// (environment), or both (mixed).
    #[arg(long, value_enum, default_value_t = ClassArg::Mixed)]
    pub class: ClassArg,
    /// Seed of the simulator's motion and noise: the same seeds give the
    /// same frames and joint streams.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Seed of the simulated scene's layout: furniture, clutter and light
    /// (the same for every session of a scene unless changed).
    #[arg(long, default_value_t = 0)]
    pub layout_seed: u64,
    /// Simulated camera frame rate: 15, 30 or 60, as the ZED.
    #[arg(long, default_value_t = 30, value_parser = parse_fps)]
    pub fps: u32,
    /// Simulated image size; the ZED's HD720 intrinsics are scaled to it.
    #[arg(long, default_value_t = Resolution::HD720)]
    pub resolution: Resolution,
    /// The simulated rig: how its camera and clocks differ from what the
    /// labeller assumes (the camera's true mount, stamp latencies and the
    /// recorder's pairing slop, encoder noise, exposure and white-balance
    /// drift, motion blur, JPEG, the arms' shadows). A preset, `realistic`
    /// or `ideal` (exactly as the labeller assumes), or a rig file (the
    /// format of assets/rigs/*.toml). Sessions record the rig's name and
    /// SHA-256.
    #[arg(long, value_name = "NAME|FILE", default_value = "realistic")]
    pub rig: String,
    /// How the simulator draws the robot: `meshes`, Rethink's visual meshes
    /// of Baxter (assets/robot/baxter-meshes.bin; a robot given with
    /// --robot must have Baxter's links), or `primitives`, the robot
    /// model's collision cylinders and boxes. The ground truth counts the
    /// pixels of what is drawn; the automatic labels project the
    /// primitives either way. [default: `meshes` for a robot with Baxter's
    /// links (the built-in one), `primitives` for any other]
    #[arg(long, value_enum)]
    pub robot_look: Option<LookArg>,
}

/// Whether `robot` has every link Baxter's visual meshes go on.
fn fits_the_meshes(robot: &selfsense_body::RobotModel) -> anyhow::Result<bool> {
    let asset = selfsense_body::meshes::MeshAsset::baxter()?;
    Ok(asset
        .pieces()
        .iter()
        .all(|piece| robot.link(piece.link()).is_some()))
}

impl SimArgs {
    /// The simulator's configuration: `duration_secs` of motion from
    /// `start_nanos`, the right eye rendered too when `stereo`, of `setup`'s
    /// robot and camera; without `--robot-look`, Baxter's meshes where the
    /// robot has Baxter's links, else its primitives.
    ///
    /// # Errors
    /// The scene file or the rig file cannot be read or is invalid, or
    /// `--scene` names no built-in scene and no `--scene-file` is given.
    pub fn config(
        &self,
        duration_secs: f64,
        stereo: bool,
        start_nanos: u64,
        setup: Arc<Setup>,
    ) -> anyhow::Result<SimConfig> {
        let look = match self.robot_look {
            Some(look) => look.into(),
            None if fits_the_meshes(&setup.robot)? => RobotLook::Meshes,
            None => RobotLook::Primitives,
        };
        let (scene, scene_file) = match &self.scene_file {
            Some(path) => (
                SceneKind::FrontComputers,
                Some(Arc::new(SceneDescription::load(path)?)),
            ),
            None => (
                self.scene.parse::<SceneKind>().map_err(|_| {
                    anyhow::anyhow!(
                        "the simulator has no built-in scene {:?} (it has front_computers, front_glass, front_towel and in_lab); give the scene's file with --scene-file FILE",
                        self.scene
                    )
                })?,
                None,
            ),
        };
        Ok(SimConfig {
            scene,
            scene_file,
            class: self.class.into(),
            seed: self.seed,
            layout_seed: self.layout_seed,
            fps: self.fps,
            duration_secs,
            width: self.resolution.width,
            height: self.resolution.height,
            stereo,
            start_nanos,
            rig: self.rig()?,
            look,
            setup: Some(setup),
            ..SimConfig::default()
        })
    }

    /// The rig `--rig` names: a preset or a rig file, read and checked.
    ///
    /// # Errors
    /// The rig file cannot be read or is invalid; the message names it.
    pub fn rig(&self) -> anyhow::Result<Arc<Rig>> {
        Ok(Arc::new(Rig::named_or_file(&self.rig)?))
    }

    /// The settings that make a simulated session what it is, as a
    /// recording notes its source: `sim seed=1 layout=0 fps=15 320x180`
    /// (and `scene-file=FILE` when one is given).
    #[must_use]
    pub fn summary(&self) -> String {
        let file = self
            .scene_file
            .as_ref()
            .map_or_else(String::new, |f| format!(" scene-file={}", f.display()));
        format!(
            "sim seed={} layout={} fps={} {}{file}",
            self.seed, self.layout_seed, self.fps, self.resolution
        )
    }
}

/// The robot and camera files, as every command that computes what the
/// camera sees of the robot takes them (`sim`, `record --source sim`,
/// `label --auto`, `dataset`, `infer --source sim`): the built-in Baxter
/// and ZED unless given.
#[derive(Debug, Clone, clap::Args)]
pub struct SetupArgs {
    /// Robot description: our TOML (as assets/robot/baxter.toml) or a URDF
    /// (`.urdf`, read directly) [default: the built-in Baxter].
    #[arg(long, value_name = "FILE")]
    pub robot: Option<PathBuf>,
    /// Camera model and its mount on a link of the robot, a TOML file as
    /// assets/camera/zed.toml [default: the built-in ZED on Baxter's head].
    #[arg(long, value_name = "FILE")]
    pub camera: Option<PathBuf>,
}

impl SetupArgs {
    /// The ids of both flags, for a command's rules.
    pub const IDS: [&'static str; 2] = ["robot", "camera"];

    /// Loads the robot and camera (the camera's mount link must be the
    /// robot's) and warns on stderr about every approximation made reading
    /// the robot (a URDF's mesh-only links).
    ///
    /// # Errors
    /// A file is missing, unreadable or invalid; the message names it.
    pub fn load(&self) -> anyhow::Result<Arc<Setup>> {
        let setup = Setup::load(self.robot.as_deref(), self.camera.as_deref())
            .context("loading the robot and camera")?;
        for warning in &setup.warnings {
            eprintln!("warning: {warning}");
        }
        Ok(Arc::new(setup))
    }

    /// The set-up's files as a recording's description keeps them
    /// (`robot_file`, `robot_sha256`, `camera_file`, `camera_sha256`).
    #[must_use]
    pub fn meta(origin: &SetupOrigin) -> [(String, String); 4] {
        [
            ("robot_file".to_owned(), origin.robot.file.clone()),
            ("robot_sha256".to_owned(), origin.robot.sha256.clone()),
            ("camera_file".to_owned(), origin.camera.file.clone()),
            ("camera_sha256".to_owned(), origin.camera.sha256.clone()),
        ]
    }
}

/// A rule of a command whose flags depend on a mode flag's value: `flags`
/// are taken only when `mode` has one of `values`. Given in any other mode
/// (on the command line, not by default) they are a usage error naming
/// both — what clap's own `conflicts_with` cannot say, as it looks only at
/// which flags are present, not at their values.
#[derive(Debug, Clone, Copy)]
pub struct OnlyWith {
    /// The flags, by id (a field's name), or groups of them (a flattened
    /// struct's name, e.g. `SimArgs`).
    pub flags: &'static [&'static str],
    /// The mode flag's id.
    pub mode: &'static str,
    /// The mode's values (as typed) that take `flags`.
    pub values: &'static [&'static str],
}

/// Flags that depend on a mode: implemented by each command (or flag set)
/// that has such flags, and checked by [`Checked`].
pub trait Modes {
    /// Which flags each mode takes.
    const MODES: &'static [OnlyWith];
}

/// `T`'s flags, parsed as `T` is after its [`Modes`] are checked: a flag
/// given in a mode that does not take it is a usage error (exit code 2)
/// before any work starts.
#[derive(Debug, Clone)]
pub struct Checked<T>(pub T);

impl<T> std::ops::Deref for Checked<T> {
    type Target = T;

    fn deref(&self) -> &T {
        &self.0
    }
}

impl<T: clap::Args + Modes> clap::Args for Checked<T> {
    fn group_id() -> Option<clap::Id> {
        T::group_id()
    }

    fn augment_args(cmd: clap::Command) -> clap::Command {
        T::augment_args(cmd)
    }

    fn augment_args_for_update(cmd: clap::Command) -> clap::Command {
        T::augment_args_for_update(cmd)
    }
}

impl<T: clap::Args + Modes> clap::FromArgMatches for Checked<T> {
    fn from_arg_matches(matches: &clap::ArgMatches) -> Result<Self, clap::Error> {
        check_modes::<T>(matches)?;
        T::from_arg_matches(matches).map(Self)
    }

    fn update_from_arg_matches(&mut self, matches: &clap::ArgMatches) -> Result<(), clap::Error> {
        check_modes::<T>(matches)?;
        self.0.update_from_arg_matches(matches)
    }
}

/// The first flag of `T` given in a mode that does not take it, as clap's
/// usage error: "the argument '--fps <FPS>' cannot be used with '--source
/// mcap': --fps is for --source sim".
fn check_modes<T: clap::Args + Modes>(matches: &clap::ArgMatches) -> Result<(), clap::Error> {
    let mut cmd = T::augment_args(clap::Command::new("selfsense"));
    cmd.build();
    let find = |id: &str| cmd.get_arguments().find(|a| a.get_id() == id);
    for rule in T::MODES {
        // As clap's own checks of its attributes: a name that is no flag
        // would leave its rule unchecked.
        debug_assert!(
            rule.flags
                .iter()
                .chain([&rule.mode])
                .all(|&id| find(id).is_some() || cmd.get_groups().any(|g| g.get_id() == id)),
            "a mode rule names a flag that is not there: {rule:?}"
        );
        let Ok(Some(mut raw)) = matches.try_get_raw(rule.mode) else {
            continue;
        };
        let value = raw
            .next()
            .map(|v| v.to_string_lossy().into_owned())
            .unwrap_or_default();
        if rule.values.contains(&value.as_str()) {
            continue;
        }
        let members =
            rule.flags
                .iter()
                .flat_map(|&id| match cmd.get_groups().find(|g| g.get_id() == id) {
                    Some(group) => group.get_args().map(clap::Id::as_str).collect(),
                    None => vec![id],
                });
        for id in members {
            if matches.value_source(id) != Some(ValueSource::CommandLine) {
                continue;
            }
            let name = |id: &str| {
                find(id).map_or_else(
                    || id.to_owned(),
                    |a| {
                        a.get_long()
                            .map_or_else(|| a.to_string(), |l| format!("--{l}"))
                    },
                )
            };
            let given = find(id).map_or_else(|| id.to_owned(), ToString::to_string);
            let mode = name(rule.mode);
            let default = if matches.value_source(rule.mode) == Some(ValueSource::CommandLine) {
                ""
            } else {
                " (the default)"
            };
            return Err(clap::Error::raw(
                clap::error::ErrorKind::ArgumentConflict,
                format!(
                    "the argument '{given}' cannot be used with '{mode} {value}'{default}: {} is for {mode} {}",
                    name(id),
                    rule.values.join(" or ")
                ),
            ));
        }
    }
    Ok(())
}

/// Which Rerun viewer a stream goes to, as `--viewer` takes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ViewerArg {
    /// The bundled web viewer and its gRPC proxy, served on --bind (the URL
    /// is printed).
    Web,
    /// The native viewer (`rerun` on PATH, from rerun-sdk).
    Spawn,
    /// A running viewer at --connect-url.
    Connect,
    /// No viewer: only --save, if given.
    None,
}

/// Where a command streams to Rerun: the same flags, with the same meaning,
/// in every command that opens a viewer (`record`, `label`, `infer`,
/// `review`, `demo`). The web viewer's flags go with `--viewer web` only,
/// `--connect-url` with `--viewer connect` only, `--save` with `web` or
/// `none`.
#[derive(Debug, Clone, clap::Args)]
pub struct ViewerArgs {
    /// Viewer: `web` (the bundled web viewer, served here; the URL is
    /// printed), `spawn` (the native viewer), `connect` (a running viewer at
    /// --connect-url) or `none` (also the default when --save is given
    /// without --viewer).
    #[arg(
        long,
        value_enum,
        default_value_t = ViewerArg::Web,
        default_value_if("save", clap::builder::ArgPredicate::IsPresent, Some("none"))
    )]
    pub viewer: ViewerArg,
    /// Also write the stream to this `.rrd` file.
    #[arg(long, value_name = "FILE.rrd")]
    pub save: Option<PathBuf>,
    /// Address the web viewer and its gRPC proxy bind (neither asks who
    /// connects: any other than loopback is warned about).
    #[arg(long, default_value = "127.0.0.1")]
    pub bind: IpAddr,
    /// Web viewer port (0: a free one).
    #[arg(long, default_value_t = 9090)]
    pub web_port: u16,
    /// gRPC proxy port (0: a free one).
    #[arg(long, default_value_t = 9876)]
    pub grpc_port: u16,
    /// The proxy's memory limit (oldest data dropped first), e.g. `25%` or `2GB`.
    #[arg(long, default_value = "25%", value_parser = parse_memory_limit)]
    pub server_memory_limit: String,
    /// The running viewer `--viewer connect` streams to.
    #[arg(long, default_value = "rerun+http://127.0.0.1:9876/proxy")]
    pub connect_url: String,
}

/// A Rerun server memory limit: `25%` of this machine's memory, `2GB`.
fn parse_memory_limit(s: &str) -> Result<String, String> {
    rerun::MemoryLimit::parse(s)
        .map(|_| s.to_owned())
        .map_err(|e| format!("{s:?} is not a memory limit like 25% or 2GB: {e}"))
}

impl Modes for ViewerArgs {
    const MODES: &'static [OnlyWith] = &[
        OnlyWith {
            flags: &["bind", "web_port", "grpc_port", "server_memory_limit"],
            mode: "viewer",
            values: &["web"],
        },
        OnlyWith {
            flags: &["connect_url"],
            mode: "viewer",
            values: &["connect"],
        },
        OnlyWith {
            flags: &["save"],
            mode: "viewer",
            values: &["web", "none"],
        },
    ];
}

impl ViewerArgs {
    /// The ids of every flag here, for a command's `conflicts_with_all`.
    pub const IDS: [&'static str; 7] = [
        "viewer",
        "save",
        "bind",
        "web_port",
        "grpc_port",
        "server_memory_limit",
        "connect_url",
    ];

    /// Where the stream goes; a port given as 0 becomes a free one.
    pub fn target(&self) -> anyhow::Result<Target> {
        Ok(match self.viewer {
            ViewerArg::Web => Target::Web {
                bind: self.bind,
                web_port: self.free_if_zero(self.web_port)?,
                grpc_port: self.free_if_zero(self.grpc_port)?,
                memory_limit: self.server_memory_limit.clone(),
            },
            ViewerArg::Spawn => Target::Spawn,
            ViewerArg::Connect => Target::Connect(self.connect_url.clone()),
            ViewerArg::None => Target::None,
        })
    }

    /// The same choice as flags for another selfsense command (`label`'s
    /// `O` runs `review`, `demo` runs `infer`): only those its viewer takes.
    #[must_use]
    pub fn to_flags(&self) -> Vec<std::ffi::OsString> {
        let mut flags: Vec<std::ffi::OsString> = Vec::new();
        let mut add = |flag: &str, value: std::ffi::OsString| {
            flags.push(flag.into());
            flags.push(value);
        };
        let viewer = match self.viewer {
            ViewerArg::Web => "web",
            ViewerArg::Spawn => "spawn",
            ViewerArg::Connect => "connect",
            ViewerArg::None => "none",
        };
        add("--viewer", viewer.into());
        match self.viewer {
            ViewerArg::Web => {
                add("--bind", self.bind.to_string().into());
                add("--web-port", self.web_port.to_string().into());
                add("--grpc-port", self.grpc_port.to_string().into());
                add(
                    "--server-memory-limit",
                    self.server_memory_limit.clone().into(),
                );
            }
            ViewerArg::Connect => add("--connect-url", self.connect_url.clone().into()),
            ViewerArg::Spawn | ViewerArg::None => {}
        }
        if let Some(save) = &self.save {
            add("--save", save.clone().into_os_string());
        }
        flags
    }

    fn free_if_zero(&self, port: u16) -> anyhow::Result<u16> {
        if port != 0 {
            return Ok(port);
        }
        let listener = std::net::TcpListener::bind((self.bind, 0))
            .map_err(|e| anyhow::anyhow!("finding a free port on {}: {e}", self.bind))?;
        Ok(listener.local_addr()?.port())
    }
}

/// DDS discovery reach, as `--discovery-range` takes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DiscoveryArg {
    /// This machine only (127.0.0.1).
    Localhost,
    /// Every network this machine is on.
    Subnet,
}

/// The ROS 2 options every DDS-facing command takes.
#[derive(Debug, Clone, clap::Args)]
pub struct DdsArgs {
    /// DDS domain [default: `ROS_DOMAIN_ID`, else 0].
    #[arg(long)]
    pub domain_id: Option<u16>,
    /// How far discovery reaches [default: `ROS_AUTOMATIC_DISCOVERY_RANGE`, else localhost].
    #[arg(long, value_enum)]
    pub discovery_range: Option<DiscoveryArg>,
    /// Use best-effort instead of reliable delivery.
    #[arg(long)]
    pub best_effort: bool,
    /// History depth: samples kept per topic.
    #[arg(long, default_value_t = 10)]
    pub qos_depth: usize,
}

impl DdsArgs {
    /// Environment defaults, overridden by the flags.
    pub fn options(&self) -> anyhow::Result<selfsense_recorder::ros2::DdsOptions> {
        use selfsense_recorder::ros2::{DiscoveryRange, Reliability};
        let mut options = selfsense_recorder::ros2::DdsOptions::from_env()?;
        if let Some(id) = self.domain_id {
            anyhow::ensure!(id <= 232, "--domain-id {id} is out of range: use 0..=232");
            options.domain_id = id;
        }
        if let Some(range) = self.discovery_range {
            options.discovery = match range {
                DiscoveryArg::Localhost => DiscoveryRange::Localhost,
                DiscoveryArg::Subnet => DiscoveryRange::Subnet,
            };
        }
        if self.best_effort {
            options.reliability = Reliability::BestEffort;
        }
        anyhow::ensure!(self.qos_depth > 0, "--qos-depth must be at least 1");
        options.depth = self.qos_depth;
        Ok(options)
    }
}

/// The longest time a seconds flag takes: a week. Long enough for any one
/// recording (`record` without `--duration` runs until stopped), short
/// enough that the simulator's motion plan for it stays small.
pub const MAX_SECONDS: f64 = 7.0 * 24.0 * 3600.0;

/// A number of seconds from the command line (`--duration`, `--seconds`,
/// `--split-duration`, …): more than 0 and at most [`MAX_SECONDS`]; anything
/// else (negative, zero, `inf`, `NaN`, `1e300`) is a usage error.
pub fn parse_seconds(s: &str) -> Result<std::time::Duration, String> {
    let secs: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("{s:?} is not a number of seconds"))?;
    if !(secs.is_finite() && secs > 0.0 && secs <= MAX_SECONDS) {
        return Err(format!(
            "{s} is out of range: give a number of seconds above 0 and at most {MAX_SECONDS} (a week)"
        ));
    }
    Ok(std::time::Duration::from_secs_f64(secs))
}

/// A flag set by SIGINT or SIGTERM.
pub fn stop_flag() -> anyhow::Result<std::sync::Arc<std::sync::atomic::AtomicBool>> {
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, std::sync::Arc::clone(&stop))?;
    }
    Ok(stop)
}

/// A byte size: `2GB`, `500MB`, `1.5GiB`, `4096`.
pub fn parse_bytes(s: &str) -> Result<u64, String> {
    let t = s.trim();
    let split = t.find(|c: char| c.is_ascii_alphabetic()).unwrap_or(t.len());
    let (number, unit) = t.split_at(split);
    let value: f64 = number
        .trim()
        .parse()
        .map_err(|_| format!("{s:?} is not a size like 2GB, 500MB or 4096"))?;
    let scale = match unit.trim().to_ascii_lowercase().as_str() {
        "" | "b" => 1.0,
        "kb" | "k" => 1e3,
        "mb" | "m" => 1e6,
        "gb" | "g" => 1e9,
        "tb" | "t" => 1e12,
        "kib" => 1024.0,
        "mib" => 1024.0 * 1024.0,
        "gib" => 1024.0 * 1024.0 * 1024.0,
        other => {
            return Err(format!(
                "unknown size unit {other:?} in {s:?}: use B, KB, MB, GB, KiB, MiB or GiB"
            ));
        }
    };
    if !(value.is_finite() && value >= 0.0) {
        return Err(format!("{s:?} is not a size"));
    }
    Ok((value * scale) as u64)
}

/// A `KEY=VALUE` pair.
pub fn parse_key_value(s: &str) -> Result<(String, String), String> {
    let (k, v) = s
        .split_once('=')
        .ok_or_else(|| format!("{s:?} is not KEY=VALUE"))?;
    if k.trim().is_empty() {
        return Err(format!("{s:?} has an empty key"));
    }
    Ok((k.trim().to_owned(), v.to_owned()))
}

/// Threads that compress a session's lz4 or zstd chunks beside its writer
/// unless told otherwise: the machine's cores, at most 8.
#[must_use]
pub fn default_compression_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get().min(8))
}

/// Chunk compression, as `--compression` takes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum CompressionArg {
    /// Stored as is.
    None,
    /// Fast, modest ratio.
    Lz4,
    /// Smaller, more CPU.
    Zstd,
}

impl From<CompressionArg> for selfsense_recorder::session::ChunkCompression {
    fn from(c: CompressionArg) -> Self {
        match c {
            CompressionArg::None => Self::None,
            CompressionArg::Lz4 => Self::Lz4,
            CompressionArg::Zstd => Self::Zstd,
        }
    }
}

/// The file's CRC-32s, as `--checksums` takes them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ChecksumsArg {
    /// One per chunk.
    Chunks,
    /// The chunks' and the whole data section's.
    All,
    /// None.
    None,
}

impl From<ChecksumsArg> for selfsense_recorder::session::Checksums {
    fn from(c: ChecksumsArg) -> Self {
        match c {
            ChecksumsArg::Chunks => Self::Chunks,
            ChecksumsArg::All => Self::All,
            ChecksumsArg::None => Self::None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse_with_units() {
        assert_eq!(parse_bytes("2GB"), Ok(2_000_000_000));
        assert_eq!(parse_bytes("1.5 MiB"), Ok(1_572_864));
        assert_eq!(parse_bytes("4096"), Ok(4096));
        assert!(parse_bytes("lots").is_err());
        assert!(parse_bytes("3 parsecs").unwrap_err().contains("unit"));
    }

    #[test]
    fn key_values_and_resolutions_parse() {
        assert_eq!(
            parse_key_value("operator=ada"),
            Ok(("operator".into(), "ada".into()))
        );
        assert!(parse_key_value("novalue").is_err());
        assert_eq!(
            "640x360".parse::<Resolution>(),
            Ok(Resolution {
                width: 640,
                height: 360
            })
        );
        assert!("640".parse::<Resolution>().is_err());
        assert!(parse_fps("25").is_err());
    }

    /// A command with the viewer's flags, as `infer` flattens them.
    #[derive(Debug, clap::Parser)]
    struct WithViewer {
        #[command(flatten)]
        viewer: Checked<ViewerArgs>,
    }

    fn viewer(args: &[&str]) -> Result<ViewerArgs, clap::Error> {
        use clap::Parser as _;
        WithViewer::try_parse_from(std::iter::once("test").chain(args.iter().copied()))
            .map(|w| w.viewer.0)
    }

    #[test]
    fn a_viewer_flag_of_another_viewer_is_a_usage_error_naming_both() {
        for (args, names) in [
            (
                &["--viewer", "none", "--web-port", "1"][..],
                ["--web-port", "--viewer none"],
            ),
            (
                &["--save", "x.rrd", "--bind", "0.0.0.0"],
                ["--bind", "--viewer none"],
            ),
            (
                &["--connect-url", "rerun+http://h:1/proxy"],
                ["--connect-url", "--viewer web"],
            ),
            (
                &["--viewer", "spawn", "--save", "x.rrd"],
                ["--save", "--viewer spawn"],
            ),
        ] {
            let error = viewer(args).unwrap_err();
            assert_eq!(
                error.kind(),
                clap::error::ErrorKind::ArgumentConflict,
                "{args:?}"
            );
            assert_eq!(error.exit_code(), 2);
            let text = error.to_string();
            for name in names {
                assert!(text.contains(name), "{args:?}: {text}");
            }
        }
        assert!(viewer(&["--server-memory-limit", "lots"]).is_err());
    }

    #[test]
    fn the_viewer_defaults_to_web_or_to_none_with_save_and_passes_on_as_flags() {
        assert_eq!(viewer(&[]).unwrap().viewer, ViewerArg::Web);
        assert_eq!(
            viewer(&["--save", "x.rrd"]).unwrap().viewer,
            ViewerArg::None
        );
        for args in [
            &["--viewer", "web", "--web-port", "9000", "--bind", "::1"][..],
            &[
                "--viewer",
                "connect",
                "--connect-url",
                "rerun+http://h:1/proxy",
            ],
            &["--viewer", "spawn"],
            &["--save", "x.rrd"],
        ] {
            let parsed = viewer(args).unwrap();
            let flags: Vec<String> = parsed
                .to_flags()
                .into_iter()
                .map(|f| f.into_string().unwrap())
                .collect();
            let flags: Vec<&str> = flags.iter().map(String::as_str).collect();
            let again = viewer(&flags).unwrap();
            assert_eq!(
                again.target().ok(),
                parsed.target().ok(),
                "{args:?} → {flags:?}"
            );
            assert_eq!(again.save, parsed.save);
        }
        let Target::Web { web_port, .. } = viewer(&["--web-port", "0"]).unwrap().target().unwrap()
        else {
            panic!("not the web viewer")
        };
        assert_ne!(web_port, 0, "port 0 is a free one");
    }

    #[test]
    fn the_simulators_defaults_are_the_zeds() {
        use clap::Parser as _;
        #[derive(clap::Parser)]
        struct WithSim {
            #[command(flatten)]
            sim: SimArgs,
        }
        let sim = WithSim::parse_from(["test"]).sim;
        let zed = SimConfig::default();
        let baxter = Arc::new(Setup::built_in().unwrap());
        let config = sim.config(1.0, true, 0, Arc::clone(&baxter)).unwrap();
        assert_eq!(
            (
                config.fps,
                config.width,
                config.height,
                config.seed,
                config.scene
            ),
            (zed.fps, zed.width, zed.height, zed.seed, zed.scene)
        );
        assert_eq!(sim.class, ClassArg::Mixed);
        // The command line's simulator is the realistic rig drawing
        // Baxter's meshes; the ideal rig and the primitives when asked.
        assert_eq!(*config.rig, Rig::realistic());
        assert_eq!(config.look, RobotLook::Meshes);
        let ideal =
            WithSim::parse_from(["test", "--rig", "ideal", "--robot-look", "primitives"]).sim;
        let ideal = ideal.config(1.0, true, 0, Arc::clone(&baxter)).unwrap();
        assert_eq!(
            (&*ideal.rig, ideal.look),
            (&Rig::ideal(), RobotLook::Primitives)
        );
        // A robot without Baxter's links is drawn with its primitives.
        let mut other = (*baxter).clone();
        other.robot = selfsense_body::RobotModel::from_toml(
            &selfsense_body::RobotModel::baxter_toml().replace("right_wrist", "right_carpus"),
        )
        .unwrap();
        let config = sim.config(1.0, true, 0, Arc::new(other)).unwrap();
        assert_eq!(config.look, RobotLook::Primitives);
        assert!(WithSim::try_parse_from(["test", "--fps", "25"]).is_err());
        // Any scene name parses; the simulator renders the built-in ones by
        // name, others only from their file.
        let kitchen = WithSim::parse_from(["test", "--scene", "Ada's kitchen"]).sim;
        let err = kitchen
            .config(1.0, true, 0, baxter)
            .unwrap_err()
            .to_string();
        assert!(err.contains("--scene-file"), "{err}");
        assert!(WithSim::try_parse_from(["test", "--scene", ""]).is_err());
        assert!(
            WithSim::try_parse_from(["test", "--scene", "in_lab", "--scene-file", "x.toml"])
                .is_err()
        );
    }

    #[test]
    fn seconds_outside_a_week_are_refused_not_a_panic() {
        assert_eq!(
            parse_seconds("1.5"),
            Ok(std::time::Duration::from_millis(1500))
        );
        assert_eq!(
            parse_seconds("604800"),
            Ok(std::time::Duration::from_hours(7 * 24))
        );
        for bad in ["0", "-1", "1e300", "604801", "inf", "NaN", "soon", ""] {
            assert!(parse_seconds(bad).is_err(), "{bad:?} was accepted");
        }
    }
}
