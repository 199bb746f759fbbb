//! The measurements behind `docs/detectors.md`: recall by face size and cost of each finder at
//! several input sizes, on real faces from `../shared/data` composed into 1280x720 frames. An ignored
//! test (it takes minutes); run it pinned to one core:
//!
//! ```text
//! taskset -c 0 cargo test --release --lib detect::figures -- --ignored --nocapture
//! ```
//!
//! Faces: the London set's portraits (neutral and smiling, frontal) and frames of the Obama clips
//! (every 10th frame, and separately the tenth of all frames where the head is turned the most),
//! each cut out as a square of twice the face's width and scaled so that the face (its landmarks'
//! extent, ear to ear) has the wanted width, pasted on a seeded cluttered background, 1, 2 or 4 to
//! a frame (`scenes.rs`, which also says how a face counts as found).

use std::path::Path;
use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::centerface::Net;
use super::scenes::{background, london, obama, scene, score, shared_data, Source, H, W};
use super::{to_frame, CenterFace, DetectError, FaceBox, FaceFinder, Hog, Scaled};
use crate::frame::{ColorSpec, Yuv420};
use crate::raster::Gray;
use crate::raster::Resampler;

const SIZES: [f64; 5] = [48.0, 64.0, 96.0, 150.0, 300.0];

/// CenterFace on colour (the frame converted to RGB at the input's size), to compare with luma.
struct ColourCf {
    net: Net,
    scaled: Scaled,
    threshold: f64,
}

impl FaceFinder for ColourCf {
    fn find(&mut self, img: &Yuv420) -> Result<Vec<FaceBox>, DetectError> {
        let (w, h) = self.scaled.input_size(img.width, img.height);
        let s = self.scaled.scale(img.width, img.height);
        let mut rs = Resampler::default();
        let (mut y, mut u, mut v) = (Vec::new(), Vec::new(), Vec::new());
        let region = [0.0, 0.0, w as f64 / s, h as f64 / s];
        rs.resample(
            Gray::new(&img.y, img.width, img.height, img.width).unwrap(),
            region,
            w,
            h,
            &mut y,
        );
        let (cw, ch) = (img.chroma_width(), img.chroma_height());
        let half = region.map(|c| c / 2.0);
        rs.resample(Gray::new(&img.u, cw, ch, cw).unwrap(), half, w, h, &mut u);
        rs.resample(Gray::new(&img.v, cw, ch, cw).unwrap(), half, w, h, &mut v);
        let mut planes = vec![0u8; 3 * w * h];
        for i in 0..w * h {
            let rgb = ColorSpec::default().yuv_to_rgb([y[i] as f64, u[i] as f64, v[i] as f64]);
            for c in 0..3 {
                planes[c * w * h + i] = rgb[c].round().clamp(0.0, 255.0) as u8;
            }
        }
        let maps = self.net.run(&planes, w, h, 3)?;
        Ok(to_frame(
            maps.decode(self.threshold),
            s,
            img.width,
            img.height,
        ))
    }

    fn min_face(&self, width: usize, height: usize) -> f64 {
        self.scaled.min_face(width, height)
    }

    fn name(&self) -> &'static str {
        "centerface-colour"
    }
}

#[derive(Default, Clone)]
struct Tally {
    found: usize,
    total: usize,
    fp: usize,
    frames: usize,
}

impl Tally {
    fn add(&mut self, (found, fp): (usize, usize), faces: usize) {
        self.found += found;
        self.fp += fp;
        self.total += faces;
        self.frames += 1;
    }

    fn recall(&self) -> String {
        let pct = 100.0 * self.found as f64 / self.total.max(1) as f64;
        format!("{pct:.0}% ({}/{})", self.found, self.total)
    }
}

/// Tallies indexed `[finder][set or threshold][size]`.
type Grid = Vec<Vec<Vec<Tally>>>;

/// A finder under measurement: its label and the threshold it is scored at.
type Entry = (String, Box<dyn FaceFinder>, f64);

/// The face sets: name, pictures, faces per frame (in turn).
type Sets<'a> = [(&'a str, &'a [Source], &'a [usize]); 3];

/// Tallies `[finder][set][size]` at each finder's threshold, and `[finder][threshold][size]` over
/// all sets; `faces` faces (or all the set has) per set and size, picked evenly from the set, the
/// same ones at each size.
fn measure(
    finders: &mut [Entry],
    sets: &Sets<'_>,
    sizes: &[f64],
    faces: usize,
    thresholds: &[f64],
) -> (Grid, Grid) {
    let mut by_set = vec![vec![vec![Tally::default(); sizes.len()]; sets.len()]; finders.len()];
    let mut by_th =
        vec![vec![vec![Tally::default(); sizes.len()]; thresholds.len()]; finders.len()];
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for (si, &size) in sizes.iter().enumerate() {
        for (ki, (_, sources, layouts)) in sets.iter().enumerate() {
            let n = faces.min(sources.len());
            let picked: Vec<&Source> = (0..n).map(|i| &sources[i * sources.len() / n]).collect();
            let (mut next, mut i) = (0, 0);
            while next < n {
                let per_frame = layouts[i % layouts.len()].min(n - next);
                let per_frame = if 4.0 * size > H as f64 {
                    per_frame.min(2)
                } else {
                    per_frame
                };
                let (frame, gt) = scene(&picked, &mut next, per_frame, size, &mut rng);
                i += 1;
                for (fi, (_, finder, th)) in finders.iter_mut().enumerate() {
                    let found = finder.find(&frame).unwrap();
                    by_set[fi][ki][si].add(score(&found, &gt, *th), gt.len());
                    for (ti, &th) in thresholds.iter().enumerate() {
                        by_th[fi][ti][si].add(score(&found, &gt, th), gt.len());
                    }
                }
            }
        }
        eprintln!("face width {size} done");
    }
    (by_set, by_th)
}

fn table_header(first: &str, sizes: &[f64], last: &str) {
    let cols: Vec<String> = sizes.iter().map(|s| format!("{s} px")).collect();
    println!("| {first} | {} | {last} |", cols.join(" | "));
    println!("|{}", "---|".repeat(sizes.len() + 2));
}

fn row(name: &str, tallies: &[Tally]) {
    let cells: Vec<String> = tallies.iter().map(Tally::recall).collect();
    let fp: usize = tallies.iter().map(|t| t.fp).sum();
    let frames: usize = tallies.iter().map(|t| t.frames).sum();
    let fp = fp as f64 / frames.max(1) as f64;
    println!("| {name} | {} | {fp:.2} |", cells.join(" | "));
}

/// Milliseconds per 1280x720 frame: (minimum, median) of 25 runs on one frame with two faces.
fn timing(finder: &mut dyn FaceFinder, frame: &Yuv420) -> (f64, f64) {
    let mut ms: Vec<f64> = (0..25)
        .map(|_| {
            let t0 = Instant::now();
            finder.find(frame).unwrap();
            t0.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    ms.sort_by(f64::total_cmp);
    (ms[0], ms[ms.len() / 2])
}

fn data(dir: &Path) -> (Vec<Source>, Vec<Source>, Vec<Source>) {
    let london = london(dir, 1000);
    let (obama, turned, cut) = obama(dir);
    println!(
        "{} London pictures, {} Obama frames (every 10th), {} turned ones (nose off the jaw's \
         middle by >= {cut:.3} face widths)",
        london.len(),
        obama.len(),
        turned.len()
    );
    (london, obama, turned)
}

#[test]
#[ignore = "minutes of measurements; see docs/detectors.md"]
fn detector_figures() {
    let Some(dir) = shared_data("detector_figures") else {
        return;
    };
    let model = super::default_model_path();
    assert!(model.is_file(), "no CenterFace model: run `make deps`");
    let cf = |s: f64| CenterFace::open(&model, 48.0, 0.3).unwrap().with_scale(s);
    let hog = |s: f64| Hog::new(48.0, 0.0).unwrap().with_scale(s);
    let rule = CenterFace::open(&model, 48.0, 0.3).unwrap();
    let (rw, rh) = rule.input_size(W, H);
    let hog_rule = Hog::new(48.0, 0.0).unwrap();
    let (hw, hh) = hog_rule.input_size(W, H);
    let mut finders: Vec<Entry> = vec![
        ("CenterFace 320x192".into(), Box::new(cf(0.25)), 0.5),
        ("CenterFace 480x288".into(), Box::new(cf(0.375)), 0.5),
        (
            format!("CenterFace {rw}x{rh} (default)"),
            Box::new(rule),
            0.5,
        ),
        ("CenterFace 640x384".into(), Box::new(cf(0.5)), 0.5),
        ("HOG 480x270".into(), Box::new(hog(0.375)), 0.0),
        ("HOG 640x360".into(), Box::new(hog(0.5)), 0.0),
        ("HOG 960x540".into(), Box::new(hog(0.75)), 0.0),
        ("HOG 1280x720".into(), Box::new(hog(1.0)), 0.0),
        (
            format!("HOG {hw}x{hh} (min_face 48)"),
            Box::new(hog_rule),
            0.0,
        ),
    ];
    for s in [0.25, 0.375] {
        let scaled = Scaled::fixed(super::CENTERFACE_INPUT_FACE, s, 32);
        let (w, h) = scaled.input_size(W, H);
        let net = Net::load(&model).unwrap();
        let f = ColourCf {
            net,
            scaled,
            threshold: 0.3,
        };
        finders.push((format!("CenterFace {w}x{h}, colour"), Box::new(f), 0.5));
    }
    let (london, obama, turned) = data(&dir);
    let sets: Sets<'_> = [
        ("London", &london, &[1, 1, 2, 2, 4]),
        ("Obama", &obama, &[1, 2]),
        ("turned Obama", &turned, &[1]),
    ];
    let thresholds = [0.3, 0.4, 0.5, 0.6, 0.7];
    let (by_set, by_th) = measure(&mut finders, &sets, &SIZES, 60, &thresholds);
    for (ki, (set, _, _)) in sets.iter().enumerate() {
        println!("\nRecall, {set} faces, by face width in a 1280x720 frame:\n");
        table_header("finder", &SIZES, "false boxes / frame");
        for (fi, (name, _, _)) in finders.iter().enumerate() {
            row(name, &by_set[fi][ki]);
        }
    }
    println!("\nCenterFace's threshold, all sets together:\n");
    table_header("finder, threshold", &SIZES, "false boxes / frame");
    for (fi, (name, _, _)) in finders.iter().enumerate() {
        if name.starts_with("CenterFace") {
            for (ti, th) in thresholds.iter().enumerate() {
                row(&format!("{name}, {th}"), &by_th[fi][ti]);
            }
        }
    }
    // Empty frames, the clips' own frames (faces about 300 px, unscaled), and the cost.
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (two, _) = scene(&[&london[0], &london[1]], &mut 0, 2, 96.0, &mut rng);
    println!(
        "\nNo face (20 cluttered backgrounds), the Obama clips' own 1280x720 frames (20), cost:\n"
    );
    println!(
        "| finder | false boxes, no face | found, own frames | false boxes, own frames \
         (CenterFace at 0.4) | ms / frame, min (median) |"
    );
    println!("|---|---|---|---|---|");
    for (name, finder, th) in finders.iter_mut() {
        let (mut empty, mut own, mut own_low) = Default::default();
        let low = if name.starts_with("CenterFace") {
            0.4
        } else {
            *th
        };
        for i in 0..20 {
            let found = finder.find(&background(&mut rng)).unwrap();
            Tally::add(&mut empty, score(&found, &[], *th), 0);
            let src = &obama[i * obama.len() / 20];
            let found = finder.find(&src.img).unwrap();
            Tally::add(&mut own, score(&found, &[src.face], *th), 1);
            Tally::add(&mut own_low, score(&found, &[src.face], low), 1);
        }
        let (min, median) = timing(finder.as_mut(), &two);
        println!(
            "| {name} | {} | {} | {} ({}) | {min:.1} ({median:.1}) |",
            empty.fp,
            own.recall(),
            own.fp,
            own_low.fp
        );
    }
}

/// Recall near each default's limit, with every London picture and more frames.
#[test]
#[ignore = "minutes of measurements; see docs/detectors.md"]
fn detector_limits() {
    let Some(dir) = shared_data("detector_limits") else {
        return;
    };
    let model = super::default_model_path();
    assert!(model.is_file(), "no CenterFace model: run `make deps`");
    let (london, obama, turned) = data(&dir);
    let sets: Sets<'_> = [
        ("London", &london, &[1, 2, 4]),
        ("Obama", &obama, &[1, 2]),
        ("turned Obama", &turned, &[1]),
    ];
    let cf = CenterFace::open(&model, 48.0, 0.3).unwrap();
    let s = super::CENTERFACE_INPUT_FACE / cf.min_face(W, H);
    let (w, h) = cf.input_size(W, H);
    let mut finders: Vec<Entry> = vec![(format!("CenterFace {w}x{h}"), Box::new(cf), 0.5)];
    let sizes = [36.0, 38.0, 40.0, 42.0, 44.0, 46.0, 48.0, 52.0];
    let thresholds = [0.3, 0.4, 0.5, 0.6];
    let (by_set, by_th) = measure(&mut finders, &sets, &sizes, usize::MAX, &thresholds);
    let px: Vec<String> = sizes.iter().map(|f| format!("{:.1}", f * s)).collect();
    println!(
        "\nCenterFace at {w}x{h} (faces in its input: {} px):\n",
        px.join(", ")
    );
    table_header("set, threshold", &sizes, "false boxes / frame");
    for (ki, (set, _, _)) in sets.iter().enumerate() {
        row(&format!("{set}, 0.5"), &by_set[0][ki]);
    }
    for (ti, th) in thresholds.iter().enumerate() {
        row(&format!("all, {th}"), &by_th[0][ti]);
    }
    let mut finders: Vec<Entry> = vec![(
        "HOG 1280x720".into(),
        Box::new(Hog::new(48.0, 0.0).unwrap().with_scale(1.0)),
        0.0,
    )];
    let sizes = [48.0, 52.0, 56.0, 60.0, 64.0, 72.0];
    let (by_set, _) = measure(&mut finders, &sets, &sizes, usize::MAX, &[]);
    println!("\nHOG at 1280x720 (unscaled):\n");
    table_header("set", &sizes, "false boxes / frame");
    for (ki, (set, _, _)) in sets.iter().enumerate() {
        row(set, &by_set[0][ki]);
    }
}
