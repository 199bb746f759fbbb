//! Batch mode of `fat deidentify` (several inputs, a folder, or `-o DIR/`) and `fat batch submit |
//! run | status`: the flags, the settings passed on to every video, Ctrl-C, and the summaries. The
//! work is in `fat::batch`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::{bail, Context};
use clap::{ArgAction, Args as _, CommandFactory, Subcommand};

use fat::batch::job::{self, Hooks, Outcome};
use fat::batch::manifest::Manifest;
use fat::batch::plan::{self, Request};
use fat::batch::pool::{self, Interrupts, PoolOptions};
use fat::batch::record::State;
use fat::batch::report::{BatchReport, RunCounts};
use fat::batch::slurm::{self, SlurmOptions};
use fat::batch::status::{self, Status};

/// Flags of batch mode shared by `fat deidentify` and `fat batch submit`.
#[derive(Debug, clap::Args)]
pub struct BatchFlags {
    /// Batch mode: videos de-identified at once (each one's pipeline uses several threads; on two
    /// cores 1 is about as fast as 2).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=256))]
    pub jobs: Option<u32>,
    /// Batch mode: a CSV (`input,target`) giving videos their target by a glob on their relative
    /// path or by participant id; the others get --target.
    #[arg(long)]
    pub target_map: Option<PathBuf>,
    /// Batch mode: each video `DIR/NAME.EXT` takes its landmarks from `DIR/NAME` + this suffix (e.g.
    /// `.openface.csv`); without it every face is tracked.
    #[arg(long)]
    pub landmarks_suffix: Option<String>,
}

impl BatchFlags {
    /// One video to one file: the batch flags have no meaning.
    pub fn refuse_in_single_mode(&self) -> anyhow::Result<()> {
        let given = [
            ("--jobs", self.jobs.is_some()),
            ("--target-map", self.target_map.is_some()),
            ("--landmarks-suffix", self.landmarks_suffix.is_some()),
        ];
        if let Some((flag, _)) = given.iter().find(|(_, g)| *g) {
            bail!(
                "{flag} is for batch mode: give several videos or a folder, or an output folder \
                 ending in / (e.g. -o out/)"
            );
        }
        Ok(())
    }
}

/// `fat batch`: a batch as a job array (Slurm, or any engine that hands out indices).
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub command: BatchCommand,
}

#[derive(Debug, Subcommand)]
pub enum BatchCommand {
    /// Plan a batch (write OUTDIR/.fat-batch/manifest.json) without running it: for engines that
    /// run `fat batch run OUTDIR --index I` themselves (Kubernetes, GNU parallel).
    Plan(PlanArgs),
    /// Plan a batch and submit its pending videos as a Slurm job array.
    Submit(SubmitArgs),
    /// De-identify one item of a planned batch (what each array task runs; safe to run twice).
    Run(RunArgs),
    /// Count a batch's items done, failed, running and pending, with the errors.
    Status(StatusArgs),
}

/// What a batch is: its videos, targets, output folder and settings.
#[derive(Debug, clap::Args)]
pub struct PlanArgs {
    /// Videos and folders of videos (searched recursively).
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// The target of the videos that --target-map does not name (several: faces in order).
    #[arg(short, long)]
    pub target: Vec<PathBuf>,
    /// The output folder (created); the batch's state goes into OUTDIR/.fat-batch/.
    #[arg(short, long)]
    pub output: PathBuf,
    #[command(flatten)]
    pub batch: BatchFlags,
    #[command(flatten)]
    pub settings: super::deidentify::Settings,
}

impl PlanArgs {
    /// Checks the settings, plans the batch and writes its manifest.
    fn plan(&self, strict: bool, subcommand: &str) -> anyhow::Result<Manifest> {
        if self.batch.jobs.is_some() {
            bail!("--jobs is for `fat deidentify DIR -o OUTDIR/`; a job array runs its tasks as the engine allows (sbatch: --array-limit)");
        }
        self.settings.validate()?;
        plan_batch(
            &self.inputs,
            &self.output,
            &self.target,
            &self.batch,
            strict,
            &["batch", subcommand],
        )
    }
}

#[derive(Debug, clap::Args)]
pub struct SubmitArgs {
    #[command(flatten)]
    pub plan: PlanArgs,
    /// At most this many array tasks at once (sbatch --array=…%N).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub array_limit: Option<u32>,
    /// The Slurm partition.
    #[arg(long)]
    pub partition: Option<String>,
    /// The time limit of each task (sbatch --time, e.g. 1:00:00).
    #[arg(long)]
    pub time: Option<String>,
    /// CPUs of each task (sbatch --cpus-per-task; fat's pipeline keeps 2 to 4 busy).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub cpus_per_task: Option<u32>,
    /// Another sbatch flag, passed as it is (repeatable; e.g. --sbatch-arg=--mem=4G).
    #[arg(long, allow_hyphen_values = true)]
    pub sbatch_arg: Vec<String>,
    /// Wait until the array has finished, then print the status; exit 1 unless every video is done.
    #[arg(long)]
    pub wait: bool,
}

#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// The output folder of a planned batch.
    pub outdir: PathBuf,
    /// The item (0-based); by default $FAT_BATCH_INDEX, $SLURM_ARRAY_TASK_ID or
    /// $JOB_COMPLETION_INDEX (Kubernetes Indexed Jobs).
    #[arg(long)]
    pub index: Option<usize>,
}

#[derive(Debug, clap::Args)]
pub struct StatusArgs {
    /// The output folder of a planned batch.
    pub outdir: PathBuf,
    /// Print the status as JSON on stdout (every item with its state and error).
    #[arg(long)]
    pub json: bool,
}

/// Ctrl-C and termination of a batch: see `fat::batch::pool`.
static INTERRUPTS: Interrupts = Interrupts {
    stop: std::sync::atomic::AtomicBool::new(false),
    abandon: std::sync::atomic::AtomicBool::new(false),
};
static PRESSES: AtomicUsize = AtomicUsize::new(0);

extern "C" fn on_terminate(_: libc::c_int) {
    INTERRUPTS.stop.store(true, Ordering::SeqCst);
    INTERRUPTS.abandon.store(true, Ordering::SeqCst);
}

/// Installs the batch's handlers: the first Ctrl-C starts no new video and lets the ones in flight
/// finish, the second (or SIGTERM, e.g. Slurm's scancel) abandons them, the third exits at once.
fn interrupts() -> &'static Interrupts {
    let _ = ctrlc::set_handler(|| match PRESSES.fetch_add(1, Ordering::SeqCst) {
        0 => {
            INTERRUPTS.stop.store(true, Ordering::SeqCst);
            eprintln!(
                "fat: interrupted: starting no new video, finishing the ones in flight (Ctrl-C \
                 again to abandon them)"
            );
        }
        1 => {
            on_terminate(0);
            eprintln!("fat: interrupted again: abandoning the videos in flight (their unfinished outputs are removed)");
        }
        _ => std::process::exit(130),
    });
    // SAFETY: the handler only stores to atomics, which is async-signal-safe.
    unsafe {
        libc::signal(
            libc::SIGTERM,
            on_terminate as *const () as libc::sighandler_t,
        );
    }
    &INTERRUPTS
}

/// The settings flags whose values are files.
const PATH_FLAGS: &[&str] = &["dlib-model"];

/// The settings flags (`deidentify::Settings`) given on this command line, in their definition
/// order, as `--flag` or `--flag=value`: what every video of the batch gets, and what its record
/// compares. `path` is the subcommand (`["deidentify"]`, `["batch", "submit"]`).
fn settings_args(path: &[&str]) -> anyhow::Result<Vec<String>> {
    let root = super::Cli::command().try_get_matches_from(std::env::args_os())?;
    let mut m = &root;
    for p in path {
        m = m
            .subcommand_matches(p)
            .with_context(|| format!("no {p} subcommand on the command line"))?;
    }
    let defs = super::deidentify::Settings::augment_args(clap::Command::new("settings"));
    let mut out = Vec::new();
    for arg in defs.get_arguments() {
        let id = arg.get_id().as_str();
        let given = m.value_source(id) == Some(clap::parser::ValueSource::CommandLine);
        let Some(long) = arg.get_long().filter(|_| given) else {
            continue;
        };
        match arg.get_action() {
            ArgAction::SetTrue => out.push(format!("--{long}")),
            _ => {
                for v in m.get_raw(id).into_iter().flatten() {
                    let mut v = PathBuf::from(v);
                    // A file named relative to here: the tasks run elsewhere (Slurm: in OUTDIR).
                    if PATH_FLAGS.contains(&long) && v.is_relative() {
                        v = std::path::absolute(&v).unwrap_or(v);
                    }
                    out.push(format!("--{long}={}", v.display()));
                }
            }
        }
    }
    Ok(out)
}

fn current_fat() -> anyhow::Result<PathBuf> {
    std::env::current_exe().context("finding the fat binary (to run each video)")
}

/// `fat deidentify` in batch mode: plans the batch, runs what is not done, summarizes.
pub fn run_local(
    a: super::deidentify::Args,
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
    let inputs: Vec<PathBuf> = a.inputs.iter().map(PathBuf::from).collect();
    if let Some(r) = &a.report {
        let ins: Vec<&Path> = inputs.iter().map(PathBuf::as_path).collect();
        fat::outfile::check(r, &ins).map_err(|e| anyhow::anyhow!("--report: {e}"))?;
    }
    let manifest = plan_batch(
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
    let found = Status::of(&manifest, &before).counts;
    let jobs = a.batch.jobs.unwrap_or(1) as usize;
    if !quiet {
        eprintln!(
            "fat: batch: {} videos into {}: {} to do, {} at a time",
            manifest.items.len(),
            manifest.outdir.display(),
            todo.len(),
            jobs.min(todo.len().max(1))
        );
    }
    let opts = PoolOptions {
        jobs,
        progress: !quiet && super::stderr_is_terminal(),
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

fn plan_batch(
    inputs: &[PathBuf],
    outdir: &Path,
    targets: &[PathBuf],
    batch: &BatchFlags,
    strict: bool,
    subcommand: &[&str],
) -> anyhow::Result<Manifest> {
    let manifest = plan::plan(&Request {
        inputs,
        outdir,
        targets,
        target_map: batch.target_map.as_deref(),
        landmarks_suffix: batch.landmarks_suffix.as_deref(),
        settings: settings_args(subcommand)?,
        strict,
        fat: current_fat()?,
    })?;
    manifest.save(&manifest.layout())?;
    Ok(manifest)
}

pub fn run(a: Args, quiet: bool, strict: bool) -> anyhow::Result<ExitCode> {
    match a.command {
        BatchCommand::Plan(p) => plan_only(p, strict),
        BatchCommand::Submit(s) => submit(s, quiet, strict),
        BatchCommand::Run(r) => run_one(r),
        BatchCommand::Status(s) => show_status(s),
    }
}

fn plan_only(a: PlanArgs, strict: bool) -> anyhow::Result<ExitCode> {
    let manifest = a.plan(strict, "plan")?;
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

fn submit(a: SubmitArgs, quiet: bool, strict: bool) -> anyhow::Result<ExitCode> {
    let manifest = a.plan.plan(strict, "submit")?;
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

fn run_one(a: RunArgs) -> anyhow::Result<ExitCode> {
    let index = index_of(&a)?;
    let manifest = Manifest::load(&a.outdir)?;
    let item = manifest.item(index)?.clone();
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

fn show_status(a: StatusArgs) -> anyhow::Result<ExitCode> {
    let manifest = Manifest::load(&a.outdir)?;
    let st = Status::of(&manifest, &status::states(&manifest));
    if a.json {
        println!("{}", serde_json::to_string_pretty(&st)?);
    } else {
        println!("{}: {}", manifest.outdir.display(), st.summary_line());
        for l in st.failure_lines() {
            println!("{l}");
        }
    }
    Ok(ExitCode::SUCCESS)
}
