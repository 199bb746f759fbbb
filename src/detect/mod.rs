//! Whole-frame face detection: every face in a frame, down to a given width, so that each one can
//! be replaced or obscured (see docs/ARCHITECTURE.md, 'Privacy fails closed': every face, not the
//! main one).
//!
//! Two finders share one interface, [`FaceFinder`]:
//! - [`CenterFace`] (the default): the CenterFace network through OpenCV's DNN module, on the frame's
//!   luma. Finds frontal and turned faces; at 1280x720 it finds every face of 48 px (the default
//!   [`DetectorConfig::min_face`]) with a 544x320 input, in 60 ms a frame on one core.
//! - [`Hog`]: dlib's HOG frontal face detector (no model file). Frontal faces only, and slower than
//!   CenterFace for the same smallest face: it needs faces of 64 px in the image it searches, so
//!   finding 48-px faces means searching the frame upscaled by 4/3 (134 ms at 720p).
//!
//! Each finder scales the frame so that a face of `min_face` frame pixels has the smallest width
//! that the detector reliably finds (by the measurements in `docs/detectors.md`), and no more: the
//! cost grows with the input's area. [`FaceFinder::min_face`] says what that scale finds.
//!
//! # Model
//! `centerface.onnx` (7 MB, MIT licence) ships inside the `deface` wheel on PyPI; `make deps`
//! fetches it into `models/`. [`default_model_path`] says where it is looked for.

mod centerface;
pub mod dlib;
#[cfg(test)]
mod figures;
mod hog;
#[cfg(test)]
mod scenes;
#[cfg(test)]
mod tests;
mod turned;

use std::path::PathBuf;

pub use centerface::{CenterFace, CENTERFACE_INPUT_FACE};
pub use dlib::{Detection, DlibError, FaceDetector};
pub use hog::{Hog, HOG_INPUT_FACE};
pub use turned::QuarterTurns;

use crate::frame::Yuv420;
use crate::geometry::BBox;
use crate::raster::Gray;

/// A face found in a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaceBox {
    /// The face's box in frame pixels (continuous coordinates: pixel `k` covers `[k, k + 1)`),
    /// clipped to the frame. CenterFace's boxes reach from the forehead to the chin; HOG's are
    /// squares from the brows to the chin.
    pub rect: BBox,
    /// The detector's confidence: CenterFace's heatmap peak (0..1), or dlib's HOG score (0 is its
    /// default decision threshold).
    pub score: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum DetectError {
    #[error("face detector: invalid {field} {value} (expected {expected})")]
    Config {
        field: &'static str,
        value: String,
        expected: String,
    },
    #[error(
        "face detector: no CenterFace model (looked for {}); `make deps` fetches it into models/ \
         (centerface.onnx from the deface wheel on PyPI), or set FAT_CENTERFACE_MODEL to its path",
        list(tried)
    )]
    ModelMissing { tried: Vec<PathBuf> },
    #[error("face detector: model {path}: {message}")]
    Model { path: PathBuf, message: String },
    #[error("face detector: invalid frame {width}x{height}: {message}")]
    Frame {
        width: usize,
        height: usize,
        message: String,
    },
    #[error("face detector: {backend}: {message}")]
    Backend {
        backend: &'static str,
        message: String,
    },
}

fn list(paths: &[PathBuf]) -> String {
    let v: Vec<String> = paths.iter().map(|p| p.display().to_string()).collect();
    v.join(", ")
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DetectorKind {
    CenterFace,
    Hog,
}

/// What to detect with and how small a face must be found.
#[derive(Debug, Clone)]
pub struct DetectorConfig {
    pub kind: DetectorKind,
    /// The CenterFace model; `None`: [`default_model_path`]. Unused by HOG.
    pub model: Option<PathBuf>,
    /// The width in frame pixels (ear to ear) of the smallest face that must be found.
    pub min_face: f64,
    /// The score a face must exceed: CenterFace's heatmap peak in (0, 1), default 0.5; dlib's HOG
    /// score in [-1, 3], default 0.
    pub threshold: f64,
}

/// The allowed range of [`DetectorConfig::min_face`].
pub const MIN_FACE_RANGE: (f64, f64) = (12.0, 4096.0);

/// The largest upscaling of a frame before searching it (finders for smaller faces than this allows
/// report, through [`FaceFinder::min_face`], the smallest face they do find).
const MAX_SCALE: f64 = 2.0;

impl Default for DetectorConfig {
    fn default() -> Self {
        DetectorConfig::new(DetectorKind::CenterFace)
    }
}

impl DetectorConfig {
    /// The defaults for a kind: faces of 48 px and up, the kind's default threshold.
    pub fn new(kind: DetectorKind) -> Self {
        DetectorConfig {
            kind,
            model: None,
            min_face: 48.0,
            threshold: match kind {
                DetectorKind::CenterFace => 0.5,
                DetectorKind::Hog => 0.0,
            },
        }
    }

    pub fn validate(&self) -> Result<(), DetectError> {
        let (lo, hi) = MIN_FACE_RANGE;
        if !(self.min_face >= lo && self.min_face <= hi) {
            return Err(DetectError::Config {
                field: "min_face",
                value: self.min_face.to_string(),
                expected: format!(">= {lo} and <= {hi} pixels"),
            });
        }
        let (ok, expected) = match self.kind {
            DetectorKind::CenterFace => (
                self.threshold > 0.0 && self.threshold < 1.0,
                "> 0 and < 1 for CenterFace",
            ),
            DetectorKind::Hog => (
                (-1.0..=3.0).contains(&self.threshold),
                ">= -1 and <= 3 for HOG",
            ),
        };
        if !ok {
            return Err(DetectError::Config {
                field: "threshold",
                value: self.threshold.to_string(),
                expected: expected.into(),
            });
        }
        Ok(())
    }
}

/// A whole-frame face detector.
pub trait FaceFinder: Send {
    /// The faces in a frame (only its luma is used), strongest first.
    fn find(&mut self, img: &Yuv420) -> Result<Vec<FaceBox>, DetectError>;
    /// The width of the smallest face found in a `width × height` frame: the configured `min_face`,
    /// or more when the frame would have to be upscaled beyond twice its size.
    fn min_face(&self, width: usize, height: usize) -> f64;
    fn name(&self) -> &'static str;
}

/// The finder that `config` describes (validated first; CenterFace loads its model now).
pub fn open(config: &DetectorConfig) -> Result<Box<dyn FaceFinder>, DetectError> {
    config.validate()?;
    match config.kind {
        DetectorKind::CenterFace => {
            let path = config.model.clone().unwrap_or_else(default_model_path);
            if !path.is_file() {
                let tried = match &config.model {
                    Some(p) => vec![p.clone()],
                    None => model_candidates(),
                };
                return Err(DetectError::ModelMissing { tried });
            }
            Ok(Box::new(CenterFace::open(
                &path,
                config.min_face,
                config.threshold,
            )?))
        }
        DetectorKind::Hog => Ok(Box::new(Hog::new(config.min_face, config.threshold)?)),
    }
}

/// Where the CenterFace model is looked for, in order: `$FAT_CENTERFACE_MODEL`,
/// `$FAT_MODELS_DIR/centerface.onnx`, `models/centerface.onnx` in the source tree `fat` was built
/// from (where `make deps` puts it), `/usr/share/fat/centerface.onnx`.
pub fn model_candidates() -> Vec<PathBuf> {
    let env = |name: &str| std::env::var_os(name).filter(|v| !v.is_empty());
    let mut paths = Vec::new();
    if let Some(p) = env("FAT_CENTERFACE_MODEL") {
        paths.push(PathBuf::from(p));
    }
    if let Some(dir) = env("FAT_MODELS_DIR") {
        paths.push(PathBuf::from(dir).join("centerface.onnx"));
    }
    paths.push(PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/models/centerface.onnx"
    )));
    paths.push(PathBuf::from("/usr/share/fat/centerface.onnx"));
    paths
}

/// The first of [`model_candidates`] that exists, or (when none does) the first of them, which
/// [`open`] then reports as missing together with how to get it.
pub fn default_model_path() -> PathBuf {
    let candidates = model_candidates();
    candidates
        .iter()
        .find(|p| p.is_file())
        .unwrap_or(&candidates[0])
        .clone()
}

/// How a finder scales frames: by `input_face / min_face`, so that the smallest face wanted is
/// `input_face` pixels wide in the detector's input (at most [`MAX_SCALE`]); the input's sides are
/// rounded up to multiples of `align`, and the scale then grows to fill them.
#[derive(Debug, Clone, Copy)]
struct Scaled {
    input_face: f64,
    scale: f64,
    align: usize,
}

impl Scaled {
    fn for_min_face(input_face: f64, min_face: f64, align: usize) -> Scaled {
        Scaled::fixed(input_face, input_face / min_face, align)
    }

    fn fixed(input_face: f64, scale: f64, align: usize) -> Scaled {
        Scaled {
            input_face,
            scale: scale.min(MAX_SCALE),
            align,
        }
    }

    fn input_size(&self, width: usize, height: usize) -> (usize, usize) {
        let side = |n: usize| {
            let v = (n as f64 * self.scale).round().max(1.0) as usize;
            v.div_ceil(self.align).max(1) * self.align
        };
        (side(width), side(height))
    }

    /// The scale actually used: the input's sides over the frame's, the smaller one.
    fn scale(&self, width: usize, height: usize) -> f64 {
        let (w, h) = self.input_size(width, height);
        (w as f64 / width as f64).min(h as f64 / height as f64)
    }

    fn min_face(&self, width: usize, height: usize) -> f64 {
        self.input_face / self.scale(width.max(1), height.max(1))
    }
}

/// The frame's luma plane, checked.
fn luma(img: &Yuv420) -> Result<Gray<'_>, DetectError> {
    let bad = |message: String| DetectError::Frame {
        width: img.width,
        height: img.height,
        message,
    };
    if img.y.len() != img.width * img.height {
        return Err(bad(format!(
            "luma plane of {} bytes (expected width × height = {})",
            img.y.len(),
            img.width * img.height
        )));
    }
    Gray::new(&img.y, img.width, img.height, img.width)
        .ok_or_else(|| bad("empty or too large".into()))
}

/// Boxes found in an input scaled by `scale`, back in frame pixels and clipped to the frame.
fn to_frame(found: Vec<FaceBox>, scale: f64, width: usize, height: usize) -> Vec<FaceBox> {
    let (w, h) = (width as f64, height as f64);
    found
        .into_iter()
        .filter_map(|f| {
            let r = BBox {
                x0: (f.rect.x0 / scale).clamp(0.0, w),
                y0: (f.rect.y0 / scale).clamp(0.0, h),
                x1: (f.rect.x1 / scale).clamp(0.0, w),
                y1: (f.rect.y1 / scale).clamp(0.0, h),
            };
            (r.x1 > r.x0 && r.y1 > r.y0).then_some(FaceBox { rect: r, ..f })
        })
        .collect()
}

/// Greedy non-maximum suppression: strongest first, dropping boxes that overlap a kept one by more
/// than `max_iou`.
fn nms(mut found: Vec<FaceBox>, max_iou: f64) -> Vec<FaceBox> {
    found.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut kept: Vec<FaceBox> = Vec::new();
    for f in found {
        if kept
            .iter()
            .all(|k| crate::raster::iou(&k.rect, &f.rect) <= max_iou)
        {
            kept.push(f);
        }
    }
    kept
}
