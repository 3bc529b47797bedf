//! How messages cross from zenoh's threads, which also carry the fitter's
//! input and output at the fitter's priority, to the view's threads, which
//! run at a lower one ([`super::Priority`]).
//!
//! A bounded lock-free queue that the sending side never waits on, never
//! locks and never wakes anyone through: [`Sender::push`] is one
//! compare-and-swap, and a message that finds the queue full is dropped
//! and counted. The receiving thread polls ([`Receiver::next_batch`]),
//! sleeping [`POLL`] when the queue is empty.
//!
//! Why not a channel that wakes its receiver (std's `sync_channel`, used
//! before): waking takes a lock that the receiver also takes when it goes
//! to sleep. A view thread at `SCHED_IDLE` descheduled inside that lock on
//! a busy machine would keep zenoh's receiving thread, which also carries
//! the fitter's input, waiting until a core was free: a priority
//! inversion. The window is a few instructions, so it is rare; polling
//! removes it rather than making it rarer. (BENCHMARKS §15 measures the
//! fitter with and without viewers before and after; the difference this
//! made was not separable from the machine's noise.)
//!
//! ```
//! use afmfit::view::handoff;
//! let (tx, rx) = handoff::queue::<u32>(2);
//! assert!(tx.push(1) && tx.push(2));
//! assert!(!tx.push(3), "full: dropped");
//! assert_eq!(tx.dropped(), 1);
//! assert_eq!(rx.next_batch(10), Some(vec![1, 2]));
//! assert!(rx.try_batch(10).is_empty(), "nothing waiting: no wait either");
//! drop(tx);
//! assert_eq!(rx.next_batch(10), None, "every sender gone, nothing left");
//! ```

use crossbeam_queue::ArrayQueue;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::sync::Arc;
use std::time::Duration;

/// The receiver's sleep when it finds the queue empty: 5 ms, a tenth of a
/// frame interval ([`super::conn::FRAME_INTERVAL`]), so the page sees a
/// message at most this much later; 200 wake-ups a second cost nothing
/// measurable.
pub const POLL: Duration = Duration::from_millis(5);

struct Shared<T> {
    queue: ArrayQueue<T>,
    dropped: AtomicU64,
}

/// The sending side; clones share the queue. Dropping every clone ends the
/// receiver once the queue is empty.
pub struct Sender<T> {
    shared: Arc<Shared<T>>,
}

impl<T> Clone for Sender<T> {
    fn clone(&self) -> Self {
        Sender {
            shared: Arc::clone(&self.shared),
        }
    }
}

/// The receiving side.
pub struct Receiver<T> {
    shared: Arc<Shared<T>>,
}

/// A queue of `capacity` messages (at least 1).
pub fn queue<T>(capacity: usize) -> (Sender<T>, Receiver<T>) {
    let shared = Arc::new(Shared {
        queue: ArrayQueue::new(capacity.max(1)),
        dropped: AtomicU64::new(0),
    });
    (
        Sender {
            shared: Arc::clone(&shared),
        },
        Receiver { shared },
    )
}

impl<T> Sender<T> {
    /// Enqueues `v` without waiting; false (and counted) when the queue is
    /// full.
    pub fn push(&self, v: T) -> bool {
        match self.shared.queue.push(v) {
            Ok(()) => true,
            Err(_) => {
                self.shared.dropped.fetch_add(1, Relaxed);
                false
            }
        }
    }

    /// Messages dropped so far because the queue was full.
    pub fn dropped(&self) -> u64 {
        self.shared.dropped.load(Relaxed)
    }
}

impl<T> Receiver<T> {
    /// Up to `max` messages waiting now, in order; empty when none is.
    pub fn try_batch(&self, max: usize) -> Vec<T> {
        std::iter::from_fn(|| self.shared.queue.pop())
            .take(max.max(1))
            .collect()
    }

    /// Up to `max` messages, in order, waiting (polling every [`POLL`]) for
    /// at least one; `None` once every [`Sender`] is gone and the queue is
    /// empty.
    pub fn next_batch(&self, max: usize) -> Option<Vec<T>> {
        loop {
            // Counted before the queue is read: no sender left then means
            // nothing can be pushed after, so an empty queue is the end.
            let senders_gone = Arc::strong_count(&self.shared) == 1;
            let batch = self.try_batch(max);
            if !batch.is_empty() {
                return Some(batch);
            }
            if senders_gone {
                return None;
            }
            std::thread::sleep(POLL);
        }
    }

    /// Messages dropped so far because the queue was full.
    pub fn dropped(&self) -> u64 {
        self.shared.dropped.load(Relaxed)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn messages_from_several_threads_arrive_in_each_senders_order() {
        let (tx, rx) = queue::<(u8, u32)>(100_000);
        let threads: Vec<_> = (0..3u8)
            .map(|k| {
                let tx = tx.clone();
                std::thread::spawn(move || {
                    for i in 0..10_000 {
                        assert!(tx.push((k, i)));
                    }
                })
            })
            .collect();
        drop(tx);
        let mut next = [0u32; 3];
        let mut n = 0;
        while let Some(batch) = rx.next_batch(512) {
            assert!(batch.len() <= 512);
            for (k, i) in batch {
                assert_eq!(i, next[k as usize], "sender {k} out of order");
                next[k as usize] += 1;
                n += 1;
            }
        }
        for t in threads {
            t.join().unwrap();
        }
        assert_eq!(n, 30_000);
        assert_eq!(rx.dropped(), 0);
    }
}
