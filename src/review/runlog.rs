//! What the de-identification run said about itself, read back for the page: the run report's
//! per-face counts and targets (`fat deidentify --report`) and the per-frame log (`--frames-log`),
//! whose rows give each face's status in each frame.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Deserialize;

use super::ReviewError;
use crate::geometry::BBox;
use crate::pipeline::{FaceCounts, RunReport, Setting};

/// A face's target as the run report names it.
#[derive(Debug, Clone, Deserialize)]
pub struct TargetFacts {
    pub name: String,
    #[serde(default)]
    pub builtin: bool,
    /// The recognizer's distance from the person to the target's photo, when fat chose it.
    #[serde(default)]
    pub distance: Option<f64>,
}

#[derive(Debug, Clone, Copy, Deserialize)]
struct Counts {
    #[serde(default)]
    replaced: u64,
    #[serde(default)]
    held: u64,
    #[serde(default)]
    obscured: u64,
    #[serde(default)]
    caught: u64,
}

/// The run report's figures the page shows.
#[derive(Debug, Clone, Default)]
pub struct RunFacts {
    pub frames: u64,
    pub method: String,
    pub faces: BTreeMap<String, FaceCounts>,
    pub targets: BTreeMap<String, TargetFacts>,
    pub verifier_caught: u64,
    pub warnings: Vec<String>,
    /// How the output was made (the report's `settings`; empty in a report of a fat before it).
    pub settings: Vec<Setting>,
    /// The run's command line, when the report has it.
    pub command: Option<String>,
}

#[derive(Deserialize)]
struct ReportFile {
    #[serde(default)]
    frames: u64,
    #[serde(default)]
    method: String,
    #[serde(default)]
    faces: BTreeMap<String, Counts>,
    #[serde(default)]
    targets: BTreeMap<String, TargetFacts>,
    #[serde(default)]
    verifier_caught: u64,
    #[serde(default)]
    warnings: Vec<String>,
    #[serde(default)]
    settings: Vec<Setting>,
    #[serde(default)]
    command: Option<String>,
}

impl RunFacts {
    /// The facts of a report in memory (`fat deidentify --audit --html`).
    pub fn of(r: &RunReport) -> RunFacts {
        RunFacts {
            frames: r.frames,
            method: r.method.clone(),
            faces: r.faces.clone(),
            targets: r
                .targets
                .iter()
                .map(|(k, t)| {
                    let facts = TargetFacts {
                        name: t.name.clone(),
                        builtin: t.builtin,
                        distance: t.distance,
                    };
                    (k.clone(), facts)
                })
                .collect(),
            verifier_caught: r.verifier_caught,
            warnings: r.warnings.clone(),
            settings: r.settings.clone(),
            command: r.command.clone(),
        }
    }

    /// How the output was made, as the page lists it: each setting, then the command line.
    pub fn made_with(&self) -> Vec<(String, String)> {
        let mut v: Vec<(String, String)> = self
            .settings
            .iter()
            .map(|s| (s.flag.clone(), s.value.clone()))
            .collect();
        v.extend(self.command.clone().map(|c| ("command".to_string(), c)));
        v
    }

    /// Reads a run report written by `fat deidentify --report`.
    pub fn load(path: &Path) -> Result<RunFacts, ReviewError> {
        let text = std::fs::read_to_string(path).map_err(|e| ReviewError::Read {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        let r: ReportFile = serde_json::from_str(&text).map_err(|e| ReviewError::Read {
            path: path.to_path_buf(),
            message: format!("not a run report of `fat deidentify --report`: {e}"),
        })?;
        Ok(RunFacts {
            frames: r.frames,
            method: r.method,
            faces: r
                .faces
                .into_iter()
                .map(|(k, c)| {
                    let counts = FaceCounts {
                        replaced: c.replaced,
                        held: c.held,
                        obscured: c.obscured,
                        caught: c.caught,
                    };
                    (k, counts)
                })
                .collect(),
            targets: r.targets,
            verifier_caught: r.verifier_caught,
            warnings: r.warnings,
            settings: r.settings,
            command: r.command,
        })
    }
}

/// What the run did to a face in a frame (a row of the frames log).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Status {
    Replaced,
    Held,
    Obscured,
    /// A face the verifier found that fat had not drawn or obscured (it was then filled).
    Caught,
}

impl Status {
    fn parse(s: &str) -> Option<Status> {
        Some(match s {
            "replaced" => Status::Replaced,
            "held" => Status::Held,
            "obscured" => Status::Obscured,
            "caught" => Status::Caught,
            _ => return None,
        })
    }
}

/// One row of the frames log.
#[derive(Debug, Clone, Copy)]
pub struct Row {
    /// 1-based, as in the log.
    pub frame: u64,
    /// `None`: a verifier's catch or a whole-frame fill.
    pub face: Option<i64>,
    pub status: Status,
    pub bbox: Option<BBox>,
}

/// The frames log, read back.
#[derive(Debug, Clone, Default)]
pub struct FramesLog {
    pub rows: Vec<Row>,
}

impl FramesLog {
    /// Reads a `--frames-log` CSV (`frame,pts,face_id,status,x0,y0,x1,y1,target`).
    pub fn load(path: &Path) -> Result<FramesLog, ReviewError> {
        let err = |line: usize, message: String| ReviewError::Read {
            path: path.to_path_buf(),
            message: format!("line {line}: {message}"),
        };
        let mut reader = csv::ReaderBuilder::new()
            .flexible(true)
            .from_path(path)
            .map_err(|e| err(0, e.to_string()))?;
        let mut rows = Vec::new();
        for (i, rec) in reader.records().enumerate() {
            let line = i + 2;
            let rec = rec.map_err(|e| err(line, e.to_string()))?;
            let field = |k: usize| rec.get(k).unwrap_or("").trim();
            let frame = field(0)
                .parse()
                .map_err(|_| err(line, format!("frame {:?} is not a number", field(0))))?;
            let face = match field(2) {
                "" => None,
                s => Some(
                    s.parse()
                        .map_err(|_| err(line, format!("face_id {s:?} is not a number")))?,
                ),
            };
            let status = Status::parse(field(3)).ok_or_else(|| {
                err(
                    line,
                    format!(
                        "status {:?} (expected replaced, held, obscured or caught)",
                        field(3)
                    ),
                )
            })?;
            let c: Vec<Option<f64>> = (4..8).map(|k| field(k).parse().ok()).collect();
            let bbox = match c[..] {
                [Some(x0), Some(y0), Some(x1), Some(y1)] => Some(BBox { x0, y0, x1, y1 }),
                _ => None,
            };
            rows.push(Row {
                frame,
                face,
                status,
                bbox,
            });
        }
        Ok(FramesLog { rows })
    }

    /// Each face's status per frame (1-based frame → status), by face id.
    pub fn timelines(&self) -> BTreeMap<i64, BTreeMap<u64, Status>> {
        let mut t: BTreeMap<i64, BTreeMap<u64, Status>> = BTreeMap::new();
        for r in &self.rows {
            if let Some(id) = r.face {
                t.entry(id).or_default().insert(r.frame, r.status);
            }
        }
        t
    }

    /// The last frame the log names.
    pub fn last_frame(&self) -> u64 {
        self.rows.iter().map(|r| r.frame).max().unwrap_or(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frames_log_reads_back_per_face() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("log.csv");
        std::fs::write(
            &p,
            "frame,pts,face_id,status,x0,y0,x1,y1,target\n\
             1,0,0,replaced,10,20,110,140,builtin:a\n\
             2,512,0,held,11,20,111,140,builtin:a\n\
             2,512,,caught,300,40,380,120,\n\
             3,1024,0,obscured,,,,,\n",
        )
        .unwrap();
        let log = FramesLog::load(&p).unwrap();
        assert_eq!(log.rows.len(), 4);
        assert_eq!(log.last_frame(), 3);
        let t = log.timelines();
        let face = &t[&0];
        assert_eq!(face[&1], Status::Replaced);
        assert_eq!(face[&2], Status::Held);
        assert_eq!(face[&3], Status::Obscured);
        assert!(log.rows[3].bbox.is_none());
        assert_eq!(log.rows[2].face, None);
        assert_eq!(log.rows[2].status, Status::Caught);
        std::fs::write(&p, "frame,pts,face_id,status\n1,0,0,melted\n").unwrap();
        let e = FramesLog::load(&p).unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("melted"), "{e}");
    }
}
