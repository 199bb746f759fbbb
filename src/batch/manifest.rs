//! The plan of a batch, `OUTDIR/.fat-batch/manifest.json`: what every runner (the local pool, a
//! Slurm array task, a Kubernetes pod, GNU parallel) reads to know what item `--index I` is.
//!
//! It holds the `fat` binary (absolute, so that a job script on a cluster node runs the same one),
//! the de-identification settings as `fat deidentify` flags (every one, with its value) and the files
//! they name, what the batch makes as a whole ([`BatchSettings`], which its runners register with in
//! `.fat-batch/runs/`), whether `--strict` and `--verify-inputs` were given, and one item per video:
//! input and output (absolute), the path relative to the output folder, its targets and its landmark
//! file. Items are sorted by that relative path, so the same inputs give the same
//! indices. Each run that plans the batch (`fat deidentify DIR -o OUT`, `fat batch submit`) writes it
//! anew; completion records are kept per relative path, not per index.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::runs::BatchSettings;
use super::{BatchError, Layout};

/// The manifest's format version (another one is refused with a clear message). 2: every flag with
/// its value, the files they name, the batch's settings, `--verify-inputs`.
pub const VERSION: u32 = 2;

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
    /// `fat deidentify` flags shared by every item (`--preset=veryfast`, `--min-face=48`, …): every
    /// one that has a value, given or default.
    pub settings: Vec<String>,
    /// The files that `settings` name (`--dlib-model`), absolute.
    pub flag_files: Vec<PathBuf>,
    /// What the batch makes, as its runners register it ([`super::runs`]).
    pub batch: BatchSettings,
    /// `--strict`: an item that warned makes its run exit 1 (its output and record are kept).
    pub strict: bool,
    /// `--verify-inputs`: an item is done only if its input's content hash is the record's.
    pub verify_inputs: bool,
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
        let parse = |message: String| BatchError::Parse {
            path: path.display().to_string(),
            message,
        };
        let value: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| parse(format!("not a batch manifest: {e}")))?;
        // The version first: another version's fields may not parse.
        let version = value.get("version").and_then(|v| v.as_u64());
        if version != Some(u64::from(VERSION)) {
            return Err(BatchError::Plan(format!(
                "{}: manifest version {} (this fat reads version {VERSION}): plan the batch again \
                 with this fat (`fat batch plan` or `fat batch submit` with the same inputs, or \
                 `fat deidentify DIR -o OUTDIR/`)",
                path.display(),
                version.map_or_else(|| "missing".into(), |v| v.to_string())
            )));
        }
        let m: Manifest = serde_json::from_value(value)
            .map_err(|e| parse(format!("not a batch manifest: {e}")))?;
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
