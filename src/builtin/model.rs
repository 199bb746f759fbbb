//! The shipped appearance model: what `fat target` personalizes a user's photo with unless
//! `--model none`, and what the built-in targets carry.
//!
//! It is `builtin/model/london.fatm`, embedded in the binary: a model trained by `fat train` on the
//! Face Research Lab London Set (DeBruine & Jones 2017, doi:10.6084/m9.figshare.5047666.v5,
//! CC BY 4.0; the images were used for training, none of them ships) with some of its subjects held
//! out (see [`provenance`]), written in the compact format (`model::file::compact`: only what
//! personalizing a target needs, the large matrices quantized to 16 bits). docs/appearance-model.md
//! has the command that trained it, its evaluation, and what it does and does not improve.

use crate::model::file::{Model, ModelError, Provenance};

/// The embedded file.
static BYTES: &[u8] = include_bytes!("../../builtin/model/london.fatm");

/// The predictor a target personalized with the shipped model should draw by default: Generic,
/// because on London subjects held out by subject the Personal predictor of this model is not
/// better than the Generic one (docs/appearance-model.md: one smile a person gives Personal
/// nothing to learn from). Both are in every such target (`--method personal` picks the other).
pub const PREFERRED: crate::target::ModelKind = crate::target::ModelKind::Generic;

/// How messages name it.
pub const NAME: &str = "shipped London model";

/// The path errors name it by (it is embedded, not read from there).
fn path() -> &'static std::path::Path {
    std::path::Path::new("builtin/model/london.fatm")
}

/// The embedded model, `None` when this build ships none. A shipped file that does not load (it
/// is checked like any model file: framing, sizes, no rank-0 or zero regressions) is an error.
pub fn default_model() -> Result<Option<Model>, ModelError> {
    if BYTES.is_empty() {
        return Ok(None);
    }
    Model::from_bytes(BYTES, path()).map(Some)
}

/// Where the shipped model comes from: the data's credit, the subjects held out of its training,
/// and the command that trained it (`None` when this build ships no model).
pub fn provenance() -> Result<Option<Provenance>, ModelError> {
    if BYTES.is_empty() {
        return Ok(None);
    }
    crate::model::file::compact::provenance(BYTES, path())
}

/// The embedded file's size in bytes.
pub fn size() -> usize {
    BYTES.len()
}
