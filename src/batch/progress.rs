//! The progress pipe between a batch and its `fat deidentify` children: a child started with the
//! hidden flag `--batch-progress` prints `fat-progress frames N` on stdout every few frames (N frames
//! encoded so far), and the batch's progress bar adds them up ([`parse`]).
//!
//! The child counts its frames with [`FrameProgress`], a `tracing` layer on the per-frame stage spans
//! (target `fat::frames`, the same spans as `fat bench --trace`): the pipeline needs no hook of its
//! own, and without the flag the spans stay disabled and cost nothing.

use std::io::Write as _;
use std::sync::atomic::{AtomicU64, Ordering};

use tracing::span::{Attributes, Id};
use tracing::Subscriber;
use tracing_subscriber::layer::Context;
use tracing_subscriber::Layer;

/// What a progress line starts with.
pub const PREFIX: &str = "fat-progress frames ";
/// Frames between two progress lines.
const EVERY: u64 = 5;

/// Counts the frames that enter the encode stage and prints a progress line every [`EVERY`].
#[derive(Default)]
pub struct FrameProgress {
    frames: AtomicU64,
}

impl<S: Subscriber> Layer<S> for FrameProgress {
    fn on_new_span(&self, attrs: &Attributes<'_>, _id: &Id, _ctx: Context<'_, S>) {
        let meta = attrs.metadata();
        if meta.target() != "fat::frames" || meta.name() != "encode" {
            return;
        }
        let n = self.frames.fetch_add(1, Ordering::Relaxed) + 1;
        if n.is_multiple_of(EVERY) {
            let mut out = std::io::stdout().lock();
            let _ = writeln!(out, "{PREFIX}{n}").and_then(|_| out.flush());
        }
    }
}

/// The frame count of a progress line, `None` for any other line.
pub fn parse(line: &str) -> Option<u64> {
    line.trim().strip_prefix(PREFIX)?.parse().ok()
}

#[cfg(test)]
mod tests {
    #[test]
    fn progress_lines_are_parsed_and_others_are_not() {
        assert_eq!(super::parse("fat-progress frames 35\n"), Some(35));
        assert_eq!(super::parse("fat: 115 frames"), None);
        assert_eq!(super::parse("fat-progress frames x"), None);
    }
}
