//! `afmfit demo`: the daemon on an embedded default, the shipped example
//! curves replayed through it over zenoh, each fit printed as it arrives,
//! and the MCAP log left behind.

use afmfit::daemon::client::Client;
use afmfit::daemon::{Daemon, ServeConfig};
use afmfit::formats::{read_bytes, ReadOptions};
use afmfit::synth::{read_truth, Truth};
use afmfit::watch::{WatchOptions, Watcher};
use afmfit::wire::{FitMsg, SegmentMsg, Stage, WireEncoding};
use afmfit::FitRow;
use anyhow::{Context, Result};
use std::collections::HashMap;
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
    /// Play an instrument instead of replaying: write the example files
    /// into a temporary folder one by one (a file every 5 × --pace-ms),
    /// and let `afmfit watch`'s watcher publish them as they complete.
    #[arg(long)]
    pub watch: bool,
}

fn free_port() -> Result<u16> {
    let l = std::net::TcpListener::bind("127.0.0.1:0").context("finding a free loopback port")?;
    Ok(l.local_addr()?.port())
}

fn si(x: Option<f64>, scale: f64, unit: &str) -> String {
    x.map_or("–".into(), |v| format!("{:.3} {unit}", v * scale))
}

/// Widths of the table's columns after the curve id: model, stage,
/// modulus, η, contact, rms, latency.
const W: [usize; 7] = [10, 8, 12, 12, 18, 10, 9];

/// One row of the demo's table: `curve` left-aligned in `w_id` characters,
/// the seven cells of [`W`] (model and stage left, numbers right), then
/// `tail`.
fn row(w_id: usize, curve: &str, cells: [&str; 7], tail: &str) -> String {
    let mut line = format!("{curve:<w_id$}");
    for (i, (cell, w)) in cells.iter().zip(W).enumerate() {
        if i < 2 {
            line.push_str(&format!(" {cell:<w$}"));
        } else {
            line.push_str(&format!(" {cell:>w$}"));
        }
    }
    line.push_str("  ");
    line.push_str(tail);
    line.trim_end().to_string()
}

/// The table's header.
fn header(w_id: usize) -> String {
    row(
        w_id,
        "curve",
        [
            "model",
            "stage",
            "Eapp or E",
            "η",
            "contact (tip pos.)",
            "rms",
            "latency",
        ],
        "status",
    )
}

/// The status cell of a fit: an approach-stage result says it is a preview
/// (fitted to the approach alone, before the retract is in: η needs the
/// force jump at the turning point, so it is left out), and every flag the
/// result carries is printed, with the reason of a failure.
fn status_cell(stage: Stage, r: &FitRow) -> String {
    let mut s = match (stage, r.is_ok()) {
        (Stage::Final, true) => r.status.clone(),
        (Stage::Final, false) => format!("{}: {}", r.status, r.reason),
        (_, true) => "preview from the approach alone (final follows)".to_string(),
        (_, false) => format!("preview {}: {}", r.status, r.reason),
    };
    if !r.flags.is_empty() {
        s.push_str(&format!(" [{}]", r.flags));
    }
    s
}

/// The line printed for one fit message.
fn fit_line(w_id: usize, f: &FitMsg) -> String {
    let r = &f.result;
    let final_ = f.stage == Stage::Final;
    let modulus = si(r.Eapp_Pa.or(r.E_Pa), 1e-3, "kPa");
    // An approach-stage η comes from the approach alone (no force jump
    // yet): not shown, the final line gives it.
    let eta = match (final_, r.eta_Pa_s) {
        (true, eta) => si(eta, 1.0, "Pa·s"),
        (false, Some(_)) => "(at final)".to_string(),
        (false, None) => "–".to_string(),
    };
    let latency_ms = f.fitted_ns.saturating_sub(f.received_ns) as f64 * 1e-6;
    row(
        w_id,
        &f.curve_id,
        [
            &r.model,
            if final_ { "final" } else { "approach" },
            &modulus,
            &eta,
            &si(r.contact_point_m, 1e6, "µm"),
            &si(r.rms_N, 1e12, "pN"),
            &format!("{latency_ms:.2} ms"),
        ],
        &status_cell(f.stage, r),
    )
}

/// The line under a synthetic curve's final fits: the values it was
/// generated with, from its file's `# truth:` line, in the modulus and η
/// columns (Eapp beside the KVM Eapp and the elastic models' E).
fn truth_line(w_id: usize, curve: &str, t: &Truth) -> String {
    row(
        w_id,
        curve,
        [
            "true",
            "(file)",
            &si(Some(t.eapp_pa), 1e-3, "kPa"),
            &si(Some(t.eta_pa_s), 1.0, "Pa·s"),
            "",
            "",
            "",
        ],
        &format!(
            "generating values (E0 {}, E1 {}, λ {})",
            si(Some(t.e0_pa), 1e-3, "kPa"),
            si(Some(t.e1_pa), 1e-3, "kPa"),
            si(Some(t.lambda_s), 1e3, "ms")
        ),
    )
}

/// Publishes `curves` as segments, `pace` apart, as an instrument would.
async fn replay_feed(
    publisher: &afmfit::daemon::client::SegmentPublisher,
    curves: &[afmfit::Curve],
    pace: Duration,
) -> Result<()> {
    let mut seq = 0;
    for c in curves {
        let id = afmfit::wire::curve_id(&c.source, c.index);
        for m in SegmentMsg::from_curve(c, "demo", &id, seq) {
            seq += 1;
            publisher.send(&m).await?;
            tokio::time::sleep(pace).await;
        }
    }
    Ok(())
}

/// Plays an instrument writing the example files into a temporary
/// folder, a file every 5 × `pace` (the JPK archive in two halves, so its
/// central directory comes last; the CSV files under a temporary name,
/// then renamed), while a watcher on the folder publishes them; until
/// `stop` (every fit printed).
async fn watch_feed(
    client: &Client,
    encoding: WireEncoding,
    pace: Duration,
    stop: tokio::sync::oneshot::Receiver<()>,
    out: &mut impl Write,
) -> Result<()> {
    let dir = std::env::temp_dir().join(format!("afmfit-demo-watch-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let folder = dir.join("instrument");
    std::fs::create_dir_all(&folder)?;
    let opts = WatchOptions {
        dirs: vec![folder.clone()],
        instrument: "demo".into(),
        state: dir.join("watch-state.json"),
        encoding,
        ..WatchOptions::default()
    };
    let watcher = Watcher::start(opts, client).await?;
    writeln!(
        out,
        "afmfit demo: an instrument writes the {} example files into {}, one every {} ms; \
         a watcher publishes each as it completes on {}",
        EXAMPLES.len(),
        folder.display(),
        5 * pace.as_millis(),
        watcher.key()
    )?;
    let instrument = async {
        for (name, bytes) in EXAMPLES {
            let path = folder.join(name);
            if name.ends_with(".csv") {
                let tmp = folder.join(format!("{name}.part"));
                std::fs::write(&tmp, bytes)?;
                std::fs::rename(&tmp, &path)?;
            } else {
                let mut f = std::fs::File::create(&path)?;
                f.write_all(&bytes[..bytes.len() / 2])?;
                f.flush()?;
                tokio::time::sleep(pace).await;
                f.write_all(&bytes[bytes.len() / 2..])?;
            }
            tokio::time::sleep(5 * pace).await;
        }
        anyhow::Ok(())
    };
    let watching = watcher.run(async {
        let _ = stop.await;
    });
    let (wrote, watched) = tokio::join!(instrument, watching);
    let _ = std::fs::remove_dir_all(&dir);
    wrote.context("the played instrument writing its files")?;
    watched?;
    Ok(())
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
    // The synthetic examples' true values, from their own header lines,
    // by curve id (`source#index`, as the segments are sent).
    let mut truths: HashMap<String, Truth> = HashMap::new();
    for (name, bytes) in EXAMPLES {
        let read = read_bytes(name, bytes, &ReadOptions::default())?;
        if let Some(t) = read_truth(bytes) {
            truths.extend(
                read.iter()
                    .map(|c| (afmfit::wire::curve_id(&c.source, c.index), t)),
            );
        }
        curves.extend(read);
    }
    let w_id = curves
        .iter()
        .map(|c| afmfit::wire::curve_id(&c.source, c.index).chars().count())
        .max()
        .unwrap_or(0)
        .max(5);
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
                super::view::beside_fitter(std::slice::from_ref(&endpoint), "afm", super::view::Beside { http: Some(http), foxglove: None, allow_config: false, priority: afmfit::view::Priority::Idle, max_viewers: 32 })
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
        let pace = Duration::from_millis(a.pace_ms);
        // The curves go out from their own future (replayed, or written as
        // files by a played instrument and published by the watcher),
        // while this one prints fits as they arrive.
        let (printed, all_printed) = tokio::sync::oneshot::channel::<()>();
        let feed = async {
            if a.watch {
                watch_feed(&client, encoding, pace, all_printed, &mut std::io::stdout()).await
            } else {
                let publisher = client.segment_publisher("demo", encoding).await?;
                publisher.wait_matching(Duration::from_secs(10)).await?;
                writeln!(std::io::stdout(),
                    "afmfit demo: replaying {} shipped curves as {} segments on {}, {} ms apart",
                    curves.len(),
                    a.encoding,
                    publisher.key(),
                    a.pace_ms
                )?;
                replay_feed(&publisher, &curves, pace).await
            }
        };
        let print = async {
            writeln!(out,
                "afmfit demo: stage approach = a preview fitted before the retract is in (η left out: it needs the \
                 retract's force jump), final = the result; true = a synthetic curve's generating values, from its file"
            )?;
            writeln!(out,
                "afmfit demo: contact = the tip position at contact in the file's own height coordinate \
                 (absolute: about 0 on the synthetic curves, 18 µm on the JPK one)"
            )?;
            writeln!(out, "{}", header(w_id))?;
            let expected = curves.len() * models;
            let mut finals = 0;
            let mut finals_of: HashMap<String, usize> = HashMap::new();
            while finals < expected {
                let Some(f) = fits.next(Duration::from_secs(20)).await else {
                    anyhow::bail!("no fit within 20 s ({finals} of {expected} final results received)");
                };
                writeln!(out, "{}", fit_line(w_id, &f))?;
                if f.stage == Stage::Final {
                    finals += 1;
                    let n = finals_of.entry(f.curve_id.clone()).or_default();
                    *n += 1;
                    if *n == models {
                        if let Some(t) = truths.get(&f.curve_id) {
                            writeln!(out, "{}", truth_line(w_id, &f.curve_id, t))?;
                        }
                    }
                }
            }
            let _ = printed.send(());
            anyhow::Ok(())
        };
        let (fed, printed) = tokio::join!(feed, print);
        printed?;
        fed?;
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
