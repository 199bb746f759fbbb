//! The plan of a batch, `OUTDIR/.fat-batch/manifest.json`: what every runner (the local pool, a
//! Slurm array task, a Kubernetes pod, GNU parallel) reads to know what item `--index I` is.
//!
//! It holds the `fat` binary (absolute, so that a job script on a cluster node runs the same one),
//! the de-identification settings as `fat deidentify` flags, whether `--strict` was given, and one
//! item per video: input and output (absolute), the path relative to the output folder, its targets
//! and its landmark file. Items are sorted by that relative path, so the same inputs give the same
//! indices. Each run that plans the batch (`fat deidentify DIR -o OUT`, `fat batch submit`) writes it
//! anew; completion records are kept per relative path, not per index.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::{BatchError, Layout};

/// The manifest's format version (a newer one is refused with a clear message).
pub const VERSION: u32 = 1;

/// One video of a batch.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Eq)]
pub struct Item {
    /// The input video (absolute).
    pub input: PathBuf,
    /// The output's path relative to the output folder (the input's below its folder).
    pub rel: PathBuf,
    /// The output video (absolute).
    pub output: PathBuf,
    /// The `--target` files, in the order faces take them (empty: every face obscured).
    pub targets: Vec<PathBuf>,
    /// The landmark file (`--landmarks-suffix`), or `None` for the built-in tracker.
    pub landmarks: Option<PathBuf>,
}

/// The plan: see the module docs.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Manifest {
    pub version: u32,
    /// The `fat` binary that runs the items.
    pub fat: PathBuf,
    /// The output folder (absolute).
    pub outdir: PathBuf,
    /// `fat deidentify` flags shared by every item (`--preset`, `--min-face`, …), as given.
    pub settings: Vec<String>,
    /// `--strict`: an item that warned makes its run exit 1 (its output and record are kept).
    pub strict: bool,
    pub items: Vec<Item>,
}

impl Manifest {
    /// Writes the manifest into the batch's state folder (created).
    pub fn save(&self, layout: &Layout) -> Result<(), BatchError> {
        super::record::write_json(&layout.manifest(), self)
    }

    /// Reads the manifest of the batch in `outdir`.
    pub fn load(outdir: &Path) -> Result<Manifest, BatchError> {
        let path = Layout::new(outdir).manifest();
        let text = std::fs::read_to_string(&path).map_err(|e| {
            BatchError::Plan(format!(
                "{}: {e}: is {} the output folder of a batch? (`fat deidentify DIR -o OUTDIR/` \
                 or `fat batch submit … -o OUTDIR` makes one)",
                path.display(),
                outdir.display()
            ))
        })?;
        let m: Manifest = serde_json::from_str(&text).map_err(|e| BatchError::Parse {
            path: path.display().to_string(),
            message: format!("not a batch manifest: {e}"),
        })?;
        if m.version != VERSION {
            return Err(BatchError::Plan(format!(
                "{}: manifest version {} (this fat reads version {VERSION}): plan the batch again \
                 with this fat",
                path.display(),
                m.version
            )));
        }
        Ok(m)
    }

    /// The item at `index`, or an error that says how many there are.
    pub fn item(&self, index: usize) -> Result<&Item, BatchError> {
        self.items.get(index).ok_or_else(|| {
            BatchError::Plan(format!(
                "--index {index}: the batch in {} has {} items (0 ..= {})",
                self.outdir.display(),
                self.items.len(),
                self.items.len().saturating_sub(1)
            ))
        })
    }

    pub fn layout(&self) -> Layout {
        Layout::new(&self.outdir)
    }
}
