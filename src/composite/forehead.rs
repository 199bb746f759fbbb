//! The forehead (docs/ARCHITECTURE.md, 'Compositing', The forehead): the 66 landmarks stop at the
//! brows, so a face drawn only over their hull leaves the source's forehead, temples and hairline in
//! the frame, and the recognizer `fat audit` uses finds the person by them (measured on the Obama
//! clips: a face drawn to the brows is 0.59–0.61 from the person at its nearest frame, one drawn a
//! forehead higher 0.64). So the face is drawn over a strip above the brows as well.
//!
//! The strip hangs from the top of the mesh's outer boundary (the path from jaw point 0 over the
//! brows to jaw point 16, found from the mesh's topology, so the same for every shape): above each
//! of its points a virtual point, `height` inter-ocular distances up (perpendicular to the line
//! through the eyes' centres), the most at the middle of the face and a fifth of that at the jaw
//! ends (an elliptic profile, as a hairline runs). The strip's quads, split in two, are the extra
//! triangles. On the photo the same points are placed lower ([`PHOTO_HEIGHT`] of the height): the
//! skin just above the brows is skin in every photo, where higher up a photo may hold a fringe, a
//! hairline or the ghosted hair of an average; stretched upwards it is a plain forehead. The strip
//! is drawn from a copy of the photo blurred along its rows ([`strip_photo`]), so that strands of
//! a fringe that reach down to the brows are not stretched into streaks.
//!
//! The template has no forehead: the predicted luminance change ΔY ends at the brows, and the
//! strip gets none. Cut off there, ΔY would leave a straight seam along the brows wherever it is
//! not zero (the shipped model's is several levels there), so when the strip is drawn ΔY is
//! tapered to zero towards the top of the face's outline ([`Forehead::taper`]). Sampling ΔY for
//! the strip from the template's edge instead smears each column of it up the forehead in streaks.

use crate::frame::Yuv420;
use crate::geometry::{centroid, Mesh};
use crate::Point;

/// The photo's strip is this fraction of the output's height (see the module docs).
pub(super) const PHOTO_HEIGHT: f64 = 0.45;

/// How far below the top of the face's outline ΔY is tapered, in inter-ocular distances.
pub(super) const TAPER: f64 = 0.2;

/// The height at the ends of the strip as a fraction of the height at its middle.
const END_HEIGHT: f64 = 0.2;

/// The strip above a mesh's top boundary.
#[derive(Debug, Clone)]
pub(super) struct Forehead {
    /// The boundary path from jaw point 0 over the brows to jaw point 16.
    chain: Vec<usize>,
    /// The number of points of a shape before the strip's (its points are `base..base + chain.len()`).
    base: usize,
}

impl Forehead {
    /// The strip of `mesh`, whose shapes have `base` points (at least 48, for the eyes); None when
    /// the mesh has no boundary path from point 0 over the brows to point 16.
    pub(super) fn of(mesh: &Mesh, base: usize) -> Option<Forehead> {
        if base < 48 {
            return None;
        }
        let chain = top_boundary(mesh)?;
        (chain.len() <= MAX_CHAIN).then_some(Forehead { chain, base })
    }

    /// The number of points of an extended shape.
    #[cfg(test)]
    pub(super) fn points(&self) -> usize {
        self.base + self.chain.len()
    }

    /// Writes `shape`'s first `base` points and the strip's points `height` inter-ocular distances
    /// up into `out`, and, when asked, the strip's triangles on them into `triangles`. False (and
    /// `out` holds only the base points) when the shape is too short or its eyes coincide.
    ///
    /// A turned head can bring a jaw end inside the brow above it (seen across the eye line), and
    /// a quad hung from such a step would fold over its neighbour: drawn twice, its edges show
    /// through the feathered blend. So the triangles hang only from the longest run of boundary
    /// points that goes steadily across the face, and the strip's other points are left on their
    /// boundary points (no height), where they do not widen the mask's hull.
    pub(super) fn extend(
        &self,
        shape: &[Point],
        height: f64,
        out: &mut Vec<Point>,
        triangles: Option<&mut Vec<[usize; 3]>>,
    ) -> bool {
        out.clear();
        if shape.len() < self.base {
            return false;
        }
        out.extend_from_slice(&shape[..self.base]);
        let (l, r) = (centroid(&shape[36..42]), centroid(&shape[42..48]));
        let (ex, ey) = (r[0] - l[0], r[1] - l[1]);
        let iod = eye_distance(shape);
        if !(iod.is_finite() && iod > 1e-6 && height.is_finite() && height > 0.0) {
            return false;
        }
        let e = [ex / iod, ey / iod];
        // Up in image coordinates (y down): the eye line turned a quarter to the left.
        let up = [e[1], -e[0]];
        let (p0, p1) = (shape[self.chain[0]], shape[*self.chain.last().unwrap()]);
        let mid = [(p0[0] + p1[0]) / 2.0, (p0[1] + p1[1]) / 2.0];
        let half = (((p1[0] - p0[0]) * e[0] + (p1[1] - p0[1]) * e[1]) / 2.0)
            .abs()
            .max(1e-6);
        // Each boundary point's place across the face, in inter-ocular distances.
        let n = self.chain.len();
        let mut across = [0.0f64; MAX_CHAIN];
        for (k, &i) in self.chain.iter().enumerate() {
            let p = shape[i];
            across[k] = ((p[0] - mid[0]) * e[0] + (p[1] - mid[1]) * e[1]) / iod;
        }
        let kept = steady_run(&across[..n]);
        for (k, &i) in self.chain.iter().enumerate() {
            let p = shape[i];
            let t = (across[k] * iod / half).clamp(-1.0, 1.0);
            let h = if kept[k] || triangles.is_none() {
                height * iod * (END_HEIGHT + (1.0 - END_HEIGHT) * (1.0 - t * t).sqrt())
            } else {
                0.0
            };
            out.push([p[0] + h * up[0], p[1] + h * up[1]]);
        }
        if let Some(tris) = triangles {
            tris.clear();
            let mut last: Option<usize> = None;
            for k in (0..n).filter(|&k| kept[k]) {
                if let Some(j) = last {
                    let (a, b) = (self.chain[j], self.chain[k]);
                    let (ua, ub) = (self.base + j, self.base + k);
                    tris.push([a, b, ub]);
                    tris.push([a, ub, ua]);
                }
                last = Some(k);
            }
        }
        out.iter().all(|p| p[0].is_finite() && p[1].is_finite())
    }

    /// The weights of ΔY on a `width` × `height` template whose face is at `shape`: 0 on the top
    /// of the face's outline (the strip's boundary path), rising as a smoothstep to 1 at
    /// [`TAPER`] inter-ocular distances from it. None when the shape's eyes coincide.
    pub(super) fn taper(&self, shape: &[Point], width: usize, height: usize) -> Option<Vec<f32>> {
        let radius = TAPER * eye_distance(shape);
        if !(radius.is_finite() && radius > 0.0) || shape.len() < self.base {
            return None;
        }
        let segments: Vec<(Point, Point)> = self
            .chain
            .windows(2)
            .map(|w| (shape[w[0]], shape[w[1]]))
            .collect();
        let mut out = Vec::with_capacity(width * height);
        for y in 0..height {
            for x in 0..width {
                let p = [x as f64, y as f64];
                let d = segments
                    .iter()
                    .map(|&(a, b)| segment_distance(p, a, b))
                    .fold(f64::INFINITY, f64::min);
                let t = (d / radius).clamp(0.0, 1.0);
                out.push((t * t * (3.0 - 2.0 * t)) as f32);
            }
        }
        Some(out)
    }
}

/// The distance from `p` to the segment `a`–`b`.
fn segment_distance(p: Point, a: Point, b: Point) -> f64 {
    let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
    let len2 = ex * ex + ey * ey;
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * ex + (p[1] - a[1]) * ey) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p[0] - a[0] - t * ex).hypot(p[1] - a[1] - t * ey)
}

/// The photo that the strip is drawn from: the target's photo blurred along its rows (three box
/// blurs of a tenth of its eye distance, half that on chroma), so that a fringe's strands or an
/// average's ghosted hair just above the brows, stretched up the strip, do not become streaks. Only
/// along the rows: a blur upwards would carry the brows' dark into the strip's foot, a line along
/// the brows where the sharp face meets it.
pub(super) fn strip_photo(photo: &Yuv420, neutral: &[Point]) -> Yuv420 {
    let mut out = photo.clone();
    let r = (0.1 * eye_distance(neutral)).round();
    if !(r.is_finite() && r >= 1.0) {
        return out;
    }
    let r = (r as usize).min(64);
    let (w, cw) = (out.width, out.chroma_width());
    for (plane, width, radius) in [
        (&mut out.y, w, r),
        (&mut out.u, cw, (r / 2).max(1)),
        (&mut out.v, cw, (r / 2).max(1)),
    ] {
        if width == 0 {
            continue;
        }
        let mut tmp = vec![0u8; width];
        for row in plane.chunks_exact_mut(width) {
            for _ in 0..3 {
                box_row(row, &mut tmp, radius);
                row.copy_from_slice(&tmp);
            }
        }
    }
    out
}

/// One box blur of radius `r` along `src` into `dst`, the ends clamped.
fn box_row(src: &[u8], dst: &mut [u8], r: usize) {
    let n = src.len();
    let at = |i: isize| src[i.clamp(0, n as isize - 1) as usize] as u32;
    let r = r as isize;
    let mut sum: u32 = (-r..=r).map(at).sum();
    let div = (2 * r + 1) as u32;
    for (i, d) in dst.iter_mut().enumerate() {
        *d = ((sum + div / 2) / div) as u8;
        let i = i as isize;
        sum = sum + at(i + r + 1) - at(i - r);
    }
}

/// The distance between the eyes' centres of a shape (iBUG order, at least 48 points).
pub(super) fn eye_distance(shape: &[Point]) -> f64 {
    if shape.len() < 48 {
        return f64::NAN;
    }
    let (l, r) = (centroid(&shape[36..42]), centroid(&shape[42..48]));
    (r[0] - l[0]).hypot(r[1] - l[1])
}

/// The longest boundary path handled (the 66-point mesh's has about 12 points).
const MAX_CHAIN: usize = 64;

/// The smallest step across the face between two kept boundary points (inter-ocular distances).
const MIN_STEP: f64 = 0.02;

/// Which of the points at `across` form the longest subsequence that increases by at least
/// [`MIN_STEP`] a step (the earliest such when several are as long).
fn steady_run(across: &[f64]) -> [bool; MAX_CHAIN] {
    let n = across.len().min(MAX_CHAIN);
    let (mut len, mut prev) = ([1usize; MAX_CHAIN], [usize::MAX; MAX_CHAIN]);
    for k in 0..n {
        for j in 0..k {
            if across[k] - across[j] >= MIN_STEP && len[j] + 1 > len[k] {
                (len[k], prev[k]) = (len[j] + 1, j);
            }
        }
    }
    let mut kept = [false; MAX_CHAIN];
    let Some(mut k) = (0..n).max_by_key(|&k| (len[k], std::cmp::Reverse(k))) else {
        return kept;
    };
    loop {
        kept[k] = true;
        if prev[k] == usize::MAX {
            return kept;
        }
        k = prev[k];
    }
}

/// The path of boundary edges (edges of one triangle) of `mesh` from point 0 to point 16 that
/// passes over a brow (points 17–26) and not the chin (point 8): the top of the face's outline.
fn top_boundary(mesh: &Mesh) -> Option<Vec<usize>> {
    let mut count = std::collections::HashMap::new();
    for t in &mesh.triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            *count.entry((a.min(b), a.max(b))).or_insert(0usize) += 1;
        }
    }
    let boundary: Vec<(usize, usize)> = count
        .into_iter()
        .filter(|&(_, c)| c == 1)
        .map(|(e, _)| e)
        .collect();
    let next = |from: usize, prev: Option<usize>| -> Vec<usize> {
        boundary
            .iter()
            .filter_map(|&(a, b)| match (a == from, b == from) {
                (true, _) => Some(b),
                (_, true) => Some(a),
                _ => None,
            })
            .filter(|&v| Some(v) != prev)
            .collect()
    };
    // Walk from 0 along each of its boundary edges until 16; keep the walk that avoids the chin.
    for first in next(0, None) {
        let mut path = vec![0, first];
        while *path.last().unwrap() != 16 && path.len() <= boundary.len() {
            let (cur, prev) = (path[path.len() - 1], path[path.len() - 2]);
            match next(cur, Some(prev)).as_slice() {
                [v] => path.push(*v),
                _ => break,
            }
        }
        let over_brows = path.iter().any(|i| (17..27).contains(i));
        if *path.last().unwrap() == 16 && !path.contains(&8) && over_brows {
            return Some(path);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::reference::neutral_66;

    #[test]
    fn the_strip_hangs_from_the_brows_of_the_reference_mesh() {
        let shape = neutral_66();
        let mesh = Mesh::from_shape(&shape).unwrap();
        let f = Forehead::of(&mesh, 66).expect("a top boundary");
        // The path runs from one jaw end to the other over the brows, through no lower face point.
        assert_eq!(f.chain.first(), Some(&0));
        assert_eq!(f.chain.last(), Some(&16));
        assert!(f.chain[1..f.chain.len() - 1]
            .iter()
            .all(|i| (17..27).contains(i)));
        assert!(f.chain.contains(&17) && f.chain.contains(&26));
        let (mut out, mut tris) = (Vec::new(), Vec::new());
        assert!(f.extend(&shape, 1.0, &mut out, Some(&mut tris)));
        assert_eq!(out.len(), f.points());
        assert_eq!(
            tris.len(),
            2 * (f.chain.len() - 1),
            "every boundary point kept"
        );
        let iod = {
            let (l, r) = (centroid(&shape[36..42]), centroid(&shape[42..48]));
            (r[0] - l[0]).hypot(r[1] - l[1])
        };
        // Each strip point is straight above its brow point (the reference's eyes are level), one
        // inter-ocular distance up at the middle, a fifth of that at the ends.
        let ups: Vec<f64> = f
            .chain
            .iter()
            .enumerate()
            .map(|(k, &i)| {
                let (p, q) = (shape[i], out[66 + k]);
                assert!((p[0] - q[0]).abs() < 1e-6 * iod, "point {i} moved sideways");
                (p[1] - q[1]) / iod
            })
            .collect();
        assert!(
            (ups[0] - END_HEIGHT).abs() < 1e-9 && (ups[ups.len() - 1] - END_HEIGHT).abs() < 1e-9
        );
        let top = ups.iter().cloned().fold(0.0, f64::max);
        assert!(top > 0.9 && top <= 1.0, "{top}");
        // The strip's triangles do not fold: all of one orientation, none degenerate.
        let signs: Vec<f64> = tris
            .iter()
            .map(|t| crate::geometry::mesh::signed_area2(out[t[0]], out[t[1]], out[t[2]]))
            .collect();
        assert!(signs.iter().all(|s| s.abs() > 1e-6 * iod * iod));
        assert!(signs.iter().all(|s| s.signum() == signs[0].signum()));
        // And they lie above the face's mesh: no strip point is inside a triangle of the mesh.
        for q in &out[66..] {
            for t in &mesh.triangles {
                let [a, b, c] = [shape[t[0]], shape[t[1]], shape[t[2]]];
                let s = [
                    crate::geometry::mesh::signed_area2(a, b, *q),
                    crate::geometry::mesh::signed_area2(b, c, *q),
                    crate::geometry::mesh::signed_area2(c, a, *q),
                ];
                assert!(!(s.iter().all(|v| *v > 0.0) || s.iter().all(|v| *v < 0.0)));
            }
        }
    }

    #[test]
    fn the_strip_turns_with_the_head() {
        let shape = neutral_66();
        let mesh = Mesh::from_shape(&shape).unwrap();
        let f = Forehead::of(&mesh, 66).unwrap();
        let (c, th) = (centroid(&shape), 0.7f64);
        let rot = |p: Point| {
            let (x, y) = (p[0] - c[0], p[1] - c[1]);
            [
                c[0] + x * th.cos() - y * th.sin(),
                c[1] + x * th.sin() + y * th.cos(),
            ]
        };
        let turned: Vec<Point> = shape.iter().map(|&p| rot(p)).collect();
        let (mut a, mut b) = (Vec::new(), Vec::new());
        assert!(f.extend(&shape, 0.8, &mut a, None) && f.extend(&turned, 0.8, &mut b, None));
        for (p, q) in a.iter().zip(&b) {
            let r = rot(*p);
            assert!((r[0] - q[0]).abs() < 1e-9 && (r[1] - q[1]).abs() < 1e-9);
        }
    }

    #[test]
    fn shapes_it_cannot_extend_are_refused() {
        let shape = neutral_66();
        let mesh = Mesh::from_shape(&shape).unwrap();
        let f = Forehead::of(&mesh, 66).unwrap();
        let mut out = Vec::new();
        assert!(!f.extend(&shape[..40], 1.0, &mut out, None));
        let mut blind = shape.clone();
        blind[36..48].fill([10.0, 10.0]);
        assert!(!f.extend(&blind, 1.0, &mut out, None));
        assert!(!f.extend(&shape, f64::NAN, &mut out, None));
        assert!(Forehead::of(&mesh, 20).is_none());
        let chin_only = Mesh {
            triangles: vec![[0, 8, 16]],
            mouth: vec![false],
        };
        assert!(Forehead::of(&chin_only, 66).is_none());
    }

    #[test]
    fn a_jaw_end_inside_its_brow_gets_no_folded_quad() {
        // A head turned to the side: the far jaw end (16) comes across the face past the brow's
        // outer end (26). Its quad would fold back over the brow's; it must be left out, with the
        // strip still over the whole brow line and all of one orientation.
        let mut shape = neutral_66();
        let mesh = Mesh::from_shape(&shape).unwrap();
        let f = Forehead::of(&mesh, 66).unwrap();
        let (a, b) = (shape[26], shape[16]);
        shape[16] = [a[0] - 0.3 * (b[0] - a[0]).abs(), b[1]];
        let (mut out, mut tris) = (Vec::new(), Vec::new());
        assert!(f.extend(&shape, 0.9, &mut out, Some(&mut tris)));
        assert_eq!(tris.len(), 2 * (f.chain.len() - 2), "one quad less");
        assert!(tris.iter().all(|t| !t.contains(&16)));
        let last = 66 + f.chain.len() - 1;
        assert_eq!(
            out[last], shape[16],
            "the dropped point's strip point has no height"
        );
        let signs: Vec<f64> = tris
            .iter()
            .map(|t| crate::geometry::mesh::signed_area2(out[t[0]], out[t[1]], out[t[2]]))
            .collect();
        assert!(signs
            .iter()
            .all(|s| s.signum() == signs[0].signum() && s.abs() > 1e-9));
        assert!(tris.iter().any(|t| t.contains(&26)) && tris.iter().any(|t| t.contains(&0)));
    }

    #[test]
    fn the_steady_run_is_the_longest_increasing_one() {
        let kept = |v: &[f64]| -> Vec<usize> {
            let k = steady_run(v);
            (0..v.len()).filter(|&i| k[i]).collect()
        };
        assert_eq!(kept(&[0.0, 0.1, 0.2, 0.3]), vec![0, 1, 2, 3]);
        // A first point past the second is dropped, not the rest of the run.
        assert_eq!(kept(&[0.25, 0.1, 0.2, 0.3]), vec![1, 2, 3]);
        assert_eq!(kept(&[0.0, 0.1, 0.2, 0.15]), vec![0, 1, 2]);
        // Steps under the smallest step count as no step.
        assert_eq!(kept(&[0.0, 0.01, 0.1]), vec![0, 2]);
        assert_eq!(kept(&[]), Vec::<usize>::new());
    }

    #[test]
    fn the_taper_is_zero_on_the_outlines_top_and_one_a_fifth_of_the_eyes_below() {
        let shape: Vec<Point> = neutral_66()
            .iter()
            .map(|p| [50.0 + 80.0 * p[0], 45.0 + 80.0 * p[1]])
            .collect();
        let mesh = Mesh::from_shape(&shape).unwrap();
        let f = Forehead::of(&mesh, 66).unwrap();
        let (w, h) = (100, 100);
        let t = f.taper(&shape, w, h).unwrap();
        let at = |p: Point| t[p[1].round() as usize * w + p[0].round() as usize];
        let iod = eye_distance(&shape);
        for &i in &f.chain {
            assert!(at(shape[i]) < 0.05, "point {i}: {}", at(shape[i]));
        }
        // The nose, the mouth and the chin keep all of ΔY.
        for i in [30, 51, 8] {
            assert_eq!(at(shape[i]), 1.0, "point {i}");
        }
        // Straight down from the middle of the brows it rises steadily to 1 at TAPER · iod.
        let top = shape[f.chain[f.chain.len() / 2]];
        let col: Vec<f32> = (0..=(TAPER * iod).ceil() as usize + 2)
            .map(|k| at([top[0], top[1] + k as f64]))
            .collect();
        assert!(col.windows(2).all(|v| v[1] >= v[0]), "{col:?}");
        assert_eq!(*col.last().unwrap(), 1.0);
        assert!(f.taper(&shape[..30], w, h).is_none());
    }

    #[test]
    fn the_row_blur_is_a_box_mean_with_clamped_ends() {
        let src: Vec<u8> = (0..20).map(|i| (i * 13 % 256) as u8).collect();
        let mut dst = vec![0u8; 20];
        box_row(&src, &mut dst, 2);
        for (i, d) in dst.iter().enumerate() {
            let want: f64 = (-2i64..=2)
                .map(|k| src[(i as i64 + k).clamp(0, 19) as usize] as f64)
                .sum::<f64>()
                / 5.0;
            assert!((*d as f64 - want).abs() <= 0.5, "{i}: {d} vs {want}");
        }
    }
}
