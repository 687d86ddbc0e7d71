//! layerguard-profiler: the paper's sensor-capturing node as a service. It drives the laser
//! line profiler (a scanCONTROL over GigE Vision, real or emulated; the emulator's own TCP
//! link; or a recording), sets points per profile and rate,
//! stamps each profile with its acquisition time (the shutter time of the profile's
//! trailer mapped to the host clock, not its arrival time), counts the profiles lost from
//! the sensor's profile counter, and publishes `profiler/profile`: the valid points
//! `(x, z)` in the sensor frame (y = 0).
//!
//! Layout:
//! - [`sensor`]: the [`sensor::Sensor`] trait and its drivers (emulator stream, replay).
//! - [`gige`]: the GigE Vision driver (aravis), the scanCONTROL SDK's configure sequence.
//! - [`capture`]: the synchronous core: decode, stamp, count gaps.
//! - [`run`]: the service. A truncated or garbled buffer is dropped and counted
//!   (`buffers_dropped_total`); no buffer for `silent_after_ms` turns `/health` unhealthy;
//!   a lost link is retried with backoff. Optionally every buffer is recorded to a file
//!   that the replay driver plays back.

pub mod capture;
pub mod gige;
pub mod sensor;

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use layerguard_runtime::net::Flow;
use layerguard_runtime::{HasRuntime, RuntimeConfig, Service};
use layerguard_scancontrol::{ClockParams, CounterStep, RecordingWriter, Transmission};
use layerguard_wire::keys;
use layerguard_wire::msg::Profile;
use layerguard_wire::{now_ns, points};
use serde::Deserialize;

use capture::Capture;
use sensor::{EmulatorSensor, ReplaySensor, Sensor, SensorEvent};

/// Service name.
pub const NAME: &str = "profiler";

/// Where profiles come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Source {
    /// A scanCONTROL over GigE Vision (the real sensor, or the emulator's GigE Vision
    /// device), through aravis.
    Gige,
    /// The profiler emulator's own TCP link.
    Emulator,
    /// A recording.
    Replay,
}

/// The `[sensor]` section.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorConfig {
    /// Source (default `emulator`).
    pub source: Source,
    /// `gige`: the sensor's IP address or aravis device id; `emulator`: the emulator's
    /// link, host:port (default `127.0.0.1:7401`).
    pub address: String,
    /// Points per profile: 160, 320, 640 or 1280 (default 1280).
    pub points: u16,
    /// Profiles per second (default 192: the 2950-50's specified range, field 2, at its
    /// full rate). Over GigE Vision the sensor runs the nearest rate its 10 µs shutter
    /// and idle steps allow, at most the measuring field's (see `measuring_field`).
    pub rate_hz: f64,
    /// `gige`: the measuring field, 0..=127 (default 2, which covers the 2950-50's
    /// specified range: 192 Hz at most; field 0, the factory default, 144 Hz; 2000 Hz
    /// needs fields 122..=127 and container transmission).
    pub measuring_field: u8,
    /// `gige`: `partial` (bytes 0..8 of every point, the default), `profile` (all 64),
    /// or `container` (Z and X rows, many profiles per frame; needed above 1 kHz).
    pub transmission: gige::TransmissionMode,
    /// `gige`, container transmission: profiles per frame (default 16).
    pub container_profiles: u16,
    /// `gige`: shutter (exposure) time, µs, in 10 µs steps (default 100, the factory
    /// default); idle time is what the rate leaves.
    pub shutter_us: u32,
    /// `gige`: data bytes per GVSP packet (default 1024, the SDK's; 36 bytes of headers
    /// come on top).
    pub packet_bytes: u32,
    /// `gige`: heartbeat timeout written to the device, ms (default 3000, what the SDK
    /// writes for its "1000 ms").
    pub heartbeat_ms: u32,
    /// `gige`: ask for lost packets again (default true; the SDK turns it off).
    pub packet_resend: bool,
    /// `gige`: from shutter close to the buffer leaving the sensor, µs (default 6000).
    /// The device does not report it: measure it for a real sensor (a profile's trailer
    /// time against its arrival with the host clock synchronised); 6000 is the
    /// emulator's default.
    pub latency_us: u32,
    /// First reconnection delay, ms (default 100); doubles up to `reconnect_max_ms`.
    pub reconnect_initial_ms: u64,
    /// Longest reconnection delay, ms (default 5000).
    pub reconnect_max_ms: u64,
    /// No buffer for this long turns the service unhealthy, ms (default 500).
    pub silent_after_ms: u64,
}

impl Default for SensorConfig {
    fn default() -> Self {
        Self {
            source: Source::Emulator,
            address: "127.0.0.1:7401".into(),
            points: 1280,
            rate_hz: 192.0,
            measuring_field: 2,
            transmission: gige::TransmissionMode::Partial,
            container_profiles: 16,
            shutter_us: 100,
            packet_bytes: 1024,
            heartbeat_ms: 3000,
            packet_resend: true,
            latency_us: 6000,
            reconnect_initial_ms: 100,
            reconnect_max_ms: 5000,
            silent_after_ms: 500,
        }
    }
}

/// The `[replay]` section (used when `sensor.source = "replay"`).
#[derive(Debug, Clone, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct ReplayConfig {
    /// The recording.
    pub file: Option<PathBuf>,
    /// Playback speed: 1 real time, 10 ten times faster, 0 as fast as possible (default 1).
    pub speed: Option<f64>,
}

/// Service config (`deploy/config/profiler.toml` documents every key).
#[derive(Debug, Clone, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Shared runtime section.
    pub runtime: RuntimeConfig,
    /// The sensor.
    pub sensor: SensorConfig,
    /// Replay.
    pub replay: ReplayConfig,
    /// Record every buffer received to this file (default: no recording).
    pub record: Option<PathBuf>,
}

impl HasRuntime for Config {
    fn runtime_mut(&mut self) -> &mut RuntimeConfig {
        &mut self.runtime
    }
}

/// Runs the service until shutdown (or, for a replay, until the recording ends).
pub async fn run(svc: Service, cfg: Config) -> anyhow::Result<()> {
    let s = &cfg.sensor;
    layerguard_scancontrol::protocol::check_points_per_profile(s.points)
        .map_err(|e| anyhow::anyhow!("sensor.points: {e}"))?;
    layerguard_scancontrol::protocol::check_rate(s.rate_hz)
        .map_err(|e| anyhow::anyhow!("sensor.rate_hz: {e}"))?;
    match s.source {
        Source::Gige => {
            let container = s.transmission == gige::TransmissionMode::Container;
            let timing = layerguard_scancontrol::timing::timing_for(
                s.rate_hz,
                s.measuring_field,
                s.shutter_us,
                container,
            )
            .map_err(|e| anyhow::anyhow!("sensor.rate_hz: {e}"))?;
            if (timing.rate_hz() - s.rate_hz).abs() > 1e-6 * s.rate_hz {
                tracing::info!(
                    "sensor.rate_hz = {}: the sensor runs {:.3} profiles/s (shutter {} us + idle {} us).",
                    s.rate_hz,
                    timing.rate_hz(),
                    timing.shutter * 10,
                    timing.idle * 10
                );
            }
            anyhow::ensure!(
                !container || (1..=4096).contains(&s.container_profiles),
                "sensor.container_profiles = {} must be in 1..=4096",
                s.container_profiles
            );
            anyhow::ensure!(
                (64..=8192).contains(&s.packet_bytes) && s.packet_bytes.is_multiple_of(4),
                "sensor.packet_bytes = {} must be a multiple of 4 in 64..=8192",
                s.packet_bytes
            );
            anyhow::ensure!(
                (500..=600_000).contains(&s.heartbeat_ms),
                "sensor.heartbeat_ms = {} must be in 500..=600000",
                s.heartbeat_ms
            );
            let sensor = gige::GigeSensor::start(gige::GigeSettings {
                address: s.address.clone(),
                points: s.points,
                mode: s.transmission,
                container_profiles: s.container_profiles,
                field: s.measuring_field,
                timing,
                packet_bytes: s.packet_bytes,
                heartbeat_ms: s.heartbeat_ms,
                packet_resend: s.packet_resend,
                latency: Duration::from_micros(u64::from(s.latency_us)),
                backoff: (
                    Duration::from_millis(s.reconnect_initial_ms),
                    Duration::from_millis(s.reconnect_max_ms),
                ),
            })?;
            capture(svc, &cfg, sensor).await
        }
        Source::Emulator => {
            let sensor = EmulatorSensor::new(
                s.address.clone(),
                s.points,
                s.rate_hz,
                Duration::from_millis(s.reconnect_initial_ms),
                Duration::from_millis(s.reconnect_max_ms),
            );
            capture(svc, &cfg, sensor).await
        }
        Source::Replay => {
            let file = cfg
                .replay
                .file
                .clone()
                .context("sensor.source = \"replay\" needs replay.file")?;
            let speed = cfg.replay.speed.unwrap_or(1.0);
            anyhow::ensure!(
                speed.is_finite() && speed >= 0.0,
                "replay.speed = {speed} must be >= 0"
            );
            let sensor = ReplaySensor::open(&file, speed, s.rate_hz)
                .with_context(|| format!("cannot replay {}", file.display()))?;
            capture(svc, &cfg, sensor).await
        }
    }
}

async fn capture<S: Sensor + 'static>(
    svc: Service,
    cfg: &Config,
    mut sensor: S,
) -> anyhow::Result<()> {
    let m = &svc.metrics;
    let profiles = m.counter("profiles_total", "Profiles published.")?;
    let points_total = m.counter("points_total", "Valid points published.")?;
    let dropped = m.counter_vec(
        "buffers_dropped_total",
        "Buffers dropped, by reason.",
        &["reason"],
    )?;
    let missing = m.counter(
        "profiles_missing_total",
        "Profiles the sensor's counter says were lost.",
    )?;
    let gaps = m.counter("gaps_total", "Runs of lost profiles.")?;
    let resyncs = m.counter(
        "clock_resyncs_total",
        "Restarts of the sensor-to-host clock mapping.",
    )?;
    let links = m.counter(
        "sensor_connections_total",
        "Connections made to the sensor.",
    )?;
    let latency = m.histogram(
        "acquisition_latency_seconds",
        "From a profile's shutter to its arrival.",
        &[0.0005, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1],
    )?;
    let rate = m.float_gauge("rate_hz", "Profiles per second the sensor is set to.")?;
    let points_cfg = m.gauge(
        "points_per_profile",
        "Points per profile the sensor is set to.",
    )?;
    let connected = m.gauge("sensor_connected", "1 while the sensor streams.")?;
    for r in ["garbled", "no_layout", "incomplete", "late"] {
        dropped.with_label_values(&[r]);
    }
    let gvsp = m.counter_vec(
        "gvsp_packets_total",
        "GigE Vision stream packets: asked for again (resend_requested), received again (resent), given up (missing).",
        &["kind"],
    )?;
    for k in ["resend_requested", "resent", "missing"] {
        gvsp.with_label_values(&[k]);
    }
    let mut out = svc.outbox(keys::PROFILE, Flow::Data).await?;
    let clock = ClockParams::default();
    let mut cap: Option<Capture> = None;
    let mut recorder: Option<RecordingWriter<std::io::BufWriter<std::fs::File>>> = None;
    let silent_after = Duration::from_millis(cfg.sensor.silent_after_ms);
    let mut last_buffer = now_ns();
    let mut tick = tokio::time::interval(Duration::from_millis(50));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    svc.health.set_problem("no profile yet");
    // The sensor runs on its own task: connecting and configuring are not cancel-safe, and
    // the loop below also wakes for its timer. A full channel holds the sensor back, and a
    // sensor held back loses profiles that its counter then reports.
    let (tx, mut events) = tokio::sync::mpsc::channel::<SensorEvent>(1024);
    let stop = svc.shutdown.clone();
    let reader = tokio::spawn(async move {
        loop {
            let ev = tokio::select! {
                _ = stop.wait() => return,
                ev = sensor.next() => ev,
            };
            let end = matches!(ev, SensorEvent::End);
            if tx.send(ev).await.is_err() || end {
                return;
            }
        }
    });

    let outcome = loop {
        tokio::select! {
            _ = svc.shutdown.wait() => break Ok(()),
            _ = tick.tick() => {
                if now_ns().saturating_sub(last_buffer) > silent_after.as_nanos() as u64 {
                    svc.health.set_problem(format!("sensor silent for more than {} ms", silent_after.as_millis()));
                }
            }
            ev = events.recv() => match ev.unwrap_or(SensorEvent::End) {
                SensorEvent::Configured(st) => {
                    links.inc();
                    rate.set(st.rate_hz);
                    points_cfg.set(i64::from(st.transmission.points()));
                    connected.set(1);
                    tracing::info!("Sensor streaming {} points per profile at {} profiles/s.", st.transmission.points(), st.rate_hz);
                    cap = Some(Capture::new(st.transmission, clock.sensor_latency(st.latency).check()?));
                    if let Some(path) = &cfg.record {
                        let Transmission::Profile(layout) = st.transmission else {
                            anyhow::bail!("record = {}: recordings hold profile buffers; set sensor.transmission to \"partial\" or \"profile\"", path.display());
                        };
                        let f = std::fs::File::create(path).with_context(|| format!("cannot create the recording {}", path.display()))?;
                        recorder = Some(RecordingWriter::with_latency(std::io::BufWriter::new(f), layout, st.latency)?);
                        tracing::info!("Recording every buffer to {}.", path.display());
                    }
                }
                SensorEvent::Lost(why) => {
                    connected.set(0);
                    svc.health.set_problem(format!("sensor link down: {why}"));
                    tracing::warn!("Sensor link down: {why}.");
                }
                SensorEvent::Transport(t) => {
                    gvsp.with_label_values(&["resend_requested"]).inc_by(t.resend_requests);
                    gvsp.with_label_values(&["resent"]).inc_by(t.resent_packets);
                    gvsp.with_label_values(&["missing"]).inc_by(t.missing_packets);
                    dropped.with_label_values(&["incomplete"]).inc_by(t.incomplete_frames);
                    dropped.with_label_values(&["late"]).inc_by(t.late_frames);
                }
                SensorEvent::End => {
                    tracing::info!("The recording ended after {} profiles.", profiles.get());
                    break Ok(());
                }
                SensorEvent::Buffer(raw) => {
                    last_buffer = now_ns();
                    let Some(c) = cap.as_mut() else {
                        dropped.with_label_values(&["no_layout"]).inc();
                        continue;
                    };
                    if let Some(Err(e)) = recorder.as_mut().map(|r| r.write(raw.arrival_ns, &raw.bytes)) {
                        tracing::warn!("Recording stopped: {e}.");
                        recorder = None;
                    }
                    let p = match c.process(&raw) {
                        Ok(p) => p,
                        Err(e) => {
                            dropped.with_label_values(&["garbled"]).inc();
                            tracing::debug!("Dropped a buffer of {} bytes: {e}.", raw.bytes.len());
                            continue;
                        }
                    };
                    if let CounterStep::Missing(n) = p.step {
                        missing.inc_by(u64::from(n));
                        gaps.inc();
                    }
                    if p.resynced && profiles.get() > 0 {
                        resyncs.inc();
                    }
                    latency.observe(p.latency_ns as f64 * 1e-9);
                    let msg = Profile {
                        header: out.header(p.acquisition_ns),
                        counter: p.counter,
                        points_per_profile: c.transmission().points(),
                        xz: points::pack_xz(&p.xz),
                    };
                    out.put(&msg).await?;
                    profiles.inc();
                    points_total.inc_by(p.xz.len() as u64);
                    svc.health.set_ok();
                }
            }
        }
    };
    reader.abort();
    if let Some(r) = recorder {
        r.finish()?;
    }
    outcome
}
