//! `selfsense label SESSION`: the keyboard-first review window.
//!
//! * [`index`]: the session's samples, joint states and ground truth, read
//!   once when the window opens;
//! * [`review`]: the cursor, selection and what each key does to the labels —
//!   every change goes to the label store (appended and synced) before the
//!   key's action returns, so a kill loses nothing saved;
//! * [`frames`]: frames decoded ahead on a background thread, bounded cache;
//! * `window` (with the `window` feature): the egui window drawing it all.
//!
//! The window is plain egui: `window::LabelWindow::ui` draws into any
//! `egui::Ui`, which is how the headless tests (`egui_kittest`) drive it.

pub mod frames;
pub mod index;
pub mod review;
#[cfg(feature = "window")]
pub mod window;

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

#[cfg(feature = "window")]
use crate::error::Error;
use crate::error::Result;
use crate::label::Label;

#[cfg(feature = "window")]
pub use window::{KEYS, LabelWindow, OpenInRerun, WindowOptions};

/// What `selfsense label SESSION` was asked for.
#[derive(Default)]
pub struct LabelOptions {
    /// A model's predictions (label exchange format: `stamp_nanos`, `tag`,
    /// `confidence`), shown beside the labels.
    pub predictions: Option<PathBuf>,
    /// Below this confidence `N` stops at an automatic label.
    pub low_confidence: Option<f32>,
    /// Start at the sample this many seconds into the session (instead of
    /// where the last review left off).
    pub start_at_s: Option<f64>,
    /// The window's own options.
    #[cfg(feature = "window")]
    pub window: WindowOptions,
}

/// Opens the session's samples and labels (what the window needs before its
/// first frame). Returns the review and how long it took.
pub fn open(session: &Path, options: &LabelOptions) -> Result<(review::Review, f64)> {
    let started = Instant::now();
    let index = Arc::new(index::SampleIndex::build(session)?);
    let predictions: Option<Vec<Label>> = options
        .predictions
        .as_deref()
        .map(crate::exchange::import)
        .transpose()?;
    let mut review = review::Review::open(index, predictions.as_deref())?;
    if let Some(t) = options.low_confidence {
        review.set_low_confidence(t);
    }
    if let Some(at) = options.start_at_s {
        let index = review.index();
        let i = (0..index.len())
            .find(|&i| index.time_s(i) >= at)
            .unwrap_or(index.len() - 1);
        review.seek(i);
    }
    Ok((review, started.elapsed().as_secs_f64()))
}

/// Opens the window on `session` and runs it until it is closed.
#[cfg(feature = "window")]
pub fn run(session: &Path, mut options: LabelOptions) -> Result<()> {
    if std::env::var_os("DISPLAY").is_none() && std::env::var_os("WAYLAND_DISPLAY").is_none() {
        return Err(Error::InvalidArgument(
            "no display to open the review window on (DISPLAY is not set): run it in a desktop session, or under `xvfb-run`; `selfsense label SESSION --auto` labels without a window".to_owned(),
        ));
    }
    let (review, seconds) = open(session, &options)?;
    tracing::info!(
        "opened {} samples of {} in {seconds:.2} s",
        review.len(),
        session.display()
    );
    let screenshot = options.window.screenshot.clone();
    let window_options = std::mem::take(&mut options.window);
    let title = format!(
        "selfsense label — {}",
        session.file_name().unwrap_or_default().to_string_lossy()
    );
    let native = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_title(title)
            .with_inner_size([1280.0, 800.0]),
        ..eframe::NativeOptions::default()
    };
    let shared = Arc::new(std::sync::Mutex::new(None::<Result<(), String>>));
    let shared_app = Arc::clone(&shared);
    eframe::run_native(
        "selfsense-label",
        native,
        Box::new(move |cc| {
            let window = LabelWindow::new(&cc.egui_ctx, review, window_options)?;
            Ok(Box::new(App {
                window,
                outcome: shared_app,
            }))
        }),
    )
    .map_err(|e| Error::InvalidArgument(format!("the review window failed: {e}")))?;
    if let Some(path) = screenshot {
        let result = shared.lock().ok().and_then(|mut r| r.take());
        match result {
            Some(Ok(())) => tracing::info!("screenshot saved to {}", path.display()),
            Some(Err(e)) => return Err(Error::InvalidArgument(e)),
            None => {
                return Err(Error::InvalidArgument(format!(
                    "the window closed before its screenshot ({}) was taken",
                    path.display()
                )));
            }
        }
    }
    Ok(())
}

#[cfg(feature = "window")]
struct App {
    window: LabelWindow,
    outcome: Arc<std::sync::Mutex<Option<Result<(), String>>>>,
}

#[cfg(feature = "window")]
impl eframe::App for App {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        self.window.ui(ui);
        if let Some(result) = self.window.screenshot_result()
            && let Ok(mut slot) = self.outcome.lock()
        {
            *slot = Some(result);
        }
    }
}
