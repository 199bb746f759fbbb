//! Decoding: demux, decode the best video stream, convert to YUV 4:2:0 when needed, and pass the other
//! streams' packets through.

use super::{VideoError, VideoInfo};
use crate::frame::Yuv420;

/// A packet of a non-video stream (audio), carried to the muxer unchanged.
pub struct Passthrough {
    _private: (),
}

/// One decoded video frame.
pub struct DecodedFrame {
    /// 0-based decode order index (display order: frames come out of the decoder in display order).
    pub index: u64,
    /// Presentation timestamp in the stream's time base (`VideoInfo::time_base`).
    pub pts: Option<i64>,
    /// Duration in the stream's time base when known.
    pub duration: Option<i64>,
    pub image: Yuv420,
    /// Non-video packets read since the previous frame.
    pub passthrough: Vec<Passthrough>,
}

/// An opened input.
pub struct Decoder {
    _private: (),
}

impl Decoder {
    /// Opens a file, a URL, a device, or `-` for stdin; `format` forces the input format (e.g. `v4l2`,
    /// `lavfi`, `matroska`).
    pub fn open(path: &str, format: Option<&str>) -> Result<Decoder, VideoError> {
        let _ = (path, format);
        unimplemented!("video helper")
    }

    pub fn info(&self) -> &VideoInfo {
        unimplemented!("video helper")
    }

    /// The next frame, or `None` at the end of the input. `recycled` is an image of the right size to
    /// reuse (so that steady state allocates nothing).
    pub fn next_frame(&mut self, recycled: Option<Yuv420>) -> Result<Option<DecodedFrame>, VideoError> {
        let _ = recycled;
        unimplemented!("video helper")
    }

    /// Non-video packets left after the last frame (call after `next_frame` returned `None`).
    pub fn take_passthrough(&mut self) -> Vec<Passthrough> {
        unimplemented!("video helper")
    }
}
