use super::*;
use crate::geometry::reference::neutral_66;

#[test]
fn crossed_lips_meet_and_open_ones_are_left() {
    let mut s = neutral_66();
    let down = down_axis(&s).unwrap();
    assert!(down[0].abs() < 1e-9 && (down[1] - 1.0).abs() < 1e-9);
    // Pair (61, 64) crossed by 0.01; pair (60, 65) open by 0.03; pair (62, 63) as it is.
    s[64][1] = s[61][1] - 0.01;
    s[65][1] = s[60][1] + 0.03;
    let before = s.clone();
    uncross_lips(&mut s, down);
    assert_eq!(s[61], s[64]);
    assert!((s[61][1] - (before[61][1] - 0.005)).abs() < 1e-12);
    assert_eq!((s[60], s[65]), (before[60], before[65]));
    assert_eq!((s[62], s[63]), (before[62], before[63]));
}

#[test]
fn the_blink_ramp_shuts_at_its_floor_and_is_continuous_at_its_knee() {
    assert_eq!(blink_ramp(0.1), 0.0);
    assert_eq!(blink_ramp(BLINK_CLOSED), 0.0);
    assert!((blink_ramp(BLINK_KNEE - 1e-9) - 1.0).abs() < 1e-6);
    assert_eq!(blink_ramp(0.9), 1.0);
    assert_eq!(blink_ramp(1.3), 1.0);
    assert!((blink_ramp(0.5) - 0.1 / 0.35).abs() < 1e-12);
    // Monotonic.
    let v: Vec<f64> = (0..=100).map(|i| blink_ramp(i as f64 / 80.0)).collect();
    assert!(v.windows(2).all(|w| w[1] >= w[0]));
}

/// The lid openings of a shape along its own axis, per lid pair.
fn gaps(s: &[Point]) -> Vec<f64> {
    let down = down_axis(s).unwrap();
    LIDS.iter().map(|&(u, l)| along(s[u], s[l], down)).collect()
}

/// `s` with its left eye's lids brought to `share` of their opening.
fn with_eye(s: &[Point], share: f64, left: bool) -> Vec<Point> {
    let mut s = s.to_vec();
    let pairs = if left { &LIDS[..2] } else { &LIDS[2..] };
    for &(u, l) in pairs {
        let mid = 0.5 * (s[u][1] + s[l][1]);
        let half = 0.5 * (s[l][1] - s[u][1]) * share;
        s[u][1] = mid - half;
        s[l][1] = mid + half;
    }
    s
}

#[test]
fn a_closed_source_eye_closes_the_target_eye_fully_and_an_open_one_is_left() {
    let source = neutral_66();
    // A target with larger eyes, scaled and rotated (its own axis).
    let target: Vec<Point> = with_eye(&with_eye(&source, 1.4, true), 1.4, false)
        .iter()
        .map(|p| {
            [
                200.0 * (p[0] * 0.96 - p[1] * 0.28),
                200.0 * (p[0] * 0.28 + p[1] * 0.96),
            ]
        })
        .collect();
    let lids = Lids::new(&source, &target);
    let down = down_axis(&target).unwrap();
    // The source's left eye at 40% (closed in the landmarks), its right one at 90%; the transfer
    // gave the target 40% and 90% of its own.
    let frame = with_eye(&with_eye(&source, 0.4, true), 0.9, false);
    let mut shape = target.clone();
    let t0 = gaps(&target);
    // Bring the target's eyes to 40% / 90% along its own axis.
    for (k, &(u, l)) in LIDS.iter().enumerate() {
        let share = if k < 2 { 0.4 } else { 0.9 };
        let shrink = 0.5 * t0[k] * (1.0 - share);
        for (i, sign) in [(u, 1.0), (l, -1.0)] {
            shape[i][0] += sign * shrink * down[0];
            shape[i][1] += sign * shrink * down[1];
        }
    }
    let right_before: Vec<Point> = (42..48).map(|i| shape[i]).collect();
    close_blinks(&mut shape, &frame, &lids, down);
    let g = gaps(&shape);
    assert!(
        g[0].abs() < 1e-9 && g[1].abs() < 1e-9,
        "left eye closed: {g:?}"
    );
    let right_after: Vec<Point> = (42..48).map(|i| shape[i]).collect();
    assert_eq!(
        right_before, right_after,
        "the open eye is left as the transfer made it"
    );
    // Part of the way down the ramp: the target keeps blink_ramp(r) of its transferred opening
    // (here its whole neutral opening).
    let half = with_eye(&source, 0.6, true);
    let mut shape = target.clone();
    close_blinks(&mut shape, &half, &lids, down);
    let g = gaps(&shape);
    let want = blink_ramp(0.6);
    assert!(
        (g[0] / t0[0] - want).abs() < 1e-9 && (g[1] / t0[1] - want).abs() < 1e-9,
        "{g:?} vs {t0:?}"
    );
}
