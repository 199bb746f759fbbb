//! The page's faces: each face the run de-identified, with its target and what the run did to it
//! (from the run report and the frames log), joined to the audit's figures for the same face, and a
//! strip of its status over the video.
//!
//! The run and the audit number faces each with its own tracker, so the two are joined by place:
//! an audit face belongs to the run face whose changed box (the frames log's) covers most of its
//! landmark box over the sampled frames. Without a log, a run and an audit of one face each are the
//! same face; otherwise an audit face stays a row of its own.

use std::collections::{BTreeMap, HashMap};

use super::html::{esc, num, pct};
use super::runlog::{FramesLog, RunFacts, Status};
use crate::audit::report::FaceReport;
use crate::audit::{Audit, SAME_PERSON};
use crate::geometry::BBox;

/// An audit face joins a run face when the run's box covers at least this share of its landmark box,
/// on average over its sampled frames.
const JOIN_COVER: f64 = 0.3;

/// The run face id of each audit face that has one.
pub fn join(audit: &Audit, log: Option<&FramesLog>, run: Option<&RunFacts>) -> BTreeMap<i64, i64> {
    let audit_ids: Vec<i64> = audit
        .report
        .per_face
        .keys()
        .filter_map(|k| k.parse().ok())
        .collect();
    let Some(log) = log else {
        let run_ids: Vec<i64> = run
            .map(|r| r.faces.keys().filter_map(|k| k.parse().ok()).collect())
            .unwrap_or_default();
        return match (&audit_ids[..], &run_ids[..]) {
            ([a], [r]) => BTreeMap::from([(*a, *r)]),
            _ => BTreeMap::new(),
        };
    };
    let mut at: HashMap<u64, Vec<(i64, BBox)>> = HashMap::new();
    for r in &log.rows {
        if let (Some(id), Some(b)) = (r.face, r.bbox) {
            at.entry(r.frame).or_default().push((id, b));
        }
    }
    let mut cover: BTreeMap<i64, (BTreeMap<i64, f64>, u64)> = BTreeMap::new();
    for f in &audit.faces {
        let Some(a) = BBox::of(&f.original) else {
            continue;
        };
        let area = (a.width() * a.height()).max(1e-9);
        let (by_run, n) = cover.entry(f.id).or_default();
        *n += 1;
        for (id, b) in at.get(&(f.frame + 1)).into_iter().flatten() {
            *by_run.entry(*id).or_default() += a.intersection_area(b) / area;
        }
    }
    cover
        .into_iter()
        .filter_map(|(aid, (by_run, n))| {
            let (rid, s) = by_run.into_iter().max_by(|x, y| x.1.total_cmp(&y.1))?;
            (s / n.max(1) as f64 >= JOIN_COVER).then_some((aid, rid))
        })
        .collect()
}

/// The audit's figures of several audit faces (one run face the audit's tracker followed in parts).
#[derive(Debug, Default, Clone, Copy)]
struct Measured {
    frames: u64,
    reidentified: u64,
    min_distance: Option<f64>,
    leaked: u64,
}

fn measured<'a>(faces: impl Iterator<Item = &'a FaceReport>) -> Option<Measured> {
    let mut m: Option<Measured> = None;
    for f in faces {
        let s = m.get_or_insert_with(Measured::default);
        s.frames += f.frames;
        s.reidentified += f.reidentified_frames;
        s.leaked += f.leaked_frames;
        s.min_distance = match (s.min_distance, f.min_distance_to_source) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        };
    }
    m
}

const COLOURS: [(Status, &str, &str); 4] = [
    (Status::Replaced, "#4caf50", "replaced by the target"),
    (
        Status::Held,
        "#f2c744",
        "held (the last good face kept for a moment)",
    ),
    (Status::Obscured, "#7a7a7a", "obscured (filled)"),
    (
        Status::Caught,
        "#d32f2f",
        "caught by the checker and filled",
    ),
];

fn colour(s: Status) -> &'static str {
    COLOURS.iter().find(|c| c.0 == s).map_or("#fff", |c| c.1)
}

/// The legend of the strips.
pub fn legend() -> String {
    let mut s = String::from("<p class=\"legend\">");
    for (_, c, words) in COLOURS {
        s += &format!("<span><i class=\"sw\" style=\"background:{c}\"></i>{words}</span>");
    }
    s += "<span><i class=\"sw\" style=\"background:#fff\"></i>not in the frame</span>";
    s += "<span><i class=\"sw\" style=\"background:#000\"></i>audit: recognized as the person</span></p>";
    s
}

/// A strip of `statuses` (1-based frame → status) over `frames` frames, with the audit's
/// re-identified frames (0-based) marked in black below: an inline SVG.
pub fn strip(statuses: &BTreeMap<u64, Status>, frames: u64, reid: &[u64]) -> String {
    let n = frames.max(1) as f64;
    let (w, h) = (1000.0, 28.0);
    let mut s = format!(
        "<svg class=\"strip\" viewBox=\"0 0 {w} {}\" role=\"img\" aria-label=\"status per frame\">\
         <rect x=\"0\" y=\"0\" width=\"{w}\" height=\"{h}\" fill=\"#fff\" stroke=\"#999\"/>",
        h + 10.0
    );
    // Runs of one status make one rectangle each.
    let mut run: Option<(u64, u64, Status)> = None;
    let flush = |r: Option<(u64, u64, Status)>, s: &mut String| {
        if let Some((a, b, st)) = r {
            let x = (a - 1) as f64 / n * w;
            let width = (b - a + 1) as f64 / n * w;
            *s += &format!(
                "<rect x=\"{x:.1}\" y=\"1\" width=\"{width:.2}\" height=\"{}\" fill=\"{}\"><title>frames {a}–{b}: {st:?}</title></rect>",
                h - 2.0,
                colour(st)
            );
        }
    };
    for (&f, &st) in statuses {
        run = match run {
            Some((a, b, cur)) if cur == st && f == b + 1 => Some((a, f, cur)),
            r => {
                flush(r, &mut s);
                Some((f, f, st))
            }
        };
    }
    flush(run, &mut s);
    for &f in reid {
        let x = f as f64 / n * w;
        s += &format!(
            "<rect x=\"{x:.1}\" y=\"{}\" width=\"{:.2}\" height=\"8\" fill=\"#000\"/>",
            h + 1.0,
            (w / n).max(2.0)
        );
    }
    s + "</svg>"
}

/// The faces section: a table of every face and a strip each. `audited_target` is the target the
/// audit measured the output against (`--target`), whose figures go to the faces that have it.
pub fn section(
    audit: &Audit,
    run: Option<&RunFacts>,
    log: Option<&FramesLog>,
    audited_target: Option<&str>,
) -> String {
    let joined = join(audit, log, run);
    let timelines = log.map(FramesLog::timelines).unwrap_or_default();
    // The frames the run wrote (the output may be shorter than the original: --max-frames).
    let frames = run
        .map_or(audit.report.frames_output, |r| r.frames)
        .max(log.map_or(0, FramesLog::last_frame));
    let mut run_ids: Vec<i64> = run
        .map(|r| r.faces.keys().filter_map(|k| k.parse().ok()).collect())
        .unwrap_or_default();
    run_ids.extend(timelines.keys());
    run_ids.sort_unstable();
    run_ids.dedup();
    // Rows: each run face with its audit faces, then the audit faces joined to none.
    let mut rows: Vec<(Option<i64>, Vec<i64>)> = run_ids
        .iter()
        .map(|r| {
            (
                Some(*r),
                joined
                    .iter()
                    .filter(|(_, v)| *v == r)
                    .map(|(k, _)| *k)
                    .collect(),
            )
        })
        .collect();
    for aid in audit
        .report
        .per_face
        .keys()
        .filter_map(|k| k.parse::<i64>().ok())
    {
        if !joined.contains_key(&aid) {
            rows.push((None, vec![aid]));
        }
    }
    let ids = crate::audit::report::identities(&audit.faces);
    let mut table = String::from(
        "<table id=\"faces\"><tr><th>Face</th><th>Replaced by (target)</th>\
         <th>Frames replaced / held / obscured / caught</th><th>Recognized as the person \
         (sampled frames)</th><th>Smallest distance to the person</th>\
         <th>Distance of the target to the person</th><th>Output looks like its target</th></tr>\n",
    );
    let mut strips = String::new();
    for (rid, aids) in &rows {
        let key = rid.map(|r| r.to_string());
        let counts = key.as_ref().and_then(|k| run?.faces.get(k));
        let target = key.as_ref().and_then(|k| run?.targets.get(k));
        let m = measured(
            aids.iter()
                .filter_map(|a| audit.report.per_face.get(&a.to_string())),
        );
        let label = match rid {
            Some(r) => format!("face {r}"),
            None => format!("face found by the audit only ({})", aids[0]),
        };
        let target_cell = match target {
            Some(t) if t.builtin => {
                format!("{} <span class=\"muted\">(built-in)</span>", esc(&t.name))
            }
            Some(t) => format!(
                "{} <span class=\"muted\">(given by the user)</span>",
                esc(&t.name)
            ),
            None if rid.is_some() => "none: obscured".into(),
            None => "–".into(),
        };
        let counts_cell = counts.map_or("–".into(), |c| {
            format!(
                "{} / {} / {} / {}",
                c.replaced, c.held, c.obscured, c.caught
            )
        });
        let (reid_cell, dist_cell) = match m {
            Some(m) => {
                let class = if m.reidentified > 0 || m.leaked > 0 {
                    "bad"
                } else {
                    "ok"
                };
                let leak = if m.leaked > 0 {
                    format!("; the original face is left in {} frames", m.leaked)
                } else {
                    String::new()
                };
                (
                    format!(
                        "<span class=\"{class}\">{} of {} ({})</span>{leak}",
                        m.reidentified,
                        m.frames,
                        pct(m.reidentified, m.frames)
                    ),
                    format!(
                        "{} <span class=\"muted\">(the same person below {SAME_PERSON})</span>",
                        num(m.min_distance, 2)
                    ),
                )
            }
            None => ("not seen by the audit".into(), "–".into()),
        };
        let target_dist = target
            .and_then(|t| t.distance)
            .map_or("–".into(), |d| format!("{d:.2}"));
        let r = &audit.report;
        let looks = match (target, audited_target, r.target_match_rate) {
            (Some(t), Some(a), Some(rate)) if t.name == a => format!(
                "in {:.0}% of output faces (median distance {})",
                100.0 * rate,
                num(r.median_distance_to_target, 2)
            ),
            _ => "not measured".into(),
        };
        table += &format!(
            "<tr class=\"face\" data-face=\"{}\"><td>{}</td><td>{target_cell}</td><td class=\"n\">{counts_cell}</td>\
             <td>{reid_cell}</td><td>{dist_cell}</td><td class=\"n\">{target_dist}</td><td>{}</td></tr>\n",
            // Lazily: a run face joined to no audit face (no frames log to join by) has no `aids`.
            esc(&rid.map_or_else(|| format!("audit-{}", aids[0]), |r| r.to_string())),
            esc(&label),
            esc(&looks)
        );
        let mut reid: Vec<u64> = audit
            .faces
            .iter()
            .filter(|f| aids.contains(&f.id))
            .filter(|f| crate::audit::report::to_source(f, &ids).is_some_and(|d| d < SAME_PERSON))
            .map(|f| f.frame)
            .collect();
        reid.dedup();
        let empty = BTreeMap::new();
        let st = rid.and_then(|r| timelines.get(&r)).unwrap_or(&empty);
        strips += &format!(
            "<h3>{} over the video ({frames} frames)</h3>{}",
            esc(&label),
            strip(st, frames, &reid)
        );
    }
    table += "</table>\n";
    if log.is_none() {
        strips = "<p class=\"muted\">No frames log was given (<code>--frames-log</code>), so the \
                  status of each face in each frame is not shown.</p>"
            .into();
    }
    table + &legend() + &strips
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_strip_has_a_rectangle_per_run_of_one_status_and_a_mark_per_recognized_frame() {
        let st: BTreeMap<u64, Status> = (1..=10)
            .map(|f| {
                (
                    f,
                    if f <= 6 {
                        Status::Replaced
                    } else {
                        Status::Held
                    },
                )
            })
            .chain([(12, Status::Replaced)])
            .collect();
        let s = strip(&st, 12, &[3, 4]);
        // Background, three runs (1–6, 7–10, 12), two marks.
        assert_eq!(s.matches("<rect").count(), 1 + 3 + 2, "{s}");
        assert!(s.contains("frames 1–6: Replaced"));
        assert!(s.contains("frames 7–10: Held"));
        assert!(s.contains("frames 12–12: Replaced"));
    }
}
