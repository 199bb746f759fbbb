//! Datasets: the CK+ layout and manifest CSVs, read and normalized onto the common template.

use std::path::PathBuf;

use crate::appearance::Template;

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
    /// Expressive samples (the frames after the first of each sequence, or the non-neutral images).
    pub samples: Vec<Sample>,
    /// The expression label of each sample (CK+: the sequence folder, e.g. "001"; manifest: its column).
    pub labels: Vec<String>,
}

/// What was read, and what was skipped and why.
#[derive(Debug, Clone, Default)]
pub struct ReadSummary {
    pub subjects: usize,
    pub sequences: usize,
    pub images: usize,
    pub skipped: Vec<(PathBuf, String)>,
}

/// A dataset on a template.
pub struct Dataset {
    pub template: Template,
    pub subjects: Vec<Subject>,
    pub summary: ReadSummary,
}
