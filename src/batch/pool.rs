//! Runs the pending items of a batch on this machine: `--jobs N` workers, each running one item at a
//! time ([`super::job`]), a progress bar of files and frames with the time left, one line per video
//! finished, and Ctrl-C.
//!
//! Ctrl-C ([`Interrupts`]): the first one starts no new video and lets the ones in flight finish
//! (their outputs and records are complete); the second abandons them: their children are killed and
//! their unfinished outputs removed, so nothing that looks finished is left. A failed video is
//! recorded and the others go on.

use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use super::job::{self, Hooks, Outcome};
use super::manifest::Manifest;
use super::report::RunCounts;

/// How the pool runs.
#[derive(Debug, Clone, Copy)]
pub struct PoolOptions {
    /// Videos de-identified at once.
    pub jobs: usize,
    /// Show the progress bar (a terminal, not `--quiet`).
    pub progress: bool,
    /// No line per video.
    pub quiet: bool,
}

/// Set by the Ctrl-C handler (and by termination signals): see the module docs.
#[derive(Debug, Default)]
pub struct Interrupts {
    /// Start no new item.
    pub stop: AtomicBool,
    /// Abandon the items in flight.
    pub abandon: AtomicBool,
}

/// The frames a video is expected to have (0 when it cannot be told): the container's count, or
/// its duration times its frame rate.
pub fn estimate_frames(path: &std::path::Path) -> u64 {
    let Ok(d) = crate::video::Decoder::open(&path.to_string_lossy(), None) else {
        return 0;
    };
    let info = d.info();
    let by_rate = match (info.duration_s, info.frame_rate) {
        (Some(s), Some(r)) => (s * r.as_f64()).round() as u64,
        _ => 0,
    };
    info.frames.unwrap_or(by_rate)
}

fn progress_bar(frames: u64, files: usize) -> ProgressBar {
    let pb = ProgressBar::new(frames);
    let style = ProgressStyle::with_template(
        "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} frames ({per_sec}), {msg}, ETA {eta}",
    )
    .unwrap_or_else(|_| ProgressStyle::default_bar());
    pb.set_style(style);
    pb.set_draw_target(ProgressDrawTarget::stderr());
    pb.set_message(format!("0/{files} videos"));
    pb
}

/// Shared state of the workers.
struct Shared<'a> {
    manifest: &'a Manifest,
    todo: &'a [usize],
    next: AtomicUsize,
    finished: AtomicUsize,
    failed: AtomicUsize,
    counts: Mutex<RunCounts>,
    bar: Option<ProgressBar>,
    estimates: Vec<u64>,
    opts: PoolOptions,
    interrupts: &'a Interrupts,
}

/// Runs the items `todo` of `manifest`; returns what this run did (its wall time included).
pub fn run(
    manifest: &Manifest,
    todo: &[usize],
    opts: PoolOptions,
    interrupts: &Interrupts,
) -> RunCounts {
    let started = Instant::now();
    let estimates: Vec<u64> = if opts.progress {
        todo.iter()
            .map(|&i| estimate_frames(&manifest.items[i].input))
            .collect()
    } else {
        vec![0; todo.len()]
    };
    let bar = opts
        .progress
        .then(|| progress_bar(estimates.iter().sum(), todo.len()));
    let shared = Shared {
        manifest,
        todo,
        next: AtomicUsize::new(0),
        finished: AtomicUsize::new(0),
        failed: AtomicUsize::new(0),
        counts: Mutex::new(RunCounts::default()),
        bar,
        estimates,
        opts,
        interrupts,
    };
    std::thread::scope(|s| {
        for _ in 0..opts.jobs.clamp(1, todo.len().max(1)) {
            s.spawn(|| worker(&shared));
        }
    });
    if let Some(bar) = &shared.bar {
        bar.finish_and_clear();
    }
    let mut counts = shared.counts.into_inner().unwrap_or_default();
    let started_items = shared.next.load(Ordering::SeqCst).min(todo.len());
    counts.interrupted += todo.len() - started_items;
    counts.wall_s = started.elapsed().as_secs_f64();
    counts.videos_per_minute = counts.processed as f64 * 60.0 / counts.wall_s.max(1e-9);
    counts
}

fn worker(sh: &Shared) {
    loop {
        if sh.interrupts.stop.load(Ordering::SeqCst) {
            return;
        }
        let k = sh.next.fetch_add(1, Ordering::SeqCst);
        let Some(&index) = sh.todo.get(k) else { return };
        let counted = AtomicU64::new(0);
        let frames = |n: u64| {
            counted.fetch_add(n, Ordering::Relaxed);
            if let Some(bar) = &sh.bar {
                bar.inc(n);
            }
        };
        let hooks = Hooks {
            frames: &frames,
            abandon: &sh.interrupts.abandon,
            echo: false,
        };
        let outcome = job::run_item(sh.manifest, index, &hooks);
        let outcome = outcome.unwrap_or_else(|e| {
            Outcome::Failed(Box::new(super::record::Failure {
                input: sh.manifest.items[index].input.clone(),
                error: e.to_string(),
                exit_code: None,
                log_tail: Vec::new(),
                host: super::hostname(),
                at_s: super::now_s(),
                report: None,
            }))
        });
        settle_bar(sh, k, &outcome, counted.load(Ordering::Relaxed));
        tell(sh, index, &outcome);
    }
}

/// Corrects the bar once an item ends: its remaining frames counted, its estimate replaced by them.
fn settle_bar(sh: &Shared, k: usize, outcome: &Outcome, counted: u64) {
    let Some(bar) = &sh.bar else { return };
    let done = match outcome {
        Outcome::Done(r) => r.report.get("frames").and_then(|f| f.as_u64()),
        _ => None,
    };
    let extra = done.unwrap_or(counted).saturating_sub(counted);
    bar.inc(extra);
    let actual = counted + extra;
    let len = bar.length().unwrap_or(0);
    bar.set_length((len + actual).saturating_sub(sh.estimates[k]));
}

/// Counts an item's outcome and prints its line.
fn tell(sh: &Shared, index: usize, outcome: &Outcome) {
    let item = &sh.manifest.items[index];
    let line = {
        let mut c = sh.counts.lock().unwrap_or_else(|e| e.into_inner());
        match outcome {
            Outcome::Done(r) => {
                c.processed += 1;
                let frames = r.report.get("frames").and_then(|f| f.as_u64()).unwrap_or(0);
                format!("done, {frames} frames in {:.1} s", r.seconds)
            }
            Outcome::AlreadyDone => {
                c.already_done += 1;
                "already done".into()
            }
            Outcome::Busy(h) => {
                c.busy += 1;
                format!("skipped: being de-identified by {h}")
            }
            Outcome::Failed(f) => {
                c.failed += 1;
                sh.failed.fetch_add(1, Ordering::SeqCst);
                format!("FAILED: {}", f.error)
            }
            Outcome::Abandoned => {
                c.interrupted += 1;
                "abandoned (its unfinished output removed)".into()
            }
        }
    };
    let n = sh.finished.fetch_add(1, Ordering::SeqCst) + 1;
    let line = format!(
        "fat: [{n}/{}] {}: {line}",
        sh.todo.len(),
        item.rel.display()
    );
    match &sh.bar {
        Some(bar) => {
            bar.set_message(format!(
                "{n}/{} videos, {} failed",
                sh.todo.len(),
                sh.failed.load(Ordering::SeqCst)
            ));
            bar.println(line);
        }
        None if !sh.opts.quiet => eprintln!("{line}"),
        None => {}
    }
}
