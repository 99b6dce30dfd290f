//! Continuing a stopped experiment (`experiment --resume`).
//!
//! Every run an experiment scores leaves `scores.json` beside its log: what
//! it measured, with the settings and the dataset it was trained with. A
//! resumed experiment reads a finished run's figures back from that file
//! instead of training it again, and trains afresh any run that had started
//! but not finished, after moving what it had written aside. Each run is
//! seeded and starts from nothing, so a resumed experiment gives the
//! figures an uninterrupted one gives.

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::config::TrainConfig;
use crate::error::{Error, Result};

/// The file a scored run leaves.
pub const SCORES_FILE: &str = "scores.json";

/// The format of [`SCORES_FILE`].
const FORMAT: u32 = 1;

/// What a scored run's [`SCORES_FILE`] holds.
#[derive(Debug, Serialize, Deserialize)]
struct Finished<T> {
    format: u32,
    /// The run's settings.
    config: TrainConfig,
    /// SHA-256 of the dataset's `manifest.json`.
    dataset_sha256: String,
    /// The backbone's starting weights, when not random.
    pretrained: Option<PathBuf>,
    /// What the experiment measured of it.
    scores: T,
}

/// Reads finished runs back (with `--resume`) and records each run scored.
#[derive(Debug)]
pub struct Resume {
    enabled: bool,
    dataset_sha256: String,
    pretrained: Option<PathBuf>,
    /// Runs read back instead of trained.
    pub reused: usize,
    /// Started runs moved aside and trained again.
    pub restarted: Vec<PathBuf>,
}

impl Resume {
    /// For an experiment on `dataset` whose runs start from `pretrained`;
    /// `enabled` reads finished runs back.
    ///
    /// # Errors
    /// The dataset's manifest cannot be read.
    pub fn new(dataset: &Path, pretrained: Option<&Path>, enabled: bool) -> Result<Self> {
        let manifest = dataset.join("manifest.json");
        let bytes = std::fs::read(&manifest)
            .map_err(|e| Error::io("reading the dataset's manifest", &manifest, e))?;
        Ok(Self {
            enabled,
            dataset_sha256: selfsense_body::setup::sha256_hex(&bytes),
            pretrained: pretrained.map(Path::to_path_buf),
            reused: 0,
            restarted: Vec::new(),
        })
    }

    /// The figures of the run of `config` in `run_dir` when it finished
    /// earlier (with `--resume`); `None` when it is to be trained, with
    /// whatever an unfinished run had left there moved to
    /// `run_dir.interrupted` (or `.interrupted-2`, …).
    ///
    /// # Errors
    /// The directory holds a finished run of other settings or of another
    /// dataset, its scores cannot be read, or the move fails.
    pub fn finished<T: DeserializeOwned>(
        &mut self,
        run_dir: &Path,
        config: &TrainConfig,
    ) -> Result<Option<T>> {
        if !self.enabled || !run_dir.exists() {
            return Ok(None);
        }
        let path = run_dir.join(SCORES_FILE);
        if path.is_file() {
            let text = std::fs::read_to_string(&path)
                .map_err(|e| Error::io("reading a run's scores", &path, e))?;
            let finished: Finished<T> = serde_json::from_str(&text).map_err(|e| {
                Error::InvalidArgument(format!(
                    "{} is not a run's scores ({e}); remove {} to train that run again",
                    path.display(),
                    run_dir.display()
                ))
            })?;
            let same = finished.format == FORMAT
                && finished.config == *config
                && finished.dataset_sha256 == self.dataset_sha256
                && finished.pretrained == self.pretrained;
            if !same {
                return Err(Error::InvalidArgument(format!(
                    "{} holds a run of other settings or another dataset; --resume continues the same experiment only: give a new -o, or remove {} to train it again",
                    run_dir.display(),
                    run_dir.display()
                )));
            }
            self.reused += 1;
            return Ok(Some(finished.scores));
        }
        let aside = free_name(run_dir)?;
        std::fs::rename(run_dir, &aside)
            .map_err(|e| Error::io("moving an unfinished run aside", run_dir, e))?;
        self.restarted.push(aside);
        Ok(None)
    }

    /// Records what the run of `config` in `run_dir` measured, for a later
    /// `--resume` (written whole, then renamed into place).
    ///
    /// # Errors
    /// The file cannot be written.
    pub fn record<T: Serialize>(
        &self,
        run_dir: &Path,
        config: &TrainConfig,
        scores: &T,
    ) -> Result<()> {
        let finished = Finished {
            format: FORMAT,
            config: config.clone(),
            dataset_sha256: self.dataset_sha256.clone(),
            pretrained: self.pretrained.clone(),
            scores,
        };
        let json = serde_json::to_vec_pretty(&finished)
            .map_err(|e| Error::InvalidArgument(format!("a run's scores do not serialise: {e}")))?;
        let path = run_dir.join(SCORES_FILE);
        let partial = run_dir.join(format!("{SCORES_FILE}.partial"));
        std::fs::write(&partial, json)
            .map_err(|e| Error::io("writing a run's scores", &partial, e))?;
        std::fs::rename(&partial, &path).map_err(|e| Error::io("writing a run's scores", &path, e))
    }
}

/// `dir.interrupted`, or the first of `dir.interrupted-2`, `-3`, … that
/// does not exist.
fn free_name(dir: &Path) -> Result<PathBuf> {
    let name = dir
        .file_name()
        .map_or_else(|| "run".into(), |n| n.to_string_lossy().into_owned());
    for k in 1..=1000u32 {
        let candidate = if k == 1 {
            dir.with_file_name(format!("{name}.interrupted"))
        } else {
            dir.with_file_name(format!("{name}.interrupted-{k}"))
        };
        if !candidate.exists() {
            return Ok(candidate);
        }
    }
    Err(Error::InvalidArgument(format!(
        "{} has a thousand interrupted runs beside it; remove them, then resume again",
        dir.display()
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dataset(dir: &Path, manifest: &str) -> PathBuf {
        let d = dir.join("dataset");
        std::fs::create_dir_all(&d).expect("a dataset directory");
        std::fs::write(d.join("manifest.json"), manifest).expect("a manifest");
        d
    }

    fn scratch(name: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("selfsense-resume-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("a scratch directory");
        dir
    }

    #[test]
    fn a_finished_run_is_read_back_and_an_unfinished_one_moved_aside() {
        let dir = scratch("finished");
        let data = dataset(&dir, "{\"format\": 2}");
        let config = TrainConfig::default();
        let run = dir.join("run/group1");
        std::fs::create_dir_all(&run).expect("a run directory");
        let mut resume = Resume::new(&data, None, true).expect("resume");
        resume
            .record(&run, &config, &vec![1u8, 2, 3])
            .expect("recorded");
        assert_eq!(
            resume.finished::<Vec<u8>>(&run, &config).expect("read"),
            Some(vec![1, 2, 3])
        );
        assert_eq!(resume.reused, 1);

        // Another seed is another run: refused, never mixed in.
        let other = TrainConfig {
            seed: 99,
            ..config.clone()
        };
        let err = resume
            .finished::<Vec<u8>>(&run, &other)
            .expect_err("other settings");
        assert!(err.to_string().contains("other settings"), "{err}");
        // So is the same run on a changed dataset.
        let changed = dataset(&dir.join("b"), "{\"format\": 1}");
        let mut on_changed = Resume::new(&changed, None, true).expect("resume");
        assert!(on_changed.finished::<Vec<u8>>(&run, &config).is_err());

        // A run that had started: moved aside, nothing removed.
        let started = dir.join("run/group2");
        std::fs::create_dir_all(&started).expect("a run directory");
        std::fs::write(started.join("train.jsonl"), "{}\n").expect("a log");
        assert_eq!(
            resume
                .finished::<Vec<u8>>(&started, &config)
                .expect("moved"),
            None
        );
        assert!(!started.exists());
        let aside = dir.join("run/group2.interrupted");
        assert_eq!(
            std::fs::read_to_string(aside.join("train.jsonl")).expect("kept"),
            "{}\n"
        );
        std::fs::create_dir_all(&started).expect("again");
        assert_eq!(
            resume
                .finished::<Vec<u8>>(&started, &config)
                .expect("moved"),
            None
        );
        assert!(dir.join("run/group2.interrupted-2").is_dir());
        assert_eq!(resume.restarted.len(), 2);

        // Without --resume nothing is read or moved.
        let mut off = Resume::new(&data, None, false).expect("resume");
        assert_eq!(off.finished::<Vec<u8>>(&run, &config).expect("off"), None);
        assert!(run.join(SCORES_FILE).is_file());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
