//! `fat audit`: evidence that a video is de-identified and still expressive, measured by models
//! independent of the ones that made it.
//!
//! The original and the de-identified video are decoded in lockstep, each on its own thread, and
//! every [`AuditConfig::every`]-th frame of each is looked at:
//!
//! - **Faces.** The built-in multi-face tracker ([`crate::track::MultiTracker`], CenterFace and dlib's
//!   68 points) runs on both videos' sampled frames. An output face belongs to the original face
//!   whose landmark box it overlaps most (IoU ≥ [`MATCH_IOU`]).
//! - **Re-identification** ([`crate::recognize`]). dlib's ResNet face recognizer embeds each original face (in
//!   every sampled frame while the face has fewer than [`IDENTITY_MIN`] embeddings, then in every
//!   [`IDENTITY_EVERY`]-th), and each source face's identity is the mean of its embeddings. Each
//!   output face is embedded where the output's tracker found it or, when it found none there, at
//!   the original's landmarks (a face the tracker misses is still judged); an obscured region is not
//!   embedded. An output face within
//!   [`SAME_PERSON`] (0.6, dlib's same-person threshold) of its source identity is
//!   re-identified.
//! - **Raw-face leaks** (`region.rs`, `judge.rs`). A face leaks in a frame when 60% or more of the
//!   original's detailed pixels in its region (the landmark hull and the forehead, without the inner
//!   mouth that `fat` copies on purpose), or in a quarter of it, are within 4 grey levels of the
//!   original.
//! - **What the output shows** where each original face is: a face (the output's tracker's, or one
//!   the shape predictor finds there), an obscuring (a flat or blocky region: a fill, a mosaic), a
//!   blurred copy of the original (its shading without its detail), or nothing (lost). An obscuring
//!   is judged by what can still be read in it: when dlib's detector and shape predictor find a face
//!   there whose features (brows, eyes, nose, mouth) lie within [`judge::READABLE_NME`] of the
//!   original's, it is *readable* (a mosaic too fine to hide the face) and it is embedded and
//!   judged by the recognizer like any face.
//! - **Expression** (`motion.rs`). Four actions per face and frame, in inter-ocular units (mouth
//!   opening, mouth width, brow raise, eye opening), from both videos' landmarks: their correlation
//!   over time, their gain (the output's spread over the original's), the expression error after a
//!   similarity alignment, and the landmarks' jitter.
//!
//! The verdict (`report.rs`): pass when the re-identified rate is at most
//! [`AuditConfig::max_reid`] (0 by default: no frame), no face leaks, and every sampled frame that
//! had a face still has one or has it obscured (a blurred copy or a readable obscuring is neither).
//! An audit that found no face in the original in any sampled frame judged nothing: it fails as
//! *inconclusive* (an untouched face that its detector does not see would otherwise pass). `plot.rs` draws the action curves, `sheet.rs` a
//! contact sheet of the worst frames; `draw.rs` holds their raster helpers.

pub(crate) mod draw;
pub mod judge;
pub mod lookalike;
pub mod motion;
pub mod plot;
pub mod region;
pub mod report;
mod scan;
pub mod sheet;
mod target;
pub mod worst;

use std::path::PathBuf;

pub use crate::recognize::{distance, Embedding, FaceRecognizer, RecognizeError, SAME_PERSON};
pub use report::{AuditReport, Verdict};
pub use scan::Audit;

use crate::detect::{DetectError, DetectorConfig};
use crate::track::{MultiTrackerConfig, TrackError};

/// An output face belongs to an original face when their landmark boxes overlap this much.
pub const MATCH_IOU: f64 = 0.3;
/// Each original face is embedded in every sampled frame until it has this many embeddings…
pub const IDENTITY_MIN: usize = 8;
/// …and then in every this many sampled frames (its identity is their mean).
pub const IDENTITY_EVERY: u64 = 4;

/// Errors of the audit. Messages start with "audit".
#[derive(Debug, thiserror::Error)]
pub enum AuditError {
    #[error("audit config: invalid {field} {value} (expected {expected})")]
    Config {
        field: &'static str,
        value: String,
        expected: String,
    },
    /// The face recognizer's (`crate::recognize`), its message unchanged.
    #[error(transparent)]
    Recognize(#[from] RecognizeError),
    #[error("audit: {path}: {message}")]
    Video { path: String, message: String },
    #[error("audit: the videos differ in size: {original} is {ow}x{oh}, {output} is {uw}x{uh}")]
    SizeMismatch {
        original: String,
        output: String,
        ow: usize,
        oh: usize,
        uw: usize,
        uh: usize,
    },
    #[error("audit: target {path}: {message}")]
    Target { path: PathBuf, message: String },
    #[error("audit: {0}")]
    Track(#[from] TrackError),
    #[error("audit: {0}")]
    Detect(#[from] DetectError),
    #[error("audit: writing {path}: {message}")]
    Write { path: PathBuf, message: String },
    #[error("audit: a worker thread panicked")]
    Panicked,
}

/// What to audit and how.
#[derive(Debug, Clone)]
pub struct AuditConfig {
    /// The original video (a file or URL FFmpeg opens).
    pub original: String,
    /// The de-identified video, frame for frame the original's.
    pub output: String,
    /// Look at every this many frames (1 = every frame).
    pub every: u32,
    /// The highest re-identified rate (of the sampled frames with a face) that still passes.
    pub max_reid: f64,
    /// The face recognition model; `None`: the first of [`crate::recognize::model_candidates`] that exists.
    pub face_model: Option<PathBuf>,
    /// A target (a photo or a `.fatt`): the report says how often the output looks like it.
    pub target: Option<PathBuf>,
    /// The multi-face tracker run on both videos (its `detect_every` counts sampled frames).
    pub tracker: MultiTrackerConfig,
    /// Its whole-frame face finder.
    pub detector: DetectorConfig,
    /// How many of the worst frames to keep pictures of (for the contact sheet); 0: none.
    pub keep_worst: usize,
    /// Stop after this many frames of the original.
    pub max_frames: Option<u64>,
}

impl AuditConfig {
    /// An audit of `output` against `original` with the defaults: every 3rd frame, no frame may be
    /// re-identified, the tracker as `fat deidentify` runs it but without smoothing (the audit
    /// measures what each frame shows).
    pub fn new(original: impl Into<String>, output: impl Into<String>) -> AuditConfig {
        let mut tracker = MultiTrackerConfig::default();
        tracker.tracker.smoothing = None;
        AuditConfig {
            original: original.into(),
            output: output.into(),
            every: 3,
            max_reid: 0.0,
            face_model: None,
            target: None,
            tracker,
            detector: DetectorConfig::default(),
            keep_worst: 0,
            max_frames: None,
        }
    }

    pub fn with_every(mut self, every: u32) -> Self {
        self.every = every;
        self
    }

    pub fn with_max_reid(mut self, rate: f64) -> Self {
        self.max_reid = rate;
        self
    }

    pub fn with_face_model(mut self, path: Option<PathBuf>) -> Self {
        self.face_model = path;
        self
    }

    pub fn with_target(mut self, path: Option<PathBuf>) -> Self {
        self.target = path;
        self
    }

    pub fn with_keep_worst(mut self, n: usize) -> Self {
        self.keep_worst = n;
        self
    }

    /// Checks each value against its allowed range.
    pub fn validate(&self) -> Result<(), AuditError> {
        let bad = |field, value: String, expected: &str| {
            Err(AuditError::Config {
                field,
                value,
                expected: expected.into(),
            })
        };
        if !(1..=1000).contains(&self.every) {
            return bad("every", self.every.to_string(), "1 ..= 1000 frames");
        }
        if !(0.0..=1.0).contains(&self.max_reid) {
            return bad("max_reid", self.max_reid.to_string(), "a rate in 0 ..= 1");
        }
        if self.keep_worst > 64 {
            return bad("keep_worst", self.keep_worst.to_string(), "0 ..= 64 frames");
        }
        if self.max_frames == Some(0) {
            return bad("max_frames", "0".into(), "at least 1");
        }
        self.tracker.tracker.validate()?;
        self.detector.validate()?;
        if self.tracker.detect_every == 0 {
            return bad("detect_every", "0".into(), ">= 1 sampled frames");
        }
        Ok(())
    }
}

/// Audits `config.output` against `config.original` (see the module docs).
pub fn run(config: &AuditConfig) -> Result<Audit, AuditError> {
    config.validate()?;
    scan::run(config)
}
