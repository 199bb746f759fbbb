//! Pose: 2-D similarities (rotation, uniform scale, translation) and their Procrustes fit.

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
    pub const IDENTITY: Similarity = Similarity { a: 1.0, b: 0.0, tx: 0.0, ty: 0.0 };

    pub fn apply(&self, p: Point) -> Point {
        [self.a * p[0] - self.b * p[1] + self.tx, self.b * p[0] + self.a * p[1] + self.ty]
    }

    pub fn apply_all(&self, pts: &[Point]) -> Vec<Point> {
        pts.iter().map(|p| self.apply(*p)).collect()
    }

    pub fn scale(&self) -> f64 {
        self.a.hypot(self.b)
    }

    /// The inverse similarity (the scale must be non-zero).
    pub fn inverse(&self) -> Similarity {
        let _ = self;
        unimplemented!("geometry helper")
    }

    /// `self ∘ other`: first `other`, then `self`.
    pub fn compose(&self, other: &Similarity) -> Similarity {
        let _ = other;
        unimplemented!("geometry helper")
    }

    /// The least-squares similarity taking `from[i]` to `to[i]` over `indices` (all points when
    /// `None`). `None` when the points are degenerate (all coincide).
    pub fn fit(from: &[Point], to: &[Point], indices: Option<&[usize]>) -> Option<Similarity> {
        let _ = (from, to, indices);
        unimplemented!("geometry helper")
    }
}

/// Stub until the geometry helper's version lands.
pub fn estimate_neutral(shapes: &[&[Point]]) -> Option<Vec<Point>> {
    shapes.first().map(|s| s.to_vec())
}
