//! Faces that move faster than their box follows: a face that crosses the frame at more than about
//! 1,000 px/s is a box width or more away at each search, so each search finds it where no face is
//! followed. Taken as a new face each time, it would be covered only near the places the searches
//! saw it, and left between them.
//!
//! Instead, a detection that matches no followed face is *linked* to a followed face that this
//! search did not find, whose own tracker has lost it (not confident), of about its size, and near
//! enough to have moved there since it was last seen: at most [`LINK_REACH`] of its widths a frame.
//! The face keeps its id and gets the velocity of that move; its path is covered in the frames
//! between the two sightings (and extrapolated to the frame tracked, and a search's interval back):
//! [`path_covers`]. Until the next search, a face followed by its box covers everything from where it
//! was seen to where its velocity takes it ([`swept`]). Fail-closed: two people, one lost and one
//! appearing near it, are linked too, and the background between them is filled for a few frames.

use crate::geometry::BBox;

/// The farthest a face may have moved between two sightings, in its widths a frame (45 widths a
/// second at 30 fps: a whip pan; a detection box is narrower than the face, so 1.0 missed a
/// 50-px face at 50 px a frame).
pub(crate) const LINK_REACH: f64 = 1.5;

/// The sizes of two sightings of one face differ by at most this factor.
const LINK_SIZE: f64 = 1.6;

/// Path boxes are the face's box grown by this factor, and padded by a frame's move each side.
const PATH_GROW: f64 = 1.5;

/// Below this speed (in face widths a frame) a face is taken as still: its box is not moved.
const STILL: f64 = 0.05;

/// A velocity in pixels a frame.
pub(crate) type Velocity = [f64; 2];

/// The velocity of a face seen at `from` in frame `f0` and at `to` in frame `f1`, when it can be
/// the same face (near enough, about the same size); `f1 > f0`.
pub(crate) fn link(from: &BBox, f0: u64, to: &BBox, f1: u64) -> Option<Velocity> {
    let (a, b) = (from.width().max(1e-9), to.width().max(1e-9));
    if a.max(b) > LINK_SIZE * a.min(b) {
        return None;
    }
    velocity(from, f0, to, f1).filter(|v| v[0].hypot(v[1]) <= LINK_REACH * a)
}

/// The velocity of a box's centre from `from` in frame `f0` to `to` in frame `f1`; `f1 > f0`.
fn velocity(from: &BBox, f0: u64, to: &BBox, f1: u64) -> Option<Velocity> {
    let dt = f1.checked_sub(f0).filter(|&d| d > 0)? as f64;
    let ([x0, y0], [x1, y1]) = (from.center(), to.center());
    Some([(x1 - x0) / dt, (y1 - y0) / dt])
}

/// The velocity to keep after a sighting that matched a followed face (the box moved from `from` in
/// frame `f0` to `to` in `f1`): zero for a face that moves less than [`STILL`].
pub(crate) fn updated(from: &BBox, f0: u64, to: &BBox, f1: u64) -> Velocity {
    velocity(from, f0, to, f1)
        .filter(|v| v[0].hypot(v[1]) >= STILL * from.width())
        .unwrap_or([0.0; 2])
}

/// Everything a face seen at `found` and moving at `v` may cover `frames` frames later: the box
/// swept from its sighting to where the velocity takes it, padded by a frame's move.
pub(crate) fn swept(found: &BBox, v: Velocity, frames: u64) -> BBox {
    if v == [0.0; 2] {
        return *found;
    }
    let t = frames as f64;
    found
        .union(&found.shifted(v[0] * t, v[1] * t))
        .padded(v[0].abs(), v[1].abs())
}

/// The boxes to cover for a face that moved from `from` (frame `f0`) to `to` (frame `f1`): in each
/// frame from `f0 - back` to `now`, its place on the straight line through the two (extrapolated
/// outside them), grown and padded by a frame's move; boxes wholly outside the `w × h` frame are left
/// out. (frame, box) pairs.
pub(crate) fn path_covers(
    (from, f0): (&BBox, u64),
    (to, f1): (&BBox, u64),
    back: u64,
    now: u64,
    (w, h): (usize, usize),
) -> Vec<(u64, BBox)> {
    let dt = f1.saturating_sub(f0).max(1) as f64;
    let ([x0, y0], [x1, y1]) = (from.center(), to.center());
    let (vx, vy) = ((x1 - x0) / dt, (y1 - y0) / dt);
    let (sw, sh) = (
        (to.width() - from.width()) / dt,
        (to.height() - from.height()) / dt,
    );
    (f0.saturating_sub(back).max(1)..=now)
        .filter_map(|i| {
            let t = i as f64 - f0 as f64;
            let (cx, cy) = (x0 + vx * t, y0 + vy * t);
            let (hw, hh) = (
                (from.width() + sw * t).max(1.0) / 2.0,
                (from.height() + sh * t).max(1.0) / 2.0,
            );
            let b = BBox {
                x0: cx - hw,
                y0: cy - hh,
                x1: cx + hw,
                y1: cy + hh,
            }
            .grown(PATH_GROW)
            .padded(vx.abs(), vy.abs());
            b.clipped(w, h).map(|_| (i, b))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn b(x: f64, y: f64, s: f64) -> BBox {
        BBox {
            x0: x,
            y0: y,
            x1: x + s,
            y1: y + s,
        }
    }

    #[test]
    fn a_face_is_linked_within_its_reach_and_size() {
        // 75 px, 500 px on in 5 frames: 1.33 widths a frame.
        let v = link(&b(100.0, 200.0, 75.0), 6, &b(600.0, 200.0, 75.0), 11).unwrap();
        assert!((v[0] - 100.0).abs() < 1e-9 && v[1].abs() < 1e-9);
        // 600 px in 5 frames is more than the reach (1.6 widths a frame); twice the size is
        // another face.
        assert!(link(&b(100.0, 200.0, 75.0), 6, &b(700.0, 200.0, 75.0), 11).is_none());
        assert!(link(&b(100.0, 200.0, 75.0), 6, &b(150.0, 200.0, 150.0), 11).is_none());
        assert!(link(&b(100.0, 200.0, 75.0), 11, &b(150.0, 200.0, 75.0), 11).is_none());
    }

    #[test]
    fn the_path_passes_through_both_sightings_and_covers_every_frame_between() {
        let (from, to) = (b(100.0, 200.0, 80.0), b(400.0, 200.0, 80.0));
        let covers = path_covers((&from, 6), (&to, 11), 5, 16, (1280, 720));
        // Frame 1 is wholly left of the frame (centre at -160, 240 px wide): left out.
        assert_eq!(
            covers.iter().map(|c| c.0).collect::<Vec<_>>(),
            (2..=16).collect::<Vec<_>>()
        );
        for &(i, c) in &covers {
            // The face moves 60 px a frame: at frame i its box is from shifted by 60 (i - 6).
            let truth = from.shifted(60.0 * (i as f64 - 6.0), 0.0);
            assert!(
                c.x0 <= truth.x0 && c.x1 >= truth.x1 && c.y0 <= truth.y0 && c.y1 >= truth.y1,
                "frame {i}: {c:?} does not hold {truth:?}"
            );
            // And no more than the grown box and a frame's move each side.
            assert!(c.width() <= 80.0 * PATH_GROW + 120.0 + 1e-9);
        }
        // Boxes wholly outside the frame are left out.
        let off = path_covers((&from, 6), (&to, 11), 0, 40, (1280, 720));
        assert!(off.iter().all(|(_, c)| c.x0 < 1280.0));
        assert!(off.len() < 35);
    }

    #[test]
    fn a_still_face_keeps_its_box_and_a_moving_one_sweeps_its_path() {
        let f = b(100.0, 100.0, 100.0);
        assert_eq!(updated(&f, 1, &f.shifted(3.0, 0.0), 6), [0.0; 2]);
        let v = updated(&f, 1, &f.shifted(100.0, 0.0), 6);
        assert_eq!(v, [20.0, 0.0]);
        assert_eq!(swept(&f, [0.0; 2], 5), f);
        let s = swept(&f, v, 5);
        assert_eq!((s.x0, s.x1, s.y0, s.y1), (80.0, 320.0, 100.0, 200.0));
    }
}
