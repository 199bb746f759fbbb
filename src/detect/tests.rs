//! Unit tests of the finders on the repository's synthetic samples (and one on real faces from
//! `../shared/data`, skipped when absent). Tests that need the CenterFace model skip without it,
//! saying so, unless `FAT_REQUIRE_ALL=1`, when they fail.

use std::path::{Path, PathBuf};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::scenes::{background, london, paste, score, shared_data, Source};
use super::*;
use crate::frame::ColorSpec;
use crate::raster::Resampler;

fn model(test: &str) -> Option<PathBuf> {
    let p = default_model_path();
    if p.is_file() {
        return Some(p);
    }
    let tried = list(&model_candidates());
    crate::test_env::skip(&format!(
        "{test}: skipped: no CenterFace model (looked for {tried}); `make deps` fetches it"
    ));
    None
}

fn samples() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("samples")
}

/// The synthetic target photo (400x480) and its face.
fn target() -> Source {
    let img = image::open(samples().join("target.png")).expect("samples/target.png");
    let pts = crate::landmarks::read_pts(&samples().join("target.pts")).expect("target.pts");
    Source {
        img: Yuv420::from_rgb(&img.to_rgb8(), ColorSpec::default()),
        face: BBox::of(&pts).unwrap(),
    }
}

/// A flat grey 1280x720 frame (no colour).
fn grey_frame() -> Yuv420 {
    let mut f = Yuv420::new(1280, 720);
    f.y.fill(120);
    f
}

fn grey(mut img: Yuv420) -> Yuv420 {
    img.u.fill(128);
    img.v.fill(128);
    img
}

fn assert_finds(found: &[FaceBox], faces: &[BBox]) {
    let (ok, fp) = score(found, faces, f64::NEG_INFINITY);
    assert!(
        ok == faces.len() && fp == 0,
        "found {ok} of {} faces and {fp} other boxes: {found:?}, faces at {faces:?}",
        faces.len()
    );
}

#[test]
fn config_errors_state_the_value_and_the_range() {
    assert!(DetectorConfig::default().validate().is_ok());
    assert!(DetectorConfig::new(DetectorKind::Hog).validate().is_ok());
    let cases = [
        (
            DetectorKind::CenterFace,
            3.0,
            0.5,
            "invalid min_face 3 (expected >= 12 and <= 4096",
        ),
        (
            DetectorKind::CenterFace,
            f64::NAN,
            0.5,
            "invalid min_face NaN",
        ),
        (
            DetectorKind::CenterFace,
            48.0,
            1.5,
            "invalid threshold 1.5 (expected > 0 and < 1",
        ),
        (DetectorKind::CenterFace, 48.0, 0.0, "invalid threshold 0 "),
        (
            DetectorKind::Hog,
            48.0,
            5.0,
            "invalid threshold 5 (expected >= -1 and <= 3",
        ),
    ];
    for (kind, min_face, threshold, want) in cases {
        let c = DetectorConfig {
            min_face,
            threshold,
            ..DetectorConfig::new(kind)
        };
        let msg = c.validate().unwrap_err().to_string();
        assert!(
            msg.starts_with("face detector: ") && msg.contains(want),
            "{msg}"
        );
        let msg = open(&c).err().expect("refused").to_string();
        assert!(msg.contains(want), "{msg}");
    }
}

#[test]
fn a_missing_or_bad_model_says_so() {
    let c = DetectorConfig {
        model: Some("/nonexistent/centerface.onnx".into()),
        ..DetectorConfig::default()
    };
    let msg = open(&c).err().expect("no model").to_string();
    assert!(
        msg.starts_with(
            "face detector: no CenterFace model (looked for /nonexistent/centerface.onnx)"
        ) && msg.contains("make deps"),
        "{msg}"
    );
    let c = DetectorConfig {
        model: Some(samples().join("target.pts")),
        ..DetectorConfig::default()
    };
    let msg = open(&c).err().expect("not a model").to_string();
    assert!(
        msg.starts_with("face detector: model ") && msg.contains("target.pts"),
        "{msg}"
    );
    let c = model_candidates();
    assert!(c.ends_with(&[
        PathBuf::from(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/models/centerface.onnx"
        )),
        PathBuf::from("/usr/share/fat/centerface.onnx"),
    ]));
}

#[test]
fn input_sizes_follow_min_face() {
    let hog = Hog::new(48.0, 0.0).unwrap();
    assert_eq!(hog.input_size(1280, 720), (1707, 960));
    assert!((hog.min_face(1280, 720) - 48.0).abs() < 0.1);
    // Upscaling stops at twice the frame, and the finder says what it then finds.
    let hog = Hog::new(12.0, 0.0).unwrap();
    assert_eq!(hog.input_size(1280, 720), (2560, 1440));
    assert_eq!(hog.min_face(1280, 720), 32.0);
    let Some(m) = model("input_sizes_follow_min_face") else {
        return;
    };
    let cf = CenterFace::open(&m, 48.0, 0.5).unwrap();
    assert_eq!(cf.input_size(1280, 720), (544, 320));
    assert!(cf.min_face(1280, 720) <= 48.0 && cf.min_face(1280, 720) > 45.0);
    let cf = CenterFace::open(&m, 96.0, 0.5).unwrap();
    assert_eq!(cf.input_size(1280, 720), (288, 160));
}

#[test]
fn the_sample_face_is_found_where_it_is() {
    let t = target();
    let mut hog = open(&DetectorConfig::new(DetectorKind::Hog)).unwrap();
    assert_finds(&hog.find(&t.img).unwrap(), &[t.face]);
    let Some(_) = model("the_sample_face_is_found_where_it_is") else {
        return;
    };
    let mut cf = open(&DetectorConfig::default()).unwrap();
    assert_eq!(cf.name(), "centerface");
    assert_finds(&cf.find(&t.img).unwrap(), &[t.face]);
    // The first frame of the sample clip, with its landmarks.
    let clip = samples().join("clip.mp4");
    let mut video = crate::video::Decoder::open(&clip.to_string_lossy(), None).unwrap();
    let frame = video.next_frame(None).unwrap().unwrap();
    let rows = crate::landmarks::read_openface_csv(&samples().join("clip.csv")).unwrap();
    let face = BBox::of(&rows[0].points).unwrap();
    assert_finds(&cf.find(&frame.image).unwrap(), &[face]);
}

#[test]
fn a_48_px_face_in_a_720p_grey_frame_is_found() {
    let Some(_) = model("a_48_px_face_in_a_720p_grey_frame_is_found") else {
        return;
    };
    let mut cf = open(&DetectorConfig::default()).unwrap();
    let t = target();
    let mut rs = Resampler::default();
    for at in [(100, 100), (700, 500), (1180, 620)] {
        let mut frame = grey_frame();
        let face = paste(&mut frame, &t, 48.0, at, &mut rs);
        let found = cf.find(&grey(frame)).unwrap();
        assert_finds(&found, &[face]);
        let r = found[0].rect;
        assert!(
            r.width() > 30.0 && r.width() < 70.0,
            "{r:?} for a 48-px face"
        );
    }
}

#[test]
fn an_empty_frame_has_no_face() {
    let mut finders = vec![open(&DetectorConfig::new(DetectorKind::Hog)).unwrap()];
    if model("an_empty_frame_has_no_face").is_some() {
        finders.push(open(&DetectorConfig::default()).unwrap());
    }
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for f in &mut finders {
        assert!(f.find(&grey_frame()).unwrap().is_empty(), "{}", f.name());
        let found = f.find(&background(&mut rng)).unwrap();
        assert!(found.is_empty(), "{}: {found:?}", f.name());
    }
}

#[test]
fn two_faces_give_two_boxes_and_the_same_frame_the_same_boxes() {
    let Some(_) = model("two_faces_give_two_boxes") else {
        return;
    };
    let mut cf = open(&DetectorConfig::default()).unwrap();
    let t = target();
    let mut rs = Resampler::default();
    let mut frame = background(&mut ChaCha8Rng::seed_from_u64(2));
    let faces = [
        paste(&mut frame, &t, 64.0, (200, 300), &mut rs),
        paste(&mut frame, &t, 150.0, (800, 200), &mut rs),
    ];
    let first = cf.find(&frame).unwrap();
    assert_finds(&first, &faces);
    // A frame of another size in between (OpenCV needs a new network for it) changes nothing.
    cf.find(&target().img).unwrap();
    assert_eq!(cf.find(&frame).unwrap(), first);
}

#[test]
fn bad_frames_are_refused() {
    let mut hog = open(&DetectorConfig::new(DetectorKind::Hog)).unwrap();
    let mut f = Yuv420::new(64, 48);
    f.y.pop();
    let msg = hog.find(&f).unwrap_err().to_string();
    assert!(
        msg.starts_with("face detector: invalid frame 64x48: luma plane of 3071 bytes"),
        "{msg}"
    );
    let msg = hog.find(&Yuv420::new(0, 0)).unwrap_err().to_string();
    assert!(msg.starts_with("face detector: invalid frame 0x0"), "{msg}");
}

#[test]
fn real_faces_of_48_px_are_found() {
    let (Some(dir), Some(_)) = (
        shared_data("real_faces_of_48_px_are_found"),
        model("real_faces_of_48_px_are_found"),
    ) else {
        return;
    };
    let mut cf = open(&DetectorConfig::default()).unwrap();
    let faces = london(&dir, 8);
    let mut rs = Resampler::default();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for four in faces.chunks(4) {
        let mut frame = grey(background(&mut rng));
        let at = [(150, 100), (900, 150), (300, 500), (1000, 560)];
        let gt: Vec<BBox> = four
            .iter()
            .zip(at)
            .map(|(s, a)| paste(&mut frame, s, 48.0, a, &mut rs))
            .collect();
        let found = cf.find(&frame).unwrap();
        assert_finds(&found, &gt);
    }
}
