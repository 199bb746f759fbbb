//! The safe face of the C++ shim over dlib (`shim.cpp`) for the shape predictor ([`ShapeModel`]).
//! With `src/detect/dlib.rs` (the HOG face detector, which the finders share), this file holds all of
//! `fat`'s `unsafe` for dlib.
//!
//! The shim catches every C++ exception and returns a status with a message, so nothing unwinds
//! across the boundary; here each status becomes a [`TrackError`].

use crate::raster::Gray;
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
                img.data().as_ptr(),
                img.width() as c_long,
                img.height() as c_long,
                img.stride() as c_long,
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

#[cfg(test)]
#[path = "dlib_tests.rs"]
mod tests;
