//! Compositing (see docs/ARCHITECTURE.md, 'Compositing'): the target's photo warped triangle by
//! triangle into the frame at the transferred shape, plus the predicted luminance change, feathered
//! into the frame, with the mouth interior taken from the source and the skin colour adapted; and
//! obscuring for frames that cannot be replaced ('Privacy fails closed' there).
//!
//! Everything happens in the frame's own YUV 4:2:0 planes ('Speed' there): luma at full resolution,
//! chroma at half resolution with each chroma sample at the centre of its 2×2 luma block, i.e. at
//! the luma point (2c + 0.5, 2r + 0.5) (pixel centres at integer points, as in
//! [`crate::appearance::template`]). Each destination triangle is scanline-rasterized once per
//! plane with the shared fill rule, so no pixel is missed or blended twice on shared edges; the
//! photo is sampled bilinearly through one affine map per triangle. The rasterizer's and warp's
//! scratch buffers are kept and reused from frame to frame; the per-face bookkeeping around them
//! (`pipeline/composite.rs`, the privacy gate) still allocates small vectors per face per frame.
//!
//! This file holds the [`Compositor`] and the order of one render; each step has its own file: the
//! colour statistics and match (`colour.rs`), the feathered hull mask (`mask.rs`), the source's mouth
//! interior (`mouth.rs`), the warp into the planes (`warp.rs`), and obscuring (`obscure.rs`, with its
//! blur in `blur.rs`).

mod blur;
mod colour;
mod forehead;
mod mask;
mod mouth;
mod obscure;
mod warp;

#[cfg(test)]
mod tests;

pub use colour::{face_stats, ColorStats, GAIN_RANGE};
pub use mouth::MouthSource;
pub use obscure::{obscure, obscure_styled, ObscureStyle};

use crate::appearance::{GrayF32, Template};
use crate::frame::{ColorSpec, Yuv420};
use crate::geometry::{BBox, Mesh};
use crate::Point;
use forehead::{strip_photo, Forehead, PHOTO_HEIGHT};
use mask::Mask;
use warp::{warp_face, Face, Source, View};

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
    /// How far above the brows the target's forehead is drawn, in inter-ocular distances at the
    /// middle of the face (0 = stop at the brows; see `forehead.rs`).
    pub forehead: f64,
}

/// The default [`CompositeOptions::forehead`].
pub const FOREHEAD: f64 = 0.9;

impl Default for CompositeOptions {
    fn default() -> Self {
        CompositeOptions {
            feather: 0.06,
            color_match: true,
            mouth_from_source: true,
            color_smoothing: 0.85,
            forehead: FOREHEAD,
        }
    }
}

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

/// Renders the target face into frames, reusing its buffers from frame to frame.
#[derive(Debug)]
pub struct Compositor {
    mesh: Mesh,
    /// The strip above the brows (None when the mesh has no top boundary over the brows), and
    /// `mesh` with the strip's triangles of the current frame.
    forehead: Option<Forehead>,
    full: Mesh,
    /// ΔY's weights on the template when the strip is drawn ([`Forehead::taper`]), and the
    /// tapered ΔY of the current frame.
    taper: Option<Vec<f32>>,
    tapered: GrayF32,
    /// The photo blurred across, which the strip is drawn from (see [`strip_photo`]).
    strip_photo: Option<Yuv420>,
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
    /// The output and photo shapes with the forehead's points.
    out_ext: Vec<Point>,
    photo_ext: Vec<Point>,
    strip: Vec<[usize; 3]>,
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
        let forehead = Forehead::of(&mesh, min_points);
        let taper = forehead
            .as_ref()
            .and_then(|f| f.taper(&template.shape, template.width, template.height));
        let strip_photo = forehead
            .as_ref()
            .map(|_| strip_photo(&texture.image, &texture.neutral));
        Ok(Compositor {
            full: mesh.clone(),
            taper,
            tapered: GrayF32::new(0, 0),
            strip_photo,
            mesh,
            forehead,
            template,
            texture,
            options,
            target_stats,
            source_ema: None,
            min_points,
            mask: Mask::default(),
            hull: Vec::new(),
            out_ext: Vec::new(),
            photo_ext: Vec::new(),
            strip: Vec::new(),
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
        let at = self.place(frame, out_shape)?;
        // Colour first: the source skin must be measured before the face is overwritten.
        let colour = self.color_gain_bias(frame, source_shape);
        self.draw_face(frame, &at, colour, delta_y, mouth);
        let [x0, y0, x1, y1] = at.bx;
        Some(BBox {
            x0: x0 as f64,
            y0: y0 as f64,
            x1: x1 as f64,
            y1: y1 as f64,
        })
    }

    /// Where the face at `out_shape` goes in `frame`, with its forehead's points (`out_ext`,
    /// `photo_ext`, and the mesh with the strip when it is drawn); `None` when it cannot be drawn
    /// (see [`Compositor::render`]).
    fn place(&mut self, frame: &Yuv420, out_shape: &[Point]) -> Option<Placed> {
        let (fw, fh) = (frame.width, frame.height);
        if fw == 0 || fh == 0 || frame.y.len() < fw * fh || out_shape.len() < self.min_points {
            return None;
        }
        let (cw, ch) = (frame.chroma_width(), frame.chroma_height());
        if frame.u.len() < cw * ch || frame.v.len() < cw * ch {
            return None;
        }
        let face = BBox::of(out_shape)?;
        let size = face.width().max(face.height());
        if face.width() < 1.0 || face.height() < 1.0 || size > 64.0 * (fw.max(fh) as f64) {
            return None;
        }
        let with_forehead = self.extend_forehead(out_shape);
        let bb = BBox::of(&self.out_ext)?;
        if !meets(&bb, fw, fh) {
            return None;
        }
        let bx = even_box(&bb, 1.0, 2.0, fw, fh)?;
        Some(Placed {
            bx,
            size,
            with_forehead,
        })
    }

    /// The forehead's points on the output (`out_ext`) and on the photo (`photo_ext`), and the mesh
    /// with its strip (`full`), when it is drawn (`true`); else the shapes as they are.
    fn extend_forehead(&mut self, out_shape: &[Point]) -> bool {
        let h = self.options.forehead;
        let with_forehead = match &self.forehead {
            Some(f) => {
                h > 0.0
                    && f.extend(out_shape, h, &mut self.out_ext, Some(&mut self.strip))
                    && f.extend(
                        &self.texture.neutral,
                        h * PHOTO_HEIGHT,
                        &mut self.photo_ext,
                        None,
                    )
            }
            None => false,
        };
        if with_forehead {
            let n = self.mesh.len();
            self.full.triangles.truncate(n);
            self.full.triangles.extend_from_slice(&self.strip);
            self.full.mouth.truncate(n);
            self.full.mouth.resize(self.full.triangles.len(), false);
        } else {
            self.out_ext.clear();
            self.out_ext.extend_from_slice(out_shape);
            self.photo_ext.clear();
            self.photo_ext.extend_from_slice(&self.texture.neutral);
        }
        with_forehead
    }

    /// Draws the face placed `at` into `frame`: the photo with the colour map `(gain, bias)`, ΔY
    /// (tapered under the forehead's strip), the mouth from `mouth` when asked, under the feathered
    /// mask.
    fn draw_face(
        &mut self,
        frame: &mut Yuv420,
        at: &Placed,
        (gain, bias): ([f64; 3], [f64; 3]),
        delta_y: Option<&GrayF32>,
        mouth: MouthSource,
    ) {
        let with_forehead = at.with_forehead;
        // The mouth source, copied out of the frame when it is the frame itself.
        let mouth = if self.options.mouth_from_source {
            mouth::select(
                frame,
                mouth,
                &self.mesh,
                self.min_points,
                &mut self.mouth_copy,
            )
        } else {
            None
        };

        // Feathered mask over the box, at reduced resolution.
        let feather = self.options.feather.max(0.0) * at.size;
        self.mask
            .build(&self.out_ext, feather, at.bx, &mut self.hull);

        let photo = Source {
            view: View::of(&self.texture.image, 0, 0),
            points: &self.photo_ext,
            gain: gain.map(|g| g as f32),
            bias: bias.map(|b| b as f32),
        };
        // With the strip drawn, ΔY tapers to zero at the brows, where the strip's (none) begins.
        let delta_y = match (delta_y, &self.taper) {
            (Some(d), Some(w)) if with_forehead && d.data.len() == w.len() => {
                self.tapered.width = d.width;
                self.tapered.height = d.height;
                self.tapered.data.clear();
                self.tapered
                    .data
                    .extend(d.data.iter().zip(w).map(|(v, w)| v * w));
                Some(&self.tapered)
            }
            (d, _) => d,
        };
        let mesh = if with_forehead {
            &self.full
        } else {
            &self.mesh
        };
        let strip = self.strip_photo.as_ref().map(|img| Source {
            view: View::of(img, 0, 0),
            points: &self.photo_ext,
            gain: photo.gain,
            bias: photo.bias,
        });
        let face = Face {
            mesh,
            out_shape: &self.out_ext,
            photo: &photo,
            mouth: mouth.as_ref(),
            strip: strip
                .as_ref()
                .filter(|_| with_forehead)
                .map(|s| (s, self.mesh.len())),
            delta: delta_y.map(|d| (d, &self.template.shape[..])),
        };
        warp_face(frame, at.bx, &face, &mut self.dq, &self.mask);
    }
}

/// Where [`Compositor::render`] draws a face: its even box (see there), its size (the longer side
/// of its box, px), and whether its forehead's strip is drawn.
struct Placed {
    bx: [usize; 4],
    size: f64,
    with_forehead: bool,
}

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

/// Whether a box overlaps the frame's area `[0, w) × [0, h)` (in the pixel-centre sense: a box
/// that ends before the first pixel centre, or starts after the last, misses it).
fn meets(b: &BBox, w: usize, h: usize) -> bool {
    b.x1 >= 0.0 && b.y1 >= 0.0 && b.x0 <= (w - 1) as f64 && b.y0 <= (h - 1) as f64
}
