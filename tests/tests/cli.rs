//! The command line's shape, its exit codes, and `selfsense info`.

#![allow(
    clippy::unwrap_used,
    clippy::float_cmp,
    reason = "test helpers panic on purpose; exact floats are expected"
)]

use selfsense_recorder::session::ChunkCompression;
use std::path::Path;

use selfsense_tests::{
    Cmd, TestDir, dynamic_section, fixtures, selfsense, selfsense_path, selfsense_torch_path,
};

const SUBCOMMANDS: [&str; 17] = [
    "sim",
    "record",
    "import",
    "info",
    "recover",
    "label",
    "dataset",
    "export",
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
    for (flag, code, message) in [
        ("--rounds=0", 1, "--rounds must be positive"),
        ("--seconds=0", 2, "out of range"),
    ] {
        let out = selfsense().args(["bench", "record", flag]).run();
        assert_eq!(out.code, Some(code), "{flag}: {out:?}");
        assert!(out.stderr.contains(message), "{flag}: {}", out.stderr);
        assert!(out.stdout.is_empty(), "{flag}: {}", out.stdout);
    }
}

/// Every flag that takes seconds parses them through one rule: a negative,
/// infinite, NaN or absurd value is a usage error naming the range, never a
/// panic ("cannot convert float seconds to Duration").
#[test]
fn seconds_flags_out_of_range_are_usage_errors() {
    let dir = TestDir::new();
    let output = dir.join("never.mcap");
    let output = output.to_str().unwrap();
    let cases: [&[&str]; 10] = [
        &[
            "record",
            "--source",
            "sim",
            "-o",
            output,
            "--duration",
            "1e300",
        ],
        &[
            "record",
            "--source",
            "sim",
            "-o",
            output,
            "--split-duration",
            "1e30",
        ],
        &["record", "--source", "sim", "-o", output, "--duration=-1"],
        &[
            "record",
            "--source",
            "sim",
            "-o",
            output,
            "--duration",
            "NaN",
        ],
        &["bench", "sim", "--seconds=-1"],
        &["bench", "record", "--seconds", "inf"],
        &["sim", "--duration", "1e300"],
        &["sim", "--wait-for-subscribers", "1e30"],
        &["demo", "--headless", "--seconds", "1e300", "-o", output],
        &["sim", "--duration", "soon"],
    ];
    for args in cases {
        let out = selfsense().args(args).run();
        assert_eq!(out.code, Some(2), "{args:?}: {out:?}");
        assert!(!out.stderr.contains("panicked"), "{args:?}: {}", out.stderr);
        assert!(
            out.stderr.contains("above 0 and at most 604800")
                || out.stderr.contains("is not a number of seconds"),
            "{args:?}: {}",
            out.stderr
        );
    }
    assert!(!dir.join("never.mcap").exists());
}

/// A reader that has all it wants and closes the pipe (`selfsense info
/// --json S | head -1`) ends the command quietly with exit code 0.
#[test]
fn a_closed_stdout_ends_quietly_with_exit_0() {
    let dir = TestDir::new();
    let path = dir.join("session.mcap");
    let _facts = fixtures::write_reference_session(&path, ChunkCompression::None);
    for json in [true, false] {
        let mut command = std::process::Command::new(selfsense_tests::selfsense_path());
        command.arg("info").arg(&path);
        if json {
            command.arg("--json");
        }
        let mut child = command
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        // The reader goes away before a byte is written.
        drop(child.stdout.take());
        let out = child.wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(0), "json {json}: {stderr}");
        assert!(stderr.is_empty(), "json {json}: {stderr}");
    }
    // A reader that closes after the first line, as `head -1` does.
    let out = selfsense_tests::Cmd::new("bash")
        .args([
            "-o",
            "pipefail",
            "-c",
            r#""$SELFSENSE" info --json "$1" | head -c 1 >/dev/null; echo "exit ${PIPESTATUS[0]}""#,
            "info",
        ])
        .arg(&path)
        .env("SELFSENSE", selfsense_tests::selfsense_path())
        .run();
    assert!(out.stdout.contains("exit 0"), "{out:?}");
    assert!(!out.stderr.contains("panicked"), "{}", out.stderr);
}

/// Text from the file (description, topic names) cannot reach the terminal
/// as escape sequences: they are shown escaped.
#[test]
fn info_shows_control_characters_from_the_file_escaped() {
    use selfsense_recorder::ros2msg::{Header, JointState};
    use selfsense_recorder::session::{
        SessionClass, SessionDescription, SessionWriter, WriterOptions,
    };

    let dir = TestDir::new();
    let path = dir.join("crafted.mcap");
    let mut description = SessionDescription::new("in_lab\x1b[2J", SessionClass::SelfInView);
    "title \x1b]0;x\x07 set".clone_into(&mut description.note);
    "baxter\r\x1b[1Afake line".clone_into(&mut description.robot);
    description
        .meta
        .insert("key\x1b[31m".to_owned(), "value\u{9b}2J\u{202e}".to_owned());
    let mut writer = SessionWriter::create(&path, &description, &WriterOptions::default()).unwrap();
    let joints = JointState {
        header: Header::new(1_000, ""),
        name: vec!["j".to_owned()],
        position: vec![0.0],
        velocity: vec![0.0],
        effort: vec![0.0],
    };
    writer
        .write("/evil\x1b]0;topic\x07", &joints, 1_100)
        .unwrap();
    writer.finish().unwrap();
    let text = selfsense().arg("info").arg(&path).run_ok().stdout;
    for c in ['\x1b', '\x07', '\r', '\u{9b}', '\u{202e}'] {
        assert!(!text.contains(c), "{c:?} reached stdout:\n{text}");
    }
    for expected in [
        r"note:      title \u{1b}]0;x\u{7} set",
        r"scene in_lab\u{1b}[2J",
        r"robot baxter\u{d}\u{1b}[1Afake line",
        r"meta:      key\u{1b}[31m=value\u{9b}2J\u{202e}",
        r"/evil\u{1b}]0;topic\u{7}",
    ] {
        assert!(text.contains(expected), "missing {expected:?} in\n{text}");
    }
}

/// A file cut short is read up to the cut, and the text output says first
/// that it is damaged, why, and the `recover` command that rebuilds it.
#[test]
fn info_says_a_truncated_file_is_damaged_and_how_to_repair_it() {
    let dir = TestDir::new();
    let path = dir.join("cut.mcap");
    let _facts = fixtures::write_reference_session(&path, ChunkCompression::None);
    let len = std::fs::metadata(&path).unwrap().len();
    std::fs::OpenOptions::new()
        .write(true)
        .open(&path)
        .unwrap()
        .set_len(len * 6 / 10)
        .unwrap();
    let json: serde_json::Value = serde_json::from_str(
        &selfsense()
            .arg("info")
            .arg(&path)
            .arg("--json")
            .run_ok()
            .stdout,
    )
    .unwrap();
    let why = json["damaged"]
        .as_str()
        .expect("the overview finds the damage");
    let text = selfsense().arg("info").arg(&path).run_ok().stdout;
    let mut lines = text.lines();
    assert!(lines.next().unwrap().contains("NOT FINISHED"), "{text}");
    assert!(
        lines
            .next()
            .unwrap()
            .starts_with("DAMAGED:   reading stopped before the end"),
        "{text}"
    );
    assert!(text.contains(&format!("why: {why}")), "{text}");
    let recover = format!(
        "`selfsense recover {} -o {}`",
        path.display(),
        dir.join("cut-recovered.mcap").display()
    );
    assert!(text.contains(&recover), "missing {recover} in\n{text}");

    // A whole file says none of it.
    let whole = dir.join("whole.mcap");
    let _facts = fixtures::write_reference_session(&whole, ChunkCompression::None);
    let text = selfsense().arg("info").arg(&whole).run_ok().stdout;
    assert!(
        !text.contains("DAMAGED") && !text.contains("NOT FINISHED"),
        "{text}"
    );
}

/// `record` checks the free space before it writes anything: a disk already
/// below `--min-free-space` is refused with what to do, and no file is left.
#[test]
fn record_refuses_to_start_below_the_free_space_it_must_keep() {
    let dir = TestDir::new();
    let output = dir.join("never.mcap");
    let out = selfsense()
        .args([
            "record",
            "--source",
            "sim",
            "--quiet",
            "--min-free-space",
            "1000TB",
            "-o",
        ])
        .arg(&output)
        .run_expecting(1);
    assert!(
        out.stderr.contains("not starting") && out.stderr.contains("--min-free-space"),
        "{}",
        out.stderr
    );
    assert!(out.stderr.contains("never.mcap"), "{}", out.stderr);
    assert!(!output.exists(), "a file was started");
}

/// `bench model` runs the PyTorch baseline with the Python it is given or
/// the checkout's own `.venv`, never a `.venv/bin/python` in the current
/// directory.
#[test]
fn bench_model_never_runs_a_python_from_the_current_directory() {
    let dir = TestDir::new();
    let planted = dir.join(".venv/bin/python");
    std::fs::create_dir_all(planted.parent().unwrap()).unwrap();
    let ran = dir.join("planted-python-ran");
    std::fs::write(
        &planted,
        format!("#!/bin/sh\ntouch '{}'\nexit 1\n", ran.display()),
    )
    .unwrap();
    std::fs::set_permissions(
        &planted,
        std::os::unix::fs::PermissionsExt::from_mode(0o755),
    )
    .unwrap();
    let missing = dir.join("no-such-python");
    let out = selfsense()
        .args(["bench", "model", "--python"])
        .arg(&missing)
        .current_dir(dir.path())
        .run_expecting(1);
    assert!(
        out.stderr.contains("no Python") && out.stderr.contains("no-such-python"),
        "{}",
        out.stderr
    );
    // Nothing given: the checkout's .venv, which the suite has (a short run).
    let out = selfsense()
        .args([
            "bench",
            "model",
            "--seconds",
            "0.1",
            "--rounds",
            "1",
            "--threads",
            "1",
            "--size",
            "32",
        ])
        .env("SELFSENSE_PYTHON", "")
        .current_dir(dir.path())
        .run_ok();
    assert!(out.stdout.contains("PyTorch eager"), "{}", out.stdout);
    assert!(!ran.exists(), "the planted ./.venv/bin/python ran");
}

#[test]
fn the_model_part_runs_without_ld_library_path() {
    let out = Cmd::new(selfsense_torch_path())
        .arg("--version")
        .env("LD_LIBRARY_PATH", "")
        .run_ok();
    assert!(out.stdout.contains("libtorch 2.13.0"), "{}", out.stdout);
    // `selfsense` hands a model command to it, with the same arguments.
    let out = selfsense()
        .args(["train", "--version"])
        .env("LD_LIBRARY_PATH", "")
        .run_ok();
    assert!(out.stdout.contains("0.1.0"), "{}", out.stdout);
}

#[test]
fn selfsense_links_no_libtorch_and_has_no_runpath() {
    let dynamic = dynamic_section(&selfsense_path());
    for needle in ["RUNPATH", "RPATH", "torch", "c10"] {
        assert!(
            !dynamic.contains(needle),
            "selfsense's dynamic section names {needle}:\n{dynamic}"
        );
    }
    // The model part does link it (through the build tree's torch).
    let dynamic = dynamic_section(&selfsense_torch_path());
    assert!(dynamic.contains("libtorch_cpu.so"), "{dynamic}");
}

#[test]
fn both_executables_list_the_same_commands() {
    let commands = |out: &str| out[out.find("Commands:").expect("a command list")..].to_owned();
    let here = selfsense().arg("--help").run_ok().stdout;
    let there = Cmd::new(selfsense_torch_path())
        .arg("--help")
        .run_ok()
        .stdout;
    assert_eq!(commands(&here), commands(&there));
    for name in ["record", "dataset", "train", "infer", "bench"] {
        assert!(here.contains(&format!("\n  {name} ")), "{here}");
    }
    // A model command's own help comes from the model part.
    for args in [&["train", "--help"][..], &["help", "train"][..]] {
        let help = selfsense().args(args).run_ok().stdout;
        assert!(help.contains("--group <GROUP>"), "{args:?}: {help}");
    }
}

#[test]
fn a_missing_model_part_is_named_with_what_to_install() {
    let err = selfsense()
        .args(["train", "dataset", "-o", "run"])
        .env("SELFSENSE_TORCH", "/nonexistent/selfsense-torch")
        .run_expecting(1)
        .stderr;
    for expected in [
        "needs the model part",
        "/nonexistent/selfsense-torch",
        "cargo install --locked --path app-torch",
        "sim, record, import, info, recover, label, dataset",
    ] {
        assert!(err.contains(expected), "{expected:?} in: {err}");
    }
    // The torch-free commands do not look for it.
    let _ = selfsense()
        .arg("--help")
        .env("SELFSENSE_TORCH", "/nonexistent/selfsense-torch")
        .run_ok();
}

/// Live inference starts the model part with OpenMP's passive wait policy
/// unless the environment chose one; other commands, and a policy given,
/// are left as they are. A stand-in model part prints what it was given.
#[test]
fn live_inference_starts_the_model_part_with_passive_omp_waiting() {
    use std::os::unix::fs::PermissionsExt as _;
    let dir = TestDir::new();
    let part = dir.join("selfsense-torch");
    std::fs::write(
        &part,
        "#!/bin/sh\necho \"policy=${OMP_WAIT_POLICY-unset} spins=${GOMP_SPINCOUNT-unset} args=$*\"\n",
    )
    .unwrap();
    std::fs::set_permissions(&part, std::fs::Permissions::from_mode(0o755)).unwrap();
    let run = |args: &[&str], env: &[(&str, &str)]| {
        let mut cmd = selfsense()
            .args(args)
            .env("SELFSENSE_TORCH", &part)
            .env_remove("OMP_WAIT_POLICY")
            .env_remove("GOMP_SPINCOUNT");
        for (k, v) in env {
            cmd = cmd.env(k, v);
        }
        cmd.run_ok().stdout
    };
    for args in [
        &["infer", "--sim"][..],
        &["review", "session.mcap"],
        &["bench", "infer", "--size", "224"],
        &["bench", "--seconds", "3", "infer"],
        &["-v", "bench", "infer"],
    ] {
        let out = run(args, &[]);
        assert!(
            out.starts_with("policy=PASSIVE spins=unset"),
            "{args:?}: {out}"
        );
        assert!(out.trim_end().ends_with(&args.join(" ")), "{args:?}: {out}");
    }
    for args in [
        &["train", "dataset", "-o", "run"][..],
        &["bench", "model"],
        &["experiment", "dataset"],
    ] {
        let out = run(args, &[]);
        assert!(
            out.starts_with("policy=unset spins=unset"),
            "{args:?}: {out}"
        );
    }
    let out = run(&["infer", "--sim"], &[("OMP_WAIT_POLICY", "ACTIVE")]);
    assert!(out.starts_with("policy=ACTIVE spins=unset"), "{out}");
    let out = run(&["infer", "--sim"], &[("GOMP_SPINCOUNT", "1000")]);
    assert!(out.starts_with("policy=unset spins=1000"), "{out}");
}

/// The torch-free commands with libtorch's directory hidden under an empty
/// tmpfs in a private mount namespace: the model part cannot start there,
/// and recording, inspecting, labelling and building a dataset still work.
#[test]
fn torch_free_commands_run_with_libtorch_hidden() {
    let dynamic = dynamic_section(&selfsense_torch_path());
    let runpath = dynamic
        .lines()
        .find(|l| l.contains("RUNPATH") || l.contains("RPATH"))
        .and_then(|l| Some(l[l.find('[')? + 1..l.rfind(']')?].to_owned()))
        .expect("the model part has a RUNPATH to libtorch");
    let torch_lib = runpath
        .split(':')
        .find(|d| Path::new(d).join("libtorch_cpu.so").exists())
        .expect("libtorch's directory on the model part's RUNPATH")
        .to_owned();
    let dir = TestDir::new();
    let script = r#"
mount -t tmpfs none "$TORCH_LIB"
if "$SELFSENSE_TORCH" --version > /dev/null 2> torch.err; then
    echo "libtorch is still visible at $TORCH_LIB" >&2
    exit 1
fi
"$SELFSENSE" --help > help.out
seed=40
for scene in front_computers front_towel in_lab front_glass; do
    for class in self environment; do
        "$SELFSENSE" record --source sim --fps 15 --as-fast-as-possible --quiet --mono             --resolution 160x90 --duration 6 --scene "$scene" --class "$class"             --seed "$seed" -o "$scene-$class.mcap" > /dev/null
        "$SELFSENSE" label "$scene-$class.mcap" --auto > /dev/null
        seed=$((seed + 1))
    done
done
"$SELFSENSE" info --json in_lab-self.mcap > info.json
mkdir kept
"$SELFSENSE" recover in_lab-self.mcap -o kept/recovered.mcap > recover.out
"$SELFSENSE" dataset ./*.mcap --size 32 -o dataset > dataset.out
set +e
"$SELFSENSE" train dataset --group 1 -o run > train.out 2> train.err
echo $? > train.rc
# Copied elsewhere on its own, as onto a robot PC, it still runs.
mkdir copied
cp "$SELFSENSE" copied/selfsense
copied/selfsense info in_lab-self.mcap > copied.out 2> copied.err
echo $? > copied.rc
env -u SELFSENSE_TORCH copied/selfsense train dataset -o run2 > /dev/null 2> copied-train.err
echo $? > copied-train.rc
"#;
    let _ = Cmd::new("/usr/bin/unshare")
        .args(["-m", "bash", "-euo", "pipefail", "-c", script])
        .env("SELFSENSE", selfsense_path())
        .env("SELFSENSE_TORCH", selfsense_torch_path())
        .env("TORCH_LIB", &torch_lib)
        .current_dir(dir.path())
        .run_ok();
    let read = |name: &str| std::fs::read_to_string(dir.join(name)).unwrap();
    assert!(
        read("torch.err").contains("libtorch"),
        "{}",
        read("torch.err")
    );
    assert!(read("help.out").contains("train"));
    let info: serde_json::Value = serde_json::from_str(&read("info.json")).unwrap();
    assert!(info["sample_count"].as_u64().unwrap() > 50, "{info}");
    assert!(dir.join("kept/recovered.mcap").is_file());
    assert!(
        dir.join("dataset/manifest.json").is_file(),
        "{}",
        read("dataset.out")
    );
    // A model command there fails at the dynamic loader, and says so.
    assert_ne!(read("train.rc").trim(), "0");
    assert!(
        read("train.err").contains("libtorch"),
        "{}",
        read("train.err")
    );
    assert_eq!(read("copied.rc").trim(), "0", "{}", read("copied.err"));
    assert!(
        read("copied.out").contains("in_lab"),
        "{}",
        read("copied.out")
    );
    assert_eq!(read("copied-train.rc").trim(), "1");
    assert!(
        read("copied-train.err").contains("needs the model part"),
        "{}",
        read("copied-train.err")
    );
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

/// A usage error (exit code 2, nothing on stdout) whose message names every
/// one of `names`.
fn assert_usage_error(args: &[&str], names: &[&str]) {
    let out = selfsense().args(args).run();
    assert_eq!(out.code, Some(2), "{args:?}: {out:?}");
    assert!(out.stdout.is_empty(), "{args:?}: {}", out.stdout);
    for name in names {
        assert!(
            out.stderr.contains(name),
            "{args:?}: {name:?} not named in {}",
            out.stderr
        );
    }
}

/// A flag of one source given with another is refused while parsing,
/// naming both, instead of being ignored: the simulator's under `--source
/// mcap` or `ros2`, the DDS flags under `--source sim`, a recording with the
/// simulator.
#[test]
fn a_flag_of_another_source_is_a_usage_error_naming_both() {
    let dir = TestDir::new();
    let output = dir.join("never.mcap");
    let output = output.to_str().unwrap();
    let cases: [(&[&str], &[&str]); 10] = [
        (
            &[
                "infer", "--model", "m", "--source", "mcap", "s.mcap", "--fps", "15",
            ],
            &["--fps", "--source mcap"],
        ),
        (
            &[
                "infer", "--model", "m", "--source", "mcap", "s.mcap", "--scene", "in_lab",
            ],
            &["--scene", "--source mcap"],
        ),
        (
            &[
                "infer",
                "--model",
                "m",
                "--source",
                "ros2",
                "--resolution",
                "160x90",
            ],
            &["--resolution", "--source ros2"],
        ),
        (
            &[
                "infer",
                "--model",
                "m",
                "--source",
                "sim",
                "--domain-id",
                "3",
            ],
            &["--domain-id", "--source sim"],
        ),
        (
            &["infer", "--model", "m", "s.mcap"],
            &["FILE", "--source sim"],
        ),
        (
            &[
                "infer",
                "--model",
                "m",
                "--source",
                "ros2",
                "--as-fast-as-possible",
            ],
            &["--as-fast-as-possible", "--source ros2"],
        ),
        (
            &["record", "-o", output, "--fps", "15"],
            &["--fps", "--source ros2"],
        ),
        (
            &["record", "-o", output, "--source", "ros2", "--seed", "3"],
            &["--seed", "--source ros2"],
        ),
        (
            &[
                "record",
                "-o",
                output,
                "--source",
                "sim",
                "--image-topic",
                "/a",
            ],
            &["--image-topic", "--source sim"],
        ),
        (
            &["record", "-o", output, "--source", "sim", "--best-effort"],
            &["--best-effort", "--source sim"],
        ),
    ];
    for (args, names) in cases {
        assert_usage_error(args, names);
    }
    assert_usage_error(&["infer", "--model", "m", "--source", "mcap"], &["<FILE>"]);
    assert!(!dir.join("never.mcap").exists());
    // What describes a session, and the topic to pair on, go with every
    // source.
    let session = dir.join("described.mcap");
    let _ = selfsense()
        .args([
            "record", "--source", "ros2", "--scene", "in_lab", "--class", "self",
        ])
        .args(["--sync-topic", "/zed/zed_node/left/image_rect_color"])
        .args(["--duration", "0.1", "--quiet", "-o"])
        .arg(&session)
        .run_ok();
    let _ = selfsense()
        .args([
            "record", "--source", "sim", "--scene", "in_lab", "--class", "self",
        ])
        .args(["--sync-topic", "/zed/zed_node/left/image_rect_color"])
        .args([
            "--duration",
            "0.5",
            "--resolution",
            "32x18",
            "--quiet",
            "-o",
        ])
        .arg(dir.join("described-sim.mcap"))
        .run_ok();
}

/// `label --auto` (and the other modes without a window: `--undo`,
/// `--redo`, `--export`, `--import`) refuses the window's flags, naming
/// them, and `--threshold` needs `--auto`.
#[test]
fn label_refuses_window_flags_without_the_window() {
    let window: [&[&str]; 8] = [
        &["--at", "3"],
        &["--screenshot", "x.png"],
        &["--predictions", "p.csv"],
        &["--low-confidence", "0.5"],
        &["--model", "run"],
        &["--viewer", "spawn"],
        &["--web-port", "9000"],
        &["--save", "x.rrd"],
    ];
    let headless: [&[&str]; 5] = [
        &["--auto"],
        &["--undo"],
        &["--redo"],
        &["--export", "out.csv"],
        &["--import", "in.csv"],
    ];
    for mode in headless {
        for flag in window {
            let args: Vec<&str> = ["label", "s.mcap"]
                .into_iter()
                .chain(mode.iter().copied())
                .chain(flag.iter().copied())
                .collect();
            assert_usage_error(&args, &[mode[0], flag[0], "cannot be used with"]);
        }
    }
    assert_usage_error(&["label", "s.mcap", "--threshold", "0.1"], &["--auto"]);
    assert_usage_error(&["label", "s.mcap", "--viewer", "none"], &["--save"]);
}

/// The simulator's flags are one set: `sim`, `record --source sim` and
/// `infer --source sim` list the same defaults, refuse the same frame rate
/// and take the same ones.
#[test]
fn the_simulator_takes_the_same_flags_and_defaults_everywhere() {
    let dir = TestDir::new();
    let commands: [&[&str]; 3] = [
        &["sim"],
        &["record", "--source", "sim"],
        &["infer", "--source", "sim"],
    ];
    let flags = [
        "--scene",
        "--class",
        "--seed",
        "--layout-seed",
        "--fps",
        "--resolution",
    ];
    let defaults = |command: &[&str]| -> Vec<String> {
        let help = selfsense()
            .arg(command[0])
            .arg("--help")
            .env("COLUMNS", "100")
            .run_ok()
            .stdout;
        flags
            .iter()
            .map(|flag| {
                let start = help
                    .find(&format!("      {flag} <"))
                    .unwrap_or_else(|| panic!("{flag} missing from {command:?} --help"));
                let block = &help[start..];
                let end = block[1..].find("\n      --").map_or(block.len(), |e| e + 1);
                let block = &block[..end];
                let default = block
                    .split("[default: ")
                    .nth(1)
                    .and_then(|d| d.split(']').next())
                    .unwrap_or_else(|| panic!("{flag} of {command:?} has no default: {block}"));
                format!("{flag} {default}")
            })
            .collect()
    };
    let sim = defaults(commands[0]);
    assert_eq!(
        sim,
        [
            "--scene front_computers",
            "--class mixed",
            "--seed 0",
            "--layout-seed 0",
            "--fps 30",
            "--resolution 1280x720"
        ]
    );
    for command in &commands[1..] {
        assert_eq!(defaults(command), sim, "{command:?}");
    }
    let output = dir.join("s.mcap");
    let output = output.to_str().unwrap();
    for command in commands {
        let mut args: Vec<&str> = command.to_vec();
        match command[0] {
            "record" => args.extend(["-o", output]),
            "infer" => args.extend(["--model", "no-such-run"]),
            _ => {}
        }
        for bad in ["25", "0", "120"] {
            let mut bad_args = args.clone();
            bad_args.extend(["--fps", bad]);
            assert_usage_error(&bad_args, &["--fps", "15, 30 or 60"]);
        }
    }
    // The frame rates the ZED has are taken by all three.
    let snapshots = dir.join("snapshots");
    for fps in ["15", "30", "60"] {
        let _ = selfsense()
            .args(["sim", "--resolution", "32x18", "--fps", fps, "--snapshot"])
            .arg(&snapshots)
            .run_ok();
        let session = dir.join(&format!("fps{fps}.mcap"));
        let _ = selfsense()
            .args([
                "record",
                "--source",
                "sim",
                "--resolution",
                "32x18",
                "--fps",
                fps,
            ])
            .args([
                "--duration",
                "0.5",
                "--as-fast-as-possible",
                "--quiet",
                "-o",
            ])
            .arg(&session)
            .run_ok();
        // Parsed, then stopped by the missing model.
        let out = selfsense()
            .args([
                "infer",
                "--source",
                "sim",
                "--resolution",
                "32x18",
                "--fps",
                fps,
            ])
            .args([
                "--model",
                "no-such-run",
                "--viewer",
                "none",
                "--predictions",
                "p.csv",
            ])
            .run_expecting(1);
        assert!(out.stderr.contains("no-such-run"), "{}", out.stderr);
    }
}

/// `recover BROKEN -o FIXED`, as every other command writes its output;
/// the older `recover BROKEN FIXED` still works; one of them, not both.
#[test]
fn recover_writes_to_o_or_to_the_older_second_argument() {
    let dir = TestDir::new();
    let path = dir.join("session.mcap");
    let _facts = fixtures::write_reference_session(&path, ChunkCompression::None);
    let fixed = dir.join("fixed.mcap");
    let out = selfsense()
        .arg("recover")
        .arg(&path)
        .arg("-o")
        .arg(&fixed)
        .run_ok();
    assert!(out.stdout.contains("(verified)"), "{}", out.stdout);
    assert!(fixed.is_file());
    let older = dir.join("older.mcap");
    let _ = selfsense().arg("recover").arg(&path).arg(&older).run_ok();
    assert!(older.is_file());
    let path = path.to_str().unwrap();
    assert_usage_error(&["recover", path], &["--output"]);
    assert_usage_error(&["recover", path, "-o", "a.mcap", "b.mcap"], &["--output"]);
    assert!(!dir.join("a.mcap").exists() && !dir.join("b.mcap").exists());
}

/// The help of every command that writes files names its output
/// `-o, --output`, and none has a `--out` flag.
#[test]
fn every_output_flag_is_o_output() {
    for name in SUBCOMMANDS {
        let help = selfsense().arg(name).arg("--help").run_ok().stdout;
        let flags: Vec<&str> = help
            .lines()
            .map(str::trim_start)
            .filter(|l| l.starts_with('-'))
            .collect();
        assert!(
            !flags
                .iter()
                .any(|l| l.contains("--out ") || l.contains("--out=")),
            "`{name}` has a --out flag: {flags:#?}"
        );
        let writes = [
            "record",
            "import",
            "recover",
            "dataset",
            "export",
            "train",
            "saliency",
            "weights-mi",
            "experiment",
            "demo",
            "eval",
        ]
        .contains(&name);
        assert_eq!(
            flags.iter().any(|l| l.starts_with("-o, --output <")),
            writes,
            "`{name}`: {flags:#?}"
        );
    }
}

/// `record`, `label`, `infer`, `review` and `demo` take one viewer flag
/// family, with the same spellings; a web viewer flag with another viewer
/// is refused.
#[test]
fn every_viewer_takes_the_same_flags() {
    let family = [
        "--viewer <VIEWER>",
        "--save <FILE.rrd>",
        "--bind <BIND>",
        "--web-port <WEB_PORT>",
        "--grpc-port <GRPC_PORT>",
        "--server-memory-limit <SERVER_MEMORY_LIMIT>",
        "--connect-url <CONNECT_URL>",
    ];
    for name in ["record", "label", "infer", "review", "demo"] {
        let help = selfsense().arg(name).arg("--help").run_ok().stdout;
        for flag in family {
            assert!(
                help.contains(&format!("      {flag}")),
                "`{name}` lacks {flag}"
            );
        }
        assert!(
            !help.contains("--rerun"),
            "`{name}`: an old spelling:\n{help}"
        );
    }
    let dir = TestDir::new();
    let output = dir.join("never.mcap");
    let output = output.to_str().unwrap();
    assert_usage_error(
        &["record", "-o", output, "--web-port", "9000"],
        &["--web-port", "--viewer none"],
    );
    assert_usage_error(
        &[
            "infer", "--model", "m", "--viewer", "spawn", "--save", "x.rrd",
        ],
        &["--save", "--viewer spawn"],
    );
    assert_usage_error(
        &[
            "review",
            "s.mcap",
            "--viewer",
            "web",
            "--connect-url",
            "rerun+http://h:1/proxy",
        ],
        &["--connect-url", "--viewer web"],
    );
    assert_usage_error(
        &["demo", "--headless", "--web-port", "9000"],
        &["--headless", "--web-port"],
    );
    assert!(!dir.join("never.mcap").exists());
}
