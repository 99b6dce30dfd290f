//! # selfsense-tests
//!
//! The end-to-end suite's harness: a temp dir per test, a command runner
//! whose failures show the command, its exit status, stdout and stderr, and
//! locators for the `selfsense` binary and the project's Python.
//!
//! Tools the suite needs are required, not optional: a missing Python
//! package or binary fails the test with what to install.
//!
//! ```no_run
//! use selfsense_tests::{TestDir, selfsense};
//!
//! let dir = TestDir::new();
//! let output = selfsense().arg("--version").run_ok();
//! assert!(output.stdout.contains("selfsense"));
//! # drop(dir);
//! ```

pub mod fixtures;

use std::ffi::OsStr;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The workspace root.
#[must_use]
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ sits in the workspace")
        .to_owned()
}

/// A temporary directory, removed when dropped (kept when `SELFSENSE_KEEP_TEST_DIRS` is set).
pub struct TestDir {
    dir: Option<tempfile::TempDir>,
    path: PathBuf,
}

impl TestDir {
    /// A fresh, empty directory.
    #[must_use]
    pub fn new() -> Self {
        let dir = tempfile::Builder::new()
            .prefix("selfsense-test-")
            .tempdir()
            .expect("creating a temp dir");
        let path = dir.path().to_owned();
        if std::env::var_os("SELFSENSE_KEEP_TEST_DIRS").is_some() {
            eprintln!("keeping test dir {}", path.display());
            let _kept = dir.keep();
            return Self { dir: None, path };
        }
        Self {
            dir: Some(dir),
            path,
        }
    }

    /// The directory.
    #[must_use]
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// A path inside it.
    #[must_use]
    pub fn join(&self, name: &str) -> PathBuf {
        self.path.join(name)
    }
}

impl Default for TestDir {
    fn default() -> Self {
        Self::new()
    }
}

impl Drop for TestDir {
    fn drop(&mut self) {
        drop(self.dir.take());
    }
}

/// What a finished command printed.
#[derive(Debug)]
pub struct Output {
    /// Exit code (`None` when killed by a signal).
    pub code: Option<i32>,
    /// Standard output, lossily decoded.
    pub stdout: String,
    /// Standard error, lossily decoded.
    pub stderr: String,
}

/// A command under test.
pub struct Cmd {
    command: Command,
    shown: String,
}

impl Cmd {
    /// `program` with no arguments yet.
    pub fn new(program: impl AsRef<OsStr>) -> Self {
        let shown = program.as_ref().to_string_lossy().into_owned();
        Self {
            command: Command::new(program),
            shown,
        }
    }

    /// Adds an argument.
    #[must_use]
    pub fn arg(mut self, arg: impl AsRef<OsStr>) -> Self {
        let _ = write!(self.shown, " {}", arg.as_ref().to_string_lossy());
        self.command.arg(arg);
        self
    }

    /// Adds arguments.
    #[must_use]
    pub fn args<I, S>(mut self, args: I) -> Self
    where
        I: IntoIterator<Item = S>,
        S: AsRef<OsStr>,
    {
        for arg in args {
            self = self.arg(arg);
        }
        self
    }

    /// Sets an environment variable.
    #[must_use]
    pub fn env(mut self, key: &str, value: impl AsRef<OsStr>) -> Self {
        self.command.env(key, value);
        self
    }

    /// Leaves an environment variable out of the command's environment.
    #[must_use]
    pub fn env_remove(mut self, key: &str) -> Self {
        self.command.env_remove(key);
        self
    }

    /// Sets the working directory.
    #[must_use]
    pub fn current_dir(mut self, dir: &Path) -> Self {
        self.command.current_dir(dir);
        self
    }

    /// Runs to completion, whatever the exit status.
    #[must_use]
    pub fn run(mut self) -> Output {
        let out = self
            .command
            .output()
            .unwrap_or_else(|e| panic!("could not start `{}`: {e}", self.shown));
        Output {
            code: out.status.code(),
            stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
            stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
        }
    }

    /// Runs and expects exit code `expected`; on anything else panics with
    /// the command, both streams and the code.
    #[must_use]
    pub fn run_expecting(self, expected: i32) -> Output {
        let shown = self.shown.clone();
        let out = self.run();
        assert!(
            out.code == Some(expected),
            "`{shown}` exited with {:?}, expected {expected}\n--- stdout\n{}\n--- stderr\n{}",
            out.code,
            out.stdout,
            out.stderr
        );
        out
    }

    /// Runs and expects success.
    #[must_use]
    pub fn run_ok(self) -> Output {
        self.run_expecting(0)
    }

    /// Starts in the background with stdout piped line by line to the
    /// returned [`Running`]; killed when that drops.
    #[must_use]
    pub fn spawn(self) -> Running {
        self.spawn_reading(false)
    }

    /// As [`Cmd::spawn`], reading stderr's lines instead of stdout's.
    #[must_use]
    pub fn spawn_with_stderr(self) -> Running {
        self.spawn_reading(true)
    }

    fn spawn_reading(mut self, stderr: bool) -> Running {
        use std::io::BufRead as _;
        let (out, err) = if stderr {
            (std::process::Stdio::inherit(), std::process::Stdio::piped())
        } else {
            (std::process::Stdio::piped(), std::process::Stdio::inherit())
        };
        let mut child = self
            .command
            .stdout(out)
            .stderr(err)
            .spawn()
            .unwrap_or_else(|e| panic!("could not start `{}`: {e}", self.shown));
        let stdout: Box<dyn std::io::Read + Send> = if stderr {
            Box::new(child.stderr.take().expect("piped stderr"))
        } else {
            Box::new(child.stdout.take().expect("piped stdout"))
        };
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(stdout)
                .lines()
                .map_while(Result::ok)
            {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Running {
            child,
            lines: rx,
            shown: self.shown,
        }
    }
}

/// A command running in the background (see [`Cmd::spawn`]).
pub struct Running {
    child: std::process::Child,
    lines: std::sync::mpsc::Receiver<String>,
    shown: String,
}

impl Running {
    /// Waits up to `timeout` for a stdout line containing `needle`; returns it.
    ///
    /// # Panics
    /// When the line does not come in time or the process ends first.
    pub fn wait_for_line(&mut self, needle: &str, timeout: std::time::Duration) -> String {
        let deadline = std::time::Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(line) if line.contains(needle) => return line,
                Ok(_) => {}
                Err(e) => panic!("`{}` printed no line with {needle:?} ({e})", self.shown),
            }
        }
    }

    /// Waits for it to end by itself; returns the exit code.
    #[must_use]
    pub fn wait(mut self) -> Option<i32> {
        self.child.wait().ok().and_then(|s| s.code())
    }

    /// Stops it with SIGINT and waits; returns the exit code.
    #[must_use]
    pub fn interrupt(mut self) -> Option<i32> {
        let _ = Command::new("kill")
            .args(["-INT", &self.child.id().to_string()])
            .status();
        self.child.wait().ok().and_then(|s| s.code())
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The `selfsense` binary built next to this test.
#[must_use]
pub fn selfsense() -> Cmd {
    let binary = selfsense_path();
    assert!(
        binary.exists(),
        "{} is missing: run the suite with scripts/test (it builds the binary), or `cargo build -p selfsense` first",
        binary.display()
    );
    Cmd::new(binary)
}

/// Records the in-process simulator into `out` at 15 fps, as fast as the
/// writer goes, quietly; `args` add the scene, class, resolution, duration…
/// Unless `args` name them, the rig is `ideal` and the look `primitives`:
/// the simulator exactly as the labeller assumes it, which the tests of the
/// labeller's own consistency need (the command line's defaults are tested
/// by calling `selfsense` directly). Returns what it printed.
#[must_use]
pub fn record_sim(out: &Path, args: &[&str]) -> Output {
    let mut pinned = Vec::new();
    if !args.iter().any(|a| a.starts_with("--rig")) {
        pinned.extend(["--rig", "ideal"]);
    }
    if !args.iter().any(|a| a.starts_with("--robot-look")) {
        pinned.extend(["--robot-look", "primitives"]);
    }
    selfsense()
        .args([
            "record",
            "--source",
            "sim",
            "--fps",
            "15",
            "--as-fast-as-possible",
            "--quiet",
        ])
        .args(pinned)
        .args(args)
        .arg("-o")
        .arg(out)
        .run_ok()
}

/// Runs `selfsense label SESSION --auto EXTRA…`; returns its agreement with
/// the simulator's ground truth, %, and what it printed.
#[must_use]
pub fn label_auto(session: &Path, extra: &[&str]) -> (f64, String) {
    let out = selfsense()
        .arg("label")
        .arg(session)
        .arg("--auto")
        .args(extra)
        .run_ok()
        .stdout;
    let line = out
        .lines()
        .find(|l| l.starts_with("agreement"))
        .unwrap_or_else(|| panic!("`label --auto` printed no agreement:\n{out}"));
    let percent = line
        .split_whitespace()
        .find_map(|w| w.parse::<f64>().ok())
        .unwrap_or_else(|| panic!("no figure in {line:?}"));
    (percent, out)
}

/// The paper's four scenes in its Table I order.
pub const SCENES: [&str; 4] = ["front_computers", "front_towel", "in_lab", "front_glass"];

/// Records a self and an environment session of each scene with the
/// simulator (mono, `resolution`, `duration_secs` at 15 fps, distinct
/// seeds) into `dir` and labels them automatically.
///
/// The sessions use the simulated clock: a dataset orders its samples by
/// capture time across sessions, and with the wall clock that order would
/// depend on how fast this machine recorded each one, so the same test
/// would train on different items from one run to the next.
#[must_use]
pub fn labelled_scene_sessions(
    dir: &TestDir,
    resolution: &str,
    duration_secs: &str,
) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let runs = SCENES
        .iter()
        .flat_map(|s| [(*s, "self"), (*s, "environment")]);
    for (i, (scene, class)) in runs.enumerate() {
        let path = dir.join(&format!("{scene}_{class}.mcap"));
        let seed = (i + 20).to_string();
        let _ = record_sim(
            &path,
            &[
                "--scene",
                scene,
                "--class",
                class,
                "--seed",
                &seed,
                "--resolution",
                resolution,
                "--mono",
                "--duration",
                duration_secs,
                "--clock",
                "sim",
            ],
        );
        let _ = selfsense().arg("label").arg(&path).arg("--auto").run_ok();
        out.push(path);
    }
    out
}

/// `selfsense dataset SESSIONS… --size 32 EXTRA… -o DIR/NAME` (`EXTRA` may
/// give another `--size`); returns
/// the dataset's directory.
#[must_use]
pub fn dataset_of(dir: &TestDir, sessions: &[PathBuf], name: &str, extra: &[&str]) -> PathBuf {
    let out = dir.join(name);
    let _ = selfsense()
        .arg("dataset")
        .args(sessions)
        // 32×32 unless `extra` gives a size.
        .args(if extra.contains(&"--size") {
            &[][..]
        } else {
            &["--size", "32"][..]
        })
        .args(extra)
        .arg("-o")
        .arg(&out)
        .run_ok();
    out
}

/// A small dataset (32×32 images) named `name` of the four scenes' self
/// and environment sessions ([`labelled_scene_sessions`] at 160×90, 8 s),
/// `extra` added to `selfsense dataset`.
#[must_use]
pub fn small_dataset(dir: &TestDir, name: &str, extra: &[&str]) -> PathBuf {
    let sessions = labelled_scene_sessions(dir, "160x90", "8");
    dataset_of(dir, &sessions, name, extra)
}

/// `selfsense train` of group 2 for `epochs` short epochs into `run`,
/// seeded, on two CPU threads: a run whose bytes depend on its inputs
/// alone.
pub fn seeded_train(dataset: &Path, run: &Path, epochs: u32) {
    let _ = selfsense()
        .arg("train")
        .arg(dataset)
        .args(["--group", "2", "--epochs", &epochs.to_string()])
        .args(["--batch-size", "16", "--seed", "9", "--threads", "2"])
        .args(["--cpu", "-o"])
        .arg(run)
        .run_ok();
}

/// A trained checkpoint from a tiny dataset (four scenes, 32×32 images, one
/// short epoch): real weights for the viewer tests, in seconds.
#[must_use]
pub fn tiny_checkpoint(dir: &TestDir) -> PathBuf {
    let dataset = small_dataset(dir, "tiny-dataset", &[]);
    checkpoint_of(dir, &dataset, "tiny-run")
}

/// One short epoch of `selfsense train` on `dataset` into `DIR/NAME`; its
/// best checkpoint.
#[must_use]
pub fn checkpoint_of(dir: &TestDir, dataset: &Path, name: &str) -> PathBuf {
    let run = dir.join(name);
    let _ = selfsense()
        .arg("train")
        .arg(dataset)
        .args(["--epochs", "1", "--batch-size", "16", "--cpu", "-o"])
        .arg(&run)
        .run_ok();
    run.join("best.safetensors")
}

/// A TCP port free on 127.0.0.1 now.
#[must_use]
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port on 127.0.0.1")
}

/// Path of the `selfsense` binary built next to this test.
#[must_use]
pub fn selfsense_path() -> PathBuf {
    // A harness built elsewhere (the fuzz profile's own target directory)
    // is told where the binary is.
    if let Some(binary) = std::env::var_os("SELFSENSE_BINARY") {
        return PathBuf::from(binary);
    }
    // target/<profile>/deps/<test> → target/<profile>/selfsense
    let exe = std::env::current_exe().expect("test executable path");
    exe.parent()
        .and_then(Path::parent)
        .map(|dir| dir.join("selfsense"))
        .expect("target directory layout")
}

/// Runs a bash `script` inside a private network namespace with only its
/// own loopback up, so DDS traffic of the test cannot leave the machine
/// (and cannot meet other tests' participants). `$SELFSENSE` names the binary.
#[must_use]
pub fn in_private_network(script: &str) -> Cmd {
    let unshare = Path::new("/usr/bin/unshare");
    assert!(
        unshare.exists(),
        "/usr/bin/unshare is missing: install util-linux (Debian: apt-get install util-linux); DDS tests run in a private network namespace"
    );
    Cmd::new(unshare)
        .args(["-n", "bash", "-euo", "pipefail", "-c"])
        .arg(format!("ip link set lo up\n{script}"))
        .env("SELFSENSE", selfsense_path())
}

/// The project's Python (`SELFSENSE_PYTHON`, else `.venv/bin/python`), which
/// has the independent readers installed.
#[must_use]
pub fn python() -> Cmd {
    let python = std::env::var_os("SELFSENSE_PYTHON")
        .map_or_else(|| workspace_root().join(".venv/bin/python"), PathBuf::from);
    assert!(
        python.exists(),
        "{} is missing: run scripts/test, which creates .venv with tests/python/requirements.txt",
        python.display()
    );
    Cmd::new(python)
}

/// A script in `tests/python/`.
#[must_use]
pub fn python_script(name: &str) -> PathBuf {
    workspace_root().join("tests/python").join(name)
}

/// The `rerun` command line from the `rerun-sdk` Python package in `.venv`.
#[must_use]
pub fn rerun_cli() -> Cmd {
    let python = std::env::var_os("SELFSENSE_PYTHON")
        .map_or_else(|| workspace_root().join(".venv/bin/python"), PathBuf::from);
    let rerun = python.with_file_name("rerun");
    assert!(
        rerun.exists(),
        "{} is missing: run scripts/test, which installs rerun-sdk==0.36.3 into .venv",
        rerun.display()
    );
    Cmd::new(rerun)
}

/// Path of `selfsense-torch`, the model part, built beside `selfsense`.
#[must_use]
pub fn selfsense_torch_path() -> PathBuf {
    selfsense_path().with_file_name("selfsense-torch")
}

/// The dynamic section of an ELF executable as `readelf -d` prints it.
#[must_use]
pub fn dynamic_section(binary: &Path) -> String {
    let out = std::process::Command::new("readelf")
        .arg("-d")
        .arg(binary)
        .output()
        .expect("readelf is needed to read the binaries' dynamic sections: install binutils (Debian: apt-get install binutils)");
    assert!(
        out.status.success(),
        "readelf -d {} failed",
        binary.display()
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}
