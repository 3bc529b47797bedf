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
//!   5 s, a request its answer). What the client sends does not keep a
//!   connection open: one that sends a request a byte at a time, never
//!   finishing it, is closed as an idle one is, and sooner while nothing
//!   was ever written to it (the first-answer limit), so that such
//!   clients cannot hold every place for long. And when every place is
//!   taken and another client waits, the oldest connection never
//!   answered, if it has been so for the eviction age, is closed to make
//!   room: clients that open connections and never finish a request,
//!   reconnecting at once, do not keep a browser out for the
//!   first-answer limit. Failing that, the connection written to least
//!   recently is closed once it has been idle for its own age, so that
//!   clients holding every place with answered requests and idle
//!   connections do not keep it out for the idle limit either.
//! - [`MAX_CLIENT_MESSAGE`]: the largest message a client may send.

use super::feed::lock;
use axum::serve::Listener;
use futures_util::task::AtomicWaker;
use std::collections::HashMap;
use std::future::Future;
use std::pin::Pin;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering::Relaxed, Ordering::SeqCst};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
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
    evict_unanswered: Option<Duration>,
    evict_idle: Option<Duration>,
    conns: Arc<Mutex<Connections>>,
}

/// The connections open (kept while eviction is on), each under an id
/// given in accept order.
#[derive(Debug, Default)]
struct Connections {
    next: u64,
    open: HashMap<u64, Arc<Conn>>,
}

/// What the listener knows of one open connection: when it was accepted,
/// when it was last written to, and its notice that it was closed to make
/// room. Written to by its own task at each write (one atomic store), read
/// by the listener only when every place is taken.
#[derive(Debug)]
struct Conn {
    accepted: tokio::time::Instant,
    /// When it was last written to, µs after `accepted`, plus one; 0 while
    /// nothing was.
    written_us: AtomicU64,
    evicted: AtomicBool,
    waker: AtomicWaker,
}

impl Conn {
    fn new() -> Conn {
        Conn {
            accepted: tokio::time::Instant::now(),
            written_us: AtomicU64::new(0),
            evicted: AtomicBool::new(false),
            waker: AtomicWaker::new(),
        }
    }

    fn wrote(&self, now: tokio::time::Instant) {
        let us = now.saturating_duration_since(self.accepted).as_micros();
        let us = u64::try_from(us).unwrap_or(u64::MAX - 1);
        self.written_us.store(us + 1, Relaxed);
    }

    /// When it was last written to, or `None` while it never was.
    fn written(&self) -> Option<tokio::time::Instant> {
        match self.written_us.load(Relaxed) {
            0 => None,
            us => Some(self.accepted + Duration::from_micros(us - 1)),
        }
    }

    fn evict(&self) {
        self.evicted.store(true, SeqCst);
        self.waker.wake();
    }

    /// Whether it was evicted; if not, `cx` is woken when it is.
    fn poll_evicted(&self, cx: &mut Context<'_>) -> bool {
        if self.evicted.load(SeqCst) {
            return true;
        }
        self.waker.register(cx.waker());
        self.evicted.load(SeqCst)
    }
}

fn evicted_error() -> std::io::Error {
    std::io::Error::new(
        std::io::ErrorKind::ConnectionAborted,
        "closed to make room: the server was full and this connection was \
         never answered, or idle",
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
            evict_unanswered: None,
            evict_idle: None,
            conns: Arc::default(),
        }
    }

    /// When every place is taken and another connection waits: closes the
    /// oldest connection to which nothing was written yet, once `age`
    /// after it was accepted, and takes the waiting one in its place
    /// (one at a time: the next after the evicted one has closed, or
    /// `age` later). Answered connections are not evicted so (see
    /// [`CappedListener::evict_idle_after`]).
    pub fn evict_unanswered_after(mut self, age: Duration) -> CappedListener {
        self.evict_unanswered = Some(age);
        self
    }

    /// When every place is taken and another connection waits, and none
    /// is due to be evicted as unanswered: closes the connection written
    /// to least recently, once nothing was written to it for `age`, and
    /// takes the waiting one in its place (one at a time, as
    /// [`CappedListener::evict_unanswered_after`]). Clients that take
    /// every place with requests that are answered and then keep their
    /// connections idle do not keep another client out for the idle
    /// limit; a connection written to more often than every `age` (a
    /// WebSocket that gets its frames or pings) is never closed so.
    pub fn evict_idle_after(mut self, age: Duration) -> CappedListener {
        self.evict_idle = Some(age);
        self
    }

    fn evicting(&self) -> bool {
        self.evict_unanswered.is_some() || self.evict_idle.is_some()
    }

    /// A place for a connection already accepted while every place was
    /// taken: evicts the oldest unanswered connection as soon as it is old
    /// enough, or else the one idle longest as soon as it has been idle
    /// long enough, and waits for a place to be freed.
    async fn room(&self) -> Option<OwnedSemaphorePermit> {
        // After an eviction the next waits for the evicted one to close,
        // or this long.
        let pause = self
            .evict_unanswered
            .into_iter()
            .chain(self.evict_idle)
            .min()
            .unwrap_or(Duration::from_secs(1));
        loop {
            let next_check = {
                let mut reg = lock(&self.conns);
                let now = tokio::time::Instant::now();
                // The oldest never written to, and the one written to
                // least recently: (when it became so, its id).
                let mut never: Option<(tokio::time::Instant, u64)> = None;
                let mut idle: Option<(tokio::time::Instant, u64)> = None;
                for (&id, c) in &reg.open {
                    let (slot, since) = match c.written() {
                        None => (&mut never, c.accepted),
                        Some(at) => (&mut idle, at),
                    };
                    if slot.is_none_or(|(t, _)| since < t) {
                        *slot = Some((since, id));
                    }
                }
                let due = |c: Option<(tokio::time::Instant, u64)>, age: Option<Duration>| {
                    c.zip(age).map(|((since, id), age)| (since + age, id))
                };
                let never = due(never, self.evict_unanswered);
                let idle = due(idle, self.evict_idle);
                let victim = [never, idle]
                    .into_iter()
                    .flatten()
                    .find(|(at, _)| now >= *at);
                match victim {
                    Some((_, id)) => {
                        if let Some(c) = reg.open.remove(&id) {
                            c.evict();
                        }
                        // It closes at its next poll; if it has not, evict
                        // the next one then.
                        now + pause
                    }
                    None => [never, idle]
                        .into_iter()
                        .flatten()
                        .map(|(at, _)| at)
                        .min()
                        .unwrap_or(now + pause),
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
        let conn = self.evicting().then(|| {
            let mut reg = lock(&self.conns);
            let id = reg.next;
            reg.next += 1;
            let conn = Arc::new(Conn::new());
            reg.open.insert(id, Arc::clone(&conn));
            (id, Arc::clone(&self.conns), conn)
        });
        CappedStream {
            stream,
            idle,
            conn,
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
            // Full: take the waiting connection (one beyond the cap at
            // most), then make room for it.
            Err(TryAcquireError::NoPermits) if self.evicting() => {
                let (stream, addr) = Listener::accept(&mut self.inner).await;
                return match self.room().await {
                    Some(permit) => (self.wrap(stream, permit), addr),
                    None => std::future::pending().await,
                };
            }
            Err(TryAcquireError::NoPermits) => Arc::clone(&self.open).acquire_owned().await.ok(),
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
    /// With eviction on: its place among the listener's connections, and
    /// what the listener knows of it.
    conn: Option<(u64, Arc<Mutex<Connections>>, Arc<Conn>)>,
    _permit: OwnedSemaphorePermit,
}

impl CappedStream {
    /// Something was written: the idle limit starts again, and the
    /// listener knows when.
    fn touch(&mut self) {
        let now = tokio::time::Instant::now();
        if let Some((d, deadline)) = &mut self.idle {
            deadline.as_mut().reset(now + *d);
        }
        if let Some((_, _, c)) = &self.conn {
            c.wrote(now);
        }
    }

    /// Whether it was evicted to make room (registering `cx` to be woken
    /// when it is).
    fn evicted(&self, cx: &mut Context<'_>) -> bool {
        self.conn
            .as_ref()
            .is_some_and(|(_, _, c)| c.poll_evicted(cx))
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
        if let Some((id, reg, _)) = self.conn.take() {
            lock(&reg).open.remove(&id);
        }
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

    /// How the server side treats the two connections holding the places.
    #[derive(Clone, Copy)]
    enum Held {
        /// Writes nothing to them.
        Unanswered,
        /// Writes to each once (the first 50 ms before the second).
        AnsweredOnce,
        /// Writes to each every 100 ms.
        Served,
    }

    /// A listener capped at two, evicting unanswered connections after
    /// 200 ms (and, with `idle_age`, idle ones after it), both places held
    /// by clients the server treats as `held`; whether a third client is
    /// accepted within 2 s, and the read error of each of the first two's
    /// server sides (in accept order).
    async fn a_third_while_two_are_held(
        held: Held,
        idle_age: Option<Duration>,
    ) -> (bool, Vec<Option<std::io::ErrorKind>>) {
        let inner = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = inner.local_addr().unwrap();
        let mut l = CappedListener::new(inner, 2)
            .idle_limit(Duration::from_secs(30))
            .first_answer_limit(Duration::from_secs(30))
            .evict_unanswered_after(Duration::from_millis(200));
        if let Some(age) = idle_age {
            l = l.evict_idle_after(age);
        }
        let _held: Vec<_> =
            futures_util::future::join_all((0..2).map(|_| TcpStream::connect(addr))).await;
        let mut served = Vec::new();
        for _ in 0..2 {
            let (s, _) = l.accept().await;
            let (mut r, mut w) = tokio::io::split(s);
            match held {
                Held::Unanswered => {}
                Held::AnsweredOnce => {
                    tokio::io::AsyncWriteExt::write_all(&mut w, b"answer")
                        .await
                        .unwrap();
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
                Held::Served => {
                    tokio::spawn(async move {
                        while tokio::io::AsyncWriteExt::write_all(&mut w, b"x")
                            .await
                            .is_ok()
                        {
                            tokio::time::sleep(Duration::from_millis(100)).await;
                        }
                    });
                }
            }
            // As the HTTP server does: read the request, which never comes.
            served.push(tokio::spawn(async move {
                let mut one = [0u8; 1];
                r.read(&mut one).await.err().map(|e| e.kind())
            }));
        }
        let _third = TcpStream::connect(addr).await.unwrap();
        let accepted = tokio::time::timeout(Duration::from_secs(2), l.accept())
            .await
            .is_ok();
        let mut errors = Vec::new();
        for t in served {
            match tokio::time::timeout(Duration::from_millis(100), t).await {
                Ok(Ok(kind)) => errors.push(kind),
                _ => errors.push(None),
            }
        }
        (accepted, errors)
    }

    #[tokio::test]
    async fn when_full_the_oldest_connection_never_answered_makes_room_for_a_waiting_one() {
        let (accepted, errors) = a_third_while_two_are_held(Held::Unanswered, None).await;
        assert!(
            accepted,
            "a third client waited 2 s behind two never answered (eviction after 200 ms)"
        );
        assert_eq!(
            errors,
            vec![Some(std::io::ErrorKind::ConnectionAborted), None],
            "exactly one was evicted: the oldest"
        );
    }

    #[tokio::test]
    async fn answered_connections_are_not_evicted_as_unanswered() {
        let (accepted, errors) = a_third_while_two_are_held(Held::AnsweredOnce, None).await;
        assert!(
            !accepted,
            "a third client was accepted while two answered ones held the places"
        );
        assert_eq!(
            errors,
            vec![None, None],
            "an answered connection was closed"
        );
    }

    #[tokio::test]
    async fn when_full_the_connection_idle_longest_makes_room_once_idle_for_the_age() {
        let idle = Some(Duration::from_millis(300));
        let (accepted, errors) = a_third_while_two_are_held(Held::AnsweredOnce, idle).await;
        assert!(
            accepted,
            "a third client waited 2 s behind two connections idle since their answers (idle eviction after 300 ms)"
        );
        assert_eq!(
            errors,
            vec![Some(std::io::ErrorKind::ConnectionAborted), None],
            "exactly one was evicted: the one idle longest"
        );
    }

    #[tokio::test]
    async fn connections_written_to_more_often_than_the_idle_age_are_not_evicted() {
        let idle = Some(Duration::from_millis(300));
        let (accepted, errors) = a_third_while_two_are_held(Held::Served, idle).await;
        assert!(
            !accepted,
            "a third client was accepted while two connections written to every 100 ms held the places (idle eviction after 300 ms)"
        );
        assert_eq!(errors, vec![None, None], "a connection in use was closed");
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
