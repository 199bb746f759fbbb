//! `fat live`: de-identify a camera or a paced input as it plays, with a preview window.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{bail, Context};

use fat::landmarks::LandmarkTrack;
use fat::live::{self, FeedSpec, LandmarkFeed, LiveConfig, LiveLandmarks};
use fat::video::EncoderSettings;

use super::deidentify::FaceArgs;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The input: a camera (`/dev/video0`), a file or URL, or an FFmpeg lavfi source written
    /// `lavfi:GRAPH` (e.g. `lavfi:testsrc2=size=1280x720:rate=30`).
    #[arg(short, long)]
    pub input: String,
    /// Force the input format (`v4l2`, `lavfi`, `matroska` …).
    #[arg(long)]
    pub input_format: Option<String>,
    /// Camera frame size (e.g. 1280x720), passed to the device.
    #[arg(long)]
    pub video_size: Option<String>,
    /// Camera frame rate, passed to the device.
    #[arg(long)]
    pub framerate: Option<String>,
    /// Play a file at its own frame rate, as a camera would deliver it (lavfi sources always are).
    /// Without it a file is read as fast as it decodes, and the frames that the pipeline cannot
    /// de-identify in time are dropped (the summary says how many); `fat deidentify` keeps every frame.
    #[arg(long)]
    pub realtime: bool,
    /// Start the input again when it ends (files).
    #[arg(long = "loop")]
    pub looped: bool,
    /// A target file made by `fat target`, or `builtin:NAME`; several for several people (faces
    /// take them in order of first appearance; the other faces are obscured, see --others). Without
    /// it, every face gets a built-in target chosen per person (--target-sex; --obscure-all for none).
    #[arg(short, long)]
    pub target: Vec<PathBuf>,
    /// A landmark file in step with the input (OpenFace CSV; row N is the input's frame N). Without
    /// it or --landmarks-from, the built-in tracker (dlib) finds the landmarks.
    #[arg(short, long, conflicts_with = "landmarks_from")]
    pub landmarks: Option<PathBuf>,
    /// Landmarks from another process, one line per frame (OpenFace CSV with its header first, or
    /// JSON lines): `-` (stdin), a FIFO path, `tcp://127.0.0.1:PORT` (fat listens) or
    /// `udp://127.0.0.1:PORT`.
    #[arg(long)]
    pub landmarks_from: Option<String>,
    #[command(flatten)]
    pub find: super::faces::FindArgs,
    /// How long (ms) a frame waits for its landmark row before going on without it.
    #[arg(long, default_value_t = 20)]
    pub landmark_wait_ms: u64,
    #[command(flatten)]
    pub face: FaceArgs,
    /// Record the de-identified output (any container; low-latency x264). Only the video: the
    /// input's audio and other streams are not recorded (each is warned of), as frames are dropped
    /// to keep up.
    #[arg(long)]
    pub record: Option<String>,
    /// x264 preset of the recording.
    #[arg(long, default_value = "veryfast")]
    pub preset: String,
    /// x264 constant rate factor of the recording.
    #[arg(long, default_value_t = 23, value_parser = clap::value_parser!(u32).range(0..=51))]
    pub crf: u32,
    /// Write the output to a v4l2loopback device (a virtual camera for video-call apps).
    #[arg(long)]
    pub output_device: Option<String>,
    /// No window: print the figures every second instead.
    #[arg(long)]
    pub no_window: bool,
    /// Frames the ring between capture and the face stages holds.
    #[arg(long, default_value_t = 4)]
    pub ring: usize,
    /// Frames past the landmark stage at once (more: higher throughput, more delay).
    #[arg(long, default_value_t = 2)]
    pub in_flight: usize,
    /// Stop after this many seconds.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Stop after this many output frames.
    #[arg(long)]
    pub max_frames: Option<u64>,
    /// Write the summary as JSON (`frames`, `dropped`, `end_to_end`, `stages`, …).
    #[arg(long)]
    pub report: Option<PathBuf>,
}

/// The longest `--duration` (seconds; about 31 years): beyond it a deadline is not a time.
const MAX_DURATION: f64 = 1e9;
/// The longest `--landmark-wait-ms`: a frame that waits longer for its row has long been shown.
const MAX_LANDMARK_WAIT_MS: u64 = 60_000;

impl Args {
    /// Checks the flags' values and combinations (no I/O).
    pub fn validate(&self) -> anyhow::Result<()> {
        self.face.validate()?;
        self.find.validate()?;
        if self.ring == 0 || self.ring > 64 {
            bail!("invalid --ring {} (expected 1 ..= 64)", self.ring);
        }
        if self.in_flight == 0 || self.in_flight > 16 {
            bail!("invalid --in-flight {} (expected 1 ..= 16)", self.in_flight);
        }
        if let Some(d) = self.duration {
            if !(d > 0.0 && d <= MAX_DURATION) {
                bail!(
                    "invalid --duration {} (expected seconds > 0, at most {MAX_DURATION:e})",
                    super::num(d)
                );
            }
        }
        if self.landmark_wait_ms > MAX_LANDMARK_WAIT_MS {
            bail!(
                "invalid --landmark-wait-ms {} (expected 0 ..= {MAX_LANDMARK_WAIT_MS})",
                self.landmark_wait_ms
            );
        }
        super::check_max_frames(self.max_frames)?;
        if self.landmarks.is_some() && self.landmarks_from.is_some() {
            bail!("--landmarks and --landmarks-from exclude each other");
        }
        Ok(())
    }
}

pub fn run(a: Args, quiet: bool) -> anyhow::Result<ExitCode> {
    // First, so that a Ctrl-C during the set-up (loading models) is handled too.
    let quit = super::interrupt_flag();
    let (input, mut input_format) = match a.input.strip_prefix("lavfi:") {
        Some(graph) => (graph.to_string(), Some("lavfi".to_string())),
        None => (a.input.clone(), None),
    };
    if a.input_format.is_some() {
        input_format = a.input_format.clone();
    }
    if input_format.is_none() && live::is_device(&input) {
        input_format = Some("v4l2".into());
    }
    let mut input_options = Vec::new();
    if let Some(s) = &a.video_size {
        input_options.push(("video_size".to_string(), s.clone()));
    }
    if let Some(r) = &a.framerate {
        input_options.push(("framerate".to_string(), r.clone()));
    }
    let mut inputs: Vec<&std::path::Path> = vec![std::path::Path::new(&a.input)];
    inputs.extend(super::faces::target_files(&a.target));
    inputs.extend(a.landmarks.as_deref());
    super::check_outputs(
        &[
            ("--record", a.record.as_deref().map(std::path::Path::new)),
            ("--report", a.report.as_deref()),
            (
                "--output-device",
                a.output_device.as_deref().map(std::path::Path::new),
            ),
        ],
        &inputs,
    )?;
    let record = a.record.clone().map(|path| {
        let settings = EncoderSettings {
            preset: a.preset.clone(),
            crf: a.crf,
            ..EncoderSettings::default()
        };
        (path, settings)
    });
    if let Some((path, settings)) = &record {
        super::deidentify::check_encoder("--record", Some(path), settings)?;
    }
    let (targets, chooser) = super::faces::resolve_targets(&a.target, &a.face, quiet)?;
    let landmarks = match (&a.landmarks, &a.landmarks_from) {
        (Some(path), None) => {
            let track = LandmarkTrack::load(path)?;
            if track.rows.is_empty() {
                bail!("{}: no landmark rows", path.display());
            }
            LiveLandmarks::File(track)
        }
        (None, Some(spec)) => {
            let spec = FeedSpec::parse(spec).map_err(anyhow::Error::msg)?;
            LiveLandmarks::Feed(LandmarkFeed::open(&spec).map_err(anyhow::Error::msg)?)
        }
        (None, None) => {
            let (t, d) = a.find.tracker(a.face.min_confidence)?;
            LiveLandmarks::Tracker(t, d)
        }
        (Some(_), Some(_)) => bail!("--landmarks and --landmarks-from exclude each other"),
    };
    let mut window = if a.no_window {
        None
    } else {
        Some(super::window::open(&a.input)?)
    };
    let config = LiveConfig {
        input,
        input_format,
        input_options,
        realtime: a.realtime,
        looped: a.looped,
        landmarks,
        landmark_wait: Duration::from_millis(a.landmark_wait_ms),
        min_confidence: a.face.min_confidence,
        targets,
        chooser,
        others: a.find.others(),
        method: a.face.method(),
        composite: a.face.composite(),
        gate: a.face.gate(),
        verify: a.find.verify(true)?,
        record,
        output_device: a.output_device.clone(),
        ring: a.ring,
        in_flight: a.in_flight,
        record_timeline: false,
        max_frames: a.max_frames,
        duration: a.duration.map(Duration::from_secs_f64),
        print_status: a.no_window && !quiet,
        quit,
    };
    let report = live::run(config, window.as_mut().map(|w| w as &mut dyn live::Display))
        .with_context(|| format!("live from {}", a.input))?;
    eprintln!(
        "fat live: {} ({}): {} captured, {} dropped; end to end p50 {:.1} ms, p99 {:.1} ms",
        report.run.summary_line(),
        report.ended_by,
        report.captured,
        report.run.dropped,
        report.run.end_to_end.p50_ms,
        report.run.end_to_end.p99_ms
    );
    if report.run.dropped > 0 && !a.realtime && std::path::Path::new(&a.input).is_file() {
        tracing::warn!(
            "{} of {} frames were dropped: {} is a file, read as fast as it decodes, and fat live \
             keeps only the frames it de-identifies in time. Give --realtime to play it at its frame \
             rate, or use `fat deidentify` to de-identify every frame",
            report.run.dropped,
            report.captured,
            a.input
        );
    }
    if let Some(path) = &a.report {
        let json = serde_json::to_string_pretty(&report)?;
        fat::outfile::write_bytes(path, json.as_bytes(), &inputs)
            .with_context(|| format!("writing the report {}", path.display()))?;
    }
    if report.ended_by == "interrupted" {
        // Ctrl-C, as in `fat deidentify`: the recording is complete up to the interruption.
        return Ok(ExitCode::from(130));
    }
    Ok(ExitCode::SUCCESS)
}
