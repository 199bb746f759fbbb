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
    let hint = looks_like(extent, width, height)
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
                "frame {} face_id {id}: a point at ({:.0}, {:.0}), far outside the {width}x{height} frame.{hint} \
                 Landmarks must be in the video's pixels: make them from this video (`fat landmarks`), \
                 or leave --landmarks out to track the faces built in",
                frame + 1,
                p[0],
                p[1]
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
                "points reach ({:.0}, {:.0}), beyond the frame on both axes.{hint} Scale them to the video \
                 or make them from it (`fat landmarks`)",
                extent[0], extent[1]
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
}

/// Whether a landmark box and a detector's box are the same face: their centres are less than a third
/// of the detection's width apart and their widths agree within a factor of 1.6.
fn agrees(landmarks: &BBox, detection: &BBox) -> bool {
    let ([a, b], [c, d]) = (landmarks.center(), detection.center());
    let ratio = landmarks.width() / detection.width().max(1e-9);
    (a - c).hypot(b - d) < detection.width() / 3.0 && (1.0 / 1.6..=1.6).contains(&ratio)
}

/// Checks the file's faces against detections in a few frames: in the frames where the detector
/// found faces and the file has usable rows, most of the file's faces must agree with a detection.
/// When they do not, the error says whether the file looks scaled or shifted, and by how much.
/// Frames where the detector found nothing say nothing (a turned or small face): with fewer than two
/// frames to compare, the check passes.
pub fn check_detections(
    track: &LandmarkTrack,
    samples: &[SampledFrame],
    width: usize,
    height: usize,
) -> Result<(), LandmarkError> {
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
        if (scale - 1.0).abs() > 0.2 {
            let (sw, sh) = (
                (width as f64 * scale).round(),
                (height as f64 * scale).round(),
            );
            what = format!(
                " The file's faces are {scale:.2} times the size of the faces in the video, as if made for \
                 a {sw}x{sh} video; the video is {width}x{height}."
            );
        } else {
            what = format!(
                " The file's faces are offset by ({dx:+.0}, {dy:+.0}) pixels from the faces in the video."
            );
        }
    }
    Err(err(
        track,
        format!(
            "in {} of {compared} sampled faces, the landmarks are not where a face detector finds a face in \
             the video.{what} Check that the landmarks were made from this video (`fat landmarks` makes them)",
            compared - agreeing
        ),
    ))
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
        }];
        check_detections(&t, &samples, 1280, 720).unwrap();
    }
}
