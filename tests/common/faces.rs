//! Test clips with several faces, composed with the ffmpeg command line from one-face sources, and
//! their ground truth: the sources' landmarks moved exactly as the pixels were, one face id per
//! source face, written as the OpenFace CSV that `fat` reads.
//!
//! Used by `tests/every_face.rs` with `leak.rs` (included there with `#[path]`, so that the other
//! test binaries do not compile them).

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::common::{decode_all, samples};

/// 68 points (iBUG order) in frame pixels, origin at the centre of the top-left pixel.
pub type Pts = Vec<[f64; 2]>;

/// One-face source video and its landmarks, from frame `start` on.
#[derive(Clone)]
pub struct Source {
    pub video: PathBuf,
    pub csv: PathBuf,
    pub width: usize,
    pub height: usize,
    pub fps: f64,
    pub start: usize,
    /// The face of frame `start + i` (every frame of the sources has one).
    pub faces: Vec<Pts>,
}

impl Source {
    /// The repository's synthetic sample, 480x360, 90 frames.
    pub fn sample() -> Source {
        Source::open(&samples().join("clip.mp4"), &samples().join("clip.csv"))
    }

    /// A real talking head, `../shared/data/obama/NAME.mp4`, 1280x720.
    pub fn obama(data: &Path, name: &str) -> Source {
        let dir = data.join("obama");
        Source::open(
            &dir.join(format!("{name}.mp4")),
            &dir.join(format!("{name}.openface.csv")),
        )
    }

    fn open(video: &Path, csv: &Path) -> Source {
        let probe = Command::new("ffprobe")
            .args(["-v", "error", "-select_streams", "v:0", "-of", "csv=p=0"])
            .args(["-show_entries", "stream=width,height,r_frame_rate"])
            .arg(video)
            .output()
            .expect("running ffprobe");
        let text = String::from_utf8_lossy(&probe.stdout);
        let f: Vec<&str> = text.trim().split(',').collect();
        let (num, den) = f[2].split_once('/').unwrap();
        let faces = read_openface(csv)
            .into_iter()
            .map(|mut rows| rows.remove(0).1)
            .collect();
        Source {
            video: video.to_path_buf(),
            csv: csv.to_path_buf(),
            width: f[0].parse().unwrap(),
            height: f[1].parse().unwrap(),
            fps: num.parse::<f64>().unwrap() / den.parse::<f64>().unwrap(),
            start: 0,
            faces,
        }
    }

    /// The same source from `k` frames later on.
    pub fn from(&self, k: usize) -> Source {
        Source {
            start: self.start + k,
            faces: self.faces[k..].to_vec(),
            ..self.clone()
        }
    }

    /// ffmpeg filter: this input's `n` frames from `start`, timestamps from 0.
    fn trim(&self, input: usize, n: usize) -> String {
        assert!(self.faces.len() >= n, "{:?} is too short", self.video);
        format!(
            "[{input}:v]trim=start_frame={}:end_frame={},setpts=PTS-STARTPTS",
            self.start,
            self.start + n
        )
    }
}

/// Ground truth of a clip: per frame, each visible face as (face id, points).
#[derive(Clone, Debug)]
pub struct Truth {
    pub width: usize,
    pub height: usize,
    pub fps: f64,
    pub frames: Vec<Vec<(u32, Pts)>>,
}

impl Truth {
    /// The same faces with every point mapped by `f` (for landmark files that do not fit).
    pub fn mapped(&self, f: impl Fn([f64; 2]) -> [f64; 2]) -> Truth {
        let mut t = self.clone();
        for faces in &mut t.frames {
            for (_, p) in faces.iter_mut() {
                p.iter_mut().for_each(|q| *q = f(*q));
            }
        }
        t
    }

    /// Writes the OpenFace 2.x CSV `fat` reads: one row per frame and face, `frame` 1-based.
    pub fn write_csv(&self, path: &Path) {
        let mut s = String::from("frame, face_id, timestamp, confidence, success");
        for axis in ["x", "y"] {
            for i in 0..68 {
                s.push_str(&format!(", {axis}_{i}"));
            }
        }
        s.push('\n');
        for (i, faces) in self.frames.iter().enumerate() {
            for (id, p) in faces {
                s.push_str(&format!(
                    "{}, {id}, {:.3}, 0.98, 1",
                    i + 1,
                    i as f64 / self.fps
                ));
                for axis in 0..2 {
                    for q in p {
                        s.push_str(&format!(", {:.3}", q[axis]));
                    }
                }
                s.push('\n');
            }
        }
        std::fs::write(path, s).unwrap();
    }
}

/// A composed test clip: the video, its landmark file and the truth that file was written from.
pub struct Clip {
    pub video: PathBuf,
    pub csv: PathBuf,
    pub truth: Truth,
}

impl Clip {
    /// A source as it is, with its own landmark file; not re-encoded.
    pub fn single(src: &Source) -> Clip {
        assert_eq!(src.start, 0);
        Clip {
            video: src.video.clone(),
            csv: src.csv.clone(),
            truth: Truth {
                width: src.width,
                height: src.height,
                fps: src.fps,
                frames: src.faces.iter().map(|p| vec![(0, p.clone())]).collect(),
            },
        }
    }

    /// Two people side by side: `a` (face 0) left, `b` (face 1) right, each scaled by `s`.
    pub fn side_by_side(dir: &Path, a: &Source, b: &Source, n: usize, s: f64) -> Clip {
        let (w, h) = (even(a.width as f64 * s), even(a.height as f64 * s));
        let filter = format!(
            "{},scale={w}:{h}[a];{},scale={w}:{h}[b];[a][b]hstack=inputs=2",
            a.trim(0, n),
            b.trim(1, n)
        );
        let (sa, sb) = (scaling(a, w, h), scaling(b, w, h));
        let frames = (0..n)
            .map(|i| {
                vec![
                    (0, map(&a.faces[i], &sa)),
                    (1, map(&b.faces[i], |q| add(sb(q), w as f64, 0.0))),
                ]
            })
            .collect();
        compose(dir, "side_by_side", &[a, b], &filter, 2 * w, h, frames)
    }

    /// A cut: `n` frames of `a` (face 0), then `n` of `b` (face 1) moved by (dx, dy) (even).
    pub fn cut(dir: &Path, a: &Source, b: &Source, n: usize, dx: i64, dy: i64) -> Clip {
        assert_eq!((a.width, a.height), (b.width, b.height));
        let p = dx.abs().max(dy.abs());
        let filter = format!(
            "{}[a];{},pad=iw+{}:ih+{}:{p}:{p},crop={}:{}:{}:{}[b];[a][b]concat=n=2:v=1:a=0",
            a.trim(0, n),
            b.trim(1, n),
            2 * p,
            2 * p,
            b.width,
            b.height,
            p - dx,
            p - dy
        );
        let mut frames: Vec<_> = (0..n).map(|i| vec![(0, a.faces[i].clone())]).collect();
        frames
            .extend((0..n).map(|i| vec![(1, map(&b.faces[i], |q| add(q, dx as f64, dy as f64)))]));
        compose(dir, "cut", &[a, b], &filter, a.width, a.height, frames)
    }

    /// A pan: still for 10 frames, then the view moves right for 20 frames until the face has left
    /// across the left edge, then 10 frames without a face. A face partly outside keeps its row
    /// (points beyond the edge, as trackers extrapolate them); a face wholly outside has none.
    pub fn pan_out(dir: &Path, src: &Source) -> Clip {
        let n = 40;
        let right = src.faces[..n]
            .iter()
            .flatten()
            .map(|q| q[0])
            .fold(0.0, f64::max);
        let step = 2 * ((right as i64 + 20) / 40 + 1); // even, and 20 steps clear the face
        assert!(step * 20 <= src.width as i64);
        let shift = |i: usize| (step * (i as i64 - 10).clamp(0, 20)) as f64;
        let filter = format!(
            "{},pad=iw*2:ih:0:0,crop={}:{}:'{step}*min(max(n-10,0),20)':0",
            src.trim(0, n),
            src.width,
            src.height
        );
        let frames = (0..n)
            .map(|i| {
                let p = map(&src.faces[i], |q| add(q, -shift(i), 0.0));
                let inside = p.iter().any(|q| q[0] >= 0.0);
                if inside {
                    vec![(0, p)]
                } else {
                    vec![]
                }
            })
            .collect();
        compose(
            dir,
            "pan_out",
            &[src],
            &filter,
            src.width,
            src.height,
            frames,
        )
    }

    /// A rolled head: the first `n` frames of `src` rotated by `degrees` clockwise about the frame's
    /// centre (ffmpeg's `rotate`, corners filled black), the frame size kept. A face partly outside
    /// keeps its row; a face wholly outside has none.
    pub fn rotated(dir: &Path, src: &Source, n: usize, degrees: f64) -> Clip {
        let a = degrees.to_radians();
        let filter = format!("{},rotate={a}:fillcolor=black", src.trim(0, n));
        let (cx, cy) = (src.width as f64 / 2.0, src.height as f64 / 2.0);
        let (c, s) = (a.cos(), a.sin());
        // Pixel centres: point q is at q + 0.5 in the rotation's continuous coordinates.
        let turn = |q: [f64; 2]| {
            let (x, y) = (q[0] + 0.5 - cx, q[1] + 0.5 - cy);
            [cx + c * x - s * y - 0.5, cy + s * x + c * y - 0.5]
        };
        let frames = (0..n)
            .map(|i| {
                let p = map(&src.faces[i], turn);
                let inside = p.iter().any(|q| {
                    q[0] >= 0.0
                        && q[1] >= 0.0
                        && q[0] < src.width as f64
                        && q[1] < src.height as f64
                });
                if inside {
                    vec![(0, p)]
                } else {
                    vec![]
                }
            })
            .collect();
        let name = format!("rotated{}", degrees.round() as i64);
        compose(dir, &name, &[src], &filter, src.width, src.height, frames)
    }

    /// A small face: `src` scaled by `s` and placed at (x, y) (even) on a black 1280x720 canvas.
    pub fn small(dir: &Path, src: &Source, n: usize, s: f64, x: usize, y: usize) -> Clip {
        let (w, h) = (even(src.width as f64 * s), even(src.height as f64 * s));
        let filter = format!("{},scale={w}:{h},pad=1280:720:{x}:{y}", src.trim(0, n));
        let sc = scaling(src, w, h);
        let frames = (0..n)
            .map(|i| vec![(0, map(&src.faces[i], |q| add(sc(q), x as f64, y as f64)))])
            .collect();
        compose(dir, "small", &[src], &filter, 1280, 720, frames)
    }

    /// A fast small face: `src` scaled by `s` (its whole frame, background and all) moving across a
    /// black 1280x720 canvas at `v` px a frame (even), from x = 0 right for `n / 2` frames and back,
    /// at height `y` (even).
    pub fn moving(dir: &Path, src: &Source, n: usize, s: f64, v: usize, y: usize) -> Clip {
        let (w, h) = (even(src.width as f64 * s), even(src.height as f64 * s));
        let m = n - n % 2;
        assert!(
            v * m / 2 + w <= 1280 + w / 2,
            "the face would leave the canvas"
        );
        let filter = format!(
            "{},scale={w}:{h},pad=2560:720:1280:{y},crop=1280:720:'1280-{v}*min(n,{m}-n)':0",
            src.trim(0, n)
        );
        let sc = scaling(src, w, h);
        let frames = (0..n)
            .map(|i| {
                let x = (v * i.min(m.saturating_sub(i))) as f64;
                vec![(0, map(&src.faces[i], |q| add(sc(q), x, y as f64)))]
            })
            .collect();
        compose(dir, "moving", &[src], &filter, 1280, 720, frames)
    }
}

fn even(v: f64) -> usize {
    (v / 2.0).round() as usize * 2
}

fn add(q: [f64; 2], dx: f64, dy: f64) -> [f64; 2] {
    [q[0] + dx, q[1] + dy]
}

fn map(p: &Pts, f: impl Fn([f64; 2]) -> [f64; 2]) -> Pts {
    p.iter().map(|&q| f(q)).collect()
}

/// Where swscale puts a point when `src` is scaled to w x h (pixel centres map to pixel centres).
fn scaling(src: &Source, w: usize, h: usize) -> impl Fn([f64; 2]) -> [f64; 2] {
    let (sx, sy) = (w as f64 / src.width as f64, h as f64 / src.height as f64);
    move |q| [(q[0] + 0.5) * sx - 0.5, (q[1] + 0.5) * sy - 0.5]
}

/// Runs ffmpeg on `filter` (its last output unlabelled), checks the result's size and frame count,
/// and writes the landmark file.
fn compose(
    dir: &Path,
    name: &str,
    inputs: &[&Source],
    filter: &str,
    w: usize,
    h: usize,
    frames: Vec<Vec<(u32, Pts)>>,
) -> Clip {
    let video = dir.join(format!("{name}.mp4"));
    let mut c = Command::new("ffmpeg");
    c.args(["-v", "error", "-y"]);
    for s in inputs {
        c.arg("-i").arg(&s.video);
    }
    c.arg("-filter_complex")
        .arg(format!("{filter}[v]"))
        .args(["-map", "[v]", "-an", "-fps_mode", "passthrough"])
        .args(["-c:v", "libx264", "-preset", "veryfast", "-crf", "14"])
        .args(["-pix_fmt", "yuv420p"])
        .arg(&video);
    let out = c.output().expect("running ffmpeg");
    assert!(
        out.status.success(),
        "ffmpeg {filter}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let decoded = decode_all(&video);
    assert_eq!(decoded.frames.len(), frames.len(), "{name}: frame count");
    let img = &decoded.frames[0].1;
    assert_eq!((img.width, img.height), (w, h), "{name}: size");
    let truth = Truth {
        width: w,
        height: h,
        fps: inputs[0].fps,
        frames,
    };
    let csv = dir.join(format!("{name}.csv"));
    truth.write_csv(&csv);
    Clip { video, csv, truth }
}

/// Every row of an OpenFace CSV with `success` 1, per frame (1-based `frame` → index), as (face id,
/// points); columns found by name.
pub fn read_openface(path: &Path) -> Vec<Vec<(u32, Pts)>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').map(str::trim).collect();
    let col = |name: &str| header.iter().position(|h| *h == name);
    let (frame, id, ok) = (col("frame").unwrap(), col("face_id"), col("success"));
    let (x0, y0) = (col("x_0").unwrap(), col("y_0").unwrap());
    let mut out: Vec<Vec<(u32, Pts)>> = Vec::new();
    for line in lines.filter(|l| !l.trim().is_empty()) {
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        if ok.is_some_and(|c| f[c] != "1") {
            continue;
        }
        let i: usize = f[frame].parse::<usize>().unwrap() - 1;
        let num = |c: usize| f[c].parse::<f64>().unwrap();
        let p = (0..68).map(|k| [num(x0 + k), num(y0 + k)]).collect();
        if out.len() <= i {
            out.resize(i + 1, Vec::new());
        }
        out[i].push((id.map_or(0, |c| f[c].parse().unwrap()), p));
    }
    out
}

/// The iBUG 68-point index of each point's mirror image (left ↔ right).
pub fn mirror_index(i: usize) -> usize {
    const PAIRS: [(usize, usize); 29] = [
        (17, 26),
        (18, 25),
        (19, 24),
        (20, 23),
        (21, 22),
        (31, 35),
        (32, 34),
        (36, 45),
        (37, 44),
        (38, 43),
        (39, 42),
        (40, 47),
        (41, 46),
        (48, 54),
        (49, 53),
        (50, 52),
        (55, 59),
        (56, 58),
        (60, 64),
        (61, 63),
        (65, 67),
        (0, 16),
        (1, 15),
        (2, 14),
        (3, 13),
        (4, 12),
        (5, 11),
        (6, 10),
        (7, 9),
    ];
    PAIRS
        .iter()
        .find_map(|&(a, b)| (a == i).then_some(b).or((b == i).then_some(a)))
        .unwrap_or(i)
}

/// The sample target mirrored (another "person" for a second target): a PNG and its `.pts`.
pub fn mirrored_sample_target(dir: &Path) -> (PathBuf, PathBuf) {
    let png = dir.join("mirrored.png");
    let st = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-i"])
        .arg(samples().join("target.png"))
        .args(["-vf", "hflip"])
        .arg(&png)
        .status()
        .unwrap();
    assert!(st.success());
    let w = image::image_dimensions(&png).unwrap().0 as f64;
    let text = std::fs::read_to_string(samples().join("target.pts")).unwrap();
    let pts: Vec<[f64; 2]> = text
        .lines()
        .filter_map(|l| {
            let v: Vec<f64> = l
                .split_whitespace()
                .filter_map(|t| t.parse().ok())
                .collect();
            (v.len() == 2 && !l.contains(':')).then(|| [v[0], v[1]])
        })
        .collect();
    assert_eq!(pts.len(), 68);
    let mut s = String::from("version: 1\nn_points:  68\n{\n");
    for i in 0..68 {
        let q = pts[mirror_index(i)];
        s.push_str(&format!("{:.3} {:.3}\n", w - 1.0 - q[0], q[1]));
    }
    s.push_str("}\n");
    let p = dir.join("mirrored.pts");
    std::fs::write(&p, s).unwrap();
    (png, p)
}
