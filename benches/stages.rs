//! Speed of stages beside the pipeline's (which `benches/pipeline.rs` times): the obscuring styles,
//! the preview window's drawing, and the synthetic renderer that makes the test clips. These were
//! `#[ignore]`d tests that only printed a time; a benchmark is where a time belongs (issue 21).
//!
//! `cargo bench --bench stages` (a filter picks one: `cargo bench --bench stages -- obscure`).
//! Pin to one core with `taskset -c 0` for figures comparable with the ones in the doc comments.

use criterion::{criterion_group, criterion_main, Criterion};
use rand::{Rng, SeedableRng};

use fat::composite::{obscure_styled, ObscureStyle};
use fat::frame::{ColorSpec, Yuv420};
use fat::geometry::BBox;
use fat::preview::{compose, Layout, View};
use fat::synth::{clip_identity, render, Expression, Pose};

fn noise_frame(w: usize, h: usize, seed: u64) -> Yuv420 {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut f = Yuv420::new(w, h);
    for p in f.y.iter_mut().chain(f.u.iter_mut()).chain(f.v.iter_mut()) {
        *p = rng.gen();
    }
    f
}

/// Each style on a 300×300 region of a 720p frame and on the whole frame (the figures in
/// `obscure_styled`'s doc). The cost does not depend on the content: the frame is not restored.
fn obscure(c: &mut Criterion) {
    let mut f = noise_frame(1280, 720, 17);
    let region = BBox {
        x0: 490.0,
        y0: 210.0,
        x1: 790.0,
        y1: 510.0,
    };
    for (what, region) in [("300px", Some(region)), ("whole_frame", None)] {
        for style in [
            ObscureStyle::Fill,
            ObscureStyle::Pixelate,
            ObscureStyle::Blur,
        ] {
            c.bench_function(&format!("obscure/{style:?}/{what}_of_720p"), |b| {
                b.iter(|| obscure_styled(&mut f, region, style))
            });
        }
    }
}

/// Drawing a 720p source and output side by side into the window buffer, with 7 overlay lines (no
/// window needed).
fn preview(c: &mut Criterion) {
    let (src, out) = (noise_frame(1280, 720, 1), noise_frame(1280, 720, 2));
    let layout = Layout::new(1280, 720, (640, 720));
    let mut buf = vec![0u32; layout.width * layout.height];
    let lines: Vec<String> = (0..7).map(|i| format!("{i} {}", "x".repeat(58))).collect();
    c.bench_function("preview/compose_720p_pair", |b| {
        b.iter(|| {
            compose(
                &mut buf,
                &layout,
                View::SideBySide,
                Some(&src),
                &out,
                ColorSpec::default(),
                &lines,
            )
        })
    });
}

/// One 640×480 frame of the synthetic face, half smiling with the mouth half open.
fn synth(c: &mut Criterion) {
    let id = clip_identity(7);
    let ex = Expression {
        smile: 0.5,
        jaw_open: 0.5,
        ..Default::default()
    };
    let pose = Pose::framing(640, 480);
    let mut g = c.benchmark_group("synth");
    g.sample_size(20);
    g.bench_function("render_640x480", |b| {
        b.iter(|| render(&id, &ex, &pose, 640, 480))
    });
    g.finish();
}

criterion_group!(benches, obscure, preview, synth);
criterion_main!(benches);
