//! `fat landmarks`: the per-frame 68-point landmarks of a video, tracked with dlib (the library's
//! [`fat::track`]), written as an OpenFace 2.x CSV that `fat deidentify --landmarks` reads.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::time::Instant;

use anyhow::{bail, Context};

use fat::landmarks::{write_openface_csv, LandmarkRow};
use fat::track::{
    FaceChoice, OneEuroParams, Tracker, TrackerConfig, DEFAULT_DETECT_SIZE, DEFAULT_MIN_CONFIDENCE,
    DEFAULT_REDETECT_EVERY,
};
use fat::video::Decoder;

/// The built-in tracker's settings: shared by `fat landmarks`, and by `fat deidentify`, `fat live`
/// and `fat bench` when they track the landmarks themselves.
#[derive(Debug, clap::Args)]
pub struct TrackArgs {
    /// Which face to follow: largest, center, or N (the N-th face from the left, 0 = leftmost).
    #[arg(long, default_value = "largest")]
    pub face: FaceChoice,
    /// Search the whole frame again every N frames (0 = only after the face was lost).
    #[arg(long, default_value_t = DEFAULT_REDETECT_EVERY)]
    pub redetect_every: u32,
    /// Longest side in pixels of the downscaled frame searched for faces; faces smaller than about
    /// a sixth of it are not found (raise it for small faces, at some cost).
    #[arg(long, default_value_t = DEFAULT_DETECT_SIZE)]
    pub detect_size: u32,
    /// The tracked landmarks as found, without temporal smoothing.
    #[arg(long, alias = "no-smoothing")]
    pub no_landmark_smoothing: bool,
    /// The dlib 68-point model (default: $FAT_DLIB_MODEL, else
    /// /usr/share/dlib/shape_predictor_68_face_landmarks.dat from libdlib-data).
    #[arg(long)]
    pub dlib_model: Option<PathBuf>,
}

impl TrackArgs {
    /// The tracker's configuration, checked, with frames below `min_confidence` left without landmarks.
    pub fn config(&self, min_confidence: f64) -> anyhow::Result<TrackerConfig> {
        if !(80..=8192).contains(&self.detect_size) {
            bail!(
                "invalid --detect-size {} (expected 80 ..= 8192 pixels)",
                self.detect_size
            );
        }
        let config = TrackerConfig {
            face: self.face,
            detect_size: self.detect_size,
            redetect_every: self.redetect_every,
            ..tracker_config(
                self.dlib_model.as_deref(),
                self.no_landmark_smoothing,
                min_confidence,
            )
        };
        config.validate()?;
        Ok(config)
    }
}

/// The tracker's model, smoothing and confidence from the flags that `fat landmarks`, `deidentify`,
/// `live` and `bench` share; the rest as [`TrackerConfig::default`].
pub fn tracker_config(
    dlib_model: Option<&std::path::Path>,
    no_smoothing: bool,
    min_confidence: f64,
) -> TrackerConfig {
    TrackerConfig {
        model: dlib_model.map_or_else(fat::track::default_model_path, |p| p.to_path_buf()),
        min_confidence,
        smoothing: (!no_smoothing).then(OneEuroParams::default),
        ..TrackerConfig::default()
    }
}

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The input video: a file, a URL, or `-` for stdin.
    pub input: String,
    /// The CSV file to write (OpenFace 2.x layout: frame (1-based), face_id, timestamp, confidence,
    /// success, x_0..x_67, y_0..y_67).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Force the input format (e.g. matroska for a pipe that FFmpeg cannot probe).
    #[arg(long)]
    pub input_format: Option<String>,
    #[command(flatten)]
    pub track: TrackArgs,
    /// Frames with a lower confidence get no landmarks (success 0).
    #[arg(long, default_value_t = DEFAULT_MIN_CONFIDENCE)]
    pub min_confidence: f64,
    /// Stop after this many frames.
    #[arg(long)]
    pub max_frames: Option<u64>,
}

impl Args {
    /// Checks the flags' values (no I/O).
    pub fn validate(&self) -> anyhow::Result<()> {
        super::check_max_frames(self.max_frames)?;
        super::check_min_confidence(self.min_confidence)?;
        self.track.config(self.min_confidence).map(drop)
    }
}

pub fn run(a: Args, quiet: bool) -> anyhow::Result<ExitCode> {
    // Fail before the work, not after it, when the output cannot be written; never over the video.
    super::check_outputs(
        &[("-o", Some(a.output.as_path()))],
        &[std::path::Path::new(&a.input)],
    )?;
    let config = a.track.config(a.min_confidence)?;
    let mut decoder = Decoder::open(&a.input, a.input_format.as_deref())
        .with_context(|| format!("opening {}", a.input))?;
    let mut tracker = Tracker::new(config)?;
    track_all(&a, quiet, &mut decoder, &mut tracker)
}

fn track_all(
    a: &Args,
    quiet: bool,
    decoder: &mut Decoder,
    tracker: &mut Tracker,
) -> anyhow::Result<ExitCode> {
    let info = decoder.info().clone();

    let total = match (info.frames, a.max_frames) {
        (Some(n), Some(m)) => Some(n.min(m)),
        (n, m) => n.or(m),
    };
    let progress =
        (!quiet && super::stderr_is_terminal()).then(|| fat::pipeline::progress_bar(total));
    let quit = super::interrupt_flag();
    let time_base = info.time_base.as_f64();
    let frame_time = info
        .frame_rate
        .map(|r| r.as_f64())
        .filter(|&r| r > 0.0)
        .map_or(1.0 / 30.0, |r| 1.0 / r);

    let started = Instant::now();
    let mut rows: Vec<LandmarkRow> = Vec::new();
    let mut recycled = None;
    let mut interrupted = false;
    let mut tracking_s = 0.0;
    while a.max_frames.is_none_or(|m| (rows.len() as u64) < m) {
        if quit.load(Ordering::SeqCst) {
            interrupted = true;
            break;
        }
        let Some(frame) = decoder
            .next_frame(recycled.take())
            .with_context(|| format!("decoding {}", a.input))?
        else {
            break;
        };
        let t = frame
            .pts
            .map_or(frame.index as f64 * frame_time, |p| p as f64 * time_base);
        let img = &frame.image;
        let t0 = Instant::now();
        let result = tracker.track(&img.y, img.width, img.height, t);
        tracking_s += t0.elapsed().as_secs_f64();
        let mut row = result.to_landmark_row(frame.index, Some(t));
        // The writer takes 68-point rows as they are: the file keeps the predictor's own inner-mouth
        // corners instead of the ones rebuilt from the 66-point scheme.
        if let Some(p68) = result.points68 {
            row.points = p68;
        }
        rows.push(row);
        recycled = Some(frame.image);
        if let Some(pb) = &progress {
            pb.inc(1);
        }
    }
    if let Some(pb) = &progress {
        pb.finish_and_clear();
    }
    if rows.is_empty() && !interrupted {
        bail!("{}: no video frames", a.input);
    }
    write_openface_csv(&a.output, &rows)?;

    let s = tracker.stats();
    let elapsed = started.elapsed().as_secs_f64();
    let n = rows.len().max(1) as f64;
    eprintln!(
        "fat: wrote {}: {} frames ({:.1} fps), {} with no face, {} face searches, {} acquisitions; tracker {:.2} ms a frame{}",
        a.output.display(),
        s.frames,
        rows.len() as f64 / elapsed.max(1e-9),
        s.no_face,
        s.detections,
        s.acquisitions,
        1e3 * tracking_s / n,
        if interrupted { " (interrupted)" } else { "" },
    );
    if interrupted {
        eprintln!(
            "fat: interrupted: {} holds the frames up to the interruption",
            a.output.display()
        );
        return Ok(ExitCode::from(130));
    }
    Ok(ExitCode::SUCCESS)
}
