//! Area-average resizing of a camera frame's pixels to a training or view
//! image, RGB, in one pass over the source pixels.
//!
//! Every output pixel is the mean of the source pixels whose box it covers
//! (integer box bounds; when enlarging, the nearest source pixel). The
//! source is a frame's [`PixelRows`] (the recorder's one decoding of every
//! image message), which for the 8-bit encodings are the message's own
//! bytes: each source byte is read once and no full-size intermediate is
//! made, which is what makes the dataset builder's cost per sample small
//! (see `BENCHMARKS.md`).

use selfsense_recorder::ros2msg::sensor_msgs::{FrameError, PixelRows};

/// The source span `[start, end)` that output index `i` of `out` covers in `len`.
pub(crate) fn span(i: usize, out: usize, len: usize) -> (usize, usize) {
    let start = i * len / out;
    let end = ((i + 1) * len / out).max(start + 1).min(len);
    (start, end)
}

/// Resizes `rows` to `size × size` RGB (3 bytes a pixel, row-major).
///
/// # Errors
/// `size` is 0.
pub fn area_resize_rgb(rows: &PixelRows<'_>, size: u32) -> Result<Vec<u8>, FrameError> {
    area_resize_rgb_to(rows, size, size)
}

/// Resizes `rows` to `out_width × out_height` RGB (3 bytes a pixel, row-major).
///
/// # Errors
/// An output side is 0.
pub fn area_resize_rgb_to(
    rows: &PixelRows<'_>,
    out_width: u32,
    out_height: u32,
) -> Result<Vec<u8>, FrameError> {
    if out_width == 0 || out_height == 0 {
        return Err(FrameError::Empty {
            width: out_width,
            height: out_height,
        });
    }
    let (width, height) = (rows.width() as usize, rows.height() as usize);
    let (out_w, out_h) = (out_width as usize, out_height as usize);
    let bpp = rows.bytes_per_pixel();
    // Which byte of a pixel holds red, green and blue.
    let channels = rows.channels();
    let columns: Vec<(usize, usize)> = (0..out_w).map(|i| span(i, out_w, width)).collect();
    let mut out = vec![0u8; out_w * out_h * 3];
    let mut sums = vec![0u32; out_w * 3];
    // Every column box as wide as the others (the width a whole multiple
    // of the output's): the boxes are consecutive runs of the row.
    let uniform = (width >= out_w && width.is_multiple_of(out_w)).then_some(width / out_w);
    for (oy, out_row) in out.chunks_exact_mut(out_w * 3).enumerate() {
        let (y0, y1) = span(oy, out_h, height);
        sums.fill(0);
        for y in y0..y1 {
            let row = rows.row(y);
            // The common pixel sizes with their size known to the compiler,
            // which then unrolls and vectorises the sums.
            match (bpp, uniform) {
                (3, Some(fx)) => add_row_uniform::<3>(row, fx, channels, &mut sums),
                (4, Some(fx)) => add_row_uniform::<4>(row, fx, channels, &mut sums),
                (1, _) => add_row::<1>(row, &columns, channels, &mut sums),
                (3, _) => add_row::<3>(row, &columns, channels, &mut sums),
                (4, _) => add_row::<4>(row, &columns, channels, &mut sums),
                _ => add_row_any(row, bpp, &columns, channels, &mut sums),
            }
        }
        for ((x0, x1), (sum, px)) in columns
            .iter()
            .zip(sums.chunks_exact(3).zip(out_row.chunks_exact_mut(3)))
        {
            let count = ((x1 - x0) * (y1 - y0)) as u32;
            let (half, count) = (f64::from(count / 2), f64::from(count));
            for c in 0..3 {
                // The rounded mean, `(sum + count / 2) / count` in integers:
                // a division of integers below 2^53 is exact in f64 when its
                // quotient is a whole number and otherwise misses it by far
                // less than its distance to the next whole number (at least
                // 1 / count, against an error of about 255 · 2^-53), so the
                // truncation is the integer quotient. A 32-bit integer
                // division per byte was most of the resize's time.
                px[c] = ((f64::from(sum[c]) + half) / count) as u8;
            }
        }
    }
    Ok(out)
}

/// The sums (red, green, blue) of `pixels`, each `BPP` bytes.
fn box_sums<const BPP: usize>(pixels: &[u8], [r, g, b]: [usize; 3]) -> [u32; 3] {
    let mut sums = [0u32; 3];
    for px in pixels.chunks_exact(BPP) {
        sums[0] += u32::from(px[r]);
        sums[1] += u32::from(px[g]);
        sums[2] += u32::from(px[b]);
    }
    sums
}

/// Adds each column box's pixels of `row` (pixels of `BPP` bytes) to its
/// sums (red, green, blue).
fn add_row<const BPP: usize>(
    row: &[u8],
    columns: &[(usize, usize)],
    channels: [usize; 3],
    sums: &mut [u32],
) {
    for ((x0, x1), sum) in columns.iter().zip(sums.chunks_exact_mut(3)) {
        let add = box_sums::<BPP>(&row[x0 * BPP..x1 * BPP], channels);
        sum.iter_mut().zip(add).for_each(|(s, a)| *s += a);
    }
}

/// [`add_row`] when every box is `fx` pixels wide and they tile the row.
fn add_row_uniform<const BPP: usize>(
    row: &[u8],
    fx: usize,
    channels: [usize; 3],
    sums: &mut [u32],
) {
    for (group, sum) in row.chunks_exact(fx * BPP).zip(sums.chunks_exact_mut(3)) {
        let add = box_sums::<BPP>(group, channels);
        sum.iter_mut().zip(add).for_each(|(s, a)| *s += a);
    }
}

/// [`add_row`] for any pixel size.
fn add_row_any(
    row: &[u8],
    bpp: usize,
    columns: &[(usize, usize)],
    channels: [usize; 3],
    sums: &mut [u32],
) {
    for ((x0, x1), sum) in columns.iter().zip(sums.chunks_exact_mut(3)) {
        for px in row[x0 * bpp..x1 * bpp].chunks_exact(bpp) {
            sum[0] += u32::from(px[channels[0]]);
            sum[1] += u32::from(px[channels[1]]);
            sum[2] += u32::from(px[channels[2]]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use selfsense_recorder::ros2msg::Image;
    use selfsense_recorder::ros2msg::sensor_msgs::{CompressedImage, ImageMessage, PixelEncoding};

    fn image(width: u32, height: u32, encoding: &str, data: Vec<u8>) -> Image {
        let bpp = PixelEncoding::parse(encoding).unwrap().bytes_per_pixel() as u32;
        Image {
            width,
            height,
            encoding: encoding.to_owned(),
            step: width * bpp,
            data,
            ..Image::default()
        }
    }

    fn resize(image: &Image, size: u32) -> Result<Vec<u8>, FrameError> {
        area_resize_rgb(&PixelRows::of_image(image)?, size)
    }

    /// Each output pixel as the rounded mean of its box of the decoded
    /// RGB source, one pixel at a time.
    fn reference(rgb: &[u8], width: usize, height: usize, out_w: usize, out_h: usize) -> Vec<u8> {
        let mut out = Vec::with_capacity(out_w * out_h * 3);
        for oy in 0..out_h {
            let (y0, y1) = span(oy, out_h, height);
            for ox in 0..out_w {
                let (x0, x1) = span(ox, out_w, width);
                for c in 0..3 {
                    let mut sum = 0u32;
                    for y in y0..y1 {
                        for x in x0..x1 {
                            sum += u32::from(rgb[(y * width + x) * 3 + c]);
                        }
                    }
                    let count = ((x1 - x0) * (y1 - y0)) as u32;
                    out.push(((sum + count / 2) / count) as u8);
                }
            }
        }
        out
    }

    #[test]
    fn every_pixel_size_gives_the_box_means() {
        // Widths that are whole multiples of the output's take the
        // uniform path (40 → 20, 37 → 37 or 1); the others the general one.
        for (encoding, bpp) in [
            ("mono8", 1),
            ("rgb8", 3),
            ("bgr8", 3),
            ("bgra8", 4),
            ("rgba8", 4),
        ] {
            for (width, height) in [(37u32, 23u32), (40, 24)] {
                let data: Vec<u8> = (0..(width * height) as usize * bpp)
                    .map(|i| (i * 31 % 253) as u8)
                    .collect();
                let source = image(width, height, encoding, data);
                let rgb = source.to_rgb8().unwrap();
                let rows = PixelRows::of_image(&source).unwrap();
                for (out_w, out_h) in [
                    (width, height),
                    (20, 12),
                    (18, 11),
                    (5, 7),
                    (1, 1),
                    (74, 30),
                ] {
                    assert_eq!(
                        area_resize_rgb_to(&rows, out_w, out_h).unwrap(),
                        reference(
                            &rgb,
                            width as usize,
                            height as usize,
                            out_w as usize,
                            out_h as usize
                        ),
                        "{encoding} {width}×{height} to {out_w}×{out_h}"
                    );
                }
            }
        }
    }

    #[test]
    fn averages_boxes_and_swaps_bgr() {
        // 4×2 bgra8: left half blue 200, right half red 100 → 2×2 RGB.
        let mut data = Vec::new();
        for _ in 0..2 {
            for x in 0..4 {
                data.extend_from_slice(if x < 2 {
                    &[200, 0, 0, 255]
                } else {
                    &[0, 0, 100, 255]
                });
            }
        }
        let out = resize(&image(4, 2, "bgra8", data), 2).unwrap();
        assert_eq!(out, vec![0, 0, 200, 100, 0, 0, 0, 0, 200, 100, 0, 0]);
    }

    #[test]
    fn non_square_outputs_keep_the_layout() {
        // 4×2 rgb8, pixel value = 10x + y in every channel → 2×1.
        let data: Vec<u8> = (0..2)
            .flat_map(|y| (0..4).flat_map(move |x| [10 * x + y; 3]))
            .collect();
        let source = image(4, 2, "rgb8", data);
        let rows = PixelRows::of_image(&source).unwrap();
        let out = area_resize_rgb_to(&rows, 2, 1).unwrap();
        // Means of {0,10,1,11} = 5.5 → 6 and {20,30,21,31} = 25.5 → 26.
        assert_eq!(out, vec![6, 6, 6, 26, 26, 26]);
        assert!(area_resize_rgb_to(&rows, 0, 1).is_err());
    }

    #[test]
    fn mean_is_rounded_and_mono_is_grey() {
        let out = resize(&image(2, 1, "mono8", vec![10, 13]), 1).unwrap();
        assert_eq!(out, vec![12, 12, 12]);
    }

    #[test]
    fn agrees_with_rgb_decoding_when_sizes_match() {
        let data: Vec<u8> = (0..5 * 3 * 3).map(|i| (i * 7 % 251) as u8).collect();
        let src = image(
            5,
            5,
            "rgb8",
            data.iter().copied().cycle().take(75).collect(),
        );
        assert_eq!(resize(&src, 5).unwrap(), src.to_rgb8().unwrap());
        // Depth too: the resize reads what the decoding made.
        let depth: Vec<u8> = (0..25u16).flat_map(|v| (v * 100).to_le_bytes()).collect();
        let depth = image(5, 5, "16UC1", depth);
        assert_eq!(resize(&depth, 5).unwrap(), depth.to_rgb8().unwrap());
    }

    #[test]
    fn a_compressed_frame_resizes_like_its_raw_pixels() {
        let raw = image(4, 4, "rgb8", (0..48).map(|i| (i * 5) as u8).collect());
        let mut png = std::io::Cursor::new(Vec::new());
        image::RgbImage::from_raw(4, 4, raw.data.clone())
            .unwrap()
            .write_to(&mut png, image::ImageFormat::Png)
            .unwrap();
        let compressed = ImageMessage::Compressed(CompressedImage {
            format: "png".into(),
            data: png.into_inner(),
            ..CompressedImage::default()
        });
        assert_eq!(
            area_resize_rgb(&compressed.rows().unwrap(), 2).unwrap(),
            resize(&raw, 2).unwrap()
        );
    }

    #[test]
    fn enlarging_repeats_pixels_and_short_data_is_an_error() {
        let out = resize(&image(1, 1, "rgb8", vec![1, 2, 3]), 2).unwrap();
        assert_eq!(out, [1, 2, 3].repeat(4));
        assert!(resize(&image(2, 2, "rgb8", vec![0; 5]), 2).is_err());
    }
}
