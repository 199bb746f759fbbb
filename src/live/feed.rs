//! Landmarks that arrive while the video plays: another process (a tracker) writes one line per frame
//! to stdin, a FIFO or file, or a local TCP or UDP socket, and `fat live` joins them to its frames.
//!
//! # Line formats
//! Each line is one face in one frame, in either of two formats (they may not be mixed on one source):
//! - **OpenFace CSV**: a header line first (`frame, face_id, timestamp, confidence, success, x_0 …
//!   x_67, y_0 … y_67`, columns found by name, as in [`crate::landmarks::read_openface_csv`]), then one
//!   row per frame. `frame` is 1-based, as OpenFace writes it.
//! - **JSON lines**: `{"frame": 12, "timestamp": 0.4, "confidence": 0.97, "success": 1,
//!   "landmarks": [[x, y], …]}` with 68 (iBUG) or 66 points in frame pixels (`points` is accepted for
//!   `landmarks`). Either `frame` (1-based) or `timestamp` (seconds since the run's first frame) is needed;
//!   `confidence` and `success` are optional. `face_id` other than 0 is ignored.
//!
//! # Joining
//! A row belongs to the frame with its number (frames count from 1 in the input's order, restarting
//! when `--loop` starts the input again), or, for rows with only a timestamp, to the frame whose time
//! is within half a frame of it. The landmark stage waits at most `wait` for a frame's row and then
//! goes on without it (the privacy gate holds the last face, then obscures): a late row never stalls
//! the video. A source that stops (end of file, closed socket) leaves every later frame without
//! landmarks, so its faces are obscured.

use std::collections::VecDeque;
use std::io::BufRead;
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use crate::landmarks::{CsvLineParser, FrameLandmarks, LandmarkRow};

/// Where live landmarks come from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FeedSpec {
    Stdin,
    /// A FIFO (or a file that is read as it grows is not supported: a file is read once to its end).
    Path(std::path::PathBuf),
    /// `tcp://HOST:PORT`: fat listens there and reads each connection in turn.
    Tcp(String),
    /// `udp://HOST:PORT`: fat binds there; each datagram holds one or more lines.
    Udp(String),
}

impl FeedSpec {
    pub fn parse(spec: &str) -> Result<FeedSpec, String> {
        if spec == "-" || spec == "stdin" {
            return Ok(FeedSpec::Stdin);
        }
        for (scheme, make) in [
            ("tcp://", FeedSpec::Tcp as fn(String) -> FeedSpec),
            ("udp://", FeedSpec::Udp),
        ] {
            if let Some(addr) = spec.strip_prefix(scheme) {
                if addr
                    .rsplit_once(':')
                    .is_none_or(|(_, p)| p.parse::<u16>().is_err())
                {
                    return Err(format!(
                        "--landmarks-from {spec}: expected {scheme}HOST:PORT, e.g. {scheme}127.0.0.1:7000"
                    ));
                }
                return Ok(make(addr.to_string()));
            }
        }
        if spec.contains("://") {
            return Err(format!(
                "--landmarks-from {spec}: expected -, a FIFO path, tcp://HOST:PORT or udp://HOST:PORT"
            ));
        }
        Ok(FeedSpec::Path(spec.into()))
    }
}

/// Rows kept for joining; older ones are dropped (their frames are long gone).
const KEEP_ROWS: usize = 256;

#[derive(Default)]
struct State {
    rows: VecDeque<LandmarkRow>,
    /// The source ended (or failed); no more rows will come.
    closed: bool,
    /// Bad lines, for the summary.
    bad_lines: u64,
    received: u64,
}

/// The receiving end of a landmark feed: a reader thread fills it, the landmark stage asks it.
#[derive(Clone)]
pub struct LandmarkFeed {
    shared: Arc<(Mutex<State>, Condvar)>,
}

/// One line's worth of parsing state (the CSV header, once seen).
#[derive(Default)]
pub struct LineParser {
    csv: Option<CsvLineParser>,
}

impl LineParser {
    /// [`LineParser::line`] on the bytes of a line as they arrive (a trailing `\n` or `\r\n` is
    /// allowed); bytes that are not UTF-8 are an error for this line only.
    pub fn line_bytes(&mut self, line: &[u8]) -> Result<Option<LandmarkRow>, String> {
        match std::str::from_utf8(line) {
            Ok(text) => self.line(text),
            Err(e) => Err(format!(
                "not UTF-8 text (invalid byte at offset {})",
                e.valid_up_to()
            )),
        }
    }

    /// Parses one line: `Ok(None)` for a header or blank line or another face than face 0.
    pub fn line(&mut self, line: &str) -> Result<Option<LandmarkRow>, String> {
        let line = line.trim();
        if line.is_empty() {
            return Ok(None);
        }
        if line.starts_with('{') {
            return parse_json(line);
        }
        if crate::landmarks::formats::looks_like_csv_header(line) {
            self.csv = Some(CsvLineParser::from_header(line)?);
            return Ok(None);
        }
        let Some(p) = &self.csv else {
            return Err("a CSV row before the header line (send the OpenFace header first)".into());
        };
        let (face, row) = p.parse(line)?;
        Ok((face == 0).then_some(row))
    }
}

/// One JSON line as the feed reads it (see the module docs). Every field is lenient, as the feed has
/// always been: a value of another type than expected reads as absent (a `face_id` as 0, a
/// `timestamp` or `confidence` as none, a point as NaN), except `frame`, whose bad values are an
/// error, and `success`, where anything but a boolean or a number (`null` too) reads as false.
#[derive(serde::Deserialize)]
struct JsonRow {
    #[serde(default)]
    face_id: Lenient<i64>,
    #[serde(default)]
    frame: Option<JsonFrame>,
    #[serde(default)]
    timestamp: Lenient<f64>,
    #[serde(default)]
    confidence: Lenient<f64>,
    /// `None` only when absent (a present `null` is [`JsonSuccess::Other`]).
    #[serde(default, deserialize_with = "present")]
    success: Option<JsonSuccess>,
    /// `landmarks`, or else `points`: a present `landmarks` wins even when it is not an array.
    #[serde(default, deserialize_with = "present")]
    landmarks: Option<Lenient<Vec<Lenient<[f64; 2]>>>>,
    #[serde(default, deserialize_with = "present")]
    points: Option<Lenient<Vec<Lenient<[f64; 2]>>>>,
}

/// A value of type `T`, or anything else.
#[derive(serde::Deserialize)]
#[serde(untagged)]
enum Lenient<T> {
    Is(T),
    Other(serde::de::IgnoredAny),
}

impl<T> Default for Lenient<T> {
    fn default() -> Self {
        Lenient::Other(serde::de::IgnoredAny)
    }
}

impl<T> Lenient<T> {
    fn get(self) -> Option<T> {
        match self {
            Lenient::Is(v) => Some(v),
            Lenient::Other(_) => None,
        }
    }
}

/// `frame`: an integer, or any other value (kept for the error message).
#[derive(serde::Deserialize)]
#[serde(untagged)]
enum JsonFrame {
    Index(u64),
    Other(serde_json::Value),
}

#[derive(serde::Deserialize)]
#[serde(untagged)]
enum JsonSuccess {
    Bool(bool),
    Number(f64),
    Other(serde::de::IgnoredAny),
}

/// A field that is there, even as `null` (serde's `Option` would read `null` as absent).
fn present<'de, D, T>(d: D) -> Result<Option<T>, D::Error>
where
    D: serde::Deserializer<'de>,
    T: serde::Deserialize<'de>,
{
    T::deserialize(d).map(Some)
}

fn parse_json(line: &str) -> Result<Option<LandmarkRow>, String> {
    let row: JsonRow = serde_json::from_str(line)
        .map_err(|e| format!("JSON: {}", crate::container::json_error(&e)))?;
    if row.face_id.get().unwrap_or(0) != 0 {
        return Ok(None);
    }
    let frame = match row.frame {
        None => None,
        Some(JsonFrame::Index(n)) if n > 0 => Some(n - 1),
        Some(JsonFrame::Index(n)) => {
            return Err(format!("JSON: frame {n}: expected an integer >= 1"))
        }
        Some(JsonFrame::Other(f)) => {
            return Err(format!("JSON: frame {f}: expected an integer >= 1"))
        }
    };
    let timestamp = row.timestamp.get().filter(|t| t.is_finite());
    if frame.is_none() && timestamp.is_none() {
        return Err("JSON: a row needs \"frame\" (1-based) or \"timestamp\" (seconds)".into());
    }
    let success = match row.success {
        None => true,
        Some(JsonSuccess::Bool(b)) => b,
        Some(JsonSuccess::Number(s)) => s != 0.0,
        Some(JsonSuccess::Other(_)) => false,
    };
    let pts = row
        .landmarks
        .or(row.points)
        .and_then(Lenient::get)
        .ok_or("JSON: no \"landmarks\" array of [x, y] pairs")?;
    let count = pts.len();
    // null or a non-number is NaN: the row is then classified Invalid, not refused.
    let points: Vec<crate::Point> = pts
        .into_iter()
        .map(|p| p.get().unwrap_or([f64::NAN, f64::NAN]))
        .collect();
    let points = crate::landmarks::to_paper66(&points)
        .ok_or_else(|| format!("JSON: {count} points, expected 68 or 66"))?;
    Ok(Some(LandmarkRow {
        frame: frame.unwrap_or(u64::MAX),
        timestamp,
        confidence: row.confidence.get(),
        success,
        points,
    }))
}

impl LandmarkFeed {
    /// Starts the reader thread for `spec`. Opening a FIFO blocks until a writer opens it, so that
    /// happens on the thread too; a TCP listener is bound here, so a bad address fails at once.
    pub fn open(spec: &FeedSpec) -> Result<LandmarkFeed, String> {
        let feed = LandmarkFeed {
            shared: Arc::new((Mutex::new(State::default()), Condvar::new())),
        };
        let f = feed.clone();
        match spec.clone() {
            FeedSpec::Stdin => spawn(move || {
                f.read_lines(std::io::stdin().lock());
            }),
            FeedSpec::Path(p) => spawn(move || match std::fs::File::open(&p) {
                Ok(file) => f.read_lines(std::io::BufReader::new(file)),
                Err(e) => {
                    tracing::error!("landmarks {}: {e}", p.display());
                }
            }),
            FeedSpec::Tcp(addr) => {
                let listener = std::net::TcpListener::bind(&addr)
                    .map_err(|e| format!("--landmarks-from tcp://{addr}: {e}"))?;
                spawn(move || {
                    // One writer at a time; a new connection may follow a closed one.
                    for conn in listener.incoming() {
                        match conn {
                            Ok(c) => {
                                tracing::info!("landmarks: connection from {:?}", c.peer_addr());
                                f.read_lines_keep_open(std::io::BufReader::new(c));
                                tracing::warn!("landmarks: the TCP writer closed its connection");
                            }
                            Err(e) => tracing::warn!("landmarks tcp://{addr}: {e}"),
                        }
                    }
                })
            }
            FeedSpec::Udp(addr) => {
                let socket = std::net::UdpSocket::bind(&addr)
                    .map_err(|e| format!("--landmarks-from udp://{addr}: {e}"))?;
                spawn(move || {
                    let mut parser = LineParser::default();
                    let mut buf = vec![0u8; 65536];
                    loop {
                        match socket.recv(&mut buf) {
                            Ok(n) => {
                                for line in buf[..n].split(|&b| b == b'\n') {
                                    f.take_line(&mut parser, line);
                                }
                            }
                            Err(e) => {
                                tracing::error!("landmarks udp://{addr}: {e}");
                                break;
                            }
                        }
                    }
                    f.close();
                })
            }
        }
        Ok(feed)
    }

    /// A feed filled by the caller (tests, or a caller with its own transport).
    pub fn manual() -> LandmarkFeed {
        LandmarkFeed {
            shared: Arc::new((Mutex::new(State::default()), Condvar::new())),
        }
    }

    fn read_lines(&self, reader: impl BufRead) {
        self.read_lines_keep_open(reader);
        tracing::warn!("landmarks: the source ended; frames from now on have no landmarks");
        self.close();
    }

    /// Reads lines as bytes, so that a line that is not UTF-8 is one bad line, not the end of the
    /// source.
    fn read_lines_keep_open(&self, mut reader: impl BufRead) {
        let mut parser = LineParser::default();
        let mut line = Vec::new();
        loop {
            line.clear();
            match reader.read_until(b'\n', &mut line) {
                Ok(0) => break,
                Ok(_) => self.take_line(&mut parser, &line),
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => {
                    tracing::warn!("landmarks: {e}");
                    break;
                }
            }
        }
    }

    fn take_line(&self, parser: &mut LineParser, line: &[u8]) {
        match parser.line_bytes(line) {
            Ok(Some(row)) => self.push(row),
            Ok(None) => {}
            Err(e) => {
                let (lock, _) = &*self.shared;
                let mut st = lock.lock().unwrap_or_else(|p| p.into_inner());
                st.bad_lines += 1;
                if st.bad_lines <= 3 {
                    tracing::warn!("landmarks: line ignored: {e}");
                }
            }
        }
    }

    /// Adds a row (from the reader thread).
    pub fn push(&self, row: LandmarkRow) {
        let (lock, cv) = &*self.shared;
        let mut st = lock.lock().unwrap_or_else(|p| p.into_inner());
        if st.rows.len() >= KEEP_ROWS {
            st.rows.pop_front();
        }
        st.rows.push_back(row);
        st.received += 1;
        cv.notify_all();
    }

    /// No more rows will come.
    pub fn close(&self) {
        let (lock, cv) = &*self.shared;
        lock.lock().unwrap_or_else(|p| p.into_inner()).closed = true;
        cv.notify_all();
    }

    /// (rows received, bad lines, closed).
    pub fn counts(&self) -> (u64, u64, bool) {
        let (lock, _) = &*self.shared;
        let st = lock.lock().unwrap_or_else(|p| p.into_inner());
        (st.received, st.bad_lines, st.closed)
    }

    /// The landmarks of frame `frame` (0-based, per loop) at time `t` (seconds from the first frame)
    /// with frames `interval` seconds apart, waiting at most `wait` for them.
    pub fn get(
        &self,
        frame: u64,
        t: f64,
        interval: f64,
        wait: Duration,
        min_confidence: f64,
    ) -> FrameLandmarks {
        // A wait past what an Instant can hold waits as long as one can (adding it would panic).
        let now = Instant::now();
        let deadline = now
            .checked_add(wait)
            .unwrap_or_else(|| now + Duration::from_secs(86_400 * 365));
        let (lock, cv) = &*self.shared;
        let mut st = lock.lock().unwrap_or_else(|p| p.into_inner());
        loop {
            if let Some(row) = find(&st.rows, frame, t, interval) {
                return row.classify(min_confidence);
            }
            // A row for a later frame means this one's will not come.
            let passed = st.rows.back().is_some_and(|r| {
                (r.frame != u64::MAX && r.frame > frame && r.frame < frame + 1_000_000)
                    || r.timestamp.is_some_and(|rt| rt > t + interval)
            });
            let now = Instant::now();
            if passed || st.closed || now >= deadline {
                return FrameLandmarks::Missing;
            }
            st = cv
                .wait_timeout(st, deadline - now)
                .map(|(g, _)| g)
                .unwrap_or_else(|p| p.into_inner().0);
        }
    }
}

fn spawn(f: impl FnOnce() + Send + 'static) {
    let _ = std::thread::Builder::new()
        .name("landmark-feed".into())
        .spawn(f);
}

fn find(rows: &VecDeque<LandmarkRow>, frame: u64, t: f64, interval: f64) -> Option<&LandmarkRow> {
    rows.iter().rev().find(|r| {
        if r.frame != u64::MAX {
            r.frame == frame
        } else {
            r.timestamp
                .is_some_and(|rt| (rt - t).abs() <= interval / 2.0)
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn face(dx: f64) -> Vec<[f64; 2]> {
        (0..68)
            .map(|i| [100.0 + dx + i as f64, 50.0 + (i % 7) as f64])
            .collect()
    }

    fn json_row(frame: Option<u64>, t: Option<f64>, dx: f64) -> String {
        let mut o = serde_json::json!({ "landmarks": face(dx), "confidence": 0.9 });
        if let Some(f) = frame {
            o["frame"] = f.into();
        }
        if let Some(t) = t {
            o["timestamp"] = t.into();
        }
        o.to_string()
    }

    #[test]
    fn spec_parsing_accepts_the_documented_forms_and_refuses_others() {
        assert_eq!(FeedSpec::parse("-").unwrap(), FeedSpec::Stdin);
        assert_eq!(
            FeedSpec::parse("tcp://127.0.0.1:7000").unwrap(),
            FeedSpec::Tcp("127.0.0.1:7000".into())
        );
        assert_eq!(
            FeedSpec::parse("udp://localhost:9").unwrap(),
            FeedSpec::Udp("localhost:9".into())
        );
        assert!(FeedSpec::parse("tcp://nohost").is_err());
        assert!(FeedSpec::parse("http://x:1").is_err());
        assert_eq!(
            FeedSpec::parse("/tmp/lm.fifo").unwrap(),
            FeedSpec::Path("/tmp/lm.fifo".into())
        );
    }

    /// The row type keeps the forms the feed has always taken: values of another type read as
    /// absent (or NaN points), `success` absent is true and `null` false, a present `landmarks` wins
    /// over `points`, and a bad `frame` is an error quoting it.
    #[test]
    fn json_lines_are_lenient_as_documented() {
        let pts = serde_json::to_string(&face(0.0)).unwrap();
        let row =
            |extra: &str| LineParser::default().line(&format!("{{{extra}\"points\": {pts}}}"));
        let r = row("\"frame\": 3, \"face_id\": \"x\", \"confidence\": \"high\", ")
            .unwrap()
            .unwrap();
        assert_eq!(
            (r.frame, r.confidence, r.success, r.timestamp),
            (2, None, true, None)
        );
        assert_eq!(row("\"frame\": 3, \"face_id\": 2, ").unwrap(), None);
        for (success, want) in [
            ("null", false),
            ("\"yes\"", false),
            ("0.0", false),
            ("2", true),
            ("true", true),
        ] {
            let r = row(&format!("\"frame\": 1, \"success\": {success}, "))
                .unwrap()
                .unwrap();
            assert_eq!(r.success, want, "{success}");
        }
        let r = row("\"frame\": null, \"timestamp\": 0.5, ")
            .unwrap()
            .unwrap();
        assert_eq!((r.frame, r.timestamp), (u64::MAX, Some(0.5)));
        for (frame, want) in [
            ("1.5", "JSON: frame 1.5: expected an integer >= 1"),
            ("-1", "JSON: frame -1: expected"),
            ("\"2\"", "JSON: frame \"2\": expected"),
            ("0", "JSON: frame 0: expected"),
        ] {
            let m = row(&format!("\"frame\": {frame}, ")).unwrap_err();
            assert!(m.starts_with(want), "{frame}: {m}");
        }
        let m = row("\"timestamp\": \"x\", ").unwrap_err();
        assert!(m.contains("needs \"frame\""), "{m}");
        let m = row("\"frame\": 1, \"landmarks\": null, ").unwrap_err();
        assert_eq!(m, "JSON: no \"landmarks\" array of [x, y] pairs");
        let mut odd = face(0.0);
        let line = |o: &Vec<[f64; 2]>, bad: &str| {
            let mut v = serde_json::to_value(o).unwrap();
            v[5] = serde_json::from_str(bad).unwrap();
            LineParser::default()
                .line(&format!("{{\"frame\": 1, \"landmarks\": {v}}}"))
                .unwrap()
                .unwrap()
        };
        for bad in ["null", "[1, \"x\"]", "[1, 2, 3]", "\"p\""] {
            assert!(line(&odd, bad).points[5][0].is_nan(), "{bad}");
        }
        odd.pop();
        let m = LineParser::default()
            .line(&serde_json::json!({ "frame": 1, "landmarks": odd }).to_string())
            .unwrap_err();
        assert_eq!(m, "JSON: 67 points, expected 68 or 66");
        let m = LineParser::default().line("{\"frame\": 1,").unwrap_err();
        assert!(m.starts_with("JSON: EOF while parsing"), "{m}");
    }

    #[test]
    fn json_and_csv_lines_give_the_same_row() {
        let mut p = LineParser::default();
        let j = p.line(&json_row(Some(3), Some(0.1), 0.0)).unwrap().unwrap();
        assert_eq!(j.frame, 2);
        assert_eq!(j.points.len(), 66);
        let pts = face(0.0);
        let header = format!(
            "frame, face_id, timestamp, confidence, success, {}, {}",
            (0..68)
                .map(|i| format!("x_{i}"))
                .collect::<Vec<_>>()
                .join(", "),
            (0..68)
                .map(|i| format!("y_{i}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
        let data = format!(
            "3, 0, 0.1, 0.9, 1, {}, {}",
            pts.iter()
                .map(|p| p[0].to_string())
                .collect::<Vec<_>>()
                .join(", "),
            pts.iter()
                .map(|p| p[1].to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
        assert!(
            p.line(&data).is_err(),
            "a CSV row before its header is refused"
        );
        assert_eq!(p.line(&header).unwrap(), None);
        let c = p.line(&data).unwrap().unwrap();
        assert_eq!(c, j);
        // Another face's row is not this face's.
        assert_eq!(p.line(&data.replacen("3, 0,", "3, 1,", 1)).unwrap(), None);
        assert!(p.line("{\"frame\": 0, \"landmarks\": []}").is_err());
        assert!(p.line("{\"landmarks\": []}").is_err());
    }

    #[test]
    fn rows_join_by_frame_or_timestamp_and_a_late_row_does_not_stall() {
        let feed = LandmarkFeed::manual();
        let mut p = LineParser::default();
        feed.push(p.line(&json_row(Some(1), None, 0.0)).unwrap().unwrap());
        feed.push(p.line(&json_row(None, Some(0.1), 5.0)).unwrap().unwrap());
        let dt = 1.0 / 30.0;
        let w = Duration::from_millis(0);
        let FrameLandmarks::Good(a) = feed.get(0, 0.0, dt, w, 0.5) else {
            panic!("frame 1 by number")
        };
        assert_eq!(a[0], [100.0, 50.0]);
        // 0.1 s is frame 3 (0-based) at 30 fps, within half a frame.
        let FrameLandmarks::Good(b) = feed.get(3, 0.1, dt, w, 0.5) else {
            panic!("frame 4 by timestamp")
        };
        assert_eq!(b[0], [105.0, 50.0]);
        // Frame 2 has no row: with a 50 ms budget the call returns Missing within about that time.
        let t0 = Instant::now();
        assert_eq!(
            feed.get(1, dt, dt, Duration::from_millis(50), 0.5),
            FrameLandmarks::Missing
        );
        assert!(t0.elapsed() < Duration::from_millis(500));
        // A row pushed while the stage waits is taken at once.
        let f2 = feed.clone();
        let row = p.line(&json_row(Some(10), None, 1.0)).unwrap().unwrap();
        let h = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(20));
            f2.push(row);
        });
        let t0 = Instant::now();
        assert!(matches!(
            feed.get(9, 0.3, dt, Duration::from_secs(5), 0.5),
            FrameLandmarks::Good(_)
        ));
        assert!(t0.elapsed() < Duration::from_secs(2));
        h.join().unwrap();
        // Low confidence and a closed source.
        assert!(matches!(
            feed.get(0, 0.0, dt, w, 0.95),
            FrameLandmarks::LowConfidence(_)
        ));
        feed.close();
        let t0 = Instant::now();
        assert_eq!(
            feed.get(20, 0.7, dt, Duration::from_secs(5), 0.5),
            FrameLandmarks::Missing
        );
        // A wait too long for an Instant is no panic (it used to overflow `now + wait`).
        assert_eq!(
            feed.get(21, 0.7, dt, Duration::MAX, 0.5),
            FrameLandmarks::Missing
        );
        assert!(
            t0.elapsed() < Duration::from_secs(1),
            "a closed feed does not wait"
        );
    }

    /// A line that is not UTF-8 used to end the source (`BufRead::lines` fails on it), leaving
    /// every later frame without landmarks.
    #[test]
    fn a_line_that_is_not_utf8_is_one_bad_line_not_the_end_of_the_source() {
        let feed = LandmarkFeed::manual();
        let mut input = json_row(Some(1), None, 0.0).into_bytes();
        input.extend_from_slice(b"\n{\"frame\": 2, \xff\xfe}\r\n");
        input.extend_from_slice(json_row(Some(3), None, 1.0).as_bytes());
        feed.read_lines_keep_open(std::io::Cursor::new(input));
        assert_eq!(feed.counts(), (2, 1, false));
        let w = Duration::from_millis(0);
        assert!(matches!(
            feed.get(2, 0.0, 0.033, w, 0.5),
            FrameLandmarks::Good(_)
        ));
        let mut p = LineParser::default();
        assert_eq!(
            p.line_bytes(b"ab\xc3").unwrap_err(),
            "not UTF-8 text (invalid byte at offset 2)"
        );
    }

    #[test]
    fn a_tcp_writer_feeds_rows() {
        use std::io::Write;
        let port = {
            let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
            l.local_addr().unwrap().port()
        };
        let spec = FeedSpec::parse(&format!("tcp://127.0.0.1:{port}")).unwrap();
        let feed = LandmarkFeed::open(&spec).unwrap();
        let mut c = std::net::TcpStream::connect(("127.0.0.1", port)).unwrap();
        writeln!(c, "{}", json_row(Some(1), None, 0.0)).unwrap();
        writeln!(c, "not a row").unwrap();
        c.flush().unwrap();
        assert!(matches!(
            feed.get(0, 0.0, 0.033, Duration::from_secs(5), 0.5),
            FrameLandmarks::Good(_)
        ));
        drop(c);
    }
}
