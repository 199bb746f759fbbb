//! Encoding and muxing: libx264 (by default) into any container, with the passthrough streams copied.

use super::{Decoder, Passthrough, VideoError};
use crate::frame::Yuv420;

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
    /// Low-latency settings (zerolatency tune, no B-frames) for live use.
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
            low_latency: false,
        }
    }
}

/// The shape of the frames an encoder is created for, when there is no input to copy it from.
#[derive(Debug, Clone)]
pub struct VideoParams {
    pub width: usize,
    pub height: usize,
    pub time_base: super::Rational,
    pub frame_rate: Option<super::Rational>,
    pub color: crate::frame::ColorSpec,
}

/// Statistics of a finished encode.
#[derive(Debug, Clone, Default)]
pub struct EncodeStats {
    pub frames: u64,
    pub packets: u64,
    pub bytes: u64,
}

/// An open output. Dropping it without [`Encoder::finish`] leaves an unfinished file.
pub struct Encoder {
    _private: (),
}

impl Encoder {
    /// Creates the output `path` (`-` is stdout) for frames shaped like `input`'s, with its audio
    /// streams' parameters copied from `input` when `settings.copy_audio`.
    pub fn create(path: &str, input: &Decoder, settings: &EncoderSettings) -> Result<Encoder, VideoError> {
        let _ = (path, input, settings);
        unimplemented!("video helper")
    }

    /// Creates an output without an input (no streams copied).
    pub fn create_raw(path: &str, params: &VideoParams, settings: &EncoderSettings) -> Result<Encoder, VideoError> {
        let _ = (path, params, settings);
        unimplemented!("video helper")
    }

    /// Encodes one frame with its pts in the input stream's time base, then muxes the passthrough
    /// packets. Returns the image for reuse.
    pub fn write(&mut self, image: Yuv420, pts: Option<i64>, passthrough: Vec<Passthrough>) -> Result<Yuv420, VideoError> {
        let _ = (image, pts, passthrough);
        unimplemented!("video helper")
    }

    /// Muxes passthrough packets that come with no frame (the end of the input).
    pub fn write_passthrough(&mut self, passthrough: Vec<Passthrough>) -> Result<(), VideoError> {
        let _ = passthrough;
        unimplemented!("video helper")
    }

    /// Flushes the encoder, writes the trailer and closes the output.
    pub fn finish(self) -> Result<EncodeStats, VideoError> {
        unimplemented!("video helper")
    }
}
