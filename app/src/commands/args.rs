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
