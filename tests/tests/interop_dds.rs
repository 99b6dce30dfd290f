//! An independent DDS implementation (Eclipse Cyclone DDS, from
//! Python) publishes with ROS 2's wire type names; the recorder records it.

#![allow(
    clippy::unwrap_used,
    clippy::float_cmp,
    reason = "test helpers panic on purpose; exact floats are expected"
)]

use selfsense_recorder::ros2msg::{Image, JointState};
use selfsense_recorder::session::{SessionOverview, SessionReader};
use selfsense_recorder::topics;
use selfsense_tests::{TestDir, in_private_network, python_script};
use serde_json::Value;

/// The project's Python (with `cyclonedds`), as `scripts/env.sh` exports it.
fn venv_python() -> String {
    std::env::var("SELFSENSE_PYTHON").unwrap_or_else(|_| {
        selfsense_tests::workspace_root()
            .join(".venv/bin/python")
            .display()
            .to_string()
    })
}

#[test]
fn cyclone_dds_publisher_is_recorded() {
    let dir = TestDir::new();
    let out = dir.join("cyclone.mcap");
    let python = venv_python();
    let script = format!(
        r#"
ip link set lo multicast on
timeout 60 "$SELFSENSE" record -o "{out}" --image-topic /zed/zed_node/left/image_rect_color --duration 12 --quiet > "{dir}/record.log" 2>&1 &
recorder=$!
sleep 1
timeout 60 "{python}" "{publisher}" 200 20 > "{dir}/sent.json"
wait $recorder
"#,
        out = out.display(),
        dir = dir.path().display(),
        publisher = python_script("cyclone_publish.py").display(),
    );
    let _ = in_private_network(&script).run_ok();
    let sent: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("sent.json")).unwrap()).unwrap();
    let log = std::fs::read_to_string(dir.join("record.log")).unwrap();

    let mut reader = SessionReader::open(&out).unwrap();
    let (mut joints, mut images) = (Vec::new(), Vec::new());
    for m in reader.by_ref() {
        let m = m.unwrap();
        match m.channel.topic.as_str() {
            topics::JOINT_STATES => joints.push(m.decode::<JointState>().unwrap()),
            topics::LEFT_IMAGE => images.push(m.decode::<Image>().unwrap()),
            _ => {}
        }
    }
    let sent_joints = sent["joints"].as_array().unwrap();
    assert_eq!(
        joints.len(),
        sent_joints.len(),
        "every valid joint state recorded\n{log}"
    );
    for (got, want) in joints.iter().zip(sent_joints) {
        assert_eq!(got.header.stamp.as_nanos(), want["stamp"].as_u64().unwrap());
        assert_eq!(got.name.len(), 17);
        for (j, p) in want["position"].as_array().unwrap().iter().enumerate() {
            assert!(
                (got.position[j] - p.as_f64().unwrap()).abs() < 1e-15,
                "JSON carries the value to the last digit"
            );
        }
    }
    let sent_images = sent["images"].as_array().unwrap();
    assert_eq!(images.len(), sent_images.len(), "{log}");
    for (got, want) in images.iter().zip(sent_images) {
        assert_eq!(
            (got.width, got.height, got.encoding.as_str()),
            (64, 48, "bgra8")
        );
        let first: Vec<u8> = want["first"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap() as u8)
            .collect();
        assert_eq!(&got.data[..8], &first[..]);
        assert_eq!(got.data.len(), 64 * 48 * 4);
    }
    let overview = SessionOverview::scan(&out).unwrap();
    let stats = overview.statistics.unwrap();
    assert_eq!(
        stats.topics[topics::JOINT_STATES].malformed,
        3,
        "mismatched arrays, NaN and a truncated payload are counted, not written\n{log}"
    );
    assert_eq!(
        overview.sample_count,
        images.len() as u64,
        "each image paired with a joint state"
    );
}

/// The network goes down for half a second while a best-effort publisher
/// sends at 100 Hz: those messages never arrive. The recorder says so: what
/// it did not receive is counted from the gaps in the publisher's sequence
/// numbers, and received + lost is exactly what was published.
#[test]
fn messages_that_never_arrive_are_counted_as_lost() {
    let dir = TestDir::new();
    let out = dir.join("burst.mcap");
    let python = venv_python();
    let script = format!(
        r#"
ip link set lo multicast on
timeout 90 "$SELFSENSE" record -o "{out}" --best-effort > "{dir}/record.log" 2>&1 &
recorder=$!
sleep 1
timeout 60 "{python}" "{publisher}" steady 300 "{dir}/publishing" > "{dir}/sent.json" &
python=$!
for i in $(seq 1 300); do [ -f "{dir}/publishing" ] && break; sleep 0.1; done
sleep 1
ip link set lo down
sleep 0.5
ip link set lo up
wait $python
sleep 1
kill -INT $recorder
wait $recorder
"#,
        out = out.display(),
        dir = dir.path().display(),
        publisher = python_script("cyclone_publish.py").display(),
    );
    let _ = in_private_network(&script).run_ok();
    let log = std::fs::read_to_string(dir.join("record.log")).unwrap();
    let overview = SessionOverview::scan(&out).unwrap();
    let counts = overview.statistics.unwrap().topics[topics::JOINT_STATES];
    assert!(
        (20..=80).contains(&counts.lost),
        "about 50 messages were sent while the network was down: {counts:?}\n{log}"
    );
    assert_eq!(
        counts.received + counts.lost,
        300,
        "received and lost account for every published message\n{log}"
    );
    assert!(
        log.contains("published but never received") && log.contains("warning:"),
        "the summary says what was lost and what to do\n{log}"
    );
}

/// Images whose declared sizes lie (a terabyte of rows with no data, the
/// largest sizes a uint32 holds, no pixels at all) from another DDS
/// implementation: counted as malformed, while the recording goes on,
/// every good image is kept and the file is finished.
#[test]
fn hostile_images_over_dds_are_counted_not_fatal() {
    let dir = TestDir::new();
    let out = dir.join("hostile.mcap");
    let python = venv_python();
    let script = format!(
        r#"
ip link set lo multicast on
timeout 60 "$SELFSENSE" record -o "{out}" --image-topic /zed/zed_node/left/image_rect_color --duration 10 --quiet > "{dir}/record.log" 2>&1 &
recorder=$!
sleep 1
timeout 60 "{python}" "{publisher}" hostile 12 > "{dir}/sent.json"
wait $recorder
echo "record exit $?" >> "{dir}/record.log"
"#,
        out = out.display(),
        dir = dir.path().display(),
        publisher = python_script("cyclone_publish.py").display(),
    );
    let _ = in_private_network(&script).run_ok();
    let log = std::fs::read_to_string(dir.join("record.log")).unwrap();
    assert!(log.contains("record exit 0"), "{log}");
    let sent: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("sent.json")).unwrap()).unwrap();
    let overview = SessionOverview::scan(&out).unwrap();
    assert!(overview.finished, "the file has its summary\n{log}");
    let stats = overview.statistics.unwrap();
    assert_eq!(
        stats.topics[topics::LEFT_IMAGE].malformed,
        sent["hostile"].as_u64().unwrap(),
        "{log}"
    );
    let images: Vec<Image> = SessionReader::open(&out)
        .unwrap()
        .map(Result::unwrap)
        .filter(|m| m.channel.topic == topics::LEFT_IMAGE)
        .map(|m| m.decode::<Image>().unwrap())
        .collect();
    assert_eq!(
        images.len(),
        sent["images"].as_array().unwrap().len(),
        "{log}"
    );
    for image in &images {
        image.validate().unwrap();
    }
}
