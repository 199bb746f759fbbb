//! `fat deidentify`'s front end around the stage graph it shares with `fat live` (`graph.rs`): the
//! offline source (decode; the landmark stage with its look-behind; the tracker's first pass) and
//! sink (the encoder, the output file written under a temporary name), and the run report.
//!
//! A run goes in four steps, one function each: [`Opened::open`] refuses what cannot work before
//! any frame is processed; [`Pass::new`] runs the tracker's first pass when it applies; the
//! written pass ([`write_pass`]) runs the threads; [`report`] commits the output and counts.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use crossbeam_channel::{bounded, Receiver, Sender};

use super::encode::EncodeOutcome;
use super::report::{FirstPassReport, FramesLog, RunReport, Tally};
use super::setup::{self, Neutrals};
use super::{
    choose, decode, encode, first_error, first_pass, progress_bar, stage_span, stdin_hint,
    write_side_by_side, DeidentifyConfig, Frame, LandmarkSource, LandmarkWork, LookBehind, Method,
    PipelineError, Source, StageError, StageSetup, Stages, TargetKit,
};
use crate::animate::CopyAppearance;
use crate::geometry::Mesh;
use crate::outfile::OutFile;
use crate::recognize::FaceRecognizer;
use crate::track::multi::MultiStats;
use crate::track::TrackStats;
use crate::video::{Decoder, Encoder, Passthrough, VideoInfo};
use crate::Point;

/// How many frames the second pass writes after an interruption during the first pass: the first
/// frames, up to the verifier's first small-face check (`--verify-small-every`'s default), so that
/// the run ends about a second after the Ctrl-C.
pub(crate) const FRAMES_AFTER_INTERRUPT: u64 = 10;

/// Runs a whole de-identification. The output is written under a temporary name and renamed when
/// complete (or interrupted and finalized); on error no output file is left.
pub fn run(mut config: DeidentifyConfig) -> Result<RunReport, PipelineError> {
    // The landmark source moves into the run; the rest of the configuration is read as it goes.
    let placeholder = LandmarkSource::Tracker(Default::default(), Default::default());
    let landmarks = std::mem::replace(&mut config.landmarks, placeholder);
    let (opened, source, neutrals) = Opened::open(&config, landmarks)?;
    // The run's time includes the first pass.
    let started = Instant::now();
    let mut pass = Pass::new(&config, &opened, source, neutrals)?;
    let copy = copy_baseline(&config, &opened, &pass)?;
    if let Some(found) = file_identities(&config, &opened, &pass.source)? {
        pass.identities = found;
    }
    let choices = Arc::new(Mutex::new(Vec::new()));
    let identities = std::mem::take(&mut pass.identities);
    let work = opened.work(&config, choices.clone(), false, identities);
    let Opened {
        out_file,
        decoder,
        info,
        method,
        kits,
        recognizer,
        rows_up_to,
        ..
    } = opened;
    drop(recognizer);
    let mut stages = Stages::new(StageSetup {
        kits: &kits,
        neutrals: pass.neutrals.take(),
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
    let encoder = Encoder::create(
        &out_file.path().to_string_lossy(),
        &decoder,
        &config.encoder,
    )
    .map_err(|e| e.naming(&config.output))?;
    let threads = Threads {
        decoder,
        encoder,
        work,
        tally,
    };
    let (out, stats) = write_pass(&config, &mut pass, threads, &mut stages)?;
    // On an error `out_file` dropped above and removed the partial output.
    out_file.commit()?;
    let done = Done {
        out,
        stats,
        pass,
        rows_up_to,
        method,
        small_checks: stages.small_checks(),
        started,
    };
    report(&config, &info, done, &choices)
}

/// What a run opens before any frame is processed: the output, the input, the targets' kits and
/// the privacy gate's mesh (made before a first pass, so that both passes' gates decide alike).
struct Opened {
    out_file: OutFile,
    decoder: Decoder,
    info: VideoInfo,
    method: Method,
    kits: Vec<TargetKit>,
    gate_mesh: (Mesh, Vec<Point>),
    recognizer: Option<FaceRecognizer>,
    /// One past the last frame a landmark file has rows for.
    rows_up_to: Option<u64>,
    /// Frames after which a face the source no longer sees is forgotten.
    forget_after: u32,
    untargeted_from: i64,
}

impl Opened {
    fn open(
        config: &DeidentifyConfig,
        landmarks: LandmarkSource,
    ) -> Result<(Opened, Source, Option<Neutrals>), PipelineError> {
        config.gate.validate().map_err(PipelineError::Privacy)?;
        let input = Path::new(&config.input);
        let out_file = OutFile::begin(Path::new(&config.output), &[input])?;
        let also = [input, Path::new(&config.output)];
        for p in [&config.frames_log, &config.side_by_side]
            .into_iter()
            .flatten()
        {
            crate::outfile::check(p, &also)?;
        }
        let format = config.input_format.as_deref();
        let decoder =
            Decoder::open(&config.input, format).map_err(|e| match config.input.as_str() {
                "-" => stdin_hint(e),
                _ => e.into(),
            })?;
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
            landmarks,
            &config.input,
            format,
            &info,
            config.min_confidence,
            config.neutral_frame,
            config.look_behind,
        )?;
        let (rows_up_to, forget_after) = match &source {
            Source::File { track, .. } => (track.rows.iter().map(|r| r.frame + 1).max(), 30),
            // The tracker waits for its own searches before it drops a face.
            Source::Tracker(_) | Source::Recorded(_) => (None, 1),
        };
        let kits = setup::kits(&config.targets, method, info.color)?;
        let first_neutral = neutrals.as_ref().and_then(|n| n.values().next().cloned());
        let opened = Opened {
            gate_mesh: setup::gate_mesh(&config.targets, first_neutral.as_deref())?,
            recognizer: config
                .chooser
                .as_ref()
                .and_then(|_| setup::choice_recognizer()),
            untargeted_from: source.untargeted_from(),
            out_file,
            decoder,
            info,
            method,
            kits,
            rows_up_to,
            forget_after,
        };
        Ok((opened, source, neutrals))
    }

    /// The landmark stage's work: the gate, and with the built-in targets the chooser (`sampling`:
    /// the first pass's, which samples faces without choosing; `known`: identities found before).
    fn work(
        &self,
        config: &DeidentifyConfig,
        record: Arc<Mutex<Vec<choose::Choice>>>,
        sampling: bool,
        known: choose::Identities,
    ) -> LandmarkWork {
        let chooser = config.chooser.clone().map(|spec| {
            let r = self.recognizer.as_ref().and_then(|r| r.try_clone().ok());
            let c = choose::Chooser::new(spec, r, self.info.color, record).with_identities(known);
            if sampling {
                c.sampling()
            } else {
                c
            }
        });
        LandmarkWork::new(
            config.gate.clone(),
            self.gate_mesh.clone(),
            self.kits.len(),
            self.forget_after,
        )
        .with_chooser(chooser)
        .untargeted_from(self.untargeted_from)
    }
}

/// The landmark source as the written pass reads it, and what the first pass found.
struct Pass {
    source: Source,
    neutrals: Option<Neutrals>,
    /// The frames to write: the user's limit, or after a Ctrl-C during the first pass the first few.
    max_frames: Option<u64>,
    quit: Arc<AtomicBool>,
    tracker_stats: Option<(TrackStats, MultiStats)>,
    first_pass: Option<FirstPassReport>,
    identities: choose::Identities,
}

impl Pass {
    /// With the built-in tracker and an input that can be read twice, the first pass: the whole
    /// clip tracked and recorded, each face's neutral from all its frames.
    fn new(
        config: &DeidentifyConfig,
        opened: &Opened,
        mut source: Source,
        neutrals: Option<Neutrals>,
    ) -> Result<Pass, PipelineError> {
        let mut pass = Pass {
            source: Source::Recorded(Default::default()),
            neutrals,
            max_frames: config.max_frames,
            quit: config.quit.clone(),
            tracker_stats: None,
            first_pass: None,
            identities: Default::default(),
        };
        let tracked = matches!(source, Source::Tracker(_));
        if !(config.first_pass && tracked && first_pass::rereadable(&config.input)) {
            if config.neutral_frame.is_some() && tracked {
                return Err(PipelineError::Usage(
                    "--neutral-frame with the built-in tracker needs an input file read twice \
                     (not stdin, a pipe or --one-pass), or a landmark file (--landmarks)",
                ));
            }
            pass.source = source;
            return Ok(pass);
        }
        let pb = config.progress.then(|| progress_bar(opened.info.frames));
        if let Some(pb) = &pb {
            pb.set_prefix("pass 1 of 2, tracking: ");
        }
        let (recorded, found, sampled) = first_pass::record(
            &config.input,
            config.input_format.as_deref(),
            &mut source,
            opened.work(config, Arc::default(), true, Default::default()),
            config.max_frames,
            config.neutral_frame,
            &config.quit,
            pb.as_ref(),
        )?;
        if let Some(pb) = pb {
            pb.finish_and_clear();
        }
        pass.tracker_stats = source_stats(&source).0;
        if config.quit.load(Ordering::SeqCst) {
            // Interrupted while tracking: the user asked to stop, so the second pass writes only the
            // first frames (each de-identified and checked as usual) and finalizes. Writing all that
            // was tracked would take three times as long as tracking it.
            pass.max_frames = Some((recorded.len() as u64).min(FRAMES_AFTER_INTERRUPT));
            pass.quit = Arc::new(AtomicBool::new(false));
        }
        pass.first_pass = Some(recorded.report());
        pass.source = Source::Recorded(recorded);
        pass.neutrals = Some(found);
        pass.identities = sampled;
        Ok(pass)
    }
}

/// The tracker's counters and its search's (with the tracker), or the search's beside a landmark
/// file.
fn source_stats(source: &Source) -> (Option<(TrackStats, MultiStats)>, Option<MultiStats>) {
    match source {
        Source::Tracker(t) => (Some((t.tracker_stats(), t.stats())), None),
        Source::File {
            undescribed: Some(u),
            ..
        } => (None, Some(u.stats())),
        _ => (None, None),
    }
}

/// `--method copy`: the source's own appearance change, measured from its neutral frame first.
fn copy_baseline(
    config: &DeidentifyConfig,
    opened: &Opened,
    pass: &Pass,
) -> Result<BTreeMap<i64, CopyAppearance>, PipelineError> {
    match (
        opened.method,
        &pass.source,
        &pass.neutrals,
        opened.kits.first(),
    ) {
        (Method::Copy, Source::File { track, .. }, Some(n), Some(kit)) => setup::copy_source(
            &config.input,
            config.input_format.as_deref(),
            track,
            config.min_confidence,
            config.neutral_frame,
            n,
            &kit.template,
        ),
        _ => Ok(Default::default()),
    }
}

/// With the built-in targets, a landmark file's faces' identities from a short read of their first
/// frames (`None` when they do not apply).
fn file_identities(
    config: &DeidentifyConfig,
    opened: &Opened,
    source: &Source,
) -> Result<Option<choose::Identities>, PipelineError> {
    let look_ahead = config.chooser.is_some() && first_pass::rereadable(&config.input);
    let (
        Source::File {
            track,
            min_confidence,
            ..
        },
        true,
    ) = (source, look_ahead)
    else {
        return Ok(None);
    };
    let Some(Ok(mut r)) = opened.recognizer.as_ref().map(|r| r.try_clone()) else {
        return Ok(None);
    };
    first_pass::file_identities(
        &config.input,
        config.input_format.as_deref(),
        track,
        *min_confidence,
        &mut r,
        opened.info.color,
    )
    .map(Some)
}

/// The written pass: decode → landmarks (with the look-behind) → the shared stages → encode, each
/// on its own thread. Returns the encoder's outcome and the source's counters.
fn write_pass(
    config: &DeidentifyConfig,
    pass: &mut Pass,
    threads: Threads,
    stages: &mut Stages,
) -> Result<(EncodeOutcome, SourceCounts), PipelineError> {
    let Threads {
        decoder,
        encoder,
        work,
        tally,
    } = threads;
    let frames = decoder.info().frames;
    let cap = config.channel_capacity.max(1);
    let failed = AtomicBool::new(false);
    let keep = match config.side_by_side {
        Some(_) => side_by_side_indices(frames),
        None => Vec::new(),
    };
    let progress = config.progress.then(|| progress_bar(frames));
    let look_behind = config.look_behind;
    let source = std::mem::replace(&mut pass.source, Source::Recorded(Default::default()));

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
    let mut counts = (None, None);
    let result = std::thread::scope(|s| {
        let (stop, failed, quit, max) = (&stop, &failed, &pass.quit, pass.max_frames);
        let keep = &keep;
        let h_dec = s.spawn(move || {
            stop(decode::decode_stage(
                decoder, tx_dec, tx_tail, rx_recycle, quit, failed, max, keep,
            ))
        });
        let counts = &mut counts;
        let h_lm = s.spawn(move || {
            let (r, source) = landmark_stage(rx_lm, tx_lm, failed, source, work, look_behind);
            *counts = source_stats(&source);
            stop(r)
        });
        let (rx_enc, middle) = stages.spawn(s, rx_shape, cap, failed);
        let progress = progress.clone();
        let h_enc = s.spawn(move || {
            let r = encode::encode_stage(
                encoder, rx_enc, rx_tail, tx_recycle, failed, progress, tally,
            );
            if r.is_err() {
                failed.store(true, Ordering::SeqCst);
            }
            r
        });
        let first_err = first_error(None, [(h_dec.join(), "decode"), (h_lm.join(), "landmarks")]);
        let first_err = middle.join(first_err);
        let encoded = match h_enc.join() {
            Ok(r) => r,
            Err(_) => Err(PipelineError::stage("encode", StageError::Panicked)),
        };
        match (first_err, encoded) {
            (Some(e), _) | (None, Err(e)) => Err(e),
            (None, Ok(out)) => Ok(out),
        }
    });
    if let Some(pb) = &progress {
        pb.finish_and_clear();
    }
    Ok((result?, counts))
}

/// What the written pass's own threads take: the decoder, the landmark work, the encoder and its
/// tally.
struct Threads {
    decoder: Decoder,
    encoder: Encoder,
    work: LandmarkWork,
    tally: Tally,
}

/// The source's counters after the written pass (see [`source_stats`]).
type SourceCounts = (Option<(TrackStats, MultiStats)>, Option<MultiStats>);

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

/// What the written pass left for the report.
struct Done {
    out: EncodeOutcome,
    stats: SourceCounts,
    pass: Pass,
    rows_up_to: Option<u64>,
    method: Method,
    small_checks: u64,
    started: Instant,
}

/// The run's report, after the warnings and the side-by-side sheet that the output's frames give.
fn report(
    config: &DeidentifyConfig,
    info: &VideoInfo,
    done: Done,
    choices: &Mutex<Vec<choose::Choice>>,
) -> Result<RunReport, PipelineError> {
    let Done { out, pass, .. } = &done;
    let interrupted = config.quit.load(Ordering::SeqCst);
    let frames = out.tally.frames;
    if let Some(rows) = done.rows_up_to.filter(|r| *r > frames) {
        if !interrupted && pass.max_frames.is_none_or(|m| m > frames) {
            tracing::warn!(
                "the landmark file has rows up to frame {rows}, but {} has {frames} frames: the \
                 rows after frame {frames} were not used (is the file made for another video, or \
                 the video cut short?)",
                config.input,
            );
        }
    }
    if let Some(path) = &config.side_by_side {
        write_side_by_side(path, &out.pairs, info.color)?;
    }
    let names = setup::target_names(&config.targets);
    let choices = choices.lock().map(|c| c.clone()).unwrap_or_default();
    let (tracker, search) = done.stats;
    let tracker = tracker.or(pass.tracker_stats);
    Ok(RunReport {
        targets: out.tally.targets(&names, &choices),
        streams: out.encoded.streams.clone(),
        tracker: tracker.map(|(t, _)| t),
        face_search: tracker.map(|(_, s)| s).or(search),
        verifier_small_checks: done.small_checks,
        first_pass: pass.first_pass,
        interrupted,
        ..RunReport::new(
            &out.tally,
            &out.stats,
            done.started.elapsed().as_secs_f64(),
            done.method.name(),
            config.output.clone(),
        )
    })
}

/// The frames of the side-by-side sheet: four spread over the clip.
fn side_by_side_indices(total: Option<u64>) -> Vec<u64> {
    match total {
        Some(n) if n >= 4 => (0..4).map(|i| (n - 1) * (2 * i + 1) / 8).collect(),
        Some(n) => (0..n).collect(),
        None => vec![0, 30, 60, 90],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn side_by_side_frames_spread_over_the_clip() {
        assert_eq!(side_by_side_indices(Some(100)), vec![12, 37, 61, 86]);
        assert_eq!(side_by_side_indices(Some(2)), vec![0, 1]);
    }
}
