//! The safe face of the C++ shim over dlib (`shim.cpp`): the shape predictor ([`ShapeModel`]) and the
//! HOG frontal face detector ([`FaceDetector`]). All of `fat`'s `unsafe` for dlib is in this file.
//!
//! The shim catches every C++ exception and returns a status with a message, so nothing unwinds
//! across the boundary; here each status becomes a [`TrackError`].

use crate::shim_status::{message, ERR_LEN, FAT_ERR_FORMAT, FAT_ERR_IO, FAT_OK};
use std::ffi::{c_char, c_int, c_long, CString};
use std::path::{Path, PathBuf};
use std::ptr::NonNull;

use super::TrackError;
use crate::geometry::BBox;
use crate::Point;

#[repr(C)]
struct RawShapeModel {
    _opaque: [u8; 0],
}

#[repr(C)]
struct RawFaceDetector {
    _opaque: [u8; 0],
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
struct RawRect {
    left: c_long,
    top: c_long,
    right: c_long,
    bottom: c_long,
    score: f64,
    sub_detector: c_int,
}

extern "C" {
    fn fat_shape_model_load(
        path: *const c_char,
        dlib_reader: c_int,
        out: *mut *mut RawShapeModel,
        err: *mut c_char,
        err_len: usize,
    ) -> c_int;
    fn fat_shape_model_free(model: *mut RawShapeModel);
    fn fat_shape_model_same(a: *const RawShapeModel, b: *const RawShapeModel) -> c_int;
    fn fat_shape_model_parts(model: *const RawShapeModel) -> usize;
    fn fat_shape_model_mean(model: *const RawShapeModel, out: *mut f64, cap: usize) -> usize;
    #[allow(clippy::too_many_arguments)]
    fn fat_shape_model_fit(
        model: *const RawShapeModel,
        data: *const u8,
        width: c_long,
        height: c_long,
        stride: c_long,
        left: c_long,
        top: c_long,
        right: c_long,
        bottom: c_long,
        out: *mut f64,
        cap: usize,
        err: *mut c_char,
        err_len: usize,
    ) -> c_int;
    fn fat_face_detector_new(
        serialized: *const u8,
        len: usize,
        out: *mut *mut RawFaceDetector,
        err: *mut c_char,
        err_len: usize,
    ) -> c_int;
    fn fat_face_detector_free(det: *mut RawFaceDetector);
    fn fat_face_detector_is_dlibs(serialized: *const u8, len: usize) -> c_int;
    #[allow(clippy::too_many_arguments)]
    fn fat_face_detector_detect(
        det: *mut RawFaceDetector,
        data: *const u8,
        width: c_long,
        height: c_long,
        stride: c_long,
        adjust_threshold: f64,
        out: *mut RawRect,
        cap: usize,
        count: *mut usize,
        err: *mut c_char,
        err_len: usize,
    ) -> c_int;
}

/// A borrowed 8-bit grayscale image: `height` rows of `width` samples, `stride` bytes apart.
#[derive(Debug, Clone, Copy)]
pub struct Gray<'a> {
    data: &'a [u8],
    width: usize,
    height: usize,
    stride: usize,
}

impl<'a> Gray<'a> {
    /// `None` when the buffer is too short for the size, or the size is empty or beyond `c_long`.
    pub fn new(data: &'a [u8], width: usize, height: usize, stride: usize) -> Option<Gray<'a>> {
        let limit = c_long::MAX as usize / 4;
        let ok = width > 0
            && height > 0
            && stride >= width
            && width < limit
            && height < limit
            && stride < limit
            && stride
                .checked_mul(height - 1)
                .and_then(|n| n.checked_add(width))
                .is_some_and(|n| n <= data.len());
        ok.then_some(Gray {
            data,
            width,
            height,
            stride,
        })
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }

    pub fn stride(&self) -> usize {
        self.stride
    }

    pub fn data(&self) -> &'a [u8] {
        self.data
    }
}

/// dlib's shape predictor, loaded once and shared (it is immutable once loaded).
pub struct ShapeModel {
    raw: NonNull<RawShapeModel>,
    parts: usize,
    mean: Vec<Point>,
    path: PathBuf,
}

// SAFETY: the predictor is never mutated after loading: `fit` calls only
// `dlib::shape_predictor::operator() const`, which keeps no state between calls (its work buffers are
// locals), so the object may be used from several threads at once and moved between them.
unsafe impl Send for ShapeModel {}
// SAFETY: see above; `&ShapeModel` only reaches const, stateless dlib code.
unsafe impl Sync for ShapeModel {}

impl std::fmt::Debug for ShapeModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ShapeModel")
            .field("path", &self.path)
            .field("parts", &self.parts)
            .finish()
    }
}

impl ShapeModel {
    /// Loads a dlib shape predictor file (`.dat`): the 100 MB 68-point model in about a tenth of a
    /// second, with fat's reader of dlib's format (`src/track/shape_read.h`; dlib's own reader, used
    /// for the format's variants fat's does not know, takes about a second).
    pub fn load(path: &Path) -> Result<ShapeModel, TrackError> {
        ShapeModel::load_with(path, false)
    }

    /// Whether two models hold the same values, bit for bit.
    pub fn same_as(&self, other: &ShapeModel) -> bool {
        // SAFETY: both are live models.
        unsafe { fat_shape_model_same(self.raw.as_ptr(), other.raw.as_ptr()) != 0 }
    }

    /// `load`, with dlib's own reader when `dlib_reader` is set (the reference that fat's reader is
    /// tested against).
    pub fn load_with(path: &Path, dlib_reader: bool) -> Result<ShapeModel, TrackError> {
        if !path.is_file() {
            return Err(TrackError::ModelMissing {
                path: path.to_path_buf(),
            });
        }
        let c_path =
            CString::new(path.as_os_str().as_encoded_bytes()).map_err(|_| TrackError::Model {
                path: path.to_path_buf(),
                message: "the path contains a NUL byte".into(),
            })?;
        let mut raw: *mut RawShapeModel = std::ptr::null_mut();
        let mut err = [0u8; ERR_LEN];
        // SAFETY: `c_path` is a NUL-terminated string alive for the call; `raw` and `err` are valid
        // for writes of a pointer and of `ERR_LEN` bytes.
        let status = unsafe {
            fat_shape_model_load(
                c_path.as_ptr(),
                c_int::from(dlib_reader),
                &mut raw,
                err.as_mut_ptr().cast(),
                ERR_LEN,
            )
        };
        let model_err = |what: &str| TrackError::Model {
            path: path.to_path_buf(),
            message: format!("{what}: {}", message(&err)),
        };
        let raw = match (status, NonNull::new(raw)) {
            (FAT_OK, Some(raw)) => raw,
            (FAT_ERR_IO, _) => return Err(model_err("cannot read")),
            (FAT_ERR_FORMAT, _) => return Err(model_err("not a shape predictor")),
            _ => return Err(model_err("loading failed")),
        };
        // SAFETY: `raw` is a live model that the shim just returned.
        let parts = unsafe { fat_shape_model_parts(raw.as_ptr()) };
        let mut flat = vec![0.0f64; 2 * parts];
        // SAFETY: `flat` has room for the `2 * parts` values asked for.
        let n = unsafe { fat_shape_model_mean(raw.as_ptr(), flat.as_mut_ptr(), flat.len()) };
        let model = ShapeModel {
            raw,
            parts,
            mean: flat[..n].chunks_exact(2).map(|c| [c[0], c[1]]).collect(),
            path: path.to_path_buf(),
        };
        if model.parts != 68 || model.mean.len() != 68 {
            return Err(TrackError::Model {
                path: path.to_path_buf(),
                message: format!(
                    "a {}-point predictor, expected the 68-point (iBUG 300-W) one",
                    model.parts
                ),
            });
        }
        Ok(model)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The predictor's starting shape (its training set's mean, 68 points) in the coordinates of the
    /// unit square onto which a face rectangle is mapped: `(0, 0)` is the rectangle's top-left corner
    /// and `(1, 1)` its bottom-right one.
    pub fn mean_shape(&self) -> &[Point] {
        &self.mean
    }

    /// The 68 landmarks of the face in `rect` (dlib's convention: corner pixels inclusive, so
    /// `rect.x1 - rect.x0` is its side; it may extend past the image). The corners are rounded to
    /// whole pixels, as dlib's rectangles are.
    pub fn fit(&self, img: Gray<'_>, rect: &BBox) -> Result<Vec<Point>, TrackError> {
        let round = |v: f64| -> Result<c_long, TrackError> {
            let r = v.round();
            if r.is_finite() && r.abs() < (c_long::MAX / 4) as f64 {
                Ok(r as c_long)
            } else {
                Err(TrackError::Dlib {
                    message: format!("face rectangle {rect:?} out of range"),
                })
            }
        };
        let (l, t, r, b) = (
            round(rect.x0)?,
            round(rect.y0)?,
            round(rect.x1)?,
            round(rect.y1)?,
        );
        let mut flat = [0.0f64; 136];
        let mut err = [0u8; ERR_LEN];
        // SAFETY: `img` was checked by `Gray::new` (its buffer holds `stride * (height - 1) + width`
        // bytes and outlives the call); `flat` has room for 136 values and `err` for `ERR_LEN` bytes;
        // the model is live for `&self`.
        let status = unsafe {
            fat_shape_model_fit(
                self.raw.as_ptr(),
                img.data.as_ptr(),
                img.width as c_long,
                img.height as c_long,
                img.stride as c_long,
                l,
                t,
                r,
                b,
                flat.as_mut_ptr(),
                flat.len(),
                err.as_mut_ptr().cast(),
                ERR_LEN,
            )
        };
        if status != FAT_OK {
            return Err(TrackError::Dlib {
                message: format!("shape predictor: {}", message(&err)),
            });
        }
        Ok(flat.chunks_exact(2).map(|c| [c[0], c[1]]).collect())
    }
}

impl Drop for ShapeModel {
    fn drop(&mut self) {
        // SAFETY: `raw` came from `fat_shape_model_load` and is freed once, here.
        unsafe { fat_shape_model_free(self.raw.as_ptr()) }
    }
}

/// A face found by the detector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    /// dlib's rectangle (corner pixels inclusive: `x1 - x0` is the side), in the detector's image.
    pub rect: BBox,
    /// The detector's score (0 is its default decision threshold; good frontal faces score 1 to 3).
    pub score: f64,
    /// Which of dlib's five HOG filters fired (0 frontal, 1 and 2 turned left/right, 3 and 4 tilted).
    pub sub_detector: i32,
}

/// dlib's HOG frontal face detector (built into dlib: no file). Finds faces of about 80×80 pixels and
/// up, roughly frontal (up to about 45° of yaw).
pub struct FaceDetector {
    raw: NonNull<RawFaceDetector>,
    found: Vec<RawRect>,
}

// SAFETY: the detector is owned by this value alone and holds no thread-affine state; it is only used
// through `&mut self`, so moving it to another thread is sound. (It is not `Sync`: detection writes
// into the detector's scratch buffers.)
unsafe impl Send for FaceDetector {}

impl std::fmt::Debug for FaceDetector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FaceDetector").finish_non_exhaustive()
    }
}

impl FaceDetector {
    /// The detector. The first one of the process reads the embedded copy (`DETECTOR`, a
    /// millisecond); the next ones copy it.
    pub fn new() -> Result<FaceDetector, TrackError> {
        let mut raw: *mut RawFaceDetector = std::ptr::null_mut();
        let mut err = [0u8; ERR_LEN];
        // SAFETY: `DETECTOR` is valid for reads of its length; `raw` and `err` are valid for writes
        // of a pointer and of `ERR_LEN` bytes.
        let status = unsafe {
            fat_face_detector_new(
                DETECTOR.as_ptr(),
                DETECTOR.len(),
                &mut raw,
                err.as_mut_ptr().cast(),
                ERR_LEN,
            )
        };
        match (status, NonNull::new(raw)) {
            (FAT_OK, Some(raw)) => Ok(FaceDetector {
                raw,
                found: vec![RawRect::default(); 16],
            }),
            _ => Err(TrackError::Dlib {
                message: format!("face detector: {}", message(&err)),
            }),
        }
    }

    /// The faces in `img` scoring above `adjust_threshold` (0 is dlib's default; negative values also
    /// return weaker candidates), strongest first, at most 16.
    pub fn detect(
        &mut self,
        img: Gray<'_>,
        adjust_threshold: f64,
    ) -> Result<Vec<Detection>, TrackError> {
        let mut count = 0usize;
        let mut err = [0u8; ERR_LEN];
        // SAFETY: `img` was checked by `Gray::new`; `found` has room for `found.len()` rectangles,
        // `count` for a `usize`, `err` for `ERR_LEN` bytes; the detector is live and exclusively
        // borrowed for the call.
        let status = unsafe {
            fat_face_detector_detect(
                self.raw.as_ptr(),
                img.data.as_ptr(),
                img.width as c_long,
                img.height as c_long,
                img.stride as c_long,
                adjust_threshold,
                self.found.as_mut_ptr(),
                self.found.len(),
                &mut count,
                err.as_mut_ptr().cast(),
                ERR_LEN,
            )
        };
        if status != FAT_OK {
            return Err(TrackError::Dlib {
                message: format!("face detector: {}", message(&err)),
            });
        }
        Ok(self.found[..count.min(self.found.len())]
            .iter()
            .map(|r| Detection {
                rect: BBox {
                    x0: r.left as f64,
                    y0: r.top as f64,
                    x1: r.right as f64,
                    y1: r.bottom as f64,
                },
                score: r.score,
                sub_detector: r.sub_detector,
            })
            .collect())
    }
}

impl Drop for FaceDetector {
    fn drop(&mut self) {
        // SAFETY: `raw` came from `fat_face_detector_new` and is freed once, here.
        unsafe { fat_face_detector_free(self.raw.as_ptr()) }
    }
}

/// dlib's HOG face detector, serialized without compression at build time (build.rs,
/// `serialized_detector`); empty when that could not be done, and the shim then decompresses dlib's
/// own copy (most of a second in every process).
const DETECTOR: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/frontal_face_detector.dat"));

/// Whether the embedded detector is dlib's own, serialized alike (`None`: none is embedded, or it
/// cannot be read).
pub fn embedded_detector_is_dlibs() -> Option<bool> {
    if DETECTOR.is_empty() {
        return None;
    }
    // SAFETY: `DETECTOR` is valid for reads of its length.
    match unsafe { fat_face_detector_is_dlibs(DETECTOR.as_ptr(), DETECTOR.len()) } {
        1 => Some(true),
        0 => Some(false),
        _ => None,
    }
}

#[cfg(test)]
#[path = "dlib_tests.rs"]
mod tests;
