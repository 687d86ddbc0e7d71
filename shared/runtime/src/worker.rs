//! A worker thread for the heavy stage of a service (cleaning a window, judging one): items
//! in through a bounded queue, results out to the service's async loop.
//!
//! - **Drop policy: the oldest waiting item goes.** When the worker is behind and the queue
//!   is full, [`Worker::offer`] queues the new item and hands back the oldest waiting one,
//!   for the caller to count and log. The newest window is the one that says what the
//!   deposition head is over now; an old one, judged late, would only delay that.
//! - A panic while working on one item loses that item (its result is the panic's
//!   message), not the worker.
//! - [`Worker::join`] closes the queue, lets the worker finish what is queued, and joins it.

use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde::Deserialize;
use tokio::sync::mpsc;

/// The `[queue]` section of a service with a worker.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QueueConfig {
    /// Windows that may wait for the worker; one more drops the oldest waiting (default 2).
    pub max_pending_windows: usize,
    /// A window done later than this after the worker took it is counted
    /// (`windows_over_deadline_total`) and named in `/health`, ms (default 1000; a 2.5 M
    /// point window takes about 1 s to clean on one core of a 2-core box).
    pub deadline_ms: u64,
}

impl Default for QueueConfig {
    fn default() -> Self {
        Self {
            max_pending_windows: 2,
            deadline_ms: 1000,
        }
    }
}

impl QueueConfig {
    /// The deadline must be above 0.
    pub fn check(&self) -> anyhow::Result<()> {
        anyhow::ensure!(self.deadline_ms > 0, "[queue] deadline_ms must be above 0");
        Ok(())
    }
}

/// What the worker made of one item.
#[derive(Debug)]
pub struct Done<O> {
    /// The item's id (as `id` of [`Worker::spawn`] gave it).
    pub id: u64,
    /// The work's result, or the message of the panic that lost the item.
    pub result: Result<O, String>,
    /// Time spent on it.
    pub elapsed: Duration,
}

/// What [`Worker::offer`] did with an item.
#[derive(Debug, PartialEq, Eq)]
pub enum Offered<I> {
    /// Queued.
    Queued,
    /// Queued, and this oldest waiting item dropped to make room.
    Displaced(I),
    /// The worker thread is gone; nothing is queued (the item is handed back).
    Gone(I),
}

struct Queue<I> {
    items: Mutex<(VecDeque<I>, bool)>,
    ready: Condvar,
    capacity: usize,
}

/// A named worker thread with a bounded, drop-oldest queue.
pub struct Worker<I> {
    queue: Arc<Queue<I>>,
    handle: JoinHandle<()>,
}

impl<I: Send + 'static> Worker<I> {
    /// Starts thread `name`, which calls `work` on each queued item (at most `capacity`
    /// wait, at least 1) and sends what it made to `done`. `id` names an item in its
    /// [`Done`]. The thread ends when the queue is closed and empty, or `done` is closed.
    pub fn spawn<O: Send + 'static>(
        name: &str,
        capacity: usize,
        done: mpsc::UnboundedSender<Done<O>>,
        id: fn(&I) -> u64,
        mut work: impl FnMut(I) -> O + Send + 'static,
    ) -> std::io::Result<Self> {
        let queue = Arc::new(Queue {
            items: Mutex::new((VecDeque::new(), false)),
            ready: Condvar::new(),
            capacity: capacity.max(1),
        });
        let q = queue.clone();
        let handle = std::thread::Builder::new()
            .name(name.to_owned())
            .spawn(move || {
                while let Some(item) = q.next() {
                    let t = Instant::now();
                    let id = id(&item);
                    let result =
                        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| work(item)))
                            .map_err(|p| crate::service::panic_message(&*p));
                    let d = Done {
                        id,
                        result,
                        elapsed: t.elapsed(),
                    };
                    if done.send(d).is_err() {
                        return;
                    }
                }
            })?;
        Ok(Self { queue, handle })
    }

    /// Queues `item` without waiting; a full queue drops its oldest item.
    pub fn offer(&self, item: I) -> Offered<I> {
        if self.handle.is_finished() {
            return Offered::Gone(item);
        }
        let Ok(mut guard) = self.queue.items.lock() else {
            return Offered::Gone(item);
        };
        let items = &mut guard.0;
        let displaced = (items.len() >= self.queue.capacity)
            .then(|| items.pop_front())
            .flatten();
        items.push_back(item);
        drop(guard);
        self.queue.ready.notify_one();
        displaced.map_or(Offered::Queued, Offered::Displaced)
    }

    /// Items waiting.
    pub fn waiting(&self) -> usize {
        self.queue.items.lock().map_or(0, |g| g.0.len())
    }

    /// Closes the queue and waits for the worker to finish what is queued.
    pub async fn join(self) {
        if let Ok(mut g) = self.queue.items.lock() {
            g.1 = true;
        }
        self.queue.ready.notify_all();
        let handle = self.handle;
        let _ = tokio::task::spawn_blocking(move || handle.join()).await;
    }
}

impl<I> Queue<I> {
    /// The next item; `None` once closed and empty.
    fn next(&self) -> Option<I> {
        let mut g = self.items.lock().ok()?;
        loop {
            if let Some(item) = g.0.pop_front() {
                return Some(item);
            }
            if g.1 {
                return None;
            }
            g = self.ready.wait(g).ok()?;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::mpsc as std_mpsc;

    /// A worker on `u64`s that waits for a go before each item, and doubles it (7 panics).
    fn gated(
        capacity: usize,
    ) -> (
        Worker<u64>,
        std_mpsc::Sender<()>,
        mpsc::UnboundedReceiver<Done<u64>>,
    ) {
        let (go_tx, go_rx) = std_mpsc::channel::<()>();
        let (done_tx, done_rx) = mpsc::unbounded_channel();
        let go = Mutex::new(go_rx);
        let w = Worker::spawn(
            "test-worker",
            capacity,
            done_tx,
            |i| *i,
            move |i| {
                let _ = go.lock().map(|g| g.recv());
                assert_ne!(i, 7, "seven");
                i * 2
            },
        )
        .expect("spawn");
        (w, go_tx, done_rx)
    }

    #[tokio::test]
    async fn a_full_queue_drops_its_oldest_item_and_the_rest_are_worked_in_order() {
        let (w, go, mut done) = gated(2);
        assert_eq!(w.offer(1), Offered::Queued);
        // Wait until the worker holds 1 (waiting for its go), so the queue is empty.
        while w.waiting() > 0 {
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
        assert_eq!(w.offer(2), Offered::Queued);
        assert_eq!(w.offer(3), Offered::Queued);
        assert_eq!(w.offer(4), Offered::Displaced(2), "the oldest waiting one");
        for _ in 0..3 {
            go.send(()).expect("go");
        }
        let got: Vec<(u64, u64)> = [
            done.recv().await.expect("1"),
            done.recv().await.expect("3"),
            done.recv().await.expect("4"),
        ]
        .into_iter()
        .map(|d| (d.id, d.result.expect("ok")))
        .collect();
        assert_eq!(got, [(1, 2), (3, 6), (4, 8)]);
        w.join().await;
    }

    #[tokio::test]
    async fn a_panic_loses_its_item_not_the_worker_and_join_finishes_the_queue() {
        let (w, go, mut done) = gated(8);
        for i in [7, 8, 9] {
            assert_eq!(w.offer(i), Offered::Queued);
        }
        for _ in 0..3 {
            go.send(()).expect("go");
        }
        w.join().await;
        let seven = done.recv().await.expect("7");
        assert_eq!(seven.id, 7);
        assert!(seven.result.expect_err("panicked").contains("seven"));
        assert_eq!(done.recv().await.expect("8").result, Ok(16));
        assert_eq!(done.recv().await.expect("9").result, Ok(18));
        assert!(done.recv().await.is_none(), "the worker ended");
    }

    #[tokio::test]
    async fn a_worker_whose_results_nobody_takes_is_gone() {
        let (done_tx, done_rx) = mpsc::unbounded_channel::<Done<u64>>();
        drop(done_rx);
        let w = Worker::spawn("test-worker", 4, done_tx, |i| *i, |i| i).expect("spawn");
        assert_eq!(w.offer(1), Offered::Queued);
        let t = Instant::now();
        while !matches!(w.offer(2), Offered::Gone(2)) {
            assert!(
                t.elapsed() < Duration::from_secs(10),
                "the worker never ended"
            );
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    }
}
