//! The cost of one `Preview::show` of a 720p pair (conversion, overlay and the copy to the X server).
//! A measurement, not a test (it was an `#[ignore]`d test that only printed; issue 21); the drawing
//! alone, without a window, is `benches/stages.rs`'s `preview`.
//!
//! It needs an X display: `xvfb-run cargo run --release --example preview_show`.

use std::time::Instant;

use fat::frame::{ColorSpec, Yuv420};
use fat::preview::{Preview, PreviewConfig};

fn main() {
    let spec = ColorSpec::default();
    let mut src = Yuv420::new(1280, 720);
    let mut out = Yuv420::new(1280, 720);
    // Something with gradients rather than a flat colour.
    for (i, p) in src.y.iter_mut().enumerate() {
        *p = (16 + (i % 1280) * 219 / 1280) as u8;
    }
    for (i, p) in out.y.iter_mut().enumerate() {
        *p = (16 + (i / 1280) * 219 / 720) as u8;
    }
    let lines: Vec<String> = (0..7)
        .map(|i| format!("line {i} e2e p50 21.3 p99 38.0 ms decode 2.1/4.0 landmarks 3.3/5."))
        .collect();
    let mut preview = match Preview::open(PreviewConfig::new("fat timing"), 1280, 720) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("preview_show: {e}");
            std::process::exit(1);
        }
    };
    let mut ms = Vec::new();
    for _ in 0..300 {
        let t = Instant::now();
        preview.show(Some(&src), &out, spec, &lines).unwrap();
        ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    ms.sort_by(f64::total_cmp);
    let mean = ms.iter().sum::<f64>() / ms.len() as f64;
    println!(
        "show 720p pair (1280x360 window): mean {mean:.2} ms, p50 {:.2}, p99 {:.2}, max {:.2}",
        ms[ms.len() / 2],
        ms[ms.len() * 99 / 100],
        ms[ms.len() - 1]
    );
}
