//! Expressions kept: a synthetic face that opens its mouth wide opens the output's as wide, relative
//! to the face's size, on the landmark-file path and on the tracker's, from the first frame (the
//! clip starts mid-word, mouth open: only a neutral from the whole clip knows that this is not
//! the face at rest); its lips close again, and its blink closes the output's eyes. Both videos are
//! measured the same independent way, from the written files: the built-in tracker (`fat
//! landmarks`) finds the face, the opening is counted in the decoded pixels.

mod common;

use std::path::Path;

use common::{fat, ffmpeg, ffmpeg_cli, run_ok, sample_target};
use fat::landmarks::{write_openface_csv, FrameLandmarks, LandmarkRow, LandmarkTrack};
use fat::synth::{Expression, Pose};

const W: u32 = 960;
const H: u32 = 720;
/// Wide open for 16 frames, closing over 8, closed for 20 (a blink in their middle), opening over 8,
/// wide open for 18.
fn script(i: usize) -> Expression {
    let jaw_open = match i {
        0..16 => 1.0,
        16..24 => 1.0 - (i - 16) as f64 / 8.0,
        24..44 => 0.0,
        44..52 => (i - 44) as f64 / 8.0,
        _ => 1.0,
    };
    let blink = if BLINK.contains(&i) { 1.0 } else { 0.0 };
    Expression {
        jaw_open,
        blink,
        ..Expression::default()
    }
}
const FRAMES: usize = 70;
const BLINK: std::ops::Range<usize> = 33..37;
/// Frames measured open (the start, then the end) and closed (around the blink).
const OPEN_START: std::ops::Range<usize> = 2..16;
const OPEN_END: std::ops::Range<usize> = 54..70;
const CLOSED: std::ops::Range<usize> = 26..32;
/// From here on (the source's mouth has closed) `--one-pass`'s online neutral has converged.
const CONVERGED: std::ops::RangeFrom<usize> = CLOSED.start..;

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
/// white of the eyes (its area in the eyes' box, in squared inter-ocular units: none when they are
/// shut).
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
        let (FrameLandmarks::Good(p), Some(slot)) =
            (r.classify(0.5), out.get_mut(r.frame as usize))
        else {
            continue;
        };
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
        let eyes = fat::geometry::BBox::of(&p[36..48]).unwrap().grown(1.3);
        let mut white = 0usize;
        for y in eyes.y0.max(0.0) as usize..(eyes.y1 as usize).min(img.height) {
            for x in eyes.x0.max(0.0) as usize..(eyes.x1 as usize).min(img.width) {
                white += usize::from(eye_white(img, x, y));
            }
        }
        let eye = white as f64 / (iod * iod);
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

/// Whether a pixel shows the white of a synthetic eye: bright (luma above 125) and grey (Cb and Cr
/// within 14 of neutral); skin and lips are darker or coloured.
fn eye_white(img: &fat::frame::Yuv420, x: usize, y: usize) -> bool {
    let c = (y / 2) * img.chroma_width() + x / 2;
    img.y[y * img.width + x] > 125
        && (img.u[c] as i32 - 128).abs() < 14
        && (img.v[c] as i32 - 128).abs() < 14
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

/// De-identifies the clip (`--landmarks` unless `tracked`; `extra` flags) and measures the output.
fn run_path(
    dir: &Path,
    target: &Path,
    name: &str,
    tracked: bool,
    extra: &[&str],
) -> Vec<Option<Shown>> {
    let out = dir.join(format!("{name}.mp4"));
    let mut cmd = fat();
    cmd.arg("deidentify")
        .arg(dir.join("clip.mp4"))
        .arg("--target")
        .arg(target)
        .arg("-o")
        .arg(&out);
    if !tracked {
        cmd.arg("--landmarks").arg(dir.join("clip.csv"));
    }
    run_ok(cmd.args(extra));
    measure(&out, dir, name)
}

/// The height the mouth's inside gains from the closed frames to `open` (a closed mouth shows a
/// dark line between the lips).
fn opening(v: &[Option<Shown>], open: std::ops::Range<usize>) -> f64 {
    mean(v, open, |p| p.mouth) - mean(v, CLOSED, |p| p.mouth)
}

fn check_path(src: &[Option<Shown>], dst: &[Option<Shown>], what: &str) {
    for open in [OPEN_START, OPEN_END] {
        let (s, d) = (opening(src, open.clone()), opening(dst, open.clone()));
        assert!(s > 0.07, "the source opens its mouth wide: {s:.3}");
        let ratio = d / s;
        eprintln!(
            "{what}: frames {open:?}: mouth opening {d:.3} (source {s:.3}, ratio {ratio:.2})"
        );
        // 0.75 ..= 1.33, the range for the mean gain: the pixel count reads the output's
        // opening about 15% wider than the geometry draws it (the target's lips are darker at
        // their inner edge), the tracker's own landmarks add a few percent either way; fat before
        // the mouth corners and the mouth pairs read 0.69 here.
        assert!(
            (0.75..=1.33).contains(&ratio),
            "{what}: frames {open:?}: the output's mouth opens by {d:.3} where the source's opens \
             by {s:.3} (inter-ocular units; ratio {ratio:.2}, expected 0.75 ..= 1.33)"
        );
    }
    // The blink shuts the output's eyes: the white of the eyes goes as the source's does.
    let eye = |p: &Shown| p.eye;
    let blink = |v: &[Option<Shown>]| {
        let open = mean(v, CLOSED, eye);
        let shut = v[BLINK]
            .iter()
            .flatten()
            .map(eye)
            .fold(f64::INFINITY, f64::min);
        shut / open
    };
    let (bs, bd) = (blink(src), blink(dst));
    eprintln!("{what}: white of the eyes at the blink {bd:.2} of its open area (source {bs:.2})");
    assert!(
        bs < 0.2,
        "the source blinks: {bs:.2} of the white of its eyes left"
    );
    // (The tracker leaves a shut synthetic eye about 45% open: it reaches the curve's closed end
    // only in part: 0.18 measured.)
    assert!(
        bd < 0.3,
        "{what}: the output's eyes keep {bd:.2} of their white at the blink (the source's {bs:.2}): \
         they do not close"
    );
}

#[test]
fn a_mouth_opened_wide_opens_the_output_as_wide_on_both_paths() {
    if !ffmpeg_cli("a_mouth_opened_wide_opens_the_output_as_wide_on_both_paths") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let keep = std::env::var_os("FAT_TEST_KEEP");
    let dir = keep.as_deref().map(Path::new).unwrap_or(dir.path());
    write_clip(dir);
    let target = sample_target(dir);
    let src = measure(&dir.join("clip.mp4"), dir, "src");
    let file = run_path(dir, &target, "file", false, &[]);
    check_path(&src, &file, "--landmarks");
    // The tracker's whole-frame search runs in the background: the frame at which it finds the
    // face, and so the landmarks' smoothing from there, depends on the machine's load. Loaded, the
    // blink once read 0.45 of the eyes' white left (0.00 in every quiet run): up to three tries,
    // each failure printed, the last one failing the test.
    let mut tries = 0;
    let tracked = loop {
        tries += 1;
        let tracked = run_path(dir, &target, "tracked", true, &[]);
        match std::panic::catch_unwind(|| check_path(&src, &tracked, "tracker")) {
            Ok(()) => break tracked,
            Err(_) if tries < 3 => eprintln!(
                "tracker: try {tries} failed (above); the background search's timing changes \
                 where tracking starts: trying again"
            ),
            Err(e) => std::panic::resume_unwind(e),
        }
    };
    // Without the first pass the neutral is estimated from the frames as they come (README:
    // `--one-pass` "follows the first words less well"): on this clip it starts from the open mouth
    // of the first frames. How much less the output opens there is printed, not asserted, so that
    // a better online estimate passes. What must hold of it is what holds of any path once the
    // estimate has seen the mouth close: the output follows the source's mouth (frame by frame,
    // and by as much at the end), and it never opens wider than the source's gain allows.
    let online = run_path(dir, &target, "online", true, &["--one-pass"]);
    check_one_pass(&src, &tracked, &online);
}

/// Pearson's correlation of the mouth openings of the frames `from` on measured in both, and
/// their number.
fn mouth_correlation(a: &[Option<Shown>], b: &[Option<Shown>], from: usize) -> (f64, usize) {
    let pairs: Vec<(f64, f64)> = a[from..]
        .iter()
        .zip(&b[from..])
        .filter_map(|(x, y)| Some((x.as_ref()?.mouth, y.as_ref()?.mouth)))
        .collect();
    let n = pairs.len() as f64;
    let (mx, my) = pairs
        .iter()
        .fold((0.0, 0.0), |(sx, sy), (x, y)| (sx + x / n, sy + y / n));
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (x, y) in &pairs {
        sxy += (x - mx) * (y - my);
        sxx += (x - mx) * (x - mx);
        syy += (y - my) * (y - my);
    }
    (sxy / (sxx * syy).sqrt(), pairs.len())
}

fn check_one_pass(src: &[Option<Shown>], tracked: &[Option<Shown>], online: &[Option<Shown>]) {
    let (first, one) = (opening(tracked, OPEN_START), opening(online, OPEN_START));
    let s_start = opening(src, OPEN_START);
    eprintln!(
        "tracker --one-pass: frames {OPEN_START:?}: mouth opening {one:.3} (first pass {first:.3}, \
         source {s_start:.3})"
    );
    // An upper bound only: the first frames may open less (the estimate has not converged), never
    // wider than the gain range of `check_path`.
    assert!(
        one <= 1.33 * s_start,
        "--one-pass: frames {OPEN_START:?}: the output's mouth opens by {one:.3}, more than 1.33 \
         times the source's {s_start:.3}"
    );
    // Once the source's mouth has closed between words the estimate has converged: the end opens as
    // wide as the source's, within the range `check_path` allows both paths.
    let (s, d) = (opening(src, OPEN_END), opening(online, OPEN_END));
    let ratio = d / s;
    eprintln!("tracker --one-pass: frames {OPEN_END:?}: mouth opening {d:.3} (source {s:.3}, ratio {ratio:.2})");
    assert!(
        (0.75..=1.33).contains(&ratio),
        "--one-pass: frames {OPEN_END:?}: the output's mouth opens by {d:.3} where the source's \
         opens by {s:.3} (ratio {ratio:.2}, expected 0.75 ..= 1.33)"
    );
    // Frame by frame: closely once converged, and still positively over the whole clip, its first
    // frames included (0.49–0.52 measured, where the first pass reads 0.998: a better online estimate
    // only raises it).
    let (r, n) = mouth_correlation(src, online, CONVERGED.start);
    let (r_all, n_all) = mouth_correlation(src, online, 0);
    let (r_first, _) = mouth_correlation(src, tracked, 0);
    eprintln!(
        "tracker --one-pass: mouth correlation with the source {r:.3} over frames {CONVERGED:?} \
         ({n} measured), {r_all:.3} over all {n_all} (first pass {r_first:.3})"
    );
    assert!(
        n >= (FRAMES - CONVERGED.start) * 3 / 4 && n_all >= FRAMES * 3 / 4,
        "--one-pass: only {n} frames of {CONVERGED:?} and {n_all} of all measured"
    );
    // The online estimate depends on when the background search's results arrive, so this varies
    // from run to run: 0.84 or 0.99 in five runs on the reference machine.
    assert!(
        r > 0.6,
        "--one-pass: over frames {CONVERGED:?} the output's mouth opening correlates {r:.3} with \
         the source's (expected above 0.6)"
    );
    assert!(
        r_all > 0.3,
        "--one-pass: over the whole clip the output's mouth opening correlates {r_all:.3} with \
         the source's (expected above 0.3)"
    );
}
