//! Video I/O over FFmpeg (ffmpeg-next): the only module that touches FFmpeg.
//!
//! [`Decoder`] reads any input FFmpeg opens (`-` is stdin) and yields [`DecodedFrame`]s in YUV 4:2:0
//! with the decoder's own timestamps; packets of the other streams (audio) ride along with the frames
//! as opaque [`Passthrough`] packets so that they reach the muxer in order. [`Encoder`] encodes with
//! libx264 (or another encoder) into any container (`-` is stdout), stream-copies the passthrough
//! packets, and must be ended with [`Encoder::finish`], which flushes and writes the trailer.

pub mod decode;
pub mod encode;

pub use decode::{DecodedFrame, Decoder, Passthrough};
pub use encode::{Encoder, EncoderSettings};

use crate::frame::ColorSpec;

/// Errors of video I/O. Messages start with the file.
#[derive(Debug, thiserror::Error)]
pub enum VideoError {
    #[error("video {path}: cannot open: {message}")]
    Open { path: String, message: String },
    #[error("video {path}: no video stream")]
    NoVideo { path: String },
    #[error("video {path}: decoding failed at frame {frame}: {message}")]
    Decode { path: String, frame: u64, message: String },
    #[error("video {path}: encoding failed: {message}")]
    Encode { path: String, message: String },
    #[error("video {path}: {message}")]
    Other { path: String, message: String },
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
    pub color: ColorSpec,
    /// Display rotation in degrees (from the display matrix side data), kept on output.
    pub rotation: f64,
}
