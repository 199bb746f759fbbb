//! The composite stage: every face of the frame drawn as its target or obscured (see
//! docs/ARCHITECTURE.md, 'Compositing' and 'Privacy fails closed'), then the whole frame when its
//! faces' places are unknown.
//!
//! Faces are drawn first and obscured after, so that where a drawn face and a fill overlap, the
//! fill wins. A face is drawn only when it lies inside the frame: a face partly outside it (leaving
//! or entering at an edge) is obscured, its visible part fully covered, rather than drawn with a
//! mesh torn at the edge. Faces without a target are obscured in the `--others` style (fill by
//! default); every failure (no usable landmarks, a face that cannot be drawn) is filled flat. A fill
//! whose boxes all miss the frame means the face's place is wrong: the whole frame is filled.

use std::collections::BTreeMap;

use crate::composite::{obscure_styled, CompositeOptions, Compositor, MouthSource, ObscureStyle};
use crate::geometry::BBox;
use crate::privacy::{Cover, Decision, Rejection};

use super::setup::TargetKit;
use super::{FaceStatus, Frame, StageError};

/// A face box grown by this much is the region obscured for a face known by its landmarks (they
/// span brows to chin: the forehead and hair above them, and the ears, are inside it).
pub(crate) const FACE_GROW: f64 = 1.8;

/// The region obscured for a face known by its landmarks (brows to chin, jaw to jaw): the box grown
/// [`FACE_GROW`] times about its centre, and half its height more upwards (the forehead and the hair
/// above the brows).
pub(crate) fn head(b: BBox) -> BBox {
    let g = b.grown(FACE_GROW);
    BBox {
        y0: g.y0 - 0.5 * b.height(),
        ..g
    }
}

/// The composite stage of a run: one compositor per face drawn (its colour match follows that face).
pub(crate) struct CompositeStage<'a> {
    kits: &'a [TargetKit],
    options: CompositeOptions,
    others: ObscureStyle,
    compositors: BTreeMap<i64, (usize, Compositor)>,
}

impl<'a> CompositeStage<'a> {
    pub(crate) fn new(
        kits: &'a [TargetKit],
        options: CompositeOptions,
        others: ObscureStyle,
    ) -> CompositeStage<'a> {
        CompositeStage {
            kits,
            options,
            others,
            compositors: BTreeMap::new(),
        }
    }

    fn compositor(&mut self, id: i64, t: usize) -> Result<&mut Compositor, StageError> {
        let stale = self.compositors.get(&id).is_none_or(|(ct, _)| *ct != t);
        if stale {
            let kit = &self.kits[t];
            let c = Compositor::new(
                kit.target.mesh.clone(),
                kit.template.clone(),
                kit.texture.clone(),
                self.options,
            )
            .map_err(|e| StageError::Target {
                target: kit.target.name.clone(),
                source: e.into(),
            })?;
            self.compositors.insert(id, (t, c));
        }
        Ok(&mut self.compositors.get_mut(&id).expect("inserted above").1)
    }

    pub(crate) fn apply(&mut self, f: &mut Frame) -> Result<(), StageError> {
        let (w, h) = (f.image.width, f.image.height);
        if f.cut {
            self.compositors
                .values_mut()
                .for_each(|(_, c)| c.reset_color());
        }
        if f.whole_frame.is_none() {
            self.draw(f)?;
            self.obscure(f);
        }
        if f.whole_frame.is_some() {
            obscure_styled(&mut f.image, None, ObscureStyle::Fill);
            let all = BBox {
                x0: 0.0,
                y0: 0.0,
                x1: w as f64,
                y1: h as f64,
            };
            for slot in f.faces.iter_mut() {
                slot.status = FaceStatus::Obscured;
                slot.touched.clear();
                slot.touched.push(all);
            }
        }
        Ok(())
    }

    /// Draws the faces that have a target and a shape inside the frame; the others are marked for
    /// [`CompositeStage::obscure`].
    fn draw(&mut self, f: &mut Frame) -> Result<(), StageError> {
        let (w, h) = (f.image.width, f.image.height);
        for i in 0..f.faces.len() {
            let slot = &f.faces[i];
            let (Some(t), Some(src), true) = (
                slot.target,
                slot.decision.shape(),
                slot.status != FaceStatus::Obscured,
            ) else {
                continue;
            };
            let src_box = BBox::of(src);
            let out_box = BBox::of(&slot.animated.frame_shape);
            let inside = |b: Option<BBox>| b.is_some_and(|b| b.grown(1.1).inside(w, h, 0.0));
            if !inside(src_box) || !inside(out_box) {
                tracing::debug!(
                    frame = f.index,
                    ?src_box,
                    ?out_box,
                    "face at the edge: obscured"
                );
                let cover = match (src_box, out_box) {
                    (Some(a), Some(b)) => Cover::Boxes(vec![head(a), b]),
                    (Some(a), None) => Cover::Boxes(vec![head(a)]),
                    _ => Cover::Frame,
                };
                let slot = &mut f.faces[i];
                slot.decision = Decision::Obscure(cover, Rejection::Edge);
                slot.status = FaceStatus::Obscured;
                continue;
            }
            let compositor = self.compositor(f.faces[i].id, t)?;
            let slot = &mut f.faces[i];
            let src = slot.decision.shape().expect("checked above");
            let delta = slot.has_delta.then_some(&slot.delta);
            match compositor.render(
                &mut f.image,
                Some(src),
                &slot.animated.frame_shape,
                delta,
                MouthSource::SameFrame(src),
            ) {
                Some(touched) => slot.touched.push(touched),
                None => {
                    // The face could not be drawn: fail closed.
                    let cover = src_box.map_or(Cover::Frame, |b| Cover::Boxes(vec![head(b)]));
                    slot.decision = Decision::Obscure(cover, Rejection::Degenerate);
                    slot.status = FaceStatus::Obscured;
                }
            }
        }
        Ok(())
    }

    /// Obscures every face marked obscured.
    fn obscure(&mut self, f: &mut Frame) {
        let mut whole = None;
        for slot in f
            .faces
            .iter_mut()
            .filter(|s| s.status == FaceStatus::Obscured)
        {
            // Faces without a target in the chosen style; a face that should have been drawn, flat.
            let style = if slot.target.is_none() {
                self.others
            } else {
                ObscureStyle::Fill
            };
            let boxes = match &slot.decision {
                Decision::Obscure(Cover::Frame, r) => {
                    whole.get_or_insert(*r);
                    continue;
                }
                Decision::Obscure(Cover::Boxes(b), _) => b.clone(),
                // A face seen well that has no target.
                Decision::Replace(p) | Decision::Hold(p, _) => match BBox::of(p) {
                    Some(b) => vec![head(b)],
                    None => {
                        whole.get_or_insert(Rejection::Invalid);
                        continue;
                    }
                },
            };
            let mut any = false;
            for b in boxes {
                if let Some(t) = obscure_styled(&mut f.image, Some(b), style) {
                    slot.touched.push(t);
                    any = true;
                }
            }
            if !any {
                // Every box missed the frame: the face's place is not where the boxes say.
                whole.get_or_insert(slot.decision.rejection().unwrap_or(Rejection::Invalid));
            }
        }
        if whole.is_some() {
            f.whole_frame = whole;
        }
    }
}
