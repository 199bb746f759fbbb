//! Encoding and muxing: libx264 (by default) into any container, with the input's other streams,
//! chapters and metadata copied as `streams.rs` decides.
//!
//! The encoder's time base is the input stream's, and each frame's pts is passed through unchanged, so
//! a variable-frame-rate input comes out with the same frames at the same instants. Packets are
//! rescaled to whatever time base the muxer chose for each stream and written interleaved. One AVFrame
//! is reused for every frame. [`Encoder::finish`] flushes the encoder and writes the trailer; dropping
//! an unfinished encoder only logs a warning (the file is then incomplete).

use std::time::Instant;

use ffmpeg::format::context::{Input, Output};
use ffmpeg::format::Pixel;
use ffmpeg::{codec, color, encoder, frame, media, picture, Dictionary, Packet};
use ffmpeg_next as ffmpeg;

use super::decode::ColorTags;
use super::ffi;
use super::streams::{self, Route};
use super::{ffmpeg_url, Decoder, Passthrough, StreamKind, StreamOutcome, VideoError, VideoInfo};
use crate::frame::{ColorMatrix, ColorRange, ColorSpec, Yuv420};

/// How to encode.
#[derive(Debug, Clone)]
pub struct EncoderSettings {
    /// The encoder's FFmpeg name.
    pub codec: String,
    /// x264 preset (`ultrafast` … `placebo`).
    pub preset: String,
    /// x264 constant rate factor (0..=51).
    pub crf: u32,
    /// Encoder threads (0 = FFmpeg's choice).
    pub threads: usize,
    /// The container (`mp4`, `matroska`, …); from the output's extension when `None`.
    pub format: Option<String>,
    /// Copy the input's audio streams.
    pub copy_audio: bool,
    /// Copy the input's other streams (subtitles, data, attachments; audio as `copy_audio` says),
    /// chapters and metadata, as far as the container can hold them, warning of the rest. `false`
    /// keeps only the video, warning of each other stream (live recordings, which drop frames).
    pub copy_streams: bool,
    /// Live use: low latency (zerolatency tune, no B-frames), and a container that stays playable
    /// up to its last second or so if the process is killed (fragmented MP4/MOV, a fragment at least
    /// every second; Matroska clusters of at most a second; every packet flushed).
    pub low_latency: bool,
}

impl Default for EncoderSettings {
    fn default() -> Self {
        EncoderSettings {
            codec: "libx264".into(),
            preset: "veryfast".into(),
            crf: 20,
            threads: 0,
            format: None,
            copy_audio: true,
            copy_streams: true,
            low_latency: false,
        }
    }
}

/// Statistics of a finished encode.
#[derive(Debug, Clone, Default)]
pub struct EncodeStats {
    /// Video frames sent to the encoder.
    pub frames: u64,
    /// Video packets written.
    pub packets: u64,
    /// Bytes of video packets written.
    pub bytes: u64,
    /// Audio (passthrough) packets written.
    pub audio_packets: u64,
    /// Subtitle packets written.
    pub subtitle_packets: u64,
    /// Data stream packets written.
    pub data_packets: u64,
    /// Each input stream and what became of it, with the packets written of it (empty for an
    /// output of frames that come from no input).
    pub streams: Vec<StreamOutcome>,
    /// Frames whose pts was missing or not increasing and had to be replaced.
    pub fixed_pts: u64,
}

/// Statistics of [`transcode_reference`].
#[derive(Debug, Clone, Default)]
pub struct TranscodeStats {
    pub frames: u64,
    /// Wall-clock time from opening the input to the written trailer.
    pub seconds: f64,
    pub fps: f64,
}

/// mov-family muxers, which must fragment to write to a pipe.
const MOV_MUXERS: [&str; 8] = ["mov", "mp4", "3gp", "3g2", "psp", "ipod", "ismv", "f4v"];

/// The muxer's options: a mov-family muxer fragments when it cannot seek (a pipe) and, live, always;
/// live outputs are written in pieces of at most a second and flushed packet by packet, so that a
/// recording killed at any moment still plays up to its last second or so.
fn header_options(muxer: &str, seekable: bool, settings: &EncoderSettings) -> Dictionary<'static> {
    let mut opts = Dictionary::new();
    let mov = MOV_MUXERS.contains(&muxer);
    if mov && (!seekable || settings.low_latency) {
        opts.set("movflags", "frag_keyframe+empty_moov+default_base_moof");
    }
    if settings.low_latency {
        if mov {
            opts.set("frag_duration", "1000000");
        }
        if muxer == "matroska" || muxer == "webm" {
            opts.set("cluster_time_limit", "1000");
        }
        opts.set("flush_packets", "1");
    }
    opts
}

/// An open output. Dropping it without [`Encoder::finish`] leaves an unfinished file.
pub struct Encoder {
    path: String,
    output: Output,
    encoder: encoder::Video,
    video_index: usize,
    encoder_time_base: ffmpeg::Rational,
    video_time_base: ffmpeg::Rational,
    /// For each input stream index, its output stream, that stream's time base and its kind.
    routes: Vec<Option<Route>>,
    /// The input stream encoded.
    video_in: Option<usize>,
    width: usize,
    height: usize,
    frame: frame::Video,
    packet: Packet,
    last_pts: Option<i64>,
    /// The pts step for a frame without pts: one frame at the input's average rate.
    step: i64,
    stats: EncodeStats,
    finished: bool,
}

/// What is wrong with an output's settings (see [`check_settings`]), each naming what to change.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SettingsError {
    /// No container for the output's name, or none of the name given.
    #[error("{0}")]
    Container(String),
    /// No such encoder, or not one for video in 4:2:0.
    #[error("{0}")]
    Codec(String),
    /// The encoder refuses the preset (or crf).
    #[error("{0}")]
    Preset(String),
}

/// The presets of x264 and x265, for messages.
const X264_PRESETS: &str =
    "ultrafast, superfast, veryfast, faster, fast, medium, slow, slower, veryslow, placebo";

/// Checks, before any work, that FFmpeg can write `path` (`-`: stdout) with `settings`: a container
/// for its name (or `settings.format`; without `path`, only `settings.format` if given), the
/// encoder, and that the encoder opens with the preset and crf, as [`Encoder::create`] opens it (on
/// a 64x64 frame; a few milliseconds).
pub fn check_settings(path: Option<&str>, settings: &EncoderSettings) -> Result<(), SettingsError> {
    let format = settings.format.as_deref();
    let muxer = match (path, format) {
        (Some("-"), None) => {
            return Err(SettingsError::Container(
                "stdout needs an explicit container format (e.g. matroska, mp4, mpegts)".into(),
            ))
        }
        (Some(p), _) => ffi::has_muxer(&ffmpeg_url(p, "pipe:1"), format),
        (None, Some(_)) => ffi::has_muxer("", format),
        (None, None) => Ok(true),
    }
    .map_err(SettingsError::Container)?;
    if !muxer {
        return Err(SettingsError::Container(match format {
            Some(f) => {
                format!("FFmpeg has no container format {f:?} (`ffmpeg -muxers` lists them)")
            }
            None => "FFmpeg knows no container for this file name: end it in .mp4, .mkv, .mov, \
                     .webm, .avi …"
                .into(),
        }));
    }
    let codec = video_encoder(&settings.codec).map_err(SettingsError::Codec)?;
    let x264_like = is_x264_like(&settings.codec);
    // x264 prints an unknown preset's name itself, before FFmpeg's log can be quieted.
    if x264_like
        && !X264_PRESETS
            .split(", ")
            .any(|p| p.eq_ignore_ascii_case(&settings.preset))
    {
        return Err(SettingsError::Preset(format!(
            "{} has no preset {:?}; its presets are {X264_PRESETS}",
            settings.codec, settings.preset
        )));
    }
    let shape = Shape {
        width: 64,
        height: 64,
        time_base: ffmpeg::Rational::new(1, 25),
        frame_rate: Some(ffmpeg::Rational::new(25, 1)),
        tags: color_tags_of(ColorSpec::default()),
        global_header: false,
    };
    super::log::quietly(|| open_video(codec, &shape, settings))
        .map(drop)
        .map_err(|e| {
            SettingsError::Preset(if x264_like {
                format!(
                    "{} does not open with preset {:?} and crf {} ({e}); its presets are \
                     {X264_PRESETS}",
                    settings.codec, settings.preset, settings.crf
                )
            } else {
                format!("{} does not open: {e}", settings.codec)
            })
        })
}

/// The encoder named `name`, if it is a video encoder that takes 4:2:0 YUV frames.
fn video_encoder(name: &str) -> Result<ffmpeg::Codec, String> {
    let c_name = ffi::c_string("encoder", name)?;
    let codec = encoder::find_by_name(c_name.to_str().unwrap_or_default()).ok_or_else(|| {
        format!("FFmpeg has no encoder {name:?} (`ffmpeg -encoders` lists them; the default is libx264)")
    })?;
    if codec.medium() != media::Type::Video {
        return Err(format!("{name:?} is not a video encoder"));
    }
    if let Some(mut formats) = codec.video().ok().and_then(|v| v.formats()) {
        if !formats.any(|f| f == Pixel::YUV420P || f == Pixel::YUVJ420P) {
            return Err(format!(
                "the encoder {name:?} does not take 4:2:0 YUV frames, which fat writes: choose one \
                 that does (libx264, libx265, libvpx-vp9, libaom-av1, mpeg4, mjpeg, ffv1 …; \
                 `ffmpeg -h encoder=NAME` lists an encoder's pixel formats)"
            ));
        }
    }
    Ok(codec)
}

fn is_x264_like(codec: &str) -> bool {
    matches!(codec, "libx264" | "libx265" | "libx264rgb")
}

/// The input whose other streams an output copies.
struct Source<'a> {
    input: &'a Input,
    /// The input's name in messages.
    name: &'a str,
    /// The input stream that is encoded.
    video: usize,
}

/// The frames an encoder is opened for.
struct Shape {
    width: usize,
    height: usize,
    time_base: ffmpeg::Rational,
    frame_rate: Option<ffmpeg::Rational>,
    tags: ColorTags,
    /// The container wants the codec's headers out of band.
    global_header: bool,
}

/// `codec` opened for frames of `shape` with `settings`, as every encoder of fat is opened.
fn open_video(
    codec: ffmpeg::Codec,
    shape: &Shape,
    settings: &EncoderSettings,
) -> Result<encoder::Video, ffmpeg::Error> {
    let mut enc = codec::Context::new_with_codec(codec).encoder().video()?;
    enc.set_width(shape.width as u32);
    enc.set_height(shape.height as u32);
    enc.set_format(Pixel::YUV420P);
    enc.set_time_base(shape.time_base);
    enc.set_frame_rate(shape.frame_rate);
    enc.set_color_range(shape.tags.range);
    enc.set_colorspace(shape.tags.space);
    enc.set_color_primaries(shape.tags.primaries);
    enc.set_color_transfer_characteristic(shape.tags.transfer);
    // Frame threads add a frame of latency per thread; live use wants slices instead.
    let kind = if settings.low_latency {
        codec::threading::Type::Slice
    } else {
        codec::threading::Type::Frame
    };
    enc.set_threading(codec::threading::Config {
        kind,
        count: settings.threads,
        ..Default::default()
    });
    if shape.global_header {
        enc.set_flags(codec::Flags::GLOBAL_HEADER);
    }
    let mut opts = Dictionary::new();
    opts.set("preset", &settings.preset);
    opts.set("crf", &settings.crf.to_string());
    if settings.low_latency {
        enc.set_max_b_frames(0);
        opts.set("tune", "zerolatency");
    }
    if codec.id() == codec::Id::MJPEG && shape.tags.range != color::Range::JPEG {
        // MJPEG is full range by the standard; the input's limited range is kept and tagged.
        enc.compliance(codec::Compliance::Unofficial);
    }
    enc.open_as_with(codec, opts)
}

impl Encoder {
    /// Creates the output `path` (`-` is stdout) for frames shaped like `input`'s, with the input's
    /// other streams, chapters and metadata copied as far as the container holds them (audio when
    /// `settings.copy_audio`; none when not `settings.copy_streams`); each stream left out is
    /// warned of.
    pub fn create(
        path: &str,
        input: &Decoder,
        settings: &EncoderSettings,
    ) -> Result<Encoder, VideoError> {
        let tags = output_color_tags(input.color_tags(), input.info().color.range);
        let source = Source {
            input: input.input(),
            name: if input.path() == "-" {
                "stdin"
            } else {
                input.path()
            },
            video: input.video_stream(),
        };
        Self::create_inner(path, input.info(), tags, Some(source), settings)
    }

    /// Creates an output for frames described by `info` that come from no input (synthetic frames):
    /// no audio, and colour tags stating `info.color` explicitly.
    pub fn create_for(
        path: &str,
        info: &VideoInfo,
        settings: &EncoderSettings,
    ) -> Result<Encoder, VideoError> {
        Self::create_inner(path, info, color_tags_of(info.color), None, settings)
    }

    fn create_inner(
        path: &str,
        info: &VideoInfo,
        tags: ColorTags,
        source: Option<Source>,
        settings: &EncoderSettings,
    ) -> Result<Encoder, VideoError> {
        let open_err = |message: String| VideoError::Open {
            path: path.to_string(),
            message,
        };
        let enc_err = |message: String| VideoError::Encode {
            path: path.to_string(),
            message,
        };
        if path == "-" && settings.format.is_none() {
            return Err(open_err(
                "stdout needs an explicit container format (e.g. matroska, mp4, mpegts)".into(),
            ));
        }
        let mut output = ffi::open_output(&ffmpeg_url(path, "pipe:1"), settings.format.as_deref())
            .map_err(open_err)?;
        if info.width == 0 || info.height == 0 {
            return Err(enc_err(format!(
                "invalid frame size {}x{}",
                info.width, info.height
            )));
        }
        let (width, height) = (info.width, info.height);

        let codec = video_encoder(&settings.codec).map_err(enc_err)?;
        let time_base: ffmpeg::Rational = info.time_base.into();
        let global_header = output
            .format()
            .flags()
            .contains(ffmpeg::format::Flags::GLOBAL_HEADER);
        let shape = Shape {
            width,
            height,
            time_base,
            frame_rate: info.frame_rate.map(ffmpeg::Rational::from),
            tags,
            global_header,
        };
        let encoder = open_video(codec, &shape, settings).map_err(|e| {
            enc_err(if is_x264_like(&settings.codec) {
                format!(
                    "cannot open {} (preset {:?}, crf {}): {e}",
                    settings.codec, settings.preset, settings.crf
                )
            } else {
                format!("cannot open the encoder {}: {e}", settings.codec)
            })
        })?;

        let video_index = {
            let mut ost = output
                .add_stream(codec)
                .map_err(|e| enc_err(format!("cannot add the video stream: {e}")))?;
            ost.set_parameters(&encoder);
            ost.set_time_base(time_base);
            if let Some(rate) = info.frame_rate {
                ost.set_avg_frame_rate(ffmpeg::Rational::from(rate));
            }
            if info.rotation != 0.0 {
                ffi::set_stream_display_rotation(&mut ost, info.rotation).map_err(enc_err)?;
            }
            ost.index()
        };

        let map = match &source {
            Some(src) => streams::map_streams(
                &mut output,
                src.input,
                src.name,
                (src.video, video_index),
                settings.copy_audio,
                settings.copy_streams,
            )
            .map_err(enc_err)?,
            None => streams::StreamMap::default(),
        };
        let (mut routes, outcomes) = (map.routes, map.outcomes);

        let muxer = output.format().name().to_string();
        let header_opts = header_options(&muxer, ffi::output_is_seekable(&output), settings);
        output.write_header_with(header_opts).map_err(|e| {
            enc_err(format!(
                "cannot write the {muxer} header: {e}{}",
                streams::refused_hint(&outcomes)
            ))
        })?;
        // The muxer may have chosen other time bases than the ones asked for.
        let stream_tb = |i: usize| output.stream(i).map(|s| s.time_base());
        let video_time_base = stream_tb(video_index).unwrap_or(time_base);
        for route in routes.iter_mut().flatten() {
            route.time_base = stream_tb(route.index).unwrap_or(route.time_base);
        }

        let step = info
            .frame_rate
            .filter(|r| r.num > 0 && r.den > 0)
            .map(|r| {
                let inv = ffmpeg::Rational::new(r.den, r.num);
                ffmpeg::Rescale::rescale(&1i64, inv, time_base).max(1)
            })
            .unwrap_or(1);
        Ok(Encoder {
            path: path.to_string(),
            output,
            encoder,
            video_index,
            encoder_time_base: time_base,
            video_time_base,
            routes,
            video_in: source.as_ref().map(|s| s.video),
            width,
            height,
            frame: frame::Video::new(Pixel::YUV420P, width as u32, height as u32),
            packet: Packet::empty(),
            last_pts: None,
            step,
            stats: EncodeStats {
                streams: outcomes,
                ..EncodeStats::default()
            },
            finished: false,
        })
    }

    /// Encodes one frame with its pts in the input stream's time base, then muxes the passthrough
    /// packets. Returns the image for reuse.
    ///
    /// A pts that is missing becomes the previous one plus one frame at the average rate (0 for the
    /// first frame); one that does not increase becomes the previous one plus 1 tick: the smallest
    /// change that keeps the encoder's timestamps strictly increasing. Both are counted in
    /// [`EncodeStats::fixed_pts`].
    pub fn write(
        &mut self,
        image: Yuv420,
        pts: Option<i64>,
        passthrough: Vec<Passthrough>,
    ) -> Result<Yuv420, VideoError> {
        if image.width != self.width || image.height != self.height {
            return Err(self.err(format!(
                "frame {} is {}x{}, expected {}x{}",
                self.stats.frames, image.width, image.height, self.width, self.height
            )));
        }
        let (cw, ch) = Yuv420::chroma_dims(self.width, self.height);
        if image.y.len() != self.width * self.height
            || image.u.len() != cw * ch
            || image.v.len() != cw * ch
        {
            return Err(self.err(format!(
                "frame {}: plane sizes do not match {}x{}",
                self.stats.frames, self.width, self.height
            )));
        }
        ffi::frame_make_writable(&mut self.frame).map_err(|m| self.err(m))?;
        let (w, h) = (self.width, self.height);
        for (plane, src, pw, ph) in [
            (0, &image.y, w, h),
            (1, &image.u, cw, ch),
            (2, &image.v, cw, ch),
        ] {
            let stride = self.frame.stride(plane);
            let dst = self.frame.data_mut(plane);
            for (row, line) in src.chunks_exact(pw).take(ph).enumerate() {
                dst[row * stride..row * stride + pw].copy_from_slice(line);
            }
        }
        let pts = self.next_pts(pts);
        self.frame.set_pts(Some(pts));
        self.encoder
            .send_frame(&self.frame)
            .map_err(|e| self.err(format!("frame {}: {e}", self.stats.frames)))?;
        self.stats.frames += 1;
        self.drain_video()?;
        self.write_passthrough(passthrough)?;
        Ok(image)
    }

    /// Muxes passthrough packets that come with no frame (the end of the input). Packets of streams
    /// that are not copied are dropped.
    pub fn write_passthrough(&mut self, passthrough: Vec<Passthrough>) -> Result<(), VideoError> {
        for mut p in passthrough {
            let Some(Some(route)) = self.routes.get(p.stream_index).copied() else {
                continue;
            };
            p.packet
                .rescale_ts(ffmpeg::Rational::from(p.time_base), route.time_base);
            p.packet.set_stream(route.index);
            p.packet.set_position(-1);
            if p.packet.size() == 0 {
                continue;
            }
            p.packet.write_interleaved(&mut self.output).map_err(|e| {
                self.err(format!(
                    "writing a packet of input stream {} ({}): {e}",
                    p.stream_index,
                    route.kind.name()
                ))
            })?;
            match route.kind {
                StreamKind::Audio => self.stats.audio_packets += 1,
                StreamKind::Subtitle => self.stats.subtitle_packets += 1,
                _ => self.stats.data_packets += 1,
            }
            if let Some(o) = self.stats.streams.get_mut(p.stream_index) {
                o.packets += 1;
            }
        }
        Ok(())
    }

    /// What has been written so far.
    pub fn stats(&self) -> &EncodeStats {
        &self.stats
    }

    /// Flushes the encoder, writes the trailer and closes the output.
    pub fn finish(mut self) -> Result<EncodeStats, VideoError> {
        // Whatever happens next, this encoder has been finished explicitly: no warning in Drop.
        self.finished = true;
        self.encoder
            .send_eof()
            .map_err(|e| self.err(format!("flushing: {e}")))?;
        self.drain_video()?;
        self.output
            .write_trailer()
            .map_err(|e| self.err(format!("writing the trailer: {e}")))?;
        if let Some(o) = self.video_in.and_then(|i| self.stats.streams.get_mut(i)) {
            o.packets = self.stats.packets;
        }
        Ok(self.stats.clone())
    }

    /// Sends a decoded yuv420p frame (of the output's size) to the encoder as it is: the plain
    /// transcode path of [`transcode_reference`].
    fn write_frame(
        &mut self,
        frame: &mut frame::Video,
        pts: Option<i64>,
    ) -> Result<(), VideoError> {
        if frame.width() as usize != self.width || frame.height() as usize != self.height {
            return Err(self.err(format!(
                "frame {} has another size than the stream",
                self.stats.frames
            )));
        }
        let pts = self.next_pts(pts);
        frame.set_pts(Some(pts));
        // The decoder's picture types would force the input's GOP onto the encoder.
        frame.set_kind(picture::Type::None);
        if frame.format() == Pixel::YUVJ420P {
            frame.set_format(Pixel::YUV420P);
        }
        self.encoder
            .send_frame(frame)
            .map_err(|e| self.err(format!("frame {}: {e}", self.stats.frames)))?;
        self.stats.frames += 1;
        self.drain_video()
    }

    fn next_pts(&mut self, pts: Option<i64>) -> i64 {
        let fixed = match (pts, self.last_pts) {
            (Some(p), None) => p,
            (Some(p), Some(last)) if p > last => p,
            (Some(p), Some(last)) => {
                if self.stats.fixed_pts == 0 {
                    tracing::warn!(
                        "video {}: pts {p} after {last} does not increase; using {}",
                        self.path,
                        last + 1
                    );
                }
                self.stats.fixed_pts += 1;
                last + 1
            }
            (None, last) => {
                self.stats.fixed_pts += 1;
                last.map_or(0, |l| l + self.step)
            }
        };
        self.last_pts = Some(fixed);
        fixed
    }

    /// Writes every packet the encoder has ready.
    fn drain_video(&mut self) -> Result<(), VideoError> {
        loop {
            match self.encoder.receive_packet(&mut self.packet) {
                Ok(()) => {}
                Err(ffmpeg::Error::Eof)
                | Err(ffmpeg::Error::Other {
                    errno: ffmpeg::error::EAGAIN,
                }) => return Ok(()),
                Err(e) => return Err(self.err(format!("receiving a packet: {e}"))),
            }
            self.packet.set_stream(self.video_index);
            self.packet
                .rescale_ts(self.encoder_time_base, self.video_time_base);
            self.stats.packets += 1;
            self.stats.bytes += self.packet.size() as u64;
            self.packet
                .write_interleaved(&mut self.output)
                .map_err(|e| VideoError::Encode {
                    path: self.path.clone(),
                    message: format!("writing a video packet: {e}"),
                })?;
        }
    }

    fn err(&self, message: String) -> VideoError {
        VideoError::Encode {
            path: self.path.clone(),
            message,
        }
    }
}

impl Encoder {
    /// Gives the output up without finishing it (after an error elsewhere: the caller removes the
    /// file), so that dropping it does not warn about an incomplete output.
    pub fn abandon(mut self) {
        self.finished = true;
    }
}

impl Drop for Encoder {
    fn drop(&mut self) {
        if !self.finished {
            tracing::warn!(
                "video {}: encoder dropped without finish() after {} frames; the output is incomplete",
                self.path,
                self.stats.frames
            );
        }
    }
}

/// The input's colour tags, except that an untagged full-range input is tagged full range: the output
/// is plain yuv420p, which players would otherwise read as limited.
fn output_color_tags(tags: ColorTags, range: ColorRange) -> ColorTags {
    let range = match (tags.range, range) {
        (color::Range::Unspecified, ColorRange::Full) => color::Range::JPEG,
        (r, _) => r,
    };
    ColorTags { range, ..tags }
}

/// Explicit tags for a colour spec: BT.709 or SMPTE 170M (BT.601) matrix, primaries and transfer.
fn color_tags_of(spec: ColorSpec) -> ColorTags {
    let (space, primaries, transfer) = match spec.matrix {
        ColorMatrix::Bt709 => (
            color::Space::BT709,
            color::Primaries::BT709,
            color::TransferCharacteristic::BT709,
        ),
        ColorMatrix::Bt601 => (
            color::Space::SMPTE170M,
            color::Primaries::SMPTE170M,
            color::TransferCharacteristic::SMPTE170M,
        ),
    };
    let range = match spec.range {
        ColorRange::Limited => color::Range::MPEG,
        ColorRange::Full => color::Range::JPEG,
    };
    ColorTags {
        range,
        space,
        primaries,
        transfer,
    }
}

/// The speed reference: a plain decode + encode of `input` into `output` with `settings`, each decoded
/// frame going to the encoder as it is (converted only when it is not yuv420p), no face work and no
/// copy into [`Yuv420`]. Stops after `max_frames` when given.
pub fn transcode_reference(
    input: &str,
    output: &str,
    settings: &EncoderSettings,
    max_frames: Option<u64>,
) -> Result<TranscodeStats, VideoError> {
    let start = Instant::now();
    let mut decoder = Decoder::open(input, None)?;
    let mut encoder = Encoder::create(output, &decoder, settings)?;
    let mut frames = 0u64;
    while max_frames.is_none_or(|m| frames < m) && decoder.advance()? {
        let pts = decoder.decoded_timestamp();
        let frame = decoder.yuv420p()?;
        encoder.write_frame(frame, pts)?;
        encoder.write_passthrough(decoder.take_passthrough())?;
        decoder.count_frame();
        frames += 1;
    }
    if max_frames.is_none_or(|m| frames < m) {
        encoder.write_passthrough(decoder.take_passthrough())?;
    }
    encoder.finish()?;
    let seconds = start.elapsed().as_secs_f64();
    Ok(TranscodeStats {
        frames,
        seconds,
        fps: if seconds > 0.0 {
            frames as f64 / seconds
        } else {
            0.0
        },
    })
}
