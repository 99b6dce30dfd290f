//! The label store's journal and the CSV/NDJSON import, on real files (a
//! journal the store wrote: changes, an undo, a redo; exports in both
//! formats) changed by the fuzzer. Reading gives labels or an error; a
//! journal the store opens for writing stays readable after a save.

use std::path::Path;
use std::sync::OnceLock;

use bolero::check;
use selfsense_fuzz::{Mutation, mutated};
use selfsense_labeler::store::{Change, LabelStore};
use selfsense_labeler::{Label, Provenance, Tag, exchange};

const SESSION: &str = "18f21326f2b11405-d3025acc787641b7";

fn label(i: u64, tag: Tag) -> Label {
    Label {
        stamp_nanos: 1_700_000_000_000_000_000 + i * 66_666_666,
        tag,
        confidence: 0.5 + (i % 5) as f32 * 0.1,
        provenance: Provenance::Manual,
        image_self: Some(tag == Tag::SelfInView),
        proprio_self: None,
        coverage: Some(0.25),
    }
}

fn labels(from: u64, n: u64, tag: Tag) -> Vec<Label> {
    (from..from + n).map(|i| label(i, tag)).collect()
}

struct Seeds {
    journal: Vec<u8>,
    csv: Vec<u8>,
    ndjson: Vec<u8>,
}

fn seeds() -> &'static Seeds {
    static SEEDS: OnceLock<Seeds> = OnceLock::new();
    SEEDS.get_or_init(|| {
        let dir = tempfile::tempdir().expect("a temporary directory");
        let journal = dir.path().join("s.mcap.labels.ndjson");
        let mut store = LabelStore::open(&journal, SESSION).expect("a new store");
        store
            .apply(Change::new(
                Provenance::Manual,
                "tag",
                labels(0, 20, Tag::SelfInView),
            ))
            .expect("saved");
        store
            .apply(Change::new(
                Provenance::Manual,
                "tag",
                labels(10, 5, Tag::Environment),
            ))
            .expect("saved");
        store.undo().expect("undone");
        store.redo().expect("redone");
        let all: Vec<Label> = store.current().into_values().collect();
        let csv = dir.path().join("labels.csv");
        let ndjson = dir.path().join("labels.ndjson");
        exchange::export(&all, &csv).expect("exported");
        exchange::export(&all, &ndjson).expect("exported");
        let read = |p: &Path| std::fs::read(p).expect("reads back");
        Seeds {
            journal: read(&journal),
            csv: read(&csv),
            ndjson: read(&ndjson),
        }
    })
}

fn journal(dir: &Path, bytes: &[u8]) {
    let path = dir.join("s.mcap.labels.ndjson");
    std::fs::write(&path, bytes).expect("written");
    if let Ok(store) = LabelStore::read(&path, SESSION) {
        let _ = store.labels();
    }
    // Opened to save: a change saved onto whatever the file held must
    // leave a journal that reads back with that change in effect.
    if let Ok(mut store) = LabelStore::open(&path, SESSION)
        && store
            .apply(Change::new(
                Provenance::Manual,
                "fuzz",
                labels(100, 2, Tag::SelfInView),
            ))
            .is_ok()
    {
        let read = LabelStore::read(&path, SESSION).expect("a saved journal reads back");
        assert!(
            read.current()
                .contains_key(&label(100, Tag::SelfInView).stamp_nanos)
        );
    }
}

fn import(dir: &Path, bytes: &[u8], ndjson: bool) {
    let path = dir.join(if ndjson { "in.ndjson" } else { "in.csv" });
    std::fs::write(&path, bytes).expect("written");
    if let Ok(labels) = exchange::import(&path) {
        for l in labels {
            assert!(l.validate().is_ok(), "{l:?}");
        }
    }
}

#[test]
fn label_journal() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    journal(dir.path(), &seeds().journal);
    check!()
        .with_type::<Vec<Mutation>>()
        .for_each(|mutations| journal(dir.path(), &mutated(&seeds().journal, mutations)));
}

#[test]
fn label_import() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    import(dir.path(), &seeds().csv, false);
    import(dir.path(), &seeds().ndjson, true);
    check!()
        .with_type::<(bool, Vec<Mutation>)>()
        .for_each(|(ndjson, mutations)| {
            let seed = if *ndjson {
                &seeds().ndjson
            } else {
                &seeds().csv
            };
            import(dir.path(), &mutated(seed, mutations), *ndjson);
        });
}
