//! The verifier is an independent second look (see docs/ARCHITECTURE.md, 'Privacy fails closed'): a
//! face that the landmark file does not know is found in the composited frame and obscured before
//! encoding, and counted. The search beside the landmark file is turned off here
//! (`--trust-landmarks`), so that only the verifier can find that face: without the verifier it is
//! left, so the test can fail. (With the search, `tests/every_face.rs` covers it without the
//! verifier.) A small face rolled a quarter turn, or further (120°, 150°, 210°), which the
//! whole-frame search misses, is caught by the small-face check, which also searches the frame
//! turned a quarter turn each way and upside down.

mod common;

use common::*;

#[test]
fn a_face_the_landmark_file_does_not_know_is_caught_by_the_verifier() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    two_face_clip(d);
    let t = sample_target(d);
    let csv = d.join("one.csv");
    face_0_only(&d.join("s/clip.csv"), &csv, &[]);
    let input = d.join("s/clip.mp4");
    // The right half holds face 1; its face is about 150 px wide: a verifier that catches 120 px
    // in every frame.
    let run = |name: &str, args: &[&str]| {
        let out = d.join(format!("{name}.mp4"));
        let report = d.join(format!("{name}.json"));
        run_ok(
            deidentify(&input, &csv, &t, &out)
                .arg("--trust-landmarks")
                .args(args)
                .arg("--report")
                .arg(&report),
        );
        let json = read_json(&report);
        (out, json)
    };
    let src = decode_all(&input);
    let checked = ["--verify-min-face", "120", "--verify-small-every", "0"];
    let (out, json) = run("checked", &checked);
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
    // The default verifier: its every-frame check looks for faces of 320 px and up, which face 1
    // is not; the small-face check (every 10 frames, faces from 48 px) finds it in frames 10 and
    // 12 (the last), and covers the frames of each window: every frame.
    let (out, json) = run("small", &[]);
    assert_eq!(json["verifier_small_checks"].as_u64(), Some(2), "{json}");
    assert_eq!(json["verifier_caught_frames"].as_u64(), Some(12), "{json}");
    let o = decode_all(&out);
    for (i, (a, b)) in src.frames.iter().zip(&o.frames).enumerate() {
        let m = mean_abs_diff_in(&a.1, &b.1, 640, 120, 760, 240);
        assert!(
            m > 12.0,
            "frame {i}: face 1 left by the small-face check (difference {m:.1})"
        );
    }
    // Without the small-face check, the default verifier does not see it.
    let (out, json) = run("every-frame-only", &["--verify-small-every", "0"]);
    assert_eq!(json["verifier_caught"].as_u64(), Some(0), "{json}");
    let o = decode_all(&out);
    let m = mean_abs_diff_in(&src.frames[6].1, &o.frames[6].1, 640, 120, 760, 240);
    assert!(m < 4.0, "face 1 is left (difference {m:.1})");
    // Without the verifier, the face the file does not know is left as it is.
    let (out, json) = run("unchecked", &["--verify-every", "0"]);
    assert_eq!(json["verifier_caught"].as_u64(), Some(0), "{json}");
    let o = decode_all(&out);
    let m = mean_abs_diff_in(&src.frames[6].1, &o.frames[6].1, 640, 120, 760, 240);
    assert!(
        m < 4.0,
        "without the verifier nothing covers face 1 (difference {m:.1})"
    );
}

/// A real face of about 100 px rolled a quarter turn (`obama/s01` shrunk to a quarter and rotated
/// by ffmpeg): the whole-frame search, upright, does not find it, so the first look leaves it in
/// every frame; the small-face check, which also searches the frame turned, fills it in every frame.
#[test]
fn a_small_face_rolled_a_quarter_turn_that_the_search_misses_is_caught_by_the_small_face_check() {
    let test = "a_small_face_rolled_a_quarter_turn";
    if !ffmpeg_cli(test) {
        return;
    }
    let Some(data) = shared_data(test) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("small90.mp4");
    let src = data.join("obama/s01.mp4");
    ffmpeg(&[
        "-i".as_ref(),
        src.as_os_str(),
        "-frames:v".as_ref(),
        "30".as_ref(),
        "-vf".as_ref(),
        "scale=320:-2,pad=1280:720:(ow-iw)/2:(oh-ih)/2,rotate=PI/2".as_ref(),
        "-c:v".as_ref(),
        "libx264".as_ref(),
        "-crf".as_ref(),
        "18".as_ref(),
        input.as_os_str(),
    ]);
    let run = |name: &str, small: &str| {
        let out = dir.path().join(format!("{name}.mp4"));
        let report = dir.path().join(format!("{name}.json"));
        run_ok(
            fat()
                .arg("deidentify")
                .arg(&input)
                .args(["--verify-small-every", small, "--report"])
                .arg(&report)
                .arg("-o")
                .arg(&out),
        );
        let json = read_json(&report);
        (decode_all(&out), json)
    };
    let orig = decode_all(&input);
    // The face's middle (the eyes, nose and mouth) in the rotated frame.
    let face = (610, 290, 670, 350);
    let (out, json) = run("default", "10");
    assert_eq!(json["verifier_caught_frames"].as_u64(), Some(30), "{json}");
    for (i, (a, b)) in orig.frames.iter().zip(&out.frames).enumerate() {
        let m = mean_abs_diff_in(&a.1, &b.1, face.0, face.1, face.2, face.3);
        assert!(
            m > 12.0,
            "frame {i}: the rolled face left (difference {m:.1})"
        );
    }
    // Without the small-face check nothing finds it: the test can fail.
    let (out, json) = run("unchecked", "0");
    assert_eq!(json["verifier_caught"].as_u64(), Some(0), "{json}");
    let m = mean_abs_diff_in(
        &orig.frames[15].1,
        &out.frames[15].1,
        face.0,
        face.1,
        face.2,
        face.3,
    );
    assert!(
        m < 4.0,
        "without the small-face check the face is left (difference {m:.1})"
    );
}

/// A real face (`obama/s01`) of about 75 px ear to ear (shrunk to a quarter) rolled 120°, 150° and
/// 210° clockwise, then of about 48 px (the search's smallest at 720p) rolled half-way between the
/// quarter turns, 45°, 135°, 225° and 315°: ten frames each (six cuts). Upright and turned one
/// quarter turn, CenterFace does not find the first at these rolls (the small-face check before
/// session 12 left it in every frame); searched also turned the other way and upside down, the check
/// fills it in every frame. The second is found by no turn at the 48-px scale (0 of 40 frames
/// before session 13), and in every frame when the check searches at the scale of smaller faces
/// (`ROLL_MARGIN`). The face's middle is located from the clip's landmark file, moved as ffmpeg
/// moved the frame.
#[test]
fn a_small_face_at_any_roll_is_caught_by_the_small_face_check() {
    let test = "a_small_face_at_any_roll";
    if !ffmpeg_cli(test) {
        return;
    }
    let Some(data) = shared_data(test) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("rolled.mp4");
    let src = data.join("obama/s01.mp4");
    // (roll in degrees, the shrunk frame's width and height), centred in 1280x720.
    let segments: [(f64, usize, usize); 7] = [
        (120.0, 320, 180),
        (150.0, 320, 180),
        (210.0, 320, 180),
        (45.0, 206, 116),
        (135.0, 206, 116),
        (225.0, 206, 116),
        (315.0, 206, 116),
    ];
    let n = segments.len();
    let chains: Vec<String> = segments
        .iter()
        .enumerate()
        .map(|(i, &(deg, w, h))| {
            format!(
                "[s{i}]trim=start_frame={}:end_frame={},setpts=PTS-STARTPTS,scale={w}:{h},\
                 pad=1280:720:{}:{},rotate={:.6}[r{i}]",
                10 * i,
                10 * i + 10,
                (1280 - w) / 2,
                (720 - h) / 2,
                deg.to_radians()
            )
        })
        .collect();
    let splits: String = (0..n).map(|i| format!("[s{i}]")).collect();
    let joined: String = (0..n).map(|i| format!("[r{i}]")).collect();
    let graph = format!(
        "[0:v]split={n}{splits};{};{joined}concat=n={n}:v=1:a=0[v]",
        chains.join(";")
    );
    ffmpeg(&[
        "-i".as_ref(),
        src.as_os_str(),
        "-filter_complex".as_ref(),
        graph.as_ref(),
        "-map".as_ref(),
        "[v]".as_ref(),
        "-c:v".as_ref(),
        "libx264".as_ref(),
        "-crf".as_ref(),
        "18".as_ref(),
        input.as_os_str(),
    ]);
    let rows = fat::landmarks::read_openface_csv(&data.join("obama/s01.openface.csv")).unwrap();
    // The middle of the face (eyebrows to mouth) in frame i of the rolled clip, and a square about
    // the size of the eyes-to-mouth region around it.
    // A landmark of frame i where ffmpeg moved it.
    let moved = |i: usize, p: &[f64; 2]| {
        let (deg, w, h) = segments[i / 10];
        let (a, k) = (deg.to_radians(), w as f64 / 1280.0);
        let (c, s) = (a.cos(), a.sin());
        let x = ((1280 - w) / 2) as f64 + p[0] * k - 640.0;
        let y = ((720 - h) / 2) as f64 + p[1] * k - 360.0;
        (640.0 + x * c - y * s, 360.0 + x * s + y * c)
    };
    let middle = |i: usize| {
        let k = segments[i / 10].1 as f64 / 1280.0;
        let pts: Vec<(f64, f64)> = rows[i].points[17..].iter().map(|p| moved(i, p)).collect();
        let (cx, cy) = (
            pts.iter().map(|p| p.0).sum::<f64>() / pts.len() as f64,
            pts.iter().map(|p| p.1).sum::<f64>() / pts.len() as f64,
        );
        let (x, y, r) = (cx as usize, cy as usize, (60.0 * k) as usize);
        (x - r, y - r, x + r, y + r)
    };
    // The face's extremes and features: chin, brow ends, nose tip, eye and mouth corners.
    let features = [8usize, 17, 26, 30, 36, 45, 48, 54];
    let out = dir.path().join("out.mp4");
    let report = dir.path().join("out.json");
    run_ok(
        fat()
            .arg("deidentify")
            .arg(&input)
            .arg("--report")
            .arg(&report)
            .arg("-o")
            .arg(&out),
    );
    let json = read_json(&report);
    let (orig, out) = (decode_all(&input), decode_all(&out));
    assert_eq!(out.frames.len(), 10 * n);
    for (i, (a, b)) in orig.frames.iter().zip(&out.frames).enumerate() {
        let (x0, y0, x1, y1) = middle(i);
        let m = mean_abs_diff_in(&a.1, &b.1, x0, y0, x1, y1);
        assert!(
            m > 12.0,
            "frame {i} (rolled {}°, {} px wide): the face left (difference {m:.1}); {json}",
            segments[i / 10].0,
            segments[i / 10].1
        );
        // Nothing of the face shows beside the fill: at each feature the output is flat (a fill)
        // or differs from the input. (A flat fill of the face's mean colour can be within a few
        // grey levels of the input at some points, hence "flat or different".)
        let left: Vec<usize> = features
            .iter()
            .copied()
            .filter(|&j| {
                let (x, y) = moved(i, &rows[i].points[j]);
                let (x, y) = (x as usize, y as usize);
                let same = mean_abs_diff_in(&a.1, &b.1, x - 2, y - 2, x + 3, y + 3) <= 12.0;
                let patch = (y - 2..y + 3).flat_map(|r| (x - 2..x + 3).map(move |c| (c, r)));
                let luma: Vec<u8> = patch.map(|(c, r)| b.1.y[r * b.1.width + c]).collect();
                let flat = luma.iter().max().unwrap() - luma.iter().min().unwrap() <= 6;
                same && !flat
            })
            .collect();
        assert!(
            left.is_empty(),
            "frame {i} (rolled {}°, {} px wide): landmarks {left:?} left visible; {json}",
            segments[i / 10].0,
            segments[i / 10].1
        );
    }
}
