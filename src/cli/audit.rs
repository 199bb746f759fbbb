//! `fat audit`: is a de-identified video safe to share, and did it keep the expressions?
//!
//! Exit codes: 0 when the audit passes, 1 when it fails, 2 when it could not be done (a missing
//! model, an unreadable video, a bad argument).

use std::path::PathBuf;
use std::process::ExitCode;

use std::io::Write as _;

use anyhow::Context;

use fat::audit::{self, AuditConfig, Verdict};
use fat::detect::DetectorConfig;
use fat::review::{FramesLog, Review, RunFacts};

/// The exit code of an audit that could not be done.
pub const EXIT_ERROR: u8 = 2;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The original video.
    pub original: String,
    /// The de-identified video (frame for frame the original's, at the same size).
    pub deidentified: String,
    /// Write the figures and the verdict as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Look at every N-th frame (1 = every frame).
    #[arg(long, default_value_t = 3)]
    pub every: u32,
    /// Draw the four action curves (original against output) as a PNG.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Draw a contact sheet of the worst output frames as a PNG.
    #[arg(long)]
    pub sheet: Option<PathBuf>,
    /// The highest rate of re-identified frames that still passes (0 ..= 1).
    #[arg(long, default_value_t = 0.0)]
    pub max_reid: f64,
    /// A target photo or .fatt: also report how often the output looks like it.
    #[arg(long)]
    pub target: Option<PathBuf>,
    /// dlib's face recognition model (default: $FAT_FACE_MODEL, else
    /// models/dlib_face_recognition_resnet_model_v1.dat, which `make deps` fetches).
    #[arg(long)]
    pub face_model: Option<PathBuf>,
    /// The smallest face (width in pixels) the audit's face search must find.
    #[arg(long, default_value_t = 48.0)]
    pub min_face: f64,
    /// Search the whole frame for faces every N sampled frames.
    #[arg(long, default_value_t = 5)]
    pub detect_every: u32,
    /// Stop after this many frames.
    #[arg(long)]
    pub max_frames: Option<u64>,
    /// The dlib 68-point model of the tracker (default: $FAT_DLIB_MODEL, else Debian's).
    #[arg(long)]
    pub dlib_model: Option<PathBuf>,
    /// Write a review page: one self-contained HTML file for whoever decides whether the video may
    /// be shared (verdict in words, files and SHA-256, faces, expression figures, worst frames). It
    /// holds no pixel of the original unless --show-original is given.
    #[arg(long)]
    pub html: Option<PathBuf>,
    /// On the review page, show the original beside each picture of the output (the page then
    /// shows identifiable faces, and says so at its top).
    #[arg(long, requires = "html")]
    pub show_original: bool,
    /// The run's --frames-log, for the review page: each face's status in each frame.
    #[arg(long, requires = "html")]
    pub frames_log: Option<PathBuf>,
    /// The run's --report, for the review page: each face's target and counts, and how the output
    /// was made (its `settings`: every flag of `fat deidentify` with its value, the targets and the
    /// landmark file).
    #[arg(long, requires = "html")]
    pub report: Option<PathBuf>,
}

impl Args {
    /// The audit's config for these options (validated).
    pub fn config(&self) -> anyhow::Result<AuditConfig> {
        if !(1..=300).contains(&self.detect_every) {
            anyhow::bail!(
                "invalid --detect-every {} (expected 1 ..= 300 sampled frames)",
                self.detect_every
            );
        }
        let mut config = AuditConfig::new(&self.original, &self.deidentified)
            .with_every(self.every)
            .with_max_reid(self.max_reid)
            .with_face_model(self.face_model.clone())
            .with_target(self.target.clone())
            .with_keep_worst(if self.sheet.is_some() || self.html.is_some() {
                12
            } else {
                0
            });
        config.tracker.detect_every = self.detect_every;
        config.max_frames = self.max_frames;
        if let Some(m) = &self.dlib_model {
            config.tracker.tracker.model = m.clone();
        }
        config.detector = DetectorConfig {
            min_face: self.min_face,
            ..DetectorConfig::default()
        };
        config.validate()?;
        Ok(config)
    }

    /// Runs the audit, prints its summary and writes what was asked for.
    fn run(&self) -> anyhow::Result<Verdict> {
        let config = self.config()?;
        let inputs: Vec<&std::path::Path> = [&self.original, &self.deidentified]
            .into_iter()
            .map(std::path::Path::new)
            .chain(self.target.as_deref())
            .chain(self.face_model.as_deref())
            .chain(self.frames_log.as_deref())
            .chain(self.report.as_deref())
            .collect();
        super::check_outputs(
            &[
                ("--json", self.json.as_deref()),
                ("--plot", self.plot.as_deref()),
                ("--sheet", self.sheet.as_deref()),
                ("--html", self.html.as_deref()),
            ],
            &inputs,
        )?;
        // Read before the audit, so that a bad file is said at once.
        let run = self.report.as_deref().map(RunFacts::load).transpose()?;
        let log = self
            .frames_log
            .as_deref()
            .map(FramesLog::load)
            .transpose()?;
        let result = audit::run(&config)?;
        if let Some(path) = &self.json {
            let json = serde_json::to_string_pretty(&result.report)?;
            fat::outfile::write_bytes(path, json.as_bytes(), &inputs)
                .with_context(|| format!("writing the audit {}", path.display()))?;
        }
        if let Some(path) = &self.plot {
            audit::plot::write(&result, path)?;
        }
        if let Some(path) = &self.sheet {
            audit::sheet::write(&result, path)?;
        }
        if let Some(path) = &self.html {
            // How the output was made, from the run's report (`settings`), when given.
            let made_with = run.as_ref().map(RunFacts::made_with).unwrap_or_default();
            let review = Review {
                audit: &result,
                made_with,
                audited_with: audited_with(&config, &result.report),
                run,
                log,
                show_original: self.show_original,
            };
            review.write(path, &inputs)?;
        }
        // The figures go to stdout; a reader that stopped early (`| head`) is not an error.
        let mut out = std::io::stdout().lock();
        match writeln!(out, "{}", result.report.summary()) {
            Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => return Err(e.into()),
            _ => {}
        }
        Ok(result.report.verdict)
    }
}

pub fn run(a: Args, _quiet: bool) -> anyhow::Result<ExitCode> {
    match a.run() {
        Ok(Verdict::Pass) => Ok(ExitCode::SUCCESS),
        Ok(Verdict::Fail) => Ok(ExitCode::from(1)),
        Err(e) => {
            super::print_error(&e);
            Ok(ExitCode::from(EXIT_ERROR))
        }
    }
}

/// `fat deidentify --audit`: the checks before the run (an input that can be read again, an output
/// file, the recognition model present), so that a run is not wasted on an audit that cannot be done.
pub fn check_before_deidentify(input: &str, output: &str) -> anyhow::Result<()> {
    if input == "-" || output == "-" {
        anyhow::bail!("--audit needs the input and the output as files (not - for a pipe)");
    }
    AuditConfig::new(input, output).validate()?;
    fat::audit::FaceRecognizer::open(None)?;
    Ok(())
}

/// `fat deidentify --audit`: audits what the run wrote against its input with the defaults of `fat
/// audit` (with `target`, also how often the output looks like it; keeping pictures of the worst
/// frames for a review page when `pictures`) and prints the summary.
pub fn after_deidentify(
    input: &str,
    output: &str,
    target: Option<PathBuf>,
    pictures: bool,
) -> anyhow::Result<(fat::audit::Audit, AuditConfig)> {
    let config = AuditConfig::new(input, output)
        .with_target(target)
        .with_keep_worst(if pictures { 12 } else { 0 });
    let result = audit::run(&config).with_context(|| format!("auditing {output}"))?;
    for line in result.report.summary().lines() {
        eprintln!("fat: {line}");
    }
    Ok((result, config))
}

/// The audit's settings as the review page lists them.
pub fn audited_with(
    config: &AuditConfig,
    report: &fat::audit::AuditReport,
) -> Vec<(String, String)> {
    let mut v = vec![
        ("--every".to_string(), config.every.to_string()),
        ("--max-reid".into(), config.max_reid.to_string()),
        ("--min-face".into(), config.detector.min_face.to_string()),
        (
            "--detect-every".into(),
            config.tracker.detect_every.to_string(),
        ),
    ];
    if let Some(m) = config.max_frames {
        v.push(("--max-frames".into(), m.to_string()));
    }
    if let Some(t) = &config.target {
        v.push(("--target".into(), t.display().to_string()));
    }
    v.push(("face model".into(), report.face_model.clone()));
    v.push(("command".into(), super::command_line()));
    v
}
