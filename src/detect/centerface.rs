//! The CenterFace detector (`centerface.onnx`, MIT, from the `deface` wheel on PyPI) run by OpenCV's
//! DNN module through the C++ shim `centerface.cpp`. All of `fat::detect`'s `unsafe` is in this file.
//!
//! The network is fully convolutional: it takes an RGB image whose sides are multiples of 32 and
//! gives, on a grid a quarter of that size, a face-centre heatmap, the face's log size, the centre's
//! sub-cell offset and five landmarks. Boxes are decoded here as deface decodes them (centre
//! `(cell + offset + 0.5) · 4`, size `exp(scale) · 4`), then overlapping ones are suppressed.
//!
//! [`CenterFace`] feeds it the frame's luma, replicated into the three channels, downscaled so that
//! a face of `min_face` frame pixels is [`CENTERFACE_INPUT_FACE`] pixels wide in the network's
//! input. Grey needs no colour conversion and, from faces of 20 px in the input up, finds every face
//! that colour finds; colour does better only below that (`docs/detectors.md`).

use crate::shim_status::{message, ERR_LEN, FAT_ERR_FORMAT, FAT_ERR_IO, FAT_OK};
use std::ffi::{c_char, c_int, c_long, CString};
use std::path::{Path, PathBuf};
use std::ptr::NonNull;

use super::{nms, DetectError, FaceBox, FaceFinder, Scaled};
use crate::frame::Yuv420;
use crate::geometry::BBox;
use crate::raster::Resampler;

/// The face width (ear to ear, pixels of the network's input) that the input scale is chosen for:
/// by the measurements in `docs/detectors.md`, at threshold 0.5 every face of 19.6 px and up is
/// found (99% of 18.7-px faces, 66% of 15-px ones).
pub const CENTERFACE_INPUT_FACE: f64 = 20.0;

/// Overlap (IoU) above which the weaker of two boxes is dropped (deface's value).
const NMS_IOU: f64 = 0.3;

#[repr(C)]
struct RawCenterFace {
    _opaque: [u8; 0],
}

extern "C" {
    fn fat_centerface_new(
        path: *const c_char,
        out: *mut *mut RawCenterFace,
        err: *mut c_char,
        err_len: usize,
    ) -> c_int;
    fn fat_centerface_free(cf: *mut RawCenterFace);
    #[allow(clippy::too_many_arguments)]
    fn fat_centerface_run(
        cf: *mut RawCenterFace,
        data: *const u8,
        width: c_long,
        height: c_long,
        stride: c_long,
        plane_stride: c_long,
        channels: c_int,
        out: *mut f32,
        cap: usize,
        err: *mut c_char,
        err_len: usize,
    ) -> c_int;
}

/// The loaded network and the buffer its outputs are copied into.
pub(crate) struct Net {
    raw: NonNull<RawCenterFace>,
    maps: Vec<f32>,
}

// SAFETY: the shim's object (the model bytes and a `cv::dnn::Net`) is owned by this value alone and
// has no thread affinity; it is only used through `&mut self`, so moving it to another thread is
// sound. (It is not `Sync`: a forward pass writes into the network's buffers.)
unsafe impl Send for Net {}

impl Net {
    pub(crate) fn load(path: &Path) -> Result<Net, DetectError> {
        let model_err = |message: String| DetectError::Model {
            path: path.to_path_buf(),
            message,
        };
        let c_path = CString::new(path.as_os_str().as_encoded_bytes())
            .map_err(|_| model_err("the path contains a NUL byte".into()))?;
        let mut raw: *mut RawCenterFace = std::ptr::null_mut();
        let mut err = [0u8; ERR_LEN];
        // SAFETY: `c_path` is a NUL-terminated string alive for the call; `raw` and `err` are valid
        // for writes of a pointer and of `ERR_LEN` bytes.
        let status = unsafe {
            fat_centerface_new(c_path.as_ptr(), &mut raw, err.as_mut_ptr().cast(), ERR_LEN)
        };
        match (status, NonNull::new(raw)) {
            (FAT_OK, Some(raw)) => Ok(Net {
                raw,
                maps: Vec::new(),
            }),
            (FAT_ERR_IO, _) => Err(model_err(format!("cannot read: {}", message(&err)))),
            (FAT_ERR_FORMAT, _) => Err(model_err(message(&err))),
            _ => Err(model_err(format!("loading failed: {}", message(&err)))),
        }
    }

    /// Runs the network on `channels` (1: grey, replicated; 3: R, G, B) tight planes of
    /// `width × height` samples (multiples of 32) stored one after the other.
    pub(crate) fn run(
        &mut self,
        planes: &[u8],
        width: usize,
        height: usize,
        channels: usize,
    ) -> Result<Maps<'_>, DetectError> {
        let bad = |message: String| DetectError::Backend {
            backend: "CenterFace (OpenCV DNN)",
            message,
        };
        if width == 0
            || height == 0
            || !width.is_multiple_of(32)
            || !height.is_multiple_of(32)
            || width > 1 << 16
        {
            return Err(bad(format!(
                "input {width}x{height} (expected positive multiples of 32)"
            )));
        }
        if !(channels == 1 || channels == 3) || planes.len() != channels * width * height {
            return Err(bad(format!(
                "{} bytes for {channels} planes of {width}x{height}",
                planes.len()
            )));
        }
        let cells = (width / 4) * (height / 4);
        self.maps.resize(15 * cells, 0.0);
        let mut err = [0u8; ERR_LEN];
        // SAFETY: `planes` holds `channels` planes of `width * height` bytes (checked above), with
        // rows `width` bytes apart and planes `width * height` bytes apart, and outlives the call;
        // `maps` has room for the `15 * cells` floats written and `err` for `ERR_LEN` bytes; the
        // network is live and exclusively borrowed for the call. The sizes fit in `c_long`.
        let status = unsafe {
            fat_centerface_run(
                self.raw.as_ptr(),
                planes.as_ptr(),
                width as c_long,
                height as c_long,
                width as c_long,
                (width * height) as c_long,
                channels as c_int,
                self.maps.as_mut_ptr(),
                self.maps.len(),
                err.as_mut_ptr().cast(),
                ERR_LEN,
            )
        };
        if status != FAT_OK {
            return Err(bad(message(&err)));
        }
        Ok(Maps {
            cols: width / 4,
            rows: height / 4,
            data: &self.maps,
        })
    }
}

impl Drop for Net {
    fn drop(&mut self) {
        // SAFETY: `raw` came from `fat_centerface_new` and is freed once, here.
        unsafe { fat_centerface_free(self.raw.as_ptr()) }
    }
}

/// The network's outputs: 15 maps of `rows × cols` cells (heatmap, log height, log width, offset y,
/// offset x, then 10 landmark channels).
pub(crate) struct Maps<'a> {
    cols: usize,
    rows: usize,
    data: &'a [f32],
}

impl Maps<'_> {
    fn at(&self, channel: usize, row: usize, col: usize) -> f32 {
        self.data[(channel * self.rows + row) * self.cols + col]
    }

    /// The faces whose heatmap peak exceeds `threshold`, in input pixels, overlaps suppressed.
    pub(crate) fn decode(&self, threshold: f64) -> Vec<FaceBox> {
        let mut found = Vec::new();
        for row in 0..self.rows {
            for col in 0..self.cols {
                let score = self.at(0, row, col) as f64;
                if score <= threshold {
                    continue;
                }
                let h = (self.at(1, row, col) as f64).exp() * 4.0;
                let w = (self.at(2, row, col) as f64).exp() * 4.0;
                let cy = (row as f64 + self.at(3, row, col) as f64 + 0.5) * 4.0;
                let cx = (col as f64 + self.at(4, row, col) as f64 + 0.5) * 4.0;
                if !(w.is_finite() && h.is_finite() && cx.is_finite() && cy.is_finite()) {
                    continue;
                }
                let rect = BBox {
                    x0: cx - w / 2.0,
                    y0: cy - h / 2.0,
                    x1: cx + w / 2.0,
                    y1: cy + h / 2.0,
                };
                found.push(FaceBox { rect, score });
            }
        }
        nms(found, NMS_IOU)
    }
}

/// The CenterFace finder on the frame's luma (see the module docs).
pub struct CenterFace {
    net: Net,
    path: PathBuf,
    scaled: Scaled,
    threshold: f64,
    resampler: Resampler,
    input: Vec<u8>,
}

impl std::fmt::Debug for CenterFace {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CenterFace")
            .field("path", &self.path)
            .field("scaled", &self.scaled)
            .field("threshold", &self.threshold)
            .finish_non_exhaustive()
    }
}

impl CenterFace {
    /// Loads the model (about 20 ms). `min_face` and `threshold` as in [`super::DetectorConfig`].
    pub fn open(path: &Path, min_face: f64, threshold: f64) -> Result<CenterFace, DetectError> {
        Ok(CenterFace {
            net: Net::load(path)?,
            path: path.to_path_buf(),
            scaled: Scaled::for_min_face(CENTERFACE_INPUT_FACE, min_face, 32),
            threshold,
            resampler: Resampler::default(),
            input: Vec::new(),
        })
    }

    /// Searches at a fixed scale instead of the one `min_face` asks for (for measurements).
    #[cfg(test)]
    pub(crate) fn with_scale(mut self, scale: f64) -> CenterFace {
        self.scaled = Scaled::fixed(CENTERFACE_INPUT_FACE, scale, 32);
        self
    }

    /// The network's input size for a frame.
    pub fn input_size(&self, width: usize, height: usize) -> (usize, usize) {
        self.scaled.input_size(width, height)
    }
}

impl FaceFinder for CenterFace {
    fn find(&mut self, img: &Yuv420) -> Result<Vec<FaceBox>, DetectError> {
        let gray = super::luma(img)?;
        let (w, h) = self.scaled.input_size(img.width, img.height);
        let s = self.scaled.scale(img.width, img.height);
        // The region maps the input's pixels onto the frame at one scale for both axes; past the
        // frame's right and bottom edges (the rounding up to 32) the edge repeats.
        let region = [0.0, 0.0, w as f64 / s, h as f64 / s];
        self.resampler.resample(gray, region, w, h, &mut self.input);
        let maps = self.net.run(&self.input, w, h, 1)?;
        Ok(super::to_frame(
            maps.decode(self.threshold),
            s,
            img.width,
            img.height,
        ))
    }

    fn min_face(&self, width: usize, height: usize) -> f64 {
        self.scaled.min_face(width, height)
    }

    fn name(&self) -> &'static str {
        "centerface"
    }
}
