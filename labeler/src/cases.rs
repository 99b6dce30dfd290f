//! The confounding cases, drawn from pools of self and environment samples
//! by either of two mechanics ([`Cases`]).
//!
//! Both build, from a pool of self samples S and environment samples E, with
//! m = min(|S|, |E|) and q = m / 4 (integer division): case 1, q self images
//! with their own proprioception (self); case 2, q environment images with
//! theirs (environment); case 3, q self images with environment
//! proprioception (environment); case 4, q environment images with self
//! proprioception (environment). They differ in which samples each case
//! draws:
//!
//! * [`reference_pool`] and [`reference_cases`], the authors' reference
//!   code's: S and E in pool order, ONE permutation `perm` of the positions
//!   0..m shared by both classes (the same for every pool of equal m), case
//!   1 `S[perm[k]]` and case 2 `E[perm[k]]` for k in 0..q, case 3 image
//!   `S[perm[k]]` with proprioception `E[perm[k]]` for k in 2q..3q, case 4
//!   image `E[perm[k]]` with proprioception `S[perm[k]]` for k in 3q..4q;
//!   q..2q is left unused (case 5 takes it when asked);
//! * [`shuffled_cases`]: one seeded shuffle of S and one of E, and
//!   consecutive slices of them — case 1 and 2 at 0..q, case 3 at q..2q,
//!   case 4 at 2q..3q, case 5 at 3q..4q.
//!
//! Each item records its pool, its position k and its partner: the sample
//! of the other class at that position (case 1 `E[perm[k]]`, case 2
//! `S[perm[k]]`, case 3 its proprioception's `E[perm[k]]`, case 4 its
//! proprioception's `S[perm[k]]`, case 5 its proprioception's sample).

use serde::{Deserialize, Serialize};

use selfsense_body::rng::Rng;

use crate::dataset::{Item, Pool};
use crate::label::Tag;

/// The generator stream of the reference mechanics' permutation (after the
/// reference code's `np.random.seed(2481)`): with the dataset's seed, it
/// alone decides the permutation, so every pool of equal m gets the same.
pub const PERMUTATION_STREAM: u64 = 0x2481;

/// How the confounding cases are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Cases {
    /// The authors' reference code's mechanics: for each group, the unseen
    /// scene's samples in capture order form the test pool; the other
    /// scenes' samples in capture order, shuffled once and split into
    /// training and validation, form two more; inside each pool one
    /// permutation of positions is shared by both classes
    /// ([`reference_cases`]). Training pairs cross scenes; test pairs are
    /// of the unseen scene.
    #[default]
    Reference,
    /// Cases drawn inside each scene (or over all scenes with cross-scene
    /// pairs) by one shuffle of each class ([`shuffled_cases`]); the items
    /// are then split into the groups by the scene of their image.
    Shuffled,
}

impl Cases {
    /// The mechanics of manifests written before they were recorded.
    #[must_use]
    pub fn before_recorded() -> Self {
        Self::Shuffled
    }

    /// The mechanics in words, for reports ("cases built as …").
    #[must_use]
    pub fn description(self) -> &'static str {
        match self {
            Self::Reference => "the authors' reference code builds them (`--cases reference`)",
            Self::Shuffled => "one shuffle of each class per scene (`--cases shuffled`)",
        }
    }
}

/// A pool of the reference mechanics named `name`: its self and
/// environment samples in pool order, m, q and the permutation of positions
/// that the dataset's `seed` alone decides ([`reference_permutation`]).
#[must_use]
pub fn reference_pool(
    name: String,
    self_samples: Vec<usize>,
    environment_samples: Vec<usize>,
    seed: u64,
) -> Pool {
    let m = self_samples.len().min(environment_samples.len());
    Pool {
        name,
        self_samples,
        environment_samples,
        permutation: reference_permutation(m, seed),
        m,
        q: m / 4,
    }
}

/// The reference mechanics' permutation of the positions `0..m`: a seeded
/// shuffle from a generator made afresh from `seed` and
/// [`PERMUTATION_STREAM`], as the reference code re-seeds numpy before each
/// pool; so every pool of `m` samples of one dataset gets the same.
#[must_use]
pub fn reference_permutation(m: usize, seed: u64) -> Vec<usize> {
    let mut permutation: Vec<usize> = (0..m).collect();
    shuffle(&mut permutation, &mut Rng::new(seed, PERMUTATION_STREAM));
    permutation
}

/// The cases of `pool` (the `index`-th of the dataset's pools) by the
/// reference code's mechanics, in case order: with `perm` its permutation
/// and S, E its self and environment samples, case 1 `S[perm[k]]` and case
/// 2 `E[perm[k]]` for k in 0..q; case 3 the image of `S[perm[k]]` with the
/// proprioception of `E[perm[k]]`, and case 4 the image of `E[perm[k]]`
/// with the proprioception of `S[perm[k]]`, for k in 2q..3q and 3q..4q.
/// The slice q..2q is the reference's unused one; with `case5` it gives
/// case 5: each self sample `S[perm[k]]` of it with the proprioception of
/// the next self sample of that slice whose pose differs (`poses_differ`).
///
/// # Panics
/// The pool's permutation is shorter than 4q or names a position past its
/// samples (a pool made by [`reference_pool`] never does).
#[must_use]
pub fn reference_cases(
    pool: &Pool,
    index: usize,
    case5: bool,
    poses_differ: impl Fn(usize, usize) -> bool,
) -> Vec<Item> {
    let (s, e, perm, q) = (
        &pool.self_samples,
        &pool.environment_samples,
        &pool.permutation,
        pool.q,
    );
    let item = |image, proprio, tag, case, position, partner| Item {
        image,
        proprio,
        tag,
        case,
        pool: Some(index),
        position: Some(position),
        partner: Some(partner),
    };
    let mut items = Vec::with_capacity(5 * q);
    for k in 0..q {
        let sample = s[perm[k]];
        items.push(item(sample, sample, Tag::SelfInView, 1, k, e[perm[k]]));
    }
    for k in 0..q {
        let sample = e[perm[k]];
        items.push(item(sample, sample, Tag::Environment, 2, k, s[perm[k]]));
    }
    for k in 2 * q..3 * q {
        let partner = e[perm[k]];
        items.push(item(s[perm[k]], partner, Tag::Environment, 3, k, partner));
    }
    for k in 3 * q..4 * q {
        let partner = s[perm[k]];
        items.push(item(e[perm[k]], partner, Tag::Environment, 4, k, partner));
    }
    if case5 {
        let slice: Vec<usize> = (q..2 * q).map(|k| s[perm[k]]).collect();
        for (j, p) in case5_partners(&slice, poses_differ) {
            items.push(item(slice[j], p, Tag::Environment, 5, q + j, p));
        }
    }
    items
}

/// The cases of one pool of `self_pool` and `env_pool` (the `index`-th of
/// the dataset's pools, called `name`), as `--cases shuffled` draws them:
/// one seeded shuffle of each class with `rng`, then consecutive slices —
/// case 1 the first q self, case 2 the first q environment, case 3 the next
/// q self images with the next q environment samples' proprioception, case
/// 4 the next q environment images with the next q self samples'
/// proprioception; case 5 (with `case5`) the last quarter's self images,
/// each with the proprioception of another sample of that quarter whose
/// pose differs (`poses_differ`).
///
/// The pool it returns records the shuffled lists as its self and
/// environment samples and the identity as its permutation, so that every
/// item's image and proprioception are those lists' entries at the item's
/// position, as in the reference mechanics.
#[must_use]
pub fn shuffled_cases(
    name: String,
    index: usize,
    self_pool: &[usize],
    env_pool: &[usize],
    rng: &mut Rng,
    case5: bool,
    poses_differ: impl Fn(usize, usize) -> bool,
) -> (Pool, Vec<Item>) {
    let m = self_pool.len().min(env_pool.len());
    let q = m / 4;
    let mut s = self_pool.to_vec();
    let mut e = env_pool.to_vec();
    shuffle(&mut s, rng);
    shuffle(&mut e, rng);
    let item = |image, proprio, tag, case, position, partner| Item {
        image,
        proprio,
        tag,
        case,
        pool: Some(index),
        position: Some(position),
        partner: Some(partner),
    };
    let mut items = Vec::with_capacity(5 * q);
    for k in 0..q {
        items.push(item(s[k], s[k], Tag::SelfInView, 1, k, e[k]));
    }
    for k in 0..q {
        items.push(item(e[k], e[k], Tag::Environment, 2, k, s[k]));
    }
    for k in q..2 * q {
        items.push(item(s[k], e[k], Tag::Environment, 3, k, e[k]));
    }
    for k in 2 * q..3 * q {
        items.push(item(e[k], s[k], Tag::Environment, 4, k, s[k]));
    }
    if case5 {
        let last = &s[3 * q..4 * q];
        for (j, p) in case5_partners(last, poses_differ) {
            items.push(item(last[j], p, Tag::Environment, 5, 3 * q + j, p));
        }
    }
    let pool = Pool {
        name,
        self_samples: s,
        environment_samples: e,
        permutation: (0..m).collect(),
        m,
        q,
    };
    (pool, items)
}

/// Case 5's pairs inside `slice` (self samples): for each entry j, the
/// first of the entries after it (cyclically) whose pose differs from its
/// own; entries with none are left out, and so is a slice of fewer than two.
fn case5_partners(
    slice: &[usize],
    poses_differ: impl Fn(usize, usize) -> bool,
) -> Vec<(usize, usize)> {
    let n = slice.len();
    if n < 2 {
        return Vec::new();
    }
    (0..n)
        .filter_map(|j| {
            (1..n)
                .map(|d| slice[(j + d) % n])
                .find(|&p| poses_differ(slice[j], p))
                .map(|p| (j, p))
        })
        .collect()
}

/// Fisher–Yates with the project's seeded generator.
pub fn shuffle<T>(v: &mut [T], rng: &mut Rng) {
    for i in (1..v.len()).rev() {
        let j = rng.below(i + 1);
        v.swap(i, j);
    }
}

#[cfg(test)]
mod tests {
    use std::collections::HashSet;

    use super::*;

    /// A reference pool of self samples 0.. and environment samples 1000..
    fn pool(selfs: usize, envs: usize, seed: u64) -> Pool {
        reference_pool(
            "p".to_owned(),
            (0..selfs).collect(),
            (1000..1000 + envs).collect(),
            seed,
        )
    }

    #[test]
    fn reference_cases_take_their_slices_of_one_shared_permutation() {
        let p = pool(41, 30, 7);
        assert_eq!((p.m, p.q), (30, 7));
        let mut sorted = p.permutation.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..30).collect::<Vec<_>>(), "a permutation of 0..m");
        assert_ne!(p.permutation, sorted, "and not the identity");
        let items = reference_cases(&p, 3, false, |_, _| true);
        let (s, e, perm, q) = (&p.self_samples, &p.environment_samples, &p.permutation, p.q);
        let mut positions: [Vec<usize>; 5] = Default::default();
        for it in &items {
            let k = it.position.unwrap();
            assert_eq!(it.pool, Some(3));
            positions[usize::from(it.case)].push(k);
            let (image, proprio, partner, tag) = match it.case {
                1 => (s[perm[k]], s[perm[k]], e[perm[k]], Tag::SelfInView),
                2 => (e[perm[k]], e[perm[k]], s[perm[k]], Tag::Environment),
                3 => (s[perm[k]], e[perm[k]], e[perm[k]], Tag::Environment),
                4 => (e[perm[k]], s[perm[k]], s[perm[k]], Tag::Environment),
                c => panic!("case {c} without case 5"),
            };
            assert_eq!(
                (it.image, it.proprio, it.partner, it.tag),
                (image, proprio, Some(partner), tag),
                "{it:?}"
            );
        }
        assert_eq!(positions[1], (0..q).collect::<Vec<_>>());
        assert_eq!(positions[2], (0..q).collect::<Vec<_>>());
        assert_eq!(positions[3], (2 * q..3 * q).collect::<Vec<_>>());
        assert_eq!(positions[4], (3 * q..4 * q).collect::<Vec<_>>());
        // Self samples of cases 1, 3 and 4 are all different, and so are the
        // environment samples; slice q..2q is untouched.
        let selfs: Vec<usize> = items
            .iter()
            .flat_map(|it| [it.image, it.proprio])
            .filter(|&x| x < 1000)
            .collect();
        let unique: HashSet<usize> = selfs.iter().copied().collect();
        assert_eq!(unique.len(), 3 * q, "{selfs:?}");
        let unused: HashSet<usize> = (q..2 * q).map(|k| s[perm[k]]).collect();
        assert!(unique.is_disjoint(&unused));
        // Only the first m entries of the larger class are ever drawn.
        assert!(unique.iter().all(|&x| x < 30));
    }

    #[test]
    fn pools_of_equal_m_share_their_permutation_and_the_seed_decides_it() {
        let a = pool(40, 30, 1);
        let b = pool(30, 55, 1);
        assert_eq!(a.permutation, b.permutation);
        assert_ne!(pool(40, 30, 2).permutation, a.permutation);
        assert_eq!(pool(31, 31, 1).permutation.len(), 31);
        // The same pool, the same items.
        assert_eq!(
            reference_cases(&a, 0, true, |x, y| x % 3 != y % 3),
            reference_cases(&a, 0, true, |x, y| x % 3 != y % 3)
        );
    }

    #[test]
    fn reference_case5_takes_the_unused_slice_with_another_pose() {
        let p = pool(40, 40, 5);
        let q = p.q;
        let items = reference_cases(&p, 0, true, |a, b| a / 2 != b / 2);
        let slice: HashSet<usize> = (q..2 * q)
            .map(|k| p.self_samples[p.permutation[k]])
            .collect();
        let fives: Vec<&Item> = items.iter().filter(|it| it.case == 5).collect();
        assert!(fives.len() >= q - 1, "{} of {q}", fives.len());
        for it in fives {
            let k = it.position.unwrap();
            assert!((q..2 * q).contains(&k));
            assert_eq!(it.image, p.self_samples[p.permutation[k]]);
            assert!(slice.contains(&it.proprio) && it.image / 2 != it.proprio / 2);
            assert_eq!((it.partner, it.tag), (Some(it.proprio), Tag::Environment));
        }
    }

    #[test]
    fn small_pools_give_no_cases() {
        for (selfs, envs) in [(0, 10), (3, 3), (10, 0)] {
            let p = pool(selfs, envs, 0);
            assert_eq!(p.q, 0);
            assert!(reference_cases(&p, 0, true, |_, _| true).is_empty());
        }
    }

    #[test]
    fn shuffled_cases_follow_their_rules() {
        let selfs: Vec<usize> = (0..40).collect();
        let envs: Vec<usize> = (100..130).collect();
        let mut rng = Rng::new(3, 0);
        let (pool, items) = shuffled_cases(
            "scene".to_owned(),
            2,
            &selfs,
            &envs,
            &mut rng,
            true,
            |a, b| a / 2 != b / 2,
        );
        let q = 30 / 4;
        assert_eq!((pool.m, pool.q), (30, q));
        let count = |c: u8| items.iter().filter(|i| i.case == c).count();
        assert_eq!((count(1), count(2), count(3), count(4)), (q, q, q, q));
        assert!(count(5) > 0);
        for it in &items {
            let (img_self, pro_self) = (it.image < 100, it.proprio < 100);
            match it.case {
                1 => assert!(img_self && pro_self && it.tag == Tag::SelfInView),
                2 => assert!(!img_self && !pro_self && it.tag == Tag::Environment),
                3 => assert!(img_self && !pro_self && it.tag == Tag::Environment),
                4 => assert!(!img_self && pro_self && it.tag == Tag::Environment),
                5 => assert!(
                    img_self
                        && pro_self
                        && it.image / 2 != it.proprio / 2
                        && it.tag == Tag::Environment
                ),
                _ => unreachable!(),
            }
            // The recorded pool says where each item came from.
            let k = it.position.unwrap();
            let (s, e) = (&pool.self_samples, &pool.environment_samples);
            let (image, partner) = match it.case {
                1 | 3 => (s[k], e[k]),
                2 | 4 => (e[k], s[k]),
                _ => (s[k], it.proprio),
            };
            assert_eq!(
                (it.image, it.partner, it.pool),
                (image, Some(partner), Some(2))
            );
        }
        // No sample is used twice within a case.
        for c in 1..=5 {
            let mut seen = HashSet::new();
            for it in items.iter().filter(|i| i.case == c) {
                assert!(seen.insert(it.image), "case {c} reuses image {}", it.image);
            }
        }
        // One seed, one draw.
        let again = shuffled_cases(
            "scene".to_owned(),
            2,
            &selfs,
            &envs,
            &mut Rng::new(3, 0),
            true,
            |a, b| a / 2 != b / 2,
        );
        assert_eq!(items, again.1);
    }
}
