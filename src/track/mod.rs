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
pub mod multi;
pub(crate) mod resample;
mod shape;
mod shots;
mod upright;

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

pub use dlib::{Detection, FaceDetector, Gray, ShapeModel};
pub use euro::{OneEuro, OneEuroParams, ShapeFilter};
pub use multi::{MultiTracker, MultiTrackerConfig, Sighting};
pub use shape::{implied_rect, iou, shape_residual};
pub use shots::ShotDetector;

use crate::geometry::BBox;
use crate::landmarks::{to_paper66, LandmarkRow};
use crate::Point;
use resample::Resampler;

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

/// What the tracker found in one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackResult {
    /// The 68 landmarks (iBUG order, pixels of the frame, smoothed when configured); `None` when no
    /// face was found or the confidence is below the threshold.
    pub points68: Option<Vec<Point>>,
    /// The confidence in 0..=1 (0 when no face was found).
    pub confidence: f64,
    /// Whether this frame's face rectangle came from a search of the whole (downscaled) frame rather
    /// than from the previous frame's landmarks.
    pub detected: bool,
    /// The face rectangle the predictor ran on (also for a face below the confidence threshold: where
    /// a face may be), `None` when there was no candidate at all.
    pub face_box: Option<BBox>,
}

impl TrackResult {
    fn none() -> TrackResult {
        TrackResult {
            points68: None,
            confidence: 0.0,
            detected: false,
            face_box: None,
        }
    }

    /// The row of a per-frame landmark file for 0-based frame `frame` at `timestamp` seconds: the 66
    /// points of [`to_paper66`] and `success`, or NaN points and `success = false` when there are no
    /// landmarks.
    pub fn to_landmark_row(&self, frame: u64, timestamp: Option<f64>) -> LandmarkRow {
        let points = self.points68.as_deref().and_then(to_paper66);
        LandmarkRow {
            frame,
            timestamp,
            confidence: Some(self.confidence),
            success: points.is_some(),
            points: points.unwrap_or_else(|| vec![[f64::NAN; 2]; crate::N_POINTS]),
        }
    }
}

/// Counters of a tracker's work.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct TrackStats {
    /// Frames passed to [`Tracker::track`].
    pub frames: u64,
    /// Frames without landmarks (no face, or a confidence below the threshold).
    pub no_face: u64,
    /// Searches of the whole (downscaled) frame.
    pub detections: u64,
    /// Detector checks on a crop around the tracked face.
    pub checks: u64,
    /// Times a face was acquired (the first time and after each loss).
    pub acquisitions: u64,
    /// Times the tracked face was lost (its confidence fell below the threshold).
    pub losses: u64,
    /// Frames that could not be processed (a bad buffer, a dlib failure): counted as no face.
    pub errors: u64,
}

/// How long (in frames) a search after a loss prefers a face where the last one was.
const HINT_FRAMES: u64 = 30;
/// The crop checked around a tracked face: its side in face-rectangle sides, and the face's size in
/// the crop in pixels (just above dlib's smallest face box, about 70 pixels, so that the detector
/// searches few pyramid levels). Measured on the real clips: the same scores as a larger crop, at
/// 60% of the cost.
const CHECK_GROW: f64 = 1.5;
const CHECK_FACE_PX: f64 = 80.0;
/// The detector's threshold for the search and the check: below dlib's default (0) so that weak
/// faces still give a graded score rather than nothing.
const SEARCH_THRESHOLD: f64 = -0.5;
const CHECK_THRESHOLD: f64 = -1.0;
/// A detection belongs to the tracked face when it overlaps its rectangle this much.
const SAME_FACE_IOU: f64 = 0.3;

/// The face being tracked.
#[derive(Debug, Clone)]
struct Face {
    /// The predictor's landmarks (unsmoothed) of the last frame.
    points: Vec<Point>,
    /// Frames since the rectangle last came from a search.
    since_search: u32,
}

/// A 68-point landmark tracker for one video (one face). `Send`: it may run on any thread; several
/// trackers share one [`ShapeModel`].
pub struct Tracker {
    config: TrackerConfig,
    model: Arc<ShapeModel>,
    detector: FaceDetector,
    resampler: Resampler,
    scratch: Vec<u8>,
    face: Option<Face>,
    /// The last face rectangle and the frame it was seen in, for the search after a loss.
    hint: Option<(BBox, u64)>,
    /// The roll (radians) of the last face landmarked: the first tried when the face is found
    /// again (`upright`).
    roll_hint: f64,
    /// The pixels of the last upright view (`upright`), reused.
    view_buffer: Vec<u8>,
    smoother: Option<ShapeFilter>,
    stats: TrackStats,
}

impl std::fmt::Debug for Tracker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Tracker")
            .field("config", &self.config)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

impl Tracker {
    /// A tracker with the model of `config.model` (loaded, or shared if already loaded).
    pub fn new(config: TrackerConfig) -> Result<Tracker, TrackError> {
        config.validate()?;
        let model = ShapeModel::shared(&config.model)?;
        Tracker::with_model(config, model)
    }

    /// A tracker using an already loaded model (`config.model` is then ignored).
    pub fn with_model(
        config: TrackerConfig,
        model: Arc<ShapeModel>,
    ) -> Result<Tracker, TrackError> {
        config.validate()?;
        let smoother = config.smoothing.map(ShapeFilter::new);
        Ok(Tracker {
            detector: FaceDetector::new()?,
            config,
            model,
            resampler: Resampler::default(),
            scratch: Vec::new(),
            face: None,
            hint: None,
            roll_hint: 0.0,
            view_buffer: Vec::new(),
            smoother,
            stats: TrackStats::default(),
        })
    }

    pub fn config(&self) -> &TrackerConfig {
        &self.config
    }

    pub fn stats(&self) -> TrackStats {
        self.stats
    }

    /// Forgets the tracked face (e.g. after a seek): the next frame searches afresh.
    pub fn reset(&mut self) {
        self.face = None;
        self.hint = None;
        if let Some(s) = &mut self.smoother {
            s.reset();
        }
    }

    /// One frame: `luma` is the Y plane (`width * height` bytes, tight: row stride = `width`), `t` its
    /// time in seconds (for the smoothing; frames must come in display order).
    ///
    /// Never fails: a buffer of the wrong size or a dlib failure gives a frame without landmarks,
    /// counted in [`TrackStats::errors`] and logged.
    pub fn track(&mut self, luma: &[u8], width: usize, height: usize, t: f64) -> TrackResult {
        self.track_with(luma, width, height, t, None)
    }

    /// One frame, following a face that someone else finds: the tracker never searches the frame
    /// itself. It follows its face from frame to frame; with no face followed it starts from `seed`
    /// (a face box in frame pixels, from any detector: the crop check re-finds dlib's own rectangle
    /// in it), and with no seed either the frame has no landmarks. Used by [`MultiTracker`].
    pub fn follow(
        &mut self,
        luma: &[u8],
        width: usize,
        height: usize,
        t: f64,
        seed: Option<BBox>,
    ) -> TrackResult {
        self.track_with(luma, width, height, t, Some(seed))
    }

    /// The face box of the face followed, if any (the rectangle implied by its last landmarks).
    pub fn face_box(&self) -> Option<BBox> {
        let mean = self.model.mean_shape();
        self.face
            .as_ref()
            .and_then(|f| implied_rect(mean, &f.points))
            .map(|(r, _)| r)
    }

    fn track_with(
        &mut self,
        luma: &[u8],
        width: usize,
        height: usize,
        t: f64,
        external: Option<Option<BBox>>,
    ) -> TrackResult {
        self.stats.frames += 1;
        let frame = self.stats.frames;
        let img = match width.checked_mul(height) {
            Some(n) if luma.len() == n => Gray::new(luma, width, height, width),
            _ => None,
        };
        let result = match img.map(|img| self.step(img, t, external)) {
            Some(Ok(r)) => r,
            Some(Err(e)) => self.fail(format_args!("frame {frame} (1-based): {e}")),
            None => self.fail(format_args!(
                "frame {frame} (1-based): {} bytes of luma for {width}x{height}",
                luma.len()
            )),
        };
        if result.points68.is_none() {
            self.stats.no_face += 1;
        }
        result
    }

    fn fail(&mut self, what: std::fmt::Arguments<'_>) -> TrackResult {
        self.stats.errors += 1;
        // A caller passing bad buffers does so for every frame: say it a few times, not forever.
        if self.stats.errors <= 3 {
            tracing::warn!("tracker: {what}; the frame has no landmarks");
        } else {
            tracing::debug!("tracker: {what}; the frame has no landmarks");
        }
        self.lose(None);
        TrackResult::none()
    }

    /// Drops the tracked face; `last` is where it was.
    fn lose(&mut self, last: Option<BBox>) {
        if self.face.take().is_some() {
            self.stats.losses += 1;
        }
        if let Some(b) = last {
            self.hint = Some((b, self.stats.frames));
        }
        if let Some(s) = &mut self.smoother {
            s.reset();
        }
    }

    /// `external`: `None` to search the frame as configured, `Some(seed)` to never search (see
    /// [`Tracker::follow`]).
    fn step(
        &mut self,
        img: Gray<'_>,
        t: f64,
        external: Option<Option<BBox>>,
    ) -> Result<TrackResult, TrackError> {
        let model = self.model.clone();
        let mean = model.mean_shape();
        let predicted = self
            .face
            .as_ref()
            .and_then(|f| implied_rect(mean, &f.points))
            .map(|(r, _)| r);
        let since = self.face.as_ref().map_or(0, |f| f.since_search);
        // A face rolled past what dlib follows is landmarked in an upright view (`upright`).
        let mut roll = self
            .face
            .as_ref()
            .and_then(|f| upright::roll_of(&f.points))
            .unwrap_or(0.0);
        let due = self.config.redetect_every > 0 && since + 1 >= self.config.redetect_every;
        let searched = external.is_none() && (predicted.is_none() || due);
        let mut rect = predicted;
        let mut score = None;
        let mut detected = false;
        if let (None, Some(Some(seed))) = (predicted, external) {
            // A face found by another detector: dlib's own rectangle for it, from the crop check.
            if !plausible_rect(&seed, img.width(), img.height()) {
                return Ok(TrackResult::none());
            }
            let side = seed.width().max(seed.height()) * 0.8;
            let [cx, cy] = seed.center();
            let square = BBox {
                x0: cx - side / 2.0,
                y0: cy - side / 2.0 + 0.05 * side,
                x1: cx + side / 2.0,
                y1: cy + side / 2.0 + 0.05 * side,
            };
            match self.acquire(img, &square)? {
                Some((d, r)) => {
                    rect = Some(d.rect);
                    score = Some(d.score);
                    detected = true;
                    roll = r;
                }
                None => {
                    return Ok(TrackResult {
                        face_box: Some(seed),
                        ..TrackResult::none()
                    })
                }
            }
        }
        if searched {
            let found = self.search(img)?;
            let frame = self.stats.frames;
            let near = predicted.or_else(|| {
                self.hint
                    .filter(|&(_, f)| frame - f <= HINT_FRAMES)
                    .map(|(b, _)| b)
            });
            let chosen = match near.and_then(|b| best_overlap(&found, &b)) {
                Some(i) => Some(i),
                // While tracking, a search that misses the face keeps the face (the downscaled frame
                // may be too small for it); only a search for a new face uses the choice rule.
                None if predicted.is_some() => None,
                None => {
                    // A new face must be one that dlib itself calls a face (score >= 0): weaker
                    // candidates serve only to re-find a face already known.
                    let strong: Vec<usize> = (0..found.len())
                        .filter(|&i| found[i].score >= 0.0)
                        .collect();
                    let boxes: Vec<BBox> = strong.iter().map(|&i| found[i].rect).collect();
                    self.config
                        .face
                        .pick(&boxes, img.width(), img.height())
                        .map(|k| strong[k])
                }
            };
            if let Some(i) = chosen {
                rect = Some(found[i].rect);
                score = Some(found[i].score);
                detected = true;
            }
        }
        let Some(rect) = rect else {
            return Ok(TrackResult::none());
        };
        if !plausible_rect(&rect, img.width(), img.height()) {
            // Landmarks that ran off the frame or blew up: start again.
            self.lose(None);
            return Ok(TrackResult::none());
        }
        let checked = detected || self.config.check_each_frame;
        if !detected && self.config.check_each_frame {
            score = self.check_rolled(img, &rect, roll)?.map(|d| d.score);
        }
        let points = self.fit_rolled(img, &rect, roll)?;
        let residual = shape_residual(mean, &points);
        let confidence = confidence(score, residual, checked);
        tracing::trace!(
            frame = self.stats.frames,
            detected,
            ?score,
            residual,
            confidence,
            "tracker"
        );
        if confidence < self.config.min_confidence {
            self.lose(Some(rect));
            return Ok(TrackResult {
                points68: None,
                confidence,
                detected,
                face_box: Some(rect),
            });
        }
        if self.face.is_none() {
            self.stats.acquisitions += 1;
            if let Some(s) = &mut self.smoother {
                s.reset();
            }
        }
        let out = match &mut self.smoother {
            None => points.clone(),
            Some(s) => s.filter(&points, t, rect.width()),
        };
        self.roll_hint = upright::roll_of(&points).unwrap_or(roll);
        self.face = Some(Face {
            points,
            since_search: if searched { 0 } else { since + 1 },
        });
        self.hint = Some((rect, self.stats.frames));
        Ok(TrackResult {
            points68: Some(out),
            confidence,
            detected,
            face_box: Some(rect),
        })
    }

    /// Searches the frame, downscaled to `detect_size`; detections in frame pixels.
    fn search(&mut self, img: Gray<'_>) -> Result<Vec<Detection>, TrackError> {
        self.stats.detections += 1;
        let (w, h) = (img.width(), img.height());
        let longest = w.max(h) as f64;
        let target = self.config.detect_size as f64;
        if longest <= target {
            return self.detector.detect(img, SEARCH_THRESHOLD);
        }
        let s = longest / target;
        let (dw, dh) = (
            ((w as f64 / s).round() as usize).max(1),
            ((h as f64 / s).round() as usize).max(1),
        );
        let region = [0.0, 0.0, w as f64, h as f64];
        self.detect_region(img, region, dw, dh, SEARCH_THRESHOLD)
    }

    /// The detection that confirms the face in `rect`: the best detection overlapping it in a crop
    /// around it, `None` when there is none.
    fn check_detection(
        &mut self,
        img: Gray<'_>,
        rect: &BBox,
    ) -> Result<Option<Detection>, TrackError> {
        self.stats.checks += 1;
        let side = rect.width();
        if !(side.is_finite() && side >= 1.0) {
            return Ok(None);
        }
        let [cx, cy] = rect.center();
        let half = side * CHECK_GROW / 2.0;
        let n = (CHECK_GROW * CHECK_FACE_PX).round() as usize;
        // dlib's rectangles put x1 on the last pixel; the crop covers pixel edges.
        let region = [
            cx + 0.5 - half,
            cy + 0.5 - half,
            cx + 0.5 + half,
            cy + 0.5 + half,
        ];
        let found = self.detect_region(img, region, n, n, CHECK_THRESHOLD)?;
        Ok(best_overlap(&found, rect).map(|i| found[i]))
    }

    /// Detects in `region` (pixel edges) of `img` resampled to `dw × dh`; detections in frame pixels.
    fn detect_region(
        &mut self,
        img: Gray<'_>,
        region: [f64; 4],
        dw: usize,
        dh: usize,
        threshold: f64,
    ) -> Result<Vec<Detection>, TrackError> {
        self.resampler
            .resample(img, region, dw, dh, &mut self.scratch);
        let small = Gray::new(&self.scratch, dw, dh, dw)
            .ok_or_else(|| TrackError::Image(format!("resampled {dw}x{dh}")))?;
        let (sx, sy) = (
            (region[2] - region[0]) / dw as f64,
            (region[3] - region[1]) / dh as f64,
        );
        // Pixel centre i of the small image sits at region.x0 + (i + 0.5)·sx in edge coordinates,
        // that is at region.x0 + (i + 0.5)·sx − 0.5 in pixel-centre coordinates.
        let map_x = |x: f64| region[0] + (x + 0.5) * sx - 0.5;
        let map_y = |y: f64| region[1] + (y + 0.5) * sy - 0.5;
        Ok(self
            .detector
            .detect(small, threshold)?
            .into_iter()
            .map(|d| Detection {
                rect: BBox {
                    x0: map_x(d.rect.x0),
                    y0: map_y(d.rect.y0),
                    x1: map_x(d.rect.x1),
                    y1: map_y(d.rect.y1),
                },
                ..d
            })
            .collect())
    }
}

/// Internals for the criterion benches (`--features bench`).
#[cfg(feature = "bench")]
#[doc(hidden)]
impl Tracker {
    /// One search of the frame (downscaled to `detect_size`); the faces found.
    pub fn bench_search(&mut self, luma: &[u8], width: usize, height: usize) -> Vec<Detection> {
        let img = Gray::new(luma, width, height, width).expect("a tight luma plane");
        self.search(img).expect("search")
    }

    /// One check of the face in `rect`; its score.
    pub fn bench_check(
        &mut self,
        luma: &[u8],
        width: usize,
        height: usize,
        rect: &BBox,
    ) -> Option<f64> {
        let img = Gray::new(luma, width, height, width).expect("a tight luma plane");
        self.check_detection(img, rect)
            .expect("check")
            .map(|d| d.score)
    }

    pub fn bench_model(&self) -> &Arc<ShapeModel> {
        &self.model
    }
}

/// Whether a face rectangle is one to look at: at least 8 pixels, at most twice the frame's longest
/// side, and overlapping the frame.
fn plausible_rect(r: &BBox, width: usize, height: usize) -> bool {
    let side = r.width();
    let longest = width.max(height) as f64;
    side.is_finite()
        && (8.0..=2.0 * longest).contains(&side)
        && r.x1 > 0.0
        && r.y1 > 0.0
        && r.x0 < width as f64
        && r.y0 < height as f64
}

/// The detection overlapping `b` most, if any overlaps it by [`SAME_FACE_IOU`].
fn best_overlap(found: &[Detection], b: &BBox) -> Option<usize> {
    (0..found.len())
        .map(|i| (i, iou(&found[i].rect, b)))
        .filter(|&(_, o)| o >= SAME_FACE_IOU)
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(i, _)| i)
}

/// The shape residual ([`shape_residual`]) up to which landmarks are fully face-like: the largest
/// measured on real faces (talking, smiling) was 0.068; the shape term falls linearly from 1 here to
/// 0 at twice this.
const SHAPE_OK: f64 = 0.09;
/// The confidence of a frame whose face the detector did not check (`check_each_frame` off).
const UNCHECKED: f64 = 0.8;

/// The frame's confidence from the detector's score on the face (`None`: no detection there) and the
/// shape residual; `checked` says whether the detector looked at all.
///
/// The detector term is a logistic of the score, 0.5 at dlib's own decision threshold (score 0),
/// 0.95 at score 1 (frontal faces score 1 to 3), 0.05 at score -1; the shape term is 1 for
/// face-like landmarks and falls to 0 for landmarks that no face makes.
fn confidence(score: Option<f64>, residual: f64, checked: bool) -> f64 {
    let shape = if residual.is_finite() {
        (2.0 - residual / SHAPE_OK).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let det = match (checked, score) {
        (false, _) => UNCHECKED,
        (true, None) => 0.0,
        (true, Some(s)) => 1.0 / (1.0 + (-3.0 * s).exp()),
    };
    det * shape
}

/// The 68 landmarks of the largest face in a still photo (`config.model`; `detect_size` and the
/// tracking fields do not apply). Photos up to 1000 pixels are searched at full size, larger ones
/// downscaled to 1000, and a photo where no face is found is searched again enlarged twice (up to
/// 2000 pixels), for small faces.
pub fn landmarks68_of_image(
    rgb: &image::RgbImage,
    config: &TrackerConfig,
) -> Result<Vec<Point>, TrackError> {
    let (w, h) = (rgb.width() as usize, rgb.height() as usize);
    if w == 0 || h == 0 {
        return Err(TrackError::Image(format!("{w}x{h}")));
    }
    // dlib's own grey level of an RGB pixel: the mean of the channels.
    let gray: Vec<u8> = rgb
        .pixels()
        .map(|p| ((p[0] as u16 + p[1] as u16 + p[2] as u16) / 3) as u8)
        .collect();
    let img = Gray::new(&gray, w, h, w).ok_or_else(|| TrackError::Image(format!("{w}x{h}")))?;
    let model = ShapeModel::shared(&config.model)?;
    let mut tracker = Tracker::with_model(
        TrackerConfig {
            detect_size: 1000,
            smoothing: None,
            ..config.clone()
        },
        model.clone(),
    )?;
    let longest = w.max(h) as f64;
    let mut found = tracker.search(img)?;
    if found.is_empty() && longest * 2.0 <= 2000.0 {
        let (dw, dh) = (2 * w, 2 * h);
        found = tracker.detect_region(
            img,
            [0.0, 0.0, w as f64, h as f64],
            dw,
            dh,
            SEARCH_THRESHOLD,
        )?;
    }
    // A photo is searched once: accept only what the detector itself would (score >= 0).
    let boxes: Vec<BBox> = found
        .iter()
        .filter(|d| d.score >= 0.0)
        .map(|d| d.rect)
        .collect();
    let i = FaceChoice::Largest
        .pick(&boxes, w, h)
        .ok_or(TrackError::NoFace {
            width: w,
            height: h,
        })?;
    if boxes.len() > 1 {
        let b = &boxes[i];
        tracing::warn!(
            "the photo shows {} faces; the target is the largest, at x {:.0}..{:.0}, y {:.0}..{:.0}. \
             A target is one person who agreed to lend their face: crop the photo to that person",
            boxes.len(),
            b.x0,
            b.x1,
            b.y0,
            b.y1
        );
    }
    model.fit(img, &boxes[i])
}

/// [`landmarks68_of_image`] in the paper's 66-point scheme, as every landmark reader of `fat` gives
/// them (for [`crate::target::Target::from_photo`]).
pub fn landmarks_of_image(
    rgb: &image::RgbImage,
    config: &TrackerConfig,
) -> Result<Vec<Point>, TrackError> {
    let p68 = landmarks68_of_image(rgb, config)?;
    to_paper66(&p68).ok_or_else(|| TrackError::Dlib {
        message: format!("the predictor gave {} points, expected 68", p68.len()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn boxes() -> Vec<BBox> {
        let b = |x0: f64, y0: f64, side: f64| BBox {
            x0,
            y0,
            x1: x0 + side,
            y1: y0 + side,
        };
        // In a 1000x600 frame: a large face on the right, a small one in the middle, a medium one on
        // the left.
        vec![
            b(700.0, 100.0, 250.0),
            b(460.0, 260.0, 90.0),
            b(50.0, 200.0, 150.0),
        ]
    }

    #[test]
    fn face_choice_picks_largest_centre_and_nth_from_the_left() {
        let faces = boxes();
        assert_eq!(FaceChoice::Largest.pick(&faces, 1000, 600), Some(0));
        assert_eq!(FaceChoice::Center.pick(&faces, 1000, 600), Some(1));
        assert_eq!(FaceChoice::Index(0).pick(&faces, 1000, 600), Some(2));
        assert_eq!(FaceChoice::Index(1).pick(&faces, 1000, 600), Some(1));
        assert_eq!(FaceChoice::Index(2).pick(&faces, 1000, 600), Some(0));
        assert_eq!(FaceChoice::Index(3).pick(&faces, 1000, 600), None);
        for c in [
            FaceChoice::Largest,
            FaceChoice::Center,
            FaceChoice::Index(0),
        ] {
            assert_eq!(c.pick(&[], 1000, 600), None);
        }
    }

    #[test]
    fn face_choice_parses_the_cli_words() {
        assert_eq!("largest".parse(), Ok(FaceChoice::Largest));
        assert_eq!("Center".parse(), Ok(FaceChoice::Center));
        assert_eq!("centre".parse(), Ok(FaceChoice::Center));
        assert_eq!("2".parse(), Ok(FaceChoice::Index(2)));
        let err = "biggest".parse::<FaceChoice>().unwrap_err();
        assert!(
            err.contains("'biggest'") && err.contains("largest"),
            "{err}"
        );
        assert!("-1".parse::<FaceChoice>().is_err());
    }

    #[test]
    fn confidence_follows_the_detector_and_the_shape() {
        // No detection where the face should be: no confidence, whatever the shape.
        assert_eq!(confidence(None, 0.03, true), 0.0);
        // dlib's own threshold (score 0) is the middle; strong frontal faces are near 1.
        assert!((confidence(Some(0.0), 0.03, true) - 0.5).abs() < 1e-12);
        assert!(confidence(Some(1.5), 0.03, true) > 0.98);
        assert!(confidence(Some(-1.0), 0.03, true) < 0.05);
        let mut last = 0.0;
        for i in -20..=30 {
            let c = confidence(Some(i as f64 / 10.0), 0.03, true);
            assert!(c >= last && (0.0..=1.0).contains(&c));
            last = c;
        }
        // Face-like shapes (talking, smiling: residual up to 0.07) are not penalized; shapes no face
        // makes are, down to 0.
        assert_eq!(
            confidence(Some(2.0), 0.07, true),
            confidence(Some(2.0), 0.01, true)
        );
        assert!(confidence(Some(2.0), 0.135, true) < 0.51);
        assert_eq!(confidence(Some(2.0), 0.2, true), 0.0);
        assert_eq!(confidence(Some(2.0), f64::INFINITY, true), 0.0);
        assert_eq!(confidence(Some(2.0), f64::NAN, true), 0.0);
        // Unchecked frames rest on the shape alone.
        assert_eq!(confidence(None, 0.03, false), UNCHECKED);
    }

    #[test]
    fn config_validation_names_the_value_and_the_range() {
        TrackerConfig::default().validate().unwrap();
        let bad = TrackerConfig {
            min_confidence: 1.5,
            ..TrackerConfig::default()
        };
        let msg = bad.validate().unwrap_err().to_string();
        assert!(msg.contains("1.5") && msg.contains("0 ..= 1"), "{msg}");
        let bad = TrackerConfig {
            detect_size: 20,
            ..TrackerConfig::default()
        };
        assert!(bad.validate().unwrap_err().to_string().contains("20"));
        let bad = TrackerConfig {
            smoothing: Some(OneEuroParams {
                min_cutoff: 0.0,
                ..OneEuroParams::default()
            }),
            ..TrackerConfig::default()
        };
        assert!(bad.validate().is_err());
    }

    #[test]
    fn a_missing_model_names_the_file_and_the_package() {
        let config = TrackerConfig {
            model: PathBuf::from("/nonexistent/fat/shape_predictor.dat"),
            ..TrackerConfig::default()
        };
        let msg = Tracker::new(config).unwrap_err().to_string();
        assert!(
            msg.contains("/nonexistent/fat/shape_predictor.dat") && msg.contains("libdlib-data"),
            "{msg}"
        );
    }

    #[test]
    fn the_tracker_is_send() {
        fn send<T: Send>() {}
        fn sync<T: Send + Sync>() {}
        send::<Tracker>();
        sync::<ShapeModel>();
    }

    #[test]
    fn a_rejected_frame_has_no_landmarks_and_is_counted() {
        let r = TrackResult::none();
        let row = r.to_landmark_row(4, Some(0.133));
        assert!(!row.success && row.points.len() == crate::N_POINTS);
        assert!(row.points.iter().all(|p| p[0].is_nan() && p[1].is_nan()));
        assert_eq!(
            (row.frame, row.timestamp, row.confidence),
            (4, Some(0.133), Some(0.0))
        );
    }

    /// The model, or `None` (with a message) when this machine lacks it.
    fn model() -> Option<Arc<ShapeModel>> {
        let path = default_model_path();
        if !path.is_file() {
            crate::test_env::skip(&format!(
                "skipped: the dlib model {} is absent (apt-get install libdlib-data)",
                path.display()
            ));
            return None;
        }
        Some(ShapeModel::shared(&path).expect("the model loads"))
    }

    /// The bundled synthetic target photo as a luma frame, placed in a `w × h` gray frame at `x`
    /// (scaled by `scale`), or several.
    fn frame_with(faces: &[(u32, f64)], w: u32, h: u32) -> Vec<u8> {
        let photo = image::open(concat!(env!("CARGO_MANIFEST_DIR"), "/samples/target.png"))
            .expect("samples/target.png")
            .to_luma8();
        let mut frame = image::GrayImage::from_pixel(w, h, image::Luma([128]));
        for &(x, scale) in faces {
            let (pw, ph) = (
                (photo.width() as f64 * scale) as u32,
                (photo.height() as f64 * scale) as u32,
            );
            let small =
                image::imageops::resize(&photo, pw, ph, image::imageops::FilterType::Triangle);
            image::imageops::replace(&mut frame, &small, x as i64, 0);
        }
        frame.into_raw()
    }

    #[test]
    fn below_the_confidence_threshold_a_frame_has_no_landmarks() {
        let Some(model) = model() else { return };
        let (w, h) = (640, 480);
        let frame = frame_with(&[(120, 1.0)], w, h);
        let mut open = Tracker::with_model(
            TrackerConfig {
                min_confidence: 0.0,
                ..TrackerConfig::default()
            },
            model.clone(),
        )
        .unwrap();
        let r = open.track(&frame, w as usize, h as usize, 0.0);
        let c = r.confidence;
        assert!(r.points68.is_some() && c > 0.5 && c < 1.0, "{c}");
        // The same frame with a threshold above its confidence: reported, but no landmarks.
        let mut strict = Tracker::with_model(
            TrackerConfig {
                min_confidence: (c + 1.0) / 2.0,
                ..TrackerConfig::default()
            },
            model,
        )
        .unwrap();
        for i in 0..3 {
            let r = strict.track(&frame, w as usize, h as usize, i as f64 / 30.0);
            assert_eq!(r.points68, None);
            assert!((r.confidence - c).abs() < 1e-9 && r.face_box.is_some());
        }
        let s = strict.stats();
        assert_eq!((s.frames, s.no_face, s.acquisitions), (3, 3, 0));
        // Each rejected frame searched afresh.
        assert_eq!(s.detections, 3);
    }

    #[test]
    fn a_flat_frame_has_no_face_and_is_counted() {
        let Some(model) = model() else { return };
        let mut t = Tracker::with_model(TrackerConfig::default(), model).unwrap();
        let gray = vec![128u8; 640 * 360];
        for i in 0..3 {
            let r = t.track(&gray, 640, 360, i as f64 / 30.0);
            assert_eq!(r.points68, None);
            assert_eq!(r.confidence, 0.0);
        }
        let s = t.stats();
        assert_eq!((s.frames, s.no_face, s.errors), (3, 3, 0));
        // A buffer of the wrong size is an error counted as no face, not a panic.
        let r = t.track(&gray, 641, 360, 0.2);
        assert_eq!(r.points68, None);
        assert_eq!((t.stats().no_face, t.stats().errors), (4, 1));
        assert_eq!(t.track(&[], 0, 0, 0.3).points68, None);
        assert_eq!(t.stats().errors, 2);
    }

    #[test]
    fn the_chosen_face_is_acquired_and_kept() {
        let Some(model) = model() else { return };
        // A large face at the left, a smaller one at the right of centre.
        let (w, h) = (1100, 480);
        let frame = frame_with(&[(0, 1.0), (640, 0.75)], w, h);
        let centre_x = |r: &TrackResult| r.face_box.unwrap().center()[0];
        for (choice, left) in [
            (FaceChoice::Largest, true),
            (FaceChoice::Index(0), true),
            (FaceChoice::Index(1), false),
            (FaceChoice::Center, false),
        ] {
            let mut t = Tracker::with_model(
                TrackerConfig {
                    face: choice,
                    redetect_every: 2,
                    // Searched at full size: the small face is too small at the default size.
                    detect_size: w,
                    ..TrackerConfig::default()
                },
                model.clone(),
            )
            .unwrap();
            for i in 0..5 {
                let r = t.track(&frame, w as usize, h as usize, i as f64 / 30.0);
                assert!(r.points68.is_some(), "{choice:?} frame {i}");
                // Re-detections (every other frame) stay on the same face.
                assert_eq!(centre_x(&r) < 550.0, left, "{choice:?} frame {i}");
            }
            assert_eq!(t.stats().acquisitions, 1);
        }
        let mut t = Tracker::with_model(
            TrackerConfig {
                face: FaceChoice::Index(2),
                detect_size: w,
                ..TrackerConfig::default()
            },
            model,
        )
        .unwrap();
        assert_eq!(t.track(&frame, w as usize, h as usize, 0.0).points68, None);
    }
}
