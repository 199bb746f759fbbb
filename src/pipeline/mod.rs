//! The staged thread pipeline (see docs/ARCHITECTURE.md, 'Stages'): decode → landmarks → shape →
//! appearance → composite → verify → encode, one thread per stage (one file per stage below),
//! joined by bounded crossbeam channels so that a slow stage holds the others back instead of
//! filling memory.
//!
//! A frame carries every face the landmark stage knows in it ([`FaceSlot`]), each with a stable id,
//! its target (faces take the targets in order of first appearance; the others are obscured) and
//! its privacy decision. The verify stage looks at the composited frame with face detectors and
//! obscures any face that fat did not draw; offline, frames wait there for its small-face check, a
//! window of a few frames (see docs/ARCHITECTURE.md, 'Privacy fails closed').
//!
//! End of stream is the sender being dropped. Every stage returns `Result` and is joined; the first
//! error stops the others (through the shared `quit` flag and the closing channels) and is returned
//! with its cause. Ctrl-C (the caller sets `quit`) stops the decoder; the frames in flight drain and
//! the encoder finalizes a playable file. During the tracker's first pass it stops the tracking, and
//! the second pass writes only the first [`FRAMES_AFTER_INTERRUPT`] frames. Frames'
//! buffers go back from the encoder to the decoder on a recycle channel, so the steady state
//! allocates no frame.

mod appearance;
pub mod choose;
mod composite;
mod decode;
mod encode;
mod error;
mod first_pass;
mod frame;
mod graph;
pub(crate) mod landmarks;
mod report;
pub(crate) mod setup;
mod shape;
pub mod stats;
mod verify;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Instant;

use crossbeam_channel::{bounded, Receiver, Sender};

use crate::composite::{CompositeOptions, ObscureStyle};
use crate::landmarks::LandmarkTrack;
use crate::outfile::OutFile;
use crate::privacy::GateConfig;
use crate::target::{ModelKind, Target};
use crate::video::{Decoder, Encoder, EncoderSettings, Passthrough, VideoError};

pub(crate) use appearance::AppearanceStage;
pub(crate) use composite::CompositeStage;
pub use error::{PipelineError, StageError, TargetProblem};
pub use frame::{FaceSlot, FaceStatus, Frame};
pub(crate) use graph::{first_error, stage_span, StageSetup, Stages};
pub(crate) use landmarks::{LandmarkWork, LookBehind, Observed, Source};
pub use report::{write_side_by_side, FaceCounts, FirstPassReport, FramesLog, RunReport, Tally};
pub(crate) use setup::TargetKit;
pub(crate) use shape::ShapeStage;
pub use stats::{LatencyStats, Summary, Timings, ENCODE, STAGES};
pub use verify::VerifyConfig;
pub(crate) use verify::VerifyStage;

/// Where the landmarks of each frame come from.
pub enum LandmarkSource {
    /// A per-frame file (one or several faces, by `face_id`), matched to decoded frames by frame
    /// number.
    Track(LandmarkTrack),
    /// A per-frame file, and beside it the tracker's whole-frame search (every `detect_every`
    /// frames, in the background) for the faces that the file does not describe: each is followed
    /// by its box and obscured (see `landmarks::Undescribed`).
    TrackAndSearch(
        LandmarkTrack,
        crate::track::MultiTrackerConfig,
        crate::detect::DetectorConfig,
    ),
    /// Every face found and followed by the built-in tracker (whole-frame detection every few
    /// frames, dlib's landmarks for the faces with a target), on the landmark stage's thread. The
    /// sources' neutrals are then estimated from the frames as they come.
    Tracker(
        crate::track::MultiTrackerConfig,
        crate::detect::DetectorConfig,
    ),
}

/// The appearance model of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// A predictor of the target file (personal, generic, or direct warp).
    Model(ModelKind),
    /// The source's own appearance change (needs a seekable input to read the neutral frame first).
    Copy,
}

impl Method {
    pub fn name(self) -> String {
        match self {
            Method::Model(kind) => format!("{kind:?}").to_lowercase(),
            Method::Copy => "copy".into(),
        }
    }
}

/// Everything a de-identification run needs.
pub struct DeidentifyConfig {
    /// Input path, URL or `-` (stdin).
    pub input: String,
    pub input_format: Option<String>,
    /// Output path or `-` (stdout).
    pub output: String,
    pub encoder: EncoderSettings,
    pub landmarks: LandmarkSource,
    /// Rows with a lower confidence are "no landmarks".
    pub min_confidence: f64,
    /// The targets, handed to the faces in order of first appearance; faces beyond them (all faces,
    /// when there is none) are obscured in the `others` style.
    pub targets: Vec<Target>,
    /// With the built-in targets: how a new face's target is chosen among them (by the face
    /// recognizer, `choose`); `None`: faces take the targets in order.
    pub chooser: Option<choose::ChooserSpec>,
    pub others: ObscureStyle,
    /// The appearance model (the first target's default when `None`).
    pub method: Option<Method>,
    pub composite: CompositeOptions,
    pub gate: GateConfig,
    /// The independent check of each composited frame.
    pub verify: VerifyConfig,
    /// Frames a face first seen is also covered in, before it (offline look-behind).
    pub look_behind: usize,
    /// The frame (0-based) whose landmarks are the source's neutral; when `None`, each face's
    /// talking neutral (each region at rest) over the whole clip, or estimated online.
    pub neutral_frame: Option<u64>,
    /// With the built-in tracker and an input file, track the whole clip first so that each face's
    /// neutral is estimated from all of its frames (`first_pass`); without, it is estimated online.
    pub first_pass: bool,
    /// Capacity of each channel between stages.
    pub channel_capacity: usize,
    /// Stop after this many frames.
    pub max_frames: Option<u64>,
    /// Write a PNG with source | output for a few frames.
    pub side_by_side: Option<PathBuf>,
    /// Write one CSV row per frame and face (`--frames-log`).
    pub frames_log: Option<PathBuf>,
    /// Show a progress bar (on stderr).
    pub progress: bool,
    /// Set to stop the run early (Ctrl-C): the output is still finalized.
    pub quit: Arc<AtomicBool>,
}

impl DeidentifyConfig {
    /// A run of `input` to `output`, the faces taking `targets` in order, with the library's
    /// defaults for the rest: each field's `Default`, rows of confidence 0.5 and up, a look-behind
    /// of 5 frames, channels of 4 frames, one pass, no progress bar.
    pub fn new(
        input: impl Into<String>,
        output: impl Into<String>,
        landmarks: LandmarkSource,
        targets: Vec<Target>,
    ) -> DeidentifyConfig {
        DeidentifyConfig {
            input: input.into(),
            input_format: None,
            output: output.into(),
            encoder: EncoderSettings::default(),
            landmarks,
            min_confidence: 0.5,
            targets,
            chooser: None,
            others: ObscureStyle::default(),
            method: None,
            composite: CompositeOptions::default(),
            gate: GateConfig::default(),
            verify: VerifyConfig::default(),
            look_behind: 5,
            neutral_frame: None,
            first_pass: false,
            channel_capacity: 4,
            max_frames: None,
            side_by_side: None,
            frames_log: None,
            progress: false,
            quit: Arc::new(AtomicBool::new(false)),
        }
    }
}

/// A video error on stdin, with what usually causes it.
pub(crate) fn stdin_hint(e: VideoError) -> PipelineError {
    PipelineError::Stdin { source: e }
}

pub use crate::outfile::partial_path;

fn side_by_side_indices(total: Option<u64>) -> Vec<u64> {
    match total {
        Some(n) if n >= 4 => (0..4).map(|i| (n - 1) * (2 * i + 1) / 8).collect(),
        Some(n) => (0..n).collect(),
        None => vec![0, 30, 60, 90],
    }
}

/// The progress bar of long runs (frames, fps, ETA), on stderr.
pub fn progress_bar(total: Option<u64>) -> indicatif::ProgressBar {
    let pb = match total {
        Some(n) => indicatif::ProgressBar::new(n),
        None => indicatif::ProgressBar::new_spinner(),
    };
    let style = indicatif::ProgressStyle::with_template(
        "{prefix}{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} frames, {per_sec}, ETA {eta}",
    )
    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar());
    pb.set_style(style);
    pb.set_draw_target(indicatif::ProgressDrawTarget::stderr());
    pb
}

/// The offline landmark stage: observes and decides each frame, keeps the look-behind buffer.
fn landmark_stage(
    rx: Receiver<Box<Frame>>,
    tx: Sender<Box<Frame>>,
    failed: &AtomicBool,
    mut source: Source,
    mut work: LandmarkWork,
    look_behind: usize,
) -> (Result<(), PipelineError>, Source) {
    let mut buffer = LookBehind::new(look_behind);
    for mut f in rx {
        if failed.load(Ordering::SeqCst) {
            return (Ok(()), source);
        }
        let span = stage_span(1, f.index);
        f.timings.start(1);
        work.detect_cut(&mut f);
        let seen = source.observe(&f, &work);
        work.decide(&mut f, seen);
        f.timings.end(1);
        drop(span);
        if let Some(out) = buffer.push(f, &work) {
            if tx.send(out).is_err() {
                return (Ok(()), source);
            }
        }
    }
    for out in buffer.drain() {
        if tx.send(out).is_err() {
            break;
        }
    }
    (Ok(()), source)
}

/// Runs a whole de-identification. The output is written under a temporary name and renamed when
/// complete (or interrupted and finalized); on error no output file is left.
pub fn run(config: DeidentifyConfig) -> Result<RunReport, PipelineError> {
    config
        .gate
        .validate()
        .map_err(PipelineError::Privacy)?;
    let input = Path::new(&config.input);
    let inputs = [input];
    let out_file = OutFile::begin(Path::new(&config.output), &inputs)?;
    let also = [input, Path::new(&config.output)];
    for p in [&config.frames_log, &config.side_by_side]
        .into_iter()
        .flatten()
    {
        crate::outfile::check(p, &also)?;
    }
    let write_path = out_file.path().to_string_lossy().into_owned();

    let pipe_hint = |e: VideoError| -> PipelineError {
        if config.input == "-" {
            stdin_hint(e)
        } else {
            e.into()
        }
    };
    let decoder =
        Decoder::open(&config.input, config.input_format.as_deref()).map_err(pipe_hint)?;
    let info = decoder.info().clone();
    if info.width % 2 == 1 || info.height % 2 == 1 {
        return Err(PipelineError::OddSize {
            input: config.input.clone(),
            width: info.width,
            height: info.height,
        });
    }
    let method = setup::run_method(&config.targets, config.method);
    let (source, neutrals) = setup::open_source(
        config.landmarks,
        &config.input,
        config.input_format.as_deref(),
        &info,
        config.min_confidence,
        config.neutral_frame,
        config.look_behind,
    )?;
    let rows_up_to = match &source {
        Source::File { track, .. } => track.rows.iter().map(|r| r.frame + 1).max(),
        Source::Tracker(_) | Source::Recorded(_) => None,
    };
    let forget_after = match &source {
        Source::File { .. } => 30,
        // The tracker waits for its own searches before it drops a face.
        Source::Tracker(_) | Source::Recorded(_) => 1,
    };
    let kits = setup::kits(&config.targets, method, info.color)?;
    let first_neutral = neutrals.as_ref().and_then(|n| n.values().next().cloned());
    // Made before a first pass, so that both passes' gates decide alike.
    let gate_mesh = setup::gate_mesh(&config.targets, first_neutral.as_deref())?;
    let recognizer = config
        .chooser
        .as_ref()
        .and_then(|_| setup::choice_recognizer());
    let choices = Arc::new(std::sync::Mutex::new(Vec::new()));
    let untargeted_from = source.untargeted_from();
    let new_work = |record: Arc<std::sync::Mutex<Vec<choose::Choice>>>,
                    sampling: bool,
                    known: choose::Identities| {
        let chooser = config.chooser.clone().map(|spec| {
            let r = recognizer.as_ref().and_then(|r| r.try_clone().ok());
            let c = choose::Chooser::new(spec, r, info.color, record).with_identities(known);
            if sampling {
                c.sampling()
            } else {
                c
            }
        });
        LandmarkWork::new(
            config.gate.clone(),
            gate_mesh.clone(),
            kits.len(),
            forget_after,
        )
        .with_chooser(chooser)
        .untargeted_from(untargeted_from)
    };
    let (mut source, mut neutrals, mut max_frames, mut quit) =
        (source, neutrals, config.max_frames, config.quit.clone());
    // The run's time includes the first pass.
    let started = Instant::now();
    let mut tracker_stats = None;
    // The search beside a landmark file.
    let mut search_stats = None;
    let mut first_pass_report = None;
    let mut identities = choose::Identities::new();
    if config.first_pass
        && matches!(source, Source::Tracker(_))
        && first_pass::rereadable(&config.input)
    {
        let pb = config.progress.then(|| progress_bar(info.frames));
        if let Some(pb) = &pb {
            pb.set_prefix("pass 1 of 2, tracking: ");
        }
        let (recorded, found, sampled) = first_pass::record(
            &config.input,
            config.input_format.as_deref(),
            &mut source,
            new_work(Arc::default(), true, Default::default()),
            max_frames,
            config.neutral_frame,
            &quit,
            pb.as_ref(),
        )?;
        if let Some(pb) = pb {
            pb.finish_and_clear();
        }
        if let Source::Tracker(t) = &source {
            tracker_stats = Some((t.tracker_stats(), t.stats()));
        }
        if quit.load(Ordering::SeqCst) {
            // Interrupted while tracking: the user asked to stop, so the second pass writes only the
            // first frames (each de-identified and checked as usual) and finalizes. Writing all that
            // was tracked would take three times as long as tracking it.
            max_frames = Some((recorded.len() as u64).min(FRAMES_AFTER_INTERRUPT));
            quit = Arc::new(AtomicBool::new(false));
        }
        first_pass_report = Some(recorded.report());
        source = Source::Recorded(recorded);
        neutrals = Some(found);
        identities = sampled;
    } else if config.neutral_frame.is_some() && matches!(source, Source::Tracker(_)) {
        return Err(PipelineError::Usage(
            "--neutral-frame with the built-in tracker needs an input file read twice (not stdin, \
             a pipe or --one-pass), or a landmark file (--landmarks)",
        ));
    }
    let copy = match (method, &source, &neutrals, kits.first()) {
        (Method::Copy, Source::File { track, .. }, Some(n), Some(kit)) => setup::copy_source(
            &config.input,
            config.input_format.as_deref(),
            track,
            config.min_confidence,
            config.neutral_frame,
            n,
            &kit.template,
        )?,
        _ => Default::default(),
    };
    // A landmark file's faces: their identities from a short read of their first frames.
    let look_ahead = config.chooser.is_some() && first_pass::rereadable(&config.input);
    let file = match &source {
        Source::File {
            track,
            min_confidence,
            ..
        } if look_ahead => Some((track, *min_confidence)),
        _ => None,
    };
    if let (Some((track, min_confidence)), Some(Ok(mut r))) =
        (file, file.and(recognizer.as_ref()).map(|r| r.try_clone()))
    {
        identities = first_pass::file_identities(
            &config.input,
            config.input_format.as_deref(),
            track,
            min_confidence,
            &mut r,
            info.color,
        )?;
    }
    let work = new_work(choices.clone(), false, identities);
    drop(recognizer);
    let mut stages = Stages::new(StageSetup {
        kits: &kits,
        neutrals,
        current: Arc::new(AtomicUsize::new(0)),
        copy,
        composite: config.composite,
        others: config.others,
        verify: &config.verify,
    })?;
    let mut tally = Tally::default();
    if let Some(p) = &config.frames_log {
        let names = config.targets.iter().map(|t| t.name.clone()).collect();
        tally.log = Some(FramesLog::create(p, names)?);
    }

    let encoder = Encoder::create(&write_path, &decoder, &config.encoder)
        .map_err(|e| e.naming(&config.output))?;

    let cap = config.channel_capacity.max(1);
    let failed = Arc::new(AtomicBool::new(false));
    let sbs_indices = if config.side_by_side.is_some() {
        side_by_side_indices(info.frames)
    } else {
        Vec::new()
    };
    let progress = config.progress.then(|| progress_bar(info.frames));
    let look_behind = config.look_behind;

    let (tx_dec, rx_lm) = bounded::<Box<Frame>>(cap);
    let (tx_lm, rx_shape) = bounded::<Box<Frame>>(cap);
    let (tx_tail, rx_tail) = bounded::<Vec<Passthrough>>(1);
    // Frames in flight are bounded by the channels and the look-behind, so this never blocks.
    let (tx_recycle, rx_recycle) = bounded::<Box<Frame>>(7 * cap + look_behind + stages.held() + 8);

    let stop = |r: Result<(), PipelineError>| {
        if r.is_err() {
            failed.store(true, Ordering::SeqCst);
        }
        r
    };
    let result = std::thread::scope(|s| {
        let stop = &stop;
        let h_dec = {
            let (quit, failed) = (quit.clone(), failed.clone());
            let max = max_frames;
            let keep = &sbs_indices;
            s.spawn(move || {
                stop(decode::decode_stage(
                    decoder, tx_dec, tx_tail, rx_recycle, &quit, &failed, max, keep,
                ))
            })
        };
        let h_lm = {
            let failed = failed.clone();
            let tracker_stats = &mut tracker_stats;
            let search_stats = &mut search_stats;
            s.spawn(move || {
                let (r, source) = landmark_stage(rx_lm, tx_lm, &failed, source, work, look_behind);
                match &source {
                    Source::Tracker(t) => *tracker_stats = Some((t.tracker_stats(), t.stats())),
                    Source::File {
                        undescribed: Some(u),
                        ..
                    } => *search_stats = Some(u.stats()),
                    _ => {}
                }
                stop(r)
            })
        };
        let (rx_enc, middle) = stages.spawn(s, rx_shape, cap, &failed);
        let h_enc = {
            let failed = failed.clone();
            let progress = progress.clone();
            s.spawn(move || {
                let r = encode::encode_stage(
                    encoder, rx_enc, rx_tail, tx_recycle, &failed, progress, tally,
                );
                if r.is_err() {
                    failed.store(true, Ordering::SeqCst);
                }
                r
            })
        };
        let first_err = first_error(None, [(h_dec.join(), "decode"), (h_lm.join(), "landmarks")]);
        let mut first_err = middle.join(first_err);
        let enc_out = match h_enc.join() {
            Ok(Ok(out)) => Some(out),
            Ok(Err(e)) => {
                first_err.get_or_insert(e);
                None
            }
            Err(_) => {
                first_err.get_or_insert(PipelineError::stage("encode", StageError::Panicked));
                None
            }
        };
        match first_err {
            Some(e) => Err(e),
            None => enc_out.ok_or(PipelineError::stage("encode", StageError::NoResult)),
        }
    });
    if let Some(pb) = &progress {
        pb.finish_and_clear();
    }
    // On an error `out_file` drops here and removes the partial output.
    let out = result?;
    out_file.commit()?;
    let interrupted = config.quit.load(Ordering::SeqCst);
    if let Some(rows) = rows_up_to.filter(|r| *r > out.tally.frames) {
        if !interrupted && max_frames.is_none_or(|m| m > out.tally.frames) {
            tracing::warn!(
                "the landmark file has rows up to frame {rows}, but {} has {} frames: the rows after \
                 frame {} were not used (is the file made for another video, or the video cut short?)",
                config.input,
                out.tally.frames,
                out.tally.frames
            );
        }
    }
    if let Some(path) = &config.side_by_side {
        write_side_by_side(path, &out.pairs, info.color)?;
    }
    let names = setup::target_names(&config.targets);
    let choices = choices.lock().map(|c| c.clone()).unwrap_or_default();
    Ok(RunReport {
        targets: out.tally.targets(&names, &choices),
        streams: out.encoded.streams,
        tracker: tracker_stats.map(|(t, _)| t),
        face_search: tracker_stats.map(|(_, s)| s).or(search_stats),
        verifier_small_checks: stages.small_checks(),
        first_pass: first_pass_report,
        interrupted,
        ..RunReport::new(
            &out.tally,
            &out.stats,
            started.elapsed().as_secs_f64(),
            method.name(),
            config.output.clone(),
        )
    })
}

/// How many frames the second pass writes after an interruption during the first pass: the first
/// frames, up to the verifier's first small-face check (`--verify-small-every`'s default), so that
/// the run ends about a second after the Ctrl-C.
const FRAMES_AFTER_INTERRUPT: u64 = 10;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn side_by_side_frames_spread_over_the_clip() {
        assert_eq!(side_by_side_indices(Some(100)), vec![12, 37, 61, 86]);
        assert_eq!(side_by_side_indices(Some(2)), vec![0, 1]);
    }
}
