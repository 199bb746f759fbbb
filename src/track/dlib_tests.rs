//! fat's reader of dlib's shape predictor format against dlib's own: on the real 68-point model, on
//! small predictors written here by an independent encoder of the format, and on broken files.

use super::*;
use crate::detect::dlib::embedded_detector_is_dlibs;

/// dlib's packed integer: a control byte (0x80 negative, low bits the byte count), then the
/// magnitude's bytes, least significant first (dlib/serialize.h, `pack_int`).
fn int(out: &mut Vec<u8>, v: i64) {
    let mut m = v.unsigned_abs();
    let mut bytes = Vec::new();
    loop {
        bytes.push((m & 0xff) as u8);
        m >>= 8;
        if m == 0 {
            break;
        }
    }
    out.push(bytes.len() as u8 | if v < 0 { 0x80 } else { 0 });
    out.extend(bytes);
}

/// A float as dlib writes it: an integer mantissa and a power of two, here `v = m * 2^e` with `e`
/// chosen so that `m` is whole (the values used are exact in a few bits).
fn float(out: &mut Vec<u8>, v: f32) {
    let mut e = 0i64;
    while (v as f64 * 2f64.powi(-e as i32)).fract() != 0.0 {
        e -= 1;
    }
    int(out, (v as f64 * 2f64.powi(-e as i32)) as i64);
    int(out, e);
}

fn column(out: &mut Vec<u8>, values: &[f32]) {
    // dlib's newer format: negated rows and columns.
    int(out, -(values.len() as i64));
    int(out, -1);
    for &v in values {
        float(out, v);
    }
}

/// A 68-point predictor of `cascades` cascades of two depth-1 trees over three feature pixels; its
/// first split reads feature pixel `idx`.
fn predictor(cascades: usize, idx: i64) -> Vec<u8> {
    let shape: Vec<f32> = (0..136).map(|i| (i % 17) as f32 / 16.0).collect();
    let leaf = |k: f32| -> Vec<f32> {
        (0..136)
            .map(|i| k * ((i % 5) as f32 - 2.0) / 64.0)
            .collect()
    };
    let mut out = Vec::new();
    int(&mut out, 1);
    column(&mut out, &shape);
    int(&mut out, cascades as i64);
    for c in 0..cascades {
        int(&mut out, 2);
        for t in 0..2 {
            int(&mut out, 1);
            int(&mut out, if c == 0 && t == 0 { idx } else { 1 });
            int(&mut out, 2);
            float(&mut out, -0.375 + t as f32);
            int(&mut out, 2);
            column(&mut out, &leaf(1.0 + c as f32));
            column(&mut out, &leaf(-3.5));
        }
    }
    int(&mut out, cascades as i64);
    for _ in 0..cascades {
        int(&mut out, 3);
        for a in [0, 33, 67] {
            int(&mut out, a);
        }
    }
    int(&mut out, cascades as i64);
    for _ in 0..cascades {
        int(&mut out, 3);
        for (x, y) in [(0.25, -0.5), (0.0, 0.125), (-1.75, 3.0)] {
            float(&mut out, x);
            float(&mut out, y);
        }
    }
    out
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

#[test]
fn both_readers_read_a_predictor_written_by_an_independent_encoder() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "small.dat", &predictor(3, 0));
    let fast = ShapeModel::load_with(&p, false).unwrap();
    let dlib = ShapeModel::load_with(&p, true).unwrap();
    assert!(fast.same_as(&dlib));
    // The mean shape is the encoded one.
    assert_eq!(fast.mean_shape()[1], [2.0 / 16.0, 3.0 / 16.0]);
    assert_eq!(fast.mean_shape(), dlib.mean_shape());
    // One value changed (a split's threshold): no longer the same.
    let other = write(dir.path(), "other.dat", &predictor(3, 2));
    assert!(!ShapeModel::load_with(&other, false).unwrap().same_as(&dlib));
}

#[test]
fn a_broken_predictor_is_an_error_not_a_crash() {
    let dir = tempfile::tempdir().unwrap();
    let good = predictor(2, 0);
    // A split that reads a feature pixel its cascade lacks: dlib would read past its buffer.
    let past = write(dir.path(), "past.dat", &predictor(2, 3));
    for dlib_reader in [false, true] {
        let e = ShapeModel::load_with(&past, dlib_reader)
            .unwrap_err()
            .to_string();
        assert!(e.contains("feature pixels"), "{e}");
    }
    // Cut short anywhere, and an empty file.
    for cut in [0, 1, 5, good.len() / 3, good.len() - 1] {
        let p = write(dir.path(), "cut.dat", &good[..cut]);
        let e = ShapeModel::load_with(&p, false).unwrap_err().to_string();
        assert!(e.contains("shape predictor"), "cut at {cut}: {e}");
    }
    // A size far past the end is refused before anything is allocated (dlib's reader, tried next,
    // refuses a size past what a vector can hold).
    let mut huge = Vec::new();
    int(&mut huge, 1);
    column(&mut huge, &[0.5; 136]);
    int(&mut huge, 1 << 62);
    let p = write(dir.path(), "huge.dat", &huge);
    assert!(ShapeModel::load_with(&p, false).is_err());
    // Another version.
    let mut v2 = good.clone();
    v2[1] = 2;
    let p = write(dir.path(), "v2.dat", &v2);
    let e = ShapeModel::load_with(&p, false).unwrap_err().to_string();
    assert!(e.contains("version 2"), "{e}");
}

#[test]
fn fats_reader_reads_the_real_model_as_dlib_does() {
    let path = crate::track::default_model_path();
    if !path.is_file() {
        crate::test_env::skip(&format!(
            "skipped: the dlib model {} is absent (apt-get install libdlib-data)",
            path.display()
        ));
        return;
    }
    let fast = ShapeModel::load_with(&path, false).unwrap();
    let dlib = ShapeModel::load_with(&path, true).unwrap();
    assert!(
        fast.same_as(&dlib),
        "the two readers disagree on {}",
        path.display()
    );
    // And so they fit alike: the sample photo's face, from a rough rectangle.
    let photo = image::open(concat!(env!("CARGO_MANIFEST_DIR"), "/samples/target.png"))
        .unwrap()
        .to_luma8();
    let (w, h) = (photo.width() as usize, photo.height() as usize);
    let gray = Gray::new(photo.as_raw(), w, h, w).unwrap();
    let rect = BBox {
        x0: w as f64 * 0.2,
        y0: h as f64 * 0.2,
        x1: w as f64 * 0.8,
        y1: h as f64 * 0.8,
    };
    assert_eq!(
        fast.fit(gray, &rect).unwrap(),
        dlib.fit(gray, &rect).unwrap()
    );
}

#[test]
fn the_embedded_face_detector_is_dlibs() {
    // Built by build.rs; `None` means each process decompresses dlib's copy, slower but correct.
    assert_eq!(embedded_detector_is_dlibs(), Some(true));
}
