//! The per-frame work between landmarks and compositing, for one source and one target: pose
//! normalization, shape transfer, placement at the source's pose, and the predicted appearance change.
//!
//! With S_n the source's neutral, S_f a source frame and T_n the target's neutral (photo pixels):
//!
//! 1. P_f = the similarity S_n → S_f fitted on the stable points (the head pose of the frame);
//!    S'_f = P_f⁻¹(S_f) is the frame's expression with the pose removed (see
//!    docs/ARCHITECTURE.md, 'Mesh and pose').
//! 2. X̃ = shape transfer of (S_n → S'_f) onto T_n (Eq. 1–2), in the target photo's pixels.
//! 3. The face is placed in the frame by A (the similarity T_n → S_n over all points) and then P_f:
//!    frame shape = P_f(A(X̃)).
//! 4. Δx = N'(X̃) − N(T_n) with N, N' the similarities T_n, X̃ → template shape (each fitted on its
//!    own, as the training data are normalized); y_Δ = B_t (A_tᵀ Δx).

use crate::appearance::template::GrayF32;
use crate::appearance::{AppearanceError, Predictor, Template};
use crate::geometry::transfer::PreparedSource;
use crate::geometry::{GeometryError, ShapeTransfer, Similarity, STABLE_POINTS};
use crate::Point;

mod adjust;

/// One frame's geometry.
#[derive(Debug, Clone, Default)]
pub struct Animated {
    /// The target's shape performing the frame's expression, in target photo pixels.
    pub target_shape: Vec<Point>,
    /// The same shape placed at the source's pose, in frame pixels.
    pub frame_shape: Vec<Point>,
    /// The template-normalized shape change (x0, y0, x1, y1, …).
    pub dx: Vec<f64>,
}

/// The precomputed per-(source, target) state.
pub struct Animator {
    transfer: ShapeTransfer,
    prepared: PreparedSource,
    source_neutral: Vec<Point>,
    target_neutral: Vec<Point>,
    align: Similarity,
    template_shape: Vec<Point>,
    template_neutral: Vec<Point>,
    /// The target face's downward axis (perpendicular to its eye line), for the adjustments.
    target_down: Point,
    /// The neutral lid openings of source and target, for [`adjust::close_blinks`].
    lids: adjust::Lids,
}

impl Animator {
    /// Prepares the transfer from a source whose neutral is `source_neutral` to a target.
    pub fn new(
        mesh: &crate::geometry::Mesh,
        target_neutral: &[Point],
        template: &Template,
        source_neutral: &[Point],
    ) -> Result<Animator, GeometryError> {
        let transfer = ShapeTransfer::new(mesh, target_neutral)?;
        let prepared = transfer.prepare_source(source_neutral)?;
        let align = Similarity::fit(target_neutral, source_neutral, None).ok_or_else(|| {
            GeometryError::Degenerate("cannot align the target to the source".into())
        })?;
        let to_template =
            Similarity::fit(target_neutral, &template.shape, None).ok_or_else(|| {
                GeometryError::Degenerate("cannot align the target to the template".into())
            })?;
        let template_neutral = to_template.apply_all(target_neutral);
        Ok(Animator {
            transfer,
            prepared,
            source_neutral: source_neutral.to_vec(),
            target_neutral: target_neutral.to_vec(),
            align,
            template_shape: template.shape.clone(),
            template_neutral,
            target_down: crate::geometry::neutral::down_axis(target_neutral).unwrap_or([0.0, 1.0]),
            lids: adjust::Lids::new(source_neutral, target_neutral),
        })
    }

    /// Replaces the source's neutral (live runs refine it as frames arrive); on error the animator is
    /// unchanged.
    pub fn set_source_neutral(&mut self, source_neutral: &[Point]) -> Result<(), GeometryError> {
        let prepared = self.transfer.prepare_source(source_neutral)?;
        let align =
            Similarity::fit(&self.target_neutral, source_neutral, None).ok_or_else(|| {
                GeometryError::Degenerate("cannot align the target to the source".into())
            })?;
        self.prepared = prepared;
        self.align = align;
        self.lids = adjust::Lids::new(source_neutral, &self.target_neutral);
        self.source_neutral.clear();
        self.source_neutral.extend_from_slice(source_neutral);
        Ok(())
    }

    /// The source neutral in use.
    pub fn source_neutral(&self) -> &[Point] {
        &self.source_neutral
    }

    /// The geometry of one frame from its source landmarks (frame pixels).
    pub fn shape(&self, source_frame: &[Point], out: &mut Animated) -> Result<(), GeometryError> {
        let pose = Similarity::fit(&self.source_neutral, source_frame, Some(STABLE_POINTS))
            .ok_or_else(|| GeometryError::Degenerate("cannot fit the head pose".into()))?;
        let unpose = pose.inverse();
        let normalized: Vec<Point> = source_frame.iter().map(|p| unpose.apply(*p)).collect();
        self.transfer
            .transfer_prepared(&self.prepared, &normalized, &mut out.target_shape)?;
        adjust::uncross_lips(&mut out.target_shape, self.target_down);
        adjust::close_blinks(
            &mut out.target_shape,
            &normalized,
            &self.lids,
            self.target_down,
        );
        let place = pose.compose(&self.align);
        out.frame_shape.clear();
        out.frame_shape
            .extend(out.target_shape.iter().map(|p| place.apply(*p)));
        // Δx as in training (model::data): each shape aligned to the template on its own by a
        // similarity over all points, minus the aligned neutral.
        out.dx.clear();
        let align =
            Similarity::fit(&out.target_shape, &self.template_shape, None).ok_or_else(|| {
                GeometryError::Degenerate("cannot align the transferred shape".into())
            })?;
        for (p, n) in out.target_shape.iter().zip(&self.template_neutral) {
            let q = align.apply(*p);
            out.dx.push(q[0] - n[0]);
            out.dx.push(q[1] - n[1]);
        }
        Ok(())
    }
}

/// The luminance change that `predictor` gives for a frame's shape change, as a template image; false
/// (and `out` untouched) for a zero predictor (direct warp). Live runs switch predictors with this.
/// A predictor that does not fit the template or the shape change is an error (see
/// [`Predictor::check_fits`]), never a silent direct warp.
pub fn predict_appearance(
    predictor: &Predictor,
    animated: &Animated,
    template: &Template,
    scratch: &mut Vec<f32>,
    values: &mut Vec<f32>,
    out: &mut GrayF32,
) -> Result<bool, AppearanceError> {
    if predictor.is_zero() {
        return Ok(false);
    }
    predictor.check_fits(template.d(), 2 * crate::N_POINTS)?;
    values.resize(predictor.d, 0.0);
    predictor.predict(&animated.dx, scratch, values)?;
    if out.width != template.width || out.height != template.height {
        *out = GrayF32 {
            width: template.width,
            height: template.height,
            data: vec![0.0; template.width * template.height],
        };
    }
    template.to_image(values, out);
    Ok(true)
}

/// The Copy baseline (Liu et al.'s expression ratio images, in the paper's comparison): the source's
/// own appearance change — its frame warped onto the template, minus its neutral frame warped there —
/// laid on the target as it is. It carries the source's wrinkles, not the target's.
pub struct CopyAppearance {
    neutral: Vec<f32>,
    crop: GrayF32,
    shifted: Vec<Point>,
    values: Vec<f32>,
}

/// The luma of the box around `shape` (grown by 20%, clipped to the image) as a float image, and the
/// shape moved into the box's coordinates.
fn crop_luma(
    img: &crate::frame::Yuv420,
    shape: &[Point],
    crop: &mut GrayF32,
    shifted: &mut Vec<Point>,
) -> bool {
    let Some(b) = crate::geometry::BBox::of(shape) else {
        return false;
    };
    let b = b.grown(1.2);
    let x0 = b.x0.floor().max(0.0) as usize;
    let y0 = b.y0.floor().max(0.0) as usize;
    let x1 = (b.x1.ceil().max(0.0) as usize).min(img.width);
    let y1 = (b.y1.ceil().max(0.0) as usize).min(img.height);
    if x1 <= x0 + 2 || y1 <= y0 + 2 {
        return false;
    }
    let (w, h) = (x1 - x0, y1 - y0);
    crop.width = w;
    crop.height = h;
    crop.data.clear();
    for y in y0..y1 {
        crop.data.extend(
            img.y[y * img.width + x0..y * img.width + x1]
                .iter()
                .map(|&v| v as f32),
        );
    }
    shifted.clear();
    shifted.extend(shape.iter().map(|p| [p[0] - x0 as f64, p[1] - y0 as f64]));
    true
}

impl CopyAppearance {
    /// From the source's neutral frame and its landmarks.
    pub fn new(
        template: &Template,
        neutral_frame: &crate::frame::Yuv420,
        neutral_shape: &[Point],
    ) -> Option<CopyAppearance> {
        let mut c = CopyAppearance {
            neutral: vec![0.0; template.d()],
            crop: GrayF32 {
                width: 0,
                height: 0,
                data: Vec::new(),
            },
            shifted: Vec::new(),
            values: vec![0.0; template.d()],
        };
        if !crop_luma(neutral_frame, neutral_shape, &mut c.crop, &mut c.shifted) {
            return None;
        }
        template.warp_from(&c.crop, &c.shifted, &mut c.neutral);
        Some(c)
    }

    /// The source frame's change as a template image; false when the face is not in the frame.
    pub fn appearance(
        &mut self,
        template: &Template,
        frame: &crate::frame::Yuv420,
        shape: &[Point],
        out: &mut GrayF32,
    ) -> bool {
        if !crop_luma(frame, shape, &mut self.crop, &mut self.shifted) {
            return false;
        }
        self.values.resize(template.d(), 0.0);
        template.warp_from(&self.crop, &self.shifted, &mut self.values);
        for (v, n) in self.values.iter_mut().zip(&self.neutral) {
            *v -= n;
        }
        if out.width != template.width || out.height != template.height {
            *out = GrayF32 {
                width: template.width,
                height: template.height,
                data: vec![0.0; template.width * template.height],
            };
        }
        template.to_image(&self.values, out);
        true
    }
}
