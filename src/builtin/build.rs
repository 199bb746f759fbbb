//! `fat targets build`: the pool from the London set. It embeds every London photo, fits the sex
//! classifier, searches contributor groups by measurement ([`super::search`]) for each sex and age
//! band, and writes what ships: per target `NAME.fatt`, `NAME.png` (the averaged neutral, as the
//! target holds it), `NAME_smile.png` (the same people's smiles averaged, in the same crop), and
//! `index.json` and `CREDITS.md` for the pool.
//!
//! Why the measured figures come from the written files: the shipped test recomputes every
//! distance from the embedded targets, so the builder records the distances of the targets read
//! back from disk, not of the images in memory (a PNG round trip is lossless, but the crop the
//! target file keeps is what the recognizer must see).

use std::path::{Path, PathBuf};
use std::time::Instant;

use rand::SeedableRng;

use super::average::Frame;
use super::london::Person;
use super::search::{embed, search, Goal, World};
use super::{BuiltinError, Pool, Sex};
use crate::recognize::{Embedding, FaceRecognizer};

mod write;

/// The distance every target keeps from every London photo (the test's threshold).
pub const REQUIRED: f64 = 0.65;

/// Which appearance model the targets are personalized with.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ModelChoice {
    /// The shipped model ([`super::model::default_model`]); direct warp while none ships.
    Default,
    None,
    Path(PathBuf),
}

/// What `fat targets build` is asked.
#[derive(Debug, Clone)]
pub struct Options {
    pub london: PathBuf,
    pub out: PathBuf,
    pub model: ModelChoice,
    /// Targets to build (at least 12), split between the sexes.
    pub count: usize,
    /// The distance the search aims at (it stops there).
    pub aim: f64,
    /// The distance a target must reach to be kept (a margin over [`REQUIRED`]).
    pub accept: f64,
    /// The distance aimed at between targets.
    pub separation: f64,
    pub seed: u64,
    /// Evaluations at most per target and band width.
    pub budget: usize,
    pub threads: usize,
    /// The recognizer's model (default: where `fat audit` looks).
    pub recognizer: Option<PathBuf>,
}

/// What the build did, for the report.
#[derive(Debug, Clone)]
pub struct Report {
    pub pool: Pool,
    /// Distances between the targets' embeddings (row per target).
    pub pairwise: Vec<Vec<f64>>,
    pub evaluations: usize,
    pub seconds: f64,
    pub bytes: u64,
    /// What the targets' predictors are ("direct warp", or the model's file).
    pub model: String,
}

/// The frame of the averages: the London faces' own size (RMS radius about 86 px), 4.4 radii square.
pub fn frame() -> Frame {
    Frame::around(86.0, 4.4)
}

const FEMALE: [&str; 10] = [
    "alba", "bea", "cleo", "dora", "edie", "fern", "gala", "hana", "iris", "juno",
];
const MALE: [&str; 10] = [
    "abel", "bram", "cyan", "dov", "emil", "finn", "gus", "hugo", "ivo", "jude",
];

fn name(sex: Sex, k: usize) -> String {
    let list = if sex == Sex::Female { FEMALE } else { MALE };
    match list.get(k) {
        Some(n) => n.to_string(),
        None => format!("{}{}", list[k % list.len()], k / list.len() + 1),
    }
}

/// The age bands of one sex: `n` runs of about equal counts over the people sorted by age (people
/// without an age are left out of averages).
fn bands(people: &[Person], sex: Sex, n: usize) -> Vec<Vec<usize>> {
    let mut idx: Vec<usize> = (0..people.len())
        .filter(|&i| people[i].sex == sex && people[i].age.is_some())
        .collect();
    idx.sort_by_key(|&i| (people[i].age, people[i].id.clone()));
    let n = n.max(1);
    (0..n)
        .map(|b| idx[b * idx.len() / n..(b + 1) * idx.len() / n].to_vec())
        .collect()
}

/// The band `b` widened by `w` neighbouring people on each side (for a search that failed).
fn widened(all: &[Vec<usize>], b: usize, w: usize) -> Vec<usize> {
    let flat: Vec<usize> = all.iter().flatten().copied().collect();
    let start: usize = all[..b].iter().map(Vec::len).sum();
    let end = start + all[b].len();
    flat[start.saturating_sub(w)..(end + w).min(flat.len())].to_vec()
}

/// Builds the pool; `say` gets the progress lines.
pub fn build(o: &Options, say: &(dyn Fn(&str) + Sync)) -> Result<Report, BuiltinError> {
    let t0 = Instant::now();
    if o.count < 12 {
        return Err(BuiltinError::Invalid(format!(
            "--count {} (at least 12)",
            o.count
        )));
    }
    check_out(&o.out)?;
    let (model, model_text) = load_model(&o.model)?;
    say(&format!("appearance model: {model_text}"));
    let mut recs = vec![FaceRecognizer::open(o.recognizer.as_deref()).map_err(inv)?];
    for _ in 1..o.threads.max(1) {
        let c = recs[0].try_clone().map_err(inv)?;
        recs.push(c);
    }
    let people = super::london::read(&o.london)?;
    say(&format!(
        "read {} people from {}",
        people.len(),
        o.london.display()
    ));
    let photos = embed_people(&people, &mut recs)?;
    say(&format!(
        "embedded {} London photos ({:.1} s)",
        photos.len(),
        t0.elapsed().as_secs_f64()
    ));
    let classifier = classifier(&people, &photos)?;
    say(&format!(
        "sex classifier: {:.3} leave-one-person-out, {:.3} on the neutrals",
        classifier.loo_accuracy, classifier.neutral_accuracy
    ));

    let world = World {
        people: &people,
        photos: &photos,
        frame: frame(),
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(o.seed);
    let mut used = vec![0usize; people.len()];
    let mut chosen: Vec<(Sex, super::search::Candidate)> = Vec::new();
    let mut evaluations = 0;
    let per_sex = [(Sex::Female, o.count.div_ceil(2)), (Sex::Male, o.count / 2)];
    for (sex, n) in per_sex {
        let all = bands(&people, sex, n);
        for b in 0..n {
            let mut found = None;
            let mut last = Vec::new();
            for w in [14, people.len()] {
                let band = widened(&all, b, w);
                if band == last {
                    continue;
                }
                last = band.clone();
                let embs: Vec<Embedding> = chosen.iter().map(|c| c.1.embedding).collect();
                let goal = Goal {
                    band: &band,
                    used: &used,
                    aim: o.aim,
                    separation: o.separation,
                    budget: o.budget,
                    tries_per_step: 2 * recs.len(),
                    patience: 4,
                };
                let (c, e) = search(&world, &mut recs, &goal, &embs, &mut rng)?;
                evaluations += e;
                say(&format!(
                    "{:?} band {}/{n} (ages {}), {} people: {} contributors, {:.3} from London, \
                     {:.3} from the other targets ({e} evaluations)",
                    sex,
                    b + 1,
                    ages_text(&people, &band),
                    band.len(),
                    c.group.len(),
                    c.min_distance,
                    c.to_targets
                ));
                if c.min_distance >= o.accept && c.to_targets >= o.separation {
                    found = Some(c);
                    break;
                }
            }
            match found {
                Some(c) => {
                    for &i in &c.group {
                        used[i] += 1;
                    }
                    chosen.push((sex, c));
                }
                None => say(&format!(
                    "{sex:?} band {}: no group reached {:.2}; skipped",
                    b + 1,
                    o.aim
                )),
            }
        }
    }
    check_chosen(&chosen)?;
    say(&format!(
        "writing {} targets to {}",
        chosen.len(),
        o.out.display()
    ));
    let report = write::write(o, &world, &chosen, model.as_ref(), &mut recs[0], classifier)?;
    let bytes = folder_bytes(&o.out);
    Ok(Report {
        pool: report.0,
        pairwise: report.1,
        evaluations,
        seconds: t0.elapsed().as_secs_f64(),
        bytes,
        model: model_text,
    })
}

fn inv(e: impl std::fmt::Display) -> BuiltinError {
    BuiltinError::Invalid(e.to_string())
}

fn ages_text(people: &[Person], idx: &[usize]) -> String {
    let ages: Vec<u32> = idx.iter().filter_map(|&i| people[i].age).collect();
    match (ages.iter().min(), ages.iter().max()) {
        (Some(a), Some(b)) => format!("{a}–{b}"),
        _ => "?".into(),
    }
}

fn load_model(
    m: &ModelChoice,
) -> Result<(Option<crate::model::file::Model>, String), BuiltinError> {
    Ok(match m {
        ModelChoice::None => (None, "none (direct warp)".into()),
        ModelChoice::Default => match super::model::default_model().map_err(inv)? {
            Some(model) => (Some(model), "the shipped model".into()),
            None => (None, "this build ships no model yet: direct warp".into()),
        },
        ModelChoice::Path(p) => (
            Some(crate::model::file::Model::load(p).map_err(inv)?),
            p.display().to_string(),
        ),
    })
}

/// Every London photo's embedding (neutral and smile) with the person's index.
fn embed_people(
    people: &[Person],
    recs: &mut [FaceRecognizer],
) -> Result<Vec<(Embedding, usize)>, BuiltinError> {
    let jobs: Vec<(usize, &super::london::Photo)> = people
        .iter()
        .enumerate()
        .flat_map(|(i, p)| [(i, &p.neutral), (i, &p.smile)])
        .collect();
    let per = jobs.len().div_ceil(recs.len());
    let parts: Vec<Result<Vec<(Embedding, usize)>, BuiltinError>> = std::thread::scope(|s| {
        let hs: Vec<_> = recs
            .iter_mut()
            .zip(jobs.chunks(per))
            .map(|(rec, chunk)| {
                s.spawn(move || {
                    chunk
                        .iter()
                        .map(|(i, ph)| Ok((embed(rec, &ph.image, &ph.points)?, *i)))
                        .collect()
                })
            })
            .collect();
        hs.into_iter()
            .map(|h| h.join().unwrap_or_else(|_| Err(inv("embedding panicked"))))
            .collect()
    });
    let mut out = Vec::with_capacity(jobs.len());
    for p in parts {
        out.extend(p?);
    }
    Ok(out)
}

/// The sex classifier fitted on every photo, with its leave-one-person-out accuracy.
fn classifier(
    people: &[Person],
    photos: &[(Embedding, usize)],
) -> Result<super::SexClassifier, BuiltinError> {
    let all: Vec<(&[f32], Sex)> = photos
        .iter()
        .map(|(e, i)| (&e[..], people[*i].sex))
        .collect();
    let mut c = super::sex::fit(&all).ok_or_else(|| inv("the sex classifier cannot be fitted"))?;
    // photos holds each person's neutral, then their smile.
    let per_person: Vec<super::sex::PersonSamples> = photos
        .chunks(2)
        .map(|p| {
            (
                p.iter().map(|(e, _)| &e[..]).collect(),
                people[p[0].1].sex,
                &p[0].0[..],
            )
        })
        .collect();
    c.loo_accuracy = super::sex::leave_one_out(&per_person).ok_or_else(|| inv("LOO fit"))?;
    let neutrals: Vec<(&[f32], Sex)> = per_person.iter().map(|p| (p.2, p.1)).collect();
    c.neutral_accuracy = super::sex::accuracy(&c, &neutrals);
    Ok(c)
}

/// The output folder must be new, empty, or a pool written before (then its files are replaced).
fn check_out(out: &Path) -> Result<(), BuiltinError> {
    let Ok(entries) = std::fs::read_dir(out) else {
        return std::fs::create_dir_all(out).map_err(|e| inv(format!("{}: {e}", out.display())));
    };
    let names: Vec<String> = entries
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n != "README.md")
        .collect();
    if !names.is_empty() && !names.iter().any(|n| n == "index.json") {
        return Err(inv(format!(
            "{} is not empty and holds no pool (index.json): choose a new folder",
            out.display()
        )));
    }
    for n in names {
        if n.ends_with(".fatt") || n.ends_with(".png") || n == "index.json" || n == "CREDITS.md" {
            std::fs::remove_file(out.join(&n)).map_err(|e| inv(format!("{n}: {e}")))?;
        }
    }
    Ok(())
}

fn folder_bytes(dir: &Path) -> u64 {
    std::fs::read_dir(dir)
        .map(|d| {
            d.filter_map(|e| e.ok()?.metadata().ok())
                .map(|m| m.len())
                .sum()
        })
        .unwrap_or(0)
}

/// Checks the chosen targets before writing them: at least 12, both sexes.
fn check_chosen(chosen: &[(Sex, super::search::Candidate)]) -> Result<(), BuiltinError> {
    let sexes = |s: Sex| chosen.iter().filter(|c| c.0 == s).count();
    if chosen.len() < 12 || sexes(Sex::Female) == 0 || sexes(Sex::Male) == 0 {
        return Err(inv(format!(
            "only {} targets ({} female, {} male) reached the aimed distance; at least 12 of both \
             sexes are needed (try another --seed or a lower --aim)",
            chosen.len(),
            sexes(Sex::Female),
            sexes(Sex::Male)
        )));
    }
    Ok(())
}
