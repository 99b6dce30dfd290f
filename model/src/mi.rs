//! The paper's comparison of the four group models: mutual information
//! between their final-layer weights, from 20-bin joint histograms, and
//! what that statistic gives where there is nothing to share.
//!
//! With a few dozen weights a histogram estimate of mutual information is
//! far above zero even for unrelated values (its small-sample bias), so the
//! trained pairs' figures are read against two nulls, each drawn
//! [`NullOptions::draws`] times and summarised as mean ± standard deviation
//! ([`MeanStd`]):
//!
//! * **independent initialisation**: two untrained networks of the same
//!   layout built from different seeds ([`Model::new`]), their `fc2.weight`
//!   compared; what networks that never saw the same data or the same
//!   initialisation share;
//! * **permuted weights**: one trained network's `fc2.weight` against a
//!   random permutation of another's (draw `k` takes the `k`-th ordered pair
//!   `a ≠ b` in turn); the same values with their pairing destroyed.
//!
//! [`mi_report`] computes the table and both nulls into a [`MiReport`].

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};
use tch::{Device, Kind};

use crate::checkpoint::Model;
use crate::config::CheckpointInfo;
use crate::error::{Error, Result};

/// Bins per axis, as the paper.
pub const BINS: usize = 20;

/// Draws of each null unless told otherwise.
pub const DEFAULT_NULL_DRAWS: usize = 20;

/// The final layer's weights (`fc2.weight`), flattened.
///
/// # Errors
/// The model has no `fc2`.
pub fn final_layer_weights(model: &Model) -> Result<Vec<f32>> {
    let vars = model.vs.variables();
    let w = vars
        .get("fc2.weight")
        .ok_or_else(|| Error::InvalidArgument("the model has no fc2.weight".to_owned()))?;
    Ok(Vec::try_from(
        w.to_device(Device::Cpu).to_kind(Kind::Float).flatten(0, -1),
    )?)
}

/// A joint histogram of paired values and their mutual information.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    /// Mutual information, nats.
    pub mi: f64,
    /// Counts, `bins × bins`, row-major: row `a`'s bin, column `b`'s.
    pub counts: Vec<f64>,
    /// Bins per axis.
    pub bins: usize,
    /// Smallest and largest `a`: the range `a`'s bins span.
    pub a_range: (f32, f32),
    /// Smallest and largest `b`.
    pub b_range: (f32, f32),
}

/// The joint histogram of paired values `a`, `b` (`bins × bins`, each axis
/// over its own values' range, as the paper) and the mutual information
/// (nats) estimated from it.
///
/// # Errors
/// The two have different lengths or are empty, or `bins` is 0.
pub fn joint(a: &[f32], b: &[f32], bins: usize) -> Result<Joint> {
    if bins == 0 {
        return Err(Error::InvalidArgument(
            "a joint histogram needs at least one bin per axis".to_owned(),
        ));
    }
    if a.len() != b.len() || a.is_empty() {
        return Err(Error::InvalidArgument(format!(
            "the final layers differ in size ({} and {} weights); compare models of one --arch",
            a.len(),
            b.len()
        )));
    }
    let range = |v: &[f32]| {
        let lo = v.iter().copied().fold(f32::INFINITY, f32::min);
        let hi = v.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        (lo, hi)
    };
    let bin = |v: &[f32], (lo, hi): (f32, f32)| -> Vec<usize> {
        let width = (hi - lo).max(f32::MIN_POSITIVE);
        v.iter()
            .map(|x| (((x - lo) / width * bins as f32) as usize).min(bins - 1))
            .collect()
    };
    let (a_range, b_range) = (range(a), range(b));
    let (ba, bb) = (bin(a, a_range), bin(b, b_range));
    let n = a.len() as f64;
    let mut counts = vec![0f64; bins * bins];
    for (i, j) in ba.iter().zip(&bb) {
        counts[i * bins + j] += 1.0;
    }
    let pa: Vec<f64> = (0..bins)
        .map(|i| counts[i * bins..(i + 1) * bins].iter().sum::<f64>() / n)
        .collect();
    let pb: Vec<f64> = (0..bins)
        .map(|j| (0..bins).map(|i| counts[i * bins + j]).sum::<f64>() / n)
        .collect();
    let mut mi = 0.0;
    for i in 0..bins {
        for j in 0..bins {
            let p = counts[i * bins + j] / n;
            if p > 0.0 {
                mi += p * (p / (pa[i] * pb[j])).ln();
            }
        }
    }
    Ok(Joint {
        mi,
        counts,
        bins,
        a_range,
        b_range,
    })
}

/// Mutual information (nats) of paired values `a`, `b`, estimated from a
/// `bins × bins` joint histogram over each one's range; also the histogram
/// (row `a`'s bin, column `b`'s), for plotting. [`joint`] gives the ranges
/// too.
///
/// # Errors
/// The two have different lengths or are empty, or `bins` is 0.
pub fn mutual_information(a: &[f32], b: &[f32], bins: usize) -> Result<(f64, Vec<f64>)> {
    let j = joint(a, b, bins)?;
    Ok((j.mi, j.counts))
}

/// Mean and sample standard deviation of a statistic over its draws.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MeanStd {
    /// Mean.
    pub mean: f64,
    /// Sample standard deviation (divisor `count − 1`; 0 for one value).
    pub std: f64,
    /// Values summarised.
    pub count: usize,
}

impl MeanStd {
    /// The summary of `values` (all zero when there are none).
    #[must_use]
    pub fn of(values: &[f64]) -> Self {
        let count = values.len();
        if count == 0 {
            return Self {
                mean: 0.0,
                std: 0.0,
                count,
            };
        }
        let mean = values.iter().sum::<f64>() / count as f64;
        let std = if count > 1 {
            (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (count - 1) as f64).sqrt()
        } else {
            0.0
        };
        Self { mean, std, count }
    }
}

impl std::fmt::Display for MeanStd {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:.3} ± {:.3}", self.mean, self.std)
    }
}

/// How the nulls are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct NullOptions {
    /// Draws of each null (pairs of untrained networks; permutations).
    pub draws: usize,
    /// First seed: untrained pair `k` is built from seeds `seed + 2k` and
    /// `seed + 2k + 1`, permutation `k` is drawn from `seed + k`.
    pub seed: u64,
}

impl Default for NullOptions {
    fn default() -> Self {
        Self {
            draws: DEFAULT_NULL_DRAWS,
            seed: 0,
        }
    }
}

/// `SplitMix64`: a small seeded generator, so that the permutations depend
/// on their seed alone (libtorch's generator is global).
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `0..n` (`n > 0`; the modulo bias is below 2⁻⁵⁰ for any
    /// length a layer has).
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// `values` in a random order drawn from `seed` (Fisher–Yates).
#[must_use]
pub fn permuted(values: &[f32], seed: u64) -> Vec<f32> {
    let mut rng = SplitMix(seed);
    let mut out = values.to_vec();
    for i in (1..out.len()).rev() {
        out.swap(i, rng.below(i + 1));
    }
    out
}

/// The permuted-weights null: for draw `k`, the mutual information of
/// network `a`'s weights against a permutation (seed `seed + k`) of network
/// `b`'s, `(a, b)` the `k`-th ordered pair `a ≠ b` in turn (a network
/// against itself when there is only one).
///
/// # Errors
/// No networks, or their layers differ in size.
pub fn permuted_null(weights: &[Vec<f32>], options: NullOptions) -> Result<Vec<f64>> {
    let n = weights.len();
    if n == 0 {
        return Err(Error::InvalidArgument(
            "the permuted null needs at least one network's weights".to_owned(),
        ));
    }
    let pairs: Vec<(usize, usize)> = if n == 1 {
        vec![(0, 0)]
    } else {
        (0..n)
            .flat_map(|a| (0..n).filter(move |&b| b != a).map(move |b| (a, b)))
            .collect()
    };
    (0..options.draws)
        .map(|k| {
            let (a, b) = pairs[k % pairs.len()];
            let shuffled = permuted(&weights[b], options.seed.wrapping_add(k as u64));
            Ok(joint(&weights[a], &shuffled, BINS)?.mi)
        })
        .collect()
}

/// The independent-initialisation null: for draw `k`, the mutual
/// information of the final-layer weights of two untrained networks of
/// `info`'s layout, built on the CPU from seeds `seed + 2k` and
/// `seed + 2k + 1`.
///
/// # Errors
/// A network has no `fc2.weight`.
pub fn independent_init_null(info: &CheckpointInfo, options: NullOptions) -> Result<Vec<f64>> {
    (0..options.draws as u64)
        .map(|k| {
            let seed = options.seed.wrapping_add(2 * k);
            let a = final_layer_weights(&Model::new(info.clone(), Device::Cpu, seed))?;
            let b =
                final_layer_weights(&Model::new(info.clone(), Device::Cpu, seed.wrapping_add(1)))?;
            Ok(joint(&a, &b, BINS)?.mi)
        })
        .collect()
}

/// The group models' mutual information and what it is read against.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MiReport {
    /// The models' names, in order.
    pub names: Vec<String>,
    /// Bins per axis.
    pub bins: usize,
    /// Final-layer weights per network.
    pub weights: usize,
    /// Mutual information (nats) of every ordered pair; the diagonal is
    /// each network's own weights' entropy, the most a pair can share.
    pub table: Vec<Vec<f64>>,
    /// Over the pairs `a < b` of the table.
    pub trained_pairs: MeanStd,
    /// Over pairs of untrained, independently initialised networks.
    pub null_independent_init: MeanStd,
    /// Over trained weights against permutations of another's.
    pub null_permuted: MeanStd,
    /// How the nulls were drawn.
    pub null: NullOptions,
}

impl MiReport {
    /// "trained pairs: x; null (independent init): m ± s; null (permuted): m ± s".
    #[must_use]
    pub fn summary(&self) -> String {
        format!(
            "trained pairs: {}; null (independent init): {}; null (permuted): {}",
            self.trained_pairs, self.null_independent_init, self.null_permuted
        )
    }

    /// The table and the nulls as Markdown.
    #[must_use]
    pub fn markdown(&self) -> String {
        let n = self.names.len();
        let mut md = String::from("| MI (nats) |");
        for name in &self.names {
            let _ = write!(md, " {name} |");
        }
        md.push_str("\n|---|");
        md.push_str(&"---|".repeat(n));
        md.push('\n');
        for (name, row) in self.names.iter().zip(&self.table) {
            let _ = write!(md, "| {name} |");
            for v in row {
                let _ = write!(md, " {v:.3} |");
            }
            md.push('\n');
        }
        let _ = write!(
            md,
            "\n{}.\n\nMean ± standard deviation, {} bins per axis, {} weights per network \
             (`fc2.weight`). Trained pairs: the {} pairs a < b above. Null (independent init): \
             {} pairs of untrained networks of the same layout from different seeds. Null \
             (permuted): {} draws of one trained network's weights against a random \
             permutation of another's. The diagonal is each network's own entropy, the most \
             a pair can share.\n",
            self.summary(),
            self.bins,
            self.weights,
            self.trained_pairs.count,
            self.null_independent_init.count,
            self.null_permuted.count,
        );
        md
    }
}

/// Mutual information between every pair of `models` (labelled `names`,
/// one a model) and both nulls ([`permuted_null`],
/// [`independent_init_null`] on the first model's layout).
///
/// # Errors
/// No models, names and models differ in number, or their final layers
/// differ in size.
pub fn mi_report(models: &[Model], names: &[String], options: NullOptions) -> Result<MiReport> {
    let first = models.first().ok_or_else(|| {
        Error::InvalidArgument("mutual information needs at least one model".to_owned())
    })?;
    if names.len() != models.len() {
        return Err(Error::InvalidArgument(format!(
            "{} names for {} models; name every model once",
            names.len(),
            models.len()
        )));
    }
    let weights: Vec<Vec<f32>> = models
        .iter()
        .map(final_layer_weights)
        .collect::<Result<_, _>>()?;
    let table = weights
        .iter()
        .map(|a| weights.iter().map(|b| Ok(joint(a, b, BINS)?.mi)).collect())
        .collect::<Result<Vec<Vec<f64>>>>()?;
    let pairs: Vec<f64> = (0..table.len())
        .flat_map(|a| (a + 1..table.len()).map(move |b| (a, b)))
        .map(|(a, b)| table[a][b])
        .collect();
    Ok(MiReport {
        names: names.to_vec(),
        bins: BINS,
        weights: weights[0].len(),
        trained_pairs: MeanStd::of(&pairs),
        null_independent_init: MeanStd::of(&independent_init_null(&first.info, options)?),
        null_permuted: MeanStd::of(&permuted_null(&weights, options)?),
        table,
        null: options,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `n` standard normal values from `rng` (Box–Muller).
    fn normals(rng: &mut SplitMix, n: usize) -> Vec<f32> {
        let mut uniform = || (rng.next() >> 11) as f64 / (1u64 << 53) as f64;
        (0..n)
            .map(|_| {
                let (u, v) = (uniform().max(1e-300), uniform());
                ((-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()) as f32
            })
            .collect()
    }

    fn info() -> CheckpointInfo {
        CheckpointInfo {
            format: crate::config::CHECKPOINT_FORMAT,
            arch: crate::config::Arch::Paper,
            image_size: 32,
            proprio_mean: vec![0.0; 51],
            proprio_std: vec![1.0; 51],
            train: crate::config::TrainConfig::default(),
            epoch: 1,
            validation_accuracy: 0.5,
            test_scene: "in_lab".to_owned(),
        }
    }

    #[test]
    fn unrelated_values_share_about_1_4_nats_at_64_values_and_20_bins() {
        // The small-sample bias: independent N(0, 1) vectors of the paper
        // network's 64 final-layer weights give about 1.37 nats, not 0.
        let mut rng = SplitMix(17);
        let (mut null, mut same) = (Vec::new(), Vec::new());
        for _ in 0..200 {
            let (a, b) = (normals(&mut rng, 64), normals(&mut rng, 64));
            null.push(joint(&a, &b, BINS).unwrap().mi);
            same.push(joint(&a, &a, BINS).unwrap().mi);
        }
        let (null, same) = (MeanStd::of(&null), MeanStd::of(&same));
        assert!((1.25..1.50).contains(&null.mean), "{null}");
        assert!((0.05..0.2).contains(&null.std), "{null}");
        assert!(
            same.mean > null.mean + 1.0,
            "identical {same} vs independent {null}"
        );
        assert!(same.mean <= (BINS as f64).ln());
    }

    #[test]
    fn a_permutation_keeps_the_values_and_depends_on_its_seed_alone() {
        let v: Vec<f32> = (0..64).map(|i| i as f32).collect();
        let p = permuted(&v, 3);
        assert_eq!(p, permuted(&v, 3));
        assert_ne!(p, permuted(&v, 4));
        assert_ne!(p, v);
        let mut sorted = p.clone();
        sorted.sort_by(f32::total_cmp);
        assert_eq!(sorted, v);
        assert!(permuted(&[], 1).is_empty());
    }

    #[test]
    fn the_permuted_null_lies_below_identical_weights() {
        let mut rng = SplitMix(5);
        let w = normals(&mut rng, 64);
        let weights = vec![w.clone(), w.clone()];
        let identical = joint(&weights[0], &weights[1], BINS).unwrap().mi;
        let null = permuted_null(&weights, NullOptions { draws: 20, seed: 9 }).unwrap();
        assert_eq!(null.len(), 20);
        let summary = MeanStd::of(&null);
        assert!(
            summary.mean + 4.0 * summary.std < identical,
            "permuted {summary} vs identical {identical:.3}"
        );
        assert_eq!(
            null,
            permuted_null(&weights, NullOptions { draws: 20, seed: 9 }).unwrap()
        );
        assert!(permuted_null(&[], NullOptions::default()).is_err());
    }

    #[test]
    fn mean_and_sample_deviation() {
        let s = MeanStd::of(&[1.0, 2.0, 3.0, 4.0]);
        assert!((s.mean - 2.5).abs() < 1e-12);
        assert!((s.std - (5.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert_eq!(s.count, 4);
        assert!(MeanStd::of(&[2.0]).std.abs() < f64::EPSILON);
        assert_eq!(MeanStd::of(&[]).count, 0);
        assert_eq!(s.to_string(), "2.500 ± 1.291");
    }

    #[test]
    fn the_report_reads_trained_pairs_against_both_nulls() {
        let models: Vec<Model> = [11, 12, 11]
            .into_iter()
            .map(|seed| Model::new(info(), Device::Cpu, seed))
            .collect();
        let names: Vec<String> = (1..=3).map(|g| format!("group {g}")).collect();
        let null = NullOptions { draws: 3, seed: 40 };
        let r = mi_report(&models, &names, null).unwrap();
        assert_eq!(r.weights, 64);
        assert_eq!(r.table.len(), 3);
        for a in 0..3 {
            for b in 0..3 {
                assert!((r.table[a][b] - r.table[b][a]).abs() < 1e-12);
                assert!(r.table[a][b] <= r.table[a][a] + 1e-12);
            }
        }
        // Models 1 and 3 are one initialisation: they share everything.
        assert!((r.table[0][2] - r.table[0][0]).abs() < 1e-12);
        assert_eq!(r.trained_pairs.count, 3);
        assert_eq!(r.null_independent_init.count, 3);
        assert_eq!(r.null_permuted.count, 3);
        assert!(r.null_independent_init.mean > 0.5 && r.null_independent_init.mean < r.table[0][0]);
        let md = r.markdown();
        assert!(md.contains("| group 3 |"), "{md}");
        assert!(md.contains(&r.summary()), "{md}");
        assert!(r.summary().starts_with("trained pairs: "));
        // The nulls follow their seed.
        let again = independent_init_null(&info(), null).unwrap();
        assert!((MeanStd::of(&again).mean - r.null_independent_init.mean).abs() < 1e-12);
        assert!(mi_report(&models, &names[..2], null).is_err());
        assert!(mi_report(&[], &[], null).is_err());
    }

    #[test]
    fn the_figures_and_tables_are_written() {
        let dir = tempfile::tempdir().unwrap();
        let models: Vec<Model> = [1, 2]
            .into_iter()
            .map(|seed| Model::new(info(), Device::Cpu, seed))
            .collect();
        let names = vec!["group 1".to_owned(), "group 2".to_owned()];
        let r = crate::figures::write_mi(
            &models,
            &names,
            NullOptions { draws: 2, seed: 0 },
            dir.path(),
        )
        .unwrap();
        for file in ["hist-1-2.png", "hist-2-1.png"] {
            let img = image::open(dir.path().join(file)).unwrap();
            assert_eq!(
                (img.width(), img.height()),
                crate::plot::HISTOGRAM_SIZE,
                "{file}"
            );
        }
        assert!(!dir.path().join("hist-1-1.png").exists());
        let json: MiReport =
            serde_json::from_slice(&std::fs::read(dir.path().join("mi.json")).unwrap()).unwrap();
        assert_eq!(json, r);
        let md = std::fs::read_to_string(dir.path().join("mi.md")).unwrap();
        assert!(md.contains("null (independent init): "), "{md}");
        let (table_md, table) = crate::figures::mi_table(&models, &names, dir.path()).unwrap();
        assert_eq!(table, r.table);
        assert!(table_md.contains("null (permuted): "));
    }

    #[test]
    fn identical_weights_share_the_most_information() {
        let a: Vec<f32> = (0..400).map(|i| ((i * 37) % 101) as f32).collect();
        let shuffled: Vec<f32> = (0..400).map(|i| ((i * 53 + 11) % 97) as f32).collect();
        let (same, _) = mutual_information(&a, &a, BINS).unwrap();
        let (other, hist) = mutual_information(&a, &shuffled, BINS).unwrap();
        assert!(same > other, "{same} vs {other}");
        // MI of a variable with itself is its entropy, at most ln(bins).
        assert!(same <= (BINS as f64).ln() + 1e-9);
        assert!((hist.iter().sum::<f64>() - 400.0).abs() < 1e-9);
        assert!(mutual_information(&a, &a[..10], BINS).is_err());
    }
}
