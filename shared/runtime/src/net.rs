//! Zenoh wiring: sessions opened explicitly (config file, endpoints; no multicast scouting
//! unless asked), counted inboxes and sequenced publishers.
//!
//! An [`Inbox`] is a subscriber whose callback only pushes into a bounded queue: Zenoh's own
//! threads never block on a slow service. When the queue is full the oldest message is
//! dropped and counted (`inbox_dropped_total{topic}`); payloads that do not decode are
//! counted (`decode_errors_total{topic}`) and skipped; nothing is lost silently.

use std::collections::VecDeque;
use std::marker::PhantomData;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use layerguard_wire::{CellId, Message, Topic, decode, encode, msg::Header};
use prometheus::IntCounter;
use tokio::sync::Notify;
use zenoh::bytes::ZBytes;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::{Config, Session};

use crate::config::ZenohMode;
use crate::{Metrics, ZenohConfig};

/// The largest message a session takes, reassembled (`transport.link.rx.max_message_size`,
/// as deploy/zenoh/*.json5 set it; they say why): larger ones are dropped by zenoh.
pub const MAX_MESSAGE_BYTES: usize = 32 << 20;
const ZENOH_DEFAULT_MAX_MESSAGE: usize = 1 << 30;

/// Opens a Zenoh session as `cfg` says, with messages bounded to [`MAX_MESSAGE_BYTES`]
/// unless its config file sets a bound of its own. `identity` names this end's certificate
/// in `cfg.certs` (a service's name, `router`, `planner`, `observer`): see [`tls_keys`].
pub async fn open_session(cfg: &ZenohConfig, identity: &str) -> anyhow::Result<Session> {
    let mut config = match &cfg.config {
        Some(file) => Config::from_file(file)
            .map_err(|e| anyhow::anyhow!("{e}"))
            .with_context(|| format!("cannot load the zenoh config {}", file.display()))?,
        None => Config::default(),
    };
    let json_list = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
    let set = |config: &mut Config, key: &str, value: String| {
        config
            .insert_json5(key, &value)
            .map_err(|e| anyhow::anyhow!("zenoh config {key} = {value}: {e}"))
    };
    set(&mut config, "mode", format!("\"{}\"", cfg.mode.as_str()))?;
    if !cfg.connect.is_empty() {
        set(&mut config, "connect/endpoints", json_list(&cfg.connect))?;
    }
    if !cfg.listen.is_empty() {
        set(&mut config, "listen/endpoints", json_list(&cfg.listen))?;
    }
    set(
        &mut config,
        "scouting/multicast/enabled",
        cfg.multicast_scouting.to_string(),
    )?;
    // The endpoints the session will use: the flags', or else the file's.
    let mut endpoints = Vec::new();
    let keys: &[&str] = match cfg.mode {
        ZenohMode::Client => &["connect/endpoints"], // a client does not listen
        _ => &["connect/endpoints", "listen/endpoints"],
    };
    for key in keys {
        // A list, or one list per mode (zenoh's mode-dependent form).
        let value: serde_json::Value =
            serde_json::from_str(&config.get_json(key).unwrap_or_default()).unwrap_or_default();
        let list = match value {
            serde_json::Value::Object(mut modes) => modes.remove(cfg.mode.as_str()),
            v => Some(v),
        };
        endpoints.extend(
            list.and_then(|l| serde_json::from_value::<Vec<String>>(l).ok())
                .unwrap_or_default(),
        );
    }
    match &cfg.certs {
        Some(dir) => {
            if let Some(plain) = endpoints.iter().find(|e| !e.starts_with("quic/")) {
                anyhow::bail!(
                    "endpoint {plain}: with certificates ({}) every endpoint must be quic/...",
                    dir.display()
                );
            }
            for (key, value) in tls_keys(dir, identity)? {
                set(&mut config, key, value)?;
            }
        }
        None => {
            if let Some(plain) = endpoints.iter().find(|e| e.starts_with("tcp/")) {
                tracing::warn!(
                    "Plain TCP ({plain}): the bus is neither authenticated nor encrypted, and a \
                     router with the ACL refuses this session everything. Give --certs DIR \
                     (layerguard certs) and quic/ endpoints outside a test."
                );
            }
        }
    }
    // zenoh's own default bound on one message is 1 GiB; a file that sets another keeps it.
    let rx = "transport/link/rx/max_message_size";
    if config
        .get_json(rx)
        .is_ok_and(|v| v.trim() == ZENOH_DEFAULT_MAX_MESSAGE.to_string())
    {
        set(&mut config, rx, MAX_MESSAGE_BYTES.to_string())?;
    }
    zenoh::open(config)
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))
        .with_context(|| {
            format!(
                "cannot open a zenoh session (connect {:?}, listen {:?})",
                cfg.connect, cfg.listen
            )
        })
}

/// The zenoh TLS settings of `identity` from a `layerguard certs` directory: `ca.pem` the
/// only root, `<identity>.pem` and `.key` presented on connect and on listen, client
/// certificates required (mutual TLS), the router's name checked against its certificate.
/// Missing files are an error here, not a handshake failure later.
pub fn tls_keys(dir: &Path, identity: &str) -> anyhow::Result<Vec<(&'static str, String)>> {
    let file = |name: String| {
        let p = dir.join(&name);
        anyhow::ensure!(
            p.is_file(),
            "{} is missing: make the certificates with `layerguard certs --out {}`",
            p.display(),
            dir.display()
        );
        Ok(serde_json::Value::String(p.display().to_string()).to_string())
    };
    let (cert, key) = (
        file(format!("{identity}.pem"))?,
        file(format!("{identity}.key"))?,
    );
    Ok(vec![
        (
            "transport/link/tls/root_ca_certificate",
            file("ca.pem".into())?,
        ),
        ("transport/link/tls/connect_certificate", cert.clone()),
        ("transport/link/tls/connect_private_key", key.clone()),
        ("transport/link/tls/listen_certificate", cert),
        ("transport/link/tls/listen_private_key", key),
        ("transport/link/tls/enable_mtls", "true".into()),
        ("transport/link/tls/verify_name_on_connect", "true".into()),
    ])
}

/// True when a UDP socket of this machine is bound to `port` (read from /proc/net/udp and
/// udp6, without sending anything): how a launcher sees that a QUIC router is up, since
/// there is nothing to connect to.
pub fn udp_port_bound(port: u16) -> bool {
    let hex = format!(":{port:04X}");
    ["/proc/net/udp", "/proc/net/udp6"].iter().any(|file| {
        std::fs::read_to_string(file).is_ok_and(|text| {
            text.lines().skip(1).any(|line| {
                line.split_whitespace()
                    .nth(1)
                    .is_some_and(|local| local.ends_with(&hex))
            })
        })
    })
}

/// The bytes one inbox holds at most, whatever its message count: the largest real
/// message is a segmented window or a cloud chunk of a few MB, so 256 MiB is over a
/// hundred of them, while a peer cannot make a 4096-message inbox hold 4096 x
/// [`MAX_MESSAGE_BYTES`]. Over it, the oldest messages are dropped and counted.
pub const INBOX_BYTES: usize = 256 << 20;

struct Queue {
    /// The waiting payloads and their total length.
    items: Mutex<(VecDeque<ZBytes>, usize)>,
    capacity: usize,
    max_bytes: usize,
    ready: Notify,
    dropped: IntCounter,
}

impl Queue {
    /// Appends `payload`, dropping the oldest while the count or the bytes are over.
    fn push(&self, payload: ZBytes) {
        let Ok(mut guard) = self.items.lock() else {
            return;
        };
        let (items, bytes) = &mut *guard;
        let len = payload.len();
        while !items.is_empty() && (items.len() >= self.capacity || *bytes + len > self.max_bytes) {
            if let Some(old) = items.pop_front() {
                *bytes -= old.len();
            }
            self.dropped.inc();
        }
        *bytes += len;
        items.push_back(payload);
        drop(guard);
        self.ready.notify_one();
    }

    fn pop(&self) -> Option<ZBytes> {
        let mut guard = self.items.lock().ok()?;
        let (items, bytes) = &mut *guard;
        let payload = items.pop_front()?;
        *bytes -= payload.len();
        Some(payload)
    }
}

/// A counted, bounded, drop-oldest subscription that decodes `M`.
pub struct Inbox<M> {
    queue: Arc<Queue>,
    _subscriber: Subscriber<()>,
    decode_errors: IntCounter,
    received: IntCounter,
    topic: &'static str,
    last_warning: Option<Instant>,
    _m: PhantomData<fn() -> M>,
}

impl<M: Message> Inbox<M> {
    /// Subscribes to `topic` of `cell`; at most `capacity` messages wait. The metrics carry
    /// the topic's label.
    pub async fn declare(
        session: &Session,
        cell: &CellId,
        topic: Topic<M>,
        capacity: usize,
        metrics: &Metrics,
    ) -> anyhow::Result<Self> {
        let key = topic.key(cell);
        let topic = topic.label();
        let queue = Arc::new(Queue {
            items: Mutex::new((VecDeque::with_capacity(capacity.min(4096)), 0)),
            capacity: capacity.max(1),
            max_bytes: INBOX_BYTES,
            ready: Notify::new(),
            dropped: metrics.inbox_dropped.with_label_values(&[topic]),
        });
        let q = queue.clone();
        let subscriber = session
            .declare_subscriber(key.clone())
            .callback(move |sample| q.push(sample.payload().clone()))
            .await
            .map_err(|e| anyhow::anyhow!("{e}"))
            .with_context(|| format!("cannot subscribe to {key}"))?;
        Ok(Self {
            queue,
            _subscriber: subscriber,
            decode_errors: metrics.decode_errors.with_label_values(&[topic]),
            received: metrics.received.with_label_values(&[topic]),
            topic,
            last_warning: None,
            _m: PhantomData,
        })
    }

    /// The next message that decodes. Cancel-safe: use it in `select!` with the shutdown.
    pub async fn recv(&mut self) -> M {
        loop {
            if let Some(m) = self.try_recv() {
                return m;
            }
            self.queue.ready.notified().await;
        }
    }

    /// The next message that decodes, if one is waiting.
    pub fn try_recv(&mut self) -> Option<M> {
        loop {
            let payload = self.queue.pop()?;
            self.received.inc();
            match decode::<M>(&payload.to_bytes()) {
                Ok(m) => return Some(m),
                Err(e) => {
                    self.decode_errors.inc();
                    // One warning a second at most: a flood of garbage must not flood the log.
                    if self
                        .last_warning
                        .is_none_or(|t| t.elapsed() > Duration::from_secs(1))
                    {
                        tracing::warn!(
                            "Dropped an undecodable {} message on {}: {e}.",
                            M::NAME,
                            self.topic
                        );
                        self.last_warning = Some(Instant::now());
                    }
                }
            }
        }
    }
}

/// The liveliness tokens of a cell's services, as `(service, alive)` changes; the present
/// ones come first (history), then every change as it happens.
pub struct LivelinessWatch {
    _subscriber: Subscriber<()>,
    /// The changes.
    pub changes: tokio::sync::mpsc::UnboundedReceiver<(String, bool)>,
}

impl LivelinessWatch {
    /// Watches `layerguard/<cell>/health/*`.
    pub async fn declare(session: &Session, cell: &CellId) -> anyhow::Result<Self> {
        let (tx, changes) = tokio::sync::mpsc::unbounded_channel();
        let c = cell.clone();
        let subscriber = session
            .liveliness()
            .declare_subscriber(cell.health_all())
            .history(true)
            .callback(move |sample| {
                if let Some(service) = c.service_of_health_key(sample.key_expr().as_str()) {
                    let _ = tx.send((
                        service.to_owned(),
                        sample.kind() == zenoh::sample::SampleKind::Put,
                    ));
                }
            })
            .await
            .map_err(|e| anyhow::anyhow!("cannot watch the liveliness tokens: {e}"))?;
        Ok(Self {
            _subscriber: subscriber,
            changes,
        })
    }
}

/// How a stream is published.
#[derive(Clone, Copy, Debug)]
pub enum Flow {
    /// Data that must not be dropped by Zenoh (profiles, clouds, reports): congestion blocks.
    Data,
    /// Commands, replies and alerts: blocking, high priority, sent at once.
    Control,
}

/// A publisher that numbers its messages.
pub struct Outbox<M> {
    publisher: Publisher<'static>,
    seq: u64,
    published: IntCounter,
    _m: PhantomData<fn(M)>,
}

impl<M: Message> Outbox<M> {
    /// Declares a publisher on `topic` of `cell`.
    pub async fn declare(
        session: &Session,
        cell: &CellId,
        topic: Topic<M>,
        flow: Flow,
        metrics: &Metrics,
    ) -> anyhow::Result<Self> {
        let key = topic.key(cell);
        let topic = topic.label();
        let builder = session
            .declare_publisher(key.clone())
            .congestion_control(CongestionControl::Block);
        let builder = match flow {
            Flow::Data => builder.priority(Priority::Data),
            Flow::Control => builder.priority(Priority::InteractiveHigh).express(true),
        };
        let publisher = builder
            .await
            .map_err(|e| anyhow::anyhow!("{e}"))
            .with_context(|| format!("cannot declare a publisher on {key}"))?;
        Ok(Self {
            publisher,
            seq: 0,
            published: metrics.published.with_label_values(&[topic]),
            _m: PhantomData,
        })
    }

    /// The header of the next message: `stamp_ns` and the next sequence number.
    pub fn header(&mut self, stamp_ns: u64) -> Header {
        let h = Header {
            stamp_ns,
            seq: self.seq,
        };
        self.seq += 1;
        h
    }

    /// Publishes `m`.
    pub async fn put(&self, m: &M) -> anyhow::Result<()> {
        self.publisher
            .put(encode(m))
            .await
            .map_err(|e| anyhow::anyhow!("publish {}: {e}", M::NAME))?;
        self.published.inc();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn queue(capacity: usize, max_bytes: usize) -> Queue {
        Queue {
            items: Mutex::new((VecDeque::new(), 0)),
            capacity,
            max_bytes,
            ready: Notify::new(),
            dropped: IntCounter::new("dropped", "dropped").unwrap(),
        }
    }

    fn lengths(q: &Queue) -> Vec<usize> {
        std::iter::from_fn(|| q.pop()).map(|p| p.len()).collect()
    }

    #[test]
    fn an_inbox_drops_its_oldest_over_its_count_or_its_bytes() {
        let q = queue(3, 1000);
        for n in 1..=5 {
            q.push(ZBytes::from(vec![0u8; n]));
        }
        assert_eq!(lengths(&q), [3, 4, 5], "the count");
        assert_eq!(q.dropped.get(), 2);
        for n in [400, 400, 300] {
            q.push(ZBytes::from(vec![0u8; n]));
        }
        assert_eq!(lengths(&q), [400, 300], "the bytes: 1100 > 1000");
        // A message larger than the whole budget still gets in, alone.
        q.push(ZBytes::from(vec![0u8; 10]));
        q.push(ZBytes::from(vec![0u8; 5000]));
        assert_eq!(lengths(&q), [5000]);
        assert_eq!(
            q.items.lock().unwrap().1,
            0,
            "the byte count follows the pops"
        );
    }
}
