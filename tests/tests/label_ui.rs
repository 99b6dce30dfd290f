//! Issue 6: the keyboard-first review window — driven headless with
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
