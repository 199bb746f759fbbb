//! dlib's HOG frontal face detector ([`FaceDetector`]), the safe face of its part of the C++ shim
//! (`src/track/shim.cpp`). With `src/track/dlib.rs` (the shape predictor), this file holds all of
//! `fat`'s `unsafe` for dlib.
//!
//! It lives with the finders because both users are detection: the HOG finder ([`super::Hog`])
//! searches whole frames with it, and the tracker (`track/`) searches downscaled frames and the
//! crops around a tracked face. The shim catches every C++ exception and returns a status with a
//! message, so nothing unwinds across the boundary; here each status becomes a [`DlibError`].

use std::ffi::{c_char, c_int, c_long};
use std::ptr::NonNull;

use crate::geometry::BBox;
use crate::raster::Gray;
use crate::shim_status::{message, ERR_LEN, FAT_OK};

/// dlib's detector failed: its message. Displayed as the tracker's `TrackError::Dlib` always was,
/// which it converts into.
#[derive(Debug, thiserror::Error)]
#[error("tracker: dlib: {message}")]
pub struct DlibError {
    pub message: String,
}

#[repr(C)]
struct RawFaceDetector {
    _opaque: [u8; 0],
}

extern "C" {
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
    pub fn new() -> Result<FaceDetector, DlibError> {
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
            _ => Err(DlibError {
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
    ) -> Result<Vec<Detection>, DlibError> {
        let mut count = 0usize;
        let mut err = [0u8; ERR_LEN];
        // SAFETY: `img` was checked by `Gray::new`; `found` has room for `found.len()` rectangles,
        // `count` for a `usize`, `err` for `ERR_LEN` bytes; the detector is live and exclusively
        // borrowed for the call.
        let status = unsafe {
            fat_face_detector_detect(
                self.raw.as_ptr(),
                img.data().as_ptr(),
                img.width() as c_long,
                img.height() as c_long,
                img.stride() as c_long,
                adjust_threshold,
                self.found.as_mut_ptr(),
                self.found.len(),
                &mut count,
                err.as_mut_ptr().cast(),
                ERR_LEN,
            )
        };
        if status != FAT_OK {
            return Err(DlibError {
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
