//! `fat live`'s front end around the stage graph it shares with `fat deidentify`
//! (`pipeline/graph.rs`): the source (capture into the ring, then the newest-frame selection with
//! the landmark work) and the sink (window, recording, virtual camera) on the calling thread.
//!
//! A run goes in four steps: [`Input::open`] and [`open_source`] open the input and the landmark
//! source, [`Kits::new`] the targets' kits with the methods the window cycles, [`Outputs::open`]
//! the device and the recording (all refusing what cannot work before any frame is captured);
//! [`threads`] runs capture, selection, the shared stages and the sink; [`report`] finalizes the
//! outputs and counts.

use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::Instant;

use crossbeam_channel::{bounded, Receiver, Sender};
use ringbuf::traits::Split;
use ringbuf::{HeapCons, HeapProd, HeapRb};

use super::capture::{capture, Capture};
use super::select::select_stage;
use super::sink::{self, SinkState};
use super::{
    is_device, Counters, Display, LandmarkFeed, LiveConfig, LiveLandmarks, LiveReport, Source,
    CYCLE,
};
use crate::appearance::Predictor;
use crate::landmarks::{FaceLandmarks, FrameLandmarks};
use crate::outfile::OutFile;
use crate::pipeline::choose::{Choice, Chooser};
use crate::pipeline::setup::{self, Neutrals};
use crate::pipeline::{
    Frame, LandmarkWork, Method, Observed, PipelineError, RunReport, StageSetup, Stages, TargetKit,
};
use crate::target::{ModelKind, Target};
use crate::track::multi::MultiStats;
use crate::track::TrackStats;
use crate::video::{Decoder, Encoder, EncoderSettings, VideoInfo};

/// Runs a live session until the input ends, `quit` is set, or the limits are reached.
pub fn run(
    mut config: LiveConfig,
    display: Option<&mut dyn Display>,
) -> Result<LiveReport, PipelineError> {
    // The landmark source moves into the run; the rest of the configuration is read as it goes.
    let landmarks = std::mem::replace(
        &mut config.landmarks,
        LiveLandmarks::Tracker(Default::default(), Default::default()),
    );
    let input = Input::open(&config)?;
    let (source, neutrals, feed) = open_source(&config, landmarks, &input.info)?;
    let kits = Kits::new(&config, &input.info)?;
    let choices = Arc::new(Mutex::new(Vec::new()));
    let work = kits.work(
        &config,
        &source,
        neutrals.as_ref(),
        &input.info,
        choices.clone(),
    )?;
    let mut stages = Stages::new(StageSetup {
        kits: &kits.kits,
        neutrals,
        current: kits.current.clone(),
        copy: Default::default(),
        composite: config.composite,
        others: config.others,
        verify: &config.verify,
    })?;
    let mut outputs = Outputs::open(&config, &input)?;
    let shared = Shared {
        counters: Counters::default(),
        failed: AtomicBool::new(false),
        captured_all: AtomicBool::new(false),
        want_source: AtomicBool::new(display.as_ref().is_some_and(|d| d.wants_source())),
        selector: OnceLock::new(),
        started: Instant::now(),
    };
    let run = Run {
        config: &config,
        kits: &kits,
        shared: &shared,
    };
    let ended = match threads(
        &run,
        input,
        source,
        work,
        &mut stages,
        &mut outputs,
        display,
    ) {
        Ok(v) => v,
        Err(e) => {
            if let Some((enc, _file)) = outputs.record.take() {
                // Dropping the file removes the partial recording.
                enc.abandon();
            }
            return Err(e);
        }
    };
    report(&run, outputs, ended, feed.as_ref(), &choices)
}

/// The input, opened: a device paces itself; a file is paced with `--realtime`, lavfi always.
struct Input {
    decoder: Decoder,
    info: VideoInfo,
    is_device: bool,
    paced: bool,
}

impl Input {
    fn open(config: &LiveConfig) -> Result<Input, PipelineError> {
        let format = config.input_format.as_deref();
        let is_device = is_device(&config.input) || matches!(format, Some("v4l2" | "video4linux2"));
        let paced = !is_device && (config.realtime || format == Some("lavfi"));
        let decoder = Decoder::open_with_options(&config.input, format, &config.input_options)?;
        let info = decoder.info().clone();
        if info.width % 2 == 1 || info.height % 2 == 1 {
            return Err(PipelineError::OddSize {
                input: config.input.clone(),
                width: info.width,
                height: info.height,
            });
        }
        Ok(Input {
            decoder,
            info,
            is_device,
            paced,
        })
    }
}

/// The landmark source, opened: a file's faces with their neutrals, a feed (kept a second time for
/// its counts), or the tracker searching in the background (live frames do not wait for it).
fn open_source(
    config: &LiveConfig,
    landmarks: LiveLandmarks,
    info: &VideoInfo,
) -> Result<(Source, Option<Neutrals>, Option<LandmarkFeed>), PipelineError> {
    Ok(match landmarks {
        LiveLandmarks::File(track) => {
            let neutrals = setup::file_neutrals(&track, config.min_confidence, None)?;
            crate::landmarks::check::check_geometry(&track, info.width, info.height)?;
            let source = Source::Offline(crate::pipeline::Source::File {
                track,
                min_confidence: config.min_confidence,
                // Live, a landmark file is trusted to hold every face (the verifier still looks).
                undescribed: None,
            });
            (source, Some(neutrals), None)
        }
        LiveLandmarks::Feed(f) => (Source::Feed(f.clone()), None, Some(f)),
        LiveLandmarks::Tracker(mut tc, dc) => {
            tc.background = true;
            let t = setup::open_tracker(tc, &dc)?;
            let source = Source::Offline(crate::pipeline::Source::Tracker(Box::new(t)));
            (source, None, None)
        }
    })
}

/// The targets' kits, each with the methods the window's `m` key cycles: the first target's; the
/// other targets take the same method when they have it, and direct warp when they do not.
struct Kits {
    kits: Vec<TargetKit>,
    method_names: Vec<String>,
    /// The method in use, an index into `method_names` (the window's key moves it).
    current: Arc<AtomicUsize>,
}

impl Kits {
    fn new(config: &LiveConfig, info: &VideoInfo) -> Result<Kits, PipelineError> {
        let zero = || Predictor::zero(0, 2 * crate::N_POINTS);
        let (first, start) = match config.targets.first() {
            Some(t) => methods_of(t, config.method)?,
            None => (vec![(Method::Model(ModelKind::Direct), zero())], 0),
        };
        let kits = config
            .targets
            .iter()
            .map(|t| {
                let methods = first
                    .iter()
                    .map(|(m, _)| (*m, setup::predictor_for(t, *m).unwrap_or_else(|_| zero())))
                    .collect();
                TargetKit::new(t.clone(), info.color, methods)
            })
            .collect::<Result<_, _>>()?;
        Ok(Kits {
            kits,
            method_names: first.iter().map(|(m, _)| method_name(*m)).collect(),
            current: Arc::new(AtomicUsize::new(start)),
        })
    }

    /// The landmark stage's work: the gate (its mesh from the first neutral known), and with the
    /// built-in targets the chooser.
    fn work(
        &self,
        config: &LiveConfig,
        source: &Source,
        neutrals: Option<&Neutrals>,
        info: &VideoInfo,
        choices: Arc<Mutex<Vec<Choice>>>,
    ) -> Result<LandmarkWork, PipelineError> {
        let forget_after = match source {
            Source::Offline(crate::pipeline::Source::Tracker(_)) => 1,
            _ => 30,
        };
        let chooser = config
            .chooser
            .clone()
            .map(|spec| Chooser::new(spec, setup::choice_recognizer(), info.color, choices));
        let first_neutral = neutrals.and_then(|n| n.values().next().cloned());
        let mesh = setup::gate_mesh(&config.targets, first_neutral.as_deref())?;
        Ok(
            LandmarkWork::new(config.gate.clone(), mesh, self.kits.len(), forget_after)
                .with_chooser(chooser),
        )
    }

    /// The name of the method in use.
    fn current_name(&self) -> String {
        let n = self.method_names.len().max(1);
        self.method_names
            .get(self.current.load(Ordering::Relaxed) % n)
            .cloned()
            .unwrap_or_default()
    }
}

/// The methods the target supports, in [`CYCLE`] order, and the index of the one to start with.
pub(super) fn methods_of(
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

/// Where the output goes besides the window: a virtual camera, a recording.
struct Outputs {
    device: Option<Encoder>,
    record: Option<(Encoder, OutFile)>,
}

impl Outputs {
    /// The device first: a recording is not started for a run that cannot begin.
    fn open(config: &LiveConfig, input: &Input) -> Result<Outputs, PipelineError> {
        let device = match &config.output_device {
            Some(dev) => Some(open_output_device(dev, &input.info)?),
            None => None,
        };
        let record = match &config.record {
            Some((path, settings)) => {
                let settings = EncoderSettings {
                    low_latency: true,
                    // The loop drops frames to keep up: no other stream would stay in step.
                    copy_audio: false,
                    copy_streams: false,
                    ..settings.clone()
                };
                let file = OutFile::begin(Path::new(path), &[Path::new(&config.input)])?;
                let enc =
                    Encoder::create(&file.path().to_string_lossy(), &input.decoder, &settings)
                        .map_err(|e| e.naming(path))?;
                Some((enc, file))
            }
            None => None,
        };
        Ok(Outputs { device, record })
    }
}

/// A v4l2loopback device as an output: raw 4:2:0 frames through FFmpeg's v4l2 muxer.
fn open_output_device(dev: &str, info: &VideoInfo) -> Result<Encoder, PipelineError> {
    if !Path::new(dev).exists() {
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
    Encoder::create_for(dev, info, &settings).map_err(|e| PipelineError::OutputDevice {
        device: dev.to_string(),
        source: Some(e),
    })
}

/// What the threads share besides their channels.
struct Shared {
    counters: Counters,
    failed: AtomicBool,
    /// The input ended (capture is done): the selection ends once the ring is empty.
    captured_all: AtomicBool,
    /// The window wants the source image with each frame.
    want_source: AtomicBool,
    /// The selection's thread, which capture wakes for each frame.
    selector: OnceLock<std::thread::Thread>,
    started: Instant,
}

/// A run's fixed parts, lent to [`threads`] and [`report`].
struct Run<'a> {
    config: &'a LiveConfig,
    kits: &'a Kits,
    shared: &'a Shared,
}

/// What the threads leave: the sink's figures, why the run ended, and the tracker's counters.
type Ended = (SinkState, String, Option<(TrackStats, MultiStats)>);

/// Capture and selection on their own threads, the shared stages on theirs, the sink on this one.
fn threads(
    run: &Run,
    input: Input,
    source: Source,
    work: LandmarkWork,
    stages: &mut Stages,
    outputs: &mut Outputs,
    display: Option<&mut dyn Display>,
) -> Result<Ended, PipelineError> {
    let (config, shared) = (run.config, run.shared);
    let (prod, cons) = HeapRb::<Box<Frame>>::new(config.ring.max(1)).split();
    let (tx_recycle, rx_recycle) = bounded::<Box<Frame>>(config.ring + 16);
    let (tx_lm, rx_shape) = bounded::<Box<Frame>>(1);
    let quit = &*config.quit;
    let mut tracker_stats = None;
    let interval = 1.0 / input.info.frame_rate.map_or(30.0, |r| r.as_f64()).max(1.0);
    let color = input.info.color;
    // A duration past what an Instant can hold is no limit (adding it would panic).
    let deadline = config.duration.and_then(|d| shared.started.checked_add(d));
    std::thread::scope(|s| {
        let h_cap = s.spawn(move || capture_thread(config, input, prod, rx_recycle, shared));
        let tracker_stats = &mut tracker_stats;
        let recycle = tx_recycle.clone();
        let h_lm = s.spawn(move || {
            let select = Select {
                ring: cons,
                tx: tx_lm,
                recycle,
                interval,
            };
            *tracker_stats = select_thread(config, source, work, select, shared);
            Ok::<(), PipelineError>(())
        });
        let (rx_sink, middle) = stages.spawn(s, rx_shape, 1, &shared.failed);
        let (sink, mut ended_by, sink_err) = sink::run(
            &rx_sink,
            sink::Outputs {
                record: &mut outputs.record,
                device: &mut outputs.device,
                display,
            },
            &sink::Context {
                quit,
                want_source: &shared.want_source,
                counters: &shared.counters,
                current: &run.kits.current,
                method_names: &run.kits.method_names,
                color,
                print_status: config.print_status,
                record_timeline: config.record_timeline,
                max_frames: config.max_frames,
                deadline,
                started: shared.started,
                recycle: &tx_recycle,
            },
        );
        if sink_err.is_some() {
            shared.failed.store(true, Ordering::SeqCst);
        }
        // Drain what is still in flight so every stage can end.
        for f in rx_sink.iter() {
            shared.counters.in_flight.fetch_sub(1, Ordering::SeqCst);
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
    })
    .map(|(sink, ended_by)| (sink, ended_by, tracker_stats))
}

/// The capture thread: the input into the ring, at its pace; when it ends, the selection is told.
fn capture_thread(
    config: &LiveConfig,
    input: Input,
    ring: HeapProd<Box<Frame>>,
    recycle: Receiver<Box<Frame>>,
    shared: &Shared,
) -> Result<(), PipelineError> {
    let c = Capture {
        decoder: input.decoder,
        input: config.input.clone(),
        format: config.input_format.clone(),
        options: config.input_options.clone(),
        paced: input.paced,
        looped: config.looped,
        is_device: input.is_device,
    };
    let r = capture(
        c,
        ring,
        recycle,
        &config.quit,
        &shared.failed,
        &shared.want_source,
        &shared.counters,
        &shared.selector,
    );
    shared.captured_all.store(true, Ordering::SeqCst);
    if let Some(t) = shared.selector.get() {
        t.unpark();
    }
    if r.is_err() {
        shared.failed.store(true, Ordering::SeqCst);
    }
    r
}

/// The selection thread's channels: the ring it takes the newest frame from, where it sends it,
/// where dropped frames go back; and the input's frame interval (s).
struct Select {
    ring: HeapCons<Box<Frame>>,
    tx: Sender<Box<Frame>>,
    recycle: Sender<Box<Frame>>,
    interval: f64,
}

/// The selection thread: the newest frame of the ring through the landmark work, whenever the
/// stages after it can take one. Returns the tracker's counters (with the tracker).
fn select_thread(
    config: &LiveConfig,
    mut source: Source,
    mut work: LandmarkWork,
    select: Select,
    shared: &Shared,
) -> Option<(TrackStats, MultiStats)> {
    let _ = shared.selector.set(std::thread::current());
    let (wait, min_conf, interval) = (config.landmark_wait, config.min_confidence, select.interval);
    select_stage(
        select.ring,
        select.tx,
        select.recycle,
        &config.quit,
        &shared.failed,
        &shared.captured_all,
        &shared.counters,
        config.in_flight.max(1),
        |f: &mut Frame| {
            work.detect_cut(f);
            let seen = observe(&mut source, &work, f, interval, wait, min_conf);
            work.decide(f, seen);
        },
    );
    match &source {
        Source::Offline(crate::pipeline::Source::Tracker(t)) => {
            Some((t.tracker_stats(), t.stats()))
        }
        _ => None,
    }
}

/// One frame's faces from the source: a file's or the tracker's as offline, or a feed's row (one
/// face), waited for up to `wait`.
fn observe(
    source: &mut Source,
    work: &LandmarkWork,
    f: &Frame,
    interval: f64,
    wait: std::time::Duration,
    min_conf: f64,
) -> Observed {
    match source {
        Source::Offline(s) => s.observe(f, work),
        Source::Feed(feed) => {
            let lm = feed.get(f.index, f.time, interval, wait, min_conf);
            let complete = lm != FrameLandmarks::Missing;
            let faces = match complete {
                true => vec![FaceLandmarks {
                    id: 0,
                    landmarks: lm,
                    region: None,
                }],
                false => Vec::new(),
            };
            Observed {
                faces,
                complete,
                ..Observed::default()
            }
        }
    }
}

/// Finalizes the recording and the device, and counts.
fn report(
    run: &Run,
    mut outputs: Outputs,
    ended: Ended,
    feed: Option<&LandmarkFeed>,
    choices: &Mutex<Vec<Choice>>,
) -> Result<LiveReport, PipelineError> {
    let (config, shared) = (run.config, run.shared);
    let (sink, ended_by, tracker_stats) = ended;
    let mut streams = Vec::new();
    if let Some((enc, file)) = outputs.record.take() {
        streams = enc.finish()?.streams;
        file.commit()?;
    }
    if let Some(dev) = outputs.device.take() {
        dev.finish()?;
    }
    let wall_s = shared.started.elapsed().as_secs_f64();
    let (rows, bad) = match feed {
        Some(f) => {
            let (r, b, _) = f.counts();
            (Some(r), Some(b))
        }
        None => (None, None),
    };
    let names = setup::target_names(&config.targets);
    let choices = choices.lock().map(|c| c.clone()).unwrap_or_default();
    let output = config.record.as_ref().map(|r| r.0.clone());
    let counters = &shared.counters;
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
                run.kits.current_name(),
                output.unwrap_or_default(),
            )
        },
        captured: counters.captured.load(Ordering::SeqCst),
        dropped_late: counters.late.load(Ordering::SeqCst),
        landmark_rows: rows,
        landmark_bad_lines: bad,
        ended_by,
    })
}
