//! How long writing and reading a CK+-layout set takes: the synthetic writer
//! (`fat::synth::dataset`, what the tests and `fat synth` use) and the loader onto the template
//! (`fat::model::data::load`, what `fat train` and `fat eval` start with). A measurement, not a
//! test (these were `#[ignore]`d tests that only printed; issue 21).
//!
//! `cargo run --release --example dataset_speed [SUBJECTS]` (default 10; a CK-sized set is 100).

use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let n: usize = match std::env::args().nth(1) {
        Some(a) => a.parse().map_err(|e| format!("SUBJECTS {a:?}: {e}"))?,
        None => 10,
    };
    let dir = tempfile::tempdir()?;
    let t0 = Instant::now();
    let w = fat::synth::dataset::write_ck_dataset(dir.path(), n, 1, true)?;
    let t_write = t0.elapsed().as_secs_f64();
    println!(
        "write: {n} subjects, {} sequences, {} images 640x490: {t_write:.1} s",
        w.sequences, w.images
    );
    let t0 = Instant::now();
    let ds = fat::model::data::load(dir.path(), 112, true)?;
    println!(
        "load onto the 112-px template: {:.1} s (d = {}, {} images, {} skipped)",
        t0.elapsed().as_secs_f64(),
        ds.template.d(),
        ds.summary.images,
        ds.summary.skipped.len()
    );
    if ds.summary.images != w.images {
        return Err(format!("loaded {} images of {}", ds.summary.images, w.images).into());
    }
    Ok(())
}
