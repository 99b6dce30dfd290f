//! The network as live inference runs it: an inference-only copy of a
//! [`Model`]'s network, built once when a checkpoint is loaded for live use
//! ([`InferenceNet::new`]).
//!
//! * Every batch norm is folded into the convolution before it. In
//!   evaluation mode a batch norm is an affine map per channel,
//!   `y = γ (x − μ) / √(σ² + ε) + β`, so a convolution `W x` followed by it
//!   is one convolution with weights `W·s` and bias `β − μ·s`, where
//!   `s = γ / √(σ² + ε)` (computed in double precision). The copy gives the
//!   logits [`crate::net::SelfNet::forward_t`] gives in evaluation mode, to
//!   rounding, with one pass over each activation fewer per batch norm.
//! * [`Layout`] says how the folded weights are kept: as the network keeps
//!   them, in the channels-last order oneDNN computes in, or as oneDNN's
//!   own (mkldnn) tensors, reordered once here rather than at every call.
//! * [`Traced`] is a forward pass that keeps its graph: its prediction is
//!   read at once, and the gradient of a logit to the image
//!   ([`Traced::gradient`], what live saliency overlays draw) then costs
//!   only the backward pass, on whichever thread calls it.
//!
//! The copy holds its own tensors: re-estimating the model's batch-norm
//! statistics afterwards does not change it (build it after adapting).

use tch::{Device, Kind, Tensor, nn};

use crate::checkpoint::Model;
use crate::config::{Arch, CheckpointInfo};
use crate::data::PROPRIO_LEN;
use crate::error::{Error, Result};
use crate::predict::Input;

/// How an [`InferenceNet`] keeps its convolutions' weights and computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// As the network keeps them (NCHW, contiguous).
    Plain,
    /// Channels last (NHWC strides), activations too.
    ChannelsLast,
    /// oneDNN's own tensors, weights reordered once for its kernels
    /// (the CPU only); traced passes use [`Layout::ChannelsLast`].
    Mkldnn,
}

/// One convolution with its batch norm folded in.
struct Conv {
    weight: Tensor,
    bias: Tensor,
    stride: i64,
    padding: i64,
}

impl Conv {
    fn forward(&self, x: &Tensor, mkldnn: bool) -> Result<Tensor> {
        let (s, p) = (self.stride, self.padding);
        Ok(if mkldnn {
            x.f_mkldnn_convolution(&self.weight, Some(&self.bias), [p, p], [s, s], [1, 1], 1)?
        } else {
            x.f_conv2d(&self.weight, Some(&self.bias), [s, s], [p, p], [1, 1], 1)?
        })
    }

    /// The same convolution with its weights in `layout`.
    fn laid_out(&self, layout: Layout) -> Result<Self> {
        let (s, p) = (self.stride, self.padding);
        let (weight, bias) = match layout {
            Layout::Plain => (self.weight.shallow_clone(), self.bias.shallow_clone()),
            Layout::ChannelsLast => (channels_last(&self.weight)?, self.bias.shallow_clone()),
            Layout::Mkldnn => (
                self.weight
                    .f_to_mkldnn(Kind::Float)?
                    .f_mkldnn_reorder_conv2d_weight([p, p], [s, s], [1, 1], 1, None::<&[i64]>)?,
                self.bias.f_to_mkldnn(Kind::Float)?,
            ),
        };
        Ok(Self {
            weight,
            bias,
            stride: s,
            padding: p,
        })
    }
}

/// An NCHW tensor with channels-last strides (the same values).
fn channels_last(x: &Tensor) -> Result<Tensor> {
    Ok(x.f_permute([0, 2, 3, 1])?
        .f_contiguous()?
        .f_permute([0, 3, 1, 2])?)
}

/// A residual block, folded.
struct Block {
    conv1: Conv,
    conv2: Conv,
    downsample: Option<Conv>,
}

/// The backbone's convolutions in one layout.
struct Convs {
    stem: Conv,
    blocks: Vec<Block>,
}

impl Convs {
    fn laid_out(&self, layout: Layout) -> Result<Self> {
        Ok(Self {
            stem: self.stem.laid_out(layout)?,
            blocks: self
                .blocks
                .iter()
                .map(|b| {
                    Ok(Block {
                        conv1: b.conv1.laid_out(layout)?,
                        conv2: b.conv2.laid_out(layout)?,
                        downsample: b
                            .downsample
                            .as_ref()
                            .map(|d| d.laid_out(layout))
                            .transpose()?,
                    })
                })
                .collect::<Result<_>>()?,
        })
    }

    /// The pooled 512 features `[N, 512]` of images already in this layout.
    fn features(&self, x: &Tensor, mkldnn: bool) -> Result<Tensor> {
        let mut y = self.stem.forward(x, mkldnn)?.f_relu_()?;
        y = y.f_max_pool2d([3, 3], [2, 2], [1, 1], [1, 1], false)?;
        for block in &self.blocks {
            let z = block.conv1.forward(&y, mkldnn)?.f_relu_()?;
            let mut z = block.conv2.forward(&z, mkldnn)?;
            let shortcut = match &block.downsample {
                Some(d) => d.forward(&y, mkldnn)?,
                None => y.shallow_clone(),
            };
            // In place, as the network's block: `z` is a temporary no one
            // else reads (a convolution's backward keeps its input, not its output).
            z = z.f_add_(&shortcut)?;
            y = z.f_relu_()?;
        }
        let pooled = y.f_adaptive_avg_pool2d([1, 1])?;
        let pooled = if mkldnn {
            pooled.f_to_dense(Kind::Float, false)?
        } else {
            pooled
        };
        Ok(pooled.f_flatten(1, -1)?)
    }
}

/// A linear layer's weight and bias.
struct Linear {
    weight: Tensor,
    bias: Tensor,
}

impl Linear {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        Ok(x.f_linear(&self.weight, Some(&self.bias))?)
    }
}

/// A [`Model`]'s network for inference only: batch norms folded into the
/// convolutions, weights in a [`Layout`] (see the [module](self)).
pub struct InferenceNet {
    info: CheckpointInfo,
    device: Device,
    layout: Layout,
    /// Where traced passes (and every pass but mkldnn's) run.
    dense: Convs,
    /// The mkldnn copy, for [`Layout::Mkldnn`].
    packed: Option<Convs>,
    fc: Linear,
    fc0: Option<Linear>,
    fc1: Linear,
    fc2: Linear,
}

impl std::fmt::Debug for InferenceNet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InferenceNet")
            .field("arch", &self.info.arch)
            .field("image_size", &self.info.image_size)
            .field("layout", &self.layout)
            .finish_non_exhaustive()
    }
}

/// A forward pass whose graph is kept, so the gradient of a logit to the
/// image needs only the backward pass. It can be handed to another thread.
pub struct Traced {
    input: Tensor,
    logits: Tensor,
    /// The network's probability of self.
    pub p_self: f32,
    /// Side of the image.
    pub size: u32,
}

impl std::fmt::Debug for Traced {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Traced")
            .field("p_self", &self.p_self)
            .field("size", &self.size)
            .finish_non_exhaustive()
    }
}

impl Traced {
    /// The gradient of logit `class` (0 environment, 1 self) of the first
    /// item to the image, `[1, C, size, size]` (every plane, a mask's too):
    /// the vanilla gradient [`crate::net::SelfNet::vanilla`] computes. The
    /// backward pass runs on the calling thread, with its thread count.
    ///
    /// # Errors
    /// libtorch fails.
    pub fn gradient(self, class: i64) -> Result<Tensor> {
        self.logits.f_get(0)?.f_get(class)?.f_backward()?;
        let grad = self.input.grad();
        if !grad.defined() {
            return Err(Error::InvalidArgument(
                "the traced pass has no gradient to the image".to_owned(),
            ));
        }
        Ok(grad)
    }
}

/// The variable `name` of `vars`, as a detached copy.
fn var(vars: &std::collections::HashMap<String, Tensor>, name: &str) -> Result<Tensor> {
    vars.get(name)
        .map(|t| t.detach().copy())
        .ok_or_else(|| Error::InvalidArgument(format!("the network has no variable {name}")))
}

/// The convolution `conv` followed by the batch norm `bn`, as one.
fn fold(
    vars: &std::collections::HashMap<String, Tensor>,
    conv: &str,
    bn: &str,
    stride: i64,
    padding: i64,
) -> Result<Conv> {
    let eps = nn::BatchNormConfig::default().eps;
    let double = |name: &str| -> Result<Tensor> { Ok(var(vars, name)?.f_to_kind(Kind::Double)?) };
    let weight = double(&format!("{conv}.weight"))?;
    let gamma = double(&format!("{bn}.weight"))?;
    let beta = double(&format!("{bn}.bias"))?;
    let mean = double(&format!("{bn}.running_mean"))?;
    let variance = double(&format!("{bn}.running_var"))?;
    let scale = gamma.f_div(&(variance + eps).f_sqrt()?)?;
    let weight = weight.f_mul(&scale.f_view([-1, 1, 1, 1])?)?;
    let bias = beta.f_sub(&mean.f_mul(&scale)?)?;
    Ok(Conv {
        weight: weight.f_to_kind(Kind::Float)?.f_contiguous()?,
        bias: bias.f_to_kind(Kind::Float)?,
        stride,
        padding,
    })
}

impl InferenceNet {
    /// The inference copy of `model`'s network in the best layout for its
    /// device: [`Layout::Mkldnn`] on the CPU ([`Layout::ChannelsLast`] where
    /// libtorch was built without oneDNN), [`Layout::Plain`] elsewhere.
    ///
    /// # Errors
    /// libtorch fails.
    pub fn new(model: &Model) -> Result<Self> {
        if model.vs.device() != Device::Cpu {
            return Self::with_layout(model, Layout::Plain);
        }
        Self::with_layout(model, Layout::Mkldnn)
            .or_else(|_| Self::with_layout(model, Layout::ChannelsLast))
    }

    /// The inference copy of `model`'s network in `layout`
    /// ([`Layout::Mkldnn`] needs the CPU).
    ///
    /// # Errors
    /// [`Layout::Mkldnn`] off the CPU, or libtorch fails.
    pub fn with_layout(model: &Model, layout: Layout) -> Result<Self> {
        let device = model.vs.device();
        if layout == Layout::Mkldnn && device != Device::Cpu {
            return Err(Error::InvalidArgument(format!(
                "oneDNN's weight layout is for the CPU, and the model is on {device:?}; use another layout"
            )));
        }
        tch::no_grad(|| {
            let vars = model.vs.variables();
            let stem = fold(&vars, "conv1", "bn1", 2, 3)?;
            let mut blocks = Vec::new();
            for (layer, first_stride) in [(1, 1), (2, 2), (3, 2), (4, 2)] {
                for index in 0..2 {
                    let p = format!("layer{layer}.{index}");
                    let stride = if index == 0 { first_stride } else { 1 };
                    let downsample = vars
                        .contains_key(&format!("{p}.downsample.0.weight"))
                        .then(|| {
                            fold(
                                &vars,
                                &format!("{p}.downsample.0"),
                                &format!("{p}.downsample.1"),
                                stride,
                                0,
                            )
                        })
                        .transpose()?;
                    blocks.push(Block {
                        conv1: fold(&vars, &format!("{p}.conv1"), &format!("{p}.bn1"), stride, 1)?,
                        conv2: fold(&vars, &format!("{p}.conv2"), &format!("{p}.bn2"), 1, 1)?,
                        downsample,
                    });
                }
            }
            let folded = Convs { stem, blocks };
            let linear = |name: &str| -> Result<Linear> {
                Ok(Linear {
                    weight: var(&vars, &format!("{name}.weight"))?,
                    bias: var(&vars, &format!("{name}.bias"))?,
                })
            };
            let dense_layout = match layout {
                Layout::Plain => Layout::Plain,
                Layout::ChannelsLast | Layout::Mkldnn => Layout::ChannelsLast,
            };
            Ok(Self {
                info: model.info.clone(),
                device,
                layout,
                dense: folded.laid_out(dense_layout)?,
                packed: if layout == Layout::Mkldnn {
                    Some(folded.laid_out(Layout::Mkldnn)?)
                } else {
                    None
                },
                fc: linear("fc")?,
                fc0: match model.info.arch {
                    Arch::Paper => Some(linear("fc0")?),
                    Arch::ReferenceCode => None,
                },
                fc1: linear("fc1")?,
                fc2: linear("fc2")?,
            })
        })
    }

    /// What the weights are (the checkpoint's description).
    #[must_use]
    pub fn info(&self) -> &CheckpointInfo {
        &self.info
    }

    /// How the weights are kept.
    #[must_use]
    pub fn layout(&self) -> Layout {
        self.layout
    }

    /// Refuses inputs the network was not trained on: images of another
    /// size or plane count, proprioception of another length.
    fn check(&self, images: &Tensor, proprio: &Tensor) -> Result<()> {
        let size = i64::from(self.info.image_size);
        let channels = self.info.image_channels();
        let dims = images.size();
        let n = dims.first().copied().unwrap_or(0);
        if dims.len() != 4 || dims[2] != size || dims[3] != size || dims[1] != channels {
            return Err(Error::InvalidArgument(format!(
                "the model was trained on {size}×{size} images of {channels} planes and was given images of shape {dims:?} (N, planes, height, width); resize the images to {size}×{size}, or use a model trained at their size"
            )));
        }
        if proprio.size() != [n, PROPRIO_LEN as i64] {
            return Err(Error::InvalidArgument(format!(
                "the model takes {PROPRIO_LEN} proprioception values per image and was given shape {:?} for {n} image(s)",
                proprio.size()
            )));
        }
        Ok(())
    }

    /// The heads on the image features, as [`crate::net::SelfNet`]'s.
    fn head(&self, seen: &Tensor, proprio: &Tensor) -> Result<Tensor> {
        let felt = match &self.fc0 {
            Some(fc0) => fc0.forward(proprio)?.f_relu()?,
            None => proprio.shallow_clone(),
        };
        let joined = Tensor::f_cat(&[seen.shallow_clone(), felt], 1)?;
        self.fc2.forward(&self.fc1.forward(&joined)?.f_relu()?)
    }

    /// Logits `[N, 2]` through the dense convolutions (graph kept when
    /// gradients are on).
    fn dense_logits(&self, images: &Tensor, proprio: &Tensor) -> Result<Tensor> {
        let x = match self.layout {
            Layout::Plain => images.shallow_clone(),
            Layout::ChannelsLast | Layout::Mkldnn => channels_last(images)?,
        };
        let seen = self.fc.forward(&self.dense.features(&x, false)?)?;
        self.head(&seen, proprio)
    }

    /// Logits `[N, 2]` (0 environment, 1 self) of normalised images `[N, C,
    /// size, size]` and proprioception `[N, 51]`, without gradients.
    ///
    /// # Errors
    /// Inputs of another size than the model's ([`Error::InvalidArgument`],
    /// saying which), or libtorch fails.
    pub fn logits(&self, images: &Tensor, proprio: &Tensor) -> Result<Tensor> {
        self.check(images, proprio)?;
        tch::no_grad(|| match &self.packed {
            Some(packed) => {
                let x = images.f_contiguous()?.f_to_mkldnn(Kind::Float)?;
                let seen = self.fc.forward(&packed.features(&x, true)?)?;
                self.head(&seen, proprio)
            }
            None => self.dense_logits(images, proprio),
        })
    }

    /// Class probabilities `[N, 2]`, as [`Model::probabilities`].
    ///
    /// # Errors
    /// As [`InferenceNet::logits`].
    pub fn probabilities(&self, images: &Tensor, proprio: &Tensor) -> Result<Tensor> {
        Ok(self.logits(images, proprio)?.f_softmax(-1, Kind::Float)?)
    }

    /// A forward pass of one image that keeps its graph ([`Traced`]).
    ///
    /// # Errors
    /// As [`InferenceNet::logits`], and more than one image.
    pub fn trace(&self, images: &Tensor, proprio: &Tensor) -> Result<Traced> {
        self.check(images, proprio)?;
        if images.size()[0] != 1 {
            return Err(Error::InvalidArgument(format!(
                "a traced pass takes one image, and was given {}",
                images.size()[0]
            )));
        }
        self.traced(images, proprio, self.info.image_size)
    }

    /// The traced pass of `images` (one, of side `size`), unchecked.
    fn traced(&self, images: &Tensor, proprio: &Tensor, size: u32) -> Result<Traced> {
        let input = images.detach().f_set_requires_grad(true)?;
        let logits = tch::with_grad(|| self.dense_logits(&input, proprio))?;
        let p_self = tch::no_grad(|| -> Result<f32> {
            Ok(logits
                .detach()
                .f_softmax(-1, Kind::Float)?
                .f_double_value(&[0, 1])? as f32)
        })?;
        Ok(Traced {
            input,
            logits,
            p_self,
            size,
        })
    }

    /// The vanilla gradient of logit `class` of the first image to the
    /// image, as [`crate::net::SelfNet::vanilla`] (one forward and one
    /// backward pass).
    ///
    /// # Errors
    /// As [`InferenceNet::trace`].
    pub fn vanilla(&self, images: &Tensor, proprio: &Tensor, class: i64) -> Result<Tensor> {
        self.trace(&images.f_narrow(0, 0, 1)?, &proprio.f_narrow(0, 0, 1)?)?
            .gradient(class)
    }

    /// The network's probability of self for one sample, without gradients.
    ///
    /// # Errors
    /// The input is not of the model's size ([`Error::InvalidArgument`]),
    /// or libtorch fails.
    pub fn p_self(&self, input: Input<'_>) -> Result<f32> {
        let (images, proprio) = crate::predict::input_tensors(&self.info, self.device, input)?;
        Ok(self
            .probabilities(&images, &proprio)?
            .f_double_value(&[0, 1])? as f32)
    }

    /// One sample's forward pass with its graph kept ([`Traced`]), for a
    /// sample whose saliency is wanted.
    ///
    /// # Errors
    /// As [`InferenceNet::p_self`].
    pub fn p_self_traced(&self, input: Input<'_>) -> Result<Traced> {
        let (images, proprio) = crate::predict::input_tensors(&self.info, self.device, input)?;
        self.trace(&images, &proprio)
    }

    /// [`InferenceNet::p_self_traced`] with the image (every plane, a
    /// mask's too) first shrunk to `side`×`side` by averaging over areas:
    /// a cheaper saliency for a prediction made at the model's size. The
    /// network is the same (its pooling takes any size); the gradient, and
    /// the pass's own p(self), are those of the shrunk image. `side` equal
    /// to the model's size is [`InferenceNet::p_self_traced`].
    ///
    /// # Errors
    /// As [`InferenceNet::p_self_traced`], and a `side` outside
    /// [`MIN_TRACE_SIDE`] to the model's size.
    pub fn p_self_traced_at(&self, input: Input<'_>, side: u32) -> Result<Traced> {
        check_trace_side(side, self.info.image_size)?;
        let (images, proprio) = crate::predict::input_tensors(&self.info, self.device, input)?;
        self.trace_at(&images, &proprio, side)
    }

    /// [`InferenceNet::trace`] of `images` shrunk to `side`×`side` (as
    /// [`InferenceNet::p_self_traced_at`]).
    ///
    /// # Errors
    /// As [`InferenceNet::trace`], and a `side` it does not take.
    pub fn trace_at(&self, images: &Tensor, proprio: &Tensor, side: u32) -> Result<Traced> {
        check_trace_side(side, self.info.image_size)?;
        if side == self.info.image_size {
            return self.trace(images, proprio);
        }
        self.check(images, proprio)?;
        if images.size()[0] != 1 {
            return Err(Error::InvalidArgument(format!(
                "a traced pass takes one image, and was given {}",
                images.size()[0]
            )));
        }
        let side_i = i64::from(side);
        let small = tch::no_grad(|| images.f_adaptive_avg_pool2d([side_i, side_i]))?;
        self.traced(&small, proprio, side)
    }
}

/// The smallest image side a shrunk traced pass takes: the network halves it
/// five times before pooling.
pub const MIN_TRACE_SIDE: u32 = 32;

/// Whether `side` is a size [`InferenceNet::p_self_traced_at`] takes for a
/// model of `size`.
///
/// # Errors
/// It is not, saying which sizes are.
pub fn check_trace_side(side: u32, size: u32) -> Result<()> {
    if (MIN_TRACE_SIDE..=size).contains(&side) {
        Ok(())
    } else {
        Err(Error::InvalidArgument(format!(
            "a saliency size of {side} does not fit a model of {size}×{size}: give {MIN_TRACE_SIDE} to {size}"
        )))
    }
}
