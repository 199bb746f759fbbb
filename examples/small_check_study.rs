//! Would the small-face check find the same faces with a coarser search? The study behind
//! `docs/profile.md`'s "A coarse search, then a close look": a frame of `obama/s01` shrunk so that
//! the face is 40–64 px wide (ear to ear), pasted in the middle of a 1280x720 grey frame and rolled
//! in steps of 15°, is searched by CenterFace upright, turned a quarter turn each way and upside
//! down ([`fat::detect::QuarterTurns`]), once at the scale of 48-px faces with a low threshold (the
//! peak on the face is printed), and once at the scale the check uses now (0.7 × 48 px, threshold
//! 0.5: found or not). Then whole frames of the seven clips, upright and unshrunk, count the
//! coarse search's boxes that are not on the face, by score: what a low threshold would send for a
//! close look. A measurement, not a test.
//!
//! `cargo run --release --example small_check_study [DATA]` (default `../shared/data`).

use fat::detect::{CenterFace, FaceFinder, QuarterTurns};
use fat::frame::Yuv420;
use std::path::{Path, PathBuf};
use std::process::Command;

const W: usize = 1280;
const H: usize = 720;

/// The luma of every `every`-th frame of a 1280x720 video.
fn frames(video: &Path, every: usize) -> Result<Vec<Vec<u8>>, Box<dyn std::error::Error>> {
    let out = Command::new("ffmpeg")
        .args(["-v", "error", "-i"])
        .arg(video)
        .args([
            "-vf",
            &format!("select=not(mod(n\\,{every}))"),
            "-vsync",
            "0",
        ])
        .args(["-pix_fmt", "gray", "-f", "rawvideo", "-"])
        .output()?;
    if !out.status.success() {
        return Err(format!("ffmpeg failed on {}", video.display()).into());
    }
    Ok(out.stdout.chunks_exact(W * H).map(|c| c.to_vec()).collect())
}

/// The frame's grey plane shrunk by `k` about the face centre `c`, put at the frame's middle, and
/// rolled by `deg` about it (bilinear; outside the source: grey 110).
fn shrunk_rolled(src: &[u8], c: [f64; 2], k: f64, deg: f64) -> Yuv420 {
    let mut img = Yuv420::new(W, H);
    let (s, co) = deg.to_radians().sin_cos();
    for y in 0..H {
        for x in 0..W {
            let (dx, dy) = (x as f64 + 0.5 - 640.0, y as f64 + 0.5 - 360.0);
            // Undo the roll, then the shrink.
            let (rx, ry) = (dx * co + dy * s, -dx * s + dy * co);
            let (sx, sy) = (c[0] + rx / k - 0.5, c[1] + ry / k - 0.5);
            let v = if sx < 0.0 || sy < 0.0 || sx >= (W - 1) as f64 || sy >= (H - 1) as f64 {
                110.0
            } else {
                let (x0, y0) = (sx.floor() as usize, sy.floor() as usize);
                let (fx, fy) = (sx - x0 as f64, sy - y0 as f64);
                let p = |xx: usize, yy: usize| src[yy * W + xx] as f64;
                (p(x0, y0) * (1.0 - fx) + p(x0 + 1, y0) * fx) * (1.0 - fy)
                    + (p(x0, y0 + 1) * (1.0 - fx) + p(x0 + 1, y0 + 1) * fx) * fy
            };
            img.y[y * W + x] = v.round() as u8;
        }
    }
    img
}

fn turns(min_face: f64, threshold: f64, model: &Path) -> QuarterTurns {
    QuarterTurns::new(|| {
        Ok(Box::new(CenterFace::open(model, min_face, threshold)?) as Box<dyn FaceFinder>)
    })
    .expect("the model loads")
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let data = std::env::args()
        .nth(1)
        .map_or_else(|| PathBuf::from("../shared/data"), PathBuf::from);
    let model = PathBuf::from("models/centerface.onnx");
    let rows = fat::landmarks::read_openface_csv(&data.join("obama/s01.openface.csv"))?;
    let src = frames(&data.join("obama/s01.mp4"), 30)?;
    let mut coarse = turns(48.0, 0.05, &model);
    let mut fine = turns(48.0 * 0.7, 0.5, &model);
    println!("roll study: s01 frames 0, 30, 60, 90; the weakest coarse peak on the face over them");
    println!("| face px | weakest coarse peak (roll) | coarse peaks below 0.3 | fine found |");
    println!("|---|---|---|---|");
    for size in [40.0, 44.0, 48.0, 56.0, 64.0] {
        let (mut weakest, mut at, mut below, mut found, mut all) = (f64::MAX, 0.0, 0, 0, 0);
        for (i, frame) in src.iter().enumerate() {
            let p = &rows[i * 30].points;
            let (x0, x1) = p[..17]
                .iter()
                .fold((f64::MAX, f64::MIN), |(a, b), q| (a.min(q[0]), b.max(q[0])));
            let c = p[17..]
                .iter()
                .fold([0.0, 0.0], |a, q| [a[0] + q[0] / 51.0, a[1] + q[1] / 51.0]);
            let k = size / (x1 - x0);
            for r in 0..24 {
                let deg = 15.0 * r as f64;
                let img = shrunk_rolled(frame, c, k, deg);
                let on = |b: &fat::detect::FaceBox| {
                    let (bx, by) = ((b.rect.x0 + b.rect.x1) / 2.0, (b.rect.y0 + b.rect.y1) / 2.0);
                    (bx - 640.0).hypot(by - 360.0) < 0.6 * size
                };
                let peak = coarse
                    .find(&img)?
                    .iter()
                    .filter(|b| on(b))
                    .map(|b| b.score)
                    .fold(0.0, f64::max);
                if peak < weakest {
                    (weakest, at) = (peak, deg);
                }
                below += usize::from(peak < 0.3);
                found += usize::from(fine.find(&img)?.iter().any(on));
                all += 1;
            }
        }
        println!("| {size} | {weakest:.3} ({at}°) | {below} of {all} | {found} of {all} |");
    }
    println!();
    println!("false boxes of the coarse search on whole frames (every 10th frame of s01–s07)");
    let bins = [0.05, 0.1, 0.15, 0.2, 0.3, 0.5];
    let mut counts = [0usize; 6];
    let mut n = 0;
    for clip in 1..=7 {
        let video = data.join(format!("obama/s{clip:02}.mp4"));
        let rows = fat::landmarks::read_openface_csv(&video.with_extension("openface.csv"))?;
        for (i, frame) in frames(&video, 10)?.iter().enumerate() {
            let p = &rows[(i * 10).min(rows.len() - 1)].points;
            let mut img = Yuv420::new(W, H);
            img.y.copy_from_slice(frame);
            for b in coarse.find(&img)? {
                let (bx, by) = ((b.rect.x0 + b.rect.x1) / 2.0, (b.rect.y0 + b.rect.y1) / 2.0);
                let on_face = p[..17].iter().any(|q| q[0] < bx)
                    && p[..17].iter().any(|q| q[0] > bx)
                    && p.iter().any(|q| q[1] < by)
                    && p.iter().any(|q| q[1] > by);
                if !on_face {
                    for (j, &t) in bins.iter().enumerate() {
                        counts[j] += usize::from(b.score >= t);
                    }
                }
            }
            n += 1;
        }
    }
    for (t, c) in bins.iter().zip(counts) {
        println!("score >= {t}: {c} boxes off the face in {n} frames");
    }
    Ok(())
}
