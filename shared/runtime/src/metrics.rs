//! Per-service Prometheus metrics and the HTTP endpoint that exposes them.
//!
//! Names are `layerguard_<service>_<what>_<unit>`; labels are bounded (topic names, kinds).
//! The endpoint serves `GET /metrics` (Prometheus text format 0.0.4, with the process
//! metrics: CPU, memory, open files) and `GET /health` (200 when healthy, 503 with the reason
//! otherwise: what container health checks ask).

use std::sync::{Arc, Mutex};

use prometheus::{
    Encoder, Histogram, HistogramOpts, IntCounter, IntCounterVec, IntGauge, Opts, Registry,
    TextEncoder,
};
use tokio::net::TcpListener;

use crate::Shutdown;
use crate::http::{self, Request, Response};

/// Latency histogram buckets, seconds: 1 ms to 10 s.
pub const LATENCY_BUCKETS: &[f64] = &[
    0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0,
];

/// The metrics registry of one service.
pub struct Metrics {
    registry: Registry,
    prefix: String,
    /// Messages received per topic.
    pub received: IntCounterVec,
    /// Payloads that failed to decode, per topic.
    pub decode_errors: IntCounterVec,
    /// Messages dropped because an inbox was full, per topic.
    pub inbox_dropped: IntCounterVec,
    /// Messages published per topic.
    pub published: IntCounterVec,
}

impl Metrics {
    /// A registry for `service` (e.g. `pose-fusion` gives prefix `layerguard_pose_fusion_`),
    /// with the process metrics and the message counters every service has.
    pub fn new(service: &str) -> prometheus::Result<Self> {
        let registry = Registry::new();
        registry.register(Box::new(
            prometheus::process_collector::ProcessCollector::for_self(),
        ))?;
        let prefix = format!("layerguard_{}_", service.replace('-', "_"));
        let vec = |name: &str, help: &str| -> prometheus::Result<IntCounterVec> {
            let v = IntCounterVec::new(Opts::new(format!("{prefix}{name}"), help), &["topic"])?;
            registry.register(Box::new(v.clone()))?;
            Ok(v)
        };
        let received = vec("received_messages_total", "Messages received, per topic.")?;
        let decode_errors = vec(
            "decode_errors_total",
            "Payloads that could not be decoded and were dropped, per topic.",
        )?;
        let inbox_dropped = vec(
            "inbox_dropped_total",
            "Messages dropped because the service fell behind, per topic.",
        )?;
        let published = vec("published_messages_total", "Messages published, per topic.")?;
        let up = IntGauge::new(format!("{prefix}up"), "1 while the service runs.")?;
        up.set(1);
        registry.register(Box::new(up))?;
        Ok(Self {
            registry,
            prefix,
            received,
            decode_errors,
            inbox_dropped,
            published,
        })
    }

    /// The metric name for `what`: `layerguard_<service>_<what>`.
    pub fn name(&self, what: &str) -> String {
        format!("{}{what}", self.prefix)
    }

    /// A registered counter.
    pub fn counter(&self, what: &str, help: &str) -> prometheus::Result<IntCounter> {
        let c = IntCounter::new(self.name(what), help)?;
        self.registry.register(Box::new(c.clone()))?;
        Ok(c)
    }

    /// A registered counter with labels.
    pub fn counter_vec(
        &self,
        what: &str,
        help: &str,
        labels: &[&str],
    ) -> prometheus::Result<IntCounterVec> {
        let c = IntCounterVec::new(Opts::new(self.name(what), help), labels)?;
        self.registry.register(Box::new(c.clone()))?;
        Ok(c)
    }

    /// A registered integer gauge.
    pub fn gauge(&self, what: &str, help: &str) -> prometheus::Result<IntGauge> {
        let g = IntGauge::new(self.name(what), help)?;
        self.registry.register(Box::new(g.clone()))?;
        Ok(g)
    }

    /// A registered floating-point gauge.
    pub fn float_gauge(&self, what: &str, help: &str) -> prometheus::Result<prometheus::Gauge> {
        let g = prometheus::Gauge::new(self.name(what), help)?;
        self.registry.register(Box::new(g.clone()))?;
        Ok(g)
    }

    /// A registered integer gauge with labels.
    pub fn gauge_vec(
        &self,
        what: &str,
        help: &str,
        labels: &[&str],
    ) -> prometheus::Result<prometheus::IntGaugeVec> {
        let g = prometheus::IntGaugeVec::new(Opts::new(self.name(what), help), labels)?;
        self.registry.register(Box::new(g.clone()))?;
        Ok(g)
    }

    /// A registered histogram; `buckets` default to [`LATENCY_BUCKETS`] when empty.
    pub fn histogram(
        &self,
        what: &str,
        help: &str,
        buckets: &[f64],
    ) -> prometheus::Result<Histogram> {
        let buckets = if buckets.is_empty() {
            LATENCY_BUCKETS
        } else {
            buckets
        };
        let h = Histogram::with_opts(
            HistogramOpts::new(self.name(what), help).buckets(buckets.to_vec()),
        )?;
        self.registry.register(Box::new(h.clone()))?;
        Ok(h)
    }

    /// The registry, for collectors of one's own.
    pub fn registry(&self) -> &Registry {
        &self.registry
    }

    /// Everything in Prometheus text format.
    pub fn render(&self) -> Vec<u8> {
        let mut out = Vec::new();
        // Encoding into a Vec only fails on a malformed metric family, which registration
        // has already refused.
        if let Err(e) = TextEncoder::new().encode(&self.registry.gather(), &mut out) {
            tracing::warn!("Could not encode the metrics: {e}.");
        }
        out
    }
}

/// Whether the service can do its job; shared by the service and the `/health` endpoint.
#[derive(Clone, Debug, Default)]
pub struct Health {
    problem: Arc<Mutex<Option<String>>>,
    note: Arc<Mutex<Option<String>>>,
}

impl Health {
    /// Marks the service healthy.
    pub fn set_ok(&self) {
        if let Ok(mut p) = self.problem.lock() {
            *p = None;
        }
    }

    /// Marks it unhealthy, with the reason.
    pub fn set_problem(&self, why: impl Into<String>) {
        if let Ok(mut p) = self.problem.lock() {
            *p = Some(why.into());
        }
    }

    /// A remark `/health` shows after `ok` without failing the check (e.g. a window over
    /// its deadline): the service still does its job, an operator should know.
    pub fn set_note(&self, note: impl Into<String>) {
        if let Ok(mut n) = self.note.lock() {
            *n = Some(note.into());
        }
    }

    /// The remark, if any.
    pub fn note(&self) -> Option<String> {
        self.note.lock().ok().and_then(|n| n.clone())
    }

    /// `None` when healthy, else the reason.
    pub fn problem(&self) -> Option<String> {
        self.problem
            .lock()
            .map(|p| p.clone())
            .unwrap_or_else(|_| Some("health state poisoned".into()))
    }
}

/// A deadline for one unit of work (a window): an overrun is counted
/// (`<prefix><name>_over_deadline_total`), logged, and named in `/health` (a note: the
/// window was still done, later than it should).
pub struct Deadline {
    limit: std::time::Duration,
    what: &'static str,
    over: prometheus::IntCounter,
    health: Health,
}

impl Deadline {
    /// `limit` for each `what` (e.g. "window"), counted in `metrics` as
    /// `<what>s_over_deadline_total`.
    pub fn new(
        metrics: &Metrics,
        health: &Health,
        what: &'static str,
        limit: std::time::Duration,
    ) -> prometheus::Result<Self> {
        let over = metrics.counter(
            &format!("{what}s_over_deadline_total"),
            &format!("{what}s whose work took longer than the deadline ({limit:?})."),
        )?;
        Ok(Self {
            limit,
            what,
            over,
            health: health.clone(),
        })
    }

    /// Records that `id` took `took`; true when that was over the deadline.
    pub fn record(&self, id: u64, took: std::time::Duration) -> bool {
        if took <= self.limit {
            return false;
        }
        self.over.inc();
        let note = format!(
            "{} {id} took {} ms, over its {} ms deadline ({} so far)",
            self.what,
            took.as_millis(),
            self.limit.as_millis(),
            self.over.get()
        );
        tracing::warn!("{note}.");
        self.health.set_note(note);
        true
    }
}

/// Binds the endpoint (port 0 picks a free port; the bound address is returned).
pub use crate::http::bind;

/// Serves `/metrics` and `/health` on `listener` until `shutdown`.
pub async fn serve(
    listener: TcpListener,
    metrics: Arc<Metrics>,
    health: Health,
    shutdown: Shutdown,
) {
    http::serve(listener, shutdown, 0, move |req| {
        answer(&req, &metrics, &health)
    })
    .await;
}

fn answer(req: &Request, metrics: &Metrics, health: &Health) -> Response {
    match (req.method.as_str(), req.path.as_str()) {
        ("GET" | "HEAD", "/metrics") => Response {
            status: "200 OK",
            content_type: "text/plain; version=0.0.4; charset=utf-8",
            body: metrics.render(),
        },
        ("GET" | "HEAD", "/health") => match health.problem() {
            None => match health.note() {
                None => Response::text("200 OK", "ok\n"),
                Some(note) => Response::text("200 OK", format!("ok\n{note}\n")),
            },
            Some(why) => Response::text("503 Service Unavailable", format!("{why}\n")),
        },
        ("GET" | "HEAD", _) => Response::text("404 Not Found", "try /metrics or /health\n"),
        _ => Response::text("405 Method Not Allowed", ""),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_window_over_its_deadline_is_counted_and_noted_without_failing_health() {
        let m = Metrics::new("t").unwrap();
        let health = Health::default();
        let d =
            Deadline::new(&m, &health, "window", std::time::Duration::from_millis(100)).unwrap();
        assert!(!d.record(1, std::time::Duration::from_millis(100)));
        assert_eq!(health.note(), None);
        assert!(d.record(7, std::time::Duration::from_millis(250)));
        assert_eq!(health.problem(), None, "still healthy");
        let note = health.note().unwrap_or_default();
        assert!(
            note.contains("window 7 took 250 ms, over its 100 ms deadline (1 so far)"),
            "{note}"
        );
        let text = String::from_utf8(m.render()).unwrap_or_default();
        assert!(
            text.contains("layerguard_t_windows_over_deadline_total 1"),
            "{text}"
        );
    }
    use std::net::SocketAddr;
    use std::time::Duration;
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    use tokio::net::TcpStream;

    async fn get(addr: SocketAddr, path: &str) -> String {
        let mut s = TcpStream::connect(addr).await.expect("connect");
        s.write_all(format!("GET {path} HTTP/1.1\r\nHost: x\r\n\r\n").as_bytes())
            .await
            .expect("send");
        let mut out = String::new();
        s.read_to_string(&mut out).await.expect("read");
        out
    }

    #[tokio::test]
    async fn serves_prometheus_text_and_health() {
        let m = Arc::new(Metrics::new("pose-fusion").expect("metrics"));
        let c = m.counter("profiles_total", "Profiles.").expect("counter");
        c.inc_by(3);
        let (l, addr) = bind(SocketAddr::from(([127, 0, 0, 1], 0)))
            .await
            .expect("bind");
        let (health, stop) = (Health::default(), Shutdown::new());
        tokio::spawn(serve(l, m, health.clone(), stop.clone()));
        let r = tokio::time::timeout(Duration::from_secs(5), get(addr, "/metrics"))
            .await
            .expect("in time");
        assert!(r.starts_with("HTTP/1.1 200 OK"), "{r}");
        assert!(r.contains("layerguard_pose_fusion_profiles_total 3"), "{r}");
        assert!(r.contains("layerguard_pose_fusion_up 1"), "{r}");
        assert!(r.contains("process_cpu_seconds_total"), "{r}");
        health.set_problem("robot state stale");
        let r = tokio::time::timeout(Duration::from_secs(5), get(addr, "/health"))
            .await
            .expect("in time");
        assert!(
            r.starts_with("HTTP/1.1 503") && r.contains("robot state stale"),
            "{r}"
        );
        let r = tokio::time::timeout(Duration::from_secs(5), get(addr, "/nope"))
            .await
            .expect("in time");
        assert!(r.starts_with("HTTP/1.1 404"), "{r}");
        stop.trigger();
    }
}
