"""Trains one leave-one-scene-out group of a selfsense dataset, as
`selfsense train` does, with PyTorch: plain or under torchrun with
DistributedDataParallel.

    python -m selfsense.train DATASET -o RUN --recipe paper --group 1
    torchrun --nproc_per_node 2 -m selfsense.train DATASET -o RUN --device cpu

The run directory gets `best.safetensors`/`.json`, `last.safetensors`/`.json`
and `train.jsonl` (one `EpochLog` line an epoch), written by rank 0 only;
`selfsense eval`, `saliency`, `infer` and `review` load them unchanged.
Every process trains on its part of each global batch of the Rust
trainer's epoch (`selfsense.data.epoch_plan`); the loss is scaled so that
the averaged gradient is the global batch's. Batch normalisation uses each
process's own part (no synchronised statistics).
"""

import argparse
import json
import math
import os
import sys
import time
from dataclasses import replace

import torch
import torch.distributed as dist
import torch.nn.functional as F

from .checkpoint import CheckpointError, save
from .config import BATCH_ONE_MIN_SIZE, CHECKPOINT_FORMAT, RECIPES, CheckpointInfo, TrainConfig
from .data import (
    DatasetError,
    GlobalBatchSampler,
    Normaliser,
    SelfsenseDataset,
    batches_of,
    class_weights,
    collate,
    load_batch,
)
from .net import SelfNet


class TrainError(ValueError):
    """A refused setting or a run that cannot go on: what to do, then the path."""


class LibtorchAdam(torch.optim.Optimizer):
    """Adam as libtorch's C++ `torch::optim::Adam` (what `selfsense train`
    steps with) computes it, operation for operation: PyTorch's Python Adam
    folds the first moment with `lerp_`, which rounds differently, and a
    short run carries the difference along."""

    def __init__(self, params, lr: float, betas=(0.9, 0.999), eps: float = 1e-8) -> None:
        super().__init__(params, {"lr": lr, "betas": betas, "eps": eps})

    @torch.no_grad()
    def step(self, closure=None):  # type: ignore[override]
        """One step of every parameter that has a gradient."""
        for group in self.param_groups:
            beta1, beta2 = group["betas"]
            for p in group["params"]:
                if p.grad is None:
                    continue
                state = self.state[p]
                if not state:
                    state["step"] = 0
                    state["exp_avg"] = torch.zeros_like(p)
                    state["exp_avg_sq"] = torch.zeros_like(p)
                state["step"] += 1
                bias_correction1 = 1 - beta1 ** state["step"]
                bias_correction2 = 1 - beta2 ** state["step"]
                exp_avg, exp_avg_sq = state["exp_avg"], state["exp_avg_sq"]
                exp_avg.mul_(beta1).add_(p.grad, alpha=1 - beta1)
                exp_avg_sq.mul_(beta2).addcmul_(p.grad, p.grad, value=1 - beta2)
                denom = (exp_avg_sq.sqrt() / math.sqrt(bias_correction2)).add_(group["eps"])
                p.addcdiv_(exp_avg, denom, value=-group["lr"] / bias_correction1)


def learning_rate(config: TrainConfig, epoch: int) -> float:
    """The rate of `epoch` (1-based): constant for Adam, ×0.1 every 7 epochs for SGD."""
    if config.optimiser == "sgd-step":
        return config.learning_rate * 0.1 ** ((epoch - 1) // 7)
    return config.learning_rate


def parse_args(argv):
    p = argparse.ArgumentParser(
        prog="python -m selfsense.train",
        description="Train a group of a selfsense dataset with PyTorch (plain or under torchrun); "
        "checkpoints load into `selfsense eval`, `saliency`, `infer` and `review`.",
        epilog="example: torchrun --nproc_per_node 2 -m selfsense.train data/ -o runs/g1 --recipe paper --device cpu",
    )
    p.add_argument("dataset", help="a directory `selfsense dataset` built")
    p.add_argument("-o", "--output", required=True, help="run directory (must not hold a run)")
    p.add_argument("--recipe", choices=RECIPES, default="paper")
    p.add_argument("--group", type=int, default=1, help="leave-one-scene-out group, 1 to 4")
    p.add_argument("--epochs", type=int)
    p.add_argument("--batch-size", type=int, help="items of a global batch (all processes together)")
    p.add_argument("--lr", type=float)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-steps-per-epoch", type=int, default=0, help="0: the whole split")
    p.add_argument("--init", help="initial weights (safetensors, a checkpoint's or torchvision resnet18's)")
    p.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    p.add_argument("--workers", type=int, default=0, help="data-loading worker processes per process")
    p.add_argument("--ema", type=float, default=0.0, help=argparse.SUPPRESS)
    p.add_argument("--image-loss", type=float, default=0.0, help=argparse.SUPPRESS)
    return p.parse_args(argv)


def config_from(args) -> TrainConfig:
    if args.ema != 0.0 or args.image_loss != 0.0:
        name = "--ema" if args.ema != 0.0 else "--image-loss"
        raise TrainError(f"{name} is only in `selfsense train`; leave it out here, or train with `selfsense train`")
    config = replace(TrainConfig.for_recipe(args.recipe), group=args.group, seed=args.seed)
    if args.epochs is not None:
        config.epochs = args.epochs
    if args.batch_size is not None:
        config.batch_size = args.batch_size
    if args.lr is not None:
        config.learning_rate = args.lr
    config.max_steps_per_epoch = args.max_steps_per_epoch
    if config.epochs < 1 or config.batch_size < 1 or not (config.learning_rate > 0 and math.isfinite(config.learning_rate)):
        raise TrainError("epochs, batch size and learning rate must be positive")
    if not 1 <= config.group <= 4:
        raise TrainError(f"the group is {config.group}, and groups are 1 to 4")
    if config.max_steps_per_epoch < 0 or config.seed < 0:
        raise TrainError("--max-steps-per-epoch and --seed must be 0 or more")
    return config


def load_init(net: SelfNet, path: str) -> int:
    """Copies the tensors of `path` whose names the network has, as
    `Model::load_backbone`: `fc` only when its shape fits, RGB `conv1`
    filters into a 4-plane network with the mask's filters at 0."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    try:
        tensors = load_file(path)
    except (OSError, SafetensorError) as e:
        raise CheckpointError(f"cannot read the initial weights ({e}): {path}") from None
    state = net.state_dict()
    copied = 0
    with torch.no_grad():
        for name, value in tensors.items():
            if name not in state:
                continue
            ours = state[name]
            if ours.shape != value.shape:
                if name.startswith("fc."):
                    continue
                if name == "conv1.weight" and ours.shape[1] == 4 and value.shape[1] == 3:
                    ours.zero_()
                    ours[:, :3].copy_(value.float())
                    copied += 1
                    continue
                raise CheckpointError(
                    f"{name} has shape {tuple(value.shape)} there and {tuple(ours.shape)} here; "
                    f"give a checkpoint of this network or torchvision resnet18 weights: {path}"
                )
            ours.copy_(value.float())
            copied += 1
    if copied == 0:
        raise CheckpointError(f"no tensor has a name of this network (conv1.weight, fc1.weight, …): {path}")
    return copied


def validate(net: SelfNet, ds: SelfsenseDataset, items: list, batch_size: int, device):
    """Predictions over `items` (evaluation mode): accuracy and mean loss."""
    net.eval()
    correct, loss_sum = 0, 0.0
    with torch.no_grad():
        for batch in batches_of(items, batch_size):
            images, proprio, labels = load_batch(ds, batch, ds.normaliser)
            images, proprio, labels = images.to(device), proprio.to(device), labels.to(device)
            logits = net(images, proprio)
            loss_sum += F.cross_entropy(logits, labels).item() * len(batch)
            p_self = logits.softmax(-1)[:, 1]
            correct += int(((p_self >= 0.5).long() == labels).sum().item())
            if not torch.isfinite(p_self).all():
                raise TrainError(
                    "the network's validation predictions are NaN or infinite; train again with a lower --lr"
                )
    net.train()
    return correct / len(items), loss_sum / len(items)


def train(args) -> int:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    local_world = int(os.environ.get("LOCAL_WORLD_SIZE", str(world)))
    config = config_from(args)
    if args.device == "cuda":
        if not torch.cuda.is_available():
            raise TrainError("--device cuda, and torch sees no CUDA device; pass --device cpu")
        device = torch.device("cuda", local_rank % torch.cuda.device_count())
        torch.cuda.set_device(device)
    else:
        device = torch.device("cpu")
        if world > 1:
            torch.set_num_threads(max(1, (os.cpu_count() or 1) // max(local_world, 1)))
    ds = SelfsenseDataset(args.dataset)
    if config.batch_size == 1 and ds.size <= BATCH_ONE_MIN_SIZE:
        raise TrainError(
            f"batch 1 needs images larger than {BATCH_ONE_MIN_SIZE}², and {args.dataset} has {ds.size}×{ds.size}; "
            "pass --batch-size 2 or more, or rebuild the dataset with a larger --size"
        )
    if (config.paste > 0 or config.proprio_mask) and not ds.has_masks:
        raise TrainError(
            f"recipe {config.recipe} needs the arms' masks, which {args.dataset} lacks; "
            "rebuild it with `selfsense dataset --masks`, or pick another --recipe"
        )
    g = ds.group(config.group)
    if not g["train"] or not g["validation"]:
        raise TrainError(
            f"group {config.group} has {len(g['train'])} training and {len(g['validation'])} validation items; "
            f"build the dataset from more samples: {args.dataset}"
        )
    run_dir = args.output
    log_path = os.path.join(run_dir, "train.jsonl")
    if os.path.exists(os.path.join(run_dir, "last.safetensors")) or (
        os.path.exists(log_path) and os.path.getsize(log_path) > 0
    ):
        raise TrainError(f"{run_dir} already holds a run; choose another -o")
    normaliser = Normaliser.for_config(ds, g["train"], config)
    ds.use_normaliser(normaliser)
    info = CheckpointInfo(
        format=CHECKPOINT_FORMAT,
        arch=config.arch,
        image_size=ds.size,
        proprio_mean=[float(v) for v in normaliser.mean],
        proprio_std=[float(v) for v in normaliser.std],
        train=config,
        test_scene=g["test_scene"],
    )
    torch.manual_seed(config.seed)
    net = SelfNet(config.arch, info.image_channels())
    if args.init:
        load_init(net, args.init)
    net.to(device).train()
    model = net
    if world > 1:
        model = torch.nn.parallel.DistributedDataParallel(net, device_ids=[device.index] if device.type == "cuda" else None)
    if config.optimiser == "adam":
        optimiser = LibtorchAdam(net.parameters(), lr=config.learning_rate)
    else:
        optimiser = torch.optim.SGD(net.parameters(), lr=config.learning_rate, momentum=0.9)
    weights = class_weights(ds, g["train"]) if config.balance else torch.ones(2)
    weights = weights.to(device)
    sampler = GlobalBatchSampler(ds, g["train"], config, rank, world)
    if rank == 0:
        os.makedirs(run_dir, exist_ok=True)
        log = open(log_path, "a", encoding="utf-8")
    best = -1.0
    for epoch in range(1, config.epochs + 1):
        started = time.monotonic()
        lr = learning_rate(config, epoch)
        for group in optimiser.param_groups:
            group["lr"] = lr
        sampler.set_epoch(epoch)
        if world > 1:
            problem = sampler.check_parts()
            if problem:
                raise TrainError(problem)
        loader = torch.utils.data.DataLoader(
            ds, batch_sampler=sampler, collate_fn=collate, num_workers=args.workers
        )
        seen, correct, loss_sum = 0, 0, 0.0
        for step, (images, proprio, labels, _items) in enumerate(loader):
            images, proprio, labels = images.to(device), proprio.to(device), labels.to(device)
            logits = model(images, proprio)
            global_items = sampler.plan[step].items
            if world == 1:
                loss = F.cross_entropy(logits, labels, weight=weights if config.balance else None)
                batch_loss = loss.item()
                right = int((logits.argmax(-1) == labels).sum().item())
            else:
                # The global batch's (weighted) mean: each process's share of
                # the sum over the global weight, times the world (DDP averages).
                total_weight = float(sum(float(weights[ds.label(i)]) for i in global_items))
                local = (F.cross_entropy(logits, labels, reduction="none") * weights[labels]).sum()
                loss = local / total_weight * world
                figures = torch.stack(
                    [local.detach().double(), (logits.argmax(-1) == labels).sum().double()]
                )
                dist.all_reduce(figures)
                batch_loss = figures[0].item() / total_weight
                right = int(figures[1].item())
            if not math.isfinite(batch_loss):
                raise TrainError(
                    f"the training loss is {batch_loss} at epoch {epoch}, step {step + 1}: training diverged "
                    f"and was stopped before that step changed the weights; train again with a lower --lr: {run_dir}"
                )
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            n = len(global_items)
            seen += n
            loss_sum += batch_loss * n
            correct += right
        train_secs = time.monotonic() - started
        if rank == 0:
            accuracy, validation_loss = validate(net, ds, g["validation"], config.batch_size, device)
            entry = {
                "epoch": epoch,
                "train_loss": loss_sum / max(seen, 1),
                "train_accuracy": correct / max(seen, 1),
                "validation_loss": validation_loss,
                "validation_accuracy": accuracy,
                "learning_rate": lr,
                "samples_per_sec": seen / max(train_secs, 1e-9),
                "seconds": time.monotonic() - started,
            }
            info.epoch = epoch
            info.validation_accuracy = accuracy
            save(os.path.join(run_dir, "last.safetensors"), net, info)
            if accuracy > best:
                best = accuracy
                save(os.path.join(run_dir, "best.safetensors"), net, info)
            log.write(json.dumps(entry, separators=(",", ":")) + "\n")
            log.flush()
            os.fsync(log.fileno())
            print(
                f"epoch {epoch}/{config.epochs}: train loss {entry['train_loss']:.4f}, "
                f"validation accuracy {accuracy:.3f}",
                file=sys.stderr,
            )
    if rank == 0:
        log.close()
        print(f"trained {config.epochs} epochs into {run_dir} (best validation accuracy {best:.3f})")
    return 0


def main(argv=None) -> int:
    args = parse_args(argv)
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1:
        dist.init_process_group("nccl" if args.device == "cuda" else "gloo")
    try:
        return train(args)
    except (DatasetError, CheckpointError, TrainError) as e:
        print(f"selfsense train (PyTorch): error: {e}", file=sys.stderr)
        return 1
    finally:
        if world > 1 and dist.is_initialized():
            dist.destroy_process_group()


if __name__ == "__main__":
    sys.exit(main())

