//! `fat batch status`: how many items of a batch are done, failed, running and pending, and the
//! errors of the failed ones; also what a run or a submission has left to do.

use std::path::PathBuf;

use serde::Serialize;

use super::manifest::Manifest;
use super::record::{self, State, NOT_DONE};

/// One item's state, as `fat batch status --json` shows it.
#[derive(Debug, Clone, Serialize)]
pub struct ItemStatus {
    pub index: usize,
    pub input: PathBuf,
    pub output: PathBuf,
    pub state: &'static str,
    /// Why a pending item is pending.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// A failed item's error.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Who runs a running item (`host pid`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub holder: Option<String>,
}

/// How many items of a batch are in each state.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Counts {
    pub total: usize,
    pub done: usize,
    pub failed: usize,
    pub running: usize,
    pub pending: usize,
}

/// The state of a whole batch.
#[derive(Debug, Clone, Serialize)]
pub struct Status {
    pub outdir: PathBuf,
    #[serde(flatten)]
    pub counts: Counts,
    pub items: Vec<ItemStatus>,
}

/// Every item's state.
pub fn states(manifest: &Manifest) -> Vec<State> {
    let layout = manifest.layout();
    manifest
        .items
        .iter()
        .map(|item| record::state(&layout, manifest, item))
        .collect()
}

/// The indices still to do: failed and pending items (running ones are left to their runner).
pub fn to_do(states: &[State]) -> Vec<usize> {
    states
        .iter()
        .enumerate()
        .filter(|(_, s)| matches!(s, State::Failed(_) | State::Pending(_)))
        .map(|(i, _)| i)
        .collect()
}

impl Status {
    pub fn of(manifest: &Manifest, states: &[State]) -> Status {
        let items: Vec<ItemStatus> = manifest
            .items
            .iter()
            .zip(states)
            .enumerate()
            .map(|(index, (item, s))| ItemStatus {
                index,
                input: item.input.clone(),
                output: item.output.clone(),
                state: s.name(),
                reason: match s {
                    State::Pending(why) => Some(why.clone()),
                    _ => None,
                },
                error: match s {
                    State::Failed(f) => Some(f.error.clone()),
                    _ => None,
                },
                holder: match s {
                    State::Running(h) => Some(h.clone()),
                    _ => None,
                },
            })
            .collect();
        let count = |name: &str| items.iter().filter(|i| i.state == name).count();
        let counts = Counts {
            total: items.len(),
            done: count("done"),
            failed: count("failed"),
            running: count("running"),
            pending: count("pending"),
        };
        Status {
            outdir: manifest.outdir.clone(),
            counts,
            items,
        }
    }

    /// `N items: D done, F failed, R running, P pending`.
    pub fn summary_line(&self) -> String {
        let c = &self.counts;
        format!(
            "{} item{}: {} done, {} failed, {} running, {} pending",
            c.total,
            if c.total == 1 { "" } else { "s" },
            c.done,
            c.failed,
            c.running,
            c.pending
        )
    }

    /// The failed items, one line each: `  INPUT: ERROR`.
    pub fn failure_lines(&self) -> Vec<String> {
        self.items
            .iter()
            .filter_map(|i| {
                let e = i.error.as_ref()?;
                Some(format!("  [{}] {}: {e}", i.index, i.input.display()))
            })
            .collect()
    }

    /// Why the pending items that were done before are to be done again, one line per reason (at
    /// most 10): `PREFIXN videos: REASON (e.g. [I] INPUT)`. Items never done are left out.
    pub fn redo_lines(&self, prefix: &str) -> Vec<String> {
        let mut reasons: Vec<(&str, usize, &ItemStatus)> = Vec::new();
        for i in &self.items {
            let Some(r) = i.reason.as_deref().filter(|r| *r != NOT_DONE) else {
                continue;
            };
            match reasons.iter_mut().find(|(seen, _, _)| *seen == r) {
                Some((_, n, _)) => *n += 1,
                None => reasons.push((r, 1, i)),
            }
        }
        let more = reasons.len().saturating_sub(10);
        let mut lines: Vec<String> = reasons
            .iter()
            .take(10)
            .map(|(r, n, i)| {
                format!(
                    "{prefix}{n} video{}: {r} (e.g. [{}] {})",
                    if *n == 1 { "" } else { "s" },
                    i.index,
                    i.input.display()
                )
            })
            .collect();
        if more > 0 {
            lines.push(format!(
                "{prefix}… and {more} other reasons (`fat batch status --json`)"
            ));
        }
        lines
    }

    /// Whether every item is done.
    pub fn complete(&self) -> bool {
        self.counts.done == self.counts.total
    }
}
