//! The decode stage: frames from the input, in recycled buffers, with their timestamps kept exact.

use std::sync::atomic::{AtomicBool, Ordering};

use crossbeam_channel::{Receiver, Sender};

use crate::video::{Decoder, Passthrough};

use super::stats::Timings;
use super::{stage_span, stdin_hint, Frame, PipelineError};

/// Decodes until the end of the input, `quit`, a failure elsewhere, or `max_frames`. Frames whose
/// index is in `keep` carry a copy of their input image (the side-by-side sheet).
#[allow(clippy::too_many_arguments)]
pub(crate) fn decode_stage(
    mut decoder: Decoder,
    tx: Sender<Box<Frame>>,
    tx_tail: Sender<Vec<Passthrough>>,
    recycle: Receiver<Box<Frame>>,
    quit: &AtomicBool,
    failed: &AtomicBool,
    max_frames: Option<u64>,
    keep: &[u64],
) -> Result<(), PipelineError> {
    let is_stdin = decoder.path() == "-";
    let mut clock = FrameClock::new(decoder.info());
    let mut count = 0u64;
    loop {
        if quit.load(Ordering::SeqCst)
            || failed.load(Ordering::SeqCst)
            || max_frames.is_some_and(|m| count >= m)
        {
            break;
        }
        let mut shell = recycle.try_recv().ok();
        let recycled_image = shell.as_mut().map(|f| f.take_image());
        let mut timings = Timings::default();
        let span = stage_span(0, count);
        timings.start(0);
        let decoded = match decoder.next_frame(recycled_image) {
            Ok(Some(d)) => d,
            Ok(None) => break,
            Err(e) if count == 0 && is_stdin => return Err(stdin_hint(e)),
            Err(e) => return Err(e.into()),
        };
        let original = keep.contains(&decoded.index).then(|| decoded.image.clone());
        let mut frame = Frame::reuse(shell, decoded, original);
        frame.time = clock.time(&frame);
        frame.timings = timings;
        frame.timings.end(0);
        drop(span);
        count += 1;
        if tx.send(frame).is_err() {
            return Ok(()); // downstream stopped; its error is reported by its own stage
        }
    }
    let _ = tx_tail.send(decoder.take_passthrough());
    Ok(())
}

/// A frame's time in seconds from the first frame: from its timestamp, or its index at the frame
/// rate when it has none.
pub(crate) struct FrameClock {
    time_base: f64,
    rate: f64,
    first_pts: Option<Option<i64>>,
}

impl FrameClock {
    pub(crate) fn new(info: &crate::video::VideoInfo) -> FrameClock {
        FrameClock {
            time_base: info.time_base.as_f64(),
            rate: info.frame_rate.map_or(30.0, |r| r.as_f64()).max(1.0),
            first_pts: None,
        }
    }

    pub(crate) fn time(&mut self, f: &Frame) -> f64 {
        match (f.pts, *self.first_pts.get_or_insert(f.pts)) {
            (Some(p), Some(p0)) => (p - p0) as f64 * self.time_base,
            _ => f.index as f64 / self.rate,
        }
    }
}
