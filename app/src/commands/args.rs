//! Command-line choices shared by several subcommands, as `clap::ValueEnum`s
//! that map onto the library types.

use selfsense_recorder::session::SessionClass;
use selfsense_recorder::sim::SceneKind;

/// One of the paper's four scenes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
#[value(rename_all = "snake_case")]
pub enum SceneArg {
    /// Office desk with monitors beyond the table.
    FrontComputers,
    /// Glass partition with a corridor behind it.
    FrontGlass,
    /// Striped towels on the table and as a backdrop.
    FrontTowel,
    /// Robotics lab with shelves and the yellow pot.
    InLab,
}

impl From<SceneArg> for SceneKind {
    fn from(s: SceneArg) -> Self {
        match s {
            SceneArg::FrontComputers => Self::FrontComputers,
            SceneArg::FrontGlass => Self::FrontGlass,
            SceneArg::FrontTowel => Self::FrontTowel,
            SceneArg::InLab => Self::InLab,
        }
    }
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

/// A ZED frame rate: 15, 30 or 60.
pub fn parse_fps(s: &str) -> Result<u32, String> {
    match s.parse::<u32>() {
        Ok(fps @ (15 | 30 | 60)) => Ok(fps),
        _ => Err(format!("{s:?} is not a ZED frame rate: use 15, 30 or 60")),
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
