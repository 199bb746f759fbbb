//! The learning side end to end on a small synthetic CK+-layout set made by the project's renderer:
//! the paper's order Per-Spec < Personal < Generic < Direct warp on held-out subjects, the model file,
//! a personalized target driving a de-identification, and the cross-validation that chooses the
//! hyper-parameters.

mod common;

use common::*;
use fat::model::data;
use fat::model::eval::{evaluate, EvalConfig};
use fat::model::train::{cross_validate_trials, Hyper, Prepared, Search, Stage, Trial};
use fat::synth::dataset::{write_ck_dataset_with, CkSpec};

/// A set sized for CI: 40 subjects (20 train / 20 test per split) at 320×245 with short sequences.
/// Personalization needs enough training subjects (docs/ARCHITECTURE.md, 'Evaluation': in a
/// design-time trial 20 only let Personal equal Generic); the renderer's identity effect (wrinkle
/// depth visible at rest, scaling the folds) is strong, and it is what Personal can learn.
fn small_set(dir: &std::path::Path) -> data::Dataset {
    set_of(dir, 40)
}

fn set_of(dir: &std::path::Path, subjects: usize) -> data::Dataset {
    let spec = CkSpec {
        subjects,
        seed: 21,
        width: 320,
        height: 245,
        sequences: (3, 4),
        frames: (6, 8),
        colour_fraction: 0.25,
    };
    write_ck_dataset_with(dir, &spec, false).unwrap();
    data::load(dir, 64, false).unwrap()
}

#[test]
fn personal_beats_generic_on_held_out_subjects_and_the_model_round_trips() {
    let dir = tempfile::tempdir().unwrap();
    let set = dir.path().join("ck");
    let d = small_set(&set);
    assert_eq!(d.subjects.len(), 40);
    let prep = Prepared::new(&d);
    // Fixed hyper-parameters, for CI time (the selection loop is tested by
    // `cross_validation_chooses_the_least_held_out_error` below and in `model::train`).
    let base = Hyper {
        rank: 10,
        ridge: 0.01,
        personal_ridge: 1000.0,
        shape_bandwidth: f64::INFINITY,
        appearance_bandwidth: 1.0,
        iterations: 15,
    };
    let search = Search {
        ranks: vec![10],
        ridges: vec![0.01],
        personal_ridges: vec![1000.0],
        bandwidths: vec![f64::INFINITY],
        appearance_bandwidths: Some(vec![1.0]),
        folds: 2,
        metric: Default::default(),
    };
    let cfg = EvalConfig {
        repeats: 2,
        seed: 3,
        search,
        base,
        every_repeat: false,
    };
    let r = evaluate(&d, &prep, &cfg, &mut |_| {}).unwrap();
    let m = |name: &str| r.pooled[name].iter().sum::<f64>() / r.pooled[name].len() as f64;
    let (direct, generic, personal, per_spec) =
        (m("direct_warp"), m("generic"), m("personal"), m("per_spec"));
    eprintln!("pooled RAE: per-spec {per_spec:.3}, personal {personal:.3}, generic {generic:.3}, direct {direct:.3}");
    assert!((direct - 1.0).abs() < 1e-12);
    assert!(
        per_spec < personal,
        "per-spec {per_spec} personal {personal}"
    );
    assert!(
        personal < 0.98 * generic,
        "personal {personal} not clearly below generic {generic}"
    );
    assert!(generic < direct);
    let json = r.to_json();
    for k in ["direct_warp", "copy", "generic", "per_spec", "personal"] {
        assert!(json["methods"][k]["mean"].is_number(), "{k}: {json}");
    }
    assert_eq!(json["repeats"], 2);

    // fat train → model file; fat target --model → a personalized target; fat deidentify with it.
    let model = dir.path().join("m.fatm");
    run_ok(
        fat()
            .arg("train")
            .arg(&set)
            .arg("-o")
            .arg(&model)
            .args([
                "--rank",
                "10",
                "--template-size",
                "64",
                "--ridge",
                "0.01",
                "--personal-ridge",
                "1000",
            ])
            .args(["--shape-bandwidth", "inf", "--appearance-bandwidth", "1"]),
    );
    let loaded = fat::model::file::Model::load(&model).unwrap();
    let bytes = std::fs::read(&model).unwrap();
    let again = fat::model::file::Model::from_bytes(&loaded.to_bytes().unwrap(), &model).unwrap();
    // The file stores f32: what was loaded is f32-exact, so saving and loading it again gives the
    // same values to the bit (and `fat train` wrote a real model, not zeros).
    assert_eq!(again.personal.t_b, loaded.personal.t_b);
    assert_eq!(again.personal.t_a, loaded.personal.t_a);
    assert_eq!(again.personal.rank, loaded.personal.rank);
    assert_eq!(again.generic.b, loaded.generic.b);
    assert_eq!(again.generic.a, loaded.generic.a);
    for (a, b) in [
        (&again.shape_kernel, &loaded.shape_kernel),
        (&again.appearance_kernel, &loaded.appearance_kernel),
    ] {
        assert_eq!(a.centers, b.centers);
        assert_eq!(a.sigma, b.sigma);
    }
    assert_eq!(again.mesh, loaded.mesh);
    assert_eq!(again.template_size, loaded.template_size);
    assert_eq!(again.info, loaded.info);
    assert!(loaded.personal.t_b.iter().any(|&v| v != 0.0));
    assert!(loaded.generic.b.iter().any(|&v| v != 0.0));
    for cut in [0, 7, 23, 100, bytes.len() / 2, bytes.len() - 1] {
        assert!(
            fat::model::file::Model::from_bytes(&bytes[..cut], &model).is_err(),
            "cut {cut}"
        );
    }
    let mut bad = bytes.clone();
    let n = bad.len();
    bad[n / 3] ^= 1;
    let err = fat::model::file::Model::from_bytes(&bad, &model).unwrap_err();
    assert!(err.to_string().contains("checksum"), "{err}");

    let target = dir.path().join("t.fatt");
    run_ok(
        fat()
            .arg("target")
            .arg("--image")
            .arg(samples().join("target.png"))
            .arg("--landmarks")
            .arg(samples().join("target.pts"))
            .arg("--model")
            .arg(&model)
            .arg("-o")
            .arg(&target),
    );
    let t = fat::target::Target::load(&target).unwrap();
    assert_eq!(t.default_kind(), fat::target::ModelKind::Personal);
    assert!(t.predictor(fat::target::ModelKind::Generic).is_some());
    assert!(!t.predictors[0].1.is_zero());
    for method in ["personal", "generic", "direct"] {
        let out = dir.path().join(format!("o_{method}.mp4"));
        run_ok(
            deidentify(
                samples().join("clip.mp4"),
                &samples().join("clip.csv"),
                &target,
                &out,
            )
            .args(["--method", method]),
        );
    }
    // Personal and direct differ (the appearance model does something), and only in the face: the
    // predicted change is added inside the face, so outside its box (grown for the feathered edge
    // and the encoder's blocks) the two videos agree within the encoder's noise.
    let a = decode_all(&dir.path().join("o_personal.mp4"));
    let b = decode_all(&dir.path().join("o_direct.mp4"));
    assert_eq!(a.frames.len(), b.frames.len());
    let track = fat::landmarks::LandmarkTrack::load(&samples().join("clip.csv")).unwrap();
    let (mut inside, mut outside) = (0.0, 0.0);
    for (i, (x, y)) in a.frames.iter().zip(&b.frames).enumerate() {
        let (w, h) = (x.1.width, x.1.height);
        let (x0, y0, x1, y1) = face_box(&track, i as u64, 1.0, w, h);
        inside += mean_abs_diff_in(&x.1, &y.1, x0, y0, x1, y1);
        let (x0, y0, x1, y1) = face_box(&track, i as u64, 1.6, w, h);
        outside += mean_abs_diff_outside(&x.1, &y.1, x0, y0, x1, y1);
    }
    let n = a.frames.len() as f64;
    let (inside, outside) = (inside / n, outside / n);
    eprintln!("personal vs direct: mean |ΔY| {inside:.3} in the face, {outside:.3} outside");
    assert!(
        inside > 0.3,
        "personal and direct warp barely differ in the face ({inside:.3})"
    );
    assert!(
        outside < 0.1 * inside,
        "personal and direct warp differ outside the face: {outside:.3} (inside {inside:.3})"
    );
    // Malformed model files are clear errors.
    let junk = dir.path().join("junk.fatm");
    std::fs::write(&junk, b"not a model").unwrap();
    let e = run_err(
        fat()
            .arg("target")
            .arg("--image")
            .arg(samples().join("target.png"))
            .arg("--landmarks")
            .arg(samples().join("target.pts"))
            .arg("--model")
            .arg(&junk)
            .arg("-o")
            .arg(dir.path().join("x.fatt")),
    );
    assert!(
        e.contains("junk.fatm") && e.contains("not a fat model"),
        "{e}"
    );
}

/// The selection loop on rendered faces: Generic's ridge free over three values and Personal's
/// over two, one of each absurdly large (a regressor shrunk to nothing). Each stage chooses the
/// value of least error on its held-out subjects among those it tried, never the absurd one, and
/// `fat train` writes what it chose into the model.
#[test]
fn cross_validation_chooses_the_least_held_out_error() {
    let dir = tempfile::tempdir().unwrap();
    let set = dir.path().join("ck");
    let d = set_of(&set, 12);
    let prep = Prepared::new(&d);
    let idx: Vec<usize> = (0..d.subjects.len()).collect();
    let search = Search {
        ranks: vec![5],
        ridges: vec![0.01, 1.0, 1e7],
        personal_ridges: vec![1000.0, 1e12],
        bandwidths: vec![f64::INFINITY],
        appearance_bandwidths: Some(vec![1.0]),
        folds: 2,
        metric: Default::default(),
    };
    let base = Hyper {
        iterations: 5,
        ..Hyper::default()
    };
    let (h, trials) = cross_validate_trials(&prep, &idx, &search, base, 5, &mut |_| {});
    let ridge = |t: &Trial| t.hyper.ridge;
    let factor_ridge = |t: &Trial| t.hyper.personal_ridge;
    for (stage, value, values, chosen) in [
        (
            Stage::Generic,
            &ridge as &dyn Fn(&Trial) -> f64,
            &search.ridges,
            h.ridge,
        ),
        (
            Stage::PersonalRidge,
            &factor_ridge,
            &search.personal_ridges,
            h.personal_ridge,
        ),
    ] {
        let tried: Vec<&Trial> = trials.iter().filter(|t| t.stage == stage).collect();
        eprintln!(
            "{stage:?}: {:?}, chose {chosen}",
            tried
                .iter()
                .map(|t| (value(t), t.error))
                .collect::<Vec<_>>()
        );
        assert_eq!(
            tried.iter().map(|t| value(t)).collect::<Vec<_>>(),
            *values,
            "{stage:?}: each value tried once"
        );
        let best = tried
            .iter()
            .min_by(|a, b| a.error.total_cmp(&b.error))
            .unwrap();
        assert!(best.error.is_finite());
        assert_eq!(chosen, value(best), "{stage:?}: {tried:?}");
        // The absurd ridge predicts (almost) no change: about the direct warp's error, which
        // Generic beats by some 16% on this set (1.19 times the best, measured).
        let absurd = tried.last().unwrap();
        assert_ne!(chosen, value(absurd), "{stage:?}: {tried:?}");
        assert!(absurd.error > 1.1 * best.error, "{stage:?}: {tried:?}");
    }
    assert_eq!(h.rank, 5);
    assert_eq!(
        (h.shape_bandwidth, h.appearance_bandwidth),
        (f64::INFINITY, 1.0)
    );

    // `fat train` with --ridge left out runs the same search over its default ridges (seed 1 by
    // default): the ridge it writes into the model is the least error's among them.
    let model = dir.path().join("m.fatm");
    run_ok(
        fat()
            .arg("train")
            .arg(&set)
            .arg("-o")
            .arg(&model)
            .args(["--rank", "5", "--template-size", "64", "--iterations", "5"])
            .args(["--personal-ridge", "1000"])
            .args(["--shape-bandwidth", "inf", "--appearance-bandwidth", "1"]),
    );
    let info = fat::model::file::Model::load(&model).unwrap().info;
    let cli = Search {
        ridges: Search::default().ridges,
        personal_ridges: vec![1000.0],
        ..search
    };
    let (_, trials) = cross_validate_trials(&prep, &idx, &cli, base, 1, &mut |_| {});
    let best = trials
        .iter()
        .min_by(|a, b| a.error.total_cmp(&b.error))
        .unwrap();
    assert_eq!(trials.len(), cli.ridges.len(), "{trials:?}");
    assert_eq!(info.ridge, best.hyper.ridge, "{trials:?}");
    assert_eq!(info.personal_ridge, 1000.0);
}
