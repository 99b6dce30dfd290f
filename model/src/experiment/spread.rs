//! A figure over seeds: each trained row of an experiment is trained once
//! per seed, and each of its figures is summarised as the mean, the sample
//! standard deviation (n − 1 in the denominator) and the minimum over
//! those seeds.

use std::collections::BTreeMap;

use serde::Serialize;

use super::GroupScores;

/// One figure over seeds: its mean, sample standard deviation and minimum.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Spread {
    /// How many seeds gave a value.
    pub n: usize,
    /// Their mean.
    pub mean: f64,
    /// Their sample standard deviation (n − 1 in the denominator); `None`
    /// for one value, which has no spread.
    pub std: Option<f64>,
    /// The lowest.
    pub min: f64,
    /// The highest.
    pub max: f64,
}

impl Spread {
    /// The spread of `values`; `None` when there are none or one is not
    /// finite.
    #[must_use]
    pub fn of(values: &[f64]) -> Option<Self> {
        if values.is_empty() || values.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let n = values.len();
        let mean = values.iter().sum::<f64>() / n as f64;
        let std = (n > 1).then(|| {
            let squares: f64 = values.iter().map(|v| (v - mean) * (v - mean)).sum();
            (squares / (n - 1) as f64).sqrt()
        });
        let min = values.iter().copied().fold(f64::INFINITY, f64::min);
        let max = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        Some(Self {
            n,
            mean,
            std,
            min,
            max,
        })
    }

    /// "81.5 ± 3.3 %" (a fraction in percent), or "81.5 %" for one value.
    #[must_use]
    pub fn percent(&self) -> String {
        match self.std {
            Some(std) => format!("{:.1} ± {:.1} %", 100.0 * self.mean, 100.0 * std),
            None => format!("{:.1} %", 100.0 * self.mean),
        }
    }

    /// "81.5 ± 3.3 % (min 78.2 %)", or "81.5 %" for one value.
    #[must_use]
    pub fn percent_with_min(&self) -> String {
        if self.std.is_some() {
            format!("{} (min {:.1} %)", self.percent(), 100.0 * self.min)
        } else {
            self.percent()
        }
    }
}

/// One seed's runs of a trained row, group by group.
#[derive(Debug, Clone, Serialize)]
pub struct SeedScores {
    /// The seed every group of this run was trained with.
    pub seed: u64,
    /// Per group.
    pub groups: Vec<GroupScores>,
}

/// The mean over `groups` of `f`; `None` when a group has no value (or
/// there are no groups).
pub(super) fn mean_over_groups(
    groups: &[GroupScores],
    f: impl Fn(&GroupScores) -> Option<f64>,
) -> Option<f64> {
    let values: Vec<f64> = groups.iter().filter_map(f).collect();
    (!values.is_empty() && values.len() == groups.len())
        .then(|| values.iter().sum::<f64>() / values.len() as f64)
}

/// One group's figures over seeds.
#[derive(Debug, Clone, Serialize)]
pub struct GroupSpread {
    /// Group number.
    pub group: u8,
    /// Its unseen scene.
    pub scene: String,
    /// Accuracy on the test items (the case mix).
    pub accuracy: Spread,
    /// Balanced accuracy on the test items.
    pub balanced: Spread,
    /// Accuracy on the unseen scene's samples as recorded.
    pub recorded: Option<Spread>,
    /// Accuracy per case.
    pub cases: BTreeMap<String, Spread>,
}

/// A trained row's figures over its seeds (`results.json`'s `spread`).
#[derive(Debug, Clone, Serialize)]
pub struct RowSpread {
    /// The seeds, in the order they ran.
    pub seeds: Vec<u64>,
    /// The mean over groups of the accuracy on the case mix.
    pub accuracy: Spread,
    /// The mean over groups of the balanced accuracy.
    pub balanced: Spread,
    /// The mean over groups of the accuracy as recorded.
    pub recorded: Option<Spread>,
    /// The mean over groups of the accuracy with the batch norm adapted
    /// (`--adapt-bn`).
    pub adapted: Option<Spread>,
    /// Per case, the mean over the groups that have the case.
    pub cases: BTreeMap<String, Spread>,
    /// Per group.
    pub groups: Vec<GroupSpread>,
}

impl RowSpread {
    /// The spread of `seeds`' figures; `None` without seeds or groups.
    #[must_use]
    pub fn of(seeds: &[SeedScores]) -> Option<Self> {
        let over = |f: &dyn Fn(&SeedScores) -> Option<f64>| {
            let values: Option<Vec<f64>> = seeds.iter().map(f).collect();
            values.and_then(|v| Spread::of(&v))
        };
        let overall =
            |f: fn(&GroupScores) -> Option<f64>| over(&|s| mean_over_groups(&s.groups, f));
        let first = seeds.first()?;
        let case_names = |groups: &mut dyn Iterator<Item = &GroupScores>| {
            let mut names: Vec<String> = groups.flat_map(|g| g.cases.keys().cloned()).collect();
            names.sort();
            names.dedup();
            names
        };
        let all_cases = case_names(&mut seeds.iter().flat_map(|s| &s.groups));
        let cases = all_cases
            .iter()
            .filter_map(|case| {
                let spread = over(&|s| {
                    let values: Vec<f64> = s
                        .groups
                        .iter()
                        .filter_map(|g| g.cases.get(case).map(crate::eval::Confusion::accuracy))
                        .collect();
                    (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
                })?;
                Some((case.clone(), spread))
            })
            .collect();
        let mut groups = Vec::new();
        for g in &first.groups {
            let of_group = |s: &SeedScores| s.groups.iter().find(|x| x.group == g.group).cloned();
            let per = |f: &dyn Fn(&GroupScores) -> Option<f64>| {
                over(&|s: &SeedScores| of_group(s).as_ref().and_then(f))
            };
            let Some(accuracy) = per(&|x| Some(x.test.accuracy())) else {
                continue;
            };
            let Some(balanced) = per(&|x| Some(x.test.balanced_accuracy())) else {
                continue;
            };
            let group_cases = case_names(
                &mut seeds
                    .iter()
                    .filter_map(|s| s.groups.iter().find(|x| x.group == g.group)),
            );
            groups.push(GroupSpread {
                group: g.group,
                scene: g.scene.clone(),
                accuracy,
                balanced,
                recorded: per(&|x| x.unpaired.map(|u| u.accuracy())),
                cases: group_cases
                    .iter()
                    .filter_map(|case| {
                        per(&|x| x.cases.get(case).map(crate::eval::Confusion::accuracy))
                            .map(|s| (case.clone(), s))
                    })
                    .collect(),
            });
        }
        Some(Self {
            seeds: seeds.iter().map(|s| s.seed).collect(),
            accuracy: overall(|g| Some(g.test.accuracy()))?,
            balanced: overall(|g| Some(g.test.balanced_accuracy()))?,
            recorded: overall(|g| g.unpaired.map(|u| u.accuracy())),
            adapted: overall(|g| g.adapted.map(|a| a.accuracy())),
            cases,
            groups,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::Confusion;

    #[test]
    fn the_spread_is_the_mean_the_sample_deviation_and_the_minimum() {
        let s = Spread::of(&[0.80, 0.90, 0.70]).unwrap();
        assert_eq!(s.n, 3);
        assert!((s.mean - 0.80).abs() < 1e-12, "{s:?}");
        // Squares 0, 0.01, 0.01 over n − 1 = 2: 0.01, its root 0.1.
        assert!((s.std.unwrap() - 0.1).abs() < 1e-12, "{s:?}");
        assert!((s.min - 0.70).abs() < 1e-12 && (s.max - 0.90).abs() < 1e-12);
        assert_eq!(s.percent(), "80.0 ± 10.0 %");
        assert_eq!(s.percent_with_min(), "80.0 ± 10.0 % (min 70.0 %)");
        let two = Spread::of(&[0.5, 1.0]).unwrap();
        // n − 1, not n: 0.5/√2, not 0.25.
        assert!(
            (two.std.unwrap() - 0.5 / 2f64.sqrt()).abs() < 1e-12,
            "{two:?}"
        );
    }

    #[test]
    fn one_value_has_no_spread_and_none_or_a_non_finite_one_gives_nothing() {
        let one = Spread::of(&[0.815]).unwrap();
        assert_eq!(one.std, None);
        assert_eq!(one.percent(), "81.5 %");
        assert_eq!(one.percent_with_min(), "81.5 %");
        assert_eq!(Spread::of(&[]), None);
        assert_eq!(Spread::of(&[0.5, f64::NAN]), None);
    }

    /// A group whose test items are `right` of 4 right and whose case 1 is
    /// `case1` of 2 right.
    fn group(number: u8, right: u64, case1: u64) -> GroupScores {
        // Self items only: `right` of 4 called self.
        let test = Confusion {
            counts: [[right, 4 - right], [0, 0]],
        };
        let c1 = Confusion {
            counts: [[case1, 2 - case1], [0, 0]],
        };
        GroupScores {
            group: number,
            scene: format!("scene{number}"),
            test,
            cases: BTreeMap::from([("case1".to_owned(), c1)]),
            unpaired: None,
            train_secs: 0.0,
            validation_accuracy: None,
            adapted: None,
            adapted_cases: None,
            chosen: None,
        }
    }

    #[test]
    fn a_row_spread_summarises_each_seed_s_mean_over_groups_and_each_group_and_case() {
        let seeds = [
            SeedScores {
                seed: 7,
                groups: vec![group(1, 4, 2), group(2, 2, 0)],
            },
            SeedScores {
                seed: 8,
                groups: vec![group(1, 3, 1), group(2, 3, 2)],
            },
        ];
        assert!((seeds[0].groups[0].test.accuracy() - 1.0).abs() < 1e-12);
        assert!((seeds[1].groups[0].test.accuracy() - 0.75).abs() < 1e-12);
        let r = RowSpread::of(&seeds).unwrap();
        assert_eq!(r.seeds, [7, 8]);
        // Seed 7: (1 + 0.5) / 2 = 0.75; seed 8: (0.75 + 0.75) / 2 = 0.75.
        assert!((r.accuracy.mean - 0.75).abs() < 1e-12, "{r:?}");
        assert!(r.accuracy.std.unwrap().abs() < 1e-12, "{r:?}");
        assert_eq!(r.recorded, None, "no group has samples as recorded");
        assert_eq!(r.adapted, None);
        // Group 1: 1 and 0.75.
        let g1 = &r.groups[0];
        assert_eq!((g1.group, g1.scene.as_str()), (1, "scene1"));
        assert!((g1.accuracy.mean - 0.875).abs() < 1e-12);
        assert!((g1.accuracy.min - 0.75).abs() < 1e-12);
        assert!((g1.accuracy.std.unwrap() - 0.25 / 2f64.sqrt()).abs() < 1e-12);
        // Case 1, group 1: 1 and 0.5; over the groups: seed 7 (1 + 0)/2,
        // seed 8 (0.5 + 1)/2.
        assert!((g1.cases["case1"].mean - 0.75).abs() < 1e-12);
        assert!((r.cases["case1"].mean - 0.625).abs() < 1e-12, "{r:?}");
        assert!((r.cases["case1"].min - 0.5).abs() < 1e-12, "{r:?}");
        assert!(RowSpread::of(&[]).is_none());
    }
}
