//! Writing the pool: the target files and images, then the figures measured on the files as
//! written (read back from disk), `index.json` and `CREDITS.md`.

use super::super::average::{average, Face};
use super::super::search::{embed, embed_target, nearest, Candidate, World};
use super::super::{BuiltinError, Entry, Pool, Sex, SexClassifier, CREDIT};
use super::{inv, name, Options, REQUIRED};
use crate::geometry::STABLE_POINTS;
use crate::landmarks::{to_ibug68, to_paper66};
use crate::recognize::{distance, FaceRecognizer};
use crate::target::Target;

/// Writes every chosen target and the pool's files; returns the pool and the targets' pairwise
/// distances.
pub(super) fn write(
    o: &Options,
    world: &World,
    chosen: &[(Sex, Candidate)],
    model: Option<&crate::model::file::Model>,
    rec: &mut FaceRecognizer,
    sex_classifier: SexClassifier,
) -> Result<(Pool, Vec<Vec<f64>>), BuiltinError> {
    let people = world.people;
    let mut entries = Vec::new();
    let mut counts = [0usize; 2];
    for (sex, c) in chosen {
        let k = &mut counts[(*sex == Sex::Male) as usize];
        let name = name(*sex, *k);
        *k += 1;
        let p66 = to_paper66(&c.points).ok_or_else(|| inv("average shape"))?;
        let target = match model {
            Some(m) => m.target(&name, &c.average, &p66)?,
            None => Target::from_photo(&name, &c.average, &p66)?,
        };
        let fatt = o.out.join(format!("{name}.fatt"));
        target.save(&fatt)?;
        save_png(&target.photo, &o.out.join(format!("{name}.png")))?;

        // The crop the target keeps, as an offset of its landmarks.
        let (x0, y0) = (
            p66[0][0] - target.neutral[0][0],
            p66[0][1] - target.neutral[0][1],
        );
        let (x0, y0) = (x0.round().max(0.0) as u32, y0.round().max(0.0) as u32);
        let (w, h) = (target.photo.width(), target.photo.height());

        // The same people's smiles, on the neutral average's frame (placed on its stable points).
        let faces: Vec<Face> = c
            .group
            .iter()
            .map(|&i| Face {
                photo: &people[i].smile.image,
                points: &people[i].smile.points,
            })
            .collect();
        let smile = average(&faces, &world.frame, Some((&c.points, Some(STABLE_POINTS))))?;
        let smile_img = image::imageops::crop_imm(&smile.image, x0, y0, w, h).to_image();
        let smile66: Vec<crate::Point> = to_paper66(&smile.points)
            .ok_or_else(|| inv("smile shape"))?
            .iter()
            .map(|p| [p[0] - x0 as f64, p[1] - y0 as f64])
            .collect();
        save_png(&smile_img, &o.out.join(format!("{name}_smile.png")))?;

        // Measured on the files as written.
        let back = Target::load(&fatt)?;
        let embedding = embed_target(rec, &back)?;
        let (min_distance, _) = nearest(&embedding, world.photos);
        let smile_back = image::open(o.out.join(format!("{name}_smile.png")))
            .map_err(inv)?
            .to_rgb8();
        let (smile_min_distance, _) = nearest(
            &embed(rec, &smile_back, &to_ibug68(&smile66))?,
            world.photos,
        );
        if min_distance < REQUIRED {
            return Err(inv(format!(
                "{name}: as written, {min_distance:.3} from the nearest London photo, under \
                 {REQUIRED}"
            )));
        }
        // A smile average nearer than that to someone is not shipped (fat draws the neutral).
        let smile = (smile_min_distance >= REQUIRED).then_some((smile_min_distance, smile66));
        if smile.is_none() {
            std::fs::remove_file(o.out.join(format!("{name}_smile.png"))).map_err(inv)?;
            tracing::info!(
                "{name}: the smile average is {smile_min_distance:.3} from the nearest London photo, \
                 under {REQUIRED}: not shipped"
            );
        }
        let ages: Vec<u32> = c.group.iter().filter_map(|&i| people[i].age).collect();
        entries.push(Entry {
            name,
            sex: *sex,
            contributors: c.group.iter().map(|&i| people[i].id.clone()).collect(),
            ages: (
                ages.iter().copied().min().unwrap_or(0),
                ages.iter().copied().max().unwrap_or(0),
            ),
            min_distance,
            embedding: embedding.to_vec(),
            smile_min_distance: smile.as_ref().map(|s| s.0),
            smile_landmarks: smile.map(|s| s.1).unwrap_or_default(),
        });
    }
    let pairwise: Vec<Vec<f64>> = entries
        .iter()
        .map(|a| {
            entries
                .iter()
                .map(|b| {
                    let (ea, eb): (crate::recognize::Embedding, crate::recognize::Embedding) = (
                        a.embedding.clone().try_into().unwrap_or([0.0; 128]),
                        b.embedding.clone().try_into().unwrap_or([0.0; 128]),
                    );
                    distance(&ea, &eb)
                })
                .collect()
        })
        .collect();
    let pool = Pool {
        targets: entries,
        sex_classifier,
    };
    let json = serde_json::to_vec_pretty(&pool).map_err(inv)?;
    crate::container::write_atomic(&o.out.join("index.json"), &json).map_err(inv)?;
    crate::container::write_atomic(&o.out.join("CREDITS.md"), credits(&pool).as_bytes())
        .map_err(inv)?;
    Ok((pool, pairwise))
}

fn save_png(img: &image::RgbImage, path: &std::path::Path) -> Result<(), BuiltinError> {
    img.save_with_format(path, image::ImageFormat::Png)
        .map_err(|e| inv(format!("{}: {e}", path.display())))
}

/// The credits file beside the targets.
pub fn credits(pool: &Pool) -> String {
    let mut s = String::from(
        "# Credits of the built-in targets\n\n\
         Every built-in target is a **face average**: the landmarks of several people were \
         averaged, each person's photo was warped onto the averaged shape, and the warped photos \
         were averaged pixel by pixel (the smile images likewise, from the same people's smile \
         photos). No image here is a photo of one person; each average was checked with a face \
         recognizer (dlib's ResNet) to be at least 0.65 from every photo of the set.\n\n\
         The photos averaged are from the ",
    );
    s.push_str(CREDIT);
    s.push_str(
        " (<https://creativecommons.org/licenses/by/4.0/>). The images were averaged (adapted); \
         the subjects consented to altered use of their images.\n\n\
         | target | sex | contributors (London set ids) |\n|---|---|---|\n",
    );
    for e in &pool.targets {
        s.push_str(&format!(
            "| {} | {:?} | {} |\n",
            e.name,
            e.sex,
            e.contributors.join(", ")
        ));
    }
    s.push_str(
        "\nThe sex classifier in `index.json` is a linear discriminant fitted on the recognizer's \
         embeddings of the same set's photos.\n",
    );
    s
}
