//! The time of Personal's ALS iterations at the paper's size: d = 10,000, v = 132, k = 10, p = 50
//! (about 530 MB of C_i), on a random identity-dependent bilinear set. A measurement, not a test
//! (it was an `#[ignore]`d test that only printed; issue 21): it takes minutes.
//!
//! `cargo run --release --example als_paper_size` (`FAT_CG_TOL` overrides the CG tolerance;
//! `RUST_LOG=debug` shows the CG steps).

use std::time::Instant;

use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use fat::model::kernel::{median_distance, GaussianKernel};
use fat::model::regress::{personal, reduced_rank, PersonalConfig, SubjectStats};

fn random(rng: &mut ChaCha8Rng, r: usize, c: usize) -> DMatrix<f64> {
    DMatrix::from_fn(r, c, |_, _| rng.gen_range(-1.0..1.0))
}

fn main() {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        .init();
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    let (d, v, k, p, n) = (10_000, 132, 10, 50, 40);
    let t0 = Instant::now();
    let shared_b = random(&mut rng, d, k);
    let shared_a = random(&mut rng, v, k);
    let mut feats = Vec::new();
    let stats: Vec<SubjectStats> = (0..p)
        .map(|_| {
            let f = random(&mut rng, 2, 1);
            let b = &shared_b + random(&mut rng, d, k) * (0.3 * f[0]);
            let a = &shared_a + random(&mut rng, v, k) * (0.3 * f[1]);
            feats.push(vec![f[0], f[1]]);
            let x = random(&mut rng, v, n);
            let y = &b * (a.transpose() * &x) + random(&mut rng, d, n) * 0.1;
            SubjectStats::from_deltas(&x, &y)
        })
        .collect();
    let sum = SubjectStats::sum(&stats.iter().collect::<Vec<_>>());
    let init = reduced_rank(&sum, k, 10.0);
    drop(sum);
    println!("data and Generic: {:.2} s", t0.elapsed().as_secs_f64());
    let kern = GaussianKernel {
        sigma: 2.0 * median_distance(&feats),
        centers: feats.clone(),
    };
    let kv: Vec<Vec<f64>> = feats.iter().map(|f| kern.vector(f)).collect();
    let cfg = PersonalConfig {
        rank: k,
        ridge_b: 1.0,
        ridge_a: 1.0,
        iterations: 3,
        cg_tolerance: std::env::var("FAT_CG_TOL")
            .ok()
            .and_then(|t| t.parse().ok())
            .unwrap_or(PersonalConfig::default().cg_tolerance),
        ..PersonalConfig::default()
    };
    let mut last = Instant::now();
    let fit = personal(&stats, &kv, &kv, &init, &cfg, &mut |i, e| {
        println!(
            "iteration {i}: E = {e:.6e}, {:.3} s",
            last.elapsed().as_secs_f64()
        );
        last = Instant::now();
    });
    println!("CG iterations per T_A step: {:?}", fit.cg_iterations);
    println!("energies: {:?}", fit.energies);
}
