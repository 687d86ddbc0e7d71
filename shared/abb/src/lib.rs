//! layerguard-abb: the socket protocol of the RAPID servers inside the ABB IRC5 — the
//! paper's "robot command" and "robot state" sockets — client and server side.
//!
//! The protocol is the one of the OpenLMD driver (`openlmd/aimen`, `aimen_driver/rapid/`
//! at commit 50e5cee: `SERVER_command.mod`, `SERVER_motion.mod`, `LOGGER_raw.mod`,
//! `COMMON.sys`), which grew out of `robotics/open_abb` (commit 2116308: `RAPID/SERVER.mod`,
//! `RAPID/LOGGER.mod`, `abb_node/packages/abb_communications/abb.py`). A user who loads
//! those modules on an IRC5 can point a client of this crate at it. Everything below is
//! what those files do; each fact names its file (`aimen:` is `openlmd/aimen
//! aimen_driver/`, `open_abb:` is `robotics/open_abb`).
//!
//! # Layout
//!
//! - [`rapid`]: RAPID number text (`StrToVal`, `NumToStr`).
//! - [`command`]: client side of the command socket: [`Request`], [`Request::encode`],
//!   [`parse_reply`], [`Reply`], [`ReplyError`].
//! - [`logger`]: the logger socket: [`LoggerFrame`], the streaming [`LoggerDecoder`], and
//!   the frame encoders.
//! - [`server`]: server side of the command socket: `ParseMsg` ([`MessageParser`]), the
//!   instruction table ([`Command`]), reply encoders. Used by the emulator.
//! - [`job`]: print job files (command lines or a CSV of poses) as [`Request`]s.
//! - [`client`]: tokio clients: [`CommandClient`], [`LoggerClient`],
//!   [`ReconnectingLogger`].
//!
//! Everything but [`client`] is sans-IO: pure functions over bytes.
//!
//! # The two servers
//!
//! | socket | module | port | traffic |
//! |---|---|---|---|
//! | command ("robot command") | `SERVER_command.mod` (open_abb: `SERVER.mod`) | 5000: `serverPort` in aimen `COMMON.sys` | request, reply |
//! | logger ("robot state") | `LOGGER_raw.mod` | 5001: `loggerPort` in aimen `LOGGER_raw.mod` | frames from the server every 20 ms |
//! | logger, open_abb form | open_abb `LOGGER.mod` | 5001 | text frames every 10 ms (real) / 100 ms (virtual controller) |
//!
//! Each server binds to the controller's address `ipController` (aimen `COMMON.sys`:
//! `192.168.30.4`; open_abb `SERVER.mod`: `127.0.0.1` for a virtual controller,
//! `192.168.125.1`, the IRC5 service port, commented out).
//!
//! ## Connections (both servers, `ServerCreateAndConnect` and `Reconnect`)
//!
//! - A server serves one client. It does `SocketCreate`, `SocketBind`, `SocketListen`,
//!   `SocketAccept`, then `WaitTime 0.5` before it reads or sends anything: the first
//!   reply comes at least 0.5 s after connecting. The logger task also waits 1 s at start
//!   (`WaitTime 1` in aimen `LOGGER_raw.mod`).
//! - A second client's TCP connect succeeds (the listening socket stays open), but it is
//!   never read from or written to. When the first client goes, the server closes both
//!   sockets (which resets the waiting connection) and listens anew: the second client
//!   must reconnect.
//! - When the command client goes away (`ERR_SOCK_CLOSED`) or any other run-time error
//!   hits the command loop, aimen's handler runs `FullReset` (below) before listening
//!   again. Losing the command connection therefore cancels motion and switches the
//!   laser trigger outputs off, but not the analog outputs nor `TdoLaserOn`.
//!
//! # Command socket
//!
//! ## Request: `"<code> <p1> … <pn> #"`
//!
//! ASCII. The instruction code, then each parameter, every field followed by exactly one
//! space, then `#` (aimen `SERVER_command.mod` `ParseMsg`):
//!
//! - The message ends at the first `#`; a message without one is corrupt.
//! - The code is the text before the first space; then each field is the text up to the
//!   next space, as long as that space comes before the `#`. So `8 20 10#` carries one
//!   parameter (`20`), and two spaces in a row make an empty field.
//! - Fields are read with `StrToVal` into a RAPID `num` (a 32-bit float): an optional
//!   sign, digits, optional decimals and exponent. `+0100.0` is fine (that is how
//!   `abb.py`'s `format_pose` writes them: `"+08.1f"` for mm, `"+08.5f"` for quaternions).
//! - At most 10 parameters (`params{10}`); an 11th is an out-of-bounds run-time error:
//!   the server resets (`FullReset`), drops the client and answers nothing.
//! - Quirks: a corrupt message (no `#`, or a code that is not a number) leaves the
//!   previous message's code in place and is answered `"<previous code> 0 "`; a
//!   parameter that is not a number is still counted, and its slot keeps the previous
//!   value.
//! - The server reads a message with one `SocketReceive \Str`: whatever one receive
//!   returns, at most 80 characters (a RAPID string). Send each request in one write of at
//!   most 80 bytes, and wait for its reply before the next: two requests in one receive
//!   make one message (the second is lost), a request split over two receives is corrupt.
//!
//! ## Reply: `"<code> <ok> <extra>"`
//!
//! `NumToStr(instructionCode,0) + " " + NumToStr(ok,0) + " " + addString`, sent with one
//! `SocketSend \Str` (one TCP segment), no terminator, at most 80 characters:
//!
//! - `<code>` is the code as a number: a request `04 #` is answered `4 …`.
//! - `<ok>` is `1` (`SERVER_OK`) or `0` (`SERVER_BAD_MSG`: wrong parameter count,
//!   unknown code (`DEFAULT`), illegal output index).
//! - The space after `<ok>` is always there, so an empty `addString` leaves a trailing
//!   space: `"0 1 "`.
//!
//! Without a terminator, a reply is complete when it has the shape its request expects
//! ([`parse_reply`]); since the server sends each reply in one segment, the first read
//! normally holds it all.
//!
//! ## Requests used
//!
//! | request | bytes sent | reply | notes |
//! |---|---|---|---|
//! | ping (0) | `0 #` | `0 1 ` | |
//! | get cartesian (3) | `3 #` | `3 1 1655 -87 932.5 0 0.707 0 0.707` | `CRobT(\Tool:=currentTool \WObj:=currentWobj)`: x y z (mm, `NumToStr(…,2)`), q1 q2 q3 q4 (`NumToStr(…,3)`) |
//! | get joints (4) | `4 #` | `4 1 0 12.5 -3.25 0 90 -180` | `CJointT().robax`, degrees, `NumToStr(…,5)` (open_abb: 2 decimals) |
//! | set tool (6) | `6 215.7 -22.4 473.8 0.5 0 -0.86603 0 #` | `6 1 ` | `currentTool.tframe` = x y z q1 q2 q3 q4, relative to the flange (`tool0`), mm |
//! | set work object (7) | `7 1655 -87 932 1 0 0 0 #` | `7 1 ` | `currentWobj.oframe`; `uframe` keeps its value (identity in aimen `COMMON.sys`) |
//! | set speed (8) | `8 25 50 50 100 #` | `8 1 ` | `v_tcp` mm/s, `v_ori` °/s, `v_leax` mm/s, `v_reax` °/s; two parameters set only the first two; applies to moves queued later |
//! | force group output (85) | `85 1 0 #` | `85 1 BUFFER_OK` | `SetGO` now, on the group at `CASE params{1}` (1: `GO_FL_PotenciaLaser1`, the laser power) |
//! | force analog output (86) | `86 0 0 #` | `86 1 BUFFER_OK` | `SetAO` now, on the signal at `CASE params{1}` (0: `AoGTV_ExternDisk`) |
//! | force digital output (87) | `87 14 0 #` | `87 1 BUFFER_OK` | `SetDO` now, value `params{2} <> 0` |
//! | set zone (9) | `9 0 1 1 1 #` | `9 1 ` | `fine pzone_tcp pzone_ori zone_ori`; `fine` = 1 is a fine point |
//! | MoveL (1) | `1 x y z q1 q2 q3 q4 #` | `1 1 BUFFER_OK` | queued ([`Instruction`]), below |
//! | MoveJ (10) | `10 x y z q1 q2 q3 q4 #` | `10 1 BUFFER_OK` | queued |
//! | TriggL (11) | `11 x y z q1 q2 q3 q4 on #` | `11 1 BUFFER_OK` | queued; the beam on (`on` ≥ 1) or off at the move's start |
//! | external axis (12) | `12 axis position speed #` | `12 1 BUFFER_OK` | queued; axis 1 `eax_b`, 2 `eax_c`, degrees, `v_reax` |
//! | wait input (93) | `93 index 0|1 #` | `93 1 BUFFER_OK` | queued `WaitDI` on `Di_FL_EstadBy`, `Di_FL_ErrorLaserApagado`, `TdiExtActiv`, `TdiLaserOn`, `TdiLaserAsig`, `TdiLaserReady`; bad index `93 0 BUFFER_OK` |
//! | wait time (94) | `94 seconds #` | `94 1 BUFFER_OK` | queued `WaitTime` |
//! | queued outputs (95, 96, 97) | `95 1 0 #` | `95 1 BUFFER_OK` | the 85/86/87 tables, set when the motion task reaches them (95 index 0 clamped to 31); bad index `95 0 BUFFER_OK` |
//! | cancel motion (100) | `100 #` | `100 1 ` | see below |
//! | close (99) | `99 #` | none; the server closes the socket | `FullReset`, close, listen again |
//!
//! ## The motion ring
//!
//! Codes 1, 10, 11, 12, 93, 94, 95, 96 and 97 do not run when received: the command task
//! stores them, with the speed set at that moment, in the ring the motion task
//! (`SERVER_motion.mod`) runs in order, one after the other. The ring has slots 1 to 49
//! (`n_cartesian_command` the next to fill, `n_cartesian_motion` the one running) and is
//! full at 48 instructions, the running one included. When it is full every queued code
//! answers `"<code> 1 BUFFER_FULL"` and is NOT queued: a planner streaming a job sends it
//! again later (`layerguard job send`, [`job`]). The forced outputs 85, 86 and 87 check the
//! ring first too, so **while a streamed job keeps the ring full, `85 1 0` is refused**:
//! a pause must empty the ring (100) and force the output again. robot-io does.
//!
//! Quaternions are RAPID's `orient`: `q1` is the scalar part, then `q2 q3 q4` the vector
//! part (w, x, y, z). Lengths are mm, angles degrees.
//!
//! Replies of 85, 86 and 87: the module first checks that the motion ring (above) is not
//! full, then the index:
//!
//! | reply | meaning |
//! |---|---|
//! | `86 1 BUFFER_OK` | done |
//! | `86 1 BUFFER_FULL` | NOT done: motion buffer full ([`ReplyError::BufferFull`]) |
//! | `86 0 BUFFER_OK` | illegal output index, nothing set ([`ReplyError::Refused`]) |
//! | `86 0 ` | wrong parameter count ([`ReplyError::Refused`]) |
//!
//! The output tables are site-specific ("fill in the AO you want this to switch", aimen
//! `abb.py`). In aimen's `SERVER_command.mod`, code 86 has `0 AoGTV_ExternDisk`, `1
//! AoGTV_ExternMassflow`; code 87 has nineteen entries, among them `14 TdoLaserOn` and `18
//! TdoPStartStat`; code 85 has `0 GO_FL_Programa`, `1 GO_FL_PotenciaLaser1` (the laser
//! power, a 16-bit group), `2 GoTPSJobL`, `3 TGOPROGRAM_No` ([`io`]). A cell whose power is
//! an analog signal (like the paper's) has it in the 86 table instead: which output and
//! index is configuration (robot-io's IO map), not protocol.
//!
//! Cancel motion (100): the command task empties the motion buffer
//! (`n_cartesian_command := n_cartesian_motion`) and raises `cancel_motion`; the motion
//! task's trap (aimen `SERVER_motion.mod`, `new_cancel_motion_handler`) sets
//! `Do_FL_RayoLaserEnc`, `TdoPStartStat`, `doGTV_StartExtern`, `doGTV_Stop` and
//! `doTPSWireF` to 0, stops the robot where it is (`StopMove`, `StartMove`) and restarts
//! the motion task (`ExitCycle`). It does not touch the group and analog outputs or
//! `TdoLaserOn`: to take the laser down, also send `85 1 0 #` (the power) and `87 14 0 #`
//! (laser on) on a stock controller.
//!
//! `FullReset` (aimen `SERVER_command.mod`) cancels motion the same way and sets
//! `Do_FL_RayoLaserEnc`, `TdoPStartStat`, `DoWeldGas`, `DoRootGas`, `DoCossJet`,
//! `doTPSWireF`, `doTPSWeld` to 0 and `doGTV_Stop` to 1.
//!
//! Other codes of the module (moves 1, 10, 11, 12; waits 93, 94; group outputs 85, 95;
//! buffered outputs 96, 97; zone 9; info 98; resets 101–103; configuration 110, 111) are
//! outside this client.
//!
//! ```
//! use layerguard_abb::{Reply, Request, parse_reply};
//! let request = Request::ForceDigitalOutput { index: 14, on: false };
//! assert_eq!(request.encode().unwrap(), b"87 14 0 #");
//! assert_eq!(parse_reply(&request, b"87 1 BUFFER_OK"), Some(Ok(Reply::Done)));
//! assert_eq!(parse_reply(&request, b"87 1 BUFFER_"), None); // not all there yet
//! assert!(parse_reply(&request, b"87 0 BUFFER_OK").unwrap().is_err()); // refused
//! ```
//!
//! # Logger socket (`LOGGER_raw.mod`)
//!
//! Once a client is connected, every `loggerWaitTime` = 0.02 s (`WaitTime` after each
//! send, so a little over 20 ms per frame, ≈ 50 Hz) the task sends `CJointT()` in one
//! `SocketSend \RawData`:
//!
//! ```text
//! offset  size  value
//! 0       4     L: payload length, u32 little-endian (PackRawBytes \IntX := UDINT): 24 or 32
//! 4       4·6   rax_1 … rax_6: robot joints, degrees, f32 little-endian (PackRawBytes \Float4)
//! 28      4·2   eax_b, eax_c: the positioner's two axes, degrees, f32 LE — only when L = 32
//! ```
//!
//! `PackRawBytes` packs little-endian unless given `\Network`, which the module does not
//! use; aimen `abb.py` `read_raw_logger` reads it back with `unpack('i')` and
//! `unpack('ffffff')` / `unpack('ffffffff')` (native order, little-endian on a PC). The
//! positioner axes are there when `IsMechUnitActive(STN1)`. The frame carries no time:
//! stamp it on arrival. Example, joints (0, 10, 20, 0, 90, 0)° and positioner (−30, 45)°:
//!
//! ```
//! use layerguard_abb::{JointsDeg, logger::encode_raw_frame};
//! let frame = encode_raw_frame(&JointsDeg([0.0, 10.0, 20.0, 0.0, 90.0, 0.0]), Some([-30.0, 45.0]));
//! assert_eq!(frame, [
//!     0x20, 0x00, 0x00, 0x00, // L = 32
//!     0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x20, 0x41, 0x00, 0x00, 0xa0, 0x41, // 0, 10, 20
//!     0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xb4, 0x42, 0x00, 0x00, 0x00, 0x00, // 0, 90, 0
//!     0x00, 0x00, 0xf0, 0xc1, 0x00, 0x00, 0x34, 0x42, // -30, 45
//! ]);
//! ```
//!
//! Quirk: the payload buffer is not cleared between frames, so once `STN1` was active the
//! frames stay 32 bytes, with the last positioner values, after it is deactivated.
//!
//! The decoder resynchronises on garbage: a frame starts where the length reads 24 or 32
//! and every value is 0 or between [`logger::MIN_PLAUSIBLE_DEG`] and
//! [`logger::MAX_PLAUSIBLE_DEG`] in magnitude (NaN, infinities, subnormals and the tiny
//! values misaligned length bytes decode to are not angles); other bytes are skipped one
//! at a time, reported and counted.
//!
//! # Logger socket, open_abb form (`LOGGER.mod`)
//!
//! Text frames, alternating, each followed by `WaitTime loggerWaitTime` (0.01 s
//! recommended for a real controller, 0.1 s for a virtual one), no terminator:
//!
//! ```text
//! # 0 2024-03-05 10:15:00 12.34 1200.5 -30.2 850 0.707 0 0.707 0
//! # 1 2024-03-05 10:15:00 12.44 0 10.25 -20.5 0 45 180
//! ```
//!
//! `# 0`: `CRobT` of the current tool in the current work object, x y z with 1 decimal, q1
//! … q4 with 3; `# 1`: `CJointT` joints with 2 decimals. The date and time are `CDate()`
//! and `CTime()` taken once when the logger task starts; the third number is
//! `ClkRead(timer)`, seconds since then, 2 decimals. A frame ends where the next `#`
//! begins, so the decoder hands a frame out when the next one starts.
//!
//! # Not in the protocol
//!
//! The emulator's sim link (a pose stream for the profiler emulator) is not part of the
//! controller; it is documented in `layerguard-sim-robot`.

pub mod client;
pub mod command;
pub mod io;
pub mod job;
pub mod logger;
pub mod rapid;
pub mod server;

pub use client::{
    Backoff, ClientError, ClientOptions, CommandClient, LoggerClient, LoggerEvent, LoggerItem,
    ReconnectingLogger, StampedFrame, wall_clock_ns,
};
pub use command::{
    EncodeError, Instruction, JointsDeg, RawBytes, Reply, ReplyError, Request, Speed, Zone,
    parse_reply,
};
pub use job::{Job, JobError, parse_job};
pub use logger::{Decoded, DecoderStats, LoggerDecoder, LoggerFormat, LoggerFrame};
pub use server::{Command, MessageParser, Parsed, Queued};
