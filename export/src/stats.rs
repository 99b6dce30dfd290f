//! Feature statistics as LeRobot's `meta/stats.json` holds them: per
//! feature `min`, `max`, `mean`, `std` (population, over the frames),
//! `count` (the frames) and the quantiles `q01`, `q10`, `q50`, `q90`,
//! `q99` (nearest rank, [`selfsense_body::stats::percentile`]); each a list
//! with one value per element of the feature (one for a scalar), and for a
//! camera one per colour channel as `[[[r]], [[g]], [[b]]]` over every
//! pixel, scaled to 0 … 1, without quantiles.

use serde_json::{Value, json};

/// The quantiles written, by name and fraction.
pub const QUANTILES: [(&str, f64); 5] = [
    ("q01", 0.01),
    ("q10", 0.10),
    ("q50", 0.50),
    ("q90", 0.90),
    ("q99", 0.99),
];

/// The statistics of one numeric feature over some frames.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    /// Smallest value of each element.
    pub min: Vec<f64>,
    /// Largest value of each element.
    pub max: Vec<f64>,
    /// Mean of each element.
    pub mean: Vec<f64>,
    /// Population standard deviation of each element.
    pub std: Vec<f64>,
    /// The frames.
    pub count: u64,
    /// Each of [`QUANTILES`], one value per element.
    pub quantiles: Vec<Vec<f64>>,
}

impl Summary {
    /// The statistics of `frames` rows of `dim` values each, laid out row
    /// after row in `values`. `None` for no rows.
    #[must_use]
    pub fn of_rows(values: &[f64], dim: usize) -> Option<Self> {
        if dim == 0 || values.is_empty() || !values.len().is_multiple_of(dim) {
            return None;
        }
        let frames = values.len() / dim;
        let mut summary = Self {
            min: Vec::with_capacity(dim),
            max: Vec::with_capacity(dim),
            mean: Vec::with_capacity(dim),
            std: Vec::with_capacity(dim),
            count: frames as u64,
            quantiles: vec![Vec::with_capacity(dim); QUANTILES.len()],
        };
        let mut column = Vec::with_capacity(frames);
        for d in 0..dim {
            column.clear();
            column.extend(values.iter().skip(d).step_by(dim).copied());
            let n = column.len() as f64;
            let mean = column.iter().sum::<f64>() / n;
            let var = column.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
            summary
                .min
                .push(column.iter().copied().fold(f64::INFINITY, f64::min));
            summary
                .max
                .push(column.iter().copied().fold(f64::NEG_INFINITY, f64::max));
            summary.mean.push(mean);
            summary.std.push(var.sqrt());
            for (q, (_, fraction)) in summary.quantiles.iter_mut().zip(QUANTILES) {
                q.push(selfsense_body::stats::percentile(&column, fraction).unwrap_or(f64::NAN));
            }
        }
        Some(summary)
    }

    /// As `stats.json` holds it.
    #[must_use]
    pub fn to_json(&self) -> Value {
        let mut map = serde_json::Map::new();
        map.insert("min".to_owned(), json!(self.min));
        map.insert("max".to_owned(), json!(self.max));
        map.insert("mean".to_owned(), json!(self.mean));
        map.insert("std".to_owned(), json!(self.std));
        map.insert("count".to_owned(), json!([self.count]));
        for ((name, _), q) in QUANTILES.iter().zip(&self.quantiles) {
            map.insert((*name).to_owned(), json!(q));
        }
        Value::Object(map)
    }
}

/// Running per-channel statistics of RGB frames.
#[derive(Debug, Clone, Default)]
pub struct ImageStats {
    sum: [f64; 3],
    sum_sq: [f64; 3],
    min: [u8; 3],
    max: [u8; 3],
    pixels: u64,
    frames: u64,
}

impl ImageStats {
    /// Adds one frame of RGB pixels.
    pub fn push(&mut self, rgb: &[u8]) {
        if self.pixels == 0 {
            self.min = [u8::MAX; 3];
        }
        let mut sum = [0u64; 3];
        let mut sum_sq = [0u64; 3];
        for pixel in rgb.chunks_exact(3) {
            for c in 0..3 {
                let v = pixel[c];
                sum[c] += u64::from(v);
                sum_sq[c] += u64::from(v) * u64::from(v);
                self.min[c] = self.min[c].min(v);
                self.max[c] = self.max[c].max(v);
            }
        }
        for c in 0..3 {
            self.sum[c] += sum[c] as f64;
            self.sum_sq[c] += sum_sq[c] as f64;
        }
        self.pixels += (rgb.len() / 3) as u64;
        self.frames += 1;
    }

    /// As `stats.json` holds it: each statistic a list of three channels,
    /// each `[[value]]`, scaled to 0 … 1; `None` before any frame.
    #[must_use]
    pub fn to_json(&self) -> Option<Value> {
        if self.pixels == 0 {
            return None;
        }
        let n = self.pixels as f64;
        let per_channel = |f: &dyn Fn(usize) -> f64| json!([[[f(0)]], [[f(1)]], [[f(2)]]]);
        let mean = |c: usize| self.sum[c] / n / 255.0;
        let std = |c: usize| {
            let m = self.sum[c] / n;
            ((self.sum_sq[c] / n - m * m).max(0.0)).sqrt() / 255.0
        };
        Some(json!({
            "min": per_channel(&|c| f64::from(self.min[c]) / 255.0),
            "max": per_channel(&|c| f64::from(self.max[c]) / 255.0),
            "mean": per_channel(&mean),
            "std": per_channel(&std),
            "count": [self.frames],
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_are_summarised_per_element() {
        // Two elements over four frames.
        let rows = [1.0, 10.0, 2.0, 20.0, 3.0, 30.0, 4.0, 40.0];
        let s = Summary::of_rows(&rows, 2).unwrap();
        assert_eq!(s.count, 4);
        assert_eq!(s.min, [1.0, 10.0]);
        assert_eq!(s.max, [4.0, 40.0]);
        assert_eq!(s.mean, [2.5, 25.0]);
        let std = 1.25f64.sqrt();
        assert!((s.std[0] - std).abs() < 1e-12 && (s.std[1] - 10.0 * std).abs() < 1e-9);
        // Nearest rank: q50 of 1…4 is 2, q99 is 4, q01 is 1.
        assert_eq!(s.quantiles[2], [2.0, 20.0]);
        assert_eq!(s.quantiles[4], [4.0, 40.0]);
        assert_eq!(s.quantiles[0], [1.0, 10.0]);
        let json = s.to_json();
        assert_eq!(json["count"], json!([4]));
        assert_eq!(json["q50"], json!([2.0, 20.0]));
        assert!(Summary::of_rows(&[], 2).is_none());
        assert!(Summary::of_rows(&[1.0, 2.0, 3.0], 2).is_none());
    }

    #[test]
    fn images_are_summarised_per_channel() {
        let mut stats = ImageStats::default();
        assert!(stats.to_json().is_none());
        stats.push(&[0, 255, 10, 0, 255, 30]);
        stats.push(&[0, 255, 20, 0, 255, 40]);
        let json = stats.to_json().unwrap();
        assert_eq!(json["count"], json!([2]));
        assert_eq!(json["min"], json!([[[0.0]], [[1.0]], [[10.0 / 255.0]]]));
        assert_eq!(json["max"][2], json!([[40.0 / 255.0]]));
        let mean = json["mean"][2][0][0].as_f64().unwrap();
        assert!((mean - 25.0 / 255.0).abs() < 1e-12);
        let std = json["std"][2][0][0].as_f64().unwrap();
        assert!((std - 125.0f64.sqrt() / 255.0).abs() < 1e-9, "{std}");
        assert_eq!(json["std"][0], json!([[0.0]]));
    }
}
