//! The other side of the daemon's keys, for the replay tool, `afmfit demo`
//! and tests: publish segments, receive fits, ask for status, change the
//! configuration. Any zenoh client in any language can do the same with
//! the schemas in `schemas/`; this is the Rust convenience.

use super::{DaemonError, Keys};
use crate::wire::{EventMsg, FitMsg, SegmentMsg, StatusMsg, WireEncoding};
use std::time::{Duration, Instant};
use zenoh::bytes::Encoding;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::qos::CongestionControl;
use zenoh::sample::Sample;

fn zerr(e: impl std::fmt::Display) -> DaemonError {
    DaemonError::Zenoh(e.to_string())
}

/// A zenoh peer session that connects to the given endpoints; it listens
/// nowhere and does not scout.
pub struct Client {
    session: zenoh::Session,
    prefix: String,
}

impl Client {
    /// Connects to `endpoints` (e.g. `tcp/127.0.0.1:7447`) under key
    /// prefix `prefix`.
    pub async fn connect(endpoints: &[String], prefix: &str) -> Result<Client, DaemonError> {
        Self::open(Self::config_for(endpoints)?, prefix).await
    }

    /// [`Client::connect`] from a zenoh configuration file (JSON5: TLS
    /// certificates, credentials, …), with `settings` (key, JSON5 value)
    /// applied last. `endpoints`, when not empty, replace the file's
    /// connect endpoints; the file decides listening and scouting.
    ///
    /// ```no_run
    /// # async fn f() -> Result<(), afmfit::daemon::DaemonError> {
    /// use afmfit::daemon::client::Client;
    /// let file = std::path::Path::new("peer-tls.json5");
    /// let set = [("transport/link/tls/root_ca_certificate".to_string(), "\"ca.pem\"".to_string())];
    /// let client = Client::connect_configured(&[], "afm", Some(file), &set).await?;
    /// # Ok(()) }
    /// ```
    pub async fn connect_configured(
        endpoints: &[String],
        prefix: &str,
        file: Option<&std::path::Path>,
        settings: &[(String, String)],
    ) -> Result<Client, DaemonError> {
        let mut c = match file {
            None => Self::config_for(endpoints)?,
            Some(file) => {
                let mut c = zenoh::Config::from_file(file)
                    .map_err(|e| zerr(format!("zenoh config {}: {e}", file.display())))?;
                if !endpoints.is_empty() {
                    let list = crate::daemon::config::json_list(endpoints);
                    c.insert_json5("connect/endpoints", &list).map_err(zerr)?;
                }
                c
            }
        };
        for (k, v) in settings {
            c.insert_json5(k, v)
                .map_err(|e| zerr(format!("{k} = {v}: {e}")))?;
        }
        Self::open(c, prefix).await
    }

    /// The configuration of [`Client::connect`].
    fn config_for(endpoints: &[String]) -> Result<zenoh::Config, DaemonError> {
        let mut c = zenoh::Config::default();
        let list = crate::daemon::config::json_list(endpoints);
        for (k, v) in [
            ("mode", "\"peer\"".to_string()),
            ("listen/endpoints", "[]".to_string()),
            ("connect/endpoints", list),
            ("scouting/multicast/enabled", "false".to_string()),
        ] {
            c.insert_json5(k, &v).map_err(zerr)?;
        }
        Ok(c)
    }

    /// Opens a session with a zenoh configuration of the caller's (TLS
    /// certificates, a zenoh config file, …) under key prefix `prefix`.
    pub async fn open(config: zenoh::Config, prefix: &str) -> Result<Client, DaemonError> {
        let session = zenoh::open(config).await.map_err(zerr)?;
        Ok(Client {
            session,
            prefix: prefix.to_string(),
        })
    }

    /// The zenoh session.
    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }

    /// The key prefix (e.g. `afm`).
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// Waits until a fitter's liveliness token is visible; returns the
    /// fitter ids seen. Errors after `timeout`.
    pub async fn wait_for_fitter(&self, timeout: Duration) -> Result<Vec<String>, DaemonError> {
        let t0 = Instant::now();
        let key = format!("{}/fitter/*/alive", self.prefix);
        loop {
            let replies = self
                .session
                .liveliness()
                .get(&key)
                .timeout(Duration::from_millis(500))
                .await
                .map_err(zerr)?;
            let mut ids = Vec::new();
            while let Ok(r) = replies.recv_async().await {
                if let Ok(s) = r.result() {
                    let k = s.key_expr().as_str();
                    if let Some(id) = k.strip_suffix("/alive").and_then(|k| k.rsplit('/').next()) {
                        ids.push(id.to_string());
                    }
                }
            }
            if !ids.is_empty() {
                return Ok(ids);
            }
            if t0.elapsed() > timeout {
                return Err(DaemonError::Zenoh(format!(
                    "no fitter alive on {key} after {:.1} s",
                    timeout.as_secs_f64()
                )));
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }

    /// A publisher for one instrument's segments.
    pub async fn segment_publisher(
        &self,
        instrument: &str,
        encoding: WireEncoding,
    ) -> Result<SegmentPublisher, DaemonError> {
        let key = Keys::new(&self.prefix, "-").segments(instrument);
        let publisher = self
            .session
            .declare_publisher(key.clone())
            .congestion_control(CongestionControl::Block)
            // Sent at once, not held for a batch: a segment is the
            // instrument's latest data.
            .express(true)
            .await
            .map_err(zerr)?;
        Ok(SegmentPublisher {
            publisher,
            encoding,
            key,
            sender: format!(
                "{}{}",
                super::provenance::SENDER_ATTACHMENT_PREFIX,
                self.session.zid()
            ),
        })
    }

    /// Publishes `event` on `<prefix>/<instrument>/events` (the
    /// instrument of the event; without one, or with one that is not a
    /// valid id, on the events key of fitter `event.fitter`), as JSON:
    /// how a client such as `afmfit watch` reports a problem with its own
    /// input where the fitter's events go.
    pub async fn publish_event(&self, event: &EventMsg) -> Result<(), DaemonError> {
        let key = Keys::new(&self.prefix, &event.fitter).events(event.instrument.as_deref());
        let bytes = serde_json::to_vec(event).map_err(zerr)?;
        self.session
            .put(key, bytes)
            .encoding(Encoding::APPLICATION_JSON)
            .await
            .map_err(zerr)
    }

    /// Subscribes to the fits of `instrument` (`*` for all).
    pub async fn fits(&self, instrument: &str) -> Result<FitStream, DaemonError> {
        let key = format!("{}/{instrument}/fits/*", self.prefix);
        let sub = self.session.declare_subscriber(key).await.map_err(zerr)?;
        Ok(FitStream { sub })
    }

    /// Subscribes to the events of `instrument` (`*` for all, including
    /// the fitters' own, which are under `fitter/<id>`).
    pub async fn events(&self, instrument: &str) -> Result<EventStream, DaemonError> {
        let key = if instrument == "*" {
            format!("{}/**/events", self.prefix)
        } else {
            format!("{}/{instrument}/events", self.prefix)
        };
        let sub = self.session.declare_subscriber(key).await.map_err(zerr)?;
        Ok(EventStream { sub })
    }

    async fn query(&self, key: String, payload: Option<String>) -> Result<Vec<u8>, String> {
        let mut get = self.session.get(&key).timeout(Duration::from_secs(5));
        if let Some(p) = payload {
            get = get.payload(p).encoding(Encoding::APPLICATION_JSON);
        }
        let replies = get.await.map_err(|e| e.to_string())?;
        match replies.recv_async().await {
            Ok(r) => match r.result() {
                Ok(s) => Ok(s.payload().to_bytes().into_owned()),
                Err(e) => Err(String::from_utf8_lossy(&e.payload().to_bytes()).into_owned()),
            },
            Err(_) => Err(format!("no reply on {key}")),
        }
    }

    /// The status of fitter `fitter`.
    pub async fn status(&self, fitter: &str) -> Result<StatusMsg, String> {
        let bytes = self
            .query(Keys::new(&self.prefix, fitter).fitter("status"), None)
            .await?;
        serde_json::from_slice(&bytes).map_err(|e| e.to_string())
    }

    /// Applies a JSON merge patch to fitter `fitter`'s pipeline (empty:
    /// just read it); returns the pipeline now in force, or the refusal.
    pub async fn configure(&self, fitter: &str, patch: &str) -> Result<serde_json::Value, String> {
        let payload = (!patch.is_empty()).then(|| patch.to_string());
        let bytes = self
            .query(Keys::new(&self.prefix, fitter).fitter("config"), payload)
            .await?;
        serde_json::from_slice(&bytes).map_err(|e| e.to_string())
    }

    /// Closes the session.
    pub async fn close(self) {
        let _ = self.session.close().await;
    }
}

/// Publishes one instrument's segments (congestion control: block, so
/// nothing is dropped on the way).
pub struct SegmentPublisher {
    publisher: zenoh::pubsub::Publisher<'static>,
    encoding: WireEncoding,
    key: String,
    /// Attachment of every put: `zid=<this session's zenoh id>`, so the
    /// fitter can say who sent a calibration change
    /// ([`super::provenance`]).
    sender: String,
}

impl SegmentPublisher {
    /// Waits until some subscriber (a fitter) matches the key.
    pub async fn wait_matching(&self, timeout: Duration) -> Result<(), DaemonError> {
        let t0 = Instant::now();
        loop {
            if self
                .publisher
                .matching_status()
                .await
                .map_err(zerr)?
                .matching()
            {
                return Ok(());
            }
            if t0.elapsed() > timeout {
                return Err(DaemonError::Zenoh(format!(
                    "nobody subscribes to {} after {:.1} s",
                    self.key,
                    timeout.as_secs_f64()
                )));
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }

    /// Encodes and publishes a segment.
    pub async fn send(&self, msg: &SegmentMsg) -> Result<(), DaemonError> {
        self.send_raw(msg.encode(self.encoding), self.encoding.mime())
            .await
    }

    /// Publishes bytes as they are, with the given zenoh encoding string
    /// (for byte-exact replay of a log).
    pub async fn send_raw(&self, bytes: Vec<u8>, encoding: &str) -> Result<(), DaemonError> {
        self.publisher
            .put(bytes)
            .encoding(Encoding::from(encoding.to_string()))
            .attachment(self.sender.as_str())
            .await
            .map_err(zerr)
    }

    /// The key segments go to.
    pub fn key(&self) -> &str {
        &self.key
    }
}

/// Fit messages as they arrive.
pub struct FitStream {
    sub: Subscriber<FifoChannelHandler<Sample>>,
}

impl FitStream {
    /// The next fit, or `None` after `timeout` without one. Messages that
    /// do not decode are skipped with a warning.
    pub async fn next(&self, timeout: Duration) -> Option<FitMsg> {
        loop {
            let s = tokio::time::timeout(timeout, self.sub.recv_async())
                .await
                .ok()?
                .ok()?;
            match serde_json::from_slice(&s.payload().to_bytes()) {
                Ok(m) => return Some(m),
                Err(e) => tracing::warn!("fit on {} does not decode: {e}", s.key_expr()),
            }
        }
    }
}

/// Event messages as they arrive.
pub struct EventStream {
    sub: Subscriber<FifoChannelHandler<Sample>>,
}

impl EventStream {
    /// The next event, or `None` after `timeout` without one.
    pub async fn next(&self, timeout: Duration) -> Option<EventMsg> {
        loop {
            let s = tokio::time::timeout(timeout, self.sub.recv_async())
                .await
                .ok()?
                .ok()?;
            if let Ok(m) = serde_json::from_slice(&s.payload().to_bytes()) {
                return Some(m);
            }
        }
    }
}
