//! The appearance stage: the predicted (or, for the Copy baseline, measured) luminance change of
//! each drawn face, y_Δ = B_t (A_tᵀ Δx) on its target's template (see docs/ARCHITECTURE.md,
//! 'Appearance on the template'). A live run can switch the method while it runs (`current` indexes
//! each target's list of methods).

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use crate::animate::CopyAppearance;

use super::setup::TargetKit;
use super::{FaceStatus, Frame, Method, StageError};

/// The appearance stage of a run.
pub(crate) struct AppearanceStage<'a> {
    kits: &'a [TargetKit],
    current: Arc<AtomicUsize>,
    shown: usize,
    /// The Copy baseline's neutral per face: given up front (the neutral frame of a file), or taken
    /// from the face's first drawn frame after switching to Copy.
    copy: BTreeMap<i64, CopyAppearance>,
    scratch: Vec<f32>,
    values: Vec<f32>,
}

impl<'a> AppearanceStage<'a> {
    /// `copy`: Copy baselines measured before the run, per face id.
    pub(crate) fn new(
        kits: &'a [TargetKit],
        current: Arc<AtomicUsize>,
        copy: BTreeMap<i64, CopyAppearance>,
    ) -> AppearanceStage<'a> {
        AppearanceStage {
            kits,
            shown: current.load(Ordering::Relaxed),
            current,
            copy,
            scratch: Vec::new(),
            values: Vec::new(),
        }
    }

    pub(crate) fn apply(&mut self, f: &mut Frame) -> Result<(), StageError> {
        let i = self.current.load(Ordering::Relaxed);
        if i != self.shown {
            // A switch of method: the Copy neutrals are taken again from the next frames.
            self.shown = i;
            self.copy.clear();
        }
        if f.cut {
            self.copy.clear();
        }
        for slot in f.faces.iter_mut() {
            slot.has_delta = false;
            let Some(kit) = slot.target.map(|t| &self.kits[t]) else {
                continue;
            };
            if slot.status == FaceStatus::Obscured || kit.methods.is_empty() {
                continue;
            }
            let Some(src) = slot.decision.shape() else {
                continue;
            };
            let (method, predictor) = &kit.methods[i % kit.methods.len()];
            slot.has_delta = match method {
                Method::Copy => {
                    let c = self.copy.entry(slot.id);
                    let c = match c {
                        std::collections::btree_map::Entry::Occupied(o) => Some(o.into_mut()),
                        std::collections::btree_map::Entry::Vacant(v) => {
                            CopyAppearance::new(&kit.template, &f.image, src).map(|c| v.insert(c))
                        }
                    };
                    c.is_some_and(|c| c.appearance(&kit.template, &f.image, src, &mut slot.delta))
                }
                Method::Model(_) => crate::animate::predict_appearance(
                    predictor,
                    &slot.animated,
                    &kit.template,
                    &mut self.scratch,
                    &mut self.values,
                    &mut slot.delta,
                )
                .map_err(|e| StageError::Target {
                    target: kit.target.name.clone(),
                    source: e.into(),
                })?,
            };
        }
        Ok(())
    }
}
