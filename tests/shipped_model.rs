//! The shipped appearance model (`builtin/model/london.fatm`, `fat::builtin::model`): it loads, is
//! not rank 0, and on a London subject held out of its training its prediction of the smile beats
//! the direct warp, computed here on the template from the photos and landmarks in
//! `../shared/data/london` (skipped, saying so, when the data is absent; a failure under
//! `FAT_REQUIRE_ALL=1`). Also: `fat target` takes the shipped model by default and gives a direct
//! warp with `--model none`, and rank-0 or zero predictors are refused when a target or a model is
//! built or loaded.

mod common;

use std::path::Path;

use common::*;
use fat::appearance::Template;
use fat::geometry::Similarity;
use fat::landmarks::read_shape;
use fat::model::data::luma_of;
use fat::model::file::{Model, ModelError};
use fat::model::regress::{LowRank, PersonalModel, RegressionError};
use fat::target::{ModelKind, Target, TargetError};
use nalgebra::DMatrix;

fn shipped() -> Model {
    fat::builtin::model::default_model()
        .expect("the shipped model loads")
        .expect("this build ships a model")
}

#[test]
fn the_shipped_model_loads_is_not_rank_0_and_records_its_held_out_subjects() {
    let m = shipped();
    assert!(m.personal.rank >= 1, "rank {}", m.personal.rank);
    assert_eq!(m.generic.rank(), m.personal.rank);
    assert!(m.personal.t_b.iter().any(|&x| x != 0.0));
    assert!(m.personal.t_a.iter().any(|&x| x != 0.0));
    assert!(m.generic.norm() > 0.0);
    let prov = fat::builtin::model::provenance().unwrap().unwrap();
    assert!(prov.held_out.len() >= 4, "{:?}", prov.held_out);
    assert!(prov.credit.contains("DeBruine"), "{}", prov.credit);
    assert!(prov.command.contains("--hold-out"), "{}", prov.command);
    // A few MB at most.
    assert!(
        fat::builtin::model::size() < 4_000_000,
        "{} bytes",
        fat::builtin::model::size()
    );
}

/// The held-out subject's neutral and smile on the model's template, and the predicted change.
struct Smile {
    neutral: Vec<f32>,
    smile: Vec<f32>,
    personal: Vec<f64>,
    generic: Vec<f64>,
}

fn on_template(t: &Template, photo: &Path, pts: &Path) -> (Vec<f32>, Vec<f64>, Vec<[f64; 2]>) {
    let img = image::open(photo).expect("the photo");
    let luma = luma_of(&img);
    let points = read_shape(pts).expect("the landmarks");
    let mut app = vec![0.0f32; t.d()];
    t.warp_from(&luma, &points, &mut app);
    let sim = Similarity::fit(&points, &t.shape, None).expect("a similarity");
    let shape = points.iter().flat_map(|p| sim.apply(*p)).collect();
    (app, shape, points)
}

fn smile(m: &Model, london: &Path, id: &str) -> Smile {
    let t = m.template().unwrap();
    let f = |e: &str, x: &str| london.join(format!("{id}_{e}.{x}"));
    let (neutral, xn, points) = on_template(&t, &f("neutral", "jpg"), &f("neutral", "pts"));
    let (smile, xs, _) = on_template(&t, &f("smile", "jpg"), &f("smile", "pts"));
    let luma = luma_of(&image::open(f("neutral", "jpg")).unwrap());
    let (personal, generic) = m.personalize(&luma, &points).expect("personalized");
    let dx: Vec<f64> = xs.iter().zip(&xn).map(|(s, n)| s - n).collect();
    let predict = |r: &LowRank| {
        let mut out = vec![0.0; t.d()];
        r.predict(&dx, &mut out).unwrap();
        out
    };
    Smile {
        personal: predict(&personal),
        generic: predict(&generic),
        neutral,
        smile,
    }
}

/// Σ|y_smile − (y_neutral + ŷ)| and Σ|y_smile − y_neutral|.
fn l1(s: &Smile, pred: &[f64]) -> (f64, f64) {
    let mut num = 0.0;
    let mut den = 0.0;
    for ((y, n), p) in s.smile.iter().zip(&s.neutral).zip(pred) {
        let (y, n) = (f64::from(*y), f64::from(*n));
        num += (y - n - p).abs();
        den += (y - n).abs();
    }
    (num, den)
}

#[test]
fn the_shipped_model_beats_the_direct_warp_on_held_out_london_smiles() {
    let Some(data) = shared_data("shipped model on held-out London smiles") else {
        return;
    };
    let london = data.join("london");
    let m = shipped();
    let prov = fat::builtin::model::provenance().unwrap().unwrap();
    let (mut np, mut ng, mut den) = (0.0, 0.0, 0.0);
    for id in &prov.held_out {
        let s = smile(&m, &london, id);
        let (p, d) = l1(&s, &s.personal);
        let (g, _) = l1(&s, &s.generic);
        eprintln!(
            "held-out {id}: RAE Personal {:.3}, Generic {:.3} (direct warp 1)",
            p / d,
            g / d
        );
        np += p;
        ng += g;
        den += d;
    }
    let (rp, rg) = (np / den, ng / den);
    eprintln!("held-out pooled RAE: Personal {rp:.3}, Generic {rg:.3}");
    assert!(rp < 1.0, "Personal {rp} does not beat the direct warp");
    assert!(rg < 1.0, "Generic {rg} does not beat the direct warp");
    // The first held-out subject alone (the one docs/appearance-model.md describes), with the
    // predictor the shipped model's targets draw (Generic: Personal is worse on this data, 1.19
    // for this subject).
    let s = smile(&m, &london, &prov.held_out[0]);
    let (g, d) = l1(&s, &s.generic);
    assert!(g < d, "{}: Generic RAE {}", prov.held_out[0], g / d);
}

#[test]
fn fat_target_uses_the_shipped_model_unless_model_none() {
    let dir = tempfile::tempdir().unwrap();
    let (img, pts) = (samples().join("target.png"), samples().join("target.pts"));
    let run = |extra: &[&str], out: &Path| {
        let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_fat"));
        c.args(["target", "--image"])
            .arg(&img)
            .arg("--landmarks")
            .arg(&pts)
            .arg("-o")
            .arg(out)
            .args(extra);
        let o = run_ok(c);
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let out = dir.path().join("default.fatt");
    let msg = run(&[], &out);
    let rank = shipped().personal.rank;
    assert!(
        msg.contains(&format!(
            "appearance model: Generic (rank {rank}, shipped London model; its Personal predictor \
             is in the file too: --method personal)"
        )),
        "{msg}"
    );
    let t = Target::load(&out).unwrap();
    assert_eq!(t.default_kind(), fat::builtin::model::PREFERRED);
    assert_eq!(t.predictor(ModelKind::Personal).unwrap().k, rank);
    assert!(t.predictor(ModelKind::Generic).is_some());
    assert!(t.predictor(ModelKind::Direct).unwrap().is_zero());

    let out = dir.path().join("none.fatt");
    let msg = run(&["--model", "none"], &out);
    assert!(
        msg.contains("appearance model: Direct (--model none)"),
        "{msg}"
    );
    let t = Target::load(&out).unwrap();
    assert_eq!(t.default_kind(), ModelKind::Direct);
    assert_eq!(t.predictors.len(), 1);

    // A user's model file, named in the message.
    let user = dir.path().join("user.fatm");
    shipped().save(&user).unwrap();
    eprintln!(
        "sizes: shipped (compact) {} bytes, the same model as fat train writes it {} bytes, \
         a target personalized with it {} bytes, a direct-warp target {} bytes",
        fat::builtin::model::size(),
        std::fs::metadata(&user).unwrap().len(),
        std::fs::metadata(dir.path().join("default.fatt"))
            .unwrap()
            .len(),
        std::fs::metadata(dir.path().join("none.fatt"))
            .unwrap()
            .len()
    );
    let out = dir.path().join("user.fatt");
    let msg = run(&["--model", user.to_str().unwrap()], &out);
    assert!(
        msg.contains(&format!(
            "appearance model: Personal (rank {rank}, model {})",
            user.display()
        )),
        "{msg}"
    );
}

/// A model of rank 0, or with an all-zero regression, is refused on load (typed error, a message
/// saying what is wrong and what to do), by the library and by `fat target --model`.
#[test]
fn rank_0_and_zero_models_are_refused() {
    let m = shipped();
    let (d, v) = (m.personal.t_b.nrows(), m.personal.t_a.nrows());
    let mut rank0 = m.clone();
    rank0.personal = PersonalModel {
        t_b: DMatrix::zeros(d, 0),
        t_a: DMatrix::zeros(v, 0),
        rank: 0,
    };
    rank0.generic = LowRank {
        b: DMatrix::zeros(d, 0),
        a: DMatrix::zeros(v, 0),
    };
    let err = Model::from_bytes(&rank0.to_bytes().unwrap(), Path::new("r.fatm")).unwrap_err();
    assert!(
        matches!(
            err,
            ModelError::Degenerate {
                source: RegressionError::Rank0 { .. },
                ..
            }
        ),
        "{err}"
    );
    let mut zero = m.clone();
    zero.personal.t_b.fill(0.0);
    let err = Model::from_bytes(&zero.to_bytes().unwrap(), Path::new("z.fatm")).unwrap_err();
    assert!(
        matches!(
            err,
            ModelError::Degenerate {
                source: RegressionError::Zero { .. },
                ..
            }
        ),
        "{err}"
    );

    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("rank0.fatm");
    std::fs::write(&bad, rank0.to_bytes().unwrap()).unwrap();
    let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_fat"));
    c.args(["target", "--image"])
        .arg(samples().join("target.png"))
        .arg("--landmarks")
        .arg(samples().join("target.pts"))
        .arg("-o")
        .arg(dir.path().join("t.fatt"))
        .arg("--model")
        .arg(&bad);
    let msg = run_err(c);
    assert!(msg.contains("has rank 0"), "{msg}");
    assert!(
        msg.contains("fat train") && msg.contains("--model none"),
        "{msg}"
    );
    assert!(!dir.path().join("t.fatt").exists());
}

/// A target whose Personal predictor would predict nothing is refused when it is built (the
/// kernels all underflow) and when it is loaded (rank 0, or all zeros, under the name Personal).
#[test]
fn rank_0_and_zero_predictors_are_refused_in_targets() {
    let photo = image::open(samples().join("target.png")).unwrap().to_rgb8();
    let points = read_shape(&samples().join("target.pts")).unwrap();
    let mut m = shipped();
    // Kernel values that all underflow: a shape kernel of width 1e-9 around far-away centres.
    m.shape_kernel.sigma = 1e-9;
    for c in &mut m.shape_kernel.centers {
        c.iter_mut().for_each(|x| *x += 10.0);
    }
    let err = m.target("t", &photo, &points).unwrap_err();
    assert!(
        matches!(
            err,
            TargetError::ZeroPredictor {
                kind: ModelKind::Personal,
                ..
            }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("--model none"), "{err}");

    let good = shipped().target("t", &photo, &points).unwrap();
    for zero_rank in [true, false] {
        let mut t = good.clone();
        assert_eq!(t.predictors[0].0, ModelKind::Personal);
        let p = &mut t.predictors[0].1;
        if zero_rank {
            *p = fat::appearance::Predictor::zero(p.d, p.v);
        } else {
            p.b.fill(0.0);
        }
        let bytes = t.to_bytes().unwrap();
        let err = Target::from_bytes(&bytes, Path::new("z.fatt")).unwrap_err();
        assert!(
            matches!(
                err,
                TargetError::Degenerate {
                    kind: ModelKind::Personal,
                    ..
                }
            ),
            "{err}"
        );
        let msg = err.to_string();
        assert!(
            msg.contains(if zero_rank {
                "has rank 0"
            } else {
                "is all zeros"
            }),
            "{msg}"
        );
    }
}
