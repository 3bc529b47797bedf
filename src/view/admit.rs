//! How many clients a view server takes, so that clients cannot grow the
//! process without bound: beside `afmfit serve --http/--foxglove` that
//! process is the fitter's, and a thousand WebSockets that never read
//! took it from 0.1 to 3.7 GB in 20 s before these limits (each held a
//! few catch-up frames of up to 2,048 rows).
//!
//! - [`Seats`]: at most N WebSocket clients (browsers, or Foxglove
//!   clients) at a time; the next one is refused with HTTP 503 and the
//!   reason, and counted.
//! - [`CappedListener`]: at most N TCP connections of any kind (idle
//!   keep-alive, half-sent requests, WebSockets) at a time; past it, new
//!   connections wait in the kernel's listen backlog, holding no file
//!   descriptor or memory of the process. With an idle limit, a
//!   connection to which the server wrote nothing for that long is
//!   closed, so that idle ones free their place (the page's WebSocket
//!   gets a frame at least once a second, a Foxglove client a ping every
//!   15 s, a request its answer). What the client sends does not keep a
//!   connection open: one that sends a request a byte at a time, never
//!   finishing it, is closed as an idle one is, and sooner while nothing
//!   was ever written to it (the first-answer limit), so that such
//!   clients cannot hold every place for long. And when every place is
//!   taken and another client waits, the oldest connection never
//!   answered, if it has been so for the eviction age, is closed to make
//!   room: clients that open connections and never finish a request,
//!   reconnecting at once, do not keep a browser out for the
//!   first-answer limit.
//! - [`MAX_CLIENT_MESSAGE`]: the largest message a client may send.

use super::feed::lock;
use axum::serve::Listener;
use std::collections::BTreeMap;
use std::future::Future;
use std::pin::Pin;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering::Relaxed, Ordering::SeqCst};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll, Waker};
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{OwnedSemaphorePermit, Semaphore, TryAcquireError};

/// The largest WebSocket message (and frame) a client may send, bytes:
/// the page sends only `ack`, a Foxglove client subscriptions of a few
/// hundred bytes each. A longer message closes that connection.
pub const MAX_CLIENT_MESSAGE: usize = 64 * 1024;

/// Bytes a WebSocket connection reads from its socket at a time (longer
/// messages, up to [`MAX_CLIENT_MESSAGE`], take several reads). The
/// library's default, 128 KiB, is zeroed before every read, also the
/// reads that find nothing: for pages that send a 3-byte `ack` per frame
/// that memset was 43 % of the serving thread's CPU (20 viewers at 500
/// curves/s), 128 KiB written through the caches the fitter's threads
/// share per read (BENCHMARKS §15).
pub const CLIENT_READ_BUFFER: usize = 4 * 1024;

/// TCP connections a server takes for `seats` WebSocket clients: a
/// browser keeps a few HTTP connections open beside its WebSocket.
pub fn connections_for(seats: usize) -> usize {
    seats.saturating_mul(4).saturating_add(32)
}

/// At most `max` clients at a time.
///
/// ```
/// let seats = afmfit::view::admit::Seats::new(1, "browsers", "--max-viewers");
/// let first = seats.take().unwrap();
/// let refused = seats.take().unwrap_err();
/// assert!(refused.contains("at a time (1)"), "{refused}");
/// drop(first);
/// let again = seats.take().unwrap();
/// assert_eq!(seats.refused(), 1);
/// assert_eq!(seats.taken(), 1);
/// drop(again);
/// assert_eq!(seats.taken(), 0);
/// ```
#[derive(Debug)]
pub struct Seats {
    free: Arc<Semaphore>,
    max: usize,
    refused: AtomicU64,
    what: &'static str,
    flag: &'static str,
}

impl Seats {
    /// `max` seats (at least 1) for clients called `what` (for the
    /// refusal's text), set by the command-line `flag`.
    pub fn new(max: usize, what: &'static str, flag: &'static str) -> Seats {
        let max = max.clamp(1, Semaphore::MAX_PERMITS);
        Seats {
            free: Arc::new(Semaphore::new(max)),
            max,
            refused: AtomicU64::new(0),
            what,
            flag,
        }
    }

    /// A seat, held until the permit is dropped; or why not (counted, and
    /// logged at the 1st, 2nd, 4th, 8th, … refusal, so that a flood of
    /// clients does not flood the log).
    pub fn take(&self) -> Result<OwnedSemaphorePermit, String> {
        Arc::clone(&self.free).try_acquire_owned().map_err(|_| {
            let n = self.refused.fetch_add(1, Relaxed) + 1;
            let reason = format!(
                "refused: the most {} this server takes at a time ({}) are connected; \
                 close one, or start the server with a larger {}",
                self.what, self.max, self.flag
            );
            if n.is_power_of_two() {
                tracing::warn!("a client was {reason} ({n} refused so far)");
            }
            reason
        })
    }

    /// A seat, or the answer that refuses one: HTTP 503 with the reason,
    /// the connection closed after it (a refused client holds no place).
    pub fn take_or_refuse(&self) -> Result<OwnedSemaphorePermit, axum::response::Response> {
        use axum::response::IntoResponse;
        self.take().map_err(|reason| {
            (
                axum::http::StatusCode::SERVICE_UNAVAILABLE,
                [(axum::http::header::CONNECTION, "close")],
                reason,
            )
                .into_response()
        })
    }

    /// Clients refused so far.
    pub fn refused(&self) -> u64 {
        self.refused.load(Relaxed)
    }

    /// Seats taken now (clients connected).
    pub fn taken(&self) -> usize {
        self.max.saturating_sub(self.free.available_permits())
    }

    /// The number of seats.
    pub fn max(&self) -> usize {
        self.max
    }
}

/// A TCP listener that holds at most `max` accepted connections open at a
/// time; it accepts the next one when one of them closes.
#[derive(Debug)]
pub struct CappedListener {
    inner: TcpListener,
    open: Arc<Semaphore>,
    idle: Option<Duration>,
    first: Option<Duration>,
    evict_after: Option<Duration>,
    unanswered: Arc<Mutex<Unanswered>>,
}

/// The connections accepted and not written to yet, by accept order (the
/// first is the oldest), each with when it was accepted.
#[derive(Debug, Default)]
struct Unanswered {
    next: u64,
    open: BTreeMap<u64, (tokio::time::Instant, Arc<Eviction>)>,
}

/// A connection's notice that it was closed to make room.
#[derive(Debug, Default)]
struct Eviction {
    evicted: AtomicBool,
    waker: Mutex<Option<Waker>>,
}

impl Eviction {
    fn evict(&self) {
        self.evicted.store(true, SeqCst);
        if let Some(w) = lock(&self.waker).take() {
            w.wake();
        }
    }

    /// Whether it was evicted; if not, `cx` is woken when it is.
    fn poll_evicted(&self, cx: &mut Context<'_>) -> bool {
        *lock(&self.waker) = Some(cx.waker().clone());
        self.evicted.load(SeqCst)
    }
}

fn evicted_error() -> std::io::Error {
    std::io::Error::new(
        std::io::ErrorKind::ConnectionAborted,
        "closed to make room: the server was full and nothing had been written to this connection",
    )
}

impl CappedListener {
    /// `inner`, holding at most `max` (at least 1) connections open.
    pub fn new(inner: TcpListener, max: usize) -> CappedListener {
        CappedListener {
            inner,
            open: Arc::new(Semaphore::new(max.clamp(1, Semaphore::MAX_PERMITS))),
            idle: None,
            first: None,
            evict_after: None,
            unanswered: Arc::default(),
        }
    }

    /// When every place is taken and another connection waits: closes the
    /// oldest connection to which nothing was written yet, once `age`
    /// after it was accepted, and takes the waiting one in its place
    /// (one at a time: the next after the evicted one has closed, or
    /// `age` later). Answered connections are never evicted.
    pub fn evict_unanswered_after(mut self, age: Duration) -> CappedListener {
        self.evict_after = Some(age);
        self
    }

    /// A place for a connection already accepted while every place was
    /// taken: evicts the oldest unanswered connection as soon as it is
    /// `age` old, and waits for a place to be freed.
    async fn room(&self, age: Duration) -> Option<OwnedSemaphorePermit> {
        loop {
            let next_check = {
                let mut reg = lock(&self.unanswered);
                let now = tokio::time::Instant::now();
                match reg.open.first_key_value().map(|(id, (at, _))| (*id, *at)) {
                    Some((id, at)) if now >= at + age => {
                        if let Some((_, ev)) = reg.open.remove(&id) {
                            ev.evict();
                        }
                        // It closes at its next poll; if it has not, evict
                        // the next one then.
                        now + age
                    }
                    Some((_, at)) => at + age,
                    None => now + age,
                }
            };
            tokio::select! {
                permit = Arc::clone(&self.open).acquire_owned() => return permit.ok(),
                _ = tokio::time::sleep_until(next_check) => {}
            }
        }
    }

    fn wrap(&self, stream: TcpStream, permit: OwnedSemaphorePermit) -> CappedStream {
        let first = self.first;
        let idle = self
            .idle
            .map(|d| (d, Box::pin(tokio::time::sleep(first.unwrap_or(d).min(d)))));
        let unanswered = self.evict_after.map(|_| {
            let mut reg = lock(&self.unanswered);
            let id = reg.next;
            reg.next += 1;
            let ev = Arc::new(Eviction::default());
            reg.open
                .insert(id, (tokio::time::Instant::now(), Arc::clone(&ev)));
            (id, Arc::clone(&self.unanswered), ev)
        });
        CappedStream {
            stream,
            idle,
            unanswered,
            _permit: permit,
        }
    }

    /// Closes a connection to which nothing was written for `idle`,
    /// whatever the client sent meanwhile (its next read fails with
    /// `TimedOut`).
    pub fn idle_limit(mut self, idle: Duration) -> CappedListener {
        self.idle = Some(idle);
        self
    }

    /// With an idle limit: a connection to which nothing was written yet
    /// is closed `first` after it was accepted (a browser sends its
    /// request at once; one sent a byte at a time is not answered).
    pub fn first_answer_limit(mut self, first: Duration) -> CappedListener {
        self.first = Some(first);
        self
    }
}

impl Listener for CappedListener {
    type Io = CappedStream;
    type Addr = std::net::SocketAddr;

    async fn accept(&mut self) -> (CappedStream, std::net::SocketAddr) {
        // The semaphore is never closed; were it, accept nothing more.
        let permit = match Arc::clone(&self.open).try_acquire_owned() {
            Ok(permit) => Some(permit),
            Err(TryAcquireError::NoPermits) => match self.evict_after {
                // Full: take the waiting connection (one beyond the cap at
                // most), then make room for it.
                Some(age) => {
                    let (stream, addr) = Listener::accept(&mut self.inner).await;
                    return match self.room(age).await {
                        Some(permit) => (self.wrap(stream, permit), addr),
                        None => std::future::pending().await,
                    };
                }
                None => Arc::clone(&self.open).acquire_owned().await.ok(),
            },
            Err(TryAcquireError::Closed) => None,
        };
        let Some(permit) = permit else {
            return std::future::pending().await;
        };
        let (stream, addr) = Listener::accept(&mut self.inner).await;
        (self.wrap(stream, permit), addr)
    }

    fn local_addr(&self) -> std::io::Result<std::net::SocketAddr> {
        self.inner.local_addr()
    }
}

/// An accepted connection, counted against its listener's cap until
/// dropped.
#[derive(Debug)]
pub struct CappedStream {
    stream: TcpStream,
    /// The idle limit and when it runs out (`idle` after the last write;
    /// before the first, the first-answer limit after the accept).
    idle: Option<(Duration, Pin<Box<tokio::time::Sleep>>)>,
    /// While nothing was written to it (with eviction on): its place in
    /// the listener's unanswered connections, and its eviction notice.
    unanswered: Option<(u64, Arc<Mutex<Unanswered>>, Arc<Eviction>)>,
    _permit: OwnedSemaphorePermit,
}

impl CappedStream {
    /// Something was written: the idle limit starts again, and the
    /// connection is answered (no longer evictable).
    fn touch(&mut self) {
        if let Some((d, deadline)) = &mut self.idle {
            deadline.as_mut().reset(tokio::time::Instant::now() + *d);
        }
        self.answered();
    }

    fn answered(&mut self) {
        if let Some((id, reg, _)) = self.unanswered.take() {
            lock(&reg).open.remove(&id);
        }
    }

    /// Whether it was evicted to make room (registering `cx` to be woken
    /// when it is).
    fn evicted(&self, cx: &mut Context<'_>) -> bool {
        self.unanswered
            .as_ref()
            .is_some_and(|(_, _, ev)| ev.poll_evicted(cx))
    }

    /// Whether the idle limit ran out (registering `cx` to be woken when
    /// it does).
    fn timed_out(&mut self, cx: &mut Context<'_>) -> bool {
        self.idle
            .as_mut()
            .is_some_and(|(_, deadline)| deadline.as_mut().poll(cx).is_ready())
    }
}

impl AsyncRead for CappedStream {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<std::io::Result<()>> {
        if self.evicted(cx) {
            return Poll::Ready(Err(evicted_error()));
        }
        // Checked before reading, so that a client sending a byte now and
        // then is not read from for ever.
        if self.timed_out(cx) {
            return Poll::Ready(Err(std::io::Error::new(
                std::io::ErrorKind::TimedOut,
                "nothing written to this connection for the idle limit",
            )));
        }
        Pin::new(&mut self.stream).poll_read(cx, buf)
    }
}

impl AsyncWrite for CappedStream {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<std::io::Result<usize>> {
        if self.evicted(cx) {
            return Poll::Ready(Err(evicted_error()));
        }
        let r = Pin::new(&mut self.stream).poll_write(cx, buf);
        if r.is_ready() {
            self.touch();
        }
        r
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.stream).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.stream).poll_shutdown(cx)
    }

    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[std::io::IoSlice<'_>],
    ) -> Poll<std::io::Result<usize>> {
        if self.evicted(cx) {
            return Poll::Ready(Err(evicted_error()));
        }
        let r = Pin::new(&mut self.stream).poll_write_vectored(cx, bufs);
        if r.is_ready() {
            self.touch();
        }
        r
    }

    fn is_write_vectored(&self) -> bool {
        self.stream.is_write_vectored()
    }
}

impl Drop for CappedStream {
    fn drop(&mut self) {
        self.answered();
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use tokio::io::AsyncReadExt;

    #[tokio::test]
    async fn the_listener_accepts_the_next_connection_only_when_one_closes() {
        let inner = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = inner.local_addr().unwrap();
        let mut l = CappedListener::new(inner, 2);
        let _c: Vec<_> =
            futures_util::future::join_all((0..3).map(|_| tokio::net::TcpStream::connect(addr)))
                .await;
        let (a, _) = l.accept().await;
        let (_b, _) = l.accept().await;
        let third = tokio::time::timeout(Duration::from_millis(300), l.accept()).await;
        assert!(
            third.is_err(),
            "a third connection was accepted while two were open"
        );
        drop(a);
        let third = tokio::time::timeout(Duration::from_secs(5), l.accept()).await;
        assert!(third.is_ok(), "the third was not accepted after one closed");
    }

    /// A listener capped at two, with eviction after 200 ms, both places
    /// held by clients that `answer` or not; whether a third client is
    /// accepted within 2 s, and the first two's server sides' read
    /// errors.
    async fn a_third_while_two_are_held(answer: bool) -> (bool, Vec<std::io::ErrorKind>) {
        let inner = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = inner.local_addr().unwrap();
        let mut l = CappedListener::new(inner, 2)
            .idle_limit(Duration::from_secs(30))
            .first_answer_limit(Duration::from_secs(30))
            .evict_unanswered_after(Duration::from_millis(200));
        let _held: Vec<_> =
            futures_util::future::join_all((0..2).map(|_| TcpStream::connect(addr))).await;
        let mut served = Vec::new();
        for _ in 0..2 {
            let (mut s, _) = l.accept().await;
            if answer {
                tokio::io::AsyncWriteExt::write_all(&mut s, b"answer")
                    .await
                    .unwrap();
            }
            // As the HTTP server does: read the request, which never comes.
            served.push(tokio::spawn(async move {
                let mut one = [0u8; 1];
                s.read(&mut one).await.err().map(|e| e.kind())
            }));
        }
        let _third = TcpStream::connect(addr).await.unwrap();
        let accepted = tokio::time::timeout(Duration::from_secs(2), l.accept())
            .await
            .is_ok();
        let mut errors = Vec::new();
        for t in served {
            if let Ok(Ok(Some(kind))) = tokio::time::timeout(Duration::from_millis(100), t).await {
                errors.push(kind);
            }
        }
        (accepted, errors)
    }

    #[tokio::test]
    async fn when_full_the_oldest_connection_never_answered_makes_room_for_a_waiting_one() {
        let (accepted, errors) = a_third_while_two_are_held(false).await;
        assert!(
            accepted,
            "a third client waited 2 s behind two never answered (eviction after 200 ms)"
        );
        assert_eq!(
            errors,
            vec![std::io::ErrorKind::ConnectionAborted],
            "exactly one was evicted: the oldest"
        );
    }

    #[tokio::test]
    async fn answered_connections_are_not_evicted() {
        let (accepted, errors) = a_third_while_two_are_held(true).await;
        assert!(
            !accepted,
            "a third client was accepted while two answered ones held the places"
        );
        assert!(
            errors.is_empty(),
            "an answered connection was closed: {errors:?}"
        );
    }

    /// Three clients of a listener made by `listen`: one the server
    /// answers, one it never answers, one idle. The bytes read from the
    /// one never answered before its connection was closed.
    async fn drip_answer_and_idle(listen: impl FnOnce(TcpListener) -> CappedListener) -> usize {
        let inner = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = inner.local_addr().unwrap();
        let mut l = listen(inner);
        let mut answered = tokio::net::TcpStream::connect(addr).await.unwrap();
        let mut dripping = tokio::net::TcpStream::connect(addr).await.unwrap();
        let _idle = tokio::net::TcpStream::connect(addr).await.unwrap();
        let (mut a, _) = l.accept().await;
        let (mut d, _) = l.accept().await;
        let (mut i, _) = l.accept().await;
        // Two clients each send a byte every 100 ms for 2 s; the server
        // answers one of them each time, and never the other.
        let clients = tokio::spawn(async move {
            let mut echo = [0u8; 1];
            for _ in 0..20 {
                tokio::io::AsyncWriteExt::write_all(&mut answered, b"x")
                    .await
                    .unwrap();
                answered.read_exact(&mut echo).await.unwrap();
                let _ = tokio::io::AsyncWriteExt::write_all(&mut dripping, b"y").await;
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
            (answered, dripping)
        });
        let server = tokio::spawn(async move {
            let mut one = [0u8; 1];
            for _ in 0..20 {
                a.read_exact(&mut one).await.unwrap();
                tokio::io::AsyncWriteExt::write_all(&mut a, &one)
                    .await
                    .unwrap();
            }
            a
        });
        let mut got = Vec::new();
        let e = loop {
            let mut one = [0u8; 1];
            match d.read(&mut one).await {
                Ok(n) => got.extend_from_slice(&one[..n]),
                Err(e) => break e,
            }
        };
        assert_eq!(e.kind(), std::io::ErrorKind::TimedOut);
        let mut one = [0u8; 1];
        let e = i.read(&mut one).await.unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::TimedOut);
        // The answered one was in use for 2 s: not cut.
        drop(server.await.unwrap());
        drop(clients.await.unwrap());
        got.len()
    }

    #[tokio::test]
    async fn a_connection_not_written_to_past_the_idle_limit_is_closed_whatever_the_client_sends() {
        let got = drip_answer_and_idle(|l| {
            CappedListener::new(l, 4).idle_limit(Duration::from_millis(500))
        })
        .await;
        assert!(
            got < 15,
            "a client sending a byte every 100 ms, never answered, was read from for {got} bytes (idle limit 500 ms)"
        );
    }

    #[tokio::test]
    async fn a_connection_never_written_to_is_closed_at_the_first_answer_limit() {
        let got = drip_answer_and_idle(|l| {
            CappedListener::new(l, 4)
                .idle_limit(Duration::from_secs(30))
                .first_answer_limit(Duration::from_millis(300))
        })
        .await;
        assert!(
            got < 12,
            "a client sending a byte every 100 ms, never answered, was read from for {got} bytes (first-answer limit 300 ms)"
        );
    }
}
