"""The PyTorch side of `selfsense bench pytorch`.

    python -m selfsense.bench loader DATASET --recipe R --batch-size B --seconds S --workers W

Reads a group's training items through `GlobalBatchSampler` and a
`torch.utils.data.DataLoader` (augmented, normalised, collated into
tensors, as training takes them) epoch after epoch for about S seconds,
and prints one JSON line: items read, seconds, items a second. Whole
batches are counted, as the Rust loader's measurement counts them.
"""

import argparse
import json
import sys
import time

import torch

from selfsense.config import RECIPES, TrainConfig
from selfsense.data import DatasetError, GlobalBatchSampler, Normaliser, SelfsenseDataset, collate


def loader(args) -> dict:
    config = TrainConfig.for_recipe(args.recipe)
    config.batch_size = args.batch_size
    config.group = args.group
    ds = SelfsenseDataset(args.dataset)
    if (config.paste > 0 or config.proprio_mask) and not ds.has_masks:
        raise DatasetError(
            f"recipe {args.recipe} needs the arms' masks, which {args.dataset} lacks; "
            "rebuild it with `selfsense dataset --masks`"
        )
    train = ds.group(config.group)["train"]
    ds.use_normaliser(Normaliser.for_config(ds, train, config))
    sampler = GlobalBatchSampler(ds, train, config)
    read, epoch = 0, 0
    started = time.perf_counter()
    while time.perf_counter() - started < args.seconds:
        epoch += 1
        sampler.set_epoch(epoch)
        batches = torch.utils.data.DataLoader(
            ds, batch_sampler=sampler, collate_fn=collate, num_workers=args.workers
        )
        for images, proprio, labels, _ in batches:
            read += len(labels)
            if time.perf_counter() - started >= args.seconds:
                break
    seconds = time.perf_counter() - started
    return {"items": read, "seconds": seconds, "items_per_sec": read / seconds, "epochs": epoch}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m selfsense.bench", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="what", required=True)
    lp = sub.add_parser("loader", help="the dataset read as training reads it")
    lp.add_argument("dataset")
    lp.add_argument("--recipe", choices=RECIPES, default="paper")
    lp.add_argument("--group", type=int, default=1)
    lp.add_argument("--batch-size", type=int, default=64)
    lp.add_argument("--seconds", type=float, default=5.0)
    lp.add_argument("--workers", type=int, default=0)
    lp.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    args = p.parse_args(argv)
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    try:
        print(json.dumps(loader(args)))
    except (DatasetError, OSError) as e:
        print(f"selfsense bench (PyTorch): error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
