//! The review page (`fat audit --html`, `fat deidentify --audit --html`): one self-contained HTML
//! file for whoever decides whether a de-identified video may be shared (an ethics board, a data
//! steward), so that with the page and the video they can decide without opening anything else.
//!
//! The page says, in this order: the verdict and each reason in words; the files (names, sizes,
//! durations, SHA-256, so that the reader can confirm the video they hold is the one audited), fat's
//! version and the settings; each face (its target, what the run did to it frame by frame, how
//! often the recognizer still knew the person); the expression figures; and the output's worst
//! frames. Everything is inside the file: styles inline, figures as inline SVG, pictures as PNG
//! `data:` URIs; no script is needed to read it and nothing is fetched.
//!
//! **No pixel of the original video** is on the page unless `show_original` is set (`--show-original`
//! adds the original beside each tile, and the page then says at its top that it shows identifiable
//! faces): by default the page is a document about the output that may travel with it.
//!
//! `html.rs` has the shared markup, `files.rs` the files' facts, `runlog.rs` reads the run report and
//! frames log, `faces.rs` the per-face table and strips, `figures.rs` the action curves (plotters),
//! `crops.rs` the contact sheet's pictures, `batch.rs` the page of a whole batch.

pub mod batch;
pub mod crops;
pub mod faces;
pub mod figures;
pub mod files;
pub mod html;
pub mod runlog;

use std::path::{Path, PathBuf};

use crate::audit::{Audit, Verdict, SAME_PERSON};
use crops::{Tile, Why};
use files::FileFacts;
use html::{esc, num, pct};
pub use runlog::{FramesLog, RunFacts};

/// Errors of the review page. Messages start with "review page".
#[derive(Debug, thiserror::Error)]
pub enum ReviewError {
    #[error("review page: reading {path}: {message}")]
    Read { path: PathBuf, message: String },
    #[error("review page: {path}: {message}")]
    Video { path: String, message: String },
    #[error("review page: drawing {what}: {message}")]
    Draw { what: &'static str, message: String },
    #[error("review page: writing {path}: {message}")]
    Write { path: PathBuf, message: String },
}

/// What the page is made from.
pub struct Review<'a> {
    pub audit: &'a Audit,
    /// How the output was made (`fat deidentify`'s flags), name and value; empty when unknown.
    pub made_with: Vec<(String, String)>,
    /// How the audit was done, name and value.
    pub audited_with: Vec<(String, String)>,
    pub run: Option<RunFacts>,
    pub log: Option<FramesLog>,
    /// Put the original beside each picture of the output (the page then holds identifiable faces).
    pub show_original: bool,
}

/// The most faces whose action curves are drawn.
const MAX_FIGURES: usize = 4;

impl Review<'_> {
    /// The page (reads both videos again for the pictures, and the files for their digests).
    pub fn render(&self) -> Result<String, ReviewError> {
        let r = &self.audit.report;
        let original = FileFacts::of(&r.original);
        let output = FileFacts::of(&r.output);
        let mut body = String::new();
        if self.show_original {
            body += "<div class=\"warning\" id=\"identifiable\">This page shows identifiable faces: \
                     it holds pictures of the ORIGINAL video (--show-original). Do not share it with \
                     the de-identified video; keep it where the original is kept.</div>\n";
        }
        body += &format!(
            "<h1>Review of a de-identified video: {}</h1>\n<p class=\"muted\">Made by fat {} \
             (facial action transfer) from an audit of the output against the original.</p>\n",
            esc(&output.name()),
            env!("CARGO_PKG_VERSION")
        );
        body += &self.verdict();
        body += &self.files(&original, &output);
        body += "<h2>Faces</h2>\n<p>Each face the run found, what it was replaced by, and what was \
                 done to it in each frame. \"Recognized as the person\" counts the sampled frames in \
                 which the face recognizer still took the output face for the person in the \
                 original; the distance is how different the two look to it (larger is safer).</p>\n";
        let audited_target = self
            .audited_with
            .iter()
            .find(|(k, _)| k == "--target")
            .map(|(_, v)| v.as_str());
        body += &faces::section(
            self.audit,
            self.run.as_ref(),
            self.log.as_ref(),
            audited_target,
        );
        body += &self.figures()?;
        body += &self.sheet()?;
        body += &self.details();
        Ok(html::page(
            &format!("fat review: {}", output.name()),
            &body,
            "",
        ))
    }

    /// Writes the page at `path` (through a temporary name; never over one of `inputs`).
    pub fn write(&self, path: &Path, inputs: &[&Path]) -> Result<(), ReviewError> {
        let page = self.render()?;
        crate::outfile::write_bytes(path, page.as_bytes(), inputs).map_err(|e| ReviewError::Write {
            path: path.to_path_buf(),
            message: e.to_string(),
        })
    }

    fn verdict(&self) -> String {
        let r = &self.audit.report;
        let (class, big, words) = match r.verdict {
            Verdict::Pass => (
                "pass",
                "PASS",
                format!(
                    "In the {} frames the audit looked at, the face recognizer did not recognize \
                     the person in any output face{}, and no part of an original face was left in \
                     the output. By this audit, the video may be shared as de-identified.",
                    r.frames_compared,
                    if r.max_reid > 0.0 {
                        format!(" beyond the allowed share ({:.1}%)", 100.0 * r.max_reid)
                    } else {
                        String::new()
                    }
                ),
            ),
            Verdict::Fail => (
                "fail",
                "FAIL",
                "The audit found a problem: do not share this video as de-identified. Each \
                 reason is below."
                    .to_string(),
            ),
        };
        let mut s =
            format!(
            "<div class=\"verdict {class}\" id=\"verdict\" data-verdict=\"{}\"><div class=\"big\">\
             Verdict: {big}</div><p>{words}</p>",
            if r.verdict == Verdict::Pass { "pass" } else { "fail" }
        );
        if !r.reasons.is_empty() {
            s += "<ul id=\"reasons\">";
            for reason in &r.reasons {
                s += &format!("<li>{}</li>", esc(reason));
            }
            s += "</ul>";
        }
        s += &format!(
            "<p class=\"muted\">How it was checked: every {} of both videos was compared \
             ({} frames, {} with a face in the original). A face recognizer (dlib's, which \
             did not make the video) measured how alike each output face and the person look: \
             below {SAME_PERSON} it takes them for the same person. The audit also looked for \
             pixels of the original face left in the output, faces only blurred, and faces lost \
             (neither replaced nor covered).</p></div>\n",
            ordinal(r.every),
            r.frames_compared,
            r.frames_with_face
        );
        s
    }

    fn files(&self, original: &FileFacts, output: &FileFacts) -> String {
        let mut s = String::from(
            "<h2>Files</h2>\n<p>To confirm that the video you received is the one audited, compare \
             its SHA-256 with the one below (e.g. <code>sha256sum FILE</code> on Linux, \
             <code>shasum -a 256 FILE</code> on macOS, <code>certutil -hashfile FILE SHA256</code> \
             on Windows).</p>\n<table id=\"files\"><tr><th></th><th>File</th><th>Size</th>\
             <th>Duration, frame size</th><th>SHA-256</th></tr>\n",
        );
        s += &output.row("De-identified output (the video to share)");
        s += &original.row("Original (not to share)");
        s += "</table>\n";
        let r = &self.audit.report;
        if r.frames_output < r.frames_original {
            s += &format!(
                "<p class=\"bad\">The output has {} frames, the original {}: the output holds \
                 only the first {} frames of the original, and only those were audited.</p>\n",
                r.frames_output, r.frames_original, r.frames_output
            );
        }
        s += &format!(
            "<h3>How it was made and checked</h3><table id=\"settings\"><tr><th>fat version</th><td>{}</td></tr>",
            env!("CARGO_PKG_VERSION")
        );
        if let Some(m) = self
            .run
            .as_ref()
            .map(|r| &r.method)
            .filter(|m| !m.is_empty())
        {
            s += &format!("<tr><th>Method</th><td>{}</td></tr>", esc(m));
        }
        for (title, list) in [
            ("De-identified with", &self.made_with),
            ("Audited with", &self.audited_with),
        ] {
            if list.is_empty() {
                continue;
            }
            // The flags as one wrapped line, the command line on its own.
            let (command, flags): (Vec<_>, Vec<_>) = list.iter().partition(|(k, _)| k == "command");
            let items: Vec<String> = flags
                .iter()
                .map(|(k, v)| {
                    let v = if v.is_empty() {
                        String::new()
                    } else {
                        format!(" {}", esc(v))
                    };
                    format!("<code class=\"flag\">{}{v}</code>", esc(k))
                })
                .collect();
            s += &format!("<tr><th>{title}</th><td>{}", items.join(" "));
            for (_, c) in command {
                s += &format!(
                    "<br><span class=\"muted\">command:</span> <code>{}</code>",
                    esc(c)
                );
            }
            s += "</td></tr>";
        }
        s + "</table>\n"
    }

    fn figures(&self) -> Result<String, ReviewError> {
        let mut s = format!(
            "<h2>Expressions</h2>\n<p>{}</p>\n{}",
            esc(figures::HOW_TO_READ),
            figures::legend()
        );
        let mut ids: Vec<(u64, i64)> = self
            .audit
            .report
            .per_face
            .iter()
            .filter_map(|(k, f)| Some((f.frames, k.parse().ok()?)))
            .collect();
        ids.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)));
        let mut drawn = 0;
        for (_, id) in ids.into_iter().take(MAX_FIGURES) {
            let Some(c) = crate::audit::plot::curves_of(self.audit, id) else {
                continue;
            };
            let svg = figures::actions_svg(&c, 1000).map_err(|message| ReviewError::Draw {
                what: "the action curves",
                message,
            })?;
            s += &format!(
                "<div class=\"figure\" data-face=\"{id}\"><h3>Face {id} (as the audit numbers it)</h3>{svg}</div>\n"
            );
            drawn += 1;
        }
        if drawn == 0 {
            s += "<p>No frame had a face in both videos (every face obscured, say): there are no \
                  curves to draw.</p>\n";
        }
        Ok(s)
    }

    fn sheet(&self) -> Result<String, ReviewError> {
        let r = &self.audit.report;
        let mut tiles = crops::choose(self.audit, self.log.as_ref());
        crops::cut(&r.output, &mut tiles, false)?;
        if self.show_original {
            crops::cut(&r.original, &mut tiles, true)?;
        }
        let mut s = String::from(
            "<h2>The output's worst frames</h2>\n<p>The output faces that the recognizer found \
             nearest the person (red border: recognized as the person, or original face left), \
             then frames in which the run held a face for a moment (yellow) or its checker \
             caught a face it had missed and filled it (red). These are the frames to look at \
             in the video.</p>\n<div class=\"tiles\">\n",
        );
        if tiles.is_empty() {
            s += "<p>No output face to show.</p>";
        }
        for t in &tiles {
            s += &self.tile(t)?;
        }
        Ok(s + "</div>\n")
    }

    fn tile(&self, t: &Tile) -> Result<String, ReviewError> {
        let why = match t.why {
            Why::Nearest { .. } => "nearest",
            Why::Held => "held",
            Why::Caught => "caught",
        };
        let (class, caption) = match t.why {
            Why::Nearest { leaked: true, .. } => ("badtile", "ORIGINAL FACE LEFT".to_string()),
            Why::Nearest {
                reidentified: true, ..
            } => (
                "badtile",
                format!("RECOGNIZED: distance {}", num(t.distance, 2)),
            ),
            Why::Nearest { .. } => (
                "",
                format!("not recognized: distance {}", num(t.distance, 2)),
            ),
            Why::Held => ("heldtile", "held".to_string()),
            Why::Caught => ("badtile", "caught and filled".to_string()),
        };
        let sq = &t.square;
        let attrs = |kind: &str| {
            format!(
                "data-kind=\"{kind}\" data-frame=\"{}\" data-square=\"{:.2},{:.2},{:.2},{:.2}\"",
                t.frame, sq.x0, sq.y0, sq.x1, sq.y1
            )
        };
        let img =
            |pic: &Option<image::RgbImage>, kind: &str, alt: &str| -> Result<String, ReviewError> {
                Ok(match pic {
                    Some(p) => format!(
                        "<img src=\"{}\" alt=\"{alt}\" {}>",
                        html::png_uri(p).map_err(|e| ReviewError::Draw {
                            what: "a picture",
                            message: e.to_string(),
                        })?,
                        attrs(kind)
                    ),
                    None => String::new(),
                })
            };
        let face = t.face.map_or(String::new(), |f| format!(", face {f}"));
        let out = img(&t.output, "output", "the de-identified output")?;
        let pictures = if self.show_original {
            format!(
                "<div class=\"pair\">{out}{}</div><span class=\"muted\">output | original</span><br>",
                img(&t.original, "original", "the original")?
            )
        } else {
            out
        };
        Ok(format!(
            "<div class=\"tile {class}\" data-why=\"{why}\">{pictures}<b>frame {}</b>{face}<br>{}</div>\n",
            t.frame + 1,
            esc(&caption)
        ))
    }

    fn details(&self) -> String {
        let r = &self.audit.report;
        let row = |k: &str, v: String| format!("<tr><th>{}</th><td>{}</td></tr>", esc(k), v);
        let mut s = String::from("<h2>The audit's figures</h2>\n<table id=\"figures\">");
        s += &row(
            "Frames compared (with a face)",
            format!("{} ({})", r.frames_compared, r.frames_with_face),
        );
        s += &row(
            "Recognized as the person",
            format!(
                "{} frames ({})",
                r.reidentified_frames,
                pct(r.reidentified_frames, r.frames_with_face)
            ),
        );
        s += &row(
            "Median distance to the person",
            num(r.median_distance_to_source, 3),
        );
        s += &row(
            "Original face left (leaked)",
            format!("{} frames", r.leaked_frames),
        );
        s += &row("Obscured", format!("{} frames", r.obscured_frames));
        s += &row(
            "Obscured too lightly / blurred / lost",
            format!(
                "{} / {} / {} frames",
                r.readable_frames, r.blurred_frames, r.lost_frames
            ),
        );
        if let Some(m) = r.target_match_rate {
            s += &row(
                "Looks like the target",
                format!(
                    "{:.1}% of output faces (median distance {}; the target's photo is {} from the person)",
                    100.0 * m,
                    num(r.median_distance_to_target, 2),
                    num(r.target_distance_to_source, 2)
                ),
            );
        }
        s += &row(
            "Expression error (a still face)",
            format!(
                "{} ({})",
                num(r.expression_nme_median, 3),
                num(r.expression_nme_still, 3)
            ),
        );
        s += "</table>\n";
        if let Some(run) = &self.run {
            if !run.warnings.is_empty() {
                s += "<h3>Warnings of the run</h3><ul>";
                for w in &run.warnings {
                    s += &format!("<li>{}</li>", esc(w));
                }
                s += "</ul>\n";
            }
        }
        s
    }
}

/// "3rd frame", "frame" … for the sentence on sampling (every …).
fn ordinal(n: u32) -> String {
    if n == 1 {
        return "frame".into();
    }
    let suffix = match (n % 10, n % 100) {
        (1, x) if x != 11 => "st",
        (2, x) if x != 12 => "nd",
        (3, x) if x != 13 => "rd",
        _ => "th",
    };
    format!("{n}{suffix} frame")
}
