//! The stage graph that `fat deidentify` and `fat live` share: after a front end's landmark stage,
//! shape → appearance → composite → verify, each on a thread of its own, joined by bounded channels
//! so that a slow stage holds the ones before it back. A front end keeps only its source (offline:
//! decode and the look-behind; live: capture and the newest-frame selection) and its sink (the
//! encoder; the window, device and recording).
//!
//! The first stage to fail sets the shared `failed` flag, which the others check before each frame;
//! a closed channel ends a stage quietly. [`Joins::join`] returns the first error in the graph's
//! order, a panic counting as one.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::thread::{Scope, ScopedJoinHandle};

use crossbeam_channel::{bounded, Receiver, Sender};

use super::verify::{verify_stage, VerifyConfig};
use super::{
    AppearanceStage, CompositeStage, Frame, PipelineError, ShapeStage, StageError, TargetKit,
    VerifyStage, STAGES,
};
use crate::animate::CopyAppearance;
use crate::composite::{CompositeOptions, ObscureStyle};

/// A span for one frame's time in one stage, for `fat bench --trace` (a Chrome trace written through
/// `tracing`; target `fat::frames`, level TRACE, so it costs nothing when no one listens).
pub(crate) fn stage_span(stage: usize, frame: u64) -> tracing::span::EnteredSpan {
    match stage {
        0 => tracing::trace_span!(target: "fat::frames", "decode", frame).entered(),
        1 => tracing::trace_span!(target: "fat::frames", "landmarks", frame).entered(),
        2 => tracing::trace_span!(target: "fat::frames", "shape", frame).entered(),
        3 => tracing::trace_span!(target: "fat::frames", "appearance", frame).entered(),
        4 => tracing::trace_span!(target: "fat::frames", "composite", frame).entered(),
        5 => tracing::trace_span!(target: "fat::frames", "verify", frame).entered(),
        _ => tracing::trace_span!(target: "fat::frames", "encode", frame).entered(),
    }
}

/// The first error of joined stages (after `first`, an error already met), a panic counting as one.
pub(crate) fn first_error<const N: usize>(
    first: Option<PipelineError>,
    joined: [(std::thread::Result<Result<(), PipelineError>>, &'static str); N],
) -> Option<PipelineError> {
    let mut first = first;
    for (r, stage) in joined {
        let e = match r {
            Ok(Ok(())) => continue,
            Ok(Err(e)) => e,
            Err(_) => PipelineError::stage(stage, StageError::Panicked),
        };
        first.get_or_insert(e);
    }
    first
}

/// A stage that maps each frame and passes it on.
pub(crate) fn map_stage(
    stage: usize,
    rx: Receiver<Box<Frame>>,
    tx: Sender<Box<Frame>>,
    failed: &AtomicBool,
    mut work: impl FnMut(&mut Frame) -> Result<(), StageError>,
) -> Result<(), PipelineError> {
    for mut f in rx {
        if failed.load(Ordering::SeqCst) {
            break;
        }
        let span = stage_span(stage, f.index);
        f.timings.start(stage);
        work(&mut f).map_err(|e| PipelineError::stage(STAGES[stage], e))?;
        f.timings.end(stage);
        drop(span);
        if tx.send(f).is_err() {
            break;
        }
    }
    Ok(())
}

/// What the shared stages are made from.
pub(crate) struct StageSetup<'k> {
    pub kits: &'k [TargetKit],
    /// Each face's neutral shape when known before the run (a landmark file, a first pass).
    pub neutrals: Option<BTreeMap<i64, Vec<crate::Point>>>,
    /// The method index of each target's kit (live cycles it).
    pub current: Arc<AtomicUsize>,
    /// The source's own appearance change per face, for `--method copy`, measured before the run.
    pub copy: BTreeMap<i64, CopyAppearance>,
    pub composite: CompositeOptions,
    pub others: ObscureStyle,
    pub verify: &'k VerifyConfig,
}

/// The four shared stages, made before the threads start (so that a bad configuration fails before
/// any work) and lent to them.
pub(crate) struct Stages<'k> {
    shape: ShapeStage<'k>,
    appearance: AppearanceStage<'k>,
    composite: CompositeStage<'k>,
    verify: VerifyStage,
}

/// The shared stages' threads, to join in order.
pub(crate) struct Joins<'s>(
    Vec<(
        ScopedJoinHandle<'s, Result<(), PipelineError>>,
        &'static str,
    )>,
);

impl<'k> Stages<'k> {
    pub(crate) fn new(setup: StageSetup<'k>) -> Result<Stages<'k>, PipelineError> {
        Ok(Stages {
            shape: ShapeStage::new(setup.kits, setup.neutrals),
            appearance: AppearanceStage::new(setup.kits, setup.current, setup.copy),
            composite: CompositeStage::new(setup.kits, setup.composite, setup.others),
            verify: VerifyStage::new(setup.verify)?,
        })
    }

    /// Frames the verify stage may hold back for its small-face check (offline), for sizing the
    /// recycle pool.
    pub(crate) fn held(&self) -> usize {
        self.verify.window()
    }

    /// How many small-face checks the verifier ran.
    pub(crate) fn small_checks(&self) -> u64 {
        self.verify.small_checks()
    }

    /// Starts the four stages on `scope`, reading the landmark stage's frames from `rx`, with
    /// channels of `capacity` between them; returns the verified frames' receiver and the threads.
    pub(crate) fn spawn<'s, 'e>(
        &'s mut self,
        scope: &'s Scope<'s, 'e>,
        rx: Receiver<Box<Frame>>,
        capacity: usize,
        failed: &'s AtomicBool,
    ) -> (Receiver<Box<Frame>>, Joins<'s>)
    where
        'k: 's,
    {
        let (tx_shape, rx_app) = bounded::<Box<Frame>>(capacity);
        let (tx_app, rx_comp) = bounded::<Box<Frame>>(capacity);
        let (tx_comp, rx_ver) = bounded::<Box<Frame>>(capacity);
        let (tx_ver, rx_out) = bounded::<Box<Frame>>(capacity);
        let stop = move |r: Result<(), PipelineError>| {
            if r.is_err() {
                failed.store(true, Ordering::SeqCst);
            }
            r
        };
        let Stages {
            shape,
            appearance,
            composite,
            verify,
        } = self;
        let joins = vec![
            (
                scope.spawn(move || stop(map_stage(2, rx, tx_shape, failed, |f| shape.apply(f)))),
                "shape",
            ),
            (
                scope.spawn(move || {
                    stop(map_stage(3, rx_app, tx_app, failed, |f| {
                        appearance.apply(f)
                    }))
                }),
                "appearance",
            ),
            (
                scope.spawn(move || {
                    stop(map_stage(4, rx_comp, tx_comp, failed, |f| {
                        composite.apply(f)
                    }))
                }),
                "composite",
            ),
            (
                scope.spawn(move || stop(verify_stage(rx_ver, tx_ver, failed, verify))),
                "verify",
            ),
        ];
        (rx_out, Joins(joins))
    }
}

impl Joins<'_> {
    /// Joins the four stages; the first error, after `first` (the front end's stages before them).
    pub(crate) fn join(self, first: Option<PipelineError>) -> Option<PipelineError> {
        let mut first = first;
        for (h, stage) in self.0 {
            first = first_error(first, [(h.join(), stage)]);
        }
        first
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::GeometryError;

    fn frame(index: u64) -> Box<Frame> {
        Frame::reuse(
            None,
            crate::video::DecodedFrame {
                index,
                pts: None,
                duration: None,
                image: crate::frame::Yuv420::new(4, 4),
                passthrough: Vec::new(),
            },
            None,
        )
    }

    #[test]
    fn a_stage_error_names_the_stage_and_keeps_its_cause() {
        let (tx, rx) = bounded(2);
        let (tx_out, rx_out) = bounded(2);
        tx.send(frame(0)).unwrap();
        tx.send(frame(1)).unwrap();
        drop(tx);
        let failed = AtomicBool::new(false);
        let r = map_stage(2, rx, tx_out, &failed, |f| {
            if f.index == 1 {
                Err(GeometryError::Degenerate("test".into()).into())
            } else {
                Ok(())
            }
        });
        match r {
            Err(PipelineError::Stage {
                stage: "shape",
                source: StageError::Geometry(GeometryError::Degenerate(m)),
            }) => assert_eq!(m, "test"),
            other => panic!("expected the shape stage's geometry error, got {other:?}"),
        }
        assert_eq!(
            rx_out.try_iter().count(),
            1,
            "the frame before the error passed"
        );
    }

    #[test]
    fn a_panicked_stage_is_an_error_of_its_own_after_the_first() {
        let joined = std::thread::scope(|s| {
            let h = s.spawn(|| -> Result<(), PipelineError> { panic!("test panic") });
            let ok = s.spawn(|| -> Result<(), PipelineError> { Ok(()) });
            [(ok.join(), "decode"), (h.join(), "landmarks")]
        });
        match first_error(None, joined) {
            Some(PipelineError::Stage {
                stage: "landmarks",
                source: StageError::Panicked,
            }) => {}
            other => panic!("expected a panicked landmarks stage, got {other:?}"),
        }
        let earlier = PipelineError::Usage("first");
        let joined = std::thread::scope(|s| {
            let h = s.spawn(|| -> Result<(), PipelineError> { panic!("test panic") });
            [(h.join(), "shape")]
        });
        assert!(matches!(
            first_error(Some(earlier), joined),
            Some(PipelineError::Usage("first"))
        ));
    }
}
