//! Small PNG figures drawn with `image`: training curves, confusion
//! matrices, joint histograms and saliency overlays. The figures carry no
//! text (the numbers are in the JSON and Markdown beside them); colours are
//! explained where the figures are referenced.

use std::path::Path;

use image::{Rgb, RgbImage, Rgba, RgbaImage};

use crate::error::{Error, Result};
use crate::eval::Confusion;
use crate::train::EpochLog;

const WHITE: Rgb<u8> = Rgb([255, 255, 255]);
const GREY: Rgb<u8> = Rgb([200, 200, 200]);
const BLUE: Rgb<u8> = Rgb([31, 119, 180]);
const ORANGE: Rgb<u8> = Rgb([255, 127, 14]);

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

fn line(img: &mut RgbImage, (x0, y0): (f64, f64), (x1, y1): (f64, f64), colour: Rgb<u8>) {
    let steps = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).max(1);
    for s in 0..=steps {
        let t = s as f64 / steps as f64;
        let (x, y) = (x0 + t * (x1 - x0), y0 + t * (y1 - y0));
        for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
            let (px, py) = (x as i64 + dx, y as i64 + dy);
            if px >= 0 && py >= 0 && (px as u32) < img.width() && (py as u32) < img.height() {
                img.put_pixel(px as u32, py as u32, colour);
            }
        }
    }
}

/// One panel: series of values over epochs, scaled to `[lo, hi]`.
fn panel(img: &mut RgbImage, x0: u32, series: &[(&[f64], Rgb<u8>)], lo: f64, hi: f64) {
    let (w, h, pad) = (300.0, 220.0, 20.0);
    let x0 = f64::from(x0);
    // Frame and quarter lines.
    for q in 0..=4 {
        let y = pad + (h - 2.0 * pad) * f64::from(q) / 4.0;
        line(img, (x0 + pad, y), (x0 + w - pad, y), GREY);
    }
    line(img, (x0 + pad, pad), (x0 + pad, h - pad), GREY);
    for (values, colour) in series {
        let n = values.len();
        let at = |i: usize, v: f64| {
            let x = if n > 1 {
                i as f64 / (n - 1) as f64
            } else {
                0.5
            };
            let y = ((v - lo) / (hi - lo).max(1e-9)).clamp(0.0, 1.0);
            (
                x0 + pad + x * (w - 2.0 * pad),
                h - pad - y * (h - 2.0 * pad),
            )
        };
        for i in 1..n {
            line(img, at(i - 1, values[i - 1]), at(i, values[i]), *colour);
        }
        if n == 1 {
            let p = at(0, values[0]);
            line(img, (p.0 - 3.0, p.1), (p.0 + 3.0, p.1), *colour);
        }
    }
}

/// Loss (left; 0 to the largest loss) and accuracy (right; 0 to 1) per
/// epoch, training in blue, validation in orange.
///
/// # Errors
/// The file cannot be written.
pub fn training_curves(epochs: &[EpochLog], path: &Path) -> Result<()> {
    let mut img = RgbImage::from_pixel(600, 220, WHITE);
    let tl: Vec<f64> = epochs.iter().map(|e| e.train_loss).collect();
    let vl: Vec<f64> = epochs.iter().map(|e| e.validation_loss).collect();
    let ta: Vec<f64> = epochs.iter().map(|e| e.train_accuracy).collect();
    let va: Vec<f64> = epochs.iter().map(|e| e.validation_accuracy).collect();
    let top = tl
        .iter()
        .chain(&vl)
        .copied()
        .fold(0.0f64, f64::max)
        .max(1e-3);
    panel(&mut img, 0, &[(&tl, BLUE), (&vl, ORANGE)], 0.0, top);
    panel(&mut img, 300, &[(&ta, BLUE), (&va, ORANGE)], 0.0, 1.0);
    save_rgb(&img, path)
}

/// A heat map of `values` (`rows × cols`, row-major), each cell `cell` pixels.
fn heat(values: &[f64], rows: usize, cols: usize, cell: u32) -> RgbImage {
    let top = values.iter().copied().fold(0.0f64, f64::max).max(1e-12);
    let mut img = RgbImage::new(cols as u32 * cell, rows as u32 * cell);
    for (k, v) in values.iter().enumerate() {
        let (r, c) = (k / cols, k % cols);
        let px = Rgb(colour((v / top) as f32));
        for y in 0..cell {
            for x in 0..cell {
                img.put_pixel(c as u32 * cell + x, r as u32 * cell + y, px);
            }
        }
    }
    img
}

/// The confusion matrix as four cells (rows actual self/environment,
/// columns predicted), coloured by each row's fraction.
///
/// # Errors
/// The file cannot be written.
pub fn confusion(c: &Confusion, path: &Path) -> Result<()> {
    let mut fractions = Vec::new();
    for row in c.counts {
        let n = (row[0] + row[1]).max(1) as f64;
        fractions.extend(row.iter().map(|v| *v as f64 / n));
    }
    save_rgb(&heat(&fractions, 2, 2, 80), path)
}

/// A joint histogram (`bins × bins`, row-major) as a heat map.
///
/// # Errors
/// The file cannot be written.
pub fn histogram(counts: &[f64], bins: usize, path: &Path) -> Result<()> {
    save_rgb(&heat(counts, bins, bins, 12), path)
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
