//! The face mesh: a Delaunay triangulation (spade) of a reference neutral shape, whose topology is
//! shared by every face (triangle j is the same three landmarks everywhere).
//!
//! Orientation convention: every triangle `[i0, i1, i2]` has a positive signed area
//! `(x1−x0)(y2−y0) − (x2−x0)(y1−y0) > 0` on the reference shape. That is counter-clockwise in the usual
//! y-up mathematical frame, and appears clockwise on screen where y points down. The convention only
//! matters for consistency: a face whose triangle flips sign has folded over.
//!
//! The mouth opening is the polygon of the inner lips and the mouth corners ([`MOUTH_OPENING`]; the
//! 66-point scheme has no inner corners, the outer ones stand in). Its edges are constraints of the
//! triangulation, so the triangles inside it are exactly the mouth interior: an opening mouth
//! opens from corner to corner instead of stretching lip triangles across the gap (they would
//! carry lip texture into the opening, and their deformation would hold the transferred lips
//! together).
//!
//! Delaunay triangulations of face landmarks have long, thin triangles along the convex hull where the
//! hull bridges a concave stretch (the dip between the brows, for example). Those slivers carry no
//! face area and make the per-triangle deformation of Eq. 1 ill-conditioned, so they are peeled off.

use std::collections::HashMap;

use spade::{ConstrainedDelaunayTriangulation, HasPosition, Point2, Triangulation};

use crate::{Point, N_POINTS};

use super::GeometryError;

/// Triangles over the 66 landmarks, and which of them are inside the inner-lip polygon.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Mesh {
    /// Landmark indices of each triangle, with positive signed area on the reference shape (see the
    /// module's orientation convention).
    pub triangles: Vec<[usize; 3]>,
    /// `mouth[j]` is true when triangle j lies inside the mouth opening ([`MOUTH_OPENING`]).
    pub mouth: Vec<bool>,
}

/// The inner-lip polygon of the 66-point scheme, in order around the mouth.
pub const INNER_LIPS: [usize; 6] = [60, 61, 62, 63, 64, 65];

/// The mouth opening: the inner lips with the mouth corners (48, 54), in order around the mouth.
pub const MOUTH_OPENING: [usize; 8] = [48, 60, 61, 62, 54, 63, 64, 65];

/// A hull triangle whose smallest angle is below this (degrees) is a sliver and is dropped.
const SLIVER_MIN_ANGLE_DEG: f64 = 3.0;

/// Points closer than this fraction of the shape's bounding-box diagonal count as duplicates.
const DUPLICATE_TOLERANCE: f64 = 1e-9;

type Triangles = Vec<[usize; 3]>;

struct Vertex {
    position: Point2<f64>,
    index: usize,
}

impl HasPosition for Vertex {
    type Scalar = f64;
    fn position(&self) -> Point2<f64> {
        self.position
    }
}

impl Mesh {
    /// Triangulates a reference (neutral) 66-point shape.
    pub fn from_shape(shape: &[Point]) -> Result<Mesh, GeometryError> {
        let (triangles, _) = triangulate(shape)?;
        let mouth = triangles.iter().map(|t| is_mouth(shape, t)).collect();
        Ok(Mesh { triangles, mouth })
    }

    /// The mesh of a neutral shape whose mouth may be closed: closed inner lips (nearly) coincide
    /// and cannot be triangulated, so the topology is taken from a copy whose inner lips are held
    /// apart by 1.5% of the face height (the shape itself is not changed).
    pub fn of_neutral(shape: &[Point]) -> Result<Mesh, GeometryError> {
        let mut opened = shape.to_vec();
        let height = super::BBox::of(shape).map_or(0.0, |b| b.height());
        let gap = 0.015 * height;
        for (up, low) in [(60, 65), (61, 64), (62, 63)] {
            if low < opened.len() && opened[low][1] - opened[up][1] < gap {
                let mid = 0.5 * (opened[up][1] + opened[low][1]);
                opened[up][1] = mid - 0.5 * gap;
                opened[low][1] = mid + 0.5 * gap;
            }
        }
        Mesh::from_shape(&opened)
    }

    /// Whether the mouth interior reaches both mouth corners (meshes of fat before 0.2 stop at the
    /// inner lips; see the module docs).
    pub fn opens_at_corners(&self) -> bool {
        let reaches = |corner: usize| {
            self.triangles
                .iter()
                .zip(&self.mouth)
                .any(|(t, &m)| m && t.contains(&corner))
        };
        reaches(48) && reaches(54)
    }

    /// This mesh, or when it is of an older version (see [`Mesh::opens_at_corners`]) the mesh of
    /// `neutral` triangulated anew. The new topology covers the same area, so a template built on
    /// it has the same pixels.
    pub fn upgraded(self, neutral: &[Point]) -> Mesh {
        if self.opens_at_corners() {
            return self;
        }
        match Mesh::of_neutral(neutral) {
            Ok(m) if m.opens_at_corners() => {
                tracing::debug!(
                    "mesh of an older version: triangulated again with the mouth corners"
                );
                m
            }
            _ => self,
        }
    }

    pub fn len(&self) -> usize {
        self.triangles.len()
    }

    pub fn is_empty(&self) -> bool {
        self.triangles.is_empty()
    }

    /// Checks a mesh read from a file against the `points` landmarks it triangulates: at least one
    /// triangle, one mouth flag per triangle, three distinct indices below `points` in each.
    pub fn check(&self, points: usize) -> Result<(), GeometryError> {
        let bad = |m: String| Err(GeometryError::Mesh(m));
        if self.triangles.is_empty() {
            return bad("has no triangles".into());
        }
        if self.mouth.len() != self.triangles.len() {
            return bad(format!(
                "has {} triangles but {} mouth flags",
                self.triangles.len(),
                self.mouth.len()
            ));
        }
        for (j, t) in self.triangles.iter().enumerate() {
            if let Some(&i) = t.iter().find(|&&i| i >= points) {
                return bad(format!(
                    "triangle {j} {t:?} refers to point {i}, but there are {points}"
                ));
            }
            if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
                return bad(format!("triangle {j} {t:?} repeats a point"));
            }
        }
        Ok(())
    }
}

/// Twice the signed area of a triangle (positive under the module's convention).
pub fn signed_area2(p0: Point, p1: Point, p2: Point) -> f64 {
    (p1[0] - p0[0]) * (p2[1] - p0[1]) - (p2[0] - p0[0]) * (p1[1] - p0[1])
}

/// The smallest interior angle of a triangle, in degrees (0 for a degenerate one).
fn min_angle_deg(p: [Point; 3]) -> f64 {
    let mut smallest = f64::INFINITY;
    for k in 0..3 {
        let (a, b, c) = (p[k], p[(k + 1) % 3], p[(k + 2) % 3]);
        let (u, v) = ([b[0] - a[0], b[1] - a[1]], [c[0] - a[0], c[1] - a[1]]);
        let angle = (u[0] * v[1] - u[1] * v[0])
            .abs()
            .atan2(u[0] * v[0] + u[1] * v[1]);
        smallest = smallest.min(angle.to_degrees());
    }
    if smallest.is_finite() {
        smallest
    } else {
        0.0
    }
}

/// The Delaunay triangles of `shape` after peeling hull slivers: `(kept, dropped)`, both oriented and
/// in a canonical order (each triangle rotated to start at its smallest index, then sorted), so the
/// topology does not depend on spade's internal order.
pub(crate) fn triangulate(shape: &[Point]) -> Result<(Triangles, Triangles), GeometryError> {
    if shape.len() != N_POINTS {
        return Err(GeometryError::PointCount {
            count: shape.len(),
            expected: N_POINTS,
        });
    }
    if let Some(i) = shape
        .iter()
        .position(|p| !p[0].is_finite() || !p[1].is_finite())
    {
        return Err(GeometryError::Degenerate(format!(
            "point {i} is not finite ({:?})",
            shape[i]
        )));
    }
    let bbox =
        super::BBox::of(shape).ok_or_else(|| GeometryError::Degenerate("empty shape".into()))?;
    let tolerance = DUPLICATE_TOLERANCE * bbox.width().hypot(bbox.height());
    for i in 0..shape.len() {
        for j in i + 1..shape.len() {
            if (shape[i][0] - shape[j][0]).hypot(shape[i][1] - shape[j][1]) <= tolerance {
                return Err(GeometryError::Degenerate(format!(
                    "points {i} and {j} coincide at {:?}",
                    shape[i]
                )));
            }
        }
    }

    let mut dt: ConstrainedDelaunayTriangulation<Vertex> = ConstrainedDelaunayTriangulation::new();
    let mut handles = Vec::with_capacity(shape.len());
    for (index, p) in shape.iter().enumerate() {
        handles.push(
            dt.insert(Vertex {
                position: Point2::new(p[0], p[1]),
                index,
            })
            .map_err(|e| GeometryError::Degenerate(format!("point {index} {p:?}: {e:?}")))?,
        );
    }
    // The mouth opening's outline (module docs); an edge that would cross one already added (a
    // twisted mouth) is left to the Delaunay rule.
    for k in 0..MOUTH_OPENING.len() {
        let (a, b) = (
            handles[MOUTH_OPENING[k]],
            handles[MOUTH_OPENING[(k + 1) % MOUTH_OPENING.len()]],
        );
        if dt.can_add_constraint(a, b) {
            dt.add_constraint(a, b);
        }
    }
    let mut all: Vec<[usize; 3]> = dt
        .inner_faces()
        .map(|f| {
            let [a, b, c] = f.vertices().map(|v| v.data().index);
            let t = if signed_area2(shape[a], shape[b], shape[c]) > 0.0 {
                [a, b, c]
            } else {
                [a, c, b]
            };
            canonical(t)
        })
        .collect();
    if all.is_empty() {
        return Err(GeometryError::Degenerate("all points are collinear".into()));
    }
    all.sort_unstable();

    // Peel slivers from the outside in: removing one exposes the triangle behind it, which may be a
    // sliver too. A triangle is kept if dropping it would leave one of its landmarks in no triangle.
    let mut edge_count: HashMap<(usize, usize), usize> = HashMap::new();
    let mut use_count = vec![0usize; shape.len()];
    for t in &all {
        for k in 0..3 {
            *edge_count
                .entry(undirected(t[k], t[(k + 1) % 3]))
                .or_default() += 1;
            use_count[t[k]] += 1;
        }
    }
    let mut kept = vec![true; all.len()];
    loop {
        let candidate = (0..all.len()).find(|&j| {
            let t = all[j];
            kept[j]
                && (0..3).any(|k| edge_count[&undirected(t[k], t[(k + 1) % 3])] == 1)
                && t.iter().all(|&i| use_count[i] > 1)
                && min_angle_deg(t.map(|i| shape[i])) < SLIVER_MIN_ANGLE_DEG
        });
        let Some(j) = candidate else { break };
        kept[j] = false;
        let t = all[j];
        for k in 0..3 {
            *edge_count
                .get_mut(&undirected(t[k], t[(k + 1) % 3]))
                .expect("edge of a mesh triangle") -= 1;
            use_count[t[k]] -= 1;
        }
    }
    let (mut keep, mut drop) = (Vec::new(), Vec::new());
    for (t, k) in all.into_iter().zip(kept) {
        if k {
            keep.push(t);
        } else {
            drop.push(t);
        }
    }
    Ok((keep, drop))
}

fn undirected(a: usize, b: usize) -> (usize, usize) {
    (a.min(b), a.max(b))
}

/// The rotation of `t` (same orientation) that starts at its smallest index.
fn canonical(t: [usize; 3]) -> [usize; 3] {
    let k = (0..3).min_by_key(|&k| t[k]).unwrap_or(0);
    [t[k], t[(k + 1) % 3], t[(k + 2) % 3]]
}

/// Whether triangle `t` is mouth interior: all three corners on the mouth opening and its centroid
/// inside it.
fn is_mouth(shape: &[Point], t: &[usize; 3]) -> bool {
    if !t.iter().all(|i| MOUTH_OPENING.contains(i)) {
        return false;
    }
    let c = [
        (shape[t[0]][0] + shape[t[1]][0] + shape[t[2]][0]) / 3.0,
        (shape[t[0]][1] + shape[t[1]][1] + shape[t[2]][1]) / 3.0,
    ];
    let polygon: Vec<Point> = MOUTH_OPENING.iter().map(|&i| shape[i]).collect();
    point_in_polygon(c, &polygon)
}

/// Even–odd rule: a horizontal ray from `p` crosses the polygon's edges an odd number of times.
pub(crate) fn point_in_polygon(p: Point, polygon: &[Point]) -> bool {
    let mut inside = false;
    for k in 0..polygon.len() {
        let (a, b) = (polygon[k], polygon[(k + 1) % polygon.len()]);
        if (a[1] > p[1]) != (b[1] > p[1]) {
            let x = a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
            if p[0] < x {
                inside = !inside;
            }
        }
    }
    inside
}

/// The unconstrained Delaunay mesh of older versions (no mouth corners in the mouth), for the tests
/// that compare with it (also `appearance::template`'s).
#[cfg(test)]
pub(crate) fn old_delaunay(shape: &[Point]) -> Mesh {
    let mut dt: spade::DelaunayTriangulation<Vertex> = spade::DelaunayTriangulation::new();
    for (index, p) in shape.iter().enumerate() {
        dt.insert(Vertex {
            position: Point2::new(p[0], p[1]),
            index,
        })
        .unwrap();
    }
    let triangles: Vec<[usize; 3]> = dt
        .inner_faces()
        .map(|f| {
            let [a, b, c] = f.vertices().map(|v| v.data().index);
            if signed_area2(shape[a], shape[b], shape[c]) > 0.0 {
                [a, b, c]
            } else {
                [a, c, b]
            }
        })
        .filter(|t| min_angle_deg(t.map(|i| shape[i])) >= SLIVER_MIN_ANGLE_DEG)
        .collect();
    let mouth = triangles
        .iter()
        .map(|t| t.iter().all(|i| INNER_LIPS.contains(i)))
        .collect();
    Mesh { triangles, mouth }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::reference::neutral_66;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Andrew's monotone chain: the convex hull, counter-clockwise in the y-up sense (positive area).
    fn convex_hull(points: &[Point]) -> Vec<Point> {
        let mut p = points.to_vec();
        p.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
        let mut hull: Vec<Point> = Vec::new();
        for pass in 0..2 {
            let start = hull.len();
            for &q in &p {
                while hull.len() >= start + 2
                    && signed_area2(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0.0
                {
                    hull.pop();
                }
                hull.push(q);
            }
            hull.pop();
            if pass == 0 {
                p.reverse();
            }
        }
        hull
    }

    fn polygon_area(poly: &[Point]) -> f64 {
        (0..poly.len())
            .map(|k| signed_area2([0.0, 0.0], poly[k], poly[(k + 1) % poly.len()]))
            .sum::<f64>()
            / 2.0
    }

    fn contains_strictly(p: Point, t: [Point; 3]) -> bool {
        (0..3).all(|k| signed_area2(t[k], t[(k + 1) % 3], p) > 1e-12)
    }

    fn face(scale: f64, dx: f64, dy: f64) -> Vec<Point> {
        neutral_66()
            .iter()
            .map(|p| [p[0] * scale + dx, p[1] * scale + dy])
            .collect()
    }

    #[test]
    fn reference_mesh_is_a_triangulation_of_the_hull() {
        let shape = face(300.0, 400.0, 300.0);
        let (kept, dropped) = triangulate(&shape).unwrap();
        let mesh = Mesh::from_shape(&shape).unwrap();
        assert_eq!(mesh.triangles, kept);
        eprintln!(
            "{} triangles, {} hull slivers dropped",
            kept.len(),
            dropped.len()
        );
        assert!(
            (100..=110).contains(&kept.len()),
            "{} triangles",
            kept.len()
        );

        // Euler: a triangulation of n points with h on the hull has 2n − 2 − h triangles.
        let hull = convex_hull(&shape);
        assert_eq!(kept.len() + dropped.len(), 2 * shape.len() - 2 - hull.len());

        // Every landmark is used; every triangle is positively oriented; every directed edge appears at
        // most once (a consistently oriented manifold).
        let mut used = [false; N_POINTS];
        let mut directed = std::collections::HashSet::new();
        for t in &kept {
            assert!(
                signed_area2(shape[t[0]], shape[t[1]], shape[t[2]]) > 0.0,
                "{t:?}"
            );
            assert!(min_angle_deg(t.map(|i| shape[i])) > 0.5, "{t:?}");
            for k in 0..3 {
                used[t[k]] = true;
                assert!(
                    directed.insert((t[k], t[(k + 1) % 3])),
                    "edge {}-{} twice",
                    t[k],
                    t[(k + 1) % 3]
                );
            }
        }
        assert!(used.iter().all(|&u| u));

        // No gaps and no overlaps: kept plus dropped triangles cover the convex hull's area exactly...
        let tri_area: f64 = kept
            .iter()
            .chain(&dropped)
            .map(|t| signed_area2(shape[t[0]], shape[t[1]], shape[t[2]]) / 2.0)
            .sum();
        let hull_area = polygon_area(&hull);
        assert!(
            (tri_area - hull_area).abs() <= 1e-9 * hull_area,
            "{tri_area} vs {hull_area}"
        );
        // ...and random points inside the hull fall in exactly one of them (points within 1e-6 of an
        // edge are skipped).
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let b = crate::geometry::BBox::of(&shape).unwrap();
        for _ in 0..2000 {
            let p = [rng.gen_range(b.x0..b.x1), rng.gen_range(b.y0..b.y1)];
            if !point_in_polygon(p, &hull) {
                continue;
            }
            let near_edge = kept.iter().chain(&dropped).any(|t| {
                (0..3).any(|k| {
                    let (a, c) = (shape[t[k]], shape[t[(k + 1) % 3]]);
                    signed_area2(a, c, p).abs() / (c[0] - a[0]).hypot(c[1] - a[1]) < 1e-6
                })
            });
            if near_edge {
                continue;
            }
            let hits = kept
                .iter()
                .chain(&dropped)
                .filter(|t| contains_strictly(p, t.map(|i| shape[i])))
                .count();
            assert_eq!(hits, 1, "point {p:?}");
        }
    }

    #[test]
    fn mouth_triangles_fill_the_inner_lips() {
        let shape = face(300.0, 0.0, 0.0);
        let mesh = Mesh::from_shape(&shape).unwrap();
        assert_eq!(mesh.mouth.len(), mesh.len());
        let mouth: Vec<&[usize; 3]> = mesh
            .triangles
            .iter()
            .zip(&mesh.mouth)
            .filter(|(_, &m)| m)
            .map(|(t, _)| t)
            .collect();
        // An octagon (the inner lips and the corners) triangulated by its own corners: 6 triangles,
        // covering its area, reaching both corners.
        assert_eq!(mouth.len(), 6, "{mouth:?}");
        assert!(mesh.opens_at_corners());
        let lips: Vec<Point> = MOUTH_OPENING.iter().map(|&i| shape[i]).collect();
        let mouth_area: f64 = mouth
            .iter()
            .map(|t| signed_area2(shape[t[0]], shape[t[1]], shape[t[2]]) / 2.0)
            .sum();
        let lip_area = polygon_area(&lips).abs();
        assert!(
            (mouth_area - lip_area).abs() <= 1e-9 * lip_area,
            "{mouth_area} vs {lip_area}"
        );
        for t in &mouth {
            assert!(t.iter().all(|i| MOUTH_OPENING.contains(i)));
        }
    }

    #[test]
    fn a_mesh_that_stops_at_the_inner_lips_is_triangulated_again() {
        let shape = face(300.0, 0.0, 0.0);
        let new = Mesh::from_shape(&shape).unwrap();
        // The mesh of older versions: the mouth flags on the inner lips only.
        let mut old = new.clone();
        for (t, m) in old.triangles.iter().zip(old.mouth.iter_mut()) {
            *m = *m && t.iter().all(|i| INNER_LIPS.contains(i));
        }
        assert!(!old.opens_at_corners());
        assert_eq!(old.clone().upgraded(&shape), new);
        assert_eq!(new.clone().upgraded(&shape), new);
        // That the template's pixels are the same on both: `appearance::template`'s tests.
    }

    #[test]
    fn topology_is_invariant_to_similarity() {
        let a = Mesh::from_shape(&face(1.0, 0.0, 0.0)).unwrap();
        let b = Mesh::from_shape(&face(523.0, 640.0, 360.0)).unwrap();
        assert_eq!(a, b);
    }

    #[test]
    fn bad_shapes_are_errors() {
        let mut shape = face(100.0, 0.0, 0.0);
        assert!(matches!(
            Mesh::from_shape(&shape[..65]),
            Err(GeometryError::PointCount {
                count: 65,
                expected: 66
            })
        ));
        shape[10] = shape[20];
        assert!(matches!(
            Mesh::from_shape(&shape),
            Err(GeometryError::Degenerate(_))
        ));
        shape[10] = [f64::NAN, 1.0];
        assert!(matches!(
            Mesh::from_shape(&shape),
            Err(GeometryError::Degenerate(_))
        ));
        let line: Vec<Point> = (0..66).map(|i| [i as f64, 2.0 * i as f64]).collect();
        assert!(Mesh::from_shape(&line).is_err());
    }
}
