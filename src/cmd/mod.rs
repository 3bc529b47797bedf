//! The binary's subcommands, one file each, and what they share: the
//! arguments and their conversion (`args`), the pictures (`plots`), the
//! tokio runtime and the shutdown signal of the streaming ones (`serve`,
//! `demo`, `log`, `view`, `watch`).

pub mod args;
pub mod demo;
pub mod export;
pub mod fit;
pub mod info;
pub mod log;
pub mod plots;
pub mod profile;
pub mod serve;
pub mod synth;
pub mod view;
pub mod watch;

/// A multi-thread tokio runtime (zenoh refuses the current-thread one).
pub fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    Ok(tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .thread_name("afmfit-tokio")
        .build()?)
}

/// Resolves on SIGINT or SIGTERM.
pub async fn shutdown_signal() {
    let ctrl_c = tokio::signal::ctrl_c();
    #[cfg(unix)]
    {
        let mut term =
            match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(t) => t,
                Err(_) => {
                    let _ = ctrl_c.await;
                    return;
                }
            };
        tokio::select! {
            _ = ctrl_c => {}
            _ = term.recv() => {}
        }
    }
    #[cfg(not(unix))]
    {
        let _ = ctrl_c.await;
    }
}
