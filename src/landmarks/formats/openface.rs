//! Reading OpenFace 2.x `FeatureExtraction` CSV: whole files, and one line at a time for the live
//! feed. Columns are found by name (see `columns.rs`); each row is one frame and face.
//!
//! Fields are split by the `csv` crate (see `records.rs`), so RFC 4180 quoting is the rule: a field
//! may be double-quoted, `""` inside quotes is a quote, and a quote left open on its line is an error
//! naming the line (before, fields were cut at every comma and quotes were text). Spaces around
//! fields, a trailing comma, `\r\n` endings, a byte-order mark and blank lines are accepted as before.

use std::path::Path;

use super::super::{LandmarkError, LandmarkRow, DROPPED_68};
use super::columns::{field_count, find_columns, without_trailing_empty, Columns};
use super::records;
use super::shared::{decode_text, parse_err, parse_f64, quoted, read_bytes};

/// Reads an OpenFace 2.x CSV (columns found by name; `face_id` optional; `frame` 1-based).
///
/// Rows come back sorted by frame, one per frame: with several faces in a frame, the lowest
/// `face_id` is kept. NaN values are kept as NaN; a missing `success` column reads as success and a
/// missing `confidence` column as `None`.
pub fn read_openface_csv(path: &Path) -> Result<Vec<LandmarkRow>, LandmarkError> {
    parse_openface_csv(path, &read_bytes(path)?)
}

/// [`read_openface_csv`] on a file's bytes; `path` only names the file in errors.
pub fn parse_openface_csv(path: &Path, bytes: &[u8]) -> Result<Vec<LandmarkRow>, LandmarkError> {
    let text = decode_text(path, bytes)?;
    Ok(lowest_face_rows(path, parse_openface_faces(path, &text)?))
}

/// OpenFace's 1-based frame number to our 0-based index.
pub(super) fn parse_frame(s: &str) -> Result<u64, String> {
    if let Ok(v) = s.parse::<u64>() {
        return match v {
            0 => Err("frame 0, expected >= 1 (OpenFace frames are 1-based)".into()),
            v => Ok(v - 1),
        };
    }
    let Some(v) = parse_f64(s) else {
        return Err(format!("column frame: {} is not a number", quoted(s)));
    };
    // 2^53: beyond it an f64 no longer holds every integer.
    if !v.is_finite() || v.fract() != 0.0 || v.abs() > 9_007_199_254_740_992.0 {
        return Err(format!("frame {} is not an integer", quoted(s)));
    }
    if v < 1.0 {
        return Err(format!(
            "frame {}, expected >= 1 (OpenFace frames are 1-based)",
            quoted(s)
        ));
    }
    Ok(v as u64 - 1)
}

pub(super) fn parse_face_id(s: &str) -> Result<i64, String> {
    if let Ok(v) = s.parse::<i64>() {
        return Ok(v);
    }
    match parse_f64(s) {
        Some(v) if v.is_finite() && v.fract() == 0.0 && v.abs() <= 9_007_199_254_740_992.0 => {
            Ok(v as i64)
        }
        _ => Err(format!("face_id {} is not an integer", quoted(s))),
    }
}

pub(super) fn parse_success(s: &str) -> Result<bool, String> {
    match s {
        "1" | "true" | "True" | "TRUE" => return Ok(true),
        "0" | "false" | "False" | "FALSE" => return Ok(false),
        _ => {}
    }
    match parse_f64(s) {
        Some(1.0) => Ok(true),
        Some(0.0) => Ok(false),
        _ => Err(format!("success {}, expected 0 or 1", quoted(s))),
    }
}

/// One data row's fields (already split and counted) as (face_id, row).
pub(super) fn parse_row(cols: &Columns, fields: &[&str]) -> Result<(i64, LandmarkRow), String> {
    let number = |c: usize| -> Result<f64, String> {
        parse_f64(fields[c]).ok_or_else(|| {
            format!(
                "column {}: {} is not a number",
                cols.names[c],
                quoted(fields[c])
            )
        })
    };
    let frame = parse_frame(fields[cols.frame])?;
    let face_id = match cols.face_id {
        Some(c) => parse_face_id(fields[c])?,
        None => 0,
    };
    let timestamp = match cols.timestamp {
        Some(c) => Some(number(c)?).filter(|t| t.is_finite()),
        None => None,
    };
    let confidence = match cols.confidence {
        Some(c) => Some(number(c)?),
        None => None,
    };
    let success = match cols.success {
        Some(c) => parse_success(fields[c])?,
        None => true,
    };
    let n_points = cols.xs.len();
    let mut points = Vec::with_capacity(crate::N_POINTS);
    for i in 0..n_points {
        let p = [number(cols.xs[i])?, number(cols.ys[i])?];
        if n_points == 66 || !DROPPED_68.contains(&i) {
            points.push(p);
        }
    }
    Ok((
        face_id,
        LandmarkRow {
            frame,
            timestamp,
            confidence,
            success,
            points,
        },
    ))
}

/// The fields of one line, for the live feed (a line holds one record; a quote left open is an
/// error, as a field cannot span lines).
fn line_fields(line: &str) -> Result<Vec<String>, String> {
    let mut out = None;
    records::each_record(
        line,
        false,
        |_, problem| problem.to_string(),
        |_, fields| {
            if out.is_some() {
                return Err("more than one line".to_string());
            }
            out = Some(fields.iter().map(|f| f.to_string()).collect());
            Ok(())
        },
    )?;
    Ok(out.unwrap_or_default())
}

/// Parses OpenFace CSV one line at a time, for landmarks that arrive live (a header line first, then
/// one row per frame and face).
pub struct CsvLineParser {
    cols: Columns,
}

impl CsvLineParser {
    /// From the header line (column names, as OpenFace writes them).
    pub fn from_header(header: &str) -> Result<CsvLineParser, String> {
        let names = line_fields(header)?;
        let names: Vec<&str> = names.iter().map(String::as_str).collect();
        find_columns(Path::new("<stream>"), header, &names)
            .map(|cols| CsvLineParser { cols })
            .map_err(|e| match e {
                LandmarkError::Parse { message, .. } => message,
                other => other.to_string(),
            })
    }

    /// One data line as (face_id, row).
    pub fn parse(&self, line: &str) -> Result<(i64, LandmarkRow), String> {
        let fields = line_fields(line)?;
        let fields: Vec<&str> = fields.iter().map(String::as_str).collect();
        self.row(line, &fields)
    }

    /// One record's fields (`line` as written, for naming another separator than commas).
    fn row(&self, line: &str, fields: &[&str]) -> Result<(i64, LandmarkRow), String> {
        let fields = without_trailing_empty(fields);
        if fields.len() != self.cols.names.len() {
            return Err(field_count(fields.len(), self.cols.names.len(), line));
        }
        parse_row(&self.cols, fields)
    }
}

/// Every row of an OpenFace CSV as (face_id, row), sorted by frame, then face; one row per frame
/// and face (a repeated pair is an error naming both lines).
pub(super) fn parse_openface_faces(
    path: &Path,
    text: &str,
) -> Result<Vec<(i64, LandmarkRow)>, LandmarkError> {
    let header = match text.lines().next() {
        Some(h) if !h.trim().is_empty() => h,
        _ => {
            return Err(LandmarkError::Format {
                path: path.to_path_buf(),
                message: "no CSV header on line 1".into(),
            })
        }
    };
    let mut parser: Option<CsvLineParser> = None;
    // (frame, face_id, line, row), sorted and de-duplicated below.
    let mut found: Vec<(u64, i64, usize, LandmarkRow)> = Vec::new();
    records::each_record(
        text,
        false,
        |line, problem| parse_err(path, line, problem.to_string()),
        |line_no, fields| {
            let Some(p) = &parser else {
                parser = Some(CsvLineParser {
                    cols: find_columns(path, header, fields)?,
                });
                return Ok(());
            };
            // Only a line of one field can name another separator, and its field is the line.
            let (face_id, row) = p
                .row(fields[0], fields)
                .map_err(|m| parse_err(path, line_no, m))?;
            found.push((row.frame, face_id, line_no, row));
            Ok(())
        },
    )?;
    if found.is_empty() {
        return Err(LandmarkError::Format {
            path: path.to_path_buf(),
            message: "no data rows after the header".into(),
        });
    }
    // Stable: of two equal keys the earlier line comes first, so the error names lines in order.
    found.sort_by_key(|(frame, face, _, _)| (*frame, *face));
    for pair in found.windows(2) {
        let (a, b) = (&pair[0], &pair[1]);
        if a.0 == b.0 && a.1 == b.1 {
            return Err(parse_err(
                path,
                b.2,
                format!(
                    "frame {} face_id {} again (first on line {}); expected one row per frame and face",
                    a.0 + 1,
                    a.1,
                    a.2
                ),
            ));
        }
    }
    Ok(found
        .into_iter()
        .map(|(_, face, _, row)| (face, row))
        .collect())
}

/// Keeps, of each frame, the row of the lowest `face_id` (rows sorted by frame, then face).
pub(super) fn lowest_face_rows(path: &Path, found: Vec<(i64, LandmarkRow)>) -> Vec<LandmarkRow> {
    let total = found.len();
    let mut rows: Vec<LandmarkRow> = Vec::with_capacity(total);
    for (_, row) in found {
        let frame = row.frame;
        if rows.last().map(|r| r.frame) != Some(frame) {
            rows.push(row);
        }
    }
    if rows.len() < total {
        tracing::debug!(
            path = %path.display(),
            ignored = total - rows.len(),
            "rows of other faces ignored (the lowest face_id of each frame is kept)"
        );
    }
    rows
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::super::super::{to_paper66, FrameLandmarks, LandmarkTrack};
    use super::super::test_util::*;
    use super::*;
    use crate::Point;

    #[test]
    fn csv_openface2_columns_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let (a, b) = (shape68(&mut rng), shape68(&mut rng));
        let text = format!(
            "{}\n{}\n{}\n",
            header68(true),
            row68("1", Some(0), 0.98, 1, &a),
            row68("2", Some(0), 0.5, 0, &b)
        );
        let rows = read_openface_csv(&put(&dir, "a.csv", &text)).unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[0].frame, 0);
        assert_eq!(rows[1].frame, 1);
        assert_eq!(rows[0].timestamp, Some(0.033));
        assert_eq!(rows[0].confidence, Some(0.98));
        assert!(rows[0].success && !rows[1].success);
        assert_eq!(rows[0].points, to_paper66(&a).unwrap());
        assert_eq!(rows[1].points, to_paper66(&b).unwrap());
    }

    #[test]
    fn csv_tolerates_separators_crlf_and_bom() {
        let dir = tempfile::tempdir().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let a = shape68(&mut rng);
        let header = header68(false).replace(", ", ",");
        let row = row68("1", None, 0.9, 1, &a).replace(", ", " ,\t");
        let text = format!("\u{feff}{header}\r\n{row},\r\n\r\n");
        let rows = read_openface_csv(&put(&dir, "a.csv", &text)).unwrap();
        assert_eq!(rows.len(), 1);
        assert_eq!(rows[0].points, to_paper66(&a).unwrap());
    }

    /// Decoy columns with wrong values before and after the real ones: only exact names count.
    #[test]
    fn csv_ignores_similar_column_names() {
        let dir = tempfile::tempdir().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let a = shape68(&mut rng);
        let mut names = vec!["frame".to_string(), "gaze_0_x".into(), "success".into()];
        let mut values = vec!["1".to_string(), "-7".into(), "1".into()];
        for i in 0..68 {
            for decoy in [
                "eye_lmk_x_",
                "eye_lmk_y_",
                "X_",
                "Y_",
                "p_x_",
                "x__",
                "gaze_x_",
            ] {
                names.push(format!("{decoy}{i}"));
                values.push("-1".into());
            }
        }
        for (axis, k) in [("y", 1), ("x", 0)] {
            for i in (0..68).rev() {
                names.push(format!("{axis}_{i}"));
                values.push(a[i][k].to_string());
            }
        }
        names.push("x_0_c".into());
        values.push("-2".into());
        let text = format!("{}\n{}\n", names.join(", "), values.join(", "));
        let rows = read_openface_csv(&put(&dir, "a.csv", &text)).unwrap();
        assert_eq!(rows[0].points, to_paper66(&a).unwrap());
        assert_eq!(rows[0].confidence, None);
        assert_eq!(rows[0].timestamp, None);
    }

    #[test]
    fn csv_66_point_file() {
        let dir = tempfile::tempdir().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let a: Vec<Point> = shape68(&mut rng)[..66].to_vec();
        let mut h = String::from("frame, confidence");
        let mut r = String::from("3, 0.9");
        for (axis, k) in [("x", 0), ("y", 1)] {
            for (i, p) in a.iter().enumerate() {
                h.push_str(&format!(", {axis}_{i}"));
                r.push_str(&format!(", {}", p[k]));
            }
        }
        let rows = read_openface_csv(&put(&dir, "a.csv", &format!("{h}\n{r}\n"))).unwrap();
        assert_eq!(rows[0].frame, 2);
        assert_eq!(rows[0].points, a);
    }

    #[test]
    fn csv_keeps_nan_and_track_classifies_it() {
        let dir = tempfile::tempdir().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let a = shape68(&mut rng);
        let mut rows_text = vec![header68(true)];
        for (frame, token) in [(1, "nan"), (2, "NaN"), (3, "-nan"), (4, "-nan(ind)")] {
            let mut b = a.clone();
            b[30][1] = f64::NAN;
            rows_text.push(row68(&frame.to_string(), Some(0), 0.9, 1, &b).replace("NaN", token));
        }
        let path = put(&dir, "a.csv", &(rows_text.join("\n") + "\n"));
        let rows = read_openface_csv(&path).unwrap();
        assert_eq!(rows.len(), 4);
        for r in &rows {
            assert!(r.points[30][1].is_nan(), "frame {}", r.frame);
            assert!(r.points[30][0].is_finite());
        }
        let track = LandmarkTrack::load(&path).unwrap();
        for f in 0..4 {
            assert_eq!(track.get(f, 0.5), FrameLandmarks::Invalid);
        }
    }

    #[test]
    fn csv_several_faces_keep_lowest_face_id_and_rows_are_sorted() {
        let dir = tempfile::tempdir().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let (a, b, c) = (shape68(&mut rng), shape68(&mut rng), shape68(&mut rng));
        let text = [
            header68(true),
            row68("3", Some(0), 0.9, 1, &c),
            row68("1", Some(2), 0.9, 1, &b),
            row68("1", Some(1), 0.9, 1, &a),
            row68("2", Some(1), 0.9, 1, &b),
        ]
        .join("\n");
        let rows = read_openface_csv(&put(&dir, "a.csv", &text)).unwrap();
        let frames: Vec<u64> = rows.iter().map(|r| r.frame).collect();
        assert_eq!(frames, [0, 1, 2]);
        assert_eq!(rows[0].points, to_paper66(&a).unwrap());
        assert_eq!(rows[1].points, to_paper66(&b).unwrap());
        assert_eq!(rows[2].points, to_paper66(&c).unwrap());
    }

    /// Writes header + rows (with the given row text replacing data row `k`) and returns the error.
    fn csv_error(rows: &[String]) -> String {
        let dir = tempfile::tempdir().unwrap();
        let text = std::iter::once(header68(true))
            .chain(rows.iter().cloned())
            .collect::<Vec<_>>()
            .join("\n");
        msg(read_openface_csv(&put(&dir, "bad.csv", &text)).unwrap_err())
    }

    #[test]
    fn csv_errors_name_line_and_expectation() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let a = shape68(&mut rng);
        let good = |f: &str| row68(f, Some(0), 0.9, 1, &a);

        // Wrong field count (141 expected with face_id).
        let short: String = good("2")
            .split(", ")
            .take(130)
            .collect::<Vec<_>>()
            .join(", ");
        let m = csv_error(&[good("1"), short]);
        assert!(m.contains("line 3: 130 fields, expected 141"), "{m}");

        // A non-number: x_3 is field 5 + 3.
        let mut f: Vec<String> = good("2").split(", ").map(String::from).collect();
        f[8] = "abc".into();
        let m = csv_error(&[good("1"), f.join(", ")]);
        assert!(
            m.contains("line 3") && m.contains("column x_3: 'abc' is not a number"),
            "{m}"
        );

        // Frame numbers.
        for (bad, want) in [
            ("0", "frame 0, expected >= 1"),
            ("-2", "expected >= 1"),
            ("1.5", "frame '1.5' is not an integer"),
            ("nan", "is not an integer"),
            ("x", "column frame: 'x' is not a number"),
        ] {
            let m = csv_error(&[good("1"), good("2"), good(bad)]);
            assert!(m.contains("line 4") && m.contains(want), "{bad}: {m}");
        }
        // An integral float is still an integer.
        let dir = tempfile::tempdir().unwrap();
        let text = format!("{}\n{}\n", header68(true), good("7.0"));
        assert_eq!(
            read_openface_csv(&put(&dir, "f.csv", &text)).unwrap()[0].frame,
            6
        );

        // Duplicate (frame, face_id): both lines named.
        let m = csv_error(&[good("1"), good("2"), good("1")]);
        assert!(m.contains("line 4") && m.contains("first on line 2"), "{m}");

        // success must be 0 or 1.
        let m = csv_error(&[row68("1", Some(0), 0.9, 7, &a)]);
        assert!(
            m.contains("line 2") && m.contains("success '7', expected 0 or 1"),
            "{m}"
        );

        // No data rows.
        let m = csv_error(&[String::new()]);
        assert!(m.contains("no data rows"), "{m}");
    }

    /// Fields are split as RFC 4180 says (the `csv` crate): a quoted number is a number, and a
    /// quote left open is an error naming its line, not a row that swallows the rest of the file.
    #[test]
    fn csv_quoting_is_rfc_4180_and_an_open_quote_names_its_line() {
        let dir = tempfile::tempdir().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(18);
        let a = shape68(&mut rng);
        let quoted = row68("2", Some(0), 0.9, 1, &a).replacen("2, 0,", "\"2\",\"0\",", 1);
        let text = format!("{}\n{}\n", header68(true), quoted);
        let rows = read_openface_csv(&put(&dir, "q.csv", &text)).unwrap();
        assert_eq!((rows[0].frame, rows[0].points.len()), (1, 66));

        let open = row68("3", Some(0), 0.9, 1, &a).replacen("3, 0,", "3,\"0,", 1);
        let m = csv_error(&[
            row68("1", Some(0), 0.9, 1, &a),
            open,
            row68("4", Some(0), 0.9, 1, &a),
        ]);
        assert!(
            m.contains("bad.csv line 3: a quote is not closed on this line"),
            "{m}"
        );
        let p = CsvLineParser::from_header(&header68(true)).unwrap();
        let m = p.parse("1,\"0, 2").unwrap_err();
        assert_eq!(m, "a quote is not closed on this line");
    }
}
