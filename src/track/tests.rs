//! Tests of the single-face tracker (`tracker.rs`), the still-photo landmarks (`still.rs`) and the
//! face choice: kept apart from the code so that each file holds one concern.

use super::tracker::*;
use super::*;

fn boxes() -> Vec<BBox> {
    let b = |x0: f64, y0: f64, side: f64| BBox {
        x0,
        y0,
        x1: x0 + side,
        y1: y0 + side,
    };
    // In a 1000x600 frame: a large face on the right, a small one in the middle, a medium one on
    // the left.
    vec![
        b(700.0, 100.0, 250.0),
        b(460.0, 260.0, 90.0),
        b(50.0, 200.0, 150.0),
    ]
}

#[test]
fn face_choice_picks_largest_centre_and_nth_from_the_left() {
    let faces = boxes();
    assert_eq!(FaceChoice::Largest.pick(&faces, 1000, 600), Some(0));
    assert_eq!(FaceChoice::Center.pick(&faces, 1000, 600), Some(1));
    assert_eq!(FaceChoice::Index(0).pick(&faces, 1000, 600), Some(2));
    assert_eq!(FaceChoice::Index(1).pick(&faces, 1000, 600), Some(1));
    assert_eq!(FaceChoice::Index(2).pick(&faces, 1000, 600), Some(0));
    assert_eq!(FaceChoice::Index(3).pick(&faces, 1000, 600), None);
    for c in [
        FaceChoice::Largest,
        FaceChoice::Center,
        FaceChoice::Index(0),
    ] {
        assert_eq!(c.pick(&[], 1000, 600), None);
    }
}

#[test]
fn face_choice_parses_the_cli_words() {
    assert_eq!("largest".parse(), Ok(FaceChoice::Largest));
    assert_eq!("Center".parse(), Ok(FaceChoice::Center));
    assert_eq!("centre".parse(), Ok(FaceChoice::Center));
    assert_eq!("2".parse(), Ok(FaceChoice::Index(2)));
    let err = "biggest".parse::<FaceChoice>().unwrap_err();
    assert!(
        err.contains("'biggest'") && err.contains("largest"),
        "{err}"
    );
    assert!("-1".parse::<FaceChoice>().is_err());
}

#[test]
fn confidence_follows_the_detector_and_the_shape() {
    // No detection where the face should be: no confidence, whatever the shape.
    assert_eq!(confidence(None, 0.03, true), 0.0);
    // dlib's own threshold (score 0) is the middle; strong frontal faces are near 1.
    assert!((confidence(Some(0.0), 0.03, true) - 0.5).abs() < 1e-12);
    assert!(confidence(Some(1.5), 0.03, true) > 0.98);
    assert!(confidence(Some(-1.0), 0.03, true) < 0.05);
    let mut last = 0.0;
    for i in -20..=30 {
        let c = confidence(Some(i as f64 / 10.0), 0.03, true);
        assert!(c >= last && (0.0..=1.0).contains(&c));
        last = c;
    }
    // Face-like shapes (talking, smiling: residual up to 0.07) are not penalized; shapes no face
    // makes are, down to 0.
    assert_eq!(
        confidence(Some(2.0), 0.07, true),
        confidence(Some(2.0), 0.01, true)
    );
    assert!(confidence(Some(2.0), 0.135, true) < 0.51);
    assert_eq!(confidence(Some(2.0), 0.2, true), 0.0);
    assert_eq!(confidence(Some(2.0), f64::INFINITY, true), 0.0);
    assert_eq!(confidence(Some(2.0), f64::NAN, true), 0.0);
    // Unchecked frames rest on the shape alone.
    assert_eq!(confidence(None, 0.03, false), UNCHECKED);
}

#[test]
fn config_validation_names_the_value_and_the_range() {
    TrackerConfig::default().validate().unwrap();
    let bad = TrackerConfig {
        min_confidence: 1.5,
        ..TrackerConfig::default()
    };
    let msg = bad.validate().unwrap_err().to_string();
    assert!(msg.contains("1.5") && msg.contains("0 ..= 1"), "{msg}");
    let bad = TrackerConfig {
        detect_size: 20,
        ..TrackerConfig::default()
    };
    assert!(bad.validate().unwrap_err().to_string().contains("20"));
    let bad = TrackerConfig {
        smoothing: Some(OneEuroParams {
            min_cutoff: 0.0,
            ..OneEuroParams::default()
        }),
        ..TrackerConfig::default()
    };
    assert!(bad.validate().is_err());
}

#[test]
fn a_missing_model_names_the_file_and_the_package() {
    let config = TrackerConfig {
        model: PathBuf::from("/nonexistent/fat/shape_predictor.dat"),
        ..TrackerConfig::default()
    };
    let msg = Tracker::new(config).unwrap_err().to_string();
    assert!(
        msg.contains("/nonexistent/fat/shape_predictor.dat") && msg.contains("libdlib-data"),
        "{msg}"
    );
}

#[test]
fn the_tracker_is_send() {
    fn send<T: Send>() {}
    fn sync<T: Send + Sync>() {}
    send::<Tracker>();
    sync::<ShapeModel>();
}

#[test]
fn a_rejected_frame_has_no_landmarks_and_is_counted() {
    let r = TrackResult::none();
    let row = r.to_landmark_row(4, Some(0.133));
    assert!(!row.success && row.points.len() == crate::N_POINTS);
    assert!(row.points.iter().all(|p| p[0].is_nan() && p[1].is_nan()));
    assert_eq!(
        (row.frame, row.timestamp, row.confidence),
        (4, Some(0.133), Some(0.0))
    );
}

/// The model, or `None` (with a message) when this machine lacks it.
fn model() -> Option<Arc<ShapeModel>> {
    let path = default_model_path();
    if !path.is_file() {
        crate::test_env::skip(&format!(
            "skipped: the dlib model {} is absent (apt-get install libdlib-data)",
            path.display()
        ));
        return None;
    }
    Some(ShapeModel::shared(&path).expect("the model loads"))
}

/// The bundled synthetic target photo as a luma frame, placed in a `w × h` gray frame at `x`
/// (scaled by `scale`), or several.
fn frame_with(faces: &[(u32, f64)], w: u32, h: u32) -> Vec<u8> {
    let photo = image::open(concat!(env!("CARGO_MANIFEST_DIR"), "/samples/target.png"))
        .expect("samples/target.png")
        .to_luma8();
    let mut frame = image::GrayImage::from_pixel(w, h, image::Luma([128]));
    for &(x, scale) in faces {
        let (pw, ph) = (
            (photo.width() as f64 * scale) as u32,
            (photo.height() as f64 * scale) as u32,
        );
        let small = image::imageops::resize(&photo, pw, ph, image::imageops::FilterType::Triangle);
        image::imageops::replace(&mut frame, &small, x as i64, 0);
    }
    frame.into_raw()
}

#[test]
fn below_the_confidence_threshold_a_frame_has_no_landmarks() {
    let Some(model) = model() else { return };
    let (w, h) = (640, 480);
    let frame = frame_with(&[(120, 1.0)], w, h);
    let mut open = Tracker::with_model(
        TrackerConfig {
            min_confidence: 0.0,
            ..TrackerConfig::default()
        },
        model.clone(),
    )
    .unwrap();
    let r = open.track(&frame, w as usize, h as usize, 0.0);
    let c = r.confidence;
    assert!(r.points68.is_some() && c > 0.5 && c < 1.0, "{c}");
    // The same frame with a threshold above its confidence: reported, but no landmarks.
    let mut strict = Tracker::with_model(
        TrackerConfig {
            min_confidence: (c + 1.0) / 2.0,
            ..TrackerConfig::default()
        },
        model,
    )
    .unwrap();
    for i in 0..3 {
        let r = strict.track(&frame, w as usize, h as usize, i as f64 / 30.0);
        assert_eq!(r.points68, None);
        assert!((r.confidence - c).abs() < 1e-9 && r.face_box.is_some());
    }
    let s = strict.stats();
    assert_eq!((s.frames, s.no_face, s.acquisitions), (3, 3, 0));
    // Each rejected frame searched afresh.
    assert_eq!(s.detections, 3);
}

#[test]
fn a_flat_frame_has_no_face_and_is_counted() {
    let Some(model) = model() else { return };
    let mut t = Tracker::with_model(TrackerConfig::default(), model).unwrap();
    let gray = vec![128u8; 640 * 360];
    for i in 0..3 {
        let r = t.track(&gray, 640, 360, i as f64 / 30.0);
        assert_eq!(r.points68, None);
        assert_eq!(r.confidence, 0.0);
    }
    let s = t.stats();
    assert_eq!((s.frames, s.no_face, s.errors), (3, 3, 0));
    // A buffer of the wrong size is an error counted as no face, not a panic.
    let r = t.track(&gray, 641, 360, 0.2);
    assert_eq!(r.points68, None);
    assert_eq!((t.stats().no_face, t.stats().errors), (4, 1));
    assert_eq!(t.track(&[], 0, 0, 0.3).points68, None);
    assert_eq!(t.stats().errors, 2);
}

#[test]
fn the_chosen_face_is_acquired_and_kept() {
    let Some(model) = model() else { return };
    // A large face at the left, a smaller one at the right of centre.
    let (w, h) = (1100, 480);
    let frame = frame_with(&[(0, 1.0), (640, 0.75)], w, h);
    let centre_x = |r: &TrackResult| r.face_box.unwrap().center()[0];
    for (choice, left) in [
        (FaceChoice::Largest, true),
        (FaceChoice::Index(0), true),
        (FaceChoice::Index(1), false),
        (FaceChoice::Center, false),
    ] {
        let mut t = Tracker::with_model(
            TrackerConfig {
                face: choice,
                redetect_every: 2,
                // Searched at full size: the small face is too small at the default size.
                detect_size: w,
                ..TrackerConfig::default()
            },
            model.clone(),
        )
        .unwrap();
        for i in 0..5 {
            let r = t.track(&frame, w as usize, h as usize, i as f64 / 30.0);
            assert!(r.points68.is_some(), "{choice:?} frame {i}");
            // Re-detections (every other frame) stay on the same face.
            assert_eq!(centre_x(&r) < 550.0, left, "{choice:?} frame {i}");
        }
        assert_eq!(t.stats().acquisitions, 1);
    }
    let mut t = Tracker::with_model(
        TrackerConfig {
            face: FaceChoice::Index(2),
            detect_size: w,
            ..TrackerConfig::default()
        },
        model,
    )
    .unwrap();
    assert_eq!(t.track(&frame, w as usize, h as usize, 0.0).points68, None);
}
