//! Live de-identification (`fat live`): a camera, or any input paced at its own frame rate, through
//! the same stages as [`crate::pipeline`], with a different policy when the machine falls behind.
//!
//! Offline nothing is dropped and a slow stage holds the others back. Live, the capture thread never
//! waits for the face stages: it puts each frame in a small ring buffer (`ringbuf`, lock-free SPSC)
//! and the landmark stage, whenever the stages after it can take a frame, takes the newest one and
//! drops the older ones, counting them. The channels after it hold one frame each. So under overload
//! the output rate falls while the delay from capture to output stays bounded by the stages' own times.
//!
//! The sink runs on the calling thread (a preview window must live there): it shows the frame pair,
//! writes the recording (low-latency x264) and the virtual camera, and keeps the latency figures,
//! overall and over the last seconds for the overlay and the once-a-second status line.

mod capture;
pub mod feed;
mod run;
mod select;
mod sink;

#[cfg(test)]
use run::methods_of;
pub use run::{method_name, run};

pub use sink::latency_lines;
#[cfg(test)]
use sink::Recent;

use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;

use crate::composite::CompositeOptions;
use crate::composite::ObscureStyle;
use crate::landmarks::LandmarkTrack;
use crate::pipeline::{Method, RunReport, VerifyConfig};
use crate::privacy::GateConfig;
use crate::target::{ModelKind, Target};
use crate::video::EncoderSettings;
pub use feed::{FeedSpec, LandmarkFeed};

/// Where a live run's landmarks come from.
pub enum LiveLandmarks {
    /// A landmark file in step with a paced input: frame N of the input (per loop) is row N.
    File(LandmarkTrack),
    /// Lines from another process (see [`feed`]).
    Feed(LandmarkFeed),
    /// The built-in multi-face tracker, on the landmark stage's thread.
    Tracker(
        crate::track::MultiTrackerConfig,
        crate::detect::DetectorConfig,
    ),
}

/// A live run's landmark source, opened: a file or the tracker (as offline), or a feed (one face).
enum Source {
    Offline(crate::pipeline::Source),
    Feed(LandmarkFeed),
}

/// What the sink asks of the run, from the window's keys.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Control {
    Quit,
    CycleMethod,
}

/// Shows frames (the preview window); `fat live --no-window` has none.
pub trait Display {
    /// One frame: the source (when kept) and the output, with the overlay's lines.
    fn show(
        &mut self,
        source: Option<&crate::frame::Yuv420>,
        output: &crate::frame::Yuv420,
        color: crate::frame::ColorSpec,
        overlay: &[String],
    ) -> Result<Vec<Control>, String>;
    /// Whether the source image is wanted with each frame (it costs a copy).
    fn wants_source(&self) -> bool;
}

/// Everything a live run needs.
pub struct LiveConfig {
    /// A device (`/dev/video0`), a file or URL, or a lavfi graph (with `input_format = lavfi`).
    pub input: String,
    pub input_format: Option<String>,
    /// Demuxer/device options (`video_size`, `framerate`, `input_format` …).
    pub input_options: Vec<(String, String)>,
    /// Pace the input at its own frame rate (files; lavfi sources are always paced; devices pace
    /// themselves).
    pub realtime: bool,
    /// Start the input again when it ends.
    pub looped: bool,
    pub landmarks: LiveLandmarks,
    /// How long the landmark stage waits for a frame's row before going on without it.
    pub landmark_wait: Duration,
    pub min_confidence: f64,
    /// The targets, handed to the faces in order of first appearance; the other faces are obscured
    /// in the `others` style.
    pub targets: Vec<Target>,
    /// With the built-in targets: how a new face's target is chosen among them (see
    /// `pipeline::choose`); `None`: faces take the targets in order.
    pub chooser: Option<crate::pipeline::choose::ChooserSpec>,
    pub others: ObscureStyle,
    /// The appearance model to start with (the first target's default when `None`); the window's
    /// `m` key cycles through personal, generic, copy and direct (what each target has).
    pub method: Option<Method>,
    pub composite: CompositeOptions,
    pub gate: GateConfig,
    /// The check of composited frames (live: every few frames).
    pub verify: VerifyConfig,
    /// Record the output here (low-latency settings are applied).
    pub record: Option<(String, EncoderSettings)>,
    /// A v4l2loopback device to write the output to (a virtual camera).
    pub output_device: Option<String>,
    /// Frames the ring between capture and the landmark stage holds.
    pub ring: usize,
    /// Frames past the landmark stage at once (2 lets compositing overlap encoding); a newer frame
    /// waits in the landmark stage, replacing older ones, until one leaves.
    pub in_flight: usize,
    /// Keep every frame's stage instants in the report.
    pub record_timeline: bool,
    /// Stop after this many output frames, or this long.
    pub max_frames: Option<u64>,
    pub duration: Option<Duration>,
    /// Print the figures every second on stderr (headless runs).
    pub print_status: bool,
    /// Set to stop (Ctrl-C, or the window's q).
    pub quit: Arc<AtomicBool>,
}

/// The live run's report: the offline report's keys, and the live counters.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LiveReport {
    #[serde(flatten)]
    pub run: RunReport,
    /// Frames the input delivered (output + dropped).
    pub captured: u64,
    /// Of the dropped frames, those dropped at capture because they were already late.
    pub dropped_late: u64,
    /// Landmark rows received and lines refused (feeds only).
    pub landmark_rows: Option<u64>,
    pub landmark_bad_lines: Option<u64>,
    /// Why the run ended.
    pub ended_by: String,
}

/// The order in which the window's `m` key cycles the appearance methods.
pub(super) const CYCLE: [Method; 4] = [
    Method::Model(ModelKind::Personal),
    Method::Model(ModelKind::Generic),
    Method::Copy,
    Method::Model(ModelKind::Direct),
];

/// Whether an input names a V4L2 device.
pub fn is_device(input: &str) -> bool {
    input.starts_with("/dev/video")
}

#[derive(Default)]
struct Counters {
    captured: AtomicU64,
    /// Dropped by the landmark stage (a newer frame was there) or because the ring was full.
    replaced: AtomicU64,
    /// Dropped at capture because the frame was already late.
    late: AtomicU64,
    /// Frames between the landmark stage and the end of the sink.
    in_flight: AtomicUsize,
}

impl Counters {
    fn dropped(&self) -> u64 {
        self.replaced.load(Ordering::Relaxed) + self.late.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::Frame;
    use std::time::Instant;

    #[test]
    fn recent_window_counts_frames_and_merges_spans() {
        let mut r = Recent::new(Duration::from_millis(20));
        let mut f = Frame::reuse(
            None,
            crate::video::DecodedFrame {
                index: 0,
                pts: Some(0),
                duration: None,
                image: crate::frame::Yuv420::new(4, 4),
                passthrough: Vec::new(),
            },
            None,
        );
        let now = Instant::now();
        f.timings.0[0] = Some(crate::pipeline::stats::StageTiming {
            took: now,
            released: now + Duration::from_millis(3),
        });
        let before = Instant::now();
        for _ in 0..5 {
            r.record(&f);
        }
        std::thread::sleep(Duration::from_millis(25));
        for _ in 0..2 {
            r.record(&f);
        }
        let elapsed = before.elapsed().as_secs_f64();
        let (fps, s) = r.window();
        assert_eq!(s.end_to_end().count, 7, "both spans are merged");
        // 7 frames, the last 6 over the time from the first to the last: at least the sleep, at
        // most all of it (however loaded the machine).
        assert!(
            fps >= 6.0 / elapsed && fps <= 6.0 / 0.025,
            "{fps}, {elapsed} s"
        );
        assert!((s.end_to_end().p50_ms - 3.0).abs() < 0.1);
    }

    #[test]
    fn methods_follow_the_cycle_and_refuse_what_the_target_lacks() {
        let (photo, pts) = crate::synth::target_photo(3, 320, 400);
        let pts = crate::landmarks::to_paper66(&pts).unwrap();
        let t = Target::from_photo("t", &photo, &pts).unwrap();
        // A target without a model has copy and direct only.
        let (m, i) = methods_of(&t, None).unwrap();
        let names: Vec<String> = m.iter().map(|(m, _)| method_name(*m)).collect();
        assert_eq!(names, ["copy", "direct"]);
        assert_eq!(names[i], "direct");
        assert!(methods_of(&t, Some(Method::Model(ModelKind::Personal))).is_err());
    }
}
