//! Privacy fails closed (see docs/ARCHITECTURE.md, 'Privacy fails closed'): the per-face, per-frame
//! decision whether a face's landmarks may be used to replace it, whether the last good face is
//! held, or whether the face is obscured.
//!
//! One [`Gate`] follows one face (one face id). A frame's landmarks are unusable when they are missing,
//! failed, low-confidence or not finite (the [`FrameLandmarks`] classification), when they jump further
//! than a face moves between two frames, or when the mesh on them is degenerate (many flipped
//! triangles, a collapsed face). Then:
//! - the last good landmarks are used again ("held") for at most `hold_frames` frames (never more than
//!   [`MAX_HOLD_FRAMES`]), and only where the landmark source places the face now (a tracker's box,
//!   a detection, the rejected points themselves) and that is where the last good face was: a face
//!   whose place is unknown in this frame (a landmark file without its row) is never held, since it
//!   may have moved;
//! - otherwise the face is obscured where it is now *and* where it was (both boxes, grown), or, when
//!   its place is unknown, where it may have got to: the last box grown, more the longer the gap
//!   lasts, and widened by the face's measured velocity times the frames since; after a shot change
//!   ([`Gate::cut`]) or before any face was seen, a face of unknown place obscures the whole frame.

use crate::geometry::{face_scale, mean_displacement, BBox, Mesh};
use crate::landmarks::FrameLandmarks;
use crate::Point;

/// The longest hold allowed: a third of a second at 30 fps. Longer holds draw a face where the real
/// face may no longer be.
pub const MAX_HOLD_FRAMES: u32 = 10;

/// Settings of the privacy rule.
#[derive(Debug, Clone)]
pub struct GateConfig {
    /// How many consecutive unusable frames keep the last good face before obscuring (at most
    /// [`MAX_HOLD_FRAMES`]).
    pub hold_frames: u32,
    /// A frame whose landmarks moved by more than this fraction of the face's size (RMS radius) from
    /// the last accepted frame, and also from the previous frame, is a jump.
    pub max_jump: f64,
    /// A frame whose face size changed by more than this factor from the last accepted frame is a jump.
    pub max_scale_change: f64,
    /// More than this fraction of flipped mesh triangles makes a shape degenerate.
    pub max_flipped: f64,
    /// The obscured box is the face box grown by this factor…
    pub obscure_grow: f64,
    /// …plus this much per frame since the last good frame (the face may have moved).
    pub obscure_grow_per_frame: f64,
    /// Obscure the whole frame instead of the face box.
    pub obscure_whole_frame: bool,
}

impl Default for GateConfig {
    fn default() -> Self {
        GateConfig {
            hold_frames: 3,
            max_jump: 0.35,
            max_scale_change: 1.3,
            max_flipped: 0.1,
            obscure_grow: 1.8,
            obscure_grow_per_frame: 0.1,
            obscure_whole_frame: false,
        }
    }
}

impl GateConfig {
    /// Checks each value against its allowed range.
    pub fn validate(&self) -> Result<(), String> {
        if self.hold_frames > MAX_HOLD_FRAMES {
            return Err(format!(
                "invalid hold_frames {} (expected 0 ..= {MAX_HOLD_FRAMES}: a longer hold draws the last face \
                 where the real one may no longer be)",
                self.hold_frames
            ));
        }
        if !(self.obscure_grow >= 1.0 && self.obscure_grow <= 10.0) {
            return Err(format!(
                "invalid obscure_grow {} (expected 1 ..= 10)",
                self.obscure_grow
            ));
        }
        Ok(())
    }
}

/// Why a face's own landmarks were not used in a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejection {
    Missing,
    Failed,
    LowConfidence,
    Invalid,
    Jump,
    Degenerate,
    /// The face is partly outside the frame: its visible part is obscured, not drawn.
    Edge,
    /// A face search found the face where its landmarks do not put it (a bad fit, a rolled head):
    /// drawn there, the real face would show beside the target's.
    Misplaced,
}

/// Whether landmarks whose box is `drawn` lie over the face that a search found at `detection`: the
/// detection's centre inside the landmarks' box, the landmarks' centre inside the detection's, and
/// sizes within a factor of 1.6. A fit that has slid off the face (half a face away, or a head
/// rolled past what the shape predictor follows) fails; a fit on the face passes, whichever detector
/// drew the box (detectors' boxes reach from the forehead to the chin, a little wider than the jaw).
pub fn lies_over(drawn: &BBox, detection: &BBox) -> bool {
    let inside =
        |b: &BBox, p: crate::Point| p[0] >= b.x0 && p[0] <= b.x1 && p[1] >= b.y0 && p[1] <= b.y1;
    let size = |b: &BBox| b.width().max(b.height());
    let ratio = size(drawn).max(1e-9) / size(detection).max(1e-9);
    inside(drawn, detection.center())
        && inside(detection, drawn.center())
        && (1.0 / 1.6..=1.6).contains(&ratio)
}

/// A face is held (drawn from its last good landmarks, at their place) only where the source places
/// it within this fraction of its size of that place.
const HOLD_NEAR: f64 = 0.25;

/// Whether `here`'s centre is within [`HOLD_NEAR`] of `drawn`'s size of `drawn`'s centre: near
/// enough for a face drawn at `drawn` to cover a face at `here`.
pub(crate) fn near(drawn: &BBox, here: &BBox) -> bool {
    let (a, b) = (drawn.center(), here.center());
    (a[0] - b[0]).hypot(a[1] - b[1]) <= HOLD_NEAR * drawn.width().max(drawn.height())
}

/// Whether a face last drawn at `last` may be held where the source now places it, `here`: about
/// the same size, and within [`HOLD_NEAR`] of its size. Held further away, the real face would show
/// beside the held one: a face leaving the frame at 900 px/s was held three frames (90 px, 0.6 of
/// its width) behind itself under the looser rule this replaced (centre within the last box grown
/// 1.5 times).
fn holds_at(last: &BBox, here: &BBox) -> bool {
    near(last, here) && last.grown(1.5).same_place(here)
}

/// What is obscured.
#[derive(Debug, Clone, PartialEq)]
pub enum Cover {
    /// The whole frame (the face's place is unknown).
    Frame,
    /// These boxes (frame pixels, not clipped).
    Boxes(Vec<BBox>),
}

/// What to do with one face in one frame.
#[derive(Debug, Clone, PartialEq)]
pub enum Decision {
    /// Replace the face using this frame's own landmarks.
    Replace(Vec<Point>),
    /// Replace the face using the last good landmarks (this frame's were unusable).
    Hold(Vec<Point>, Rejection),
    /// Obscure.
    Obscure(Cover, Rejection),
}

impl Decision {
    /// The landmarks the face is drawn with, if it is drawn.
    pub fn shape(&self) -> Option<&[Point]> {
        match self {
            Decision::Replace(s) | Decision::Hold(s, _) => Some(s),
            Decision::Obscure(..) => None,
        }
    }

    /// Why the frame's own landmarks were not used, if they were not.
    pub fn rejection(&self) -> Option<Rejection> {
        match self {
            Decision::Replace(_) => None,
            Decision::Hold(_, r) | Decision::Obscure(_, r) => Some(*r),
        }
    }
}

/// The privacy state machine of one face, fed one frame at a time in order.
#[derive(Debug, Clone)]
pub struct Gate {
    config: GateConfig,
    /// Signed areas' signs of the mesh triangles on a reference shape, for the flip test.
    mesh: Option<(Mesh, Vec<f64>)>,
    last_good: Option<Vec<Point>>,
    /// The face's centre's motion in pixels a frame, from the last two good frames of the shot.
    velocity: Point,
    /// The centre of the last good face (of the shot).
    last_center: Option<Point>,
    prev_raw: Option<Vec<Point>>,
    /// The frame's before `prev_raw`, for a steady motion's confirmation.
    prev2_raw: Option<Vec<Point>>,
    since_good: u32,
    /// A shot change happened since the last good frame.
    cut: bool,
    /// The last place the source gave for a frame whose landmarks were not used (of the shot): a
    /// face followed by its box alone has no good face to fall back on when its box stops coming.
    last_region: Option<BBox>,
}

/// Where a steady motion from `a` to `b` puts the next frame's points.
fn extrapolate(a: &[Point], b: &[Point]) -> Vec<Point> {
    a.iter()
        .zip(b)
        .map(|(p, q)| [2.0 * q[0] - p[0], 2.0 * q[1] - p[1]])
        .collect()
}

fn signed_area(s: &[Point], t: &[usize; 3]) -> f64 {
    let (a, b, c) = (s[t[0]], s[t[1]], s[t[2]]);
    (b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1])
}

impl Gate {
    /// A gate; with `mesh` and a `reference` shape on it, shapes whose triangles flip are rejected.
    /// `config.hold_frames` is capped at [`MAX_HOLD_FRAMES`].
    pub fn new(mut config: GateConfig, mesh: Option<(&Mesh, &[Point])>) -> Gate {
        config.hold_frames = config.hold_frames.min(MAX_HOLD_FRAMES);
        let mesh = mesh.map(|(m, reference)| {
            let signs = m
                .triangles
                .iter()
                .map(|t| signed_area(reference, t).signum())
                .collect();
            (m.clone(), signs)
        });
        Gate {
            config,
            mesh,
            last_good: None,
            velocity: [0.0, 0.0],
            last_center: None,
            prev_raw: None,
            prev2_raw: None,
            since_good: 0,
            cut: false,
            last_region: None,
        }
    }

    /// A shot change: the last face says nothing about where the face is now, and the next good
    /// landmarks are taken without the jump test.
    pub fn cut(&mut self) {
        self.cut = true;
        self.last_region = None;
        self.velocity = [0.0, 0.0];
        self.last_center = None;
        self.prev_raw = None;
        self.prev2_raw = None;
    }

    /// The last good landmarks, if any.
    pub fn last_good(&self) -> Option<&[Point]> {
        self.last_good.as_deref()
    }

    fn degenerate(&self, s: &[Point]) -> bool {
        let scale = face_scale(s);
        if scale.is_nan() || scale <= 2.0 {
            return true;
        }
        if let Some((mesh, signs)) = &self.mesh {
            let flipped = mesh
                .triangles
                .iter()
                .zip(signs)
                .filter(|(t, sign)| signed_area(s, t) * **sign < 0.0)
                .count();
            if flipped as f64 > self.config.max_flipped * mesh.triangles.len() as f64 {
                return true;
            }
        }
        false
    }

    fn jumps(&self, a: &[Point], b: &[Point]) -> bool {
        let (sa, sb) = (face_scale(a), face_scale(b));
        let ratio = sa.max(sb) / sa.min(sb).max(1e-9);
        ratio > self.config.max_scale_change
            || mean_displacement(a, b) > self.config.max_jump * sa.max(sb)
    }

    /// Decides one frame. `region` is where the landmark source says the face is now, when it knows
    /// it apart from the landmarks (a tracker's face box, a detection, the points of a rejected row).
    pub fn decide(&mut self, landmarks: FrameLandmarks, region: Option<BBox>) -> Decision {
        let (rejection, here) = match landmarks {
            FrameLandmarks::Good(points) => {
                // The raw frames move back by one: this frame, then the previous, then the one before.
                let raw_prev = self.prev_raw.replace(points.clone());
                let raw_prev2 = self.prev2_raw.take();
                let rejected = if self.degenerate(&points) {
                    // Degenerate points do not say where the face is.
                    Some((Rejection::Degenerate, region))
                } else if let (Some(last), false) = (&self.last_good, self.cut) {
                    // A jump from the last accepted face is accepted only when the previous frames
                    // agree with it: a real cut or a fast move persists (the previous frame is
                    // where this one is, or where a steady motion puts it), a tracker glitch does not.
                    let from_last = self.jumps(last, &points);
                    let confirmed = raw_prev.as_ref().is_some_and(|p| {
                        !self.jumps(p, &points)
                            || raw_prev2
                                .as_ref()
                                .is_some_and(|q| !self.jumps(&extrapolate(q, p), &points))
                    });
                    // The face is where its points are: never held elsewhere.
                    (from_last && !confirmed)
                        .then(|| (Rejection::Jump, BBox::of(&points).or(region)))
                } else {
                    None
                };
                self.prev2_raw = raw_prev;
                match rejected {
                    Some(r) => r,
                    None => return self.accept(points),
                }
            }
            FrameLandmarks::Missing => (Rejection::Missing, region),
            FrameLandmarks::Failed => (Rejection::Failed, region),
            FrameLandmarks::LowConfidence(_) => (Rejection::LowConfidence, region),
            FrameLandmarks::Invalid => (Rejection::Invalid, region),
        };
        if !matches!(rejection, Rejection::Jump | Rejection::Degenerate) {
            self.prev_raw = None;
            self.prev2_raw = None;
        }
        self.since_good = self.since_good.saturating_add(1);
        let here = here.filter(BBox::is_finite);
        let d = self.cover(rejection, here);
        if here.is_some() {
            self.last_region = here;
        }
        d
    }

    /// The decision for a frame whose own landmarks are not used: hold where the face still is,
    /// else obscure where it is and where it was.
    fn cover(&self, rejection: Rejection, here: Option<BBox>) -> Decision {
        let last_box = self.last_good.as_deref().and_then(BBox::of);
        // A jump knows where the face is now, and it is not where the last face was: covered, not held.
        let may_hold = self.since_good <= self.config.hold_frames
            && !self.cut
            && !(rejection == Rejection::Jump && here.is_some());
        if let (Some(last), Some(last_box), true) = (&self.last_good, last_box, may_hold) {
            // Hold only where the face is known to be now, and that is where it was.
            if here.is_some_and(|h| holds_at(&last_box, &h)) {
                return Decision::Hold(last.clone(), rejection);
            }
        }
        if self.config.obscure_whole_frame {
            return Decision::Obscure(Cover::Frame, rejection);
        }
        // The face may have moved since: more the longer the gap, up to 3 face boxes.
        let grow = (self.config.obscure_grow
            + self.config.obscure_grow_per_frame * self.since_good as f64)
            .min(3.0);
        let mut boxes = Vec::with_capacity(2);
        if let Some(h) = here {
            boxes.push(h.grown(self.config.obscure_grow));
        }
        // Where the face was matters while its place is unknown, and for the first frames after it
        // was seen elsewhere (a jump may be a glitch): then the known place suffices.
        let recent = self.since_good <= self.config.hold_frames + 1;
        match last_box {
            Some(l) if !self.cut && (here.is_none() || recent) => {
                // Where it may have got to at the speed it moved.
                let n = self.since_good as f64;
                let (dx, dy) = (self.velocity[0].abs() * n, self.velocity[1].abs() * n);
                let g = l.grown(grow);
                boxes.push(BBox {
                    x0: g.x0 - dx,
                    y0: g.y0 - dy,
                    x1: g.x1 + dx,
                    y1: g.y1 + dy,
                });
            }
            // A face never seen well whose box stopped coming (a face without a target that the
            // tracker dropped): where its box last was, grown as for a gap.
            _ if boxes.is_empty() && self.last_region.is_some() => {
                boxes.extend(self.last_region.map(|r| r.grown(grow)));
            }
            // After a cut the old place says nothing; with no place known at all, the whole frame.
            _ if boxes.is_empty() => return Decision::Obscure(Cover::Frame, rejection),
            _ => {}
        }
        Decision::Obscure(Cover::Boxes(boxes), rejection)
    }

    fn accept(&mut self, points: Vec<Point>) -> Decision {
        let center = BBox::of(&points).map(|b| b.center());
        if let (Some(c), Some(l), false) = (center, self.last_center, self.cut) {
            let n = self.since_good as f64 + 1.0;
            self.velocity = [(c[0] - l[0]) / n, (c[1] - l[1]) / n];
        }
        self.last_center = center;
        self.since_good = 0;
        self.cut = false;
        self.last_good = Some(points.clone());
        Decision::Replace(points)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn face(dx: f64, scale: f64) -> Vec<Point> {
        (0..66)
            .map(|i| {
                let a = i as f64 / 66.0 * std::f64::consts::TAU;
                [
                    100.0 + dx + scale * a.cos() * (1.0 + 0.1 * (i % 3) as f64),
                    100.0 + scale * a.sin(),
                ]
            })
            .collect()
    }

    #[test]
    fn holds_then_obscures_a_grown_box() {
        let mut g = Gate::new(
            GateConfig {
                hold_frames: 2,
                ..Default::default()
            },
            None,
        );
        assert!(matches!(
            g.decide(FrameLandmarks::Good(face(0.0, 50.0)), None),
            Decision::Replace(_)
        ));
        // The source places the face where it was: held.
        let here = BBox::of(&face(1.0, 50.0));
        assert!(matches!(
            g.decide(FrameLandmarks::Missing, here),
            Decision::Hold(_, Rejection::Missing)
        ));
        assert!(matches!(
            g.decide(FrameLandmarks::Invalid, here),
            Decision::Hold(_, Rejection::Invalid)
        ));
        let Decision::Obscure(Cover::Boxes(b), Rejection::Failed) =
            g.decide(FrameLandmarks::Failed, None)
        else {
            panic!()
        };
        let b = b[0];
        let face_box = BBox::of(&face(0.0, 50.0)).unwrap();
        assert!(
            b.x0 < face_box.x0 && b.x1 > face_box.x1 && b.y0 < face_box.y0 && b.y1 > face_box.y1
        );
        // The box keeps growing while the gap lasts.
        let Decision::Obscure(Cover::Boxes(b2), _) =
            g.decide(FrameLandmarks::LowConfidence(0.1), None)
        else {
            panic!()
        };
        let b2 = b2[0];
        assert!(b2.width() > b.width());
        assert!(matches!(
            g.decide(FrameLandmarks::Good(face(1.0, 50.0)), None),
            Decision::Replace(_)
        ));
    }

    #[test]
    fn without_any_good_frame_the_whole_frame_is_obscured() {
        let mut g = Gate::new(GateConfig::default(), None);
        assert_eq!(
            g.decide(FrameLandmarks::Missing, None),
            Decision::Obscure(Cover::Frame, Rejection::Missing)
        );
    }

    #[test]
    fn a_face_followed_by_its_box_alone_is_covered_where_its_box_last_was_when_it_stops_coming() {
        // A face without a target: the tracker gives its box, never landmarks.
        let mut g = Gate::new(GateConfig::default(), None);
        let b = BBox {
            x0: 200.0,
            y0: 100.0,
            x1: 300.0,
            y1: 220.0,
        };
        assert_eq!(
            g.decide(FrameLandmarks::Missing, Some(b)),
            Decision::Obscure(Cover::Boxes(vec![b.grown(1.8)]), Rejection::Missing)
        );
        // The box stops coming (the tracker dropped the face): covered where it last was, not the
        // whole frame.
        let Decision::Obscure(Cover::Boxes(boxes), Rejection::Missing) =
            g.decide(FrameLandmarks::Missing, None)
        else {
            panic!("a box expected")
        };
        assert_eq!(boxes.len(), 1);
        assert!(boxes[0].intersection_area(&b) >= b.width() * b.height() - 1e-9);
        // After a cut the old box says nothing: the whole frame.
        g.cut();
        assert_eq!(
            g.decide(FrameLandmarks::Missing, None),
            Decision::Obscure(Cover::Frame, Rejection::Missing)
        );
    }

    #[test]
    fn a_single_frame_jump_is_rejected_but_a_persistent_one_accepted() {
        let mut g = Gate::new(GateConfig::default(), None);
        g.decide(FrameLandmarks::Good(face(0.0, 50.0)), None);
        // A glitch: the landmarks jump. They are not used, and the face is covered where they put
        // it and where it was (never held: the real face may be at either place).
        assert!(matches!(
            g.decide(FrameLandmarks::Good(face(40.0, 50.0)), None),
            Decision::Obscure(Cover::Boxes(b), Rejection::Jump) if b.len() == 2
        ));
        // Back to where it was: accepted (close to the last good face).
        assert!(matches!(
            g.decide(FrameLandmarks::Good(face(1.0, 50.0)), None),
            Decision::Replace(_)
        ));
        // A cut: the face moves far and stays there. The first frame covers both places (the real
        // face is at the new one), the second is accepted.
        let Decision::Obscure(Cover::Boxes(boxes), Rejection::Jump) =
            g.decide(FrameLandmarks::Good(face(400.0, 50.0)), None)
        else {
            panic!("a far jump must not hold the face at the old place")
        };
        let new_box = BBox::of(&face(400.0, 50.0)).unwrap();
        let old_box = BBox::of(&face(1.0, 50.0)).unwrap();
        for must in [new_box, old_box] {
            assert!(
                boxes
                    .iter()
                    .any(|b| b.intersection_area(&must) >= must.width() * must.height() - 1e-6),
                "{must:?} not covered by {boxes:?}"
            );
        }
        assert!(matches!(
            g.decide(FrameLandmarks::Good(face(401.0, 50.0)), None),
            Decision::Replace(_)
        ));
        // A sudden change of size is a jump too.
        assert!(matches!(
            g.decide(FrameLandmarks::Good(face(401.0, 90.0)), None),
            Decision::Obscure(_, Rejection::Jump)
        ));
    }

    #[test]
    fn a_steady_fast_motion_is_accepted_after_two_frames() {
        let mut g = Gate::new(GateConfig::default(), None);
        let mut decisions = Vec::new();
        // 30 px a frame, for a face of RMS radius about 52: each step is a "jump" from the last.
        for k in 0..8 {
            decisions.push(g.decide(FrameLandmarks::Good(face(30.0 * k as f64, 50.0)), None));
        }
        assert!(matches!(decisions[0], Decision::Replace(_)));
        // Once two frames agree on the motion, every frame is taken as it is.
        assert!(
            decisions[3..]
                .iter()
                .all(|d| matches!(d, Decision::Replace(_))),
            "{decisions:?}"
        );
        assert!(decisions.iter().all(|d| !matches!(d, Decision::Hold(..))));
    }

    #[test]
    fn a_face_known_to_be_elsewhere_is_not_held_but_covered_in_both_places() {
        let mut g = Gate::new(GateConfig::default(), None);
        g.decide(FrameLandmarks::Good(face(0.0, 50.0)), None);
        let elsewhere = BBox::of(&face(500.0, 50.0)).unwrap();
        let Decision::Obscure(Cover::Boxes(boxes), Rejection::LowConfidence) =
            g.decide(FrameLandmarks::LowConfidence(0.2), Some(elsewhere))
        else {
            panic!("held although the face is known to be elsewhere")
        };
        assert_eq!(boxes.len(), 2);
        assert!(
            boxes[0].intersection_area(&elsewhere) >= elsewhere.width() * elsewhere.height() - 1e-6
        );
        // Where it was: held.
        let here = BBox::of(&face(2.0, 50.0)).unwrap();
        assert!(matches!(
            g.decide(FrameLandmarks::LowConfidence(0.2), Some(here)),
            Decision::Hold(_, Rejection::LowConfidence)
        ));
    }

    #[test]
    fn after_a_cut_an_unknown_place_obscures_the_whole_frame_and_the_next_face_is_taken() {
        let mut g = Gate::new(GateConfig::default(), None);
        g.decide(FrameLandmarks::Good(face(0.0, 50.0)), None);
        g.cut();
        assert_eq!(
            g.decide(FrameLandmarks::Missing, None),
            Decision::Obscure(Cover::Frame, Rejection::Missing)
        );
        // The first face after the cut is accepted at once, wherever it is.
        assert!(matches!(
            g.decide(FrameLandmarks::Good(face(300.0, 80.0)), None),
            Decision::Replace(_)
        ));
    }

    #[test]
    fn a_face_of_unknown_place_is_not_held_but_covered_where_its_speed_may_take_it() {
        let mut g = Gate::new(GateConfig::default(), None);
        // Panning right at 40 px a frame (1200 px/s at 30 fps: the grown box alone falls behind).
        for k in 0..8 {
            g.decide(FrameLandmarks::Good(face(40.0 * k as f64, 50.0)), None);
        }
        for n in 1..=3u32 {
            // Rows missing: never held, and the cover reaches where the face has got to by now.
            let Decision::Obscure(Cover::Boxes(boxes), Rejection::Missing) =
                g.decide(FrameLandmarks::Missing, None)
            else {
                panic!("a face of unknown place was held in gap frame {n}")
            };
            let now = BBox::of(&face(40.0 * (7 + n) as f64, 50.0)).unwrap();
            assert!(
                boxes
                    .iter()
                    .any(|b| b.intersection_area(&now) >= now.width() * now.height() - 1e-6),
                "gap frame {n}: {now:?} not covered by {boxes:?}"
            );
        }
    }

    #[test]
    fn landmarks_lie_over_their_detection_unless_slid_off_or_the_wrong_size() {
        // Landmarks brows to chin; a detector's box forehead to chin, a little wider.
        let drawn = BBox::of(&face(0.0, 50.0)).unwrap();
        let (w, h) = (drawn.width(), drawn.height());
        let detection = BBox {
            x0: drawn.x0 - 0.05 * w,
            y0: drawn.y0 - 0.25 * h,
            x1: drawn.x1 + 0.05 * w,
            y1: drawn.y1,
        };
        assert!(lies_over(&drawn, &detection));
        assert!(lies_over(&drawn, &drawn));
        // Slid off by more than half a face, sideways or down: not over it.
        let moved = |dx: f64, dy: f64| BBox {
            x0: detection.x0 + dx,
            x1: detection.x1 + dx,
            y0: detection.y0 + dy,
            y1: detection.y1 + dy,
        };
        assert!(!lies_over(&drawn, &moved(0.6 * w, 0.0)));
        assert!(!lies_over(&drawn, &moved(0.0, 0.7 * h)));
        assert!(lies_over(&drawn, &moved(0.2 * w, 0.0)));
        // Twice the size (a fit shrunk onto part of the face): not over it.
        assert!(!lies_over(&drawn, &detection.grown(2.0)));
        assert!(!lies_over(&drawn.grown(0.5), &detection));
    }

    #[test]
    fn holds_are_capped() {
        let cfg = GateConfig {
            hold_frames: 100_000,
            ..Default::default()
        };
        assert!(cfg.validate().unwrap_err().contains("0 ..= 10"));
        let mut g = Gate::new(cfg, None);
        g.decide(FrameLandmarks::Good(face(0.0, 50.0)), None);
        let here = BBox::of(&face(0.0, 50.0));
        let holds = (0..50)
            .take_while(|_| matches!(g.decide(FrameLandmarks::Missing, here), Decision::Hold(..)))
            .count();
        assert_eq!(holds, MAX_HOLD_FRAMES as usize);
    }

    #[test]
    fn collapsed_and_flipped_shapes_are_degenerate() {
        let reference = face(0.0, 50.0);
        let mesh = Mesh {
            triangles: (0..64).map(|i| [i, i + 1, 65]).collect(),
            mouth: vec![false; 64],
        };
        let mut g = Gate::new(GateConfig::default(), Some((&mesh, &reference)));
        assert!(matches!(
            g.decide(FrameLandmarks::Good(reference.clone()), None),
            Decision::Replace(_)
        ));
        let here = BBox::of(&reference);
        assert!(matches!(
            g.decide(FrameLandmarks::Good(vec![[5.0, 5.0]; 66]), here),
            Decision::Hold(_, Rejection::Degenerate)
        ));
        // A mirrored face flips every triangle.
        let mirrored: Vec<Point> = reference.iter().map(|p| [200.0 - p[0], p[1]]).collect();
        assert!(matches!(
            g.decide(FrameLandmarks::Good(mirrored), here),
            Decision::Hold(_, Rejection::Degenerate)
        ));
    }
}
