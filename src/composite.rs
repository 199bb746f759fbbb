//! Compositing (DESIGN §6): the target's photo warped triangle by triangle into the frame at the
//! transferred shape, plus the predicted luminance change, feathered into the frame, with the mouth
//! interior taken from the source and the skin colour adapted; and obscuring for frames that cannot
//! be replaced (DESIGN §8).
//!
//! Everything happens in the frame's own YUV 4:2:0 planes (DESIGN §7): luma at full resolution, chroma
//! at half resolution with each chroma sample at the centre of its 2×2 luma block, i.e. at the luma
//! point (2c + 0.5, 2r + 0.5) (pixel centres at integer points, as in [`crate::appearance::template`]).
//! Each destination triangle is scanline-rasterized once per plane with the shared fill rule, so no
//! pixel is missed or blended twice on shared edges; the photo is sampled bilinearly through one affine
//! map per triangle. Nothing is allocated per frame once the scratch buffers have grown.

use crate::appearance::raster::{for_each_span, Clip};
use crate::appearance::template::bilinear;
use crate::appearance::{GrayF32, Template};
use crate::frame::{ColorSpec, Yuv420};
use crate::geometry::{BBox, Mesh};
use crate::Point;

/// Errors found when a compositor is assembled from parts that do not fit together.
#[derive(Debug, thiserror::Error)]
pub enum CompositeError {
    #[error("composite: mesh refers to point {index}, but the {what} has {count} points")]
    PointCount {
        what: &'static str,
        index: usize,
        count: usize,
    },
    #[error("composite: mesh has {triangles} triangles but {flags} mouth flags")]
    MouthFlags { triangles: usize, flags: usize },
    #[error("composite: {0}")]
    Degenerate(String),
}

/// How the target face is blended into the frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CompositeOptions {
    /// Width of the soft edge inside the face hull, as a fraction of the face size (the larger side
    /// of its bounding box). 0 gives a hard edge at the hull.
    pub feather: f64,
    /// Map the target's skin mean/std (per Y, Cb, Cr) onto the source's, measured in the frame.
    pub color_match: bool,
    /// Take the mouth interior (teeth, tongue) from the [`MouthSource`] instead of the photo.
    pub mouth_from_source: bool,
    /// Weight of the previous frames in the exponential moving average of the source's colour
    /// statistics (0 = no smoothing, 0.9 = slow); keeps the colour from flickering.
    pub color_smoothing: f64,
}

impl Default for CompositeOptions {
    fn default() -> Self {
        CompositeOptions {
            feather: 0.06,
            color_match: true,
            mouth_from_source: true,
            color_smoothing: 0.85,
        }
    }
}

/// Robust location and spread of Y, Cb, Cr over a face (the non-mouth triangles): `mean` is the median
/// and `std` the interquartile range over 1.349 (the standard deviation of a normal distribution).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ColorStats {
    pub mean: [f64; 3],
    pub std: [f64; 3],
}

/// Gains of the colour adaptation are kept in this range, so that a bad measurement (a hand over the
/// face, a dark frame) cannot turn the face into noise or a flat mask.
pub const GAIN_RANGE: (f64, f64) = (0.8, 1.25);

/// The target's colour texture: its neutral photo in the video's YCbCr, and its landmarks.
#[derive(Debug, Clone)]
pub struct FaceTexture {
    /// The photo as YUV 4:2:0 in the video's [`ColorSpec`].
    pub image: Yuv420,
    /// The neutral shape in photo pixels.
    pub neutral: Vec<Point>,
}

impl FaceTexture {
    /// Converts the photo to the video's YCbCr. The colour statistics of its face region are measured
    /// by [`Compositor::new`], which knows the mesh (the mouth interior is left out of them).
    pub fn new(photo: &image::RgbImage, neutral: &[Point], spec: ColorSpec) -> Self {
        FaceTexture {
            image: Yuv420::from_rgb(photo, spec),
            neutral: neutral.to_vec(),
        }
    }

    /// A texture from a photo already in the video's YCbCr.
    pub fn from_yuv(image: Yuv420, neutral: Vec<Point>) -> Self {
        FaceTexture { image, neutral }
    }
}

/// Where the mouth interior is taken from.
#[derive(Debug, Clone, Copy)]
pub enum MouthSource<'a> {
    /// From the target photo, like the rest of the face.
    None,
    /// From the frame being rendered, before it is overwritten, at these (source) landmarks.
    SameFrame(&'a [Point]),
    /// From another image at these landmarks (e.g. a held frame).
    Image(&'a Yuv420, &'a [Point]),
}

/// Renders the target face into frames, reusing its buffers from frame to frame.
#[derive(Debug)]
pub struct Compositor {
    mesh: Mesh,
    template: Template,
    texture: FaceTexture,
    options: CompositeOptions,
    target_stats: ColorStats,
    /// The smoothed source statistics (None until the first measurement).
    source_ema: Option<ColorStats>,
    /// Number of points every shape must have at least (1 + the largest index in the mesh).
    min_points: usize,
    // Scratch, reused between frames.
    mask: Mask,
    hull: Vec<Point>,
    /// ΔY of the current frame in 12.4 fixed point (for the fast path of the luma warp).
    dq: Vec<i16>,
    mouth_copy: Yuv420,
}

impl Compositor {
    /// Assembles a compositor. Fails when the mesh does not fit the texture's or the template's
    /// shape, or when the photo's face region is empty.
    pub fn new(
        mesh: Mesh,
        template: Template,
        texture: FaceTexture,
        options: CompositeOptions,
    ) -> Result<Self, CompositeError> {
        let min_points = mesh
            .triangles
            .iter()
            .flatten()
            .copied()
            .max()
            .map_or(0, |m| m + 1);
        if mesh.mouth.len() != mesh.triangles.len() {
            return Err(CompositeError::MouthFlags {
                triangles: mesh.triangles.len(),
                flags: mesh.mouth.len(),
            });
        }
        for (what, count) in [
            ("texture's neutral shape", texture.neutral.len()),
            ("template shape", template.shape.len()),
        ] {
            if count < min_points {
                return Err(CompositeError::PointCount {
                    what,
                    index: min_points - 1,
                    count,
                });
            }
        }
        if mesh.is_empty() {
            return Err(CompositeError::Degenerate(
                "the mesh has no triangles".into(),
            ));
        }
        let target_stats =
            face_stats(&texture.image, &texture.neutral, &mesh).ok_or_else(|| {
                CompositeError::Degenerate(
                    "the photo's face region is empty or outside the photo".into(),
                )
            })?;
        Ok(Compositor {
            mesh,
            template,
            texture,
            options,
            target_stats,
            source_ema: None,
            min_points,
            mask: Mask::default(),
            hull: Vec::new(),
            dq: Vec::new(),
            mouth_copy: Yuv420 {
                width: 0,
                height: 0,
                y: Vec::new(),
                u: Vec::new(),
                v: Vec::new(),
            },
        })
    }

    pub fn options(&self) -> &CompositeOptions {
        &self.options
    }

    /// Changes the options from the next frame on (the colour state is kept).
    pub fn set_options(&mut self, options: CompositeOptions) {
        self.options = options;
    }

    pub fn template(&self) -> &Template {
        &self.template
    }

    /// The target photo's skin statistics.
    pub fn target_stats(&self) -> ColorStats {
        self.target_stats
    }

    /// The smoothed source statistics used by the last render (None before the first measurement).
    pub fn source_stats(&self) -> Option<ColorStats> {
        self.source_ema
    }

    /// Forgets the smoothed source colour (e.g. at a scene cut, or when a new face appears).
    pub fn reset_color(&mut self) {
        self.source_ema = None;
    }

    /// Renders the target face at `out_shape` (frame px) into `frame`; `delta_y` is the predicted
    /// luminance change as a template image (None = direct warp); colour stats of the source skin are
    /// measured around `source_shape` in the frame before it is overwritten. Returns the touched box:
    /// integer-valued, half-open `[x0, x1) × [y0, y1)` in luma pixels, x0 and y0 even (so chroma
    /// `[x0/2, ⌈x1/2⌉) × [y0/2, ⌈y1/2⌉)` covers every touched chroma sample).
    ///
    /// Returns None, touching nothing, when `out_shape` is too short, not finite, degenerate (under
    /// a pixel across) or entirely outside the frame. With colour matching on, the source statistics
    /// are taken from `source_shape` when it is usable, else the last smoothed ones are kept; ΔY is
    /// scaled by the same luma gain as the photo. A mouth source that is unusable falls back to the
    /// photo's mouth.
    pub fn render(
        &mut self,
        frame: &mut Yuv420,
        source_shape: Option<&[Point]>,
        out_shape: &[Point],
        delta_y: Option<&GrayF32>,
        mouth: MouthSource,
    ) -> Option<BBox> {
        let (fw, fh) = (frame.width, frame.height);
        if fw == 0 || fh == 0 || frame.y.len() < fw * fh || out_shape.len() < self.min_points {
            return None;
        }
        let (cw, ch) = (frame.chroma_width(), frame.chroma_height());
        if frame.u.len() < cw * ch || frame.v.len() < cw * ch {
            return None;
        }
        let bb = BBox::of(out_shape)?;
        let size = bb.width().max(bb.height());
        if bb.width() < 1.0
            || bb.height() < 1.0
            || size > 64.0 * (fw.max(fh) as f64)
            || !meets(&bb, fw, fh)
        {
            return None;
        }
        let [x0, y0, x1, y1] = even_box(&bb, 1.0, 2.0, fw, fh)?;

        // Colour first: the source skin must be measured before the face is overwritten.
        let (gain, bias) = if self.options.color_match {
            if let Some(s) = source_shape.filter(|s| s.len() >= self.min_points) {
                if let Some(m) = face_stats(frame, s, &self.mesh) {
                    let k = self.options.color_smoothing.clamp(0.0, 0.999);
                    self.source_ema = Some(match self.source_ema {
                        Some(e) => ColorStats {
                            mean: std::array::from_fn(|c| k * e.mean[c] + (1.0 - k) * m.mean[c]),
                            std: std::array::from_fn(|c| k * e.std[c] + (1.0 - k) * m.std[c]),
                        },
                        None => m,
                    });
                }
            }
            match self.source_ema {
                Some(s) => color_map(&self.target_stats, &s),
                None => ([1.0; 3], [0.0; 3]),
            }
        } else {
            ([1.0; 3], [0.0; 3])
        };

        // The mouth source, copied out of the frame when it is the frame itself.
        let mouth_pts: Option<&[Point]> = match mouth {
            _ if !self.options.mouth_from_source => None,
            MouthSource::None => None,
            MouthSource::SameFrame(p) | MouthSource::Image(_, p) => (p.len() >= self.min_points
                && p.iter().all(|q| q[0].is_finite() && q[1].is_finite()))
            .then_some(p),
        };
        let mouth_view: Option<View> = match (mouth, mouth_pts) {
            (MouthSource::SameFrame(_), Some(p)) => {
                copy_mouth_region(frame, p, &self.mesh, &mut self.mouth_copy)
                    .map(|(ox, oy)| View::of(&self.mouth_copy, ox, oy))
            }
            (MouthSource::Image(img, _), Some(_)) => View::checked(img, 0, 0),
            _ => None,
        };

        // Feathered mask over the box, at reduced resolution.
        let feather = self.options.feather.max(0.0) * size;
        self.mask
            .build(out_shape, feather, [x0, y0, x1, y1], &mut self.hull);

        let photo = View::of(&self.texture.image, 0, 0);
        let luma_clip = Clip {
            x0: x0 as i64,
            y0: y0 as i64,
            x1: x1 as i64,
            y1: y1 as i64,
        };
        let chroma_clip = Clip {
            x0: (x0 / 2) as i64,
            y0: (y0 / 2) as i64,
            x1: x1.div_ceil(2) as i64,
            y1: y1.div_ceil(2) as i64,
        };
        let to_chroma =
            |p: Point, o: [f64; 2]| [(p[0] - o[0] - 0.5) / 2.0, (p[1] - o[1] - 0.5) / 2.0];
        let identity = ([1.0f32; 3], [0.0f32; 3]);
        let photo_map = (gain.map(|g| g as f32), bias.map(|b| b as f32));

        self.dq.clear();
        if let Some(d) = delta_y {
            self.dq.extend(
                d.data
                    .iter()
                    .map(|v| (v * 16.0).round().clamp(-2047.0, 2047.0) as i16),
            );
        }
        for (j, t) in self.mesh.triangles.iter().enumerate() {
            let dest = [out_shape[t[0]], out_shape[t[1]], out_shape[t[2]]];
            let (view, src_pts, (g, b), delta) = match (&mouth_view, mouth_pts) {
                (Some(v), Some(p)) if self.mesh.mouth[j] => (v, p, identity, None),
                _ => (&photo, &self.texture.neutral[..], photo_map, delta_y),
            };
            let src = [src_pts[t[0]], src_pts[t[1]], src_pts[t[2]]];
            let off = [view.ox as f64, view.oy as f64];
            let Some(m) = Affine::between(dest, src.map(|p| [p[0] - off[0], p[1] - off[1]])) else {
                continue;
            };
            let tmpl = delta.and_then(|d| {
                let ts = &self.template.shape;
                Affine::between(dest, [ts[t[0]], ts[t[1]], ts[t[2]]]).map(|a| (d, a))
            });
            draw(
                &mut frame.y,
                fw,
                luma_clip,
                dest,
                Sampler {
                    plane: view.y,
                    w: view.w,
                    h: view.h,
                    map: m,
                },
                g[0],
                b[0],
                tmpl,
                &self.dq,
                &self.mask,
                (1.0, 0.0),
            );
            let dest_c = dest.map(|p| to_chroma(p, [0.0, 0.0]));
            let Some(mc) = Affine::between(dest_c, src.map(|p| to_chroma(p, off))) else {
                continue;
            };
            for (plane, sp, c) in [(&mut frame.u, view.u, 1), (&mut frame.v, view.v, 2)] {
                let s = Sampler {
                    plane: sp,
                    w: view.cw,
                    h: view.ch,
                    map: mc,
                };
                draw(
                    plane,
                    cw,
                    chroma_clip,
                    dest_c,
                    s,
                    g[c],
                    b[c],
                    None,
                    &[],
                    &self.mask,
                    (2.0, 0.5),
                );
            }
        }
        Some(BBox {
            x0: x0 as f64,
            y0: y0 as f64,
            x1: x1 as f64,
            y1: y1 as f64,
        })
    }
}

/// Fills `region` of the frame (None, or a region that is not finite: the whole frame), clipped to
/// the frame and widened to even coordinates, with the mean luma and chroma of that region: a flat
/// fill, so nothing of the face (no edge, no texture, no coarse layout as a mosaic would keep) survives.
/// Returns the filled box (None when the region misses the frame).
pub fn obscure(frame: &mut Yuv420, region: Option<BBox>) -> Option<BBox> {
    let (fw, fh) = (frame.width, frame.height);
    let (cw, ch) = (frame.chroma_width(), frame.chroma_height());
    if fw == 0
        || fh == 0
        || frame.y.len() < fw * fh
        || frame.u.len() < cw * ch
        || frame.v.len() < cw * ch
    {
        return None;
    }
    let finite = region.filter(|b| [b.x0, b.y0, b.x1, b.y1].iter().all(|v| v.is_finite()));
    let (x0, y0, x1, y1) = match (region, finite) {
        (Some(_), Some(b)) if !meets(&b, fw, fh) => return None,
        (Some(_), Some(b)) => (
            (b.x0.floor().clamp(0.0, fw as f64) as usize) & !1,
            (b.y0.floor().clamp(0.0, fh as f64) as usize) & !1,
            (b.x1.ceil().clamp(0.0, fw as f64) as usize)
                .next_multiple_of(2)
                .min(fw),
            (b.y1.ceil().clamp(0.0, fh as f64) as usize)
                .next_multiple_of(2)
                .min(fh),
        ),
        // Fail closed: an unusable region means the whole frame.
        _ => (0, 0, fw, fh),
    };
    if x0 >= x1 || y0 >= y1 {
        return None;
    }
    fill_mean(&mut frame.y, fw, x0, y0, x1, y1);
    let (cx0, cy0, cx1, cy1) = (x0 / 2, y0 / 2, x1.div_ceil(2), y1.div_ceil(2));
    fill_mean(&mut frame.u, cw, cx0, cy0, cx1, cy1);
    fill_mean(&mut frame.v, cw, cx0, cy0, cx1, cy1);
    Some(BBox {
        x0: x0 as f64,
        y0: y0 as f64,
        x1: x1 as f64,
        y1: y1 as f64,
    })
}

/// Whether a box overlaps the frame's area `[0, w) × [0, h)` (in the pixel-centre sense: a box
/// that ends before the first pixel centre, or starts after the last, misses it).
/// `b` grown by `lo` px up/left and `hi` px down/right, clipped to a `fw`×`fh` frame, with even
/// corners so that it covers whole 2×2 chroma blocks; `None` when nothing is left.
fn even_box(b: &BBox, lo: f64, hi: f64, fw: usize, fh: usize) -> Option<[usize; 4]> {
    let x0 = ((b.x0.floor() - lo).clamp(0.0, fw as f64) as usize) & !1;
    let y0 = ((b.y0.floor() - lo).clamp(0.0, fh as f64) as usize) & !1;
    let x1 = ((b.x1.ceil() + hi).clamp(0.0, fw as f64) as usize)
        .next_multiple_of(2)
        .min(fw);
    let y1 = ((b.y1.ceil() + hi).clamp(0.0, fh as f64) as usize)
        .next_multiple_of(2)
        .min(fh);
    (x0 < x1 && y0 < y1).then_some([x0, y0, x1, y1])
}

fn meets(b: &BBox, w: usize, h: usize) -> bool {
    b.x1 >= 0.0 && b.y1 >= 0.0 && b.x0 <= (w - 1) as f64 && b.y0 <= (h - 1) as f64
}

fn fill_mean(p: &mut [u8], stride: usize, x0: usize, y0: usize, x1: usize, y1: usize) {
    let mut sum = 0u64;
    for y in y0..y1 {
        sum += p[y * stride + x0..y * stride + x1]
            .iter()
            .map(|&v| v as u64)
            .sum::<u64>();
    }
    let n = ((x1 - x0) * (y1 - y0)) as u64;
    let mean = ((sum + n / 2) / n.max(1)) as u8;
    for y in y0..y1 {
        p[y * stride + x0..y * stride + x1].fill(mean);
    }
}

/// Per-channel gain and bias mapping the target's statistics onto the source's.
fn color_map(target: &ColorStats, source: &ColorStats) -> ([f64; 3], [f64; 3]) {
    let mut gain = [1.0; 3];
    let mut bias = [0.0; 3];
    for c in 0..3 {
        let g = if target.std[c] > 1e-3 {
            source.std[c] / target.std[c]
        } else {
            1.0
        };
        gain[c] = g.clamp(GAIN_RANGE.0, GAIN_RANGE.1);
        bias[c] = source.mean[c] - gain[c] * target.mean[c];
    }
    (gain, bias)
}

/// Skin statistics of the face at `shape` in `img`: the non-mouth triangles sampled on a sparse grid
/// (about 40 samples across the face). None when fewer than 16 samples fall inside the image or the
/// shape is unusable.
pub fn face_stats(img: &Yuv420, shape: &[Point], mesh: &Mesh) -> Option<ColorStats> {
    let bb = BBox::of(shape)?;
    let (w, h) = (img.width, img.height);
    let cw = img.chroma_width();
    if w == 0 || h == 0 || img.y.len() < w * h || img.u.len() < cw * img.chroma_height() {
        return None;
    }
    if bb.width().max(bb.height()) > 64.0 * (w.max(h) as f64) {
        return None;
    }
    let step = ((bb.width().max(bb.height()) / 40.0) as usize).max(1);
    let clip = Clip {
        x0: 0,
        y0: 0,
        x1: w as i64,
        y1: h as i64,
    };
    // Robust statistics (median and interquartile range from 256-bin histograms): the face region
    // holds brows, eyes, nostrils and lips besides skin, and a plain mean/std transfer would let those
    // features set the skin's gain (a pale, low-contrast target on a high-contrast source came out far
    // lighter than the source's skin).
    let mut hist = [[0u32; 256]; 3];
    let mut n = 0usize;
    for (j, t) in mesh.triangles.iter().enumerate() {
        if mesh.mouth.get(j).copied().unwrap_or(false) || t.iter().any(|&i| i >= shape.len()) {
            continue;
        }
        for_each_span(
            [shape[t[0]], shape[t[1]], shape[t[2]]],
            clip,
            step,
            |y, xs, xe| {
                let mut x = xs.next_multiple_of(step);
                while x < xe {
                    let ci = (y / 2) * cw + x / 2;
                    hist[0][img.y[y * w + x] as usize] += 1;
                    hist[1][img.u[ci] as usize] += 1;
                    hist[2][img.v[ci] as usize] += 1;
                    n += 1;
                    x += step;
                }
            },
        );
    }
    if n < 16 {
        return None;
    }
    let quantile = |h: &[u32; 256], q: f64| -> f64 {
        // The value below which a fraction q of the samples lie, interpolated within the bin.
        let target = q * n as f64;
        let mut acc = 0.0;
        for (v, &c) in h.iter().enumerate() {
            let next = acc + c as f64;
            if next >= target && c > 0 {
                return v as f64 - 0.5 + (target - acc) / c as f64;
            }
            acc = next;
        }
        255.0
    };
    Some(ColorStats {
        mean: std::array::from_fn(|c| quantile(&hist[c], 0.5)),
        // IQR / 1.349 is the standard deviation of a normal distribution with that IQR.
        std: std::array::from_fn(|c| {
            ((quantile(&hist[c], 0.75) - quantile(&hist[c], 0.25)) / 1.349).max(0.5)
        }),
    })
}

/// Copies the bounding box of the mouth triangles of `pts` (plus a bilinear margin, even-aligned) out
/// of the frame into `copy`; returns the box's origin, or None when it misses the frame.
fn copy_mouth_region(
    frame: &Yuv420,
    pts: &[Point],
    mesh: &Mesh,
    copy: &mut Yuv420,
) -> Option<(usize, usize)> {
    let mut b: Option<BBox> = None;
    for (t, _) in mesh.triangles.iter().zip(&mesh.mouth).filter(|(_, m)| **m) {
        let tb = BBox::of(&[pts[t[0]], pts[t[1]], pts[t[2]]])?;
        b = Some(b.map_or(tb, |b| b.union(&tb)));
    }
    let b = b?;
    let (fw, fh) = (frame.width, frame.height);
    let [x0, y0, x1, y1] = even_box(&b, 2.0, 3.0, fw, fh)?;
    let (w, h) = (x1 - x0, y1 - y0);
    let (cw, ch) = (w.div_ceil(2), h.div_ceil(2));
    copy.width = w;
    copy.height = h;
    // resize keeps the allocation once it is large enough.
    copy.y.resize(w * h, 0);
    copy.u.resize(cw * ch, 0);
    copy.v.resize(cw * ch, 0);
    for y in 0..h {
        let src = (y0 + y) * fw + x0;
        copy.y[y * w..(y + 1) * w].copy_from_slice(&frame.y[src..src + w]);
    }
    let fcw = frame.chroma_width();
    for y in 0..ch {
        let src = (y0 / 2 + y) * fcw + x0 / 2;
        copy.u[y * cw..(y + 1) * cw].copy_from_slice(&frame.u[src..src + cw]);
        copy.v[y * cw..(y + 1) * cw].copy_from_slice(&frame.v[src..src + cw]);
    }
    Some((x0, y0))
}

/// A read-only YUV image placed at luma offset (ox, oy) (even) of the coordinate frame it samples.
struct View<'a> {
    y: &'a [u8],
    u: &'a [u8],
    v: &'a [u8],
    w: usize,
    h: usize,
    cw: usize,
    ch: usize,
    ox: usize,
    oy: usize,
}

impl<'a> View<'a> {
    fn of(img: &'a Yuv420, ox: usize, oy: usize) -> View<'a> {
        View {
            y: &img.y,
            u: &img.u,
            v: &img.v,
            w: img.width,
            h: img.height,
            cw: img.chroma_width(),
            ch: img.chroma_height(),
            ox,
            oy,
        }
    }

    /// [`View::of`] for an image whose planes might not match its size.
    fn checked(img: &'a Yuv420, ox: usize, oy: usize) -> Option<View<'a>> {
        let v = View::of(img, ox, oy);
        (v.w > 0
            && v.h > 0
            && v.y.len() >= v.w * v.h
            && v.u.len() >= v.cw * v.ch
            && v.v.len() >= v.cw * v.ch)
            .then_some(v)
    }
}

/// (x, y) ↦ (a x + b y + c, d x + e y + f).
#[derive(Debug, Clone, Copy)]
struct Affine([f64; 6]);

impl Affine {
    /// The affine map taking triangle `from` onto triangle `to` (None when `from` is degenerate).
    fn between(from: [Point; 3], to: [Point; 3]) -> Option<Affine> {
        let (a1, a2) = (
            [from[1][0] - from[0][0], from[1][1] - from[0][1]],
            [from[2][0] - from[0][0], from[2][1] - from[0][1]],
        );
        let det = a1[0] * a2[1] - a2[0] * a1[1];
        if det.is_nan() || det.abs() <= 1e-9 {
            return None;
        }
        // Inverse of [a1 a2] (columns).
        let inv = [a2[1] / det, -a2[0] / det, -a1[1] / det, a1[0] / det];
        let (b1, b2) = (
            [to[1][0] - to[0][0], to[1][1] - to[0][1]],
            [to[2][0] - to[0][0], to[2][1] - to[0][1]],
        );
        let m = [
            b1[0] * inv[0] + b2[0] * inv[2],
            b1[0] * inv[1] + b2[0] * inv[3],
            b1[1] * inv[0] + b2[1] * inv[2],
            b1[1] * inv[1] + b2[1] * inv[3],
        ];
        let c = to[0][0] - m[0] * from[0][0] - m[1] * from[0][1];
        let f = to[0][1] - m[2] * from[0][0] - m[3] * from[0][1];
        let out = Affine([m[0], m[1], c, m[2], m[3], f]);
        out.0.iter().all(|v| v.is_finite()).then_some(out)
    }

    #[inline]
    fn apply(&self, x: f64, y: f64) -> [f64; 2] {
        let m = &self.0;
        [m[0] * x + m[1] * y + m[2], m[3] * x + m[4] * y + m[5]]
    }
}

/// A plane and the map from destination pixels to its sample coordinates.
struct Sampler<'a> {
    plane: &'a [u8],
    w: usize,
    h: usize,
    map: Affine,
}

/// Rasterizes `dest` (in this plane's pixel coordinates) into `dst`, blending
/// `(sample + ΔY)·gain + bias` over the existing pixels with the mask's alpha. `to_luma` = (s, o)
/// maps this plane's coordinates to luma ones (s·x + o) for the mask lookup.
///
/// Each span is split where the mask is exactly 1 (most of the face), which skips the mask lookup and
/// the blend there; a triangle whose source lies inside the sampled image skips the border clamps.
#[allow(clippy::too_many_arguments)]
fn draw(
    dst: &mut [u8],
    stride: usize,
    clip: Clip,
    dest: [Point; 3],
    src: Sampler,
    gain: f32,
    bias: f32,
    delta: Option<(&GrayF32, Affine)>,
    dq: &[i16],
    mask: &Mask,
    to_luma: (f64, f64),
) {
    if src.w < 2 || src.h < 2 || src.plane.len() < src.w * src.h {
        return;
    }
    // Source positions of the pixel centres lie in the source triangle (up to rounding).
    let interior = |pts: [[f64; 2]; 3], w: usize, h: usize| {
        pts.iter().all(|p| {
            w < 16384
                && h < 16384
                && p[0] >= 0.05
                && p[1] >= 0.05
                && p[0] <= w as f64 - 1.05
                && p[1] <= h as f64 - 1.05
        })
    };
    let src_tri = dest.map(|p| src.map.apply(p[0], p[1]));
    // Fixed-point steps need moderate scales (a sliver can map onto a huge source region).
    let moderate = |a: &Affine| {
        [a.0[0], a.0[1], a.0[3], a.0[4]]
            .iter()
            .all(|v| v.abs() < 64.0)
    };
    let fast = interior(src_tri, src.w, src.h)
        && moderate(&src.map)
        && delta.is_none_or(|(d, tm)| {
            d.data.len() >= d.width * d.height
                && moderate(&tm)
                && interior(dest.map(|p| tm.apply(p[0], p[1])), d.width, d.height)
        });
    let m = src.map.0;
    let mut ctx = Run {
        sdx: m[0] as f32,
        sdy: m[3] as f32,
        sdxq: fixed(m[0]),
        sdyq: fixed(m[3]),
        gain,
        bias,
        ..Run::default()
    };
    if let Some((_, tm)) = delta {
        (ctx.tdx, ctx.tdy) = (tm.0[0] as f32, tm.0[3] as f32);
        (ctx.tdxq, ctx.tdyq) = (fixed(tm.0[0]), fixed(tm.0[3]));
    }
    let empty = GrayF32 {
        width: 0,
        height: 0,
        data: Vec::new(),
    };
    let d_img = delta.map_or(&empty, |(d, _)| d);
    for_each_span(dest, clip, 1, |y, xs, xe| {
        let yf = y as f64;
        let [sx0, sy0] = src.map.apply(xs as f64, yf);
        (ctx.sx0, ctx.sy0) = (sx0 as f32, sy0 as f32);
        (ctx.sxq, ctx.syq) = (fixed(sx0), fixed(sy0));
        if let Some((_, tm)) = delta {
            let [tx0, ty0] = tm.apply(xs as f64, yf);
            (ctx.tx0, ctx.ty0) = (tx0 as f32, ty0 as f32);
            (ctx.txq, ctx.tyq) = (fixed(tx0), fixed(ty0));
        }
        let (ax0, ay0, adx) = mask.row(
            xs as f64 * to_luma.0 + to_luma.1,
            yf * to_luma.0 + to_luma.1,
            to_luma.0,
        );
        (ctx.auq, ctx.adq) = (fixed(ax0 as f64), fixed(adx as f64));
        if mask.on {
            let v = ay0.clamp(0.0, (mask.ny - 1) as f32);
            let j0 = (v as i32 as usize).min(mask.ny - 2);
            (ctx.ar0, ctx.ar1, ctx.afy) = (j0 * mask.nx, (j0 + 1) * mask.nx, v - j0 as f32);
        }
        // The sub-span where alpha is exactly 1, as offsets from xs.
        let (lo, hi) = mask.full_span_of_row(to_luma.0 > 1.5, y);
        let n = xe - xs;
        let to_k = |x: f64| ((x - to_luma.1) / to_luma.0 - xs as f64).clamp(0.0, n as f64);
        let (a, b) = if lo <= hi {
            (
                to_k(lo).ceil() as usize,
                (to_k(hi).floor() as usize + 1).min(n),
            )
        } else {
            (0, 0)
        };
        let (a, b) = if a < b { (a, b) } else { (n, n) };
        let row = &mut dst[y * stride + xs..y * stride + xe];
        let p = src.plane;
        match (delta.is_some(), fast) {
            (false, false) => {
                ctx.go::<false, true, false>(p, src.w, src.h, d_img, dq, mask, row, 0, a);
                ctx.go::<false, false, false>(p, src.w, src.h, d_img, dq, mask, row, a, b);
                ctx.go::<false, true, false>(p, src.w, src.h, d_img, dq, mask, row, b, n);
            }
            (false, true) => {
                ctx.go::<false, true, true>(p, src.w, src.h, d_img, dq, mask, row, 0, a);
                ctx.go::<false, false, true>(p, src.w, src.h, d_img, dq, mask, row, a, b);
                ctx.go::<false, true, true>(p, src.w, src.h, d_img, dq, mask, row, b, n);
            }
            (true, false) => {
                ctx.go::<true, true, false>(p, src.w, src.h, d_img, dq, mask, row, 0, a);
                ctx.go::<true, false, false>(p, src.w, src.h, d_img, dq, mask, row, a, b);
                ctx.go::<true, true, false>(p, src.w, src.h, d_img, dq, mask, row, b, n);
            }
            (true, true) => {
                ctx.go::<true, true, true>(p, src.w, src.h, d_img, dq, mask, row, 0, a);
                ctx.go::<true, false, true>(p, src.w, src.h, d_img, dq, mask, row, a, b);
                ctx.go::<true, true, true>(p, src.w, src.h, d_img, dq, mask, row, b, n);
            }
        }
    });
}

/// The per-row state of [`draw`]: start positions and per-pixel steps of the source, the template
/// and the mask, and the colour map. The `q` fields are the same positions in 16.16 fixed point for
/// the unclamped path, where integer stepping and 8-bit weights are about twice as fast as floats.
#[derive(Default, Clone, Copy)]
struct Run {
    sx0: f32,
    sy0: f32,
    sdx: f32,
    sdy: f32,
    sxq: i32,
    syq: i32,
    sdxq: i32,
    sdyq: i32,
    tx0: f32,
    ty0: f32,
    tdx: f32,
    tdy: f32,
    txq: i32,
    tyq: i32,
    tdxq: i32,
    tdyq: i32,
    /// Mask column position and step (16.16).
    auq: i32,
    adq: i32,
    /// Mask row offsets (top, bottom) and vertical weight for this row.
    ar0: usize,
    ar1: usize,
    afy: f32,
    gain: f32,
    bias: f32,
}

/// 16.16 fixed point.
const Q: f64 = 65536.0;

/// `v` in 16.16 fixed point, rounded (by hand: `f64::round` is a library call without SSE4.1, and
/// this runs once per span).
#[inline(always)]
fn fixed(v: f64) -> i32 {
    let q = v * Q;
    (q + 0.5f64.copysign(q)) as i32
}

impl Run {
    /// Pixels `k0..k1` of `row`. DELTA: add ΔY; MASK: blend with the mask's alpha (else alpha = 1);
    /// FAST: positions are known to be inside the images, skip the clamps.
    #[allow(clippy::too_many_arguments, clippy::needless_range_loop)]
    #[inline(always)]
    fn go<const DELTA: bool, const MASK: bool, const FAST: bool>(
        &self,
        p: &[u8],
        w: usize,
        h: usize,
        d: &GrayF32,
        dq: &[i16],
        mask: &Mask,
        row: &mut [u8],
        k0: usize,
        k1: usize,
    ) {
        let mut xq = self.sxq.wrapping_add((k0 as i32).wrapping_mul(self.sdxq));
        let mut yq = self.syq.wrapping_add((k0 as i32).wrapping_mul(self.sdyq));
        let mut txq = self.txq.wrapping_add((k0 as i32).wrapping_mul(self.tdxq));
        let mut tyq = self.tyq.wrapping_add((k0 as i32).wrapping_mul(self.tdyq));
        let mut uq = self.auq.wrapping_add((k0 as i32).wrapping_mul(self.adq));
        let (mut cell, mut a0, mut slope) = (usize::MAX, 0.0f32, 0.0f32);
        for k in k0..k1 {
            let kf = k as f32;
            let mut val = if FAST {
                let (xi, yi) = ((xq >> 16) as usize, (yq >> 16) as usize);
                let (fx, fy) = ((xq >> 8) & 0xff, (yq >> 8) & 0xff);
                xq = xq.wrapping_add(self.sdxq);
                yq = yq.wrapping_add(self.sdyq);
                let i = yi * w + xi;
                let (r0, r1) = (&p[i..i + 2], &p[i + w..i + w + 2]);
                let top = ((r0[0] as i32) << 8) + (r0[1] as i32 - r0[0] as i32) * fx;
                let bot = ((r1[0] as i32) << 8) + (r1[1] as i32 - r1[0] as i32) * fx;
                ((top << 8) + (bot - top) * fy) as f32 * (1.0 / 65536.0)
            } else {
                bilinear(p, w, h, self.sx0 + kf * self.sdx, self.sy0 + kf * self.sdy)
            };
            if DELTA {
                let (tx, ty) = (self.tx0 + kf * self.tdx, self.ty0 + kf * self.tdy);
                val += if FAST && dq.len() == d.data.len() {
                    // ΔY in 12.4 fixed point with 8-bit weights, as the photo: a third of the
                    // float path's cost, and ΔY is smooth and well within ±128 levels.
                    let (xi, yi) = ((txq >> 16) as usize, (tyq >> 16) as usize);
                    let (fx, fy) = ((txq >> 8) & 0xff, (tyq >> 8) & 0xff);
                    txq = txq.wrapping_add(self.tdxq);
                    tyq = tyq.wrapping_add(self.tdyq);
                    let i = yi * d.width + xi;
                    let (r0, r1) = (&dq[i..i + 2], &dq[i + d.width..i + d.width + 2]);
                    let top = ((r0[0] as i32) << 8) + (r0[1] as i32 - r0[0] as i32) * fx;
                    let bot = ((r1[0] as i32) << 8) + (r1[1] as i32 - r1[0] as i32) * fx;
                    ((top << 8) + (bot - top) * fy) as f32 * (1.0 / (65536.0 * 16.0))
                } else if FAST {
                    let (xi, yi) = ((txq >> 16) as usize, (tyq >> 16) as usize);
                    let (fx, fy) = (
                        (txq & 0xffff) as f32 * (1.0 / 65536.0),
                        (tyq & 0xffff) as f32 * (1.0 / 65536.0),
                    );
                    txq = txq.wrapping_add(self.tdxq);
                    tyq = tyq.wrapping_add(self.tdyq);
                    let i = yi * d.width + xi;
                    let (r0, r1) = (&d.data[i..i + 2], &d.data[i + d.width..i + d.width + 2]);
                    let top = r0[0] + fx * (r0[1] - r0[0]);
                    let bot = r1[0] + fx * (r1[1] - r1[0]);
                    top + fy * (bot - top)
                } else {
                    bilinear(&d.data, d.width, d.height, tx, ty)
                };
            }
            val = val * self.gain + self.bias;
            if MASK {
                // Along a row alpha is linear within each mask cell: refetch only on a new cell.
                let uqc = uq.max(0);
                uq = uq.wrapping_add(self.adq);
                let i0 = ((uqc >> 16) as usize).min(mask.nx - 2);
                if i0 != cell {
                    cell = i0;
                    let (r0, r1) = (
                        &mask.data[self.ar0 + i0..self.ar0 + i0 + 2],
                        &mask.data[self.ar1 + i0..self.ar1 + i0 + 2],
                    );
                    a0 = r0[0] + self.afy * (r1[0] - r0[0]);
                    slope = r0[1] + self.afy * (r1[1] - r0[1]) - a0;
                }
                let fu = ((uqc - ((i0 as i32) << 16)) as f32 * (1.0 / 65536.0)).min(1.0);
                let alpha = a0 + fu * slope;
                let o = row[k] as f32;
                val = o + alpha * (val - o);
            }
            row[k] = (val + 0.5).clamp(0.0, 255.0) as i32 as u8;
        }
    }
}

/// The feathered alpha: smoothstep of the distance to the hull of the output shape, divided by the
/// feather width, on a grid of cells about a sixth of the feather width (at most 256 per side) and
/// bilinearly interpolated. Inside a convex hull the distance to the boundary is the minimum over the
/// edges of the distance to the edge's line, so one pass over the (small) grid per edge suffices; the
/// smoothstep ramp is already smooth and needs no blur. Alpha is 0 at the hull, 1 at one feather width
/// inside it.
#[derive(Debug, Default)]
struct Mask {
    on: bool,
    data: Vec<f32>,
    nx: usize,
    ny: usize,
    /// Luma coordinates of cell (0, 0)'s centre, and 1 / cell size.
    origin: [f64; 2],
    inv_cell: f64,
    /// Hull edges as (a, b, c): a·x + b·y + c = distance inside / feather width.
    edges: Vec<[f64; 3]>,
    /// Normalized distance beyond which the interpolated alpha is exactly 1.
    full: f64,
    /// [`Mask::full_span`] of every luma row of the box, and of every chroma row.
    rows_luma: Vec<(f64, f64)>,
    rows_chroma: Vec<(f64, f64)>,
    first_row: usize,
}

impl Mask {
    fn build(&mut self, shape: &[Point], feather: f64, bx: [usize; 4], hull: &mut Vec<Point>) {
        let edges = &mut self.edges;
        self.on = false;
        if feather < 0.5 {
            return;
        }
        convex_hull(shape, hull);
        if hull.len() < 3 {
            return;
        }
        let c = crate::geometry::centroid(hull);
        edges.clear();
        for i in 0..hull.len() {
            let (a, b) = (hull[i], hull[(i + 1) % hull.len()]);
            let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
            let len = (ex * ex + ey * ey).sqrt();
            if len < 1e-9 {
                continue;
            }
            let (mut nx, mut ny) = (-ey / len, ex / len);
            if nx * (c[0] - a[0]) + ny * (c[1] - a[1]) < 0.0 {
                (nx, ny) = (-nx, -ny);
            }
            // Signed distance (positive inside) divided by the feather width.
            edges.push([
                nx / feather,
                ny / feather,
                -(nx * a[0] + ny * a[1]) / feather,
            ]);
        }
        let (w, h) = ((bx[2] - bx[0]) as f64, (bx[3] - bx[1]) as f64);
        let cell = (feather / 6.0).max(1.0).max(w / 255.0).max(h / 255.0);
        self.nx = (w / cell).ceil() as usize + 2;
        self.ny = (h / cell).ceil() as usize + 2;
        self.origin = [bx[0] as f64, bx[1] as f64];
        self.inv_cell = 1.0 / cell;
        self.data.clear();
        self.data.resize(self.nx * self.ny, f32::INFINITY);
        // Cell centres lie within cell·√2 of any point: beyond that margin all four corners of
        // the bilinear footprint are at full distance, so the interpolated alpha is exactly 1.
        self.full = 1.0 + 1.5 * cell / feather;
        for e in self.edges.iter() {
            for j in 0..self.ny {
                let py = self.origin[1] + j as f64 * cell;
                let row = &mut self.data[j * self.nx..(j + 1) * self.nx];
                // f32 over the (≤ 257-cell) row: vectorizes, and the error is far below a cell.
                let base = (e[1] * py + e[2] + e[0] * self.origin[0]) as f32;
                let step = (e[0] * cell) as f32;
                for (i, v) in row.iter_mut().enumerate() {
                    *v = v.min(base + step * i as f32);
                }
            }
        }
        for v in self.data.iter_mut() {
            let t = v.clamp(0.0, 1.0);
            *v = t * t * (3.0 - 2.0 * t);
        }
        self.on = true;
        // Spans are many (one per triangle and row): look the interval up instead of
        // intersecting every hull edge again for each.
        self.first_row = bx[1];
        let mut rows = std::mem::take(&mut self.rows_luma);
        rows.clear();
        rows.extend((bx[1]..bx[3]).map(|y| self.full_span(y as f64)));
        self.rows_luma = rows;
        let mut rows = std::mem::take(&mut self.rows_chroma);
        rows.clear();
        rows.extend((bx[1] / 2..bx[3].div_ceil(2)).map(|r| self.full_span(2.0 * r as f64 + 0.5)));
        self.rows_chroma = rows;
    }

    /// Mask coordinates of luma point (x, y) and the step per `dx` luma pixels.
    #[inline]
    fn row(&self, x: f64, y: f64, dx: f64) -> (f32, f32, f32) {
        (
            ((x - self.origin[0]) * self.inv_cell) as f32,
            ((y - self.origin[1]) * self.inv_cell) as f32,
            (dx * self.inv_cell) as f32,
        )
    }

    /// The luma x interval `[lo, hi]` of row `y` (luma) where alpha is exactly 1; all of the row
    /// when the mask is off. Inside a convex hull this is the intersection of one half-line per edge.
    /// The precomputed [`Mask::full_span`] of luma row `y` or chroma row `y` (in plane rows).
    #[inline]
    fn full_span_of_row(&self, chroma: bool, y: usize) -> (f64, f64) {
        if !self.on {
            return (f64::NEG_INFINITY, f64::INFINITY);
        }
        let (rows, first) = if chroma {
            (&self.rows_chroma, self.first_row / 2)
        } else {
            (&self.rows_luma, self.first_row)
        };
        // Rows outside the box are never drawn; an empty interval is the safe answer anyway.
        y.checked_sub(first)
            .and_then(|i| rows.get(i))
            .copied()
            .unwrap_or((1.0, 0.0))
    }

    fn full_span(&self, y: f64) -> (f64, f64) {
        if !self.on {
            return (f64::NEG_INFINITY, f64::INFINITY);
        }
        let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
        for e in &self.edges {
            // e0·x + e1·y + e2 >= full
            let r = self.full - e[1] * y - e[2];
            if e[0] > 1e-12 {
                lo = lo.max(r / e[0]);
            } else if e[0] < -1e-12 {
                hi = hi.min(r / e[0]);
            } else if r > 0.0 {
                return (1.0, 0.0);
            }
        }
        (lo, hi)
    }
}

/// Andrew's monotone chain; `out` receives the hull without repeated end point (allocation-free once
/// `out` has capacity for 2n points).
fn convex_hull(points: &[Point], out: &mut Vec<Point>) {
    out.clear();
    out.extend_from_slice(points);
    out.sort_unstable_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    out.dedup();
    let n = out.len();
    if n < 3 {
        return;
    }
    let cross = |o: Point, a: Point, b: Point| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    // Build the hull after the sorted points, in the same buffer, then move it to the front.
    for i in 0..n {
        let p = out[i];
        while out.len() >= n + 2 && cross(out[out.len() - 2], out[out.len() - 1], p) <= 0.0 {
            out.pop();
        }
        out.push(p);
    }
    let lower = out.len();
    for i in (0..n - 1).rev() {
        let p = out[i];
        while out.len() > lower && cross(out[out.len() - 2], out[out.len() - 1], p) <= 0.0 {
            out.pop();
        }
        out.push(p);
    }
    out.pop();
    out.drain(..n);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::appearance::testutil::{delaunay, synthetic_face, LIPS};
    use rand::{Rng, SeedableRng};

    const SPEC: ColorSpec = ColorSpec {
        matrix: crate::frame::ColorMatrix::Bt709,
        range: crate::frame::ColorRange::Limited,
    };

    /// A smooth, colourful photo with a face at `neutral`.
    fn photo(w: u32, h: u32) -> image::RgbImage {
        image::RgbImage::from_fn(w, h, |x, y| {
            let (x, y) = (x as f64, y as f64);
            image::Rgb([
                (150.0 + 60.0 * (x * 0.05).sin()) as u8,
                (110.0 + 50.0 * (y * 0.07).cos()) as u8,
                (90.0 + 40.0 * ((x + y) * 0.03).sin()) as u8,
            ])
        })
    }

    struct Setup {
        comp: Compositor,
        neutral: Vec<Point>,
        tex: Yuv420,
    }

    fn setup(options: CompositeOptions) -> Setup {
        let neutral = synthetic_face([80.0, 80.0], 1.2);
        let mesh = delaunay(&neutral);
        let template = Template::try_new(&neutral, &mesh, 48).unwrap();
        let texture = FaceTexture::new(&photo(160, 160), &neutral, SPEC);
        let tex = texture.image.clone();
        let comp = Compositor::new(mesh, template, texture, options).unwrap();
        Setup { comp, neutral, tex }
    }

    fn raw() -> CompositeOptions {
        CompositeOptions {
            feather: 0.0,
            color_match: false,
            mouth_from_source: false,
            color_smoothing: 0.0,
        }
    }

    /// Pixel centres at least `margin` px inside the convex polygon `ring`.
    fn inside(ring: &[Point], p: Point, margin: f64) -> bool {
        let c = crate::geometry::centroid(ring);
        (0..ring.len()).all(|i| {
            let (a, b) = (ring[i], ring[(i + 1) % ring.len()]);
            let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
            let len = (ex * ex + ey * ey).sqrt();
            let s = ((p[0] - a[0]) * ey - (p[1] - a[1]) * ex) / len;
            let sc = (c[0] - a[0]) * ey - (c[1] - a[1]) * ex;
            s * sc.signum() > margin
        })
    }

    fn noise_frame(w: usize, h: usize, seed: u64) -> Yuv420 {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut f = Yuv420::new(w, h);
        f.y.iter_mut()
            .chain(f.u.iter_mut())
            .chain(f.v.iter_mut())
            .for_each(|v| *v = rng.gen());
        f
    }

    #[test]
    fn identity_render_reproduces_the_photo() {
        let mut s = setup(raw());
        let mut frame = noise_frame(160, 160, 1);
        let bb = s
            .comp
            .render(
                &mut frame,
                None,
                &s.neutral.clone(),
                None,
                MouthSource::None,
            )
            .unwrap();
        assert!(bb.x0 >= 0.0 && bb.x1 <= 160.0);
        let ring = &s.neutral[..24];
        let mut n = 0;
        for y in 0..160 {
            for x in 0..160 {
                if inside(ring, [x as f64, y as f64], 0.5) {
                    // Identity affine: samples fall on pixel centres, exact up to f32 rounding.
                    assert!(
                        (frame.y[y * 160 + x] as i32 - s.tex.y[y * 160 + x] as i32).abs() <= 1,
                        "{x},{y}"
                    );
                    n += 1;
                }
                let (cx, cy) = (x / 2, y / 2);
                if x % 2 == 0
                    && y % 2 == 0
                    && inside(ring, [2.0 * cx as f64 + 0.5, 2.0 * cy as f64 + 0.5], 0.5)
                {
                    let i = cy * 80 + cx;
                    assert!((frame.u[i] as i32 - s.tex.u[i] as i32).abs() <= 1);
                    assert!((frame.v[i] as i32 - s.tex.v[i] as i32).abs() <= 1);
                }
            }
        }
        assert!(n > 7000, "{n}");
    }

    #[test]
    fn pixels_outside_the_box_are_untouched_and_no_holes_inside() {
        let mut s = setup(CompositeOptions::default());
        let (w, h) = (301, 203); // odd sizes: chroma planes have a half block at the edge
        let orig = noise_frame(w, h, 2);
        let mut frame = orig.clone();
        let out: Vec<Point> = s
            .neutral
            .iter()
            .map(|p| [p[0] * 1.3 + 60.0, p[1] * 1.1 + 5.0])
            .collect();
        let src: Vec<Point> = out.iter().map(|p| [p[0] + 3.0, p[1] - 2.0]).collect();
        let delta = GrayF32 {
            width: 60,
            height: 70,
            data: vec![5.0; 4200],
        };
        let bb = s
            .comp
            .render(
                &mut frame,
                Some(&src),
                &out,
                Some(&delta),
                MouthSource::SameFrame(&src),
            )
            .unwrap();
        let (x0, y0, x1, y1) = (
            bb.x0 as usize,
            bb.y0 as usize,
            bb.x1 as usize,
            bb.y1 as usize,
        );
        for y in 0..h {
            for x in 0..w {
                if !(x0..x1).contains(&x) || !(y0..y1).contains(&y) {
                    assert_eq!(frame.y[y * w + x], orig.y[y * w + x], "{x},{y}");
                }
            }
        }
        let cw = frame.chroma_width();
        for cy in 0..frame.chroma_height() {
            for cx in 0..cw {
                if !(x0 / 2..x1.div_ceil(2)).contains(&cx)
                    || !(y0 / 2..y1.div_ceil(2)).contains(&cy)
                {
                    assert_eq!(frame.u[cy * cw + cx], orig.u[cy * cw + cx]);
                    assert_eq!(frame.v[cy * cw + cx], orig.v[cy * cw + cx]);
                }
            }
        }
        // Deep inside, the frame is replaced by the smooth face: no noise pixel survives (a hole).
        let ring: Vec<Point> = out[..24].to_vec();
        let feather = 0.06 * 1.3 * 96.0;
        for y in 0..h {
            for x in 1..w - 1 {
                let q = [x as f64, y as f64];
                if inside(&ring, q, feather + 2.0) && !inside(&out[LIPS], q, -3.0) {
                    let (a, b, c) = (
                        frame.y[y * w + x - 1] as i32,
                        frame.y[y * w + x] as i32,
                        frame.y[y * w + x + 1] as i32,
                    );
                    assert!((2 * b - a - c).abs() < 30, "rough at {x},{y}: {a} {b} {c}");
                }
            }
        }
    }

    #[test]
    fn constant_delta_raises_luma_inside() {
        let mut s = setup(raw());
        let mut base = Yuv420::new(160, 160);
        s.comp
            .render(&mut base, None, &s.neutral.clone(), None, MouthSource::None)
            .unwrap();
        let mut lifted = Yuv420::new(160, 160);
        let t = s.comp.template().clone();
        let mut delta = GrayF32::new(1, 1);
        t.to_image(&vec![12.0; t.d()], &mut delta);
        s.comp
            .render(
                &mut lifted,
                None,
                &s.neutral.clone(),
                Some(&delta),
                MouthSource::None,
            )
            .unwrap();
        let ring = &s.neutral[..24];
        let mut n = 0;
        for y in 0..160 {
            for x in 0..160 {
                // The template image is zero outside its mask: stay 3 px (> 1 template px) inside.
                if inside(ring, [x as f64, y as f64], 3.0) && base.y[y * 160 + x] < 230 {
                    let d = lifted.y[y * 160 + x] as i32 - base.y[y * 160 + x] as i32;
                    assert!((d - 12).abs() <= 1, "{x},{y}: {d}");
                    n += 1;
                }
            }
        }
        assert!(n > 5000);
        assert_eq!(base.u, lifted.u, "ΔY must not touch chroma");
    }

    #[test]
    fn color_match_maps_the_target_statistics_onto_the_source() {
        let mut s = setup(CompositeOptions {
            color_match: true,
            ..raw()
        });
        // The source face is the photo with a per-channel affine change: the colour mapping must undo
        // the difference, so the render reproduces the source.
        let (g, b) = ([0.85, 1.2, 0.9], [20.0, -30.0, 25.0]);
        let mut frame = s.tex.clone();
        for (c, p) in [&mut frame.y, &mut frame.u, &mut frame.v]
            .into_iter()
            .enumerate()
        {
            p.iter_mut()
                .for_each(|v| *v = (*v as f64 * g[c] + b[c]).round() as u8);
        }
        let source = frame.clone();
        // Paint the frame's face region flat, so only the mapped photo can produce the source's stats.
        let mut rendered = frame.clone();
        rendered.y.fill(16);
        let n = s.neutral.clone();
        let want = face_stats(&source, &n, &s.comp.mesh).unwrap();
        s.comp
            .render(&mut frame, Some(&n), &n, None, MouthSource::None)
            .unwrap();
        let got = face_stats(&frame, &n, &s.comp.mesh).unwrap();
        for c in 0..3 {
            assert!(
                (got.mean[c] - want.mean[c]).abs() < 1.0,
                "mean {c}: {got:?} {want:?}"
            );
            assert!(
                (got.std[c] / want.std[c] - 1.0).abs() < 0.05,
                "std {c}: {got:?} {want:?}"
            );
        }
        // Pixelwise: within rounding of the two affine maps and the sparse estimate of the stats.
        let ring = &n[..24];
        for y in 0..160 {
            for x in 0..160 {
                if inside(ring, [x as f64, y as f64], 0.5) {
                    assert!(
                        (frame.y[y * 160 + x] as i32 - source.y[y * 160 + x] as i32).abs() <= 3
                    );
                }
            }
        }
        // Smoothing: a second, brighter source moves the state only part of the way.
        let mut s2 = setup(CompositeOptions {
            color_match: true,
            color_smoothing: 0.5,
            ..raw()
        });
        let mut f = source.clone();
        s2.comp
            .render(&mut f, Some(&n), &n, None, MouthSource::None);
        let first = s2.comp.source_stats().unwrap().mean[0];
        let mut bright = source.clone();
        bright.y.iter_mut().for_each(|v| *v = v.saturating_add(20));
        s2.comp
            .render(&mut bright, Some(&n), &n, None, MouthSource::None);
        let second = s2.comp.source_stats().unwrap().mean[0];
        assert!((second - first - 10.0).abs() < 1.0, "{first} -> {second}");
        // Extreme sources: the gain stays in range.
        let (gain, _) = color_map(
            &s.comp.target_stats(),
            &ColorStats {
                mean: [100.0; 3],
                std: [1000.0, 0.0, 10.0],
            },
        );
        assert!(gain
            .iter()
            .all(|g| (GAIN_RANGE.0..=GAIN_RANGE.1).contains(g)));
    }

    #[test]
    fn mouth_comes_from_the_source() {
        let mut s = setup(CompositeOptions {
            mouth_from_source: true,
            ..raw()
        });
        // The frame: a linear ramp, so that the translated mouth is predictable exactly.
        let mut frame = Yuv420::new(160, 160);
        for y in 0..160 {
            for x in 0..160 {
                frame.y[y * 160 + x] = (20 + x + y / 2) as u8;
            }
        }
        frame.u.fill(60);
        let orig = frame.clone();
        let n = s.neutral.clone();
        // The source's mouth is 5 px right and 3 px down of the output's: overlapping the output face,
        // so it must be read before the face is drawn.
        let src: Vec<Point> = n.iter().map(|p| [p[0] + 5.0, p[1] + 3.0]).collect();
        s.comp
            .render(&mut frame, None, &n, None, MouthSource::SameFrame(&src))
            .unwrap();
        let lips = &n[LIPS];
        let mut count = 0;
        for y in 0..160 {
            for x in 0..160 {
                if inside(lips, [x as f64, y as f64], 0.5) {
                    assert_eq!(
                        frame.y[y * 160 + x],
                        orig.y[(y + 3) * 160 + x + 5],
                        "{x},{y}"
                    );
                    count += 1;
                } else if inside(&n[..24], [x as f64, y as f64], 0.5)
                    && !inside(lips, [x as f64, y as f64], -1.5)
                {
                    assert!((frame.y[y * 160 + x] as i32 - s.tex.y[y * 160 + x] as i32).abs() <= 1);
                }
            }
        }
        assert!(count > 100, "{count}");
        let chroma_in = (0..80 * 80).filter(|&i| {
            inside(
                lips,
                [(i % 80 * 2) as f64 + 0.5, (i / 80 * 2) as f64 + 0.5],
                1.0,
            )
        });
        assert!(chroma_in.clone().count() > 20);
        assert!(chroma_in.into_iter().all(|i| frame.u[i] == 60));

        // From another image.
        let mut other = Yuv420::new(160, 160);
        other.y.fill(222);
        let mut frame = orig.clone();
        s.comp
            .render(&mut frame, None, &n, None, MouthSource::Image(&other, &src))
            .unwrap();
        let c = crate::geometry::centroid(lips);
        assert_eq!(
            frame.y[c[1].round() as usize * 160 + c[0].round() as usize],
            222
        );
    }

    #[test]
    fn obscure_leaves_no_trace() {
        let mut frame = Yuv420::new(99, 77);
        for y in 0..77 {
            for x in 0..99 {
                frame.y[y * 99 + x] = if (x / 3 + y / 3) % 2 == 0 { 16 } else { 235 };
            }
        }
        frame
            .u
            .iter_mut()
            .enumerate()
            .for_each(|(i, v)| *v = if i % 2 == 0 { 40 } else { 200 });
        let orig = frame.clone();
        let b = obscure(
            &mut frame,
            Some(BBox {
                x0: 10.3,
                y0: -5.0,
                x1: 60.0,
                y1: 40.5,
            }),
        )
        .unwrap();
        assert_eq!((b.x0, b.y0, b.x1, b.y1), (10.0, 0.0, 60.0, 42.0));
        let region: Vec<u8> = (0..42)
            .flat_map(|y| (10..60).map(move |x| (x, y)))
            .map(|(x, y)| frame.y[y * 99 + x])
            .collect();
        assert!(region.iter().all(|&v| v == region[0]), "luma not flat");
        assert!((region[0] as i32 - 125).abs() <= 3, "mean {}", region[0]);
        let cw = frame.chroma_width();
        let cr: Vec<u8> = (0..21)
            .flat_map(|y| (5..30).map(move |x| y * cw + x))
            .map(|i| frame.u[i])
            .collect();
        assert!(cr.iter().all(|&v| v == cr[0]));
        for y in 0..77 {
            for x in 0..99 {
                if !(10..60).contains(&x) || y >= 42 {
                    assert_eq!(frame.y[y * 99 + x], orig.y[y * 99 + x]);
                }
            }
        }
        // None and a non-finite region: the whole frame.
        let mut f = orig.clone();
        obscure(&mut f, None).unwrap();
        assert!(f.y.iter().all(|&v| v == f.y[0]) && f.u.iter().all(|&v| v == f.u[0]));
        let mut f = orig.clone();
        obscure(
            &mut f,
            Some(BBox {
                x0: f64::NAN,
                y0: 0.0,
                x1: 5.0,
                y1: 5.0,
            }),
        )
        .unwrap();
        assert!(f.y.iter().all(|&v| v == f.y[0]));
        assert!(obscure(
            &mut orig.clone(),
            Some(BBox {
                x0: 200.0,
                y0: 0.0,
                x1: 300.0,
                y1: 5.0
            })
        )
        .is_none());
    }

    #[test]
    fn partial_and_degenerate_faces_do_not_panic() {
        let mut s = setup(CompositeOptions::default());
        let n = s.neutral.clone();
        let mut frame = noise_frame(100, 90, 3);
        for (dx, dy) in [
            (-60.0, 0.0),
            (0.0, -70.0),
            (40.0, 30.0),
            (-79.0, -79.0),
            (15.0, 10.0),
        ] {
            let out: Vec<Point> = n.iter().map(|p| [p[0] + dx, p[1] + dy]).collect();
            let b = s
                .comp
                .render(
                    &mut frame,
                    Some(&out),
                    &out,
                    None,
                    MouthSource::SameFrame(&out),
                )
                .unwrap();
            assert!(b.x0 >= 0.0 && b.y0 >= 0.0 && b.x1 <= 100.0 && b.y1 <= 90.0);
        }
        let orig = frame.clone();
        let far: Vec<Point> = n.iter().map(|p| [p[0] + 1000.0, p[1]]).collect();
        let same = vec![[50.0, 50.0]; n.len()];
        let mut nan = n.clone();
        nan[7] = [f64::NAN, 3.0];
        let huge: Vec<Point> = n.iter().map(|p| [p[0] * 1e12, p[1] * 1e12]).collect();
        let line: Vec<Point> = n.iter().map(|p| [p[0], 40.0]).collect();
        for out in [&far, &same, &nan, &huge, &n[..10].to_vec(), &line] {
            assert!(s
                .comp
                .render(
                    &mut frame,
                    Some(out),
                    out,
                    None,
                    MouthSource::SameFrame(out)
                )
                .is_none());
        }
        assert_eq!(frame, orig, "a refused render touched the frame");
        // Bad side inputs are ignored, not fatal.
        let d = GrayF32 {
            width: 0,
            height: 0,
            data: vec![],
        };
        assert!(s
            .comp
            .render(
                &mut frame,
                Some(&nan),
                &n,
                Some(&d),
                MouthSource::SameFrame(&nan)
            )
            .is_some());
        let tiny = Yuv420::new(1, 1);
        assert!(s
            .comp
            .render(
                &mut frame,
                Some(&same),
                &n,
                None,
                MouthSource::Image(&tiny, &n)
            )
            .is_some());
    }

    #[test]
    fn convex_hull_of_the_face_is_its_outline() {
        let n = synthetic_face([0.0, 0.0], 1.0);
        let mut hull = Vec::new();
        convex_hull(&n, &mut hull);
        let mut got: Vec<Point> = hull.clone();
        let mut want: Vec<Point> = n[..24].to_vec();
        got.sort_by(|a, b| a.partial_cmp(b).unwrap());
        want.sort_by(|a, b| a.partial_cmp(b).unwrap());
        assert_eq!(got, want);
    }

    /// A larger scene for looking at: `cargo test --lib composite -- --ignored --nocapture`.
    fn big_scene(
        frame_w: usize,
        frame_h: usize,
        face_scale: f64,
    ) -> (Compositor, Yuv420, Vec<Point>, Vec<Point>, GrayF32) {
        let neutral = synthetic_face([256.0, 256.0], 3.5);
        let mesh = delaunay(&neutral);
        let template = Template::try_new(&neutral, &mesh, 128).unwrap();
        let texture = FaceTexture::new(&photo(512, 512), &neutral, SPEC);
        let comp =
            Compositor::new(mesh, template.clone(), texture, CompositeOptions::default()).unwrap();
        let mut frame = Yuv420::new(frame_w, frame_h);
        for y in 0..frame_h {
            for x in 0..frame_w {
                frame.y[y * frame_w + x] = (60 + (x / 8 + y / 8) % 2 * 80) as u8;
            }
        }
        frame.u.fill(100);
        frame.v.fill(150);
        let (c, sn) = (0.15f64.cos(), 0.15f64.sin());
        let center = [frame_w as f64 / 2.0, frame_h as f64 / 2.0];
        let out: Vec<Point> = synthetic_face([0.0, 0.0], face_scale)
            .iter()
            .enumerate()
            .map(|(i, p)| {
                // Open the mouth a little: the lower lip points move down.
                let p = if LIPS.contains(&i) && p[1] > 25.0 * face_scale {
                    [p[0], p[1] * 1.2]
                } else {
                    *p
                };
                [
                    center[0] + c * p[0] - sn * p[1],
                    center[1] + sn * p[0] + c * p[1],
                ]
            })
            .collect();
        let mut delta = GrayF32::new(1, 1);
        let vals: Vec<f32> = template
            .pixels
            .iter()
            .map(|&p| 25.0 * ((p as usize % template.width) as f32 * 0.2).sin().max(0.0))
            .collect();
        template.to_image(&vals, &mut delta);
        (comp, frame, out.clone(), out, delta)
    }

    #[test]
    #[ignore]
    fn render_png_for_inspection() {
        let (mut comp, mut frame, out, src, delta) = big_scene(640, 480, 3.2);
        comp.render(
            &mut frame,
            Some(&src),
            &out,
            Some(&delta),
            MouthSource::SameFrame(&src),
        )
        .unwrap();
        let path = std::env::temp_dir().join("fat_composite.png");
        let rgb = frame.to_rgb(SPEC);
        rgb.save(&path).unwrap();
        // The jaw edge, 4× nearest-neighbour, to look for seams.
        let crop = image::imageops::crop_imm(&rgb, 200, 300, 140, 110).to_image();
        let zoom = image::imageops::resize(&crop, 560, 440, image::imageops::FilterType::Nearest);
        zoom.save(std::env::temp_dir().join("fat_composite_jaw.png"))
            .unwrap();
        // A flat photo with a hard edge: a hole or a double blend on a shared edge would show.
        let (mut comp, mut frame, out, src, _) = big_scene(640, 480, 3.2);
        comp.texture.image.y.fill(180);
        comp.texture.image.u.fill(128);
        comp.texture.image.v.fill(128);
        comp.options = raw();
        comp.render(&mut frame, Some(&src), &out, None, MouthSource::None)
            .unwrap();
        let flat = std::env::temp_dir().join("fat_composite_flat.png");
        frame.to_rgb(SPEC).save(&flat).unwrap();
        eprintln!("wrote {} (+ _jaw, _flat)", path.display());
    }

    #[test]
    #[ignore]
    fn render_timing_500px_face_1080p() {
        let (mut comp, frame, out, src, delta) = big_scene(1920, 1080, 5.0);
        let mut f = frame.clone();
        for (name, opts, with_delta) in [
            ("default + ΔY", CompositeOptions::default(), true),
            ("default", CompositeOptions::default(), false),
            (
                "default, hard edge",
                CompositeOptions {
                    feather: 0.0,
                    ..CompositeOptions::default()
                },
                false,
            ),
            ("hard edge, no colour, no mouth", raw(), false),
        ] {
            comp.options = opts;
            // The machine is shared: report the best of 10 batches of 10 (and the median).
            let mut bb = None;
            let mut times: Vec<f64> = (0..10)
                .map(|_| {
                    let t0 = std::time::Instant::now();
                    for _ in 0..10 {
                        bb = comp.render(
                            &mut f,
                            Some(&src),
                            &out,
                            with_delta.then_some(&delta),
                            MouthSource::SameFrame(&src),
                        );
                    }
                    t0.elapsed().as_secs_f64() / 10.0 * 1e3
                })
                .collect();
            times.sort_by(f64::total_cmp);
            eprintln!(
                "render ({name}): best {:.3} ms, median {:.3} ms per frame, box {:?}",
                times[0], times[5], bb
            );
        }
    }
}

// TEMPORARY stub until the composite split lands (helper branch `composite`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ObscureStyle {
    #[default]
    Fill,
    Pixelate,
    Blur,
}

pub fn obscure_styled(frame: &mut Yuv420, region: Option<BBox>, _style: ObscureStyle) -> Option<BBox> {
    obscure(frame, region)
}
