//! The page of a whole batch (`fat batch report OUTDIR --html index.html`): a row a video, with its
//! state, the audit's verdict (when the batch ran with `--audit`), its faces, how often the person
//! was recognized, and a link to the video's own review page when there is one (`OUTPUT.html`, which
//! a batch that audits writes for each video, else `OUTPUT` with the extension `.html`, made by hand
//! with `fat audit IN OUT --html`). Failures come first;
//! a click on a column heading sorts by it (a small inline script; the page reads without it).

use std::path::Path;

use serde_json::Value;

use super::html::{esc, page, pct};
use crate::batch::report::{BatchReport, FileEntry};

/// The review page of a video of the batch, when one is beside its output: the batch's own
/// (`clip.mp4.html`, written by a batch that audits), else one made by hand (`clip.html`).
pub fn page_of(output: &Path) -> Option<std::path::PathBuf> {
    [
        crate::batch::review_page(output),
        output.with_extension("html"),
    ]
    .into_iter()
    .find(|p| p.is_file())
}

/// A row's order: failed runs, failed audits, unfinished, unaudited, passed.
fn rank(f: &FileEntry) -> u8 {
    match (f.state, verdict(f)) {
        ("failed", _) => 0,
        (_, Some("fail")) => 1,
        ("done", None) => 3,
        ("done", Some(_)) => 4,
        _ => 2,
    }
}

fn verdict(f: &FileEntry) -> Option<&str> {
    f.report.as_ref()?.get("audit")?.get("verdict")?.as_str()
}

/// `href` for `target` from a page in `dir`: relative when it is below `dir`.
fn href(target: &Path, dir: &Path) -> String {
    let abs = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    let (t, d) = (abs(target), abs(dir));
    let (rel, prefix) = match t.strip_prefix(&d) {
        Ok(r) => (r.to_path_buf(), ""),
        Err(_) => (
            t.strip_prefix("/").map(Path::to_path_buf).unwrap_or(t),
            "file:///",
        ),
    };
    let path = rel
        .components()
        .map(|c| {
            c.as_os_str()
                .to_string_lossy()
                .replace('%', "%25")
                .replace(' ', "%20")
                .replace('#', "%23")
                .replace('?', "%3F")
        })
        .collect::<Vec<_>>()
        .join("/");
    format!("{prefix}{path}")
}

const SORT: &str = "document.querySelectorAll('th.sort').forEach(function(th,i){th.onclick=function(){\
var t=th.closest('table'),rows=[].slice.call(t.querySelectorAll('tr.row')),up=th.dataset.up!=='1';\
th.dataset.up=up?'1':'0';rows.sort(function(a,b){var x=a.children[i].dataset.key,y=b.children[i].dataset.key;\
var nx=parseFloat(x),ny=parseFloat(y);var c=(isNaN(nx)||isNaN(ny))?x.localeCompare(y):nx-ny;return up?c:-c;});\
rows.forEach(function(r){t.appendChild(r);});};});";

/// The batch's page; links are made relative to `dir`, where the page is written.
pub fn render(report: &BatchReport, dir: &Path) -> String {
    let mut files: Vec<&FileEntry> = report.files.iter().collect();
    files.sort_by_key(|f| rank(f));
    let c = &report.counts;
    let failed_audits = files.iter().filter(|f| verdict(f) == Some("fail")).count();
    let mut body = format!(
        "<h1>Review of a de-identification batch</h1>\n<p class=\"muted\">Made by fat {}.</p>\n\
         <div class=\"verdict {}\"><div class=\"big\">{} videos: {} done, {} failed, {} not yet done; \
         {} failed their audit</div><p>Failures come first. Click a column heading to sort by it. Each \
         video's own page (where there is one) has its verdict in words, its files' SHA-256 and its \
         worst frames.</p></div>\n",
        env!("CARGO_PKG_VERSION"),
        if c.failed > 0 || failed_audits > 0 { "fail" } else { "pass" },
        c.total,
        c.done,
        c.failed,
        c.total.saturating_sub(c.done + c.failed),
        failed_audits
    );
    body += "<table id=\"videos\"><tr><th class=\"sort\">Order</th><th class=\"sort\">Video</th>\
             <th class=\"sort\">State</th><th class=\"sort\">Verdict</th><th class=\"sort\">Faces</th>\
             <th class=\"sort\">Recognized as the person</th><th>Review page</th></tr>\n";
    for (i, f) in files.iter().enumerate() {
        let r = f.report.as_ref();
        let audit = r.and_then(|r| r.get("audit"));
        let faces = r
            .and_then(|r| r.get("faces"))
            .and_then(Value::as_object)
            .map(|m| m.len());
        let n = |k: &str| audit.and_then(|a| a.get(k)).and_then(Value::as_u64);
        let (reid, with) = (n("reidentified_frames"), n("frames_with_face"));
        let verdict = verdict(f).unwrap_or(if f.state == "done" {
            "not audited"
        } else {
            "–"
        });
        let class = match (f.state, verdict) {
            ("failed", _) | (_, "fail") => "bad",
            (_, "pass") => "ok",
            _ => "",
        };
        let state = match &f.error {
            Some(e) => format!("{}: {}", f.state, esc(e)),
            None => f.state.to_string(),
        };
        let link = page_of(&f.output).map_or("–".into(), |p| {
            format!(
                "<a href=\"{}\">{}</a>",
                esc(&href(&p, dir)),
                esc(&p.display().to_string())
            )
        });
        let reid_cell = match (reid, with) {
            (Some(a), Some(b)) => format!("{a} of {b} sampled frames ({})", pct(a, b)),
            _ => "–".into(),
        };
        body += &format!(
            "<tr class=\"row\"><td class=\"n\" data-key=\"{i}\">{}</td><td data-key=\"{input}\"><b>{input}</b><br>\
             <span class=\"muted\">→ {output}</span></td><td data-key=\"{}\">{state}</td>\
             <td data-key=\"{verdict}\" class=\"{class}\">{}</td><td class=\"n\" data-key=\"{}\">{}</td>\
             <td data-key=\"{}\">{reid_cell}</td><td>{link}</td></tr>\n",
            i + 1,
            esc(f.state),
            esc(&verdict.to_uppercase()),
            faces.unwrap_or(0),
            faces.map_or("–".into(), |n| n.to_string()),
            reid.unwrap_or(0),
            input = esc(&f.input.display().to_string()),
            output = esc(&f.output.display().to_string()),
        );
    }
    body += "</table>\n";
    page("fat batch review", &body, SORT)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn entry(input: &str, state: &'static str, report: Option<Value>) -> FileEntry {
        FileEntry {
            input: input.into(),
            output: format!("/nonexistent/{input}.mp4").into(),
            state,
            error: (state == "failed").then(|| "it broke".into()),
            report,
        }
    }

    #[test]
    fn failures_come_first_and_each_video_has_a_row() {
        let files = vec![
            entry(
                "pass",
                "done",
                Some(
                    json!({"faces": {"0": {}}, "audit": {"verdict": "pass", "reidentified_frames": 0, "frames_with_face": 30}}),
                ),
            ),
            entry(
                "audit_fail",
                "done",
                Some(
                    json!({"faces": {"0": {}, "1": {}}, "audit": {"verdict": "fail", "reidentified_frames": 3, "frames_with_face": 30}}),
                ),
            ),
            entry("broken", "failed", None),
        ];
        let report = BatchReport {
            counts: Default::default(),
            run: Default::default(),
            totals: Default::default(),
            rejected: Default::default(),
            warnings: vec![],
            files,
        };
        let html = render(&report, Path::new("/tmp"));
        let at = |s: &str| html.find(s).unwrap_or_else(|| panic!("no {s}"));
        assert!(at("<b>broken</b>") < at("<b>audit_fail</b>"));
        assert!(at("<b>audit_fail</b>") < at("<b>pass</b>"));
        assert_eq!(html.matches("<tr class=\"row\">").count(), 3);
        assert!(html.contains("3 of 30 sampled frames (10.0%)"));
        assert!(html.contains("it broke"));
    }

    #[test]
    fn a_link_below_the_page_is_relative() {
        assert_eq!(
            href(Path::new("/a/b/c d.html"), Path::new("/a")),
            "b/c%20d.html"
        );
    }
}
