//! The networks, built from `nn::Path`s with every sub-path named.
//!
//! The image backbone sits at the root of the variable store with
//! torchvision's `resnet18` names (`conv1`, `bn1`, `layer1.0.conv1`, …,
//! `layer2.0.downsample.0`, `fc`), its `fc` mapping 512 features to 19; the
//! heads are `fc0` (paper only), `fc1` and `fc2`. A checkpoint's backbone
//! therefore loads into `torchvision.models.resnet18(num_classes=19)`.

use tch::nn;
use tch::{Kind, Tensor};

use crate::config::Arch;
use crate::data::PROPRIO_LEN;

/// Features the backbone's `fc` gives (the paper's 19).
pub const IMAGE_FEATURES: i64 = 19;
/// Width of the paper's proprioception layer `fc0`.
pub const PAPER_PROPRIO_FEATURES: i64 = 76;
/// Width of the paper's `fc1`.
pub const PAPER_HIDDEN: i64 = 32;
/// Width of the reference code's `fc1`.
pub const REFERENCE_HIDDEN: i64 = 50;
/// Self and environment.
pub const CLASSES: i64 = 2;

/// How the backbone's rectifiers behave, for saliency.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Relu {
    /// Ordinary `relu`.
    Plain,
    /// Cut the graph at every backbone rectifier and record it, so guided
    /// backpropagation can apply its rule there (see [`SelfNet::guided`]).
    Recorded,
}

/// A backbone rectifier seen during a recorded forward pass: its input
/// (attached to the graph before it) and its output (a fresh leaf the rest
/// of the graph starts from).
struct Cut {
    input: Tensor,
    output: Tensor,
    /// A rectifier (guided rule) or a plain split point (gradient passes as is).
    rectifier: bool,
}

/// The backbone's rectifiers and split points of one forward pass. The
/// heads' rectifiers are not on it: they stay ordinary `relu`s ([`relu`]).
struct Tape {
    mode: Relu,
    cuts: Vec<Cut>,
}

/// An ordinary rectifier, in place as torchvision's `ReLU(inplace=True)`:
/// every input here is a temporary no one else reads.
fn relu(x: &Tensor) -> Tensor {
    x.shallow_clone().relu_()
}

impl Tape {
    /// One of the backbone's rectifiers (torchvision's `nn.ReLU` modules).
    fn relu(&mut self, x: &Tensor) -> Tensor {
        match self.mode {
            Relu::Plain => relu(x),
            Relu::Recorded => {
                let output = x.relu().detach().set_requires_grad(true);
                self.cuts.push(Cut {
                    input: x.shallow_clone(),
                    output: output.shallow_clone(),
                    rectifier: true,
                });
                output
            }
        }
    }

    /// In recorded mode, a split point where a tensor feeds two branches
    /// (a residual block's input), so no graph segment is shared.
    fn split(&mut self, x: &Tensor) -> Tensor {
        match self.mode {
            Relu::Plain => x.shallow_clone(),
            Relu::Recorded => {
                let output = x.detach().set_requires_grad(true);
                self.cuts.push(Cut {
                    input: x.shallow_clone(),
                    output: output.shallow_clone(),
                    rectifier: false,
                });
                output
            }
        }
    }
}

fn conv(
    p: nn::Path<'_>,
    c_in: i64,
    c_out: i64,
    kernel: i64,
    stride: i64,
    padding: i64,
) -> nn::Conv2D {
    nn::conv2d(
        p,
        c_in,
        c_out,
        kernel,
        nn::ConvConfig {
            stride,
            padding,
            bias: false,
            ..nn::ConvConfig::default()
        },
    )
}

/// torchvision's `BasicBlock`.
struct Block {
    conv1: nn::Conv2D,
    bn1: nn::BatchNorm,
    conv2: nn::Conv2D,
    bn2: nn::BatchNorm,
    downsample: Option<(nn::Conv2D, nn::BatchNorm)>,
}

impl Block {
    fn new(p: &nn::Path<'_>, c_in: i64, c_out: i64, stride: i64) -> Self {
        let downsample = (stride != 1 || c_in != c_out).then(|| {
            let d = p / "downsample";
            (
                conv(&d / "0", c_in, c_out, 1, stride, 0),
                nn::batch_norm2d(&d / "1", c_out, nn::BatchNormConfig::default()),
            )
        });
        Self {
            conv1: conv(p / "conv1", c_in, c_out, 3, stride, 1),
            bn1: nn::batch_norm2d(p / "bn1", c_out, nn::BatchNormConfig::default()),
            conv2: conv(p / "conv2", c_out, c_out, 3, 1, 1),
            bn2: nn::batch_norm2d(p / "bn2", c_out, nn::BatchNormConfig::default()),
            downsample,
        }
    }

    fn forward(&self, x: &Tensor, train: bool, tape: &mut Tape) -> Tensor {
        let x = &tape.split(x);
        let y = tape.relu(&x.apply(&self.conv1).apply_t(&self.bn1, train));
        let mut y = y.apply(&self.conv2).apply_t(&self.bn2, train);
        let shortcut = match &self.downsample {
            Some((c, b)) => x.apply(c).apply_t(b, train),
            None => x.shallow_clone(),
        };
        // In place, as torchvision's `out += identity`: `y` is a temporary
        // no one else reads (batch norm's backward does not keep its
        // output), so a block needs no new tensor for the sum.
        y += shortcut;
        tape.relu(&y)
    }
}

/// ResNet18 as torchvision names it, with a 19-feature `fc`.
struct ResNet18 {
    conv1: nn::Conv2D,
    bn1: nn::BatchNorm,
    layers: Vec<Block>,
    fc: nn::Linear,
}

impl ResNet18 {
    fn new(p: &nn::Path<'_>, channels: i64) -> Self {
        let mut layers = Vec::new();
        let widths = [(64, 64, 1), (64, 128, 2), (128, 256, 2), (256, 512, 2)];
        for (i, (c_in, c_out, stride)) in widths.into_iter().enumerate() {
            let layer = p / format!("layer{}", i + 1);
            layers.push(Block::new(&(&layer / "0"), c_in, c_out, stride));
            layers.push(Block::new(&(&layer / "1"), c_out, c_out, 1));
        }
        Self {
            conv1: conv(p / "conv1", channels, 64, 7, 2, 3),
            bn1: nn::batch_norm2d(p / "bn1", 64, nn::BatchNormConfig::default()),
            layers,
            fc: nn::linear(p / "fc", 512, IMAGE_FEATURES, nn::LinearConfig::default()),
        }
    }

    fn forward(&self, x: &Tensor, train: bool, tape: &mut Tape) -> Tensor {
        let mut y = tape.relu(&x.apply(&self.conv1).apply_t(&self.bn1, train));
        y = y.max_pool2d([3, 3], [2, 2], [1, 1], [1, 1], false);
        for block in &self.layers {
            y = block.forward(&y, train, tape);
        }
        y.adaptive_avg_pool2d([1, 1]).flat_view().apply(&self.fc)
    }
}

/// The self/environment network: an image (normalised, NCHW) and a
/// proprioception vector (normalised, 51 values) → two logits.
pub struct SelfNet {
    arch: Arch,
    backbone: ResNet18,
    fc0: Option<nn::Linear>,
    fc1: nn::Linear,
    fc2: nn::Linear,
}

impl std::fmt::Debug for SelfNet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SelfNet")
            .field("arch", &self.arch)
            .finish_non_exhaustive()
    }
}

/// Bytes of one checkpoint's weights (`NAME.safetensors`, float32) for
/// `arch` with `channels` image planes, counted from the network itself.
#[must_use]
pub fn weight_bytes(arch: Arch, channels: i64) -> u64 {
    let vs = nn::VarStore::new(tch::Device::Cpu);
    let _net = tch::no_grad(|| SelfNet::new(&vs.root(), arch, channels));
    vs.variables()
        .values()
        .map(|t| t.numel() as u64 * t.kind().elt_size_in_bytes() as u64)
        .sum()
}

impl SelfNet {
    /// Builds the network's variables under `root` (the store's root, so
    /// names match torchvision's), for images of `channels` planes: 3 (RGB)
    /// or 4 (RGB and the proprioception's arm mask).
    #[must_use]
    pub fn new(root: &nn::Path<'_>, arch: Arch, channels: i64) -> Self {
        let proprio = PROPRIO_LEN as i64;
        let linear = |name: &str, i, o| nn::linear(root / name, i, o, nn::LinearConfig::default());
        let (fc0, fc1, fc2) = match arch {
            Arch::Paper => (
                Some(linear("fc0", proprio, PAPER_PROPRIO_FEATURES)),
                linear("fc1", IMAGE_FEATURES + PAPER_PROPRIO_FEATURES, PAPER_HIDDEN),
                linear("fc2", PAPER_HIDDEN, CLASSES),
            ),
            Arch::ReferenceCode => (
                None,
                linear("fc1", IMAGE_FEATURES + proprio, REFERENCE_HIDDEN),
                linear("fc2", REFERENCE_HIDDEN, CLASSES),
            ),
        };
        Self {
            arch,
            backbone: ResNet18::new(root, channels),
            fc0,
            fc1,
            fc2,
        }
    }

    /// Which architecture this is.
    #[must_use]
    pub fn arch(&self) -> Arch {
        self.arch
    }

    fn forward_with(
        &self,
        images: &Tensor,
        proprio: &Tensor,
        train: bool,
        tape: &mut Tape,
    ) -> Tensor {
        let seen = self.backbone.forward(images, train, tape);
        self.head(&seen, proprio)
    }

    /// The heads on the image features: proprioception joined, `fc1`, `fc2`.
    /// Their rectifiers are ordinary ones in every mode (the reference code's
    /// functional `F.relu`, which FlashTorch's guided backpropagation does
    /// not hook).
    fn head(&self, seen: &Tensor, proprio: &Tensor) -> Tensor {
        let felt = match &self.fc0 {
            Some(fc0) => relu(&proprio.apply(fc0)),
            None => proprio.shallow_clone(),
        };
        let joined = Tensor::cat(&[seen.shallow_clone(), felt], 1);
        relu(&joined.apply(&self.fc1)).apply(&self.fc2)
    }

    /// Logits `[N, 2]` (index 0 environment, 1 self, as the dataset labels them).
    pub fn forward_t(&self, images: &Tensor, proprio: &Tensor, train: bool) -> Tensor {
        let mut tape = Tape {
            mode: Relu::Plain,
            cuts: Vec::new(),
        };
        self.forward_with(images, proprio, train, &mut tape)
    }

    /// The backbone's 19 image features `[N, 19]` and the logits `[N, 2]`
    /// of one forward pass (training's auxiliary image loss reads both).
    pub fn features_and_logits(
        &self,
        images: &Tensor,
        proprio: &Tensor,
        train: bool,
    ) -> (Tensor, Tensor) {
        let mut tape = Tape {
            mode: Relu::Plain,
            cuts: Vec::new(),
        };
        let seen = self.backbone.forward(images, train, &mut tape);
        let logits = self.head(&seen, proprio);
        (seen, logits)
    }

    /// Guided backpropagation of logit `class` of the first item to the
    /// image, as FlashTorch computes it (its hook on torchvision's `nn.ReLU`
    /// modules): at each of the ResNet18 backbone's rectifiers the gradient
    /// passed back is the positive part of the gradient arriving times the
    /// rectifier's output. (Springenberg et al.'s rule multiplies by where
    /// the output is positive, 0 or 1, instead of by the output.) The heads'
    /// rectifiers (`fc0`'s and `fc1`'s) pass the gradient as an ordinary
    /// rectifier's derivative: the reference code writes them as functional
    /// `F.relu`, which FlashTorch does not hook.
    ///
    /// Done without autograd hooks: the forward pass cuts the graph at each
    /// backbone rectifier; the backward pass walks the cuts from last to
    /// first, applying the rule and backpropagating each segment.
    pub fn guided(&self, images: &Tensor, proprio: &Tensor, class: i64) -> Tensor {
        let input = images.detach().set_requires_grad(true);
        let mut tape = Tape {
            mode: Relu::Recorded,
            cuts: Vec::new(),
        };
        let logits = self.forward_with(&input, proprio, false, &mut tape);
        logits.get(0).get(class).backward();
        for cut in tape.cuts.iter().rev() {
            let arriving = cut.output.grad();
            if !arriving.defined() {
                continue;
            }
            let passed = if cut.rectifier {
                arriving.relu() * cut.output.detach()
            } else {
                arriving
            };
            if cut.input.requires_grad() {
                (&cut.input * passed.detach()).sum(Kind::Float).backward();
            }
        }
        input.grad()
    }

    /// The backbone's 19 image features (evaluation mode), e.g. to compare
    /// with torchvision's `resnet18` holding the same weights.
    pub fn image_features(&self, images: &Tensor) -> Tensor {
        let mut tape = Tape {
            mode: Relu::Plain,
            cuts: Vec::new(),
        };
        self.backbone.forward(images, false, &mut tape)
    }

    /// Vanilla gradient of logit `class` of the first item to the image.
    pub fn vanilla(&self, images: &Tensor, proprio: &Tensor, class: i64) -> Tensor {
        let input = images.detach().set_requires_grad(true);
        let logits = self.forward_t(&input, proprio, false);
        logits.get(0).get(class).backward();
        input.grad()
    }
}

/// Writes deterministic inputs (two 1-channel-varying images, proprioception)
/// and this network's outputs for them — backbone features, logits, vanilla
/// and guided gradients of logit 1 for the first item — as safetensors, so
/// an independent implementation (torchvision) can be checked against them.
///
/// # Errors
/// The file cannot be written.
pub fn write_reference_outputs(
    model: &crate::checkpoint::Model,
    path: &std::path::Path,
) -> crate::Result<()> {
    let size = i64::from(model.info.image_size);
    let n = 2 * 3 * size * size;
    let images = (Tensor::arange(n, (Kind::Float, tch::Device::Cpu)) * 0.0137)
        .sin()
        .view([2, 3, size, size]);
    let proprio = (Tensor::arange(2 * PROPRIO_LEN as i64, (Kind::Float, tch::Device::Cpu)) * 0.31)
        .cos()
        .view([2, PROPRIO_LEN as i64]);
    let net = &model.net;
    let (features, logits) = tch::no_grad(|| {
        (
            net.image_features(&images),
            net.forward_t(&images, &proprio, false),
        )
    });
    let first = (images.narrow(0, 0, 1), proprio.narrow(0, 0, 1));
    let vanilla = net.vanilla(&first.0, &first.1, 1);
    let guided = net.guided(&first.0, &first.1, 1);
    Tensor::write_safetensors(
        &[
            ("images", &images),
            ("proprio", &proprio),
            ("features", &features),
            ("logits", &logits),
            ("vanilla", &vanilla),
            ("guided", &guided),
        ],
        path,
    )?;
    Ok(())
}
