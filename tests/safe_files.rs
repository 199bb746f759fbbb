//! Files are safe: outputs that are not regular files are written in place, no command writes over
//! an input, interrupted and killed runs leave nothing that looks complete, and a result that is not
//! what was asked for warns (`--strict`: exit 1).

mod common;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use common::*;

fn hidden(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect()
}

fn setup() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let target = sample_target(dir.path());
    (dir, target)
}

fn clip() -> PathBuf {
    samples().join("clip.mp4")
}

fn csv() -> PathBuf {
    samples().join("clip.csv")
}

/// `fat deidentify` without `--quiet`, so that warnings reach stderr.
fn loud(input: impl AsRef<std::ffi::OsStr>, target: &Path, out: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_fat"));
    c.arg("deidentify")
        .arg(input)
        .arg("--landmarks")
        .arg(csv())
        .arg("--target")
        .arg(target)
        // The sample's source and target are one person to dlib's recognizer (both synthetic).
        .arg("--no-lookalike-check");
    c.arg("-o").arg(out);
    c
}

fn signal(pid: u32, sig: &str) {
    let ok = Command::new("kill").arg(sig).arg(pid.to_string()).status();
    assert!(ok.unwrap().success());
}

#[test]
fn devices_and_fifos_are_written_in_place_never_replaced() {
    let (dir, target) = setup();
    run_ok(deidentify(clip(), &csv(), &target, Path::new("/dev/null")).args(["-f", "matroska"]));
    use std::os::unix::fs::FileTypeExt;
    assert!(std::fs::metadata("/dev/null")
        .unwrap()
        .file_type()
        .is_char_device());
    // /dev/full: the write fails, and says so (no exit 0).
    let e =
        run_err(deidentify(clip(), &csv(), &target, Path::new("/dev/full")).args(["-f", "mp4"]));
    assert!(e.contains("No space left"), "{e}");

    let fifo = dir.path().join("out.mp4");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: a valid path; mkfifo only creates the node.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    let reader = {
        let fifo = fifo.clone();
        std::thread::spawn(move || std::fs::read(fifo).unwrap())
    };
    run_ok(deidentify(clip(), &csv(), &target, &fifo));
    let got = dir.path().join("got.mp4");
    std::fs::write(&got, reader.join().unwrap()).unwrap();
    assert_eq!(
        decode_all(&got).frames.len(),
        90,
        "the FIFO's reader gets the whole video"
    );
    assert!(std::fs::metadata(&fifo).unwrap().file_type().is_fifo());
    assert!(hidden(dir.path()).is_empty(), "{:?}", hidden(dir.path()));
}

#[test]
fn no_command_writes_over_its_input() {
    let (dir, target) = setup();
    let d = dir.path();
    let photo = d.join("photo.png");
    std::fs::copy(samples().join("target.png"), &photo).unwrap();
    let video = d.join("in.mp4");
    std::fs::copy(clip(), &video).unwrap();
    let link = d.join("link.mp4");
    std::os::unix::fs::symlink(&video, &link).unwrap();
    let hard = d.join("hard.mp4");
    std::fs::hard_link(&video, &hard).unwrap();
    let before = (
        std::fs::read(&photo).unwrap(),
        std::fs::read(&video).unwrap(),
    );

    let e = run_err(
        fat()
            .args(["target", "--image"])
            .arg(&photo)
            .arg("--landmarks")
            .arg(samples().join("target.pts"))
            .arg("-o")
            .arg(&photo),
    );
    assert!(
        e.contains("is the input") && e.contains("never overwritten"),
        "{e}"
    );
    for out in [&video, &link, &hard] {
        let e = run_err(fat().arg("landmarks").arg(&video).arg("-o").arg(out));
        assert!(e.contains("is the input"), "{}: {e}", out.display());
        let e = run_err(deidentify(&video, &csv(), &target, out));
        assert!(e.contains("is the input"), "{}: {e}", out.display());
    }
    let e = run_err(
        deidentify(&video, &csv(), &target, &d.join("o.mp4"))
            .arg("--report")
            .arg(csv()),
    );
    assert!(e.contains("--report") && e.contains("is the input"), "{e}");
    let e = run_err(
        deidentify(&video, &csv(), &target, &d.join("o.mp4"))
            .arg("--frames-log")
            .arg(d.join("o.mp4")),
    );
    assert!(e.contains("same file"), "{e}");
    let e = run_err(
        fat()
            .args(["live", "--no-window", "--max-frames", "5", "-i"])
            .arg(&video)
            .arg("--record")
            .arg(&link),
    );
    assert!(e.contains("--record") && e.contains("is the input"), "{e}");
    assert_eq!(
        (
            std::fs::read(&photo).unwrap(),
            std::fs::read(&video).unwrap()
        ),
        before
    );
}

#[test]
fn output_paths_are_checked_before_the_work() {
    let (dir, target) = setup();
    let d = dir.path();
    let started = std::time::Instant::now();
    for (flag, path) in [
        ("--report", d.join("missing/r.json")),
        ("--frames-log", d.join("missing/f.csv")),
        ("--side-by-side", d.join("missing/s.png")),
    ] {
        let e = run_err(
            deidentify(clip(), &csv(), &target, &d.join("o.mp4"))
                .arg(flag)
                .arg(&path),
        );
        assert!(
            e.contains(flag) && e.contains("does not exist") && e.contains("mkdir"),
            "{e}"
        );
    }
    let e = run_err(deidentify(clip(), &csv(), &target, d));
    assert!(e.contains("is a folder"), "{e}");
    let e = run_err(
        fat()
            .args(["bench", "--frames", "5", "--json"])
            .arg(d.join("missing/b.json")),
    );
    assert!(e.contains("--json") && e.contains("does not exist"), "{e}");
    assert!(
        !d.join("o.mp4").exists() && hidden(d).is_empty(),
        "{:?}",
        hidden(d)
    );
    // Refused at once, not after de-identifying (the clip takes seconds through the pipeline).
    assert!(started.elapsed() < Duration::from_secs(10));
}

#[test]
fn a_second_ctrl_c_removes_the_unfinished_output() {
    let (dir, target) = setup();
    let bytes = {
        let mkv = dir.path().join("clip.mkv");
        run_ok(deidentify(clip(), &csv(), &target, &mkv));
        std::fs::read(&mkv).unwrap()
    };
    let out = dir.path().join("out.mp4");
    let mut child = deidentify("-", &csv(), &target, &out)
        .stdin(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    stdin.write_all(&bytes[..bytes.len() / 2]).unwrap();
    stdin.flush().unwrap();
    wait_for_partial(dir.path(), 1, Duration::from_millis(1000));
    assert_eq!(
        hidden(dir.path()).len(),
        1,
        "the partial output exists while it works"
    );
    signal(child.id(), "-INT");
    std::thread::sleep(Duration::from_millis(200));
    signal(child.id(), "-INT");
    let result = child.wait_with_output().unwrap();
    drop(stdin);
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert_eq!(result.status.code(), Some(130), "{stderr}");
    assert!(stderr.contains("removed"), "{stderr}");
    assert!(!out.exists());
    assert!(hidden(dir.path()).is_empty(), "{:?}", hidden(dir.path()));
}

/// Ctrl-C while the tracker's first pass reads a long clip: tracking stops, and the second pass
/// writes only the first frames (each de-identified) instead of everything tracked.
#[test]
fn a_ctrl_c_while_tracking_stops_at_once_and_writes_the_first_frames() {
    if !ffmpeg_cli("a_ctrl_c_while_tracking_stops_at_once_and_writes_the_first_frames") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    // 40 times the sample: 3,600 frames, far more than the first pass tracks before the signal.
    let long = dir.path().join("long.mp4");
    ffmpeg(&[
        "-stream_loop".as_ref(),
        "39".as_ref(),
        "-i".as_ref(),
        clip().as_os_str(),
        "-c".as_ref(),
        "copy".as_ref(),
        long.as_os_str(),
    ]);
    let (out, report) = (dir.path().join("out.mp4"), dir.path().join("r.json"));
    let child = fat()
        .arg("deidentify")
        .arg(&long)
        .arg("-o")
        .arg(&out)
        .arg("--report")
        .arg(&report)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(4));
    // Still in the first pass: the output is opened only for the second.
    assert!(
        hidden(dir.path()).is_empty(),
        "the first pass ended within 4 s: {:?}",
        hidden(dir.path())
    );
    signal(child.id(), "-INT");
    let result = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert_eq!(result.status.code(), Some(130), "{stderr}");
    let json = read_json(&report);
    assert_eq!(json["interrupted"], true, "{json}");
    let tracked = json["first_pass"]["frames"].as_u64().unwrap();
    let written = json["frames"].as_u64().unwrap();
    // The first ten frames are written (then the run ends), not all that was tracked.
    assert!(
        written == 10 && tracked > 10 && tracked < 3600,
        "{written} frames written of {tracked} tracked: {json}"
    );
    assert_eq!(decode_all(&out).frames.len() as u64, written);
    assert!(
        stderr.contains(&format!("holds the first {written} frames")),
        "{stderr}"
    );
}

/// Waits (up to a minute: the machine may be busy) until the hidden partial output in `dir` holds
/// `bytes`, then for `then` more.
fn wait_for_partial(dir: &Path, bytes: u64, then: Duration) {
    let start = std::time::Instant::now();
    while start.elapsed() < Duration::from_secs(60) {
        let big = hidden(dir)
            .iter()
            .any(|n| std::fs::metadata(dir.join(n)).is_ok_and(|m| m.len() >= bytes));
        if big {
            std::thread::sleep(then);
            return;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    panic!(
        "no partial output of {bytes} bytes in {} after a minute",
        dir.display()
    );
}

fn live_record(out: &Path, seconds: &str) -> Command {
    let mut c = fat();
    c.args([
        "live",
        "--no-window",
        "-i",
        "lavfi:testsrc2=size=320x240:rate=30",
        "--duration",
    ])
    .arg(seconds)
    .arg("--record")
    .arg(out);
    c
}

#[test]
fn a_killed_recording_leaves_nothing_under_its_name_and_its_partial_file_plays() {
    let dir = tempfile::tempdir().unwrap();
    for ext in ["mp4", "mkv"] {
        let out = dir.path().join(format!("rec.{ext}"));
        let mut child = live_record(&out, "30")
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        wait_for_partial(dir.path(), 30_000, Duration::from_millis(1500));
        child.kill().unwrap();
        child.wait().unwrap();
        assert!(!out.exists(), "nothing under the final name");
        let left = hidden(dir.path());
        assert_eq!(left.len(), 1, "{left:?}");
        let partial = dir.path().join(&left[0]);
        let frames = decode_all(&partial).frames.len();
        assert!(
            frames >= 30,
            "{ext}: the killed recording plays {frames} frames"
        );
        // The next run names the leftover.
        let mut next = live_record(&out, "0.3");
        next.env("FAT_LOG", "fat=warn");
        let next = next.output().unwrap();
        let stderr = String::from_utf8_lossy(&next.stderr);
        assert!(
            stderr.contains(&left[0]) && stderr.contains("killed"),
            "{stderr}"
        );
        std::fs::remove_file(&partial).unwrap();
        assert!(decode_all(&out).frames.len() >= 3);
    }
}

#[test]
fn live_exits_130_on_ctrl_c_with_a_complete_recording() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rec.mp4");
    let child = live_record(&out, "30")
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for_partial(dir.path(), 30_000, Duration::from_millis(500));
    signal(child.id(), "-INT");
    let result = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert_eq!(result.status.code(), Some(130), "{stderr}");
    assert!(decode_all(&out).frames.len() >= 15, "{stderr}");
    assert!(hidden(dir.path()).is_empty());
}

#[test]
fn a_truncated_stream_and_surplus_landmark_rows_warn_and_strict_fails() {
    let (dir, target) = setup();
    let mkv = dir.path().join("clip.mkv");
    run_ok(deidentify(clip(), &csv(), &target, &mkv));
    let bytes = std::fs::read(&mkv).unwrap();
    let run_stdin = |strict: bool| {
        let mut c = loud("-", &target, &dir.path().join("cut.mp4"));
        if strict {
            c.arg("--strict");
        }
        let mut child = c
            .stdin(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut stdin = child.stdin.take().unwrap();
        // Cut inside a cluster: the stream is not a whole video.
        let _ = stdin.write_all(&bytes[..bytes.len() * 3 / 5]);
        drop(stdin);
        child.wait_with_output().unwrap()
    };
    let lenient = run_stdin(false);
    let stderr = String::from_utf8_lossy(&lenient.stderr);
    assert!(lenient.status.success(), "{stderr}");
    assert!(stderr.contains("ended early"), "{stderr}");
    // Not a terminal: no colour codes in the log lines.
    assert!(!stderr.contains('\u{1b}'), "{stderr:?}");
    let strict = run_stdin(true);
    let stderr = String::from_utf8_lossy(&strict.stderr);
    assert_eq!(strict.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("--strict") && stderr.contains("ended early"),
        "{stderr}"
    );
    // The same cut as a file, tracked (read twice: the first pass, then the second): one warning.
    let cut = dir.path().join("cut.mkv");
    std::fs::write(&cut, &bytes[..bytes.len() * 3 / 5]).unwrap();
    let report = dir.path().join("cut.json");
    run_ok(
        fat()
            .arg("deidentify")
            .arg(&cut)
            .args(["--verify-small-every", "0", "--report"])
            .arg(&report)
            .arg("-o")
            .arg(dir.path().join("cut.mp4")),
    );
    let json = read_json(&report);
    let cut_warnings = json["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|w| w.as_str().unwrap().contains("ended early"))
        .count();
    assert_eq!(cut_warnings, 1, "{json}");
    assert!(json["first_pass"]["frames"].as_u64().is_some(), "{json}");

    // The first 45 frames of the clip, with the whole clip's 90 landmark rows.
    let short = dir.path().join("short.mp4");
    if !ffmpeg_cli("a_truncated_stream_and_surplus_landmark_rows_warn_and_strict_fails") {
        return;
    }
    // A failure of ffmpeg itself fails the test (only a missing ffmpeg skips).
    ffmpeg(&[
        "-i".as_ref(),
        clip().as_os_str(),
        "-frames:v".as_ref(),
        "45".as_ref(),
        "-c:v".as_ref(),
        "libx264".as_ref(),
        "-preset".as_ref(),
        "ultrafast".as_ref(),
        short.as_os_str(),
    ]);
    let report = dir.path().join("r.json");
    let out = run_ok(
        loud(&short, &target, &dir.path().join("o.mp4"))
            .arg("--report")
            .arg(&report),
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("rows up to frame 90") && stderr.contains("45 frames"),
        "{stderr}"
    );
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    assert!(
        json["warnings"][0]
            .as_str()
            .unwrap()
            .contains("rows up to frame 90"),
        "{json}"
    );
    let e = run_err(
        deidentify(&short, &csv(), &target, &dir.path().join("o.mp4"))
            .args(["--strict", "--no-lookalike-check"]),
    );
    assert!(e.contains("--strict"), "{e}");
    // The complete clip and its own rows: no warning, and --strict passes.
    run_ok(
        deidentify(clip(), &csv(), &target, &dir.path().join("o.mp4"))
            .args(["--strict", "--no-lookalike-check"]),
    );
}

#[test]
fn messages_name_the_problem_and_the_fix() {
    let (dir, target) = setup();
    let d = dir.path();
    let e = run_err(
        deidentify(clip(), &csv(), &target, &d.join("o.mp4")).args(["--neutral-frame", "91"]),
    );
    assert!(
        e.contains("--neutral-frame 91") && e.contains("frames 1 to 90"),
        "{e}"
    );
    let e = run_err(deidentify(clip(), &csv(), &target, &d.join("o.mkv")).args(["--codec", "png"]));
    assert!(
        e.contains("4:2:0") && !e.contains("crf") && !e.contains("partial"),
        "{e}"
    );
    run_ok(deidentify(clip(), &csv(), &target, &d.join("o.mkv")).args(["--codec", "mjpeg"]));
    assert_eq!(decode_all(&d.join("o.mkv")).frames.len(), 90);
    let e = run_err(fat().args(["bench", "--frames", "0"]));
    assert!(e.contains("--frames 0") && !e.contains(".csv"), "{e}");
    let e = run_err(deidentify(clip(), &csv(), &target, Path::new("/dev/null")));
    assert!(e.contains("-f, --format"), "{e}");
}
