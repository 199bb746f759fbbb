//! Colour adaptation (see docs/ARCHITECTURE.md, 'Compositing'): the target photo's skin is mapped
//! onto the source's, per Y, Cb and Cr, by a gain and a bias taken from robust statistics of both
//! faces. The source's statistics are measured in every frame before the face is overwritten and
//! smoothed over time so that the colour does not flicker; the gain is bounded so that a bad
//! measurement cannot ruin the face.

use super::Compositor;
use crate::appearance::raster::{for_each_span, Clip};
use crate::frame::Yuv420;
use crate::geometry::{BBox, Mesh};
use crate::Point;

/// Robust location and spread of Y, Cb, Cr over a face (the non-mouth triangles): `mean` is the median
/// and `std` the interquartile range over 1.349 (the standard deviation of a normal distribution).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ColorStats {
    pub mean: [f64; 3],
    pub std: [f64; 3],
}

/// Gains of the colour adaptation are kept in this range, so that a bad measurement (a hand over the
/// face, a dark frame) cannot turn the face into noise or a flat mask.
pub const GAIN_RANGE: (f64, f64) = (0.8, 1.25);

impl Compositor {
    /// The per-channel gain and bias for the photo in this frame: identity with colour matching off;
    /// otherwise the source's skin is measured at `source_shape` (when it is usable) into the
    /// smoothed statistics, which are then matched (identity until the first measurement).
    pub(super) fn color_gain_bias(
        &mut self,
        frame: &Yuv420,
        source_shape: Option<&[Point]>,
    ) -> ([f64; 3], [f64; 3]) {
        if !self.options.color_match {
            return ([1.0; 3], [0.0; 3]);
        }
        if let Some(s) = source_shape.filter(|s| s.len() >= self.min_points) {
            if let Some(m) = face_stats(frame, s, &self.mesh) {
                let k = self.options.color_smoothing.clamp(0.0, 0.999);
                self.source_ema = Some(match self.source_ema {
                    Some(e) => ColorStats {
                        mean: std::array::from_fn(|c| k * e.mean[c] + (1.0 - k) * m.mean[c]),
                        std: std::array::from_fn(|c| k * e.std[c] + (1.0 - k) * m.std[c]),
                    },
                    None => m,
                });
            }
        }
        match self.source_ema {
            Some(s) => color_map(&self.target_stats, &s),
            None => ([1.0; 3], [0.0; 3]),
        }
    }
}

/// Per-channel gain and bias mapping the target's statistics onto the source's.
fn color_map(target: &ColorStats, source: &ColorStats) -> ([f64; 3], [f64; 3]) {
    let mut gain = [1.0; 3];
    let mut bias = [0.0; 3];
    for c in 0..3 {
        let g = if target.std[c] > 1e-3 {
            source.std[c] / target.std[c]
        } else {
            1.0
        };
        gain[c] = g.clamp(GAIN_RANGE.0, GAIN_RANGE.1);
        bias[c] = source.mean[c] - gain[c] * target.mean[c];
    }
    (gain, bias)
}

/// Skin statistics of the face at `shape` in `img`: the non-mouth triangles sampled on a sparse grid
/// (about 40 samples across the face). None when fewer than 16 samples fall inside the image or the
/// shape is unusable.
pub fn face_stats(img: &Yuv420, shape: &[Point], mesh: &Mesh) -> Option<ColorStats> {
    let bb = BBox::of(shape)?;
    let (w, h) = (img.width, img.height);
    let cw = img.chroma_width();
    if w == 0
        || h == 0
        || img.y.len() < w * h
        || img.u.len() < cw * img.chroma_height()
        || img.v.len() < cw * img.chroma_height()
    {
        return None;
    }
    if bb.width().max(bb.height()) > 64.0 * (w.max(h) as f64) {
        return None;
    }
    let step = ((bb.width().max(bb.height()) / 40.0) as usize).max(1);
    let clip = Clip {
        x0: 0,
        y0: 0,
        x1: w as i64,
        y1: h as i64,
    };
    // Robust statistics (median and interquartile range from 256-bin histograms): the face region
    // holds brows, eyes, nostrils and lips besides skin, and a plain mean/std transfer would let those
    // features set the skin's gain (a pale, low-contrast target on a high-contrast source came out far
    // lighter than the source's skin).
    let mut hist = [[0u32; 256]; 3];
    let mut n = 0usize;
    for (j, t) in mesh.triangles.iter().enumerate() {
        if mesh.mouth.get(j).copied().unwrap_or(false) || t.iter().any(|&i| i >= shape.len()) {
            continue;
        }
        for_each_span(
            [shape[t[0]], shape[t[1]], shape[t[2]]],
            clip,
            step,
            |y, xs, xe| {
                let mut x = xs.next_multiple_of(step);
                while x < xe {
                    let ci = (y / 2) * cw + x / 2;
                    hist[0][img.y[y * w + x] as usize] += 1;
                    hist[1][img.u[ci] as usize] += 1;
                    hist[2][img.v[ci] as usize] += 1;
                    n += 1;
                    x += step;
                }
            },
        );
    }
    if n < 16 {
        return None;
    }
    let quantile = |h: &[u32; 256], q: f64| -> f64 {
        // The value below which a fraction q of the samples lie, interpolated within the bin.
        let target = q * n as f64;
        let mut acc = 0.0;
        for (v, &c) in h.iter().enumerate() {
            let next = acc + c as f64;
            if next >= target && c > 0 {
                return v as f64 - 0.5 + (target - acc) / c as f64;
            }
            acc = next;
        }
        255.0
    };
    Some(ColorStats {
        mean: std::array::from_fn(|c| quantile(&hist[c], 0.5)),
        // IQR / 1.349 is the standard deviation of a normal distribution with that IQR.
        std: std::array::from_fn(|c| {
            ((quantile(&hist[c], 0.75) - quantile(&hist[c], 0.25)) / 1.349).max(0.5)
        }),
    })
}

#[cfg(test)]
mod tests {
    use super::super::tests::{inside, raw, setup};
    use super::*;
    use crate::composite::{CompositeOptions, MouthSource};

    #[test]
    fn color_match_maps_the_target_statistics_onto_the_source() {
        let mut s = setup(CompositeOptions {
            color_match: true,
            ..raw()
        });
        // The source face is the photo with a per-channel affine change: the colour mapping must undo
        // the difference, so the render reproduces the source.
        let (g, b) = ([0.85, 1.2, 0.9], [20.0, -30.0, 25.0]);
        let mut frame = s.tex.clone();
        for (c, p) in [&mut frame.y, &mut frame.u, &mut frame.v]
            .into_iter()
            .enumerate()
        {
            p.iter_mut()
                .for_each(|v| *v = (*v as f64 * g[c] + b[c]).round() as u8);
        }
        let source = frame.clone();
        let n = s.neutral.clone();
        let want = face_stats(&source, &n, &s.comp.mesh).unwrap();
        // The source's skin is measured in this render (the frame is the source, so drawing nothing
        // would pass as well: the flat frame below is the real check)…
        s.comp
            .render(&mut frame, Some(&n), &n, None, MouthSource::None)
            .unwrap();
        // …and kept for a frame without a usable source shape: painted flat, so that only the photo,
        // mapped onto the source's statistics, can bring back the source's face.
        let mut rendered = source.clone();
        rendered.y.fill(16);
        rendered.u.fill(128);
        rendered.v.fill(128);
        let flat = rendered.clone();
        s.comp
            .render(&mut rendered, None, &n, None, MouthSource::None)
            .unwrap();
        for img in [&frame, &rendered] {
            let got = face_stats(img, &n, &s.comp.mesh).unwrap();
            for c in 0..3 {
                assert!(
                    (got.mean[c] - want.mean[c]).abs() < 1.0,
                    "mean {c}: {got:?} {want:?}"
                );
                assert!(
                    (got.std[c] / want.std[c] - 1.0).abs() < 0.05,
                    "std {c}: {got:?} {want:?}"
                );
            }
        }
        // Pixelwise: within rounding of the two affine maps and the sparse estimate of the stats,
        // inside the face; the flat frame's pixels far outside it are untouched.
        let ring = &n[..24];
        let mut checked = 0;
        for y in 0..160 {
            for x in 0..160 {
                let i = y * 160 + x;
                if inside(ring, [x as f64, y as f64], 0.5) {
                    assert!((frame.y[i] as i32 - source.y[i] as i32).abs() <= 3);
                    assert!(
                        (rendered.y[i] as i32 - source.y[i] as i32).abs() <= 3,
                        "{x},{y}: {} drawn, {} in the source",
                        rendered.y[i],
                        source.y[i]
                    );
                    checked += 1;
                }
            }
        }
        assert!(checked > 7000, "{checked}");
        assert_eq!(rendered.y[0], flat.y[0]);
        assert_eq!(rendered.y[160 * 160 - 1], flat.y[160 * 160 - 1]);
        // Smoothing: a second, brighter source moves the state only part of the way.
        let mut s2 = setup(CompositeOptions {
            color_match: true,
            color_smoothing: 0.5,
            ..raw()
        });
        let mut f = source.clone();
        s2.comp
            .render(&mut f, Some(&n), &n, None, MouthSource::None);
        let first = s2.comp.source_stats().unwrap().mean[0];
        let mut bright = source.clone();
        bright.y.iter_mut().for_each(|v| *v = v.saturating_add(20));
        s2.comp
            .render(&mut bright, Some(&n), &n, None, MouthSource::None);
        let second = s2.comp.source_stats().unwrap().mean[0];
        assert!((second - first - 10.0).abs() < 1.0, "{first} -> {second}");
        // Extreme sources: the gain stays in range.
        let (gain, _) = color_map(
            &s.comp.target_stats(),
            &ColorStats {
                mean: [100.0; 3],
                std: [1000.0, 0.0, 10.0],
            },
        );
        assert!(gain
            .iter()
            .all(|g| (GAIN_RANGE.0..=GAIN_RANGE.1).contains(g)));
    }
}
