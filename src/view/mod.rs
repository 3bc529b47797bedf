//! The live view: a web page showing every curve, its fits and the maps
//! filling in, for the person at the instrument. One more front end,
//! reading the same messages every client reads:
//!
//! ```text
//! fitter ──zenoh──▶ feed (callbacks → bounded queue → thread) ──▶ model ◀── connection ticker (≤ 20 frames/s, ≤ 200/s in all)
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
//!   protocol, for the Foxglove app;
//! - [`handoff`]: the lock-free queue from zenoh's threads to the view's;
//! - [`admit`]: how many browsers and connections a server takes.
//!
//! The fitter is never made to wait: zenoh's callbacks only enqueue (and
//! drop, counted, when the queue is full), and browsers read from the
//! model at their own pace; one that stops reading is dropped. Beside a
//! fitter, the view's threads run at a lower [`Priority`] than the
//! fitter's (SCHED_IDLE by default), so that serving never takes a core a
//! fit wants.

pub mod admit;
pub mod conn;
pub mod feed;
pub mod foxglove;
pub mod handoff;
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
    /// Browsers served at a time; the next is refused (HTTP 503, with
    /// the reason; counted in `/api/stats`); default 32.
    pub max_viewers: usize,
    /// Memory bounds of the model.
    pub limits: Limits,
}

impl Default for ViewOptions {
    fn default() -> Self {
        ViewOptions {
            http: SocketAddr::from(([127, 0, 0, 1], 8080)),
            allow_config: false,
            stall_timeout: Duration::from_secs(5),
            max_viewers: 32,
            limits: Limits::default(),
        }
    }
}

/// The fitter id of a liveliness key `<prefix>/fitter/<id>/alive`.
pub(crate) fn fitter_of_alive_key(key: &str) -> Option<&str> {
    key.strip_suffix("/alive")
        .and_then(|k| k.rsplit('/').next())
}

/// The scheduling priority of the view's threads beside a fitter
/// (`serve --view-priority`, `afmfit view --priority`), below the
/// fitter's so that serving browsers never takes a core a fit wants.
///
/// - [`Priority::Idle`] (the default, `idle`): Linux's `SCHED_IDLE`. The
///   view runs only on CPU time no ordinary thread wants, and a fitting
///   thread that wakes preempts it at once, so viewers add no latency to
///   fits. At the fitter's capacity the page gets next to nothing and
///   falls behind (it says so, and catches up when the load falls). The
///   price of an idle class: a view thread that held a lock a fitter's
///   thread then needed would keep it waiting until the view ran again.
///   So nothing crosses from zenoh's threads to the view's through a lock:
///   messages go through a lock-free queue the view polls ([`handoff`]).
///   What is still shared is
///   zenoh's runtime (its queues, held for instants, when the view asks a
///   fitter its status once a second) and stderr (when it logs). A nice
///   value avoids even that.
/// - [`Priority::Nice`] (`0`–`19`): an ordinary nice value. At nice 10 a
///   thread gets about a ninth of a nice-0 one's share when both want a
///   core, so the page goes on at capacity, slower; but a fit that wakes
///   can wait up to a scheduler slice (a few ms) behind it, which showed
///   in the fits' p99 (BENCHMARKS §15). `0` serves at the fitter's own
///   priority.
///
/// ```
/// use afmfit::view::Priority;
/// assert_eq!("idle".parse::<Priority>(), Ok(Priority::Idle));
/// assert_eq!("10".parse::<Priority>(), Ok(Priority::Nice(10)));
/// assert!("20".parse::<Priority>().is_err());
/// assert_eq!(Priority::default().to_string(), "idle");
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Priority {
    /// `SCHED_IDLE`: only the CPU time nothing else wants.
    #[default]
    Idle,
    /// A nice value, 0–19.
    Nice(i32),
}

impl std::str::FromStr for Priority {
    type Err = String;
    fn from_str(s: &str) -> Result<Priority, String> {
        if s.eq_ignore_ascii_case("idle") {
            return Ok(Priority::Idle);
        }
        match s.parse::<i32>() {
            Ok(n) if (0..=19).contains(&n) => Ok(Priority::Nice(n)),
            _ => Err(format!(
                "{s:?}: expected idle or a nice value 0-19 (0 = the fitter's own priority)"
            )),
        }
    }
}

impl std::fmt::Display for Priority {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Priority::Idle => f.write_str("idle"),
            Priority::Nice(n) => write!(f, "{n}"),
        }
    }
}

/// Lowers the calling thread's scheduling priority to `p` (a nice value
/// is never raised: a thread already at a higher one keeps it). Threads
/// the caller starts afterwards inherit it (Linux); that is how the view's
/// runtime, its feed and the Foxglove fan-out yield to the fitter in the
/// same process. Elsewhere than Linux it does nothing.
///
/// ```
/// afmfit::view::lower_thread_priority(afmfit::view::Priority::Nice(5)).unwrap();
/// ```
pub fn lower_thread_priority(p: Priority) -> std::io::Result<()> {
    #[cfg(target_os = "linux")]
    {
        // On Linux, PRIO_PROCESS and sched_setscheduler with a thread id
        // act on that one thread (setpriority(2), "BUGS").
        // SAFETY: gettid has no arguments and cannot fail.
        let tid = unsafe { libc::syscall(libc::SYS_gettid) } as libc::pid_t;
        match p {
            Priority::Idle => {
                let param = libc::sched_param { sched_priority: 0 };
                // SAFETY: a valid sched_param for the calling thread's id.
                if unsafe { libc::sched_setscheduler(tid, libc::SCHED_IDLE, &param) } != 0 {
                    return Err(std::io::Error::last_os_error());
                }
            }
            Priority::Nice(nice) => {
                // getpriority returns the nice value, and -1 is a valid
                // one: errno tells an error from it.
                // SAFETY: plain system calls on the calling thread's id.
                let now = unsafe {
                    *libc::__errno_location() = 0;
                    libc::getpriority(libc::PRIO_PROCESS, tid as libc::id_t)
                };
                if now == -1 && std::io::Error::last_os_error().raw_os_error() != Some(0) {
                    return Err(std::io::Error::last_os_error());
                }
                let target = nice.clamp(0, 19).max(now);
                // SAFETY: as above.
                if target != now
                    && unsafe { libc::setpriority(libc::PRIO_PROCESS, tid as libc::id_t, target) }
                        != 0
                {
                    return Err(std::io::Error::last_os_error());
                }
            }
        }
        Ok(())
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = p;
        Ok(())
    }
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
                epoch: std::time::Instant::now(),
                frames: Arc::default(),
                seats: Arc::new(admit::Seats::new(
                    opts.max_viewers,
                    "browsers",
                    "--max-viewers",
                )),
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
