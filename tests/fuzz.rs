//! Every parser of fat, fuzzed: seeded mutations of valid inputs (written with fat's own writers, or
//! taken from `samples/`) must give a value or an error naming the file and the problem, never a
//! panic. Inputs are parsed in memory (the `parse_*` / `from_bytes` entry points that the path
//! readers wrap).
//!
//! Cases per parser: `FAT_FUZZ_CASES` (default [`CASES`]); `scripts/fuzz.sh` runs many more. The
//! CLI's numbers are fuzzed by the binary's unit tests (`src/cli/fuzz.rs`).

#[path = "common/fuzz_seeds.rs"]
mod fuzz_seeds;
#[path = "common/mutate.rs"]
mod mutate;

use std::path::Path;

use fat::landmarks::{
    parse_ckplus, parse_openface_csv, parse_pts, parse_shape, FrameLandmarks, LandmarkTrack,
};
use fat::live::feed::{FeedSpec, LineParser};
use fat::model::file::Model;
use fat::model::manifest;
use fat::target::Target;

use fuzz_seeds::{
    ckplus_seeds, csv_seeds, framed, line_seeds, manifest_seeds, model_seed, pts_seeds,
    target_seeds,
};
use mutate::{bytes, cases, run};

/// Cases per parser in the test suite.
const CASES: usize = 5000;

#[test]
fn fuzz_openface_csv() {
    let seeds = csv_seeds();
    let r = run(
        "openface_csv",
        &seeds,
        cases(CASES),
        Some("fuzz.csv"),
        bytes,
        |b| parse_openface_csv(Path::new("fuzz.csv"), b),
    );
    assert!(r.refused > 0 && r.accepted > seeds.len());
}

/// The per-frame reader that `deidentify --landmarks` uses: any of the three formats, chosen by
/// content. What it accepts must be usable: every frame classifies without panicking.
#[test]
fn fuzz_landmark_track() {
    let mut seeds = csv_seeds();
    seeds.extend(pts_seeds());
    seeds.extend(ckplus_seeds());
    run(
        "landmark_track",
        &seeds,
        cases(CASES),
        Some("fuzz.lm"),
        bytes,
        |b| {
            let track = LandmarkTrack::from_bytes(Path::new("fuzz.lm"), b)?;
            for r in track.rows.iter().take(8) {
                if let FrameLandmarks::Good(p) = track.get(r.frame, 0.5) {
                    assert_eq!(p.len(), 66);
                }
            }
            Ok::<_, fat::landmarks::LandmarkError>(())
        },
    );
}

#[test]
fn fuzz_pts() {
    run(
        "pts",
        &pts_seeds(),
        cases(CASES),
        Some("fuzz.pts"),
        bytes,
        |b| {
            let p = parse_pts(Path::new("fuzz.pts"), b)?;
            assert!(p.len() == 66 && p.iter().flatten().all(|v| v.is_finite()));
            Ok::<_, fat::landmarks::LandmarkError>(())
        },
    );
}

#[test]
fn fuzz_ckplus() {
    run(
        "ckplus",
        &ckplus_seeds(),
        cases(CASES),
        Some("fuzz_landmarks.txt"),
        bytes,
        |b| {
            let p = parse_ckplus(Path::new("fuzz_landmarks.txt"), b)?;
            assert!(p.len() == 66 && p.iter().flatten().all(|v| v.is_finite()));
            Ok::<_, fat::landmarks::LandmarkError>(())
        },
    );
}

/// `read_shape` (a target's landmarks, `fat target --landmarks`): the format chosen by content.
#[test]
fn fuzz_shape() {
    let mut seeds = pts_seeds();
    seeds.extend(ckplus_seeds());
    seeds.extend(csv_seeds());
    run(
        "shape",
        &seeds,
        cases(CASES),
        Some("fuzz.shape"),
        bytes,
        |b| parse_shape(Path::new("fuzz.shape"), b),
    );
}

#[test]
fn fuzz_manifest() {
    run(
        "manifest",
        &manifest_seeds(),
        cases(CASES),
        Some("manifest.csv"),
        bytes,
        |b| manifest::parse(Path::new("manifest.csv"), b),
    );
}

/// Live landmark lines (OpenFace CSV after its header, or JSON), fed line by line to one parser as
/// the feed's reader does. Every line's error must say something; the first is reported.
#[test]
fn fuzz_live_lines() {
    run(
        "live_lines",
        &line_seeds(),
        cases(CASES),
        None,
        bytes,
        |b| {
            let mut parser = LineParser::default();
            let mut first = None;
            for line in b.split(|&c| c == b'\n') {
                match parser.line_bytes(line) {
                    Ok(Some(row)) => assert_eq!(row.points.len(), 66),
                    Ok(None) => {}
                    Err(e) => {
                        if e.trim().len() < 10 {
                            return Err(e);
                        }
                        first.get_or_insert(e);
                    }
                }
            }
            first.map_or(Ok(()), Err)
        },
    );
}

#[test]
fn fuzz_feed_spec() {
    let seeds: Vec<Vec<u8>> = [
        "-",
        "stdin",
        "tcp://127.0.0.1:7000",
        "udp://localhost:9",
        "tcp://[::1]:65535",
        "/tmp/lm.fifo",
        "landmarks.fifo",
    ]
    .iter()
    .map(|s| s.as_bytes().to_vec())
    .collect();
    run(
        "feed_spec",
        &seeds,
        cases(CASES),
        Some("--landmarks-from"),
        bytes,
        |b| FeedSpec::parse(&String::from_utf8_lossy(b)),
    );
}

/// Target files: the framing, the header, the photo and the predictors, each mutated with the
/// checksum made right again (so the parser behind it is reached). What loads is consistent.
#[test]
fn fuzz_target_file() {
    let (magic, version) = (fat::target::MAGIC, fat::target::VERSION);
    run(
        "target_file",
        &target_seeds(),
        cases(CASES),
        Some("fuzz.fatt"),
        |m, input, others| framed(m, input, others, magic, version),
        |b| {
            let t = Target::from_bytes(b, Path::new("fuzz.fatt"))?;
            let template =
                fat::appearance::Template::new(&t.template_shape, &t.mesh, t.template_size)
                    .expect("a loaded target builds its template");
            for (_, p) in &t.predictors {
                p.check_fits(template.d(), 132)
                    .expect("a loaded target's predictors fit its template");
            }
            Ok::<_, fat::target::TargetError>(())
        },
    );
}

/// Model files, as target files. What loads personalizes without error to the template's sizes.
#[test]
fn fuzz_model_file() {
    let seed = model_seed();
    let (magic, version) = (fat::model::file::MAGIC, fat::model::file::VERSION);
    run(
        "model_file",
        &[seed],
        cases(CASES),
        Some("fuzz.fatm"),
        |m, input, others| framed(m, input, others, magic, version),
        |b| {
            let model = Model::from_bytes(b, Path::new("fuzz.fatm"))?;
            let t = model
                .template()
                .expect("a loaded model builds its template");
            let luma = fat::appearance::GrayF32::new(t.width, t.height);
            let (personal, generic) = model
                .personalize(&luma, &t.shape.clone())
                .expect("a loaded model personalizes");
            assert_eq!(personal.b.nrows(), t.d());
            assert_eq!(generic.a.nrows(), 132);
            Ok::<_, fat::model::file::ModelError>(())
        },
    );
}
