//! Whether an item of a batch is done: its completion record, and the record of its last failure.
//!
//! The completion record (`.fat-batch/done/REL.json`) holds the input's size and modification time,
//! the settings (the `fat deidentify` flags, and each target's and landmark file's path, size and
//! modification time), the output's size and modification time as committed, and the run's report.
//! It is written (atomically, through `outfile`) only after `fat deidentify` has committed the output,
//! so a run killed at any point leaves no record. An item is done when its record says so and still
//! agrees with the files: a changed input, other settings, a missing or replaced output, each makes
//! the item pending again (with that reason).
//!
//! A failed item keeps `.fat-batch/failed/REL.json` (the error, the exit status, the end of its
//! log) until it succeeds.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::manifest::{Item, Manifest};
use super::{BatchError, Layout};

/// A file's identity for "has it changed": its size and modification time (the path is kept for
/// reading the record, and compared for targets and landmark files).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Eq)]
pub struct FileStamp {
    pub path: PathBuf,
    pub size: u64,
    pub mtime_ns: i64,
}

impl FileStamp {
    /// The stamp of an existing regular file.
    pub fn of(path: &Path) -> Option<FileStamp> {
        use std::os::unix::fs::MetadataExt;
        let m = std::fs::metadata(path).ok().filter(|m| m.is_file())?;
        Some(FileStamp {
            path: path.to_path_buf(),
            size: m.size(),
            mtime_ns: m.mtime() * 1_000_000_000 + m.mtime_nsec(),
        })
    }

    fn same_contents(&self, other: &FileStamp) -> bool {
        self.size == other.size && self.mtime_ns == other.mtime_ns
    }
}

/// What an output was made with.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Eq)]
pub struct Settings {
    /// The `fat deidentify` flags of the manifest.
    pub args: Vec<String>,
    pub targets: Vec<Option<FileStamp>>,
    pub landmarks: Option<Option<FileStamp>>,
}

impl Settings {
    pub fn of(manifest: &Manifest, item: &Item) -> Settings {
        Settings {
            args: manifest.settings.clone(),
            targets: item.targets.iter().map(|t| FileStamp::of(t)).collect(),
            landmarks: item.landmarks.as_deref().map(FileStamp::of),
        }
    }
}

/// The completion record of an item.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Record {
    pub fat_version: String,
    pub input: FileStamp,
    pub output: FileStamp,
    pub settings: Settings,
    pub host: String,
    /// When it was finished (seconds since the Unix epoch) and how long it took.
    pub finished_s: f64,
    pub seconds: f64,
    /// The `fat deidentify --report` of the run.
    pub report: serde_json::Value,
}

/// The record of an item's last failure.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Failure {
    pub input: PathBuf,
    pub error: String,
    /// The exit code of `fat deidentify`, or `None` when it was killed by a signal.
    pub exit_code: Option<i32>,
    /// The last lines of its log.
    pub log_tail: Vec<String>,
    pub host: String,
    pub at_s: f64,
}

/// Where an item stands.
#[derive(Debug, Clone)]
pub enum State {
    Done(Box<Record>),
    Failed(Box<Failure>),
    /// Another process holds its lock (who, as written in the lock).
    Running(String),
    /// To do, and why.
    Pending(&'static str),
}

impl State {
    pub fn name(&self) -> &'static str {
        match self {
            State::Done(_) => "done",
            State::Failed(_) => "failed",
            State::Running(_) => "running",
            State::Pending(_) => "pending",
        }
    }
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Option<T> {
    let text = std::fs::read_to_string(path).ok()?;
    serde_json::from_str(&text).ok()
}

/// The item's record when it is done, or why it is not.
pub fn done(layout: &Layout, manifest: &Manifest, item: &Item) -> Result<Record, &'static str> {
    let Some(record) = read_json::<Record>(&layout.record(&item.rel)) else {
        return Err("not done yet");
    };
    let Some(output) = FileStamp::of(&item.output) else {
        return Err("its output is missing");
    };
    if !record.output.same_contents(&output) {
        return Err("its output changed since it was made");
    }
    match FileStamp::of(&item.input) {
        Some(input) if input.same_contents(&record.input) => {}
        _ => return Err("its input changed"),
    }
    if record.settings != Settings::of(manifest, item) {
        return Err("it was made with other settings or targets");
    }
    Ok(record)
}

/// Where the item stands: done, running elsewhere, failed last time, or pending.
pub fn state(layout: &Layout, manifest: &Manifest, item: &Item) -> State {
    let why = match done(layout, manifest, item) {
        Ok(r) => return State::Done(Box::new(r)),
        Err(why) => why,
    };
    if let Some(holder) = super::lock::holder(&layout.lock(&item.rel)) {
        return State::Running(holder);
    }
    match read_json::<Failure>(&layout.failure(&item.rel)) {
        Some(f) => State::Failed(Box::new(f)),
        None => State::Pending(why),
    }
}

/// Writes the item's completion record (after its output was committed) and clears its failure.
pub fn write_done(layout: &Layout, item: &Item, record: &Record) -> Result<(), BatchError> {
    write_json(&layout.record(&item.rel), record)?;
    let _ = std::fs::remove_file(layout.failure(&item.rel));
    Ok(())
}

/// Writes the item's failure record.
pub fn write_failed(layout: &Layout, item: &Item, failure: &Failure) -> Result<(), BatchError> {
    write_json(&layout.failure(&item.rel), failure)
}

pub(crate) fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), BatchError> {
    super::make_parent(path)?;
    let json = serde_json::to_string_pretty(value).map_err(|e| BatchError::Parse {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    crate::outfile::write_bytes(path, json.as_bytes(), &[])?;
    Ok(())
}
