//! The verifier is an independent second look (see docs/ARCHITECTURE.md, 'Privacy fails closed'): a
//! face that the landmark file does not know is found in the composited frame and obscured before
//! encoding, and counted. Without the verifier the same face is left: the test can fail.

mod common;

use std::path::Path;

use common::*;

/// Keeps only the rows of face_id 0 of a multi-face OpenFace CSV.
fn only_face_0(src: &Path, dst: &Path) {
    let text = std::fs::read_to_string(src).unwrap();
    let mut lines = text.lines();
    let mut out = String::from(lines.next().unwrap());
    out.push('\n');
    for l in lines {
        if l.split(", ").nth(1) == Some("0") {
            out.push_str(l);
            out.push('\n');
        }
    }
    std::fs::write(dst, out).unwrap();
}

#[test]
fn a_face_the_landmark_file_does_not_know_is_caught_by_the_verifier() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    run_ok(
        fat()
            .args(["synth", "--faces", "2", "--width", "960", "--height", "360"])
            .args(["--frames", "12", "--seed", "4", "--sample"])
            .arg(d.join("s")),
    );
    let t = sample_target(d);
    let csv = d.join("one.csv");
    only_face_0(&d.join("s/clip.csv"), &csv);
    let input = d.join("s/clip.mp4");
    // The right half holds face 1; its face is about 150 px wide: a verifier that catches 120 px.
    let run = |name: &str, every: &str| {
        let out = d.join(format!("{name}.mp4"));
        let report = d.join(format!("{name}.json"));
        run_ok(
            deidentify(&input, &csv, &t, &out)
                .args(["--verify-min-face", "120", "--verify-every", every])
                .arg("--report")
                .arg(&report),
        );
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
        (out, json)
    };
    let src = decode_all(&input);
    let (out, json) = run("checked", "1");
    let caught = json["verifier_caught"].as_u64().unwrap();
    assert_eq!(
        caught, 12,
        "one face caught in each of the 12 frames: {json}"
    );
    assert_eq!(json["verifier_caught_frames"].as_u64(), Some(12), "{json}");
    let o = decode_all(&out);
    // Face 1's inner face (the middle of the right tile) changed in every frame.
    for (i, (a, b)) in src.frames.iter().zip(&o.frames).enumerate() {
        let m = mean_abs_diff_in(&a.1, &b.1, 640, 120, 760, 240);
        assert!(m > 12.0, "frame {i}: face 1 left (mean difference {m:.1})");
    }
    // Without the verifier, the face the file does not know is left as it is.
    let (out, json) = run("unchecked", "0");
    assert_eq!(json["verifier_caught"].as_u64(), Some(0), "{json}");
    let o = decode_all(&out);
    let m = mean_abs_diff_in(&src.frames[6].1, &o.frames[6].1, 640, 120, 760, 240);
    assert!(
        m < 4.0,
        "without the verifier nothing covers face 1 (difference {m:.1})"
    );
}
