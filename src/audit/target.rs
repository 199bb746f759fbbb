//! The target's identity for `--target`: the embedding of a photo (its face found by the built-in
//! tracker's still-photo search) or of a `.fatt` file's or a built-in target's (`builtin:NAME`)
//! photo (at its stored landmarks).

use std::path::Path;

use super::AuditError;
use crate::landmarks::to_ibug68;
use crate::recognize::{Embedding, Face68, FaceRecognizer};
use crate::target::Target;
use crate::track::{landmarks68_of_image, TrackerConfig};

/// The embedding of the face of the target at `path`.
pub fn embedding(
    path: &Path,
    recognizer: &mut FaceRecognizer,
    tracker: &TrackerConfig,
) -> Result<Embedding, AuditError> {
    let err = |message: String| AuditError::Target {
        path: path.to_path_buf(),
        message,
    };
    let is_fatt = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("fatt"));
    let builtin = path
        .to_str()
        .and_then(|p| p.strip_prefix(crate::builtin::BUILTIN_PREFIX));
    let (photo, face): (image::RgbImage, Vec<crate::Point>) = if is_fatt || builtin.is_some() {
        let t = match builtin {
            Some(name) => crate::builtin::load(name).map_err(|e| err(e.to_string()))?,
            None => Target::load(path).map_err(|e| err(e.to_string()))?,
        };
        if t.neutral.len() != crate::N_POINTS {
            return Err(err(format!(
                "{} landmarks, expected {}",
                t.neutral.len(),
                crate::N_POINTS
            )));
        }
        let face = to_ibug68(&t.neutral);
        (t.photo, face)
    } else {
        let photo = image::open(path)
            .map_err(|e| err(format!("not a readable photo or .fatt file: {e}")))?
            .to_rgb8();
        let face = landmarks68_of_image(&photo, tracker).map_err(|e| err(e.to_string()))?;
        (photo, face)
    };
    let face: Face68 = face
        .try_into()
        .map_err(|v: Vec<_>| err(format!("{} landmarks, expected 68", v.len())))?;
    let (w, h) = (photo.width() as usize, photo.height() as usize);
    let found = recognizer.embed_rgb(photo.as_raw(), w, h, &[face], None)?;
    Ok(found[0])
}
