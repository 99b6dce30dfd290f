//! Damaged or edited checkpoints and dataset manifests are refused up
//! front, through the binary, with exit 1 (never a panic, 101, or an abort,
//! 134) and a message that names what is wrong, says what to do and ends
//! with the file; a network whose outputs are not numbers gives no accuracy;
//! training never logs a NaN, and `--resume` gets past a torn log line.
//!
//! One small dataset (with masks) and one quickly trained checkpoint are
//! built once for the whole file, in `CARGO_TARGET_TMPDIR`; every case
//! edits its own copy.

#![allow(clippy::unwrap_used, reason = "test helpers panic on purpose")]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use selfsense_tests::{Cmd, Output, TestDir, labelled_scene_sessions, selfsense};

/// What every test starts from.
struct Fixture {
    /// One recorded, labelled session.
    session: PathBuf,
    /// A 32×32 dataset built with `--masks` and case 5.
    dataset: PathBuf,
    /// A run directory (`best.*`, `last.*`, `train.jsonl`) of group 1.
    run: PathBuf,
}

/// Four steps of one epoch on group 1, on the CPU.
const QUICK_TRAINING: [&str; 7] = [
    "--group",
    "1",
    "--batch-size",
    "16",
    "--max-steps",
    "4",
    "--cpu",
];

fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let root = Path::new(env!("CARGO_TARGET_TMPDIR")).join("model-inputs");
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).unwrap();
        // Built in a test directory, then moved where it outlives it.
        let dir = TestDir::new();
        let sessions = labelled_scene_sessions(&dir, "160x90", "8");
        let dataset = root.join("dataset");
        let _ = selfsense()
            .arg("dataset")
            .args(&sessions)
            .args(["--size", "32", "--case5", "--masks", "-o"])
            .arg(&dataset)
            .run_ok();
        let run = root.join("run");
        let _ = selfsense()
            .arg("train")
            .arg(&dataset)
            .args(QUICK_TRAINING)
            .args(["--epochs", "1", "-o"])
            .arg(&run)
            .run_ok();
        let session = root.join("session.mcap");
        std::fs::copy(&sessions[0], &session).unwrap();
        let sidecar = selfsense_labeler::store::sidecar_path;
        std::fs::copy(sidecar(&sessions[0]), sidecar(&session)).unwrap();
        Fixture {
            session,
            dataset,
            run,
        }
    })
}

/// A copy of directory `from` (flat) at `to`.
fn copy_dir(from: &Path, to: &Path) -> PathBuf {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        if entry.file_type().unwrap().is_file() {
            std::fs::copy(entry.path(), to.join(entry.file_name())).unwrap();
        }
    }
    to.to_owned()
}

fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

fn write_json(path: &Path, value: &serde_json::Value) {
    std::fs::write(path, serde_json::to_vec_pretty(value).unwrap()).unwrap();
}

/// A safetensors file, read and written here without our loader: a
/// little-endian header length, the JSON header, then the tensors' bytes.
struct Weights {
    /// Name → (dtype, shape, bytes).
    tensors: BTreeMap<String, (String, Vec<u64>, Vec<u8>)>,
}

impl Weights {
    fn read(path: &Path) -> Self {
        let bytes = std::fs::read(path).unwrap();
        let len = usize::try_from(u64::from_le_bytes(bytes[..8].try_into().unwrap())).unwrap();
        let header: BTreeMap<String, serde_json::Value> =
            serde_json::from_slice(&bytes[8..8 + len]).unwrap();
        let data = &bytes[8 + len..];
        let tensors = header
            .into_iter()
            .filter(|(name, _)| name != "__metadata__")
            .map(|(name, t)| {
                let offset =
                    |k: usize| usize::try_from(t["data_offsets"][k].as_u64().unwrap()).unwrap();
                let shape = t["shape"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|d| d.as_u64().unwrap())
                    .collect();
                let dtype = t["dtype"].as_str().unwrap().to_owned();
                (name, (dtype, shape, data[offset(0)..offset(1)].to_vec()))
            })
            .collect();
        Self { tensors }
    }

    fn write(&self, path: &Path) {
        let mut header = serde_json::Map::new();
        let mut data = Vec::new();
        for (name, (dtype, shape, bytes)) in &self.tensors {
            let start = data.len();
            data.extend_from_slice(bytes);
            header.insert(
                name.clone(),
                serde_json::json!({"dtype": dtype, "shape": shape, "data_offsets": [start, data.len()]}),
            );
        }
        let header = serde_json::to_vec(&header).unwrap();
        let mut out = (header.len() as u64).to_le_bytes().to_vec();
        out.extend_from_slice(&header);
        out.extend_from_slice(&data);
        std::fs::write(path, out).unwrap();
    }

    /// Sets `name` to `shape`, every value `value` (F32).
    fn set(&mut self, name: &str, shape: &[u64], value: f32) {
        let n = shape.iter().product::<u64>() as usize;
        let bytes = value.to_le_bytes().repeat(n);
        self.tensors
            .insert(name.to_owned(), ("F32".to_owned(), shape.to_vec(), bytes));
    }

    fn shape(&self, name: &str) -> Vec<u64> {
        self.tensors[name].1.clone()
    }
}

/// A change to a weights file.
type WeightsEdit = Box<dyn FnOnce(&mut Weights)>;

/// A change to a JSON file.
type JsonEdit = Box<dyn FnOnce(&mut serde_json::Value)>;

/// A copy of the fixture's checkpoint (`best.*` of its run) in `dir`,
/// changed by `weights` and `info`; returns its run directory.
fn damaged_checkpoint(
    dir: &TestDir,
    name: &str,
    weights: impl FnOnce(&mut Weights),
    info: impl FnOnce(&mut serde_json::Value),
) -> PathBuf {
    let run = dir.join(name);
    std::fs::create_dir_all(&run).unwrap();
    let from = &fixture().run;
    let mut w = Weights::read(&from.join("best.safetensors"));
    weights(&mut w);
    w.write(&run.join("best.safetensors"));
    let mut json = read_json(&from.join("best.json"));
    info(&mut json);
    write_json(&run.join("best.json"), &json);
    run
}

/// `selfsense eval` of `model` on `dataset`, expected to fail with exit 1.
fn eval_refused(dir: &TestDir, model: &Path, dataset: &Path, extra: &[&str]) -> Output {
    selfsense()
        .arg("eval")
        .arg(dataset)
        .arg("--model")
        .arg(model)
        .args(["--cpu", "-o"])
        .arg(dir.join("eval-out"))
        .args(extra)
        .run_expecting(1)
}

/// The last line of stderr, the error (`error: …`).
fn error_line(out: &Output) -> &str {
    out.stderr.trim_end().lines().last().unwrap_or_default()
}

#[test]
fn damaged_weights_are_refused_naming_the_tensor_with_exit_1() {
    let dir = TestDir::new();
    let dataset = &fixture().dataset;
    let cases: Vec<(&str, WeightsEdit, &[&str])> = vec![
        (
            "broadcastable shapes",
            Box::new(|w| {
                w.set("fc2.weight", &[1, 32], 0.1);
                w.set("conv1.weight", &[1], 0.1);
            }),
            &[
                "fc2.weight has shape [1, 32], and it must be [2, 32]",
                "conv1.weight has shape [1], and it must be [64, 3, 7, 7]",
                "retrain or re-export",
            ],
        ),
        (
            "an F64 tensor",
            Box::new(|w| {
                let (dtype, _, bytes) = w.tensors.get_mut("fc2.bias").unwrap();
                *dtype = "F64".to_owned();
                *bytes = bytes
                    .chunks_exact(4)
                    .flat_map(|b| {
                        f64::from(f32::from_le_bytes(b.try_into().unwrap())).to_le_bytes()
                    })
                    .collect();
            }),
            &["fc2.bias is F64, and the network's tensors are F32"],
        ),
        (
            "NaN weights",
            Box::new(|w| {
                let shape = w.shape("fc2.weight");
                w.set("fc2.weight", &shape, f32::NAN);
            }),
            &["fc2.weight holds 64 NaN or infinite value(s) of 64"],
        ),
        (
            "a missing and an unexpected tensor",
            Box::new(|w| {
                w.tensors.remove("fc0.bias");
                w.set("fc3.weight", &[2, 2], 0.0);
            }),
            &[
                "1 tensor(s) missing (fc0.bias)",
                "1 unexpected tensor(s) (fc3.weight)",
            ],
        ),
    ];
    for (what, edit, expected) in cases {
        let run = damaged_checkpoint(&dir, &what.replace(' ', "-"), edit, |_| {});
        let out = eval_refused(&dir, &run, dataset, &[]);
        let err = error_line(&out);
        for needle in expected {
            assert!(
                err.contains(needle),
                "{what}: {needle:?} not in\n{}",
                out.stderr
            );
        }
        assert!(err.ends_with("best.safetensors"), "{what}: {}", out.stderr);
        assert!(
            !out.stderr.contains("frame #") && out.stderr.lines().count() < 4,
            "{what}: no C++ stack trace\n{}",
            out.stderr
        );
    }
}

#[test]
fn description_fields_out_of_range_are_refused_naming_the_field_with_exit_1() {
    let dir = TestDir::new();
    let f = fixture();
    let cases: Vec<(&str, JsonEdit, &str)> = vec![
        (
            "empty proprio_mean",
            Box::new(|v| v["proprio_mean"] = serde_json::json!([])),
            "proprio_mean has 0 values, and the network takes 51",
        ),
        (
            "zero proprio_std",
            Box::new(|v| v["proprio_std"] = serde_json::json!(vec![0.0; 51])),
            "proprio_std[0] is 0, below 0.001",
        ),
        (
            "image_size 60000",
            Box::new(|v| v["image_size"] = 60_000.into()),
            "image_size is 60000, outside 16 to 1024",
        ),
        (
            "image_size 0",
            Box::new(|v| v["image_size"] = 0.into()),
            "image_size is 0, outside 16 to 1024",
        ),
    ];
    for (what, edit, expected) in cases {
        let run = damaged_checkpoint(&dir, &what.replace(' ', "-"), |_| {}, edit);
        let out = eval_refused(&dir, &run, &f.dataset, &[]);
        let err = error_line(&out);
        assert!(
            err.contains(expected)
                && err.contains("retrain or re-export")
                && err.ends_with("best.json"),
            "{what}: {}",
            out.stderr
        );
        // Live inference loads the same way (it aborted on 60000 and
        // panicked on an empty mean).
        let out = selfsense()
            .args(["infer", "--source", "mcap"])
            .arg(&f.session)
            .args([
                "--max-samples",
                "1",
                "--as-fast-as-possible",
                "--viewer",
                "none",
                "--predictions",
            ])
            .arg(dir.join("predictions.ndjson"))
            .arg("--model")
            .arg(&run)
            .run_expecting(1);
        assert!(
            error_line(&out).contains(expected),
            "{what}: {}",
            out.stderr
        );
    }
}

#[test]
fn a_network_whose_outputs_overflow_gives_no_accuracy_and_exit_1() {
    let dir = TestDir::new();
    // Finite weights, so the checkpoint loads, but large enough that the
    // logits overflow to infinity and the probabilities are NaN.
    let run = damaged_checkpoint(
        &dir,
        "overflowing",
        |w| {
            w.set("fc1.bias", &w.shape("fc1.bias"), 1000.0);
            w.set("fc2.weight", &w.shape("fc2.weight"), 3e38);
        },
        |_| {},
    );
    let out = eval_refused(&dir, &run, &fixture().dataset, &[]);
    assert!(
        error_line(&out).contains("predictions are NaN or infinite")
            && error_line(&out).contains("no accuracy"),
        "{}",
        out.stderr
    );
    assert!(
        !out.stdout.contains("accuracy") && !dir.join("eval-out").join("eval.json").exists(),
        "no report: {}",
        out.stdout
    );
}

/// A copy of the fixture's dataset with its manifest changed by `edit`.
fn damaged_dataset(
    dir: &TestDir,
    name: &str,
    edit: impl FnOnce(&mut serde_json::Value),
) -> PathBuf {
    let dataset = copy_dir(&fixture().dataset, &dir.join(name));
    let manifest = dataset.join("manifest.json");
    let mut json = read_json(&manifest);
    edit(&mut json);
    write_json(&manifest, &json);
    dataset
}

fn assert_rebuild(what: &str, out: &Output, expected: &str) {
    let err = error_line(out);
    assert!(
        err.contains(expected)
            && err.contains("rebuild the dataset with `selfsense dataset`")
            && err.ends_with("manifest.json"),
        "{what}: {expected:?} not in\n{}",
        out.stderr
    );
}

#[test]
fn manifest_indices_past_the_end_are_refused_at_open_with_exit_1() {
    let dir = TestDir::new();
    let f = fixture();
    let manifest = read_json(&f.dataset.join("manifest.json"));
    let samples = manifest["samples"].as_array().unwrap().len();
    let items = manifest["items"].as_array().unwrap().len();
    let test_item = manifest["groups"][0]["test"][0].as_u64().unwrap() as usize;
    let train_item = manifest["groups"][0]["train"][0].as_u64().unwrap() as usize;
    let bound =
        |what: &str, n: usize| format!("but the dataset has only {n} {what}s (0 to {})", n - 1);

    let image = damaged_dataset(&dir, "image", |m| {
        m["items"][test_item]["image"] = (samples + 5).into();
    });
    let out = eval_refused(&dir, &f.run, &image, &[]);
    assert_rebuild(
        "a test item's image",
        &out,
        &format!(
            "item {test_item}'s image is sample {}, {}",
            samples + 5,
            bound("sample", samples)
        ),
    );

    let proprio = damaged_dataset(&dir, "proprio", |m| {
        m["items"][test_item]["proprio"] = samples.into();
    });
    let out = eval_refused(&dir, &f.run, &proprio, &[]);
    assert_rebuild(
        "a test item's proprioception",
        &out,
        &format!(
            "item {test_item}'s proprio is sample {samples}, {}",
            bound("sample", samples)
        ),
    );

    let validation = damaged_dataset(&dir, "validation", |m| {
        m["groups"][0]["validation"][0] = 999_999.into();
    });
    let expected = format!(
        "group 1's validation split lists item 999999, {}",
        bound("item", items)
    );
    let out = eval_refused(
        &dir,
        &f.run,
        &validation,
        &["--adapt-bn", "--split", "validation"],
    );
    assert_rebuild("a validation index, eval --adapt-bn", &out, &expected);
    let out = selfsense()
        .arg("train")
        .arg(&validation)
        .args(QUICK_TRAINING)
        .args(["--epochs", "1", "-o"])
        .arg(dir.join("refused-validation"))
        .run_expecting(1);
    assert_rebuild("a validation index, train", &out, &expected);

    let pasted = damaged_dataset(&dir, "pasted", |m| {
        m["items"][train_item]["image"] = (samples + 5).into();
    });
    let out = selfsense()
        .arg("train")
        .arg(&pasted)
        .args(QUICK_TRAINING)
        .args(["--epochs", "1", "--paste", "0.5", "-o"])
        .arg(dir.join("refused-paste"))
        .run_expecting(1);
    assert_rebuild(
        "a training item's image, train --paste",
        &out,
        &format!("item {train_item}'s image is sample {}", samples + 5),
    );
    assert!(!dir.join("refused-paste").join("train.jsonl").exists());

    let session = damaged_dataset(&dir, "session", |m| m["samples"][3]["session"] = 99.into());
    let out = eval_refused(&dir, &f.run, &session, &[]);
    assert_rebuild("a sample's session", &out, "sample 3's session is 99");

    let case = damaged_dataset(&dir, "case", |m| m["items"][7]["case"] = 200.into());
    let out = eval_refused(&dir, &f.run, &case, &[]);
    assert_rebuild(
        "an item's case",
        &out,
        "item 7's case is 200, and cases are 0 to 5",
    );
}

#[test]
fn another_manifest_format_is_refused_with_exit_1() {
    let dir = TestDir::new();
    let f = fixture();
    let dataset = damaged_dataset(&dir, "format", |m| m["format"] = 999.into());
    let expected = "the manifest's format is 999, and this selfsense reads format 1";
    let out = eval_refused(&dir, &f.run, &dataset, &[]);
    assert_rebuild("eval", &out, expected);
    let out = selfsense()
        .arg("train")
        .arg(&dataset)
        .args(QUICK_TRAINING)
        .args(["--epochs", "1", "-o"])
        .arg(dir.join("refused"))
        .run_expecting(1);
    assert_rebuild("train", &out, expected);
}

#[test]
fn resume_ignores_a_torn_last_log_line_and_says_so() {
    let dir = TestDir::new();
    let f = fixture();
    let run = copy_dir(&f.run, &dir.join("run"));
    let log = run.join("train.jsonl");
    let whole = std::fs::read_to_string(&log).unwrap();
    assert_eq!(whole.lines().count(), 1);
    // What a crash in the middle of writing epoch 2's line leaves.
    std::fs::write(&log, format!("{whole}{{\"epoch\":2,\"train_lo")).unwrap();
    let out = selfsense()
        .arg("train")
        .arg(&f.dataset)
        .args(QUICK_TRAINING)
        .args(["--epochs", "2", "--resume", "-o"])
        .arg(&run)
        .run_ok();
    assert!(
        out.stderr.contains("warning: line 2 of the training log")
            && out.stderr.contains("cut off"),
        "{}",
        out.stderr
    );
    let text = std::fs::read_to_string(&log).unwrap();
    let epochs: Vec<u64> = text
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["epoch"]
                .as_u64()
                .unwrap()
        })
        .collect();
    assert_eq!(epochs, [1, 2], "{text}");
    assert!(!text.contains("null"), "{text}");
}

#[test]
fn a_diverging_loss_stops_training_with_exit_1_and_logs_no_null() {
    let dir = TestDir::new();
    let run = dir.join("diverged");
    let out = selfsense()
        .arg("train")
        .arg(&fixture().dataset)
        .args(QUICK_TRAINING)
        .args(["--epochs", "2", "--lr", "1e30", "-o"])
        .arg(&run)
        .run_expecting(1);
    // The loss of the step after the first is NaN (or, should a step
    // overflow only the validation pass, its predictions are).
    let err = error_line(&out);
    assert!(
        (err.contains("training diverged") && err.contains("--lr"))
            || err.contains("predictions are NaN or infinite"),
        "{}",
        out.stderr
    );
    if let Ok(text) = std::fs::read_to_string(run.join("train.jsonl")) {
        assert!(!text.contains("null"), "{text}");
    }
    // Nothing of a run diverged in its first epoch is kept, so the same
    // directory takes the retry.
    let _ = selfsense()
        .arg("train")
        .arg(&fixture().dataset)
        .args(QUICK_TRAINING)
        .args(["--epochs", "1", "-o"])
        .arg(&run)
        .run_ok();
}

/// Writes `from` again into `to`, every message as it was but image
/// `bad` of the left camera, which gets no pixels (width and step 0).
fn with_a_bad_frame(from: &Path, to: &Path, bad: u32) {
    use selfsense_recorder::ros2msg::{
        CameraInfo, GroundTruth, Image, JointState, RosMessage, SyncedSample,
    };
    use selfsense_recorder::session::{SessionReader, SessionWriter, WriterOptions};
    let mut reader = SessionReader::open(from).unwrap();
    let description = reader.require_description().unwrap().clone();
    let mut writer = SessionWriter::create(to, &description, &WriterOptions::default()).unwrap();
    for message in reader.by_ref() {
        let m = message.unwrap();
        let (topic, log, stamp) = (
            m.channel.topic.clone(),
            m.log_time_nanos,
            m.publish_time_nanos,
        );
        let payload = &m.payload;
        let _ = match m.channel.schema_name.as_str() {
            Image::TYPE_NAME
                if topic == selfsense_recorder::topics::LEFT_IMAGE && m.sequence == bad =>
            {
                let mut image: Image = m.decode().unwrap();
                image.width = 0;
                image.step = 0;
                writer.write(&topic, &image, log)
            }
            Image::TYPE_NAME => writer.write_cdr::<Image>(&topic, payload, log, stamp),
            CameraInfo::TYPE_NAME => writer.write_cdr::<CameraInfo>(&topic, payload, log, stamp),
            JointState::TYPE_NAME => writer.write_cdr::<JointState>(&topic, payload, log, stamp),
            SyncedSample::TYPE_NAME => {
                writer.write_cdr::<SyncedSample>(&topic, payload, log, stamp)
            }
            GroundTruth::TYPE_NAME => writer.write_cdr::<GroundTruth>(&topic, payload, log, stamp),
            other => panic!("the fixture has a {other} message"),
        }
        .unwrap();
    }
    let _ = writer.finish().unwrap();
}

/// One frame with no pixels in the middle of a recording: `infer` leaves it
/// out, says so, predicts every other frame and writes them all.
#[test]
fn infer_leaves_out_a_bad_frame_and_keeps_every_prediction() {
    let f = fixture();
    let dir = TestDir::new();
    let session = dir.join("bad-frame.mcap");
    with_a_bad_frame(&f.session, &session, 5);
    let predictions = dir.join("predictions.ndjson");
    let out = selfsense()
        .args(["infer", "--source", "mcap"])
        .arg(&session)
        .args(["--as-fast-as-possible", "--viewer", "none", "--predictions"])
        .arg(&predictions)
        .arg("--model")
        .arg(&f.run)
        .run_ok();
    assert!(
        out.stderr.contains("has no pixels") && out.stderr.contains("1 frames left out"),
        "{}",
        out.stderr
    );
    let samples = selfsense_labeler::ui::index::SampleIndex::build(&session)
        .unwrap()
        .samples
        .len();
    let written = selfsense_labeler::exchange::import(&predictions).unwrap();
    assert_eq!(written.len(), samples - 1, "every other frame is predicted");
}

/// The highest virtual memory size (`VmPeak`, KiB) the process running
/// `cmd` reached, read from /proc while it runs; and its exit status.
fn vm_peak_kib(mut cmd: std::process::Command) -> (u64, std::process::ExitStatus) {
    let mut child = cmd
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let status_path = format!("/proc/{}/status", child.id());
    let mut peak = 0;
    loop {
        if let Ok(status) = std::fs::read_to_string(&status_path)
            && let Some(line) = status.lines().find(|l| l.starts_with("VmPeak:"))
        {
            let kib: u64 = line
                .split_whitespace()
                .nth(1)
                .and_then(|v| v.parse().ok())
                .unwrap_or(0);
            peak = peak.max(kib);
        }
        if let Some(status) = child.try_wait().unwrap() {
            return (peak, status);
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

#[test]
fn training_out_of_memory_names_the_batch_size_to_try_with_exit_1() {
    let dir = TestDir::new();
    // At 224² one image's activations take tens of MB, so a batch of 128
    // needs gigabytes.
    let sessions = labelled_scene_sessions(&dir, "160x90", "8");
    let dataset = dir.join("dataset");
    let _ = selfsense()
        .arg("dataset")
        .args(&sessions)
        .args(["--size", "224", "-o"])
        .arg(&dataset)
        .run_ok();
    let binary = selfsense_tests::selfsense_path();
    let train = |batch: &str, run: &str| -> Vec<std::ffi::OsString> {
        let mut args: Vec<std::ffi::OsString> = vec!["train".into(), dataset.clone().into()];
        for a in [
            "--group",
            "1",
            "--epochs",
            "1",
            "--batch-size",
            batch,
            "--max-steps",
            "1",
            "--cpu",
            "-o",
        ] {
            args.push(a.into());
        }
        args.push(dir.join(run).into());
        args
    };
    // One step of two items shows what the process maps besides a big
    // batch (one malloc arena, so threads do not reserve heaps of their own).
    let mut small = std::process::Command::new(&binary);
    let _ = small.args(train("2", "small")).env("MALLOC_ARENA_MAX", "1");
    let (peak, status) = vm_peak_kib(small);
    assert!(
        status.success() && peak > 0,
        "{status:?}, VmPeak {peak} KiB"
    );
    // 512 MiB over that: far less than a batch of 128 needs.
    let limit = peak + 512 * 1024;
    let out = Cmd::new("sh")
        .args(["-c", "ulimit -v \"$0\" && exec \"$@\""])
        .arg(limit.to_string())
        .arg(&binary)
        .args(train("128", "big"))
        .env("MALLOC_ARENA_MAX", "1")
        .run_expecting(1);
    let err = error_line(&out);
    assert!(
        err.contains("training ran out of CPU memory at batch size 128")
            && err.contains("--batch-size 64"),
        "{}",
        out.stderr
    );
    assert!(!out.stderr.contains("panicked"), "{}", out.stderr);
    assert!(!out.stderr.contains("frame #0"), "{}", out.stderr);
    // Stopped in its first epoch, the run kept nothing: the same directory
    // takes the retry at a batch that fits.
    let _ = Cmd::new(&binary).args(train("2", "big")).run_ok();
    assert!(dir.join("big").join("best.safetensors").is_file());
}
