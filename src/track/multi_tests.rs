//! The multi-face tracker against scripted searches: stable ids, boxes between searches, drops
//! and sightings.

use super::*;
use crate::detect::{DetectError, FaceBox, FaceFinder};

/// A finder that returns fixed boxes per call.
struct Scripted(Vec<Vec<BBox>>, usize);

impl FaceFinder for Scripted {
    fn find(&mut self, _img: &Yuv420) -> Result<Vec<FaceBox>, DetectError> {
        let i = self.1.min(self.0.len() - 1);
        self.1 += 1;
        Ok(self.0[i]
            .iter()
            .map(|&rect| FaceBox { rect, score: 1.0 })
            .collect())
    }
    fn min_face(&self, _: usize, _: usize) -> f64 {
        48.0
    }
    fn name(&self) -> &'static str {
        "scripted"
    }
}

fn b(x: f64, y: f64, s: f64) -> BBox {
    BBox {
        x0: x,
        y0: y,
        x1: x + s,
        y1: y + s,
    }
}

fn tracker(script: Vec<Vec<BBox>>, every: u32) -> Option<MultiTracker> {
    let config = MultiTrackerConfig {
        detect_every: every,
        forget_after: 6,
        ..Default::default()
    };
    tracker_with(config, Box::new(Scripted(script, 0)))
}

/// A tracker of `config` searching with `finder`; `None` (after saying so) without dlib's model.
fn tracker_with(config: MultiTrackerConfig, finder: Box<dyn FaceFinder>) -> Option<MultiTracker> {
    if !config.tracker.model.exists() {
        crate::test_env::skip(&format!(
            "skipped: no dlib model at {}",
            config.tracker.model.display()
        ));
        return None;
    }
    Some(MultiTracker::new(config, finder).unwrap())
}

#[test]
fn faces_get_stable_ids_and_boxes_between_searches() {
    let Some(mut mt) = tracker(
        vec![
            vec![b(100.0, 100.0, 60.0), b(400.0, 100.0, 60.0)],
            vec![b(402.0, 101.0, 60.0), b(103.0, 100.0, 60.0)],
        ],
        3,
    ) else {
        return;
    };
    let img = Yuv420::new(640, 360);
    let none = |_: i64| false;
    let f0 = mt.track(&img, 0.0, &none, 0);
    assert_eq!(f0.iter().map(|f| f.id).collect::<Vec<_>>(), vec![0, 1]);
    // Between searches the boxes are kept (grown), ids the same.
    for k in 1..3 {
        let f = mt.track(&img, k as f64 / 30.0, &none, 0);
        assert_eq!(f.len(), 2);
        let r = f[0].region.unwrap();
        assert!(r.width() > 60.0 && r.same_place(&b(100.0, 100.0, 60.0)));
    }
    // The next search lists them in another order: matched by place, not order.
    let f3 = mt.track(&img, 0.1, &none, 0);
    assert_eq!(f3.len(), 2);
    let right = f3.iter().find(|f| f.id == 1).unwrap();
    assert!(right.region.unwrap().x0 > 300.0);
    assert_eq!(mt.stats().faces, 2);
}

#[test]
fn a_face_no_search_finds_is_forgotten_and_after_a_cut_ids_are_reused() {
    let Some(mut mt) = tracker(vec![vec![b(100.0, 100.0, 60.0)], vec![]], 1) else {
        return;
    };
    let img = Yuv420::new(640, 360);
    let none = |_: i64| false;
    assert_eq!(mt.track(&img, 0.0, &none, 0).len(), 1);
    for _ in 0..6 {
        mt.track(&img, 0.0, &none, 0);
    }
    assert!(mt.track(&img, 0.0, &none, 0).is_empty(), "forgotten");
    // A cut with a face followed: the face of the new shot takes its id.
    let Some(mut mt) = tracker(
        vec![vec![b(100.0, 100.0, 60.0)], vec![b(300.0, 50.0, 90.0)]],
        100,
    ) else {
        return;
    };
    assert_eq!(mt.track(&img, 0.0, &none, 0)[0].id, 0);
    mt.cut();
    let after = mt.track(&img, 0.0, &none, 0);
    assert_eq!(after.len(), 1);
    assert_eq!(after[0].id, 0);
    assert!(after[0].region.unwrap().x0 > 250.0);
}
#[test]
fn a_face_tracked_with_confident_landmarks_is_not_dropped_when_the_searches_miss_it() {
    // The sample target's face, found by the first search only (as a face smaller than the
    // search's smallest would be): its own tracker keeps it.
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/samples/target.png");
    let rgb = image::open(path).unwrap().to_rgb8();
    let img = Yuv420::from_rgb(&rgb, crate::frame::ColorSpec::default());
    let pts = crate::landmarks::formats::read_pts(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/samples/target.pts"
    )));
    let face = BBox::of(&pts.unwrap()).unwrap();
    let Some(mut mt) = tracker(vec![vec![face], vec![]], 1) else {
        return;
    };
    let all = |_: i64| true;
    for k in 0..20 {
        let f = mt.track(&img, k as f64 / 30.0, &all, 1);
        assert_eq!(f.len(), 1, "frame {k}: the face is still followed");
        assert!(
            matches!(f[0].landmarks, FrameLandmarks::Good(_)),
            "frame {k}: {:?}",
            f[0].landmarks
        );
    }
    assert_eq!(mt.stats().dropped, 0);
    // A face followed by its box alone is dropped, and counted.
    let Some(mut mt) = tracker(vec![vec![face], vec![]], 1) else {
        return;
    };
    let none = |_: i64| false;
    for k in 0..8 {
        mt.track(&img, k as f64 / 30.0, &none, 0);
    }
    assert_eq!(mt.stats().dropped, 1);
}

#[test]
fn a_search_that_finds_a_followed_face_reports_it_as_a_sighting() {
    let Some(mut mt) = tracker(
        vec![vec![b(100.0, 100.0, 60.0)], vec![b(104.0, 100.0, 60.0)]],
        2,
    ) else {
        return;
    };
    let img = Yuv420::new(640, 360);
    let none = |_: i64| false;
    // The first search starts the face: a new face, not a sighting.
    mt.track(&img, 0.0, &none, 0);
    assert!(mt.sightings().is_empty());
    // No search in this frame: nothing reported.
    mt.track(&img, 0.03, &none, 0);
    assert!(mt.sightings().is_empty());
    // The next search finds it again: reported with its box, for this frame.
    mt.track(&img, 0.07, &none, 0);
    assert_eq!(
        mt.sightings(),
        &[Sighting {
            id: 0,
            rect: b(104.0, 100.0, 60.0),
            frames_ago: 0
        }]
    );
}

/// A scripted finder that takes `delay` per search.
struct Slow(Scripted, std::time::Duration);

impl FaceFinder for Slow {
    fn find(&mut self, img: &Yuv420) -> Result<Vec<FaceBox>, DetectError> {
        std::thread::sleep(self.1);
        self.0.find(img)
    }
    fn min_face(&self, w: usize, h: usize) -> f64 {
        self.0.min_face(w, h)
    }
    fn name(&self) -> &'static str {
        "slow"
    }
}

/// Offline (`max_lag`), the search in the background keeps step with the frames: a slow search
/// searches the same frames, and its faces arrive in the same frames, as a fast one.
#[test]
fn offline_background_search_keeps_step_whatever_its_speed() {
    let script = || {
        Scripted(
            vec![
                vec![],
                vec![],
                vec![b(100.0, 100.0, 60.0)],
                vec![b(104.0, 100.0, 60.0), b(400.0, 100.0, 60.0)],
                vec![b(400.0, 100.0, 60.0)],
            ],
            0,
        )
    };
    let run = |delay_ms: u64| {
        let config = MultiTrackerConfig {
            detect_every: 2,
            forget_after: 6,
            background: true,
            max_lag: Some(3),
            ..Default::default()
        };
        let finder = Slow(script(), std::time::Duration::from_millis(delay_ms));
        let mut mt = tracker_with(config, Box::new(finder))?;
        let img = Yuv420::new(640, 360);
        let none = |_: i64| false;
        let frames: Vec<Vec<(i64, bool)>> = (0..16)
            .map(|k| {
                let f = mt.track(&img, k as f64 / 30.0, &none, 0);
                f.iter()
                    .map(|f| (f.id, f.region.unwrap().x0 > 300.0))
                    .collect()
            })
            .collect();
        Some((frames, mt.stats().searches))
    };
    let Some((fast, fast_searches)) = run(0) else {
        return;
    };
    let (slow, slow_searches) = run(40).unwrap();
    // Frames 1, 3, 5, …, 15 (1-based) are searched, each a search running when the next is due
    // (a search is taken when the next is due, 2 frames on, before its lag of 3); the first frame
    // waits for its own search.
    assert_eq!((fast_searches, slow_searches), (8, 8));
    assert_eq!(fast, slow);
    // The third search (of frame 5) finds the first face, in frame 7; the fourth the second.
    let first_seen = fast.iter().position(|f| !f.is_empty()).unwrap();
    assert_eq!(first_seen, 6, "{fast:?}");
    assert!(!fast[7].iter().any(|&(_, right)| right), "{fast:?}");
    assert!(fast[8].iter().any(|&(_, right)| right), "{fast:?}");
}

/// A face found a box width or more from where it was followed, at each search: linked (one id,
/// `linked` counted), its path reported for the frames between, and, followed by its box, it sweeps
/// ahead of its last sighting. A face too far to have moved there is a new face.
#[test]
fn a_fast_face_is_linked_and_its_path_reported() {
    // 60-px face, 100 px on per search of every 3rd frame (33 px a frame); then a jump of 600.
    let Some(mut mt) = tracker(
        vec![
            vec![b(100.0, 100.0, 60.0)],
            vec![b(200.0, 100.0, 60.0)],
            vec![b(300.0, 100.0, 60.0)],
            vec![b(900.0, 100.0, 60.0)],
        ],
        3,
    ) else {
        return;
    };
    let img = Yuv420::new(1280, 360);
    let none = |_: i64| false;
    let mut paths = Vec::new();
    let mut regions = Vec::new();
    for k in 0..10 {
        let f = mt.track(&img, k as f64 / 30.0, &none, 0);
        paths.push(mt.paths().to_vec());
        regions.push(
            f.iter()
                .map(|o| (o.id, o.region.unwrap()))
                .collect::<Vec<_>>(),
        );
    }
    assert_eq!(mt.stats().linked, 2, "{:?}", mt.stats());
    assert_eq!(mt.stats().faces, 2, "the jump of 600 px is another face");
    // The second search (frame 4, 1-based) linked face 0: its path covers frames 1..=4, each box
    // holding the face where it was on the line between the sightings.
    let p = &paths[3];
    assert!(!p.is_empty() && p.iter().all(|s| s.id == 0));
    for s in p {
        let at = 3 - s.frames_ago as i64; // 0-based frame of the box
        let x = 100.0 + 100.0 / 3.0 * at as f64;
        assert!(
            s.rect.x0 <= x && s.rect.x1 >= x + 60.0,
            "frame {at}: {:?}",
            s.rect
        );
    }
    // Between searches, face 0 (moving) covers from its sighting to where it has moved since.
    let r = regions[5].iter().find(|o| o.0 == 0).unwrap().1;
    assert!(
        r.x0 <= 200.0 && r.x1 >= 200.0 + 60.0 + 2.0 * 100.0 / 3.0,
        "{r:?}"
    );
}
