//! Gaussian kernels on neutral faces (see docs/ARCHITECTURE.md, 'The regressions'): how Personal
//! turns a person's neutral shape and neutral appearance into the weights of its regressor, and
//! what those kernels are allowed to see.
//!
//! The kernel vectors are deliberately *not* normalized to sum to one: row-normalized kernels only
//! average the neighbours' regressors, while wide unnormalized Gaussians act almost linearly in the
//! features and personalize far better. Keep bandwidths at or above
//! [`median_distance`] of the training features; `sigma = f64::INFINITY` switches a kernel off
//! (all ones, so Personal collapses to one regressor for everybody).
//!
//! The appearance feature is a gradient image normalized by its RMS (see [`appearance_feature`]):
//! invariant to a global brightness offset (the gradient removes it) and to a global contrast gain
//! (the RMS division removes it), and mostly blind to smooth illumination, which has small
//! gradients, while it keeps edges — the folds and lines that predict wrinkles.

/// k(x)_j = exp(−‖x − c_j‖² / (2σ²)).
#[derive(Clone, Debug)]
pub struct GaussianKernel {
    pub centers: Vec<Vec<f64>>,
    pub sigma: f64,
}

impl GaussianKernel {
    /// One value per centre, in (0, 1]; a centre of a different dimension than `x` gets 0 (with a
    /// warning). σ = ∞ gives all ones; σ ≤ 0 (or NaN) gives 1 only at an exact match.
    pub fn vector(&self, x: &[f64]) -> Vec<f64> {
        self.centers
            .iter()
            .map(|c| {
                if c.len() != x.len() {
                    tracing::warn!(
                        "kernel: feature of length {}, centre of length {}",
                        x.len(),
                        c.len()
                    );
                    return 0.0;
                }
                if self.sigma == f64::INFINITY {
                    return 1.0;
                }
                let d2 = sq_dist(c, x);
                if self.sigma > 0.0 {
                    (-d2 / (2.0 * self.sigma * self.sigma)).exp()
                } else if d2 == 0.0 {
                    1.0
                } else {
                    0.0
                }
            })
            .collect()
    }
}

fn sq_dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// The median of the pairwise Euclidean distances (0 with fewer than two points): the unit in which
/// bandwidths are chosen.
pub fn median_distance(points: &[Vec<f64>]) -> f64 {
    let mut d: Vec<f64> = Vec::with_capacity(points.len() * points.len().saturating_sub(1) / 2);
    for (i, a) in points.iter().enumerate() {
        for b in &points[i + 1..] {
            if a.len() == b.len() {
                d.push(sq_dist(a, b).sqrt());
            }
        }
    }
    if d.is_empty() {
        return 0.0;
    }
    d.sort_by(f64::total_cmp);
    let m = d.len() / 2;
    if d.len() % 2 == 1 {
        d[m]
    } else {
        0.5 * (d[m - 1] + d[m])
    }
}

/// What the appearance kernel sees: the horizontal and vertical forward differences of the neutral
/// luminance on the template (for each masked pixel whose right/lower neighbour is masked too),
/// divided by their RMS. A global change a·I + b (a > 0) leaves it unchanged; a flat face gives
/// zeros. `neutral` has one value per entry of `template_pixels` (row-major indices y·width + x); a
/// multi-channel neutral (a multiple of that length) or other layouts fall back to the values with
/// mean and contrast removed, which has the same invariance.
pub fn appearance_feature(
    neutral: &[f32],
    template_width: usize,
    template_pixels: &[u32],
) -> Vec<f64> {
    if template_width == 0 || neutral.len() != template_pixels.len() {
        return standardized(neutral);
    }
    let index: std::collections::HashMap<u32, usize> = template_pixels
        .iter()
        .enumerate()
        .map(|(i, &p)| (p, i))
        .collect();
    let w = template_width as u32;
    let mut f = Vec::with_capacity(2 * neutral.len());
    for (i, &p) in template_pixels.iter().enumerate() {
        let here = neutral[i] as f64;
        // The right neighbour only if it is on the same row.
        if (p % w) + 1 < w {
            if let Some(&j) = index.get(&(p + 1)) {
                f.push(neutral[j] as f64 - here);
            }
        }
        if let Some(&j) = index.get(&(p + w)) {
            f.push(neutral[j] as f64 - here);
        }
    }
    let rms = (f.iter().map(|x| x * x).sum::<f64>() / f.len().max(1) as f64).sqrt();
    if rms > 0.0 {
        f.iter_mut().for_each(|x| *x /= rms);
    }
    f
}

fn standardized(values: &[f32]) -> Vec<f64> {
    let n = values.len().max(1) as f64;
    let mean = values.iter().map(|&x| x as f64).sum::<f64>() / n;
    let sd = (values
        .iter()
        .map(|&x| (x as f64 - mean).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    values
        .iter()
        .map(|&x| {
            if sd > 0.0 {
                (x as f64 - mean) / sd
            } else {
                0.0
            }
        })
        .collect()
}

/// What the shape kernel sees: the neutral shape (already similarity-aligned to the template)
/// centred and scaled to unit RMS radius, so that the kernel measures proportions, not where or
/// how large the face was. Length v (x0, y0, x1, y1, …); a degenerate shape gives zeros.
pub fn shape_feature(neutral_shape: &[f64]) -> Vec<f64> {
    let n = neutral_shape.len() / 2;
    if n == 0 {
        return neutral_shape.iter().map(|_| 0.0).collect();
    }
    let (mut cx, mut cy) = (0.0, 0.0);
    for p in neutral_shape.chunks_exact(2) {
        cx += p[0];
        cy += p[1];
    }
    cx /= n as f64;
    cy /= n as f64;
    let mut f: Vec<f64> = neutral_shape
        .chunks_exact(2)
        .flat_map(|p| [p[0] - cx, p[1] - cy])
        .collect();
    let rms = (f.iter().map(|x| x * x).sum::<f64>() / n as f64).sqrt();
    if rms > 0.0 && rms.is_finite() {
        f.iter_mut().for_each(|x| *x /= rms);
    } else {
        f.iter_mut().for_each(|x| *x = 0.0);
    }
    f
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn kernel_values() {
        let k = GaussianKernel {
            centers: vec![vec![0.0, 0.0], vec![3.0, 4.0]],
            sigma: 5.0,
        };
        let v = k.vector(&[0.0, 0.0]);
        assert_eq!(v[0], 1.0);
        assert!((v[1] - (-25.0f64 / 50.0).exp()).abs() < 1e-15);
        // Not normalized: the sum is not 1.
        assert!((v.iter().sum::<f64>() - 1.0).abs() > 0.1);
        let off = GaussianKernel {
            sigma: f64::INFINITY,
            ..k.clone()
        };
        assert_eq!(off.vector(&[100.0, -7.0]), vec![1.0, 1.0]);
        assert_eq!(k.vector(&[1.0]), vec![0.0, 0.0]);
    }

    #[test]
    fn median_of_pairwise_distances() {
        let pts = vec![vec![0.0], vec![1.0], vec![3.0]];
        // Distances 1, 3, 2.
        assert_eq!(median_distance(&pts), 2.0);
        let pts4 = vec![vec![0.0], vec![1.0], vec![3.0], vec![7.0]];
        // 1, 3, 7, 2, 6, 4 → sorted 1 2 3 4 6 7 → (3 + 4) / 2.
        assert_eq!(median_distance(&pts4), 3.5);
        assert_eq!(median_distance(&pts[..1]), 0.0);
    }

    #[test]
    fn appearance_feature_ignores_global_brightness_and_contrast() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let width = 9;
        // A disc-ish mask on a 9×9 template.
        let pixels: Vec<u32> = (0..81u32)
            .filter(|p| {
                let (x, y) = ((p % 9) as i32 - 4, (p / 9) as i32 - 4);
                x * x + y * y <= 12
            })
            .collect();
        let face: Vec<f32> = pixels.iter().map(|_| rng.gen_range(50.0..200.0)).collect();
        let f = appearance_feature(&face, width, &pixels);
        assert!(!f.is_empty());
        let relit: Vec<f32> = face.iter().map(|&x| 0.6 * x + 37.0).collect();
        let g = appearance_feature(&relit, width, &pixels);
        let diff: f64 = f
            .iter()
            .zip(&g)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(diff < 1e-4, "max difference {diff}");
        // …while a different face is far away.
        let other: Vec<f32> = pixels.iter().map(|_| rng.gen_range(50.0..200.0)).collect();
        let h = appearance_feature(&other, width, &pixels);
        assert!(sq_dist(&f, &h).sqrt() > 1.0);
        // The fallback (layout mismatch) has the same invariance.
        let a = appearance_feature(&face, width, &pixels[1..]);
        let b = appearance_feature(&relit, width, &pixels[1..]);
        assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-4));
        assert!(appearance_feature(&vec![5.0; pixels.len()], width, &pixels)
            .iter()
            .all(|&x| x == 0.0));
    }

    #[test]
    fn shape_feature_removes_position_and_scale() {
        let shape = [0.0, 0.0, 2.0, 0.0, 1.0, 3.0];
        let moved: Vec<f64> = shape
            .chunks(2)
            .flat_map(|p| [2.5 * p[0] + 10.0, 2.5 * p[1] - 4.0])
            .collect();
        let (a, b) = (shape_feature(&shape), shape_feature(&moved));
        assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-12));
        let r2: f64 = a.iter().map(|x| x * x).sum::<f64>() / 3.0;
        assert!((r2 - 1.0).abs() < 1e-12);
        assert!(shape_feature(&[1.0, 1.0, 1.0, 1.0])
            .iter()
            .all(|&x| x == 0.0));
    }
}
