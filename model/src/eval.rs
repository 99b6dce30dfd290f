//! Evaluation: predictions over dataset items, confusion matrices overall
//! and per confounding case, as JSON and Markdown.

use std::collections::BTreeMap;
use std::sync::Arc;

use serde::{Deserialize, Serialize};
use tch::{Kind, Tensor};

use selfsense_labeler::dataset::DatasetReader;

use crate::checkpoint::Model;
use crate::data::Loader;
use crate::error::{Error, Result};

/// One item's prediction.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Prediction {
    /// Dataset item.
    pub item: usize,
    /// Probability of self.
    pub p_self: f32,
    /// The item's label is self.
    pub label_self: bool,
}

impl Prediction {
    /// Whether the network said self.
    #[must_use]
    pub fn predicted_self(&self) -> bool {
        self.p_self >= 0.5
    }

    /// Whether it was right.
    #[must_use]
    pub fn correct(&self) -> bool {
        self.predicted_self() == self.label_self
    }
}

/// Runs the network over `items` in evaluation mode; also returns the mean
/// cross-entropy loss.
///
/// A prediction that is not a finite number (NaN or infinite) cannot be
/// scored: counted as "environment", as `p ≥ 0.5` is false for NaN, it
/// would make a broken network look as accurate as the share of
/// environment items. So any such prediction, or a non-finite loss, fails
/// the whole call ([`Error::NotFinite`], with how many and the first
/// item), rather than giving an accuracy.
///
/// # Errors
/// The dataset cannot be read, or the network's outputs are not finite.
pub fn predict(
    model: &Model,
    reader: &Arc<DatasetReader>,
    items: &[usize],
    batch_size: usize,
) -> Result<(Vec<Prediction>, f64)> {
    let device = model.vs.device();
    let loader = Loader::start(
        Arc::clone(reader),
        items.to_vec(),
        batch_size,
        Arc::new(model.normaliser()),
        None,
        &crate::data::AugmentSettings::default(),
    )?;
    let mut out = Vec::with_capacity(items.len());
    let mut loss_sum = 0.0;
    for batch in loader {
        let batch = batch?;
        let (loss, p_self, labels) =
            crate::memory::guard("evaluation", batch_size.min(items.len()), device, || {
                let (images, proprio, labels) = batch.to(device);
                let (probs, loss) = tch::no_grad(|| {
                    let logits = model.net.forward_t(&images, &proprio, false);
                    let loss = logits.cross_entropy_for_logits(&labels);
                    (logits.softmax(-1, Kind::Float), loss)
                });
                let p_self: Vec<f32> =
                    Vec::try_from(probs.select(1, 1).to_device(tch::Device::Cpu))?;
                let labels: Vec<i64> = Vec::try_from(labels.to_device(tch::Device::Cpu))?;
                Ok((loss.double_value(&[]), p_self, labels))
            })?;
        loss_sum += loss * batch.items.len() as f64;
        for ((item, p), l) in batch.items.iter().zip(p_self).zip(labels) {
            out.push(Prediction {
                item: *item,
                p_self: p,
                label_self: l == 1,
            });
        }
    }
    let loss = if items.is_empty() {
        0.0
    } else {
        loss_sum / items.len() as f64
    };
    check_finite(&out, loss)?;
    Ok((out, loss))
}

/// Fails when a prediction's probability or the mean loss is NaN or
/// infinite (see [`predict`]).
///
/// # Errors
/// [`Error::NotFinite`], saying how many predictions and which first.
pub fn check_finite(predictions: &[Prediction], loss: f64) -> Result<()> {
    let mut bad = predictions.iter().filter(|p| !p.p_self.is_finite());
    let first = bad.next();
    let count = usize::from(first.is_some()) + bad.count();
    let advice = "the network's weights or the dataset's inputs hold numbers it cannot compute with: retrain (or take an earlier checkpoint), or rebuild the dataset with `selfsense dataset`";
    if let Some(first) = first {
        return Err(Error::NotFinite(format!(
            "{count} of {} predictions are NaN or infinite (the first for item {}), so no accuracy is given; {advice}",
            predictions.len(),
            first.item
        )));
    }
    if !loss.is_finite() {
        return Err(Error::NotFinite(format!(
            "the mean loss over {} predictions is {loss}, so no figures are given; {advice}",
            predictions.len()
        )));
    }
    Ok(())
}

/// The unseen scene's other footage, for test-time adaptation: the
/// samples of group `group`'s test scene that no test item shows (labels
/// are not read), so the items scored stay unseen. Falls back to the test
/// items' images when the scene has fewer than `at_least` others.
///
/// # Errors
/// No such group.
pub fn adaptation_samples(
    reader: &DatasetReader,
    group: u8,
    at_least: usize,
) -> Result<Vec<usize>> {
    let g = crate::train::group(reader, group)?;
    let m = reader.manifest();
    let tested: std::collections::HashSet<usize> = g
        .test
        .iter()
        .filter_map(|&i| m.items.get(i).map(|item| item.image))
        .collect();
    let others: Vec<usize> = (0..m.samples.len())
        .filter(|&i| {
            !tested.contains(&i)
                && m.sessions
                    .get(m.samples[i].session)
                    .is_some_and(|s| s.scene == g.test_scene)
        })
        .collect();
    if others.len() >= at_least {
        Ok(others)
    } else {
        let mut images: Vec<usize> = tested.into_iter().collect();
        images.sort_unstable();
        Ok(images)
    }
}

/// Re-estimates the network's batch-norm statistics from the images of
/// dataset `samples` (labels are not read): test-time adaptation to a new
/// scene (adaptive batch normalisation, Li et al. 2016). The samples are shuffled (seeded) so
/// each batch mixes the footage, and only whole batches are used, so every
/// batch weighs alike; at least one. Weights are untouched; returns the
/// number of images used.
///
/// # Errors
/// The dataset cannot be read or `samples` is empty.
pub fn adapt_batch_norm(
    model: &mut Model,
    reader: &DatasetReader,
    samples: &[usize],
    batch_size: usize,
) -> Result<usize> {
    let batch_size = batch_size.max(1);
    let mut samples = samples.to_vec();
    selfsense_labeler::dataset::shuffle(&mut samples, &mut selfsense_body::rng::Rng::new(0, 0xada));
    let usable = (samples.len() / batch_size).max(1) * batch_size;
    samples.truncate(usable);
    let size = reader.manifest().size;
    let _ = adapt_batch_norm_to_images(model, size, samples.len(), batch_size, |k, out, mask| {
        reader.read_image(samples[k], out)?;
        // Each sample with its own proprioception's arms.
        if let Some(mask) = mask {
            reader.read_mask(samples[k], mask)?;
        }
        Ok(())
    })?;
    Ok(samples.len())
}

/// [`adapt_batch_norm`] from `count` RGB images of `size`² (row-major, 3
/// bytes a pixel), image `k` written into the buffer by `read(k, buffer,
/// mask)`, with its proprioception's arm mask (`size²` bytes) into `mask`
/// when the model takes one, in batches of `batch_size` (the last may be
/// shorter; give whole batches for equal weights). Returns the number of
/// batches.
///
/// # Errors
/// `read` failed, or `count` is 0.
pub fn adapt_batch_norm_to_images(
    model: &mut Model,
    size: u32,
    count: usize,
    batch_size: usize,
    mut read: impl FnMut(usize, &mut [u8], Option<&mut [u8]>) -> Result<()>,
) -> Result<usize> {
    let size = size as usize;
    let len = size * size * 3;
    let with_mask = model.info.train.proprio_mask;
    let device = model.vs.device();
    let starts: Vec<usize> = (0..count).step_by(batch_size.max(1)).collect();
    let batches = starts.into_iter().map(|start| -> Result<_> {
        let n = batch_size.max(1).min(count - start);
        let mut pixels = vec![0u8; n * len];
        let mut masks = vec![0u8; if with_mask { n * size * size } else { 0 }];
        let mut mask_chunks = masks.chunks_exact_mut(size * size);
        for (k, buffer) in pixels.chunks_exact_mut(len).enumerate() {
            read(
                start + k,
                buffer,
                if with_mask { mask_chunks.next() } else { None },
            )?;
        }
        let images = crate::data::normalise_images(&pixels, n, size, &[]);
        let masks = with_mask.then(|| crate::data::normalise_masks(&masks, n, size, &[]));
        let images =
            crate::data::image_tensor(&images, masks.as_deref(), n, size).to_device(device);
        let n = n as i64;
        // Proprioception does not pass through a batch norm.
        let proprio = Tensor::zeros([n, crate::data::PROPRIO_LEN as i64], (Kind::Float, device));
        Ok((images, proprio, Tensor::zeros([n], (Kind::Int64, device))))
    });
    adapt_batch_norm_on(model, batches)
}

/// [`adapt_batch_norm`] over given `(images, proprioception, labels)`
/// batches (labels ignored): each batch's statistics are measured by a
/// training-mode pass from zeroed running statistics, and the batches' are
/// averaged, as PyTorch's cumulative `momentum=None` does. Returns the
/// number of batches.
///
/// # Errors
/// A batch failed to load, or there was none.
pub fn adapt_batch_norm_on(
    model: &mut Model,
    batches: impl Iterator<Item = Result<(tch::Tensor, tch::Tensor, tch::Tensor)>>,
) -> Result<usize> {
    // tch's batch norm moves its running statistics 0.1 of the way to each
    // batch's, so from zero they hold a tenth of the batch's.
    const MOMENTUM: f64 = 0.1;
    let mut stats: Vec<(String, tch::Tensor)> = model
        .vs
        .variables()
        .into_iter()
        .filter(|(name, _)| name.ends_with(".running_mean") || name.ends_with(".running_var"))
        .collect();
    stats.sort_by(|a, b| a.0.cmp(&b.0));
    let mut sums: Vec<tch::Tensor> = stats.iter().map(|(_, t)| t.zeros_like()).collect();
    let before: Vec<tch::Tensor> = stats.iter().map(|(_, t)| t.copy()).collect();
    let restore = |stats: &mut Vec<(String, tch::Tensor)>| {
        tch::no_grad(|| {
            for ((_, t), old) in stats.iter_mut().zip(&before) {
                t.copy_(old);
            }
        });
    };
    let mut count = 0usize;
    for batch in batches {
        let (images, proprio, _) = match batch {
            Ok(b) => b,
            Err(e) => {
                // Leave the model as it came.
                restore(&mut stats);
                return Err(e);
            }
        };
        tch::no_grad(|| {
            for (_, t) in &mut stats {
                let _ = t.zero_();
            }
            let _ = model.net.forward_t(&images, &proprio, true);
            for ((_, t), sum) in stats.iter().zip(&mut sums) {
                *sum += t / MOMENTUM;
            }
        });
        count += 1;
    }
    if count == 0 {
        return Err(crate::error::Error::InvalidArgument(
            "no images to adapt the batch-norm statistics to".to_owned(),
        ));
    }
    tch::no_grad(|| {
        for ((_, t), sum) in stats.iter_mut().zip(&sums) {
            t.copy_(&(sum / count as f64));
        }
    });
    Ok(count)
}

/// A 2×2 confusion matrix: `[actual][predicted]`, index 0 self, 1 environment.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Confusion {
    /// Counts, rows actual (self, environment), columns predicted.
    pub counts: [[u64; 2]; 2],
}

impl Confusion {
    /// Adds one prediction.
    pub fn add(&mut self, label_self: bool, predicted_self: bool) {
        self.counts[usize::from(!label_self)][usize::from(!predicted_self)] += 1;
    }

    /// Items counted.
    #[must_use]
    pub fn total(&self) -> u64 {
        self.counts.iter().flatten().sum()
    }

    /// The mean of the two classes' recalls (the fraction of self items
    /// called self and of environment items called environment), so that
    /// a constant answer scores 0.5 whatever the class mix; a class with no
    /// items is left out (0 when both are empty).
    #[must_use]
    pub fn balanced_accuracy(&self) -> f64 {
        let recalls: Vec<f64> = [(0, 0), (1, 1)]
            .iter()
            .filter_map(|&(row, right)| {
                let n = self.counts[row][0] + self.counts[row][1];
                (n > 0).then(|| self.counts[row][right] as f64 / n as f64)
            })
            .collect();
        if recalls.is_empty() {
            0.0
        } else {
            recalls.iter().sum::<f64>() / recalls.len() as f64
        }
    }

    /// Fraction right (0 when empty).
    #[must_use]
    pub fn accuracy(&self) -> f64 {
        let total = self.total();
        if total == 0 {
            return 0.0;
        }
        (self.counts[0][0] + self.counts[1][1]) as f64 / total as f64
    }
}

/// What `selfsense eval` reports for one group.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    /// Group number.
    pub group: u8,
    /// The unseen scene.
    pub test_scene: String,
    /// Which items were evaluated.
    pub split: Split,
    /// All evaluated items.
    pub overall: Confusion,
    /// Per confounding case (`case1` …).
    pub cases: BTreeMap<String, Confusion>,
    /// Mean cross-entropy.
    pub loss: f64,
    /// Every prediction.
    pub predictions: Vec<Prediction>,
}

/// Which items of a group.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Split {
    /// The unseen scene.
    #[default]
    Test,
    /// The held-out 20 % of the training scenes.
    Validation,
    /// The unseen scene's own samples as recorded (each its own image,
    /// proprioception and label; case 0), unpaired.
    Unpaired,
}

/// Which items of group `g` a split names.
#[must_use]
pub fn split_items(g: &selfsense_labeler::dataset::Group, split: Split) -> &[usize] {
    match split {
        Split::Test => &g.test,
        Split::Validation => &g.validation,
        Split::Unpaired => &g.unpaired,
    }
}

/// Counts `predictions` overall and per case (`case1` …, `case0` for
/// unpaired samples).
///
/// # Errors
/// A prediction names an item outside the dataset.
pub fn tally(
    reader: &DatasetReader,
    predictions: &[Prediction],
) -> Result<(Confusion, BTreeMap<String, Confusion>)> {
    let mut overall = Confusion::default();
    let mut cases: BTreeMap<String, Confusion> = BTreeMap::new();
    for p in predictions {
        overall.add(p.label_self, p.predicted_self());
        let case = crate::data::item(reader, p.item)?.case;
        cases
            .entry(format!("case{case}"))
            .or_default()
            .add(p.label_self, p.predicted_self());
    }
    Ok((overall, cases))
}

impl Split {
    /// Its name on the command line.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Test => "test",
            Self::Validation => "validation",
            Self::Unpaired => "unpaired",
        }
    }
}

/// Evaluates `model` on group `group`'s `split` (the test split is the unseen scene).
///
/// # Errors
/// The group does not exist or the dataset cannot be read.
pub fn evaluate(
    model: &Model,
    reader: &Arc<DatasetReader>,
    group: u8,
    split: Split,
    batch_size: usize,
) -> Result<EvalReport> {
    let g = crate::train::group(reader, group)?;
    let items = split_items(g, split);
    if items.is_empty() {
        return Err(Error::InvalidArgument(format!(
            "group {group}'s {} split is empty{}",
            split.name(),
            if split == Split::Unpaired {
                "; rebuild the dataset with this selfsense, which lists the unseen scene's samples"
            } else {
                ""
            }
        )));
    }
    let (predictions, loss) = predict(model, reader, items, batch_size)?;
    let (overall, cases) = tally(reader, &predictions)?;
    Ok(EvalReport {
        group,
        test_scene: g.test_scene.clone(),
        split,
        overall,
        cases,
        loss,
        predictions,
    })
}

/// What each case is, for reports.
#[must_use]
pub fn case_description(case: &str) -> &'static str {
    match case {
        "case0" => "a sample as recorded: its own image and proprioception (either label)",
        "case1" => "self image + its proprioception (self)",
        "case2" => "environment image + its proprioception (environment)",
        "case3" => "self image + environment proprioception (environment)",
        "case4" => "environment image + self proprioception (environment)",
        "case5" => "self image + self proprioception of another pose (environment)",
        _ => "",
    }
}

impl EvalReport {
    /// A Markdown summary: accuracy, the confusion matrix, and per case.
    #[must_use]
    pub fn markdown(&self) -> String {
        use std::fmt::Write as _;
        let mut s = String::new();
        let which = match self.split {
            Split::Test => format!("unseen scene `{}`", self.test_scene),
            Split::Validation => format!(
                "validation split (unseen scene `{}` left out)",
                self.test_scene
            ),
            Split::Unpaired => format!(
                "unseen scene `{}`, its samples as recorded",
                self.test_scene
            ),
        };
        let _ = writeln!(
            s,
            "## Group {} — {which}: accuracy {:.1} % ({} items)\n",
            self.group,
            100.0 * self.overall.accuracy(),
            self.overall.total()
        );
        s.push_str(&confusion_markdown(&self.overall));
        s.push_str("\n| case | what | items | accuracy | self→self | self→env | env→self | env→env |\n|---|---|---|---|---|---|---|---|\n");
        for (case, c) in &self.cases {
            let _ = writeln!(
                s,
                "| {case} | {} | {} | {:.1} % | {} | {} | {} | {} |",
                case_description(case),
                c.total(),
                100.0 * c.accuracy(),
                c.counts[0][0],
                c.counts[0][1],
                c.counts[1][0],
                c.counts[1][1]
            );
        }
        s
    }
}

/// A confusion matrix as a Markdown table.
#[must_use]
pub fn confusion_markdown(c: &Confusion) -> String {
    format!(
        "| actual \\ predicted | self | environment |\n|---|---|---|\n| self | {} | {} |\n| environment | {} | {} |\n",
        c.counts[0][0], c.counts[0][1], c.counts[1][0], c.counts[1][1]
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn balanced_accuracy_puts_a_constant_answer_at_a_half() {
        let mut c = Confusion::default();
        for _ in 0..25 {
            c.add(true, false);
        }
        for _ in 0..75 {
            c.add(false, false);
        }
        assert!((c.accuracy() - 0.75).abs() < 1e-12);
        assert!((c.balanced_accuracy() - 0.5).abs() < 1e-12);
        // The kinematic rule's pattern: self right, one env case in three wrong.
        let mut k = Confusion::default();
        for _ in 0..25 {
            k.add(true, true);
        }
        for _ in 0..50 {
            k.add(false, false);
        }
        for _ in 0..25 {
            k.add(false, true);
        }
        assert!((k.accuracy() - 0.75).abs() < 1e-12);
        assert!((k.balanced_accuracy() - f64::midpoint(1.0, 2.0 / 3.0)).abs() < 1e-12);
        let mut one_class = Confusion::default();
        one_class.add(false, false);
        assert!((one_class.balanced_accuracy() - 1.0).abs() < 1e-12);
        assert!(Confusion::default().balanced_accuracy().abs() < 1e-12);
    }

    #[test]
    fn non_finite_predictions_give_no_accuracy() {
        let p = |item, p_self| Prediction {
            item,
            p_self,
            label_self: false,
        };
        assert!(check_finite(&[p(0, 0.2), p(1, 0.9)], 0.4).is_ok());
        let err = check_finite(&[p(0, 0.2), p(4, f32::NAN), p(5, f32::NAN)], 0.4)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("2 of 3 predictions are NaN or infinite (the first for item 4)")
                && err.contains("no accuracy"),
            "{err}"
        );
        let err = check_finite(&[p(0, 0.2)], f64::INFINITY)
            .unwrap_err()
            .to_string();
        assert!(err.contains("mean loss over 1 predictions is inf"), "{err}");
    }
}
