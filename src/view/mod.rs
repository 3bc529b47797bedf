//! The live view: a web page showing every curve, its fits and the maps
//! filling in, for the person at the instrument. One more front end,
//! reading the same messages every client reads:
//!
//! ```text
//! fitter ──zenoh──▶ feed (callbacks → bounded queue → thread) ──▶ model ◀── connection ticker (≤ 20 frames/s)
//!                                                                             │ bounded queue (2 frames)
//! MCAP log / files ──offline──────────────────────────────────────▶ model     ▼
//!                                                                        WebSocket ──▶ browser
//! ```
//!
//! - [`model`]: what is shown (curves, maps, fitters, events), bounded;
//! - [`feed`]: the zenoh side of a live view;
//! - [`offline`]: a recorded MCAP log, or instrument files fitted here;
//! - [`conn`]: one browser connection's frames and their coalescing;
//! - [`server`]: the routes, the embedded page and the security checks;
//! - [`foxglove`]: the same live topics over the Foxglove WebSocket
//!   protocol, for the Foxglove app.
//!
//! The fitter is never made to wait: zenoh's callbacks only enqueue (and
//! drop, counted, when the queue is full), and browsers read from the
//! model at their own pace; one that stops reading is dropped.

pub mod conn;
pub mod feed;
pub mod foxglove;
pub mod model;
pub mod offline;
pub mod server;

use model::{Limits, Mode, Model};
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Why the view could not start or serve.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ViewError {
    /// Zenoh refused (bad endpoint, …).
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// The HTTP address could not be bound or served.
    #[error("http: {0}")]
    Http(std::io::Error),
    /// A thread could not be started.
    #[error("thread: {0}")]
    Thread(std::io::Error),
    /// The recording or the files could not be read.
    #[error("{0}")]
    Source(String),
    /// No random token could be had from the operating system.
    #[error("random token: {0}")]
    Random(String),
}

/// Settings of a view's web server.
#[derive(Debug, Clone)]
pub struct ViewOptions {
    /// Address to serve on; default `127.0.0.1:8080` (loopback only).
    pub http: SocketAddr,
    /// Whether the page may change the fitter's pipeline (with the token);
    /// default false (read-only).
    pub allow_config: bool,
    /// A browser whose queue stays full this long is dropped; default 5 s.
    pub stall_timeout: Duration,
    /// Memory bounds of the model.
    pub limits: Limits,
}

impl Default for ViewOptions {
    fn default() -> Self {
        ViewOptions {
            http: SocketAddr::from(([127, 0, 0, 1], 8080)),
            allow_config: false,
            stall_timeout: Duration::from_secs(5),
            limits: Limits::default(),
        }
    }
}

/// The fitter id of a liveliness key `<prefix>/fitter/<id>/alive`.
pub(crate) fn fitter_of_alive_key(key: &str) -> Option<&str> {
    key.strip_suffix("/alive")
        .and_then(|k| k.rsplit('/').next())
}

/// 128 random bits from the OS, as 32 hex digits.
pub fn new_token() -> Result<String, ViewError> {
    let mut b = [0u8; 16];
    getrandom::fill(&mut b).map_err(|e| ViewError::Random(e.to_string()))?;
    Ok(b.iter().map(|x| format!("{x:02x}")).collect())
}

/// A bound view server, not serving yet: [`View::addr`] and
/// [`View::url`] are known, so the caller can print them first.
pub struct View {
    listener: tokio::net::TcpListener,
    state: server::AppState,
    _feed: Option<feed::Feed>,
}

impl View {
    /// Binds `opts.http` and makes an empty model for `mode`. Must run
    /// inside a tokio runtime.
    pub async fn bind(opts: &ViewOptions, mode: Mode) -> Result<View, ViewError> {
        let listener = tokio::net::TcpListener::bind(opts.http)
            .await
            .map_err(ViewError::Http)?;
        let token: Arc<str> = new_token()?.into();
        let session = new_token()?[..12].to_string();
        let model = Arc::new(Mutex::new(Model::new(session, mode, opts.limits)));
        Ok(View {
            listener,
            state: server::AppState {
                model,
                client: None,
                allow_config: opts.allow_config,
                token,
                stall_timeout: opts.stall_timeout,
                loopback: opts.http.ip().is_loopback(),
            },
            _feed: None,
        })
    }

    /// Feeds the view from a fitter over zenoh through `client` (which a
    /// [`foxglove::Foxglove`] server may share), keys under `prefix`.
    pub async fn attach(&mut self, client: Arc<Client>, prefix: &str) -> Result<(), ViewError> {
        self._feed = Some(feed::start(Arc::clone(&client), prefix, self.model()).await?);
        self.state.client = Some(client);
        Ok(())
    }

    /// The state model (offline sources write into it).
    pub fn model(&self) -> Arc<Mutex<Model>> {
        Arc::clone(&self.state.model)
    }

    /// The address served.
    pub fn addr(&self) -> Result<SocketAddr, ViewError> {
        self.listener.local_addr().map_err(ViewError::Http)
    }

    /// The URL to open; it carries the token when config changes are
    /// allowed.
    pub fn url(&self) -> Result<String, ViewError> {
        let token = self.state.allow_config.then_some(&*self.state.token);
        Ok(server::url(self.addr()?, token))
    }

    /// Serves until `shutdown` resolves.
    pub async fn run(
        self,
        shutdown: impl std::future::Future<Output = ()> + Send + 'static,
    ) -> Result<(), ViewError> {
        let View {
            listener,
            state,
            _feed,
        } = self;
        let out = server::run(listener, state, shutdown).await;
        drop(_feed);
        out
    }
}

use crate::daemon::client::Client;
