//! Which built-in target a new face gets (`fat deidentify` without `--target`).
//!
//! An output keeps the source's pose, expressions, skin tone and mouth interior, so it is nearer
//! its source than the target's photo is: the target should be as far from the person as the pool
//! allows. When a face is first seen with usable landmarks, dlib's face recognizer (the one `fat
//! audit` judges with) embeds it in that frame; the face gets, among the targets that are free, the
//! one whose embedding is furthest from it, of the person's apparent sex by default (a linear
//! classifier on the embedding, trained on the London set: [`crate::builtin::SexClassifier`]).
//! Targets already used in the video go last, so that two people of one video get two different
//! faces; a person who comes back (a new face id within [`SAME_PERSON`] of one seen before) gets
//! the target they had, when it is free. Everything here is deterministic: the same frames give the
//! same choice, so the tracker's first pass and the run itself agree.
//!
//! Where the run can look ahead, the person is not judged on one frame (one frame of an Obama clip
//! is called female, every later one male): the tracker's first pass, and a short read of the
//! frames of a landmark file, embed each face in up to [`IDENTITY_SAMPLES`] of its first frames
//! with usable landmarks (every [`IDENTITY_EVERY`]th), and the choice takes their mean
//! ([`Chooser::with_identities`]). Without a look ahead (stdin, a pipe, `fat live`, `--one-pass`)
//! the face's first frame is all there is.
//!
//! Without the recognizer's model (`make deps` fetches it) or without usable landmarks at a face's
//! first frame, the choice falls back to the pool's order (the first free, unused target), and the
//! run warns once.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::{Arc, Mutex};

use crate::builtin::{Sex, SexClassifier};
use crate::frame::{ColorSpec, Yuv420};
use crate::recognize::{self, Embedding, FaceRecognizer};
use crate::Point;

/// Two embeddings nearer than this are taken for the same person coming back.
pub const SAME_PERSON: f64 = 0.5;

/// A face's identity is the mean embedding of at most this many of its first frames...
pub const IDENTITY_SAMPLES: usize = 8;
/// ... one every this many of its frames with usable landmarks (8 samples span 36 frames, 1.2 s at
/// 30 fps: a few expressions and head poses).
pub const IDENTITY_EVERY: usize = 5;

/// A face id and how many times before it was new to the landmark stage (a tracker gives a face's id
/// to the face of the next shot; a face forgotten and back is new again).
pub(crate) type Appearance = (i64, u32);

/// Each appearance's identity (its mean embedding), gathered before the run.
pub(crate) type Identities = BTreeMap<Appearance, Embedding>;

/// The embeddings of each face's first frames, gathered before the run (see the module docs).
#[derive(Debug, Default)]
pub(crate) struct IdentitySamples {
    /// Per appearance: how many usable frames were offered, and the embeddings taken.
    faces: BTreeMap<Appearance, (usize, Vec<Embedding>)>,
}

impl IdentitySamples {
    /// Whether the next usable frame of appearance `id` is to be embedded (and counts it).
    pub(crate) fn wants(&mut self, id: Appearance) -> bool {
        let (offered, taken) = self.faces.entry(id).or_default();
        let wanted = taken.len() < IDENTITY_SAMPLES && offered.is_multiple_of(IDENTITY_EVERY);
        *offered += 1;
        wanted
    }

    pub(crate) fn add(&mut self, id: Appearance, e: Embedding) {
        self.faces.entry(id).or_default().1.push(e);
    }

    /// Each appearance's mean embedding.
    pub(crate) fn means(&self) -> Identities {
        self.faces
            .iter()
            .filter_map(|(&id, (_, e))| recognize::mean(e).map(|m| (id, m)))
            .collect()
    }
}

/// The embedding of a face given by its 66 landmarks in `image` (`None` when it cannot be cut from
/// the frame or the recognizer fails).
pub(crate) fn embed_face(
    r: &mut FaceRecognizer,
    image: &Yuv420,
    color: ColorSpec,
    points: &[Point],
) -> Option<Embedding> {
    let face: [Point; 68] = crate::landmarks::to_ibug68(points).try_into().ok()?;
    r.embed_frame(image, color, &face, None).ok().flatten()
}

/// Which targets a face may get, by apparent sex (`--target-sex`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SexPolicy {
    /// The person's own apparent sex (the default).
    #[default]
    Match,
    /// Any target, whatever its sex.
    Any,
    /// Only female targets.
    Female,
    /// Only male targets.
    Male,
}

/// What the choice needs of each target, in the run's target order.
#[derive(Debug, Clone)]
pub struct ChooserSpec {
    pub targets: Vec<(Embedding, Sex)>,
    pub classifier: SexClassifier,
    pub policy: SexPolicy,
}

/// One choice, for the report.
#[derive(Debug, Clone, PartialEq)]
pub struct Choice {
    pub face: i64,
    pub target: usize,
    /// The recognizer's distance from the person to the target (`None`: chosen without an
    /// embedding).
    pub distance: Option<f64>,
    /// The person's apparent sex, when embedded.
    pub sex: Option<Sex>,
}

/// The per-run chooser (see the module docs).
pub(crate) struct Chooser {
    spec: ChooserSpec,
    recognizer: Option<FaceRecognizer>,
    color: ColorSpec,
    used: BTreeSet<usize>,
    people: Vec<(Embedding, usize)>,
    /// Identities gathered before the run (used instead of the face's first frame).
    known: Identities,
    /// Samples being gathered (the first pass's chooser), when `sampling`.
    samples: IdentitySamples,
    sampling: bool,
    /// Where the choices are recorded (read by the run after its threads are joined).
    record: Arc<Mutex<Vec<Choice>>>,
}

impl Chooser {
    pub(crate) fn new(
        spec: ChooserSpec,
        recognizer: Option<FaceRecognizer>,
        color: ColorSpec,
        record: Arc<Mutex<Vec<Choice>>>,
    ) -> Chooser {
        Chooser {
            spec,
            recognizer,
            color,
            used: BTreeSet::new(),
            people: Vec::new(),
            known: BTreeMap::new(),
            samples: IdentitySamples::default(),
            sampling: false,
            record,
        }
    }

    /// Chooses for these faces from their identity here rather than from their first frame.
    pub(crate) fn with_identities(mut self, known: Identities) -> Chooser {
        self.known = known;
        self
    }

    /// Gathers identities from the frames offered ([`Chooser::sample`]).
    pub(crate) fn sampling(mut self) -> Chooser {
        self.sampling = true;
        self
    }

    /// Offers a usable frame of appearance `id` for its identity ([`IdentitySamples`]).
    pub(crate) fn sample(&mut self, id: Appearance, image: &Yuv420, points: &[Point]) {
        if !self.sampling || self.recognizer.is_none() || !self.samples.wants(id) {
            return;
        }
        if let Some(e) = self.embed(image, points) {
            self.samples.add(id, e);
        }
    }

    /// The identities sampled so far.
    pub(crate) fn identities(&self) -> Identities {
        self.samples.means()
    }

    /// The embedding of a face given by its 66 landmarks in `image` (`None` without the model or
    /// when the face cannot be cut from the frame).
    fn embed(&mut self, image: &Yuv420, points: &[Point]) -> Option<Embedding> {
        let r = self.recognizer.as_mut()?;
        embed_face(r, image, self.color, points)
    }

    /// The target for the face new in this frame (`seen`: its id and appearance) among `free`
    /// (`None` when none is free), from its identity gathered before the run, else from its
    /// landmarks in this frame when they are usable.
    pub(crate) fn choose(
        &mut self,
        seen: Appearance,
        image: &Yuv420,
        points: Option<&[Point]>,
        free: &BTreeSet<usize>,
    ) -> Option<usize> {
        let id = seen.0;
        // Known before the run; else this frame's, which a sampling chooser has just taken.
        let sampled = self.samples.faces.get(&seen).and_then(|(_, e)| e.first());
        let identity = match self.known.get(&seen).or(sampled) {
            Some(e) => Some(*e),
            None => points.and_then(|p| self.embed(image, p)),
        };
        let chosen = self.pick(identity.as_ref(), free)?;
        if let Some(e) = identity {
            self.people.push((e, chosen));
        }
        self.used.insert(chosen);
        let mut record = self.record.lock().unwrap_or_else(|e| e.into_inner());
        record.push(Choice {
            face: id,
            target: chosen,
            distance: identity
                .as_ref()
                .map(|e| recognize::distance(e, &self.spec.targets[chosen].0)),
            sex: identity.as_ref().map(|e| self.spec.classifier.classify(e)),
        });
        Some(chosen)
    }

    /// The choice itself: same person back, else furthest allowed unused target, else any free.
    fn pick(&self, identity: Option<&Embedding>, free: &BTreeSet<usize>) -> Option<usize> {
        if free.is_empty() {
            return None;
        }
        let Some(e) = identity else {
            return free
                .iter()
                .copied()
                .find(|t| !self.used.contains(t))
                .or_else(|| free.first().copied());
        };
        if let Some(&(_, t)) = self
            .people
            .iter()
            .filter(|(p, t)| free.contains(t) && recognize::distance(p, e) < SAME_PERSON)
            .min_by(|a, b| recognize::distance(&a.0, e).total_cmp(&recognize::distance(&b.0, e)))
        {
            return Some(t);
        }
        let wanted = match self.spec.policy {
            SexPolicy::Any => None,
            SexPolicy::Female => Some(Sex::Female),
            SexPolicy::Male => Some(Sex::Male),
            SexPolicy::Match => Some(self.spec.classifier.classify(e)),
        };
        // Rank: allowed sex first, then unused, then the furthest; ties by index (deterministic).
        free.iter().copied().max_by(|&a, &b| {
            let key = |t: usize| {
                let (emb, sex) = &self.spec.targets[t];
                (
                    wanted.is_none_or(|w| w == *sex),
                    !self.used.contains(&t),
                    recognize::distance(emb, e),
                )
            };
            let (ka, kb) = (key(a), key(b));
            ka.0.cmp(&kb.0)
                .then(ka.1.cmp(&kb.1))
                .then(ka.2.total_cmp(&kb.2))
                .then(b.cmp(&a))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit(i: usize) -> Embedding {
        let mut e = [0.0f32; 128];
        e[i] = 1.0;
        e
    }

    fn spec(policy: SexPolicy) -> ChooserSpec {
        // Dimension 0 positive = female to the classifier.
        let mut weights = vec![0.0f32; 128];
        weights[0] = 1.0;
        ChooserSpec {
            targets: vec![
                (unit(1), Sex::Female),
                (unit(2), Sex::Male),
                (unit(3), Sex::Female),
                (unit(4), Sex::Male),
            ],
            classifier: SexClassifier {
                weights,
                bias: -0.5,
                loo_accuracy: 1.0,
                neutral_accuracy: 1.0,
            },
            policy,
        }
    }

    fn chooser(policy: SexPolicy) -> Chooser {
        Chooser::new(spec(policy), None, ColorSpec::default(), Default::default())
    }

    fn person(female: bool, near: usize) -> Embedding {
        // Near target `near`'s embedding (dimension near + 1), with the sex in dimension 0.
        let mut e = [0.0f32; 128];
        e[0] = if female { 1.0 } else { 0.0 };
        e[near + 1] = 0.9;
        e
    }

    #[test]
    fn furthest_target_of_the_same_sex() {
        let c = chooser(SexPolicy::Match);
        let free: BTreeSet<usize> = (0..4).collect();
        // A woman near female target 0: she gets the other female target, 2.
        assert_eq!(c.pick(Some(&person(true, 0)), &free), Some(2));
        // A man near male target 3: he gets male target 1.
        assert_eq!(c.pick(Some(&person(false, 3)), &free), Some(1));
    }

    #[test]
    fn policy_overrides_the_persons_sex() {
        let c = chooser(SexPolicy::Male);
        let free: BTreeSet<usize> = (0..4).collect();
        let t = c.pick(Some(&person(true, 1)), &free).unwrap();
        assert_eq!(c.spec.targets[t].1, Sex::Male);
        assert_eq!(t, 3, "the male target further from her");
        let any = chooser(SexPolicy::Any);
        // With any sex, the furthest of all: everything but the near one is at the same distance,
        // so the lowest index among the furthest.
        assert_eq!(any.pick(Some(&person(true, 0)), &free), Some(1));
    }

    #[test]
    fn two_people_get_two_targets_and_a_returning_person_their_own() {
        let mut c = chooser(SexPolicy::Match);
        let mut free: BTreeSet<usize> = (0..4).collect();
        let a = person(true, 0);
        let ta = c.pick(Some(&a), &free).unwrap();
        c.people.push((a, ta));
        c.used.insert(ta);
        free.remove(&ta);
        // A second woman near target 2 cannot get it... and target 0 is nearer her than unused
        // male targets only by sex: she gets female target 0 (the only free female one).
        let b = person(true, 2);
        let tb = c.pick(Some(&b), &free).unwrap();
        assert_ne!(ta, tb);
        assert_eq!(tb, 0);
        // The first woman leaves (her target is freed) and comes back under a new id.
        free.insert(ta);
        free.remove(&tb);
        let mut back = a;
        back[5] = 0.1;
        assert_eq!(c.pick(Some(&back), &free), Some(ta));
    }

    #[test]
    fn identity_samples_take_every_fifth_usable_frame_up_to_eight_and_average_them() {
        // Each frame wanted is embedded (an embedding that fails is not counted).
        let mut s = IdentitySamples::default();
        let taken: Vec<usize> = (0..60)
            .filter(|&k| {
                let w = s.wants((0, 0));
                if w {
                    s.add((0, 0), unit(k % 2));
                }
                w
            })
            .collect();
        assert_eq!((IDENTITY_SAMPLES, IDENTITY_EVERY), (8, 5));
        assert_eq!(taken, [0, 5, 10, 15, 20, 25, 30, 35]);
        // Another appearance of the same id is counted apart: its first frame is wanted.
        assert!(s.wants((0, 1)));
        s.add((0, 1), unit(3));
        let m = s.means();
        // Frames 0, 10, 20, 30 gave unit(0), the others unit(1).
        assert_eq!((m[&(0, 0)][0], m[&(0, 0)][1]), (0.5, 0.5));
        assert_eq!(m[&(0, 1)], unit(3));
    }

    #[test]
    fn a_known_identity_is_chosen_for_instead_of_the_first_frame() {
        // Without a recognizer the first frame cannot be embedded: only the known identity (a
        // man near male target 3) can make the choice male target 1 rather than the pool's order.
        let known: Identities = [((7, 0), person(false, 3))].into_iter().collect();
        let mut c = chooser(SexPolicy::Match).with_identities(known);
        let free: BTreeSet<usize> = (0..4).collect();
        let img = Yuv420::new(16, 16);
        assert_eq!(c.choose((7, 0), &img, None, &free), Some(1));
        // Its next appearance has no known identity: the pool's order (first unused).
        assert_eq!(c.choose((7, 1), &img, None, &free), Some(0));
    }

    #[test]
    fn used_targets_go_last_and_none_free_is_none() {
        let mut c = chooser(SexPolicy::Any);
        c.used.insert(0);
        let free: BTreeSet<usize> = [0, 1].into_iter().collect();
        assert_eq!(c.pick(None, &free), Some(1));
        let only_used: BTreeSet<usize> = [0].into_iter().collect();
        assert_eq!(c.pick(None, &only_used), Some(0));
        assert_eq!(c.pick(Some(&person(true, 0)), &BTreeSet::new()), None);
    }
}
