//! The landmark stage of a live run: the newest-frame policy. Whenever the stages after it can take
//! a frame (fewer than `--in-flight` are on their way), it takes the newest frame in the ring, drops
//! the older ones (counted), finds the frame's faces and passes it on.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use crossbeam_channel::Sender;
use ringbuf::traits::{Consumer, Observer};
use ringbuf::HeapCons;

use super::Counters;
use crate::pipeline::Frame;

/// The landmark stage of a live run: whenever the next stage can take a frame, takes the newest
/// frame in the ring (dropping older ones), finds its landmarks and passes it on.
#[allow(clippy::too_many_arguments)]
pub(super) fn select_stage(
    mut ring: HeapCons<Box<Frame>>,
    tx: Sender<Box<Frame>>,
    recycle: Sender<Box<Frame>>,
    quit: &AtomicBool,
    failed: &AtomicBool,
    captured_all: &AtomicBool,
    counters: &Counters,
    max_in_flight: usize,
    mut work: impl FnMut(&mut Frame),
) {
    let mut pending: Option<Box<Frame>> = None;
    loop {
        // After a quit (Ctrl-C, the window's key, a frame or time limit) no new frame is wanted.
        if failed.load(Ordering::SeqCst) || quit.load(Ordering::SeqCst) {
            return;
        }
        while let Some(f) = ring.try_pop() {
            if let Some(old) = pending.replace(f) {
                counters.replaced.fetch_add(1, Ordering::Relaxed);
                let _ = recycle.try_send(old);
            }
        }
        if pending.is_some() && counters.in_flight.load(Ordering::SeqCst) < max_in_flight {
            let Some(mut f) = pending.take() else {
                continue;
            };
            f.timings.start(1);
            work(&mut f);
            f.timings.end(1);
            counters.in_flight.fetch_add(1, Ordering::SeqCst);
            if tx.send(f).is_err() {
                return;
            }
            continue;
        }
        if pending.is_none()
            && ring.is_empty()
            && (captured_all.load(Ordering::SeqCst) || quit.load(Ordering::SeqCst))
        {
            // One last look: the capture may have pushed just before it ended.
            if ring.is_empty() {
                return;
            }
            continue;
        }
        std::thread::park_timeout(Duration::from_millis(1));
    }
}
