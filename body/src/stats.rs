//! Order statistics: the one percentile every report uses (the session
//! overview's skews, the live figures, the benchmarks, the saliency scale).

use std::cmp::Ordering;

/// Values [`percentile`] can rank: a total order (floats by `total_cmp`,
/// so NaN ranks above +∞ and never breaks the sort).
pub trait Ranked: Copy {
    /// The order.
    fn rank_cmp(&self, other: &Self) -> Ordering;
}

macro_rules! ranked_by_ord {
    ($($t:ty),*) => {$(
        impl Ranked for $t {
            fn rank_cmp(&self, other: &Self) -> Ordering {
                self.cmp(other)
            }
        }
    )*};
}

ranked_by_ord!(u32, u64, i64, usize);

impl Ranked for f32 {
    fn rank_cmp(&self, other: &Self) -> Ordering {
        self.total_cmp(other)
    }
}

impl Ranked for f64 {
    fn rank_cmp(&self, other: &Self) -> Ordering {
        self.total_cmp(other)
    }
}

/// The nearest-rank percentile of `values`, in any order: the smallest
/// value with at least `fraction` (0 to 1) of the values at or below it,
/// i.e. the value of rank ⌈`fraction` · n⌉ (at least 1) in ascending
/// order. `fraction` 0 gives the minimum, 1 the maximum, 0.5 the median
/// (the lower middle value for an even count); it is always one of the
/// values, never an interpolation. `None` when there are none.
///
/// ```
/// use selfsense_body::stats::percentile;
///
/// let v = [5.0, 1.0, 4.0, 2.0, 3.0];
/// assert_eq!(percentile(&v, 0.5), Some(3.0));
/// assert_eq!(percentile(&v, 0.0), Some(1.0));
/// assert_eq!(percentile(&v, 1.0), Some(5.0));
/// assert_eq!(percentile::<f64>(&[], 0.5), None);
/// ```
#[must_use]
pub fn percentile<T: Ranked>(values: &[T], fraction: f64) -> Option<T> {
    if values.is_empty() {
        return None;
    }
    let n = values.len();
    // NaN reads as 0: the minimum.
    let rank = (fraction.clamp(0.0, 1.0) * n as f64).ceil() as usize;
    let mut copy = values.to_vec();
    let (_, value, _) = copy.select_nth_unstable_by(rank.clamp(1, n) - 1, T::rank_cmp);
    Some(*value)
}

#[cfg(test)]
mod tests {
    use super::percentile;

    #[test]
    fn percentiles_are_nearest_rank() {
        let v: Vec<u64> = (1..=100).rev().collect();
        assert_eq!(percentile(&v, 0.50), Some(50));
        assert_eq!(percentile(&v, 0.99), Some(99));
        assert_eq!(percentile(&v, 0.991), Some(100));
        assert_eq!(percentile(&v, 1.0), Some(100));
        assert_eq!(percentile(&v, 0.0), Some(1));
        assert_eq!(percentile(&v, 0.001), Some(1));
        assert_eq!(percentile(&v, 0.011), Some(2));
        assert_eq!(percentile::<u64>(&[], 0.5), None);
    }

    #[test]
    fn an_even_count_takes_the_lower_middle_and_one_value_is_every_percentile() {
        assert_eq!(percentile(&[4.0, 1.0, 3.0, 2.0], 0.5), Some(2.0));
        for q in [0.0, 0.3, 0.5, 0.95, 1.0] {
            assert_eq!(percentile(&[7_i64], q), Some(7));
        }
    }

    #[test]
    fn fractions_outside_0_to_1_clamp_and_nan_ranks_last() {
        let v = [3.0_f32, f32::NAN, 1.0, 2.0];
        assert_eq!(percentile(&v, -1.0), Some(1.0));
        assert_eq!(percentile(&v, f64::NAN), Some(1.0));
        assert_eq!(percentile(&v, 0.75), Some(3.0));
        assert!(percentile(&v, 2.0).is_some_and(f32::is_nan));
    }
}
