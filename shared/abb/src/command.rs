//! Client side of the command socket: typed requests, their encoding, and reply parsing.
//!
//! [`Request::encode`] gives the exact bytes to send in one write; [`parse_reply`] is fed
//! everything received since, and says whether the reply is complete and what it means.
//! Both are pure functions: the tokio client in [`crate::client`] is a thin loop around
//! them. The protocol itself is described in the crate documentation.

use std::fmt;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use thiserror::Error;

use crate::rapid::{format_param, parse_num};

/// The longest request or reply: a RAPID `string` holds 80 characters, and the server
/// reads a request with one `SocketReceive \Str`.
pub const MAX_MESSAGE_LEN: usize = 80;

/// `SERVER_OK`: the request was understood and executed.
pub const SERVER_OK: u8 = 1;
/// `SERVER_BAD_MSG`: wrong parameter count, unknown code or illegal output index.
pub const SERVER_BAD_MSG: u8 = 0;

/// Instruction codes of `SERVER_command.mod` that this crate speaks.
pub mod code {
    /// Ping.
    pub const PING: u16 = 0;
    /// Get the TCP pose of `currentTool` in `currentWobj`.
    pub const GET_CARTESIAN: u16 = 3;
    /// Get the six robot joints.
    pub const GET_JOINTS: u16 = 4;
    /// Set the tool frame (`currentTool.tframe`).
    pub const SET_TOOL: u16 = 6;
    /// Set the work object's object frame (`currentWobj.oframe`).
    pub const SET_WORK_OBJECT: u16 = 7;
    /// Set the speed data used by later moves.
    pub const SET_SPEED: u16 = 8;
    /// Set the zone data used by later moves.
    pub const SET_ZONE: u16 = 9;
    /// Queue a linear move (`MoveL`).
    pub const MOVE_L: u16 = 1;
    /// Queue a joint move (`MoveJ`).
    pub const MOVE_J: u16 = 10;
    /// Queue a linear move that switches the beam at its start (`TriggL`).
    pub const TRIGG_L: u16 = 11;
    /// Queue an external axis move.
    pub const EXTERNAL_AXIS: u16 = 12;
    /// Queue a wait for a digital input (`WaitDI`).
    pub const WAIT_INPUT: u16 = 93;
    /// Queue a wait (`WaitTime`).
    pub const WAIT_TIME: u16 = 94;
    /// Queue a group output (`SetGO` when the motion task reaches it).
    pub const QUEUE_GROUP_OUTPUT: u16 = 95;
    /// Queue an analog output.
    pub const QUEUE_ANALOG_OUTPUT: u16 = 96;
    /// Queue a digital output.
    pub const QUEUE_DIGITAL_OUTPUT: u16 = 97;
    /// Force a group output now (`SetGO`).
    pub const FORCE_GROUP_OUTPUT: u16 = 85;
    /// Force an analog output now (`SetAO`).
    pub const FORCE_ANALOG_OUTPUT: u16 = 86;
    /// Force a digital output now (`SetDO`).
    pub const FORCE_DIGITAL_OUTPUT: u16 = 87;
    /// Close the connection (no reply).
    pub const CLOSE: u16 = 99;
    /// Cancel motion: drop the buffered moves and stop the robot.
    pub const CANCEL_MOTION: u16 = 100;
}

/// Speed data for later moves (`speeddata`): TCP and reorientation speed of the robot,
/// linear and rotational speed of external axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Speed {
    /// `v_tcp`, mm/s.
    pub tcp_mm_s: f64,
    /// `v_ori`, deg/s.
    pub orientation_deg_s: f64,
    /// `v_leax`, mm/s.
    pub linear_external_mm_s: f64,
    /// `v_reax`, deg/s.
    pub rotational_external_deg_s: f64,
}

/// Zone data for later moves (code 9).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Zone {
    /// A fine point: the robot stops at every target (the zone sizes are then 0).
    pub fine: bool,
    /// `pzone_tcp`, mm.
    pub tcp_mm: f64,
    /// `pzone_ori`, mm.
    pub orientation_mm: f64,
    /// `zone_ori`, degrees.
    pub orientation_deg: f64,
}

/// A job instruction: `SERVER_command.mod` puts it in the 48-slot ring that the motion task
/// (`SERVER_motion.mod`) runs in order, and answers `BUFFER_OK`, or `BUFFER_FULL` without
/// queueing it when the ring is full. Targets are the TCP of the current tool in the current
/// work object, mm; the speed and zone are the ones set when the instruction is queued.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Instruction {
    /// `1 x y z q1 q2 q3 q4 #`: `MoveL`.
    MoveL(Isometry3<f64>),
    /// `10 x y z q1 q2 q3 q4 #`: `MoveJ`.
    MoveJ(Isometry3<f64>),
    /// `11 x y z q1 q2 q3 q4 on #`: `TriggL`, the beam switched on (`on` ≥ 1) or off at the
    /// move's start, by the trigger output of the configured laser (`Do_FL_RayoLaserEnc` for a
    /// Rofin, `TdoPStartStat` for a Trumpf).
    TriggL {
        /// The target.
        target: Isometry3<f64>,
        /// Beam on (true) or off along the move.
        laser_on: bool,
    },
    /// `12 axis position speed #`: external axis 1 (`eax_b`) or 2 (`eax_c`) to `position`,
    /// degrees, at `speed` deg/s (`v_reax`).
    ExternalAxis {
        /// 1 or 2.
        axis: u8,
        /// Degrees.
        position_deg: f64,
        /// deg/s.
        speed_deg_s: f64,
    },
    /// `93 index 0|1 #`: wait until digital input `index` of the module's table is set or
    /// reset.
    WaitInput {
        /// Position in the `CASE` table of code 93.
        index: u8,
        /// The awaited value.
        on: bool,
    },
    /// `94 seconds #`: `WaitTime`.
    WaitTime {
        /// Seconds.
        seconds: f64,
    },
    /// `95 index value #`: the group output when the motion task reaches it.
    GroupOutput {
        /// Position in the `CASE` table of code 95 (as 85's).
        index: u8,
        /// The group's value.
        value: u32,
    },
    /// `96 index value #`: the analog output when the motion task reaches it.
    AnalogOutput {
        /// Position in the `CASE` table of code 96 (as 86's).
        index: u8,
        /// The analog value.
        value: f64,
    },
    /// `97 index 0|1 #`: the digital output when the motion task reaches it.
    DigitalOutput {
        /// Position in the `CASE` table of code 97 (as 87's).
        index: u8,
        /// Set or reset.
        on: bool,
    },
}

impl Instruction {
    /// The instruction code.
    pub fn code(&self) -> u16 {
        match self {
            Instruction::MoveL(_) => code::MOVE_L,
            Instruction::MoveJ(_) => code::MOVE_J,
            Instruction::TriggL { .. } => code::TRIGG_L,
            Instruction::ExternalAxis { .. } => code::EXTERNAL_AXIS,
            Instruction::WaitInput { .. } => code::WAIT_INPUT,
            Instruction::WaitTime { .. } => code::WAIT_TIME,
            Instruction::GroupOutput { .. } => code::QUEUE_GROUP_OUTPUT,
            Instruction::AnalogOutput { .. } => code::QUEUE_ANALOG_OUTPUT,
            Instruction::DigitalOutput { .. } => code::QUEUE_DIGITAL_OUTPUT,
        }
    }

    /// Whether it moves the robot or an external axis.
    pub fn is_motion(&self) -> bool {
        matches!(
            self,
            Instruction::MoveL(_)
                | Instruction::MoveJ(_)
                | Instruction::TriggL { .. }
                | Instruction::ExternalAxis { .. }
        )
    }
}

/// The six robot joints as the controller reports them (`robax.rax_1..rax_6`), degrees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointsDeg(pub [f64; 6]);

impl JointsDeg {
    /// The joints in radians.
    pub fn to_radians(&self) -> [f64; 6] {
        self.0.map(f64::to_radians)
    }
}

/// A request to the command server.
#[derive(Debug, Clone, PartialEq)]
pub enum Request {
    /// `0 #`.
    Ping,
    /// `3 #`: TCP of the current tool in the current work object.
    GetCartesian,
    /// `4 #`: the six robot joints.
    GetJoints,
    /// `6 x y z q1 q2 q3 q4 #`: the tool frame relative to the flange (`tool0`), mm.
    SetTool(Isometry3<f64>),
    /// `7 x y z q1 q2 q3 q4 #`: the work object's object frame, mm.
    SetWorkObject(Isometry3<f64>),
    /// `8 v_tcp v_ori v_leax v_reax #`.
    SetSpeed(Speed),
    /// `85 index value #`: force the group output at `index` of the module's table.
    ForceGroupOutput {
        /// Position in the `CASE` table of code 85.
        index: u8,
        /// The group's value, an unsigned integer of its bits.
        value: u32,
    },
    /// `86 index value #`: force the analog output at `index` of the module's table.
    ForceAnalogOutput {
        /// Position in the `CASE` table of code 86.
        index: u8,
        /// The analog value, in the signal's logical unit.
        value: f64,
    },
    /// `87 index 0|1 #`: force the digital output at `index` of the module's table.
    ForceDigitalOutput {
        /// Position in the `CASE` table of code 87.
        index: u8,
        /// Set (1) or reset (0).
        on: bool,
    },
    /// `9 fine pzone_tcp pzone_ori zone_ori #`.
    SetZone(Zone),
    /// A job instruction for the motion ring.
    Queue(Instruction),
    /// `100 #`: empties the ring, and the motion task's cancel handler stops the robot.
    CancelMotion,
    /// `99 #`: the server resets, closes the socket and answers nothing.
    Close,
}

/// Why a request cannot be encoded.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum EncodeError {
    /// NaN or infinite parameters would be refused by `StrToVal` and silently counted.
    #[error("request {code} has a non-finite {field}")]
    NonFinite {
        /// The instruction code.
        code: u16,
        /// Which parameter.
        field: &'static str,
    },
    /// The server reads at most 80 characters; the rest would be a second, corrupt message.
    #[error("request {code} is {len} bytes, more than the controller's 80")]
    TooLong {
        /// The instruction code.
        code: u16,
        /// Encoded length.
        len: usize,
    },
}

impl Request {
    /// Its reply ends in a number (codes 3 and 4): with no terminator, the end of the
    /// reply is only the end of what the server sent.
    pub fn reply_ends_in_a_number(&self) -> bool {
        matches!(self, Request::GetJoints | Request::GetCartesian)
    }

    /// The instruction code.
    pub fn code(&self) -> u16 {
        match self {
            Request::Ping => code::PING,
            Request::GetCartesian => code::GET_CARTESIAN,
            Request::GetJoints => code::GET_JOINTS,
            Request::SetTool(_) => code::SET_TOOL,
            Request::SetWorkObject(_) => code::SET_WORK_OBJECT,
            Request::SetSpeed(_) => code::SET_SPEED,
            Request::SetZone(_) => code::SET_ZONE,
            Request::Queue(i) => i.code(),
            Request::ForceGroupOutput { .. } => code::FORCE_GROUP_OUTPUT,
            Request::ForceAnalogOutput { .. } => code::FORCE_ANALOG_OUTPUT,
            Request::ForceDigitalOutput { .. } => code::FORCE_DIGITAL_OUTPUT,
            Request::CancelMotion => code::CANCEL_MOTION,
            Request::Close => code::CLOSE,
        }
    }

    /// Whether the server answers (every request but [`Request::Close`]).
    pub fn expects_reply(&self) -> bool {
        !matches!(self, Request::Close)
    }

    /// The request as sent: `"<code> <p1> … <pn> #"`, every field followed by one space.
    /// Lengths go out with 3 decimals (µm), quaternion components with 6, trailing zeros
    /// dropped.
    pub fn encode(&self) -> Result<Vec<u8>, EncodeError> {
        let code = self.code();
        let mut fields: Vec<String> = vec![code.to_string()];
        let mut push = |value: f64, decimals: usize, field: &'static str| {
            let text =
                format_param(value, decimals).ok_or(EncodeError::NonFinite { code, field })?;
            fields.push(text);
            Ok::<(), EncodeError>(())
        };
        match self {
            Request::Ping
            | Request::GetCartesian
            | Request::GetJoints
            | Request::CancelMotion
            | Request::Close => {}
            Request::SetTool(pose)
            | Request::SetWorkObject(pose)
            | Request::Queue(Instruction::MoveL(pose) | Instruction::MoveJ(pose)) => {
                push_pose(&mut push, pose)?;
            }
            Request::Queue(Instruction::TriggL { target, laser_on }) => {
                push_pose(&mut push, target)?;
                push(f64::from(u8::from(*laser_on)), 0, "on")?;
            }
            Request::Queue(Instruction::ExternalAxis {
                axis,
                position_deg,
                speed_deg_s,
            }) => {
                push(f64::from(*axis), 0, "axis")?;
                push(*position_deg, 4, "position")?;
                push(*speed_deg_s, 3, "speed")?;
            }
            Request::Queue(Instruction::WaitTime { seconds }) => push(*seconds, 3, "seconds")?,
            Request::Queue(
                Instruction::WaitInput { index, on } | Instruction::DigitalOutput { index, on },
            ) => {
                push(f64::from(*index), 0, "index")?;
                push(f64::from(u8::from(*on)), 0, "value")?;
            }
            Request::Queue(Instruction::GroupOutput { index, value }) => {
                push(f64::from(*index), 0, "index")?;
                push(f64::from(*value), 0, "value")?;
            }
            Request::Queue(Instruction::AnalogOutput { index, value }) => {
                push(f64::from(*index), 0, "index")?;
                push(*value, 4, "value")?;
            }
            Request::SetZone(z) => {
                push(f64::from(u8::from(z.fine)), 0, "fine")?;
                push(z.tcp_mm, 3, "pzone_tcp")?;
                push(z.orientation_mm, 3, "pzone_ori")?;
                push(z.orientation_deg, 3, "zone_ori")?;
            }
            Request::SetSpeed(s) => {
                push(s.tcp_mm_s, 3, "v_tcp")?;
                push(s.orientation_deg_s, 3, "v_ori")?;
                push(s.linear_external_mm_s, 3, "v_leax")?;
                push(s.rotational_external_deg_s, 3, "v_reax")?;
            }
            Request::ForceGroupOutput { index, value } => {
                push(f64::from(*index), 0, "index")?;
                push(f64::from(*value), 0, "value")?;
            }
            Request::ForceAnalogOutput { index, value } => {
                push(f64::from(*index), 0, "index")?;
                push(*value, 4, "value")?;
            }
            Request::ForceDigitalOutput { index, on } => {
                push(f64::from(*index), 0, "index")?;
                push(if *on { 1.0 } else { 0.0 }, 0, "value")?;
            }
        }
        let mut text = fields.join(" ");
        text.push_str(" #");
        if text.len() > MAX_MESSAGE_LEN {
            return Err(EncodeError::TooLong {
                code,
                len: text.len(),
            });
        }
        Ok(text.into_bytes())
    }
}

/// Pushes `x y z q1 q2 q3 q4`: lengths with 3 decimals, the quaternion with 6.
fn push_pose(
    push: &mut impl FnMut(f64, usize, &'static str) -> Result<(), EncodeError>,
    pose: &Isometry3<f64>,
) -> Result<(), EncodeError> {
    let t = pose.translation.vector;
    push(t.x, 3, "x")?;
    push(t.y, 3, "y")?;
    push(t.z, 3, "z")?;
    let q = pose.rotation.quaternion();
    push(q.w, 6, "q1")?;
    push(q.i, 6, "q2")?;
    push(q.j, 6, "q3")?;
    push(q.k, 6, "q4")
}

/// Bytes received from a peer, kept for error reports; `Display` shows them escaped.
#[derive(Clone, PartialEq, Eq, Default)]
pub struct RawBytes(pub Vec<u8>);

impl fmt::Display for RawBytes {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "\"{}\"", self.0.escape_ascii())
    }
}

impl fmt::Debug for RawBytes {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Display::fmt(self, f)
    }
}

/// A successful reply.
#[derive(Debug, Clone, PartialEq)]
pub enum Reply {
    /// `"<code> 1 "` (or `"<code> 1 BUFFER_OK"` for 85/86/87): done.
    Done,
    /// `"4 1 j1 … j6"`.
    Joints(JointsDeg),
    /// `"3 1 x y z q1 q2 q3 q4"`: TCP of the current tool in the current work object
    /// (mm, 0.01 mm and 0.001 quaternion resolution).
    Cartesian(Isometry3<f64>),
}

/// A reply that is not the success the request asked for. Every variant carries the
/// bytes received.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ReplyError {
    /// `"<code> 0 …"`: wrong parameter count, unknown code or illegal output index.
    #[error("the controller refused request {code}: {raw}")]
    Refused {
        /// The instruction code.
        code: u16,
        /// The reply.
        raw: RawBytes,
    },
    /// `"<code> 1 BUFFER_FULL"`: the motion ring was full (48 instructions) and the request
    /// was NOT done: a forced output was not set, an instruction was not queued.
    #[error("the controller did not execute request {code}, its motion buffer is full: {raw}")]
    BufferFull {
        /// The instruction code.
        code: u16,
        /// The reply.
        raw: RawBytes,
    },
    /// The reply answers another instruction code (a stale reply, or the server parsed
    /// the request as corrupt and echoed its previous code).
    #[error("expected a reply to request {expected}, got {raw}")]
    UnexpectedCode {
        /// The code of the request sent.
        expected: u16,
        /// The reply.
        raw: RawBytes,
    },
    /// Not a reply of this protocol.
    #[error("malformed reply to request {code} ({reason}): {raw}")]
    Malformed {
        /// The code of the request sent.
        code: u16,
        /// What is wrong.
        reason: &'static str,
        /// The reply.
        raw: RawBytes,
    },
}

impl ReplyError {
    /// Whether the connection is still in step after this error (the controller answered
    /// the request, only not with success).
    pub fn keeps_sync(&self) -> bool {
        matches!(
            self,
            ReplyError::Refused { .. } | ReplyError::BufferFull { .. }
        )
    }
}

/// Reads the reply to `request` from `bytes`, everything received since the request was
/// sent. `None`: the reply is incomplete so far (a prefix of a valid reply); read more.
///
/// Replies carry no terminator, so completeness comes from the shape the request expects:
/// the header `"<code> <ok> "`, then for a success the expected number of fields. The
/// server sends each reply in one `SocketSend` of at most 80 bytes (one TCP segment), so
/// in practice the first read holds all of it.
pub fn parse_reply(request: &Request, bytes: &[u8]) -> Option<Result<Reply, ReplyError>> {
    let code = request.code();
    let raw = || RawBytes(bytes.to_vec());
    let malformed = |reason| {
        Some(Err(ReplyError::Malformed {
            code,
            reason,
            raw: raw(),
        }))
    };
    if bytes.len() > MAX_MESSAGE_LEN {
        return malformed("longer than 80 bytes");
    }
    if !bytes.iter().all(|b| (0x20..0x7f).contains(b)) {
        return malformed("not printable ASCII");
    }
    // Checked ASCII above.
    let text = std::str::from_utf8(bytes).unwrap_or_default();

    let Some((code_text, rest)) = text.split_once(' ') else {
        return if text.bytes().all(|b| b.is_ascii_digit()) {
            None
        } else {
            malformed("instruction code is not a number")
        };
    };
    if code_text.is_empty() || !code_text.bytes().all(|b| b.is_ascii_digit()) {
        return malformed("instruction code is not a number");
    }
    if code_text.parse::<u32>().ok() != Some(u32::from(code)) {
        return Some(Err(ReplyError::UnexpectedCode {
            expected: code,
            raw: raw(),
        }));
    }
    let Some((ok_text, extra)) = rest.split_once(' ') else {
        return if rest.is_empty() || rest == "0" || rest == "1" {
            None
        } else {
            malformed("status is neither 0 nor 1")
        };
    };
    match ok_text {
        "1" => {}
        "0" => return Some(Err(ReplyError::Refused { code, raw: raw() })),
        _ => return malformed("status is neither 0 nor 1"),
    }

    match request {
        Request::Ping
        | Request::SetTool(_)
        | Request::SetWorkObject(_)
        | Request::SetSpeed(_)
        | Request::SetZone(_)
        | Request::CancelMotion
        | Request::Close => {
            if extra.is_empty() {
                Some(Ok(Reply::Done))
            } else {
                malformed("text after an acknowledgement")
            }
        }
        Request::ForceGroupOutput { .. }
        | Request::ForceAnalogOutput { .. }
        | Request::ForceDigitalOutput { .. }
        | Request::Queue(_) => match extra {
            "BUFFER_OK" => Some(Ok(Reply::Done)),
            "BUFFER_FULL" => Some(Err(ReplyError::BufferFull { code, raw: raw() })),
            e if "BUFFER_OK".starts_with(e) || "BUFFER_FULL".starts_with(e) => None,
            _ => malformed("neither BUFFER_OK nor BUFFER_FULL"),
        },
        Request::GetJoints => match numbers::<6>(extra) {
            Fields::Incomplete => None,
            Fields::Bad(reason) => malformed(reason),
            Fields::Done(j) => Some(Ok(Reply::Joints(JointsDeg(j)))),
        },
        Request::GetCartesian => match numbers::<7>(extra) {
            Fields::Incomplete => None,
            Fields::Bad(reason) => malformed(reason),
            Fields::Done(v) => match pose_from_rapid(&v) {
                Some(pose) => Some(Ok(Reply::Cartesian(pose))),
                None => malformed("orientation is not a unit quaternion"),
            },
        },
    }
}

enum Fields<const N: usize> {
    Incomplete,
    Bad(&'static str),
    Done([f64; N]),
}

/// `N` numbers separated by single spaces, the last one unterminated.
fn numbers<const N: usize>(text: &str) -> Fields<N> {
    let tokens: Vec<&str> = text.split(' ').collect();
    // Every token but the last is followed by a space, so it is complete.
    let (last, complete) = tokens.split_last().unwrap_or((&"", &[]));
    if complete.len() >= N {
        return Fields::Bad("more fields than expected");
    }
    let mut values = [0.0; N];
    for (slot, token) in values.iter_mut().zip(complete) {
        match parse_num(token) {
            Some(v) => *slot = v,
            None => return Fields::Bad("a field is not a number"),
        }
    }
    match parse_num(last) {
        Some(v) if complete.len() == N - 1 => {
            values[N - 1] = v;
            Fields::Done(values)
        }
        _ if last.is_empty() || is_number_prefix(last) => Fields::Incomplete,
        _ => Fields::Bad("a field is not a number"),
    }
}

/// Whether more characters could still make `text` a number.
fn is_number_prefix(text: &str) -> bool {
    // Every proper prefix of a literal (`-`, `12.`, `.`, `1.5e-`) becomes one with a digit.
    parse_num(text).is_some() || parse_num(&format!("{text}0")).is_some()
}

/// RAPID `pose` fields `x y z q1 q2 q3 q4` (q1 the scalar part) to an isometry; `None`
/// when the quaternion is not unit within the 3-decimal print resolution.
pub(crate) fn pose_from_rapid(v: &[f64; 7]) -> Option<Isometry3<f64>> {
    let q = Quaternion::new(v[3], v[4], v[5], v[6]);
    if (q.norm() - 1.0).abs() > 0.01 {
        return None;
    }
    Some(Isometry3::from_parts(
        Translation3::new(v[0], v[1], v[2]),
        UnitQuaternion::from_quaternion(q),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn enc(r: &Request) -> String {
        String::from_utf8(r.encode().unwrap()).unwrap()
    }

    #[test]
    fn requests_encode_as_the_modules_parse_them() {
        assert_eq!(enc(&Request::Ping), "0 #");
        assert_eq!(enc(&Request::GetCartesian), "3 #");
        assert_eq!(enc(&Request::GetJoints), "4 #");
        assert_eq!(enc(&Request::CancelMotion), "100 #");
        assert_eq!(enc(&Request::Close), "99 #");
        assert_eq!(
            enc(&Request::ForceAnalogOutput {
                index: 0,
                value: 0.0
            }),
            "86 0 0 #"
        );
        assert_eq!(
            enc(&Request::ForceAnalogOutput {
                index: 1,
                value: 1.58
            }),
            "86 1 1.58 #"
        );
        assert_eq!(
            enc(&Request::ForceDigitalOutput {
                index: 14,
                on: false
            }),
            "87 14 0 #"
        );
        assert_eq!(
            enc(&Request::ForceDigitalOutput {
                index: 14,
                on: true
            }),
            "87 14 1 #"
        );
        let speed = Speed {
            tcp_mm_s: 25.0,
            orientation_deg_s: 50.0,
            linear_external_mm_s: 50.0,
            rotational_external_deg_s: 100.0,
        };
        assert_eq!(enc(&Request::SetSpeed(speed)), "8 25 50 50 100 #");
        // COMMON.sys's tool: [[215.7,-22.4,473.8],[0.5,0,-0.86603,0]].
        let q = UnitQuaternion::from_quaternion(Quaternion::new(0.5, 0.0, -0.86603, 0.0));
        let tool = Isometry3::from_parts(Translation3::new(215.7, -22.4, 473.8), q);
        assert_eq!(
            enc(&Request::SetTool(tool)),
            "6 215.7 -22.4 473.8 0.499998 0 -0.866027 0 #"
        );
    }

    #[test]
    fn bad_requests_are_refused_before_sending() {
        let nan = Request::ForceAnalogOutput {
            index: 0,
            value: f64::NAN,
        };
        assert!(matches!(
            nan.encode(),
            Err(EncodeError::NonFinite {
                code: 86,
                field: "value"
            })
        ));
        let far = Isometry3::from_parts(
            Translation3::new(-1.0e15, -1.0e15, -1.0e15),
            UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3),
        );
        assert!(matches!(
            Request::SetTool(far).encode(),
            Err(EncodeError::TooLong { code: 6, .. })
        ));
    }

    #[test]
    fn worst_case_pose_fits_80_characters() {
        let q = UnitQuaternion::from_quaternion(Quaternion::new(-0.123456, -0.654321, -0.5, -0.55));
        let pose = Isometry3::from_parts(Translation3::new(-9999.999, -9999.999, -9999.999), q);
        assert!(Request::SetWorkObject(pose).encode().unwrap().len() <= MAX_MESSAGE_LEN);
    }

    #[test]
    fn replies_parse() {
        assert_eq!(parse_reply(&Request::Ping, b"0 1 "), Some(Ok(Reply::Done)));
        assert_eq!(
            parse_reply(&Request::CancelMotion, b"100 1 "),
            Some(Ok(Reply::Done))
        );
        let ao = Request::ForceAnalogOutput {
            index: 0,
            value: 0.0,
        };
        assert_eq!(parse_reply(&ao, b"86 1 BUFFER_OK"), Some(Ok(Reply::Done)));
        let joints = parse_reply(&Request::GetJoints, b"4 1 0 12.5 -3.25 0 90 -180.00001");
        assert_eq!(
            joints,
            Some(Ok(Reply::Joints(JointsDeg([
                0.0, 12.5, -3.25, 0.0, 90.0, -180.00001
            ]))))
        );
        let Some(Ok(Reply::Cartesian(pose))) = parse_reply(
            &Request::GetCartesian,
            b"3 1 1655 -87 932.5 0 0.707 0 0.707",
        ) else {
            panic!("cartesian reply did not parse");
        };
        assert!((pose.translation.vector - Vector3::new(1655.0, -87.0, 932.5)).norm() < 1e-12);
        assert!((pose.rotation.quaternion().i - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-3);
    }

    #[test]
    fn refusals_and_buffer_full_are_typed() {
        let ao = Request::ForceAnalogOutput {
            index: 7,
            value: 0.0,
        };
        assert!(matches!(
            parse_reply(&ao, b"86 0 BUFFER_OK"),
            Some(Err(ReplyError::Refused { code: 86, .. }))
        ));
        assert!(matches!(
            parse_reply(&ao, b"86 1 BUFFER_FULL"),
            Some(Err(ReplyError::BufferFull { code: 86, .. }))
        ));
        assert!(matches!(
            parse_reply(&Request::GetJoints, b"4 0 "),
            Some(Err(ReplyError::Refused { code: 4, .. }))
        ));
        assert!(matches!(
            parse_reply(&Request::GetJoints, b"0 0 "),
            Some(Err(ReplyError::UnexpectedCode { expected: 4, .. }))
        ));
    }

    #[test]
    fn garbage_is_malformed_with_the_bytes() {
        for garbage in [
            &b"\xff\x00garbage"[..],
            b"hello world",
            b"0 2 ",
            b"0 1 extra",
            b"4 1 1 2 3 4 5 6 7",
            b"4 1 1 2 x 4 5 6",
            b"4 1 1  2 3 4 5",
            b"3 1 0 0 0 2 0 0 0",
            b"86 1 BUFFER_NOPE",
        ] {
            let request = match garbage.first() {
                Some(b'4') => Request::GetJoints,
                Some(b'3') => Request::GetCartesian,
                Some(b'8') => Request::ForceAnalogOutput {
                    index: 0,
                    value: 0.0,
                },
                _ => Request::Ping,
            };
            match parse_reply(&request, garbage) {
                Some(Err(ReplyError::Malformed { raw, .. })) => assert_eq!(raw.0, garbage),
                other => panic!("{:?}: {other:?}", RawBytes(garbage.to_vec())),
            }
        }
        let long = vec![b'1'; 81];
        assert!(matches!(
            parse_reply(&Request::Ping, &long),
            Some(Err(ReplyError::Malformed { .. }))
        ));
    }

    /// Every strict prefix of a valid reply is incomplete, never an error or a success.
    #[test]
    fn every_prefix_of_a_reply_is_incomplete() {
        let cases: [(Request, &[u8]); 4] = [
            (Request::Ping, b"0 1 "),
            (
                Request::GetJoints,
                b"4 1 -0.5 12.25 -3.25 1e1 90 -180.00001",
            ),
            (Request::GetCartesian, b"3 1 1655 -87 932.5 0 0.707 0 0.707"),
            (
                Request::ForceDigitalOutput {
                    index: 1,
                    on: false,
                },
                b"87 1 BUFFER_FULL",
            ),
        ];
        for (request, full) in cases {
            for cut in 0..full.len() {
                // Shape-based completion cannot tell a cut inside the last number.
                let last_field = full.iter().rposition(|&b| b == b' ').unwrap_or(0);
                if cut > last_field + 1
                    && matches!(request, Request::GetJoints | Request::GetCartesian)
                {
                    continue;
                }
                assert_eq!(
                    parse_reply(&request, &full[..cut]),
                    None,
                    "{:?} cut at {cut}",
                    RawBytes(full[..cut].to_vec())
                );
            }
            assert!(parse_reply(&request, full).is_some());
        }
    }
}
