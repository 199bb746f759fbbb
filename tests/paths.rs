//! `fat deidentify`'s less travelled paths, each checked on the written video rather than on fat's
//! report alone: `--no-audio`, `--obscure frame`, `--neutral-frame`, `--codec` with another encoder,
//! a variable-frame-rate input, and the composite stage's late fallbacks (a face at the edge of the
//! frame is filled, not drawn; a face whose boxes all miss the frame fills the whole frame). The
//! inputs are the bundled sample clip and variants of it made with the ffmpeg command line; every
//! test skips, saying so (or fails under `FAT_REQUIRE_ALL=1`), when that is absent.

mod common;

use std::ffi::OsStr;
use std::path::Path;

use common::*;
use fat::frame::Yuv420;
use fat::landmarks::LandmarkTrack;

/// An OpenFace CSV held as text fields, to write edited copies of the sample's landmarks.
struct Csv {
    header: Vec<String>,
    rows: Vec<Vec<String>>,
}

impl Csv {
    fn sample() -> Csv {
        let text = std::fs::read_to_string(samples().join("clip.csv")).unwrap();
        let mut lines = text.lines().filter(|l| !l.trim().is_empty());
        let split = |l: &str| l.split(',').map(|f| f.trim().to_string()).collect();
        Csv {
            header: split(lines.next().unwrap()),
            rows: lines.map(split).collect(),
        }
    }

    fn col(&self, name: &str) -> usize {
        self.header.iter().position(|h| h == name).unwrap()
    }

    /// Moves every point of row `i` by `dx` pixels.
    fn shift_x(&mut self, i: usize, dx: f64) {
        for k in 0..68 {
            let c = self.col(&format!("x_{k}"));
            let x: f64 = self.rows[i][c].parse().unwrap();
            self.rows[i][c] = format!("{:.3}", x + dx);
        }
    }

    /// The 68 points of row `i`.
    fn points(&self, i: usize) -> Vec<[f64; 2]> {
        let num = |c: usize| self.rows[i][c].parse::<f64>().unwrap();
        (0..68)
            .map(|k| {
                let (x, y) = (self.col(&format!("x_{k}")), self.col(&format!("y_{k}")));
                [num(x), num(y)]
            })
            .collect()
    }

    fn write(&self, path: &Path) {
        let mut s = self.header.join(", ");
        for r in &self.rows {
            s.push('\n');
            s.push_str(&r.join(", "));
        }
        s.push('\n');
        std::fs::write(path, s).unwrap();
    }
}

fn os<S: AsRef<OsStr> + ?Sized>(s: &S) -> &OsStr {
    s.as_ref()
}

fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

/// ffprobe's `stream=KEY` values of the file's streams of one type (`v` or `a`), one per stream.
fn probe(path: &Path, streams: &str, key: &str) -> Vec<String> {
    let out = std::process::Command::new("ffprobe")
        .args(["-v", "error", "-select_streams", streams])
        .args(["-show_entries", &format!("stream={key}"), "-of", "csv=p=0"])
        .arg(path)
        .output()
        .expect("running ffprobe");
    assert!(out.status.success(), "ffprobe {}", path.display());
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| l.trim().to_string())
        .filter(|l| !l.is_empty())
        .collect()
}

/// How many distinct luma values the box holds (a flat fill: one).
fn distinct_luma(img: &Yuv420, (x0, y0, x1, y1): (usize, usize, usize, usize)) -> usize {
    let mut seen = [false; 256];
    for y in y0..y1 {
        for x in x0..x1 {
            seen[img.y[y * img.width + x] as usize] = true;
        }
    }
    seen.iter().filter(|&&s| s).count()
}

/// Whether the whole frame is one flat colour.
fn is_flat(img: &Yuv420) -> bool {
    [&img.y, &img.u, &img.v]
        .iter()
        .all(|p| p.iter().all(|&v| v == p[0]))
}

fn sample_deid(target: &Path, landmarks: &Path, out: &Path) -> std::process::Command {
    deidentify(samples().join("clip.mp4"), landmarks, target, out)
}

#[test]
fn no_audio_drops_the_audio_and_without_it_the_audio_is_copied() {
    let Some((dir, target)) =
        scratch_with_target("no_audio_drops_the_audio_and_without_it_the_audio_is_copied")
    else {
        return;
    };
    let d = dir.path();
    // The sample clip (3.6 s) with a 440 Hz tone.
    let input = d.join("with_audio.mp4");
    ffmpeg(&[
        os("-i"),
        samples().join("clip.mp4").as_os_str(),
        os("-f"),
        os("lavfi"),
        os("-i"),
        os("sine=frequency=440:duration=3.6"),
        os("-c:v"),
        os("copy"),
        os("-c:a"),
        os("aac"),
        os("-shortest"),
        input.as_os_str(),
    ]);
    assert_eq!(decode_all(&input).audio_streams, 1, "the input has a tone");
    let csv = samples().join("clip.csv");
    let (kept, dropped) = (d.join("kept.mp4"), d.join("dropped.mp4"));
    run_ok(deidentify(&input, &csv, &target, &kept));
    run_ok(deidentify(&input, &csv, &target, &dropped).arg("--no-audio"));
    let k = decode_all(&kept);
    assert_eq!(k.audio_streams, 1);
    assert!(k.audio_packets > 50, "{} audio packets", k.audio_packets);
    assert_eq!(probe(&kept, "a", "codec_name"), ["aac"]);
    let n = decode_all(&dropped);
    assert_eq!((n.audio_streams, n.audio_packets), (0, 0));
    assert!(probe(&dropped, "a", "codec_name").is_empty());
    assert_eq!(n.frames.len(), 90, "the video is all there");
}

/// `--obscure frame`: a frame whose face cannot be replaced (20 rows with `success = 0`; the first 3
/// hold the last face) is filled whole, not only around the face; the other frames are not.
#[test]
fn obscure_frame_fills_the_whole_frame_when_the_face_cannot_be_replaced() {
    let Some((dir, target)) =
        scratch_with_target("obscure_frame_fills_the_whole_frame_when_the_face_cannot_be_replaced")
    else {
        return;
    };
    let d = dir.path();
    let mut csv = Csv::sample();
    let success = csv.col("success");
    for r in &mut csv.rows[40..60] {
        r[success] = "0".into();
    }
    let lm = d.join("failed.csv");
    csv.write(&lm);
    let (frame, boxed, report) = (d.join("frame.mp4"), d.join("box.mp4"), d.join("r.json"));
    // Lossless, so that a fill is exactly flat in the written file.
    let lossless = ["--crf", "0"];
    run_ok(
        sample_deid(&target, &lm, &frame)
            .args(lossless)
            .args(["--obscure", "frame", "--report"])
            .arg(&report),
    );
    run_ok(sample_deid(&target, &lm, &boxed).args(lossless));
    let json = read_json(&report);
    assert_eq!(json["obscured"], 17, "{json}");
    assert_eq!(json["held"], 3, "{json}");
    let (input, out, out_box) = (
        decode_all(&samples().join("clip.mp4")),
        decode_all(&frame),
        decode_all(&boxed),
    );
    assert_eq!(out.frames.len(), 90);
    for (i, f) in out.frames.iter().enumerate() {
        let flat = is_flat(&f.1);
        assert_eq!(flat, (43..60).contains(&i), "frame {}: flat {flat}", i + 1);
    }
    // The default (`box`) fills around the face and leaves the background as it was.
    let h = input.frames[0].1.height;
    for i in 43..60 {
        let (a, b) = (&input.frames[i].1, &out_box.frames[i].1);
        assert!(!is_flat(b), "frame {}", i + 1);
        assert!(mean_abs_diff_in(a, b, 0, 0, 16, h) < 1.0, "frame {}", i + 1);
    }
}

#[test]
fn neutral_frame_in_range_changes_the_transfer_and_out_of_range_is_refused() {
    let Some((dir, target)) = scratch_with_target(
        "neutral_frame_in_range_changes_the_transfer_and_out_of_range_is_refused",
    ) else {
        return;
    };
    let d = dir.path();
    let csv = samples().join("clip.csv");
    // The frame with the mouth open widest (inner lips, iBUG 62 and 66) as the "neutral": every
    // expression is then read relative to an open mouth, which must change the output's faces.
    let c = Csv::sample();
    let opening = |i: usize| {
        let p = c.points(i);
        p[66][1] - p[62][1]
    };
    let widest = (0..c.rows.len())
        .max_by(|&a, &b| opening(a).total_cmp(&opening(b)))
        .unwrap();
    assert!(opening(widest) > 5.0, "the sample never opens its mouth");
    let (median, chosen) = (d.join("median.mp4"), d.join("chosen.mp4"));
    run_ok(sample_deid(&target, &csv, &median));
    let n = (widest + 1).to_string();
    run_ok(sample_deid(&target, &csv, &chosen).args(["--neutral-frame", &n]));
    let (a, b) = (decode_all(&median), decode_all(&chosen));
    assert_eq!(b.frames.len(), 90);
    let track = LandmarkTrack::load(&csv).unwrap();
    let (w, h) = (a.frames[0].1.width, a.frames[0].1.height);
    let (mut face, mut rest) = (0.0, 0.0);
    for (i, (x, y)) in a.frames.iter().zip(&b.frames).enumerate() {
        let (x0, y0, x1, y1) = face_box(&track, i as u64, 1.0, w, h);
        face += mean_abs_diff_in(&x.1, &y.1, x0, y0, x1, y1) / 90.0;
        let (x0, y0, x1, y1) = face_box(&track, i as u64, 1.6, w, h);
        rest += mean_abs_diff_outside(&x.1, &y.1, x0, y0, x1, y1) / 90.0;
    }
    eprintln!("--neutral-frame {n} vs the median: {face:.2} in the face, {rest:.3} outside");
    assert!(face > 1.0 && rest < 0.2 * face, "{face:.2} {rest:.3}");
    // Out of range (the clip has 90 frames), and 0: refused, naming the flag, with no output.
    for bad in ["500", "0"] {
        let out = d.join(format!("bad{bad}.mp4"));
        let e = run_err(sample_deid(&target, &csv, &out).args(["--neutral-frame", bad]));
        assert!(e.contains("--neutral-frame"), "{e}");
        assert!(!out.exists());
    }
}

#[test]
fn codec_ffv1_in_matroska_writes_ffv1() {
    let Some((dir, target)) = scratch_with_target("codec_ffv1_in_matroska_writes_ffv1") else {
        return;
    };
    let out = dir.path().join("out.mkv");
    let report = dir.path().join("r.json");
    run_ok(
        sample_deid(&target, &samples().join("clip.csv"), &out)
            .args(["--codec", "ffv1", "--report"])
            .arg(&report),
    );
    assert_eq!(probe(&out, "v", "codec_name"), ["ffv1"]);
    let (input, output) = (decode_all(&samples().join("clip.mp4")), decode_all(&out));
    assert_eq!(output.frames.len(), 90);
    assert_eq!(read_json(&report)["replaced"], 90);
    // ffv1 is lossless: outside the face the output is the decoded input, exactly.
    let track = LandmarkTrack::load(&samples().join("clip.csv")).unwrap();
    let (w, h) = (input.frames[0].1.width, input.frames[0].1.height);
    for (i, (a, b)) in input.frames.iter().zip(&output.frames).enumerate() {
        let (x0, y0, x1, y1) = face_box(&track, i as u64, 2.5, w, h);
        assert_eq!(mean_abs_diff_outside(&a.1, &b.1, x0, y0, x1, y1), 0.0);
        let (x0, y0, x1, y1) = face_box(&track, i as u64, 1.0, w, h);
        assert!(mean_abs_diff_in(&a.1, &b.1, x0, y0, x1, y1) > 2.0);
    }
}

#[test]
fn a_variable_frame_rate_input_keeps_its_frames_timestamps_and_faces() {
    let Some((dir, target)) =
        scratch_with_target("a_variable_frame_rate_input_keeps_its_frames_timestamps_and_faces")
    else {
        return;
    };
    let d = dir.path();
    // Every 4th frame lasts 1.6 frame intervals: 40 ms steps and 64 ms ones (matroska: 1 ms base).
    let vfr = d.join("vfr.mkv");
    ffmpeg(&[
        os("-i"),
        samples().join("clip.mp4").as_os_str(),
        os("-vf"),
        os("setpts=(N+0.6*floor(N/4))/(25*TB)"),
        os("-fps_mode"),
        os("vfr"),
        os("-c:v"),
        os("libx264"),
        os("-crf"),
        os("14"),
        vfr.as_os_str(),
    ]);
    let input = decode_all(&vfr);
    let pts_in: Vec<i64> = input.frames.iter().map(|f| f.0.unwrap()).collect();
    let mut steps: Vec<i64> = pts_in.windows(2).map(|w| w[1] - w[0]).collect();
    steps.sort();
    steps.dedup();
    assert_eq!(pts_in.len(), 90);
    assert!(steps.len() >= 2 && steps[0] > 0, "not VFR: steps {steps:?}");
    let (out, report) = (d.join("out.mkv"), d.join("r.json"));
    run_ok(
        deidentify(&vfr, &samples().join("clip.csv"), &target, &out)
            .args([os("--report"), report.as_os_str()]),
    );
    let output = decode_all(&out);
    let pts_out: Vec<i64> = output.frames.iter().map(|f| f.0.unwrap()).collect();
    assert_eq!(input.time_base, output.time_base);
    assert_eq!(pts_out, pts_in, "the timestamps");
    assert_eq!(read_json(&report)["replaced"], 90);
    let track = LandmarkTrack::load(&samples().join("clip.csv")).unwrap();
    let (w, h) = (input.frames[0].1.width, input.frames[0].1.height);
    for (i, (a, b)) in input.frames.iter().zip(&output.frames).enumerate() {
        let (x0, y0, x1, y1) = face_box(&track, i as u64, 1.0, w, h);
        let face = mean_abs_diff_in(&a.1, &b.1, x0, y0, x1, y1);
        let corner = mean_abs_diff_in(&a.1, &b.1, 0, 0, w / 8, h / 8);
        assert!(
            face > 2.0 && face > 3.0 * corner,
            "frame {}: the face changed by {face:.2}, the corner by {corner:.2}",
            i + 1
        );
    }
}

/// The composite stage's late fallbacks, on a pan that takes the face out across the left edge
/// (the pixels and the landmarks move together, 12 px a frame from frame 51, up to 384 px). A face
/// whose box is not inside the frame is not drawn but filled flat where its landmarks are (`edge`);
/// a face whose boxes all miss the frame fills the whole frame. Checked on the written frames: the
/// visible part of a face at the edge holds only flat fills, and a frame whose face box (grown as
/// the composite grows it) lies wholly beyond the edge is one flat colour.
#[test]
fn late_fallbacks_fill_a_face_at_the_edge_and_the_frame_when_its_boxes_miss() {
    let Some((dir, target)) = scratch_with_target(
        "late_fallbacks_fill_a_face_at_the_edge_and_the_frame_when_its_boxes_miss",
    ) else {
        return;
    };
    let d = dir.path();
    let shift = |i: usize| (12 * (i as i64 - 50).max(0)).min(384) as f64;
    let pan = d.join("pan.mp4");
    ffmpeg(&[
        os("-i"),
        samples().join("clip.mp4").as_os_str(),
        os("-vf"),
        os("pad=iw*2:ih:0:0,crop=480:360:'min(12*max(n-50,0),384)':0"),
        os("-c:v"),
        os("libx264"),
        os("-crf"),
        os("14"),
        pan.as_os_str(),
    ]);
    let mut csv = Csv::sample();
    for i in 0..csv.rows.len() {
        csv.shift_x(i, -shift(i));
    }
    let lm = d.join("pan.csv");
    csv.write(&lm);
    let (out, report) = (d.join("out.mp4"), d.join("r.json"));
    run_ok(
        deidentify(&pan, &lm, &target, &out)
            .args(["--crf", "0", "--report"])
            .arg(&report),
    );
    let json = read_json(&report);
    let (input, output) = (decode_all(&pan), decode_all(&out));
    assert_eq!(output.frames.len(), 90);
    let (w, h) = (
        input.frames[0].1.width as f64,
        input.frames[0].1.height as f64,
    );
    let (mut edge, mut beyond) = (0, 0);
    for (i, (a, b)) in input.frames.iter().zip(&output.frames).enumerate() {
        let p = csv.points(i);
        let bx = fat::geometry::BBox::of(&p).unwrap();
        // As the composite stage grows a face's box for its fill: 1.8 times, half its height up.
        let head_x1 = bx.center()[0] + 0.9 * bx.width();
        let visible = (
            0,
            bx.y0.max(0.0) as usize,
            bx.x1.min(w) as usize,
            bx.y1.min(h) as usize,
        );
        if bx.grown(1.1).x0 < 0.0 && bx.x1 > 8.0 {
            edge += 1;
            assert!(
                distinct_luma(&a.1, visible) > 20,
                "frame {}: no face in the input there",
                i + 1
            );
            let n = distinct_luma(&b.1, visible);
            assert!(n <= 2, "frame {}: {n} grey levels where the face is", i + 1);
        } else if head_x1 < -10.0 {
            beyond += 1;
            assert!(is_flat(&b.1), "frame {}: not filled whole", i + 1);
        } else if bx.x0 > 0.1 * bx.width() {
            assert!(!is_flat(&b.1), "frame {}", i + 1);
        }
    }
    assert!(
        edge >= 10 && beyond >= 3,
        "{edge} frames at the edge, {beyond} beyond it"
    );
    assert!(json["rejected"]["edge"].as_u64().unwrap() >= edge, "{json}");
    assert!(json["whole_frame"].as_u64().unwrap() >= beyond, "{json}");
    assert!(json["replaced"].as_u64().unwrap() >= 50, "{json}");
}
