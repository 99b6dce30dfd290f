//! A set-up: which robot and which camera (with its mount), loaded from
//! files or built in, and where each came from — the file and the SHA-256
//! of its bytes — so that what was computed with them (the simulator's
//! ground truth, automatic labels, arm masks) can say so.
//!
//! Robot files are our TOML (as `assets/robot/baxter.toml`) or a URDF
//! ([`crate::urdf`]): `.urdf` and `.xml` files are read as URDF, `.toml`
//! as TOML, any other by their first character (`<`: URDF). Camera files
//! are [`CameraModel`]'s TOML (as `assets/camera/zed.toml`).

use std::io::Read as _;
use std::path::Path;

use serde::{Deserialize, Serialize};
use sha2::{Digest as _, Sha256};

use crate::camera::CameraModel;
use crate::error::{Error, Result};
use crate::robot::RobotModel;

/// The largest description file read, bytes: Baxter's URDF is about 50 kB.
pub const MAX_DESCRIPTION_BYTES: u64 = 16 * 1024 * 1024;

/// Where one description came from.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Origin {
    /// The file as given, or `built-in assets/…` for a description compiled in.
    pub file: String,
    /// SHA-256 of the file's bytes, lower-case hex.
    pub sha256: String,
}

impl Origin {
    /// The description compiled in from `asset` (a path under `assets/`).
    #[must_use]
    pub fn built_in(asset: &str, text: &str) -> Self {
        Self {
            file: format!("built-in {asset}"),
            sha256: sha256_hex(text.as_bytes()),
        }
    }

    /// Whether it is compiled in rather than read from a file.
    #[must_use]
    pub fn is_built_in(&self) -> bool {
        self.file.starts_with("built-in ")
    }

    /// The first 12 hex digits of the digest, for reports.
    #[must_use]
    pub fn short_sha256(&self) -> &str {
        self.sha256.get(..12).unwrap_or(&self.sha256)
    }
}

impl std::fmt::Display for Origin {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} (sha256 {})", self.file, self.short_sha256())
    }
}

/// Where a set-up's robot and camera came from.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct SetupOrigin {
    /// The robot description.
    pub robot: Origin,
    /// The camera model and mount.
    pub camera: Origin,
}

/// A robot and the camera mounted on it.
#[derive(Debug, Clone)]
pub struct Setup {
    /// The robot.
    pub robot: RobotModel,
    /// The camera, at its own resolution (scale it to an image's).
    pub camera: CameraModel,
    /// Where both came from.
    pub origin: SetupOrigin,
    /// Approximations made reading the robot (a URDF's mesh-only links).
    pub warnings: Vec<String>,
}

/// SHA-256 of `bytes`, lower-case hex.
#[must_use]
pub fn sha256_hex(bytes: &[u8]) -> String {
    use std::fmt::Write as _;
    Sha256::digest(bytes)
        .iter()
        .fold(String::with_capacity(64), |mut s, b| {
            let _ = write!(s, "{b:02x}");
            s
        })
}

/// The text of a description file, at most [`MAX_DESCRIPTION_BYTES`].
fn read_text(what: &str, path: &Path) -> Result<String> {
    let fail = |problem: String| Error::Asset {
        name: what.to_owned(),
        problem: format!("{problem}: {}", path.display()),
    };
    let file =
        std::fs::File::open(path).map_err(|e| fail(format!("cannot open the file ({e})")))?;
    let mut bytes = Vec::new();
    file.take(MAX_DESCRIPTION_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| fail(format!("cannot read the file ({e})")))?;
    if bytes.len() as u64 > MAX_DESCRIPTION_BYTES {
        return Err(fail(format!(
            "the file is larger than {} MiB, which no description is; check that it is the right file",
            MAX_DESCRIPTION_BYTES / (1024 * 1024)
        )));
    }
    String::from_utf8(bytes).map_err(|_| fail("the file is not UTF-8 text".to_owned()))
}

/// Puts the file's path at the end of a description's error.
fn in_file(e: Error, path: &Path) -> Error {
    match e {
        Error::Asset { name, problem } => Error::Asset {
            name,
            problem: format!("{problem}; fix the file: {}", path.display()),
        },
    }
}

/// Whether `path` holds a URDF rather than our TOML: by extension, else by
/// the first character.
fn is_urdf(path: &Path, text: &str) -> bool {
    match path.extension().and_then(|e| e.to_str()) {
        Some(e) if e.eq_ignore_ascii_case("urdf") || e.eq_ignore_ascii_case("xml") => true,
        Some(e) if e.eq_ignore_ascii_case("toml") => false,
        _ => text.trim_start().starts_with('<'),
    }
}

/// Reads a robot description file (TOML or URDF); returns it, its origin
/// and the approximations made.
pub fn load_robot(path: &Path) -> Result<(RobotModel, Origin, Vec<String>)> {
    let text = read_text("robot description", path)?;
    let (model, warnings) = if is_urdf(path, &text) {
        let urdf = crate::urdf::parse(&text).map_err(|e| in_file(e, path))?;
        (urdf.model, urdf.warnings)
    } else {
        (
            RobotModel::from_toml(&text).map_err(|e| in_file(e, path))?,
            Vec::new(),
        )
    };
    let origin = Origin {
        file: path.display().to_string(),
        sha256: sha256_hex(text.as_bytes()),
    };
    Ok((model, origin, warnings))
}

/// Reads a camera file; returns it and its origin.
pub fn load_camera(path: &Path) -> Result<(CameraModel, Origin)> {
    let text = read_text("camera description", path)?;
    let camera = CameraModel::from_toml(&text).map_err(|e| in_file(e, path))?;
    let origin = Origin {
        file: path.display().to_string(),
        sha256: sha256_hex(text.as_bytes()),
    };
    Ok((camera, origin))
}

impl Setup {
    /// Baxter with the ZED on its head, both compiled in.
    pub fn built_in() -> Result<Self> {
        Self::load(None, None)
    }

    /// The robot from `robot` and the camera from `camera`, each the
    /// built-in one when `None`; the camera's mount link must be a link of
    /// the robot.
    pub fn load(robot: Option<&Path>, camera: Option<&Path>) -> Result<Self> {
        let (robot_model, robot_origin, warnings) = match robot {
            Some(path) => load_robot(path)?,
            None => (
                RobotModel::baxter()?,
                Origin::built_in("assets/robot/baxter.toml", RobotModel::baxter_toml()),
                Vec::new(),
            ),
        };
        let (camera_model, camera_origin) = match camera {
            Some(path) => load_camera(path)?,
            None => (
                CameraModel::zed()?,
                Origin::built_in("assets/camera/zed.toml", CameraModel::zed_toml()),
            ),
        };
        if robot_model.link(&camera_model.mount_parent).is_none() {
            return Err(Error::Asset {
                name: "camera description".to_owned(),
                problem: format!(
                    "the camera is mounted on link {:?}, which the robot {:?} ({}) does not have; name one of its links in mount_parent: {}",
                    camera_model.mount_parent,
                    robot_model.name(),
                    robot_origin.file,
                    camera_origin.file
                ),
            });
        }
        Ok(Self {
            robot: robot_model,
            camera: camera_model,
            origin: SetupOrigin {
                robot: robot_origin,
                camera: camera_origin,
            },
            warnings,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Eye;
    use crate::rng::Rng;

    /// A URDF of Baxter: Rethink's own `baxter.urdf` when
    /// `SELFSENSE_REFERENCE_URDF` names it, else the one the test suite's
    /// independent writer (`tests/python/baxter_urdf.py`, Python's TOML
    /// parser and XML emitter) makes from our TOML's figures.
    fn reference_urdf(dir: &Path) -> std::path::PathBuf {
        if let Some(path) = std::env::var_os("SELFSENSE_REFERENCE_URDF") {
            return std::path::PathBuf::from(path);
        }
        let python = std::env::var_os("SELFSENSE_PYTHON")
            .expect("SELFSENSE_PYTHON names the project's Python (source scripts/env.sh)");
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let out = dir.join("baxter.urdf");
        let status = std::process::Command::new(python)
            .arg(root.join("tests/python/baxter_urdf.py"))
            .arg(root.join("assets/robot/baxter.toml"))
            .arg(&out)
            .status()
            .expect("the URDF writer runs");
        assert!(status.success(), "the URDF writer failed");
        out
    }

    /// The URDF read directly and our TOML put every link they share at the
    /// same place in the camera's frame, for seeded joint vectors.
    #[test]
    fn baxters_urdf_and_our_toml_have_the_same_kinematics() {
        let from_toml = Setup::built_in().unwrap();
        let dir = std::env::temp_dir().join(format!("selfsense-urdf-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (urdf, origin, warnings) = load_robot(&reference_urdf(&dir)).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(origin.sha256.len(), 64);
        assert!(warnings.is_empty(), "{warnings:?}");
        let toml = &from_toml.robot;
        let camera = &from_toml.camera;
        // Every arm and head joint of the TOML is in the URDF, with its limits.
        let moving: Vec<&str> = toml
            .joints()
            .iter()
            .filter(|j| j.kind != crate::robot::JointKind::Fixed)
            .map(|j| j.name.as_str())
            .filter(|n| !n.contains("finger"))
            .collect();
        assert_eq!(moving.len(), 15, "{moving:?}");
        for name in &moving {
            let a = &toml.joints()[toml.joint(name).unwrap()];
            let b = &urdf.joints()[urdf.joint(name).unwrap()];
            assert!(
                (a.lower - b.lower).abs() < 1e-6 && (a.upper - b.upper).abs() < 1e-6,
                "{name}"
            );
        }
        // Every link both describe, but the grippers: our TOML's come from
        // the electric gripper's description (rethink_ee_description),
        // which baxter.urdf does not include.
        let shared: Vec<&str> = toml
            .links()
            .iter()
            .map(|l| l.name.as_str())
            .filter(|n| urdf.link(n).is_some() && !n.contains("gripper"))
            .collect();
        assert_eq!(shared.len(), 25, "{shared:?}");
        let mut rng = Rng::new(7, 0x0DF);
        for _ in 0..5 {
            let mut qa = toml.zero_positions();
            let mut qb = urdf.zero_positions();
            for name in &moving {
                let j = &toml.joints()[toml.joint(name).unwrap()];
                let q = rng.range(j.lower, j.upper);
                qa[toml.joint(name).unwrap()] = q;
                qb[urdf.joint(name).unwrap()] = q;
            }
            let (pa, pb) = (toml.forward(&qa), urdf.forward(&qb));
            let camera_from_a = camera
                .base_from_eye(toml, &pa, Eye::Left)
                .unwrap()
                .inverse();
            let camera_from_b = camera
                .base_from_eye(&urdf, &pb, Eye::Left)
                .unwrap()
                .inverse();
            for name in &shared {
                let a = camera_from_a.transform_point(pa[toml.link(name).unwrap()].translation);
                let b = camera_from_b.transform_point(pb[urdf.link(name).unwrap()].translation);
                assert!((a - b).length() < 1e-6, "{name}: {a:?} vs {b:?}");
            }
        }
        // The URDF's arm shapes load: its collision cylinders, each arm link drawn.
        for name in ["left_upper_shoulder", "right_lower_elbow", "left_hand"] {
            let link = &urdf.links()[urdf.link(name).unwrap()];
            assert!(!link.shapes.is_empty(), "{name} has no shapes");
            let ours = &toml.links()[toml.link(name).unwrap()];
            assert_eq!(link.shapes[0].geometry, ours.shapes[0].geometry, "{name}");
            assert_eq!(link.shapes[0].part, ours.shapes[0].part, "{name}");
        }
        // Nothing outside the arms is drawn (the last two are in Rethink's
        // file only).
        for name in ["torso", "head", "pedestal", "collision_head_link_1"] {
            if let Some(link) = urdf.link(name) {
                assert!(urdf.links()[link].shapes.is_empty(), "{name}");
            }
        }
    }

    #[test]
    fn missing_and_malformed_files_are_errors_naming_the_file() {
        let dir = std::env::temp_dir().join(format!("selfsense-setup-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let missing = dir.join("nowhere.toml");
        let err = Setup::load(Some(&missing), None).unwrap_err().to_string();
        assert!(
            err.contains("nowhere.toml") && err.contains("cannot open"),
            "{err}"
        );
        let malformed = dir.join("camera.toml");
        std::fs::write(&malformed, "width = [").unwrap();
        let err = Setup::load(None, Some(&malformed)).unwrap_err().to_string();
        assert!(err.ends_with(&malformed.display().to_string()), "{err}");
        let elsewhere = dir.join("elsewhere.toml");
        std::fs::write(
            &elsewhere,
            CameraModel::zed_toml().replace("mount_parent = \"head\"", "mount_parent = \"mast\""),
        )
        .unwrap();
        let err = Setup::load(None, Some(&elsewhere)).unwrap_err().to_string();
        assert!(
            err.contains("\"mast\"") && err.contains("elsewhere.toml"),
            "{err}"
        );
        let urdf = dir.join("bad.urdf");
        std::fs::write(&urdf, "<robot name='x'><link name='a'/><joint name='j' type='fixed'><parent link='a'/><child link='b'/></joint></robot>").unwrap();
        let err = Setup::load(Some(&urdf), None).unwrap_err().to_string();
        assert!(err.contains("\"b\"") && err.ends_with("bad.urdf"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_built_in_set_up_names_its_assets_and_their_digests() {
        let setup = Setup::built_in().unwrap();
        assert_eq!(setup.origin.robot.file, "built-in assets/robot/baxter.toml");
        assert!(setup.origin.camera.is_built_in());
        assert_eq!(
            setup.origin.camera.sha256,
            sha256_hex(CameraModel::zed_toml().as_bytes())
        );
        // The digest of "abc", as FIPS 180-2 gives it.
        assert_eq!(
            sha256_hex(b"abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }
}
