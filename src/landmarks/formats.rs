//! Readers (and writers) for the landmark files users already have: OpenFace 2.x `FeatureExtraction`
//! CSV, iBUG `.pts` and CK+ `_landmarks.txt` (see docs/ARCHITECTURE.md, 'Landmarks').
//!
//! Every reader returns the paper's 66-point scheme. The CSV reader keeps what the tracker said (NaN
//! points, `success = 0`, low confidence) so that [`LandmarkTrack::get`] can classify each frame for
//! the privacy rule; the single-shape readers (`.pts`, CK+) reject non-finite points, because a single
//! shape is used directly as geometry (a target's neutral, a training frame). Nothing here panics on
//! bad input: every failure is a [`LandmarkError`] naming the file, the 1-based line and what was
//! expected.

use std::collections::HashMap;
use std::io::Write as _;
use std::path::Path;

use super::{to_ibug68, to_paper66, LandmarkError, LandmarkRow, LandmarkTrack, DROPPED_68};
use crate::Point;

/// Longest piece of user text quoted in an error message (garbage files can have huge "fields").
const MAX_QUOTED: usize = 40;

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

/// Reads one shape from `.pts`, CK+ `.txt`, or an OpenFace CSV, chosen by content: a `.pts` header
/// (`version:`, `n_points:` or `{`), a CSV header (a first line naming OpenFace columns such as
/// `frame` or `x_0`; the first row with `success` and finite points is taken), otherwise CK+.
pub fn read_shape(path: &Path) -> Result<Vec<Point>, LandmarkError> {
    parse_shape(path, &read_bytes(path)?)
}

/// [`read_shape`] on a file's bytes; `path` only names the file in errors.
pub fn parse_shape(path: &Path, bytes: &[u8]) -> Result<Vec<Point>, LandmarkError> {
    let text = decode_text(path, bytes)?;
    match detect(&text) {
        Kind::Pts => pts_from_text(path, &text),
        Kind::Csv => lowest_face_rows(path, parse_openface_faces(path, &text)?)
            .into_iter()
            .find(|r| r.success && all_finite(&r.points))
            .map(|r| r.points)
            .ok_or_else(|| LandmarkError::Format {
                path: path.to_path_buf(),
                message: "no row with success = 1 and finite points".into(),
            }),
        Kind::CkPlus => ckplus_from_text(path, &text),
    }
}

/// Reads a per-frame file (chosen by content as in [`read_shape`]); a single shape is a one-frame
/// track (frame 0, success, no confidence).
pub(super) fn load_track(path: &Path) -> Result<LandmarkTrack, LandmarkError> {
    parse_track(path, &read_bytes(path)?)
}

/// [`LandmarkTrack::load`] on a file's bytes; `path` names the file in errors and in the track.
pub(super) fn parse_track(path: &Path, bytes: &[u8]) -> Result<LandmarkTrack, LandmarkError> {
    let text = decode_text(path, bytes)?;
    let faces = match detect(&text) {
        Kind::Csv => parse_openface_faces(path, &text)?,
        kind => {
            let points = if kind == Kind::Pts {
                pts_from_text(path, &text)?
            } else {
                ckplus_from_text(path, &text)?
            };
            vec![(
                0,
                LandmarkRow {
                    frame: 0,
                    timestamp: None,
                    confidence: None,
                    success: true,
                    points,
                },
            )]
        }
    };
    Ok(LandmarkTrack::from_faces(path.to_path_buf(), faces))
}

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

/// Writes a finished file safely (a temporary name and a rename; FIFOs and devices directly).
fn write_out(path: &Path, bytes: &[u8]) -> Result<(), LandmarkError> {
    crate::outfile::write_bytes(path, bytes, &[]).map_err(|e| match e {
        crate::outfile::OutError::Io { source, .. } => io_err(path, source),
        other => io_err(path, std::io::Error::other(other.to_string())),
    })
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

// ---------------------------------------------------------------------------------------------
// Shared helpers

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Csv,
    Pts,
    CkPlus,
}

fn detect(text: &str) -> Kind {
    let first = text
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty())
        .unwrap_or("");
    if first == "{" || first.starts_with("version") || first.starts_with("n_points") {
        Kind::Pts
    } else if looks_like_csv_header(first) {
        Kind::Csv
    } else {
        Kind::CkPlus
    }
}

/// Whether a line names OpenFace columns, whatever it is separated by: such a line is a CSV
/// header (perhaps a wrong one, which the CSV reader then explains), never `x y` numbers.
pub fn looks_like_csv_header(line: &str) -> bool {
    const NAMES: [&str; 7] = [
        "frame",
        "face_id",
        "timestamp",
        "confidence",
        "success",
        "x_0",
        "y_0",
    ];
    line.split([',', ';', '\t', ' '])
        .any(|f| NAMES.contains(&f.trim()))
}

/// The separator a line uses instead of commas, if it has no comma and some other one: `';'` or
/// tabs (as spreadsheets in many locales save "CSV").
fn foreign_separator(line: &str) -> Option<&'static str> {
    let count = |c: char| line.matches(c).count();
    let commas = count(',');
    [(';', "';'"), ('\t', "tabs"), ('|', "'|'")]
        .into_iter()
        .find(|&(c, _)| count(c) > commas)
        .map(|(_, name)| name)
}

fn io_err(path: &Path, source: std::io::Error) -> LandmarkError {
    LandmarkError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn parse_err(path: &Path, line: usize, message: String) -> LandmarkError {
    LandmarkError::Parse {
        path: path.to_path_buf(),
        line,
        message,
    }
}

fn read_bytes(path: &Path) -> Result<Vec<u8>, LandmarkError> {
    std::fs::read(path).map_err(|e| io_err(path, e))
}

/// A file's bytes as UTF-8 text without a byte-order mark. Binary garbage is an error, not a panic.
fn decode_text(path: &Path, bytes: &[u8]) -> Result<String, LandmarkError> {
    let mut text = String::from_utf8(bytes.to_vec()).map_err(|e| LandmarkError::Format {
        path: path.to_path_buf(),
        message: format!(
            "not UTF-8 text (invalid byte at offset {})",
            e.utf8_error().valid_up_to()
        ),
    })?;
    if text.starts_with('\u{feff}') {
        text.drain(..'\u{feff}'.len_utf8());
    }
    Ok(text)
}

/// Lines with their 1-based numbers; `\r\n` endings are accepted.
fn numbered_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.split('\n')
        .enumerate()
        .map(|(i, l)| (i + 1, l.strip_suffix('\r').unwrap_or(l)))
}

/// `'text'`, shortened: for error messages.
fn quoted(s: &str) -> String {
    if s.chars().count() > MAX_QUOTED {
        let head: String = s.chars().take(MAX_QUOTED).collect();
        format!("'{head}…'")
    } else {
        format!("'{s}'")
    }
}

/// A number as trackers write it. Rust's parser already takes `nan`, `NaN`, `-nan`, `inf`; MSVC's
/// C runtime also writes `-nan(ind)` and `1.#QNAN`, which mean NaN too.
fn parse_f64(s: &str) -> Option<f64> {
    if let Ok(v) = s.parse::<f64>() {
        return Some(v);
    }
    let lower = s.to_ascii_lowercase();
    let unsigned = lower.trim_start_matches(['-', '+']);
    if (unsigned.starts_with("nan(") && unsigned.ends_with(')'))
        || unsigned.ends_with("#qnan")
        || unsigned.ends_with("#ind")
    {
        return Some(f64::NAN);
    }
    None
}

fn push_num(out: &mut String, v: f64, decimals: usize) {
    if v.is_nan() {
        out.push_str("nan");
    } else if v.is_infinite() {
        out.push_str(if v > 0.0 { "inf" } else { "-inf" });
    } else {
        out.push_str(&format!("{v:.decimals$}"));
    }
}

fn all_finite(points: &[Point]) -> bool {
    points.iter().all(|p| p[0].is_finite() && p[1].is_finite())
}

/// `x_3..x_67, y_0` style: consecutive indices of one prefix become a range.
fn compress_names(prefix: &str, indices: &[usize], out: &mut Vec<String>) {
    let mut i = 0;
    while i < indices.len() {
        let mut j = i;
        while j + 1 < indices.len() && indices[j + 1] == indices[j] + 1 {
            j += 1;
        }
        if j == i {
            out.push(format!("{prefix}{}", indices[i]));
        } else {
            out.push(format!("{prefix}{}..{prefix}{}", indices[i], indices[j]));
        }
        i = j + 1;
    }
}

// ---------------------------------------------------------------------------------------------
// OpenFace CSV

/// Field positions of the columns we use.
struct Columns {
    names: Vec<String>,
    frame: usize,
    face_id: Option<usize>,
    timestamp: Option<usize>,
    confidence: Option<usize>,
    success: Option<usize>,
    xs: Vec<usize>,
    ys: Vec<usize>,
}

/// Splits a CSV line into trimmed fields, reusing `out`. A single trailing empty field (a line
/// ending in a comma) is dropped, as some writers add one.
fn split_fields<'a>(line: &'a str, out: &mut Vec<&'a str>) {
    out.clear();
    out.extend(line.split(',').map(str::trim));
    if out.len() > 1 && out.last() == Some(&"") {
        out.pop();
    }
}

fn find_columns(path: &Path, header: &str) -> Result<Columns, LandmarkError> {
    let mut names = Vec::new();
    split_fields(header, &mut names);
    let mut position: HashMap<&str, usize> = HashMap::with_capacity(names.len());
    let mut repeated: Vec<&str> = Vec::new();
    for (i, name) in names.iter().enumerate() {
        if position.insert(name, i).is_some() {
            repeated.push(name);
        }
    }
    // Only the columns we read must be unambiguous; OpenFace's other columns are not our business.
    let find = |name: &str| -> Result<Option<usize>, LandmarkError> {
        if repeated.contains(&name) {
            return Err(parse_err(
                path,
                1,
                format!("column {name} appears more than once"),
            ));
        }
        Ok(position.get(name).copied())
    };
    if position.contains_key("x_68") || position.contains_key("y_68") {
        return Err(parse_err(
            path,
            1,
            "columns x_68/y_68: more than 68 points, expected the iBUG 68-point scheme (or 66)"
                .into(),
        ));
    }
    let has_66_only = (0..66).all(|i| {
        position.contains_key(format!("x_{i}").as_str())
            && position.contains_key(format!("y_{i}").as_str())
    }) && (66..68).all(|i| {
        !position.contains_key(format!("x_{i}").as_str())
            && !position.contains_key(format!("y_{i}").as_str())
    });
    let n = if has_66_only { 66 } else { 68 };

    let frame = find("frame")?;
    let mut xs = Vec::with_capacity(n);
    let mut ys = Vec::with_capacity(n);
    let (mut missing_x, mut missing_y) = (Vec::new(), Vec::new());
    for i in 0..n {
        match find(&format!("x_{i}"))? {
            Some(c) => xs.push(c),
            None => missing_x.push(i),
        }
        match find(&format!("y_{i}"))? {
            Some(c) => ys.push(c),
            None => missing_y.push(i),
        }
    }
    let mut missing = Vec::new();
    if frame.is_none() {
        missing.push("frame".to_string());
    }
    compress_names("x_", &missing_x, &mut missing);
    compress_names("y_", &missing_y, &mut missing);
    let (Some(frame), true) = (frame, missing.is_empty()) else {
        return Err(parse_err(
            path,
            1,
            missing_columns(header, &names, n, &missing_x, &missing_y, missing),
        ));
    };
    Ok(Columns {
        frame,
        face_id: find("face_id")?,
        timestamp: find("timestamp")?,
        confidence: find("confidence")?,
        success: find("success")?,
        xs,
        ys,
        names: names.iter().map(|n| n.to_string()).collect(),
    })
}

/// What is wrong with a header that lacks columns we need, and how to fix it: another separator
/// than commas, no landmark columns at all (another tool's CSV), or the list of what is missing.
fn missing_columns(
    header: &str,
    names: &[&str],
    n: usize,
    missing_x: &[usize],
    missing_y: &[usize],
    missing: Vec<String>,
) -> String {
    if let Some(sep) = foreign_separator(header) {
        return format!(
            "the header is separated by {sep}, an OpenFace CSV uses commas (save it with ',' as the \
             separator)"
        );
    }
    if missing_x.len() == n && missing_y.len() == n {
        let shown: Vec<String> = names.iter().take(4).map(|n| quoted(n)).collect();
        let more = if names.len() > 4 { ", …" } else { "" };
        return format!(
            "no x_0…x_67 / y_0…y_67 columns in the header (it has {}{more}; is this an OpenFace \
             FeatureExtraction CSV?)",
            shown.join(", ")
        );
    }
    format!("missing columns {}", missing.join(", "))
}

/// "N fields, expected M", and the separator when the line uses another one than commas.
fn field_count(got: usize, expected: usize, line: &str) -> String {
    match foreign_separator(line) {
        Some(sep) if got == 1 => format!(
            "1 field, expected {expected}: the line is separated by {sep}, an OpenFace CSV uses commas"
        ),
        _ => format!("{got} fields, expected {expected}"),
    }
}

/// OpenFace's 1-based frame number to our 0-based index.
fn parse_frame(s: &str) -> Result<u64, String> {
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

fn parse_face_id(s: &str) -> Result<i64, String> {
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

fn parse_success(s: &str) -> Result<bool, String> {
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
fn parse_row(cols: &Columns, fields: &[&str]) -> Result<(i64, LandmarkRow), String> {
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

/// Parses OpenFace CSV one line at a time, for landmarks that arrive live (a header line first, then
/// one row per frame and face).
pub struct CsvLineParser {
    cols: Columns,
}

impl CsvLineParser {
    /// From the header line (column names, as OpenFace writes them).
    pub fn from_header(header: &str) -> Result<CsvLineParser, String> {
        find_columns(Path::new("<stream>"), header)
            .map(|cols| CsvLineParser { cols })
            .map_err(|e| match e {
                LandmarkError::Parse { message, .. } => message,
                other => other.to_string(),
            })
    }

    /// One data line as (face_id, row).
    pub fn parse(&self, line: &str) -> Result<(i64, LandmarkRow), String> {
        let mut fields = Vec::with_capacity(self.cols.names.len() + 1);
        split_fields(line, &mut fields);
        if fields.len() != self.cols.names.len() {
            return Err(field_count(fields.len(), self.cols.names.len(), line));
        }
        parse_row(&self.cols, &fields)
    }
}

/// Every row of an OpenFace CSV as (face_id, row), sorted by frame, then face; one row per frame
/// and face (a repeated pair is an error naming both lines).
fn parse_openface_faces(path: &Path, text: &str) -> Result<Vec<(i64, LandmarkRow)>, LandmarkError> {
    let mut lines = numbered_lines(text);
    let header = match lines.next() {
        Some((_, h)) if !h.trim().is_empty() => h,
        _ => {
            return Err(LandmarkError::Format {
                path: path.to_path_buf(),
                message: "no CSV header on line 1".into(),
            })
        }
    };
    let cols = find_columns(path, header)?;
    let n_fields = cols.names.len();

    // (frame, face_id, line, row), sorted and de-duplicated below.
    let mut found: Vec<(u64, i64, usize, LandmarkRow)> = Vec::new();
    let mut fields: Vec<&str> = Vec::with_capacity(n_fields + 1);
    for (line_no, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        split_fields(line, &mut fields);
        if fields.len() != n_fields {
            return Err(parse_err(
                path,
                line_no,
                field_count(fields.len(), n_fields, line),
            ));
        }
        let (face_id, row) = parse_row(&cols, &fields).map_err(|m| parse_err(path, line_no, m))?;
        found.push((row.frame, face_id, line_no, row));
    }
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
fn lowest_face_rows(path: &Path, found: Vec<(i64, LandmarkRow)>) -> Vec<LandmarkRow> {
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

// ---------------------------------------------------------------------------------------------
// .pts and CK+

/// One `x y` line of a single-shape file; non-finite values are refused (see the module docs).
fn parse_xy(path: &Path, line_no: usize, line: &str) -> Result<Point, LandmarkError> {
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

fn to_66(path: &Path, points: &[Point]) -> Result<Vec<Point>, LandmarkError> {
    to_paper66(points).ok_or_else(|| LandmarkError::PointCount {
        path: path.to_path_buf(),
        count: points.len(),
    })
}

fn pts_from_text(path: &Path, text: &str) -> Result<Vec<Point>, LandmarkError> {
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

fn ckplus_from_text(path: &Path, text: &str) -> Result<Vec<Point>, LandmarkError> {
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
    use std::path::PathBuf;

    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::super::{FrameLandmarks, INNER_LIPS_66};
    use super::*;

    fn put(dir: &tempfile::TempDir, name: &str, text: &str) -> PathBuf {
        let p = dir.path().join(name);
        std::fs::write(&p, text).expect("write test file");
        p
    }

    /// 68 distinct points with three decimals (so that writing with 3 decimals is exact).
    fn shape68(rng: &mut ChaCha8Rng) -> Vec<Point> {
        (0..68)
            .map(|_| {
                [
                    rng.gen_range(0..600_000) as f64 / 1000.0,
                    rng.gen_range(0..600_000) as f64 / 1000.0,
                ]
            })
            .collect()
    }

    fn header68(face_id: bool) -> String {
        let mut h = String::from("frame");
        if face_id {
            h.push_str(", face_id");
        }
        h.push_str(", timestamp, confidence, success");
        for axis in ["x", "y"] {
            for i in 0..68 {
                h.push_str(&format!(", {axis}_{i}"));
            }
        }
        h
    }

    /// An OpenFace 2.x row: `frame, face_id, timestamp, confidence, success, x.., y..`.
    fn row68(frame1: &str, face: Option<i64>, conf: f64, success: u8, pts: &[Point]) -> String {
        let mut r = frame1.to_string();
        if let Some(f) = face {
            r.push_str(&format!(", {f}"));
        }
        r.push_str(&format!(", 0.033, {conf}, {success}"));
        for axis in 0..2 {
            for p in pts {
                r.push_str(&format!(", {}", p[axis]));
            }
        }
        r
    }

    fn msg(e: LandmarkError) -> String {
        e.to_string()
    }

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
    fn track_get_classifies_every_case() {
        let dir = tempfile::tempdir().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let a = shape68(&mut rng);
        let mut inf = a.clone();
        inf[3][0] = f64::INFINITY;
        let text = [
            header68(true),
            row68("1", Some(0), 0.98, 1, &a),
            row68("2", Some(0), 0.98, 0, &a),
            row68("3", Some(0), 0.2, 1, &a),
            row68("4", Some(0), 0.98, 1, &inf),
            row68("6", Some(0), 0.98, 1, &a).replace(", 0.98,", ", nan,"),
        ]
        .join("\n");
        let track = LandmarkTrack::load(&put(&dir, "a.csv", &text)).unwrap();
        let good = to_paper66(&a).unwrap();
        assert_eq!(track.get(0, 0.5), FrameLandmarks::Good(good));
        assert_eq!(track.get(1, 0.5), FrameLandmarks::Failed);
        assert_eq!(track.get(2, 0.5), FrameLandmarks::LowConfidence(0.2));
        assert!(matches!(track.get(2, 0.1), FrameLandmarks::Good(_)));
        assert_eq!(track.get(3, 0.5), FrameLandmarks::Invalid);
        assert_eq!(track.get(4, 0.5), FrameLandmarks::Missing);
        assert!(matches!(track.get(5, 0.5), FrameLandmarks::LowConfidence(c) if c.is_nan()));
        assert_eq!(track.get(99, 0.5), FrameLandmarks::Missing);
        assert_eq!(track.last_frame(), Some(5));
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

    #[test]
    fn csv_missing_columns_are_listed_compactly() {
        let dir = tempfile::tempdir().unwrap();
        let h = header68(false);
        let no_y = h
            .split(", ")
            .filter(|c| !c.starts_with("y_"))
            .collect::<Vec<_>>();
        let m = msg(
            read_openface_csv(&put(&dir, "a.csv", &format!("{}\n1\n", no_y.join(", "))))
                .unwrap_err(),
        );
        assert!(m.contains("line 1: missing columns y_0..y_67"), "{m}");

        let some = h
            .split(", ")
            .filter(|c| !matches!(*c, "frame" | "x_3" | "x_4" | "x_5" | "y_67"))
            .collect::<Vec<_>>();
        let m = msg(
            read_openface_csv(&put(&dir, "b.csv", &format!("{}\n1\n", some.join(", "))))
                .unwrap_err(),
        );
        assert!(m.contains("missing columns frame, x_3..x_5, y_67"), "{m}");

        let m = msg(read_openface_csv(&put(&dir, "c.csv", "")).unwrap_err());
        assert!(m.contains("no CSV header"), "{m}");

        let twice = format!("{h}, x_7\n");
        let m = msg(read_openface_csv(&put(&dir, "d.csv", &twice)).unwrap_err());
        assert!(m.contains("column x_7 appears more than once"), "{m}");
    }

    /// A CSV saved with another separator (spreadsheets in many locales write ';') used to fail
    /// as "line 1: 141 values, expected 2 (x y)", read as CK+ coordinates.
    #[test]
    fn csv_with_another_separator_says_so() {
        let dir = tempfile::tempdir().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(17);
        let a = shape68(&mut rng);
        for (sep, name) in [("; ", "';'"), (";", "';'"), ("\t", "tabs")] {
            let text = format!(
                "{}\n{}\n",
                header68(true).replace(", ", sep),
                row68("1", Some(0), 0.9, 1, &a).replace(", ", sep)
            );
            let path = put(&dir, "semi.csv", &text);
            let want = format!("the header is separated by {name}, an OpenFace CSV uses commas");
            for m in [
                msg(read_openface_csv(&path).unwrap_err()),
                msg(read_shape(&path).unwrap_err()),
                msg(LandmarkTrack::load(&path).unwrap_err()),
            ] {
                assert!(
                    m.contains(&format!("semi.csv line 1: {want}")),
                    "{sep:?}: {m}"
                );
            }
            let live = CsvLineParser::from_header(text.lines().next().unwrap());
            assert!(live.is_err_and(|m| m.starts_with(&want)));
            let m = msg(read_ckplus(&path).unwrap_err());
            assert!(m.contains("line 1: a CSV header"), "{m}");
        }
        // A comma header with a data row in ';'.
        let text = format!(
            "{}\n{}\n",
            header68(true),
            row68("1", Some(0), 0.9, 1, &a).replace(", ", ";")
        );
        let m = msg(read_openface_csv(&put(&dir, "row.csv", &text)).unwrap_err());
        assert!(
            m.contains(
                "row.csv line 2: 1 field, expected 141: the line is separated by ';', an OpenFace CSV uses commas"
            ),
            "{m}"
        );
    }

    #[test]
    fn csv_without_landmark_columns_asks_whether_it_is_openface() {
        let dir = tempfile::tempdir().unwrap();
        let path = put(
            &dir,
            "gaze.csv",
            "frame, timestamp, gaze_0_x, gaze_0_y, gaze_1_x\n1, 0.0, 0.1, 0.2, 0.3\n",
        );
        let want = "gaze.csv line 1: no x_0…x_67 / y_0…y_67 columns in the header (it has 'frame', \
                    'timestamp', 'gaze_0_x', 'gaze_0_y', …; is this an OpenFace FeatureExtraction CSV?)";
        for m in [
            msg(read_openface_csv(&path).unwrap_err()),
            msg(read_shape(&path).unwrap_err()),
            msg(LandmarkTrack::load(&path).unwrap_err()),
        ] {
            assert!(m.contains(want), "{m}");
        }
        // Some landmark columns but not all: the list of what is missing, as before.
        let path = put(&dir, "few.csv", "frame, x_0, y_0\n1, 2, 3\n");
        let m = msg(read_openface_csv(&path).unwrap_err());
        assert!(m.contains("missing columns x_1..x_67, y_1..y_67"), "{m}");
    }

    fn pts_text(points: &[Point], declared: usize) -> String {
        let mut t = format!("version: 1\nn_points:  {declared}\n{{\n");
        for p in points {
            t.push_str(&format!("{} {}\n", p[0], p[1]));
        }
        t.push_str("}\n");
        t
    }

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

    fn ck_text(points: &[Point]) -> String {
        points
            .iter()
            .map(|p| format!("   {:.7e}   {:.7e}\n", p[0], p[1]))
            .collect()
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

    #[test]
    fn read_shape_and_load_track_choose_by_content() {
        let dir = tempfile::tempdir().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let (a, b, c) = (shape68(&mut rng), shape68(&mut rng), shape68(&mut rng));
        let want = |s: &[Point]| to_paper66(s).unwrap();
        // Names say nothing: content decides.
        let pts = put(&dir, "shape.txt", &pts_text(&a, 68));
        let ck = put(&dir, "shape.pts", &ck_text(&b));
        let mut nan = c.clone();
        nan[0][0] = f64::NAN;
        let csv_text = [
            header68(true),
            row68("1", Some(0), 0.9, 0, &a),
            row68("2", Some(0), 0.9, 1, &nan),
            row68("3", Some(0), 0.9, 1, &c),
        ]
        .join("\n");
        let csv = put(&dir, "shape.dat", &csv_text);
        assert_eq!(read_shape(&pts).unwrap(), want(&a));
        assert_eq!(read_shape(&ck).unwrap(), want(&b));
        assert_eq!(read_shape(&csv).unwrap(), want(&c));

        for (path, shape) in [(&pts, &a), (&ck, &b)] {
            let t = LandmarkTrack::load(path).unwrap();
            assert_eq!(t.rows.len(), 1);
            assert_eq!(t.get(0, 0.99), FrameLandmarks::Good(want(shape)));
            assert_eq!(t.get(1, 0.99), FrameLandmarks::Missing);
        }
        assert_eq!(LandmarkTrack::load(&csv).unwrap().rows.len(), 3);

        let none = [header68(true), row68("1", Some(0), 0.9, 0, &a)].join("\n");
        let m = msg(read_shape(&put(&dir, "none.csv", &none)).unwrap_err());
        assert!(
            m.contains("no row with success = 1 and finite points"),
            "{m}"
        );
    }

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

    #[test]
    fn ibug68_and_paper66_round_trip() {
        let mut rng = ChaCha8Rng::seed_from_u64(14);
        for _ in 0..20 {
            let p66: Vec<Point> = shape68(&mut rng)[..66].to_vec();
            let p68 = to_ibug68(&p66);
            assert_eq!(p68.len(), 68);
            assert_eq!(to_paper66(&p68).unwrap(), p66);
            // The kept points keep their iBUG indices: 68-scheme 61..=63 and 65..=67 are 66-scheme
            // 60..=62 and 63..=65.
            assert_eq!(&p68[61..64], &p66[60..63]);
            assert_eq!(&p68[65..68], &p66[63..66]);
        }
        assert_eq!(to_paper66(&[[0.0; 2]; 67]), None);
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

    #[test]
    fn real_obama_and_openface_files() {
        let test = "real_obama_and_openface_files";
        if let Some(obama) = crate::test_env::shared_data(test, "obama/s01.openface.csv") {
            let t = LandmarkTrack::load(&obama).unwrap();
            assert_eq!(t.rows.len(), 115);
            assert_eq!(t.last_frame(), Some(114));
            assert!(t.rows.iter().all(|r| r.success));
            assert!((0..115).all(|f| matches!(t.get(f, 0.5), FrameLandmarks::Good(_))));
        }
        let Some(test) = crate::test_env::shared_data(test, "openface/OpenFace_Test.csv") else {
            return;
        };
        let rows = read_openface_csv(&test).unwrap();
        let failed = rows.iter().filter(|r| !r.success).count();
        let low = rows
            .iter()
            .filter(|r| r.confidence.is_some_and(|c| c < 0.9))
            .count();
        eprintln!(
            "OpenFace_Test.csv: {} rows, {failed} success=0, {low} confidence < 0.9",
            rows.len()
        );
        assert_eq!(rows.len(), 100);
        assert_eq!(failed, 0);
        assert_eq!(rows[0].frame, 0);
        assert_eq!(rows[1].timestamp, Some(0.001));
        assert_eq!(rows[0].confidence, Some(0.883333));
        // First row's x_0 and y_0 (read with awk), not X_0 = -62.2713 nor gaze_0_x.
        assert_eq!(rows[0].points[0], [277.276, 181.19]);
    }

    #[test]
    fn garbage_input_never_panics() {
        let dir = tempfile::tempdir().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(15);
        let a = shape68(&mut rng);
        let csv = [
            header68(true),
            row68("1", Some(0), 0.9, 1, &a),
            row68("2", Some(0), 0.9, 1, &a),
        ]
        .join("\n");
        let seeds = [csv, pts_text(&a, 68), ck_text(&a)];
        let alphabet = b"0123456789.,-+e \n\r{}:nax_y";
        let path = dir.path().join("g");
        type Reader = fn(&Path) -> Result<(), LandmarkError>;
        let readers: [Reader; 5] = [
            |p| read_openface_csv(p).map(drop),
            |p| read_pts(p).map(drop),
            |p| read_ckplus(p).map(drop),
            |p| read_shape(p).map(drop),
            |p| LandmarkTrack::load(p).map(drop),
        ];
        for round in 0..150 {
            let bytes: Vec<u8> = match round % 3 {
                // Random bytes.
                0 => (0..rng.gen_range(0..400)).map(|_| rng.gen()).collect(),
                // A valid file truncated anywhere (even inside a UTF-8 sequence or a number).
                1 => {
                    let s = seeds[rng.gen_range(0..3)].as_bytes();
                    s[..rng.gen_range(0..=s.len())].to_vec()
                }
                // A valid file with a few characters replaced by plausible ones.
                _ => {
                    let mut s = seeds[rng.gen_range(0..3)].as_bytes().to_vec();
                    for _ in 0..rng.gen_range(1..8) {
                        let i = rng.gen_range(0..s.len());
                        s[i] = alphabet[rng.gen_range(0..alphabet.len())];
                    }
                    s
                }
            };
            std::fs::write(&path, &bytes).unwrap();
            for read in &readers {
                if let Err(e) = read(&path) {
                    assert!(e.to_string().len() < 400, "long message: {e}");
                }
            }
        }
        assert!(matches!(
            read_pts(&dir.path().join("absent")),
            Err(LandmarkError::Io { .. })
        ));
    }

    #[test]
    fn ten_thousand_rows_read_quickly() {
        let dir = tempfile::tempdir().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(16);
        let a = shape68(&mut rng);
        let mut text = header68(true);
        for f in 1..=10_000 {
            text.push('\n');
            text.push_str(&row68(&f.to_string(), Some(0), 0.98, 1, &a));
        }
        let path = put(&dir, "big.csv", &text);
        let t0 = std::time::Instant::now();
        let rows = read_openface_csv(&path).unwrap();
        let dt = t0.elapsed();
        eprintln!("10,000 rows ({} MB) read in {dt:?}", text.len() / 1_000_000);
        assert_eq!(rows.len(), 10_000);
        // Generous bound for a loaded 2-core machine; typical is far below (see the report).
        assert!(dt.as_secs_f64() < 3.0, "{dt:?}");
    }
}
