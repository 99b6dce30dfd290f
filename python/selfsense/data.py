"""A selfsense dataset as PyTorch reads it, exactly as the Rust loader does.

`SelfsenseDataset` memory-maps a dataset directory (`images.u8`,
`proprio.f32`, `masks.u8` and `manifest.json`, or the shards of a manifest
of format 2) read-only and checks its file sizes against the manifest.
`Normaliser` is `model/src/data.rs`'s: ImageNet normalisation of the images,
the proprioception z-scored by the training split's statistics (or raw, in
the reference code's three blocks), ablations zeroed. `Augment` and
`epoch_plan` draw an epoch's batches and augmentations from the project's
generator in the order `model/src/train.rs::epoch_plan` draws them, so a
seed gives the same batches and tensors on both sides; `GlobalBatchSampler`
hands each DistributedDataParallel rank its part of every global batch.

The arithmetic follows the Rust code's types: float32 where it is f32,
float64 (Python floats) where it is f64.
"""

import bisect
import json
import os
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
import torch

from .config import BATCH_ONE_MIN_SIZE, MIN_PROPRIO_STD, PROPRIO_LEN, TrainConfig
from .rng import Rng, shuffle

F32 = np.float32
IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], dtype=F32)
"""ImageNet channel means (RGB), as torchvision normalises."""
IMAGENET_STD = np.array([0.229, 0.224, 0.225], dtype=F32)
"""ImageNet channel standard deviations (RGB)."""
FORMATS = (1, 2)
"""The manifest formats read."""
MIN_IMAGE_SIZE = 16
MAX_IMAGE_SIZE = 1024
JOINTS = PROPRIO_LEN // 3


class DatasetError(ValueError):
    """A dataset that cannot be read as it is: the message says what is
    wrong, what to do, then the file."""


def _rebuild(problem: str, path: str) -> DatasetError:
    return DatasetError(f"{problem}; rebuild the dataset with `selfsense dataset`: {path}")


@dataclass
class _Shard:
    start: int
    samples: int
    images: np.ndarray
    proprio: np.ndarray
    masks: Optional[np.ndarray]


def _memmap(path: str, dtype, records: int, shape: tuple) -> np.ndarray:
    """`records` records of `shape` from `path`, read-only, after checking
    that the file holds exactly that many bytes."""
    record_bytes = int(np.prod(shape)) * np.dtype(dtype).itemsize
    want = records * record_bytes
    try:
        have = os.path.getsize(path)
    except OSError as e:
        raise _rebuild(f"cannot read {os.path.basename(path)} ({e.strerror})", path) from None
    if have != want:
        raise _rebuild(
            f"{os.path.basename(path)} has {have} bytes, and the manifest's {records} samples "
            f"of {record_bytes} bytes need {want}",
            path,
        )
    if records == 0:
        return np.zeros((0, *shape), dtype=dtype)
    return np.memmap(path, dtype=dtype, mode="r", shape=(records, *shape))


class SelfsenseDataset(torch.utils.data.Dataset):
    """A dataset directory, memory-mapped.

    Indexing by an item number gives that item un-augmented; by a pair
    `(item, Augment)` (what `GlobalBatchSampler` yields), augmented. Each
    entry is `(image [C, S, S] float32, proprio [51] float32, label int64,
    item int)`, normalised by `normaliser` (set it with `use_normaliser`;
    the identity until then).
    """

    def __init__(self, directory: str) -> None:
        self.dir = os.fspath(directory)
        manifest_path = os.path.join(self.dir, "manifest.json")
        try:
            with open(manifest_path, "rb") as f:
                manifest = json.loads(f.read())
        except OSError as e:
            raise DatasetError(
                f"cannot read the dataset manifest ({e.strerror}); give a directory "
                f"`selfsense dataset` built: {manifest_path}"
            ) from None
        except (ValueError, UnicodeDecodeError) as e:
            raise _rebuild(f"the manifest does not parse ({e})", manifest_path) from None
        if not isinstance(manifest, dict):
            raise _rebuild("the manifest is not a JSON object", manifest_path)
        fmt = manifest.get("format")
        if fmt not in FORMATS:
            raise _rebuild(
                f"the manifest's format is {fmt}, and this reader reads formats "
                f"{' and '.join(map(str, FORMATS))}",
                manifest_path,
            )
        try:
            self._parse(manifest)
        except (KeyError, TypeError, ValueError) as e:
            if isinstance(e, DatasetError):
                raise
            raise _rebuild(f"the manifest lacks or mistypes a field ({e!r})", manifest_path) from None
        problem = self._validate()
        if problem:
            raise _rebuild(problem, manifest_path)
        self._open_files(manifest, manifest_path)
        self.normaliser = Normaliser.identity(False)

    def _parse(self, manifest: dict) -> None:
        self.manifest = manifest
        self.size = int(manifest["size"])
        self.sessions = [str(s["scene"]) for s in manifest["sessions"]]
        samples = manifest["samples"]
        self.sample_tags = [str(s["tag"]) for s in samples]
        self.sample_sessions = [int(s["session"]) for s in samples]
        items = manifest["items"]
        self.item_image = [int(i["image"]) for i in items]
        self.item_proprio = [int(i["proprio"]) for i in items]
        self.item_tag = [str(i["tag"]) for i in items]
        self.groups = {
            int(g["number"]): {
                "train": [int(i) for i in g["train"]],
                "validation": [int(i) for i in g["validation"]],
                "test": [int(i) for i in g["test"]],
                "test_scene": str(g["test_scene"]),
            }
            for g in manifest["groups"]
        }
        self.has_masks = bool(manifest.get("masks", False))

    def _validate(self) -> Optional[str]:
        if not MIN_IMAGE_SIZE <= self.size <= MAX_IMAGE_SIZE:
            return f"the manifest's image size is {self.size}, outside {MIN_IMAGE_SIZE} to {MAX_IMAGE_SIZE}"
        n_samples, n_items = len(self.sample_tags), len(self.item_image)
        for i, s in enumerate(self.sample_sessions):
            if not 0 <= s < len(self.sessions):
                return f"sample {i}'s session is {s}, and the dataset has {len(self.sessions)} sessions"
        for i, (a, b) in enumerate(zip(self.item_image, self.item_proprio)):
            if not (0 <= a < n_samples and 0 <= b < n_samples):
                return f"item {i} names samples {a} and {b}, and the dataset has {n_samples}"
        for number, g in self.groups.items():
            for split in ("train", "validation", "test"):
                bad = [i for i in g[split] if not 0 <= i < n_items]
                if bad:
                    return f"group {number}'s {split} names item {bad[0]}, and the dataset has {n_items}"
        return None

    def _open_files(self, manifest: dict, manifest_path: str) -> None:
        s = self.size
        shards = manifest.get("shards")
        if shards is None:
            shards = [
                {
                    "samples": len(self.sample_tags),
                    "images": "images.u8",
                    "proprio": "proprio.f32",
                    **({"masks": "masks.u8"} if self.has_masks else {}),
                }
            ]
        elif not isinstance(shards, list):
            raise _rebuild("the manifest's shards are not a list", manifest_path)
        self.shards: list = []
        start = 0
        seen: set = set()
        for k, shard in enumerate(shards):
            try:
                n = int(shard["samples"])
                names = {key: shard.get(key) for key in ("images", "proprio", "masks")}
            except (KeyError, TypeError, ValueError):
                raise _rebuild(f"shard {k} lacks its samples or file names", manifest_path) from None
            if names["images"] is None or names["proprio"] is None:
                raise _rebuild(f"shard {k} lacks its samples or file names", manifest_path)
            if n <= 0:
                raise _rebuild(f"shard {k} holds no samples", manifest_path)
            if self.has_masks != (names["masks"] is not None):
                have = "has a" if names["masks"] is not None else "has no"
                says = "has" if self.has_masks else "has no"
                raise _rebuild(f"shard {k} {have} mask file, and the manifest says the dataset {says} masks", manifest_path)
            for name in names.values():
                if name is None:
                    continue
                if not isinstance(name, str) or name in ("", ".", "..") or "/" in name or "\\" in name:
                    raise _rebuild(f"shard {k}'s file {name!r} is not a file name in the dataset directory", manifest_path)
                if name in seen:
                    raise _rebuild(f"shard {k}'s file {name!r} is named twice", manifest_path)
                seen.add(name)
            path = lambda name: os.path.join(self.dir, name)  # noqa: E731
            self.shards.append(
                _Shard(
                    start=start,
                    samples=n,
                    images=_memmap(path(names["images"]), np.uint8, n, (s, s, 3)),
                    proprio=_memmap(path(names["proprio"]), F32, n, (PROPRIO_LEN,)),
                    masks=_memmap(path(names["masks"]), np.uint8, n, (s, s)) if self.has_masks else None,
                )
            )
            start += n
        if start != len(self.sample_tags):
            raise _rebuild(
                f"the shards hold {start} samples, and the manifest lists {len(self.sample_tags)}",
                manifest_path,
            )
        self._starts = [shard.start for shard in self.shards]
        for shard in self.shards:
            if not np.isfinite(shard.proprio).all():
                raise _rebuild("a proprioception value is not a finite number", manifest_path)

    def _locate(self, sample: int):
        k = bisect.bisect_right(self._starts, sample) - 1
        shard = self.shards[k]
        return shard, sample - shard.start

    def image(self, sample: int) -> np.ndarray:
        """Sample `sample`'s image, RGB bytes `[S, S, 3]` (a view of the file)."""
        shard, i = self._locate(sample)
        return shard.images[i]

    def mask(self, sample: int) -> np.ndarray:
        """Sample `sample`'s arm mask, `[S, S]` bytes 0 (no arm) to 255."""
        if not self.has_masks:
            raise DatasetError(
                f"the dataset has no arm masks; rebuild it with `selfsense dataset --masks`: {self.dir}"
            )
        shard, i = self._locate(sample)
        return shard.masks[i]

    def proprio(self, sample: int) -> np.ndarray:
        """Sample `sample`'s 51 proprioception values (stored order)."""
        shard, i = self._locate(sample)
        return shard.proprio[i]

    def label(self, item: int) -> int:
        """1 self, 0 environment."""
        return int(self.item_tag[item] == "self")

    def group(self, number: int) -> dict:
        """Group `number`'s `train`, `validation` and `test` item lists and its test scene."""
        if number not in self.groups:
            raise DatasetError(
                f"the dataset has no group {number}; groups are 1 to 4 (test scene front "
                f"computers, front towel, in lab, front glass): {self.dir}"
            )
        return self.groups[number]

    def use_normaliser(self, normaliser: "Normaliser") -> None:
        """Normalise every entry with `normaliser` from now on."""
        self.normaliser = normaliser

    def __len__(self) -> int:
        return len(self.item_image)

    def __getitem__(self, key):
        if isinstance(key, tuple):
            item, augment = key
        else:
            item, augment = key, Augment()
        image, proprio = entry(self, int(item), self.normaliser, augment)
        return (
            torch.from_numpy(image),
            torch.from_numpy(proprio),
            torch.tensor(self.label(item), dtype=torch.int64),
            int(item),
        )


class Normaliser:
    """Per-value statistics of the training split's proprioception, the
    layout and the inputs seen, as `Normaliser` in `model/src/data.rs`."""

    def __init__(self, mean, std, proprio_mask: bool, proprio_input: str = "z-scored", inputs: str = "both"):
        self.mean = np.asarray(mean, dtype=F32)
        self.std = np.asarray(std, dtype=F32)
        self.proprio_mask = proprio_mask
        self.proprio_input = proprio_input
        self.inputs = inputs

    @staticmethod
    def identity(proprio_mask: bool) -> "Normaliser":
        """Values raw, in the stored layout, both inputs seen."""
        return Normaliser(np.zeros(PROPRIO_LEN, F32), np.ones(PROPRIO_LEN, F32), proprio_mask)

    @staticmethod
    def fit(ds: SelfsenseDataset, items: list) -> "Normaliser":
        """From the proprioception of `items`: float64 sums in item order,
        means and standard deviations (floored) as float32."""
        if not items:
            raise DatasetError("the training split is empty; build the dataset from more sessions")
        total = np.zeros(PROPRIO_LEN, np.float64)
        squares = np.zeros(PROPRIO_LEN, np.float64)
        chunk = 4096
        for at in range(0, len(items), chunk):
            values = np.stack([ds.proprio(ds.item_proprio[i]) for i in items[at : at + chunk]]).astype(np.float64)
            # Sequential sums (cumsum adds row after row, as the Rust loop
            # does; numpy's sum would add pairwise).
            rows = values.copy()
            rows[0] += total
            sq = values * values
            sq[0] += squares
            total = np.cumsum(rows, axis=0)[-1]
            squares = np.cumsum(sq, axis=0)[-1]
        n = float(len(items))
        mean = (total / n).astype(F32)
        m = total / n
        std = np.sqrt(np.maximum(squares / n - m * m, 0.0)).astype(F32)
        std = np.maximum(std, F32(MIN_PROPRIO_STD))
        return Normaliser(mean, std, False)

    @staticmethod
    def for_config(ds: SelfsenseDataset, items: list, config: TrainConfig) -> "Normaliser":
        """Statistics of `items` when `config` z-scores, the identity when raw."""
        if config.proprio_input == "z-scored":
            fitted = Normaliser.fit(ds, items)
        else:
            if not items:
                raise DatasetError("the training split is empty; build the dataset from more sessions")
            fitted = Normaliser.identity(False)
        return Normaliser(fitted.mean, fitted.std, config.proprio_mask, config.proprio_input, config.inputs)

    def sees_image(self) -> bool:
        """Whether the image planes reach the network."""
        return self.inputs != "proprio-only"

    def apply(self, values: np.ndarray) -> np.ndarray:
        """Stored values `[..., 51]` to what the network takes (float32)."""
        out = (np.asarray(values, dtype=F32) - self.mean) / self.std
        if self.proprio_input == "raw-blocks":
            out = np.concatenate([out[..., 0::3], out[..., 1::3], out[..., 2::3]], axis=-1)
        if self.inputs == "image-only":
            out = np.zeros_like(out)
        return out.astype(F32, copy=False)


@dataclass
class AugmentSettings:
    """How training images are varied, as `AugmentSettings`."""

    flip: bool = False
    jitter: float = 0.0
    crop: float = 0.0
    paste_probability: float = 0.0
    backgrounds: Optional[list] = None
    """Samples whose images may serve as backgrounds; None: no pasting."""

    @staticmethod
    def for_config(config: TrainConfig, backgrounds: Optional[list]) -> "AugmentSettings":
        """`config`'s settings with the background list (`paste_backgrounds`)."""
        return AugmentSettings(
            flip=config.flip,
            jitter=config.jitter,
            crop=config.crop,
            paste_probability=config.paste,
            backgrounds=backgrounds if config.paste > 0 else None,
        )


@dataclass
class Augment:
    """What is done to one training image before normalisation."""

    mirror: bool = False
    gain: tuple = (F32(1.0), F32(1.0), F32(1.0))
    contrast: np.float32 = F32(1.0)
    zoom: np.float32 = F32(1.0)
    origin: tuple = (F32(0.0), F32(0.0))
    background: Optional[int] = None

    @staticmethod
    def sample(rng: Rng, settings: AugmentSettings) -> "Augment":
        """A random augmentation, drawn as `Augment::sample` draws it."""
        a = Augment(mirror=settings.flip and rng.chance(0.5))
        jitter = F32(settings.jitter)
        if jitter > 0:
            j = float(jitter)
            brightness = F32(rng.range(1.0 - j, 1.0 + j))
            a.gain = tuple(brightness * F32(rng.range(1.0 - j / 2.0, 1.0 + j / 2.0)) for _ in range(3))
            a.contrast = F32(rng.range(1.0 - j, 1.0 + j))
        crop = F32(settings.crop)
        if crop > 0:
            c = float(min(crop, F32(0.9)))
            zoom = rng.range(1.0 - c, 1.0)
            a.zoom = F32(zoom)
            a.origin = (F32(rng.range(0.0, 1.0 - zoom)), F32(rng.range(0.0, 1.0 - zoom)))
        return a

    def source_pixels(self, size: int):
        """For each output column and row, the source column and row."""
        zoom = F32(min(max(self.zoom, F32(0.0)), F32(1.0)))
        index = np.arange(size, dtype=F32)

        def pick(i: np.ndarray, origin) -> np.ndarray:
            at = F32(origin) * F32(size) + (i + F32(0.5)) * zoom
            return np.minimum(np.maximum(at, F32(0.0)).astype(np.int64), size - 1)

        xs = index[::-1].copy() if self.mirror else index
        return pick(xs, self.origin[0]), pick(index, self.origin[1])


def background_for(ds: SelfsenseDataset, item: int, settings: AugmentSettings, rng: Rng) -> Optional[int]:
    """A background for `item`, drawn as `background_for` draws it."""
    if settings.backgrounds is None:
        return None
    shows_arms = ds.sample_tags[ds.item_image[item]] == "self"
    if not shows_arms or not settings.backgrounds or not rng.chance(float(F32(settings.paste_probability))):
        return None
    return settings.backgrounds[rng.below(len(settings.backgrounds))]


def augments_for(ds: SelfsenseDataset, items: list, settings: AugmentSettings, rng: Rng) -> list:
    """One batch's augmentations, item by item."""
    out = []
    for i in items:
        a = Augment.sample(rng, settings)
        a.background = background_for(ds, i, settings, rng)
        out.append(a)
    return out


def composite(image: np.ndarray, background: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """`mask·image + (1 - mask)·background`, bytes rounded as the Rust code does."""
    m = mask.astype(np.uint32)[..., None]
    out = (m * image.astype(np.uint32) + (255 - m) * background.astype(np.uint32) + 127) // 255
    return out.astype(np.uint8)


def normalise_image(pixels: np.ndarray, augment: Augment) -> np.ndarray:
    """RGB HWC bytes to a normalised CHW float32 image, augmented."""
    size = pixels.shape[0]
    contrast = F32(augment.contrast)
    gain = np.array(augment.gain, dtype=F32)
    scale = (contrast * gain) / (F32(255.0) * IMAGENET_STD)
    shift = (IMAGENET_MEAN - F32(0.5) * (F32(1.0) - contrast) * gain) / IMAGENET_STD
    columns, rows = augment.source_pixels(size)
    picked = np.asarray(pixels)[np.ix_(rows, columns)].astype(F32)
    out = picked * scale - shift
    return np.ascontiguousarray(out.transpose(2, 0, 1))


def normalise_mask(mask: np.ndarray, augment: Augment) -> np.ndarray:
    """A mask's bytes to a float32 plane, -1 (no arm) to 1, cropped and mirrored."""
    columns, rows = augment.source_pixels(mask.shape[0])
    return np.asarray(mask)[np.ix_(rows, columns)].astype(F32) / F32(127.5) - F32(1.0)


def entry(ds: SelfsenseDataset, item: int, normaliser: Normaliser, augment: Augment):
    """Item `item`'s network input: image `[C, S, S]` and proprioception `[51]`."""
    image_sample = ds.item_image[item]
    pixels = ds.image(image_sample)
    if augment.background is not None:
        pixels = composite(pixels, ds.image(augment.background), ds.mask(image_sample))
    image = normalise_image(pixels, augment)
    if normaliser.proprio_mask:
        plane = normalise_mask(ds.mask(ds.item_proprio[item]), augment)
        image = np.concatenate([image, plane[None]], axis=0)
    if not normaliser.sees_image():
        image = np.zeros_like(image)
    proprio = normaliser.apply(ds.proprio(ds.item_proprio[item]))
    return image, proprio


def batches_of(items: list, batch_size: int) -> list:
    """`items` cut into batches, a lone last item joining the batch before it."""
    step = max(batch_size, 1)
    batches = [list(items[i : i + step]) for i in range(0, len(items), step)]
    if batch_size > 1 and len(batches) > 1 and len(batches[-1]) == 1:
        batches[-2].extend(batches.pop())
    return batches


def scene_batches(ds: SelfsenseDataset, items: list, batch_size: int, rng: Rng) -> list:
    """Batches that each hold one scene's items, as `train::scene_batches`."""
    groups: dict = {}
    for i in items:
        scene = ds.sessions[ds.sample_sessions[ds.item_image[i]]]
        groups.setdefault(scene, []).append(i)
    batches = []
    for scene in sorted(groups, key=lambda s: s.encode()):
        members = groups[scene]
        shuffle(members, rng)
        batches.extend(batches_of(members, batch_size))
    shuffle(batches, rng)
    return batches


def paste_backgrounds(ds: SelfsenseDataset, train: list) -> list:
    """The training split's environment images (each once, in order)."""
    images = {ds.item_image[i] for i in train if 0 <= i < len(ds.item_image)}
    return sorted(s for s in images if ds.sample_tags[s] == "environment")


@dataclass
class PlannedBatch:
    """One global training batch: its items and each item's augmentation."""

    items: list
    augment: list = field(default_factory=list)


def limit_items(available: int, config: TrainConfig) -> int:
    """Items of the training split used an epoch (`max_steps_per_epoch`)."""
    if config.max_steps_per_epoch > 0:
        return min(available, config.max_steps_per_epoch * config.batch_size)
    return available


def epoch_plan(ds: SelfsenseDataset, train: list, config: TrainConfig, epoch: int) -> list:
    """Epoch `epoch` (1-based): the global batches and their augmentations,
    as `model/src/train.rs::epoch_plan` draws them."""
    items = list(train[: limit_items(len(train), config)])
    settings = AugmentSettings.for_config(config, paste_backgrounds(ds, train) if config.paste > 0 else None)
    rng = Rng(config.seed, 1000 + epoch)
    if config.scene_batches:
        batches = scene_batches(ds, items, config.batch_size, Rng(config.seed, 2000 + epoch))
    else:
        shuffle(items, rng)
        batches = batches_of(items, config.batch_size)
    return [PlannedBatch(b, augments_for(ds, b, settings, rng)) for b in batches]


def part(batch: list, rank: int, world: int) -> list:
    """Rank `rank`'s contiguous part of a global batch of `world` parts
    (the first `len % world` parts one longer)."""
    n, extra = divmod(len(batch), world)
    start = rank * n + min(rank, extra)
    return batch[start : start + n + (1 if rank < extra else 0)]


class GlobalBatchSampler(torch.utils.data.Sampler):
    """A batch sampler over an epoch's plan: each step one global batch of
    the Rust trainer's epoch, of which this rank takes its part, as
    `(item, Augment)` keys for `SelfsenseDataset`. With one process the part
    is the whole batch; with N each global batch is split N ways, so 1 or N
    processes train on the same global batches. Call `set_epoch` before
    each epoch."""

    def __init__(self, ds: SelfsenseDataset, train: list, config: TrainConfig, rank: int = 0, world: int = 1):
        self.ds, self.train, self.config = ds, list(train), config
        self.rank, self.world = rank, world
        self.plan: list = []

    def set_epoch(self, epoch: int) -> None:
        """Draws epoch `epoch`'s (1-based) plan."""
        self.plan = epoch_plan(self.ds, self.train, self.config, epoch)

    def check_parts(self) -> Optional[str]:
        """A problem with splitting this plan's batches `world` ways, if any:
        a rank would get no item, or one item where batch normalisation of
        one value per channel is undefined."""
        smallest = 2 if self.ds.size <= BATCH_ONE_MIN_SIZE else 1
        for k, b in enumerate(self.plan):
            if len(b.items) // self.world < smallest:
                return (
                    f"global batch {k + 1} has {len(b.items)} items, too few to give each of "
                    f"{self.world} processes {smallest}; pass a larger --batch-size or run fewer processes"
                )
        return None

    def __iter__(self):
        for b in self.plan:
            keys = list(zip(b.items, b.augment))
            yield part(keys, self.rank, self.world)

    def __len__(self) -> int:
        return len(self.plan)


def collate(entries: list):
    """Stacks `SelfsenseDataset` entries into `(images, proprio, labels, items)`."""
    images = torch.stack([e[0] for e in entries])
    proprio = torch.stack([e[1] for e in entries])
    labels = torch.stack([e[2] for e in entries])
    return images, proprio, labels, [e[3] for e in entries]


def load_batch(ds: SelfsenseDataset, items: list, normaliser: Normaliser, augment: Optional[list] = None):
    """The batch of `items` (augmented by `augment` when given) as tensors."""
    augment = augment or [Augment()] * len(items)
    pairs = [entry(ds, i, normaliser, a) for i, a in zip(items, augment)]
    images = torch.from_numpy(np.stack([p[0] for p in pairs]))
    proprio = torch.from_numpy(np.stack([p[1] for p in pairs]))
    labels = torch.tensor([ds.label(i) for i in items], dtype=torch.int64)
    return images, proprio, labels


def class_weights(ds: SelfsenseDataset, items: list) -> torch.Tensor:
    """`n / (2 n_class)` per class (environment first; an absent class 1), float32."""
    counts = [0, 0]
    for i in items:
        counts[ds.label(i)] += 1
    n = F32(sum(counts))
    return torch.tensor([F32(1.0) if c == 0 else n / (F32(2.0) * F32(c)) for c in counts], dtype=torch.float32)


__all__ = [
    "Augment",
    "AugmentSettings",
    "DatasetError",
    "GlobalBatchSampler",
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "Normaliser",
    "PlannedBatch",
    "SelfsenseDataset",
    "batches_of",
    "class_weights",
    "collate",
    "epoch_plan",
    "load_batch",
    "paste_backgrounds",
    "scene_batches",
]
