//! `afmfit-replay`: publishes recorded datasets over zenoh as an instrument
//! would: MCAP logs written by `afmfit serve` (segments byte for byte, on
//! their recorded keys), any instrument file afmfit reads, or synthetic
//! curves; at recorded speed, ×N, at a fixed curve rate, or as fast as the
//! fitter takes them. On request it waits for the fits, checks them
//! against a batch table, and reports loss and latency (the streaming
//! benchmark).

mod source;

use afmfit::daemon::client::Client;
use afmfit::formats::ReadOptions;
use afmfit::wire::{FitMsg, SegmentMsg, Stage, WireEncoding};
use anyhow::{bail, Context, Result};
use clap::Parser;
use source::{Encode, Input, Outgoing, OutgoingCurve};
use std::collections::{HashMap, HashSet};
use std::io::Write;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Replays AFM force curves over zenoh to an afmfit fitter.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    /// What to replay: MCAP logs (`.mcap`), instrument files (any format
    /// `afmfit fit` reads), folders of them (searched recursively, in
    /// sorted order; a file in one that cannot be read is skipped with its
    /// reason and the exit status is 1), or `synth:N[:POINTS]` synthetic
    /// curves.
    #[arg(required = true)]
    inputs: Vec<String>,
    /// Zenoh endpoint of the fitter (or a router), repeatable [default:
    /// tcp/127.0.0.1:7447, or the endpoints a --zenoh-config file names].
    #[arg(long)]
    connect: Vec<String>,
    /// Zenoh configuration file (JSON5) to start from: TLS certificates,
    /// credentials; it then also decides listening and scouting.
    #[arg(long)]
    zenoh_config: Option<PathBuf>,
    /// Any zenoh setting, KEY=JSON5 (repeatable), applied last.
    #[arg(long = "zenoh-set", value_name = "KEY=JSON5")]
    zenoh_set: Vec<String>,
    /// Key prefix.
    #[arg(long, default_value = "afm")]
    prefix: String,
    /// Instrument id for files and synthetic curves (MCAP segments keep
    /// their recorded key).
    #[arg(long, default_value = "replay")]
    instrument: String,
    /// Encoding for files and synthetic curves.
    #[arg(long, default_value = "cbor", value_parser = ["json", "cbor"])]
    encoding: String,
    /// Pace: `recorded` (each segment after its measured duration, or the
    /// recorded gaps of a log), a factor (`10` = ten times faster), or `max`.
    #[arg(long, default_value = "recorded")]
    speed: String,
    /// Fixed rate in curves per second instead of `--speed` (approach at
    /// i/RATE, the rest of the curve half a period later).
    #[arg(long)]
    rate: Option<f64>,
    /// Curves to send, by ordinal over all inputs: `0-9,12,20-`.
    #[arg(long)]
    curves: Option<String>,
    /// With `--speed max` and `--wait`: at most this many curves sent and
    /// not yet answered by a final fit (so "max" is as fast as the fitter
    /// takes them); 0 = no limit.
    #[arg(long, default_value_t = 256)]
    window: usize,
    /// Keep replaying the inputs (as new curves) for this many seconds.
    #[arg(long)]
    duration: Option<f64>,
    /// First sequence number (0 tells the fitter a new run starts).
    #[arg(long, default_value_t = 0)]
    first_seq: u64,
    /// Wait for every curve's final fits and report loss and latency.
    #[arg(long)]
    wait: bool,
    /// Compare the final fits with a table written by `afmfit fit -o
    /// TABLE.jsonl` (every field but fit_time_s, to the last bit); implies
    /// --wait. Exit status 1 on any difference.
    #[arg(long)]
    expect: Option<PathBuf>,
    /// Write every fit received, one JSON object per line (with
    /// `replay_sent_ns` and `replay_received_ns` added).
    #[arg(long)]
    results_out: Option<PathBuf>,
    /// Seconds to wait for the fitter and for results.
    #[arg(long, default_value_t = 30.0)]
    timeout: f64,
    /// Spring constant (N/m) for files that lack it.
    #[arg(long)]
    spring_constant: Option<f64>,
    /// Sensitivity (m/V) for files that lack it.
    #[arg(long)]
    sensitivity: Option<f64>,
    /// Soak mode: after every N-th segment also send a bad one (cycling
    /// through truncated CBOR, malformed JSON, a wrong schema version and an
    /// unknown encoding); the good curves are unaffected. The report counts
    /// them (`bad_sent`) beside the fitter's `segments_rejected`.
    #[arg(long, value_name = "N")]
    bad_every: Option<u64>,
    /// Print nothing per curve.
    #[arg(long, short = 'q')]
    quiet: bool,
}

enum Pace {
    Recorded(f64),
    Max,
    Rate(f64),
}

/// A received fit with its arrival time.
struct Got {
    fit: FitMsg,
    at: Instant,
    /// Wall clock at arrival, ns since the Unix epoch.
    at_ns: u64,
}

fn percentiles(mut v: Vec<f64>) -> serde_json::Value {
    if v.is_empty() {
        return serde_json::Value::Null;
    }
    v.sort_by(f64::total_cmp);
    let p = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    serde_json::json!({
        "count": v.len(), "p50_ms": p(0.5), "p90_ms": p(0.9), "p99_ms": p(0.99),
        "max_ms": v[v.len() - 1],
    })
}

/// mimalloc, as the daemon: the replay shares the cores with the fitter in
/// the streaming benchmark.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> std::process::ExitCode {
    afmfit::logging::init();
    let args = Args::parse();
    let rt = match tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("afmfit-replay: {e}");
            return std::process::ExitCode::FAILURE;
        }
    };
    match rt.block_on(run(args)) {
        Ok(true) => std::process::ExitCode::SUCCESS,
        Ok(false) => std::process::ExitCode::from(1),
        Err(e) => {
            eprintln!("afmfit-replay: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}

/// Returns Ok(false) when a check failed.
async fn run(a: Args) -> Result<bool> {
    let pace = match (a.rate, a.speed.as_str()) {
        (Some(r), _) if r > 0.0 => Pace::Rate(r),
        (Some(r), _) => bail!("--rate {r}: must be positive"),
        (None, "recorded") => Pace::Recorded(1.0),
        (None, "max") => Pace::Max,
        (None, s) => match s.parse::<f64>() {
            Ok(f) if f > 0.0 => Pace::Recorded(f),
            _ => bail!("--speed {s:?}: use recorded, max or a positive factor"),
        },
    };
    let encoding = if a.encoding == "json" {
        WireEncoding::Json
    } else {
        WireEncoding::Cbor
    };
    let read = ReadOptions {
        spring_constant: a.spring_constant,
        sensitivity: a.sensitivity,
    };
    let enc = Encode {
        instrument: &a.instrument,
        read: &read,
    };
    // Everything to send, as (curve, messages to encode, delays) or recorded bytes.
    let mut plan: Vec<Planned> = Vec::new();
    let specs = source::expand_folders(&a.inputs)?;
    let mut unreadable: Vec<String> = Vec::new();
    for (spec, in_folder) in &specs {
        let input = match source::read_input(spec, &a.prefix, enc.read) {
            Ok(input) => input,
            // A file found in a folder: skipped with its reason, the rest
            // sent (the exit status says so at the end).
            Err(e) if *in_folder => {
                eprintln!("afmfit-replay: skipped: {e:#}");
                unreadable.push(spec.clone());
                continue;
            }
            Err(e) => return Err(e),
        };
        match input {
            Input::Curves(curves) => {
                for (oc, msgs, delays) in source::from_curves(&curves, &enc) {
                    plan.push(Planned::Encode(oc, msgs, delays));
                }
            }
            Input::Recorded(curves) => plan.extend(curves.into_iter().map(Planned::Recorded)),
        }
    }
    if let Some(sel) = &a.curves {
        let ranges = source::parse_selection(sel)?;
        plan = plan
            .into_iter()
            .enumerate()
            .filter(|(i, _)| ranges.iter().any(|(lo, hi)| i >= lo && i <= hi))
            .map(|(_, p)| p)
            .collect();
    }
    if plan.is_empty() {
        bail!("nothing to send");
    }
    if a.duration.is_some() && plan.iter().any(|p| matches!(p, Planned::Recorded(_))) {
        bail!("--duration repeats curves under new ids, which needs re-encoding: use instrument files or synth:N, not MCAP logs");
    }
    let wait = a.wait || a.expect.is_some();
    let timeout = Duration::from_secs_f64(a.timeout);

    let settings = a
        .zenoh_set
        .iter()
        .map(|kv| afmfit::daemon::config::zenoh_setting(kv))
        .collect::<Result<Vec<_>, _>>()?;
    let connect = if a.connect.is_empty() && a.zenoh_config.is_none() {
        // Where `afmfit serve` listens by default.
        vec![afmfit::daemon::config::DEFAULT_LISTEN.to_string()]
    } else {
        a.connect.clone()
    };
    let client =
        Client::connect_configured(&connect, &a.prefix, a.zenoh_config.as_deref(), &settings)
            .await?;
    let fitters = client.wait_for_fitter(timeout).await?;
    let models = match client.configure(&fitters[0], "").await {
        Ok(cfg) => cfg
            .get("fits")
            .and_then(|f| f.as_array())
            .map_or(1, |f| f.len().max(1)),
        Err(e) => bail!("asking fitter {} for its configuration: {e}", fitters[0]),
    };
    // Receiver task.
    let received: Arc<Mutex<Vec<Got>>> = Arc::default();
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let finals_seen = Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let receiver = if wait || a.results_out.is_some() {
        let stream = client.fits("*").await?;
        let (received, stop, seen) = (
            Arc::clone(&received),
            Arc::clone(&stop),
            Arc::clone(&finals_seen),
        );
        Some(tokio::spawn(async move {
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                if let Some(fit) = stream.next(Duration::from_millis(200)).await {
                    if fit.stage == Stage::Final {
                        seen.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    }
                    if let Ok(mut r) = received.lock() {
                        r.push(Got {
                            fit,
                            at: Instant::now(),
                            at_ns: afmfit::daemon::now_ns(),
                        });
                    }
                }
            }
        }))
    } else {
        None
    };
    // One publisher per key.
    let mut publishers: HashMap<String, afmfit::daemon::client::SegmentPublisher> = HashMap::new();
    let mut sent_at: HashMap<u64, Instant> = HashMap::new();
    let mut sent_ns: HashMap<u64, u64> = HashMap::new();
    let mut curves_sent: Vec<(String, String, u64)> = Vec::new();
    let mut segments = 0u64;
    let mut bad_sent = 0u64;
    let mut bytes = 0u64;
    let mut seq = a.first_seq;
    let t0 = Instant::now();
    let mut next_time = 0.0f64;
    let mut round = 0u64;
    'outer: loop {
        for p in &plan {
            if let Some(d) = a.duration {
                if t0.elapsed().as_secs_f64() >= d {
                    break 'outer;
                }
            }
            let (oc, out) = match p {
                Planned::Recorded(oc) => (oc.clone(), oc.segments.clone()),
                Planned::Encode(oc, msgs, delays) => {
                    let mut oc = oc.clone();
                    if round > 0 {
                        oc.curve_id = format!("{}@{round}", oc.curve_id);
                    }
                    let out = msgs
                        .iter()
                        .zip(delays)
                        .map(|(m, d)| {
                            let mut m: SegmentMsg = m.clone();
                            m.curve_id = oc.curve_id.clone();
                            m.seq = seq;
                            seq += 1;
                            Outgoing {
                                key: format!("{}/{}/segments", a.prefix, m.instrument),
                                bytes: m.encode(encoding),
                                encoding: encoding.mime().to_string(),
                                delay_s: *d,
                                completes: m.completes_curve(),
                                seq: m.seq,
                            }
                        })
                        .collect();
                    (oc, out)
                }
            };
            if matches!(pace, Pace::Max) && wait && a.window > 0 {
                // As fast as the fitter takes them: bounded curves in flight.
                let t_wait = Instant::now();
                while curves_sent.len()
                    > a.window + finals_seen.load(std::sync::atomic::Ordering::Relaxed) / models
                {
                    if t_wait.elapsed() > timeout {
                        bail!(
                            "no final fits for {:.0} s with {} curves in flight",
                            a.timeout,
                            a.window
                        );
                    }
                    tokio::time::sleep(Duration::from_micros(500)).await;
                }
            }
            let n = out.len().max(1);
            for (k, o) in out.into_iter().enumerate() {
                // Pacing.
                let target = match pace {
                    Pace::Max => None,
                    Pace::Recorded(f) => {
                        next_time += o.delay_s / f;
                        Some(next_time)
                    }
                    Pace::Rate(r) => {
                        let i = curves_sent.len() as f64;
                        Some((i + 0.5 * k as f64 / n as f64) / r)
                    }
                };
                if let Some(t) = target {
                    let wait_s = t - t0.elapsed().as_secs_f64();
                    if wait_s > 0.0 {
                        tokio::time::sleep(Duration::from_secs_f64(wait_s)).await;
                    }
                }
                if !publishers.contains_key(&o.key) {
                    let inst = o
                        .key
                        .strip_prefix(&format!("{}/", a.prefix))
                        .and_then(|k| k.strip_suffix("/segments"))
                        .unwrap_or(&a.instrument)
                        .to_string();
                    let p = client.segment_publisher(&inst, encoding).await?;
                    p.wait_matching(timeout).await?;
                    publishers.insert(o.key.clone(), p);
                }
                let publisher = &publishers[&o.key];
                bytes += o.bytes.len() as u64;
                let completes = o.completes;
                let s = o.seq;
                if a.bad_every.is_some_and(|n| n > 0 && segments % n == n - 1) {
                    let (bytes, enc) = bad_message(bad_sent, &o.bytes);
                    publisher.send_raw(bytes, enc).await?;
                    bad_sent += 1;
                }
                publisher.send_raw(o.bytes, &o.encoding).await?;
                sent_at.insert(s, Instant::now());
                sent_ns.insert(s, afmfit::daemon::now_ns());
                segments += 1;
                if completes && !a.quiet && !wait {
                    println!("sent {} ({})", oc.curve_id, oc.instrument);
                }
            }
            curves_sent.push((oc.instrument.clone(), oc.curve_id.clone(), oc.curve_index));
        }
        round += 1;
        if a.duration.is_none() {
            break;
        }
    }
    let send_s = t0.elapsed().as_secs_f64();
    eprintln!(
        "afmfit-replay: sent {} curves ({segments} segments, {:.1} MB) in {send_s:.2} s",
        curves_sent.len(),
        bytes as f64 / 1e6
    );
    let mut ok = true;
    let mut report = serde_json::json!({
        "curves_sent": curves_sent.len(), "segments_sent": segments, "bytes_sent": bytes,
        "send_s": send_s, "models": models, "bad_sent": bad_sent,
        "files_unreadable": unreadable.len(),
    });
    if !unreadable.is_empty() {
        ok = false;
        eprintln!(
            "afmfit-replay: {} file(s) in the folders given could not be read and were skipped: {}",
            unreadable.len(),
            unreadable.join(", ")
        );
    }
    if let Some(task) = receiver {
        // Wait for every curve's final fits (or the timeout).
        let want = curves_sent.len() * models;
        let deadline = Instant::now() + timeout;
        loop {
            let finals = received
                .lock()
                .map(|r| r.iter().filter(|g| g.fit.stage == Stage::Final).count())
                .unwrap_or(0);
            if (!wait && Instant::now() > deadline) || finals >= want || Instant::now() > deadline {
                break;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        let _ = task.await;
        let got = std::mem::take(&mut *received.lock().map_err(|_| anyhow::anyhow!("lock"))?);
        let total_s = t0.elapsed().as_secs_f64();
        let finals: Vec<&Got> = got.iter().filter(|g| g.fit.stage == Stage::Final).collect();
        let have: HashSet<(String, String)> = finals
            .iter()
            .map(|g| (g.fit.instrument.clone(), g.fit.curve_id.clone()))
            .collect();
        let missing: Vec<&(String, String, u64)> = curves_sent
            .iter()
            .filter(|(i, c, _)| !have.contains(&(i.clone(), c.clone())))
            .collect();
        let latency = |stage: Stage| {
            got.iter()
                .filter(|g| g.fit.stage == stage)
                .filter_map(|g| {
                    sent_at
                        .get(&g.fit.seq)
                        .map(|t| g.at.duration_since(*t).as_secs_f64() * 1e3)
                })
                .collect::<Vec<f64>>()
        };
        let failed = finals.iter().filter(|g| !g.fit.result.is_ok()).count();
        report["fits_received"] = got.len().into();
        report["finals_received"] = finals.len().into();
        report["finals_expected"] = want.into();
        report["curves_missing"] = missing.len().into();
        report["fits_not_ok"] = failed.into();
        report["total_s"] = total_s.into();
        report["curves_per_s"] = (curves_sent.len() as f64 / send_s.max(1e-9)).into();
        report["latency_final"] = percentiles(latency(Stage::Final));
        report["latency_approach"] = percentiles(latency(Stage::Approach));
        if let Ok(st) = client.status(&fitters[0]).await {
            report["fitter_segments_received"] = st.counters.segments_received.into();
            report["fitter_segments_rejected"] = st.counters.segments_rejected.into();
            report["fitter_seq_gaps"] = st.counters.seq_gaps.into();
            report["fitter_approach_fits_coalesced"] = st.counters.approach_fits_coalesced.into();
            report["fitter_segments_dropped"] = st.counters.segments_dropped.into();
            report["fitter_curves_shed"] = st.counters.curves_shed.into();
            report["fitter_log_messages_dropped"] = st.log.messages_dropped.into();
            report["fitter_log_errors"] = st.log.errors.into();
            report["fitter_log_queue_waits"] = st.log.queue_waits.into();
            // Inside the fitter: from the completing segment's arrival to
            // its fit being handed to zenoh, over the fitter's most recent
            // fits (the rest of latency_final is zenoh both ways and the
            // replay itself).
            report["fitter_latency"] = serde_json::to_value(&st.latency).unwrap_or_default();
        }
        if !a.quiet {
            for g in &finals {
                let r = &g.fit.result;
                println!(
                    "{} {} {}: {} {}",
                    g.fit.instrument,
                    g.fit.curve_id,
                    r.model,
                    r.status,
                    r.Eapp_Pa
                        .or(r.E_Pa)
                        .map_or(r.reason.clone(), |e| format!("{e:.1} Pa"))
                );
            }
        }
        if wait && !missing.is_empty() {
            ok = false;
            eprintln!(
                "afmfit-replay: {} of {} curves got no final fit within {:.0} s, e.g. {:?}",
                missing.len(),
                curves_sent.len(),
                a.timeout,
                missing.first()
            );
        }
        if let Some(path) = &a.results_out {
            let mut f = std::io::BufWriter::new(
                std::fs::File::create(path)
                    .with_context(|| format!("creating {}", path.display()))?,
            );
            // Each fit as received, plus when this process sent the
            // segment that triggered it and when the fit arrived (wall
            // clock, ns): with the fitter's received_ns and fitted_ns this
            // splits the latency into transport in, fitting, transport out.
            for g in &got {
                let mut v = serde_json::to_value(&g.fit)?;
                v["replay_sent_ns"] = sent_ns.get(&g.fit.seq).copied().into();
                v["replay_received_ns"] = g.at_ns.into();
                serde_json::to_writer(&mut f, &v)?;
                writeln!(f)?;
            }
            f.flush()?;
        }
        if let Some(path) = &a.expect {
            let (checked, diffs) = compare(path, &finals)?;
            report["expect_checked"] = checked.into();
            report["expect_differences"] = diffs.len().into();
            for d in diffs.iter().take(20) {
                eprintln!("afmfit-replay: differs from {}: {d}", path.display());
            }
            if !diffs.is_empty() || checked == 0 {
                ok = false;
            }
            eprintln!(
                "afmfit-replay: {checked} final fits compared with {}: {} differences",
                path.display(),
                diffs.len()
            );
        }
    }
    println!("{report}");
    client.close().await;
    Ok(ok)
}

/// The `k`-th bad message of a soak run, made from a good payload.
fn bad_message(k: u64, good: &[u8]) -> (Vec<u8>, &'static str) {
    match k % 4 {
        0 => (good[..good.len() / 2].to_vec(), "application/cbor"),
        1 => (b"{\"schema_version\": 1, \"instrument\": ".to_vec(), "application/json"),
        2 => (
            br#"{"schema_version": 99, "instrument": "replay", "curve_id": "x", "curve_index": 0, "segment_index": 0, "kind": "approach", "seq": 0}"#.to_vec(),
            "application/json",
        ),
        _ => (b"not a segment".to_vec(), "text/plain"),
    }
}

/// A curve to send: recorded bytes, or messages to encode at send time.
enum Planned {
    Recorded(OutgoingCurve),
    Encode(OutgoingCurve, Vec<SegmentMsg>, Vec<f64>),
}

/// Compares final fits with a batch table (JSON lines): every field of the
/// fit except `fit_time_s`, as JSON values (f64 round trip is exact).
fn compare(path: &std::path::Path, finals: &[&Got]) -> Result<(usize, Vec<String>)> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut rows: HashMap<(String, u64, String), serde_json::Map<String, serde_json::Value>> =
        HashMap::new();
    for (i, line) in text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
    {
        let v: serde_json::Value = serde_json::from_str(line).with_context(|| {
            format!(
                "{}:{}: not JSON (use afmfit fit -o TABLE.jsonl)",
                path.display(),
                i + 1
            )
        })?;
        let serde_json::Value::Object(m) = v else {
            continue;
        };
        let key = (
            m.get("source")
                .and_then(|s| s.as_str())
                .unwrap_or("")
                .to_string(),
            m.get("curve").and_then(|s| s.as_u64()).unwrap_or(0),
            m.get("model")
                .and_then(|s| s.as_str())
                .unwrap_or("")
                .to_string(),
        );
        rows.insert(key, m);
    }
    let mut diffs = Vec::new();
    let mut checked = 0;
    for g in finals {
        let f = &g.fit;
        let key = (
            f.source.clone().unwrap_or_default(),
            f.curve_index,
            f.result.model.clone(),
        );
        let Some(row) = rows.get(&key) else {
            diffs.push(format!("{key:?}: not in the table"));
            continue;
        };
        checked += 1;
        let serde_json::Value::Object(got) = serde_json::to_value(&f.result)? else {
            continue;
        };
        for (k, v) in got {
            if k == "fit_time_s" {
                continue;
            }
            let table = row.get(&k).unwrap_or(&serde_json::Value::Null);
            if table != &v {
                diffs.push(format!("{key:?} {k}: fitter {v}, table {table}"));
            }
        }
    }
    Ok((checked, diffs))
}
