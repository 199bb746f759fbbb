//! A synthetic CK+-layout training set: [`Identity::random`] subjects, each with a few posed
//! sequences that ramp from neutral to an apex ([`onset`]), written exactly as CK+ is distributed
//! (`cohn-kanade-images/S001/001/S001_001_00000001.png`, `Landmarks/S001/001/…_landmarks.txt`).
//!
//! The expression-driven appearance depends on the person through [`Identity::wrinkle`] (the depth
//! of the renderer's expression lines, visible faintly in the neutral face), so the set is a test
//! bed for the personalized regression (see docs/ARCHITECTURE.md, 'The regressions'): the writer
//! spreads `wrinkle` evenly from young to old (stratified over the subjects) instead of leaving the
//! span to chance on a small set.
//!
//! Besides the CK+ folders it writes `synth_info.csv` (subject, sequence, apex intensities, wrinkle):
//! ground truth for evaluation, ignored by the dataset reader.

use std::io::{BufWriter, Write as _};
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{landmarks68, onset, render, Expression, Identity, Pose};

/// Sizes of a synthetic CK+ set. [`CkSpec::default`] is CK-like: 640×490 images, 3–6 sequences of
/// 8–15 frames per subject, about one subject in four in colour (CK+ mixes grey and colour).
#[derive(Clone, Debug, PartialEq)]
pub struct CkSpec {
    pub subjects: usize,
    pub seed: u64,
    pub width: u32,
    pub height: u32,
    /// Sequences per subject, inclusive range (at most 6: the number of apex kinds).
    pub sequences: (usize, usize),
    /// Frames per sequence, inclusive range (the first frame is neutral).
    pub frames: (usize, usize),
    /// Fraction of the subjects written as RGB PNGs; the rest are 8-bit grey.
    pub colour_fraction: f64,
}

impl Default for CkSpec {
    fn default() -> CkSpec {
        CkSpec {
            subjects: 100,
            seed: 0,
            width: 640,
            height: 490,
            sequences: (3, 6),
            frames: (8, 15),
            colour_fraction: 0.25,
        }
    }
}

/// What was written.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct WriteSummary {
    pub subjects: usize,
    pub sequences: usize,
    pub images: usize,
    /// Each subject's `Identity::wrinkle`, in subject order (S001 first).
    pub wrinkles: Vec<f64>,
}

/// The apex kinds a sequence can show; a subject gets a random subset, in random order.
const APEX_KINDS: [&str; 6] = [
    "smile",
    "brow_raise",
    "frown",
    "surprise",
    "smile_open",
    "frown_blink",
];

fn apex(kind: &str, rng: &mut impl Rng) -> Expression {
    let mut a = || rng.gen_range(0.7..1.0);
    let mut e = Expression::default();
    match kind {
        "smile" => e.smile = a(),
        "brow_raise" => e.brow_raise = a(),
        "frown" => e.frown = a(),
        "surprise" => {
            e.brow_raise = a();
            e.jaw_open = a();
        }
        "smile_open" => {
            e.smile = a();
            e.jaw_open = 0.6 * a();
        }
        _ => {
            e.frown = a();
            e.blink = a();
        }
    }
    e
}

/// Writes a CK-like set of `subjects` subjects (see [`CkSpec::default`]) into `dir`.
pub fn write_ck_dataset(
    dir: &Path,
    subjects: usize,
    seed: u64,
    progress: bool,
) -> Result<WriteSummary, std::io::Error> {
    write_ck_dataset_with(
        dir,
        &CkSpec {
            subjects,
            seed,
            ..CkSpec::default()
        },
        progress,
    )
}

/// One sequence, drawn up front so that the output does not depend on thread scheduling.
struct SeqPlan {
    name: String,
    kind: &'static str,
    apex: Expression,
    pose: Pose,
    frames: usize,
}

struct SubjectPlan {
    name: String,
    id: Identity,
    colour: bool,
    sequences: Vec<SeqPlan>,
}

fn plan(spec: &CkSpec) -> Vec<SubjectPlan> {
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
    let n = spec.subjects;
    // Stratified ages: one subject per 1/n slice of [0, 1), in random order.
    let mut slots: Vec<usize> = (0..n).collect();
    slots.shuffle(&mut rng);
    let base = Pose::framing(spec.width, spec.height);
    let (smin, smax) = (
        spec.sequences.0.clamp(1, APEX_KINDS.len()),
        spec.sequences.1.clamp(1, APEX_KINDS.len()),
    );
    let (fmin, fmax) = (spec.frames.0.max(2), spec.frames.1.max(2));
    (0..n)
        .map(|i| {
            let mut id = Identity::random(&mut rng);
            id.wrinkle = (slots[i] as f64 + rng.gen_range(0.0..1.0)) / n as f64;
            let colour = rng.gen_bool(spec.colour_fraction.clamp(0.0, 1.0));
            let count = rng.gen_range(smin.min(smax)..=smax.max(smin));
            let mut kinds = APEX_KINDS.to_vec();
            kinds.shuffle(&mut rng);
            let sequences = kinds[..count]
                .iter()
                .enumerate()
                .map(|(k, &kind)| SeqPlan {
                    name: format!("{:03}", k + 1),
                    kind,
                    apex: apex(kind, &mut rng),
                    // A degree or two of roll, a few px of shift, a percent or two of scale.
                    pose: Pose {
                        angle: rng.gen_range(-2.0f64..2.0).to_radians(),
                        scale: base.scale * rng.gen_range(0.98..1.02),
                        cx: base.cx + rng.gen_range(-4.0..4.0),
                        cy: base.cy + rng.gen_range(-4.0..4.0),
                    },
                    frames: rng.gen_range(fmin.min(fmax)..=fmax.max(fmin)),
                })
                .collect();
            SubjectPlan {
                name: format!("S{:03}", i + 1),
                id,
                colour,
                sequences,
            }
        })
        .collect()
}

/// `%.7e` as C prints it (`3.2153000e+02`), the notation of CK+ landmark files.
fn c_exp(x: f64) -> String {
    let s = format!("{x:.7e}");
    match s.split_once('e') {
        Some((m, e)) => {
            let e: i32 = e.parse().unwrap_or(0);
            let sign = if e < 0 { '-' } else { '+' };
            format!("{m}e{sign}{:02}", e.abs())
        }
        None => s,
    }
}

fn write_landmarks(path: &Path, pts: &[[f64; 2]]) -> std::io::Result<()> {
    let mut w = BufWriter::new(std::fs::File::create(path)?);
    for p in pts {
        writeln!(w, "   {}   {}", c_exp(p[0]), c_exp(p[1]))?;
    }
    w.flush()
}

fn write_png(path: &Path, img: &image::RgbImage, colour: bool) -> std::io::Result<()> {
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    use image::ImageEncoder as _;
    let file = BufWriter::new(std::fs::File::create(path)?);
    // Fast compression: encoding dominates the writer's time otherwise.
    let enc = PngEncoder::new_with_quality(file, CompressionType::Fast, FilterType::Adaptive);
    let (w, h) = img.dimensions();
    let res = if colour {
        enc.write_image(img.as_raw(), w, h, image::ExtendedColorType::Rgb8)
    } else {
        let grey: Vec<u8> = img
            .as_raw()
            .chunks_exact(3)
            .map(|p| {
                (0.299 * p[0] as f64 + 0.587 * p[1] as f64 + 0.114 * p[2] as f64)
                    .round()
                    .clamp(0.0, 255.0) as u8
            })
            .collect();
        enc.write_image(&grey, w, h, image::ExtendedColorType::L8)
    };
    res.map_err(|e| std::io::Error::other(format!("{}: {e}", path.display())))
}

fn write_subject(
    dir: &Path,
    spec: &CkSpec,
    s: &SubjectPlan,
    done: &dyn Fn(),
) -> std::io::Result<()> {
    for q in &s.sequences {
        let img_dir = dir.join("cohn-kanade-images").join(&s.name).join(&q.name);
        let lm_dir = dir.join("Landmarks").join(&s.name).join(&q.name);
        std::fs::create_dir_all(&img_dir)?;
        std::fs::create_dir_all(&lm_dir)?;
        for (f, ex) in onset(&q.apex, q.frames).iter().enumerate() {
            let stem = format!("{}_{}_{:08}", s.name, q.name, f + 1);
            let img = render(&s.id, ex, &q.pose, spec.width, spec.height);
            write_png(&img_dir.join(format!("{stem}.png")), &img, s.colour)?;
            write_landmarks(
                &lm_dir.join(format!("{stem}_landmarks.txt")),
                &landmarks68(&s.id, ex, &q.pose),
            )?;
            done();
        }
    }
    Ok(())
}

/// Writes the set described by `spec` into `dir` (created if needed), rendering subjects on the
/// machine's cores. The output is a function of `spec` alone.
pub fn write_ck_dataset_with(
    dir: &Path,
    spec: &CkSpec,
    progress: bool,
) -> Result<WriteSummary, std::io::Error> {
    let plans = plan(spec);
    std::fs::create_dir_all(dir)?;
    let mut info = BufWriter::new(std::fs::File::create(dir.join("synth_info.csv"))?);
    writeln!(
        info,
        "subject,sequence,expression,smile,jaw_open,brow_raise,frown,blink,wrinkle,colour"
    )?;
    let mut summary = WriteSummary::default();
    for s in &plans {
        for q in &s.sequences {
            let a = &q.apex;
            writeln!(
                info,
                "{},{},{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{}",
                s.name,
                q.name,
                q.kind,
                a.smile,
                a.jaw_open,
                a.brow_raise,
                a.frown,
                a.blink,
                s.id.wrinkle,
                s.colour
            )?;
            summary.sequences += 1;
            summary.images += q.frames;
        }
        summary.wrinkles.push(s.id.wrinkle);
    }
    info.flush()?;
    summary.subjects = plans.len();

    let bar = if progress {
        let pb = indicatif::ProgressBar::new(summary.images as u64);
        pb.set_style(
            indicatif::ProgressStyle::with_template(
                "{msg} [{bar:40}] {pos}/{len} images ({elapsed}, eta {eta})",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        pb.set_draw_target(indicatif::ProgressDrawTarget::stderr());
        pb.set_message("writing");
        Some(pb)
    } else {
        None
    };
    let threads = std::thread::available_parallelism()
        .map_or(2, |n| n.get())
        .clamp(1, 8)
        .min(plans.len().max(1));
    let next = AtomicUsize::new(0);
    let first_error: Mutex<Option<std::io::Error>> = Mutex::new(None);
    let done = || {
        if let Some(pb) = &bar {
            pb.inc(1);
        }
    };
    std::thread::scope(|scope| {
        for _ in 0..threads {
            scope.spawn(|| loop {
                let failed = first_error.lock().map_or(true, |e| e.is_some());
                let i = next.fetch_add(1, Ordering::Relaxed);
                if failed || i >= plans.len() {
                    break;
                }
                if let Err(e) = write_subject(dir, spec, &plans[i], &done) {
                    if let Ok(mut slot) = first_error.lock() {
                        slot.get_or_insert(e);
                    }
                }
            });
        }
    });
    if let Some(pb) = &bar {
        pb.finish_and_clear();
    }
    match first_error.into_inner() {
        Ok(Some(e)) => Err(e),
        Ok(None) => Ok(summary),
        Err(_) => Err(std::io::Error::other("a writer thread panicked")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn c_exp_matches_printf() {
        assert_eq!(c_exp(321.53), "3.2153000e+02");
        assert_eq!(c_exp(0.0125), "1.2500000e-02");
        assert_eq!(c_exp(0.0), "0.0000000e+00");
        assert_eq!(c_exp(-7.5), "-7.5000000e+00");
    }

    #[test]
    fn plan_spans_ages_and_is_deterministic() {
        let spec = CkSpec {
            subjects: 20,
            seed: 3,
            ..CkSpec::default()
        };
        let a = plan(&spec);
        let b = plan(&spec);
        let mut w: Vec<f64> = a.iter().map(|s| s.id.wrinkle).collect();
        assert_eq!(w, b.iter().map(|s| s.id.wrinkle).collect::<Vec<_>>());
        w.sort_by(f64::total_cmp);
        // Stratified: the k-th youngest lies in the k-th twentieth.
        for (k, x) in w.iter().enumerate() {
            assert!(
                *x >= k as f64 / 20.0 && *x < (k + 1) as f64 / 20.0,
                "{k}: {x}"
            );
        }
        for s in &a {
            assert!((3..=6).contains(&s.sequences.len()));
            for q in &s.sequences {
                assert!((8..=15).contains(&q.frames));
                assert!(q.pose.angle.abs() <= 2f64.to_radians());
            }
        }
    }
}
