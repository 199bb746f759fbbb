//! The built-in targets: face averages of several people of the Face Research Lab London Set
//! (DeBruine & Jones 2017, doi:10.6084/m9.figshare.5047666.v5, CC BY 4.0; the images were
//! averaged), none of them recognizable as any of its contributors, so that `fat deidentify VIDEO
//! -o OUT` needs no photo of a consenting person. The pool is embedded in the binary from
//! `builtin/targets/` (an `index.json` and one `.fatt` a target), and [`model`] is the shipped
//! appearance model that `fat target` personalizes users' photos with.
//!
//! Why averages: a de-identification target must be a face that is nobody. A face average of
//! several people is photoreal in the face region (the only part fat draws) and, when its
//! contributors are chosen by measurement, is not recognized as any of them by a face recognizer;
//! the London set's licence allows adapted copies with credit, and its subjects consented to
//! altered use. No single person's photo, crop, landmarks or embedding ships: only the averages,
//! their averaged landmarks, and the sex classifier (a model trained on the set).
//!
//! The pieces: [`average`] (the face average itself), [`london`] (reading the set), [`sex`] (the
//! classifier), [`build`] (`fat targets build`: the search for contributor groups by measurement
//! and the files it writes). docs/builtin-targets.md has the figures.

pub mod average;
pub mod build;
pub mod london;
pub mod model;
pub mod search;
pub mod sex;

use std::path::Path;
use std::sync::OnceLock;

use serde::{Deserialize, Serialize};

use crate::target::{Target, TargetError};
use crate::Point;

/// How a built-in target is named on the command line and in reports: `builtin:NAME`.
pub const BUILTIN_PREFIX: &str = "builtin:";

/// The pool as shipped: `builtin/targets/` of the source tree, embedded at compile time.
static FILES: include_dir::Dir = include_dir::include_dir!("$CARGO_MANIFEST_DIR/builtin/targets");

/// The credit that every output made from the London set carries.
pub const CREDIT: &str = "Face Research Lab London Set: DeBruine, L. & Jones, B. (2017), \
    doi:10.6084/m9.figshare.5047666.v5, licensed CC BY 4.0";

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
    /// The smallest recognizer distance from the average of the same people's smiles
    /// (`NAME_smile.png`) to any London photo; `None` when the smile average is not shipped (it
    /// came nearer than 0.65 to a London photo: only the neutral average, which fat draws, ships).
    #[serde(default)]
    pub smile_min_distance: Option<f64>,
    /// The smile average's 66 landmarks in `NAME_smile.png` pixels (averaged landmarks: no single
    /// person's); empty without a smile.
    #[serde(default)]
    pub smile_landmarks: Vec<Point>,
}

/// A linear classifier of apparent sex on recognizer embeddings, trained on the London set.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SexClassifier {
    /// Positive scores are female.
    pub weights: Vec<f32>,
    pub bias: f32,
    /// Its leave-one-person-out accuracy on the London set.
    pub loo_accuracy: f64,
    /// The accuracy of these weights on the London neutral photos (which it was fitted on).
    #[serde(default)]
    pub neutral_accuracy: f64,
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
    #[error(
        "built-in targets: this build has none (builtin/targets/index.json is missing or empty)"
    )]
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
    static POOL: OnceLock<Result<Pool, Option<String>>> = OnceLock::new();
    match POOL.get_or_init(|| parse_pool(FILES.get_file("index.json").map(|f| f.contents()))) {
        Ok(p) => Ok(p),
        Err(None) => Err(BuiltinError::Empty),
        Err(Some(m)) => Err(BuiltinError::Invalid(m.clone())),
    }
}

/// The pool described by an `index.json`'s bytes, checked: `Err(None)` when there is none or it
/// lists no target, `Err(Some(why))` when it is not a valid pool.
fn parse_pool(index: Option<&[u8]>) -> Result<Pool, Option<String>> {
    let pool: Pool = serde_json::from_slice(index.ok_or(None)?)
        .map_err(|e| Some(format!("index.json: {}", crate::container::json_error(&e))))?;
    if pool.targets.is_empty() {
        return Err(None);
    }
    let mut names = std::collections::HashSet::new();
    for e in &pool.targets {
        let ok_name = !e.name.is_empty()
            && e.name
                .chars()
                .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-');
        if !ok_name || !names.insert(e.name.as_str()) {
            return Err(Some(format!(
                "index.json: bad or repeated name {:?}",
                e.name
            )));
        }
    }
    Ok(pool)
}

/// The embedded target `name`.
pub fn load(name: &str) -> Result<Target, BuiltinError> {
    let pool = pool()?;
    if !pool.targets.iter().any(|e| e.name == name) {
        return Err(BuiltinError::Unknown {
            name: name.to_string(),
        });
    }
    let file = format!("{name}.fatt");
    let bytes = embedded(&file)
        .ok_or_else(|| BuiltinError::Invalid(format!("{file} is listed but not embedded")))?;
    Ok(Target::from_bytes(
        bytes,
        Path::new(&format!("builtin:{name}")),
    )?)
}

/// An embedded file of the pool by name (`NAME.fatt`, `NAME.png`, `NAME_smile.png`, `index.json`,
/// `CREDITS.md`).
pub fn embedded(file: &str) -> Option<&'static [u8]> {
    FILES.get_file(file).map(|f| f.contents())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn index_errors_are_clear() {
        assert_eq!(parse_pool(None).unwrap_err(), None);
        let empty =
            br#"{"targets": [], "sex_classifier": {"weights": [], "bias": 0, "loo_accuracy": 0}}"#;
        assert_eq!(parse_pool(Some(empty)).unwrap_err(), None);
        let bad = parse_pool(Some(b"{")).unwrap_err().unwrap();
        assert!(bad.contains("index.json"), "{bad}");
        let entry = r#"{"name": "NAME", "sex": "female", "contributors": ["1"], "ages": [20, 30],
            "min_distance": 0.7, "embedding": []}"#;
        let twice = format!(
            r#"{{"targets": [{e}, {e}], "sex_classifier": {{"weights": [], "bias": 0, "loo_accuracy": 0}}}}"#,
            e = entry.replace("NAME", "ava")
        );
        assert!(parse_pool(Some(twice.as_bytes()))
            .unwrap_err()
            .unwrap()
            .contains("repeated"));
        let upper = twice.replacen("ava", "Ava/..", 1);
        assert!(parse_pool(Some(upper.as_bytes())).is_err());
        let one = twice.replacen(&format!(", {}", entry.replace("NAME", "ava")), "", 1);
        assert_eq!(parse_pool(Some(one.as_bytes())).unwrap().targets.len(), 1);
    }

    #[test]
    fn an_unknown_name_is_an_error() {
        match load("no-such-target") {
            Err(BuiltinError::Unknown { name }) => assert_eq!(name, "no-such-target"),
            Err(BuiltinError::Empty) => {}
            other => panic!("{other:?}"),
        }
    }
}
