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

/// Listens for SIGINT and SIGTERM from the call on, and resolves on the
/// first. The handlers are installed when this is called, not when the
/// future is first awaited: a signal that arrives in between (while the
/// fitter starts, say) is kept, and no longer kills the process unclean.
/// Call it inside the runtime.
pub fn shutdown_signal() -> impl std::future::Future<Output = ()> {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        let (int, term) = (
            signal(SignalKind::interrupt()),
            signal(SignalKind::terminate()),
        );
        async move {
            match (int, term) {
                (Ok(mut int), Ok(mut term)) => {
                    tokio::select! {
                        _ = int.recv() => {}
                        _ = term.recv() => {}
                    }
                }
                (Ok(mut one), Err(_)) | (Err(_), Ok(mut one)) => {
                    one.recv().await;
                }
                (Err(_), Err(_)) => {
                    let _ = tokio::signal::ctrl_c().await;
                }
            }
        }
    }
    #[cfg(not(unix))]
    {
        async {
            let _ = tokio::signal::ctrl_c().await;
        }
    }
}
