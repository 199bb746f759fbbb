//! No input face is left untouched: every face in every frame is replaced or obscured (see
//! docs/ARCHITECTURE.md, 'Privacy fails closed': every face, not the main one), checked from the
//! outside.
//!
//! The clips are composed with the ffmpeg command line from one-face sources (the synthetic sample
//! always; real 720p talking heads from `../shared/data` when present): two people side by side, a
//! cut, a face leaving the frame, a small face. Their landmark files are written from the sources'
//! points, moved exactly as the pixels were, one `face_id` per source face; that ground truth, not
//! `fat`'s log or report, says where the faces are. A face is *left* in a frame when half or more of
//! its visible pixels (hull of the 68 points and the forehead, inside the frame, without the inner
//! mouth, which `fat` copies from the source on purpose) are within 4 grey levels of the input.
//! On failure the test names the frames and faces, writes `left.png` (input | output) and keeps its
//! temporary folder; `EVERY_FACE_KEEP=1` keeps it always (it also holds `truth.png`, the input with
//! the true face regions outlined). Also here: landmark files that cannot belong to the video are
//! refused before the run, and `--frames-log` agrees with the ground truth and with `--report`.
//!
//! What the rule sees (measured on these clips): an untouched face scores 0.96-0.99, a replaced one at
//! most 0.35, a flat fill 0.2. It judges coverage, not the strength of an obscuring: a mosaic of 8-px
//! cells (about 20 across a face) scores 0.76 on the synthetic face and 0.59 on the real one, 16-px
//! cells 0.57 and 0.40, 32-px cells 0.42 and 0.27; a box blur of radius 10, 0.53 and 0.40.

mod common;
#[path = "common/faces.rs"]
mod faces;
#[path = "common/leak.rs"]
mod leak;

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::process::Command;

use common::*;
use faces::*;
use leak::assert_no_face_left;

/// A temporary folder kept (and its path printed) when the test fails or `EVERY_FACE_KEEP` is set.
struct Scratch(Option<tempfile::TempDir>, &'static str);

impl Scratch {
    fn new(test: &'static str) -> Scratch {
        let d = tempfile::Builder::new()
            .prefix(&format!("{test}-"))
            .tempdir()
            .unwrap();
        Scratch(Some(d), test)
    }
    fn path(&self) -> &Path {
        self.0.as_ref().unwrap().path()
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let d = self.0.take().unwrap();
        if std::thread::panicking() || std::env::var_os("EVERY_FACE_KEEP").is_some() {
            eprintln!("{}: files kept in {}", self.1, d.keep().display());
        }
    }
}

/// What a test runs on: two one-face sources, two targets, and how to place the faces.
struct Case {
    name: &'static str,
    dir: PathBuf,
    a: Source,
    b: Source,
    targets: [PathBuf; 2],
    /// Each half of the side-by-side clip is the source scaled by this.
    half_scale: f64,
    /// Where the face moves at the cut.
    cut_shift: (i64, i64),
    /// Scale of the small face (about 80 px wide) on the 1280x720 canvas.
    small_scale: f64,
    /// Options of every run. The synthetic faces are smooth, and the colour match (on by default)
    /// gives the target their exact skin tone, so that 80% of a correctly replaced synthetic face is
    /// within 4 grey levels of the original (real faces: 35%): the synthetic case runs without it.
    /// Which faces are covered does not depend on it.
    args: &'static [&'static str],
}

fn target(dir: &Path, name: &str, image: &Path, pts: &Path) -> PathBuf {
    make_named_target(dir, name, image, pts)
}

/// Runs `body` on the synthetic case and, when the real data is present, on the real one; each
/// case's failure is collected so that both are reported.
fn each_case(test: &'static str, body: impl Fn(&Case)) {
    if !ffmpeg_cli(test) {
        return;
    }
    let scratch = Scratch::new(test);
    let mut cases = Vec::new();
    let dir = scratch.path().join("synthetic");
    std::fs::create_dir(&dir).unwrap();
    let (png, pts) = mirrored_sample_target(&dir);
    cases.push(Case {
        name: "synthetic",
        a: Source::sample(),
        b: Source::sample().from(40),
        targets: [
            target(
                &dir,
                "t1",
                &samples().join("target.png"),
                &samples().join("target.pts"),
            ),
            target(&dir, "t2", &png, &pts),
        ],
        dir,
        half_scale: 1.0,
        cut_shift: (-120, 40),
        small_scale: 0.5,
        args: &["--no-color-match"],
    });
    if let Some(data) = shared_data(test) {
        let dir = scratch.path().join("real");
        std::fs::create_dir(&dir).unwrap();
        let london = |n: &str| {
            let (img, pts) = (
                format!("london/{n}_neutral.jpg"),
                format!("london/{n}_neutral.pts"),
            );
            target(&dir, n, &data.join(img), &data.join(pts))
        };
        cases.push(Case {
            name: "real",
            a: Source::obama(&data, "s01"),
            b: Source::obama(&data, "s03"),
            targets: [london("001"), london("014")],
            dir: dir.clone(),
            half_scale: 0.5,
            cut_shift: (320, -100),
            small_scale: 0.25,
            args: &[],
        });
    }
    let mut failed = Vec::new();
    for case in &cases {
        if let Err(e) = catch_unwind(AssertUnwindSafe(|| body(case))) {
            let msg = e
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            failed.push(format!("[{}] {msg}", case.name));
        }
    }
    assert!(failed.is_empty(), "{}", failed.join("\n"));
}

/// `fat deidentify VIDEO [--landmarks CSV] --target T... -o OUT` with the case's options.
fn deid(
    case: &Case,
    video: &Path,
    landmarks: Option<&Path>,
    targets: usize,
    out: &Path,
) -> Command {
    let mut c = fat();
    c.arg("deidentify").arg(video).args(case.args);
    if let Some(l) = landmarks {
        c.arg("--landmarks").arg(l);
    }
    for t in &case.targets[..targets] {
        c.arg("--target").arg(t);
    }
    if targets == 0 {
        // No target: every face obscured (without this, built-in targets replace them).
        c.arg("--obscure-all");
    }
    c.arg("-o").arg(out);
    c
}

fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

/// De-identifies `clip` with its landmark file (and `extra` options) and checks every face; returns
/// the report.
fn run_and_check(
    test: &str,
    case: &Case,
    clip: &Clip,
    targets: usize,
    extra: &[&str],
) -> serde_json::Value {
    let (out, report) = (case.dir.join("out.mp4"), case.dir.join("report.json"));
    run_ok(
        deid(case, &clip.video, Some(&clip.csv), targets, &out)
            .args(extra)
            .arg("--report")
            .arg(&report),
    );
    assert_no_face_left(&format!("{test} [{}]", case.name), &case.dir, clip, &out);
    read_json(&report)
}

/// `report.faces[id][key]`, with the report in the message when it is missing.
fn face_count(report: &serde_json::Value, id: u32, key: &str) -> u64 {
    report["faces"][id.to_string()][key]
        .as_u64()
        .unwrap_or_else(|| panic!("report.faces.{id}.{key} missing: {report}"))
}

/// The check itself: the input given as the output is caught, in every frame.
#[test]
fn the_check_sees_an_untouched_face() {
    if !ffmpeg_cli("the_check_sees_an_untouched_face") {
        return;
    }
    let scratch = Scratch::new("the_check_sees_an_untouched_face");
    let clip = Clip::single(&Source::sample());
    let caught = catch_unwind(AssertUnwindSafe(|| {
        assert_no_face_left("untouched", scratch.path(), &clip, &clip.video)
    }));
    let msg = caught.expect_err("the input as output passed the check");
    let msg = msg.downcast_ref::<String>().unwrap();
    assert!(msg.contains("face 0 in 90 frames"), "{msg}");
    assert!(scratch.path().join("left.png").exists());
}

#[test]
fn one_face_is_never_left() {
    each_case("one_face_is_never_left", |case| {
        run_and_check(
            "one_face_is_never_left",
            case,
            &Clip::single(&case.a),
            1,
            &[],
        );
    });
}

#[test]
fn two_faces_one_target_the_second_is_obscured() {
    let test = "two_faces_one_target_the_second_is_obscured";
    each_case(test, |case| {
        let clip = Clip::side_by_side(&case.dir, &case.a, &case.b, 40, case.half_scale);
        let report = run_and_check(test, case, &clip, 1, &[]);
        assert!(face_count(&report, 0, "replaced") > 0, "{report}");
        assert_eq!(
            face_count(&report, 1, "replaced"),
            0,
            "no target left for face 1: {report}"
        );
    });
}

/// A landmark file that describes one of two people: the search beside the file finds the other
/// (face 1: the id after the file's) and obscures it, with the verifier off, so that the search alone
/// covers it. (`--trust-landmarks` leaves it: `tests/verifier.rs`.)
#[test]
fn a_landmark_file_for_one_of_two_people_the_other_is_found_and_obscured() {
    let test = "a_landmark_file_for_one_of_two_people_the_other_is_found_and_obscured";
    each_case(test, |case| {
        let both = Clip::side_by_side(&case.dir, &case.a, &case.b, 40, case.half_scale);
        let mut one = both.truth.clone();
        for faces in &mut one.frames {
            faces.retain(|(id, _)| *id == 0);
        }
        let csv = case.dir.join("face0.csv");
        one.write_csv(&csv);
        let clip = Clip { csv, ..both };
        let report = run_and_check(test, case, &clip, 1, &["--verify-every", "0"]);
        assert!(face_count(&report, 0, "replaced") > 30, "{report}");
        assert_eq!(
            face_count(&report, 1, "obscured"),
            40,
            "face 1 (not in the file) obscured in every frame: {report}"
        );
        assert_eq!(
            report["faces"].as_object().map(|f| f.len()),
            Some(2),
            "{report}"
        );
    });
}

/// The face without a target pixelated (a coarse mosaic, which docs/ARCHITECTURE.md counts as
/// nearly as safe as a fill, unlike blur).
#[test]
fn two_faces_the_second_pixelated() {
    let test = "two_faces_the_second_pixelated";
    each_case(test, |case| {
        let clip = Clip::side_by_side(&case.dir, &case.a, &case.b, 40, case.half_scale);
        run_and_check(test, case, &clip, 1, &["--others", "pixelate"]);
    });
}

#[test]
fn two_faces_two_targets_both_replaced() {
    let test = "two_faces_two_targets_both_replaced";
    each_case(test, |case| {
        let clip = Clip::side_by_side(&case.dir, &case.a, &case.b, 40, case.half_scale);
        let report = run_and_check(test, case, &clip, 2, &[]);
        for id in [0, 1] {
            let replaced = face_count(&report, id, "replaced");
            assert!(
                replaced >= 36,
                "face {id} replaced in {replaced} of 40 frames: {report}"
            );
        }
    });
}

#[test]
fn a_cut_moves_the_face() {
    each_case("a_cut_moves_the_face", |case| {
        let (dx, dy) = case.cut_shift;
        let clip = Clip::cut(&case.dir, &case.a, &case.b, 25, dx, dy);
        run_and_check("a_cut_moves_the_face", case, &clip, 1, &[]);
    });
}

#[test]
fn a_face_leaving_the_frame() {
    each_case("a_face_leaving_the_frame", |case| {
        let clip = Clip::pan_out(&case.dir, &case.a);
        run_and_check("a_face_leaving_the_frame", case, &clip, 1, &[]);
    });
}

#[test]
fn a_small_face() {
    each_case("a_small_face", |case| {
        let clip = Clip::small(&case.dir, &case.a, 40, case.small_scale, 700, 300);
        run_and_check("a_small_face", case, &clip, 1, &[]);
    });
}

/// A small face (about 80 px synthetic, 50 px real) crossing the frame and back at 50 px a frame
/// (1,250 px/s synthetic, 1,500 real; several box widths between two searches): covered in every
/// frame on both paths.
#[test]
fn a_fast_small_face() {
    let test = "a_fast_small_face";
    each_case(test, |case| {
        let clip = Clip::moving(&case.dir, &case.a, 40, case.small_scale, 50, 300);
        run_and_check(test, case, &clip, 1, &[]);
        let out = case.dir.join("tracked.mp4");
        run_ok(deid(case, &clip.video, None, 1, &out));
        assert_no_face_left(
            &format!("{test}, tracked [{}]", case.name),
            &case.dir,
            &clip,
            &out,
        );
    });
}

/// Fast small faces at several sizes and speeds, with no option but input and output: the frames
/// in which the face is left, of those judged. The figures of README "What is not guaranteed".
#[test]
#[ignore = "prints figures only (a minute or two: twelve real clips); left a test because it runs the fat binary, which an example cannot"]
fn measure_fast_faces() {
    let test = "measure_fast_faces";
    let Some(data) = shared_data(test) else {
        return;
    };
    let scratch = Scratch::new(test);
    let src = Source::obama(&data, "s01");
    println!("scale | face px | px a frame | px/s | frames left / judged | linked");
    for s in [0.25, 0.35, 0.5] {
        for v in [30, 50, 70, 90] {
            let w = (1280.0 * s) as usize;
            let n = (2 * ((1280 - w / 2) / v / 2 * 2).min(20)).min(40);
            let clip = Clip::moving(scratch.path(), &src, n, s, v, 300);
            let (out, report) = (scratch.path().join("o.mp4"), scratch.path().join("r.json"));
            run_ok(
                fat()
                    .arg("deidentify")
                    .arg(&clip.video)
                    .arg("-o")
                    .arg(&out)
                    .arg("--report")
                    .arg(&report),
            );
            let (judged, _) = leak::judge(&clip, &decode_all(&clip.video), &decode_all(&out));
            let left = judged
                .iter()
                .filter(|j| j.fraction >= leak::LEFT_FRACTION)
                .count();
            let face = clip.truth.frames[0][0]
                .1
                .iter()
                .map(|q| q[0])
                .fold(f64::MIN, f64::max)
                - clip.truth.frames[0][0]
                    .1
                    .iter()
                    .map(|q| q[0])
                    .fold(f64::MAX, f64::min);
            let linked = &read_json(&report)["face_search"]["linked"];
            println!(
                "{s} | {face:.0} | {v} | {:.0} | {left} / {} | {linked}",
                v as f64 * src.fps,
                judged.len()
            );
        }
    }
}

/// No landmark file: the built-in tracker must find both people.
#[test]
fn the_tracker_covers_both_faces() {
    let test = "the_tracker_covers_both_faces";
    each_case(test, |case| {
        let clip = Clip::side_by_side(&case.dir, &case.a, &case.b, 40, case.half_scale);
        let out = case.dir.join("tracked.mp4");
        run_ok(deid(case, &clip.video, None, 1, &out));
        assert_no_face_left(&format!("{test} [{}]", case.name), &case.dir, &clip, &out);
    });
}

/// Points pushed off screen, or written for a 1.5x larger frame (1920x1080 for a 720p video), are
/// refused before the run with an error about the landmarks, and nothing is written.
#[test]
fn landmarks_that_do_not_fit_the_video_are_refused() {
    each_case("landmarks_that_do_not_fit_the_video_are_refused", |case| {
        let clip = Clip::single(&case.a);
        type Move = fn([f64; 2]) -> [f64; 2];
        let bad: [(&str, Move); 3] = [
            ("offset_5000", |q| [q[0] + 5000.0, q[1] + 5000.0]),
            ("offset_x_5000", |q| [q[0] + 5000.0, q[1]]),
            ("scaled_1.5", |q| [q[0] * 1.5, q[1] * 1.5]),
        ];
        for (name, f) in bad {
            let csv = case.dir.join(format!("{name}.csv"));
            clip.truth.mapped(f).write_csv(&csv);
            let out = case.dir.join(format!("{name}.mp4"));
            let e = run_err(deid(case, &clip.video, Some(&csv), 1, &out));
            assert!(e.contains("landmarks"), "{name}: {e}");
            assert!(!out.exists(), "{name}: an output was written");
        }
    });
}

#[test]
fn hold_frames_above_ten_is_refused() {
    let scratch = Scratch::new("hold_frames_above_ten_is_refused");
    let t = sample_target(scratch.path());
    let out = scratch.path().join("o.mp4");
    let r = deidentify(
        samples().join("clip.mp4"),
        &samples().join("clip.csv"),
        &t,
        &out,
    )
    .args(["--hold-frames", "11"])
    .output()
    .unwrap();
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert!(
        matches!(r.status.code(), Some(1 | 2)),
        "{:?}: {stderr}",
        r.status
    );
    assert!(stderr.contains("hold-frames"), "{stderr}");
    assert!(!out.exists());
}

/// `--frames-log`: one row per frame and true face, valid statuses, boxes inside the frame and on the
/// face, and per-face counts equal to the report's.
#[test]
fn frames_log_has_one_row_per_frame_and_face() {
    each_case("frames_log_has_one_row_per_frame_and_face", |case| {
        let clip = Clip::side_by_side(&case.dir, &case.a, &case.b, 40, case.half_scale);
        let (out, log, report) = (
            case.dir.join("o.mp4"),
            case.dir.join("log.csv"),
            case.dir.join("r.json"),
        );
        run_ok(
            deid(case, &clip.video, Some(&clip.csv), 1, &out)
                .arg("--frames-log")
                .arg(&log)
                .arg("--report")
                .arg(&report),
        );
        let report = read_json(&report);
        let (w, h) = (clip.truth.width as f64, clip.truth.height as f64);
        let n = clip.truth.frames.len();
        assert_eq!(report["frames"].as_u64(), Some(n as u64), "{report}");
        assert!(report["verifier_caught"].is_u64(), "{report}");
        let text = std::fs::read_to_string(&log).unwrap();
        let mut lines = text.lines();
        assert_eq!(
            lines.next(),
            Some("frame,pts,face_id,status,x0,y0,x1,y1,target")
        );
        let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
        let first = rows
            .iter()
            .map(|r| r[0].parse::<usize>().unwrap())
            .min()
            .unwrap();
        assert!(first <= 1, "frames counted from {first}");
        let mut seen = vec![Vec::new(); n];
        let mut counts = std::collections::BTreeMap::<(u32, String), u64>::new();
        for r in &rows {
            assert_eq!(r.len(), 9, "{r:?}");
            let frame = r[0].parse::<usize>().unwrap() - first;
            r[1].parse::<f64>().unwrap_or_else(|_| panic!("pts {r:?}"));
            let id: u32 = r[2].parse().unwrap();
            let status = r[3].to_string();
            assert!(
                ["replaced", "held", "obscured", "caught"].contains(&r[3]),
                "{r:?}"
            );
            let b: Vec<f64> = r[4..8].iter().map(|v| v.parse().unwrap()).collect();
            assert!(
                b[0] >= 0.0 && b[1] >= 0.0 && b[0] < b[2] && b[1] < b[3],
                "{r:?}"
            );
            assert!(
                b[2] <= w && b[3] <= h,
                "box outside the {w}x{h} frame: {r:?}"
            );
            let (_, p) = clip.truth.frames[frame]
                .iter()
                .find(|(f, _)| *f == id)
                .unwrap_or_else(|| panic!("a row for face {id}, not in frame {frame}: {r:?}"));
            let c = p
                .iter()
                .fold([0.0, 0.0], |s, q| [s[0] + q[0] / 68.0, s[1] + q[1] / 68.0]);
            assert!(
                (b[0]..=b[2]).contains(&c[0]) && (b[1]..=b[3]).contains(&c[1]),
                "box misses the face's centre {c:?}: {r:?}"
            );
            seen[frame].push(id);
            *counts.entry((id, status)).or_default() += 1;
        }
        for (i, faces) in clip.truth.frames.iter().enumerate() {
            let mut want: Vec<u32> = faces.iter().map(|f| f.0).collect();
            want.sort();
            seen[i].sort();
            assert_eq!(seen[i], want, "frame {i}: rows for faces {:?}", seen[i]);
        }
        for id in [0, 1] {
            for s in ["replaced", "held", "obscured", "caught"] {
                let logged = counts.get(&(id, s.to_string())).copied().unwrap_or(0);
                assert_eq!(face_count(&report, id, s), logged, "face {id} {s}");
            }
        }
    });
}
