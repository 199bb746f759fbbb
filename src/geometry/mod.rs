//! Geometry (see docs/ARCHITECTURE.md, 'Mesh and pose' and 'Shape transfer'): the triangle mesh,
//! pose normalization, and shape transfer (Eq. 1–2).

use crate::Point;

pub mod affine;
pub mod mesh;
pub mod neutral;
pub mod pose;
pub mod reference;
pub mod transfer;

pub use affine::Affine;
pub use mesh::Mesh;
pub use neutral::estimate_talking_neutral;
pub use pose::{estimate_neutral, Similarity, STABLE_POINTS};
pub use transfer::{PreparedSource, ShapeTransfer};

/// Errors of the geometric computations.
#[derive(Debug, thiserror::Error)]
pub enum GeometryError {
    #[error("geometry: {count} points, expected {expected}")]
    PointCount { count: usize, expected: usize },
    #[error("geometry: degenerate shape ({0})")]
    Degenerate(String),
    #[error("geometry: mesh {0}")]
    Mesh(String),
}

/// An axis-aligned box in pixels, `x0 <= x1`, `y0 <= y1`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BBox {
    pub x0: f64,
    pub y0: f64,
    pub x1: f64,
    pub y1: f64,
}

impl BBox {
    /// The bounding box of a set of points (`None` when empty or not finite).
    pub fn of(points: &[Point]) -> Option<BBox> {
        let mut b = BBox {
            x0: f64::INFINITY,
            y0: f64::INFINITY,
            x1: f64::NEG_INFINITY,
            y1: f64::NEG_INFINITY,
        };
        for p in points {
            if !p[0].is_finite() || !p[1].is_finite() {
                return None;
            }
            b.x0 = b.x0.min(p[0]);
            b.y0 = b.y0.min(p[1]);
            b.x1 = b.x1.max(p[0]);
            b.y1 = b.y1.max(p[1]);
        }
        (b.x0 <= b.x1).then_some(b)
    }

    pub fn width(&self) -> f64 {
        self.x1 - self.x0
    }

    pub fn height(&self) -> f64 {
        self.y1 - self.y0
    }

    pub fn center(&self) -> Point {
        [(self.x0 + self.x1) / 2.0, (self.y0 + self.y1) / 2.0]
    }

    /// The box scaled about its centre by `factor`.
    pub fn grown(&self, factor: f64) -> BBox {
        let [cx, cy] = self.center();
        let (hw, hh) = (self.width() * factor / 2.0, self.height() * factor / 2.0);
        BBox {
            x0: cx - hw,
            y0: cy - hh,
            x1: cx + hw,
            y1: cy + hh,
        }
    }

    /// The box moved by `(dx, dy)`.
    pub fn shifted(&self, dx: f64, dy: f64) -> BBox {
        BBox {
            x0: self.x0 + dx,
            y0: self.y0 + dy,
            x1: self.x1 + dx,
            y1: self.y1 + dy,
        }
    }

    /// The box with `px` pixels more on the left and right, `py` above and below.
    pub fn padded(&self, px: f64, py: f64) -> BBox {
        BBox {
            x0: self.x0 - px,
            y0: self.y0 - py,
            x1: self.x1 + px,
            y1: self.y1 + py,
        }
    }

    /// The union of two boxes.
    pub fn union(&self, o: &BBox) -> BBox {
        BBox {
            x0: self.x0.min(o.x0),
            y0: self.y0.min(o.y0),
            x1: self.x1.max(o.x1),
            y1: self.y1.max(o.y1),
        }
    }

    /// The area of the overlap of two boxes (0 when they do not overlap).
    pub fn intersection_area(&self, o: &BBox) -> f64 {
        let iw = (self.x1.min(o.x1) - self.x0.max(o.x0)).max(0.0);
        let ih = (self.y1.min(o.y1) - self.y0.max(o.y0)).max(0.0);
        iw * ih
    }

    /// Whether all four sides are finite numbers.
    pub fn is_finite(&self) -> bool {
        [self.x0, self.y0, self.x1, self.y1]
            .iter()
            .all(|v| v.is_finite())
    }

    /// The part of the box inside a `width × height` frame (`[0, width] × [0, height]`), `None` when
    /// nothing of it is inside or the box is not finite.
    pub fn clipped(&self, width: usize, height: usize) -> Option<BBox> {
        if !self.is_finite() {
            return None;
        }
        let b = BBox {
            x0: self.x0.max(0.0),
            y0: self.y0.max(0.0),
            x1: self.x1.min(width as f64),
            y1: self.y1.min(height as f64),
        };
        (b.x0 < b.x1 && b.y0 < b.y1).then_some(b)
    }

    /// Whether the box lies inside a `width × height` frame with `margin` pixels to spare on every side.
    pub fn inside(&self, width: usize, height: usize, margin: f64) -> bool {
        self.is_finite()
            && self.x0 >= margin
            && self.y0 >= margin
            && self.x1 <= width as f64 - margin
            && self.y1 <= height as f64 - margin
    }

    /// Whether two boxes of one face from different sources (a landmark box, a detection, a box
    /// grown while followed) agree: each centred in the other grown by 1.3, sizes within 2×.
    pub fn same_face(&self, o: &BBox) -> bool {
        self.grown(1.3).same_place(o) || o.grown(1.3).same_place(self)
    }

    /// Whether `o` is "the same place" as this box: `o`'s centre lies inside this box and their sizes
    /// differ by less than a factor of 2.
    pub fn same_place(&self, o: &BBox) -> bool {
        let [cx, cy] = o.center();
        let (a, b) = (self.width().max(self.height()), o.width().max(o.height()));
        cx >= self.x0
            && cx <= self.x1
            && cy >= self.y0
            && cy <= self.y1
            && a.max(b) < 2.0 * a.min(b).max(1e-9)
    }
}

/// The centroid of a set of points.
pub fn centroid(points: &[Point]) -> Point {
    let n = points.len().max(1) as f64;
    let (sx, sy) = points
        .iter()
        .fold((0.0, 0.0), |(sx, sy), p| (sx + p[0], sy + p[1]));
    [sx / n, sy / n]
}

/// The size of a face: the RMS distance of its points to their centroid (0 for an empty shape).
pub fn face_scale(shape: &[Point]) -> f64 {
    if shape.is_empty() {
        return 0.0;
    }
    let c = centroid(shape);
    let ss: f64 = shape
        .iter()
        .map(|p| (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2))
        .sum();
    (ss / shape.len() as f64).sqrt()
}

/// The mean distance between corresponding points of two shapes (over the shorter one's length; 0
/// when either is empty). Non-finite points give a non-finite result, which callers treat as a jump.
pub fn mean_displacement(a: &[Point], b: &[Point]) -> f64 {
    let n = a.len().min(b.len());
    if n == 0 {
        return 0.0;
    }
    a.iter()
        .zip(b)
        .map(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1]))
        .sum::<f64>()
        / n as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn face_scale_and_displacement() {
        // A square of half-side 1: every corner is √2 from the centre.
        let sq = [[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]];
        assert!((face_scale(&sq) - 2f64.sqrt()).abs() < 1e-15);
        let moved: Vec<Point> = sq.iter().map(|p| [p[0] + 3.0, p[1] + 4.0]).collect();
        assert!((face_scale(&moved) - 2f64.sqrt()).abs() < 1e-14);
        assert!((mean_displacement(&sq, &moved) - 5.0).abs() < 1e-14);
        assert_eq!(face_scale(&[]), 0.0);
        assert_eq!(mean_displacement(&sq, &[]), 0.0);
        assert!(mean_displacement(&[[f64::NAN, 0.0]], &[[0.0, 0.0]]).is_nan());
    }
}
