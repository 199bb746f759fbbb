//! The whole-frame face search on a thread of its own, for live runs: a search takes tens of
//! milliseconds, and done in the landmark stage it would hold that frame back by as much (end-to-end
//! p99). Here the landmark stage hands a copy of the frame to the search and goes on; the faces it
//! finds come back a few frames later and are matched to the faces followed then (a face moves little
//! in that time; a new face's own tracker re-finds it around the box).

use std::thread::JoinHandle;

use crossbeam_channel::{bounded, Receiver, Sender, TryRecvError};

use crate::detect::{DetectError, FaceBox, FaceFinder};
use crate::frame::Yuv420;

type Found = (u64, Result<Vec<FaceBox>, DetectError>, Yuv420);

/// A face finder running on its own thread, one search at a time.
pub(crate) struct Background {
    tx: Option<Sender<(u64, Yuv420)>>,
    rx: Receiver<Found>,
    spare: Option<Yuv420>,
    busy: bool,
    /// The frame number of the search running.
    started: u64,
    handle: Option<JoinHandle<()>>,
}

impl Background {
    pub(crate) fn new(mut finder: Box<dyn FaceFinder>) -> Background {
        let (tx, rx_job) = bounded::<(u64, Yuv420)>(1);
        let (tx_found, rx) = bounded::<Found>(1);
        let handle = std::thread::Builder::new()
            .name("fat-face-search".into())
            .spawn(move || {
                for (frame, img) in rx_job {
                    let found = finder.find(&img);
                    if tx_found.send((frame, found, img)).is_err() {
                        break;
                    }
                }
            })
            .ok();
        Background {
            tx: Some(tx),
            rx,
            spare: None,
            busy: false,
            started: 0,
            handle,
        }
    }

    /// The frame number of the search running, if one is.
    pub(crate) fn running(&self) -> Option<u64> {
        self.busy.then_some(self.started)
    }

    /// Starts a search of a copy of `img` (frame number `frame`); false when one is running.
    pub(crate) fn submit(&mut self, frame: u64, img: &Yuv420) -> bool {
        if self.busy {
            return false;
        }
        let mut copy = self.spare.take().unwrap_or_else(|| Yuv420::new(0, 0));
        copy.width = img.width;
        copy.height = img.height;
        for (dst, src) in [
            (&mut copy.y, &img.y),
            (&mut copy.u, &img.u),
            (&mut copy.v, &img.v),
        ] {
            dst.clear();
            dst.extend_from_slice(src);
        }
        match &self.tx {
            Some(tx) if tx.send((frame, copy)).is_ok() => {
                self.busy = true;
                self.started = frame;
                true
            }
            _ => false,
        }
    }

    /// Waits for the search running, if any, and gives its result.
    pub(crate) fn wait(&mut self) -> Option<(u64, Result<Vec<FaceBox>, DetectError>)> {
        if !self.busy {
            return None;
        }
        let r = self.rx.recv().ok();
        self.busy = false;
        r.map(|(frame, found, img)| {
            self.spare = Some(img);
            (frame, found)
        })
    }

    /// The result of the last search, when it has finished: its frame number and faces.
    pub(crate) fn poll(&mut self) -> Option<(u64, Result<Vec<FaceBox>, DetectError>)> {
        match self.rx.try_recv() {
            Ok((frame, found, img)) => {
                self.busy = false;
                self.spare = Some(img);
                Some((frame, found))
            }
            Err(TryRecvError::Empty) => None,
            Err(TryRecvError::Disconnected) => {
                self.busy = false;
                Some((
                    0,
                    Err(DetectError::Backend {
                        backend: "search thread",
                        message: "it stopped".into(),
                    }),
                ))
            }
        }
    }
}

impl Drop for Background {
    fn drop(&mut self) {
        self.tx.take();
        // The search in flight ends by itself; its result is dropped with the channel.
        while self.rx.try_recv().is_ok() {}
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}
