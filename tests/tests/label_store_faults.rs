//! The label sidecar under concurrency and faults: writers in separate
//! processes, a reader during a large save, a read-only sidecar, a full disk.

#![allow(clippy::unwrap_used, reason = "test helpers panic on purpose")]

use std::path::{Path, PathBuf};

use selfsense_labeler::store::{LabelStore, sidecar_path};
use selfsense_labeler::ui::index::SampleIndex;
use selfsense_tests::{TestDir, record_sim, selfsense};

/// A four-second simulator session, small enough to copy onto a tmpfs.
fn short_session(dir: &TestDir, name: &str, class: &str, seed: &str) -> PathBuf {
    let out = dir.join(name);
    let _ = record_sim(
        &out,
        &[
            "--scene",
            "in_lab",
            "--class",
            class,
            "--seed",
            seed,
            "--resolution",
            "160x90",
            "--mono",
            "--duration",
            "4",
        ],
    );
    out
}

/// A CSV giving every sample of `session` `tag`, `repeat` times over.
fn write_csv(session: &Path, path: &Path, tag: &str, repeat: usize) -> usize {
    use std::fmt::Write as _;
    let index = SampleIndex::build(session).unwrap();
    let mut text =
        String::from("stamp_nanos,tag,confidence,provenance,image_self,proprio_self,coverage\n");
    for _ in 0..repeat {
        for s in &index.samples {
            writeln!(text, "{},{tag},0.8,manual,,,", s.stamp_nanos).unwrap();
        }
    }
    std::fs::write(path, text).unwrap();
    index.samples.len()
}

/// The change id a `label` run printed.
fn printed_change(stdout: &str) -> u64 {
    let at = stdout
        .find("(change ")
        .unwrap_or_else(|| panic!("{stdout}"));
    stdout[at + 8..]
        .split(')')
        .next()
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{stdout}"))
}

fn label(session: &Path) -> selfsense_tests::Cmd {
    selfsense().arg("label").arg(session)
}

#[test]
fn concurrent_writers_never_share_an_id_and_every_change_undoes() {
    let dir = TestDir::new();
    let session = short_session(&dir, "s.mcap", "mixed", "3");
    let a = dir.join("a.csv");
    let b = dir.join("b.csv");
    let _ = write_csv(&session, &a, "self", 1);
    let _ = write_csv(&session, &b, "environment", 1);
    let import = |file: &Path| label(&session).arg("--import").arg(file);
    let auto = |threshold: &str| label(&session).args(["--auto", "--threshold", threshold]);
    let trials = 20;
    for trial in 0..trials {
        let (first, second) = match trial % 3 {
            0 => (import(&a), auto("0.003")),
            1 => (import(&a), import(&b)),
            _ => (auto("0.003"), auto("0.01")),
        };
        let (x, y) = std::thread::scope(|scope| {
            let x = scope.spawn(|| first.run_ok());
            let y = scope.spawn(|| second.run_ok());
            (x.join().unwrap(), y.join().unwrap())
        });
        let (x, y) = (printed_change(&x.stdout), printed_change(&y.stdout));
        assert_ne!(x, y, "trial {trial}: both writers were given change {x}");
        let store = LabelStore::read_for(&session).unwrap();
        let ids: Vec<u64> = store.history().iter().map(|h| h.id).collect();
        let expected: Vec<u64> = (1..=2 * (trial + 1)).collect();
        assert_eq!(ids, expected, "trial {trial}: every change once, in order");
        assert!(ids.contains(&x) && ids.contains(&y));
    }
    // Undo every change, one at a time, most recent first.
    for expected in (1..=2 * trials).rev() {
        let out = label(&session).arg("--undo").run_ok();
        assert!(
            out.stdout.contains(&format!("undid change {expected}\n")),
            "{}",
            out.stdout
        );
        let store = LabelStore::read_for(&session).unwrap();
        let applied = store.history().iter().filter(|h| h.applied).count() as u64;
        assert_eq!(applied, expected - 1);
    }
    let err = label(&session).arg("--undo").run_expecting(1).stderr;
    assert!(err.contains("nothing to undo"), "{err}");
    let csv = dir.join("none.csv");
    let out = label(&session).arg("--export").arg(&csv).run_ok();
    assert!(out.stdout.contains("exported 0 labels"), "{}", out.stdout);
}

#[test]
fn a_reader_during_a_big_import_never_loses_the_import() {
    use std::sync::atomic::{AtomicBool, Ordering};
    // 120,000 labels: a change line of about 12 MB.
    const REPEAT: usize = 2000;
    let dir = TestDir::new();
    let session = short_session(&dir, "s.mcap", "mixed", "4");
    let _ = label(&session).arg("--auto").run_ok();
    let sidecar = sidecar_path(&session);
    let session_id = LabelStore::read_for(&session)
        .unwrap()
        .session_id()
        .to_owned();
    let base = std::fs::read(&sidecar).unwrap();
    let big = dir.join("big.csv");
    let samples = write_csv(&session, &big, "self", REPEAT);
    for trial in 0..8 {
        std::fs::write(&sidecar, &base).unwrap();
        let importing = AtomicBool::new(true);
        let (import, reads) = std::thread::scope(|scope| {
            let import = scope.spawn(|| {
                let out = label(&session).arg("--import").arg(&big).run();
                importing.store(false, Ordering::SeqCst);
                out
            });
            // Readers in this process, as fast as they go, so that some read
            // while the import's line is being written.
            let readers: Vec<_> = (0..2)
                .map(|_| {
                    scope.spawn(|| {
                        let mut reads = 0;
                        while importing.load(Ordering::SeqCst) {
                            let store = LabelStore::read(&sidecar, &session_id).unwrap();
                            assert!(matches!(store.history().len(), 1 | 2));
                            reads += 1;
                        }
                        reads
                    })
                })
                .collect();
            // And `label --export` processes.
            let exporter = scope.spawn(|| {
                let mut exports = 0;
                while importing.load(Ordering::SeqCst) {
                    let csv = dir.join(&format!("e{trial}-{exports}.csv"));
                    let _ = label(&session).arg("--export").arg(&csv).run_ok();
                    let text = std::fs::read_to_string(&csv).unwrap();
                    assert_eq!(text.lines().count(), samples + 1, "{csv:?}");
                    exports += 1;
                }
                exports
            });
            let reads: usize = readers.into_iter().map(|r| r.join().unwrap()).sum();
            (import.join().unwrap(), reads + exporter.join().unwrap())
        });
        assert_eq!(import.code, Some(0), "{}", import.stderr);
        assert_eq!(printed_change(&import.stdout), 2);
        let store = LabelStore::read_for(&session).unwrap();
        let ids: Vec<u64> = store.history().iter().map(|h| h.id).collect();
        assert_eq!(
            ids,
            [1, 2],
            "trial {trial}: the acknowledged import is in the sidecar ({reads} reads during it)"
        );
        assert_eq!(store.history()[1].change.labels.len(), samples * REPEAT);
        assert!(
            store
                .current()
                .values()
                .all(|l| l.provenance == selfsense_labeler::Provenance::Imported)
        );
    }
}

/// A save in progress in another process (the lock held, half its line
/// written): `label --export` and `dataset` wait for it, cut nothing, and
/// then see the whole change.
#[test]
fn readers_wait_for_a_save_in_progress_and_cut_nothing() {
    use std::io::Write as _;
    let dir = TestDir::new();
    let a = short_session(&dir, "a.mcap", "self", "9");
    let b = short_session(&dir, "b.mcap", "environment", "10");
    for session in [&a, &b] {
        let _ = label(session).arg("--auto").run_ok();
    }
    let sidecar = sidecar_path(&a);
    // The auto change's line, as change 2 with every label environment.
    let text = std::fs::read_to_string(&sidecar).unwrap();
    let line = text
        .lines()
        .nth(1)
        .unwrap()
        .replace(r#""id":1"#, r#""id":2"#);
    let line = line.replace(r#""tag":"self""#, r#""tag":"environment""#);
    let mut file = std::fs::OpenOptions::new()
        .append(true)
        .open(&sidecar)
        .unwrap();
    file.lock().unwrap();
    let half = line.len() / 2;
    file.write_all(&line.as_bytes()[..half]).unwrap();
    let torn = std::fs::metadata(&sidecar).unwrap().len();
    let export = selfsense()
        .arg("label")
        .arg(&a)
        .arg("--export")
        .arg(dir.join("e.csv"))
        .spawn();
    let dataset = selfsense()
        .arg("dataset")
        .arg(&a)
        .arg(&b)
        .args(["--size", "16", "--split", "random", "-o"])
        .arg(dir.join("ds"))
        .spawn();
    std::thread::sleep(std::time::Duration::from_secs(4));
    assert_eq!(
        std::fs::metadata(&sidecar).unwrap().len(),
        torn,
        "no reader cut the line being written"
    );
    assert!(!dir.join("e.csv").exists(), "the export waits for the save");
    file.write_all(&line.as_bytes()[half..]).unwrap();
    file.write_all(b"\n").unwrap();
    file.unlock().unwrap();
    assert_eq!(export.wait(), Some(0));
    assert_eq!(dataset.wait(), Some(0));
    let exported = std::fs::read_to_string(dir.join("e.csv")).unwrap();
    assert!(
        exported
            .lines()
            .skip(1)
            .all(|l| l.contains(",environment,")),
        "the export has change 2: {exported}"
    );
    let store = LabelStore::read_for(&a).unwrap();
    assert_eq!(store.history().len(), 2);
}

/// Runs `script` as root in a private mount namespace; `$SELFSENSE` is the binary.
fn in_private_mounts(script: &str) {
    let _ = selfsense_tests::Cmd::new("/usr/bin/unshare")
        .args(["-m", "bash", "-euo", "pipefail", "-c", script])
        .env("SELFSENSE", selfsense_tests::selfsense_path())
        .run_ok();
}

#[test]
fn a_read_only_sidecar_can_be_exported_and_built_into_a_dataset() {
    let dir = TestDir::new();
    let sessions = TestDir::new();
    let a = short_session(&sessions, "a.mcap", "self", "5");
    let b = short_session(&sessions, "b.mcap", "environment", "6");
    let unlabelled = short_session(&sessions, "u.mcap", "mixed", "7");
    for session in [&a, &b] {
        let _ = label(session).arg("--auto").run_ok();
    }
    let expected = dir.join("expected.csv");
    let _ = label(&a).arg("--export").arg(&expected).run_ok();
    let ro = dir.join("ro");
    let out = dir.join("out");
    std::fs::create_dir(&ro).unwrap();
    std::fs::create_dir(&out).unwrap();
    in_private_mounts(&format!(
        r#"
mount -t tmpfs -o size=64m tmpfs "{ro}"
cp "{s}"/*.mcap "{s}"/*.labels.ndjson "{ro}/"
chmod 0444 "{ro}"/*
chmod 0555 "{ro}"
mount -o remount,ro "{ro}"
run() {{ name=$1; shift; set +e; "$SELFSENSE" "$@" > "{out}/$name.out" 2> "{out}/$name.err"; echo $? > "{out}/$name.rc"; set -e; }}
run export label "{ro}/a.mcap" --export "{out}/a.csv"
run dataset dataset "{ro}/a.mcap" "{ro}/b.mcap" --size 16 --split random -o "{out}/ds"
run auto label "{ro}/a.mcap" --auto
run unlabelled label "{ro}/u.mcap" --export "{out}/u.csv"
ls -a "{ro}" > "{out}/ls"
umount "{ro}"
"#,
        ro = ro.display(),
        s = sessions.path().display(),
        out = out.display()
    ));
    let read = |name: &str| std::fs::read_to_string(out.join(name)).unwrap();
    let rc = |name: &str| read(&format!("{name}.rc")).trim().to_owned();
    assert_eq!(rc("export"), "0", "{}", read("export.err"));
    assert_eq!(
        read("a.csv"),
        std::fs::read_to_string(&expected).unwrap(),
        "the same labels as from a writable copy"
    );
    assert_eq!(rc("dataset"), "0", "{}", read("dataset.err"));
    assert!(out.join("ds/manifest.json").exists());
    assert_eq!(rc("auto"), "1", "saving needs write access");
    let err = read("auto.err");
    assert!(
        err.contains("Read-only file system") && err.contains("a.mcap.labels.ndjson"),
        "{err}"
    );
    assert_eq!(rc("unlabelled"), "0", "{}", read("unlabelled.err"));
    assert_eq!(read("u.csv").lines().count(), 1, "only the header");
    assert!(!read("ls").contains("u.mcap.labels"), "{}", read("ls"));
    // And in a writable folder, reading an unlabelled session creates nothing.
    let _ = label(&unlabelled)
        .arg("--export")
        .arg(dir.join("u.csv"))
        .run_ok();
    assert!(!sidecar_path(&unlabelled).exists());
}

#[test]
fn a_failed_save_on_a_full_disk_leaves_the_sidecar_as_it_was() {
    let dir = TestDir::new();
    let session = short_session(&dir, "s.mcap", "mixed", "8");
    let _ = label(&session).arg("--auto").run_ok();
    let big = dir.join("big.csv");
    let samples = write_csv(&session, &big, "self", 100);
    let size_mib = std::fs::metadata(&session).unwrap().len() / (1 << 20) + 2;
    let fs = dir.join("fs");
    std::fs::create_dir(&fs).unwrap();
    in_private_mounts(&format!(
        r#"
mount -t tmpfs -o size={size_mib}m tmpfs "{fs}"
cp "{dir}/s.mcap" "{dir}/s.mcap.labels.ndjson" "{fs}/"
echo "previous export" > "{fs}/old.csv"
dd if=/dev/zero of="{fs}/fill" bs=4k 2> /dev/null || true
cp "{fs}/s.mcap.labels.ndjson" "{dir}/before.ndjson"
run() {{ name=$1; shift; set +e; "$SELFSENSE" "$@" > "{dir}/$name.out" 2> "{dir}/$name.err"; echo $? > "{dir}/$name.rc"; set -e; }}
run export label "{fs}/s.mcap" --export "{fs}/old.csv"
cp "{fs}/old.csv" "{dir}/old-after.csv"
ls -a "{fs}" > "{dir}/ls"
# Room for part of the import's line, not all of it.
truncate -s -64K "{fs}/fill"
run full label "{fs}/s.mcap" --import "{dir}/big.csv"
cp "{fs}/s.mcap.labels.ndjson" "{dir}/after.ndjson"
rm "{fs}/fill"
run room label "{fs}/s.mcap" --import "{dir}/big.csv"
cp "{fs}/s.mcap.labels.ndjson" "{dir}/final.ndjson"
umount "{fs}"
"#,
        fs = fs.display(),
        dir = dir.path().display()
    ));
    let read = |name: &str| std::fs::read_to_string(dir.join(name)).unwrap();
    let rc = |name: &str| read(&format!("{name}.rc")).trim().to_owned();
    assert_eq!(rc("export"), "1", "{}", read("export.out"));
    assert_eq!(
        read("old-after.csv"),
        "previous export\n",
        "a failed export keeps the old file"
    );
    assert!(!read("ls").contains(".partial"), "{}", read("ls"));
    assert_eq!(rc("full"), "1", "{}", read("full.out"));
    let err = read("full.err");
    assert!(
        err.contains("No space left on device") && err.contains("cut back"),
        "{err}"
    );
    assert_eq!(
        read("after.ndjson"),
        read("before.ndjson"),
        "the failed save left no fragment"
    );
    assert_eq!(rc("room"), "0", "{}", read("room.err"));
    assert_eq!(printed_change(&read("room.out")), 2);
    std::fs::copy(dir.join("final.ndjson"), sidecar_path(&session)).unwrap();
    let store = LabelStore::read_for(&session).unwrap();
    let ids: Vec<u64> = store.history().iter().map(|h| h.id).collect();
    assert_eq!(ids, [1, 2]);
    assert_eq!(store.history()[1].change.labels.len(), samples * 100);
}
