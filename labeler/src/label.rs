//! Label types.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// What a sample shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Tag {
    /// The robot's own arms are in view.
    #[serde(rename = "self")]
    SelfInView,
    /// Only the environment.
    #[serde(rename = "environment")]
    Environment,
}

impl Tag {
    /// `self` or `environment`.
    #[must_use]
    pub fn as_str(self) -> &'static str {
        match self {
            Self::SelfInView => "self",
            Self::Environment => "environment",
        }
    }
}

impl fmt::Display for Tag {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Tag {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim() {
            "self" => Ok(Self::SelfInView),
            "environment" => Ok(Self::Environment),
            other => Err(format!("unknown tag {other:?}: use self or environment")),
        }
    }
}

/// Where a label came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Provenance {
    /// The automatic labeller (forward kinematics and the camera model).
    AutoKinematics,
    /// The session's class (`--class self|environment`).
    SessionClass,
    /// A person, in the review window or on the command line.
    Manual,
    /// An imported CSV or NDJSON file.
    Imported,
    /// A network's prediction (`selfsense infer --predictions`).
    Model,
}

impl Provenance {
    /// The kebab-case name.
    #[must_use]
    pub fn as_str(self) -> &'static str {
        match self {
            Self::AutoKinematics => "auto-kinematics",
            Self::SessionClass => "session-class",
            Self::Manual => "manual",
            Self::Imported => "imported",
            Self::Model => "model",
        }
    }
}

impl FromStr for Provenance {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim() {
            "auto-kinematics" => Ok(Self::AutoKinematics),
            "session-class" => Ok(Self::SessionClass),
            "manual" => Ok(Self::Manual),
            "imported" => Ok(Self::Imported),
            "model" => Ok(Self::Model),
            other => Err(format!(
                "unknown provenance {other:?}: use auto-kinematics, session-class, manual, imported or model"
            )),
        }
    }
}

/// The label of one synchronised sample, keyed by its image's stamp.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Label {
    /// Header stamp of the sample's image (the key within the session).
    pub stamp_nanos: u64,
    /// The sample's label.
    pub tag: Tag,
    /// 0.5 (a coin toss) … 1.0 (certain).
    pub confidence: f32,
    /// Where it came from.
    pub provenance: Provenance,
    /// The image modality: an arm covers enough of the image.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub image_self: Option<bool>,
    /// The proprioception modality: the pose puts an arm in the camera's view.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub proprio_self: Option<bool>,
    /// Fraction of the image the robot covers, when computed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub coverage: Option<f64>,
}

impl Label {
    /// The lowest confidence a label can have: a coin toss.
    pub const MIN_CONFIDENCE: f32 = 0.5;
    /// The highest: certain.
    pub const MAX_CONFIDENCE: f32 = 1.0;

    /// Checks what the type documents and JSON needs: a confidence from
    /// [`Self::MIN_CONFIDENCE`] to [`Self::MAX_CONFIDENCE`] and a coverage
    /// from 0 to 1, both finite numbers (JSON has no NaN or infinity).
    ///
    /// # Errors
    /// What is wrong, in words for a message.
    pub fn validate(&self) -> Result<(), String> {
        if !(Self::MIN_CONFIDENCE..=Self::MAX_CONFIDENCE).contains(&self.confidence) {
            return Err(format!(
                "confidence {} is not a number from {} (a coin toss) to {} (certain)",
                self.confidence,
                Self::MIN_CONFIDENCE,
                Self::MAX_CONFIDENCE
            ));
        }
        if let Some(coverage) = self.coverage
            && !(0.0..=1.0).contains(&coverage)
        {
            return Err(format!(
                "coverage {coverage} is not a fraction of the image from 0 to 1"
            ));
        }
        Ok(())
    }
}
