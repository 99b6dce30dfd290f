//! A trained network and what it needs to run: weights in safetensors
//! (`NAME.safetensors`) and a JSON description beside them (`NAME.json`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use tch::{Device, Kind, Tensor, nn};

use crate::config::{Arch, CheckpointInfo};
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

/// libtorch's generator is global: seeding and drawing the initial weights
/// of one network must not interleave with another's.
static INIT: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// The description file beside a weights file.
#[must_use]
pub fn info_path(weights: &Path) -> PathBuf {
    weights.with_extension("json")
}

impl Model {
    /// A freshly initialised network (seeded) on `device`.
    #[must_use]
    pub fn new(info: CheckpointInfo, device: Device, seed: u64) -> Self {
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
        normaliser_for(&self.info)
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
    /// path, or a run directory holding `best.safetensors`), checking it
    /// before any of it is used:
    ///
    /// * the description (`.json`): every field in range
    ///   ([`CheckpointInfo::validate`]);
    /// * the weights, read from the safetensors file itself (not through
    ///   tch's `VarStore::load`, whose copy broadcasts shapes and takes the
    ///   file's dtype): exactly the tensor names of the network the
    ///   description names (missing and unexpected both reported), exactly
    ///   its shapes, dtype F32, every value finite and every batch-norm
    ///   variance at least 0.
    ///
    /// # Errors
    /// Missing, damaged or mismatched files ([`Error::Checkpoint`]: what is
    /// wrong, with the tensor or field, what was expected and found and what
    /// to do, then the file).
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
        info.validate().map_err(|problem| Error::Checkpoint {
            problem: format!(
                "the checkpoint's description is out of range: {problem}; retrain or re-export the checkpoint"
            ),
            path: info_file.clone(),
        })?;
        let stored = read_header(&path)?;
        let model = Self::new(info, device, 0);
        let mut vars = model.vs.variables();
        let expected = vars
            .iter()
            .map(|(name, t)| (name.clone(), t.size()))
            .collect();
        check_layout(&model.info, &expected, &stored, &path)?;
        let tensors =
            Tensor::read_safetensors(&path).map_err(|e| damaged(&path, &e.to_string()))?;
        tch::no_grad(|| -> Result<()> {
            for (name, value) in &tensors {
                check_values(name, value, &path)?;
                let var = vars
                    .get_mut(name)
                    .filter(|var| var.size() == value.size() && value.kind() == Kind::Float)
                    .ok_or_else(|| {
                        damaged(
                            &path,
                            &format!("{name} is not as its header was a moment ago"),
                        )
                    })?;
                // Names, shapes and dtype were checked: an exact copy.
                var.f_copy_(value)?;
            }
            Ok(())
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

/// The proprioception statistics a network described by `info` expects.
pub(crate) fn normaliser_for(info: &CheckpointInfo) -> Normaliser {
    Normaliser {
        mean: info.proprio_mean.clone(),
        std: info.proprio_std.clone(),
        proprio_mask: info.train.proprio_mask,
        input: info.train.proprio_input,
        inputs: info.train.inputs,
    }
}

/// A tensor as the safetensors header describes it.
#[derive(Debug, Clone, PartialEq, Eq, serde::Deserialize)]
struct Stored {
    dtype: String,
    shape: Vec<i64>,
    data_offsets: [u64; 2],
}

/// A weights file that cannot be read as safetensors.
fn damaged(path: &Path, why: &str) -> Error {
    let why = why.lines().next().unwrap_or_default();
    Error::Checkpoint {
        problem: format!(
            "the weights are not a readable safetensors file ({why}); the file is truncated or damaged: copy or re-export it again, or retrain"
        ),
        path: path.to_owned(),
    }
}

/// The header of the safetensors file at `path` (names, dtypes, shapes),
/// read without reading the tensors; checks that the file is as long as
/// the header says.
fn read_header(path: &Path) -> Result<BTreeMap<String, Stored>> {
    use std::io::Read as _;
    // safetensors' own bound on a header.
    const MAX_HEADER_BYTES: u64 = 100_000_000;
    let mut file = std::fs::File::open(path).map_err(|e| Error::Checkpoint {
        problem: format!("cannot open the weights ({e}); a checkpoint is NAME.safetensors with NAME.json beside it, as `selfsense train` writes"),
        path: path.to_owned(),
    })?;
    let file_len = file
        .metadata()
        .map_err(|e| Error::io("reading the checkpoint", path, e))?
        .len();
    let mut len = [0u8; 8];
    file.read_exact(&mut len)
        .map_err(|_| damaged(path, &format!("{file_len} bytes, shorter than a header")))?;
    let header_len = u64::from_le_bytes(len);
    if header_len > MAX_HEADER_BYTES || header_len > file_len - 8 {
        return Err(damaged(
            path,
            &format!("its header would be {header_len} bytes, in a file of {file_len}"),
        ));
    }
    let mut header = vec![0u8; header_len as usize];
    file.read_exact(&mut header)
        .map_err(|e| Error::io("reading the checkpoint", path, e))?;
    let entries: BTreeMap<String, serde_json::Value> = serde_json::from_slice(&header)
        .map_err(|e| damaged(path, &format!("its header does not parse: {e}")))?;
    let mut stored = BTreeMap::new();
    let mut data_len = 0;
    for (name, entry) in entries {
        if name == "__metadata__" {
            continue;
        }
        let entry: Stored = serde_json::from_value(entry)
            .map_err(|e| damaged(path, &format!("{name} in its header: {e}")))?;
        data_len = data_len.max(entry.data_offsets[1]);
        stored.insert(name, entry);
    }
    let described = (8 + header_len).saturating_add(data_len);
    if described != file_len {
        return Err(damaged(
            path,
            &format!("its header describes {described} bytes, and the file has {file_len}"),
        ));
    }
    Ok(stored)
}

/// Names and shapes of a network's variables: `arch` with `channels` image planes.
fn layout(arch: Arch, channels: i64) -> BTreeMap<String, Vec<i64>> {
    // Building draws initial weights: not between another network's seeding and drawing.
    let _guard = INIT
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let vs = nn::VarStore::new(Device::Cpu);
    let _net = SelfNet::new(&vs.root(), arch, channels);
    vs.variables()
        .into_iter()
        .map(|(name, t)| (name, t.size()))
        .collect()
}

/// What a network is, for messages: "a paper network (3 image planes)".
fn network_name(arch: Arch, channels: i64) -> String {
    let mask = if channels == 4 {
        "with the proprioception's mask, 4 image planes"
    } else {
        "3 image planes"
    };
    format!("a {} network ({mask})", arch.name())
}

/// At most `n` entries of `items`, then how many more.
fn some_of(items: &[String], n: usize) -> String {
    use std::fmt::Write as _;
    let mut shown = items.iter().take(n).cloned().collect::<Vec<_>>().join(", ");
    if items.len() > n {
        let _ = write!(shown, " and {} more", items.len() - n);
    }
    shown
}

/// Shows a shape as `[2, 32]`.
fn shape(dims: &[i64]) -> String {
    format!("{dims:?}")
}

/// Checks the stored tensors' names, shapes and dtypes against `expected`
/// (the layout of the network `info` describes).
fn check_layout(
    info: &CheckpointInfo,
    expected: &BTreeMap<String, Vec<i64>>,
    stored: &BTreeMap<String, Stored>,
    path: &Path,
) -> Result<()> {
    let channels = info.image_channels();
    let ours = network_name(info.arch, channels);
    let missing: Vec<String> = expected
        .keys()
        .filter(|name| !stored.contains_key(*name))
        .cloned()
        .collect();
    let unexpected: Vec<String> = stored
        .keys()
        .filter(|name| !expected.contains_key(*name))
        .cloned()
        .collect();
    let mut problems = Vec::new();
    if !missing.is_empty() {
        problems.push(format!(
            "{} tensor(s) missing ({})",
            missing.len(),
            some_of(&missing, 4)
        ));
    }
    if !unexpected.is_empty() {
        problems.push(format!(
            "{} unexpected tensor(s) ({})",
            unexpected.len(),
            some_of(&unexpected, 4)
        ));
    }
    let shapes: Vec<String> = expected
        .iter()
        .filter_map(|(name, want)| {
            let found = stored.get(name)?;
            (&found.shape != want).then(|| {
                format!(
                    "{name} has shape {}, and it must be {}",
                    shape(&found.shape),
                    shape(want)
                )
            })
        })
        .collect();
    if !shapes.is_empty() {
        problems.push(some_of(&shapes, 4));
    }
    if !problems.is_empty() {
        let advice = match other_network(info, stored) {
            Some(hint) => hint,
            None => "the file is damaged or was edited, or its .json belongs to other weights: retrain or re-export the checkpoint".to_owned(),
        };
        return Err(Error::Checkpoint {
            problem: format!(
                "the weights do not fit {ours}, which {} describes: {}; {advice}",
                info_path(path)
                    .file_name()
                    .map_or_else(String::new, |n| n.to_string_lossy().into_owned()),
                problems.join("; ")
            ),
            path: path.to_owned(),
        });
    }
    let dtypes: Vec<String> = stored
        .iter()
        .filter(|(_, t)| t.dtype != "F32")
        .map(|(name, t)| format!("{name} is {}", t.dtype))
        .collect();
    if !dtypes.is_empty() {
        return Err(Error::Checkpoint {
            problem: format!(
                "{}, and the network's tensors are F32; re-export the checkpoint with F32 tensors (in PyTorch, `.float()` before saving) or retrain",
                some_of(&dtypes, 4)
            ),
            path: path.to_owned(),
        });
    }
    Ok(())
}

/// When the stored tensors are exactly another layout's, which (as a hint
/// naming the training option that makes it).
fn other_network(info: &CheckpointInfo, stored: &BTreeMap<String, Stored>) -> Option<String> {
    let ours = (info.arch, info.image_channels());
    let candidates = [Arch::Paper, Arch::ReferenceCode]
        .into_iter()
        .flat_map(|arch| [(arch, 3), (arch, 4)])
        .filter(|&c| c != ours);
    for (arch, channels) in candidates {
        let other = layout(arch, channels);
        let fits = other.len() == stored.len()
            && other
                .iter()
                .all(|(name, want)| stored.get(name).is_some_and(|t| &t.shape == want));
        if !fits {
            continue;
        }
        let mut options = Vec::new();
        if arch != info.arch {
            options.push(format!(
                "was it trained with another --arch (the weights are {}'s, the description says {})?",
                arch.name(),
                info.arch.name()
            ));
        }
        if channels != ours.1 {
            options.push(format!(
                "was it trained {} --proprio-mask (the description says proprio_mask {})?",
                if channels == 4 { "with" } else { "without" },
                info.train.proprio_mask
            ));
        }
        return Some(format!(
            "these are the weights of {}: {} Put the .json written with them beside them, or retrain",
            network_name(arch, channels),
            options.join(" and ")
        ));
    }
    None
}

/// Checks one stored tensor's values: all finite, and a batch norm's
/// running variance not negative.
fn check_values(name: &str, value: &Tensor, path: &Path) -> Result<()> {
    let total = value.numel();
    let bad = value
        .isfinite()
        .logical_not()
        .sum(Kind::Int64)
        .int64_value(&[]);
    if bad > 0 {
        return Err(Error::Checkpoint {
            problem: format!(
                "{name} holds {bad} NaN or infinite value(s) of {total}, where every weight must be a finite number (did training diverge?); retrain, or take an earlier checkpoint"
            ),
            path: path.to_owned(),
        });
    }
    if name.ends_with(".running_var") {
        let negative = value.lt(0.0).sum(Kind::Int64).int64_value(&[]);
        if negative > 0 {
            return Err(Error::Checkpoint {
                problem: format!(
                    "{name} holds {negative} negative variance(s) of {total}; the file is damaged: retrain or re-export the checkpoint"
                ),
                path: path.to_owned(),
            });
        }
    }
    Ok(())
}
