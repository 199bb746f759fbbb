//! Resampling a region of a grayscale image to a given size: the downscaled copy that the face
//! detector searches, and the small crop around a tracked face that confirms it is still there.
//!
//! A separable tent filter whose radius is the scale factor (at least one pixel): antialiased when
//! shrinking, bilinear when enlarging. Samples past the image's edge repeat the edge.

use super::Gray;

/// Per-output-sample taps along one axis: source indices and weights (summing to 1) for each output
/// sample, stored flat.
#[derive(Debug, Default)]
struct Taps {
    len: Vec<usize>,
    weights: Vec<f32>,
    offsets: Vec<usize>,
    /// Source indices (edge-clamped), parallel to `weights`.
    index: Vec<usize>,
}

impl Taps {
    /// Output sample `i` (of `n`) covers source coordinates `[x0 + i·f, x0 + (i+1)·f)` with
    /// `f = (x1 - x0) / n`; pixel `k` of the source covers `[k, k+1)`.
    fn build(&mut self, x0: f64, x1: f64, n: usize, src_len: usize) {
        self.len.clear();
        self.weights.clear();
        self.offsets.clear();
        self.index.clear();
        let f = (x1 - x0) / n as f64;
        let radius = f.max(1.0);
        let last = src_len as i64 - 1;
        for i in 0..n {
            let centre = x0 + (i as f64 + 0.5) * f; // continuous coordinate
            let lo = (centre - radius - 0.5).floor() as i64;
            let hi = (centre + radius - 0.5).ceil() as i64;
            let off = self.weights.len();
            let mut sum = 0.0f64;
            for k in lo..=hi {
                let w = 1.0 - ((k as f64 + 0.5 - centre).abs() / radius);
                if w > 0.0 {
                    self.weights.push(w as f32);
                    self.index.push(k.clamp(0, last) as usize);
                    sum += w;
                }
            }
            if sum <= 0.0 {
                // Cannot happen with radius >= 1, but keep the sample defined.
                self.weights.push(1.0);
                self.index
                    .push((centre.floor() as i64).clamp(0, last) as usize);
                sum = 1.0;
            }
            for w in &mut self.weights[off..] {
                *w = (*w as f64 / sum) as f32;
            }
            self.offsets.push(off);
            self.len.push(self.weights.len() - off);
        }
    }

    fn taps(&self, i: usize) -> impl Iterator<Item = (usize, f32)> + '_ {
        let off = self.offsets[i];
        let len = self.len[i];
        self.index[off..off + len]
            .iter()
            .copied()
            .zip(self.weights[off..off + len].iter().copied())
    }
}

/// Reusable buffers for [`Resampler::resample`] (so that steady state allocates nothing).
#[derive(Debug, Default)]
pub struct Resampler {
    cols: Taps,
    rows: Taps,
    /// Horizontally filtered source rows, one per source row in use, `dst_w` wide.
    row_cache: Vec<f32>,
    row_of: Vec<usize>,
    acc: Vec<f32>,
}

impl Resampler {
    /// Resamples the region `[x0, x1) × [y0, y1)` (continuous source coordinates; it may extend past
    /// the image) of `src` to `dst_w × dst_h` samples in `out` (tight).
    ///
    /// # Panics
    /// When a size is zero or the region is empty or not finite (`Gray` guarantees the buffer).
    pub fn resample(
        &mut self,
        src: Gray<'_>,
        region: [f64; 4],
        dst_w: usize,
        dst_h: usize,
        out: &mut Vec<u8>,
    ) {
        assert!(dst_w > 0 && dst_h > 0);
        let [x0, y0, x1, y1] = region;
        assert!(
            x1 > x0 && y1 > y0 && region.iter().all(|v| v.is_finite()),
            "empty region {region:?}"
        );
        let (width, height, stride, data) = (src.width(), src.height(), src.stride(), src.data());
        self.cols.build(x0, x1, dst_w, width);
        self.rows.build(y0, y1, dst_h, height);
        // Filter each needed source row horizontally once.
        self.row_of.clear();
        self.row_of.resize(height, usize::MAX);
        let mut used = 0usize;
        for &r in &self.rows.index {
            if self.row_of[r] == usize::MAX {
                self.row_of[r] = used;
                used += 1;
            }
        }
        self.row_cache.clear();
        self.row_cache.resize(used * dst_w, 0.0);
        for r in 0..height {
            let slot = self.row_of[r];
            if slot == usize::MAX {
                continue;
            }
            let line = &data[r * stride..r * stride + width];
            let dst = &mut self.row_cache[slot * dst_w..(slot + 1) * dst_w];
            for (j, d) in dst.iter_mut().enumerate() {
                *d = self.cols.taps(j).map(|(k, w)| line[k] as f32 * w).sum();
            }
        }
        out.clear();
        out.resize(dst_w * dst_h, 0);
        self.acc.resize(dst_w, 0.0);
        for i in 0..dst_h {
            self.acc.iter_mut().for_each(|a| *a = 0.0);
            for (r, w) in self.rows.taps(i) {
                let slot = self.row_of[r];
                let line = &self.row_cache[slot * dst_w..(slot + 1) * dst_w];
                for (a, v) in self.acc.iter_mut().zip(line) {
                    *a += v * w;
                }
            }
            for (o, a) in out[i * dst_w..(i + 1) * dst_w].iter_mut().zip(&self.acc) {
                *o = (a + 0.5).clamp(0.0, 255.0) as u8;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_flat_image_stays_flat_and_a_ramp_keeps_its_mean() {
        let (w, h) = (40, 30);
        let flat = vec![77u8; w * h];
        let flat = Gray::new(&flat, w, h, w).unwrap();
        let mut r = Resampler::default();
        let mut out = Vec::new();
        r.resample(flat, [0.0, 0.0, w as f64, h as f64], 13, 9, &mut out);
        assert!(out.iter().all(|&v| v == 77));
        // Enlarging a region that extends past the edge repeats the edge.
        r.resample(flat, [-10.0, -5.0, 20.0, 10.0], 60, 30, &mut out);
        assert!(out.iter().all(|&v| v == 77));
        let ramp: Vec<u8> = (0..w * h).map(|i| ((i % w) * 6) as u8).collect();
        let ramp = Gray::new(&ramp, w, h, w).unwrap();
        r.resample(ramp, [0.0, 0.0, w as f64, h as f64], 20, 15, &mut out);
        // Output column j averages source columns 2j and 2j+1: values 12j + 3 (within rounding and
        // the tent's reach into neighbours, which is symmetric in the interior).
        for j in 1..19 {
            let v = out[5 * 20 + j] as f64;
            assert!((v - (12.0 * j as f64 + 3.0)).abs() <= 1.0, "col {j}: {v}");
        }
    }
}
