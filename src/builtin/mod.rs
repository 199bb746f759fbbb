//! The built-in targets: face averages of several people of the Face Research Lab London Set
//! (DeBruine & Jones 2017, doi:10.6084/m9.figshare.5047666.v5, CC BY 4.0; the images were
//! averaged), none of them recognizable as any of its contributors, so that `fat deidentify VIDEO
//! -o OUT` needs no photo of a consenting person. The pool is embedded in the binary from
//! `builtin/targets/` (an `index.json` and one `.fatt` a target), and [`model`] is the shipped
//! appearance model that `fat target` personalizes users' photos with.
//!
//! STUB: the interface below is fixed; the pool's builder (`fat targets build`) fills it.

pub mod model;

use serde::{Deserialize, Serialize};

use crate::target::{Target, TargetError};

/// The apparent sex of a face (the London set's recorded sex of the people averaged).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Sex {
    Female,
    Male,
}

/// One built-in target, as `builtin/targets/index.json` describes it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Entry {
    /// Its name (`--target builtin:NAME`), also the file stem of its `.fatt` and `.png`.
    pub name: String,
    pub sex: Sex,
    /// The London ids of the people averaged.
    pub contributors: Vec<String>,
    /// The youngest and oldest contributor's age.
    pub ages: (u32, u32),
    /// The smallest recognizer distance from the average to any London photo (neutral or smile).
    pub min_distance: f64,
    /// The recognizer's embedding of the average's neutral photo.
    pub embedding: Vec<f32>,
}

/// A linear classifier of apparent sex on recognizer embeddings, trained on the London set.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SexClassifier {
    /// Positive scores are female.
    pub weights: Vec<f32>,
    pub bias: f32,
    /// Its leave-one-person-out accuracy on the London set.
    pub loo_accuracy: f64,
}

impl SexClassifier {
    pub fn classify(&self, e: &[f32]) -> Sex {
        let s: f32 = self.bias + self.weights.iter().zip(e).map(|(w, x)| w * x).sum::<f32>();
        if s > 0.0 {
            Sex::Female
        } else {
            Sex::Male
        }
    }
}

/// The pool: every built-in target and the sex classifier.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Pool {
    pub targets: Vec<Entry>,
    pub sex_classifier: SexClassifier,
}

/// Errors of the built-in pool.
#[derive(Debug, thiserror::Error)]
pub enum BuiltinError {
    #[error("built-in targets: this build has none (builtin/targets/index.json is missing or empty)")]
    Empty,
    #[error("built-in targets: no target named {name:?} (`fat targets` lists them)")]
    Unknown { name: String },
    #[error("built-in targets: {0}")]
    Invalid(String),
    #[error(transparent)]
    Target(#[from] TargetError),
}

/// The embedded pool.
pub fn pool() -> Result<&'static Pool, BuiltinError> {
    Err(BuiltinError::Empty)
}

/// The embedded target `name`.
pub fn load(name: &str) -> Result<Target, BuiltinError> {
    Err(BuiltinError::Unknown {
        name: name.to_string(),
    })
}
