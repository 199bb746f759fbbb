//! Latency statistics: per stage, the time a frame spends inside the stage and waiting before it, and
//! end to end (decode start to encode end), in hdrhistogram with microsecond resolution.

use std::collections::BTreeMap;
use std::time::Instant;

use hdrhistogram::Histogram;
use serde::Serialize;

/// The stages of the pipeline, in order (see docs/ARCHITECTURE.md, 'Stages').
pub const STAGES: [&str; 7] = [
    "decode",
    "landmarks",
    "shape",
    "appearance",
    "composite",
    "verify",
    "encode",
];

/// The index of the last stage (the encoder offline, the sink live) in [`STAGES`].
pub const ENCODE: usize = STAGES.len() - 1;

/// When a stage took a frame and when it released it.
#[derive(Debug, Clone, Copy)]
pub struct StageTiming {
    pub took: Instant,
    pub released: Instant,
}

/// The instants of one frame's trip through the stages (index = stage).
#[derive(Debug, Clone, Copy)]
pub struct Timings(pub [Option<StageTiming>; STAGES.len()]);

impl Default for Timings {
    fn default() -> Self {
        Timings([None; STAGES.len()])
    }
}

impl Timings {
    pub fn start(&mut self, stage: usize) -> Instant {
        let now = Instant::now();
        self.0[stage] = Some(StageTiming {
            took: now,
            released: now,
        });
        now
    }

    pub fn end(&mut self, stage: usize) {
        if let Some(t) = &mut self.0[stage] {
            t.released = Instant::now();
        }
    }
}

/// Summary of one histogram, in milliseconds.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Summary {
    pub mean_ms: f64,
    pub p50_ms: f64,
    pub p95_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
    pub count: u64,
}

/// Accumulates frames' timings.
pub struct LatencyStats {
    inside: Vec<Histogram<u64>>,
    waiting: Vec<Histogram<u64>>,
    end_to_end: Histogram<u64>,
}

fn new_hist() -> Histogram<u64> {
    // 1 µs .. 1 h, 3 significant digits: the bounds are constants, so this cannot fail.
    Histogram::new_with_bounds(1, 3_600_000_000, 3).expect("valid histogram bounds")
}

fn micros(d: std::time::Duration) -> u64 {
    (d.as_micros() as u64).max(1)
}

impl Default for LatencyStats {
    fn default() -> Self {
        LatencyStats {
            inside: STAGES.iter().map(|_| new_hist()).collect(),
            waiting: STAGES.iter().map(|_| new_hist()).collect(),
            end_to_end: new_hist(),
        }
    }
}

impl LatencyStats {
    /// Records a frame that went through every stage up to (and including) the encoder.
    pub fn record(&mut self, t: &Timings) {
        let mut prev: Option<Instant> = None;
        let mut first: Option<Instant> = None;
        let mut last: Option<Instant> = None;
        for (i, st) in t.0.iter().enumerate() {
            let Some(st) = st else { continue };
            let _ = self.inside[i].record(micros(st.released.saturating_duration_since(st.took)));
            if let Some(p) = prev {
                let _ = self.waiting[i].record(micros(st.took.saturating_duration_since(p)));
            }
            prev = Some(st.released);
            first.get_or_insert(st.took);
            last = Some(st.released);
        }
        if let (Some(a), Some(b)) = (first, last) {
            let _ = self
                .end_to_end
                .record(micros(b.saturating_duration_since(a)));
        }
    }

    /// Adds another's frames to these.
    pub fn add(&mut self, other: &LatencyStats) {
        for (a, b) in self.inside.iter_mut().zip(&other.inside) {
            let _ = a.add(b);
        }
        for (a, b) in self.waiting.iter_mut().zip(&other.waiting) {
            let _ = a.add(b);
        }
        let _ = self.end_to_end.add(&other.end_to_end);
    }

    fn summary(h: &Histogram<u64>) -> Summary {
        let ms = |v: u64| v as f64 / 1000.0;
        if h.is_empty() {
            return Summary {
                mean_ms: 0.0,
                p50_ms: 0.0,
                p95_ms: 0.0,
                p99_ms: 0.0,
                max_ms: 0.0,
                count: 0,
            };
        }
        Summary {
            mean_ms: h.mean() / 1000.0,
            p50_ms: ms(h.value_at_quantile(0.5)),
            p95_ms: ms(h.value_at_quantile(0.95)),
            p99_ms: ms(h.value_at_quantile(0.99)),
            max_ms: ms(h.max()),
            count: h.len(),
        }
    }

    /// Time inside each stage.
    pub fn stages(&self) -> BTreeMap<String, Summary> {
        STAGES
            .iter()
            .zip(&self.inside)
            .map(|(n, h)| (n.to_string(), Self::summary(h)))
            .collect()
    }

    /// Time waiting in the channel before each stage.
    pub fn waits(&self) -> BTreeMap<String, Summary> {
        STAGES
            .iter()
            .zip(&self.waiting)
            .map(|(n, h)| (n.to_string(), Self::summary(h)))
            .skip(1)
            .collect()
    }

    pub fn end_to_end(&self) -> Summary {
        Self::summary(&self.end_to_end)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn inside_waiting_and_end_to_end_add_up() {
        let t0 = Instant::now();
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        let mut t = Timings::default();
        // decode 0..2, landmarks 5..6, shape 6..10, appearance 10..11, composite 12..14,
        // verify 14..15, encode 15..20
        let spans = [
            (0, 2),
            (5, 6),
            (6, 10),
            (10, 11),
            (12, 14),
            (14, 15),
            (15, 20),
        ];
        for (i, (a, b)) in spans.iter().enumerate() {
            t.0[i] = Some(StageTiming {
                took: at(*a),
                released: at(*b),
            });
        }
        let mut s = LatencyStats::default();
        s.record(&t);
        let stages = s.stages();
        assert!((stages["shape"].p50_ms - 4.0).abs() < 0.01);
        assert!((stages["encode"].mean_ms - 5.0).abs() < 0.01);
        assert!((s.waits()["landmarks"].p50_ms - 3.0).abs() < 0.01);
        assert!((s.end_to_end().p99_ms - 20.0).abs() < 0.05);
        // inside + waiting over all stages is the end-to-end time.
        let total: f64 = stages.values().map(|v| v.mean_ms).sum::<f64>()
            + s.waits().values().map(|v| v.mean_ms).sum::<f64>();
        assert!((total - 20.0).abs() < 0.05, "{total}");
    }
}
