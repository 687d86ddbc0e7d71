//! layerguard-viewer: the live 3D view of a cell. A Foxglove WebSocket server: Foxglove or
//! Lichtblick opens `ws://host:8765` and shows the segmented cloud of each window, the cloud
//! of the layer as it grows, the defect regions on it, the TCP and its frame, and the
//! alerts, all as ROS 2 messages (CDR, `ros2msg` schemas) in metres and the `workpiece` frame.
//!
//! Layout:
//! - [`scene`]: the synchronous core, bus messages in and the viewer's messages out.
//! - [`foxglove`]: the protocol's ops and frames.
//! - [`run`]: the service: the cell's subscriptions, the core, and a WebSocket server whose
//!   clients each get the channels they subscribe to. A client that reads slower than the
//!   cell publishes loses the oldest messages (counted); nothing waits for a client.

pub mod foxglove;
pub mod scene;

use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};

use anyhow::Context;
use futures_util::{SinkExt, StreamExt};
use layerguard_runtime::{HasRuntime, RuntimeConfig, Service};
use layerguard_wire::keys;
use serde::Deserialize;
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::broadcast;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::handshake::server::{ErrorResponse, Request, Response};
use tokio_tungstenite::tungstenite::http::HeaderValue;

use foxglove::{ChannelInfo, ClientOp};
use scene::{Channel, Out, Scene, SceneParams};

/// Service name.
pub const NAME: &str = "viewer";

/// Service config (`deploy/config/viewer.toml` documents every key).
#[derive(Debug, Clone, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Shared runtime section.
    pub runtime: RuntimeConfig,
    /// The view.
    pub viewer: ViewerConfig,
}

/// The `[viewer]` section.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ViewerConfig {
    /// The WebSocket server's address; default `127.0.0.1:8765` (Foxglove's default port).
    pub listen: SocketAddr,
    /// Voxel edge of the layer cloud, mm; default 0.2.
    pub layer_voxel_mm: f32,
    /// Points at most in a layer cloud; default 300 000 (3.6 MB a message).
    pub max_layer_points: usize,
    /// Messages a client may fall behind before it loses the oldest; default 256.
    pub client_backlog: usize,
}

impl Default for ViewerConfig {
    fn default() -> Self {
        Self {
            listen: SocketAddr::from(([127, 0, 0, 1], 8765)),
            layer_voxel_mm: 0.2,
            max_layer_points: 300_000,
            client_backlog: 256,
        }
    }
}

impl HasRuntime for Config {
    fn runtime_mut(&mut self) -> &mut RuntimeConfig {
        &mut self.runtime
    }

    fn check(&self) -> anyhow::Result<()> {
        let v = &self.viewer;
        anyhow::ensure!(
            v.layer_voxel_mm.is_finite() && v.layer_voxel_mm >= 0.01,
            "viewer.layer_voxel_mm must be at least 0.01 mm, got {}",
            v.layer_voxel_mm
        );
        anyhow::ensure!(
            v.max_layer_points > 0,
            "viewer.max_layer_points must be positive"
        );
        anyhow::ensure!(
            v.client_backlog > 0,
            "viewer.client_backlog must be positive"
        );
        Ok(())
    }
}

/// The newest message of each channel, sent to a client when it subscribes.
type Latest = Arc<Mutex<HashMap<Channel, Arc<Out>>>>;

struct Counters {
    clients: prometheus::IntGauge,
    sent: prometheus::IntCounter,
    dropped: prometheus::IntCounter,
    refused: prometheus::IntCounter,
}

/// Runs the service until shutdown.
pub async fn run(svc: Service, cfg: Config) -> anyhow::Result<()> {
    let v = cfg.viewer;
    let m = &svc.metrics;
    let counters = Arc::new(Counters {
        clients: m.gauge("clients", "WebSocket clients connected.")?,
        sent: m.counter("messages_sent_total", "Messages sent to clients.")?,
        dropped: m.counter(
            "messages_dropped_total",
            "Messages a client lost because it fell behind.",
        )?,
        refused: m.counter(
            "client_ops_refused_total",
            "Client messages that were not a valid op.",
        )?,
    });
    let layer_points = m.gauge("layer_points", "Points in the current layer's cloud.")?;
    let left_out = m.counter(
        "layer_points_left_out_total",
        "Points not added to a full layer cloud.",
    )?;

    let mut windows = svc.inbox(keys::CLOUD_SEGMENTED, 8).await?;
    let mut reports = svc.inbox(keys::DEFECT_REPORT, 64).await?;
    let mut states = svc.inbox(keys::ROBOT_STATE, 64).await?;
    let mut alerts = svc.inbox(keys::ALERTS, 64).await?;

    let cell = svc.cell.as_str().to_owned();
    let channels: Arc<Vec<ChannelInfo>> = Arc::new(
        Channel::ALL
            .iter()
            .map(|c| ChannelInfo {
                id: c.id(),
                topic: c.topic(&cell),
                encoding: "cdr",
                schema_name: c.ty().name(),
                schema: c.ty().schema(),
                schema_encoding: "ros2msg",
            })
            .collect(),
    );
    let (tx, _) = broadcast::channel::<Arc<Out>>(v.client_backlog);
    let latest: Latest = Arc::default();

    let listener = TcpListener::bind(v.listen)
        .await
        .with_context(|| format!("cannot listen for WebSocket clients on {}", v.listen))?;
    tracing::info!(
        "Viewer on ws://{} (Foxglove WebSocket): open it in Foxglove or Lichtblick.",
        listener.local_addr().unwrap_or(v.listen)
    );
    let mut scene = Scene::new(SceneParams {
        voxel_mm: v.layer_voxel_mm,
        max_layer_points: v.max_layer_points,
    });
    let mut session_id = 0u64;
    loop {
        let out = tokio::select! {
            _ = svc.shutdown.wait() => break,
            accepted = listener.accept() => {
                match accepted {
                    Ok((stream, peer)) => {
                        session_id += 1;
                        let client = Client {
                            channels: channels.clone(),
                            latest: latest.clone(),
                            rx: tx.subscribe(),
                            counters: counters.clone(),
                            session: format!("{}-{session_id}", svc.cell),
                        };
                        let stop = svc.shutdown.clone();
                        tokio::spawn(async move {
                            tokio::select! {
                                _ = stop.wait() => {}
                                r = client.serve(stream) => if let Err(e) = r {
                                    tracing::info!("Viewer client {peer} left: {e}.");
                                }
                            }
                        });
                    }
                    Err(e) => tracing::warn!("Accepting a viewer client failed: {e}."),
                }
                continue;
            }
            w = windows.recv() => scene.on_window(&w),
            r = reports.recv() => scene.on_report(&r),
            s = states.recv() => scene.on_state(&s),
            a = alerts.recv() => scene.on_alert(&a),
        };
        layer_points.set(i64::try_from(scene.layer_points()).unwrap_or(i64::MAX));
        left_out.inc_by(scene.points_left_out - left_out.get());
        for o in out {
            let o = Arc::new(o);
            if let Ok(mut l) = latest.lock() {
                l.insert(o.channel, o.clone());
            }
            // No client: nothing to send, not an error.
            let _ = tx.send(o);
        }
    }
    Ok(())
}

/// One WebSocket client.
struct Client {
    channels: Arc<Vec<ChannelInfo>>,
    latest: Latest,
    rx: broadcast::Receiver<Arc<Out>>,
    counters: Arc<Counters>,
    session: String,
}

/// Accepts only clients that speak the Foxglove protocol, and says so in the answer.
#[allow(clippy::result_large_err)] // tungstenite's callback signature
fn protocol_check(req: &Request, mut resp: Response) -> Result<Response, ErrorResponse> {
    let offered = req
        .headers()
        .get_all("sec-websocket-protocol")
        .iter()
        .filter_map(|h| h.to_str().ok())
        .flat_map(|h| h.split(','))
        .any(|p| p.trim() == foxglove::SUBPROTOCOL);
    if !offered {
        let mut refusal = ErrorResponse::new(Some(format!(
            "this server speaks the {} subprotocol only",
            foxglove::SUBPROTOCOL
        )));
        *refusal.status_mut() = tokio_tungstenite::tungstenite::http::StatusCode::BAD_REQUEST;
        return Err(refusal);
    }
    resp.headers_mut().insert(
        "sec-websocket-protocol",
        HeaderValue::from_static(foxglove::SUBPROTOCOL),
    );
    Ok(resp)
}

impl Client {
    async fn serve(mut self, stream: TcpStream) -> anyhow::Result<()> {
        let mut ws = tokio_tungstenite::accept_hdr_async(stream, protocol_check).await?;
        self.counters.clients.inc();
        let result = self.talk(&mut ws).await;
        self.counters.clients.dec();
        let _ = ws.close(None).await;
        result
    }

    async fn talk(
        &mut self,
        ws: &mut tokio_tungstenite::WebSocketStream<TcpStream>,
    ) -> anyhow::Result<()> {
        ws.send(Message::text(foxglove::server_info(
            "layerguard viewer",
            &self.session,
        )))
        .await?;
        ws.send(Message::text(foxglove::advertise(&self.channels)))
            .await?;
        // Subscription id by channel.
        let mut subs: HashMap<Channel, u32> = HashMap::new();
        loop {
            tokio::select! {
                incoming = ws.next() => {
                    let Some(msg) = incoming else { return Ok(()) };
                    match msg? {
                        Message::Text(t) => self.on_op(ws, &mut subs, t.as_str()).await?,
                        Message::Close(_) => return Ok(()),
                        _ => {}
                    }
                }
                out = self.rx.recv() => match out {
                    Ok(o) => {
                        if let Some(sub) = subs.get(&o.channel) {
                            self.send(ws, *sub, &o).await?;
                        }
                    }
                    Err(broadcast::error::RecvError::Lagged(n)) => self.counters.dropped.inc_by(n),
                    Err(broadcast::error::RecvError::Closed) => return Ok(()),
                },
            }
        }
    }

    async fn send(
        &self,
        ws: &mut tokio_tungstenite::WebSocketStream<TcpStream>,
        sub: u32,
        o: &Out,
    ) -> anyhow::Result<()> {
        let frame = foxglove::message_frame(sub, o.stamp_ns, &o.cdr);
        ws.send(Message::binary(frame)).await?;
        self.counters.sent.inc();
        Ok(())
    }

    async fn on_op(
        &self,
        ws: &mut tokio_tungstenite::WebSocketStream<TcpStream>,
        subs: &mut HashMap<Channel, u32>,
        text: &str,
    ) -> anyhow::Result<()> {
        match foxglove::parse_client(text) {
            Ok(ClientOp::Subscribe(list)) => {
                for (sub, channel_id) in list {
                    let Some(channel) = Channel::of_id(channel_id) else {
                        ws.send(Message::text(foxglove::status(
                            1,
                            &format!("no channel {channel_id}"),
                        )))
                        .await?;
                        continue;
                    };
                    subs.insert(channel, sub);
                    // The newest of the channel at once: a late client sees the layer so far.
                    let newest = self
                        .latest
                        .lock()
                        .ok()
                        .and_then(|l| l.get(&channel).cloned());
                    if let Some(o) = newest {
                        self.send(ws, sub, &o).await?;
                    }
                }
            }
            Ok(ClientOp::Unsubscribe(ids)) => subs.retain(|_, s| !ids.contains(s)),
            Ok(ClientOp::Unsupported(op)) => {
                ws.send(Message::text(foxglove::status(
                    1,
                    &format!("op {op} is not offered by this server"),
                )))
                .await?;
            }
            Err(e) => {
                self.counters.refused.inc();
                ws.send(Message::text(foxglove::status(2, &e.0))).await?;
            }
        }
        Ok(())
    }
}
