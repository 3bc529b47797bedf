//! `afmfit view`: the live view's web page, fed by a running fitter over
//! zenoh, by a recorded MCAP log (`afmfit view LOG.mcap`), or by
//! instrument files fitted here (`afmfit view FILE|DIR...`). Also the
//! page beside the fitter of `afmfit serve --http` and `afmfit demo`.

use afmfit::daemon::client::Client;
use afmfit::formats::ReadOptions;
use afmfit::models::ModelKind;
use afmfit::view::foxglove::{Foxglove, FoxgloveOptions};
use afmfit::view::model::Mode;
use afmfit::view::{offline, View, ViewOptions};
use anyhow::{Context, Result};
use std::io::Write;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

/// Settings of `afmfit view`.
#[derive(clap::Args, Debug)]
pub struct ViewArgs {
    /// Nothing: a live fitter over zenoh. One `.mcap` file: a recorded
    /// session (with a time slider). Instrument files or directories:
    /// fitted here with the pipeline options below, then shown.
    pub inputs: Vec<PathBuf>,
    #[command(flatten)]
    pub zenoh: crate::cmd::args::ClientArgs,
    /// Address of the web page. Loopback by default; any other address
    /// (e.g. 0.0.0.0:8080) serves the lab network and must be given here.
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub http: SocketAddr,
    /// Live only: also serve the fitter's topics over the Foxglove
    /// WebSocket protocol on this address (e.g. 127.0.0.1:8765, Foxglove's
    /// default; loopback unless another address is given), for the
    /// Foxglove app ("Open connection", Foxglove WebSocket).
    #[arg(long, value_name = "ADDR")]
    pub foxglove: Option<SocketAddr>,
    /// Let the page change the fitter's pipeline, with the token printed
    /// at start (read-only otherwise).
    #[arg(long)]
    pub allow_config: bool,
    /// A browser that stops reading (8 frames unacknowledged) for this long
    /// (s) is disconnected and counted.
    #[arg(long, default_value_t = 5.0)]
    pub stall_timeout_s: f64,
    /// Browsers served at a time (and, with --foxglove, Foxglove clients
    /// at a time); the next one is refused with the reason.
    #[arg(long, default_value_t = 32, value_name = "N", value_parser = crate::cmd::args::at_least_one)]
    pub max_viewers: usize,
    /// Live only: the scheduling priority this process runs at, so that
    /// a view on the fitter's machine yields the cores to the fitter:
    /// idle (Linux SCHED_IDLE: only CPU time nothing else wants) or a nice
    /// value 0–19 (0 keeps the priority it was started with).
    #[arg(long, default_value = "idle", value_name = "idle|0-19")]
    pub priority: afmfit::view::Priority,
    #[command(flatten)]
    pub pipeline: crate::cmd::args::PipelineArgs,
}

fn options(
    http: SocketAddr,
    allow_config: bool,
    stall_timeout_s: f64,
    max_viewers: usize,
) -> ViewOptions {
    ViewOptions {
        http,
        allow_config,
        stall_timeout: Duration::from_secs_f64(stall_timeout_s.clamp(0.1, 3600.0)),
        max_viewers,
        ..ViewOptions::default()
    }
}

/// Prints the URL (first line of stdout) and, with config changes
/// allowed, what the token is for.
fn announce(view: &View, what: &str) -> Result<()> {
    print_line(&format!("afmfit view: {} ({what})", view.url()?));
    Ok(())
}

/// Prints a URL line on stdout. A stdout that cannot be written (a reader
/// that went away) is logged, not an error: the server goes on serving.
fn print_line(line: &str) {
    let mut out = std::io::stdout();
    if let Err(e) = writeln!(out, "{line}").and_then(|()| out.flush()) {
        tracing::warn!("could not print {line:?}: {e}");
    }
}

/// Runs `afmfit view` until SIGINT/SIGTERM.
pub fn run(a: ViewArgs) -> Result<()> {
    let opts = options(a.http, a.allow_config, a.stall_timeout_s, a.max_viewers);
    if !a.http.ip().is_loopback() {
        tracing::warn!(
            "serving the view on {} (not loopback): anyone on that network can see it",
            a.http
        );
    }
    let recording = a.inputs.len() == 1
        && a.inputs[0]
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("mcap"));
    if a.inputs.is_empty() {
        // Before the runtime: its threads (and zenoh's) inherit it.
        if let Err(e) = afmfit::view::lower_thread_priority(a.priority) {
            tracing::warn!("the view's priority could not be lowered: {e}");
        }
    }
    let rt = super::runtime()?;
    rt.block_on(async move {
        if a.inputs.is_empty() {
            let mut view = View::bind(
                &opts,
                Mode::Live {
                    endpoints: a.zenoh.connect.clone(),
                },
            )
            .await
            .with_context(|| format!("binding the web page to {}", a.http))?;
            let endpoints = a.zenoh.endpoints();
            let client = Arc::new(
                a.zenoh
                    .client()
                    .await
                    .with_context(|| format!("connecting to the fitter at {endpoints:?}"))?,
            );
            view.attach(Arc::clone(&client), &a.zenoh.prefix).await?;
            announce(&view, &format!("live, fitter at {endpoints:?}"))?;
            let _foxglove = match a.foxglove {
                Some(addr) => {
                    Some(foxglove(client, &a.zenoh.prefix, addr, a.max_viewers).await?)
                }
                None => None,
            };
            view.run(super::shutdown_signal()).await?;
        } else if a.foxglove.is_some() {
            anyhow::bail!(
                "--foxglove serves a live fitter; for a recording or files, open the MCAP log in Foxglove (examples/foxglove/)"
            );
        } else if recording {
            let path = a.inputs[0].clone();
            let view = View::bind(
                &opts,
                Mode::Recording {
                    path: path.display().to_string(),
                },
            )
            .await
            .with_context(|| format!("binding the web page to {}", a.http))?;
            let n = offline::load_recording(&path, &view.model())
                .with_context(|| format!("reading {}", path.display()))?;
            announce(&view, &format!("{n} fits recorded in {}", path.display()))?;
            view.run(super::shutdown_signal()).await?;
        } else {
            let pipeline = crate::cmd::args::pipeline_options(
                &a.pipeline,
                &[ModelKind::Kvm, ModelKind::HertzPara],
            )?;
            let files = offline::expand(&a.inputs)?;
            let view = View::bind(
                &opts,
                Mode::Files {
                    paths: a.inputs.iter().map(|p| p.display().to_string()).collect(),
                },
            )
            .await
            .with_context(|| format!("binding the web page to {}", a.http))?;
            announce(&view, &format!("fitting {} files", files.len()))?;
            let model = view.model();
            std::thread::Builder::new()
                .name("afmfit-view-files".into())
                .spawn(move || {
                    offline::fit_files(&files, &pipeline, &ReadOptions::default(), &model)
                })?;
            view.run(super::shutdown_signal()).await?;
        }
        Ok(())
    })
}

/// Starts a Foxglove WebSocket server on `addr` over `client`, for at
/// most `max_clients` clients at a time, and prints its URL (`afmfit
/// foxglove: ws://…`).
async fn foxglove(
    client: Arc<Client>,
    prefix: &str,
    addr: SocketAddr,
    max_clients: usize,
) -> Result<Foxglove> {
    if !addr.ip().is_loopback() {
        tracing::warn!(
            "serving Foxglove on {addr} (not loopback): anyone on that network can see the fits"
        );
    }
    let opts = FoxgloveOptions {
        addr,
        max_clients,
        ..FoxgloveOptions::default()
    };
    let fox = Foxglove::start(client, prefix, opts)
        .await
        .with_context(|| format!("serving Foxglove on {addr}"))?;
    print_line(&format!(
        "afmfit foxglove: {} (Foxglove WebSocket, live topics under /{prefix})",
        fox.url()
    ));
    Ok(fox)
}

/// What [`beside_fitter`] serves, and how.
#[derive(Debug, Clone, Copy)]
pub struct Beside {
    /// The page's address, if any.
    pub http: Option<SocketAddr>,
    /// The Foxglove server's address, if any.
    pub foxglove: Option<SocketAddr>,
    /// Whether the page may change the pipeline (with the token).
    pub allow_config: bool,
    /// The view threads' scheduling priority.
    pub priority: afmfit::view::Priority,
    /// Browsers (and Foxglove clients) served at a time.
    pub max_viewers: usize,
}

/// The page (`b.http`) and the Foxglove server (`b.foxglove`) beside a fitter
/// in the same process (`serve --http/--foxglove`, `demo`): one zenoh
/// client of the fitter's own loopback `listen` endpoint. Binds, prints
/// the URLs first (the page's first), and serves until the process ends.
///
/// All of it runs on its own runtime in its own thread at `priority`
/// ([`afmfit::view::lower_thread_priority`]): its workers, the
/// feed thread and the Foxglove fan-out inherit it, so that serving
/// browsers never takes a core a fitting thread wants (the fitter's
/// threads keep their priority; zenoh's runtime was started by the
/// fitter's session before this and keeps its own).
pub async fn beside_fitter(listen: &[String], prefix: &str, b: Beside) -> Result<()> {
    let priority = b.priority;
    // A fitter listening on every interface is reached on loopback here.
    let endpoints: Vec<String> = listen
        .iter()
        .map(|e| e.replace("0.0.0.0", "127.0.0.1").replace("[::]", "[::1]"))
        .collect();
    let prefix = prefix.to_string();
    let (ready, started) = tokio::sync::oneshot::channel::<Result<()>>();
    std::thread::Builder::new()
        .name("afmfit-view".into())
        .spawn(move || {
            if let Err(e) = afmfit::view::lower_thread_priority(priority) {
                tracing::warn!("live view: its priority could not be lowered: {e}");
            }
            let rt = match tokio::runtime::Builder::new_multi_thread()
                .worker_threads(1)
                .enable_all()
                .thread_name("afmfit-view")
                .build()
            {
                Ok(rt) => rt,
                Err(e) => {
                    let _ = ready.send(Err(e.into()));
                    return;
                }
            };
            rt.block_on(async move {
                match serve_beside(&endpoints, &prefix, b).await {
                    Ok(foxglove) => {
                        let _ = ready.send(Ok(()));
                        // Serves as long as the process runs.
                        let _foxglove = foxglove;
                        std::future::pending::<()>().await;
                    }
                    Err(e) => {
                        let _ = ready.send(Err(e));
                    }
                }
            });
        })?;
    started
        .await
        .context("the live view's thread ended before it served")?
}

/// Starts what [`beside_fitter`] serves; the Foxglove server it returns
/// serves as long as it is kept (the page serves on its own task).
async fn serve_beside(endpoints: &[String], prefix: &str, b: Beside) -> Result<Option<Foxglove>> {
    let client = Arc::new(
        Client::connect(endpoints, prefix)
            .await
            .with_context(|| format!("connecting to the fitter at {endpoints:?}"))?,
    );
    if let Some(http) = b.http {
        let mut view = View::bind(
            &options(http, b.allow_config, 5.0, b.max_viewers),
            Mode::Live {
                endpoints: endpoints.to_vec(),
            },
        )
        .await
        .with_context(|| format!("binding the web page to {http}"))?;
        view.attach(Arc::clone(&client), prefix).await?;
        announce(&view, "live view of this fitter")?;
        tokio::spawn(async move {
            if let Err(e) = view.run(std::future::pending()).await {
                tracing::error!("live view: {e}");
            }
        });
    }
    Ok(match b.foxglove {
        Some(addr) => Some(foxglove(client, prefix, addr, b.max_viewers).await?),
        None => None,
    })
}
