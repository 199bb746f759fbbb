//! The template: the mean neutral shape in a fixed frame about `size` pixels across, the mask of the
//! pixels inside the face, and the precomputed per-pixel triangle and barycentric coordinates.

use crate::geometry::Mesh;
use crate::Point;

/// A single-channel float image (row-major, tightly packed).
#[derive(Debug, Clone, PartialEq)]
pub struct GrayF32 {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

/// The common template onto which every face's appearance is warped.
#[derive(Debug, Clone)]
pub struct Template {
    pub width: usize,
    pub height: usize,
    /// The mean shape in template pixel coordinates.
    pub shape: Vec<Point>,
    pub mesh: Mesh,
    /// Row-major indices (y·width + x) of the masked pixels; `d = pixels.len()` (× channels).
    pub pixels: Vec<u32>,
    /// For each masked pixel, its triangle and barycentric coordinates on `shape`.
    pub tri: Vec<u16>,
    pub bary: Vec<[f32; 3]>,
}

impl Template {
    /// Builds the template from a mean shape (any frame; it is scaled so the face is `size` px across
    /// with a margin) and the mesh.
    pub fn new(mean_shape: &[Point], mesh: &Mesh, size: usize) -> Template {
        let _ = (mean_shape, mesh, size);
        unimplemented!("appearance helper")
    }

    /// The number of masked pixels (d for a luminance model).
    pub fn d(&self) -> usize {
        self.pixels.len()
    }

    /// Warps a single-channel image whose face has landmarks `shape` onto the template (bilinear;
    /// `out` has `d()` values in the order of `pixels`).
    pub fn warp_from(&self, img: &GrayF32, shape: &[Point], out: &mut [f32]) {
        let _ = (img, shape, out);
        unimplemented!("appearance helper")
    }

    /// Lays `d()` values out as a full template image (zero outside the mask).
    pub fn to_image(&self, values: &[f32], out: &mut GrayF32) {
        let _ = (values, out);
        unimplemented!("appearance helper")
    }
}
