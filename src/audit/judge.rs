//! One original face in one sampled frame, judged against the output: which output face is at its
//! place, what the output shows there ([`Seen`], from `region.rs`'s measures), and the embedding
//! that the re-identification figures use.

use serde::Serialize;

use super::region::{Measures, Region};
use super::{AuditError, MATCH_IOU};
use crate::frame::{ColorSpec, Yuv420};
use crate::geometry::BBox;
use crate::raster::iou;
use crate::recognize::{Embedding, Face68, FaceRecognizer};
use crate::track::Tracker;

/// What the output shows where an original face is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Seen {
    /// A face: the output's tracker's, or one whose landmarks the shape predictor finds at the
    /// original's place.
    Face,
    /// A flat or blocky region: a fill, a mosaic (obscured by design).
    Obscured,
    /// A flat or blocky region in which a landmark fit still finds the face's features (eyes,
    /// brows, nose and mouth) where the original's are: a mosaic too fine to hide the face.
    Readable,
    /// The original's shading without its detail: a blurred copy, which recognizers trained on
    /// blurred faces re-identify. Neither replaced nor obscured.
    Blurred,
    /// No face, not obscured: the face was lost.
    Lost,
}

/// One original face in one sampled frame, and what the output shows there.
#[derive(Debug, Clone)]
pub struct FaceFrame {
    /// 0-based frame index.
    pub frame: u64,
    /// Seconds from the first frame.
    pub time: f64,
    /// The original face's id (the original's tracker's).
    pub id: i64,
    pub original: Face68,
    /// The output face at the same place, when one was found.
    pub output: Option<Face68>,
    /// The original face's embedding, in the frames where it was taken.
    pub original_embedding: Option<Embedding>,
    /// The output's embedding there: at the output's face, or at the original's landmarks.
    pub output_embedding: Option<Embedding>,
    /// What the output shows in the face's region (`None`: too little of it inside the frame).
    pub measures: Option<Measures>,
    pub seen: Seen,
}

impl FaceFrame {
    pub fn leaked(&self) -> bool {
        self.measures.is_some_and(|m| m.leaked())
    }
}

/// A face that a video's thread found: its id, landmarks and (when taken) embedding.
#[derive(Debug, Clone)]
pub struct Tracked {
    pub id: i64,
    pub points: Face68,
    pub embedding: Option<Embedding>,
}

/// The judge of the pairing thread: its own recognizer and a tracker to look for a face at an
/// original face's place.
pub struct Judge {
    pub recognizer: FaceRecognizer,
    pub probe: Tracker,
    pub color: ColorSpec,
}

/// A fitted face's features are where the original's are when their mean distance over the inner
/// points (brows, eyes, nose, mouth) is at most this many inter-ocular distances of the original.
pub const READABLE_NME: f64 = 0.2;

/// Whether the face `fit` (68 points) has its features where the original face `orig` has them
/// (see [`READABLE_NME`]).
pub fn features_agree(orig: &Face68, fit: &Face68) -> bool {
    readable_error(orig, fit).is_some_and(|e| e <= READABLE_NME)
}

/// The mean distance of the inner points (17..68) of two faces, in the first's inter-ocular units.
pub fn readable_error(orig: &Face68, fit: &Face68) -> Option<f64> {
    let iod = super::motion::iod(orig);
    let d: f64 = orig[17..]
        .iter()
        .zip(&fit[17..])
        .map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1]))
        .sum::<f64>()
        / 51.0;
    (iod.is_finite() && iod > 1e-6 && d.is_finite()).then(|| d / iod)
}

impl Judge {
    /// Judges the original face `fa` of `orig` against `out` and its faces `found`; `taken` marks
    /// the output faces already given to another original face.
    #[allow(clippy::too_many_arguments)]
    pub fn face(
        &mut self,
        frame: u64,
        time: f64,
        orig: &Yuv420,
        out: &Yuv420,
        fa: &Tracked,
        found: &[Tracked],
        taken: &mut [bool],
    ) -> Result<FaceFrame, AuditError> {
        let (w, h) = (orig.width, orig.height);
        let region = Region::of(&fa.points, w, h);
        let measures = region.judged().then(|| region.measure(&orig.y, &out.y, w));
        let box_a = BBox::of(&fa.points);
        let best = box_a.and_then(|ba| {
            found
                .iter()
                .enumerate()
                .filter(|(k, _)| !taken[*k])
                .filter_map(|(k, f)| Some((k, iou(&ba, &BBox::of(&f.points)?))))
                .filter(|(_, v)| *v >= MATCH_IOU)
                .max_by(|x, y| x.1.total_cmp(&y.1))
        });
        let face = match best {
            Some((k, _)) => {
                taken[k] = true;
                Some((found[k].points, found[k].embedding))
            }
            None => {
                // The output's tracker may have missed a face that is there (after a cut, or
                // between its searches): the shape predictor and its check at the original's
                // place say whether there is one.
                self.probe.reset();
                let r = self.probe.follow(&out.y, w, h, time, box_a);
                r.points68
                    .and_then(|p| Face68::try_from(p).ok())
                    .map(|p| (p, None))
            }
        };
        let blurred = measures.is_some_and(|m| m.blurred());
        // An obscuring is judged by what can still be read in it: a face whose features a landmark
        // fit finds where the original's are is not hidden, however blocky its pixels.
        let readable = face
            .as_ref()
            .is_some_and(|(p, _)| features_agree(&fa.points, p));
        let seen = match (&face, measures) {
            (_, Some(m)) if m.obscured() && readable => Seen::Readable,
            (_, Some(m)) if m.obscured() => Seen::Obscured,
            _ if blurred => Seen::Blurred,
            (Some(_), _) => Seen::Face,
            (None, _) => Seen::Lost,
        };
        // A face is embedded where it is; without one, where the original's was (a face that no
        // tracker finds is still judged). An obscured region is not, unless its features can be
        // read: the recognizer's answer on a flat patch means nothing (a flat fill measures 0.67
        // from the Obama clips' speaker).
        let at = face.as_ref().map_or(&fa.points, |(p, _)| p);
        let output_embedding = match (seen, face.as_ref().and_then(|(_, e)| *e)) {
            (Seen::Obscured, _) => None,
            (_, Some(e)) => Some(e),
            (_, None) => self.recognizer.embed_frame(out, self.color, at, None)?,
        };
        tracing::debug!(
            frame,
            id = fa.id,
            ?measures,
            ?seen,
            readable_error = face
                .as_ref()
                .and_then(|(p, _)| readable_error(&fa.points, p)),
            "audit: face judged"
        );
        Ok(FaceFrame {
            frame,
            time,
            id: fa.id,
            original: fa.points,
            output: face.map(|(p, _)| p),
            original_embedding: fa.embedding,
            output_embedding,
            measures,
            seen,
        })
    }
}
