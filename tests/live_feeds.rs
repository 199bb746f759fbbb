//! `fat live` fed over the transports of `src/live/feed.rs` and FFmpeg's network input: landmarks
//! from a FIFO, from UDP datagrams and from a TCP writer that disconnects and comes back, and the
//! video itself as an MPEG-TS stream on UDP. Each test runs the real binary on the sample clip, paced
//! as a camera, and checks the frames it put out (the report's counts and, for the UDP video, the
//! recorded frames themselves). The tests skip, saying so (or fail under `FAT_REQUIRE_ALL=1`), without
//! the ffmpeg command line.

mod common;

use std::io::{Read, Write};
use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use common::*;
use fat::landmarks::LandmarkTrack;

/// One JSON line for frame `i` (0-based) of the sample's landmarks.
fn json_line(track: &LandmarkTrack, i: usize) -> String {
    let row = &track.rows[i];
    let pts = fat::landmarks::to_ibug68(&row.points);
    serde_json::json!({"frame": row.frame + 1, "landmarks": pts, "confidence": 0.98}).to_string()
}

/// `fat live` on the sample clip, paced, headless, for `frames` output frames, with a report.
fn live(target: &Path, report: &Path, frames: u32) -> Command {
    let mut c = fat();
    c.args(["live", "--no-window", "--max-frames", &frames.to_string()])
        .arg("--target")
        .arg(target)
        .arg("--report")
        .arg(report)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    c
}

/// Waits for `child` at most `limit`; kills it and fails the test beyond that.
fn wait(mut child: Child, limit: Duration) -> Output {
    let t0 = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            let mut stderr = Vec::new();
            if let Some(mut e) = child.stderr.take() {
                e.read_to_end(&mut stderr).unwrap();
            }
            return Output {
                status,
                stdout: Vec::new(),
                stderr,
            };
        }
        if t0.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!("fat live did not end within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn report_of(out: &Output, report: &Path) -> serde_json::Value {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "fat live failed: {stderr}");
    read_json(report)
}

fn count(v: &serde_json::Value, key: &str) -> u64 {
    v[key]
        .as_u64()
        .unwrap_or_else(|| panic!("report lacks {key}: {v}"))
}

/// A local port that was free a moment ago.
fn free_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    l.local_addr().unwrap().port()
}

fn setup(test: &str) -> Option<(tempfile::TempDir, std::path::PathBuf, LandmarkTrack)> {
    if !ffmpeg_cli(test) {
        return None;
    }
    let dir = tempfile::tempdir().unwrap();
    let target = sample_target(dir.path());
    let track = LandmarkTrack::load(&samples().join("clip.csv")).unwrap();
    Some((dir, target, track))
}

/// A FIFO feed: a writer sends the OpenFace CSV (header, then 25 rows) through it; the 20 frames
/// shown are replaced with those rows.
#[test]
fn landmarks_from_a_fifo_drive_the_output_frames() {
    let test = "landmarks_from_a_fifo_drive_the_output_frames";
    let Some((dir, target, _)) = setup(test) else {
        return;
    };
    let fifo = dir.path().join("landmarks.fifo");
    if !Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .is_ok_and(|s| s.success())
    {
        skip(&format!("{test}: skipped: mkfifo is not available"));
        return;
    }
    let report = dir.path().join("r.json");
    let child = live(&target, &report, 20)
        .arg("-i")
        .arg(samples().join("clip.mp4"))
        .args([
            "--realtime",
            "--landmark-wait-ms",
            "500",
            "--landmarks-from",
        ])
        .arg(&fifo)
        .spawn()
        .unwrap();
    let text = std::fs::read_to_string(samples().join("clip.csv")).unwrap();
    let head: String = text.lines().take(26).map(|l| format!("{l}\n")).collect();
    // Opening a FIFO for writing waits for its reader (fat): on a thread, so that a failed start
    // fails the test instead of hanging it.
    std::thread::spawn(move || {
        let mut f = std::fs::OpenOptions::new().write(true).open(&fifo).unwrap();
        let _ = f.write_all(head.as_bytes());
    });
    let v = report_of(&wait(child, Duration::from_secs(30)), &report);
    assert_eq!(count(&v, "frames"), 20, "{v}");
    assert_eq!(count(&v, "landmark_rows"), 25, "{v}");
    assert!(count(&v, "replaced") >= 18, "{v}");
}

/// A UDP feed: a sender that does not know when fat is listening sends one JSON line per datagram,
/// the first 30 frames over and over; the frames shown are replaced with them.
#[test]
fn landmarks_from_udp_datagrams_drive_the_output_frames() {
    let Some((dir, target, track)) = setup("landmarks_from_udp_datagrams_drive_the_output_frames")
    else {
        return;
    };
    let port = free_port();
    let report = dir.path().join("r.json");
    let child = live(&target, &report, 20)
        .arg("-i")
        .arg(samples().join("clip.mp4"))
        .args([
            "--realtime",
            "--landmark-wait-ms",
            "500",
            "--landmarks-from",
        ])
        .arg(format!("udp://127.0.0.1:{port}"))
        .spawn()
        .unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let sender = {
        let stop = stop.clone();
        let lines: Vec<String> = (0..30).map(|i| json_line(&track, i)).collect();
        std::thread::spawn(move || {
            let s = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
            while !stop.load(Ordering::SeqCst) {
                for l in &lines {
                    let _ = s.send_to(l.as_bytes(), ("127.0.0.1", port));
                }
                std::thread::sleep(Duration::from_millis(50));
            }
        })
    };
    let out = wait(child, Duration::from_secs(30));
    stop.store(true, Ordering::SeqCst);
    sender.join().unwrap();
    let v = report_of(&out, &report);
    assert_eq!(count(&v, "frames"), 20, "{v}");
    assert!(count(&v, "landmark_rows") >= 30, "{v}");
    assert!(count(&v, "replaced") >= 18, "{v}");
}

/// A TCP writer that sends the rows of frames 1–10, disconnects, and connects again with the rest:
/// fat keeps running through the gap and takes the rows of both connections.
#[test]
fn a_tcp_landmark_writer_that_reconnects_feeds_both_connections() {
    let Some((dir, target, track)) =
        setup("a_tcp_landmark_writer_that_reconnects_feeds_both_connections")
    else {
        return;
    };
    let port = free_port();
    let report = dir.path().join("r.json");
    let child = live(&target, &report, 30)
        .arg("-i")
        .arg(samples().join("clip.mp4"))
        .args([
            "--realtime",
            "--landmark-wait-ms",
            "300",
            "--landmarks-from",
        ])
        .arg(format!("tcp://127.0.0.1:{port}"))
        .spawn()
        .unwrap();
    let connect = || {
        let t0 = Instant::now();
        loop {
            match std::net::TcpStream::connect(("127.0.0.1", port)) {
                Ok(c) => return c,
                Err(e) if t0.elapsed() > Duration::from_secs(15) => panic!("connect: {e}"),
                Err(_) => std::thread::sleep(Duration::from_millis(20)),
            }
        }
    };
    let mut first = connect();
    for i in 0..10 {
        writeln!(first, "{}", json_line(&track, i)).unwrap();
    }
    drop(first);
    std::thread::sleep(Duration::from_millis(200));
    let mut second = connect();
    for i in 10..40 {
        writeln!(second, "{}", json_line(&track, i)).unwrap();
    }
    drop(second);
    let v = report_of(&wait(child, Duration::from_secs(30)), &report);
    assert_eq!(v["ended_by"], "frame limit", "{v}");
    assert_eq!(count(&v, "frames"), 30, "{v}");
    assert_eq!(
        count(&v, "landmark_rows"),
        40,
        "both connections were read: {v}"
    );
    // The first connection has rows for 10 frames only: most of the others used the second's.
    assert!(count(&v, "replaced") >= 25, "{v}");
}

/// The video itself over the network: ffmpeg sends the sample clip (looped, paced) as MPEG-TS to a
/// UDP port that fat reads. The recording holds the frames fat put out, and in none of them is the
/// face region that of any input frame.
#[test]
fn a_video_streamed_as_mpegts_over_udp_gives_output_frames() {
    let Some((dir, target, track)) =
        setup("a_video_streamed_as_mpegts_over_udp_gives_output_frames")
    else {
        return;
    };
    let port = free_port();
    let (report, rec) = (dir.path().join("r.json"), dir.path().join("rec.mkv"));
    let child = live(&target, &report, 25)
        .arg("-i")
        .arg(format!("udp://127.0.0.1:{port}"))
        .arg("--landmarks")
        .arg(samples().join("clip.csv"))
        .arg("--record")
        .arg(&rec)
        .spawn()
        .unwrap();
    // MPEG-2 with a sequence header every 5 frames: fat can start decoding wherever it joins.
    let mut sender = Command::new("ffmpeg")
        .args(["-nostdin", "-v", "error", "-re", "-stream_loop", "-1", "-i"])
        .arg(samples().join("clip.mp4"))
        .args([
            "-an",
            "-c:v",
            "mpeg2video",
            "-q:v",
            "2",
            "-g",
            "5",
            "-f",
            "mpegts",
        ])
        .arg(format!("udp://127.0.0.1:{port}?pkt_size=1316"))
        .stdin(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("running ffmpeg");
    let out = wait(child, Duration::from_secs(40));
    let _ = sender.kill();
    let _ = sender.wait();
    let v = report_of(&out, &report);
    assert_eq!(count(&v, "frames"), 25, "{v}");
    let recorded = decode_all(&rec);
    assert_eq!(recorded.frames.len(), 25);
    // Where fat joined the stream is unknown: compare each recorded frame with every input frame,
    // over the box that lies inside the face in all of them (and a corner, to know it is this video).
    let input = decode_all(&samples().join("clip.mp4"));
    let (w, h) = (input.frames[0].1.width, input.frames[0].1.height);
    let boxes: Vec<_> = (0..90).map(|i| face_box(&track, i, 1.0, w, h)).collect();
    let face = (
        boxes.iter().map(|b| b.0).max().unwrap(),
        boxes.iter().map(|b| b.1).max().unwrap(),
        boxes.iter().map(|b| b.2).min().unwrap(),
        boxes.iter().map(|b| b.3).min().unwrap(),
    );
    for (k, r) in recorded.frames.iter().enumerate() {
        let nearest = |b: (usize, usize, usize, usize)| {
            input
                .frames
                .iter()
                .map(|f| mean_abs_diff_in(&f.1, &r.1, b.0, b.1, b.2, b.3))
                .fold(f64::INFINITY, f64::min)
        };
        let (in_face, in_corner) = (nearest(face), nearest((0, 0, w / 8, h / 8)));
        assert!(
            in_corner < 3.0 && in_face > 3.0,
            "recorded frame {k}: nearest input frame differs by {in_face:.2} in the face, \
             {in_corner:.2} in the corner"
        );
    }
}
