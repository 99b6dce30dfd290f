//! Area-average resizing straight from a recorded image's encoding to a
//! square RGB training image, in one pass over the source pixels.
//!
//! Every output pixel is the mean of the source pixels whose box it covers
//! (integer box bounds; when enlarging, the nearest source pixel). Compared
//! with decoding to RGB and then filtering, this reads each source byte once
//! and never allocates a full-size intermediate, which is what makes the
//! dataset builder's cost per sample small (see `BENCHMARKS.md`).

use selfsense_recorder::ros2msg::sensor_msgs::PixelEncoding;
use selfsense_recorder::ros2msg::{CdrError, Image};

/// The source span `[start, end)` that output index `i` of `out` covers in `len`.
pub(crate) fn span(i: usize, out: usize, len: usize) -> (usize, usize) {
    let start = i * len / out;
    let end = ((i + 1) * len / out).max(start + 1).min(len);
    (start, end)
}

/// Resizes `image` to `size × size` RGB (3 bytes a pixel, row-major).
///
/// # Errors
/// The image's encoding is not one we decode, or its data is short.
pub fn area_resize_rgb(image: &Image, size: u32) -> Result<Vec<u8>, CdrError> {
    area_resize_rgb_to(image, size, size)
}

/// Resizes `image` to `out_width × out_height` RGB (3 bytes a pixel, row-major).
///
/// # Errors
/// The image's encoding is not one we decode, its data is short, or an
/// output side is 0.
pub fn area_resize_rgb_to(
    image: &Image,
    out_width: u32,
    out_height: u32,
) -> Result<Vec<u8>, CdrError> {
    let encoding = image.validate()?;
    let (width, height) = (image.width as usize, image.height as usize);
    let (out_w, out_h) = (out_width as usize, out_height as usize);
    if out_w == 0 || out_h == 0 {
        return Err(CdrError::Inconsistent("an output side is 0".to_owned()));
    }
    if width == 0 || height == 0 {
        return Err(CdrError::Inconsistent("the image has no pixels".to_owned()));
    }
    let bpp = encoding.bytes_per_pixel();
    // Which byte of a pixel holds red, green and blue.
    let channels: [usize; 3] = match encoding {
        PixelEncoding::Bgra8 | PixelEncoding::Bgr8 => [2, 1, 0],
        PixelEncoding::Rgba8 | PixelEncoding::Rgb8 => [0, 1, 2],
        PixelEncoding::Mono8 => [0, 0, 0],
    };
    let columns: Vec<(usize, usize)> = (0..out_w).map(|i| span(i, out_w, width)).collect();
    let mut out = vec![0u8; out_w * out_h * 3];
    let mut sums = vec![0u32; out_w * 3];
    for (oy, out_row) in out.chunks_exact_mut(out_w * 3).enumerate() {
        let (y0, y1) = span(oy, out_h, height);
        sums.fill(0);
        for y in y0..y1 {
            let row = &image.data[y * image.step as usize..][..width * bpp];
            for ((x0, x1), sum) in columns.iter().zip(sums.chunks_exact_mut(3)) {
                for px in row[x0 * bpp..x1 * bpp].chunks_exact(bpp) {
                    sum[0] += u32::from(px[channels[0]]);
                    sum[1] += u32::from(px[channels[1]]);
                    sum[2] += u32::from(px[channels[2]]);
                }
            }
        }
        for ((x0, x1), (sum, px)) in columns
            .iter()
            .zip(sums.chunks_exact(3).zip(out_row.chunks_exact_mut(3)))
        {
            let count = ((x1 - x0) * (y1 - y0)) as u32;
            for c in 0..3 {
                // Rounded mean; a mean of u8 values fits in u8.
                px[c] = ((sum[c] + count / 2) / count) as u8;
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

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
        let out = area_resize_rgb(&image(4, 2, "bgra8", data), 2).unwrap();
        assert_eq!(out, vec![0, 0, 200, 100, 0, 0, 0, 0, 200, 100, 0, 0]);
    }

    #[test]
    fn non_square_outputs_keep_the_layout() {
        // 4×2 rgb8, pixel value = 10x + y in every channel → 2×1.
        let data: Vec<u8> = (0..2)
            .flat_map(|y| (0..4).flat_map(move |x| [10 * x + y; 3]))
            .collect();
        let out = area_resize_rgb_to(&image(4, 2, "rgb8", data), 2, 1).unwrap();
        // Means of {0,10,1,11} = 5.5 → 6 and {20,30,21,31} = 25.5 → 26.
        assert_eq!(out, vec![6, 6, 6, 26, 26, 26]);
        assert!(area_resize_rgb_to(&image(1, 1, "rgb8", vec![0; 3]), 0, 1).is_err());
    }

    #[test]
    fn mean_is_rounded_and_mono_is_grey() {
        let out = area_resize_rgb(&image(2, 1, "mono8", vec![10, 13]), 1).unwrap();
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
        assert_eq!(area_resize_rgb(&src, 5).unwrap(), src.to_rgb8().unwrap());
    }

    #[test]
    fn enlarging_repeats_pixels_and_short_data_is_an_error() {
        let out = area_resize_rgb(&image(1, 1, "rgb8", vec![1, 2, 3]), 2).unwrap();
        assert_eq!(out, [1, 2, 3].repeat(4));
        assert!(area_resize_rgb(&image(2, 2, "rgb8", vec![0; 5]), 2).is_err());
    }
}
