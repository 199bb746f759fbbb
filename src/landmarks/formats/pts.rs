//! The single-shape text formats: iBUG `.pts` (a `version`/`n_points` header and the points in
//! braces) and CK+ `_landmarks.txt` (bare `x y` lines). Both are read to 66 points; non-finite
//! points are refused, as a single shape is used directly as geometry.

use std::path::Path;

use super::super::{to_paper66, LandmarkError};
use super::looks_like_csv_header;
use super::shared::{decode_text, numbered_lines, parse_err, parse_f64, quoted, read_bytes};
use crate::Point;

/// Reads an iBUG `.pts` file (68 or 66 points); returns 66 points.
pub fn read_pts(path: &Path) -> Result<Vec<Point>, LandmarkError> {
    parse_pts(path, &read_bytes(path)?)
}

/// [`read_pts`] on a file's bytes; `path` only names the file in errors.
pub fn parse_pts(path: &Path, bytes: &[u8]) -> Result<Vec<Point>, LandmarkError> {
    pts_from_text(path, &decode_text(path, bytes)?)
}

/// Reads a CK+ `_landmarks.txt` file (68 lines `x y`, or 66); returns 66 points.
pub fn read_ckplus(path: &Path) -> Result<Vec<Point>, LandmarkError> {
    parse_ckplus(path, &read_bytes(path)?)
}

/// [`read_ckplus`] on a file's bytes; `path` only names the file in errors.
pub fn parse_ckplus(path: &Path, bytes: &[u8]) -> Result<Vec<Point>, LandmarkError> {
    ckplus_from_text(path, &decode_text(path, bytes)?)
}

/// One `x y` line of a single-shape file; non-finite values are refused (see the module docs).
pub(super) fn parse_xy(path: &Path, line_no: usize, line: &str) -> Result<Point, LandmarkError> {
    let mut values = line.split_whitespace();
    let count = line.split_whitespace().count();
    if count != 2 {
        return Err(parse_err(
            path,
            line_no,
            format!("{count} values, expected 2 (x y)"),
        ));
    }
    let mut p = [0.0; 2];
    for v in &mut p {
        let s = values.next().unwrap_or("");
        *v = match parse_f64(s) {
            Some(x) if x.is_finite() => x,
            Some(_) => {
                return Err(parse_err(
                    path,
                    line_no,
                    format!("{} is not a finite coordinate", quoted(s)),
                ))
            }
            None => {
                return Err(parse_err(
                    path,
                    line_no,
                    format!("{} is not a number", quoted(s)),
                ))
            }
        };
    }
    Ok(p)
}

pub(super) fn to_66(path: &Path, points: &[Point]) -> Result<Vec<Point>, LandmarkError> {
    to_paper66(points).ok_or_else(|| LandmarkError::PointCount {
        path: path.to_path_buf(),
        count: points.len(),
    })
}

pub(super) fn pts_from_text(path: &Path, text: &str) -> Result<Vec<Point>, LandmarkError> {
    let format_err = |message: &str| LandmarkError::Format {
        path: path.to_path_buf(),
        message: message.into(),
    };
    let mut lines = numbered_lines(text).filter(|(_, l)| !l.trim().is_empty());
    // (line, count) of the `n_points:` header.
    let mut declared: Option<(usize, usize)> = None;
    loop {
        let Some((line_no, line)) = lines.next() else {
            return Err(format_err("no '{' opening the points (not a .pts file?)"));
        };
        let line = line.trim();
        if line == "{" {
            break;
        }
        let Some((key, value)) = line.split_once(':') else {
            return Err(parse_err(
                path,
                line_no,
                format!(
                    "{} is not a 'key: value' header line (expected version, n_points, then '{{')",
                    quoted(line)
                ),
            ));
        };
        if key.trim() == "n_points" {
            let value = value.trim();
            let n = value.parse::<usize>().map_err(|_| {
                parse_err(
                    path,
                    line_no,
                    format!("n_points {} is not a count", quoted(value)),
                )
            })?;
            if n != 68 && n != 66 {
                return Err(parse_err(
                    path,
                    line_no,
                    format!("n_points {n}, expected 68 or 66"),
                ));
            }
            declared = Some((line_no, n));
        }
    }
    let mut points = Vec::with_capacity(68);
    let mut close_line = None;
    for (line_no, line) in lines.by_ref() {
        if line.trim() == "}" {
            close_line = Some(line_no);
            break;
        }
        points.push(parse_xy(path, line_no, line)?);
    }
    let Some(close_line) = close_line else {
        return Err(format_err(&format!(
            "no '}}' closing the points (file ends after {} points)",
            points.len()
        )));
    };
    if let Some((line_no, line)) = lines.next() {
        return Err(parse_err(
            path,
            line_no,
            format!("{} after the closing '}}'", quoted(line.trim())),
        ));
    }
    if let Some((header_line, n)) = declared {
        if n != points.len() {
            return Err(parse_err(
                path,
                close_line,
                format!(
                    "{} points, but n_points on line {header_line} says {n}",
                    points.len()
                ),
            ));
        }
    }
    to_66(path, &points)
}

pub(super) fn ckplus_from_text(path: &Path, text: &str) -> Result<Vec<Point>, LandmarkError> {
    let mut points = Vec::with_capacity(68);
    for (line_no, line) in numbered_lines(text) {
        if line.trim().is_empty() {
            continue;
        }
        if points.is_empty() && looks_like_csv_header(line) {
            return Err(parse_err(
                path,
                line_no,
                "a CSV header (OpenFace column names), not 'x y' coordinates: read the file as an \
                 OpenFace CSV"
                    .into(),
            ));
        }
        points.push(parse_xy(path, line_no, line)?);
    }
    to_66(path, &points)
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::super::test_util::*;
    use super::*;
    use std::path::PathBuf;

    use super::super::super::{to_paper66, INNER_LIPS_66};

    #[test]
    fn pts_reads_68_and_66_and_reports_errors() {
        let dir = tempfile::tempdir().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let a = shape68(&mut rng);
        let p = read_pts(&put(&dir, "a.pts", &pts_text(&a, 68))).unwrap();
        assert_eq!(p, to_paper66(&a).unwrap());
        let p = read_pts(&put(&dir, "b.pts", &pts_text(&a[..66], 66))).unwrap();
        assert_eq!(p, a[..66].to_vec());

        // Header disagrees with the lines: 67 points, '}' on line 71.
        let m = msg(read_pts(&put(&dir, "c.pts", &pts_text(&a[..67], 68))).unwrap_err());
        assert!(
            m.contains("line 71: 67 points, but n_points on line 2 says 68"),
            "{m}"
        );
        let m = msg(read_pts(&put(&dir, "d.pts", &pts_text(&a[..5], 5))).unwrap_err());
        assert!(m.contains("line 2: n_points 5, expected 68 or 66"), "{m}");
        // No header count, wrong number of lines.
        let no_count = pts_text(&a[..60], 60).replace("n_points:  60\n", "");
        let m = msg(read_pts(&put(&dir, "e.pts", &no_count)).unwrap_err());
        assert!(m.contains("60 points, expected 68 or 66"), "{m}");
        let three = pts_text(&a, 68).replace(&format!("{} {}\n", a[9][0], a[9][1]), "1 2 3\n");
        let m = msg(read_pts(&put(&dir, "f.pts", &three)).unwrap_err());
        assert!(m.contains("line 13: 3 values, expected 2"), "{m}");
        let open = pts_text(&a, 68).replace("}\n", "");
        let m = msg(read_pts(&put(&dir, "g.pts", &open)).unwrap_err());
        assert!(m.contains("no '}' closing"), "{m}");
        let nan = pts_text(&a, 68).replace(&format!("{} {}\n", a[9][0], a[9][1]), "nan 2\n");
        let m = msg(read_pts(&put(&dir, "h.pts", &nan)).unwrap_err());
        assert!(
            m.contains("line 13: 'nan' is not a finite coordinate"),
            "{m}"
        );
        let trailing = pts_text(&a, 68) + "junk\n";
        let m = msg(read_pts(&put(&dir, "i.pts", &trailing)).unwrap_err());
        assert!(m.contains("line 73: 'junk' after the closing '}'"), "{m}");
    }

    #[test]
    fn ckplus_reads_exponent_notation_and_reports_errors() {
        let dir = tempfile::tempdir().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(10);
        let a = shape68(&mut rng);
        let text = ck_text(&a);
        assert!(
            text.contains("e2"),
            "Rust writes e2; CK+ writes e+02, tested below"
        );
        let p = read_ckplus(&put(&dir, "a_landmarks.txt", &text)).unwrap();
        assert_eq!(p, to_paper66(&a).unwrap());
        let real = "   2.4318044e+02   2.3151003e+02\n".repeat(68);
        let p = read_ckplus(&put(&dir, "b_landmarks.txt", &real)).unwrap();
        assert_eq!(p.len(), 66);
        assert!((p[0][0] - 243.18044).abs() < 1e-9 && (p[65][1] - 231.51003).abs() < 1e-9);
        let p = read_ckplus(&put(&dir, "c_landmarks.txt", &ck_text(&a[..66]))).unwrap();
        assert_eq!(p, a[..66].to_vec());

        let m = msg(read_ckplus(&put(&dir, "d.txt", &ck_text(&a[..67]))).unwrap_err());
        assert!(m.contains("67 points, expected 68 or 66"), "{m}");
        let mut lines: Vec<String> = ck_text(&a).lines().map(String::from).collect();
        lines[11].push_str(" 1.0");
        let m = msg(read_ckplus(&put(&dir, "e.txt", &lines.join("\n"))).unwrap_err());
        assert!(m.contains("line 12: 3 values, expected 2"), "{m}");
        lines[11] = "  1.0e+02  abc".into();
        let m = msg(read_ckplus(&put(&dir, "f.txt", &lines.join("\n"))).unwrap_err());
        assert!(m.contains("line 12: 'abc' is not a number"), "{m}");
    }

    /// Even-odd rule point-in-polygon (an independent check of the inner-lip indices).
    fn inside(p: Point, poly: &[Point]) -> bool {
        let mut c = false;
        for i in 0..poly.len() {
            let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
            if (a[1] > p[1]) != (b[1] > p[1])
                && p[0] < a[0] + (p[1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1])
            {
                c = !c;
            }
        }
        c
    }

    #[test]
    fn real_london_inner_lips_lie_inside_outer_lips() {
        let Some(dir) =
            crate::test_env::shared_data("real_london_inner_lips_lie_inside_outer_lips", "london")
        else {
            return;
        };
        let entries = std::fs::read_dir(&dir).expect("reading ../shared/data/london");
        let mut files: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "pts"))
            .collect();
        files.sort();
        assert!(!files.is_empty());
        let mut bad = Vec::new();
        for f in &files {
            let s = read_pts(f).unwrap_or_else(|e| panic!("{e}"));
            let outer: Vec<Point> = (48..60).map(|i| s[i]).collect();
            let outside = INNER_LIPS_66
                .iter()
                .filter(|&&i| !inside(s[i], &outer))
                .count();
            // Upper inner lip (60..=62) above the lower one (65..=63, the same x order reversed);
            // on a closed mouth the two touch, and dlib overlaps them by up to 2.4 px on average.
            let overlap = (0..3).map(|k| s[60 + k][1] - s[65 - k][1]).sum::<f64>() / 3.0;
            let upside_down = overlap > 5.0;
            if outside > 0 || upside_down {
                bad.push(format!("{} ({outside} outside)", f.display()));
            }
        }
        eprintln!(
            "london: {} shapes; inner lips outside or upside down: {bad:?}",
            files.len()
        );
        // dlib's fit of 070_neutral (a thin closed mouth) has the inner lips upside down, 3-5 px
        // outside the outer contour; every other shape must satisfy both checks.
        assert!(bad.len() <= 1, "{bad:?}");
        // 001_neutral.pts, line 4: the first point.
        let s = read_pts(&dir.join("001_neutral.pts")).unwrap();
        assert_eq!(s[0], [230.75, 318.25]);
    }
}
