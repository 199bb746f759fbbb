//! Synthetic faces and a local Delaunay mesh for the tests of `appearance` and `composite`, so that
//! they do not depend on `geometry::Mesh::from_shape`.

use crate::geometry::Mesh;
use crate::Point;
use spade::{DelaunayTriangulation, Point2, Triangulation};

/// Indices of the inner-lip hexagon in [`synthetic_face`].
pub(crate) const LIPS: std::ops::Range<usize> = 24..30;

/// A face-like point set `scale·100` px tall around `center`: a 24-point oval outline (the hull), a
/// 6-point inner-lip hexagon (indices [`LIPS`]), and a few interior points (eyes, nose).
pub(crate) fn synthetic_face(center: Point, scale: f64) -> Vec<Point> {
    let mut pts = Vec::new();
    for i in 0..24 {
        let t = i as f64 / 24.0 * std::f64::consts::TAU + 0.05;
        pts.push([40.0 * t.cos(), 50.0 * t.sin()]);
    }
    for i in 0..6 {
        let t = i as f64 / 6.0 * std::f64::consts::TAU;
        pts.push([12.0 * t.cos(), 25.0 + 5.0 * t.sin()]);
    }
    pts.extend([
        [-15.0, -12.0],
        [15.0, -12.0],
        [0.0, 5.0],
        [-25.0, 10.0],
        [25.0, 10.0],
        [0.0, -30.0],
    ]);
    pts.iter()
        .map(|p| [center[0] + scale * p[0], center[1] + scale * p[1]])
        .collect()
}

/// Delaunay triangulation (spade), with the triangles whose three
/// vertices are lip points flagged as mouth.
pub(crate) fn delaunay(shape: &[Point]) -> Mesh {
    let verts: Vec<Point2<f64>> = shape.iter().map(|p| Point2::new(p[0], p[1])).collect();
    let dt = DelaunayTriangulation::<Point2<f64>>::bulk_load_stable(verts)
        .expect("test shape triangulates");
    let mut triangles = Vec::new();
    let mut mouth = Vec::new();
    for f in dt.inner_faces() {
        let v = f.vertices().map(|h| h.fix().index());
        mouth.push(v.iter().all(|i| LIPS.contains(i)));
        triangles.push(v);
    }
    Mesh { triangles, mouth }
}
