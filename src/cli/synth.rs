//! `fat synth`: synthetic faces made by the project's own renderer. `--sample DIR` writes the bundled
//! samples: a short clip of a synthetic person with its per-frame landmarks (OpenFace CSV), and a
//! neutral photo of another synthetic person with its landmarks (.pts).

use std::path::PathBuf;

use anyhow::{bail, Context};

use fat::frame::{ColorSpec, Yuv420};
use fat::landmarks::{to_paper66, write_openface_csv_faces, write_pts, LandmarkRow};
use fat::video::{Encoder, EncoderSettings, Rational};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Write a synthetic CK+-layout dataset of this many subjects (into --output).
    #[arg(long)]
    pub subjects: Option<usize>,
    /// The dataset folder (with --subjects).
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Write the demo samples (clip.mp4, clip.csv, target.png, target.pts) into this folder.
    #[arg(long)]
    pub sample: Option<PathBuf>,
    /// Frames of the sample clip.
    #[arg(long, default_value_t = 90)]
    pub frames: usize,
    /// Size of the sample clip.
    #[arg(long, default_value_t = 480)]
    pub width: u32,
    #[arg(long, default_value_t = 360)]
    pub height: u32,
    /// Seed of the random identities and motions.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// People in the sample clip (tiled side by side; each its own face_id in clip.csv).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=16))]
    pub faces: u32,
}

impl Args {
    /// Checks the flags' values and combinations (no I/O).
    pub fn validate(&self) -> anyhow::Result<()> {
        match (self.subjects, &self.sample) {
            (Some(n), _) => {
                if self.output.is_none() {
                    bail!("--subjects needs -o DIR");
                }
                if !(2..=10_000).contains(&n) {
                    bail!("invalid --subjects {n} (expected 2 ..= 10000)");
                }
                Ok(())
            }
            (None, Some(_)) => check_sample(
                self.frames,
                self.width,
                self.height,
                self.faces as usize,
                "--width",
            ),
            (None, None) => bail!("nothing to do: give --sample DIR, or --subjects N -o DIR"),
        }
    }
}

/// The most frames of a sample clip (an hour at 25 fps).
const MAX_FRAMES: usize = 90_000;
/// The largest side of a sample clip.
const MAX_SIDE: u32 = 8192;

/// Checks the size of a sample clip: 1 ..= 90000 frames, even sides of 64 ..= 8192 pixels, and room
/// for 64x64 per face in the grid. `size_flag` names the size in messages (`--width` here,
/// `--resolution` for `fat bench`).
pub fn check_sample(
    frames: usize,
    width: u32,
    height: u32,
    faces: usize,
    size_flag: &str,
) -> anyhow::Result<()> {
    if !(1..=MAX_FRAMES).contains(&frames) {
        bail!("invalid --frames {frames} (expected 1 ..= {MAX_FRAMES})");
    }
    let what = if size_flag == "--width" {
        "--width/--height"
    } else {
        size_flag
    };
    let side_ok = |s: u32| (64..=MAX_SIDE).contains(&s) && s.is_multiple_of(2);
    if !side_ok(width) || !side_ok(height) {
        bail!("invalid {what} {width}x{height} (expected even sides of 64 ..= {MAX_SIDE} pixels)");
    }
    let (cols, rows) = grid(faces);
    if (width / cols) & !1 < 64 || (height / rows) & !1 < 64 {
        bail!(
            "invalid --faces {faces} for {what} {width}x{height}: the faces do not fit (each needs at \
             least 64x64)"
        );
    }
    Ok(())
}

/// Columns and rows of the grid of `faces` people (as square as it can be).
fn grid(faces: usize) -> (u32, u32) {
    let faces = faces.max(1);
    let cols = (faces as f64).sqrt().ceil() as u32;
    (cols, (faces as u32).div_ceil(cols))
}

pub fn run(a: Args, quiet: bool) -> anyhow::Result<()> {
    if let Some(n) = a.subjects {
        let Some(dir) = a.output else {
            bail!("--subjects needs -o DIR")
        };
        let t0 = std::time::Instant::now();
        let s = fat::synth::dataset::write_ck_dataset(
            &dir,
            n,
            a.seed,
            !quiet && super::stderr_is_terminal(),
        )
        .with_context(|| format!("writing the dataset to {}", dir.display()))?;
        if !quiet {
            eprintln!(
                "fat: wrote {} subjects, {} sequences, {} images (CK+ layout) to {} in {:.1} s",
                s.subjects,
                s.sequences,
                s.images,
                dir.display(),
                t0.elapsed().as_secs_f64()
            );
        }
        return Ok(());
    }
    let Some(dir) = a.sample else {
        bail!("nothing to do: give --sample DIR, or --subjects N -o DIR")
    };
    write_sample(
        &dir,
        a.frames,
        a.width,
        a.height,
        a.faces as usize,
        a.seed,
        25,
        quiet,
    )?;
    Ok(())
}

/// Writes a synthetic clip (`clip.mp4`, `clip.csv`) and target (`target.png`, `target.pts`) into `dir`.
/// With several `faces`, the clip tiles that many synthetic people (a grid as square as it can be),
/// each with its own `face_id` in the CSV.
#[allow(clippy::too_many_arguments)]
pub fn write_sample(
    dir: &std::path::Path,
    frames: usize,
    width: u32,
    height: u32,
    faces: usize,
    seed: u64,
    fps: u32,
    quiet: bool,
) -> anyhow::Result<()> {
    check_sample(frames, width, height, faces, "the size")?;
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let fps = fps as f64;
    let faces = faces.max(1);
    let (cols, grid_rows) = grid(faces);
    let (tw, th) = ((width / cols) & !1, (height / grid_rows) & !1);
    let mut clips: Vec<_> = (0..faces)
        .map(|k| {
            fat::synth::clip(&fat::synth::ClipSpec {
                width: if faces == 1 { width } else { tw },
                height: if faces == 1 { height } else { th },
                frames,
                fps,
                seed: seed.wrapping_add(k as u64 * 7919),
            })
        })
        .collect();
    let params = fat::video::VideoInfo::for_frames(
        width as usize,
        height as usize,
        Rational {
            num: 1,
            den: fps as i32,
        },
        Some(Rational {
            num: fps as i32,
            den: 1,
        }),
        ColorSpec::default(),
    );
    let clip_path = dir.join("clip.mp4");
    let settings = EncoderSettings {
        crf: 18,
        copy_audio: false,
        ..EncoderSettings::default()
    };
    let file = fat::outfile::OutFile::begin(&clip_path, &[])?;
    let mut encoder = Encoder::create_for(&file.path().to_string_lossy(), &params, &settings)
        .map_err(|e| e.naming(&clip_path.to_string_lossy()))?;
    let mut rows = Vec::new();
    for i in 0..frames {
        let mut canvas = image::RgbImage::new(width, height);
        for (k, clip) in clips.iter_mut().enumerate() {
            let Some((img, lm68)) = clip.next() else {
                bail!("the renderer ended early")
            };
            let (ox, oy) = if faces == 1 {
                (0, 0)
            } else {
                ((k as u32 % cols) * tw, (k as u32 / cols) * th)
            };
            image::imageops::replace(&mut canvas, &img, ox as i64, oy as i64);
            let points = to_paper66(&lm68).context("the renderer gave a wrong point count")?;
            let points = points
                .iter()
                .map(|p| [p[0] + ox as f64, p[1] + oy as f64])
                .collect();
            rows.push((
                k as i64,
                LandmarkRow {
                    frame: i as u64,
                    timestamp: Some(i as f64 / fps),
                    confidence: Some(0.98),
                    success: true,
                    points,
                },
            ));
        }
        let yuv = Yuv420::from_rgb(&canvas, params.color);
        encoder.write(yuv, Some(i as i64), Vec::new())?;
    }
    encoder.finish()?;
    file.commit()?;
    write_openface_csv_faces(&dir.join("clip.csv"), &rows)?;
    let (photo, lm68) = fat::synth::target_photo(seed, 400, 480);
    fat::outfile::save_image(&dir.join("target.png"), &photo, &[])?;
    write_pts(
        &dir.join("target.pts"),
        &to_paper66(&lm68).context("wrong point count")?,
    )?;
    if !quiet {
        eprintln!(
            "fat: wrote {} frames ({} face{}) to {} and a target photo to {}",
            frames,
            faces,
            if faces == 1 { "" } else { "s" },
            clip_path.display(),
            dir.join("target.png").display()
        );
    }
    Ok(())
}
