//! What a run did, counted from the frames as they leave the pipeline: per frame and per face
//! (replaced, held, obscured, caught by the verifier), the reasons, the per-frame evidence log
//! (`--frames-log`), the report and its one-line summary.

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::stats::{LatencyStats, Summary, Timings, STAGES};
use super::{FaceStatus, Frame, PipelineError};
use crate::geometry::BBox;

/// Frames of one face by what was done to it.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq, Eq)]
pub struct FaceCounts {
    pub replaced: u64,
    pub held: u64,
    pub obscured: u64,
    /// Frames of this face's in which the verifier also caught a face (of any id) not drawn by fat.
    pub caught: u64,
}

/// What happened to the faces of a run, and how long it took.
#[derive(Debug, Clone, Serialize)]
pub struct RunReport {
    /// Frames written (or shown).
    pub frames: u64,
    /// Frames dropped to keep the delay bounded (live runs; offline nothing is dropped).
    pub dropped: u64,
    /// Frames by their worst face: obscured when any face (or the whole frame) was obscured, else
    /// held when any was held, else replaced; frames without any face are `no_face`.
    pub replaced: u64,
    pub held: u64,
    pub obscured: u64,
    pub no_face: u64,
    /// Frames filled whole (no face place known).
    pub whole_frame: u64,
    /// Faces the verifier found in composited frames that fat had not drawn or obscured (and then
    /// obscured), and the frames they were in.
    pub verifier_caught: u64,
    pub verifier_caught_frames: u64,
    /// Frames the verifier's small-face check looked at (offline, every `--verify-small-every`
    /// frames; each covers the frames since the last).
    pub verifier_small_checks: u64,
    /// Frames per face id.
    pub faces: BTreeMap<String, FaceCounts>,
    /// The target of each face id that had one (the last it had, when a face changed targets).
    pub targets: BTreeMap<String, FaceTarget>,
    /// Faces whose own landmarks were unusable, by reason (face-frames).
    pub rejected: BTreeMap<String, u64>,
    /// Shot changes detected.
    pub cuts: u64,
    /// The built-in tracker's counters, when it found the landmarks: the per-face trackers' (frames
    /// where a followed face had no landmarks, crop checks, …) and the whole-frame search's
    /// (`searches`, `faces` started).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tracker: Option<crate::track::TrackStats>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub face_search: Option<crate::track::multi::MultiStats>,
    /// The tracker's first pass over the whole clip (`first_pass`), when there was one: its time is
    /// not in `stages` (the second pass replays what it saw).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub first_pass: Option<FirstPassReport>,
    pub interrupted: bool,
    /// The whole run, both passes.
    pub wall_s: f64,
    pub fps: f64,
    pub method: String,
    /// Time inside each stage.
    pub stages: BTreeMap<String, Summary>,
    /// Time waiting in the channel before each stage.
    pub waits: BTreeMap<String, Summary>,
    pub end_to_end: Summary,
    pub output: String,
    /// Each stream of the input and what became of it in the output: the video `encoded`, the
    /// others `copied` (with the packets copied), `rebuilt` (an mp4 chapter or timecode track,
    /// which the output writes anew), `left` out as asked (`--no-audio`) or `dropped` with a
    /// warning saying why. Empty when nothing was written (live runs without a recording).
    pub streams: Vec<crate::video::StreamOutcome>,
    /// The run's warnings (the first few), as logged: a non-empty list means the result is not
    /// quite what was asked for (`--strict` makes that an error).
    pub warnings: Vec<String>,
    /// How the output was made (`fat deidentify`): every de-identification flag with its value
    /// (given or default), the targets and the landmark file, in the order the review page lists
    /// them; empty when the front end did not say (live runs).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub settings: Vec<Setting>,
    /// The command line of the run, when the front end gave it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub command: Option<String>,
    /// Every frame's stage instants (frame index, timings), when asked for (live runs).
    #[serde(skip)]
    pub timeline: Vec<(u64, Timings)>,
}

/// A setting of the run as the review page shows it: a flag (`--crf`) and its value (empty for a
/// switch such as `--audit`).
#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq, Eq)]
pub struct Setting {
    pub flag: String,
    pub value: String,
}

/// The target a face was given.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct FaceTarget {
    /// The target's name (a built-in target's, or the user's file's label).
    pub name: String,
    /// Whether it is a built-in target.
    pub builtin: bool,
    /// The face recognizer's distance from the person to the target, when the target was chosen
    /// by it (built-in targets).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub distance: Option<f64>,
    /// The person's apparent sex to the classifier, when the target was chosen by it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub apparent_sex: Option<crate::builtin::Sex>,
}

/// What the first pass did.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct FirstPassReport {
    pub frames: u64,
    pub wall_s: f64,
    /// The tracker's mean time per frame (ms).
    pub tracker_ms: f64,
}

impl RunReport {
    /// The report of `tally` and `stats` over `wall_s` seconds; the counters that only some runs
    /// have (dropped frames, the tracker's, the timeline) are empty.
    pub fn new(
        tally: &Tally,
        stats: &LatencyStats,
        wall_s: f64,
        method: String,
        output: String,
    ) -> RunReport {
        warn_if_mostly_without_a_face(tally.frames, tally.no_face);
        RunReport {
            frames: tally.frames,
            dropped: 0,
            replaced: tally.replaced,
            held: tally.held,
            obscured: tally.obscured,
            no_face: tally.no_face,
            whole_frame: tally.whole_frame,
            verifier_caught: tally.caught,
            verifier_caught_frames: tally.caught_frames,
            verifier_small_checks: 0,
            faces: tally.faces_by_id(),
            targets: BTreeMap::new(),
            rejected: tally.rejected.clone(),
            cuts: tally.cuts,
            tracker: None,
            face_search: None,
            first_pass: None,
            interrupted: false,
            wall_s,
            fps: tally.frames as f64 / wall_s.max(1e-9),
            method,
            stages: stats.stages(),
            waits: stats.waits(),
            end_to_end: stats.end_to_end(),
            output,
            streams: Vec::new(),
            warnings: crate::warnings::messages(),
            settings: Vec::new(),
            command: None,
            timeline: Vec::new(),
        }
    }

    /// The one-line summary printed at the end of a run.
    pub fn summary_line(&self) -> String {
        let stages: Vec<String> = STAGES
            .iter()
            .map(|s| format!("{s} {:.2}", self.stages.get(*s).map_or(0.0, |v| v.mean_ms)))
            .collect();
        let faces: Vec<String> = self
            .faces
            .iter()
            .map(|(id, c)| {
                let target = self
                    .targets
                    .get(id)
                    .map(|t| format!(" ({})", t.name))
                    .unwrap_or_default();
                format!(
                    "face {id}{target}: {}/{}/{}",
                    c.replaced, c.held, c.obscured
                )
            })
            .collect();
        format!(
            "{} frames ({:.1} fps): {} replaced, {} held, {} obscured, {} without a face; {} face{} \
             (replaced/held/obscured frames){}{}; verifier caught {}{}{}; mean ms per stage: {}",
            self.frames,
            self.fps,
            self.replaced,
            self.held,
            self.obscured,
            self.no_face,
            self.faces.len(),
            if self.faces.len() == 1 { "" } else { "s" },
            if faces.is_empty() {
                String::new()
            } else {
                format!(" {}", faces.join(", "))
            },
            if self.cuts > 0 {
                format!(", {} cuts", self.cuts)
            } else {
                String::new()
            },
            self.verifier_caught,
            self.tracker
                .map(|t| format!(", tracker lost a face in {} frames", t.no_face))
                .unwrap_or_default()
                + &self
                    .face_search
                    .filter(|s| s.dropped > 0)
                    .map(|s| format!(", {} faces dropped unseen", s.dropped))
                    .unwrap_or_default()
                + &self
                    .first_pass
                    .map(|p| format!(", first pass {:.1} s ({:.2} ms a frame tracking)", p.wall_s, p.tracker_ms))
                    .unwrap_or_default(),
            if self.interrupted {
                " (interrupted)"
            } else {
                ""
            },
            stages.join(", ")
        )
    }
}

/// A run in which most frames had no face at all is warned about (an error under `--strict`): a face
/// that neither the landmark source nor the verifier finds (squeezed, turned, too small for
/// `--min-face`) is written as it is, and nothing else would say so.
pub fn warn_if_mostly_without_a_face(frames: u64, no_face: u64) {
    if frames > 0 && no_face * 2 > frames {
        tracing::warn!(
            "no face was found in {no_face} of {frames} frames, and those frames are written as they \
             are: if a face is there that was not found (turned, squeezed, smaller than --min-face), \
             it is not de-identified: look at the output, and check it with `fat audit`"
        );
    }
}

/// The per-frame evidence (`--frames-log`): `frame,pts,face_id,status,x0,y0,x1,y1,target`, one row
/// per frame and face, and one per face the verifier caught (no face id). The box is what fat
/// changed for that face (inside the frame), empty when nothing was (a face wholly outside it); the
/// target is the name of the face's target, empty for a face without one.
pub struct FramesLog {
    path: PathBuf,
    file: crate::outfile::OutFile,
    out: std::io::BufWriter<std::fs::File>,
    /// The run's target names, by index.
    names: Vec<String>,
}

impl FramesLog {
    /// Starts the log at `path` (through a temporary name, renamed by [`FramesLog::finish`]).
    pub fn create(path: &Path, names: Vec<String>) -> Result<FramesLog, PipelineError> {
        let err = |source| PipelineError::Output {
            path: path.to_path_buf(),
            source,
        };
        let file = crate::outfile::OutFile::begin(path, &[])?;
        let mut out = std::io::BufWriter::new(file.create_file().map_err(err)?);
        writeln!(out, "frame,pts,face_id,status,x0,y0,x1,y1,target").map_err(err)?;
        Ok(FramesLog {
            path: path.to_path_buf(),
            file,
            out,
            // Names are the user's labels: kept one CSV field wide, once, not per row.
            names: names
                .into_iter()
                .map(|n| n.replace([',', '\n', '\r', '"'], "_"))
                .collect(),
        })
    }

    fn row(
        &mut self,
        f: &Frame,
        id: Option<i64>,
        status: &str,
        b: Option<BBox>,
        target: Option<usize>,
    ) -> Result<(), PipelineError> {
        let pts = f.pts.map(|p| p.to_string()).unwrap_or_default();
        let id = id.map(|i| i.to_string()).unwrap_or_default();
        let b = b.map_or(",,,".to_string(), |b| {
            format!("{:.0},{:.0},{:.0},{:.0}", b.x0, b.y0, b.x1, b.y1)
        });
        let target = target
            .and_then(|t| self.names.get(t))
            .map_or("", String::as_str);
        writeln!(self.out, "{},{pts},{id},{status},{b},{target}", f.index + 1).map_err(|source| {
            PipelineError::Output {
                path: self.path.clone(),
                source,
            }
        })
    }

    fn frame(&mut self, f: &Frame) -> Result<(), PipelineError> {
        for s in &f.faces {
            self.row(
                f,
                Some(s.id),
                s.status.name(),
                super::verify::union_of(&s.touched),
                s.target,
            )?;
        }
        if f.faces.is_empty() && f.whole_frame.is_some() {
            let all = BBox {
                x0: 0.0,
                y0: 0.0,
                x1: f.image.width as f64,
                y1: f.image.height as f64,
            };
            self.row(f, None, "obscured", Some(all), None)?;
        }
        for c in &f.caught {
            self.row(f, None, "caught", Some(*c), None)?;
        }
        Ok(())
    }

    /// Flushes the log and gives it its final name (its errors are the run's).
    pub fn finish(mut self) -> Result<(), PipelineError> {
        self.out.flush().map_err(|source| PipelineError::Output {
            path: self.path.clone(),
            source,
        })?;
        drop(self.out);
        Ok(self.file.commit()?)
    }
}

/// Counts frames and faces as they leave the pipeline (offline: the encoder; live: the sink).
#[derive(Default)]
pub struct Tally {
    pub frames: u64,
    pub replaced: u64,
    pub held: u64,
    pub obscured: u64,
    pub no_face: u64,
    pub whole_frame: u64,
    pub caught: u64,
    pub caught_frames: u64,
    pub cuts: u64,
    pub faces: BTreeMap<i64, FaceCounts>,
    /// The last target index each face had.
    pub face_targets: BTreeMap<i64, usize>,
    pub rejected: BTreeMap<String, u64>,
    pub log: Option<FramesLog>,
}

impl Tally {
    /// Counts one frame (its image must be the composited one, before it is encoded).
    pub fn take(&mut self, f: &Frame) -> Result<(), PipelineError> {
        self.frames += 1;
        match f.status() {
            Some(FaceStatus::Replaced) => self.replaced += 1,
            Some(FaceStatus::Held) => self.held += 1,
            Some(FaceStatus::Obscured) => self.obscured += 1,
            None => self.no_face += 1,
        }
        self.whole_frame += f.whole_frame.is_some() as u64;
        self.cuts += f.cut as u64;
        self.caught += distinct_places(&f.caught) as u64;
        self.caught_frames += (!f.caught.is_empty()) as u64;
        for s in &f.faces {
            let c = self.faces.entry(s.id).or_default();
            if let Some(t) = s.target {
                self.face_targets.insert(s.id, t);
            }
            match s.status {
                FaceStatus::Replaced => c.replaced += 1,
                FaceStatus::Held => c.held += 1,
                FaceStatus::Obscured => c.obscured += 1,
            }
            c.caught += (!f.caught.is_empty()) as u64;
            if let Some(r) = s.rejection() {
                *self
                    .rejected
                    .entry(format!("{r:?}").to_lowercase())
                    .or_default() += 1;
            }
        }
        if let (Some(r), true) = (f.whole_frame, f.faces.is_empty()) {
            *self
                .rejected
                .entry(format!("{r:?}").to_lowercase())
                .or_default() += 1;
        }
        if let Some(log) = &mut self.log {
            log.frame(f)?;
        }
        Ok(())
    }

    /// Each face's target, named from the run's `names` (built-in ones marked), with the chooser's
    /// record of how built-in targets were chosen.
    pub fn targets(
        &self,
        names: &[(String, bool)],
        choices: &[super::choose::Choice],
    ) -> BTreeMap<String, FaceTarget> {
        self.face_targets
            .iter()
            .filter_map(|(&id, &t)| {
                let (name, builtin) = names.get(t)?;
                let choice = choices.iter().rev().find(|c| c.face == id && c.target == t);
                Some((
                    id.to_string(),
                    FaceTarget {
                        name: name.clone(),
                        builtin: *builtin,
                        distance: choice.and_then(|c| c.distance),
                        apparent_sex: choice.and_then(|c| c.sex),
                    },
                ))
            })
            .collect()
    }

    /// Counts by face id, keyed as strings (JSON object keys).
    fn faces_by_id(&self) -> BTreeMap<String, FaceCounts> {
        self.faces
            .iter()
            .map(|(k, v)| (k.to_string(), *v))
            .collect()
    }
}

/// Writes rows of `source | output` images, each scaled to at most 640 px wide.
pub fn write_side_by_side(
    path: &Path,
    pairs: &[(crate::frame::Yuv420, crate::frame::Yuv420)],
    spec: crate::frame::ColorSpec,
) -> Result<(), PipelineError> {
    if pairs.is_empty() {
        return Ok(());
    }
    let (w0, h0) = (pairs[0].0.width as u32, pairs[0].0.height as u32);
    let scale = (640.0 / w0 as f64).min(1.0);
    let (w, h) = (
        ((w0 as f64 * scale) as u32).max(1),
        ((h0 as f64 * scale) as u32).max(1),
    );
    let mut sheet = image::RgbImage::from_pixel(
        2 * w + 8,
        pairs.len() as u32 * (h + 8),
        image::Rgb([255, 255, 255]),
    );
    for (row, (a, b)) in pairs.iter().enumerate() {
        for (col, img) in [a, b].iter().enumerate() {
            let rgb = img.to_rgb(spec);
            let small = image::imageops::resize(&rgb, w, h, image::imageops::FilterType::Triangle);
            image::imageops::replace(
                &mut sheet,
                &small,
                (col as u32 * (w + 8)) as i64,
                (row as u32 * (h + 8)) as i64,
            );
        }
    }
    Ok(crate::outfile::save_image(path, &sheet, &[])?)
}

/// The number of places among a frame's fills: a fill that overlaps an earlier one is the same face
/// filled again (the verifier fills a face at each place it may be, which overlap).
fn distinct_places(fills: &[crate::geometry::BBox]) -> usize {
    fills
        .iter()
        .enumerate()
        .filter(|&(i, b)| fills[..i].iter().all(|a| a.intersection_area(b) <= 0.0))
        .count()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overlapping_fills_are_one_place() {
        let b = |x0: f64, x1: f64| crate::geometry::BBox {
            x0,
            y0: 0.0,
            x1,
            y1: 10.0,
        };
        assert_eq!(distinct_places(&[]), 0);
        // Two overlapping fills of one face, a third overlapping the second, one apart.
        let fills = [b(0.0, 10.0), b(5.0, 15.0), b(14.0, 20.0), b(30.0, 40.0)];
        assert_eq!(distinct_places(&fills), 2);
        // Touching is not overlapping.
        assert_eq!(distinct_places(&[b(0.0, 10.0), b(10.0, 20.0)]), 2);
    }
}
