//! GVCP, the GigE Vision control protocol (UDP port 3956): the device's side of the
//! commands aravis sends, as bytes in and bytes out (no socket here).
//!
//! Every packet starts with an 8-byte big-endian header. A command: key `0x42`, flags
//! (`0x01` ack required), command code, payload length, request id. An ack: the 16-bit
//! status (`0x0000` success, `0x80xx` an error), the ack code (command + 1), payload
//! length, the command's request id echoed.
//!
//! | command | code | payload | ack payload |
//! |---|---|---|---|
//! | DISCOVERY | 0x0002 | — | the 248 bytes of bootstrap memory 0x0000–0x00F7 |
//! | PACKETRESEND | 0x0040 | channel·block id, first and last packet id (no ack) | — |
//! | READREG | 0x0080 | addresses, u32 each | their values |
//! | WRITEREG | 0x0082 | (address, value) pairs | reserved u16, pairs written u16 |
//! | READMEM | 0x0084 | address, reserved u16, count u16 (≤ 512, a multiple of 4) | address, the bytes |
//! | WRITEMEM | 0x0086 | address, bytes (≤ 512, a multiple of 4) | reserved u16, bytes written u16 |

use thiserror::Error;

/// The GVCP port.
pub const PORT: u16 = 3956;
/// Largest READMEM / WRITEMEM data block.
pub const MAX_MEM: usize = 512;
/// Size of the discovery ack's payload.
pub const DISCOVERY_LEN: usize = 0xF8;

const KEY: u8 = 0x42;
const HEADER: usize = 8;

/// Status codes of an ack (GigE Vision 2.0, table 19-1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// `0x0000`: the command was executed.
    Success,
    /// `0x8001`: the device does not support the command.
    NotImplemented,
    /// `0x8002`: a parameter of the command is invalid or out of range.
    InvalidParameter,
    /// `0x8003`: the address does not exist on the device.
    InvalidAddress,
    /// `0x8004`: the address cannot be written.
    WriteProtect,
    /// `0x8005`: an address or size that is not aligned.
    BadAlignment,
    /// `0x8006`: the address cannot be accessed now (e.g. another application has control).
    AccessDenied,
    /// `0x8007`: the device is busy and cannot serve the request.
    Busy,
    /// `0x800C`: the requested packet is no longer available.
    PacketUnavailable,
    /// `0x800F`: the device's current configuration does not allow the request.
    WrongConfig,
}

impl Status {
    /// The 16-bit status word.
    pub fn code(self) -> u16 {
        match self {
            Status::Success => 0x0000,
            Status::NotImplemented => 0x8001,
            Status::InvalidParameter => 0x8002,
            Status::InvalidAddress => 0x8003,
            Status::WriteProtect => 0x8004,
            Status::BadAlignment => 0x8005,
            Status::AccessDenied => 0x8006,
            Status::Busy => 0x8007,
            Status::PacketUnavailable => 0x800C,
            Status::WrongConfig => 0x800F,
        }
    }
}

/// A command packet.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Command {
    /// DISCOVERY: asks for the device's bootstrap identity.
    Discovery,
    /// READREG: reads the registers at these addresses.
    ReadReg(Vec<u32>),
    /// WRITEREG: writes these (address, value) pairs.
    WriteReg(Vec<(u32, u32)>),
    /// READMEM: reads a block of memory.
    ReadMem {
        /// First byte address.
        address: u32,
        /// Bytes to read (4 to 512, a multiple of 4).
        count: u16,
    },
    /// WRITEMEM: writes a block of memory.
    WriteMem {
        /// First byte address.
        address: u32,
        /// Bytes to write (4 to 512, a multiple of 4).
        data: Vec<u8>,
    },
    /// Packets `first..=last` of block `block_id` again (ids of 16/24 bits, or 64/32 with
    /// the extended-id flag).
    PacketResend {
        /// Block (frame) whose packets are wanted.
        block_id: u64,
        /// First packet id wanted.
        first: u32,
        /// Last packet id wanted.
        last: u32,
    },
    /// A command this device does not implement (answered `NotImplemented`).
    Other(u16),
}

/// A command with its header fields.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Request {
    /// The command and its payload.
    pub command: Command,
    /// Request id, echoed in the ack.
    pub req_id: u16,
    /// The sender wants an ack.
    pub ack_required: bool,
}

/// Bytes that are no GVCP command.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum ParseError {
    /// A datagram shorter than the header (its length).
    #[error("{0} bytes: shorter than the 8-byte GVCP header")]
    Short(usize),
    /// A first byte other than the GVCP key `0x42`.
    #[error("key {0:#04x} is not GVCP's 0x42")]
    Key(u8),
    /// Fewer payload bytes than the header declares.
    #[error("payload length {declared} declared, {got} bytes present")]
    Length {
        /// Payload length in the header.
        declared: usize,
        /// Payload bytes present.
        got: usize,
    },
    /// A payload that does not fit its command.
    #[error("command {command:#06x}: {reason}")]
    Payload {
        /// The command code.
        command: u16,
        /// What is wrong with the payload.
        reason: &'static str,
    },
}

fn be32(b: &[u8]) -> u32 {
    u32::from_be_bytes([b[0], b[1], b[2], b[3]])
}

/// Parses one command datagram.
pub fn parse(datagram: &[u8]) -> Result<Request, ParseError> {
    if datagram.len() < HEADER {
        return Err(ParseError::Short(datagram.len()));
    }
    if datagram[0] != KEY {
        return Err(ParseError::Key(datagram[0]));
    }
    let flags = datagram[1];
    let code = u16::from_be_bytes([datagram[2], datagram[3]]);
    let declared = usize::from(u16::from_be_bytes([datagram[4], datagram[5]]));
    let req_id = u16::from_be_bytes([datagram[6], datagram[7]]);
    let body = &datagram[HEADER..];
    if body.len() < declared {
        return Err(ParseError::Length {
            declared,
            got: body.len(),
        });
    }
    let body = &body[..declared];
    let bad = |reason| ParseError::Payload {
        command: code,
        reason,
    };
    let command = match code {
        0x0002 => Command::Discovery,
        0x0040 => {
            if flags & 0x10 != 0 {
                if body.len() < 20 {
                    return Err(bad("an extended-id resend needs 20 bytes"));
                }
                Command::PacketResend {
                    block_id: (u64::from(be32(&body[12..])) << 32) | u64::from(be32(&body[16..])),
                    first: be32(&body[4..]),
                    last: be32(&body[8..]),
                }
            } else {
                if body.len() < 12 {
                    return Err(bad("a resend needs 12 bytes"));
                }
                Command::PacketResend {
                    block_id: u64::from(be32(body) & 0xFFFF),
                    first: be32(&body[4..]) & 0x00FF_FFFF,
                    last: be32(&body[8..]) & 0x00FF_FFFF,
                }
            }
        }
        0x0080 => {
            if body.is_empty() || !body.len().is_multiple_of(4) || body.len() > MAX_MEM {
                return Err(bad("addresses must be 1 to 128 u32"));
            }
            Command::ReadReg(body.chunks_exact(4).map(be32).collect())
        }
        0x0082 => {
            if body.is_empty() || !body.len().is_multiple_of(8) || body.len() > MAX_MEM {
                return Err(bad("pairs must be 1 to 64 (address, value)"));
            }
            Command::WriteReg(
                body.chunks_exact(8)
                    .map(|p| (be32(p), be32(&p[4..])))
                    .collect(),
            )
        }
        0x0084 => {
            if body.len() < 8 {
                return Err(bad("READMEM needs an address and a count"));
            }
            let count = u16::from_be_bytes([body[6], body[7]]);
            if count == 0 || !count.is_multiple_of(4) || usize::from(count) > MAX_MEM {
                return Err(bad("the count must be 4 to 512, a multiple of 4"));
            }
            Command::ReadMem {
                address: be32(body),
                count,
            }
        }
        0x0086 => {
            let data = body.get(4..).unwrap_or_default();
            if data.is_empty() || data.len() % 4 != 0 || data.len() > MAX_MEM {
                return Err(bad("WRITEMEM data must be 4 to 512 bytes, a multiple of 4"));
            }
            Command::WriteMem {
                address: be32(body),
                data: data.to_vec(),
            }
        }
        other => Command::Other(other),
    };
    Ok(Request {
        command,
        req_id,
        ack_required: flags & 0x01 != 0,
    })
}

/// The ack code of a command code.
pub fn ack_code(command: u16) -> u16 {
    command.wrapping_add(1)
}

/// The command code of a parsed command.
pub fn code_of(command: &Command) -> u16 {
    match command {
        Command::Discovery => 0x0002,
        Command::PacketResend { .. } => 0x0040,
        Command::ReadReg(_) => 0x0080,
        Command::WriteReg(_) => 0x0082,
        Command::ReadMem { .. } => 0x0084,
        Command::WriteMem { .. } => 0x0086,
        Command::Other(c) => *c,
    }
}

/// An ack datagram: `status`, the ack of `command`, `req_id`, `payload`.
pub fn ack(status: Status, command: u16, req_id: u16, payload: &[u8]) -> Vec<u8> {
    let len = u16::try_from(payload.len()).unwrap_or(u16::MAX);
    let mut out = Vec::with_capacity(HEADER + payload.len());
    out.extend_from_slice(&status.code().to_be_bytes());
    out.extend_from_slice(&ack_code(command).to_be_bytes());
    out.extend_from_slice(&len.to_be_bytes());
    out.extend_from_slice(&req_id.to_be_bytes());
    out.extend_from_slice(&payload[..usize::from(len)]);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn aravis_commands_parse() {
        // The discovery aravis broadcasts.
        let d = parse(&[0x42, 0x01, 0x00, 0x02, 0x00, 0x00, 0xff, 0xff]).unwrap();
        assert_eq!(d.command, Command::Discovery);
        assert_eq!((d.req_id, d.ack_required), (0xffff, true));
        let r = parse(&[0x42, 1, 0, 0x80, 0, 4, 0xff, 0x14, 0, 0, 0x0a, 0]).unwrap();
        assert_eq!(r.command, Command::ReadReg(vec![0x0a00]));
        let w = parse(&[0x42, 1, 0, 0x82, 0, 8, 0, 7, 0, 0, 0x0a, 0, 0, 0, 0, 2]).unwrap();
        assert_eq!(w.command, Command::WriteReg(vec![(0x0a00, 2)]));
        let m = parse(&[0x42, 1, 0, 0x84, 0, 8, 0, 9, 0, 0, 2, 0, 0, 0, 2, 0]).unwrap();
        assert_eq!(
            m.command,
            Command::ReadMem {
                address: 0x200,
                count: 512
            }
        );
        let resend = parse(&[
            0x42, 0, 0, 0x40, 0, 12, 0xff, 0x14, 0, 0, 0, 11, 0, 0, 0, 1, 0, 0, 0, 3,
        ])
        .unwrap();
        assert_eq!(
            resend.command,
            Command::PacketResend {
                block_id: 11,
                first: 1,
                last: 3
            }
        );
        assert!(!resend.ack_required);
    }

    #[test]
    fn malformed_commands_are_errors() {
        assert_eq!(parse(&[0x42, 1, 0]), Err(ParseError::Short(3)));
        assert_eq!(
            parse(&[0x43, 1, 0, 0x80, 0, 0, 0, 1]),
            Err(ParseError::Key(0x43))
        );
        assert!(matches!(
            parse(&[0x42, 1, 0, 0x80, 0, 8, 0, 1, 0, 0, 0, 4]),
            Err(ParseError::Length { .. })
        ));
        // A READMEM of 3 bytes, and of 0.
        assert!(parse(&[0x42, 1, 0, 0x84, 0, 8, 0, 1, 0, 0, 0, 0, 0, 0, 0, 3]).is_err());
        assert!(parse(&[0x42, 1, 0, 0x84, 0, 8, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0]).is_err());
        assert!(parse(&[0x42, 1, 0, 0x82, 0, 4, 0, 1, 0, 0, 0, 0]).is_err());
    }

    #[test]
    fn acks_echo_the_request() {
        let a = ack(Status::Success, 0x0080, 0xff14, &[0, 0, 0, 2]);
        assert_eq!(a, [0, 0, 0, 0x81, 0, 4, 0xff, 0x14, 0, 0, 0, 2]);
        let e = ack(Status::InvalidAddress, 0x0084, 7, &[]);
        assert_eq!(e, [0x80, 0x03, 0, 0x85, 0, 0, 0, 7]);
    }
}
