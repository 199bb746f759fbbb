//! The encode stage: counts what was done to each frame's faces (and logs it), keeps the frames of the
//! side-by-side sheet, encodes, and sends the frame's buffers back to the decoder.

use std::sync::atomic::{AtomicBool, Ordering};

use crossbeam_channel::{Receiver, Sender};

use crate::frame::Yuv420;
use crate::video::{EncodeStats, Encoder, Passthrough};

use super::report::Tally;
use super::stats::{LatencyStats, ENCODE};
use super::{stage_span, Frame, PipelineError, StageError};

pub(crate) struct EncodeOutcome {
    pub tally: Tally,
    pub stats: LatencyStats,
    pub pairs: Vec<(Yuv420, Yuv420)>,
    /// What the encoder wrote.
    pub encoded: EncodeStats,
}

pub(crate) fn encode_stage(
    mut encoder: Encoder,
    rx: Receiver<Box<Frame>>,
    rx_tail: Receiver<Vec<Passthrough>>,
    recycle: Sender<Box<Frame>>,
    failed: &AtomicBool,
    progress: Option<indicatif::ProgressBar>,
    tally: Tally,
) -> Result<EncodeOutcome, PipelineError> {
    let mut out = EncodeOutcome {
        tally,
        stats: LatencyStats::default(),
        pairs: Vec::new(),
        encoded: EncodeStats::default(),
    };
    let upstream = || PipelineError::stage("encode", StageError::Upstream);
    for mut f in rx {
        if failed.load(Ordering::SeqCst) {
            encoder.abandon();
            return Err(upstream());
        }
        let span = stage_span(ENCODE, f.index);
        f.timings.start(ENCODE);
        if let Err(e) = out.tally.take(&f) {
            encoder.abandon();
            return Err(e);
        }
        if let Some(orig) = f.original.take() {
            out.pairs.push((orig, f.image.clone()));
        }
        let image = f.take_image();
        let passthrough = std::mem::take(&mut f.passthrough);
        f.image = match encoder.write(image, f.pts, passthrough) {
            Ok(img) => img,
            Err(e) => {
                encoder.abandon();
                return Err(e.into());
            }
        };
        f.timings.end(ENCODE);
        drop(span);
        out.stats.record(&f.timings);
        if let Some(pb) = &progress {
            pb.inc(1);
        }
        let _ = recycle.try_send(f);
    }
    if failed.load(Ordering::SeqCst) {
        encoder.abandon();
        return Err(upstream());
    }
    if let Ok(tail) = rx_tail.try_recv() {
        encoder.write_passthrough(tail)?;
    }
    out.encoded = encoder.finish()?;
    if let Some(log) = out.tally.log.take() {
        log.finish()?;
    }
    Ok(out)
}
