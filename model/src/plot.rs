//! The figures a run leaves, drawn with `plotters` into PNGs: training
//! curves, confusion matrices, joint histograms of two networks' weights
//! and captioned panels of images, each with its title, axes and labels;
//! and the saliency overlays live inference draws. Text is set in `DejaVu
//! Sans`, embedded in the binary (`assets/fonts/`), so no system fonts are
//! needed where figures are drawn.

use std::path::Path;
use std::sync::OnceLock;

use ab_glyph::{Font, FontRef, PxScale, ScaleFont, point};
use image::{Rgb, RgbImage, Rgba, RgbaImage};
use plotters::backend::BitMapBackend;
use plotters::chart::ChartBuilder;
use plotters::coord::Shift;
use plotters::drawing::{DrawingArea, IntoDrawingArea};
use plotters::element::{Circle, PathElement, Rectangle};
use plotters::series::LineSeries;
use plotters::style::text_anchor::{HPos, VPos};
use plotters::style::{Color, FontStyle, IntoFont, RGBColor, TextStyle};

use crate::error::{Error, Result};
use crate::eval::Confusion;
use crate::train::EpochLog;

/// The family the embedded font is registered under for plotters, which
/// sets the tick labels with it.
const FONT: &str = "sans-serif";

/// `DejaVu Sans` (`assets/fonts/`, with its licence and source).
static FONT_BYTES: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

const WHITE: RGBColor = RGBColor(255, 255, 255);
const BLACK: RGBColor = RGBColor(0, 0, 0);
const GREY: RGBColor = RGBColor(90, 90, 90);
const BLUE: RGBColor = RGBColor(31, 119, 180);
const ORANGE: RGBColor = RGBColor(255, 127, 14);

/// Width and height of [`training_curves`]' figure, in pixels.
pub const CURVES_SIZE: (u32, u32) = (960, 380);
/// Width and height of [`confusion`]'s figure, in pixels.
pub const CONFUSION_SIZE: (u32, u32) = (560, 420);
/// Width and height of [`joint_histogram`]'s figure, in pixels.
pub const HISTOGRAM_SIZE: (u32, u32) = (560, 470);

/// Pixels around and between the tiles of a [`captioned_panel`].
const PANEL_MARGIN: u32 = 12;
/// Font sizes (pixels) of a panel's tile titles and caption, and their line height.
const PANEL_TITLE_SIZE: f32 = 17.0;
const PANEL_CAPTION_SIZE: f32 = 15.0;
const PANEL_LINE: u32 = 20;
/// The narrowest panel, so that a caption under small tiles still reads.
const PANEL_MIN_WIDTH: u32 = 360;

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
type Drawn = std::result::Result<(), Box<dyn std::error::Error>>;

/// A perceptual-ish colour map from dark blue (0) through green and yellow
/// to dark red (1), by linear interpolation between anchor colours.
#[must_use]
pub fn colour(t: f32) -> [u8; 3] {
    const ANCHORS: [[f32; 3]; 6] = [
        [48.0, 18.0, 59.0],
        [40.0, 130.0, 240.0],
        [30.0, 210.0, 140.0],
        [200.0, 230.0, 50.0],
        [250.0, 130.0, 30.0],
        [122.0, 4.0, 3.0],
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * (ANCHORS.len() - 1) as f32;
    let i = (x.floor() as usize).min(ANCHORS.len() - 2);
    let f = x - i as f32;
    std::array::from_fn(|c| (ANCHORS[i][c] + f * (ANCHORS[i + 1][c] - ANCHORS[i][c])).round() as u8)
}

fn rgb(t: f32) -> RGBColor {
    let [r, g, b] = colour(t);
    RGBColor(r, g, b)
}

/// Black or white, whichever reads better on `background`.
fn ink_on(background: RGBColor) -> RGBColor {
    let RGBColor(r, g, b) = background;
    let luma = 0.299 * f64::from(r) + 0.587 * f64::from(g) + 0.114 * f64::from(b);
    if luma > 140.0 { BLACK } else { WHITE }
}

fn font_error() -> Error {
    Error::InvalidArgument(
        "the font embedded for figures (assets/fonts/DejaVuSans.ttf) does not parse; rebuild selfsense from an unmodified checkout".to_owned(),
    )
}

/// The embedded font, parsed once.
fn typeface() -> Result<&'static FontRef<'static>> {
    static FACE: OnceLock<Option<FontRef<'static>>> = OnceLock::new();
    FACE.get_or_init(|| FontRef::try_from_slice(FONT_BYTES).ok())
        .as_ref()
        .ok_or_else(font_error)
}

/// Parses the embedded font and registers it with plotters; every figure
/// calls it, and calls after the first only look.
///
/// # Errors
/// The embedded font does not parse (a damaged build).
pub fn load_font() -> Result<()> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    typeface()?;
    let registered = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES).is_ok()
    });
    if registered {
        Ok(())
    } else {
        Err(font_error())
    }
}

/// plotters' style for the tick labels it sets itself (numbers).
fn tick_font(size: f64) -> TextStyle<'static> {
    TextStyle::from((FONT, size).into_font()).color(&BLACK)
}

/// A line of text set on a finished figure. Words are laid out here rather
/// than by plotters, whose `ab_glyph` path drops each glyph's side bearing
/// (uneven letter spacing).
#[derive(Clone)]
struct Label {
    text: String,
    /// Pixel height of a line (ascent to descent).
    size: f32,
    ink: RGBColor,
    /// The anchor point, in the figure's pixels.
    at: (i32, i32),
    h: HPos,
    v: VPos,
    /// Set reading upwards (rotated a quarter turn anticlockwise).
    upright: bool,
}

impl Label {
    fn new(text: impl Into<String>, size: f32, at: (i32, i32), h: HPos, v: VPos) -> Self {
        Self {
            text: text.into(),
            size,
            ink: BLACK,
            at,
            h,
            v,
            upright: false,
        }
    }

    fn ink(self, ink: RGBColor) -> Self {
        Self { ink, ..self }
    }

    fn upright(self) -> Self {
        Self {
            upright: true,
            ..self
        }
    }
}

/// The width of `text` set at `size`, in pixels.
fn text_width(face: &FontRef<'_>, text: &str, size: f32) -> f32 {
    let scaled = face.as_scaled(PxScale::from(size));
    let mut width = 0.0;
    let mut previous = None;
    for c in text.chars() {
        let id = scaled.glyph_id(c);
        if let Some(p) = previous {
            width += scaled.kern(p, id);
        }
        width += scaled.h_advance(id);
        previous = Some(id);
    }
    width
}

/// `size`, or smaller where `text` would be wider than `width` pixels.
fn fitted(face: &FontRef<'_>, text: &str, size: f32, width: u32) -> f32 {
    let wide = text_width(face, text, size);
    if wide > width as f32 {
        size * width as f32 / wide
    } else {
        size
    }
}

/// `text`'s coverage (0–1), `width × height` row-major, one line box high.
fn rasterise(face: &FontRef<'_>, text: &str, size: f32) -> (u32, u32, Vec<f32>) {
    let scaled = face.as_scaled(PxScale::from(size));
    let width = text_width(face, text, size).ceil().max(1.0) as u32 + 1;
    let height = (scaled.ascent() - scaled.descent()).ceil().max(1.0) as u32;
    let mut mask = vec![0f32; (width * height) as usize];
    let mut pen = 0.0;
    let mut previous = None;
    for c in text.chars() {
        let id = scaled.glyph_id(c);
        if let Some(p) = previous {
            pen += scaled.kern(p, id);
        }
        let glyph = id.with_scale_and_position(size, point(pen, scaled.ascent()));
        pen += scaled.h_advance(id);
        previous = Some(id);
        let Some(outline) = face.outline_glyph(glyph) else {
            continue;
        };
        let bounds = outline.px_bounds();
        outline.draw(|gx, gy, coverage| {
            let x = bounds.min.x as i64 + i64::from(gx);
            let y = bounds.min.y as i64 + i64::from(gy);
            if (0..i64::from(width)).contains(&x) && (0..i64::from(height)).contains(&y) {
                let cell = &mut mask[(y as u32 * width + x as u32) as usize];
                *cell = (*cell + coverage).min(1.0);
            }
        });
    }
    (width, height, mask)
}

/// Sets `label` onto `img`, blending its ink by coverage.
fn set(img: &mut RgbImage, face: &FontRef<'_>, label: &Label) {
    let (w, h, mask) = rasterise(face, &label.text, label.size);
    // Upright: pixel (x, y) of the line goes to (y, w − 1 − x).
    let (bw, bh) = if label.upright { (h, w) } else { (w, h) };
    let x0 = label.at.0
        - match label.h {
            HPos::Left => 0,
            HPos::Center => bw as i32 / 2,
            HPos::Right => bw as i32,
        };
    let y0 = label.at.1
        - match label.v {
            VPos::Top => 0,
            VPos::Center => bh as i32 / 2,
            VPos::Bottom => bh as i32,
        };
    let RGBColor(r, g, b) = label.ink;
    for y in 0..h {
        for x in 0..w {
            let coverage = mask[(y * w + x) as usize];
            if coverage <= 0.0 {
                continue;
            }
            let (px, py) = if label.upright {
                (x0 + y as i32, y0 + (w - 1 - x) as i32)
            } else {
                (x0 + x as i32, y0 + y as i32)
            };
            if px < 0 || py < 0 || px as u32 >= img.width() || py as u32 >= img.height() {
                continue;
            }
            let p = img.get_pixel_mut(px as u32, py as u32);
            for (channel, ink) in p.0.iter_mut().zip([r, g, b]) {
                *channel = (f32::from(*channel) * (1.0 - coverage) + f32::from(ink) * coverage)
                    .round() as u8;
            }
        }
    }
}

/// Draws `draw` onto `canvas`, then sets the labels it left, and writes the
/// figure to `path`.
fn draw_png(
    canvas: RgbImage,
    path: &Path,
    draw: impl FnOnce(&Area<'_>, &mut Vec<Label>) -> Drawn,
) -> Result<()> {
    load_font()?;
    let face = typeface()?;
    let mut labels = Vec::new();
    let mut img = draw_on(canvas, |area| draw(area, &mut labels)).map_err(|e| {
        Error::io(
            "drawing a figure",
            path,
            std::io::Error::other(e.to_string()),
        )
    })?;
    for label in &labels {
        set(&mut img, face, label);
    }
    save_rgb(&img, path)
}

fn draw_on(
    mut canvas: RgbImage,
    draw: impl FnOnce(&Area<'_>) -> Drawn,
) -> std::result::Result<RgbImage, Box<dyn std::error::Error>> {
    let size = canvas.dimensions();
    {
        let root = BitMapBackend::with_buffer(&mut canvas, size).into_drawing_area();
        draw(&root)?;
        root.present()?;
    }
    Ok(canvas)
}

fn save_rgb(img: &RgbImage, path: &Path) -> Result<()> {
    img.save(path)
        .map_err(|e| Error::io("writing a figure", path, std::io::Error::other(e)))
}

/// Writes an RGBA image.
///
/// # Errors
/// The file cannot be written.
pub fn save_rgba(img: &RgbaImage, path: &Path) -> Result<()> {
    img.save(path)
        .map_err(|e| Error::io("writing a figure", path, std::io::Error::other(e)))
}

/// A tick value with `decimals` places, never "-0.00".
fn tick(v: f64, decimals: usize) -> String {
    let text = format!("{v:.decimals$}");
    if text.starts_with('-') && text[1..].chars().all(|c| c == '0' || c == '.') {
        text[1..].to_owned()
    } else {
        text
    }
}

/// A vertical colour bar at `(x, y)`, `width × height` pixels, from `lo`
/// (bottom) to `hi` (top), with three tick labels (whole numbers where
/// they are, for `counts`) and `title` beside it.
fn colour_bar(
    area: &Area<'_>,
    labels: &mut Vec<Label>,
    (x, y, width, height): (i32, i32, i32, i32),
    (lo, hi): (f64, f64),
    counts: bool,
    title: &str,
) -> Drawn {
    for row in 0..height {
        let t = 1.0 - f64::from(row) / f64::from((height - 1).max(1));
        area.draw(&Rectangle::new(
            [(x, y + row), (x + width, y + row + 1)],
            rgb(t as f32).filled(),
        ))?;
    }
    area.draw(&Rectangle::new([(x, y), (x + width, y + height)], GREY))?;
    let mut right = 0;
    for k in 0..=2 {
        let ty = y + (height - 1) * (2 - k) / 2;
        area.draw(&PathElement::new(
            vec![(x + width, ty), (x + width + 4, ty)],
            GREY,
        ))?;
        let value = lo + (hi - lo) * f64::from(k) / 2.0;
        // Counts as whole numbers where they are; fractions with one place.
        let decimals = usize::from(!counts || (value - value.round()).abs() > 1e-9);
        let text = tick(value, decimals);
        right = right.max(text.len() as i32);
        labels.push(Label::new(
            text,
            13.0,
            (x + width + 7, ty),
            HPos::Left,
            VPos::Center,
        ));
    }
    labels.push(
        Label::new(
            title,
            14.0,
            (x + width + 16 + 8 * right, y + height / 2),
            HPos::Center,
            VPos::Center,
        )
        .upright(),
    );
    Ok(())
}

/// A legend box in the `corner` of the plot `(x range, y range)` (pixels):
/// a line of each series' colour and its name.
fn legend(
    area: &Area<'_>,
    labels: &mut Vec<Label>,
    face: &FontRef<'_>,
    plot: &(std::ops::Range<i32>, std::ops::Range<i32>),
    entries: &[(&str, RGBColor)],
    upper: bool,
) -> Drawn {
    const SIZE: f32 = 14.0;
    const LINE: i32 = 20;
    let text = entries
        .iter()
        .map(|(name, _)| text_width(face, name, SIZE).ceil() as i32)
        .max()
        .unwrap_or(0);
    let (w, h) = (text + 50, LINE * entries.len() as i32 + 10);
    let x = plot.0.end - w - 10;
    let y = if upper {
        plot.1.start + 10
    } else {
        plot.1.end - h - 10
    };
    area.draw(&Rectangle::new([(x, y), (x + w, y + h)], WHITE.filled()))?;
    area.draw(&Rectangle::new([(x, y), (x + w, y + h)], GREY))?;
    for (k, (name, colour)) in entries.iter().enumerate() {
        let cy = y + 5 + LINE * k as i32 + LINE / 2;
        area.draw(&PathElement::new(
            vec![(x + 8, cy), (x + 32, cy)],
            colour.stroke_width(2),
        ))?;
        labels.push(Label::new(
            *name,
            SIZE,
            (x + 40, cy),
            HPos::Left,
            VPos::Center,
        ));
    }
    Ok(())
}

/// The labels of a chart's axes, under and left of its plot `(x range, y
/// range)` (pixels).
fn axis_labels(
    labels: &mut Vec<Label>,
    plot: &(std::ops::Range<i32>, std::ops::Range<i32>),
    (x_label, y_label): (&str, &str),
    y_offset: i32,
) {
    let (xs, ys) = plot;
    labels.push(Label::new(
        x_label,
        15.0,
        (i32::midpoint(xs.start, xs.end), ys.end + 26),
        HPos::Center,
        VPos::Top,
    ));
    labels.push(
        Label::new(
            y_label,
            15.0,
            (xs.start - y_offset, i32::midpoint(ys.start, ys.end)),
            HPos::Center,
            VPos::Center,
        )
        .upright(),
    );
}

/// Loss (left; 0 to the largest loss) and accuracy (right; 0 to 1) per
/// epoch, each with its axes, ticks, axis labels and a legend: training
/// blue, validation orange. [`CURVES_SIZE`] pixels.
///
/// # Errors
/// The figure cannot be drawn or written.
pub fn training_curves(epochs: &[EpochLog], path: &Path) -> Result<()> {
    let series = |f: fn(&EpochLog) -> f64| -> Vec<(i32, f64)> {
        epochs.iter().map(|e| (e.epoch as i32, f(e))).collect()
    };
    let train_loss = series(|e| e.train_loss);
    let validation_loss = series(|e| e.validation_loss);
    let train_accuracy = series(|e| e.train_accuracy);
    let validation_accuracy = series(|e| e.validation_accuracy);
    let top = train_loss
        .iter()
        .chain(&validation_loss)
        .map(|p| p.1)
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max)
        .max(1e-3)
        * 1.08;
    let first = epochs.iter().map(|e| e.epoch as i32).min().unwrap_or(1);
    let last = epochs.iter().map(|e| e.epoch as i32).max().unwrap_or(1);
    let (x_lo, x_hi) = if last > first {
        (first, last)
    } else {
        (first - 1, first + 1)
    };
    load_font()?;
    let face = typeface()?;
    let canvas = RgbImage::from_pixel(CURVES_SIZE.0, CURVES_SIZE.1, Rgb([255, 255, 255]));
    draw_png(canvas, path, |root, labels| {
        let half = CURVES_SIZE.0 as i32 / 2;
        let (left, right) = root.split_horizontally(half);
        let panels = [
            (
                &left,
                0,
                "loss",
                "cross-entropy loss",
                top,
                [&train_loss, &validation_loss],
                true,
            ),
            (
                &right,
                half,
                "accuracy",
                "accuracy",
                1.02,
                [&train_accuracy, &validation_accuracy],
                false,
            ),
        ];
        for (area, x0, title, y_label, hi, [train, validation], upper) in panels {
            labels.push(Label::new(
                title,
                19.0,
                (x0 + half / 2 + 30, 10),
                HPos::Center,
                VPos::Top,
            ));
            let mut chart = ChartBuilder::on(area)
                .margin(14)
                .margin_bottom(8)
                .margin_top(40)
                .x_label_area_size(52)
                .y_label_area_size(72)
                .build_cartesian_2d(x_lo..x_hi, 0.0..hi)?;
            chart
                .configure_mesh()
                .label_style(tick_font(13.0))
                .light_line_style(RGBColor(238, 238, 238))
                .bold_line_style(RGBColor(215, 215, 215))
                .x_labels(((x_hi - x_lo) as usize + 1).min(12))
                .y_label_formatter(&|v| tick(*v, 2))
                .draw()?;
            for (points, colour) in [(train, BLUE), (validation, ORANGE)] {
                chart.draw_series(LineSeries::new(
                    points.iter().copied(),
                    colour.stroke_width(2),
                ))?;
                chart.draw_series(points.iter().map(|p| Circle::new(*p, 3, colour.filled())))?;
            }
            let plot = chart.plotting_area().get_pixel_range();
            axis_labels(labels, &plot, ("epoch", y_label), 58);
            // The plot's pixel range is the figure's, not the panel's.
            legend(
                root,
                labels,
                face,
                &plot,
                &[("train", BLUE), ("validation", ORANGE)],
                upper,
            )?;
        }
        Ok(())
    })
}

/// The confusion matrix with the title `"confusion matrix"`; see
/// [`confusion_titled`].
///
/// # Errors
/// The figure cannot be drawn or written.
pub fn confusion(c: &Confusion, path: &Path) -> Result<()> {
    confusion_titled(c, "confusion matrix", path)
}

/// The confusion matrix as 2×2 cells, rows the true class and columns the
/// predicted one (self, then environment, each axis labelled), each cell
/// showing its count and its fraction of the true class and coloured by
/// that fraction (the colour bar beside it), under `title`.
/// [`CONFUSION_SIZE`] pixels.
///
/// # Errors
/// The figure cannot be drawn or written.
pub fn confusion_titled(c: &Confusion, title: &str, path: &Path) -> Result<()> {
    const CLASSES: [&str; 2] = ["self", "environment"];
    const CELL: i32 = 130;
    const X0: i32 = 150;
    const Y0: i32 = 62;
    load_font()?;
    let face = typeface()?;
    let canvas = RgbImage::from_pixel(CONFUSION_SIZE.0, CONFUSION_SIZE.1, Rgb([255, 255, 255]));
    draw_png(canvas, path, |root, labels| {
        labels.push(Label::new(
            title,
            fitted(face, title, 19.0, CONFUSION_SIZE.0 - 20),
            (CONFUSION_SIZE.0 as i32 / 2, 14),
            HPos::Center,
            VPos::Top,
        ));
        for (r, row) in c.counts.iter().enumerate() {
            let total = row[0] + row[1];
            for (k, &count) in row.iter().enumerate() {
                let fraction = if total == 0 {
                    0.0
                } else {
                    count as f64 / total as f64
                };
                let (x, y) = (X0 + k as i32 * CELL, Y0 + r as i32 * CELL);
                let fill = rgb(fraction as f32);
                root.draw(&Rectangle::new(
                    [(x, y), (x + CELL, y + CELL)],
                    fill.filled(),
                ))?;
                let ink = ink_on(fill);
                let centre = x + CELL / 2;
                labels.push(
                    Label::new(
                        count.to_string(),
                        30.0,
                        (centre, y + CELL / 2 + 4),
                        HPos::Center,
                        VPos::Bottom,
                    )
                    .ink(ink),
                );
                let share = if total == 0 {
                    "–".to_owned()
                } else {
                    format!("{:.1} %", 100.0 * fraction)
                };
                labels.push(
                    Label::new(
                        share,
                        17.0,
                        (centre, y + CELL / 2 + 6),
                        HPos::Center,
                        VPos::Top,
                    )
                    .ink(ink),
                );
            }
        }
        root.draw(&Rectangle::new(
            [(X0, Y0), (X0 + 2 * CELL, Y0 + 2 * CELL)],
            GREY,
        ))?;
        for (k, name) in CLASSES.iter().enumerate() {
            let mid = k as i32 * CELL + CELL / 2;
            labels.push(Label::new(
                *name,
                16.0,
                (X0 + mid, Y0 + 2 * CELL + 8),
                HPos::Center,
                VPos::Top,
            ));
            labels.push(Label::new(
                *name,
                16.0,
                (X0 - 10, Y0 + mid),
                HPos::Right,
                VPos::Center,
            ));
        }
        labels.push(Label::new(
            "predicted",
            17.0,
            (X0 + CELL, Y0 + 2 * CELL + 34),
            HPos::Center,
            VPos::Top,
        ));
        labels
            .push(Label::new("true", 17.0, (24, Y0 + CELL), HPos::Center, VPos::Center).upright());
        colour_bar(
            root,
            labels,
            (X0 + 2 * CELL + 28, Y0, 18, 2 * CELL),
            (0.0, 1.0),
            false,
            "fraction of the true class",
        )
    })
}

/// A joint histogram of two networks' weights, as [`joint_histogram`]
/// draws it.
#[derive(Debug, Clone, Copy)]
pub struct JointHistogram<'a> {
    /// Counts, `bins × bins`, row-major: row the `x` value's bin, column the `y` value's.
    pub counts: &'a [f64],
    /// Bins per axis.
    pub bins: usize,
    /// The range the `x` values' bins span (smallest to largest value).
    pub x_range: (f32, f32),
    /// The range the `y` values' bins span.
    pub y_range: (f32, f32),
    /// What the `x` axis shows (e.g. `"group 1 fc2 weight"`).
    pub x_label: &'a str,
    /// What the `y` axis shows.
    pub y_label: &'a str,
    /// The title (e.g. with the mutual information).
    pub title: &'a str,
}

/// The bins of a joint histogram as cells over the two value ranges, on
/// axes with ticks and labels, coloured by count from dark blue (empty) to
/// dark red (fullest; the colour bar beside it), under the title.
/// [`HISTOGRAM_SIZE`] pixels.
///
/// # Errors
/// The counts are not `bins × bins`, or the figure cannot be drawn or
/// written.
pub fn joint_histogram(h: &JointHistogram<'_>, path: &Path) -> Result<()> {
    if h.bins == 0 || h.counts.len() != h.bins * h.bins {
        return Err(Error::InvalidArgument(format!(
            "a joint histogram of {} bins per axis needs {} counts, not {}; pass the counts mi::joint returns",
            h.bins,
            h.bins * h.bins,
            h.counts.len()
        )));
    }
    let span = |(lo, hi): (f32, f32)| {
        let (lo, hi) = (f64::from(lo), f64::from(hi));
        if hi > lo && lo.is_finite() && hi.is_finite() {
            (lo, hi)
        } else {
            let mid = if lo.is_finite() { lo } else { 0.0 };
            (mid - 0.5, mid + 0.5)
        }
    };
    let (x_lo, x_hi) = span(h.x_range);
    let (y_lo, y_hi) = span(h.y_range);
    let top = h.counts.iter().copied().fold(0.0f64, f64::max);
    let (dx, dy) = ((x_hi - x_lo) / h.bins as f64, (y_hi - y_lo) / h.bins as f64);
    load_font()?;
    let face = typeface()?;
    let canvas = RgbImage::from_pixel(HISTOGRAM_SIZE.0, HISTOGRAM_SIZE.1, Rgb([255, 255, 255]));
    draw_png(canvas, path, |root, labels| {
        let (plot_area, _) = root.split_horizontally(HISTOGRAM_SIZE.0 - 100);
        let mut chart = ChartBuilder::on(&plot_area)
            .margin(14)
            .margin_bottom(8)
            .margin_top(44)
            .x_label_area_size(54)
            .y_label_area_size(76)
            .build_cartesian_2d(x_lo..x_hi, y_lo..y_hi)?;
        chart.draw_series((0..h.bins * h.bins).map(|k| {
            let (i, j) = ((k / h.bins) as f64, (k % h.bins) as f64);
            let t = if top > 0.0 { h.counts[k] / top } else { 0.0 };
            Rectangle::new(
                [
                    (x_lo + i * dx, y_lo + j * dy),
                    (x_lo + (i + 1.0) * dx, y_lo + (j + 1.0) * dy),
                ],
                rgb(t as f32).filled(),
            )
        }))?;
        chart
            .configure_mesh()
            .disable_mesh()
            .label_style(tick_font(13.0))
            .x_labels(6)
            .y_labels(6)
            .x_label_formatter(&|v| tick(*v, 2))
            .y_label_formatter(&|v| tick(*v, 2))
            .draw()?;
        let plot = chart.plotting_area().get_pixel_range();
        labels.push(Label::new(
            h.title,
            fitted(face, h.title, 18.0, HISTOGRAM_SIZE.0 - 20),
            (i32::midpoint(plot.0.start, plot.0.end), 12),
            HPos::Center,
            VPos::Top,
        ));
        axis_labels(labels, &plot, (h.x_label, h.y_label), 62);
        colour_bar(
            root,
            labels,
            (plot.0.end + 24, plot.1.start, 18, plot.1.end - plot.1.start),
            (0.0, top),
            true,
            "weights per bin",
        )
    })
}

/// Wraps `text` into lines no wider than `width` pixels at `size`.
fn wrap(face: &FontRef<'_>, text: &str, size: f32, width: u32) -> Vec<String> {
    let fits = |s: &str| text_width(face, s, size) <= width as f32;
    let mut lines = Vec::new();
    for paragraph in text.lines() {
        let mut line = String::new();
        for word in paragraph.split_whitespace() {
            let candidate = if line.is_empty() {
                word.to_owned()
            } else {
                format!("{line} {word}")
            };
            if fits(&candidate) || line.is_empty() {
                line = candidate;
            } else {
                lines.push(std::mem::replace(&mut line, word.to_owned()));
            }
        }
        lines.push(line);
    }
    lines
}

/// Tiles side by side, each with its title above, and a caption under all
/// of them, written as one PNG. The tiles keep their size and sit
/// `PANEL_MARGIN` pixels apart and from the edges, top-aligned; titles
/// and caption wrap to the width they have. The panel is the tiles' width
/// plus margins (at least 360 pixels) wide.
///
/// # Errors
/// There are no tiles, or the figure cannot be drawn or written.
pub fn captioned_panel(tiles: &[(&str, &RgbImage)], caption: &str, path: &Path) -> Result<()> {
    if tiles.is_empty() {
        return Err(Error::InvalidArgument(
            "a captioned panel needs at least one tile; pass one or more images".into(),
        ));
    }
    load_font()?;
    let face = typeface()?;
    let tiles_width: u32 =
        tiles.iter().map(|(_, t)| t.width()).sum::<u32>() + PANEL_MARGIN * (tiles.len() as u32 - 1);
    let width = (tiles_width + 2 * PANEL_MARGIN).max(PANEL_MIN_WIDTH);
    let titles: Vec<Vec<String>> = tiles
        .iter()
        .map(|(title, tile)| wrap(face, title, PANEL_TITLE_SIZE, tile.width().max(40)))
        .collect();
    let title_lines = titles.iter().map(Vec::len).max().unwrap_or(0) as u32;
    let caption_lines = wrap(face, caption, PANEL_CAPTION_SIZE, width - 2 * PANEL_MARGIN);
    let tile_top = PANEL_MARGIN + title_lines * PANEL_LINE + 6;
    let tile_height = tiles.iter().map(|(_, t)| t.height()).max().unwrap_or(0);
    let caption_top = tile_top + tile_height + 10;
    let height = caption_top + caption_lines.len() as u32 * PANEL_LINE + PANEL_MARGIN;
    let mut canvas = RgbImage::from_pixel(width, height, Rgb([255, 255, 255]));
    let mut x = PANEL_MARGIN + (width - 2 * PANEL_MARGIN - tiles_width) / 2;
    let mut centres = Vec::new();
    for (_, tile) in tiles {
        image::imageops::replace(&mut canvas, *tile, i64::from(x), i64::from(tile_top));
        centres.push(x + tile.width() / 2);
        x += tile.width() + PANEL_MARGIN;
    }
    draw_png(canvas, path, |_, labels| {
        for (lines, centre) in titles.iter().zip(&centres) {
            for (k, line) in lines.iter().enumerate() {
                let y = PANEL_MARGIN + k as u32 * PANEL_LINE;
                labels.push(Label::new(
                    line.clone(),
                    PANEL_TITLE_SIZE,
                    (*centre as i32, y as i32),
                    HPos::Center,
                    VPos::Top,
                ));
            }
        }
        for (k, line) in caption_lines.iter().enumerate() {
            let y = caption_top + k as u32 * PANEL_LINE;
            labels.push(
                Label::new(
                    line.clone(),
                    PANEL_CAPTION_SIZE,
                    (PANEL_MARGIN as i32, y as i32),
                    HPos::Left,
                    VPos::Top,
                )
                .ink(RGBColor(50, 50, 50)),
            );
        }
        Ok(())
    })
}

/// A saliency map (`size × size`, values 0–1) colour-mapped to RGBA with
/// alpha growing with saliency — transparent below 0.15, `opacity` at 1 —
/// for drawing over a frame.
#[must_use]
pub fn saliency_rgba(map: &[f32], size: u32, opacity: f32) -> RgbaImage {
    let mut img = RgbaImage::new(size, size);
    for (k, v) in map.iter().enumerate() {
        let [r, g, b] = colour(*v);
        let t = ((v.clamp(0.0, 1.0) - 0.15) / 0.85).max(0.0);
        let a = (opacity * t * t * (3.0 - 2.0 * t) * 255.0).round() as u8;
        img.put_pixel(k as u32 % size, k as u32 / size, Rgba([r, g, b, a]));
    }
    img
}

/// Draws `overlay` (RGBA) over `frame` (RGB), stretched to the frame.
#[must_use]
pub fn blend(frame: &RgbImage, overlay: &RgbaImage) -> RgbImage {
    let overlay = image::imageops::resize(
        overlay,
        frame.width(),
        frame.height(),
        image::imageops::FilterType::Triangle,
    );
    let mut out = frame.clone();
    for (o, s) in out.pixels_mut().zip(overlay.pixels()) {
        let a = f32::from(s[3]) / 255.0;
        for c in 0..3 {
            o[c] = (f32::from(o[c]) * (1.0 - a) + f32::from(s[c]) * a).round() as u8;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Dark pixels (text's ink, not the light grid) in `rect` (x, y,
    /// width, height).
    fn inked(img: &RgbImage, (x, y, w, h): (u32, u32, u32, u32)) -> usize {
        (y..y + h)
            .flat_map(|py| (x..x + w).map(move |px| (px, py)))
            .filter(|&(px, py)| img.get_pixel(px, py).0.iter().all(|&c| c < 128))
            .count()
    }

    fn decoded(path: &Path) -> RgbImage {
        image::open(path).unwrap().to_rgb8()
    }

    #[test]
    fn the_embedded_font_loads_and_measures_text() {
        load_font().unwrap();
        load_font().unwrap();
        let face = typeface().unwrap();
        let (long, short) = (
            text_width(face, "environment", 14.0),
            text_width(face, "self", 14.0),
        );
        assert!(long > 2.0 * short && short > 10.0, "{long}, {short}");
        // Set text covers pixels, and upright text swaps the box's sides.
        let (w, h, mask) = rasterise(face, "self", 20.0);
        assert!(w > h && mask.iter().filter(|c| **c > 0.5).count() > 30);
        let mut img = RgbImage::from_pixel(60, 60, Rgb([255, 255, 255]));
        set(
            &mut img,
            face,
            &Label::new("self", 20.0, (30, 30), HPos::Center, VPos::Center).upright(),
        );
        let inked_columns = (0..60)
            .filter(|&x| (0..60).any(|y| img.get_pixel(x, y)[0] < 128))
            .count();
        let inked_rows = (0..60)
            .filter(|&y| (0..60).any(|x| img.get_pixel(x, y)[0] < 128))
            .count();
        assert!(
            inked_rows > inked_columns,
            "{inked_rows} rows, {inked_columns} columns"
        );
    }

    #[test]
    fn a_confusion_matrix_is_drawn_with_its_title_labels_and_numbers() {
        let dir = tempfile::tempdir().unwrap();
        let c = Confusion {
            counts: [[90, 10], [3, 97]],
        };
        let (titled, untitled) = (dir.path().join("a.png"), dir.path().join("b.png"));
        confusion_titled(&c, "group 1 (unseen in_lab): accuracy 93.5 %", &titled).unwrap();
        confusion_titled(&c, "", &untitled).unwrap();
        let (a, b) = (decoded(&titled), decoded(&untitled));
        assert_eq!(a.dimensions(), CONFUSION_SIZE);
        let title_band = (0, 0, CONFUSION_SIZE.0, 44);
        assert!(inked(&a, title_band) > 200, "no title drawn");
        assert_eq!(inked(&b, title_band), 0, "an empty title draws nothing");
        // Class names under the matrix and "predicted" below them.
        assert!(inked(&a, (150, 62 + 260 + 4, 260, 54)) > 300);
        // "true", rotated, left of the row names.
        assert!(inked(&a, (8, 62, 34, 260)) > 40);
        // Each cell is one colour but for its count and fraction.
        let cell = |x: u32, y: u32| -> std::collections::BTreeSet<[u8; 3]> {
            (y..y + 130)
                .flat_map(|py| (x..x + 130).map(move |px| (px, py)))
                .map(|(px, py)| a.get_pixel(px, py).0)
                .collect()
        };
        for (x, y) in [(150, 62), (280, 62), (150, 192), (280, 192)] {
            assert!(cell(x, y).len() > 10, "no numbers in the cell at {x},{y}");
        }
        assert_eq!(a.get_pixel(155, 67).0, colour(0.9));
        assert_eq!(a.get_pixel(285, 67).0, colour(0.1));
        // A long title shrinks to fit rather than running off the edges.
        confusion_titled(&c, &"a long title ".repeat(12), &untitled).unwrap();
        let long = decoded(&untitled);
        let w = CONFUSION_SIZE.0;
        assert!(inked(&long, title_band) > 200);
        assert_eq!(
            inked(&long, (0, 0, 8, 44)) + inked(&long, (w - 8, 0, 8, 44)),
            0
        );
        // confusion() keeps working, with a default title.
        confusion(&c, &untitled).unwrap();
        assert!(inked(&decoded(&untitled), title_band) > 200);
    }

    #[test]
    fn training_curves_have_axes_labels_and_a_legend() {
        let dir = tempfile::tempdir().unwrap();
        let epochs: Vec<EpochLog> = (1..=6)
            .map(|e| EpochLog {
                epoch: e,
                train_loss: 0.7 / e as f64,
                train_accuracy: 0.5 + 0.07 * e as f64,
                validation_loss: 0.8 / e as f64,
                validation_accuracy: 0.5 + 0.06 * e as f64,
                learning_rate: 1e-3,
                samples_per_sec: 100.0,
                seconds: 1.0,
            })
            .collect();
        let path = dir.path().join("curves.png");
        training_curves(&epochs, &path).unwrap();
        let img = decoded(&path);
        assert_eq!(img.dimensions(), CURVES_SIZE);
        let (w, h) = CURVES_SIZE;
        // Panel titles, the x-axis labels ("epoch"), the y-axis labels.
        assert!(inked(&img, (0, 0, w, 34)) > 100, "no panel titles");
        assert!(inked(&img, (0, h - 40, w, 40)) > 100, "no x-axis labels");
        assert!(inked(&img, (0, 60, 40, h - 140)) > 50, "no y-axis label");
        // The legend's names, right of its sample lines.
        assert!(inked(&img, (w / 2 - 110, 50, 100, 50)) > 100, "no legend");
        // Both series' colours are there (the lines and the legend).
        let has = |c: RGBColor| img.pixels().any(|p| p.0 == [c.0, c.1, c.2]);
        assert!(has(BLUE) && has(ORANGE));
        // No epochs at all still draws the empty axes.
        training_curves(&[], &path).unwrap();
        assert_eq!(decoded(&path).dimensions(), CURVES_SIZE);
    }

    #[test]
    fn a_joint_histogram_has_its_title_axes_and_colour_bar() {
        let dir = tempfile::tempdir().unwrap();
        let mut counts = vec![0.0; 4 * 4];
        counts[0] = 5.0;
        counts[15] = 2.0;
        let path = dir.path().join("hist.png");
        let h = JointHistogram {
            counts: &counts,
            bins: 4,
            x_range: (-0.3, 0.25),
            y_range: (-0.1, 0.4),
            x_label: "group 1 fc2 weight",
            y_label: "group 2 fc2 weight",
            title: "group 1 vs group 2: MI = 1.234 nats",
        };
        joint_histogram(&h, &path).unwrap();
        let img = decoded(&path);
        assert_eq!(img.dimensions(), HISTOGRAM_SIZE);
        let (w, h_px) = HISTOGRAM_SIZE;
        assert!(inked(&img, (0, 0, w - 100, 34)) > 150, "no title");
        assert!(
            inked(&img, (0, h_px - 45, w - 100, 40)) > 100,
            "no x-axis label"
        );
        let fullest = colour(1.0);
        assert!(img.pixels().any(|p| p.0 == fullest));
        let bad = JointHistogram {
            counts: &counts[..5],
            ..h
        };
        assert!(joint_histogram(&bad, &path).is_err());
    }

    #[test]
    fn a_captioned_panel_sets_titles_over_tiles_and_a_caption_under() {
        let dir = tempfile::tempdir().unwrap();
        let red = RgbImage::from_pixel(150, 100, Rgb([200, 0, 0]));
        let blue = RgbImage::from_pixel(250, 120, Rgb([0, 0, 200]));
        let path = dir.path().join("panel.png");
        captioned_panel(
            &[("vanilla", &red), ("guided backpropagation", &blue)],
            "Item 12, case 4: the arms are out of view but the proprioception says self.",
            &path,
        )
        .unwrap();
        let img = decoded(&path);
        let width = 2 * PANEL_MARGIN + 150 + PANEL_MARGIN + 250;
        let tile_top = PANEL_MARGIN + PANEL_LINE + 6;
        let caption_top = tile_top + 120 + 10;
        assert_eq!(img.width(), width);
        assert!(img.height() >= caption_top + PANEL_LINE + PANEL_MARGIN);
        assert_eq!(
            img.get_pixel(PANEL_MARGIN + 75, tile_top + 50),
            &Rgb([200, 0, 0])
        );
        assert_eq!(
            img.get_pixel(2 * PANEL_MARGIN + 150 + 125, tile_top + 110),
            &Rgb([0, 0, 200])
        );
        assert!(
            inked(&img, (PANEL_MARGIN, 0, 150, tile_top)) > 30,
            "no first title"
        );
        assert!(inked(&img, (2 * PANEL_MARGIN + 150, 0, 250, tile_top)) > 60);
        assert!(
            inked(&img, (0, caption_top, width, img.height() - caption_top)) > 200,
            "no caption"
        );
        // Small tiles: the panel widens so the caption still reads, and wraps it.
        let dot = RgbImage::from_pixel(4, 4, Rgb([0, 0, 0]));
        captioned_panel(&[("a", &dot)], &"word ".repeat(60), &path).unwrap();
        let img = decoded(&path);
        assert_eq!(img.width(), PANEL_MIN_WIDTH);
        assert!(img.height() > 4 * PANEL_LINE, "the caption did not wrap");
        assert!(captioned_panel(&[], "nothing", &path).is_err());
    }

    #[test]
    fn colour_map_runs_dark_to_dark_through_bright() {
        assert_eq!(colour(0.0), [48, 18, 59]);
        assert_eq!(colour(1.0), [122, 4, 3]);
        let mid = colour(0.6);
        assert!(mid.iter().map(|&v| u32::from(v)).sum::<u32>() > 300);
        assert_eq!(colour(f32::NAN), colour(0.0));
    }

    #[test]
    fn overlay_alpha_follows_saliency() {
        let img = saliency_rgba(&[0.0, 1.0, 0.5, 0.25], 2, 0.8);
        assert_eq!(img.get_pixel(0, 0)[3], 0);
        assert_eq!(img.get_pixel(1, 0)[3], 204);
        assert!(img.get_pixel(0, 1)[3] > img.get_pixel(1, 1)[3]);
        let frame = RgbImage::from_pixel(2, 2, Rgb([0, 0, 0]));
        let out = blend(&frame, &saliency_rgba(&[0.0; 4], 2, 1.0));
        assert_eq!(out.get_pixel(1, 1), &Rgb([0, 0, 0]));
    }
}
