//! Checks that a landmark file fits the video it is used with, before a run starts (see
//! docs/ARCHITECTURE.md, 'Privacy fails closed').
//!
//! A landmark file made for another resolution, scale or offset does not fail to parse: its rows
//! are good numbers in the wrong place. Drawn from, it would put the replacement face (or the fill)
//! beside the real face, which is then left untouched. Two checks catch it:
//! - [`check_geometry`], from the file alone: points far outside the frame, or most faces outside
//!   it, and a guess at the resolution that the coordinates look like;
//! - [`check_detections`], against faces that a detector found in a few decoded frames: the file's
//!   faces must be where the detector sees faces; if they are consistently scaled or shifted, the
//!   error says by how much.

use super::{FrameLandmarks, LandmarkError, LandmarkTrack};
use crate::geometry::BBox;
use crate::Point;

/// Points further outside the frame than this fraction of its size are "far outside": no face that
/// is leaving the frame has landmarks that far out.
const FAR_OUTSIDE: f64 = 0.5;

/// Resolutions that landmark coordinates are commonly made at, for the hint in the error.
const COMMON: [(u32, u32); 9] = [
    (640, 360),
    (640, 480),
    (854, 480),
    (960, 540),
    (1280, 720),
    (1920, 1080),
    (2560, 1440),
    (3840, 2160),
    (4096, 2160),
];

fn err(track: &LandmarkTrack, message: String) -> LandmarkError {
    LandmarkError::Format {
        path: track.path.clone(),
        message,
    }
}

/// A coordinate as a person reads it: whole pixels, or in scientific notation when it is no pixel
/// of any video (`1e308` would otherwise print 309 digits).
fn coordinate(v: f64) -> String {
    if v.abs() < 1e6 {
        format!("{v:.0}")
    } else {
        format!("{v:.2e}")
    }
}

/// The smallest common resolution of the video's aspect ratio that holds `extent` (the largest x
/// and y of the points), when the video's own does not.
fn looks_like(extent: [f64; 2], width: usize, height: usize) -> Option<(u32, u32)> {
    let aspect = width as f64 / height as f64;
    COMMON
        .iter()
        .copied()
        .filter(|&(w, h)| ((w as f64 / h as f64) - aspect).abs() < 0.02)
        .filter(|&(w, h)| w as usize != width || h as usize != height)
        .find(|&(w, h)| extent[0] <= w as f64 * 1.02 && extent[1] <= h as f64 * 1.02)
}

/// Checks the file's points against a `width × height` video: no usable row may have points far
/// outside the frame, and most faces must be at least partly inside it. The error names the first
/// offending row and, when the coordinates look like another resolution, which.
pub fn check_geometry(
    track: &LandmarkTrack,
    width: usize,
    height: usize,
) -> Result<(), LandmarkError> {
    let (w, h) = (width as f64, height as f64);
    let mut rows = 0usize;
    let mut outside = 0usize;
    let mut extent = [0.0f64, 0.0f64];
    let mut lowest = [0.0f64, 0.0f64];
    let mut first_far: Option<(u64, i64, [f64; 2])> = None;
    for face in &track.faces {
        for row in &face.rows {
            let FrameLandmarks::Good(points) = row.classify(0.0) else {
                continue;
            };
            rows += 1;
            let Some(b) = BBox::of(&points) else {
                continue;
            };
            extent = [extent[0].max(b.x1), extent[1].max(b.y1)];
            lowest = [lowest[0].min(b.x0), lowest[1].min(b.y0)];
            if b.clipped(width, height).is_none() {
                outside += 1;
            }
            let far = b.x0 < -FAR_OUTSIDE * w
                || b.y0 < -FAR_OUTSIDE * h
                || b.x1 > (1.0 + FAR_OUTSIDE) * w
                || b.y1 > (1.0 + FAR_OUTSIDE) * h;
            if far && first_far.is_none() {
                let p = points
                    .iter()
                    .copied()
                    .max_by(|a, b| {
                        let d =
                            |p: &[f64; 2]| (p[0] - w / 2.0).abs() / w + (p[1] - h / 2.0).abs() / h;
                        d(a).total_cmp(&d(b))
                    })
                    .unwrap_or([0.0, 0.0]);
                first_far = Some((row.frame, face.id, p));
            }
        }
    }
    // Coordinates of a larger video are all positive; points far to the negative side are no
    // resolution's, so they get no guess.
    let negative = lowest[0] < -FAR_OUTSIDE * w || lowest[1] < -FAR_OUTSIDE * h;
    let hint = looks_like(extent, width, height)
        .filter(|_| !negative)
        .map(|(a, b)| {
            format!(
                " These landmarks look like {a}x{b} coordinates; the video is {width}x{height}."
            )
        })
        .unwrap_or_default();
    if let Some((frame, id, p)) = first_far {
        return Err(err(
            track,
            format!(
                "frame {} face_id {id}: a point at ({}, {}), far outside the {width}x{height} frame.{hint} \
                 Landmarks must be in the video's pixels: make them from this video (`fat landmarks`), \
                 or leave --landmarks out to track the faces built in",
                frame + 1,
                coordinate(p[0]),
                coordinate(p[1])
            ),
        ));
    }
    if rows > 0 && outside * 5 > rows {
        return Err(err(
            track,
            format!(
                "{outside} of {rows} usable rows put the face outside the {width}x{height} frame.{hint} \
                 Landmarks must be in the video's pixels: make them from this video (`fat landmarks`), \
                 or leave --landmarks out to track the faces built in"
            ),
        ));
    }
    if !hint.is_empty() && extent[0] > w * 1.1 && extent[1] > h * 1.1 {
        return Err(err(
            track,
            format!(
                "points reach ({}, {}), beyond the frame on both axes.{hint} Scale them to the video \
                 or make them from it (`fat landmarks`)",
                coordinate(extent[0]),
                coordinate(extent[1])
            ),
        ));
    }
    Ok(())
}

/// What a detector found in one decoded frame, for [`check_detections`].
#[derive(Debug, Clone)]
pub struct SampledFrame {
    /// 0-based frame index.
    pub frame: u64,
    pub faces: Vec<BBox>,
    /// The landmarks (66-point scheme) that dlib's shape predictor fits at each detection that its
    /// own detector confirms (`track::fit_detections`); empty without the shape model, and then the
    /// boxes are compared instead.
    pub fits: Vec<Vec<Point>>,
}

/// A file's face agrees with the face fitted at a detection when its landmarks' centroid is within
/// this fraction of the fitted face's width (the landmark box's, jaw to jaw)…
pub const MAX_OFFSET: f64 = 0.06;
/// …and its size (the spread of the inner points: brows, eyes, nose, mouth) within this ratio.
pub const MAX_SCALE: f64 = 0.15;
/// The file is refused when more than this share of the compared faces disagree.
pub const MAX_DISAGREEING: f64 = 1.0 / 3.0;

/// How a file's face compares with the face fitted in the video: the offset of its centroid (pixels)
/// and its size over the fitted face's, with the fitted face's width.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Agreement {
    pub frame: u64,
    pub offset: [f64; 2],
    pub scale: f64,
    pub width: f64,
}

impl Agreement {
    /// The offset in widths of the fitted face.
    pub fn relative_offset(&self) -> f64 {
        self.offset[0].hypot(self.offset[1]) / self.width.max(1e-9)
    }

    pub fn agrees(&self) -> bool {
        self.relative_offset() <= MAX_OFFSET && (self.scale - 1.0).abs() <= MAX_SCALE
    }
}

/// The centroid and RMS spread of the inner points (brows, eyes, nose, mouth: from 17 on) of a
/// 66-point face.
fn centroid_spread(p: &[Point]) -> Option<([f64; 2], f64)> {
    let inner = p.get(17..)?;
    if inner.is_empty()
        || inner
            .iter()
            .any(|q| !(q[0].is_finite() && q[1].is_finite()))
    {
        return None;
    }
    let n = inner.len() as f64;
    let c = inner
        .iter()
        .fold([0.0, 0.0], |a, q| [a[0] + q[0] / n, a[1] + q[1] / n]);
    let s = (inner
        .iter()
        .map(|q| (q[0] - c[0]).powi(2) + (q[1] - c[1]).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    (s > 1e-9).then_some((c, s))
}

/// The comparisons of the file's faces with the faces fitted in the sampled frames: each fitted face
/// goes to the file's face nearest to it, and a file face compares with the nearest of the fitted
/// faces that went to it (a file face that none went to is not compared: the detector may have missed
/// it). In frames with a single file face and a single fitted face they are compared whatever the
/// distance.
pub fn agreements(track: &LandmarkTrack, samples: &[SampledFrame]) -> Vec<Agreement> {
    let mut out = Vec::new();
    for s in samples {
        let fits: Vec<([f64; 2], f64, f64)> = s
            .fits
            .iter()
            .filter_map(|p| {
                let (c, sp) = centroid_spread(p)?;
                Some((c, sp, BBox::of(p)?.width()))
            })
            .collect();
        let faces: Vec<([f64; 2], f64)> = track
            .faces_at(s.frame, 0.0)
            .iter()
            .filter_map(|f| match &f.landmarks {
                FrameLandmarks::Good(p) => centroid_spread(p),
                _ => None,
            })
            .collect();
        if fits.is_empty() || faces.is_empty() {
            continue;
        }
        let d = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]);
        let mut best: Vec<Option<usize>> = vec![None; faces.len()];
        for (k, fit) in fits.iter().enumerate() {
            let Some(i) = (0..faces.len())
                .min_by(|&i, &j| d(faces[i].0, fit.0).total_cmp(&d(faces[j].0, fit.0)))
            else {
                continue;
            };
            if best[i].is_none_or(|b| d(faces[i].0, fit.0) < d(faces[i].0, fits[b].0)) {
                best[i] = Some(k);
            }
        }
        for (face, fit) in faces.iter().zip(&best) {
            if let Some(k) = fit {
                let (c, sp, w) = fits[*k];
                out.push(Agreement {
                    frame: s.frame,
                    offset: [face.0[0] - c[0], face.0[1] - c[1]],
                    scale: face.1 / sp,
                    width: w,
                });
            }
        }
    }
    out
}

/// Whether a landmark box and a detector's box are the same face: their centres are less than a third
/// of the detection's width apart and their widths agree within a factor of 1.6 (the check without
/// the shape model: dlib's boxes and a landmark box differ too much in shape for a tighter one).
fn agrees(landmarks: &BBox, detection: &BBox) -> bool {
    let ([a, b], [c, d]) = (landmarks.center(), detection.center());
    let ratio = landmarks.width() / detection.width().max(1e-9);
    (a - c).hypot(b - d) < detection.width() / 3.0 && (1.0 / 1.6..=1.6).contains(&ratio)
}

/// Checks the file's faces against detections in a few frames. With the shape model's fits
/// ([`SampledFrame::fits`]): each compared face must be where the face fitted in the video is,
/// within [`MAX_OFFSET`] of its width, and of its size within [`MAX_SCALE`]; more than
/// [`MAX_DISAGREEING`] of them disagreeing is an error that says whether the file is scaled,
/// shifted, or does not follow the faces at all (made for another clip). Without fits, the boxes
/// are compared, loosely (most must agree). Frames where the detector found nothing say nothing (a
/// turned or small face): with fewer than two faces to compare, the check passes.
pub fn check_detections(
    track: &LandmarkTrack,
    samples: &[SampledFrame],
    width: usize,
    height: usize,
) -> Result<(), LandmarkError> {
    if samples.iter().any(|s| !s.fits.is_empty()) {
        return check_fits(track, samples, width, height);
    }
    let mut compared = 0usize;
    let mut agreeing = 0usize;
    // (landmark box, nearest detection) of the faces that do not agree, for the scale/offset guess.
    let mut pairs: Vec<(BBox, BBox)> = Vec::new();
    for s in samples.iter().filter(|s| !s.faces.is_empty()) {
        for f in track.faces_at(s.frame, 0.0) {
            let FrameLandmarks::Good(points) = &f.landmarks else {
                continue;
            };
            let Some(b) = BBox::of(points) else { continue };
            compared += 1;
            if s.faces.iter().any(|d| agrees(&b, d)) {
                agreeing += 1;
            } else if let Some(d) = s.faces.iter().min_by(|x, y| {
                let dist = |q: &BBox| {
                    let ([a, b2], [c, d]) = (q.center(), b.center());
                    (a - c).hypot(b2 - d)
                };
                dist(x).total_cmp(&dist(y))
            }) {
                pairs.push((b, *d));
            }
        }
    }
    if compared < 2 || agreeing * 2 >= compared {
        return Ok(());
    }
    let mut what = String::new();
    if !pairs.is_empty() {
        let n = pairs.len() as f64;
        let scale = pairs
            .iter()
            .map(|(l, d)| l.width() / d.width().max(1e-9))
            .sum::<f64>()
            / n;
        let (dx, dy) = pairs.iter().fold((0.0, 0.0), |(x, y), (l, d)| {
            let (lc, dc) = (l.center(), d.center());
            (x + (lc[0] - dc[0]) / n, y + (lc[1] - dc[1]) / n)
        });
        what = describe(scale, [dx, dy], true, width, height);
    }
    Err(not_where(track, compared - agreeing, compared, &what))
}

fn not_where(track: &LandmarkTrack, bad: usize, compared: usize, what: &str) -> LandmarkError {
    err(
        track,
        format!(
            "in {bad} of {compared} sampled faces, the landmarks are not where a face detector finds a face in \
             the video.{what} Check that the landmarks were made from this video (`fat landmarks` makes them)"
        ),
    )
}

/// The words for a consistent scale or offset (`consistent`: the offsets of the disagreeing faces
/// agree with each other), or for landmarks that do not follow the faces.
fn describe(scale: f64, offset: [f64; 2], consistent: bool, width: usize, height: usize) -> String {
    if (scale - 1.0).abs() > MAX_SCALE {
        let (sw, sh) = (
            (width as f64 * scale).round(),
            (height as f64 * scale).round(),
        );
        format!(
            " The file's faces are {scale:.2} times the size of the faces in the video, as if made for \
             a {sw}x{sh} video or for another clip; the video is {width}x{height}."
        )
    } else if consistent {
        // Whole pixels, and no "-0".
        let px = |v: f64| v.round() + 0.0;
        format!(
            " The file's faces are offset by ({:+.0}, {:+.0}) pixels from the faces in the video.",
            px(offset[0]),
            px(offset[1])
        )
    } else {
        " The file's faces do not follow the faces in the video (they are off by different amounts \
         in different frames), as if the file were made for another clip."
            .to_string()
    }
}

fn check_fits(
    track: &LandmarkTrack,
    samples: &[SampledFrame],
    width: usize,
    height: usize,
) -> Result<(), LandmarkError> {
    let all = agreements(track, samples);
    tracing::debug!(
        ?all,
        "landmark check: the file's faces against the fitted faces"
    );
    let bad: Vec<&Agreement> = all.iter().filter(|a| !a.agrees()).collect();
    if all.len() < 2 || (bad.len() as f64) <= MAX_DISAGREEING * all.len() as f64 {
        return Ok(());
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let scale = median(bad.iter().map(|a| a.scale).collect());
    let offset = [
        median(bad.iter().map(|a| a.offset[0]).collect()),
        median(bad.iter().map(|a| a.offset[1]).collect()),
    ];
    // The offsets are consistent when each disagreeing face's is within the tolerance (scaled to
    // its own face) of their median.
    let consistent = bad.iter().all(|a| {
        (a.offset[0] - offset[0]).hypot(a.offset[1] - offset[1]) <= 2.0 * MAX_OFFSET * a.width
    });
    let what = describe(scale, offset, consistent, width, height);
    Err(not_where(track, bad.len(), all.len(), &what))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::landmarks::LandmarkRow;

    fn face(cx: f64, cy: f64, r: f64) -> Vec<[f64; 2]> {
        (0..66)
            .map(|i| {
                let a = i as f64 / 66.0 * std::f64::consts::TAU;
                [cx + r * a.cos(), cy + r * a.sin()]
            })
            .collect()
    }

    fn track(points: impl Fn(u64) -> Vec<[f64; 2]>, frames: u64) -> LandmarkTrack {
        let rows = (0..frames)
            .map(|f| LandmarkRow {
                frame: f,
                timestamp: None,
                confidence: Some(1.0),
                success: true,
                points: points(f),
            })
            .collect();
        LandmarkTrack::from_rows("t.csv".into(), rows)
    }

    #[test]
    fn a_good_file_passes_both_checks() {
        let t = track(|f| face(600.0 + f as f64, 350.0, 100.0), 30);
        check_geometry(&t, 1280, 720).unwrap();
        let samples: Vec<SampledFrame> = [0u64, 10, 20]
            .iter()
            .map(|&f| SampledFrame {
                frame: f,
                faces: vec![BBox::of(&face(600.0 + f as f64, 360.0, 95.0)).unwrap()],
                fits: Vec::new(),
            })
            .collect();
        check_detections(&t, &samples, 1280, 720).unwrap();
    }

    #[test]
    fn points_far_outside_are_refused_with_the_frame_named() {
        let t = track(|_| face(5600.0, 350.0, 100.0), 10);
        let e = check_geometry(&t, 1280, 720).unwrap_err().to_string();
        assert!(e.contains("far outside the 1280x720 frame"), "{e}");
        assert!(e.contains("frame 1 face_id 0"), "{e}");
    }

    #[test]
    fn coordinates_of_a_larger_video_are_named() {
        // A face near the bottom-right of a 1920x1080 frame, in a 1280x720 video.
        let t = track(|f| face(1500.0 + f as f64, 850.0, 120.0), 10);
        let e = check_geometry(&t, 1280, 720).unwrap_err().to_string();
        assert!(e.contains("look like 1920x1080"), "{e}");
    }

    #[test]
    fn a_wild_point_is_named_readably_without_a_resolution_guess() {
        for (wild, shown) in [
            (-1e9, "-1.00e9"),
            (1e308, "1.00e308"),
            (-1e308, "-1.00e308"),
        ] {
            // One point of one row of a face well inside a 1280x720 frame.
            let t = track(
                |f| {
                    let mut p = face(600.0, 350.0, 120.0);
                    if f == 3 {
                        p[10][0] = wild;
                    }
                    p
                },
                10,
            );
            let e = check_geometry(&t, 1280, 720).unwrap_err().to_string();
            assert!(e.contains("frame 4 face_id 0"), "{e}");
            assert!(e.contains(&format!("({shown}, ")), "{e}");
            assert!(!e.contains("look like"), "{e}");
            assert!(e.len() < 400, "{e}");
        }
    }

    #[test]
    fn a_face_leaving_the_frame_is_fine() {
        // The face slides out to the left over the last frames: partly outside, never far.
        let t = track(|f| face(300.0 - 25.0 * f as f64, 360.0, 100.0), 16);
        check_geometry(&t, 1280, 720).unwrap();
    }

    #[test]
    fn a_scaled_file_disagrees_with_the_detections_and_says_by_how_much() {
        // Landmarks 1.5x too large (made at 1920x1080); the detector sees the face where it really is.
        let t = track(|_| face(600.0, 375.0, 150.0), 30);
        let samples: Vec<SampledFrame> = [0u64, 10, 20]
            .iter()
            .map(|&f| SampledFrame {
                frame: f,
                faces: vec![BBox::of(&face(400.0, 250.0, 100.0)).unwrap()],
                fits: Vec::new(),
            })
            .collect();
        let e = check_detections(&t, &samples, 1280, 720)
            .unwrap_err()
            .to_string();
        assert!(e.contains("1.50 times") && e.contains("1920x1080"), "{e}");
    }

    #[test]
    fn a_shifted_file_disagrees_and_the_offset_is_named() {
        let t = track(|_| face(900.0, 360.0, 100.0), 30);
        let samples: Vec<SampledFrame> = [0u64, 10, 20]
            .iter()
            .map(|&f| SampledFrame {
                frame: f,
                faces: vec![BBox::of(&face(500.0, 360.0, 100.0)).unwrap()],
                fits: Vec::new(),
            })
            .collect();
        let e = check_detections(&t, &samples, 1280, 720)
            .unwrap_err()
            .to_string();
        assert!(e.contains("offset by (+400, +0)"), "{e}");
    }

    #[test]
    fn frames_without_detections_say_nothing() {
        let t = track(|_| face(900.0, 360.0, 100.0), 30);
        let samples = vec![SampledFrame {
            frame: 0,
            faces: vec![],
            fits: vec![],
        }];
        check_detections(&t, &samples, 1280, 720).unwrap();
    }
    /// Samples whose fits are the file's own faces moved by `shift(frame)` and scaled by `scale`
    /// about their centre.
    fn fitted(frames: &[u64], shift: impl Fn(u64) -> [f64; 2], scale: f64) -> Vec<SampledFrame> {
        frames
            .iter()
            .map(|&f| {
                let [dx, dy] = shift(f);
                let (cx, cy) = (600.0 + f as f64 + dx, 350.0 + dy);
                let fit: Vec<[f64; 2]> = face(600.0 + f as f64, 350.0, 100.0)
                    .iter()
                    .map(|q| {
                        let (x, y) = (q[0] - 600.0 - f as f64, q[1] - 350.0);
                        [cx + x * scale, cy + y * scale]
                    })
                    .collect();
                SampledFrame {
                    frame: f,
                    faces: vec![BBox::of(&fit).unwrap()],
                    fits: vec![fit],
                }
            })
            .collect()
    }

    const FRAMES: [u64; 6] = [0, 15, 30, 45, 60, 75];

    #[test]
    fn fits_where_the_file_is_agree() {
        let t = track(|f| face(600.0 + f as f64, 350.0, 100.0), 90);
        let s = fitted(&FRAMES, |_| [2.0, -1.0], 1.02);
        check_detections(&t, &s, 1280, 720).unwrap();
        assert!(agreements(&t, &s).iter().all(|a| a.agrees()));
    }

    #[test]
    fn a_file_shifted_by_a_few_tens_of_pixels_is_refused_with_the_offset() {
        let t = track(|f| face(600.0 + f as f64, 350.0, 100.0), 90);
        // The faces in the video are 30 px to the left of the file's: the file is offset by +30.
        let s = fitted(&FRAMES, |_| [-30.0, 0.0], 1.0);
        let e = check_detections(&t, &s, 1280, 720).unwrap_err().to_string();
        assert!(
            e.contains("offset by (+30, +0)") && e.contains("6 of 6"),
            "{e}"
        );
    }

    #[test]
    fn a_file_scaled_by_0_8_is_refused_with_the_scale() {
        let t = track(|f| face(600.0 + f as f64, 350.0, 100.0), 90);
        let s = fitted(&FRAMES, |_| [0.0, 0.0], 1.25);
        let e = check_detections(&t, &s, 1280, 720).unwrap_err().to_string();
        assert!(e.contains("0.80 times the size"), "{e}");
        // 10% is within the tolerance.
        check_detections(&t, &fitted(&FRAMES, |_| [0.0, 0.0], 1.1), 1280, 720).unwrap();
    }

    #[test]
    fn a_file_that_does_not_follow_the_faces_is_named_as_for_another_clip() {
        let t = track(|f| face(600.0 + f as f64, 350.0, 100.0), 90);
        let s = fitted(&FRAMES, |f| [40.0 * ((f / 15) as f64 - 2.5), 0.0], 1.0);
        let e = check_detections(&t, &s, 1280, 720).unwrap_err().to_string();
        assert!(e.contains("do not follow the faces"), "{e}");
    }

    #[test]
    fn one_stray_frame_of_three_does_not_refuse() {
        let t = track(|f| face(600.0 + f as f64, 350.0, 100.0), 90);
        let s = fitted(
            &FRAMES,
            |f| if f == 30 { [80.0, 0.0] } else { [0.0, 0.0] },
            1.0,
        );
        check_detections(&t, &s, 1280, 720).unwrap();
    }

    #[test]
    fn a_second_file_face_that_the_detector_missed_is_not_compared() {
        // Two faces in the file; the detector fitted only the first.
        let rows = |cx: f64| {
            (0..90u64)
                .map(|f| LandmarkRow {
                    frame: f,
                    timestamp: None,
                    confidence: Some(1.0),
                    success: true,
                    points: face(cx + f as f64, 350.0, 100.0),
                })
                .collect::<Vec<_>>()
        };
        let mut t = track(|f| face(600.0 + f as f64, 350.0, 100.0), 90);
        t.faces.push(crate::landmarks::FaceRows {
            id: 1,
            rows: rows(1000.0),
        });
        let s = fitted(&FRAMES, |_| [0.0, 0.0], 1.0);
        assert_eq!(agreements(&t, &s).len(), FRAMES.len());
        check_detections(&t, &s, 1280, 720).unwrap();
    }
}
