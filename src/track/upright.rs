//! Rolled heads: dlib's face detector and shape predictor expect an upright face (they follow a roll
//! of about ±40°). A face rolled further is turned upright first: its neighbourhood is resampled into
//! a square view rotated by the face's roll, the detector and predictor run on the view, and their
//! boxes and points are mapped back to the frame.
//!
//! The roll comes from the face's last landmarks while it is tracked; a face found anew is checked
//! at a few rolls (`ACQUIRE_ROLLS`) until one shows it upright.

use crate::geometry::BBox;
use crate::raster::Gray;
use crate::Point;

/// Rolls (radians) below this are handled by dlib as they are: no view.
pub(crate) const UPRIGHT_BELOW: f64 = 0.35; // 20°

/// The rolls tried, in order, for a face found without landmarks: upright, then a quarter turn each
/// way, upside down, and the diagonals.
pub(crate) const ACQUIRE_ROLLS: [f64; 7] = [
    0.0,
    std::f64::consts::FRAC_PI_2,
    -std::f64::consts::FRAC_PI_2,
    std::f64::consts::PI,
    std::f64::consts::FRAC_PI_4,
    -std::f64::consts::FRAC_PI_4,
    3.0 * std::f64::consts::FRAC_PI_4,
];

/// The view's side in pixels at most: a larger neighbourhood is shrunk into it.
const MAX_VIEW: usize = 480;

/// A square view of a frame's neighbourhood, rotated so that a face rolled by `roll` in the frame is
/// upright in it (a similarity between view and frame coordinates, pixel centres).
pub(crate) struct View {
    pub(crate) pixels: Vec<u8>,
    pub(crate) side: usize,
    /// Frame point of the view's centre.
    centre: Point,
    cos: f64,
    sin: f64,
    /// Frame pixels per view pixel.
    scale: f64,
}

impl View {
    /// The view of `img` around `centre`, `extent` frame pixels across, turned by `roll` (radians,
    /// clockwise in the image as y points down) so that a face rolled by `roll` stands upright.
    /// Samples outside the frame repeat its edge; bilinear. `pixels` is a buffer to reuse (take it
    /// back with [`View::into_buffer`]).
    pub(crate) fn new(
        img: Gray<'_>,
        centre: Point,
        extent: f64,
        roll: f64,
        mut pixels: Vec<u8>,
    ) -> Option<View> {
        if !(extent.is_finite() && extent >= 8.0 && centre.iter().all(|v| v.is_finite())) {
            return None;
        }
        let side = (extent.round() as usize).clamp(8, MAX_VIEW);
        pixels.clear();
        pixels.resize(side * side, 0);
        let mut v = View {
            pixels,
            side,
            centre,
            cos: roll.cos(),
            sin: roll.sin(),
            scale: extent / side as f64,
        };
        let (w, h, stride, data) = (img.width(), img.height(), img.stride(), img.data());
        let at = |x: usize, y: usize| data[y * stride + x] as f64;
        for j in 0..side {
            for i in 0..side {
                let [x, y] = v.to_frame([i as f64, j as f64]);
                let x = x.clamp(0.0, (w - 1) as f64);
                let y = y.clamp(0.0, (h - 1) as f64);
                let (x0, y0) = (x.floor() as usize, y.floor() as usize);
                let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
                let (fx, fy) = (x - x0 as f64, y - y0 as f64);
                let top = at(x0, y0) * (1.0 - fx) + at(x1, y0) * fx;
                let bottom = at(x0, y1) * (1.0 - fx) + at(x1, y1) * fx;
                v.pixels[j * side + i] = (top * (1.0 - fy) + bottom * fy).round() as u8;
            }
        }
        Some(v)
    }

    /// The view's pixel buffer, for the next view.
    pub(crate) fn into_buffer(self) -> Vec<u8> {
        self.pixels
    }

    pub(crate) fn gray(&self) -> Option<Gray<'_>> {
        Gray::new(&self.pixels, self.side, self.side, self.side)
    }

    /// The frame point of view point `p`.
    pub(crate) fn to_frame(&self, p: Point) -> Point {
        let half = (self.side as f64 - 1.0) / 2.0;
        let (u, v) = ((p[0] - half) * self.scale, (p[1] - half) * self.scale);
        // The view is the frame turned back by the roll: a view axis is the frame's turned by it.
        [
            self.centre[0] + self.cos * u - self.sin * v,
            self.centre[1] + self.sin * u + self.cos * v,
        ]
    }

    /// The view point of frame point `p`.
    pub(crate) fn to_view(&self, p: Point) -> Point {
        let (x, y) = (p[0] - self.centre[0], p[1] - self.centre[1]);
        let half = (self.side as f64 - 1.0) / 2.0;
        [
            (self.cos * x + self.sin * y) / self.scale + half,
            (-self.sin * x + self.cos * y) / self.scale + half,
        ]
    }

    /// A square box of the view as the frame's axis-aligned square of the same centre and side (a
    /// face box, which the roll does not change).
    pub(crate) fn box_to_frame(&self, b: &BBox) -> BBox {
        let c = self.to_frame(b.center());
        let half = b.width().max(b.height()) * self.scale / 2.0;
        BBox {
            x0: c[0] - half,
            y0: c[1] - half,
            x1: c[0] + half,
            y1: c[1] + half,
        }
    }

    /// The frame's square box `b` in the view (same centre and side).
    pub(crate) fn box_to_view(&self, b: &BBox) -> BBox {
        let c = self.to_view(b.center());
        let half = b.width().max(b.height()) / self.scale / 2.0;
        BBox {
            x0: c[0] - half,
            y0: c[1] - half,
            x1: c[0] + half,
            y1: c[1] + half,
        }
    }
}

/// The roll of a face (radians) from its 68 points: the angle of the line from the outer corner of
/// one eye to the other's (iBUG 36 and 45), 0 for an upright face.
pub(crate) fn roll_of(points68: &[Point]) -> Option<f64> {
    let (a, b) = (points68.get(36)?, points68.get(45)?);
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    (dx.hypot(dy) > 1e-6).then(|| dy.atan2(dx))
}

/// A face's neighbourhood for the shape predictor, in face boxes.
const FIT_EXTENT: f64 = 2.2;

impl super::Tracker {
    /// dlib's 68 points for the face in the square `rect`, rolled by `roll`: fitted as they are, or
    /// in an upright view when the roll is past [`UPRIGHT_BELOW`].
    pub(super) fn fit_rolled(
        &mut self,
        img: Gray<'_>,
        rect: &BBox,
        roll: f64,
    ) -> Result<Vec<Point>, super::TrackError> {
        if roll.abs() < UPRIGHT_BELOW {
            return self.model.fit(img, rect);
        }
        let buffer = std::mem::take(&mut self.view_buffer);
        let extent = rect.width() * FIT_EXTENT;
        let Some(view) = View::new(img, rect.center(), extent, roll, buffer) else {
            return self.model.fit(img, rect);
        };
        let fitted = match view.gray() {
            Some(gray) => self.model.fit(gray, &view.box_to_view(rect)),
            None => Err(super::TrackError::Image(format!(
                "upright view {0}x{0}",
                view.side
            ))),
        };
        let points = fitted.map(|p| p.into_iter().map(|p| view.to_frame(p)).collect());
        self.view_buffer = view.into_buffer();
        points
    }

    /// The crop check ([`super::Tracker::check_detection`]) of the face in `rect` rolled by `roll`:
    /// the detection as the frame's axis-aligned square of its centre and side.
    pub(super) fn check_rolled(
        &mut self,
        img: Gray<'_>,
        rect: &BBox,
        roll: f64,
    ) -> Result<Option<crate::detect::Detection>, super::TrackError> {
        if roll.abs() < UPRIGHT_BELOW {
            return self.check_detection(img, rect);
        }
        // Room for the check's crop (1.5 boxes) at any angle.
        let extent = rect.width() * super::tracker::CHECK_GROW * std::f64::consts::SQRT_2;
        let buffer = std::mem::take(&mut self.view_buffer);
        let Some(view) = View::new(img, rect.center(), extent, roll, buffer) else {
            return Ok(None);
        };
        let found = match view.gray() {
            Some(gray) => self.check_detection(gray, &view.box_to_view(rect)),
            None => Ok(None),
        };
        let found = found.map(|f| {
            f.map(|d| crate::detect::Detection {
                rect: view.box_to_frame(&d.rect),
                ..d
            })
        });
        self.view_buffer = view.into_buffer();
        found
    }

    /// The roll of [`ACQUIRE_ROLLS`] at which dlib's check finds the face at `square` most strongly,
    /// if it finds it at any.
    pub(super) fn strongest_roll(
        &mut self,
        img: Gray<'_>,
        square: &BBox,
    ) -> Result<Option<f64>, super::TrackError> {
        let mut best: Option<(f64, f64)> = None;
        for roll in ACQUIRE_ROLLS {
            if let Some(d) = self.check_rolled(img, square, roll)? {
                if best.is_none_or(|(s, _)| d.score > s) {
                    best = Some((d.score, roll));
                }
            }
        }
        Ok(best.map(|(_, roll)| roll))
    }

    /// A face found by another detector at `square`, with the roll it was found at: checked at the
    /// last roll seen (0 for a first face). A face that check finds is taken at that roll, unless
    /// dlib's check does not call it a face (score under 0) and does at a quarter or half turn from
    /// it (an upside-down face can pass a weak upright check, with eyes fitted on its mouth). A face
    /// it does not find is checked at the other rolls of [`ACQUIRE_ROLLS`]: the first that dlib
    /// calls a face, else the strongest.
    pub(super) fn acquire(
        &mut self,
        img: Gray<'_>,
        square: &BBox,
    ) -> Result<Option<(crate::detect::Detection, f64)>, super::TrackError> {
        let hint = self.roll_hint;
        let turned = |r: f64| {
            let d = (r - hint).rem_euclid(std::f64::consts::TAU);
            d.min(std::f64::consts::TAU - d)
        };
        let first = self.check_rolled(img, square, hint)?;
        if first.as_ref().is_some_and(|d| d.score >= 0.0) {
            return Ok(first.map(|d| (d, hint)));
        }
        // Weakly found: only a strong check a quarter turn or more away overrides it.
        let others: Vec<f64> = ACQUIRE_ROLLS
            .into_iter()
            .filter(|&r| match first {
                Some(_) => turned(r) > std::f64::consts::FRAC_PI_2 - 0.1,
                None => turned(r) >= UPRIGHT_BELOW,
            })
            .collect();
        let mut best = first.map(|d| (d, hint));
        for roll in others {
            if let Some(d) = self.check_rolled(img, square, roll)? {
                if d.score >= 0.0 {
                    return Ok(Some((d, roll)));
                }
                // A weak face at the last roll stays unless a strong one overrides it.
                let stronger = best
                    .as_ref()
                    .is_none_or(|(b, _)| first.is_none() && d.score > b.score);
                if stronger {
                    best = Some((d, roll));
                }
            }
        }
        Ok(best)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn view_and_frame_coordinates_are_inverse_and_a_pixel_lands_where_mapped() {
        // A frame with one bright pixel; the view turned by 60° about a point near it.
        let (w, h) = (200, 160);
        let mut data = vec![0u8; w * h];
        let (px, py) = (130usize, 70usize);
        data[py * w + px] = 255;
        let img = Gray::new(&data, w, h, w).unwrap();
        let v = View::new(img, [110.0, 80.0], 90.0, 60f64.to_radians(), Vec::new()).unwrap();
        for p in [[0.0, 0.0], [12.5, 70.25], [89.0, 3.0]] {
            let q = v.to_view(v.to_frame(p));
            assert!((q[0] - p[0]).abs() < 1e-9 && (q[1] - p[1]).abs() < 1e-9);
        }
        // The brightest view pixel is where the bright frame pixel maps.
        let (i, _) = v.pixels.iter().enumerate().max_by_key(|(_, &p)| p).unwrap();
        let (vi, vj) = ((i % v.side) as f64, (i / v.side) as f64);
        let q = v.to_view([px as f64, py as f64]);
        assert!(
            (q[0] - vi).abs() <= 1.0 && (q[1] - vj).abs() <= 1.0,
            "{q:?} vs {vi},{vj}"
        );
    }

    #[test]
    fn a_face_rolled_by_an_angle_is_upright_in_its_view() {
        // The eye corners of a face rolled 90° clockwise: the right-hand corner below the left.
        let mut pts = vec![[0.0, 0.0]; 68];
        pts[36] = [100.0, 100.0];
        pts[45] = [100.0, 160.0];
        let roll = roll_of(&pts).unwrap();
        assert!((roll - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
        let data = vec![0u8; 300 * 300];
        let img = Gray::new(&data, 300, 300, 300).unwrap();
        let v = View::new(img, [100.0, 130.0], 120.0, roll, Vec::new()).unwrap();
        let (a, b) = (v.to_view(pts[36]), v.to_view(pts[45]));
        assert!((a[1] - b[1]).abs() < 1e-9 && b[0] > a[0], "{a:?} {b:?}");
    }
}
