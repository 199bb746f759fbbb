//! The Face Research Lab London Set as the pool's builder reads it: `manifest.csv` (`subject,
//! expression, image, landmarks, age, gender`, columns found by name) and, for each person, a
//! neutral and a smile photo with their 68-point `.pts` landmarks. Only the builder and the tests
//! read it; nothing of a single person leaves this module except into an average or a fit.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use image::RgbImage;

use super::{BuiltinError, Sex};
use crate::Point;

/// One photo: the image and its 68 landmarks (iBUG order) in its pixels.
#[derive(Debug, Clone)]
pub struct Photo {
    pub image: RgbImage,
    pub points: Vec<Point>,
}

/// One person of the set.
#[derive(Debug, Clone)]
pub struct Person {
    /// The set's id (`001` …).
    pub id: String,
    pub sex: Sex,
    /// `None` where the manifest says `NA`.
    pub age: Option<u32>,
    pub neutral: Photo,
    pub smile: Photo,
}

fn invalid(path: &Path, m: String) -> BuiltinError {
    BuiltinError::Invalid(format!("{}: {m}", path.display()))
}

/// One manifest row: (subject, expression, image, landmarks, age, gender).
type Row = (String, String, PathBuf, PathBuf, Option<u32>, Sex);

/// Parses the manifest's text; `path` only names the file in errors.
pub fn parse_manifest(path: &Path, text: &str) -> Result<Vec<Row>, BuiltinError> {
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let (_, header) = lines
        .next()
        .ok_or_else(|| invalid(path, "empty manifest".into()))?;
    let cols: Vec<String> = header.split(',').map(|c| c.trim().to_lowercase()).collect();
    let find = |name: &str| {
        cols.iter()
            .position(|c| c == name)
            .ok_or_else(|| invalid(path, format!("no column {name:?} in the header {header:?}")))
    };
    let idx = [
        find("subject")?,
        find("expression")?,
        find("image")?,
        find("landmarks")?,
        find("age")?,
        find("gender")?,
    ];
    let mut rows = Vec::new();
    for (i, line) in lines {
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let at = |k: usize| f.get(idx[k]).copied().unwrap_or("");
        let bad = |m: String| invalid(path, format!("line {}: {m}", i + 1));
        if f.len() < cols.len() {
            return Err(bad(format!("{} fields, expected {}", f.len(), cols.len())));
        }
        let age = match at(4) {
            "NA" | "" => None,
            a => Some(
                a.parse()
                    .map_err(|_| bad(format!("age {a:?} is not a number")))?,
            ),
        };
        let sex = match at(5).to_lowercase().as_str() {
            "female" => Sex::Female,
            "male" => Sex::Male,
            g => return Err(bad(format!("gender {g:?} (expected female or male)"))),
        };
        rows.push((
            at(0).to_string(),
            at(1).to_string(),
            PathBuf::from(at(2)),
            PathBuf::from(at(3)),
            age,
            sex,
        ));
    }
    Ok(rows)
}

fn photo(dir: &Path, image: &Path, pts: &Path) -> Result<Photo, BuiltinError> {
    let ipath = dir.join(image);
    let img = image::open(&ipath)
        .map_err(|e| invalid(&ipath, format!("cannot read the photo: {e}")))?
        .to_rgb8();
    let lpath = dir.join(pts);
    let p66 =
        crate::landmarks::read_pts(&lpath).map_err(|e| BuiltinError::Invalid(e.to_string()))?;
    let points = crate::landmarks::to_ibug68(&p66);
    let b = crate::geometry::BBox::of(&points)
        .ok_or_else(|| invalid(&lpath, "landmarks are not finite".into()))?;
    if !b.inside(img.width() as usize, img.height() as usize, -0.5) {
        return Err(invalid(&lpath, "landmarks outside the photo".into()));
    }
    Ok(Photo { image: img, points })
}

/// Reads every person of the set in `dir` (who has both a neutral and a smile), in id order.
pub fn read(dir: &Path) -> Result<Vec<Person>, BuiltinError> {
    let mpath = dir.join("manifest.csv");
    if !dir.is_dir() {
        return Err(invalid(
            dir,
            "no such folder (expected the London set)".into(),
        ));
    }
    let text = std::fs::read_to_string(&mpath)
        .map_err(|e| invalid(&mpath, format!("cannot read the manifest: {e}")))?;
    let rows = parse_manifest(&mpath, &text)?;
    type Slot = (Option<Photo>, Option<Photo>, Option<u32>, Option<Sex>);
    let mut people: BTreeMap<String, Slot> = BTreeMap::new();
    for (subject, expr, image, pts, age, sex) in rows {
        let slot = people.entry(subject.clone()).or_default();
        if slot.3.is_some_and(|s| s != sex) {
            return Err(invalid(
                &mpath,
                format!("subject {subject} has two genders"),
            ));
        }
        slot.2 = slot.2.or(age);
        slot.3 = Some(sex);
        match expr.as_str() {
            "neutral" => slot.0 = Some(photo(dir, &image, &pts)?),
            "smile" => slot.1 = Some(photo(dir, &image, &pts)?),
            _ => {}
        }
    }
    let all: Vec<Person> = people
        .into_iter()
        .filter_map(|(id, (n, s, age, sex))| {
            Some(Person {
                id,
                sex: sex?,
                age,
                neutral: n?,
                smile: s?,
            })
        })
        .collect();
    if all.is_empty() {
        return Err(invalid(
            &mpath,
            "no person with a neutral and a smile photo".into(),
        ));
    }
    Ok(all)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn manifest_rows_and_errors() {
        let p = Path::new("m.csv");
        let rows = parse_manifest(
            p,
            "subject,expression,image,landmarks,age,gender\n001,neutral,a.jpg,a.pts,24,female\n\
             002,smile,b.jpg,b.pts,NA,male\n",
        )
        .unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[0].4, Some(24));
        assert_eq!(rows[1].4, None);
        assert_eq!(rows[1].5, Sex::Male);
        let e = parse_manifest(p, "subject,image\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("expression"), "{e}");
        let e = parse_manifest(
            p,
            "subject,expression,image,landmarks,age,gender\n1,n,a,b,x,male\n",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("line 2") && e.contains("age"), "{e}");
        let e = read(Path::new("/nonexistent/london"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("no such folder"), "{e}");
    }
}
