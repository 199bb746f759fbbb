//! The landmark check's figures on the seven Obama clips (`../shared/data/obama`), behind its
//! thresholds and the figures in the README ("Landmark files are checked"): each clip's own file
//! (must agree), shifted, scaled about the face, and another clip's file (must disagree). A
//! measurement, not a test (it was an `#[ignore]`d test in `tests/second_look.rs` that only printed;
//! issue 21): `cargo run --release --example landmark_check_margins`.

use std::path::Path;

use fat::detect::{DetectorConfig, DetectorKind};
use fat::landmarks::check::{agreements, Agreement, SampledFrame};
use fat::landmarks::{LandmarkRow, LandmarkTrack};
use fat::track::fit_detections;
use fat::track::{Tracker, TrackerConfig};
use fat::video::Decoder;

const CLIPS: [&str; 7] = ["s01", "s02", "s03", "s04", "s05", "s06", "s07"];

/// `track` with every point mapped by `f`.
fn mapped(track: &LandmarkTrack, f: impl Fn([f64; 2]) -> [f64; 2]) -> LandmarkTrack {
    let rows: Vec<LandmarkRow> = track
        .rows
        .iter()
        .map(|r| LandmarkRow {
            points: r.points.iter().map(|&q| f(q)).collect(),
            ..r.clone()
        })
        .collect();
    LandmarkTrack::from_rows(track.path.clone(), rows)
}

/// The centre of the first row's face.
fn face_centre(track: &LandmarkTrack) -> [f64; 2] {
    let p = &track.rows[0].points;
    let n = p.len() as f64;
    p.iter()
        .fold([0.0, 0.0], |a, q| [a[0] + q[0] / n, a[1] + q[1] / n])
}

/// The landmark check's samples of a video (the same frames, detector and fits as
/// `fat deidentify`'s check).
fn check_samples(video: &Path) -> Vec<SampledFrame> {
    let mut d = Decoder::open(&video.to_string_lossy(), None).unwrap();
    let h = d.info().height;
    let mut finder = fat::detect::open(&DetectorConfig {
        kind: DetectorKind::Hog,
        model: None,
        min_face: (h as f64 / 12.0).clamp(40.0, 400.0),
        threshold: 0.0,
    })
    .unwrap();
    let mut fitter = Tracker::new(TrackerConfig {
        smoothing: None,
        ..Default::default()
    })
    .unwrap();
    let mut out = Vec::new();
    while let Some(f) = d.next_frame(None).unwrap() {
        if f.index % 15 == 0 && f.index <= 105 {
            let faces: Vec<_> = finder
                .find(&f.image)
                .unwrap()
                .into_iter()
                .map(|b| b.rect)
                .collect();
            let fits = fit_detections(&mut fitter, &f.image, &faces);
            out.push(SampledFrame {
                frame: f.index,
                faces,
                fits,
            });
        }
    }
    out
}

fn worst(a: &[Agreement]) -> (f64, f64, usize) {
    let off = a.iter().map(|a| a.relative_offset()).fold(0.0, f64::max);
    let sc = a.iter().map(|a| (a.scale - 1.0).abs()).fold(0.0, f64::max);
    (off, sc, a.iter().filter(|a| !a.agrees()).count())
}

fn main() {
    let obama = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/obama");
    if !obama.join("s01.mp4").is_file() {
        eprintln!("landmark_check_margins: {} is not there", obama.display());
        std::process::exit(1);
    }
    let samples: Vec<Vec<SampledFrame>> = CLIPS
        .iter()
        .map(|c| check_samples(&obama.join(format!("{c}.mp4"))))
        .collect();
    let tracks: Vec<LandmarkTrack> = CLIPS
        .iter()
        .map(|c| LandmarkTrack::load(&obama.join(format!("{c}.openface.csv"))).unwrap())
        .collect();
    for (k, c) in CLIPS.iter().enumerate() {
        let t = &tracks[k];
        let own = agreements(t, &samples[k]);
        let (o, s, bad) = worst(&own);
        println!(
            "{c}: own file: {} compared, worst offset {o:.4} widths, worst scale {s:.4}, {bad} disagree; width {:.0}",
            own.len(),
            own.first().map_or(0.0, |a| a.width)
        );
        let c0 = face_centre(t);
        let cases: Vec<(String, LandmarkTrack)> = vec![
            ("shift +20 x".into(), mapped(t, |q| [q[0] + 20.0, q[1]])),
            ("shift +30 x".into(), mapped(t, |q| [q[0] + 30.0, q[1]])),
            ("shift -60 y".into(), mapped(t, |q| [q[0], q[1] - 60.0])),
            ("shift 100".into(), mapped(t, |q| [q[0] + 100.0, q[1]])),
            (
                "scale 0.8 about the face".into(),
                mapped(t, |q| {
                    [c0[0] + 0.8 * (q[0] - c0[0]), c0[1] + 0.8 * (q[1] - c0[1])]
                }),
            ),
            (
                "scale 0.85 about the face".into(),
                mapped(t, |q| {
                    [c0[0] + 0.85 * (q[0] - c0[0]), c0[1] + 0.85 * (q[1] - c0[1])]
                }),
            ),
            (
                "scale 0.8 about (0,0)".into(),
                mapped(t, |q| [0.8 * q[0], 0.8 * q[1]]),
            ),
        ];
        for (name, m) in cases {
            let a = agreements(&m, &samples[k]);
            let (o, s, bad) = worst(&a);
            let best = a
                .iter()
                .map(|a| a.relative_offset())
                .fold(f64::MAX, f64::min);
            println!(
                "  {name}: {bad} of {} disagree (least offset {best:.3}, worst {o:.3}, worst scale {s:.3})",
                a.len()
            );
        }
        for (j, other) in CLIPS.iter().enumerate() {
            if j != k {
                let a = agreements(&tracks[j], &samples[k]);
                let (_, _, bad) = worst(&a);
                let least = a
                    .iter()
                    .map(|a| a.relative_offset())
                    .fold(f64::MAX, f64::min);
                let sc: Vec<String> = a.iter().map(|a| format!("{:.2}", a.scale)).collect();
                println!(
                    "  {other}'s file: {bad} of {} disagree (least offset {least:.3}; scales {})",
                    a.len(),
                    sc.join(" ")
                );
            }
        }
    }
}
