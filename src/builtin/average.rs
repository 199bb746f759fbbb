//! Face averages ("composite faces", the method of the lab that made the London set): the
//! contributors' 68 landmarks are brought to one frame by similarities and averaged into one shape;
//! each contributor's photo is warped piecewise-affinely onto that shape; the warped pixels are
//! averaged.
//!
//! Why this shape of the computation: an average of unaligned photos is a blur, and an average of
//! photos aligned only by a similarity is a face with eight mouths. Warping every photo onto the
//! *average shape* puts every feature of every contributor at the same pixels, so the pixel mean is
//! a face again: a typical face of the group, sharp where the contributors agree (eyes, brows, lips),
//! smooth where they do not (skin texture, hair). The shape is a generalized Procrustes mean (each
//! shape fitted to the current mean by [`Similarity::fit`], the mean re-placed in the frame, a few
//! rounds), so the head's position, size and roll in each photo do not enter the shape.
//!
//! The warp covers the whole frame, not only the face: a few border points of the frame are added to
//! the 68 landmarks (each contributor's border points are the frame's border mapped back into its
//! photo by its similarity), and the Delaunay triangulation (spade) of the 68 + border points of the
//! average shape is the warp's mesh. Outside the face the warp is nearly the similarity, so hair and
//! background ghost; fat draws only the face inside its mesh, so that does not matter. Pixels are
//! rasterized with the project's scanline rule ([`for_each_span`]: every pixel centre of the frame is
//! visited once) and sampled bilinearly, clamped at the photo's edge.

use image::RgbImage;
use spade::{DelaunayTriangulation, HasPosition, Point2, Triangulation};

use crate::appearance::raster::{for_each_span, Clip};
use crate::geometry::{centroid, face_scale, Affine, Similarity};
use crate::Point;

use super::BuiltinError;

/// The number of landmarks of a face to average (iBUG 68-point order).
pub const POINTS: usize = 68;

/// The frame an average is drawn in: its size in pixels and where the average shape goes. The mean
/// shape is placed with its centroid at `center`, its size ([`face_scale`], the RMS distance of the
/// points to their centroid) `scale` pixels, and the line through the eyes' centres horizontal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    pub width: u32,
    pub height: u32,
    pub center: Point,
    pub scale: f64,
}

impl Frame {
    /// A frame `size × size` times `scale` (the face's RMS radius), the face in the middle.
    pub fn around(scale: f64, size: f64) -> Frame {
        let side = (scale * size).round().max(1.0) as u32;
        Frame {
            width: side,
            height: side,
            center: [(side as f64 - 1.0) / 2.0, (side as f64 - 1.0) / 2.0],
            scale,
        }
    }

    /// The similarity that places `shape` in this frame (see [`Frame`]); `None` for a degenerate
    /// shape (no size, no eyes, not finite).
    pub fn placement(&self, shape: &[Point]) -> Option<Similarity> {
        if shape.len() != POINTS {
            return None;
        }
        let eye = |r: std::ops::Range<usize>| centroid(&shape[r]);
        let (l, r) = (eye(36..42), eye(42..48));
        let (ex, ey) = (r[0] - l[0], r[1] - l[1]);
        let (len, size) = (ex.hypot(ey), face_scale(shape));
        if !(len.is_finite() && size.is_finite() && len > 1e-9 && size > 1e-9) {
            return None;
        }
        // Rotation by −angle(eyes), scale to `scale`: a + ib = (scale / size) · e^{−iθ}.
        let k = self.scale / size;
        let (a, b) = (k * ex / len, -k * ey / len);
        let c = centroid(shape);
        Some(Similarity {
            a,
            b,
            tx: self.center[0] - (a * c[0] - b * c[1]),
            ty: self.center[1] - (b * c[0] + a * c[1]),
        })
    }

    /// The border points of the frame: its corners and the middles of its sides, on the outer edges
    /// of the edge pixels (pixel centres are at integer coordinates).
    pub fn border(&self) -> Vec<Point> {
        let (x1, y1) = (self.width as f64 - 0.5, self.height as f64 - 0.5);
        let (xm, ym) = ((x1 - 0.5) / 2.0, (y1 - 0.5) / 2.0);
        vec![
            [-0.5, -0.5],
            [xm, -0.5],
            [x1, -0.5],
            [x1, ym],
            [x1, y1],
            [xm, y1],
            [-0.5, y1],
            [-0.5, ym],
        ]
    }
}

/// The mean of `shapes` (68 points each) in `frame` by generalized Procrustes, and each shape's
/// similarity into the frame (fitted on all points onto the mean).
pub fn mean_shape(
    shapes: &[&[Point]],
    frame: &Frame,
) -> Result<(Vec<Point>, Vec<Similarity>), BuiltinError> {
    let bad = |m: String| BuiltinError::Invalid(format!("face average: {m}"));
    let first = shapes.first().ok_or_else(|| bad("no faces".into()))?;
    if let Some(i) = shapes.iter().position(|s| s.len() != POINTS) {
        return Err(bad(format!(
            "face {i} has {} points, expected {POINTS}",
            shapes[i].len()
        )));
    }
    let place = |s: &[Point]| frame.placement(s).map(|t| t.apply_all(s));
    let mut mean = place(first).ok_or_else(|| bad("face 0 is degenerate".into()))?;
    for _round in 0..6 {
        let fits = shapes
            .iter()
            .enumerate()
            .map(|(i, s)| {
                Similarity::fit(s, &mean, None)
                    .ok_or_else(|| bad(format!("face {i} is degenerate")))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let mut sum = vec![[0.0; 2]; POINTS];
        for (s, t) in shapes.iter().zip(&fits) {
            for (acc, p) in sum.iter_mut().zip(s.iter()) {
                let q = t.apply(*p);
                acc[0] += q[0];
                acc[1] += q[1];
            }
        }
        let n = shapes.len() as f64;
        let raw: Vec<Point> = sum.iter().map(|p| [p[0] / n, p[1] / n]).collect();
        mean = place(&raw).ok_or_else(|| bad("the mean shape is degenerate".into()))?;
    }
    let fits = shapes
        .iter()
        .enumerate()
        .map(|(i, s)| {
            Similarity::fit(s, &mean, None).ok_or_else(|| bad(format!("face {i} is degenerate")))
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok((mean, fits))
}

/// The Delaunay triangles of `points` (indices, counter-clockwise on screen or not: orientation
/// does not matter for a warp).
pub fn triangulate(points: &[Point]) -> Result<Vec<[usize; 3]>, BuiltinError> {
    struct V(Point2<f64>, usize);
    impl HasPosition for V {
        type Scalar = f64;
        fn position(&self) -> Point2<f64> {
            self.0
        }
    }
    let mut dt: DelaunayTriangulation<V> = DelaunayTriangulation::new();
    for (i, p) in points.iter().enumerate() {
        dt.insert(V(Point2::new(p[0], p[1]), i))
            .map_err(|e| BuiltinError::Invalid(format!("face average: point {i} {p:?}: {e:?}")))?;
    }
    let tris: Vec<[usize; 3]> = dt
        .inner_faces()
        .map(|f| f.vertices().map(|v| v.data().1))
        .collect();
    if tris.is_empty() {
        return Err(BuiltinError::Invalid("face average: no triangles".into()));
    }
    Ok(tris)
}

/// The bilinear sample of an RGB image at (x, y), clamped to its pixels.
fn sample(img: &RgbImage, x: f64, y: f64) -> [f32; 3] {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let xc = x.clamp(0.0, (w - 1) as f64);
    let yc = y.clamp(0.0, (h - 1) as f64);
    let (x0, y0) = (xc as usize, yc as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = ((xc - x0 as f64) as f32, (yc - y0 as f64) as f32);
    let raw = img.as_raw();
    let at = |x: usize, y: usize, c: usize| raw[3 * (y * w + x) + c] as f32;
    let mut out = [0.0; 3];
    for (c, o) in out.iter_mut().enumerate() {
        let top = at(x0, y0, c) + fx * (at(x1, y0, c) - at(x0, y0, c));
        let bot = at(x0, y1, c) + fx * (at(x1, y1, c) - at(x0, y1, c));
        *o = top + fy * (bot - top);
    }
    out
}

/// Warps `photo` piecewise-affinely so that its points `from` land on `to` (same length, in the
/// `width × height` output's pixels, `triangles` over them), adding the colour of each output
/// pixel that a triangle covers to `sum` (3 values a pixel). Returns the number of pixels drawn.
pub fn warp_add(
    photo: &RgbImage,
    from: &[Point],
    to: &[Point],
    triangles: &[[usize; 3]],
    (width, height): (u32, u32),
    sum: &mut [f32],
) -> usize {
    if photo.width() == 0 || photo.height() == 0 || sum.len() < 3 * (width * height) as usize {
        return 0;
    }
    let clip = Clip {
        x0: 0,
        y0: 0,
        x1: width as i64,
        y1: height as i64,
    };
    let mut drawn = 0;
    for t in triangles {
        let (Some(dst), Some(src)) = (corners(to, t), corners(from, t)) else {
            continue;
        };
        let Some(m) = Affine::between(dst, src) else {
            continue;
        };
        for_each_span(dst, clip, 1, |y, xs, xe| {
            for x in xs..xe {
                let (xf, yf) = (x as f64, y as f64);
                let [sx, sy] = m.apply(xf, yf);
                let rgb = sample(photo, sx, sy);
                let o = 3 * (y * width as usize + x);
                for c in 0..3 {
                    sum[o + c] += rgb[c];
                }
                drawn += 1;
            }
        });
    }
    drawn
}

fn corners(points: &[Point], t: &[usize; 3]) -> Option<[Point; 3]> {
    Some([*points.get(t[0])?, *points.get(t[1])?, *points.get(t[2])?])
}

/// One photo of a face to average: the image and its 68 landmarks in its pixels.
#[derive(Debug, Clone, Copy)]
pub struct Face<'a> {
    pub photo: &'a RgbImage,
    pub points: &'a [Point],
}

/// A face average: the image in its frame and the average shape's 68 points in it.
#[derive(Debug, Clone)]
pub struct Average {
    pub image: RgbImage,
    pub points: Vec<Point>,
}

/// The average of `faces` in `frame`; with `shape`, the faces are warped onto that shape (68
/// points in the frame) instead of their own mean, each placed by a similarity fitted on the
/// points `fit_on` (all when `None`). The smile average of a group is drawn on its own mean shape
/// but placed on the neutral average's stable points, so that both share one frame.
pub fn average(
    faces: &[Face],
    frame: &Frame,
    shape: Option<(&[Point], Option<&[usize]>)>,
) -> Result<Average, BuiltinError> {
    let shapes: Vec<&[Point]> = faces.iter().map(|f| f.points).collect();
    let (mean, fits) = match shape {
        None => mean_shape(&shapes, frame)?,
        Some((reference, fit_on)) => placed_mean(&shapes, reference, fit_on)?,
    };
    let border = frame.border();
    let mut to = mean.clone();
    to.extend_from_slice(&border);
    let triangles = triangulate(&to)?;
    let (w, h) = (frame.width, frame.height);
    let mut sum = vec![0.0f32; 3 * (w * h) as usize];
    for (face, fit) in faces.iter().zip(&fits) {
        let back = fit.inverse();
        let mut from = face.points.to_vec();
        from.extend(border.iter().map(|p| back.apply(*p)));
        warp_add(face.photo, &from, &to, &triangles, (w, h), &mut sum);
    }
    let n = faces.len() as f32;
    let raw: Vec<u8> = sum
        .iter()
        .map(|v| (v / n).round().clamp(0.0, 255.0) as u8)
        .collect();
    let image = RgbImage::from_raw(w, h, raw)
        .ok_or_else(|| BuiltinError::Invalid("face average: image size".into()))?;
    Ok(Average {
        image,
        points: mean,
    })
}

/// Each shape fitted onto `reference` on `fit_on`, the mean of the fitted shapes, and the fits.
fn placed_mean(
    shapes: &[&[Point]],
    reference: &[Point],
    fit_on: Option<&[usize]>,
) -> Result<(Vec<Point>, Vec<Similarity>), BuiltinError> {
    let bad = |i: usize| BuiltinError::Invalid(format!("face average: face {i} is degenerate"));
    if shapes.is_empty() || reference.len() != POINTS {
        return Err(BuiltinError::Invalid(
            "face average: no faces or no shape".into(),
        ));
    }
    let mut fits = Vec::with_capacity(shapes.len());
    let mut sum = vec![[0.0; 2]; POINTS];
    for (i, s) in shapes.iter().enumerate() {
        let t = (s.len() == POINTS)
            .then(|| Similarity::fit(s, reference, fit_on))
            .flatten()
            .ok_or_else(|| bad(i))?;
        for (acc, p) in sum.iter_mut().zip(s.iter()) {
            let q = t.apply(*p);
            acc[0] += q[0] / shapes.len() as f64;
            acc[1] += q[1] / shapes.len() as f64;
        }
        fits.push(t);
    }
    Ok((sum, fits))
}

#[cfg(test)]
#[path = "average_tests.rs"]
mod tests;
