//! Before the work: is a target's photo near the person in the video? An output is nearer its
//! source than the target's photo is (it has the source's pose, expressions, skin tone and mouth
//! interior), so a target that already looks like the source to the recognizer makes outputs that
//! are re-identified (measured on the seven Obama clips, both landmark paths: London 038, 0.73 from
//! Obama, re-identified in 45 of 500 sampled frames, up to 52% of one clip's; 033, 0.76 away, in 1 of
//! 500; five targets 0.81–0.88 away, in none of 2,500). `fat deidentify` warns before it starts; `fat audit` then names the cause if
//! the output fails.
//!
//! The source's identity is the embedding of the main face (the still-photo search's) in one frame
//! near the start ([`FRAMES`]): each frame more costs a search, for a check that only has to tell a
//! look-alike from a stranger (it adds about 0.7 s to a run, the model's load included).

use std::path::{Path, PathBuf};

use super::AuditError;
use crate::geometry::BBox;
use crate::recognize::{self, FaceRecognizer, RecognizeError};
use crate::track::{landmarks68_of_image, TrackerConfig};
use crate::video::Decoder;

fn video_err(input: &str, e: crate::video::VideoError) -> AuditError {
    AuditError::Video {
        path: input.to_string(),
        message: e.to_string(),
    }
}

/// The frames (0-based) whose main face makes the source's identity.
pub const FRAMES: [u64; 1] = [15];

/// The distance of each target's photo to the main face of `input`, in the order given; `None`
/// when the face recognition model is not installed or no face is found in the sampled frames.
pub fn target_distances(
    input: &str,
    input_format: Option<&str>,
    targets: &[PathBuf],
) -> Result<Option<Vec<f64>>, AuditError> {
    let mut recognizer = match FaceRecognizer::open(None) {
        Ok(r) => r,
        Err(RecognizeError::ModelMissing { .. }) => return Ok(None),
        Err(e) => return Err(e.into()),
    };
    let tracker = TrackerConfig::default();
    let mut decoder = Decoder::open(input, input_format).map_err(|e| video_err(input, e))?;
    let color = decoder.info().color;
    let last = FRAMES[FRAMES.len() - 1];
    let mut found = Vec::new();
    while let Some(f) = decoder.next_frame(None).map_err(|e| video_err(input, e))? {
        if FRAMES.contains(&f.index) {
            let whole = BBox {
                x0: 0.0,
                y0: 0.0,
                x1: f.image.width as f64,
                y1: f.image.height as f64,
            };
            if let Some((rgb, _, _)) = super::draw::rgb_crop(&f.image, color, &whole) {
                if let Ok(face) = landmarks68_of_image(&rgb, &tracker) {
                    if let Ok(face) = <[crate::Point; 68]>::try_from(face) {
                        let (w, h) = (rgb.width() as usize, rgb.height() as usize);
                        found.extend(recognizer.embed_rgb(rgb.as_raw(), w, h, &[face], None)?);
                    }
                }
            }
        }
        if f.index >= last {
            break;
        }
    }
    let Some(identity) = recognize::mean(&found) else {
        return Ok(None);
    };
    targets
        .iter()
        .map(|t| {
            super::target::embedding(Path::new(t), &mut recognizer, &tracker)
                .map(|e| recognize::distance(&e, &identity))
        })
        .collect::<Result<Vec<f64>, AuditError>>()
        .map(Some)
}
