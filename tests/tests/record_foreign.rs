//! `record --topic`, `--all` and `--exclude`: topics of types selfsense does
//! not decode, published by an independent DDS implementation (Eclipse
//! Cyclone DDS, from Python) inside a private network namespace, are stored
//! as they came and read back by the `mcap` and `mcap-ros2-support`
//! packages byte for byte.

#![allow(
    clippy::unwrap_used,
    clippy::float_cmp,
    reason = "test helpers panic on purpose; exact floats are expected"
)]

use selfsense_tests::{TestDir, in_private_network, python, python_script, selfsense};
use serde_json::Value;

/// Records `record_args` while `cyclone_foreign.py publish 20` runs, in a
/// private network namespace; returns what was sent, what the independent
/// readers found in the file, `info --json` of it, and the recorder's log.
fn record_foreign(record_args: &str) -> (Value, Value, Value, String) {
    let dir = TestDir::new();
    let out = dir.join("foreign.mcap");
    let python_path = std::env::var("SELFSENSE_PYTHON").unwrap_or_else(|_| {
        selfsense_tests::workspace_root()
            .join(".venv/bin/python")
            .display()
            .to_string()
    });
    let script = format!(
        r#"
ip link set lo multicast on
timeout 60 "$SELFSENSE" -v record -o "{out}" {record_args} --duration 12 --quiet > "{dir}/record.log" 2>&1 &
recorder=$!
sleep 1
timeout 60 "{python_path}" "{publisher}" publish 20 > "{dir}/sent.json"
wait $recorder
echo "record exit $?" >> "{dir}/record.log"
"#,
        out = out.display(),
        dir = dir.path().display(),
        publisher = python_script("cyclone_foreign.py").display(),
    );
    let run = in_private_network(&script).run();
    let log = std::fs::read_to_string(dir.join("record.log")).unwrap_or_default();
    assert_eq!(run.code, Some(0), "{run:?}\n{log}");
    assert!(log.contains("record exit 0"), "{log}");
    let sent: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("sent.json")).unwrap()).unwrap();
    let got: Value = serde_json::from_str(
        &python()
            .arg(python_script("cyclone_foreign.py"))
            .arg("read")
            .arg(&out)
            .run_ok()
            .stdout,
    )
    .unwrap();
    let info: Value = serde_json::from_str(
        &selfsense()
            .arg("info")
            .arg(&out)
            .arg("--json")
            .run_ok()
            .stdout,
    )
    .unwrap();
    let text = selfsense().arg("info").arg(&out).run_ok().stdout;
    (sent, got, info, format!("{log}\n--- info\n{text}"))
}

/// Every message of `topic` was stored with the bytes the publisher
/// serialised: the same encapsulation kind and the same CDR behind it.
/// Cyclone DDS pads what it sends to a multiple of 4 bytes (and says how
/// much in the encapsulation's option bytes, which `RustDDS` does not pass
/// on), so the stored payload may end in up to 3 zero bytes more than
/// Python's own serialisation; CDR readers stop at the message's end.
fn assert_byte_equal(sent: &Value, got: &Value, topic: &str, log: &str) {
    let sent: Vec<&str> = sent["sent"][topic]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    let stored: Vec<&str> = got["channels"][topic]["messages"]
        .as_array()
        .unwrap_or_else(|| panic!("{topic} was not recorded\n{log}"))
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(stored.len(), sent.len(), "{topic}: every message\n{log}");
    for (n, (stored, sent)) in stored.iter().zip(&sent).enumerate() {
        // The encapsulation kind (2 bytes), then, after the 2 option bytes
        // RustDDS does not pass on, the payload itself.
        assert_eq!(&stored[..4], &sent[..4], "{topic} #{n}");
        let (stored, sent) = (&stored[8..], &sent[8..]);
        let padding = stored.strip_prefix(sent).unwrap_or_else(|| {
            panic!("{topic} #{n}: payload differs\nstored {stored}\nsent   {sent}")
        });
        assert!(
            padding.len() < 8 && padding.bytes().all(|b| b == b'0') && stored.len() % 8 == 0,
            "{topic} #{n}: only alignment padding may follow: {padding:?}"
        );
    }
}

fn channel<'a>(info: &'a Value, topic: &str) -> &'a Value {
    info["channels"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["topic"] == topic)
        .unwrap_or_else(|| panic!("no {topic} in {info}"))
}

/// Named topics of unknown types (`std_msgs/String`, `geometry_msgs/PoseStamped`)
/// and of a known type on a topic not recorded by default: stored byte-equal,
/// under their ROS type names; the known type with selfsense's definition
/// (decoded by mcap-ros2-support, publish time = header stamp), the unknown
/// ones without a definition, which `info` says.
#[test]
fn named_topics_of_any_type_are_stored_as_they_came() {
    let (sent, got, info, log) =
        record_foreign("--topic /chatter --topic /robot/pose --topic /arm/joint_states");
    for topic in ["/chatter", "/robot/pose", "/arm/joint_states"] {
        assert_byte_equal(&sent, &got, topic, &log);
        assert_eq!(got["channels"][topic]["message_encoding"], "cdr");
    }
    assert!(
        got["channels"].get("/excluded/noise").is_none(),
        "not asked for\n{log}"
    );
    let chatter = &got["channels"]["/chatter"];
    assert_eq!(chatter["schema"], "std_msgs/msg/String");
    assert_eq!(chatter["schema_encoding"], "");
    assert_eq!(chatter["definition_len"], 0);
    assert_eq!(
        got["channels"]["/robot/pose"]["schema"],
        "geometry_msgs/msg/PoseStamped"
    );
    assert_eq!(
        chatter["publish_times"], chatter["log_times"],
        "no header: publish time = receive time"
    );

    let arm = &got["channels"]["/arm/joint_states"];
    assert_eq!(arm["schema"], "sensor_msgs/msg/JointState");
    assert_eq!(arm["schema_encoding"], "ros2msg");
    assert_eq!(arm["publish_times"], sent["stamps"]["/arm/joint_states"]);
    let decoded = got["decoded_joint_states"].as_array().unwrap();
    assert_eq!(decoded.len(), 20, "{log}");
    for (k, m) in decoded.iter().enumerate() {
        assert_eq!(m["name"], serde_json::json!(["a", "b"]));
        assert_eq!(m["position"][0].as_f64().unwrap(), 0.25 * k as f64);
        assert_eq!(m["effort"][1].as_f64().unwrap(), 1e-300);
    }

    assert_eq!(channel(&info, "/chatter")["has_definition"], false);
    assert_eq!(channel(&info, "/arm/joint_states")["has_definition"], true);
    assert_eq!(channel(&info, "/chatter")["count"], 20);
    assert!(
        log.contains("std_msgs/msg/String *") && log.contains("no message definition stored"),
        "info marks the topics stored without a definition\n{log}"
    );
    let stats = &info["statistics"]["topics"]["/chatter"];
    assert_eq!(stats["malformed"], 0, "{log}");
    assert_eq!(stats["dropped"], 0, "{log}");
}

/// `--all` records every discovered topic; `--exclude` leaves out those it
/// matches.
#[test]
fn all_topics_are_recorded_but_the_excluded() {
    let (sent, got, _info, log) = record_foreign("--all --exclude ^/excluded/");
    for topic in ["/chatter", "/robot/pose", "/arm/joint_states"] {
        assert_byte_equal(&sent, &got, topic, &log);
    }
    assert_eq!(
        sent["sent"]["/excluded/noise"].as_array().unwrap().len(),
        20,
        "it was published"
    );
    assert!(
        got["channels"].get("/excluded/noise").is_none(),
        "excluded, yet recorded\n{log}"
    );
}

/// `--exclude` without `--topic` or `--all` has nothing to filter: a usage
/// error, as is a pattern that is not a regular expression.
#[test]
fn exclude_needs_topics_and_a_valid_pattern() {
    let dir = TestDir::new();
    let out = selfsense()
        .current_dir(dir.path())
        .args(["record", "-o", "x.mcap", "--exclude", "^/tf"])
        .run_expecting(2);
    assert!(out.stderr.contains("--exclude"), "{}", out.stderr);
    let out = selfsense()
        .current_dir(dir.path())
        .args(["record", "-o", "x.mcap", "--all", "--exclude", "(unclosed"])
        .run_expecting(2);
    assert!(
        out.stderr.contains("not a regular expression"),
        "{}",
        out.stderr
    );
    let out = selfsense()
        .current_dir(dir.path())
        .args(["record", "--source", "sim", "-o", "x.mcap", "--all"])
        .run_expecting(2);
    assert!(out.stderr.contains("--all"), "{}", out.stderr);
    assert!(!dir.join("x.mcap").exists());
}
