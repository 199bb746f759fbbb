//! The real binary on real faces (`../shared/data`, skipped when absent): a public-domain 720p clip
//! de-identified with a London photo as target keeps frame count, timestamps, duration and audio; and
//! with missing, failed, NaN, jumping and low-confidence landmarks injected, no output frame carries
//! the original face.

mod common;

use std::path::Path;

use common::*;

fn deidentify_with_report(clip: &Path, csv: &Path, target: &Path, out: &Path, report: &Path) {
    run_ok(
        common::deidentify(clip, csv, target, out)
            .arg("--report")
            .arg(report),
    );
}

#[test]
fn real_clip_keeps_frames_timestamps_duration_and_audio() {
    let Some(data) = shared_data("real_clip_keeps_frames_timestamps_duration_and_audio") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let target = make_target(
        dir.path(),
        &data.join("london/001_neutral.jpg"),
        &data.join("london/001_neutral.pts"),
    );
    let clip = data.join("obama/s01.mp4");
    let out = dir.path().join("s01.deid.mp4");
    let report = dir.path().join("r.json");
    deidentify_with_report(
        &clip,
        &data.join("obama/s01.openface.csv"),
        &target,
        &out,
        &report,
    );
    let a = decode_all(&clip);
    let b = decode_all(&out);
    assert_eq!(b.frames.len(), a.frames.len(), "frame count");
    assert_eq!(b.frames.len(), 115);
    let rescale = |pts: Option<i64>, tb: fat::video::Rational| pts.map(|p| p as f64 * tb.as_f64());
    for (i, (fa, fb)) in a.frames.iter().zip(&b.frames).enumerate() {
        let (ta, tb) = (
            rescale(fa.0, a.time_base).unwrap(),
            rescale(fb.0, b.time_base).unwrap(),
        );
        assert!(
            (ta - tb).abs() < 1e-6,
            "frame {i}: pts {ta} s in, {tb} s out"
        );
    }
    assert_eq!(b.audio_streams, a.audio_streams, "audio streams");
    assert_eq!(b.audio_packets, a.audio_packets, "audio packets copied");
    let (da, db) = (a.duration_s.unwrap(), b.duration_s.unwrap());
    assert!((da - db).abs() < 0.1, "duration {da} in, {db} out");
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    assert_eq!(json["replaced"].as_u64(), Some(115), "{json}");
}

/// Normalized cross-correlation of the luma of two images inside a box.
fn ncc(a: &fat::frame::Yuv420, b: &fat::frame::Yuv420, bx: [usize; 4]) -> f64 {
    let mut va = Vec::new();
    let mut vb = Vec::new();
    for y in bx[1]..bx[3].min(a.height) {
        for x in bx[0]..bx[2].min(a.width) {
            va.push(a.y[y * a.width + x] as f64);
            vb.push(b.y[y * b.width + x] as f64);
        }
    }
    let n = va.len() as f64;
    let (ma, mb) = (va.iter().sum::<f64>() / n, vb.iter().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in va.iter().zip(&vb) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma).powi(2);
        sbb += (y - mb).powi(2);
    }
    if saa == 0.0 || sbb == 0.0 {
        return 0.0;
    }
    sab / (saa * sbb).sqrt()
}

#[test]
fn injected_landmark_faults_never_show_the_original_face() {
    let Some(data) = shared_data("injected_landmark_faults_never_show_the_original_face") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let target = make_target(
        dir.path(),
        &data.join("london/014_neutral.jpg"),
        &data.join("london/014_neutral.pts"),
    );
    let clip = data.join("obama/s01.mp4");
    let csv_path = data.join("obama/s01.openface.csv");
    let truth = fat::landmarks::LandmarkTrack::load(&csv_path).unwrap();
    // Inject faults: rows 20-21 missing, 40-49 success = 0, 60 NaN, 80 a 200 px jump, 100.. low confidence.
    let text = std::fs::read_to_string(&csv_path).unwrap();
    let mut out_lines = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if i == 0 {
            out_lines.push(line.to_string());
            continue;
        }
        let frame0 = i - 1;
        let mut fields: Vec<String> = line.split(", ").map(String::from).collect();
        match frame0 {
            20 | 21 => continue,
            40..=49 => fields[4] = "0".into(),
            60 => fields[10] = "nan".into(),
            80 => {
                for f in fields.iter_mut().skip(5).take(68) {
                    *f = format!("{}", f.parse::<f64>().unwrap() + 200.0);
                }
            }
            100.. => fields[3] = "0.1".into(),
            _ => {}
        }
        out_lines.push(fields.join(", "));
    }
    let faulty = dir.path().join("faulty.csv");
    std::fs::write(&faulty, out_lines.join("\n") + "\n").unwrap();
    let out = dir.path().join("out.mp4");
    let report = dir.path().join("r.json");
    deidentify_with_report(&clip, &faulty, &target, &out, &report);
    let a = decode_all(&clip);
    let b = decode_all(&out);
    assert_eq!(a.frames.len(), b.frames.len());
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    // 40-49: 3 held + 7 obscured; 100-114: 3 held + 12 obscured; 20 and 21 (rows missing) and 60
    // (a NaN point: the row's box is unknown) obscured, not held, since nothing places the face;
    // 80 (the jump) obscured where the jumped landmarks are and where the face was, never held at
    // the old place.
    assert_eq!(json["obscured"].as_u64(), Some(23), "{json}");
    assert_eq!(json["held"].as_u64(), Some(6), "{json}");
    let mut worst = f64::NEG_INFINITY;
    for (i, (fa, fb)) in a.frames.iter().zip(&b.frames).enumerate() {
        let fat::landmarks::FrameLandmarks::Good(p) = truth.get(i as u64, 0.5) else {
            panic!("frame {i}")
        };
        // The inner face: eyes, nose and mouth (66-scheme 17..=65), where identity lives.
        let bb = fat::geometry::BBox::of(&p[17..]).unwrap();
        let bx = [
            bb.x0.max(0.0) as usize,
            bb.y0.max(0.0) as usize,
            bb.x1 as usize,
            bb.y1 as usize,
        ];
        let c = ncc(&fa.1, &fb.1, bx);
        worst = worst.max(c);
        assert!(
            c < 0.75,
            "frame {i}: the output's inner face correlates {c:.3} with the original"
        );
    }
    eprintln!("highest correlation of an output inner face with the original: {worst:.3}");
}
