//! `afmfit demo`: the daemon on an embedded default, the shipped example
//! curves replayed through it over zenoh, each fit printed as it arrives,
//! and the MCAP log left behind.

use afmfit::daemon::client::Client;
use afmfit::daemon::{Daemon, ServeConfig};
use afmfit::formats::{read_bytes, ReadOptions};
use afmfit::wire::{SegmentMsg, Stage, WireEncoding};
use anyhow::{Context, Result};
use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// The shipped example data, built into the binary so the demo runs from
/// any directory.
const EXAMPLES: [(&str, &[u8]); 5] = [
    (
        "synth_001.csv",
        include_bytes!("../../examples/data/synth_001.csv"),
    ),
    (
        "synth_002.csv",
        include_bytes!("../../examples/data/synth_002.csv"),
    ),
    (
        "synth_003.csv",
        include_bytes!("../../examples/data/synth_003.csv"),
    ),
    (
        "synth_004.csv",
        include_bytes!("../../examples/data/synth_004.csv"),
    ),
    (
        "fmt-jpk-fd_spot3-0192.jpk-force",
        include_bytes!("../../tests/data/fmt-jpk-fd_spot3-0192.jpk-force"),
    ),
];

/// Settings of `afmfit demo`.
#[derive(clap::Args, Debug)]
pub struct DemoArgs {
    /// Directory for the MCAP log.
    #[arg(long, default_value = "afmfit-logs")]
    pub log_dir: PathBuf,
    /// Loopback port for the embedded zenoh peer [default: a free one].
    #[arg(long)]
    pub port: Option<u16>,
    /// Pause between segments, ms, as an instrument takes to measure them
    /// (0: as fast as possible; approach-stage results then merge into the
    /// final ones).
    #[arg(long, default_value_t = 150)]
    pub pace_ms: u64,
    /// Address of the live view's web page (loopback by default; a busy
    /// port falls back to a free one).
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub http: std::net::SocketAddr,
    /// Do not start the live view.
    #[arg(long)]
    pub no_view: bool,
    /// Encoding the segments are sent in.
    #[arg(long, default_value = "cbor", value_parser = ["json", "cbor"])]
    pub encoding: String,
}

fn free_port() -> Result<u16> {
    let l = std::net::TcpListener::bind("127.0.0.1:0").context("finding a free loopback port")?;
    Ok(l.local_addr()?.port())
}

fn si(x: Option<f64>, scale: f64, unit: &str) -> String {
    x.map_or("–".into(), |v| format!("{:.3} {unit}", v * scale))
}

/// Runs the demo.
pub fn run(a: DemoArgs) -> Result<()> {
    let port = match a.port {
        Some(p) => p,
        None => free_port()?,
    };
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let config = ServeConfig {
        fitter_id: "demo".into(),
        listen: vec![endpoint.clone()],
        log_dir: a.log_dir.clone(),
        ..ServeConfig::default()
    };
    let encoding = if a.encoding == "json" {
        WireEncoding::Json
    } else {
        WireEncoding::Cbor
    };
    let mut curves = Vec::new();
    for (name, bytes) in EXAMPLES {
        curves.extend(read_bytes(name, bytes, &ReadOptions::default())?);
    }
    let models = config.pipeline.fits.len();
    let model_names: Vec<&str> = config.pipeline.fits.iter().map(|f| f.model.key()).collect();
    let model_names = model_names.join(", ");
    super::runtime()?.block_on(async move {
        // Written with `?` so a closed pipe (`afmfit demo | head`) ends
        // the demo quietly instead of panicking.
        let mut out = std::io::stdout();
        let t0 = Instant::now();
        let daemon = Daemon::start(config).await?;
        if !a.no_view {
            // The URL is the first line printed, so it can be opened
            // before the curves arrive.
            let http = match std::net::TcpListener::bind(a.http) {
                Ok(_) => a.http,
                Err(_) => std::net::SocketAddr::new(a.http.ip(), 0),
            };
            if let Err(e) =
                super::view::beside_fitter(std::slice::from_ref(&endpoint), "afm", http, false)
                    .await
            {
                writeln!(out, "afmfit demo: live view not started: {e:#}")?;
            }
        }
        writeln!(out,
            "afmfit demo: fitter on {endpoint} (zenoh peer, loopback only), models {}",
            model_names
        )?;
        let client = Client::connect(std::slice::from_ref(&endpoint), "afm").await?;
        client.wait_for_fitter(Duration::from_secs(10)).await?;
        let fits = client.fits("*").await?;
        let publisher = client.segment_publisher("demo", encoding).await?;
        publisher.wait_matching(Duration::from_secs(10)).await?;
        writeln!(out,
            "afmfit demo: replaying {} shipped curves as {} segments on {}, {} ms apart",
            curves.len(),
            a.encoding,
            publisher.key(),
            a.pace_ms
        )?;
        writeln!(out,
            "{:<38} {:<10} {:<8} {:>12} {:>12} {:>12} {:>10} {:>8}  status",
            "curve", "model", "stage", "E/Eapp", "eta", "contact(tip)", "rms", "latency"
        )?;
        let expected = curves.len() * models;
        let pace = Duration::from_millis(a.pace_ms);
        // Segments go out from their own task, paced like an instrument,
        // while this one prints fits as they arrive.
        let sender = tokio::spawn(async move {
            let mut seq = 0;
            for c in &curves {
                let id = format!("{}#{}", c.source, c.index);
                for m in SegmentMsg::from_curve(c, "demo", &id, seq) {
                    seq += 1;
                    publisher.send(&m).await?;
                    tokio::time::sleep(pace).await;
                }
            }
            anyhow::Ok(())
        });
        let mut finals = 0;
        while finals < expected {
            let Some(f) = fits.next(Duration::from_secs(20)).await else {
                anyhow::bail!("no fit within 20 s ({finals} of {expected} final results received)");
            };
            if f.stage == Stage::Final {
                finals += 1;
            }
            let r = &f.result;
            let modulus = r.Eapp_Pa.or(r.E_Pa);
            // An approach-stage η comes from the approach alone (no force
            // jump yet): not shown, the final line gives it.
            let eta = if f.stage == Stage::Final { r.eta_Pa_s } else { None };
            let latency_ms = f.fitted_ns.saturating_sub(f.received_ns) as f64 * 1e-6;
            writeln!(out,
                "{:<38} {:<10} {:<8} {:>12} {:>12} {:>12} {:>10} {:>6.2}ms  {}{}",
                f.curve_id,
                r.model,
                if f.stage == Stage::Final { "final" } else { "approach" },
                si(modulus, 1e-3, "kPa"),
                si(eta, 1.0, "Pa·s"),
                si(r.contact_point_m, 1e6, "µm"),
                si(r.rms_N, 1e12, "pN"),
                latency_ms,
                if f.stage == Stage::Final { r.status.clone() } else { format!("{} (preview)", r.status) },
                match (r.is_ok(), r.flags.is_empty()) {
                    (false, _) => format!(": {}", r.reason),
                    (true, true) => String::new(),
                    (true, false) => format!(" [{}]", r.flags),
                }
            )?;
        }
        sender.await??;
        let status = client.status("demo").await.map_err(anyhow::Error::msg)?;
        if !a.no_view && std::io::stdout().is_terminal() {
            writeln!(out, "afmfit demo: all fits in; the page stays open, Ctrl-C stops the fitter and finishes the log")?;
            super::shutdown_signal().await;
        }
        client.close().await;
        let report = daemon.stop().await?;
        writeln!(out,
            "afmfit demo: {} segments, {} curves, {} fits in {:.2} s; latency p50 {:.2} ms, p99 {:.2} ms",
            status.counters.segments_received,
            report.status.counters.curves_completed,
            report.status.counters.fits_published,
            t0.elapsed().as_secs_f64(),
            status.latency.p50_ms,
            status.latency.p99_ms
        )?;
        // The hint runs as printed, from wherever this binary is.
        let exe = std::env::current_exe()
            .map(|p| p.display().to_string())
            .unwrap_or_else(|_| "afmfit".into());
        for f in &report.log_files {
            writeln!(out, "afmfit demo: MCAP log written to {}", f.display())?;
            writeln!(out, "             (inspect: {exe} log {}, or {exe} view {})", f.display(), f.display())?;
        }
        Ok(())
    })
}
