//! The real binary on the bundled samples: the demo's job end to end, pipes, and bad input.

mod common;

use common::*;

fn sample_target(dir: &std::path::Path) -> std::path::PathBuf {
    make_target(
        dir,
        &samples().join("target.png"),
        &samples().join("target.pts"),
    )
}

#[test]
fn deidentifies_the_sample_clip_keeping_frames_and_timestamps() {
    let dir = tempfile::tempdir().unwrap();
    let target = sample_target(dir.path());
    let out = dir.path().join("clip.deid.mp4");
    let report = dir.path().join("report.json");
    let sbs = dir.path().join("sbs.png");
    run_ok(
        deidentify(
            samples().join("clip.mp4"),
            &samples().join("clip.csv"),
            &target,
            &out,
        )
        .arg("--report")
        .arg(&report)
        .arg("--side-by-side")
        .arg(&sbs),
    );
    let input = decode_all(&samples().join("clip.mp4"));
    let output = decode_all(&out);
    assert_eq!(output.frames.len(), input.frames.len(), "frame count");
    let pts_in: Vec<_> = input.frames.iter().map(|f| f.0).collect();
    let pts_out: Vec<_> = output.frames.iter().map(|f| f.0).collect();
    // Same time base in mp4 → mp4, so the timestamps compare directly.
    assert_eq!(input.time_base, output.time_base);
    assert_eq!(pts_out, pts_in, "timestamps");
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    for key in ["frames", "replaced", "held", "obscured", "stages"] {
        assert!(json.get(key).is_some(), "report lacks {key}: {json}");
    }
    assert_eq!(json["frames"].as_u64(), Some(input.frames.len() as u64));
    assert_eq!(
        json["replaced"].as_u64(),
        Some(input.frames.len() as u64),
        "every sample frame has landmarks"
    );
    for stage in [
        "decode",
        "landmarks",
        "shape",
        "appearance",
        "composite",
        "encode",
    ] {
        for k in ["mean_ms", "p50_ms", "p99_ms"] {
            assert!(
                json["stages"][stage][k].is_number(),
                "report.stages.{stage}.{k}"
            );
        }
    }
    check_side_by_side(&sbs, &input, &output);
    // The face changed: the centre of the frame (where the sample face is) differs from the input,
    // while a corner (background) does not.
    let (a, b) = (&input.frames[10].1, &output.frames[10].1);
    let (w, h) = (a.width, a.height);
    let centre = mean_abs_diff_in(a, b, w * 2 / 5, h * 2 / 5, w * 3 / 5, h * 3 / 5);
    let corner = mean_abs_diff_in(a, b, 0, 0, w / 10, h / 10);
    assert!(
        centre > 3.0 * corner + 2.0,
        "face region barely changed: centre {centre:.2}, corner {corner:.2}"
    );
    // Nothing left behind but the outputs.
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert!(
        names
            .iter()
            .all(|n| !n.to_string_lossy().contains("partial")),
        "{names:?}"
    );
}

/// The side-by-side sheet (`write_side_by_side`): four rows, frames spread over the clip (for 90
/// frames 11, 33, 55 and 77), each source | output at the video's size (it is under 640 px wide)
/// with an 8-px white gutter. The left pane is the input frame, the right one the output frame, and
/// the two differ in the face but not in the background.
fn check_side_by_side(path: &std::path::Path, input: &Decoded, output: &Decoded) {
    let sheet = image::open(path).expect("side-by-side PNG").to_rgb8();
    let (w, h) = (
        input.frames[0].1.width as u32,
        input.frames[0].1.height as u32,
    );
    assert_eq!(sheet.dimensions(), (2 * w + 8, 4 * (h + 8)), "sheet size");
    let track = fat::landmarks::LandmarkTrack::load(&samples().join("clip.csv")).unwrap();
    let spec = fat::frame::ColorSpec::default();
    // Mean absolute RGB difference of a pane of the sheet and an image, over a box.
    let pane_diff = |px: u32, py: u32, img: &image::RgbImage, b: (usize, usize, usize, usize)| {
        let (mut sum, mut n) = (0.0, 0usize);
        for y in b.1 as u32..b.3 as u32 {
            for x in b.0 as u32..b.2 as u32 {
                let (p, q) = (sheet.get_pixel(px + x, py + y), img.get_pixel(x, y));
                sum += (0..3)
                    .map(|c| (p[c] as f64 - q[c] as f64).abs())
                    .sum::<f64>();
                n += 3;
            }
        }
        sum / n.max(1) as f64
    };
    for (row, frame) in [11usize, 33, 55, 77].into_iter().enumerate() {
        let y0 = row as u32 * (h + 8);
        let src = input.frames[frame].1.to_rgb(spec);
        let out = output.frames[frame].1.to_rgb(spec);
        let all = (0, 0, w as usize, h as usize);
        let face = face_box(&track, frame as u64, 1.0, w as usize, h as usize);
        let corner = (0, 0, w as usize / 8, h as usize / 8);
        // Each pane is its frame (the output pane from the frame before encoding: within its noise).
        let left = pane_diff(0, y0, &src, all);
        let right = pane_diff(w + 8, y0, &out, all);
        assert!(
            left < 1.5,
            "row {row}: the left pane is not input frame {frame} ({left:.2})"
        );
        assert!(
            right < 3.0,
            "row {row}: the right pane is not output frame {frame} ({right:.2})"
        );
        // Source and output panes: the face differs, the background does not.
        let face_diff = pane_diff(w + 8, y0, &src, face);
        let corner_diff = pane_diff(w + 8, y0, &src, corner);
        assert!(
            face_diff > 3.0 && corner_diff < 1.0,
            "row {row} (frame {frame}): source and output panes differ by {face_diff:.2} in the face \
             and {corner_diff:.2} in the corner"
        );
    }
    // The gutter between the panes is white.
    assert!((0..sheet.height()).all(|y| sheet.get_pixel(w + 3, y).0 == [255, 255, 255]));
}

#[test]
fn streams_from_stdin_to_stdout_in_matroska() {
    let dir = tempfile::tempdir().unwrap();
    let target = sample_target(dir.path());
    // First make a matroska copy of the sample (mp4 with the index at the end cannot be read from a pipe).
    let mkv = dir.path().join("clip.mkv");
    run_ok(deidentify(
        samples().join("clip.mp4"),
        &samples().join("clip.csv"),
        &target,
        &mkv,
    ));
    let stdin = std::fs::File::open(&mkv).unwrap();
    let out_path = dir.path().join("piped.mkv");
    let stdout = std::fs::File::create(&out_path).unwrap();
    let status = fat()
        .arg("deidentify")
        .arg("-")
        .arg("--landmarks")
        .arg(samples().join("clip.csv"))
        .arg("--target")
        .arg(&target)
        .args(["-o", "-", "-f", "matroska"])
        .stdin(stdin)
        .stdout(stdout)
        .status()
        .unwrap();
    assert!(status.success());
    let a = decode_all(&mkv);
    let b = decode_all(&out_path);
    assert_eq!(a.frames.len(), b.frames.len());
    assert_eq!(
        a.frames.iter().map(|f| f.0).collect::<Vec<_>>(),
        b.frames.iter().map(|f| f.0).collect::<Vec<_>>()
    );
}

#[test]
fn bad_input_gives_clear_errors_and_leaves_no_output() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let target = sample_target(d);
    let clip = samples().join("clip.mp4");
    let csv = samples().join("clip.csv");
    let deid = |input: &std::path::Path,
                lm: &std::path::Path,
                t: &std::path::Path,
                out: &std::path::Path| {
        let mut c = fat();
        c.arg("deidentify")
            .arg(input)
            .arg("--landmarks")
            .arg(lm)
            .arg("--target")
            .arg(t)
            .arg("-o")
            .arg(out);
        c
    };
    let out = d.join("out.mp4");

    let e = run_err(&mut deid(&clip, &d.join("nope.csv"), &target, &out));
    assert!(e.contains("nope.csv"), "{e}");

    // A landmark file with 66 x columns but the wrong row length.
    let bad_csv = d.join("bad.csv");
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    lines[3] = lines[3].rsplitn(3, ", ").nth(2).unwrap().to_string();
    std::fs::write(&bad_csv, lines.join("\n")).unwrap();
    let e = run_err(&mut deid(&clip, &bad_csv, &target, &out));
    assert!(e.contains("line 4"), "{e}");

    // A corrupt target file.
    let mut bytes = std::fs::read(&target).unwrap();
    let n = bytes.len();
    bytes[n / 2] ^= 0xff;
    let bad_target = d.join("bad.fatt");
    std::fs::write(&bad_target, &bytes).unwrap();
    let e = run_err(&mut deid(&clip, &csv, &bad_target, &out));
    assert!(e.contains("checksum") || e.contains("corrupt"), "{e}");

    // A truncated video.
    let vid = std::fs::read(&clip).unwrap();
    let trunc = d.join("trunc.mp4");
    std::fs::write(&trunc, &vid[..vid.len() / 3]).unwrap();
    let e = run_err(&mut deid(&trunc, &csv, &target, &d.join("t.mp4")));
    assert!(e.contains("trunc.mp4"), "{e}");

    // Not a video at all.
    let e = run_err(&mut deid(&csv, &csv, &target, &d.join("t2.mp4")));
    assert!(e.contains("clip.csv"), "{e}");

    // The output is the input: refused, input untouched.
    let copy = d.join("copy.mp4");
    std::fs::copy(&clip, &copy).unwrap();
    let e = run_err(&mut deid(&copy, &csv, &target, &copy));
    assert!(e.contains("is the input"), "{e}");
    assert_eq!(std::fs::read(&copy).unwrap(), vid, "input modified");

    // An unwritable output.
    let e = run_err(&mut deid(
        &clip,
        &csv,
        &target,
        &d.join("no/such/dir/out.mp4"),
    ));
    assert!(e.contains("out.mp4") || e.contains("no/such/dir"), "{e}");

    // stdout without a container format.
    let e = run_err(
        fat()
            .arg("deidentify")
            .arg(&clip)
            .arg("-l")
            .arg(&csv)
            .arg("-t")
            .arg(&target)
            .args(["-o", "-"]),
    );
    assert!(e.contains("--format"), "{e}");

    // Nothing that looks like an output was left behind.
    for name in ["out.mp4", "t.mp4", "t2.mp4"] {
        assert!(!d.join(name).exists(), "{name} exists after a failed run");
    }
    let partial: Vec<_> = std::fs::read_dir(d)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("partial"))
        .collect();
    assert!(partial.is_empty(), "{partial:?}");
}

/// The output's container, encoder and preset are checked before any work: each error names the
/// flag to change, not FFmpeg's hidden temporary file, and comes before the landmark file (missing
/// here) is even read.
#[test]
fn bad_output_settings_are_refused_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let clip = samples().join("clip.mp4");
    let missing = d.join("nope.csv");
    let refuse = |out: &str, extra: &[&str], wants: &[&str]| {
        let e = run_err(
            fat()
                .arg("deidentify")
                .arg(&clip)
                .arg("--landmarks")
                .arg(&missing)
                .arg("-o")
                .arg(d.join(out))
                .args(extra),
        );
        for w in wants {
            assert!(e.contains(w), "{out} {extra:?}: wanted {w:?} in: {e}");
        }
        assert!(!e.contains("partial") && !e.contains("nope.csv"), "{e}");
    };
    refuse("out", &[], &["-o ", "container", ".mp4"]);
    refuse("out.xyz", &[], &["-o ", "out.xyz", "-f, --format"]);
    refuse(
        "out.mp4",
        &["--format", "nosuch"],
        &["--format nosuch", "ffmpeg -muxers"],
    );
    refuse(
        "out.mp4",
        &["--codec", "nosuchcodec"],
        &["--codec nosuchcodec", "ffmpeg -encoders"],
    );
    refuse(
        "out.mp4",
        &["--codec", "aac"],
        &["--codec aac", "not a video encoder"],
    );
    refuse(
        "out.mp4",
        &["--preset", "bogus"],
        &["--preset bogus", "veryfast, faster"],
    );
    // Batch mode: before any video is planned or run.
    let videos = d.join("videos");
    std::fs::create_dir(&videos).unwrap();
    std::fs::copy(&clip, videos.join("a.mp4")).unwrap();
    let outdir = d.join("outdir");
    let e = run_err(
        fat()
            .arg("deidentify")
            .arg(&videos)
            .arg("-o")
            .arg(format!("{}/", outdir.display()))
            .args(["--preset", "bogus"]),
    );
    assert!(e.contains("--preset bogus"), "{e}");
    let left: Vec<_> = std::fs::read_dir(d)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n != "videos")
        .collect();
    assert!(left.is_empty(), "left after refused runs: {left:?}");
    // A live recording: before the capture starts.
    let e = run_err(
        fat()
            .args(["live", "--no-window", "--max-frames", "5", "-i"])
            .arg(&clip)
            .arg("--record")
            .arg(d.join("rec.xyz")),
    );
    assert!(e.contains("--record") && e.contains("container"), "{e}");
    assert!(!e.contains("--format"), "fat live has no --format: {e}");
    // The check refuses what FFmpeg refuses, not more: the encoders fat opens, it opens too (MJPEG
    // only as fat's encoder opens it), and good settings run.
    let t0 = sample_target(d);
    for codec in ["mjpeg", "mpeg4", "ffv1"] {
        let out = d.join(format!("{codec}.mkv"));
        run_ok(
            deidentify(&clip, &samples().join("clip.csv"), &t0, &out).args([
                "--codec",
                codec,
                "--max-frames",
                "2",
                "--no-lookalike-check",
            ]),
        );
        std::fs::remove_file(&out).unwrap();
    }
    let t = t0;
    run_ok(
        deidentify(&clip, &samples().join("clip.csv"), &t, &d.join("ok.mkv")).args([
            "--preset",
            "ultrafast",
            "--max-frames",
            "3",
            "--no-lookalike-check",
        ]),
    );
}

#[test]
fn target_rejects_wrong_landmarks() {
    let dir = tempfile::tempdir().unwrap();
    let pts = dir.path().join("short.pts");
    std::fs::write(&pts, "version: 1\nn_points: 3\n{\n1 2\n3 4\n5 6\n}\n").unwrap();
    let e = run_err(
        fat()
            .arg("target")
            .arg("--image")
            .arg(samples().join("target.png"))
            .arg("--landmarks")
            .arg(&pts)
            .arg("-o")
            .arg(dir.path().join("t.fatt")),
    );
    assert!(e.contains("short.pts"), "{e}");
    assert!(!dir.path().join("t.fatt").exists());
}

#[test]
fn transfer_animates_the_target_photo() {
    let dir = tempfile::tempdir().unwrap();
    let target = sample_target(dir.path());
    let out = dir.path().join("acting.mp4");
    run_ok(
        fat()
            .arg("transfer")
            .arg(samples().join("clip.mp4"))
            .arg("--landmarks")
            .arg(samples().join("clip.csv"))
            .arg("--target")
            .arg(&target)
            .arg("-o")
            .arg(&out),
    );
    let input = decode_all(&samples().join("clip.mp4"));
    let output = decode_all(&out);
    assert_eq!(output.frames.len(), input.frames.len());
    // The photo moves: frames differ from each other (the sample person talks, smiles, blinks).
    let (a, b) = (
        &output.frames[0].1,
        &output.frames[output.frames.len() / 2].1,
    );
    let moved = mean_abs_diff_in(a, b, 0, 0, a.width, a.height);
    assert!(moved > 0.3, "the transferred photo does not move ({moved})");

    // Image mode: one frame of the clip as a still, with the clip's first frame as the neutral.
    let still = dir.path().join("still.png");
    let f = &input.frames[40].1;
    f.to_rgb(fat::frame::ColorSpec::default())
        .save(&still)
        .unwrap();
    let track = fat::landmarks::LandmarkTrack::load(&samples().join("clip.csv")).unwrap();
    let pts = |i: usize| track.rows[i].points.clone();
    fat::landmarks::write_pts(&dir.path().join("still.pts"), &pts(40)).unwrap();
    fat::landmarks::write_pts(&dir.path().join("neutral.pts"), &pts(0)).unwrap();
    let out_png = dir.path().join("out.png");
    run_ok(
        fat()
            .arg("transfer")
            .arg(&still)
            .arg("--landmarks")
            .arg(dir.path().join("still.pts"))
            .arg("--source-neutral")
            .arg(dir.path().join("neutral.pts"))
            .arg("--target")
            .arg(&target)
            .arg("-o")
            .arg(&out_png),
    );
    assert!(image::open(&out_png).is_ok());
    let e = run_err(
        fat()
            .arg("transfer")
            .arg(&still)
            .arg("-l")
            .arg(dir.path().join("still.pts"))
            .arg("-t")
            .arg(&target)
            .arg("-o")
            .arg(&out_png),
    );
    assert!(e.contains("--source-neutral"), "{e}");
}

/// Ctrl-C drains the frames in flight and finalizes a playable file (exit code 130).
#[test]
fn interrupt_finalizes_a_playable_file() {
    use std::io::Write;
    let dir = tempfile::tempdir().unwrap();
    let target = sample_target(dir.path());
    let mkv = dir.path().join("clip.mkv");
    run_ok(deidentify(
        samples().join("clip.mp4"),
        &samples().join("clip.csv"),
        &target,
        &mkv,
    ));
    let bytes = std::fs::read(&mkv).unwrap();
    let out = dir.path().join("interrupted.mp4");
    let mut child = deidentify("-", &samples().join("clip.csv"), &target, &out)
        .stdin(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    // Feed half of the input, let it work, interrupt, then end the input.
    stdin.write_all(&bytes[..bytes.len() / 2]).unwrap();
    stdin.flush().unwrap();
    // Until the output is being written (the machine may be busy), then a little more.
    let started = std::time::Instant::now();
    while started.elapsed() < std::time::Duration::from_secs(60)
        && !std::fs::read_dir(dir.path()).unwrap().any(|e| {
            e.unwrap()
                .file_name()
                .to_string_lossy()
                .contains("interrupted.partial")
        })
    {
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    std::thread::sleep(std::time::Duration::from_millis(1000));
    let status = std::process::Command::new("kill")
        .arg("-INT")
        .arg(child.id().to_string())
        .status()
        .unwrap();
    assert!(status.success());
    std::thread::sleep(std::time::Duration::from_millis(200));
    drop(stdin);
    let result = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert_eq!(result.status.code(), Some(130), "{stderr}");
    assert!(stderr.contains("interrupted"), "{stderr}");
    let decoded = decode_all(&out);
    assert!(
        !decoded.frames.is_empty() && decoded.frames.len() < 90,
        "{} frames",
        decoded.frames.len()
    );
}

/// A landmark file shorter than the video: documented behaviour is a warning, then the frames past its
/// end are obscured, never shown (nor held: nothing says where the face is in them).
#[test]
fn short_landmark_file_obscures_the_rest() {
    let dir = tempfile::tempdir().unwrap();
    let target = sample_target(dir.path());
    let text = std::fs::read_to_string(samples().join("clip.csv")).unwrap();
    let short = dir.path().join("short.csv");
    std::fs::write(&short, text.lines().take(51).collect::<Vec<_>>().join("\n")).unwrap();
    let report = dir.path().join("r.json");
    let out = deidentify(
        samples().join("clip.mp4"),
        &short,
        &target,
        &dir.path().join("o.mp4"),
    )
    .arg("--report")
    .arg(&report)
    .output()
    .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    assert_eq!(json["replaced"].as_u64(), Some(50), "{json}");
    assert_eq!(json["held"].as_u64(), Some(0), "{json}");
    assert_eq!(json["obscured"].as_u64(), Some(40), "{json}");
    // After the file's last row, the search beside it finds the face that the file no longer
    // describes (face 1, followed by its box: "missing" landmarks too), and it is filled there; not
    // in the frames before, where the file's face was drawn at its place. Face 0 is missing for
    // 30 frames, then forgotten; the last 10 frames, of which the file knows nothing, are filled
    // whole.
    assert_eq!(json["faces"]["0"]["replaced"].as_u64(), Some(50), "{json}");
    assert_eq!(json["faces"]["0"]["obscured"].as_u64(), Some(30), "{json}");
    assert_eq!(json["faces"]["1"]["obscured"].as_u64(), Some(40), "{json}");
    assert_eq!(json["rejected"]["missing"].as_u64(), Some(70), "{json}");
    assert_eq!(json["whole_frame"].as_u64(), Some(10), "{json}");
}

#[test]
fn appearance_methods_copy_and_missing_models() {
    let dir = tempfile::tempdir().unwrap();
    let target = sample_target(dir.path());
    let base = |target: &std::path::Path, out: &std::path::Path| {
        let mut c = fat();
        c.arg("deidentify")
            .arg(samples().join("clip.mp4"))
            .arg("-l")
            .arg(samples().join("clip.csv"))
            .arg("-t")
            .arg(target)
            .arg("-o")
            .arg(out);
        c
    };
    let copy = dir.path().join("copy.mp4");
    let report = dir.path().join("r.json");
    run_ok(
        base(&target, &copy)
            .args(["--method", "copy", "--report"])
            .arg(&report),
    );
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    assert_eq!(json["method"], "copy");
    assert_eq!(decode_all(&copy).frames.len(), 90);
    // A target built without a model (`--model none`) has only direct warp.
    let direct = common::make_target_with(
        dir.path(),
        "direct",
        &samples().join("target.png"),
        &samples().join("target.pts"),
        &["--model", "none"],
    );
    let mut c = base(&direct, &dir.path().join("p.mp4"));
    let e = run_err(c.args(["--method", "personal"]));
    assert!(
        e.contains("no personal model") && e.contains("--model"),
        "{e}"
    );
}

/// Odd frame sizes cannot be encoded in 4:2:0 at the same size: a clear error, no output.
#[test]
fn odd_sized_input_is_a_clear_error() {
    if !ffmpeg_cli("odd_sized_input_is_a_clear_error") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let odd = dir.path().join("odd.mkv");
    let made = std::process::Command::new("ffmpeg")
        .args([
            "-v",
            "error",
            "-y",
            "-f",
            "lavfi",
            "-i",
            "testsrc=size=321x241:rate=10:duration=1",
        ])
        .args(["-pix_fmt", "yuv444p", "-c:v", "libx264"])
        .arg(&odd)
        .status()
        .expect("running ffmpeg");
    assert!(made.success(), "ffmpeg could not make the odd-sized clip");
    let target = sample_target(dir.path());
    let out = dir.path().join("o.mp4");
    let e = run_err(deidentify(&odd, &samples().join("clip.csv"), &target, &out));
    assert!(e.contains("321x241") && e.contains("even"), "{e}");
    assert!(!out.exists());
}

#[test]
fn bench_writes_figures_and_a_chrome_trace_of_every_frame() {
    let dir = tempfile::tempdir().unwrap();
    let (json, trace) = (dir.path().join("b.json"), dir.path().join("t.json"));
    run_ok(
        fat()
            .args([
                "bench",
                "--frames",
                "12",
                "--resolution",
                "320x240",
                "--json",
            ])
            .arg(&json)
            .arg("--trace")
            .arg(&trace),
    );
    let b = read_json(&json);
    assert!(b["fps"].as_f64().unwrap() > 0.0 && b["reference_fps"].as_f64().unwrap() > 0.0);
    let ratio = b["fps"].as_f64().unwrap() / b["reference_fps"].as_f64().unwrap();
    assert!((b["ratio"].as_f64().unwrap() - ratio).abs() < 1e-9);
    for s in [
        "decode",
        "landmarks",
        "shape",
        "appearance",
        "composite",
        "encode",
    ] {
        assert!(b["stages"][s]["p99_ms"].as_f64().is_some(), "{s}: {b}");
    }
    assert!(b["end_to_end"]["p50_ms"].as_f64().unwrap() > 0.0);
    // The trace: renamed into place when the command ended, no temporary file left beside it.
    let mut names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, ["b.json", "t.json"]);
    // For each of the 12 frames, one span per stage, in stage order.
    let t = read_json(&trace);
    let events = t
        .as_array()
        .or_else(|| t["traceEvents"].as_array())
        .unwrap();
    let stages = [
        "decode",
        "landmarks",
        "shape",
        "appearance",
        "composite",
        "encode",
    ];
    for frame in 0..12 {
        let begins: Vec<f64> = stages
            .iter()
            .map(|s| {
                let e = events
                    .iter()
                    .filter(|e| e["name"] == *s && e["ph"] == "B")
                    .find(|e| e["args"]["frame"].as_str() == Some(&frame.to_string()))
                    .unwrap_or_else(|| panic!("no {s} span for frame {frame}"));
                e["ts"].as_f64().unwrap()
            })
            .collect();
        assert!(
            begins.windows(2).all(|w| w[0] <= w[1]),
            "frame {frame}: {begins:?}"
        );
    }
}
