//! `layerguard alert-inbox`: a webhook listener for alert notifications.
//!
//! Alertmanager (`deploy/alertmanager/alertmanager.yml`) and Grafana's contact point post
//! their notifications here by default, so a fresh cell delivers its alerts somewhere a
//! person can see them: each alert is logged as one line (status, name, cell, severity,
//! summary, description), and the newest notifications are served as JSON on
//! `GET /notifications`. Point the receivers at your chat or pager webhook instead to get
//! them on a phone (README, "Alerts on a phone").
//!
//! Accepted: `POST` of a JSON object with an `alerts` array, the payload of Alertmanager's
//! webhook (version 4) and of Grafana's webhook contact point. Anything else is answered
//! 400 and counted in the log; it is never stored.

use std::collections::VecDeque;
use std::net::SocketAddr;
use std::process::ExitCode;
use std::sync::{Arc, Mutex};

use anyhow::Context;
use layerguard_runtime::Shutdown;
use layerguard_runtime::http::{self, Request, Response};
use serde_json::{Value, json};

/// Arguments of `layerguard alert-inbox`.
#[derive(clap::Args)]
pub struct Args {
    /// Address to listen on.
    #[arg(long, value_name = "ADDR", default_value = "0.0.0.0:9095")]
    listen: SocketAddr,
    /// Notifications kept for `GET /notifications` (the oldest go first).
    #[arg(long, value_name = "N", default_value_t = 500)]
    keep: usize,
}

/// Largest notification accepted, bytes (Alertmanager's for a group of a few hundred
/// alerts stays well under it).
const MAX_BODY: usize = 1 << 20;

/// Runs the listener until SIGTERM or Ctrl-C.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    layerguard_runtime::service::init_tracing();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    rt.block_on(async {
        let shutdown = Shutdown::new();
        shutdown.trigger_on_signals()?;
        let (listener, addr) = http::bind(args.listen)
            .await
            .with_context(|| format!("cannot listen on {}", args.listen))?;
        tracing::info!(
            "Alert inbox listening on http://{addr} (POST a webhook, GET /notifications)."
        );
        let inbox = Inbox::new(args.keep);
        http::serve(listener, shutdown, MAX_BODY, move |req| inbox.handle(req)).await;
        Ok(ExitCode::SUCCESS)
    })
}

/// The notifications received, newest last, at most `keep`.
#[derive(Clone)]
struct Inbox {
    kept: Arc<Mutex<VecDeque<Value>>>,
    keep: usize,
}

impl Inbox {
    fn new(keep: usize) -> Self {
        Self {
            kept: Arc::new(Mutex::new(VecDeque::with_capacity(keep.min(1024)))),
            keep: keep.max(1),
        }
    }

    fn handle(&self, req: Request) -> Response {
        match (req.method.as_str(), req.path.as_str()) {
            ("POST", path) => self.receive(path, &req.body),
            ("GET" | "HEAD", "/notifications") => {
                let kept = self.kept.lock().map(|k| k.clone()).unwrap_or_default();
                Response {
                    status: "200 OK",
                    content_type: "application/json",
                    body: Value::Array(kept.into()).to_string().into_bytes(),
                }
            }
            ("GET" | "HEAD", "/health") => Response::text("200 OK", "ok\n"),
            ("GET" | "HEAD", _) => Response::text(
                "404 Not Found",
                "POST a webhook notification, GET /notifications or /health\n",
            ),
            _ => Response::text("405 Method Not Allowed", ""),
        }
    }

    fn receive(&self, path: &str, body: &[u8]) -> Response {
        let payload: Value = match serde_json::from_slice(body) {
            Ok(v) => v,
            Err(e) => {
                tracing::warn!("POST {path}: refused, not JSON ({e}).");
                return Response::text("400 Bad Request", format!("not JSON: {e}\n"));
            }
        };
        let Some(alerts) = payload["alerts"].as_array() else {
            tracing::warn!("POST {path}: refused, no `alerts` array.");
            return Response::text("400 Bad Request", "no `alerts` array\n");
        };
        for a in alerts {
            tracing::warn!("{}", describe(path, a));
        }
        let received = json!({
            "path": path,
            "received_unix_ms": layerguard_wire::now_ns() / 1_000_000,
            "payload": payload,
        });
        if let Ok(mut kept) = self.kept.lock() {
            if kept.len() == self.keep {
                kept.pop_front();
            }
            kept.push_back(received);
        }
        Response::text("200 OK", "")
    }
}

/// One alert of a notification as a log line.
fn describe(path: &str, a: &Value) -> String {
    let s = |v: &Value| v.as_str().unwrap_or("?").to_owned();
    let labels = &a["labels"];
    let mut line = format!(
        "{path}: {} {} (cell {}, severity {})",
        s(&a["status"]).to_uppercase(),
        s(&labels["alertname"]),
        s(&labels["cell"]),
        s(&labels["severity"]),
    );
    for key in ["summary", "description"] {
        if let Some(t) = a["annotations"][key].as_str() {
            line.push_str(": ");
            line.push_str(t);
        }
    }
    line
}

#[cfg(test)]
mod tests {
    use super::*;

    fn post(inbox: &Inbox, path: &str, body: &str) -> Response {
        inbox.handle(Request {
            method: "POST".into(),
            path: path.into(),
            body: body.as_bytes().to_vec(),
        })
    }

    fn kept(inbox: &Inbox) -> Vec<Value> {
        let r = inbox.handle(Request {
            method: "GET".into(),
            path: "/notifications".into(),
            body: Vec::new(),
        });
        assert_eq!(r.status, "200 OK");
        serde_json::from_slice(&r.body).expect("JSON")
    }

    /// Alertmanager's webhook payload (version 4), as its notifier sends it.
    const FIRING: &str = r#"{"version":"4","groupKey":"{}/{severity=\"critical\"}:{alertname=\"DefectFound\", cell=\"cell-1\"}","status":"firing","receiver":"operator-pager","groupLabels":{"alertname":"DefectFound","cell":"cell-1"},"commonLabels":{"alertname":"DefectFound","cell":"cell-1","severity":"critical"},"commonAnnotations":{},"externalURL":"http://alertmanager:9093","alerts":[{"status":"firing","labels":{"alertname":"DefectFound","cell":"cell-1","severity":"critical"},"annotations":{"summary":"Surface defect found in cell cell-1","description":"bulge at x 3.1 mm"},"startsAt":"2026-12-17T15:00:00Z","endsAt":"0001-01-01T00:00:00Z","generatorURL":"","fingerprint":"a1"}]}"#;

    #[test]
    fn a_webhook_notification_is_kept_and_served_back() {
        let inbox = Inbox::new(10);
        assert_eq!(post(&inbox, "/pager", FIRING).status, "200 OK");
        let k = kept(&inbox);
        assert_eq!(k.len(), 1);
        assert_eq!(k[0]["path"], "/pager");
        assert_eq!(k[0]["payload"]["alerts"][0]["labels"]["cell"], "cell-1");
        assert!(k[0]["received_unix_ms"].as_u64().is_some_and(|t| t > 0));
        let line = describe("/pager", &k[0]["payload"]["alerts"][0]);
        assert_eq!(
            line,
            "/pager: FIRING DefectFound (cell cell-1, severity critical): Surface defect found \
             in cell cell-1: bulge at x 3.1 mm"
        );
    }

    #[test]
    fn what_is_no_notification_is_refused_and_not_kept() {
        let inbox = Inbox::new(10);
        for bad in ["", "{", "[]", r#"{"alerts": 3}"#, "\u{0}\u{ff}"] {
            let r = post(&inbox, "/pager", bad);
            assert_eq!(r.status, "400 Bad Request", "{bad:?}");
        }
        assert!(kept(&inbox).is_empty());
        let r = inbox.handle(Request {
            method: "DELETE".into(),
            path: "/notifications".into(),
            body: Vec::new(),
        });
        assert_eq!(r.status, "405 Method Not Allowed");
    }

    #[test]
    fn only_the_newest_notifications_are_kept() {
        let inbox = Inbox::new(3);
        for i in 0..5 {
            post(&inbox, &format!("/n{i}"), r#"{"alerts": []}"#);
        }
        let paths: Vec<String> = kept(&inbox)
            .iter()
            .map(|n| n["path"].as_str().unwrap_or_default().to_owned())
            .collect();
        assert_eq!(paths, ["/n2", "/n3", "/n4"]);
    }
}
