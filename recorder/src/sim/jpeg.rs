//! What a JPEG encode and decode at a given quality do to a frame's pixels:
//! baseline JPEG's lossy stages — the JFIF colour transform, chroma
//! subsampled 2×2 (4:2:0, averaged), each 8×8 block's DCT quantised with the
//! standard's Annex K tables scaled by the quality as the IJG encoder
//! scales them, then back — without the entropy coding, which loses
//! nothing. Written out for speed: an encoder and decoder from a codec
//! crate cost several times a frame's rendering at 720p. The luma's loss
//! is checked against the `image` crate's encoder and decoder in the tests
//! (that encoder keeps chroma at full resolution; libjpeg's default, and
//! so `OpenCV`'s and `image_transport`'s, halves it both ways, as here).

/// The luminance quantisation table of the JPEG standard (Annex K), natural order.
const LUMA_TABLE: [u16; 64] = [
    16, 11, 10, 16, 24, 40, 51, 61, 12, 12, 14, 19, 26, 58, 60, 55, 14, 13, 16, 24, 40, 57, 69, 56,
    14, 17, 22, 29, 51, 87, 80, 62, 18, 22, 37, 56, 68, 109, 103, 77, 24, 35, 55, 64, 81, 104, 113,
    92, 49, 64, 78, 87, 103, 121, 120, 101, 72, 92, 95, 98, 112, 100, 103, 99,
];

/// The chrominance table of Annex K, natural order.
const CHROMA_TABLE: [u16; 64] = [
    17, 18, 24, 47, 99, 99, 99, 99, 18, 21, 26, 66, 99, 99, 99, 99, 24, 26, 56, 99, 99, 99, 99, 99,
    47, 66, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99,
    99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99,
];

/// Eight samples, one from each of eight neighbouring columns (or rows),
/// transformed together.
type Lanes = [f32; 8];

/// `cos(k π / 16)`.
const COS: [f32; 8] = [
    1.0,
    0.980_785_3,
    0.923_879_5,
    0.831_469_6,
    0.707_106_77,
    0.555_570_24,
    0.382_683_43,
    0.195_090_32,
];

/// `ODD[j][n] = cos((2n + 1)(2j + 1) π / 16) / 2`: the odd frequencies' basis.
const ODD: [[f32; 4]; 4] = odd_basis();

const fn odd_basis() -> [[f32; 4]; 4] {
    let mut out = [[0.0; 4]; 4];
    let mut j = 0;
    while j < 4 {
        let mut n = 0;
        while n < 4 {
            // cos(m π / 16) for m in 0..32, folded onto 0..=8.
            let m = ((2 * n + 1) * (2 * j + 1)) % 32;
            let (k, sign) = if m <= 8 {
                (m, 1.0)
            } else if m <= 16 {
                (16 - m, -1.0)
            } else if m <= 24 {
                (m - 16, -1.0)
            } else {
                (32 - m, 1.0)
            };
            out[j][n] = if k == 8 { 0.0 } else { sign * COS[k] / 2.0 };
            n += 1;
        }
        j += 1;
    }
    out
}

#[inline]
fn add(a: &Lanes, b: &Lanes) -> Lanes {
    std::array::from_fn(|i| a[i] + b[i])
}

#[inline]
fn sub(a: &Lanes, b: &Lanes) -> Lanes {
    std::array::from_fn(|i| a[i] - b[i])
}

#[inline]
fn mix2(a: &Lanes, ka: f32, b: &Lanes, kb: f32) -> Lanes {
    std::array::from_fn(|i| a[i] * ka + b[i] * kb)
}

#[inline]
fn mix4(x: [&Lanes; 4], k: [f32; 4]) -> Lanes {
    std::array::from_fn(|i| x[0][i] * k[0] + x[1][i] * k[1] + x[2][i] * k[2] + x[3][i] * k[3])
}

/// JPEG's 1-D DCT (`X[k] = c(k)/2 Σ x[n] cos((2n+1)kπ/16)`, `c(0) = 1/√2`)
/// of the eight rows of `r`, lane by lane: the sums and differences of
/// mirrored samples give the even and the odd frequencies apart.
#[inline]
fn forward(r: &mut [Lanes; 8]) {
    let s: [Lanes; 4] = std::array::from_fn(|n| add(&r[n], &r[7 - n]));
    let d: [Lanes; 4] = std::array::from_fn(|n| sub(&r[n], &r[7 - n]));
    let (s03, s12) = (add(&s[0], &s[3]), add(&s[1], &s[2]));
    let (t03, t12) = (sub(&s[0], &s[3]), sub(&s[1], &s[2]));
    let h = 0.5 * std::f32::consts::FRAC_1_SQRT_2;
    r[0] = mix2(&s03, h, &s12, h);
    r[4] = mix2(&s03, h, &s12, -h);
    r[2] = mix2(&t03, COS[2] / 2.0, &t12, COS[6] / 2.0);
    r[6] = mix2(&t03, COS[6] / 2.0, &t12, -COS[2] / 2.0);
    for (j, basis) in ODD.iter().enumerate() {
        r[2 * j + 1] = mix4([&d[0], &d[1], &d[2], &d[3]], *basis);
    }
}

/// The inverse of [`forward`].
#[inline]
fn inverse(r: &mut [Lanes; 8]) {
    let h = 0.5 * std::f32::consts::FRAC_1_SQRT_2;
    let p0 = mix2(&r[0], h, &r[4], h);
    let p1 = mix2(&r[0], h, &r[4], -h);
    let q0 = mix2(&r[2], COS[2] / 2.0, &r[6], COS[6] / 2.0);
    let q1 = mix2(&r[2], COS[6] / 2.0, &r[6], -COS[2] / 2.0);
    let even = [add(&p0, &q0), add(&p1, &q1), sub(&p1, &q1), sub(&p0, &q0)];
    let odd: [Lanes; 4] = std::array::from_fn(|n| {
        mix4(
            [&r[1], &r[3], &r[5], &r[7]],
            [ODD[0][n], ODD[1][n], ODD[2][n], ODD[3][n]],
        )
    });
    for n in 0..4 {
        r[n] = add(&even[n], &odd[n]);
        r[7 - n] = sub(&even[n], &odd[n]);
    }
}

#[inline]
fn transpose(r: &mut [Lanes; 8]) {
    let t = *r;
    for (i, row) in r.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = t[j][i];
        }
    }
}

/// Nearest integer, ties to even, for `|x| < 2²²`, in a form that vectorises.
#[inline]
fn round(x: f32) -> f32 {
    const MAGIC: f32 = 12_582_912.0;
    (x + MAGIC) - MAGIC
}

/// A table scaled to `quality` as the IJG encoder scales it, transposed
/// (the transform leaves a block's coefficients column by column), with
/// its reciprocals.
fn scaled_table(table: &[u16; 64], quality: u8) -> ([f32; 64], [f32; 64]) {
    let q = u32::from(quality.clamp(1, 100));
    let scale = if q < 50 { 5000 / q } else { 200 - 2 * q };
    let mut step = [0.0; 64];
    for v in 0..8 {
        for u in 0..8 {
            let s = ((u32::from(table[v * 8 + u]) * scale + 50) / 100).clamp(1, 255);
            step[u * 8 + v] = s as f32;
        }
    }
    (step, step.map(|s| 1.0 / s))
}

/// One 8×8 block at `(x0, y0)` of a plane through DCT, quantisation and back.
fn block(plane: &mut [f32], stride: usize, x0: usize, y0: usize, table: &([f32; 64], [f32; 64])) {
    let mut r: [Lanes; 8] = std::array::from_fn(|y| {
        let row = &plane[(y0 + y) * stride + x0..][..8];
        std::array::from_fn(|x| row[x])
    });
    forward(&mut r);
    transpose(&mut r);
    forward(&mut r);
    let (step, inv) = table;
    for (lanes, (step, inv)) in r
        .iter_mut()
        .zip(step.chunks_exact(8).zip(inv.chunks_exact(8)))
    {
        for ((value, s), i) in lanes.iter_mut().zip(step).zip(inv) {
            *value = round(*value * i) * s;
        }
    }
    inverse(&mut r);
    transpose(&mut r);
    inverse(&mut r);
    for (y, lanes) in r.iter().enumerate() {
        plane[(y0 + y) * stride + x0..][..8].copy_from_slice(lanes);
    }
}

/// A frame's trip through JPEG at one quality, for frames of one size: the
/// planes are kept from one frame to the next.
pub struct JpegLoss {
    width: usize,
    height: usize,
    /// Luma plane size: the image's, padded to whole 16×16 macroblocks.
    padded: (usize, usize),
    luma: Vec<f32>,
    cb: Vec<f32>,
    cr: Vec<f32>,
    luma_table: ([f32; 64], [f32; 64]),
    chroma_table: ([f32; 64], [f32; 64]),
}

impl JpegLoss {
    /// For `width × height` frames at `quality` (1 to 100).
    #[must_use]
    pub fn new(width: usize, height: usize, quality: u8) -> Self {
        let padded = (width.div_ceil(16) * 16, height.div_ceil(16) * 16);
        let n = padded.0 * padded.1;
        Self {
            width,
            height,
            padded,
            luma: vec![0.0; n],
            cb: vec![0.0; n / 4],
            cr: vec![0.0; n / 4],
            luma_table: scaled_table(&LUMA_TABLE, quality),
            chroma_table: scaled_table(&CHROMA_TABLE, quality),
        }
    }

    /// Passes a `bgra8` frame (`width × height × 4` bytes) through JPEG in
    /// place; alpha is left as it is.
    pub fn apply(&mut self, bgra: &mut [u8]) {
        let (w, h) = (self.width, self.height);
        let (pw, ph) = self.padded;
        let (cw, ch) = (pw / 2, ph / 2);
        assert_eq!(bgra.len(), w * h * 4, "a frame of the size given");
        // Colour transform, level-shifted by 128; the padding repeats the
        // last column and row, as encoders pad.
        for (y, row) in self.luma.chunks_exact_mut(pw).enumerate() {
            let src = &bgra[y.min(h - 1) * w * 4..][..w * 4];
            for (d, p) in row.iter_mut().zip(src.chunks_exact(4)) {
                *d = 0.114 * f32::from(p[0]) + 0.587 * f32::from(p[1]) + 0.299 * f32::from(p[2])
                    - 128.0;
            }
            let last = row[w - 1];
            row[w..].fill(last);
        }
        let chroma_w = w.div_ceil(2);
        for cy in 0..ch {
            let top = &bgra[(2 * cy).min(h - 1) * w * 4..][..w * 4];
            let bottom = &bgra[(2 * cy + 1).min(h - 1) * w * 4..][..w * 4];
            let cb_row = &mut self.cb[cy * cw..(cy + 1) * cw];
            let cr_row = &mut self.cr[cy * cw..(cy + 1) * cw];
            let quads = top.chunks_exact(8).zip(bottom.chunks_exact(8));
            for ((t, b), (cb, cr)) in quads.zip(cb_row.iter_mut().zip(cr_row.iter_mut())) {
                let mean = |c: usize| {
                    (f32::from(t[c]) + f32::from(t[c + 4]) + f32::from(b[c]) + f32::from(b[c + 4]))
                        * 0.25
                };
                (*cb, *cr) = chroma(mean(0), mean(1), mean(2));
            }
            if w % 2 == 1 {
                let (t, b) = (&top[(w - 1) * 4..], &bottom[(w - 1) * 4..]);
                let mean = |c: usize| (f32::from(t[c]) + f32::from(b[c])) * 0.5;
                (cb_row[chroma_w - 1], cr_row[chroma_w - 1]) = chroma(mean(0), mean(1), mean(2));
            }
            let (last_cb, last_cr) = (cb_row[chroma_w - 1], cr_row[chroma_w - 1]);
            cb_row[chroma_w..].fill(last_cb);
            cr_row[chroma_w..].fill(last_cr);
        }
        for by in (0..ph).step_by(8) {
            for bx in (0..pw).step_by(8) {
                block(&mut self.luma, pw, bx, by, &self.luma_table);
            }
        }
        for plane in [&mut self.cb, &mut self.cr] {
            for by in (0..ch).step_by(8) {
                for bx in (0..cw).step_by(8) {
                    block(plane, cw, bx, by, &self.chroma_table);
                }
            }
        }
        // Back to BGR, each chroma sample covering its 2×2 pixels; the
        // luma plane is still level-shifted.
        let level = |v: f32| (v + 128.5).clamp(0.0, 255.0) as u8;
        for (y, row) in bgra.chunks_exact_mut(w * 4).enumerate() {
            let luma = &self.luma[y * pw..][..w];
            let cb = &self.cb[(y / 2) * cw..][..chroma_w];
            let cr = &self.cr[(y / 2) * cw..][..chroma_w];
            let pairs = row
                .chunks_exact_mut(8)
                .zip(luma.chunks_exact(2))
                .zip(cb.iter().zip(cr));
            for ((p, l), (&b, &r)) in pairs {
                let (db, dg, dr) = (1.772 * b, -0.344_136 * b - 0.714_136 * r, 1.402 * r);
                p[0] = level(l[0] + db);
                p[1] = level(l[0] + dg);
                p[2] = level(l[0] + dr);
                p[4] = level(l[1] + db);
                p[5] = level(l[1] + dg);
                p[6] = level(l[1] + dr);
            }
            if w % 2 == 1 {
                let (b, r, l) = (cb[chroma_w - 1], cr[chroma_w - 1], luma[w - 1]);
                let p = &mut row[(w - 1) * 4..];
                p[0] = level(l + 1.772 * b);
                p[1] = level(l - 0.344_136 * b - 0.714_136 * r);
                p[2] = level(l + 1.402 * r);
            }
        }
    }
}

/// Blue and red chroma (JFIF) of a colour, centred on 0.
#[inline]
fn chroma(b: f32, g: f32, r: f32) -> (f32, f32) {
    (
        -0.168_736 * r - 0.331_264 * g + 0.5 * b,
        0.5 * r - 0.418_688 * g - 0.081_312 * b,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A textured, noisy test frame: checks, a gradient and a red disc.
    fn frame(w: usize, h: usize, grey: bool) -> Vec<u8> {
        let mut rng = selfsense_body::rng::Rng::new(3, 9);
        let mut out = Vec::with_capacity(w * h * 4);
        for y in 0..h {
            for x in 0..w {
                let check = if (x / 12 + y / 9) % 2 == 0 {
                    50.0
                } else {
                    190.0
                };
                let disc = ((x as f64 - 40.0).powi(2) + (y as f64 - 30.0).powi(2)) < 400.0;
                for c in 0..3 {
                    let base = if disc && !grey {
                        [30.0, 40.0, 220.0][c]
                    } else {
                        check + 20.0 * ((x as f64) * 0.07 + if grey { 0.0 } else { c as f64 }).sin()
                    };
                    out.push((base + 2.4 * rng.normal()).round().clamp(0.0, 255.0) as u8);
                }
                if grey {
                    let n = out.len();
                    out[n - 2] = out[n - 3];
                    out[n - 1] = out[n - 3];
                }
                out.push(255);
            }
        }
        out
    }

    fn mean_abs(a: &[u8], b: &[u8]) -> f64 {
        let (sum, n) = a
            .chunks_exact(4)
            .zip(b.chunks_exact(4))
            .flat_map(|(p, q)| (0..3).map(move |c| (f64::from(p[c]) - f64::from(q[c])).abs()))
            .fold((0.0, 0), |(s, n), d| (s + d, n + 1));
        sum / f64::from(n)
    }

    #[test]
    fn a_flat_frame_passes_unchanged_and_the_transform_inverts() {
        // Without quantisation loss (a flat grey frame), the trip is exact.
        let mut flat = vec![128u8; 32 * 24 * 4];
        JpegLoss::new(32, 24, 75).apply(&mut flat);
        assert!(
            flat.iter().all(|&v| v == 128 || v == 255),
            "{:?}",
            &flat[..8]
        );
        let mut r: [Lanes; 8] =
            std::array::from_fn(|y| std::array::from_fn(|x| ((x * 7 + y * 3) % 11) as f32));
        let before = r;
        forward(&mut r);
        inverse(&mut r);
        for (a, b) in r.iter().flatten().zip(before.iter().flatten()) {
            assert!((a - b).abs() < 1e-4, "{a} {b}");
        }
    }

    #[test]
    fn the_loss_is_bounded_and_grows_as_quality_falls() {
        // An odd size, to cover the padding.
        let (w, h) = (101, 67);
        let original = frame(w, h, false);
        let mut last = 0.0;
        for quality in [95u8, 75, 40] {
            let mut ours = original.clone();
            JpegLoss::new(w, h, quality).apply(&mut ours);
            let loss = mean_abs(&ours, &original);
            assert!(loss > last && loss < 12.0, "quality {quality}: {loss}");
            last = loss;
        }
    }

    #[test]
    fn chroma_loses_its_finest_detail() {
        // Red and green columns one pixel wide average to their mean hue.
        let (w, h) = (32, 16);
        let mut stripes: Vec<u8> = (0..w * h)
            .flat_map(|i| {
                if i % 2 == 0 {
                    [0, 0, 200, 255]
                } else {
                    [0, 200, 0, 255]
                }
            })
            .collect();
        JpegLoss::new(w, h, 100).apply(&mut stripes);
        let red = f64::from(stripes[2]) - f64::from(stripes[1]);
        assert!(red.abs() < 80.0, "{:?}", &stripes[..8]);
    }

    #[test]
    fn the_luma_loss_matches_a_real_codec() {
        // On grey frames (the `image` crate's encoder keeps chroma at full
        // resolution, so colour would differ by design), its encoder and
        // decoder at the same quality lose as much, near the same pixels.
        let (w, h) = (101, 67);
        let original = frame(w, h, true);
        for quality in [95u8, 75, 40] {
            let mut ours = original.clone();
            JpegLoss::new(w, h, quality).apply(&mut ours);
            let loss = mean_abs(&ours, &original);
            let rgb: Vec<u8> = original
                .chunks_exact(4)
                .flat_map(|p| [p[2], p[1], p[0]])
                .collect();
            let mut jpeg = Vec::new();
            image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, quality)
                .encode(&rgb, w as u32, h as u32, image::ExtendedColorType::Rgb8)
                .unwrap();
            let decoded = image::load_from_memory_with_format(&jpeg, image::ImageFormat::Jpeg)
                .unwrap()
                .to_rgb8();
            let theirs: Vec<u8> = decoded
                .pixels()
                .flat_map(|p| [p.0[2], p.0[1], p.0[0], 255])
                .collect();
            let codec_loss = mean_abs(&theirs, &original);
            assert!(
                (loss - codec_loss).abs() < 0.2 * codec_loss,
                "quality {quality}: ours {loss}, codec {codec_loss}"
            );
            assert!(
                mean_abs(&ours, &theirs) < codec_loss,
                "quality {quality}: {} vs {codec_loss}",
                mean_abs(&ours, &theirs)
            );
        }
    }
}
