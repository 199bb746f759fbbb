//! Where a face is in a frame, and what the output shows there: the original (a raw-face leak), an
//! obscuring (flat or blocky), a blurred copy of the original, or a face with its own detail.
//!
//! The region is the one the project's privacy tests judge (`tests/common/leak.rs`): the convex hull
//! of the 68 landmarks and of the brows raised by 20% of the face's height (the forehead), without
//! the inner mouth (points 60..67), whose pixels `fat` copies from the source on purpose.
//!
//! One pass over the region measures ([`Measures`]), with the detail of a pixel being its difference
//! from its 5x5 neighbourhood's mean:
//! - **left**: of the original's detailed pixels (detail ≥ [`DETAIL_GREY`]), the share that the
//!   output has within [`SAME_GREY`] grey levels, over the whole region and over each quarter of the
//!   face below the forehead (a replacement need not change the forehead: `fat --forehead 0` does not);
//!   the largest. Smooth skin is left out: a replaced face colour-matched to the source's skin is within
//!   a few grey levels there without showing anyone. A face leaks at [`LEAK_FRACTION`].
//! - **flat**: the share of the output's pixels equal to their right and lower neighbours; obscured
//!   at [`OBSCURED_FLAT`].
//! - **detail ratio**: the output's mean detail over the original's.
//! - **coarse correlation**: the correlation of the two videos' means over a 16x16 grid of cells on
//!   the region's box: the shading of the face. A blurred copy keeps it ([`BLUR_COARSE`]) and loses
//!   the detail ([`BLUR_DETAIL`]).
//!
//! Measured on the 720p talking heads of `../shared/data/obama` after x264 at crf 20 (every 3rd
//! frame; `fat deidentify` with a London target; `ffmpeg -vf boxblur=20`):
//!
//! | output | left (whole / quarter) | flat | detail ratio | coarse |
//! |---|---|---|---|---|
//! | the original re-encoded | 0.76–0.94 / 0.81–0.97 | — | 0.91–0.99 | 1.00 |
//! | `fat`'s replaced face | ≤ 0.42 / ≤ 0.50 | 0.08–0.18 | ≥ 0.57 | ≤ 0.86 |
//! | box blur, radius 20 | ≤ 0.15 / ≤ 0.18 | 0.40–0.43 | 0.09–0.40 | 0.85–0.93 |
//! | `fat`'s mosaic / strong blur / fill | ≤ 0.13 | 0.94–0.97 / 0.82–0.88 / 1.0 | ≤ 0.28 | ≤ 0.80 |
//!
//! Since `fat` draws the target's forehead too (a smooth strip of skin where the region held the
//! original's forehead), a replaced face has less detail of its own: on s05 and s06 with their
//! built-in targets, detail ratio 0.42–0.59 at coarse 0.76–0.87 (flat 0.11–0.16), where box blurs of
//! s05 give 0.11–0.15 (radius 20, coarse 0.83–0.89) and 0.13–0.19 (radius 8, coarse 0.96–0.98). So a
//! blurred copy is one under [`BLUR_DETAIL`] = 0.35 (it was 0.5, which called 6–13 of the default's
//! frames on those clips blurred). Radius 3 still counts (detail 0.23–0.30 at coarse 0.99: 25 of 25
//! frames of s05 blurred, and the recognizer knows the person in all of them); a blur light enough to
//! keep more detail is judged as a face, by the recognizer.

use crate::Point;

/// Within this many grey levels of the original, a pixel is "the original".
pub const SAME_GREY: i32 = 4;
/// A pixel has detail when it differs from its 5x5 neighbourhood's mean by this many grey levels.
pub const DETAIL_GREY: f64 = 4.0;
/// A region, or a quarter of it, is judged on its detail when it has this many detailed pixels.
pub const MIN_DETAIL: usize = 200;
/// A quarter is judged when it also holds at least 1/this of the region's detailed pixels (a
/// smooth quarter's few detailed pixels are edges, not features).
pub const QUARTER_SHARE: usize = 6;
/// A face leaks when this share of its detailed pixels (of the whole region or of a quarter) or more
/// is the original.
pub const LEAK_FRACTION: f64 = 0.6;
/// Faces with less of their region inside the frame than this fraction are not judged.
pub const MIN_VISIBLE: f64 = 0.1;
/// A region is obscured when this share of its pixels or more is flat.
pub const OBSCURED_FLAT: f64 = 0.75;
/// A region is a blurred copy of the original when its coarse correlation is at least this…
pub const BLUR_COARSE: f64 = 0.8;
/// …and its detail ratio below this.
pub const BLUR_DETAIL: f64 = 0.35;
/// The grid of the coarse correlation (cells a side).
const CELLS: usize = 16;

/// What the output shows in a face's region (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measures {
    /// The share of the original's detail left (`None`: too little detail to judge).
    pub left: Option<f64>,
    pub flat: f64,
    pub detail_ratio: Option<f64>,
    pub coarse: Option<f64>,
}

impl Measures {
    pub fn leaked(&self) -> bool {
        self.left.is_some_and(|f| f >= LEAK_FRACTION)
    }

    pub fn obscured(&self) -> bool {
        self.flat >= OBSCURED_FLAT
    }

    /// The original's shading without its detail.
    pub fn blurred(&self) -> bool {
        self.coarse.is_some_and(|c| c >= BLUR_COARSE)
            && self.detail_ratio.is_some_and(|d| d < BLUR_DETAIL)
    }
}

/// The pixels of a face's region inside a frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Region {
    /// Indices (`y * width + x`) of the region's pixels inside the frame.
    pub pixels: Vec<usize>,
    /// The pixel count of the whole region, inside the frame or not.
    pub total: usize,
    /// The top of the brows: the pixels above it are the forehead, which a replacement need not
    /// change (`fat --forehead 0` draws the face inside its landmarks only).
    pub brow_top: f64,
}

impl Region {
    /// The region of a face (68 points, iBUG order) in a `width × height` frame.
    pub fn of(p: &[Point; 68], width: usize, height: usize) -> Region {
        let (ymin, ymax) = p
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), q| (a.min(q[1]), b.max(q[1])));
        let lift = 0.2 * (ymax - ymin);
        let mut all: Vec<Point> = p.to_vec();
        all.extend(p[17..27].iter().map(|q| [q[0], q[1] - lift]));
        let hull = convex_hull(all);
        let mouth = &p[60..68];
        let (mut pixels, mut total) = (Vec::new(), 0);
        let brow_top = p[17..27].iter().map(|q| q[1]).fold(f64::INFINITY, f64::min);
        if hull.len() < 3 {
            return Region {
                pixels,
                total,
                brow_top,
            };
        }
        let (x0, x1) = hull
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), q| (a.min(q[0]), b.max(q[0])));
        let (y0, y1) = hull
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), q| (a.min(q[1]), b.max(q[1])));
        // A face larger than 8 frames is no face: its region is not judged (and not enumerated).
        let limit = 8.0 * width.max(height) as f64;
        if !(x1 - x0 < limit && y1 - y0 < limit) {
            return Region {
                pixels,
                total,
                brow_top,
            };
        }
        for y in y0.ceil() as i64..=y1.floor() as i64 {
            for x in x0.ceil() as i64..=x1.floor() as i64 {
                let q = [x as f64, y as f64];
                if in_convex(&hull, q) && !in_polygon(mouth, q) {
                    total += 1;
                    if x >= 0 && y >= 0 && (x as usize) < width && (y as usize) < height {
                        pixels.push(y as usize * width + x as usize);
                    }
                }
            }
        }
        Region {
            pixels,
            total,
            brow_top,
        }
    }

    /// Whether enough of the region is inside the frame to judge it.
    pub fn judged(&self) -> bool {
        !self.pixels.is_empty() && self.pixels.len() as f64 >= MIN_VISIBLE * self.total as f64
    }

    /// The measures of the output `b` against the original `a` (luma planes, rows of `width`).
    pub fn measure(&self, a: &[u8], b: &[u8], width: usize) -> Measures {
        let height = a.len().min(b.len()) / width.max(1);
        let inside: Vec<usize> = self
            .pixels
            .iter()
            .copied()
            .filter(|&k| k / width.max(1) < height)
            .collect();
        let (mut bx0, mut by0, mut bx1, mut by1) = (usize::MAX, usize::MAX, 0, 0);
        for &k in &inside {
            let (x, y) = (k % width, k / width);
            (bx0, by0, bx1, by1) = (bx0.min(x), by0.min(y), bx1.max(x + 1), by1.max(y + 1));
        }
        let (cx, cy) = ((bx0 + bx1) / 2, (by0 + by1) / 2);
        // Summed-area tables of both images over the box and 2 pixels around it: each pixel's 5x5
        // mean in constant time.
        let (ox, oy) = (bx0.saturating_sub(2), by0.saturating_sub(2));
        let (ex, ey) = ((bx1 + 2).min(width), (by1 + 2).min(height));
        let sums = |img: &[u8]| -> Vec<u64> {
            let tw = ex.saturating_sub(ox) + 1;
            let mut t = vec![0u64; tw * (ey.saturating_sub(oy) + 1)];
            for y in oy..ey {
                let mut row = 0u64;
                for x in ox..ex {
                    row += img[y * width + x] as u64;
                    let i = (y - oy + 1) * tw + (x - ox + 1);
                    t[i] = t[i - tw] + row;
                }
            }
            t
        };
        let (sa, sb) = if inside.is_empty() {
            (Vec::new(), Vec::new())
        } else {
            (sums(a), sums(b))
        };
        let tw = ex.saturating_sub(ox) + 1;
        let local = |t: &[u64], x: usize, y: usize| -> f64 {
            let (x0, x1) = (x.saturating_sub(2).max(ox), (x + 3).min(ex));
            let (y0, y1) = (y.saturating_sub(2).max(oy), (y + 3).min(ey));
            let at = |x: usize, y: usize| t[(y - oy) * tw + (x - ox)];
            let s = at(x1, y1) + at(x0, y0) - at(x0, y1) - at(x1, y0);
            s as f64 / ((x1 - x0) * (y1 - y0)) as f64
        };
        // The four quarters, then the whole region.
        let (mut same, mut detailed) = ([0usize; 5], [0usize; 5]);
        let (mut flat, mut pairs) = (0usize, 0usize);
        let (mut detail_a, mut detail_b) = (0.0, 0.0);
        let mut cells = vec![(0.0f64, 0.0f64, 0usize); CELLS * CELLS];
        for &k in &inside {
            let (x, y) = (k % width, k / width);
            let (va, vb) = (a[k], b[k]);
            let (da, db) = (
                (va as f64 - local(&sa, x, y)).abs(),
                (vb as f64 - local(&sb, x, y)).abs(),
            );
            detail_a += da;
            detail_b += db;
            if da >= DETAIL_GREY {
                let is_same = ((va as i32 - vb as i32).abs() <= SAME_GREY) as usize;
                detailed[4] += 1;
                same[4] += is_same;
                // The quarters are of the face below the forehead.
                if y as f64 >= self.brow_top {
                    let q = (x >= cx) as usize + 2 * (y >= cy) as usize;
                    detailed[q] += 1;
                    same[q] += is_same;
                }
            }
            if x + 1 < width && y + 1 < height {
                pairs += 1;
                flat += (b[k + 1] == vb && b[k + width] == vb) as usize;
            }
            let col = (x - bx0) * CELLS / (bx1 - bx0).max(1);
            let row = (y - by0) * CELLS / (by1 - by0).max(1);
            let c = &mut cells[row.min(CELLS - 1) * CELLS + col.min(CELLS - 1)];
            c.0 += va as f64;
            c.1 += vb as f64;
            c.2 += 1;
        }
        let total = detailed[4];
        let left = (total >= MIN_DETAIL).then(|| {
            let whole = same[4] as f64 / total as f64;
            (0..4)
                .filter(|&q| detailed[q] >= MIN_DETAIL.max(total / QUARTER_SHARE))
                .map(|q| same[q] as f64 / detailed[q] as f64)
                .fold(whole, f64::max)
        });
        let (ca, cb): (Vec<f64>, Vec<f64>) = cells
            .iter()
            .filter(|c| c.2 > 0)
            .map(|c| (c.0 / c.2 as f64, c.1 / c.2 as f64))
            .unzip();
        Measures {
            left,
            flat: flat as f64 / pairs.max(1) as f64,
            detail_ratio: (detail_a > 1e-9).then(|| detail_b / detail_a),
            coarse: super::motion::pearson(&ca, &cb),
        }
    }
}

fn cross(o: Point, a: Point, b: Point) -> f64 {
    (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
}

/// Andrew's monotone chain (non-finite points are dropped).
fn convex_hull(mut p: Vec<Point>) -> Vec<Point> {
    p.retain(|q| q[0].is_finite() && q[1].is_finite());
    p.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    let mut h: Vec<Point> = Vec::new();
    for pass in 0..2 {
        let start = h.len();
        for &q in p.iter() {
            while h.len() >= start + 2 && cross(h[h.len() - 2], h[h.len() - 1], q) <= 0.0 {
                h.pop();
            }
            h.push(q);
        }
        h.pop();
        if pass == 0 {
            p.reverse();
        }
    }
    h
}

fn in_convex(hull: &[Point], q: Point) -> bool {
    (0..hull.len()).all(|i| cross(hull[i], hull[(i + 1) % hull.len()], q) >= 0.0)
}

/// Even-odd rule (the inner lips need not be convex).
fn in_polygon(poly: &[Point], q: Point) -> bool {
    let mut inside = false;
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
        if (a[1] > q[1]) != (b[1] > q[1])
            && q[0] < a[0] + (q[1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1])
        {
            inside = !inside;
        }
    }
    inside
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 68-point "face": points on an ellipse, the inner mouth a small diamond in the middle.
    fn face(cx: f64, cy: f64, r: f64) -> [Point; 68] {
        let mut p = [[0.0; 2]; 68];
        for (i, q) in p.iter_mut().enumerate() {
            let a = i as f64 / 68.0 * std::f64::consts::TAU;
            *q = [cx + r * a.cos(), cy + 1.2 * r * a.sin()];
        }
        // The brows: a line across the top of the face.
        for (k, q) in p[17..27].iter_mut().enumerate() {
            *q = [cx - 0.8 * r + 1.6 * r * k as f64 / 9.0, cy - 0.7 * r];
        }
        // The inner lips: an octagon of radius 0.15 r.
        for (k, q) in p[60..68].iter_mut().enumerate() {
            let a = k as f64 / 8.0 * std::f64::consts::TAU;
            *q = [cx + 0.15 * r * a.cos(), cy + 0.5 * r + 0.15 * r * a.sin()];
        }
        p
    }

    const W: usize = 200;

    /// A textured "face" image: fine noise (seeded) on a coarse shading.
    fn textured(seed: u64) -> Vec<u8> {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..W * W)
            .map(|i| {
                let (x, y) = ((i % W) as f64, (i / W) as f64);
                let shade = 120.0 + 50.0 * (x / 23.0).sin() * (y / 31.0).cos();
                (shade + rng.gen_range(-20.0..20.0)).clamp(0.0, 255.0) as u8
            })
            .collect()
    }

    /// A box blur of radius `r`.
    fn blurred(img: &[u8], r: usize) -> Vec<u8> {
        let mut out = vec![0u8; img.len()];
        for y in 0..W {
            for x in 0..W {
                let (x0, x1) = (x.saturating_sub(r), (x + r + 1).min(W));
                let (y0, y1) = (y.saturating_sub(r), (y + r + 1).min(W));
                let mut s = 0u32;
                for yy in y0..y1 {
                    s += img[yy * W + x0..yy * W + x1]
                        .iter()
                        .map(|&v| v as u32)
                        .sum::<u32>();
                }
                out[y * W + x] = (s as f64 / ((x1 - x0) * (y1 - y0)) as f64).round() as u8;
            }
        }
        out
    }

    #[test]
    fn region_is_inside_the_hull_and_leaves_out_the_mouth() {
        let p = face(50.0, 50.0, 20.0);
        let r = Region::of(&p, 100, 100);
        assert!(r.judged());
        assert_eq!(r.pixels.len(), r.total, "wholly inside the frame");
        // The centre of the mouth is not in it; the cheek is.
        assert!(!r.pixels.contains(&(60 * 100 + 50)));
        assert!(r.pixels.contains(&(50 * 100 + 40)));
        // Area close to the ellipse's (π·20·24 ≈ 1508) plus the forehead, minus the mouth.
        assert!(r.total > 1300 && r.total < 2200, "{}", r.total);
    }

    #[test]
    fn a_face_mostly_outside_is_not_judged() {
        let p = face(-18.0, 50.0, 20.0);
        let r = Region::of(&p, 100, 100);
        assert!(!r.judged(), "{} of {}", r.pixels.len(), r.total);
    }

    #[test]
    fn the_original_leaks_a_fill_is_obscured_a_blur_is_a_blurred_copy() {
        let r = Region::of(&face(100.0, 100.0, 60.0), W, W);
        let a = textured(1);
        let same = r.measure(&a, &a, W);
        assert_eq!(same.left, Some(1.0));
        assert!(
            same.leaked() && !same.obscured() && !same.blurred(),
            "{same:?}"
        );
        assert!((same.coarse.unwrap() - 1.0).abs() < 1e-9);

        let fill = r.measure(&a, &vec![128u8; W * W], W);
        assert!(
            fill.obscured() && !fill.leaked() && !fill.blurred(),
            "{fill:?}"
        );

        let blur = r.measure(&a, &blurred(&a, 3), W);
        assert!(
            blur.blurred() && !blur.leaked() && !blur.obscured(),
            "{blur:?}"
        );

        // Another face: detail of its own, another shading.
        let other: Vec<u8> = textured(2).iter().rev().copied().collect();
        let m = r.measure(&a, &other, W);
        assert!(!m.leaked() && !m.obscured() && !m.blurred(), "{m:?}");
        assert!(m.detail_ratio.unwrap() > 0.8, "{m:?}");
    }

    #[test]
    fn a_quarter_left_is_a_leak() {
        let r = Region::of(&face(100.0, 100.0, 60.0), W, W);
        let a = textured(1);
        let mut b: Vec<u8> = textured(3);
        // The lower right quarter of the face is the original's.
        for y in 100..W {
            for x in 100..W {
                b[y * W + x] = a[y * W + x];
            }
        }
        let m = r.measure(&a, &b, W);
        assert!(m.leaked(), "{m:?}");
    }

    #[test]
    fn non_finite_points_give_an_empty_region() {
        let mut p = face(50.0, 50.0, 20.0);
        p[3] = [f64::NAN, 0.0];
        let r = Region::of(&p, 100, 100);
        assert!(r.total > 0, "the other points still make a hull");
        let p = [[f64::NAN, f64::NAN]; 68];
        let r = Region::of(&p, 100, 100);
        assert!(!r.judged());
        let m = r.measure(&[0; 100 * 100], &[0; 100 * 100], 100);
        assert_eq!(m.left, None);
    }
}
