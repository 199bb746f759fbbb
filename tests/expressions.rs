//! Expressions kept: a synthetic face that opens its mouth wide opens the output's as wide, relative
//! to the face's size, on the landmark-file path and on the tracker's; and it blinks fully. Both
//! videos are measured the same independent way: the built-in tracker (`fat landmarks`, dlib's 68
//! points) run on the written files, not the pipeline's own shapes.

mod common;

use std::path::Path;

use common::{ffmpeg, ffmpeg_cli, fat, run_ok, sample_target};
use fat::landmarks::{write_openface_csv, LandmarkRow, LandmarkTrack, FrameLandmarks};
use fat::synth::{Expression, Pose};

const W: u32 = 960;
const H: u32 = 720;
/// Closed for 20 frames, opening over 15, wide open for 20, closed again for 15 (a blink at its
/// middle).
fn script(i: usize) -> Expression {
    let jaw_open = match i {
        0..20 => 0.0,
        20..35 => (i - 20) as f64 / 15.0,
        35..55 => 1.0,
        _ => 0.0,
    };
    let blink = if (60..64).contains(&i) { 1.0 } else { 0.0 };
    Expression {
        jaw_open,
        blink,
        ..Expression::default()
    }
}
const FRAMES: usize = 70;

/// Writes the clip (`clip.mp4`) and its true landmarks (`clip.csv`) into `dir`.
fn write_clip(dir: &Path) {
    let id = fat::synth::clip_identity(5);
    let pose = Pose::framing(W, H);
    let mut rows = Vec::new();
    for i in 0..FRAMES {
        let ex = script(i);
        fat::synth::render(&id, &ex, &pose, W, H)
            .save(dir.join(format!("f{i:03}.png")))
            .unwrap();
        let points = fat::landmarks::to_paper66(&fat::synth::landmarks68(&id, &ex, &pose)).unwrap();
        rows.push(LandmarkRow {
            frame: i as u64,
            timestamp: Some(i as f64 / 25.0),
            confidence: Some(1.0),
            success: true,
            points,
        });
    }
    write_openface_csv(&dir.join("clip.csv"), &rows).unwrap();
    ffmpeg(&[
        "-framerate".as_ref(),
        "25".as_ref(),
        "-i".as_ref(),
        dir.join("f%03d.png").as_os_str(),
        "-c:v".as_ref(),
        "libx264".as_ref(),
        "-crf".as_ref(),
        "16".as_ref(),
        "-pix_fmt".as_ref(),
        "yuv420p".as_ref(),
        dir.join("clip.mp4").as_os_str(),
    ]);
}

/// What a frame shows of the face, from the written video alone: the mouth's opening (the height of
/// the dark inside and the teeth across the middle of the lips, in inter-ocular units) and the
/// lids' opening (inter-ocular units).
#[derive(Debug, Clone, Copy)]
struct Shown {
    mouth: f64,
    eye: f64,
}

/// The tracker (`fat landmarks`) finds the face in each frame of `video`; the opening is counted
/// in the decoded pixels of the lips' box, in each column of its middle third (the median over the
/// columns): see [`inside_mouth`].
fn measure(video: &Path, dir: &Path, name: &str) -> Vec<Option<Shown>> {
    let csv = dir.join(format!("{name}.csv"));
    run_ok(fat().arg("landmarks").arg(video).arg("-o").arg(&csv));
    let track = LandmarkTrack::load(&csv).unwrap();
    let frames = common::decode_all(video).frames;
    let mut out = vec![None; FRAMES];
    for r in &track.rows {
        let (FrameLandmarks::Good(p), Some(slot)) = (r.classify(0.5), out.get_mut(r.frame as usize)) else {
            continue;
        };
        let (_, eye, _) = fat::geometry::neutral::actions(&p).unwrap();
        let (l, rt) = (centre(&p[36..42]), centre(&p[42..48]));
        let iod = (rt[0] - l[0]).hypot(rt[1] - l[1]);
        let b = fat::geometry::BBox::of(&p[48..60]).unwrap().grown(1.15);
        let img = &frames[r.frame as usize].1;
        let third = b.width() / 3.0;
        let mut heights: Vec<usize> = ((b.x0 + third) as usize..(b.x1 - third) as usize)
            .map(|x| {
                (b.y0.max(0.0) as usize..(b.y1 as usize).min(img.height))
                    .filter(|&y| inside_mouth(img, x, y))
                    .count()
            })
            .collect();
        heights.sort_unstable();
        *slot = Some(Shown {
            mouth: heights.get(heights.len() / 2).copied().unwrap_or(0) as f64 / iod,
            eye,
        });
    }
    out
}

/// Whether a pixel shows the inside of a synthetic mouth: dark and not the lips' strong red (luma
/// below 45, Cr below 150), or the teeth (luma above 95, Cr below 142). Skin (luma 65–90, Cr about
/// 151) and lips (Cr 155 and up, the sample target's 165) are neither.
fn inside_mouth(img: &fat::frame::Yuv420, x: usize, y: usize) -> bool {
    let luma = img.y[y * img.width + x];
    let cr = img.v[(y / 2) * img.chroma_width() + x / 2];
    (luma < 45 && cr < 150) || (luma > 95 && cr < 142)
}

fn centre(p: &[fat::Point]) -> fat::Point {
    let n = p.len() as f64;
    let (x, y) = p.iter().fold((0.0, 0.0), |(x, y), q| (x + q[0], y + q[1]));
    [x / n, y / n]
}

fn mean(v: &[Option<Shown>], frames: std::ops::Range<usize>, pick: fn(&Shown) -> f64) -> f64 {
    let x: Vec<f64> = v[frames].iter().flatten().map(pick).collect();
    assert!(x.len() >= 3, "too few frames tracked: {v:?}");
    x.iter().sum::<f64>() / x.len() as f64
}

fn check_path(dir: &Path, tracked: bool) {
    let target = sample_target(dir);
    let out = dir.join(if tracked { "tracked.mp4" } else { "file.mp4" });
    let mut cmd = fat();
    cmd.arg("deidentify").arg(dir.join("clip.mp4")).arg("--target").arg(&target).arg("-o").arg(&out);
    if !tracked {
        cmd.arg("--landmarks").arg(dir.join("clip.csv"));
    }
    run_ok(cmd);
    let src = measure(&dir.join("clip.mp4"), dir, "src");
    let dst = measure(&out, dir, if tracked { "dst_tracked" } else { "dst_file" });
    let mouth = |p: &Shown| p.mouth;
    let eye = |p: &Shown| p.eye;
    // The opening: what the mouth's inside gains in height from the closed frames to the wide open
    // ones (a closed mouth shows a dark line between the lips).
    let height = |v: &[Option<Shown>], f: std::ops::Range<usize>| mean(v, f, |p| p.mouth);
    let opening = |v: &[Option<Shown>]| height(v, 38..55) - height(v, 3..18);
    let (s, d) = (opening(&src), opening(&dst));
    assert!(s > 0.07, "the source opens its mouth wide: {s:.3}");
    let ratio = d / s;
    eprintln!("tracked {tracked}: mouth opening {d:.3} (source {s:.3}, ratio {ratio:.2})");
    assert!(
        (0.8..=1.25).contains(&ratio),
        "tracked {tracked}: the output's mouth opens by {d:.3} where the source's opens by {s:.3} \
         (inter-ocular units; ratio {ratio:.2}, expected 0.8 ..= 1.25)"
    );
    // Closed again at the end: the output's lips close too.
    let closed = height(&dst, 64..70) - height(&dst, 3..18);
    assert!(closed < 0.35 * d, "the output's mouth closes again: {closed:.3} (open {d:.3})");
    // The blink: the output's eyes close as far as the source's (relative to their neutral).
    let blink = |v: &[Option<Shown>]| {
        let open = mean(v, 3..18, eye);
        let shut = v[60..64].iter().flatten().map(eye).fold(f64::INFINITY, f64::min);
        shut / open
    };
    let (bs, bd) = (blink(&src), blink(&dst));
    assert!(bs < 0.7, "the source blinks: {bs:.2} of its opening");
    assert!(
        bd <= bs + 0.15,
        "tracked {tracked}: the output's eyes close to {bd:.2} of their opening, the source's to {bs:.2}"
    );
}

#[test]
fn a_mouth_opened_wide_opens_the_output_as_wide_on_both_paths() {
    if !ffmpeg_cli("a_mouth_opened_wide_opens_the_output_as_wide_on_both_paths") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let keep = std::env::var_os("FAT_TEST_KEEP");
    let dir_path = keep.as_deref().map(Path::new).unwrap_or(dir.path());
    let dir = dir_path;
    write_clip(dir);
    check_path(dir, false);
    check_path(dir, true);
}
