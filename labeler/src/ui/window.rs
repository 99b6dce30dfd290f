//! The review window, drawn with egui: the frame with the arms' kinematic
//! projection over it, the joint plots, the timeline strip, and the keys.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use egui::{Color32, Key, Modifiers, Pos2, Rect, Sense, Stroke, TextureHandle, Vec2};

use crate::auto::ArmProjector;
use crate::label::{Provenance, Tag};
use crate::ui::frames::FrameCache;
use crate::ui::review::{Attention, Review};

/// What "Open in Rerun" does: given the session, it shows it (with its
/// labels, as saved) in the Rerun viewer and says where, e.g. the web
/// viewer's address. The app provides it; the labeller does not link Rerun.
pub type OpenInRerun = Box<dyn FnMut(&Path) -> Result<String, String>>;

/// The key map, as `?` shows it.
pub const KEYS: &[(&str, &str)] = &[
    (
        "S / E",
        "tag the current sample (or the selection) self / environment",
    ),
    (
        "Shift + Left / Right",
        "extend the selection and tag it with the last tag",
    ),
    ("Left / Right or J / K", "previous / next sample"),
    ("Page Up / Page Down", "one second back / on"),
    ("Home / End", "first / last sample"),
    ("[ / ]", "previous / next segment boundary"),
    (
        "N / Shift + N",
        "next / previous sample to check (disagreement, low confidence, unlabelled)",
    ),
    (
        "Ctrl + Z / Ctrl + Shift + Z",
        "undo / redo (Ctrl + Y redoes too)",
    ),
    ("Space", "play / pause at the recorded rate"),
    ("Esc", "drop the selection"),
    ("P", "show / hide the arms' kinematic projection"),
    ("O", "open the session with its labels in Rerun"),
    ("?", "show / hide this key map"),
    (
        "mouse",
        "click the timeline to seek, drag on it to select a range",
    ),
];

const SELF_COLOUR: Color32 = Color32::from_rgb(230, 120, 40);
const ENVIRONMENT_COLOUR: Color32 = Color32::from_rgb(60, 140, 220);
const UNLABELLED_COLOUR: Color32 = Color32::from_gray(70);
const ATTENTION_COLOUR: Color32 = Color32::from_rgb(230, 40, 60);

fn tag_colour(tag: Tag) -> Color32 {
    match tag {
        Tag::SelfInView => SELF_COLOUR,
        Tag::Environment => ENVIRONMENT_COLOUR,
    }
}

/// Options of the window.
#[derive(Default)]
pub struct WindowOptions {
    /// Frames kept decoded.
    pub cache_frames: Option<usize>,
    /// What "Open in Rerun" runs.
    pub open_in_rerun: Option<OpenInRerun>,
    /// Take a screenshot of the window to this PNG once the first frame is
    /// shown, then close.
    pub screenshot: Option<PathBuf>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Action {
    Tag(Tag),
    Extend(isize),
    Step(isize),
    Seek(usize),
    PreviousBoundary,
    NextBoundary,
    Attention(bool),
    Undo,
    Redo,
    Play,
    Escape,
    Projection,
    Rerun,
    Help,
}

struct Screenshot {
    path: PathBuf,
    first_shown: Option<Instant>,
    requested: bool,
    result: Arc<Mutex<Option<Result<(), String>>>>,
}

/// The window's state.
pub struct LabelWindow {
    review: Review,
    frames: FrameCache,
    texture: Option<(usize, TextureHandle)>,
    projector: Option<ArmProjector>,
    show_projection: bool,
    show_help: bool,
    direction: isize,
    playing: Option<(Instant, usize)>,
    status: String,
    open_in_rerun: Option<OpenInRerun>,
    rerun_address: Option<String>,
    screenshot: Option<Screenshot>,
    last_view_save: Instant,
    timeline: Option<(u64, usize, Vec<Column>)>,
}

#[derive(Clone, Copy)]
struct Column {
    tag: Option<Tag>,
    manual: bool,
    attention: bool,
    prediction: Option<Tag>,
}

impl LabelWindow {
    /// A window over `review`; `ctx` is woken when frames arrive.
    pub fn new(ctx: &egui::Context, review: Review, options: WindowOptions) -> crate::Result<Self> {
        let index = Arc::clone(review.index());
        let wake = {
            let ctx = ctx.clone();
            move || ctx.request_repaint()
        };
        let frames = FrameCache::start(
            &index.path,
            &index.image_topic,
            index.samples.iter().map(|s| s.image_log_time).collect(),
            options.cache_frames.unwrap_or(48),
            wake,
        )?;
        let projector = match index.camera_info.as_ref().map(ArmProjector::new) {
            Some(Ok(p)) => Some(p),
            Some(Err(e)) => {
                tracing::warn!("no kinematic projection: {e}");
                None
            }
            None => None,
        };
        let counts = review.attention_counts();
        let status = format!(
            "{} samples; to check: {}",
            review.len(),
            counts
                .iter()
                .filter(|(_, n)| *n > 0)
                .map(|(a, n)| format!("{n} {}", a.describe()))
                .collect::<Vec<_>>()
                .join(", ")
        );
        Ok(Self {
            review,
            frames,
            texture: None,
            show_projection: projector.is_some(),
            projector,
            show_help: false,
            direction: 1,
            playing: None,
            status,
            open_in_rerun: options.open_in_rerun,
            rerun_address: None,
            screenshot: options.screenshot.map(|path| Screenshot {
                path,
                first_shown: None,
                requested: false,
                result: Arc::default(),
            }),
            last_view_save: Instant::now(),
            timeline: None,
        })
    }

    /// The review state.
    #[must_use]
    pub fn review(&self) -> &Review {
        &self.review
    }

    /// The status line.
    #[must_use]
    pub fn status(&self) -> &str {
        &self.status
    }

    /// Whether the current frame is on screen (not still decoding).
    #[must_use]
    pub fn frame_shown(&self) -> bool {
        self.texture
            .as_ref()
            .is_some_and(|(i, _)| *i == self.review.cursor())
    }

    /// Whether the key map is showing.
    #[must_use]
    pub fn help_shown(&self) -> bool {
        self.show_help
    }

    /// The screenshot's outcome, once taken.
    #[must_use]
    pub fn screenshot_result(&self) -> Option<Result<(), String>> {
        self.screenshot
            .as_ref()
            .and_then(|s| s.result.lock().ok().and_then(|r| r.clone()))
    }

    /// Draws one frame of the window and handles its input.
    pub fn ui(&mut self, ui: &mut egui::Ui) {
        let page = self.review.index().rate_hz().round().max(1.0) as isize;
        let mut actions = keys(ui, page);
        self.frames.poll();
        self.advance_playback(ui);

        egui::Panel::top("header").show(ui, |ui| self.header(ui, &mut actions));
        egui::Panel::bottom("timeline").show(ui, |ui| self.footer(ui, &mut actions));
        egui::Panel::right("plots")
            .default_size(380.0)
            .resizable(true)
            .show(ui, |ui| self.plots(ui));
        egui::CentralPanel::default().show(ui, |ui| self.frame(ui));
        if self.show_help {
            let mut open = true;
            egui::Window::new("Keys")
                .open(&mut open)
                .collapsible(false)
                .show(ui.ctx(), |ui| {
                    egui::Grid::new("keys").striped(true).show(ui, |ui| {
                        for (key, what) in KEYS {
                            ui.strong(*key);
                            ui.label(*what);
                            ui.end_row();
                        }
                    });
                });
            self.show_help &= open;
        }
        for action in actions {
            self.act(action);
        }
        self.request_frames();
        if self.last_view_save.elapsed() > Duration::from_millis(300) {
            self.last_view_save = Instant::now();
            if let Err(e) = self.review.save_view() {
                self.status = e.to_string();
            }
        }
        self.screenshot_step(ui.ctx());
    }

    fn act(&mut self, action: Action) {
        let outcome: Result<Option<String>, String> = match action {
            Action::Tag(tag) => self
                .review
                .tag(tag)
                .map(|n| Some(self.saved(n, tag)))
                .map_err(|e| e.to_string()),
            Action::Extend(delta) => {
                self.direction = delta.signum();
                let result = self.review.extend(delta);
                let brush = self.review.brush().unwrap_or(Tag::SelfInView);
                result
                    .map(|n| Some(self.saved(n, brush)))
                    .map_err(|e| e.to_string())
            }
            Action::Step(delta) => {
                self.direction = delta.signum();
                self.playing = None;
                self.review.step(delta);
                Ok(None)
            }
            Action::Seek(i) => {
                self.direction = if i < self.review.cursor() { -1 } else { 1 };
                self.review.seek(i);
                Ok(None)
            }
            Action::PreviousBoundary => {
                self.review.previous_boundary();
                Ok(None)
            }
            Action::NextBoundary => {
                self.review.next_boundary();
                Ok(None)
            }
            Action::Attention(forward) => Ok(Some(match self.review.next_attention(forward) {
                Some(a) => format!("sample {}: {}", self.review.cursor() + 1, a.describe()),
                None => "nothing left to check".to_owned(),
            })),
            Action::Undo => self
                .review
                .undo()
                .map(|id| Some(format!("undid change {id}")))
                .map_err(|e| e.to_string()),
            Action::Redo => self
                .review
                .redo()
                .map(|id| Some(format!("redid change {id}")))
                .map_err(|e| e.to_string()),
            Action::Play => {
                self.playing = match self.playing {
                    Some(_) => None,
                    None => Some((Instant::now(), self.review.cursor())),
                };
                self.direction = 1;
                Ok(None)
            }
            Action::Escape => {
                if self.show_help {
                    self.show_help = false;
                } else {
                    self.review.clear_selection();
                }
                Ok(None)
            }
            Action::Projection => {
                self.show_projection = !self.show_projection && self.projector.is_some();
                Ok(None)
            }
            Action::Help => {
                self.show_help = !self.show_help;
                Ok(None)
            }
            Action::Rerun => Ok(Some(self.open_rerun())),
        };
        match outcome {
            Ok(Some(status)) => self.status = status,
            Ok(None) => {}
            Err(e) => {
                tracing::warn!("{e}");
                self.status = e;
            }
        }
    }

    fn saved(&self, n: usize, tag: Tag) -> String {
        if n == 0 {
            return format!("already {tag}");
        }
        let id = self.review.store().history().last().map_or(0, |h| h.id);
        tracing::info!("saved change {id}: {n} sample(s) {tag}");
        format!("saved change {id}: {n} sample(s) {tag}")
    }

    fn open_rerun(&mut self) -> String {
        let path = self.review.index().path.clone();
        match self.open_in_rerun.as_mut() {
            None => {
                "Open in Rerun is not available here; run `selfsense review SESSION`".to_owned()
            }
            Some(open) => match open(&path) {
                Ok(address) => {
                    self.rerun_address = Some(address.clone());
                    format!("in Rerun: {address}")
                }
                Err(e) => format!("could not open Rerun: {e}"),
            },
        }
    }

    fn advance_playback(&mut self, ui: &egui::Ui) {
        let Some((started, from)) = self.playing else {
            return;
        };
        let rate = self.review.index().rate_hz();
        let to = from + (started.elapsed().as_secs_f64() * rate) as usize;
        if to >= self.review.len() - 1 {
            self.playing = None;
        }
        // Wait for the frame rather than run ahead of the decoder.
        if self.frame_shown() || to <= self.review.cursor() {
            self.review.seek(to);
        }
        ui.ctx().request_repaint();
    }

    fn request_frames(&mut self) {
        let cursor = self.review.cursor();
        self.frames.want(cursor, self.direction);
    }

    fn header(&mut self, ui: &mut egui::Ui, actions: &mut Vec<Action>) {
        let index = Arc::clone(self.review.index());
        let i = self.review.cursor();
        ui.horizontal(|ui| {
            ui.strong(
                index
                    .path
                    .file_name()
                    .map_or_else(String::new, |n| n.to_string_lossy().into_owned()),
            );
            ui.label(format!(
                "scene {} · class {} · sample {} of {} · {:.2} s",
                index.description.scene,
                index.description.class,
                i + 1,
                index.len(),
                index.time_s(i)
            ));
        });
        ui.horizontal(|ui| {
            match self.review.label(i) {
                Some(label) => {
                    ui.colored_label(tag_colour(label.tag), format!("label: {}", label.tag));
                    ui.label(format!(
                        "({}, confidence {:.2})",
                        label.provenance.as_str(),
                        label.confidence
                    ));
                }
                None => {
                    ui.label("label: none");
                }
            }
            if let Some(t) = self.review.truth(i) {
                ui.label(format!("· ground truth: {t}"));
            }
            if let Some((t, p)) = self.review.prediction(i) {
                ui.label(format!("· model: {t} ({p:.2})"));
            }
            if let Some(a) = self.review.attention(i) {
                ui.colored_label(ATTENTION_COLOUR, format!("· {}", a.describe()));
            }
            if let Some(range) = self.review.selection() {
                ui.label(format!(
                    "· selected {} samples ({}–{})",
                    range.end() - range.start() + 1,
                    range.start() + 1,
                    range.end() + 1
                ));
            }
        });
        ui.horizontal(|ui| {
            if ui.button("Self (S)").clicked() {
                actions.push(Action::Tag(Tag::SelfInView));
            }
            if ui.button("Environment (E)").clicked() {
                actions.push(Action::Tag(Tag::Environment));
            }
            ui.separator();
            if ui.button("Undo (Ctrl+Z)").clicked() {
                actions.push(Action::Undo);
            }
            if ui.button("Redo (Ctrl+Shift+Z)").clicked() {
                actions.push(Action::Redo);
            }
            ui.separator();
            if ui.button("Next to check (N)").clicked() {
                actions.push(Action::Attention(true));
            }
            if ui
                .add_enabled(
                    self.projector.is_some(),
                    egui::Button::selectable(self.show_projection, "Projection (P)"),
                )
                .clicked()
            {
                actions.push(Action::Projection);
            }
            if ui.button("Open in Rerun (O)").clicked() {
                actions.push(Action::Rerun);
            }
            if ui.button("Keys (?)").clicked() {
                actions.push(Action::Help);
            }
        });
    }

    fn footer(&mut self, ui: &mut egui::Ui, actions: &mut Vec<Action>) {
        ui.add_space(4.0);
        self.timeline(ui, actions);
        ui.horizontal(|ui| {
            ui.label(self.status.clone());
            if let Some(address) = &self.rerun_address {
                ui.hyperlink_to("Rerun viewer", address);
            }
        });
    }

    fn columns(&mut self, width: usize) -> &[Column] {
        let n = self.review.len();
        let columns = width.clamp(1, n);
        let version = self.review.version();
        let fresh = matches!(&self.timeline, Some((v, c, _)) if *v == version && *c == columns);
        if !fresh {
            let review = &self.review;
            let summary = (0..columns)
                .map(|c| {
                    let from = c * n / columns;
                    let to = ((c + 1) * n / columns).max(from + 1);
                    let mut self_count = 0;
                    let mut env_count = 0;
                    let mut manual = false;
                    let mut attention = false;
                    let mut predicted = [0usize; 2];
                    for i in from..to {
                        if let Some(l) = review.label(i) {
                            if l.tag == Tag::SelfInView {
                                self_count += 1;
                            } else {
                                env_count += 1;
                            }
                            manual |= l.provenance == Provenance::Manual;
                        }
                        attention |= matches!(
                            review.attention(i),
                            Some(Attention::Truth | Attention::Prediction)
                        );
                        if let Some((t, _)) = review.prediction(i) {
                            predicted[usize::from(t == Tag::SelfInView)] += 1;
                        }
                    }
                    Column {
                        tag: match (self_count, env_count) {
                            (0, 0) => None,
                            (s, e) if s >= e => Some(Tag::SelfInView),
                            _ => Some(Tag::Environment),
                        },
                        manual,
                        attention,
                        prediction: match predicted {
                            [0, 0] => None,
                            [e, s] if s >= e => Some(Tag::SelfInView),
                            _ => Some(Tag::Environment),
                        },
                    }
                })
                .collect();
            self.timeline = Some((version, columns, summary));
        }
        self.timeline.as_ref().map_or(&[], |(_, _, c)| c.as_slice())
    }

    fn timeline(&mut self, ui: &mut egui::Ui, actions: &mut Vec<Action>) {
        let height = if self.review.has_predictions() {
            52.0
        } else {
            40.0
        };
        let (rect, response) = ui.allocate_exact_size(
            Vec2::new(ui.available_width(), height),
            Sense::click_and_drag(),
        );
        response.widget_info(|| egui::WidgetInfo::labeled(egui::Role::Slider, true, "timeline"));
        let n = self.review.len();
        let sample_at = |pos: Pos2| -> usize {
            let t = ((pos.x - rect.left()) / rect.width()).clamp(0.0, 1.0);
            ((t * n as f32) as usize).min(n - 1)
        };
        if let Some(pos) = response.interact_pointer_pos() {
            if response.drag_started() {
                let press = ui.input(|i| i.pointer.press_origin()).unwrap_or(pos);
                self.review.select_from(sample_at(press));
            }
            if response.dragged() {
                self.review.select_to(sample_at(pos));
            } else if response.clicked() {
                actions.push(Action::Seek(sample_at(pos)));
            }
        }
        let painter = ui.painter_at(rect);
        painter.rect_filled(rect, 2.0, UNLABELLED_COLOUR);
        let label_rows = rect.height()
            * if self.review.has_predictions() {
                0.55
            } else {
                0.75
            };
        let columns = self.columns(rect.width() as usize).to_vec();
        let column_width = rect.width() / columns.len() as f32;
        for (c, column) in columns.iter().enumerate() {
            let x0 = rect.left() + c as f32 * column_width;
            let strip = |top: f32, bottom: f32| {
                Rect::from_min_max(
                    Pos2::new(x0, rect.top() + top),
                    Pos2::new(x0 + column_width.max(1.0), rect.top() + bottom),
                )
            };
            if let Some(tag) = column.tag {
                // Manual labels full strength, automatic ones shaded.
                let colour = if column.manual {
                    tag_colour(tag)
                } else {
                    tag_colour(tag).gamma_multiply(0.55)
                };
                painter.rect_filled(strip(0.0, label_rows), 0.0, colour);
            }
            if column.attention {
                painter.rect_filled(strip(label_rows, label_rows + 8.0), 0.0, ATTENTION_COLOUR);
            }
            if let Some(p) = column.prediction {
                painter.rect_filled(
                    strip(label_rows + 10.0, rect.height()),
                    0.0,
                    tag_colour(p).gamma_multiply(0.8),
                );
            }
        }
        let x_of = |i: usize| rect.left() + (i as f32 + 0.5) / n as f32 * rect.width();
        if let Some(range) = self.review.selection() {
            let sel = Rect::from_min_max(
                Pos2::new(x_of(*range.start()) - 1.0, rect.top()),
                Pos2::new(x_of(*range.end()) + 1.0, rect.bottom()),
            );
            painter.rect_filled(sel, 0.0, Color32::from_white_alpha(60));
        }
        painter.vline(
            x_of(self.review.cursor()),
            rect.y_range(),
            Stroke::new(2.0, Color32::WHITE),
        );
    }

    fn plots(&self, ui: &mut egui::Ui) {
        let index = self.review.index();
        let i = self.review.cursor();
        let rate = index.rate_hz();
        let half = (5.0 * rate) as usize;
        let from = i.saturating_sub(half);
        let to = (i + half).min(index.len() - 1);
        let width = index.joint_names.len();
        let now = index.time_s(i);
        let height = (ui.available_height() / 3.0 - 24.0).max(60.0);
        for (title, values, unit) in [
            ("position", &index.position, "rad"),
            ("velocity", &index.velocity, "rad/s"),
            ("effort", &index.effort, "N m"),
        ] {
            ui.label(format!("joint {title} ({unit})"));
            egui_plot::Plot::new(title)
                .height(height)
                .allow_drag(false)
                .allow_zoom(false)
                .allow_scroll(false)
                .show_x(true)
                .include_x(now - 5.0)
                .include_x(now + 5.0)
                .show(ui, |plot| {
                    for (column, name) in index.joint_names.iter().enumerate() {
                        let points: Vec<[f64; 2]> = (from..=to)
                            .map(|k| [index.time_s(k), f64::from(values[k * width + column])])
                            .collect();
                        plot.line(egui_plot::Line::new(name.clone(), points).width(1.2));
                    }
                    plot.vline(egui_plot::VLine::new("now", now).color(Color32::WHITE));
                });
        }
    }

    fn frame(&mut self, ui: &mut egui::Ui) {
        let i = self.review.cursor();
        if let Some(frame) = self.frames.get(i)
            && self.texture.as_ref().is_none_or(|(shown, _)| *shown != i)
        {
            let image =
                egui::ColorImage::from_rgba_unmultiplied([frame.width, frame.height], &frame.rgba);
            match &mut self.texture {
                Some((shown, handle)) => {
                    handle.set(image, egui::TextureOptions::LINEAR);
                    *shown = i;
                }
                None => {
                    self.texture = Some((
                        i,
                        ui.ctx()
                            .load_texture("frame", image, egui::TextureOptions::LINEAR),
                    ));
                }
            }
        }
        let Some((shown, texture)) = &self.texture else {
            ui.centered_and_justified(|ui| {
                ui.label(
                    self.frames
                        .failure(i)
                        .map_or_else(|| "decoding…".to_owned(), |e| format!("no image: {e}")),
                );
            });
            return;
        };
        let size = texture.size_vec2();
        let available = ui.available_size();
        let scale = (available.x / size.x).min(available.y / size.y).max(0.01);
        let (rect, _) = ui.allocate_exact_size(size * scale, Sense::hover());
        let painter = ui.painter_at(rect);
        painter.image(
            texture.id(),
            rect,
            Rect::from_min_max(Pos2::ZERO, Pos2::new(1.0, 1.0)),
            Color32::WHITE,
        );
        if let (true, Some(projector)) = (self.show_projection, &self.projector) {
            let (w, h) = projector.image_size();
            let to_screen = |p: [f64; 2]| {
                Pos2::new(
                    rect.left() + (p[0] / f64::from(w)) as f32 * rect.width(),
                    rect.top() + (p[1] / f64::from(h)) as f32 * rect.height(),
                )
            };
            if let Ok(segments) = projector.segments(self.review.index().positions(*shown)) {
                for (left, a, b) in segments {
                    let colour = if left {
                        Color32::from_rgb(80, 255, 160)
                    } else {
                        Color32::from_rgb(255, 230, 80)
                    };
                    painter.line_segment([to_screen(a), to_screen(b)], Stroke::new(2.5, colour));
                    painter.circle_filled(to_screen(b), 3.0, colour);
                }
            }
        }
        if let Some(label) = self.review.label(*shown) {
            let text = match label.tag {
                Tag::SelfInView => "SELF",
                Tag::Environment => "ENVIRONMENT",
            };
            let at = rect.left_top() + Vec2::new(8.0, 8.0);
            let galley = painter.layout_no_wrap(
                text.to_owned(),
                egui::FontId::proportional(18.0),
                Color32::WHITE,
            );
            painter.rect_filled(
                Rect::from_min_size(at, galley.size() + Vec2::new(12.0, 6.0)),
                4.0,
                tag_colour(label.tag),
            );
            painter.galley(at + Vec2::new(6.0, 3.0), galley, Color32::WHITE);
        }
    }

    fn screenshot_step(&mut self, ctx: &egui::Context) {
        let shown = self.frame_shown();
        let Some(shot) = self.screenshot.as_mut() else {
            return;
        };
        if !shown {
            ctx.request_repaint();
            return;
        }
        let first = *shot.first_shown.get_or_insert_with(Instant::now);
        let done = shot.result.lock().ok().is_some_and(|r| r.is_some());
        if done {
            ctx.send_viewport_cmd(egui::ViewportCommand::Close);
        } else if !shot.requested && first.elapsed() > Duration::from_millis(500) {
            shot.requested = true;
            let path = shot.path.clone();
            let result = Arc::clone(&shot.result);
            let waker = ctx.clone();
            ctx.request_screenshot(move |image| {
                let outcome = save_png(&path, &image);
                if let Ok(mut slot) = result.lock() {
                    *slot = Some(outcome);
                }
                waker.request_repaint();
            });
        } else {
            ctx.request_repaint_after(Duration::from_millis(50));
        }
    }
}

fn save_png(path: &Path, image: &egui::ColorImage) -> Result<(), String> {
    let bytes: Vec<u8> = image
        .pixels
        .iter()
        .flat_map(egui::Color32::to_srgba_unmultiplied)
        .collect();
    let [w, h] = image.size;
    let buffer = image::RgbaImage::from_raw(w as u32, h as u32, bytes)
        .ok_or_else(|| "the screenshot has the wrong size".to_owned())?;
    buffer
        .save(path)
        .map_err(|e| format!("saving the screenshot to {}: {e}", path.display()))
}

/// The keys pressed this frame, as actions (most specific shortcuts first:
/// egui ignores extra Shift when matching).
fn keys(ui: &egui::Ui, page: isize) -> Vec<Action> {
    let mut actions = Vec::new();
    ui.input_mut(|input| {
        let command_shift = Modifiers::COMMAND | Modifiers::SHIFT;
        for _ in 0..input.count_and_consume_key(command_shift, Key::Z) {
            actions.push(Action::Redo);
        }
        for _ in 0..input.count_and_consume_key(Modifiers::COMMAND, Key::Y) {
            actions.push(Action::Redo);
        }
        for _ in 0..input.count_and_consume_key(Modifiers::COMMAND, Key::Z) {
            actions.push(Action::Undo);
        }
        for _ in 0..input.count_and_consume_key(Modifiers::SHIFT, Key::ArrowLeft) {
            actions.push(Action::Extend(-1));
        }
        for _ in 0..input.count_and_consume_key(Modifiers::SHIFT, Key::ArrowRight) {
            actions.push(Action::Extend(1));
        }
        for _ in 0..input.count_and_consume_key(Modifiers::SHIFT, Key::N) {
            actions.push(Action::Attention(false));
        }
        for _ in 0..input.count_and_consume_key(Modifiers::SHIFT, Key::Slash) {
            actions.push(Action::Help);
        }
        let n = input.count_and_consume_key(Modifiers::NONE, Key::Questionmark)
            + input.count_and_consume_key(Modifiers::NONE, Key::F1);
        actions.extend(std::iter::repeat_n(Action::Help, n));
        for (key, action) in [
            (Key::ArrowLeft, Action::Step(-1)),
            (Key::J, Action::Step(-1)),
            (Key::ArrowRight, Action::Step(1)),
            (Key::K, Action::Step(1)),
            (Key::PageUp, Action::Step(-page)),
            (Key::PageDown, Action::Step(page)),
            (Key::Home, Action::Seek(0)),
            (Key::End, Action::Seek(usize::MAX)),
            (Key::OpenBracket, Action::PreviousBoundary),
            (Key::CloseBracket, Action::NextBoundary),
            (Key::N, Action::Attention(true)),
            (Key::S, Action::Tag(Tag::SelfInView)),
            (Key::E, Action::Tag(Tag::Environment)),
            (Key::Space, Action::Play),
            (Key::Escape, Action::Escape),
            (Key::P, Action::Projection),
            (Key::O, Action::Rerun),
        ] {
            let count = input.count_and_consume_key(Modifiers::NONE, key);
            actions.extend(std::iter::repeat_n(action, count));
        }
    });
    actions
}
