//! Every face of a video, each with a stable id: the built-in landmark source when no landmark file
//! is given (see docs/ARCHITECTURE.md, 'Privacy fails closed': every face, not the main one).
//!
//! A whole-frame [`FaceFinder`] searches every [`MultiTrackerConfig::detect_every`] frames (and on
//! the first frame and after a shot change). A detection that is not a face already followed starts
//! a new face with the next id. Faces whose landmarks are wanted (the ones with a target) are followed
//! frame by frame by their own [`Tracker`] (shape predictor and crop check, no search of its own);
//! the others are followed by their detection box alone, which is all that obscuring them needs, and
//! is much cheaper. A face that no search finds for [`MultiTrackerConfig::forget_after`] frames is
//! dropped. After a cut the faces found first take the ids of the faces of the previous shot, in
//! order, so that a face keeps its target across cuts of the same scene.
//!
//! Each frame gives one [`FaceLandmarks`] per face followed: its landmarks (or why there are none)
//! and its region, where the face is as far as the tracker knows, which the privacy gate covers when
//! the landmarks are not usable.

use std::sync::Arc;

use super::{ShapeModel, Tracker, TrackerConfig};
use crate::detect::{DetectError, FaceBox, FaceFinder};
use crate::frame::Yuv420;
use crate::geometry::BBox;
use crate::landmarks::{to_paper66, FaceLandmarks, FrameLandmarks};

/// The multi-face tracker's settings.
#[derive(Debug, Clone)]
pub struct MultiTrackerConfig {
    /// The per-face tracker's settings (its `redetect_every` and `face` are not used: the
    /// whole-frame search is this tracker's).
    pub tracker: TrackerConfig,
    /// Search the whole frame every this many frames (1 = every frame).
    pub detect_every: u32,
    /// Drop a face that no search has found for this many frames.
    pub forget_after: u32,
    /// Search on a thread of its own: the frames do not wait for a search, whose faces arrive a few
    /// frames later (faces found are matched to the faces followed then).
    pub background: bool,
    /// With `background`, offline: the search of frame k is taken at frame k + `max_lag` (the frame
    /// waits for it if need be), and every frame due is searched (waiting for the search running),
    /// so the frames searched and the frames their faces arrive in do not depend on the machine's
    /// load; the look-behind must cover `detect_every + max_lag` frames. `None` live: a frame never
    /// waits for the search, whose faces arrive when it finishes.
    pub max_lag: Option<u32>,
    /// Warn about each face dropped while still inside the frame (off where the caller judges
    /// which drops matter: the search beside a landmark file).
    pub warn_dropped: bool,
}

impl Default for MultiTrackerConfig {
    fn default() -> Self {
        MultiTrackerConfig {
            tracker: TrackerConfig::default(),
            detect_every: 5,
            forget_after: 30,
            background: false,
            max_lag: None,
            warn_dropped: true,
        }
    }
}

/// One face followed.
struct Followed {
    id: i64,
    /// The last box a search gave, and the frame of that search.
    found: BBox,
    found_at: u64,
    /// The frame that search looked at (a search in the background reports a few frames late).
    seen_at: u64,
    /// Its velocity between its last two sightings, pixels a frame (zero for a face that keeps
    /// still, or seen once): `super::motion`.
    velocity: super::motion::Velocity,
    /// The per-face tracker, for faces whose landmarks are wanted.
    tracker: Option<Tracker>,
    /// This frame's region (updated every frame).
    region: BBox,
    /// Its tracker gave confident landmarks in this frame: the face is still there, whatever the
    /// searches say (a face smaller than the search's smallest, or turned past it).
    confident: bool,
}

/// A face followed that a whole-frame search found: where, and in which frame (counted back from the
/// frame just tracked: a search in the background reports a few frames late).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sighting {
    pub id: i64,
    pub rect: BBox,
    pub frames_ago: u64,
}

/// The whole-frame search: on the caller's thread, or on its own.
enum Finder {
    Here(Box<dyn FaceFinder>),
    Background(super::background::Background),
}

/// Counters of the multi-face tracker.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct MultiStats {
    /// Frames tracked.
    pub frames: u64,
    /// Whole-frame searches.
    pub searches: u64,
    /// Faces started (ids handed out).
    pub faces: u64,
    /// Frames where a face with a tracker had no landmarks.
    pub no_landmarks: u64,
    /// Faces dropped because no search found them for `forget_after` frames while their own
    /// landmarks were not confident (or they had no tracker). Each is warned about: if the face was
    /// still there, its later frames are written as they are until a search finds it again.
    pub dropped: u64,
    /// Faces found far from where they were followed, taken for the same face moving fast, whose
    /// path was covered (`super::motion`).
    pub linked: u64,
}

/// Follows every face of a video (see the module docs).
pub struct MultiTracker {
    config: MultiTrackerConfig,
    model: Arc<ShapeModel>,
    finder: Finder,
    faces: Vec<Followed>,
    next_id: i64,
    /// Ids of the faces before a cut, for the faces found after it.
    reuse: Vec<i64>,
    frame: u64,
    search_now: bool,
    /// The next frame is the first of a shot.
    after_cut: bool,
    stats: MultiStats,
    per_face: super::TrackStats,
    /// The faces followed that the search reported in the last frame tracked.
    sightings: Vec<Sighting>,
    /// Where faces linked in the last frame tracked passed (`super::motion::path_covers`).
    paths: Vec<Sighting>,
    /// The faces that the last frame tracked started, where the search found them.
    started: Vec<Sighting>,
}

impl MultiTracker {
    /// A tracker with `finder` as its whole-frame search.
    pub fn new(
        config: MultiTrackerConfig,
        finder: Box<dyn FaceFinder>,
    ) -> Result<MultiTracker, super::TrackError> {
        config.tracker.validate()?;
        if config.detect_every == 0 || config.forget_after == 0 {
            return Err(super::TrackError::Config(format!(
                "invalid detect_every {} / forget_after {} (expected >= 1)",
                config.detect_every, config.forget_after
            )));
        }
        let model = ShapeModel::shared(&config.tracker.model)?;
        let finder = if config.background {
            Finder::Background(super::background::Background::new(finder))
        } else {
            Finder::Here(finder)
        };
        Ok(MultiTracker {
            config,
            model,
            finder,
            faces: Vec::new(),
            next_id: 0,
            reuse: Vec::new(),
            frame: 0,
            search_now: true,
            after_cut: true,
            stats: MultiStats::default(),
            per_face: super::TrackStats::default(),
            sightings: Vec::new(),
            started: Vec::new(),
            paths: Vec::new(),
        })
    }

    pub fn stats(&self) -> MultiStats {
        self.stats
    }

    /// The faces already followed that the search reported in the last frame tracked, with the
    /// frame it searched: independent evidence of where each face is, which its landmarks must agree
    /// with (`crate::privacy::lies_over`).
    pub fn sightings(&self) -> &[Sighting] {
        &self.sightings
    }

    /// The faces that the last frame tracked started, with the detection that started each and the
    /// frame it was found in.
    pub fn started(&self) -> &[Sighting] {
        &self.started
    }

    /// The places that the faces linked in the last frame tracked (found far from where they were
    /// followed: `super::motion`) passed through, a box for each frame back to a search's interval
    /// before their last sighting: to be covered in those frames.
    pub fn paths(&self) -> &[Sighting] {
        &self.paths
    }

    /// How many frames late a search is taken, at most (offline, `max_lag`; live, unbounded).
    pub fn max_lag(&self) -> Option<u32> {
        self.config.max_lag
    }

    /// The per-face trackers' counters, summed (trackers of faces dropped included).
    pub fn tracker_stats(&self) -> super::TrackStats {
        let mut s = self.per_face;
        for f in &self.faces {
            if let Some(t) = &f.tracker {
                add_stats(&mut s, &t.stats());
            }
        }
        s
    }

    /// A shot change: every face is forgotten (their ids wait for the faces of the new shot) and the
    /// next frame is searched.
    pub fn cut(&mut self) {
        self.after_cut = true;
        self.reuse = self.faces.iter().map(|f| f.id).collect();
        for f in self.faces.drain(..) {
            if let Some(t) = &f.tracker {
                add_stats(&mut self.per_face, &t.stats());
            }
        }
        self.search_now = true;
    }

    /// Whether the next frame will be searched.
    fn searches_next(&self) -> bool {
        self.search_now || self.frame.is_multiple_of(self.config.detect_every as u64)
    }

    /// One frame (in display order; `t` its time in seconds). `wants_landmarks(id)` says which faces
    /// followed need landmarks (the others are followed by their box); of the faces new in this
    /// frame, the first `new_with_landmarks` (largest first) get them.
    pub fn track(
        &mut self,
        img: &Yuv420,
        t: f64,
        wants_landmarks: &dyn Fn(i64) -> bool,
        new_with_landmarks: usize,
    ) -> Vec<FaceLandmarks> {
        let search = self.searches_next();
        self.frame += 1;
        self.search_now = false;
        self.sightings.clear();
        self.paths.clear();
        self.started.clear();
        let found = self.search(img, search);
        self.stats.frames += 1;
        let frame = self.frame;
        let mut out = Vec::with_capacity(self.faces.len() + 1);
        self.follow_known(img, t, wants_landmarks, &mut out);
        let Some((found, searched_at)) = found else {
            return out;
        };
        tracing::debug!(frame, ?found, "multi-face tracker: search");
        let new_faces = self.match_found(&found, searched_at, (img.width, img.height));
        self.forget_lost(img.width, img.height);
        self.start_new(
            img,
            t,
            (new_faces, searched_at),
            new_with_landmarks,
            &mut out,
        );
        out
    }

    /// This frame's whole-frame search, when one is due (`search`) or, in the background, when one
    /// has finished: the faces found and the frame searched. A search that fails is warned about,
    /// finds no face, and is tried again next frame.
    fn search(&mut self, img: &Yuv420, search: bool) -> Option<(Vec<FaceBox>, u64)> {
        let done = match &mut self.finder {
            Finder::Here(finder) => search.then(|| {
                self.stats.searches += 1;
                (self.frame, finder.find(img))
            }),
            Finder::Background(_) => self.search_background(img, search),
        };
        match done? {
            (k, Ok(f)) => Some((f, k)),
            (k, Err(e)) => {
                tracing::warn!("frame {}: {e}; searched again next frame", self.frame);
                self.search_now = true;
                Some((Vec::new(), k))
            }
        }
    }

    /// The background search's side of [`MultiTracker::search`]: submits this frame when a search is
    /// due, and takes the search that has finished, if any (waiting for it on the first frame of a
    /// shot). With `max_lag` (offline) the search keeps step with the frames, whatever the machine's
    /// load: every frame due is searched (it waits for the search running), and a search of frame k
    /// is taken at frame k + `max_lag` exactly (waiting for it), never sooner; live, a due search
    /// that finds one running is made on the next frame, and a search is taken when it finishes.
    fn search_background(
        &mut self,
        img: &Yuv420,
        search: bool,
    ) -> Option<(u64, Result<Vec<FaceBox>, DetectError>)> {
        let Finder::Background(bg) = &mut self.finder else {
            return None;
        };
        // The first frame of a shot waits for its search: no face is shown before it.
        let first = std::mem::take(&mut self.after_cut);
        let lockstep = self.config.max_lag;
        let due = match (bg.running(), lockstep) {
            (Some(k), Some(lag)) => self.frame - k >= lag as u64 || search,
            _ => false,
        };
        let mut done = if first || due {
            bg.wait()
        } else if lockstep.is_some() {
            None
        } else {
            bg.poll()
        };
        if first && bg.submit(self.frame, img) {
            self.stats.searches += 1;
            done = bg.wait();
        }
        if search && !first {
            if bg.submit(self.frame, img) {
                self.stats.searches += 1;
            } else {
                // A search is still running (live): this frame's is taken by the next one.
                self.search_now = true;
            }
        }
        done
    }

    /// The faces already followed, into `out`: by their own tracker when their landmarks are wanted
    /// (`wants_landmarks`), else by their last search box, grown for the motion since.
    fn follow_known(
        &mut self,
        img: &Yuv420,
        t: f64,
        wants_landmarks: &dyn Fn(i64) -> bool,
        out: &mut Vec<FaceLandmarks>,
    ) {
        let frame = self.frame;
        let horizon = 2 * self.config.detect_every as u64;
        for f in &mut self.faces {
            let since = (frame - f.found_at) as f64;
            // Where it may be now: from its sighting to where its velocity takes it.
            let swept =
                super::motion::swept(&f.found, f.velocity, (frame - f.seen_at).min(horizon));
            let wanted = wants_landmarks(f.id);
            if wanted && f.tracker.is_none() {
                f.tracker =
                    Tracker::with_model(self.config.tracker.clone(), self.model.clone()).ok();
            }
            let landmarks = match &mut f.tracker {
                Some(tr) if wanted => {
                    let seed = tr.face_box().is_none().then_some(swept);
                    let r = tr.follow(&img.y, img.width, img.height, t, seed);
                    f.confident = false;
                    match r.points68.as_deref().and_then(to_paper66) {
                        Some(p) => {
                            if let Some(b) = BBox::of(&p) {
                                f.region = b;
                            }
                            f.confident = true;
                            FrameLandmarks::Good(p)
                        }
                        None => {
                            self.stats.no_landmarks += 1;
                            f.region = r
                                .face_box
                                .map_or(swept, |b| {
                                    if f.velocity == [0.0; 2] {
                                        b
                                    } else {
                                        b.union(&swept)
                                    }
                                })
                                .grown(1.0 + (0.1 * since).min(0.5));
                            FrameLandmarks::LowConfidence(r.confidence)
                        }
                    }
                }
                _ => {
                    // Followed by its box alone: grown for the motion since the search, up to 1.5x.
                    f.confident = false;
                    f.region = swept.grown(1.0 + (0.1 * since).min(0.5));
                    FrameLandmarks::Missing
                }
            };
            out.push(FaceLandmarks {
                id: f.id,
                landmarks,
                region: Some(f.region),
            });
        }
    }

    /// Matches the search's faces (of frame `searched_at`) to the faces followed, each to the one
    /// it overlaps most, recording the sightings; a face that matches none may be a followed face
    /// that moved fast (`link_moved`); the others are new, returned. `size`: the frame's.
    fn match_found(
        &mut self,
        found: &[FaceBox],
        searched_at: u64,
        size: (usize, usize),
    ) -> Vec<FaceBox> {
        let mut taken = vec![false; self.faces.len()];
        let mut unmatched = Vec::new();
        for d in found {
            let best = (0..self.faces.len())
                .filter(|&i| !taken[i])
                .filter(|&i| self.faces[i].region.same_face(&d.rect))
                .max_by(|&a, &b| {
                    let o = |i: usize| self.faces[i].region.intersection_area(&d.rect);
                    o(a).total_cmp(&o(b))
                });
            match best {
                Some(i) => {
                    taken[i] = true;
                    let f = &mut self.faces[i];
                    if f.velocity != [0.0; 2] {
                        f.velocity =
                            super::motion::updated(&f.found, f.seen_at, &d.rect, searched_at);
                    }
                    self.sight(i, d.rect, searched_at);
                }
                None => unmatched.push(*d),
            }
        }
        unmatched
            .into_iter()
            .filter(|d| !self.link_moved(d, searched_at, &mut taken, size))
            .collect()
    }

    /// Face `i` was found at `rect` by the search of frame `searched_at`.
    fn sight(&mut self, i: usize, rect: BBox, searched_at: u64) {
        let frame = self.frame;
        let f = &mut self.faces[i];
        f.found = rect;
        f.found_at = frame;
        f.seen_at = searched_at;
        self.sightings.push(Sighting {
            id: f.id,
            rect,
            frames_ago: frame.saturating_sub(searched_at),
        });
    }

    /// Links a face found (`d`, by the search of frame `searched_at`) that matches no face followed
    /// to the nearest followed face that this search did not find (not `taken`), whose landmarks
    /// are not confident, and that can have moved there (`super::motion::link`): that face is seen
    /// there, with the velocity of the move, and its path is covered (`paths`). False when no face
    /// can be linked (`d` is a new face).
    fn link_moved(
        &mut self,
        d: &FaceBox,
        searched_at: u64,
        taken: &mut [bool],
        size: (usize, usize),
    ) -> bool {
        let nearest = (0..self.faces.len())
            .filter(|&i| !taken[i] && !self.faces[i].confident)
            .filter_map(|i| {
                let f = &self.faces[i];
                let v = super::motion::link(&f.found, f.seen_at, &d.rect, searched_at)?;
                let dist = v[0].hypot(v[1]) * (searched_at - f.seen_at) as f64;
                Some((i, v, dist))
            })
            .min_by(|a, b| a.2.total_cmp(&b.2));
        let Some((i, v, _)) = nearest else {
            return false;
        };
        taken[i] = true;
        self.stats.linked += 1;
        let frame = self.frame;
        let f = &self.faces[i];
        tracing::debug!(frame, id = f.id, from = ?f.found, to = ?d.rect, "face linked: moved fast");
        let covers = super::motion::path_covers(
            (&f.found, f.seen_at),
            (&d.rect, searched_at),
            self.config.detect_every as u64,
            frame,
            size,
        );
        let id = f.id;
        self.paths
            .extend(covers.into_iter().map(|(k, rect)| Sighting {
                id,
                rect,
                frames_ago: frame - k,
            }));
        self.faces[i].velocity = v;
        self.sight(i, d.rect, searched_at);
        true
    }

    /// Drops faces that no search has found for long, unless their own landmarks are still
    /// confident: a face being tracked is not dropped because the search cannot see it (smaller
    /// than its smallest face, or turned further than it goes). `w`, `h`: the frame's size.
    fn forget_lost(&mut self, w: usize, h: usize) {
        let frame = self.frame;
        let forget = self.config.forget_after as u64;
        let per_face = &mut self.per_face;
        let dropped = &mut self.stats.dropped;
        let warn = self.config.warn_dropped;
        self.faces.retain(|f| {
            let keep = frame - f.found_at < forget || f.confident;
            if !keep {
                if let Some(t) = &f.tracker {
                    add_stats(per_face, &t.stats());
                }
                // A face whose region has left the frame is gone; one still inside may still be
                // there, and is written as it is until a search finds it again.
                if f.region.clipped(w, h).is_some() {
                    *dropped += 1;
                }
                if f.region.clipped(w, h).is_some() && warn {
                    tracing::warn!(
                        "frame {frame}: face {} dropped: no face search found it for {forget} frames \
                         and its landmarks were not confident; if it is still there, it is written \
                         as it is until a search finds it again (lower --min-face or \
                         --detect-every, or check the output with `fat audit`)",
                        f.id
                    );
                }
            }
            keep
        });
    }

    /// Starts following the faces new in this frame, into `out`, larger first (after a cut they take
    /// the earlier ids); the first `new_with_landmarks` get a tracker and this frame's landmarks.
    /// `searched_at`: the frame whose search found them.
    fn start_new(
        &mut self,
        img: &Yuv420,
        t: f64,
        (mut new_faces, searched_at): (Vec<FaceBox>, u64),
        new_with_landmarks: usize,
        out: &mut Vec<FaceLandmarks>,
    ) {
        new_faces.sort_by(|a, b| {
            (b.rect.width() * b.rect.height()).total_cmp(&(a.rect.width() * a.rect.height()))
        });
        let mut with_landmarks = new_with_landmarks;
        for d in new_faces {
            let id = self.next_face_id();
            self.stats.faces += 1;
            let wanted = with_landmarks > 0;
            with_landmarks = with_landmarks.saturating_sub(1);
            let (mut f, landmarks) = self.start_one(img, t, id, &d.rect, wanted);
            f.seen_at = searched_at;
            self.started.push(Sighting {
                id,
                rect: d.rect,
                frames_ago: self.frame.saturating_sub(searched_at),
            });
            out.push(FaceLandmarks {
                id,
                landmarks,
                region: Some(f.region),
            });
            self.faces.push(f);
        }
        if self.next_id <= self.reuse.iter().copied().max().unwrap_or(-1) {
            self.next_id = self.reuse.iter().copied().max().unwrap_or(-1) + 1;
        }
        self.reuse.clear();
    }

    /// The id of a new face: the next id of the previous shot's faces after a cut, else a fresh one.
    fn next_face_id(&mut self) -> i64 {
        if self.reuse.is_empty() {
            self.next_id += 1;
            self.next_id - 1
        } else {
            self.reuse.remove(0)
        }
    }

    /// A new face `id` found at `rect`, and its landmarks in this frame: with a tracker of its own
    /// when its landmarks are `wanted` (and the tracker can be made), else followed by its box.
    fn start_one(
        &mut self,
        img: &Yuv420,
        t: f64,
        id: i64,
        rect: &BBox,
        wanted: bool,
    ) -> (Followed, FrameLandmarks) {
        let mut f = Followed {
            id,
            found: *rect,
            found_at: self.frame,
            seen_at: self.frame,
            velocity: [0.0; 2],
            tracker: None,
            region: *rect,
            confident: false,
        };
        let mut landmarks = FrameLandmarks::Missing;
        if wanted {
            if let Ok(mut tr) = Tracker::with_model(self.config.tracker.clone(), self.model.clone())
            {
                let r = tr.follow(&img.y, img.width, img.height, t, Some(*rect));
                if let Some(p) = r.points68.as_deref().and_then(to_paper66) {
                    if let Some(b) = BBox::of(&p) {
                        f.region = b.union(rect);
                    }
                    f.confident = true;
                    landmarks = FrameLandmarks::Good(p);
                } else {
                    self.stats.no_landmarks += 1;
                    landmarks = FrameLandmarks::LowConfidence(r.confidence);
                }
                f.tracker = Some(tr);
            }
        }
        (f, landmarks)
    }
}

fn add_stats(a: &mut super::TrackStats, b: &super::TrackStats) {
    a.frames += b.frames;
    a.no_face += b.no_face;
    a.detections += b.detections;
    a.checks += b.checks;
    a.acquisitions += b.acquisitions;
    a.losses += b.losses;
    a.slid += b.slid;
    a.errors += b.errors;
}

#[cfg(test)]
#[path = "multi_tests.rs"]
mod tests;
