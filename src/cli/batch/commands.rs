//! The commands of batch mode: `fat deidentify DIR -o OUTDIR/` (plan, run the pool, summarize),
//! `fat batch plan`, `submit` (and `--wait`), `run --index I` and `status`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::Ordering;

use anyhow::{bail, Context};

use fat::batch::job::{self, Hooks, Outcome};
use fat::batch::manifest::Manifest;
use fat::batch::plan::{self, Request};
use fat::batch::pool::{self, PoolOptions};
use fat::batch::record::State;
use fat::batch::report::{BatchReport, RunCounts};
use fat::batch::runs::{self, Registration};
use fat::batch::slurm::{self, SlurmOptions};
use fat::batch::status::{self, Status};

use super::{
    current_fat, interrupts, settings_args, BatchFlags, PlanArgs, RunArgs, StatusArgs, SubmitArgs,
    INTERRUPTS,
};

/// `fat deidentify` in batch mode: plans the batch, runs what is not done, summarizes.
pub fn run_local(
    a: super::super::deidentify::Args,
    quiet: bool,
    strict: bool,
) -> anyhow::Result<ExitCode> {
    if a.inputs.iter().any(|i| i == "-") || a.output == "-" {
        bail!("batch mode (several inputs, a folder, or -o DIR/) reads and writes files, not - (stdin, stdout)");
    }
    for (flag, given) in [
        ("--landmarks", a.landmarks.is_some()),
        ("--frames-log", a.frames_log.is_some()),
        ("--side-by-side", a.side_by_side.is_some()),
        ("--html", a.html.is_some()),
    ] {
        if given {
            bail!(
                "{flag} names one file; in batch mode each video's report is in its completion \
                 record{}",
                if flag == "--landmarks" {
                    " (give each video's landmark file with --landmarks-suffix, e.g. .openface.csv)"
                } else {
                    ""
                }
            );
        }
    }
    a.settings.validate()?;
    // The encoder and preset (and --format) before any work; each video's own name is checked
    // when it is run.
    super::super::deidentify::check_encoder("-o", None, &a.settings.encoder())?;
    let inputs: Vec<PathBuf> = a.inputs.iter().map(PathBuf::from).collect();
    if let Some(r) = &a.report {
        let ins: Vec<&Path> = inputs.iter().map(PathBuf::as_path).collect();
        fat::outfile::check(r, &ins).map_err(|e| anyhow::anyhow!("--report: {e}"))?;
    }
    let (manifest, _registration) = plan_batch(
        &inputs,
        Path::new(&a.output),
        &a.target,
        &a.batch,
        strict,
        &["deidentify"],
    )?;
    let interrupts = interrupts();
    let before = status::states(&manifest);
    let todo = status::to_do(&before);
    let found = Status::of(&manifest, &before);
    let jobs = a.batch.jobs.unwrap_or(1) as usize;
    if !quiet {
        eprintln!(
            "fat: batch: {} videos into {}: {} to do, {} at a time",
            manifest.items.len(),
            manifest.outdir.display(),
            todo.len(),
            jobs.min(todo.len().max(1))
        );
        for l in found.redo_lines("fat: batch: to redo, ") {
            eprintln!("{l}");
        }
    }
    let found = found.counts;
    let opts = PoolOptions {
        jobs,
        progress: !quiet && super::super::stderr_is_terminal(),
        quiet,
    };
    let mut counts = pool::run(&manifest, &todo, opts, interrupts);
    counts.already_done += found.done;
    counts.busy += found.running;
    let states = status::states(&manifest);
    if let Some(path) = &a.report {
        let report = BatchReport::build(&manifest, &states, counts.clone());
        let json = serde_json::to_string_pretty(&report)?;
        fat::outfile::write_bytes(path, json.as_bytes(), &[])
            .with_context(|| format!("writing the batch report {}", path.display()))?;
    }
    eprintln!(
        "fat: batch: {} de-identified, {} already done, {} failed{} ({:.1} s, {:.1} videos/min)",
        counts.processed,
        counts.already_done,
        counts.failed,
        [
            (counts.busy, "being de-identified by another process"),
            (counts.interrupted, "not finished (interrupted)"),
        ]
        .iter()
        .filter(|(n, _)| *n > 0)
        .map(|(n, what)| format!(", {n} {what}"))
        .collect::<String>(),
        counts.wall_s,
        counts.videos_per_minute
    );
    Ok(conclude(&manifest, &states, strict, &counts))
}

/// The exit code of a batch (and its lines): 130 interrupted, 1 a failure (or, with --strict, a
/// warning), 0 otherwise.
fn conclude(manifest: &Manifest, states: &[State], strict: bool, counts: &RunCounts) -> ExitCode {
    let st = Status::of(manifest, states);
    let (failed, total) = (st.counts.failed, st.counts.total);
    if failed > 0 {
        eprintln!("fat: error: {failed} of {total} videos failed:");
        for l in st.failure_lines() {
            eprintln!("{l}");
        }
        eprintln!(
            "fat: their logs are in {}; run again to retry them",
            manifest.layout().logs().join("items").display()
        );
    }
    if INTERRUPTS.stop.load(Ordering::SeqCst) || counts.interrupted > 0 {
        return ExitCode::from(130);
    }
    if failed > 0 {
        return ExitCode::from(1);
    }
    let report = BatchReport::build(manifest, states, counts.clone());
    if strict && !report.warnings.is_empty() {
        eprintln!(
            "fat: error: --strict: {} warnings in the videos (their outputs are kept):",
            report.warnings.len()
        );
        for w in &report.warnings {
            eprintln!("  {w}");
        }
        return ExitCode::from(1);
    }
    ExitCode::SUCCESS
}

/// Plans the batch, registers it on the output folder (refused, before anything is written, when
/// a batch with other settings is at work there) and writes its manifest. The registration lasts
/// as long as the value returned.
pub(super) fn plan_batch(
    inputs: &[PathBuf],
    outdir: &Path,
    targets: &[PathBuf],
    batch: &BatchFlags,
    strict: bool,
    subcommand: &[&str],
) -> anyhow::Result<(Manifest, Registration)> {
    let (settings, flag_files) = settings_args(subcommand)?;
    let manifest = plan::plan(&Request {
        inputs,
        outdir,
        targets,
        target_map: batch.target_map.as_deref(),
        landmarks_suffix: batch.landmarks_suffix.as_deref(),
        settings,
        flag_files,
        strict,
        verify_inputs: batch.verify_inputs,
        fat: current_fat()?,
    })?;
    let layout = manifest.layout();
    let registration = runs::register(
        &layout,
        &manifest.batch,
        &format!("fat {}", subcommand.join(" ")),
    )?;
    manifest.save(&layout)?;
    Ok((manifest, registration))
}

pub(super) fn submit(a: SubmitArgs, quiet: bool, strict: bool) -> anyhow::Result<ExitCode> {
    let (manifest, registration) = a.plan.plan(strict, "submit")?;
    let todo = status::to_do(&status::states(&manifest));
    if todo.is_empty() {
        eprintln!(
            "fat: nothing to submit: the {} videos of {} are done or running",
            manifest.items.len(),
            manifest.outdir.display()
        );
        return Ok(ExitCode::SUCCESS);
    }
    let opts = SlurmOptions {
        array_limit: a.array_limit,
        partition: a.partition,
        time: a.time,
        cpus_per_task: a.cpus_per_task,
        sbatch_args: a.sbatch_arg,
    };
    let id = slurm::submit(&manifest, &todo, &opts)?;
    // Registered for as long as Slurm has it queued (its pending tasks have no process yet).
    let layout = manifest.layout();
    if let Err(e) = registration.add_job(&layout, &id) {
        tracing::warn!(
            "registering job {id} on {}: {e} (a batch with other settings started there while \
             the job is queued would not be refused)",
            layout.outdir.display()
        );
    }
    drop(registration);
    println!("{id}");
    eprintln!(
        "fat: submitted job {id}: {} of {} videos (--array={}), logs in {}; follow it with `fat batch \
         status {}`",
        todo.len(),
        manifest.items.len(),
        slurm::array_spec(&todo, opts.array_limit),
        manifest.layout().logs().display(),
        manifest.outdir.display()
    );
    if !a.wait {
        return Ok(ExitCode::SUCCESS);
    }
    let mut last = String::new();
    slurm::wait(&id, || {
        let line = Status::of(&manifest, &status::states(&manifest)).summary_line();
        if !quiet && line != last {
            eprintln!("fat: job {id}: {line}");
            last = line;
        }
    })?;
    runs::remove_job(&layout, &id);
    let states = status::states(&manifest);
    let st = Status::of(&manifest, &states);
    eprintln!("fat: job {id} finished: {}", st.summary_line());
    let code = conclude(&manifest, &states, strict, &RunCounts::default());
    if code == ExitCode::SUCCESS && !st.complete() {
        eprintln!("fat: error: the job finished with videos not done (see the task logs)");
        return Ok(ExitCode::from(1));
    }
    Ok(code)
}

/// The index of `fat batch run`: `--index`, else the first of the engines' variables.
fn index_of(a: &RunArgs) -> anyhow::Result<usize> {
    if let Some(i) = a.index {
        return Ok(i);
    }
    for var in [
        "FAT_BATCH_INDEX",
        "SLURM_ARRAY_TASK_ID",
        "JOB_COMPLETION_INDEX",
    ] {
        if let Ok(v) = std::env::var(var) {
            return v
                .trim()
                .parse()
                .with_context(|| format!("${var} is {v:?}, not an index"));
        }
    }
    bail!("give --index I (or set $FAT_BATCH_INDEX, $SLURM_ARRAY_TASK_ID or $JOB_COMPLETION_INDEX)")
}

pub(super) fn run_one(a: RunArgs) -> anyhow::Result<ExitCode> {
    let index = index_of(&a)?;
    let manifest = Manifest::load(&a.outdir)?;
    let item = manifest.item(index)?.clone();
    // The tasks of one array share the manifest's settings, so they never refuse each other.
    let _registration = runs::register(
        &manifest.layout(),
        &manifest.batch,
        &format!("fat batch run --index {index}"),
    )?;
    let interrupts = interrupts();
    let hooks = Hooks {
        frames: &|_| {},
        abandon: &interrupts.abandon,
        echo: true,
    };
    let shown = format!("[{index}] {}", item.input.display());
    match job::run_item(&manifest, index, &hooks)? {
        Outcome::Done(r) => {
            eprintln!(
                "fat: {shown}: done in {:.1} s → {}",
                r.seconds,
                item.output.display()
            );
            let warned = r
                .report
                .get("warnings")
                .and_then(|w| w.as_array())
                .is_some_and(|w| !w.is_empty());
            if manifest.strict && warned {
                eprintln!(
                    "fat: error: --strict: the video warned (its output and record are kept)"
                );
                return Ok(ExitCode::from(1));
            }
        }
        Outcome::AlreadyDone => eprintln!("fat: {shown}: already done"),
        Outcome::Busy(h) => eprintln!("fat: {shown}: being de-identified by {h}; nothing to do"),
        Outcome::Failed(f) => {
            eprintln!("fat: error: {shown}: {}", f.error);
            return Ok(ExitCode::from(1));
        }
        Outcome::Abandoned => {
            eprintln!("fat: {shown}: abandoned (its unfinished output removed)");
            return Ok(ExitCode::from(130));
        }
    }
    Ok(ExitCode::SUCCESS)
}

pub(super) fn show_status(a: StatusArgs) -> anyhow::Result<ExitCode> {
    let manifest = Manifest::load(&a.outdir)?;
    let st = Status::of(&manifest, &status::states(&manifest));
    let batches = runs::live(&manifest.layout());
    if a.json {
        let mut json = serde_json::to_value(&st)?;
        json["batches"] = serde_json::to_value(batches.iter().map(|(_, m)| m).collect::<Vec<_>>())?;
        println!("{}", serde_json::to_string_pretty(&json)?);
    } else {
        println!("{}: {}", manifest.outdir.display(), st.summary_line());
        for l in st.failure_lines() {
            println!("{l}");
        }
        for l in st.redo_lines("  pending: ") {
            println!("{l}");
        }
        for (_, m) in &batches {
            println!("  at work: {}", m.describe());
        }
    }
    Ok(ExitCode::SUCCESS)
}

pub(super) fn write_report(a: super::ReportArgs) -> anyhow::Result<ExitCode> {
    if a.html.is_none() && a.json.is_none() {
        bail!("give --html FILE, --json FILE or both");
    }
    super::super::check_outputs(
        &[("--html", a.html.as_deref()), ("--json", a.json.as_deref())],
        &[],
    )?;
    let manifest = Manifest::load(&a.outdir)?;
    let states = status::states(&manifest);
    let report = BatchReport::build(&manifest, &states, RunCounts::default());
    if let Some(path) = &a.json {
        let json = serde_json::to_string_pretty(&report)?;
        fat::outfile::write_bytes(path, json.as_bytes(), &[])
            .with_context(|| format!("writing the batch report {}", path.display()))?;
    }
    if let Some(path) = &a.html {
        let dir = match path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let page = fat::review::batch::render(&report, &dir);
        fat::outfile::write_bytes(path, page.as_bytes(), &[])
            .with_context(|| format!("writing the batch page {}", path.display()))?;
    }
    eprintln!(
        "fat: {}: {}",
        manifest.outdir.display(),
        Status::of(&manifest, &states).summary_line()
    );
    Ok(ExitCode::SUCCESS)
}

pub(super) fn plan_only(a: PlanArgs, strict: bool) -> anyhow::Result<ExitCode> {
    let (manifest, _registration) = a.plan(strict, "plan")?;
    let todo = status::to_do(&status::states(&manifest));
    let n = manifest.items.len();
    println!("{n}");
    eprintln!(
        "fat: planned {n} videos (indices 0 ..= {}), {} to do: run `fat batch run {} --index I` for \
         each index (again for a failed one), e.g. `seq 0 {} | parallel fat batch run {} --index {{}}`",
        n - 1,
        todo.len(),
        manifest.outdir.display(),
        n - 1,
        manifest.outdir.display()
    );
    Ok(ExitCode::SUCCESS)
}
