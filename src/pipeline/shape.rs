//! The shape stage: pose, transfer (Eq. 1–2) and placement of each face that has a target, with that
//! face's source neutral fixed (a landmark file gives it up front, per face id) or estimated from the
//! face's frames as they come (the tracker and live feeds, which have no whole track to take a median
//! of). A shot change restarts the online estimates.

use std::collections::BTreeMap;

use crate::animate::Animator;
use crate::appearance::Template;
use crate::geometry::BBox;
use crate::privacy::{Cover, Decision, Rejection};
use crate::target::Target;
use crate::Point;

use super::setup::TargetKit;
use super::{FaceStatus, Frame, StageError};
use crate::geometry::GeometryError;

/// The shape work of one face (one source person, one target).
pub(crate) struct ShapeWork {
    animator: Animator,
    estimator: Option<NeutralEstimator>,
    /// The online estimate that the neutral in use moves towards (see [`ShapeWork::approach`]).
    goal: Option<Vec<Point>>,
}

/// Each frame the neutral in use moves this share of the way to a new online estimate, so that a
/// re-estimate does not make the output's face jump (about 90% of the way in half a second at 30 fps).
const NEUTRAL_EASE: f64 = 0.15;

impl ShapeWork {
    /// `neutral`: the source's neutral, or `None` to estimate it from the accepted frames as they come.
    pub(crate) fn new(
        target: &Target,
        template: &Template,
        neutral: Option<&[Point]>,
    ) -> Result<ShapeWork, GeometryError> {
        // Until a frame is seen, the target's own neutral stands in (it is replaced by the first
        // accepted frame's shape before any face is drawn).
        let start = neutral.unwrap_or(&target.neutral);
        let animator = Animator::new(&target.mesh, &target.neutral, template, start)?;
        Ok(ShapeWork {
            animator,
            estimator: neutral.is_none().then(NeutralEstimator::default),
            goal: None,
        })
    }

    /// Moves the neutral in use towards the goal (brought to its pose first); the first estimate of
    /// a shot is taken at once.
    fn approach(&mut self, index: u64, first: bool) {
        let Some(goal) = &self.goal else { return };
        let current = self.animator.source_neutral();
        let next: Vec<Point> = match crate::geometry::Similarity::fit(
            goal,
            current,
            Some(crate::geometry::STABLE_POINTS),
        ) {
            Some(sim) if !first => current
                .iter()
                .zip(goal)
                .map(|(c, g)| {
                    let g = sim.apply(*g);
                    [
                        c[0] + NEUTRAL_EASE * (g[0] - c[0]),
                        c[1] + NEUTRAL_EASE * (g[1] - c[1]),
                    ]
                })
                .collect(),
            _ => goal.clone(),
        };
        let done = first || crate::geometry::mean_displacement(&next, current) < 1e-3;
        if let Err(e) = self.animator.set_source_neutral(&next) {
            tracing::debug!("frame {index}: neutral estimate not used: {e}");
        }
        if done {
            self.goal = None;
        }
    }

    /// A new shot: the online neutral starts again.
    fn cut(&mut self) {
        if let Some(e) = &mut self.estimator {
            *e = NeutralEstimator::default();
            self.goal = None;
        }
    }

    fn apply(&mut self, index: u64, slot: &mut super::FaceSlot) {
        if let (Some(est), Decision::Replace(src)) = (&mut self.estimator, &slot.decision) {
            if let Some(n) = est.observe(src) {
                let first = est.seen == 1;
                self.goal = Some(n);
                self.approach(index, first);
            } else {
                self.approach(index, false);
            }
        }
        let Some(src) = slot.decision.shape() else {
            return;
        };
        // Borrow the source shape from the decision (no per-frame copy): the fields are disjoint.
        if let Err(e) = self.animator.shape(src, &mut slot.animated) {
            tracing::debug!("frame {index} face {}: {e}; obscured", slot.id);
            let cover = BBox::of(src).map_or(Cover::Frame, |b| Cover::Boxes(vec![b.grown(1.8)]));
            slot.decision = Decision::Obscure(cover, Rejection::Degenerate);
            slot.status = FaceStatus::Obscured;
        }
    }
}

/// The shape stage of a run: one [`ShapeWork`] per face with a target, made when the face first
/// needs one.
pub(crate) struct ShapeStage<'a> {
    kits: &'a [TargetKit],
    /// The source neutrals given up front, per face id (a landmark file); faces without one (and
    /// every face when this is `None`) are estimated online.
    neutrals: Option<BTreeMap<i64, Vec<Point>>>,
    works: BTreeMap<i64, (usize, ShapeWork)>,
}

impl<'a> ShapeStage<'a> {
    pub(crate) fn new(
        kits: &'a [TargetKit],
        neutrals: Option<BTreeMap<i64, Vec<Point>>>,
    ) -> ShapeStage<'a> {
        ShapeStage {
            kits,
            neutrals,
            works: BTreeMap::new(),
        }
    }

    pub(crate) fn apply(&mut self, f: &mut Frame) -> Result<(), StageError> {
        if f.cut && self.neutrals.is_none() {
            self.works.values_mut().for_each(|(_, w)| w.cut());
        }
        for slot in f.faces.iter_mut() {
            let Some(t) = slot.target else { continue };
            if slot.decision.shape().is_none() {
                continue;
            }
            let stale = self.works.get(&slot.id).is_none_or(|(wt, _)| *wt != t);
            if stale {
                let kit = &self.kits[t];
                let neutral = self
                    .neutrals
                    .as_ref()
                    .and_then(|n| n.get(&slot.id))
                    .map(Vec::as_slice);
                let work = ShapeWork::new(&kit.target, &kit.template, neutral)?;
                self.works.insert(slot.id, (t, work));
            }
            if let Some((_, w)) = self.works.get_mut(&slot.id) {
                w.apply(f.index, slot);
            }
        }
        Ok(())
    }
}

/// The source's neutral face estimated online: the talking neutral (each region at rest, see
/// [`crate::geometry::neutral`]) of the last accepted frames, re-estimated after 1, 2, 4, 8 and 16
/// frames and then every 16: it converges to the whole-clip estimate instead of trusting the first
/// face.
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
        let due = self.seen.is_power_of_two() || self.seen.is_multiple_of(16);
        if !due {
            return None;
        }
        let refs: Vec<&[Point]> = self.shapes.iter().map(|s| s.as_slice()).collect();
        crate::geometry::estimate_talking_neutral(&refs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
