//! Log set-up shared by the binaries (`afmfit`, `afmfit-replay`): `tracing`
//! events to stderr, the level from `RUST_LOG` (default `warn`), colours
//! only when stderr is a terminal, so redirected logs hold no escape codes.
//!
//! ```no_run
//! afmfit::logging::init();
//! tracing::warn!("shown on stderr");
//! ```

use std::io::IsTerminal;

/// The log filter without `RUST_LOG`: afmfit's warnings, zenoh's errors
/// only.
pub const DEFAULT_FILTER: &str = "warn,zenoh=error,zenoh_transport=error,zenoh_link_tcp=error,zenoh_link_tls=error,zenoh_config=error";

/// Installs the stderr subscriber for this process (call once, first thing
/// in `main`; a second call leaves the first subscriber in place).
pub fn init() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(DEFAULT_FILTER));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        // A stderr that cannot be written (a full disk holding the
        // redirected log) must not stop a daemon: tracing-subscriber would
        // report the failed write with `eprintln!`, which panics.
        .log_internal_errors(false)
        .try_init();
}
