//! zenoh sessions on loopback for the streaming tests: a free port, the
//! runtime, a client that sees the fitter, a segment publisher the fitter
//! subscribes to.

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

/// The Python venv of the interoperability checks
/// (`target/venv-interop`, made or brought up to date by
/// `scripts/python_env.sh` with `tests/python/requirements.txt`, once per
/// test run), or `None` with a printed reason when it cannot be made
/// (no python3, no network). With `AFMFIT_REQUIRE_PYTHON=1` (CI) that is
/// a failure instead.
pub fn python_venv(test: &str) -> Option<std::path::PathBuf> {
    static MADE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"));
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
