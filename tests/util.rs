//! Shared helpers: where the shipped and the shared data live.

use std::path::PathBuf;
use std::sync::OnceLock;

/// Data shipped in the repository (`tests/data`).
pub fn shipped(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

/// The shared data directory (`../shared/data` beside the checkout), or
/// `None` with a printed reason: tests that need it skip on a fresh clone
/// without it (CI always has it).
pub fn shared(test: &str, sub: &str) -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data")
        .join(sub);
    if dir.is_dir() {
        Some(dir)
    } else {
        afmfit::testing::skip(
            test,
            &format!(
                "{} not found (needs ../shared/data beside the checkout)",
                dir.display()
            ),
        );
        None
    }
}

/// Median of a slice (sorted copy).
pub fn median(v: &[f64]) -> f64 {
    let mut s: Vec<f64> = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    }
}

/// Reads a CSV file into a vector of header → value maps.
pub fn read_table(path: &std::path::Path) -> Vec<std::collections::HashMap<String, String>> {
    let mut r = csv::Reader::from_path(path).expect("table opens");
    let headers = r.headers().expect("header").clone();
    r.records()
        .map(|rec| {
            let rec = rec.expect("row");
            headers
                .iter()
                .zip(rec.iter())
                .map(|(h, v)| (h.to_string(), v.to_string()))
                .collect()
        })
        .collect()
}

/// Parses a number field, NaN when empty.
pub fn num(s: &str) -> f64 {
    s.trim().parse().unwrap_or(f64::NAN)
}

/// A TCP port free on loopback right now (for a zenoh endpoint).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .expect("bind")
        .local_addr()
        .expect("address")
        .port()
}

/// A two-thread tokio runtime for the streaming tests.
pub fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("tokio runtime")
}

/// A client of the fitter on loopback `port` (key prefix `afm`), once it
/// sees the fitter's liveliness token (waiting at most `t`).
pub async fn connected(port: u16, t: std::time::Duration) -> afmfit::daemon::client::Client {
    let client = afmfit::daemon::client::Client::connect(&[format!("tcp/127.0.0.1:{port}")], "afm")
        .await
        .expect("client connects");
    client.wait_for_fitter(t).await.expect("fitter seen");
    client
}

/// A CBOR segment publisher for `instrument`, once the fitter subscribes
/// (waiting at most `t`).
pub async fn cbor_publisher(
    client: &afmfit::daemon::client::Client,
    instrument: &str,
    t: std::time::Duration,
) -> afmfit::daemon::client::SegmentPublisher {
    let p = client
        .segment_publisher(instrument, afmfit::wire::WireEncoding::Cbor)
        .await
        .expect("publisher");
    p.wait_matching(t).await.expect("fitter subscribed");
    p
}

/// A fitter on loopback `port` with id `id`, logging to `log_dir`, every
/// other setting its default.
pub fn fitter_config(
    port: u16,
    log_dir: &std::path::Path,
    id: &str,
) -> afmfit::daemon::ServeConfig {
    afmfit::daemon::ServeConfig {
        fitter_id: id.into(),
        listen: vec![format!("tcp/127.0.0.1:{port}")],
        log_dir: log_dir.to_path_buf(),
        ..afmfit::daemon::ServeConfig::default()
    }
}

/// The Python venv of the interoperability checks
/// (`target/venv-interop`, made or brought up to date by
/// `scripts/python_env.sh` with `tests/python/requirements.txt`, once per
/// test run), or `None` with a printed reason when it cannot be made
/// (no python3, no network). With `AFMFIT_REQUIRE_PYTHON=1` (CI) that is
/// a failure instead.
pub fn python_venv(test: &str) -> Option<PathBuf> {
    static MADE: OnceLock<bool> = OnceLock::new();
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let venv = root.join("target").join("venv-interop");
    let ok = *MADE.get_or_init(|| {
        std::process::Command::new("bash")
            .arg(root.join("scripts/python_env.sh"))
            .arg(&venv)
            .status()
            .is_ok_and(|s| s.success())
    });
    if ok {
        return Some(venv);
    }
    let require = std::env::var("AFMFIT_REQUIRE_PYTHON").is_ok_and(|v| v == "1");
    assert!(!require, "scripts/python_env.sh failed");
    afmfit::testing::skip(
        test,
        "no Python venv (scripts/python_env.sh could not make target/venv-interop)",
    );
    None
}
