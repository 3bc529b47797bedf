//! Out to zenoh: a file's curves as segment messages (one sequence per
//! instrument, counted up across files and restarts), and the watcher's
//! own events about files it cannot read.

use crate::curve::Curve;
use crate::daemon::client::{Client, SegmentPublisher};
use crate::daemon::DaemonError;
use crate::wire::{EventLevel, EventMsg, SegmentMsg, WireEncoding, SCHEMA_VERSION};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The id the watcher's events carry in their `fitter` field.
pub const WATCHER_ID: &str = "afmfit-watch";

/// How often the watcher says again that nobody subscribes.
const NOBODY_NOTE: Duration = Duration::from_secs(10);

/// One instrument's segments and events, and the final fits that come
/// back (the acknowledgements).
pub struct Outlet<'a> {
    client: &'a Client,
    segments: SegmentPublisher,
    /// 1 + the highest `seq` of a final fit seen (0: none yet), set by the
    /// subscriber's callback: it never holds zenoh's receiving thread, so
    /// the fitter's publisher never waits for the watcher.
    acked: Arc<AtomicU64>,
    taken: u64,
    _fits: zenoh::pubsub::Subscriber<()>,
    instrument: String,
}

impl<'a> Outlet<'a> {
    /// A publisher of `instrument`'s segments in `encoding`.
    ///
    /// # Errors
    ///
    /// [`DaemonError::Zenoh`] when the publisher cannot be declared.
    pub async fn new(
        client: &'a Client,
        instrument: &str,
        encoding: WireEncoding,
    ) -> Result<Outlet<'a>, DaemonError> {
        let acked = Arc::new(AtomicU64::new(0));
        let seen = acked.clone();
        let fits = client
            .session()
            .declare_subscriber(format!("{}/{instrument}/fits/*", client.prefix()))
            .callback(move |s| {
                if let Ok(f) =
                    serde_json::from_slice::<crate::wire::FitMsg>(&s.payload().to_bytes())
                {
                    if f.stage == crate::wire::Stage::Final {
                        seen.fetch_max(f.seq.saturating_add(1), Ordering::Relaxed);
                    }
                }
            })
            .await
            .map_err(|e| DaemonError::Zenoh(e.to_string()))?;
        Ok(Outlet {
            client,
            segments: client.segment_publisher(instrument, encoding).await?,
            acked,
            taken: 0,
            _fits: fits,
            instrument: instrument.to_string(),
        })
    }

    /// The sequence number of the last segment of the newest curve whose
    /// final fit has come back, if it is newer than at the last call.
    pub fn acked(&mut self) -> Option<u64> {
        let a = self.acked.load(Ordering::Relaxed);
        (a > self.taken).then(|| {
            self.taken = a;
            a - 1
        })
    }

    /// The key segments go to.
    pub fn key(&self) -> &str {
        self.segments.key()
    }

    /// Waits until a fitter subscribes to the segments (a segment put with
    /// nobody listening is lost), saying so every 10 s.
    pub async fn wait_for_fitter(&self) {
        let t0 = Instant::now();
        loop {
            match self.segments.wait_matching(NOBODY_NOTE).await {
                Ok(()) => return,
                Err(_) => tracing::warn!(
                    "no fitter subscribes to {} ({:.0} s): holding the files back until one does",
                    self.key(),
                    t0.elapsed().as_secs_f64()
                ),
            }
        }
    }

    /// The segments of `curve` as sent: `curve_id`, sequence numbers from
    /// `seq0` on.
    pub fn messages(&self, curve: &Curve, curve_id: &str, seq0: u64) -> Vec<SegmentMsg> {
        SegmentMsg::from_curve(curve, &self.instrument, curve_id, seq0)
    }

    /// Publishes `msgs` in order.
    ///
    /// # Errors
    ///
    /// [`DaemonError::Zenoh`] when a put fails.
    pub async fn send(&self, msgs: &[SegmentMsg]) -> Result<(), DaemonError> {
        for m in msgs {
            self.segments.send(m).await?;
        }
        Ok(())
    }

    /// Publishes a warning event `code` about this instrument's input.
    pub async fn warn(&self, code: &str, curve_id: Option<&str>, message: String) {
        let event = EventMsg {
            schema_version: SCHEMA_VERSION,
            fitter: WATCHER_ID.to_string(),
            time_ns: crate::daemon::now_ns(),
            level: EventLevel::Warning,
            code: code.to_string(),
            instrument: Some(self.instrument.clone()),
            curve_id: curve_id.map(str::to_string),
            seq: None,
            message,
        };
        if let Err(e) = self.client.publish_event(&event).await {
            tracing::warn!("event {code} not published: {e}");
        }
    }
}
