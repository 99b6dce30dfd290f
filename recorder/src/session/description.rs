//! The session description stored in every recording.

use std::collections::BTreeMap;
use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// What a session was recorded to show.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SessionClass {
    /// The robot's arms move inside the camera's view.
    #[serde(rename = "self")]
    SelfInView,
    /// The arms move outside the camera's view.
    Environment,
    /// Both kinds of motion in one session.
    Mixed,
}

impl SessionClass {
    /// The name used in files and on the command line.
    #[must_use]
    pub fn as_str(self) -> &'static str {
        match self {
            Self::SelfInView => "self",
            Self::Environment => "environment",
            Self::Mixed => "mixed",
        }
    }
}

impl fmt::Display for SessionClass {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for SessionClass {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "self" => Ok(Self::SelfInView),
            "environment" => Ok(Self::Environment),
            "mixed" => Ok(Self::Mixed),
            other => Err(format!(
                "unknown session class {other:?}: use self, environment or mixed"
            )),
        }
    }
}

/// Describes one recording: where, what for, with which robot and camera.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SessionDescription {
    /// Unique id of this session, the key of its label sidecar.
    pub session_id: String,
    /// Scene name, e.g. `front_computers`.
    pub scene: String,
    /// What the session shows.
    pub class: SessionClass,
    /// Robot model, e.g. `baxter`.
    pub robot: String,
    /// Camera model, e.g. `zed`.
    pub camera_model: String,
    /// Free text.
    pub note: String,
    /// Wall-clock start of the recording.
    pub created_unix_nanos: u64,
    /// Version of the tool that wrote the file.
    pub tool_version: String,
    /// Free key/values (`--meta KEY=VALUE`).
    pub meta: BTreeMap<String, String>,
}

const META_PREFIX: &str = "meta.";

impl SessionDescription {
    /// A description with a fresh session id, stamped now.
    #[must_use]
    pub fn new(scene: &str, class: SessionClass) -> Self {
        let created_unix_nanos = unix_nanos_now();
        Self {
            session_id: new_session_id(created_unix_nanos),
            scene: scene.to_owned(),
            class,
            robot: "baxter".to_owned(),
            camera_model: "zed".to_owned(),
            note: String::new(),
            created_unix_nanos,
            tool_version: concat!("selfsense ", env!("CARGO_PKG_VERSION")).to_owned(),
            meta: BTreeMap::new(),
        }
    }

    /// The description as flat MCAP metadata (`meta.KEY` for free keys).
    #[must_use]
    pub fn to_metadata(&self) -> BTreeMap<String, String> {
        let mut out = BTreeMap::from([
            ("session_id".to_owned(), self.session_id.clone()),
            ("scene".to_owned(), self.scene.clone()),
            ("class".to_owned(), self.class.to_string()),
            ("robot".to_owned(), self.robot.clone()),
            ("camera_model".to_owned(), self.camera_model.clone()),
            ("note".to_owned(), self.note.clone()),
            (
                "created_unix_nanos".to_owned(),
                self.created_unix_nanos.to_string(),
            ),
            ("tool_version".to_owned(), self.tool_version.clone()),
        ]);
        for (k, v) in &self.meta {
            out.insert(format!("{META_PREFIX}{k}"), v.clone());
        }
        out
    }

    /// Parses [`Self::to_metadata`]'s output back.
    pub fn from_metadata(map: &BTreeMap<String, String>) -> Result<Self, String> {
        let field = |key: &str| {
            map.get(key)
                .cloned()
                .ok_or_else(|| format!("session description has no {key:?}"))
        };
        Ok(Self {
            session_id: field("session_id")?,
            scene: field("scene")?,
            class: field("class")?.parse()?,
            robot: field("robot")?,
            camera_model: field("camera_model")?,
            note: map.get("note").cloned().unwrap_or_default(),
            created_unix_nanos: field("created_unix_nanos")?
                .parse()
                .map_err(|e| format!("created_unix_nanos: {e}"))?,
            tool_version: map.get("tool_version").cloned().unwrap_or_default(),
            meta: map
                .iter()
                .filter_map(|(k, v)| Some((k.strip_prefix(META_PREFIX)?.to_owned(), v.clone())))
                .collect(),
        })
    }
}

/// Nanoseconds since the Unix epoch, now.
#[must_use]
pub fn unix_nanos_now() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

fn new_session_id(created_unix_nanos: u64) -> String {
    // Unique enough without a UUID crate: time, process and a per-process counter.
    use std::sync::atomic::{AtomicU32, Ordering};
    static COUNTER: AtomicU32 = AtomicU32::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let mixed =
        splitmix64(created_unix_nanos ^ (u64::from(std::process::id()) << 32) ^ u64::from(n));
    format!("{created_unix_nanos:016x}-{mixed:016x}")
}

pub use selfsense_body::splitmix64;

/// `description`, or the error that says the file at `path` has none and
/// what to do.
pub(crate) fn required<'a>(
    description: Option<&'a SessionDescription>,
    path: &std::path::Path,
) -> crate::error::Result<&'a SessionDescription> {
    description.ok_or_else(|| crate::error::Error::Description {
        problem: "file has no selfsense session description".to_owned(),
        path: path.to_path_buf(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metadata_round_trip_keeps_free_keys() {
        let mut d = SessionDescription::new("front_glass", SessionClass::Environment);
        d.note = "ünïcode note".to_owned();
        d.meta.insert("operator".to_owned(), "ada".to_owned());
        let back = SessionDescription::from_metadata(&d.to_metadata()).unwrap();
        assert_eq!(back, d);
    }

    #[test]
    fn session_ids_differ() {
        let a = SessionDescription::new("s", SessionClass::Mixed);
        let b = SessionDescription::new("s", SessionClass::Mixed);
        assert_ne!(a.session_id, b.session_id);
    }

    #[test]
    fn class_parse_error_says_what_is_allowed() {
        let err = "robot".parse::<SessionClass>().unwrap_err();
        assert!(err.contains("self, environment or mixed"));
    }
}
