//! Flags shared by `fat deidentify`, `fat live` and `fat bench`: how every face is found (the
//! built-in multi-face tracker and its detector), how the faces without a target are obscured, and
//! the verifier that checks each composited frame.

use std::path::{Path, PathBuf};

use anyhow::bail;
use clap::ValueEnum;

use fat::builtin::Sex;
use fat::builtin::BUILTIN_PREFIX;
use fat::composite::ObscureStyle;
use fat::detect::{DetectorConfig, DetectorKind, MIN_FACE_RANGE};
use fat::pipeline::choose::{ChooserSpec, SexPolicy};
use fat::pipeline::VerifyConfig;
use fat::recognize::Embedding;
use fat::target::Target;
use fat::track::MultiTrackerConfig;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Others {
    /// A flat fill of the face's region (nothing of the face survives).
    Fill,
    /// A coarse mosaic (six blocks across the obscured region, about three across the face).
    Pixelate,
    /// A strong blur. Blurred faces can still be re-identified by face recognition: use it only
    /// where the look matters more than the guarantee.
    Blur,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Detector {
    /// CenterFace (an ONNX network through OpenCV): small and turned faces.
    Centerface,
    /// dlib's HOG frontal face detector: frontal faces of 80 px and up at the search scale.
    Hog,
}

/// How faces are found and checked.
#[derive(Debug, clap::Args)]
pub struct FindArgs {
    /// The whole-frame face detector of the built-in tracker.
    #[arg(long, value_enum, default_value_t = Detector::Centerface)]
    pub detector: Detector,
    /// The smallest face (its width in pixels) that the whole-frame search must find; smaller values
    /// find smaller faces and cost more. Risk: a face smaller than this is never found, and is
    /// written untouched unless the verifier catches it (a face already tracked is kept while its
    /// landmarks are confident; one dropped is warned about).
    #[arg(long, default_value_t = 48.0)]
    pub min_face: f64,
    /// Search the whole frame for faces every N frames (offline, the search runs beside the
    /// tracking, in step with it: every N-th frame is searched whatever the machine's load, its faces
    /// arrive N frames later, and a face found is also covered in the 5N frames before it). Risk: a face that comes into view is found only by a search, so with a large N a face
    /// that appears, or one the tracker loses, can stay untouched for up to N frames (more if the
    /// search misses it); keep N small (the default 5) for anything sensitive.
    #[arg(long, default_value_t = 5)]
    pub detect_every: u32,
    /// Check every N-th composited frame with an independent face detector and obscure any face fat
    /// did not draw (0 = off, the small-face check too; default 1 offline, 3 live).
    #[arg(long)]
    pub verify_every: Option<u32>,
    /// The smallest face (width in pixels) that the verifier must catch in every frame checked;
    /// smaller is slower (dlib's HOG detector). Smaller faces are the small-face check's.
    #[arg(long, default_value_t = 320.0)]
    pub verify_min_face: f64,
    /// Offline: also check every N-th composited frame for faces down to --min-face, with the
    /// whole-frame search's detector (CenterFace; the frame upright, turned a quarter turn each way
    /// and upside down: every roll), and
    /// obscure any that fat did not draw, in that frame and in the frames since the last such
    /// check, which wait for it (0 = off). Risk of a larger N or 0: a small face that fat missed is
    /// caught only if it stays in view for N frames, or not at all. Live runs do not have this
    /// check.
    #[arg(long, default_value_t = 10)]
    pub verify_small_every: u32,
    /// With --landmarks: do not search the frames for faces that the file does not describe
    /// (faster: no whole-frame search). Risk: a face missing from the file (a second person, frames
    /// in which the file's tracker lost the face) is written untouched unless the verifier catches
    /// it.
    #[arg(long)]
    pub trust_landmarks: bool,
    /// The tracked landmarks as found, without temporal smoothing.
    #[arg(long, alias = "no-smoothing")]
    pub no_landmark_smoothing: bool,
    /// The dlib 68-point model (default: $FAT_DLIB_MODEL, else
    /// /usr/share/dlib/shape_predictor_68_face_landmarks.dat from libdlib-data).
    #[arg(long)]
    pub dlib_model: Option<PathBuf>,
    /// How the faces without a target are obscured.
    #[arg(long, value_enum, default_value_t = Others::Fill)]
    pub others: Others,
}

impl FindArgs {
    /// Checks the flags' values (no I/O), whether or not the tracker ends up being used.
    pub fn validate(&self) -> anyhow::Result<()> {
        if !(1..=300).contains(&self.detect_every) {
            bail!(
                "invalid --detect-every {} (expected 1 ..= 300 frames)",
                self.detect_every
            );
        }
        let (lo, hi) = MIN_FACE_RANGE;
        if !(lo..=hi).contains(&self.min_face) {
            bail!(
                "invalid --min-face {} (expected {lo} ..= {hi} pixels)",
                super::num(self.min_face)
            );
        }
        if self.verify_small_every > 300 {
            bail!(
                "invalid --verify-small-every {} (expected 0 ..= 300 frames)",
                self.verify_small_every
            );
        }
        if !(16.0..=4096.0).contains(&self.verify_min_face) {
            bail!(
                "invalid --verify-min-face {} (expected 16 ..= 4096 pixels)",
                super::num(self.verify_min_face)
            );
        }
        Ok(())
    }

    fn detector(&self) -> DetectorConfig {
        let kind = match self.detector {
            Detector::Centerface => DetectorKind::CenterFace,
            Detector::Hog => DetectorKind::Hog,
        };
        DetectorConfig {
            min_face: self.min_face,
            ..DetectorConfig::new(kind)
        }
    }

    /// The landmark source of a run with `file` (`--landmarks`) or without: the file, and beside
    /// it the search for the faces it does not describe unless `--trust-landmarks`; else the
    /// multi-face tracker.
    pub fn source(
        &self,
        file: Option<fat::landmarks::LandmarkTrack>,
        min_confidence: f64,
    ) -> anyhow::Result<fat::pipeline::LandmarkSource> {
        use fat::pipeline::LandmarkSource;
        Ok(match file {
            Some(track) if self.trust_landmarks => LandmarkSource::Track(track),
            Some(track) => {
                let (t, d) = self.tracker(min_confidence)?;
                LandmarkSource::TrackAndSearch(track, t, d)
            }
            None => {
                let (t, d) = self.tracker(min_confidence)?;
                LandmarkSource::Tracker(t, d)
            }
        })
    }

    /// The multi-face tracker's and its detector's settings, checked.
    pub fn tracker(
        &self,
        min_confidence: f64,
    ) -> anyhow::Result<(MultiTrackerConfig, DetectorConfig)> {
        self.validate()?;
        let tracker = super::landmarks::tracker_config(
            self.dlib_model.as_deref(),
            self.no_landmark_smoothing,
            min_confidence,
        );
        tracker.validate()?;
        let detector = self.detector();
        detector.validate()?;
        Ok((
            MultiTrackerConfig {
                tracker,
                detect_every: self.detect_every,
                ..MultiTrackerConfig::default()
            },
            detector,
        ))
    }

    /// The verifier's settings (`live`: checked every 3rd frame by default).
    pub fn verify(&self, live: bool) -> anyhow::Result<VerifyConfig> {
        let every = self.verify_every.unwrap_or(if live { 3 } else { 1 });
        let mut config = VerifyConfig {
            every,
            ..VerifyConfig::default()
        };
        config.detector.min_face = self.verify_min_face;
        if !live && every > 0 {
            config.small_every = self.verify_small_every;
            config.small_detector = self.detector();
        }
        self.validate()?;
        Ok(config)
    }

    pub fn others(&self) -> ObscureStyle {
        match self.others {
            Others::Fill => ObscureStyle::Fill,
            Others::Pixelate => ObscureStyle::Pixelate,
            Others::Blur => ObscureStyle::Blur,
        }
    }
}

/// Loads the targets of `--target` (given once per target, in the order faces take them).
pub fn load_targets(paths: &[PathBuf]) -> anyhow::Result<Vec<Target>> {
    paths.iter().map(|p| load_target(p)).collect()
}

/// The built-in target named by a `--target builtin:NAME`, if it is one.
pub fn builtin_name(p: &Path) -> Option<&str> {
    p.to_str()?.strip_prefix(BUILTIN_PREFIX)
}

/// The `--target` values that are files (not built-in targets).
pub fn target_files(paths: &[PathBuf]) -> impl Iterator<Item = &Path> {
    paths
        .iter()
        .map(PathBuf::as_path)
        .filter(|p| builtin_name(p).is_none())
}

/// One `--target`: a target file, or a built-in target (named `builtin:NAME` in the run).
pub fn load_target(p: &Path) -> anyhow::Result<Target> {
    match builtin_name(p) {
        Some(name) => {
            let mut t = fat::builtin::load(name)?;
            t.name = format!("{BUILTIN_PREFIX}{name}");
            Ok(t)
        }
        None => Ok(Target::load(p)?),
    }
}

/// The run's targets and how they are handed out: the `--target`s in order; or, without any (and
/// without --obscure-all), the whole built-in pool, chosen per person by the face recognizer.
pub fn resolve_targets(
    paths: &[PathBuf],
    face: &super::deidentify::FaceArgs,
    quiet: bool,
) -> anyhow::Result<(Vec<Target>, Option<ChooserSpec>)> {
    use super::deidentify::TargetSex;
    if !paths.is_empty() && face.obscure_all {
        bail!("--obscure-all gives no face a target; it cannot be combined with --target");
    }
    if !paths.is_empty() || face.obscure_all {
        if face.target_sex != TargetSex::Match {
            bail!(
                "--target-sex chooses among the built-in targets, which are used only without \
                 --target and --obscure-all"
            );
        }
        return Ok((load_targets(paths)?, None));
    }
    let pool = match fat::builtin::pool() {
        Ok(pool) => pool,
        // Fails closed: with no target every face is obscured, and the run says so (a warning,
        // an error under --strict).
        Err(fat::builtin::BuiltinError::Empty) => {
            tracing::warn!(
                "this build ships no built-in targets (builtin/targets/ is empty; `fat targets \
                 build` makes them): every face is obscured; give --target FILE (made by `fat \
                 target`) to replace faces"
            );
            return Ok((Vec::new(), None));
        }
        Err(e) => {
            return Err(anyhow::anyhow!(
                "{e}: give --target FILE (made by `fat target`) or --obscure-all"
            ))
        }
    };
    let policy = face.target_sex.policy();
    let mut targets = Vec::new();
    let mut spec = Vec::new();
    for entry in &pool.targets {
        let allowed = match policy {
            SexPolicy::Female => entry.sex == Sex::Female,
            SexPolicy::Male => entry.sex == Sex::Male,
            SexPolicy::Match | SexPolicy::Any => true,
        };
        if !allowed {
            continue;
        }
        let embedding: Embedding = entry.embedding.as_slice().try_into().map_err(|_| {
            anyhow::anyhow!(
                "built-in target {}: its embedding has {} values, expected 128",
                entry.name,
                entry.embedding.len()
            )
        })?;
        let mut t = fat::builtin::load(&entry.name)?;
        t.name = format!("{BUILTIN_PREFIX}{}", entry.name);
        targets.push(t);
        spec.push((embedding, entry.sex));
    }
    if targets.is_empty() {
        bail!("no built-in target is {:?}", face.target_sex);
    }
    if !quiet {
        eprintln!(
            "fat: no --target: every face gets one of {} built-in targets (face averages, nobody's \
             face; `fat targets` lists them), chosen per person",
            targets.len()
        );
    }
    Ok((
        targets,
        Some(ChooserSpec {
            targets: spec,
            classifier: pool.sex_classifier.clone(),
            policy,
        }),
    ))
}
