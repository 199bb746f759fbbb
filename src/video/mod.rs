//! Video I/O over FFmpeg (ffmpeg-next): the only module that touches FFmpeg.
//!
//! [`Decoder`] reads any input FFmpeg opens (`-` is stdin) and yields [`DecodedFrame`]s in YUV 4:2:0
//! with the decoder's own timestamps; packets of the other streams (audio, subtitles, data) ride along
//! with the frames as opaque [`Passthrough`] packets so that they reach the muxer in order.
//! [`Encoder`] encodes with libx264 (or another encoder) into any container (`-` is stdout),
//! stream-copies what of the input the container can hold (the passthrough packets, attachments,
//! chapters, metadata: `streams.rs` decides, and warns of what it leaves out), and must be ended
//! with [`Encoder::finish`], which flushes and writes the trailer.

pub mod decode;
pub mod encode;
mod ffi;
mod log;
pub mod probe;
mod streams;

pub use decode::{DecodedFrame, Decoder, Passthrough};
pub use encode::{
    check_settings, transcode_reference, EncodeStats, Encoder, EncoderSettings, SettingsError,
    TranscodeStats,
};
pub use probe::{probe, ProbeInfo, StreamProbe};
pub use streams::{filter_metadata, is_location_key, Fate, StreamKind, StreamOutcome};

use crate::frame::ColorSpec;

/// Errors of video I/O. Messages start with the file.
#[derive(Debug, thiserror::Error)]
pub enum VideoError {
    #[error("video {path}: cannot open: {message}")]
    Open { path: String, message: String },
    #[error("video {path}: no video stream")]
    NoVideo { path: String },
    #[error("video {path}: decoding failed at frame {frame}: {message}")]
    Decode {
        path: String,
        frame: u64,
        message: String,
    },
    #[error("video {path}: encoding failed: {message}")]
    Encode { path: String, message: String },
    #[error("video {path}: {message}")]
    Other { path: String, message: String },
}

impl VideoError {
    /// The same error, naming `shown` instead of the path it was raised on (an output written under a
    /// temporary name is reported under its final one).
    pub fn naming(mut self, shown: &str) -> VideoError {
        let (VideoError::Open { path, .. }
        | VideoError::NoVideo { path }
        | VideoError::Decode { path, .. }
        | VideoError::Encode { path, .. }
        | VideoError::Other { path, .. }) = &mut self;
        *path = shown.to_string();
        self
    }
}

/// A rational number (FFmpeg's `AVRational`), kept exact.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Rational {
    pub num: i32,
    pub den: i32,
}

impl Rational {
    pub fn as_f64(&self) -> f64 {
        if self.den == 0 {
            0.0
        } else {
            self.num as f64 / self.den as f64
        }
    }

    /// Whether `a·self == b·other` exactly (the same instant in two time bases).
    pub fn same_instant(&self, a: i64, other: Rational, b: i64) -> bool {
        a as i128 * self.num as i128 * other.den as i128
            == b as i128 * other.num as i128 * self.den as i128
    }
}

impl From<ffmpeg_next::Rational> for Rational {
    fn from(r: ffmpeg_next::Rational) -> Self {
        Rational {
            num: r.numerator(),
            den: r.denominator(),
        }
    }
}

impl From<Rational> for ffmpeg_next::Rational {
    fn from(r: Rational) -> Self {
        ffmpeg_next::Rational::new(r.num, r.den)
    }
}

/// `-` is the standard stream (stdin for inputs, stdout for outputs).
fn ffmpeg_url(path: &str, stdio: &str) -> String {
    if path == "-" {
        stdio.to_string()
    } else {
        path.to_string()
    }
}

/// What is known about an input's video stream once it is opened.
#[derive(Debug, Clone)]
pub struct VideoInfo {
    pub width: usize,
    pub height: usize,
    /// The time base of the stream's timestamps.
    pub time_base: Rational,
    /// The average frame rate when known.
    pub frame_rate: Option<Rational>,
    /// The container's duration in seconds when known.
    pub duration_s: Option<f64>,
    /// The stream's frame count when the container says.
    pub frames: Option<u64>,
    /// The number of audio streams (copied to the output unless disabled).
    pub audio_streams: usize,
    /// The number of subtitle streams (copied when the output's container can hold them).
    pub subtitle_streams: usize,
    pub color: ColorSpec,
    /// Display rotation in degrees (from the display matrix side data), kept on output.
    pub rotation: f64,
}

#[cfg(test)]
mod tests;

impl VideoInfo {
    /// The description of frames made by the program itself (no input): for [`Encoder::create_for`].
    pub fn for_frames(
        width: usize,
        height: usize,
        time_base: Rational,
        frame_rate: Option<Rational>,
        color: ColorSpec,
    ) -> VideoInfo {
        VideoInfo {
            width,
            height,
            time_base,
            frame_rate,
            duration_s: None,
            frames: None,
            audio_streams: 0,
            subtitle_streams: 0,
            color,
            rotation: 0.0,
        }
    }
}
