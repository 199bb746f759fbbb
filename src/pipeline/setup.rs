//! What a run prepares before its first frame: each target's kit (template, texture, appearance
//! models), the source neutrals of a landmark file (per face id), the Copy baseline's neutral, and
//! the check that a landmark file fits the video (docs/ARCHITECTURE.md, 'Privacy fails closed': a
//! file for another resolution, scale or offset is refused before anything is written).

use std::collections::BTreeMap;

use crate::animate::CopyAppearance;
use crate::appearance::{Predictor, Template};
use crate::composite::FaceTexture;
use crate::detect::{DetectorConfig, DetectorKind};
use crate::frame::ColorSpec;
use crate::geometry::Mesh;
use crate::landmarks::check::{check_detections, check_geometry, SampledFrame};
use crate::landmarks::{FrameLandmarks, LandmarkTrack};
use crate::target::{ModelKind, Target};
use crate::track::fit_detections;
use crate::video::Decoder;
use crate::Point;

use super::{LandmarkSource, Method, PipelineError, Source};

/// The source neutral of each face id of a landmark file.
pub(crate) type Neutrals = BTreeMap<i64, Vec<Point>>;

/// One target, ready for the per-frame work.
pub(crate) struct TargetKit {
    pub target: Target,
    pub template: Template,
    pub texture: FaceTexture,
    /// The appearance methods (one offline; live runs switch between several).
    pub methods: Vec<(Method, Predictor)>,
}

impl TargetKit {
    /// A kit with the given methods (see [`methods_for`]). A template that cannot be built or a
    /// predictor whose sizes do not fit it is an error naming the target.
    pub(crate) fn new(
        target: Target,
        color: ColorSpec,
        methods: Vec<(Method, Predictor)>,
    ) -> Result<TargetKit, PipelineError> {
        let template = Template::new(&target.template_shape, &target.mesh, target.template_size)
            .map_err(|e| PipelineError::target(&target.name, None, e))?;
        for (method, p) in &methods {
            p.check_fits(template.d(), 2 * crate::N_POINTS)
                .map_err(|e| PipelineError::target(&target.name, Some(*method), e))?;
        }
        let texture = FaceTexture::new(&target.photo, &target.neutral, color);
        Ok(TargetKit {
            target,
            template,
            texture,
            methods,
        })
    }
}

/// The predictor of `method` for `target`, with an error naming the target when it has none.
pub(crate) fn predictor_for(target: &Target, method: Method) -> Result<Predictor, PipelineError> {
    match method {
        Method::Model(kind) => {
            target
                .predictor(kind)
                .cloned()
                .ok_or_else(|| PipelineError::NoModel {
                    target: target.name.clone(),
                    kind,
                })
        }
        Method::Copy => Ok(Predictor::zero(0, 2 * crate::N_POINTS)),
    }
}

/// The method of a run: the one asked for, else the first target's default.
pub(crate) fn run_method(targets: &[Target], asked: Option<Method>) -> Method {
    asked.unwrap_or_else(|| {
        Method::Model(
            targets
                .first()
                .map_or(ModelKind::Direct, |t| t.default_kind()),
        )
    })
}

/// The mesh and a frontal reference shape for the privacy gates' flip test: the first target's
/// mesh on the source's neutral when known, else the target's neutral; with no target, a mesh on the
/// reference face.
pub(crate) fn gate_mesh(
    targets: &[Target],
    neutral: Option<&[Point]>,
) -> Result<(Mesh, Vec<Point>), PipelineError> {
    match targets.first() {
        Some(t) => Ok((
            t.mesh.clone(),
            neutral.map_or_else(|| t.neutral.clone(), <[Point]>::to_vec),
        )),
        None => {
            let reference = crate::geometry::reference::neutral_66();
            let mesh = Mesh::from_shape(&reference).map_err(|source| PipelineError::Geometry {
                what: "reference mesh",
                source,
            })?;
            Ok((mesh, neutral.map_or(reference, <[Point]>::to_vec)))
        }
    }
}

/// The good shapes of one face of a track.
fn good_shapes(rows: &[crate::landmarks::LandmarkRow], min_confidence: f64) -> Vec<Vec<Point>> {
    rows.iter()
        .filter_map(|r| match r.classify(min_confidence) {
            FrameLandmarks::Good(p) => Some(p),
            _ => None,
        })
        .collect()
}

/// The talking neutral of a list of shapes (at most 2,000 of them, evenly spread; see
/// [`crate::geometry::neutral`]).
pub(crate) fn talking_neutral(good: &[Vec<Point>]) -> Option<Vec<Point>> {
    if good.is_empty() {
        return None;
    }
    let step = good.len().div_ceil(2000);
    let sample: Vec<&[Point]> = good.iter().step_by(step).map(|v| v.as_slice()).collect();
    crate::geometry::estimate_talking_neutral(&sample)
}

/// The source neutral of every face of a landmark file: its landmarks in `frame` when given and
/// usable there, else the talking neutral of its good rows (each region at rest). Faces without a good row have none.
pub(crate) fn file_neutrals(
    track: &LandmarkTrack,
    min_confidence: f64,
    frame: Option<u64>,
) -> Result<BTreeMap<i64, Vec<Point>>, PipelineError> {
    let mut out = BTreeMap::new();
    if let Some(f) = frame {
        let last = track.rows.iter().map(|r| r.frame + 1).max().unwrap_or(0);
        if f >= last {
            return Err(PipelineError::NeutralFrame {
                frame: f + 1,
                problem: format!(
                    "{} has rows for frames 1 to {last} only: choose a frame in 1..={last} where \
                     the face is neutral",
                    track.path.display()
                ),
            });
        }
        let at: Vec<_> = track.faces_at(f, min_confidence);
        let mut any = false;
        for face in at {
            if let FrameLandmarks::Good(p) = face.landmarks {
                out.insert(face.id, p);
                any = true;
            }
        }
        if !any {
            return Err(PipelineError::NeutralFrame {
                frame: f + 1,
                problem: format!(
                    "that frame has no usable landmarks in {}",
                    track.path.display()
                ),
            });
        }
    }
    for face in &track.faces {
        if out.contains_key(&face.id) {
            continue;
        }
        if let Some(n) = talking_neutral(&good_shapes(&face.rows, min_confidence)) {
            out.insert(face.id, n);
        }
    }
    if out.is_empty() {
        return Err(PipelineError::NoUsableLandmarks {
            path: track.path.clone(),
            min_confidence,
        });
    }
    Ok(out)
}

/// The good frame of face `id` whose shape is nearest its neutral (after a similarity on all points).
fn nearest_to_neutral(
    track: &LandmarkTrack,
    id: i64,
    min_confidence: f64,
    neutral: &[Point],
) -> Option<u64> {
    let face = track.faces.iter().find(|f| f.id == id)?;
    let mut best: Option<(f64, u64)> = None;
    for r in &face.rows {
        if let FrameLandmarks::Good(p) = r.classify(min_confidence) {
            if let Some(s) = crate::geometry::Similarity::fit(&p, neutral, None) {
                let d = crate::geometry::mean_displacement(&s.apply_all(&p), neutral);
                if best.is_none_or(|(bd, _)| d < bd) {
                    best = Some((d, r.frame));
                }
            }
        }
    }
    best.map(|b| b.1)
}

/// The Copy baseline's neutral appearance of the file's first face: decodes the input up to its
/// neutral frame.
#[allow(clippy::too_many_arguments)]
pub(crate) fn copy_source(
    input: &str,
    input_format: Option<&str>,
    track: &LandmarkTrack,
    min_confidence: f64,
    neutral_frame: Option<u64>,
    neutrals: &BTreeMap<i64, Vec<Point>>,
    template: &Template,
) -> Result<BTreeMap<i64, CopyAppearance>, PipelineError> {
    if input == "-" {
        return Err(PipelineError::Usage(
            "--method copy reads the neutral frame first, so it needs an input file, not stdin",
        ));
    }
    let Some((&id, neutral)) = neutrals.iter().next() else {
        return Ok(BTreeMap::new());
    };
    let index = neutral_frame
        .or_else(|| nearest_to_neutral(track, id, min_confidence, neutral))
        .ok_or_else(|| {
            PipelineError::CopyNeutral("no frame with usable landmarks for the neutral".into())
        })?;
    let shape = track
        .faces_at(index, min_confidence)
        .into_iter()
        .find(|f| f.id == id)
        .and_then(|f| match f.landmarks {
            FrameLandmarks::Good(p) => Some(p),
            _ => None,
        })
        .ok_or_else(|| {
            PipelineError::CopyNeutral(format!("frame {} has no usable landmarks", index + 1))
        })?;
    let mut d = Decoder::open(input, input_format)?;
    while let Some(f) = d.next_frame(None)? {
        if f.index == index {
            let c = CopyAppearance::new(template, &f.image, &shape).ok_or_else(|| {
                PipelineError::CopyNeutral(format!(
                    "frame {}: the face is outside the frame",
                    index + 1
                ))
            })?;
            return Ok(BTreeMap::from([(id, c)]));
        }
    }
    Err(PipelineError::CopyNeutral(format!(
        "the input ends before frame {}",
        index + 1
    )))
}

/// Frames sampled for the detection check: every 15th of the first 120.
const SAMPLED: [u64; 8] = [0, 15, 30, 45, 60, 75, 90, 105];

/// Checks a landmark file against the video before the run: its geometry against the frame size, and
/// (for an input that can be read twice, not stdin) its faces against a face detector and dlib's
/// shape predictor on a few of the first frames (without the shape model, against the detector's
/// boxes alone).
pub(crate) fn check_track(
    track: &LandmarkTrack,
    input: &str,
    input_format: Option<&str>,
    width: usize,
    height: usize,
) -> Result<(), PipelineError> {
    check_geometry(track, width, height)?;
    if input == "-" {
        return Ok(());
    }
    // Faces of a twelfth of the frame's height and up (60 px at 720p); the search takes a few ms.
    let detector = DetectorConfig {
        kind: DetectorKind::Hog,
        model: None,
        min_face: (height as f64 / 12.0).clamp(40.0, 400.0),
        threshold: 0.0,
    };
    let mut finder = crate::detect::open(&detector).map_err(|source| PipelineError::Detector {
        role: "landmark check",
        source,
    })?;
    let mut fitter = crate::track::Tracker::new(crate::track::TrackerConfig {
        smoothing: None,
        ..Default::default()
    })
    .map_err(|e| tracing::debug!("landmark check: no shape model ({e}): boxes compared"))
    .ok();
    let mut d = Decoder::open(input, input_format)?;
    let mut samples = Vec::new();
    while let Some(f) = d.next_frame(None)? {
        if SAMPLED.contains(&f.index) {
            let faces: Vec<_> = finder
                .find(&f.image)
                .map_err(|source| PipelineError::Detector {
                    role: "landmark check",
                    source,
                })?
                .into_iter()
                .map(|b| b.rect)
                .collect();
            let fits = match &mut fitter {
                Some(t) => fit_detections(t, &f.image, &faces),
                None => Vec::new(),
            };
            samples.push(SampledFrame {
                frame: f.index,
                faces,
                fits,
            });
        }
        if f.index >= *SAMPLED.last().unwrap_or(&0) {
            break;
        }
    }
    tracing::debug!(
        ?samples,
        "landmark check: faces found in the sampled frames"
    );
    Ok(check_detections(track, &samples, width, height)?)
}

/// The multi-face tracker with its whole-frame finder.
pub(crate) fn open_tracker(
    tc: crate::track::MultiTrackerConfig,
    dc: &crate::detect::DetectorConfig,
) -> Result<crate::track::MultiTracker, PipelineError> {
    let role = "landmark tracker";
    let finder =
        crate::detect::open(dc).map_err(|source| PipelineError::Detector { role, source })?;
    crate::track::MultiTracker::new(tc, finder)
        .map_err(|source| PipelineError::Tracker { role, source })
}

/// Opens the landmark source of a run: a landmark file, checked against the video (and the source
/// neutrals of its faces), or the multi-face tracker with its search beside the tracking.
pub(crate) fn open_source(
    landmarks: LandmarkSource,
    input: &str,
    input_format: Option<&str>,
    info: &crate::video::VideoInfo,
    min_confidence: f64,
    neutral_frame: Option<u64>,
    look_behind: usize,
) -> Result<(Source, Option<Neutrals>), PipelineError> {
    // The search runs beside the per-frame work in step with it (`max_lag`): a face that appears
    // at frame t is in the search of frame t + detect_every at the latest, whose faces arrive
    // max_lag frames later: a look-behind of detect_every + max_lag frames covers it from frame t.
    // max_lag = detect_every keeps one search running while the next frames are tracked.
    let searching = |mut tc: crate::track::MultiTrackerConfig,
                     dc: &crate::detect::DetectorConfig| {
        tc.background = true;
        let every = tc.detect_every as usize;
        let lag = every.min(look_behind.saturating_sub(every));
        tc.max_lag = Some(lag.max(1) as u32);
        open_tracker(tc, dc)
    };
    let check = |track: &crate::landmarks::LandmarkTrack| {
        check_file(
            track,
            input,
            input_format,
            info,
            min_confidence,
            neutral_frame,
        )
    };
    Ok(match landmarks {
        LandmarkSource::Track(track) => {
            let neutrals = check(&track)?;
            (file_source(track, min_confidence, None), Some(neutrals))
        }
        LandmarkSource::TrackAndSearch(track, mut tc, dc) => {
            // Its drops are warned about by the source, for the faces the file does not describe.
            // Opened before the check, whose fit then shares its shape model (loaded once).
            tc.warn_dropped = false;
            let search = searching(tc, &dc)?;
            let neutrals = check(&track)?;
            (
                file_source(track, min_confidence, Some(search)),
                Some(neutrals),
            )
        }
        LandmarkSource::Tracker(tc, dc) => (Source::Tracker(Box::new(searching(tc, &dc)?)), None),
    })
}

/// Checks a landmark file against the video; the source neutrals of its faces.
fn check_file(
    track: &crate::landmarks::LandmarkTrack,
    input: &str,
    input_format: Option<&str>,
    info: &crate::video::VideoInfo,
    min_confidence: f64,
    neutral_frame: Option<u64>,
) -> Result<Neutrals, PipelineError> {
    check_track(track, input, input_format, info.width, info.height)?;
    if let (Some(last), Some(n)) = (track.last_frame(), info.frames) {
        if last + 1 < n {
            tracing::warn!(
                "{} has landmarks up to frame {} but the video has {n} frames: the frames after it \
                 have no landmarks and their faces will be obscured",
                track.path.display(),
                last + 1
            );
        }
    }
    file_neutrals(track, min_confidence, neutral_frame)
}

/// A landmark file's source; `search` looks for the faces it does not describe.
fn file_source(
    track: crate::landmarks::LandmarkTrack,
    min_confidence: f64,
    search: Option<crate::track::MultiTracker>,
) -> Source {
    let undescribed = search.map(|t| Box::new(super::undescribed::Undescribed::new(t, &track)));
    Source::File {
        track,
        min_confidence,
        undescribed,
    }
}

/// The kits of the targets, for one method.
pub(crate) fn kits(
    targets: &[Target],
    method: Method,
    color: ColorSpec,
) -> Result<Vec<TargetKit>, PipelineError> {
    targets
        .iter()
        .map(|t| {
            let predictor = predictor_for(t, method)?;
            TargetKit::new(t.clone(), color, vec![(method, predictor)])
        })
        .collect()
}

/// The face recognizer that chooses the built-in targets, `None` (with a warning) when its model
/// is not installed or cannot be read: the targets are then handed out in the pool's order.
pub(crate) fn choice_recognizer() -> Option<crate::recognize::FaceRecognizer> {
    match crate::recognize::FaceRecognizer::open(None) {
        Ok(r) => Some(r),
        Err(e) => {
            tracing::warn!(
                "built-in targets are given in the pool's order, not chosen by the face recognizer \
                 (furthest from each person, of the same apparent sex): {e}"
            );
            None
        }
    }
}

/// Each target's name, and whether it is built in (named `builtin:NAME`).
pub(crate) fn target_names(targets: &[Target]) -> Vec<(String, bool)> {
    targets
        .iter()
        .map(|t| {
            (
                t.name.clone(),
                t.name.starts_with(crate::builtin::BUILTIN_PREFIX),
            )
        })
        .collect()
}
