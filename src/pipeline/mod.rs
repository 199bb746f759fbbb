//! The staged thread pipeline (see docs/ARCHITECTURE.md, 'Stages'): decode → landmarks → shape →
//! appearance → composite → verify → encode, one thread per stage (one file per stage below),
//! joined by bounded crossbeam channels so that a slow stage holds the others back instead of
//! filling memory.
//!
//! A frame carries every face the landmark stage knows in it ([`FaceSlot`]), each with a stable id,
//! its target (faces take the targets in order of first appearance; the others are obscured) and
//! its privacy decision. The verify stage looks at the composited frame with face detectors and
//! obscures any face that fat did not draw; offline, frames wait there for its small-face check, a
//! window of a few frames (see docs/ARCHITECTURE.md, 'Privacy fails closed').
//!
//! End of stream is the sender being dropped. Every stage returns `Result` and is joined; the first
//! error stops the others (through the shared `quit` flag and the closing channels) and is returned
//! with its cause. Ctrl-C (the caller sets `quit`) stops the decoder; the frames in flight drain and
//! the encoder finalizes a playable file. During the tracker's first pass it stops the tracking, and
//! the second pass writes only the first [`run::FRAMES_AFTER_INTERRUPT`] frames. Frames'
//! buffers go back from the encoder to the decoder on a recycle channel, so the steady state
//! allocates no frame.

mod appearance;
pub mod choose;
mod composite;
mod decode;
mod encode;
mod error;
mod first_pass;
mod frame;
mod graph;
pub(crate) mod landmarks;
mod paths;
mod report;
mod run;
pub(crate) mod setup;
mod shape;
pub mod stats;
mod undescribed;
mod verify;

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use crate::composite::{CompositeOptions, ObscureStyle};
use crate::landmarks::LandmarkTrack;
use crate::privacy::GateConfig;
use crate::target::{ModelKind, Target};
use crate::video::{EncoderSettings, VideoError};

pub(crate) use appearance::AppearanceStage;
pub(crate) use composite::CompositeStage;
pub use error::{PipelineError, StageError, TargetProblem};
pub use frame::{FaceSlot, FaceStatus, Frame};
pub(crate) use graph::{first_error, stage_span, StageSetup, Stages};
pub(crate) use landmarks::{LandmarkWork, LookBehind, Observed, Source};
pub use report::{
    write_side_by_side, FaceCounts, FirstPassReport, FramesLog, RunReport, Setting, Tally,
};
pub use run::run;
pub(crate) use setup::TargetKit;
pub(crate) use shape::ShapeStage;
pub use stats::{LatencyStats, Summary, Timings, ENCODE, STAGES};
pub use verify::VerifyConfig;
pub(crate) use verify::VerifyStage;

/// Where the landmarks of each frame come from.
pub enum LandmarkSource {
    /// A per-frame file (one or several faces, by `face_id`), matched to decoded frames by frame
    /// number.
    Track(LandmarkTrack),
    /// A per-frame file, and beside it the tracker's whole-frame search (every `detect_every`
    /// frames, in the background) for the faces that the file does not describe: each is followed
    /// by its box and obscured (see `undescribed::Undescribed`).
    TrackAndSearch(
        LandmarkTrack,
        crate::track::MultiTrackerConfig,
        crate::detect::DetectorConfig,
    ),
    /// Every face found and followed by the built-in tracker (whole-frame detection every few
    /// frames, dlib's landmarks for the faces with a target), on the landmark stage's thread. The
    /// sources' neutrals are then estimated from the frames as they come.
    Tracker(
        crate::track::MultiTrackerConfig,
        crate::detect::DetectorConfig,
    ),
}

/// The appearance model of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// A predictor of the target file (personal, generic, or direct warp).
    Model(ModelKind),
    /// The source's own appearance change (needs a seekable input to read the neutral frame first).
    Copy,
}

impl Method {
    pub fn name(self) -> String {
        match self {
            Method::Model(kind) => format!("{kind:?}").to_lowercase(),
            Method::Copy => "copy".into(),
        }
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
    /// The targets, handed to the faces in order of first appearance; faces beyond them (all faces,
    /// when there is none) are obscured in the `others` style.
    pub targets: Vec<Target>,
    /// With the built-in targets: how a new face's target is chosen among them (by the face
    /// recognizer, `choose`); `None`: faces take the targets in order.
    pub chooser: Option<choose::ChooserSpec>,
    pub others: ObscureStyle,
    /// The appearance model (the first target's default when `None`).
    pub method: Option<Method>,
    pub composite: CompositeOptions,
    pub gate: GateConfig,
    /// The independent check of each composited frame.
    pub verify: VerifyConfig,
    /// Frames a face first seen is also covered in, before it (offline look-behind).
    pub look_behind: usize,
    /// The frame (0-based) whose landmarks are the source's neutral; when `None`, each face's
    /// talking neutral (each region at rest) over the whole clip, or estimated online.
    pub neutral_frame: Option<u64>,
    /// With the built-in tracker and an input file, track the whole clip first so that each face's
    /// neutral is estimated from all of its frames (`first_pass`); without, it is estimated online.
    pub first_pass: bool,
    /// Capacity of each channel between stages.
    pub channel_capacity: usize,
    /// Stop after this many frames.
    pub max_frames: Option<u64>,
    /// Write a PNG with source | output for a few frames.
    pub side_by_side: Option<PathBuf>,
    /// Write one CSV row per frame and face (`--frames-log`).
    pub frames_log: Option<PathBuf>,
    /// Show a progress bar (on stderr).
    pub progress: bool,
    /// Set to stop the run early (Ctrl-C): the output is still finalized.
    pub quit: Arc<AtomicBool>,
}

impl DeidentifyConfig {
    /// A run of `input` to `output`, the faces taking `targets` in order, with the library's
    /// defaults for the rest: each field's `Default`, rows of confidence 0.5 and up, a look-behind
    /// of 5 frames, channels of 4 frames, one pass, no progress bar.
    pub fn new(
        input: impl Into<String>,
        output: impl Into<String>,
        landmarks: LandmarkSource,
        targets: Vec<Target>,
    ) -> DeidentifyConfig {
        DeidentifyConfig {
            input: input.into(),
            input_format: None,
            output: output.into(),
            encoder: EncoderSettings::default(),
            landmarks,
            min_confidence: 0.5,
            targets,
            chooser: None,
            others: ObscureStyle::default(),
            method: None,
            composite: CompositeOptions::default(),
            gate: GateConfig::default(),
            verify: VerifyConfig::default(),
            look_behind: 5,
            neutral_frame: None,
            first_pass: false,
            channel_capacity: 4,
            max_frames: None,
            side_by_side: None,
            frames_log: None,
            progress: false,
            quit: Arc::new(AtomicBool::new(false)),
        }
    }
}

/// A video error on stdin, with what usually causes it.
pub(crate) fn stdin_hint(e: VideoError) -> PipelineError {
    PipelineError::Stdin { source: e }
}

pub use crate::outfile::partial_path;

/// The progress bar of long runs (frames, fps, ETA), on stderr.
pub fn progress_bar(total: Option<u64>) -> indicatif::ProgressBar {
    let pb = match total {
        Some(n) => indicatif::ProgressBar::new(n),
        None => indicatif::ProgressBar::new_spinner(),
    };
    let style = indicatif::ProgressStyle::with_template(
        "{prefix}{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} frames, {per_sec}, ETA {eta}",
    )
    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar());
    pb.set_style(style);
    pb.set_draw_target(indicatif::ProgressDrawTarget::stderr());
    pb
}
