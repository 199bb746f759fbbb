//! The batch report (`fat deidentify DIR -o OUT/ --report batch.json`): what this run did, the
//! state of every item, and the per-video reports summed over the done items (frames, replaced,
//! held, obscured, rejected by reason, …), with each video's own report kept beside its entry.

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::Serialize;
use serde_json::Value;

use super::manifest::Manifest;
use super::record::State;
use super::status::{Counts, Status};

/// The per-video counters that the batch report sums.
pub const COUNTERS: &[&str] = &[
    "frames",
    "replaced",
    "held",
    "obscured",
    "no_face",
    "whole_frame",
    "verifier_caught",
    "verifier_caught_frames",
    "cuts",
];

/// What one run of the batch did.
#[derive(Debug, Clone, Default, Serialize)]
pub struct RunCounts {
    /// Items de-identified by this run.
    pub processed: usize,
    /// Items found done (skipped).
    pub already_done: usize,
    pub failed: usize,
    /// Items another process was running.
    pub busy: usize,
    /// Items abandoned or never started because of Ctrl-C.
    pub interrupted: usize,
    pub wall_s: f64,
    /// `processed` per minute of `wall_s`.
    pub videos_per_minute: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct FileEntry {
    pub input: PathBuf,
    pub output: PathBuf,
    pub state: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub report: Option<Value>,
}

/// The batch report: see the module docs.
#[derive(Debug, Clone, Serialize)]
pub struct BatchReport {
    /// The videos by state (`total`, `done`, `failed`, `running`, `pending`).
    #[serde(flatten)]
    pub counts: Counts,
    pub run: RunCounts,
    /// [`COUNTERS`] summed over the done videos.
    pub totals: BTreeMap<String, u64>,
    /// `rejected` (face-frames by reason) summed over the done videos.
    pub rejected: BTreeMap<String, u64>,
    /// The videos' warnings, each prefixed by its input.
    pub warnings: Vec<String>,
    pub files: Vec<FileEntry>,
}

fn add_counts(into: &mut BTreeMap<String, u64>, from: Option<&Value>, keys: Option<&[&str]>) {
    let Some(Value::Object(map)) = from else {
        return;
    };
    for (k, v) in map {
        if keys.is_none_or(|keys| keys.contains(&k.as_str())) {
            *into.entry(k.clone()).or_default() += v.as_u64().unwrap_or(0);
        }
    }
}

impl BatchReport {
    pub fn build(manifest: &Manifest, states: &[State], run: RunCounts) -> BatchReport {
        let status = Status::of(manifest, states);
        let mut totals: BTreeMap<String, u64> =
            COUNTERS.iter().map(|k| (k.to_string(), 0)).collect();
        let mut rejected = BTreeMap::new();
        let mut warnings = Vec::new();
        let mut files = Vec::new();
        for (item, state) in manifest.items.iter().zip(states) {
            let report = match state {
                State::Done(r) => Some(r.report.clone()),
                _ => None,
            };
            if let Some(r) = &report {
                add_counts(&mut totals, Some(r), Some(COUNTERS));
                add_counts(&mut rejected, r.get("rejected"), None);
                let w = r.get("warnings").and_then(Value::as_array);
                let input = item.input.display().to_string();
                for m in w.into_iter().flatten().filter_map(Value::as_str) {
                    warnings.push(with_input(&input, m));
                }
            }
            files.push(FileEntry {
                input: item.input.clone(),
                output: item.output.clone(),
                state: state.name(),
                error: match state {
                    State::Failed(f) => Some(f.error.clone()),
                    _ => None,
                },
                // A failed audit's report too (its verdict), not counted in the totals.
                report: match state {
                    State::Failed(f) => f.report.clone(),
                    _ => report,
                },
            });
        }
        BatchReport {
            counts: status.counts,
            run,
            totals,
            rejected,
            warnings,
            files,
        }
    }
}

/// A video's warning in the batch's list: named by its input, unless it names it already (the
/// decoder's and encoder's begin with `video PATH:`).
fn with_input(input: &str, warning: &str) -> String {
    if warning.contains(input) {
        warning.to_string()
    } else {
        format!("{input}: {warning}")
    }
}

#[cfg(test)]
mod tests {
    use super::with_input;

    #[test]
    fn a_warning_names_its_input_once() {
        assert_eq!(
            with_input("in/a.mp4", "video in/a.mp4: the input ended early"),
            "video in/a.mp4: the input ended early"
        );
        assert_eq!(
            with_input("in/a.mp4", "mp4 cannot hold subrip"),
            "in/a.mp4: mp4 cannot hold subrip"
        );
    }
}
