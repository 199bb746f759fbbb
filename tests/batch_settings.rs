//! Batch mode's "done" held to what made the outputs (issue 22, item 2): a second batch with other
//! settings on a folder where one is at work refuses before any work, naming the first; two with
//! the same settings share the work, each video de-identified once; `--verify-inputs` redoes an
//! input changed in place with its size and modification time kept, which is "already done"
//! without it. The reasons of a record made by another fat, with other settings or in the old
//! format are unit tests (`src/batch/record.rs`), as are the registrations' rules
//! (`src/batch/runs.rs`).

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant, SystemTime};

use common::{decode_all, fat, put_sample, read_json, run_ok, sample_target, BATCH_LEAN};
use serde_json::Value;

const RELS: [&str; 3] = ["a.mp4", "x/b.mp4", "x/y/c.mkv"];

/// A folder `in/` with three videos, and the sample target.
fn setup() -> (tempfile::TempDir, PathBuf, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in");
    for rel in RELS {
        put_sample(&input, rel);
    }
    let target = sample_target(dir.path());
    (dir, input, target)
}

/// `fat deidentify INPUT --target T -o OUT/ --landmarks-suffix .csv` (and the lean flags).
fn batch(input: &Path, out: &Path, target: &Path) -> Command {
    let mut c = fat();
    c.arg("deidentify").arg(input).arg("--target").arg(target);
    c.arg("-o")
        .arg(format!("{}/", out.display()))
        .args(["--landmarks-suffix", ".csv"])
        .args(BATCH_LEAN);
    c
}

fn spawn(c: &mut Command) -> Child {
    c.stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Waits until a batch is at work on `out`: registered (`.fat-batch/runs/*.json`), its manifest
/// written.
fn wait_until_at_work(out: &Path) {
    let runs = out.join(".fat-batch/runs");
    let start = Instant::now();
    loop {
        let registered = std::fs::read_dir(&runs).into_iter().flatten().any(|e| {
            let name = e.map(|e| e.file_name().to_string_lossy().into_owned());
            name.is_ok_and(|n| n.ends_with(".json") && !n.starts_with('.'))
        });
        if registered && out.join(".fat-batch/manifest.json").exists() {
            return;
        }
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "no batch registered on {}",
            out.display()
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn finish_ok(child: Child) -> String {
    let o = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{:?}: {stderr}", o.status);
    stderr
}

fn count(v: &Value, key: &str) -> u64 {
    v[key].as_u64().unwrap_or_else(|| panic!("{key} in {v}"))
}

fn record(out: &Path, rel: &str) -> Value {
    read_json(&out.join(format!(".fat-batch/done/{rel}.json")))
}

/// The luma of frame 45 in the face's box: the target shows there.
fn face_of(video: &Path) -> (fat::frame::Yuv420, (usize, usize, usize, usize)) {
    let frame = decode_all(video).frames.swap_remove(45).1;
    let track = fat::landmarks::LandmarkTrack::load(&common::samples().join("clip.csv")).unwrap();
    let bbox = common::face_box(&track, 45, 1.0, frame.width, frame.height);
    (frame, bbox)
}

fn face_diff(a: &Path, b: &Path) -> f64 {
    let ((fa, (x0, y0, x1, y1)), (fb, _)) = (face_of(a), face_of(b));
    common::mean_abs_diff_in(&fa, &fb, x0, y0, x1, y1)
}

#[test]
fn a_second_batch_with_other_settings_refuses_before_any_work() {
    let (dir, input, t1) = setup();
    let synth = dir.path().join("synth");
    run_ok(
        fat()
            .args(["synth", "--seed", "5", "--frames", "2", "--sample"])
            .arg(&synth),
    );
    let t2 = common::make_named_target(
        dir.path(),
        "t2",
        &synth.join("target.png"),
        &synth.join("target.pts"),
    );
    let out = dir.path().join("out");
    let report = dir.path().join("first.json");
    let first = spawn(batch(&input, &out, &t1).arg("--report").arg(&report));
    wait_until_at_work(&out);
    let manifest = std::fs::read(out.join(".fat-batch/manifest.json")).unwrap();

    let second = batch(&input, &out, &t2).output().unwrap();
    let e = String::from_utf8_lossy(&second.stderr);
    assert_eq!(second.status.code(), Some(1), "{e}");
    let host = fat::batch::hostname();
    for part in [
        format!("on host {host} (pid {})", first.id()),
        "other targets (here: t2.fatt; there: target.fatt)".into(),
        "Nothing was started".into(),
        "another output folder".into(),
    ] {
        assert!(e.contains(&part), "{part:?} in {e}");
    }
    assert_eq!(
        std::fs::read(out.join(".fat-batch/manifest.json")).unwrap(),
        manifest,
        "the first batch's manifest is left as it was"
    );
    finish_ok(first);
    assert_eq!(count(&read_json(&report)["run"], "processed"), 3);
    let t1 = std::fs::canonicalize(&t1).unwrap();
    for rel in RELS {
        let names = &record(&out, rel)["settings"]["target_names"];
        assert_eq!(names, &serde_json::json!([t1]), "{rel}");
        assert_eq!(decode_all(&out.join(rel)).frames.len(), 90, "{rel}");
    }
    // The same clip with the same target: the three look alike.
    for rel in &RELS[1..] {
        let d = face_diff(&out.join("a.mp4"), &out.join(rel));
        assert!(d < 0.5, "{rel}: {d}");
    }

    // Once the first has finished, the second goes on and redoes every video, saying why; its
    // outputs show its own target.
    let kept = dir.path().join("first_a.mp4");
    std::fs::copy(out.join("a.mp4"), &kept).unwrap();
    let report = dir.path().join("second.json");
    run_ok(batch(&input, &out, &t2).arg("--report").arg(&report));
    assert_eq!(count(&read_json(&report)["run"], "processed"), 3);
    let d = face_diff(&kept, &out.join("a.mp4"));
    assert!(d > 2.0, "the other target's output is {d} from the first's");
}

#[test]
fn two_batches_with_the_same_settings_share_the_work() {
    let (dir, input, target) = setup();
    let out = dir.path().join("out");
    let reports = [dir.path().join("a.json"), dir.path().join("b.json")];
    let a = spawn(
        batch(&input, &out, &target)
            .arg("--report")
            .arg(&reports[0]),
    );
    wait_until_at_work(&out);
    let b = spawn(
        batch(&input, &out, &target)
            .arg("--report")
            .arg(&reports[1]),
    );
    let logs = [finish_ok(a), finish_ok(b)];
    let runs: Vec<Value> = reports
        .iter()
        .map(|r| read_json(r)["run"].clone())
        .collect();
    let processed: u64 = runs.iter().map(|r| count(r, "processed")).sum();
    assert_eq!(
        processed, 3,
        "each video de-identified once: {runs:?} {logs:?}"
    );
    for r in &runs {
        let accounted = count(r, "processed") + count(r, "already_done") + count(r, "busy");
        assert_eq!(accounted, 3, "{r}");
    }
    for rel in RELS {
        assert_eq!(decode_all(&out.join(rel)).frames.len(), 90, "{rel}");
        assert!(record(&out, rel)["settings_hash"].is_string(), "{rel}");
    }
    assert!(
        !out.join(".fat-batch/runs")
            .read_dir()
            .unwrap()
            .any(|_| true),
        "both registrations removed"
    );
}

#[test]
fn verify_inputs_redoes_an_input_changed_in_place() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in");
    let video = put_sample(&input, "a.mp4");
    let target = sample_target(dir.path());
    let out = dir.path().join("out");
    let report = dir.path().join("r.json");
    let processed = |verify: bool| {
        let mut c = batch(&input, &out, &target);
        c.arg("--report").arg(&report);
        if verify {
            c.arg("--verify-inputs");
        }
        run_ok(c);
        count(&read_json(&report)["run"], "processed")
    };
    assert_eq!(processed(true), 1);
    let sha = record(&out, "a.mp4")["input"]["sha256"].clone();
    assert_eq!(sha.as_str().map(str::len), Some(64), "{sha}");

    // The container's tag of its muxer, changed in place: the same size and time, and the same
    // pictures (the redone video must still decode).
    let (size, mtime) = {
        let m = std::fs::metadata(&video).unwrap();
        (m.len(), m.modified().unwrap())
    };
    let mut bytes = std::fs::read(&video).unwrap();
    let at = bytes
        .windows(4)
        .position(|w| w == b"Lavf")
        .expect("a muxer tag");
    bytes[at..at + 4].copy_from_slice(b"LAVF");
    std::fs::write(&video, &bytes).unwrap();
    let f = std::fs::File::options().append(true).open(&video).unwrap();
    f.set_modified(mtime).unwrap();
    drop(f);
    let m = std::fs::metadata(&video).unwrap();
    assert_eq!((m.len(), m.modified().unwrap()), (size, mtime));
    assert_ne!(mtime, SystemTime::UNIX_EPOCH);

    assert_eq!(processed(false), 0, "by size and time it is already done");
    // Planned with the flag, the status says why it is to be redone.
    let mut plan = fat();
    plan.args(["batch", "plan"])
        .arg(&input)
        .arg("--target")
        .arg(&target);
    plan.arg("-o")
        .arg(&out)
        .args(["--landmarks-suffix", ".csv", "--verify-inputs"]);
    run_ok(plan.args(BATCH_LEAN));
    let o = run_ok(fat().args(["batch", "status"]).arg(&out));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("1 pending")
            && text.contains("--verify-inputs: its input changed (its content"),
        "{text}"
    );
    assert_eq!(processed(true), 1, "by content it is redone");
    assert_ne!(record(&out, "a.mp4")["input"]["sha256"], sha);
    assert_eq!(processed(true), 0);
}
