//! `fat audit` (issue 11): its verdicts on the cases that must pass and fail, its errors, and its
//! re-identification figure against an independent computation of the same embedding distances.
//!
//! The recognizer (dlib's ResNet, `models/dlib_face_recognition_resnet_model_v1.dat` from `make
//! deps`) is needed by all but the argument checks; tests without it skip (or fail with
//! `FAT_REQUIRE_ALL=1`). On the bundled synthetic sample the recognizer finds the faces but takes
//! every synthetic face for the same person (the sample's source and target are 0.26–0.35 apart),
//! so fat's output on the sample is not a pass case; the sample checks the failing cases and the
//! errors, the real clips of `../shared/data` the rest. Real clips are cut to 2 s.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use common::*;
use fat::audit::{distance, FaceRecognizer};

/// [`common::ffmpeg`] with string arguments.
fn ffmpeg_str(args: &[&str]) {
    let args: Vec<&std::ffi::OsStr> = args.iter().map(std::ffi::OsStr::new).collect();
    ffmpeg(&args);
}

/// `input` re-encoded (x264, crf 20) through the filter `vf`, the first `seconds` only.
fn encode(input: &Path, out: &Path, vf: &str, seconds: &str) {
    let (i, o) = (input.to_str().unwrap(), out.to_str().unwrap());
    ffmpeg_str(&[
        "-i", i, "-t", seconds, "-an", "-vf", vf, "-c:v", "libx264", "-preset", "veryfast", "-crf",
        "20", "-pix_fmt", "yuv420p", o,
    ]);
}

/// `fat audit ORIG DEID --json J` and the JSON.
fn audit(orig: &Path, deid: &Path, dir: &Path, extra: &[&str]) -> (Output, serde_json::Value) {
    let json = dir.join(format!(
        "{}.json",
        deid.file_stem().unwrap().to_string_lossy()
    ));
    let out = fat()
        .arg("audit")
        .arg(orig)
        .arg(deid)
        .arg("--json")
        .arg(&json)
        .args(extra)
        .output()
        .expect("running fat audit");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "fat panicked: {stderr}");
    let text = std::fs::read_to_string(&json).unwrap_or_else(|e| {
        panic!(
            "no audit JSON ({e}); exit {:?}, stderr: {stderr}",
            out.status.code()
        )
    });
    (out, serde_json::from_str(&text).unwrap())
}

fn rate(v: &serde_json::Value) -> f64 {
    v["reidentified_rate"].as_f64().unwrap()
}

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

#[test]
fn the_sample_re_encoded_fails_as_re_identified_and_leaking() {
    if recognition_model("audit").is_none() {
        return;
    }
    let dir = tmp();
    let clip = samples().join("clip.mp4");
    let copy = dir.path().join("copy.mp4");
    encode(&clip, &copy, "null", "3");
    let (out, j) = audit(&clip, &copy, dir.path(), &[]);
    assert_eq!(out.status.code(), Some(1), "a fail exits 1");
    assert_eq!(j["verdict"], "fail");
    assert!(rate(&j) > 0.95, "{j}");
    assert!(j["leaked_frames"].as_u64().unwrap() > 0);
    assert!(j["median_distance_to_source"].as_f64().unwrap() < 0.3);
    for key in ["motion_correlation", "motion_gain"] {
        for action in ["mouth_open", "mouth_width", "brow_raise", "eye_open"] {
            assert!(j[key].get(action).is_some(), "{key}.{action}");
        }
    }
    assert!(j["expression_nme_median"].as_f64().is_some());
    assert!(j["per_face"].as_object().is_some_and(|m| !m.is_empty()));
    assert!(j["frames_compared"].as_u64().unwrap() >= 20);
}

#[test]
fn the_sample_box_blurred_fails() {
    if recognition_model("audit").is_none() {
        return;
    }
    let dir = tmp();
    let clip = samples().join("clip.mp4");
    let blur = dir.path().join("blur.mp4");
    encode(&clip, &blur, "boxblur=20", "2");
    let (out, j) = audit(&clip, &blur, dir.path(), &[]);
    assert_eq!(out.status.code(), Some(1), "{j}");
    assert_eq!(j["verdict"], "fail");
}

#[test]
fn a_missing_or_corrupt_face_model_is_a_clear_error_exit_2() {
    let dir = tmp();
    let clip = samples().join("clip.mp4");
    let missing = dir.path().join("no-such-model.dat");
    let out = fat()
        .args(["audit"])
        .arg(&clip)
        .arg(&clip)
        .arg("--face-model")
        .arg(&missing)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("no face recognition model") && stderr.contains("make deps"),
        "{stderr}"
    );
    let corrupt = dir.path().join("corrupt.dat");
    std::fs::write(
        &corrupt,
        b"this is not a dlib network at all, just some bytes",
    )
    .unwrap();
    let out = fat()
        .arg("audit")
        .arg(&clip)
        .arg(&clip)
        .env("FAT_FACE_MODEL", &corrupt)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("corrupt.dat"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    // A bad argument and an unreadable video are errors too.
    let out = fat()
        .arg("audit")
        .arg(&clip)
        .arg(dir.path().join("missing.mp4"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let out = fat()
        .args(["audit", "a.mp4", "b.mp4", "--every", "0"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
}

/// A still photo as a 1 s video of 10 frames (sides made even).
fn still(photo: &Path, out: &Path, vf: &str) {
    let vf = format!("{vf},scale=trunc(iw/2)*2:trunc(ih/2)*2,format=yuv420p");
    ffmpeg_str(&[
        "-loop",
        "1",
        "-i",
        photo.to_str().unwrap(),
        "-t",
        "1",
        "-r",
        "10",
        "-vf",
        &vf,
        "-c:v",
        "libx264",
        "-crf",
        "18",
        out.to_str().unwrap(),
    ]);
}

fn pts68(path: &Path) -> [[f64; 2]; 68] {
    let p = fat::landmarks::read_pts(path).unwrap();
    fat::landmarks::to_ibug68(&p).try_into().unwrap()
}

fn embed_photo(rec: &mut FaceRecognizer, photo: &Path, pts: &Path) -> fat::audit::Embedding {
    let img = image::open(photo).unwrap().to_rgb8();
    let (w, h) = (img.width() as usize, img.height() as usize);
    rec.embed_rgb(img.as_raw(), w, h, &[pts68(pts)], None)
        .unwrap()[0]
}

#[test]
fn embedding_distances_separate_people_and_match_the_audit() {
    let (Some(model), Some(data)) = (
        recognition_model("audit"),
        shared_data("embedding_distances"),
    ) else {
        return;
    };
    let london = data.join("london");
    let mut rec = FaceRecognizer::load(&model).unwrap();
    let e = |rec: &mut FaceRecognizer, n: &str| {
        embed_photo(
            rec,
            &london.join(format!("{n}.jpg")),
            &london.join(format!("{n}.pts")),
        )
    };
    let (a, a_smile, b, c) = (
        e(&mut rec, "001_neutral"),
        e(&mut rec, "001_smile"),
        e(&mut rec, "002_neutral"),
        e(&mut rec, "003_neutral"),
    );
    assert!(distance(&a, &b) > 0.6, "001 vs 002: {}", distance(&a, &b));
    assert!(distance(&a, &c) > 0.6, "001 vs 003: {}", distance(&a, &c));
    assert!(
        distance(&a, &a_smile) < 0.6,
        "001 smiling: {}",
        distance(&a, &a_smile)
    );
    // The same photo scaled by 0.9, moved and brightened: the same person.
    let img = image::open(london.join("001_neutral.jpg"))
        .unwrap()
        .to_rgb8();
    let small = image::imageops::resize(&img, 608, 608, image::imageops::FilterType::Triangle);
    let mut moved = image::RgbImage::from_pixel(675, 675, image::Rgb([90, 90, 90]));
    image::imageops::overlay(&mut moved, &small, 40, 25);
    moved.pixels_mut().for_each(|p| {
        p.0 = p.0.map(|v| v.saturating_add(25));
    });
    let s = 608.0 / 675.0;
    let pts: Vec<[f64; 2]> = pts68(&london.join("001_neutral.pts"))
        .iter()
        .map(|q| [q[0] * s + 40.0, q[1] * s + 25.0])
        .collect();
    let changed = rec
        .embed_rgb(moved.as_raw(), 675, 675, &[pts.try_into().unwrap()], None)
        .unwrap()[0];
    assert!(
        distance(&a, &changed) < 0.6,
        "changed copy: {}",
        distance(&a, &changed)
    );

    // The audit's figure for a video of 002 in the place of 001 is that distance, computed by hand
    // from the photos (the audit finds its own landmarks and sees compressed frames: 0.1 apart).
    let dir = tmp();
    let (va, vb) = (dir.path().join("a.mp4"), dir.path().join("b.mp4"));
    still(&london.join("001_neutral.jpg"), &va, "null");
    still(&london.join("002_neutral.jpg"), &vb, "null");
    let (out, j) = audit(&va, &vb, dir.path(), &["--every", "1"]);
    let d = j["median_distance_to_source"].as_f64().unwrap();
    assert!(
        (d - distance(&a, &b)).abs() < 0.1,
        "audit {d} vs by hand {}",
        distance(&a, &b)
    );
    assert_eq!(rate(&j), 0.0, "{j}");
    assert_eq!(out.status.code(), Some(0), "{j}");
    // 001 against itself moved and brightened: re-identified in every frame.
    let vc = dir.path().join("c.mp4");
    still(&london.join("001_neutral.jpg"), &vc, "eq=brightness=0.08");
    let (out, j) = audit(&va, &vc, dir.path(), &["--every", "1"]);
    assert_eq!(out.status.code(), Some(1));
    assert_eq!(rate(&j), 1.0, "{j}");
}

/// The first 2 s of s01 and fat's output of it with London target 001 (`fat deidentify --audit`),
/// in `dir`.
struct RealCase {
    orig: PathBuf,
    deid: PathBuf,
    target: PathBuf,
}

fn real_case(dir: &Path, data: &Path) -> RealCase {
    let orig = dir.join("s01.mp4");
    encode(&data.join("obama/s01.mp4"), &orig, "null", "2");
    let london = data.join("london");
    let target = make_target(
        dir,
        &london.join("001_neutral.jpg"),
        &london.join("001_neutral.pts"),
    );
    let deid = dir.join("s01.deid.mp4");
    let report = dir.join("run.json");
    // `fat deidentify --audit` audits what it wrote and puts the verdict in its report.
    run_ok(
        fat()
            .arg("deidentify")
            .arg(&orig)
            .arg("--target")
            .arg(&target)
            .arg("-o")
            .arg(&deid)
            .arg("--audit")
            .arg("--report")
            .arg(&report),
    );
    let r = read_json(&report);
    assert_eq!(r["audit"]["verdict"], "pass", "{r}");
    assert!(r["frames"].as_u64().unwrap() > 0);
    RealCase { orig, deid, target }
}

#[test]
fn fat_output_of_a_real_clip_passes_and_looks_like_the_target_also_in_deidentify_audit() {
    let (Some(_), Some(data)) = (recognition_model("audit"), shared_data("fat_output_passes"))
    else {
        return;
    };
    let dir = tmp();
    let c = real_case(dir.path(), &data);
    let plot = dir.path().join("plot.png");
    let sheet = dir.path().join("sheet.png");
    let (out, j) = audit(
        &c.orig,
        &c.deid,
        dir.path(),
        &[
            "--target",
            c.target.to_str().unwrap(),
            "--plot",
            plot.to_str().unwrap(),
            "--sheet",
            sheet.to_str().unwrap(),
        ],
    );
    assert_eq!(out.status.code(), Some(0), "{j}");
    assert_eq!(j["verdict"], "pass");
    assert_eq!(rate(&j), 0.0);
    assert!(
        j["median_distance_to_source"].as_f64().unwrap() > 0.7,
        "{j}"
    );
    assert_eq!(j["leaked_frames"], 0);
    // It looks like the target more than like the source (the target's photo is neutral, the
    // output talks: dlib matches it to the photo in part of the frames only, 30% here).
    assert!(j["target_match_rate"].as_f64().unwrap() > 0.0, "{j}");
    assert!(
        j["median_distance_to_target"].as_f64().unwrap()
            < j["median_distance_to_source"].as_f64().unwrap() - 0.1,
        "{j}"
    );
    // Another person's photo: far from the source, and further than the output is (which has the
    // source's pose and expressions).
    let photo = j["target_distance_to_source"].as_f64().unwrap();
    assert!(
        photo > fat::audit::report::TARGET_TOO_CLOSE
            && photo >= j["median_distance_to_source"].as_f64().unwrap(),
        "{j}"
    );
    // The expressions are kept (issue 12's targets, with a margin for the short clip's 20 samples).
    let m = &j["motion_correlation"];
    assert!(m["mouth_open"].as_f64().unwrap() > 0.8, "{j}");
    assert!(
        m["brow_raise"].as_f64().unwrap() > 0.7 && m["eye_open"].as_f64().unwrap() > 0.7,
        "{j}"
    );
    let gain = j["motion_gain"]["mouth_open"].as_f64().unwrap();
    assert!((0.7..=1.4).contains(&gain), "{j}");
    for png in [&plot, &sheet] {
        let img = image::open(png).unwrap();
        assert!(img.width() > 300 && img.height() > 150);
    }
}

#[test]
fn a_real_clip_re_encoded_or_blurred_fails() {
    let (Some(_), Some(data)) = (
        recognition_model("audit"),
        shared_data("re_encoded_or_blurred_fails"),
    ) else {
        return;
    };
    let dir = tmp();
    let orig = dir.path().join("s01.mp4");
    encode(&data.join("obama/s01.mp4"), &orig, "null", "2");
    let copy = dir.path().join("copy.mp4");
    encode(&orig, &copy, "null", "2");
    let (out, j) = audit(&orig, &copy, dir.path(), &[]);
    assert_eq!(out.status.code(), Some(1));
    assert!(rate(&j) > 0.95, "{j}");
    assert!(j["leaked_frames"].as_u64().unwrap() > 0, "{j}");
    let blur = dir.path().join("blur.mp4");
    encode(&orig, &blur, "boxblur=20", "2");
    let (out, j) = audit(&orig, &blur, dir.path(), &[]);
    assert_eq!(out.status.code(), Some(1), "{j}");
    assert!(j["blurred_frames"].as_u64().unwrap() > 0, "{j}");
    assert_eq!(j["leaked_frames"], 0, "a blur leaves no raw pixels: {j}");
}

#[test]
fn deidentify_warns_of_a_target_that_looks_like_the_person() {
    let (Some(_), Some(data)) = (
        recognition_model("audit"),
        shared_data("deidentify_warns_of_a_lookalike"),
    ) else {
        return;
    };
    let dir = tmp();
    let london = data.join("london");
    let video = data.join("obama/s06.mp4");
    let csv = data.join("obama/s06.openface.csv");
    // London 038 is 0.73 from Obama to dlib's recognizer, 001 0.86 (see audit::lookalike).
    for (who, check, warned) in [
        ("038", true, true),
        ("001", true, false),
        ("038", false, false),
    ] {
        let target = common::make_named_target(
            dir.path(),
            who,
            &london.join(format!("{who}_neutral.jpg")),
            &london.join(format!("{who}_neutral.pts")),
        );
        let out = Command::new(env!("CARGO_BIN_EXE_fat"))
            .args(["--strict", "deidentify"])
            .arg(&video)
            .arg("--landmarks")
            .arg(&csv)
            .arg("--target")
            .arg(&target)
            .arg("-o")
            .arg(dir.path().join(format!("{who}.mp4")))
            .args(["--max-frames", "10"])
            .args(if check {
                &[][..]
            } else {
                &["--no-lookalike-check"][..]
            })
            .env("FAT_LOG", "fat=warn")
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.contains("its photo is"), warned, "{who}: {err}");
        // --strict: the warning fails the run (the output is still written).
        assert_eq!(
            out.status.code(),
            Some(if warned { 1 } else { 0 }),
            "{who}: {err}"
        );
    }
}
