//! The verify stage: an independent second look at every composited frame before it is encoded
//! (see docs/ARCHITECTURE.md, 'Privacy fails closed': bookkeeping is not proof).
//!
//! A face detector runs on the output frame. A face it finds that fat did not draw or obscure there
//! (less than half of the detection lies in what the composite stage changed for its faces, and it
//! does not frame a drawn face loosely: [`handles`]) is a face that would reach the output: it is filled flat and counted (`verifier_caught`). The detector is
//! independent of the landmark source (a file, or the tracker whose faces it checks), and runs on a
//! downscaled luma plane: the smallest face it catches is its `min_face`.

use crate::composite::{obscure_styled, ObscureStyle};
use crate::detect::{DetectorConfig, FaceFinder};
use crate::geometry::BBox;

use super::{Frame, PipelineError};

/// The verifier's settings.
#[derive(Debug, Clone)]
pub struct VerifyConfig {
    /// Check every this many frames (1 = every frame, 0 = off).
    pub every: u32,
    pub detector: DetectorConfig,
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
        }
    }
}

/// A detection counts as a face fat handled when this much of its area lies in what fat changed.
const HANDLED: f64 = 0.5;
/// A caught face is filled over its detection grown by this much (detections are tight on the face).
const CAUGHT_GROW: f64 = 1.6;

/// The verify stage of a run.
pub(crate) struct VerifyStage {
    finder: Option<Box<dyn FaceFinder>>,
    every: u64,
    seen: u64,
}

impl VerifyStage {
    pub(crate) fn new(config: &VerifyConfig) -> Result<VerifyStage, PipelineError> {
        let finder = if config.every == 0 {
            None
        } else {
            Some(
                crate::detect::open(&config.detector)
                    .map_err(|e| PipelineError::Config(format!("verifier: {e}")))?,
            )
        };
        Ok(VerifyStage {
            finder,
            every: config.every.max(1) as u64,
            seen: 0,
        })
    }

    pub(crate) fn apply(&mut self, f: &mut Frame) -> Result<(), String> {
        let Some(finder) = &mut self.finder else {
            return Ok(());
        };
        self.seen += 1;
        if f.whole_frame.is_some() || !(self.seen - 1).is_multiple_of(self.every) {
            return Ok(());
        }
        let found = match finder.find(&f.image) {
            Ok(found) => found,
            Err(e) => {
                // The second look failed: do not trust the frame.
                tracing::warn!("frame {}: verifier: {e}; the frame is filled", f.index + 1);
                f.whole_frame = Some(crate::privacy::Rejection::Invalid);
                obscure_styled(&mut f.image, None, ObscureStyle::Fill);
                return Ok(());
            }
        };
        for d in found {
            let mut changed = f
                .faces
                .iter()
                .flat_map(|s| s.touched.iter())
                .chain(f.caught.iter());
            if changed.any(|t| handles(t, &d.rect)) {
                continue;
            }
            let region = d.rect.grown(CAUGHT_GROW);
            if let Some(t) = obscure_styled(&mut f.image, Some(region), ObscureStyle::Fill) {
                tracing::debug!(
                    "frame {}: verifier caught a face at {:?}",
                    f.index + 1,
                    d.rect
                );
                f.caught.push(t);
            }
        }
        Ok(())
    }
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
