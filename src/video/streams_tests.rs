//! The rules of `streams.rs` (what is copied, what is dropped and why, the metadata filter), and a
//! round trip through real FFmpeg: audio, subtitles and chapters copied, counted and reported.

use super::*;
use crate::video::probe;
use crate::video::tests::{fast, ffmpeg_cli, have_ffmpeg, lavfi_clip, pipe_through, s, tmp};
use crate::video::EncoderSettings;

fn stream(index: usize, kind: StreamKind, codec: &str) -> InputStream {
    InputStream {
        index,
        kind,
        codec: codec.into(),
        ..InputStream::default()
    }
}

fn rules(muxer: &str) -> Rules<'_> {
    Rules {
        input: "in.mp4",
        muxer,
        video: 0,
        copy_audio: true,
        copy_streams: true,
        chapters: false,
        timecode: None,
    }
}

const MKV: Option<(&str, &str)> = Some(("mkv", "matroska"));

#[test]
fn what_the_muxer_holds_is_copied_and_what_it_cannot_is_dropped_with_advice() {
    let r = rules("mp4");
    let srt = stream(2, StreamKind::Subtitle, "subrip");
    let mov_text = stream(2, StreamKind::Subtitle, "mov_text");
    assert_eq!(
        decide(&mov_text, &r, Some(true), None),
        (Fate::Copied, None)
    );
    let (fate, why) = decide(&srt, &r, Some(false), MKV);
    assert_eq!(fate, Fate::Dropped);
    let why = why.unwrap();
    assert!(why.contains("mp4 cannot hold subrip") && why.contains(".mkv (-f matroska)"));
    // A muxer that does not say: audio is tried (as before), a subtitle is not.
    let ts = rules("mpegts");
    let aac = stream(1, StreamKind::Audio, "aac");
    assert_eq!(decide(&aac, &ts, None, None).0, Fate::Copied);
    let (fate, why) = decide(&srt, &ts, None, MKV);
    assert_eq!(fate, Fate::Dropped);
    assert!(why.unwrap().contains("does not say"));
    // Audio a container cannot hold: the advice names --no-audio.
    let pcm = stream(1, StreamKind::Audio, "pcm_s16le");
    assert!(decide(&pcm, &r, Some(false), MKV)
        .1
        .unwrap()
        .contains("--no-audio"));
    // A codec FFmpeg does not know is never copied, whatever the muxer says.
    let unknown = InputStream {
        tag: "mebx".into(),
        ..stream(3, StreamKind::Data, "none")
    };
    let (fate, why) = decide(&unknown, &ts, Some(true), None);
    assert_eq!(fate, Fate::Dropped);
    assert!(why.unwrap().contains("tag mebx"));
    assert!(unknown.describe().contains("data mebx"));
}

#[test]
fn other_video_streams_and_pictures_are_never_copied() {
    let r = rules("matroska");
    assert_eq!(
        decide(&stream(0, StreamKind::Video, "h264"), &r, Some(true), None).0,
        Fate::Encoded
    );
    let (fate, why) = decide(&stream(1, StreamKind::Video, "h264"), &r, Some(true), MKV);
    assert_eq!(fate, Fate::Dropped);
    let why = why.unwrap();
    assert!(
        why.contains("may show a face") && why.contains("-i in.mp4 -map 0:1"),
        "{why}"
    );
    let cover = InputStream {
        attached_pic: true,
        ..stream(2, StreamKind::Video, "mjpeg")
    };
    let (fate, why) = decide(&cover, &r, Some(true), None);
    assert_eq!(fate, Fate::Dropped);
    assert!(why.unwrap().contains("attached picture"));
    assert_eq!(cover.describe(), "stream 2 (attached picture mjpeg)");
}

#[test]
fn no_audio_leaves_audio_out_quietly_but_keeps_subtitles() {
    let r = Rules {
        copy_audio: false,
        ..rules("matroska")
    };
    let aac = stream(1, StreamKind::Audio, "aac");
    assert_eq!(decide(&aac, &r, Some(true), None).0, Fate::Left);
    let srt = stream(2, StreamKind::Subtitle, "subrip");
    assert_eq!(decide(&srt, &r, Some(true), None).0, Fate::Copied);
    // An output that copies nothing (a live recording) warns of each stream.
    let live = Rules {
        copy_streams: false,
        ..rules("matroska")
    };
    assert_eq!(decide(&aac, &live, Some(true), None).0, Fate::Dropped);
    assert_eq!(decide(&srt, &live, Some(true), None).0, Fate::Dropped);
}

#[test]
fn attachments_go_to_matroska_only_and_need_a_file_name() {
    let font = InputStream {
        filename: Some("font.ttf".into()),
        ..stream(3, StreamKind::Attachment, "ttf")
    };
    assert_eq!(
        decide(&font, &rules("matroska"), Some(false), None).0,
        Fate::Copied
    );
    let (fate, why) = decide(&font, &rules("mp4"), Some(false), MKV);
    assert_eq!(fate, Fate::Dropped);
    assert!(why.unwrap().contains("mp4 cannot hold attachments"));
    assert_eq!(font.describe(), "stream 3 (attachment ttf font.ttf)");
    let nameless = InputStream {
        filename: None,
        ..font
    };
    assert_eq!(
        decide(&nameless, &rules("matroska"), Some(false), None).0,
        Fate::Dropped
    );
}

#[test]
fn timecode_tracks_chapter_tracks_and_telemetry() {
    let tmcd = InputStream {
        tag: "tmcd".into(),
        ..stream(1, StreamKind::Data, "none")
    };
    let with_tc = |muxer| Rules {
        timecode: Some("01:00:00:00"),
        ..rules(muxer)
    };
    assert_eq!(
        decide(&tmcd, &with_tc("mp4"), Some(false), None).0,
        Fate::Rebuilt
    );
    let (fate, why) = decide(&tmcd, &with_tc("matroska"), Some(false), None);
    assert_eq!(fate, Fate::Dropped);
    assert!(why.unwrap().contains("kept as a tag"));
    assert_eq!(
        decide(&tmcd, &rules("mp4"), Some(false), None).0,
        Fate::Dropped
    );
    let chapters = InputStream {
        discarded: true,
        ..stream(1, StreamKind::Data, "bin_data")
    };
    let with_chapters = Rules {
        chapters: true,
        ..rules("mp4")
    };
    assert_eq!(
        decide(&chapters, &with_chapters, Some(true), None).0,
        Fate::Rebuilt
    );
    assert_eq!(
        decide(&chapters, &rules("mp4"), Some(true), None).0,
        Fate::Dropped
    );
    for gps in [
        InputStream {
            tag: "gpmd".into(),
            ..stream(3, StreamKind::Data, "bin_data")
        },
        InputStream {
            handler: Some("GPS track".into()),
            ..stream(3, StreamKind::Data, "bin_data")
        },
        stream(3, StreamKind::Data, "klv"),
    ] {
        let (fate, why) = decide(&gps, &rules("mp4"), Some(true), None);
        assert_eq!(fate, Fate::Dropped, "{gps:?}");
        assert!(why.unwrap().contains("GPS"));
    }
    assert_eq!(
        decide(
            &stream(3, StreamKind::Data, "bin_data"),
            &rules("mp4"),
            Some(true),
            None
        )
        .0,
        Fate::Copied
    );
}

#[test]
fn location_keys_are_filtered_out_and_named() {
    for key in [
        "location",
        "location-eng",
        "com.apple.quicktime.location.ISO6709",
        "com.apple.quicktime.location.accuracy.horizontal",
        "GPSCoordinates",
        "LOCATION",
        "gps_altitude",
    ] {
        assert!(is_location_key(key), "{key}");
    }
    for key in [
        "title",
        "language",
        "handler_name",
        "comment",
        "creation_time",
    ] {
        assert!(!is_location_key(key), "{key}");
    }
    let (kept, located) = filter_metadata(
        [
            ("title", "My film"),
            ("location", "+48.8584+002.2945/"),
            ("ENCODER", "Lavf59"),
            ("fat_note", "kept"),
            ("com.apple.quicktime.location.ISO6709", "+48.85+002.29/"),
        ],
        &["encoder"],
    );
    assert_eq!(
        kept,
        [
            ("title".to_string(), "My film".to_string()),
            ("fat_note".to_string(), "kept".to_string())
        ]
    );
    assert_eq!(
        located,
        ["location", "com.apple.quicktime.location.ISO6709"]
    );
}

#[test]
fn subtitles_and_chapters_are_copied_counted_and_reported() {
    if !have_ffmpeg() {
        return;
    }
    let dir = tmp();
    let d = dir.path();
    let av = lavfi_clip(d, "av.mp4", &[]);
    let srt = d.join("a.srt");
    std::fs::write(
        &srt,
        "1\n00:00:00,100 --> 00:00:00,400\nOne\n\n2\n00:00:00,500 --> 00:00:00,900\nTwo\n",
    )
    .unwrap();
    let chapters = d.join("chapters.txt");
    std::fs::write(
        &chapters,
        ";FFMETADATA1\ntitle=Clip\nlocation=+48.85+002.29/\n\n[CHAPTER]\nTIMEBASE=1/1000\nSTART=0\nEND=500\ntitle=A\n\n[CHAPTER]\nTIMEBASE=1/1000\nSTART=500\nEND=1000\ntitle=B\n",
    )
    .unwrap();
    let input = d.join("in.mkv");
    ffmpeg_cli(&[
        "-i",
        s(&av),
        "-i",
        s(&srt),
        "-i",
        s(&chapters),
        "-map",
        "0",
        "-map",
        "1",
        "-map_metadata",
        "2",
        "-map_chapters",
        "2",
        "-c",
        "copy",
        s(&input),
    ]);
    let before = probe(s(&input)).expect("probe input");
    let (subs, sub_packets) = before.count(StreamKind::Subtitle);
    assert_eq!((subs, sub_packets, before.chapters), (1, 2, 2));

    let out = d.join("out.mkv");
    let stats = pipe_through(&input, &out, &fast());
    let after = probe(s(&out)).expect("probe output");
    assert_eq!(after.streams.len(), before.streams.len());
    assert_eq!(after.count(StreamKind::Subtitle), (1, 2));
    assert_eq!(
        after.count(StreamKind::Audio),
        before.count(StreamKind::Audio)
    );
    assert_eq!(after.chapters, 2);
    assert_eq!(stats.subtitle_packets, 2);
    assert_eq!(stats.audio_packets, before.audio_packets);
    let fates: Vec<(StreamKind, Fate, u64)> = stats
        .streams
        .iter()
        .map(|o| (o.kind, o.fate, o.packets))
        .collect();
    assert_eq!(
        fates,
        [
            (StreamKind::Video, Fate::Encoded, stats.packets),
            (StreamKind::Audio, Fate::Copied, before.audio_packets),
            (StreamKind::Subtitle, Fate::Copied, 2),
        ]
    );

    // mp4 holds no subrip: the subtitle is dropped (and said so), the audio still copied; without
    // audio the subtitle stays.
    let stats = pipe_through(&input, &d.join("out.mp4"), &fast());
    assert_eq!(stats.streams[2].fate, Fate::Dropped);
    assert!(stats.streams[2]
        .reason
        .as_deref()
        .unwrap()
        .contains("mp4 cannot hold subrip"));
    assert_eq!(
        (stats.subtitle_packets, stats.audio_packets),
        (0, before.audio_packets)
    );
    let quiet = EncoderSettings {
        copy_audio: false,
        ..fast()
    };
    let stats = pipe_through(&input, &d.join("mute.mkv"), &quiet);
    assert_eq!((stats.subtitle_packets, stats.audio_packets), (2, 0));
    assert_eq!(stats.streams[1].fate, Fate::Left);
}
