//! The tracker's first pass: with the built-in tracker and an input that can be read twice (a
//! regular file), the faces are tracked over the whole clip before anything is drawn, so that each
//! face's neutral is estimated from all of its frames, as with a landmark file (see
//! docs/ARCHITECTURE.md, 'The source's neutral face'). The second pass replays what the tracker saw
//! ([`Recorded`]); it makes the same privacy decisions, since the landmark stage decides from the
//! observations and the shot changes alone, and both are the same on the same frames.
//!
//! Without a first pass (stdin, a pipe, a device, `--one-pass`) the neutral is estimated online
//! ([`super::shape::NeutralEstimator`]).

use std::collections::{BTreeMap, VecDeque};
use std::sync::atomic::{AtomicBool, Ordering};

use crate::landmarks::FrameLandmarks;
use crate::video::Decoder;
use crate::Point;

use super::choose::{embed_face, Identities, IdentitySamples, IDENTITY_EVERY, IDENTITY_SAMPLES};
use super::landmarks::{LandmarkWork, Observed, Source};
use super::setup::Neutrals;
use super::{Frame, PipelineError};
use crate::frame::ColorSpec;
use crate::landmarks::LandmarkTrack;
use crate::recognize::FaceRecognizer;

/// What the tracker saw in every frame of the first pass, replayed in the second.
#[derive(Debug, Default)]
pub(crate) struct Recorded {
    frames: VecDeque<(u64, Observed)>,
    /// The pass's wall time and the tracker's time (seconds).
    pub(crate) wall_s: f64,
    pub(crate) tracker_s: f64,
}

impl Recorded {
    /// The observation of frame `index`. A frame the first pass did not reach (it cannot happen
    /// unless the input changed between the passes) is one the source knows nothing of: it fails
    /// closed.
    pub(crate) fn take(&mut self, index: u64) -> Observed {
        while self.frames.front().is_some_and(|(i, _)| *i < index) {
            self.frames.pop_front();
        }
        match self.frames.front() {
            Some((i, _)) if *i == index => {
                self.frames.pop_front().map(|(_, o)| o).unwrap_or_default()
            }
            _ => Observed::default(),
        }
    }

    /// How many frames were recorded.
    pub(crate) fn len(&self) -> usize {
        self.frames.len()
    }

    /// The pass's figures for the run report.
    pub(crate) fn report(&self) -> super::report::FirstPassReport {
        let frames = self.frames.len() as u64;
        super::report::FirstPassReport {
            frames,
            wall_s: self.wall_s,
            tracker_ms: 1e3 * self.tracker_s / frames.max(1) as f64,
        }
    }
}

/// Whether the input can be read a second time: a regular file (not stdin, a pipe or a device).
pub(crate) fn rereadable(input: &str) -> bool {
    input != "-" && !input.contains("://") && std::fs::metadata(input).is_ok_and(|m| m.is_file())
}

/// The first pass: tracks every frame of `input` (up to `max_frames`, or until `quit`) with the
/// landmark stage's own decisions, and returns the observations, the neutral of every face id (its
/// landmarks in `neutral_frame` (0-based) when it has good ones there, else its talking neutral),
/// and the identities that `work`'s chooser gathered (see [`super::choose`]). `progress` counts
/// the frames.
#[allow(clippy::too_many_arguments)]
pub(crate) fn record(
    input: &str,
    input_format: Option<&str>,
    source: &mut Source,
    mut work: LandmarkWork,
    max_frames: Option<u64>,
    neutral_frame: Option<u64>,
    quit: &AtomicBool,
    progress: Option<&indicatif::ProgressBar>,
) -> Result<(Recorded, Neutrals, Identities), PipelineError> {
    let started = std::time::Instant::now();
    let mut decoder = Decoder::open(input, input_format)?;
    let mut clock = super::decode::FrameClock::new(decoder.info());
    let mut recorded = Recorded::default();
    let mut shapes: BTreeMap<i64, Vec<Vec<Point>>> = BTreeMap::new();
    let mut chosen: BTreeMap<i64, Vec<Point>> = BTreeMap::new();
    let mut shell: Option<Box<Frame>> = None;
    let mut count = 0u64;
    while !quit.load(Ordering::SeqCst) && max_frames.is_none_or(|m| count < m) {
        let image = shell.as_mut().map(|f| f.take_image());
        let Some(decoded) = decoder.next_frame(image)? else {
            break;
        };
        let mut f = Frame::reuse(shell.take(), decoded, None);
        f.passthrough.clear();
        f.time = clock.time(&f);
        work.detect_cut(&mut f);
        let t0 = std::time::Instant::now();
        let seen = source.observe(&f, &work);
        recorded.tracker_s += t0.elapsed().as_secs_f64();
        for face in &seen.faces {
            if let FrameLandmarks::Good(p) = &face.landmarks {
                shapes.entry(face.id).or_default().push(p.clone());
                if neutral_frame == Some(f.index) {
                    chosen.insert(face.id, p.clone());
                }
            }
        }
        recorded.frames.push_back((f.index, seen.clone()));
        work.decide(&mut f, seen);
        shell = Some(f);
        count += 1;
        if let Some(pb) = progress {
            pb.inc(1);
        }
    }
    recorded.wall_s = started.elapsed().as_secs_f64();
    if let Some(n) = neutral_frame.filter(|_| chosen.is_empty()) {
        return Err(PipelineError::NeutralFrame {
            frame: n + 1,
            problem: if n >= count {
                format!(
                    "{input} has {count} frames: choose a frame in 1..={count} where the face is \
                     neutral"
                )
            } else {
                "the tracker found no face with usable landmarks in that frame".into()
            },
        });
    }
    let mut neutrals: BTreeMap<i64, Vec<Point>> = shapes
        .iter()
        .filter_map(|(&id, s)| super::setup::talking_neutral(s).map(|n| (id, n)))
        .collect();
    neutrals.extend(chosen);
    for id in neutrals.keys() {
        let frames = shapes.get(id).map_or(0, Vec::len);
        tracing::debug!(id, frames, "first pass: the face's neutral from its frames");
    }
    let identities = work.identities();
    Ok((recorded, neutrals, identities))
}

/// A landmark file's faces read ahead of the run: each face embedded in its sample frames (every
/// [`IDENTITY_EVERY`]th usable row, at most [`IDENTITY_SAMPLES`]), decoding the input up to the
/// last sample but no further than [`READ_AHEAD`] frames (faces first seen later are judged on
/// their first frame).
pub(crate) fn file_identities(
    input: &str,
    input_format: Option<&str>,
    track: &LandmarkTrack,
    min_confidence: f64,
    recognizer: &mut FaceRecognizer,
    color: ColorSpec,
) -> Result<Identities, PipelineError> {
    // (frame, face id) -> its points, for every sample frame.
    let mut wanted: BTreeMap<u64, Vec<(i64, Vec<Point>)>> = BTreeMap::new();
    for face in &track.faces {
        let usable = face
            .rows
            .iter()
            .filter_map(|r| match r.classify(min_confidence) {
                FrameLandmarks::Good(p) => Some((r.frame, p)),
                _ => None,
            });
        for (frame, p) in usable.step_by(IDENTITY_EVERY).take(IDENTITY_SAMPLES) {
            if frame < READ_AHEAD {
                wanted.entry(frame).or_default().push((face.id, p));
            }
        }
    }
    let mut samples = IdentitySamples::default();
    let Some(&last) = wanted.keys().next_back() else {
        return Ok(samples.means());
    };
    let mut decoder = Decoder::open(input, input_format)?;
    let mut image = None;
    while let Some(d) = decoder.next_frame(image.take())? {
        if let Some(faces) = wanted.get(&d.index) {
            for (id, p) in faces {
                if let Some(e) = embed_face(recognizer, &d.image, color, p) {
                    samples.add((*id, 0), e);
                }
            }
        }
        if d.index >= last {
            break;
        }
        image = Some(d.image);
    }
    Ok(samples.means())
}

/// How far [`file_identities`] reads: 10 s at 30 fps.
const READ_AHEAD: u64 = 300;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_replayed_frame_is_the_recorded_one_and_an_unrecorded_frame_knows_nothing() {
        let seen = |n: i64| Observed {
            faces: vec![crate::landmarks::FaceLandmarks {
                id: n,
                landmarks: FrameLandmarks::Missing,
                region: None,
            }],
            complete: true,
            ..Observed::default()
        };
        let mut r = Recorded {
            frames: [(0, seen(7)), (1, seen(8)), (3, seen(9))]
                .into_iter()
                .collect(),
            ..Recorded::default()
        };
        assert_eq!(r.len(), 3);
        assert_eq!(r.take(0).faces[0].id, 7);
        // Frame 1 skipped (never asked for), frame 2 never recorded: nothing known, not complete.
        let two = r.take(2);
        assert!(two.faces.is_empty() && !two.complete);
        assert_eq!(r.take(3).faces[0].id, 9);
        assert!(!r.take(4).complete);
    }

    #[test]
    fn only_regular_files_are_read_twice() {
        assert!(!rereadable("-"));
        assert!(!rereadable("udp://127.0.0.1:1234"));
        assert!(!rereadable("/dev/null"));
        assert!(!rereadable("/no/such/file.mp4"));
        assert!(rereadable(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/Cargo.toml"
        )));
    }
}
