//! Same inputs, same results: a simulated recording is the same bytes given
//! its seeds, whether the machine is idle or busy and on one core or two
//! (`--clock sim` makes the stamps the same too; with the wall clock only
//! the stamps differ), and training with the same data, seed and thread
//! count writes the same checkpoint, busy or not.

#![allow(clippy::unwrap_used, reason = "test helpers panic on purpose")]

use std::path::Path;
use std::process::{Child, Command, Stdio};

use selfsense_tests::{Cmd, TestDir, python, python_script, selfsense, selfsense_path};

/// Two processes that keep both cores busy until dropped.
struct Busy(Vec<Child>);

impl Busy {
    fn start() -> Self {
        Self(
            (0..2)
                .map(|_| {
                    Command::new("sh")
                        .args(["-c", "while :; do :; done"])
                        .stdout(Stdio::null())
                        .spawn()
                        .expect("starting a busy loop with sh")
                })
                .collect(),
        )
    }
}

impl Drop for Busy {
    fn drop(&mut self) {
        for child in &mut self.0 {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// `selfsense record --source sim` of one stereo session with the command
/// line's own rig and look, `extra` added; on one core (`taskset -c 0`)
/// when `one_core`.
fn record(out: &Path, one_core: bool, extra: &[&str]) {
    let cmd = if one_core {
        Cmd::new("taskset").args(["-c", "0"]).arg(selfsense_path())
    } else {
        selfsense()
    };
    let _ = cmd
        .args([
            "record",
            "--source",
            "sim",
            "--scene",
            "in_lab",
            "--class",
            "mixed",
            "--seed",
            "7",
            "--layout-seed",
            "3",
            "--fps",
            "15",
            "--resolution",
            "320x180",
            "--duration",
            "4",
            "--as-fast-as-possible",
            "--quiet",
        ])
        .args(extra)
        .arg("-o")
        .arg(out)
        .run_ok();
}

/// What the stock Python readers read from `session`: `reader` is one of
/// `tests/python/read_session.py`'s.
fn read(reader: &str, session: &Path) -> serde_json::Value {
    let out = python()
        .arg(python_script("read_session.py"))
        .arg(reader)
        .arg(session)
        .run_ok();
    serde_json::from_str(&out.stdout).unwrap()
}

/// Every message as `[topic, log_time, publish_time, sha256]`, the
/// description's and the sample table's wall-clock fields left aside (they
/// are not messages).
fn messages(session: &Path) -> Vec<serde_json::Value> {
    read("messages", session)["messages"]
        .as_array()
        .unwrap()
        .clone()
}

/// The images and joint states with their stamps taken out.
fn without_stamps(session: &Path) -> serde_json::Value {
    let mut summary = read("mcap-ros2", session);
    for key in ["images", "joints"] {
        for item in summary[key].as_array_mut().unwrap() {
            item.as_object_mut().unwrap().remove("stamp");
        }
    }
    serde_json::json!({"images": summary["images"], "joints": summary["joints"]})
}

#[test]
fn a_simulated_recording_is_the_same_bytes_idle_or_busy_on_one_core_or_two() {
    let dir = TestDir::new();
    let idle = dir.join("idle.mcap");
    let busy = dir.join("busy.mcap");
    let wall = dir.join("wall.mcap");
    record(&idle, false, &["--clock", "sim"]);
    {
        let _busy = Busy::start();
        record(&busy, true, &["--clock", "sim"]);
        // The wall clock, busy too: another start instant.
        record(&wall, false, &[]);
    }
    let (a, b) = (messages(&idle), messages(&busy));
    assert!(
        a.iter()
            .any(|m| m[0] == "/zed/zed_node/right/image_rect_color"),
        "the session should be stereo: {:?}",
        &a[..a.len().min(8)]
    );
    assert_eq!(a.len(), b.len(), "message counts differ");
    for (i, (x, y)) in a.iter().zip(&b).enumerate() {
        assert_eq!(
            x, y,
            "message {i} differs between the idle and the busy run"
        );
    }
    // With the wall clock the stamps move and nothing else: every image's
    // bytes and every joint reading are the same.
    let stamps = |m: &[serde_json::Value]| m.iter().map(|x| x[1].clone()).collect::<Vec<_>>();
    assert_ne!(
        stamps(&a),
        stamps(&messages(&wall)),
        "the wall clock should move the stamps"
    );
    let (x, y) = (without_stamps(&idle), without_stamps(&wall));
    assert!(!x["images"].as_array().unwrap().is_empty());
    assert_eq!(x["images"], y["images"], "images differ between clocks");
    assert_eq!(
        x["joints"], y["joints"],
        "joint states differ between clocks"
    );
}

#[test]
fn training_twice_with_one_seed_and_thread_count_writes_the_same_checkpoint() {
    let dir = TestDir::new();
    let dataset = selfsense_tests::small_dataset(&dir, "dataset", &[]);
    let (first, second) = (dir.join("first"), dir.join("second"));
    selfsense_tests::seeded_train(&dataset, &first, 2);
    {
        let _busy = Busy::start();
        selfsense_tests::seeded_train(&dataset, &second, 2);
    }
    for file in ["best.safetensors", "last.safetensors"] {
        let (a, b) = (
            std::fs::read(first.join(file)).unwrap(),
            std::fs::read(second.join(file)).unwrap(),
        );
        assert!(a.len() > 1_000_000, "{file} is too small to be a network");
        assert!(a == b, "{file} differs between two runs of one seed");
    }
    let log = |run: &Path| std::fs::read_to_string(run.join("train.jsonl")).unwrap();
    let strip = |text: String| -> Vec<serde_json::Value> {
        text.lines()
            .map(|l| {
                let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
                // The time taken is the one thing that may differ.
                for key in ["seconds", "samples_per_sec"] {
                    v.as_object_mut().unwrap().remove(key);
                }
                v
            })
            .collect()
    };
    assert_eq!(strip(log(&first)), strip(log(&second)));
}

#[test]
fn record_compresses_lz4_chunks_on_its_threads_into_the_same_messages() {
    // The same simulated session with its lz4 chunks compressed on the
    // writer's thread and on two threads beside it: the stock MCAP reader
    // reads the same messages from both, and checks the pooled file's chunk
    // and data-section CRCs.
    let dir = TestDir::new();
    let (on_writer, pooled) = (dir.join("writer.mcap"), dir.join("pooled.mcap"));
    let common = [
        "--clock",
        "sim",
        "--compression",
        "lz4",
        "--checksums",
        "all",
    ];
    record(
        &on_writer,
        false,
        &[&common[..], &["--compression-threads", "0"]].concat(),
    );
    record(
        &pooled,
        false,
        &[&common[..], &["--compression-threads", "2"]].concat(),
    );
    assert_eq!(messages(&pooled), messages(&on_writer));
    let checked = read("crcs", &pooled);
    let chunks = checked["chunks"].as_u64().unwrap();
    assert!(chunks >= 2, "{checked}");
    assert_eq!(
        checked["checksummed_chunks"].as_u64(),
        Some(chunks),
        "{checked}"
    );
    assert_ne!(checked["data_section_crc"].as_u64(), Some(0), "{checked}");
    let info = selfsense().arg("info").arg(&pooled).run_ok().stdout;
    assert!(info.contains("lz4"), "{info}");

    // Threads need a compression to work on.
    let refused = selfsense()
        .args([
            "record",
            "--source",
            "sim",
            "--compression-threads",
            "2",
            "-o",
        ])
        .arg(dir.join("none.mcap"))
        .run_expecting(1);
    assert!(
        refused.stderr.contains("--compression lz4 or zstd"),
        "{}",
        refused.stderr
    );
    assert!(!dir.join("none.mcap").exists());
}
