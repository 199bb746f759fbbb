//! Appearance on the common template (see docs/ARCHITECTURE.md, 'Appearance on the template'): the
//! template and its warp tables, the personalized predictor y_Δ = B_t (A_tᵀ Δx), and the rasterizer
//! shared with compositing.

pub mod predictor;
pub(crate) mod raster;
pub mod template;
#[cfg(test)]
pub(crate) mod testutil;

pub use predictor::Predictor;
pub use template::{GrayF32, Template};

/// Errors of the template and predictor.
#[derive(Debug, thiserror::Error)]
pub enum AppearanceError {
    #[error("template: size {size} px, expected 8..={max}")]
    TemplateSize { size: usize, max: usize },
    #[error("template: {0}")]
    Shape(String),
    #[error("template: mesh {0}")]
    Mesh(String),
    #[error("predictor: maps {values} shape values but the template has {points} points ({} values)", 2 * points)]
    PredictorPoints { values: usize, points: usize },
    #[error("predictor: predicts {pixels} pixels but the template has {template}")]
    PredictorPixels { pixels: usize, template: usize },
    #[error("predictor: {what} has {got} values, expected {expected}")]
    PredictorSize {
        what: &'static str,
        got: usize,
        expected: usize,
    },
}
