//! Decoding: demux, decode the best video stream, convert to YUV 4:2:0 when needed, and pass the
//! packets of the audio, subtitle and data streams through (whether they are copied is the encoder's
//! choice: `streams.rs`).
//!
//! The decoder is driven as FFmpeg's send/receive state machine: `EAGAIN` from `receive_frame` means
//! "feed another packet", the end of the input sends the flush (EOF) and then drains the frames still
//! inside the decoder (frame threading keeps several). Timestamps stay integers in the stream's time
//! base. Packets the decoder rejects as invalid data are skipped with a warning, as the `ffmpeg` CLI
//! does, so a damaged or truncated file ends cleanly at its last decodable frame; an input that cannot
//! even be opened (no `moov`, not a video) is a [`VideoError::Open`].

use ffmpeg::format::context::Input;
use ffmpeg::format::Pixel;
use ffmpeg::{codec, color, frame, media, Packet};
use ffmpeg_next as ffmpeg;

use super::ffi::{self, Scaler};
use super::{ffmpeg_url, Rational, StreamKind, VideoError, VideoInfo};
use crate::frame::{ColorMatrix, ColorRange, ColorSpec, Yuv420};

/// A packet of a non-video stream (audio, subtitle, data), carried to the muxer unchanged.
pub struct Passthrough {
    pub(super) packet: Packet,
    pub(super) stream_index: usize,
    pub(super) time_base: Rational,
    pub(super) kind: StreamKind,
}

impl Passthrough {
    /// The index of the packet's stream in the input.
    pub fn stream_index(&self) -> usize {
        self.stream_index
    }

    /// The kind of the packet's stream.
    pub fn kind(&self) -> StreamKind {
        self.kind
    }

    /// The time base of the packet's timestamps (its input stream's).
    pub fn time_base(&self) -> Rational {
        self.time_base
    }

    /// The packet's presentation timestamp in [`Passthrough::time_base`].
    pub fn pts(&self) -> Option<i64> {
        self.packet.pts()
    }
}

impl std::fmt::Debug for Passthrough {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Passthrough")
            .field("stream_index", &self.stream_index)
            .field("kind", &self.kind)
            .field("time_base", &self.time_base)
            .field("pts", &self.packet.pts())
            .field("size", &self.packet.size())
            .finish()
    }
}

/// One decoded video frame.
pub struct DecodedFrame {
    /// 0-based index in output order (frames come out of the decoder in display order).
    pub index: u64,
    /// Presentation timestamp (FFmpeg's best-effort timestamp) in the stream's time base
    /// (`VideoInfo::time_base`).
    pub pts: Option<i64>,
    /// Duration in the stream's time base when known.
    pub duration: Option<i64>,
    pub image: Yuv420,
    /// Passthrough packets (audio, subtitles, data) read since the previous frame.
    pub passthrough: Vec<Passthrough>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    /// Packets are being read and sent.
    Reading,
    /// The input ended and the flush was sent; frames still come out.
    Draining,
    /// The decoder returned EOF.
    Done,
}

/// The colour tags of the input stream as FFmpeg has them, copied to the output unchanged.
#[derive(Debug, Clone, Copy)]
pub(super) struct ColorTags {
    pub range: color::Range,
    pub space: color::Space,
    pub primaries: color::Primaries,
    pub transfer: color::TransferCharacteristic,
}

/// An opened input.
pub struct Decoder {
    path: String,
    input: Input,
    decoder: ffmpeg::decoder::Video,
    stream_index: usize,
    /// For each input stream whose packets ride along as passthrough (audio, subtitles, data), its
    /// time base and kind.
    passthrough_streams: Vec<Option<(Rational, StreamKind)>>,
    info: VideoInfo,
    tags: ColorTags,
    state: State,
    packet: Packet,
    decoded: frame::Video,
    converted: Option<frame::Video>,
    scaler: Option<Scaler>,
    pending: Vec<Passthrough>,
    index: u64,
    skipped_packets: u64,
}

impl Decoder {
    /// Opens a file, a URL, a device, or `-` for stdin; `format` forces the input format (e.g. `v4l2`,
    /// `lavfi`, `matroska`).
    pub fn open(path: &str, format: Option<&str>) -> Result<Decoder, VideoError> {
        Self::open_with_options(path, format, &[])
    }

    /// [`Decoder::open`] with demuxer/device options (e.g. `video_size=640x480`, `framerate=30`).
    pub fn open_with_options(
        path: &str,
        format: Option<&str>,
        options: &[(String, String)],
    ) -> Result<Decoder, VideoError> {
        let open_err = |message: String| VideoError::Open {
            path: path.to_string(),
            message,
        };
        let input =
            ffi::open_input(&ffmpeg_url(path, "pipe:0"), format, options).map_err(open_err)?;

        let stream =
            input
                .streams()
                .best(media::Type::Video)
                .ok_or_else(|| VideoError::NoVideo {
                    path: path.to_string(),
                })?;
        let stream_index = stream.index();
        let time_base: Rational = stream.time_base().into();
        let mut ctx = codec::Context::from_parameters(stream.parameters())
            .map_err(|e| open_err(format!("video stream {stream_index}: {e}")))?;
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        ctx.set_threading(codec::threading::Config {
            kind: codec::threading::Type::Frame,
            count: threads,
            ..Default::default()
        });
        let mut dec = ctx.decoder();
        dec.set_packet_time_base(stream.time_base());
        let decoder = dec
            .video()
            .map_err(|e| open_err(format!("video stream {stream_index}: no decoder: {e}")))?;
        if decoder.width() == 0 || decoder.height() == 0 {
            return Err(open_err(format!(
                "video stream {stream_index} has no frame size"
            )));
        }

        let frame_rate = Some(stream.avg_frame_rate())
            .filter(|r| r.numerator() > 0 && r.denominator() > 0)
            .map(Rational::from);
        let frames = Some(stream.frames()).filter(|&n| n > 0).map(|n| n as u64);
        let rotation = ffi::stream_display_rotation(&stream)
            .or_else(|| {
                // The `rotate` tag is clockwise, the display matrix counterclockwise.
                stream
                    .metadata()
                    .get("rotate")
                    .and_then(|r| r.trim().parse::<f64>().ok())
                    .map(|r| -r)
            })
            .unwrap_or(0.0);
        let duration_s = Some(input.duration())
            .filter(|&d| d > 0)
            .map(|d| d as f64 / f64::from(ffmpeg::ffi::AV_TIME_BASE));

        let passthrough_streams: Vec<Option<(Rational, StreamKind)>> = input
            .streams()
            .map(|s| {
                let kind = StreamKind::of(s.parameters().medium());
                kind.has_passthrough()
                    .then(|| (Rational::from(s.time_base()), kind))
            })
            .collect();
        let count = |kind| {
            passthrough_streams
                .iter()
                .filter(|s| s.is_some_and(|(_, k)| k == kind))
                .count()
        };
        let (audio_streams, subtitle_streams) =
            (count(StreamKind::Audio), count(StreamKind::Subtitle));

        let tags = ColorTags {
            range: decoder.color_range(),
            space: decoder.color_space(),
            primaries: decoder.color_primaries(),
            transfer: decoder.color_transfer_characteristic(),
        };
        let (width, height) = (decoder.width() as usize, decoder.height() as usize);
        let color = color_spec(tags.space, tags.range, decoder.format(), height);
        let info = VideoInfo {
            width,
            height,
            time_base,
            frame_rate,
            duration_s,
            frames,
            audio_streams,
            subtitle_streams,
            color,
            rotation,
        };
        Ok(Decoder {
            path: path.to_string(),
            input,
            decoder,
            stream_index,
            passthrough_streams,
            info,
            tags,
            state: State::Reading,
            packet: Packet::empty(),
            decoded: frame::Video::empty(),
            converted: None,
            scaler: None,
            pending: Vec::new(),
            index: 0,
            skipped_packets: 0,
        })
    }

    /// The path or URL this decoder was opened with (`-` for stdin).
    pub fn path(&self) -> &str {
        &self.path
    }

    pub fn info(&self) -> &VideoInfo {
        &self.info
    }

    /// The next frame, or `None` at the end of the input. `recycled` is an image of the right size to
    /// reuse (so that steady state allocates nothing); one of another size is dropped.
    pub fn next_frame(
        &mut self,
        recycled: Option<Yuv420>,
    ) -> Result<Option<DecodedFrame>, VideoError> {
        if !self.advance()? {
            return Ok(None);
        }
        let (pts, duration) = (
            self.decoded.timestamp(),
            Some(self.decoded.packet().duration).filter(|&d| d > 0),
        );
        let (w, h) = (self.info.width, self.info.height);
        let mut image = match recycled {
            Some(img) if img.width == w && img.height == h && fits(&img) => img,
            _ => Yuv420::new(w, h),
        };
        let src = self.yuv420p()?;
        let (cw, ch) = Yuv420::chroma_dims(w, h);
        copy_plane(&mut image.y, w, h, src.data(0), src.stride(0));
        copy_plane(&mut image.u, cw, ch, src.data(1), src.stride(1));
        copy_plane(&mut image.v, cw, ch, src.data(2), src.stride(2));
        let frame = DecodedFrame {
            index: self.index,
            pts,
            duration,
            image,
            passthrough: std::mem::take(&mut self.pending),
        };
        self.index += 1;
        Ok(Some(frame))
    }

    /// Passthrough packets left after the last frame (call after `next_frame` returned `None`).
    pub fn take_passthrough(&mut self) -> Vec<Passthrough> {
        std::mem::take(&mut self.pending)
    }

    /// Packets skipped because the decoder rejected them as invalid data.
    pub fn skipped_packets(&self) -> u64 {
        self.skipped_packets
    }

    /// The best-effort timestamp of the frame last returned by `advance`.
    pub(super) fn decoded_timestamp(&self) -> Option<i64> {
        self.decoded.timestamp()
    }

    /// The index of the input stream decoded.
    pub(super) fn video_stream(&self) -> usize {
        self.stream_index
    }

    pub(super) fn input(&self) -> &Input {
        &self.input
    }

    pub(super) fn color_tags(&self) -> ColorTags {
        self.tags
    }

    /// Runs the decoder until it outputs a frame (into `self.decoded`): `Ok(false)` at the end.
    pub(super) fn advance(&mut self) -> Result<bool, VideoError> {
        loop {
            if self.state == State::Done {
                return Ok(false);
            }
            match self.decoder.receive_frame(&mut self.decoded) {
                Ok(()) => return Ok(true),
                Err(ffmpeg::Error::Eof) => {
                    self.state = State::Done;
                    return Ok(false);
                }
                Err(ffmpeg::Error::Other {
                    errno: ffmpeg::error::EAGAIN,
                }) => {
                    if self.state == State::Draining {
                        // A drained decoder answers EOF; EAGAIN here would spin forever.
                        self.state = State::Done;
                        return Ok(false);
                    }
                }
                Err(ffmpeg::Error::InvalidData) => {
                    self.skipped_packets += 1;
                    tracing::warn!(
                        "video {}: a frame after {} could not be decoded; skipped",
                        self.path,
                        self.index
                    );
                    continue;
                }
                Err(e) => return Err(self.decode_err(format!("receiving a frame: {e}"))),
            }
            self.feed()?;
        }
    }

    /// Reads one packet: video goes to the decoder, audio, subtitles and data to the pending
    /// passthrough, the end of the input sends the flush.
    fn feed(&mut self) -> Result<(), VideoError> {
        ffi::packet_unref(&mut self.packet);
        match self.packet.read(&mut self.input) {
            Ok(()) => {}
            Err(ffmpeg::Error::Eof) => {
                self.state = State::Draining;
                // SAFETY: the pointer is only compared, never dereferenced.
                if super::log::take_ended_early(unsafe { self.input.as_ptr() })
                    && first_time_cut(&self.path)
                {
                    tracing::warn!(
                        "video {}: the input ended early (cut short or truncated): the output \
                         ends where the input was cut",
                        self.path
                    );
                }
                return match self.decoder.send_eof() {
                    // A truncated last packet: what was decoded before it stands.
                    Ok(()) | Err(ffmpeg::Error::InvalidData) => Ok(()),
                    Err(e) => Err(self.decode_err(format!("flushing: {e}"))),
                };
            }
            Err(ffmpeg::Error::Other {
                errno: ffmpeg::error::EAGAIN,
            }) => {
                // Non-blocking devices have nothing yet.
                std::thread::sleep(std::time::Duration::from_millis(2));
                return Ok(());
            }
            Err(e) => return Err(self.decode_err(format!("reading: {e}"))),
        }
        let index = self.packet.stream();
        if index == self.stream_index {
            match self.decoder.send_packet(&self.packet) {
                Ok(()) => Ok(()),
                Err(ffmpeg::Error::InvalidData) => {
                    self.skipped_packets += 1;
                    tracing::warn!(
                        "video {}: invalid packet after frame {}; skipped",
                        self.path,
                        self.index
                    );
                    Ok(())
                }
                Err(e) => Err(self.decode_err(format!("sending a packet: {e}"))),
            }
        } else if let Some(&Some((time_base, kind))) = self.passthrough_streams.get(index) {
            let packet = std::mem::replace(&mut self.packet, Packet::empty());
            self.pending.push(Passthrough {
                packet,
                stream_index: index,
                time_base,
                kind,
            });
            Ok(())
        } else {
            Ok(())
        }
    }

    /// The decoded frame as yuv420p of the stream's size: the frame itself when it already is, else
    /// its conversion.
    pub(super) fn yuv420p(&mut self) -> Result<&mut frame::Video, VideoError> {
        let (w, h) = (self.info.width as u32, self.info.height as u32);
        let (fmt, fw, fh) = (
            self.decoded.format(),
            self.decoded.width(),
            self.decoded.height(),
        );
        if matches!(fmt, Pixel::YUV420P | Pixel::YUVJ420P) && fw == w && fh == h {
            return Ok(&mut self.decoded);
        }
        if !self
            .scaler
            .as_ref()
            .is_some_and(|s| s.fits(fmt, fw, fh, w, h))
        {
            let full = self.info.color.range == ColorRange::Full;
            let scaler = Scaler::new(fmt, fw, fh, w, h, self.info.color, full)
                .map_err(|m| self.decode_err(m))?;
            self.scaler = Some(scaler);
        }
        let converted = self
            .converted
            .get_or_insert_with(|| frame::Video::new(Pixel::YUV420P, w, h));
        ffi::frame_make_writable(converted).map_err(|m| VideoError::Decode {
            path: self.path.clone(),
            frame: self.index,
            message: m,
        })?;
        if let Some(scaler) = self.scaler.as_mut() {
            scaler
                .run(&self.decoded, converted)
                .map_err(|message| VideoError::Decode {
                    path: self.path.clone(),
                    frame: self.index,
                    message,
                })?;
        }
        converted.set_pts(self.decoded.timestamp());
        converted.set_color_range(self.decoded.color_range());
        converted.set_color_space(self.decoded.color_space());
        Ok(converted)
    }

    /// The output-order index of the frame last returned by `advance`, then counts it.
    pub(super) fn count_frame(&mut self) -> u64 {
        self.index += 1;
        self.index - 1
    }

    fn decode_err(&self, message: String) -> VideoError {
        VideoError::Decode {
            path: self.path.clone(),
            frame: self.index,
            message,
        }
    }
}

fn fits(img: &Yuv420) -> bool {
    let (cw, ch) = Yuv420::chroma_dims(img.width, img.height);
    img.y.len() == img.width * img.height && img.u.len() == cw * ch && img.v.len() == cw * ch
}

/// Copies a `w × h` plane out of a frame plane with `stride` bytes per row.
fn copy_plane(dst: &mut [u8], w: usize, h: usize, src: &[u8], stride: usize) {
    for (row, out) in dst.chunks_exact_mut(w).take(h).enumerate() {
        out.copy_from_slice(&src[row * stride..row * stride + w]);
    }
}

/// The matrix and range of a stream: its tags when set; else BT.709 from 720 lines up (HD) and BT.601
/// below, and limited range except for the JPEG (`yuvj*`) formats.
fn color_spec(space: color::Space, range: color::Range, format: Pixel, height: usize) -> ColorSpec {
    let matrix = match space {
        color::Space::BT709 => ColorMatrix::Bt709,
        color::Space::BT470BG
        | color::Space::SMPTE170M
        | color::Space::FCC
        | color::Space::SMPTE240M => ColorMatrix::Bt601,
        // BT.2020 has no 8-bit matrix of its own here; BT.709 is the nearest of the two.
        color::Space::BT2020NCL | color::Space::BT2020CL => ColorMatrix::Bt709,
        _ if height >= 720 => ColorMatrix::Bt709,
        _ => ColorMatrix::Bt601,
    };
    let range = match range {
        color::Range::JPEG => ColorRange::Full,
        color::Range::MPEG => ColorRange::Limited,
        _ if matches!(
            format,
            Pixel::YUVJ420P | Pixel::YUVJ422P | Pixel::YUVJ444P | Pixel::YUVJ440P | Pixel::YUVJ411P
        ) =>
        {
            ColorRange::Full
        }
        _ => ColorRange::Limited,
    };
    ColorSpec { matrix, range }
}

/// Whether `path` is reported cut short for the first time in this process: a run that reads its
/// input twice (the tracker's first pass, then the second) warns once.
fn first_time_cut(path: &str) -> bool {
    static WARNED: std::sync::Mutex<Vec<String>> = std::sync::Mutex::new(Vec::new());
    let Ok(mut warned) = WARNED.lock() else {
        return true;
    };
    if warned.iter().any(|p| p == path) {
        return false;
    }
    warned.push(path.to_string());
    true
}
