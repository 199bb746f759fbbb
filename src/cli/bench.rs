//! `fat bench`: latency and throughput of the pipeline on a file (or a synthetic clip), beside a plain
//! decode + encode of the same input with the same encoder settings, measured in the same run.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use anyhow::{bail, Context};
use serde_json::json;

use fat::landmarks::LandmarkTrack;
use fat::pipeline::{self, DeidentifyConfig, Summary, STAGES};
use fat::target::Target;
use fat::video::EncoderSettings;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The input video; without it a synthetic clip is made (see --resolution, --frames).
    pub input: Option<String>,
    /// Per-frame landmarks of the input; without them the built-in tracker finds them (and its cost
    /// is the landmark stage's).
    #[arg(short, long)]
    pub landmarks: Option<PathBuf>,
    /// Track the landmarks with the built-in tracker even when a file gives them (e.g. for the
    /// synthetic clip).
    #[arg(long)]
    pub track: bool,
    #[command(flatten)]
    pub find: super::faces::FindArgs,
    /// People in the synthetic clip (each replaced with the target).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=16))]
    pub faces: u32,
    /// The target file (default with a synthetic clip: a synthetic target).
    #[arg(short, long)]
    pub target: Option<PathBuf>,
    /// Frames to run (default: the whole input, or 150 synthetic frames).
    #[arg(long)]
    pub frames: Option<u64>,
    /// Size of the synthetic clip, WIDTHxHEIGHT.
    #[arg(long, default_value = "1280x720")]
    pub resolution: String,
    /// Encoder threads (0 = automatic).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Run on the first N cores only (like `taskset -c 0..N-1`), for figures comparable across
    /// machines; the reference transcode runs on the same cores.
    #[arg(long)]
    pub cores: Option<usize>,
    #[arg(long, default_value_t = 4)]
    pub channel_capacity: usize,
    #[arg(long, default_value = "veryfast")]
    pub preset: String,
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u32).range(0..=51))]
    pub crf: u32,
    /// Write the figures as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write a Chrome trace (chrome://tracing, Perfetto) of every frame's trip through the stages.
    #[arg(long)]
    pub trace: Option<PathBuf>,
}

impl Args {
    /// The files the benchmark reads, which no output of it may overwrite.
    pub fn inputs(&self) -> Vec<PathBuf> {
        [
            self.input.as_ref().map(PathBuf::from),
            self.target.clone(),
            self.landmarks.clone(),
        ]
        .into_iter()
        .flatten()
        .collect()
    }
}

fn ms(s: &Summary) -> serde_json::Value {
    json!({"p50_ms": s.p50_ms, "p95_ms": s.p95_ms, "p99_ms": s.p99_ms, "max_ms": s.max_ms, "mean_ms": s.mean_ms})
}

/// Restricts this process (the calling thread and every thread it starts later) to cores 0..n.
fn pin_to_cores(n: usize) -> anyhow::Result<()> {
    let available = std::thread::available_parallelism().map_or(1, |c| c.get());
    if n == 0 || n > available {
        bail!("invalid --cores {n} (this machine has {available})");
    }
    // SAFETY: `set` is a plain bit set that lives across the call; pid 0 is the calling thread.
    let rc = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        for c in 0..n {
            libc::CPU_SET(c, &mut set);
        }
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    if rc != 0 {
        bail!(
            "--cores {n}: sched_setaffinity failed: {}",
            std::io::Error::last_os_error()
        );
    }
    Ok(())
}

impl Args {
    /// Checks the flags' values and combinations (no I/O).
    pub fn validate(&self) -> anyhow::Result<()> {
        self.find.validate()?;
        super::check_channel_capacity(self.channel_capacity)?;
        super::check_threads(self.threads)?;
        if self.frames == Some(0) {
            bail!("invalid --frames 0 (expected at least 1)");
        }
        if self.cores == Some(0) {
            bail!("invalid --cores 0 (expected at least 1)");
        }
        match &self.input {
            Some(_) if self.target.is_none() => bail!("an input needs --target"),
            Some(_) => Ok(()),
            None => {
                let (w, h) = self.resolution()?;
                let frames =
                    usize::try_from(self.frames.unwrap_or(SYNTHETIC_FRAMES)).unwrap_or(usize::MAX);
                super::synth::check_sample(frames, w, h, self.faces as usize, "--resolution")
            }
        }
    }

    /// The synthetic clip's `--resolution`.
    fn resolution(&self) -> anyhow::Result<(u32, u32)> {
        self.resolution
            .split_once('x')
            .and_then(|(w, h)| Some((w.parse::<u32>().ok()?, h.parse::<u32>().ok()?)))
            .with_context(|| {
                format!(
                    "invalid --resolution {} (expected e.g. 1280x720, even sizes)",
                    self.resolution
                )
            })
    }
}

/// Frames of the synthetic clip when `--frames` is not given.
const SYNTHETIC_FRAMES: u64 = 150;

pub fn run(a: Args, quiet: bool) -> anyhow::Result<()> {
    if a.frames == Some(0) {
        bail!("invalid --frames 0: a benchmark needs at least 1 frame (default: 150 synthetic)");
    }
    let owned = a.inputs();
    let inputs: Vec<&std::path::Path> = owned.iter().map(PathBuf::as_path).collect();
    super::check_outputs(&[("--json", a.json.as_deref())], &inputs)?;
    if let Some(n) = a.cores {
        pin_to_cores(n)?;
    }
    let dir = tempfile::tempdir().context("creating a temporary folder")?;
    let (input, landmarks, target) = match &a.input {
        Some(i) => {
            let Some(t) = &a.target else {
                bail!("an input needs --target")
            };
            (i.clone(), a.landmarks.clone(), Target::load(t)?)
        }
        None => {
            let (w, h) = a.resolution()?;
            let frames = a.frames.unwrap_or(SYNTHETIC_FRAMES) as usize;
            if !quiet {
                eprintln!("fat: making a synthetic {w}x{h} clip of {frames} frames");
            }
            super::synth::write_sample(dir.path(), frames, w, h, a.faces as usize, 1, 30, true)?;
            let photo = image::open(dir.path().join("target.png"))?.to_rgb8();
            let pts = fat::landmarks::read_shape(&dir.path().join("target.pts"))?;
            let t = match &a.target {
                Some(t) => Target::load(t)?,
                None => Target::from_photo("synthetic", &photo, &pts)?,
            };
            (
                dir.path().join("clip.mp4").to_string_lossy().into_owned(),
                Some(dir.path().join("clip.csv")),
                t,
            )
        }
    };
    let settings = EncoderSettings {
        preset: a.preset.clone(),
        crf: a.crf,
        threads: a.threads,
        ..EncoderSettings::default()
    };
    let out = dir.path().join("bench_out.mp4");
    let config = DeidentifyConfig {
        input: input.clone(),
        input_format: None,
        output: out.to_string_lossy().into_owned(),
        encoder: settings.clone(),
        landmarks: a.find.source(
            match landmarks {
                Some(l) if !a.track => Some(LandmarkTrack::load(&l)?),
                _ => None,
            },
            0.5,
        )?,
        min_confidence: 0.5,
        targets: vec![target; a.faces as usize],
        chooser: None,
        others: a.find.others(),
        method: None,
        composite: Default::default(),
        gate: Default::default(),
        verify: a.find.verify(false)?,
        // A face first found is covered in the frames before it: the search interval, and twice
        // as much again for a search running in the background (it may lag by that).
        look_behind: 5 * a.find.detect_every as usize,
        frames_log: None,
        neutral_frame: None,
        // The latencies are those of the one pass that a live run makes.
        first_pass: false,
        channel_capacity: a.channel_capacity,
        max_frames: a.frames,
        side_by_side: None,
        progress: false,
        quit: Arc::new(AtomicBool::new(false)),
    };
    let report = pipeline::run(config)?;
    let reference = fat::video::transcode_reference(
        &input,
        &dir.path().join("ref.mp4").to_string_lossy(),
        &settings,
        a.frames,
    )?;
    let ratio = report.fps / reference.fps.max(1e-9);
    println!(
        "{} frames; fat {:.1} fps, plain transcode {:.1} fps, ratio {:.3}",
        report.frames, report.fps, reference.fps, ratio
    );
    println!(
        "{:<11} {:>24} {:>24}",
        "stage", "inside p50/p95/p99/max", "waiting p50/p99"
    );
    for s in STAGES {
        let i = &report.stages[s];
        let w = report.waits.get(s);
        println!(
            "{:<11} {:>24} {:>24}",
            s,
            format!(
                "{:.2}/{:.2}/{:.2}/{:.2}",
                i.p50_ms, i.p95_ms, i.p99_ms, i.max_ms
            ),
            w.map_or("—".into(), |w| format!("{:.2}/{:.2}", w.p50_ms, w.p99_ms))
        );
    }
    let e = &report.end_to_end;
    println!(
        "end to end  {:.2}/{:.2}/{:.2}/{:.2} ms (decode start to encoded)",
        e.p50_ms, e.p95_ms, e.p99_ms, e.max_ms
    );
    if let Some(p) = &a.json {
        let stages: serde_json::Map<String, serde_json::Value> = STAGES
            .iter()
            .map(|s| {
                let mut v = ms(&report.stages[*s]);
                if let Some(w) = report.waits.get(*s) {
                    v["waiting"] = ms(w);
                }
                (s.to_string(), v)
            })
            .collect();
        let j = json!({
            "frames": report.frames,
            "fps": report.fps,
            "reference_fps": reference.fps,
            "ratio": ratio,
            "end_to_end": ms(&report.end_to_end),
            "stages": stages,
        });
        fat::outfile::write_bytes(p, serde_json::to_string_pretty(&j)?.as_bytes(), &inputs)?;
    }
    if let Some(p) = &a.trace {
        // The spans were recorded through `tracing` (main.rs installs the Chrome layer); the file is
        // complete when the process ends.
        println!(
            "trace: {} (open it in https://ui.perfetto.dev or chrome://tracing)",
            p.display()
        );
    }
    Ok(())
}
