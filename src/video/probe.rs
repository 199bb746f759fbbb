//! Probing without decoding: what streams a file has and how many packets each carries, and the video
//! timestamps in presentation order. Tests compare an input and an output with it (same frames, same
//! instants, audio, subtitles and chapters kept).

use ffmpeg::{media, Packet};
use ffmpeg_next as ffmpeg;

use super::ffi;
use super::{ffmpeg_url, Rational, StreamKind, VideoError};

/// One stream of a probed file.
#[derive(Debug, Clone)]
pub struct StreamProbe {
    pub index: usize,
    pub kind: StreamKind,
    /// FFmpeg's codec name (`h264`, `aac`, …).
    pub codec: String,
    pub time_base: Rational,
    /// Packets stored.
    pub packets: u64,
    /// Of those, packets the demuxer marks as discarded (outside an mp4 edit list, e.g. AAC priming).
    pub discarded: u64,
    /// The stream's own duration in seconds when the container says.
    pub duration_s: Option<f64>,
}

/// What [`probe`] found.
#[derive(Debug, Clone)]
pub struct ProbeInfo {
    pub streams: Vec<StreamProbe>,
    /// The container's duration in seconds when known.
    pub duration_s: Option<f64>,
    /// The best video stream's index.
    pub video_stream: usize,
    pub video_time_base: Rational,
    pub width: usize,
    pub height: usize,
    /// Video packets of the best video stream that are not discarded (one per shown frame for the
    /// usual codecs).
    pub video_frames: u64,
    /// Their pts, sorted (presentation order), in `video_time_base`; packets without pts are left out.
    pub video_pts: Vec<i64>,
    pub audio_streams: usize,
    /// Packets stored in all audio streams (discarded ones included: they are part of what is kept).
    pub audio_packets: u64,
    /// Chapters.
    pub chapters: usize,
    /// Display rotation of the video stream in degrees (counterclockwise), 0 when none.
    pub rotation: f64,
}

impl ProbeInfo {
    /// The first video stream's probe.
    pub fn video(&self) -> Option<&StreamProbe> {
        self.streams.get(self.video_stream)
    }

    /// The streams of `kind` and the packets stored in them (as `audio_streams`, `audio_packets`).
    pub fn count(&self, kind: StreamKind) -> (usize, u64) {
        self.streams
            .iter()
            .filter(|s| s.kind == kind)
            .fold((0, 0), |(n, p), s| (n + 1, p + s.packets))
    }
}

/// Reads every packet of `path` (`-` is stdin) without decoding and counts them per stream.
pub fn probe(path: &str) -> Result<ProbeInfo, VideoError> {
    let mut input = ffi::open_input(&ffmpeg_url(path, "pipe:0"), None, &[]).map_err(|message| {
        VideoError::Open {
            path: path.to_string(),
            message,
        }
    })?;
    let video = input
        .streams()
        .best(media::Type::Video)
        .ok_or_else(|| VideoError::NoVideo {
            path: path.to_string(),
        })?;
    let video_stream = video.index();
    let rotation = ffi::stream_display_rotation(&video).unwrap_or(0.0);
    let (width, height) = {
        let params = video.parameters();
        // SAFETY: `params` wraps the stream's valid codec parameters, kept alive by the context.
        unsafe {
            (
                (*params.as_ptr()).width.max(0) as usize,
                (*params.as_ptr()).height.max(0) as usize,
            )
        }
    };
    let mut streams: Vec<StreamProbe> = input
        .streams()
        .map(|s| {
            let params = s.parameters();
            let kind = StreamKind::of(params.medium());
            let tb: Rational = s.time_base().into();
            StreamProbe {
                index: s.index(),
                kind,
                codec: params.id().name().to_string(),
                time_base: tb,
                packets: 0,
                discarded: 0,
                duration_s: Some(s.duration())
                    .filter(|&d| d > 0 && d != ffmpeg::ffi::AV_NOPTS_VALUE)
                    .map(|d| d as f64 * tb.as_f64()),
            }
        })
        .collect();
    let duration_s = Some(input.duration())
        .filter(|&d| d > 0)
        .map(|d| d as f64 / f64::from(ffmpeg::ffi::AV_TIME_BASE));

    let mut video_pts = Vec::new();
    let mut packet = Packet::empty();
    loop {
        ffi::packet_unref(&mut packet);
        match packet.read(&mut input) {
            Ok(()) => {}
            Err(ffmpeg::Error::Eof) => break,
            Err(e) => {
                return Err(VideoError::Other {
                    path: path.to_string(),
                    message: format!("reading packets: {e}"),
                })
            }
        }
        let Some(s) = streams.get_mut(packet.stream()) else {
            continue;
        };
        s.packets += 1;
        if ffi::packet_is_discard(&packet) {
            s.discarded += 1;
            continue;
        }
        if s.index == video_stream {
            if let Some(pts) = packet.pts() {
                video_pts.push(pts);
            }
        }
    }
    video_pts.sort_unstable();
    let chapters = input.nb_chapters() as usize;
    let v = &streams[video_stream];
    let mut info = ProbeInfo {
        video_time_base: v.time_base,
        video_frames: v.packets - v.discarded,
        video_stream,
        width,
        height,
        video_pts,
        audio_streams: 0,
        audio_packets: 0,
        chapters,
        duration_s,
        rotation,
        streams: std::mem::take(&mut streams),
    };
    (info.audio_streams, info.audio_packets) = info.count(StreamKind::Audio);
    Ok(info)
}
