//! The keyboard-first review window — driven headless with
//! `egui_kittest` (keys and clicks, then the label store checked), shown for
//! real under Xvfb (a screenshot that is not blank), and killed while it
//! saves (nothing saved is lost).

#![allow(clippy::unwrap_used, reason = "test helpers panic on purpose")]

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use egui::{Key, Modifiers};
use egui_kittest::Harness;
use egui_kittest::kittest::Queryable as _;
use selfsense_labeler::store::LabelStore;
use selfsense_labeler::ui::{self, LabelOptions, LabelWindow, WindowOptions};
use selfsense_labeler::{Provenance, Tag};
use selfsense_tests::{Cmd, TestDir, record_sim, selfsense, workspace_root};

/// A 12 s self session (the arms come into view after about 8 s), labelled
/// automatically; 180 samples at 15 fps.
fn labelled_session(dir: &TestDir) -> PathBuf {
    let path = dir.join("self.mcap");
    let _ = record_sim(
        &path,
        &[
            "--scene",
            "in_lab",
            "--class",
            "self",
            "--seed",
            "5",
            "--resolution",
            "320x180",
            "--mono",
            "--duration",
            "12",
        ],
    );
    let _ = selfsense().arg("label").arg(&path).arg("--auto").run_ok();
    path
}

fn window(session: &Path) -> Harness<'static, LabelWindow> {
    let (review, _) = ui::open(session, &LabelOptions::default()).unwrap();
    let ctx = egui::Context::default();
    let window = LabelWindow::new(&ctx, review, WindowOptions::default()).unwrap();
    let mut harness = Harness::builder()
        .with_size(egui::vec2(1280.0, 800.0))
        .build_ui_state(|ui, w: &mut LabelWindow| w.ui(ui), window);
    // The first frame comes from the decoder thread.
    let started = Instant::now();
    while !harness.state().frame_shown() {
        assert!(
            started.elapsed() < Duration::from_secs(20),
            "the first frame was never shown: {}",
            harness.state().status()
        );
        std::thread::sleep(Duration::from_millis(10));
        harness.step();
    }
    harness
}

fn press(harness: &mut Harness<'_, LabelWindow>, key: Key, times: usize) {
    for _ in 0..times {
        harness.key_press(key);
        harness.step();
    }
}

fn press_with(
    harness: &mut Harness<'_, LabelWindow>,
    modifiers: Modifiers,
    key: Key,
    times: usize,
) {
    for _ in 0..times {
        harness.key_press_modifiers(modifiers, key);
        harness.step();
    }
}

fn tag(harness: &Harness<'_, LabelWindow>, i: usize) -> Option<(Tag, Provenance)> {
    harness
        .state()
        .review()
        .label(i)
        .map(|l| (l.tag, l.provenance))
}

fn saved_tags(session: &Path) -> std::collections::BTreeMap<u64, (Tag, Provenance)> {
    LabelStore::open_for(session)
        .unwrap()
        .current()
        .into_iter()
        .map(|(k, l)| (k, (l.tag, l.provenance)))
        .collect()
}

#[test]
fn keys_tag_ranges_undo_redo_and_jump_and_every_change_is_saved() {
    let dir = TestDir::new();
    let session = labelled_session(&dir);
    let mut h = window(&session);
    let n = h.state().review().len();
    assert!(n >= 150, "{n} samples");
    assert_eq!(h.state().review().cursor(), 0);
    assert_eq!(tag(&h, 0).unwrap().1, Provenance::AutoKinematics);

    // E on sample 0, then Shift+→ ×9 extends environment over 0..=9.
    press(&mut h, Key::E, 1);
    press_with(&mut h, Modifiers::SHIFT, Key::ArrowRight, 9);
    assert_eq!(h.state().review().selection(), Some(0..=9));
    for i in 0..=9 {
        assert_eq!(
            tag(&h, i),
            Some((Tag::Environment, Provenance::Manual)),
            "sample {i}"
        );
    }
    // → drops the selection; S then Shift+→ ×4 tags 10..=14 self.
    press(&mut h, Key::ArrowRight, 1);
    assert_eq!(h.state().review().selection(), None);
    press(&mut h, Key::S, 1);
    press_with(&mut h, Modifiers::SHIFT, Key::ArrowRight, 4);
    for i in 10..=14 {
        assert_eq!(
            tag(&h, i),
            Some((Tag::SelfInView, Provenance::Manual)),
            "sample {i}"
        );
    }
    assert_eq!(
        tag(&h, 15).unwrap().1,
        Provenance::AutoKinematics,
        "15 untouched"
    );
    // K steps on, J back; 15..=19 environment by a range tag: select, then E.
    press(&mut h, Key::K, 2);
    press(&mut h, Key::J, 1);
    assert_eq!(h.state().review().cursor(), 15);
    press_with(&mut h, Modifiers::SHIFT, Key::ArrowRight, 4);
    press(&mut h, Key::E, 1);
    for i in 15..=19 {
        assert_eq!(tag(&h, i).unwrap().0, Tag::Environment, "sample {i}");
    }

    // Undo takes the last range back to what it was before; redo reapplies.
    let before_undo = tag(&h, 17);
    press_with(&mut h, Modifiers::COMMAND, Key::Z, 1);
    assert_eq!(
        tag(&h, 17).unwrap().0,
        Tag::SelfInView,
        "the brush had tagged it self"
    );
    press_with(&mut h, Modifiers::COMMAND | Modifiers::SHIFT, Key::Z, 1);
    assert_eq!(tag(&h, 17), before_undo);

    // Segment boundaries: 0..=9 environment, 10..=14 self, 15..=19 environment.
    press(&mut h, Key::Home, 1);
    press(&mut h, Key::CloseBracket, 1);
    assert_eq!(h.state().review().cursor(), 10);
    press(&mut h, Key::CloseBracket, 1);
    assert_eq!(h.state().review().cursor(), 15);
    press(&mut h, Key::OpenBracket, 1);
    assert_eq!(h.state().review().cursor(), 10);
    press(&mut h, Key::OpenBracket, 1);
    assert_eq!(h.state().review().cursor(), 0);

    // A label against the simulator's ground truth is found by N.
    let target = 40;
    let truth = h
        .state()
        .review()
        .truth(target)
        .expect("simulator sessions have ground truth");
    let wrong = if truth == Tag::SelfInView {
        Key::E
    } else {
        Key::S
    };
    press(&mut h, Key::Home, 1);
    press(&mut h, Key::ArrowRight, target);
    press(&mut h, wrong, 1);
    assert_eq!(
        h.state().review().attention(target),
        Some(ui::review::Attention::Truth)
    );
    press(&mut h, Key::Home, 1);
    press(&mut h, Key::PageDown, 1); // one second on: 15 samples
    assert_eq!(h.state().review().cursor(), 15);
    let expected = (16..n)
        .find(|&i| h.state().review().attention(i).is_some())
        .unwrap();
    assert!(expected <= target, "{expected}");
    press(&mut h, Key::N, 1);
    assert_eq!(h.state().review().cursor(), expected);
    // Repeated N reaches the planted disagreement.
    let mut presses = 0;
    while h.state().review().cursor() != target {
        press(&mut h, Key::N, 1);
        presses += 1;
        assert!(presses < 40, "N never reached sample {target}");
    }
    assert!(
        h.state().status().contains("ground truth"),
        "{}",
        h.state().status()
    );

    // The mouse: the buttons by their labels, the timeline by clicking it.
    h.get_by_label("Self (S)").click();
    h.step();
    assert_eq!(tag(&h, target).unwrap().0, Tag::SelfInView);
    h.get_by_label("Environment (E)").click();
    h.step();
    assert_eq!(tag(&h, target).unwrap().0, Tag::Environment);
    h.get_by_label("Keys (?)").click();
    h.run_steps(4);
    assert!(h.state().help_shown());
    assert!(
        h.query_by_label_contains("segment boundary").is_some(),
        "the key map is drawn: {:#?}",
        h.root()
    );
    press(&mut h, Key::Escape, 1);
    assert!(!h.state().help_shown());
    let timeline = h.get_by_label("timeline").rect();
    h.get_by_label("timeline").click();
    h.step();
    let middle = h.state().review().cursor();
    assert!(
        middle.abs_diff(n / 2) <= 2,
        "clicked the middle, got {middle} of {n}"
    );
    // Drag from a quarter to three quarters selects that range.
    let at = |f: f32| egui::pos2(timeline.left() + f * timeline.width(), timeline.center().y);
    h.hover_at(at(0.25));
    h.step();
    h.drag_at(at(0.25));
    h.step();
    for f in [0.3, 0.5, 0.75] {
        h.hover_at(at(f));
        h.step();
    }
    h.drop_at(at(0.75));
    h.step();
    let selection = h.state().review().selection().expect("a dragged selection");
    assert!(selection.start().abs_diff(n / 4) <= 2, "{selection:?}");
    assert!(selection.end().abs_diff(3 * n / 4) <= 2, "{selection:?}");

    // Everything shown was saved as it was made: the store on disk agrees.
    let on_screen: Vec<_> = (0..n).map(|i| tag(&h, i)).collect();
    let stamps: Vec<u64> = h
        .state()
        .review()
        .index()
        .samples
        .iter()
        .map(|s| s.stamp_nanos)
        .collect();
    let saved = saved_tags(&session);
    for (i, stamp) in stamps.iter().enumerate() {
        assert_eq!(saved.get(stamp).copied(), on_screen[i], "sample {i}");
    }

    // Reopening restores the position and the selection.
    let cursor = h.state().review().cursor();
    drop(h);
    let h = window(&session);
    assert_eq!(h.state().review().cursor(), cursor);
    assert_eq!(h.state().review().selection(), Some(selection));
    assert_eq!(tag(&h, 12), Some((Tag::SelfInView, Provenance::Manual)));
}

/// Runs `script` with a virtual X display (`xvfb-run`, software GL).
fn under_xvfb(script: &str) -> Cmd {
    Cmd::new("xvfb-run")
        .args(["-a", "-s", "-screen 0 1280x800x24", "bash", "-c", script])
        .env("LIBGL_ALWAYS_SOFTWARE", "1")
}

#[test]
fn the_window_renders_under_xvfb() {
    let dir = TestDir::new();
    let session = labelled_session(&dir);
    let shot = dir.join("label-window.png");
    let out = under_xvfb(&format!(
        "{} label {} --at 11 --screenshot {}",
        selfsense_tests::selfsense_path().display(),
        session.display(),
        shot.display()
    ))
    .run();
    assert_eq!(out.code, Some(0), "{}\n{}", out.stdout, out.stderr);
    let image = image::open(&shot).unwrap().to_rgb8();
    assert!(
        image.width() >= 1000 && image.height() >= 600,
        "{:?}",
        image.dimensions()
    );
    // Not blank: many distinct colours, and the label colours of the timeline.
    let mut colours = std::collections::HashSet::new();
    for p in image.pixels() {
        colours.insert(p.0);
    }
    assert!(colours.len() > 500, "{} distinct colours", colours.len());
    // Eleven seconds in, the arms are in view: the kinematic projection is
    // drawn in its colours (green left arm, yellow right arm).
    let projected = image
        .pixels()
        .filter(|p| matches!(p.0, [80, 255, 160] | [255, 230, 80]))
        .count();
    assert!(projected > 50, "{projected} pixels of projected arm");
    let artifacts = workspace_root().join("target/test-artifacts");
    std::fs::create_dir_all(&artifacts).unwrap();
    std::fs::copy(&shot, artifacts.join("label-window.png")).unwrap();
}

/// The window under Xvfb, its keys typed by `xdotool` (real X key events),
/// killed with SIGKILL at moments spread over the typing; after each kill the
/// label store opens and holds every change the window had reported saved.
#[test]
fn a_kill_while_saving_loses_no_saved_label() {
    let dir = TestDir::new();
    let session = labelled_session(&dir);
    let mut reported_before = 1; // the automatic labels are change 1
    for (round, delay) in [1.3, 2.1, 2.9].into_iter().enumerate() {
        let log = dir.join(&format!("window-{round}.log"));
        let script = format!(
            r#"
            {exe} -v label {session} 2> {log} &
            pid=$!
            win=$(xdotool search --sync --onlyvisible --name 'selfsense label' | head -n 1)
            xdotool windowfocus --sync "$win" || true
            xdotool mousemove --window "$win" 400 300
            (for i in $(seq 1 2000); do xdotool key --delay 2 e shift+Right shift+Right s shift+Right Right; done) &
            typist=$!
            sleep {delay}
            kill -KILL $pid
            kill $typist
            wait $pid
            echo "window exit $?"
            "#,
            exe = selfsense_tests::selfsense_path().display(),
            session = session.display(),
            log = log.display(),
        );
        let out = under_xvfb(&script).run();
        assert!(
            out.stdout.contains("window exit 137"),
            "round {round}: the window was not killed: {}\n{}",
            out.stdout,
            out.stderr
        );
        let reported: Vec<u64> = std::fs::read_to_string(&log)
            .unwrap()
            .lines()
            .filter_map(|l| l.split("saved change ").nth(1))
            .filter_map(|rest| rest.split(':').next()?.parse().ok())
            .collect();
        let last = *reported.last().unwrap_or_else(|| {
            panic!(
                "round {round}: the window reported no saved change:\n{}",
                std::fs::read_to_string(&log).unwrap()
            )
        });
        assert!(last > reported_before, "round {round}: no new change saved");
        // The store opens (a torn last line is cut off) and has every
        // reported change, in effect.
        let store = LabelStore::open_for(&session).unwrap();
        let history = store.history();
        for id in reported_before + 1..=last {
            let item = history.iter().find(|h| h.id == id).unwrap_or_else(|| {
                panic!("round {round}: change {id} was reported saved but is lost")
            });
            assert!(item.applied, "change {id}");
            assert_eq!(item.change.provenance, Provenance::Manual);
        }
        reported_before = history.last().unwrap().id;
    }
    // And the labels are still usable by everything else.
    let export = dir.join("labels.csv");
    let _ = selfsense()
        .arg("label")
        .arg(&session)
        .arg("--export")
        .arg(&export)
        .run_ok();
    assert!(std::fs::read_to_string(&export).unwrap().contains("manual"));
}

/// The window saving onto a full disk (a tmpfs filled up), then with room
/// again: the failed saves leave nothing behind that the next save joins
/// onto, every save the window reported afterwards is in the sidecar, and
/// the sidecar stays readable by every command.
#[test]
fn a_full_disk_under_the_window_leaves_a_readable_sidecar() {
    let dir = TestDir::new();
    let session = labelled_session(&dir);
    let fs = dir.join("fs");
    std::fs::create_dir(&fs).unwrap();
    let log = dir.join("window.log");
    let script = format!(
        r#"
        mount -t tmpfs -o size=64m tmpfs "{fs}"
        cp "{session}" "{session}.labels.ndjson" "{fs}/"
        dd if=/dev/zero of="{fs}/fill" bs=4k 2> /dev/null || true
        xvfb-run -a -s "-screen 0 1280x800x24" bash -c '
            "$SELFSENSE" -v label "{fs}/self.mcap" 2> "{log}" &
            pid=$!
            win=$(xdotool search --sync --onlyvisible --name "selfsense label" | head -n 1)
            xdotool windowfocus --sync "$win" || true
            xdotool mousemove --window "$win" 400 300
            for i in $(seq 1 14); do xdotool key --delay 40 s e Right; done
            sleep 1
            rm "{fs}/fill"
            for i in 1 2; do xdotool key --delay 40 Right e s; done
            sleep 2
            kill $pid
            wait $pid || true
        '
        "$SELFSENSE" label "{fs}/self.mcap" --export "{dir}/labels.csv" > "{dir}/export.out" 2>&1
        echo "export exit $?" >> "{dir}/export.out"
        cp "{fs}/self.mcap.labels.ndjson" "{dir}/final.ndjson"
        umount "{fs}"
        "#,
        fs = fs.display(),
        session = session.display(),
        log = log.display(),
        dir = dir.path().display(),
    );
    let out = Cmd::new("/usr/bin/unshare")
        .args(["-m", "bash", "-c", &script])
        .env("SELFSENSE", selfsense_tests::selfsense_path())
        .env("LIBGL_ALWAYS_SOFTWARE", "1")
        .run();
    let window = std::fs::read_to_string(&log).unwrap_or_default();
    let export = std::fs::read_to_string(dir.join("export.out")).unwrap_or_default();
    assert!(
        export.contains("export exit 0"),
        "the sidecar is unreadable after the full disk:\n{export}\n{window}\n{}",
        out.stderr
    );
    assert!(
        window.contains("No space left on device"),
        "no save failed on the full disk:\n{window}"
    );
    // Every change the window reported saved is in the sidecar, in effect.
    let reported: Vec<u64> = window
        .lines()
        .filter_map(|l| l.split("saved change ").nth(1))
        .filter_map(|rest| rest.split(':').next()?.parse().ok())
        .collect();
    assert!(
        !reported.is_empty(),
        "nothing saved once there was room:\n{window}"
    );
    let sidecar = dir.join("s.mcap.labels.ndjson");
    std::fs::copy(dir.join("final.ndjson"), &sidecar).unwrap();
    let id = selfsense_recorder::session::SessionReader::open(&session)
        .unwrap()
        .require_description()
        .unwrap()
        .session_id
        .clone();
    let store = LabelStore::read(&sidecar, &id).unwrap();
    for id in reported {
        let item = store
            .history()
            .iter()
            .find(|h| h.id == id)
            .unwrap_or_else(|| panic!("change {id} was reported saved but is not in the sidecar"));
        assert!(item.applied, "change {id}");
    }
}

/// The recorder's sample table (read from the summary, so a long session
/// opens without reading its data) lists exactly what a full read finds; a
/// file without one (a recovered copy) is read the long way to the same.
#[test]
fn the_sample_table_lists_what_a_full_read_finds() {
    use selfsense_labeler::ui::index::SampleIndex;
    use selfsense_recorder::session::samples::read_sample_table;

    let dir = TestDir::new();
    let session = labelled_session(&dir);
    let table = read_sample_table(&session)
        .unwrap()
        .expect("the recorder writes a sample table");
    let fast = SampleIndex::build(&session).unwrap();
    let slow = SampleIndex::scan(&session).unwrap();
    assert_eq!(table.rows.len(), slow.len());
    assert_eq!(fast.samples, slow.samples);
    assert_eq!(fast.joint_names, slow.joint_names);
    assert_eq!(fast.image_topic, slow.image_topic);
    assert_eq!(fast.camera_info, slow.camera_info);
    assert!(fast.camera_info.is_some());
    for (a, b) in [
        (&fast.position, &slow.position),
        (&fast.velocity, &slow.velocity),
        (&fast.effort, &slow.effort),
    ] {
        assert_eq!(a, b);
    }
    assert!(fast.position.iter().any(|p| *p != 0.0));
    let with_truth = fast.samples.iter().filter(|s| s.truth.is_some()).count();
    assert!(
        with_truth + 2 >= fast.len(),
        "{with_truth} of {} with ground truth",
        fast.len()
    );

    let recovered = dir.join("recovered.mcap");
    let _ = selfsense()
        .arg("recover")
        .arg(&session)
        .arg("-o")
        .arg(&recovered)
        .run_ok();
    assert!(read_sample_table(&recovered).unwrap().is_none());
    assert_eq!(
        SampleIndex::build(&recovered).unwrap().samples,
        slow.samples
    );
}

/// With a predictions file the timeline gains the model's row and `N`
/// stops where the label and the model disagree; `O` opens Rerun.
#[test]
fn predictions_show_beside_the_labels_and_n_finds_disagreements() {
    let dir = TestDir::new();
    let session = labelled_session(&dir);
    let labels: Vec<_> = LabelStore::open_for(&session)
        .unwrap()
        .current()
        .into_values()
        .collect();
    // A model that always says environment.
    let predictions: Vec<_> = labels
        .iter()
        .map(|l| selfsense_labeler::Label {
            tag: Tag::Environment,
            confidence: 0.8,
            provenance: Provenance::Model,
            ..l.clone()
        })
        .collect();
    let file = dir.join("predictions.csv");
    selfsense_labeler::exchange::export(&predictions, &file).unwrap();
    let options = LabelOptions {
        predictions: Some(file),
        ..LabelOptions::default()
    };
    let (review, _) = ui::open(&session, &options).unwrap();
    assert!(review.has_predictions());
    let first_self = (0..review.len())
        .find(|&i| review.label(i).unwrap().tag == Tag::SelfInView)
        .expect("the arms come into view");
    assert_eq!(review.prediction(first_self), Some((Tag::Environment, 0.8)));
    // `O` hands the session to whatever opens Rerun (the app runs
    // `selfsense review` there) and shows where it went.
    let opened = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let seen = std::sync::Arc::clone(&opened);
    let options = WindowOptions {
        open_in_rerun: Some(Box::new(move |path: &Path| {
            seen.lock().unwrap().push(path.to_owned());
            Ok("http://127.0.0.1:9/?url=test".to_owned())
        })),
        ..WindowOptions::default()
    };
    let ctx = egui::Context::default();
    let window = LabelWindow::new(&ctx, review, options).unwrap();
    let mut h = Harness::builder()
        .with_size(egui::vec2(1280.0, 800.0))
        .build_ui_state(|ui, w: &mut LabelWindow| w.ui(ui), window);
    h.step();
    press(&mut h, Key::O, 1);
    assert_eq!(*opened.lock().unwrap(), vec![session.clone()]);
    assert!(
        h.state().status().contains("http://127.0.0.1:9/"),
        "{}",
        h.state().status()
    );
    press(&mut h, Key::Home, 1);
    // N from the start stops at the first sample needing a look; the first
    // self-labelled one disagrees with the model.
    let expected = (1..h.state().review().len())
        .find(|&i| h.state().review().attention(i).is_some())
        .unwrap();
    assert!(expected <= first_self);
    press(&mut h, Key::N, 1);
    assert_eq!(h.state().review().cursor(), expected);
    assert_eq!(
        h.state().review().attention(first_self),
        Some(ui::review::Attention::Prediction)
    );
}
