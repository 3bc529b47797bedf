//! One browser connection: what it has been sent, and the frames that
//! bring it up to date.
//!
//! Coalescing: a connection is never sent one message per fit. Every
//! [`FRAME_INTERVAL`] its ticker looks at the [`Model`] once and, if
//! anything changed, builds one frame with the rows of every curve changed
//! since the last frame (each once, however often it changed), new events,
//! the latest curve in full when it changed (at most every
//! [`LATEST_INTERVAL`]) and, at most once a second, the fitters' status.
//! So a browser gets at most 20 frames a second whatever the curve rate
//! (fewer when more than ten are connected: [`FRAME_BUDGET_PER_S`]),
//! and the latest curve's plot at most 5 times a second: it was half of
//! every frame's bytes at 500 curves/s, and nobody reads a curve plot
//! that changes 20 times a second (the map and the history take every
//! curve's row in every frame).
//!
//! Lockstep: every connection's ticks fall on the same instants (multiples
//! of [`FRAME_INTERVAL`] from the server's start, numbered), and what goes
//! in a frame depends only on the tick's number, the model and what the
//! connection was sent. So connections that are up to date get the same
//! frame, built and serialised once per tick ([`SharedFrames`]) and sent
//! to each as the same bytes; and the view's thread wakes once per tick
//! for all of them, not once per connection at scattered instants.
//!
//! Back pressure: frames go to the socket writer through a queue of
//! [`QUEUE_FRAMES`], and the page acknowledges each frame it has applied
//! (a text message `ack`). When the queue is full, or [`MAX_UNACKED`]
//! frames are unacknowledged (kernel buffers would otherwise hide a
//! stalled page for megabytes), the ticker builds nothing: the next frame
//! simply carries more rows. When that lasts for the stall timeout the
//! connection is closed and counted in `viewers_dropped`. The fitter never
//! waits for a browser: the feed only writes the model.

use super::model::Model;
use axum::extract::ws::Utf8Bytes;
use serde_json::{json, Value};
use std::time::Duration;

/// Time between two frames: 20 frames per second at most.
pub const FRAME_INTERVAL: Duration = Duration::from_millis(50);
/// Frames a second sent to all browsers together, at most. Up to 10
/// browsers each get a frame every [`FRAME_INTERVAL`]; with more, each
/// gets one every [`frame_stride`] ticks (20 browsers: 10 frames a second,
/// 32, the default most: 5), the frames then carrying more rows each. A
/// frame costs the serving a socket write, an acknowledgement read and a
/// wakeup per browser whatever it carries (with 20 browsers at 500
/// curves/s about 50 µs of the view's thread per frame, BENCHMARKS §15),
/// so this keeps the serving's cost from growing with the browsers past
/// ten: the fitter's cores are not the browsers'.
pub const FRAME_BUDGET_PER_S: u64 = 200;
/// Frames queued for one connection's socket writer.
pub const QUEUE_FRAMES: usize = 2;
/// Frames sent but not yet acknowledged by the page, at most.
pub const MAX_UNACKED: u32 = 8;
/// Curve rows in one frame at most; more follow in the next frames.
/// 2,048 × 20 frames/s is ten times the fastest curve rate measured (and
/// 2,048 × 5 frames/s, 32 browsers sharing [`FRAME_BUDGET_PER_S`], still
/// two and a half times), and
/// bounds one frame's work in the page (~40 ms): with 8,192 a page that
/// fell behind got ever bigger frames, each a long task of its own, and
/// fell further behind (a 256 × 256 map at 2,000 curves/s: frame p95
/// 83 ms).
pub const MAX_ROWS_PER_FRAME: usize = 2048;
/// Fitter status sent at most this often: once a second, in ticks of
/// [`FRAME_INTERVAL`].
pub const STATUS_TICKS: u64 = 20;
/// The latest curve's detail sent at most every this many ticks of
/// [`FRAME_INTERVAL`]: 5 times a second.
pub const LATEST_TICKS: u64 = 4;
/// [`LATEST_TICKS`] as a time.
pub const LATEST_INTERVAL: Duration = FRAME_INTERVAL.saturating_mul(LATEST_TICKS as u32);

/// What one connection has been sent.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct ConnState {
    /// Change-log version its rows reach.
    cursor: u64,
    /// A snapshot in progress: next curve number to send, and the version
    /// the change log continues from after it.
    snapshot: Option<(u64, u64)>,
    latest_version: u64,
    event_version: u64,
    maps_sent: usize,
    /// First tick at which the status, and the latest curve, may go again.
    status_tick: u64,
    latest_tick: u64,
    hello_sent: bool,
}

/// Ticks of [`FRAME_INTERVAL`] between two frames of one browser while
/// `browsers` are connected: as few as keep all of them within
/// [`FRAME_BUDGET_PER_S`], and at most [`STATUS_TICKS`] (a frame a second
/// at least, which tells the page the view is alive).
///
/// ```
/// use afmfit::view::conn::frame_stride;
/// assert_eq!(frame_stride(1), 1); // 20 frames/s
/// assert_eq!(frame_stride(10), 1);
/// assert_eq!(frame_stride(11), 2); // 10 frames/s
/// assert_eq!(frame_stride(20), 2);
/// assert_eq!(frame_stride(32), 4); // 5 frames/s
/// assert_eq!(frame_stride(100_000), 20); // 1 frame/s
/// ```
pub fn frame_stride(browsers: usize) -> u64 {
    let per_tick = FRAME_BUDGET_PER_S.saturating_mul(FRAME_INTERVAL.as_millis() as u64) / 1000;
    let browsers = u64::try_from(browsers).unwrap_or(u64::MAX);
    browsers.div_ceil(per_tick.max(1)).clamp(1, STATUS_TICKS)
}

/// Frames a second one browser gets at most at `stride` ([`frame_stride`]).
///
/// ```
/// assert_eq!(afmfit::view::conn::frames_per_s(2), 10.0);
/// ```
pub fn frames_per_s(stride: u64) -> f64 {
    1.0 / (FRAME_INTERVAL.as_secs_f64() * stride.max(1) as f64)
}

/// The first multiple of `every` after `tick`: the next tick on which
/// every connection's status (or latest curve) falls due together.
fn next_multiple(tick: u64, every: u64) -> u64 {
    (tick / every + 1) * every
}

/// What the model was when a frame was built: with the tick and the
/// connection's state before, it decides the frame.
#[derive(Debug, Clone, PartialEq, Eq)]
struct Stamp {
    tick: u64,
    version: u64,
    latest_version: u64,
    event_version: u64,
    maps: usize,
}

/// The frames built in the current tick, with the connection state each
/// was built from and left behind: a connection in the same state gets the
/// same frame's text (shared bytes) instead of building its own.
#[derive(Debug, Default)]
pub struct SharedFrames {
    built: Vec<(Stamp, ConnState, ConnState, Option<Utf8Bytes>)>,
}

/// A frame to send: its text, and whether another connection's frame of
/// the same tick was reused for it (the view's `frames_shared` counter).
#[derive(Debug)]
pub struct Outgoing {
    /// The frame as sent.
    pub text: Utf8Bytes,
    /// Built for another connection in the same tick and state.
    pub shared: bool,
}

impl ConnState {
    /// A new connection: its first frame starts a snapshot of everything
    /// held.
    pub fn new() -> Self {
        ConnState::default()
    }

    /// The frame for tick number `tick` (ticks are [`FRAME_INTERVAL`]
    /// apart, numbered alike for every connection), or `None` when nothing
    /// changed since the last one. A connection in the state another was
    /// in this tick gets that one's frame from `shared` (the same bytes)
    /// and is left in the same state.
    pub fn next_frame(
        &mut self,
        m: &Model,
        tick: u64,
        shared: &mut SharedFrames,
    ) -> Option<Outgoing> {
        let stamp = Stamp {
            tick,
            version: m.version(),
            latest_version: m.latest().1,
            event_version: m.event_version(),
            maps: m.maps().len(),
        };
        // Only this tick's frames are kept; a snapshot's frames are the
        // connection's own (the first frame says hello, and a snapshot's
        // rows start where that connection's last frame stopped).
        shared.built.retain(|(s, ..)| s.tick == tick);
        if let Some((_, _, after, text)) = shared
            .built
            .iter()
            .find(|(s, before, ..)| *s == stamp && before == self)
        {
            *self = after.clone();
            return text.clone().map(|text| Outgoing { text, shared: true });
        }
        let before = self.clone();
        let text = self.frame(m, tick).map(|f| Utf8Bytes::from(f.to_json()));
        if before.hello_sent && before.snapshot.is_none() && self.snapshot.is_none() {
            shared
                .built
                .push((stamp, before, self.clone(), text.clone()));
        }
        text.map(|text| Outgoing {
            text,
            shared: false,
        })
    }

    /// The next frame, or `None` when nothing changed since the last one,
    /// at tick number `tick`.
    fn frame(&mut self, m: &Model, tick: u64) -> Option<Frame> {
        let mut frame = serde_json::Map::new();
        if !self.hello_sent {
            self.hello_sent = true;
            self.snapshot = Some((0, m.version()));
            frame.insert("session".into(), json!(m.session));
            frame.insert("mode".into(), json!(m.mode));
            frame.insert("reset".into(), json!(true));
        }
        // Rows: the snapshot first, then the change log.
        let mut rows = Vec::new();
        if let Some((next, _)) = self.snapshot {
            let first = m.first_no().unwrap_or(0);
            let mut no = next.max(first);
            let version_then = m.version();
            while rows.len() < MAX_ROWS_PER_FRAME {
                let Some(rec) = m.curve(no) else { break };
                rows.push(m.row_json(rec));
                no += 1;
            }
            if m.curve(no).is_none() {
                // Done: changes made while the snapshot was sent (after
                // its start) follow from the change log.
                let from = self.snapshot.map_or(0, |s| s.1);
                self.snapshot = None;
                self.cursor = from.min(version_then);
            } else {
                self.snapshot = Some((no, self.snapshot.map_or(0, |s| s.1)));
            }
        } else {
            match m.changed_since(self.cursor, MAX_ROWS_PER_FRAME) {
                Some((nos, reached)) => {
                    rows.extend(
                        nos.iter()
                            .filter_map(|&n| m.curve(n))
                            .map(|r| m.row_json(r)),
                    );
                    self.cursor = reached;
                }
                None => {
                    // Fell behind the change log: start a snapshot.
                    self.snapshot = Some((0, m.version()));
                    frame.insert("reset".into(), json!(true));
                }
            }
        }
        if m.maps().len() != self.maps_sent || frame.contains_key("session") {
            self.maps_sent = m.maps().len();
            frame.insert("maps".into(), json!(m.maps()));
        }

        let (_, lv) = m.latest();
        let mut latest = None;
        if lv != self.latest_version && tick >= self.latest_tick {
            self.latest_version = lv;
            self.latest_tick = next_multiple(tick, LATEST_TICKS);
            latest = m.latest_json();
        }
        if m.event_version() != self.event_version {
            let evs: Vec<&crate::wire::EventMsg> =
                m.events_since(self.event_version).map(|(_, e)| e).collect();
            self.event_version = m.event_version();
            frame.insert("events".into(), json!(evs));
        }
        // Fitters, counters and progress: once a second (small; it also
        // tells the page the view is alive when nothing else moves).
        if tick >= self.status_tick {
            self.status_tick = next_multiple(tick, STATUS_TICKS);
            frame.insert("fitters".into(), json!(m.fitters()));
            frame.insert("stats".into(), json!(m.stats));
            frame.insert("feed_error".into(), json!(m.feed_error));
            frame.insert("progress".into(), json!(m.progress));
            frame.insert("pipeline".into(), json!(m.pipeline));
        }
        if frame.is_empty() && latest.is_none() && rows.is_empty() {
            return None;
        }
        frame.insert("version".into(), json!(m.version()));
        Some(Frame {
            body: Value::Object(frame),
            rows,
            latest,
        })
    }
}

/// One frame for one browser: its own part, and the rows and the latest
/// curve's detail as JSON text shared by every connection (built once per
/// change in the [`Model`], not per connection).
#[derive(Debug)]
pub struct Frame {
    body: Value,
    rows: Vec<std::sync::Arc<str>>,
    latest: Option<std::sync::Arc<str>>,
}

impl Frame {
    /// The frame as the JSON text sent: `body` with `"rows"` and
    /// `"latest"` added.
    pub fn to_json(&self) -> String {
        let mut s = self.body.to_string();
        // `body` is an object with at least `version`: its closing brace is
        // replaced by more members.
        s.pop();
        if !self.rows.is_empty() {
            let len: usize = self.rows.iter().map(|r| r.len() + 1).sum();
            s.reserve(len + 10);
            s.push_str(",\"rows\":[");
            for (i, r) in self.rows.iter().enumerate() {
                if i > 0 {
                    s.push(',');
                }
                s.push_str(r);
            }
            s.push(']');
        }
        if let Some(l) = &self.latest {
            s.reserve(l.len() + 12);
            s.push_str(",\"latest\":");
            s.push_str(l);
        }
        s.push('}');
        s
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::fit::FitRow;
    use crate::view::model::{Limits, Mode};
    use crate::wire::{FitMsg, Stage};

    fn add(m: &mut Model, curve: &str) {
        m.add_fit(FitMsg {
            schema_version: 1,
            fitter: "f".into(),
            instrument: "i".into(),
            curve_id: curve.into(),
            curve_index: 0,
            source: None,
            grid_index: None,
            position_m: None,
            stage: Stage::Final,
            seq: 0,
            received_ns: 0,
            fitted_ns: 0,
            result: FitRow {
                model: "kvm".into(),
                status: "ok".into(),
                ..FitRow::default()
            },
        });
    }

    fn rows(f: &Value) -> usize {
        f.get("rows").and_then(Value::as_array).map_or(0, Vec::len)
    }

    /// The frame as the page parses it.
    /// (Each call at the tick the latest curve is due again.)
    fn frame(c: &mut ConnState, m: &Model) -> Option<Value> {
        let tick = c.latest_tick;
        c.frame(m, tick)
            .map(|f| serde_json::from_str(&f.to_json()).unwrap())
    }

    #[test]
    fn the_latest_curve_goes_at_most_every_latest_interval_and_its_last_change_always() {
        let mut m = Model::new("s".into(), Mode::Files { paths: vec![] }, Limits::default());
        add(&mut m, "a");
        let mut c = ConnState::new();
        let mut sent = Vec::new();
        // A new curve before every frame (20 frames a second): the rows go
        // in every frame, the latest curve in every fourth.
        for i in 0..12 {
            add(&mut m, &format!("c{i}"));
            let f: Value = serde_json::from_str(&c.frame(&m, i).unwrap().to_json()).unwrap();
            assert!(rows(&f) >= 1, "frame {i} without its row");
            if let Some(l) = f.get("latest") {
                sent.push(l["curve_id"].as_str().unwrap().to_string());
            }
        }
        assert_eq!(
            sent,
            ["c0", "c4", "c8"],
            "the first frame's, then every 200 ms"
        );
        // Nothing new: the last change still arrives, within the interval.
        let mut last = None;
        for tick in 12..16 {
            if let Some(f) = c.frame(&m, tick) {
                let f: Value = serde_json::from_str(&f.to_json()).unwrap();
                if let Some(l) = f.get("latest") {
                    last = Some(l["curve_id"].as_str().unwrap().to_string());
                }
            }
        }
        assert_eq!(last.as_deref(), Some("c11"));
    }

    #[test]
    fn snapshot_then_coalesced_changes_then_nothing() {
        let mut m = Model::new("s".into(), Mode::Files { paths: vec![] }, Limits::default());
        for i in 0..10 {
            add(&mut m, &format!("c{i}"));
        }
        let mut c = ConnState::new();
        let f = frame(&mut c, &m).unwrap();
        assert_eq!(rows(&f), 10);
        assert!(f.get("latest").is_some() && f.get("session").is_some());
        // The same curve changed three times: one row.
        for _ in 0..3 {
            add(&mut m, "c3");
        }
        add(&mut m, "new");
        let f = frame(&mut c, &m).unwrap();
        assert_eq!(rows(&f), 2, "{f}");
        let f = frame(&mut c, &m);
        assert!(f.is_none() || rows(f.as_ref().unwrap()) == 0);
        add(&mut m, "c3");
        add(&mut m, "c3");
        let f = frame(&mut c, &m).unwrap();
        assert_eq!(rows(&f), 1);
    }

    #[test]
    fn every_connection_gets_the_latest_detail_built_once() {
        let mut m = Model::new("s".into(), Mode::Files { paths: vec![] }, Limits::default());
        add(&mut m, "a");
        add(&mut m, "b");
        let (mut c1, mut c2) = (ConnState::new(), ConnState::new());
        let (f1, f2) = (frame(&mut c1, &m).unwrap(), frame(&mut c2, &m).unwrap());
        let (latest, _) = m.latest();
        let detail = m.detail(latest.unwrap()).unwrap();
        assert_eq!(f1["latest"], detail);
        assert_eq!(f2["latest"], detail);
        assert_eq!(f1["latest"]["curve_id"], "b");
        // Shared: the second connection got the same text, not a new one.
        let t1 = m.latest_json().unwrap();
        let t2 = m.latest_json().unwrap();
        assert!(std::sync::Arc::ptr_eq(&t1, &t2));
        // A new latest curve: rebuilt, and sent once more to each.
        add(&mut m, "c");
        let f1 = frame(&mut c1, &m).unwrap();
        assert_eq!(f1["latest"]["curve_id"], "c");
        assert!(!std::sync::Arc::ptr_eq(&t1, &m.latest_json().unwrap()));
        let f1 = frame(&mut c1, &m);
        assert!(f1.is_none_or(|f| f.get("latest").is_none()));
    }

    #[test]
    fn a_row_is_built_once_per_change_and_rebuilt_after_one() {
        let mut m = Model::new("s".into(), Mode::Files { paths: vec![] }, Limits::default());
        add(&mut m, "a");
        let (mut c1, mut c2) = (ConnState::new(), ConnState::new());
        let (f1, f2) = (c1.frame(&m, 0).unwrap(), c2.frame(&m, 0).unwrap());
        assert!(
            std::sync::Arc::ptr_eq(&f1.rows[0], &f2.rows[0]),
            "shared, not rebuilt"
        );
        let rec = m.curve(0).unwrap();
        assert_eq!(*f1.rows[0], m.row(rec).to_string());
        // A new fit of the same curve: the next frame's row is the new one.
        let mut fit = FitMsg {
            schema_version: 1,
            fitter: "f".into(),
            instrument: "i".into(),
            curve_id: "a".into(),
            curve_index: 0,
            source: None,
            grid_index: Some([3, 4]),
            position_m: None,
            stage: Stage::Final,
            seq: 1,
            received_ns: 0,
            fitted_ns: 0,
            result: FitRow {
                model: "hertz_para".into(),
                status: "ok".into(),
                ..FitRow::default()
            },
        };
        fit.result.E_Pa = Some(1234.5);
        m.add_fit(fit);
        let f1b = c1.frame(&m, 1).unwrap();
        assert!(!std::sync::Arc::ptr_eq(&f1.rows[0], &f1b.rows[0]));
        let v: Value = serde_json::from_str(&f1b.to_json()).unwrap();
        assert_eq!(v["rows"][0]["fits"]["hertz_para"]["E_Pa"], 1234.5);
        assert_eq!(v["rows"][0]["grid"], serde_json::json!([3, 4]));
        assert_eq!(*f1b.rows[0], m.row(m.curve(0).unwrap()).to_string());
    }

    #[test]
    fn connections_in_step_share_one_frame_and_one_behind_catches_up() {
        let mut m = Model::new("s".into(), Mode::Files { paths: vec![] }, Limits::default());
        add(&mut m, "a");
        let mut shared = SharedFrames::default();
        let mut conns: Vec<ConnState> = (0..3).map(|_| ConnState::new()).collect();
        // Tick 0: each connection's first frame (its snapshot) is its own.
        for c in &mut conns {
            assert!(!c.next_frame(&m, 0, &mut shared).unwrap().shared);
        }
        // Tick 1: one new curve; the three get the same bytes, built once.
        add(&mut m, "b");
        let out: Vec<Outgoing> = conns
            .iter_mut()
            .map(|c| c.next_frame(&m, 1, &mut shared).unwrap())
            .collect();
        assert_eq!(out.iter().filter(|o| o.shared).count(), 2);
        let texts: Vec<Utf8Bytes> = out.into_iter().map(|o| o.text).collect();
        assert!(texts.iter().all(|t| t.as_ptr() == texts[0].as_ptr()));
        let v: Value = serde_json::from_str(&texts[0]).unwrap();
        assert_eq!(rows(&v), 1);
        assert!(
            v.get("latest").is_none(),
            "the latest curve is due at tick 4"
        );
        // Tick 2: connection 2 is stalled (skips the tick) while "c" arrives.
        add(&mut m, "c");
        for c in &mut conns[..2] {
            let t = c.next_frame(&m, 2, &mut shared).unwrap().text;
            assert_eq!(rows(&serde_json::from_str(&t).unwrap()), 1);
        }
        // Tick 3: "d"; the two in step share a frame with one row, the one
        // behind builds its own with both rows it missed; then all three
        // are in step again.
        add(&mut m, "d");
        let a = conns[0].next_frame(&m, 3, &mut shared).unwrap();
        let b = conns[1].next_frame(&m, 3, &mut shared).unwrap();
        let behind = conns[2].next_frame(&m, 3, &mut shared).unwrap();
        assert_eq!((a.shared, b.shared, behind.shared), (false, true, false));
        let (a, b, behind) = (a.text, b.text, behind.text);
        assert_eq!(a.as_ptr(), b.as_ptr());
        assert_ne!(a.as_ptr(), behind.as_ptr());
        assert_eq!(rows(&serde_json::from_str(&a).unwrap()), 1);
        assert_eq!(rows(&serde_json::from_str(&behind).unwrap()), 2);
        assert_eq!(conns[0], conns[2], "in step again");
        // Tick 4: the latest curve falls due for all three at once.
        let texts: Vec<Utf8Bytes> = conns
            .iter_mut()
            .map(|c| c.next_frame(&m, 4, &mut shared).unwrap().text)
            .collect();
        assert!(texts.iter().all(|t| t.as_ptr() == texts[0].as_ptr()));
        let v: Value = serde_json::from_str(&texts[0]).unwrap();
        assert_eq!((v["latest"]["curve_id"].as_str(), rows(&v)), (Some("d"), 0));
        // Nothing changes until the status falls due, at tick 20 for all.
        for tick in 5..20 {
            for c in &mut conns {
                assert!(c.next_frame(&m, tick, &mut shared).is_none());
            }
        }
        let texts: Vec<Value> = conns
            .iter_mut()
            .map(|c| {
                serde_json::from_str(&c.next_frame(&m, 20, &mut shared).unwrap().text).unwrap()
            })
            .collect();
        assert!(texts
            .iter()
            .all(|t| t.get("stats").is_some() && rows(t) == 0));
    }
}
