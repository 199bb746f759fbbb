//! Issue 19, "the second look as strong as the first" (items 4, 6 and 7): landmark files a little
//! off are refused, a video whose faces are not found is not written silently, a tracked face is not
//! dropped while its landmarks are confident, and `fat audit` fails what it did not see (no face
//! found in the original), a mosaic whose features can still be read, and measures the mouth as a
//! per-frame dlib detection does.
//!
//! Composed from `../shared/data/obama` with the ffmpeg command line; the clips are a second or
//! two. Tests skip without the data, the ffmpeg command line or the models (and fail instead under
//! `FAT_REQUIRE_ALL=1`). The figures behind the landmark check's thresholds are printed by
//! `examples/landmark_check_margins.rs`.

mod common;
#[path = "common/faces.rs"]
mod faces;

use std::path::{Path, PathBuf};

use common::*;
use fat::landmarks::{LandmarkRow, LandmarkTrack};
use fat::track::{Tracker, TrackerConfig};
use fat::video::Decoder;

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

fn data(test: &str) -> Option<PathBuf> {
    if !ffmpeg_cli(test) {
        return None;
    }
    shared_data(test)
}

fn dlib_model(test: &str) -> bool {
    let ok = TrackerConfig::default().model.exists();
    if !ok {
        skip(&format!(
            "{test}: skipped: no dlib shape model (libdlib-data)"
        ));
    }
    ok
}

fn face_model(test: &str) -> bool {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("models")
        .join(fat::recognize::MODEL_FILE);
    let ok = p.is_file();
    if !ok {
        skip(&format!(
            "{test}: skipped: no face recognition model (make deps)"
        ));
    }
    ok
}

fn ffmpeg_str(args: &[&str]) {
    let args: Vec<&std::ffi::OsStr> = args.iter().map(std::ffi::OsStr::new).collect();
    ffmpeg(&args);
}

/// The first `seconds` of `input` through the filter `vf` (x264, crf 18, no audio).
fn encode(input: &Path, out: &Path, vf: &str, seconds: &str) {
    ffmpeg_str(&[
        "-i",
        input.to_str().unwrap(),
        "-t",
        seconds,
        "-an",
        "-vf",
        vf,
        "-c:v",
        "libx264",
        "-preset",
        "veryfast",
        "-crf",
        "18",
        "-pix_fmt",
        "yuv420p",
        out.to_str().unwrap(),
    ]);
}

/// `track` with every point mapped by `f`.
fn mapped(track: &LandmarkTrack, f: impl Fn([f64; 2]) -> [f64; 2]) -> LandmarkTrack {
    let rows: Vec<LandmarkRow> = track
        .rows
        .iter()
        .map(|r| LandmarkRow {
            points: r.points.iter().map(|&q| f(q)).collect(),
            ..r.clone()
        })
        .collect();
    LandmarkTrack::from_rows(track.path.clone(), rows)
}

/// The centre of the first row's face.
fn face_centre(track: &LandmarkTrack) -> [f64; 2] {
    let p = &track.rows[0].points;
    let n = p.len() as f64;
    p.iter()
        .fold([0.0, 0.0], |a, q| [a[0] + q[0] / n, a[1] + q[1] / n])
}

// ---- item 4: landmark files checked against the faces ----

/// `fat deidentify VIDEO --landmarks CSV --target T -o OUT --max-frames 3` (refused before anything
/// is written, or run on three frames).
fn deidentify_with(video: &Path, csv: &Path, target: &Path, out: &Path) -> std::process::Command {
    let mut c = deidentify(video, csv, target, out);
    c.args(["--max-frames", "3", "--no-lookalike-check"]);
    c
}

/// Writes `track` (one face) as an OpenFace CSV (68 points: the inner mouth corners back in).
fn write_track(track: &LandmarkTrack, path: &Path) {
    let mut s = String::from("frame, face_id, timestamp, confidence, success");
    for axis in ["x", "y"] {
        for i in 0..68 {
            s.push_str(&format!(", {axis}_{i}"));
        }
    }
    s.push('\n');
    for r in &track.rows {
        let p = fat::landmarks::to_ibug68(&r.points);
        s.push_str(&format!(
            "{}, 0, {:.3}, 0.98, 1",
            r.frame + 1,
            r.frame as f64 / 30.0
        ));
        for axis in 0..2 {
            for q in &p {
                s.push_str(&format!(", {:.3}", q[axis]));
            }
        }
        s.push('\n');
    }
    std::fs::write(path, s).unwrap();
}

#[test]
fn landmark_files_a_little_off_are_refused_and_the_right_one_is_not() {
    let test = "landmark_files_a_little_off";
    let Some(data) = data(test) else { return };
    if !dlib_model(test) {
        return;
    }
    let dir = tmp();
    let target = sample_target(dir.path());
    let obama = data.join("obama");
    let video = obama.join("s03.mp4");
    let own = obama.join("s03.openface.csv");
    let t = LandmarkTrack::load(&own).unwrap();
    let out = dir.path().join("out.mp4");
    // The clip's own file is accepted.
    run_ok(deidentify_with(&video, &own, &target, &out));
    let c0 = face_centre(&t);
    let cases: Vec<(&str, LandmarkTrack, &str)> = vec![
        (
            "shift40",
            mapped(&t, |q| [q[0] + 40.0, q[1]]),
            "offset by (+40, +0)",
        ),
        (
            "up60",
            mapped(&t, |q| [q[0], q[1] - 60.0]),
            "offset by (+0, -60)",
        ),
        (
            "scale08",
            mapped(&t, |q| {
                [c0[0] + 0.8 * (q[0] - c0[0]), c0[1] + 0.8 * (q[1] - c0[1])]
            }),
            "0.80 times the size",
        ),
    ];
    for (name, m, says) in cases {
        let csv = dir.path().join(format!("{name}.csv"));
        write_track(&m, &csv);
        let e = run_err(deidentify_with(&video, &csv, &target, &out));
        assert!(
            e.contains("not where a face detector finds a face") && e.contains(says),
            "{name}: {e}"
        );
    }
    // Another clip's file of the same setting.
    let e = run_err(deidentify_with(
        &video,
        &obama.join("s05.openface.csv"),
        &target,
        &out,
    ));
    assert!(e.contains("not where a face detector finds a face"), "{e}");
}

// ---- item 6: no silent misses ----

/// The first second of s01 squeezed to a third of its width (the faces no detector finds).
fn squeezed(dir: &Path, data: &Path) -> PathBuf {
    let v = dir.join("squeezed.mp4");
    encode(
        &data.join("obama/s01.mp4"),
        &v,
        "scale=426:720,setsar=1",
        "1",
    );
    v
}

#[test]
fn a_video_whose_faces_are_not_found_warns_and_strict_fails() {
    let test = "faces_not_found_warn";
    let Some(data) = data(test) else { return };
    let dir = tmp();
    let target = sample_target(dir.path());
    let v = squeezed(dir.path(), &data);
    let out = dir.path().join("out.mp4");
    let report = dir.path().join("run.json");
    let run = |strict: bool| {
        let mut c = fat();
        if strict {
            c.arg("--strict");
        }
        c.arg("deidentify")
            .arg(&v)
            .arg("--target")
            .arg(&target)
            .arg("-o")
            .arg(&out)
            .arg("--report")
            .arg(&report)
            .arg("--no-lookalike-check");
        c
    };
    run_ok(run(false));
    let r = read_json(&report);
    let frames = r["frames"].as_u64().unwrap();
    assert!(r["no_face"].as_u64().unwrap() * 2 > frames, "{r}");
    let warned = r["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .any(|w| w.as_str().unwrap().contains("no face was found in"));
    assert!(warned, "the report has the warning: {r}");
    let e = run_err(run(true));
    assert!(
        e.contains("--strict") && e.contains("no face was found in"),
        "{e}"
    );
}

#[test]
fn a_small_tracked_face_is_kept_while_its_landmarks_are_confident() {
    let test = "small_tracked_face_kept";
    let Some(data) = data(test) else { return };
    if !dlib_model(test) {
        return;
    }
    let dir = tmp();
    let target = sample_target(dir.path());
    // The settings: s01 at 0.3 (a face of about 85 px) on a 1280x720 canvas, 90 frames,
    // searched for faces of 120 px and up every 10 frames. Every frame must have the face (the
    // unit test in src/track/multi.rs drives the searches that miss it).
    let src = faces::Source::obama(&data, "s01");
    let clip = faces::Clip::small(dir.path(), &src, 90, 0.3, 400, 200);
    let out = dir.path().join("out.mp4");
    let report = dir.path().join("run.json");
    run_ok(
        fat()
            .arg("deidentify")
            .arg(&clip.video)
            .arg("--target")
            .arg(&target)
            .arg("-o")
            .arg(&out)
            .args(["--min-face", "120", "--detect-every", "10"])
            .arg("--report")
            .arg(&report)
            .arg("--no-lookalike-check"),
    );
    let r = read_json(&report);
    assert_eq!(r["no_face"], 0, "every frame has the face: {r}");
    assert_eq!(r["face_search"]["dropped"], 0, "{r}");
    assert_eq!(r["faces"]["0"]["replaced"], 90, "{r}");
}

// ---- item 7: the audit ----

/// `fat audit ORIG OUT --json J` (and extra flags): the exit code and the JSON.
fn audit(orig: &Path, out: &Path, dir: &Path, extra: &[&str]) -> (Option<i32>, serde_json::Value) {
    let json = dir.join(format!(
        "{}.json",
        out.file_stem().unwrap().to_string_lossy()
    ));
    let o = fat()
        .arg("audit")
        .arg(orig)
        .arg(out)
        .arg("--json")
        .arg(&json)
        .args(extra)
        .output()
        .expect("running fat audit");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    let text =
        std::fs::read_to_string(&json).unwrap_or_else(|e| panic!("no audit JSON ({e}): {stderr}"));
    (o.status.code(), serde_json::from_str(&text).unwrap())
}

#[test]
fn the_audit_of_an_untouched_face_it_cannot_find_is_inconclusive() {
    let test = "audit_inconclusive";
    let Some(data) = data(test) else { return };
    if !face_model(test) {
        return;
    }
    let dir = tmp();
    let s01 = data.join("obama/s01.mp4");
    for (name, vf) in [
        ("squeezed", "scale=426:720,setsar=1"),
        ("upside_down", "vflip"),
        ("turned", "transpose=1"),
    ] {
        let v = dir.path().join(format!("{name}.mp4"));
        encode(&s01, &v, vf, "1");
        let (code, j) = audit(&v, &v, dir.path(), &[]);
        assert_eq!(code, Some(1), "{name}: {j}");
        assert_eq!(j["verdict"], "fail", "{name}");
        if j["frames_with_face"] == 0 {
            assert_eq!(j["inconclusive"], true, "{name}: {j}");
            let why = j["reasons"][0].as_str().unwrap();
            assert!(
                why.starts_with("inconclusive: the audit found no face"),
                "{why}"
            );
        } else {
            // The tracker follows rolled heads (`src/track/upright.rs`): an upside-down face is
            // found, and then the untouched copy fails because it is re-identified.
            assert!(j["reidentified_frames"].as_u64() > Some(0), "{name}: {j}");
        }
    }
}

/// s01's face region over its first `frames` frames, grown 1.3 times: `(x, y, w, h)`, even.
fn face_region(data: &Path, frames: usize) -> (usize, usize, usize, usize) {
    let src = faces::Source::obama(data, "s01");
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, 0.0f64, 0.0f64);
    for p in &src.faces[..frames] {
        for q in p {
            (x0, y0, x1, y1) = (x0.min(q[0]), y0.min(q[1]), x1.max(q[0]), y1.max(q[1]));
        }
    }
    let (cx, cy, w, h) = (
        (x0 + x1) / 2.0,
        (y0 + y1) / 2.0,
        1.3 * (x1 - x0),
        1.3 * (y1 - y0),
    );
    let even = |v: f64| (v / 2.0).round() as usize * 2;
    (even(cx - w / 2.0), even(cy - h / 2.0), even(w), even(h))
}

/// The first second of s01 with its face region a mosaic of `block`-pixel blocks, encoded losslessly
/// (so that its blocks stay flat, as a mosaic drawn by an editor into a high-quality master is).
fn mosaic(data: &Path, out: &Path, block: usize) {
    let (x, y, w, h) = face_region(data, 30);
    let (sw, sh) = ((w / block).max(1), (h / block).max(1));
    let filter = format!(
        "[0:v]split[a][b];[b]crop={w}:{h}:{x}:{y},scale={sw}:{sh}:flags=area,\
         scale={w}:{h}:flags=neighbor[m];[a][m]overlay={x}:{y}[v]"
    );
    ffmpeg_str(&[
        "-i",
        data.join("obama/s01.mp4").to_str().unwrap(),
        "-t",
        "1",
        "-an",
        "-filter_complex",
        &filter,
        "-map",
        "[v]",
        "-c:v",
        "libx264",
        "-preset",
        "ultrafast",
        "-crf",
        "0",
        "-pix_fmt",
        "yuv420p",
        out.to_str().unwrap(),
    ]);
}

#[test]
fn a_mosaic_whose_features_can_be_read_fails_and_a_coarse_one_passes() {
    let test = "audit_mosaic";
    let Some(data) = data(test) else { return };
    if !face_model(test) {
        return;
    }
    let dir = tmp();
    let orig = dir.path().join("s01.mp4");
    encode(&data.join("obama/s01.mp4"), &orig, "null", "1");
    let fine = dir.path().join("mosaic16.mp4");
    mosaic(&data, &fine, 16);
    let (code, j) = audit(&orig, &fine, dir.path(), &[]);
    assert_eq!(code, Some(1), "{j}");
    assert!(j["readable_frames"].as_u64().unwrap() > 0, "{j}");
    let coarse = dir.path().join("mosaic64.mp4");
    mosaic(&data, &coarse, 64);
    let (code, j) = audit(&orig, &coarse, dir.path(), &[]);
    assert_eq!(j["readable_frames"], 0, "{j}");
    assert_eq!(code, Some(0), "{j}");
}

/// The mouth's opening (inner lips' midpoints over the outer eye corners) of every `every`-th
/// frame of a video, measured as a per-frame dlib detection does: dlib's HOG detector searches the
/// whole frame afresh (no tracking) and the shape predictor fits in its box.
fn per_frame_mouth(video: &Path, every: u64) -> Vec<(u64, f64)> {
    let mut d = Decoder::open(&video.to_string_lossy(), None).unwrap();
    let mut t = Tracker::new(TrackerConfig {
        smoothing: None,
        ..Default::default()
    })
    .unwrap();
    let mut out = Vec::new();
    while let Some(f) = d.next_frame(None).unwrap() {
        if f.index % every != 0 {
            continue;
        }
        t.reset();
        let r = t.track(&f.image.y, f.image.width, f.image.height, 0.0);
        if let Some(p) = r.points68 {
            let dist = |a: usize, b: usize| (p[a][0] - p[b][0]).hypot(p[a][1] - p[b][1]);
            out.push((f.index, dist(62, 66) / dist(36, 45)));
        }
    }
    out
}

/// The correlation of the mouth's opening of two videos, per-frame dlib on both.
fn per_frame_mouth_correlation(orig: &Path, out: &Path, every: u64) -> f64 {
    let (a, b) = (per_frame_mouth(orig, every), per_frame_mouth(out, every));
    let (x, y): (Vec<f64>, Vec<f64>) = a
        .iter()
        .filter_map(|(f, v)| b.iter().find(|(g, _)| g == f).map(|(_, w)| (*v, *w)))
        .unzip();
    fat::audit::motion::pearson(&x, &y).unwrap()
}

/// The first 2 s of clip `name` and fat's output of it (London 001 as the target, faces tracked).
fn deidentified(dir: &Path, data: &Path, name: &str) -> (PathBuf, PathBuf) {
    let orig = dir.join(format!("{name}.mp4"));
    encode(&data.join(format!("obama/{name}.mp4")), &orig, "null", "2");
    let london = data.join("london");
    let target = make_named_target(
        dir,
        "t001",
        &london.join("001_neutral.jpg"),
        &london.join("001_neutral.pts"),
    );
    let out = dir.join(format!("{name}.deid.mp4"));
    run_ok(
        fat()
            .arg("deidentify")
            .arg(&orig)
            .arg("--target")
            .arg(&target)
            .arg("-o")
            .arg(&out)
            .arg("--no-lookalike-check"),
    );
    (orig, out)
}

fn audit_mouth(orig: &Path, out: &Path) -> f64 {
    let c = fat::audit::AuditConfig::new(
        orig.to_string_lossy().into_owned(),
        out.to_string_lossy().into_owned(),
    );
    let a = fat::audit::run(&c).unwrap();
    a.report.motion_correlation.mouth_open.unwrap()
}

/// The audit's mouth correlation against a per-frame dlib detection on both videos.
#[test]
#[ignore = "prints figures only (minutes: three clips, de-identified and audited); left a test because it runs the fat binary, which an example cannot"]
fn measure_audit_mouth_against_per_frame_dlib() {
    let test = "measure_audit_mouth";
    let Some(data) = data(test) else { return };
    if !face_model(test) {
        return;
    }
    let dir = tmp();
    for name in ["s01", "s03", "s05"] {
        let (orig, out) = deidentified(dir.path(), &data, name);
        let reference = per_frame_mouth_correlation(&orig, &out, 3);
        let audit = audit_mouth(&orig, &out);
        println!("{name}: per-frame dlib {reference:.3}; audit {audit:.3}");
    }
}

#[test]
fn the_audit_reads_the_mouth_as_a_per_frame_dlib_detection_does() {
    let test = "audit_mouth_per_frame";
    let Some(data) = data(test) else { return };
    if !face_model(test) {
        return;
    }
    let dir = tmp();
    let (orig, out) = deidentified(dir.path(), &data, "s01");
    let reference = per_frame_mouth_correlation(&orig, &out, 3);
    let (code, j) = audit(&orig, &out, dir.path(), &[]);
    let audit = j["motion_correlation"]["mouth_open"].as_f64().unwrap();
    assert!(
        (audit - reference).abs() <= 0.05,
        "audit {audit:.3}, per-frame dlib {reference:.3}: {j}"
    );
    assert_eq!(code, Some(0), "fat's output passes: {j}");
}
