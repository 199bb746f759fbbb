//! Batch mode of `fat deidentify` (several inputs, a folder, or `-o DIR/`) and `fat batch plan |
//! submit | run | status | report`. This file has the flags, the settings passed on to every video, and the
//! Ctrl-C and SIGTERM handlers; `commands.rs` runs each command and prints its summary. The work is
//! in `fat::batch`.

mod commands;

pub use commands::run_local;

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::{bail, Context};
use clap::{ArgAction, Args as _, CommandFactory, Subcommand};

use fat::batch::manifest::Manifest;
use fat::batch::pool::Interrupts;
use fat::batch::runs::Registration;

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
    /// Batch mode: hash each input's content (SHA-256, with its landmark file's) into its completion
    /// record, and take a video for done only if the hash is the same, so that an input changed in
    /// place with its size and modification time kept is redone. Off by default, since it reads
    /// every input in full at every run (a re-run of a done archive then takes as long as reading
    /// it); without it an input is compared by size and modification time. A record made without the
    /// flag holds no hash: its video is redone the first time the flag is given.
    #[arg(long)]
    pub verify_inputs: bool,
}

impl BatchFlags {
    /// One video to one file: the batch flags have no meaning.
    pub fn refuse_in_single_mode(&self) -> anyhow::Result<()> {
        let given = [
            ("--jobs", self.jobs.is_some()),
            ("--target-map", self.target_map.is_some()),
            ("--landmarks-suffix", self.landmarks_suffix.is_some()),
            ("--verify-inputs", self.verify_inputs),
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

/// What "done" means, and one batch at a time on a folder: the end of `fat batch --help`.
const BATCH_HELP: &str = "\
Done: a video is done when its completion record (OUTDIR/.fat-batch/done/) agrees with its input \
(size and modification time; with --verify-inputs, its content's SHA-256), its output, this fat's \
version and the settings (every de-identification flag with its value, the targets by content, the \
files the flags name); anything else is redone, and `fat batch status` says why (\"made by fat \
0.1.0; this is fat 0.2.0\", \"made with other settings (other flags: --crf=30 (was --crf=20))\").

One batch at a time: a batch registers in OUTDIR/.fat-batch/runs/ while it works (a Slurm job array \
while it is queued); one whose settings differ from those of a batch at work there refuses before \
any work, naming that batch (host, pid, start) and how the settings differ. Batches with the same \
settings (the tasks of one array, a local run beside it) share the work, each video done once.";

/// `fat batch`: a batch as a job array (Slurm, or any engine that hands out indices).
#[derive(Debug, clap::Args)]
#[command(after_help = BATCH_HELP)]
pub struct Args {
    #[command(subcommand)]
    pub command: BatchCommand,
}

#[derive(Debug, Subcommand)]
pub enum BatchCommand {
    /// Plan a batch (write OUTDIR/.fat-batch/manifest.json) without running it: for engines that
    /// run `fat batch run OUTDIR --index I` themselves (Kubernetes, GNU parallel). Refused while a
    /// batch with other settings is at work on OUTDIR.
    Plan(PlanArgs),
    /// Plan a batch and submit its pending videos as a Slurm job array (registered on OUTDIR while
    /// queued; refused while a batch with other settings is at work there).
    Submit(SubmitArgs),
    /// De-identify one item of a planned batch (what each array task runs; safe to run twice).
    Run(RunArgs),
    /// Count a batch's items done, failed, running and pending (with why: not done yet, its input
    /// changed, made by another fat or with other settings …), the errors, and the batches at work.
    Status(StatusArgs),
    /// Write the batch's report: a review page with a row a video (--html: its state, the audit's
    /// verdict, its faces, how often the person was recognized, a link to the video's own page:
    /// OUTPUT.html, which a batch run with --audit writes beside each output, else OUTPUT's name
    /// with .html made by hand with `fat audit`), failures first, and the JSON batch report (--json).
    Report(ReportArgs),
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
    /// Checks the settings, plans the batch, registers it (refused when another batch with other
    /// settings is at work on the folder) and writes its manifest.
    fn plan(&self, strict: bool, subcommand: &str) -> anyhow::Result<(Manifest, Registration)> {
        if self.batch.jobs.is_some() {
            bail!("--jobs is for `fat deidentify DIR -o OUTDIR/`; a job array runs its tasks as the engine allows (sbatch: --array-limit)");
        }
        self.settings.validate()?;
        commands::plan_batch(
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

#[derive(Debug, clap::Args)]
pub struct ReportArgs {
    /// The output folder of a batch.
    pub outdir: PathBuf,
    /// Write the batch's review page (one self-contained HTML file).
    #[arg(long)]
    pub html: Option<PathBuf>,
    /// Write the batch report as JSON (as `fat deidentify DIR -o OUTDIR/ --report` does).
    #[arg(long)]
    pub json: Option<PathBuf>,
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

/// The settings flags (`deidentify::Settings`) of this command line, in their definition order, as
/// `--flag` or `--flag=value`, every one that has a value (given, or its default: what the video
/// is made with, however it was spelled), and the files they name: what every video of the batch
/// gets, and what its record compares. `path` is the subcommand (`["deidentify"]`, `["batch",
/// "submit"]`).
pub(super) fn settings_args(path: &[&str]) -> anyhow::Result<(Vec<String>, Vec<PathBuf>)> {
    let root = super::Cli::command().try_get_matches_from(std::env::args_os())?;
    let mut m = &root;
    for p in path {
        m = m
            .subcommand_matches(p)
            .with_context(|| format!("no {p} subcommand on the command line"))?;
    }
    let defs = super::deidentify::Settings::augment_args(clap::Command::new("settings"));
    let (mut out, mut files) = (Vec::new(), Vec::new());
    for arg in defs.get_arguments() {
        let id = arg.get_id().as_str();
        let Some(long) = arg.get_long().filter(|_| m.value_source(id).is_some()) else {
            continue;
        };
        match arg.get_action() {
            ArgAction::SetTrue => {
                if matches!(m.try_get_one::<bool>(id), Ok(Some(true))) {
                    out.push(format!("--{long}"));
                }
            }
            _ => {
                for v in m.get_raw(id).into_iter().flatten() {
                    let mut v = PathBuf::from(v);
                    if PATH_FLAGS.contains(&long) {
                        // A file named relative to here: the tasks run elsewhere (Slurm: in OUTDIR).
                        if v.is_relative() {
                            v = std::path::absolute(&v).unwrap_or(v);
                        }
                        files.push(v.clone());
                    }
                    out.push(format!("--{long}={}", v.display()));
                }
            }
        }
    }
    Ok((out, files))
}

fn current_fat() -> anyhow::Result<PathBuf> {
    std::env::current_exe().context("finding the fat binary (to run each video)")
}

pub fn run(a: Args, quiet: bool, strict: bool) -> anyhow::Result<ExitCode> {
    match a.command {
        BatchCommand::Plan(p) => commands::plan_only(p, strict),
        BatchCommand::Submit(s) => commands::submit(s, quiet, strict),
        BatchCommand::Run(r) => commands::run_one(r),
        BatchCommand::Status(s) => commands::show_status(s),
        BatchCommand::Report(r) => commands::write_report(r),
    }
}
