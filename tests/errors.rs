//! The library's run errors are typed: each refusal of `pipeline::run` is its own variant, with the
//! fields a caller needs and the error it came from kept as `source()`, so that a caller (and these
//! tests) tell them apart without reading the message.

mod common;

use std::error::Error as _;
use std::path::Path;

use common::*;
use fat::appearance::Predictor;
use fat::landmarks::{read_shape, LandmarkTrack};
use fat::pipeline::{run, DeidentifyConfig, LandmarkSource, Method, PipelineError, TargetProblem};
use fat::target::{ModelKind, Target};

fn sample_target() -> Target {
    let photo = image::open(samples().join("target.png")).unwrap().to_rgb8();
    let points = read_shape(&samples().join("target.pts")).unwrap();
    Target::from_photo("sample", &photo, &points).unwrap()
}

/// A run of the sample clip with its landmark file into `dir`.
fn sample_run(dir: &Path, target: Target) -> DeidentifyConfig {
    let track = LandmarkTrack::load(&samples().join("clip.csv")).unwrap();
    DeidentifyConfig::new(
        samples().join("clip.mp4").to_string_lossy(),
        dir.join("out.mp4").to_string_lossy(),
        LandmarkSource::Track(track),
        vec![target],
    )
}

#[test]
fn the_sample_runs_with_the_library_defaults() {
    let dir = tempfile::tempdir().unwrap();
    let report = run(sample_run(dir.path(), sample_target())).unwrap();
    assert_eq!(report.frames, 90);
    assert!(dir.path().join("out.mp4").is_file());
}

#[test]
fn a_neutral_frame_past_the_file_names_the_frame() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = sample_run(dir.path(), sample_target());
    config.neutral_frame = Some(500);
    match run(config) {
        Err(PipelineError::NeutralFrame { frame, problem }) => {
            assert_eq!(frame, 501);
            assert!(problem.contains("1..=90"), "{problem}");
        }
        other => panic!("expected NeutralFrame, got {other:?}"),
    }
    assert!(!dir.path().join("out.mp4").exists(), "no output is left");
}

#[test]
fn a_method_the_target_has_no_model_of_is_no_model() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = sample_run(dir.path(), sample_target());
    config.method = Some(Method::Model(ModelKind::Personal));
    match run(config) {
        Err(PipelineError::NoModel { target, kind }) => {
            assert_eq!(target, "sample");
            assert_eq!(kind, ModelKind::Personal);
        }
        other => panic!("expected NoModel, got {other:?}"),
    }
}

#[test]
fn a_predictor_that_does_not_fit_keeps_its_cause() {
    let dir = tempfile::tempdir().unwrap();
    let mut target = sample_target();
    // A predictor for another number of points.
    target.predictors = vec![(ModelKind::Direct, Predictor::zero(0, 10))];
    match run(sample_run(dir.path(), target)) {
        Err(e @ PipelineError::Target { .. }) => {
            let PipelineError::Target {
                target,
                method,
                source,
            } = &e
            else {
                unreachable!()
            };
            assert_eq!(target, "sample");
            assert_eq!(*method, Some(Method::Model(ModelKind::Direct)));
            assert!(matches!(source, TargetProblem::Appearance(_)), "{source:?}");
            assert!(e.source().is_some(), "the cause is kept");
        }
        other => panic!("expected Target, got {other:?}"),
    }
}

#[test]
fn an_invalid_gate_is_privacy_and_a_file_for_another_size_is_landmarks() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = sample_run(dir.path(), sample_target());
    config.gate.hold_frames = 1000;
    assert!(
        matches!(run(config), Err(PipelineError::Privacy(m)) if m.contains("hold_frames")),
        "an invalid hold is refused before anything is read"
    );

    let track = LandmarkTrack::load(&samples().join("clip.csv")).unwrap();
    let mut rows = track.rows.clone();
    for r in &mut rows {
        for p in &mut r.points {
            p[0] *= 4.0;
            p[1] *= 4.0;
        }
    }
    let track = LandmarkTrack::from_rows(track.path.clone(), rows);
    let mut config = sample_run(dir.path(), sample_target());
    config.landmarks = LandmarkSource::Track(track);
    assert!(
        matches!(run(config), Err(PipelineError::Landmarks(_))),
        "points made for a video four times the size"
    );
}

#[test]
fn an_odd_sized_video_is_odd_size() {
    if !ffmpeg_cli("an_odd_sized_video_is_odd_size") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let odd = dir.path().join("odd.mp4");
    ffmpeg(&[
        "-f".as_ref(),
        "lavfi".as_ref(),
        "-i".as_ref(),
        "testsrc=size=321x240:duration=0.2".as_ref(),
        "-pix_fmt".as_ref(),
        "yuv444p".as_ref(),
        odd.as_os_str(),
    ]);
    let mut config = sample_run(dir.path(), sample_target());
    config.input = odd.to_string_lossy().into_owned();
    config.landmarks = LandmarkSource::Tracker(Default::default(), Default::default());
    match run(config) {
        Err(PipelineError::OddSize { width, height, .. }) => {
            assert_eq!((width, height), (321, 240))
        }
        other => panic!("expected OddSize, got {other:?}"),
    }
}
