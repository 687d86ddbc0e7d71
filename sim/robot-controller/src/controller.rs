//! The emulated controller, synchronous and free of sockets: the RAPID modules' state
//! (tool, work object, speed, IO), the motion along the tool path, and what each received
//! command string does.
//!
//! - [`Controller::handle`]: one string received on the command socket → the reply to
//!   send, or "drop the client". The `TEST instructionCode` table of `SERVER_command.mod`
//!   is [`layerguard_abb::Command`]; this file executes it.
//! - [`Controller::sample`]: the robot at an instant (joints by inverse kinematics of the
//!   path pose, TCP pose, laser state), advancing the job (laser off at the path's end).
//! - [`Controller::snapshot`]: everything a test reads back.
//!
//! Time is passed in (`Instant`), so the core is deterministic under test.

use std::collections::BTreeMap;
use std::time::Instant;

use layerguard_abb::JointsDeg;
use layerguard_abb::server::{
    Command, MessageParser, Parsed, Queued, cartesian_extra, encode_reply, joints_extra,
};
use layerguard_geometry::{CellModel, IkError, Isometry3, Joints, PositionerAxes};
use layerguard_synth::RasterPath;
use thiserror::Error;

use crate::config::{Config, IoConfig};
use crate::ring::{DIGITAL_INPUTS, Ring, Slot};

/// `new_cancel_motion_handler` in `SERVER_motion.mod`: outputs set to 0 on cancel.
const CANCEL_TRAP_RESETS: [&str; 5] = [
    "Do_FL_RayoLaserEnc",
    "TdoPStartStat",
    "doGTV_StartExtern",
    "doGTV_Stop",
    "doTPSWireF",
];
/// `FullReset` in `SERVER_command.mod`: outputs set to 0, then `doGTV_Stop` to 1.
const FULL_RESET_RESETS: [&str; 7] = [
    "Do_FL_RayoLaserEnc",
    "TdoPStartStat",
    "DoWeldGas",
    "DoRootGas",
    "DoCossJet",
    "doTPSWireF",
    "doTPSWeld",
];
/// Code 101, reset laser.
const RESET_LASER: [&str; 4] = [
    "TdoPStartStat",
    "Do_FL_RayoLaserEnc",
    "DoCossJet",
    "DoRootGas",
];
/// Code 102, reset powder: these to 0, `doGTV_Stop` to 1.
const RESET_POWDER: [&str; 2] = ["doGTV_StartExtern", "DoWeldGas"];
/// Code 103, reset wire feeder.
const RESET_WIRE: [&str; 2] = ["doTPSWireF", "doTPSReady"];
/// Answer of code 98: `GetSysInfo(\SerialNo) * \SWVersion * \RobotType`.
const ROBOT_INFO: &str = "EMULATED*layerguard-robot-emulator*4400/60";

/// Why the controller cannot be built.
#[derive(Debug, Error)]
pub enum ControllerError {
    /// A pose of the tool path is out of the robot's reach or limits.
    #[error("the tool path is not reachable at t = {t:.3} s ({pose}): {source}")]
    Unreachable {
        /// Path time, s.
        t: f64,
        /// The pose, for the message.
        pose: String,
        /// Why.
        source: IkError,
    },
}

/// Where the job is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Standing at the path's first pose, laser off.
    Waiting,
    /// Printing along the path.
    Running,
    /// Stopped by cancel motion (code 100, or `FullReset`); stays there.
    Cancelled,
    /// At the path's last pose, laser off.
    Done,
}

/// The robot at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// When.
    pub at: Instant,
    /// The job's phase.
    pub phase: Phase,
    /// Robot axes (controller values), radians.
    pub joints: Joints,
    /// Positioner axes, radians.
    pub axes: PositionerAxes,
    /// `T_T^W`: forward kinematics of `joints` and `axes`, mm.
    pub tcp_in_workpiece: Isometry3<f64>,
    /// The laser-on output.
    pub laser_on: bool,
    /// The laser power output over its full scale, clamped to [0, 1].
    pub laser_power: f64,
    /// A move of the motion ring (a streamed job) is being run.
    pub streaming: bool,
}

impl Sample {
    /// Whether the robot is moving: along the built-in path, or by a streamed move.
    pub fn moving(&self) -> bool {
        self.phase == Phase::Running || self.streaming
    }
}

/// The instruction the motion task is running.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Running {
    /// A move of the TCP (workpiece frame, the cell's tool) from `from` to `to`.
    Move {
        from: Isometry3<f64>,
        to: Isometry3<f64>,
        start: Instant,
        seconds: f64,
    },
    /// An external axis move.
    Axis {
        from: PositionerAxes,
        to: PositionerAxes,
        start: Instant,
        seconds: f64,
    },
    /// `WaitTime` up to `until`.
    Wait { until: Instant },
    /// `WaitDI` of input `index` for `on`.
    WaitInput { index: usize, on: bool },
    /// Done when it began (an output, an instruction that does nothing).
    Done { at: Instant },
}

/// What the motion ring did to the robot up to an instant.
#[derive(Debug, Default, Clone, Copy)]
struct RingMotion {
    /// The TCP pose it commands now.
    tcp: Option<Isometry3<f64>>,
    /// The positioner axes it commands now.
    axes: Option<PositionerAxes>,
}

/// What the command server does after a received string.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Action {
    /// Send this reply.
    Reply(Vec<u8>),
    /// Send nothing, close the client and listen again (code 99, or the run-time error
    /// of an 11th parameter).
    Drop,
}

/// Everything a test reads back.
#[derive(Debug, Clone, PartialEq)]
pub struct Snapshot {
    /// The latest sample.
    pub sample: Sample,
    /// Every group output by name.
    pub group: BTreeMap<String, f64>,
    /// Every analog output by name.
    pub analog: BTreeMap<String, f64>,
    /// Every digital output by name.
    pub digital: BTreeMap<String, bool>,
    /// `currentTool.tframe`.
    pub tool: Isometry3<f64>,
    /// `currentWobj.oframe` (the user frame is the identity).
    pub work_object: Isometry3<f64>,
    /// `currentSpeed.v_tcp`, `v_ori`.
    pub speed: (f32, f32),
    /// Instructions in the motion ring, the one being run included.
    pub queued: usize,
    /// The emulated digital inputs of code 93's table, by name.
    pub inputs: BTreeMap<String, bool>,
    /// Requests answered.
    pub replies: u64,
    /// Clients dropped (close, run-time error).
    pub drops: u64,
}

/// The controller state.
#[derive(Debug)]
pub struct Controller {
    cell: CellModel,
    axes: PositionerAxes,
    path: RasterPath,
    io_config: IoConfig,
    job_laser_power: f64,
    parser: MessageParser,
    group: BTreeMap<String, f64>,
    analog: BTreeMap<String, f64>,
    digital: BTreeMap<String, bool>,
    tool: Isometry3<f64>,
    work_object: Isometry3<f64>,
    speed: (f32, f32),
    v_reax: f32,
    laser_conf: f32,
    ring: Ring,
    running: Option<Running>,
    /// When the motion task finished its last instruction (or the built-in path ended).
    idle_since: Instant,
    /// Where the ring's last move left the TCP (workpiece frame).
    ring_tcp: Option<Isometry3<f64>>,
    phase: Phase,
    started: Option<Instant>,
    stopped_at_t: f64,
    last: Sample,
    replies: u64,
    drops: u64,
    changes: u64,
}

impl Controller {
    /// The controller at power-up: robot at the path's first pose, outputs at 0 (and the
    /// joints of every path pose checked reachable, so the job cannot fail halfway).
    pub fn new(config: &Config, path: RasterPath, now: Instant) -> Result<Self, ControllerError> {
        let [b, c] = config.positioner_deg;
        let axes = PositionerAxes {
            tilt: b.to_radians(),
            turn: c.to_radians(),
        };
        let cell = config.cell.clone();
        let joints = check_reachable(&cell, &axes, &path)?;
        let io = &config.io;
        let group = io.group_outputs.iter().map(|n| (n.clone(), 0.0)).collect();
        let analog = io.analog_outputs.iter().map(|n| (n.clone(), 0.0)).collect();
        let mut digital: BTreeMap<String, bool> = io
            .digital_outputs
            .iter()
            .map(|n| (n.clone(), false))
            .collect();
        // The laser trigger signal the motion task drives, outside the 87 table.
        digital.insert(layerguard_abb::io::LASER_TRIGGER.into(), false);
        let work_object = cell.workpiece_in_world(&axes);
        let tcp_in_workpiece = cell.tcp_in_workpiece(&joints, &axes);
        Ok(Controller {
            tool: cell.tool,
            cell,
            axes,
            path,
            io_config: io.clone(),
            job_laser_power: config.job.laser_power,
            parser: MessageParser::new(),
            group,
            analog,
            digital,
            work_object,
            speed: (0.0, 0.0),
            v_reax: 0.0,
            laser_conf: 0.0,
            ring: Ring::default(),
            running: None,
            idle_since: now,
            ring_tcp: None,
            phase: Phase::Waiting,
            started: None,
            stopped_at_t: 0.0,
            last: Sample {
                at: now,
                phase: Phase::Waiting,
                joints,
                axes,
                tcp_in_workpiece,
                laser_on: false,
                laser_power: 0.0,
                streaming: false,
            },
            replies: 0,
            drops: 0,
            changes: 0,
        })
    }

    /// Counts discrete changes (IO, phase, frames): a waiter re-reads on a new value.
    pub fn changes(&self) -> u64 {
        self.changes
    }

    /// The job's phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The print program starts: laser power and laser on, the beam triggered
    /// (`TdoPStartStat`, `Do_FL_RayoLaserEnc`, as a `TriggL` move sets them), then the path.
    /// Only from [`Phase::Waiting`].
    pub fn start_job(&mut self, now: Instant) {
        if self.phase != Phase::Waiting {
            return;
        }
        self.set_laser(self.job_laser_power, true);
        self.phase = Phase::Running;
        self.started = Some(now);
        self.changes += 1;
    }

    fn path_time(&self, now: Instant) -> f64 {
        match (self.phase, self.started) {
            (Phase::Running, Some(start)) => now.saturating_duration_since(start).as_secs_f64(),
            (Phase::Cancelled, _) => self.stopped_at_t,
            (Phase::Done, _) => self.path.duration(),
            _ => 0.0,
        }
    }

    /// The robot at `now` (never earlier than the previous sample: an older `now` gets
    /// the previous sample). Ends the job when the path is done.
    pub fn sample(&mut self, now: Instant) -> Sample {
        if now <= self.last.at {
            return self.last;
        }
        if self.phase == Phase::Running && self.path_time(now) >= self.path.duration() {
            self.phase = Phase::Done;
            self.set_laser(0.0, false);
            self.idle_since = now;
            self.changes += 1;
        }
        let moved = self.phase == Phase::Running || self.last.phase == Phase::Running;
        let ring = self.run_ring(now);
        let mut joints = self.last.joints;
        let mut tcp_in_workpiece = self.last.tcp_in_workpiece;
        let target = if moved {
            Some(self.path.pose_at(self.path_time(now)))
        } else {
            ring.tcp
        };
        if let Some(axes) = ring.axes {
            self.axes = axes;
            tcp_in_workpiece = self.cell.tcp_in_workpiece(&joints, &self.axes);
        }
        if let Some(target) = target {
            // The one IK call of the motion: seeded by the previous joints, so the arm
            // follows one branch smoothly. The path was checked reachable at start.
            match self.cell.inverse(&target, &self.axes, &joints) {
                Ok(j) => {
                    joints = j;
                    tcp_in_workpiece = self.cell.tcp_in_workpiece(&joints, &self.axes);
                }
                Err(e) => tracing::warn!("The robot holds its joints: {e}."),
            }
        }
        self.last = Sample {
            at: now,
            phase: self.phase,
            joints,
            axes: self.axes,
            tcp_in_workpiece,
            laser_on: self.digital_output(&self.io_config.laser_on),
            laser_power: self.laser_power_fraction(),
            streaming: matches!(
                self.running,
                Some(Running::Move { .. } | Running::Axis { .. })
            ),
        };
        self.last
    }

    /// The motion task: runs the ring's instructions in order up to `now`, each starting when
    /// the one before ended. It waits while the built-in path has the robot.
    fn run_ring(&mut self, now: Instant) -> RingMotion {
        let mut motion = RingMotion::default();
        loop {
            let running = match self.running {
                Some(r) => r,
                None => {
                    if self.phase == Phase::Running {
                        return motion;
                    }
                    let Some(slot) = self.ring.front().copied() else {
                        return motion;
                    };
                    let r = self.begin(&slot, self.idle_since.max(slot.queued_at));
                    self.running = Some(r);
                    self.changes += 1;
                    r
                }
            };
            let end = match running {
                Running::Move {
                    from,
                    to,
                    start,
                    seconds,
                } => match progress(start, seconds, now) {
                    Progress::Under(f) => {
                        motion.tcp = Some(from.try_lerp_slerp(&to, f, 1e-9).unwrap_or(to));
                        return motion;
                    }
                    Progress::Over(end) => {
                        motion.tcp = Some(to);
                        self.ring_tcp = Some(to);
                        end
                    }
                },
                Running::Axis {
                    from,
                    to,
                    start,
                    seconds,
                } => match progress(start, seconds, now) {
                    Progress::Under(f) => {
                        motion.axes = Some(PositionerAxes {
                            tilt: from.tilt + (to.tilt - from.tilt) * f,
                            turn: from.turn + (to.turn - from.turn) * f,
                        });
                        return motion;
                    }
                    Progress::Over(end) => {
                        motion.axes = Some(to);
                        end
                    }
                },
                Running::Wait { until } => {
                    if now < until {
                        return motion;
                    }
                    until
                }
                Running::WaitInput { index, on } => {
                    if self.digital_input(DIGITAL_INPUTS[index]) != on {
                        return motion;
                    }
                    now
                }
                Running::Done { at } => at,
            };
            self.running = None;
            self.ring.pop();
            self.idle_since = end;
            self.changes += 1;
        }
    }

    /// Starts one instruction of the ring at `start`.
    fn begin(&mut self, slot: &Slot, start: Instant) -> Running {
        let done = Running::Done { at: start };
        match slot.instruction {
            Queued::MoveL(target) | Queued::MoveJ(target) | Queued::TriggL { target, .. } => {
                if let Queued::TriggL { on, .. } = slot.instruction {
                    // laserON / laserOFF: TriggIO at distance 0, the trigger output of the
                    // configured laser (SetRofin / SetTrumpf).
                    let output = if self.laser_conf == 0.0 {
                        layerguard_abb::io::LASER_TRIGGER
                    } else {
                        layerguard_abb::io::LASER_START
                    };
                    self.digital.insert(output.into(), on);
                }
                let Some(target) = target.to_isometry() else {
                    tracing::warn!("A move to a zero quaternion is a motion error: skipped.");
                    return done;
                };
                if slot.v_tcp <= 0.0 {
                    tracing::warn!("A move at speed 0 is a motion error: skipped.");
                    return done;
                }
                let from = self.ring_tcp.unwrap_or(self.last.tcp_in_workpiece);
                let to = self.tcp_of_target(&target);
                let mm = (to.translation.vector - from.translation.vector).norm();
                let deg = from.rotation.angle_to(&to.rotation).to_degrees();
                let mut seconds = mm / f64::from(slot.v_tcp);
                if slot.v_ori > 0.0 {
                    seconds = seconds.max(deg / f64::from(slot.v_ori));
                }
                if seconds <= 0.0 {
                    self.ring_tcp = Some(to);
                    return done;
                }
                Running::Move {
                    from,
                    to,
                    start,
                    seconds,
                }
            }
            Queued::ExternalAxis {
                axis,
                position,
                speed,
            } => {
                let mut to = self.axes;
                let value = f64::from(position).to_radians();
                let from_value = match axis {
                    1.0 => std::mem::replace(&mut to.tilt, value),
                    2.0 => std::mem::replace(&mut to.turn, value),
                    // The module queues the slot without a type: it runs what the slot held.
                    _ => return done,
                };
                let speed = f64::from(speed).to_radians();
                if speed <= 0.0 {
                    tracing::warn!("An external axis move at speed 0 is a motion error: skipped.");
                    return done;
                }
                Running::Axis {
                    from: self.axes,
                    to,
                    start,
                    seconds: (value - from_value).abs() / speed,
                }
            }
            Queued::WaitTime(seconds) => Running::Wait {
                until: start + std::time::Duration::from_secs_f64(f64::from(seconds).max(0.0)),
            },
            Queued::WaitInput { index, on } => Running::WaitInput {
                index: index as usize,
                on,
            },
            Queued::GroupOutput { index, value } => {
                if let Some(name) = table_entry(&self.io_config.group_outputs, index) {
                    self.group.insert(name, f64::from(value));
                }
                done
            }
            Queued::AnalogOutput { index, value } => {
                if let Some(name) = table_entry(&self.io_config.analog_outputs, index) {
                    self.analog.insert(name, f64::from(value));
                }
                done
            }
            Queued::DigitalOutput { index, on } => {
                if let Some(name) = table_entry(&self.io_config.digital_outputs, index) {
                    self.digital.insert(name, on);
                }
                done
            }
        }
    }

    /// A target of the current tool in the current work object as the cell's TCP in the
    /// workpiece frame, where the path and the inverse kinematics work.
    fn tcp_of_target(&self, target: &Isometry3<f64>) -> Isometry3<f64> {
        let flange = self.work_object * target * self.tool.inverse();
        self.cell.workpiece_in_world(&self.axes).inverse() * flange * self.cell.tool
    }

    /// The emulated laser source's answer on the inputs a job can wait for: it follows the
    /// outputs that command it, is ready and reports no error.
    fn digital_input(&self, name: &str) -> bool {
        match name {
            "Di_FL_EstadBy" => self.digital_output("Do_FL_StandByEnc"),
            "TdiExtActiv" => self.digital_output("TdoExtActiv"),
            "TdiLaserOn" => self.digital_output("TdoLaserOn"),
            "TdiLaserAsig" => self.digital_output("TdoActLaser"),
            "TdiLaserReady" => true,
            _ => false,
        }
    }

    /// Queues a job instruction: `BUFFER_FULL` when the ring is full (before any check, as
    /// the module), refused (`ok` 0, `BUFFER_OK`) when an output or input index is not in its
    /// table.
    fn queue(&mut self, q: Queued, now: Instant) -> (bool, &'static str) {
        if self.ring.is_full() {
            return (true, "BUFFER_FULL");
        }
        let valid = match q {
            Queued::WaitInput { index, .. } => {
                index.fract() == 0.0 && (0.0..DIGITAL_INPUTS.len() as f32).contains(&index)
            }
            Queued::GroupOutput { index, .. } => {
                table_entry(&self.io_config.group_outputs, index).is_some()
            }
            Queued::AnalogOutput { index, .. } => {
                table_entry(&self.io_config.analog_outputs, index).is_some()
            }
            Queued::DigitalOutput { index, .. } => {
                table_entry(&self.io_config.digital_outputs, index).is_some()
            }
            _ => true,
        };
        if !valid {
            return (false, "BUFFER_OK");
        }
        let instruction = match q {
            // `IF params{2} > 31 params{2} := 31` for GO_FL_Programa.
            Queued::GroupOutput { index, value } if index == 0.0 => Queued::GroupOutput {
                index,
                value: value.min(31.0),
            },
            q => q,
        };
        if let Queued::ExternalAxis { speed, .. } = instruction {
            self.v_reax = speed;
        }
        self.ring.push(Slot {
            instruction,
            v_tcp: self.speed.0,
            v_ori: self.speed.1,
            v_reax: self.v_reax,
            queued_at: now,
        });
        (true, "BUFFER_OK")
    }

    fn digital_output(&self, name: &str) -> bool {
        self.digital.get(name).copied().unwrap_or(false)
    }

    /// The laser power output (in the group or the analog table), the laser-on output and
    /// the beam's trigger outputs.
    fn set_laser(&mut self, power: f64, on: bool) {
        let name = self.io_config.laser_power.clone();
        match self.group.get_mut(&name) {
            Some(v) => *v = power,
            None => {
                self.analog.insert(name, power);
            }
        }
        self.digital.insert(self.io_config.laser_on.clone(), on);
        for name in [
            layerguard_abb::io::LASER_START,
            layerguard_abb::io::LASER_TRIGGER,
        ] {
            if self.digital.contains_key(name) {
                self.digital.insert(name.into(), on);
            }
        }
    }

    fn laser_power_fraction(&self) -> f64 {
        let name = &self.io_config.laser_power;
        let value = self
            .group
            .get(name)
            .or_else(|| self.analog.get(name))
            .copied()
            .unwrap_or(0.0);
        (value / self.io_config.laser_power_full_scale).clamp(0.0, 1.0)
    }

    /// Cancel motion: the motion task's trap. The robot stops where it is now.
    fn cancel_motion(&mut self, now: Instant) {
        // Freeze at the pose of the latest sample, which is the robot's at this instant.
        let at = self.sample(now).at;
        if self.phase == Phase::Running {
            self.stopped_at_t = self.path_time(at);
            self.phase = Phase::Cancelled;
            self.last.phase = Phase::Cancelled;
        }
        // `n_cartesian_command := n_cartesian_motion`, and the handler aborts the move.
        self.ring.clear();
        self.running = None;
        self.ring_tcp = None;
        self.idle_since = at;
        self.last.streaming = false;
        for name in CANCEL_TRAP_RESETS {
            self.digital.insert(name.into(), false);
        }
        self.changes += 1;
    }

    /// `FullReset`: outputs reset, then motion cancelled (whose trap runs after).
    fn full_reset(&mut self, now: Instant) {
        for name in FULL_RESET_RESETS {
            self.digital.insert(name.into(), false);
        }
        self.digital.insert("doGTV_Stop".into(), true);
        self.cancel_motion(now);
    }

    /// The command client went away (`ERR_SOCK_CLOSED`): `FullReset` when configured.
    pub fn client_lost(&mut self, now: Instant, reset: bool) {
        if reset {
            self.full_reset(now);
        }
    }

    /// One string received on the command socket.
    pub fn handle(&mut self, received: &[u8], now: Instant) -> Action {
        let message = match self.parser.parse(received) {
            Parsed::Message(m) => m,
            Parsed::TooManyParams => {
                self.full_reset(now);
                self.drops += 1;
                return Action::Drop;
            }
        };
        let mut ok = true;
        let mut extra = String::new();
        match Command::from_message(&message) {
            Command::Ping | Command::ConfigureFeeder(_) => {}
            Command::ConfigureLaser(conf) => self.laser_conf = conf,
            Command::SetZone { .. } => {}
            Command::GetCartesian => extra = cartesian_extra(&self.cartesian(now)),
            Command::GetJoints => {
                extra = joints_extra(&JointsDeg(self.sample(now).joints.to_degrees()));
            }
            Command::SetTool(pose) => match pose.to_isometry() {
                Some(tool) => self.tool = tool,
                None => {
                    tracing::warn!("A zero quaternion for the tool was stored as is, and ignored.")
                }
            },
            Command::SetWorkObject(pose) => match pose.to_isometry() {
                Some(wobj) => self.work_object = wobj,
                None => tracing::warn!(
                    "A zero quaternion for the work object was stored as is, and ignored."
                ),
            },
            Command::SetSpeed { tcp, ori, external } => {
                self.speed = (tcp, ori);
                if let Some((_, reax)) = external {
                    self.v_reax = reax;
                }
            }
            Command::Queue(q) => {
                let (queued, reply) = self.queue(q, now);
                ok = queued;
                extra = reply.into();
            }
            // A full ring refuses the forced outputs too: `BUFFER_FULL`, nothing set.
            Command::ForceGroupOutput { .. }
            | Command::ForceAnalogOutput { .. }
            | Command::ForceDigitalOutput { .. }
                if self.ring.is_full() =>
            {
                extra = "BUFFER_FULL".into();
            }
            Command::ForceGroupOutput { index, value } => {
                extra = "BUFFER_OK".into();
                match table_entry(&self.io_config.group_outputs, index) {
                    Some(name) => {
                        self.group.insert(name, f64::from(value));
                    }
                    None => ok = false,
                }
            }
            Command::ForceAnalogOutput { index, value } => {
                extra = "BUFFER_OK".into();
                match table_entry(&self.io_config.analog_outputs, index) {
                    Some(name) => {
                        self.analog.insert(name, f64::from(value));
                    }
                    None => ok = false,
                }
            }
            Command::ForceDigitalOutput { index, on } => {
                extra = "BUFFER_OK".into();
                match table_entry(&self.io_config.digital_outputs, index) {
                    Some(name) => {
                        self.digital.insert(name, on);
                    }
                    None => ok = false,
                }
            }
            Command::RobotInfo => extra = ROBOT_INFO.into(),
            Command::Close => {
                self.full_reset(now);
                self.drops += 1;
                return Action::Drop;
            }
            Command::CancelMotion => self.cancel_motion(now),
            Command::ResetLaser => self.set_all(&RESET_LASER, false),
            Command::ResetPowder => {
                self.set_all(&RESET_POWDER, false);
                self.digital.insert("doGTV_Stop".into(), true);
            }
            Command::ResetWire => self.set_all(&RESET_WIRE, false),
            Command::Bad => ok = false,
        }
        self.replies += 1;
        self.changes += 1;
        Action::Reply(encode_reply(message.code, ok, &extra))
    }

    fn set_all(&mut self, names: &[&str], value: bool) {
        for name in names {
            self.digital.insert((*name).into(), value);
        }
    }

    /// `CRobT(\Tool:=currentTool \WObj:=currentWobj)`: the TCP of the current tool in the
    /// current work object, the controller's world being the cell's world.
    pub fn cartesian(&mut self, now: Instant) -> Isometry3<f64> {
        let joints = self.sample(now).joints;
        self.work_object.inverse()
            * self.cell.robot_base
            * self.cell.robot.flange(&joints)
            * self.tool
    }

    /// Everything a test reads back, as of the latest sample.
    pub fn snapshot(&self) -> Snapshot {
        Snapshot {
            sample: self.last,
            group: self.group.clone(),
            analog: self.analog.clone(),
            digital: self.digital.clone(),
            tool: self.tool,
            work_object: self.work_object,
            speed: self.speed,
            queued: self.ring.len(),
            inputs: DIGITAL_INPUTS
                .iter()
                .map(|n| ((*n).to_string(), self.digital_input(n)))
                .collect(),
            replies: self.replies,
            drops: self.drops,
        }
    }
}

/// Where a motion of `seconds` begun at `start` is at an instant.
enum Progress {
    /// Under way, this share of it done.
    Under(f64),
    /// Over, since this instant.
    Over(Instant),
}

fn progress(start: Instant, seconds: f64, now: Instant) -> Progress {
    let end = start + std::time::Duration::from_secs_f64(seconds);
    if now < end {
        Progress::Under(now.saturating_duration_since(start).as_secs_f64() / seconds)
    } else {
        Progress::Over(end)
    }
}

/// The table entry `CASE params{1}` selects: an integer index within the table.
fn table_entry(table: &[String], index: f32) -> Option<String> {
    (index.fract() == 0.0 && index >= 0.0)
        .then(|| table.get(index as usize).cloned())
        .flatten()
}

/// Inverse kinematics along the whole path (every waypoint and every 0.5 mm between),
/// each seeded by the previous, as the motion will; the joints at the first pose.
fn check_reachable(
    cell: &CellModel,
    axes: &PositionerAxes,
    path: &RasterPath,
) -> Result<Joints, ControllerError> {
    let unreachable = |t: f64, pose: &Isometry3<f64>, source| ControllerError::Unreachable {
        t,
        pose: format!("{:?}", pose.translation.vector.as_slice()),
        source,
    };
    let first = path.pose_at(0.0);
    let start = cell
        .inverse(&first, axes, &Joints::ZERO)
        .map_err(|e| unreachable(0.0, &first, e))?;
    let mut seed = start;
    for pair in path.waypoints().windows(2) {
        let (a, b) = (pair[0], pair[1]);
        let steps = ((b.pose.translation.vector - a.pose.translation.vector).norm() / 0.5)
            .ceil()
            .max(1.0);
        for k in 0..=steps as usize {
            let t = a.t + (b.t - a.t) * k as f64 / steps;
            let pose = path.pose_at(t);
            seed = cell
                .inverse(&pose, axes, &seed)
                .map_err(|e| unreachable(t, &pose, e))?;
        }
    }
    Ok(start)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::path::tool_path;
    use layerguard_abb::{Reply, Request, parse_reply};
    use std::time::Duration;

    fn controller(now: Instant) -> Controller {
        let config = Config::default();
        Controller::new(&config, tool_path(None).unwrap(), now).unwrap()
    }

    fn reply(c: &mut Controller, text: &str, now: Instant) -> String {
        match c.handle(text.as_bytes(), now) {
            Action::Reply(r) => String::from_utf8(r).unwrap(),
            Action::Drop => panic!("{text:?} dropped the client"),
        }
    }

    #[test]
    fn replies_follow_the_module() {
        let t0 = Instant::now();
        let mut c = controller(t0);
        assert_eq!(reply(&mut c, "0 #", t0), "0 1 ");
        assert_eq!(reply(&mut c, "0 1 #", t0), "0 0 ");
        assert_eq!(reply(&mut c, "42 #", t0), "42 0 ");
        assert_eq!(reply(&mut c, "86 0 1.5 #", t0), "86 1 BUFFER_OK");
        assert_eq!(reply(&mut c, "86 2 1.5 #", t0), "86 0 BUFFER_OK");
        assert_eq!(reply(&mut c, "86 0.5 1.5 #", t0), "86 0 BUFFER_OK");
        assert_eq!(reply(&mut c, "87 14 1 #", t0), "87 1 BUFFER_OK");
        assert_eq!(reply(&mut c, "87 19 1 #", t0), "87 0 BUFFER_OK");
        assert_eq!(reply(&mut c, "85 1 4000 #", t0), "85 1 BUFFER_OK");
        assert_eq!(reply(&mut c, "85 4 1 #", t0), "85 0 BUFFER_OK");
        assert_eq!(reply(&mut c, "85 1 #", t0), "85 0 ");
        assert_eq!(reply(&mut c, "8 25 50 50 100 #", t0), "8 1 ");
        assert_eq!(reply(&mut c, "100 #", t0), "100 1 ");
        // A move goes into the ring.
        assert_eq!(reply(&mut c, "1 0 0 0 1 0 0 0 #", t0), "1 1 BUFFER_OK");
        // Corrupt: the previous code, refused.
        assert_eq!(reply(&mut c, "garbage", t0), "1 0 ");
        let s = c.snapshot();
        assert_eq!(s.analog["AoGTV_ExternDisk"], 1.5);
        assert_eq!(s.group["GO_FL_PotenciaLaser1"], 4000.0);
        assert!(s.digital["TdoLaserOn"]);
        assert_eq!(s.speed, (25.0, 50.0));
        assert_eq!(c.handle(b"99 #", t0), Action::Drop);
        assert_eq!(c.handle(b"0 1 2 3 4 5 6 7 8 9 10 11 #", t0), Action::Drop);
    }

    /// Every code of `SERVER_command.mod`'s `TEST instructionCode`, with the reply the module
    /// sends: the good form, a wrong parameter count, the bad-index replies, and with the ring
    /// full.
    #[test]
    fn every_code_answers_as_the_module_does() {
        let t0 = Instant::now();
        let mut c = controller(t0);
        let table = [
            ("0 #", "0 1 "),
            ("0 1 #", "0 0 "),
            ("1 0 0 0 1 0 0 0 #", "1 1 BUFFER_OK"),
            ("1 0 0 0 1 0 0 #", "1 0 "),
            ("3 1 #", "3 0 "),
            ("4 1 #", "4 0 "),
            ("6 0 0 100 1 0 0 0 #", "6 1 "),
            ("6 0 0 #", "6 0 "),
            ("7 0 0 0 1 0 0 0 #", "7 1 "),
            ("7 0 #", "7 0 "),
            ("8 25 100 0 0 #", "8 1 "),
            ("8 25 100 #", "8 1 "),
            ("8 25 #", "8 0 "),
            ("9 0 1 1 1 #", "9 1 "),
            ("9 0 1 #", "9 0 "),
            ("10 0 0 0 1 0 0 0 #", "10 1 BUFFER_OK"),
            ("10 0 0 0 #", "10 0 "),
            ("11 0 0 0 1 0 0 0 1 #", "11 1 BUFFER_OK"),
            ("11 0 0 0 1 0 0 0 #", "11 0 "),
            ("12 1 10 5 #", "12 1 BUFFER_OK"),
            ("12 1 #", "12 0 "),
            ("93 3 1 #", "93 1 BUFFER_OK"),
            ("93 6 1 #", "93 0 BUFFER_OK"),
            ("93 3 #", "93 0 "),
            ("94 0.1 #", "94 1 BUFFER_OK"),
            ("94 #", "94 0 "),
            ("85 1 0 #", "85 1 BUFFER_OK"),
            ("85 4 0 #", "85 0 BUFFER_OK"),
            ("85 1 #", "85 0 "),
            ("95 0 40 #", "95 1 BUFFER_OK"),
            ("95 4 1 #", "95 0 BUFFER_OK"),
            ("95 1 #", "95 0 "),
            ("86 1 0 #", "86 1 BUFFER_OK"),
            ("86 2 0 #", "86 0 BUFFER_OK"),
            ("96 1 2.5 #", "96 1 BUFFER_OK"),
            ("96 2 1 #", "96 0 BUFFER_OK"),
            ("96 1 #", "96 0 "),
            ("87 6 1 #", "87 1 BUFFER_OK"),
            ("87 19 1 #", "87 0 BUFFER_OK"),
            ("97 6 1 #", "97 1 BUFFER_OK"),
            ("97 19 1 #", "97 0 BUFFER_OK"),
            ("97 6 #", "97 0 "),
            ("98 1 #", "98 0 "),
            ("100 1 #", "100 0 "),
            ("101 #", "101 1 "),
            ("101 1 #", "101 0 "),
            ("102 #", "102 1 "),
            ("103 #", "103 1 "),
            ("110 1 #", "110 1 "),
            ("110 #", "110 0 "),
            ("5 #", "5 0 "),
            ("200 #", "200 0 "),
        ];
        for (sent, expected) in table {
            assert_eq!(reply(&mut c, sent, t0), expected, "{sent}");
        }
        assert_eq!(
            reply(&mut c, "98 #", t0),
            format!("98 1 {ROBOT_INFO}"),
            "robot info"
        );
        // 95 index 0 is clamped to 31 when the motion task reaches it; the ring holds what
        // was queued above: 1, 10, 11, 12, 93, 94, 95, 96, 97.
        assert_eq!(c.snapshot().queued, 9);
        assert_eq!(reply(&mut c, "100 #", t0), "100 1 ");
        assert_eq!(c.snapshot().queued, 0);
        // With the ring full, every queued instruction and every forced output answers
        // BUFFER_FULL (whatever its index) and does nothing; the rest answer as before.
        assert_eq!(reply(&mut c, "85 1 4000 #", t0), "85 1 BUFFER_OK");
        for _ in 0..crate::ring::SLOTS {
            assert_eq!(reply(&mut c, "94 10 #", t0), "94 1 BUFFER_OK");
        }
        for (sent, expected) in [
            ("1 0 0 0 1 0 0 0 #", "1 1 BUFFER_FULL"),
            ("10 0 0 0 1 0 0 0 #", "10 1 BUFFER_FULL"),
            ("11 0 0 0 1 0 0 0 0 #", "11 1 BUFFER_FULL"),
            ("12 2 10 5 #", "12 1 BUFFER_FULL"),
            ("93 9 1 #", "93 1 BUFFER_FULL"),
            ("94 1 #", "94 1 BUFFER_FULL"),
            ("95 9 1 #", "95 1 BUFFER_FULL"),
            ("96 0 1 #", "96 1 BUFFER_FULL"),
            ("97 14 0 #", "97 1 BUFFER_FULL"),
            ("85 1 0 #", "85 1 BUFFER_FULL"),
            ("85 9 0 #", "85 1 BUFFER_FULL"),
            ("86 0 0 #", "86 1 BUFFER_FULL"),
            ("87 14 0 #", "87 1 BUFFER_FULL"),
            ("0 #", "0 1 "),
            ("101 #", "101 1 "),
        ] {
            assert_eq!(reply(&mut c, sent, t0), expected, "{sent}");
        }
        assert_eq!(
            c.snapshot().group["GO_FL_PotenciaLaser1"],
            4000.0,
            "a refused 85 1 0 set nothing"
        );
        assert_eq!(c.snapshot().queued, crate::ring::SLOTS);
        assert_eq!(reply(&mut c, "100 #", t0), "100 1 ");
        assert_eq!(reply(&mut c, "87 14 0 #", t0), "87 1 BUFFER_OK");
    }

    /// A streamed job: moves at the set speed, the beam switched by TriggL, queued outputs
    /// when reached, waits; the ring drains as the motion task runs it.
    #[test]
    fn the_motion_task_runs_the_ring_in_order_at_the_set_speed() {
        let t0 = Instant::now();
        let mut c = controller(t0);
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        let start = c.sample(t0).tcp_in_workpiece;
        // Targets in the workpiece frame: the default tool and work object.
        let p = start.translation.vector;
        let q = start.rotation.quaternion();
        let target = |dx: f64| {
            format!(
                "{:.3} {:.3} {:.3} {:.6} {:.6} {:.6} {:.6}",
                p.x + dx,
                p.y,
                p.z,
                q.w,
                q.i,
                q.j,
                q.k
            )
        };
        for line in [
            "8 20 100 0 0 #".to_string(),
            "85 1 10355 #".into(),
            "87 14 1 #".into(),
            format!("11 {} 1 #", target(10.0)),
            format!("1 {} #", target(20.0)),
            "95 1 0 #".into(),
            format!("11 {} 0 #", target(20.0)),
            "94 0.5 #".into(),
            "97 14 0 #".into(),
        ] {
            let answer = reply(&mut c, &line, t0);
            assert!(
                answer.starts_with(&format!("{} 1 ", &line[..line.find(' ').unwrap()])),
                "{line}: {answer}"
            );
            assert!(!answer.contains("FULL"), "{line}");
        }
        assert_eq!(c.snapshot().queued, 6);
        // 10 mm at 20 mm/s: half way at 250 ms, beam triggered.
        let s = c.sample(at(250));
        assert!(s.moving() && s.streaming);
        assert!((s.tcp_in_workpiece.translation.x - (p.x + 5.0)).abs() < 0.01);
        assert!(c.snapshot().digital["Do_FL_RayoLaserEnc"]);
        // Second move ends at 1000 ms; the queued power 0 runs then, the beam off move is
        // no move at all, then the 0.5 s wait, then TdoLaserOn off.
        let s = c.sample(at(900));
        assert!((s.tcp_in_workpiece.translation.x - (p.x + 18.0)).abs() < 0.01);
        assert_eq!(c.snapshot().group["GO_FL_PotenciaLaser1"], 10355.0);
        let s = c.sample(at(1200));
        assert!(!s.streaming && !s.moving());
        let io = c.snapshot();
        assert_eq!(io.group["GO_FL_PotenciaLaser1"], 0.0);
        assert!(!io.digital["Do_FL_RayoLaserEnc"]);
        assert!(io.digital["TdoLaserOn"], "the wait has not ended");
        assert_eq!(io.queued, 2);
        c.sample(at(1600));
        let io = c.snapshot();
        assert!(!io.digital["TdoLaserOn"]);
        assert_eq!(io.queued, 0);
        assert!((io.sample.tcp_in_workpiece.translation.x - (p.x + 20.0)).abs() < 1e-3);
    }

    #[test]
    fn cancel_empties_the_ring_and_stops_a_streamed_move_where_it_is() {
        let t0 = Instant::now();
        let mut c = controller(t0);
        let start = c.sample(t0).tcp_in_workpiece;
        let p = start.translation.vector;
        let q = start.rotation.quaternion();
        reply(&mut c, "8 10 100 0 0 #", t0);
        for k in 1..=60 {
            let line = format!(
                "1 {:.3} {:.3} {:.3} {:.6} {:.6} {:.6} {:.6} #",
                p.x + k as f64,
                p.y,
                p.z,
                q.w,
                q.i,
                q.j,
                q.k
            );
            let expected = if k <= crate::ring::SLOTS {
                "1 1 BUFFER_OK"
            } else {
                "1 1 BUFFER_FULL"
            };
            assert_eq!(reply(&mut c, &line, t0), expected);
        }
        let t1 = t0 + Duration::from_millis(2050);
        let before = c.sample(t1);
        assert!(before.streaming);
        // 1 mm at 10 mm/s each: 20 done, the 21st under way.
        assert_eq!(c.snapshot().queued, crate::ring::SLOTS - 20);
        assert_eq!(reply(&mut c, "100 #", t1), "100 1 ");
        let later = c.sample(t1 + Duration::from_secs(3));
        assert!(!later.moving());
        assert_eq!(later.tcp_in_workpiece, before.tcp_in_workpiece);
        assert_eq!(c.snapshot().queued, 0);
        // The ring takes instructions again after a cancel, as the module does.
        assert_eq!(reply(&mut c, "94 0 #", t1), "94 1 BUFFER_OK");
    }

    #[test]
    fn joints_and_cartesian_replies_are_the_robot_pose() {
        let t0 = Instant::now();
        let mut c = controller(t0);
        let expected = c.sample(t0).tcp_in_workpiece;
        let text = reply(&mut c, "3 #", t0);
        let Some(Ok(Reply::Cartesian(pose))) = parse_reply(&Request::GetCartesian, text.as_bytes())
        else {
            panic!("{text}");
        };
        // Default tool and work object: get cartesian is T_T^W, to print resolution.
        assert!(
            (pose.translation.vector - expected.translation.vector).norm() < 0.01,
            "{text}"
        );
        assert!(pose.rotation.angle_to(&expected.rotation) < 3e-3);
        let text = reply(&mut c, "4 #", t0);
        let Some(Ok(Reply::Joints(j))) = parse_reply(&Request::GetJoints, text.as_bytes()) else {
            panic!("{text}");
        };
        for (a, b) in j.0.iter().zip(c.sample(t0).joints.to_degrees()) {
            assert!((a - b).abs() < 1e-4, "{text}");
        }
        // A tool 100 mm longer along its z: the TCP moves 100 mm along the tool axis.
        let tool = c.snapshot().tool * Isometry3::translation(0.0, 0.0, 100.0);
        let request = Request::SetTool(tool);
        let sent = String::from_utf8(request.encode().unwrap()).unwrap();
        assert_eq!(reply(&mut c, &sent, t0), "6 1 ");
        let text = reply(&mut c, "3 #", t0);
        let Some(Ok(Reply::Cartesian(longer))) =
            parse_reply(&Request::GetCartesian, text.as_bytes())
        else {
            panic!("{text}");
        };
        let along = expected.rotation * nalgebra::Vector3::z() * 100.0;
        assert!((longer.translation.vector - expected.translation.vector - along).norm() < 0.02);
    }

    #[test]
    fn the_job_runs_the_path_and_switches_the_laser_off_at_its_end() {
        let t0 = Instant::now();
        let mut c = controller(t0);
        let path = tool_path(None).unwrap();
        c.start_job(t0);
        let mid = c.sample(t0 + Duration::from_secs_f64(3.3));
        assert!(mid.moving() && mid.laser_on);
        assert!((mid.laser_power - 0.158).abs() < 1e-4);
        let io = c.snapshot();
        assert_eq!(io.group["GO_FL_PotenciaLaser1"], 10355.0);
        assert!(io.digital["TdoPStartStat"] && io.digital["Do_FL_RayoLaserEnc"]);
        // FK of the IK joints is the path pose.
        let target = path.pose_at(3.3);
        assert!(
            (mid.tcp_in_workpiece.translation.vector - target.translation.vector).norm() < 1e-6
        );
        assert!(mid.tcp_in_workpiece.rotation.angle_to(&target.rotation) < 1e-9);
        let end = c.sample(t0 + Duration::from_secs_f64(path.duration() + 0.01));
        assert_eq!(end.phase, Phase::Done);
        assert!(!end.laser_on && end.laser_power == 0.0);
        assert!(!c.snapshot().digital["TdoPStartStat"]);
        let last = path.pose_at(path.duration());
        assert!((end.tcp_in_workpiece.translation.vector - last.translation.vector).norm() < 1e-6);
    }

    #[test]
    fn cancel_stops_the_tool_where_it_is_and_leaves_the_laser_to_the_commands() {
        let t0 = Instant::now();
        let mut c = controller(t0);
        c.start_job(t0);
        let t1 = t0 + Duration::from_millis(2500);
        let before = c.sample(t1);
        assert_eq!(reply(&mut c, "100 #", t1), "100 1 ");
        let later = c.sample(t1 + Duration::from_secs(5));
        assert_eq!(later.phase, Phase::Cancelled);
        assert!(!later.moving());
        assert_eq!(later.tcp_in_workpiece, before.tcp_in_workpiece);
        assert_eq!(later.joints, before.joints);
        // Cancel does not switch the laser off (the module's trap leaves TdoLaserOn and
        // the group and analog outputs); the commands do.
        assert!(later.laser_on && later.laser_power > 0.0);
        assert!(!c.snapshot().digital["TdoPStartStat"]);
        // The old map's analog 0 is the powder disk on a stock controller: the power stays.
        assert_eq!(reply(&mut c, "86 0 0 #", t1), "86 1 BUFFER_OK");
        assert!(c.sample(t1 + Duration::from_millis(5500)).laser_power > 0.0);
        // The stock map's.
        assert_eq!(reply(&mut c, "85 1 0 #", t1), "85 1 BUFFER_OK");
        assert_eq!(reply(&mut c, "87 14 0 #", t1), "87 1 BUFFER_OK");
        assert_eq!(reply(&mut c, "87 18 0 #", t1), "87 1 BUFFER_OK");
        let off = c.sample(t1 + Duration::from_secs(6));
        assert!(!off.laser_on && off.laser_power == 0.0);
        assert_eq!(c.snapshot().group["GO_FL_PotenciaLaser1"], 0.0);
        // A cancelled job does not restart.
        c.start_job(t1);
        assert_eq!(
            c.sample(t1 + Duration::from_secs(7)).phase,
            Phase::Cancelled
        );
    }

    #[test]
    fn losing_the_client_runs_full_reset() {
        let t0 = Instant::now();
        let mut c = controller(t0);
        c.start_job(t0);
        reply(&mut c, "87 6 1 #", t0); // DoCossJet
        c.client_lost(t0 + Duration::from_secs(1), true);
        let s = c.snapshot();
        assert_eq!(s.sample.phase, Phase::Cancelled);
        assert!(!s.digital["DoCossJet"]);
        // The trap runs after FullReset and leaves doGTV_Stop at 0.
        assert!(!s.digital["doGTV_Stop"]);
        let mut kept = controller(t0);
        kept.start_job(t0);
        kept.client_lost(t0 + Duration::from_secs(1), false);
        assert_eq!(
            kept.sample(t0 + Duration::from_secs(2)).phase,
            Phase::Running
        );
    }

    #[test]
    fn an_unreachable_path_is_refused_at_start() {
        let mut config = Config::default();
        // The positioner 3 m further away than the robot reaches.
        config.cell.positioner_base.translation.x += 3000.0;
        let err = Controller::new(&config, tool_path(None).unwrap(), Instant::now()).unwrap_err();
        assert!(err.to_string().contains("not reachable"), "{err}");
    }
}
