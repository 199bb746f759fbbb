//! The template: the mean neutral shape in a fixed frame about `size` pixels across, the mask of the
//! pixels inside the face, and the precomputed per-pixel triangle and barycentric coordinates.
//!
//! Pixel convention used throughout `appearance` and `composite`: pixel (x, y) of an image has its
//! centre at the point (x, y), the convention of OpenCV and of the trackers whose landmarks we read.

use crate::geometry::Mesh;
use crate::Point;

use super::raster::{for_each_span, Clip};
use super::AppearanceError;

/// A single-channel float image (row-major, tightly packed).
#[derive(Debug, Clone, PartialEq)]
pub struct GrayF32 {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

impl GrayF32 {
    /// A zero image.
    pub fn new(width: usize, height: usize) -> GrayF32 {
        GrayF32 {
            width,
            height,
            data: vec![0.0; width * height],
        }
    }

    /// Resizes to `width × height` (reusing the allocation) and fills with `value`.
    pub fn reset(&mut self, width: usize, height: usize, value: f32) {
        self.width = width;
        self.height = height;
        self.data.clear();
        self.data.resize(width * height, value);
    }

    /// Bilinear sample at (x, y), coordinates clamped to the image (border pixels extend outwards).
    /// An empty image samples as 0.
    #[inline]
    pub fn sample(&self, x: f32, y: f32) -> f32 {
        bilinear(&self.data, self.width, self.height, x, y)
    }

    /// Half-size image, each pixel the mean of a 2×2 block (odd sizes: the last row/column is
    /// repeated). The new pixel (x, y) sits at the point (2x + 0.5, 2y + 0.5) of this image.
    pub fn downsample2(&self) -> GrayF32 {
        let (w, h) = (self.width.div_ceil(2), self.height.div_ceil(2));
        let mut out = GrayF32::new(w, h);
        if self.width == 0 || self.height == 0 {
            return out;
        }
        for y in 0..h {
            let (r0, r1) = (2 * y, (2 * y + 1).min(self.height - 1));
            for x in 0..w {
                let (c0, c1) = (2 * x, (2 * x + 1).min(self.width - 1));
                let s = self.data[r0 * self.width + c0]
                    + self.data[r0 * self.width + c1]
                    + self.data[r1 * self.width + c0]
                    + self.data[r1 * self.width + c1];
                out.data[y * w + x] = 0.25 * s;
            }
        }
        out
    }

    /// The sub-image `[x0, x0 + w) × [y0, y0 + h)`, clipped to this image.
    pub fn crop(&self, x0: usize, y0: usize, w: usize, h: usize) -> GrayF32 {
        let x0 = x0.min(self.width);
        let y0 = y0.min(self.height);
        let w = w.min(self.width - x0);
        let h = h.min(self.height - y0);
        let mut out = GrayF32::new(w, h);
        for y in 0..h {
            let src = (y0 + y) * self.width + x0;
            out.data[y * w..(y + 1) * w].copy_from_slice(&self.data[src..src + w]);
        }
        out
    }
}

/// Bilinear sample of a plane (u8 or f32 samples) with clamped coordinates (0 for an empty plane).
#[inline(always)]
pub(crate) fn bilinear<T: Copy + Into<f32>>(p: &[T], w: usize, h: usize, x: f32, y: f32) -> f32 {
    if w == 0 || h == 0 {
        return 0.0;
    }
    let xc = x.clamp(0.0, (w - 1) as f32);
    let yc = y.clamp(0.0, (h - 1) as f32);
    // NaN survives clamp and casts to 0: a defined (if meaningless) sample, never a panic.
    let x0 = xc as i32 as usize;
    let y0 = yc as i32 as usize;
    let x1 = (x0 + 1).min(w - 1);
    let y1 = (y0 + 1).min(h - 1);
    let fx = xc - x0 as f32;
    let fy = yc - y0 as f32;
    let (r0, r1) = (y0 * w, y1 * w);
    let at = |i: usize| -> f32 { p[i].into() };
    let top = at(r0 + x0) + fx * (at(r0 + x1) - at(r0 + x0));
    let bot = at(r1 + x0) + fx * (at(r1 + x1) - at(r1 + x0));
    top + fy * (bot - top)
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

/// Upper bound on the template size: the regression is d×k, so anything beyond this is a mistake.
const MAX_SIZE: usize = 4096;

impl Template {
    /// Builds the template from a mean shape (any frame; it is scaled so the face is `size` px across
    /// with a margin) and the mesh.
    ///
    /// A size outside 8..=4096, a mesh that refers past the shape's points, or a degenerate or
    /// non-finite shape is an error: an empty template would only fail later, far from the cause.
    pub fn new(
        mean_shape: &[Point],
        mesh: &Mesh,
        size: usize,
    ) -> Result<Template, AppearanceError> {
        if !(8..=MAX_SIZE).contains(&size) {
            return Err(AppearanceError::TemplateSize {
                size,
                max: MAX_SIZE,
            });
        }
        if mesh.triangles.len() > u16::MAX as usize {
            return Err(AppearanceError::Mesh(format!(
                "{} triangles, at most 65535",
                mesh.triangles.len()
            )));
        }
        if let Some(t) = mesh
            .triangles
            .iter()
            .find(|t| t.iter().any(|&i| i >= mean_shape.len()))
        {
            return Err(AppearanceError::Mesh(format!(
                "triangle {t:?} refers past the {} points of the mean shape",
                mean_shape.len()
            )));
        }
        let bb = crate::geometry::BBox::of(mean_shape)
            .ok_or_else(|| AppearanceError::Shape("mean shape is empty or not finite".into()))?;
        let extent = bb.width().max(bb.height());
        if extent.is_nan() || extent <= 1e-9 {
            return Err(AppearanceError::Shape(format!(
                "mean shape has extent {extent}"
            )));
        }
        // A margin keeps the bilinear footprint of the hull pixels inside the template image.
        let margin = (size as f64 * 0.04).ceil().max(2.0);
        let scale = size as f64 / extent;
        let shape: Vec<Point> = mean_shape
            .iter()
            .map(|p| {
                [
                    (p[0] - bb.x0) * scale + margin,
                    (p[1] - bb.y0) * scale + margin,
                ]
            })
            .collect();
        let width = (bb.width() * scale + 2.0 * margin).ceil() as usize + 1;
        let height = (bb.height() * scale + 2.0 * margin).ceil() as usize + 1;

        // Rasterize with the shared fill rule so that each pixel centre belongs to one triangle.
        let mut owner = vec![u32::MAX; width * height];
        let clip = Clip {
            x0: 0,
            y0: 0,
            x1: width as i64,
            y1: height as i64,
        };
        for (j, t) in mesh.triangles.iter().enumerate() {
            let v = [shape[t[0]], shape[t[1]], shape[t[2]]];
            for_each_span(v, clip, 1, |y, xs, xe| {
                for x in xs..xe {
                    owner[y * width + x] = j as u32;
                }
            });
        }
        let mut pixels = Vec::new();
        let mut tri = Vec::new();
        let mut bary = Vec::new();
        for (i, &j) in owner.iter().enumerate() {
            if j == u32::MAX {
                continue;
            }
            let t = mesh.triangles[j as usize];
            let Some(b) = barycentric(
                [shape[t[0]], shape[t[1]], shape[t[2]]],
                [(i % width) as f64, (i / width) as f64],
            ) else {
                continue;
            };
            pixels.push(i as u32);
            tri.push(j as u16);
            bary.push([b[0] as f32, b[1] as f32, b[2] as f32]);
        }
        Ok(Template {
            width,
            height,
            shape,
            mesh: mesh.clone(),
            pixels,
            tri,
            bary,
        })
    }

    /// The number of masked pixels (d for a luminance model).
    pub fn d(&self) -> usize {
        self.pixels.len()
    }

    /// Warps a single-channel image whose face has landmarks `shape` onto the template (bilinear;
    /// `out` has `d()` values in the order of `pixels`).
    ///
    /// When the face in `img` is more than about 1.5× the template's size, the face's box is
    /// box-filtered down by powers of two first (a pyramid level), so that the template samples a
    /// low-passed image instead of aliasing (see docs/ARCHITECTURE.md, 'Appearance on the
    /// template'); that path allocates. A shape that does not fit the mesh or is not finite gives
    /// zeros.
    pub fn warp_from(&self, img: &GrayF32, shape: &[Point], out: &mut [f32]) {
        let n = out.len().min(self.d());
        out.fill(0.0);
        let max_index = self
            .mesh
            .triangles
            .iter()
            .flatten()
            .copied()
            .max()
            .unwrap_or(0);
        if shape.len() <= max_index || img.width == 0 || img.height == 0 {
            return;
        }
        let Some(bb) = crate::geometry::BBox::of(shape) else {
            return;
        };
        let tb = crate::geometry::BBox::of(&self.shape).unwrap_or(bb);
        let ratio = bb.width().max(bb.height()) / tb.width().max(tb.height()).max(1e-9);
        let mut level = 0u32;
        while ratio / f64::from(1u32 << level) > 1.5 && level < 16 {
            level += 1;
        }

        let mut local;
        let (src, ox, oy, s) = if level == 0 {
            (img, 0.0, 0.0, 1.0)
        } else {
            // Only the face's box (with room for the filter footprint) is reduced.
            let pad = f64::from(2u32 << level);
            let x0 = (bb.x0 - pad).floor().clamp(0.0, img.width as f64) as usize & !1;
            let y0 = (bb.y0 - pad).floor().clamp(0.0, img.height as f64) as usize & !1;
            let x1 = (bb.x1 + pad).ceil().clamp(0.0, img.width as f64) as usize;
            let y1 = (bb.y1 + pad).ceil().clamp(0.0, img.height as f64) as usize;
            local = img.crop(x0, y0, x1.saturating_sub(x0), y1.saturating_sub(y0));
            for _ in 0..level {
                local = local.downsample2();
            }
            (&local, x0 as f64, y0 as f64, f64::from(1u32 << level))
        };
        // Level-L pixel x sits at the point s·x + (s − 1)/2 of the original image.
        let to_level = |p: Point| {
            [
                ((p[0] - ox) - (s - 1.0) / 2.0) / s,
                ((p[1] - oy) - (s - 1.0) / 2.0) / s,
            ]
        };
        // The barycentric combination of the image-space vertices is the triangle's affine map
        // template → image, applied to the pixel.
        for ((o, &j), b) in out[..n].iter_mut().zip(&self.tri).zip(&self.bary) {
            let t = self.mesh.triangles[j as usize];
            let (p0, p1, p2) = (
                to_level(shape[t[0]]),
                to_level(shape[t[1]]),
                to_level(shape[t[2]]),
            );
            let x = b[0] as f64 * p0[0] + b[1] as f64 * p1[0] + b[2] as f64 * p2[0];
            let y = b[0] as f64 * p0[1] + b[1] as f64 * p1[1] + b[2] as f64 * p2[1];
            *o = src.sample(x as f32, y as f32);
        }
    }

    /// Lays `d()` values out as a full template image (zero outside the mask).
    pub fn to_image(&self, values: &[f32], out: &mut GrayF32) {
        if out.width != self.width
            || out.height != self.height
            || out.data.len() != self.width * self.height
        {
            out.reset(self.width, self.height, 0.0);
        } else {
            out.data.fill(0.0);
        }
        for (&p, &v) in self.pixels.iter().zip(values) {
            out.data[p as usize] = v;
        }
    }
}

/// Barycentric coordinates of `p` in triangle `v` (None for a degenerate triangle).
pub(crate) fn barycentric(v: [Point; 3], p: Point) -> Option<[f64; 3]> {
    let (e1, e2) = (
        [v[1][0] - v[0][0], v[1][1] - v[0][1]],
        [v[2][0] - v[0][0], v[2][1] - v[0][1]],
    );
    let det = e1[0] * e2[1] - e1[1] * e2[0];
    if det.abs() < 1e-12 {
        return None;
    }
    let (dx, dy) = (p[0] - v[0][0], p[1] - v[0][1]);
    let b1 = (dx * e2[1] - dy * e2[0]) / det;
    let b2 = (e1[0] * dy - e1[1] * dx) / det;
    Some([1.0 - b1 - b2, b1, b2])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::appearance::testutil::{delaunay, synthetic_face};

    fn pattern(x: f64, y: f64) -> f32 {
        (0.5 + 0.3 * (x * 0.21).sin() * (y * 0.17).cos() + 0.002 * x) as f32
    }

    #[test]
    fn template_masks_the_hull_once_and_fits_the_size() {
        let shape = synthetic_face([300.0, 200.0], 150.0);
        let mesh = delaunay(&shape);
        let t = Template::new(&shape, &mesh, 100).unwrap();
        let bb = crate::geometry::BBox::of(&t.shape).unwrap();
        assert!((bb.width().max(bb.height()) - 100.0).abs() < 1e-9);
        assert!(
            bb.x0 >= 2.0
                && bb.y0 >= 2.0
                && bb.x1 <= t.width as f64 - 2.0
                && bb.y1 <= t.height as f64 - 2.0
        );
        // Pixel count ≈ hull area (sum of triangle areas), within the boundary's one-pixel band.
        let area: f64 = mesh
            .triangles
            .iter()
            .map(|tr| {
                let [a, b, c] = [t.shape[tr[0]], t.shape[tr[1]], t.shape[tr[2]]];
                ((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])).abs() / 2.0
            })
            .sum();
        assert!(
            (t.d() as f64 - area).abs() < 0.03 * area,
            "d {} area {area}",
            t.d()
        );
        let mut sorted = t.pixels.clone();
        sorted.dedup();
        assert_eq!(sorted.len(), t.d());
        for b in &t.bary {
            assert!(
                b.iter().all(|&c| c > -1e-5 && c < 1.0 + 1e-5)
                    && (b.iter().sum::<f32>() - 1.0).abs() < 1e-5
            );
        }
    }

    #[test]
    fn identity_warp_reproduces_a_template_image() {
        let shape = synthetic_face([0.0, 0.0], 1.0);
        let mesh = delaunay(&shape);
        let t = Template::new(&shape, &mesh, 64).unwrap();
        let mut img = GrayF32::new(t.width, t.height);
        for y in 0..t.height {
            for x in 0..t.width {
                img.data[y * t.width + x] = pattern(x as f64, y as f64);
            }
        }
        let mut out = vec![0.0; t.d()];
        t.warp_from(&img, &t.shape.clone(), &mut out);
        // Sample points are the pixel centres up to f32 rounding of the barycentrics: 1e-4.
        for (i, &p) in t.pixels.iter().enumerate() {
            assert!((out[i] - img.data[p as usize]).abs() < 1e-4);
        }
        let mut back = GrayF32::new(1, 1);
        t.to_image(&out, &mut back);
        assert_eq!((back.width, back.height), (t.width, t.height));
        for (i, &p) in t.pixels.iter().enumerate() {
            assert_eq!(back.data[p as usize], out[i]);
        }
        assert_eq!(
            back.data.iter().filter(|v| **v != 0.0).count(),
            out.iter().filter(|v| **v != 0.0).count()
        );
    }

    #[test]
    fn warping_an_affine_image_recovers_the_pattern() {
        let shape = synthetic_face([0.0, 0.0], 1.0);
        let mesh = delaunay(&shape);
        let t = Template::new(&shape, &mesh, 64).unwrap();
        // Image = pattern(A⁻¹ q): the face sits at A(template shape), A a rotation + 1.3× scale + shift.
        let (c, s, k) = (0.3f64.cos(), 0.3f64.sin(), 1.3);
        let a = |p: Point| {
            [
                k * (c * p[0] - s * p[1]) + 40.0,
                k * (s * p[0] + c * p[1]) + 25.0,
            ]
        };
        let ainv = |q: Point| {
            let (x, y) = ((q[0] - 40.0) / k, (q[1] - 25.0) / k);
            [c * x + s * y, -s * x + c * y]
        };
        let mut img = GrayF32::new(200, 200);
        for y in 0..200 {
            for x in 0..200 {
                let p = ainv([x as f64, y as f64]);
                img.data[y * 200 + x] = pattern(p[0], p[1]);
            }
        }
        let moved: Vec<Point> = t.shape.iter().map(|&p| a(p)).collect();
        let mut out = vec![0.0; t.d()];
        t.warp_from(&img, &moved, &mut out);
        // Bilinear error of this pattern (|∇²| ≤ 0.3·0.21² per px² in template units): below 0.01.
        let mut worst = 0.0f32;
        for (i, &p) in t.pixels.iter().enumerate() {
            let want = pattern((p as usize % t.width) as f64, (p as usize / t.width) as f64);
            worst = worst.max((out[i] - want).abs());
        }
        assert!(worst < 0.01, "worst {worst}");
    }

    #[test]
    fn large_faces_are_low_passed_not_aliased() {
        let shape = synthetic_face([0.0, 0.0], 1.0);
        let mesh = delaunay(&shape);
        let t = Template::new(&shape, &mesh, 32).unwrap();
        // The face 8× larger than the template, on a 1-px checkerboard: a point sampler would see
        // only 0s and 1s; a low-passed one sees ≈ 0.5.
        let moved: Vec<Point> = t
            .shape
            .iter()
            .map(|p| [p[0] * 8.0 + 3.0, p[1] * 8.0 + 5.0])
            .collect();
        let (w, h) = (t.width * 8 + 16, t.height * 8 + 16);
        let mut img = GrayF32::new(w, h);
        for y in 0..h {
            for x in 0..w {
                img.data[y * w + x] = ((x + y) % 2) as f32;
            }
        }
        let mut out = vec![0.0; t.d()];
        t.warp_from(&img, &moved, &mut out);
        assert!(
            out.iter().all(|v| (v - 0.5).abs() < 0.05),
            "{:?}",
            out.iter().fold(0.0f32, |m, v| m.max(*v))
        );
        // And the mean of a smooth image is kept: coordinates of the pyramid are aligned.
        for y in 0..h {
            for x in 0..w {
                img.data[y * w + x] = x as f32;
            }
        }
        t.warp_from(&img, &moved, &mut out);
        for (i, &p) in t.pixels.iter().enumerate() {
            let want = (p as usize % t.width) as f32 * 8.0 + 3.0;
            assert!((out[i] - want).abs() < 0.6, "{} vs {want}", out[i]);
        }
    }

    #[test]
    fn bad_inputs_do_not_panic() {
        let shape = synthetic_face([0.0, 0.0], 1.0);
        let mesh = delaunay(&shape);
        assert!(Template::new(&vec![[1.0, 1.0]; shape.len()], &mesh, 64).is_err());
        assert!(Template::new(&shape[..3], &mesh, 64).is_err());
        assert!(Template::new(&shape, &mesh, 2).is_err());
        let err = Template::new(&vec![[f64::NAN, 0.0]; shape.len()], &mesh, 64).unwrap_err();
        assert!(err.to_string().contains("not finite"), "{err}");
        let t = Template::new(&shape, &mesh, 32).unwrap();
        let mut out = vec![1.0; t.d()];
        t.warp_from(
            &GrayF32::new(10, 10),
            &vec![[f64::NAN, 1.0]; shape.len()],
            &mut out,
        );
        assert!(out.iter().all(|v| *v == 0.0));
        t.warp_from(&GrayF32::new(0, 0), &t.shape.clone(), &mut out);
    }

    /// Moved from `geometry::mesh`'s tests, so that geometry's tests need no appearance.
    #[test]
    fn a_template_on_the_older_mesh_has_the_same_pixels() {
        let shape: Vec<Point> = crate::geometry::reference::neutral_66()
            .iter()
            .map(|p| [p[0] * 300.0, p[1] * 300.0])
            .collect();
        let new = Mesh::from_shape(&shape).unwrap();
        let old = crate::geometry::mesh::old_delaunay(&shape);
        // The template's pixels (what a trained predictor is sized for) are the same on both.
        let t_old = Template::new(&shape, &old, 64).unwrap();
        let t_new = Template::new(&shape, &new, 64).unwrap();
        assert_eq!(t_old.d(), t_new.d());
    }
}
