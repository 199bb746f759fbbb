//! Choosing the contributors of each average by measurement.
//!
//! Why a search: an average is a typical face, near everyone. Which people go into it decides
//! whether it is recognized as one of them (a dominant or very typical contributor) or as somebody
//! else of the set, and the count alone does not: averages of nine or ten women still left one
//! contributor at 0.56–0.59 in the design-time measurement. So every candidate group is averaged,
//! the average is built into the very target that will be written, and its face is embedded by the
//! recognizer and compared with every London photo (all of them, not only the contributors).
//!
//! The search, per target (a sex and an age band): start from a group of the band's least used
//! people (seeded choice), then repeatedly try a few changes of the group — swap out the
//! contributor nearest to the average, swap a random one, add one, drop the nearest — evaluated in
//! parallel, and keep the best, until the average is at least `aim` from every London photo and
//! `separation` from the targets already chosen. The score is the smaller of the two margins.

use image::RgbImage;
use rand::seq::SliceRandom;
use rand::Rng;

use super::average::{average, Face, Frame};
use super::london::Person;
use super::BuiltinError;
use crate::recognize::{distance, Embedding, Face68, FaceRecognizer};
use crate::target::Target;

/// The smallest and largest group.
pub const MIN_GROUP: usize = 4;
pub const MAX_GROUP: usize = 10;

/// An evaluated group.
#[derive(Debug, Clone)]
pub struct Candidate {
    /// Indices into the people, sorted.
    pub group: Vec<usize>,
    pub average: RgbImage,
    pub points: Vec<crate::Point>,
    pub embedding: Embedding,
    /// The smallest distance to any London photo, and whose photo that is.
    pub min_distance: f64,
    pub nearest: usize,
    /// The smallest distance to the targets chosen before (∞ when none).
    pub to_targets: f64,
}

impl Candidate {
    pub fn score(&self, aim: f64, separation: f64) -> f64 {
        (self.min_distance - aim).min(self.to_targets - separation)
    }
}

/// The embedding of a face at 68 landmarks in an RGB image.
pub fn embed(
    rec: &mut FaceRecognizer,
    img: &RgbImage,
    points: &[crate::Point],
) -> Result<Embedding, BuiltinError> {
    let face: Face68 = points
        .try_into()
        .map_err(|_| BuiltinError::Invalid(format!("{} landmarks, expected 68", points.len())))?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let found = rec
        .embed_rgb(img.as_raw(), w, h, &[face], None)
        .map_err(|e| BuiltinError::Invalid(e.to_string()))?;
    Ok(found[0])
}

/// The embedding of a target's face as it ships: its photo at its 66 landmarks (as 68).
pub fn embed_target(rec: &mut FaceRecognizer, t: &Target) -> Result<Embedding, BuiltinError> {
    embed(rec, &t.photo, &crate::landmarks::to_ibug68(&t.neutral))
}

/// What every evaluation compares with.
pub struct World<'a> {
    pub people: &'a [Person],
    /// Every London photo's embedding and whose it is.
    pub photos: &'a [(Embedding, usize)],
    pub frame: Frame,
}

/// The smallest distance from `e` to any London photo, and whose it is.
pub fn nearest(e: &Embedding, photos: &[(Embedding, usize)]) -> (f64, usize) {
    photos.iter().map(|(p, who)| (distance(e, p), *who)).fold(
        (f64::INFINITY, usize::MAX),
        |a, b| if b.0 < a.0 { b } else { a },
    )
}

fn evaluate(
    world: &World,
    rec: &mut FaceRecognizer,
    group: &[usize],
    chosen: &[Embedding],
) -> Result<Candidate, BuiltinError> {
    let faces: Vec<Face> = group
        .iter()
        .map(|&i| Face {
            photo: &world.people[i].neutral.image,
            points: &world.people[i].neutral.points,
        })
        .collect();
    let avg = average(&faces, &world.frame, None)?;
    // The whole frame holds the recognizer's chip, so this is the embedding of the target's crop
    // too (the writer measures the written files again).
    let embedding = embed(rec, &avg.image, &avg.points)?;
    let (min_distance, nearest) = nearest(&embedding, world.photos);
    let to_targets = chosen
        .iter()
        .map(|c| distance(&embedding, c))
        .fold(f64::INFINITY, f64::min);
    Ok(Candidate {
        group: group.to_vec(),
        average: avg.image,
        points: avg.points,
        embedding,
        min_distance,
        nearest,
        to_targets,
    })
}

/// Evaluates `groups` on as many threads as there are recognizers.
pub fn evaluate_all(
    world: &World,
    recs: &mut [FaceRecognizer],
    groups: &[Vec<usize>],
    chosen: &[Embedding],
) -> Result<Vec<Candidate>, BuiltinError> {
    let per = groups.len().div_ceil(recs.len().max(1)).max(1);
    let results: Vec<Result<Vec<Candidate>, BuiltinError>> = std::thread::scope(|s| {
        let handles: Vec<_> = recs
            .iter_mut()
            .zip(groups.chunks(per))
            .map(|(rec, chunk)| {
                s.spawn(move || {
                    chunk
                        .iter()
                        .map(|g| evaluate(world, rec, g, chosen))
                        .collect::<Result<Vec<_>, _>>()
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(BuiltinError::Invalid("an evaluation panicked".into())))
            })
            .collect()
    });
    let mut out = Vec::with_capacity(groups.len());
    for r in results {
        out.extend(r?);
    }
    Ok(out)
}

/// What the search of one target is asked.
pub struct Goal<'a> {
    /// The people it may use (indices), all of one sex.
    pub band: &'a [usize],
    /// How often each person was used by the targets chosen before (to spread them).
    pub used: &'a [usize],
    pub aim: f64,
    pub separation: f64,
    /// Evaluations at most.
    pub budget: usize,
    /// Changes tried at each step (a multiple of the threads).
    pub tries_per_step: usize,
    /// Steps without progress before the search starts again from a new group.
    pub patience: usize,
}

/// Searches a group for one target; returns the best candidate found (which may miss the goal)
/// and the number of evaluations.
pub fn search(
    world: &World,
    recs: &mut [FaceRecognizer],
    goal: &Goal,
    chosen: &[Embedding],
    rng: &mut impl Rng,
) -> Result<(Candidate, usize), BuiltinError> {
    if goal.band.len() < MIN_GROUP + 1 {
        return Err(BuiltinError::Invalid(format!(
            "an age band of {} people (at least {} are needed)",
            goal.band.len(),
            MIN_GROUP + 1
        )));
    }
    let score = |c: &Candidate| c.score(goal.aim, goal.separation);
    let mut evaluations = 0;
    let mut best: Option<Candidate> = None;
    while evaluations < goal.budget {
        // A start: the least used people of the band, in a seeded order.
        let mut order = goal.band.to_vec();
        order.shuffle(rng);
        order.sort_by_key(|&i| goal.used[i]);
        let n = rng.gen_range(MIN_GROUP..=7).min(order.len() - 1);
        let mut g = order[..n].to_vec();
        g.sort_unstable();
        let mut current = evaluate_all(world, recs, &[g], chosen)?.remove(0);
        evaluations += 1;
        let mut stale = 0;
        while stale < goal.patience && evaluations < goal.budget && score(&current) < 0.0 {
            let tries: Vec<Vec<usize>> = (0..goal.tries_per_step)
                .filter_map(|k| neighbour(&current, world, goal, k, rng))
                .collect();
            if tries.is_empty() {
                break;
            }
            evaluations += tries.len();
            let step = evaluate_all(world, recs, &tries, chosen)?
                .into_iter()
                .max_by(|a, b| score(a).total_cmp(&score(b)));
            match step {
                Some(c) if score(&c) > score(&current) => {
                    current = c;
                    stale = 0;
                }
                _ => stale += 1,
            }
        }
        let done = score(&current) >= 0.0;
        if best.as_ref().is_none_or(|b| score(&current) > score(b)) {
            best = Some(current);
        }
        if done {
            break;
        }
    }
    let best = best.ok_or_else(|| BuiltinError::Invalid("no evaluation".into()))?;
    Ok((best, evaluations))
}

/// The neutral embedding of person `i` (the world's photos are each person's neutral, then smile).
fn own<'a>(world: &World<'a>, i: usize) -> &'a Embedding {
    &world.photos[2 * i].0
}

/// The `k`-th kind of change of `c`'s group (None when it cannot be made). The changes move the
/// average away from the London person nearest to it (the "hub"): the contributor most like the
/// hub leaves (the hub itself, when a contributor), and someone unlike the hub may join.
fn neighbour(
    c: &Candidate,
    world: &World,
    goal: &Goal,
    k: usize,
    rng: &mut impl Rng,
) -> Option<Vec<usize>> {
    let hub = own(world, c.nearest);
    let outside: Vec<usize> = goal
        .band
        .iter()
        .copied()
        .filter(|i| !c.group.contains(i))
        .collect();
    // The outside people unlike the hub: the farther half.
    let mut far = outside.clone();
    far.sort_by(|&a, &b| distance(own(world, b), hub).total_cmp(&distance(own(world, a), hub)));
    far.truncate(far.len().div_ceil(2).max(1));
    let like_hub = if c.group.contains(&c.nearest) {
        c.nearest
    } else {
        *c.group.iter().min_by(|&&a, &&b| {
            distance(own(world, a), hub).total_cmp(&distance(own(world, b), hub))
        })?
    };
    let mut g = c.group.clone();
    match k % 4 {
        0 => {
            g.retain(|&i| i != like_hub);
            g.push(*far.choose(rng)?);
        }
        1 => {
            let at = rng.gen_range(0..g.len());
            g[at] = *outside.choose(rng)?;
        }
        2 if g.len() < MAX_GROUP => g.push(*far.choose(rng)?),
        3 if g.len() > MIN_GROUP => g.retain(|&i| i != like_hub),
        _ => {
            g.retain(|&i| i != like_hub);
            g.push(*outside.choose(rng)?);
        }
    }
    g.sort_unstable();
    g.dedup();
    (g != c.group).then_some(g)
}
