//! `fat synth`: synthetic faces made by the project's own renderer. `--sample DIR` writes the bundled
//! samples: a short clip of a synthetic person with its per-frame landmarks (OpenFace CSV), and a
//! neutral photo of another synthetic person with its landmarks (.pts).

use std::path::PathBuf;

use anyhow::{bail, Context};

use fat::frame::{ColorSpec, Yuv420};
use fat::landmarks::{to_paper66, write_openface_csv, write_pts, LandmarkRow};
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
}

pub fn run(a: Args, quiet: bool) -> anyhow::Result<()> {
    if let Some(n) = a.subjects {
        let Some(dir) = a.output else {
            bail!("--subjects needs -o DIR")
        };
        if !(2..=10_000).contains(&n) {
            bail!("invalid --subjects {n} (expected 2 ..= 10000)");
        }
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
    write_sample(&dir, a.frames, a.width, a.height, a.seed, 25, quiet)?;
    Ok(())
}

/// Writes a synthetic clip (`clip.mp4`, `clip.csv`) and target (`target.png`, `target.pts`) into `dir`.
pub fn write_sample(
    dir: &std::path::Path,
    frames: usize,
    width: u32,
    height: u32,
    seed: u64,
    fps: u32,
    quiet: bool,
) -> anyhow::Result<()> {
    if width < 64 || height < 64 || width % 2 == 1 || height % 2 == 1 {
        bail!(
            "invalid size {}x{} (expected even, at least 64x64)",
            width,
            height
        );
    }
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let fps = fps as f64;
    let spec = fat::synth::ClipSpec {
        width,
        height,
        frames,
        fps,
        seed,
    };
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
    let mut encoder = Encoder::create_for(&clip_path.to_string_lossy(), &params, &settings)?;
    let mut rows = Vec::new();
    for (i, (img, lm68)) in fat::synth::clip(&spec).enumerate() {
        let yuv = Yuv420::from_rgb(&img, params.color);
        encoder.write(yuv, Some(i as i64), Vec::new())?;
        let points = to_paper66(&lm68).context("the renderer gave a wrong point count")?;
        rows.push(LandmarkRow {
            frame: i as u64,
            timestamp: Some(i as f64 / fps),
            confidence: Some(0.98),
            success: true,
            points,
        });
    }
    encoder.finish()?;
    write_openface_csv(&dir.join("clip.csv"), &rows)?;
    let (photo, lm68) = fat::synth::target_photo(seed, 400, 480);
    photo
        .save(dir.join("target.png"))
        .context("writing target.png")?;
    write_pts(
        &dir.join("target.pts"),
        &to_paper66(&lm68).context("wrong point count")?,
    )?;
    if !quiet {
        eprintln!(
            "fat: wrote {} frames to {} and a target photo to {}",
            rows.len(),
            clip_path.display(),
            dir.join("target.png").display()
        );
    }
    Ok(())
}
