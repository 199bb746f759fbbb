//! Speed of the built-in landmark tracker (issue 5): per-frame tracking cost at 720p (with the
//! periodic searches amortized, and without them), the cost of one search of the downscaled frame,
//! of one crop check, of one shape-predictor fit, and of a search of the full-resolution frame (why
//! the tracker never does that).
//!
//! On a real 720p frame of `../shared/data/obama/s01.mp4` when present, else on the bundled synthetic
//! clip's first frame placed in a 1280x720 frame. Skipped, with a message, without the dlib model.
//!
//! `cargo bench --features bench --bench tracker`.

use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion};

use fat::raster::Gray;
use fat::track::{default_model_path, Tracker, TrackerConfig};

/// A 1280x720 luma plane with a face in it, and where it came from.
fn frame() -> (Vec<u8>, usize, usize, &'static str) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let real = root.join("../shared/data/obama/s01.mp4");
    if real.is_file() {
        let mut dec = fat::video::Decoder::open(&real.to_string_lossy(), None).unwrap();
        let f = dec.next_frame(None).unwrap().unwrap();
        return (
            f.image.y,
            f.image.width,
            f.image.height,
            "obama s01 frame 1",
        );
    }
    let sample = root.join("samples/clip.mp4");
    let mut dec = fat::video::Decoder::open(&sample.to_string_lossy(), None).unwrap();
    let f = dec.next_frame(None).unwrap().unwrap();
    let (w, h) = (1280usize, 720usize);
    let mut y = vec![128u8; w * h];
    let (sw, sh) = (f.image.width.min(w), f.image.height.min(h));
    let (x0, y0) = ((w - sw) / 2, (h - sh) / 2);
    for r in 0..sh {
        y[(y0 + r) * w + x0..(y0 + r) * w + x0 + sw]
            .copy_from_slice(&f.image.y[r * f.image.width..r * f.image.width + sw]);
    }
    (y, w, h, "synthetic sample face in a 1280x720 frame")
}

fn bench(c: &mut Criterion) {
    if !default_model_path().is_file() {
        eprintln!(
            "skipping the tracker benches: the dlib model {} is absent (apt-get install libdlib-data)",
            default_model_path().display()
        );
        return;
    }
    let (luma, w, h, what) = frame();
    eprintln!("tracker benches on {what} ({w}x{h})");
    let mut g = c.benchmark_group("tracker");

    let mut tracker = Tracker::new(TrackerConfig::default()).unwrap();
    let first = tracker.track(&luma, w, h, 0.0);
    let rect = first.face_box.expect("a face in the bench frame");
    assert!(first.points68.is_some(), "the bench frame's face is found");
    let mut t = 0.0;
    g.bench_function("track_720p", |b| {
        b.iter(|| {
            t += 1.0 / 30.0;
            tracker.track(&luma, w, h, t)
        })
    });
    let mut no_search = Tracker::new(TrackerConfig {
        redetect_every: 0,
        ..TrackerConfig::default()
    })
    .unwrap();
    no_search.track(&luma, w, h, 0.0);
    g.bench_function("track_720p_between_searches", |b| {
        b.iter(|| {
            t += 1.0 / 30.0;
            no_search.track(&luma, w, h, t)
        })
    });
    g.bench_function("search_720p_at_detect_size", |b| {
        b.iter(|| tracker.bench_search(&luma, w, h))
    });
    g.bench_function("check_crop", |b| {
        b.iter(|| tracker.bench_check(&luma, w, h, &rect))
    });
    let model = tracker.bench_model().clone();
    let img = Gray::new(&luma, w, h, w).unwrap();
    g.bench_function("shape_predictor_fit", |b| {
        b.iter(|| model.fit(img, &rect).unwrap())
    });
    g.sample_size(10);
    let mut full = Tracker::new(TrackerConfig {
        detect_size: w.max(h) as u32,
        ..TrackerConfig::default()
    })
    .unwrap();
    g.bench_function("search_720p_full_resolution", |b| {
        b.iter(|| full.bench_search(&luma, w, h))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
