//! An OpenFace CSV's header: where the columns `fat` reads are (found by name, as OpenFace's column
//! set varies with its options), and, when some are missing, what is wrong with the file and how
//! to fix it (another separator than commas, another tool's CSV, the list of missing names).

use std::collections::HashMap;
use std::path::Path;

use super::super::LandmarkError;
use super::shared::{parse_err, quoted};

/// Field positions of the columns we use.
/// A single trailing empty field (a line ending in a comma) is dropped, as some writers add one.
pub(super) fn without_trailing_empty<'a, 'b>(fields: &'b [&'a str]) -> &'b [&'a str] {
    match fields {
        [rest @ .., ""] if !rest.is_empty() => rest,
        _ => fields,
    }
}

pub(super) struct Columns {
    pub(super) names: Vec<String>,
    pub(super) frame: usize,
    pub(super) face_id: Option<usize>,
    pub(super) timestamp: Option<usize>,
    pub(super) confidence: Option<usize>,
    pub(super) success: Option<usize>,
    pub(super) xs: Vec<usize>,
    pub(super) ys: Vec<usize>,
}

/// The columns of a header whose fields are `names` (split by [`super::records`]); `header` is its
/// line as written, for saying which separator it uses instead of commas.
pub(super) fn find_columns(
    path: &Path,
    header: &str,
    names: &[&str],
) -> Result<Columns, LandmarkError> {
    let names = without_trailing_empty(names);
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
            missing_columns(header, names, n, &missing_x, &missing_y, missing),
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
pub(super) fn missing_columns(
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
pub(super) fn field_count(got: usize, expected: usize, line: &str) -> String {
    match foreign_separator(line) {
        Some(sep) if got == 1 => format!(
            "1 field, expected {expected}: the line is separated by {sep}, an OpenFace CSV uses commas"
        ),
        _ => format!("{got} fields, expected {expected}"),
    }
}

/// tabs (as spreadsheets in many locales save "CSV").
pub(super) fn foreign_separator(line: &str) -> Option<&'static str> {
    let count = |c: char| line.matches(c).count();
    let commas = count(',');
    [(';', "';'"), ('\t', "tabs"), ('|', "'|'")]
        .into_iter()
        .find(|&(c, _)| count(c) > commas)
        .map(|(_, name)| name)
}

/// `x_3..x_67, y_0` style: consecutive indices of one prefix become a range.
pub(super) fn compress_names(prefix: &str, indices: &[usize], out: &mut Vec<String>) {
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

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::super::super::LandmarkTrack;
    use super::super::test_util::*;
    use super::super::{read_ckplus, read_openface_csv, read_shape, CsvLineParser};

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
}
