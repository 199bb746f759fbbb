//! The built-in targets (issue 18): the embedded pool is complete, every target loads, and every
//! target is nobody: at least 0.65 (dlib's recognizer, the one `fat audit` uses) from every photo
//! of the London set, neutral and smile, recomputed here from the embedded files (the target's
//! photo at its landmarks; the smile image at its averaged landmarks), not read from index.json.
//! The sex classifier's accuracy is recomputed from the data too.
//!
//! The checks against the London set skip, saying so, when `../shared/data/london` or the
//! recognizer's model (`make deps`) is absent, and fail instead under `FAT_REQUIRE_ALL=1`.

mod common;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use common::*;
use fat::builtin::london::Person;
use fat::builtin::search::{embed, embed_target};
use fat::builtin::{Sex, CREDIT};
use fat::recognize::{distance, Embedding, FaceRecognizer};

/// The distance every target keeps from every London photo.
const REQUIRED: f64 = 0.65;

fn model() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("models")
        .join(fat::recognize::MODEL_FILE);
    p.is_file().then_some(p)
}

/// The London people, the embeddings of their photos with whose they are, the recognizer's file.
type London = (Vec<Person>, Vec<(Embedding, usize)>, PathBuf);

/// The London people and the embeddings of all their photos (each person's neutral, then smile),
/// computed once for all the tests; `None` (after saying why) without the data or the model.
fn london(test: &str) -> Option<&'static London> {
    static DATA: OnceLock<Option<London>> = OnceLock::new();
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/london");
    if !dir.join("manifest.csv").is_file() {
        skip(&format!(
            "{test}: skipped: ../shared/data/london is not present"
        ));
        return None;
    }
    let Some(path) = model() else {
        skip(&format!(
            "{test}: skipped: no face recognition model in models/ (make deps fetches it)"
        ));
        return None;
    };
    let data = DATA.get_or_init(|| {
        let people = fat::builtin::london::read(&dir).expect("reading the London set");
        let jobs: Vec<(usize, &fat::builtin::london::Photo)> = people
            .iter()
            .enumerate()
            .flat_map(|(i, p)| [(i, &p.neutral), (i, &p.smile)])
            .collect();
        let half = jobs.len().div_ceil(2);
        let photos: Vec<(Embedding, usize)> = std::thread::scope(|s| {
            let hs: Vec<_> = jobs
                .chunks(half)
                .map(|chunk| {
                    let path = path.clone();
                    s.spawn(move || {
                        let mut rec = FaceRecognizer::load(&path).expect("the recognizer");
                        chunk
                            .iter()
                            .map(|(i, ph)| (embed(&mut rec, &ph.image, &ph.points).unwrap(), *i))
                            .collect::<Vec<_>>()
                    })
                })
                .collect();
            hs.into_iter().flat_map(|h| h.join().unwrap()).collect()
        });
        Some((people, photos, path))
    });
    data.as_ref()
}

/// The embedded pool, or `None` (saying so) while the build ships none: `builtin/targets/` is
/// written by `fat targets build` (docs/builtin-targets.md), and until it is, the pool's tests have
/// nothing to check (also in CI; `tests/default_targets.rs` checks what such a build does instead).
fn shipped_pool(test: &str) -> Option<&'static fat::builtin::Pool> {
    match fat::builtin::pool() {
        Ok(p) => Some(p),
        Err(fat::builtin::BuiltinError::Empty) => {
            panic!("{test}: this build ships no built-in targets (builtin/targets/ is empty)")
        }
        Err(e) => panic!("{test}: the embedded pool: {e}"),
    }
}

fn nearest(e: &Embedding, photos: &[(Embedding, usize)]) -> (f64, usize) {
    photos
        .iter()
        .map(|(p, who)| (distance(e, p), *who))
        .fold((f64::INFINITY, 0), |a, b| if b.0 < a.0 { b } else { a })
}

#[test]
fn the_pool_has_twelve_or_more_distinct_targets_of_both_sexes_and_each_loads() {
    let Some(pool) = shipped_pool("the pool") else {
        return;
    };
    assert!(pool.targets.len() >= 12, "{} targets", pool.targets.len());
    for sex in [Sex::Female, Sex::Male] {
        assert!(
            pool.targets.iter().any(|e| e.sex == sex),
            "no {sex:?} target"
        );
    }
    let mut names: Vec<&str> = pool.targets.iter().map(|e| e.name.as_str()).collect();
    names.sort_unstable();
    names.dedup();
    assert_eq!(names.len(), pool.targets.len(), "repeated names");
    for e in &pool.targets {
        let t = fat::builtin::load(&e.name).unwrap_or_else(|err| panic!("{}: {err}", e.name));
        assert_eq!(t.name, e.name);
        assert_eq!(t.neutral.len(), 66);
        assert!(e.contributors.len() >= 2, "{}: an average of one", e.name);
        assert!(
            e.ages.0 <= e.ages.1 && e.ages.0 >= 16,
            "{}: ages {:?}",
            e.name,
            e.ages
        );
        assert!(e.min_distance >= REQUIRED);
        assert_eq!(e.embedding.len(), 128);
        // A smile average ships only when it is itself far enough from everyone.
        let smile = format!("{}_smile.png", e.name);
        match e.smile_min_distance {
            Some(d) => assert!(d >= REQUIRED && e.smile_landmarks.len() == 66, "{}", e.name),
            None => assert!(
                fat::builtin::embedded(&smile).is_none() && e.smile_landmarks.is_empty(),
                "{}: a smile file without its distance",
                e.name
            ),
        }
        let files = [format!("{}.png", e.name)]
            .into_iter()
            .chain(e.smile_min_distance.map(|_| smile));
        for file in files {
            let bytes = fat::builtin::embedded(&file).unwrap_or_else(|| panic!("{file}"));
            let img = image::load_from_memory(bytes).unwrap();
            assert_eq!((img.width(), img.height()), t.photo.dimensions(), "{file}");
        }
    }
    let credits = std::str::from_utf8(fat::builtin::embedded("CREDITS.md").unwrap()).unwrap();
    assert!(credits.contains(CREDIT) && credits.contains("averaged"));
    for e in &pool.targets {
        assert!(credits.contains(&e.contributors.join(", ")), "{}", e.name);
    }
    assert!(matches!(
        fat::builtin::load("nobody-by-that-name"),
        Err(fat::builtin::BuiltinError::Unknown { .. })
    ));
}

#[test]
fn every_target_is_far_from_every_london_photo() {
    if shipped_pool("builtin targets vs London").is_none() {
        return;
    }
    let Some((people, photos, path)) = london("builtin targets vs London") else {
        return;
    };
    let pool = fat::builtin::pool().unwrap();
    let mut rec = FaceRecognizer::load(path).unwrap();
    let mut worst = f64::INFINITY;
    for e in &pool.targets {
        let t = fat::builtin::load(&e.name).unwrap();
        let (d, who) = nearest(&embed_target(&mut rec, &t).unwrap(), photos);
        eprintln!(
            "{}: {d:.3} from London {} (recorded {:.3})",
            e.name, people[who].id, e.min_distance
        );
        assert!(
            d >= REQUIRED,
            "{} is {d:.3} from London {}",
            e.name,
            people[who].id
        );
        worst = worst.min(d);
        // The smile average, where it ships.
        if let Some(smile) = fat::builtin::embedded(&format!("{}_smile.png", e.name)) {
            let smile = image::load_from_memory(smile).unwrap().to_rgb8();
            let smile68 = fat::landmarks::to_ibug68(&e.smile_landmarks);
            let (ds, who_s) = nearest(&embed(&mut rec, &smile, &smile68).unwrap(), photos);
            eprintln!("{}: smile {ds:.3} from {}", e.name, people[who_s].id);
            assert!(
                ds >= REQUIRED,
                "{}'s smile is {ds:.3} from {}",
                e.name,
                people[who_s].id
            );
            worst = worst.min(ds);
        }
        assert!(
            (d - e.min_distance).abs() < 2e-3,
            "{}: index.json says {}",
            e.name,
            e.min_distance
        );
    }
    eprintln!("smallest distance of any target to any London photo: {worst:.3}");
}

#[test]
fn the_sex_classifier_is_as_accurate_as_index_json_says() {
    if shipped_pool("builtin sex classifier").is_none() {
        return;
    }
    let Some((people, photos, _)) = london("builtin sex classifier") else {
        return;
    };
    let c = &fat::builtin::pool().unwrap().sex_classifier;
    assert_eq!(c.weights.len(), 128);
    let neutrals: Vec<(&[f32], Sex)> = photos
        .chunks(2)
        .map(|p| (&p[0].0[..], people[p[0].1].sex))
        .collect();
    let acc = fat::builtin::sex::accuracy(c, &neutrals);
    assert!(
        (acc - c.neutral_accuracy).abs() <= 0.02,
        "{acc} vs {}",
        c.neutral_accuracy
    );
    let per_person: Vec<fat::builtin::sex::PersonSamples> = photos
        .chunks(2)
        .map(|p| {
            (
                vec![&p[0].0[..], &p[1].0[..]],
                people[p[0].1].sex,
                &p[0].0[..],
            )
        })
        .collect();
    let loo = fat::builtin::sex::leave_one_out(&per_person).unwrap();
    assert!(
        (loo - c.loo_accuracy).abs() <= 0.02,
        "{loo} vs {}",
        c.loo_accuracy
    );
    assert!(loo > 0.9, "leave-one-person-out accuracy {loo}");
    eprintln!("sex classifier: {acc:.3} on the London neutrals, {loo:.3} leave-one-person-out");
}

#[test]
fn fat_targets_lists_the_pool() {
    if shipped_pool("fat targets").is_none() {
        let out = fat().arg("targets").output().unwrap();
        assert!(
            !out.status.success(),
            "an empty pool is an error, not an empty list"
        );
        return;
    }
    let out = run_ok(fat().arg("targets"));
    let text = String::from_utf8_lossy(&out.stdout);
    for e in &fat::builtin::pool().unwrap().targets {
        assert!(text.contains(&e.name), "{text}");
    }
    assert!(text.contains("DeBruine"), "{text}");
    let out = run_ok(fat().args(["targets", "list", "--json"]));
    let rows: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), fat::builtin::pool().unwrap().targets.len());
    assert!(rows[0]["min_distance"].as_f64().unwrap() >= REQUIRED);
}

#[test]
fn fat_targets_build_refuses_bad_input_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let err = run_err(
        fat()
            .args(["targets", "build", "--london", "/nonexistent/london", "-o"])
            .arg(dir.path().join("p")),
    );
    assert!(err.contains("no such folder"), "{err}");
    let err = run_err(
        fat()
            .args(["targets", "build", "--london"])
            .arg(dir.path())
            .args(["--count", "3", "-o"])
            .arg(dir.path().join("p")),
    );
    assert!(err.contains("--count"), "{err}");
    // A folder of other files is not overwritten.
    std::fs::write(dir.path().join("keep.txt"), "mine").unwrap();
    let empty = tempfile::tempdir().unwrap();
    std::fs::write(empty.path().join("manifest.csv"), "subject,expression\n").unwrap();
    let err = run_err(
        fat()
            .args(["targets", "build", "--london"])
            .arg(empty.path())
            .arg("-o")
            .arg(dir.path()),
    );
    assert!(err.contains("not empty") || err.contains("column"), "{err}");
    assert!(dir.path().join("keep.txt").exists());
}
