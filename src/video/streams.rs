//! What of an input besides the video an output keeps: its other streams, chapters and metadata.
//!
//! fat re-encodes one video stream. So that nothing else is lost on the way, every other stream the
//! output container can hold (FFmpeg's `avformat_query_codec`) is stream-copied: audio, subtitles,
//! data streams, attachments (Matroska fonts, which carry their bytes in the codec parameters and
//! have no packets); and so are the chapters, the container's metadata and each copied stream's
//! (language, title, handler, disposition). A stream that is not copied is named in a warning saying
//! why and what to do, so that `--strict` and the run's report see it; one left out at the user's
//! asking (`--no-audio`) only in the log.
//!
//! Two privacy rules come before any container's abilities. No other video stream is copied (a
//! second camera angle, cover art): it may show a face that fat did not de-identify. And nothing
//! that tells where the person filmed was: metadata keys naming a location or GPS position are left
//! out, and so are telemetry tracks (GoPro `gpmd`, `camm`, KLV), with a warning.
//!
//! [`decide`] and [`filter_metadata`] are the rules, pure and unit-tested; [`map_streams`] applies
//! them to an FFmpeg output before its header is written.

use ffmpeg::format::context::{Input, Output};
use ffmpeg::format::stream::{Disposition, Stream};
use ffmpeg::{codec, encoder, media, Dictionary, Discard};
use ffmpeg_next as ffmpeg;
use serde::Serialize;

use super::ffi;

/// The kind of a stream.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum StreamKind {
    Video,
    Audio,
    Subtitle,
    /// Timed data that is neither picture, sound nor text (a timecode track, telemetry).
    Data,
    /// A file carried in the container (a Matroska font), with no packets.
    Attachment,
    /// A stream FFmpeg knows no kind for (`unknown` in messages and reports).
    #[default]
    #[serde(rename = "unknown")]
    Other,
}

impl StreamKind {
    pub fn of(medium: media::Type) -> StreamKind {
        match medium {
            media::Type::Video => StreamKind::Video,
            media::Type::Audio => StreamKind::Audio,
            media::Type::Subtitle => StreamKind::Subtitle,
            media::Type::Data => StreamKind::Data,
            media::Type::Attachment => StreamKind::Attachment,
            media::Type::Unknown => StreamKind::Other,
        }
    }

    /// Whether the stream has packets to carry to the muxer (attachments have none, and no other
    /// video stream is copied).
    pub fn has_passthrough(self) -> bool {
        matches!(
            self,
            StreamKind::Audio | StreamKind::Subtitle | StreamKind::Data
        )
    }

    pub fn name(self) -> &'static str {
        match self {
            StreamKind::Video => "video",
            StreamKind::Audio => "audio",
            StreamKind::Subtitle => "subtitle",
            StreamKind::Data => "data",
            StreamKind::Attachment => "attachment",
            StreamKind::Other => "unknown",
        }
    }
}

/// What became of an input stream in the output.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Fate {
    /// The video stream that fat de-identified and encoded.
    Encoded,
    /// Stream-copied.
    Copied,
    /// Not copied as a stream, but what it carries is kept another way (an mp4 chapter track as the
    /// chapters; a QuickTime timecode track rewritten by the muxer from the video's timecode).
    Rebuilt,
    /// Left out at the user's asking (`--no-audio`): logged, not warned.
    Left,
    /// Left out, with a warning.
    Dropped,
}

/// One input stream and what became of it: the run report's `streams`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct StreamOutcome {
    /// The stream's index in the input.
    pub index: usize,
    pub kind: StreamKind,
    /// FFmpeg's codec name (`aac`, `subrip`, `ttf`, `none` when FFmpeg does not know it).
    pub codec: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub language: Option<String>,
    pub fate: Fate,
    /// Why it was not copied, or how it was kept.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// Packets copied (video: packets written).
    pub packets: u64,
}

/// An input stream as the rules see it.
#[derive(Debug, Clone, Default)]
pub(super) struct InputStream {
    pub index: usize,
    pub kind: StreamKind,
    /// FFmpeg's codec name, `none` when it has no codec id.
    pub codec: String,
    /// The codec tag as text (`tmcd`, `gpmd`), empty when none.
    pub tag: String,
    pub language: Option<String>,
    pub title: Option<String>,
    pub handler: Option<String>,
    /// A picture attached to the file (cover art), not a video.
    pub attached_pic: bool,
    /// The demuxer reads none of its packets (an mp4 chapter track).
    pub discarded: bool,
    /// An attachment's `filename` tag.
    pub filename: Option<String>,
}

impl InputStream {
    fn of(stream: &Stream) -> InputStream {
        let params = stream.parameters();
        let meta = stream.metadata();
        let tag = |key: &str| {
            meta.iter()
                .find(|(k, _)| k.eq_ignore_ascii_case(key))
                .map(|(_, v)| v.to_string())
                .filter(|v| !v.is_empty())
        };
        InputStream {
            index: stream.index(),
            kind: StreamKind::of(params.medium()),
            codec: params.id().name().to_string(),
            tag: ffi::codec_tag(stream),
            language: tag("language").filter(|l| l != "und"),
            title: tag("title"),
            handler: tag("handler_name"),
            attached_pic: stream.disposition().contains(Disposition::ATTACHED_PIC),
            discarded: stream.discard() == Discard::All,
            filename: tag("filename"),
        }
    }

    /// `stream 2 (subtitle subrip, language fra)`.
    pub fn describe(&self) -> String {
        let what = if self.attached_pic {
            "attached picture"
        } else {
            self.kind.name()
        };
        let codec = if self.codec == "none" && !self.tag.is_empty() {
            self.tag.clone()
        } else {
            self.codec.clone()
        };
        let file = match (&self.filename, self.kind) {
            (Some(f), StreamKind::Attachment) => format!(" {f}"),
            _ => String::new(),
        };
        let language = self
            .language
            .as_ref()
            .map(|l| format!(", language {l}"))
            .unwrap_or_default();
        format!("stream {} ({what} {codec}{file}{language})", self.index)
    }
}

/// What the output is and what it was asked to keep.
#[derive(Debug, Clone)]
pub(super) struct Rules<'a> {
    /// The input's name, for advice.
    pub input: &'a str,
    /// The muxer's FFmpeg name (`mp4`, `matroska`, `mpegts` …).
    pub muxer: &'a str,
    /// The input stream fat encodes.
    pub video: usize,
    pub copy_audio: bool,
    pub copy_streams: bool,
    /// The input has chapters, and they are copied.
    pub chapters: bool,
    /// The output video stream's `timecode` tag, when it has one.
    pub timecode: Option<&'a str>,
}

/// mov and mp4 write a timecode track of their own for a video stream with a `timecode` tag.
const TIMECODE_MUXERS: [&str; 2] = ["mov", "mp4"];

/// Containers to suggest, by extension and muxer name, in order.
const SUGGESTED: [(&str, &str); 3] = [("mkv", "matroska"), ("mp4", "mp4"), ("mov", "mov")];

/// Codec tags and codecs of telemetry tracks, which may hold GPS positions.
const TELEMETRY_TAGS: [&str; 2] = ["gpmd", "camm"];
const TELEMETRY_CODECS: [&str; 1] = ["klv"];

/// What becomes of stream `s` of an input written with `rules`: its fate and the reason (for
/// anything but a copy). `holds` is whether the output muxer can hold the stream's codec (`None`:
/// it does not say); `elsewhere` a container extension that can, with its muxer name, for advice.
pub(super) fn decide(
    s: &InputStream,
    rules: &Rules,
    holds: Option<bool>,
    elsewhere: Option<(&str, &str)>,
) -> (Fate, Option<String>) {
    let dropped = |why: String| (Fate::Dropped, Some(why));
    let muxer = rules.muxer;
    let advice = match elsewhere {
        Some((ext, fmt)) => format!("; to keep it, write .{ext} (-f {fmt}) instead"),
        None => "; neither mkv, mp4 nor mov holds it".to_string(),
    };
    let kind = s.kind;
    if s.index == rules.video {
        return (Fate::Encoded, None);
    }
    if kind == StreamKind::Video {
        return dropped(if s.attached_pic {
            "an attached picture (cover art) may show a face that fat did not de-identify".into()
        } else {
            format!(
                "another video stream may show a face that fat did not de-identify (fat \
                 de-identifies one video stream, stream {}); to de-identify this one too, take it \
                 out (ffmpeg -i {} -map 0:{} -c copy video{}.mkv) and give it to fat",
                rules.video, rules.input, s.index, s.index
            )
        });
    }
    if !rules.copy_streams {
        return dropped(
            "this output keeps only the video (a live recording drops frames to keep up, so no \
             other stream would stay in step)"
                .into(),
        );
    }
    if s.discarded {
        return if kind == StreamKind::Data && rules.chapters {
            (
                Fate::Rebuilt,
                Some("the input's chapter track: the chapters are copied as chapters".into()),
            )
        } else {
            dropped("the input's demuxer reads none of its packets".into())
        };
    }
    if kind == StreamKind::Audio && !rules.copy_audio {
        return (Fate::Left, Some("--no-audio".into()));
    }
    let says_gps = |v: &Option<String>| {
        v.as_deref()
            .is_some_and(|v| is_location_key(v) || v.to_ascii_lowercase().contains("telemetry"))
    };
    if TELEMETRY_TAGS.contains(&s.tag.as_str())
        || TELEMETRY_CODECS.contains(&s.codec.as_str())
        || (kind == StreamKind::Data && (says_gps(&s.handler) || says_gps(&s.title)))
    {
        return dropped(
            "a telemetry track may hold GPS positions, which tell where the person filmed was"
                .into(),
        );
    }
    if kind == StreamKind::Data && s.tag == "tmcd" {
        return match rules.timecode {
            Some(tc) if TIMECODE_MUXERS.contains(&muxer) => (
                Fate::Rebuilt,
                Some(format!(
                    "{muxer} writes a timecode track of its own from the video's timecode {tc}"
                )),
            ),
            Some(tc) => dropped(format!(
                "{muxer} cannot hold a timecode track (its timecode {tc} is kept as a tag of the \
                 video stream); to keep the track, write .mov or .mp4 instead"
            )),
            None => dropped(format!(
                "{muxer} cannot copy a timecode track; to keep it, write .mov or .mp4 instead"
            )),
        };
    }
    match kind {
        StreamKind::Attachment if muxer != "matroska" => dropped(format!(
            "{muxer} cannot hold attachments; to keep it, write .mkv (-f matroska) instead"
        )),
        StreamKind::Attachment if s.filename.is_none() => {
            dropped("the attachment has no file name, which matroska needs".into())
        }
        StreamKind::Attachment => (Fate::Copied, None),
        StreamKind::Other => dropped("FFmpeg knows no kind for it, so it cannot be copied".into()),
        _ if s.codec == "none" => dropped(format!(
            "FFmpeg does not know its codec{}, so no container can copy it",
            if s.tag.is_empty() {
                String::new()
            } else {
                format!(" (tag {})", s.tag)
            }
        )),
        _ => match holds {
            Some(true) => (Fate::Copied, None),
            // The muxer does not say: audio is tried, as it always was (the header fails if not).
            None if kind == StreamKind::Audio => (Fate::Copied, None),
            None => dropped(format!(
                "{muxer} does not say whether it can hold {}{}",
                s.codec, advice
            )),
            Some(false) => dropped(format!(
                "{muxer} cannot hold {}{}{}",
                s.codec,
                advice,
                if kind == StreamKind::Audio {
                    ", or give --no-audio to leave the audio out without this warning"
                } else {
                    ""
                }
            )),
        },
    }
}

/// Whether a metadata key names a place: it contains `location` or `gps` (any case), as QuickTime's
/// `location` and `com.apple.quicktime.location.ISO6709`, or a camera's `GPSCoordinates`.
pub fn is_location_key(key: &str) -> bool {
    let key = key.to_ascii_lowercase();
    key.contains("location") || key.contains("gps")
}

/// Metadata to copy: every entry except location keys (returned apart, to be warned of) and the
/// keys in `skip` (any case: those the output writes itself, such as `encoder`).
pub fn filter_metadata<'a>(
    entries: impl IntoIterator<Item = (&'a str, &'a str)>,
    skip: &[&str],
) -> (Vec<(String, String)>, Vec<String>) {
    let mut kept = Vec::new();
    let mut located = Vec::new();
    for (k, v) in entries {
        if is_location_key(k) {
            located.push(k.to_string());
        } else if !skip.iter().any(|s| s.eq_ignore_ascii_case(k)) {
            kept.push((k.to_string(), v.to_string()));
        }
    }
    (kept, located)
}

/// For each input stream, where its packets go.
#[derive(Debug, Clone, Copy)]
pub(super) struct Route {
    /// The output stream.
    pub index: usize,
    pub time_base: ffmpeg::Rational,
    pub kind: StreamKind,
}

/// What [`map_streams`] set up (nothing, for an output of frames that come from no input).
#[derive(Default)]
pub(super) struct StreamMap {
    /// By input stream index: the output stream of its packets, for copied streams with packets.
    pub routes: Vec<Option<Route>>,
    /// By input stream index: what became of it.
    pub outcomes: Vec<StreamOutcome>,
}

/// Adds to `output` (whose video stream `video_out`, encoding input stream `video_in`, is added and
/// whose header is not written) a copy of each of `input`'s streams that `decide` keeps, the
/// input's chapters and metadata, and the input video's metadata on the video stream; warns of
/// every stream and location key left out, naming the input as `input_name`.
pub(super) fn map_streams(
    output: &mut Output,
    input: &Input,
    input_name: &str,
    (video_in, video_out): (usize, usize),
    copy_audio: bool,
    copy_streams: bool,
) -> Result<StreamMap, String> {
    let muxer = output.format().name().to_string();
    let mut located: Vec<String> = Vec::new();
    let mut note = |keys: Vec<String>, scope: &str| {
        if !keys.is_empty() {
            located.push(format!("{scope} {}", keys.join(", ")));
        }
    };

    let mut timecode = None;
    if copy_streams {
        let (kept, loc) = filter_metadata(input.metadata().iter(), &["encoder"]);
        note(loc, "the file's");
        output.set_metadata(kept.iter().collect());
        if let Some(ist) = input.stream(video_in) {
            let (kept, loc) =
                filter_metadata(ist.metadata().iter(), &["encoder", "rotate", "duration"]);
            note(loc, &format!("stream {video_in}'s"));
            timecode = kept
                .iter()
                .find(|(k, _)| k.eq_ignore_ascii_case("timecode"))
                .map(|(_, v)| v.clone());
            if let Some(mut ost) = output.stream_mut(video_out) {
                ost.set_metadata(kept.iter().collect());
            }
        }
        copy_chapters(output, input, &mut note)?;
    }
    let rules = Rules {
        input: input_name,
        muxer: &muxer,
        video: video_in,
        copy_audio,
        copy_streams,
        chapters: copy_streams && input.nb_chapters() > 0,
        timecode: timecode.as_deref(),
    };

    let mut routes = vec![None; input.nb_streams() as usize];
    let mut outcomes = Vec::new();
    for ist in input.streams() {
        let s = InputStream::of(&ist);
        let id = ist.parameters().id();
        let holds = ffi::output_holds(output, id);
        let elsewhere = SUGGESTED
            .into_iter()
            .filter(|(_, m)| *m != muxer)
            .find(|(_, m)| {
                if s.kind == StreamKind::Attachment {
                    *m == "matroska"
                } else {
                    ffi::muxer_holds(m, id) == Some(true)
                }
            });
        let (fate, reason) = decide(&s, &rules, holds, elsewhere);
        match (fate, &reason) {
            (Fate::Dropped, Some(why)) => {
                tracing::warn!("video {input_name}: {} is not copied: {why}", s.describe())
            }
            (Fate::Left | Fate::Rebuilt, Some(why)) => tracing::info!(
                "video {input_name}: {} is not copied as a stream: {why}",
                s.describe()
            ),
            _ => {}
        }
        if fate == Fate::Copied {
            let (kept, loc) = filter_metadata(ist.metadata().iter(), &[]);
            note(loc, &format!("stream {}'s", s.index));
            let mut ost = output
                .add_stream(encoder::find(codec::Id::None))
                .map_err(|e| format!("cannot add a stream for input {}: {e}", s.describe()))?;
            ost.set_parameters(ist.parameters());
            ffi::clear_codec_tag(&mut ost);
            ost.set_time_base(ist.time_base());
            ost.set_metadata(kept.iter().collect::<Dictionary>());
            ffi::set_disposition(&mut ost, ist.disposition().bits());
            if s.kind.has_passthrough() {
                routes[s.index] = Some(Route {
                    index: ost.index(),
                    time_base: ist.time_base(),
                    kind: s.kind,
                });
            }
        }
        outcomes.push(StreamOutcome {
            index: s.index,
            kind: s.kind,
            codec: s.codec.clone(),
            language: s.language.clone(),
            fate,
            reason,
            packets: 0,
        });
    }
    if !located.is_empty() {
        tracing::warn!(
            "video {input_name}: metadata not copied, as a location tells where the person \
             filmed was: {}",
            located.join("; ")
        );
    }
    Ok(StreamMap { routes, outcomes })
}

/// For an output whose header failed: the copied streams that the container may have refused.
pub(super) fn refused_hint(outcomes: &[StreamOutcome]) -> String {
    let copied: Vec<String> = outcomes
        .iter()
        .filter(|o| o.fate == Fate::Copied)
        .map(|o| format!("stream {} ({} {})", o.index, o.kind.name(), o.codec))
        .collect();
    if copied.is_empty() {
        return String::new();
    }
    format!(
        " (the container may not hold a stream copied from the input: {}; give --no-audio or \
         write another container, e.g. .mkv)",
        copied.join(", ")
    )
}

/// Copies the input's chapters (start, end, time base and metadata, less location keys).
fn copy_chapters(
    output: &mut Output,
    input: &Input,
    note: &mut impl FnMut(Vec<String>, &str),
) -> Result<(), String> {
    for ch in input.chapters() {
        let (kept, loc) = filter_metadata(ch.metadata().iter(), &[]);
        note(loc, &format!("chapter {}'s", ch.index() + 1));
        let title = kept
            .iter()
            .find(|(k, _)| k == "title")
            .map_or("", |(_, v)| v.as_str());
        let (start, end) = (ch.start(), ch.end().max(ch.start()));
        let mut out = output
            .add_chapter(ch.id(), ch.time_base(), start, end, title)
            .map_err(|e| format!("cannot copy chapter {}: {e}", ch.index() + 1))?;
        for (k, v) in kept.iter().filter(|(k, _)| k != "title") {
            out.set_metadata(k, v);
        }
    }
    Ok(())
}

#[cfg(test)]
#[path = "streams_tests.rs"]
mod tests;
