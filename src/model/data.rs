//! Datasets: the CK+ layout and manifest CSVs, read and normalized onto the common template
//! (see docs/ARCHITECTURE.md, 'Appearance on the template' and 'The regressions').
//!
//! Loading is two passes so that no full image is ever kept: first every landmark file is read (small
//! text), the template is built from the subjects' neutral shapes (a Procrustes mean), then the images
//! are decoded on a few threads and each is reduced at once to its d luminance values on the template.
//! Bad parts of a set (an image without landmarks, a landmark file with the wrong point count, a
//! missing file, a subject without a neutral) are skipped and recorded in [`ReadSummary::skipped`];
//! only a set that cannot be read at all (no folder, no images, a malformed manifest) is an error.

use std::path::{Path, PathBuf};

use nalgebra::DMatrix;

use crate::appearance::Template;
use crate::geometry::Mesh;
use crate::Point;

mod build;
mod normalize;
mod scan;
#[cfg(test)]
mod tests;

use build::build;
pub use normalize::luma_of;
use scan::{ck_roots, scan_ckplus, scan_manifest};

/// One face normalized onto the template.
#[derive(Debug, Clone)]
pub struct Sample {
    /// The 66 landmarks aligned to the template's frame by a similarity, flattened x0, y0, x1, y1, … (v = 132).
    pub shape: Vec<f64>,
    /// Luminance (0..=255 scale) on the template's masked pixels (d values, the order of `Template::pixels`).
    pub appearance: Vec<f32>,
    pub image: PathBuf,
}

/// One subject: its neutral (the mean of its sequences' first frames, or of its neutral images) and its
/// expressive images.
#[derive(Debug, Clone)]
pub struct Subject {
    pub id: String,
    pub neutral_shape: Vec<f64>,
    pub neutral_appearance: Vec<f32>,
    /// The neutral frames that were averaged into `neutral_shape` and `neutral_appearance`.
    pub neutrals: Vec<Sample>,
    /// Expressive samples (the frames after the first of each sequence, or the non-neutral images).
    pub samples: Vec<Sample>,
    /// The expression label of each sample (CK+: the sequence folder, e.g. "001"; manifest: its column).
    pub labels: Vec<String>,
}

/// What was read, and what was skipped and why.
#[derive(Debug, Clone, Default)]
pub struct ReadSummary {
    /// Subjects kept (with at least one neutral).
    pub subjects: usize,
    /// Sequences of the kept subjects (CK+: sequence folders; manifest: distinct `sequence` values, or
    /// distinct expressions when there is no such column), neutral ones included.
    pub sequences: usize,
    /// Images read into the kept subjects (neutral and expressive).
    pub images: usize,
    pub skipped: Vec<(PathBuf, String)>,
    /// Subjects left out on purpose ([`load_except`]), in the order asked for.
    pub held_out: Vec<String>,
}

/// A dataset on a template.
pub struct Dataset {
    pub template: Template,
    /// The shape and size the template was built from (`Template::new(&mean_shape, &mesh, size)`
    /// rebuilds it exactly; a model file stores these).
    pub mean_shape: Vec<Point>,
    pub template_size: usize,
    pub subjects: Vec<Subject>,
    pub summary: ReadSummary,
}

/// Errors that stop a dataset from being read at all (per-image problems are skips, not errors).
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error("dataset {path}: no such file or folder")]
    Missing { path: PathBuf },
    #[error(
        "dataset {path}: unknown layout (expected cohn-kanade-images/ and Landmarks/ folders, \
         a manifest.csv in the folder, or a .csv manifest)"
    )]
    Layout { path: PathBuf },
    #[error("dataset {path}: no images found")]
    NoImages { path: PathBuf },
    #[error("dataset {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// `line` is 1-based.
    #[error("manifest {path} line {line}: {message}")]
    Manifest {
        path: PathBuf,
        line: usize,
        message: String,
    },
    #[error(
        "dataset {path}: no usable subject ({skipped} images or subjects skipped; first: {first})"
    )]
    NoSubjects {
        path: PathBuf,
        skipped: usize,
        first: String,
    },
    #[error("dataset {path}: --hold-out {id}: the set has no subject {id}")]
    HeldOut { path: PathBuf, id: String },
    #[error("dataset {path}: cannot build the template: {message}")]
    Template { path: PathBuf, message: String },
}

/// One image of the set before it is read.
#[derive(Debug, Clone)]
struct Entry {
    subject: String,
    /// CK+: the sequence folder; manifest: the expression.
    label: String,
    /// Groups frames into sequences (CK+: the folder; manifest: `sequence`, else the expression).
    sequence: String,
    /// Sort key within the sequence.
    order: i64,
    neutral: bool,
    image: PathBuf,
    landmarks: PathBuf,
}

/// Reads a dataset onto a template `template_size` px across; `progress` draws a bar of images
/// loaded on stderr.
///
/// The layout is detected from `path`:
/// - a `.csv` file, or a folder holding `manifest.csv`: columns `subject, expression, image,
///   landmarks` (found by name; optional `sequence`, `frame`; others ignored), paths relative to the
///   manifest's folder, rows whose expression is `neutral` are the neutrals;
/// - a folder holding `cohn-kanade-images/` and `Landmarks/` (or `cohn-kanade-images/` itself), as CK+
///   is distributed: the first image of each sequence folder is neutral, the rest are expressive and
///   labelled by the sequence folder (a sequence whose first image has no landmarks gives no neutral).
///
/// Images may be grey or colour (luminance, BT.601). Every face is aligned to the template's frame
/// by a similarity fitted on all 66 points; the template is the Procrustes mean of the subjects'
/// neutral shapes.
pub fn load(path: &Path, template_size: usize, progress: bool) -> Result<Dataset, DataError> {
    load_with(path, template_size, None, &[], progress)
}

/// Reads a dataset without the subjects `held_out` (by id), which take no part in anything, the
/// template included, so that a model trained on the rest has never seen them. An id the set does
/// not have is an error (a typo would otherwise hold out nobody).
pub fn load_except(
    path: &Path,
    template_size: usize,
    held_out: &[String],
    progress: bool,
) -> Result<Dataset, DataError> {
    load_with(path, template_size, None, held_out, progress)
}

/// Reads a dataset onto the template of another one (`like`: its mean shape, mesh and size), so
/// that the two sets' subjects can be pooled in one training (e.g. real faces and the project's
/// synthetic ones).
pub fn load_onto(path: &Path, like: &Dataset, progress: bool) -> Result<Dataset, DataError> {
    load_with(
        path,
        like.template_size,
        Some((&like.mean_shape, &like.template.mesh)),
        &[],
        progress,
    )
}

fn load_with(
    path: &Path,
    template_size: usize,
    fixed: Option<(&[Point], &Mesh)>,
    held_out: &[String],
    progress: bool,
) -> Result<Dataset, DataError> {
    if !path.exists() {
        return Err(DataError::Missing {
            path: path.to_path_buf(),
        });
    }
    let mut skipped = Vec::new();
    let entries = if path.is_file() {
        if path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("csv"))
        {
            scan_manifest(path, &mut skipped)?
        } else {
            return Err(DataError::Layout {
                path: path.to_path_buf(),
            });
        }
    } else if path.join("manifest.csv").is_file() {
        scan_manifest(&path.join("manifest.csv"), &mut skipped)?
    } else if let Some((images, landmarks)) = ck_roots(path) {
        scan_ckplus(&images, &landmarks, &mut skipped)?
    } else {
        return Err(DataError::Layout {
            path: path.to_path_buf(),
        });
    };
    let mut entries = entries;
    if let Some(id) = held_out
        .iter()
        .find(|id| !entries.iter().any(|e| &e.subject == *id))
    {
        return Err(DataError::HeldOut {
            path: path.to_path_buf(),
            id: id.clone(),
        });
    }
    entries.retain(|e| !held_out.contains(&e.subject));
    if entries.is_empty() {
        return Err(match skipped.first() {
            None => DataError::NoImages {
                path: path.to_path_buf(),
            },
            Some((p, why)) => DataError::NoSubjects {
                path: path.to_path_buf(),
                skipped: skipped.len(),
                first: format!("{}: {why}", p.display()),
            },
        });
    }
    let mut d = build(path, entries, skipped, template_size, fixed, progress)?;
    d.summary.held_out = held_out.to_vec();
    Ok(d)
}

/// The changes of a subject's samples relative to its neutral: X_Δ (v×n, shapes) and Y_Δ (d×n,
/// appearance), one column per sample in `s.samples` order.
pub fn subject_deltas(s: &Subject) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = s.samples.len();
    let (v, d) = (s.neutral_shape.len(), s.neutral_appearance.len());
    let x = DMatrix::from_fn(v, n, |r, c| {
        s.samples[c].shape.get(r).copied().unwrap_or(f64::NAN) - s.neutral_shape[r]
    });
    let y = DMatrix::from_fn(d, n, |r, c| {
        f64::from(s.samples[c].appearance.get(r).copied().unwrap_or(f32::NAN))
            - f64::from(s.neutral_appearance[r])
    });
    (x, y)
}

/// Flattens points to x0, y0, x1, y1, …
pub fn flatten(points: &[Point]) -> Vec<f64> {
    points.iter().flat_map(|p| [p[0], p[1]]).collect()
}

/// Groups a flattened shape back into points.
pub fn unflatten(values: &[f64]) -> Vec<Point> {
    values.chunks_exact(2).map(|c| [c[0], c[1]]).collect()
}
