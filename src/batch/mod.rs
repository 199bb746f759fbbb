//! Archives: de-identifying many videos, on one machine or as a cluster's job array.
//!
//! A batch is planned once and then run item by item, by whatever hands out the items:
//!
//! - [`discover`] finds the videos of the inputs (files, and folders searched recursively by
//!   extension), each with the relative path that its output keeps under the output folder.
//! - [`target_map`] reads `--target-map map.csv`: which target each video gets (by a glob on its
//!   relative path or by a participant id), so that one person keeps one replacement face.
//! - [`plan`] checks everything that can be checked before any work (targets, landmark files)
//!   and makes the manifest.
//! - [`manifest`] is the plan, written to `OUTDIR/.fat-batch/manifest.json`: the `fat` binary, the
//!   de-identification settings (as `fat deidentify` flags) and one item per video (input, output,
//!   targets, landmark file). Every runner reads the items from it by index.
//! - [`record`] says whether an item is done: its completion record (fat's version, input size and
//!   modification time, the settings and their hash, output size and time, the run's report) is
//!   written only after the output is committed, so a killed run leaves no record and the next run
//!   redoes the item; a record of another fat or of other settings is redone too. [`digest`]
//!   hashes the targets' contents and the settings (and, with `--verify-inputs`, the inputs').
//! - [`lock`] makes an item safe to run twice at once (two array tasks, a retry beside a straggler):
//!   a lock file created exclusively, refreshed while the item runs, taken over once stale.
//! - [`runs`] keeps two batches with different settings off one output folder: each batch at work
//!   registers in `.fat-batch/runs/` (refreshed and stale as a lock is), and a batch whose settings
//!   differ from one registered before it refuses before any work.
//! - [`job`] runs one item: a child `fat deidentify` process (a crash or a panic of one video cannot
//!   take the others down), its progress read from its stdout, its log and its record kept.
//! - [`pool`] runs the pending items on this machine with `--jobs N` workers, a progress bar and
//!   Ctrl-C handling; [`slurm`] writes the job script and submits the pending items as a Slurm job
//!   array whose tasks each run `fat batch run OUTDIR --index I`.
//! - [`status`] counts the items done, failed, running and pending; [`report`] sums the per-video
//!   reports into the batch report; [`progress`] is the child's side of the progress pipe.
//!
//! Everything a batch keeps is under `OUTDIR/.fat-batch/` ([`Layout`]); the outputs themselves mirror
//! the inputs' relative paths in `OUTDIR`.

pub mod digest;
pub mod discover;
pub mod job;
pub mod lock;
pub mod manifest;
pub mod plan;
pub mod pool;
pub mod progress;
pub mod record;
pub mod report;
pub mod runs;
pub mod slurm;
pub mod status;
pub mod target_map;

use std::path::{Path, PathBuf};

/// The folder under the output folder where a batch keeps its state.
pub const STATE_DIR: &str = ".fat-batch";

/// This fat's version, kept in every completion record: a record of another version is redone.
pub const FAT_VERSION: &str = env!("CARGO_PKG_VERSION");

/// The review page of an output (`clip.mp4` → `clip.mp4.html`, beside it): what a batch that
/// audits (`--audit`) writes for each video, and what the batch's page links to.
pub fn review_page(output: &std::path::Path) -> std::path::PathBuf {
    let mut name = output.as_os_str().to_os_string();
    name.push(".html");
    name.into()
}

/// Whether the batch's settings audit each video (`--audit`).
pub fn audits(settings: &[String]) -> bool {
    settings.iter().any(|a| a == "--audit")
}

/// Why a batch cannot be planned or run.
#[derive(Debug, thiserror::Error)]
pub enum BatchError {
    #[error("{0}")]
    Plan(String),
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    Out(#[from] crate::outfile::OutError),
    #[error("{path}: {message}")]
    Parse { path: String, message: String },
    /// Another batch with other settings is at work on the output folder ([`runs`]).
    #[error("{0}")]
    Conflict(String),
}

impl BatchError {
    pub(crate) fn io(path: &Path) -> impl FnOnce(std::io::Error) -> BatchError + '_ {
        move |source| BatchError::Io {
            path: path.display().to_string(),
            source,
        }
    }
}

/// Where a batch keeps its files under `OUTDIR/.fat-batch/`.
#[derive(Debug, Clone)]
pub struct Layout {
    /// The output folder (absolute).
    pub outdir: PathBuf,
}

impl Layout {
    pub fn new(outdir: &Path) -> Layout {
        Layout {
            outdir: outdir.to_path_buf(),
        }
    }

    pub fn state(&self) -> PathBuf {
        self.outdir.join(STATE_DIR)
    }

    pub fn manifest(&self) -> PathBuf {
        self.state().join("manifest.json")
    }

    pub fn script(&self) -> PathBuf {
        self.state().join("job.sh")
    }

    /// Where the batches at work on this folder register ([`runs`]).
    pub fn runs(&self) -> PathBuf {
        self.state().join("runs")
    }

    pub fn logs(&self) -> PathBuf {
        self.state().join("logs")
    }

    /// The completion record of the item whose output is `OUTDIR/rel`.
    pub fn record(&self, rel: &Path) -> PathBuf {
        with_suffix(&self.state().join("done").join(rel), ".json")
    }

    pub fn failure(&self, rel: &Path) -> PathBuf {
        with_suffix(&self.state().join("failed").join(rel), ".json")
    }

    pub fn lock(&self, rel: &Path) -> PathBuf {
        with_suffix(&self.state().join("locks").join(rel), ".lock")
    }

    /// The item's last log (the stderr of its `fat deidentify`).
    pub fn item_log(&self, rel: &Path) -> PathBuf {
        with_suffix(&self.logs().join("items").join(rel), ".log")
    }

    /// Where the item's `fat deidentify --report` is written before it goes into the record.
    pub fn work_report(&self, rel: &Path) -> PathBuf {
        with_suffix(&self.state().join("work").join(rel), ".report.json")
    }
}

/// `path` with `suffix` appended to its file name (`a/b.mp4` + `.json` = `a/b.mp4.json`).
fn with_suffix(path: &Path, suffix: &str) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(suffix);
    PathBuf::from(s)
}

/// Creates the folder that `path` will be written into.
pub(crate) fn make_parent(path: &Path) -> Result<(), BatchError> {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => {
            std::fs::create_dir_all(p).map_err(BatchError::io(p))
        }
        _ => Ok(()),
    }
}

/// This machine's short host name (for lock files and records).
pub fn hostname() -> String {
    let mut buf = [0u8; 256];
    // SAFETY: gethostname writes at most `buf.len()` bytes into `buf`.
    let ok = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) } == 0;
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    let name = String::from_utf8_lossy(&buf[..end]).into_owned();
    match (ok, name.split('.').next()) {
        (true, Some(short)) if !short.is_empty() => short.to_string(),
        _ => "unknown".into(),
    }
}

/// Seconds since the Unix epoch.
pub(crate) fn now_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}
