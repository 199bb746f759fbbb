//! `fat target`: a target file from one neutral photo and its landmarks (found with the built-in
//! tracker when not given).

use std::path::PathBuf;

use anyhow::Context;

use fat::landmarks::{read_shape, write_pts};
use fat::target::Target;
use fat::track::{landmarks_of_image, TrackerConfig};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The target person's neutral, frontal photo (PNG or JPEG).
    #[arg(long)]
    pub image: PathBuf,
    /// Its 68 (or 66) landmarks: iBUG .pts, CK+ _landmarks.txt, or a one-row OpenFace CSV. Without
    /// it, they are found in the photo with dlib (the largest face).
    #[arg(long)]
    pub landmarks: Option<PathBuf>,
    /// Also write the landmarks used (found or given) as an iBUG .pts file, to check them.
    #[arg(long)]
    pub save_landmarks: Option<PathBuf>,
    /// The dlib 68-point model for finding the landmarks (default: $FAT_DLIB_MODEL, else
    /// /usr/share/dlib/shape_predictor_68_face_landmarks.dat from libdlib-data).
    #[arg(long)]
    pub dlib_model: Option<PathBuf>,
    /// The target file to write (.fatt).
    #[arg(short, long)]
    pub output: PathBuf,
    /// The appearance model: by default the shipped one (trained on the London face set; the
    /// target gets its personalized B_t, A_t and the generic model), `none` for a direct warp (the
    /// appearance does not change with expression), or a model file trained with `fat train`.
    #[arg(long, value_name = "PATH|none")]
    pub model: Option<PathBuf>,
    /// A label stored in the file (default: the photo's file name).
    #[arg(long)]
    pub name: Option<String>,
}

pub fn run(a: Args, quiet: bool) -> anyhow::Result<()> {
    let model_file = a
        .model
        .as_deref()
        .filter(|m| *m != std::path::Path::new("none"));
    let inputs: Vec<&std::path::Path> = [Some(a.image.as_path()), a.landmarks.as_deref()]
        .into_iter()
        .flatten()
        .chain(model_file)
        .chain(a.dlib_model.as_deref())
        .collect();
    super::check_outputs(
        &[
            ("-o", Some(a.output.as_path())),
            ("--save-landmarks", a.save_landmarks.as_deref()),
        ],
        &inputs,
    )?;
    let photo = image::open(&a.image)
        .with_context(|| format!("reading the photo {}", a.image.display()))?
        .to_rgb8();
    let landmarks = match &a.landmarks {
        Some(path) => read_shape(path)?,
        None => {
            let config = TrackerConfig {
                model: a
                    .dlib_model
                    .clone()
                    .unwrap_or_else(fat::track::default_model_path),
                ..TrackerConfig::default()
            };
            let found = landmarks_of_image(&photo, &config).with_context(|| {
                format!("finding the face's landmarks in {}", a.image.display())
            })?;
            if !quiet {
                eprintln!(
                    "fat: no --landmarks given: found the face's landmarks in {} with dlib{}",
                    a.image.display(),
                    if a.save_landmarks.is_none() {
                        " (add --save-landmarks FILE.pts to check them)"
                    } else {
                        ""
                    }
                );
            }
            found
        }
    };
    if let Some(path) = &a.save_landmarks {
        write_pts(path, &landmarks)?;
        if !quiet {
            eprintln!("fat: wrote the landmarks to {}", path.display());
        }
    }
    let name = a.name.clone().unwrap_or_else(|| {
        a.image
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default()
    });
    // Which model, and how the message names it.
    let mut shipped = false;
    let (model, source) = match (&a.model, model_file) {
        (Some(_), None) => (None, "--model none".to_string()),
        (_, Some(m)) => (
            Some(fat::model::file::Model::load(m)?),
            format!("model {}", m.display()),
        ),
        (None, _) => match fat::builtin::model::default_model()
            .context("loading the shipped appearance model")?
        {
            Some(m) => {
                shipped = true;
                (Some(m), fat::builtin::model::NAME.to_string())
            }
            None => (
                None,
                "this build ships no appearance model; give one with --model".to_string(),
            ),
        },
    };
    let mut target = match &model {
        None => Target::from_photo(&name, &photo, &landmarks),
        Some(model) => model.target(&name, &photo, &landmarks),
    }
    .with_context(|| format!("building a target from {}", a.image.display()))?;
    // The shipped model's measured better predictor first (docs/appearance-model.md).
    let source = if shipped && target.prefer(fat::builtin::model::PREFERRED) {
        format!("{source}; its Personal predictor is in the file too: --method personal")
    } else {
        source
    };
    target.save(&a.output)?;
    if !quiet {
        eprintln!(
            "fat: wrote {} ({}x{} face crop, {} triangles, {})",
            a.output.display(),
            target.photo.width(),
            target.photo.height(),
            target.mesh.len(),
            describe(&target, &source)
        );
    }
    Ok(())
}

/// "appearance model: Personal (shipped London model, rank 5)", or Direct and why.
pub fn describe(target: &Target, source: &str) -> String {
    let kind = target.default_kind();
    let rank = target
        .predictor(kind)
        .map(|p| p.k)
        .filter(|&k| k > 0)
        .map_or(String::new(), |k| format!("rank {k}, "));
    format!("appearance model: {kind:?} ({rank}{source})")
}
