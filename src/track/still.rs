//! Landmarks without a video: the largest face of a still photo (for a target's photo), and the
//! faces at given boxes of one frame (for the check of a landmark file against its video). Both use
//! a [`Tracker`] once, not to follow a face.

use super::tracker::SEARCH_THRESHOLD;
use super::{FaceChoice, ShapeModel, TrackError, Tracker, TrackerConfig};
use crate::geometry::BBox;
use crate::landmarks::to_paper66;
use crate::raster::Gray;
use crate::Point;

/// The 68 landmarks of the largest face in a still photo (`config.model`; `detect_size` and the
/// tracking fields do not apply). Photos up to 1000 pixels are searched at full size, larger ones
/// downscaled to 1000, and a photo where no face is found is searched again enlarged twice (up to
/// 2000 pixels), for small faces.
pub fn landmarks68_of_image(
    rgb: &image::RgbImage,
    config: &TrackerConfig,
) -> Result<Vec<Point>, TrackError> {
    let (w, h) = (rgb.width() as usize, rgb.height() as usize);
    if w == 0 || h == 0 {
        return Err(TrackError::Image(format!("{w}x{h}")));
    }
    // dlib's own grey level of an RGB pixel: the mean of the channels.
    let gray: Vec<u8> = rgb
        .pixels()
        .map(|p| ((p[0] as u16 + p[1] as u16 + p[2] as u16) / 3) as u8)
        .collect();
    let img = Gray::new(&gray, w, h, w).ok_or_else(|| TrackError::Image(format!("{w}x{h}")))?;
    let model = ShapeModel::shared(&config.model)?;
    let mut tracker = Tracker::with_model(
        TrackerConfig {
            detect_size: 1000,
            smoothing: None,
            ..config.clone()
        },
        model.clone(),
    )?;
    let longest = w.max(h) as f64;
    let mut found = tracker.search(img)?;
    if found.is_empty() && longest * 2.0 <= 2000.0 {
        let (dw, dh) = (2 * w, 2 * h);
        found = tracker.detect_region(
            img,
            [0.0, 0.0, w as f64, h as f64],
            dw,
            dh,
            SEARCH_THRESHOLD,
        )?;
    }
    // A photo is searched once: accept only what the detector itself would (score >= 0).
    let boxes: Vec<BBox> = found
        .iter()
        .filter(|d| d.score >= 0.0)
        .map(|d| d.rect)
        .collect();
    let i = FaceChoice::Largest
        .pick(&boxes, w, h)
        .ok_or(TrackError::NoFace {
            width: w,
            height: h,
        })?;
    if boxes.len() > 1 {
        let b = &boxes[i];
        tracing::warn!(
            "the photo shows {} faces; the target is the largest, at x {:.0}..{:.0}, y {:.0}..{:.0}. \
             A target is one person who agreed to lend their face: crop the photo to that person",
            boxes.len(),
            b.x0,
            b.x1,
            b.y0,
            b.y1
        );
    }
    model.fit(img, &boxes[i])
}

/// [`landmarks68_of_image`] in the paper's 66-point scheme, as every landmark reader of `fat` gives
/// them (for [`crate::target::Target::from_photo`]).
pub fn landmarks_of_image(
    rgb: &image::RgbImage,
    config: &TrackerConfig,
) -> Result<Vec<Point>, TrackError> {
    let p68 = landmarks68_of_image(rgb, config)?;
    to_paper66(&p68).ok_or_else(|| TrackError::Dlib {
        message: format!("the predictor gave {} points, expected 68", p68.len()),
    })
}

/// The landmarks that dlib's shape predictor fits at each of `faces` in `img` (66-point scheme),
/// for the faces that its own detector confirms in a crop around them (see
/// [`Tracker::follow`]); the others are left out.
pub fn fit_detections(
    tracker: &mut Tracker,
    img: &crate::frame::Yuv420,
    faces: &[BBox],
) -> Vec<Vec<Point>> {
    faces
        .iter()
        .filter_map(|d| {
            tracker.reset();
            // Checked at the roll that shows the face most strongly: at the last roll seen (or
            // upright), a head rolled 45° can pass dlib's check and be fitted a little beside
            // itself (0.08 of its width on `s01` rolled 45°), which the landmark file's check
            // (0.06) calls a file made for another video.
            let gray = crate::raster::Gray::new(&img.y, img.width, img.height, img.width);
            if let Some(Ok(Some(roll))) =
                gray.map(|g| tracker.strongest_roll(g, &super::step::seed_square(d)))
            {
                tracker.roll_hint = roll;
            }
            let r = tracker.follow(&img.y, img.width, img.height, 0.0, Some(*d));
            r.points68.as_deref().and_then(to_paper66)
        })
        .collect()
}
