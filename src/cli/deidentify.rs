//! `fat deidentify`: the main job.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context};
use clap::ValueEnum;

use fat::composite::CompositeOptions;
use fat::landmarks::LandmarkTrack;
use fat::pipeline::{self, DeidentifyConfig};
use fat::privacy::GateConfig;
use fat::target::ModelKind;
use fat::video::EncoderSettings;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Obscure {
    /// The last known face box, grown (more the longer the gap lasts).
    Box,
    /// The whole frame.
    Frame,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Method {
    /// The personalized bilinear regression (needs a target built with --model).
    Personal,
    /// The generic regression (needs a target built with --model).
    Generic,
    /// No appearance change: the target's photo warped to the transferred shape.
    Direct,
    /// The source's own appearance change (its wrinkles) laid on the target: the paper's baseline.
    Copy,
}

/// How the face is drawn and when it is obscured: shared by `fat deidentify` and `fat live`.
#[derive(Debug, clap::Args)]
pub struct FaceArgs {
    /// The appearance model (default: the best one the target file has).
    #[arg(long, value_enum)]
    pub method: Option<Method>,
    /// Keep the target's own skin colour instead of adapting it to the source's.
    #[arg(long)]
    pub no_color_match: bool,
    /// Draw the target's mouth interior instead of the source's (teeth, tongue).
    #[arg(long)]
    pub no_source_mouth: bool,
    /// Width of the feathered edge as a fraction of the face size.
    #[arg(long, default_value_t = 0.06)]
    pub feather: f64,
    /// How far above the brows the target's forehead is drawn, in eye distances (the distance
    /// between the eyes' centres) at the middle of the face; 0 stops at the brows, which leaves the
    /// person's forehead and hairline, by which a face recognizer still knows them.
    #[arg(long, default_value_t = fat::composite::FOREHEAD)]
    pub forehead: f64,
    /// Landmark rows with a lower confidence count as missing.
    #[arg(long, default_value_t = 0.5)]
    pub min_confidence: f64,
    /// Frames without usable landmarks that keep the last good face before the face is obscured (at
    /// most 10); only where the tracker or the row places the face now, and that is where it was.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(0..=10))]
    pub hold_frames: u32,
    /// What is obscured when the face cannot be replaced.
    #[arg(long, value_enum, default_value_t = Obscure::Box)]
    pub obscure: Obscure,
    /// Give no face a target: every face is obscured (--others), none replaced. Without this or
    /// --target, every face gets a built-in target (`fat targets` lists them).
    #[arg(long)]
    pub obscure_all: bool,
    /// Which built-in targets a face may get: of the person's apparent sex (`match`, to dlib's face
    /// recognizer), `any`, or only `female` or `male` ones. Among those, each face gets the one
    /// furthest from the person.
    #[arg(long, value_enum, default_value_t = TargetSex::Match)]
    pub target_sex: TargetSex,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum TargetSex {
    /// The person's own apparent sex.
    Match,
    /// Any built-in target.
    Any,
    /// Female targets only.
    Female,
    /// Male targets only.
    Male,
}

impl TargetSex {
    pub fn policy(self) -> fat::pipeline::choose::SexPolicy {
        use fat::pipeline::choose::SexPolicy;
        match self {
            TargetSex::Match => SexPolicy::Match,
            TargetSex::Any => SexPolicy::Any,
            TargetSex::Female => SexPolicy::Female,
            TargetSex::Male => SexPolicy::Male,
        }
    }
}

impl FaceArgs {
    pub fn validate(&self) -> anyhow::Result<()> {
        if !(0.0..=0.5).contains(&self.feather) {
            bail!(
                "invalid --feather {} (expected 0 ..= 0.5)",
                super::num(self.feather)
            );
        }
        if !(0.0..=2.0).contains(&self.forehead) {
            bail!(
                "invalid --forehead {} (expected 0 ..= 2 eye distances)",
                super::num(self.forehead)
            );
        }
        super::check_min_confidence(self.min_confidence)
    }

    pub fn method(&self) -> Option<pipeline::Method> {
        self.method.map(|m| match m {
            Method::Personal => pipeline::Method::Model(ModelKind::Personal),
            Method::Generic => pipeline::Method::Model(ModelKind::Generic),
            Method::Direct => pipeline::Method::Model(ModelKind::Direct),
            Method::Copy => pipeline::Method::Copy,
        })
    }

    pub fn composite(&self) -> CompositeOptions {
        CompositeOptions {
            feather: self.feather,
            color_match: !self.no_color_match,
            mouth_from_source: !self.no_source_mouth,
            forehead: self.forehead,
            ..CompositeOptions::default()
        }
    }

    pub fn gate(&self) -> GateConfig {
        GateConfig {
            hold_frames: self.hold_frames,
            obscure_whole_frame: self.obscure == Obscure::Frame,
            ..GateConfig::default()
        }
    }
}

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The input video: a file, a URL, or `-` for stdin. Several videos, or folders (searched
    /// recursively for videos), de-identify each into the output folder: see --jobs.
    #[arg(required = true)]
    pub inputs: Vec<String>,
    /// Per-frame landmarks of the input (OpenFace 2.x CSV, one row per frame and face_id), matched
    /// to frames by frame number and checked against the video; without it the built-in tracker
    /// finds every face.
    #[arg(short, long)]
    pub landmarks: Option<PathBuf>,
    /// A target file made by `fat target`, or a built-in target (`builtin:NAME`, see `fat targets`).
    /// Give it several times for several people: faces take the targets in order of first
    /// appearance and keep them; faces beyond them are obscured (--others). Without it, every face
    /// gets a built-in target, chosen per person (--target-sex; --obscure-all for none).
    #[arg(short, long)]
    pub target: Vec<PathBuf>,
    /// The output video, or `-` for stdout (then --format is needed). With several inputs, a folder
    /// input, or a value ending in `/`: the output folder (batch mode), where each output keeps its
    /// input's path below the folder given; the videos done with these settings are skipped, and a
    /// batch refuses while another with other settings is at work on the folder (`fat batch
    /// --help`). The input's audio, subtitles, data streams, attachments, chapters and metadata are
    /// copied as far as the container holds them (mp4: of text subtitles only mov_text, no
    /// attachments; mkv: no mov_text); other video streams and cover art (they may show faces),
    /// location metadata and GPS telemetry never are; each stream left out is warned of, saying why.
    #[arg(short, long)]
    pub output: String,
    #[command(flatten)]
    pub batch: super::batch::BatchFlags,
    #[command(flatten)]
    pub settings: Settings,
    /// Also write a PNG of source | output for a few frames.
    #[arg(long)]
    pub side_by_side: Option<PathBuf>,
    /// Write the run's summary as JSON, with how the output was made (`settings`: every flag with its
    /// value, the targets, the landmark file; `command`), which `fat audit --report` puts on its
    /// review page (batch mode: the batch report, every video's summed).
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Write one CSV row per frame and face: frame, pts, face_id, status (replaced, held, obscured,
    /// caught), and the box changed.
    #[arg(long)]
    pub frames_log: Option<PathBuf>,
    /// With --audit: write the review page, one self-contained HTML file for whoever decides
    /// whether the output may be shared (`fat audit --help`); it holds no pixel of the original
    /// unless --show-original is given.
    #[arg(long, requires = "audit")]
    pub html: Option<PathBuf>,
    /// On the review page, show the original beside each picture of the output (the page then
    /// shows identifiable faces, and says so at its top).
    #[arg(long, requires = "html")]
    pub show_original: bool,
    /// Print `fat-progress frames N` lines on stdout as frames are encoded (for the batch runner).
    #[arg(long, hide = true)]
    pub batch_progress: bool,
}

/// How every video is de-identified: the flags that a batch gives each of its videos, and that its
/// completion records compare (another value redoes the video).
#[derive(Debug, clap::Args)]
pub struct Settings {
    #[command(flatten)]
    pub find: super::faces::FindArgs,
    /// Output container (e.g. mp4, matroska, mov); by default from the output's extension.
    #[arg(short, long)]
    pub format: Option<String>,
    /// Force the input format (e.g. matroska for a pipe that FFmpeg cannot probe).
    #[arg(long)]
    pub input_format: Option<String>,
    /// x264 preset.
    #[arg(long, default_value = "veryfast")]
    pub preset: String,
    /// x264 constant rate factor (0 = lossless … 51).
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u32).range(0..=51))]
    pub crf: u32,
    /// Video encoder (any FFmpeg encoder name).
    #[arg(long, default_value = "libx264")]
    pub codec: String,
    /// Encoder threads (0 = automatic).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Leave the input's audio out instead of copying it (subtitles, data streams, attachments,
    /// chapters and metadata are still copied).
    #[arg(long)]
    pub no_audio: bool,
    #[command(flatten)]
    pub face: FaceArgs,
    /// The frame (1-based, as in the landmark file) showing the source's neutral face; by default
    /// each face's neutral is estimated from the whole clip, each region at rest (the mouth closed,
    /// the brows and eyes at rest).
    #[arg(long)]
    pub neutral_frame: Option<u64>,
    /// With the built-in tracker: do not track the whole clip first; estimate each face's neutral
    /// from the frames as they come (faster; until the mouth has closed once, it follows the mouth less well). Always
    /// so for stdin, pipes and devices.
    #[arg(long)]
    pub one_pass: bool,
    /// Do not compare the targets' photos with the person in the video before the work (by default a
    /// target whose photo already looks like the person is warned of: its output may be
    /// recognized). dlib's recognizer takes all synthetic faces, such as the samples', for one person.
    #[arg(long)]
    pub no_lookalike_check: bool,
    /// Capacity of each channel between pipeline stages.
    #[arg(long, default_value_t = 4)]
    pub channel_capacity: usize,
    /// Stop after this many frames.
    #[arg(long)]
    pub max_frames: Option<u64>,
    /// After the run, audit the output against the input (`fat audit` with its defaults): the
    /// verdict goes into the summary and --report (`audit`); a failed audit exits 1. In batch mode
    /// each video's review page is written beside its output (`clip.mp4.html`), and a video whose
    /// audit fails is a failed item whose output and page are kept.
    #[arg(long)]
    pub audit: bool,
}

impl Settings {
    /// The encoder's settings.
    pub fn encoder(&self) -> EncoderSettings {
        EncoderSettings {
            codec: self.codec.clone(),
            preset: self.preset.clone(),
            crf: self.crf,
            threads: self.threads,
            format: self.format.clone(),
            copy_audio: !self.no_audio,
            copy_streams: true,
            low_latency: false,
        }
    }

    /// Checks the values (no I/O).
    pub fn validate(&self) -> anyhow::Result<()> {
        self.face.validate()?;
        self.find.validate()?;
        super::check_channel_capacity(self.channel_capacity)?;
        super::check_threads(self.threads)?;
        super::check_max_frames(self.max_frames)?;
        if self.neutral_frame == Some(0) {
            bail!(
                "invalid --neutral-frame 0 (frames are numbered from 1, as in the landmark file)"
            );
        }
        Ok(())
    }
}

impl Args {
    /// Checks the flags' values and combinations (no I/O).
    pub fn validate(&self) -> anyhow::Result<()> {
        if self.output == "-" && self.settings.format.is_none() {
            bail!("writing to stdout needs --format (e.g. -f matroska)");
        }
        self.settings.validate()
    }

    /// Batch mode: several inputs, a folder among them, or an output ending in `/`.
    pub fn is_batch(&self) -> bool {
        self.inputs.len() > 1
            || self.output.ends_with('/')
            || self.inputs.iter().any(|i| Path::new(i).is_dir())
    }
}

/// Checks before any work that FFmpeg can write `output` (given with `flag`; `None`: each output
/// is checked when it is written) with `encoder` (container, encoder, preset), naming the flag to
/// change.
pub(super) fn check_encoder(
    flag: &str,
    output: Option<&str>,
    encoder: &EncoderSettings,
) -> anyhow::Result<()> {
    use fat::video::SettingsError;
    let name = output.unwrap_or_default();
    fat::video::check_settings(output, encoder).map_err(|e| match (e, &encoder.format) {
        (SettingsError::Container(m), Some(f)) => anyhow::anyhow!("--format {f}: {m}"),
        // `fat deidentify` can also name the container; `fat live --record` cannot.
        (SettingsError::Container(m), None) if flag == "-o" => anyhow::anyhow!(
            "-o {name}: {m}, or name the container with -f, --format (mp4, matroska, mpegts …)"
        ),
        (SettingsError::Container(m), None) => anyhow::anyhow!("{flag} {name}: {m}"),
        (SettingsError::Codec(m), _) => anyhow::anyhow!("--codec {}: {m}", encoder.codec),
        (SettingsError::Preset(m), _) => {
            anyhow::anyhow!("--preset {} (--crf {}): {m}", encoder.preset, encoder.crf)
        }
    })
}

pub fn run(a: Args, quiet: bool, strict: bool) -> anyhow::Result<ExitCode> {
    if a.is_batch() {
        return super::batch::run_local(a, quiet, strict);
    }
    a.batch.refuse_in_single_mode()?;
    // First, so that a Ctrl-C during the set-up (loading models) is handled too.
    let quit = super::interrupt_flag();
    let input = a.inputs[0].clone();
    let mut inputs: Vec<&Path> = vec![Path::new(&input)];
    inputs.extend(super::faces::target_files(&a.target));
    inputs.extend(a.landmarks.as_deref());
    super::check_outputs(
        &[
            ("-o", Some(Path::new(&a.output))),
            ("--report", a.report.as_deref()),
            ("--frames-log", a.frames_log.as_deref()),
            ("--side-by-side", a.side_by_side.as_deref()),
            ("--html", a.html.as_deref()),
        ],
        &inputs,
    )?;
    // The page shows each face's status per frame: without a --frames-log, one is kept aside.
    let log_dir = match (&a.html, &a.frames_log) {
        (Some(_), None) => Some(tempfile::tempdir().context("a folder for the frames log")?),
        _ => None,
    };
    let frames_log = match &log_dir {
        Some(d) => Some(d.path().join("frames.csv")),
        None => a.frames_log.clone(),
    };
    let st = a.settings;
    let encoder = st.encoder();
    check_encoder("-o", Some(&a.output), &encoder)?;
    if st.audit {
        super::audit::check_before_deidentify(&input, &a.output)?;
    }
    let (targets, chooser) = super::faces::resolve_targets(&a.target, &st.face, quiet)?;
    if !st.no_lookalike_check {
        let files: Vec<PathBuf> = super::faces::target_files(&a.target)
            .map(Path::to_path_buf)
            .collect();
        warn_lookalike_targets(&input, st.input_format.as_deref(), &files);
    }
    let file = match &a.landmarks {
        Some(path) => {
            let track = LandmarkTrack::load(path)?;
            if track.rows.is_empty() {
                bail!("{}: no landmark rows", path.display());
            }
            Some(track)
        }
        None => {
            if !quiet {
                eprintln!("fat: no --landmarks: finding and tracking every face");
            }
            None
        }
    };
    let landmarks = st.find.source(file, st.face.min_confidence)?;
    let config = DeidentifyConfig {
        input: input.clone(),
        input_format: st.input_format,
        output: a.output.clone(),
        encoder,
        landmarks,
        min_confidence: st.face.min_confidence,
        targets,
        chooser,
        others: st.find.others(),
        method: st.face.method(),
        composite: st.face.composite(),
        gate: st.face.gate(),
        verify: st.find.verify(false)?,
        // A face first found is covered in the frames before it: the search interval, and twice
        // as much again for a search running in the background (it may lag by that).
        look_behind: 5 * st.find.detect_every as usize,
        frames_log: frames_log.clone(),
        neutral_frame: st.neutral_frame.map(|f| f - 1),
        first_pass: !st.one_pass,
        channel_capacity: st.channel_capacity,
        max_frames: st.max_frames,
        side_by_side: a.side_by_side.clone(),
        progress: !quiet && super::stderr_is_terminal(),
        quit,
    };
    let mut report = pipeline::run(config).with_context(|| format!("de-identifying {input}"))?;
    report.settings = settings_of(&a.target, a.landmarks.as_deref())?;
    report.command = Some(super::command_line());
    eprintln!("fat: {}", report.summary_line());
    let audit = if st.audit && !report.interrupted {
        // The first face's target (a built-in one's name, `builtin:NAME`, when chosen by fat).
        let target = a.target.first().cloned().or_else(|| {
            report
                .targets
                .values()
                .next()
                .map(|t| PathBuf::from(&t.name))
        });
        Some(super::audit::after_deidentify(
            &input,
            &a.output,
            target,
            a.html.is_some(),
        )?)
    } else {
        None
    };
    if let (Some(path), Some((result, config))) = (&a.html, &audit) {
        let log = frames_log
            .as_deref()
            .map(fat::review::FramesLog::load)
            .transpose()?;
        let run = fat::review::RunFacts::of(&report);
        let review = fat::review::Review {
            audit: result,
            made_with: run.made_with(),
            audited_with: super::audit::audited_with(config, &result.report),
            run: Some(run),
            log,
            show_original: a.show_original,
        };
        review.write(path, &inputs)?;
    }
    let audit = audit.map(|(r, _)| r.report);
    if let Some(path) = &a.report {
        let mut json = serde_json::to_value(&report)?;
        if let (Some(audit), Some(map)) = (&audit, json.as_object_mut()) {
            map.insert("audit".into(), serde_json::to_value(audit)?);
        }
        let json = serde_json::to_string_pretty(&json)?;
        fat::outfile::write_bytes(path, json.as_bytes(), &inputs)
            .with_context(|| format!("writing the report {}", path.display()))?;
    }
    if report.interrupted {
        let tracked = report.first_pass.as_ref().map_or(0, |p| p.frames);
        eprintln!(
            "fat: interrupted: {} holds the first {} frames, de-identified{}",
            a.output,
            report.frames,
            if tracked > report.frames {
                format!(" (of the {tracked} tracked before the Ctrl-C)")
            } else {
                String::new()
            }
        );
        return Ok(ExitCode::from(130));
    }
    if audit.is_some_and(|r| r.verdict == fat::audit::Verdict::Fail) {
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}

/// How the output was made, for the run report (`settings`) and so the review page: the targets,
/// the landmark file, and every de-identification setting with its value (given or default): the
/// list that a batch's completion records hash ([`super::batch::settings_args`]), with the targets
/// and the landmark file by name.
fn settings_of(
    targets: &[PathBuf],
    landmarks: Option<&Path>,
) -> anyhow::Result<Vec<fat::pipeline::Setting>> {
    let setting = |flag: &str, value: String| fat::pipeline::Setting {
        flag: flag.to_string(),
        value,
    };
    let mut v: Vec<_> = targets
        .iter()
        .map(|t| setting("--target", t.display().to_string()))
        .collect();
    if targets.is_empty() {
        v.push(setting(
            "--target",
            "(none: built-in targets chosen per person)".into(),
        ));
    }
    v.push(setting(
        "--landmarks",
        landmarks.map_or("(none: every face tracked by fat)".into(), |l| {
            l.display().to_string()
        }),
    ));
    let (flags, _) = super::batch::settings_args(&["deidentify"])?;
    for f in flags {
        let (k, val) = f.split_once('=').unwrap_or((&f, ""));
        v.push(setting(k, val.to_string()));
    }
    Ok(v)
}

/// Warns about each target whose photo already looks like the person in the video (see
/// [`fat::audit::lookalike`]); needs the face recognition model (`make deps`) and an input that can
/// be read twice; says nothing otherwise.
fn warn_lookalike_targets(input: &str, input_format: Option<&str>, targets: &[PathBuf]) {
    if targets.is_empty() || !Path::new(input).is_file() {
        return;
    }
    match fat::audit::lookalike::target_distances(input, input_format, targets) {
        Ok(Some(d)) => {
            for (t, d) in targets.iter().zip(d) {
                if d < fat::audit::report::TARGET_TOO_CLOSE {
                    tracing::warn!(
                        "--target {}: its photo is {d:.2} from the person in {input} to dlib's face \
                         recognizer (the same person below {}; an output comes nearer its source \
                         than the photo is), so the output may be recognized: choose a target \
                         further away, and check the output with `fat audit`",
                        t.display(),
                        fat::recognize::SAME_PERSON
                    );
                }
            }
        }
        Ok(None) => tracing::debug!("look-alike check skipped: no face model or no face found"),
        Err(e) => tracing::debug!("look-alike check skipped: {e}"),
    }
}
