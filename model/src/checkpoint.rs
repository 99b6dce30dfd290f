//! A trained network and what it needs to run: weights in safetensors
//! (`NAME.safetensors`) and a JSON description beside them (`NAME.json`).

use std::path::{Path, PathBuf};

use tch::{Device, Kind, Tensor, nn};

use crate::config::CheckpointInfo;
use crate::data::Normaliser;
use crate::error::{Error, Result};
use crate::net::SelfNet;

/// A network with its variables, input statistics and provenance.
#[derive(Debug)]
pub struct Model {
    /// The variables (backbone names as torchvision's).
    pub vs: nn::VarStore,
    /// The network.
    pub net: SelfNet,
    /// What the weights are.
    pub info: CheckpointInfo,
}

/// The description file beside a weights file.
#[must_use]
pub fn info_path(weights: &Path) -> PathBuf {
    weights.with_extension("json")
}

impl Model {
    /// A freshly initialised network (seeded) on `device`.
    #[must_use]
    pub fn new(info: CheckpointInfo, device: Device, seed: u64) -> Self {
        // libtorch's generator is global: seeding and drawing the initial
        // weights must not interleave with another model's.
        static INIT: std::sync::Mutex<()> = std::sync::Mutex::new(());
        let _guard = INIT
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        tch::manual_seed(seed as i64);
        let vs = nn::VarStore::new(device);
        let net = SelfNet::new(&vs.root(), info.arch, info.image_channels());
        Self { vs, net, info }
    }

    /// The proprioception statistics the network expects.
    #[must_use]
    pub fn normaliser(&self) -> Normaliser {
        Normaliser {
            mean: self.info.proprio_mean.clone(),
            std: self.info.proprio_std.clone(),
            proprio_mask: self.info.train.proprio_mask,
        }
    }

    /// Writes `path` (`.safetensors`) and its `.json`, each atomically.
    ///
    /// # Errors
    /// A file cannot be written.
    pub fn save(&self, path: &Path) -> Result<()> {
        // tch picks the format from the extension: stage as
        // NAME.partial.safetensors, then rename into place.
        let staged = path.with_extension("partial.safetensors");
        self.vs.save(&staged)?;
        std::fs::rename(&staged, path).map_err(|e| Error::io("saving the checkpoint", path, e))?;
        let json = serde_json::to_vec_pretty(&self.info)
            .map_err(|e| Error::InvalidArgument(e.to_string()))?;
        let info = info_path(path);
        let staged = info.with_extension("json.partial");
        std::fs::write(&staged, json)
            .map_err(|e| Error::io("saving the checkpoint", &staged, e))?;
        std::fs::rename(&staged, &info).map_err(|e| Error::io("saving the checkpoint", &info, e))
    }

    /// Loads a checkpoint written by [`Model::save`] (the `.safetensors`
    /// path, or a run directory holding `best.safetensors`).
    ///
    /// # Errors
    /// Missing, damaged or mismatched files.
    pub fn load(path: &Path, device: Device) -> Result<Self> {
        let path = if path.is_dir() {
            path.join("best.safetensors")
        } else {
            path.to_owned()
        };
        let info_file = info_path(&path);
        let text = std::fs::read(&info_file).map_err(|e| Error::Checkpoint {
            problem: format!(
                "cannot read the checkpoint's description ({e}); a checkpoint is NAME.safetensors with NAME.json beside it, as `selfsense train` writes"
            ),
            path: info_file.clone(),
        })?;
        let info: CheckpointInfo =
            serde_json::from_slice(&text).map_err(|e| Error::Checkpoint {
                problem: format!("the checkpoint's description does not parse ({e})"),
                path: info_file.clone(),
            })?;
        let mut model = Self::new(info, device, 0);
        model.vs.load(&path).map_err(|e| Error::Checkpoint {
            problem: format!(
                "the weights do not fit a {} network ({e}); was it trained with another --arch?",
                model.info.arch.name()
            ),
            path: path.clone(),
        })?;
        Ok(model)
    }

    /// Copies torchvision ResNet18 weights (safetensors, torchvision's names)
    /// into the backbone; `fc` is taken only when its shape fits (ImageNet's
    /// 1000-class `fc` does not, so it keeps its initialisation). Returns how
    /// many tensors were copied.
    ///
    /// # Errors
    /// The file cannot be read, or it holds no backbone tensor we know.
    pub fn load_backbone(&mut self, path: &Path) -> Result<usize> {
        let tensors = Tensor::read_safetensors(path).map_err(|e| Error::Checkpoint {
            problem: format!("cannot read the weights ({e})"),
            path: path.to_owned(),
        })?;
        let mut vars = self.vs.variables();
        let mut copied = 0;
        tch::no_grad(|| -> Result<()> {
            for (name, value) in &tensors {
                let Some(var) = vars.get_mut(name) else {
                    continue;
                };
                if var.size() != value.size() {
                    if name.starts_with("fc.") {
                        continue;
                    }
                    // RGB filters into a network that also sees the
                    // proprioception's mask: the mask's filters start at 0.
                    let (ours, theirs) = (var.size(), value.size());
                    if name == "conv1.weight"
                        && ours.len() == 4
                        && theirs.len() == 4
                        && ours[1] == 4
                        && theirs[1] == 3
                        && ours[0] == theirs[0]
                        && ours[2..] == theirs[2..]
                    {
                        let _ = var.zero_();
                        var.narrow(1, 0, 3).copy_(&value.to_kind(Kind::Float));
                        copied += 1;
                        continue;
                    }
                    return Err(Error::Checkpoint {
                        problem: format!(
                            "{name} has shape {:?} there and {:?} here; give torchvision resnet18 weights",
                            value.size(),
                            var.size()
                        ),
                        path: path.to_owned(),
                    });
                }
                var.copy_(&value.to_kind(Kind::Float));
                copied += 1;
            }
            Ok(())
        })?;
        if copied == 0 {
            return Err(Error::Checkpoint {
                problem: "no tensor has a torchvision resnet18 name (conv1.weight, layer1.0.conv1.weight, …)".to_owned(),
                path: path.to_owned(),
            });
        }
        Ok(copied)
    }

    /// Class probabilities `[N, 2]` (0 environment, 1 self), evaluation mode.
    pub fn probabilities(&self, images: &Tensor, proprio: &Tensor) -> Tensor {
        tch::no_grad(|| {
            self.net
                .forward_t(images, proprio, false)
                .softmax(-1, Kind::Float)
        })
    }
}
