//! One frame of the single-face tracker (`Tracker::step`), in its steps: where the face followed
//! should be (`plan`), a face handed over by another detector (`acquire_seed`) or the tracker's
//! own search (`search_near`), then its landmarks, checked, scored and smoothed (`land`; a fit
//! that slid off the face dlib's detector finds is fitted again, `refit`, or the face is lost). Apart
//! from `tracker.rs`, which holds the tracker's state, its entry points and the searches they use,
//! so that each file reads as one concern.

use super::shape::{implied_rect, shape_residual};
use super::tracker::{best_overlap, confidence, plausible_rect, Face, HINT_FRAMES};
use super::{upright, TrackError, TrackResult, Tracker};
use crate::geometry::BBox;
use crate::raster::Gray;

/// What one frame of [`Tracker::step`] starts from and has found so far, passed between its steps.
struct Plan {
    /// The rectangle implied by the last frame's landmarks.
    predicted: Option<BBox>,
    /// Frames since the rectangle last came from a search.
    since: u32,
    /// This frame is searched.
    searched: bool,
    /// The rectangle to fit, its detection score, and whether a detection gave it.
    rect: Option<BBox>,
    score: Option<f64>,
    detected: bool,
    /// The face's roll (radians), for the upright view.
    roll: f64,
}

impl Tracker {
    /// `external`: `None` to search the frame as configured, `Some(seed)` to never search (see
    /// [`Tracker::follow`]).
    pub(super) fn step(
        &mut self,
        img: Gray<'_>,
        t: f64,
        external: Option<Option<BBox>>,
    ) -> Result<TrackResult, TrackError> {
        let mut plan = self.plan(external.is_none());
        if let (None, Some(Some(seed))) = (plan.predicted, external) {
            if let Some(early) = self.acquire_seed(img, &seed, &mut plan)? {
                return Ok(early);
            }
        }
        if plan.searched {
            self.search_near(img, &mut plan)?;
        }
        let Some(rect) = plan.rect else {
            return Ok(TrackResult::none());
        };
        self.land(img, t, &plan, rect)
    }

    /// This frame's starting point, from the face followed: where its last landmarks put it, its
    /// roll, and whether the frame is searched (`may_search`: the tracker does its own searches).
    fn plan(&self, may_search: bool) -> Plan {
        let predicted = self
            .face
            .as_ref()
            .and_then(|f| implied_rect(self.model.mean_shape(), &f.points))
            .map(|(r, _)| r);
        let since = self.face.as_ref().map_or(0, |f| f.since_search);
        // A face rolled past what dlib follows is landmarked in an upright view (`upright`).
        let roll = self
            .face
            .as_ref()
            .and_then(|f| upright::roll_of(&f.points))
            .unwrap_or(0.0);
        let due = self.config.redetect_every > 0 && since + 1 >= self.config.redetect_every;
        Plan {
            predicted,
            since,
            searched: may_search && (predicted.is_none() || due),
            rect: predicted,
            score: None,
            detected: false,
            roll,
        }
    }

    /// A face found by another detector (`seed`, with no face followed): dlib's own rectangle for
    /// it, from the crop check, into `plan`. `Some` is the frame's result when there is none.
    fn acquire_seed(
        &mut self,
        img: Gray<'_>,
        seed: &BBox,
        plan: &mut Plan,
    ) -> Result<Option<TrackResult>, TrackError> {
        if !plausible_rect(seed, img.width(), img.height()) {
            return Ok(Some(TrackResult::none()));
        }
        match self.acquire(img, &seed_square(seed))? {
            Some((d, r)) => {
                plan.rect = Some(d.rect);
                plan.score = Some(d.score);
                plan.detected = true;
                plan.roll = r;
                Ok(None)
            }
            None => Ok(Some(TrackResult {
                face_box: Some(*seed),
                ..TrackResult::none()
            })),
        }
    }

    /// Searches the frame and takes the detection of the face followed (or, with none, of the last
    /// one seen, or a new face by the choice rule) into `plan`.
    fn search_near(&mut self, img: Gray<'_>, plan: &mut Plan) -> Result<(), TrackError> {
        let predicted = plan.predicted;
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
            plan.rect = Some(found[i].rect);
            plan.score = Some(found[i].score);
            plan.detected = true;
        }
        Ok(())
    }

    /// The landmarks in `rect`, checked, scored and smoothed; the face followed is updated (or
    /// lost, below the confidence threshold or off the frame).
    fn land(
        &mut self,
        img: Gray<'_>,
        t: f64,
        plan: &Plan,
        rect: BBox,
    ) -> Result<TrackResult, TrackError> {
        let (detected, roll) = (plan.detected, plan.roll);
        let mut score = plan.score;
        if !plausible_rect(&rect, img.width(), img.height()) {
            // Landmarks that ran off the frame or blew up: start again.
            self.lose(None);
            return Ok(TrackResult::none());
        }
        let checked = detected || self.config.check_each_frame;
        let mut check = None;
        if !detected && self.config.check_each_frame {
            check = self.check_rolled(img, &rect, roll)?;
            score = check.map(|d| d.score);
        }
        let mut points = self.fit_rolled(img, &rect, roll)?;
        let mut rect = rect;
        // Where dlib's detector puts the face in this frame: the detection fitted in, or the
        // crop check's.
        let found = if detected {
            Some(rect)
        } else {
            check.map(|d| d.rect)
        };
        if let Some(d) = found.filter(|d| self.slid(&points, d)) {
            // Drawn there, the real face would show beside the target's: fitted again in the
            // detection's box, or lost (and obscured where the detector found it).
            self.stats.slid += 1;
            match self.refit(img, &d, roll)? {
                Some(p) => (points, rect) = (p, d),
                None => {
                    // Its place is both where the detector found it and where the fit put it: a
                    // box around both, which no earlier landmarks are held in (its size changed).
                    let place = implied_rect(self.model.mean_shape(), &points)
                        .map_or(d, |(r, _)| r.union(&d));
                    self.lose(Some(place));
                    return Ok(TrackResult {
                        points68: None,
                        confidence: 0.0,
                        detected,
                        face_box: Some(place),
                    });
                }
            }
        }
        let residual = shape_residual(self.model.mean_shape(), &points);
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
            since_search: if plan.searched { 0 } else { plan.since + 1 },
        });
        self.hint = Some((rect, self.stats.frames));
        Ok(TrackResult {
            points68: Some(out),
            confidence,
            detected,
            face_box: Some(rect),
        })
    }
}

/// dlib's square for a face that another detector found at `seed` (detectors' boxes reach from the
/// forehead to the chin; dlib's from the brows).
pub(super) fn seed_square(seed: &BBox) -> BBox {
    let side = seed.width().max(seed.height()) * 0.8;
    let [cx, cy] = seed.center();
    BBox {
        x0: cx - side / 2.0,
        y0: cy - side / 2.0 + 0.05 * side,
        x1: cx + side / 2.0,
        y1: cy + side / 2.0 + 0.05 * side,
    }
}

/// A fit whose face box (the rectangle its landmarks imply) has its centre further than this, in
/// widths of dlib's detection (the one fitted in, or the crop check's), from the detection's centre
/// has slid off the face. On the
/// seven Obama clips, rolled 20°–180°, small, dark, noisy, two and three people and a pan, the
/// centres of fits on the face were at most 0.14 apart (0.01 typically); a fit that kept a 45° head
/// at about 5° of roll, half a face beside it, was 0.24–0.40 apart (`tests/roll.rs` checks that case).
const SLID: f64 = 0.2;

impl Tracker {
    /// Whether the landmarks `points` have slid off the face detected at `detection` ([`SLID`]).
    fn slid(&self, points: &[crate::Point], detection: &BBox) -> bool {
        let Some((fitted, _)) = implied_rect(self.model.mean_shape(), points) else {
            return true;
        };
        let (a, b) = (fitted.center(), detection.center());
        (a[0] - b[0]).hypot(a[1] - b[1]) > SLID * detection.width()
    }

    /// The landmarks fitted in the crop check's box `detection`, at the roll `roll` and then at the
    /// rolls of [`upright::ACQUIRE_ROLLS`]: the first fit that lies over the detection, if any.
    fn refit(
        &mut self,
        img: Gray<'_>,
        detection: &BBox,
        roll: f64,
    ) -> Result<Option<Vec<crate::Point>>, TrackError> {
        for r in std::iter::once(roll).chain(upright::ACQUIRE_ROLLS) {
            let points = self.fit_rolled(img, detection, r)?;
            if !self.slid(&points, detection) {
                return Ok(Some(points));
            }
        }
        Ok(None)
    }
}
