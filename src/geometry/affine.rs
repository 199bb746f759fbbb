//! The affine map of one triangle onto another: the piecewise-affine warps' building block (the
//! compositor's warp into the frame, the face averages of the built-in targets).

use crate::Point;

/// (x, y) ↦ (a x + b y + c, d x + e y + f).
#[derive(Debug, Clone, Copy)]
pub struct Affine(pub [f64; 6]);

impl Affine {
    /// The affine map taking triangle `from` onto triangle `to` (None when `from` is degenerate).
    pub fn between(from: [Point; 3], to: [Point; 3]) -> Option<Affine> {
        let (a1, a2) = (
            [from[1][0] - from[0][0], from[1][1] - from[0][1]],
            [from[2][0] - from[0][0], from[2][1] - from[0][1]],
        );
        let det = a1[0] * a2[1] - a2[0] * a1[1];
        if det.is_nan() || det.abs() <= 1e-9 {
            return None;
        }
        // Inverse of [a1 a2] (columns).
        let inv = [a2[1] / det, -a2[0] / det, -a1[1] / det, a1[0] / det];
        let (b1, b2) = (
            [to[1][0] - to[0][0], to[1][1] - to[0][1]],
            [to[2][0] - to[0][0], to[2][1] - to[0][1]],
        );
        let m = [
            b1[0] * inv[0] + b2[0] * inv[2],
            b1[0] * inv[1] + b2[0] * inv[3],
            b1[1] * inv[0] + b2[1] * inv[2],
            b1[1] * inv[1] + b2[1] * inv[3],
        ];
        let c = to[0][0] - m[0] * from[0][0] - m[1] * from[0][1];
        let f = to[0][1] - m[2] * from[0][0] - m[3] * from[0][1];
        let out = Affine([m[0], m[1], c, m[2], m[3], f]);
        out.0.iter().all(|v| v.is_finite()).then_some(out)
    }

    #[inline]
    pub fn apply(&self, x: f64, y: f64) -> [f64; 2] {
        let m = &self.0;
        [m[0] * x + m[1] * y + m[2], m[3] * x + m[4] * y + m[5]]
    }
}
