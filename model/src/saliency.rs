//! Gradient saliency of the image input, computed as the paper made its
//! figures with FlashTorch (`Backprop.visualize(…, guided=True)`):
//!
//! * the gradient of one class's logit (not its probability) to the image,
//!   the class picked by [`Target`]. FlashTorch explains the predicted class
//!   whatever class it is asked for (it warns when they differ), so
//!   [`Target::Predicted`] is what the paper's figures show;
//! * [`Method::Vanilla`], plain input gradients, or [`Method::Guided`],
//!   FlashTorch's guided backpropagation, its rule applied at the ResNet18
//!   backbone's rectifiers only ([`crate::net::SelfNet::guided`]);
//! * reduced to one map per image as FlashTorch reduces it, the largest
//!   signed gradient over the three colour planes ([`Saliency::max_map`]; a
//!   mask plane is what the network felt, not saw, and is left out), and
//!   shown with FlashTorch's `standardize_and_clip`
//!   ([`standardize_and_clip`], [`Saliency::display_map`]).
//!
//! Live overlays draw [`Saliency::overlay_map`] instead: the largest
//! absolute gradient scaled by its 99th percentile, 0 where the gradient
//! is 0, so the frame shows through everywhere the network did not look.
//!
//! [`saliency_items`] picks the test items to explain as the paper shows
//! them: a few of every confounding case, and environment items the network
//! calls self.

use std::collections::BTreeMap;
use std::sync::Arc;

use serde::{Deserialize, Serialize};
use tch::{Device, Kind, Tensor};

use selfsense_body::rng::Rng;
use selfsense_labeler::dataset::DatasetReader;
use selfsense_labeler::label::Tag;

use crate::checkpoint::Model;
use crate::error::{Error, Result};
use crate::eval::Prediction;
use crate::inference::Traced;
use crate::predict::Input;

/// FlashTorch's `standardize_and_clip` defaults: the standardised map is
/// scaled by `SATURATION` and shifted by `BRIGHTNESS` before clipping to 0–1.
const SATURATION: f32 = 0.1;
/// See [`SATURATION`].
const BRIGHTNESS: f32 = 0.5;
/// Test items predicted per batch when looking for false positives.
const PREDICT_BATCH: usize = 64;

/// Which class's logit a saliency map explains.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Target {
    /// The class the network predicts (what FlashTorch computes).
    #[default]
    Predicted,
    /// The item's label.
    True,
    /// Always self.
    #[serde(rename = "self")]
    SelfClass,
    /// Always environment.
    Environment,
}

impl Target {
    /// The class explained for an item the network gives `p_self` and whose
    /// label is self when `label_self` (`None`: unknown, as live).
    ///
    /// # Errors
    /// [`Target::True`] without a label.
    pub fn explains_self(self, p_self: f32, label_self: Option<bool>) -> Result<bool> {
        match self {
            Self::Predicted => Ok(p_self >= 0.5),
            Self::True => label_self.ok_or_else(|| {
                Error::InvalidArgument(
                    "explaining the true label needs the item's label; pass it, or explain the predicted class".to_owned(),
                )
            }),
            Self::SelfClass => Ok(true),
            Self::Environment => Ok(false),
        }
    }
}

/// Which gradients.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Plain input gradients.
    #[default]
    Vanilla,
    /// Guided backpropagation as FlashTorch computes it.
    Guided,
}

/// One image's saliency: the gradient of one logit to its colour planes.
#[derive(Debug, Clone, PartialEq)]
pub struct Saliency {
    /// The gradient, `3 × size × size`: plane (red, green, blue), row, column.
    pub gradient: Vec<f32>,
    /// Side.
    pub size: u32,
    /// The network's probability of self.
    pub p_self: f32,
    /// Whether the explained logit is self's (else environment's).
    pub explained_self: bool,
}

impl Saliency {
    /// Pixels per plane.
    fn pixels(&self) -> usize {
        (self.size as usize).pow(2)
    }

    /// FlashTorch's map (`gradients.max(dim=0)`): per pixel, the largest
    /// signed gradient over the colour planes; `size × size`, row-major.
    #[must_use]
    pub fn max_map(&self) -> Vec<f32> {
        let n = self.pixels();
        if n == 0 {
            return Vec::new();
        }
        let mut map = vec![f32::NEG_INFINITY; n];
        for plane in self.gradient.chunks_exact(n) {
            for (m, v) in map.iter_mut().zip(plane) {
                *m = m.max(*v);
            }
        }
        map
    }

    /// [`Saliency::max_map`] as FlashTorch shows it
    /// ([`standardize_and_clip`]): 0–1, the map's mean at 0.5.
    #[must_use]
    pub fn display_map(&self) -> Vec<f32> {
        standardize_and_clip(&self.max_map())
    }

    /// What live overlays draw: per pixel, the largest absolute gradient
    /// over the colour planes, scaled to 0–1 by the 99th percentile (a few
    /// extreme gradients would otherwise make the rest invisible).
    #[must_use]
    pub fn overlay_map(&self) -> Vec<f32> {
        let n = self.pixels();
        if n == 0 {
            return Vec::new();
        }
        let mut map = vec![0.0f32; n];
        for plane in self.gradient.chunks_exact(n) {
            for (m, v) in map.iter_mut().zip(plane) {
                *m = m.max(v.abs());
            }
        }
        scale(&mut map);
        map
    }
}

/// FlashTorch's `standardize_and_clip` with its defaults: standardised to
/// mean 0 and (sample) standard deviation 1, scaled by 0.1 (its
/// "saturation"), shifted by 0.5 (its "brightness") and clipped to 0–1.
/// A constant map has its deviation taken as 1e-7, as FlashTorch does;
/// values that are not finite are left out of the statistics and shown at 0.
#[must_use]
pub fn standardize_and_clip(map: &[f32]) -> Vec<f32> {
    let finite: Vec<f64> = map
        .iter()
        .filter(|v| v.is_finite())
        .map(|v| f64::from(*v))
        .collect();
    let n = finite.len() as f64;
    let mean = if finite.is_empty() {
        0.0
    } else {
        finite.iter().sum::<f64>() / n
    };
    let variance = if finite.len() > 1 {
        finite.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    let std = if variance > 0.0 {
        variance.sqrt()
    } else {
        1e-7
    };
    map.iter()
        .map(|v| {
            if v.is_finite() {
                let standardised = (f64::from(*v) - mean) / std;
                ((standardised * f64::from(SATURATION)) as f32 + BRIGHTNESS).clamp(0.0, 1.0)
            } else {
                0.0
            }
        })
        .collect()
}

/// Saliency of one sample: the gradient of the logit `target` picks
/// (`label_self`, the item's label, where known; [`Target::True`] needs it).
///
/// # Errors
/// [`Target::True`] without a label, an input that does not fit the model
/// (another image size, a missing mask: [`crate::predict::check_input`]),
/// or libtorch fails.
pub fn saliency(
    model: &Model,
    input: Input<'_>,
    method: Method,
    target: Target,
    label_self: Option<bool>,
) -> Result<Saliency> {
    crate::predict::check_input(&model.info, input)?;
    let p_self = crate::predict::p_self(model, input);
    saliency_given(model, input, method, target, label_self, p_self)
}

/// [`saliency`] when the prediction is already known (`p_self` from
/// [`crate::predict::p_self`] on the same inputs): one forward pass fewer,
/// which live inference, having just predicted, saves.
///
/// # Errors
/// As [`saliency`].
pub fn saliency_given(
    model: &Model,
    input: Input<'_>,
    method: Method,
    target: Target,
    label_self: Option<bool>,
    p_self: f32,
) -> Result<Saliency> {
    let explained_self = target.explains_self(p_self, label_self)?;
    let (images, proprio) = crate::predict::input_tensors(&model.info, model.vs.device(), input)?;
    let class = i64::from(explained_self);
    let grad = match method {
        Method::Vanilla => model.net.vanilla(&images, &proprio, class),
        Method::Guided => model.net.guided(&images, &proprio, class),
    };
    from_gradient(&grad, model.info.image_size, p_self, explained_self)
}

/// Vanilla saliency from a forward pass already made ([`Traced`], e.g.
/// [`crate::inference::InferenceNet::p_self_traced`], whose prediction
/// it explains): only the backward pass is left, run on the calling thread.
/// The same gradient as [`saliency_given`] with [`Method::Vanilla`], to rounding.
///
/// # Errors
/// [`Target::True`] without a label, or libtorch fails.
pub fn saliency_traced(
    traced: Traced,
    target: Target,
    label_self: Option<bool>,
) -> Result<Saliency> {
    let p_self = traced.p_self;
    let size = traced.size;
    let explained_self = target.explains_self(p_self, label_self)?;
    let grad = traced.gradient(i64::from(explained_self))?;
    from_gradient(&grad, size, p_self, explained_self)
}

/// The colour planes of the first item's gradient `[N, C, size, size]`.
fn from_gradient(grad: &Tensor, size: u32, p_self: f32, explained_self: bool) -> Result<Saliency> {
    // The colour planes only: a mask plane is what the network felt, not saw.
    let colour = grad
        .f_narrow(1, 0, 3)?
        .f_get(0)?
        .f_to_device(Device::Cpu)?
        .f_to_kind(Kind::Float)?
        .f_contiguous()?;
    let gradient = Vec::<f32>::try_from(colour.f_flatten(0, -1)?)?;
    Ok(Saliency {
        gradient,
        size,
        p_self,
        explained_self,
    })
}

/// Test items to explain, as the paper shows them: `per_case` of every
/// confounding case among `test` (a group's test items), and up to
/// `per_case` more of the environment-labelled ones the network calls self
/// (the paper's "yellow pot"), drawn with `seed`. Runs the network over
/// `test`'s environment items to find those.
///
/// The items come case by case, each case's in ascending order, the false
/// positives last; the same arguments give the same items.
///
/// # Errors
/// An item is not in the dataset, the dataset cannot be read, or the
/// network's outputs are not finite.
pub fn saliency_items(
    model: &Model,
    reader: &Arc<DatasetReader>,
    test: &[usize],
    per_case: usize,
    seed: u64,
) -> Result<Vec<usize>> {
    let mut environment = Vec::new();
    for &i in test {
        if crate::data::item(reader, i)?.tag == Tag::Environment {
            environment.push(i);
        }
    }
    let predictions = if per_case == 0 || environment.is_empty() {
        Vec::new()
    } else {
        crate::eval::predict(model, reader, &environment, PREDICT_BATCH)?.0
    };
    saliency_items_given(reader, test, &predictions, per_case, seed)
}

/// [`saliency_items`] when the test items' predictions are already known
/// (an evaluation's): items without a prediction are not taken as false
/// positives.
///
/// # Errors
/// An item is not in the dataset.
pub fn saliency_items_given(
    reader: &DatasetReader,
    test: &[usize],
    predictions: &[Prediction],
    per_case: usize,
    seed: u64,
) -> Result<Vec<usize>> {
    let predicted: BTreeMap<usize, bool> = predictions
        .iter()
        .map(|p| (p.item, p.predicted_self()))
        .collect();
    let candidates = test
        .iter()
        .map(|&i| {
            let item = crate::data::item(reader, i)?;
            Ok(Candidate {
                item: i,
                case: item.case,
                label_self: item.tag == Tag::SelfInView,
                predicted_self: predicted.get(&i).copied(),
            })
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(pick(&candidates, per_case, seed))
}

/// One test item as [`pick`] sees it.
struct Candidate {
    item: usize,
    case: u8,
    label_self: bool,
    predicted_self: Option<bool>,
}

/// `per_case` of each case's items, then up to `per_case` environment items
/// predicted self that are not picked already.
fn pick(candidates: &[Candidate], per_case: usize, seed: u64) -> Vec<usize> {
    let mut by_case: BTreeMap<u8, Vec<usize>> = BTreeMap::new();
    for c in candidates {
        by_case.entry(c.case).or_default().push(c.item);
    }
    let mut picked = Vec::new();
    for (case, items) in &by_case {
        // Cases are 1 to 5: stream 0 is left for the false positives.
        picked.extend(choose(
            items,
            per_case,
            &mut Rng::new(seed, u64::from(*case)),
        ));
    }
    let taken: std::collections::BTreeSet<usize> = picked.iter().copied().collect();
    let false_positives: Vec<usize> = candidates
        .iter()
        .filter(|c| !c.label_self && c.predicted_self == Some(true) && !taken.contains(&c.item))
        .map(|c| c.item)
        .collect();
    picked.extend(choose(&false_positives, per_case, &mut Rng::new(seed, 0)));
    picked
}

/// `count` of `items` drawn without replacement, in ascending order.
fn choose(items: &[usize], count: usize, rng: &mut Rng) -> Vec<usize> {
    let mut pool = items.to_vec();
    let count = count.min(pool.len());
    for k in 0..count {
        let j = k + rng.below(pool.len() - k);
        pool.swap(k, j);
    }
    pool.truncate(count);
    pool.sort_unstable();
    pool
}

/// Scales to 0–1 by the 99th percentile.
fn scale(map: &mut [f32]) {
    let finite: Vec<f32> = map.iter().copied().filter(|v| v.is_finite()).collect();
    let Some(top) = selfsense_body::stats::percentile(&finite, 0.99) else {
        return;
    };
    let top = top.max(1e-12);
    for v in map.iter_mut() {
        *v = if v.is_finite() {
            (*v / top).clamp(0.0, 1.0)
        } else {
            0.0
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Arch, CheckpointInfo, TrainConfig};

    fn model(seed: u64) -> Model {
        let info = CheckpointInfo {
            format: 1,
            arch: Arch::Paper,
            image_size: 32,
            proprio_mean: vec![0.0; 51],
            proprio_std: vec![1.0; 51],
            train: TrainConfig::default(),
            epoch: 1,
            validation_accuracy: 0.5,
            test_scene: "in_lab".to_owned(),
        };
        Model::new(info, Device::Cpu, seed)
    }

    fn sample() -> (Vec<u8>, Vec<f32>) {
        let pixels = (0..32 * 32 * 3).map(|i| (i * 13 % 256) as u8).collect();
        let proprio = (0..51).map(|i| (f64::from(i) * 0.7).sin() as f32).collect();
        (pixels, proprio)
    }

    fn values(t: &Tensor) -> Vec<f32> {
        Vec::try_from(t.to_kind(Kind::Float).contiguous().flatten(0, -1)).unwrap()
    }

    fn close(a: &[f32], b: &[f32]) -> bool {
        let top = b.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-12);
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 1e-5 * top)
    }

    #[test]
    fn scaling_clips_the_top_percent() {
        let mut map: Vec<f32> = (0..200).map(|i| i as f32).collect();
        map[199] = 1e6;
        super::scale(&mut map);
        assert!((map[100] - 100.0 / 197.0).abs() < 1e-3);
        assert!((map[199] - 1.0).abs() < f32::EPSILON);
    }

    /// Three planes of a 2×2 image: pixel 0 has its largest magnitude in a
    /// negative red gradient, so the signed maximum (FlashTorch's) and the
    /// absolute one rank the pixels differently.
    #[test]
    fn the_map_is_the_signed_maximum_over_the_colour_planes() {
        let s = Saliency {
            gradient: vec![
                -3.0, 2.0, -1.0, 0.0, // red
                1.0, -5.0, -2.0, 0.0, // green
                0.5, 1.0, -4.0, 0.0, // blue
            ],
            size: 2,
            p_self: 0.5,
            explained_self: true,
        };
        assert_eq!(s.max_map(), [1.0, 2.0, -1.0, 0.0]);
        let overlay = s.overlay_map();
        // Absolute maxima 3, 5, 4, 0: pixel 2 is second here, last above.
        assert!(overlay[1] > overlay[2] && overlay[2] > overlay[0] && overlay[0] > overlay[3]);

        // On a network's gradient: torch's own maximum over the planes.
        let model = model(3);
        let (pixels, proprio) = sample();
        let input = Input {
            pixels: &pixels,
            proprio: &proprio,
            mask: None,
        };
        let s = saliency(&model, input, Method::Vanilla, Target::SelfClass, None).unwrap();
        let (images, proprio) = crate::predict::tensors(&model, input);
        let grad = model.net.vanilla(&images, &proprio, 1).narrow(1, 0, 3);
        let max = values(&grad.amax([1], false));
        let abs_max = values(&grad.abs().amax([1], false));
        assert_eq!(s.max_map(), max);
        assert!(
            max.iter().any(|v| *v < 0.0),
            "some pixels only lower the logit"
        );
        assert_ne!(max, abs_max);
    }

    #[test]
    fn display_scaling_is_flashtorchs_standardize_and_clip() {
        // Mean 4, sample standard deviation √12.5.
        let shown = standardize_and_clip(&[1.0, 2.0, 3.0, 4.0, 10.0]);
        let expected = [1.0, 2.0, 3.0, 4.0, 10.0]
            .map(|v: f64| ((v - 4.0) / 12.5f64.sqrt() * 0.1 + 0.5) as f32);
        assert!(close(&shown, &expected), "{shown:?}");
        assert!((shown[3] - 0.5).abs() < 1e-6, "the mean shows at 0.5");
        // One outlier ten deviations out: clipped at 1, the rest just under 0.5.
        let mut map = vec![0.0f32; 99];
        map.push(1000.0);
        let shown = standardize_and_clip(&map);
        assert!((shown[99] - 1.0).abs() < f32::EPSILON);
        assert!((shown[0] - 0.49).abs() < 1e-6, "{}", shown[0]);
        // A constant map: every value at the mean.
        assert!(
            standardize_and_clip(&[2.5; 4])
                .iter()
                .all(|v| (v - 0.5).abs() < 1e-6)
        );
        assert!(standardize_and_clip(&[f32::NAN, 1.0, 3.0])[0].abs() < f32::EPSILON);
    }

    #[test]
    fn each_target_explains_its_classs_logit() {
        let model = model(5);
        let (pixels, proprio) = sample();
        let input = Input {
            pixels: &pixels,
            proprio: &proprio,
            mask: None,
        };
        let (images, tensor_proprio) = crate::predict::tensors(&model, input);
        let logit_gradient = |class: i64| {
            values(
                &model
                    .net
                    .vanilla(&images, &tensor_proprio, class)
                    .narrow(1, 0, 3),
            )
        };
        let (environment, own) = (logit_gradient(0), logit_gradient(1));
        assert!(
            !close(&environment, &own),
            "the two logits' gradients differ"
        );
        for (label_self, expected) in [(false, &environment), (true, &own)] {
            let s = saliency(
                &model,
                input,
                Method::Vanilla,
                Target::True,
                Some(label_self),
            )
            .unwrap();
            assert_eq!(s.explained_self, label_self);
            assert!(close(&s.gradient, expected), "true label {label_self}");
        }
        let fixed = saliency(
            &model,
            input,
            Method::Vanilla,
            Target::Environment,
            Some(true),
        )
        .unwrap();
        assert!(!fixed.explained_self && close(&fixed.gradient, &environment));
        let predicted = saliency(&model, input, Method::Vanilla, Target::Predicted, None).unwrap();
        assert_eq!(predicted.explained_self, predicted.p_self >= 0.5);
        let expected = if predicted.explained_self {
            &own
        } else {
            &environment
        };
        assert!(close(&predicted.gradient, expected));
        let err = saliency(&model, input, Method::Vanilla, Target::True, None).unwrap_err();
        assert!(err.to_string().contains("label"), "{err}");
    }

    fn candidates() -> Vec<Candidate> {
        // Six items of each of cases 1 to 5 (case 1 self, the others
        // environment); every third item predicted self.
        (0..30)
            .map(|item| {
                let case = 1 + (item / 6) as u8;
                Candidate {
                    item,
                    case,
                    label_self: case == 1,
                    predicted_self: Some(item % 3 == 0),
                }
            })
            .collect()
    }

    #[test]
    fn items_cover_every_case_then_environment_items_called_self() {
        let all = candidates();
        let case_of = |i: usize| all[i].case;
        let picked = pick(&all, 2, 7);
        let cases: Vec<u8> = picked[..10].iter().map(|&i| case_of(i)).collect();
        assert_eq!(cases, [1, 1, 2, 2, 3, 3, 4, 4, 5, 5]);
        let false_positives = &picked[10..];
        assert_eq!(false_positives.len(), 2);
        for &i in false_positives {
            assert!(
                !all[i].label_self && all[i].predicted_self == Some(true),
                "item {i}"
            );
            assert!(!picked[..10].contains(&i), "item {i} twice");
        }
        assert_eq!(pick(&all, 2, 7), picked, "the same seed, the same items");
        assert_ne!(pick(&all, 2, 8), picked, "another seed, other items");
        // More than a case holds: all of it. A case missing: none of it.
        let without_3: Vec<Candidate> = candidates().into_iter().filter(|c| c.case != 3).collect();
        let picked = pick(&without_3, 9, 1);
        assert_eq!(picked.iter().filter(|&&i| case_of(i) == 4).count(), 6);
        assert!(picked.iter().all(|&i| case_of(i) != 3));
        // Without predictions, no false positives.
        let unknown: Vec<Candidate> = candidates()
            .into_iter()
            .map(|c| Candidate {
                predicted_self: None,
                ..c
            })
            .collect();
        assert_eq!(pick(&unknown, 1, 3).len(), 5);
    }
}
