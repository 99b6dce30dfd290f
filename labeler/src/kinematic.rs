//! The kinematic rule: whether a proprioception vector puts the arms in
//! view of a dataset session's camera, by the automatic labeller's own
//! decision ([`crate::auto`]: the arms' and grippers' coverage of the
//! image, rendered at the default probe width, at least the default
//! coverage threshold). A baseline that reads no pixel: it is right on a
//! confounding item exactly when the item's label follows from its
//! proprioception.
//!
//! ```no_run
//! use selfsense_labeler::dataset::DatasetReader;
//! use selfsense_labeler::kinematic::KinematicRule;
//! # fn main() -> Result<(), selfsense_labeler::Error> {
//! let reader = DatasetReader::open(std::path::Path::new("dataset"))?;
//! let manifest = reader.manifest();
//! let mut rule = KinematicRule::for_dataset(&reader, None)?;
//! let item = &manifest.items[0];
//! let session = manifest.samples[item.proprio].session;
//! println!("{}", rule.self_in_view(session, reader.proprio(item.proprio))?);
//! # Ok(()) }
//! ```

use std::collections::BTreeMap;
use std::path::PathBuf;

use selfsense_body::Setup;
use selfsense_recorder::topics::BAXTER_JOINT_NAMES;

use crate::auto::{ArmCoverage, AutoConfig};
use crate::dataset::{CameraIntrinsics, DatasetReader, Manifest};
use crate::error::{Error, Result};
use crate::proprio::{PROPRIO_LEN, Proprio};

/// The automatic labeller's decision on any proprioception, for the
/// cameras of a dataset's sessions.
pub struct KinematicRule {
    setup: Setup,
    /// Each session's file and camera, from the manifest.
    sessions: Vec<(PathBuf, Option<CameraIntrinsics>)>,
    /// The sessions' renderers, made on first use.
    coverage: BTreeMap<usize, ArmCoverage>,
    config: AutoConfig,
}

impl KinematicRule {
    /// The rule for the sessions of `manifest`, with `setup`'s robot and
    /// camera mount (the built-in Baxter and ZED when `None`) and the
    /// automatic labeller's default probe width and coverage threshold.
    ///
    /// # Errors
    /// The built-in robot description does not load.
    pub fn new(manifest: &Manifest, setup: Option<&Setup>) -> Result<Self> {
        let setup = match setup {
            Some(setup) => setup.clone(),
            None => Setup::built_in()?,
        };
        Ok(Self {
            setup,
            sessions: manifest
                .sessions
                .iter()
                .map(|s| (s.path.clone(), s.camera))
                .collect(),
            coverage: BTreeMap::new(),
            config: AutoConfig::default(),
        })
    }

    /// The rule for the dataset `reader` reads, as [`Self::new`], with its
    /// sessions' paths resolved against the dataset's directory
    /// ([`DatasetReader::session_path`]).
    ///
    /// # Errors
    /// The built-in robot description does not load.
    pub fn for_dataset(reader: &DatasetReader, setup: Option<&Setup>) -> Result<Self> {
        let mut rule = Self::new(reader.manifest(), setup)?;
        for ((path, _), entry) in rule.sessions.iter_mut().zip(&reader.manifest().sessions) {
            *path = reader.session_path(entry);
        }
        Ok(rule)
    }

    /// The rule with the arms' collision shapes grown by `arm_margin_m`
    /// metres, as `selfsense label --auto --arm-margin` grows them
    /// ([`AutoConfig::arm_margin_m`]).
    ///
    /// # Errors
    /// The margin is not from 0 to [`crate::auto::MAX_ARM_MARGIN_M`].
    pub fn with_arm_margin(mut self, arm_margin_m: f64) -> Result<Self> {
        let config = AutoConfig {
            arm_margin_m,
            ..self.config
        };
        config.validate()?;
        self.config = config;
        self.coverage.clear();
        Ok(self)
    }

    /// Whether `proprio` (the 51 values of [`crate::proprio::Proprio`]; its
    /// 17 joint positions are used) puts the arms in view in the camera of
    /// session `session` (an index into the manifest's sessions): what
    /// `selfsense label --auto` would label a sample of that pose, from
    /// the positions as the dataset stores them (`f32`).
    ///
    /// # Errors
    /// `session` is not one of the manifest's; `proprio` is not 51 values;
    /// the manifest has no camera for the session (a dataset built before
    /// the cameras were recorded, or a session without camera info); the
    /// camera cannot be used, or its mount is not on the robot.
    pub fn self_in_view(&mut self, session: usize, proprio: &[f32]) -> Result<bool> {
        let proprio = Proprio::from_slice(proprio).map_err(|n| {
            Error::InvalidArgument(format!(
                "a proprioception vector has {PROPRIO_LEN} values, not {n}"
            ))
        })?;
        let coverage = match self.coverage.entry(session) {
            std::collections::btree_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::btree_map::Entry::Vacant(e) => {
                let (path, camera) = self.sessions.get(session).ok_or_else(|| {
                    Error::InvalidArgument(format!(
                        "session {session} is not in the dataset, which has {} sessions",
                        self.sessions.len()
                    ))
                })?;
                let camera = camera.ok_or_else(|| Error::Unlabellable {
                    problem: "the dataset's manifest has no camera model for this session, which the kinematic rule projects the arms with; rebuild the dataset with this selfsense (`selfsense dataset`), from sessions that record camera info".to_owned(),
                    path: path.clone(),
                })?;
                e.insert(ArmCoverage::new(
                    &self.setup,
                    &camera.to_camera_info(),
                    &self.config,
                )?)
            }
        };
        let positions = proprio.positions();
        let named = BAXTER_JOINT_NAMES.iter().copied().zip(positions);
        Ok(coverage.measure(named)?.image_self)
    }
}
