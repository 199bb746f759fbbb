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
mod select;
mod sink;

pub use sink::latency_lines;
#[cfg(test)]
use sink::Recent;

use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crossbeam_channel::bounded;
use ringbuf::traits::Split;
use ringbuf::HeapRb;

use capture::{capture, Capture};
use select::select_stage;

use crate::appearance::Predictor;
use crate::composite::CompositeOptions;
use crate::composite::ObscureStyle;
use crate::landmarks::LandmarkTrack;
use crate::landmarks::{FaceLandmarks, FrameLandmarks};
use crate::outfile::OutFile;
use crate::pipeline::{
    Frame, LandmarkWork, Method, Observed, PipelineError, RunReport, StageSetup, Stages, TargetKit,
    VerifyConfig,
};
use crate::privacy::GateConfig;
use crate::target::{ModelKind, Target};
use crate::video::{Decoder, Encoder, EncoderSettings, VideoInfo};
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
const CYCLE: [Method; 4] = [
    Method::Model(ModelKind::Personal),
    Method::Model(ModelKind::Generic),
    Method::Copy,
    Method::Model(ModelKind::Direct),
];

/// The methods the target supports, in [`CYCLE`] order, and the index of the one to start with.
fn methods_of(
    target: &Target,
    start: Option<Method>,
) -> Result<(Vec<(Method, Predictor)>, usize), PipelineError> {
    let mut methods = Vec::new();
    for m in CYCLE {
        match m {
            Method::Model(kind) => {
                if let Some(p) = target.predictor(kind) {
                    methods.push((m, p.clone()));
                }
            }
            Method::Copy => methods.push((m, Predictor::zero(0, 2 * crate::N_POINTS))),
        }
    }
    let start = start.unwrap_or(Method::Model(target.default_kind()));
    let index = methods
        .iter()
        .position(|(m, _)| *m == start)
        .ok_or_else(|| PipelineError::NoModel {
            target: target.name.clone(),
            kind: match start {
                Method::Model(kind) => kind,
                // Copy is in every list.
                Method::Copy => ModelKind::Direct,
            },
        })?;
    Ok((methods, index))
}

pub fn method_name(m: Method) -> String {
    match m {
        Method::Model(kind) => format!("{kind:?}").to_lowercase(),
        Method::Copy => "copy".into(),
    }
}

/// Runs a live session until the input ends, `quit` is set, or the limits are reached.
pub fn run(
    config: LiveConfig,
    display: Option<&mut dyn Display>,
) -> Result<LiveReport, PipelineError> {
    let is_device = is_device(&config.input)
        || matches!(
            config.input_format.as_deref(),
            Some("v4l2" | "video4linux2")
        );
    let paced = !is_device && (config.realtime || config.input_format.as_deref() == Some("lavfi"));
    let decoder = Decoder::open_with_options(
        &config.input,
        config.input_format.as_deref(),
        &config.input_options,
    )?;
    let info = decoder.info().clone();
    if info.width % 2 == 1 || info.height % 2 == 1 {
        return Err(PipelineError::OddSize {
            input: config.input.clone(),
            width: info.width,
            height: info.height,
        });
    }
    let neutrals = match &config.landmarks {
        LiveLandmarks::File(track) => Some(crate::pipeline::setup::file_neutrals(
            track,
            config.min_confidence,
            None,
        )?),
        LiveLandmarks::Feed(_) | LiveLandmarks::Tracker(..) => None,
    };
    let feed = match &config.landmarks {
        LiveLandmarks::Feed(f) => Some(f.clone()),
        _ => None,
    };
    let mut source = match config.landmarks {
        LiveLandmarks::File(track) => {
            crate::landmarks::check::check_geometry(&track, info.width, info.height)?;
            Source::Offline(crate::pipeline::Source::File {
                track,
                min_confidence: config.min_confidence,
                // Live, a landmark file is trusted to hold every face (the verifier still looks).
                undescribed: None,
            })
        }
        LiveLandmarks::Feed(f) => Source::Feed(f),
        LiveLandmarks::Tracker(mut tc, dc) => {
            // Live, frames do not wait for a whole-frame search.
            tc.background = true;
            let t = crate::pipeline::setup::open_tracker(tc, &dc)?;
            Source::Offline(crate::pipeline::Source::Tracker(Box::new(t)))
        }
    };
    let mut tracker_stats = None;
    // The methods to cycle: the first target's; the other targets take the same method when they
    // have it, and direct warp when they do not.
    let (first_methods, start) = match config.targets.first() {
        Some(t) => methods_of(t, config.method)?,
        None => (
            vec![(
                Method::Model(ModelKind::Direct),
                Predictor::zero(0, 2 * crate::N_POINTS),
            )],
            0,
        ),
    };
    let method_names: Vec<String> = first_methods.iter().map(|(m, _)| method_name(*m)).collect();
    let kits: Vec<TargetKit> = config
        .targets
        .iter()
        .map(|t| {
            let methods = first_methods
                .iter()
                .map(|(m, _)| {
                    let p = crate::pipeline::setup::predictor_for(t, *m)
                        .unwrap_or_else(|_| Predictor::zero(0, 2 * crate::N_POINTS));
                    (*m, p)
                })
                .collect();
            TargetKit::new(t.clone(), info.color, methods)
        })
        .collect::<Result<_, _>>()?;
    let current = Arc::new(AtomicUsize::new(start));
    let first_neutral = neutrals.as_ref().and_then(|n| n.values().next().cloned());
    let forget_after = match &source {
        Source::Offline(crate::pipeline::Source::Tracker(_)) => 1,
        _ => 30,
    };
    let choices = Arc::new(std::sync::Mutex::new(Vec::new()));
    let chooser = config.chooser.clone().map(|spec| {
        let recognizer = crate::pipeline::setup::choice_recognizer();
        crate::pipeline::choose::Chooser::new(spec, recognizer, info.color, choices.clone())
    });
    let work = LandmarkWork::new(
        config.gate.clone(),
        crate::pipeline::setup::gate_mesh(&config.targets, first_neutral.as_deref())?,
        kits.len(),
        forget_after,
    )
    .with_chooser(chooser);
    let mut stages = Stages::new(StageSetup {
        kits: &kits,
        neutrals,
        current: current.clone(),
        copy: Default::default(),
        composite: config.composite,
        others: config.others,
        verify: &config.verify,
    })?;

    // The device first: a recording is not started for a run that cannot begin.
    let mut device = match &config.output_device {
        Some(dev) => Some(open_output_device(dev, &info)?),
        None => None,
    };

    let mut record = match &config.record {
        Some((path, settings)) => {
            let settings = EncoderSettings {
                low_latency: true,
                // The loop drops frames to keep up: no other stream would stay in step.
                copy_audio: false,
                copy_streams: false,
                ..settings.clone()
            };
            let file = OutFile::begin(Path::new(path), &[Path::new(&config.input)])?;
            let enc = Encoder::create(&file.path().to_string_lossy(), &decoder, &settings)
                .map_err(|e| e.naming(path))?;
            Some((enc, file))
        }
        None => None,
    };
    let ring = HeapRb::<Box<Frame>>::new(config.ring.max(1));
    let (prod, cons) = ring.split();
    let (tx_recycle, rx_recycle) = bounded::<Box<Frame>>(config.ring + 16);
    let (tx_lm, rx_shape) = bounded::<Box<Frame>>(1);

    let quit = config.quit.clone();
    let failed = Arc::new(AtomicBool::new(false));
    let captured_all = Arc::new(AtomicBool::new(false));
    let want_source = Arc::new(AtomicBool::new(
        display.as_ref().is_some_and(|d| d.wants_source()),
    ));
    let counters = Arc::new(Counters::default());
    let started = Instant::now();
    // A duration past what an Instant can hold is no limit (adding it would panic).
    let deadline = config.duration.and_then(|d| started.checked_add(d));
    let selector = std::sync::OnceLock::<std::thread::Thread>::new();

    let result = std::thread::scope(|s| {
        let h_cap = {
            let (quit, failed, done) = (quit.clone(), failed.clone(), captured_all.clone());
            let (want_source, counters) = (want_source.clone(), counters.clone());
            let selector = &selector;
            let input = config.input.clone();
            let (format, options) = (config.input_format.clone(), config.input_options.clone());
            let looped = config.looped;
            s.spawn(move || {
                let r = capture(
                    Capture {
                        decoder,
                        input,
                        format,
                        options,
                        paced,
                        looped,
                        is_device,
                    },
                    prod,
                    rx_recycle,
                    &quit,
                    &failed,
                    &want_source,
                    &counters,
                    selector,
                );
                done.store(true, Ordering::SeqCst);
                if let Some(t) = selector.get() {
                    t.unpark();
                }
                if r.is_err() {
                    failed.store(true, Ordering::SeqCst);
                }
                r
            })
        };
        let h_lm = {
            let (quit, failed, done) = (quit.clone(), failed.clone(), captured_all.clone());
            let counters = counters.clone();
            let tx_recycle = tx_recycle.clone();
            let selector = &selector;
            let tracker_stats = &mut tracker_stats;
            let (wait, min_conf) = (config.landmark_wait, config.min_confidence);
            let max_in_flight = config.in_flight.max(1);
            let interval = 1.0 / info.frame_rate.map_or(30.0, |r| r.as_f64()).max(1.0);
            s.spawn(move || {
                let _ = selector.set(std::thread::current());
                let mut work = work;
                select_stage(
                    cons,
                    tx_lm,
                    tx_recycle,
                    &quit,
                    &failed,
                    &done,
                    &counters,
                    max_in_flight,
                    |f: &mut Frame| {
                        work.detect_cut(f);
                        let seen = match &mut source {
                            Source::Offline(s) => s.observe(f, &work),
                            Source::Feed(feed) => {
                                let lm = feed.get(f.index, f.time, interval, wait, min_conf);
                                let complete = lm != FrameLandmarks::Missing;
                                Observed {
                                    faces: if complete {
                                        vec![FaceLandmarks {
                                            id: 0,
                                            landmarks: lm,
                                            region: None,
                                        }]
                                    } else {
                                        Vec::new()
                                    },
                                    complete,
                                    sightings: Vec::new(),
                                }
                            }
                        };
                        work.decide(f, seen);
                    },
                );
                if let Source::Offline(crate::pipeline::Source::Tracker(t)) = &source {
                    *tracker_stats = Some((t.tracker_stats(), t.stats()));
                }
                Ok::<(), PipelineError>(())
            })
        };
        let (rx_sink, middle) = stages.spawn(s, rx_shape, 1, &failed);

        // The sink, on this thread.
        let (sink, ended, sink_err) = sink::run(
            &rx_sink,
            sink::Outputs {
                record: &mut record,
                device: &mut device,
                display,
            },
            &sink::Context {
                quit: &quit,
                want_source: &want_source,
                counters: &counters,
                current: &current,
                method_names: &method_names,
                color: info.color,
                print_status: config.print_status,
                record_timeline: config.record_timeline,
                max_frames: config.max_frames,
                deadline,
                started,
                recycle: &tx_recycle,
            },
        );
        let mut ended_by = ended;
        if sink_err.is_some() {
            failed.store(true, Ordering::SeqCst);
        }
        // Drain what is still in flight so every stage can end.
        for f in rx_sink.iter() {
            counters.in_flight.fetch_sub(1, Ordering::SeqCst);
            drop(f);
        }
        let first_err = crate::pipeline::first_error(
            sink_err,
            [(h_cap.join(), "capture"), (h_lm.join(), "landmarks")],
        );
        let first_err = middle.join(first_err);
        if quit.load(Ordering::SeqCst) && ended_by == "input ended" {
            ended_by = "interrupted".into();
        }
        match first_err {
            Some(e) => Err(e),
            None => Ok((sink, ended_by)),
        }
    });
    let (sink, ended_by) = match result {
        Ok(v) => v,
        Err(e) => {
            if let Some((enc, _file)) = record.take() {
                // Dropping the file removes the partial recording.
                enc.abandon();
            }
            return Err(e);
        }
    };
    let mut streams = Vec::new();
    if let Some((enc, file)) = record.take() {
        streams = enc.finish()?.streams;
        file.commit()?;
    }
    if let Some(dev) = device.take() {
        dev.finish()?;
    }
    let wall_s = started.elapsed().as_secs_f64();
    let (rows, bad) = match &feed {
        Some(f) => {
            let (r, b, _) = f.counts();
            (Some(r), Some(b))
        }
        None => (None, None),
    };
    let names = crate::pipeline::setup::target_names(&config.targets);
    let choices = choices.lock().map(|c| c.clone()).unwrap_or_default();
    Ok(LiveReport {
        run: RunReport {
            targets: sink.tally.targets(&names, &choices),
            dropped: counters.dropped(),
            tracker: tracker_stats.map(|(t, _)| t),
            face_search: tracker_stats.map(|(_, s)| s),
            interrupted: ended_by == "interrupted" || ended_by == "quit",
            timeline: sink.timeline,
            streams,
            ..RunReport::new(
                &sink.tally,
                &sink.stats,
                wall_s,
                method_names
                    .get(current.load(Ordering::Relaxed) % method_names.len().max(1))
                    .cloned()
                    .unwrap_or_default(),
                config
                    .record
                    .as_ref()
                    .map(|r| r.0.clone())
                    .unwrap_or_default(),
            )
        },
        captured: counters.captured.load(Ordering::SeqCst),
        dropped_late: counters.late.load(Ordering::SeqCst),
        landmark_rows: rows,
        landmark_bad_lines: bad,
        ended_by,
    })
}

/// Whether an input names a V4L2 device.
pub fn is_device(input: &str) -> bool {
    input.starts_with("/dev/video")
}

/// A v4l2loopback device as an output: raw 4:2:0 frames through FFmpeg's v4l2 muxer.
fn open_output_device(dev: &str, info: &VideoInfo) -> Result<Encoder, PipelineError> {
    if !std::path::Path::new(dev).exists() {
        return Err(PipelineError::OutputDevice {
            device: dev.to_string(),
            source: None,
        });
    }
    let settings = EncoderSettings {
        codec: "rawvideo".into(),
        format: Some("v4l2".into()),
        copy_audio: false,
        low_latency: true,
        ..EncoderSettings::default()
    };
    Encoder::create_for(dev, info, &settings)
        .map_err(|e| PipelineError::OutputDevice {
            device: dev.to_string(),
            source: Some(e),
        })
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
