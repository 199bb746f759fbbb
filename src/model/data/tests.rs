//! Tests of the dataset reader: both layouts read back, the deltas, the skips with their reasons,
//! the errors, the luminance, and (when present) the London set. Apart from the code they test, so
//! that each file of `data` holds one concern.

use super::normalize::luminance;
use super::scan::name_of;
use super::*;
use crate::synth::dataset::{write_ck_dataset_with, CkSpec};
use crate::synth::{landmarks66, render, Expression, Identity, Pose};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn tiny_ck(dir: &Path, colour_fraction: f64) {
    let spec = CkSpec {
        subjects: 3,
        seed: 7,
        width: 320,
        height: 245,
        sequences: (2, 2),
        frames: (4, 4),
        colour_fraction,
    };
    let w = write_ck_dataset_with(dir, &spec, false).expect("write tiny CK+ set");
    assert_eq!((w.subjects, w.sequences, w.images), (3, 6, 24));
}

fn rms(a: &[f64], b: &[f64]) -> f64 {
    let ss: f64 = a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum();
    (ss / (a.len() / 2).max(1) as f64).sqrt()
}

fn mean_abs(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| f64::from((x - y).abs()))
        .sum::<f64>()
        / a.len().max(1) as f64
}

#[test]
fn ck_layout_round_trip() {
    let dir = tempfile::tempdir().expect("tempdir");
    tiny_ck(dir.path(), 0.5);
    // The set mixes grey and colour PNGs, as CK+ does.
    let kinds: Vec<bool> = ["S001", "S002", "S003"]
        .iter()
        .map(|s| {
            let p = dir
                .path()
                .join(format!("cohn-kanade-images/{s}/001/{s}_001_00000001.png"));
            image::open(&p).expect("png").color().has_color()
        })
        .collect();
    assert!(kinds.contains(&true) && kinds.contains(&false), "{kinds:?}");

    let ds = load(dir.path(), 64, false).expect("load");
    let s = &ds.summary;
    assert_eq!((s.subjects, s.sequences, s.images), (3, 6, 24));
    assert!(s.skipped.is_empty(), "{:?}", s.skipped);
    let d = ds.template.d();
    assert!(d > 1000, "d = {d}");
    for sub in &ds.subjects {
        assert_eq!(sub.neutrals.len(), 2);
        assert_eq!(sub.samples.len(), 6);
        assert_eq!(sub.labels, ["001", "001", "001", "002", "002", "002"]);
        for n in &sub.neutrals {
            assert!(
                name_of(&n.image).ends_with("_00000001.png"),
                "{:?}",
                n.image
            );
        }
        for smp in sub.samples.iter().chain(&sub.neutrals) {
            assert_eq!(smp.shape.len(), 132);
            assert_eq!(smp.appearance.len(), d);
            assert!(smp.appearance.iter().all(|v| (0.0..=255.0).contains(v)));
        }
        // The two first frames show the same face at different poses: after the alignment the
        // shapes agree to the precision of the files (8 significant digits), the appearances to
        // the resampling error.
        let (a, b) = (&sub.neutrals[0], &sub.neutrals[1]);
        assert!(
            rms(&a.shape, &b.shape) < 1e-3,
            "{}",
            rms(&a.shape, &b.shape)
        );
        let same = mean_abs(&a.appearance, &b.appearance);
        assert!(same < 3.0, "neutral vs neutral: {same} grey levels");
        // The neutral is their mean.
        for k in 0..132 {
            assert!((sub.neutral_shape[k] - 0.5 * (a.shape[k] + b.shape[k])).abs() < 1e-9);
        }
        // Along a sequence (one pose, so no resampling differences) the change from its first
        // frame grows with the onset.
        for (j, first) in sub.neutrals.iter().enumerate() {
            let e: Vec<f64> = (0..3)
                .map(|k| mean_abs(&sub.samples[3 * j + k].appearance, &first.appearance))
                .collect();
            assert!(
                e[0] < e[1] && e[1] < e[2] && e[2] > 0.1,
                "{} seq {j}: {e:?}",
                sub.id
            );
        }
    }
    // Shapes are in the template's frame: their mean is the template shape.
    let mut mean = vec![0.0; 132];
    for sub in &ds.subjects {
        for (m, v) in mean.iter_mut().zip(&sub.neutral_shape) {
            *m += v / ds.subjects.len() as f64;
        }
    }
    let t = flatten(&ds.template.shape);
    // (Procrustes alignment shrinks the mean slightly; 0.2 px is 0.3% of the face.)
    assert!(rms(&mean, &t) < 0.2, "rms {} px", rms(&mean, &t));
    // ... and the face is about 64 px across.
    let bb = crate::geometry::BBox::of(&unflatten(&mean)).expect("box");
    assert!((bb.width().max(bb.height()) - 64.0).abs() < 1.0);
}

#[test]
fn deltas_are_relative_to_the_neutral() {
    let dir = tempfile::tempdir().expect("tempdir");
    tiny_ck(dir.path(), 0.0);
    let ds = load(&dir.path().join("cohn-kanade-images"), 48, false).expect("load");
    let sub = &ds.subjects[0];
    let (x, y) = subject_deltas(sub);
    assert_eq!(x.shape(), (132, 6));
    assert_eq!(y.shape(), (ds.template.d(), 6));
    for c in 0..6 {
        for r in [0, 61, 131] {
            assert_eq!(x[(r, c)], sub.samples[c].shape[r] - sub.neutral_shape[r]);
        }
    }
    // The neutral frames' own deltas: zero for a single neutral, summing to zero for two.
    let mut own = sub.clone();
    own.samples = own.neutrals.clone();
    let (xn, yn) = subject_deltas(&own);
    let row_sums_x = xn.column_sum();
    let row_sums_y = yn.column_sum();
    assert!(row_sums_x.amax() < 1e-9, "{}", row_sums_x.amax());
    assert!(row_sums_y.amax() < 1e-3, "{}", row_sums_y.amax());
    own.neutral_shape = own.neutrals[0].shape.clone();
    own.neutral_appearance = own.neutrals[0].appearance.clone();
    own.samples.truncate(1);
    let (x1, y1) = subject_deltas(&own);
    assert_eq!((x1.amax(), y1.amax()), (0.0, 0.0));
}

fn face_photo(dir: &Path, name: &str, id: &Identity, ex: &Expression) -> Vec<Point> {
    let pose = Pose::framing(160, 150);
    render(id, ex, &pose, 160, 150)
        .save(dir.join(name))
        .expect("save photo");
    landmarks66(id, ex, &pose)
}

#[test]
fn manifest_skips_with_reasons() {
    let dir = tempfile::tempdir().expect("tempdir");
    let p = dir.path();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let smile = Expression {
        smile: 1.0,
        ..Default::default()
    };
    for s in ["a", "b", "c"] {
        let id = Identity::random(&mut rng);
        for (e, ex) in [("neutral", Expression::default()), ("smile", smile)] {
            let pts = face_photo(p, &format!("{s}_{e}.jpg"), &id, &ex);
            crate::landmarks::write_pts(&p.join(format!("{s}_{e}.pts")), &pts).expect("pts");
        }
    }
    // A landmark file with 10 points.
    let ten: String = (0..10).map(|i| format!("{i} {i}\n")).collect();
    std::fs::write(
        p.join("bad.pts"),
        format!("version: 1\nn_points: 10\n{{\n{ten}}}\n"),
    )
    .expect("write");
    let manifest = "subject,expression,image,landmarks,age\n\
                    a,neutral,a_neutral.jpg,a_neutral.pts,30\n\
                    a,smile,a_smile.jpg,a_smile.pts,30\n\
                    a,frown,a_frown.jpg,a_smile.pts,30\n\
                    \n\
                    b,neutral,b_neutral.jpg,b_neutral.pts,41\n\
                    b,smile,b_smile.jpg,bad.pts,41\n\
                    b,smile,\"b_smile.jpg\",b_smile.pts,41\n\
                    c,smile,c_smile.jpg,c_smile.pts,52\n";
    std::fs::write(p.join("manifest.csv"), manifest).expect("write manifest");
    let ds = load(p, 48, false).expect("load");
    let s = &ds.summary;
    assert_eq!((s.subjects, s.sequences, s.images), (2, 4, 4));
    assert_eq!(ds.subjects[0].id, "a");
    assert_eq!(ds.subjects[1].labels, ["smile"]);
    let reasons: Vec<String> = s
        .skipped
        .iter()
        .map(|(f, why)| format!("{} | {why}", name_of(f)))
        .collect();
    assert_eq!(reasons.len(), 3, "{reasons:#?}");
    assert!(reasons[0].starts_with("a_frown.jpg") && reasons[0].contains("line 4"));
    assert!(reasons[0].contains("not found"), "{}", reasons[0]);
    assert!(reasons[1].starts_with("b_smile.jpg") && reasons[1].contains("n_points 10"));
    assert!(reasons[2].starts_with("c_smile.jpg") && reasons[2].contains("no neutral"));
    // Given as the .csv path itself, the same set.
    let again = load(&p.join("manifest.csv"), 48, false).expect("load csv");
    assert_eq!(again.summary.images, 4);

    // A malformed manifest is an error naming the line.
    std::fs::write(
        p.join("broken.csv"),
        "subject,expression,image,landmarks\na,neutral,a_neutral.jpg\n",
    )
    .expect("write");
    let e = load(&p.join("broken.csv"), 48, false).err().expect("error");
    assert!(matches!(e, DataError::Manifest { line: 2, .. }), "{e}");
    std::fs::write(p.join("nocol.csv"), "subject,image,landmarks\n").expect("write");
    let e = load(&p.join("nocol.csv"), 48, false).err().expect("error");
    assert!(
        e.to_string().contains("line 1: no column 'expression'"),
        "{e}"
    );
    std::fs::write(
        p.join("frames.csv"),
        "subject,expression,image,landmarks,frame\na,neutral,a_neutral.jpg,a_neutral.pts,x\n",
    )
    .expect("write");
    let e = load(&p.join("frames.csv"), 48, false).err().expect("error");
    assert!(e.to_string().contains("line 2: frame 'x'"), "{e}");
}

#[test]
fn unreadable_sets_are_errors() {
    let dir = tempfile::tempdir().expect("tempdir");
    let e = load(&dir.path().join("nope"), 48, false)
        .err()
        .expect("error");
    assert!(matches!(e, DataError::Missing { .. }), "{e}");
    let e = load(dir.path(), 48, false).err().expect("error");
    assert!(matches!(e, DataError::Layout { .. }), "{e}");
    std::fs::create_dir_all(dir.path().join("cohn-kanade-images/S001/001")).expect("mkdir");
    std::fs::create_dir_all(dir.path().join("Landmarks")).expect("mkdir");
    let e = load(dir.path(), 48, false).err().expect("error");
    assert!(matches!(e, DataError::NoImages { .. }), "{e}");
    // Images whose landmark files are all missing: skipped, and then no subject is left.
    let img = image::GrayImage::new(8, 8);
    img.save(
        dir.path()
            .join("cohn-kanade-images/S001/001/S001_001_00000001.png"),
    )
    .expect("png");
    let e = load(dir.path(), 48, false).err().expect("error");
    assert!(
        matches!(e, DataError::NoSubjects { .. }) && e.to_string().contains("no landmark file"),
        "{e}"
    );
}

#[test]
fn colour_is_bt601_luminance() {
    let img = image::RgbImage::from_fn(3, 1, |x, _| match x {
        0 => image::Rgb([255, 0, 0]),
        1 => image::Rgb([0, 255, 0]),
        _ => image::Rgb([0, 0, 255]),
    });
    let g = luminance(image::DynamicImage::ImageRgb8(img));
    let want = [0.299 * 255.0, 0.587 * 255.0, 0.114 * 255.0];
    for (v, w) in g.data.iter().zip(want) {
        assert!((f64::from(*v) - w).abs() < 1e-3);
    }
    let g16 = luminance(image::DynamicImage::ImageLuma16(
        image::ImageBuffer::from_raw(1, 1, vec![65535u16]).expect("buffer"),
    ));
    assert_eq!(g16.data, [255.0]);
}

fn london(test: &str) -> Option<PathBuf> {
    crate::test_env::shared_data(test, "london/manifest.csv")
        .and_then(|p| p.parent().map(Path::to_path_buf))
}

#[test]
fn london_manifest() {
    let Some(p) = london("london_manifest") else {
        return;
    };
    let t0 = std::time::Instant::now();
    let ds = load(&p, 100, false).expect("load London");
    let secs = t0.elapsed().as_secs_f64();
    eprintln!(
        "London: {} subjects, {} images, d = {} ({}x{} template), {:.2} s, skipped {:?}",
        ds.summary.subjects,
        ds.summary.images,
        ds.template.d(),
        ds.template.width,
        ds.template.height,
        secs,
        ds.summary.skipped
    );
    assert_eq!(ds.summary.subjects, 102);
    assert_eq!(ds.summary.images, 204);
    for s in &ds.subjects {
        assert_eq!(s.samples.len(), 1, "subject {}", s.id);
        assert_eq!(s.labels, ["smile"]);
        let m = s
            .neutral_appearance
            .iter()
            .map(|&v| f64::from(v))
            .sum::<f64>()
            / s.neutral_appearance.len() as f64;
        // A face, not a black or blown-out frame.
        assert!((30.0..230.0).contains(&m), "subject {}: mean {m}", s.id);
    }
}
