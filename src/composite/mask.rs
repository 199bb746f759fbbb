//! The feathered mask that blends the drawn face into the frame (docs/ARCHITECTURE.md,
//! 'Compositing': no visible seam at the jaw and brows): alpha rises from 0 at the convex hull of
//! the output shape to 1 one feather width inside it. It is evaluated on a coarse grid over the
//! touched box and interpolated, and it knows, per row, the interval where alpha is exactly 1, so
//! that the warp can skip the blend over most of the face.

use crate::Point;

/// The feathered alpha: smoothstep of the distance to the hull of the output shape, divided by the
/// feather width, on a grid of cells about a sixth of the feather width (at most 256 per side) and
/// bilinearly interpolated. Inside a convex hull the distance to the boundary is the minimum over the
/// edges of the distance to the edge's line, so one pass over the (small) grid per edge suffices; the
/// smoothstep ramp is already smooth and needs no blur. Alpha is 0 at the hull, 1 at one feather width
/// inside it.
#[derive(Debug, Default)]
pub(super) struct Mask {
    /// False when there is no feather (a hard edge): alpha is 1 everywhere and `data` is stale.
    pub(super) on: bool,
    /// Alpha at the cell centres, `nx` × `ny`, row by row.
    pub(super) data: Vec<f32>,
    pub(super) nx: usize,
    pub(super) ny: usize,
    /// Luma coordinates of cell (0, 0)'s centre, and 1 / cell size.
    origin: [f64; 2],
    inv_cell: f64,
    /// Hull edges as (a, b, c): a·x + b·y + c = distance inside / feather width.
    edges: Vec<[f64; 3]>,
    /// Normalized distance beyond which the interpolated alpha is exactly 1.
    full: f64,
    /// [`Mask::full_span`] of every luma row of the box, and of every chroma row.
    rows_luma: Vec<(f64, f64)>,
    rows_chroma: Vec<(f64, f64)>,
    first_row: usize,
}

impl Mask {
    /// The mask of the hull of `shape` with a `feather`-px ramp over the box `bx` (`[x0, y0, x1, y1]`,
    /// luma px); off when the feather is under half a pixel or the hull is degenerate. `hull` is
    /// scratch.
    pub(super) fn build(
        &mut self,
        shape: &[Point],
        feather: f64,
        bx: [usize; 4],
        hull: &mut Vec<Point>,
    ) {
        let edges = &mut self.edges;
        self.on = false;
        if feather < 0.5 {
            return;
        }
        convex_hull(shape, hull);
        if hull.len() < 3 {
            return;
        }
        let c = crate::geometry::centroid(hull);
        edges.clear();
        for i in 0..hull.len() {
            let (a, b) = (hull[i], hull[(i + 1) % hull.len()]);
            let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
            let len = (ex * ex + ey * ey).sqrt();
            if len < 1e-9 {
                continue;
            }
            let (mut nx, mut ny) = (-ey / len, ex / len);
            if nx * (c[0] - a[0]) + ny * (c[1] - a[1]) < 0.0 {
                (nx, ny) = (-nx, -ny);
            }
            // Signed distance (positive inside) divided by the feather width.
            edges.push([
                nx / feather,
                ny / feather,
                -(nx * a[0] + ny * a[1]) / feather,
            ]);
        }
        let (w, h) = ((bx[2] - bx[0]) as f64, (bx[3] - bx[1]) as f64);
        let cell = (feather / 6.0).max(1.0).max(w / 255.0).max(h / 255.0);
        self.nx = (w / cell).ceil() as usize + 2;
        self.ny = (h / cell).ceil() as usize + 2;
        self.origin = [bx[0] as f64, bx[1] as f64];
        self.inv_cell = 1.0 / cell;
        self.data.clear();
        self.data.resize(self.nx * self.ny, f32::INFINITY);
        // Cell centres lie within cell·√2 of any point: beyond that margin all four corners of
        // the bilinear footprint are at full distance, so the interpolated alpha is exactly 1.
        self.full = 1.0 + 1.5 * cell / feather;
        for e in self.edges.iter() {
            for j in 0..self.ny {
                let py = self.origin[1] + j as f64 * cell;
                let row = &mut self.data[j * self.nx..(j + 1) * self.nx];
                // f32 over the (≤ 257-cell) row: vectorizes, and the error is far below a cell.
                let base = (e[1] * py + e[2] + e[0] * self.origin[0]) as f32;
                let step = (e[0] * cell) as f32;
                for (i, v) in row.iter_mut().enumerate() {
                    *v = v.min(base + step * i as f32);
                }
            }
        }
        for v in self.data.iter_mut() {
            let t = v.clamp(0.0, 1.0);
            *v = t * t * (3.0 - 2.0 * t);
        }
        self.on = true;
        // Spans are many (one per triangle and row): look the interval up instead of
        // intersecting every hull edge again for each.
        self.first_row = bx[1];
        let mut rows = std::mem::take(&mut self.rows_luma);
        rows.clear();
        rows.extend((bx[1]..bx[3]).map(|y| self.full_span(y as f64)));
        self.rows_luma = rows;
        let mut rows = std::mem::take(&mut self.rows_chroma);
        rows.clear();
        rows.extend((bx[1] / 2..bx[3].div_ceil(2)).map(|r| self.full_span(2.0 * r as f64 + 0.5)));
        self.rows_chroma = rows;
    }

    /// Mask coordinates of luma point (x, y) and the step per `dx` luma pixels.
    #[inline]
    pub(super) fn row(&self, x: f64, y: f64, dx: f64) -> (f32, f32, f32) {
        (
            ((x - self.origin[0]) * self.inv_cell) as f32,
            ((y - self.origin[1]) * self.inv_cell) as f32,
            (dx * self.inv_cell) as f32,
        )
    }

    /// The precomputed [`Mask::full_span`] of luma row `y` or chroma row `y` (in plane rows).
    #[inline]
    pub(super) fn full_span_of_row(&self, chroma: bool, y: usize) -> (f64, f64) {
        if !self.on {
            return (f64::NEG_INFINITY, f64::INFINITY);
        }
        let (rows, first) = if chroma {
            (&self.rows_chroma, self.first_row / 2)
        } else {
            (&self.rows_luma, self.first_row)
        };
        // Rows outside the box are never drawn; an empty interval is the safe answer anyway.
        y.checked_sub(first)
            .and_then(|i| rows.get(i))
            .copied()
            .unwrap_or((1.0, 0.0))
    }

    /// The luma x interval `[lo, hi]` of row `y` (luma) where alpha is exactly 1; all of the row
    /// when the mask is off. Inside a convex hull this is the intersection of one half-line per edge.
    fn full_span(&self, y: f64) -> (f64, f64) {
        if !self.on {
            return (f64::NEG_INFINITY, f64::INFINITY);
        }
        let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
        for e in &self.edges {
            // e0·x + e1·y + e2 >= full
            let r = self.full - e[1] * y - e[2];
            if e[0] > 1e-12 {
                lo = lo.max(r / e[0]);
            } else if e[0] < -1e-12 {
                hi = hi.min(r / e[0]);
            } else if r > 0.0 {
                return (1.0, 0.0);
            }
        }
        (lo, hi)
    }
}

/// Andrew's monotone chain; `out` receives the hull without repeated end point (allocation-free once
/// `out` has capacity for 2n points).
fn convex_hull(points: &[Point], out: &mut Vec<Point>) {
    out.clear();
    out.extend_from_slice(points);
    out.sort_unstable_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    out.dedup();
    let n = out.len();
    if n < 3 {
        return;
    }
    let cross = |o: Point, a: Point, b: Point| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    // Build the hull after the sorted points, in the same buffer, then move it to the front.
    for i in 0..n {
        let p = out[i];
        while out.len() >= n + 2 && cross(out[out.len() - 2], out[out.len() - 1], p) <= 0.0 {
            out.pop();
        }
        out.push(p);
    }
    let lower = out.len();
    for i in (0..n - 1).rev() {
        let p = out[i];
        while out.len() > lower && cross(out[out.len() - 2], out[out.len() - 1], p) <= 0.0 {
            out.pop();
        }
        out.push(p);
    }
    out.pop();
    out.drain(..n);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::appearance::testutil::synthetic_face;

    #[test]
    fn convex_hull_of_the_face_is_its_outline() {
        let n = synthetic_face([0.0, 0.0], 1.0);
        let mut hull = Vec::new();
        convex_hull(&n, &mut hull);
        let mut got: Vec<Point> = hull.clone();
        let mut want: Vec<Point> = n[..24].to_vec();
        got.sort_by(|a, b| a.partial_cmp(b).unwrap());
        want.sort_by(|a, b| a.partial_cmp(b).unwrap());
        assert_eq!(got, want);
    }
}
