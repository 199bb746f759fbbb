//! The shipped appearance model (STUB: filled by the model's work): what `fat target` personalizes a
//! user's photo with unless `--model none`.

use crate::model::file::{Model, ModelError};

/// The embedded model, `None` when this build ships none.
pub fn default_model() -> Result<Option<Model>, ModelError> {
    Ok(None)
}
