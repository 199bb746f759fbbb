//! The whole-frame search beside a landmark file ([`Undescribed`]): the faces that the file does
//! not describe, found as on the tracked path, followed by their box and obscured (README, "Faces
//! a landmark file does not describe are searched for").

use std::collections::{BTreeMap, VecDeque};

use crate::geometry::BBox;
use crate::landmarks::{FaceLandmarks, FrameLandmarks, LandmarkTrack};
use crate::track::MultiTracker;

use super::Frame;

/// The whole-frame search beside a landmark file: the faces that the file does not describe (a
/// second person, a face the file's tracker missed) are found as on the tracked path (the
/// multi-face tracker's search, in the background, every `detect_every` frames), followed by their
/// box, and obscured. They take the ids after the file's, in order, and no target.
pub(crate) struct Undescribed {
    tracker: Box<MultiTracker>,
    pub(super) base: i64,
    /// The ids given: by the tracker's id of the face, while the tracker follows it.
    ids: BTreeMap<i64, i64>,
    next: i64,
    /// The tracker's ids that were undescribed in the last frame, with their region (and the
    /// map of the frame before, kept for its allocation).
    last: BTreeMap<i64, BBox>,
    now: BTreeMap<i64, BBox>,
    /// The file's faces (id, box) of the last `depth` frames (this frame's first), since the last
    /// cut: a search is judged in the frame it looked at, at most the tracker's lag back.
    history: VecDeque<Vec<(i64, BBox)>>,
    depth: usize,
    /// The file's face that described each face the tracker follows where its last search found
    /// it, if one did.
    described: BTreeMap<i64, Option<i64>>,
    /// Undescribed faces that the search stopped finding while they were inside the frame.
    pub(crate) dropped: u64,
}

impl Undescribed {
    /// `tracker` searches beside the landmark file `track` (its drops are warned about here, for
    /// the undescribed faces only: `warn_dropped` should be off).
    pub(crate) fn new(tracker: MultiTracker, track: &LandmarkTrack) -> Undescribed {
        let top = track.faces.iter().map(|f| f.id).max().unwrap_or(-1);
        // The search is taken at most `max_lag` frames after the frame it looked at (offline, where
        // this runs; without a bound, only the frame it is taken in can be judged).
        let depth = tracker.max_lag().map_or(1, |lag| lag as usize + 1);
        Undescribed {
            tracker: Box::new(tracker),
            base: top.saturating_add(1),
            ids: BTreeMap::new(),
            next: top.saturating_add(1),
            last: BTreeMap::new(),
            now: BTreeMap::new(),
            history: VecDeque::with_capacity(depth),
            depth,
            described: BTreeMap::new(),
            dropped: 0,
        }
    }

    pub(crate) fn stats(&self) -> crate::track::multi::MultiStats {
        let mut s = self.tracker.stats();
        s.dropped = self.dropped;
        s
    }

    /// Adds to the file's `faces` of frame `f` those the search follows that none of them
    /// describes: not at the same place as a file's face (within a margin: [`BBox::same_face`])
    /// in this frame, nor in the frame where the search last found it, as a face that the file
    /// still has (a search is taken a few frames after the frame it looked at; a face moving
    /// meanwhile is no longer where it was).
    pub(super) fn add(&mut self, f: &Frame, faces: &mut Vec<FaceLandmarks>) {
        if f.cut {
            self.tracker.cut();
            self.history.clear();
        }
        // The file's faces are the first `n`.
        let n = faces.len();
        let mut boxes = if self.history.len() >= self.depth {
            self.history.pop_back().unwrap_or_default()
        } else {
            Vec::new()
        };
        boxes.clear();
        boxes.extend(faces.iter().filter_map(|d| Some((d.id, d.region?))));
        self.history.push_front(boxes);
        let found = self.tracker.track(&f.image, f.time, &|_| false, 0);
        let followed = |id: &i64| found.iter().any(|o| o.id == *id);
        for s in self
            .tracker
            .sightings()
            .iter()
            .chain(self.tracker.started())
        {
            let then = self.history.get(s.frames_ago as usize);
            let by = then.and_then(|b| b.iter().find(|d| d.1.same_face(&s.rect)).map(|d| d.0));
            self.described.insert(s.id, by);
        }
        self.described.retain(|id, _| followed(id));
        let mut now = std::mem::take(&mut self.now);
        now.clear();
        for o in &found {
            let Some(r) = o.region.filter(BBox::is_finite) else {
                continue;
            };
            // Described where it was found, by a face the file still has.
            let by = self.described.get(&o.id).copied().flatten();
            if by.is_some_and(|id| faces[..n].iter().any(|d| d.id == id))
                || faces[..n]
                    .iter()
                    .filter_map(|d| d.region)
                    .any(|d| d.same_face(&r))
            {
                continue;
            }
            now.insert(o.id, r);
            let next = &mut self.next;
            let id = *self.ids.entry(o.id).or_insert_with(|| {
                *next = next.saturating_add(1);
                *next - 1
            });
            faces.push(FaceLandmarks {
                id,
                landmarks: FrameLandmarks::Missing,
                region: Some(r),
            });
        }
        let (w, h) = (f.image.width, f.image.height);
        for (id, r) in &self.last {
            if !followed(id) && r.clipped(w, h).is_some() {
                self.dropped += 1;
                tracing::warn!(
                    "frame {}: a face that the landmark file does not describe was dropped: no face \
                     search found it for a while; if it is still there, it is written as it is until a \
                     search finds it again (lower --min-face or --detect-every, or check the output \
                     with `fat audit`)",
                    f.index + 1
                );
            }
        }
        self.ids.retain(|id, _| followed(id));
        self.now = std::mem::replace(&mut self.last, now);
    }
}
