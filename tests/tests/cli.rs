//! Issue 2: the command line's shape, its exit codes, and `selfsense info`.

#![allow(
    clippy::unwrap_used,
    clippy::float_cmp,
    reason = "test helpers panic on purpose; exact floats are expected"
)]

use selfsense_recorder::session::ChunkCompression;
use selfsense_tests::{TestDir, fixtures, selfsense};

const SUBCOMMANDS: [&str; 15] = [
    "sim",
    "record",
    "info",
    "recover",
    "label",
    "dataset",
    "train",
    "eval",
    "saliency",
    "weights-mi",
    "experiment",
    "infer",
    "review",
    "demo",
    "bench",
];

#[test]
fn help_lists_every_subcommand_with_an_example() {
    let help = selfsense().arg("--help").run_ok().stdout;
    for name in SUBCOMMANDS {
        let line = help
            .lines()
            .find(|l| l.trim_start().starts_with(&format!("{name} ")))
            .unwrap_or_else(|| panic!("`{name}` missing from --help:\n{help}"));
        assert!(
            line.contains(&format!("`selfsense {name}")),
            "help of `{name}` does not start with an example: {line}"
        );
    }
}

/// Every subcommand rejects an unknown flag as a usage error that names
/// it: exit code 2, nothing on stdout.
#[test]
fn unknown_flags_are_usage_errors_naming_the_flag() {
    for name in SUBCOMMANDS {
        let out = selfsense().arg(name).arg("--some-flag").run();
        assert_eq!(out.code, Some(2), "`{name}`: {out:?}");
        assert!(
            out.stdout.is_empty(),
            "`{name}` printed on stdout: {}",
            out.stdout
        );
        assert!(
            out.stderr.contains("'--some-flag'"),
            "`{name}`: {}",
            out.stderr
        );
    }
}

/// `bench` refuses a measurement that cannot give a figure before it
/// starts one (a `bench record` run writes 150 GB by default).
#[test]
fn bench_refuses_zero_rounds_or_seconds_at_once() {
    for (flag, message) in [
        ("--rounds=0", "--rounds must be positive"),
        ("--seconds=0", "--seconds must be positive"),
    ] {
        let out = selfsense().args(["bench", "record", flag]).run();
        assert_eq!(out.code, Some(1), "{flag}: {out:?}");
        assert!(out.stderr.contains(message), "{flag}: {}", out.stderr);
        assert!(out.stdout.is_empty(), "{flag}: {}", out.stdout);
    }
}

#[test]
fn runs_without_ld_library_path() {
    let out = selfsense()
        .arg("--version")
        .env("LD_LIBRARY_PATH", "")
        .run_ok();
    assert!(out.stdout.contains("libtorch 2.13.0"), "{}", out.stdout);
}

#[test]
fn info_describes_a_session() {
    let dir = TestDir::new();
    let path = dir.join("session.mcap");
    let facts = fixtures::write_reference_session(&path, ChunkCompression::Zstd);
    let text = selfsense().arg("info").arg(&path).run_ok().stdout;
    for expected in [
        "finished, zstd",
        "chunks, with checksums",
        "scene front_computers",
        "class self",
        "fixture: known pattern",
        "meta:      fixture=reference",
        "/robot/joint_states",
        "sensor_msgs/msg/JointState",
        "samples:   10 synchronised; skew p50 0.00 ms",
    ] {
        assert!(text.contains(expected), "missing {expected:?} in\n{text}");
    }

    let json = selfsense()
        .arg("info")
        .arg(&path)
        .arg("--json")
        .run_ok()
        .stdout;
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(v["sample_count"], facts.samples);
    assert_eq!(v["skew"]["max_nanos"], 1_000);
    assert_eq!(
        v["description"]["session_id"],
        facts.description.session_id.as_str()
    );
    let joints = v["channels"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["topic"] == "/robot/joint_states")
        .unwrap();
    assert_eq!(joints["count"], facts.joint_states + facts.gripper_states);
    let rate = joints["rate_hz"].as_f64().unwrap();
    assert!(
        (115.0..125.0).contains(&rate),
        "100 Hz plus 20 gripper messages: {rate}"
    );
}

#[test]
fn info_on_a_missing_or_foreign_file_says_what_to_do() {
    let dir = TestDir::new();
    let out = selfsense()
        .arg("info")
        .arg(dir.join("nope.mcap"))
        .run_expecting(1);
    assert!(
        out.stderr.contains("nope.mcap") && out.stderr.contains("opening"),
        "{}",
        out.stderr
    );
    let junk = dir.join("junk.mcap");
    std::fs::write(&junk, b"not an mcap file at all").unwrap();
    let out = selfsense().arg("info").arg(&junk).run_expecting(1);
    assert!(
        out.stderr.contains("junk.mcap") && out.stderr.contains("recover"),
        "{}",
        out.stderr
    );
}
