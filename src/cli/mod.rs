//! Subcommands: one file each. Parsing does no I/O; each `run` validates its arguments into the
//! library's config and calls the library.

mod audit;
mod bench;
mod deidentify;
mod faces;
mod landmarks;
mod live;
mod synth;
mod target;
mod train;
mod transfer;
mod window;

use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use clap::{Parser, Subcommand};

/// Facial Action Transfer: de-identify faces in video while keeping their expressions.
#[derive(Debug, Parser)]
#[command(name = "fat", version, about, long_about = None, propagate_version = true)]
pub struct Cli {
    /// More log output (-v info, -vv debug); FAT_LOG overrides (e.g. FAT_LOG=fat=debug).
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    pub verbose: u8,
    /// No progress bar and only errors on stderr (the summary line is still printed).
    #[arg(short, long, global = true)]
    pub quiet: bool,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Replace the face in a video with a target's face performing the same actions.
    Deidentify(deidentify::Args),
    /// De-identify a camera or a paced input live, with a preview window (or headless).
    Live(live::Args),
    /// Build a target file from one neutral photo (its landmarks found if not given).
    Target(target::Args),
    /// Track a video's 68-point landmarks (dlib) and write them as an OpenFace CSV.
    Landmarks(landmarks::Args),
    /// Render the target's own photo performing a source's facial actions (the paper's Fig. 5).
    Transfer(transfer::Args),
    /// Make synthetic faces: the bundled samples, or a CK+-style training set.
    Synth(synth::Args),
    /// Audit a de-identified video against its original: re-identification, leaks, expressions kept
    /// (exit 0 pass, 1 fail, 2 error).
    Audit(audit::Args),
    /// Measure latency per stage and end to end, and throughput beside a plain transcode.
    Bench(bench::Args),
    /// Train the personalized bilinear regression on a dataset.
    Train(train::TrainArgs),
    /// Evaluate Direct warp, Copy, Generic, Per-Spec and Personal with the paper's protocol (Table 1).
    Eval(train::EvalArgs),
}

pub fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    let quiet = cli.quiet;
    match cli.command {
        Command::Deidentify(a) => deidentify::run(a, quiet),
        Command::Live(a) => live::run(a, quiet),
        Command::Target(a) => target::run(a, quiet).map(|_| ExitCode::SUCCESS),
        Command::Landmarks(a) => landmarks::run(a, quiet),
        Command::Transfer(a) => transfer::run(a, quiet).map(|_| ExitCode::SUCCESS),
        Command::Synth(a) => synth::run(a, quiet).map(|_| ExitCode::SUCCESS),
        Command::Audit(a) => audit::run(a, quiet),
        Command::Bench(a) => bench::run(a, quiet).map(|_| ExitCode::SUCCESS),
        Command::Train(a) => train::run_train(a, quiet).map(|_| ExitCode::SUCCESS),
        Command::Eval(a) => train::run_eval(a, quiet).map(|_| ExitCode::SUCCESS),
    }
}

/// Installs the Ctrl-C handler: the first press asks the run to drain and finalize its output, the
/// second exits at once.
pub fn interrupt_flag() -> Arc<AtomicBool> {
    let quit = Arc::new(AtomicBool::new(false));
    let q = quit.clone();
    let _ = ctrlc::set_handler(move || {
        if q.swap(true, Ordering::SeqCst) {
            eprintln!("fat: interrupted again, exiting without finalizing");
            std::process::exit(130);
        }
        eprintln!("fat: interrupted; finishing the frames in flight and finalizing the output (Ctrl-C again to abort)");
    });
    quit
}

/// Prints an error with its whole chain of causes, as `main` does.
pub fn print_error(err: &anyhow::Error) {
    eprintln!("fat: error: {err}");
    for cause in err.chain().skip(1) {
        eprintln!("  caused by: {cause}");
    }
}

/// Whether stderr is a terminal (progress bars only there).
pub fn stderr_is_terminal() -> bool {
    use std::io::IsTerminal;
    std::io::stderr().is_terminal()
}
