//! Test frames made of real and synthetic faces: pictures cut around a face, scaled to a given face
//! width and pasted on a seeded cluttered background, with where each face went; and how boxes
//! found are scored against them. Shared by the unit tests and the measurements (`figures.rs`).
//!
//! A face counts as found when a box's centre lies on it and the box's width is within half to
//! twice the face's (its landmarks' extent, ear to ear); any other box is a false positive.

use std::path::{Path, PathBuf};

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::FaceBox;
use crate::frame::{ColorSpec, Yuv420};
use crate::geometry::BBox;
use crate::raster::Gray;
use crate::raster::Resampler;

pub(super) const W: usize = 1280;
pub(super) const H: usize = 720;

/// `../shared/data`, or `None` after saying that `test` is skipped.
pub(super) fn shared_data(test: &str) -> Option<PathBuf> {
    let p = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data"));
    if p.join("london/001_neutral.jpg").is_file() && p.join("obama/s01.mp4").is_file() {
        Some(p.to_path_buf())
    } else {
        crate::test_env::skip(&format!(
            "{test}: skipped: ../shared/data (real face data) is not present"
        ));
        None
    }
}

/// A picture with one face, and that face's landmark box.
pub(super) struct Source {
    pub img: Yuv420,
    pub face: BBox,
}

/// A row of the London set's `manifest.csv` (`subject,expression,image,landmarks,age,gender`; the
/// `csv` crate reads it by the header's names, RFC 4180 quoting, the other columns ignored).
#[derive(serde::Deserialize)]
struct LondonRow {
    image: PathBuf,
    landmarks: PathBuf,
}

/// The first `n` pictures of the London set's manifest (neutral and smiling, in turn).
pub(super) fn london(dir: &Path, n: usize) -> Vec<Source> {
    let dir = dir.join("london");
    let mut manifest =
        csv::Reader::from_path(dir.join("manifest.csv")).expect("london/manifest.csv");
    let mut out = Vec::new();
    for row in manifest.deserialize::<LondonRow>().take(n) {
        let row = row.expect("a row of london/manifest.csv");
        let img = image::open(dir.join(&row.image)).expect("a London picture");
        let pts = crate::landmarks::read_pts(&dir.join(&row.landmarks)).expect("its landmarks");
        out.push(Source {
            img: Yuv420::from_rgb(&img.to_rgb8(), ColorSpec::default()),
            face: BBox::of(&pts).expect("finite landmarks"),
        });
    }
    out
}

/// How turned a face is: the nose tip's offset from the middle of the jaw's ends, in face widths.
fn turn(points: &[crate::Point]) -> f64 {
    let (l, r) = (points[0][0], points[16][0]);
    (points[30][0] - (l + r) / 2.0).abs() / (r - l)
}

/// Obama frames: every 10th, and the most turned tenth of all (with the threshold of "turned").
pub(super) fn obama(dir: &Path) -> (Vec<Source>, Vec<Source>, f64) {
    let mut clips = Vec::new();
    for n in 1..=7 {
        let csv = dir.join(format!("obama/s{n:02}.openface.csv"));
        let rows = crate::landmarks::read_openface_csv(&csv).expect("obama csv");
        clips.push(rows);
    }
    let mut turns: Vec<f64> = clips.iter().flatten().map(|r| turn(&r.points)).collect();
    turns.sort_by(f64::total_cmp);
    let cut = turns[turns.len() * 9 / 10];
    let (mut every, mut turned) = (Vec::new(), Vec::new());
    for (n, rows) in clips.iter().enumerate() {
        let path = dir.join(format!("obama/s{:02}.mp4", n + 1));
        let mut dec = crate::video::Decoder::open(&path.to_string_lossy(), None).expect("obama");
        while let Some(f) = dec.next_frame(None).expect("decoding") {
            let Some(row) = rows.iter().find(|r| r.frame == f.index) else {
                continue;
            };
            let face = BBox::of(&row.points).expect("finite landmarks");
            if turn(&row.points) >= cut {
                turned.push(Source {
                    img: f.image.clone(),
                    face,
                });
            }
            if f.index % 10 == 0 {
                every.push(Source { img: f.image, face });
            }
        }
    }
    (every, turned, cut)
}

/// A seeded cluttered background: grey rectangles of all sizes, a little colour, noise.
pub(super) fn background(rng: &mut ChaCha8Rng) -> Yuv420 {
    let mut img = Yuv420::new(W, H);
    img.y.iter_mut().for_each(|v| *v = 110);
    let (cw, ch) = (img.chroma_width(), img.chroma_height());
    for _ in 0..60 {
        let (w, h) = (rng.gen_range(10..400), rng.gen_range(10..300));
        let (x, y) = (rng.gen_range(0..W - w), rng.gen_range(0..H - h));
        let (l, u, v) = (
            rng.gen_range(20..230),
            rng.gen_range(100..156),
            rng.gen_range(100..156),
        );
        for r in y..y + h {
            img.y[r * W + x..r * W + x + w].fill(l);
        }
        for r in y / 2..((y + h) / 2).min(ch) {
            let (a, b) = (r * cw + x / 2, r * cw + ((x + w) / 2).min(cw));
            img.u[a..b].fill(u);
            img.v[a..b].fill(v);
        }
    }
    for p in img.y.iter_mut() {
        *p = (*p as i32 + rng.gen_range(-6..=6)).clamp(0, 255) as u8;
    }
    img
}

/// Pastes `src`'s face, scaled to `size` px wide, as a square of twice that side whose top-left
/// corner is `(ax, ay)` (even); returns the face's box in the frame.
pub(super) fn paste(
    frame: &mut Yuv420,
    src: &Source,
    size: f64,
    (ax, ay): (usize, usize),
    rs: &mut Resampler,
) -> BBox {
    let k = size / src.face.width();
    let side = (2.0 * size).round() as usize & !1;
    let [cx, cy] = src.face.center();
    let half = side as f64 / (2.0 * k);
    let region = [cx - half, cy - half, cx + half, cy + half];
    let mut buf = Vec::new();
    // (source plane, frame plane, source width and height, subsampling)
    let (cw, ch) = (src.img.chroma_width(), src.img.chroma_height());
    let planes = [
        (&src.img.y, &mut frame.y, src.img.width, src.img.height, 1),
        (&src.img.u, &mut frame.u, cw, ch, 2),
        (&src.img.v, &mut frame.v, cw, ch, 2),
    ];
    for (data, dst, w, h, sub) in planes {
        let g = Gray::new(data, w, h, w).expect("a plane");
        let f = sub as f64;
        let r = [region[0] / f, region[1] / f, region[2] / f, region[3] / f];
        let n = side / sub;
        rs.resample(g, r, n, n, &mut buf);
        let stride = frame.width.div_ceil(sub);
        for row in 0..n {
            let at = (ay / sub + row) * stride + ax / sub;
            dst[at..at + n].copy_from_slice(&buf[row * n..(row + 1) * n]);
        }
    }
    let map = |x: f64, x0: f64, a: usize| (x - x0) * k + a as f64;
    BBox {
        x0: map(src.face.x0, region[0], ax),
        y0: map(src.face.y0, region[1], ay),
        x1: map(src.face.x1, region[0], ax),
        y1: map(src.face.y1, region[1], ay),
    }
}

/// A frame of `n` faces (1, 2 or 4: one per cell of a 1x1, 2x1 or 2x2 grid), the faces taken in
/// turn from `sources` starting at `*next`.
pub(super) fn scene(
    sources: &[&Source],
    next: &mut usize,
    n: usize,
    size: f64,
    rng: &mut ChaCha8Rng,
) -> (Yuv420, Vec<BBox>) {
    let mut frame = background(rng);
    let mut rs = Resampler::default();
    let (cols, rows) = match n {
        1 => (1, 1),
        2 => (2, 1),
        _ => (2, 2),
    };
    let (cw, ch) = (W / cols, H / rows);
    let side = (2.0 * size).round() as usize & !1;
    let mut gt = Vec::new();
    for i in 0..n {
        let (x, y) = ((i % cols) * cw, (i / cols) * ch);
        let ax = (x + rng.gen_range(0..=cw - side)) & !1;
        let ay = (y + rng.gen_range(0..=ch - side)) & !1;
        gt.push(paste(
            &mut frame,
            sources[*next % sources.len()],
            size,
            (ax, ay),
            &mut rs,
        ));
        *next += 1;
    }
    (frame, gt)
}

/// Whether a box found is the face `gt` (see the module docs).
pub(super) fn is_face(found: &BBox, gt: &BBox) -> bool {
    let [cx, cy] = found.center();
    let w = gt.width();
    let ratio = found.width() / w;
    cx >= gt.x0 - 0.25 * w
        && cx <= gt.x1 + 0.25 * w
        && cy >= gt.y0 - 0.5 * w
        && cy <= gt.y1 + 0.25 * w
        && (0.5..=2.0).contains(&ratio)
}

/// (faces found, false positives): each box matches at most one face, strongest boxes first.
pub(super) fn score(found: &[FaceBox], gt: &[BBox], threshold: f64) -> (usize, usize) {
    let mut taken = vec![false; gt.len()];
    let mut fp = 0;
    for f in found.iter().filter(|f| f.score > threshold) {
        match (0..gt.len()).find(|&i| !taken[i] && is_face(&f.rect, &gt[i])) {
            Some(i) => taken[i] = true,
            None => fp += 1,
        }
    }
    (taken.iter().filter(|&&t| t).count(), fp)
}
