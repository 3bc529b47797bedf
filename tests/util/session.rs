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
