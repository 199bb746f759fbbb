//! The leak check: input and output compared inside every true face of every frame, trusting
//! nothing that `fat` logs or reports.

#![allow(dead_code)]

use std::path::Path;

use crate::common::{decode_all, Decoded};
use crate::faces::{Clip, Pts};

/// Within this many grey levels of the input, a pixel is "the original".
pub const SAME_GREY: i32 = 4;
/// A face is left in a frame when this fraction of its visible pixels or more is the original.
pub const LEFT_FRACTION: f64 = 0.5;
/// Faces with less of them inside the frame than this fraction (slivers at an edge) are not judged.
pub const MIN_VISIBLE: f64 = 0.1;

/// The face's visible region: the convex hull of its 68 points and of its brows raised by 20% of the
/// face height (the forehead; "up" is from the chin to the brows, so that a rolled face's forehead is
/// where it is), minus the inner mouth (points 60..67, whose pixels `fat` copies from the source on
/// purpose); as (pixel indices inside the frame, pixel count of the whole region).
pub fn face_region(p: &Pts, w: usize, h: usize) -> (Vec<usize>, usize) {
    let brows = p[17..27]
        .iter()
        .fold([0.0, 0.0], |a, q| [a[0] + q[0] / 10.0, a[1] + q[1] / 10.0]);
    let (dx, dy) = (brows[0] - p[8][0], brows[1] - p[8][1]);
    let n = dx.hypot(dy).max(1e-9);
    let up = [dx / n, dy / n];
    let (lo, hi) = p.iter().fold((f64::MAX, f64::MIN), |(a, b), q| {
        let t = q[0] * up[0] + q[1] * up[1];
        (a.min(t), b.max(t))
    });
    let lift = 0.2 * (hi - lo);
    let mut all: Vec<[f64; 2]> = p.clone();
    all.extend(
        p[17..27]
            .iter()
            .map(|q| [q[0] + lift * up[0], q[1] + lift * up[1]]),
    );
    let hull = convex_hull(all);
    let mouth = &p[60..68];
    let (x0, x1) = hull
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), q| (a.min(q[0]), b.max(q[0])));
    let (y0, y1) = hull
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), q| (a.min(q[1]), b.max(q[1])));
    let (mut inside, mut total) = (Vec::new(), 0);
    for y in y0.ceil() as i64..=y1.floor() as i64 {
        for x in x0.ceil() as i64..=x1.floor() as i64 {
            let q = [x as f64, y as f64];
            if in_convex(&hull, q) && !in_polygon(mouth, q) {
                total += 1;
                if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
                    inside.push(y as usize * w + x as usize);
                }
            }
        }
    }
    (inside, total)
}

fn cross(o: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
}

/// Andrew's monotone chain; counter-clockwise in image coordinates' sense of `cross`.
fn convex_hull(mut p: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    p.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let mut h: Vec<[f64; 2]> = Vec::new();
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

fn in_convex(hull: &[[f64; 2]], q: [f64; 2]) -> bool {
    (0..hull.len()).all(|i| cross(hull[i], hull[(i + 1) % hull.len()], q) >= 0.0)
}

/// Even-odd rule (the inner lips need not be convex).
fn in_polygon(poly: &[[f64; 2]], q: [f64; 2]) -> bool {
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

/// One face in one frame: how much of it is the original.
#[derive(Clone, Copy, Debug)]
pub struct Judged {
    pub frame: usize,
    pub face: u32,
    pub fraction: f64,
    pub visible: usize,
}

/// Compares every true face of every frame of `clip` with `output` and panics, naming the frames
/// and faces and writing `left.png` (input | output of the worst frames) into `dir`, if any face is
/// left. Returns the worst (highest) fraction found. Also writes `truth.png` (input frames with the
/// true face regions outlined), to check the ground truth by eye.
pub fn assert_no_face_left(test: &str, dir: &Path, clip: &Clip, output: &Path) -> f64 {
    let input = decode_all(&clip.video);
    let out = decode_all(output);
    let n = clip.truth.frames.len();
    assert_eq!(input.frames.len(), n, "{test}: input frames");
    assert_eq!(out.frames.len(), n, "{test}: output frames");
    let (mut judged, slivers) = judge(clip, &input, &out);
    let mut shown: Vec<usize> = vec![0, n / 2, n - 1];
    shown.dedup();
    sheet(&dir.join("truth.png"), clip, &input, None, &shown);
    judged.sort_by(|x, y| y.fraction.partial_cmp(&x.fraction).unwrap());
    let worst = judged.first().map_or(0.0, |j| j.fraction);
    eprintln!(
        "{test}: {} faces judged in {n} frames ({slivers} slivers at an edge not judged); worst left \
         fraction {worst:.3}{}",
        judged.len(),
        judged
            .first()
            .map_or(String::new(), |j| format!(" (frame {}, face {})", j.frame, j.face))
    );
    let left: Vec<&Judged> = judged
        .iter()
        .filter(|j| j.fraction >= LEFT_FRACTION)
        .collect();
    if !left.is_empty() {
        let mut frames: Vec<usize> = left.iter().map(|j| j.frame).collect();
        frames.dedup();
        frames.truncate(4);
        frames.sort();
        let png = dir.join("left.png");
        sheet(&png, clip, &input, Some(&out), &frames);
        let mut per_face = std::collections::BTreeMap::<u32, Vec<usize>>::new();
        for j in &left {
            per_face.entry(j.face).or_default().push(j.frame);
        }
        let list: Vec<String> = per_face
            .iter()
            .map(|(f, fr)| {
                let mut fr = fr.clone();
                fr.sort();
                format!(
                    "face {f} in {} frames (first {:?})",
                    fr.len(),
                    &fr[..fr.len().min(8)]
                )
            })
            .collect();
        panic!(
            "{test}: an input face is left in the output: {}; worst {:.3} of its visible pixels \
             within {SAME_GREY} grey levels of the input (frame {}, face {}); contact sheet {}",
            list.join("; "),
            left[0].fraction,
            left[0].frame,
            left[0].face,
            png.display()
        );
    }
    worst
}

/// Every true face of every frame of `clip`, judged against `out` (the input decoded as `input`);
/// and the count of slivers at an edge, not judged.
pub fn judge(clip: &Clip, input: &Decoded, out: &Decoded) -> (Vec<Judged>, usize) {
    let (w, h) = (clip.truth.width, clip.truth.height);
    let mut judged = Vec::new();
    let mut slivers = 0;
    for (i, faces) in clip.truth.frames.iter().enumerate() {
        let (a, b) = (&input.frames[i].1.y, &out.frames[i].1.y);
        for (id, p) in faces {
            let (px, total) = face_region(p, w, h);
            if (px.len() as f64) < MIN_VISIBLE * total as f64 || px.is_empty() {
                slivers += 1;
                continue;
            }
            let same = px
                .iter()
                .filter(|&&k| (a[k] as i32 - b[k] as i32).abs() <= SAME_GREY)
                .count();
            judged.push(Judged {
                frame: i,
                face: *id,
                fraction: same as f64 / px.len() as f64,
                visible: px.len(),
            });
        }
    }
    (judged, slivers)
}

/// A grey PNG: per frame a row of input (| output), true face regions outlined; halved when wide.
fn sheet(path: &Path, clip: &Clip, input: &Decoded, output: Option<&Decoded>, frames: &[usize]) {
    let (w, h) = (clip.truth.width, clip.truth.height);
    let k = if w > 800 { 2 } else { 1 };
    let cols = if output.is_some() { 2 } else { 1 };
    let (cw, ch) = (w / k, h / k);
    let mut img = image::GrayImage::new((cw * cols) as u32, (ch * frames.len()) as u32);
    for (row, &f) in frames.iter().enumerate() {
        let mut planes = vec![input.frames[f].1.y.clone()];
        if let Some(o) = output {
            planes.push(o.frames[f].1.y.clone());
        }
        for plane in planes.iter_mut() {
            for (_, p) in &clip.truth.frames[f] {
                outline(plane, w, h, p);
            }
        }
        for (c, plane) in planes.iter().enumerate() {
            for y in 0..ch {
                for x in 0..cw {
                    let v = plane[y * k * w + x * k];
                    img.put_pixel((c * cw + x) as u32, (row * ch + y) as u32, image::Luma([v]));
                }
            }
        }
    }
    img.save(path).unwrap();
}

/// Marks the region's border white (a pixel of the region with a neighbour outside it).
fn outline(plane: &mut [u8], w: usize, h: usize, p: &Pts) {
    let (px, _) = face_region(p, w, h);
    let set: std::collections::HashSet<usize> = px.iter().copied().collect();
    for &k in &px {
        let (x, y) = (k % w, k / w);
        let edge = [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)]
            .iter()
            .any(|(dx, dy)| {
                let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                nx < 0
                    || ny < 0
                    || nx >= w as i64
                    || ny >= h as i64
                    || !set.contains(&(ny as usize * w + nx as usize))
            });
        if edge {
            // 2x2, so that it survives halving.
            for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                if x + dx < w && y + dy < h {
                    plane[(y + dy) * w + x + dx] = 255;
                }
            }
        }
    }
}
