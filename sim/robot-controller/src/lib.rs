//! layerguard-sim-robot: an emulated ABB IRC5 running the OpenLMD RAPID servers, with an
//! IRB 4400 that prints a layer along a raster path. A stand-in for the hardware, not
//! part of the product.
//!
//! It serves, on the modules' default ports and with their periods and replies (the
//! protocol is documented in `layerguard-abb`):
//!
//! - the command server (`SERVER_command.mod`, port 5000): ping, get joints, get
//!   cartesian, set tool, set work object, set speed, set zone, force analog and digital
//!   outputs, robot info, cancel motion, the three resets, the two configurations, close.
//!   `ParseMsg` is emulated with its quirks. The job instructions (1 MoveL, 10 MoveJ,
//!   11 TriggL, 12 external axis, 93 wait input, 94 wait time, 95/96/97 queued outputs) go
//!   into the 48-slot motion ring ([`ring`]) and are answered `BUFFER_OK`, or `BUFFER_FULL`
//!   when it is full — as are the forced outputs 85/86/87, which a full ring refuses too;
//! - the motion task (`SERVER_motion.mod`): it runs the ring in order, each instruction when
//!   the one before ended: moves at the speed set when they were queued (the longer of the
//!   distance over `v_tcp` and the rotation over `v_ori`; MoveJ is interpolated as MoveL),
//!   `TriggL` switching the configured laser's trigger output (code 110: 0 Rofin
//!   `Do_FL_RayoLaserEnc`, 1 Trumpf `TdoPStartStat`) at the move's start, external axes at
//!   `v_reax`, waits, and the queued outputs when reached. Targets are the TCP of the current
//!   tool in the current work object. The inputs a job can wait for are an emulated laser
//!   source's (`TdiLaserOn` follows `TdoLaserOn`, `TdiLaserReady` is 1, …). Deviations: no
//!   zones (each move ends on its target, with no corner blending and no braking), no
//!   `WaitTime 0.1` throttle between instructions, and a code 12 with an axis other than 1
//!   or 2 is a no-op (the module runs whatever the slot held before);
//! - the logger (`LOGGER_raw.mod`, port 5001, a frame every 20 ms: joints and the two
//!   positioner axes), or with `logger.format = "text"` the open_abb `LOGGER.mod` frames;
//! - the sim link (below), which no controller has.
//!
//! Each server serves one client at a time, as the RAPID task does: it waits 0.5 s after
//! accepting, a second client's connect succeeds but it is never served, and when the
//! client goes the server closes its listening socket too (resetting a waiting client)
//! and listens again. When the command client goes away the module's `FullReset` runs
//! (cancel motion, laser trigger outputs off); `command.reset_on_disconnect = false`
//! turns that off. Nothing a client sends can crash it: a malformed request is answered
//! as the module answers it, an 11th parameter drops the client as the module's error
//! handler does.
//!
//! # The job
//!
//! A planner streams its job into the ring (`layerguard job send`; the one command client
//! of a stock controller, or, with `command.planner_bind` / `--planner-port`, a second
//! command server task beside robot-io's, both feeding the one ring). `--streamed`
//! (`job.start = "hold"`) leaves the robot to the streamed job. The built-in print below
//! stays as a convenience; while it runs, the ring waits.
//!
//! The emulated print program: when the job starts (`job.start`: on the first command
//! client by default), it sets the laser power output (`io.laser_power`, by default the
//! group output `GO_FL_PotenciaLaser1`, to `job.laser_power`), the laser-on output
//! (`io.laser_on`, `TdoLaserOn`) and the beam's trigger outputs (`TdoPStartStat`,
//! `Do_FL_RayoLaserEnc`, as a `TriggL` move does), then moves the TCP along
//! the `layerguard_synth` raster over the top of the part of the scene file `job.scene`
//! (the same scene files, `deploy/sim/*.toml`, as the profiler emulator's; its `[path]`
//! table sets the speed: 25 mm/s by default, the paper's Table 2 print speed being
//! 20–30 mm/s), and at the end sets them all back to 0. Every instant the
//! joints are the inverse kinematics of the path pose on the `layerguard-geometry` IRB
//! 4400 and IRBP A cell (seeded by the previous joints; the whole path is checked
//! reachable before the emulator starts), and every pose reported is the forward
//! kinematics of those joints.
//!
//! Cancel motion (code 100) stops the robot where it is, for good: the TCP keeps its pose,
//! the logger keeps sending the same joints, the sim link keeps streaming that pose with
//! `moving 0`. As in the module, cancel resets the laser trigger outputs (`TdoPStartStat`,
//! `Do_FL_RayoLaserEnc`, …) but not the analog outputs or `TdoLaserOn`: the laser power
//! and laser-on outputs follow the commands (85, 86, 87). Deviation: the robot stops at once,
//! without the real controller's braking distance.
//!
//! Set tool and set work object change what get cartesian (and the text logger) report,
//! as `CRobT(\Tool:=currentTool \WObj:=currentWobj)` does; they do not change the path,
//! which is planned in the workpiece frame for the configured cell. At start the tool is
//! the cell's tool and the work object the workpiece frame, so get cartesian reports
//! `T_T^W` (to its 0.01 mm print resolution).
//!
//! # The sim link
//!
//! For the profiler emulator, which must ray-cast from the pose the robot really has at
//! each instant, including after a pause. TCP, default port 5999 (`sim_link.bind`),
//! any number of clients. Every `sim_link.period_us` (1 ms) each client gets one line:
//!
//! ```text
//! POSE <t_ns> <x> <y> <z> <qw> <qx> <qy> <qz> <moving 0|1> <laser_on 0|1> <laser_power>\n
//! POSE 1765000000123456789 -60.0000 -11.2500 20.0000 0.000000000 1.000000000 0.000000000 0.000000000 1 1 0.1580\n
//! ```
//!
//! - `t_ns`: the host wall clock (`CLOCK_REALTIME`) when the pose was sampled, ns since
//!   the UNIX epoch — the time base of all layerguard timestamps;
//! - `x y z`: the TCP in the workpiece frame (`T_T^W`), mm, 4 decimals;
//! - `qw qx qy qz`: its rotation, unit quaternion, `qw >= 0`, 9 decimals;
//! - `moving`: 1 while the robot follows the path; `laser_on`: the laser-on output;
//!   `laser_power`: the laser power output over its full scale, 0 to 1.
//!
//! When the path is complete: the final pose line, then `END <t_ns>\n`, after which the
//! link stays open and silent (the robot stands at its last pose) until the client
//! closes it. A client connecting later gets that final pose line and `END` at once.
//! After a cancel there is no `END`: the stopped pose keeps streaming. A client too slow
//! for the stream loses the oldest lines (logged), never the connection.
//!
//! A client that sends `IO\n` gets, between two pose lines, the whole IO table as it is
//! now, every group, analog and digital output by its `EIO.cfg` name (digital as 0 or 1):
//!
//! ```text
//! IO GO_FL_Programa=0 GO_FL_PotenciaLaser1=10355 … AoGTV_ExternDisk=0 … TdoLaserOn=1 TdoPStartStat=1 ring=0\n
//! ```
//!
//! The last entry, `ring`, is how many instructions the motion ring holds (the one being run
//! included).
//!
//! # Layout
//!
//! - [`config`]: [`Config`], the TOML file (`robot-emulator.toml` is the commented
//!   example with every default).
//! - [`path`]: [`tool_path`], the raster the robot follows, from the scene file.
//! - [`controller`]: [`Controller`], the synchronous core: the RAPID state, the commands,
//!   the motion and the one inverse-kinematics call.
//! - [`server`]: [`Emulator`], the tokio tasks serving the three sockets.
//!
//! The binary `layerguard-robot-emulator` loads the config, applies the port flags,
//! prints one line `layerguard-robot-emulator listening: command=<addr> logger=<addr>
//! sim_link=<addr>` on stdout, and stops cleanly on SIGTERM or Ctrl-C.

pub mod config;
pub mod controller;
pub mod path;
pub mod ring;
pub mod server;

pub use config::{Config, ConfigError, JobStart};
pub use controller::{Controller, Phase, Sample, Snapshot};
pub use path::{PathError, tool_path};
pub use server::{Emulator, StartError};
