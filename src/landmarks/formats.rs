//! Readers (and a writer) for OpenFace 2.x CSV, iBUG `.pts` and CK+ `_landmarks.txt`.

use std::path::Path;

use super::{LandmarkError, LandmarkRow, LandmarkTrack};
use crate::Point;

/// Reads an OpenFace 2.x CSV (columns found by name; `face_id` optional; `frame` 1-based).
pub fn read_openface_csv(path: &Path) -> Result<Vec<LandmarkRow>, LandmarkError> {
    let _ = path;
    unimplemented!("landmarks helper")
}

/// Reads an iBUG `.pts` file; returns 66 points.
pub fn read_pts(path: &Path) -> Result<Vec<Point>, LandmarkError> {
    let _ = path;
    unimplemented!("landmarks helper")
}

/// Reads a CK+ `_landmarks.txt` file (68 lines `x y`); returns 66 points.
pub fn read_ckplus(path: &Path) -> Result<Vec<Point>, LandmarkError> {
    let _ = path;
    unimplemented!("landmarks helper")
}

/// Reads one shape from `.pts`, CK+ `.txt`, or a one-row CSV, chosen by content.
pub fn read_shape(path: &Path) -> Result<Vec<Point>, LandmarkError> {
    let _ = path;
    unimplemented!("landmarks helper")
}

pub(super) fn load_track(path: &Path) -> Result<LandmarkTrack, LandmarkError> {
    let _ = path;
    unimplemented!("landmarks helper")
}

pub fn write_openface_csv(path: &Path, rows: &[LandmarkRow]) -> Result<(), LandmarkError> {
    let _ = (path, rows);
    unimplemented!()
}

pub fn write_pts(path: &Path, points: &[Point]) -> Result<(), LandmarkError> {
    let _ = (path, points);
    unimplemented!()
}
