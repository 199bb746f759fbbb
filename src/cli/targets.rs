//! `fat targets`: the built-in targets (face averages of the London set, `src/builtin/`): list
//! them (the default), or build the pool from the London set (`fat targets build`).

use std::path::PathBuf;

use clap::Subcommand;

use fat::builtin::build::{ModelChoice, Options};

#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub command: Option<Sub>,
    /// The list as JSON (without a subcommand).
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Subcommand)]
pub enum Sub {
    /// List the built-in targets: name, sex, ages, contributors, distance to the London photos.
    List {
        /// As JSON.
        #[arg(long)]
        json: bool,
    },
    /// Build the pool from the London set: face averages whose contributors are chosen by
    /// measurement, each at least 0.65 from every London photo by dlib's face recognizer.
    Build(BuildArgs),
}

#[derive(Debug, clap::Args)]
pub struct BuildArgs {
    /// The London set's folder (manifest.csv, NNN_neutral.jpg, NNN_smile.jpg, .pts).
    #[arg(long)]
    pub london: PathBuf,
    /// The pool's folder to write (new, empty, or a pool written before: its files are replaced).
    #[arg(short, long)]
    pub output: PathBuf,
    /// The appearance model the targets are personalized with: `default` (the shipped one; direct
    /// warp while none ships), `none` (direct warp), or a `.fatm` file.
    #[arg(long, default_value = "default")]
    pub model: String,
    /// The number of age bands (at least 12), split between the sexes, one target each; a band
    /// that finds no group far enough is skipped, and the build fails under 12 targets.
    #[arg(long, default_value_t = 16)]
    pub count: usize,
    /// The distance to every London photo that the search aims at (at least 0.65 ships).
    #[arg(long, default_value_t = 0.66)]
    pub aim: f64,
    /// The distance to every London photo that a target must reach to be kept (at least the 0.65
    /// that the tests check).
    #[arg(long, default_value_t = 0.65)]
    pub accept: f64,
    /// The distance to the targets chosen before that the search aims at.
    #[arg(long, default_value_t = 0.25)]
    pub separation: f64,
    /// The search's seed (the build is deterministic for a seed).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Groups evaluated at most per target (and band width) before the band is widened.
    #[arg(long, default_value_t = 300)]
    pub budget: usize,
    /// Threads (recognizers) to evaluate groups on (default: the cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// dlib's face recognition model (default: where `fat audit` looks for it).
    #[arg(long)]
    pub recognizer: Option<PathBuf>,
}

pub fn run(a: Args, quiet: bool) -> anyhow::Result<()> {
    match a.command {
        None => list(a.json),
        Some(Sub::List { json }) => list(json || a.json),
        Some(Sub::Build(b)) => build(b, quiet),
    }
}

fn list(json: bool) -> anyhow::Result<()> {
    let pool = fat::builtin::pool()?;
    if json {
        let rows: Vec<serde_json::Value> = pool
            .targets
            .iter()
            .map(|e| {
                serde_json::json!({
                    "name": e.name,
                    "sex": e.sex,
                    "ages": [e.ages.0, e.ages.1],
                    "contributors": e.contributors.len(),
                    "min_distance": e.min_distance,
                    "smile_min_distance": e.smile_min_distance,
                })
            })
            .collect();
        println!("{}", serde_json::to_string_pretty(&rows)?);
        return Ok(());
    }
    println!(
        "{:<8} {:<7} {:<7} {:>12} {:>13}",
        "name", "sex", "ages", "contributors", "min distance"
    );
    for e in &pool.targets {
        println!(
            "{:<8} {:<7} {:<7} {:>12} {:>13.3}",
            e.name,
            format!("{:?}", e.sex).to_lowercase(),
            format!("{}-{}", e.ages.0, e.ages.1),
            e.contributors.len(),
            e.min_distance
        );
    }
    println!(
        "{} targets: face averages of the London set ({}; the images were averaged). min \
         distance: dlib's recognizer, to the nearest of its photos (0.6 = same person).",
        pool.targets.len(),
        fat::builtin::CREDIT
    );
    Ok(())
}

fn build(b: BuildArgs, quiet: bool) -> anyhow::Result<()> {
    if !b.london.is_dir() {
        anyhow::bail!(
            "--london {}: no such folder (expected the London set: manifest.csv and its photos)",
            b.london.display()
        );
    }
    if !(0.65..=1.5).contains(&b.accept) || b.aim < b.accept || b.aim > 1.5 {
        anyhow::bail!(
            "invalid --accept {} / --aim {} (expected 0.65 <= accept <= aim <= 1.5)",
            b.accept,
            b.aim
        );
    }
    if !(0.0..=1.5).contains(&b.separation) {
        anyhow::bail!("invalid --separation {} (expected 0 ..= 1.5)", b.separation);
    }
    if b.count < 12 || b.count > 40 {
        anyhow::bail!("invalid --count {} (expected 12 ..= 40)", b.count);
    }
    let model = match b.model.as_str() {
        "default" => ModelChoice::Default,
        "none" => ModelChoice::None,
        p => ModelChoice::Path(PathBuf::from(p)),
    };
    let threads = b
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .clamp(1, 64);
    let o = Options {
        london: b.london,
        out: b.output,
        model,
        count: b.count,
        aim: b.aim,
        accept: b.accept,
        separation: b.separation,
        seed: b.seed,
        budget: b.budget.max(1),
        threads,
        recognizer: b.recognizer,
    };
    let say = |m: &str| {
        if !quiet {
            eprintln!("fat targets build: {m}");
        }
    };
    let r = fat::builtin::build::build(&o, &say)?;
    let n = r.pool.targets.len();
    let off: Vec<f64> = (0..n)
        .flat_map(|i| (0..n).filter(move |&j| j != i).map(move |j| (i, j)))
        .map(|(i, j)| r.pairwise[i][j])
        .collect();
    let min_pair = off.iter().copied().fold(f64::INFINITY, f64::min);
    println!(
        "{:<8} {:<7} {:<7} {:>4} {:>8} {:>8} {:>9}  contributors",
        "name", "sex", "ages", "n", "min d", "smile d", "nearest t"
    );
    for (i, e) in r.pool.targets.iter().enumerate() {
        let nearest = (0..n)
            .filter(|&j| j != i)
            .map(|j| r.pairwise[i][j])
            .fold(f64::INFINITY, f64::min);
        println!(
            "{:<8} {:<7} {:<7} {:>4} {:>8.3} {:>8.3} {:>9.3}  {}",
            e.name,
            format!("{:?}", e.sex).to_lowercase(),
            format!("{}-{}", e.ages.0, e.ages.1),
            e.contributors.len(),
            e.min_distance,
            e.smile_min_distance.unwrap_or(f64::NAN),
            nearest,
            e.contributors.join(" ")
        );
    }
    let c = &r.pool.sex_classifier;
    println!(
        "{n} targets in {} ({:.2} MB), {} groups evaluated, {:.0} s; pairwise distances between \
         targets: min {min_pair:.3}; sex classifier: {:.3} leave-one-person-out, {:.3} on the \
         neutrals; appearance: {}",
        o.out.display(),
        r.bytes as f64 / 1e6,
        r.evaluations,
        r.seconds,
        c.loo_accuracy,
        c.neutral_accuracy,
        r.model
    );
    Ok(())
}
