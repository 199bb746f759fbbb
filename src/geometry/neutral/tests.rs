use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::geometry::reference::neutral_66;

fn truth() -> Vec<Point> {
    neutral_66()
        .iter()
        .map(|p| [p[0] * 150.0 + 300.0, p[1] * 150.0 + 200.0])
        .collect()
}

fn random_pose(rng: &mut ChaCha8Rng) -> Similarity {
    let angle: f64 = rng.gen_range(-0.25..0.25);
    let scale: f64 = rng.gen_range(0.8..1.25);
    Similarity {
        a: scale * angle.cos(),
        b: scale * angle.sin(),
        tx: rng.gen_range(-40.0..40.0),
        ty: rng.gen_range(-40.0..40.0),
    }
}

/// Opens the mouth by `open` px: the lower lip and, by 0.6 of it, the chin drop.
fn open_mouth(s: &mut [Point], open: f64) {
    for i in [63, 64, 65, 55, 56, 57, 58, 59] {
        s[i][1] += open;
    }
    for p in s[5..=11].iter_mut() {
        p[1] += open * 0.6;
    }
}

/// A talking face: the mouth open in 70% of the frames (lower lip and chin dropped), the brows raised
/// in 35%, a blink in 10%, each frame at a random pose with ±0.3 px of noise.
fn talking(rng: &mut ChaCha8Rng, frames: usize) -> Vec<Vec<Point>> {
    let rest = truth();
    (0..frames)
        .map(|_| {
            let mut s = rest.clone();
            if rng.gen_bool(0.7) {
                open_mouth(&mut s, rng.gen_range(6.0..28.0));
            }
            if rng.gen_bool(0.35) {
                let up = rng.gen_range(3.0..9.0);
                for i in BROWS {
                    s[i][1] -= up;
                }
            }
            if rng.gen_bool(0.1) {
                for &(u, l) in &LIDS {
                    s[u][1] = s[l][1];
                }
            }
            for p in s.iter_mut() {
                p[0] += rng.gen_range(-0.3..0.3);
                p[1] += rng.gen_range(-0.3..0.3);
            }
            random_pose(rng).apply_all(&s)
        })
        .collect()
}

/// The estimate brought to the truth's frame by a similarity on the stable points.
fn in_truth_frame(estimate: &[Point]) -> Vec<Point> {
    Similarity::fit(estimate, &truth(), Some(STABLE_POINTS))
        .unwrap()
        .apply_all(estimate)
}

#[test]
fn the_talking_neutral_has_the_mouth_closed_the_brows_at_rest_and_the_eyes_open() {
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let shapes = talking(&mut rng, 300);
    let refs: Vec<&[Point]> = shapes.iter().map(|s| s.as_slice()).collect();
    let rest = actions(&truth()).unwrap();
    let est = actions(&in_truth_frame(&estimate_talking_neutral(&refs).unwrap())).unwrap();
    let iod_px = 0.02; // about 2 px of a 100 px inter-ocular distance
    assert!((est.0 - rest.0).abs() < iod_px, "mouth {est:?} vs {rest:?}");
    assert!((est.1 - rest.1).abs() < iod_px, "eyes {est:?} vs {rest:?}");
    assert!((est.2 - rest.2).abs() < iod_px, "brows {est:?} vs {rest:?}");
    // The whole shape is the rest shape within the noise and the band's spread.
    let err = crate::geometry::mean_displacement(
        &in_truth_frame(&estimate_talking_neutral(&refs).unwrap()),
        &truth(),
    );
    assert!(err < 1.0, "mean displacement {err}");
    // The median shape, for comparison, has the mouth half open: the reason for this estimator.
    let med = actions(&in_truth_frame(&estimate_neutral(&refs).unwrap())).unwrap();
    assert!(
        med.0 - rest.0 > 0.06,
        "median mouth {med:?} vs rest {rest:?}"
    );
}

#[test]
fn the_estimate_follows_the_pose_of_the_first_shape_and_not_the_others() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let shapes = talking(&mut rng, 120);
    let refs: Vec<&[Point]> = shapes.iter().map(|s| s.as_slice()).collect();
    let a = estimate_talking_neutral(&refs).unwrap();
    // The same frames at another set of poses, the first kept: the same estimate.
    let mut moved: Vec<Vec<Point>> = vec![shapes[0].clone()];
    moved.extend(
        shapes[1..]
            .iter()
            .map(|s| random_pose(&mut rng).apply_all(s)),
    );
    let refs: Vec<&[Point]> = moved.iter().map(|s| s.as_slice()).collect();
    let b = estimate_talking_neutral(&refs).unwrap();
    assert!(crate::geometry::mean_displacement(&a, &b) < 0.3);
}

#[test]
fn few_or_bad_frames() {
    assert!(estimate_talking_neutral(&[]).is_none());
    let one = truth();
    let est = estimate_talking_neutral(&[&one]).unwrap();
    assert!(crate::geometry::mean_displacement(&est, &one) < 1e-9);
    let mut bad = truth();
    bad[3] = [f64::NAN, 0.0];
    let est = estimate_talking_neutral(&[&one, &bad, &one]).unwrap();
    assert!(est.iter().all(|p| p[0].is_finite() && p[1].is_finite()));
}

#[test]
fn the_band_picks_the_frames_between_its_percentiles() {
    let actions: Vec<f64> = (0..100).rev().map(f64::from).collect();
    let mut low = in_band(&actions, (0.0, 0.15));
    low.sort();
    // Values 0..=14 are at indices 99..=85.
    assert_eq!(low, (85..100).collect::<Vec<_>>());
    let mid = in_band(&actions, (0.2, 0.9));
    assert_eq!(mid.len(), 70);
    assert!(mid.iter().all(|&i| (20.0..90.0).contains(&actions[i])));
    // Too few frames in the band: the MIN_FRAMES nearest its middle; fewer frames than that: all.
    assert_eq!(
        in_band(&[5.0, 1.0, 3.0, 2.0, 4.0], (0.0, 0.15)).len(),
        MIN_FRAMES
    );
    assert_eq!(in_band(&[1.0, 2.0], (0.0, 0.15)).len(), 2);
    assert_eq!(in_band(&[1.0], (0.5, 0.6)), vec![0]);
}

#[test]
fn a_neutral_whose_regions_would_fold_the_mesh_is_the_median_shape() {
    // Two sets of frames that disagree about the jaw's side: the closed-mouth frames (15%) have
    // point 14 pushed across point 13, so that the region estimate would fold the mesh there.
    let rest = truth();
    let mut shapes = Vec::new();
    for i in 0..40 {
        let mut s = rest.clone();
        if i % 7 == 0 {
            // Closed mouth, and the jaw's right side folded over.
            let (a, b) = (s[13], s[14]);
            s[13] = b;
            s[14] = a;
        } else {
            for k in [63, 64, 65, 55, 56, 57, 58, 59] {
                s[k][1] += 20.0;
            }
        }
        shapes.push(s);
    }
    let refs: Vec<&[Point]> = shapes.iter().map(|s| s.as_slice()).collect();
    let est = estimate_talking_neutral(&refs).unwrap();
    let med = estimate_neutral(&refs).unwrap();
    assert!(
        folds(&shapes[0], &rest),
        "the test's closed frames fold the mesh"
    );
    assert_eq!(est, med);
}

#[test]
fn a_turn_of_the_head_in_the_closed_mouth_frames_does_not_move_the_neutral_jaw() {
    // A talking face whose head turns from frame to frame: the jaw's outline slides across the face
    // (up to ±15 px against the eyes and nose, which a similarity cannot remove), independently of
    // the mouth. The closed-mouth frames are few, so their median keeps their turn; the neutral's
    // jaw must instead be the clip's, with the mouth closed.
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let rest = truth();
    let shapes: Vec<Vec<Point>> = (0..300)
        .map(|_| {
            let mut s = rest.clone();
            if rng.gen_bool(0.85) {
                open_mouth(&mut s, rng.gen_range(6.0..28.0));
            }
            let turn = rng.gen_range(-15.0..15.0);
            for p in s[0..=16].iter_mut() {
                p[0] += turn;
            }
            random_pose(&mut rng).apply_all(&s)
        })
        .collect();
    let refs: Vec<&[Point]> = shapes.iter().map(|s| s.as_slice()).collect();
    let est = in_truth_frame(&estimate_talking_neutral(&refs).unwrap());
    let jaw_err = |s: &[Point]| (0..=16).map(|i| (s[i][0] - rest[i][0]).abs()).sum::<f64>() / 17.0;
    // The chin is where a closed mouth puts it.
    let chin = (5..=11)
        .map(|i| (est[i][1] - rest[i][1]).abs())
        .sum::<f64>()
        / 7.0;
    // What the median of the closed frames alone gives (the estimator before): their turn stays.
    let shut = actions(&rest).unwrap().0 + 0.02;
    let closed: Vec<&[Point]> = refs
        .iter()
        .copied()
        .filter(|s| actions(s).unwrap().0 < shut)
        .collect();
    assert!(
        (20..80).contains(&closed.len()),
        "{} closed frames",
        closed.len()
    );
    let band = in_truth_frame(&estimate_neutral(&closed).unwrap());
    assert!(jaw_err(&est) < 0.5, "jaw across {:.2} px", jaw_err(&est));
    assert!(chin < 1.0, "chin {chin:.2} px");
    assert!(
        jaw_err(&band) > 1.5 * jaw_err(&est),
        "the closed frames' median {:.2} px, the estimate {:.2} px",
        jaw_err(&band),
        jaw_err(&est)
    );
}
