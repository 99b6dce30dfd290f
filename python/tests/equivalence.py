"""The PyTorch side of model/tests/pytorch.rs.

    equivalence.py logits RUST.safetensors INPUTS.safetensors OUT_DIR
        Loads the Rust checkpoint (its names and shapes must be exactly the
        network's state dict), writes OUT_DIR/logits.safetensors (the
        logits of the Rust weights and of a fresh PyTorch network on the
        inputs) and OUT_DIR/python.safetensors + .json (that network, with
        the Rust checkpoint's description).
    equivalence.py batches DATASET REFERENCE.safetensors RECIPE BATCH SEED MAX_STEPS
        Draws epochs 1 and 2 of RECIPE through GlobalBatchSampler and a
        DataLoader and checks them against the Rust loader's batches:
        items exactly, tensors within 1e-5; and that two ranks' parts make
        up every global batch.
    equivalence.py init OUT.safetensors RECIPE
        Writes a fresh network of RECIPE (seeded) as initial weights.

Exits non-zero, saying what differs, on any disagreement.
"""

import os
import sys
from dataclasses import replace

import torch
from safetensors.torch import load_file, save_file

from selfsense import checkpoint
from selfsense.config import TrainConfig
from selfsense.data import GlobalBatchSampler, Normaliser, SelfsenseDataset, collate
from selfsense.net import SelfNet

TOLERANCE = 1e-5


def fail(message: str) -> None:
    print(message, file=sys.stderr)
    sys.exit(1)


def logits(rust_ckpt: str, inputs_path: str, out: str) -> None:
    os.makedirs(out, exist_ok=True)
    net, info = checkpoint.load(rust_ckpt)
    stored = set(load_file(rust_ckpt))
    if stored != set(net.state_dict()):
        fail(f"names differ: {sorted(stored ^ set(net.state_dict()))[:5]}")
    inputs = load_file(inputs_path)
    net.eval()
    torch.manual_seed(1234)
    fresh = SelfNet(info.arch, info.image_channels())
    # Batch-norm statistics away from 0 and 1, so they are compared too.
    with torch.no_grad():
        for name, value in fresh.state_dict().items():
            if name.endswith("running_mean"):
                value.uniform_(-0.1, 0.1)
            elif name.endswith("running_var"):
                value.uniform_(0.5, 1.5)
    fresh.eval()
    with torch.no_grad():
        result = {
            "rust_weights": net(inputs["images"], inputs["proprio"]).contiguous(),
            "python_weights": fresh(inputs["images"], inputs["proprio"]).contiguous(),
        }
    save_file(result, os.path.join(out, "logits.safetensors"))
    checkpoint.save(os.path.join(out, "python.safetensors"), fresh, info)
    print("exact names and shapes; logits written")


def batches(dataset: str, reference: str, recipe: str, batch_size: str, seed: str, max_steps: str) -> None:
    ds = SelfsenseDataset(dataset)
    config = replace(
        TrainConfig.for_recipe(recipe),
        batch_size=int(batch_size),
        seed=int(seed),
        max_steps_per_epoch=int(max_steps),
    )
    train = ds.group(1)["train"]
    ds.use_normaliser(Normaliser.for_config(ds, train, config))
    want = load_file(reference)
    sampler = GlobalBatchSampler(ds, train, config)
    halves = [GlobalBatchSampler(ds, train, config, rank, 2) for rank in range(2)]
    worst = 0.0
    for epoch in (1, 2):
        sampler.set_epoch(epoch)
        count = int(want[f"e{epoch}.count"][0])
        if len(sampler) != count:
            fail(f"epoch {epoch}: {len(sampler)} batches here, {count} in Rust")
        loader = torch.utils.data.DataLoader(ds, batch_sampler=sampler, collate_fn=collate)
        for k, (images, proprio, labels, items) in enumerate(loader):
            key = f"e{epoch}.b{k}"
            if items != want[f"{key}.items"].tolist():
                fail(f"{key}: items {items} here, {want[f'{key}.items'].tolist()} in Rust")
            if not torch.equal(labels, want[f"{key}.labels"]):
                fail(f"{key}: labels differ")
            for name, ours in (("images", images), ("proprio", proprio)):
                theirs = want[f"{key}.{name}"]
                if ours.shape != theirs.shape:
                    fail(f"{key}.{name}: shape {tuple(ours.shape)} here, {tuple(theirs.shape)} in Rust")
                diff = float((ours - theirs).abs().max())
                worst = max(worst, diff)
                if diff > TOLERANCE:
                    fail(f"{key}.{name}: differs by {diff}")
        for half in halves:
            half.set_epoch(epoch)
        for k, planned in enumerate(sampler.plan):
            joined = [key for half in halves for key in list(half)[k]]
            if [i for i, _ in joined] != planned.items:
                fail(f"epoch {epoch} batch {k}: the two ranks' parts do not make up the global batch")
    print(f"batches agree (largest difference {worst:.1e})")


def init(out: str, recipe: str) -> None:
    config = TrainConfig.for_recipe(recipe)
    torch.manual_seed(77)
    net = SelfNet(config.arch, 4 if config.proprio_mask else 3)
    state = {k: v.contiguous() for k, v in net.state_dict().items()}
    save_file(state, out)
    print(f"initial weights written to {out}")


if __name__ == "__main__":
    commands = {"logits": logits, "batches": batches, "init": init}
    if len(sys.argv) < 2 or sys.argv[1] not in commands:
        fail(__doc__)
    commands[sys.argv[1]](*sys.argv[2:])
