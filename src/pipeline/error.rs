//! The errors of a run, typed so that a caller (the CLI, a batch, a test) can tell them apart
//! without reading the message, and so that each keeps the error it came from (`source()`).
//!
//! [`PipelineError`] is what [`run`](super::run) and `live::run` return: a configuration that
//! cannot work is refused before any frame is read (the `Setup` kinds), a failure during the run
//! names its stage ([`PipelineError::Stage`] with a [`StageError`]). The messages say what to do.

use std::path::PathBuf;

use super::Method;
use crate::appearance::AppearanceError;
use crate::composite::CompositeError;
use crate::detect::DetectError;
use crate::geometry::GeometryError;
use crate::landmarks::LandmarkError;
use crate::target::ModelKind;
use crate::track::TrackError;
use crate::video::VideoError;

#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error(transparent)]
    Video(#[from] VideoError),
    /// Reading stdin failed as a container that cannot stream does (an mp4 with its index last).
    #[error(
        "{source} (reading from stdin: an mp4 must have its index first, e.g. `ffmpeg … -movflags \
         +faststart`, or send matroska: `ffmpeg -i in.mp4 -c copy -f matroska -`)"
    )]
    Stdin { source: VideoError },
    #[error(transparent)]
    OutFile(#[from] crate::outfile::OutError),
    #[error("output {path}: {source}")]
    Output {
        path: PathBuf,
        source: std::io::Error,
    },
    /// A video whose width or height is odd: 4:2:0 cannot hold it at the same size.
    #[error(
        "{input}: the video is {width}x{height}; 4:2:0 encoders need even sizes, and fat keeps the \
         input's size: crop or pad it first (e.g. ffmpeg -vf \"crop=trunc(iw/2)*2:trunc(ih/2)*2\")"
    )]
    OddSize {
        input: String,
        width: usize,
        height: usize,
    },
    /// Settings of the privacy gate that cannot work together.
    #[error("privacy: {0}")]
    Privacy(String),
    /// Options that cannot work together or with this input.
    #[error("{0}")]
    Usage(&'static str),
    /// A target whose template, predictor or texture cannot be drawn with.
    #[error("target {target}{}: {source}", method.map(|m| format!(" ({})", m.name())).unwrap_or_default())]
    Target {
        target: String,
        method: Option<Method>,
        source: TargetProblem,
    },
    /// A method asked for that the target file has no model of.
    #[error(
        "the target file of {target} has no {} model (build it with `fat target --model`)",
        format!("{kind:?}").to_lowercase()
    )]
    NoModel { target: String, kind: ModelKind },
    /// A face finder that cannot be opened or fails: `role` says whose (the landmark tracker, the
    /// verifier, the landmark file's check).
    #[error("{role}: {source}")]
    Detector {
        role: &'static str,
        source: DetectError,
    },
    /// The tracker or the shape predictor cannot be made.
    #[error("{role}: {source}")]
    Tracker {
        role: &'static str,
        source: TrackError,
    },
    /// A landmark file that does not fit the video.
    #[error(transparent)]
    Landmarks(#[from] LandmarkError),
    /// The neutral frame asked for (1-based) cannot be used.
    #[error("--neutral-frame {frame}: {problem}")]
    NeutralFrame { frame: u64, problem: String },
    /// A landmark file with no row that the gate accepts.
    #[error(
        "{}: no frame has usable landmarks (success = 1, confidence >= {min_confidence}, finite)",
        path.display()
    )]
    NoUsableLandmarks { path: PathBuf, min_confidence: f64 },
    /// The Copy baseline's neutral frame cannot be read.
    #[error("--method copy: {0}")]
    CopyNeutral(String),
    /// Geometry that cannot be prepared: `what` names it.
    #[error("{what}: {source}")]
    Geometry {
        what: &'static str,
        source: GeometryError,
    },
    /// A live output device that does not exist or cannot be opened.
    #[error("--output-device {device}: {}", match source {
        Some(e) => e.to_string(),
        None => "no such device (load v4l2loopback: `sudo modprobe v4l2loopback video_nr=10 \
                 exclusive_caps=1`, then use /dev/video10)".into(),
    })]
    OutputDevice {
        device: String,
        source: Option<VideoError>,
    },
    /// A failure during the run, in the stage named.
    #[error("stage {stage}: {source}")]
    Stage {
        stage: &'static str,
        source: StageError,
    },
}

/// What is wrong with a target's kit.
#[derive(Debug, thiserror::Error)]
pub enum TargetProblem {
    #[error(transparent)]
    Appearance(#[from] AppearanceError),
    #[error(transparent)]
    Composite(#[from] CompositeError),
}

/// A stage's failure during a run.
#[derive(Debug, thiserror::Error)]
pub enum StageError {
    #[error("source/target geometry: {0}")]
    Geometry(#[from] GeometryError),
    #[error("target {target}: {source}")]
    Target {
        target: String,
        source: TargetProblem,
    },
    /// The preview window failed.
    #[error("{0}")]
    Window(String),
    #[error("the stage panicked")]
    Panicked,
    #[error("stopped by an error upstream")]
    Upstream,
    #[error("no result")]
    NoResult,
}

impl PipelineError {
    /// A stage's error.
    pub(crate) fn stage(stage: &'static str, source: impl Into<StageError>) -> PipelineError {
        PipelineError::Stage {
            stage,
            source: source.into(),
        }
    }

    /// An error of a target's kit (`method`: the one being set up, if the problem is its own).
    pub(crate) fn target(
        target: &str,
        method: Option<Method>,
        source: impl Into<TargetProblem>,
    ) -> PipelineError {
        PipelineError::Target {
            target: target.to_string(),
            method,
            source: source.into(),
        }
    }
}
