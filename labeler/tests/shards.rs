//! Sharded datasets: the builder cuts the data files into shards of at
//! most the asked size whose files, put one after another, are the single
//! files byte for byte; the reader reads either alike; the manifest gives
//! the sessions' paths relative to the dataset, so the whole tree moves.

#![allow(clippy::unwrap_used, reason = "tests panic on failure")]

use std::path::{Path, PathBuf};

use selfsense_labeler::auto::{AutoConfig, auto_label_and_save};
use selfsense_labeler::dataset::{
    DatasetConfig, DatasetReader, Manifest, PROPRIO_LEN, build, sample_bytes,
};
use selfsense_recorder::record::{RecordConfig, sim};
use selfsense_recorder::session::SessionClass;
use selfsense_recorder::sim::{SceneKind, SimConfig, SimSource};

/// Records and labels a self and an environment session of two scenes
/// into `dir/sessions`.
fn sessions(dir: &Path) -> Vec<PathBuf> {
    let folder = dir.join("sessions");
    std::fs::create_dir_all(&folder).unwrap();
    let mut out = Vec::new();
    for (i, (scene, class)) in [
        (SceneKind::FrontComputers, SessionClass::SelfInView),
        (SceneKind::FrontComputers, SessionClass::Environment),
        (SceneKind::InLab, SessionClass::SelfInView),
        (SceneKind::InLab, SessionClass::Environment),
    ]
    .into_iter()
    .enumerate()
    {
        let config = SimConfig {
            scene,
            class,
            seed: 40 + i as u64,
            fps: 10,
            duration_secs: 2.0,
            width: 160,
            height: 90,
            stereo: false,
            ..SimConfig::default()
        };
        let path = folder.join(format!("s{i}.mcap"));
        let record = RecordConfig::new(path.clone(), sim::description(&config));
        let _ = sim::record(
            SimSource::new(config).unwrap(),
            record,
            sim::Pace::AsFastAsPossible,
        )
        .unwrap();
        let _ = auto_label_and_save(&path, &AutoConfig::default()).unwrap();
        out.push(path);
    }
    out
}

fn config(shard_bytes: Option<u64>) -> DatasetConfig {
    DatasetConfig {
        size: 16,
        seed: 3,
        masks: true,
        shard_bytes,
        ..DatasetConfig::default()
    }
}

fn manifest_json(dir: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(dir.join("manifest.json")).unwrap()).unwrap()
}

/// The data file names in `dir`, sorted.
fn data_files(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|n| n != "manifest.json")
        .collect();
    names.sort();
    names
}

/// The files `pick` names of every shard of `manifest`, read from `dir`
/// and put one after another.
fn concatenated(dir: &Path, manifest: &Manifest, pick: impl Fn(usize) -> String) -> Vec<u8> {
    (0..manifest.shards.len())
        .flat_map(|k| std::fs::read(dir.join(pick(k))).unwrap())
        .collect()
}

#[test]
fn shards_hold_the_single_files_bytes_and_read_alike() {
    let dir = tempfile::tempdir().unwrap();
    let sessions = sessions(dir.path());
    let runs = dir.path().join("runs");
    let (plain, sharded) = (runs.join("plain"), runs.join("sharded"));
    let one = sample_bytes(16, true);
    assert_eq!(one, 16 * 16 * 4 + PROPRIO_LEN as u64 * 4);
    // Three and a half samples a shard: three fit.
    let shard_bytes = one * 7 / 2;
    let a = build(&sessions, &plain, &config(None)).unwrap();
    let b = build(&sessions, &sharded, &config(Some(shard_bytes))).unwrap();
    let n = a.samples.len();
    assert!(n > 40, "{n} samples");

    // The single files: no shards listed; the shards: no single files.
    assert!(a.shards.is_empty());
    assert!(manifest_json(&plain).get("shards").is_none());
    assert_eq!(data_files(&plain), ["images.u8", "masks.u8", "proprio.f32"]);
    assert_eq!(b.shards.len(), n.div_ceil(3));
    let mut listed: Vec<String> = b
        .shards
        .iter()
        .flat_map(|shard| shard.files().map(str::to_owned).collect::<Vec<_>>())
        .collect();
    listed.sort();
    assert_eq!(
        data_files(&sharded),
        listed,
        "the shards' files and no others"
    );
    assert_eq!(data_files(&sharded).len(), 3 * b.shards.len());
    let mut total = 0;
    for (k, shard) in b.shards.iter().enumerate() {
        assert_eq!(shard.images, format!("images-{k:05}.u8"));
        assert_eq!(shard.proprio, format!("proprio-{k:05}.f32"));
        assert_eq!(shard.masks.as_deref(), Some(&*format!("masks-{k:05}.u8")));
        let bytes: u64 = shard
            .files()
            .map(|f| std::fs::metadata(sharded.join(f)).unwrap().len())
            .sum();
        assert!(bytes <= shard_bytes, "shard {k}: {bytes} bytes");
        assert!(shard.samples >= 1 && shard.samples <= 3);
        if k + 1 < b.shards.len() {
            assert_eq!(shard.samples, 3, "shard {k} is full");
        }
        total += shard.samples;
    }
    assert_eq!(total, n);
    let json = manifest_json(&sharded);
    assert_eq!(json["format"], 2);
    assert_eq!(
        json["shards"][0],
        serde_json::json!({
            "samples": 3,
            "images": "images-00000.u8",
            "proprio": "proprio-00000.f32",
            "masks": "masks-00000.u8",
        })
    );

    // Byte for byte the single files, put one after another.
    for (single, pick) in [
        (
            "images.u8",
            Box::new(|k: usize| b.shards[k].images.clone()) as Box<dyn Fn(usize) -> String>,
        ),
        ("proprio.f32", Box::new(|k| b.shards[k].proprio.clone())),
        ("masks.u8", Box::new(|k| b.shards[k].masks.clone().unwrap())),
    ] {
        assert!(
            concatenated(&sharded, &b, pick) == std::fs::read(plain.join(single)).unwrap(),
            "the shards' files differ from {single}"
        );
    }
    // Everything else in the manifest is the same.
    let unsharded = Manifest {
        shards: Vec::new(),
        ..b.clone()
    };
    assert_eq!(unsharded, a);

    // The reader reads both alike, every item and every mask.
    let (ra, rb) = (
        DatasetReader::open(&plain).unwrap(),
        DatasetReader::open(&sharded).unwrap(),
    );
    let items: Vec<usize> = (0..a.items.len()).collect();
    assert!(ra.batch(&items).unwrap() == rb.batch(&items).unwrap());
    let (mut ma, mut mb) = (vec![0u8; 256], vec![0u8; 256]);
    for s in 0..n {
        ra.read_mask(s, &mut ma).unwrap();
        rb.read_mask(s, &mut mb).unwrap();
        assert_eq!(ma, mb, "mask of sample {s}");
    }

    // The same inputs and seed, the same bytes.
    let again = runs.join("again");
    let _ = build(&sessions, &again, &config(Some(shard_bytes))).unwrap();
    for name in data_files(&sharded)
        .iter()
        .map(String::as_str)
        .chain(["manifest.json"])
    {
        assert!(
            std::fs::read(again.join(name)).unwrap() == std::fs::read(sharded.join(name)).unwrap(),
            "{name} differs between two builds"
        );
    }

    // Rebuilt the other way, each leaves none of the other's files behind.
    let _ = build(&sessions, &sharded, &config(None)).unwrap();
    assert_eq!(
        data_files(&sharded),
        ["images.u8", "masks.u8", "proprio.f32"]
    );
    let _ = build(&sessions, &again, &config(Some(one * 10))).unwrap();
    assert_eq!(data_files(&again).len(), 3 * n.div_ceil(10));
    assert!(data_files(&again).iter().all(|f| f.contains("-000")));
}

#[test]
fn a_shard_size_below_one_sample_is_refused_before_anything_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("d");
    let one = sample_bytes(16, true);
    let err = build(
        &[dir.path().join("never-read.mcap")],
        &out,
        &config(Some(one - 1)),
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains(&format!("one sample of 16×16 takes {one} bytes"))
            && err.contains("the smallest shard size that works is 0.000001228 GB"),
        "{err}"
    );
    assert!(!out.exists());
}

#[test]
fn session_paths_are_relative_to_the_dataset_so_the_tree_can_move() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("lab");
    let sessions = sessions(&root);
    let out = root.join("runs/d");
    let manifest = build(&sessions, &out, &config(Some(sample_bytes(16, true) * 8))).unwrap();
    let paths: Vec<&Path> = manifest.sessions.iter().map(|s| s.path.as_path()).collect();
    assert_eq!(
        paths,
        (0..4)
            .map(|i| PathBuf::from(format!("../../sessions/s{i}.mcap")))
            .collect::<Vec<_>>()
    );
    // The whole tree moved: the sessions are still found from the dataset.
    let moved = dir.path().join("elsewhere");
    std::fs::rename(&root, &moved).unwrap();
    let reader = DatasetReader::open(&moved.join("runs/d")).unwrap();
    for (entry, original) in reader.manifest().sessions.iter().zip(&sessions) {
        let found = reader.session_path(entry);
        assert!(found.is_file(), "{}", found.display());
        assert_eq!(
            found.file_name(),
            original.file_name(),
            "{}",
            found.display()
        );
    }
    // A damaged shard is refused by name, saying to rebuild.
    let victim = moved
        .join("runs/d")
        .join(&reader.manifest().shards[1].images);
    let file = std::fs::OpenOptions::new()
        .write(true)
        .open(&victim)
        .unwrap();
    file.set_len(100).unwrap();
    drop(reader);
    let err = DatasetReader::open(&moved.join("runs/d"))
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("images-00001.u8 holds 100 bytes")
            && err.contains("rebuild the dataset")
            && err.ends_with("images-00001.u8"),
        "{err}"
    );
}

#[test]
fn a_sharded_build_that_keeps_no_sample_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let sessions = sessions(dir.path());
    let out = dir.path().join("d");
    let config = DatasetConfig {
        // Every sample moves faster than this.
        stationary_max_speed: Some(-1.0),
        ..config(Some(sample_bytes(16, true) * 4))
    };
    let err = build(&sessions, &out, &config).unwrap_err().to_string();
    assert!(
        err.contains("no sample was kept, so there is nothing to cut into shards"),
        "{err}"
    );
    assert!(!out.join("manifest.json").exists());
    assert_eq!(data_files(&out), Vec::<String>::new());
}
