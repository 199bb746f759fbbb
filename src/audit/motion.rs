//! Expression kept: four facial actions measured from landmarks, and how the output's follow the
//! original's.
//!
//! Each action is a distance between landmarks (68-point iBUG order) divided by the inter-ocular
//! distance (outer eye corners 36 and 45) of the same face in the same frame, so that the original
//! and a target of another size compare:
//! - `mouth_open`: the inner lips' midpoints (62, 66);
//! - `mouth_width`: the mouth corners (48, 54);
//! - `brow_raise`: each brow's five points (17–21, 22–26) to its eye's centre (the midpoint of the
//!   eye's corners), averaged;
//! - `eye_open`: each eye's two lid pairs (37–41, 38–40; 43–47, 44–46), averaged.
//!
//! Over a face's frames: the Pearson correlation of the output's series with the original's, and the
//! gain (the output's standard deviation over the original's: 1 means it moves as much). The
//! expression error compares deformations, not faces (the target's face has other proportions):
//! each shape is aligned by a similarity on the stable points (eye corners, nose bridge) to its own
//! video's neutral (the median shape, [`estimate_neutral`]); its deformation is the aligned shape
//! minus that neutral, in the neutral's inter-ocular units; the error of a frame is the mean distance
//! between the two videos' deformations over the 66 points of the paper's scheme. A face that never
//! moved would score the original's mean deformation (`still`), which gives the error its scale.
//! Jitter is the mean second difference of the stable points between consecutive sampled frames,
//! in inter-ocular units.

use serde::Serialize;

use crate::geometry::pose::{estimate_neutral, Similarity, STABLE_POINTS};
use crate::landmarks::to_paper66;
use crate::Point;

/// The four actions, in the order of [`ACTION_NAMES`].
pub type Actions = [f64; 4];

/// The actions' names as the report writes them.
pub const ACTION_NAMES: [&str; 4] = ["mouth_open", "mouth_width", "brow_raise", "eye_open"];

/// One value per action, as the report writes it (`null` where it cannot be computed).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct PerAction {
    pub mouth_open: Option<f64>,
    pub mouth_width: Option<f64>,
    pub brow_raise: Option<f64>,
    pub eye_open: Option<f64>,
}

impl PerAction {
    pub fn from_fn(mut f: impl FnMut(usize) -> Option<f64>) -> PerAction {
        PerAction {
            mouth_open: f(0),
            mouth_width: f(1),
            brow_raise: f(2),
            eye_open: f(3),
        }
    }

    pub fn get(&self, k: usize) -> Option<f64> {
        [
            self.mouth_open,
            self.mouth_width,
            self.brow_raise,
            self.eye_open,
        ]
        .get(k)
        .copied()
        .flatten()
    }
}

fn dist(a: Point, b: Point) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

fn mid(a: Point, b: Point) -> Point {
    [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0]
}

/// The inter-ocular distance of a 68-point face (outer eye corners).
pub fn iod(p: &[Point; 68]) -> f64 {
    dist(p[36], p[45])
}

/// The four actions of a face (`None` when its eyes coincide or a value is not finite).
pub fn actions(p: &[Point; 68]) -> Option<Actions> {
    let d = iod(p);
    if !(d.is_finite() && d > 1e-6) {
        return None;
    }
    let (right, left) = (mid(p[36], p[39]), mid(p[42], p[45]));
    let brow = (17..22).map(|i| dist(p[i], right)).sum::<f64>()
        + (22..27).map(|i| dist(p[i], left)).sum::<f64>();
    let eye = dist(p[37], p[41]) + dist(p[38], p[40]) + dist(p[43], p[47]) + dist(p[44], p[46]);
    let a = [
        dist(p[62], p[66]) / d,
        dist(p[48], p[54]) / d,
        brow / 10.0 / d,
        eye / 4.0 / d,
    ];
    a.iter().all(|v| v.is_finite()).then_some(a)
}

/// Pearson's correlation of two series (`None` with fewer than 3 values or a constant series).
pub fn pearson(a: &[f64], b: &[f64]) -> Option<f64> {
    let n = a.len().min(b.len());
    if n < 3 {
        return None;
    }
    let (ma, mb) = (mean(&a[..n]), mean(&b[..n]));
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for i in 0..n {
        let (x, y) = (a[i] - ma, b[i] - mb);
        sab += x * y;
        saa += x * x;
        sbb += y * y;
    }
    let den = (saa * sbb).sqrt();
    (den > 1e-15 * n as f64).then(|| (sab / den).clamp(-1.0, 1.0))
}

/// The output's standard deviation over the original's (`None` with fewer than 3 values or an
/// original that does not move).
pub fn gain(original: &[f64], output: &[f64]) -> Option<f64> {
    let n = original.len().min(output.len());
    if n < 3 {
        return None;
    }
    let (so, su) = (std(&original[..n]), std(&output[..n]));
    (so > 1e-9).then(|| su / so)
}

pub fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

fn std(v: &[f64]) -> f64 {
    let m = mean(v);
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

/// The median (`None` for an empty slice; NaNs are left out).
pub fn median(v: &[f64]) -> Option<f64> {
    let mut s: Vec<f64> = v.iter().copied().filter(|x| !x.is_nan()).collect();
    if s.is_empty() {
        return None;
    }
    s.sort_by(f64::total_cmp);
    let n = s.len();
    Some(if n % 2 == 1 {
        s[n / 2]
    } else {
        (s[n / 2 - 1] + s[n / 2]) / 2.0
    })
}

/// A face's deformations (aligned shape minus neutral, in the neutral's inter-ocular units and
/// orientation: its outer eye corners on a horizontal line), one per shape; `None` for shapes that
/// cannot be aligned.
fn deformations(shapes: &[Vec<Point>]) -> Vec<Option<Vec<Point>>> {
    let refs: Vec<&[Point]> = shapes.iter().map(|s| s.as_slice()).collect();
    // The neutral in a canonical frame (outer eye corners at (0, 0) and (1, 0)), so that both
    // videos' deformations are measured in the same orientation and units.
    let canonical = estimate_neutral(&refs).and_then(|n| {
        let eyes = [n[36], n[45]];
        let c = Similarity::fit(&eyes, &[[0.0, 0.0], [1.0, 0.0]], None)?;
        Some(c.apply_all(&n))
    });
    let Some(neutral) = canonical else {
        return vec![None; shapes.len()];
    };
    shapes
        .iter()
        .map(|s| {
            let sim = Similarity::fit(s, &neutral, Some(STABLE_POINTS))?;
            Some(
                sim.apply_all(s)
                    .iter()
                    .zip(&neutral)
                    .map(|(p, q)| [p[0] - q[0], p[1] - q[1]])
                    .collect(),
            )
        })
        .collect()
}

/// The expression error of each frame where both deformations exist, and the `still` error (the
/// original's deformation against none) of the same frames.
pub fn expression_errors(original: &[[Point; 68]], output: &[[Point; 68]]) -> (Vec<f64>, Vec<f64>) {
    let to66 = |v: &[[Point; 68]]| -> Vec<Vec<Point>> {
        v.iter()
            .map(|p| to_paper66(p).unwrap_or_default())
            .collect()
    };
    let (a, b) = (deformations(&to66(original)), deformations(&to66(output)));
    let (mut err, mut still) = (Vec::new(), Vec::new());
    for (da, db) in a.iter().zip(&b) {
        if let (Some(da), Some(db)) = (da, db) {
            err.push(mean(
                &da[17..]
                    .iter()
                    .zip(&db[17..])
                    .map(|(p, q)| dist(*p, *q))
                    .collect::<Vec<_>>(),
            ));
            still.push(mean(
                &da[17..]
                    .iter()
                    .map(|p| p[0].hypot(p[1]))
                    .collect::<Vec<_>>(),
            ));
        }
    }
    (err, still)
}

/// The mean second difference of the stable points over runs of three consecutive samples (`frames`
/// are the samples' frame indices, `step` the sampling step), in inter-ocular units; `None` without
/// any such run.
pub fn jitter(frames: &[u64], shapes: &[[Point; 68]], step: u64) -> Option<f64> {
    let mut sum = 0.0;
    let mut n = 0usize;
    for i in 1..frames.len().min(shapes.len()).saturating_sub(1) {
        if frames[i] != frames[i - 1] + step || frames[i + 1] != frames[i] + step {
            continue;
        }
        let d = iod(&shapes[i]);
        if d.is_nan() || d <= 1e-6 {
            continue;
        }
        // STABLE_POINTS are 66-scheme indices below 60: the same points in the 68 scheme.
        for &k in STABLE_POINTS {
            let (a, b, c) = (shapes[i - 1][k], shapes[i][k], shapes[i + 1][k]);
            let j = (a[0] - 2.0 * b[0] + c[0]).hypot(a[1] - 2.0 * b[1] + c[1]) / d;
            if j.is_finite() {
                sum += j;
                n += 1;
            }
        }
    }
    (n > 0).then(|| sum / n as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::reference::neutral_66;
    use crate::landmarks::to_ibug68;

    fn face68(scale: f64, dx: f64, open: f64) -> [Point; 68] {
        let mut p: Vec<Point> = to_ibug68(&neutral_66())
            .iter()
            .map(|q| [q[0] * scale + dx, q[1] * scale])
            .collect();
        // Open the mouth: the lower inner lip (65..67) and the chin move down.
        for i in [65, 66, 67, 7, 8, 9] {
            p[i][1] += open * scale;
        }
        p.try_into().unwrap()
    }

    #[test]
    fn actions_do_not_depend_on_the_face_size_or_place() {
        let a = actions(&face68(1.0, 0.0, 0.1)).unwrap();
        let b = actions(&face68(3.0, 40.0, 0.1)).unwrap();
        for k in 0..4 {
            assert!((a[k] - b[k]).abs() < 1e-9, "{k}: {a:?} {b:?}");
        }
        let c = actions(&face68(1.0, 0.0, 0.3)).unwrap();
        assert!(c[0] > a[0], "a wider opening measures larger");
        assert!((c[1] - a[1]).abs() < 1e-9, "the width does not change");
    }

    #[test]
    fn pearson_and_gain_identities() {
        let a: Vec<f64> = (0..50).map(|i| (i as f64 * 0.3).sin()).collect();
        let b: Vec<f64> = a.iter().map(|x| 2.0 * x + 5.0).collect();
        let c: Vec<f64> = a.iter().map(|x| -x).collect();
        assert!((pearson(&a, &b).unwrap() - 1.0).abs() < 1e-12);
        assert!((pearson(&a, &c).unwrap() + 1.0).abs() < 1e-12);
        assert!((gain(&a, &b).unwrap() - 2.0).abs() < 1e-12);
        assert_eq!(pearson(&a, &[1.0; 50]), None, "a constant series");
        assert_eq!(gain(&[1.0; 10], &a[..10]), None);
        assert_eq!(pearson(&a[..2], &b[..2]), None);
        // Against a small dense computation.
        let (x, y) = ([1.0, 2.0, 4.0], [2.0, 1.0, 5.0]);
        // means 7/3, 8/3; deviations (-4/3,-1/3,5/3), (-2/3,-5/3,7/3)
        let sxy: f64 = (8.0 + 5.0 + 35.0) / 9.0;
        let sxx: f64 = (16.0 + 1.0 + 25.0) / 9.0;
        let syy: f64 = (4.0 + 25.0 + 49.0) / 9.0;
        assert!((pearson(&x, &y).unwrap() - sxy / (sxx * syy).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn the_same_deformation_on_another_face_has_no_error() {
        // The output: the original scaled, moved and rotated; its deformation is the same.
        let sim = Similarity {
            a: 1.4 * 0.2f64.cos(),
            b: 1.4 * 0.2f64.sin(),
            tx: 30.0,
            ty: -12.0,
        };
        let orig: Vec<[Point; 68]> = (0..9)
            .map(|i| face68(100.0, 0.0, 0.02 * (i % 3) as f64))
            .collect();
        let out: Vec<[Point; 68]> = orig
            .iter()
            .map(|p| sim.apply_all(p).try_into().unwrap())
            .collect();
        let (err, still) = expression_errors(&orig, &out);
        assert_eq!(err.len(), 9);
        assert!(err.iter().all(|e| *e < 1e-9), "{err:?}");
        assert!(
            still.iter().any(|s| *s > 1e-3),
            "the original moves: {still:?}"
        );
        // A still output scores the original's deformation.
        let frozen = vec![out[0]; 9];
        let (err, still) = expression_errors(&orig, &frozen);
        let (me, ms) = (mean(&err), mean(&still));
        assert!(me > 0.5 * ms, "{me} vs {ms}");
    }

    #[test]
    fn jitter_of_a_steady_motion_is_zero_and_of_a_shake_is_not() {
        let steady: Vec<[Point; 68]> = (0..6).map(|i| face68(100.0, 3.0 * i as f64, 0.0)).collect();
        let frames: Vec<u64> = (0..6).map(|i| 3 * i).collect();
        assert!(jitter(&frames, &steady, 3).unwrap() < 1e-9);
        let shake: Vec<[Point; 68]> = (0..6)
            .map(|i| face68(100.0, if i % 2 == 0 { 0.0 } else { 5.0 }, 0.0))
            .collect();
        let j = jitter(&frames, &shake, 3).unwrap();
        let expected = 10.0 / iod(&shake[0]);
        assert!((j - expected).abs() < 1e-9, "{j} vs {expected}");
        // Runs broken by a gap are not counted.
        assert_eq!(jitter(&[0, 3, 9], &shake[..3], 3), None);
    }

    #[test]
    fn median_of_even_and_odd() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), Some(2.5));
        assert_eq!(median(&[]), None);
        assert_eq!(median(&[f64::NAN, 1.0]), Some(1.0));
    }
}
