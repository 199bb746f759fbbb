//! A target personalized by a trained model, as it is built: the model's
//! template and mesh, and the personal and generic predictors it gives for the target's one neutral
//! photo. Here, with the training code, so that `target` (the file format and the kit a run draws
//! with) does not depend on training.

use super::file::{Model, ModelError};
use crate::target::{ModelKind, Target, TargetError};
use crate::Point;

impl Model {
    /// Builds a target personalized by a trained model: the model's template and mesh, and its
    /// personal and generic predictors (direct warp stays available).
    pub fn target(
        &self,
        name: &str,
        photo: &image::RgbImage,
        landmarks: &[Point],
    ) -> Result<Target, TargetError> {
        let mut t = Target::from_photo_with(
            name,
            photo,
            landmarks,
            self.template_shape.clone(),
            self.template_size,
            self.mesh.clone(),
        )?;
        let luma = super::data::luma_of(&image::DynamicImage::ImageRgb8(t.photo.clone()));
        let (personal, generic) = self.personalize(&luma, &t.neutral).map_err(|e| match e {
            ModelError::Personalize(source) => TargetError::ZeroPredictor {
                kind: ModelKind::Personal,
                source: source.into(),
            },
            e => TargetError::Build(e.to_string()),
        })?;
        let hint = "the model predicts nothing";
        generic
            .require_nonzero("the generic model", 0.0, hint)
            .map_err(|source| TargetError::ZeroPredictor {
                kind: ModelKind::Generic,
                source: source.into(),
            })?;
        // Below a millionth of the generic map, the personal one is zero in all but name.
        personal
            .require_nonzero("the personalized predictor", 1e-6 * generic.norm(), hint)
            .map_err(|source| TargetError::ZeroPredictor {
                kind: ModelKind::Personal,
                source: source.into(),
            })?;
        let direct = t.predictors.remove(0);
        let build = |e: super::regress::SizeMismatch| TargetError::Build(e.to_string());
        t.predictors = vec![
            (ModelKind::Personal, personal.to_predictor().map_err(build)?),
            (ModelKind::Generic, generic.to_predictor().map_err(build)?),
            direct,
        ];
        Ok(t)
    }
}
