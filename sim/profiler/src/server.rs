//! The emulator's runtime: the link server (one controlling client at a time, as a GigE
//! Vision device grants one control channel), the robot pose link, and the acquisition
//! thread that paces the sensor head in real time.
//!
//! Acquisition thread, per profile: the acquisition instant `t` follows the schedule
//! `t₀ + k / rate` (host wall clock); at shutter close + latency (`t + exposure/2 +
//! latency`) the thread looks up the TCP pose of `t`, ray-casts, encodes, and hands the
//! frame to the client's connection through a queue of 64 batches (profiles due within
//! the same 4 ms travel together). A full queue (client not reading) drops the profiles:
//! their counter values are spent, so the client sees the gap, as with a real sensor
//! whose host falls behind. Without a trustworthy pose for `t` nothing is acquired and
//! the counter does not advance (see [`crate::pose_link`]); if the head cannot keep up,
//! the schedule skips ahead rather than bursting.

use std::future::Future;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::Duration;

use layerguard_scancontrol::host_now_ns;
use layerguard_scancontrol::protocol::{
    ErrorCode, Frame, Status, check_points_per_profile, check_rate, parse_frame,
    profile_frame_header,
};
use layerguard_scancontrol::{BufferLayout, SensorModel};
use layerguard_synth::{LineScannerParams, Scene, SceneConfig};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{mpsc, watch};
use tokio::task::JoinSet;
use tracing::{info, warn};

use crate::pose_link::{PoseAt, PoseTrack, run_link};
use crate::sensor::{EmulatedSensor, SensorClock};
use crate::{EmulatorConfig, EmulatorError};

/// Batches of frames queued between the acquisition thread and the client's connection.
pub(crate) const SINK_DEPTH: usize = 64;
/// Least time between two wakes of the acquisition thread: at high rates the profiles due
/// within it leave together (eight per batch at 2000/s), which cuts the wake-ups and
/// context switches to 250/s. Arrivals jitter by up to this much, as they do behind a
/// GigE driver's interrupt moderation; the host's clock mapping takes the smallest
/// latency, so acquisition stamps are unaffected.
const BATCH_NS: u64 = 4_000_000;
/// Most profiles in one batch (when catching up).
const MAX_BATCH: u64 = 64;
/// How far behind schedule the thread may fall before it skips ahead.
const MAX_BEHIND_NS: u64 = 100_000_000;
/// Poll step while the pose of an instant is on its way.
const POSE_POLL: Duration = Duration::from_micros(200);

/// Totals of one run.
#[derive(Debug, Default)]
pub struct RunStats {
    /// Profiles acquired (counter values spent).
    pub acquired: AtomicU64,
    /// Profiles handed to a client's connection.
    pub sent: AtomicU64,
    /// Profiles dropped because the client's queue was full.
    pub dropped: AtomicU64,
    /// Scheduled acquisitions skipped for want of a pose.
    pub stale: AtomicU64,
    /// Scheduled acquisitions skipped because the head fell behind.
    pub late: AtomicU64,
}

impl RunStats {
    fn add(counter: &AtomicU64, n: u64) {
        counter.fetch_add(n, Ordering::Relaxed);
    }

    /// (acquired, sent, dropped, stale, late) as plain numbers.
    pub fn snapshot(&self) -> [u64; 5] {
        [
            &self.acquired,
            &self.sent,
            &self.dropped,
            &self.stale,
            &self.late,
        ]
        .map(|c| c.load(Ordering::Relaxed))
    }
}

/// The head's settings, as the link that holds it set them.
pub(crate) struct Control {
    pub(crate) layout: BufferLayout,
    latency_us: u32,
    pub(crate) rate_hz: f64,
    pub(crate) streaming: bool,
    /// Bumped by START and by a change of points: the schedule restarts.
    pub(crate) generation: u64,
    /// Where the acquired profiles go; `Some` while a link (TCP client or GigE Vision
    /// stream) holds the head.
    pub(crate) sink: Option<mpsc::Sender<Vec<u8>>>,
    pub(crate) shutdown: bool,
}

pub(crate) struct Shared {
    control: Mutex<Control>,
    pub(crate) wake: Condvar,
    stats: RunStats,
}

impl Shared {
    pub(crate) fn lock(&self) -> MutexGuard<'_, Control> {
        self.control.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn status(c: &Control) -> Status {
        Status {
            layout: c.layout,
            rate_hz: c.rate_hz,
            streaming: c.streaming,
            latency_us: c.latency_us,
        }
    }
}

/// A configured emulator, ready to run.
pub struct Emulator {
    config: EmulatorConfig,
    scene: Arc<Scene>,
    scanner: LineScannerParams,
    layout: BufferLayout,
}

impl Emulator {
    /// Compiles the scene and checks the configuration.
    pub fn new(config: EmulatorConfig, scene_config: &SceneConfig) -> Result<Self, EmulatorError> {
        config.check()?;
        let scene = Arc::new(Scene::new(scene_config)?);
        let layout = BufferLayout::layerguard(config.sensor.model, config.sensor.points)?;
        // Fail now, not at the first profile, if the scene's scanner is unusable.
        scene_config
            .scanner
            .clone()
            .points(u32::from(layout.points()))
            .check()?;
        Ok(Emulator {
            config,
            scene,
            scanner: scene_config.scanner.clone(),
            layout,
        })
    }

    /// The emulated sensor model.
    pub fn model(&self) -> SensorModel {
        self.layout.model()
    }

    /// Serves clients on `listener` until `shutdown` completes, then stops every task and
    /// returns the run's totals.
    pub async fn run(
        self,
        listener: TcpListener,
        shutdown: impl Future<Output = ()>,
    ) -> Result<RunStats, EmulatorError> {
        let (stop_tx, stop_rx) = watch::channel(false);
        let track = Arc::new(PoseTrack::new(Duration::from_millis(
            self.config.robot.max_sample_gap_ms,
        )));
        let link = tokio::spawn(run_link(
            self.config.robot.addr.clone(),
            Duration::from_millis(self.config.robot.reconnect_ms),
            track.clone(),
            stop_rx.clone(),
        ));
        let shared = Arc::new(Shared {
            control: Mutex::new(Control {
                layout: self.layout,
                latency_us: self.config.sensor.latency_us.round() as u32,
                rate_hz: self.config.sensor.rate_hz,
                streaming: false,
                generation: 0,
                sink: None,
                shutdown: false,
            }),
            wake: Condvar::new(),
            stats: RunStats::default(),
        });
        let head = EmulatedSensor::new(
            self.scene.clone(),
            self.scanner.clone(),
            self.layout,
            self.config.mount,
            SensorClock {
                power_up_host_ns: host_now_ns(),
                drift_ppm: self.config.sensor.clock_drift_ppm,
            },
            self.config.exposure_ns(),
            self.config.sensor.seed,
        )?;
        let pacing = Pacing {
            exposure_ns: self.config.exposure_ns(),
            latency: self.config.latency(),
        };
        let acquisition = {
            let (shared, track) = (shared.clone(), track.clone());
            std::thread::Builder::new()
                .name("acquisition".into())
                .spawn(move || acquisition_loop(&shared, &track, head, pacing))?
        };
        if let Ok(addr) = listener.local_addr() {
            info!(
                "Profiler emulator ({}) listening on {addr}.",
                self.model().name()
            );
        }
        let gige = if self.config.gige.enabled {
            let device =
                crate::gige::Device::bind(&self.config.gige, self.model()).map_err(|e| {
                    EmulatorError::Io(std::io::Error::new(
                        e.kind(),
                        format!("GigE Vision on {}:3956: {e}", self.config.gige.address),
                    ))
                })?;
            Some(tokio::spawn(crate::gige::serve(
                device,
                shared.clone(),
                stop_rx.clone(),
            )))
        } else {
            None
        };

        let mut clients = JoinSet::new();
        let mut report = tokio::time::interval(Duration::from_secs(10));
        let mut last = shared.stats.snapshot();
        tokio::pin!(shutdown);
        loop {
            tokio::select! {
                _ = &mut shutdown => break,
                accepted = listener.accept() => match accepted {
                    Ok((stream, peer)) => {
                        clients.spawn(serve_client(stream, peer.to_string(), shared.clone(), stop_rx.clone()));
                    }
                    Err(e) => warn!("Accepting a client failed: {e}."),
                },
                _ = report.tick() => {
                    let now = shared.stats.snapshot();
                    let d: Vec<u64> = now.iter().zip(last).map(|(n, l)| n - l).collect();
                    if d.iter().any(|&v| v > 0) {
                        info!(
                            "Last 10 s: {} profiles acquired, {} sent, {} dropped (client too slow), {} skipped without a pose, {} skipped behind schedule.",
                            d[0], d[1], d[2], d[3], d[4]
                        );
                    }
                    last = now;
                }
                Some(done) = clients.join_next(), if !clients.is_empty() => {
                    if let Err(e) = done {
                        warn!("A client connection task failed: {e}.");
                    }
                }
            }
        }

        info!("Profiler emulator shutting down.");
        let _ = stop_tx.send(true);
        {
            let mut c = shared.lock();
            c.shutdown = true;
            c.streaming = false;
            c.sink = None;
        }
        shared.wake.notify_all();
        while clients.join_next().await.is_some() {}
        if let Some(g) = gige {
            let _ = g.await;
        }
        let _ = link.await;
        let joined = tokio::task::spawn_blocking(move || acquisition.join()).await;
        if !matches!(joined, Ok(Ok(()))) {
            warn!("The acquisition thread ended abnormally.");
        }
        let stats = Arc::try_unwrap(shared).map(|s| s.stats).unwrap_or_default();
        Ok(stats)
    }
}

#[derive(Debug, Clone, Copy)]
struct Pacing {
    exposure_ns: u64,
    latency: Duration,
}

/// Waits until host time `host_ns`; `false` if the stream stopped or the emulator is
/// shutting down meanwhile (every change of the control state wakes the wait).
fn pause_until(shared: &Shared, host_ns: u64, generation: u64) -> bool {
    let mut c = shared.lock();
    loop {
        if c.shutdown || !c.streaming || c.generation != generation {
            return false;
        }
        let now = host_now_ns();
        if now >= host_ns {
            return true;
        }
        c = shared
            .wake
            .wait_timeout(c, Duration::from_nanos(host_ns - now))
            .unwrap_or_else(|e| e.into_inner())
            .0;
    }
}

fn acquisition_loop(shared: &Shared, track: &PoseTrack, mut head: EmulatedSensor, pacing: Pacing) {
    let latency_ns = u64::try_from(pacing.latency.as_nanos()).unwrap_or(u64::MAX);
    let lead = pacing.exposure_ns / 2 + latency_ns;
    let mut generation = u64::MAX;
    let (mut next_ns, mut earliest_wake) = (0u64, 0u64);
    loop {
        let (layout, rate_hz, sink, current) = {
            let mut c = shared.lock();
            while !(c.shutdown || (c.streaming && c.sink.is_some())) {
                c = shared.wake.wait(c).unwrap_or_else(|e| e.into_inner());
            }
            match (&c.sink, c.shutdown) {
                (Some(sink), false) => (c.layout, c.rate_hz, sink.clone(), c.generation),
                _ => return,
            }
        };
        if current != generation {
            if *head.layout() != layout && head.set_layout(layout).is_err() {
                warn!(
                    "The scanner cannot run {} points per profile; stopping the stream.",
                    layout.points()
                );
                shared.lock().streaming = false;
                continue;
            }
            generation = current;
            next_ns = host_now_ns();
            earliest_wake = 0;
        }
        if !pause_until(shared, (next_ns + lead).max(earliest_wake), generation) {
            continue;
        }
        let now = host_now_ns();
        earliest_wake = now + BATCH_NS;

        // Every profile due to leave by now, each encoded straight into its frame.
        let period_ns = (1e9 / rate_hz) as u64;
        let mut batch = Vec::with_capacity(8 * (layout.buffer_len() + 5));
        let mut acquired = 0u64;
        while next_ns + lead <= now && acquired < MAX_BATCH {
            let t = next_ns;
            next_ns += period_ns;
            let Some(tcp) = pose_of(track, t, t + lead + latency_ns) else {
                RunStats::add(&shared.stats.stale, 1);
                continue;
            };
            let mark = batch.len();
            profile_frame_header(layout.buffer_len(), &mut batch);
            match head.acquire(t, &tcp, &mut batch) {
                Ok(()) => acquired += 1,
                Err(_) => batch.truncate(mark),
            }
        }
        if acquired > 0 {
            RunStats::add(&shared.stats.acquired, acquired);
            let still_on = {
                let c = shared.lock();
                c.streaming && c.generation == generation
            };
            if still_on {
                match sink.try_send(batch) {
                    Ok(()) => RunStats::add(&shared.stats.sent, acquired),
                    Err(mpsc::error::TrySendError::Full(_)) => {
                        RunStats::add(&shared.stats.dropped, acquired)
                    }
                    Err(mpsc::error::TrySendError::Closed(_)) => {}
                }
            }
        }

        let now = host_now_ns();
        if now > next_ns + lead + MAX_BEHIND_NS {
            let behind = (now - next_ns - lead) as f64 * rate_hz / 1e9;
            RunStats::add(&shared.stats.late, behind as u64);
            next_ns = now - lead;
        }
    }
}

/// The TCP pose at `t`, waiting for its sample until host time `deadline`.
fn pose_of(
    track: &PoseTrack,
    t: u64,
    deadline: u64,
) -> Option<layerguard_geometry::Isometry3<f64>> {
    loop {
        match track.pose_at(t) {
            PoseAt::Pose(p) => return Some(p),
            PoseAt::NotYet if host_now_ns() < deadline => std::thread::sleep(POSE_POLL),
            PoseAt::NotYet | PoseAt::Stale => return None,
        }
    }
}

/// Serves one connection; a second client while one holds the sensor gets `ERROR` (busy).
async fn serve_client(
    mut stream: TcpStream,
    peer: String,
    shared: Arc<Shared>,
    mut shutdown: watch::Receiver<bool>,
) {
    let _ = stream.set_nodelay(true);
    let (tx, mut rx) = mpsc::channel::<Vec<u8>>(SINK_DEPTH);
    let mut out = Vec::new();
    let accepted = {
        let mut c = shared.lock();
        if c.sink.is_some() || c.shutdown {
            Frame::Error {
                code: ErrorCode::Busy,
                message: "another client holds the sensor".into(),
            }
            .encode(&mut out);
            false
        } else {
            c.sink = Some(tx);
            Frame::Hello(Shared::status(&c)).encode(&mut out);
            true
        }
    };
    if stream.write_all(&out).await.is_err() || !accepted {
        if accepted {
            release(&shared);
        } else {
            info!("Refused client {peer}: another client holds the sensor.");
        }
        return;
    }
    info!("Client {peer} connected.");

    let mut inbound: Vec<u8> = Vec::with_capacity(4096);
    let end = loop {
        tokio::select! {
            _ = shutdown.changed() => break "shutdown",
            frame = rx.recv() => match frame {
                Some(frame) => if stream.write_all(&frame).await.is_err() { break "write failed" },
                None => break "stream closed",
            },
            read = stream.read_buf(&mut inbound) => match read {
                Ok(0) | Err(_) => break "disconnected",
                Ok(_) => {
                    out.clear();
                    let mut used = 0;
                    let mut fatal = false;
                    loop {
                        match parse_frame(&inbound[used..]) {
                            Ok(Some((request, n))) => {
                                used += n;
                                let reply = handle(&shared, request, &mut rx);
                                reply.encode(&mut out);
                            }
                            Ok(None) => break,
                            Err(e) => {
                                Frame::Error { code: ErrorCode::Malformed, message: e.to_string() }.encode(&mut out);
                                fatal = true;
                                break;
                            }
                        }
                    }
                    inbound.drain(..used);
                    if stream.write_all(&out).await.is_err() { break "write failed" }
                    if fatal { break "malformed request" }
                }
            },
        }
    };
    release(&shared);
    info!("Client {peer} gone ({end}); the stream is stopped.");
}

/// The client is gone: stop streaming and free the sensor for the next client.
fn release(shared: &Shared) {
    let mut c = shared.lock();
    c.streaming = false;
    c.sink = None;
    shared.wake.notify_all();
}

fn refuse(code: ErrorCode, message: String) -> Frame {
    Frame::Error { code, message }
}

fn handle(shared: &Shared, request: Frame, queued: &mut mpsc::Receiver<Vec<u8>>) -> Frame {
    let mut c = shared.lock();
    match request {
        Frame::Query => {}
        Frame::SetPoints(points) => {
            if let Err(e) = check_points_per_profile(points) {
                return refuse(ErrorCode::Points, e);
            }
            if c.streaming {
                return refuse(
                    ErrorCode::State,
                    "stop the stream before changing points per profile".into(),
                );
            }
            match c.layout.with_points(points) {
                Ok(layout) => {
                    c.layout = layout;
                    c.generation += 1;
                }
                Err(e) => return refuse(ErrorCode::Points, e.to_string()),
            }
        }
        Frame::SetRate(rate) => {
            if let Err(e) = check_rate(rate) {
                return refuse(ErrorCode::Rate, e);
            }
            c.rate_hz = rate;
        }
        Frame::Start => {
            if !c.streaming {
                c.streaming = true;
                c.generation += 1;
            }
        }
        Frame::Stop => {
            c.streaming = false;
            // Profiles acquired before the stop are not sent after its reply.
            while queued.try_recv().is_ok() {}
        }
        Frame::Hello(_) | Frame::Status(_) | Frame::Error { .. } | Frame::Profile(_) => {
            return refuse(
                ErrorCode::Unsupported,
                "that frame is sent by the emulator, not to it".into(),
            );
        }
    }
    shared.wake.notify_all();
    Frame::Status(Shared::status(&c))
}
