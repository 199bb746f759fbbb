//! Scanline rasterization of triangles at pixel centres, shared by the template tables and the
//! compositor.
//!
//! The fill rule is the usual top-left one expressed as half-open intervals: a row y is inside when
//! `y_min <= y < y_max`, a pixel x of that row when `x_left <= x < x_right`, where the edge crossings
//! are computed from the edge's endpoints in a canonical order. Two triangles that share an edge compute
//! bit-identical crossings for it, so every pixel centre of a mesh is visited exactly once: no holes, no
//! double blends on shared edges.

use crate::Point;

/// A half-open integer pixel rectangle `[x0, x1) × [y0, y1)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Clip {
    pub x0: i64,
    pub y0: i64,
    pub x1: i64,
    pub y1: i64,
}

/// Calls `f(y, x_start, x_end)` for every row of the triangle's pixel centres inside `clip`, the span
/// being `x_start..x_end`. With `step > 1` only the rows that are multiples of `step` are visited (for
/// sparse sampling; the caller steps x). Non-finite vertices visit nothing.
pub(crate) fn for_each_span(
    v: [Point; 3],
    clip: Clip,
    step: usize,
    mut f: impl FnMut(usize, usize, usize),
) {
    if v.iter().any(|p| !p[0].is_finite() || !p[1].is_finite())
        || clip.x0 >= clip.x1
        || clip.y0 >= clip.y1
    {
        return;
    }
    let step = step.max(1) as i64;
    // Each edge with its endpoints ordered by (y, x), so that neighbours compute identical crossings.
    let mut edges = [(v[0], v[1]), (v[1], v[2]), (v[2], v[0])];
    for e in edges.iter_mut() {
        if (e.1[1], e.1[0]) < (e.0[1], e.0[0]) {
            *e = (e.1, e.0);
        }
    }
    let ymin = v[0][1].min(v[1][1]).min(v[2][1]);
    let ymax = v[0][1].max(v[1][1]).max(v[2][1]);
    let mut y = (ceil(ymin).max(clip.y0 as f64)) as i64;
    let yend = (ceil(ymax).min(clip.y1 as f64)) as i64;
    if step > 1 {
        y = y.div_euclid(step) * step + if y.rem_euclid(step) != 0 { step } else { 0 };
    }
    while y < yend {
        let yf = y as f64;
        let mut lo = f64::INFINITY;
        let mut hi = f64::NEG_INFINITY;
        for (a, b) in &edges {
            if a[1] <= yf && yf < b[1] {
                let x = a[0] + (yf - a[1]) * ((b[0] - a[0]) / (b[1] - a[1]));
                lo = lo.min(x);
                hi = hi.max(x);
            }
        }
        if lo < hi {
            let xs = ceil(lo).max(clip.x0 as f64).min(clip.x1 as f64) as i64;
            let xe = ceil(hi).max(clip.x0 as f64).min(clip.x1 as f64) as i64;
            if xs < xe {
                f(y as usize, xs as usize, xe as usize);
            }
        }
        y += step;
    }
}

/// `v.ceil()` for the finite values met here, without the library call that `f64::ceil` becomes
/// on baseline x86-64 (it runs several times per span). Beyond ±2⁵² every f64 is an integer already.
#[inline(always)]
fn ceil(v: f64) -> f64 {
    if v.is_nan() || v.abs() >= 4.5e15 {
        return v;
    }
    let t = v as i64 as f64;
    if t < v {
        t + 1.0
    } else {
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn ceil_matches_std() {
        for v in [
            -2.5,
            -2.0,
            -0.3,
            -0.0,
            0.0,
            0.7,
            1.0,
            3.000001,
            1e17,
            -1e17,
            f64::INFINITY,
        ] {
            assert_eq!(ceil(v), v.ceil(), "{v}");
        }
    }

    #[test]
    fn a_fan_of_triangles_covers_each_pixel_once() {
        // A convex polygon fanned from an interior point: its pixel centres must be counted once each,
        // and the count must match an independent point-in-polygon test.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let c = [20.3, 18.7];
        let ring: Vec<Point> = (0..11)
            .map(|i| {
                let t = i as f64 / 11.0 * std::f64::consts::TAU;
                let r = 14.0 + rng.gen_range(-0.5..0.5);
                [c[0] + r * t.cos(), c[1] + r * t.sin()]
            })
            .collect();
        let clip = Clip {
            x0: 0,
            y0: 0,
            x1: 40,
            y1: 40,
        };
        let mut hits = vec![0u8; 1600];
        for i in 0..ring.len() {
            for_each_span(
                [c, ring[i], ring[(i + 1) % ring.len()]],
                clip,
                1,
                |y, xs, xe| {
                    for x in xs..xe {
                        hits[y * 40 + x] += 1;
                    }
                },
            );
        }
        assert!(hits.iter().all(|&h| h <= 1));
        let inside = |p: Point| {
            (0..ring.len()).all(|i| {
                let (a, b) = (ring[i], ring[(i + 1) % ring.len()]);
                (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) > 1e-9
            })
        };
        for y in 0..40 {
            for x in 0..40 {
                if inside([x as f64, y as f64]) {
                    assert_eq!(hits[y * 40 + x], 1, "hole at {x},{y}");
                }
            }
        }
    }

    #[test]
    fn shared_edges_through_pixel_centres_are_filled_once() {
        // Vertices on integer points: the diagonal passes exactly through pixel centres.
        let (a, b, c, d) = ([0.0, 0.0], [8.0, 0.0], [8.0, 8.0], [0.0, 8.0]);
        let clip = Clip {
            x0: -5,
            y0: -5,
            x1: 20,
            y1: 20,
        };
        let mut count = std::collections::HashMap::new();
        for t in [[a, b, c], [a, c, d]] {
            for_each_span(t, clip, 1, |y, xs, xe| {
                for x in xs..xe {
                    *count.entry((x, y)).or_insert(0) += 1;
                }
            });
        }
        assert_eq!(count.len(), 64);
        assert!(count.values().all(|&n| n == 1));
    }
}
