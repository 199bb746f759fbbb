//! Runs one item of a batch: `fat deidentify INPUT -o OUTPUT --target … --report …` as a child
//! process, then its completion record or its failure record.
//!
//! A child process per video isolates the videos from each other: a crash, a panic or an
//! out-of-memory kill in one is that item's failure, and the batch goes on. The child runs in its own
//! process group, so the terminal's Ctrl-C reaches only the batch, which decides (see [`Hooks`]):
//! in-flight children either finish, or are killed and their unfinished outputs removed. The order
//! is what makes a run safe to kill at any instant: the item's lock is taken, the child commits the
//! output (atomic rename), and only then is the record written; no record, no "done".

use std::io::{BufRead, BufReader, Read};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use super::lock::Lock;
use super::manifest::{Item, Manifest};
use super::record::{self, Failure, FileStamp, Record, Settings};
use super::{BatchError, Layout};

/// What the runner of an item is told and asked.
pub struct Hooks<'a> {
    /// Called with the number of frames encoded since the last call.
    pub frames: &'a (dyn Fn(u64) + Sync),
    /// Set to abandon the item: the child is killed and its unfinished output removed.
    pub abandon: &'a AtomicBool,
    /// Copy the child's stderr to ours as it comes (`fat batch run`: into the task's log).
    pub echo: bool,
}

/// How an item's run ended.
#[derive(Debug)]
pub enum Outcome {
    /// De-identified now.
    Done(Box<Record>),
    /// It already was (found under its lock).
    AlreadyDone,
    /// Another process holds its lock (`host pid`).
    Busy(String),
    Failed(Box<Failure>),
    /// Abandoned (a second Ctrl-C, or a termination signal): nothing left of it.
    Abandoned,
}

/// The lines of last failures kept in the failure record.
const TAIL: usize = 20;

fn command(manifest: &Manifest, item: &Item, report: &Path) -> Command {
    let mut c = Command::new(&manifest.fat);
    c.arg("deidentify")
        .arg(&item.input)
        .arg("-o")
        .arg(&item.output);
    for t in &item.targets {
        c.arg("--target").arg(t);
    }
    if let Some(l) = &item.landmarks {
        c.arg("--landmarks").arg(l);
    }
    c.arg("--report").arg(report).arg("--batch-progress");
    if super::audits(&manifest.settings) {
        c.arg("--html").arg(super::review_page(&item.output));
    }
    c.args(&manifest.settings);
    c.stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .process_group(0);
    c
}

/// Runs item `index` of `manifest` (see the module docs).
pub fn run_item(manifest: &Manifest, index: usize, hooks: &Hooks) -> Result<Outcome, BatchError> {
    let layout = manifest.layout();
    let item = manifest.item(index)?;
    let Some(mut lock) = Lock::acquire(&layout.lock(&item.rel))? else {
        let holder = super::lock::holder(&layout.lock(&item.rel));
        return Ok(Outcome::Busy(
            holder.unwrap_or_else(|| "another process".into()),
        ));
    };
    if record::done(&layout, manifest, item).is_ok() {
        return Ok(Outcome::AlreadyDone);
    }
    let report = layout.work_report(&item.rel);
    super::make_parent(&item.output)?;
    super::make_parent(&report)?;
    remove_unfinished(item, &report);
    if super::audits(&manifest.settings) {
        // The page of an earlier output: this run writes its own, or none if it fails before.
        let _ = std::fs::remove_file(super::review_page(&item.output));
    }
    let started = Instant::now();
    let mut cmd = command(manifest, item, &report);
    let mut child = cmd.spawn().map_err(BatchError::io(&manifest.fat))?;
    let (stdout, stderr) = (child.stdout.take(), child.stderr.take());
    let (status, log) = std::thread::scope(|s| {
        s.spawn(|| read_progress(stdout, hooks.frames));
        let log = s.spawn(|| read_log(stderr, hooks.echo));
        let status = loop {
            match child.try_wait() {
                Ok(Some(st)) => break Some(st),
                Ok(None) if !hooks.abandon.load(Ordering::SeqCst) => {}
                _ => {
                    let _ = child.kill();
                    let _ = child.wait();
                    break None;
                }
            }
            lock.refresh();
            std::thread::sleep(Duration::from_millis(100));
        };
        (status, log.join().unwrap_or_default())
    });
    let log_text = format!("$ {cmd:?}\n{}", log.join("\n"));
    let _ = write_log(&layout, item, &log_text);
    let Some(status) = status else {
        remove_unfinished(item, &report);
        return Ok(Outcome::Abandoned);
    };
    let seconds = started.elapsed().as_secs_f64();
    let (outcome, failed_report) = if status.success() {
        (finish(&layout, manifest, item, &report, seconds), None)
    } else {
        let written = read_report(&report);
        let error = written
            .as_ref()
            .and_then(|r| failed_audit(r, item))
            .unwrap_or_else(|| describe(status, &log));
        (Err(error), written)
    };
    let _ = std::fs::remove_file(&report);
    drop(lock);
    match outcome {
        Ok(r) => Ok(Outcome::Done(Box::new(r))),
        Err(error) => {
            let failure = Failure {
                input: item.input.clone(),
                error,
                exit_code: status.code(),
                log_tail: log[log.len().saturating_sub(TAIL)..].to_vec(),
                host: super::hostname(),
                at_s: super::now_s(),
                report: failed_report,
            };
            record::write_failed(&layout, item, &failure)?;
            Ok(Outcome::Failed(Box::new(failure)))
        }
    }
}

/// Removes what an earlier, killed run of this item left: the output's temporary files (of any
/// process: this one holds the item's lock) and the child's report.
fn remove_unfinished(item: &Item, report: &Path) {
    for (p, _) in crate::outfile::partials(&item.output) {
        let _ = std::fs::remove_file(p);
    }
    let _ = std::fs::remove_file(report);
}

/// The record of a child that exited 0: its report, the output's stamp, the input's (with
/// `--verify-inputs`, its content hash), the settings and their hash.
fn finish(
    layout: &Layout,
    manifest: &Manifest,
    item: &Item,
    report: &Path,
    seconds: f64,
) -> Result<Record, String> {
    let text = std::fs::read_to_string(report)
        .map_err(|e| format!("fat deidentify wrote no report {}: {e}", report.display()))?;
    let report: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| format!("its report is not JSON: {e}"))?;
    let output = FileStamp::of(&item.output)
        .ok_or_else(|| format!("fat deidentify wrote no {}", item.output.display()))?;
    let input = FileStamp::with_hash(&item.input, manifest.verify_inputs)
        .ok_or_else(|| format!("{} is gone", item.input.display()))?;
    let settings = Settings::of(manifest, item);
    let record = Record {
        fat_version: super::FAT_VERSION.into(),
        settings_hash: Some(settings.hash()),
        input,
        output,
        settings,
        host: super::hostname(),
        finished_s: super::now_s(),
        seconds,
        report,
    };
    record::write_done(layout, item, &record).map_err(|e| e.to_string())?;
    Ok(record)
}

/// The report a child left, if any (a failed audit leaves one; other failures none).
fn read_report(path: &Path) -> Option<serde_json::Value> {
    serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()
}

/// The error of a child whose audit failed (its report says so): the reasons, and that the output
/// and its review page are kept for a look.
fn failed_audit(report: &serde_json::Value, item: &Item) -> Option<String> {
    let audit = report.get("audit")?;
    if audit.get("verdict")?.as_str()? != "fail" {
        return None;
    }
    let reasons: Vec<&str> = audit
        .get("reasons")
        .and_then(|r| r.as_array())
        .into_iter()
        .flatten()
        .filter_map(|r| r.as_str())
        .collect();
    let page = super::review_page(&item.output);
    Some(format!(
        "failed its audit{}; its output {} is kept{}",
        if reasons.is_empty() {
            String::new()
        } else {
            format!(" ({})", reasons.join("; "))
        },
        item.output.display(),
        if page.is_file() {
            format!(", its review page is {}", page.display())
        } else {
            String::new()
        }
    ))
}

/// The error of a child that failed: its `fat: error:` line (with its causes), else its last line.
fn describe(status: std::process::ExitStatus, log: &[String]) -> String {
    let how = match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(s)) => format!("killed by signal {s}"),
        _ => "failed".into(),
    };
    let error = log.iter().position(|l| l.starts_with("fat: error:"));
    let message = match error {
        Some(i) => log[i..]
            .iter()
            .take_while(|l| l.starts_with("fat: error:") || l.starts_with("  caused by:"))
            .map(|l| l.trim().trim_start_matches("fat: error: "))
            .collect::<Vec<_>>()
            .join("; "),
        None => log
            .iter()
            .rev()
            .find(|l| !l.trim().is_empty())
            .cloned()
            .unwrap_or_default(),
    };
    if message.is_empty() {
        how
    } else {
        format!("{message} ({how})")
    }
}

fn read_progress(stdout: Option<impl Read>, frames: &(dyn Fn(u64) + Sync)) {
    let Some(stdout) = stdout else { return };
    let mut seen = 0;
    for line in BufReader::new(stdout).lines() {
        let Ok(line) = line else { break };
        if let Some(n) = super::progress::parse(&line).filter(|&n| n > seen) {
            frames(n - seen);
            seen = n;
        }
    }
}

fn read_log(stderr: Option<impl Read>, echo: bool) -> Vec<String> {
    let Some(stderr) = stderr else {
        return Vec::new();
    };
    let mut lines = Vec::new();
    for line in BufReader::new(stderr).lines() {
        let Ok(line) = line else { break };
        if echo {
            eprintln!("{line}");
        }
        lines.push(line);
    }
    lines
}

fn write_log(layout: &Layout, item: &Item, text: &str) -> Result<(), BatchError> {
    let path = layout.item_log(&item.rel);
    super::make_parent(&path)?;
    crate::outfile::write_bytes(&path, text.as_bytes(), &[])?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn a_failed_audit_is_said_with_its_reasons_and_a_passed_one_is_not_a_failure() {
        let item = Item {
            input: "/in/clip.mp4".into(),
            rel: "clip.mp4".into(),
            output: "/nonexistent/clip.mp4".into(),
            targets: vec![],
            landmarks: None,
        };
        let failed = json!({"audit": {"verdict": "fail", "reasons": ["3 of 30 re-identified"]}});
        assert_eq!(
            failed_audit(&failed, &item).as_deref(),
            Some("failed its audit (3 of 30 re-identified); its output /nonexistent/clip.mp4 is kept")
        );
        assert_eq!(
            failed_audit(&json!({"audit": {"verdict": "pass"}}), &item),
            None
        );
        assert_eq!(failed_audit(&json!({"frames": 3}), &item), None);
        assert_eq!(
            crate::batch::review_page(Path::new("/o/a.b/clip.mp4")),
            Path::new("/o/a.b/clip.mp4.html")
        );
    }
}
