//! The default run, `fat deidentify VIDEO -o OUT` with no other flag: every face gets a built-in
//! target (a face average, nobody's face) chosen per person by the face recognizer, of the person's
//! apparent sex, two people two different targets, and the output passes `fat audit`. On real faces
//! composed from `../shared/data` (skipped without it, failing under `FAT_REQUIRE_ALL=1`).

mod common;

use std::collections::BTreeMap;
use std::ffi::OsStr;
use std::path::{Path, PathBuf};

use common::{fat, ffmpeg, ffmpeg_cli, run_err, run_ok, shared_data, skip};

/// The built-in targets (`builtin:NAME`) and their sexes, from `fat targets --json`; empty when the
/// build ships none (`fat targets` then fails).
fn pool_sexes() -> BTreeMap<String, String> {
    let out = fat()
        .args(["targets", "--json"])
        .output()
        .expect("running fat");
    if !out.status.success() {
        return BTreeMap::new();
    }
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("fat targets --json");
    v.as_array()
        .expect("a list of targets")
        .iter()
        .map(|t| {
            (
                format!("builtin:{}", t["name"].as_str().unwrap()),
                t["sex"].as_str().unwrap().to_string(),
            )
        })
        .collect()
}

/// Checks that this build ships built-in targets (`builtin/targets/`, embedded at compile time):
/// without them the default obscures every face, which is a broken build, not a reason to skip.
fn has_pool(test: &str) -> bool {
    assert!(
        !pool_sexes().is_empty(),
        "{test}: this build ships no built-in targets (builtin/targets/ is empty)"
    );
    true
}

/// `fat --quiet deidentify VIDEO [--landmarks L] FLAGS... -o OUT [--report R]`.
fn deid(
    video: &Path,
    landmarks: Option<&Path>,
    flags: &[&str],
    out: &Path,
    report: Option<&Path>,
) -> std::process::Command {
    deid_on(fat(), video, landmarks, flags, out, report)
}

/// The same on the command `c` (`fat` with or without global flags).
fn deid_on(
    mut c: std::process::Command,
    video: &Path,
    landmarks: Option<&Path>,
    flags: &[&str],
    out: &Path,
    report: Option<&Path>,
) -> std::process::Command {
    c.arg("deidentify").arg(video);
    if let Some(l) = landmarks {
        c.arg("--landmarks").arg(l);
    }
    c.args(flags).arg("-o").arg(out);
    if let Some(r) = report {
        c.arg("--report").arg(r);
    }
    c
}

fn read_json(p: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap()
}

/// Whether the recognizer and the detector models are there (else the test skips, or fails in CI).
fn models(test: &str) -> bool {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("models");
    let ok = dir
        .join("dlib_face_recognition_resnet_model_v1.dat")
        .is_file()
        && dir.join("centerface.onnx").is_file();
    if !ok {
        skip(&format!(
            "{test}: skipped: models/ lacks the face recognizer or CenterFace (`make deps`)"
        ));
    }
    ok
}

/// A man (Obama, s01, left) and a woman (a London photo, right) side by side, 2 s of 1280x720.
fn two_people(dir: &Path, data: &Path) -> PathBuf {
    let out = dir.join("two.mp4");
    let s01 = data.join("obama/s01.mp4");
    let woman = data.join("london/002_neutral.jpg");
    ffmpeg(&[
        OsStr::new("-i"),
        s01.as_os_str(),
        OsStr::new("-loop"),
        OsStr::new("1"),
        OsStr::new("-framerate"),
        OsStr::new("30000/1001"),
        OsStr::new("-t"),
        OsStr::new("2.2"),
        OsStr::new("-i"),
        woman.as_os_str(),
        OsStr::new("-filter_complex"),
        OsStr::new(
            "[0:v]crop=720:720:280:0,scale=640:640,pad=640:720:0:40[a];\
             [1:v]scale=560:560,pad=640:720:40:80,fps=30000/1001[b];\
             [a][b]hstack=shortest=1,format=yuv420p[v]",
        ),
        OsStr::new("-map"),
        OsStr::new("[v]"),
        OsStr::new("-frames:v"),
        OsStr::new("60"),
        OsStr::new("-c:v"),
        OsStr::new("libx264"),
        OsStr::new("-preset"),
        OsStr::new("veryfast"),
        OsStr::new("-crf"),
        OsStr::new("18"),
        out.as_os_str(),
    ]);
    out
}

/// The x centre of each face id's boxes in a frames log.
fn face_centres(log: &Path) -> BTreeMap<String, f64> {
    let text = std::fs::read_to_string(log).unwrap();
    let mut sums: BTreeMap<String, (f64, f64)> = BTreeMap::new();
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let (Ok(x0), Ok(x1)) = (f[4].parse::<f64>(), f[6].parse::<f64>()) else {
            continue;
        };
        if f[2].is_empty() {
            continue;
        }
        let e = sums.entry(f[2].to_string()).or_default();
        e.0 += (x0 + x1) / 2.0;
        e.1 += 1.0;
    }
    sums.into_iter().map(|(k, (s, n))| (k, s / n)).collect()
}

#[test]
fn the_default_replaces_a_man_and_a_woman_with_two_builtin_targets_of_their_sex() {
    let test = "the_default_replaces_a_man_and_a_woman_with_two_builtin_targets_of_their_sex";
    let Some(data) = shared_data(test) else {
        return;
    };
    if !ffmpeg_cli(test) || !models(test) || !has_pool(test) {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let video = two_people(dir.path(), &data);
    let (out, report, log) = (
        dir.path().join("out.mp4"),
        dir.path().join("r.json"),
        dir.path().join("log.csv"),
    );
    // No flag but input and output (and the files to look at).
    run_ok(
        fat()
            .arg("deidentify")
            .arg(&video)
            .arg("-o")
            .arg(&out)
            .arg("--report")
            .arg(&report)
            .arg("--frames-log")
            .arg(&log),
    );
    let r = read_json(&report);
    let frames = r["frames"].as_u64().unwrap();
    assert_eq!(frames, 60, "{r}");
    let faces = r["faces"].as_object().unwrap();
    assert_eq!(faces.len(), 2, "two people, two faces: {r}");
    for (id, c) in faces {
        let replaced = c["replaced"].as_u64().unwrap();
        assert!(
            replaced + c["held"].as_u64().unwrap() >= frames - 2 && replaced >= frames - 6,
            "face {id} is not replaced in every frame: {c}"
        );
    }
    let targets = r["targets"].as_object().unwrap();
    assert_eq!(targets.len(), 2, "{r}");
    let names: Vec<&str> = targets
        .values()
        .map(|t| t["name"].as_str().unwrap())
        .collect();
    assert_ne!(names[0], names[1], "two people got one target: {r}");
    let sexes = pool_sexes();
    let centres = face_centres(&log);
    for (id, t) in targets {
        let name = t["name"].as_str().unwrap();
        assert!(name.starts_with("builtin:"), "{name}");
        assert_eq!(t["builtin"].as_bool(), Some(true));
        let distance = t["distance"].as_f64().expect("chosen by the recognizer");
        assert!(distance > 0.6, "face {id}: its target is {distance} away");
        // The woman is on the right half.
        let woman = centres[id] > 640.0;
        let want = if woman { "female" } else { "male" };
        assert_eq!(
            sexes[name], want,
            "face {id} (at x {:.0}) got {name}, a {} target",
            centres[id], sexes[name]
        );
        assert_eq!(t["apparent_sex"].as_str(), Some(want), "{t}");
    }
    // The summary names them too, and the audit passes the output.
    run_ok(fat().arg("audit").arg(&video).arg(&out));
}

#[test]
fn the_default_on_a_landmark_file_replaces_every_frame_and_obscure_all_keeps_the_old_behaviour() {
    let test = "the_default_on_a_landmark_file_replaces_every_frame_and_obscure_all_keeps_the_old_behaviour";
    let Some(data) = shared_data(test) else {
        return;
    };
    if !models(test) || !has_pool(test) {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    // s02: its first frame alone makes the apparent-sex classifier say female (every later frame
    // says male); the choice reads the face's first frames ahead of the run and takes their mean.
    let (video, csv) = (
        data.join("obama/s02.mp4"),
        data.join("obama/s02.openface.csv"),
    );
    let (out, report) = (dir.path().join("out.mp4"), dir.path().join("r.json"));
    let stderr = run_ok(deid(&video, Some(&csv), &[], &out, Some(&report))).stderr;
    let r = read_json(&report);
    let frames = r["frames"].as_u64().unwrap();
    assert_eq!(r["replaced"].as_u64(), Some(frames), "{r}");
    let t = &r["targets"]["0"];
    let name = t["name"].as_str().unwrap();
    assert_eq!(pool_sexes()[name], "male", "{r}");
    assert_ne!(
        r["method"].as_str(),
        Some("direct"),
        "the shipped model: {r}"
    );
    let summary = String::from_utf8_lossy(&stderr);
    assert!(summary.contains(&format!("face 0 ({name})")), "{summary}");

    // The same with a female target asked for.
    run_ok(deid(
        &video,
        Some(&csv),
        &["--target-sex", "female"],
        &out,
        Some(&report),
    ));
    let name = read_json(&report)["targets"]["0"]["name"]
        .as_str()
        .unwrap()
        .to_string();
    assert_eq!(pool_sexes()[&name], "female");

    // --obscure-all: no target, every face obscured.
    run_ok(deid(
        &video,
        Some(&csv),
        &["--obscure-all"],
        &out,
        Some(&report),
    ));
    let r = read_json(&report);
    assert_eq!(r["obscured"].as_u64(), Some(frames), "{r}");
    assert!(r["targets"].as_object().unwrap().is_empty(), "{r}");
}

#[test]
fn builtin_targets_by_name_and_flag_errors() {
    if !has_pool("builtin_targets_by_name_and_flag_errors") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let samples = common::samples();
    let out = dir.path().join("o.mp4");
    let sexes = pool_sexes();
    let first = sexes.keys().next().expect("a built-in target").clone();
    let report = dir.path().join("r.json");
    let (clip, csv) = (samples.join("clip.mp4"), samples.join("clip.csv"));
    run_ok(deid(
        &clip,
        Some(&csv),
        &["--target", &first],
        &out,
        Some(&report),
    ));
    let r = read_json(&report);
    assert_eq!(r["targets"]["0"]["name"].as_str(), Some(first.as_str()));
    assert!(r["targets"]["0"]["distance"].is_null(), "named, not chosen");
    let e = run_err(deid(
        &clip,
        None,
        &["--target", "builtin:nobody-of-that-name"],
        &out,
        None,
    ));
    assert!(
        e.contains("nobody-of-that-name") && e.contains("fat targets"),
        "{e}"
    );
    let e = run_err(deid(
        &clip,
        None,
        &["--target", &first, "--target-sex", "male"],
        &out,
        None,
    ));
    assert!(e.contains("--target-sex"), "{e}");
}

/// The apparent sex is judged on the face's first frames, not its first alone: on `obama/s02` the
/// first frame makes the classifier say female (and the choice was once `builtin:bea`), every later
/// one male. The tracked path's first pass gathers the frames.
#[test]
fn the_apparent_sex_of_a_tracked_face_is_judged_on_its_first_frames() {
    let test = "the_apparent_sex_of_a_tracked_face_is_judged_on_its_first_frames";
    let Some(data) = shared_data(test) else {
        return;
    };
    if !models(test) || !has_pool(test) {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (out, report) = (dir.path().join("out.mp4"), dir.path().join("r.json"));
    run_ok(deid(
        &data.join("obama/s02.mp4"),
        None,
        &[],
        &out,
        Some(&report),
    ));
    let r = read_json(&report);
    assert_eq!(r["targets"]["0"]["apparent_sex"], "male", "{r}");
}
