//! `afmfit serve`: runs the daemon until SIGINT/SIGTERM.

use afmfit::daemon::{Daemon, ServeConfig};
use afmfit::mcap_log::LogCompression;
use anyhow::{Context, Result};
use std::io::Write as _;
use std::path::PathBuf;

/// Settings of `afmfit serve` (flags override the config file).
#[derive(clap::Args, Debug)]
pub struct ServeArgs {
    /// TOML configuration file (see `--print-config` for every key).
    #[arg(long, short = 'c')]
    pub config: Option<PathBuf>,
    /// Zenoh endpoint to listen on (repeatable) [default: tcp/127.0.0.1:7447,
    /// or the endpoints a --zenoh-config file names].
    #[arg(long)]
    pub listen: Vec<String>,
    /// Zenoh endpoint to connect to: a router or another peer (repeatable).
    #[arg(long)]
    pub connect: Vec<String>,
    /// Key prefix [default: afm].
    #[arg(long)]
    pub prefix: Option<String>,
    /// Fitter id [default: afmfit].
    #[arg(long)]
    pub id: Option<String>,
    /// Directory for the MCAP logs [default: afmfit-logs].
    #[arg(long)]
    pub log_dir: Option<PathBuf>,
    /// Do not write an MCAP log.
    #[arg(long)]
    pub no_log: bool,
    /// Compression of the MCAP log's chunks: none (largest files, no
    /// compression work), lz4 (fast) or zstd (smallest) [default: zstd].
    #[arg(long, value_name = "none|lz4|zstd",
          value_parser = clap::builder::PossibleValuesParser::new(LogCompression::NAMES))]
    pub log_compression: Option<String>,
    /// Fitting threads [default: one per core].
    #[arg(long)]
    pub workers: Option<usize>,
    /// Zenoh configuration file (JSON5) to start from.
    #[arg(long)]
    pub zenoh_config: Option<PathBuf>,
    /// Any zenoh setting, KEY=JSON5 (repeatable), e.g.
    /// scouting/gossip/enabled=false.
    #[arg(long = "zenoh-set", value_name = "KEY=JSON5")]
    pub zenoh_set: Vec<String>,
    /// Accept configuration changes from other zenoh peers (the `config`
    /// queryable with a patch, `config/set`); off by default: any local
    /// process could otherwise change the fit settings of later curves.
    #[arg(long)]
    pub allow_config_changes: bool,
    /// Also serve the live view's web page on this address (e.g.
    /// 127.0.0.1:8080; loopback unless another address is given).
    #[arg(long, value_name = "ADDR")]
    pub http: Option<std::net::SocketAddr>,
    /// Also serve the live topics (fits, fitted curves, events, status)
    /// over the Foxglove WebSocket protocol on this address (e.g.
    /// 127.0.0.1:8765; loopback unless another address is given).
    #[arg(long, value_name = "ADDR")]
    pub foxglove: Option<std::net::SocketAddr>,
    /// With --http: let the page change the pipeline, with the token it
    /// prints (implies --allow-config-changes).
    #[arg(long, requires = "http")]
    pub allow_config: bool,
    /// The scheduling priority of the threads serving --http and
    /// --foxglove, so that browsers never take a core a fitting thread
    /// wants (the fitter's own threads keep theirs): idle (Linux
    /// SCHED_IDLE: only CPU time nothing else wants; at the fitter's
    /// capacity the page falls behind) or a nice value 0–19 (0 = the
    /// fitter's priority).
    #[arg(long, default_value = "idle", value_name = "idle|0-19")]
    pub view_priority: afmfit::view::Priority,
    /// Browsers served at a time on --http, and Foxglove clients on
    /// --foxglove; the next one is refused with the reason (HTTP 503).
    #[arg(long, default_value_t = 32, value_name = "N", value_parser = crate::cmd::args::at_least_one)]
    pub max_viewers: usize,
    /// Print the effective configuration as TOML and exit.
    #[arg(long)]
    pub print_config: bool,
    #[command(flatten)]
    pub pipeline: crate::cmd::args::PipelineArgs,
}

/// The configuration: defaults, then the file, then the flags. Pipeline
/// flags (models, radius, …), when any is given, replace the file's
/// `[pipeline]`.
pub fn config(a: &ServeArgs, pipeline_given: bool) -> Result<ServeConfig> {
    let mut c = match &a.config {
        Some(p) => ServeConfig::from_toml_file(p)?,
        None => ServeConfig::default(),
    };
    if !a.listen.is_empty() {
        c.listen = a.listen.clone();
    }
    if !a.connect.is_empty() {
        c.connect = a.connect.clone();
    }
    if let Some(p) = &a.prefix {
        c.key_prefix = p.clone();
    }
    if let Some(id) = &a.id {
        c.fitter_id = id.clone();
    }
    if let Some(d) = &a.log_dir {
        c.log_dir = d.clone();
    }
    if a.no_log {
        c.log_enabled = false;
    }
    if let Some(name) = &a.log_compression {
        c.log_compression = name
            .parse()
            .with_context(|| format!("--log-compression {name}"))?;
    }
    if let Some(w) = a.workers {
        c.workers = w;
    }
    // The page changes settings through the fitter's config queryable, so
    // allowing it to also allows changes over zenoh.
    if a.allow_config_changes || a.allow_config {
        c.allow_config_changes = true;
    }
    if a.zenoh_config.is_some() {
        c.zenoh_config = a.zenoh_config.clone();
    }
    for kv in &a.zenoh_set {
        let (k, v) = afmfit::daemon::config::zenoh_setting(kv)?;
        c.zenoh_set.insert(k, v);
    }
    if pipeline_given {
        use afmfit::models::ModelKind;
        c.pipeline = crate::cmd::args::pipeline_options(
            &a.pipeline,
            &[ModelKind::Kvm, ModelKind::HertzPara],
        )?;
    }
    c.check()?;
    Ok(c)
}

/// Runs the daemon until a signal, then stops it cleanly.
pub fn run(a: ServeArgs, pipeline_given: bool) -> Result<()> {
    let c = config(&a, pipeline_given)?;
    if a.print_config {
        print!(
            "{}",
            toml::to_string(&c).context("writing the configuration as TOML")?
        );
        return Ok(());
    }
    let rt = super::runtime()?;
    rt.block_on(async move {
        // Listening before the start: a SIGTERM while the fitter starts
        // (recovery, zenoh, the log) stops it cleanly once it has.
        let stop = super::shutdown_signal();
        let daemon = Daemon::start(c.clone()).await?;
        note!(
            "afmfit serve: fitter {} on {:?}, segments on {}/<instrument>/segments, log {}",
            c.fitter_id,
            c.listen,
            c.key_prefix,
            daemon
                .log_file()
                .map_or("off".to_string(), |p| p.display().to_string())
        );
        if a.http.is_some() || a.foxglove.is_some() {
            // The fitter goes on without its page rather than stop unclean.
            let beside = super::view::Beside {
                http: a.http,
                foxglove: a.foxglove,
                allow_config: a.allow_config,
                priority: a.view_priority,
                max_viewers: a.max_viewers,
            };
            if let Err(e) = super::view::beside_fitter(&c.listen, &c.key_prefix, beside).await {
                note!("afmfit serve: live view not started: {e:#}");
            }
        }
        stop.await;
        note!("afmfit serve: stopping");
        let report = daemon.stop().await?;
        let s = &report.status.counters;
        note!(
            "afmfit serve: {} segments received ({} rejected), {} curves, {} fits published",
            s.segments_received,
            s.segments_rejected,
            s.curves_completed,
            s.fits_published
        );
        // The log files, one per line (not `println!`: a stdout that
        // cannot be written must not turn a clean stop into a panic).
        let mut out = std::io::stdout().lock();
        for f in &report.log_files {
            let _ = writeln!(out, "{}", f.display());
        }
        Ok(())
    })
}
