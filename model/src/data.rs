//! From a built dataset to tensors: ImageNet normalisation, proprioception
//! normalised by the training split's statistics, random horizontal flips,
//! and a prefetching loader so reading never waits on compute or the other
//! way round.

use std::sync::Arc;

use selfsense_body::rng::Rng;
use selfsense_labeler::Tag;
use selfsense_labeler::dataset::{DatasetReader, Item};
use tch::{Device, Kind, Tensor};

use crate::config::{Inputs, ProprioInput, TrainConfig};
use crate::error::{Error, Result};

/// Proprioception values per sample (17 joints × velocity, effort, position).
pub const PROPRIO_LEN: usize = selfsense_labeler::dataset::PROPRIO_LEN;
/// ImageNet channel means (RGB), as torchvision normalises.
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// ImageNet channel standard deviations (RGB).
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// Per-value statistics of the training split's proprioception.
#[derive(Debug, Clone, PartialEq)]
pub struct Normaliser {
    /// Means, 51.
    pub mean: Vec<f32>,
    /// Standard deviations (floored), 51.
    pub std: Vec<f32>,
    /// Whether the network also takes the proprioception's arm mask as a
    /// fourth image plane (`TrainConfig::proprio_mask`).
    pub proprio_mask: bool,
    /// How the values are laid out for the network (`TrainConfig::proprio_input`).
    pub input: ProprioInput,
    /// Which inputs the network sees (`TrainConfig::inputs`).
    pub inputs: Inputs,
}

impl Normaliser {
    /// The identity: values raw, in the stored layout, both inputs seen.
    #[must_use]
    pub fn identity(proprio_mask: bool) -> Self {
        Self {
            mean: vec![0.0; PROPRIO_LEN],
            std: vec![1.0; PROPRIO_LEN],
            proprio_mask,
            input: ProprioInput::ZScored,
            inputs: Inputs::Both,
        }
    }

    /// For `config`: statistics from the proprioception of `items` (the
    /// training split) when it z-scores, the identity when it feeds raw
    /// values; its layout, mask plane and inputs as `config` says.
    ///
    /// # Errors
    /// An item is out of range or `items` is empty.
    pub fn for_config(
        reader: &DatasetReader,
        items: &[usize],
        config: &TrainConfig,
    ) -> Result<Self> {
        let fitted = match config.proprio_input {
            ProprioInput::ZScored => Self::fit(reader, items)?,
            ProprioInput::RawBlocks => {
                if items.is_empty() {
                    return Err(empty_training_split());
                }
                Self::identity(false)
            }
        };
        Ok(Self {
            proprio_mask: config.proprio_mask,
            input: config.proprio_input,
            inputs: config.inputs,
            ..fitted
        })
    }

    /// Whether the image planes reach the network (not in a
    /// proprioception-only ablation).
    #[must_use]
    pub fn sees_image(&self) -> bool {
        self.inputs != Inputs::ProprioOnly
    }

    /// From the proprioception of `items` (the training split).
    ///
    /// # Errors
    /// An item is out of range or `items` is empty.
    pub fn fit(reader: &DatasetReader, items: &[usize]) -> Result<Self> {
        if items.is_empty() {
            return Err(empty_training_split());
        }
        let mut sum = [0f64; PROPRIO_LEN];
        let mut sq = [0f64; PROPRIO_LEN];
        for &i in items {
            let item = item(reader, i)?;
            for (k, v) in reader.proprio(item.proprio).iter().enumerate() {
                sum[k] += f64::from(*v);
                sq[k] += f64::from(*v) * f64::from(*v);
            }
        }
        let n = items.len() as f64;
        let mean: Vec<f32> = sum.iter().map(|s| (s / n) as f32).collect();
        let std = sq
            .iter()
            .zip(&sum)
            .map(|(q, s)| {
                let m = s / n;
                ((q / n - m * m).max(0.0).sqrt() as f32).max(crate::config::MIN_PROPRIO_STD)
            })
            .collect();
        Ok(Self {
            mean,
            std,
            ..Self::identity(false)
        })
    }

    /// Turns stored values (one sample's 51, or several samples' one after
    /// another) into what the network takes, in place: each value less its
    /// mean over its deviation, reordered into three blocks for
    /// [`ProprioInput::RawBlocks`], zeroed for [`Inputs::ImageOnly`].
    pub fn apply(&self, values: &mut [f32]) {
        for (k, v) in values.iter_mut().enumerate() {
            *v = (*v - self.mean[k % PROPRIO_LEN]) / self.std[k % PROPRIO_LEN];
        }
        if self.input == ProprioInput::RawBlocks {
            for sample in values.chunks_exact_mut(PROPRIO_LEN) {
                if let Ok(p) = selfsense_labeler::proprio::Proprio::from_slice(sample) {
                    sample.copy_from_slice(&p.in_blocks());
                }
            }
        }
        if self.inputs == Inputs::ImageOnly {
            values.fill(0.0);
        }
    }
}

fn empty_training_split() -> Error {
    Error::InvalidArgument(
        "the training split is empty; build the dataset from more sessions".to_owned(),
    )
}

/// One batch, on the CPU, ready to move to the device.
#[derive(Debug)]
pub struct Batch {
    /// `[N, 3, S, S]` float, ImageNet-normalised (`[N, 4, S, S]` with the
    /// proprioception's mask behind the colour planes).
    pub images: Tensor,
    /// `[N, 51]` float, normalised.
    pub proprio: Tensor,
    /// `[N]` int64: 1 self, 0 environment.
    pub labels: Tensor,
    /// The dataset items, in order.
    pub items: Vec<usize>,
}

impl Batch {
    /// The batch on `device`.
    pub fn to(&self, device: Device) -> (Tensor, Tensor, Tensor) {
        (
            self.images.to_device(device),
            self.proprio.to_device(device),
            self.labels.to_device(device),
        )
    }
}

/// Item `i` of the dataset.
///
/// # Errors
/// `i` is outside the dataset.
pub fn item(reader: &DatasetReader, i: usize) -> Result<&Item> {
    reader
        .manifest()
        .items
        .get(i)
        .ok_or_else(|| Error::InvalidArgument(format!("item {i} out of range")))
}

/// What is done to one training image before normalisation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Augment {
    /// Mirror left–right.
    pub mirror: bool,
    /// Per-channel gain (brightness and colour balance), 1 for none.
    pub gain: [f32; 3],
    /// Contrast about mid-grey, 1 for none.
    pub contrast: f32,
    /// Side of the square window kept, as a fraction of the image (1: the
    /// whole image); the window is scaled back to the full size.
    pub zoom: f32,
    /// Top-left corner of that window, as fractions of the image side,
    /// each in `0..=1 - zoom`.
    pub origin: [f32; 2],
    /// Paste the image's arms (by its mask) onto this sample's image, which
    /// shows no arm: the arms seen against another background.
    pub background: Option<usize>,
}

impl Default for Augment {
    fn default() -> Self {
        Self {
            mirror: false,
            gain: [1.0; 3],
            contrast: 1.0,
            zoom: 1.0,
            origin: [0.0; 2],
            background: None,
        }
    }
}

/// Background replacement: self images' arms, cut out by their kinematic
/// masks, pasted onto environment images (`train --paste`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Paste {
    /// Chance that a training item whose image shows the arms gets a new
    /// background.
    pub probability: f32,
    /// Samples whose images may serve as backgrounds (they show no arm).
    pub backgrounds: Vec<usize>,
}

/// How training images are varied (none of it is in the paper except the
/// flips).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct AugmentSettings {
    /// Mirror half of the images left–right.
    pub flip: bool,
    /// Colour jitter, see [`Augment::sample`].
    pub jitter: f32,
    /// Random crops keeping a window of side `1 - crop … 1` of the image.
    pub crop: f32,
    /// Arms pasted onto other backgrounds, see [`Paste`].
    pub paste: Option<Arc<Paste>>,
}

impl Augment {
    /// A random augmentation: a mirror with probability ½ when `flip`;
    /// with `jitter` > 0 brightness × (1 ± jitter), each channel × (1 ± jitter/2)
    /// and contrast × (1 ± jitter); with `crop` > 0 a square window of side
    /// `1 - crop … 1` of the image at a random place.
    pub fn sample(rng: &mut Rng, settings: &AugmentSettings) -> Self {
        let mut a = Self {
            mirror: settings.flip && rng.chance(0.5),
            ..Self::default()
        };
        if settings.jitter > 0.0 {
            let j = f64::from(settings.jitter);
            let brightness = rng.range(1.0 - j, 1.0 + j) as f32;
            a.gain = std::array::from_fn(|_| {
                brightness * rng.range(1.0 - j / 2.0, 1.0 + j / 2.0) as f32
            });
            a.contrast = rng.range(1.0 - j, 1.0 + j) as f32;
        }
        if settings.crop > 0.0 {
            let c = f64::from(settings.crop.min(0.9));
            let zoom = rng.range(1.0 - c, 1.0);
            a.zoom = zoom as f32;
            a.origin = [
                rng.range(0.0, 1.0 - zoom) as f32,
                rng.range(0.0, 1.0 - zoom) as f32,
            ];
        }
        a
    }
}

impl Augment {
    /// For each output column and row, the source column and row it
    /// samples: the window's pixel under its centre, mirrored when asked.
    fn source_pixels(&self, size: usize) -> (Vec<usize>, Vec<usize>) {
        let zoom = self.zoom.clamp(0.0, 1.0);
        let pick = |i: usize, origin: f32| -> usize {
            ((origin * size as f32 + (i as f32 + 0.5) * zoom) as usize).min(size - 1)
        };
        let columns = (0..size)
            .map(|x| pick(if self.mirror { size - 1 - x } else { x }, self.origin[0]))
            .collect();
        let rows = (0..size).map(|y| pick(y, self.origin[1])).collect();
        (columns, rows)
    }
}

/// Converts one-byte masks (`n` of `size²`, 0–255) to a float plane each,
/// -1 (no arm) to 1 (all arm), with `augment[k]`'s crop and mirror applied
/// to mask `k` as [`normalise_images`] applies them to image `k`.
#[must_use]
pub fn normalise_masks(masks: &[u8], n: usize, size: usize, augment: &[Augment]) -> Vec<f32> {
    let plane = size * size;
    let mut out = vec![0f32; n * plane];
    for (k, (src, dst)) in masks
        .chunks_exact(plane)
        .zip(out.chunks_exact_mut(plane))
        .enumerate()
    {
        let a = augment.get(k).copied().unwrap_or_default();
        let (columns, rows) = a.source_pixels(size);
        for (y, &sy) in rows.iter().enumerate() {
            for (x, &sx) in columns.iter().enumerate() {
                dst[y * size + x] = f32::from(src[sy * size + sx]) / 127.5 - 1.0;
            }
        }
    }
    out
}

/// `[N, 3, S, S]` images, with the masks' plane `[N, 1, S, S]` joined
/// behind their colour planes when given.
pub fn image_tensor(images: &[f32], masks: Option<&[f32]>, n: usize, size: usize) -> Tensor {
    let (n, s) = (n as i64, size as i64);
    let colour = Tensor::from_slice(images).view([n, 3, s, s]);
    match masks {
        Some(masks) => Tensor::cat(&[colour, Tensor::from_slice(masks).view([n, 1, s, s])], 1),
        None => colour,
    }
}

/// The proprioception masks of `items` (each item's proprioception
/// sample's), as [`normalise_masks`] planes.
fn proprio_masks(reader: &DatasetReader, items: &[usize], augment: &[Augment]) -> Result<Vec<f32>> {
    let size = reader.manifest().size as usize;
    let mut masks = vec![0u8; items.len() * size * size];
    for (&i, mask) in items.iter().zip(masks.chunks_exact_mut(size * size)) {
        reader.read_mask(item(reader, i)?.proprio, mask)?;
    }
    Ok(normalise_masks(&masks, items.len(), size, augment))
}

/// Converts RGB HWC bytes (`n` images of `size²`) to normalised CHW floats,
/// applying `augment[k]` to image `k` (none where `augment` is short).
#[must_use]
pub fn normalise_images(pixels: &[u8], n: usize, size: usize, augment: &[Augment]) -> Vec<f32> {
    let plane = size * size;
    let mut out = vec![0f32; n * 3 * plane];
    for (k, (src, dst)) in pixels
        .chunks_exact(3 * plane)
        .zip(out.chunks_exact_mut(3 * plane))
        .enumerate()
    {
        let a = augment.get(k).copied().unwrap_or_default();
        // v' = ((v/255 - ½)·contrast + ½)·gain, then (v' - mean)/std, as one multiply-add.
        let scale: [f32; 3] =
            std::array::from_fn(|c| a.contrast * a.gain[c] / (255.0 * IMAGENET_STD[c]));
        let shift: [f32; 3] = std::array::from_fn(|c| {
            (IMAGENET_MEAN[c] - 0.5 * (1.0 - a.contrast) * a.gain[c]) / IMAGENET_STD[c]
        });
        let (columns, rows) = a.source_pixels(size);
        for (y, &sy) in rows.iter().enumerate() {
            for (x, &sx) in columns.iter().enumerate() {
                let s = &src[3 * (sy * size + sx)..][..3];
                for c in 0..3 {
                    dst[c * plane + y * size + x] = f32::from(s[c]) * scale[c] - shift[c];
                }
            }
        }
    }
    out
}

/// Where `augment[k].background` is set, replaces image `k`'s background:
/// each pixel becomes `mask·image + (1 - mask)·background`, with the image
/// sample's arm mask (read from the dataset).
fn paste_backgrounds(
    reader: &DatasetReader,
    items: &[usize],
    pixels: &mut [u8],
    augment: &[Augment],
) -> Result<()> {
    if augment.iter().all(|a| a.background.is_none()) {
        return Ok(());
    }
    let len = reader.image_bytes();
    let mut mask = vec![0u8; len / 3];
    let mut background = vec![0u8; len];
    for ((a, &i), image) in augment.iter().zip(items).zip(pixels.chunks_exact_mut(len)) {
        let Some(b) = a.background else {
            continue;
        };
        reader.read_image(b, &mut background)?;
        reader.read_mask(item(reader, i)?.image, &mut mask)?;
        composite(image, &background, &mask);
    }
    Ok(())
}

/// `image = mask·image + (1 - mask)·background`, RGB bytes and one mask byte a pixel.
pub fn composite(image: &mut [u8], background: &[u8], mask: &[u8]) {
    for ((px, bg), &m) in image
        .chunks_exact_mut(3)
        .zip(background.chunks_exact(3))
        .zip(mask)
    {
        let m = u32::from(m);
        for c in 0..3 {
            px[c] = ((m * u32::from(px[c]) + (255 - m) * u32::from(bg[c]) + 127) / 255) as u8;
        }
    }
}

/// Reads and converts the batch of `items`.
///
/// # Errors
/// The dataset cannot be read.
pub fn load_batch(
    reader: &DatasetReader,
    items: &[usize],
    normaliser: &Normaliser,
    augment: &[Augment],
) -> Result<Batch> {
    let size = reader.manifest().size as usize;
    let (mut pixels, mut proprio, labels) = reader.batch(items)?;
    let n = items.len();
    paste_backgrounds(reader, items, &mut pixels, augment)?;
    let images = normalise_images(&pixels, n, size, augment);
    let masks = if normaliser.proprio_mask {
        Some(proprio_masks(reader, items, augment)?)
    } else {
        None
    };
    normaliser.apply(&mut proprio);
    let labels: Vec<i64> = labels.iter().map(|&l| i64::from(l)).collect();
    let mut images = image_tensor(&images, masks.as_deref(), n, size);
    if !normaliser.sees_image() {
        images = images.zeros_like();
    }
    Ok(Batch {
        images,
        proprio: Tensor::from_slice(&proprio).view([n as i64, PROPRIO_LEN as i64]),
        labels: Tensor::from_slice(&labels).to_kind(Kind::Int64),
        items: items.to_vec(),
    })
}

/// `items` cut into batches of `batch_size`, a lone item left at the end
/// joining the batch before it: a training-mode batch norm fed one image
/// whose last feature map is 1×1 (32² inputs) divides by zero in its
/// unbiased variance and fills its running statistics with NaN.
#[must_use]
pub fn batches_of(items: &[usize], batch_size: usize) -> Vec<Vec<usize>> {
    let mut batches: Vec<Vec<usize>> = items
        .chunks(batch_size.max(1))
        .map(<[usize]>::to_vec)
        .collect();
    if batch_size > 1 && batches.len() > 1 && batches.last().is_some_and(|b| b.len() == 1) {
        let lone = batches.pop().unwrap_or_default();
        if let Some(previous) = batches.last_mut() {
            previous.extend(lone);
        }
    }
    batches
}

/// A background for item `i` under `settings.paste`: only for items whose
/// image shows the arms, with the paste's probability.
fn background_for(
    reader: &DatasetReader,
    i: usize,
    settings: &AugmentSettings,
    rng: &mut Rng,
) -> Option<usize> {
    let paste = settings.paste.as_deref()?;
    let image = reader.manifest().items.get(i)?.image;
    let shows_arms = reader.manifest().samples.get(image)?.tag == Tag::SelfInView;
    if !shows_arms || paste.backgrounds.is_empty() || !rng.chance(f64::from(paste.probability)) {
        return None;
    }
    Some(paste.backgrounds[rng.below(paste.backgrounds.len())])
}

/// The augmentations of one batch's `items`, drawn from `rng` item by
/// item in order: [`Augment::sample`], then the item's background
/// (`settings.paste`), as the training loader draws them.
pub fn augments_for(
    reader: &DatasetReader,
    items: &[usize],
    settings: &AugmentSettings,
    rng: &mut Rng,
) -> Vec<Augment> {
    items
        .iter()
        .map(|&i| {
            let mut a = Augment::sample(rng, settings);
            a.background = background_for(reader, i, settings, rng);
            a
        })
        .collect()
}

/// Batches of one pass over `items`, read on a named background thread
/// two batches ahead (a bounded channel), in order.
pub struct Loader {
    rx: std::sync::mpsc::Receiver<Result<Batch>>,
    worker: Option<std::thread::JoinHandle<()>>,
}

impl Loader {
    /// Starts a pass: `items` shuffled with `rng` when given, in batches of
    /// `batch_size`, each image augmented by [`Augment::sample`] when `rng`
    /// is given (`augment`).
    ///
    /// # Errors
    /// The thread cannot start.
    pub fn start(
        reader: Arc<DatasetReader>,
        mut items: Vec<usize>,
        batch_size: usize,
        normaliser: Arc<Normaliser>,
        mut rng: Option<Rng>,
        augment: &AugmentSettings,
    ) -> Result<Self> {
        if let Some(rng) = rng.as_mut() {
            selfsense_labeler::dataset::shuffle(&mut items, rng);
        }
        // Drawn batch by batch, in order, from the generator that shuffled.
        let plan = batches_of(&items, batch_size)
            .into_iter()
            .map(|items| PlannedBatch {
                augment: match &mut rng {
                    Some(rng) => augments_for(&reader, &items, augment, rng),
                    None => Vec::new(),
                },
                items,
            })
            .collect();
        Self::start_planned(reader, plan, normaliser)
    }
}

/// One training batch as an epoch's plan has it: its items, in order, and
/// each item's augmentation.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedBatch {
    /// Dataset items.
    pub items: Vec<usize>,
    /// `augment[k]` for `items[k]`.
    pub augment: Vec<Augment>,
}

impl Loader {
    /// Starts a pass over `plan` as given (batches and augmentations
    /// already drawn, see `train::epoch_plan`).
    ///
    /// # Errors
    /// The thread cannot start.
    pub fn start_planned(
        reader: Arc<DatasetReader>,
        plan: Vec<PlannedBatch>,
        normaliser: Arc<Normaliser>,
    ) -> Result<Self> {
        let (tx, rx) = std::sync::mpsc::sync_channel(2);
        let worker = std::thread::Builder::new()
            .name("train-loader".to_owned())
            .spawn(move || {
                for planned in &plan {
                    let batch = load_batch(&reader, &planned.items, &normaliser, &planned.augment);
                    let failed = batch.is_err();
                    if tx.send(batch).is_err() || failed {
                        break;
                    }
                }
            })
            .map_err(|e| Error::io("starting the data loader", "train-loader", e))?;
        Ok(Self {
            rx,
            worker: Some(worker),
        })
    }
}

impl Iterator for Loader {
    type Item = Result<Batch>;

    fn next(&mut self) -> Option<Self::Item> {
        let next = self.rx.recv().ok();
        if next.is_none()
            && let Some(worker) = self.worker.take()
            && worker.join().is_err()
        {
            return Some(Err(Error::InvalidArgument(
                "the data loader thread panicked".to_owned(),
            )));
        }
        next
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Side of [`two_sample_dataset`]'s images (the dataset builder's smallest).
    const SIDE: usize = 16;

    /// A 16×16 dataset of two samples: 0 shows the arms (all 200, its mask
    /// the left half), 1 shows none (all 10); item 0 is case 1, item 1 case 2,
    /// item 2 case 4 (sample 1's image, sample 0's proprioception).
    fn two_sample_dataset(dir: &std::path::Path) -> DatasetReader {
        // As JSON, so the fields a manifest may leave out take their defaults.
        let sample = |tag: &str| serde_json::json!({"session": 0, "image_stamp_nanos": 0, "joint_stamp_nanos": 0, "tag": tag});
        let item = |image: usize, proprio: usize, tag: &str, case: u8| serde_json::json!({"image": image, "proprio": proprio, "tag": tag, "case": case});
        let (me, env) = (
            serde_json::to_value(Tag::SelfInView).unwrap(),
            serde_json::to_value(Tag::Environment).unwrap(),
        );
        let (me, env) = (me.as_str().unwrap(), env.as_str().unwrap());
        let manifest = serde_json::json!({
            "format": 1,
            "size": SIDE,
            "seed": 0,
            "sessions": [{"path": "s.mcap", "session_id": "s", "scene": "front_towel"}],
            "samples": [sample(me), sample(env)],
            "items": [
                item(0, 0, me, 1),
                item(1, 1, env, 2),
                // Case 4: sample 1's image with sample 0's proprioception.
                item(1, 0, env, 4),
            ],
            "groups": [{
                "number": 1,
                "test_scene": "front_computers",
                "train": [0, 1],
                "validation": [],
                "test": [],
            }],
            "statistics": {},
            "masks": true,
        });
        let plane = SIDE * SIDE;
        let images: Vec<u8> = [vec![200u8; 3 * plane], vec![10u8; 3 * plane]].concat();
        let mask_row = [vec![255u8; SIDE / 2], vec![0u8; SIDE / 2]].concat();
        let masks: Vec<u8> = [mask_row.repeat(SIDE), vec![0u8; plane]].concat();
        std::fs::write(dir.join("images.u8"), images).unwrap();
        std::fs::write(dir.join("masks.u8"), masks).unwrap();
        std::fs::write(dir.join("proprio.f32"), vec![0u8; 2 * PROPRIO_LEN * 4]).unwrap();
        std::fs::write(
            dir.join("manifest.json"),
            serde_json::to_vec(&manifest).unwrap(),
        )
        .unwrap();
        DatasetReader::open(dir).unwrap()
    }

    #[test]
    #[expect(clippy::float_cmp, reason = "small integers are exact in f32")]
    fn raw_blocks_reorder_and_ablations_zero_their_input() {
        let stored: Vec<f32> = (0..2 * PROPRIO_LEN).map(|v| v as f32).collect();
        let blocks = Normaliser {
            input: ProprioInput::RawBlocks,
            ..Normaliser::identity(false)
        };
        let mut values = stored.clone();
        blocks.apply(&mut values);
        let joints = PROPRIO_LEN / 3;
        for sample in 0..2 {
            let base = sample * PROPRIO_LEN;
            for j in 0..joints {
                // Stored per joint as velocity, effort, position.
                assert_eq!(values[base + j], stored[base + 3 * j], "velocity {j}");
                assert_eq!(
                    values[base + joints + j],
                    stored[base + 3 * j + 1],
                    "effort {j}"
                );
                assert_eq!(
                    values[base + 2 * joints + j],
                    stored[base + 3 * j + 2],
                    "position {j}"
                );
            }
        }
        let z = Normaliser {
            mean: vec![1.0; PROPRIO_LEN],
            std: vec![2.0; PROPRIO_LEN],
            ..Normaliser::identity(false)
        };
        let mut values = stored[..PROPRIO_LEN].to_vec();
        z.apply(&mut values);
        assert_eq!(values[5], 2.0, "(5 - 1) / 2");
        let image_only = Normaliser {
            inputs: Inputs::ImageOnly,
            ..z.clone()
        };
        let mut values = stored.clone();
        image_only.apply(&mut values);
        assert!(values.iter().all(|&v| v == 0.0));
        assert!(image_only.sees_image());
        let proprio_only = Normaliser {
            inputs: Inputs::ProprioOnly,
            ..z
        };
        assert!(!proprio_only.sees_image());
        let dir = tempfile::tempdir().unwrap();
        let reader = two_sample_dataset(dir.path());
        let batch = load_batch(&reader, &[0, 1], &proprio_only, &[]).unwrap();
        assert_eq!(batch.images.abs().sum(Kind::Float).double_value(&[]), 0.0);
        let seen = load_batch(&reader, &[0, 1], &Normaliser::identity(false), &[]).unwrap();
        assert!(seen.images.abs().sum(Kind::Float).double_value(&[]) > 0.0);
    }

    #[test]
    fn pasted_arms_keep_their_pixels_and_take_the_background_elsewhere() {
        let dir = tempfile::tempdir().unwrap();
        let reader = two_sample_dataset(dir.path());
        let settings = AugmentSettings {
            paste: Some(Arc::new(Paste {
                probability: 1.0,
                backgrounds: vec![1],
            })),
            ..AugmentSettings::default()
        };
        let mut rng = Rng::new(1, 0);
        assert_eq!(background_for(&reader, 0, &settings, &mut rng), Some(1));
        assert_eq!(
            background_for(&reader, 1, &settings, &mut rng),
            None,
            "an image without arms keeps its own background"
        );
        let augment = [Augment {
            background: Some(1),
            ..Augment::default()
        }];
        let normaliser = Normaliser::identity(false);
        let batch = load_batch(&reader, &[0], &normaliser, &augment).unwrap();
        let red = |v: f32| (v / 255.0 - IMAGENET_MEAN[0]) / IMAGENET_STD[0];
        let plane = Vec::<f32>::try_from(batch.images.flatten(0, -1)).unwrap();
        for y in 0..SIDE {
            for x in 0..SIDE {
                let want = if x < SIDE / 2 { red(200.0) } else { red(10.0) };
                assert!(
                    (plane[y * SIDE + x] - want).abs() < 1e-4,
                    "pixel ({x}, {y}): {} against {want}",
                    plane[y * SIDE + x]
                );
            }
        }
        // Partial coverage blends the two.
        let mut px = [200u8, 100, 0];
        composite(&mut px, &[0, 100, 200], &[128]);
        assert_eq!(px, [100, 100, 100]);
    }

    #[test]
    fn the_proprioceptions_mask_follows_its_sample_and_the_images_crop() {
        let dir = tempfile::tempdir().unwrap();
        let reader = two_sample_dataset(dir.path());
        let normaliser = Normaliser::identity(true);
        // Item 0: sample 0's image and proprioception (arms on the left
        // half), mirrored; item 1: no arms anywhere; item 2: no arms in the
        // image, the proprioception's on the left half.
        let augment = [
            Augment {
                mirror: true,
                ..Augment::default()
            },
            Augment::default(),
            Augment::default(),
        ];
        let batch = load_batch(&reader, &[0, 1, 2], &normaliser, &augment).unwrap();
        assert_eq!(
            batch.images.size(),
            [3, 4, SIDE as i64, SIDE as i64],
            "colour planes and the mask"
        );
        let all = Vec::<f32>::try_from(batch.images.flatten(0, -1)).unwrap();
        let plane = SIDE * SIDE;
        let mask = |item: usize| &all[(item * 4 + 3) * plane..][..plane];
        let arm = |left: bool| if left { 1.0 } else { -1.0 };
        for y in 0..SIDE {
            for x in 0..SIDE {
                let at = y * SIDE + x;
                let near = |v: f32, want: f32| (v - want).abs() < 1e-6;
                assert!(
                    near(mask(0)[at], arm(x >= SIDE / 2)),
                    "item 0 at ({x}, {y}), mirrored"
                );
                assert!(near(mask(1)[at], -1.0), "item 1 feels no arm in view");
                assert!(
                    near(mask(2)[at], arm(x < SIDE / 2)),
                    "item 2 feels sample 0's arms"
                );
            }
        }
        // The colour planes are what they are without the mask.
        let plain = load_batch(
            &reader,
            &[0, 1, 2],
            &Normaliser {
                proprio_mask: false,
                ..normaliser.clone()
            },
            &augment,
        )
        .unwrap();
        let colour = Vec::<f32>::try_from(plain.images.flatten(0, -1)).unwrap();
        assert_eq!(&all[..3 * plane], &colour[..3 * plane]);
        assert_eq!(&all[4 * plane..7 * plane], &colour[3 * plane..6 * plane]);
    }

    #[test]
    fn a_lone_last_item_joins_the_batch_before_it() {
        let lens = |n: usize, b: usize| -> Vec<usize> {
            let items: Vec<usize> = (0..n).collect();
            let batches = batches_of(&items, b);
            assert_eq!(batches.concat(), items, "every item once, in order");
            batches.iter().map(Vec::len).collect()
        };
        assert_eq!(lens(17, 8), [8, 9]);
        assert_eq!(lens(18, 8), [8, 8, 2]);
        assert_eq!(lens(16, 8), [8, 8]);
        assert_eq!(lens(1, 8), [1], "a split of one item is still trained");
        assert_eq!(lens(3, 1), [1, 1, 1], "batches of one asked for");
        assert!(lens(0, 8).is_empty());
    }

    #[test]
    fn images_become_normalised_chw_and_mirror() {
        // One 2×2 image: pixel (x, y) = (10x + y, 0, 255).
        let mut px = Vec::new();
        for y in 0..2u8 {
            for x in 0..2u8 {
                px.extend_from_slice(&[10 * x + y, 0, 255]);
            }
        }
        let plain = normalise_images(&px, 1, 2, &[Augment::default()]);
        let mirrored = normalise_images(
            &px,
            1,
            2,
            &[Augment {
                mirror: true,
                ..Augment::default()
            }],
        );
        let red =
            |v: f32| ((v + IMAGENET_MEAN[0] / IMAGENET_STD[0]) * 255.0 * IMAGENET_STD[0]).round();
        assert!((red(plain[1]) - 10.0).abs() < 1e-3); // (x=1, y=0) in the red plane
        assert!(red(mirrored[1]).abs() < 1e-3);
        let blue = plain[2 * 4];
        assert!((blue - (1.0 - IMAGENET_MEAN[2]) / IMAGENET_STD[2]).abs() < 1e-5);
        // Zero contrast makes every pixel mid-grey times the gain.
        let grey = normalise_images(
            &px,
            1,
            2,
            &[Augment {
                gain: [2.0, 1.0, 1.0],
                contrast: 0.0,
                ..Augment::default()
            }],
        );
        assert!((grey[0] - (1.0 - IMAGENET_MEAN[0]) / IMAGENET_STD[0]).abs() < 1e-5);
    }

    #[test]
    fn a_crop_scales_its_window_back_to_the_full_size() {
        // 4×4 image, red = 10x + y; keep the bottom-right 2×2 quarter.
        let mut px = Vec::new();
        for y in 0..4u8 {
            for x in 0..4u8 {
                px.extend_from_slice(&[10 * x + y, 0, 0]);
            }
        }
        let red = |v: f32| {
            ((v + IMAGENET_MEAN[0] / IMAGENET_STD[0]) * 255.0 * IMAGENET_STD[0]).round() as u8
        };
        let crop = Augment {
            zoom: 0.5,
            origin: [0.5, 0.5],
            ..Augment::default()
        };
        let out = normalise_images(&px, 1, 4, &[crop]);
        let reds: Vec<u8> = out[..16].iter().map(|&v| red(v)).collect();
        // Each kept pixel covers 2×2 output pixels.
        assert_eq!(
            reds,
            [
                22, 22, 32, 32, 22, 22, 32, 32, 23, 23, 33, 33, 23, 23, 33, 33
            ]
        );
        let mirrored = normalise_images(
            &px,
            1,
            4,
            &[Augment {
                mirror: true,
                ..crop
            }],
        );
        assert_eq!(red(mirrored[0]), 32);
        // Sampled crops stay inside the image and within the asked range.
        let mut rng = Rng::new(7, 0);
        let settings = AugmentSettings {
            crop: 0.3,
            ..AugmentSettings::default()
        };
        for _ in 0..200 {
            let a = Augment::sample(&mut rng, &settings);
            assert!((0.7..=1.0).contains(&a.zoom), "{a:?}");
            assert!(
                a.origin
                    .iter()
                    .all(|&o| o >= 0.0 && o + a.zoom <= 1.0 + 1e-6)
            );
            assert!(!a.mirror);
        }
    }
}
