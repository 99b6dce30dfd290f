"""The self/environment networks of `model/src/net.rs` as `torch.nn.Module`s.

torchvision's `resnet18(num_classes=19)` sits at the module's root (its
`conv1` takes 3 planes, or 4 with the proprioception's arm mask), the heads
are `fc0` (paper only), `fc1` and `fc2`: `state_dict()` has exactly the
names, shapes and dtype of a selfsense checkpoint's safetensors. The image
features are not rectified before the join.
"""

import torch
import torch.nn as nn
import torch.nn.functional as F
from torchvision.models.resnet import BasicBlock, ResNet

from .config import PROPRIO_LEN

IMAGE_FEATURES = 19
PAPER_PROPRIO_FEATURES = 76
PAPER_HIDDEN = 32
REFERENCE_HIDDEN = 50
CLASSES = 2
ARCHS = ("paper", "reference-code")


class UncountedBatchNorm2d(nn.BatchNorm2d):
    """`BatchNorm2d` without `num_batches_tracked` (the momentum is fixed, so
    the count is never used), as libtorch's batch norm in selfsense has it:
    the state dict holds weight, bias, running mean and variance only."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.register_buffer("num_batches_tracked", None)

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        # _BatchNorm's own version adds a num_batches_tracked entry to
        # dictionaries without version metadata; there is none to add.
        nn.Module._load_from_state_dict(self, state_dict, prefix, *args, **kwargs)


class SelfNet(ResNet):
    """An image `[N, C, S, S]` (normalised) and proprioception `[N, 51]`
    (normalised) to two logits (0 environment, 1 self)."""

    def __init__(self, arch: str = "paper", channels: int = 3) -> None:
        if arch not in ARCHS:
            raise ValueError(f"no network {arch!r}; networks are {', '.join(ARCHS)}")
        if channels not in (3, 4):
            raise ValueError(f"the network takes 3 or 4 image planes, not {channels}")
        super().__init__(BasicBlock, [2, 2, 2, 2], num_classes=IMAGE_FEATURES, norm_layer=UncountedBatchNorm2d)
        if channels != 3:
            self.conv1 = nn.Conv2d(channels, 64, kernel_size=7, stride=2, padding=3, bias=False)
            nn.init.kaiming_normal_(self.conv1.weight, mode="fan_out", nonlinearity="relu")
        self.arch = arch
        self.channels = channels
        if arch == "paper":
            self.fc0 = nn.Linear(PROPRIO_LEN, PAPER_PROPRIO_FEATURES)
            self.fc1 = nn.Linear(IMAGE_FEATURES + PAPER_PROPRIO_FEATURES, PAPER_HIDDEN)
            self.fc2 = nn.Linear(PAPER_HIDDEN, CLASSES)
        else:
            self.fc0 = None
            self.fc1 = nn.Linear(IMAGE_FEATURES + PROPRIO_LEN, REFERENCE_HIDDEN)
            self.fc2 = nn.Linear(REFERENCE_HIDDEN, CLASSES)

    def image_features(self, images: torch.Tensor) -> torch.Tensor:
        """The backbone's 19 features (its `fc`, not rectified)."""
        return self._forward_impl(images)

    def forward(self, images: torch.Tensor, proprio: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        seen = self._forward_impl(images)
        felt = F.relu(self.fc0(proprio)) if self.fc0 is not None else proprio
        return self.fc2(F.relu(self.fc1(torch.cat([seen, felt], 1))))
