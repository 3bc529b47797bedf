//! `afmfit serve`: the streaming fitter. tokio + zenoh at the edges, std
//! threads for the work. The threads that exist and the queues between
//! them:
//!
//! ```text
//!  zenoh's threads                 afmfit-intake                        afmfit-fit-N (`workers`; 0 = one per core)
//!  segments subscriber ─▶ [intake] ─▶ log the raw bytes; decode,  ─▶ [fit] ─▶ pipeline::run_curve_keep,
//!  callback: copy the bytes once,     check, assemble, events;                then ResultTicket::complete
//!  stamp the arrival time             a ResultTicket per job                          │
//!                                           │                                         ▼
//!                                           │                  outbox (in the caller's thread): each instrument's
//!                                           │                  results in ticket order, per stage; events too.
//!                                           ▼                  Every message is logged, then queued for zenoh
//!                                         [log] ◀─────────────────────────────────────┤
//!                                           ▼                                         ▼
//!                                  afmfit-mcap-log (writes, flushes            [publish] ─▶ afmfit-publish ─▶ zenoh
//!                                  every 1 s; afmfit-mcap-sync                              (owns the publishers,
//!                                  fsyncs rotated files)                                     congestion control Block)
//!
//!  config/set subscriber callback ─▶ [config patches] ─▶ tokio task: the applier (each patch on spawn_blocking)
//!  other tokio tasks: the status queryable, the config queryable, the 1 s rate tick
//! ```
//!
//! Each `[queue]`, its bound and what it does when full (the defaults of
//! [`config::Queues`], which the code that makes each queue reads):
//!
//! | queue | producers → consumer | bound | when full |
//! |---|---|---|---|
//! | intake | the segments subscriber callback (zenoh's threads) → `afmfit-intake` | `intake_queue` = 8,192 segments | **block**: the callback waits (backpressure), counted in `intake_backpressure`, reported by a `backpressure` event |
//! | log | `afmfit-intake` (raw segments), the outbox (results, events) → `afmfit-mcap-log` (takes what is queued, up to 256 records a batch) | 4,096 records | **block**: the sender waits |
//! | fit | `afmfit-intake` → `afmfit-fit-N` | `fit_queue` = 1,024 curves | **shed oldest**: previews first, each answered `shed`, counted in `curves_shed`, reported by an `overload` event |
//! | publish | the outbox (results and events, from the fitting threads, the intake and the tasks) → `afmfit-publish` | `publish_queue_bytes` = 256 MiB | **drop newest**: not sent, counted in `publish_dropped` (already logged) |
//! | config patches | the `config/set` subscriber callback → the applier task | 16 patches | **drop newest**: refused with a `config_rejected` event |
//!
//! Fitting threads and the intake never wait on zenoh; a stalled
//! subscriber fills only the publish queue. Nothing received is dropped
//! before it is logged: a full intake queue holds zenoh's receive thread,
//! which slows the instruments' publishers down.
//!
//! Keys (prefix `afm` by default): segments arrive on
//! `afm/<instrument>/segments`; fits leave on `afm/<instrument>/fits/<model>`,
//! decimated fitted curves on `afm/<instrument>/fitted/<model>`, events on
//! `afm/<instrument>/events` and `afm/fitter/<id>/events`. The queryables
//! `afm/fitter/<id>/status` and `afm/fitter/<id>/config` (GET with a JSON
//! merge patch as payload changes the pipeline; so does a put on
//! `afm/fitter/<id>/config/set`), and the liveliness token
//! `afm/fitter/<id>/alive`.
//!
//! Every segment is logged to MCAP as received (bytes and encoding) before
//! it is decoded, so nothing received is lost even when it is rejected.

// Internals, not public API (benches reach `assemble` and `work`).
#[doc(hidden)]
pub mod assemble;
pub mod client;
pub mod config;
#[doc(hidden)]
pub mod events;
#[doc(hidden)]
pub mod line_limit;
pub mod provenance;
mod publish;
#[doc(hidden)]
pub mod status;
#[doc(hidden)]
pub mod ticket;
#[doc(hidden)]
pub mod work;

pub use config::ServeConfig;

use crate::mcap_log::{Bytes, LogOptions, LogRecord, LogSender, LogWriter, SchemaSpec};
use crate::pipeline::PipelineOptions;
use crate::wire::{SegmentMsg, Stage, WireEncoding, SCHEMA_VERSION};
use assemble::{Assembled, Assembler};
use events::{Event, Rejection};
use status::{AtomicCounters, Status};
use std::collections::{BTreeMap, HashMap};
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::{Arc, RwLock};
use std::thread::JoinHandle;
use std::time::Duration;
use ticket::{CurveRef, Tickets};
use work::{Job, JobQueue};
use zenoh::bytes::Encoding;

/// The zenoh release this build speaks (from Cargo.toml; Python and other
/// clients should use the same).
pub const ZENOH_VERSION: &str = "1.10.2";
/// The mcap crate writing the log.
pub const MCAP_VERSION: &str = "0.26.0";

/// Wall clock, ns since the Unix epoch.
pub fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// Why the daemon could not start or stop cleanly.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DaemonError {
    /// The configuration is not usable.
    #[error("configuration: {0}")]
    Config(#[from] config::ConfigError),
    /// Zenoh refused (port in use, bad endpoint…).
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// The MCAP log could not be started or finished.
    #[error("log: {0}")]
    Log(#[from] crate::mcap_log::LogError),
    /// A thread could not be started.
    #[error("thread: {0}")]
    Thread(#[from] std::io::Error),
}

fn zerr(e: impl std::fmt::Display) -> DaemonError {
    DaemonError::Zenoh(zenoh_message(&e.to_string()))
}

/// A zenoh error as a person reads it: zenoh's messages carry the source
/// file and line of each layer (`… at /…/zenoh-link-tcp/src/unicast.rs:42.`)
/// and repeat the cause; keep the text, drop the locations and repeats.
pub(crate) fn zenoh_message(raw: &str) -> String {
    let mut parts: Vec<String> = Vec::new();
    for line in raw.lines() {
        let mut text = line.trim().to_string();
        // " at /path/file.rs:LINE." locations.
        while let Some(at) = text.find(" at /") {
            let rest = &text[at + 4..];
            let end = rest
                .find(".rs:")
                .map(|i| {
                    let tail = &rest[i + 4..];
                    i + 4
                        + tail
                            .find(|c: char| !c.is_ascii_digit())
                            .unwrap_or(tail.len())
                })
                .unwrap_or(rest.len());
            text = format!("{}{}", &text[..at], &rest[end..]);
        }
        let text = text.trim().trim_end_matches('.').trim().to_string();
        if !text.is_empty() && !parts.iter().any(|p| p.contains(&text)) {
            parts.push(text);
        }
    }
    if parts.is_empty() {
        raw.to_string()
    } else {
        parts.join(": ")
    }
}

/// A sample as it came off zenoh.
struct Received {
    key: String,
    encoding: String,
    /// The payload, copied out of zenoh's buffers once; the log record and
    /// the decoder share it.
    payload: Bytes,
    received_ns: u64,
    /// The zenoh id the publisher states in the attachment
    /// ([`provenance::stated_sender`]).
    stated_sender: Option<String>,
}

/// `payload` in a [`Bytes`] of its own, with one copy: a contiguous
/// payload is copied out of zenoh's buffer, a fragmented one is gathered
/// into a new buffer, which is kept.
fn own_payload(payload: &zenoh::bytes::ZBytes) -> Bytes {
    match payload.to_bytes() {
        std::borrow::Cow::Borrowed(b) => Bytes::copy_from_slice(b),
        std::borrow::Cow::Owned(v) => Bytes::from(v),
    }
}

/// Keys of one fitter.
#[derive(Debug, Clone)]
pub struct Keys {
    prefix: String,
    fitter: String,
}

impl Keys {
    /// Keys for `prefix` and fitter id.
    pub fn new(prefix: &str, fitter: &str) -> Self {
        Keys {
            prefix: prefix.to_string(),
            fitter: fitter.to_string(),
        }
    }
    /// `<prefix>/*/segments` (what the fitter subscribes to).
    pub fn segments_all(&self) -> String {
        format!("{}/*/segments", self.prefix)
    }
    /// `<prefix>/<instrument>/segments`.
    pub fn segments(&self, instrument: &str) -> String {
        format!("{}/{instrument}/segments", self.prefix)
    }
    /// `<prefix>/<instrument>/fits/<model>`.
    pub fn fits(&self, instrument: &str, model: &str) -> String {
        format!("{}/{instrument}/fits/{model}", self.prefix)
    }
    /// `<prefix>/<instrument>/fitted/<model>`.
    pub fn fitted(&self, instrument: &str, model: &str) -> String {
        format!("{}/{instrument}/fitted/{model}", self.prefix)
    }
    /// `<prefix>/<instrument>/events`, or the fitter's own events.
    ///
    /// Never a key expression with wildcards: an instrument that is not a
    /// valid id (`*`, `**`, `$*`, …) gets the fitter's own events key.
    pub fn events(&self, instrument: Option<&str>) -> String {
        match instrument.filter(|i| crate::wire::valid_id(i)) {
            Some(i) => format!("{}/{i}/events", self.prefix),
            None => format!("{}/fitter/{}/events", self.prefix, self.fitter),
        }
    }
    /// `<prefix>/fitter/<id>/<what>` for `status`, `config`, `config/set`, `alive`.
    pub fn fitter(&self, what: &str) -> String {
        format!("{}/fitter/{}/{what}", self.prefix, self.fitter)
    }
    /// The instrument chunk of a segments key, if the key has the shape
    /// and the chunk is a valid instrument id (no wildcard such as `*`,
    /// `**` or `$*`: input on such a key is answered on the fitter's own
    /// events key, never on a wildcard that reaches every instrument).
    fn instrument_of<'a>(&self, key: &'a str) -> Option<&'a str> {
        key.strip_prefix(&self.prefix)?
            .strip_prefix('/')?
            .strip_suffix("/segments")
            .filter(|i| !i.contains('/') && crate::wire::valid_id(i))
    }
}

/// Shared by every part of a running daemon.
struct Shared {
    config: ServeConfig,
    keys: Keys,
    status: Arc<Status>,
    pipeline: RwLock<Arc<PipelineOptions>>,
    log: Option<LogSender>,
    schemas: HashMap<&'static str, Arc<SchemaSpec>>,
    outbox: publish::Outbox,
    /// Who the access control lets publish on a key (for
    /// `calibration_changed`).
    rights: provenance::PublishRights,
}

impl Shared {
    fn pipeline(&self) -> Arc<PipelineOptions> {
        self.pipeline
            .read()
            .map(|p| Arc::clone(&p))
            .unwrap_or_else(|e| Arc::clone(&e.into_inner()))
    }

    /// Emits `event` (its counter bumped, see [`events::emit`]) and puts
    /// it out.
    fn event(
        &self,
        event: Event,
        instrument: Option<&str>,
        curve_id: Option<&str>,
        seq: Option<u64>,
        message: String,
    ) {
        let ev = events::emit(
            &self.status,
            &self.keys.fitter,
            event,
            instrument,
            curve_id,
            seq,
            message,
        );
        self.outbox.event(self, ev);
    }

    fn log(&self, topic: String, encoding: &str, schema: Option<&str>, time_ns: u64, data: Bytes) {
        if let Some(log) = &self.log {
            let rec = LogRecord::Message {
                topic,
                message_encoding: encoding.to_string(),
                schema: schema.and_then(|s| self.schemas.get(s).cloned()),
                log_time_ns: time_ns,
                publish_time_ns: time_ns,
                sequence: 0,
                data,
            };
            if log.send(rec).is_err() {
                self.status.error("log writer has stopped".into());
            }
        }
    }

    fn config_json(&self) -> serde_json::Value {
        serde_json::to_value(&*self.pipeline()).unwrap_or_default()
    }
}

/// Completed tickets go to the outbox, which publishes them in order.
impl ticket::Outlet for Shared {
    fn done(&self, done: work::Done) {
        self.outbox.done(self, done);
    }
    fn fitter(&self) -> &str {
        &self.config.fitter_id
    }
}

/// A running fitter. [`Daemon::stop`] shuts it down in order and
/// finishes the log; dropping it without `stop` only closes zenoh.
pub struct Daemon {
    shared: Arc<Shared>,
    session: zenoh::Session,
    intake_tx: Option<SyncSender<Received>>,
    subscriber: Option<zenoh::pubsub::Subscriber<()>>,
    config_sub: Option<zenoh::pubsub::Subscriber<()>>,
    tasks: Vec<tokio::task::JoinHandle<()>>,
    threads: Vec<JoinHandle<()>>,
    queue: Arc<JobQueue>,
    log: Option<LogWriter>,
    _alive: zenoh::liveliness::LivelinessToken,
}

/// What a stopped daemon leaves behind.
#[derive(Debug)]
pub struct StopReport {
    /// MCAP files written (finished).
    pub log_files: Vec<PathBuf>,
    /// Final counters.
    pub status: crate::wire::StatusMsg,
}

impl Daemon {
    /// Starts the fitter: recovers unfinished logs, opens the log, opens
    /// zenoh, declares everything and starts the threads. Must run inside
    /// a multi-thread tokio runtime.
    pub async fn start(config: ServeConfig) -> Result<Daemon, DaemonError> {
        config.check()?;
        let keys = Keys::new(&config.key_prefix, &config.fitter_id);
        let status = Arc::new(Status::default());
        let mut schemas = HashMap::new();
        // The log's schemas are read by Foxglove: its subset of JSON Schema.
        for s in crate::wire::schema::all() {
            schemas.insert(
                s.name,
                Arc::new(SchemaSpec {
                    name: s.name.to_string(),
                    encoding: "jsonschema".into(),
                    data: s.for_foxglove().into_bytes(),
                }),
            );
        }
        // zenoh first: a fitter that cannot listen (port in use) stops
        // before it creates a log file.
        let zcfg = config.zenoh()?;
        let rights = provenance::PublishRights::from_config(&zcfg);
        let session = zenoh::open(zcfg).await.map_err(zerr)?;
        let (log, recovered) = if config.log_enabled {
            let w = LogWriter::start(LogOptions {
                dir: config.log_dir.clone(),
                max_file_bytes: config.log_max_file_bytes,
                max_file_age: Duration::from_secs_f64(config.log_max_file_age_s.max(1.0)),
                library: format!("afmfit {}", env!("CARGO_PKG_VERSION")),
                queue_capacity: config.queues.log.bound.max(1),
                compression: config.log_compression,
                ..LogOptions::default()
            });
            match w {
                Ok((w, rec)) => (Some(w), rec),
                Err(e) => {
                    let _ = session.close().await;
                    return Err(e.into());
                }
            }
        } else {
            (None, Vec::new())
        };

        let log_sender = log.as_ref().map(LogWriter::sender);
        let shared = Arc::new(Shared {
            pipeline: RwLock::new(Arc::new(config.pipeline.clone())),
            config: config.clone(),
            keys: keys.clone(),
            status: Arc::clone(&status),
            log: log_sender,
            schemas,
            outbox: publish::Outbox::new(
                session.clone(),
                Arc::clone(&status),
                config.queues.publish,
            )?,
            rights,
        });
        if let Some(log) = &shared.log {
            let mut entries = BTreeMap::new();
            entries.insert("afmfit_version".into(), env!("CARGO_PKG_VERSION").into());
            entries.insert("schema_version".into(), SCHEMA_VERSION.to_string());
            entries.insert("zenoh_version".into(), ZENOH_VERSION.into());
            entries.insert("mcap_crate_version".into(), MCAP_VERSION.into());
            entries.insert("fitter_id".into(), config.fitter_id.clone());
            entries.insert("key_prefix".into(), config.key_prefix.clone());
            entries.insert(
                "config".into(),
                serde_json::to_string(&config).unwrap_or_default(),
            );
            entries.insert("started_ns".into(), now_ns().to_string());
            let _ = log.send(LogRecord::Metadata {
                name: "afmfit".into(),
                entries,
            });
        }
        for r in &recovered {
            shared.event(
                Event::LogRecovered,
                None,
                None,
                None,
                format!(
                    "recovered {} messages from unfinished log {} into {}",
                    r.messages,
                    r.original.display(),
                    r.recovered
                        .as_ref()
                        .map_or("nothing (no MCAP header)".to_string(), |p| p
                            .display()
                            .to_string())
                ),
            );
        }

        // Fitting threads.
        let queue = Arc::new(JobQueue::new(config.queues.fit.bound));
        let n_workers = if config.workers == 0 {
            std::thread::available_parallelism().map_or(2, |n| n.get())
        } else {
            config.workers
        };
        let mut threads = Vec::new();
        for i in 0..n_workers {
            let (q, sh) = (Arc::clone(&queue), Arc::clone(&shared));
            threads.push(
                std::thread::Builder::new()
                    .name(format!("afmfit-fit-{i}"))
                    .spawn(move || work::worker(&q, &sh.status, sh.config.fitted_curve_points))?,
            );
        }
        // Intake thread.
        let (intake_tx, intake_rx) = sync_channel::<Received>(config.queues.intake.bound);
        {
            let (shared, queue) = (Arc::clone(&shared), Arc::clone(&queue));
            threads.push(
                std::thread::Builder::new()
                    .name("afmfit-intake".into())
                    .spawn(move || intake_loop(intake_rx, &shared, &queue))?,
            );
        }

        // Zenoh declarations.
        let subscriber = {
            let tx = intake_tx.clone();
            let status = Arc::clone(&status);
            // Its policy is `Block` (checked by `ServeConfig::check`).
            let waited = config.queues.intake.when_full.counter();
            session
                .declare_subscriber(keys.segments_all())
                .callback(move |sample| {
                    let payload = own_payload(sample.payload());
                    let rec = Received {
                        key: sample.key_expr().as_str().to_string(),
                        encoding: sample.encoding().to_string(),
                        payload,
                        received_ns: now_ns(),
                        stated_sender: sample
                            .attachment()
                            .and_then(|a| provenance::stated_sender(&a.to_bytes())),
                    };
                    // Count before sending: the intake thread decrements.
                    status.counters.queue_intake.fetch_add(1, Ordering::Relaxed);
                    match tx.try_send(rec) {
                        Ok(()) => {}
                        Err(TrySendError::Full(rec)) => {
                            // Backpressure, not loss: wait for room. This
                            // holds zenoh's receive thread, so the
                            // instruments' publishers slow down; every
                            // segment received reaches the log.
                            if let Some(c) = waited {
                                status.counters.bump(c, 1);
                            }
                            if tx.send(rec).is_err() {
                                status.counters.queue_intake.fetch_sub(1, Ordering::Relaxed);
                            }
                        }
                        Err(TrySendError::Disconnected(_)) => {
                            status.counters.queue_intake.fetch_sub(1, Ordering::Relaxed);
                        }
                    }
                })
                .await
                .map_err(zerr)?
        };
        let alive = session
            .liveliness()
            .declare_token(keys.fitter("alive"))
            .await
            .map_err(zerr)?;
        let mut tasks = Vec::new();
        // Status queryable.
        {
            let q = session
                .declare_queryable(keys.fitter("status"))
                .await
                .map_err(zerr)?;
            let shared = Arc::clone(&shared);
            tasks.push(tokio::spawn(async move {
                let _keep = &q;
                while let Ok(query) = q.recv_async().await {
                    let msg = status_message(&shared);
                    let body = serde_json::to_vec(&msg).unwrap_or_default();
                    let _ = query
                        .reply(query.key_expr().clone(), body)
                        .encoding(Encoding::APPLICATION_JSON)
                        .await;
                }
            }));
        }
        // Config queryable: GET → config; GET with a merge patch → apply.
        {
            let q = session
                .declare_queryable(keys.fitter("config"))
                .await
                .map_err(zerr)?;
            let shared = Arc::clone(&shared);
            tasks.push(tokio::spawn(async move {
                while let Ok(query) = q.recv_async().await {
                    let patch = query.payload().map(|p| p.to_bytes().into_owned());
                    let reply = match patch.filter(|p| !p.is_empty()) {
                        None => Ok(shared.config_json()),
                        Some(p) => {
                            apply_patch(&shared, &String::from_utf8_lossy(&p), "config queryable")
                        }
                    };
                    let _ = match reply {
                        Ok(v) => {
                            query
                                .reply(
                                    query.key_expr().clone(),
                                    serde_json::to_vec(&v).unwrap_or_default(),
                                )
                                .encoding(Encoding::APPLICATION_JSON)
                                .await
                        }
                        Err(e) => query.reply_err(e).await,
                    };
                }
            }));
        }
        // Config patches put on `config/set` are applied by one task, in
        // order, from a bounded queue: a flood of patches costs at most
        // `queues.config_patches` pending ones (the rest are refused with a
        // `config_rejected` event), never a thread or a buffer each.
        let config_sub = {
            let patches = config.queues.config_patches.bound.max(1);
            let (patch_tx, mut patch_rx) = tokio::sync::mpsc::channel::<Vec<u8>>(patches);
            let applier = Arc::clone(&shared);
            tasks.push(tokio::spawn(async move {
                while let Some(bytes) = patch_rx.recv().await {
                    let text = String::from_utf8_lossy(&bytes).into_owned();
                    let shared = Arc::clone(&applier);
                    let _ = tokio::task::spawn_blocking(move || {
                        apply_patch(&shared, &text, "config/set")
                    })
                    .await;
                }
            }));
            let shared = Arc::clone(&shared);
            session
                .declare_subscriber(keys.fitter("config/set"))
                .callback(move |sample| {
                    let payload = sample.payload();
                    if payload.len() > config::MAX_PATCH_BYTES {
                        let why = format!(
                            "patch of {} bytes, at most {}",
                            payload.len(),
                            config::MAX_PATCH_BYTES
                        );
                        config_rejected(&shared, "config/set", &why);
                        return;
                    }
                    if patch_tx.try_send(payload.to_bytes().into_owned()).is_err() {
                        let why = format!("{patches} patches already wait");
                        config_rejected(&shared, "config/set", &why);
                    }
                })
                .await
                .map_err(zerr)?
        };
        // Rates.
        {
            let status = Arc::clone(&status);
            tasks.push(tokio::spawn(async move {
                let mut t = tokio::time::interval(Duration::from_secs(1));
                loop {
                    t.tick().await;
                    status.tick();
                }
            }));
        }
        shared.event(
            Event::Started,
            None,
            None,
            None,
            format!(
                "fitter {} listening on {:?}, subscribed to {}, models {}",
                config.fitter_id,
                config.listen,
                keys.segments_all(),
                config
                    .pipeline
                    .fits
                    .iter()
                    .map(|f| f.model.key())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        );
        Ok(Daemon {
            shared,
            session,
            intake_tx: Some(intake_tx),
            subscriber: Some(subscriber),
            config_sub: Some(config_sub),
            tasks,
            threads,
            queue,
            log,
            _alive: alive,
        })
    }

    /// The current status.
    pub fn status(&self) -> crate::wire::StatusMsg {
        status_message(&self.shared)
    }

    /// The MCAP file being written, if any.
    pub fn log_file(&self) -> Option<PathBuf> {
        self.log.as_ref().and_then(|l| l.status().current_file)
    }

    /// Stops intake, fits and publishes everything already received,
    /// finishes the log and closes zenoh.
    pub async fn stop(mut self) -> Result<StopReport, DaemonError> {
        self.shared.event(
            Event::Stopping,
            None,
            None,
            None,
            "stopping: finishing queued curves and the log".into(),
        );
        // No new samples; the intake thread drains what is queued.
        if let Some(s) = self.subscriber.take() {
            let _ = s.undeclare().await;
        }
        if let Some(s) = self.config_sub.take() {
            let _ = s.undeclare().await;
        }
        self.intake_tx = None;
        let threads = std::mem::take(&mut self.threads);
        let queue = Arc::clone(&self.queue);
        tokio::task::spawn_blocking(move || {
            // The intake thread is last in the list; it ends when its
            // channel is empty and closed, then the fitters can finish.
            let mut threads = threads;
            if let Some(intake) = threads.pop() {
                let _ = intake.join();
            }
            queue.close();
            for t in threads {
                let _ = t.join();
            }
        })
        .await
        .map_err(|e| DaemonError::Zenoh(e.to_string()))?;
        // Everything fitted is queued for zenoh: send it, then stop.
        let shared = Arc::clone(&self.shared);
        tokio::task::spawn_blocking(move || shared.outbox.close())
            .await
            .map_err(|e| DaemonError::Zenoh(e.to_string()))?;
        for t in &self.tasks {
            t.abort();
        }
        let status = status_message(&self.shared);
        let log_files = match self.log.take() {
            Some(l) => tokio::task::spawn_blocking(move || l.close())
                .await
                .map_err(|e| DaemonError::Zenoh(e.to_string()))??,
            None => Vec::new(),
        };
        let _ = self.session.close().await;
        Ok(StopReport { log_files, status })
    }
}

fn status_message(shared: &Shared) -> crate::wire::StatusMsg {
    let log = shared
        .log
        .as_ref()
        .map(|l| {
            let s = l.status();
            crate::wire::LogState {
                file: s.current_file.map(|p| p.display().to_string()),
                messages_written: s.messages_written,
                messages_dropped: s.messages_dropped,
                errors: s.error_count,
                last_error: s.last_error,
                queue_depth: u64::try_from(s.queue_depth).unwrap_or(u64::MAX),
                queue_waits: s.waits,
            }
        })
        .unwrap_or_default();
    shared.status.message(&shared.keys.fitter, log)
}

/// Applies a config patch: refused with the reason (naming the setting)
/// when invalid; a patch that changes nothing is answered with the
/// pipeline in force and neither announced nor logged. Events carry the
/// patch only, never the whole pipeline (the viewer role reads events but
/// not the configuration).
fn apply_patch(shared: &Shared, patch: &str, via: &str) -> Result<serde_json::Value, String> {
    if !shared.config.allow_config_changes {
        let e = "configuration changes over zenoh are off on this fitter: start it with `afmfit serve --allow-config-changes` (or `allow_config_changes = true` in its TOML)";
        config_rejected(shared, via, e);
        return Err(e.to_string());
    }
    let current = shared.pipeline();
    match config::patch_pipeline(&current, patch) {
        Ok(new) => {
            let json = serde_json::to_value(&new).unwrap_or_default();
            if new == *current {
                return Ok(json);
            }
            if let Ok(mut p) = shared.pipeline.write() {
                *p = Arc::new(new);
            }
            shared.event(
                Event::ConfigChanged,
                None,
                None,
                None,
                format!("pipeline changed via {via}: patch {}", short(patch)),
            );
            if let Some(log) = &shared.log {
                let mut entries = BTreeMap::new();
                entries.insert("patch".into(), patch.to_string());
                entries.insert("pipeline".into(), json.to_string());
                entries.insert("time_ns".into(), now_ns().to_string());
                let _ = log.send(LogRecord::Metadata {
                    name: "afmfit_config_change".into(),
                    entries,
                });
            }
            Ok(json)
        }
        Err(e) => {
            config_rejected(shared, via, &e.to_string());
            Err(e.to_string())
        }
    }
}

/// Announces a refused config change (`config_rejected`).
fn config_rejected(shared: &Shared, via: &str, why: &str) {
    shared.event(
        Event::ConfigRejected,
        None,
        None,
        None,
        format!("config change via {via} refused: {why}"),
    );
}

/// A patch as events quote it: at most 512 bytes (cut at a char boundary).
fn short(patch: &str) -> String {
    const MAX: usize = 512;
    if patch.len() <= MAX {
        return patch.to_string();
    }
    let mut end = MAX;
    while !patch.is_char_boundary(end) {
        end -= 1;
    }
    format!("{}… ({} bytes)", &patch[..end], patch.len())
}

fn intake_loop(rx: Receiver<Received>, shared: &Arc<Shared>, queue: &JobQueue) {
    let mut assembler = Assembler::with_limits(assemble::Limits {
        max_open_bytes: shared.config.max_open_curve_bytes,
        max_instruments: shared.config.max_instruments,
        idle: Duration::from_secs_f64(shared.config.instrument_idle_s.max(1.0)),
    });
    let mut tickets = Tickets::default();
    let counters = &shared.status.counters;
    // The fit queue's policy is `ShedOldest` (checked by `ServeConfig::check`).
    let shed_counter = shared.config.queues.fit.when_full.counter();
    let mut waited_reported = 0;
    let mut last_waited_report = std::time::Instant::now();
    let mut shed_since_report = 0u64;
    let mut last_shed_report = std::time::Instant::now();
    while let Ok(r) = rx.recv() {
        let waited = counters.intake_backpressure.load(Ordering::Relaxed);
        if waited > waited_reported && last_waited_report.elapsed() >= Duration::from_secs(1) {
            shared.event(
                Event::Backpressure,
                None,
                None,
                None,
                format!(
                    "intake queue full ({} segments): {} segment(s) waited for room since the last report, so the instruments were slowed down; none was dropped",
                    shared.config.queues.intake.bound,
                    waited - waited_reported
                ),
            );
            waited_reported = waited;
            last_waited_report = std::time::Instant::now();
        }
        counters.queue_intake.fetch_sub(1, Ordering::Relaxed);
        AtomicCounters::add(&counters.segments_received, 1);
        AtomicCounters::add(&counters.bytes_received, r.payload.len() as u64);
        let enc = WireEncoding::from_mime(&r.encoding);
        // 1. Log as received.
        let mcap_encoding = enc.map_or(r.encoding.clone(), |e| e.mcap().to_string());
        let schema = (enc == Some(WireEncoding::Json)).then_some("afmfit.Segment");
        let key_instrument = shared.keys.instrument_of(&r.key).map(str::to_string);
        let reject = |why: Rejection, message: String| {
            shared.event(
                Event::Rejected(why),
                key_instrument.as_deref(),
                None,
                None,
                message,
            );
        };
        let too_big = r.payload.len() > shared.config.max_message_bytes;
        shared.log(
            format!("/{}", r.key),
            &mcap_encoding,
            schema,
            r.received_ns,
            r.payload.clone(), // a handle: the bytes are shared, not copied
        );
        // 2. Decode and check.
        let Some(enc) = enc else {
            reject(
                Rejection::UnknownEncoding,
                format!(
                    "segment on {} has encoding {:?}; use application/json or application/cbor",
                    r.key, r.encoding
                ),
            );
            continue;
        };
        if too_big {
            reject(
                Rejection::TooLarge,
                format!(
                    "segment on {} is {} bytes, more than max_message_bytes = {}",
                    r.key,
                    r.payload.len(),
                    shared.config.max_message_bytes
                ),
            );
            continue;
        }
        let msg = match SegmentMsg::decode(&r.payload, enc) {
            Ok(m) => m,
            Err(e) => {
                let why = Rejection::Decode { code: e.code() };
                reject(why, format!("segment on {}: {e}", r.key));
                continue;
            }
        };
        if key_instrument.as_deref() != Some(msg.instrument.as_str()) {
            reject(
                Rejection::KeyMismatch,
                format!(
                    "segment of instrument {:?} (curve {}) was published on {}; publish on {}",
                    msg.instrument,
                    msg.curve_id,
                    r.key,
                    shared.keys.segments(&msg.instrument)
                ),
            );
            continue;
        }
        // 3. Assemble.
        if msg.seq == 0 {
            shared.outbox.new_run(&msg.instrument);
        }
        let (assembled, notices) = assembler.accept(&msg);
        for mut n in notices {
            if n.event == Event::CalibrationChanged {
                // Who: the id the publisher states and who may publish
                // on this key (the authenticated part, under an ACL).
                n.message = format!(
                    "{}; {}",
                    n.message,
                    provenance::describe_sender(r.stated_sender.as_deref(), &r.key, &shared.rights)
                );
            }
            shared.event(
                n.event,
                Some(&n.instrument),
                n.curve_id.as_deref(),
                n.seq,
                n.message,
            );
        }
        // Forgotten instruments (idle, or evicted beyond max_instruments):
        // their ticket counters and result order go too, once every result
        // they were issued has been put out.
        for id in assembler.take_expired() {
            let issued = |stage| tickets.issued(&id, stage);
            if shared
                .outbox
                .forget_if_drained(&id, issued(Stage::Approach), issued(Stage::Final))
            {
                tickets.forget(&id);
            }
        }
        counters
            .instruments
            .store(assembler.instruments() as u64, Ordering::Relaxed);
        counters
            .open_curves
            .store(assembler.open_curves() as u64, Ordering::Relaxed);
        counters
            .open_curve_bytes
            .store(assembler.open_bytes() as u64, Ordering::Relaxed);
        let (stage, curve) = match assembled {
            Assembled::Approach(c) if shared.config.approach_results => (Stage::Approach, c),
            Assembled::Complete(c) => (Stage::Final, c),
            // Refused: counted by its notice's event (`segments_rejected`).
            Assembled::Rejected => continue,
            _ => continue,
        };
        let opts = shared.pipeline();
        let about = CurveRef::new(
            &msg.instrument,
            &msg.curve_id,
            stage,
            &curve,
            msg.seq,
            r.received_ns,
        );
        let models = opts.fits.iter().map(|f| f.model).collect();
        let outlet: Arc<dyn ticket::Outlet> = Arc::clone(shared) as _;
        let pushed = queue.push(Job {
            ticket: tickets.issue(outlet, about, models),
            curve,
            opts,
        });
        counters
            .queue_fit
            .store(pushed.len as u64, Ordering::Relaxed);
        if let Some(job) = pushed.superseded {
            AtomicCounters::add(&counters.approach_fits_coalesced, 1);
            work::coalesce(job);
        }
        for job in pushed.shed {
            if job.ticket.about().stage == Stage::Approach {
                // A preview: the final result will follow.
                AtomicCounters::add(&counters.approach_fits_coalesced, 1);
                work::coalesce(job);
                continue;
            }
            if let Some(c) = shed_counter {
                counters.bump(c, 1);
            }
            shed_since_report += 1;
            work::shed(job);
        }
        if shed_since_report > 0 && last_shed_report.elapsed() >= Duration::from_secs(1) {
            shared.event(
                Event::Overload,
                None,
                None,
                None,
                format!(
                    "fitting is behind (fit queue of {} full): {shed_since_report} curve(s) not fitted in the last {:.1} s, published with status `shed`; raw segments are all logged",
                    shared.config.queues.fit.bound,
                    last_shed_report.elapsed().as_secs_f64()
                ),
            );
            shed_since_report = 0;
            last_shed_report = std::time::Instant::now();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The versions written into every log are the ones built with.
    #[test]
    fn recorded_versions_match_the_manifest_and_the_python_pins() {
        let manifest = include_str!("../../Cargo.toml");
        assert!(manifest.contains(&format!("zenoh = {{ version = \"{ZENOH_VERSION}\"")));
        assert!(manifest.contains(&format!("mcap = {{ version = \"{MCAP_VERSION}\"")));
        let pins = include_str!("../../tests/python/requirements.txt");
        assert!(pins.contains(&format!("eclipse-zenoh=={ZENOH_VERSION}")));
    }

    /// A daemon's shared parts on a zenoh session of its own (no
    /// endpoints, no scouting: it reaches only its own subscribers), no log.
    fn local_shared() -> (Arc<Shared>, zenoh::Session) {
        use zenoh::Wait;
        let config = ServeConfig {
            listen: Vec::new(),
            log_enabled: false,
            ..ServeConfig::default()
        };
        let session = zenoh::open(config.zenoh().unwrap()).wait().unwrap();
        let status = Arc::new(Status::default());
        let shared = Arc::new(Shared {
            pipeline: RwLock::new(Arc::new(config.pipeline.clone())),
            keys: Keys::new(&config.key_prefix, &config.fitter_id),
            status: Arc::clone(&status),
            log: None,
            schemas: HashMap::new(),
            outbox: publish::Outbox::new(session.clone(), status, config.queues.publish).unwrap(),
            rights: provenance::PublishRights::default(),
            config,
        });
        (shared, session)
    }

    /// A ticket dropped on an error path (here a fitting thread that
    /// panics holding its job) is answered `skipped`, once per model, and
    /// the instrument's next curve still goes out, after it.
    #[test]
    fn a_dropped_ticket_is_answered_skipped_once_and_does_not_hold_back_the_next_curve() {
        use zenoh::Wait;
        let (shared, session) = local_shared();
        let fits = session.declare_subscriber("afm/i/fits/*").wait().unwrap();
        let mut tickets = Tickets::default();
        let mut job = |id: &str| {
            let curve = crate::synth::synthesize(&crate::synth::SynthParams::default(), 1);
            let opts = shared.pipeline();
            let models = opts.fits.iter().map(|f| f.model).collect();
            let about = CurveRef::new("i", id, Stage::Final, &curve, 0, now_ns());
            let outlet: Arc<dyn ticket::Outlet> = Arc::clone(&shared) as _;
            Job {
                ticket: tickets.issue(outlet, about, models),
                curve,
                opts,
            }
        };
        let (a, b) = (job("a"), job("b"));
        let crashed = std::thread::spawn(move || {
            let _held = a;
            panic!("a fit crashed (on purpose, in a test)");
        })
        .join();
        assert!(crashed.is_err());
        // b goes through the queue and a real fitting thread.
        let queue = JobQueue::new(4);
        queue.push(b);
        queue.close();
        work::worker(&queue, &shared.status, 10);
        shared.outbox.close();
        let got: Vec<crate::wire::FitMsg> = std::iter::from_fn(|| fits.try_recv().ok().flatten())
            .map(|s| serde_json::from_slice(&s.payload().to_bytes()).unwrap())
            .collect();
        let models = shared.pipeline().fits.len();
        let of = |id: &str| got.iter().filter(|f| f.curve_id == id).collect::<Vec<_>>();
        let (a, b) = (of("a"), of("b"));
        assert_eq!((a.len(), b.len()), (models, models), "{got:#?}");
        assert!(a.iter().all(|f| f.result.status == "skipped"
            && f.result.reason.contains("i/a: dropped without a result")));
        assert!(b.iter().all(|f| f.result.status != "skipped"), "{b:#?}");
        // In order: a's answers, then b's.
        assert!(got[..models].iter().all(|f| f.curve_id == "a"));
        let c = &shared.status.counters;
        assert_eq!(c.fits_published.load(Ordering::Relaxed), 2 * models as u64);
        assert_eq!(c.curves_completed.load(Ordering::Relaxed), 2);
    }

    #[test]
    fn keys_have_one_shape() {
        let k = Keys::new("lab/afm", "f1");
        assert_eq!(k.segments_all(), "lab/afm/*/segments");
        assert_eq!(k.instrument_of("lab/afm/i7/segments"), Some("i7"));
        assert_eq!(k.instrument_of("lab/afm/a/b/segments"), None);
        assert_eq!(k.instrument_of("other/i7/segments"), None);
        let raw = "Can not create a new TCP listener bound to tcp/127.0.0.1:7447: Address in use (os error 98) at /root/.cargo/registry/src/index/zenoh-link-tcp-1.10.2/src/unicast.rs:411.\nCan not create a new TCP listener bound to tcp/127.0.0.1:7447: Address in use (os error 98) at /root/x/src/y.rs:9.";
        let clean = zenoh_message(raw);
        assert!(!clean.contains(".rs"), "{clean}");
        assert_eq!(clean.matches("Address in use").count(), 1, "{clean}");
        for wild in [
            "lab/afm/*/segments",
            "lab/afm/**/segments",
            "lab/afm/$*/segments",
        ] {
            assert_eq!(k.instrument_of(wild), None, "{wild}");
        }
        assert_eq!(k.events(Some("*")), k.events(None));
        assert_eq!(k.events(Some("**")), k.events(None));
        assert!(!k.events(Some("a$*")).contains('$'));
        assert_eq!(k.fits("i7", "kvm"), "lab/afm/i7/fits/kvm");
        assert_eq!(k.events(None), "lab/afm/fitter/f1/events");
        assert_eq!(k.fitter("status"), "lab/afm/fitter/f1/status");
    }
}
