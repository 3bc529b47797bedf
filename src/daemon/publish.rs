//! Putting results out: the MCAP log, then zenoh, in order.
//!
//! Every message is logged when it is put out (so the log holds it whatever
//! zenoh does), then handed to the one publisher thread, which owns the
//! zenoh publishers (one per key, congestion control `Block`: no result is
//! dropped on the way) and sends in order. Fitting threads and the intake
//! never wait on zenoh: a slow or stalled subscriber fills the publisher's
//! queue, bounded in bytes (`queues.publish`, TOML `publish_queue_bytes`);
//! past the bound, newest messages are not sent to zenoh and are counted
//! (`publish_dropped`, the policy's counter), and they are still in the
//! log.
//!
//! Order, per instrument: final results leave in the order their curves
//! were completed; approach-stage results in the order their approaches
//! arrived, and never after their own curve's final result (a late one is
//! dropped: the final supersedes it). Whichever fitting thread finishes
//! the next result in order publishes it and any that were waiting on it,
//! so an in-order result costs no extra thread hop.

use super::config::QueuePolicy;
use super::status::{Counter, Status};
use super::work::{Done, FitOut};
use super::{now_ns, Shared};
use crate::fit::Status as FitStatus;
use crate::mcap_log::Bytes;
use crate::wire::{EventMsg, Stage};
use std::collections::{BTreeMap, HashMap, HashSet, VecDeque};
use std::sync::{Arc, Condvar, Mutex};
use zenoh::bytes::Encoding;
use zenoh::qos::CongestionControl;
use zenoh::Wait;

/// zenoh publishers kept declared at once (one per key).
const MAX_PUBLISHERS: usize = 4096;

/// Finals remembered to drop late approach-stage results.
const FINALS_REMEMBERED: usize = 4096;

#[derive(Default)]
struct Order {
    next: u64,
    waiting: BTreeMap<u64, Ready>,
}

#[derive(Default)]
struct State {
    order: HashMap<(String, Stage), Order>,
    finals: HashSet<(String, String)>,
    finals_fifo: VecDeque<(String, String)>,
}

/// The daemon's way out.
pub(super) struct Outbox {
    state: Mutex<State>,
    queue: Arc<PublishQueue>,
    /// Counts messages not queued for zenoh (the queue's policy).
    dropped: Option<Counter>,
    thread: Mutex<Option<std::thread::JoinHandle<()>>>,
}

/// A message for the publisher thread.
struct Outgoing {
    key: String,
    /// Shared with the log record (zenoh takes `Bytes` without a copy).
    bytes: Bytes,
    /// For fit messages: arrival of the segment that completed the input,
    /// ns since the Unix epoch (the latency is measured when it is sent).
    received_ns: Option<u64>,
}

/// Messages waiting for the publisher thread, bounded in bytes.
struct PublishQueue {
    inner: Mutex<PublishInner>,
    ready: Condvar,
    max_bytes: usize,
}

#[derive(Default)]
struct PublishInner {
    items: VecDeque<Outgoing>,
    bytes: usize,
    closed: bool,
}

impl PublishQueue {
    /// Queues `m`; false (and nothing queued) when that would pass the
    /// byte bound.
    fn push(&self, m: Outgoing) -> bool {
        let Ok(mut q) = self.inner.lock() else {
            return false;
        };
        let size = m.bytes.len() + m.key.len();
        if q.bytes + size > self.max_bytes && !q.items.is_empty() {
            return false;
        }
        q.bytes += size;
        q.items.push_back(m);
        self.ready.notify_one();
        true
    }

    /// The next message; `None` once closed and empty.
    fn pop(&self) -> Option<Outgoing> {
        let mut q = self.inner.lock().ok()?;
        loop {
            if let Some(m) = q.items.pop_front() {
                q.bytes -= m.bytes.len() + m.key.len();
                return Some(m);
            }
            if q.closed {
                return None;
            }
            q = self.ready.wait(q).ok()?;
        }
    }

    fn close(&self) {
        if let Ok(mut q) = self.inner.lock() {
            q.closed = true;
        }
        self.ready.notify_all();
    }

    fn len(&self) -> usize {
        self.inner.lock().map_or(0, |q| q.items.len())
    }
}

/// The publisher thread: sends every queued message in order on its key's
/// publisher (declared on first use), until the queue is closed and empty.
fn publisher_loop(session: zenoh::Session, queue: &PublishQueue, status: &Status) {
    let mut publishers: HashMap<String, zenoh::pubsub::Publisher<'static>> = HashMap::new();
    // Keys in the order their publishers were declared: past
    // MAX_PUBLISHERS the oldest is undeclared (one is declared again if
    // its key comes back), so many instrument ids cost bounded memory.
    let mut declared: VecDeque<String> = VecDeque::new();
    while let Some(m) = queue.pop() {
        if !publishers.contains_key(&m.key) && publishers.len() >= MAX_PUBLISHERS {
            if let Some(old) = declared.pop_front() {
                publishers.remove(&old);
            }
        }
        status
            .counters
            .queue_publish
            .store(queue.len() as u64, std::sync::atomic::Ordering::Relaxed);
        if !publishers.contains_key(&m.key) {
            match session
                .declare_publisher(m.key.clone())
                .congestion_control(CongestionControl::Block)
                // No batching: results are small and their latency is
                // what an instrument operator sees.
                .express(true)
                .encoding(Encoding::APPLICATION_JSON)
                .wait()
            {
                Ok(p) => {
                    publishers.insert(m.key.clone(), p);
                    declared.push_back(m.key.clone());
                }
                Err(e) => {
                    status.error(format!("declaring publisher {}: {e}", m.key));
                    continue;
                }
            }
        }
        if let Some(p) = publishers.get(&m.key) {
            if let Err(e) = p.put(m.bytes).wait() {
                status.error(format!("publishing on {}: {e}", m.key));
            }
        }
        if let Some(t) = m.received_ns {
            status.latency(now_ns().saturating_sub(t) as f64 * 1e-9);
        }
    }
}

impl Outbox {
    /// An outbox whose publisher thread sends on `session`, buffering at
    /// most `policy.bound` bytes of messages (its policy is `DropNewest`,
    /// checked by `ServeConfig::check`).
    pub(super) fn new(
        session: zenoh::Session,
        status: Arc<Status>,
        policy: QueuePolicy,
    ) -> std::io::Result<Self> {
        let queue = Arc::new(PublishQueue {
            inner: Mutex::new(PublishInner::default()),
            ready: Condvar::new(),
            max_bytes: policy.bound.max(1),
        });
        let q = Arc::clone(&queue);
        let thread = std::thread::Builder::new()
            .name("afmfit-publish".into())
            .spawn(move || publisher_loop(session, &q, &status))?;
        Ok(Outbox {
            state: Mutex::new(State::default()),
            queue,
            dropped: policy.when_full.counter(),
            thread: Mutex::new(Some(thread)),
        })
    }

    /// Sends what is queued, then stops the publisher thread.
    pub(super) fn close(&self) {
        self.queue.close();
        let handle = self.thread.lock().ok().and_then(|mut t| t.take());
        if let Some(h) = handle {
            let _ = h.join();
        }
    }

    /// Logs `bytes` and queues them for zenoh on `key` (the log and
    /// zenoh share one buffer).
    fn put(
        &self,
        shared: &Shared,
        key: String,
        bytes: Vec<u8>,
        schema: &str,
        time_ns: u64,
        received_ns: Option<u64>,
    ) {
        let bytes = Bytes::from(bytes);
        shared.log(
            format!("/{key}"),
            "json",
            Some(schema),
            time_ns,
            bytes.clone(),
        );
        let queued = self.queue.push(Outgoing {
            key,
            bytes,
            received_ns,
        });
        if let (false, Some(c)) = (queued, self.dropped) {
            shared.status.counters.bump(c, 1);
        }
    }

    /// A new run of `instrument` starts (sequence 0): curve ids may repeat,
    /// so its finals are forgotten.
    pub(super) fn new_run(&self, instrument: &str) {
        if let Ok(mut st) = self.state.lock() {
            st.finals.retain(|(i, _)| i != instrument);
            st.finals_fifo.retain(|(i, _)| i != instrument);
        }
    }

    /// Forgets `instrument`'s result order and remembered finals when every
    /// result it was issued (`approach` and `finals` tickets) has been put
    /// out; true if it did. A result still waiting keeps everything.
    pub(super) fn forget_if_drained(&self, instrument: &str, approach: u64, finals: u64) -> bool {
        let Ok(mut st) = self.state.lock() else {
            return false;
        };
        let drained = |st: &State, stage: Stage, issued: u64| {
            st.order
                .get(&(instrument.to_string(), stage))
                .map_or(issued == 0, |o| o.next == issued && o.waiting.is_empty())
        };
        if !(drained(&st, Stage::Approach, approach) && drained(&st, Stage::Final, finals)) {
            return false;
        }
        st.order.remove(&(instrument.to_string(), Stage::Approach));
        st.order.remove(&(instrument.to_string(), Stage::Final));
        st.finals.retain(|(i, _)| i != instrument);
        st.finals_fifo.retain(|(i, _)| i != instrument);
        true
    }

    /// Publishes and logs an event at once.
    pub(super) fn event(&self, shared: &Shared, ev: EventMsg) {
        let Ok(mut st) = self.state.lock() else {
            return;
        };
        self.event_locked(&mut st, shared, ev);
    }

    /// Puts `ev` out; `_st` (the held order lock) keeps events and results
    /// in one order on the publisher's queue.
    fn event_locked(&self, _st: &mut State, shared: &Shared, ev: EventMsg) {
        super::AtomicCounters::add(&shared.status.counters.events, 1);
        let key = shared.keys.events(ev.instrument.as_deref());
        let t = ev.time_ns;
        self.put(
            shared,
            key,
            serde_json::to_vec(&ev).unwrap_or_default(),
            "afmfit.Event",
            t,
            None,
        );
    }

    /// Takes a job's results; publishes them, and any that waited on them,
    /// when it is their turn. The messages are serialised here, before
    /// the outbox's lock is taken, so the fitting threads do not wait on
    /// each other's JSON.
    pub(super) fn done(&self, shared: &Shared, done: Done) {
        let ready = Ready::of(shared, done);
        let Ok(mut st) = self.state.lock() else {
            return;
        };
        let key = (ready.instrument.clone(), ready.stage);
        let order = st.order.entry(key.clone()).or_default();
        order.waiting.insert(ready.ticket, ready);
        while let Some(ready) = st.order.get_mut(&key).and_then(|o| {
            let d = o.waiting.remove(&o.next)?;
            o.next += 1;
            Some(d)
        }) {
            self.publish(&mut st, shared, ready);
        }
    }

    fn publish(&self, st: &mut State, shared: &Shared, ready: Ready) {
        let counters = &shared.status.counters;
        let curve = (ready.instrument.clone(), ready.curve_id.clone());
        match ready.stage {
            Stage::Final => {
                super::AtomicCounters::add(&counters.curves_completed, 1);
                if st.finals.insert(curve.clone()) {
                    st.finals_fifo.push_back(curve);
                    if st.finals_fifo.len() > FINALS_REMEMBERED {
                        if let Some(old) = st.finals_fifo.pop_front() {
                            st.finals.remove(&old);
                        }
                    }
                }
            }
            Stage::Approach if st.finals.contains(&curve) => {
                // A fitted preview overtaken by its final result is not
                // published. A preview taken out of the queue unfitted
                // (empty fits) was counted when it was taken out: each
                // curve is counted once.
                if !ready.fits.is_empty() {
                    super::AtomicCounters::add(&counters.approach_fits_coalesced, 1);
                }
                return;
            }
            Stage::Approach => {}
        }
        if let Some(ev) = ready.failed {
            self.event_locked(st, shared, ev);
        }
        // Fit messages first (what clients wait for), then the curves.
        for fit in ready.fits {
            if !fit.ok {
                super::AtomicCounters::add(&counters.fits_failed, 1);
            }
            self.put(
                shared,
                fit.key,
                fit.bytes,
                "afmfit.Fit",
                now_ns(),
                Some(fit.received_ns),
            );
            super::AtomicCounters::add(&counters.fits_published, 1);
        }
        for (key, bytes) in ready.curves {
            self.put(shared, key, bytes, "afmfit.FittedCurve", now_ns(), None);
        }
    }
}

/// A fit message serialised for publishing.
struct ReadyFit {
    key: String,
    bytes: Vec<u8>,
    ok: bool,
    received_ns: u64,
}

/// A job's results as they go out: keys and JSON bytes, made by the
/// fitting thread before it takes the outbox's lock.
struct Ready {
    instrument: String,
    curve_id: String,
    ticket: u64,
    stage: Stage,
    /// The `fit_failed` event, when a final fit failed on its input.
    failed: Option<EventMsg>,
    fits: Vec<ReadyFit>,
    /// Fitted curves: key and bytes.
    curves: Vec<(String, Vec<u8>)>,
}

impl Ready {
    fn of(shared: &Shared, done: Done) -> Ready {
        // A final fit that failed on its input (not shed, not skipped) is
        // also an event naming the curve and the reason, once per curve.
        let failed: Vec<String> = done
            .fits
            .iter()
            .filter(|f| {
                f.msg.stage == Stage::Final
                    && !matches!(
                        f.status,
                        FitStatus::Ok | FitStatus::Shed | FitStatus::Skipped
                    )
            })
            .map(|f| {
                let r = &f.msg.result;
                format!("{} {}: {}", r.model, r.status, r.reason)
            })
            .collect();
        let failed = match (failed.is_empty(), done.fits.first()) {
            (false, Some(FitOut { msg: f, .. })) => Some(super::events::emit(
                &shared.status,
                &shared.keys.fitter,
                super::events::Event::FitFailed,
                Some(&f.instrument),
                Some(&f.curve_id),
                Some(f.seq),
                format!("{}/{}: {}", f.instrument, f.curve_id, failed.join("; ")),
            )),
            _ => None,
        };
        let mut fits = Vec::with_capacity(done.fits.len());
        let mut curves = Vec::new();
        for FitOut {
            msg: fit,
            curve: fitted,
            status,
        } in done.fits
        {
            fits.push(ReadyFit {
                key: shared.keys.fits(&fit.instrument, &fit.result.model),
                bytes: serde_json::to_vec(&fit).unwrap_or_default(),
                ok: status.is_ok(),
                received_ns: fit.received_ns,
            });
            if let Some(c) = fitted {
                curves.push((
                    shared.keys.fitted(&c.instrument, &c.model),
                    serde_json::to_vec(&c).unwrap_or_default(),
                ));
            }
        }
        Ready {
            instrument: done.instrument,
            curve_id: done.curve_id,
            ticket: done.ticket,
            stage: done.stage,
            failed,
            fits,
            curves,
        }
    }
}
