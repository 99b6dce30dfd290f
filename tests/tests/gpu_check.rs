//! `scripts/gpu-check --reduced`: every step of the GPU check runs to the
//! end on the CPU and lands in its one table; on a machine without cargo
//! the Python half runs on a carried dataset and the table names each Rust
//! step it could not run; a directory it did not make is never replaced.

#![allow(clippy::unwrap_used, reason = "test helpers panic on purpose")]

use std::path::Path;

use selfsense_tests::{Cmd, TestDir, workspace_root};

fn gpu_check() -> Cmd {
    Cmd::new(workspace_root().join("scripts/gpu-check")).arg("--reduced")
}

/// The table's rows below its header, each cell trimmed.
fn rows(table: &str) -> Vec<Vec<String>> {
    table
        .lines()
        .filter(|l| l.starts_with("| ") && !l.starts_with("| step "))
        .map(|l| {
            l.trim_matches('|')
                .split(" | ")
                .map(|c| c.trim().to_owned())
                .collect()
        })
        .collect()
}

fn row<'a>(rows: &'a [Vec<String>], starts: &str) -> &'a [String] {
    rows.iter()
        .find(|r| r[0].starts_with(starts))
        .unwrap_or_else(|| panic!("no row {starts:?} in {rows:?}"))
}

#[test]
fn the_reduced_check_runs_every_step_and_prints_one_table() {
    let dir = TestDir::new();
    let out = dir.join("check");
    let run = gpu_check().env("GPU_CHECK_OUT", &out).run_ok();
    let table = std::fs::read_to_string(out.join("gpu-check.md")).unwrap();
    assert!(run.stdout.contains(&table), "{}", run.stdout);
    let rows = rows(&table);
    assert_eq!(rows.len(), 7, "{table}");
    for r in &rows {
        assert!(!r[2].contains("not run"), "{table}");
        let seconds: f64 = r[3].parse().unwrap_or_else(|_| panic!("{table}"));
        assert!(seconds > 0.0, "{table}");
    }
    for (step, file) in [
        ("`selfsense train`", "train-rust/best.safetensors"),
        (
            "`python -m selfsense.train`",
            "train-python/best.safetensors",
        ),
        ("`selfsense bench model`", "bench-model.md"),
        ("`selfsense infer`", "infer.rrd"),
    ] {
        assert_eq!(row(&rows, step)[1], "cpu", "{table}");
        assert!(out.join(file).is_file(), "{file} missing: {table}");
    }
    assert!(
        row(&rows, "`selfsense train`")[2].contains("samples/s"),
        "{table}"
    );
    assert!(
        row(&rows, "`selfsense bench model`")[2].contains('×'),
        "{table}"
    );
    assert!(
        row(&rows, "`selfsense infer`")[2].contains("p95"),
        "{table}"
    );

    // As on a GPU machine with PyTorch alone: no cargo on PATH, the
    // dataset carried from here.
    let bin = dir.join("bin");
    std::fs::create_dir(&bin).unwrap();
    let python = std::env::var_os("SELFSENSE_PYTHON").expect("SELFSENSE_PYTHON (scripts/env.sh)");
    // A wrapper, not a link: a virtual environment's python finds its
    // packages from its own path.
    let wrapper = bin.join("python3");
    std::fs::write(
        &wrapper,
        format!(
            "#!/bin/sh\nexec '{}' \"$@\"\n",
            Path::new(&python).display()
        ),
    )
    .unwrap();
    std::fs::set_permissions(
        &wrapper,
        std::os::unix::fs::PermissionsExt::from_mode(0o755),
    )
    .unwrap();
    let carried = dir.join("carried");
    std::fs::rename(out.join("dataset"), &carried).unwrap();
    let python_only = dir.join("python-only");
    let run = gpu_check()
        .env("PATH", format!("{}:/usr/bin:/bin", bin.display()))
        .env("GPU_CHECK_DATASET", &carried)
        .env("GPU_CHECK_OUT", &python_only)
        .run_ok();
    let rows = self::rows(&run.stdout);
    for step in [
        "build",
        "`selfsense train`",
        "`selfsense bench model`",
        "`selfsense infer`",
    ] {
        assert!(
            row(&rows, step)[2].starts_with("not run: no cargo on this machine"),
            "{}",
            run.stdout
        );
    }
    assert!(
        row(&rows, "`python -m selfsense.train`")[2].contains("samples/s"),
        "{}",
        run.stdout
    );
    assert!(
        row(&rows, "PyTorch eager")[2].contains("batch 1 p50"),
        "{}",
        run.stdout
    );
    assert!(python_only.join("train-python/best.safetensors").is_file());
}

#[test]
fn a_directory_the_check_did_not_make_is_refused_untouched() {
    let dir = TestDir::new();
    let theirs = dir.join("theirs");
    std::fs::create_dir(&theirs).unwrap();
    std::fs::write(theirs.join("notes.txt"), "mine").unwrap();
    let out = gpu_check().env("GPU_CHECK_OUT", &theirs).run_expecting(1);
    assert!(
        out.stderr.contains("was not made by scripts/gpu-check"),
        "{}",
        out.stderr
    );
    assert_eq!(
        std::fs::read_to_string(theirs.join("notes.txt")).unwrap(),
        "mine"
    );
    let bad = Cmd::new(workspace_root().join("scripts/gpu-check"))
        .arg("--fast")
        .run_expecting(1);
    assert!(
        bad.stderr
            .contains("give --reduced, --prepare DIR or nothing"),
        "{}",
        bad.stderr
    );
}
