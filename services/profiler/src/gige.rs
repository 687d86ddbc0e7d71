//! The real sensor's driver: a scanCONTROL 29xx over GigE Vision, through aravis 0.8
//! (Debian's `libaravis-0.8`, the stack the vendor's Linux SDK uses), configured with the
//! SDK's sequence (libmescan `connect_llt`, `set_resolution`, `set_partial_profile`,
//! `set_profile_container_size`):
//!
//! 1. open the device (an IP address or an aravis device id) and read `DeviceModelName`:
//!    the model and its scaling come from the name, as the SDK parses it;
//! 2. `GevSCPSPacketSize` = data bytes per packet + 36 (the SDK's 1024 + 36), the
//!    heartbeat timeout register `0x0938`;
//! 3. `TransmissionType` and `PixelFormat` (TypeProfile/Mono8, or TypeContainer/Mono16);
//! 4. the resolution (1280 points as the raw `0xf0f00604 = 0x40000000`, the SDK's
//!    workaround; the others by the `Resolution` enumeration), then `OffsetX`,
//!    `OffsetY`, `Width`, `Height` of the partial profile, or the rearrangement
//!    (`0xf0f0080c`) and the container size (`0xf0e0070c`);
//! 5. the measuring field (`0xf0f00880`), shutter and idle time (`0xf0f0081c`,
//!    `0xf0f00800`) from the requested rate ([`layerguard_scancontrol::timing`]: refused
//!    before connecting when the field cannot reach it);
//! 6. the maintenance register `0xf0f0088c |= 0xC0` (as the SDK), `PayloadSize` checked
//!    against the layout, 50 stream buffers, AcquisitionStart.
//!
//! Unlike the SDK, packet resend stays on (aravis's default): a lost packet is asked for
//! again, and the frame completes. What cannot be recovered is counted: frames whose
//! packets came later than aravis's frame retention (`buffers_dropped_total{reason="late"}`,
//! the status TIMEOUT), frames closed with any other fault (`reason="incomplete"`: missing
//! packets, a wrong packet id, a size mismatch), and aravis's own counters of resend
//! requests, re-sent and missing packets. A container frame is split
//! into its rows: one [`RawBuffer`] per profile, each decoded by the capture core.
//!
//! All of aravis lives on one thread of its own (its objects are not `Send`); buffers
//! and events cross to the service through a bounded channel, whose backpressure holds the
//! stream back (the sensor's counter then reports what was lost).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use aravis::glib::object::Cast;
use aravis::prelude::*;
use aravis::{Buffer, BufferStatus, Camera, GvStream, GvStreamPacketResend};
use layerguard_scancontrol::registers as reg;
use layerguard_scancontrol::timing::Timing;
use layerguard_scancontrol::{
    BufferLayout, ContainerLayout, PartialProfile, ProfileConfig, SensorModel, Transmission,
    host_now_ns,
};
use serde::Deserialize;
use tokio::sync::mpsc;

use crate::sensor::{RawBuffer, Sensor, SensorEvent, SensorStatus};

/// How the sensor sends its profiles (`sensor.transmission`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TransmissionMode {
    /// PARTIAL_PROFILE: bytes 0..8 of every point (flags, X, Z of the first reflection),
    /// one profile per frame: 10 240 bytes at 1280 points.
    Partial,
    /// PROFILE: all 64 bytes of every point, one profile per frame (81 920 at 1280).
    Profile,
    /// Container: Z and X of the first reflection, `container_profiles` profiles per
    /// frame (7680 bytes per 1280-point profile); needed above 1 kHz.
    Container,
}

/// Everything the driver sets.
#[derive(Debug, Clone)]
pub struct GigeSettings {
    /// Device IP address or aravis device id.
    pub address: String,
    pub points: u16,
    pub mode: TransmissionMode,
    pub container_profiles: u16,
    pub field: u8,
    pub timing: Timing,
    /// Data bytes per GVSP packet.
    pub packet_bytes: u32,
    pub heartbeat_ms: u32,
    pub packet_resend: bool,
    /// Shutter close to the buffer leaving the sensor: configured (the device does not
    /// report it).
    pub latency: Duration,
    pub backoff: (Duration, Duration),
}

/// The GigE Vision sensor: its driver thread and the events it sends.
pub struct GigeSensor {
    events: mpsc::Receiver<SensorEvent>,
    stop: Arc<AtomicBool>,
}

impl GigeSensor {
    /// Starts the driver thread; it connects, configures, streams, and reconnects with
    /// backoff until the sensor is dropped.
    pub fn start(settings: GigeSettings) -> std::io::Result<Self> {
        let (tx, events) = mpsc::channel(4096);
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        std::thread::Builder::new()
            .name("gige-driver".into())
            .spawn(move || drive(&settings, &tx, &flag))?;
        Ok(Self { events, stop })
    }
}

impl Drop for GigeSensor {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

impl Sensor for GigeSensor {
    async fn next(&mut self) -> SensorEvent {
        match self.events.recv().await {
            Some(ev) => ev,
            // The thread only ends when told to.
            None => std::future::pending().await,
        }
    }
}

/// The sensor model `DeviceModelName` names, parsed as the SDK's `get_llt_type_by_name`:
/// at least 20 characters, the series "29" at 12..14, the range at 17..20 ("10 ",
/// "25 ", "50 ", "100").
pub fn model_from_name(name: &str) -> Result<SensorModel, String> {
    let b = name.as_bytes();
    if b.len() < 20 || &b[12..14] != b"29" {
        return Err(format!(
            "DeviceModelName \"{name}\" is not a scanCONTROL 29xx (the SDK needs \"scanCONTROL 29xx-<range> …\", 20 characters at least)"
        ));
    }
    match &b[17..20] {
        b"10 " => Ok(SensorModel::Sc29xx10),
        b"25 " => Ok(SensorModel::Sc29xx25),
        b"50 " => Ok(SensorModel::Sc29xx50),
        b"100" => Ok(SensorModel::Sc29xx100),
        other => Err(format!(
            "DeviceModelName \"{name}\": measuring range \"{}\" unknown",
            String::from_utf8_lossy(other)
        )),
    }
}

/// The transmission the settings ask for.
pub fn transmission_of(
    model: SensorModel,
    points: u16,
    mode: TransmissionMode,
) -> Result<Transmission, String> {
    Ok(match mode {
        TransmissionMode::Partial => Transmission::Profile(
            BufferLayout::layerguard(model, points).map_err(|e| e.to_string())?,
        ),
        TransmissionMode::Profile => Transmission::Profile(
            BufferLayout::new(model, points, ProfileConfig::Profile).map_err(|e| e.to_string())?,
        ),
        TransmissionMode::Container => Transmission::Container(
            ContainerLayout::layerguard(model, points).map_err(|e| e.to_string())?,
        ),
    })
}

fn drive(s: &GigeSettings, tx: &mpsc::Sender<SensorEvent>, stop: &AtomicBool) {
    let mut delay = s.backoff.0;
    while !stop.load(Ordering::Relaxed) {
        let why = match session(s, tx, stop) {
            Ok(()) => return,
            Err(e) => e,
        };
        if tx
            .blocking_send(SensorEvent::Lost(format!("{}: {why}", s.address)))
            .is_err()
        {
            return;
        }
        let until = Instant::now() + delay;
        while Instant::now() < until {
            if stop.load(Ordering::Relaxed) {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        delay = (delay * 2).min(s.backoff.1);
    }
}

/// Stream buffers queued with aravis (the SDK's 50).
const BUFFERS: usize = 50;

/// One connection: configure, stream until an error (returned) or the stop flag (Ok).
fn session(
    s: &GigeSettings,
    tx: &mpsc::Sender<SensorEvent>,
    stop: &AtomicBool,
) -> Result<(), String> {
    let e = |what: &str| {
        let what = what.to_string();
        move |err: aravis::glib::Error| format!("{what}: {err}")
    };
    let camera = Camera::new(Some(&s.address)).map_err(e("open"))?;
    let device = camera.device().ok_or("no device behind the camera")?;
    let name = camera.model_name().map_err(e("DeviceModelName"))?;
    let model = model_from_name(&name)?;
    let transmission = transmission_of(model, s.points, s.mode)?;

    camera
        .gv_set_packet_size((s.packet_bytes + 36) as i32)
        .map_err(e("GevSCPSPacketSize"))?;
    device
        .write_register(u64::from(reg::HEARTBEAT), s.heartbeat_ms)
        .map_err(e("heartbeat timeout (0x0938)"))?;
    let container = matches!(transmission, Transmission::Container(_));
    let (kind, pixel) = if container {
        ("TypeContainer", "Mono16")
    } else {
        ("TypeProfile", "Mono8")
    };
    camera
        .set_string("TransmissionType", kind)
        .map_err(e("TransmissionType"))?;
    camera
        .set_string("PixelFormat", pixel)
        .map_err(e("PixelFormat"))?;
    let per_frame = match transmission {
        Transmission::Profile(layout) => {
            let mode = reg::mode_of_points(s.points)
                .ok_or_else(|| format!("{} points per profile: no transmission mode", s.points))?;
            if mode == 2 {
                // The SDK's workaround: 1280 points by the raw transmission mode 2.
                device
                    .write_register(u64::from(reg::TRANSMISSION_MODE), mode << 29)
                    .map_err(e("resolution (0xf0f00604)"))?;
            } else {
                // VideoMode11Vita, 12 and 13 name modes 3, 4 and 5.
                camera
                    .set_string("Resolution", &format!("VideoMode{}Vita", 8 + mode))
                    .map_err(e("Resolution"))?;
            }
            let (x, y, w, h) = match layout.config() {
                ProfileConfig::Profile => (0, 0, 64, s.points),
                ProfileConfig::Partial(PartialProfile {
                    start_point,
                    start_point_data,
                    point_count,
                    point_data_width,
                }) => (start_point_data, start_point, point_data_width, point_count),
            };
            for (feature, v) in [("OffsetX", x), ("OffsetY", y), ("Width", w), ("Height", h)] {
                camera
                    .set_integer(feature, i64::from(v))
                    .map_err(e(feature))?;
            }
            1
        }
        Transmission::Container(c) => {
            device
                .write_register(u64::from(reg::REARRANGEMENT), c.register())
                .map_err(e("rearrangement (0xf0f0080c)"))?;
            device
                .write_register(
                    u64::from(reg::CONTAINER_SIZE),
                    u32::from(s.container_profiles),
                )
                .map_err(e("container size (0xf0e0070c)"))?;
            usize::from(s.container_profiles)
        }
    };
    device
        .write_register(u64::from(reg::FIELD), 0x8200_0000 | u32::from(s.field))
        .map_err(e("measuring field (0xf0f00880)"))?;
    device
        .write_register(u64::from(reg::SHUTTER), s.timing.shutter)
        .map_err(e("shutter time (0xf0f0081c)"))?;
    device
        .write_register(u64::from(reg::IDLE), s.timing.idle)
        .map_err(e("idle time (0xf0f00800)"))?;
    let maintenance = device
        .read_register(u64::from(reg::MAINTENANCE))
        .map_err(e("maintenance (0xf0f0088c)"))?
        .1;
    device
        .write_register(u64::from(reg::MAINTENANCE), maintenance | 0xC0)
        .map_err(e("maintenance (0xf0f0088c)"))?;

    let profile_bytes = transmission.profile_bytes();
    let payload = camera.payload().map_err(e("PayloadSize"))? as usize;
    if payload != profile_bytes * per_frame {
        return Err(format!(
            "PayloadSize is {payload} bytes; {per_frame} profile(s) of {profile_bytes} bytes were configured"
        ));
    }
    let stream = camera.create_stream().map_err(e("stream"))?;
    if let Some(gv) = stream.downcast_ref::<GvStream>() {
        gv.set_packet_resend(if s.packet_resend {
            GvStreamPacketResend::Always
        } else {
            GvStreamPacketResend::Never
        });
    }
    for _ in 0..BUFFERS {
        stream.push_buffer(Buffer::new_allocate(payload));
    }
    camera.start_acquisition().map_err(e("AcquisitionStart"))?;
    let status = SensorStatus {
        transmission,
        rate_hz: s.timing.rate_hz(),
        latency: s.latency,
    };
    if tx.blocking_send(SensorEvent::Configured(status)).is_err() {
        return Ok(());
    }

    let mut last_report = Instant::now();
    let mut last_buffer = Instant::now();
    let mut reported = [0u64; 5];
    let (mut late, mut incomplete) = (0u64, 0u64);
    let mut last_drop_log: Option<Instant> = None;
    let outcome = loop {
        if stop.load(Ordering::Relaxed) {
            break Ok(());
        }
        if let Some(buffer) = stream.timeout_pop_buffer(200_000) {
            let arrival_ns = host_now_ns();
            last_buffer = Instant::now();
            if buffer.status() == BufferStatus::Success {
                let sent = with_data(&buffer, |data| {
                    for bytes in data.chunks(profile_bytes) {
                        let raw = RawBuffer {
                            arrival_ns,
                            bytes: bytes.to_vec(),
                        };
                        if tx.blocking_send(SensorEvent::Buffer(raw)).is_err() {
                            return false;
                        }
                    }
                    true
                });
                if !sent {
                    break Ok(());
                }
            } else {
                let st = buffer.status();
                if st == BufferStatus::Timeout {
                    late += 1;
                } else {
                    incomplete += 1;
                }
                if last_drop_log.is_none_or(|t: Instant| t.elapsed() > Duration::from_secs(1)) {
                    tracing::warn!("A frame was dropped: aravis closed it as {st:?}.");
                    last_drop_log = Some(Instant::now());
                }
            }
            stream.push_buffer(buffer);
        } else if last_buffer.elapsed() > Duration::from_secs(1) {
            // Nothing streams (the robot may be standing): is the device still there,
            // and still ours?
            last_buffer = Instant::now();
            match device.read_register(u64::from(reg::CCP)) {
                Ok((_, v)) if v & 0x3 != 0 => {}
                Ok(_) => break Err("control of the device was lost (heartbeat)".to_string()),
                Err(err) => break Err(format!("the device stopped answering: {err}")),
            }
        }
        if last_report.elapsed() > Duration::from_secs(1) {
            last_report = Instant::now();
            let now = [
                stream.info_uint64_by_name("n_resend_requests"),
                stream.info_uint64_by_name("n_resent_packets"),
                stream.info_uint64_by_name("n_missing_packets"),
                incomplete,
                late,
            ];
            let d: Vec<u64> = now
                .iter()
                .zip(reported)
                .map(|(n, r)| n.saturating_sub(r))
                .collect();
            reported = now;
            if d.iter().any(|&v| v > 0) {
                let t = SensorEvent::Transport(TransportCounts {
                    resend_requests: d[0],
                    resent_packets: d[1],
                    missing_packets: d[2],
                    incomplete_frames: d[3],
                    late_frames: d[4],
                });
                if tx.blocking_send(t).is_err() {
                    break Ok(());
                }
            }
        }
    };
    let _ = camera.stop_acquisition();
    outcome
}

/// What the stream could and could not recover since the last report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TransportCounts {
    pub resend_requests: u64,
    pub resent_packets: u64,
    pub missing_packets: u64,
    /// Frames closed with missing packets or another fault, dropped.
    pub incomplete_frames: u64,
    /// Frames whose packets came after aravis's frame retention, dropped.
    pub late_frames: u64,
}

/// Calls `f` with the bytes aravis received into `buffer`.
#[allow(unsafe_code)]
fn with_data<T>(buffer: &Buffer, f: impl FnOnce(&[u8]) -> T) -> T {
    let (ptr, len) = buffer.data();
    if ptr.is_null() || len == 0 {
        return f(&[]);
    }
    // SAFETY: `arv_buffer_get_data` returns the buffer's own allocation (made by
    // `Buffer::new_allocate`) and the size received into it, which is at most that
    // allocation; the stream does not touch a buffer popped from it until it is pushed
    // back, which happens after `f` returns, and `buffer` outlives the slice.
    let data = unsafe { std::slice::from_raw_parts(ptr.cast_const(), len) };
    f(data)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn models_are_read_from_the_name_as_the_sdk_reads_them() {
        assert_eq!(
            model_from_name("scanCONTROL 2950-50 v48-15"),
            Ok(SensorModel::Sc29xx50)
        );
        assert_eq!(
            model_from_name("scanCONTROL 2900-100 v31-07"),
            Ok(SensorModel::Sc29xx100)
        );
        assert_eq!(
            model_from_name("scanCONTROL 2910-25 "),
            Ok(SensorModel::Sc29xx25)
        );
        // 19 characters: the SDK leaves the type unknown.
        assert!(model_from_name("scanCONTROL 2950-50").is_err());
        assert!(model_from_name("scanCONTROL 3010-50 v52-01").is_err());
        assert!(model_from_name("scanCONTROL 2950-75 v48-15").is_err());
    }

    #[test]
    fn the_transmissions_have_the_sizes_of_the_sensor() {
        let m = SensorModel::Sc29xx50;
        let p = transmission_of(m, 1280, TransmissionMode::Partial).unwrap();
        assert_eq!(p.profile_bytes(), 10_240);
        let f = transmission_of(m, 640, TransmissionMode::Profile).unwrap();
        assert_eq!(f.profile_bytes(), 40_960);
        let c = transmission_of(m, 1280, TransmissionMode::Container).unwrap();
        assert_eq!(c.profile_bytes(), 7680);
        assert!(transmission_of(m, 480, TransmissionMode::Partial).is_err());
    }
}
