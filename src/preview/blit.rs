//! YUV 4:2:0 straight into the window's 0RGB buffer: nearest-sample resizing and integer table
//! arithmetic whose coefficients come from [`ColorSpec::yuv_to_rgb`].

use crate::frame::{ColorSpec, Yuv420};

/// Fixed-point (16 fractional bits) YUV → RGB tables: channel `c` of a pixel is
/// `(y[c][Y] + u[c][U] + v[c][V]) >> 16`, clamped. Built from [`ColorSpec::yuv_to_rgb`], which is affine
/// in (Y, U, V), so the matrix and range are exactly those of [`Yuv420::to_rgb`].
struct RgbTables {
    y: [[i32; 256]; 3],
    u: [[i32; 256]; 3],
    v: [[i32; 256]; 3],
    /// Clamping by table: out-of-gamut pixels are common in noisy or saturated video, and LLVM turns
    /// every arithmetic clamp into branches, whose mispredictions cost 5x the whole conversion on
    /// random input.
    sat: [u8; Self::SAT_LEN],
}

impl RgbTables {
    const ONE: f64 = 65536.0;
    /// `sat[v + SAT_OFFSET]` for integer values `v` in `-SAT_OFFSET..SAT_LEN - SAT_OFFSET`, which holds
    /// every matrix and range (sums reach about -290 and 550; checked in `new`).
    const SAT_OFFSET: i32 = 384;
    const SAT_LEN: usize = 1024;

    #[inline(always)]
    fn saturate(&self, v: i32) -> u32 {
        self.sat[((v >> 16) + Self::SAT_OFFSET) as usize & (Self::SAT_LEN - 1)] as u32
    }

    fn new(spec: ColorSpec) -> RgbTables {
        let at = |y: f64, u: f64, v: f64| spec.yuv_to_rgb([y, u, v]);
        let base = at(0.0, 128.0, 128.0);
        let (dy, du, dv) = (
            at(1.0, 128.0, 128.0),
            at(0.0, 129.0, 128.0),
            at(0.0, 128.0, 129.0),
        );
        let mut t = RgbTables {
            y: [[0; 256]; 3],
            u: [[0; 256]; 3],
            v: [[0; 256]; 3],
            sat: [0; Self::SAT_LEN],
        };
        for (i, s) in t.sat.iter_mut().enumerate() {
            *s = (i as i32 - Self::SAT_OFFSET).clamp(0, 255) as u8;
        }
        for c in 0..3 {
            let (ky, ku, kv) = (dy[c] - base[c], du[c] - base[c], dv[c] - base[c]);
            for i in 0..256 {
                let s = i as f64;
                // The constant term and the rounding half ride on the luma table.
                t.y[c][i] = ((base[c] + ky * s + 0.5) * Self::ONE).round() as i32;
                t.u[c][i] = (ku * (s - 128.0) * Self::ONE).round() as i32;
                t.v[c][i] = (kv * (s - 128.0) * Self::ONE).round() as i32;
            }
            let lo = |a: &[i32; 256]| *a.iter().min().unwrap() >> 16;
            let hi = |a: &[i32; 256]| *a.iter().max().unwrap() >> 16;
            let (min, max) = (
                lo(&t.y[c]) + lo(&t.u[c]) + lo(&t.v[c]),
                hi(&t.y[c]) + hi(&t.u[c]) + hi(&t.v[c]) + 2,
            );
            assert!(
                min >= -Self::SAT_OFFSET && max < Self::SAT_LEN as i32 - Self::SAT_OFFSET,
                "{spec:?} channel {c} reaches {min}..={max}, beyond the clamping table"
            );
        }
        t
    }
}

/// The source index sampled for each of `dst` output positions over `src` input positions: the input
/// sample under the centre of each output pixel (the identity when the sizes are equal).
pub(super) fn sample_positions(src: usize, dst: usize) -> Vec<usize> {
    (0..dst)
        .map(|i| ((2 * i + 1) * src / (2 * dst)).min(src - 1))
        .collect()
}

/// Converts `frame` to 0RGB and draws it, resized to `w`x`h` (nearest sample), into the rectangle at
/// (`x0`, `y0`) of `dst`, a buffer `stride` pixels wide. The colours are those of
/// [`Yuv420::to_rgb`]`(spec)` within ±1 per channel. The rectangle must lie inside `dst`.
#[allow(clippy::too_many_arguments)]
pub fn blit_yuv(
    frame: &Yuv420,
    spec: ColorSpec,
    dst: &mut [u32],
    stride: usize,
    x0: usize,
    y0: usize,
    w: usize,
    h: usize,
) {
    if w == 0 || h == 0 || frame.width == 0 || frame.height == 0 {
        return;
    }
    let t = RgbTables::new(spec);
    let cols: Vec<(usize, usize)> = sample_positions(frame.width, w)
        .into_iter()
        .map(|x| (x, x / 2))
        .collect();
    let rows = sample_positions(frame.height, h);
    let cw = frame.chroma_width();
    for (dy, &sy) in rows.iter().enumerate() {
        let yrow = &frame.y[sy * frame.width..(sy + 1) * frame.width];
        let crow = (sy / 2) * cw;
        let urow = &frame.u[crow..crow + cw];
        let vrow = &frame.v[crow..crow + cw];
        let start = (y0 + dy) * stride + x0;
        let out = &mut dst[start..start + w];
        for (o, &(sx, cx)) in out.iter_mut().zip(&cols) {
            let (y, u, v) = (yrow[sx] as usize, urow[cx] as usize, vrow[cx] as usize);
            let r = t.saturate(t.y[0][y] + t.u[0][u] + t.v[0][v]);
            let g = t.saturate(t.y[1][y] + t.u[1][u] + t.v[1][v]);
            let b = t.saturate(t.y[2][y] + t.u[2][u] + t.v[2][v]);
            *o = (r << 16) | (g << 8) | b;
        }
    }
}
