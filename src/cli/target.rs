//! `fat target`: a target file from one neutral photo and its landmarks.

use std::path::PathBuf;

use anyhow::Context;

use fat::landmarks::read_shape;
use fat::target::Target;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The target person's neutral, frontal photo (PNG or JPEG).
    #[arg(long)]
    pub image: PathBuf,
    /// Its 68 (or 66) landmarks: iBUG .pts, CK+ _landmarks.txt, or a one-row OpenFace CSV.
    #[arg(long)]
    pub landmarks: PathBuf,
    /// The target file to write (.fatt).
    #[arg(short, long)]
    pub output: PathBuf,
    /// A trained model (`fat train`): the target gets its personalized B_t, A_t (and the generic model).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// A label stored in the file (default: the photo's file name).
    #[arg(long)]
    pub name: Option<String>,
}

pub fn run(a: Args, quiet: bool) -> anyhow::Result<()> {
    let photo = image::open(&a.image)
        .with_context(|| format!("reading the photo {}", a.image.display()))?
        .to_rgb8();
    let landmarks = read_shape(&a.landmarks)?;
    let name = a.name.clone().unwrap_or_else(|| {
        a.image
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default()
    });
    let target = match &a.model {
        None => Target::from_photo(&name, &photo, &landmarks),
        Some(m) => {
            let model = fat::model::file::Model::load(m)?;
            Target::from_photo_with_model(&name, &photo, &landmarks, &model)
        }
    }
    .with_context(|| format!("building a target from {}", a.image.display()))?;
    target.save(&a.output)?;
    if !quiet {
        eprintln!(
            "fat: wrote {} ({}x{} face crop, {} triangles, appearance model: {:?})",
            a.output.display(),
            target.photo.width(),
            target.photo.height(),
            target.mesh.len(),
            target.default_kind()
        );
    }
    Ok(())
}
