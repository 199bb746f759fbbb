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
    let mut clock = Clock::new(c.decoder.info());
    let mut carry: Option<Box<Frame>> = None;
    let mut count = 0u64;
    loop {
        if quit.load(Ordering::SeqCst) || failed.load(Ordering::SeqCst) {
            return Ok(());
        }
        // A frame dropped here keeps its buffers for the next one.
        let mut shell = carry.take().or_else(|| recycle.try_recv().ok());
        let recycled = shell.as_mut().map(|f| f.take_image());
        if c.paced {
            clock.wait_for_next();
        }
        let read_at = Instant::now();
        let decoded = match c.decoder.next_frame(recycled) {
            Ok(Some(d)) => d,
            Ok(None) if c.looped && count > 0 => {
                tracing::info!("{}: looping", c.input);
                c.decoder = Decoder::open_with_options(&c.input, c.format.as_deref(), &c.options)?;
                clock.restart();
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
        let (index, out_pts, t) = clock.stamp(decoded.pts);
        let Some(due) = clock.due(&c, t, read_at, counters) else {
            carry = Some(Frame::reuse(shell, decoded, None));
            continue;
        };
        let original = source_copy(
            &mut shell,
            &decoded.image,
            want_source.load(Ordering::Relaxed),
        );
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

/// The source image for the window when it is `wanted`: a copy of `image`, into the recycled
/// frame's buffer when `shell` has one (which is taken out of it either way).
fn source_copy(
    shell: &mut Option<Box<Frame>>,
    image: &crate::frame::Yuv420,
    wanted: bool,
) -> Option<crate::frame::Yuv420> {
    let spare = shell.as_mut().and_then(|f| f.original.take());
    wanted.then(|| {
        let mut o = spare.unwrap_or_else(|| crate::frame::Yuv420::new(0, 0));
        o.width = image.width;
        o.height = image.height;
        o.y.clone_from(&image.y);
        o.u.clone_from(&image.u);
        o.v.clone_from(&image.v);
        o
    })
}

/// The capture's timestamps and pacing, kept from frame to frame. Timestamps stay integers in the
/// stream's time base; each loop continues one frame after the last one ended. `t` (seconds since
/// the first frame) paces and joins.
struct Clock {
    /// The stream's time base (seconds per tick) and frame interval (seconds, at the average rate).
    tb: f64,
    interval: f64,
    /// One frame interval in ticks.
    step: i64,
    /// The first timestamp of this loop, and where this loop starts in the output.
    first_pts: Option<i64>,
    loop_offset: i64,
    /// The last output timestamp.
    last_pts: i64,
    /// When (paced) the frame at t = 0 was due.
    start: Option<Instant>,
    /// The index of the next frame in this loop.
    next_index: u64,
    /// Frames dropped in a row for being late.
    late_run: u32,
}

impl Clock {
    /// The clock of a stream described by `info`.
    fn new(info: &crate::video::VideoInfo) -> Clock {
        let tb = info.time_base.as_f64();
        let interval = 1.0 / info.frame_rate.map_or(30.0, |r| r.as_f64()).max(1.0);
        let step = ((interval / tb).round() as i64).max(1);
        Clock {
            tb,
            interval,
            step,
            first_pts: None,
            loop_offset: 0,
            last_pts: -step,
            start: None,
            next_index: 0,
            late_run: 0,
        }
    }

    /// Paced: waits until the next frame is due (at the average rate), before it is decoded, so that
    /// decoding counts in its latency as it would for a camera frame.
    fn wait_for_next(&self) {
        if let Some(start) = self.start {
            let due = start
                + Duration::from_secs_f64((self.last_pts + self.step).max(0) as f64 * self.tb);
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
        }
    }

    /// The input starts again (looped): its frames follow the last one.
    fn restart(&mut self) {
        self.loop_offset = self.last_pts + self.step;
        self.first_pts = None;
        self.next_index = 0;
    }

    /// A decoded frame's index in its loop, output timestamp and time (seconds), from its own
    /// timestamp `pts`.
    fn stamp(&mut self, pts: Option<i64>) -> (u64, i64, f64) {
        let first = *self.first_pts.get_or_insert(pts.unwrap_or(0));
        let out_pts = self.loop_offset
            + match pts {
                Some(p) => p - first,
                None => self.next_index as i64 * self.step,
            };
        // A timestamp that does not increase (a broken stream) takes the next frame's slot.
        let out_pts = out_pts.max(self.last_pts + 1);
        self.last_pts = out_pts;
        let t = out_pts as f64 * self.tb;
        let index = self.next_index;
        self.next_index += 1;
        (index, out_pts, t)
    }

    /// When the frame at `t`, read at `read_at`, is due: paced, the capture waits for it, and a
    /// frame already late is dropped (`None`, counted); camera frames are due when they arrive.
    fn due(
        &mut self,
        c: &Capture,
        t: f64,
        read_at: Instant,
        counters: &Counters,
    ) -> Option<Instant> {
        if c.paced {
            let start = *self
                .start
                .get_or_insert_with(|| Instant::now() - Duration::from_secs_f64(t));
            let due = start + Duration::from_secs_f64(t.max(0.0));
            let now = Instant::now();
            if due > now {
                // A frame later than the average rate said (variable frame rate).
                std::thread::sleep(due - now);
            } else if now - due > Duration::from_secs_f64(1.5 * self.interval) && self.late_run < 10
            {
                // Behind the clock (decoding is too slow): drop, as a camera would.
                self.late_run += 1;
                counters.late.fetch_add(1, Ordering::Relaxed);
                return None;
            }
            self.late_run = 0;
            Some(due)
        } else if c.is_device {
            // The device delivered the frame when the read returned (its decode is a copy).
            Some(Instant::now())
        } else {
            Some(read_at)
        }
    }
}
