//! The verify stage: an independent second look at every composited frame before it is encoded
//! (see docs/ARCHITECTURE.md, 'Privacy fails closed': bookkeeping is not proof).
//!
//! A face detector runs on the output frame. A face it finds that fat did not draw or obscure there
//! (less than half of the detection lies in what the composite stage changed for its faces) is a face
//! that would reach the output: it is filled flat and counted (`verifier_caught`). The detector is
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
            let area = (d.rect.width() * d.rect.height()).max(1e-9);
            let handled: f64 = f
                .faces
                .iter()
                .flat_map(|s| s.touched.iter())
                .chain(f.caught.iter())
                .map(|t| t.intersection_area(&d.rect))
                .fold(0.0, f64::max);
            if handled >= HANDLED * area {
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

/// The union of boxes, if any.
pub(crate) fn union_of(boxes: &[BBox]) -> Option<BBox> {
    boxes.iter().copied().reduce(|a, b| a.union(&b))
}
