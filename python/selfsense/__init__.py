"""selfsense for PyTorch.

Reads the datasets `selfsense dataset` builds and the checkpoints
`selfsense train` writes, and trains the same networks with the same
batches and augmentations, on one process or under torchrun with
DistributedDataParallel:

- `selfsense.rng`: the project's seeded generator (xoshiro256**), bit-exact;
- `selfsense.data`: `SelfsenseDataset`, `Normaliser`, `epoch_plan`,
  `GlobalBatchSampler`;
- `selfsense.net`: `SelfNet` (paper and reference-code networks);
- `selfsense.checkpoint`: `save`, `load`;
- `selfsense.train`: the trainer (`python -m selfsense.train --help`).
"""

__all__ = ["checkpoint", "config", "data", "net", "rng"]
