//! Round trips through real FFmpeg: synthetic frames with variable frame rate encoded to mp4 and mkv
//! and decoded back, audio stream copy, pixel format conversion, rotation and colour tags, the real
//! clip, and the error paths. Clips made with the `ffmpeg` CLI are skipped when it is absent.

use std::path::{Path, PathBuf};
use std::process::Command;

use super::*;
use crate::frame::{ColorMatrix, ColorRange, ColorSpec, Yuv420};

const W: usize = 320;
const H: usize = 240;
/// Variable frame rate in 1/1000: irregular gaps of 30..=66 ms.
const VFR_PTS: [i64; 20] = [
    0, 33, 70, 100, 166, 200, 233, 300, 333, 366, 400, 450, 500, 533, 566, 633, 666, 700, 766, 800,
];

pub(super) fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().expect("temp dir")
}

pub(super) fn fast() -> EncoderSettings {
    EncoderSettings {
        preset: "ultrafast".into(),
        crf: 20,
        threads: 1,
        ..EncoderSettings::default()
    }
}

/// A smooth gradient that moves with `i`, in limited range.
fn gradient(i: usize) -> Yuv420 {
    let mut img = Yuv420::new(W, H);
    for y in 0..H {
        for x in 0..W {
            img.y[y * W + x] = (32.0 + 160.0 * (x + y + 3 * i) as f64 / (W + H + 60) as f64) as u8;
        }
    }
    let (cw, ch) = Yuv420::chroma_dims(W, H);
    for y in 0..ch {
        for x in 0..cw {
            img.u[y * cw + x] = (100 + x * 50 / cw) as u8;
            img.v[y * cw + x] = (150 - y * 40 / ch) as u8;
        }
    }
    img
}

fn info_1000() -> VideoInfo {
    VideoInfo {
        width: W,
        height: H,
        time_base: Rational { num: 1, den: 1000 },
        frame_rate: Some(Rational { num: 25, den: 1 }),
        duration_s: None,
        frames: None,
        audio_streams: 0,
        subtitle_streams: 0,
        color: ColorSpec {
            matrix: ColorMatrix::Bt601,
            range: ColorRange::Limited,
        },
        rotation: 0.0,
    }
}

fn mean_abs_diff(a: &[u8], b: &[u8]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(&p, &q)| (p as f64 - q as f64).abs())
        .sum::<f64>()
        / a.len() as f64
}

pub(super) fn have_ffmpeg() -> bool {
    crate::test_env::ffmpeg_cli("video tests")
}

pub(super) fn ffmpeg_cli(args: &[&str]) {
    let out = Command::new("ffmpeg")
        .args(["-v", "error", "-y"])
        .args(args)
        .output()
        .expect("ffmpeg runs");
    assert!(
        out.status.success(),
        "ffmpeg {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

pub(super) fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}

fn write_vfr(path: &Path, format: Option<&str>) {
    let settings = EncoderSettings {
        format: format.map(String::from),
        ..fast()
    };
    let mut enc = Encoder::create_for(s(path), &info_1000(), &settings).expect("create");
    for (i, &pts) in VFR_PTS.iter().enumerate() {
        enc.write(gradient(i), Some(pts), Vec::new())
            .expect("write");
    }
    let stats = enc.finish().expect("finish");
    assert_eq!(stats.frames, VFR_PTS.len() as u64);
    assert_eq!(stats.fixed_pts, 0);
}

fn decode_all(path: &Path) -> (VideoInfo, Vec<DecodedFrame>) {
    let mut dec = Decoder::open(s(path), None).expect("open");
    let mut frames = Vec::new();
    while let Some(f) = dec.next_frame(None).expect("decode") {
        frames.push(f);
    }
    (dec.info().clone(), frames)
}

fn check_vfr_round_trip(path: &Path) {
    let (info, frames) = decode_all(path);
    assert_eq!((info.width, info.height), (W, H));
    assert_eq!(frames.len(), VFR_PTS.len());
    let ms = Rational { num: 1, den: 1000 };
    for (i, (f, &want)) in frames.iter().zip(&VFR_PTS).enumerate() {
        assert_eq!(f.index, i as u64);
        let pts = f.pts.expect("pts");
        assert!(
            info.time_base.same_instant(pts, ms, want),
            "frame {i}: pts {pts} in {:?}, want {want} ms",
            info.time_base
        );
        // crf 20 on a smooth gradient: well under 2 levels on average.
        let d = mean_abs_diff(&f.image.y, &gradient(i).y);
        assert!(d < 2.0, "frame {i}: mean abs luma diff {d}");
        assert!(mean_abs_diff(&f.image.u, &gradient(i).u) < 2.0);
    }
    let p = probe(s(path)).expect("probe");
    assert_eq!(p.video_frames, VFR_PTS.len() as u64);
    for (&got, &want) in p.video_pts.iter().zip(&VFR_PTS) {
        assert!(p.video_time_base.same_instant(got, ms, want));
    }
}

#[test]
fn decoder_and_encoder_are_send() {
    fn assert_send<T: Send>() {}
    assert_send::<Decoder>();
    assert_send::<Encoder>();
    assert_send::<Passthrough>();
}

#[test]
fn vfr_round_trip_mp4_keeps_frames_and_pts() {
    let dir = tmp();
    let path = dir.path().join("vfr.mp4");
    write_vfr(&path, None);
    check_vfr_round_trip(&path);
}

#[test]
fn vfr_round_trip_mkv_keeps_frames_and_pts() {
    let dir = tmp();
    let path = dir.path().join("vfr.mkv");
    write_vfr(&path, None);
    check_vfr_round_trip(&path);
}

#[test]
fn forced_format_and_tags_survive() {
    let dir = tmp();
    // No extension: the container comes from the settings only.
    let path = dir.path().join("vfr_noext");
    write_vfr(&path, Some("matroska"));
    let dec = Decoder::open(s(&path), Some("matroska")).expect("open forced");
    assert_eq!(
        dec.info().color,
        ColorSpec {
            matrix: ColorMatrix::Bt601,
            range: ColorRange::Limited
        }
    );
    assert!(Decoder::open(s(&path), Some("no_such_format")).is_err());
}

#[test]
fn recycled_image_is_reused() {
    let dir = tmp();
    let path = dir.path().join("r.mkv");
    write_vfr(&path, None);
    let mut dec = Decoder::open(s(&path), None).expect("open");
    let first = dec.next_frame(None).expect("decode").expect("a frame");
    let ptr = first.image.y.as_ptr();
    let second = dec
        .next_frame(Some(first.image))
        .expect("decode")
        .expect("a frame");
    assert_eq!(
        second.image.y.as_ptr(),
        ptr,
        "the recycled buffer was not reused"
    );
    // A wrong-size image is replaced, not written out of bounds.
    let third = dec
        .next_frame(Some(Yuv420::new(8, 8)))
        .expect("decode")
        .expect("a frame");
    assert_eq!((third.image.width, third.image.height), (W, H));
}

#[test]
fn bad_pts_are_fixed_up_minimally() {
    let dir = tmp();
    let path = dir.path().join("fix.mkv");
    let mut enc = Encoder::create_for(s(&path), &info_1000(), &fast()).expect("create");
    for (i, pts) in [Some(0), Some(40), Some(40), None, Some(10), Some(200)]
        .into_iter()
        .enumerate()
    {
        enc.write(gradient(i), pts, Vec::new()).expect("write");
    }
    let stats = enc.finish().expect("finish");
    assert_eq!(stats.fixed_pts, 3);
    let p = probe(s(&path)).expect("probe");
    // 40 → 41, None → 41 + 40 (one frame at 25 fps), 10 → 82.
    let ms = Rational { num: 1, den: 1000 };
    let want = [0, 40, 41, 81, 82, 200];
    assert_eq!(p.video_pts.len(), want.len());
    for (&got, &w) in p.video_pts.iter().zip(&want) {
        assert!(
            p.video_time_base.same_instant(got, ms, w),
            "{:?} vs {want:?}",
            p.video_pts
        );
    }
}

#[test]
fn wrong_frame_size_is_an_error() {
    let dir = tmp();
    let path = dir.path().join("size.mkv");
    let mut enc = Encoder::create_for(s(&path), &info_1000(), &fast()).expect("create");
    assert!(matches!(
        enc.write(Yuv420::new(16, 16), Some(0), Vec::new()),
        Err(VideoError::Encode { .. })
    ));
    // Dropped unfinished: only a warning.
    drop(enc);
}

pub(super) fn lavfi_clip(dir: &Path, name: &str, extra: &[&str]) -> PathBuf {
    let path = dir.join(name);
    let mut args = vec![
        "-f",
        "lavfi",
        "-i",
        "testsrc=size=320x240:rate=25:duration=1",
        "-f",
        "lavfi",
        "-i",
        "sine=duration=1",
        "-c:v",
        "libx264",
        "-preset",
        "ultrafast",
        "-c:a",
        "aac",
    ];
    args.extend_from_slice(extra);
    args.push(s(&path));
    ffmpeg_cli(&args);
    path
}

/// Decoder → Encoder as the pipeline does it, frames and passthrough in order.
pub(super) fn pipe_through(input: &Path, output: &Path, settings: &EncoderSettings) -> EncodeStats {
    let mut dec = Decoder::open(s(input), None).expect("open input");
    let mut enc = Encoder::create(s(output), &dec, settings).expect("create output");
    let mut recycled = None;
    while let Some(f) = dec.next_frame(recycled.take()).expect("decode") {
        recycled = Some(enc.write(f.image, f.pts, f.passthrough).expect("write"));
    }
    enc.write_passthrough(dec.take_passthrough())
        .expect("passthrough");
    enc.finish().expect("finish")
}

#[test]
fn audio_is_copied() {
    if !have_ffmpeg() {
        return;
    }
    let dir = tmp();
    let input = lavfi_clip(dir.path(), "in.mp4", &[]);
    let before = probe(s(&input)).expect("probe input");
    assert_eq!(before.audio_streams, 1);
    assert_eq!(before.video_frames, 25);
    for ext in ["mp4", "mkv"] {
        let output = dir.path().join(format!("out.{ext}"));
        let stats = pipe_through(&input, &output, &fast());
        let after = probe(s(&output)).expect("probe output");
        assert_eq!(after.video_frames, 25, "{ext}");
        assert_eq!(after.audio_streams, 1, "{ext}");
        assert_eq!(after.audio_packets, before.audio_packets, "{ext}");
        assert_eq!(stats.audio_packets, before.audio_packets, "{ext}");
        let (d0, d1) = (
            before.duration_s.unwrap_or(0.0),
            after.duration_s.unwrap_or(0.0),
        );
        assert!((d0 - d1).abs() < 0.1, "{ext}: duration {d0} → {d1}");
    }
    // Without audio copy the audio is gone and the video is intact.
    let output = dir.path().join("noaudio.mp4");
    pipe_through(
        &input,
        &output,
        &EncoderSettings {
            copy_audio: false,
            ..fast()
        },
    );
    let after = probe(s(&output)).expect("probe");
    assert_eq!((after.audio_streams, after.video_frames), (0, 25));
}

#[test]
fn transcode_reference_matches_the_pipeline_output() {
    if !have_ffmpeg() {
        return;
    }
    let dir = tmp();
    let input = lavfi_clip(dir.path(), "in.mp4", &[]);
    let output = dir.path().join("ref.mkv");
    let stats = transcode_reference(s(&input), s(&output), &fast(), None).expect("transcode");
    assert_eq!(stats.frames, 25);
    assert!(stats.fps > 0.0 && stats.seconds > 0.0);
    let (a, b) = (
        probe(s(&input)).expect("probe"),
        probe(s(&output)).expect("probe"),
    );
    assert_eq!((b.video_frames, b.audio_packets), (25, a.audio_packets));
    let limited = transcode_reference(s(&input), s(&dir.path().join("ten.mp4")), &fast(), Some(10))
        .expect("ten");
    assert_eq!(limited.frames, 10);
}

#[test]
fn other_pixel_formats_are_converted_to_yuv420p() {
    if !have_ffmpeg() {
        return;
    }
    let dir = tmp();
    for pix_fmt in ["yuv422p", "yuv444p", "yuv420p10le"] {
        let input = dir.path().join(format!("{pix_fmt}.mkv"));
        ffmpeg_cli(&[
            "-f",
            "lavfi",
            "-i",
            "testsrc=size=320x240:rate=25:duration=0.2",
            "-c:v",
            "libx264",
            "-preset",
            "ultrafast",
            "-qp",
            "0",
            "-pix_fmt",
            pix_fmt,
            s(&input),
        ]);
        // The CLI's own conversion of the same frames is the reference.
        let raw = dir.path().join(format!("{pix_fmt}.yuv"));
        ffmpeg_cli(&[
            "-i",
            s(&input),
            "-f",
            "rawvideo",
            "-pix_fmt",
            "yuv420p",
            s(&raw),
        ]);
        let raw = std::fs::read(&raw).expect("raw frames");
        let (info, frames) = decode_all(&input);
        assert_eq!((info.width, info.height), (W, H));
        let frame_bytes = W * H * 3 / 2;
        assert_eq!(frames.len(), raw.len() / frame_bytes, "{pix_fmt}");
        for (f, want) in frames.iter().zip(raw.chunks_exact(frame_bytes)) {
            let (wy, wc) = want.split_at(W * H);
            let (wu, wv) = wc.split_at(W * H / 4);
            // Luma differs only by rounding (10-bit) or not at all; chroma by the resampling filter.
            assert!(mean_abs_diff(&f.image.y, wy) < 0.6, "{pix_fmt} luma");
            assert!(mean_abs_diff(&f.image.u, wu) < 2.0, "{pix_fmt} u");
            assert!(mean_abs_diff(&f.image.v, wv) < 2.0, "{pix_fmt} v");
        }
    }
}

#[test]
fn full_range_is_kept() {
    if !have_ffmpeg() {
        return;
    }
    let dir = tmp();
    let input = dir.path().join("j.mp4");
    ffmpeg_cli(&[
        "-f",
        "lavfi",
        "-i",
        "testsrc=size=320x240:rate=25:duration=0.2",
        "-c:v",
        "libx264",
        "-preset",
        "ultrafast",
        "-pix_fmt",
        "yuvj420p",
        s(&input),
    ]);
    let dec = Decoder::open(s(&input), None).expect("open");
    assert_eq!(
        dec.info().color,
        ColorSpec {
            matrix: ColorMatrix::Bt601,
            range: ColorRange::Full
        }
    );
    drop(dec);
    let output = dir.path().join("j_out.mp4");
    pipe_through(&input, &output, &fast());
    let dec = Decoder::open(s(&output), None).expect("open output");
    assert_eq!(dec.info().color.range, ColorRange::Full);
    // ffprobe, independently, sees the full-range tag.
    let out = Command::new("ffprobe")
        .args([
            "-v",
            "error",
            "-show_entries",
            "stream=color_range",
            "-of",
            "csv=p=0",
            s(&output),
        ])
        .output()
        .expect("ffprobe");
    assert_eq!(String::from_utf8_lossy(&out.stdout).trim(), "pc");
}

#[test]
fn rotation_is_kept() {
    let dir = tmp();
    let rotated = dir.path().join("rot.mp4");
    let info = VideoInfo {
        rotation: 90.0,
        ..info_1000()
    };
    let mut enc = Encoder::create_for(s(&rotated), &info, &fast()).expect("create");
    for (i, &pts) in VFR_PTS[..5].iter().enumerate() {
        enc.write(gradient(i), Some(pts), Vec::new())
            .expect("write");
    }
    enc.finish().expect("finish");
    let dec = Decoder::open(s(&rotated), None).expect("open");
    assert!(
        (dec.info().rotation - 90.0).abs() < 1e-6,
        "rotation {}",
        dec.info().rotation
    );
    drop(dec);
    let output = dir.path().join("rot_out.mp4");
    pipe_through(&rotated, &output, &fast());
    assert!((probe(s(&output)).expect("probe").rotation - 90.0).abs() < 1e-6);
    if have_ffmpeg() {
        // ffprobe reports the display matrix's rotation with the same sign convention.
        let out = Command::new("ffprobe")
            .args([
                "-v",
                "error",
                "-show_entries",
                "stream_side_data=rotation",
                "-of",
                "csv=p=0",
                s(&output),
            ])
            .output()
            .expect("ffprobe");
        assert_eq!(String::from_utf8_lossy(&out.stdout).trim(), "90");
    }
}

#[test]
fn real_clip_round_trip_keeps_pts_and_audio() {
    let Some(clip) =
        crate::test_env::shared_data("real_clip_round_trip_keeps_pts_and_audio", "obama/s01.mp4")
    else {
        return;
    };
    let clip = s(&clip);
    let dir = tmp();
    let output = dir.path().join("s01.mp4");
    let before = probe(clip).expect("probe clip");
    assert_eq!(before.video_frames, 115);
    pipe_through(Path::new(clip), &output, &fast());
    let after = probe(s(&output)).expect("probe output");
    assert_eq!(after.video_frames, 115);
    assert_eq!(after.video_pts.len(), before.video_pts.len());
    for (&a, &b) in before.video_pts.iter().zip(&after.video_pts) {
        assert!(
            before
                .video_time_base
                .same_instant(a, after.video_time_base, b),
            "pts {a} → {b}"
        );
    }
    assert_eq!(
        (after.audio_streams, after.audio_packets),
        (before.audio_streams, before.audio_packets)
    );
    let (d0, d1) = (
        before.duration_s.unwrap_or(0.0),
        after.duration_s.unwrap_or(0.0),
    );
    assert!((d0 - d1).abs() < 0.1, "duration {d0} → {d1}");
}

#[test]
fn missing_file_is_an_open_error() {
    let err = Decoder::open("/nonexistent/dir/clip.mp4", None)
        .err()
        .expect("an error");
    assert!(matches!(err, VideoError::Open { .. }), "{err}");
    assert!(
        err.to_string().contains("/nonexistent/dir/clip.mp4"),
        "{err}"
    );
    assert!(probe("/nonexistent/dir/clip.mp4").is_err());
}

#[test]
fn text_file_named_mp4_is_an_open_error() {
    let dir = tmp();
    let path = dir.path().join("notes.mp4");
    std::fs::write(
        &path,
        "these are not the frames you are looking for\n".repeat(50),
    )
    .expect("write");
    let err = Decoder::open(s(&path), None).err().expect("an error");
    assert!(
        matches!(err, VideoError::Open { .. } | VideoError::NoVideo { .. }),
        "{err}"
    );
}

#[test]
fn truncated_mp4_errors_or_ends_cleanly() {
    let dir = tmp();
    let full = dir.path().join("full.mp4");
    write_vfr(&full, None);
    let bytes = std::fs::read(&full).expect("read");
    let half = dir.path().join("half.mp4");
    std::fs::write(&half, &bytes[..bytes.len() / 2]).expect("write");
    // Our mp4 has its index at the end: the first half cannot be opened.
    assert!(matches!(
        Decoder::open(s(&half), None),
        Err(VideoError::Open { .. })
    ));

    if !have_ffmpeg() {
        return;
    }
    // With the index first (faststart) the first half opens and decodes up to where it stops.
    let fast_start = dir.path().join("faststart.mp4");
    ffmpeg_cli(&[
        "-i",
        s(&full),
        "-c",
        "copy",
        "-movflags",
        "+faststart",
        s(&fast_start),
    ]);
    let bytes = std::fs::read(&fast_start).expect("read");
    std::fs::write(&half, &bytes[..bytes.len() / 2]).expect("write");
    let mut dec = Decoder::open(s(&half), None).expect("faststart half opens");
    let mut n = 0;
    loop {
        match dec.next_frame(None) {
            Ok(Some(_)) => n += 1,
            Ok(None) => break,
            Err(e) => {
                assert!(matches!(e, VideoError::Decode { .. }), "{e}");
                break;
            }
        }
    }
    assert!(n < VFR_PTS.len(), "{n} frames from half a file");
}

#[test]
fn output_in_missing_dir_is_an_open_error() {
    let err = Encoder::create_for("/nonexistent/dir/out.mp4", &info_1000(), &fast())
        .err()
        .expect("an error");
    assert!(matches!(err, VideoError::Open { .. }), "{err}");
}

#[test]
fn stdout_without_format_is_an_error() {
    let err = Encoder::create_for("-", &info_1000(), &fast())
        .err()
        .expect("an error");
    assert!(err.to_string().contains("format"), "{err}");
    let dir = tmp();
    let err = Encoder::create_for(s(&dir.path().join("out.nosuchext")), &info_1000(), &fast())
        .err()
        .expect("error");
    assert!(matches!(err, VideoError::Open { .. }), "{err}");
    let err = Encoder::create_for(
        s(&dir.path().join("x.mkv")),
        &info_1000(),
        &EncoderSettings {
            codec: "nope".into(),
            ..fast()
        },
    )
    .err()
    .expect("error");
    assert!(matches!(err, VideoError::Encode { .. }), "{err}");
}

#[test]
fn mp4_to_a_pipe_is_fragmented_and_complete() {
    let dir = tmp();
    let fifo = dir.path().join("out.fifo");
    if !Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .is_ok_and(|s| s.success())
    {
        crate::test_env::skip(
            "mp4_to_a_pipe_is_fragmented_and_complete: skipped: mkfifo unavailable",
        );
        return;
    }
    let reader = {
        let fifo = fifo.clone();
        std::thread::spawn(move || std::fs::read(fifo).expect("read the pipe"))
    };
    // A FIFO cannot seek, like stdout: a plain mp4 could not go back to write its index.
    let settings = EncoderSettings {
        format: Some("mp4".into()),
        ..fast()
    };
    let mut enc = Encoder::create_for(s(&fifo), &info_1000(), &settings).expect("create");
    for (i, &pts) in VFR_PTS.iter().enumerate() {
        enc.write(gradient(i), Some(pts), Vec::new())
            .expect("write");
    }
    enc.finish().expect("finish");
    let bytes = reader.join().expect("reader");
    let file = dir.path().join("streamed.mp4");
    std::fs::write(&file, bytes).expect("write");
    check_vfr_round_trip(&file);
}

#[test]
fn low_latency_emits_a_packet_per_frame_without_delay() {
    let dir = tmp();
    let path = dir.path().join("live.mkv");
    let settings = EncoderSettings {
        low_latency: true,
        ..fast()
    };
    let mut enc = Encoder::create_for(s(&path), &info_1000(), &settings).expect("create");
    for (i, &pts) in VFR_PTS[..8].iter().enumerate() {
        enc.write(gradient(i), Some(pts), Vec::new())
            .expect("write");
        // zerolatency: no lookahead and no B-frames, so nothing waits inside the encoder.
        assert_eq!(enc.stats().packets, i as u64 + 1);
    }
    enc.finish().expect("finish");
    assert_eq!(probe(s(&path)).expect("probe").video_frames, 8);
}
