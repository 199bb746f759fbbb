//! `fat train` and `fat eval`: the learning side.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context};

use fat::model::data;
use fat::model::eval::{evaluate, EvalConfig};
use fat::model::train::{train, Hyper, Prepared, Search};

/// What `fat train` and `fat eval` share: the dataset and the fit's settings.
#[derive(Debug, clap::Args)]
pub struct FitArgs {
    /// The dataset: a CK+ folder (cohn-kanade-images/, Landmarks/) or a manifest CSV (or a folder with
    /// manifest.csv).
    pub dataset: PathBuf,
    /// The rank k of the regressions (default: chosen by cross-validation among 5 and 10).
    #[arg(long)]
    pub rank: Option<usize>,
    /// The template's size in pixels across the face.
    #[arg(long, default_value_t = 112)]
    pub template_size: usize,
    /// Cross-validation folds over the training subjects.
    #[arg(long, default_value_t = 2)]
    pub folds: usize,
    /// ALS iterations (about 15; more overfit the training subjects).
    #[arg(long, default_value_t = 15)]
    pub iterations: usize,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Fix the Generic/Per-Spec ridge (× mean tr(G_i)/v) instead of cross-validating it.
    #[arg(long)]
    pub ridge: Option<f64>,
    /// Fix Personal's factor ridge instead of cross-validating it.
    #[arg(long)]
    pub personal_ridge: Option<f64>,
    /// Fix the shape kernel's bandwidth (× median distance; `inf` switches it off).
    #[arg(long)]
    pub shape_bandwidth: Option<f64>,
    /// Fix the appearance kernel's bandwidth (× median distance; `inf` switches it off).
    #[arg(long)]
    pub appearance_bandwidth: Option<f64>,
    /// What cross-validation minimizes: `rae` (Σ|y − ŷ|, the measure the evaluation reports) or
    /// `squared` (Σ‖y − ŷ‖², from the sufficient statistics alone).
    #[arg(long, value_enum, default_value_t = CvMetricArg::Rae)]
    pub cv_metric: CvMetricArg,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum CvMetricArg {
    Rae,
    Squared,
}

#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    #[command(flatten)]
    pub fit: FitArgs,
    /// The model file to write (.fatm).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Subjects (ids, comma-separated or repeated) left out of the training and of its template,
    /// so that the model can be checked on people it never saw; recorded in a --compact file.
    #[arg(long, value_delimiter = ',')]
    pub hold_out: Vec<String>,
    /// Write the compact form (format 2: only what personalizing a target needs, the large
    /// matrices quantized to 16 bits), as the shipped model is.
    #[arg(long)]
    pub compact: bool,
    /// The credit of the training data, stored in a --compact file (its licence may require one).
    #[arg(long, requires = "compact")]
    pub credit: Option<String>,
}

#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    #[command(flatten)]
    pub fit: FitArgs,
    /// Random half splits by subject.
    #[arg(long, default_value_t = 20)]
    pub repeats: usize,
    /// Redo the cross-validation on every split (slower; by default it is done on the first split).
    #[arg(long)]
    pub cv_every_split: bool,
    /// Write the table as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write the figures (Fig. 4 per-image RAE, Fig. 5 grid) into this folder.
    #[arg(long)]
    pub figures: Option<PathBuf>,
}

impl FitArgs {
    /// Checks the fit's flags (no I/O).
    fn validate(&self) -> anyhow::Result<()> {
        check(self.template_size, self.folds, self.iterations, self.rank)?;
        self.search().map(drop)
    }

    fn search(&self) -> anyhow::Result<Search> {
        let metric = match self.cv_metric {
            CvMetricArg::Rae => fat::model::train::CvMetric::Rae,
            CvMetricArg::Squared => fat::model::train::CvMetric::Squared,
        };
        search(
            self.folds,
            self.rank,
            [
                self.ridge,
                self.personal_ridge,
                self.shape_bandwidth,
                self.appearance_bandwidth,
            ],
        )
        .map(|s| Search { metric, ..s })
    }
}

impl TrainArgs {
    pub fn validate(&self) -> anyhow::Result<()> {
        self.fit.validate()?;
        if let Some(id) = self.hold_out.iter().find(|s| s.trim().is_empty()) {
            bail!("invalid --hold-out {id:?} (expected subject ids)");
        }
        Ok(())
    }
}

impl EvalArgs {
    pub fn validate(&self) -> anyhow::Result<()> {
        self.fit.validate()?;
        if self.repeats == 0 || self.repeats > 1000 {
            bail!("invalid --repeats {} (expected 1 ..= 1000)", self.repeats);
        }
        Ok(())
    }
}

fn check(
    template_size: usize,
    folds: usize,
    iterations: usize,
    rank: Option<usize>,
) -> anyhow::Result<()> {
    if !(32..=256).contains(&template_size) {
        bail!("invalid --template-size {template_size} (expected 32 ..= 256)");
    }
    if !(2..=20).contains(&folds) {
        bail!("invalid --folds {folds} (expected 2 ..= 20)");
    }
    if !(1..=200).contains(&iterations) {
        bail!("invalid --iterations {iterations} (expected 1 ..= 200)");
    }
    if let Some(k) = rank {
        if !(1..=50).contains(&k) {
            bail!("invalid --rank {k} (expected 1 ..= 50)");
        }
    }
    Ok(())
}

fn load(
    path: &std::path::Path,
    template_size: usize,
    held_out: &[String],
    quiet: bool,
) -> anyhow::Result<data::Dataset> {
    let t0 = Instant::now();
    let d = data::load_except(
        path,
        template_size,
        held_out,
        !quiet && super::stderr_is_terminal(),
    )
    .with_context(|| format!("reading the dataset {}", path.display()))?;
    if !held_out.is_empty() {
        eprintln!(
            "fat: held out of the training: {} subjects ({})",
            held_out.len(),
            held_out.join(", ")
        );
    }
    let s = &d.summary;
    eprintln!(
        "fat: {}: {} subjects, {} sequences, {} images read, {} skipped ({:.1} s); template d = {}",
        path.display(),
        s.subjects,
        s.sequences,
        s.images,
        s.skipped.len(),
        t0.elapsed().as_secs_f64(),
        d.template.d()
    );
    let mut reasons: std::collections::BTreeMap<&str, usize> = Default::default();
    for (_, why) in &s.skipped {
        *reasons.entry(why.as_str()).or_default() += 1;
    }
    for (why, n) in reasons {
        eprintln!("fat:   skipped {n}: {why}");
    }
    if d.subjects.len() < 4 {
        bail!(
            "{}: {} usable subjects; at least 4 are needed",
            path.display(),
            d.subjects.len()
        );
    }
    Ok(d)
}

fn search(folds: usize, rank: Option<usize>, fixed: [Option<f64>; 4]) -> anyhow::Result<Search> {
    let mut s = Search {
        folds,
        ..Search::default()
    };
    if let Some(k) = rank {
        s.ranks = vec![k];
    }
    let [ridge, personal_ridge, bx, by] = fixed;
    for (name, v) in [("--ridge", ridge), ("--personal-ridge", personal_ridge)] {
        if let Some(v) = v {
            if !(v > 0.0 && v.is_finite()) {
                bail!(
                    "invalid {name} {} (expected a positive number)",
                    super::num(v)
                );
            }
        }
    }
    for (name, v) in [("--shape-bandwidth", bx), ("--appearance-bandwidth", by)] {
        if let Some(v) = v {
            if v.is_nan() || v <= 0.0 {
                bail!(
                    "invalid {name} {} (expected a positive multiple of the median distance, or inf)",
                    super::num(v)
                );
            }
        }
    }
    if let Some(v) = ridge {
        s.ridges = vec![v];
    }
    if let Some(v) = personal_ridge {
        s.personal_ridges = vec![v];
    }
    let all = s.bandwidths.clone();
    if let Some(v) = bx {
        s.bandwidths = vec![v];
    }
    s.appearance_bandwidths = Some(by.map_or(all, |v| vec![v]));
    Ok(s)
}

pub fn run_train(a: TrainArgs, quiet: bool) -> anyhow::Result<()> {
    super::check_outputs(&[("-o", Some(a.output.as_path()))], &[&a.fit.dataset])?;
    let t0 = Instant::now();
    let d = load(&a.fit.dataset, a.fit.template_size, &a.hold_out, quiet)?;
    let prep = Prepared::new(&d);
    let base = Hyper {
        iterations: a.fit.iterations,
        ..Hyper::default()
    };
    let mut log = |m: String| {
        if !quiet {
            eprintln!("fat: {m}");
        }
    };
    let mut progress = |it: usize, e: f64| {
        if !quiet {
            eprintln!("fat: ALS iteration {it}: E = {e:.6e}");
        }
    };
    let name = a.fit.dataset.to_string_lossy().into_owned();
    let model = train(
        &d,
        &prep,
        &a.fit.search()?,
        base,
        a.fit.seed,
        &name,
        &mut log,
        &mut progress,
    )
    .with_context(|| format!("training on {}", a.fit.dataset.display()))?;
    if a.compact {
        let provenance = fat::model::file::Provenance {
            credit: a.credit.clone().unwrap_or_default(),
            held_out: a.hold_out.clone(),
            command: std::env::args()
                .skip(1)
                .filter(|x| x != "--quiet" && x != "-q")
                .collect::<Vec<_>>()
                .join(" "),
        };
        model.save_compact(&a.output, &provenance)?;
    } else {
        model.save(&a.output)?;
    }
    let i = &model.info;
    eprintln!(
        "fat: wrote {} ({} subjects, {} images; rank {}, ridge {}, factor ridge {}, bandwidths shape {} appearance {}) in {:.1} s",
        a.output.display(),
        i.subjects,
        i.images,
        i.rank,
        i.ridge,
        i.personal_ridge,
        i.shape_bandwidth,
        i.appearance_bandwidth,
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

pub fn run_eval(a: EvalArgs, quiet: bool) -> anyhow::Result<()> {
    super::check_outputs(&[("--json", a.json.as_deref())], &[&a.fit.dataset])?;
    if let Some(dir) = &a.figures {
        if dir.exists() && !dir.is_dir() {
            anyhow::bail!("--figures {}: not a folder", dir.display());
        }
    }
    let t0 = Instant::now();
    let d = load(&a.fit.dataset, a.fit.template_size, &[], quiet)?;
    let prep = Prepared::new(&d);
    let cfg = EvalConfig {
        repeats: a.repeats,
        seed: a.fit.seed,
        search: a.fit.search()?,
        base: Hyper {
            iterations: a.fit.iterations,
            ..Hyper::default()
        },
        every_repeat: a.cv_every_split,
    };
    let mut log = |m: String| {
        if !quiet {
            eprintln!("fat: {m}");
        }
    };
    let result = evaluate(&d, &prep, &cfg, &mut log)?;
    println!("{}", result.table());
    let h = result.hyper;
    println!(
        "hyper-parameters (cross-validated): rank {}, ridge {}, factor ridge {}, bandwidths shape {} appearance {} \
         (× median distance)",
        h.rank, h.ridge, h.personal_ridge, h.shape_bandwidth, h.appearance_bandwidth
    );
    if let Some(p) = &a.json {
        let json = serde_json::to_string_pretty(&result.to_json())?;
        fat::outfile::write_bytes(p, json.as_bytes(), &[&a.fit.dataset])?;
    }
    if let Some(dir) = &a.figures {
        fat::model::figures::write(dir, &result, &d)
            .with_context(|| format!("writing figures to {}", dir.display()))?;
    }
    eprintln!("fat: evaluated in {:.1} s", t0.elapsed().as_secs_f64());
    Ok(())
}
