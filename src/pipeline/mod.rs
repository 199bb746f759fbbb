//! The staged thread pipeline (DESIGN §1): decode → landmarks → shape → appearance → composite →
//! encode, one thread per stage, joined by bounded crossbeam channels so that a slow stage holds the
//! others back instead of filling memory.
//!
//! End of stream is the sender being dropped. Every stage returns `Result` and is joined; the first
//! error stops the others (through the shared `quit` flag and the closing channels) and is returned
//! with its cause. Ctrl-C (the caller sets `quit`) stops the decoder; the frames in flight drain and
//! the encoder finalizes a playable file. Frames' buffers go back from the encoder to the decoder on a
//! recycle channel, so the steady state allocates no frame.

pub mod stats;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

use crossbeam_channel::{bounded, Receiver, Sender};
use serde::Serialize;

use crate::animate::{Animated, Animator};
use crate::appearance::template::GrayF32;
use crate::appearance::Template;
use crate::composite::{CompositeOptions, Compositor, FaceTexture, MouthSource};
use crate::frame::Yuv420;
use crate::geometry::BBox;
use crate::landmarks::{FrameLandmarks, LandmarkTrack};
use crate::privacy::{Decision, Gate, GateConfig, Rejection};
use crate::target::{ModelKind, Target};
use crate::video::{Decoder, Encoder, EncoderSettings, Passthrough, VideoError};
use crate::Point;
pub use stats::{LatencyStats, Summary, Timings, STAGES};

/// Errors of a pipeline run.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error(transparent)]
    Video(#[from] VideoError),
    #[error("{0}")]
    Config(String),
    #[error("stage {stage}: {message}")]
    Stage {
        stage: &'static str,
        message: String,
    },
    #[error("output {path}: {source}")]
    Output {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// Where the landmarks of each frame come from.
pub enum LandmarkSource {
    /// A per-frame file, matched to decoded frames by frame number.
    Track(LandmarkTrack),
    /// Found in each frame by the built-in tracker (dlib), on the landmark stage's thread. The
    /// source's neutral is then estimated from the frames as they come (the median shape of the
    /// accepted frames so far).
    Tracker(crate::track::TrackerConfig),
}

/// The compositor and the privacy gate of a run. The gate's flip test needs a frontal face on the
/// mesh: the source's neutral when known, else the target's.
pub(crate) fn face_stages(
    target: &Target,
    template: &Template,
    color: crate::frame::ColorSpec,
    composite: CompositeOptions,
    gate: &GateConfig,
    neutral: Option<&[Point]>,
) -> Result<(Compositor, Gate), PipelineError> {
    let texture = FaceTexture::new(&target.photo, &target.neutral, color);
    let compositor = Compositor::new(target.mesh.clone(), template.clone(), texture, composite)
        .map_err(|e| PipelineError::Config(format!("target: {e}")))?;
    let gate = Gate::new(
        gate.clone(),
        Some((&target.mesh, neutral.unwrap_or(&target.neutral))),
    );
    Ok((compositor, gate))
}

/// The built-in tracker's view of one frame, as the privacy gate reads landmarks.
pub(crate) fn tracked_landmarks(tracker: &mut crate::track::Tracker, f: &Frame) -> FrameLandmarks {
    let img = &f.image;
    let r = tracker.track(&img.y, img.width, img.height, f.time);
    match r.points68.as_deref().and_then(crate::landmarks::to_paper66) {
        Some(p) => FrameLandmarks::Good(p),
        None if r.face_box.is_some() => FrameLandmarks::LowConfidence(r.confidence),
        None => FrameLandmarks::Missing,
    }
}

/// Everything a de-identification run needs.
pub struct DeidentifyConfig {
    /// Input path, URL or `-` (stdin).
    pub input: String,
    pub input_format: Option<String>,
    /// Output path or `-` (stdout).
    pub output: String,
    pub encoder: EncoderSettings,
    pub landmarks: LandmarkSource,
    /// Rows with a lower confidence are "no landmarks".
    pub min_confidence: f64,
    pub target: Target,
    /// The appearance model (the target's default when `None`).
    pub method: Option<Method>,
    pub composite: CompositeOptions,
    pub gate: GateConfig,
    /// The frame (0-based) whose landmarks are the source's neutral; the median shape when `None`.
    pub neutral_frame: Option<u64>,
    /// Capacity of each channel between stages.
    pub channel_capacity: usize,
    /// Stop after this many frames.
    pub max_frames: Option<u64>,
    /// Write a PNG with source | output for a few frames.
    pub side_by_side: Option<PathBuf>,
    /// Show a progress bar (on stderr).
    pub progress: bool,
    /// Set to stop the run early (Ctrl-C): the output is still finalized.
    pub quit: Arc<AtomicBool>,
}

/// What happened to the faces of a run, and how long it took.
#[derive(Debug, Clone, Serialize)]
pub struct RunReport {
    /// Frames written (or shown).
    pub frames: u64,
    /// Frames dropped to keep the delay bounded (live runs; offline nothing is dropped).
    pub dropped: u64,
    pub replaced: u64,
    pub held: u64,
    pub obscured: u64,
    /// Frames whose own landmarks were unusable, by reason.
    pub rejected: BTreeMap<String, u64>,
    /// The built-in tracker's counters (frames with no face, searches, …), when it found the landmarks.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tracker: Option<crate::track::TrackStats>,
    pub interrupted: bool,
    pub wall_s: f64,
    pub fps: f64,
    pub method: String,
    /// Time inside each stage.
    pub stages: BTreeMap<String, Summary>,
    /// Time waiting in the channel before each stage.
    pub waits: BTreeMap<String, Summary>,
    pub end_to_end: Summary,
    pub output: String,
    /// Every frame's stage instants (frame index, timings), when asked for (live runs).
    #[serde(skip)]
    pub timeline: Vec<(u64, Timings)>,
}

impl RunReport {
    /// The one-line summary printed at the end of a run.
    pub fn summary_line(&self) -> String {
        let stages: Vec<String> = STAGES
            .iter()
            .map(|s| format!("{s} {:.2}", self.stages.get(*s).map_or(0.0, |v| v.mean_ms)))
            .collect();
        format!(
            "{} frames ({:.1} fps): {} replaced, {} held, {} obscured{}{}; mean ms per stage: {}",
            self.frames,
            self.fps,
            self.replaced,
            self.held,
            self.obscured,
            self.tracker
                .map(|t| format!(", no face found in {}", t.no_face))
                .unwrap_or_default(),
            if self.interrupted {
                " (interrupted)"
            } else {
                ""
            },
            stages.join(", ")
        )
    }
}

/// The appearance model of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// A predictor of the target file (personal, generic, or direct warp).
    Model(ModelKind),
    /// The source's own appearance change (needs a seekable input to read the neutral frame first).
    Copy,
}

/// The good frame whose shape is nearest the neutral estimate (after a similarity on all points).
fn nearest_to_neutral(
    track: &LandmarkTrack,
    min_confidence: f64,
    neutral: &[Point],
) -> Option<u64> {
    let mut best: Option<(f64, u64)> = None;
    for r in &track.rows {
        if let FrameLandmarks::Good(p) = track.get(r.frame, min_confidence) {
            if let Some(s) = crate::geometry::Similarity::fit(&p, neutral, None) {
                let d = crate::geometry::mean_displacement(&s.apply_all(&p), neutral);
                if best.is_none_or(|(bd, _)| d < bd) {
                    best = Some((d, r.frame));
                }
            }
        }
    }
    best.map(|b| b.1)
}

/// The Copy baseline's neutral appearance: decodes the input up to the neutral frame.
fn copy_source(
    config_input: &str,
    input_format: Option<&str>,
    track: &LandmarkTrack,
    min_confidence: f64,
    neutral_frame: Option<u64>,
    neutral: &[Point],
    template: &Template,
) -> Result<crate::animate::CopyAppearance, PipelineError> {
    if config_input == "-" {
        return Err(PipelineError::Config(
            "--method copy reads the neutral frame first, so it needs an input file, not stdin"
                .into(),
        ));
    }
    let index = neutral_frame
        .or_else(|| nearest_to_neutral(track, min_confidence, neutral))
        .ok_or_else(|| {
            PipelineError::Config(
                "no frame with usable landmarks for the Copy baseline's neutral".into(),
            )
        })?;
    let FrameLandmarks::Good(shape) = track.get(index, min_confidence) else {
        return Err(PipelineError::Config(format!(
            "frame {} has no usable landmarks",
            index + 1
        )));
    };
    let mut d = Decoder::open(config_input, input_format)?;
    while let Some(f) = d.next_frame(None)? {
        if f.index == index {
            return crate::animate::CopyAppearance::new(template, &f.image, &shape).ok_or_else(
                || {
                    PipelineError::Config(format!(
                        "frame {}: the face is outside the frame",
                        index + 1
                    ))
                },
            );
        }
    }
    Err(PipelineError::Config(format!(
        "the input ends before frame {}",
        index + 1
    )))
}

/// How a frame's face was handled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaceStatus {
    Replaced,
    Held,
    Obscured,
}

/// A frame on its way through the pipeline.
pub struct Frame {
    pub index: u64,
    /// Presentation timestamp in the input stream's time base.
    pub pts: Option<i64>,
    /// Seconds from the first frame (for trackers' filters and live landmark joining).
    pub time: f64,
    pub image: Yuv420,
    pub passthrough: Vec<Passthrough>,
    /// A copy of the input image, kept only for the frames of the side-by-side sheet.
    pub original: Option<Yuv420>,
    pub decision: Option<Decision>,
    pub status: FaceStatus,
    pub animated: Animated,
    pub delta: GrayF32,
    pub has_delta: bool,
    pub timings: Timings,
}

impl Frame {
    /// A frame for a decoded image, in a recycled shell when there is one (its buffers are reused).
    pub(crate) fn reuse(
        shell: Option<Box<Frame>>,
        decoded: crate::video::DecodedFrame,
        original: Option<Yuv420>,
    ) -> Box<Frame> {
        match shell {
            Some(mut f) => {
                f.index = decoded.index;
                f.pts = decoded.pts;
                f.time = 0.0;
                f.image = decoded.image;
                f.passthrough = decoded.passthrough;
                f.original = original;
                f.decision = None;
                f.status = FaceStatus::Obscured;
                f.has_delta = false;
                f.timings = Timings::default();
                f
            }
            None => Box::new(Frame {
                index: decoded.index,
                pts: decoded.pts,
                time: 0.0,
                image: decoded.image,
                passthrough: decoded.passthrough,
                original,
                decision: None,
                status: FaceStatus::Obscured,
                animated: Animated::default(),
                delta: GrayF32 {
                    width: 0,
                    height: 0,
                    data: Vec::new(),
                },
                has_delta: false,
                timings: Timings::default(),
            }),
        }
    }

    /// Takes the image out (for the encoder, or for reuse by the decoder), leaving an empty one.
    pub(crate) fn take_image(&mut self) -> Yuv420 {
        std::mem::replace(
            &mut self.image,
            Yuv420 {
                width: 0,
                height: 0,
                y: vec![],
                u: vec![],
                v: vec![],
            },
        )
    }
}

/// A video error on stdin, with what usually causes it.
fn stdin_hint(e: VideoError) -> PipelineError {
    PipelineError::Config(format!(
        "{e} (reading from stdin: an mp4 must have its index first, e.g. `ffmpeg … -movflags \
         +faststart`, or send matroska: `ffmpeg -i in.mp4 -c copy -f matroska -`)"
    ))
}

/// The source landmarks a decision draws with, if any.
pub(crate) fn source_of(decision: &Option<Decision>) -> Option<&[Point]> {
    match decision {
        Some(Decision::Replace(s)) | Some(Decision::Hold(s, _)) => Some(s),
        _ => None,
    }
}

/// The name under which an output is written until it is complete: a hidden file in the same folder,
/// with the same extension (so the container can still be guessed from it).
pub fn partial_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "output".into());
    let (stem, ext) = match name.rfind('.') {
        Some(i) if i > 0 => (&name[..i], &name[i..]),
        _ => (name.as_str(), ""),
    };
    path.with_file_name(format!(".{stem}.partial-{}{ext}", std::process::id()))
}

fn stage_err(stage: &'static str) -> impl Fn(String) -> PipelineError {
    move |message| PipelineError::Stage { stage, message }
}

/// The source neutral of a landmark file: the median shape of its good frames.
pub(crate) fn track_neutral(
    track: &LandmarkTrack,
    min_confidence: f64,
) -> Result<Vec<Point>, PipelineError> {
    source_neutral(track, min_confidence, None)
}

/// Chooses the source neutral: the given frame's landmarks, or the median shape of the track.
fn source_neutral(
    track: &LandmarkTrack,
    min_confidence: f64,
    frame: Option<u64>,
) -> Result<Vec<Point>, PipelineError> {
    if let Some(f) = frame {
        return match track.get(f, min_confidence) {
            FrameLandmarks::Good(p) => Ok(p),
            other => Err(PipelineError::Config(format!(
                "--neutral-frame {f}: that frame has no usable landmarks ({other:?}) in {}",
                track.path.display()
            ))),
        };
    }
    let good: Vec<Vec<Point>> = track
        .rows
        .iter()
        .filter_map(|r| match track.get(r.frame, min_confidence) {
            FrameLandmarks::Good(p) => Some(p),
            _ => None,
        })
        .collect();
    if good.is_empty() {
        return Err(PipelineError::Config(format!(
            "{}: no frame has usable landmarks (success = 1, confidence >= {min_confidence}, finite)",
            track.path.display()
        )));
    }
    let step = good.len().div_ceil(400);
    let sample: Vec<&[Point]> = good.iter().step_by(step).map(|v| v.as_slice()).collect();
    crate::geometry::pose::estimate_neutral(&sample)
        .ok_or_else(|| PipelineError::Config("cannot estimate the source's neutral face".into()))
}

fn side_by_side_indices(total: Option<u64>) -> Vec<u64> {
    match total {
        Some(n) if n >= 4 => (0..4).map(|i| (n - 1) * (2 * i + 1) / 8).collect(),
        Some(n) => (0..n).collect(),
        None => vec![0, 30, 60, 90],
    }
}

/// Runs a whole de-identification. The output is written under a temporary name and renamed when
/// complete (or interrupted and finalized); on error no output file is left.
pub fn run(config: DeidentifyConfig) -> Result<RunReport, PipelineError> {
    let to_stdout = config.output == "-";
    if !to_stdout && config.input != "-" {
        let same = match (
            std::fs::canonicalize(&config.input),
            std::fs::canonicalize(&config.output),
        ) {
            (Ok(a), Ok(b)) => a == b,
            _ => false,
        };
        if same {
            return Err(PipelineError::Config(format!(
                "the output {} is the input: choose another output path (the input is never overwritten)",
                config.output
            )));
        }
    }
    let final_path = PathBuf::from(&config.output);
    let write_path = if to_stdout {
        "-".to_string()
    } else {
        partial_path(&final_path).to_string_lossy().into_owned()
    };

    let pipe_hint = |e: VideoError| -> PipelineError {
        if config.input == "-" {
            stdin_hint(e)
        } else {
            e.into()
        }
    };
    let decoder =
        Decoder::open(&config.input, config.input_format.as_deref()).map_err(pipe_hint)?;
    let info = decoder.info().clone();
    if info.width % 2 == 1 || info.height % 2 == 1 {
        return Err(PipelineError::Config(format!(
            "{}: the video is {}x{}; 4:2:0 encoders need even sizes, and fat keeps the input's size: \
             crop or pad it first (e.g. ffmpeg -vf \"crop=trunc(iw/2)*2:trunc(ih/2)*2\")",
            config.input, info.width, info.height
        )));
    }
    let (track, mut tracker) = match config.landmarks {
        LandmarkSource::Track(t) => (Some(t), None),
        LandmarkSource::Tracker(c) => {
            if config.neutral_frame.is_some() {
                return Err(PipelineError::Config(
                    "--neutral-frame needs a landmark file (--landmarks); with the built-in tracker \
                     the neutral is estimated from the frames as they come"
                        .into(),
                ));
            }
            let t = crate::track::Tracker::new(c)
                .map_err(|e| PipelineError::Config(format!("landmark tracker: {e}")))?;
            (None, Some(t))
        }
    };
    if let Some(last) = track.as_ref().and_then(|t| t.last_frame()) {
        if let Some(n) = info.frames {
            if last + 1 < n {
                tracing::warn!(
                    "{} has landmarks up to frame {} but the video has {n} frames: the frames after it have no \
                     landmarks and will be held, then obscured",
                    track.as_ref().map_or_else(Default::default, |t| t.path.display().to_string()),
                    last + 1
                );
            }
        }
    }
    let neutral = match &track {
        Some(t) => Some(source_neutral(
            t,
            config.min_confidence,
            config.neutral_frame,
        )?),
        None => None,
    };
    let target = &config.target;
    let method = config
        .method
        .unwrap_or(Method::Model(target.default_kind()));
    let predictor = match method {
        Method::Model(kind) => target.predictor(kind).cloned().ok_or_else(|| {
            PipelineError::Config(format!(
                "the target file has no {} model (build it with `fat target --model`)",
                format!("{kind:?}").to_lowercase()
            ))
        })?,
        Method::Copy => crate::appearance::Predictor::zero(0, 2 * crate::N_POINTS),
    };
    let template = Template::new(&target.template_shape, &target.mesh, target.template_size);
    // The Copy baseline's neutral frame: found in the landmark file, or (tracker) the first frame
    // whose face is replaced.
    let copy = match (method, &track, &neutral) {
        (Method::Copy, Some(track), Some(neutral)) => Some(copy_source(
            &config.input,
            config.input_format.as_deref(),
            track,
            config.min_confidence,
            config.neutral_frame,
            neutral,
            &template,
        )?),
        _ => None,
    };
    let shape_work = ShapeWork::new(target, &template, neutral.as_deref())?;
    let appearance_work = AppearanceWork::fixed(&template, method, predictor, copy);
    let (mut compositor, gate) = face_stages(
        target,
        &template,
        info.color,
        config.composite,
        &config.gate,
        neutral.as_deref(),
    )?;

    let encoder = match Encoder::create(&write_path, &decoder, &config.encoder) {
        Ok(e) => e,
        Err(e) => {
            if !to_stdout {
                let _ = std::fs::remove_file(&write_path);
            }
            return Err(e.into());
        }
    };

    let cap = config.channel_capacity.max(1);
    let quit = config.quit.clone();
    let failed = Arc::new(AtomicBool::new(false));
    let sbs_indices = if config.side_by_side.is_some() {
        side_by_side_indices(info.frames)
    } else {
        Vec::new()
    };
    let progress = if config.progress {
        Some(progress_bar(info.frames))
    } else {
        None
    };
    let started = Instant::now();

    let mut tracker_stats: Option<crate::track::TrackStats> = None;
    let (tx_dec, rx_lm) = bounded::<Box<Frame>>(cap);
    let (tx_lm, rx_shape) = bounded::<Box<Frame>>(cap);
    let (tx_shape, rx_app) = bounded::<Box<Frame>>(cap);
    let (tx_app, rx_comp) = bounded::<Box<Frame>>(cap);
    let (tx_comp, rx_enc) = bounded::<Box<Frame>>(cap);
    let (tx_tail, rx_tail) = bounded::<Vec<Passthrough>>(1);
    // Frames in flight are bounded by the channels, so this never blocks the encoder.
    let (tx_recycle, rx_recycle) = bounded::<Box<Frame>>(6 * cap + 8);

    let result = std::thread::scope(|s| {
        let stop = |failed: &AtomicBool, r: Result<(), PipelineError>| {
            if r.is_err() {
                failed.store(true, Ordering::SeqCst);
            }
            r
        };
        let h_dec = {
            let (quit, failed) = (quit.clone(), failed.clone());
            let max = config.max_frames;
            s.spawn(move || {
                let r = decode_stage(
                    decoder,
                    tx_dec,
                    tx_tail,
                    rx_recycle,
                    &quit,
                    &failed,
                    max,
                    &sbs_indices,
                );
                stop(&failed, r)
            })
        };
        let h_lm = {
            let failed = failed.clone();
            let min_conf = config.min_confidence;
            let tracker_stats = &mut tracker_stats;
            s.spawn(move || {
                let mut gate = gate;
                let r = map_stage(1, rx_lm, tx_lm, &failed, |f| {
                    let lm = match (&track, &mut tracker) {
                        (Some(track), _) => track.get(f.index, min_conf),
                        (None, Some(t)) => tracked_landmarks(t, f),
                        (None, None) => FrameLandmarks::Missing,
                    };
                    f.decision = Some(gate.decide(lm));
                    Ok(())
                });
                *tracker_stats = tracker.as_ref().map(|t| t.stats());
                stop(&failed, r)
            })
        };
        let h_shape = {
            let failed = failed.clone();
            s.spawn(move || {
                let mut work = shape_work;
                let r = map_stage(2, rx_shape, tx_shape, &failed, |f| {
                    work.apply(f);
                    Ok(())
                });
                stop(&failed, r)
            })
        };
        let h_app = {
            let failed = failed.clone();
            s.spawn(move || {
                let mut work = appearance_work;
                let r = map_stage(3, rx_app, tx_app, &failed, |f| {
                    work.apply(f);
                    Ok(())
                });
                stop(&failed, r)
            })
        };
        let h_comp = {
            let failed = failed.clone();
            s.spawn(move || {
                let r = map_stage(4, rx_comp, tx_comp, &failed, |f| {
                    composite_frame(&mut compositor, f);
                    Ok(())
                });
                stop(&failed, r)
            })
        };
        let h_enc = {
            let failed = failed.clone();
            let progress = progress.clone();
            s.spawn(move || {
                let r = encode_stage(encoder, rx_enc, rx_tail, tx_recycle, &failed, progress);
                if r.is_err() {
                    failed.store(true, Ordering::SeqCst);
                }
                r
            })
        };
        let mut first_err = first_error(
            None,
            [
                (h_dec.join(), "decode"),
                (h_lm.join(), "landmarks"),
                (h_shape.join(), "shape"),
                (h_app.join(), "appearance"),
                (h_comp.join(), "composite"),
            ],
        );
        let enc = h_enc.join();
        let enc_out = match enc {
            Ok(Ok(out)) => Some(out),
            Ok(Err(e)) => {
                first_err.get_or_insert(e);
                None
            }
            Err(_) => {
                first_err.get_or_insert(PipelineError::Stage {
                    stage: "encode",
                    message: "the stage panicked".into(),
                });
                None
            }
        };
        match first_err {
            Some(e) => Err(e),
            None => enc_out.ok_or_else(|| PipelineError::Stage {
                stage: "encode",
                message: "no result".into(),
            }),
        }
    });
    if let Some(pb) = &progress {
        pb.finish_and_clear();
    }
    let out = match result {
        Ok(out) => out,
        Err(e) => {
            if !to_stdout {
                let _ = std::fs::remove_file(&write_path);
            }
            return Err(e);
        }
    };
    if !to_stdout {
        std::fs::rename(&write_path, &final_path).map_err(|source| PipelineError::Output {
            path: final_path.clone(),
            source,
        })?;
    }
    if let Some(path) = &config.side_by_side {
        write_side_by_side(path, &out.pairs, info.color)?;
    }
    let wall_s = started.elapsed().as_secs_f64();
    let mut rejected = BTreeMap::new();
    for (k, v) in out.rejected {
        rejected.insert(k, v);
    }
    Ok(RunReport {
        frames: out.frames,
        dropped: 0,
        tracker: tracker_stats,
        replaced: out.counts[0],
        held: out.counts[1],
        obscured: out.counts[2],
        rejected,
        interrupted: quit.load(Ordering::SeqCst),
        wall_s,
        fps: out.frames as f64 / wall_s.max(1e-9),
        method: match method {
            Method::Model(kind) => format!("{kind:?}").to_lowercase(),
            Method::Copy => "copy".into(),
        },
        stages: out.stats.stages(),
        waits: out.stats.waits(),
        end_to_end: out.stats.end_to_end(),
        output: config.output.clone(),
        timeline: Vec::new(),
    })
}

/// The shape stage: pose, transfer and placement of each frame's face, with the source's neutral
/// fixed (a landmark file gives it up front) or refined from the frames seen so far (live landmarks
/// and the built-in tracker, which have no whole track to take a median of).
pub(crate) struct ShapeWork {
    animator: Animator,
    estimator: Option<NeutralEstimator>,
}

impl ShapeWork {
    /// `neutral`: the source's neutral, or `None` to estimate it from the accepted frames as they come.
    pub(crate) fn new(
        target: &Target,
        template: &Template,
        neutral: Option<&[Point]>,
    ) -> Result<ShapeWork, PipelineError> {
        // Until a frame is seen, the target's own neutral stands in (it is replaced by the first
        // accepted frame's shape before any face is drawn).
        let start = neutral.unwrap_or(&target.neutral);
        let animator = Animator::new(
            &target.mesh,
            &target.neutral,
            template,
            start,
            crate::appearance::Predictor::zero(0, 2 * crate::N_POINTS),
        )
        .map_err(|e| PipelineError::Config(format!("source/target geometry: {e}")))?;
        Ok(ShapeWork {
            animator,
            estimator: neutral.is_none().then(NeutralEstimator::default),
        })
    }

    pub(crate) fn apply(&mut self, f: &mut Frame) {
        if let (Some(est), Some(Decision::Replace(src))) = (&mut self.estimator, &f.decision) {
            if let Some(n) = est.observe(src) {
                if let Err(e) = self.animator.set_source_neutral(&n) {
                    tracing::debug!("frame {}: neutral estimate not used: {e}", f.index);
                }
            }
        }
        // Borrow the source shape from the decision (no per-frame copy): the fields are disjoint
        // from `animated`.
        let replaced = matches!(f.decision, Some(Decision::Replace(_)));
        let animator = &self.animator;
        let result = source_of(&f.decision).map(|src| {
            animator
                .shape(src, &mut f.animated)
                .map_err(|e| (e, BBox::of(src)))
        });
        f.status = match result {
            Some(Ok(())) if replaced => FaceStatus::Replaced,
            Some(Ok(())) => FaceStatus::Held,
            Some(Err((e, bbox))) => {
                tracing::debug!("frame {}: {e}; obscured", f.index);
                f.decision = Some(Decision::Obscure(
                    bbox.map(|b| b.grown(1.8)),
                    Rejection::Degenerate,
                ));
                FaceStatus::Obscured
            }
            _ => FaceStatus::Obscured,
        };
    }
}

/// The source's neutral face estimated online: the median shape (DESIGN §3 "Pose") of the last
/// accepted frames, re-estimated after 1, 2, 4, … frames and then every 256.
#[derive(Debug, Default)]
pub(crate) struct NeutralEstimator {
    shapes: Vec<Vec<Point>>,
    seen: u64,
}

impl NeutralEstimator {
    /// At most this many recent shapes (about 13 s at 30 fps) enter the median.
    const WINDOW: usize = 400;

    /// Takes an accepted frame's shape; returns a new estimate when it is time for one.
    pub(crate) fn observe(&mut self, shape: &[Point]) -> Option<Vec<Point>> {
        if self.shapes.len() < Self::WINDOW {
            self.shapes.push(shape.to_vec());
        } else {
            let slot = (self.seen % Self::WINDOW as u64) as usize;
            self.shapes[slot].clear();
            self.shapes[slot].extend_from_slice(shape);
        }
        self.seen += 1;
        let due = self.seen.is_power_of_two() || self.seen.is_multiple_of(256);
        if !due {
            return None;
        }
        let refs: Vec<&[Point]> = self.shapes.iter().map(|s| s.as_slice()).collect();
        crate::geometry::pose::estimate_neutral(&refs)
    }
}

/// The appearance stage: the predicted (or, for the Copy baseline, measured) luminance change of
/// each frame. A live run can switch the method while it runs (`current` indexes `methods`).
pub(crate) struct AppearanceWork<'a> {
    template: &'a Template,
    methods: Vec<(Method, crate::appearance::Predictor)>,
    current: Arc<std::sync::atomic::AtomicUsize>,
    shown: usize,
    copy: Option<crate::animate::CopyAppearance>,
    /// The Copy baseline's neutral is taken from the first frame after switching to it (live).
    copy_from_next: bool,
    scratch: Vec<f32>,
    values: Vec<f32>,
}

impl<'a> AppearanceWork<'a> {
    /// One method for the whole run (`copy`: the Copy baseline's neutral, for `Method::Copy`).
    pub(crate) fn fixed(
        template: &'a Template,
        method: Method,
        predictor: crate::appearance::Predictor,
        copy: Option<crate::animate::CopyAppearance>,
    ) -> AppearanceWork<'a> {
        AppearanceWork {
            template,
            methods: vec![(method, predictor)],
            current: Arc::new(std::sync::atomic::AtomicUsize::new(0)),
            shown: 0,
            copy_from_next: method == Method::Copy && copy.is_none(),
            copy,
            scratch: Vec::new(),
            values: Vec::new(),
        }
    }

    /// Several methods to switch between; `current` (shared with the caller) picks one.
    pub(crate) fn switchable(
        template: &'a Template,
        methods: Vec<(Method, crate::appearance::Predictor)>,
        current: Arc<std::sync::atomic::AtomicUsize>,
    ) -> AppearanceWork<'a> {
        AppearanceWork {
            template,
            methods,
            current,
            shown: usize::MAX,
            copy: None,
            copy_from_next: true,
            scratch: Vec::new(),
            values: Vec::new(),
        }
    }

    pub(crate) fn apply(&mut self, f: &mut Frame) {
        let i = self.current.load(Ordering::Relaxed) % self.methods.len().max(1);
        if i != self.shown {
            self.shown = i;
            if self.copy_from_next {
                self.copy = None;
            }
        }
        let visible = f.status != FaceStatus::Obscured;
        let Some((method, predictor)) = self.methods.get(i) else {
            f.has_delta = false;
            return;
        };
        f.has_delta = match (method, source_of(&f.decision)) {
            (Method::Copy, Some(src)) if visible => {
                if self.copy.is_none() && self.copy_from_next {
                    self.copy = crate::animate::CopyAppearance::new(self.template, &f.image, src);
                }
                match &mut self.copy {
                    Some(c) => c.appearance(self.template, &f.image, src, &mut f.delta),
                    None => false,
                }
            }
            (Method::Copy, _) => false,
            (Method::Model(_), _) => {
                visible
                    && crate::animate::predict_appearance(
                        predictor,
                        &f.animated,
                        self.template,
                        &mut self.scratch,
                        &mut self.values,
                        &mut f.delta,
                    )
            }
        };
    }
}

/// The progress bar of long runs (frames, fps, ETA), on stderr.
pub fn progress_bar(total: Option<u64>) -> indicatif::ProgressBar {
    let pb = match total {
        Some(n) => indicatif::ProgressBar::new(n),
        None => indicatif::ProgressBar::new_spinner(),
    };
    let style = indicatif::ProgressStyle::with_template(
        "{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} frames, {per_sec}, ETA {eta}",
    )
    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar());
    pb.set_style(style);
    pb.set_draw_target(indicatif::ProgressDrawTarget::stderr());
    pb
}

#[allow(clippy::too_many_arguments)]
fn decode_stage(
    mut decoder: Decoder,
    tx: Sender<Box<Frame>>,
    tx_tail: Sender<Vec<Passthrough>>,
    recycle: Receiver<Box<Frame>>,
    quit: &AtomicBool,
    failed: &AtomicBool,
    max_frames: Option<u64>,
    sbs: &[u64],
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
        let original = sbs.contains(&decoded.index).then(|| decoded.image.clone());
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

/// A span for one frame's time in one stage, for `fat bench --trace` (a Chrome trace written through
/// `tracing`; target `fat::frames`, level TRACE, so it costs nothing when no one listens).
pub(crate) fn stage_span(stage: usize, frame: u64) -> tracing::span::EnteredSpan {
    match stage {
        0 => tracing::trace_span!(target: "fat::frames", "decode", frame).entered(),
        1 => tracing::trace_span!(target: "fat::frames", "landmarks", frame).entered(),
        2 => tracing::trace_span!(target: "fat::frames", "shape", frame).entered(),
        3 => tracing::trace_span!(target: "fat::frames", "appearance", frame).entered(),
        4 => tracing::trace_span!(target: "fat::frames", "composite", frame).entered(),
        _ => tracing::trace_span!(target: "fat::frames", "encode", frame).entered(),
    }
}

/// The first error of joined stages (after `first`, an error already met), a panic counting as one.
pub(crate) fn first_error<const N: usize>(
    first: Option<PipelineError>,
    joined: [(std::thread::Result<Result<(), PipelineError>>, &'static str); N],
) -> Option<PipelineError> {
    let mut first = first;
    for (r, stage) in joined {
        let e = match r {
            Ok(Ok(())) => continue,
            Ok(Err(e)) => e,
            Err(_) => PipelineError::Stage {
                stage,
                message: "the stage panicked".into(),
            },
        };
        first.get_or_insert(e);
    }
    first
}

pub(crate) fn map_stage(
    stage: usize,
    rx: Receiver<Box<Frame>>,
    tx: Sender<Box<Frame>>,
    failed: &AtomicBool,
    mut work: impl FnMut(&mut Frame) -> Result<(), String>,
) -> Result<(), PipelineError> {
    for mut f in rx {
        if failed.load(Ordering::SeqCst) {
            break;
        }
        let span = stage_span(stage, f.index);
        f.timings.start(stage);
        work(&mut f).map_err(stage_err(STAGES[stage]))?;
        f.timings.end(stage);
        drop(span);
        if tx.send(f).is_err() {
            break;
        }
    }
    Ok(())
}

pub(crate) fn composite_frame(compositor: &mut Compositor, f: &mut Frame) {
    let (w, h) = (f.image.width as f64, f.image.height as f64);
    let clip = |b: BBox| BBox {
        x0: b.x0.max(0.0),
        y0: b.y0.max(0.0),
        x1: b.x1.min(w),
        y1: b.y1.min(h),
    };
    if f.status != FaceStatus::Obscured {
        if let Some(src) = source_of(&f.decision) {
            let delta = f.has_delta.then_some(&f.delta);
            let touched = compositor.render(
                &mut f.image,
                Some(src),
                &f.animated.frame_shape,
                delta,
                MouthSource::SameFrame(src),
            );
            if touched.is_some() {
                return;
            }
            // The face could not be drawn: fail closed.
            let region = BBox::of(src).map(|b| clip(b.grown(1.8)));
            f.status = FaceStatus::Obscured;
            crate::composite::obscure(&mut f.image, region);
            return;
        }
    }
    f.status = FaceStatus::Obscured;
    let region = match &f.decision {
        Some(Decision::Obscure(b, _)) => b.map(clip),
        _ => None,
    };
    crate::composite::obscure(&mut f.image, region);
}

struct EncodeOutcome {
    frames: u64,
    counts: [u64; 3],
    rejected: BTreeMap<String, u64>,
    stats: LatencyStats,
    pairs: Vec<(Yuv420, Yuv420)>,
}

fn encode_stage(
    mut encoder: Encoder,
    rx: Receiver<Box<Frame>>,
    rx_tail: Receiver<Vec<Passthrough>>,
    recycle: Sender<Box<Frame>>,
    failed: &AtomicBool,
    progress: Option<indicatif::ProgressBar>,
) -> Result<EncodeOutcome, PipelineError> {
    let mut out = EncodeOutcome {
        frames: 0,
        counts: [0; 3],
        rejected: BTreeMap::new(),
        stats: LatencyStats::default(),
        pairs: Vec::new(),
    };
    for mut f in rx {
        if failed.load(Ordering::SeqCst) {
            encoder.abandon();
            return Err(PipelineError::Stage {
                stage: "encode",
                message: "stopped by an error upstream".into(),
            });
        }
        let span = stage_span(5, f.index);
        f.timings.start(5);
        match f.status {
            FaceStatus::Replaced => out.counts[0] += 1,
            FaceStatus::Held => out.counts[1] += 1,
            FaceStatus::Obscured => out.counts[2] += 1,
        }
        if let Some(Decision::Hold(_, r) | Decision::Obscure(_, r)) = &f.decision {
            *out.rejected
                .entry(format!("{r:?}").to_lowercase())
                .or_default() += 1;
        }
        if let Some(orig) = f.original.take() {
            out.pairs.push((orig, f.image.clone()));
        }
        let image = f.take_image();
        let passthrough = std::mem::take(&mut f.passthrough);
        f.image = match encoder.write(image, f.pts, passthrough) {
            Ok(img) => img,
            Err(e) => {
                encoder.abandon();
                return Err(e.into());
            }
        };
        f.timings.end(5);
        drop(span);
        out.stats.record(&f.timings);
        out.frames += 1;
        if let Some(pb) = &progress {
            pb.inc(1);
        }
        let _ = recycle.try_send(f);
    }
    if failed.load(Ordering::SeqCst) {
        encoder.abandon();
        return Err(PipelineError::Stage {
            stage: "encode",
            message: "stopped by an error upstream".into(),
        });
    }
    if let Ok(tail) = rx_tail.try_recv() {
        encoder.write_passthrough(tail)?;
    }
    encoder.finish()?;
    Ok(out)
}

/// Writes rows of `source | output` images, each scaled to at most 640 px wide.
pub fn write_side_by_side(
    path: &Path,
    pairs: &[(Yuv420, Yuv420)],
    spec: crate::frame::ColorSpec,
) -> Result<(), PipelineError> {
    if pairs.is_empty() {
        return Ok(());
    }
    let (w0, h0) = (pairs[0].0.width as u32, pairs[0].0.height as u32);
    let scale = (640.0 / w0 as f64).min(1.0);
    let (w, h) = (
        ((w0 as f64 * scale) as u32).max(1),
        ((h0 as f64 * scale) as u32).max(1),
    );
    let mut sheet = image::RgbImage::from_pixel(
        2 * w + 8,
        pairs.len() as u32 * (h + 8),
        image::Rgb([255, 255, 255]),
    );
    for (row, (a, b)) in pairs.iter().enumerate() {
        for (col, img) in [a, b].iter().enumerate() {
            let rgb = img.to_rgb(spec);
            let small = image::imageops::resize(&rgb, w, h, image::imageops::FilterType::Triangle);
            image::imageops::replace(
                &mut sheet,
                &small,
                (col as u32 * (w + 8)) as i64,
                (row as u32 * (h + 8)) as i64,
            );
        }
    }
    sheet.save(path).map_err(|e| PipelineError::Output {
        path: path.to_path_buf(),
        source: std::io::Error::other(e.to_string()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn partial_path_keeps_folder_and_extension() {
        let p = partial_path(Path::new("/tmp/x/out.deid.mp4"));
        assert_eq!(p.parent(), Some(Path::new("/tmp/x")));
        let name = p.file_name().unwrap().to_string_lossy().into_owned();
        assert!(
            name.starts_with(".out.deid.partial-") && name.ends_with(".mp4"),
            "{name}"
        );
        assert!(partial_path(Path::new("noext"))
            .to_string_lossy()
            .contains(".noext.partial-"));
    }

    #[test]
    fn side_by_side_frames_spread_over_the_clip() {
        assert_eq!(side_by_side_indices(Some(100)), vec![12, 37, 61, 86]);
        assert_eq!(side_by_side_indices(Some(2)), vec![0, 1]);
    }

    #[test]
    fn the_online_neutral_is_the_median_of_the_frames_seen_and_ignores_a_minority_of_smiles() {
        let neutral = crate::geometry::reference::neutral_66();
        let smile: Vec<Point> = neutral
            .iter()
            .enumerate()
            .map(|(i, p)| {
                if (48..60).contains(&i) {
                    [p[0] * 1.1, p[1] - 3.0]
                } else {
                    *p
                }
            })
            .collect();
        let mut est = NeutralEstimator::default();
        // The first frame is the estimate at once, even a smiling one.
        let first = est.observe(&smile).expect("an estimate after one frame");
        assert!(crate::geometry::mean_displacement(&first, &smile) < 1e-9);
        let mut last = None;
        for i in 1..64u64 {
            // A third of the frames smile, at other head positions (the median aligns them first).
            let s = if i % 3 == 0 { &smile } else { &neutral };
            let moved: Vec<Point> = s.iter().map(|p| [p[0] + i as f64, p[1] * 1.01]).collect();
            if let Some(n) = est.observe(&moved) {
                last = Some((i + 1, n));
            }
        }
        let (seen, n) = last.unwrap();
        assert_eq!(seen, 64, "re-estimated at powers of two");
        // Up to the similarity the median applies, the estimate is the neutral, not the smile.
        let fit = crate::geometry::Similarity::fit(&n, &neutral, None).unwrap();
        let aligned = fit.apply_all(&n);
        let scale = crate::geometry::face_scale(&neutral);
        assert!(crate::geometry::mean_displacement(&aligned, &neutral) < 0.01 * scale);
        let fit_s = crate::geometry::Similarity::fit(&n, &smile, None).unwrap();
        assert!(crate::geometry::mean_displacement(&fit_s.apply_all(&n), &smile) > 0.005 * scale);
    }
}
