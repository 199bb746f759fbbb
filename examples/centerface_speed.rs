//! How long one CenterFace search takes through OpenCV's DNN module (the runtime `fat` uses) at the
//! two input sizes the default asks for on a 720p frame: 544x320 (the tracker's search, faces from
//! 48 px) and 768x448 (the verifier's small-face check, faces from 0.7 × 48 px). Prints the search's
//! CPU time on its thread as well as its wall time: on the shared 2-core machine the wall time
//! follows the other users' load, the CPU time much less (`docs/profile.md`, the levers). The
//! counterpart for ONNX Runtime is `scripts/ort_centerface_speed.py`. A measurement, not a test.
//!
//! `cargo run --release --example centerface_speed [MODEL]` (default `models/centerface.onnx`).

use fat::detect::{CenterFace, FaceFinder};
use fat::frame::Yuv420;
use std::path::PathBuf;
use std::time::Instant;

/// The CPU time this thread has run, in milliseconds (Linux's scheduler statistics).
fn thread_cpu_ms() -> Result<f64, Box<dyn std::error::Error>> {
    let stat = std::fs::read_to_string("/proc/thread-self/schedstat")?;
    let ns: f64 = stat
        .split_whitespace()
        .next()
        .ok_or("empty schedstat")?
        .parse()?;
    Ok(ns / 1e6)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let model = std::env::args()
        .nth(1)
        .map_or_else(|| PathBuf::from("models/centerface.onnx"), PathBuf::from);
    // Noise, not a blank frame: the network's cost does not depend on the content, but a blank
    // frame would let a future runtime skip work.
    let mut img = Yuv420::new(1280, 720);
    let mut state: u32 = 1;
    for v in img.y.iter_mut() {
        state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        *v = (state >> 24) as u8;
    }
    for min_face in [48.0, 48.0 * 0.7] {
        let mut cf = CenterFace::open(&model, min_face, 0.5)?;
        let (w, h) = cf.input_size(img.width, img.height);
        cf.find(&img)?;
        let (mut cpu, mut wall) = (Vec::new(), Vec::new());
        for _ in 0..10 {
            let (c0, t0) = (thread_cpu_ms()?, Instant::now());
            cf.find(&img)?;
            wall.push(t0.elapsed().as_secs_f64() * 1e3);
            cpu.push(thread_cpu_ms()? - c0);
        }
        println!(
            "OpenCV {w}x{h}: CPU median {:.1} ms, wall median {:.1} ms (10 searches)",
            median(cpu),
            median(wall)
        );
    }
    Ok(())
}
