//! Live inference and review in Rerun — the served web viewer in a
//! real headless browser, `.rrd` files `rerun rrd verify` accepts.

#![allow(clippy::unwrap_used, reason = "test helpers panic on purpose")]

use std::time::Duration;

use selfsense_tests::{
    Cmd, TestDir, checkpoint_of, free_port, labelled_scene_sessions, rerun_cli, selfsense,
    small_dataset, tiny_checkpoint, workspace_root,
};

/// Entity paths every inference stream must hold.
const ENTITIES: [&str; 6] = [
    "/camera/image",
    "/camera/saliency",
    "/lanes/p_self",
    "/lanes/truth",
    "/joints/position/left_s0",
    "/metrics/latency_ms",
];

fn rrd_holds(path: &std::path::Path, entities: &[&str]) {
    let verify = rerun_cli().args(["rrd", "verify"]).arg(path).run();
    assert_eq!(
        verify.code,
        Some(0),
        "rerun rrd verify: {}\n{}",
        verify.stdout,
        verify.stderr
    );
    let printed = rerun_cli().args(["rrd", "print"]).arg(path).run_ok();
    for entity in entities {
        assert!(
            printed.stdout.contains(entity),
            "{entity} is not in {}",
            path.display()
        );
    }
}

#[test]
fn infer_saves_an_rrd_that_rerun_verifies() {
    let dir = TestDir::new();
    let ckpt = tiny_checkpoint(&dir);
    let rrd = dir.join("infer.rrd");
    let out = selfsense()
        .args([
            "infer",
            "--source",
            "sim",
            "--class",
            "self",
            "--resolution",
            "160x90",
            "--max-samples",
            "9",
            "--as-fast-as-possible",
            "--save",
        ])
        .arg(&rrd)
        .arg("--model")
        .arg(&ckpt)
        .run_ok();
    assert!(out.stderr.contains("9 samples"), "{}", out.stderr);
    rrd_holds(&rrd, &ENTITIES);
}

/// `infer --saliency-size N` computes the overlays on the input shrunk to
/// N×N; a size the network cannot take is refused before anything runs.
#[test]
fn infer_computes_overlays_on_a_shrunk_input_when_asked() {
    let dir = TestDir::new();
    let dataset = small_dataset(&dir, "dataset-64", &["--size", "64"]);
    let ckpt = checkpoint_of(&dir, &dataset, "run-64");
    let infer = |rrd: &std::path::Path, size: &str| {
        selfsense()
            .args([
                "infer",
                "--source",
                "sim",
                "--class",
                "self",
                "--resolution",
                "160x90",
                "--max-samples",
                "12",
                "--saliency-stride",
                "3",
                "--saliency-size",
                size,
                "--save",
            ])
            .arg(rrd)
            .arg("--model")
            .arg(&ckpt)
    };
    let rrd = dir.join("shrunk.rrd");
    let out = infer(&rrd, "32").run_ok();
    assert!(
        out.stderr
            .contains("saliency overlays on the input shrunk to 32×32"),
        "{}",
        out.stderr
    );
    let overlays: u64 = out
        .stderr
        .lines()
        .find(|l| l.contains("saliency overlays"))
        .and_then(|l| l.split_whitespace().next()?.parse().ok())
        .unwrap();
    assert!(overlays >= 1, "{}", out.stderr);
    rrd_holds(&rrd, &ENTITIES);
    // The model's own size is the exact overlay; other sizes are refused.
    let full = infer(&dir.join("full.rrd"), "64").run_ok();
    assert!(!full.stderr.contains("shrunk"), "{}", full.stderr);
    for bad in ["16", "65"] {
        let bad_rrd = dir.join(&format!("bad-{bad}.rrd"));
        let refused = infer(&bad_rrd, bad).run_expecting(1);
        assert!(!bad_rrd.exists(), "refused before the viewer starts");
        assert!(
            refused
                .stderr
                .contains(&format!("--saliency-size: a saliency size of {bad}"))
                && refused.stderr.contains("give 32 to 64"),
            "{}",
            refused.stderr
        );
    }
}

/// `infer --adapt-bn N` re-estimates the batch norm on the stream's first
/// N frames, then predicts every frame, those included: as many
/// predictions as without it, and different ones.
#[test]
fn infer_adapts_to_the_streams_first_frames_and_predicts_them_too() {
    let dir = TestDir::new();
    let ckpt = tiny_checkpoint(&dir);
    let recordings = TestDir::new();
    let session = labelled_scene_sessions(&recordings, "160x90", "8").remove(0);
    let predict = |adapt: &str, name: &str| {
        let file = dir.join(name);
        let out = selfsense()
            .args(["infer", "--source", "mcap"])
            .arg(&session)
            .args([
                "--as-fast-as-possible",
                "--viewer",
                "none",
                "--saliency-stride",
                "0",
            ])
            .args(["--adapt-bn", adapt, "--model"])
            .arg(&ckpt)
            .arg("--predictions")
            .arg(&file)
            .run_ok();
        (
            out.stderr,
            selfsense_labeler::exchange::import(&file).unwrap(),
        )
    };
    let (_, plain) = predict("0", "plain.ndjson");
    let (stderr, adapted) = predict("16", "adapted.ndjson");
    assert!(
        stderr.contains("adapted to the first 16 frames"),
        "{stderr}"
    );
    assert_eq!(
        adapted.len(),
        plain.len(),
        "the 16 frames are predicted too"
    );
    assert!(
        plain
            .iter()
            .zip(&adapted)
            .all(|(a, b)| a.stamp_nanos == b.stamp_nanos)
    );
    assert!(
        plain
            .iter()
            .zip(&adapted)
            .any(|(a, b)| (a.confidence - b.confidence).abs() > 1e-4),
        "adapting changed no prediction"
    );
}

#[test]
fn review_lists_disagreements_and_saves_one_recording() {
    let dir = TestDir::new();
    let ckpt = tiny_checkpoint(&dir);
    let recordings = TestDir::new();
    let session = labelled_scene_sessions(&recordings, "160x90", "8").remove(0);
    let rrd = dir.join("review.rrd");
    let out = selfsense()
        .arg("review")
        .arg(&session)
        .arg("--model")
        .arg(&ckpt)
        .arg("--save")
        .arg(&rrd)
        .run_ok();
    assert!(out.stdout.contains("disagreement"), "{}", out.stdout);
    rrd_holds(
        &rrd,
        &[
            "/camera/image",
            "/lanes/label",
            "/lanes/truth",
            "/lanes/p_self",
            "/disagreements",
        ],
    );

    // The same predictions written by `infer --predictions` and shown by
    // `review --predictions`, without the model.
    let predictions = dir.join("predictions.ndjson");
    let _ = selfsense()
        .args(["infer", "--source", "mcap"])
        .arg(&session)
        .args(["--as-fast-as-possible", "--viewer", "none", "--model"])
        .arg(&ckpt)
        .arg("--predictions")
        .arg(&predictions)
        .run_ok();
    let written = selfsense_labeler::exchange::import(&predictions).unwrap();
    let samples = selfsense_labeler::store::LabelStore::open_for(&session)
        .unwrap()
        .current()
        .len();
    assert_eq!(written.len(), samples, "one prediction per sample");
    assert!(written.iter().all(|p| (0.5..=1.0).contains(&p.confidence)));
    let text = std::fs::read_to_string(&predictions).unwrap();
    assert!(
        text.lines().all(|l| l.contains(r#""provenance":"model""#)),
        "{text}"
    );
    let from_file = dir.join("review-predictions.rrd");
    let again = selfsense()
        .arg("review")
        .arg(&session)
        .arg("--predictions")
        .arg(&predictions)
        .arg("--save")
        .arg(&from_file)
        .run_ok();
    // Same predictions, same confusion matrix as with the model.
    let confusion = |text: &str| {
        text.lines()
            .filter(|l| l.starts_with('|'))
            .map(str::to_owned)
            .collect::<Vec<_>>()
    };
    assert!(!confusion(&out.stdout).is_empty(), "{}", out.stdout);
    assert_eq!(confusion(&again.stdout), confusion(&out.stdout));
    rrd_holds(&from_file, &["/lanes/p_self", "/disagreements"]);
}

#[test]
fn the_served_web_viewer_renders_in_headless_chromium() {
    let chromium = std::path::Path::new("/usr/bin/chromium");
    assert!(
        chromium.exists(),
        "/usr/bin/chromium is missing: install Debian's chromium (scripts/test does, as root)"
    );
    let browser = workspace_root().join("tests/browser");
    assert!(
        browser.join("node_modules/playwright-core").is_dir(),
        "playwright-core is missing: run `npm ci` in tests/browser (scripts/test does)"
    );
    let dir = TestDir::new();
    let ckpt = tiny_checkpoint(&dir);
    let (web, grpc) = (free_port(), free_port());
    let mut infer = selfsense()
        .args([
            "infer",
            "--source",
            "sim",
            "--class",
            "mixed",
            "--resolution",
            "320x180",
            "--fps",
            "15",
            // A short stream, kept and served after it ends: infer then
            // leaves the two cores to Chromium, whose start-up under load
            // once took over two minutes (CI, 2026-12-16).
            "--duration",
            "8",
            "--model",
        ])
        .arg(&ckpt)
        .args([
            "--web-port",
            &web.to_string(),
            "--grpc-port",
            &grpc.to_string(),
        ])
        .spawn();
    let line = infer.wait_for_line("web viewer: ", Duration::from_mins(1));
    let url = line.trim_start_matches("web viewer: ").trim().to_owned();
    assert!(
        url.starts_with(&format!("http://127.0.0.1:{web}/")),
        "{url}"
    );
    assert!(url.contains(&format!("127.0.0.1:{grpc}/proxy")), "{url}");
    let shot = dir.join("web-viewer.png");
    let out = Cmd::new("node")
        .arg(browser.join("screenshot.js"))
        .arg(&url)
        .arg(&shot)
        // 15 s of streaming once the app has started; up to 300 s for the
        // start itself (compiling the 40 MB module and SwiftShader's WebGL
        // take minutes on a loaded two-core machine).
        .args(["15", "300"])
        .run_ok();
    let seen: serde_json::Value = serde_json::from_str(out.stdout.trim()).unwrap();
    eprintln!("web viewer start-up, ms since launch: {}", seen["ms"]);
    // The page loaded from the served viewer and connected to our gRPC
    // proxy; whatever it asked of other hosts (fonts, telemetry) was blocked.
    assert!(seen["viewer"].as_u64().unwrap() > 0, "{seen}");
    assert!(
        seen["proxy"].as_u64().unwrap() > 0,
        "the viewer never reached the gRPC proxy: {seen}"
    );
    // Not blank: a rendered viewer has many colours and contrast.
    let img = image::open(&shot).unwrap().to_rgb8();
    let mut colours = std::collections::HashSet::new();
    let (mut sum, mut sq, n) = (0f64, 0f64, f64::from(img.width() * img.height()));
    for p in img.pixels() {
        colours.insert(p.0);
        let l = f64::from(p[0]) * 0.3 + f64::from(p[1]) * 0.59 + f64::from(p[2]) * 0.11;
        sum += l;
        sq += l * l;
    }
    let std = (sq / n - (sum / n).powi(2)).sqrt();
    // Keep the screenshot where a person can look at it.
    let keep = workspace_root().join("target/test-artifacts");
    std::fs::create_dir_all(&keep).unwrap();
    std::fs::copy(&shot, keep.join("web-viewer.png")).unwrap();
    assert!(
        colours.len() > 200 && std > 10.0,
        "the screenshot looks blank: {} colours, σ {std:.1}; see target/test-artifacts/web-viewer.png",
        colours.len()
    );
    assert_eq!(
        infer.interrupt(),
        Some(0),
        "infer did not stop cleanly on Ctrl-C"
    );
}

#[test]
fn record_viewer_web_serves_a_live_preview_while_recording() {
    use std::io::{Read as _, Write as _};
    let dir = TestDir::new();
    let (web, grpc) = (free_port(), free_port());
    let out = dir.join("preview.mcap");
    let mut record = selfsense()
        .args([
            "record",
            "--source",
            "sim",
            "--resolution",
            "320x180",
            "--mono",
            "--fps",
            "15",
            "--duration",
            "6",
            "--quiet",
            "--viewer",
            "web",
        ])
        .args([
            "--web-port",
            &web.to_string(),
            "--grpc-port",
            &grpc.to_string(),
            "-o",
        ])
        .arg(&out)
        .spawn_with_stderr();
    let line = record.wait_for_line("live preview: ", Duration::from_secs(30));
    assert!(line.contains(&format!("http://127.0.0.1:{web}/")), "{line}");
    // The web viewer answers on loopback while the recording runs.
    let mut stream = std::net::TcpStream::connect(("127.0.0.1", web)).unwrap();
    stream
        .write_all(b"GET / HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n")
        .unwrap();
    let mut page = String::new();
    let _ = stream.read_to_string(&mut page);
    assert!(
        page.starts_with("HTTP/1.") && page.contains(" 200"),
        "{}",
        &page[..page.len().min(200)]
    );
    assert!(page.contains("re_viewer"), "not the Rerun web viewer");
    assert_eq!(record.wait(), Some(0));
    let info = selfsense().arg("info").arg(&out).run_ok();
    // The preview took nothing from the recording.
    assert!(
        info.stdout.contains("recorder:  0 dropped"),
        "{}",
        info.stdout
    );
}

#[test]
fn infer_runs_on_live_ros2_topics_from_the_simulator() {
    let dir = TestDir::new();
    let ckpt = tiny_checkpoint(&dir);
    let rrd = dir.join("ros2.rrd");
    let log = dir.join("infer.log");
    let script = format!(
        r#"
timeout 60 "$SELFSENSE" sim --scene in_lab --class self --duration 40 --resolution 320x180 --fps 15 > /dev/null 2>&1 &
sim=$!
timeout 60 "$SELFSENSE" infer --source ros2 --model "{ckpt}" --max-samples 20 --save "{rrd}" > "{log}" 2>&1
kill $sim 2>/dev/null || true
"#,
        ckpt = ckpt.display(),
        rrd = rrd.display(),
        log = log.display()
    );
    let _ = selfsense_tests::in_private_network(&script).run_ok();
    let log = std::fs::read_to_string(&log).unwrap();
    assert!(log.contains("20 samples"), "{log}");
    rrd_holds(
        &rrd,
        &[
            "/camera/image",
            "/lanes/p_self",
            "/lanes/truth",
            "/joints/position/left_s0",
        ],
    );
}

/// `--bind` beyond loopback serves the unauthenticated viewer and proxy to
/// the network: it says so on stderr, and the printed URL names an address
/// other machines can use, not 127.0.0.1. Loopback, the default, is quiet.
#[test]
fn binding_beyond_loopback_warns_and_prints_a_reachable_url() {
    let dir = TestDir::new();
    let session = dir.join("session.mcap");
    let _facts = selfsense_tests::fixtures::write_reference_session(
        &session,
        selfsense_recorder::session::ChunkCompression::None,
    );
    let script = format!(
        r#"
timeout 60 "$SELFSENSE" review "{session}" --bind 0.0.0.0 --exit-when-done > "{dir}/any.out" 2> "{dir}/any.err"
timeout 60 "$SELFSENSE" review "{session}" --exit-when-done > "{dir}/loopback.out" 2> "{dir}/loopback.err"
"#,
        session = session.display(),
        dir = dir.path().display()
    );
    let _ = selfsense_tests::in_private_network(&script).run_ok();
    let read = |name: &str| std::fs::read_to_string(dir.join(name)).unwrap();
    let err = read("any.err");
    assert!(
        err.contains("warning: --bind 0.0.0.0")
            && err.contains("every network interface")
            && err.contains("no authentication"),
        "{err}"
    );
    let hostname = std::fs::read_to_string("/proc/sys/kernel/hostname").unwrap();
    let host = hostname.trim();
    let out = read("any.out");
    let url = out
        .lines()
        .find_map(|l| l.strip_prefix("web viewer: "))
        .unwrap_or_else(|| panic!("no URL in {out}"));
    assert!(url.starts_with(&format!("http://{host}:9090/")), "{url}");
    assert!(url.contains(&format!("{host}:9876/proxy")), "{url}");
    assert!(
        !url.contains("127.0.0.1") && !url.contains("0.0.0.0"),
        "{url}"
    );

    assert!(
        !read("loopback.err").contains("warning: --bind"),
        "{}",
        read("loopback.err")
    );
    assert!(
        read("loopback.out").contains("web viewer: http://127.0.0.1:9090/"),
        "{}",
        read("loopback.out")
    );
}
