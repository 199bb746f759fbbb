//! The `fat` command line: parse (clap), validate into the library's configs, run, print errors.
//!
//! Errors are printed with their whole chain of causes; a broken pipe on stdout (e.g. `| head`) is not
//! an error. Exit codes: 0 success, 1 error (with `--strict`, also any warning), 2 usage error (clap),
//! 130 interrupted by Ctrl-C.

mod cli;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let args = cli::Cli::parse();
    let (trace, inputs) = match &args.command {
        cli::Command::Bench(b) => (b.trace.clone(), b.inputs()),
        _ => (None, Vec::new()),
    };
    let progress = matches!(&args.command, cli::Command::Deidentify(d) if d.batch_progress);
    let inputs: Vec<&std::path::Path> = inputs.iter().map(|p| p.as_path()).collect();
    let logging = Logging {
        verbose: args.verbose,
        quiet: args.quiet,
        trace: trace.as_deref(),
        progress,
    };
    let _flush = match init_tracing(&logging, &inputs) {
        Ok(guard) => guard,
        Err(e) => {
            eprintln!("fat: error: {e}");
            return ExitCode::from(1);
        }
    };
    let strict = args.strict;
    match cli::run(args) {
        Ok(code) if strict && code == ExitCode::SUCCESS && fat::warnings::count() > 0 => {
            let n = fat::warnings::count();
            eprintln!(
                "fat: error: --strict: {n} warning{} (the result is not quite what was asked for):",
                if n == 1 { "" } else { "s" }
            );
            for m in fat::warnings::messages() {
                eprintln!("  {m}");
            }
            ExitCode::from(1)
        }
        Ok(code) => code,
        Err(err) => {
            if is_broken_pipe(&err) {
                return ExitCode::SUCCESS;
            }
            cli::print_error(&err);
            ExitCode::from(1)
        }
    }
}

fn is_broken_pipe(err: &anyhow::Error) -> bool {
    err.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|e| e.kind() == std::io::ErrorKind::BrokenPipe)
    })
}

/// What is logged where.
struct Logging<'a> {
    verbose: u8,
    quiet: bool,
    /// `fat bench --trace`: every frame's stage spans into a Chrome trace.
    trace: Option<&'a std::path::Path>,
    /// `fat deidentify --batch-progress`: frames encoded, as lines on stdout (`fat::batch::progress`).
    progress: bool,
}

/// `fat bench --trace`'s Chrome trace, written under a temporary name (`src/outfile.rs`): when
/// dropped, after the run whatever its result (a failed run's trace is the one to look at), it is
/// flushed and then renamed to its name.
struct Trace {
    guard: Option<tracing_chrome::FlushGuard>,
    file: Option<fat::outfile::OutFile>,
}

impl Drop for Trace {
    fn drop(&mut self) {
        drop(self.guard.take());
        if let Some(file) = self.file.take() {
            if let Err(e) = file.commit() {
                eprintln!("fat: error: --trace: {e}");
            }
        }
    }
}

/// Whether log lines on stderr are coloured: only when it is a terminal and `NO_COLOR` is not set
/// (<https://no-color.org>).
fn colour_on_stderr() -> bool {
    cli::stderr_is_terminal() && std::env::var_os("NO_COLOR").is_none_or(|v| v.is_empty())
}

/// Logs to stderr (filtered by -v/-q or FAT_LOG); with `trace`, also every frame's stage spans
/// (target `fat::frames`) into a Chrome trace file, written out when the returned guard drops.
fn init_tracing(logging: &Logging, inputs: &[&std::path::Path]) -> Result<Option<Trace>, String> {
    let Logging {
        verbose,
        quiet,
        trace,
        progress,
    } = *logging;
    use tracing_subscriber::layer::SubscriberExt;
    use tracing_subscriber::util::SubscriberInitExt;
    use tracing_subscriber::Layer;
    let default = match (quiet, verbose) {
        (true, _) => "error",
        (false, 0) => "warn",
        (false, 1) => "info",
        (false, 2) => "debug",
        _ => "trace",
    };
    let filter = tracing_subscriber::EnvFilter::try_from_env("FAT_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(format!("fat={default}")));
    let fmt = tracing_subscriber::fmt::layer()
        .with_writer(std::io::stderr)
        // Colour only for a person at a terminal: a log file or pipe gets plain text.
        .with_ansi(colour_on_stderr())
        .with_target(false)
        .without_time()
        .with_filter(filter);
    let frames = || {
        tracing_subscriber::filter::Targets::new().with_target("fat::frames", tracing::Level::TRACE)
    };
    let (chrome, guard) = match trace {
        Some(path) => {
            // Fail before the run, not after it, when the file cannot be written.
            let file =
                fat::outfile::OutFile::begin(path, inputs).map_err(|e| format!("--trace: {e}"))?;
            let writer = file
                .create_file()
                .map_err(|e| format!("--trace {}: {e}", path.display()))?;
            let (layer, guard) = tracing_chrome::ChromeLayerBuilder::new()
                .writer(writer)
                .include_args(true)
                .build();
            let trace = Trace {
                guard: Some(guard),
                file: Some(file),
            };
            (Some(layer.with_filter(frames())), Some(trace))
        }
        None => (None, None),
    };
    let progress =
        progress.then(|| fat::batch::progress::FrameProgress::default().with_filter(frames()));
    tracing_subscriber::registry()
        .with(fmt)
        .with(chrome)
        .with(progress)
        .with(fat::warnings::Counter)
        .init();
    Ok(guard)
}
