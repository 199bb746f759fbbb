//! Whole-frame face detection: every face in a frame, as boxes, for the landmark stage (which faces
//! are there) and the verifier (is any face left that fat did not draw). DESIGN §8.
//!
//! [`FaceFinder`] is the interface; [`open`] builds one from a [`DetectorConfig`]. The HOG finder
//! (dlib's frontal detector, compiled into dlib) searches a copy of the luma plane downscaled so that
//! faces of [`DetectorConfig::min_face`] pixels are about 80 pixels wide, dlib's smallest.

use std::path::PathBuf;

use crate::frame::Yuv420;
use crate::geometry::BBox;
use crate::track::resample::Resampler;
use crate::track::{FaceDetector, Gray};

/// A face found in a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaceBox {
    /// The face's box in frame pixels.
    pub rect: BBox,
    /// The detector's score (higher is surer; each detector has its own scale).
    pub score: f64,
}

/// Errors of the face detectors.
#[derive(Debug, thiserror::Error)]
pub enum DetectError {
    #[error("face detector: {0}")]
    Config(String),
    #[error("face detector: {0}")]
    Backend(String),
}

/// Which detector.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DetectorKind {
    /// CenterFace (an ONNX network) through OpenCV's DNN module.
    CenterFace,
    /// dlib's HOG frontal face detector.
    Hog,
}

/// A detector's settings.
#[derive(Debug, Clone)]
pub struct DetectorConfig {
    pub kind: DetectorKind,
    /// The model file (CenterFace); `None`: [`default_model_path`].
    pub model: Option<PathBuf>,
    /// The smallest face, in frame pixels (its width), that must be found.
    pub min_face: f64,
    /// Detections scoring below this are dropped (the detector's own scale).
    pub threshold: f64,
}

impl DetectorConfig {
    /// Checks each value against its allowed range.
    pub fn validate(&self) -> Result<(), DetectError> {
        if !(self.min_face.is_finite() && (16.0..=4096.0).contains(&self.min_face)) {
            return Err(DetectError::Config(format!(
                "invalid min_face {} (expected 16 ..= 4096 pixels)",
                self.min_face
            )));
        }
        if !self.threshold.is_finite() {
            return Err(DetectError::Config(format!(
                "invalid threshold {}",
                self.threshold
            )));
        }
        Ok(())
    }
}

/// Finds the faces of a frame.
pub trait FaceFinder: Send {
    /// The faces in `img`, in frame pixels.
    fn find(&mut self, img: &Yuv420) -> Result<Vec<FaceBox>, DetectError>;
    /// The smallest face (width in pixels) found in a `width × height` frame.
    fn min_face(&self, width: usize, height: usize) -> f64;
    fn name(&self) -> &'static str;
}

/// The smallest face (width in pixels) that the whole-frame search finds by default.
pub const DEFAULT_MIN_FACE: f64 = 48.0;

/// The score threshold of a detector by default.
pub fn default_threshold(kind: DetectorKind) -> f64 {
    match kind {
        DetectorKind::CenterFace => 0.5,
        DetectorKind::Hog => 0.0,
    }
}

/// The CenterFace model file.
pub fn default_model_path() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/models/centerface.onnx"
    ))
}

/// A finder for `config`.
pub fn open(config: &DetectorConfig) -> Result<Box<dyn FaceFinder>, DetectError> {
    config.validate()?;
    match config.kind {
        DetectorKind::Hog => Ok(Box::new(HogFinder::new(config.min_face, config.threshold)?)),
        DetectorKind::CenterFace => Err(DetectError::Config("CenterFace is not built in".into())),
    }
}

/// dlib's smallest face box, in the searched image.
const HOG_FACE_PX: f64 = 80.0;

/// dlib's HOG detector on the luma plane, downscaled so that `min_face` becomes [`HOG_FACE_PX`].
pub struct HogFinder {
    detector: FaceDetector,
    resampler: Resampler,
    scratch: Vec<u8>,
    min_face: f64,
    threshold: f64,
}

impl HogFinder {
    pub fn new(min_face: f64, threshold: f64) -> Result<HogFinder, DetectError> {
        Ok(HogFinder {
            detector: FaceDetector::new().map_err(|e| DetectError::Backend(e.to_string()))?,
            resampler: Resampler::default(),
            scratch: Vec::new(),
            min_face,
            threshold,
        })
    }
}

impl FaceFinder for HogFinder {
    fn find(&mut self, img: &Yuv420) -> Result<Vec<FaceBox>, DetectError> {
        let (w, h) = (img.width, img.height);
        let gray = Gray::new(&img.y, w, h, w)
            .ok_or_else(|| DetectError::Backend(format!("a {w}x{h} frame with a short Y plane")))?;
        let s = (self.min_face / HOG_FACE_PX).max(1e-3);
        let (dw, dh) = (
            ((w as f64 / s).round() as usize).max(1),
            ((h as f64 / s).round() as usize).max(1),
        );
        let found = if dw == w && dh == h {
            self.detector.detect(gray, self.threshold)
        } else {
            self.resampler.resample(
                gray,
                [0.0, 0.0, w as f64, h as f64],
                dw,
                dh,
                &mut self.scratch,
            );
            let small = Gray::new(&self.scratch, dw, dh, dw)
                .ok_or_else(|| DetectError::Backend("resampled frame".into()))?;
            self.detector.detect(small, self.threshold)
        }
        .map_err(|e| DetectError::Backend(e.to_string()))?;
        let (sx, sy) = (w as f64 / dw as f64, h as f64 / dh as f64);
        Ok(found
            .into_iter()
            .map(|d| FaceBox {
                rect: BBox {
                    x0: (d.rect.x0 + 0.5) * sx - 0.5,
                    y0: (d.rect.y0 + 0.5) * sy - 0.5,
                    x1: (d.rect.x1 + 0.5) * sx - 0.5,
                    y1: (d.rect.y1 + 0.5) * sy - 0.5,
                },
                score: d.score,
            })
            .collect())
    }

    fn min_face(&self, _width: usize, _height: usize) -> f64 {
        self.min_face
    }

    fn name(&self) -> &'static str {
        "hog"
    }
}
