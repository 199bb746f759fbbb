//! The review page (`fat audit --html`, `fat deidentify --audit --html`, `fat batch report --html`):
//! rendered by a real browser (headless Chromium, networking off) from a real clip's audit, it holds
//! the verdict, both files' SHA-256 and a row per face, refers to nothing outside itself, and shows
//! no picture of the original face unless `--show-original` is given (the same check finds the
//! original when it is).
//!
//! Needs Chromium (Debian's `chromium`), the face recognition model (`make deps`) and the real data
//! in ../shared/data; skips without them, saying so (fails under `FAT_REQUIRE_ALL=1`).

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use base64::Engine as _;
use common::*;
use sha2::{Digest, Sha256};

fn chromium() -> Option<PathBuf> {
    for name in ["chromium", "chromium-browser"] {
        let runs = Command::new(name)
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success());
        if runs {
            return Some(PathBuf::from(name));
        }
    }
    skip("review_page: skipped: no chromium (Debian package `chromium`; make deps installs it)");
    None
}

/// Chromium headless with networking off: every host unresolvable and a proxy that answers nothing.
fn browser(chromium: &Path, profile: &Path) -> Command {
    let mut c = Command::new(chromium);
    c.args([
        "--headless",
        "--disable-gpu",
        "--no-sandbox",
        "--hide-scrollbars",
        "--no-first-run",
        "--disable-extensions",
        "--disable-background-networking",
        "--proxy-server=127.0.0.1:9",
        "--host-resolver-rules=MAP * ~NOTFOUND",
    ])
    .arg(format!("--user-data-dir={}", profile.display()));
    c
}

/// The page's DOM as Chromium builds it, and a screenshot at `png`.
fn render(chromium: &Path, page: &Path, png: &Path, dir: &Path) -> String {
    let url = format!("file://{}", page.display());
    let shot = browser(chromium, &dir.join("profile-shot"))
        .arg(format!("--screenshot={}", png.display()))
        .arg("--window-size=1200,3000")
        .arg(&url)
        .output()
        .expect("running chromium");
    assert!(
        shot.status.success() && png.is_file(),
        "chromium --screenshot failed: {}",
        String::from_utf8_lossy(&shot.stderr)
    );
    let dom = browser(chromium, &dir.join("profile-dom"))
        .arg("--dump-dom")
        .arg(&url)
        .output()
        .expect("running chromium");
    assert!(dom.status.success(), "chromium --dump-dom failed");
    String::from_utf8(dom.stdout).expect("a UTF-8 DOM")
}

/// Every tag's attributes (name lowercased, value), from an HTML text.
fn attributes(html: &str) -> Vec<(String, String, String)> {
    let b = html.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while let Some(p) = html[i..].find('<') {
        i += p + 1;
        let name_end = html[i..]
            .find(|c: char| c.is_whitespace() || c == '>' || c == '/')
            .map_or(html.len(), |e| i + e);
        let tag = html[i..name_end].to_ascii_lowercase();
        if tag.is_empty() || tag.starts_with('!') {
            continue;
        }
        let mut j = name_end;
        loop {
            while j < b.len() && (b[j] as char).is_whitespace() || j < b.len() && b[j] == b'/' {
                j += 1;
            }
            if j >= b.len() || b[j] == b'>' {
                break;
            }
            let k = j;
            while j < b.len() && !b" \t\n\r=>".contains(&b[j]) {
                j += 1;
            }
            let name = html[k..j].to_ascii_lowercase();
            let mut value = String::new();
            if j < b.len() && b[j] == b'=' {
                j += 1;
                if j < b.len() && (b[j] == b'"' || b[j] == b'\'') {
                    let q = b[j];
                    let end = html[j + 1..]
                        .find(q as char)
                        .map_or(html.len(), |e| j + 1 + e);
                    value = html[j + 1..end].to_string();
                    j = end + 1;
                } else {
                    let k = j;
                    while j < b.len() && !b" \t\n\r>".contains(&b[j]) {
                        j += 1;
                    }
                    value = html[k..j].to_string();
                }
            }
            if !name.is_empty() {
                out.push((tag.clone(), name, value));
            }
        }
        i = j.min(html.len());
    }
    out
}

fn sha256(path: &Path) -> String {
    let bytes = std::fs::read(path).unwrap();
    Sha256::digest(&bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// What refers outside the page: a `src`, `href`, `srcset`, `action`, `poster`, `xlink:href` …
/// that is not a `data:` URI or a fragment (with `relative`, also a relative link to a local file:
/// the batch page's links to each video's page), and any `url(` or `@import` in the text.
fn external_references(html: &str, relative: bool) -> Vec<String> {
    const REFERRING: &[&str] = &[
        "src",
        "href",
        "srcset",
        "action",
        "formaction",
        "poster",
        "xlink:href",
        "background",
        "data",
        "codebase",
        "manifest",
        "ping",
        "cite",
        "longdesc",
    ];
    let mut bad: Vec<String> = attributes(html)
        .into_iter()
        .filter(|(_, name, _)| REFERRING.contains(&name.as_str()))
        .filter(|(_, _, v)| !(v.is_empty() || v.starts_with("data:") || v.starts_with('#')))
        .filter(|(_, _, v)| !(relative && !v.contains(':') && !v.starts_with("//")))
        .map(|(t, n, v)| format!("<{t} {n}={}>", &v[..v.len().min(80)]))
        .collect();
    // A namespace (`xmlns="http://www.w3.org/2000/svg"`) names, it is not fetched.
    let text = html.replace("\"http://www.w3.org/2000/svg\"", "");
    for needle in ["url(", "@import", "http://", "https://"] {
        if text.contains(needle) {
            bad.push(format!("the text holds {needle}"));
        }
    }
    bad
}

/// An embedded picture of the page and the square of the video it was cut from.
struct Picture {
    kind: String,
    frame: u64,
    square: fat::geometry::BBox,
    image: image::RgbImage,
}

fn pictures(html: &str) -> Vec<Picture> {
    let mut out = Vec::new();
    let attrs = attributes(html);
    // Attributes come in tag order; group those of each img (a new `src` starts one).
    let mut current: Vec<(String, String)> = Vec::new();
    let mut flush = |cur: &mut Vec<(String, String)>| {
        let get = |k: &str| cur.iter().find(|(n, _)| n == k).map(|(_, v)| v.clone());
        if let Some(src) = get("src") {
            let b64 = src
                .strip_prefix("data:image/png;base64,")
                .expect("every picture a PNG data: URI");
            let bytes = base64::engine::general_purpose::STANDARD
                .decode(b64)
                .unwrap();
            let image = image::load_from_memory(&bytes).unwrap().to_rgb8();
            let sq: Vec<f64> = get("data-square")
                .expect("a picture with its square")
                .split(',')
                .map(|v| v.parse().unwrap())
                .collect();
            out.push(Picture {
                kind: get("data-kind").unwrap_or_default(),
                frame: get("data-frame").unwrap().parse().unwrap(),
                square: fat::geometry::BBox {
                    x0: sq[0],
                    y0: sq[1],
                    x1: sq[2],
                    y1: sq[3],
                },
                image,
            });
        }
        cur.clear();
    };
    for (tag, name, value) in attrs {
        if tag != "img" {
            continue;
        }
        if name == "src" {
            flush(&mut current);
        }
        current.push((name, value));
    }
    flush(&mut current);
    out
}

/// The mean absolute difference (grey levels, over the middle of the square: the face's landmark
/// box) between each picture and the original cut at the same square.
fn differences_from_original(original: &Path, pics: &[Picture]) -> Vec<(String, u64, f64)> {
    let mut d = fat::video::Decoder::open(&original.to_string_lossy(), None).unwrap();
    let color = d.info().color;
    let last = pics.iter().map(|p| p.frame).max().unwrap_or(0);
    let mut out = Vec::new();
    while let Some(f) = d.next_frame(None).unwrap() {
        for p in pics.iter().filter(|p| p.frame == f.index) {
            let orig = fat::audit::worst::picture_at(&f.image, color, &p.square).unwrap();
            assert_eq!(orig.dimensions(), p.image.dimensions());
            // The landmark box is the middle 1/1.6 of the square.
            let (w, h) = orig.dimensions();
            let (x0, x1) = ((w as f64 * 0.2) as u32, (w as f64 * 0.8) as u32);
            let (y0, y1) = ((h as f64 * 0.2) as u32, (h as f64 * 0.8) as u32);
            let (mut s, mut n) = (0.0, 0.0);
            for y in y0..y1 {
                for x in x0..x1 {
                    let (a, b) = (orig.get_pixel(x, y), p.image.get_pixel(x, y));
                    for c in 0..3 {
                        s += (a[c] as f64 - b[c] as f64).abs();
                        n += 1.0;
                    }
                }
            }
            out.push((p.kind.clone(), p.frame, s / n));
        }
        if f.index >= last {
            break;
        }
    }
    assert_eq!(out.len(), pics.len(), "every picture's frame decoded");
    out
}

/// A picture this close to the original (mean grey levels over the face) is the original.
const SAME_AS_ORIGINAL: f64 = 3.0;

#[test]
fn a_real_clips_review_page_renders_offline_with_the_verdict_hashes_and_faces_and_no_original_face()
{
    let (Some(_), Some(data), Some(chromium)) = (
        recognition_model("review_page"),
        shared_data("review_page"),
        chromium(),
    ) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let orig = data.join("obama/s01.mp4");
    let (deid, page, log, run) = (
        d.join("s01.deid.mp4"),
        d.join("s01.html"),
        d.join("frames.csv"),
        d.join("run.json"),
    );
    // Default settings, kept short.
    run_ok(
        fat()
            .arg("deidentify")
            .arg(&orig)
            .arg("-o")
            .arg(&deid)
            .args(["--max-frames", "40", "--audit", "--html"])
            .arg(&page)
            .arg("--frames-log")
            .arg(&log)
            .arg("--report")
            .arg(&run),
    );
    let report = read_json(&run);
    let verdict = report["audit"]["verdict"].as_str().unwrap().to_string();

    let html = std::fs::read_to_string(&page).unwrap();
    let refs = external_references(&html, false);
    assert!(refs.is_empty(), "the page refers outside itself: {refs:?}");
    let shot = d.join("page.png");
    let dom = render(&chromium, &page, &shot, d);
    let refs = external_references(&dom, false);
    assert!(refs.is_empty(), "the rendered DOM refers outside: {refs:?}");
    assert!(
        dom.contains(&format!("data-verdict=\"{verdict}\"")),
        "the verdict {verdict} is on the page"
    );
    assert!(dom.contains(&format!("Verdict: {}", verdict.to_uppercase())));
    for f in [&orig, &deid] {
        let h = sha256(f);
        assert!(
            dom.contains(&h),
            "{}'s SHA-256 {h} is on the page",
            f.display()
        );
    }
    let faces = report["faces"].as_object().unwrap();
    assert!(!faces.is_empty());
    for id in faces.keys() {
        assert!(
            dom.contains(&format!("<tr class=\"face\" data-face=\"{id}\">")),
            "face {id} has its row"
        );
    }
    assert!(
        !dom.contains("id=\"identifiable\""),
        "no warning without --show-original"
    );
    // The browser drew a page, not a blank.
    let png = image::open(&shot).unwrap().to_rgb8();
    let colours: std::collections::HashSet<[u8; 3]> = png.pixels().map(|p| p.0).collect();
    assert!(
        colours.len() > 50,
        "{} colours on the screenshot",
        colours.len()
    );

    // No picture on the page is the original's face.
    let pics = pictures(&html);
    assert!(!pics.is_empty(), "the page shows the output's worst frames");
    assert!(pics.iter().all(|p| p.kind == "output"));
    let diffs = differences_from_original(&orig, &pics);
    eprintln!("review_page: the pictures' differences from the original: {diffs:?}");
    for (kind, frame, mad) in &diffs {
        assert!(
            *mad > SAME_AS_ORIGINAL,
            "the {kind} picture of frame {frame} is the original's face (mean difference {mad:.2})"
        );
    }

    // With --show-original the same check finds the original, and the page says so at its top.
    let shown = d.join("s01.original.html");
    let out = fat()
        .arg("audit")
        .arg(&orig)
        .arg(&deid)
        .args(["--every", "4", "--html"])
        .arg(&shown)
        .arg("--show-original")
        .arg("--frames-log")
        .arg(&log)
        .arg("--report")
        .arg(&run)
        .output()
        .unwrap();
    assert!(out.status.code().is_some_and(|c| c <= 1), "{out:?}");
    let html = std::fs::read_to_string(&shown).unwrap();
    let warning = html.find("id=\"identifiable\"").expect("the warning");
    assert!(
        warning < html.find("id=\"verdict\"").unwrap(),
        "the warning comes first"
    );
    let pics = pictures(&html);
    let diffs = differences_from_original(&orig, &pics);
    eprintln!("review_page: with --show-original: {diffs:?}");
    let originals: Vec<f64> = diffs
        .iter()
        .filter(|d| d.0 == "original")
        .map(|d| d.2)
        .collect();
    assert!(!originals.is_empty());
    assert!(
        originals.iter().all(|m| *m < SAME_AS_ORIGINAL),
        "the check finds the original: {originals:?}"
    );
    for (kind, frame, mad) in diffs.iter().filter(|d| d.0 == "output") {
        assert!(*mad > SAME_AS_ORIGINAL, "{kind} {frame}: {mad:.2}");
    }
    for id in faces.keys() {
        assert!(html.contains(&format!("<tr class=\"face\" data-face=\"{id}\">")));
    }
}

#[test]
fn a_batchs_page_has_a_row_a_video_failures_first_and_links_each_videos_page() {
    let Some(_) = recognition_model("review_page") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let input = d.join("in");
    std::fs::create_dir(&input).unwrap();
    put_sample(&input, "clip.mp4");
    // A second video that fat cannot read fails.
    std::fs::write(input.join("broken.mp4"), b"not a video").unwrap();
    let out = d.join("out");
    let status = fat()
        .arg("deidentify")
        .arg(&input)
        .arg("-o")
        .arg(format!("{}/", out.display()))
        .args(["--audit", "--no-lookalike-check", "--max-frames", "30"])
        .output()
        .unwrap();
    assert!(!status.status.success(), "a failed video fails the batch");
    // A batch that audits writes each video's page beside its output.
    let page = out.join("clip.mp4.html");
    let own = std::fs::read_to_string(&page).expect("the video's page, written by the batch");
    assert!(own.contains("data-verdict=\"pass\""), "its verdict");
    assert!(
        own.contains(&sha256(&out.join("clip.mp4"))),
        "its output's SHA-256"
    );
    let index = d.join("index.html");
    run_ok(
        fat()
            .args(["batch", "report"])
            .arg(&out)
            .arg("--html")
            .arg(&index),
    );
    let html = std::fs::read_to_string(&index).unwrap();
    assert!(external_references(&html, true).is_empty());
    assert_eq!(
        html.matches("<tr class=\"row\">").count(),
        2,
        "a row a video"
    );
    let broken = html.find("broken.mp4</b>").unwrap();
    let passed = html.find("clip.mp4</b>").unwrap();
    assert!(broken < passed, "the failure comes first");
    assert!(
        html.contains("href=\"out/clip.mp4.html\""),
        "the video's page is linked"
    );
    assert!(html.contains(">PASS<"), "the audited video's verdict");
}

/// A batch that audits: a video whose landmark file leaves two frames of face 0 unusable (held) and
/// does not describe face 1 at all (caught by the verifier in every frame). Its page, written by the
/// batch beside the output, shows held and caught tiles at those frames and the flags the output
/// was made with; the audit fails (the synthetic faces are all one person to the recognizer), so the
/// item is failed for its audit, with its output, its page and its verdict kept; the batch's page
/// links the video's; and `fat audit --report` of the run shows the same settings.
#[test]
fn a_batch_that_audits_writes_each_videos_page_with_its_held_and_caught_frames() {
    let Some(_) = recognition_model("review_page") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    two_face_clip(d);
    let t = sample_target(d);
    let input = d.join("in");
    std::fs::create_dir(&input).unwrap();
    let clip = input.join("clip.mp4");
    std::fs::copy(d.join("s/clip.mp4"), &clip).unwrap();
    face_0_only(
        &d.join("s/clip.csv"),
        &input.join("clip.one.csv"),
        &["5", "6"],
    );
    let out = d.join("out");
    let run = fat()
        .arg("deidentify")
        .arg(&input)
        .arg("-o")
        .arg(format!("{}/", out.display()))
        .arg("--target")
        .arg(&t)
        .args(["--landmarks-suffix", ".one.csv", "--trust-landmarks"])
        .args(["--verify-min-face", "120", "--verify-small-every", "0"])
        .args(["--audit", "--no-lookalike-check"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(1), "the audit fails: {stderr}");
    assert!(stderr.contains("failed its audit"), "{stderr}");
    let deid = out.join("clip.mp4");
    assert!(deid.is_file(), "the output is kept");

    let page = std::fs::read_to_string(out.join("clip.mp4.html")).expect("the video's page");
    let tiles: Vec<(String, u64, String)> = page
        .split("<div class=\"tile ")
        .skip(1)
        .map(|t| {
            let why = t
                .split("data-why=\"")
                .nth(1)
                .unwrap()
                .split('"')
                .next()
                .unwrap();
            let frame = t
                .split("<b>frame ")
                .nth(1)
                .unwrap()
                .split('<')
                .next()
                .unwrap();
            let caption = t.split("<br>").last().unwrap().split('<').next().unwrap();
            (why.to_string(), frame.parse().unwrap(), caption.to_string())
        })
        .collect();
    let of = |why: &str| -> Vec<(u64, String)> {
        tiles
            .iter()
            .filter(|t| t.0 == why)
            .map(|t| (t.1, t.2.clone()))
            .collect()
    };
    assert_eq!(
        of("held"),
        vec![(5, "held".to_string()), (6, "held".to_string())],
        "a held tile at each frame the face was held: {tiles:?}"
    );
    let caught = of("caught");
    assert_eq!(
        caught.len(),
        4,
        "caught tiles spread over the video: {tiles:?}"
    );
    assert!(caught
        .iter()
        .all(|(f, c)| (1..=12).contains(f) && c == "caught and filled"));
    assert!(page.contains("<code class=\"flag\">--verify-min-face 120</code>"));
    assert!(page.contains("<code class=\"flag\">--landmarks "));

    let status = run_ok(fat().args(["batch", "status"]).arg(&out));
    let status = String::from_utf8_lossy(&status.stdout).to_string();
    assert!(
        status.contains("1 failed") && status.contains("failed its audit"),
        "{status}"
    );
    let (index, json) = (d.join("index.html"), d.join("batch.json"));
    run_ok(
        fat()
            .args(["batch", "report"])
            .arg(&out)
            .arg("--html")
            .arg(&index)
            .arg("--json")
            .arg(&json),
    );
    let html = std::fs::read_to_string(&index).unwrap();
    assert!(
        html.contains("href=\"out/clip.mp4.html\""),
        "the video's page is linked"
    );
    assert!(html.contains(">FAIL<"), "its verdict");
    let report = read_json(&json)["files"][0]["report"].clone();
    assert_eq!(report["audit"]["verdict"], "fail", "{report}");

    // The run's report says how the output was made; a standalone audit given it shows that.
    let settings = report["settings"]
        .as_array()
        .expect("the report's settings");
    assert!(
        settings
            .iter()
            .any(|s| s["flag"] == "--crf" && s["value"] == "20"),
        "defaults too"
    );
    let run_json = d.join("run.json");
    std::fs::write(&run_json, report.to_string()).unwrap();
    let again = d.join("again.html");
    let out = fat()
        .arg("audit")
        .arg(&clip)
        .arg(&deid)
        .args(["--every", "6", "--html"])
        .arg(&again)
        .arg("--report")
        .arg(&run_json)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1), "{out:?}");
    let again = std::fs::read_to_string(&again).unwrap();
    let made = again
        .find("De-identified with")
        .expect("the run's settings on the page");
    assert!(again[made..].contains("<code class=\"flag\">--verify-min-face 120</code>"));
    assert!(again[made..].contains("<code class=\"flag\">--crf 20</code>"));
}
