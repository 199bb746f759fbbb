//! The built-in landmark tracker (issue 5) against landmarks made with dlib's same 68-point model:
//! a real 720p clip (`../shared/data/obama`, OpenFace CSV) and real photos (`../shared/data/london`,
//! `.pts`), the error measured in inter-ocular distances (outer eye corners, 68-point indices 36 and
//! 45, of the reference). Also a face lost and found again, and the `fat landmarks` and
//! `fat target` (without `--landmarks`) commands on the bundled samples.
//!
//! Every test skips, saying so, when the dlib model (Debian's libdlib-data) or the real data is absent.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::*;
use fat::landmarks::{read_openface_csv, read_pts, to_ibug68, LandmarkTrack};
use fat::track::{default_model_path, landmarks68_of_image, TrackResult, Tracker, TrackerConfig};
use fat::Point;

/// Whether the dlib model is installed (else the test says it skips).
fn have_model(test: &str) -> bool {
    let path = default_model_path();
    if path.is_file() {
        true
    } else {
        skip(&format!(
            "{test}: skipped: the dlib model {} is absent (apt-get install libdlib-data)",
            path.display()
        ));
        false
    }
}

fn iod(p: &[Point]) -> f64 {
    (p[36][0] - p[45][0]).hypot(p[36][1] - p[45][1])
}

/// Mean point distance over the 66 points both schemes share (the references went through the
/// 66-point scheme), in inter-ocular distances of the reference.
fn error_iod(tracked68: &[Point], reference68: &[Point]) -> f64 {
    let a = fat::landmarks::to_paper66(tracked68).unwrap();
    let b = fat::landmarks::to_paper66(reference68).unwrap();
    let mean = a
        .iter()
        .zip(&b)
        .map(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1]))
        .sum::<f64>()
        / a.len() as f64;
    mean / iod(reference68)
}

/// Tracks the first `n` frames of `clip`; the results and the frames' luma planes.
fn track_clip(clip: &Path, n: u64, config: TrackerConfig) -> (Vec<TrackResult>, Tracker) {
    let mut tracker = Tracker::new(config).unwrap();
    let mut dec = fat::video::Decoder::open(&clip.to_string_lossy(), None).unwrap();
    let tb = dec.info().time_base.as_f64();
    let mut out = Vec::new();
    while let Some(f) = dec.next_frame(None).unwrap() {
        if f.index >= n {
            break;
        }
        let t = f.pts.unwrap() as f64 * tb;
        out.push(tracker.track(&f.image.y, f.image.width, f.image.height, t));
    }
    (out, tracker)
}

/// Mean error (IOD) over frames, and the mean jitter: the second difference of the stable points
/// (nose bridge, eye corners) between consecutive frames, in IOD.
fn clip_figures(results: &[Vec<Point>], reference: &[Vec<Point>]) -> (f64, f64) {
    let err = results
        .iter()
        .zip(reference)
        .map(|(a, b)| error_iod(a, b))
        .sum::<f64>()
        / results.len() as f64;
    let stable = [27, 28, 29, 30, 36, 39, 42, 45];
    let jitter = results
        .windows(3)
        .map(|w| {
            stable
                .iter()
                .map(|&k| {
                    (w[0][k][0] - 2.0 * w[1][k][0] + w[2][k][0])
                        .hypot(w[0][k][1] - 2.0 * w[1][k][1] + w[2][k][1])
                })
                .sum::<f64>()
                / stable.len() as f64
                / iod(&w[1])
        })
        .sum::<f64>()
        / (results.len() - 2) as f64;
    (err, jitter)
}

#[test]
fn obama_clip_agrees_with_the_openface_csv() {
    let test = "obama_clip_agrees_with_the_openface_csv";
    let Some(data) = shared_data(test) else {
        return;
    };
    if !have_model(test) {
        return;
    }
    const FRAMES: u64 = 60;
    let clip = data.join("obama/s01.mp4");
    let rows = read_openface_csv(&data.join("obama/s01.openface.csv")).unwrap();
    let reference: Vec<Vec<Point>> = rows
        .iter()
        .take(FRAMES as usize)
        .map(|r| {
            assert!(r.success);
            to_ibug68(&r.points)
        })
        .collect();
    let (_, ref_jitter) = clip_figures(&reference, &reference);
    for (what, smoothing) in [
        ("smoothed (default)", TrackerConfig::default().smoothing),
        ("unsmoothed", None),
    ] {
        let (results, tracker) = track_clip(
            &clip,
            FRAMES,
            TrackerConfig {
                smoothing,
                ..TrackerConfig::default()
            },
        );
        assert_eq!(results.len(), FRAMES as usize);
        let points: Vec<Vec<Point>> = results
            .iter()
            .enumerate()
            .map(|(i, r)| {
                assert!(r.confidence >= 0.9, "{what} frame {i}: {}", r.confidence);
                r.points68
                    .clone()
                    .unwrap_or_else(|| panic!("{what}: no face in frame {i}"))
            })
            .collect();
        let (err, jitter) = clip_figures(&points, &reference);
        let worst = points
            .iter()
            .zip(&reference)
            .map(|(a, b)| error_iod(a, b))
            .fold(0.0, f64::max);
        eprintln!(
            "obama s01, {FRAMES} frames, {what}: mean error {:.2}% IOD (worst frame {:.2}%), jitter {:.2}% IOD (reference {:.2}%); {:?}",
            100.0 * err,
            100.0 * worst,
            100.0 * jitter,
            100.0 * ref_jitter,
            tracker.stats()
        );
        assert!(err <= 0.03, "{what}: mean error {err:.4} IOD > 0.03");
        assert!(worst <= 0.06, "{what}: worst frame {worst:.4} IOD");
        let s = tracker.stats();
        assert_eq!((s.frames, s.no_face, s.acquisitions), (FRAMES, 0, 1));
        // A search every 15 frames, a crop check in the others.
        assert_eq!(s.detections, FRAMES.div_ceil(15));
        assert_eq!(s.checks, FRAMES - s.detections);
        if smoothing.is_some() {
            assert!(jitter < 0.85 * ref_jitter, "smoothing: jitter {jitter:.4}");
        }
    }
}

#[test]
fn london_photos_agree_with_the_pts_files() {
    let test = "london_photos_agree_with_the_pts_files";
    let Some(data) = shared_data(test) else {
        return;
    };
    if !have_model(test) {
        return;
    }
    let config = TrackerConfig::default();
    let mut errors = Vec::new();
    for subject in ["001", "004", "007", "012", "020"] {
        for expression in ["neutral", "smile"] {
            let jpg = data.join(format!("london/{subject}_{expression}.jpg"));
            let photo = image::open(&jpg).unwrap().to_rgb8();
            let found = landmarks68_of_image(&photo, &config).unwrap();
            let reference = to_ibug68(&read_pts(&jpg.with_extension("pts")).unwrap());
            let e = error_iod(&found, &reference);
            assert!(e <= 0.06, "{}: {e:.4} IOD", jpg.display());
            errors.push(e);
        }
    }
    let mean = errors.iter().sum::<f64>() / errors.len() as f64;
    eprintln!(
        "london, {} photos: mean error {:.2}% IOD",
        errors.len(),
        100.0 * mean
    );
    assert!(mean <= 0.03, "mean error {mean:.4} IOD > 0.03");
}

#[test]
fn a_face_lost_to_a_blank_frame_is_found_again() {
    let test = "a_face_lost_to_a_blank_frame_is_found_again";
    let Some(data) = shared_data(test) else {
        return;
    };
    if !have_model(test) {
        return;
    }
    let mut tracker = Tracker::new(TrackerConfig::default()).unwrap();
    let mut dec =
        fat::video::Decoder::open(&data.join("obama/s02.mp4").to_string_lossy(), None).unwrap();
    let mut frames = Vec::new();
    for _ in 0..12 {
        frames.push(dec.next_frame(None).unwrap().unwrap().image);
    }
    let (w, h) = (frames[0].width, frames[0].height);
    let blank = vec![128u8; w * h];
    // The face shifted sideways by a third of the frame: where the tracker looks, no face.
    let shifted: Vec<u8> = (0..w * h)
        .map(|i| frames[5].y[(i / w) * w + (i % w + w / 3) % w])
        .collect();
    let mut t = 0.0;
    let mut next = |tracker: &mut Tracker, y: &[u8]| {
        t += 1.0 / 30.0;
        tracker.track(y, w, h, t)
    };
    for f in &frames[..5] {
        assert!(next(&mut tracker, &f.y).points68.is_some());
    }
    for _ in 0..3 {
        let r = next(&mut tracker, &blank);
        assert_eq!(r.points68, None);
    }
    assert_eq!(tracker.stats().losses, 1);
    let back = next(&mut tracker, &frames[8].y);
    assert!(back.detected && back.points68.is_some());
    // Moved: the first frame looks in the old place and finds nothing there; the next search finds
    // the face in its new place.
    let moved = next(&mut tracker, &shifted);
    assert_eq!(moved.points68, None, "{}", moved.confidence);
    let found = next(&mut tracker, &shifted);
    assert!(found.detected && found.points68.is_some());
    let s = tracker.stats();
    assert_eq!(
        (s.frames, s.no_face, s.losses, s.acquisitions),
        (11, 4, 2, 3),
        "{s:?}"
    );
}

fn fat_verbose() -> Command {
    Command::new(env!("CARGO_BIN_EXE_fat"))
}

#[test]
fn landmarks_command_writes_an_openface_csv_of_the_sample_clip() {
    if !have_model("landmarks_command_writes_an_openface_csv_of_the_sample_clip") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("clip.csv");
    let out = run_ok(
        fat_verbose()
            .arg("--quiet")
            .arg("landmarks")
            .arg(samples().join("clip.mp4"))
            .arg("-o")
            .arg(&csv)
            .args(["--face", "largest", "--redetect-every", "10"]),
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("90 frames") && stderr.contains("0 with no face"),
        "{stderr}"
    );
    let header = std::fs::read_to_string(&csv).unwrap();
    assert!(header.starts_with("frame, face_id, timestamp, confidence, success, x_0, x_1"));
    let track = LandmarkTrack::load(&csv).unwrap();
    let truth = LandmarkTrack::load(&samples().join("clip.csv")).unwrap();
    assert_eq!(track.rows.len(), 90);
    for (i, (row, gt)) in track.rows.iter().zip(&truth.rows).enumerate() {
        assert_eq!(row.frame, i as u64);
        assert!(row.success && row.confidence.unwrap() >= 0.5);
        let (t, t_gt) = (row.timestamp.unwrap(), gt.timestamp.unwrap());
        assert!(
            (t - t_gt).abs() < 0.002,
            "frame {i}: t {t}, expected {t_gt}"
        );
        // Synthetic faces are not iBUG-annotated faces: a loose bound that still catches a face
        // found in the wrong place or at the wrong scale.
        let e = error_iod(&to_ibug68(&row.points), &to_ibug68(&gt.points));
        assert!(
            e < 0.1,
            "frame {i}: {e:.3} IOD from the synthetic ground truth"
        );
    }
    // --max-frames, and a face index that is not there: success 0 rows, still written.
    let csv2 = dir.path().join("none.csv");
    run_ok(
        fat()
            .arg("landmarks")
            .arg(samples().join("clip.mp4"))
            .arg("-o")
            .arg(&csv2)
            .args(["--face", "1", "--max-frames", "5"]),
    );
    let rows = LandmarkTrack::load(&csv2).unwrap().rows;
    assert_eq!(rows.len(), 5);
    assert!(rows.iter().all(|r| !r.success));
}

#[test]
fn landmarks_command_rejects_bad_input_clearly() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.csv");
    let e = run_err(
        fat()
            .arg("landmarks")
            .arg(dir.path().join("missing.mp4"))
            .arg("-o")
            .arg(&out),
    );
    assert!(e.contains("missing.mp4"), "{e}");
    let e = run_err(
        fat()
            .arg("landmarks")
            .arg(samples().join("clip.mp4"))
            .arg("-o")
            .arg(&out)
            .args(["--min-confidence", "1.5"]),
    );
    assert!(e.contains("--min-confidence 1.5"), "{e}");
    let e = run_err(
        fat()
            .arg("landmarks")
            .arg(samples().join("clip.mp4"))
            .arg("-o")
            .arg(&out)
            .arg("--dlib-model")
            .arg(dir.path().join("nope.dat")),
    );
    assert!(e.contains("nope.dat") && e.contains("libdlib-data"), "{e}");
    // Not a video: a clean error, and no output file left behind.
    let e = run_err(
        fat()
            .arg("landmarks")
            .arg(samples().join("target.pts"))
            .arg("-o")
            .arg(&out),
    );
    assert!(e.contains("target.pts"), "{e}");
    assert!(!out.exists());
    // A bad --face is a usage error (exit 2).
    let o = fat()
        .arg("landmarks")
        .arg(samples().join("clip.mp4"))
        .arg("-o")
        .arg(&out)
        .args(["--face", "biggest"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("largest, center"));
}

#[test]
fn target_without_landmarks_finds_them_in_the_photo() {
    if !have_model("target_without_landmarks_finds_them_in_the_photo") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let fatt = dir.path().join("t.fatt");
    let pts: PathBuf = dir.path().join("found.pts");
    let out = run_ok(
        fat_verbose()
            .arg("target")
            .arg("--image")
            .arg(samples().join("target.png"))
            .arg("--save-landmarks")
            .arg(&pts)
            .arg("-o")
            .arg(&fatt),
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("no --landmarks given"), "{stderr}");
    assert!(fatt.exists());
    let found = to_ibug68(&read_pts(&pts).unwrap());
    let given = to_ibug68(&read_pts(&samples().join("target.pts")).unwrap());
    let e = error_iod(&found, &given);
    assert!(e < 0.1, "{e:.3} IOD from the sample's own landmarks");
    // Two people in the photo: the larger is taken, and the warning says so and where.
    let photo = image::open(samples().join("target.png")).unwrap().to_rgb8();
    let (w, h) = photo.dimensions();
    let small = image::imageops::resize(
        &photo,
        w * 3 / 4,
        h * 3 / 4,
        image::imageops::FilterType::Triangle,
    );
    let mut two = image::RgbImage::from_pixel(w + w * 3 / 4, h, image::Rgb([120, 120, 120]));
    image::imageops::replace(&mut two, &photo, 0, 0);
    image::imageops::replace(&mut two, &small, w as i64, (h / 8) as i64);
    let two_png = dir.path().join("two.png");
    two.save(&two_png).unwrap();
    let out = run_ok(
        fat_verbose()
            .arg("target")
            .arg("--image")
            .arg(&two_png)
            .arg("--save-landmarks")
            .arg(&pts)
            .arg("-o")
            .arg(dir.path().join("two.fatt")),
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("shows 2 faces") && stderr.contains("the largest"),
        "{stderr}"
    );
    let found = to_ibug68(&read_pts(&pts).unwrap());
    let e = error_iod(&found, &given);
    assert!(e < 0.1, "{e:.3} IOD: not the larger face");
    // A photo without a face: a clear error.
    let blank = dir.path().join("blank.png");
    image::RgbImage::from_pixel(300, 300, image::Rgb([120, 120, 120]))
        .save(&blank)
        .unwrap();
    let e = run_err(
        fat()
            .arg("target")
            .arg("--image")
            .arg(&blank)
            .arg("-o")
            .arg(dir.path().join("b.fatt")),
    );
    assert!(e.contains("blank.png") && e.contains("no face"), "{e}");
}

/// `fat deidentify` and `fat live` with no landmark file: the tracker is their landmark stage.
#[test]
fn deidentify_and_live_track_the_face_when_no_landmarks_are_given() {
    if !have_model("deidentify_and_live_track_the_face_when_no_landmarks_are_given") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let target = sample_target(dir.path());
    let out = dir.path().join("out.mp4");
    let report = dir.path().join("r.json");
    run_ok(
        fat()
            .arg("deidentify")
            .arg(samples().join("clip.mp4"))
            .arg("--target")
            .arg(&target)
            .arg("-o")
            .arg(&out)
            .arg("--report")
            .arg(&report),
    );
    let r = read_json(&report);
    assert_eq!(r["frames"], 90, "{r}");
    assert_eq!(
        r["replaced"], 90,
        "every frame's face was tracked and replaced: {r}"
    );
    assert_eq!(r["tracker"]["no_face"], 0, "{r}");
    // The tracking is done in the first pass over the whole clip (its time is reported there);
    // the second pass replays it.
    assert_eq!(r["first_pass"]["frames"], 90, "{r}");
    assert!(
        r["first_pass"]["tracker_ms"].as_f64().unwrap() > 0.2,
        "the tracker's time is the first pass's: {r}"
    );
    // The face region of the output is as far from the source's face as with the true landmarks.
    // (Not much closer to that output: the synthetic face's landmarks are not dlib's.)
    let with_file = dir.path().join("file.mp4");
    run_ok(deidentify(
        samples().join("clip.mp4"),
        &samples().join("clip.csv"),
        &target,
        &with_file,
    ));
    let (src, dst, reference) = (
        decode_all(&samples().join("clip.mp4")),
        decode_all(&out),
        decode_all(&with_file),
    );
    let truth = LandmarkTrack::load(&samples().join("clip.csv")).unwrap();
    let fat::landmarks::FrameLandmarks::Good(p) = truth.get(45, 0.0) else {
        panic!("sample landmarks")
    };
    let b = fat::geometry::BBox::of(&p).unwrap();
    let diff = |a: &fat::frame::Yuv420, c: &fat::frame::Yuv420| {
        mean_abs_diff_in(
            a,
            c,
            b.x0 as usize,
            b.y0 as usize,
            b.x1 as usize,
            b.y1 as usize,
        )
    };
    let (tracked, filed) = (
        diff(&src.frames[45].1, &dst.frames[45].1),
        diff(&src.frames[45].1, &reference.frames[45].1),
    );
    let between = diff(&dst.frames[45].1, &reference.frames[45].1);
    eprintln!("face region vs source: tracked {tracked:.2}, true landmarks {filed:.2}; between them {between:.2}");
    assert!(
        tracked > 0.7 * filed,
        "tracked {tracked:.2} vs true landmarks {filed:.2}"
    );

    // Live, paced, headless: the same.
    let live_report = dir.path().join("live.json");
    run_ok(
        fat()
            .args([
                "live",
                "--no-window",
                "--realtime",
                "--max-frames",
                "30",
                "-i",
            ])
            .arg(samples().join("clip.mp4"))
            .arg("--target")
            .arg(&target)
            .arg("--report")
            .arg(&live_report),
    );
    let l = read_json(&live_report);
    assert_eq!(l["frames"], 30, "{l}");
    assert!(l["replaced"].as_u64().unwrap() >= 28, "{l}");
    assert_eq!(l["tracker"]["no_face"], 0, "{l}");
}

/// A video with no face: every frame is obscured (the tracker finds nothing, the gate fails closed),
/// and the summary says how many frames had no face.
#[test]
fn a_video_without_a_face_is_searched_every_frame_and_left_as_it_is() {
    let test = "a_video_without_a_face_is_searched_every_frame_and_left_as_it_is";
    if !have_model(test) || !ffmpeg_cli(test) {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let target = sample_target(dir.path());
    let input = dir.path().join("noface.mp4");
    let st = Command::new("ffmpeg")
        .args([
            "-nostdin",
            "-v",
            "error",
            "-f",
            "lavfi",
            "-i",
            "testsrc2=size=320x240:rate=25",
            "-frames:v",
            "12",
        ])
        .arg(&input)
        .status()
        .expect("ffmpeg");
    assert!(st.success());
    let out = dir.path().join("out.mp4");
    let o = run_ok(
        fat()
            .arg("deidentify")
            .arg(&input)
            .arg("--target")
            .arg(&target)
            .arg("-o")
            .arg(&out),
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    // The whole-frame search and the verifier looked at every frame and found no face: there is
    // nothing to cover, and the frames are written as they are.
    assert!(
        stderr.contains("12 without a face") && stderr.contains("0 faces"),
        "{stderr}"
    );
    let d = decode_all(&out);
    let f = &d.frames[6].1;
    let mean = f.y.iter().map(|&v| v as f64).sum::<f64>() / f.y.len() as f64;
    let var = f.y.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / f.y.len() as f64;
    assert!(var > 300.0, "the test pattern is left (variance {var:.1})");
}
