//! The web server: one page (HTML, JS, CSS built into the binary), a
//! WebSocket per browser that pushes frames ([`super::conn`]), and a few
//! JSON routes:
//!
//! | route | what |
//! |---|---|
//! | `GET /` , `/view.js`, `/view.css` | the page |
//! | `GET /ws` | the frames (WebSocket, text messages of JSON; the page answers each with `ack`) |
//! | `GET /api/curve?n=N` | curve N in full: fits and fitted curves |
//! | `GET /api/stats` | the view's counters (viewers, drops, curves held), fitters alive |
//! | `GET /api/config[?fitter=ID]` | the pipeline in force |
//! | `POST /api/config` | `{"fitter", "token", "patch"}`: change a setting |
//!
//! Security: the server binds loopback unless told otherwise; on loopback
//! it answers only requests whose `Host` is a loopback name (so a web page
//! elsewhere cannot reach it through DNS rebinding), and the WebSocket and
//! config changes only requests from its own page (`Origin`). Changing the
//! pipeline needs both the `--allow-config` start flag and the token the
//! view printed at start; anything else is refused with the reason.

use super::admit::{
    connections_for, CappedListener, Seats, CLIENT_READ_BUFFER, MAX_CLIENT_MESSAGE,
};
use super::conn::{
    frame_stride, frames_per_s, ConnState, SharedFrames, FRAME_INTERVAL, MAX_UNACKED, QUEUE_FRAMES,
};
use super::feed::lock;
use super::model::Model;
use super::ViewError;
use crate::daemon::client::Client;
use axum::extract::ws::{Message, Utf8Bytes, WebSocket, WebSocketUpgrade};
use axum::extract::{Query, Request, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use futures_util::{SinkExt, StreamExt};
use serde::Deserialize;
use serde_json::{json, Value};
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const INDEX_HTML: &str = include_str!("../../assets/view/index.html");
const VIEW_JS: &str = include_str!("../../assets/view/view.js");
const VIEW_CSS: &str = include_str!("../../assets/view/view.css");

/// What every request handler shares.
#[derive(Clone)]
pub struct AppState {
    /// The state model.
    pub model: Arc<Mutex<Model>>,
    /// The zenoh client of a live view (`None` offline).
    pub client: Option<Arc<Client>>,
    /// Whether `--allow-config` was given.
    pub allow_config: bool,
    /// The token a config change must carry.
    pub token: Arc<str>,
    /// A connection whose queue stays full this long is dropped.
    pub stall_timeout: Duration,
    /// The server listens on a loopback address.
    pub loopback: bool,
    /// Tick 0 of every connection's frame ticker: ticks fall on the same
    /// instants for all of them ([`super::conn`], "Lockstep").
    pub epoch: Instant,
    /// This tick's frames, shared by connections in step.
    pub frames: Arc<Mutex<SharedFrames>>,
    /// The browsers served at a time ([`ViewOptions::max_viewers`]).
    ///
    /// [`ViewOptions::max_viewers`]: super::ViewOptions::max_viewers
    pub seats: Arc<Seats>,
}

/// The routes.
pub fn router(state: AppState) -> Router {
    Router::new()
        .route("/", get(index))
        .route(
            "/view.js",
            get(|| asset(VIEW_JS, "text/javascript; charset=utf-8")),
        )
        .route(
            "/view.css",
            get(|| asset(VIEW_CSS, "text/css; charset=utf-8")),
        )
        .route("/ws", get(ws))
        .route("/api/curve", get(curve))
        .route("/api/stats", get(stats))
        .route("/api/config", get(get_config).post(post_config))
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            check_host,
        ))
        .with_state(state)
}

/// A connection on which nothing was read or written this long is closed:
/// the page's WebSocket gets a frame at least once a second and
/// acknowledges it; browsers open idle HTTP connections again as needed.
pub const IDLE_LIMIT: Duration = Duration::from_secs(60);

/// A connection to which nothing was written yet is closed this long
/// after it was accepted: a browser sends its request at once, and one
/// sent a byte at a time (never finished, so never answered) frees its
/// place after this instead of holding it.
pub const FIRST_ANSWER_LIMIT: Duration = Duration::from_secs(10);

/// When every place is taken and another connection waits, the oldest
/// one never answered is closed to make room once it is this old: a
/// browser's request is answered within milliseconds, so only clients
/// that never finish theirs are closed so.
pub const EVICT_UNANSWERED_AFTER: Duration = Duration::from_secs(1);

/// When every place is taken, another connection waits and none is due
/// as unanswered, the one written to least recently is closed to make
/// room once nothing was written to it this long: an open page's
/// WebSocket gets a frame every second, so only idle HTTP connections
/// (a browser's spare keep-alive ones, or clients holding places with
/// answered requests) are closed so; a browser opens them again as
/// needed.
pub const EVICT_IDLE_AFTER: Duration = Duration::from_secs(5);

/// Serves `router` on `listener` until `shutdown` resolves, holding at
/// most [`connections_for`] the browsers' seats open at a time, each for
/// closed when nothing was written to it for [`IDLE_LIMIT`] (or
/// [`FIRST_ANSWER_LIMIT`] before its first answer; or, when the places are
/// all taken and another client waits, [`EVICT_UNANSWERED_AFTER`] unanswered
/// or [`EVICT_IDLE_AFTER`] idle).
pub async fn run(
    listener: tokio::net::TcpListener,
    state: AppState,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> Result<(), ViewError> {
    let listener = CappedListener::new(listener, connections_for(state.seats.max()))
        .idle_limit(IDLE_LIMIT)
        .first_answer_limit(FIRST_ANSWER_LIMIT)
        .evict_unanswered_after(EVICT_UNANSWERED_AFTER)
        .evict_idle_after(EVICT_IDLE_AFTER);
    axum::serve(listener, router(state))
        .with_graceful_shutdown(shutdown)
        .await
        .map_err(ViewError::Http)
}

/// Whether `host` (a `Host` header value) names the loopback interface.
pub(crate) fn loopback_host(host: &str) -> bool {
    let name = if let Some(rest) = host.strip_prefix('[') {
        rest.split(']').next().unwrap_or("")
    } else {
        host.rsplit_once(':').map_or(host, |(h, _)| h)
    };
    name.eq_ignore_ascii_case("localhost")
        || name
            .parse::<std::net::IpAddr>()
            .is_ok_and(|ip| ip.is_loopback())
}

async fn check_host(State(st): State<AppState>, req: Request, next: Next) -> Response {
    if st.loopback {
        let host = req
            .headers()
            .get(header::HOST)
            .and_then(|h| h.to_str().ok())
            .unwrap_or("");
        if !loopback_host(host) {
            return (
                StatusCode::FORBIDDEN,
                format!("this view serves loopback only; Host {host:?} is not a loopback name"),
            )
                .into_response();
        }
    }
    next.run(req).await
}

async fn index() -> Response {
    asset(INDEX_HTML, "text/html; charset=utf-8").await
}

async fn asset(body: &'static str, mime: &'static str) -> Response {
    (
        [
            (header::CONTENT_TYPE, mime),
            (header::CACHE_CONTROL, "no-cache"),
        ],
        body,
    )
        .into_response()
}

#[derive(Deserialize)]
struct CurveQuery {
    n: u64,
}

async fn curve(State(st): State<AppState>, Query(q): Query<CurveQuery>) -> Response {
    match lock(&st.model).detail(q.n) {
        Some(d) => Json(d).into_response(),
        None => (
            StatusCode::NOT_FOUND,
            Json(json!({"error": format!("curve {} is no longer held by the view", q.n)})),
        )
            .into_response(),
    }
}

async fn stats(State(st): State<AppState>) -> Json<Value> {
    let m = lock(&st.model);
    Json(json!({
        "session": m.session,
        "curves": m.curve_count(),
        "version": m.version(),
        "stats": m.stats,
        "fitters_alive": m.fitters().iter().filter(|(_, f)| f.alive).map(|(id, _)| id).collect::<Vec<_>>(),
        "allow_config": st.allow_config,
        "max_viewers": st.seats.max(),
        "viewers_refused": st.seats.refused(),
    }))
}

#[derive(Deserialize)]
struct FitterQuery {
    fitter: Option<String>,
}

/// The fitter a request means: the one named, else the first alive.
fn fitter_of(st: &AppState, named: Option<String>) -> Option<String> {
    named.or_else(|| {
        lock(&st.model)
            .fitters()
            .iter()
            .find(|(_, f)| f.alive)
            .map(|(id, _)| id.clone())
    })
}

fn refuse(code: StatusCode, reason: String) -> Response {
    (code, Json(json!({"refused": true, "reason": reason}))).into_response()
}

async fn get_config(State(st): State<AppState>, Query(q): Query<FitterQuery>) -> Response {
    let editable = json!(st.allow_config);
    let Some(client) = st.client.clone() else {
        let p = lock(&st.model).pipeline.clone();
        return Json(json!({"pipeline": p, "editable": false, "fitter": null})).into_response();
    };
    let Some(fitter) = fitter_of(&st, q.fitter) else {
        return refuse(
            StatusCode::SERVICE_UNAVAILABLE,
            "no fitter is reachable right now".into(),
        );
    };
    match client.configure(&fitter, "").await {
        Ok(p) => {
            Json(json!({"pipeline": p, "editable": editable, "fitter": fitter})).into_response()
        }
        Err(e) => refuse(StatusCode::BAD_GATEWAY, format!("fitter {fitter}: {e}")),
    }
}

#[derive(Deserialize)]
struct ConfigChange {
    fitter: Option<String>,
    #[serde(default)]
    token: String,
    patch: Value,
}

/// Compares two tokens in time independent of where they differ.
fn same_token(a: &str, b: &str) -> bool {
    a.len() == b.len()
        && a.bytes()
            .zip(b.bytes())
            .fold(0u8, |acc, (x, y)| acc | (x ^ y))
            == 0
}

async fn post_config(
    State(st): State<AppState>,
    headers: HeaderMap,
    Json(req): Json<ConfigChange>,
) -> Response {
    if !st.allow_config {
        return refuse(
            StatusCode::FORBIDDEN,
            "refused: this view is read-only (start it with --allow-config, and use the token it prints)"
                .into(),
        );
    }
    // A form on another site cannot send this JSON with the right type,
    // but refuse foreign origins explicitly anyway.
    if let Err(reason) = same_origin(&headers) {
        return refuse(StatusCode::FORBIDDEN, reason);
    }
    if !same_token(&req.token, &st.token) {
        return refuse(
            StatusCode::FORBIDDEN,
            if req.token.is_empty() {
                "refused: no token (use the URL with ?token=… that afmfit view printed at start)"
                    .into()
            } else {
                "refused: wrong token (use the one afmfit view printed at start)".into()
            },
        );
    }
    let Some(client) = st.client.clone() else {
        return refuse(
            StatusCode::CONFLICT,
            "refused: this view shows recorded or file data; there is no fitter to configure"
                .into(),
        );
    };
    let Some(fitter) = fitter_of(&st, req.fitter) else {
        return refuse(
            StatusCode::SERVICE_UNAVAILABLE,
            "no fitter is reachable right now".into(),
        );
    };
    let patch = req.patch.to_string();
    tracing::info!(fitter = %fitter, patch = %patch, "config change from the page");
    match client.configure(&fitter, &patch).await {
        Ok(p) => Json(json!({"pipeline": p, "editable": true, "fitter": fitter})).into_response(),
        Err(e) => refuse(
            StatusCode::UNPROCESSABLE_ENTITY,
            format!("refused by fitter {fitter}: {e}"),
        ),
    }
}

/// Whether the request's `Origin` (when a browser sent one) is this
/// server: browsers let any web page open a WebSocket anywhere, so a page
/// from elsewhere would otherwise read the fits.
fn same_origin(headers: &HeaderMap) -> Result<(), String> {
    let origin = headers.get(header::ORIGIN).and_then(|o| o.to_str().ok());
    let host = headers.get(header::HOST).and_then(|h| h.to_str().ok());
    match (origin, host) {
        (Some(origin), Some(host)) if origin.split("://").nth(1) != Some(host) => Err(format!(
            "refused: request from origin {origin:?}, not from this page"
        )),
        _ => Ok(()),
    }
}

async fn ws(State(st): State<AppState>, headers: HeaderMap, upgrade: WebSocketUpgrade) -> Response {
    if let Err(reason) = same_origin(&headers) {
        return (StatusCode::FORBIDDEN, reason).into_response();
    }
    let seat = match st.seats.take_or_refuse() {
        Ok(seat) => seat,
        Err(refused) => return refused,
    };
    upgrade
        .read_buffer_size(CLIENT_READ_BUFFER)
        .max_message_size(MAX_CLIENT_MESSAGE)
        .max_frame_size(MAX_CLIENT_MESSAGE)
        .on_upgrade(move |socket| async move {
            connection(st, socket).await;
            drop(seat);
        })
}

/// A ticker for one connection whose ticks fall on the multiples of
/// `stride` × [`FRAME_INTERVAL`] after `epoch`, as every other connection's
/// with that stride do (so that connections in step share their frames),
/// and the number of a tick at instant `at`, in [`FRAME_INTERVAL`]s.
fn frame_ticker(
    epoch: Instant,
    stride: u64,
) -> (tokio::time::Interval, impl Fn(tokio::time::Instant) -> u64) {
    let base = FRAME_INTERVAL.as_nanos().max(1);
    let stride = u32::try_from(stride.max(1)).unwrap_or(u32::MAX);
    let every = FRAME_INTERVAL.saturating_mul(stride);
    let next = epoch.elapsed().as_nanos() / every.as_nanos().max(1) + 1;
    let start = epoch + every.saturating_mul(u32::try_from(next).unwrap_or(u32::MAX));
    let mut tick = tokio::time::interval_at(start.into(), every);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let number = move |at: tokio::time::Instant| {
        let since = at.into_std().saturating_duration_since(epoch).as_nanos();
        u64::try_from((since + base / 2) / base).unwrap_or(u64::MAX)
    };
    (tick, number)
}

/// One browser: a ticker builds frames into a queue of [`QUEUE_FRAMES`],
/// a writer task sends them, the page acknowledges each; a full queue or
/// [`MAX_UNACKED`] frames unacknowledged for `stall_timeout` closes the
/// connection (counted), so a stalled browser costs a few frames.
async fn connection(st: AppState, socket: WebSocket) {
    let (mut sink, mut stream) = socket.split();
    let (tx, mut rx) = tokio::sync::mpsc::channel::<Utf8Bytes>(QUEUE_FRAMES);
    {
        let mut m = lock(&st.model);
        m.stats.viewers_connected += 1;
        m.stats.viewers_total += 1;
    }
    let writer = tokio::spawn(async move {
        while let Some(frame) = rx.recv().await {
            if sink.send(Message::Text(frame)).await.is_err() {
                break;
            }
        }
        let _ = sink.close().await;
    });
    let mut conn = ConnState::new();
    let mut stride = frame_stride(st.seats.taken());
    lock(&st.model).stats.frames_per_s_each = frames_per_s(stride);
    let (mut tick, tick_number) = frame_ticker(st.epoch, stride);
    let mut stalled_since: Option<Instant> = None;
    let mut unacked: u32 = 0;
    loop {
        tokio::select! {
            at = tick.tick() => {
                if writer.is_finished() {
                    break;
                }
                // Browsers came or went: the frame rate that keeps all of
                // them within the budget, from the next tick of that rate.
                let now_stride = frame_stride(st.seats.taken());
                if now_stride != stride {
                    stride = now_stride;
                    lock(&st.model).stats.frames_per_s_each = frames_per_s(stride);
                    tick = frame_ticker(st.epoch, stride).0;
                    continue;
                }
                let room = if unacked < MAX_UNACKED { tx.try_reserve().ok() } else { None };
                match room {
                    Some(permit) => {
                        stalled_since = None;
                        let mut m = lock(&st.model);
                        let frame = conn.next_frame(&m, tick_number(at), &mut lock(&st.frames));
                        if let Some(f) = frame {
                            m.stats.frames_sent += 1;
                            m.stats.frames_shared += u64::from(f.shared);
                            drop(m);
                            permit.send(f.text);
                            unacked += 1;
                        }
                    }
                    None => {
                        let since = *stalled_since.get_or_insert_with(Instant::now);
                        if since.elapsed() >= st.stall_timeout {
                            lock(&st.model).stats.viewers_dropped += 1;
                            tracing::warn!(
                                "a browser read nothing for {:.1} s: connection closed",
                                st.stall_timeout.as_secs_f64()
                            );
                            break;
                        }
                    }
                }
            }
            msg = stream.next() => match msg {
                None | Some(Err(_)) | Some(Ok(Message::Close(_))) => break,
                Some(Ok(Message::Text(t))) if t.as_str() == "ack" => {
                    unacked = unacked.saturating_sub(1);
                }
                Some(Ok(_)) => {}
            },
        }
    }
    writer.abort();
    lock(&st.model).stats.viewers_connected -= 1;
}

/// The URL a person opens for a server on `addr` (with the token when
/// config changes are allowed).
pub fn url(addr: SocketAddr, token: Option<&str>) -> String {
    let host = match addr {
        SocketAddr::V4(a) if a.ip().is_unspecified() => format!("127.0.0.1:{}", a.port()),
        SocketAddr::V6(a) if a.ip().is_unspecified() => format!("[::1]:{}", a.port()),
        a => a.to_string(),
    };
    match token {
        Some(t) => format!("http://{host}/?token={t}"),
        None => format!("http://{host}/"),
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn loopback_names() {
        for h in [
            "localhost",
            "localhost:8080",
            "127.0.0.1:1",
            "[::1]:80",
            "127.3.4.5",
        ] {
            assert!(loopback_host(h), "{h}");
        }
        for h in ["evil.example", "evil.example:8080", "10.0.0.1:80", ""] {
            assert!(!loopback_host(h), "{h}");
        }
        assert!(same_token("abc", "abc") && !same_token("abc", "abd") && !same_token("a", ""));
        let mut h = HeaderMap::new();
        h.insert(header::HOST, "127.0.0.1:8080".parse().unwrap());
        assert!(same_origin(&h).is_ok(), "no Origin: not a browser");
        h.insert(header::ORIGIN, "http://127.0.0.1:8080".parse().unwrap());
        assert!(same_origin(&h).is_ok());
        h.insert(header::ORIGIN, "https://evil.example".parse().unwrap());
        assert!(same_origin(&h).is_err());
    }
}
