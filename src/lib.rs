//! # fat — Facial Action Transfer for de-identification
//!
//! An implementation of Huang & De la Torre, *Facial Action Transfer with Personalized Bilinear
//! Regression*: the facial actions of a source person (per-frame landmarks) are transferred to a target
//! person of whom we have one neutral photo, and the target's face, performing the source's expressions,
//! replaces the source's face in the video.
//!
//! The data flow (see `docs/ARCHITECTURE.md`, 'Stages') is mirrored by the modules:
//!
//! ```text
//! video::decode ─▶ landmarks (per-frame source shape) ─▶ geometry (pose + shape transfer, Eq. 1–2)
//!   ─▶ appearance (y_Δ = B_t A_tᵀ Δx on the template) ─▶ composite (target face into the frame)
//!   ─▶ video::encode
//! ```
//!
//! [`pipeline`] runs those stages on their own threads joined by bounded channels; [`target`] is the
//! personalized target file that holds everything the per-frame work needs; [`synth`] renders synthetic
//! faces for the samples and tests. Only [`video`] touches FFmpeg. [`audit`] checks an output
//! afterwards with models of its own: is anyone re-identifiable, is any face left, were the
//! expressions kept.

pub mod animate;
pub mod appearance;
pub mod audit;
pub mod batch;
pub mod builtin;
pub mod composite;
pub mod container;
pub mod detect;
pub mod frame;
pub mod geometry;
pub mod landmarks;
pub mod live;
pub mod model;
pub mod outfile;
pub mod pipeline;
pub mod preview;
pub mod privacy;
pub mod raster;
pub mod recognize;
pub mod review;
mod shim_status;
pub mod synth;
pub mod target;
#[cfg(test)]
mod test_env;
pub mod track;
pub mod video;
pub mod warnings;

/// A 2-D point in pixel coordinates: `[x, y]`, x to the right, y down.
pub type Point = [f64; 2];

/// Number of landmarks in the paper's 66-point scheme, the one used everywhere inside `fat`.
pub const N_POINTS: usize = 66;
