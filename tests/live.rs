//! `fat live`: the newest-frame policy under overload, fail-closed when the landmark source stops,
//! a clean end with a finalized recording, and the CLI with landmarks on stdin.

mod common;

use std::io::Write;
use std::process::Stdio;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

use common::*;
use fat::frame::{ColorSpec, Yuv420};
use fat::landmarks::LandmarkTrack;
use fat::live::{self, Control, Display, LandmarkFeed, LiveConfig, LiveLandmarks};
use fat::target::Target;

fn sample_target_in_memory() -> Target {
    let s = samples();
    let photo = image::open(s.join("target.png")).unwrap().to_rgb8();
    let pts = fat::landmarks::read_shape(&s.join("target.pts")).unwrap();
    Target::from_photo("sample", &photo, &pts).unwrap()
}

fn config(landmarks: LiveLandmarks) -> LiveConfig {
    LiveConfig {
        input: samples().join("clip.mp4").to_string_lossy().into_owned(),
        input_format: None,
        input_options: Vec::new(),
        realtime: true,
        looped: false,
        landmarks,
        landmark_wait: Duration::from_millis(20),
        min_confidence: 0.5,
        targets: vec![sample_target_in_memory()],
        chooser: None,
        others: Default::default(),
        method: None,
        composite: Default::default(),
        gate: Default::default(),
        // The fails-closed tests count exactly what the landmarks say; the verifier is tested apart.
        verify: fat::pipeline::VerifyConfig {
            every: 0,
            ..Default::default()
        },
        record: None,
        output_device: None,
        ring: 4,
        in_flight: 2,
        record_timeline: true,
        max_frames: None,
        duration: None,
        print_status: false,
        quit: Arc::new(AtomicBool::new(false)),
    }
}

/// A display that takes `delay` per frame and keeps what it was shown.
struct SlowDisplay {
    delay: Duration,
    shown: Vec<Yuv420>,
    keep: bool,
    presses: Vec<(usize, Control)>,
}

impl Display for SlowDisplay {
    fn show(
        &mut self,
        _source: Option<&Yuv420>,
        output: &Yuv420,
        _color: ColorSpec,
        overlay: &[String],
    ) -> Result<Vec<Control>, String> {
        assert!(overlay[0].contains("fps"), "{overlay:?}");
        std::thread::sleep(self.delay);
        if self.keep {
            self.shown.push(output.clone());
        }
        let n = self.shown.len().max(1);
        Ok(self
            .presses
            .iter()
            .filter(|(at, _)| *at == n)
            .map(|(_, c)| *c)
            .collect())
    }
    fn wants_source(&self) -> bool {
        false
    }
}

#[test]
fn under_overload_frames_are_dropped_and_the_delay_stays_bounded() {
    let track = LandmarkTrack::load(&samples().join("clip.csv")).unwrap();
    let mut c = config(LiveLandmarks::File(track));
    c.duration = Some(Duration::from_millis(2500));
    // The clip is 25 fps; a display that needs 100 ms per frame can show 10.
    let mut d = SlowDisplay {
        delay: Duration::from_millis(100),
        shown: Vec::new(),
        keep: false,
        presses: Vec::new(),
    };
    let r = live::run(c, Some(&mut d)).unwrap();
    eprintln!(
        "frames {} dropped {} captured {} e2e p50 {:.1} p99 {:.1}",
        r.run.frames, r.run.dropped, r.captured, r.run.end_to_end.p50_ms, r.run.end_to_end.p99_ms
    );
    // The bounds below hold on a loaded machine too (the two cores are shared): a slower machine
    // shows fewer frames and drops more, it does not make the delay grow. Without the drop policy
    // the display would fall behind by 60 ms a frame: about 1.5 s by the end.
    // A display that takes 100 ms shows at most 25 frames in 2.5 s, whatever the machine's speed.
    assert!(r.run.frames >= 3 && r.run.frames <= 26, "{}", r.run.frames);
    // Every captured frame is shown or counted as dropped (a few may be in flight at the end).
    assert!(r.captured >= r.run.frames + r.run.dropped);
    assert!(r.captured <= r.run.frames + r.run.dropped + 4);
    // So what the display could not show was dropped.
    assert!(r.run.dropped > 0, "dropped {}", r.run.dropped);
    // Bounded: at most two frames ahead of the newest, each taking 100 ms at the display (about 300
    // ms; 1 s leaves room for a loaded machine and is still far below the 1.5 s of a growing queue).
    assert!(r.run.end_to_end.p99_ms < 1000.0, "{:?}", r.run.end_to_end);
    // And not growing: the last frames wait no longer than the first ones (200 ms of slack for a
    // loaded machine, against the ~750 ms a growing queue would add between the halves).
    let e2e: Vec<f64> = r
        .run
        .timeline
        .iter()
        .filter_map(|(_, t)| {
            let a = t.0[0]?.took;
            let b = t.0[5]?.released;
            Some(b.duration_since(a).as_secs_f64() * 1000.0)
        })
        .collect();
    let half = e2e.len() / 2;
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let (first, last) = (mean(&e2e[1..half]), mean(&e2e[half..]));
    assert!(
        last < first + 200.0,
        "delay grew: {first:.1} → {last:.1} ms"
    );
}

#[test]
fn without_overload_nothing_is_dropped_and_the_recording_is_finalized() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec.mkv");
    let track = LandmarkTrack::load(&samples().join("clip.csv")).unwrap();
    let mut attempt = 0;
    let (r, elapsed) = loop {
        let mut c = config(LiveLandmarks::File(track.clone()));
        c.max_frames = Some(40);
        c.record = Some((rec.to_string_lossy().into_owned(), Default::default()));
        let t0 = Instant::now();
        let r = live::run(c, None).unwrap();
        let elapsed = t0.elapsed();
        // A drop on a machine too loaded to keep up with 25 fps (a stage that once took longer
        // than the 40 ms between frames) says nothing of the policy: run again, once, saying why.
        let slowest = r.run.stages.values().map(|s| s.max_ms).fold(0.0, f64::max);
        if r.run.dropped > 0 && slowest > 40.0 && attempt == 0 {
            eprintln!(
                "{} dropped with a stage at {slowest:.0} ms (a loaded machine): again",
                r.run.dropped
            );
            attempt += 1;
            continue;
        }
        break (r, elapsed);
    };
    // Paced at 25 fps: 40 frames take about 1.6 s, not the fraction of it that decoding needs.
    assert!(elapsed > Duration::from_millis(1400), "{elapsed:?}");
    assert_eq!(r.run.dropped, 0, "{:?}", r.run.stages);
    assert_eq!(r.run.frames, 40);
    assert_eq!(r.run.replaced, 40);
    assert_eq!(r.ended_by, "frame limit");
    let d = decode_all(&rec);
    assert_eq!(d.frames.len(), 40, "the recording holds every shown frame");
    // Encoded with low-latency settings: pts strictly increasing, one frame per 1/25 s.
    let pts: Vec<i64> = d.frames.iter().map(|f| f.0.unwrap()).collect();
    assert!(pts.windows(2).all(|w| w[1] > w[0]), "{pts:?}");
}

#[test]
fn a_landmark_source_that_stops_fails_closed() {
    let track = LandmarkTrack::load(&samples().join("clip.csv")).unwrap();
    // Unpaced, the newest-frame policy drops frames, how many depends on the machine's speed. The
    // test needs more than 3 frames shown after the rows stop (the first 3 are not checked below); a
    // run that showed fewer (a loaded machine) says nothing of the gate: run again, saying why.
    let mut attempt = 0;
    let (r, d, shown, with_rows, after) = loop {
        attempt += 1;
        let feed = LandmarkFeed::manual();
        // The writer sends rows for the first 30 frames, then goes away.
        for row in track.rows.iter().take(30) {
            feed.push(row.clone());
        }
        feed.close();
        let mut c = config(LiveLandmarks::Feed(feed));
        c.realtime = false;
        let mut d = SlowDisplay {
            delay: Duration::ZERO,
            shown: Vec::new(),
            keep: true,
            presses: Vec::new(),
        };
        c.ring = 64;
        c.in_flight = 1;
        let r = live::run(c, Some(&mut d)).unwrap();
        assert_eq!(r.run.frames, d.shown.len() as u64);
        assert_eq!(r.landmark_rows, Some(30));
        let shown: Vec<u64> = r.run.timeline.iter().map(|(i, _)| *i).collect();
        assert_eq!(shown.len() as u64, r.run.frames);
        assert!(shown.windows(2).all(|w| w[0] < w[1]), "{shown:?}");
        let with_rows = shown.iter().filter(|&&i| i < 30).count() as u64;
        let after = r.run.frames - with_rows;
        if after > 3 || attempt == 3 {
            assert!(after > 3, "{shown:?}");
            break (r, d, shown, with_rows, after);
        }
        eprintln!("attempt {attempt}: {after} frames shown after the rows stopped (a loaded machine dropped the rest): again");
    };
    // The gate sees the frames it is given. Of the frames shown, those with a row are replaced and
    // the rest obscured: a face whose row did not come is never held (nothing says where it is now).
    assert_eq!(
        (r.run.replaced, r.run.held, r.run.obscured),
        (with_rows, 0, after),
        "{:?}",
        r.run.rejected
    );
    // Every obscured frame shown: the source's face region (where its face is in that very frame)
    // is no longer its face.
    let decoded = decode_all(&samples().join("clip.mp4"));
    let obscured = shown
        .iter()
        .zip(&d.shown)
        .skip_while(|(i, _)| **i < 30)
        .skip(3);
    let mut checked = 0;
    for (&i, out) in obscured {
        let FacesBox { x0, y0, x1, y1 } = face_box(&track, i);
        let diff = mean_abs_diff_in(&decoded.frames[i as usize].1, out, x0, y0, x1, y1);
        assert!(
            diff > 8.0,
            "frame {}: the face region looks like the source (mean diff {diff:.1})",
            i + 1
        );
        checked += 1;
    }
    assert_eq!(checked, after - 3);
}

struct FacesBox {
    x0: usize,
    y0: usize,
    x1: usize,
    y1: usize,
}

fn face_box(track: &LandmarkTrack, frame: u64) -> FacesBox {
    let fat::landmarks::FrameLandmarks::Good(p) = track.get(frame, 0.0) else {
        panic!("no landmarks for frame {frame}")
    };
    let b = fat::geometry::BBox::of(&p).unwrap();
    FacesBox {
        x0: b.x0.max(0.0) as usize,
        y0: b.y0.max(0.0) as usize,
        x1: b.x1 as usize,
        y1: b.y1 as usize,
    }
}

#[test]
fn the_method_key_cycles_the_appearance_model() {
    let track = LandmarkTrack::load(&samples().join("clip.csv")).unwrap();
    let mut c = config(LiveLandmarks::File(track));
    c.realtime = false;
    c.max_frames = Some(12);
    c.ring = 64;
    c.in_flight = 1;
    let mut d = SlowDisplay {
        delay: Duration::ZERO,
        shown: Vec::new(),
        keep: true,
        presses: vec![(4, Control::CycleMethod)],
    };
    let r = live::run(c, Some(&mut d)).unwrap();
    // The sample target has no model: copy and direct; it starts on direct, `m` goes to copy.
    assert_eq!(r.run.method, "copy");
}

#[test]
fn cli_live_reads_json_landmarks_from_stdin_and_writes_the_report() {
    let dir = tempfile::tempdir().unwrap();
    let target = sample_target(dir.path());
    let report = dir.path().join("live.json");
    let mut child = fat()
        .args(["live", "--no-window", "--realtime", "--max-frames", "20"])
        .arg("-i")
        .arg(samples().join("clip.mp4"))
        .arg("--target")
        .arg(&target)
        .args(["--landmarks-from", "-", "--landmark-wait-ms", "200"])
        .arg("--report")
        .arg(&report)
        .stdin(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let track = LandmarkTrack::load(&samples().join("clip.csv")).unwrap();
    {
        let mut stdin = child.stdin.take().unwrap();
        for row in track.rows.iter().take(25) {
            let pts = fat::landmarks::to_ibug68(&row.points);
            let line =
                serde_json::json!({"frame": row.frame + 1, "landmarks": pts, "confidence": 0.98});
            // A broken pipe only means fat has finished.
            if writeln!(stdin, "{line}").is_err() {
                break;
            }
        }
    }
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let v = read_json(&report);
    assert_eq!(v["frames"], 20, "{v}");
    for key in ["dropped", "end_to_end", "stages"] {
        assert!(v.get(key).is_some(), "report lacks {key}: {v}");
    }
    assert!(v["stages"]["composite"]["p99_ms"].as_f64().is_some());
    assert!(
        v["replaced"].as_u64().unwrap() >= 15,
        "landmarks on stdin were used: {v}"
    );
}

#[test]
fn cli_live_explains_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let target = sample_target(dir.path());
    let e = run_err(
        fat()
            .args([
                "live",
                "--no-window",
                "-i",
                "/dev/video99",
                "--landmarks-from",
                "-",
            ])
            .arg("--target")
            .arg(&target),
    );
    assert!(e.contains("/dev/video99"), "{e}");
    // Two landmark sources: a usage error (exit 2), named.
    let out = fat()
        .args(["live", "--no-window", "--landmarks-from", "-", "-i"])
        .arg(samples().join("clip.mp4"))
        .arg("--landmarks")
        .arg(samples().join("clip.csv"))
        .arg("--target")
        .arg(&target)
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{e}");
    assert!(e.contains("cannot be used with"), "{e}");
    let e = run_err(
        fat()
            .args(["live", "--no-window", "--ring", "0", "-i"])
            .arg(samples().join("clip.mp4"))
            .arg("--target")
            .arg(&target),
    );
    assert!(e.contains("--ring 0"), "{e}");
    let e = run_err(
        fat()
            .args([
                "live",
                "--no-window",
                "--landmarks-from",
                "tcp://nope",
                "-i",
            ])
            .arg(samples().join("clip.mp4"))
            .arg("--target")
            .arg(&target),
    );
    assert!(e.contains("tcp://HOST:PORT"), "{e}");
    // A file without --realtime is read as fast as it decodes: the frames dropped are explained,
    // and --strict makes that an error.
    let rec = dir.path().join("rec.mp4");
    let e = run_err(
        fat()
            .args(["live", "--no-window", "--strict", "-i"])
            .arg(samples().join("clip.mp4"))
            .arg("--landmarks")
            .arg(samples().join("clip.csv"))
            .arg("--target")
            .arg(&target)
            .arg("--record")
            .arg(&rec),
    );
    assert!(
        e.contains("frames were dropped") && e.contains("--realtime") && e.contains("--strict"),
        "{e}"
    );
}

/// A v4l2loopback device, if one is loaded (`modprobe v4l2loopback`): its /dev path.
fn loopback_device() -> Option<String> {
    let dir = std::fs::read_dir("/sys/devices/virtual/video4linux").ok()?;
    for e in dir.flatten() {
        let name = std::fs::read_to_string(e.path().join("name")).unwrap_or_default();
        if name.to_lowercase().contains("dummy") || name.to_lowercase().contains("loopback") {
            return Some(format!("/dev/{}", e.file_name().to_string_lossy()));
        }
    }
    None
}

#[test]
fn the_output_device_is_a_camera_other_programs_can_read() {
    let Some(dev) = loopback_device() else {
        eprintln!("skipping: no v4l2loopback device (sudo modprobe v4l2loopback exclusive_caps=1)");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let target = sample_target(dir.path());
    let mut live = fat()
        .args([
            "live",
            "--no-window",
            "--realtime",
            "--loop",
            "--duration",
            "4",
        ])
        .arg("-i")
        .arg(samples().join("clip.mp4"))
        .arg("--landmarks")
        .arg(samples().join("clip.csv"))
        .arg("--target")
        .arg(&target)
        .args(["--output-device", &dev])
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1000));
    let grab = dir.path().join("cam.png");
    let out = std::process::Command::new("ffmpeg")
        .args([
            "-nostdin",
            "-v",
            "error",
            "-f",
            "v4l2",
            "-i",
            &dev,
            "-frames:v",
            "1",
        ])
        .arg(&grab)
        .output()
        .unwrap();
    assert!(live.wait().unwrap().success());
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let img = image::open(&grab).unwrap();
    assert_eq!((img.width(), img.height()), (480, 360));
}

#[test]
fn a_missing_output_device_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let target = sample_target(dir.path());
    let e = run_err(
        fat()
            .args(["live", "--no-window", "-i"])
            .arg(samples().join("clip.mp4"))
            .arg("--landmarks")
            .arg(samples().join("clip.csv"))
            .arg("--target")
            .arg(&target)
            .args(["--output-device", "/dev/video98"]),
    );
    assert!(e.contains("v4l2loopback"), "{e}");
}

/// Live, every face is found by the tracker and every one is handled: two people, one target; the
/// second is obscured in every frame shown, the first replaced, both from the first frame.
#[test]
fn live_tracker_handles_every_face() {
    let model = fat::track::default_model_path();
    if !model.is_file() {
        skip(&format!(
            "live_tracker_handles_every_face: skipped: no dlib model at {}",
            model.display()
        ));
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    run_ok(
        fat()
            .args([
                "synth", "--faces", "2", "--width", "960", "--height", "360", "--frames", "30",
            ])
            .arg("--sample")
            .arg(d.join("s")),
    );
    let t = sample_target(d);
    let report = d.join("live.json");
    run_ok(
        fat()
            .args(["live", "--realtime", "--no-window", "-i"])
            .arg(d.join("s/clip.mp4"))
            .arg("--target")
            .arg(&t)
            .arg("--report")
            .arg(&report),
    );
    let v = read_json(&report);
    let shown = v["frames"].as_u64().unwrap();
    // How many of the 30 frames are shown depends on the machine's speed (realtime, the tracker's
    // cost; a loaded machine drops more): what is asserted is that each one shown is handled.
    if shown < 25 {
        eprintln!("live_tracker_handles_every_face: {shown} of 30 frames shown (a loaded machine)");
    }
    assert!(shown >= 5, "{v}");
    assert_eq!(
        v["no_face"].as_u64(),
        Some(0),
        "a frame shown before its faces were found: {v}"
    );
    assert_eq!(v["faces"]["0"]["replaced"].as_u64(), Some(shown), "{v}");
    assert_eq!(v["faces"]["1"]["obscured"].as_u64(), Some(shown), "{v}");
    assert_eq!(v["faces"].as_object().unwrap().len(), 2, "{v}");
}
