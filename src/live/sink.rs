//! The sink of a live run, on the calling thread (a preview window must live there): for each frame
//! it writes the recording (low-latency x264) and the virtual camera, shows the frame pair with the
//! overlay, takes the window's keys, and keeps the latency figures, overall and over the last
//! seconds for the overlay and the once-a-second status line.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender};

use super::{Control, Counters, Display};
use crate::outfile::OutFile;
use crate::pipeline::{FaceStatus, Frame, LatencyStats, PipelineError, Tally, ENCODE};
use crate::video::Encoder;

/// Where the frames go.
pub(super) struct Outputs<'a, 'd> {
    pub record: &'a mut Option<(Encoder, OutFile)>,
    pub device: &'a mut Option<Encoder>,
    pub display: Option<&'d mut dyn Display>,
}

/// What the sink reads and sets of the run.
pub(super) struct Context<'a> {
    pub quit: &'a AtomicBool,
    pub want_source: &'a AtomicBool,
    pub counters: &'a Counters,
    /// The method shown (cycled by the window's key).
    pub current: &'a AtomicUsize,
    pub method_names: &'a [String],
    pub color: crate::frame::ColorSpec,
    pub print_status: bool,
    pub record_timeline: bool,
    pub max_frames: Option<u64>,
    pub deadline: Option<Instant>,
    pub started: Instant,
    pub recycle: &'a Sender<Box<Frame>>,
}

/// Takes the frames until the stream ends or a limit is reached; returns the figures, what ended the
/// run, and the sink's own error.
pub(super) fn run(
    rx: &Receiver<Box<Frame>>,
    mut out: Outputs<'_, '_>,
    cx: &Context<'_>,
) -> (SinkState, String, Option<PipelineError>) {
    let mut sink = SinkState {
        stats: LatencyStats::default(),
        recent: Recent::new(Duration::from_secs(1)),
        tally: Tally::default(),
        last_print: Instant::now(),
        timeline: Vec::new(),
    };
    let mut figures = Figures::new();
    let mut sink_err: Option<PipelineError> = None;
    let mut ended_by = "input ended".to_string();
    for mut f in rx.iter() {
        f.timings.start(ENCODE);
        let source = f.original.take();
        if let Err(e) = encode(&mut f, &mut out) {
            sink_err = Some(e);
            break;
        }
        let method = cx
            .method_names
            .get(cx.current.load(Ordering::Relaxed) % cx.method_names.len().max(1))
            .map_or("", String::as_str);
        let dropped = cx.counters.dropped();
        if let Some(d) = out.display.as_deref_mut() {
            figures.refresh(&sink.recent, false);
            let mut lines =
                figures.overlay(dropped, method, f.status() == Some(FaceStatus::Obscured));
            lines.push("stage p50/p99 ms (last 2 s)".into());
            match show(d, source.as_ref(), &f.image, &lines, cx) {
                Ok(true) => ended_by = "quit".into(),
                Ok(false) => {}
                Err(e) => {
                    sink_err = Some(e);
                    break;
                }
            }
        }
        f.timings.end(ENCODE);
        cx.counters.in_flight.fetch_sub(1, Ordering::SeqCst);
        sink.take(&f, cx.record_timeline);
        if cx.print_status && sink.last_print.elapsed() >= Duration::from_secs(1) {
            sink.last_print = Instant::now();
            figures.refresh(&sink.recent, true);
            eprintln!(
                "fat live {:6.1} s | {}",
                cx.started.elapsed().as_secs_f64(),
                figures.overlay(dropped, method, false).join(" | ")
            );
        }
        f.original = source;
        let _ = cx.recycle.try_send(f);
        if cx.max_frames.is_some_and(|m| sink.tally.frames >= m) {
            ended_by = "frame limit".into();
            cx.quit.store(true, Ordering::SeqCst);
            // The frames already on their way are past the limit.
            break;
        }
        if cx.deadline.is_some_and(|d| Instant::now() >= d) {
            ended_by = "duration".into();
            cx.quit.store(true, Ordering::SeqCst);
        }
    }
    (sink, ended_by, sink_err)
}

/// Writes `f` to the recording, then to the virtual camera; each encoder hands the image buffer
/// back into `f`.
fn encode(f: &mut Frame, out: &mut Outputs<'_, '_>) -> Result<(), PipelineError> {
    let encoders = [out.record.as_mut().map(|(enc, _)| enc), out.device.as_mut()];
    encoders.into_iter().flatten().try_for_each(|enc| {
        let image = f.take_image();
        enc.write(image, f.pts, Vec::new())
            .map(|img| f.image = img)
            .map_err(Into::into)
    })
}

/// Shows the frame pair (`source` when kept, and `output`) with the overlay's `lines` in the
/// window, and acts on its keys (quitting, cycling the method shown); `true` when asked to quit.
fn show(
    d: &mut dyn Display,
    source: Option<&crate::frame::Yuv420>,
    output: &crate::frame::Yuv420,
    lines: &[String],
    cx: &Context<'_>,
) -> Result<bool, PipelineError> {
    let controls = d
        .show(source, output, cx.color, lines)
        .map_err(|e| PipelineError::stage("preview", crate::pipeline::StageError::Window(e)))?;
    let mut quit = false;
    for c in controls {
        match c {
            Control::Quit => {
                quit = true;
                cx.quit.store(true, Ordering::SeqCst);
            }
            Control::CycleMethod => {
                let n = cx.method_names.len().max(1);
                cx.current.store(
                    (cx.current.load(Ordering::Relaxed) + 1) % n,
                    Ordering::Relaxed,
                );
            }
        }
    }
    cx.want_source.store(d.wants_source(), Ordering::Relaxed);
    Ok(quit)
}

pub(super) struct SinkState {
    pub(super) stats: LatencyStats,
    recent: Recent,
    pub(super) tally: Tally,
    last_print: Instant,
    pub(super) timeline: Vec<(u64, crate::pipeline::Timings)>,
}

impl SinkState {
    fn take(&mut self, f: &Frame, timeline: bool) {
        self.stats.record(&f.timings);
        if timeline {
            self.timeline.push((f.index, f.timings));
        }
        self.recent.record(f);
        // Counting cannot fail without a frames log.
        let _ = self.tally.take(f);
    }
}

/// Figures over a sliding window of the last seconds, for the overlay and the status line.
pub(super) struct Recent {
    current: LatencyStats,
    previous: LatencyStats,
    /// Frames in the current and previous spans.
    frames: [u64; 2],
    /// When the current span and the previous one saw their first frame.
    starts: [Option<Instant>; 2],
    last: Option<Instant>,
    span: Duration,
}

impl Recent {
    pub(super) fn new(span: Duration) -> Recent {
        Recent {
            current: LatencyStats::default(),
            previous: LatencyStats::default(),
            frames: [0; 2],
            starts: [None; 2],
            last: None,
            span,
        }
    }

    pub(super) fn record(&mut self, f: &Frame) {
        let now = Instant::now();
        if self.starts[0].is_some_and(|s| now - s >= self.span) {
            std::mem::swap(&mut self.current, &mut self.previous);
            self.current = LatencyStats::default();
            self.frames = [0, self.frames[0]];
            self.starts = [None, self.starts[0]];
        }
        self.starts[0].get_or_insert(now);
        self.last = Some(now);
        self.current.record(&f.timings);
        self.frames[0] += 1;
    }

    /// (fps, merged stats) over the current and previous spans: frames after the first one, over
    /// the time from the first to the last.
    pub(super) fn window(&self) -> (f64, LatencyStats) {
        let mut s = LatencyStats::default();
        s.add(&self.current);
        s.add(&self.previous);
        let first = self.starts[1].or(self.starts[0]);
        let n = self.frames[0] + self.frames[1];
        let fps = match (first, self.last) {
            (Some(a), Some(b)) if n > 1 && b > a => (n - 1) as f64 / (b - a).as_secs_f64(),
            _ => 0.0,
        };
        (fps, s)
    }
}

/// The figures of the last seconds: the latency lines, recomputed at most every `EVERY` (merging
/// and reading the histograms is too much work to repeat for every frame).
struct Figures {
    fps: f64,
    lines: Vec<String>,
    at: Option<Instant>,
}

impl Figures {
    const EVERY: Duration = Duration::from_millis(250);

    fn new() -> Figures {
        Figures {
            fps: 0.0,
            lines: Vec::new(),
            at: None,
        }
    }

    /// The latency lines, fresh when the last ones are older than `EVERY` (or `force`).
    fn refresh(&mut self, recent: &Recent, force: bool) {
        if !force && self.at.is_some_and(|t| t.elapsed() < Self::EVERY) {
            return;
        }
        let (fps, stats) = recent.window();
        self.fps = fps;
        self.lines = latency_lines(&stats);
        self.at = Some(Instant::now());
    }

    /// The overlay: a status line, then the latency lines.
    fn overlay(&self, dropped: u64, method: &str, obscured: bool) -> Vec<String> {
        let mut lines = vec![format!(
            "{:5.1} fps  dropped {dropped}  method {method}{}",
            self.fps,
            if obscured { "  [obscured]" } else { "" }
        )];
        lines.extend(self.lines.iter().cloned());
        lines
    }
}

/// End-to-end and per-stage p50/p99 as text lines.
pub fn latency_lines(stats: &LatencyStats) -> Vec<String> {
    let e2e = stats.end_to_end();
    let stages = stats.stages();
    let mut lines = vec![format!(
        "end to end p50 {:.1} p99 {:.1} ms",
        e2e.p50_ms, e2e.p99_ms
    )];
    let mut row = String::new();
    for (i, name) in crate::pipeline::STAGES.iter().enumerate() {
        let s = &stages[*name];
        // The last stage of a live run shows and records: "output", in the report "encode".
        let label = if *name == "encode" { "output" } else { name };
        row.push_str(&format!("{label} {:.1}/{:.1}  ", s.p50_ms, s.p99_ms));
        if i % 3 == 2 {
            lines.push(row.trim_end().to_string());
            row.clear();
        }
    }
    lines
}
