//! The emulator link: profile buffers and a small control channel over one TCP connection.
//!
//! The real sensor speaks GigE Vision (GVCP control, GVSP stream); the emulator carries
//! the same profile buffers over a documented framing instead, so that the profiler
//! service reads the emulator exactly as it would read the sensor's buffers.
//!
//! # Framing
//!
//! Both directions carry frames; integers little-endian (the profile buffer inside a
//! `PROFILE` frame stays in the sensor's own big-endian layout):
//!
//! ```text
//! frame   = length:u32  kind:u8  payload     length = 1 + payload bytes, at most 131 072
//! ```
//!
//! | kind | name        | direction | payload |
//! |------|-------------|-----------|---------|
//! | 0x01 | `HELLO`     | server → client, first frame | status |
//! | 0x02 | `STATUS`    | server → client, reply       | status |
//! | 0x03 | `ERROR`     | server → client, reply       | code:u16, UTF-8 message |
//! | 0x04 | `PROFILE`   | server → client, while streaming | one profile buffer (`status.layout.buffer_len()` bytes) |
//! | 0x10 | `QUERY`     | client → server | — |
//! | 0x11 | `SET_POINTS`| client → server | points per profile:u16 (160, 320, 640 or 1280) |
//! | 0x12 | `SET_RATE`  | client → server | profiles per second:f64 (0 < rate ≤ 2000) |
//! | 0x13 | `START`     | client → server | — |
//! | 0x14 | `STOP`      | client → server | — |
//!
//! Status (28 bytes): protocol version:u16, sensor model:u16 (SDK `TScannerType`),
//! points per profile:u16, profile configuration:u8 (SDK `TProfileConfig`), streaming:u8
//! (0/1), partial profile start point, start point data, point count, point data width
//! (u16 each, 0 for PROFILE), rate:f64, latency:u32 — µs from shutter close to the
//! buffer leaving the sensor, which no host clock can observe (give it to
//! [`crate::ClockParams::sensor_latency`]).
//!
//! Every request is answered, in order, by one `STATUS` (the state after the request) or
//! one `ERROR`; `PROFILE` frames may come between a request and its reply. Error codes:
//! 1 malformed request, 2 points per profile out of range, 3 rate out of range,
//! 4 request not understood, 5 not allowed while streaming (points per profile, as the
//! SDK's `set_resolution`), 6 another client holds the sensor (sent instead of `HELLO`,
//! then the connection is closed).
//!
//! # Example
//!
//! Framing a request and reading it back:
//!
//! ```
//! use layerguard_scancontrol::protocol::{parse_frame, Frame};
//! let mut wire = Vec::new();
//! Frame::SetPoints(640).encode(&mut wire);
//! assert_eq!(wire, [3, 0, 0, 0, 0x11, 0x80, 0x02]);
//! let (frame, used) = parse_frame(&wire).unwrap().unwrap();
//! assert_eq!((frame, used), (Frame::SetPoints(640), 7));
//! ```

use thiserror::Error;

use crate::layout::{BufferLayout, LAYOUT_RECORD_LEN, LayoutError, check_points};

/// Version of this framing, sent in every status.
pub const PROTOCOL_VERSION: u16 = 1;
/// Largest frame (length field value) accepted: a full 1280-point profile plus slack.
pub const MAX_FRAME_LEN: u32 = 128 * 1024;
/// Highest profile rate of a scanCONTROL 2950 (2900 quick reference).
pub const MAX_RATE_HZ: f64 = 2000.0;
/// Default TCP port of the profiler emulator.
pub const DEFAULT_PORT: u16 = 7401;

const STATUS_LEN: usize = 28;

/// Bytes that are not a frame of this protocol.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum FrameError {
    /// A length field of 0 or above [`MAX_FRAME_LEN`].
    #[error("frame length {0} is 0 or above {MAX_FRAME_LEN}")]
    Length(u32),
    /// A frame kind this protocol does not define.
    #[error("unknown frame kind {0:#04x}")]
    Kind(u8),
    /// A payload that does not fit its frame kind.
    #[error("frame kind {kind:#04x}: {reason}")]
    Payload {
        /// The frame kind.
        kind: u8,
        /// What is wrong with the payload.
        reason: String,
    },
    /// A status whose layout the SDK would refuse.
    #[error("status frame: {0}")]
    Layout(#[from] LayoutError),
}

/// Why the server refused a request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorCode {
    /// 1: malformed request.
    Malformed,
    /// 2: points per profile out of range.
    Points,
    /// 3: rate out of range.
    Rate,
    /// 4: request not understood.
    Unsupported,
    /// 5: not allowed while streaming.
    State,
    /// 6: another client holds the sensor.
    Busy,
    /// A code this crate does not know.
    Other(u16),
}

impl ErrorCode {
    /// The code sent on the wire.
    pub fn code(self) -> u16 {
        match self {
            ErrorCode::Malformed => 1,
            ErrorCode::Points => 2,
            ErrorCode::Rate => 3,
            ErrorCode::Unsupported => 4,
            ErrorCode::State => 5,
            ErrorCode::Busy => 6,
            ErrorCode::Other(c) => c,
        }
    }

    /// The error code of a wire code ([`ErrorCode::Other`] for an unknown one).
    pub fn from_code(code: u16) -> Self {
        match code {
            1 => ErrorCode::Malformed,
            2 => ErrorCode::Points,
            3 => ErrorCode::Rate,
            4 => ErrorCode::Unsupported,
            5 => ErrorCode::State,
            6 => ErrorCode::Busy,
            c => ErrorCode::Other(c),
        }
    }
}

/// The emulated sensor's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Status {
    /// Layout of the profile buffers the sensor sends.
    pub layout: BufferLayout,
    /// Profile rate, profiles per second.
    pub rate_hz: f64,
    /// Whether the sensor is sending profiles.
    pub streaming: bool,
    /// Shutter close to the buffer leaving the sensor, µs.
    pub latency_us: u32,
}

/// Checks a profile rate against the sensor's range.
pub fn check_rate(rate_hz: f64) -> Result<(), String> {
    if rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= MAX_RATE_HZ {
        Ok(())
    } else {
        Err(format!(
            "rate {rate_hz} profiles/s is outside (0, {MAX_RATE_HZ}]"
        ))
    }
}

/// Checks points per profile (160, 320, 640 or 1280).
pub fn check_points_per_profile(points: u16) -> Result<(), String> {
    check_points(points).map_err(|e| e.to_string())
}

/// One frame of the emulator link.
#[derive(Debug, Clone, PartialEq)]
pub enum Frame {
    /// `HELLO`: the server's first frame, with its status.
    Hello(Status),
    /// `STATUS`: the state after a request.
    Status(Status),
    /// `ERROR`: a refused request.
    Error {
        /// Why the request was refused.
        code: ErrorCode,
        /// Human-readable explanation.
        message: String,
    },
    /// `PROFILE`: one profile buffer, in the sensor's byte layout.
    Profile(Vec<u8>),
    /// `QUERY`: asks for the status.
    Query,
    /// `SET_POINTS`: sets points per profile.
    SetPoints(u16),
    /// `SET_RATE`: sets the profile rate, profiles per second.
    SetRate(f64),
    /// `START`: starts streaming profiles.
    Start,
    /// `STOP`: stops streaming profiles.
    Stop,
}

mod kind {
    pub const HELLO: u8 = 0x01;
    pub const STATUS: u8 = 0x02;
    pub const ERROR: u8 = 0x03;
    pub const PROFILE: u8 = 0x04;
    pub const QUERY: u8 = 0x10;
    pub const SET_POINTS: u8 = 0x11;
    pub const SET_RATE: u8 = 0x12;
    pub const START: u8 = 0x13;
    pub const STOP: u8 = 0x14;
}

fn put_header(out: &mut Vec<u8>, kind: u8, payload_len: usize) {
    let len = u32::try_from(1 + payload_len).unwrap_or(u32::MAX);
    out.extend_from_slice(&len.to_le_bytes());
    out.push(kind);
}

fn put_status(out: &mut Vec<u8>, s: &Status) {
    out.extend_from_slice(&PROTOCOL_VERSION.to_le_bytes());
    out.extend_from_slice(&s.layout.to_record(u8::from(s.streaming)));
    out.extend_from_slice(&s.rate_hz.to_le_bytes());
    out.extend_from_slice(&s.latency_us.to_le_bytes());
}

fn get_status(kind: u8, b: &[u8]) -> Result<Status, FrameError> {
    let bad = |reason: String| FrameError::Payload { kind, reason };
    if b.len() != STATUS_LEN {
        return Err(bad(format!(
            "status of {} bytes (expected {STATUS_LEN})",
            b.len()
        )));
    }
    let u16_at = |i: usize| u16::from_le_bytes([b[i], b[i + 1]]);
    if u16_at(0) != PROTOCOL_VERSION {
        return Err(bad(format!(
            "protocol version {} (this build speaks {PROTOCOL_VERSION})",
            u16_at(0)
        )));
    }
    let mut record = [0u8; LAYOUT_RECORD_LEN];
    record.copy_from_slice(&b[2..2 + LAYOUT_RECORD_LEN]);
    let (layout, streaming) = BufferLayout::from_record(&record)?;
    let streaming = match streaming {
        0 => false,
        1 => true,
        other => return Err(bad(format!("streaming flag {other}"))),
    };
    let mut rate = [0u8; 8];
    rate.copy_from_slice(&b[16..24]);
    let latency_us = u32::from_le_bytes([b[24], b[25], b[26], b[27]]);
    let rate_hz = f64::from_le_bytes(rate);
    check_rate(rate_hz).map_err(bad)?;
    Ok(Status {
        layout,
        rate_hz,
        streaming,
        latency_us,
    })
}

impl Frame {
    /// Appends the frame's bytes to `out`.
    pub fn encode(&self, out: &mut Vec<u8>) {
        match self {
            Frame::Hello(s) | Frame::Status(s) => {
                put_header(
                    out,
                    if matches!(self, Frame::Hello(_)) {
                        kind::HELLO
                    } else {
                        kind::STATUS
                    },
                    STATUS_LEN,
                );
                put_status(out, s);
            }
            Frame::Error { code, message } => {
                put_header(out, kind::ERROR, 2 + message.len());
                out.extend_from_slice(&code.code().to_le_bytes());
                out.extend_from_slice(message.as_bytes());
            }
            Frame::Profile(buffer) => encode_profile(buffer, out),
            Frame::Query => put_header(out, kind::QUERY, 0),
            Frame::SetPoints(p) => {
                put_header(out, kind::SET_POINTS, 2);
                out.extend_from_slice(&p.to_le_bytes());
            }
            Frame::SetRate(r) => {
                put_header(out, kind::SET_RATE, 8);
                out.extend_from_slice(&r.to_le_bytes());
            }
            Frame::Start => put_header(out, kind::START, 0),
            Frame::Stop => put_header(out, kind::STOP, 0),
        }
    }

    fn decode(kind: u8, payload: &[u8]) -> Result<Frame, FrameError> {
        let fixed = |n: usize| {
            if payload.len() == n {
                Ok(())
            } else {
                Err(FrameError::Payload {
                    kind,
                    reason: format!("{} payload bytes (expected {n})", payload.len()),
                })
            }
        };
        match kind {
            kind::HELLO => Ok(Frame::Hello(get_status(kind, payload)?)),
            kind::STATUS => Ok(Frame::Status(get_status(kind, payload)?)),
            kind::ERROR => {
                if payload.len() < 2 {
                    return Err(FrameError::Payload {
                        kind,
                        reason: "error frame without a code".into(),
                    });
                }
                Ok(Frame::Error {
                    code: ErrorCode::from_code(u16::from_le_bytes([payload[0], payload[1]])),
                    message: String::from_utf8_lossy(&payload[2..]).into_owned(),
                })
            }
            kind::PROFILE => Ok(Frame::Profile(payload.to_vec())),
            kind::QUERY => fixed(0).map(|_| Frame::Query),
            kind::SET_POINTS => {
                fixed(2).map(|_| Frame::SetPoints(u16::from_le_bytes([payload[0], payload[1]])))
            }
            kind::SET_RATE => fixed(8).map(|_| {
                let mut r = [0u8; 8];
                r.copy_from_slice(payload);
                Frame::SetRate(f64::from_le_bytes(r))
            }),
            kind::START => fixed(0).map(|_| Frame::Start),
            kind::STOP => fixed(0).map(|_| Frame::Stop),
            other => Err(FrameError::Kind(other)),
        }
    }
}

/// Appends a `PROFILE` frame carrying `buffer` to `out` (without building a [`Frame`]).
pub fn encode_profile(buffer: &[u8], out: &mut Vec<u8>) {
    profile_frame_header(buffer.len(), out);
    out.extend_from_slice(buffer);
}

/// Appends the header of a `PROFILE` frame whose `buffer_len` bytes of buffer the caller
/// appends next (to encode a profile straight into its frame).
pub fn profile_frame_header(buffer_len: usize, out: &mut Vec<u8>) {
    put_header(out, kind::PROFILE, buffer_len);
}

/// The profile buffers of the `PROFILE` frames in `bytes` (as [`encode_profile`] and
/// [`profile_frame_header`] write them), without copying; other frames are skipped, and a
/// frame cut short ends the walk.
pub fn profile_buffers(bytes: &[u8]) -> impl Iterator<Item = &[u8]> {
    let mut rest = bytes;
    std::iter::from_fn(move || {
        loop {
            let head = rest.get(..5)?;
            let len = u32::from_le_bytes([head[0], head[1], head[2], head[3]]) as usize;
            let body = rest.get(5..4 + len.max(1))?;
            let kind = head[4];
            rest = &rest[4 + len.max(1)..];
            if kind == kind::PROFILE {
                return Some(body);
            }
        }
    })
}

/// Parses the first frame of `bytes`: `Ok(None)` if the bytes end before the frame does,
/// else the frame and how many bytes it took. An error means the stream cannot be
/// resynchronised: close the connection.
pub fn parse_frame(bytes: &[u8]) -> Result<Option<(Frame, usize)>, FrameError> {
    let Some(head) = bytes.get(..4) else {
        return Ok(None);
    };
    let len = u32::from_le_bytes([head[0], head[1], head[2], head[3]]);
    if len == 0 || len > MAX_FRAME_LEN {
        return Err(FrameError::Length(len));
    }
    let end = 4 + len as usize;
    let Some(body) = bytes.get(4..end) else {
        return Ok(None);
    };
    Ok(Some((Frame::decode(body[0], &body[1..])?, end)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::layout::{ProfileConfig, SensorModel};

    fn status() -> Status {
        Status {
            layout: BufferLayout::layerguard(SensorModel::Sc29xx50, 1280).unwrap(),
            rate_hz: 2000.0,
            streaming: true,
            latency_us: 3000,
        }
    }

    #[test]
    fn every_frame_round_trips() {
        let frames = [
            Frame::Hello(status()),
            Frame::Status(Status {
                streaming: false,
                rate_hz: 300.5,
                ..status()
            }),
            Frame::Status(Status {
                layout: BufferLayout::new(SensorModel::Sc29xx25, 640, ProfileConfig::Profile)
                    .unwrap(),
                ..status()
            }),
            Frame::Error {
                code: ErrorCode::Rate,
                message: "rate 5000 is too high".into(),
            },
            Frame::Profile(vec![1, 2, 3, 4]),
            Frame::Query,
            Frame::SetPoints(1280),
            Frame::SetRate(1999.5),
            Frame::Start,
            Frame::Stop,
        ];
        let mut wire = Vec::new();
        for f in &frames {
            f.encode(&mut wire);
        }
        let mut at = 0;
        for f in &frames {
            let (g, used) = parse_frame(&wire[at..]).unwrap().unwrap();
            assert_eq!(&g, f);
            at += used;
        }
        assert_eq!(at, wire.len());
    }

    #[test]
    fn partial_and_bad_frames() {
        let mut wire = Vec::new();
        Frame::Hello(status()).encode(&mut wire);
        for cut in 0..wire.len() {
            assert_eq!(parse_frame(&wire[..cut]), Ok(None), "cut {cut}");
        }
        assert_eq!(parse_frame(&[0, 0, 0, 0, 1]), Err(FrameError::Length(0)));
        assert_eq!(
            parse_frame(&[0, 0, 0, 1, 1]),
            Err(FrameError::Length(1 << 24))
        );
        assert_eq!(
            parse_frame(&[1, 0, 0, 0, 0x7F]),
            Err(FrameError::Kind(0x7F))
        );
        assert!(matches!(
            parse_frame(&[2, 0, 0, 0, 0x10, 0]),
            Err(FrameError::Payload { kind: 0x10, .. })
        ));
        let mut bad = wire.clone();
        bad[4 + 1 + 4] = 100; // 356 points per profile
        assert!(matches!(parse_frame(&bad), Err(FrameError::Layout(_))));
        let mut bad = wire.clone();
        let n = bad.len();
        bad[n - 12..n - 4].copy_from_slice(&f64::NAN.to_le_bytes());
        assert!(matches!(
            parse_frame(&bad),
            Err(FrameError::Payload { kind: 0x01, .. })
        ));
    }

    #[test]
    fn a_profile_frame_can_be_built_in_place() {
        let buffer = [7u8; 40];
        let (mut a, mut b) = (Vec::new(), Vec::new());
        encode_profile(&buffer, &mut a);
        profile_frame_header(buffer.len(), &mut b);
        b.extend_from_slice(&buffer);
        assert_eq!(a, b);
        assert_eq!(
            parse_frame(&a).unwrap().unwrap().0,
            Frame::Profile(buffer.to_vec())
        );
    }

    #[test]
    fn limits() {
        assert!(check_rate(2000.0).is_ok() && check_rate(0.5).is_ok());
        for r in [0.0, -1.0, 2000.01, f64::INFINITY, f64::NAN] {
            assert!(check_rate(r).is_err(), "{r}");
        }
        for c in 0..10 {
            assert_eq!(ErrorCode::from_code(c).code(), c);
        }
        assert!(check_points_per_profile(640).is_ok());
        // The buffers of a batch of frames, other frames skipped, a cut frame the end.
        let mut batch = Vec::new();
        encode_profile(&[1, 2, 3], &mut batch);
        Frame::Query.encode(&mut batch);
        encode_profile(&[4; 10], &mut batch);
        encode_profile(&[5; 10], &mut batch);
        batch.truncate(batch.len() - 1);
        let buffers: Vec<&[u8]> = profile_buffers(&batch).collect();
        assert_eq!(buffers, [&[1u8, 2, 3][..], &[4; 10][..]]);
        assert!(check_points_per_profile(480).is_err());
        assert!(check_points_per_profile(500).is_err());
    }
}
