//! The single-face tracker ([`Tracker`]): acquisition, tracking from the previous frame's
//! landmarks, the crop check, re-anchoring and smoothing, as the module documentation of `track`
//! describes them; and what it reports per frame ([`TrackResult`]) and per run ([`TrackStats`]).
//! One frame's steps are `step.rs`, the rolled-face views `upright.rs`, the multi-face tracker
//! that runs one of these per face `multi.rs`.

use std::sync::Arc;

use super::shape::implied_rect;
use super::{ShapeFilter, ShapeModel, TrackError, TrackerConfig};
use crate::detect::{Detection, FaceDetector};
use crate::geometry::BBox;
use crate::landmarks::{to_paper66, LandmarkRow};
use crate::raster::{iou, Gray, Resampler};
use crate::Point;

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
    pub(super) fn none() -> TrackResult {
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
    /// Fits that slid off the face that the crop check found (fitted again in its box, or the face
    /// lost there).
    pub slid: u64,
}

/// How long (in frames) a search after a loss prefers a face where the last one was.
pub(super) const HINT_FRAMES: u64 = 30;
/// The crop checked around a tracked face: its side in face-rectangle sides, and the face's size in
/// the crop in pixels (just above dlib's smallest face box, about 70 pixels, so that the detector
/// searches few pyramid levels). Measured on the real clips: the same scores as a larger crop, at
/// 60% of the cost.
pub(super) const CHECK_GROW: f64 = 1.5;
pub(super) const CHECK_FACE_PX: f64 = 80.0;
/// The detector's threshold for the search and the check: below dlib's default (0) so that weak
/// faces still give a graded score rather than nothing.
pub(super) const SEARCH_THRESHOLD: f64 = -0.5;
pub(super) const CHECK_THRESHOLD: f64 = -1.0;
/// A detection belongs to the tracked face when it overlaps its rectangle this much.
pub(super) const SAME_FACE_IOU: f64 = 0.3;

/// The face being tracked.
#[derive(Debug, Clone)]
pub(super) struct Face {
    /// The predictor's landmarks (unsmoothed) of the last frame.
    pub(super) points: Vec<Point>,
    /// Frames since the rectangle last came from a search.
    pub(super) since_search: u32,
}

/// A 68-point landmark tracker for one video (one face). `Send`: it may run on any thread; several
/// trackers share one [`ShapeModel`].
pub struct Tracker {
    pub(super) config: TrackerConfig,
    pub(super) model: Arc<ShapeModel>,
    pub(super) detector: FaceDetector,
    pub(super) resampler: Resampler,
    pub(super) scratch: Vec<u8>,
    pub(super) face: Option<Face>,
    /// The last face rectangle and the frame it was seen in, for the search after a loss.
    pub(super) hint: Option<(BBox, u64)>,
    /// The roll (radians) of the last face landmarked: the first tried when the face is found
    /// again (`upright`).
    pub(super) roll_hint: f64,
    /// The pixels of the last upright view (`upright`), reused.
    pub(super) view_buffer: Vec<u8>,
    pub(super) smoother: Option<ShapeFilter>,
    pub(super) stats: TrackStats,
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

    pub(super) fn track_with(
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

    pub(super) fn fail(&mut self, what: std::fmt::Arguments<'_>) -> TrackResult {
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
    pub(super) fn lose(&mut self, last: Option<BBox>) {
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

    /// Searches the frame, downscaled to `detect_size`; detections in frame pixels.
    pub(super) fn search(&mut self, img: Gray<'_>) -> Result<Vec<Detection>, TrackError> {
        self.stats.detections += 1;
        let (w, h) = (img.width(), img.height());
        let longest = w.max(h) as f64;
        let target = self.config.detect_size as f64;
        if longest <= target {
            return self
                .detector
                .detect(img, SEARCH_THRESHOLD)
                .map_err(TrackError::from);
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
    pub(super) fn check_detection(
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
    pub(super) fn detect_region(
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
pub(super) fn plausible_rect(r: &BBox, width: usize, height: usize) -> bool {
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
pub(super) fn best_overlap(found: &[Detection], b: &BBox) -> Option<usize> {
    (0..found.len())
        .map(|i| (i, iou(&found[i].rect, b)))
        .filter(|&(_, o)| o >= SAME_FACE_IOU)
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(i, _)| i)
}

/// The shape residual ([`shape_residual`](super::shape_residual)) up to which landmarks are fully
/// face-like: the largest measured on real faces (talking, smiling) was 0.068; the shape term falls
/// linearly from 1 here to 0 at twice this.
pub(super) const SHAPE_OK: f64 = 0.09;
/// The confidence of a frame whose face the detector did not check (`check_each_frame` off).
pub(super) const UNCHECKED: f64 = 0.8;

/// The frame's confidence from the detector's score on the face (`None`: no detection there) and the
/// shape residual; `checked` says whether the detector looked at all.
///
/// The detector term is a logistic of the score, 0.5 at dlib's own decision threshold (score 0),
/// 0.95 at score 1 (frontal faces score 1 to 3), 0.05 at score -1; the shape term is 1 for
/// face-like landmarks and falls to 0 for landmarks that no face makes.
pub(super) fn confidence(score: Option<f64>, residual: f64, checked: bool) -> f64 {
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
