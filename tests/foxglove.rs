//! Foxglove, with real parts: `afmfit serve --foxglove` as its own process
//! and a client that speaks the Foxglove WebSocket protocol
//! (`foxglove.websocket.v1`: serverInfo, advertise, subscribe,
//! unsubscribe, binary message data); a slow client beside a fitter in
//! this process; and the shipped layout (`examples/foxglove/afmfit.json`)
//! against a log written by a real fitter.

use super::util::{
    cbor_publisher, connected, finals_per_curve, fitter_config, free_port, runtime, Serve, Wait,
};
use super::view::map_curves;
use afmfit::view::foxglove::{Foxglove, FoxgloveOptions, FoxgloveStats, SUBPROTOCOL};
use afmfit::wire::{FitMsg, SegmentMsg, Stage, StatusMsg};
use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use std::collections::HashMap;
use std::io::{BufRead, BufReader};
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::Message;

const T: Duration = Duration::from_secs(40);

type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// What a Foxglove server sent.
#[derive(Debug)]
enum Got {
    /// A JSON control message (`serverInfo`, `advertise`, `status`, …).
    Op(Value),
    /// A message-data frame: subscription id, receive time (ns), payload.
    Data(u32, u64, Vec<u8>),
}

/// A Foxglove protocol client: the channels advertised so far, by topic.
struct FoxClient {
    ws: Ws,
    channels: HashMap<String, Value>,
}

impl FoxClient {
    /// Connects to `url` asking for the Foxglove subprotocol; checks the
    /// server agreed to it and that its first message is `serverInfo`.
    async fn connect(url: &str) -> FoxClient {
        let mut req = url.into_client_request().unwrap();
        req.headers_mut()
            .insert("Sec-WebSocket-Protocol", SUBPROTOCOL.parse().unwrap());
        let (ws, resp) = tokio_tungstenite::connect_async(req).await.unwrap();
        assert_eq!(
            resp.headers()
                .get("sec-websocket-protocol")
                .map(|h| h.to_str().unwrap()),
            Some(SUBPROTOCOL)
        );
        let mut c = FoxClient {
            ws,
            channels: HashMap::new(),
        };
        match c.next().await {
            Got::Op(v) => {
                assert_eq!(v["op"], json!("serverInfo"), "{v}");
                assert!(v["name"].as_str().unwrap().starts_with("afmfit"), "{v}");
                assert!(v["capabilities"].is_array(), "{v}");
            }
            g => panic!("first message {g:?}, not serverInfo"),
        }
        c
    }

    /// The next message (advertised channels remembered).
    async fn next(&mut self) -> Got {
        loop {
            let m = tokio::time::timeout(T, self.ws.next())
                .await
                .expect("a message within the timeout")
                .expect("the connection open")
                .unwrap();
            match m {
                Message::Text(t) => {
                    let v: Value = serde_json::from_str(t.as_str()).unwrap();
                    if v["op"] == json!("advertise") {
                        for ch in v["channels"].as_array().unwrap() {
                            let topic = ch["topic"].as_str().unwrap().to_string();
                            self.channels.insert(topic, ch.clone());
                        }
                    }
                    return Got::Op(v);
                }
                Message::Binary(b) => {
                    assert_eq!(b[0], 0x01, "opcode of message data");
                    let sub = u32::from_le_bytes(b[1..5].try_into().unwrap());
                    let t = u64::from_le_bytes(b[5..13].try_into().unwrap());
                    return Got::Data(sub, t, b[13..].to_vec());
                }
                _ => {}
            }
        }
    }

    /// Reads until `topic` is advertised; its channel.
    async fn channel(&mut self, topic: &str) -> Value {
        while !self.channels.contains_key(topic) {
            self.next().await;
        }
        self.channels[topic].clone()
    }

    async fn send(&mut self, v: Value) {
        self.ws
            .send(Message::Text(v.to_string().into()))
            .await
            .unwrap();
    }

    /// Sends `subscribe` and waits until the server has applied it: the
    /// protocol has no acknowledgement, so a second subscription to a
    /// channel that does not exist follows, and the server's `status`
    /// refusing it (ops are applied in order) says the first is in force.
    /// Data frames read meanwhile are returned.
    async fn subscribe_applied(&mut self, subscribe: Value) -> Vec<Got> {
        self.send(subscribe).await;
        self.send(json!({"op": "subscribe", "subscriptions": [
            {"id": 424_242, "channelId": 987_654_321u32}
        ]}))
        .await;
        let mut frames = Vec::new();
        loop {
            match self.next().await {
                Got::Op(v) if v["op"] == json!("status") => return frames,
                g @ Got::Data(..) => frames.push(g),
                Got::Op(_) => {}
            }
        }
    }
}

/// Streams `curves` as instrument `inst` through publisher `p`, sequence
/// numbers from `seq`.
async fn send_curves(
    p: &afmfit::daemon::client::SegmentPublisher,
    inst: &str,
    curves: &[(afmfit::curve::Curve, String)],
    seq: &mut u64,
) {
    for (c, id) in curves {
        for m in SegmentMsg::from_curve(c, inst, id, *seq) {
            *seq += 1;
            p.send(&m).await.unwrap();
        }
    }
}

/// `afmfit serve --foxglove`: a Foxglove client subscribes to the KVM fits
/// channel and receives each curve's fit exactly as the zenoh message (the
/// schema advertised is `afmfit.Fit`'s JSON Schema); the fitter's status
/// comes once a second on its own channel; after `unsubscribe` no more
/// fits come.
#[test]
fn a_foxglove_client_receives_the_fits_of_the_zenoh_messages() {
    let port = free_port();
    let mut fitter = Serve::on(port)
        .id("fx")
        .args(&["--no-log", "--workers", "2", "--foxglove", "127.0.0.1:0"])
        .spawn();
    let url = foxglove_url(&mut fitter);
    assert!(url.starts_with("ws://127.0.0.1:"), "{url}");
    let curves = map_curves(4, 2, 700);
    let rt = runtime();
    rt.block_on(async {
        let mut fox = FoxClient::connect(&url).await;
        let client = connected(port, T).await;
        let fits = client.fits("fx1").await.unwrap();
        let p = cbor_publisher(&client, "fx1", T).await;
        let mut seq = 0;
        // The first curve makes the channels appear.
        send_curves(&p, "fx1", &curves[..1], &mut seq).await;
        let ch = fox.channel("/afm/fx1/fits/kvm").await;
        assert_eq!(ch["encoding"], json!("json"));
        assert_eq!(ch["schemaName"], json!("afmfit.Fit"));
        assert_eq!(ch["schemaEncoding"], json!("jsonschema"));
        let schema: Value = serde_json::from_str(ch["schema"].as_str().unwrap()).unwrap();
        assert_eq!(schema["title"], json!("afmfit.Fit"));
        assert!(schema["properties"]["Eapp_Pa"].is_object(), "{schema}");
        let status = fox.channel("/afm/fitter/fx/status").await;
        assert_eq!(status["schemaName"], json!("afmfit.Status"));
        let early = fox
            .subscribe_applied(json!({"op": "subscribe", "subscriptions": [
                {"id": 7, "channelId": ch["id"]},
                {"id": 8, "channelId": status["id"]},
            ]}))
            .await;
        // Before the next curves: statuses, or a late fit of the first
        // curve (still in flight when the subscription took effect).
        let first = curves[0].1.clone();
        for g in &early {
            if let Got::Data(7, _, payload) = g {
                let f: FitMsg = serde_json::from_slice(payload).unwrap();
                assert_eq!(f.curve_id, first, "only the first curve's fits yet");
            } else {
                assert!(matches!(g, Got::Data(8, ..)), "{g:?}");
            }
        }
        // Then the others, while subscribed.
        send_curves(&p, "fx1", &curves[1..], &mut seq).await;
        let zenoh = finals_per_curve(&fits, curves.len() * 2, Wait::quiet(T)).await;
        let mut got: HashMap<String, FitMsg> = HashMap::new();
        let mut statuses = 0;
        let t0 = Instant::now();
        while got.len() < curves.len() - 1 || statuses == 0 {
            assert!(t0.elapsed() < T, "{} fits, {statuses} statuses", got.len());
            match fox.next().await {
                Got::Data(7, t_ns, payload) => {
                    let f: FitMsg = serde_json::from_slice(&payload).unwrap();
                    assert_eq!(f.result.model, "kvm");
                    assert!(t_ns >= f.received_ns, "receive time {t_ns} before the fit");
                    if f.stage == Stage::Final && f.curve_id != first {
                        got.insert(f.curve_id.clone(), f);
                    }
                }
                Got::Data(8, _, payload) => {
                    let s: StatusMsg = serde_json::from_slice(&payload).unwrap();
                    assert_eq!(s.fitter, "fx");
                    statuses += 1;
                }
                Got::Data(sub, ..) => panic!("a frame for subscription {sub}"),
                Got::Op(v) => assert_ne!(v["op"], json!("status"), "{v}"),
            }
        }
        for (_, id) in &curves[1..] {
            let want = &zenoh[&(id.clone(), "kvm".to_string())];
            assert_eq!(&got[id], want, "curve {id}: Foxglove and zenoh differ");
        }
        eprintln!(
            "foxglove: {} KVM fits equal to zenoh's, {statuses} statuses",
            got.len()
        );

        // Unsubscribed: a new curve's fits reach zenoh, not this client
        // (checked until two more statuses came after them).
        fox.send(json!({"op": "unsubscribe", "subscriptionIds": [7]}))
            .await;
        // The server applies it in order: a refused subscribe's status
        // reply comes after it. That subscribe is 20 kB (valid JSON,
        // padded with spaces): the server reads 4 KiB at a time
        // (`CLIENT_READ_BUFFER`), and a message longer than one read is
        // still read whole.
        let padded = format!(
            r#"{{"op": "subscribe",{} "subscriptions": [{{"id": 9, "channelId": 9999}}]}}"#,
            " ".repeat(20_000)
        );
        fox.ws.send(Message::Text(padded.into())).await.unwrap();
        loop {
            match fox.next().await {
                Got::Op(v) if v["op"] == json!("status") => {
                    assert!(v["message"].as_str().unwrap().contains("9999"), "{v}");
                    break;
                }
                _ => {}
            }
        }
        let extra = map_curves(1, 1, 790);
        send_curves(&p, "fx1", &extra, &mut seq).await;
        let f = finals_per_curve(&fits, 2, Wait::quiet(T)).await;
        assert_eq!(f.len(), 2);
        let mut after = 0;
        while after < 2 {
            match fox.next().await {
                Got::Data(8, ..) => after += 1,
                Got::Data(7, _, p) => {
                    panic!("a fit after unsubscribe: {}", String::from_utf8_lossy(&p))
                }
                _ => {}
            }
        }
        client.close().await;
    });
    let _ = fitter.term();
}

/// A Foxglove client that subscribes and then reads nothing is skipped
/// and, after the stall timeout, disconnected and counted, while a reading
/// client gets every final fit and the fitter sheds nothing.
#[test]
fn a_stalled_foxglove_client_is_dropped_and_the_fits_keep_flowing() {
    let logs = tempfile::tempdir().unwrap();
    let port = free_port();
    let rt = runtime();
    rt.block_on(async {
        let config = afmfit::daemon::ServeConfig {
            log_enabled: false,
            workers: 2,
            ..fitter_config(port, logs.path(), "fs")
        };
        let daemon = afmfit::daemon::Daemon::start(config).await.unwrap();
        let client = std::sync::Arc::new(connected(port, T).await);
        let fox = Foxglove::start(
            std::sync::Arc::clone(&client),
            "afm",
            FoxgloveOptions {
                addr: "127.0.0.1:0".parse().unwrap(),
                // Four times what the test had (64), which a CI run's
                // reader overflowed: it was skipped while the loaded
                // machine kept it from reading and then waited for fits it
                // was never sent. 256 lets it fall 128 curves (0.6 s)
                // behind; the stalled client, subscribed to everything
                // (fitted curves among it: ~1,800 messages, of which the
                // kernel's buffers hold a few hundred), still overflows
                // it. (With 1,024 it no longer did.)
                client_queue: 256,
                stall_timeout: Duration::from_millis(500),
                ..FoxgloveOptions::default()
            },
        )
        .await
        .unwrap();
        let url = fox.url();
        let fits = client.fits("fs1").await.unwrap();
        let p = cbor_publisher(&client, "fs1", T).await;
        let mut seq = 0;
        let curves = map_curves(20, 15, 3000);
        let want = curves.len() - 1;
        send_curves(&p, "fs1", &curves[..1], &mut seq).await;
        let mut reader = FoxClient::connect(&url).await;
        let fit_ch = reader.channel("/afm/fs1/fits/kvm").await;
        reader.channel("/afm/fs1/fitted/kvm").await;
        let all: Vec<Value> = reader.channels.values().map(|c| c["id"].clone()).collect();
        let subscribe = json!({"op": "subscribe", "subscriptions":
            all.iter().enumerate().map(|(i, id)| json!({"id": i, "channelId": id})).collect::<Vec<_>>()});
        // The reader takes the KVM fits only (they fit in its queue);
        // the stalled client takes every channel.
        let fit_sub = 0u32;
        reader
            .subscribe_applied(json!({"op": "subscribe", "subscriptions": [
                {"id": fit_sub, "channelId": fit_ch["id"]}
            ]}))
            .await;
        // The stalled one: a tiny receive buffer; it subscribes to the
        // same channels and never reads.
        let sock = tokio::net::TcpSocket::new_v4().unwrap();
        sock.set_recv_buffer_size(4096).unwrap();
        let tcp = sock.connect(fox.addr()).await.unwrap();
        let mut req = url.as_str().into_client_request().unwrap();
        req.headers_mut()
            .insert("Sec-WebSocket-Protocol", SUBPROTOCOL.parse().unwrap());
        let (mut stalled, _) = tokio_tungstenite::client_async(req, tcp).await.unwrap();
        stalled
            .send(Message::Text(subscribe.to_string().into()))
            .await
            .unwrap();
        let reading = tokio::spawn(async move {
            let mut finals = 0usize;
            let mut frames = 0usize;
            while finals < want {
                if let Got::Data(sub, _, payload) = reader.next().await {
                    frames += 1;
                    if sub == fit_sub {
                        let f: FitMsg = serde_json::from_slice(&payload).unwrap();
                        finals += usize::from(f.stage == Stage::Final);
                    }
                }
            }
            (finals, frames, reader)
        });
        let mut sent = 1;
        for chunk in curves[1..].chunks(10) {
            send_curves(&p, "fs1", chunk, &mut seq).await;
            sent += chunk.len();
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        let zenoh = finals_per_curve(&fits, sent * 2, Wait::quiet(T)).await;
        assert_eq!(zenoh.len(), sent * 2);
        let (finals, frames, _reader) = tokio::time::timeout(T, reading).await.unwrap().unwrap();
        assert_eq!(finals, sent - 1, "the reader got every KVM final fit");
        let t0 = Instant::now();
        let s = loop {
            let s = get_stats(fox.addr()).await;
            if s.clients_dropped == 1 {
                break s;
            }
            assert!(t0.elapsed() < T, "the stalled client was never dropped: {s:?}");
            // Keep messages flowing: the drop is decided when one is
            // skipped.
            send_curves(&p, "fs1", &map_curves(1, 1, 9000 + seq)[..], &mut seq).await;
            tokio::time::sleep(Duration::from_millis(200)).await;
        };
        assert!(s.messages_skipped > 0, "{s:?}");
        assert_eq!(s.messages_dropped, 0, "{s:?}");
        assert_eq!(s.clients_connected, 1, "{s:?}");
        let status = client.status("fs").await.unwrap();
        assert_eq!(status.counters.curves_shed, 0);
        assert_eq!(status.counters.publish_dropped, 0);
        eprintln!("foxglove::stalled: reader {frames} frames, {finals} final KVM fits; {s:?}");
        drop(stalled);
        drop(fox);
        daemon.stop().await.unwrap();
    });
}

/// At most `--max-viewers` Foxglove clients at a time: the next is
/// refused with HTTP 503 and the reason, counted in `/stats`, and a client
/// that sends a message larger than any subscription is disconnected.
#[test]
fn the_foxglove_server_takes_at_most_max_viewers_clients() {
    use tokio_tungstenite::tungstenite::Error as WsError;
    let port = free_port();
    let mut fitter = Serve::on(port)
        .id("fm")
        .args(&["--no-log", "--workers", "1", "-m", "hertz_para"])
        .args(&["--foxglove", "127.0.0.1:0", "--max-viewers", "1"])
        .spawn();
    let url = foxglove_url(&mut fitter);
    let addr: std::net::SocketAddr = url
        .trim_start_matches("ws://")
        .trim_end_matches('/')
        .parse()
        .unwrap();
    let rt = runtime();
    rt.block_on(async {
        let mut first = FoxClient::connect(&url).await;
        let mut req = url.as_str().into_client_request().unwrap();
        req.headers_mut()
            .insert("Sec-WebSocket-Protocol", SUBPROTOCOL.parse().unwrap());
        match tokio_tungstenite::connect_async(req).await {
            Err(WsError::Http(resp)) => {
                assert_eq!(resp.status().as_u16(), 503);
                let body =
                    String::from_utf8_lossy(resp.body().as_deref().unwrap_or_default()).to_string();
                assert!(
                    body.contains(
                        "refused: the most Foxglove clients this server takes at a time (1)"
                    ),
                    "{body}"
                );
            }
            other => panic!(
                "a second client was not refused: {:?}",
                other.map(|(_, r)| r.status())
            ),
        }
        let s = get_stats(addr).await;
        assert_eq!((s.clients_connected, s.clients_refused), (1, 1), "{s:?}");
        // 100 KiB in one message: disconnected, and its seat is free again.
        first
            .ws
            .send(Message::Text("x".repeat(100 * 1024).into()))
            .await
            .unwrap();
        let closed = tokio::time::timeout(T, async {
            loop {
                match first.ws.next().await {
                    None | Some(Err(_)) | Some(Ok(Message::Close(_))) => break,
                    Some(Ok(_)) => {}
                }
            }
        })
        .await;
        assert!(
            closed.is_ok(),
            "a client that sent 100 KiB was not disconnected"
        );
        let t0 = Instant::now();
        while get_stats(addr).await.clients_connected != 0 {
            assert!(t0.elapsed() < T, "the oversized client kept its seat");
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        let _again = FoxClient::connect(&url).await;
    });
}

/// The URL an `afmfit serve --foxglove` prints on its first line.
fn foxglove_url(fitter: &mut super::util::Proc) -> String {
    let mut line = String::new();
    BufReader::new(fitter.0.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    line.strip_prefix("afmfit foxglove: ")
        .and_then(|l| l.split_whitespace().next())
        .unwrap_or_else(|| panic!("the first line printed was {line:?}"))
        .to_string()
}

/// `GET /stats` of a Foxglove server (plain HTTP/1.1).
async fn get_stats(addr: std::net::SocketAddr) -> FoxgloveStats {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    s.write_all(
        format!("GET /stats HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n").as_bytes(),
    )
    .await
    .unwrap();
    let mut resp = String::new();
    s.read_to_string(&mut resp).await.unwrap();
    let body = resp.split_once("\r\n\r\n").map_or("", |(_, b)| b);
    serde_json::from_str(body).unwrap_or_else(|e| panic!("{e}: {resp}"))
}

/// A message path of a Foxglove panel (`/topic{field=="value"}.a.b[:]`):
/// the topic, the filter's field and value, and the fields after it.
fn message_path(path: &str) -> (String, Option<(String, String)>, Vec<String>) {
    let end = path.find(['{', '.']).unwrap_or(path.len());
    let (topic, mut rest) = path.split_at(end);
    let mut filter = None;
    if let Some(r) = rest.strip_prefix('{') {
        let (f, after) = r.split_once('}').unwrap();
        let (k, v) = f.split_once("==").unwrap();
        filter = Some((k.trim().to_string(), v.trim().trim_matches('"').to_string()));
        rest = after;
    }
    let fields = rest
        .split('.')
        .filter(|s| !s.is_empty())
        .map(|s| s.split('[').next().unwrap().to_string())
        .collect();
    (topic.to_string(), filter, fields)
}

/// Every message path of a layout's panels.
fn layout_paths(layout: &Value) -> Vec<String> {
    let mut out = Vec::new();
    for panel in layout["configById"].as_object().unwrap().values() {
        for p in panel["paths"].as_array().into_iter().flatten() {
            out.push(p["value"].as_str().unwrap().to_string());
        }
        for key in ["topicPath", "xAxisPath"] {
            let v = &panel[key];
            if let Some(s) = v.as_str().or(v["value"].as_str()) {
                out.push(s.to_string());
            }
        }
    }
    // A user script's output (`/studio_script/...`) is made in the app; what
    // it reads, its `inputs` and the `m.<field>`s of the message, must be in
    // the log.
    for node in layout["userNodes"].as_object().into_iter().flatten() {
        let src = node.1["sourceCode"].as_str().unwrap();
        let inputs = src.split("export const inputs = [").nth(1).unwrap();
        let inputs = inputs.split(']').next().unwrap();
        for topic in inputs.split(',').map(|t| t.trim().trim_matches('"')) {
            for rest in src.split("m.").skip(1) {
                let field = rest
                    .split(|c: char| !(c.is_alphanumeric() || c == '_'))
                    .next()
                    .unwrap();
                out.push(format!("{topic}.{field}"));
            }
        }
    }
    out.retain(|p| !p.starts_with("/studio_script/"));
    out
}

/// `examples/foxglove/afmfit.json` against the log of a real fitter
/// (`afmfit serve`, default id, curves of instrument `replay` as
/// `afmfit-replay` sends them): every topic a panel names is a JSON
/// channel of the log with a schema, every field it plots is in that
/// schema, its filter (`stage=="final"`) matches logged messages that
/// carry the field, and the layout covers the fits, the fitted curves and
/// the events. With the Python venv, the Python `mcap` reader sees the
/// same topics.
#[test]
fn the_foxglove_layout_names_what_a_real_log_holds() {
    let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let layout: Value = serde_json::from_str(
        &std::fs::read_to_string(root.join("examples/foxglove/afmfit.json")).unwrap(),
    )
    .unwrap();
    let logs = tempfile::tempdir().unwrap();
    let port = free_port();
    let fitter = Serve::on(port)
        .args(&["--workers", "2"])
        .log_dir(logs.path())
        .spawn();
    let curves = map_curves(3, 2, 800);
    let rt = runtime();
    rt.block_on(async {
        let client = connected(port, T).await;
        let fits = client.fits("replay").await.unwrap();
        let p = cbor_publisher(&client, "replay", T).await;
        send_curves(&p, "replay", &curves, &mut 0).await;
        let f = finals_per_curve(&fits, curves.len() * 2, Wait::quiet(T)).await;
        assert_eq!(f.len(), curves.len() * 2);
        client.close().await;
    });
    let log = fitter.term().log_file();
    let summary = afmfit::mcap_log::summarize(&log).unwrap();
    let (messages, _, _) = afmfit::mcap_log::read_messages(&log).unwrap();
    let paths = layout_paths(&layout);
    let mut topics = std::collections::BTreeSet::new();
    for path in &paths {
        let (topic, filter, fields) = message_path(path);
        let ch = summary
            .channels
            .iter()
            .find(|c| c.topic == topic)
            .unwrap_or_else(|| panic!("{path}: no channel {topic} in the log"));
        assert_eq!(ch.message_encoding, "json", "{topic}");
        let name = ch
            .schema_name
            .clone()
            .unwrap_or_else(|| panic!("{topic}: no schema"));
        let schema: Value =
            serde_json::from_str(&afmfit::wire::schema::by_name(&name).unwrap().json).unwrap();
        for f in filter.iter().map(|(k, _)| k).chain(fields.first()) {
            assert!(
                schema["properties"][f].is_object(),
                "{path}: {name} has no field {f}"
            );
        }
        if let (Some((k, v)), Some(field)) = (&filter, fields.first()) {
            let shown = messages
                .iter()
                .filter(|m| m.topic == topic)
                .map(|m| serde_json::from_slice::<Value>(&m.data).unwrap())
                .filter(|m| m[k] == json!(v) && m[field].is_number())
                .count();
            assert!(shown > 0, "{path}: no logged message to plot");
        }
        topics.insert(topic);
    }
    for kind in ["/fits/", "/fitted/", "/events"] {
        assert!(
            topics.iter().any(|t| t.contains(kind)),
            "the layout shows no {kind} topic: {topics:?}"
        );
    }
    eprintln!(
        "foxglove layout: {} message paths on {topics:?}",
        paths.len()
    );
    let Some(venv) =
        super::util::python_venv("foxglove::the_foxglove_layout_names_what_a_real_log_holds")
    else {
        return;
    };
    let script = "import sys\nfrom mcap.reader import make_reader\n\
        r = make_reader(open(sys.argv[1], 'rb'))\n\
        for ch in r.get_summary().channels.values(): print(ch.topic, ch.message_encoding)\n";
    let listed = super::util::stdout_ok(
        std::process::Command::new(venv.join("bin/python"))
            .args(["-c", script])
            .arg(&log),
    );
    for t in &topics {
        assert!(
            listed.lines().any(|l| l == format!("{t} json")),
            "python mcap does not list {t}: {listed}"
        );
    }
}
