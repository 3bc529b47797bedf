//! Foxglove live: the fitter's topics over the Foxglove WebSocket protocol
//! (`foxglove.websocket.v1`, as published in foxglove/ws-protocol), so the
//! Foxglove app can connect to a running fitter the way it opens its MCAP
//! log. The topics and their names are the log's (see [`crate::mcap_log`]):
//!
//! | topic | schema (`jsonschema`, JSON messages) |
//! |---|---|
//! | `/<prefix>/<instrument>/fits/<model>` | `afmfit.Fit` |
//! | `/<prefix>/<instrument>/fitted/<model>` | `afmfit.FittedCurve` |
//! | `/<prefix>/<instrument>/events`, `/<prefix>/fitter/<id>/events` | `afmfit.Event` |
//! | `/<prefix>/fitter/<id>/status` (once a second; live only) | `afmfit.Status` |
//!
//! A channel is advertised when its first message arrives. The server
//! speaks the protocol's core: `serverInfo`, `advertise`, `status`; the
//! client's `subscribe` and `unsubscribe`; binary message data (opcode
//! `0x01`, u32 LE subscription id, u64 LE receive time in ns since the
//! Unix epoch, the JSON payload as published on zenoh). No capabilities
//! (no client publishing, parameters, services or time).
//!
//! It is built on the same axum stack as the web page (not Foxglove's SDK
//! crate, which brings its own WebSocket server and runtime), so it gets
//! the same loopback rules and the same bounded queues:
//!
//! ```text
//! zenoh callbacks ──push (lock-free)──▶ [FEED_QUEUE] ──▶ fan-out thread ──try_send──▶ [client_queue] per client ──▶ WebSocket
//! ```
//!
//! Nothing waits for a client: the callbacks only enqueue (a full queue
//! drops the message, counted `messages_dropped`), and the fan-out thread
//! skips a client whose queue is full (counted `messages_skipped`); one
//! whose queue stays full for `stall_timeout` is disconnected
//! (`clients_dropped`). `GET /stats` on the same address returns the
//! counters as JSON.

use super::admit::{
    connections_for, CappedListener, Seats, CLIENT_READ_BUFFER, MAX_CLIENT_MESSAGE,
};
use super::handoff;
use super::server::{loopback_host, EVICT_UNANSWERED_AFTER, FIRST_ANSWER_LIMIT, IDLE_LIMIT};
use super::ViewError;
use crate::daemon::client::Client;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::State;
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use bytes::Bytes;
use futures_util::{SinkExt, StreamExt};
use serde::Serialize;
use serde_json::{json, Value};
use std::collections::{BTreeSet, HashMap};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use zenoh::sample::SampleKind;

/// The WebSocket subprotocol a Foxglove client asks for.
pub const SUBPROTOCOL: &str = "foxglove.websocket.v1";
/// Opcode of a binary message-data frame (server to client).
pub const OP_MESSAGE_DATA: u8 = 0x01;
/// Messages waiting for the fan-out thread at most.
pub const FEED_QUEUE: usize = 65_536;

/// Settings of a Foxglove WebSocket server.
#[derive(Debug, Clone)]
pub struct FoxgloveOptions {
    /// Address to serve on (loopback unless another is given), e.g.
    /// `127.0.0.1:8765`, the Foxglove app's default.
    pub addr: SocketAddr,
    /// Messages queued for one client at most; default 1,024.
    pub client_queue: usize,
    /// A client whose queue stays full this long is disconnected; default 5 s.
    pub stall_timeout: Duration,
    /// Clients served at a time; the next is refused (HTTP 503, with the
    /// reason; counted in `/stats`); default 32.
    pub max_clients: usize,
}

impl Default for FoxgloveOptions {
    fn default() -> Self {
        FoxgloveOptions {
            addr: SocketAddr::from(([127, 0, 0, 1], 8765)),
            client_queue: 1024,
            stall_timeout: Duration::from_secs(5),
            max_clients: 32,
        }
    }
}

/// Counters of a Foxglove server (`GET /stats`).
#[derive(Debug, Default)]
struct Counters {
    messages_received: AtomicU64,
    messages_dropped: AtomicU64,
    messages_sent: AtomicU64,
    messages_skipped: AtomicU64,
    clients_connected: AtomicU64,
    clients_total: AtomicU64,
    clients_dropped: AtomicU64,
}

/// A snapshot of the counters.
#[derive(Debug, Clone, Default, Serialize, serde::Deserialize, PartialEq)]
pub struct FoxgloveStats {
    /// Messages received from zenoh.
    pub messages_received: u64,
    /// Messages dropped because the fan-out queue was full (zenoh is never
    /// made to wait).
    pub messages_dropped: u64,
    /// Message frames queued for clients.
    pub messages_sent: u64,
    /// Message frames not queued because that client's queue was full.
    pub messages_skipped: u64,
    /// Clients connected now.
    pub clients_connected: u64,
    /// Clients ever connected.
    pub clients_total: u64,
    /// Clients disconnected because their queue stayed full.
    pub clients_dropped: u64,
    /// Clients refused because [`FoxgloveOptions::max_clients`] were
    /// connected.
    pub clients_refused: u64,
    /// Channels advertised.
    pub channels: u64,
}

/// One advertised channel.
struct Channel {
    id: u32,
    topic: String,
    schema_name: &'static str,
}

/// One connected client, as the fan-out thread sees it.
struct Slot {
    tx: tokio::sync::mpsc::Sender<Bytes>,
    /// Channel id → subscription id.
    subs: Mutex<HashMap<u32, u32>>,
    full_since: Mutex<Option<Instant>>,
    kill: tokio::sync::Notify,
}

/// What every connection and the fan-out thread share.
struct Hub {
    channels: Mutex<Vec<Channel>>,
    /// The number of channels, for the connections to advertise new ones.
    advertised: tokio::sync::watch::Sender<usize>,
    clients: Mutex<Vec<Arc<Slot>>>,
    counters: Counters,
    schemas: HashMap<&'static str, String>,
    opts: FoxgloveOptions,
    session_id: String,
    loopback: bool,
    seats: Seats,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl Hub {
    fn stats(&self) -> FoxgloveStats {
        let c = &self.counters;
        FoxgloveStats {
            messages_received: c.messages_received.load(Relaxed),
            messages_dropped: c.messages_dropped.load(Relaxed),
            messages_sent: c.messages_sent.load(Relaxed),
            messages_skipped: c.messages_skipped.load(Relaxed),
            clients_connected: c.clients_connected.load(Relaxed),
            clients_total: c.clients_total.load(Relaxed),
            clients_dropped: c.clients_dropped.load(Relaxed),
            clients_refused: self.seats.refused(),
            channels: lock(&self.channels).len() as u64,
        }
    }

    /// The id of `topic`'s channel, advertised now if it is new.
    fn channel_for(&self, topic: &str, schema_name: &'static str) -> u32 {
        let mut chans = lock(&self.channels);
        if let Some(c) = chans.iter().find(|c| c.topic == topic) {
            return c.id;
        }
        let id = chans.len() as u32 + 1;
        chans.push(Channel {
            id,
            topic: topic.to_string(),
            schema_name,
        });
        let n = chans.len();
        drop(chans);
        self.advertised.send_replace(n);
        id
    }

    /// The `advertise` message of channels `from..`.
    fn advertise_from(&self, from: usize) -> Option<String> {
        let chans = lock(&self.channels);
        let list: Vec<Value> = chans
            .iter()
            .skip(from)
            .map(|c| {
                json!({
                    "id": c.id,
                    "topic": c.topic,
                    "encoding": "json",
                    "schemaName": c.schema_name,
                    "schema": self.schemas.get(c.schema_name).map_or("", String::as_str),
                    "schemaEncoding": "jsonschema",
                })
            })
            .collect();
        (!list.is_empty()).then(|| json!({"op": "advertise", "channels": list}).to_string())
    }

    /// Hands one message to every client subscribed to its channel.
    fn fan_out(&self, m: Input) {
        self.counters.messages_received.fetch_add(1, Relaxed);
        let ch = self.channel_for(&m.topic, m.schema_name);
        let clients: Vec<Arc<Slot>> = lock(&self.clients).clone();
        // One frame per subscription id, shared by the clients that chose
        // the same id (the app numbers its subscriptions alike each time),
        // instead of a copy of the payload per client.
        let mut built: Vec<(u32, Bytes)> = Vec::new();
        for c in clients {
            let Some(sub) = lock(&c.subs).get(&ch).copied() else {
                continue;
            };
            let frame = match built.iter().find(|(id, _)| *id == sub) {
                Some((_, f)) => f.clone(),
                None => {
                    let f = message_data(sub, m.time_ns, &m.payload);
                    built.push((sub, f.clone()));
                    f
                }
            };
            match c.tx.try_send(frame) {
                Ok(()) => {
                    *lock(&c.full_since) = None;
                    self.counters.messages_sent.fetch_add(1, Relaxed);
                }
                Err(tokio::sync::mpsc::error::TrySendError::Full(_)) => {
                    self.counters.messages_skipped.fetch_add(1, Relaxed);
                    let since = *lock(&c.full_since).get_or_insert_with(Instant::now);
                    if since.elapsed() >= self.opts.stall_timeout {
                        self.drop_client(&c);
                    }
                }
                Err(tokio::sync::mpsc::error::TrySendError::Closed(_)) => {}
            }
        }
    }

    fn drop_client(&self, c: &Arc<Slot>) {
        let mut clients = lock(&self.clients);
        let before = clients.len();
        clients.retain(|x| !Arc::ptr_eq(x, c));
        if clients.len() < before {
            self.counters.clients_dropped.fetch_add(1, Relaxed);
            c.kill.notify_one();
            tracing::warn!(
                "a Foxglove client read nothing for {:.1} s: disconnected",
                self.opts.stall_timeout.as_secs_f64()
            );
        }
    }
}

/// A binary message-data frame: opcode, subscription id (u32 LE), receive
/// time (u64 LE, ns since the Unix epoch), payload.
pub fn message_data(subscription: u32, time_ns: u64, payload: &[u8]) -> Bytes {
    let mut b = Vec::with_capacity(13 + payload.len());
    b.push(OP_MESSAGE_DATA);
    b.extend_from_slice(&subscription.to_le_bytes());
    b.extend_from_slice(&time_ns.to_le_bytes());
    b.extend_from_slice(payload);
    b.into()
}

/// A message off zenoh for the fan-out thread.
struct Input {
    topic: String,
    schema_name: &'static str,
    time_ns: u64,
    payload: Vec<u8>,
}

/// A running Foxglove server. Dropping it stops the zenoh subscribers, the
/// status poll and the server.
pub struct Foxglove {
    addr: SocketAddr,
    hub: Arc<Hub>,
    _subs: Vec<zenoh::pubsub::Subscriber<()>>,
    tasks: Vec<tokio::task::JoinHandle<()>>,
}

impl Drop for Foxglove {
    fn drop(&mut self) {
        for t in &self.tasks {
            t.abort();
        }
    }
}

impl Foxglove {
    /// Binds `opts.addr`, subscribes `client` to the fitter's topics under
    /// `prefix` and serves. Must run inside a tokio runtime.
    pub async fn start(
        client: Arc<Client>,
        prefix: &str,
        opts: FoxgloveOptions,
    ) -> Result<Foxglove, ViewError> {
        let listener = tokio::net::TcpListener::bind(opts.addr)
            .await
            .map_err(ViewError::Http)?;
        let addr = listener.local_addr().map_err(ViewError::Http)?;
        let schemas = crate::wire::schema::all()
            .into_iter()
            .map(|s| (s.name, s.for_foxglove()))
            .collect();
        let hub = Arc::new(Hub {
            channels: Mutex::new(Vec::new()),
            advertised: tokio::sync::watch::channel(0).0,
            clients: Mutex::new(Vec::new()),
            counters: Counters::default(),
            schemas,
            session_id: super::new_token()?[..12].to_string(),
            loopback: addr.ip().is_loopback(),
            seats: Seats::new(opts.max_clients, "Foxglove clients", "--max-viewers"),
            opts,
        });
        let (tx, rx) = handoff::queue::<Input>(FEED_QUEUE);
        {
            let hub = Arc::clone(&hub);
            std::thread::Builder::new()
                .name("afmfit-foxglove".into())
                .spawn(move || fan_out_loop(&rx, &hub))
                .map_err(ViewError::Thread)?;
        }
        let zerr = |e: zenoh::Error| ViewError::Zenoh(e.to_string());
        let session = client.session();
        let mut subs = Vec::new();
        for (key, schema_name) in [
            (format!("{prefix}/*/fits/*"), "afmfit.Fit"),
            (format!("{prefix}/*/fitted/*"), "afmfit.FittedCurve"),
            (format!("{prefix}/**/events"), "afmfit.Event"),
        ] {
            let (tx, hub) = (tx.clone(), Arc::clone(&hub));
            let sub = session
                .declare_subscriber(key)
                .callback(move |s| {
                    let input = Input {
                        topic: format!("/{}", s.key_expr().as_str()),
                        schema_name,
                        time_ns: crate::daemon::now_ns(),
                        payload: s.payload().to_bytes().into_owned(),
                    };
                    push(&tx, &hub, input);
                })
                .await
                .map_err(zerr)?;
            subs.push(sub);
        }
        // Fitters coming and going, for the status poll, which keeps the
        // set: through the handoff, so that zenoh's thread locks nothing
        // the view's holds.
        let (alive_tx, alive) = handoff::queue::<(String, bool)>(1024);
        {
            let sub = session
                .liveliness()
                .declare_subscriber(format!("{prefix}/fitter/*/alive"))
                .history(true)
                .callback(move |s| {
                    let key = s.key_expr().as_str();
                    if let Some(id) = super::fitter_of_alive_key(key) {
                        alive_tx.push((id.to_string(), s.kind() == SampleKind::Put));
                    }
                })
                .await
                .map_err(zerr)?;
            subs.push(sub);
        }
        let poll = tokio::spawn(poll_status(
            client,
            prefix.to_string(),
            alive,
            tx,
            Arc::clone(&hub),
        ));
        let app = Router::new()
            .route("/", get(ws))
            .route("/stats", get(stats))
            .with_state(Arc::clone(&hub));
        let hub_max = hub.seats.max();
        let server = tokio::spawn(async move {
            let listener = CappedListener::new(listener, connections_for(hub_max))
                .idle_limit(IDLE_LIMIT)
                .first_answer_limit(FIRST_ANSWER_LIMIT)
                .evict_unanswered_after(EVICT_UNANSWERED_AFTER)
                .evict_idle_after(EVICT_IDLE_AFTER);
            if let Err(e) = axum::serve(listener, app).await {
                tracing::error!("Foxglove server: {e}");
            }
        });
        Ok(Foxglove {
            addr,
            hub,
            _subs: subs,
            tasks: vec![poll, server],
        })
    }

    /// The address served.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The URL the Foxglove app opens (`ws://…`).
    pub fn url(&self) -> String {
        super::server::url(self.addr, None).replacen("http://", "ws://", 1)
    }

    /// The counters now.
    pub fn stats(&self) -> FoxgloveStats {
        self.hub.stats()
    }
}

fn push(tx: &handoff::Sender<Input>, hub: &Hub, input: Input) {
    if !tx.push(input) {
        hub.counters.messages_dropped.fetch_add(1, Relaxed);
    }
}

fn fan_out_loop(rx: &handoff::Receiver<Input>, hub: &Hub) {
    while let Some(batch) = rx.next_batch(512) {
        for m in batch {
            hub.fan_out(m);
        }
    }
}

/// Asks every live fitter for its status once a second and publishes it
/// on `/<prefix>/fitter/<id>/status`.
async fn poll_status(
    client: Arc<Client>,
    prefix: String,
    alive: handoff::Receiver<(String, bool)>,
    tx: handoff::Sender<Input>,
    hub: Arc<Hub>,
) {
    let mut tick = tokio::time::interval(Duration::from_secs(1));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut live = BTreeSet::<String>::new();
    loop {
        tick.tick().await;
        for (id, up) in alive.try_batch(usize::MAX) {
            if up {
                live.insert(id);
            } else {
                live.remove(&id);
            }
        }
        for id in live.clone() {
            match tokio::time::timeout(Duration::from_secs(3), client.status(&id)).await {
                Ok(Ok(s)) => {
                    let Ok(payload) = serde_json::to_vec(&s) else {
                        continue;
                    };
                    let input = Input {
                        topic: format!("/{prefix}/fitter/{id}/status"),
                        schema_name: "afmfit.Status",
                        time_ns: crate::daemon::now_ns(),
                        payload,
                    };
                    push(&tx, &hub, input);
                }
                Ok(Err(e)) => tracing::debug!(fitter = %id, "status: {e}"),
                Err(_) => tracing::debug!(fitter = %id, "status: no reply within 3 s"),
            }
        }
    }
}

async fn stats(State(hub): State<Arc<Hub>>) -> Json<FoxgloveStats> {
    Json(hub.stats())
}

async fn ws(
    State(hub): State<Arc<Hub>>,
    headers: HeaderMap,
    upgrade: WebSocketUpgrade,
) -> Response {
    // The Foxglove app is a web page of its own origin, so no Origin check
    // here; but on loopback only loopback names (no DNS rebinding).
    let host = headers
        .get(header::HOST)
        .and_then(|h| h.to_str().ok())
        .unwrap_or("");
    if hub.loopback && !loopback_host(host) {
        return (
            StatusCode::FORBIDDEN,
            format!("this server serves loopback only; Host {host:?} is not a loopback name"),
        )
            .into_response();
    }
    let seat = match hub.seats.take_or_refuse() {
        Ok(seat) => seat,
        Err(refused) => return refused,
    };
    upgrade
        .protocols([SUBPROTOCOL])
        .read_buffer_size(CLIENT_READ_BUFFER)
        .max_message_size(MAX_CLIENT_MESSAGE)
        .max_frame_size(MAX_CLIENT_MESSAGE)
        .on_upgrade(move |socket| async move {
            connection(hub, socket).await;
            drop(seat);
        })
}

fn status_msg(level: u8, message: String) -> Message {
    Message::Text(
        json!({"op": "status", "level": level, "message": message})
            .to_string()
            .into(),
    )
}

/// One client: `serverInfo`, the channels (and new ones as they appear),
/// its subscriptions, and the frames the fan-out thread queued for it.
async fn connection(hub: Arc<Hub>, socket: WebSocket) {
    let (mut sink, mut stream) = socket.split();
    let (tx, mut rx) = tokio::sync::mpsc::channel::<Bytes>(hub.opts.client_queue.max(1));
    let slot = Arc::new(Slot {
        tx,
        subs: Mutex::new(HashMap::new()),
        full_since: Mutex::new(None),
        kill: tokio::sync::Notify::new(),
    });
    hub.counters.clients_connected.fetch_add(1, Relaxed);
    hub.counters.clients_total.fetch_add(1, Relaxed);
    lock(&hub.clients).push(Arc::clone(&slot));
    let info = json!({
        "op": "serverInfo",
        "name": format!("afmfit {}", env!("CARGO_PKG_VERSION")),
        "capabilities": [],
        "supportedEncodings": [],
        "metadata": {},
        "sessionId": hub.session_id,
    });
    let mut adv = hub.advertised.subscribe();
    let mut advertised = 0usize;
    // A WebSocket ping now and then, which clients answer by themselves:
    // a client subscribed to nothing that changes is not idle to the
    // listener's idle limit.
    let mut ping =
        tokio::time::interval_at(tokio::time::Instant::now() + PING_INTERVAL, PING_INTERVAL);
    let mut ok = sink
        .send(Message::Text(info.to_string().into()))
        .await
        .is_ok();
    while ok {
        // Channels first, so that none of a frame's channels is unknown.
        let n = *adv.borrow_and_update();
        if n > advertised {
            if let Some(a) = hub.advertise_from(advertised) {
                ok = send(&mut sink, &slot, Message::Text(a.into())).await;
            }
            advertised = n;
            continue;
        }
        tokio::select! {
            biased;
            _ = slot.kill.notified() => break,
            r = adv.changed() => ok = r.is_ok(),
            _ = ping.tick() => ok = send(&mut sink, &slot, Message::Ping(Bytes::new())).await,
            frame = rx.recv() => match frame {
                Some(f) => ok = send_batch(&mut sink, &slot, f, &mut rx).await,
                None => break,
            },
            msg = stream.next() => match msg {
                None | Some(Err(_)) | Some(Ok(Message::Close(_))) => break,
                Some(Ok(Message::Text(t))) => {
                    if let Some(reply) = client_op(&hub, &slot, t.as_str()) {
                        ok = send(&mut sink, &slot, reply).await;
                    }
                }
                Some(Ok(_)) => {}
            },
        }
    }
    lock(&hub.clients).retain(|x| !Arc::ptr_eq(x, &slot));
    hub.counters.clients_connected.fetch_sub(1, Relaxed);
    let _ = sink.close().await;
}

/// Sends `m` unless the client is disconnected first (a client that stops
/// reading blocks the send; the fan-out thread then drops it).
async fn send(
    sink: &mut futures_util::stream::SplitSink<WebSocket, Message>,
    slot: &Slot,
    m: Message,
) -> bool {
    tokio::select! {
        r = sink.send(m) => r.is_ok(),
        _ = slot.kill.notified() => false,
    }
}

/// How often a client is pinged (the listener closes a connection idle
/// for [`IDLE_LIMIT`], and, when full, evicts one idle for
/// [`EVICT_IDLE_AFTER`]).
const PING_INTERVAL: Duration = Duration::from_secs(5);

/// When every place is taken and another client waits, a connection to
/// which nothing was written for this long (three ping intervals: not a
/// client being served) is closed to make room.
const EVICT_IDLE_AFTER: Duration = Duration::from_secs(15);

/// Frames written per flush at most: what is queued goes out in one write
/// instead of a write (and a syscall) per message, which at 20 clients
/// subscribed to every channel was most of the serving's cost.
const BATCH_FRAMES: usize = 64;

/// Sends `first` and whatever else is queued for the client (up to
/// [`BATCH_FRAMES`]), then flushes once; false when the client is gone.
async fn send_batch(
    sink: &mut futures_util::stream::SplitSink<WebSocket, Message>,
    slot: &Slot,
    first: Bytes,
    rx: &mut tokio::sync::mpsc::Receiver<Bytes>,
) -> bool {
    let write = async {
        sink.feed(Message::Binary(first)).await?;
        for _ in 1..BATCH_FRAMES {
            let Ok(f) = rx.try_recv() else { break };
            sink.feed(Message::Binary(f)).await?;
        }
        sink.flush().await
    };
    tokio::select! {
        r = write => r.is_ok(),
        _ = slot.kill.notified() => false,
    }
}

/// Applies a client's `subscribe` or `unsubscribe`; the `status` reply to
/// anything refused.
fn client_op(hub: &Hub, slot: &Slot, text: &str) -> Option<Message> {
    let v: Value = match serde_json::from_str(text) {
        Ok(v) => v,
        Err(e) => return Some(status_msg(2, format!("not JSON: {e}"))),
    };
    let known = lock(&hub.channels).len() as u64;
    match v["op"].as_str() {
        Some("subscribe") => {
            let mut refused = Vec::new();
            let mut subs = lock(&slot.subs);
            for s in v["subscriptions"].as_array().into_iter().flatten() {
                let (Some(id), Some(ch)) = (s["id"].as_u64(), s["channelId"].as_u64()) else {
                    refused.push(format!("{s}: needs id and channelId"));
                    continue;
                };
                match (u32::try_from(id), u32::try_from(ch)) {
                    (Ok(id), Ok(ch)) if ch >= 1 && u64::from(ch) <= known => {
                        subs.insert(ch, id);
                    }
                    _ => refused.push(format!("channel {ch} is not advertised")),
                }
            }
            (!refused.is_empty()).then(|| status_msg(1, refused.join("; ")))
        }
        Some("unsubscribe") => {
            let ids: Vec<u64> = v["subscriptionIds"]
                .as_array()
                .into_iter()
                .flatten()
                .filter_map(Value::as_u64)
                .collect();
            lock(&slot.subs).retain(|_, sub| !ids.contains(&u64::from(*sub)));
            None
        }
        Some(op) => Some(status_msg(
            1,
            format!("{op}: not supported by afmfit (subscribe and unsubscribe are)"),
        )),
        None => Some(status_msg(2, "a message without op".into())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn message_data_frame_layout() {
        let f = message_data(7, 0x0102_0304_0506_0708, b"{}");
        assert_eq!(f[0], 0x01);
        assert_eq!(&f[1..5], &7u32.to_le_bytes());
        assert_eq!(&f[5..13], &[8, 7, 6, 5, 4, 3, 2, 1]);
        assert_eq!(&f[13..], b"{}");
    }
}
