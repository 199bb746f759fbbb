//! Issue 19, item 1 (with 2 and 5): a rolled head is never shown. A real talking head
//! (`../shared/data/obama/s01`) rotated by ffmpeg's `rotate` to rolls from 30° to upside down, on
//! both paths: the landmark file (its points rotated exactly as the pixels were) and the built-in
//! tracker. Every frame is checked from the outside by the leak check of `tests/every_face.rs` (no
//! input face with half or more of its visible pixels within 4 grey levels of the input), and the
//! runs must replace the face, not only obscure it, at the rolls the README says work.
//!
//! Skips without the data or the ffmpeg command line (fails instead under `FAT_REQUIRE_ALL=1`).

mod common;
#[path = "common/faces.rs"]
mod faces;
#[path = "common/leak.rs"]
mod leak;

use std::path::Path;

use common::*;
use faces::*;
use leak::assert_no_face_left;

/// Frames of each rotated clip (1.3 s).
const FRAMES: usize = 40;

fn report(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

/// De-identifies `clip` (with its landmark file when `file`) with `target`; checks every face and
/// returns the report.
fn run(dir: &Path, clip: &Clip, target: &Path, file: bool, label: &str) -> serde_json::Value {
    let (out, rep) = (
        dir.join(format!("{label}.mp4")),
        dir.join(format!("{label}.json")),
    );
    let mut c = fat();
    c.arg("deidentify")
        .arg(&clip.video)
        .arg("--target")
        .arg(target);
    if file {
        c.arg("--landmarks").arg(&clip.csv);
    }
    run_ok(
        c.arg("--no-lookalike-check")
            .arg("--report")
            .arg(&rep)
            .arg("-o")
            .arg(&out),
    );
    assert_no_face_left(label, dir, clip, &out);
    report(&rep)
}

/// Both paths at each roll; the two are separate tests so that they run side by side.
fn rolls(test: &str, file: bool) {
    if !ffmpeg_cli(test) {
        return;
    }
    let Some(data) = shared_data(test) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let target = make_named_target(
        d,
        "001",
        &data.join("london/001_neutral.jpg"),
        &data.join("london/001_neutral.pts"),
    );
    let src = Source::obama(&data, "s01");
    let mut lines = Vec::new();
    // 45°: the tracker used to keep such a head at about 5° of roll in its first frames, its
    // landmarks half a face beside it, and the target was drawn there with the real eye, nose
    // and mouth beside it, logged "replaced" (frames 7-12 and 14-19 of a hostile test). The crop
    // check's box now catches a fit that slid off the face (`src/track/step.rs`, `SLID`).
    for degrees in [30.0, 45.0, 60.0, 90.0, 180.0] {
        let clip = Clip::rotated(d, &src, FRAMES, degrees);
        let label = format!("roll{degrees}-{}", if file { "file" } else { "tracked" });
        let r = run(d, &clip, &target, file, &label);
        let replaced = r["replaced"].as_u64().unwrap();
        lines.push(format!("{label}: {replaced} of {FRAMES} replaced"));
        // The file's exact points draw the face at any roll; the tracker turns a rolled face
        // upright before dlib's predictor (measured: 40 of 40 at every roll here).
        let least = if file { FRAMES - 2 } else { FRAMES * 3 / 4 };
        assert!(replaced as usize >= least, "{label}: {r}");
    }
    eprintln!("{}", lines.join("\n"));
}

#[test]
fn a_rolled_head_with_a_landmark_file_is_replaced_or_obscured_never_shown() {
    rolls(
        "a_rolled_head_with_a_landmark_file_is_replaced_or_obscured_never_shown",
        true,
    );
}

#[test]
fn a_rolled_head_tracked_is_replaced_or_obscured_never_shown() {
    rolls(
        "a_rolled_head_tracked_is_replaced_or_obscured_never_shown",
        false,
    );
}
