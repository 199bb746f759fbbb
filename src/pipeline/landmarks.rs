//! The landmark stage: which faces a frame has, where they are, and the privacy decision for each
//! (see docs/ARCHITECTURE.md, 'Privacy fails closed').
//!
//! A landmark source ([`Source`]: a file, the built-in multi-face tracker, or a live feed) says what
//! it knows of each face in a frame ([`Observed`]). [`LandmarkWork`] keeps one privacy [`Gate`] per
//! face id, hands out targets in order of first appearance (a face keeps its target while it is
//! followed; faces beyond the targets have none and are obscured), forgets faces that have been gone
//! for a while, and detects shot changes ([`ShotDetector`]), after which every gate and the tracker
//! start afresh. The offline stage keeps a short look-behind buffer of frames, so that a face first
//! seen in frame t is also covered in the frames before it that are still in the buffer.

use std::collections::{BTreeMap, BTreeSet, VecDeque};

use crate::frame::Yuv420;
use crate::geometry::{BBox, Mesh};
use crate::landmarks::{FaceLandmarks, FrameLandmarks, LandmarkTrack};
use crate::privacy::{Cover, Decision, Gate, GateConfig, Rejection};
use crate::track::{MultiTracker, ShotDetector};
use crate::Point;

use super::undescribed::Undescribed;
use super::Frame;

/// What a landmark source knows of one frame.
#[derive(Debug, Clone, Default)]
pub struct Observed {
    /// The faces it saw (usable or not).
    pub faces: Vec<FaceLandmarks>,
    /// Whether the source looked at this frame at all. A file without a row for the frame, or a
    /// feed whose row did not come, knows nothing: with no face known yet the whole frame is
    /// obscured. A tracker that found no face did look.
    pub complete: bool,
    /// Faces followed that a face search found, apart from their landmarks: (frame index, face id,
    /// box). A search in the background reports a frame a few frames back.
    pub sightings: Vec<(u64, i64, BBox)>,
    /// Places a face passed through, found when a search saw it far from where it was followed
    /// (`crate::track::multi::MultiTracker::paths`): (frame index, face id, box), to be covered.
    pub paths: Vec<(u64, i64, BBox)>,
}

/// Where the landmarks of each frame come from.
pub(crate) enum Source {
    File {
        track: LandmarkTrack,
        min_confidence: f64,
        /// The search for faces the file does not describe (`None`: the file is trusted to hold
        /// every face).
        undescribed: Option<Box<Undescribed>>,
    },
    Tracker(Box<MultiTracker>),
    /// The tracker's observations of a first pass, replayed (`super::first_pass`).
    Recorded(super::first_pass::Recorded),
}

impl Source {
    /// What the source says of frame `f` (the tracker needs to know which faces want landmarks).
    pub(crate) fn observe(&mut self, f: &Frame, work: &LandmarkWork) -> Observed {
        match self {
            Source::File {
                track,
                min_confidence,
                undescribed,
            } => {
                let mut faces = track.faces_at(f.index, *min_confidence);
                // Whether the file looked at this frame (a face found beside it does not say).
                let complete = !faces.is_empty();
                if let Some(u) = undescribed {
                    u.add(f, &mut faces);
                }
                Observed {
                    complete,
                    faces,
                    ..Observed::default()
                }
            }
            Source::Tracker(t) => {
                if f.cut {
                    t.cut();
                }
                let faces = t.track(
                    &f.image,
                    f.time,
                    &|id| work.wants_landmarks(id),
                    work.free_targets(),
                );
                let at = |s: &[crate::track::multi::Sighting]| {
                    s.iter()
                        .filter(|s| s.frames_ago <= f.index)
                        .map(|s| (f.index - s.frames_ago, s.id, s.rect))
                        .collect()
                };
                Observed {
                    faces,
                    complete: true,
                    sightings: at(t.sightings()),
                    paths: at(t.paths()),
                }
            }
            Source::Recorded(r) => r.take(f.index),
        }
    }

    /// The first face id that takes no target: the faces found beside a landmark file.
    pub(crate) fn untargeted_from(&self) -> i64 {
        match self {
            Source::File {
                undescribed: Some(u),
                ..
            } => u.base,
            _ => i64::MAX,
        }
    }
}

/// Whether a face of `f` is drawn (replaced or held) at the place of `region`.
fn drawn_at(f: &Frame, region: &BBox) -> bool {
    f.faces.iter().any(|s| {
        s.decision
            .shape()
            .and_then(BBox::of)
            .is_some_and(|b| b.same_face(region))
    })
}

/// A face that the stage knows.
struct Known {
    gate: Gate,
    target: Option<usize>,
    /// Consecutive frames in which the source said nothing of it.
    absent: u32,
    /// Which appearance of its id this is (see [`super::choose::Appearance`]).
    appearance: u32,
}

/// The per-face privacy decisions and target assignment (see the module docs).
pub(crate) struct LandmarkWork {
    config: GateConfig,
    /// The mesh and a frontal reference shape on it, for the gates' flip test.
    mesh: (Mesh, Vec<Point>),
    faces: BTreeMap<i64, Known>,
    free_targets: BTreeSet<usize>,
    /// A face the source has said nothing of for this many frames is forgotten (its target freed).
    forget_after: u32,
    shots: ShotDetector,
    /// Ids first seen in the last frame decided, with their region.
    new_faces: Vec<(i64, Option<BBox>)>,
    /// The source's sightings of the last frame decided (`Observed::sightings`).
    sightings: Vec<(u64, i64, BBox)>,
    /// The source's paths of the last frame decided (`Observed::paths`).
    paths: Vec<(u64, i64, BBox)>,
    /// Chooses the built-in target of a new face; without it, faces take the free targets in
    /// order.
    chooser: Option<super::choose::Chooser>,
    /// How many times each face id has been new (see [`super::choose::Appearance`]).
    appearances: BTreeMap<i64, u32>,
    /// Faces with this id and above take no target, and are forgotten as soon as the source says
    /// nothing of them (faces found beside a landmark file: [`Source::untargeted_from`]).
    untargeted_from: i64,
}

impl LandmarkWork {
    /// `targets` targets to hand out; a face the source says nothing of for `forget_after` frames
    /// is forgotten.
    pub(crate) fn new(
        config: GateConfig,
        mesh: (Mesh, Vec<Point>),
        targets: usize,
        forget_after: u32,
    ) -> LandmarkWork {
        LandmarkWork {
            config,
            mesh,
            faces: BTreeMap::new(),
            free_targets: (0..targets).collect(),
            forget_after: forget_after.max(1),
            shots: ShotDetector::default(),
            new_faces: Vec::new(),
            sightings: Vec::new(),
            paths: Vec::new(),
            chooser: None,
            appearances: BTreeMap::new(),
            untargeted_from: i64::MAX,
        }
    }

    /// Whether face `id` is one found beside a landmark file (no target).
    pub(crate) fn is_untargeted(&self, id: i64) -> bool {
        id >= self.untargeted_from
    }

    /// Gives faces with ids from `id` up no target (see [`Source::untargeted_from`]).
    pub(crate) fn untargeted_from(mut self, id: i64) -> LandmarkWork {
        self.untargeted_from = id;
        self
    }

    /// The identities the chooser gathered (a first pass's, see [`super::choose`]).
    pub(crate) fn identities(&self) -> super::choose::Identities {
        self.chooser
            .as_ref()
            .map(|c| c.identities())
            .unwrap_or_default()
    }

    /// Hands out the targets with `chooser` (built-in targets) instead of in order.
    pub(crate) fn with_chooser(mut self, chooser: Option<super::choose::Chooser>) -> LandmarkWork {
        self.chooser = chooser;
        self
    }

    /// Whether face `id` needs landmarks: it has a target, or would get one if it were new.
    pub(crate) fn wants_landmarks(&self, id: i64) -> bool {
        match self.faces.get(&id) {
            Some(k) => k.target.is_some(),
            None => !self.free_targets.is_empty(),
        }
    }

    /// How many targets are free for faces not seen yet.
    pub(crate) fn free_targets(&self) -> usize {
        self.free_targets.len()
    }

    /// Marks a shot change in `f` (before its landmarks are observed), when there is one.
    pub(crate) fn detect_cut(&mut self, f: &mut Frame) {
        f.cut = self.shots.is_cut(&f.image.y, f.image.width, f.image.height);
        if f.cut {
            for k in self.faces.values_mut() {
                k.gate.cut();
            }
        }
    }

    /// Decides every face of `f` from what the source saw, filling `f.faces`.
    pub(crate) fn decide(&mut self, f: &mut Frame, mut seen: Observed) {
        self.new_faces.clear();
        self.sightings = std::mem::take(&mut seen.sightings);
        self.paths = std::mem::take(&mut seen.paths);
        if f.cut && seen.complete {
            self.forget_unseen(&seen.faces);
        }
        let mut present = BTreeSet::new();
        for obs in seen.faces {
            present.insert(obs.id);
            self.admit(&f.image, &obs);
            let Some(k) = self.faces.get_mut(&obs.id) else {
                continue;
            };
            k.absent = 0;
            let d = k.gate.decide(obs.landmarks, obs.region);
            f.push_face(obs.id, k.target, d);
        }
        self.decide_absent(f, &present);
        let untargeted = self.untargeted_from;
        if !seen.complete && self.faces.keys().all(|&id| id >= untargeted) {
            // The source knows nothing of this frame and no face has been seen: fail closed. (A
            // face whose own place is unknown, `Cover::Frame`, is filled whole by the composite.)
            f.whole_frame = Some(Rejection::Missing);
        }
        self.check_sightings(f);
        self.cover_paths(f);
    }

    /// A new shot that the source looked at: the faces of the last shot that it does not see in
    /// this one (`seen`) are gone, and their targets go to the faces of the new shot.
    fn forget_unseen(&mut self, seen: &[FaceLandmarks]) {
        let ids: BTreeSet<i64> = seen.iter().map(|o| o.id).collect();
        let gone: Vec<i64> = self
            .faces
            .keys()
            .copied()
            .filter(|id| !ids.contains(id))
            .collect();
        for id in gone {
            if let Some(t) = self.faces.remove(&id).and_then(|k| k.target) {
                self.free_targets.insert(t);
            }
        }
    }

    /// Takes face `obs` of frame `image` in: samples its appearance for the chooser, and a face not
    /// known yet gets its gate and a target (from the chooser, or the next free one), if any is free.
    fn admit(&mut self, image: &Yuv420, obs: &FaceLandmarks) {
        let new = !self.faces.contains_key(&obs.id);
        let appearance = match self.faces.get(&obs.id) {
            Some(k) => (obs.id, k.appearance),
            None => {
                let count = self.appearances.entry(obs.id).or_default();
                *count += 1;
                (obs.id, *count - 1)
            }
        };
        let points = match &obs.landmarks {
            FrameLandmarks::Good(p) => Some(p.as_slice()),
            _ => None,
        };
        if let (Some(c), Some(p)) = (&mut self.chooser, points) {
            c.sample(appearance, image, p);
        }
        if !new {
            return;
        }
        let target = match &mut self.chooser {
            _ if obs.id >= self.untargeted_from => None,
            None => self.free_targets.pop_first(),
            Some(c) => {
                let t = c.choose(appearance, image, points, &self.free_targets);
                if let Some(t) = t {
                    self.free_targets.remove(&t);
                }
                t
            }
        };
        let gate = Gate::new(self.config.clone(), Some((&self.mesh.0, &self.mesh.1)));
        self.faces.insert(
            obs.id,
            Known {
                gate,
                target,
                absent: 0,
                appearance: appearance.1,
            },
        );
        self.new_faces.push((obs.id, obs.region));
    }

    /// The faces the source said nothing of (not in `present`): missing, into `f`, until forgotten
    /// (then their targets are free again).
    fn decide_absent(&mut self, f: &mut Frame, present: &BTreeSet<i64>) {
        let mut forgotten = Vec::new();
        for (&id, k) in self
            .faces
            .iter_mut()
            .filter(|(id, _)| !present.contains(id))
        {
            k.absent += 1;
            if k.absent > self.forget_after || id >= self.untargeted_from {
                forgotten.push(id);
                continue;
            }
            let d = k.gate.decide(FrameLandmarks::Missing, None);
            f.push_face(id, k.target, d);
        }
        for id in forgotten {
            if let Some(t) = self.faces.remove(&id).and_then(|k| k.target) {
                self.free_targets.insert(t);
            }
        }
    }

    /// Checks the faces of `f` against the searches that saw them in it: a face whose landmarks
    /// do not lie over its detection is not drawn there but obscured, over its landmarks and over
    /// the detection. (Frames still in the look-behind are checked by [`LookBehind::push`].)
    pub(crate) fn check_sightings(&self, f: &mut Frame) {
        for &(index, id, rect) in &self.sightings {
            if index != f.index || !rect.is_finite() {
                continue;
            }
            for slot in f.faces.iter_mut().filter(|s| s.id == id) {
                let Some(drawn) = slot.decision.shape().and_then(BBox::of) else {
                    continue;
                };
                if crate::privacy::lies_over(&drawn, &rect) {
                    continue;
                }
                tracing::debug!(
                    frame = f.index,
                    id,
                    ?drawn,
                    ?rect,
                    "landmarks not over the face found: obscured"
                );
                slot.obscure_misplaced(vec![
                    super::composite::head(drawn),
                    super::composite::head(rect),
                ]);
            }
        }
    }

    /// Covers, in `f`, the places its faces passed through (`Observed::paths`): a face drawn
    /// elsewhere is obscured there and at the path's box; a face obscured there has the box added;
    /// a face not in `f` is obscured at the box.
    pub(crate) fn cover_paths(&self, f: &mut Frame) {
        for &(index, id, rect) in &self.paths {
            if index != f.index || !rect.is_finite() {
                continue;
            }
            super::paths::cover(f, id, self.target_of(id), rect);
        }
    }

    /// Ids first seen in the last frame decided, with where they were.
    pub(crate) fn new_faces(&self) -> &[(i64, Option<BBox>)] {
        &self.new_faces
    }

    /// The target of a known face.
    pub(crate) fn target_of(&self, id: i64) -> Option<usize> {
        self.faces.get(&id).and_then(|k| k.target)
    }
}

/// The offline look-behind: frames wait here for `depth` frames, so that a face first seen in a frame
/// is also covered in the frames before it (it may have been there, unseen: a detection runs every
/// few frames).
pub(crate) struct LookBehind {
    depth: usize,
    /// The frames waiting, with the number of the shot each belongs to.
    frames: VecDeque<(u64, Box<Frame>)>,
    shot: u64,
}

impl LookBehind {
    pub(crate) fn new(depth: usize) -> LookBehind {
        LookBehind {
            depth,
            frames: VecDeque::with_capacity(depth + 1),
            shot: 0,
        }
    }

    /// Takes a decided frame; covers the faces first seen in it in the frames waiting (of the same
    /// shot); returns the frame that leaves the buffer, if one does.
    pub(crate) fn push(&mut self, f: Box<Frame>, work: &LandmarkWork) -> Option<Box<Frame>> {
        if f.cut {
            self.shot += 1;
        }
        for &(id, region) in work.new_faces() {
            let Some(region) = region.filter(BBox::is_finite) else {
                continue;
            };
            let untargeted = work.is_untargeted(id);
            for (shot, earlier) in self.frames.iter_mut() {
                if *shot != self.shot || earlier.faces.iter().any(|s| s.id == id) {
                    continue;
                }
                // A face found beside a landmark file is new when the file stops describing it
                // (its rows end): where the file's face was drawn at its place, it was covered.
                if untargeted && drawn_at(earlier, &region) {
                    continue;
                }
                let cover = Cover::Boxes(vec![region.grown(2.2)]);
                earlier.push_face(
                    id,
                    work.target_of(id),
                    Decision::Obscure(cover, Rejection::Missing),
                );
            }
        }
        for (_, earlier) in self.frames.iter_mut() {
            work.check_sightings(earlier);
            work.cover_paths(earlier);
        }
        self.frames.push_back((self.shot, f));
        if self.frames.len() > self.depth {
            self.frames.pop_front().map(|(_, f)| f)
        } else {
            None
        }
    }

    /// The frames left, in order (end of stream).
    pub(crate) fn drain(&mut self) -> impl Iterator<Item = Box<Frame>> + '_ {
        self.frames.drain(..).map(|(_, f)| f)
    }
}
