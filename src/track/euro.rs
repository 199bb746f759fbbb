//! The One Euro filter (Casiez, Roussel & Vogel, *1€ Filter: A Simple Speed-based Low-pass Filter for
//! Noisy Input in Interactive Systems*, CHI 2012), one per landmark coordinate.
//!
//! A first-order low-pass filter whose cutoff rises with the signal's speed: at rest it smooths hard
//! (cutoff `min_cutoff`), in fast motion it lets the signal through (cutoff `min_cutoff + beta·speed`),
//! so jitter goes and lag does not come. The speed is itself low-passed (cutoff `d_cutoff`).
//!
//! Landmarks move in pixels, and a face twice as large moves twice as many pixels for the same head
//! motion; so the speed is measured in face sizes per second (the caller passes the face's size), which
//! makes `beta` independent of the video's resolution and of the face's distance to the camera.

use std::f64::consts::PI;

use crate::Point;

/// The filter's parameters.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OneEuroParams {
    /// The cutoff at rest, in Hz: lower removes more jitter from a still face, and lags more on
    /// slow motion.
    pub min_cutoff: f64,
    /// How fast the cutoff rises with speed, in Hz per (face size per second): higher lags less on
    /// fast motion and lets more jitter through while moving.
    pub beta: f64,
    /// The cutoff of the speed estimate, in Hz.
    pub d_cutoff: f64,
}

impl Default for OneEuroParams {
    /// 1 Hz at rest, beta 40, speed cutoff 2 Hz: measured on the talking-head clips of
    /// `../shared/data/obama` against unsmoothed tracking, the frame-to-frame jitter of the stable
    /// points (second difference) falls by 28% (1.22% → 0.88% of the inter-ocular distance) while
    /// the mean distance to per-frame dlib landmarks grows from 0.89% to 1.21%. Lower `min_cutoff`
    /// or `beta` smooth more and lag more (0.5 Hz and 10: jitter 0.63%, error 2.2%).
    fn default() -> Self {
        OneEuroParams {
            min_cutoff: 1.0,
            beta: 40.0,
            d_cutoff: 2.0,
        }
    }
}

impl OneEuroParams {
    /// Checks that each value is finite and positive (`beta` may be 0).
    pub fn validate(&self) -> Result<(), String> {
        let ok = |v: f64| v.is_finite() && v > 0.0;
        if !ok(self.min_cutoff) {
            return Err(format!(
                "invalid smoothing min_cutoff {} (expected a positive number of Hz)",
                self.min_cutoff
            ));
        }
        if !(self.beta.is_finite() && self.beta >= 0.0) {
            return Err(format!(
                "invalid smoothing beta {} (expected >= 0)",
                self.beta
            ));
        }
        if !ok(self.d_cutoff) {
            return Err(format!(
                "invalid smoothing d_cutoff {} (expected a positive number of Hz)",
                self.d_cutoff
            ));
        }
        Ok(())
    }
}

/// The smoothing factor of a first-order low-pass filter with cutoff `cutoff` Hz for a step of `dt` s.
fn alpha(cutoff: f64, dt: f64) -> f64 {
    let tau = 1.0 / (2.0 * PI * cutoff);
    1.0 / (1.0 + tau / dt)
}

/// One filtered value.
#[derive(Debug, Clone, Copy)]
pub struct OneEuro {
    params: OneEuroParams,
    /// `(time, filtered value, filtered speed in units per second)` of the last sample.
    last: Option<(f64, f64, f64)>,
}

/// The step used when a timestamp does not advance (a duplicate or a backwards timestamp): a 30 fps
/// frame.
const FALLBACK_DT: f64 = 1.0 / 30.0;

impl OneEuro {
    pub fn new(params: OneEuroParams) -> OneEuro {
        OneEuro { params, last: None }
    }

    /// Forgets the past: the next sample passes unchanged.
    pub fn reset(&mut self) {
        self.last = None;
    }

    /// Filters sample `x` taken at time `t` (seconds); `scale` is the size that the speed is measured
    /// in (the face's size in the units of `x`; values <= 0 or non-finite count as 1). The first sample
    /// after a reset passes unchanged; a time that does not advance counts as 1/30 s later.
    pub fn filter(&mut self, x: f64, t: f64, scale: f64) -> f64 {
        let Some((t0, x0, dx0)) = self.last else {
            self.last = Some((t, x, 0.0));
            return x;
        };
        let dt = if t.is_finite() && t0.is_finite() && t > t0 {
            t - t0
        } else {
            FALLBACK_DT
        };
        let t = if t.is_finite() && t > t0 { t } else { t0 + dt };
        let scale = if scale.is_finite() && scale > 0.0 {
            scale
        } else {
            1.0
        };
        let p = &self.params;
        let dx = (x - x0) / dt;
        let a_d = alpha(p.d_cutoff, dt);
        let dx_hat = dx0 + a_d * (dx - dx0);
        let cutoff = p.min_cutoff + p.beta * dx_hat.abs() / scale;
        let a = alpha(cutoff, dt);
        let x_hat = x0 + a * (x - x0);
        self.last = Some((t, x_hat, dx_hat));
        x_hat
    }
}

/// A One Euro filter on each coordinate of a shape, the speed measured in face sizes.
#[derive(Debug, Clone)]
pub struct ShapeFilter {
    params: OneEuroParams,
    filters: Vec<OneEuro>,
}

impl ShapeFilter {
    pub fn new(params: OneEuroParams) -> ShapeFilter {
        ShapeFilter {
            params,
            filters: Vec::new(),
        }
    }

    /// Forgets the past: the next shape passes unchanged.
    pub fn reset(&mut self) {
        self.filters.clear();
    }

    /// Filters `points` taken at time `t` (seconds) of a face `size` pixels large (its rectangle's
    /// side). A shape with another number of points than the last one restarts the filter.
    pub fn filter(&mut self, points: &[Point], t: f64, size: f64) -> Vec<Point> {
        if self.filters.len() != 2 * points.len() {
            self.filters = vec![OneEuro::new(self.params); 2 * points.len()];
        }
        points
            .iter()
            .zip(self.filters.chunks_exact_mut(2))
            .map(|(p, f)| [f[0].filter(p[0], t, size), f[1].filter(p[1], t, size)])
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    const FPS: f64 = 30.0;

    fn run(params: OneEuroParams, signal: &[f64], scale: f64) -> Vec<f64> {
        let mut f = OneEuro::new(params);
        signal
            .iter()
            .enumerate()
            .map(|(i, &x)| f.filter(x, i as f64 / FPS, scale))
            .collect()
    }

    #[test]
    fn a_constant_signal_passes_unchanged() {
        let out = run(OneEuroParams::default(), &[123.25; 100], 200.0);
        assert!(out.iter().all(|&v| v == 123.25), "{out:?}");
    }

    #[test]
    fn a_step_is_followed_without_lasting_lag() {
        // A face jumping by a fifth of its size (200 px face, 40 px step).
        let mut signal = vec![100.0; 30];
        signal.extend(std::iter::repeat_n(140.0, 60));
        let out = run(OneEuroParams::default(), &signal, 200.0);
        // Moving towards the step, never overshooting it.
        for w in out[30..].windows(2) {
            assert!(w[1] >= w[0] && w[1] <= 140.0 + 1e-9, "{w:?}");
        }
        // Half the step within two frames, 95 % within five, and 99.9% within twenty.
        assert!(out[31] >= 120.0, "after two frames: {}", out[31]);
        assert!(out[34] >= 138.0, "after five frames: {}", out[34]);
        assert!(out[49] >= 139.96, "after twenty frames: {}", out[49]);
    }

    #[test]
    fn noise_on_a_still_face_is_reduced() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let signal: Vec<f64> = (0..300).map(|_| 300.0 + rng.gen_range(-1.0..1.0)).collect();
        let out = run(OneEuroParams::default(), &signal, 200.0);
        let sd = |v: &[f64]| {
            let m = v.iter().sum::<f64>() / v.len() as f64;
            (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
        };
        // Skip the start (the first sample passes unchanged).
        let (raw, smooth) = (sd(&signal[30..]), sd(&out[30..]));
        assert!(smooth < 0.5 * raw, "noise sd {raw:.3} -> {smooth:.3}");
        // Frame-to-frame jitter goes down even more.
        let jit = |v: &[f64]| v.windows(2).map(|w| (w[1] - w[0]).abs()).sum::<f64>();
        assert!(jit(&out[30..]) < 0.3 * jit(&signal[30..]));
    }

    #[test]
    fn speed_is_measured_in_face_sizes() {
        // The same motion at twice the resolution gives exactly twice the output.
        let signal: Vec<f64> = (0..60)
            .map(|i| 100.0 + 30.0 * (i as f64 / 5.0).sin())
            .collect();
        let double: Vec<f64> = signal.iter().map(|x| 2.0 * x).collect();
        let (a, b) = (
            run(OneEuroParams::default(), &signal, 100.0),
            run(OneEuroParams::default(), &double, 200.0),
        );
        for (x, y) in a.iter().zip(&b) {
            assert!((2.0 * x - y).abs() < 1e-9, "{x} {y}");
        }
    }

    #[test]
    fn a_timestamp_that_does_not_advance_is_one_frame() {
        let p = OneEuroParams::default();
        let mut f = OneEuro::new(p);
        let mut g = OneEuro::new(p);
        f.filter(10.0, 1.0, 100.0);
        g.filter(10.0, 1.0, 100.0);
        let a = f.filter(20.0, 1.0, 100.0);
        let b = g.filter(20.0, 1.0 + FALLBACK_DT, 100.0);
        assert!((a - b).abs() < 1e-9, "{a} {b}");
        assert!(f.filter(20.0, f64::NAN, 100.0).is_finite());
    }
}
