//! `selfsense bench sim`.

use std::hint::black_box;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

use selfsense::println;
use selfsense_body::meshes::RobotLook;
use selfsense_recorder::session::SessionClass;
use selfsense_recorder::sim::rig::Rig;
use selfsense_recorder::sim::{SceneKind, SimConfig, SimSource};

use super::rate;

pub(super) fn sim(budget: Duration) -> anyhow::Result<ExitCode> {
    const GOAL_FPS: f64 = 60.0;
    let (width, height) = (1280u32, 720u32);
    // Baseline: the least any renderer must do per frame — fill a 720p
    // BGRA buffer and copy it once (what publishing or writing costs).
    let frame_bytes = (width * height * 4) as usize;
    let mut source_buf = vec![0u8; frame_bytes];
    let baseline = rate(budget, |n| {
        source_buf.fill(n as u8);
        let copy = source_buf.clone();
        black_box(copy);
    });
    let mut rows = Vec::new();
    let (ideal, realistic) = (Arc::new(Rig::ideal()), Arc::new(Rig::realistic()));
    let cases = [
        (
            "left eye, primitives look",
            false,
            RobotLook::Primitives,
            &ideal,
        ),
        (
            "stereo pair, primitives look",
            true,
            RobotLook::Primitives,
            &ideal,
        ),
        ("left eye, mesh look", false, RobotLook::Meshes, &ideal),
        ("stereo pair, mesh look", true, RobotLook::Meshes, &ideal),
        (
            "stereo pair, mesh look, realistic rig",
            true,
            RobotLook::Meshes,
            &realistic,
        ),
    ];
    for (label, stereo, look, rig) in cases {
        let mut source = SimSource::new(SimConfig {
            scene: SceneKind::FrontComputers,
            class: SessionClass::SelfInView,
            seed: 7,
            fps: 60,
            duration_secs: 60.0,
            width,
            height,
            stereo,
            look,
            rig: Arc::clone(rig),
            ..SimConfig::default()
        })?;
        // Frames across moves and goals, so arm coverage varies as in a session.
        let fps = rate(budget, |n| {
            let frame = source.frame_at((n % 3000) as f64 / 50.0);
            black_box(frame);
        });
        rows.push((label, fps));
    }
    println!("## selfsense bench sim — 1280×720 bgra8, one core\n");
    println!("| measurement | frames/s | vs 60 fps goal | vs fill+copy baseline |");
    println!("|---|---|---|---|");
    println!("| baseline: fill + copy one 720p frame | {baseline:.0} | — | 1.00× |");
    for (label, fps) in rows {
        println!(
            "| simulator, {label} (render, exposure, noise, ground truth) | {fps:.1} | {:.2}× | {:.3}× |",
            fps / GOAL_FPS,
            fps / baseline
        );
    }
    Ok(ExitCode::SUCCESS)
}
