//! Appearance on the common template (DESIGN §4–5): the template and its warp tables, the
//! personalized predictor y_Δ = B_t (A_tᵀ Δx), and luminance/colour helpers.

pub mod predictor;
pub mod template;

pub use predictor::Predictor;
pub use template::Template;
