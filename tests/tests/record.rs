//! The recorder — in-process simulator, the simulator over DDS,
//! crash recovery, and a full disk.

#![allow(clippy::unwrap_used, reason = "test helpers panic on purpose")]

use std::collections::BTreeMap;
use std::path::Path;

use selfsense_recorder::ros2msg::{GroundTruth, Image, JointState, SyncedSample};
use selfsense_recorder::session::{SessionOverview, SessionReader};
use selfsense_recorder::topics;
use selfsense_tests::{TestDir, in_private_network, python, python_script, record_sim, selfsense};

/// Counts per topic and checks every sample points at real messages.
fn check_samples(path: &Path) -> BTreeMap<String, u64> {
    let mut reader = SessionReader::open(path).unwrap();
    let mut counts = BTreeMap::new();
    let mut image_seqs = std::collections::HashSet::new();
    let mut joint_seqs = std::collections::HashSet::new();
    let mut full_joints = Vec::new();
    let mut samples = Vec::new();
    let mut truths = Vec::new();
    for m in reader.by_ref() {
        let m = m.unwrap();
        *counts.entry(m.channel.topic.clone()).or_insert(0) += 1;
        match m.channel.topic.as_str() {
            topics::LEFT_IMAGE => {
                let image: Image = m.decode().unwrap();
                assert_eq!(m.publish_time_nanos, image.header.stamp.as_nanos());
                image_seqs.insert((m.sequence, m.publish_time_nanos));
            }
            topics::JOINT_STATES => {
                joint_seqs.insert((m.sequence, m.publish_time_nanos));
                let joint: JointState = m.decode().unwrap();
                let full = topics::BAXTER_JOINT_NAMES
                    .iter()
                    .all(|name| joint.name.iter().any(|n| n == name));
                if full {
                    full_joints.push((m.sequence, m.publish_time_nanos));
                }
            }
            topics::SAMPLES => samples.push(m.decode::<SyncedSample>().unwrap()),
            topics::GROUND_TRUTH => truths.push(m.decode::<GroundTruth>().unwrap()),
            _ => {}
        }
    }
    for s in &samples {
        let image_stamp = s.header.stamp.as_nanos();
        assert!(
            image_seqs.contains(&(s.image_sequence, image_stamp)),
            "sample names a missing image: {s:?}"
        );
        let joint_stamp = (image_stamp as i64 + s.skew_nanos) as u64;
        assert!(
            joint_seqs.contains(&(s.joint_sequence, joint_stamp)),
            "sample names a missing joint state: {s:?}"
        );
        assert!(s.skew_nanos.unsigned_abs() <= 20_000_000);
    }
    let joint_uses: std::collections::HashSet<u32> =
        samples.iter().map(|s| s.joint_sequence).collect();
    assert_eq!(
        joint_uses.len(),
        samples.len(),
        "a joint state was used twice"
    );
    // An image left unpaired had no unused full joint state within the
    // interval (joint states arrive in stamp order, so the recorder saw every
    // candidate before it decided).
    let paired_images: std::collections::HashSet<(u32, u64)> = samples
        .iter()
        .map(|s| (s.image_sequence, s.header.stamp.as_nanos()))
        .collect();
    for (seq, stamp) in image_seqs.difference(&paired_images) {
        let free = full_joints
            .iter()
            .find(|(j, js)| !joint_uses.contains(j) && js.abs_diff(*stamp) <= 20_000_000);
        assert!(
            free.is_none(),
            "image {seq} at {stamp} ns is unpaired although joint state {free:?} was free"
        );
    }
    for t in &truths {
        assert!(image_seqs.iter().any(|(seq, stamp)| *seq == t.image_sequence && *stamp == t.header.stamp.as_nanos()));
    }
    counts
}

#[test]
fn records_the_simulator_in_process() {
    let dir = TestDir::new();
    let out = dir.join("session.mcap");
    let printed = record_sim(
        &out,
        &[
            "--scene",
            "front_towel",
            "--class",
            "self",
            "--resolution",
            "320x180",
            "--duration",
            "4",
            "--note",
            "in-process",
            "--meta",
            "operator=test",
        ],
    )
    .stdout;
    assert!(printed.contains("synchronised samples"), "{printed}");
    let counts = check_samples(&out);
    // 4 s at 15 fps; the first message starts the clock, so the last frame may fall outside.
    let images = counts[topics::LEFT_IMAGE];
    assert!((59..=60).contains(&images), "{counts:?}");
    assert_eq!(counts[topics::RIGHT_IMAGE], images);
    assert_eq!(counts[topics::SAMPLES], images, "every frame paired");
    assert!(
        counts[topics::JOINT_STATES] >= 470,
        "100 Hz joints plus grippers: {counts:?}"
    );
    let overview = SessionOverview::scan(&out).unwrap();
    let d = overview.description.unwrap();
    assert_eq!(
        (d.scene.as_str(), d.class.as_str(), d.note.as_str()),
        ("front_towel", "self", "in-process")
    );
    assert_eq!(d.meta["operator"], "test");
    assert!(
        overview.skew.unwrap().p99_nanos <= 5_000_000,
        "100 Hz joints pair within 5 ms"
    );
    let stats = overview.statistics.unwrap();
    assert_eq!(stats.total_dropped(), 0);
    let layout = overview.layout.unwrap();
    assert!(layout.chunks >= 4, "one a second at least: {layout:?}");
    assert_eq!(
        layout.checksummed_chunks, layout.chunks,
        "checksums by default"
    );
}

#[test]
fn an_independent_reader_checks_the_crcs_each_checksums_choice_writes() {
    // 640×480 `bgra8` frames (1.2 MB) are hashed beside their writes; the
    // CRCs are checked by the MCAP Python library, not by our code.
    for (choice, chunk_crcs, data_section_crc) in [
        ("chunks", true, false),
        ("all", true, true),
        ("none", false, false),
    ] {
        let dir = TestDir::new();
        let out = dir.join("session.mcap");
        let _ = record_sim(
            &out,
            &[
                "--resolution",
                "640x480",
                "--mono",
                "--duration",
                "1.5",
                "--checksums",
                choice,
            ],
        );
        let checked = python()
            .arg(python_script("read_session.py"))
            .arg("crcs")
            .arg(&out)
            .run_ok();
        let checked: serde_json::Value = serde_json::from_str(&checked.stdout).unwrap();
        let chunks = checked["chunks"].as_u64().unwrap();
        assert!(chunks >= 2, "{choice}: {checked}");
        assert_eq!(
            checked["checksummed_chunks"].as_u64().unwrap() == chunks,
            chunk_crcs,
            "{choice}: {checked}"
        );
        assert_eq!(
            checked["checksummed_chunks"].as_u64().unwrap() == 0,
            !chunk_crcs,
            "{choice}: {checked}"
        );
        assert_eq!(
            checked["data_section_crc"].as_u64().unwrap() != 0,
            data_section_crc,
            "{choice}: {checked}"
        );
        let info = selfsense().arg("info").arg(&out).run_ok().stdout;
        let expected = match choice {
            "chunks" => "chunks, with checksums)",
            "all" => "chunks, with checksums, data section checksummed)",
            _ => "chunks, no chunk checksums)",
        };
        assert!(info.contains(expected), "{choice}: {info}");
    }
    // One choice at a time.
    let dir = TestDir::new();
    let refused = selfsense()
        .args([
            "record",
            "--source",
            "sim",
            "--checksums",
            "all",
            "--no-checksums",
            "-o",
        ])
        .arg(dir.join("x.mcap"))
        .run_expecting(2);
    assert!(
        refused.stderr.contains("cannot be used with"),
        "{}",
        refused.stderr
    );
    assert!(!dir.join("x.mcap").exists());
}

#[test]
fn splits_into_numbered_files() {
    let dir = TestDir::new();
    let out = dir.join("run.mcap");
    let _ = record_sim(
        &out,
        &[
            "--resolution",
            "320x180",
            "--duration",
            "3",
            "--split-duration",
            "1",
            // The other tests write through the page-cache streaming, with
            // checksums; this one the plain way, without.
            "--keep-page-cache",
            "--no-checksums",
        ],
    );
    let parts: Vec<_> = (0..3)
        .map(|i| dir.join(&format!("run_{i:04}.mcap")))
        .collect();
    let mut images = 0;
    for part in &parts {
        assert!(part.exists(), "{} missing", part.display());
        let overview = SessionOverview::scan(part).unwrap();
        assert!(overview.finished);
        let layout = overview.layout.as_ref().unwrap();
        assert!(layout.chunks >= 1, "{layout:?}");
        assert_eq!(layout.checksummed_chunks, 0, "{layout:?}");
        images += check_samples(part)[topics::LEFT_IMAGE];
    }
    assert!(images >= 44, "{images}");
    assert!(!out.exists());
}

#[test]
fn records_the_simulator_over_dds() {
    let dir = TestDir::new();
    let out = dir.join("dds.mcap");
    // The simulator waits until the recorder has matched its image and
    // joint-state writers, so nothing is published before anyone listens.
    let script = format!(
        r#"
timeout 60 "$SELFSENSE" record -o "{out}" --duration 9 --quiet > "{log}" 2>&1 &
recorder=$!
sleep 1.5
timeout 60 "$SELFSENSE" sim --scene in_lab --class mixed --duration 4 --resolution 320x180 --fps 15 --wait-for-subscribers 20 > /dev/null 2> "{sim_log}"
wait $recorder
"#,
        out = out.display(),
        log = dir.join("record.log").display(),
        sim_log = dir.join("sim.log").display()
    );
    let _ = in_private_network(&script).run_ok();
    let log = std::fs::read_to_string(dir.join("record.log")).unwrap();
    let sim_log = std::fs::read_to_string(dir.join("sim.log")).unwrap();
    assert!(sim_log.contains("subscribers matched after"), "{sim_log}");
    let counts = check_samples(&out);
    let images = counts.get(topics::LEFT_IMAGE).copied().unwrap_or(0);
    // 4 s at 15 fps, every one published after the match: all of them.
    assert_eq!(images, 60, "{counts:?}\n{log}");
    assert_eq!(counts[topics::RIGHT_IMAGE], 60, "{counts:?}\n{log}");
    // Each image pairs with its joint state (the last may find none within
    // 20 ms if the joint states end just before it).
    assert!(counts[topics::SAMPLES] >= images - 1, "{counts:?}\n{log}");
    assert_eq!(
        counts[topics::RIGHT_CAMERA_INFO],
        counts[topics::RIGHT_IMAGE]
    );
    assert!(counts[topics::GROUND_TRUTH] >= images - 1);
    let overview = SessionOverview::scan(&out).unwrap();
    assert_eq!(overview.statistics.unwrap().total_dropped(), 0, "{log}");
    assert_eq!(overview.description.unwrap().meta["source"], "ros2");
}

#[test]
fn a_simulator_that_waits_for_subscribers_says_which_are_missing() {
    // No recorder: the wait ends with an error naming the topics, not a hang.
    let out = in_private_network(
        r#""$SELFSENSE" sim --mono --resolution 320x180 --duration 1 --wait-for-subscribers 1"#,
    )
    .run_expecting(1);
    assert!(
        out.stderr.contains(
            "no subscriber on /zed/zed_node/left/image_rect_color, /robot/joint_states after 1 s"
        ),
        "{}",
        out.stderr
    );
    assert!(!out.stdout.contains("published"), "{}", out.stdout);
}

/// SIGKILL mid-recording, then `recover`: everything older than the flush
/// interval (1 s) plus a little slack is in the rebuilt file.
///
/// The kill is timed from the first frame on disk, not from the start of
/// the process: on a loaded machine loading the binary (libtorch included)
/// from a cold page cache has taken longer than the whole wait.
#[test]
fn sigkill_then_recover_loses_at_most_the_flush_interval() {
    for (i, kill_after) in [1.7f64, 2.9].into_iter().enumerate() {
        let dir = TestDir::new();
        let out = dir.join("killed.mcap");
        let script = format!(
            r#"
"$SELFSENSE" record --source sim --resolution 320x180 --fps 15 --duration 30 --quiet -o "{out}" > /dev/null 2>&1 &
pid=$!
# Wait for the first frame (320x180 RGB, 173 kB) to reach the file.
has_a_frame() {{ [ "$(stat -c %s "{out}" 2>/dev/null || echo 0)" -gt 200000 ]; }}
for _ in $(seq 1200); do
    has_a_frame && break
    kill -0 $pid 2>/dev/null || {{ echo "the recorder exited before writing a frame" >&2; exit 1; }}
    sleep 0.1
done
has_a_frame || {{ echo "no frame on disk after 120 s" >&2; exit 1; }}
sleep {kill_after}
date +%s%N > "{stamp}"
kill -9 $pid
wait $pid || true
"#,
            out = out.display(),
            stamp = dir.join("killed_at").display()
        );
        let _ = selfsense_tests::Cmd::new("bash")
            .args(["-c", &script])
            .env("SELFSENSE", selfsense_tests::selfsense_path())
            .run_ok();
        let killed_at: u64 = std::fs::read_to_string(dir.join("killed_at"))
            .unwrap()
            .trim()
            .parse()
            .unwrap();
        let fixed = dir.join("fixed.mcap");
        let report = selfsense()
            .arg("recover")
            .arg(&out)
            .arg("-o")
            .arg(&fixed)
            .run();
        assert!(matches!(report.code, Some(0 | 3)), "{report:?}");
        let mut reader = SessionReader::open(&fixed).unwrap();
        assert!(reader.require_description().is_ok());
        let mut last = 0;
        let mut per_channel: BTreeMap<String, Vec<u32>> = BTreeMap::new();
        for m in reader.by_ref() {
            let m = m.unwrap();
            last = last.max(m.log_time_nanos);
            per_channel
                .entry(m.channel.topic.clone())
                .or_default()
                .push(m.sequence);
        }
        assert!(last > 0, "run {i}: no message recovered: {report:?}");
        let lost_ms = (killed_at.saturating_sub(last)) as f64 / 1e6;
        assert!(
            lost_ms < 1600.0,
            "run {i}: the last recovered message is {lost_ms} ms before the kill"
        );
        for (topic, seqs) in per_channel {
            let expected: Vec<u32> = (0..seqs.len() as u32).collect();
            assert_eq!(seqs, expected, "{topic}: messages missing before the cut");
        }
    }
}

/// A tiny filesystem fills up: the recorder stops with a clear message and
/// leaves a readable file. With `--min-free-space` it stops before that,
/// with a finished file.
#[test]
fn a_full_disk_stops_cleanly_with_a_readable_file() {
    let dir = TestDir::new();
    let mount = dir.join("tiny");
    std::fs::create_dir(&mount).unwrap();
    let script = format!(
        r#"
mount -t tmpfs -o size=40m tmpfs "{mount}"
set +e
timeout 60 "$SELFSENSE" record --source sim --resolution 320x180 --fps 15 --duration 30 --quiet --min-free-space 0 -o "{mount}/full.mcap" > "{dir}/full.out" 2> "{dir}/full.err"
echo $? > "{dir}/full.rc"
cp "{mount}/full.mcap" "{dir}/full.mcap"
rm "{mount}/full.mcap"
timeout 60 "$SELFSENSE" record --source sim --resolution 320x180 --fps 15 --duration 30 --quiet --min-free-space 8MB -o "{mount}/guarded.mcap" > "{dir}/guarded.out" 2> "{dir}/guarded.err"
echo $? > "{dir}/guarded.rc"
cp "{mount}/guarded.mcap" "{dir}/guarded.mcap"
umount "{mount}"
"#,
        mount = mount.display(),
        dir = dir.path().display()
    );
    let _ = selfsense_tests::Cmd::new("/usr/bin/unshare")
        .args(["-m", "bash", "-euo", "pipefail", "-c", &script])
        .env("SELFSENSE", selfsense_tests::selfsense_path())
        .run_ok();
    let read = |name: &str| std::fs::read_to_string(dir.join(name)).unwrap();
    assert_eq!(read("full.rc").trim(), "1", "{}", read("full.err"));
    let err = read("full.err");
    assert!(
        err.contains("cut back to its last flushed chunk") && err.contains("readable"),
        "{err}"
    );
    let overview = SessionOverview::scan(&dir.join("full.mcap")).unwrap();
    assert!(
        overview.damaged.is_none(),
        "the kept part reads cleanly: {:?}",
        overview.damaged
    );
    assert!(overview.message_count > 100);
    let fixed = dir.join("full-fixed.mcap");
    let _ = selfsense()
        .arg("recover")
        .arg(dir.join("full.mcap"))
        .arg("-o")
        .arg(&fixed)
        .run_ok();

    assert_eq!(read("guarded.rc").trim(), "1", "{}", read("guarded.err"));
    assert!(
        read("guarded.err").contains("--min-free-space"),
        "{}",
        read("guarded.err")
    );
    let guarded = SessionOverview::scan(&dir.join("guarded.mcap")).unwrap();
    assert!(
        guarded.finished,
        "stopping before the disk is full leaves a finished file"
    );
}
