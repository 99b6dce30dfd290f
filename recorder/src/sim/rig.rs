//! The rig: how the simulated robot and camera differ from what the
//! automatic labeller assumes, as a real rig does. The camera's true mount
//! is off its nominal one, joint states and frames carry stamps that are not
//! the instants they describe, encoders are noisy, exposure and white
//! balance drift, moving arms blur, frames pass through JPEG, and the arms
//! cast shadows.
//!
//! A rig is a TOML file of tables (`[mount]`, `[clock]`, `[encoders]`,
//! `[exposure]`, `[blur]`, `[compression]`, `[shadows]`); a key or table
//! left out takes the ideal rig's value, an unknown key is refused and every
//! value is checked against its range. Two are built in:
//! `assets/rigs/ideal.toml` ([`Rig::ideal`], the simulator as the labeller
//! assumes it, byte for byte as without a rig) and
//! `assets/rigs/realistic.toml` ([`Rig::realistic`]).
//!
//! What a rig changes is the truth, not what is recorded about the set-up:
//! the camera files, their digests and the camera info stay the nominal
//! ones, as on a real robot, and the ground truth is exact (what the frame
//! shows at its true capture instant, through the true mount). Sessions
//! record the rig's name and SHA-256 only ([`Rig::meta`]), where the
//! labeller does not look.

use std::io::Read as _;
use std::path::Path;

use serde::Deserialize;

use selfsense_body::camera::CameraModel;
use selfsense_body::setup::sha256_hex;

use crate::error::{Error, Result};

const IDEAL_TOML: &str = include_str!("../../../assets/rigs/ideal.toml");
const REALISTIC_TOML: &str = include_str!("../../../assets/rigs/realistic.toml");

/// The presets' names, as `--rig` takes them.
pub const PRESETS: [&str; 2] = ["ideal", "realistic"];

/// The largest rig file read, bytes.
const MAX_RIG_BYTES: u64 = 64 * 1024;

/// The true mount of the camera, relative to the nominal one of its camera file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Mount {
    /// Metres added to the mount's `mount_xyz` (the mount link's x forward,
    /// y left, z up); each within ±0.03.
    pub offset_xyz_m: [f64; 3],
    /// Degrees added to the mount's roll, downward pitch and leftward yaw
    /// (`mount_roll_rad`, `mount_pitch_down_rad`, `mount_yaw_left_rad`);
    /// each within ±3.
    pub offset_rpy_deg: [f64; 3],
}

impl Default for Mount {
    fn default() -> Self {
        Self {
            offset_xyz_m: [0.0; 3],
            offset_rpy_deg: [0.0; 3],
        }
    }
}

/// Stamps against the instants they stand for, and how the recorder pairs them.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Clock {
    /// How much older a joint state's values are than its stamp, ms (0 to 100).
    pub joint_latency_ms: f64,
    /// Standard deviation of that age, ms (0 to 100), clamped at 3 of them.
    pub joint_jitter_ms: f64,
    /// A frame's stamp minus its true capture instant, ms (−100 to 100).
    pub camera_offset_ms: f64,
    /// Standard deviation of that offset, ms (0 to 100), clamped at 3 of them.
    pub camera_jitter_ms: f64,
    /// The recorder's largest frame-to-joint-state stamp difference for a
    /// pairing (`record --source sim` without `--max-interval-ms`), ms (1 to 100).
    pub pairing_slop_ms: f64,
}

impl Default for Clock {
    fn default() -> Self {
        Self {
            joint_latency_ms: 0.0,
            joint_jitter_ms: 0.0,
            camera_offset_ms: 0.0,
            camera_jitter_ms: 0.0,
            pairing_slop_ms: 20.0,
        }
    }
}

/// Noise on the joint-state readings.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Encoders {
    /// Standard deviation of the arm joints' positions, rad (0 to 0.01); the
    /// other published joints read half of it.
    pub position_noise_rad: f64,
    /// Standard deviation of the velocities, rad/s (0 to 0.1).
    pub velocity_noise_rad_per_s: f64,
    /// Standard deviation of the efforts, N m (0 to 5).
    pub effort_noise_nm: f64,
}

impl Default for Encoders {
    fn default() -> Self {
        Self {
            position_noise_rad: 2e-4,
            velocity_noise_rad_per_s: 3e-3,
            effort_noise_nm: 0.08,
        }
    }
}

/// The camera's automatic exposure and white balance.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Exposure {
    /// The range a session's overall gain is drawn from, uniformly (within
    /// 0.5 to 1.5).
    pub session_gain: [f64; 2],
    /// Standard deviation of the exposure's step from one frame to the next (0 to 0.05).
    pub drift_step: f64,
    /// Share of the exposure's and white balance's drift each frame keeps (0 to 0.999).
    pub drift_memory: f64,
    /// Standard deviation of the red and blue gains' steps from one frame
    /// to the next (0 to 0.05).
    pub white_balance_step: f64,
}

impl Default for Exposure {
    fn default() -> Self {
        Self {
            session_gain: [0.88, 1.12],
            drift_step: 0.006,
            drift_memory: 0.96,
            white_balance_step: 0.0,
        }
    }
}

/// Motion blur.
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Blur {
    /// How long the shutter is open, ms (0 to 33), centred on the capture instant.
    pub exposure_ms: f64,
}

/// The frames' compression.
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Compression {
    /// Quality of the JPEG every frame passes through (1 to 100); 0 leaves frames raw.
    pub jpeg_quality: u8,
}

/// The arms' shadows.
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Shadows {
    /// Share of the scene's key light the arms block where their shadows
    /// fall (0 to 1); 0 casts none.
    pub strength: f64,
}

/// What the operator who recorded a session judged the arms in or out of
/// view by, when putting them there.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JudgedBy {
    /// The robot's nominal model: its collision shapes through the nominal
    /// camera mount, as the automatic labeller projects them. Parts wider
    /// than the model (covers, housings) may then show at the image's edge
    /// in environment sessions.
    #[default]
    Model,
    /// What the camera shows: the robot as it is drawn (its look), through
    /// the true mount.
    Camera,
}

/// The person who moved the arms for the recording.
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Operator {
    /// What the arms' goals are judged in or out of view by.
    pub judges_view_by: JudgedBy,
}

#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct RigFile {
    mount: Mount,
    clock: Clock,
    encoders: Encoders,
    exposure: Exposure,
    blur: Blur,
    compression: Compression,
    shadows: Shadows,
    operator: Operator,
}

/// A rig: every way the simulated robot and camera differ from the ideal,
/// with the name and SHA-256 of the file it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Rig {
    /// The camera's true mount.
    pub mount: Mount,
    /// Stamps and pairing.
    pub clock: Clock,
    /// Joint-state noise.
    pub encoders: Encoders,
    /// Exposure and white balance.
    pub exposure: Exposure,
    /// Motion blur.
    pub blur: Blur,
    /// JPEG.
    pub compression: Compression,
    /// Shadows.
    pub shadows: Shadows,
    /// How the arms were put in or out of view.
    pub operator: Operator,
    name: String,
    sha256: String,
}

fn rig_error(problem: impl Into<String>) -> Error {
    Error::Asset {
        name: "rig".to_owned(),
        problem: problem.into(),
    }
}

impl Rig {
    /// The ideal rig (`assets/rigs/ideal.toml`): the simulator as the
    /// labeller assumes it.
    #[must_use]
    pub fn ideal() -> Self {
        Self::from_toml("ideal", IDEAL_TOML).expect("the built-in ideal rig is valid (tested)")
    }

    /// The realistic rig (`assets/rigs/realistic.toml`).
    #[must_use]
    pub fn realistic() -> Self {
        Self::from_toml("realistic", REALISTIC_TOML)
            .expect("the built-in realistic rig is valid (tested)")
    }

    /// The text of a built-in preset's file, by name.
    #[must_use]
    pub fn preset_toml(name: &str) -> Option<&'static str> {
        match name {
            "ideal" => Some(IDEAL_TOML),
            "realistic" => Some(REALISTIC_TOML),
            _ => None,
        }
    }

    /// A preset by name (`ideal`, `realistic`), or else a rig file's path.
    pub fn named_or_file(name_or_path: &str) -> Result<Self> {
        match name_or_path {
            "ideal" => Ok(Self::ideal()),
            "realistic" => Ok(Self::realistic()),
            path => Self::load(Path::new(path)),
        }
    }

    /// Reads a rig file (at most 64 KiB); errors name the file.
    pub fn load(path: &Path) -> Result<Self> {
        let fail = |problem: String| {
            rig_error(format!(
                "{problem}; give a preset (ideal, realistic) or a rig file as assets/rigs/*.toml: {}",
                path.display()
            ))
        };
        let file = std::fs::File::open(path)
            .map_err(|e| fail(format!("cannot open the rig file ({e})")))?;
        let mut bytes = Vec::new();
        file.take(MAX_RIG_BYTES + 1)
            .read_to_end(&mut bytes)
            .map_err(|e| fail(format!("cannot read the rig file ({e})")))?;
        if bytes.len() as u64 > MAX_RIG_BYTES {
            return Err(fail(
                "the file is larger than 64 KiB, which no rig file is".to_owned(),
            ));
        }
        let text = String::from_utf8(bytes)
            .map_err(|_| fail("the rig file is not UTF-8 text".to_owned()))?;
        Self::parse(&path.display().to_string(), &text)
            .map_err(|problem| rig_error(format!("{problem}; fix the file: {}", path.display())))
    }

    /// Parses a rig file's text and checks every value; `name` is what
    /// sessions will record it as (a preset's name or the file's path).
    pub fn from_toml(name: &str, text: &str) -> Result<Self> {
        Self::parse(name, text).map_err(|problem| rig_error(format!("{name}: {problem}")))
    }

    /// [`Self::from_toml`], its problem told without the name.
    fn parse(name: &str, text: &str) -> std::result::Result<Self, String> {
        let file: RigFile = toml::from_str(text)
            .map_err(|e| format!("not a rig file: {}", e.to_string().trim_end()))?;
        check(&file)?;
        let RigFile {
            mount,
            clock,
            encoders,
            exposure,
            blur,
            compression,
            shadows,
            operator,
        } = file;
        Ok(Self {
            mount,
            clock,
            encoders,
            exposure,
            blur,
            compression,
            shadows,
            operator,
            name: name.to_owned(),
            sha256: sha256_hex(text.as_bytes()),
        })
    }

    /// The preset's name or the file's path.
    #[must_use]
    pub fn name(&self) -> &str {
        &self.name
    }

    /// SHA-256 of the rig file's bytes, lower-case hex.
    #[must_use]
    pub fn sha256(&self) -> &str {
        &self.sha256
    }

    /// What a session records of its rig: `rig` (name or path) and
    /// `rig_sha256`, never its values.
    #[must_use]
    pub fn meta(&self) -> [(String, String); 2] {
        [
            ("rig".to_owned(), self.name.clone()),
            ("rig_sha256".to_owned(), self.sha256.clone()),
        ]
    }

    /// Whether the camera's true mount is its nominal one.
    #[must_use]
    pub fn mount_is_nominal(&self) -> bool {
        self.mount
            .offset_xyz_m
            .iter()
            .chain(&self.mount.offset_rpy_deg)
            .all(|v| *v == 0.0)
    }

    /// The camera the simulator renders through: `nominal` on its true
    /// mount (the offsets added to its mount's position and angles), named
    /// `NAME-true`. With no offset, `nominal` itself.
    #[must_use]
    pub fn true_camera(&self, nominal: &CameraModel) -> CameraModel {
        if self.mount_is_nominal() {
            return nominal.clone();
        }
        let [dx, dy, dz] = self.mount.offset_xyz_m;
        let [roll, pitch, yaw] = self.mount.offset_rpy_deg.map(f64::to_radians);
        CameraModel {
            name: format!("{}-true", nominal.name),
            mount_xyz: [
                nominal.mount_xyz[0] + dx,
                nominal.mount_xyz[1] + dy,
                nominal.mount_xyz[2] + dz,
            ],
            mount_roll_rad: nominal.mount_roll_rad + roll,
            mount_pitch_down_rad: nominal.mount_pitch_down_rad + pitch,
            mount_yaw_left_rad: nominal.mount_yaw_left_rad + yaw,
            ..nominal.clone()
        }
    }

    /// The recorder's pairing interval for this rig, nanoseconds.
    #[must_use]
    pub fn pairing_slop_nanos(&self) -> u64 {
        (self.clock.pairing_slop_ms * 1e6).round() as u64
    }
}

impl Default for Rig {
    fn default() -> Self {
        Self::ideal()
    }
}

/// `key` is `value`, which must lie in `lo..=hi` (`unit` for the message).
fn in_range(
    key: &str,
    value: f64,
    lo: f64,
    hi: f64,
    unit: &str,
) -> std::result::Result<(), String> {
    if value.is_finite() && (lo..=hi).contains(&value) {
        Ok(())
    } else {
        Err(format!(
            "{key} is {value}, outside the allowed range {lo} to {hi}{unit}"
        ))
    }
}

fn check(file: &RigFile) -> std::result::Result<(), String> {
    for (i, axis) in ["x", "y", "z"].iter().enumerate() {
        in_range(
            &format!("mount.offset_xyz_m ({axis})"),
            file.mount.offset_xyz_m[i],
            -0.03,
            0.03,
            " m",
        )?;
    }
    for (i, angle) in ["roll", "pitch", "yaw"].iter().enumerate() {
        in_range(
            &format!("mount.offset_rpy_deg ({angle})"),
            file.mount.offset_rpy_deg[i],
            -3.0,
            3.0,
            " degrees",
        )?;
    }
    let c = &file.clock;
    in_range(
        "clock.joint_latency_ms",
        c.joint_latency_ms,
        0.0,
        100.0,
        " ms",
    )?;
    in_range(
        "clock.joint_jitter_ms",
        c.joint_jitter_ms,
        0.0,
        100.0,
        " ms",
    )?;
    in_range(
        "clock.camera_offset_ms",
        c.camera_offset_ms,
        -100.0,
        100.0,
        " ms",
    )?;
    in_range(
        "clock.camera_jitter_ms",
        c.camera_jitter_ms,
        0.0,
        100.0,
        " ms",
    )?;
    in_range(
        "clock.pairing_slop_ms",
        c.pairing_slop_ms,
        1.0,
        100.0,
        " ms",
    )?;
    let e = &file.encoders;
    in_range(
        "encoders.position_noise_rad",
        e.position_noise_rad,
        0.0,
        0.01,
        " rad",
    )?;
    in_range(
        "encoders.velocity_noise_rad_per_s",
        e.velocity_noise_rad_per_s,
        0.0,
        0.1,
        " rad/s",
    )?;
    in_range(
        "encoders.effort_noise_nm",
        e.effort_noise_nm,
        0.0,
        5.0,
        " N m",
    )?;
    let x = &file.exposure;
    in_range(
        "exposure.session_gain (low)",
        x.session_gain[0],
        0.5,
        1.5,
        "",
    )?;
    in_range(
        "exposure.session_gain (high)",
        x.session_gain[1],
        0.5,
        1.5,
        "",
    )?;
    if x.session_gain[0] > x.session_gain[1] {
        return Err(format!(
            "exposure.session_gain is {:?}, not a range [low, high] with low at most high",
            x.session_gain
        ));
    }
    in_range("exposure.drift_step", x.drift_step, 0.0, 0.05, "")?;
    in_range("exposure.drift_memory", x.drift_memory, 0.0, 0.999, "")?;
    in_range(
        "exposure.white_balance_step",
        x.white_balance_step,
        0.0,
        0.05,
        "",
    )?;
    in_range("blur.exposure_ms", file.blur.exposure_ms, 0.0, 33.0, " ms")?;
    in_range(
        "compression.jpeg_quality",
        f64::from(file.compression.jpeg_quality),
        0.0,
        100.0,
        " (0 for raw frames)",
    )?;
    in_range("shadows.strength", file.shadows.strength, 0.0, 1.0, "")?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ideal_preset_is_every_default_and_the_realistic_one_differs() {
        let ideal = Rig::ideal();
        assert_eq!(ideal.mount, Mount::default());
        assert_eq!(ideal.clock, Clock::default());
        assert_eq!(ideal.encoders, Encoders::default());
        assert_eq!(ideal.exposure, Exposure::default());
        assert_eq!(ideal.blur, Blur::default());
        assert_eq!(ideal.compression, Compression::default());
        assert_eq!(ideal.shadows, Shadows::default());
        assert_eq!(ideal.operator.judges_view_by, JudgedBy::Model);
        assert_eq!(Rig::realistic().operator.judges_view_by, JudgedBy::Camera);
        // An empty file is the ideal rig under another name.
        let empty = Rig::from_toml("empty", "").unwrap();
        assert_eq!(
            (empty.mount, empty.clock),
            (ideal.mount.clone(), ideal.clock.clone())
        );
        assert_eq!(ideal.name(), "ideal");
        assert_eq!(ideal.sha256(), sha256_hex(IDEAL_TOML.as_bytes()));
        let realistic = Rig::realistic();
        assert_ne!(realistic.mount, ideal.mount);
        assert_ne!(realistic.clock, ideal.clock);
        assert_ne!(realistic.sha256(), ideal.sha256());
        assert_eq!(Rig::named_or_file("realistic").unwrap(), realistic);
        assert_eq!(Rig::default(), ideal);
    }

    #[test]
    fn the_realistic_mount_is_a_few_millimetres_and_a_fraction_of_a_degree_off() {
        let m = Rig::realistic().mount;
        assert!(m.offset_xyz_m.iter().all(|v| v.abs() <= 0.01), "{m:?}");
        assert!(m.offset_xyz_m.iter().any(|v| v.abs() >= 0.001), "{m:?}");
        assert!(m.offset_rpy_deg.iter().all(|v| v.abs() < 1.0), "{m:?}");
        assert!(m.offset_rpy_deg.iter().any(|v| *v != 0.0), "{m:?}");
    }

    #[test]
    fn the_true_camera_carries_the_offsets_and_the_nominal_one_is_kept_without() {
        let zed = CameraModel::zed().unwrap();
        assert_eq!(Rig::ideal().true_camera(&zed), zed);
        let rig = Rig::from_toml(
            "offset",
            "[mount]\noffset_xyz_m = [0.02, -0.01, 0.0]\noffset_rpy_deg = [0.0, 2.0, -1.0]\n",
        )
        .unwrap();
        let moved = rig.true_camera(&zed);
        assert!((moved.mount_xyz[0] - zed.mount_xyz[0] - 0.02).abs() < 1e-12);
        assert!((moved.mount_xyz[1] - zed.mount_xyz[1] + 0.01).abs() < 1e-12);
        assert!(
            (moved.mount_pitch_down_rad - zed.mount_pitch_down_rad - 2f64.to_radians()).abs()
                < 1e-12
        );
        assert!((moved.mount_yaw_left_rad + 1f64.to_radians()).abs() < 1e-12);
        assert_eq!((moved.fx, moved.width), (zed.fx, zed.width));
        // Written as a camera file, it reads back as itself.
        let text = moved.to_toml().unwrap();
        assert_eq!(CameraModel::from_toml(&text).unwrap(), moved);
    }

    #[test]
    fn bad_rigs_name_the_key_and_its_range() {
        for (text, words) in [
            (
                "[clock]\njoint_latency_ms = 250.0\n",
                &["clock.joint_latency_ms", "250", "0 to 100"][..],
            ),
            (
                "[mount]\noffset_xyz_m = [0.0, 0.05, 0.0]\n",
                &["mount.offset_xyz_m (y)", "-0.03 to 0.03"],
            ),
            (
                "[mount]\noffset_rpy_deg = [0.0, 0.0, -4.0]\n",
                &["offset_rpy_deg (yaw)", "-3 to 3"],
            ),
            (
                "[clock]\npairing_slop_ms = 0.0\n",
                &["pairing_slop_ms", "1 to 100"],
            ),
            (
                "[compression]\njpeg_quality = 101\n",
                &["jpeg_quality", "0 to 100"],
            ),
            ("[shadows]\nstrength = nan\n", &["shadows.strength"]),
            (
                "[exposure]\nsession_gain = [1.2, 0.9]\n",
                &["session_gain", "low at most high"],
            ),
            (
                "[clock]\njoint_latncy_ms = 4.0\n",
                &["joint_latncy_ms", "joint_latency_ms"],
            ),
            ("[lens]\nfocus = 1.0\n", &["lens"]),
            (
                "[operator]\njudges_view_by = \"eyes\"\n",
                &["judges_view_by", "model", "camera"],
            ),
        ] {
            let err = Rig::from_toml("test.toml", text).unwrap_err().to_string();
            assert!(err.contains("test.toml"), "{err}");
            for word in words {
                assert!(err.contains(word), "{word}: {err}");
            }
        }
    }

    #[test]
    fn a_missing_file_is_an_error_naming_it_and_the_presets() {
        let err = Rig::named_or_file("/nonexistent/rig.toml")
            .unwrap_err()
            .to_string();
        for word in ["/nonexistent/rig.toml", "ideal", "realistic", "cannot open"] {
            assert!(err.contains(word), "{word}: {err}");
        }
    }
}
