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
    let (tb, rate) = (
        decoder.info().time_base.as_f64(),
        decoder
            .info()
            .frame_rate
            .map_or(30.0, |r| r.as_f64())
            .max(1.0),
    );
    let mut first_pts = None;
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
        frame.time = match (frame.pts, *first_pts.get_or_insert(frame.pts)) {
            (Some(p), Some(p0)) => (p - p0) as f64 * tb,
            _ => frame.index as f64 / rate,
        };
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
