//! Subcommands: one file each. Parsing does no I/O; each `run` validates its arguments into the
//! library's config and calls the library.

mod audit;
mod batch;
mod bench;
mod deidentify;
mod faces;
mod landmarks;
mod live;
mod synth;
mod target;
mod targets;
mod train;
mod transfer;
mod window;

#[cfg(test)]
mod fuzz;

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
    /// Fail (exit 1) when the run warned: a truncated input, surplus landmark rows, a frame filled
    /// because a check failed … (the output is still written; the warnings are listed at the end).
    #[arg(long, global = true)]
    pub strict: bool,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Replace the face in a video with a target's face performing the same actions (several
    /// videos or folders: each into an output folder).
    Deidentify(deidentify::Args),
    /// A batch of videos as a job array: submit it to Slurm, run one item, show its status.
    Batch(batch::Args),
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
    /// The built-in targets (face averages that are nobody): list them, or build them from the
    /// London set.
    Targets(targets::Args),
}

impl Command {
    /// Checks the subcommand's flags (values and combinations) before anything is opened: the low
    /// layer of the CLI, run before the subcommand's `run`.
    pub fn validate(&self) -> anyhow::Result<()> {
        match self {
            Command::Deidentify(a) => a.validate(),
            Command::Batch(_) => Ok(()),
            Command::Live(a) => a.validate(),
            Command::Target(_) => Ok(()),
            Command::Landmarks(a) => a.validate(),
            Command::Transfer(a) => a.validate(),
            Command::Synth(a) => a.validate(),
            Command::Bench(a) => a.validate(),
            Command::Train(a) => a.validate(),
            Command::Eval(a) => a.validate(),
            // The audit checks its own flags: its errors exit 2, as its verdicts exit 0 and 1.
            Command::Audit(_) => Ok(()),
            Command::Targets(_) => Ok(()),
        }
    }
}

/// A flag's number in an error message: as written for ordinary values, in exponent notation for huge
/// or tiny ones (1e300 is not 301 digits).
fn num(v: f64) -> String {
    if v != 0.0 && v.is_finite() && !(1e-4..1e9).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        v.to_string()
    }
}

/// `--channel-capacity`: frames between two stages.
fn check_channel_capacity(n: usize) -> anyhow::Result<()> {
    if !(1..=256).contains(&n) {
        anyhow::bail!("invalid --channel-capacity {n} (expected 1 ..= 256)");
    }
    Ok(())
}

/// `--threads` of the encoder (FFmpeg takes a C int).
fn check_threads(n: usize) -> anyhow::Result<()> {
    if n > 1024 {
        anyhow::bail!("invalid --threads {n} (expected 0 = automatic ..= 1024)");
    }
    Ok(())
}

fn check_max_frames(n: Option<u64>) -> anyhow::Result<()> {
    if n == Some(0) {
        anyhow::bail!("invalid --max-frames 0 (expected at least 1)");
    }
    Ok(())
}

fn check_min_confidence(c: f64) -> anyhow::Result<()> {
    if !(0.0..=1.0).contains(&c) {
        anyhow::bail!("invalid --min-confidence {} (expected 0 ..= 1)", num(c));
    }
    Ok(())
}

pub fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    cli.command.validate()?;
    let (quiet, strict) = (cli.quiet, cli.strict);
    match cli.command {
        Command::Deidentify(a) => deidentify::run(a, quiet, strict),
        Command::Batch(a) => batch::run(a, quiet, strict),
        Command::Live(a) => live::run(a, quiet),
        Command::Target(a) => target::run(a, quiet).map(|_| ExitCode::SUCCESS),
        Command::Landmarks(a) => landmarks::run(a, quiet),
        Command::Transfer(a) => transfer::run(a, quiet).map(|_| ExitCode::SUCCESS),
        Command::Synth(a) => synth::run(a, quiet).map(|_| ExitCode::SUCCESS),
        Command::Audit(a) => audit::run(a, quiet),
        Command::Bench(a) => bench::run(a, quiet).map(|_| ExitCode::SUCCESS),
        Command::Train(a) => train::run_train(a, quiet).map(|_| ExitCode::SUCCESS),
        Command::Eval(a) => train::run_eval(a, quiet).map(|_| ExitCode::SUCCESS),
        Command::Targets(a) => targets::run(a, quiet).map(|_| ExitCode::SUCCESS),
    }
}

/// Installs the Ctrl-C handler: the first press asks the run to drain and finalize its output, the
/// second exits at once.
pub fn interrupt_flag() -> Arc<AtomicBool> {
    let quit = Arc::new(AtomicBool::new(false));
    let q = quit.clone();
    let _ = ctrlc::set_handler(move || {
        if q.swap(true, Ordering::SeqCst) {
            let removed = fat::outfile::remove_temporaries();
            eprintln!(
                "fat: interrupted again, exiting without finalizing{}",
                if removed > 0 {
                    " (the unfinished output was removed)"
                } else {
                    ""
                }
            );
            std::process::exit(130);
        }
        eprintln!("fat: interrupted; finishing the frames in flight and finalizing the output (Ctrl-C again to abort)");
    });
    quit
}

/// Checks every output of a command before its work starts (see `fat::outfile::check`): each can be
/// written, none is an input, and no two are the same file. `outputs` pairs each with its flag.
pub fn check_outputs(
    outputs: &[(&str, Option<&std::path::Path>)],
    inputs: &[&std::path::Path],
) -> anyhow::Result<()> {
    let given: Vec<(&str, &std::path::Path)> = outputs
        .iter()
        .filter_map(|(flag, p)| p.map(|p| (*flag, p)))
        .collect();
    for (i, (flag, path)) in given.iter().enumerate() {
        fat::outfile::check(path, inputs).map_err(|e| anyhow::anyhow!("{flag}: {e}"))?;
        for (other_flag, other) in &given[..i] {
            let stdout = *path == std::path::Path::new("-");
            if (stdout && *other == *path) || (!stdout && fat::outfile::same_file(path, other)) {
                anyhow::bail!(
                    "{flag} and {other_flag} are the same file {}: give each its own path",
                    path.display()
                );
            }
        }
    }
    Ok(())
}

/// This process's command line, each argument quoted when the shell would split it.
pub fn command_line() -> String {
    std::env::args()
        .map(|a| {
            if !a.is_empty()
                && a.chars()
                    .all(|c| c.is_ascii_alphanumeric() || "-_=./:,+@".contains(c))
            {
                a
            } else {
                format!("'{}'", a.replace('\'', "'\\''"))
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

/// Prints an error with its whole chain of causes, as `main` does; a cause that the lines above
/// already say (an error that words its source into its own message) is not printed again.
pub fn print_error(err: &anyhow::Error) {
    for line in error_lines(err) {
        eprintln!("{line}");
    }
}

/// The lines [`print_error`] prints.
fn error_lines(err: &anyhow::Error) -> Vec<String> {
    let mut lines = vec![format!("fat: error: {err}")];
    for cause in err.chain().skip(1) {
        let text = cause.to_string();
        if !lines.iter().any(|l| l.contains(&text)) {
            lines.push(format!("  caused by: {text}"));
        }
    }
    lines
}

/// Whether stderr is a terminal (progress bars only there).
pub fn stderr_is_terminal() -> bool {
    use std::io::IsTerminal;
    std::io::stderr().is_terminal()
}

#[cfg(test)]
mod error_tests {
    #[derive(Debug, thiserror::Error)]
    #[error("target t.fatt: {0}")]
    struct WithSource(#[source] std::io::Error);

    #[test]
    fn a_cause_already_in_the_message_is_not_repeated() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "No such file or directory");
        let lines = super::error_lines(&anyhow::Error::new(WithSource(io)).context("loading"));
        // "loading", then the target's error; its source, already in it, is not printed again.
        assert_eq!(lines.len(), 2, "{lines:?}");
        assert!(
            lines[1].contains("target t.fatt: No such file"),
            "{lines:?}"
        );
        // A cause not said above is printed.
        let plain = anyhow::anyhow!("the inner cause").context("the outer");
        assert_eq!(super::error_lines(&plain).len(), 2);
    }
}
