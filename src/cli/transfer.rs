//! `fat transfer`: the target's own photo performing the source's facial actions (the paper's Fig. 5).
//! The source is a video with per-frame landmarks (the output is a video of the photo's size), or one
//! image with its landmarks and those of the same person's neutral face (the output is an image).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};

use fat::animate::{predict_appearance, Animated, Animator};
use fat::appearance::template::GrayF32;
use fat::appearance::{Predictor, Template};
use fat::composite::{CompositeOptions, Compositor, FaceTexture, MouthSource};
use fat::frame::{ColorSpec, Yuv420};
use fat::landmarks::{read_shape, FrameLandmarks, LandmarkTrack};
use fat::target::{ModelKind, Target};
use fat::video::{Decoder, Encoder, EncoderSettings};
use fat::Point;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The source: a video (with per-frame landmarks) or an image (PNG/JPEG).
    pub source: PathBuf,
    /// The source's landmarks: per-frame CSV for a video, one shape for an image.
    #[arg(short, long)]
    pub landmarks: PathBuf,
    /// For an image source: the landmarks of the same person's neutral face (required).
    #[arg(long)]
    pub source_neutral: Option<PathBuf>,
    /// For a video source: the frame (1-based) with the source's neutral face (default: each region
    /// at rest over the whole clip).
    #[arg(long)]
    pub neutral_frame: Option<u64>,
    /// The target file.
    #[arg(short, long)]
    pub target: PathBuf,
    /// The output: an image for an image source, a video for a video source.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Landmark rows with a lower confidence count as missing (the neutral photo is shown then).
    #[arg(long, default_value_t = 0.5)]
    pub min_confidence: f64,
    /// The appearance model (default: the best one the target file has).
    #[arg(long, value_enum)]
    pub method: Option<super::deidentify::Method>,
    /// x264 preset (video output).
    #[arg(long, default_value = "veryfast")]
    pub preset: String,
    /// x264 constant rate factor (video output).
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u32).range(0..=51))]
    pub crf: u32,
}

fn is_image(p: &Path) -> bool {
    matches!(
        p.extension()
            .and_then(|e| e.to_str())
            .map(|e| e.to_ascii_lowercase())
            .as_deref(),
        Some("png" | "jpg" | "jpeg" | "bmp" | "tif" | "tiff")
    )
}

struct Renderer {
    animator: Animator,
    predictor: Predictor,
    template: Template,
    compositor: Compositor,
    base: Yuv420,
    animated: Animated,
    delta: GrayF32,
    scratch: (Vec<f32>, Vec<f32>),
}

impl Renderer {
    fn new(
        target: &Target,
        source_neutral: &[Point],
        spec: ColorSpec,
        kind: ModelKind,
    ) -> anyhow::Result<Renderer> {
        let template = Template::new(&target.template_shape, &target.mesh, target.template_size)?;
        let predictor = target.predictor(kind).cloned().with_context(|| {
            format!(
                "the target file has no {} model (build it with `fat target --model`)",
                format!("{kind:?}").to_lowercase()
            )
        })?;
        predictor.check_fits(template.d(), 2 * fat::N_POINTS)?;
        let animator = Animator::new(&target.mesh, &target.neutral, &template, source_neutral)?;
        let texture = FaceTexture::new(&target.photo, &target.neutral, spec);
        // The face is drawn on its own photo: its forehead is already there.
        let options = CompositeOptions {
            color_match: false,
            forehead: 0.0,
            ..CompositeOptions::default()
        };
        let compositor = Compositor::new(target.mesh.clone(), template.clone(), texture, options)?;
        // Even dimensions, as 4:2:0 encoders need.
        let (w, h) = (target.photo.width() & !1, target.photo.height() & !1);
        let photo = image::imageops::crop_imm(&target.photo, 0, 0, w, h).to_image();
        Ok(Renderer {
            animator,
            predictor,
            template,
            compositor,
            base: Yuv420::from_rgb(&photo, spec),
            animated: Animated::default(),
            delta: GrayF32 {
                width: 0,
                height: 0,
                data: Vec::new(),
            },
            scratch: (Vec::new(), Vec::new()),
        })
    }

    /// The target photo performing the expression of `source` (whose image is `source_image`).
    fn render(
        &mut self,
        source_image: &Yuv420,
        source: Option<&[Point]>,
        out: &mut Yuv420,
    ) -> anyhow::Result<()> {
        out.clone_from(&self.base);
        let Some(source) = source else { return Ok(()) };
        self.animator.shape(source, &mut self.animated)?;
        let has_delta = predict_appearance(
            &self.predictor,
            &self.animated,
            &self.template,
            &mut self.scratch.0,
            &mut self.scratch.1,
            &mut self.delta,
        )?;
        self.compositor.render(
            out,
            None,
            &self.animated.target_shape,
            has_delta.then_some(&self.delta),
            MouthSource::Image(source_image, source),
        );
        Ok(())
    }
}

impl Args {
    /// Checks the flags' values (no I/O).
    pub fn validate(&self) -> anyhow::Result<()> {
        if self.method == Some(super::deidentify::Method::Copy) {
            bail!("--method copy is not available for `fat transfer` (use `fat deidentify` or `fat eval`)");
        }
        if self.neutral_frame == Some(0) {
            bail!("invalid --neutral-frame 0 (frames are numbered from 1)");
        }
        super::check_min_confidence(self.min_confidence)
    }
}

pub fn run(a: Args, quiet: bool) -> anyhow::Result<()> {
    let inputs: Vec<&std::path::Path> = [&a.source, &a.landmarks, &a.target]
        .into_iter()
        .map(PathBuf::as_path)
        .chain(a.source_neutral.as_deref())
        .collect();
    super::check_outputs(&[("-o", Some(a.output.as_path()))], &inputs)?;
    let target = Target::load(&a.target)?;
    let spec = ColorSpec::default();
    use super::deidentify::Method as M;
    let kind = match a.method {
        None => target.default_kind(),
        Some(M::Personal) => ModelKind::Personal,
        Some(M::Generic) => ModelKind::Generic,
        // Copy was refused by `validate`.
        Some(M::Direct) | Some(M::Copy) => ModelKind::Direct,
    };
    if is_image(&a.source) {
        let neutral_path = a
            .source_neutral
            .as_ref()
            .context("an image source needs --source-neutral (the landmarks of the same person's neutral face)")?;
        let neutral = read_shape(neutral_path)?;
        let shape = read_shape(&a.landmarks)?;
        let img = image::open(&a.source)
            .with_context(|| format!("reading {}", a.source.display()))?
            .to_rgb8();
        let source = Yuv420::from_rgb(&img, spec);
        let mut r = Renderer::new(&target, &neutral, spec, kind)?;
        let mut out = r.base.clone();
        r.render(&source, Some(&shape), &mut out)?;
        fat::outfile::save_image(&a.output, &out.to_rgb(spec), &inputs)?;
        if !quiet {
            eprintln!("fat: wrote {}", a.output.display());
        }
        return Ok(());
    }
    let track = LandmarkTrack::load(&a.landmarks)?;
    let neutral = match a.neutral_frame {
        Some(f) => match track.get(f.saturating_sub(1), a.min_confidence) {
            FrameLandmarks::Good(p) => p,
            other => bail!("--neutral-frame {f} has no usable landmarks ({other:?})"),
        },
        None => {
            let good: Vec<Vec<Point>> = track
                .rows
                .iter()
                .filter_map(|r| match track.get(r.frame, a.min_confidence) {
                    FrameLandmarks::Good(p) => Some(p),
                    _ => None,
                })
                .collect();
            let refs: Vec<&[Point]> = good.iter().map(|v| v.as_slice()).collect();
            fat::geometry::estimate_talking_neutral(&refs)
                .context("no usable landmarks in the source")?
        }
    };
    let mut decoder = Decoder::open(&a.source.to_string_lossy(), None)?;
    let info = decoder.info().clone();
    let mut r = Renderer::new(&target, &neutral, info.color, kind)?;
    let params = fat::video::VideoInfo::for_frames(
        r.base.width,
        r.base.height,
        info.time_base,
        info.frame_rate,
        info.color,
    );
    let settings = EncoderSettings {
        preset: a.preset.clone(),
        crf: a.crf,
        copy_audio: false,
        ..EncoderSettings::default()
    };
    let file = fat::outfile::OutFile::begin(&a.output, &inputs)?;
    let shown = a.output.to_string_lossy();
    let mut encoder = Encoder::create_for(&file.path().to_string_lossy(), &params, &settings)
        .map_err(|e| e.naming(&shown))?;
    let mut out = r.base.clone();
    let mut frames = 0u64;
    let result = (|| -> anyhow::Result<()> {
        while let Some(f) = decoder.next_frame(None)? {
            let shape = match track.get(f.index, a.min_confidence) {
                FrameLandmarks::Good(p) => Some(p),
                _ => None,
            };
            r.render(&f.image, shape.as_deref(), &mut out)?;
            out = encoder.write(out, f.pts, Vec::new())?;
            frames += 1;
        }
        encoder.finish()?;
        Ok(())
    })();
    // On an error `file` drops and removes the partial output.
    result?;
    file.commit()?;
    if !quiet {
        eprintln!("fat: wrote {} ({frames} frames)", a.output.display());
    }
    Ok(())
}
