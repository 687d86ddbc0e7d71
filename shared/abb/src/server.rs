//! Server side of the command socket, as `SERVER_command.mod` does it: the message parser
//! (`ParseMsg`, quirks included), the instruction table with its parameter-count checks,
//! and the reply encoders.
//!
//! [`MessageParser`] keeps what RAPID keeps between messages (the instruction code and
//! the parameter array are module variables), [`Command::from_message`] is the `TEST
//! instructionCode` table, and [`encode_reply`] builds `"<code> <ok> <extra>"`. The
//! emulator executes the [`Command`]s; a client never needs this module.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

use crate::command::{JointsDeg, MAX_MESSAGE_LEN, SERVER_BAD_MSG, SERVER_OK};
use crate::rapid::{num_to_str, parse_num};

/// The size of RAPID's `VAR num params{10}`.
pub const MAX_PARAMS: usize = 10;

/// What `ParseMsg` leaves in the module variables after one received string.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Message {
    /// `instructionCode`: the code read, or the previous message's code when this one's
    /// could not be read.
    pub code: f32,
    /// `nParams`: how many parameter fields were counted, `None` for a corrupt message
    /// (no `#`, or a code that is not a number: RAPID's `nParams := -1`).
    pub n_params: Option<usize>,
    /// `params{1..10}`: a field that is not a number is counted but leaves the slot with
    /// its previous value, as `StrToVal` does.
    pub params: [f32; MAX_PARAMS],
}

/// The outcome of parsing one received string.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Parsed {
    /// A message to execute.
    Message(Message),
    /// An 11th parameter: `params{11}` is out of bounds, a RAPID run-time error. The
    /// module's error handler then resets the outputs and drops the client
    /// (`FullReset; Reconnect`), without a reply.
    TooManyParams,
}

/// RAPID's `ParseMsg` with the module state it reads and writes.
#[derive(Debug, Clone, Default)]
pub struct MessageParser {
    code: f32,
    params: [f32; MAX_PARAMS],
}

impl MessageParser {
    /// A parser in the state of a freshly started task (`VAR num` starts at 0).
    pub fn new() -> Self {
        Self::default()
    }

    /// Parses one received string (at most 80 bytes: one `SocketReceive \Str`; longer
    /// input is cut there, as the controller would leave the rest for the next receive).
    ///
    /// The algorithm is `ParseMsg`'s: `length` is the position of the first `#`; the code
    /// is the text up to the first space; then each field is the text up to the next
    /// space, for as long as that space lies before the `#`.
    pub fn parse(&mut self, received: &[u8]) -> Parsed {
        // RAPID strings are 8-bit characters; positions below are byte offsets.
        let msg = &received[..received.len().min(MAX_MESSAGE_LEN)];
        let corrupt = |code| {
            Parsed::Message(Message {
                code,
                n_params: None,
                params: self.params,
            })
        };
        let Some(hash) = msg.iter().position(|&b| b == b'#') else {
            return corrupt(self.code);
        };
        // StrMatch returns StrLen + 1 when there is no space: the code is then everything.
        let first_space = msg.iter().position(|&b| b == b' ').unwrap_or(msg.len());
        let Some(code) = str_to_num(&msg[..first_space]) else {
            return corrupt(self.code);
        };
        self.code = code;
        let mut n = 0;
        let mut ind = first_space + 1;
        // A field counts only when its closing space comes before the '#'.
        while let Some(space) = msg
            .get(ind..)
            .and_then(|rest| rest.iter().position(|&b| b == b' '))
            .map(|i| ind + i)
            .filter(|&space| space < hash)
        {
            if n == MAX_PARAMS {
                return Parsed::TooManyParams;
            }
            if let Some(v) = str_to_num(&msg[ind..space]) {
                self.params[n] = v;
            }
            n += 1;
            ind = space + 1;
        }
        Parsed::Message(Message {
            code,
            n_params: Some(n),
            params: self.params,
        })
    }
}

/// `StrToVal` into a `num`: a field with any byte outside ASCII is not a number.
fn str_to_num(field: &[u8]) -> Option<f32> {
    parse_num(std::str::from_utf8(field).ok()?).map(|v| v as f32)
}

/// A RAPID `pose` as sent in a request: `x y z q1 q2 q3 q4`, stored by the module as is
/// (nothing checks that the quaternion is unit).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RapidPose {
    /// `trans`, mm.
    pub trans: [f32; 3],
    /// `rot`, `q1` the scalar part.
    pub rot: [f32; 4],
}

impl RapidPose {
    /// The pose, normalising the quaternion; `None` for a zero quaternion, which a
    /// controller would refuse only when it next uses the frame.
    pub fn to_isometry(&self) -> Option<Isometry3<f64>> {
        let [q1, q2, q3, q4] = self.rot.map(f64::from);
        let q = UnitQuaternion::try_new(Quaternion::new(q1, q2, q3, q4), 1e-9)?;
        let [x, y, z] = self.trans.map(f64::from);
        Some(Isometry3::from_parts(Translation3::new(x, y, z), q))
    }
}

/// One entry of the `TEST instructionCode` table of `SERVER_command.mod`, with its
/// parameter-count check done.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// 0, no parameters.
    Ping,
    /// 3, no parameters.
    GetCartesian,
    /// 4, no parameters.
    GetJoints,
    /// 6, seven parameters: `currentTool.tframe`.
    SetTool(RapidPose),
    /// 7, seven parameters: `currentWobj.oframe`.
    SetWorkObject(RapidPose),
    /// 8, four parameters (`v_tcp v_ori v_leax v_reax`) or two (`v_tcp v_ori`).
    SetSpeed {
        /// mm/s.
        tcp: f32,
        /// deg/s.
        ori: f32,
        /// mm/s and deg/s, when four parameters came.
        external: Option<(f32, f32)>,
    },
    /// 9, four parameters: `fine pzone_tcp pzone_ori zone_ori`.
    SetZone {
        /// `params{1} = 1`: a fine point (the zone sizes are then 0).
        fine: bool,
        /// mm.
        pzone_tcp: f32,
        /// mm.
        pzone_ori: f32,
        /// degrees.
        zone_ori: f32,
    },
    /// 85, two parameters: the group output's table index and value (`SetGO` of the value
    /// as sent). The module checks the motion buffer first, then the index.
    ForceGroupOutput {
        /// `params{1}`.
        index: f32,
        /// `params{2}`.
        value: f32,
    },
    /// 86, two parameters: the output's table index and value. The module checks the
    /// motion buffer first, then the index (`DEFAULT` is an illegal output code).
    ForceAnalogOutput {
        /// `params{1}`.
        index: f32,
        /// `params{2}`.
        value: f32,
    },
    /// 87, two parameters: the output's table index and `params{2} <> 0`.
    ForceDigitalOutput {
        /// `params{1}`.
        index: f32,
        /// `params{2} <> 0`.
        on: bool,
    },
    /// 98, no parameters: serial number, RobotWare version and robot type.
    RobotInfo,
    /// 99, no parameters: reset, close, listen again; no reply.
    Close,
    /// 100, no parameters.
    CancelMotion,
    /// 101, no parameters: reset the laser outputs.
    ResetLaser,
    /// 102, no parameters: reset the powder feeder outputs.
    ResetPowder,
    /// 103, no parameters: reset the wire feeder outputs.
    ResetWire,
    /// 110, one parameter: laser type (0 Rofin, 1 Trumpf).
    ConfigureLaser(f32),
    /// 111, one parameter: feeder type (0 powder, 1 wire).
    ConfigureFeeder(f32),
    /// 1, 10, 11, 12, 93, 94, 95, 96, 97 with their parameter counts right: an instruction
    /// for the motion ring (the index checks are the server's).
    Queue(Queued),
    /// A known code with the wrong parameter count, a corrupt message, or an unknown code
    /// (`DEFAULT`): answered `"<code> 0 "`.
    Bad,
}

/// An instruction for the motion ring, as received (`params{…}`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Queued {
    /// 1: `MoveL`.
    MoveL(RapidPose),
    /// 10: `MoveJ`.
    MoveJ(RapidPose),
    /// 11: `TriggL`, laser on when `params{8}` ≥ 1 (type 111), else off (110).
    TriggL {
        /// The target.
        target: RapidPose,
        /// `params{8} >= 1`.
        on: bool,
    },
    /// 12: external axis `params{1}` (1 `eax_b`, 2 `eax_c`) to `params{2}` at `params{3}`.
    ExternalAxis {
        /// `params{1}`.
        axis: f32,
        /// `params{2}`, degrees.
        position: f32,
        /// `params{3}`, `v_reax`.
        speed: f32,
    },
    /// 93: wait for input `params{1}` to be `params{2} <> 0`.
    WaitInput {
        /// `params{1}`.
        index: f32,
        /// `params{2} <> 0`.
        on: bool,
    },
    /// 94: `WaitTime params{1}`.
    WaitTime(f32),
    /// 95: group output `params{1}` to `params{2}` when reached.
    GroupOutput {
        /// `params{1}`.
        index: f32,
        /// `params{2}`.
        value: f32,
    },
    /// 96: analog output `params{1}` to `params{2}` when reached.
    AnalogOutput {
        /// `params{1}`.
        index: f32,
        /// `params{2}`.
        value: f32,
    },
    /// 97: digital output `params{1}` to `params{2} <> 0` when reached.
    DigitalOutput {
        /// `params{1}`.
        index: f32,
        /// `params{2} <> 0`.
        on: bool,
    },
}

impl Command {
    /// The table entry a parsed message selects.
    pub fn from_message(m: &Message) -> Command {
        let Some(n) = m.n_params else {
            return Command::Bad;
        };
        let p = &m.params;
        let pose = || RapidPose {
            trans: [p[0], p[1], p[2]],
            rot: [p[3], p[4], p[5], p[6]],
        };
        // RAPID's TEST compares the num code for equality: 4.5 matches nothing.
        let code = if m.code.fract() == 0.0 && (0.0..=f32::from(u16::MAX)).contains(&m.code) {
            m.code as u16
        } else {
            return Command::Bad;
        };
        match (code, n) {
            (0, 0) => Command::Ping,
            (3, 0) => Command::GetCartesian,
            (4, 0) => Command::GetJoints,
            (6, 7) => Command::SetTool(pose()),
            (7, 7) => Command::SetWorkObject(pose()),
            (8, 4) => Command::SetSpeed {
                tcp: p[0],
                ori: p[1],
                external: Some((p[2], p[3])),
            },
            (8, 2) => Command::SetSpeed {
                tcp: p[0],
                ori: p[1],
                external: None,
            },
            (9, 4) => Command::SetZone {
                fine: p[0] == 1.0,
                pzone_tcp: p[1],
                pzone_ori: p[2],
                zone_ori: p[3],
            },
            (85, 2) => Command::ForceGroupOutput {
                index: p[0],
                value: p[1],
            },
            (86, 2) => Command::ForceAnalogOutput {
                index: p[0],
                value: p[1],
            },
            (87, 2) => Command::ForceDigitalOutput {
                index: p[0],
                on: p[1] != 0.0,
            },
            (98, 0) => Command::RobotInfo,
            (99, 0) => Command::Close,
            (100, 0) => Command::CancelMotion,
            (101, 0) => Command::ResetLaser,
            (102, 0) => Command::ResetPowder,
            (103, 0) => Command::ResetWire,
            (110, 1) => Command::ConfigureLaser(p[0]),
            (111, 1) => Command::ConfigureFeeder(p[0]),
            (1, 7) => Command::Queue(Queued::MoveL(pose())),
            (10, 7) => Command::Queue(Queued::MoveJ(pose())),
            (11, 8) => Command::Queue(Queued::TriggL {
                target: pose(),
                on: p[7] >= 1.0,
            }),
            (12, 3) => Command::Queue(Queued::ExternalAxis {
                axis: p[0],
                position: p[1],
                speed: p[2],
            }),
            (93, 2) => Command::Queue(Queued::WaitInput {
                index: p[0],
                on: p[1] != 0.0,
            }),
            (94, 1) => Command::Queue(Queued::WaitTime(p[0])),
            (95, 2) => Command::Queue(Queued::GroupOutput {
                index: p[0],
                value: p[1],
            }),
            (96, 2) => Command::Queue(Queued::AnalogOutput {
                index: p[0],
                value: p[1],
            }),
            (97, 2) => Command::Queue(Queued::DigitalOutput {
                index: p[0],
                on: p[1] != 0.0,
            }),
            _ => Command::Bad,
        }
    }
}

/// `NumToStr(instructionCode,0) + " " + NumToStr(ok,0) + " " + addString`, cut to the 80
/// characters a RAPID string holds.
pub fn encode_reply(code: f32, ok: bool, extra: &str) -> Vec<u8> {
    let status = if ok { SERVER_OK } else { SERVER_BAD_MSG };
    let mut reply = format!("{} {status} {extra}", num_to_str(f64::from(code), 0)).into_bytes();
    reply.truncate(MAX_MESSAGE_LEN);
    reply
}

/// `addString` of code 4: each joint with `NumToStr(…, 5)`, space separated.
pub fn joints_extra(joints: &JointsDeg) -> String {
    joints.0.map(|j| num_to_str(j, 5)).join(" ")
}

/// `addString` of code 3: position with `NumToStr(…, 2)`, quaternion `q1..q4` with
/// `NumToStr(…, 3)`.
pub fn cartesian_extra(pose: &Isometry3<f64>) -> String {
    let t = pose.translation.vector;
    let q = pose.rotation.quaternion();
    [num_to_str(t.x, 2), num_to_str(t.y, 2), num_to_str(t.z, 2)]
        .into_iter()
        .chain([q.w, q.i, q.j, q.k].map(|c| num_to_str(c, 3)))
        .collect::<Vec<_>>()
        .join(" ")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::command::{Reply, Request, parse_reply};

    fn parse(p: &mut MessageParser, text: &str) -> Message {
        match p.parse(text.as_bytes()) {
            Parsed::Message(m) => m,
            Parsed::TooManyParams => panic!("{text:?} has too many parameters"),
        }
    }

    #[test]
    fn parse_msg_reads_code_and_fields() {
        let mut p = MessageParser::new();
        let m = parse(&mut p, "86 1 1.58 #");
        assert_eq!((m.code, m.n_params), (86.0, Some(2)));
        assert_eq!(&m.params[..2], &[1.0, 1.58]);
        let m = parse(&mut p, "04 #");
        assert_eq!((m.code, m.n_params), (4.0, Some(0)));
        // Text after the # is ignored.
        let m = parse(&mut p, "0 # 1 2 3 ");
        assert_eq!((m.code, m.n_params), (0.0, Some(0)));
    }

    #[test]
    fn parse_msg_quirks() {
        let mut p = MessageParser::new();
        parse(&mut p, "8 20 10 #");
        // No '#': corrupt, and the previous code stays.
        let m = parse(&mut p, "4 ");
        assert_eq!((m.code, m.n_params), (8.0, None));
        // A code that is not a number: corrupt too.
        let m = parse(&mut p, "x4 #");
        assert_eq!((m.code, m.n_params), (8.0, None));
        // A field without a space before the '#' is not counted.
        let m = parse(&mut p, "8 30 40#");
        assert_eq!((m.code, m.n_params), (8.0, Some(1)));
        assert_eq!(&m.params[..2], &[30.0, 10.0]);
        // A field that is not a number is counted and leaves the old value.
        let m = parse(&mut p, "8 abc 50 #");
        assert_eq!(m.n_params, Some(2));
        assert_eq!(&m.params[..2], &[30.0, 50.0]);
        // A double space is an empty field, counted.
        let m = parse(&mut p, "0  #");
        assert_eq!(m.n_params, Some(1));
        assert_eq!(Command::from_message(&m), Command::Bad);
        // Bytes outside ASCII are characters like any other, never a number.
        let m = parse(&mut p, "8 \u{e9}1 2\u{ff} #");
        assert_eq!((m.code, m.n_params), (8.0, Some(2)));
        let corrupt = Message {
            code: 8.0,
            n_params: None,
            params: m.params,
        };
        assert_eq!(p.parse(b"\xff\xfe 1 #\xd7"), Parsed::Message(corrupt));
        // The 11th field is out of params{10}'s bounds.
        assert_eq!(
            p.parse(b"0 1 2 3 4 5 6 7 8 9 10 11 #"),
            Parsed::TooManyParams
        );
        let m = parse(&mut p, "0 1 2 3 4 5 6 7 8 9 10 #");
        assert_eq!(m.n_params, Some(10));
    }

    #[test]
    fn table_checks_parameter_counts() {
        let mut p = MessageParser::new();
        let mut cmd = |t: &str| Command::from_message(&parse(&mut p, t));
        assert_eq!(cmd("0 #"), Command::Ping);
        assert_eq!(cmd("0 1 #"), Command::Bad);
        assert_eq!(cmd("4 #"), Command::GetJoints);
        assert_eq!(cmd("100 #"), Command::CancelMotion);
        assert_eq!(
            cmd("87 14 0 #"),
            Command::ForceDigitalOutput {
                index: 14.0,
                on: false
            }
        );
        assert_eq!(
            cmd("87 14 2 #"),
            Command::ForceDigitalOutput {
                index: 14.0,
                on: true
            }
        );
        assert_eq!(cmd("86 0 #"), Command::Bad);
        assert_eq!(
            cmd("8 25 50 #"),
            Command::SetSpeed {
                tcp: 25.0,
                ori: 50.0,
                external: None
            }
        );
        let Command::Queue(Queued::MoveL(target)) = cmd("1 1 2 3 1 0 0 0 #") else {
            panic!("move");
        };
        assert_eq!(target.trans, [1.0, 2.0, 3.0]);
        assert_eq!(
            cmd("11 1 2 3 1 0 0 0 0.5 #"),
            Command::Queue(Queued::TriggL { target, on: false })
        );
        assert_eq!(cmd("11 1 2 3 1 0 0 0 #"), Command::Bad);
        assert_eq!(cmd("94 0.25 #"), Command::Queue(Queued::WaitTime(0.25)));
        assert_eq!(cmd("4.5 #"), Command::Bad);
        assert_eq!(cmd("42 #"), Command::Bad);
        let Command::SetTool(tool) = cmd("6 215.7 -22.4 473.8 0.5 0 -0.86603 0 #") else {
            panic!("set tool");
        };
        assert_eq!(tool.trans, [215.7, -22.4, 473.8]);
        assert!(tool.to_isometry().is_some());
        assert!(
            RapidPose {
                trans: [0.0; 3],
                rot: [0.0; 4]
            }
            .to_isometry()
            .is_none()
        );
    }

    #[test]
    fn replies_read_back_by_the_client() {
        assert_eq!(encode_reply(0.0, true, ""), b"0 1 ");
        assert_eq!(encode_reply(86.0, false, "BUFFER_OK"), b"86 0 BUFFER_OK");
        let j = JointsDeg([0.0, 12.345678, -90.0, 0.5, 45.0, -179.99999]);
        let reply = encode_reply(4.0, true, &joints_extra(&j));
        assert_eq!(reply, b"4 1 0 12.34568 -90 0.5 45 -179.99998");
        let Some(Ok(Reply::Joints(back))) = parse_reply(&Request::GetJoints, &reply) else {
            panic!("joints reply");
        };
        for (a, b) in back.0.iter().zip(j.0) {
            assert!((a - b).abs() < 1e-4);
        }
        let pose = Isometry3::from_parts(
            Translation3::new(1655.004, -87.0, 932.0),
            UnitQuaternion::from_euler_angles(3.0, 0.2, -1.0),
        );
        let reply = encode_reply(3.0, true, &cartesian_extra(&pose));
        let Some(Ok(Reply::Cartesian(back))) = parse_reply(&Request::GetCartesian, &reply) else {
            panic!("cartesian reply");
        };
        assert!((back.translation.vector - pose.translation.vector).norm() < 0.01);
        assert!(back.rotation.angle_to(&pose.rotation) < 5e-3);
    }
}
