//! robot-io's synchronous core: events in, actions out. No socket, no clock, no metric:
//! time arrives in the events, and [`crate::run`] carries the actions out.
//!
//! - [`Core`] takes a logger sample, a command from the bus, a command's outcome, a
//!   liveliness change and a tick. It answers with the state to publish, a sample to drop
//!   (and why), a command to queue, a fail-safe pause, a reply, a stale stream.
//! - [`Commands`] is the command task's book: the steps of a command, their outcome, and
//!   the replies of recent commands that a retry is answered from.
//!
//! The fail-safe ([`crate::watchdog`]) fires once per outage. A fail-safe pause the
//! controller did not carry out (its link was down, a step was refused) is raised again at
//! the next tick while the outage lasts, so a controller that comes back is paused then.

use std::collections::VecDeque;

use layerguard_abb::LoggerFormat;
use layerguard_geometry::{CellModel, Joints, PositionerAxes};
use layerguard_wire::msg::{CommandReply, Header, Pose, RobotCommand, RobotState, SafeCommand};
use nalgebra::Isometry3;

use crate::driver::Step;
use crate::state::RobotView;
use crate::watchdog::{FailSafeConfig, Watchdog};

/// The requester name of robot-io's own pauses.
pub const FAIL_SAFE: &str = "robot-io fail-safe";

/// Logger frames arrive every 20 ms: a longer gap than two of them is measured.
const GAP_NS: u64 = 2 * 20_000_000;

/// One logger sample ([`crate::driver::StateEvent::Sample`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Arrival, ns.
    pub received_ns: u64,
    /// Robot joints, degrees, when the frame has them.
    pub joints_deg: Option<[f64; 6]>,
    /// Positioner axes, degrees, when the frame has them.
    pub positioner_deg: Option<[f64; 2]>,
    /// TCP pose, when the frame carries it.
    pub tcp: Option<Isometry3<f64>>,
}

/// A command's outcome from the command task.
#[derive(Debug, Clone, PartialEq)]
pub struct Executed {
    /// The command.
    pub command: RobotCommand,
    /// The steps the controller acknowledged, in order.
    pub acked: Vec<Step>,
    /// Every step acknowledged.
    pub ok: bool,
    /// The controller's answers, or why a step failed.
    pub detail: String,
    /// When the last answer came, ns.
    pub done_ns: u64,
}

/// What [`crate::run`] does for the core.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Publish this state (its header's `stamp_ns` is the sample's arrival; the outbox
    /// numbers it). The stream is fresh again.
    Publish(RobotState),
    /// A logger frame not published.
    Drop {
        /// The metric label: `bad_joints` or `no_pose`.
        reason: &'static str,
        /// What was wrong, to log (none for a joints-only text frame).
        why: Option<String>,
    },
    /// The state stream had a gap longer than two logger periods.
    Gap {
        /// Its length, s.
        seconds: f64,
        /// Longer than `stale_after`: worth a log line.
        stale: bool,
    },
    /// Queue this command for the controller.
    Execute(RobotCommand),
    /// Queue this pause, robot-io's own: the analysis side is gone while the laser is on.
    /// When the queue is full, hand it back with [`Core::fail_safe_not_queued`].
    FailSafe(RobotCommand),
    /// Publish this reply (header stamp: `done_ns`).
    Reply {
        /// The reply.
        reply: CommandReply,
        /// The command, as a metric label.
        command: &'static str,
        /// From the command's stamp to its reply, s.
        seconds: f64,
    },
    /// No sample for longer than `stale_after`.
    Stale(String),
}

/// The core's settings.
#[derive(Debug, Clone)]
pub struct CoreConfig {
    /// Robot, positioner, work object and tool.
    pub cell: CellModel,
    /// The logger's frame format (the text logger alternates pose and joints frames).
    pub logger_format: LoggerFormat,
    /// Positioner axes when the frames carry none.
    pub fixed_axes: PositionerAxes,
    /// No sample for this long is a stale stream, ns.
    pub stale_after_ns: u64,
    /// Laser power reported while printing before robot-io set it, 0..=1.
    pub nominal_laser_power: f32,
    /// The fail-safe.
    pub fail_safe: FailSafeConfig,
}

/// The state robot-io keeps between events.
pub struct Core {
    cfg: CoreConfig,
    view: RobotView,
    watchdog: Watchdog,
    last_sample: Option<u64>,
    last_joints: Joints,
    /// A fail-safe pause handed back by a full queue, raised again at the next tick.
    fail_safe_waiting: Option<RobotCommand>,
    /// A fail-safe pause queued and not yet answered.
    fail_safe_in_flight: bool,
}

impl Core {
    /// A core started at `now_ns` (the fail-safe's grace counts from it).
    pub fn new(cfg: CoreConfig, now_ns: u64) -> Self {
        Self {
            view: RobotView::new(cfg.nominal_laser_power),
            watchdog: Watchdog::new(cfg.fail_safe.clone(), now_ns),
            last_sample: None,
            last_joints: Joints::ZERO,
            fail_safe_waiting: None,
            fail_safe_in_flight: false,
            cfg,
        }
    }

    /// The laser as robot-io knows it.
    pub fn laser_on(&self) -> bool {
        self.view.laser_on()
    }

    /// A logger sample.
    pub fn on_sample(&mut self, s: &Sample) -> Vec<Action> {
        let mut out = Vec::new();
        if let Some(prev) = self.last_sample {
            let gap = s.received_ns.saturating_sub(prev);
            if gap > GAP_NS {
                out.push(Action::Gap {
                    seconds: gap as f64 * 1e-9,
                    stale: gap > self.cfg.stale_after_ns,
                });
            }
        }
        let bad = |why: String| Action::Drop {
            reason: "bad_joints",
            why: Some(why),
        };
        if let Some(j) = s.joints_deg {
            match Joints::from_degrees(j) {
                Ok(joints) => self.last_joints = joints,
                Err(e) => {
                    out.push(bad(e.to_string()));
                    return out;
                }
            }
            self.view.push_joints(self.last_joints.0);
        }
        let axes = match s
            .positioner_deg
            .map(|[b, c]| PositionerAxes::from_degrees(b, c))
        {
            Some(Ok(a)) => a,
            Some(Err(e)) => {
                out.push(bad(e.to_string()));
                return out;
            }
            None => self.cfg.fixed_axes,
        };
        // The open_abb text logger alternates pose and joints frames: publish on the pose
        // frames, carrying the latest joints.
        let pose = match (s.tcp, s.joints_deg.is_some(), self.cfg.logger_format) {
            (Some(p), _, _) => p,
            (None, true, LoggerFormat::Raw) => {
                self.cfg.cell.tcp_in_workpiece(&self.last_joints, &axes)
            }
            _ => {
                out.push(Action::Drop {
                    reason: "no_pose",
                    why: None,
                });
                return out;
            }
        };
        self.last_sample = Some(s.received_ns);
        out.push(Action::Publish(RobotState {
            header: Header {
                stamp_ns: s.received_ns,
                seq: 0,
            },
            joints: self.last_joints.0,
            positioner: s.positioner_deg.map(|_| [axes.tilt, axes.turn]),
            tcp: Pose::from(&pose),
            motion: self.view.motion(),
            laser_on: self.view.laser_on(),
            laser_power: self.view.laser_power(),
        }));
        out
    }

    /// A command from the bus: queued as it is (the command task checks for retries).
    pub fn on_command(&mut self, cmd: RobotCommand) -> Vec<Action> {
        vec![Action::Execute(cmd)]
    }

    /// A command's outcome: what the controller acknowledged is now so, and the reply goes
    /// out. A fail-safe pause that failed is raised again at the next tick.
    pub fn on_executed(&mut self, done: Executed) -> Vec<Action> {
        for step in &done.acked {
            match step {
                Step::LaserPowerZero => self.view.power_zeroed(),
                Step::LaserOff => self.view.laser_switched_off(),
                Step::StopMotion => self.view.motion_stopped(),
            }
        }
        if done.command.requester == FAIL_SAFE {
            self.fail_safe_in_flight = false;
            if !done.ok {
                self.watchdog.rearm();
            }
        }
        let seconds = done.done_ns.saturating_sub(done.command.header.stamp_ns) as f64 * 1e-9;
        vec![Action::Reply {
            command: command_label(done.command.command),
            seconds,
            reply: CommandReply {
                header: Header {
                    stamp_ns: done.done_ns,
                    seq: 0,
                },
                command_id: done.command.id,
                requester: done.command.requester,
                ok: done.ok,
                detail: done.detail,
            },
        }]
    }

    /// A liveliness token came or went.
    pub fn on_liveliness(&mut self, service: &str, alive: bool, now_ns: u64) {
        self.watchdog.on_liveliness(service, alive, now_ns);
    }

    /// The fail-safe pause of the last [`Action::FailSafe`] found the queue full.
    pub fn fail_safe_not_queued(&mut self, cmd: RobotCommand) {
        self.fail_safe_waiting = Some(cmd);
        self.fail_safe_in_flight = false;
    }

    /// The periodic check (every 20 ms): the fail-safe, and a stale stream.
    pub fn tick(&mut self, now_ns: u64) -> Vec<Action> {
        let mut out = Vec::new();
        if !self.fail_safe_in_flight {
            let cmd = match self.watchdog.check(now_ns, self.view.laser_on()) {
                Some(reason) => Some(RobotCommand {
                    header: Header {
                        stamp_ns: now_ns,
                        seq: 0,
                    },
                    id: now_ns,
                    requester: FAIL_SAFE.to_owned(),
                    command: SafeCommand::Pause,
                    reason,
                }),
                None => self.fail_safe_waiting.take(),
            };
            if let Some(cmd) = cmd {
                self.fail_safe_waiting = None;
                self.fail_safe_in_flight = true;
                out.push(Action::FailSafe(cmd));
            }
        }
        if let Some(t) = self.last_sample
            && now_ns.saturating_sub(t) > self.cfg.stale_after_ns
        {
            out.push(Action::Stale(format!(
                "robot state stale: no sample for more than {} ms",
                self.cfg.stale_after_ns / 1_000_000
            )));
        }
        out
    }
}

/// A command as a metric label.
pub fn command_label(c: SafeCommand) -> &'static str {
    match c {
        SafeCommand::LaserPowerZero => "laserpowerzero",
        SafeCommand::LaserOff => "laseroff",
        SafeCommand::StopMotion => "stopmotion",
        SafeCommand::Pause => "pause",
    }
}

/// The steps of a command, in order.
pub fn steps(command: SafeCommand) -> &'static [Step] {
    match command {
        SafeCommand::LaserPowerZero => &[Step::LaserPowerZero],
        SafeCommand::LaserOff => &[Step::LaserOff],
        SafeCommand::StopMotion => &[Step::StopMotion],
        SafeCommand::Pause => &[Step::LaserPowerZero, Step::LaserOff, Step::StopMotion],
    }
}

/// How long a done command's reply answers its retries, ns.
const DEDUP_TTL_NS: u64 = 10_000_000_000;
/// Done commands remembered at most.
const DEDUP_MAX: usize = 32;

/// The command task's book: the replies of recent commands that succeeded. A retry of the
/// same command (same id, requester and kind, within 10 s) is answered from here. A
/// command of another kind never is: a spoofed stop with a pause's id cannot stand in for
/// the pause.
#[derive(Default)]
pub struct Commands {
    recent: VecDeque<Executed>,
}

impl Commands {
    /// The answer to `cmd` when it is a retry of a command done recently.
    pub fn answered(&mut self, cmd: &RobotCommand, now_ns: u64) -> Option<Executed> {
        self.recent
            .retain(|r| now_ns.saturating_sub(r.done_ns) < DEDUP_TTL_NS);
        let r = self.recent.iter().find(|r| {
            r.command.id == cmd.id
                && r.command.requester == cmd.requester
                && r.command.command == cmd.command
        })?;
        Some(Executed {
            command: cmd.clone(),
            acked: Vec::new(),
            ok: true,
            detail: r.detail.clone(),
            done_ns: now_ns,
        })
    }

    /// The outcome of `cmd` from each step's result (every step was tried: each makes the
    /// cell safer on its own), remembered when it succeeded.
    pub fn outcome(
        &mut self,
        cmd: RobotCommand,
        results: Vec<(Step, Result<String, String>)>,
        now_ns: u64,
    ) -> Executed {
        let mut acked = Vec::new();
        let mut parts = Vec::new();
        for (step, r) in results {
            match r {
                Ok(text) => {
                    acked.push(step);
                    parts.push(text);
                }
                Err(e) => parts.push(format!("{step:?}: {e}")),
            }
        }
        let ok = acked.len() == steps(cmd.command).len();
        let done = Executed {
            command: cmd,
            acked,
            ok,
            detail: parts.join("; "),
            done_ns: now_ns,
        };
        if ok {
            self.recent.push_back(done.clone());
            if self.recent.len() > DEDUP_MAX {
                self.recent.pop_front();
            }
        }
        done
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;
    const WATCHED: [&str; 3] = ["cleaning", "inspector", "alerting"];

    fn core() -> Core {
        Core::new(
            CoreConfig {
                cell: CellModel::beam_down(),
                logger_format: LoggerFormat::Raw,
                fixed_axes: PositionerAxes::from_degrees(0.0, 0.0).expect("axes"),
                stale_after_ns: S / 5,
                nominal_laser_power: 0.158,
                fail_safe: FailSafeConfig::default(),
            },
            0,
        )
    }

    /// A raw logger frame at `t` with joint 1 at `deg`.
    fn frame(t: u64, deg: f64) -> Sample {
        Sample {
            received_ns: t,
            joints_deg: Some([deg, 10.0, 20.0, 0.0, 30.0, 0.0]),
            positioner_deg: None,
            tcp: None,
        }
    }

    fn published(actions: &[Action]) -> Option<&RobotState> {
        actions.iter().find_map(|a| match a {
            Action::Publish(s) => Some(s),
            _ => None,
        })
    }

    fn fail_safes(actions: &[Action]) -> Vec<&RobotCommand> {
        actions
            .iter()
            .filter_map(|a| match a {
                Action::FailSafe(c) => Some(c),
                _ => None,
            })
            .collect()
    }

    /// Frames every 20 ms from `from` to `to`, the robot moving (`moving`) or standing.
    fn stream(core: &mut Core, from: u64, to: u64, moving: bool) -> Vec<Action> {
        let mut out = Vec::new();
        let mut t = from;
        while t <= to {
            let deg = if moving { t as f64 * 1e-9 } else { 0.0 };
            out.extend(core.on_sample(&frame(t, deg)));
            out.extend(core.tick(t));
            t += S / 50;
        }
        out
    }

    fn executed(cmd: &RobotCommand, ok: bool, done_ns: u64) -> Executed {
        let all = steps(cmd.command).to_vec();
        Executed {
            command: cmd.clone(),
            acked: if ok { all } else { Vec::new() },
            ok,
            detail: if ok { "OK" } else { "controller unreachable" }.into(),
            done_ns,
        }
    }

    /// The fail-safe over every combination of laser on/off, within or after the start-up
    /// grace, the analysis side's tokens present or gone, and the controller's command link
    /// up or down (a pause over a down link fails, and is raised again while the outage
    /// lasts; over an up link it is raised once).
    #[test]
    fn the_fail_safe_table() {
        for laser in [true, false] {
            for after_grace in [true, false] {
                for tokens in [true, false] {
                    for link_up in [true, false] {
                        let case = format!(
                            "laser {laser}, after grace {after_grace}, tokens {tokens}, link up {link_up}"
                        );
                        let mut c = core();
                        for w in WATCHED {
                            c.on_liveliness(w, true, S / 10);
                        }
                        // The outage starts at 2 s (within the 15 s grace) or at 20 s.
                        let start = if after_grace { 20 * S } else { 2 * S };
                        let mut out = stream(&mut c, S, start, laser);
                        assert!(fail_safes(&out).is_empty(), "{case}: before the outage");
                        if !tokens {
                            c.on_liveliness("inspector", false, start);
                        }
                        out = stream(&mut c, start, start + 3 * S, laser);
                        let pauses = fail_safes(&out);
                        let due = laser && after_grace && !tokens;
                        assert_eq!(pauses.len(), usize::from(due), "{case}");
                        let Some(&pause) = pauses.first() else {
                            continue;
                        };
                        assert_eq!(pause.command, SafeCommand::Pause, "{case}");
                        assert_eq!(pause.requester, FAIL_SAFE, "{case}");
                        assert!(pause.reason.contains("inspector"), "{case}");
                        let t = start + 3 * S;
                        let reply = c.on_executed(executed(pause, link_up, t));
                        assert!(
                            matches!(&reply[..], [Action::Reply { reply, command: "pause", .. }]
                                if reply.ok == link_up && reply.command_id == pause.id),
                            "{case}: {reply:?}"
                        );
                        // After the pause went through, the laser is off and the robot
                        // stopped: nothing more. Over a down link, it is raised again.
                        let again = c.tick(t + S / 50);
                        assert_eq!(fail_safes(&again).len(), usize::from(!link_up), "{case}");
                        assert_eq!(c.laser_on(), !link_up, "{case}");
                    }
                }
            }
        }
    }

    #[test]
    fn the_fail_safe_rearms_when_every_watched_service_is_back() {
        let mut c = core();
        for w in WATCHED {
            c.on_liveliness(w, true, S);
        }
        stream(&mut c, S, 20 * S, true);
        c.on_liveliness("alerting", false, 20 * S);
        let first = stream(&mut c, 20 * S, 22 * S, true);
        let pause = fail_safes(&first)[0].clone();
        c.on_executed(executed(&pause, true, 22 * S));
        // The operator resumes the print (the robot moves again: the laser is taken on),
        // alerting is still gone: once per outage.
        assert!(fail_safes(&stream(&mut c, 22 * S, 24 * S, true)).is_empty());
        c.on_liveliness("alerting", true, 24 * S);
        c.on_liveliness("cleaning", false, 25 * S);
        let second = stream(&mut c, 25 * S, 27 * S, true);
        assert_eq!(fail_safes(&second).len(), 1, "a new outage");
        assert!(fail_safes(&second)[0].reason.contains("cleaning"));
    }

    #[test]
    fn a_fail_safe_pause_a_full_queue_refused_is_raised_at_the_next_tick() {
        let mut c = core();
        let out = stream(&mut c, S, 17 * S, true);
        let pause = fail_safes(&out)[0].clone();
        c.fail_safe_not_queued(pause.clone());
        let again = c.tick(17 * S + S / 50);
        assert_eq!(
            fail_safes(&again),
            vec![&pause],
            "the same pause, once more"
        );
        assert!(fail_safes(&c.tick(17 * S + S / 25)).is_empty(), "in flight");
    }

    #[test]
    fn a_raw_frame_publishes_the_pose_from_the_joints_and_bad_frames_are_dropped() {
        let mut c = core();
        let out = c.on_sample(&frame(S, 5.0));
        let s = published(&out).expect("published");
        assert_eq!(s.header.stamp_ns, S);
        let expect = CellModel::beam_down().tcp_in_workpiece(
            &Joints::from_degrees([5.0, 10.0, 20.0, 0.0, 30.0, 0.0]).expect("joints"),
            &PositionerAxes::from_degrees(0.0, 0.0).expect("axes"),
        );
        assert_eq!(s.tcp, Pose::from(&expect));
        assert_eq!(s.positioner, None);

        let nan = Sample {
            joints_deg: Some([f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0]),
            ..frame(2 * S, 0.0)
        };
        let out = c.on_sample(&nan);
        assert!(published(&out).is_none());
        assert!(out.iter().any(|a| matches!(
            a,
            Action::Drop {
                reason: "bad_joints",
                why: Some(_)
            }
        )));
        let bad_axes = Sample {
            positioner_deg: Some([f64::INFINITY, 0.0]),
            ..frame(2 * S, 0.0)
        };
        assert!(c.on_sample(&bad_axes).iter().any(|a| matches!(
            a,
            Action::Drop {
                reason: "bad_joints",
                ..
            }
        )));
        let nothing = Sample {
            joints_deg: None,
            ..frame(2 * S, 0.0)
        };
        assert!(c.on_sample(&nothing).iter().any(|a| matches!(
            a,
            Action::Drop {
                reason: "no_pose",
                why: None
            }
        )));
    }

    #[test]
    fn a_gap_is_measured_and_a_silent_stream_is_stale() {
        let mut c = core();
        assert!(
            c.tick(S).is_empty(),
            "no sample yet: not stale, only waiting"
        );
        c.on_sample(&frame(S, 0.0));
        assert!(c.tick(S + S / 10).is_empty());
        assert!(matches!(&c.tick(S + S / 4)[..], [Action::Stale(why)] if why.contains("200 ms")));
        let out = c.on_sample(&frame(2 * S, 0.0));
        assert!(
            out.contains(&Action::Gap {
                seconds: 1.0,
                stale: true
            }),
            "{out:?}"
        );
        let out = c.on_sample(&frame(2 * S + S / 20, 0.0));
        assert!(
            out.contains(&Action::Gap {
                seconds: 0.05,
                stale: false
            }),
            "{out:?}"
        );
        assert!(
            !c.on_sample(&frame(2 * S + S / 20 + S / 50, 0.0))
                .iter()
                .any(|a| matches!(a, Action::Gap { .. }))
        );
    }

    #[test]
    fn acknowledged_steps_change_the_reported_state() {
        let mut c = core();
        stream(&mut c, S, 2 * S, true);
        assert!(c.laser_on(), "moving while printing: taken on");
        let cmd = RobotCommand {
            header: Header {
                stamp_ns: 2 * S,
                seq: 0,
            },
            id: 7,
            requester: "alerting".into(),
            command: SafeCommand::LaserPowerZero,
            reason: "bulge".into(),
        };
        assert_eq!(
            c.on_command(cmd.clone()),
            vec![Action::Execute(cmd.clone())]
        );
        let out = c.on_executed(executed(&cmd, true, 2 * S + S / 100));
        let [
            Action::Reply {
                reply,
                command,
                seconds,
            },
        ] = &out[..]
        else {
            panic!("{out:?}");
        };
        assert_eq!(
            (reply.command_id, reply.ok, *command),
            (7, true, "laserpowerzero")
        );
        assert!((seconds - 0.01).abs() < 1e-9);
        let s = c.on_sample(&frame(2 * S + S / 50, 3.0));
        let s = published(&s).expect("published");
        assert_eq!(s.laser_power, 0.0);
        assert!(s.laser_on, "only the power was zeroed");
    }

    #[test]
    fn a_retry_is_answered_from_the_book_but_not_a_command_of_another_kind() {
        let mut book = Commands::default();
        let pause = RobotCommand {
            header: Header {
                stamp_ns: S,
                seq: 0,
            },
            id: 9,
            requester: "alerting".into(),
            command: SafeCommand::Pause,
            reason: "dent".into(),
        };
        assert!(book.answered(&pause, S).is_none());
        let results = steps(SafeCommand::Pause)
            .iter()
            .map(|&s| (s, Ok(format!("{s:?} OK"))))
            .collect();
        let done = book.outcome(pause.clone(), results, S);
        assert!(done.ok && done.acked.len() == 3, "{done:?}");
        let retry = book.answered(&pause, 2 * S).expect("a retry");
        assert!(retry.ok && retry.acked.is_empty() && retry.detail == done.detail);
        let spoof = RobotCommand {
            command: SafeCommand::StopMotion,
            ..pause.clone()
        };
        assert!(book.answered(&spoof, 2 * S).is_none(), "another kind");
        assert!(
            book.answered(&pause, 12 * S).is_none(),
            "forgotten after 10 s"
        );

        let failed = book.outcome(
            pause.clone(),
            vec![
                (Step::LaserPowerZero, Ok("OK".into())),
                (Step::LaserOff, Err("controller refused: 9".into())),
                (Step::StopMotion, Ok("OK".into())),
            ],
            13 * S,
        );
        assert!(!failed.ok && failed.acked == [Step::LaserPowerZero, Step::StopMotion]);
        assert!(failed.detail.contains("LaserOff: controller refused"));
        assert!(
            book.answered(&pause, 13 * S).is_none(),
            "a failure is not remembered"
        );
    }
}
