//! The frame on its way through the pipeline, and the faces it carries.
//!
//! A frame holds a list of faces ([`FaceSlot`]): every face that the landmark stage knows in that
//! frame, each with its stable id, its target (or none: it is obscured), the privacy decision, and
//! what the later stages made of it. Buffers are reused: a frame's shell, its faces' geometry and
//! appearance buffers go back to the decoder on the recycle channel.

use crate::animate::Animated;
use crate::appearance::template::GrayF32;
use crate::frame::Yuv420;
use crate::geometry::BBox;
use crate::privacy::{Cover, Decision, Rejection};
use crate::video::Passthrough;

use super::stats::Timings;

/// How a face was handled in a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaceStatus {
    /// Drawn as its target from this frame's landmarks.
    Replaced,
    /// Drawn as its target from the last good landmarks.
    Held,
    /// Obscured (no target, or it could not be drawn).
    Obscured,
}

impl FaceStatus {
    pub fn name(self) -> &'static str {
        match self {
            FaceStatus::Replaced => "replaced",
            FaceStatus::Held => "held",
            FaceStatus::Obscured => "obscured",
        }
    }
}

/// One face in one frame.
#[derive(Debug, Clone)]
pub struct FaceSlot {
    /// Stable over the video: the landmark file's `face_id`, or the tracker's.
    pub id: i64,
    /// The index of its target (`None`: no target; the face is obscured).
    pub target: Option<usize>,
    pub decision: Decision,
    pub status: FaceStatus,
    pub animated: Animated,
    pub delta: GrayF32,
    pub has_delta: bool,
    /// What the composite stage changed for this face (frame pixels, inside the frame).
    pub touched: Vec<BBox>,
}

impl FaceSlot {
    /// Its landmarks are not where the face is: not drawn, but obscured over `boxes`.
    pub(crate) fn obscure_misplaced(&mut self, boxes: Vec<BBox>) {
        self.decision = Decision::Obscure(Cover::Boxes(boxes), Rejection::Misplaced);
        self.status = FaceStatus::Obscured;
    }

    fn blank() -> FaceSlot {
        FaceSlot {
            id: 0,
            target: None,
            decision: Decision::Obscure(Cover::Frame, Rejection::Missing),
            status: FaceStatus::Obscured,
            animated: Animated::default(),
            delta: GrayF32 {
                width: 0,
                height: 0,
                data: Vec::new(),
            },
            has_delta: false,
            touched: Vec::new(),
        }
    }

    /// Why this face's own landmarks were not used in this frame, if they were not.
    pub fn rejection(&self) -> Option<Rejection> {
        // A face that could not be drawn says why in its decision, which the later stages replace.
        self.decision.rejection()
    }
}

/// A frame on its way through the pipeline.
pub struct Frame {
    pub index: u64,
    /// Presentation timestamp in the input stream's time base.
    pub pts: Option<i64>,
    /// Seconds from the first frame (for trackers' filters and live landmark joining).
    pub time: f64,
    pub image: Yuv420,
    pub passthrough: Vec<Passthrough>,
    /// A copy of the input image, kept only for the frames of the side-by-side sheet (and the live
    /// window).
    pub original: Option<Yuv420>,
    /// The faces of this frame.
    pub faces: Vec<FaceSlot>,
    /// Slots kept for reuse (their buffers), not faces of this frame.
    spare: Vec<FaceSlot>,
    /// The whole frame is obscured (a landmark source that knows nothing of this frame and no face
    /// seen yet, or a face whose place is unknown): why.
    pub whole_frame: Option<Rejection>,
    /// A shot change was detected at this frame.
    pub cut: bool,
    /// Faces that the verifier found in the composited frame, not drawn by fat, and obscured.
    pub caught: Vec<BBox>,
    pub timings: Timings,
}

impl Frame {
    /// A frame for a decoded image, in a recycled shell when there is one (its buffers are reused).
    pub(crate) fn reuse(
        shell: Option<Box<Frame>>,
        decoded: crate::video::DecodedFrame,
        original: Option<Yuv420>,
    ) -> Box<Frame> {
        match shell {
            Some(mut f) => {
                f.index = decoded.index;
                f.pts = decoded.pts;
                f.time = 0.0;
                f.image = decoded.image;
                f.passthrough = decoded.passthrough;
                f.original = original;
                let faces = std::mem::take(&mut f.faces);
                f.spare.extend(faces);
                f.whole_frame = None;
                f.cut = false;
                f.caught.clear();
                f.timings = Timings::default();
                f
            }
            None => Box::new(Frame {
                index: decoded.index,
                pts: decoded.pts,
                time: 0.0,
                image: decoded.image,
                passthrough: decoded.passthrough,
                original,
                faces: Vec::new(),
                spare: Vec::new(),
                whole_frame: None,
                cut: false,
                caught: Vec::new(),
                timings: Timings::default(),
            }),
        }
    }

    /// Adds a face (in a reused slot when there is one).
    pub fn push_face(&mut self, id: i64, target: Option<usize>, decision: Decision) {
        let mut slot = self.spare.pop().unwrap_or_else(FaceSlot::blank);
        slot.id = id;
        slot.target = target;
        slot.status = match decision {
            Decision::Replace(_) if target.is_some() => FaceStatus::Replaced,
            Decision::Hold(..) if target.is_some() => FaceStatus::Held,
            _ => FaceStatus::Obscured,
        };
        slot.decision = decision;
        slot.has_delta = false;
        slot.touched.clear();
        self.faces.push(slot);
    }

    /// The frame's status: obscured when any face (or the whole frame) is, else held when any face
    /// is, else replaced; `None` for a frame without faces.
    pub fn status(&self) -> Option<FaceStatus> {
        if self.whole_frame.is_some() || !self.caught.is_empty() {
            return Some(FaceStatus::Obscured);
        }
        self.faces.iter().map(|s| s.status).max_by_key(|s| match s {
            FaceStatus::Replaced => 0,
            FaceStatus::Held => 1,
            FaceStatus::Obscured => 2,
        })
    }

    /// Takes the image out (for the encoder, or for reuse by the decoder), leaving an empty one.
    pub(crate) fn take_image(&mut self) -> Yuv420 {
        std::mem::replace(
            &mut self.image,
            Yuv420 {
                width: 0,
                height: 0,
                y: vec![],
                u: vec![],
                v: vec![],
            },
        )
    }
}
