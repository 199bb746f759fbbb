//! Built-in landmark tracking: 68-point landmarks for every frame of a video from the video alone
//! (see docs/ARCHITECTURE.md, 'Built-in tracking and detection'), with dlib's HOG face detector and
//! its iBUG 68-point shape predictor.
//!
//! # How a frame is tracked
//! - **Acquisition.** With no face tracked, dlib's HOG frontal face detector searches a copy of the
//!   frame downscaled to [`TrackerConfig::detect_size`] pixels on its longest side. dlib's smallest
//!   face box is about 70 pixels in the image it searches, so the smallest face found is about
//!   `70 · longest side / detect_size` pixels (190 px at 1280x720 with the default 480). A new face
//!   must score at least dlib's own threshold (0); [`TrackerConfig::face`] picks one of several.
//! - **Tracking.** Each next frame's face rectangle comes from the previous frame's landmarks (the
//!   rectangle onto which the predictor's mean shape fits them, see `shape.rs`), and the predictor
//!   runs on the full-resolution frame in that rectangle.
//! - **Checking.** In each tracked frame the detector also runs on a small crop around that
//!   rectangle (1.5 face widths, resampled so that the face is 80 pixels wide): cheap, and it says
//!   whether a face is still there. Its score and how face-like the landmarks are (the residual of a
//!   similarity fit of the mean shape) make the frame's confidence in 0..=1 (0.5 at dlib's own
//!   decision threshold). Below [`TrackerConfig::min_confidence`] the frame has no landmarks (the
//!   privacy gate then holds and obscures) and the next frame searches again.
//! - **Re-anchoring.** Every [`TrackerConfig::redetect_every`] frames the downscaled frame is searched
//!   again and the detection that overlaps the tracked face (not another person) replaces the
//!   rectangle, so errors cannot accumulate. A search after a loss also prefers a face where the
//!   last one was (for a second); a search that misses a tracked face keeps tracking it.
//! - **Smoothing.** The output landmarks go through a One Euro filter per coordinate
//!   ([`OneEuroParams`]), its speed measured in face sizes per second; the tracking itself uses the
//!   unfiltered landmarks, so the filter's lag never feeds back into the tracking.
//!
//! # Costs (720p, one core of the 2-core reference machine)
//! The shape predictor takes 1.8 ms, the crop check 1.9 ms, a search of the frame downscaled to 480
//! pixels 12 ms (at full resolution it would take 77 ms). Searches run in [`Tracker::track`], on the
//! caller's thread: while a face is tracked one every `redetect_every` frames (15: 1 ms a frame
//! amortized, 4.6 ms a frame in all, about 15 ms in a search frame), while none is, in every frame.
//! Measured with `benches/tracker.rs`; the README has the figures.
//!
//! # Example
//! ```no_run
//! use fat::track::{Tracker, TrackerConfig};
//!
//! let mut tracker = Tracker::new(TrackerConfig::default())?;
//! let mut video = fat::video::Decoder::open("interview.mp4", None)?;
//! let time_base = video.info().time_base.as_f64();
//! let mut rows = Vec::new();
//! while let Some(f) = video.next_frame(None)? {
//!     let t = f.pts.unwrap_or(0) as f64 * time_base;
//!     let result = tracker.track(&f.image.y, f.image.width, f.image.height, t);
//!     rows.push(result.to_landmark_row(f.index, Some(t)));
//! }
//! fat::landmarks::write_openface_csv("interview.csv".as_ref(), &rows)?;
//! eprintln!("{} frames without a face", tracker.stats().no_face);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! # Model
//! The predictor file (100 MB) is `/usr/share/dlib/shape_predictor_68_face_landmarks.dat` from
//! Debian's `libdlib-data`, or `$FAT_DLIB_MODEL`, or [`TrackerConfig::model`]. It is loaded once per
//! path and shared ([`ShapeModel::shared`]) by all trackers of the process, with fat's own reader of
//! dlib's format (`shape_read.h`: 0.3 s where dlib's reader takes 1.1 s; tested bit for bit against
//! it). dlib's HOG detector is embedded serialized at build time (`build.rs`), which spares each
//! process the 0.8 s of decompressing dlib's compiled-in copy.

pub(crate) mod background;
pub mod dlib;
mod euro;
mod motion;
pub mod multi;
mod shape;
mod shots;
mod step;
mod still;
#[cfg(test)]
mod tests;
mod tracker;
mod upright;

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

pub use dlib::ShapeModel;
pub use euro::{OneEuro, OneEuroParams, ShapeFilter};
pub use multi::{MultiTracker, MultiTrackerConfig, Sighting};
pub use shape::{implied_rect, shape_residual};
pub use shots::ShotDetector;
pub use still::{fit_detections, landmarks68_of_image, landmarks_of_image};
pub use tracker::{TrackResult, TrackStats, Tracker};

use crate::geometry::BBox;

/// Where Debian's `libdlib-data` puts the 68-point model.
pub const DEFAULT_MODEL: &str = "/usr/share/dlib/shape_predictor_68_face_landmarks.dat";

/// The environment variable that overrides [`DEFAULT_MODEL`].
pub const MODEL_ENV: &str = "FAT_DLIB_MODEL";

/// The model path: `$FAT_DLIB_MODEL` when set and not empty, else [`DEFAULT_MODEL`].
pub fn default_model_path() -> PathBuf {
    match std::env::var_os(MODEL_ENV) {
        Some(p) if !p.is_empty() => PathBuf::from(p),
        _ => PathBuf::from(DEFAULT_MODEL),
    }
}

/// Errors of the tracker. Messages start with "tracker".
#[derive(Debug, thiserror::Error)]
pub enum TrackError {
    #[error(
        "tracker: the dlib landmark model {path} does not exist (on Debian/Ubuntu it comes with \
         the package libdlib-data; or point {MODEL_ENV} at a shape_predictor_68_face_landmarks.dat)"
    )]
    ModelMissing { path: PathBuf },
    #[error("tracker: dlib landmark model {path}: {message}")]
    Model { path: PathBuf, message: String },
    #[error("tracker: dlib: {message}")]
    Dlib { message: String },
    #[error("tracker config: {0}")]
    Config(String),
    #[error("tracker: invalid image: {0}")]
    Image(String),
    #[error("tracker: no face found in the {width}x{height} image")]
    NoFace { width: usize, height: usize },
}

impl From<crate::detect::DlibError> for TrackError {
    fn from(e: crate::detect::DlibError) -> TrackError {
        TrackError::Dlib { message: e.message }
    }
}

/// Which face to follow when several are in view (chosen when a face is acquired; while tracking,
/// the tracker stays on its face).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FaceChoice {
    /// The largest face.
    #[default]
    Largest,
    /// The face nearest the frame's centre.
    Center,
    /// The n-th face from the left (0 is the leftmost). When there are fewer faces, none is taken.
    Index(usize),
}

impl std::str::FromStr for FaceChoice {
    type Err = String;

    /// `largest`, `center` (or `centre`), or a 0-based index from the left.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "largest" => Ok(FaceChoice::Largest),
            "center" | "centre" => Ok(FaceChoice::Center),
            other => other.parse::<usize>().map(FaceChoice::Index).map_err(|_| {
                format!(
                    "invalid face choice '{s}' (expected largest, center, or a 0-based index from the left)"
                )
            }),
        }
    }
}

impl FaceChoice {
    /// The index in `faces` of the chosen face, in an image of `width × height`.
    pub fn pick(&self, faces: &[BBox], width: usize, height: usize) -> Option<usize> {
        let area = |b: &BBox| b.width() * b.height();
        match *self {
            FaceChoice::Largest => {
                (0..faces.len()).max_by(|&a, &b| area(&faces[a]).total_cmp(&area(&faces[b])))
            }
            FaceChoice::Center => {
                let (cx, cy) = (width as f64 / 2.0, height as f64 / 2.0);
                let d = |b: &BBox| {
                    let [x, y] = b.center();
                    (x - cx).hypot(y - cy)
                };
                (0..faces.len()).min_by(|&a, &b| d(&faces[a]).total_cmp(&d(&faces[b])))
            }
            FaceChoice::Index(n) => {
                let mut order: Vec<usize> = (0..faces.len()).collect();
                order.sort_by(|&a, &b| faces[a].center()[0].total_cmp(&faces[b].center()[0]));
                order.get(n).copied()
            }
        }
    }
}

/// The tracker's settings. [`TrackerConfig::default`] is what `fat landmarks` uses.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackerConfig {
    /// The dlib 68-point shape predictor file.
    pub model: PathBuf,
    /// Which face to follow.
    pub face: FaceChoice,
    /// The longest side, in pixels, of the downscaled frame in which faces are searched (frames
    /// already smaller are searched as they are). Faces smaller than about `70 · longest side /
    /// detect_size` pixels are not found; larger values find smaller faces and cost more
    /// (roughly with the square).
    pub detect_size: u32,
    /// Search the downscaled frame again (re-anchoring the tracked face) every this many frames;
    /// 0 = only after the face was lost.
    pub redetect_every: u32,
    /// Frames with a lower confidence have no landmarks.
    pub min_confidence: f64,
    /// Temporal smoothing of the output landmarks (`None`: the predictor's landmarks as they are).
    pub smoothing: Option<OneEuroParams>,
    /// Check every tracked frame with the detector on a crop around the face (recommended: without
    /// it the confidence rests on the shape alone, which cannot tell a face from a wall).
    pub check_each_frame: bool,
}

/// [`TrackerConfig::detect_size`] by default: finds faces of about a sixth of the frame's longest
/// side (a face box of 190 pixels at 1280x720) and up.
pub const DEFAULT_DETECT_SIZE: u32 = 480;
/// [`TrackerConfig::redetect_every`] by default: half a second at 30 fps.
pub const DEFAULT_REDETECT_EVERY: u32 = 15;
/// [`TrackerConfig::min_confidence`] by default: dlib's own decision threshold on the face (tracked
/// frontal faces measure 0.94 and up; a crop without a face 0).
pub const DEFAULT_MIN_CONFIDENCE: f64 = 0.5;

impl Default for TrackerConfig {
    fn default() -> Self {
        TrackerConfig {
            model: default_model_path(),
            face: FaceChoice::Largest,
            detect_size: DEFAULT_DETECT_SIZE,
            redetect_every: DEFAULT_REDETECT_EVERY,
            min_confidence: DEFAULT_MIN_CONFIDENCE,
            smoothing: Some(OneEuroParams::default()),
            check_each_frame: true,
        }
    }
}

impl TrackerConfig {
    /// Checks each value against its allowed range.
    pub fn validate(&self) -> Result<(), TrackError> {
        if !(80..=8192).contains(&self.detect_size) {
            return Err(TrackError::Config(format!(
                "invalid detect_size {} (expected 80 ..= 8192 pixels)",
                self.detect_size
            )));
        }
        if !(0.0..=1.0).contains(&self.min_confidence) {
            return Err(TrackError::Config(format!(
                "invalid min_confidence {} (expected 0 ..= 1)",
                self.min_confidence
            )));
        }
        if let Some(p) = &self.smoothing {
            p.validate().map_err(TrackError::Config)?;
        }
        Ok(())
    }
}

impl ShapeModel {
    /// The model at `path`, loaded once per process and shared by every tracker and check of the
    /// process (a run's landmark-file check, its look-alike check and its trackers each want it;
    /// kept for the process's life, its 100 MB are loaded once).
    pub fn shared(path: &Path) -> Result<Arc<ShapeModel>, TrackError> {
        static LOADED: Mutex<Vec<(PathBuf, Arc<ShapeModel>)>> = Mutex::new(Vec::new());
        // A poisoned lock only means another thread panicked while holding it; the list stays valid.
        let mut loaded = LOADED.lock().unwrap_or_else(|e| e.into_inner());
        if let Some((_, model)) = loaded.iter().find(|(p, _)| p == path) {
            return Ok(model.clone());
        }
        let model = Arc::new(ShapeModel::load(path)?);
        loaded.push((path.to_path_buf(), model.clone()));
        Ok(model)
    }
}
