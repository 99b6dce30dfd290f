"""Checkpoints as `model/src/checkpoint.rs` reads and writes them:
NAME.safetensors (the network's state dict, float32, torchvision names)
and NAME.json (`CheckpointInfo`, with the full `TrainConfig`), each written
under a temporary name and renamed into place."""

import json
import os

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from .config import CHECKPOINT_FORMAT, MIN_PROPRIO_STD, PROPRIO_LEN, CheckpointInfo
from .net import SelfNet


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: what is wrong, what to do, the file."""


def info_path(weights: str) -> str:
    """The description file beside a weights file."""
    root, _ = os.path.splitext(os.fspath(weights))
    return root + ".json"


def _atomic_write(path: str, write) -> None:
    root, ext = os.path.splitext(path)
    staged = f"{root}.partial{ext}"
    write(staged)
    os.replace(staged, path)


def save(path: str, net: SelfNet, info: CheckpointInfo) -> None:
    """Writes `path` (.safetensors) and its .json, each atomically."""
    path = os.fspath(path)
    state = {k: v.detach().to("cpu", torch.float32).contiguous() for k, v in net.state_dict().items()}
    _atomic_write(path, lambda staged: save_file(state, staged))
    text = json.dumps(info.to_json(), indent=2)
    _atomic_write(info_path(path), lambda staged: _write_text(staged, text))


def _write_text(path: str, text: str) -> None:
    with open(path, "w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())


def validate(info: CheckpointInfo) -> str:
    """The first field out of the ranges `CheckpointInfo::validate` checks
    (a subset: format, statistics, image side, accuracy), or ''."""
    if info.format != CHECKPOINT_FORMAT:
        return f"format is {info.format}, and this reader reads format {CHECKPOINT_FORMAT}"
    for name, values in (("proprio_mean", info.proprio_mean), ("proprio_std", info.proprio_std)):
        if len(values) != PROPRIO_LEN:
            return f"{name} has {len(values)} values, and the network takes {PROPRIO_LEN}"
    if any(not v >= MIN_PROPRIO_STD * (1 - 1e-6) for v in info.proprio_std):
        return f"a proprio_std value is below {MIN_PROPRIO_STD}"
    if not 16 <= info.image_size <= 1024:
        return f"image_size is {info.image_size}, outside 16 to 1024"
    if not 0.0 <= info.validation_accuracy <= 1.0:
        return f"validation_accuracy is {info.validation_accuracy}, not a fraction"
    if info.arch != info.train.arch:
        return f"arch is {info.arch} and train.arch {info.train.arch}"
    return ""


def load_info(path: str) -> CheckpointInfo:
    """The description beside `path`."""
    json_path = info_path(path)
    try:
        with open(json_path, "rb") as f:
            info = CheckpointInfo.from_json(json.loads(f.read()))
    except OSError as e:
        raise CheckpointError(
            f"cannot read the checkpoint's description ({e.strerror}); a checkpoint is "
            f"NAME.safetensors with NAME.json beside it: {json_path}"
        ) from None
    except (ValueError, KeyError, TypeError) as e:
        raise CheckpointError(f"the checkpoint's description does not parse ({e!r}): {json_path}") from None
    problem = validate(info)
    if problem:
        raise CheckpointError(f"the checkpoint's description is out of range: {problem}: {json_path}")
    return info


def load_weights(net: SelfNet, path: str) -> None:
    """Copies the safetensors at `path` into `net`, after checking that the
    names, shapes and dtype are exactly the network's."""
    try:
        tensors = load_file(os.fspath(path))
    except (OSError, SafetensorError) as e:
        raise CheckpointError(f"the weights are not a readable safetensors file ({e}): {path}") from None
    expected = net.state_dict()
    missing = sorted(set(expected) - set(tensors))
    unexpected = sorted(set(tensors) - set(expected))
    if missing or unexpected:
        raise CheckpointError(
            f"the weights do not fit the {net.arch} network with {net.channels} image planes "
            f"(missing {missing[:3]}, unexpected {unexpected[:3]}): {path}"
        )
    for name, value in tensors.items():
        if value.dtype != torch.float32 or tuple(value.shape) != tuple(expected[name].shape):
            raise CheckpointError(
                f"{name} is {value.dtype} {tuple(value.shape)}, and the network has float32 "
                f"{tuple(expected[name].shape)}: {path}"
            )
        if not torch.isfinite(value).all():
            raise CheckpointError(f"{name} holds a value that is not finite: {path}")
    net.load_state_dict(tensors, strict=True)


def load(path: str, device: str = "cpu"):
    """The network and description of a checkpoint (the .safetensors path,
    or a run directory holding best.safetensors)."""
    path = os.fspath(path)
    if os.path.isdir(path):
        path = os.path.join(path, "best.safetensors")
    info = load_info(path)
    net = SelfNet(info.arch, info.image_channels())
    load_weights(net, path)
    return net.to(device), info
