//! The emulator as a GigE Vision device: GVCP on UDP port 3956 of its address (discovery,
//! READREG, WRITEREG, READMEM, WRITEMEM, PACKETRESEND), a GenICam XML that names what the
//! scanCONTROL SDK sets, and GVSP from the same address to the host port the client
//! programs. A GigE Vision client (aravis, `arv-tool-0.8`, the profiler service) reaches
//! it exactly as it reaches a sensor.
//!
//! - [`gvcp`]: the control packets, bytes in and out.
//! - [`registers`]: the register file and the sensor's rules (synchronous core).
//! - [`gvsp`]: images into stream packets, and the packets of recent images again.
//! - [`serve`]: the sockets. One controller at a time (control channel privilege at
//!   `0x0A00`); a controller silent for the heartbeat timeout (`0x0938`, default 3 s)
//!   loses it and the stream stops; writes from anyone else are refused (ACCESS_DENIED),
//!   reads and discovery are answered for everyone. AcquisitionStart hands the sensor
//!   head to the stream, as a TCP client's START does (the two links share the one head:
//!   while one streams, the other is refused).
//!
//! Discovery: aravis broadcasts to 255.255.255.255:3956 from every interface, `lo`
//! included, and connects to the IP in the answer; a socket bound to the device address
//! does not receive those broadcasts, so a second one is bound to 255.255.255.255:3956
//! (SO_REUSEADDR, as aravis's own fake camera does). Opening by address
//! (`arv-tool-0.8 -a 127.0.0.1`) sends no broadcast. Every address of 127.0.0.0/8 is on
//! `lo`, so several emulators run side by side on 127.0.0.2, 127.0.0.3, … (the port is
//! fixed by the standard).

pub mod gvcp;
pub mod gvsp;
pub mod registers;

use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4, UdpSocket as StdUdpSocket};
use std::sync::Arc;
use std::time::{Duration, Instant};

use layerguard_scancontrol::protocol::profile_buffers;
use layerguard_scancontrol::{BufferLayout, ProfileConfig, host_now_ns};
use serde::{Deserialize, Serialize};
use tokio::net::UdpSocket;
use tokio::sync::{mpsc, watch};
use tracing::{info, warn};

use crate::server::Shared;
use gvcp::{Command, Status};
use gvsp::{Image, MONO8, MONO16, Packetizer};
use registers::{Effect, Identity, Registers, StreamSetup, Transmission};

/// `[gige]` of the emulator config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GigeConfig {
    /// Serve GigE Vision. Default false (the TCP link only).
    pub enabled: bool,
    /// The device's IPv4 address: GVCP on its port 3956, GVSP from it. Default 127.0.0.1.
    pub address: Ipv4Addr,
    /// Also answer broadcast discovery (binds 255.255.255.255:3956). Default true.
    pub discovery: bool,
    /// Serial number (`DeviceID`). Default "219060042".
    pub serial: String,
    /// Stream data kept for packet resends, MB, in [1, 512]. Default 16 (0.8 s of
    /// 1280-point profiles at 2000 Hz).
    pub retain_mb: f64,
}

impl Default for GigeConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            address: Ipv4Addr::LOCALHOST,
            discovery: true,
            serial: "219060042".into(),
            retain_mb: 16.0,
        }
    }
}

/// What the stream task is told.
enum StreamCmd {
    Start(StreamSetup),
    Stop,
    Resend { block: u16, first: u32, last: u32 },
}

/// The emulated GigE Vision device: its control (GVCP), discovery and stream (GVSP)
/// sockets and its register map.
pub struct Device {
    control: UdpSocket,
    discovery: Option<UdpSocket>,
    stream: StdUdpSocket,
    registers: Registers,
    retain_bytes: usize,
}

impl Device {
    /// Binds GVCP on port 3956 of `config.address`, the discovery socket if enabled, and
    /// the stream socket, for a device of `model` (an error if the address is not this
    /// host's or port 3956 is taken there).
    pub fn bind(
        config: &GigeConfig,
        model: layerguard_scancontrol::SensorModel,
    ) -> std::io::Result<Self> {
        let control = StdUdpSocket::bind(SocketAddrV4::new(config.address, gvcp::PORT))?;
        control.set_nonblocking(true)?;
        let discovery = if config.discovery {
            let s = socket2::Socket::new(
                socket2::Domain::IPV4,
                socket2::Type::DGRAM,
                Some(socket2::Protocol::UDP),
            )?;
            s.set_reuse_address(true)?;
            s.set_broadcast(true)?;
            s.bind(&SocketAddr::from((Ipv4Addr::BROADCAST, gvcp::PORT)).into())?;
            s.set_nonblocking(true)?;
            Some(UdpSocket::from_std(s.into())?)
        } else {
            None
        };
        let stream = StdUdpSocket::bind(SocketAddrV4::new(config.address, 0))?;
        let o = config.address.octets();
        let mut registers = Registers::new(Identity {
            ip: config.address,
            mac: [0x02, 0x4c, o[0], o[1], o[2], o[3]],
            model,
            model_name: model_name(model).into(),
            version: "v48-15".into(),
            serial: config.serial.clone(),
        });
        registers.source_port = stream.local_addr()?.port();
        Ok(Self {
            control: UdpSocket::from_std(control)?,
            discovery,
            stream,
            registers,
            retain_bytes: (config.retain_mb.clamp(1.0, 512.0) * 1e6) as usize,
        })
    }

    /// Where GVCP listens.
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.control.local_addr()
    }
}

/// `DeviceModelName` as a 2950 of the model's range reports it (the SDK needs at least 20
/// characters, "29" at 12, the range at 17 followed by a space or digit).
fn model_name(model: layerguard_scancontrol::SensorModel) -> &'static str {
    use layerguard_scancontrol::SensorModel::*;
    match model {
        Sc29xx10 => "scanCONTROL 2950-10 v48-15",
        Sc29xx25 => "scanCONTROL 2950-25 v48-15",
        Sc29xx50 => "scanCONTROL 2950-50 v48-15",
        Sc29xx100 => "scanCONTROL 2950-100 v48-15",
    }
}

/// The controller holding the control channel.
struct Controller {
    peer: SocketAddr,
    seen: Instant,
}

/// Serves the device until `stop` turns true.
pub(crate) async fn serve(device: Device, shared: Arc<Shared>, mut stop: watch::Receiver<bool>) {
    let Device {
        control,
        discovery,
        stream,
        mut registers,
        retain_bytes,
    } = device;
    let (cmd_tx, cmd_rx) = mpsc::unbounded_channel::<StreamCmd>();
    let (sink_tx, sink_rx) = mpsc::channel::<Vec<u8>>(crate::server::SINK_DEPTH);
    let streamer = tokio::spawn(stream_task(stream, cmd_rx, sink_rx, retain_bytes));
    let mut controller: Option<Controller> = None;
    let mut tick = tokio::time::interval(Duration::from_millis(100));
    let (mut buf, mut dbuf) = (vec![0u8; 2048], vec![0u8; 2048]);
    let discovery_recv = async |s: &Option<UdpSocket>, b: &mut [u8]| match s {
        Some(s) => s.recv_from(b).await,
        None => std::future::pending().await,
    };
    if let Ok(a) = control.local_addr() {
        info!(
            "GigE Vision device {} on {a} (GVCP), discovery {}.",
            registers_model(&registers),
            discovery.is_some()
        );
    }
    loop {
        tokio::select! {
            _ = stop.changed() => break,
            r = control.recv_from(&mut buf) => {
                let Ok((n, peer)) = r else { continue };
                let replies = handle(&buf[..n], peer, &mut registers, &mut controller, &shared, &sink_tx, &cmd_tx);
                if let Some(ack) = replies {
                    let _ = control.send_to(&ack, peer).await;
                }
            }
            r = discovery_recv(&discovery, &mut dbuf) => {
                let Ok((n, peer)) = r else { continue };
                if let Ok(req) = gvcp::parse(&dbuf[..n])
                    && req.command == Command::Discovery
                    && let Some(s) = &discovery
                {
                    let ack = gvcp::ack(Status::Success, 0x0002, req.req_id, &registers.discovery());
                    let _ = s.send_to(&ack, peer).await;
                }
            }
            _ = tick.tick() => {
                let expired = controller.as_ref().is_some_and(|c| {
                    c.seen.elapsed() > Duration::from_millis(u64::from(registers.heartbeat_ms))
                });
                if expired {
                    warn!("The GigE Vision controller went silent past the {} ms heartbeat; control released, stream stopped.", registers.heartbeat_ms);
                    controller = None;
                    registers.ccp = 0;
                    if registers.acquiring {
                        registers.acquiring = false;
                        stop_stream(&shared, &cmd_tx);
                    }
                }
            }
        }
    }
    if registers.acquiring {
        stop_stream(&shared, &cmd_tx);
    }
    drop(cmd_tx);
    let _ = streamer.await;
}

fn registers_model(r: &Registers) -> String {
    let d = r.discovery();
    String::from_utf8_lossy(&d[0x68..0x88])
        .trim_end_matches('\0')
        .to_string()
}

/// One command datagram: the ack to send, if any.
fn handle(
    datagram: &[u8],
    peer: SocketAddr,
    registers: &mut Registers,
    controller: &mut Option<Controller>,
    shared: &Arc<Shared>,
    sink: &mpsc::Sender<Vec<u8>>,
    cmd: &mpsc::UnboundedSender<StreamCmd>,
) -> Option<Vec<u8>> {
    let req = match gvcp::parse(datagram) {
        Ok(r) => r,
        Err(e) => {
            tracing::debug!("GVCP from {peer}: {e}; ignored.");
            return None;
        }
    };
    let code = gvcp::code_of(&req.command);
    if let Some(c) = controller.as_mut()
        && c.peer == peer
    {
        c.seen = Instant::now();
    }
    let is_controller = controller.as_ref().is_some_and(|c| c.peer == peer);
    let may_write = controller.is_none() || is_controller;
    let (status, payload) = match req.command {
        Command::Discovery => (Status::Success, registers.discovery().to_vec()),
        Command::PacketResend {
            block_id,
            first,
            last,
        } => {
            let _ = cmd.send(StreamCmd::Resend {
                block: (block_id & 0xFFFF) as u16,
                first,
                last,
            });
            return None;
        }
        Command::ReadReg(addresses) => {
            let mut out = Vec::with_capacity(4 * addresses.len());
            let mut status = Status::Success;
            for a in addresses {
                match registers.read(a) {
                    Ok(v) => out.extend_from_slice(&v.to_be_bytes()),
                    Err(s) => {
                        status = s;
                        break;
                    }
                }
            }
            (status, out)
        }
        Command::ReadMem { address, count } => match registers.read_mem(address, count) {
            Ok(data) => {
                let mut out = address.to_be_bytes().to_vec();
                out.extend_from_slice(&data);
                (Status::Success, out)
            }
            Err(s) => (s, address.to_be_bytes().to_vec()),
        },
        Command::WriteReg(_) | Command::WriteMem { .. } if !may_write => {
            (Status::AccessDenied, vec![0; 4])
        }
        Command::WriteReg(_) | Command::WriteMem { .. } => {
            // Register by register, in order, up to the first refused; the ack counts the
            // registers written (WRITEREG) or their bytes (WRITEMEM).
            let (pairs, unit) = match req.command {
                Command::WriteMem { address, data } => (
                    data.chunks_exact(4)
                        .enumerate()
                        .map(|(k, w)| {
                            let v = u32::from_be_bytes([w[0], w[1], w[2], w[3]]);
                            (address.wrapping_add(4 * k as u32), v)
                        })
                        .collect(),
                    4,
                ),
                Command::WriteReg(pairs) => (pairs, 1),
                _ => (Vec::new(), 1),
            };
            let mut done = 0u16;
            let mut status = Status::Success;
            for (a, v) in pairs {
                match write(registers, a, v, peer, controller, shared, sink, cmd) {
                    Ok(()) => done += unit,
                    Err(s) => {
                        status = s;
                        break;
                    }
                }
            }
            let mut out = 0u16.to_be_bytes().to_vec();
            out.extend_from_slice(&done.to_be_bytes());
            (status, out)
        }
        Command::Other(_) => (Status::NotImplemented, Vec::new()),
    };
    req.ack_required
        .then(|| gvcp::ack(status, code, req.req_id, &payload))
}

/// One register write with its effects on the controller, the head and the stream.
#[allow(clippy::too_many_arguments)]
fn write(
    registers: &mut Registers,
    address: u32,
    value: u32,
    peer: SocketAddr,
    controller: &mut Option<Controller>,
    shared: &Arc<Shared>,
    sink: &mpsc::Sender<Vec<u8>>,
    cmd: &mpsc::UnboundedSender<StreamCmd>,
) -> Result<(), Status> {
    if address == registers::CCP {
        registers.write(address, value)?;
        if value & 0x3 != 0 {
            *controller = Some(Controller {
                peer,
                seen: Instant::now(),
            });
        } else {
            *controller = None;
            if registers.acquiring {
                registers.acquiring = false;
                stop_stream(shared, cmd);
            }
        }
        return Ok(());
    }
    if controller.is_none() {
        // Writes other than taking control need the privilege (GigE Vision 2.0, 8.1).
        return Err(Status::AccessDenied);
    }
    match registers.write(address, value) {
        Ok(Effect::None) => Ok(()),
        Ok(Effect::Stop) => {
            stop_stream(shared, cmd);
            Ok(())
        }
        Ok(Effect::Start(setup)) => {
            if start_stream(shared, &setup, sink) {
                let _ = cmd.send(StreamCmd::Start(setup));
                info!(
                    "GigE Vision stream to {}:{} at {:.2} profiles/s ({}).",
                    setup.destination.0,
                    setup.destination.1,
                    setup.rate_hz,
                    describe(&setup.transmission)
                );
                Ok(())
            } else {
                registers.acquiring = false;
                registers.refusal = Some("another client holds the sensor head".into());
                Err(Status::Busy)
            }
        }
        Err(Status::WrongConfig) => {
            warn!(
                "AcquisitionStart refused: {}.",
                registers.refusal.as_deref().unwrap_or("?")
            );
            Err(Status::WrongConfig)
        }
        Err(s) => Err(s),
    }
}

fn describe(t: &Transmission) -> String {
    match t {
        Transmission::Profile(l) => match l.config() {
            ProfileConfig::Profile => format!("full profile, {} points", l.points()),
            ProfileConfig::Partial(p) => format!(
                "partial profile, points {}+{} bytes {}+{}",
                p.start_point, p.point_count, p.start_point_data, p.point_data_width
            ),
        },
        Transmission::Container { layout, per_frame } => format!(
            "container, {per_frame} profiles of {} points per frame",
            layout.points()
        ),
    }
}

/// Hands the head to the stream; false when the TCP link's client holds it.
fn start_stream(shared: &Shared, setup: &StreamSetup, sink: &mpsc::Sender<Vec<u8>>) -> bool {
    let mut c = shared.lock();
    if c.sink.is_some() || c.shutdown {
        return false;
    }
    c.layout = match setup.transmission {
        Transmission::Profile(l) => l,
        // The head measures the full profile; the stream rearranges it.
        Transmission::Container { layout, .. } => {
            match BufferLayout::new(layout.model(), layout.points(), ProfileConfig::Profile) {
                Ok(l) => l,
                Err(_) => return false,
            }
        }
    };
    c.rate_hz = setup.rate_hz;
    c.streaming = true;
    c.generation += 1;
    c.sink = Some(sink.clone());
    shared.wake.notify_all();
    true
}

fn stop_stream(shared: &Shared, cmd: &mpsc::UnboundedSender<StreamCmd>) {
    {
        let mut c = shared.lock();
        c.streaming = false;
        c.sink = None;
    }
    shared.wake.notify_all();
    let _ = cmd.send(StreamCmd::Stop);
}

/// The stream: profiles from the head into GVSP images, and resends.
async fn stream_task(
    socket: StdUdpSocket,
    mut cmd: mpsc::UnboundedReceiver<StreamCmd>,
    mut frames: mpsc::Receiver<Vec<u8>>,
    retain_bytes: usize,
) {
    let power_up = host_now_ns();
    let mut active: Option<(StreamSetup, Packetizer)> = None;
    let mut rows: Vec<u8> = Vec::new();
    let mut in_container = 0u16;
    let mut send_errors = 0u64;
    loop {
        tokio::select! {
            c = cmd.recv() => match c {
                None => break,
                Some(StreamCmd::Start(setup)) => {
                    active = Some((setup, Packetizer::new(setup.packet_size, retain_bytes)));
                    rows.clear();
                    in_container = 0;
                }
                Some(StreamCmd::Stop) => active = None,
                Some(StreamCmd::Resend { block, first, last }) => {
                    if let Some((setup, p)) = &mut active {
                        let dest = SocketAddr::from(setup.destination);
                        p.resend(block, first, last, |b| {
                            if socket.send_to(b, dest).is_err() {
                                send_errors += 1;
                            }
                        });
                    }
                }
            },
            Some(batch) = frames.recv() => {
                let Some((setup, p)) = &mut active else { continue };
                let dest = SocketAddr::from(setup.destination);
                let mut emit = |image: Image, p: &mut Packetizer| {
                    p.send(image, |b| {
                        if socket.send_to(b, dest).is_err() {
                            send_errors += 1;
                        }
                    });
                };
                for buffer in profile_buffers(&batch) {
                    let timestamp = host_now_ns().saturating_sub(power_up);
                    match setup.transmission {
                        Transmission::Profile(l) => {
                            let (width, height) = match l.config() {
                                ProfileConfig::Profile => (64, u32::from(l.points())),
                                ProfileConfig::Partial(pp) => (u32::from(pp.point_data_width), u32::from(pp.point_count)),
                            };
                            emit(Image { timestamp, pixel_format: MONO8, width, height, data: buffer.to_vec() }, p);
                        }
                        Transmission::Container { layout, per_frame } => {
                            if layout.encode_row(buffer, &mut rows).is_err() {
                                continue;
                            }
                            in_container += 1;
                            if in_container == per_frame {
                                let data = std::mem::take(&mut rows);
                                emit(Image {
                                    timestamp,
                                    pixel_format: MONO16,
                                    width: layout.width_pixels() as u32,
                                    height: u32::from(per_frame),
                                    data,
                                }, p);
                                in_container = 0;
                            }
                        }
                    }
                }
            }
        }
    }
    if send_errors > 0 {
        warn!("{send_errors} GVSP packets could not be sent (no host listening).");
    }
}
