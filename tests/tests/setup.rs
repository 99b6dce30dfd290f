//! The set-up script says what to install when Python is missing
//! or torch is the wrong version, and what to free when the disk is too
//! small for the install.

use selfsense_tests::{Cmd, TestDir, workspace_root};

#[test]
fn missing_python_says_what_to_install() {
    let env = workspace_root().join("scripts/env.sh");
    let out = Cmd::new("/bin/bash")
        .arg("-c")
        .arg(format!("source '{}'", env.display()))
        .env("PATH", "/nonexistent")
        .run_expecting(1);
    assert!(out.stderr.contains("python3 not found"), "{}", out.stderr);
    assert!(
        out.stderr.contains("apt-get install python3"),
        "{}",
        out.stderr
    );
}

#[test]
fn wrong_torch_version_says_what_to_install() {
    // A project copy whose .venv has a `torch` reporting another version.
    let dir = TestDir::new();
    let root = dir.path();
    std::fs::create_dir_all(root.join("scripts")).unwrap();
    std::fs::create_dir_all(root.join("tests/python")).unwrap();
    std::fs::copy(
        workspace_root().join("scripts/env.sh"),
        root.join("scripts/env.sh"),
    )
    .unwrap();
    std::fs::write(
        root.join("tests/python/requirements.txt"),
        "# nothing to install\n",
    )
    .unwrap();
    let venv = root.join(".venv");
    let _ = Cmd::new("python3").args(["-m", "venv"]).arg(&venv).run_ok();
    std::fs::copy(
        root.join("tests/python/requirements.txt"),
        venv.join(".selfsense-requirements"),
    )
    .unwrap();
    let site = Cmd::new(venv.join("bin/python"))
        .args([
            "-c",
            "import sysconfig; print(sysconfig.get_paths()['purelib'])",
        ])
        .run_ok()
        .stdout;
    let torch = std::path::Path::new(site.trim()).join("torch");
    std::fs::create_dir_all(&torch).unwrap();
    std::fs::write(torch.join("__init__.py"), "__version__ = '2.0.1+cpu'\n").unwrap();
    let out = Cmd::new("/bin/bash")
        .arg("-c")
        .arg(format!(
            "source '{}'",
            root.join("scripts/env.sh").display()
        ))
        .run_expecting(1);
    assert!(out.stderr.contains("found torch 2.0.1"), "{}", out.stderr);
    assert!(
        out.stderr.contains("pip install torch==2.13.0"),
        "{}",
        out.stderr
    );
}

#[test]
fn a_disk_too_small_for_torch_is_refused_before_pip_starts() {
    // A project copy with no .venv yet, on a disk "smaller" than the install.
    let dir = TestDir::new();
    let root = dir.path();
    std::fs::create_dir_all(root.join("scripts")).unwrap();
    std::fs::create_dir_all(root.join("tests/python")).unwrap();
    std::fs::copy(
        workspace_root().join("scripts/env.sh"),
        root.join("scripts/env.sh"),
    )
    .unwrap();
    std::fs::write(
        root.join("tests/python/requirements.txt"),
        "torch==2.13.0\n",
    )
    .unwrap();
    let out = Cmd::new("/bin/bash")
        .arg("-c")
        .arg(format!(
            "source '{}'",
            root.join("scripts/env.sh").display()
        ))
        .env("SELFSENSE_INSTALL_GB", "100000000")
        .run_expecting(1);
    assert!(
        out.stderr.contains("needs about 100000000 GB there"),
        "{}",
        out.stderr
    );
    assert!(out.stderr.contains("Free some space"), "{}", out.stderr);
    assert!(
        !root.join(".venv/.selfsense-requirements").exists(),
        "nothing was installed"
    );
}

#[test]
fn the_test_script_refuses_a_disk_too_small_before_it_builds() {
    let out = Cmd::new(workspace_root().join("scripts/test"))
        .env("SELFSENSE_TEST_GB", "100000000")
        .run_expecting(1);
    assert!(
        out.stderr
            .contains("running the tests and the experiment smoke needs about 100000000 GB there"),
        "{}",
        out.stderr
    );
    assert!(!out.stderr.contains("== cargo"), "{}", out.stderr);
}
