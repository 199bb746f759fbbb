//! Where the face rectangle lies given a face's landmarks, and how face-like a set of landmarks is:
//! both measured against the shape predictor's own mean shape.
//!
//! dlib's predictor starts from its training mean placed in the face rectangle (the unit square mapped
//! onto the rectangle) and was trained on rectangles from dlib's face detector. So the rectangle that
//! a set of landmarks implies is the one onto which the mean shape fits them best: a similarity fitted
//! from the mean shape to the landmarks, applied to the unit square. Tracking feeds each frame's
//! predictor that rectangle, computed from the previous frame's landmarks.

use crate::geometry::{BBox, Similarity};
use crate::Point;

/// The 68-point indices that place the rectangle: brows, nose and eyes (17..=47). The jaw and the
/// mouth move with speech and would drag the rectangle down when the mouth opens.
pub const RECT_POINTS_68: [usize; 31] = {
    let mut idx = [0usize; 31];
    let mut i = 0;
    while i < 31 {
        idx[i] = 17 + i;
        i += 1;
    }
    idx
};

/// Faces smaller than this many pixels are points, not faces.
const MIN_SIDE: f64 = 1e-3;

/// The rectangle (dlib's convention: `x1 - x0` is the side) that `points` (68) imply, with the
/// similarity from the unit-square mean shape to them. `None` for degenerate points.
pub fn implied_rect(mean_unit: &[Point], points: &[Point]) -> Option<(BBox, Similarity)> {
    let s = Similarity::fit(mean_unit, points, Some(&RECT_POINTS_68))?;
    let side = s.scale();
    if !(side.is_finite() && side > MIN_SIDE) {
        return None;
    }
    let [cx, cy] = s.apply([0.5, 0.5]);
    let h = side / 2.0;
    Some((
        BBox {
            x0: cx - h,
            y0: cy - h,
            x1: cx + h,
            y1: cy + h,
        },
        s,
    ))
}

/// How far `points` (68) are from a face shape: the RMS distance between them and the mean shape
/// fitted onto them by a similarity (all points), in units of the implied rectangle's side. Faces that
/// the predictor placed well measure about 0.02–0.05; `INFINITY` for degenerate points.
pub fn shape_residual(mean_unit: &[Point], points: &[Point]) -> f64 {
    let Some(s) = Similarity::fit(mean_unit, points, None) else {
        return f64::INFINITY;
    };
    let side = s.scale();
    if !(side.is_finite() && side > MIN_SIDE) {
        return f64::INFINITY;
    }
    let ss: f64 = mean_unit
        .iter()
        .zip(points)
        .map(|(m, p)| {
            let q = s.apply(*m);
            (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2)
        })
        .sum();
    (ss / points.len().max(1) as f64).sqrt() / side
}

#[cfg(test)]
mod tests {
    use super::*;

    fn toy_mean() -> Vec<Point> {
        // Any non-degenerate 68-point layout serves to check the algebra.
        (0..68)
            .map(|i| {
                let a = i as f64 * 0.37;
                [
                    0.5 + 0.3 * a.cos() * (1.0 + 0.01 * i as f64),
                    0.5 + 0.35 * a.sin(),
                ]
            })
            .collect()
    }

    #[test]
    fn the_mean_shape_placed_in_a_rect_implies_that_rect_and_fits_exactly() {
        let mean = toy_mean();
        let rect = BBox {
            x0: 100.0,
            y0: 50.0,
            x1: 300.0,
            y1: 250.0,
        };
        let placed: Vec<Point> = mean
            .iter()
            .map(|p| [rect.x0 + p[0] * 200.0, rect.y0 + p[1] * 200.0])
            .collect();
        let (r, _) = implied_rect(&mean, &placed).unwrap();
        for (a, b) in [
            (r.x0, rect.x0),
            (r.y0, rect.y0),
            (r.x1, rect.x1),
            (r.y1, rect.y1),
        ] {
            assert!((a - b).abs() < 1e-9, "{r:?}");
        }
        assert!(shape_residual(&mean, &placed) < 1e-12);
        let mut bent = placed.clone();
        bent[8][1] += 40.0;
        let r = shape_residual(&mean, &bent);
        assert!(r > 0.01 && r < 0.05, "{r}");
        assert_eq!(shape_residual(&mean, &vec![[3.0, 3.0]; 68]), f64::INFINITY);
    }
}
