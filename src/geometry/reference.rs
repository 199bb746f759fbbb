//! A reference neutral 66-point face shape: the default template mean shape and mesh until a trained
//! model brings its own.
//!
//! The shape is hand-designed from standard facial proportions, not measured from any data set: the
//! jaw is half an ellipse from eye level down to the chin, the eyes sit on one line with their inner
//! corners 0.28 face widths apart (an eye is about 0.17 wide), the nose tip is a quarter of the face
//! width below the eye line and the lip line a third of the way from the nose base to the chin. The
//! mouth is closed, but the inner lips keep a gap of about 1.7% of the face height so that the
//! mouth-interior triangles are not degenerate. The shape is left–right symmetric.
//!
//! Units: the jaw is 1 unit wide; the shape is translated so that its centroid is the origin; x to
//! the right, y down, like image coordinates.

use crate::Point;

/// Points of the image-left half and the midline, in the 66-point scheme, before centring. The
/// image-right half is their mirror image (see [`MIRROR`]). The jaw (0..=16) is generated separately.
const HALF: &[(usize, Point)] = &[
    // Brow, outer to inner.
    (17, [-0.400, -0.085]),
    (18, [-0.335, -0.130]),
    (19, [-0.260, -0.145]),
    (20, [-0.185, -0.135]),
    (21, [-0.105, -0.105]),
    // Nose bridge (midline), top to tip.
    (27, [0.0, 0.000]),
    (28, [0.0, 0.085]),
    (29, [0.0, 0.170]),
    (30, [0.0, 0.255]),
    // Nose base.
    (31, [-0.095, 0.305]),
    (32, [-0.050, 0.322]),
    (33, [0.0, 0.335]),
    // Eye: outer corner, upper lid, inner corner, lower lid.
    (36, [-0.310, 0.010]),
    (37, [-0.257, -0.022]),
    (38, [-0.193, -0.022]),
    (39, [-0.140, 0.018]),
    (40, [-0.193, 0.032]),
    (41, [-0.257, 0.032]),
    // Outer lips: corner, upper lip to the midline; lower lip from the midline.
    (48, [-0.200, 0.480]),
    (49, [-0.125, 0.445]),
    (50, [-0.050, 0.430]),
    (51, [0.0, 0.438]),
    (57, [0.0, 0.580]),
    (58, [-0.055, 0.575]),
    (59, [-0.125, 0.545]),
    // Inner lips (66-point scheme: no inner corners): upper, then lower.
    (60, [-0.055, 0.472]),
    (61, [0.0, 0.474]),
    (64, [0.0, 0.490]),
    (65, [-0.055, 0.488]),
];

/// `MIRROR[i]` is the landmark that is the left–right mirror image of landmark `i` (66-point scheme).
pub const MIRROR: [usize; 66] = [
    16, 15, 14, 13, 12, 11, 10, 9, 8, 7, 6, 5, 4, 3, 2, 1, 0, // jaw
    26, 25, 24, 23, 22, 21, 20, 19, 18, 17, // brows
    27, 28, 29, 30, 35, 34, 33, 32, 31, // nose
    45, 44, 43, 42, 47, 46, 39, 38, 37, 36, 41, 40, // eyes
    54, 53, 52, 51, 50, 49, 48, 59, 58, 57, 56, 55, // outer lips
    62, 61, 60, 65, 64, 63, // inner lips
];

/// Jaw: half an ellipse, from eye level at the sides down to the chin.
const JAW_HALF_WIDTH: f64 = 0.5;
const JAW_TOP_Y: f64 = 0.02;
const JAW_DEPTH: f64 = 0.80;

/// The reference neutral shape, in a frame about 1 unit across (centred at the origin).
pub fn neutral_66() -> Vec<Point> {
    let mut pts = [[f64::NAN; 2]; 66];
    for (k, p) in pts.iter_mut().enumerate().take(17) {
        let phi = std::f64::consts::PI * (1.0 - k as f64 / 16.0);
        *p = [
            JAW_HALF_WIDTH * phi.cos(),
            JAW_TOP_Y + JAW_DEPTH * phi.sin(),
        ];
    }
    for &(i, p) in HALF {
        pts[i] = p;
        pts[MIRROR[i]] = [-p[0], p[1]];
    }
    // The midline points come out as exactly 0 in x; the jaw's chin as cos(π/2) ≈ 6e-17.
    pts[8][0] = 0.0;
    let c = super::centroid(&pts);
    pts.iter().map(|p| [p[0] - c[0], p[1] - c[1]]).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{centroid, BBox, Similarity};

    #[test]
    fn symmetric_centred_and_about_one_unit() {
        let s = neutral_66();
        assert_eq!(s.len(), 66);
        for (i, p) in s.iter().enumerate() {
            assert!(p[0].is_finite() && p[1].is_finite(), "point {i}");
            let m = s[MIRROR[i]];
            assert!(
                (p[0] + m[0]).abs() < 1e-12 && (p[1] - m[1]).abs() < 1e-12,
                "point {i} vs {}",
                MIRROR[i]
            );
            assert_eq!(MIRROR[MIRROR[i]], i);
        }
        let c = centroid(&s);
        assert!(c[0].abs() < 1e-12 && c[1].abs() < 1e-12);
        let b = BBox::of(&s).unwrap();
        assert!((b.width() - 1.0).abs() < 1e-12);
        assert!(b.height() > 0.9 && b.height() < 1.1);
        // Inner-lip gap: 1–2% of the face height, and the upper lip above the lower.
        for (up, low) in [(60, 65), (61, 64), (62, 63)] {
            let gap = s[low][1] - s[up][1];
            assert!(
                gap > 0.01 * b.height() && gap < 0.02 * b.height(),
                "gap {up}-{low}: {gap}"
            );
        }
        // Inner eye corners 0.28 of the face width apart.
        assert!((s[42][0] - s[39][0] - 0.28).abs() < 1e-12);
    }

    /// Reads an iBUG `.pts` file (68 points) and returns the 66-point shape.
    fn read_pts_66(path: &std::path::Path) -> Option<Vec<Point>> {
        let text = std::fs::read_to_string(path).ok()?;
        let body = text.split('{').nth(1)?.split('}').next()?;
        let pts: Vec<Point> = body
            .lines()
            .filter_map(|l| {
                let mut it = l.split_whitespace().map(|v| v.parse::<f64>());
                match (it.next(), it.next()) {
                    (Some(Ok(x)), Some(Ok(y))) => Some([x, y]),
                    _ => None,
                }
            })
            .collect();
        (pts.len() == 68).then(|| {
            pts.iter()
                .enumerate()
                .filter(|(i, _)| *i != 60 && *i != 64)
                .map(|(_, p)| *p)
                .collect()
        })
    }

    /// A sanity check of the hand-designed shape against real neutral faces (not its source): after a
    /// least-squares similarity, the point residual averaged over the London neutrals is below 6% of
    /// the outer-eye-corner distance, and below 10% for every one of them (dlib's own landmark error
    /// is about 6%; people differ).
    #[test]
    fn close_to_real_neutral_faces() {
        let Some(dir) = crate::test_env::shared_data("close_to_real_neutral_faces", "london")
        else {
            return;
        };
        let reference = neutral_66();
        let mut residuals = Vec::new();
        for subject in 1..=102 {
            let Some(shape) = read_pts_66(&dir.join(format!("{subject:03}_neutral.pts"))) else {
                continue;
            };
            let sim = Similarity::fit(&reference, &shape, None).unwrap();
            let mean = crate::geometry::mean_displacement(&sim.apply_all(&reference), &shape);
            let iod = (shape[45][0] - shape[36][0]).hypot(shape[45][1] - shape[36][1]);
            assert!(
                mean < 0.10 * iod,
                "subject {subject}: residual {:.3} of the interocular",
                mean / iod
            );
            residuals.push(mean / iod);
        }
        assert!(
            !residuals.is_empty(),
            "no readable .pts files in {}",
            dir.display()
        );
        let average = residuals.iter().sum::<f64>() / residuals.len() as f64;
        assert!(
            average < 0.06,
            "average residual {average:.3} of the interocular"
        );
    }
}
