//! The checkpoint loader, on a real checkpoint (a seeded paper network the
//! model saved: safetensors weights and their JSON description) changed by
//! the fuzzer: the weights' header (names, shapes, dtypes, offsets) or the
//! description. Loading gives a model or an error, never a panic or abort.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use bolero::check;
use selfsense_fuzz::{Mutation, mutated};
use selfsense_model::checkpoint::{Model, info_path};
use selfsense_model::config::{Arch, CheckpointInfo, TrainConfig};
use tch::Device;

struct Seed {
    /// The weights file's header: its length field and JSON.
    header: Vec<u8>,
    /// The tensors' bytes behind it.
    data: Vec<u8>,
    json: Vec<u8>,
}

fn seed() -> &'static Seed {
    static SEED: OnceLock<Seed> = OnceLock::new();
    SEED.get_or_init(|| {
        let dir = tempfile::tempdir().expect("a temporary directory");
        let path = dir.path().join("m.safetensors");
        let info = CheckpointInfo {
            format: 1,
            arch: Arch::Paper,
            image_size: 32,
            proprio_mean: vec![0.0; 51],
            proprio_std: vec![1.0; 51],
            train: TrainConfig::default(),
            epoch: 1,
            validation_accuracy: 0.5,
            test_scene: "in_lab".to_owned(),
        };
        Model::new(info, Device::Cpu, 11)
            .save(&path)
            .expect("saved");
        let weights = std::fs::read(&path).expect("reads back");
        let mut n = [0u8; 8];
        n.copy_from_slice(&weights[..8]);
        let header_len = 8 + u64::from_le_bytes(n) as usize;
        Seed {
            header: weights[..header_len].to_vec(),
            data: weights[header_len..].to_vec(),
            json: std::fs::read(info_path(&path)).expect("reads back"),
        }
    })
}

fn load(dir: &Path, header: &[u8], json: &[u8]) {
    let path: PathBuf = dir.join("m.safetensors");
    let mut weights = header.to_vec();
    weights.extend_from_slice(&seed().data);
    std::fs::write(&path, &weights).expect("written");
    std::fs::write(info_path(&path), json).expect("written");
    let _ = Model::load(&path, Device::Cpu);
}

#[test]
fn checkpoint_loader() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    load(dir.path(), &seed().header, &seed().json);
    Model::load(&dir.path().join("m.safetensors"), Device::Cpu).expect("the seed loads");
    check!()
        .with_type::<(bool, Vec<Mutation>)>()
        .for_each(|(description, mutations)| {
            let s = seed();
            if *description {
                load(dir.path(), &s.header, &mutated(&s.json, mutations));
            } else {
                load(dir.path(), &mutated(&s.header, mutations), &s.json);
            }
        });
}
