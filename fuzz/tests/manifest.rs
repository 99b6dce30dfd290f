//! The dataset manifest, on a real dataset (eight simulated sessions,
//! labelled and built by `selfsense dataset`) whose `manifest.json` the
//! fuzzer changes. Opening gives a reader or an error; every item of a
//! dataset that opens can be read.

use std::path::Path;
use std::sync::OnceLock;

use bolero::check;
use selfsense_fuzz::{Mutation, mutated};
use selfsense_labeler::dataset::DatasetReader;
use selfsense_tests::{TestDir, labelled_scene_sessions, selfsense};

struct Seed {
    /// Keeps the dataset's files.
    _dir: TestDir,
    dataset: std::path::PathBuf,
    manifest: Vec<u8>,
}

fn seed() -> &'static Seed {
    static SEED: OnceLock<Seed> = OnceLock::new();
    SEED.get_or_init(|| {
        let dir = TestDir::new();
        let sessions = labelled_scene_sessions(&dir, "160x90", "4");
        let dataset = dir.join("dataset");
        let _ = selfsense()
            .arg("dataset")
            .args(&sessions)
            .args(["--size", "16", "-o"])
            .arg(&dataset)
            .run_ok();
        let manifest = std::fs::read(dataset.join("manifest.json")).expect("a manifest");
        Seed {
            _dir: dir,
            dataset,
            manifest,
        }
    })
}

fn open(dir: &Path, manifest: &[u8]) {
    // The data files are linked from the real dataset; only the manifest changes.
    for name in ["images.u8", "proprio.f32"] {
        let link = dir.join(name);
        if !link.exists() {
            std::os::unix::fs::symlink(seed().dataset.join(name), &link).expect("linked");
        }
    }
    std::fs::write(dir.join("manifest.json"), manifest).expect("written");
    if let Ok(reader) = DatasetReader::open(dir) {
        let items: Vec<usize> = (0..reader.manifest().items.len()).collect();
        for chunk in items.chunks(64) {
            let _ = reader.batch(chunk);
        }
    }
}

#[test]
fn dataset_manifest() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    open(dir.path(), &seed().manifest);
    DatasetReader::open(dir.path()).expect("the seed opens");
    check!()
        .with_type::<Vec<Mutation>>()
        .for_each(|mutations| open(dir.path(), &mutated(&seed().manifest, mutations)));
}
