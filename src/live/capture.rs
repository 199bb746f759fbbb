//! The capture stage of a live run: decodes the input (a camera, or a file or stream paced at its own
//! frame rate, looped when asked), stamps each frame, and puts it into the lock-free ring without
//! ever waiting for the stages after it. A frame that finds the ring full, or that is already late,
//! is dropped and counted.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crossbeam_channel::Receiver;
use ringbuf::traits::Producer;
use ringbuf::HeapProd;

use super::Counters;
use crate::pipeline::{Frame, PipelineError};
use crate::video::Decoder;

pub(super) struct Capture {
    pub(super) decoder: Decoder,
    pub(super) input: String,
    pub(super) format: Option<String>,
    pub(super) options: Vec<(String, String)>,
    pub(super) paced: bool,
    pub(super) looped: bool,
    pub(super) is_device: bool,
}

/// The capture stage: decodes, paces (when asked), and puts each frame in the ring. A frame that
/// finds the ring full is dropped: the landmark stage is behind and takes the newest anyway.
#[allow(clippy::too_many_arguments)]
pub(super) fn capture(
    mut c: Capture,
    mut ring: HeapProd<Box<Frame>>,
    recycle: Receiver<Box<Frame>>,
    quit: &AtomicBool,
    failed: &AtomicBool,
    want_source: &AtomicBool,
    counters: &Counters,
    selector: &std::sync::OnceLock<std::thread::Thread>,
) -> Result<(), PipelineError> {
    let info = c.decoder.info().clone();
    let tb = info.time_base.as_f64();
    let interval = 1.0 / info.frame_rate.map_or(30.0, |r| r.as_f64()).max(1.0);
    // Timestamps stay integers in the stream's time base; each loop continues one frame after the
    // last one ended. `t` (seconds since the first frame) paces and joins.
    let step = ((interval / tb).round() as i64).max(1);
    let mut first_pts: Option<i64> = None;
    let mut loop_offset: i64 = 0;
    let mut last_pts: i64 = -step;
    let mut clock: Option<Instant> = None;
    let mut next_index = 0u64;
    let mut late_run = 0u32;
    let mut carry: Option<Box<Frame>> = None;
    let mut count = 0u64;
    loop {
        if quit.load(Ordering::SeqCst) || failed.load(Ordering::SeqCst) {
            return Ok(());
        }
        // A frame dropped here keeps its buffers for the next one.
        let mut shell = carry.take().or_else(|| recycle.try_recv().ok());
        let recycled = shell.as_mut().map(|f| f.take_image());
        // Paced: wait until the next frame is due (at the average rate), then decode it, so that
        // decoding counts in its latency as it would for a camera frame.
        if let (true, Some(start)) = (c.paced, clock) {
            let due = start + Duration::from_secs_f64((last_pts + step).max(0) as f64 * tb);
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
        }
        let read_at = Instant::now();
        let decoded = match c.decoder.next_frame(recycled) {
            Ok(Some(d)) => d,
            Ok(None) if c.looped && count > 0 => {
                tracing::info!("{}: looping", c.input);
                c.decoder = Decoder::open_with_options(&c.input, c.format.as_deref(), &c.options)?;
                loop_offset = last_pts + step;
                first_pts = None;
                next_index = 0;
                continue;
            }
            Ok(None) => return Ok(()),
            Err(e) if count > 0 => {
                // A camera unplugged or a stream cut: end cleanly, with the summary.
                tracing::warn!("{}: the input stopped: {e}", c.input);
                return Ok(());
            }
            Err(e) => return Err(e.into()),
        };
        count += 1;
        counters.captured.fetch_add(1, Ordering::Relaxed);
        let pts = decoded.pts;
        let first = *first_pts.get_or_insert(pts.unwrap_or(0));
        let out_pts = loop_offset
            + match pts {
                Some(p) => p - first,
                None => next_index as i64 * step,
            };
        // A timestamp that does not increase (a broken stream) takes the next frame's slot.
        let out_pts = out_pts.max(last_pts + 1);
        last_pts = out_pts;
        let t = out_pts as f64 * tb;
        let index = next_index;
        next_index += 1;
        // When the frame is due: camera frames are due when they arrive.
        let due = if c.paced {
            let start = *clock.get_or_insert_with(|| Instant::now() - Duration::from_secs_f64(t));
            let due = start + Duration::from_secs_f64(t.max(0.0));
            let now = Instant::now();
            if due > now {
                // A frame later than the average rate said (variable frame rate).
                std::thread::sleep(due - now);
            } else if now - due > Duration::from_secs_f64(1.5 * interval) && late_run < 10 {
                // Behind the clock (decoding is too slow): drop, as a camera would.
                late_run += 1;
                counters.late.fetch_add(1, Ordering::Relaxed);
                carry = Some(Frame::reuse(shell, decoded, None));
                continue;
            }
            late_run = 0;
            due
        } else if c.is_device {
            // The device delivered the frame when the read returned (its decode is a copy).
            Instant::now()
        } else {
            read_at
        };
        // The source image for the window, copied into the recycled frame's buffer when it has one.
        let spare = shell.as_mut().and_then(|f| f.original.take());
        let original = want_source.load(Ordering::Relaxed).then(|| {
            let mut o = spare.unwrap_or_else(|| crate::frame::Yuv420::new(0, 0));
            o.width = decoded.image.width;
            o.height = decoded.image.height;
            o.y.clone_from(&decoded.image.y);
            o.u.clone_from(&decoded.image.u);
            o.v.clone_from(&decoded.image.v);
            o
        });
        let mut frame = Frame::reuse(shell, decoded, original);
        frame.index = index;
        frame.time = t;
        frame.pts = Some(out_pts);
        frame.passthrough.clear();
        frame.timings.0[0] = Some(crate::pipeline::stats::StageTiming {
            took: due.min(read_at),
            released: Instant::now(),
        });
        if let Err(f) = ring.try_push(frame) {
            counters.replaced.fetch_add(1, Ordering::Relaxed);
            carry = Some(f);
        }
        if let Some(t) = selector.get() {
            t.unpark();
        }
    }
}
