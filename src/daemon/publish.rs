//! Putting results out: zenoh publishers (one per key, congestion control
//! `Block`, so no result is dropped on the way) and the MCAP log, in order.
//!
//! Order, per instrument: final results leave in the order their curves
//! were completed; approach-stage results in the order their approaches
//! arrived, and never after their own curve's final result (a late one is
//! dropped: the final supersedes it). Whichever fitting thread finishes
//! the next result in order publishes it and any that were waiting on it,
//! so an in-order result costs no extra thread hop.

use super::work::Done;
use super::{now_ns, Shared};
use crate::wire::{EventMsg, Stage};
use std::collections::{BTreeMap, HashMap, HashSet, VecDeque};
use std::sync::Mutex;
use zenoh::bytes::Encoding;
use zenoh::qos::CongestionControl;
use zenoh::Wait;

/// Finals remembered to drop late approach-stage results.
const FINALS_REMEMBERED: usize = 4096;

#[derive(Default)]
struct Order {
    next: u64,
    waiting: BTreeMap<u64, Ready>,
}

#[derive(Default)]
struct State {
    publishers: HashMap<String, zenoh::pubsub::Publisher<'static>>,
    order: HashMap<(String, Stage), Order>,
    finals: HashSet<(String, String)>,
    finals_fifo: VecDeque<(String, String)>,
}

/// The daemon's way out.
pub(super) struct Outbox {
    session: zenoh::Session,
    state: Mutex<State>,
}

impl Outbox {
    pub(super) fn new(session: zenoh::Session) -> Self {
        Outbox {
            session,
            state: Mutex::new(State::default()),
        }
    }

    fn put(
        &self,
        st: &mut State,
        shared: &Shared,
        key: String,
        bytes: Vec<u8>,
        schema: &str,
        time_ns: u64,
    ) {
        shared.log(
            format!("/{key}"),
            "json",
            Some(schema),
            time_ns,
            bytes.clone(),
        );
        if !st.publishers.contains_key(&key) {
            match self
                .session
                .declare_publisher(key.clone())
                .congestion_control(CongestionControl::Block)
                // No batching: results are small and their latency is
                // what an instrument operator sees.
                .express(true)
                .encoding(Encoding::APPLICATION_JSON)
                .wait()
            {
                Ok(p) => {
                    st.publishers.insert(key.clone(), p);
                }
                Err(e) => {
                    shared
                        .status
                        .error(format!("declaring publisher {key}: {e}"));
                    return;
                }
            }
        }
        if let Some(p) = st.publishers.get(&key) {
            if let Err(e) = p.put(bytes).wait() {
                shared.status.error(format!("publishing on {key}: {e}"));
            }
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

    /// Publishes and logs an event at once.
    pub(super) fn event(&self, shared: &Shared, ev: EventMsg) {
        let Ok(mut st) = self.state.lock() else {
            return;
        };
        self.event_locked(&mut st, shared, ev);
    }

    fn event_locked(&self, st: &mut State, shared: &Shared, ev: EventMsg) {
        super::AtomicCounters::add(&shared.status.counters.events, 1);
        let key = shared.keys.events(ev.instrument.as_deref());
        let t = ev.time_ns;
        self.put(
            st,
            shared,
            key,
            serde_json::to_vec(&ev).unwrap_or_default(),
            "afmfit.Event",
            t,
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
                super::AtomicCounters::add(&counters.approach_fits_coalesced, 1);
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
            self.put(st, shared, fit.key, fit.bytes, "afmfit.Fit", now_ns());
            super::AtomicCounters::add(&counters.fits_published, 1);
            shared
                .status
                .latency(now_ns().saturating_sub(fit.received_ns) as f64 * 1e-9);
        }
        for (key, bytes) in ready.curves {
            self.put(st, shared, key, bytes, "afmfit.FittedCurve", now_ns());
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
        // A final fit that failed on its input (not shed) is also an event
        // naming the curve and the reason, once per curve.
        let failed: Vec<String> = done
            .fits
            .iter()
            .filter(|(f, _)| {
                f.stage == Stage::Final && !f.result.is_ok() && f.result.status != "shed"
            })
            .map(|(f, _)| {
                format!(
                    "{} {}: {}",
                    f.result.model, f.result.status, f.result.reason
                )
            })
            .collect();
        let failed = match (failed.is_empty(), done.fits.first()) {
            (false, Some((f, _))) => {
                shared
                    .status
                    .error(format!("fit_failed: {}", failed.join("; ")));
                Some(EventMsg {
                    schema_version: crate::wire::SCHEMA_VERSION,
                    fitter: shared.config.fitter_id.clone(),
                    time_ns: now_ns(),
                    level: crate::wire::EventLevel::Warning,
                    code: "fit_failed".into(),
                    instrument: Some(f.instrument.clone()),
                    curve_id: Some(f.curve_id.clone()),
                    seq: Some(f.seq),
                    message: format!("{}/{}: {}", f.instrument, f.curve_id, failed.join("; ")),
                })
            }
            _ => None,
        };
        let mut fits = Vec::with_capacity(done.fits.len());
        let mut curves = Vec::new();
        for (fit, fitted) in done.fits {
            fits.push(ReadyFit {
                key: shared.keys.fits(&fit.instrument, &fit.result.model),
                bytes: serde_json::to_vec(&fit).unwrap_or_default(),
                ok: fit.result.is_ok(),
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
