//! The zenoh side of a live view: a client session of the fitter's keys
//! (fits, fitted curves, events, liveliness) feeding the [`Model`], and a
//! poll of each live fitter's status once a second.
//!
//! The fitter publishes with congestion control "block", so a subscriber
//! that makes zenoh wait would slow the fitter down. The callbacks here
//! only copy the payload into a bounded lock-free queue ([`FEED_QUEUE`]
//! messages, [`super::handoff`]) and never wait, lock or wake: when it is
//! full the message is dropped and counted (`messages_dropped`). One std
//! thread takes them from it, decodes them and writes the model, taking
//! its lock once per batch.

use super::handoff;
use super::model::Model;
use super::model::{FittedAbout, HeldFitted};
use super::ViewError;
use crate::daemon::client::Client;
use crate::wire::{EventMsg, FitMsg};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use zenoh::sample::SampleKind;

/// Messages waiting for the feed thread at most.
pub const FEED_QUEUE: usize = 65_536;
/// Messages applied to the model per lock.
const BATCH: usize = 512;

/// A message off zenoh, not yet decoded.
enum Input {
    Fit(Vec<u8>),
    Fitted(Vec<u8>),
    Event(Vec<u8>),
    Alive(String, bool),
}

/// A running feed. Dropping it undeclares the subscribers and stops the
/// thread and the status poll.
pub struct Feed {
    _subs: Vec<zenoh::pubsub::Subscriber<()>>,
    _alive: zenoh::pubsub::Subscriber<()>,
    poll: tokio::task::JoinHandle<()>,
}

impl Drop for Feed {
    fn drop(&mut self) {
        self.poll.abort();
    }
}

/// Locks the model (or the view's other shared state); a poisoned lock (a
/// panic elsewhere) still holds a usable value.
pub(crate) fn lock<T>(model: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    model.lock().unwrap_or_else(|e| e.into_inner())
}

fn zerr(e: impl std::fmt::Display) -> ViewError {
    ViewError::Zenoh(e.to_string())
}

/// Subscribes `client` to every instrument's fits, fitted curves and
/// events under `prefix` and to the fitters' liveliness, and starts the
/// feed thread and the status poll. Must run inside a tokio runtime.
pub async fn start(
    client: Arc<Client>,
    prefix: &str,
    model: Arc<Mutex<Model>>,
) -> Result<Feed, ViewError> {
    let (tx, rx) = handoff::queue::<Input>(FEED_QUEUE);
    {
        let model = Arc::clone(&model);
        std::thread::Builder::new()
            .name("afmfit-view-feed".into())
            .spawn(move || feed_loop(&rx, &model))
            .map_err(ViewError::Thread)?;
    }
    let session = client.session();
    let mut subs = Vec::new();
    for (key, kind) in [
        (format!("{prefix}/*/fits/*"), 0u8),
        (format!("{prefix}/*/fitted/*"), 1),
        (format!("{prefix}/**/events"), 2),
    ] {
        let tx = tx.clone();
        let sub = session
            .declare_subscriber(key)
            .callback(move |s| {
                let bytes = s.payload().to_bytes().into_owned();
                let input = match kind {
                    0 => Input::Fit(bytes),
                    1 => Input::Fitted(bytes),
                    _ => Input::Event(bytes),
                };
                tx.push(input);
            })
            .await
            .map_err(zerr)?;
        subs.push(sub);
    }
    let alive = {
        let tx = tx.clone();
        session
            .liveliness()
            .declare_subscriber(format!("{prefix}/fitter/*/alive"))
            .history(true)
            .callback(move |s| {
                let key = s.key_expr().as_str();
                if let Some(id) = super::fitter_of_alive_key(key) {
                    let up = s.kind() == SampleKind::Put;
                    tx.push(Input::Alive(id.to_string(), up));
                }
            })
            .await
            .map_err(zerr)?
    };
    let poll = tokio::spawn(poll_status(client, model));
    Ok(Feed {
        _subs: subs,
        _alive: alive,
        poll,
    })
}

/// Decodes what arrives and writes it into the model, a batch per lock,
/// until the subscribers are gone.
fn feed_loop(rx: &handoff::Receiver<Input>, model: &Mutex<Model>) {
    while let Some(batch) = rx.next_batch(BATCH) {
        // Decode outside the lock.
        enum Decoded {
            Fit(Box<FitMsg>),
            Fitted(FittedAbout, HeldFitted),
            Event(EventMsg),
            Alive(String, bool),
            Bad,
        }
        let decoded: Vec<Decoded> = batch
            .into_iter()
            .map(|i| match i {
                Input::Fit(b) => serde_json::from_slice(&b)
                    .map(|f| Decoded::Fit(Box::new(f)))
                    .unwrap_or(Decoded::Bad),
                // Who it is about only: the points are decoded if a
                // browser asks for the curve.
                Input::Fitted(b) => HeldFitted::from_json(b)
                    .map(|(about, held)| Decoded::Fitted(about, held))
                    .unwrap_or(Decoded::Bad),
                Input::Event(b) => serde_json::from_slice(&b)
                    .map(Decoded::Event)
                    .unwrap_or(Decoded::Bad),
                Input::Alive(id, up) => Decoded::Alive(id, up),
            })
            .collect();
        let mut m = lock(model);
        m.stats.messages_dropped = rx.dropped();
        for d in decoded {
            m.stats.messages_received += 1;
            match d {
                Decoded::Fit(f) => m.add_fit(*f),
                Decoded::Fitted(about, held) => m.add_held_fitted(&about, held),
                Decoded::Event(e) => m.add_event(e),
                Decoded::Alive(id, up) => m.set_alive(&id, up),
                Decoded::Bad => m.stats.messages_undecodable += 1,
            }
        }
    }
}

/// Asks every live fitter for its status once a second.
async fn poll_status(client: Arc<Client>, model: Arc<Mutex<Model>>) {
    let mut tick = tokio::time::interval(Duration::from_secs(1));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tick.tick().await;
        let alive: Vec<String> = lock(&model)
            .fitters()
            .iter()
            .filter(|(_, f)| f.alive)
            .map(|(id, _)| id.clone())
            .collect();
        for id in alive {
            match tokio::time::timeout(Duration::from_secs(3), client.status(&id)).await {
                Ok(Ok(s)) => {
                    // The status carries no configuration (the viewer role
                    // may read status, not config): the page asks the
                    // config queryable itself (`/api/config`).
                    lock(&model).set_status(&id, s, crate::daemon::now_ns());
                }
                Ok(Err(e)) => tracing::debug!(fitter = %id, "status: {e}"),
                Err(_) => tracing::debug!(fitter = %id, "status: no reply within 3 s"),
            }
        }
    }
}
