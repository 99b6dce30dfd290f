//! The dataset builder on labelled simulator sessions.

#![allow(clippy::unwrap_used, reason = "test helpers panic on purpose")]

use selfsense_labeler::dataset::{Manifest, PROPRIO_LEN};
use selfsense_tests::{SCENES, TestDir, labelled_scene_sessions, record_sim, selfsense};

#[test]
fn builds_groups_and_cases_deterministically() {
    let dir = TestDir::new();
    let sessions = labelled_scene_sessions(&dir, "160x90", "8");
    let build_with = |name: &str, extra: &[&str]| {
        let out = dir.join(name);
        let _ = selfsense()
            .arg("dataset")
            .args(&sessions)
            .args([
                "--size", "32", "--seed", "5", "--case5", "--cases", "shuffled",
            ])
            .args(extra)
            .arg("-o")
            .arg(&out)
            .run_ok();
        out
    };
    let build = |name: &str| build_with(name, &[]);
    let a = build("a");
    let b = build("b");
    for file in ["images.u8", "proprio.f32", "manifest.json"] {
        assert!(
            std::fs::read(a.join(file)).unwrap() == std::fs::read(b.join(file)).unwrap(),
            "{file} differs between two builds"
        );
    }
    let manifest: Manifest =
        serde_json::from_slice(&std::fs::read(a.join("manifest.json")).unwrap()).unwrap();
    let n = manifest.samples.len();
    // Eight 8 s sessions at 15 fps; the last frame of a session may fall past its duration.
    assert!((8 * 118..=8 * 120).contains(&n), "{n} samples");
    assert_eq!(
        std::fs::metadata(a.join("images.u8")).unwrap().len() as usize,
        n * 32 * 32 * 3
    );
    assert_eq!(
        std::fs::metadata(a.join("proprio.f32")).unwrap().len() as usize,
        n * PROPRIO_LEN * 4
    );
    assert_eq!(manifest.groups.len(), 4);
    for (g, scene) in manifest.groups.iter().zip(SCENES) {
        assert_eq!(g.test_scene, scene);
        let test_scenes: std::collections::HashSet<&str> = g
            .test
            .iter()
            .map(|&i| {
                manifest.sessions[manifest.samples[manifest.items[i].image].session]
                    .scene
                    .as_str()
            })
            .collect();
        assert_eq!(
            test_scenes.len(),
            1,
            "the test set is the unseen scene only"
        );
        let total = g.train.len() + g.validation.len();
        assert!(
            (g.validation.len() as f64 / total as f64 - 0.2).abs() < 0.01,
            "80/20 split"
        );
        assert!(
            g.train
                .iter()
                .chain(&g.validation)
                .all(|i| !g.test.contains(i))
        );
    }
    // Provenance: each item's parts come from real samples with the right labels.
    for item in &manifest.items {
        let image = &manifest.samples[item.image];
        let proprio = &manifest.samples[item.proprio];
        match item.case {
            1 => assert!(
                image.tag == selfsense_labeler::Tag::SelfInView && item.image == item.proprio
            ),
            3 => assert!(
                image.tag == selfsense_labeler::Tag::SelfInView
                    && proprio.tag == selfsense_labeler::Tag::Environment
            ),
            4 => assert!(
                image.tag == selfsense_labeler::Tag::Environment
                    && proprio.tag == selfsense_labeler::Tag::SelfInView
            ),
            _ => {}
        }
    }
    assert!(
        manifest
            .statistics
            .values()
            .all(|cases| cases.contains_key("case1") && cases.contains_key("case4"))
    );

    // --min-confidence keeps exactly the samples whose label is at least that certain.
    let c = build_with("c", &["--min-confidence", "0.95"]);
    let curated: Manifest =
        serde_json::from_slice(&std::fs::read(c.join("manifest.json")).unwrap()).unwrap();
    let kept: std::collections::HashSet<(std::path::PathBuf, u64)> = curated
        .samples
        .iter()
        .map(|s| {
            (
                curated.sessions[s.session].path.clone(),
                s.image_stamp_nanos,
            )
        })
        .collect();
    let mut left_out = 0;
    for s in &manifest.samples {
        let path = &manifest.sessions[s.session].path;
        let session = manifest.session_path(&a, &manifest.sessions[s.session]);
        let labels = selfsense_labeler::store::LabelStore::open_for(&session)
            .unwrap()
            .current();
        let certain = labels[&s.image_stamp_nanos].confidence >= 0.95;
        assert_eq!(
            kept.contains(&(path.clone(), s.image_stamp_nanos)),
            certain,
            "kept if and only if confidence >= 0.95"
        );
        left_out += usize::from(!certain);
    }
    assert!(
        left_out > 0,
        "these sessions have arms entering and leaving view"
    );
    let refused = selfsense()
        .arg("dataset")
        .args(&sessions)
        .args(["--min-confidence", "0.3", "-o"])
        .arg(dir.join("d"))
        .run_expecting(1);
    assert!(
        refused.stderr.contains("--min-confidence"),
        "{}",
        refused.stderr
    );
}

#[test]
fn masks_outline_the_arms_the_labels_counted() {
    let dir = TestDir::new();
    let sessions = labelled_scene_sessions(&dir, "160x90", "8");
    let build = |name: &str, extra: &[&str]| {
        let out = dir.join(name);
        let _ = selfsense()
            .arg("dataset")
            .args(&sessions)
            .args(["--size", "32"])
            .args(extra)
            .arg("-o")
            .arg(&out)
            .run_ok();
        out
    };
    let plain = build("plain", &[]);
    let masked = build("masked", &["--masks"]);
    let read = |dir: &std::path::Path| -> Manifest {
        serde_json::from_slice(&std::fs::read(dir.join("manifest.json")).unwrap()).unwrap()
    };
    let (a, b) = (read(&plain), read(&masked));
    assert!(!a.masks && b.masks);
    assert!(!plain.join("masks.u8").exists());
    assert_eq!(a.items, b.items, "masks change nothing else");
    assert_eq!(
        std::fs::read(plain.join("images.u8")).unwrap(),
        std::fs::read(masked.join("images.u8")).unwrap()
    );
    let masks = std::fs::read(masked.join("masks.u8")).unwrap();
    assert_eq!(masks.len(), b.samples.len() * 32 * 32);
    // Each mask covers about as much of the image as the label's coverage,
    // rendered at another resolution by the labeller.
    let (mut compared, mut empty_without_arms, mut without_arms) = (0, 0, 0);
    for (s, mask) in b.samples.iter().zip(masks.chunks_exact(32 * 32)) {
        let path = b.session_path(&masked, &b.sessions[s.session]);
        let labels = selfsense_labeler::store::LabelStore::open_for(&path)
            .unwrap()
            .current();
        let coverage = labels[&s.image_stamp_nanos].coverage.unwrap();
        let covered = mask.iter().map(|&m| f64::from(m)).sum::<f64>() / (255.0 * 1024.0);
        if coverage == 0.0 {
            without_arms += 1;
            empty_without_arms += usize::from(mask.iter().all(|&m| m == 0));
        } else if coverage > 0.05 {
            compared += 1;
            assert!(
                (covered - coverage).abs() <= 0.25 * coverage,
                "mask covers {covered:.3}, the label counted {coverage:.3}"
            );
        }
    }
    assert!(compared > 50, "{compared} samples with arms well in view");
    assert!(
        empty_without_arms * 100 >= without_arms * 99,
        "{empty_without_arms} of {without_arms} samples without arms have empty masks"
    );
    // A rebuild without masks does not leave an earlier build's behind.
    let _ = selfsense()
        .arg("dataset")
        .args(&sessions)
        .args(["--size", "32", "-o"])
        .arg(&masked)
        .run_ok();
    assert!(!read(&masked).masks && !masked.join("masks.u8").exists());
}

#[test]
fn an_unlabelled_session_is_a_clear_error() {
    let dir = TestDir::new();
    let path = dir.join("raw.mcap");
    let _ = record_sim(
        &path,
        &["--resolution", "160x90", "--mono", "--duration", "2"],
    );
    let err = selfsense()
        .arg("dataset")
        .arg(&path)
        .args(["--split", "random", "-o"])
        .arg(dir.join("d"))
        .run_expecting(1)
        .stderr;
    assert!(
        err.contains("has no label") && err.contains("selfsense label"),
        "{err}"
    );
}

#[test]
fn joint_names_that_differ_between_sessions_are_a_clear_error() {
    use selfsense_recorder::topics::BAXTER_JOINT_NAMES;
    use selfsense_tests::fixtures::write_one_sample_session;
    let dir = TestDir::new();
    let a = dir.join("a.mcap");
    let b = dir.join("b.mcap");
    write_one_sample_session(&a, "in_lab", &BAXTER_JOINT_NAMES, true);
    let mut extra = BAXTER_JOINT_NAMES.to_vec();
    extra.push("head_tilt");
    write_one_sample_session(&b, "front_glass", &extra, true);
    let csv = dir.join("labels.csv");
    std::fs::write(
        &csv,
        "stamp_nanos,tag,confidence,provenance,image_self,proprio_self,coverage\n2000,self,1,manual,true,true,0.5\n",
    )
    .unwrap();
    for session in [&a, &b] {
        let _ = selfsense()
            .arg("label")
            .arg(session)
            .arg("--import")
            .arg(&csv)
            .run_ok();
    }
    // Each alone builds; together they are refused, naming both files.
    let _ = selfsense()
        .arg("dataset")
        .arg(&a)
        .args(["--split", "random", "-o"])
        .arg(dir.join("ok"))
        .run_ok();
    let err = selfsense()
        .arg("dataset")
        .args([&a, &b])
        .args(["--split", "random", "-o"])
        .arg(dir.join("d"))
        .run_expecting(1)
        .stderr;
    assert!(
        err.contains("joint names differ")
            && err.contains("only here: [\"head_tilt\"]")
            && err.contains("a.mcap")
            && err.contains("b.mcap"),
        "{err}"
    );
}

/// `manifest.json` of the dataset in `dir`.
fn read_manifest(dir: &std::path::Path) -> Manifest {
    serde_json::from_slice(&std::fs::read(dir.join("manifest.json")).unwrap()).unwrap()
}

/// Builds a 16-pixel dataset of `sessions` with `extra` into `out`.
fn build_dataset(sessions: &[std::path::PathBuf], out: &std::path::Path, extra: &[&str]) {
    let _ = selfsense()
        .arg("dataset")
        .args(sessions)
        .args(["--size", "16"])
        .args(extra)
        .arg("-o")
        .arg(out)
        .run_ok();
}

/// The scene of sample `s`.
fn scene(m: &Manifest, s: usize) -> &str {
    &m.sessions[m.samples[s].session].scene
}

/// Checks the reference mechanics from the manifest alone: every pool's
/// m, q and permutation, every item's samples at its position, the slices,
/// and the groups' pools.
fn check_reference_rule(m: &Manifest, case5: bool) {
    use selfsense_labeler::Tag;
    use std::collections::{BTreeMap, BTreeSet, HashSet};
    assert_eq!(m.cases, selfsense_labeler::dataset::Cases::Reference);
    let mut perm_of_m: BTreeMap<usize, &Vec<usize>> = BTreeMap::new();
    for (pi, pool) in m.pools.iter().enumerate() {
        let (s, e, perm, q) = (
            &pool.self_samples,
            &pool.environment_samples,
            &pool.permutation,
            pool.q,
        );
        assert!(s.iter().all(|&x| m.samples[x].tag == Tag::SelfInView));
        assert!(e.iter().all(|&x| m.samples[x].tag == Tag::Environment));
        assert_eq!(pool.m, s.len().min(e.len()), "{}", pool.name);
        assert_eq!(q, pool.m / 4, "{}", pool.name);
        let mut sorted = perm.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..pool.m).collect::<Vec<_>>(), "{}", pool.name);
        // One permutation per m: the seed alone decides it.
        assert_eq!(
            **perm_of_m.entry(pool.m).or_insert(perm),
            *perm,
            "{}: pools of equal m share their permutation",
            pool.name
        );
        let items: Vec<_> = m.items.iter().filter(|it| it.pool == Some(pi)).collect();
        let mut at: BTreeMap<u8, Vec<usize>> = BTreeMap::new();
        for it in &items {
            let k = it.position.unwrap();
            at.entry(it.case).or_default().push(k);
            let (image, proprio, partner, tag) = match it.case {
                1 => (s[perm[k]], s[perm[k]], e[perm[k]], Tag::SelfInView),
                2 => (e[perm[k]], e[perm[k]], s[perm[k]], Tag::Environment),
                3 => (s[perm[k]], e[perm[k]], e[perm[k]], Tag::Environment),
                4 => (e[perm[k]], s[perm[k]], s[perm[k]], Tag::Environment),
                5 => (s[perm[k]], it.proprio, it.proprio, Tag::Environment),
                c => panic!("case {c} in pool {}", pool.name),
            };
            assert_eq!(
                (it.image, it.proprio, it.partner, it.tag),
                (image, proprio, Some(partner), tag),
                "{} {it:?}",
                pool.name
            );
        }
        // Cases 1 and 2 at the same positions 0..q; 3 at 2q..3q; 4 at 3q..4q.
        let slice = |range: std::ops::Range<usize>| range.collect::<Vec<_>>();
        let positions = |case: u8| at.get(&case).cloned().unwrap_or_default();
        assert_eq!(positions(1), slice(0..q), "{}", pool.name);
        assert_eq!(positions(2), slice(0..q), "{}", pool.name);
        assert_eq!(positions(3), slice(2 * q..3 * q), "{}", pool.name);
        assert_eq!(positions(4), slice(3 * q..4 * q), "{}", pool.name);
        let fives = positions(5);
        assert!(fives.iter().all(|k| (q..2 * q).contains(k)));
        if case5 && q > 2 {
            assert!(!fives.is_empty(), "{}", pool.name);
        }
        // The slices draw disjoint samples of each class, q each.
        let selfs: Vec<HashSet<usize>> = [1u8, 3, 4]
            .iter()
            .map(|&c| {
                items
                    .iter()
                    .filter(|it| it.case == c)
                    .map(|it| if c == 4 { it.proprio } else { it.image })
                    .collect()
            })
            .collect();
        let envs: Vec<HashSet<usize>> = [2u8, 3, 4]
            .iter()
            .map(|&c| {
                items
                    .iter()
                    .filter(|it| it.case == c)
                    .map(|it| if c == 3 { it.proprio } else { it.image })
                    .collect()
            })
            .collect();
        for sets in [&selfs, &envs] {
            assert!(sets.iter().all(|set| set.len() == q), "{}", pool.name);
            let all: HashSet<usize> = sets.iter().flatten().copied().collect();
            assert_eq!(all.len(), 3 * q, "{}: the slices are disjoint", pool.name);
        }
    }
    // Each group's lists are its own three pools' items; the test pool is
    // the unseen scene in capture order; the training pools the others,
    // 80/20.
    let pool_index = |name: &str| m.pools.iter().position(|p| p.name == name).unwrap();
    let samples_of = |pi: usize| -> Vec<usize> {
        let p = &m.pools[pi];
        p.self_samples
            .iter()
            .chain(&p.environment_samples)
            .copied()
            .collect()
    };
    for g in &m.groups {
        let n = g.number;
        for (list, split) in [
            (&g.train, "train"),
            (&g.validation, "validation"),
            (&g.test, "test"),
        ] {
            let pi = pool_index(&format!("group{n}/{split}"));
            let expected: Vec<usize> = (0..m.items.len())
                .filter(|&i| m.items[i].pool == Some(pi))
                .collect();
            assert_eq!(*list, expected, "group {n} {split}");
        }
        let test = pool_index(&format!("group{n}/test"));
        let held_out: BTreeSet<usize> = samples_of(test).into_iter().collect();
        let unpaired: BTreeSet<usize> = g.unpaired.iter().map(|&i| m.items[i].image).collect();
        assert_eq!(unpaired, held_out, "group {n}: the test pool as recorded");
        let unseen: BTreeSet<usize> = if g.test_scene.is_empty() {
            // A random split: a fifth of all samples, shuffled.
            let n = m.samples.len();
            assert_eq!(held_out.len(), (n as f64 * 0.2).round() as usize);
            held_out.clone()
        } else {
            let stamp = |&s: &usize| (m.samples[s].image_stamp_nanos, m.samples[s].session);
            for list in [
                &m.pools[test].self_samples,
                &m.pools[test].environment_samples,
            ] {
                assert!(
                    list.windows(2).all(|w| stamp(&w[0]) < stamp(&w[1])),
                    "the test pool is in capture order"
                );
            }
            (0..m.samples.len())
                .filter(|&s| scene(m, s) == g.test_scene)
                .collect()
        };
        assert_eq!(held_out, unseen);
        let train = samples_of(pool_index(&format!("group{n}/train")));
        let validation = samples_of(pool_index(&format!("group{n}/validation")));
        let rest: BTreeSet<usize> = train.iter().chain(&validation).copied().collect();
        assert_eq!(rest.len(), train.len() + validation.len());
        assert!(rest.is_disjoint(&unseen) && rest.len() + unseen.len() == m.samples.len());
        assert_eq!(train.len(), (rest.len() as f64 * 0.8).round() as usize);
    }
}

#[test]
fn reference_cases_follow_the_authors_rule_as_the_manifest_records_it() {
    use selfsense_labeler::Tag;
    let dir = TestDir::new();
    let sessions = labelled_scene_sessions(&dir, "160x90", "8");
    let (a, b) = (dir.join("a"), dir.join("b"));
    for out in [&a, &b] {
        build_dataset(&sessions, out, &["--seed", "3", "--case5", "--masks"]);
    }
    // The same inputs and seed: the same bytes, file by file.
    let mut files: Vec<_> = std::fs::read_dir(&a)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    files.sort();
    assert_eq!(files.len(), 4, "{files:?}");
    for file in &files {
        assert!(
            std::fs::read(a.join(file)).unwrap() == std::fs::read(b.join(file)).unwrap(),
            "{file:?} differs between two builds"
        );
    }
    let m = read_manifest(&a);
    assert_eq!(m.groups.len(), 4);
    assert_eq!(m.pools.len(), 12);
    check_reference_rule(&m, true);
    assert!(m.pools.iter().all(|p| p.q > 0), "every pool has cases");
    // Training pairs cross scenes (cases 3 and 4 take their partner at the
    // same position of a pool of three scenes); test pairs never do.
    for g in &m.groups {
        let crossing = |list: &[usize]| {
            list.iter()
                .map(|&i| &m.items[i])
                .filter(|it| matches!(it.case, 3 | 4))
                .filter(|it| scene(&m, it.image) != scene(&m, it.proprio))
                .count()
        };
        assert!(crossing(&g.train) > 0, "group {}", g.number);
        assert_eq!(crossing(&g.test), 0, "group {}", g.number);
    }
    // Each unseen-scene sample once as recorded, in no other list.
    for g in &m.groups {
        let mut seen: Vec<usize> = g
            .unpaired
            .iter()
            .map(|&i| {
                let it = &m.items[i];
                assert_eq!((it.case, it.proprio, it.pool), (0, it.image, None));
                assert_eq!(it.tag, m.samples[it.image].tag);
                it.image
            })
            .collect();
        seen.sort_unstable();
        let unseen: Vec<usize> = (0..m.samples.len())
            .filter(|&s| scene(&m, s) == g.test_scene)
            .collect();
        assert_eq!(seen, unseen, "group {}", g.number);
        assert!(
            g.unpaired
                .iter()
                .all(|i| !g.train.contains(i) && !g.validation.contains(i) && !g.test.contains(i))
        );
    }
    assert!(
        m.statistics
            .values()
            .all(|cases| !cases.contains_key("case0") && cases.contains_key("case1"))
    );
    assert!(
        m.sessions
            .iter()
            .all(|s| s.camera.is_some() && s.class.is_some()),
        "every session's camera and class are recorded"
    );
    assert!(m.items.iter().any(|it| it.tag == Tag::SelfInView));

    // A random split: one group, its pools cut from one shuffle.
    let r = dir.join("r");
    build_dataset(&sessions, &r, &["--seed", "3", "--split", "random"]);
    let random = read_manifest(&r);
    assert_eq!((random.groups.len(), random.pools.len()), (1, 3));
    check_reference_rule(&random, false);

    // Another seed, another permutation and other training pools.
    let c = dir.join("c");
    build_dataset(&sessions, &c, &["--seed", "4"]);
    let other = read_manifest(&c);
    check_reference_rule(&other, false);
    assert_ne!(other.pools[0].self_samples, m.pools[0].self_samples);
    assert_eq!(
        other.pools[2].self_samples, m.pools[2].self_samples,
        "the test pool is in capture order whatever the seed"
    );

    // The shuffled mechanics still build, and record their pools too.
    let d = dir.join("d");
    build_dataset(&sessions, &d, &["--seed", "3", "--cases", "shuffled"]);
    let shuffled = read_manifest(&d);
    assert_eq!(shuffled.cases, selfsense_labeler::dataset::Cases::Shuffled);
    assert_eq!(shuffled.pools.len(), 4, "one pool per scene");
    for it in shuffled.items.iter().filter(|it| it.case != 0) {
        let pool = &shuffled.pools[it.pool.unwrap()];
        let k = it.position.unwrap();
        let (s, e) = (&pool.self_samples, &pool.environment_samples);
        let (image, proprio) = match it.case {
            1 => (s[k], s[k]),
            2 => (e[k], e[k]),
            3 => (s[k], e[k]),
            4 => (e[k], s[k]),
            c => panic!("case {c}"),
        };
        assert_eq!((it.image, it.proprio), (image, proprio));
        assert_eq!(
            scene(&shuffled, it.image),
            pool.name,
            "pairs within a scene"
        );
    }
    for g in &shuffled.groups {
        assert!(
            g.test
                .iter()
                .all(|&i| scene(&shuffled, shuffled.items[i].image) == g.test_scene)
        );
        assert_eq!(
            g.unpaired.len(),
            (0..shuffled.samples.len())
                .filter(|&s| scene(&shuffled, s) == g.test_scene)
                .count()
        );
    }
    // Cross-scene pairs are the shuffled mechanics' choice only.
    let err = selfsense()
        .arg("dataset")
        .args(&sessions)
        .args(["--cross-scene-pairs", "-o"])
        .arg(dir.join("e"))
        .run_expecting(1)
        .stderr;
    assert!(err.contains("--cases shuffled"), "{err}");
}

#[test]
fn session_labels_take_each_samples_class_from_its_session() {
    use selfsense_recorder::session::SessionClass;
    let dir = TestDir::new();
    let sessions = labelled_scene_sessions(&dir, "160x90", "2");
    // Without their sidecars: --labels session reads none.
    let bare = dir.join("bare");
    std::fs::create_dir_all(&bare).unwrap();
    let copies: Vec<std::path::PathBuf> = sessions
        .iter()
        .map(|s| {
            let copy = bare.join(s.file_name().unwrap());
            std::fs::copy(s, &copy).unwrap();
            copy
        })
        .collect();
    let out = dir.join("session-labels");
    build_dataset(&copies, &out, &["--labels", "session"]);
    let m = read_manifest(&out);
    assert_eq!(m.labels, selfsense_labeler::dataset::LabelSource::Session);
    check_reference_rule(&m, false);
    for s in &m.samples {
        let session = &m.sessions[s.session];
        let name = session.path.file_name().unwrap().to_string_lossy();
        let (class, tag) = if name.ends_with("_self.mcap") {
            (SessionClass::SelfInView, selfsense_labeler::Tag::SelfInView)
        } else {
            assert!(name.ends_with("_environment.mcap"), "{name}");
            (
                SessionClass::Environment,
                selfsense_labeler::Tag::Environment,
            )
        };
        assert_eq!((session.class, s.tag), (Some(class), tag), "{name}");
    }
    // Frame labels need the sidecars.
    let err = selfsense()
        .arg("dataset")
        .args(&copies)
        .arg("-o")
        .arg(dir.join("frame"))
        .run_expecting(1)
        .stderr;
    assert!(err.contains("has no label"), "{err}");
    // A mixed session has no class to give.
    let mixed = dir.join("mixed.mcap");
    let _ = record_sim(
        &mixed,
        &[
            "--class",
            "mixed",
            "--scene",
            "in_lab",
            "--resolution",
            "160x90",
            "--mono",
            "--duration",
            "1",
        ],
    );
    let err = selfsense()
        .arg("dataset")
        .args(&copies)
        .arg(&mixed)
        .args(["--labels", "session", "-o"])
        .arg(dir.join("mixed"))
        .run_expecting(1)
        .stderr;
    assert!(
        err.contains("recorded as mixed")
            && err.contains("--labels frame")
            && err.contains("mixed.mcap"),
        "{err}"
    );
}

#[test]
fn the_kinematic_rule_is_the_labellers_decision_and_needs_the_right_proprioception() {
    use selfsense_labeler::dataset::DatasetReader;
    use selfsense_labeler::kinematic::KinematicRule;
    let dir = TestDir::new();
    let sessions = labelled_scene_sessions(&dir, "160x90", "8");
    let out = dir.join("d");
    build_dataset(&sessions, &out, &[]);
    let reader = DatasetReader::open(&out).unwrap();
    let m = reader.manifest();
    let mut rule = KinematicRule::new(m, None).unwrap();
    let n = m.samples.len();
    let is_self = |s: usize| m.samples[s].tag == selfsense_labeler::Tag::SelfInView;
    let selfs = (0..n).filter(|&s| is_self(s)).count();
    assert!(selfs > n / 5 && selfs < n * 4 / 5, "{selfs} of {n} self");
    // Each sample's own proprioception, then a seeded shuffle's.
    let mut others: Vec<usize> = (0..n).collect();
    selfsense_labeler::dataset::shuffle(&mut others, &mut selfsense_body::rng::Rng::new(1, 0));
    let (mut agreed, mut shuffled_self, mut shuffled_env) = (0, 0, 0);
    for (s, &other) in others.iter().enumerate() {
        let session = m.samples[s].session;
        let own = rule.self_in_view(session, reader.proprio(s)).unwrap();
        agreed += usize::from(own == is_self(s));
        let other = rule.self_in_view(session, reader.proprio(other)).unwrap();
        if is_self(s) {
            shuffled_self += usize::from(other);
        } else {
            shuffled_env += usize::from(!other);
        }
    }
    assert_eq!(agreed, n, "the rule is the labeller's own decision");
    // Balanced agreement: 1 with the samples' own proprioception, about a
    // coin toss with another's.
    let balanced = f64::midpoint(
        shuffled_self as f64 / selfs as f64,
        shuffled_env as f64 / (n - selfs) as f64,
    );
    assert!(
        balanced < 0.7,
        "balanced agreement {balanced:.2} with shuffled proprioception ({shuffled_self} of {selfs} self, {shuffled_env} of {} environment)",
        n - selfs
    );
    // A manifest without the session's camera: a clear error.
    let mut old = m.clone();
    old.sessions[0].camera = None;
    let err = KinematicRule::new(&old, None)
        .unwrap()
        .self_in_view(0, reader.proprio(0))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("rebuild the dataset with this selfsense")
            && err.ends_with(&*m.sessions[0].path.to_string_lossy()),
        "{err}"
    );
}

#[test]
fn a_sharded_dataset_moved_after_building_trains_and_evaluates_as_the_single_files_do() {
    use selfsense_labeler::dataset::DatasetReader;
    let dir = TestDir::new();
    let sessions = labelled_scene_sessions(&dir, "160x90", "8");
    let plain = selfsense_tests::dataset_of(&dir, &sessions, "plain", &[]);
    // 32² images: 3,276 bytes a sample, so 15 samples a shard of 50,000 bytes.
    let sharded =
        selfsense_tests::dataset_of(&dir, &sessions, "sharded", &["--shard-size", "0.00005"]);
    let manifest = read_manifest(&sharded);
    let n = manifest.samples.len();
    assert_eq!(manifest.shards.len(), n.div_ceil(15), "{n} samples");
    assert!(!sharded.join("images.u8").exists());
    for (single, pick) in [
        (
            "images.u8",
            Box::new(|s: &selfsense_labeler::dataset::Shard| s.images.clone())
                as Box<dyn Fn(&selfsense_labeler::dataset::Shard) -> String>,
        ),
        ("proprio.f32", Box::new(|s| s.proprio.clone())),
    ] {
        let mut joined = Vec::new();
        for shard in &manifest.shards {
            let bytes: u64 = shard
                .files()
                .map(|f| std::fs::metadata(sharded.join(f)).unwrap().len())
                .sum();
            assert!(bytes <= 50_000, "{} holds {bytes} bytes", shard.images);
            joined.extend(std::fs::read(sharded.join(pick(shard))).unwrap());
        }
        assert!(
            joined == std::fs::read(plain.join(single)).unwrap(),
            "the shards put together are not {single}"
        );
    }

    // The dataset directory renamed: its sessions are still found.
    let moved = dir.join("moved");
    std::fs::rename(&sharded, &moved).unwrap();
    let reader = DatasetReader::open(&moved).unwrap();
    for entry in &reader.manifest().sessions {
        assert!(entry.path.is_relative(), "{}", entry.path.display());
        let found = reader.session_path(entry);
        assert!(found.is_file(), "{} is not found", found.display());
    }
    drop(reader);

    // One seed, one thread count: the same checkpoint from either layout.
    let (on_plain, on_moved) = (dir.join("run-plain"), dir.join("run-moved"));
    selfsense_tests::seeded_train(&plain, &on_plain, 1);
    selfsense_tests::seeded_train(&moved, &on_moved, 1);
    for file in ["best.safetensors", "last.safetensors"] {
        let (a, b) = (
            std::fs::read(on_plain.join(file)).unwrap(),
            std::fs::read(on_moved.join(file)).unwrap(),
        );
        assert!(a.len() > 1_000_000, "{file} is too small to be a network");
        assert!(
            a == b,
            "{file} differs between the single files and the shards"
        );
    }
    let eval = |dataset: &std::path::Path, run: &std::path::Path, name: &str| {
        let out = dir.join(name);
        let _ = selfsense()
            .arg("eval")
            .arg("--model")
            .arg(run)
            .arg(dataset)
            .args(["--split", "unpaired", "--cpu", "-o"])
            .arg(&out)
            .run_ok();
        let report: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("eval.json")).unwrap()).unwrap();
        report
    };
    assert_eq!(
        eval(&plain, &on_plain, "eval-plain"),
        eval(&moved, &on_moved, "eval-moved"),
        "evaluations differ"
    );

    // A truncated shard: refused by name, saying to rebuild.
    let victim = moved.join(&manifest.shards[2].images);
    std::fs::OpenOptions::new()
        .write(true)
        .open(&victim)
        .unwrap()
        .set_len(1000)
        .unwrap();
    let err = selfsense()
        .arg("train")
        .arg(&moved)
        .args(["--epochs", "1", "--cpu", "-o"])
        .arg(dir.join("run-damaged"))
        .run_expecting(1)
        .stderr;
    assert!(
        err.contains("images-00002.u8 holds 1000 bytes") && err.contains("rebuild the dataset"),
        "{err}"
    );
}

#[test]
fn a_shard_size_that_is_not_a_size_or_too_small_for_a_sample_is_a_usage_error() {
    let dir = TestDir::new();
    let run = |size: &str| {
        selfsense()
            .arg("dataset")
            .arg(dir.join("never-read.mcap"))
            .args(["--size", "32", "--shard-size", size, "-o"])
            .arg(dir.join("d"))
            .run_expecting(2)
            .stderr
    };
    for nonsense in ["0", "-1", "abc", "NaN", "inf", "1e-12"] {
        let err = run(nonsense);
        assert!(
            err.contains("--shard-size") && err.contains("gigabytes"),
            "{nonsense}: {err}"
        );
    }
    // 32² images: 3,276 bytes a sample.
    let err = run("0.000001");
    assert!(
        err.contains("holds no sample")
            && err.contains("the smallest shard size that works is 0.000003276 GB"),
        "{err}"
    );
    assert!(!dir.join("d").exists());
}
