//! Pose: 2-D similarities (rotation, uniform scale, translation), their Procrustes fit, and the
//! estimate of a video's neutral shape from its frames.
//!
//! Facial action is non-rigid; the head's motion is not. Each source frame is brought to the source
//! neutral's frame by a similarity fitted on [`STABLE_POINTS`] before its deformation is transferred,
//! and the similarity is re-applied when compositing (see docs/ARCHITECTURE.md, 'Mesh and pose').

use crate::Point;

/// Stable points of the 66-point scheme used to fit the head pose: eye corners and the nose bridge
/// (not the jaw, the brows or the mouth, which move with expression).
pub const STABLE_POINTS: &[usize] = &[27, 28, 29, 30, 36, 39, 42, 45];

/// `p ↦ [a x − b y + tx, b x + a y + ty]`: a rotation by atan2(b, a), a scale of √(a²+b²), then a
/// translation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Similarity {
    pub a: f64,
    pub b: f64,
    pub tx: f64,
    pub ty: f64,
}

impl Similarity {
    pub const IDENTITY: Similarity = Similarity {
        a: 1.0,
        b: 0.0,
        tx: 0.0,
        ty: 0.0,
    };

    pub fn apply(&self, p: Point) -> Point {
        [
            self.a * p[0] - self.b * p[1] + self.tx,
            self.b * p[0] + self.a * p[1] + self.ty,
        ]
    }

    pub fn apply_all(&self, pts: &[Point]) -> Vec<Point> {
        pts.iter().map(|p| self.apply(*p)).collect()
    }

    pub fn scale(&self) -> f64 {
        self.a.hypot(self.b)
    }

    /// The inverse similarity (the scale must be non-zero; a zero scale gives non-finite values).
    pub fn inverse(&self) -> Similarity {
        // The linear part is the complex number a + ib; its inverse is its conjugate over |·|².
        let s2 = self.a * self.a + self.b * self.b;
        let (a, b) = (self.a / s2, -self.b / s2);
        Similarity {
            a,
            b,
            tx: -(a * self.tx - b * self.ty),
            ty: -(b * self.tx + a * self.ty),
        }
    }

    /// `self ∘ other`: first `other`, then `self`.
    pub fn compose(&self, other: &Similarity) -> Similarity {
        let [tx, ty] = self.apply([other.tx, other.ty]);
        Similarity {
            a: self.a * other.a - self.b * other.b,
            b: self.a * other.b + self.b * other.a,
            tx,
            ty,
        }
    }

    /// The least-squares similarity taking `from[i]` to `to[i]` over `indices` (all points when
    /// `None`): the minimizer of `Σ ‖S(from[i]) − to[i]‖²`, rotation without reflection (Umeyama's
    /// solution, which in 2-D is closed-form). `None` when the points are degenerate (fewer than two,
    /// all coincident, or not finite), when the lengths differ, or an index is out of range.
    pub fn fit(from: &[Point], to: &[Point], indices: Option<&[usize]>) -> Option<Similarity> {
        if from.len() != to.len() {
            return None;
        }
        let all: Vec<usize>;
        let idx = match indices {
            Some(idx) => idx,
            None => {
                all = (0..from.len()).collect();
                &all
            }
        };
        if idx.len() < 2 || idx.iter().any(|&i| i >= from.len()) {
            return None;
        }
        let n = idx.len() as f64;
        let (mut cf, mut ct) = ([0.0; 2], [0.0; 2]);
        for &i in idx {
            for k in 0..2 {
                cf[k] += from[i][k] / n;
                ct[k] += to[i][k] / n;
            }
        }
        let (mut spp, mut dot, mut cross, mut mag) = (0.0, 0.0, 0.0, 0.0);
        for &i in idx {
            let p = [from[i][0] - cf[0], from[i][1] - cf[1]];
            let q = [to[i][0] - ct[0], to[i][1] - ct[1]];
            spp += p[0] * p[0] + p[1] * p[1];
            dot += p[0] * q[0] + p[1] * q[1];
            cross += p[0] * q[1] - p[1] * q[0];
            mag += from[i][0] * from[i][0] + from[i][1] * from[i][1];
        }
        // "All coincide" relative to where the points are: a spread at rounding level is no spread.
        if !(spp.is_finite() && dot.is_finite() && cross.is_finite())
            || spp <= 1e-24 * mag.max(f64::MIN_POSITIVE)
        {
            return None;
        }
        let (a, b) = (dot / spp, cross / spp);
        Some(Similarity {
            a,
            b,
            tx: ct[0] - (a * cf[0] - b * cf[1]),
            ty: ct[1] - (b * cf[0] + a * cf[1]),
        })
    }
}

/// The median of a non-empty column (sorted in place).
pub(crate) fn median(column: &mut [f64]) -> f64 {
    column.sort_by(f64::total_cmp);
    let m = column.len() / 2;
    if column.len() % 2 == 1 {
        column[m]
    } else {
        (column[m - 1] + column[m]) / 2.0
    }
}

/// The neutral shape of a video estimated from its frames, when the user names no neutral frame: each
/// shape is aligned to the first by a similarity on [`STABLE_POINTS`], and the result is the
/// per-coordinate median of the aligned shapes (the mean of the two middle values for an even count),
/// in the first shape's frame. It ignores expressions that a minority of the frames show; a talking
/// face's mouth is open in most of them, which [`super::neutral::estimate_talking_neutral`] handles.
///
/// Shapes that cannot be aligned (another length than the first, non-finite points, degenerate stable
/// points) are skipped. `None` when there are no shapes or the first cannot serve as the frame.
pub fn estimate_neutral(shapes: &[&[Point]]) -> Option<Vec<Point>> {
    let first = *shapes.first()?;
    let needed = STABLE_POINTS.iter().max().map_or(0, |m| m + 1);
    if first.len() < needed || first.iter().any(|p| !p[0].is_finite() || !p[1].is_finite()) {
        return None;
    }
    let aligned: Vec<Vec<Point>> = shapes
        .iter()
        .filter(|s| {
            s.len() == first.len() && s.iter().all(|p| p[0].is_finite() && p[1].is_finite())
        })
        .filter_map(|s| Similarity::fit(s, first, Some(STABLE_POINTS)).map(|sim| sim.apply_all(s)))
        .collect();
    if aligned.is_empty() {
        return None;
    }
    let mut column = vec![0.0; aligned.len()];
    let mut out = Vec::with_capacity(first.len());
    for i in 0..first.len() {
        let mut p = [0.0; 2];
        for (k, pk) in p.iter_mut().enumerate() {
            for (c, s) in column.iter_mut().zip(&aligned) {
                *c = s[i][k];
            }
            *pk = median(&mut column);
        }
        out.push(p);
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{mean_displacement, reference::neutral_66};
    use nalgebra::{DMatrix, DVector};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_similarity(rng: &mut ChaCha8Rng) -> Similarity {
        let (theta, s): (f64, f64) = (rng.gen_range(-0.6..0.6), rng.gen_range(0.5..3.0));
        Similarity {
            a: s * theta.cos(),
            b: s * theta.sin(),
            tx: rng.gen_range(-300.0..300.0),
            ty: rng.gen_range(-300.0..300.0),
        }
    }

    fn close(s: &Similarity, t: &Similarity, tol: f64) -> bool {
        (s.a - t.a).abs() < tol
            && (s.b - t.b).abs() < tol
            && (s.tx - t.tx).abs() < tol
            && (s.ty - t.ty).abs() < tol
    }

    #[test]
    fn fit_recovers_a_known_similarity() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let from: Vec<Point> = neutral_66()
            .iter()
            .map(|p| [p[0] * 200.0 + 320.0, p[1] * 200.0 + 240.0])
            .collect();
        for _ in 0..20 {
            let t = random_similarity(&mut rng);
            let to = t.apply_all(&from);
            let fitted = Similarity::fit(&from, &to, None).unwrap();
            assert!(close(&fitted, &t, 1e-10), "{fitted:?} vs {t:?}");
            let stable = Similarity::fit(&from, &to, Some(STABLE_POINTS)).unwrap();
            assert!(close(&stable, &t, 1e-10), "{stable:?} vs {t:?}");
        }
    }

    /// The fit against an independent dense least-squares solve of the 2n×4 system in (a, b, tx, ty).
    #[test]
    fn fit_matches_dense_least_squares() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for _ in 0..10 {
            let n = rng.gen_range(3..30);
            let from: Vec<Point> = (0..n)
                .map(|_| [rng.gen_range(-100.0..100.0), rng.gen_range(-100.0..100.0)])
                .collect();
            let to: Vec<Point> = (0..n)
                .map(|_| [rng.gen_range(-100.0..100.0), rng.gen_range(-100.0..100.0)])
                .collect();
            let mut a = DMatrix::<f64>::zeros(2 * n, 4);
            let mut rhs = DVector::<f64>::zeros(2 * n);
            for i in 0..n {
                let [x, y] = from[i];
                a.row_mut(2 * i).copy_from_slice(&[x, -y, 1.0, 0.0]);
                a.row_mut(2 * i + 1).copy_from_slice(&[y, x, 0.0, 1.0]);
                rhs[2 * i] = to[i][0];
                rhs[2 * i + 1] = to[i][1];
            }
            let sol = a.svd(true, true).solve(&rhs, 1e-14).unwrap();
            let dense = Similarity {
                a: sol[0],
                b: sol[1],
                tx: sol[2],
                ty: sol[3],
            };
            let fitted = Similarity::fit(&from, &to, None).unwrap();
            assert!(close(&fitted, &dense, 1e-9), "{fitted:?} vs {dense:?}");
        }
    }

    #[test]
    fn inverse_and_compose() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let p = [12.5, -7.25];
        for _ in 0..20 {
            let (s, t) = (random_similarity(&mut rng), random_similarity(&mut rng));
            assert!(close(
                &s.inverse().compose(&s),
                &Similarity::IDENTITY,
                1e-12
            ));
            assert!(close(
                &s.compose(&s.inverse()),
                &Similarity::IDENTITY,
                1e-10
            ));
            let (direct, composed) = (s.apply(t.apply(p)), s.compose(&t).apply(p));
            assert!(
                (direct[0] - composed[0]).abs() < 1e-10 && (direct[1] - composed[1]).abs() < 1e-10
            );
            assert!((s.compose(&t).scale() - s.scale() * t.scale()).abs() < 1e-12);
        }
    }

    #[test]
    fn degenerate_fits_are_none() {
        let same = vec![[3.0, 4.0]; 5];
        let other: Vec<Point> = (0..5).map(|i| [i as f64, 0.0]).collect();
        assert!(Similarity::fit(&same, &other, None).is_none());
        assert!(Similarity::fit(&other, &other[..4], None).is_none());
        assert!(Similarity::fit(&other[..1], &other[..1], None).is_none());
        assert!(Similarity::fit(&other, &other, Some(&[0, 9])).is_none());
        let mut nan = other.clone();
        nan[2][1] = f64::NAN;
        assert!(Similarity::fit(&nan, &other, None).is_none());
        // Degenerate as a whole, but fine on the chosen indices.
        assert!(Similarity::fit(&other, &other, Some(&[1, 3])).is_some());
    }

    #[test]
    fn estimate_neutral_ignores_expressions_and_pose() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let neutral: Vec<Point> = neutral_66()
            .iter()
            .map(|p| [p[0] * 150.0, p[1] * 150.0])
            .collect();
        let noise = 0.2;
        let mut shapes = Vec::new();
        let mut poses = Vec::new();
        for f in 0..41 {
            let mut s = neutral.clone();
            for p in s.iter_mut() {
                p[0] += rng.gen_range(-noise..noise);
                p[1] += rng.gen_range(-noise..noise);
            }
            // Every third frame an expression: open mouth, raised brows.
            if f % 3 == 1 {
                let open = rng.gen_range(5.0..25.0);
                for i in [56, 57, 58, 63, 64, 65] {
                    s[i][1] += open;
                }
                for p in s[5..=11].iter_mut() {
                    p[1] += open * 0.5;
                }
                for p in s[17..=26].iter_mut() {
                    p[1] -= open * 0.3;
                }
            }
            let pose = if f == 0 {
                Similarity::IDENTITY
            } else {
                random_similarity(&mut rng)
            };
            shapes.push(pose.apply_all(&s));
            poses.push(pose);
        }
        let refs: Vec<&[Point]> = shapes.iter().map(|s| s.as_slice()).collect();
        let est = estimate_neutral(&refs).unwrap();
        // The first frame's pose is the identity, so the estimate is in the neutral's own frame; the
        // stable points' noise (±0.2 px) moves the alignment a little, hence the tolerance.
        let err = mean_displacement(&est, &neutral);
        assert!(err < 0.3, "mean error {err} px");
        let worst = est
            .iter()
            .zip(&neutral)
            .map(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1]))
            .fold(0.0, f64::max);
        assert!(worst < 1.0, "worst error {worst} px");
        assert!(estimate_neutral(&[]).is_none());
        assert!(estimate_neutral(&[&neutral[..10]]).is_none());
    }
}
