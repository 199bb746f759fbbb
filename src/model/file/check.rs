//! The consistency checks of a model file's contents, run on the parsed header and matrices before
//! anything is built from them. The framing (magic, version, CRC) only says that the bytes are the
//! ones written; these say that the template, the kernels and the regressions fit together, so that
//! a file written by a buggy or foreign tool is refused on load with what disagrees, instead of
//! personalizing every target into a silent direct warp (or worse) later.

use nalgebra::DMatrix;

use super::Header;
use crate::appearance::Template;
use crate::model::kernel::appearance_feature;
use crate::N_POINTS;

/// The six matrices of a model file, in file order, as errors name them.
pub(super) const MATRICES: [&str; 6] = [
    "the shape kernel's centres",
    "the appearance kernel's centres",
    "Personal's T_B",
    "Personal's T_A",
    "the generic model's B",
    "the generic model's A",
];

/// The template sizes a model may have (the same as a target's, which inherits it).
const TEMPLATE_SIZES: std::ops::RangeInclusive<usize> = 16..=1024;

/// Checks that the header and the matrices (in [`MATRICES`] order) agree: a template of 66 finite
/// points and a mesh that builds it, one kernel centre per training subject with the length of the
/// features the template gives, and T_B, T_A, B, A of the sizes that the template's pixels, the 132
/// shape values, the rank and the number of subjects imply.
pub(super) fn contents(h: &Header, mats: &[DMatrix<f64>]) -> Result<(), String> {
    let [sc, ac, t_b, t_a, b, a] = mats else {
        return Err(format!("{} matrices, expected 6", mats.len()));
    };
    if h.template_shape.len() != N_POINTS {
        return Err(format!(
            "the template shape has {} points, expected {N_POINTS}",
            h.template_shape.len()
        ));
    }
    h.mesh.check(N_POINTS).map_err(|e| e.to_string())?;
    if !TEMPLATE_SIZES.contains(&h.template_size) {
        return Err(format!(
            "template size {} px, expected {}..={}",
            h.template_size,
            TEMPLATE_SIZES.start(),
            TEMPLATE_SIZES.end()
        ));
    }
    let template = Template::new(&h.template_shape, &h.mesh, h.template_size)
        .map_err(|e| format!("the template cannot be built: {e}"))?;
    let d = template.d();
    let v = 2 * N_POINTS;
    let fa = appearance_feature(&vec![0.0; d], template.width, &template.pixels).len();

    let p = sc.nrows();
    if p == 0 {
        return Err("no kernel centres (a model is trained on subjects)".into());
    }
    if h.info.subjects != p {
        return Err(format!(
            "the training info says {} subjects but the kernels have {p} centres",
            h.info.subjects
        ));
    }
    for (name, sigma) in [("shape", h.shape_sigma), ("appearance", h.appearance_sigma)] {
        if !(sigma >= 0.0 || sigma == -1.0) {
            return Err(format!(
                "the {name} kernel's bandwidth is {sigma}, expected >= 0 or -1 (off)"
            ));
        }
    }
    let rank = h.info.rank;
    let kp = rank
        .checked_mul(p)
        .ok_or_else(|| format!("rank {rank} × {p} subjects overflows"))?;
    let k_generic = b.ncols();
    let pixels = format!("the template's {d} pixels");
    let values = format!("{v} shape values");
    let rank_subjects = format!("rank {rank} × {p} subjects");
    let expected = [
        (sc, p, v, "subjects", values.as_str()),
        (ac, p, fa, "subjects", "the template's appearance features"),
        (t_b, d, kp, pixels.as_str(), rank_subjects.as_str()),
        (t_a, v, kp, values.as_str(), rank_subjects.as_str()),
        (b, d, k_generic, pixels.as_str(), "the generic rank"),
        (a, v, k_generic, values.as_str(), "the generic rank"),
    ];
    for ((m, rows, cols, why_rows, why_cols), name) in expected.into_iter().zip(MATRICES) {
        if m.shape() != (rows, cols) {
            return Err(format!(
                "{name}: {}x{}, expected {rows}x{cols} ({why_rows} × {why_cols})",
                m.nrows(),
                m.ncols()
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
pub(super) mod tests {
    //! Each test writes an inconsistent model with the format's own writer (so the framing and its
    //! checksum are right and only these checks can catch it) and asserts the message.

    use std::path::Path;

    use nalgebra::DMatrix;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use crate::appearance::Template;
    use crate::geometry::Mesh;
    use crate::model::file::{Model, ModelError, TrainingInfo};
    use crate::model::kernel::{appearance_feature, GaussianKernel};
    use crate::model::regress::{LowRank, PersonalModel};

    fn random(rng: &mut ChaCha8Rng, r: usize, c: usize) -> DMatrix<f64> {
        DMatrix::from_fn(r, c, |_, _| rng.gen_range(-1.0..1.0))
    }

    /// A small consistent model: 3 subjects, rank 2, a 32 px template.
    pub(crate) fn sample() -> Model {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let shape = crate::geometry::reference::neutral_66();
        let mesh = Mesh::from_shape(&shape).unwrap();
        let t = Template::new(&shape, &mesh, 32).unwrap();
        let (d, v, p, k) = (t.d(), 132, 3, 2);
        let fa = appearance_feature(&vec![0.0; d], t.width, &t.pixels).len();
        let rows = |m: DMatrix<f64>| -> Vec<Vec<f64>> {
            m.row_iter().map(|r| r.iter().copied().collect()).collect()
        };
        Model {
            template_shape: shape,
            template_size: 32,
            mesh,
            shape_kernel: GaussianKernel {
                centers: rows(random(&mut rng, p, v)),
                sigma: 2.0,
            },
            appearance_kernel: GaussianKernel {
                centers: rows(random(&mut rng, p, fa)),
                sigma: f64::INFINITY,
            },
            personal: PersonalModel {
                t_b: random(&mut rng, d, k * p),
                t_a: random(&mut rng, v, k * p),
                rank: k,
            },
            generic: LowRank {
                b: random(&mut rng, d, k),
                a: random(&mut rng, v, k),
            },
            info: TrainingInfo {
                dataset: "test".into(),
                subjects: p,
                images: 9,
                rank: k,
                ridge: 1.0,
                personal_ridge: 0.5,
                shape_bandwidth: 1.0,
                appearance_bandwidth: f64::INFINITY,
                iterations: 3,
            },
        }
    }

    fn refused(m: &Model) -> String {
        let bytes = m.to_bytes().expect("the writer does not check");
        let err = Model::from_bytes(&bytes, Path::new("bad.fatm")).unwrap_err();
        assert!(
            matches!(err, ModelError::Invalid { .. }),
            "not a consistency error: {err}"
        );
        let msg = err.to_string();
        assert!(msg.starts_with("model bad.fatm: "), "{msg}");
        msg
    }

    #[test]
    fn the_sample_round_trips_and_personalizes() {
        let m = sample();
        let back = Model::from_bytes(&m.to_bytes().unwrap(), Path::new("good.fatm")).unwrap();
        assert_eq!(back.personal.t_b.shape(), m.personal.t_b.shape());
        assert_eq!(back.info, m.info);
        assert!(back.appearance_kernel.sigma.is_infinite());
        // f32 storage: within 1e-7 relative of the f64 values.
        assert!((&back.generic.b - &m.generic.b).amax() < 1e-6);
        let t = back.template().unwrap();
        let luma = crate::appearance::GrayF32 {
            width: t.width,
            height: t.height,
            data: (0..t.width * t.height).map(|i| (i % 251) as f32).collect(),
        };
        let (personal, generic) = back.personalize(&luma, &t.shape.clone()).unwrap();
        assert_eq!(
            (personal.b.shape(), personal.a.shape()),
            ((t.d(), 2), (132, 2))
        );
        assert_eq!(generic.rank(), 2);
    }

    #[test]
    fn generic_matrices_fit_the_template_and_each_other() {
        let mut m = sample();
        let d = m.generic.b.nrows();
        m.generic.b = DMatrix::zeros(200, 2);
        assert!(refused(&m).ends_with(&format!(
            "the generic model's B: 200x2, expected {d}x2 (the template's {d} pixels × the generic rank)"
        )));
        let mut m = sample();
        m.generic.a = DMatrix::zeros(136, 2);
        assert!(refused(&m).ends_with(
            "the generic model's A: 136x2, expected 132x2 (132 shape values × the generic rank)"
        ));
        let mut m = sample();
        m.generic.a = DMatrix::zeros(132, 3);
        assert!(refused(&m).contains("the generic model's A: 132x3, expected 132x2"));
    }

    #[test]
    fn personal_matrices_fit_the_template_rank_and_subjects() {
        let mut m = sample();
        let d = m.personal.t_b.nrows();
        m.personal.t_b = DMatrix::zeros(d + 1, 6);
        assert!(refused(&m).ends_with(&format!(
            "Personal's T_B: {}x6, expected {d}x6 (the template's {d} pixels × rank 2 × 3 subjects)",
            d + 1
        )));
        let mut m = sample();
        m.personal.t_a = DMatrix::zeros(132, 4);
        assert!(refused(&m).contains("Personal's T_A: 132x4, expected 132x6"));
        // A rank that the matrices do not have.
        let mut m = sample();
        m.personal.rank = 3;
        assert!(refused(&m).contains("Personal's T_B: "));
    }

    #[test]
    fn kernel_centres_fit_the_features_and_the_subjects() {
        let mut m = sample();
        for c in &mut m.shape_kernel.centers {
            c.extend([0.0; 4]);
        }
        assert!(refused(&m).ends_with(
            "the shape kernel's centres: 3x136, expected 3x132 (subjects × 132 shape values)"
        ));
        let mut m = sample();
        m.appearance_kernel.centers.pop();
        assert!(refused(&m).contains("the appearance kernel's centres: 2x"));
        let mut m = sample();
        for c in &mut m.appearance_kernel.centers {
            c.pop();
        }
        assert!(refused(&m).contains("(subjects × the template's appearance features)"));
        let mut m = sample();
        m.info.subjects = 5;
        assert!(refused(&m)
            .ends_with("the training info says 5 subjects but the kernels have 3 centres"));
        let mut m = sample();
        m.shape_kernel.centers.clear();
        m.appearance_kernel.centers.clear();
        m.info.subjects = 0;
        assert!(refused(&m).contains("no kernel centres"));
    }

    #[test]
    fn template_shape_mesh_and_size_build_a_template() {
        let mut m = sample();
        m.template_shape.extend([[0.0, 0.0]; 4]);
        assert!(refused(&m).ends_with("the template shape has 70 points, expected 66"));
        let mut m = sample();
        m.mesh.triangles[0][2] = 66;
        assert!(refused(&m).contains("refers to point 66, but there are 66"));
        let mut m = sample();
        m.template_size = 8;
        assert!(refused(&m).ends_with("template size 8 px, expected 16..=1024"));
        let mut m = sample();
        m.template_shape = vec![[1.0, 2.0]; 66];
        assert!(refused(&m).contains("the template cannot be built"));
        // A different (valid) size changes d: the matrices no longer fit.
        let mut m = sample();
        m.template_size = 40;
        assert!(refused(&m).contains("the appearance kernel's centres: 3x"));
    }

    #[test]
    fn values_and_bandwidths_are_valid() {
        let mut m = sample();
        m.personal.t_a[(5, 1)] = f64::NAN;
        assert!(refused(&m).ends_with("Personal's T_A holds NaN (not finite)"));
        let mut m = sample();
        m.shape_kernel.sigma = -3.0;
        // The writer maps every non-finite σ to -1 (off); a finite negative one is refused.
        let bytes = m.to_bytes().unwrap();
        let err = Model::from_bytes(&bytes, Path::new("s.fatm")).unwrap_err();
        assert!(
            err.to_string()
                .ends_with("the shape kernel's bandwidth is -3, expected >= 0 or -1 (off)"),
            "{err}"
        );
    }

    /// The writer records the rank the matrices have, so a model whose training clamped the rank it
    /// chose still reads back.
    #[test]
    fn the_rank_written_is_the_matrices_rank() {
        let mut m = sample();
        m.info.rank = 7;
        let back = Model::from_bytes(&m.to_bytes().unwrap(), Path::new("r.fatm")).unwrap();
        assert_eq!(back.info.rank, 2);
        assert_eq!(back.personal.rank, 2);
    }
}
