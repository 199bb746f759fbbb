//! The fallback finder: dlib's HOG frontal face detector (`dlib.rs`'s [`FaceDetector`], compiled into dlib,
//! no model file) on the frame's luma, resampled so that a face of `min_face` frame pixels is
//! [`HOG_INPUT_FACE`] pixels wide in the image searched.
//!
//! dlib's sliding window is 80x80 pixels (its face box, brows to chin, is some 70 of them, the face
//! about 60 ear to ear); smaller faces are not found at all, so small faces need an upscaled frame
//! (4/3 for 48-px faces at any frame size), which makes HOG slower than CenterFace for the same
//! smallest face, and it finds frontal faces only (`docs/detectors.md`).

use super::FaceDetector;
use super::{DetectError, FaceBox, FaceFinder, Scaled};
use crate::frame::Yuv420;
use crate::geometry::BBox;
use crate::raster::Gray;
use crate::raster::Resampler;

/// The face width (ear to ear, pixels of the searched image) that the search scale is chosen for:
/// by the measurements in `docs/detectors.md`, every face of 60 px and up is found (99% of 56-px
/// faces, half of 48-px ones).
pub const HOG_INPUT_FACE: f64 = 64.0;

pub struct Hog {
    detector: FaceDetector,
    scaled: Scaled,
    threshold: f64,
    resampler: Resampler,
    input: Vec<u8>,
}

impl std::fmt::Debug for Hog {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Hog")
            .field("scaled", &self.scaled)
            .field("threshold", &self.threshold)
            .finish_non_exhaustive()
    }
}

impl Hog {
    /// `min_face` and `threshold` as in [`super::DetectorConfig`]. The first detector of a process
    /// takes about half a second to build.
    pub fn new(min_face: f64, threshold: f64) -> Result<Hog, DetectError> {
        let detector = FaceDetector::new().map_err(|e| DetectError::Backend {
            backend: "dlib HOG",
            message: e.to_string(),
        })?;
        Ok(Hog {
            detector,
            scaled: Scaled::for_min_face(HOG_INPUT_FACE, min_face, 1),
            threshold,
            resampler: Resampler::default(),
            input: Vec::new(),
        })
    }

    /// Searches at a fixed scale instead of the one `min_face` asks for (for measurements).
    #[cfg(test)]
    pub(crate) fn with_scale(mut self, scale: f64) -> Hog {
        self.scaled = Scaled::fixed(HOG_INPUT_FACE, scale, 1);
        self
    }

    /// The size of the image searched for a frame.
    pub fn input_size(&self, width: usize, height: usize) -> (usize, usize) {
        self.scaled.input_size(width, height)
    }
}

impl FaceFinder for Hog {
    fn find(&mut self, img: &Yuv420) -> Result<Vec<FaceBox>, DetectError> {
        let gray = super::luma(img)?;
        let (w, h) = self.scaled.input_size(img.width, img.height);
        let s = self.scaled.scale(img.width, img.height);
        let searched = if (w, h) == (img.width, img.height) {
            gray
        } else {
            let region = [0.0, 0.0, w as f64 / s, h as f64 / s];
            self.resampler.resample(gray, region, w, h, &mut self.input);
            Gray::new(&self.input, w, h, w).expect("the resampler fills w × h")
        };
        let found = self
            .detector
            .detect(searched, self.threshold)
            .map_err(|e| DetectError::Backend {
                backend: "dlib HOG",
                message: e.to_string(),
            })?;
        // dlib's corners are inclusive pixels: the box covers [left, right + 1).
        let boxes = found
            .iter()
            .map(|d| FaceBox {
                rect: BBox {
                    x0: d.rect.x0,
                    y0: d.rect.y0,
                    x1: d.rect.x1 + 1.0,
                    y1: d.rect.y1 + 1.0,
                },
                score: d.score,
            })
            .collect();
        Ok(super::to_frame(boxes, s, img.width, img.height))
    }

    fn min_face(&self, width: usize, height: usize) -> f64 {
        self.scaled.min_face(width, height)
    }

    fn name(&self) -> &'static str {
        "hog"
    }
}
