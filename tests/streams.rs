//! No input stream is dropped silently: `fat deidentify` copies what the output container can hold
//! (audio, subtitles, data, attachments, chapters, metadata) and warns of the rest, by name; other
//! video streams, cover art and location metadata are never copied. Inputs are built from the
//! sample clip with the `ffmpeg` CLI; each run is the lean one of the batch tests (about a second).

mod common;

use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::Command;

use common::*;
use serde_json::Value;

/// The second look's checks are left out (the tests of every face check them): a second a run.
const LEAN: [&str; 4] = [
    "--no-lookalike-check",
    "--trust-landmarks",
    "--verify-small-every",
    "0",
];

const SRT: &str = "1\n00:00:00,500 --> 00:00:02,000\nHello there\n\n\
                   2\n00:00:02,500 --> 00:00:03,400\nSecond cue\n";

const ASS: &str = "[Script Info]\nScriptType: v4.00+\n\n[V4+ Styles]\n\
                   Format: Name, Fontname, Fontsize\nStyle: Default,Arial,20\n\n[Events]\n\
                   Format: Layer, Start, End, Style, Text\n\
                   Dialogue: 0,0:00:00.50,0:00:02.00,Default,Styled line\n";

fn clip() -> PathBuf {
    samples().join("clip.mp4")
}

/// `ffmpeg ARGS`: the words of `args`, each `{}` replaced by the next of `paths`.
fn make(args: &str, paths: &[&Path]) {
    let mut paths = paths.iter();
    let args: Vec<&OsStr> = args
        .split_whitespace()
        .map(|a| match a {
            "{}" => paths.next().expect("a path for each {}").as_os_str(),
            _ => OsStr::new(a),
        })
        .collect();
    ffmpeg(&args);
}

fn write(dir: &Path, name: &str, text: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// `fat deidentify IN -o OUT` (lean) with `flags`, writing its report: (succeeded, report, stderr).
fn run(target: &Path, input: &Path, out: &Path, flags: &[&str]) -> (bool, Value, String) {
    let report = out.with_extension("json");
    let o = deidentify(input, &samples().join("clip.csv"), target, out)
        .args(LEAN)
        .args(flags)
        .arg("--report")
        .arg(&report)
        .output()
        .expect("running fat");
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(!stderr.contains("panicked"), "{stderr}");
    (o.status.success(), read_json(&report), stderr)
}

/// [`run`] that must succeed; returns the report.
fn run_ok_report(target: &Path, input: &Path, out: &Path, flags: &[&str]) -> Value {
    let (ok, report, stderr) = run(target, input, out, flags);
    assert!(ok, "fat failed: {stderr}");
    report
}

/// ffprobe's streams, chapters and format of a file, as JSON.
fn ffprobe(path: &Path) -> Value {
    let out = Command::new("ffprobe")
        .args(["-v", "error", "-of", "json"])
        .args(["-show_streams", "-show_chapters", "-show_format"])
        .arg(path)
        .output()
        .expect("running ffprobe");
    assert!(out.status.success(), "ffprobe {}", path.display());
    serde_json::from_slice(&out.stdout).unwrap()
}

/// The streams of one `codec_type` (`video`, `audio`, `subtitle`, `data`, `attachment`).
fn streams_of(probe: &Value, kind: &str) -> Vec<Value> {
    probe["streams"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|s| s["codec_type"] == kind)
        .cloned()
        .collect()
}

/// A stream's tag, whatever its case (Matroska writes tags in capitals).
fn tag(stream: &Value, key: &str) -> Option<String> {
    stream["tags"].as_object().and_then(|t| {
        t.iter()
            .find(|(k, _)| k.eq_ignore_ascii_case(key))
            .and_then(|(_, v)| v.as_str().map(String::from))
    })
}

/// The text of subtitle stream `n` as `format` (`srt`, `ass`), cue times included.
fn subtitle_text(path: &Path, n: usize, format: &str) -> String {
    let out = Command::new("ffmpeg")
        .args(["-nostdin", "-v", "error", "-i"])
        .arg(path)
        .args(["-map", &format!("0:s:{n}"), "-f", format, "-"])
        .output()
        .expect("running ffmpeg");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// The warnings of a report.
fn warnings(report: &Value) -> Vec<String> {
    report["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| w.as_str().unwrap().to_string())
        .collect()
}

/// The report's `streams`, as (kind, fate) pairs.
fn fates(report: &Value) -> Vec<(String, String)> {
    report["streams"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            (
                s["kind"].as_str().unwrap().to_string(),
                s["fate"].as_str().unwrap().to_string(),
            )
        })
        .collect()
}

fn pair(kind: &str, fate: &str) -> (String, String) {
    (kind.to_string(), fate.to_string())
}

#[test]
fn mov_text_subtitles_in_mp4_are_kept_with_their_text_and_without_the_audio_too() {
    let Some((dir, target)) = scratch_with_target("mov_text_subtitles_in_mp4") else {
        return;
    };
    let d = dir.path();
    let srt = write(d, "a.srt", SRT.as_bytes());
    let input = d.join("in.mp4");
    make(
        "-i {} -f lavfi -i sine=frequency=440:duration=3.6 -i {} -map 0:v -map 1:a -map 2 \
         -c:v copy -c:a aac -c:s mov_text -metadata:s:s:0 language=eng \
         -metadata:s:s:0 handler_name=EnglishSubtitles {}",
        &[&clip(), &srt, &input],
    );
    let cues = subtitle_text(&input, 0, "srt");
    assert!(
        cues.contains("Hello there") && cues.contains("Second cue"),
        "{cues}"
    );

    let out = d.join("out.mp4");
    let report = run_ok_report(&target, &input, &out, &["--strict"]);
    assert_eq!(
        subtitle_text(&out, 0, "srt"),
        cues,
        "the same cues at the same times"
    );
    let (a, b) = (ffprobe(&input), ffprobe(&out));
    assert_eq!(
        b["streams"].as_array().unwrap().len(),
        a["streams"].as_array().unwrap().len()
    );
    let sub = &streams_of(&b, "subtitle")[0];
    assert_eq!(sub["codec_name"], "mov_text");
    assert_eq!(tag(sub, "language").as_deref(), Some("eng"));
    assert_eq!(
        tag(sub, "handler_name").as_deref(),
        Some("EnglishSubtitles")
    );
    assert_eq!(
        fates(&report),
        [
            pair("video", "encoded"),
            pair("audio", "copied"),
            pair("subtitle", "copied")
        ]
    );
    assert_eq!(
        report["streams"][2]["packets"],
        decode_all(&input).subtitle_packets
    );
    assert_eq!(report["streams"][2]["language"], "eng");
    assert!(warnings(&report).is_empty(), "{report}");

    // --no-audio leaves the audio out, quietly (--strict passes), and keeps the subtitles.
    let mute = d.join("mute.mp4");
    let report = run_ok_report(&target, &input, &mute, &["--strict", "--no-audio"]);
    let m = ffprobe(&mute);
    assert!(streams_of(&m, "audio").is_empty());
    assert_eq!(subtitle_text(&mute, 0, "srt"), cues);
    assert_eq!(report["streams"][1]["fate"], "left");
}

#[test]
fn srt_and_ass_subtitles_and_a_font_in_mkv_are_kept() {
    let Some((dir, target)) = scratch_with_target("srt_and_ass_subtitles_and_a_font_in_mkv") else {
        return;
    };
    let d = dir.path();
    let srt = write(d, "a.srt", SRT.as_bytes());
    let ass = write(d, "a.ass", ASS.as_bytes());
    // Not a real font: the bytes only have to come out as they went in.
    let bytes: Vec<u8> = (0..3000u32).map(|i| (i * 7 + 3) as u8).collect();
    let font = write(d, "Face Font.ttf", &bytes);
    let input = d.join("in.mkv");
    make(
        "-i {} -i {} -i {} -map 0 -map 1 -map 2 -c copy -metadata:s:s:0 language=fra \
         -metadata:s:s:0 title=Français -disposition:s:1 forced -attach {} \
         -metadata:s:t mimetype=application/x-truetype-font {}",
        &[&clip(), &srt, &ass, &font, &input],
    );

    let out = d.join("out.mkv");
    let report = run_ok_report(&target, &input, &out, &["--strict"]);
    assert_eq!(
        subtitle_text(&out, 0, "srt"),
        subtitle_text(&input, 0, "srt")
    );
    let styled = subtitle_text(&out, 1, "ass");
    assert_eq!(styled, subtitle_text(&input, 1, "ass"));
    assert!(styled.contains("Styled line") && styled.contains("Style: Default,Arial,20"));
    let p = ffprobe(&out);
    let subs = streams_of(&p, "subtitle");
    assert_eq!(subs.len(), 2);
    assert_eq!(tag(&subs[0], "language").as_deref(), Some("fra"));
    assert_eq!(tag(&subs[0], "title").as_deref(), Some("Français"));
    assert_eq!(
        subs[1]["disposition"]["forced"], 1,
        "the disposition is copied"
    );
    let att = streams_of(&p, "attachment");
    assert_eq!(att.len(), 1);
    assert_eq!(tag(&att[0], "filename").as_deref(), Some("Face Font.ttf"));
    assert_eq!(
        tag(&att[0], "mimetype").as_deref(),
        Some("application/x-truetype-font")
    );
    // -dump_attachment writes the attachment, then complains of no output: only the file counts.
    let dumped = d.join("dumped.ttf");
    let _ = Command::new("ffmpeg")
        .args(["-nostdin", "-v", "quiet", "-y", "-dump_attachment:t:0"])
        .arg(&dumped)
        .arg("-i")
        .arg(&out)
        .output();
    assert_eq!(std::fs::read(&dumped).unwrap(), bytes, "the font's bytes");
    assert_eq!(
        fates(&report),
        [
            pair("video", "encoded"),
            pair("subtitle", "copied"),
            pair("subtitle", "copied"),
            pair("attachment", "copied")
        ]
    );

    // To stdout (-f matroska): the same streams.
    let piped = d.join("piped.mkv");
    let o = deidentify(&input, &samples().join("clip.csv"), &target, Path::new("-"))
        .args(["-f", "matroska"])
        .args(LEAN)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::write(&piped, &o.stdout).unwrap();
    let q = ffprobe(&piped);
    assert_eq!(streams_of(&q, "subtitle").len(), 2);
    assert_eq!(streams_of(&q, "attachment").len(), 1);
    assert_eq!(
        subtitle_text(&piped, 0, "srt"),
        subtitle_text(&input, 0, "srt")
    );
}

#[test]
fn chapters_and_metadata_are_kept_and_a_location_is_dropped_with_a_warning() {
    let Some((dir, target)) = scratch_with_target("chapters_and_metadata") else {
        return;
    };
    let d = dir.path();
    let meta = write(
        d,
        "meta.txt",
        b";FFMETADATA1\ntitle=My film\nfat_note=kept tag\nlocation=+48.8584+002.2945/\n\n\
          [CHAPTER]\nTIMEBASE=1/1000\nSTART=0\nEND=1500\ntitle=Opening\n\n\
          [CHAPTER]\nTIMEBASE=1/1000\nSTART=1500\nEND=3600\ntitle=Ending\n",
    );
    for ext in ["mkv", "mp4"] {
        let input = d.join(format!("in.{ext}"));
        make(
            "-i {} -i {} -map 0 -map_metadata 1 -map_chapters 1 -c copy {}",
            &[&clip(), &meta, &input],
        );
        let a = ffprobe(&input);
        assert!(
            tag(&a["format"], "location").is_some(),
            "{ext}: the input has a location"
        );

        let out = d.join(format!("out.{ext}"));
        let report = run_ok_report(&target, &input, &out, &[]);
        let b = ffprobe(&out);
        let chapters = |p: &Value| -> Vec<(String, String, String)> {
            p["chapters"]
                .as_array()
                .unwrap()
                .iter()
                .map(|c| {
                    (
                        c["start_time"].as_str().unwrap().to_string(),
                        c["end_time"].as_str().unwrap().to_string(),
                        tag(c, "title").unwrap_or_default(),
                    )
                })
                .collect()
        };
        assert_eq!(chapters(&b), chapters(&a), "{ext}");
        assert_eq!(chapters(&b).len(), 2, "{ext}");
        assert_eq!(
            tag(&b["format"], "title").as_deref(),
            Some("My film"),
            "{ext}"
        );
        if ext == "mkv" {
            // mp4 writes only the keys it knows (title, artist, comment …).
            assert_eq!(tag(&b["format"], "fat_note").as_deref(), Some("kept tag"));
        }
        let tags = b["format"]["tags"].as_object().unwrap();
        assert!(
            tags.keys().all(|k| !k.to_lowercase().contains("location")),
            "{ext}: {tags:?}"
        );
        let w = warnings(&report);
        assert!(
            w.iter().any(|w| w.contains("metadata not copied")
                && w.to_lowercase().contains("the file's location")),
            "{ext}: {w:?}"
        );
        // Stream counts: an mp4's chapter track is written anew from the chapters.
        assert_eq!(
            b["streams"].as_array().unwrap().len(),
            a["streams"].as_array().unwrap().len(),
            "{ext}"
        );
        if ext == "mp4" {
            assert_eq!(
                fates(&report),
                [pair("video", "encoded"), pair("data", "rebuilt")]
            );
        }
        // A location is a warning: --strict fails.
        let (ok, _, stderr) = run(
            &target,
            &input,
            &d.join(format!("strict.{ext}")),
            &["--strict"],
        );
        assert!(
            !ok && stderr.contains("--strict") && stderr.contains("location"),
            "{stderr}"
        );
    }
}

#[test]
fn a_timecode_track_is_kept_in_mp4_and_warned_of_in_mkv() {
    let Some((dir, target)) = scratch_with_target("a_timecode_track") else {
        return;
    };
    let d = dir.path();
    let input = d.join("tc.mp4");
    make("-i {} -timecode 01:00:00:00 -c copy {}", &[&clip(), &input]);
    let a = ffprobe(&input);
    let data = streams_of(&a, "data");
    assert_eq!(data.len(), 1);
    assert_eq!(data[0]["codec_tag_string"], "tmcd");

    let out = d.join("out.mp4");
    let report = run_ok_report(&target, &input, &out, &["--strict"]);
    let b = ffprobe(&out);
    let data = streams_of(&b, "data");
    assert_eq!(data.len(), 1, "{b}");
    assert_eq!(data[0]["codec_tag_string"], "tmcd");
    assert_eq!(tag(&data[0], "timecode").as_deref(), Some("01:00:00:00"));
    assert_eq!(
        b["streams"].as_array().unwrap().len(),
        a["streams"].as_array().unwrap().len()
    );
    assert_eq!(report["streams"][1]["fate"], "rebuilt");

    // Matroska holds no data stream: warned of, the timecode kept as the video's tag.
    let mkv = d.join("out.mkv");
    let report = run_ok_report(&target, &input, &mkv, &[]);
    let w = warnings(&report);
    assert!(
        w.iter()
            .any(|w| w.contains("stream 1 (data tmcd") && w.contains("timecode track")),
        "{w:?}"
    );
    let m = ffprobe(&mkv);
    assert!(streams_of(&m, "data").is_empty());
    let video = &streams_of(&m, "video")[0];
    assert_eq!(tag(video, "timecode").as_deref(), Some("01:00:00:00"));
}

#[test]
fn a_subtitle_the_container_cannot_hold_is_warned_of_by_name_and_strict_fails() {
    let Some((dir, target)) = scratch_with_target("a_subtitle_the_container_cannot_hold") else {
        return;
    };
    let d = dir.path();
    let srt = write(d, "a.srt", SRT.as_bytes());
    let input = d.join("in.mkv");
    make(
        "-i {} -i {} -map 0 -map 1 -c copy -metadata:s:s:0 language=fra {}",
        &[&clip(), &srt, &input],
    );
    let out = d.join("out.mp4");
    let report = run_ok_report(&target, &input, &out, &[]);
    let w = warnings(&report);
    assert!(
        w.iter().any(
            |w| w.contains("stream 1 (subtitle subrip, language fra) is not copied")
                && w.contains("mp4 cannot hold subrip")
                && w.contains(".mkv")
        ),
        "{w:?}"
    );
    assert_eq!(report["streams"][1]["fate"], "dropped");
    assert!(streams_of(&ffprobe(&out), "subtitle").is_empty());
    let (ok, _, stderr) = run(&target, &input, &d.join("strict.mp4"), &["--strict"]);
    assert!(!ok, "{stderr}");
    assert!(
        stderr.contains("--strict") && stderr.contains("subrip"),
        "{stderr}"
    );
}

#[test]
fn other_video_streams_and_cover_art_are_never_copied() {
    let Some((dir, target)) = scratch_with_target("other_video_streams_and_cover_art") else {
        return;
    };
    let d = dir.path();
    let input = d.join("two.mp4");
    // A second camera (the same clip, smaller) and the target photo as cover art.
    make(
        "-i {} -i {} -i {} -map 0 -map 1:v -map 2 -c:v:0 copy -c:v:1 libx264 -preset ultrafast \
         -s:v:1 160x120 -c:v:2 mjpeg -disposition:v:2 attached_pic {}",
        &[&clip(), &clip(), &samples().join("target.png"), &input],
    );
    let a = ffprobe(&input);
    assert_eq!(streams_of(&a, "video").len(), 3);
    // Matroska could hold both: privacy, not the container, leaves them out.
    let out = d.join("out.mkv");
    let report = run_ok_report(&target, &input, &out, &[]);
    let videos = streams_of(&ffprobe(&out), "video");
    assert_eq!(videos.len(), 1);
    assert_eq!(videos[0]["width"], 480, "the de-identified clip");
    let w = warnings(&report);
    assert!(
        w.iter()
            .any(|w| w.contains("stream 1 (video h264)") && w.contains("may show a face")),
        "{w:?}"
    );
    assert!(
        w.iter()
            .any(|w| w.contains("stream 2 (attached picture mjpeg)")
                && w.contains("may show a face")),
        "{w:?}"
    );
    assert_eq!(
        fates(&report),
        [
            pair("video", "encoded"),
            pair("video", "dropped"),
            pair("video", "dropped")
        ]
    );
}
