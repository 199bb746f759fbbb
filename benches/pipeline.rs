//! Speed (see docs/ARCHITECTURE.md, 'Speed'): the per-frame cost of shape transfer, appearance and
//! composite at 480p, 720p and 1080p, and the whole pipeline on synthetic 720p and 1080p clips
//! beside a plain decode + libx264 encode of the same clip with the same settings, in the same run.
//!
//! `cargo bench --features bench --bench pipeline`. Pin to 2 cores with `taskset -c 0,1` for the
//! figures of the README.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use rand::{Rng, SeedableRng};

use fat::animate::{predict_appearance, Animated, Animator};
use fat::appearance::template::GrayF32;
use fat::appearance::{Predictor, Template};
use fat::composite::{CompositeOptions, Compositor, FaceTexture, MouthSource};
use fat::frame::{ColorSpec, Yuv420};
use fat::landmarks::{to_paper66, write_openface_csv, LandmarkRow, LandmarkTrack};
use fat::pipeline::{DeidentifyConfig, LandmarkSource};
use fat::target::{ModelKind, Target};
use fat::video::{Encoder, EncoderSettings, Rational};
use fat::Point;

struct Clip {
    _dir: tempfile::TempDir,
    video: PathBuf,
    csv: PathBuf,
    frames: Vec<(Yuv420, Vec<Point>)>,
    target: Target,
}

/// A synthetic clip of `n` frames at `w`×`h`, its landmarks, and a target with a random rank-10 model
/// (so that the appearance stage does its full work).
fn make_clip(w: u32, h: u32, n: usize) -> Clip {
    let dir = tempfile::tempdir().unwrap();
    let video = dir.path().join("clip.mp4");
    let csv = dir.path().join("clip.csv");
    let spec = fat::synth::ClipSpec {
        width: w,
        height: h,
        frames: n,
        fps: 30.0,
        seed: 3,
    };
    let params = fat::video::VideoInfo::for_frames(
        w as usize,
        h as usize,
        Rational { num: 1, den: 30 },
        Some(Rational { num: 30, den: 1 }),
        ColorSpec::default(),
    );
    let mut enc = Encoder::create_for(
        &video.to_string_lossy(),
        &params,
        &EncoderSettings::default(),
    )
    .unwrap();
    let mut rows = Vec::new();
    let mut frames = Vec::new();
    for (i, (img, lm)) in fat::synth::clip(&spec).enumerate() {
        let yuv = Yuv420::from_rgb(&img, params.color);
        let p = to_paper66(&lm).unwrap();
        if frames.len() < 8 {
            frames.push((yuv.clone(), p.clone()));
        }
        enc.write(yuv, Some(i as i64), Vec::new()).unwrap();
        rows.push(LandmarkRow {
            frame: i as u64,
            timestamp: None,
            confidence: Some(1.0),
            success: true,
            points: p,
        });
    }
    enc.finish().unwrap();
    write_openface_csv(&csv, &rows).unwrap();
    let (photo, lm) = fat::synth::target_photo(99, 480, 560);
    let mut target = Target::from_photo("bench", &photo, &to_paper66(&lm).unwrap()).unwrap();
    let d = target.predictors[0].1.d;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let k = 10;
    let b = (0..d * k).map(|_| rng.gen_range(-0.01..0.01)).collect();
    let a = (0..132 * k).map(|_| rng.gen_range(-0.01..0.01)).collect();
    target
        .predictors
        .insert(0, (ModelKind::Personal, Predictor { d, v: 132, k, b, a }));
    Clip {
        _dir: dir,
        video,
        csv,
        frames,
        target,
    }
}

fn per_frame(c: &mut Criterion) {
    for (label, w, h) in [
        ("480p", 854u32, 480u32),
        ("720p", 1280, 720),
        ("1080p", 1920, 1080),
    ] {
        let clip = make_clip(w, h, 8);
        let t = &clip.target;
        let template = Template::new(&t.template_shape, &t.mesh, t.template_size).unwrap();
        let neutral = clip.frames[0].1.clone();
        let predictor = t.predictors[0].1.clone();
        let animator = Animator::new(&t.mesh, &t.neutral, &template, &neutral).unwrap();
        let mut animated = Animated::default();
        let src = clip.frames[3].1.clone();
        c.bench_function(&format!("shape_transfer/{label}"), |b| {
            b.iter(|| animator.shape(&src, &mut animated).unwrap())
        });
        let (mut s1, mut s2) = (Vec::new(), Vec::new());
        let mut delta = GrayF32 {
            width: 0,
            height: 0,
            data: Vec::new(),
        };
        c.bench_function(&format!("appearance/{label}"), |b| {
            b.iter(|| {
                predict_appearance(
                    &predictor, &animated, &template, &mut s1, &mut s2, &mut delta,
                )
                .unwrap()
            })
        });
        // Fill the inputs of the composite even when a filter skips the benches above.
        animator.shape(&src, &mut animated).unwrap();
        assert!(
            predict_appearance(&predictor, &animated, &template, &mut s1, &mut s2, &mut delta)
                .unwrap()
        );
        let texture = FaceTexture::new(&t.photo, &t.neutral, ColorSpec::default());
        let mut comp = Compositor::new(
            t.mesh.clone(),
            template.clone(),
            texture,
            CompositeOptions::default(),
        )
        .unwrap();
        let frame = clip.frames[3].0.clone();
        c.bench_function(&format!("composite/{label}"), |b| {
            b.iter_batched_ref(
                || frame.clone(),
                |f| {
                    comp.render(
                        f,
                        Some(&src),
                        &animated.frame_shape,
                        Some(&delta),
                        MouthSource::SameFrame(&src),
                    )
                },
                BatchSize::LargeInput,
            )
        });
    }
}

/// The appearance stage at 720p with the shipped model (`fat::builtin::model`): a target built from
/// the synthetic photo by `Model::target`, its Personal predictor, on the model's
/// template. `cargo bench --bench pipeline -- appearance_shipped`.
fn shipped_appearance(c: &mut Criterion) {
    let Some(model) = fat::builtin::model::default_model().unwrap() else {
        eprintln!("appearance_shipped: this build ships no model");
        return;
    };
    let clip = make_clip(1280, 720, 8);
    let (photo, lm) = fat::synth::target_photo(99, 480, 560);
    let t = model
        .target("bench", &photo, &to_paper66(&lm).unwrap())
        .unwrap();
    assert_eq!(t.default_kind(), ModelKind::Personal);
    let template = Template::new(&t.template_shape, &t.mesh, t.template_size).unwrap();
    let predictor = t.predictors[0].1.clone();
    let k = predictor.k;
    let animator = Animator::new(&t.mesh, &t.neutral, &template, &clip.frames[0].1).unwrap();
    let mut animated = Animated::default();
    animator.shape(&clip.frames[3].1, &mut animated).unwrap();
    let (mut s1, mut s2) = (Vec::new(), Vec::new());
    let mut delta = GrayF32 {
        width: 0,
        height: 0,
        data: Vec::new(),
    };
    assert!(
        predict_appearance(&predictor, &animated, &template, &mut s1, &mut s2, &mut delta).unwrap()
    );
    c.bench_function(
        &format!("appearance_shipped/720p (d = {}, rank {k})", template.d()),
        |b| {
            b.iter(|| {
                predict_appearance(
                    &predictor, &animated, &template, &mut s1, &mut s2, &mut delta,
                )
                .unwrap()
            })
        },
    );
}

fn run_pipeline(clip: &Clip, out: &Path) -> f64 {
    let t0 = Instant::now();
    let config = DeidentifyConfig::new(
        clip.video.to_string_lossy(),
        out.to_string_lossy(),
        LandmarkSource::Track(LandmarkTrack::load(&clip.csv).unwrap()),
        vec![clip.target.clone()],
    );
    let r = fat::pipeline::run(config).unwrap();
    r.frames as f64 / t0.elapsed().as_secs_f64()
}

fn whole_pipeline(c: &mut Criterion) {
    for (label, w, h, n) in [
        ("720p", 1280u32, 720u32, 90usize),
        ("1080p", 1920, 1080, 60),
    ] {
        let clip = make_clip(w, h, n);
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("out.mp4");
        let reference_out = dir.path().join("ref.mp4");
        let transcode = || {
            fat::video::transcode_reference(
                &clip.video.to_string_lossy(),
                &reference_out.to_string_lossy(),
                &EncoderSettings::default(),
                None,
            )
            .unwrap()
        };
        let mut g = c.benchmark_group(format!("end_to_end_{label}"));
        g.sample_size(10).measurement_time(Duration::from_secs(20));
        g.bench_function("fat_deidentify", |b| b.iter(|| run_pipeline(&clip, &out)));
        g.bench_function("plain_transcode", |b| b.iter(transcode));
        g.finish();
        // The ratio, measured back to back in the same run.
        let (mut fat_fps, mut ref_fps) = (0.0, 0.0);
        for _ in 0..3 {
            fat_fps += run_pipeline(&clip, &out) / 3.0;
            ref_fps += transcode().fps / 3.0;
        }
        println!(
            "end_to_end_{label}: fat {fat_fps:.1} fps, plain transcode {ref_fps:.1} fps, ratio {:.3}",
            fat_fps / ref_fps
        );
    }
}

criterion_group!(benches, per_frame, shipped_appearance, whole_pipeline);
criterion_main!(benches);
