//! The verifier is an independent second look (DESIGN §8): a face that the landmark file does not
//! know is found in the composited frame and obscured before encoding, and counted. Without the
//! verifier the same face is left: the test can fail.

mod common;

use std::path::Path;

use common::*;

/// The mean absolute luma difference between two frames inside a box.
fn mad(
    a: &fat::frame::Yuv420,
    b: &fat::frame::Yuv420,
    x0: usize,
    y0: usize,
    x1: usize,
    y1: usize,
) -> f64 {
    let mut s = 0.0;
    for y in y0..y1 {
        for x in x0..x1 {
            s += (a.y[y * a.width + x] as f64 - b.y[y * b.width + x] as f64).abs();
        }
    }
    s / ((x1 - x0) * (y1 - y0)) as f64
}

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
    let t = d.join("t.fatt");
    run_ok(
        fat()
            .arg("target")
            .arg("--image")
            .arg(samples().join("target.png"))
            .arg("--landmarks")
            .arg(samples().join("target.pts"))
            .arg("-o")
            .arg(&t),
    );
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
        let m = mad(&a.1, &b.1, 640, 120, 760, 240);
        assert!(m > 12.0, "frame {i}: face 1 left (mean difference {m:.1})");
    }
    // Without the verifier, the face the file does not know is left as it is.
    let (out, json) = run("unchecked", "0");
    assert_eq!(json["verifier_caught"].as_u64(), Some(0), "{json}");
    let o = decode_all(&out);
    let m = mad(&src.frames[6].1, &o.frames[6].1, 640, 120, 760, 240);
    assert!(
        m < 4.0,
        "without the verifier nothing covers face 1 (difference {m:.1})"
    );
}
