"""Training settings and the checkpoint's description, as `model/src/config.rs`
has them: the recipes (`Recipe::config`), `TrainConfig`'s fields in their
serialised names, and `CheckpointInfo`."""

from dataclasses import asdict, dataclass, field, fields, replace

PROPRIO_LEN = 51
"""Proprioception values per sample (17 joints × velocity, effort, position)."""
MIN_PROPRIO_STD = 1e-3
"""Floor of every proprioception standard deviation."""
CHECKPOINT_FORMAT = 1
"""The checkpoint description format written."""
BATCH_ONE_MIN_SIZE = 32
"""Largest image side at which a batch-norm part of one item cannot train."""
RECIPES = ("paper", "reference-code", "selfsense-no-mask", "selfsense")


@dataclass
class TrainConfig:
    """`TrainConfig` of `model/src/config.rs`; defaults are the paper's."""

    recipe: str = "paper"
    arch: str = "paper"
    group: int = 1
    epochs: int = 24
    batch_size: int = 64
    learning_rate: float = 1e-3
    optimiser: str = "adam"
    seed: int = 0
    flip: bool = True
    jitter: float = 0.0
    crop: float = 0.0
    balance: bool = False
    ema: float = 0.0
    image_loss: float = 0.0
    scene_batches: bool = False
    paste: float = 0.0
    proprio_mask: bool = False
    proprio_input: str = "z-scored"
    inputs: str = "both"
    max_steps_per_epoch: int = 0

    @staticmethod
    def for_recipe(recipe: str) -> "TrainConfig":
        """The recipe's settings (group 1, seed 0), as `Recipe::config`."""
        paper = TrainConfig(recipe=recipe)
        if recipe == "paper":
            return paper
        if recipe == "reference-code":
            return replace(
                paper,
                arch="reference-code",
                epochs=25,
                batch_size=1,
                optimiser="sgd-step",
                proprio_input="raw-blocks",
            )
        if recipe == "selfsense-no-mask":
            return replace(paper, flip=False, crop=0.1, balance=True, scene_batches=True)
        if recipe == "selfsense":
            return replace(
                paper,
                flip=False,
                crop=0.1,
                balance=True,
                scene_batches=True,
                paste=0.5,
                jitter=0.2,
                proprio_mask=True,
            )
        raise ValueError(f"no recipe {recipe!r}; recipes are {', '.join(RECIPES)}")

    @staticmethod
    def from_json(value: dict) -> "TrainConfig":
        """From a checkpoint's `train` object (absent fields take defaults)."""
        names = {f.name for f in fields(TrainConfig)}
        return TrainConfig(**{k: v for k, v in value.items() if k in names})

    def to_json(self) -> dict:
        """As serde writes it."""
        return asdict(self)


@dataclass
class CheckpointInfo:
    """What a checkpoint holds besides its weights (NAME.json)."""

    arch: str
    image_size: int
    proprio_mean: list
    proprio_std: list
    train: TrainConfig
    epoch: int = 0
    validation_accuracy: float = 0.0
    test_scene: str = ""
    format: int = CHECKPOINT_FORMAT
    extra: dict = field(default_factory=dict)

    def image_channels(self) -> int:
        """Planes of the network's image input."""
        return 4 if self.train.proprio_mask else 3

    def to_json(self) -> dict:
        """As serde writes `CheckpointInfo`, fields in its order."""
        return {
            "format": self.format,
            "arch": self.arch,
            "image_size": self.image_size,
            "proprio_mean": [float(v) for v in self.proprio_mean],
            "proprio_std": [float(v) for v in self.proprio_std],
            "train": self.train.to_json(),
            "epoch": self.epoch,
            "validation_accuracy": float(self.validation_accuracy),
            "test_scene": self.test_scene,
        }

    @staticmethod
    def from_json(value: dict) -> "CheckpointInfo":
        """From a NAME.json's object."""
        return CheckpointInfo(
            format=value["format"],
            arch=value["arch"],
            image_size=value["image_size"],
            proprio_mean=list(value["proprio_mean"]),
            proprio_std=list(value["proprio_std"]),
            train=TrainConfig.from_json(value["train"]),
            epoch=value["epoch"],
            validation_accuracy=value["validation_accuracy"],
            test_scene=value["test_scene"],
        )
