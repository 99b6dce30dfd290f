//! The session reader, `info`'s overview, the sample-table attachment and
//! `recover`, on real session files (the session writer's, uncompressed and
//! zstd) changed by the fuzzer. Each gives a value or an error; a file that
//! `recover` rebuilt always reads back whole.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use bolero::check;
use selfsense_fuzz::{Mutation, mutated};
use selfsense_recorder::session::{
    ChunkCompression, SessionOverview, SessionReader, recover, samples::read_sample_table,
};
use selfsense_tests::fixtures::write_reference_session;

/// The seed sessions, written once.
fn seeds() -> &'static [Vec<u8>] {
    static SEEDS: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    SEEDS.get_or_init(|| {
        let dir = tempfile::tempdir().expect("a temporary directory");
        [ChunkCompression::None, ChunkCompression::Zstd]
            .into_iter()
            .map(|compression| {
                let path = dir.path().join("seed.mcap");
                let _ = write_reference_session(&path, compression);
                let bytes = std::fs::read(&path).expect("the seed reads back");
                std::fs::remove_file(&path).expect("the seed is removed");
                bytes
            })
            .collect()
    })
}

fn read_everything(path: &Path) -> Option<u64> {
    let mut reader = SessionReader::open(path).ok()?;
    let mut n = 0;
    for message in reader.by_ref() {
        message.ok()?;
        n += 1;
    }
    Some(n)
}

fn exercise(dir: &Path, bytes: &[u8]) {
    let path: PathBuf = dir.join("s.mcap");
    std::fs::write(&path, bytes).expect("the variant is written");
    let _ = read_everything(&path);
    let _ = SessionOverview::scan(&path);
    let _ = read_sample_table(&path);
    let out = dir.join("fixed.mcap");
    if let Ok(report) = recover(&path, &out) {
        assert_eq!(read_everything(&out), Some(report.messages), "{report:?}");
    }
    let _ = std::fs::remove_file(&out);
}

#[test]
fn session_files() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    for seed in seeds() {
        exercise(dir.path(), seed);
    }
    check!()
        .with_type::<(bool, Vec<Mutation>)>()
        .for_each(|(zstd, mutations)| {
            let seed = &seeds()[usize::from(*zstd)];
            exercise(dir.path(), &mutated(seed, mutations));
        });
}
