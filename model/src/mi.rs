//! The paper's comparison of the four group models: mutual information
//! between their final-layer weights, from 20-bin joint histograms.

use tch::{Device, Kind};

use crate::checkpoint::Model;
use crate::error::{Error, Result};

/// Bins per axis, as the paper.
pub const BINS: usize = 20;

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

/// Mutual information (nats) of paired values `a`, `b`, estimated from a
/// `bins × bins` joint histogram over each one's range; also the histogram
/// (row `a`'s bin, column `b`'s), for plotting.
///
/// # Errors
/// The two have different lengths or are empty.
pub fn mutual_information(a: &[f32], b: &[f32], bins: usize) -> Result<(f64, Vec<f64>)> {
    if a.len() != b.len() || a.is_empty() || bins == 0 {
        return Err(Error::InvalidArgument(format!(
            "the final layers differ in size ({} and {} weights); compare models of one --arch",
            a.len(),
            b.len()
        )));
    }
    let bin = |v: &[f32]| -> Vec<usize> {
        let lo = v.iter().copied().fold(f32::INFINITY, f32::min);
        let hi = v.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let width = (hi - lo).max(f32::MIN_POSITIVE);
        v.iter()
            .map(|x| (((x - lo) / width * bins as f32) as usize).min(bins - 1))
            .collect()
    };
    let (ba, bb) = (bin(a), bin(b));
    let n = a.len() as f64;
    let mut joint = vec![0f64; bins * bins];
    for (i, j) in ba.iter().zip(&bb) {
        joint[i * bins + j] += 1.0;
    }
    let pa: Vec<f64> = (0..bins)
        .map(|i| joint[i * bins..(i + 1) * bins].iter().sum::<f64>() / n)
        .collect();
    let pb: Vec<f64> = (0..bins)
        .map(|j| (0..bins).map(|i| joint[i * bins + j]).sum::<f64>() / n)
        .collect();
    let mut mi = 0.0;
    for i in 0..bins {
        for j in 0..bins {
            let p = joint[i * bins + j] / n;
            if p > 0.0 {
                mi += p * (p / (pa[i] * pb[j])).ln();
            }
        }
    }
    Ok((mi, joint))
}

#[cfg(test)]
mod tests {
    use super::*;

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
