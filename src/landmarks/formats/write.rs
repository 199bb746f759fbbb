//! Writing landmarks: OpenFace 2.x CSV (what `fat landmarks` writes, so that any tool that reads
//! OpenFace reads it) and iBUG `.pts`, both as 68 points. Files are written safely (a temporary
//! name and a rename).

use std::io::Write as _;
use std::path::Path;

use super::super::{to_ibug68, LandmarkError, LandmarkRow};
use super::shared::{io_err, push_num, write_out};
use crate::Point;

/// Writes rows in the OpenFace 2.x layout `frame, face_id, timestamp, confidence, success, x_0..x_67,
/// y_0..y_67` (68 points via [`to_ibug68`], `frame` 1-based, `face_id` 0, NaN as `nan`), sorted by
/// frame. Points are written with 3 decimals, as OpenFace does.
///
/// The layout has no "absent" value: a missing timestamp is written as `nan` (which reads back as
/// `None`) and a missing confidence as `1` (which passes every threshold, as `None` does).
pub fn write_openface_csv(path: &Path, rows: &[LandmarkRow]) -> Result<(), LandmarkError> {
    let faces: Vec<(i64, LandmarkRow)> = rows.iter().map(|r| (0, r.clone())).collect();
    write_openface_csv_faces(path, &faces)
}

/// Writes rows of several faces, (face_id, row), in the layout of [`write_openface_csv`], sorted by
/// frame, then face; two rows of one frame and face are an error.
pub fn write_openface_csv_faces(
    path: &Path,
    rows: &[(i64, LandmarkRow)],
) -> Result<(), LandmarkError> {
    let format_err = |message: String| LandmarkError::Format {
        path: path.to_path_buf(),
        message,
    };
    let mut order: Vec<(i64, &LandmarkRow)> = rows.iter().map(|(id, r)| (*id, r)).collect();
    order.sort_by_key(|(id, r)| (r.frame, *id));
    for pair in order.windows(2) {
        if pair[0].1.frame == pair[1].1.frame && pair[0].0 == pair[1].0 {
            return Err(format_err(format!(
                "two rows for frame {} face {} (a CSV row per frame and face)",
                pair[0].1.frame, pair[0].0
            )));
        }
    }
    let mut w: Vec<u8> = Vec::new();
    let mut line = String::with_capacity(2048);
    line.push_str("frame, face_id, timestamp, confidence, success");
    for axis in ["x", "y"] {
        for i in 0..68 {
            line.push_str(&format!(", {axis}_{i}"));
        }
    }
    line.push('\n');
    w.write_all(line.as_bytes()).map_err(|e| io_err(path, e))?;
    for (id, row) in order {
        let points68 = match row.points.len() {
            66 => to_ibug68(&row.points),
            68 => row.points.clone(),
            n => {
                return Err(format_err(format!(
                    "row for frame {} has {n} points, expected 66 or 68",
                    row.frame
                )))
            }
        };
        let frame1 = row
            .frame
            .checked_add(1)
            .ok_or_else(|| format_err(format!("frame {} too large", row.frame)))?;
        line.clear();
        line.push_str(&format!("{frame1}, {id}, "));
        push_num(&mut line, row.timestamp.unwrap_or(f64::NAN), 3);
        line.push_str(", ");
        push_num(&mut line, row.confidence.unwrap_or(1.0), 4);
        line.push_str(if row.success { ", 1" } else { ", 0" });
        for axis in 0..2 {
            for p in &points68 {
                line.push_str(", ");
                push_num(&mut line, p[axis], 3);
            }
        }
        line.push('\n');
        w.write_all(line.as_bytes()).map_err(|e| io_err(path, e))?;
    }
    write_out(path, &w)
}

/// Writes an iBUG `.pts` file of 68 points (66 are converted with [`to_ibug68`]) with 3 decimals.
/// Non-finite points are an error: `.pts` has no way to say "unknown".
pub fn write_pts(path: &Path, points66: &[Point]) -> Result<(), LandmarkError> {
    let points68 = match points66.len() {
        66 => to_ibug68(points66),
        68 => points66.to_vec(),
        count => {
            return Err(LandmarkError::PointCount {
                path: path.to_path_buf(),
                count,
            })
        }
    };
    if let Some(i) = points68
        .iter()
        .position(|p| !p[0].is_finite() || !p[1].is_finite())
    {
        return Err(LandmarkError::Format {
            path: path.to_path_buf(),
            message: format!("point {i} is not finite; .pts cannot hold it"),
        });
    }
    let mut text = String::with_capacity(1200);
    text.push_str("version: 1\nn_points:  68\n{\n");
    for p in &points68 {
        text.push_str(&format!("{:.3} {:.3}\n", p[0], p[1]));
    }
    text.push_str("}\n");
    write_out(path, text.as_bytes())
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::super::test_util::*;
    use super::super::{read_openface_csv, read_pts, read_shape};
    use super::*;

    #[test]
    fn csv_write_then_read_round_trips() {
        let dir = tempfile::tempdir().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let mut rows = Vec::new();
        for frame in [4u64, 0, 1, 2] {
            // Arbitrary doubles, not 3-decimal ones: the round trip is to the written precision.
            let points: Vec<Point> = (0..66)
                .map(|_| [rng.gen_range(-50.0..1300.0), rng.gen_range(-50.0..800.0)])
                .collect();
            rows.push(LandmarkRow {
                frame,
                timestamp: Some(frame as f64 / 29.97),
                confidence: Some(0.875),
                success: frame != 2,
                points,
            });
        }
        rows[1].points[7] = [f64::NAN, f64::NAN];
        rows[2].timestamp = None;
        rows[2].confidence = None;
        let path = dir.path().join("out.csv");
        write_openface_csv(&path, &rows).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.starts_with("frame, face_id, timestamp, confidence, success, x_0, x_1,"));
        assert!(text.contains(", nan"));
        let back = read_openface_csv(&path).unwrap();
        let mut want = rows.clone();
        want.sort_by_key(|r| r.frame);
        assert_eq!(back.len(), want.len());
        for (r, w) in back.iter().zip(&want) {
            assert_eq!(r.frame, w.frame);
            assert_eq!(r.success, w.success);
            match w.timestamp {
                Some(t) => assert!((r.timestamp.unwrap() - t).abs() < 1e-3),
                None => assert_eq!(r.timestamp, None),
            }
            assert_eq!(r.confidence, Some(w.confidence.unwrap_or(1.0)));
            for (p, q) in r.points.iter().zip(&w.points) {
                for k in 0..2 {
                    if q[k].is_nan() {
                        assert!(p[k].is_nan());
                    } else {
                        assert!((p[k] - q[k]).abs() <= 5e-4 + 1e-9, "{} vs {}", p[k], q[k]);
                    }
                }
            }
        }
        // Rows the layout cannot hold.
        let mut dup = rows.clone();
        dup[0].frame = 0;
        assert!(msg(write_openface_csv(&path, &dup).unwrap_err()).contains("two rows for frame 0"));
        let mut short = rows.clone();
        short[0].points.pop();
        assert!(msg(write_openface_csv(&path, &short).unwrap_err()).contains("65 points"));
    }

    #[test]
    fn pts_write_then_read_round_trips() {
        let dir = tempfile::tempdir().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(13);
        let points: Vec<Point> = (0..66)
            .map(|_| [rng.gen_range(0.0..675.0), rng.gen_range(0.0..675.0)])
            .collect();
        let path = dir.path().join("a.pts");
        write_pts(&path, &points).unwrap();
        let back = read_pts(&path).unwrap();
        for (p, q) in back.iter().zip(&points) {
            assert!((p[0] - q[0]).abs() <= 5e-4 + 1e-9 && (p[1] - q[1]).abs() <= 5e-4 + 1e-9);
        }
        assert_eq!(read_shape(&path).unwrap(), back);
        let mut bad = points.clone();
        bad[3][1] = f64::NAN;
        assert!(msg(write_pts(&path, &bad).unwrap_err()).contains("point 3 is not finite"));
        assert!(matches!(
            write_pts(&path, &points[..10]),
            Err(LandmarkError::PointCount { count: 10, .. })
        ));
    }
}
