//! The audit's pass over the two videos: one thread per video decodes it, tracks every face of its
//! sampled frames (restarting at cuts) and embeds them; the calling thread pairs the samples frame
//! by frame (the bounded channels keep the two decoders in lockstep) and judges each original face
//! (`judge.rs`), keeping pictures of the worst (`worst.rs`). `report.rs` turns the records into
//! figures.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use crossbeam_channel::{bounded, Receiver, Sender};

use super::judge::{FaceFrame, Judge, Tracked};
use super::report::AuditReport;
use super::worst::{Kept, Worst};
use super::{AuditConfig, AuditError, IDENTITY_EVERY, IDENTITY_MIN};
use crate::frame::Yuv420;
use crate::landmarks::{to_ibug68, FrameLandmarks};
use crate::recognize::{Face68, FaceRecognizer};
use crate::track::{MultiTracker, ShotDetector, Tracker};
use crate::video::Decoder;

/// Samples in flight between each video's thread and the pairing.
const CHANNEL: usize = 4;

/// The result of an audit: the report and what it was computed from.
#[derive(Debug, Clone)]
pub struct Audit {
    pub report: AuditReport,
    pub faces: Vec<FaceFrame>,
    /// Pictures of the worst output faces (for `--sheet`), worst first.
    pub worst: Vec<Kept>,
}

struct Sample {
    index: u64,
    time: f64,
    image: Yuv420,
    faces: Vec<Tracked>,
}

/// How a video's thread ended: its frame count.
struct End {
    frames: u64,
}

/// Which faces a video's thread embeds.
#[derive(Clone, Copy)]
enum Embed {
    /// The original: enough for each face's identity (see [`IDENTITY_MIN`]).
    Identity,
    /// The output: every face found.
    All,
}

pub(super) fn run(config: &AuditConfig) -> Result<Audit, AuditError> {
    let start = Instant::now();
    let open = |path: &str| {
        Decoder::open(path, None).map_err(|e| AuditError::Video {
            path: path.to_string(),
            message: e.to_string(),
        })
    };
    let (orig, out) = (open(&config.original)?, open(&config.output)?);
    let (oi, ui) = (orig.info().clone(), out.info().clone());
    if (oi.width, oi.height) != (ui.width, ui.height) {
        return Err(AuditError::SizeMismatch {
            original: config.original.clone(),
            output: config.output.clone(),
            ow: oi.width,
            oh: oi.height,
            uw: ui.width,
            uh: ui.height,
        });
    }
    let mut recognizer = FaceRecognizer::open(config.face_model.as_deref())?;
    let target = match &config.target {
        Some(p) => Some(super::target::embedding(
            p,
            &mut recognizer,
            &config.tracker.tracker,
        )?),
        None => None,
    };
    let trackers = [(); 2].map(|_| {
        let finder = crate::detect::open(&config.detector)?;
        MultiTracker::new(config.tracker.clone(), finder).map_err(AuditError::from)
    });
    let [t_orig, t_out] = trackers;
    let (t_orig, t_out) = (t_orig?, t_out?);
    let (r_orig, r_out) = (recognizer.try_clone()?, recognizer.try_clone()?);
    // The pairing's own look for a face where the output's tracker has none.
    let mut judge = Judge {
        recognizer: recognizer.try_clone()?,
        probe: Tracker::new(config.tracker.tracker.clone())?,
        color: oi.color,
    };
    let stop = AtomicBool::new(false);
    let (tx_a, rx_a) = bounded(CHANNEL);
    let (tx_b, rx_b) = bounded(CHANNEL);
    let (faces, worst, compared, ends) = std::thread::scope(|s| {
        let stop = &stop;
        let a = s.spawn(move || read(orig, t_orig, r_orig, Embed::Identity, config, tx_a, stop));
        let b = s.spawn(move || read(out, t_out, r_out, Embed::All, config, tx_b, stop));
        let paired = pair(rx_a, rx_b, &mut judge, config);
        if paired.is_err() {
            stop.store(true, Ordering::Relaxed);
        }
        let ends = (
            a.join().map_err(|_| AuditError::Panicked),
            b.join().map_err(|_| AuditError::Panicked),
        );
        paired.map(|(f, w, n)| (f, w, n, ends))
    })?;
    let (end_a, end_b) = (ends.0??, ends.1??);
    let mut report = AuditReport::new(
        config,
        &faces,
        target.as_ref(),
        compared,
        end_a.frames,
        end_b.frames,
    );
    report.wall_s = start.elapsed().as_secs_f64();
    report.face_model = recognizer.path().display().to_string();
    let worst = worst.finish(&faces, config.keep_worst);
    Ok(Audit {
        report,
        faces,
        worst,
    })
}

/// One video's thread: decodes every frame, tracks and embeds the sampled ones, sends them.
fn read(
    mut video: Decoder,
    mut tracker: MultiTracker,
    mut recognizer: FaceRecognizer,
    embed: Embed,
    config: &AuditConfig,
    tx: Sender<Sample>,
    stop: &AtomicBool,
) -> Result<End, AuditError> {
    let info = video.info().clone();
    let tb = info.time_base.as_f64();
    let fps = info.frame_rate.map(|r| r.as_f64()).filter(|f| *f > 0.0);
    let mut first_pts = None;
    let mut embedded: HashMap<i64, usize> = HashMap::new();
    let mut sampled = 0u64;
    let mut frames = 0u64;
    let mut sending = true;
    let mut shots = ShotDetector::default();
    let mut recycled = None;
    let path = video.path().to_string();
    let video_err = |e: crate::video::VideoError| AuditError::Video {
        path: path.clone(),
        message: e.to_string(),
    };
    loop {
        if stop.load(Ordering::Relaxed) || config.max_frames.is_some_and(|m| frames >= m) {
            break;
        }
        let Some(f) = video.next_frame(recycled.take()).map_err(&video_err)? else {
            break;
        };
        frames += 1;
        if !sending || f.index % config.every as u64 != 0 {
            recycled = Some(f.image);
            continue;
        }
        let time = match (f.pts, fps) {
            (Some(p), _) => {
                let p0 = *first_pts.get_or_insert(p);
                (p - p0) as f64 * tb
            }
            (None, Some(r)) => f.index as f64 / r,
            (None, None) => f.index as f64 / 30.0,
        };
        // A cut moves the faces at once: the tracker starts afresh instead of following them.
        if shots.is_cut(&f.image.y, f.image.width, f.image.height) {
            tracker.cut();
        }
        let found = tracker.track(&f.image, time, &|_| true, usize::MAX);
        let mut faces = Vec::new();
        for face in found {
            let FrameLandmarks::Good(p) = face.landmarks else {
                tracing::debug!(frame = f.index, id = face.id, landmarks = ?face.landmarks, region = ?face.region, path = %path, "audit: no landmarks");
                continue;
            };
            let Ok(points) = Face68::try_from(to_ibug68(&p)) else {
                continue;
            };
            let n = embedded.entry(face.id).or_insert(0);
            let wanted = match embed {
                Embed::All => true,
                Embed::Identity => *n < IDENTITY_MIN || sampled.is_multiple_of(IDENTITY_EVERY),
            };
            let embedding = if wanted {
                recognizer.embed_frame(&f.image, info.color, &points, None)?
            } else {
                None
            };
            *n += embedding.is_some() as usize;
            faces.push(Tracked {
                id: face.id,
                points,
                embedding,
            });
        }
        sampled += 1;
        let sample = Sample {
            index: f.index,
            time,
            image: f.image,
            faces,
        };
        // When the pairing has stopped (the other video ended), only the frames are counted.
        sending = tx.send(sample).is_ok();
    }
    Ok(End { frames })
}

/// The pairing on the calling thread: both videos' samples, frame by frame.
fn pair(
    rx_a: Receiver<Sample>,
    rx_b: Receiver<Sample>,
    judge: &mut Judge,
    config: &AuditConfig,
) -> Result<(Vec<FaceFrame>, Worst, u64), AuditError> {
    let mut compared = 0u64;
    let mut faces = Vec::new();
    let mut worst = Worst::new(if config.keep_worst == 0 {
        0
    } else {
        (2 * config.keep_worst).max(16)
    });
    while let (Ok(a), Ok(b)) = (rx_a.recv(), rx_b.recv()) {
        if a.index != b.index {
            return Err(AuditError::Video {
                path: config.output.clone(),
                message: format!(
                    "sampled frames out of step ({} and {}): a decoder skipped a frame",
                    a.index, b.index
                ),
            });
        }
        compared += 1;
        let mut taken = vec![false; b.faces.len()];
        for fa in &a.faces {
            if let Some(e) = &fa.embedding {
                worst.identity(fa.id, e);
            }
            let record = judge.face(
                a.index, a.time, &a.image, &b.image, fa, &b.faces, &mut taken,
            )?;
            worst.consider(&record, &b.image, judge.color);
            faces.push(record);
        }
    }
    Ok((faces, worst, compared))
}
