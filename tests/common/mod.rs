//! Helpers shared by the integration tests: running the real binary, decoding outputs, and finding the
//! real data in `../shared/data` and the ffmpeg command line (tests skip, saying so, when they are
//! absent, and fail instead under `FAT_REQUIRE_ALL=1`: [`skip`]).

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use fat::frame::Yuv420;
use fat::video::Decoder;

pub fn fat() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_fat"));
    c.arg("--quiet");
    c
}

/// `fat deidentify INPUT --landmarks L --target T -o OUT`, to add options to.
pub fn deidentify(
    input: impl AsRef<std::ffi::OsStr>,
    landmarks: &Path,
    target: &Path,
    out: &Path,
) -> Command {
    let mut c = fat();
    c.arg("deidentify")
        .arg(input)
        .arg("--landmarks")
        .arg(landmarks)
        .arg("--target")
        .arg(target)
        .arg("-o")
        .arg(out);
    c
}

pub fn run_ok(mut cmd: impl std::borrow::BorrowMut<Command>) -> Output {
    let out = cmd.borrow_mut().output().expect("running fat");
    assert!(
        out.status.success(),
        "fat failed ({:?}):\nstdout: {}\nstderr: {}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

pub fn run_err(mut cmd: impl std::borrow::BorrowMut<Command>) -> String {
    let out = cmd.borrow_mut().output().expect("running fat");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(
        !out.status.success(),
        "fat should have failed; stderr: {stderr}"
    );
    assert_eq!(
        out.status.code(),
        Some(1),
        "a clean error exits 1, not a crash; stderr: {stderr}"
    );
    assert!(!stderr.contains("panicked"), "fat panicked: {stderr}");
    stderr
}

pub fn samples() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("samples")
}

/// Says that a test skips, or fails it when `FAT_REQUIRE_ALL=1` (CI, where nothing may skip).
pub fn skip(message: &str) {
    if std::env::var("FAT_REQUIRE_ALL").as_deref() == Ok("1") {
        panic!("{message} (FAT_REQUIRE_ALL=1: nothing may skip)");
    }
    eprintln!("{message}");
}

/// Whether the `ffmpeg` and `ffprobe` command lines run; when they do not, `test` says that it skips
/// (or fails under `FAT_REQUIRE_ALL=1`).
pub fn ffmpeg_cli(test: &str) -> bool {
    let runs = |tool: &str| {
        Command::new(tool)
            .arg("-version")
            .output()
            .is_ok_and(|o| o.status.success())
    };
    let ok = runs("ffmpeg") && runs("ffprobe");
    if !ok {
        skip(&format!(
            "{test}: skipped: the ffmpeg command line (ffmpeg, ffprobe) is not installed"
        ));
    }
    ok
}

/// Runs the `ffmpeg` command line (quiet, overwriting) and fails the test with its message when it
/// fails.
pub fn ffmpeg(args: &[&std::ffi::OsStr]) {
    let out = Command::new("ffmpeg")
        .args(["-nostdin", "-v", "error", "-y"])
        .args(args)
        .output()
        .expect("running ffmpeg");
    assert!(
        out.status.success(),
        "ffmpeg {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The real data folder, or `None` (after saying so) when it is absent.
pub fn shared_data(test: &str) -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data");
    if p.join("obama/s01.mp4").exists() && p.join("london/001_neutral.jpg").exists() {
        Some(p)
    } else {
        skip(&format!(
            "{test}: skipped: ../shared/data (real face data) is not present"
        ));
        None
    }
}

/// dlib's face recognition model that `make deps` fetches, or `None` (after saying so) without it.
pub fn recognition_model(test: &str) -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("models")
        .join(fat::recognize::MODEL_FILE);
    if p.is_file() {
        Some(p)
    } else {
        skip(&format!(
            "{test}: skipped: no face recognition model at {} (make deps fetches it)",
            p.display()
        ));
        None
    }
}

/// Every frame of a video: (pts, image), and the number of audio and subtitle streams and packets.
pub struct Decoded {
    pub frames: Vec<(Option<i64>, Yuv420)>,
    pub audio_streams: usize,
    pub audio_packets: usize,
    pub subtitle_streams: usize,
    pub subtitle_packets: usize,
    pub time_base: fat::video::Rational,
    pub duration_s: Option<f64>,
}

pub fn decode_all(path: &Path) -> Decoded {
    let mut d = Decoder::open(&path.to_string_lossy(), None).expect("opening the video");
    let info = d.info().clone();
    let mut frames = Vec::new();
    let (mut audio_packets, mut subtitle_packets) = (0, 0);
    let mut count = |passthrough: &[fat::video::Passthrough]| {
        for p in passthrough {
            match p.kind() {
                fat::video::StreamKind::Audio => audio_packets += 1,
                fat::video::StreamKind::Subtitle => subtitle_packets += 1,
                _ => {}
            }
        }
    };
    while let Some(f) = d.next_frame(None).expect("decoding") {
        count(&f.passthrough);
        frames.push((f.pts, f.image));
    }
    count(&d.take_passthrough());
    Decoded {
        frames,
        audio_streams: info.audio_streams,
        audio_packets,
        subtitle_streams: info.subtitle_streams,
        subtitle_packets,
        time_base: info.time_base,
        duration_s: info.duration_s,
    }
}

/// Builds a target file from a photo and its landmarks into `dir`.
pub fn make_target(dir: &Path, image: &Path, landmarks: &Path) -> PathBuf {
    make_named_target(dir, "target", image, landmarks)
}

/// Builds `dir/NAME.fatt` from a photo and its landmarks (with the shipped appearance model).
pub fn make_named_target(dir: &Path, name: &str, image: &Path, landmarks: &Path) -> PathBuf {
    make_target_with(dir, name, image, landmarks, &[])
}

/// Builds `dir/NAME.fatt` from a photo and its landmarks, with more `fat target` flags.
pub fn make_target_with(
    dir: &Path,
    name: &str,
    image: &Path,
    landmarks: &Path,
    flags: &[&str],
) -> PathBuf {
    let out = dir.join(format!("{name}.fatt"));
    // Many tests build the same targets (about 3 s of CPU each): built once per build of `fat`,
    // kept under Cargo's test scratch folder by the inputs' content and the flags.
    let cached = target_cache_key(image, landmarks, flags).map(|k| {
        Path::new(env!("CARGO_TARGET_TMPDIR"))
            .join("targets")
            .join(format!("{k:016x}.fatt"))
    });
    if let Some(c) = cached.as_ref().filter(|c| c.is_file()) {
        if std::fs::copy(c, &out).is_ok() {
            return out;
        }
    }
    run_ok(
        fat()
            .arg("target")
            .arg("--image")
            .arg(image)
            .arg("--landmarks")
            .arg(landmarks)
            .args(flags)
            .arg("-o")
            .arg(&out),
    );
    if let Some(c) = cached {
        // Written under a name of its own and renamed: tests running at once never read half a file.
        let tmp = c.with_extension(format!("{}.tmp", std::process::id()));
        let _ = std::fs::create_dir_all(c.parent().unwrap());
        if std::fs::copy(&out, &tmp).is_ok() {
            let _ = std::fs::rename(&tmp, &c);
        }
    }
    out
}

/// What a built target depends on: the `fat` binary (its size and time), the photo's and the
/// landmarks' bytes, and the flags. `None` when one of them cannot be read (no caching).
fn target_cache_key(image: &Path, landmarks: &Path, flags: &[&str]) -> Option<u64> {
    use std::hash::{Hash, Hasher};
    let bin = std::fs::metadata(env!("CARGO_BIN_EXE_fat")).ok()?;
    let mut h = std::collections::hash_map::DefaultHasher::new();
    bin.len().hash(&mut h);
    bin.modified().ok()?.hash(&mut h);
    std::fs::read(image).ok()?.hash(&mut h);
    std::fs::read(landmarks).ok()?.hash(&mut h);
    flags.hash(&mut h);
    Some(h.finish())
}

/// The bundled sample target (`samples/target.png` and `.pts`) as a target file in `dir`.
/// A scratch folder with the sample target in it, or `None` (the test skips) without the ffmpeg CLI.
pub fn scratch_with_target(test: &str) -> Option<(tempfile::TempDir, PathBuf)> {
    if !ffmpeg_cli(test) {
        return None;
    }
    let dir = tempfile::tempdir().unwrap();
    let target = sample_target(dir.path());
    Some((dir, target))
}

/// `fat synth --sample` of two faces side by side in 960x360, 12 frames, into `dir/s` (`clip.mp4`,
/// `clip.csv`): face 1 in the right half, about 150 px wide.
pub fn two_face_clip(dir: &Path) -> PathBuf {
    let s = dir.join("s");
    run_ok(
        fat()
            .args(["synth", "--faces", "2", "--width", "960", "--height", "360"])
            .args(["--frames", "12", "--seed", "4", "--sample"])
            .arg(&s),
    );
    s
}

/// The OpenFace CSV `src` with face 0's rows only, into `dst`; the rows of the frames in `weak`
/// (frame numbers as written) get confidence 0.1 and success 0, which fat does not use.
pub fn face_0_only(src: &Path, dst: &Path, weak: &[&str]) {
    let text = std::fs::read_to_string(src).unwrap();
    let mut lines = text.lines();
    let mut out = format!("{}\n", lines.next().unwrap());
    for l in lines {
        let mut f: Vec<&str> = l.split(", ").collect();
        if f[1] != "0" {
            continue;
        }
        if weak.contains(&f[0]) {
            (f[3], f[4]) = ("0.1000", "0");
        }
        out += &format!("{}\n", f.join(", "));
    }
    std::fs::write(dst, out).unwrap();
}

pub fn sample_target(dir: &Path) -> PathBuf {
    make_target(
        dir,
        &samples().join("target.png"),
        &samples().join("target.pts"),
    )
}

/// Mean absolute luma difference of two images outside a box (the rest of the frame).
pub fn mean_abs_diff_outside(
    a: &Yuv420,
    b: &Yuv420,
    x0: usize,
    y0: usize,
    x1: usize,
    y1: usize,
) -> f64 {
    let mut sum = 0.0;
    let mut n = 0usize;
    for y in 0..a.height {
        for x in 0..a.width {
            if (x0..x1).contains(&x) && (y0..y1).contains(&y) {
                continue;
            }
            let i = y * a.width + x;
            sum += (a.y[i] as f64 - b.y[i] as f64).abs();
            n += 1;
        }
    }
    sum / n.max(1) as f64
}

/// The box of frame `frame`'s (0-based) face in a landmark file, grown `grow` times about its
/// centre and clipped to a `w × h` frame, as pixel bounds `(x0, y0, x1, y1)`.
pub fn face_box(
    track: &fat::landmarks::LandmarkTrack,
    frame: u64,
    grow: f64,
    w: usize,
    h: usize,
) -> (usize, usize, usize, usize) {
    let fat::landmarks::FrameLandmarks::Good(p) = track.get(frame, 0.0) else {
        panic!("no landmarks for frame {}", frame + 1)
    };
    let b = fat::geometry::BBox::of(&p).unwrap().grown(grow);
    let clip = |v: f64, max: usize| v.clamp(0.0, max as f64) as usize;
    (
        clip(b.x0.floor(), w),
        clip(b.y0.floor(), h),
        clip(b.x1.ceil(), w),
        clip(b.y1.ceil(), h),
    )
}

/// Mean absolute luma difference of two images inside a box.
pub fn mean_abs_diff_in(a: &Yuv420, b: &Yuv420, x0: usize, y0: usize, x1: usize, y1: usize) -> f64 {
    let (x1, y1) = (x1.min(a.width), y1.min(a.height));
    let mut sum = 0.0;
    let mut n = 0usize;
    for y in y0..y1 {
        for x in x0..x1 {
            let i = y * a.width + x;
            sum += (a.y[i] as f64 - b.y[i] as f64).abs();
            n += 1;
        }
    }
    sum / n.max(1) as f64
}

/// A JSON file that fat wrote (a report, a trace), parsed.
pub fn read_json(path: &Path) -> serde_json::Value {
    let text =
        std::fs::read_to_string(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Copies the sample clip to `dir/rel` and its landmarks beside it (`.csv`): a batch's input.
pub fn put_sample(dir: &Path, rel: &str) -> PathBuf {
    let p = dir.join(rel);
    std::fs::create_dir_all(p.parent().unwrap()).unwrap();
    std::fs::copy(samples().join("clip.mp4"), &p).unwrap();
    std::fs::copy(samples().join("clip.csv"), p.with_extension("csv")).unwrap();
    p
}

/// What the batch tests check is the batch's bookkeeping, not each video's second look, which the
/// tests of every face (`every_face.rs`, `verifier.rs`, `second_look.rs`) check: the look-alike
/// check, the search beside the landmark file and the small-face check are left out, which halves
/// each video's time (2.6 s instead of 5.9 s for the sample clip).
pub const BATCH_LEAN: [&str; 4] = [
    "--no-lookalike-check",
    "--trust-landmarks",
    "--verify-small-every",
    "0",
];
