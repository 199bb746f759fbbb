//! The verify stage: an independent second look at every composited frame before it is encoded
//! (see docs/ARCHITECTURE.md, 'Privacy fails closed': bookkeeping is not proof).
//!
//! A face detector runs on the output frame. A face it finds that fat did not draw or obscure there
//! (less than half of the detection lies in what the composite stage changed for its faces, and it
//! does not frame a drawn face loosely: [`handles`]) is a face that would reach the output: it is filled flat and counted (`verifier_caught`). The detector is
//! independent of the landmark source (a file, or the tracker whose faces it checks), and runs on a
//! downscaled luma plane: the smallest face it catches is its `min_face`.
//!
//! Offline, a second check looks for small faces ([`VerifyConfig::small_every`]): the whole-frame
//! search's own detector (CenterFace), on the composited frame of every N-th frame, upright, turned
//! a quarter turn each way and upside down ([`crate::detect::QuarterTurns`]: small faces rolled past
//! about 60° are missed upright), at the scale of faces of [`ROLL_MARGIN`] times the search's
//! smallest (48 px at 720p), so that faces of that size are found at every roll; the four searches
//! run two at a time, on the search's thread and a second one. Frames wait in the stage until the check that closes their window (every N
//! frames, and before a cut and at the end), so no frame is written before a check has looked at it
//! or at a frame at most N-1 later: a face that check finds where fat did not draw is obscured in
//! that frame and in the frames of its window where it is not drawn either, as is a face the
//! previous check found (and, where both found it, the path between). A face must therefore be in
//! view for N frames to be sure to be seen. Live runs have no window (a frame cannot wait).

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};

use crossbeam_channel::{Receiver, Sender};

use crate::composite::{obscure_styled, ObscureStyle};
use crate::detect::{DetectorConfig, DetectorKind, FaceFinder};
use crate::geometry::BBox;
use crate::track::background::Background;

use super::{Frame, PipelineError};

/// The verifier's settings.
#[derive(Debug, Clone)]
pub struct VerifyConfig {
    /// Check every this many frames (1 = every frame, 0 = off).
    pub every: u32,
    pub detector: DetectorConfig,
    /// Offline: check every this many frames for faces down to `small_detector.min_face`, with the
    /// frames between waiting for it (0 = off; see the module docs).
    pub small_every: u32,
    pub small_detector: DetectorConfig,
}

impl Default for VerifyConfig {
    fn default() -> Self {
        VerifyConfig {
            every: 1,
            detector: DetectorConfig {
                kind: crate::detect::DetectorKind::Hog,
                model: None,
                // dlib's HOG sized for faces of 320 px: a 256-px-wide search of a 1280-px frame
                // (its stage took 7.9 ms p50 at 720p, sharing the cores with x264), which finds every
                // frontal face of about 300 px and up.
                min_face: 320.0,
                threshold: 0.0,
            },
            small_every: 0,
            small_detector: DetectorConfig::new(DetectorKind::CenterFace),
        }
    }
}

/// The small-face check searches for faces down to this fraction of its `min_face`: a face rolled
/// half-way between two quarter turns (45°, 135°, …) is found by neither turn near the smallest size
/// (at 48 px, 720p, CenterFace's peak is 0.21–0.35 against its threshold of 0.5), and is when it is a
/// little larger in the network's input. Measured on s01 shrunk to a 48-px face and rolled 45°, 135°,
/// 225° and 315°, 10 frames each, checked every frame: 1.0 found it in 0 of 40 frames, 0.8 in 35,
/// 0.75 in 37, 0.7 in 40. It costs twice the pixels (see README, "Measured").
pub const ROLL_MARGIN: f64 = 0.7;

/// A detection counts as a face fat handled when this much of its area lies in what fat changed.
const HANDLED: f64 = 0.5;
/// A caught face is filled over its detection grown by this much (detections are tight on the face).
const CAUGHT_GROW: f64 = 1.6;
/// ... and by this much when the small-face check caught it: the box of a small face rolled between
/// two quarter turns sits off the face (on s01 shrunk to 48 px and rolled 225°, the chin showed
/// below a fill grown 1.6 times).
const SMALL_CAUGHT_GROW: f64 = 2.0;

/// The verify stage of a run.
pub(crate) struct VerifyStage {
    finder: Option<Box<dyn FaceFinder>>,
    every: u64,
    seen: u64,
    small: Option<SmallCheck>,
}

/// The check for small faces and the frames waiting for it. The search runs on a thread of its own
/// (as the tracker's does): a window's frames wait for the search of its last frame while the next
/// window fills.
struct SmallCheck {
    search: Background,
    every: usize,
    /// The window filling.
    waiting: VecDeque<Box<Frame>>,
    /// The window closed, whose last frame is being searched.
    pending: VecDeque<Box<Frame>>,
    /// The faces the last check caught (for the window after it, until a cut).
    last: Vec<BBox>,
    /// Checks run.
    checks: u64,
}

impl VerifyStage {
    pub(crate) fn new(config: &VerifyConfig) -> Result<VerifyStage, PipelineError> {
        let finder = if config.every == 0 {
            None
        } else {
            Some(crate::detect::open(&config.detector).map_err(|source| {
                PipelineError::Detector {
                    role: "verifier",
                    source,
                }
            })?)
        };
        let small = if config.small_every == 0 {
            None
        } else {
            // Upright, turned a quarter turn each way and upside down, at the scale of faces a little
            // smaller than the smallest asked for: small faces at every roll.
            let detector = DetectorConfig {
                min_face: (config.small_detector.min_face * ROLL_MARGIN)
                    .max(crate::detect::MIN_FACE_RANGE.0),
                ..config.small_detector.clone()
            };
            let finder = crate::detect::QuarterTurns::new(|| crate::detect::open(&detector))
                .map_err(|source| PipelineError::Detector {
                    role: "verifier",
                    source,
                })?;
            // Two threads: a check is four searches, and the frames of its window wait for it.
            let finder = Box::new(finder.on_two_threads());
            let n = config.small_every as usize;
            Some(SmallCheck {
                search: Background::new(finder),
                every: n,
                waiting: VecDeque::with_capacity(n + 1),
                pending: VecDeque::with_capacity(n + 1),
                last: Vec::new(),
                checks: 0,
            })
        };
        Ok(VerifyStage {
            finder,
            every: config.every.max(1) as u64,
            seen: 0,
            small,
        })
    }

    /// How many frames the stage may hold (two small-face windows).
    pub(crate) fn window(&self) -> usize {
        self.small.as_ref().map_or(0, |s| 2 * s.every)
    }

    /// Small-face checks run.
    pub(crate) fn small_checks(&self) -> u64 {
        self.small.as_ref().map_or(0, |s| s.checks)
    }

    /// Takes a frame that [`VerifyStage::apply`] has checked; gives the frames whose window's check
    /// is done (in order). Without the small-face check, the frame itself.
    pub(crate) fn hold(&mut self, f: Box<Frame>, out: &mut VecDeque<Box<Frame>>) {
        let Some(small) = &mut self.small else {
            out.push_back(f);
            return;
        };
        if f.cut {
            // The window before a cut is closed on its own last frame, and says nothing of the
            // frames after it.
            small.close(out);
            small.settle(out);
            small.last.clear();
        }
        small.waiting.push_back(f);
        if small.waiting.len() >= small.every {
            small.close(out);
        }
        if let Some(done) = small.search.poll() {
            small.resolve(Some(done.1), out);
        }
    }

    /// The frames still waiting (end of stream), their windows checked.
    pub(crate) fn finish(&mut self, out: &mut VecDeque<Box<Frame>>) {
        if let Some(small) = &mut self.small {
            small.close(out);
            small.settle(out);
        }
    }

    pub(crate) fn apply(&mut self, f: &mut Frame) {
        let Some(finder) = &mut self.finder else {
            return;
        };
        self.seen += 1;
        if f.whole_frame.is_some() || !(self.seen - 1).is_multiple_of(self.every) {
            return;
        }
        let found = match finder.find(&f.image) {
            Ok(found) => found,
            Err(e) => {
                // The second look failed: do not trust the frame.
                tracing::warn!("frame {}: verifier: {e}; the frame is filled", f.index + 1);
                f.whole_frame = Some(crate::privacy::Rejection::Invalid);
                obscure_styled(&mut f.image, None, ObscureStyle::Fill);
                return;
            }
        };
        for d in found {
            if !handled(f, &d.rect, CAUGHT_GROW) {
                catch(f, d.rect, CAUGHT_GROW, "every frame");
            }
        }
    }
}

impl SmallCheck {
    /// Closes the window filling: the window before it is settled first, then the search of its
    /// last frame starts (a frame already filled whole needs none).
    fn close(&mut self, out: &mut VecDeque<Box<Frame>>) {
        self.settle(out);
        if self.waiting.is_empty() {
            return;
        }
        std::mem::swap(&mut self.waiting, &mut self.pending);
        if back_filled(&self.pending) {
            self.resolve(Some(Ok(Vec::new())), out);
        } else if self
            .search
            .submit(self.checks, &self.pending.back().unwrap().image)
        {
            self.checks += 1;
        } else {
            self.resolve(None, out);
        }
    }

    /// Waits for the search of the closed window, if one runs, and releases its frames.
    fn settle(&mut self, out: &mut VecDeque<Box<Frame>>) {
        if self.pending.is_empty() {
            return;
        }
        let done = self.search.wait().map(|(_, r)| r);
        self.resolve(done, out);
    }

    /// Covers, in the closed window, what its search found (`None`: the search could not run) and
    /// what the last check found, and releases its frames into `out`.
    fn resolve(
        &mut self,
        done: Option<Result<Vec<crate::detect::FaceBox>, crate::detect::DetectError>>,
        out: &mut VecDeque<Box<Frame>>,
    ) {
        let Some(back) = self.pending.back_mut() else {
            return;
        };
        let mut found = Vec::new();
        match done {
            Some(Ok(faces)) => {
                for d in faces {
                    if back.whole_frame.is_none() && !handled(back, &d.rect, SMALL_CAUGHT_GROW) {
                        found.push(d.rect);
                        catch(back, d.rect, SMALL_CAUGHT_GROW, "small-face check");
                    }
                }
            }
            Some(Err(e)) => fail(&mut self.pending, &e.to_string()),
            None => fail(&mut self.pending, "its search did not run"),
        }
        // Where the faces may have been in the frames between: each place found, and the path
        // between a face's two places when both checks found it.
        let mut places: Vec<BBox> = self.last.iter().chain(&found).copied().collect();
        for a in &self.last {
            for b in &found {
                if a.grown(2.0).same_place(b) || b.grown(2.0).same_place(a) {
                    places.push(a.union(b));
                }
            }
        }
        let n = self.pending.len();
        for f in self.pending.iter_mut().take(n.saturating_sub(1)) {
            if f.whole_frame.is_some() {
                continue;
            }
            for p in &places {
                if !handled(f, p, SMALL_CAUGHT_GROW) {
                    catch(f, *p, SMALL_CAUGHT_GROW, "small-face check, between checks");
                }
            }
        }
        self.last = found;
        out.extend(self.pending.drain(..));
    }
}

/// Whether the last frame of a window is filled whole already.
fn back_filled(frames: &VecDeque<Box<Frame>>) -> bool {
    frames.back().is_some_and(|f| f.whole_frame.is_some())
}

/// The second look failed: the frames it was to cover are not trusted, and filled.
fn fail(frames: &mut VecDeque<Box<Frame>>, why: &str) {
    if let Some(f) = frames.back() {
        tracing::warn!(
            "frame {}: verifier: small-face check: {why}; the frames since the last check are filled",
            f.index + 1
        );
    }
    for f in frames.iter_mut() {
        f.whole_frame = Some(crate::privacy::Rejection::Invalid);
        obscure_styled(&mut f.image, None, ObscureStyle::Fill);
    }
}

/// Whether fat drew the face detected at `rect` in `f` ([`handles`]), or one fill of the verifier's
/// already covers all that a catch of it (grown by `grow`) would fill. Half of it in an earlier fill
/// is not enough: two places of one face (a check's and the one before's) overlap, and the part of
/// the second outside the first would be left.
fn handled(f: &Frame, rect: &BBox, grow: f64) -> bool {
    let drawn = f
        .faces
        .iter()
        .flat_map(|s| s.touched.iter())
        .any(|t| handles(t, rect));
    drawn || {
        let region = rect
            .grown(grow)
            .clipped(f.image.width, f.image.height)
            .unwrap_or(*rect);
        let area = region.width() * region.height();
        f.caught
            .iter()
            .any(|t| t.intersection_area(&region) >= 0.98 * area)
    }
}

/// Fills a face that fat did not draw, over its detection grown by `grow`, and counts it.
fn catch(f: &mut Frame, rect: BBox, grow: f64, by: &str) {
    if let Some(t) = obscure_styled(&mut f.image, Some(rect.grown(grow)), ObscureStyle::Fill) {
        tracing::debug!(
            "frame {}: verifier ({by}) caught a face at {rect:?}",
            f.index + 1
        );
        f.caught.push(t);
    }
}

/// The offline verify stage: each frame checked ([`VerifyStage::apply`]), then held until its
/// small-face window closes ([`VerifyStage::hold`]).
pub(crate) fn verify_stage(
    rx: Receiver<Box<Frame>>,
    tx: Sender<Box<Frame>>,
    failed: &AtomicBool,
    verify: &mut VerifyStage,
) -> Result<(), PipelineError> {
    let mut out = VecDeque::with_capacity(verify.window() + 1);
    for mut f in rx {
        if failed.load(Ordering::SeqCst) {
            return Ok(());
        }
        let span = super::stage_span(5, f.index);
        f.timings.start(5);
        verify.apply(&mut f);
        f.timings.end(5);
        verify.hold(f, &mut out);
        drop(span);
        for f in out.drain(..) {
            if tx.send(f).is_err() {
                return Ok(());
            }
        }
    }
    verify.finish(&mut out);
    for f in out.drain(..) {
        if tx.send(f).is_err() {
            break;
        }
    }
    Ok(())
}

/// Whether what fat changed (`touched`) accounts for a detection: at least [`HANDLED`] of the
/// detection lies in it, or the detection frames it loosely: centred in the middle half of it and at
/// most twice its size. The second case is a detector that boxes the drawn face with a margin (dlib's
/// HOG boxes a 250-px face as about 370 px at 720p); a face that fat did not draw is centred
/// elsewhere, or is much larger, so it is not excused.
pub(crate) fn handles(touched: &BBox, detection: &BBox) -> bool {
    let area = (detection.width() * detection.height()).max(1e-9);
    if touched.intersection_area(detection) >= HANDLED * area {
        return true;
    }
    let (c, t) = (detection.center(), touched.center());
    (c[0] - t[0]).abs() <= touched.width() / 4.0
        && (c[1] - t[1]).abs() <= touched.height() / 4.0
        && detection.width() <= 2.0 * touched.width()
        && detection.height() <= 2.0 * touched.height()
}

/// The union of boxes, if any.
pub(crate) fn union_of(boxes: &[BBox]) -> Option<BBox> {
    boxes.iter().copied().reduce(|a, b| a.union(&b))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detect::{DetectError, FaceBox};
    use crate::frame::Yuv420;
    use crate::privacy::Decision;

    /// A finder that gives, at its k-th search, the faces of `script[k]` (none past its end), or
    /// fails where `script[k]` is `None`.
    struct Scripted {
        script: Vec<Option<Vec<BBox>>>,
        calls: usize,
    }

    impl FaceFinder for Scripted {
        fn find(&mut self, _: &Yuv420) -> Result<Vec<FaceBox>, DetectError> {
            self.calls += 1;
            match self
                .script
                .get(self.calls - 1)
                .cloned()
                .unwrap_or(Some(vec![]))
            {
                Some(boxes) => Ok(boxes
                    .into_iter()
                    .map(|rect| FaceBox { rect, score: 0.9 })
                    .collect()),
                None => Err(DetectError::Backend {
                    backend: "scripted",
                    message: "no".into(),
                }),
            }
        }
        fn min_face(&self, _: usize, _: usize) -> f64 {
            16.0
        }
        fn name(&self) -> &'static str {
            "scripted"
        }
    }

    fn stage(every: usize, script: Vec<Option<Vec<BBox>>>) -> VerifyStage {
        VerifyStage {
            finder: None,
            every: 1,
            seen: 0,
            small: Some(SmallCheck {
                search: Background::new(Box::new(Scripted { script, calls: 0 })),
                every,
                waiting: VecDeque::new(),
                pending: VecDeque::new(),
                last: Vec::new(),
                checks: 0,
            }),
        }
    }

    fn frame(index: u64, cut: bool) -> Box<Frame> {
        let decoded = crate::video::DecodedFrame {
            index,
            pts: None,
            duration: None,
            image: Yuv420::new(320, 240),
            passthrough: Vec::new(),
        };
        let mut f = Frame::reuse(None, decoded, None);
        for (i, p) in f.image.y.iter_mut().enumerate() {
            *p = ((i % 320 + i / 320) % 200) as u8;
        }
        f.cut = cut;
        f
    }

    /// Runs `frames` through the window; the frames in the order released.
    fn run(v: &mut VerifyStage, frames: impl Iterator<Item = Box<Frame>>) -> VecDeque<Box<Frame>> {
        let mut out = VecDeque::new();
        for f in frames {
            v.hold(f, &mut out);
        }
        v.finish(&mut out);
        out
    }

    /// Whether frame `f` has a face caught over `rect`.
    fn caught_over(f: &Frame, rect: &BBox) -> bool {
        let area = rect.width() * rect.height();
        f.caught
            .iter()
            .any(|c| c.intersection_area(rect) >= 0.99 * area)
    }

    #[test]
    fn a_face_the_small_check_finds_is_covered_in_every_frame_of_its_window_and_the_next() {
        // Every=4, 10 frames: checks on frames 3, 7 and 9 (the end). The face is found by the
        // first and last checks only: the window between is covered from the first check, except
        // the frame the second check looked at and found no face in.
        let face = b(100.0, 80.0, 140.0, 130.0);
        let mut v = stage(4, vec![Some(vec![face]), Some(vec![]), Some(vec![face])]);
        let out = run(&mut v, (0..10).map(|i| frame(i, false)));
        let order: Vec<u64> = out.iter().map(|f| f.index).collect();
        assert_eq!(order, (0..10).collect::<Vec<_>>(), "released in order");
        assert_eq!(v.small_checks(), 3);
        for f in out.iter().filter(|f| f.index != 7) {
            assert!(caught_over(f, &face), "frame {}: {:?}", f.index, f.caught);
            // What is caught is filled flat (the luma was a gradient).
            let y = &f.image.y;
            assert_eq!(y[85 * 320 + 105], y[125 * 320 + 135], "frame {}", f.index);
        }
        assert!(out[7].caught.is_empty());
    }

    #[test]
    fn a_cut_closes_the_window_and_the_face_before_it_is_not_carried_over() {
        let face = b(100.0, 80.0, 140.0, 130.0);
        // Frames 0-2 are one shot (checked on frame 2), 3-6 the next (checked on 6).
        let mut v = stage(5, vec![Some(vec![face]), Some(vec![])]);
        let out = run(&mut v, (0..7).map(|i| frame(i, i == 3)));
        assert_eq!(v.small_checks(), 2);
        for f in &out {
            assert_eq!(
                caught_over(f, &face),
                f.index < 3,
                "frame {}: {:?}",
                f.index,
                f.caught
            );
        }
    }

    #[test]
    fn a_face_fat_drew_is_not_caught_and_a_failed_check_fills_its_window() {
        let face = b(100.0, 80.0, 140.0, 130.0);
        let mut v = stage(3, vec![Some(vec![face]), None]);
        let frames = (0..6).map(|i| {
            let mut f = frame(i, false);
            f.push_face(0, Some(0), Decision::Replace(vec![]));
            f.faces[0].touched.push(face.grown(1.2));
            f
        });
        let out = run(&mut v, frames);
        for f in out.iter().take(3) {
            assert!(
                f.caught.is_empty() && f.whole_frame.is_none(),
                "frame {}",
                f.index
            );
        }
        for f in out.iter().skip(3) {
            assert!(
                f.whole_frame.is_some(),
                "frame {}: the failed check's window",
                f.index
            );
        }
    }

    fn b(x0: f64, y0: f64, x1: f64, y1: f64) -> BBox {
        BBox { x0, y0, x1, y1 }
    }

    #[test]
    fn a_loose_detection_of_the_drawn_face_is_handled_and_a_face_beside_it_is_not() {
        // s05 at 720p: the drawn face 242x262, dlib's detection 366x366 around it (a third of it
        // outside what was changed).
        let drawn = b(522.0, 206.0, 764.0, 468.0);
        assert!(handles(&drawn, &b(464.0, 144.0, 830.0, 510.0)));
        // A detection mostly inside the drawn face.
        assert!(handles(&drawn, &b(540.0, 220.0, 740.0, 450.0)));
        // A face of the same size beside it, overlapping it by a third: its centre is not in it.
        assert!(!handles(&drawn, &b(700.0, 150.0, 1066.0, 516.0)));
        // A face twice as large again, centred on it (a face nearer the camera, behind which the
        // drawn one would be), and one centred near its edge: not excused.
        assert!(!handles(&drawn, &b(343.0, 87.0, 943.0, 587.0).grown(1.05)));
        assert!(!handles(&drawn, &b(300.0, 100.0, 760.0, 460.0)));
        // Disjoint.
        assert!(!handles(&drawn, &b(900.0, 206.0, 1142.0, 468.0)));
    }
}
