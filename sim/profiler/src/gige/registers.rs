//! The device's memory as GVCP reads and writes it: the GigE Vision bootstrap registers,
//! the scanCONTROL registers the SDK touches, the view registers of the GenICam XML, and
//! the XML itself. A synchronous core: no socket, no clock.
//!
//! | address | register |
//! |---|---|
//! | `0x0000`–`0x00F7` | bootstrap: version, device mode, MAC, IP, the identity strings |
//! | `0x0200` | first URL: `Local:scanCONTROL29xx.xml;10000000;<len>` |
//! | `0x0904` | stream channels: 1 |
//! | `0x0934` | GVCP capability: packet resend, WRITEMEM, concatenation |
//! | `0x0938` | heartbeat timeout, ms (the SDK writes 3000) |
//! | `0x093C`/`0x0940` | timestamp tick frequency: 1 GHz (GVSP timestamps in ns) |
//! | `0x0A00` | control channel privilege |
//! | `0x0D00`/`0x0D04`/`0x0D08`/`0x0D18`/`0x0D1C` | stream channel 0: host port, packet size, delay, destination, source port |
//! | `0xf0f00604` | current transmission mode (bits 31–29): 2–5 profile at 1280/640/320/160 points, 7 container |
//! | `0xf0f00614` | transmission enable, bit 31 (AcquisitionStart / AcquisitionStop) |
//! | `0xf0f00800` / `0xf0f0081c` | idle and shutter time, 10 µs steps in bits 11–0 |
//! | `0xf0f0080c` | rearrangement of the container rows |
//! | `0xf0f00880` | measuring field, bits 10–0 |
//! | `0xf0e00n00`–`0xf0e00n0c` | per mode n: maximum image size, unit size, image position `(x << 16) \| y`, image size `(w << 16) \| h` |
//! | `0x2000_0000`… | views for the XML's TransmissionType, PixelFormat, Width, Height, OffsetX, OffsetY, PayloadSize, Resolution, MeasuringField, rate, AcquisitionStop |
//! | `0x1000_0000`… | the GenICam XML |
//!
//! In the profile modes an image is `Width` bytes of each of `Height` points from point
//! `OffsetY` and byte `OffsetX` (the SDK's partial profile: `OffsetX` = start point data,
//! `OffsetY` = start point, `Width` = point data width, `Height` = point count; the full
//! profile is 64 × points from 0). In the container mode it is one rearranged row per
//! profile, `Height` profiles (`0xf0e0070c`'s low half), Mono16. The geometry is checked
//! when the acquisition starts (the SDK writes the four values in an order in which an
//! intermediate state is invalid).

use std::net::Ipv4Addr;

use layerguard_scancontrol::timing::{Timing, check_timing};
use layerguard_scancontrol::{
    BufferLayout, ContainerLayout, PartialProfile, ProfileConfig, RateError, SensorModel,
};

use super::gvcp::{DISCOVERY_LEN, MAX_MEM, Status};
use super::gvsp::{MONO8, MONO16};

/// Where the XML lives in the device's memory.
pub const XML_BASE: u32 = 0x1000_0000;
/// The view registers of the XML.
pub const VIEW_BASE: u32 = 0x2000_0000;
/// The GenICam XML.
pub const XML: &str = include_str!("scancontrol-29xx.xml");

pub use layerguard_scancontrol::registers::{CCP, HEARTBEAT, TRANSMISSION_ENABLE};
use layerguard_scancontrol::registers::{
    FIELD, IDLE, MODE_CSR, REARRANGEMENT, SHUTTER, TRANSMISSION_MODE, points_of_mode,
};

/// GigE Vision bootstrap: stream channel 0 port (SCP0), the host port GVSP goes to
/// (bits 15–0).
pub const SCP_PORT: u32 = 0x0D00;
/// GigE Vision bootstrap: stream channel 0 packet size (SCPS0), bytes in bits 15–0.
pub const SCPS: u32 = 0x0D04;
/// GigE Vision bootstrap: stream channel 0 destination address (SCDA0), the host's IPv4.
pub const SCDA: u32 = 0x0D18;

/// Offsets of the view registers.
mod view {
    pub const TRANSMISSION_TYPE: u32 = 0x00;
    pub const PIXEL_FORMAT: u32 = 0x04;
    pub const WIDTH: u32 = 0x08;
    pub const HEIGHT: u32 = 0x0C;
    pub const OFFSET_X: u32 = 0x10;
    pub const OFFSET_Y: u32 = 0x14;
    pub const PAYLOAD: u32 = 0x18;
    pub const RESOLUTION: u32 = 0x1C;
    pub const FIELD: u32 = 0x20;
    pub const RATE_MHZ: u32 = 0x24;
    pub const ACQUISITION_MODE: u32 = 0x28;
    pub const ACQUISITION_STOP: u32 = 0x2C;
}

/// Who the device is.
#[derive(Debug, Clone)]
pub struct Identity {
    /// The device's IPv4 address.
    pub ip: Ipv4Addr,
    /// The device's MAC address.
    pub mac: [u8; 6],
    /// The emulated sensor model.
    pub model: SensorModel,
    /// `DeviceModelName`, as the SDK parses it: "scanCONTROL 2950-50 …", at least 20
    /// characters, the series at 12..14 and the range at 17..20.
    pub model_name: String,
    /// `DeviceVersion` (bootstrap `0x0088`).
    pub version: String,
    /// Serial number, `DeviceID` (bootstrap `0x00D8`).
    pub serial: String,
}

/// What streams when the acquisition starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Transmission {
    /// One profile per frame (PROFILE or PARTIAL_PROFILE), Mono8.
    Profile(BufferLayout),
    /// `per_frame` rearranged rows per frame, Mono16.
    Container {
        /// What one rearranged row holds.
        layout: ContainerLayout,
        /// Rows (profiles) per frame.
        per_frame: u16,
    },
}

/// The stream a successful start sets up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StreamSetup {
    /// What each frame carries.
    pub transmission: Transmission,
    /// Profile rate the shutter and idle registers give, Hz.
    pub rate_hz: f64,
    /// Where GVSP goes.
    pub destination: (Ipv4Addr, u16),
    /// GVSP packet size (IP and UDP headers included).
    pub packet_size: usize,
}

/// A register effect the server must act on.
#[derive(Debug, Clone, PartialEq)]
pub enum Effect {
    /// Nothing for the server to do.
    None,
    /// AcquisitionStart was accepted.
    Start(StreamSetup),
    /// AcquisitionStop, or the stream channel closed.
    Stop,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Profile,
    Container,
}

/// The register file.
pub struct Registers {
    id: Identity,
    bootstrap: [u8; DISCOVERY_LEN],
    url: [u8; MAX_MEM],
    /// Control channel privilege (CCP, `0x0A00`).
    pub ccp: u32,
    /// Heartbeat timeout, ms (`0x0938`).
    pub heartbeat_ms: u32,
    scp_port: u32,
    scps: u32,
    scpd: u32,
    scda: u32,
    sccfg: u32,
    /// The stream socket's own port (SCSP).
    pub source_port: u16,
    persistent: [u32; 3],
    kind: Kind,
    /// Profile mode 2..=5.
    profile_mode: u32,
    pixel_format: u32,
    /// Profile modes: bytes per point, points, start byte, start point.
    width: u32,
    height: u32,
    offset_x: u32,
    offset_y: u32,
    container_size: u32,
    rearrangement: u32,
    idle: u32,
    shutter: u32,
    field: u32,
    acquisition_mode: u32,
    /// The acquisition is running (transmission enable set).
    pub acquiring: bool,
    /// Registers the SDK reads and writes that change nothing here (processing,
    /// threshold, laser power, trigger, maintenance, user modes…).
    plain: std::collections::BTreeMap<u32, u32>,
    /// Why the last start was refused.
    pub refusal: Option<String>,
}

fn put_str(b: &mut [u8], at: usize, len: usize, s: &str) {
    let n = s.len().min(len - 1);
    b[at..at + n].copy_from_slice(&s.as_bytes()[..n]);
}

impl Registers {
    /// The device at power-up: full profile of 1280 points, measuring field 0, shutter
    /// 0.1 ms and idle 9.9 ms (100 Hz: the factory defaults of the Quick Reference).
    pub fn new(id: Identity) -> Self {
        let mut b = [0u8; DISCOVERY_LEN];
        let mut w = |at: usize, v: u32| b[at..at + 4].copy_from_slice(&v.to_be_bytes());
        w(0x00, 0x0002_0000);
        w(0x04, 0x8000_0001);
        let m = id.mac;
        w(0x08, u32::from(u16::from_be_bytes([m[0], m[1]])));
        w(0x0C, u32::from_be_bytes([m[2], m[3], m[4], m[5]]));
        w(0x10, 0x0000_0007);
        w(0x14, 0x0000_0006);
        w(0x24, u32::from(id.ip));
        w(0x34, 0xFF00_0000);
        put_str(&mut b, 0x48, 32, "MICRO-EPSILON");
        put_str(&mut b, 0x68, 32, &id.model_name);
        put_str(&mut b, 0x88, 32, &id.version);
        put_str(&mut b, 0xA8, 48, "layerguard profiler emulator");
        put_str(&mut b, 0xD8, 16, &id.serial);
        let mut url = [0u8; MAX_MEM];
        put_str(
            &mut url,
            0,
            MAX_MEM,
            &format!("Local:scanCONTROL29xx.xml;{XML_BASE:x};{:x}", XML.len()),
        );
        Self {
            id,
            bootstrap: b,
            url,
            ccp: 0,
            heartbeat_ms: 3000,
            scp_port: 0,
            scps: 1060,
            scpd: 0,
            scda: 0,
            sccfg: 0,
            source_port: 0,
            persistent: [0; 3],
            kind: Kind::Profile,
            profile_mode: 2,
            pixel_format: MONO8,
            width: 64,
            height: 1280,
            offset_x: 0,
            offset_y: 0,
            container_size: 16,
            rearrangement: ContainerLayout::layerguard(SensorModel::Sc29xx50, 1280)
                .map_or(0, |c| c.register()),
            idle: 0x8200_03de,
            shutter: 0x8300_000a,
            field: 0x8200_0000,
            acquisition_mode: 0,
            acquiring: false,
            plain: std::collections::BTreeMap::new(),
            refusal: None,
        }
    }

    /// The discovery ack's payload.
    pub fn discovery(&self) -> [u8; DISCOVERY_LEN] {
        self.bootstrap
    }

    /// The profile rate the shutter and idle registers give, Hz.
    pub fn rate_hz(&self) -> f64 {
        Timing::from_registers(self.shutter, self.idle).map_or(0.0, |t| t.rate_hz())
    }

    fn measuring_field(&self) -> u8 {
        (self.field & 0x7F) as u8
    }

    fn points(&self) -> u16 {
        points_of_mode(self.profile_mode).unwrap_or(1280)
    }

    /// The transmission the registers describe, checked as a start checks it.
    fn transmission(&self) -> Result<Transmission, String> {
        let model = self.id.model;
        match self.kind {
            Kind::Profile => {
                if self.pixel_format != MONO8 {
                    return Err("profile transmission sends Mono8".into());
                }
                let points = self.points();
                let (w, h, x, y) = (self.width, self.height, self.offset_x, self.offset_y);
                let config = if (w, h, x, y) == (64, u32::from(points), 0, 0) {
                    ProfileConfig::Profile
                } else {
                    let narrow = |v: u32| u16::try_from(v).map_err(|_| format!("{v} is too large"));
                    ProfileConfig::Partial(PartialProfile {
                        start_point: narrow(y)?,
                        start_point_data: narrow(x)?,
                        point_count: narrow(h)?,
                        point_data_width: narrow(w)?,
                    })
                };
                BufferLayout::new(model, points, config)
                    .map(Transmission::Profile)
                    .map_err(|e| e.to_string())
            }
            Kind::Container => {
                if self.pixel_format != MONO16 {
                    return Err("container transmission sends Mono16".into());
                }
                let layout =
                    ContainerLayout::new(model, self.rearrangement).map_err(|e| e.to_string())?;
                let per_frame = (self.container_size & 0xFFFF) as u16;
                let width = self.container_size >> 16;
                if per_frame == 0 {
                    return Err("a container holds at least one profile".into());
                }
                if width != 0 && width as usize != layout.width_pixels() {
                    return Err(format!(
                        "container width {width} is not the rearrangement's {} pixels",
                        layout.width_pixels()
                    ));
                }
                Ok(Transmission::Container { layout, per_frame })
            }
        }
    }

    fn payload(&self) -> u32 {
        match self.transmission() {
            Ok(Transmission::Profile(l)) => l.buffer_len() as u32,
            Ok(Transmission::Container { layout, per_frame }) => {
                (layout.row_bytes() * usize::from(per_frame)) as u32
            }
            Err(_) => 0,
        }
    }

    fn image_width(&self) -> u32 {
        match (self.kind, self.transmission()) {
            (Kind::Container, Ok(Transmission::Container { layout, .. })) => {
                layout.width_pixels() as u32
            }
            (Kind::Container, _) => self.container_size >> 16,
            (Kind::Profile, _) => self.width,
        }
    }

    fn image_height(&self) -> u32 {
        match self.kind {
            Kind::Container => self.container_size & 0xFFFF,
            Kind::Profile => self.height,
        }
    }

    /// Starts the acquisition if the registers allow it.
    fn start(&mut self) -> Result<StreamSetup, String> {
        if self.scp_port == 0 || self.scda == 0 {
            return Err("the stream channel has no destination (SCDA, SCP port)".into());
        }
        let transmission = self.transmission()?;
        let timing = Timing::from_registers(self.shutter, self.idle)
            .ok_or("shutter and idle time must both be at least 10 us")?;
        let container = matches!(transmission, Transmission::Container { .. });
        check_timing(timing, self.measuring_field(), container)
            .map_err(|e: RateError| format!("{e} (measuring field {})", self.measuring_field()))?;
        Ok(StreamSetup {
            transmission,
            rate_hz: timing.rate_hz(),
            destination: (Ipv4Addr::from(self.scda), (self.scp_port & 0xFFFF) as u16),
            packet_size: (self.scps & 0xFFFF) as usize,
        })
    }

    /// Reads one register.
    pub fn read(&self, address: u32) -> Result<u32, Status> {
        if !address.is_multiple_of(4) {
            return Err(Status::BadAlignment);
        }
        if (address as usize) < DISCOVERY_LEN {
            let a = address as usize;
            let b = &self.bootstrap[a..a + 4];
            return Ok(u32::from_be_bytes([b[0], b[1], b[2], b[3]]));
        }
        if (0x0200..0x0400).contains(&address) {
            let a = (address - 0x200) as usize;
            let b = &self.url[a..a + 4];
            return Ok(u32::from_be_bytes([b[0], b[1], b[2], b[3]]));
        }
        if (XML_BASE..XML_BASE + XML.len() as u32 + 4).contains(&address) {
            let a = (address - XML_BASE) as usize;
            let mut w = [0u8; 4];
            for (i, v) in w.iter_mut().enumerate() {
                *v = XML.as_bytes().get(a + i).copied().unwrap_or(0);
            }
            return Ok(u32::from_be_bytes(w));
        }
        if (VIEW_BASE..VIEW_BASE + 0x100).contains(&address) {
            return self.read_view(address - VIEW_BASE);
        }
        if address & 0xFFFF_F000 == MODE_CSR {
            return self.read_mode_csr(address);
        }
        Ok(match address {
            0x0400..0x0600 => 0,
            0x0600 => 1,
            0x064C => self.persistent[0],
            0x065C => self.persistent[1],
            0x066C => self.persistent[2],
            0x0900 => 0,
            0x0904 => 1,
            0x0934 => 0x0000_0007,
            HEARTBEAT => self.heartbeat_ms,
            0x093C => 0,
            0x0940 => 1_000_000_000,
            CCP => self.ccp,
            SCP_PORT => self.scp_port,
            SCPS => self.scps,
            0x0D08 => self.scpd,
            SCDA => self.scda,
            0x0D1C => u32::from(self.source_port),
            0x0D20 => 0,
            0x0D24 => self.sccfg,
            0xf0f0_0400 => 0x0000_180f,
            0xf0f0_050c => 0x8900_0fff,
            0xf0f0_0580 => 0x8800_007f,
            TRANSMISSION_MODE => self.mode() << 29,
            TRANSMISSION_ENABLE => u32::from(self.acquiring) << 31,
            IDLE => self.idle,
            SHUTTER => self.shutter,
            REARRANGEMENT => self.rearrangement,
            FIELD => self.field,
            a if a & 0xFFFF_F000 == 0xf0f0_0000 || a & 0xFFF0_0000 == 0xf0b0_0000 => {
                self.plain.get(&a).copied().unwrap_or(0)
            }
            _ => return Err(Status::InvalidAddress),
        })
    }

    fn mode(&self) -> u32 {
        match self.kind {
            Kind::Profile => self.profile_mode,
            Kind::Container => 7,
        }
    }

    fn read_mode_csr(&self, address: u32) -> Result<u32, Status> {
        let n = (address >> 8) & 0xF;
        let reg = address & 0xFF;
        let current = n == self.mode();
        let max = match (n, points_of_mode(n)) {
            (_, Some(p)) => (64 << 16) | u32::from(p),
            (7, None) => (16384 << 16) | 4096,
            _ => return Err(Status::InvalidAddress),
        };
        Ok(match reg {
            0x00 => max,
            0x04 => (4 << 16) | 4,
            0x08 if current && n != 7 => (self.offset_x << 16) | self.offset_y,
            0x0C if n == 7 => self.container_size,
            0x0C if current => (self.width << 16) | self.height,
            0x08 | 0x0C => max & 0xFFFF_0000,
            0x38 => 0,
            0x3C if current => self.payload(),
            0x3C => 0,
            0x44 => (self.scps & 0xFFFF).saturating_sub(36),
            _ => return Err(Status::InvalidAddress),
        })
    }

    fn read_view(&self, offset: u32) -> Result<u32, Status> {
        Ok(match offset {
            view::TRANSMISSION_TYPE => match self.kind {
                Kind::Profile => 1,
                Kind::Container => 2,
            },
            view::PIXEL_FORMAT => self.pixel_format,
            view::WIDTH => self.image_width(),
            view::HEIGHT => self.image_height(),
            view::OFFSET_X => match self.kind {
                Kind::Profile => self.offset_x,
                Kind::Container => 0,
            },
            view::OFFSET_Y => match self.kind {
                Kind::Profile => self.offset_y,
                Kind::Container => 0,
            },
            view::PAYLOAD => self.payload(),
            view::RESOLUTION => self.profile_mode,
            view::FIELD => u32::from(self.measuring_field()),
            view::RATE_MHZ => (self.rate_hz() * 1000.0).round() as u32,
            view::ACQUISITION_MODE => self.acquisition_mode,
            view::ACQUISITION_STOP => 0,
            _ => return Err(Status::InvalidAddress),
        })
    }

    /// Sets the profile mode's image to the whole profile of its resolution (what a
    /// change of resolution does on the sensor).
    fn full_profile(&mut self) {
        self.width = 64;
        self.height = u32::from(self.points());
        self.offset_x = 0;
        self.offset_y = 0;
    }

    /// Writes one register.
    pub fn write(&mut self, address: u32, value: u32) -> Result<Effect, Status> {
        if !address.is_multiple_of(4) {
            return Err(Status::BadAlignment);
        }
        let busy = |r: &Self| {
            if r.acquiring {
                Err(Status::Busy)
            } else {
                Ok(())
            }
        };
        match address {
            CCP => self.ccp = value & 0x3,
            HEARTBEAT => self.heartbeat_ms = value.clamp(500, 600_000),
            0x064C => self.persistent[0] = value,
            0x065C => self.persistent[1] = value,
            0x066C => self.persistent[2] = value,
            // Current IP configuration, timestamp control: accepted, nothing to do.
            0x0014 | 0x0944 => {}
            0x0D24 => self.sccfg = value,
            SCP_PORT => {
                self.scp_port = value & 0xFFFF;
                if self.scp_port == 0 && self.acquiring {
                    self.acquiring = false;
                    return Ok(Effect::Stop);
                }
            }
            SCPS => {
                let size = value & 0xFFFF;
                if !(576..=16404).contains(&size) || !size.is_multiple_of(4) {
                    return Err(Status::InvalidParameter);
                }
                busy(self)?;
                // The flag bits (fire test packet, do not fragment) are not kept.
                self.scps = size;
            }
            0x0D08 => self.scpd = value,
            SCDA => self.scda = value,
            TRANSMISSION_MODE => {
                busy(self)?;
                match value >> 29 {
                    m @ 2..=5 => {
                        self.kind = Kind::Profile;
                        self.profile_mode = m;
                        self.pixel_format = MONO8;
                        self.full_profile();
                    }
                    7 => {
                        self.kind = Kind::Container;
                        self.pixel_format = MONO16;
                    }
                    // Video modes 0 and 1 (the camera image) are not emulated.
                    _ => return Err(Status::InvalidParameter),
                }
            }
            TRANSMISSION_ENABLE => return self.enable(value >> 31 == 1),
            IDLE | SHUTTER => {
                if value & 0xFFF == 0 {
                    return Err(Status::InvalidParameter);
                }
                busy(self)?;
                if address == IDLE {
                    self.idle = value;
                } else {
                    self.shutter = value;
                }
            }
            REARRANGEMENT => {
                busy(self)?;
                self.rearrangement = value;
            }
            FIELD => {
                if value & 0x7FF > 127 {
                    return Err(Status::InvalidParameter);
                }
                busy(self)?;
                self.field = value;
            }
            a if a & 0xFFFF_F000 == MODE_CSR => return self.write_mode_csr(a, value),
            a if (VIEW_BASE..VIEW_BASE + 0x100).contains(&a) => {
                return self.write_view(a - VIEW_BASE, value);
            }
            a if a & 0xFFFF_F000 == 0xf0f0_0000 || a & 0xFFF0_0000 == 0xf0b0_0000 => {
                self.plain.insert(a, value);
            }
            a if (a as usize) < 0x0A00 => return Err(Status::WriteProtect),
            _ => return Err(Status::InvalidAddress),
        }
        Ok(Effect::None)
    }

    fn enable(&mut self, on: bool) -> Result<Effect, Status> {
        if !on {
            let was = self.acquiring;
            self.acquiring = false;
            return Ok(if was { Effect::Stop } else { Effect::None });
        }
        if self.acquiring {
            return Ok(Effect::None);
        }
        match self.start() {
            Ok(setup) => {
                self.acquiring = true;
                self.refusal = None;
                Ok(Effect::Start(setup))
            }
            Err(why) => {
                self.refusal = Some(why);
                Err(Status::WrongConfig)
            }
        }
    }

    fn write_mode_csr(&mut self, address: u32, value: u32) -> Result<Effect, Status> {
        let n = (address >> 8) & 0xF;
        if self.acquiring {
            return Err(Status::Busy);
        }
        match (n, address & 0xFF) {
            (7, 0x0C) => self.container_size = value,
            (n, 0x08) if n == self.mode() && n != 7 => {
                (self.offset_x, self.offset_y) = (value >> 16, value & 0xFFFF);
            }
            (n, 0x0C) if n == self.mode() => {
                (self.width, self.height) = (value >> 16, value & 0xFFFF);
            }
            _ => return Err(Status::InvalidAddress),
        }
        Ok(Effect::None)
    }

    fn write_view(&mut self, offset: u32, value: u32) -> Result<Effect, Status> {
        if offset == view::ACQUISITION_STOP {
            return self.enable(false);
        }
        if offset != view::ACQUISITION_MODE && self.acquiring {
            return Err(Status::Busy);
        }
        match offset {
            view::TRANSMISSION_TYPE => match value {
                1 => {
                    if self.kind != Kind::Profile {
                        self.kind = Kind::Profile;
                        self.pixel_format = MONO8;
                        self.full_profile();
                    }
                }
                2 => {
                    self.kind = Kind::Container;
                    self.pixel_format = MONO16;
                }
                _ => return Err(Status::InvalidParameter),
            },
            view::PIXEL_FORMAT if value == MONO8 || value == MONO16 => self.pixel_format = value,
            view::WIDTH if self.kind == Kind::Profile => self.width = value,
            view::HEIGHT if self.kind == Kind::Profile => self.height = value,
            view::HEIGHT => self.container_size = (self.container_size & 0xFFFF_0000) | value,
            view::OFFSET_X if self.kind == Kind::Profile => self.offset_x = value,
            view::OFFSET_Y if self.kind == Kind::Profile => self.offset_y = value,
            view::RESOLUTION if points_of_mode(value).is_some() => {
                self.profile_mode = value;
                if self.kind == Kind::Profile {
                    self.full_profile();
                }
            }
            view::FIELD if value <= 127 => self.field = 0x8200_0000 | value,
            view::ACQUISITION_MODE => self.acquisition_mode = value,
            _ => return Err(Status::InvalidParameter),
        }
        Ok(Effect::None)
    }

    /// READMEM: `count` bytes from `address` (both multiples of 4).
    pub fn read_mem(&self, address: u32, count: u16) -> Result<Vec<u8>, Status> {
        let mut out = Vec::with_capacity(usize::from(count));
        for k in 0..u32::from(count) / 4 {
            out.extend_from_slice(&self.read(address.wrapping_add(4 * k))?.to_be_bytes());
        }
        Ok(out)
    }

    /// WRITEMEM: the words of `data` from `address`, in order; the effects of the writes.
    pub fn write_mem(&mut self, address: u32, data: &[u8]) -> Result<Vec<Effect>, Status> {
        let mut effects = Vec::new();
        for (k, w) in data.chunks_exact(4).enumerate() {
            let v = u32::from_be_bytes([w[0], w[1], w[2], w[3]]);
            effects.push(self.write(address.wrapping_add(4 * k as u32), v)?);
        }
        Ok(effects)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use layerguard_scancontrol::registers::CONTAINER_SIZE;

    fn device() -> Registers {
        let mut r = Registers::new(Identity {
            ip: Ipv4Addr::new(127, 0, 0, 1),
            mac: [2, 0, 0, 0, 0, 1],
            model: SensorModel::Sc29xx50,
            model_name: "scanCONTROL 2950-50 v48-15".into(),
            version: "v48-15".into(),
            serial: "219060042".into(),
        });
        r.write(SCDA, u32::from(Ipv4Addr::new(127, 0, 0, 1)))
            .unwrap();
        r.write(SCP_PORT, 40000).unwrap();
        r
    }

    #[test]
    fn bootstrap_holds_the_identity_and_the_xml_url() {
        let r = device();
        let d = r.discovery();
        assert_eq!(&d[0x24..0x28], &[127, 0, 0, 1]);
        assert!(d[0x68..].starts_with(b"scanCONTROL 2950-50 v48-15\0"));
        let url = r.read_mem(0x200, 64).unwrap();
        let url = String::from_utf8_lossy(&url);
        assert!(url.starts_with(&format!(
            "Local:scanCONTROL29xx.xml;10000000;{:x}",
            XML.len()
        )));
        let xml = r.read_mem(XML_BASE, 512).unwrap();
        assert_eq!(&xml[..], &XML.as_bytes()[..512]);
        assert_eq!(r.read(0x0904), Ok(1));
        assert_eq!(r.read(0x0003), Err(Status::BadAlignment));
        assert_eq!(r.read(0x7000_0000), Err(Status::InvalidAddress));
    }

    #[test]
    fn the_sdk_sequence_for_a_partial_profile_streams_its_layout() {
        let mut r = device();
        // TransmissionType = TypeProfile, PixelFormat = Mono8, resolution 1280 (raw write),
        // then OffsetX, OffsetY, Width, Height of the partial profile (sam-xl's 8 bytes).
        r.write(VIEW_BASE + view::TRANSMISSION_TYPE, 1).unwrap();
        r.write(VIEW_BASE + view::PIXEL_FORMAT, MONO8).unwrap();
        r.write(TRANSMISSION_MODE, 0x4000_0000).unwrap();
        for (o, v) in [(view::OFFSET_X, 0), (view::OFFSET_Y, 0), (view::WIDTH, 8)] {
            r.write(VIEW_BASE + o, v).unwrap();
        }
        r.write(VIEW_BASE + view::HEIGHT, 1280).unwrap();
        assert_eq!(r.read(VIEW_BASE + view::PAYLOAD), Ok(10_240));
        // 192 Hz on field 2: shutter 10, idle 511.
        r.write(FIELD, 0x8200_0002).unwrap();
        r.write(SHUTTER, 10).unwrap();
        r.write(IDLE, 511).unwrap();
        let Effect::Start(s) = r.write(TRANSMISSION_ENABLE, 0x8000_0000).unwrap() else {
            panic!("no start");
        };
        assert_eq!(
            s.transmission,
            Transmission::Profile(BufferLayout::layerguard(SensorModel::Sc29xx50, 1280).unwrap())
        );
        assert!((s.rate_hz - 191.94).abs() < 0.01);
        assert_eq!(s.destination, (Ipv4Addr::new(127, 0, 0, 1), 40000));
        // Nothing changes under a running stream.
        assert_eq!(r.write(TRANSMISSION_MODE, 0x6000_0000), Err(Status::Busy));
        assert_eq!(r.write(TRANSMISSION_ENABLE, 0).unwrap(), Effect::Stop);
    }

    #[test]
    fn the_sensor_s_rules_are_enforced_at_start() {
        let mut r = device();
        // 2000 Hz on field 0: above its 144 Hz.
        r.write(SHUTTER, 10).unwrap();
        r.write(IDLE, 40).unwrap();
        assert_eq!(
            r.write(TRANSMISSION_ENABLE, 0x8000_0000),
            Err(Status::WrongConfig)
        );
        assert!(
            r.refusal.as_deref().unwrap().contains("144"),
            "{:?}",
            r.refusal
        );
        // On field 127 it still needs the container.
        r.write(FIELD, 127).unwrap();
        assert_eq!(
            r.write(TRANSMISSION_ENABLE, 0x8000_0000),
            Err(Status::WrongConfig)
        );
        assert!(r.refusal.as_deref().unwrap().contains("container"));
        // Video modes, resolutions that do not exist.
        assert_eq!(r.write(TRANSMISSION_MODE, 0), Err(Status::InvalidParameter));
        assert_eq!(
            r.write(VIEW_BASE + view::RESOLUTION, 6),
            Err(Status::InvalidParameter)
        );
        // Container of 8 profiles at 1280 points: streams.
        r.write(TRANSMISSION_MODE, 0xE000_0000).unwrap();
        r.write(CONTAINER_SIZE, 8).unwrap();
        assert_eq!(r.read(VIEW_BASE + view::WIDTH), Ok(3 * 1280));
        assert_eq!(r.read(VIEW_BASE + view::PAYLOAD), Ok(8 * 7680));
        let Effect::Start(s) = r.write(TRANSMISSION_ENABLE, 0x8000_0000).unwrap() else {
            panic!("no start");
        };
        assert!(matches!(
            s.transmission,
            Transmission::Container { per_frame: 8, .. }
        ));
        assert_eq!(s.rate_hz, 2000.0);
        // A partial window that does not fit is refused at start, not at the write.
        r.write(TRANSMISSION_ENABLE, 0).unwrap();
        r.write(TRANSMISSION_MODE, 0x4000_0000).unwrap();
        r.write(SHUTTER, 10).unwrap();
        r.write(IDLE, 90).unwrap();
        r.write(VIEW_BASE + view::OFFSET_Y, 1200).unwrap();
        r.write(VIEW_BASE + view::WIDTH, 8).unwrap();
        assert_eq!(
            r.write(TRANSMISSION_ENABLE, 0x8000_0000),
            Err(Status::WrongConfig)
        );
    }
}
