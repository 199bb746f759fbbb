//! Adjustments of the transferred shape where a per-triangle transfer falls short of what the face
//! did (see docs/ARCHITECTURE.md, 'Shape transfer'):
//!
//! - **Lips that cross.** A source whose lips press together more than at its neutral pushes the
//!   target's inner lips past each other; they meet instead ([`uncross_lips`]).
//! - **Blinks.** Landmark trackers do not close the lids of a closed eye: on the Obama clips a
//!   fully closed eye keeps about 40% of its neutral opening (dlib's 68 points, OpenFace layout).
//!   Transferred as it is, the target's eye then stays partly open through every blink: a staring
//!   look. So when the source's eye is below [`BLINK_KNEE`] of its neutral opening, the target's
//!   transferred opening is scaled by [`blink_ramp`], from 1 at the knee to 0 (shut) at
//!   [`BLINK_CLOSED`] ([`close_blinks`]); above the knee the transfer is left as it is.

use crate::geometry::neutral::{down_axis, INNER_LIPS, LIDS};
use crate::Point;

/// An eye at or below this share of its neutral opening (in the source's landmarks) is closed.
pub const BLINK_CLOSED: f64 = 0.4;
/// Above this share of its neutral opening, an eye is transferred as it is.
pub const BLINK_KNEE: f64 = 0.75;

fn along(a: Point, b: Point, down: Point) -> f64 {
    (b[0] - a[0]) * down[0] + (b[1] - a[1]) * down[1]
}

/// Lips that the transfer has pushed past each other meet instead: each inner-lip pair whose lower
/// point is above its upper one along `down` is moved to their midpoint.
pub(crate) fn uncross_lips(shape: &mut [Point], down: Point) {
    if shape.len() < crate::N_POINTS {
        return;
    }
    for (u, l) in INNER_LIPS {
        if along(shape[u], shape[l], down) < 0.0 {
            let mid = [
                0.5 * (shape[u][0] + shape[l][0]),
                0.5 * (shape[u][1] + shape[l][1]),
            ];
            shape[u] = mid;
            shape[l] = mid;
        }
    }
}

/// The neutral lid openings (per lid pair) of the source and the target, and the source's axis.
#[derive(Debug, Clone)]
pub(crate) struct Lids {
    source_down: Point,
    source: [f64; 4],
    target: [f64; 4],
}

impl Lids {
    pub(crate) fn new(source_neutral: &[Point], target_neutral: &[Point]) -> Lids {
        let gaps = |s: &[Point], down: Point| {
            let mut g = [0.0; 4];
            if s.len() >= crate::N_POINTS {
                for (k, &(u, l)) in LIDS.iter().enumerate() {
                    g[k] = along(s[u], s[l], down);
                }
            }
            g
        };
        let source_down = down_axis(source_neutral).unwrap_or([0.0, 1.0]);
        let target_down = down_axis(target_neutral).unwrap_or([0.0, 1.0]);
        Lids {
            source_down,
            source: gaps(source_neutral, source_down),
            target: gaps(target_neutral, target_down),
        }
    }
}

/// The share of its transferred opening that a target eye keeps when the source's shows `r` of its
/// neutral opening (see the module docs): 1 at [`BLINK_KNEE`] and above, 0 at [`BLINK_CLOSED`] and
/// below, linear between.
pub fn blink_ramp(r: f64) -> f64 {
    ((r - BLINK_CLOSED) / (BLINK_KNEE - BLINK_CLOSED)).clamp(0.0, 1.0)
}

/// Closes the target's eyes as far as the source's blink goes (see the module docs). `source` is
/// the source frame in its neutral's pose; `shape` the transferred target shape.
pub(crate) fn close_blinks(shape: &mut [Point], source: &[Point], lids: &Lids, down: Point) {
    if shape.len() < crate::N_POINTS || source.len() < crate::N_POINTS {
        return;
    }
    for eye in [&LIDS[..2], &LIDS[2..]] {
        let offset = if eye[0].0 == LIDS[0].0 { 0 } else { 2 };
        let neutral: f64 = lids.source[offset] + lids.source[offset + 1];
        if neutral <= 0.0 || lids.target[offset] + lids.target[offset + 1] <= 0.0 {
            continue;
        }
        let open: f64 = eye
            .iter()
            .map(|&(u, l)| along(source[u], source[l], lids.source_down))
            .sum();
        let r = open / neutral;
        if r >= BLINK_KNEE {
            continue;
        }
        let keep = blink_ramp(r);
        for &(u, l) in eye {
            let now = along(shape[u], shape[l], down);
            let goal = now.max(0.0) * keep;
            // Each lid moves half of the way to the goal opening, along the face's axis.
            let half = 0.5 * (now - goal);
            for (i, sign) in [(u, 1.0), (l, -1.0)] {
                shape[i][0] += sign * half * down[0];
                shape[i][1] += sign * half * down[1];
            }
        }
    }
}

#[cfg(test)]
mod tests;
