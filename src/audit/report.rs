//! The audit's figures and verdict, from the per-face records of `scan.rs`: what `--json` writes
//! and the summary that `fat audit` prints.
//!
//! Rates count sampled frames: a frame is re-identified when any of its faces is, leaked when any
//! leaks, blurred or lost when any original face has neither a face nor an obscuring at its place in
//! the output. The verdict passes when the re-identified rate (of the sampled frames with a face) is
//! at most `max_reid`, and no frame leaked, blurred, obscured readably or lost a face; an audit that
//! found no face in the original at all fails as inconclusive.

use std::collections::BTreeMap;

use serde::Serialize;

use super::judge::{FaceFrame, Seen};
use super::motion::{self, PerAction, ACTION_NAMES};
use super::worst::Kept;
use super::AuditConfig;
use crate::recognize::{distance, mean, Embedding, SAME_PERSON};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Verdict {
    Pass,
    Fail,
}

/// The figures of one original face.
#[derive(Debug, Clone, Serialize)]
pub struct FaceReport {
    /// Sampled frames with this face (with landmarks) in the original.
    pub frames: u64,
    /// Embeddings of the original that make its identity.
    pub identity_embeddings: u64,
    /// The median distance of those embeddings to their mean: how far the same person measures.
    pub identity_spread: Option<f64>,
    pub reidentified_frames: u64,
    pub reidentified_rate: f64,
    pub median_distance_to_source: Option<f64>,
    /// The smallest distance of an output face to the source's identity.
    pub min_distance_to_source: Option<f64>,
    pub leaked_frames: u64,
    /// The largest share of the original's detail left in the output (`region.rs`; leaks at 0.6).
    pub max_left_fraction: Option<f64>,
    pub face_frames: u64,
    pub obscured_frames: u64,
    /// Frames obscured so lightly that a landmark fit still finds the face's features there.
    pub readable_frames: u64,
    pub blurred_frames: u64,
    pub lost_frames: u64,
    pub motion_correlation: PerAction,
    pub motion_gain: PerAction,
    pub expression_nme_median: Option<f64>,
    /// The expression error a face that never moved would have (the scale of the one above).
    pub expression_nme_still: Option<f64>,
    pub jitter_original: Option<f64>,
    pub jitter_output: Option<f64>,
}

/// Everything `fat audit --json` writes.
#[derive(Debug, Clone, Serialize)]
pub struct AuditReport {
    pub verdict: Verdict,
    /// Why the verdict is a fail (empty on a pass).
    pub reasons: Vec<String>,
    pub original: String,
    pub output: String,
    pub every: u32,
    pub frames_original: u64,
    pub frames_output: u64,
    /// Sampled frames looked at in both videos.
    pub frames_compared: u64,
    /// Of those, the frames in which the original has a face.
    pub frames_with_face: u64,
    pub reidentified_frames: u64,
    pub reidentified_rate: f64,
    pub max_reid: f64,
    pub threshold: f64,
    pub median_distance_to_source: Option<f64>,
    pub leaked_frames: u64,
    pub obscured_frames: u64,
    /// Frames with an original face obscured so lightly (a fine mosaic) that a landmark fit still
    /// finds its features where the original's are: not hidden.
    pub readable_frames: u64,
    /// Frames with a blurred copy of an original face (neither replaced nor obscured).
    pub blurred_frames: u64,
    /// The audit found no face in the original in any sampled frame, so it judged nothing: the
    /// verdict is a fail ("inconclusive"), since a face it cannot find may be in the output as it is.
    pub inconclusive: bool,
    pub lost_frames: u64,
    /// With `--target`: the share of output faces within the threshold of the target, and their
    /// median distance to it.
    pub target_match_rate: Option<f64>,
    pub median_distance_to_target: Option<f64>,
    /// With `--target`: the distance of the target's own photo to the nearest source identity. A
    /// target near the threshold looks like the source to the recognizer before anything is drawn.
    pub target_distance_to_source: Option<f64>,
    pub motion_correlation: PerAction,
    pub motion_gain: PerAction,
    pub expression_nme_median: Option<f64>,
    pub expression_nme_still: Option<f64>,
    pub jitter_original: Option<f64>,
    pub jitter_output: Option<f64>,
    pub per_face: BTreeMap<String, FaceReport>,
    pub face_model: String,
    pub wall_s: f64,
}

fn rate(n: u64, of: u64) -> f64 {
    if of == 0 {
        0.0
    } else {
        n as f64 / of as f64
    }
}

/// The distinct frames of `faces` for which `pred` holds.
fn frames_where(faces: &[&FaceFrame], pred: impl Fn(&FaceFrame) -> bool) -> u64 {
    let mut v: Vec<u64> = faces.iter().filter(|f| pred(f)).map(|f| f.frame).collect();
    v.sort_unstable();
    v.dedup();
    v.len() as u64
}

/// A target whose own photo is nearer the source than this (to dlib's recognizer) is named as the
/// likely cause when the output is re-identified. An output is nearer its source than the target's
/// photo is (it has the source's pose, expressions, skin tone and mouth interior): measured on the
/// Obama clips (both landmark paths), London 038's photo is 0.73 from Obama and its outputs were
/// re-identified in 45 of 500 sampled frames, 033's (0.76) in 1 of 500, five targets 0.81–0.88 away
/// in none of 2,500.
pub const TARGET_TOO_CLOSE: f64 = 0.78;

/// Each face's identity: the mean of its original embeddings.
pub fn identities(faces: &[FaceFrame]) -> BTreeMap<i64, Embedding> {
    let mut all: BTreeMap<i64, Vec<Embedding>> = BTreeMap::new();
    for f in faces {
        if let Some(e) = f.original_embedding {
            all.entry(f.id).or_default().push(e);
        }
    }
    all.into_iter()
        .filter_map(|(id, v)| mean(&v).map(|m| (id, m)))
        .collect()
}

/// The distance of a record's output face to its source's identity.
pub fn to_source(f: &FaceFrame, ids: &BTreeMap<i64, Embedding>) -> Option<f64> {
    Some(distance(ids.get(&f.id)?, f.output_embedding.as_ref()?))
}

fn reidentified(f: &FaceFrame, ids: &BTreeMap<i64, Embedding>) -> bool {
    to_source(f, ids).is_some_and(|d| d < SAME_PERSON)
}

fn face_report(faces: &[&FaceFrame], ids: &BTreeMap<i64, Embedding>, every: u64) -> FaceReport {
    let id = faces[0].id;
    let dists: Vec<f64> = faces.iter().filter_map(|f| to_source(f, ids)).collect();
    let spread: Vec<f64> = faces
        .iter()
        .filter_map(|f| Some(distance(ids.get(&id)?, f.original_embedding.as_ref()?)))
        .collect();
    let frames = frames_where(faces, |_| true);
    let reid = frames_where(faces, |f| reidentified(f, ids));
    // The motion figures over the frames where both videos have the face's landmarks.
    let both: Vec<&&FaceFrame> = faces.iter().filter(|f| f.output.is_some()).collect();
    let orig: Vec<_> = both.iter().map(|f| f.original).collect();
    let out: Vec<_> = both.iter().filter_map(|f| f.output).collect();
    let acts: Vec<(motion::Actions, motion::Actions)> = orig
        .iter()
        .zip(&out)
        .filter_map(|(a, b)| Some((motion::actions(a)?, motion::actions(b)?)))
        .collect();
    let series =
        |k: usize| -> (Vec<f64>, Vec<f64>) { acts.iter().map(|(a, b)| (a[k], b[k])).unzip() };
    let (err, still) = motion::expression_errors(&orig, &out);
    let frame_ids: Vec<u64> = both.iter().map(|f| f.frame).collect();
    FaceReport {
        frames,
        identity_embeddings: spread.len() as u64,
        identity_spread: motion::median(&spread),
        reidentified_frames: reid,
        reidentified_rate: rate(reid, frames),
        median_distance_to_source: motion::median(&dists),
        min_distance_to_source: dists.iter().copied().reduce(f64::min),
        leaked_frames: frames_where(faces, |f| f.leaked()),
        max_left_fraction: faces
            .iter()
            .filter_map(|f| f.measures.and_then(|m| m.left))
            .reduce(f64::max),
        face_frames: frames_where(faces, |f| f.seen == Seen::Face),
        obscured_frames: frames_where(faces, |f| f.seen == Seen::Obscured),
        readable_frames: frames_where(faces, |f| f.seen == Seen::Readable),
        blurred_frames: frames_where(faces, |f| f.seen == Seen::Blurred),
        lost_frames: frames_where(faces, |f| f.seen == Seen::Lost),
        motion_correlation: PerAction::from_fn(|k| {
            let (a, b) = series(k);
            motion::pearson(&a, &b)
        }),
        motion_gain: PerAction::from_fn(|k| {
            let (a, b) = series(k);
            motion::gain(&a, &b)
        }),
        expression_nme_median: motion::median(&err),
        expression_nme_still: motion::median(&still),
        jitter_original: motion::jitter(&frame_ids, &orig, every),
        jitter_output: motion::jitter(&frame_ids, &out, every),
    }
}

/// The frame-weighted mean of a per-face value over the faces that have it.
fn weighted(
    per_face: &BTreeMap<String, FaceReport>,
    f: impl Fn(&FaceReport) -> Option<f64>,
) -> Option<f64> {
    let (mut s, mut n) = (0.0, 0.0);
    for r in per_face.values() {
        if let Some(v) = f(r) {
            s += v * r.frames as f64;
            n += r.frames as f64;
        }
    }
    (n > 0.0).then(|| s / n)
}

impl AuditReport {
    /// The figures of `faces` (all sampled face records) and the verdict.
    pub fn new(
        config: &AuditConfig,
        faces: &[FaceFrame],
        target: Option<&Embedding>,
        frames_compared: u64,
        frames_original: u64,
        frames_output: u64,
    ) -> AuditReport {
        let ids = identities(faces);
        let all: Vec<&FaceFrame> = faces.iter().collect();
        let mut by_id: BTreeMap<i64, Vec<&FaceFrame>> = BTreeMap::new();
        for f in faces {
            by_id.entry(f.id).or_default().push(f);
        }
        let every = config.every as u64;
        let per_face: BTreeMap<String, FaceReport> = by_id
            .iter()
            .map(|(id, v)| (id.to_string(), face_report(v, &ids, every)))
            .collect();
        let with_face = frames_where(&all, |_| true);
        let reid = frames_where(&all, |f| reidentified(f, &ids));
        let lost = frames_where(&all, |f| f.seen == Seen::Lost);
        let blurred = frames_where(&all, |f| f.seen == Seen::Blurred);
        let readable = frames_where(&all, |f| f.seen == Seen::Readable);
        let inconclusive = frames_compared > 0 && with_face == 0;
        let leaked = frames_where(&all, |f| f.leaked());
        let dists: Vec<f64> = faces.iter().filter_map(|f| to_source(f, &ids)).collect();
        let to_target: Vec<f64> = match target {
            Some(t) => faces
                .iter()
                .filter_map(|f| Some(distance(t, f.output_embedding.as_ref()?)))
                .collect(),
            None => Vec::new(),
        };
        let reid_rate = rate(reid, with_face);
        let target_to_source = target.and_then(|t| {
            ids.values()
                .map(|id| distance(t, id))
                .min_by(f64::total_cmp)
        });
        let mut reasons = Vec::new();
        if inconclusive {
            reasons.push(format!(
                "inconclusive: the audit found no face in the original in any of the \
                 {frames_compared} sampled frames, so it could judge nothing; a face that its \
                 detector does not see (turned, upside down, squeezed, small) may be in the output \
                 as it is: look at the output yourself"
            ));
        }
        if reid_rate > config.max_reid {
            let mut why = format!(
                "{reid} of {with_face} sampled frames with a face re-identified (rate {reid_rate:.3}, \
                 allowed {})",
                config.max_reid
            );
            if let Some(d) = target_to_source.filter(|d| *d < TARGET_TOO_CLOSE) {
                why += &format!(
                    "; the target's own photo is {d:.2} from the source (same person below \
                     {SAME_PERSON}): a target this close cannot hide the person, choose one further \
                     away"
                );
            }
            reasons.push(why);
        }
        if leaked > 0 {
            reasons.push(format!("{leaked} sampled frames leak the original face"));
        }
        if readable > 0 {
            reasons.push(format!(
                "{readable} sampled frames obscure a face so lightly that its features can still be \
                 read (a landmark fit finds its eyes, nose and mouth where the original's are): use \
                 a fill or a coarser mosaic"
            ));
        }
        if blurred > 0 {
            reasons.push(format!(
                "{blurred} sampled frames show a blurred copy of the original face (its shading \
                 without its detail), which is neither a replacement nor an obscuring"
            ));
        }
        if lost > 0 {
            reasons.push(format!(
                "{lost} sampled frames lost a face that was neither replaced nor obscured"
            ));
        }
        AuditReport {
            verdict: if reasons.is_empty() {
                Verdict::Pass
            } else {
                Verdict::Fail
            },
            reasons,
            original: config.original.clone(),
            output: config.output.clone(),
            every: config.every,
            frames_original,
            frames_output,
            frames_compared,
            frames_with_face: with_face,
            reidentified_frames: reid,
            reidentified_rate: reid_rate,
            max_reid: config.max_reid,
            threshold: SAME_PERSON,
            median_distance_to_source: motion::median(&dists),
            leaked_frames: leaked,
            obscured_frames: frames_where(&all, |f| f.seen == Seen::Obscured),
            readable_frames: readable,
            blurred_frames: blurred,
            inconclusive,
            lost_frames: lost,
            target_match_rate: target.map(|_| {
                let n = to_target.iter().filter(|d| **d < SAME_PERSON).count() as u64;
                rate(n, to_target.len() as u64)
            }),
            median_distance_to_target: motion::median(&to_target),
            target_distance_to_source: target_to_source,
            motion_correlation: PerAction::from_fn(|k| {
                weighted(&per_face, |r| r.motion_correlation.get(k))
            }),
            motion_gain: PerAction::from_fn(|k| weighted(&per_face, |r| r.motion_gain.get(k))),
            expression_nme_median: weighted(&per_face, |r| r.expression_nme_median),
            expression_nme_still: weighted(&per_face, |r| r.expression_nme_still),
            jitter_original: weighted(&per_face, |r| r.jitter_original),
            jitter_output: weighted(&per_face, |r| r.jitter_output),
            per_face,
            face_model: String::new(),
            wall_s: 0.0,
        }
    }

    /// The summary `fat audit` prints (several lines).
    pub fn summary(&self) -> String {
        let opt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3}"));
        let actions: Vec<String> = (0..4)
            .map(|k| {
                format!(
                    "{} r {} gain {}",
                    ACTION_NAMES[k],
                    opt(self.motion_correlation.get(k)),
                    opt(self.motion_gain.get(k))
                )
            })
            .collect();
        let mut s = format!(
            "audit: {}: {} frames compared (every {}), {} with a face; re-identified {} ({:.1}%, \
             threshold {}), median distance to the source {}; leaked {}; obscured {}; obscured \
             but readable {}; blurred {}; lost {}",
            match self.verdict {
                Verdict::Pass => "PASS",
                Verdict::Fail if self.inconclusive => "FAIL (inconclusive)",
                Verdict::Fail => "FAIL",
            },
            self.frames_compared,
            self.every,
            self.frames_with_face,
            self.reidentified_frames,
            100.0 * self.reidentified_rate,
            self.threshold,
            opt(self.median_distance_to_source),
            self.leaked_frames,
            self.obscured_frames,
            self.readable_frames,
            self.blurred_frames,
            self.lost_frames,
        );
        if let Some(r) = self.target_match_rate {
            s += &format!(
                "; looks like the target in {:.1}% (median distance {}; the target's photo is {} \
                 from the source)",
                100.0 * r,
                opt(self.median_distance_to_target),
                opt(self.target_distance_to_source)
            );
        }
        s += &format!(
            "\naudit: expression: {}; NME {} (a still face: {}); jitter {} (original {})",
            actions.join(", "),
            opt(self.expression_nme_median),
            opt(self.expression_nme_still),
            opt(self.jitter_output),
            opt(self.jitter_original),
        );
        if self.per_face.len() > 1 {
            for (id, f) in &self.per_face {
                s += &format!(
                    "\naudit: face {id}: {} frames, re-identified {}, median distance {}, leaked {}, \
                     obscured {}, blurred {}, lost {}",
                    f.frames,
                    f.reidentified_frames,
                    opt(f.median_distance_to_source),
                    f.leaked_frames,
                    f.obscured_frames,
                    f.blurred_frames,
                    f.lost_frames
                );
            }
        }
        for r in &self.reasons {
            s += &format!("\naudit: fail: {r}");
        }
        s
    }
}

/// The distance of a kept picture's face to its source's identity, and whether it leaked.
pub fn kept_figures(k: &Kept, faces: &[FaceFrame]) -> (Option<f64>, bool) {
    let ids = identities(faces);
    let f = faces.iter().find(|f| f.frame == k.frame && f.id == k.id);
    (
        f.and_then(|f| to_source(f, &ids)),
        f.is_some_and(|f| f.leaked()),
    )
}
