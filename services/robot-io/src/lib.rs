//! layerguard-robot-io: the robot driver of the paper as a service. It is a TCP client of
//! the servers running inside the robot controller: it publishes the robot state
//! (`robot/state`: joints, positioner axes, TCP pose in the workpiece frame, motion and
//! laser state, acquisition time) and executes the safe commands of `robot/command` —
//! laser power to 0, laser off, stop motion — answering each on `robot/reply` only after the
//! controller replied OK to every step. No other command exists on the wire
//! (`layerguard_wire::msg::SafeCommand`): nothing on Zenoh can switch the laser on or resume.
//!
//! Layout:
//! - [`driver`]: the two driver traits and the OpenLMD/open_abb implementation.
//! - [`io_map`]: the commands each safe action sends, checked safe at start.
//! - [`state`]: motion and laser state derived from frames and acknowledged commands.
//! - [`run`]: the service. The state stream reconnects with backoff; a gap is logged and
//!   measured (`state_gap_seconds`), and no pose is published while the stream is down, so
//!   nothing downstream ever sees a guessed pose. No sample for longer than
//!   `controller.stale_after_ms` turns `/health` unhealthy. Commands run on their own task
//!   so a slow controller never holds up the state stream.

pub mod driver;
pub mod io_map;
pub mod state;
pub mod watchdog;

use std::collections::VecDeque;
use std::time::Duration;

use anyhow::Context;
use layerguard_abb::LoggerFormat;
use layerguard_abb::client::{Backoff, ClientOptions};
use layerguard_geometry::{Cell, Joints, PositionerAxes};
use layerguard_runtime::net::Flow;
use layerguard_runtime::{HasRuntime, Inbox, LivelinessWatch, Outbox, RuntimeConfig, Service};
use layerguard_wire::msg::{CommandReply, Pose, RobotCommand, RobotState, SafeCommand};
use layerguard_wire::now_ns;
use serde::Deserialize;
use tokio::sync::mpsc;

use driver::{AbbCommands, AbbState, CommandSink, StateEvent, StateSource, Step};
use io_map::{IoMap, IoMapConfig};
use state::RobotView;
use watchdog::{FailSafeConfig, Watchdog};

/// Service name.
pub const NAME: &str = "robot-io";

/// Where the controller is.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// Controller address (default `127.0.0.1`; an IRC5 is often `192.168.125.1`).
    pub address: String,
    /// Command server port (`SERVER_command.mod`, default 5000).
    pub command_port: u16,
    /// Logger port (`LOGGER_raw.mod`, default 5001).
    pub logger_port: u16,
    /// Logger frame format: `raw` (OpenLMD, default) or `text` (open_abb).
    pub logger_format: LoggerFormat,
    /// TCP connect timeout, ms (default 2500).
    pub connect_timeout_ms: u64,
    /// Reply timeout of one request, ms (default 2000).
    pub reply_timeout_ms: u64,
    /// First reconnection delay, ms (default 100); it doubles up to `backoff_max_ms`.
    pub backoff_initial_ms: u64,
    /// Longest reconnection delay, ms (default 5000).
    pub backoff_max_ms: u64,
    /// No state sample for this long makes the service unhealthy, ms (default 200: ten
    /// logger periods).
    pub stale_after_ms: u64,
    /// Give the logger connection up and reconnect after this long without a byte, ms
    /// (default 1000: 50 frames; a half-open link after a controller power cycle).
    pub logger_silence_ms: u64,
    /// Interval of the command-channel keep-alive (ping), ms (default 2000).
    pub keep_alive_ms: u64,
    /// Positioner axes `[eax_b, eax_c]` in degrees when the frames carry none (default 0, 0).
    pub positioner_deg: [f64; 2],
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            address: "127.0.0.1".into(),
            command_port: 5000,
            logger_port: 5001,
            logger_format: LoggerFormat::Raw,
            connect_timeout_ms: 2500,
            reply_timeout_ms: 2000,
            backoff_initial_ms: 100,
            backoff_max_ms: 5000,
            stale_after_ms: 200,
            logger_silence_ms: 1000,
            keep_alive_ms: 2000,
            positioner_deg: [0.0, 0.0],
        }
    }
}

impl ControllerConfig {
    /// Every duration must be > 0 (a zero keep-alive or timeout would stop the command task
    /// or fail every request) and the positioner axes finite.
    pub fn check(&self) -> anyhow::Result<()> {
        for (field, ms) in [
            ("connect_timeout_ms", self.connect_timeout_ms),
            ("reply_timeout_ms", self.reply_timeout_ms),
            ("backoff_initial_ms", self.backoff_initial_ms),
            ("backoff_max_ms", self.backoff_max_ms),
            ("stale_after_ms", self.stale_after_ms),
            ("logger_silence_ms", self.logger_silence_ms),
            ("keep_alive_ms", self.keep_alive_ms),
        ] {
            if ms == 0 {
                anyhow::bail!("controller.{field} = 0: it must be at least 1 ms");
            }
        }
        if self.backoff_initial_ms > self.backoff_max_ms {
            anyhow::bail!(
                "controller.backoff_initial_ms = {} is more than backoff_max_ms = {}",
                self.backoff_initial_ms,
                self.backoff_max_ms
            );
        }
        if !self.positioner_deg.iter().all(|d| d.is_finite()) {
            anyhow::bail!(
                "controller.positioner_deg = {:?} must be finite",
                self.positioner_deg
            );
        }
        Ok(())
    }
}

/// The controller's IO tables (the signal names of the RAPID command server's tables: a
/// request names an output by its index in the table). Default: the stock OpenLMD
/// `SERVER_command.mod`'s.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IoConfig {
    /// Table of code 85 (force group output), in order.
    pub group_outputs: Vec<String>,
    /// Table of code 86 (force analog output), in order.
    pub analog_outputs: Vec<String>,
    /// Table of code 87 (force digital output), in order.
    pub digital_outputs: Vec<String>,
    /// Laser power reported while printing before robot-io set it, 0..=1 (default 0.158:
    /// 950 W of a 6 kW source).
    pub nominal_laser_power: f32,
}

impl IoConfig {
    /// Each table non-empty with distinct names, and the nominal power within 0..=1.
    pub fn check(&self) -> anyhow::Result<()> {
        for (field, table) in [
            ("group_outputs", &self.group_outputs),
            ("analog_outputs", &self.analog_outputs),
            ("digital_outputs", &self.digital_outputs),
        ] {
            if table.is_empty() || table.len() > 256 {
                anyhow::bail!("io.{field} has {} entries, must have 1 to 256", table.len());
            }
            for (i, name) in table.iter().enumerate() {
                if name.trim().is_empty() || table[..i].contains(name) {
                    anyhow::bail!("io.{field} entry {i} ({name:?}) is empty or named twice");
                }
            }
        }
        if !(0.0..=1.0).contains(&self.nominal_laser_power) {
            anyhow::bail!(
                "io.nominal_laser_power = {} must be within 0 and 1",
                self.nominal_laser_power
            );
        }
        Ok(())
    }
}

impl Default for IoConfig {
    fn default() -> Self {
        use layerguard_abb::io;
        Self {
            group_outputs: io::names(&io::GROUP_OUTPUTS),
            analog_outputs: io::names(&io::ANALOG_OUTPUTS),
            digital_outputs: io::names(&io::DIGITAL_OUTPUTS),
            nominal_laser_power: 0.158,
        }
    }
}

/// Service config (`deploy/config/robot-io.toml` documents every key).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Shared runtime section.
    pub runtime: RuntimeConfig,
    /// The controller.
    pub controller: ControllerConfig,
    /// Its IO tables.
    pub io: IoConfig,
    /// The commands of each safe action (default: the stock OpenLMD map).
    pub io_map: IoMapConfig,
    /// Robot, positioner, work object and tool: `T_T^W` is computed from the joints with it.
    /// Default [`Cell::beam_down`], the simulated cell's.
    pub cell: Cell,
    /// The edge box's own fail-safe pause.
    pub fail_safe: FailSafeConfig,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            runtime: RuntimeConfig::default(),
            controller: ControllerConfig::default(),
            io: IoConfig::default(),
            io_map: IoMapConfig::default(),
            cell: Cell::beam_down(),
            fail_safe: FailSafeConfig::default(),
        }
    }
}

impl HasRuntime for Config {
    fn runtime_mut(&mut self) -> &mut RuntimeConfig {
        &mut self.runtime
    }

    fn check(&self) -> anyhow::Result<()> {
        self.controller.check()?;
        self.io.check()?;
        self.fail_safe.check()?;
        IoMap::new(&self.io_map, &self.io)
            .map(drop)
            .context("the IO map is refused")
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

/// A command's outcome from the command task.
struct Executed {
    command: RobotCommand,
    acked: Vec<Step>,
    ok: bool,
    detail: String,
    done_ns: u64,
}

/// Runs the service until shutdown.
pub async fn run(svc: Service, cfg: Config) -> anyhow::Result<()> {
    let c = &cfg.controller;
    let io_map = IoMap::new(&cfg.io_map, &cfg.io).context("the IO map is refused")?;
    for (action, commands) in [
        ("laser power 0", &io_map.laser_power_zero),
        ("laser off", &io_map.laser_off),
        ("stop", &io_map.stop),
    ] {
        let each: Vec<String> = commands
            .iter()
            .map(|c| format!("{} ({})", c.text, c.target))
            .collect();
        tracing::info!("Safe action {action}: {}.", each.join(", "));
    }
    let backoff = Backoff {
        initial: Duration::from_millis(c.backoff_initial_ms),
        max: Duration::from_millis(c.backoff_max_ms),
    };
    let options = ClientOptions {
        connect_timeout: Duration::from_millis(c.connect_timeout_ms),
        reply_timeout: Duration::from_millis(c.reply_timeout_ms),
    };
    let mut source = AbbState::new(
        format!("{}:{}", c.address, c.logger_port),
        c.logger_format,
        backoff,
        options.connect_timeout,
        Duration::from_millis(c.logger_silence_ms),
    );
    let sink = AbbCommands::new(format!("{}:{}", c.address, c.command_port), options, io_map);
    let fixed_axes = PositionerAxes::from_degrees(c.positioner_deg[0], c.positioner_deg[1])?;
    let stale_after = Duration::from_millis(c.stale_after_ms);

    let m = &svc.metrics;
    let samples = m.counter("state_samples_total", "State samples published.")?;
    let bad = m.counter_vec(
        "state_rejected_total",
        "State frames not published, by reason.",
        &["reason"],
    )?;
    let reconnects = m.counter(
        "logger_connections_total",
        "Connections made to the controller's logger.",
    )?;
    let disconnects = m.counter(
        "logger_disconnects_total",
        "Logger connections lost or refused.",
    )?;
    let gap_hist = m.histogram(
        "state_gap_seconds",
        "Gaps in the state stream longer than two logger periods.",
        &[0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0],
    )?;
    let stale = m.gauge(
        "state_stale",
        "1 while no state sample arrived within stale_after_ms.",
    )?;
    let commands = m.counter_vec(
        "commands_total",
        "Commands executed, by command and result.",
        &["command", "result"],
    )?;
    let command_time = m.histogram(
        "command_seconds",
        "From a command's arrival to its reply.",
        &[],
    )?;
    let motion_gauge = m.gauge("moving", "1 while the robot moves.")?;
    let laser_gauge = m.gauge("laser_on", "Laser-on output as robot-io knows it.")?;
    for r in ["bad_joints", "no_pose"] {
        bad.with_label_values(&[r]);
    }

    let mut inbox = Inbox::<RobotCommand>::declare(
        &svc.session,
        svc.cell.robot_command(),
        64,
        m,
        "robot_command",
    )
    .await?;
    let mut states = Outbox::<RobotState>::declare(
        &svc.session,
        svc.cell.robot_state(),
        Flow::Data,
        m,
        "robot_state",
    )
    .await?;
    let mut replies = Outbox::<CommandReply>::declare(
        &svc.session,
        svc.cell.robot_reply(),
        Flow::Control,
        m,
        "robot_reply",
    )
    .await?;

    let (cmd_tx, cmd_rx) = mpsc::channel::<RobotCommand>(64);
    // A fail-safe pause not yet queued (the queue was full).
    let mut failsafe_waiting: Option<RobotCommand> = None;
    let mut failsafe_told = false;
    let (done_tx, mut done_rx) = mpsc::unbounded_channel::<Executed>();
    let keep_alive = Duration::from_millis(c.keep_alive_ms);
    let mut command_task = tokio::spawn(command_loop(
        sink,
        cmd_rx,
        done_tx,
        keep_alive,
        svc.shutdown.clone(),
    ));

    let failsafe_pauses = m.counter(
        "failsafe_pauses_total",
        "Pauses robot-io made on its own: the analysis side was gone.",
    )?;
    let mut liveliness = LivelinessWatch::declare(&svc.session, &svc.cell).await?;
    if !cfg.fail_safe.enabled {
        tracing::warn!(
            "The fail-safe is off ([fail_safe] enabled = false): a cut link to the analysis side does not pause the robot."
        );
    }
    let mut watchdog = Watchdog::new(cfg.fail_safe.clone(), now_ns());

    let mut view = RobotView::new(cfg.io.nominal_laser_power);
    let mut last_sample: Option<u64> = None;
    let mut last_joints = Joints::ZERO;
    let mut stale_tick = tokio::time::interval(Duration::from_millis(20));
    stale_tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    svc.health.set_problem("no robot state yet");

    loop {
        tokio::select! {
            _ = svc.shutdown.wait() => break,
            // The command task ends only at shutdown. Before it, it died (a panic): no
            // pause can reach the controller any more, so robot-io must not go on looking
            // healthy. It exits; its token goes (alerting sees robot-io down) and the
            // supervisor restarts it.
            ended = &mut command_task => {
                if svc.shutdown.is_triggered() {
                    return Ok(());
                }
                let why = match ended {
                    Ok(()) => "it returned".to_owned(),
                    Err(e) => e.to_string(),
                };
                let problem = format!("the command task stopped ({why}): no pause can reach the controller");
                svc.health.set_problem(problem.clone());
                anyhow::bail!(problem);
            }
            ev = source.next() => match ev {
                StateEvent::Connected(peer) => {
                    reconnects.inc();
                    tracing::info!("Connected to the controller's logger at {peer}.");
                }
                StateEvent::Disconnected(why) => {
                    disconnects.inc();
                    tracing::warn!("Robot state stream down: {why}.");
                }
                StateEvent::Skipped(bytes) => tracing::warn!("Skipped logger bytes to resynchronise: {bytes}."),
                StateEvent::Sample { received_ns, joints_deg, positioner_deg, tcp } => {
                    if let Some(prev) = last_sample {
                        let gap = received_ns.saturating_sub(prev);
                        if gap > 2 * 20_000_000 {
                            gap_hist.observe(gap as f64 * 1e-9);
                        }
                        if gap > stale_after.as_nanos() as u64 {
                            tracing::warn!("Robot state resumed after a gap of {} ms.", gap / 1_000_000);
                        }
                    }
                    if let Some(j) = joints_deg {
                        match Joints::from_degrees(j) {
                            Ok(joints) => last_joints = joints,
                            Err(e) => {
                                bad.with_label_values(&["bad_joints"]).inc();
                                tracing::warn!("Dropped a logger frame: {e}.");
                                continue;
                            }
                        }
                        view.push_joints(last_joints.0);
                    }
                    let axes = match positioner_deg.map(|[b, c]| PositionerAxes::from_degrees(b, c)) {
                        Some(Ok(a)) => a,
                        Some(Err(e)) => {
                            bad.with_label_values(&["bad_joints"]).inc();
                            tracing::warn!("Dropped a logger frame: {e}.");
                            continue;
                        }
                        None => fixed_axes,
                    };
                    // The open_abb text logger alternates pose and joints frames: publish on
                    // the pose frames, carrying the latest joints.
                    let pose = match (tcp, joints_deg.is_some(), cfg.controller.logger_format) {
                        (Some(p), _, _) => p,
                        (None, true, LoggerFormat::Raw) => cfg.cell.tcp_in_workpiece(&last_joints, &axes),
                        _ => {
                            bad.with_label_values(&["no_pose"]).inc();
                            continue;
                        }
                    };
                    last_sample = Some(received_ns);
                    let positioner = positioner_deg.map(|_| [axes.tilt, axes.turn]);
                    let msg = RobotState {
                        header: states.header(received_ns),
                        joints: last_joints.0,
                        positioner,
                        tcp: Pose::from(&pose),
                        motion: view.motion(),
                        laser_on: view.laser_on(),
                        laser_power: view.laser_power(),
                    };
                    states.put(&msg).await?;
                    samples.inc();
                    motion_gauge.set(i64::from(msg.motion == layerguard_wire::msg::Motion::Moving));
                    laser_gauge.set(i64::from(msg.laser_on));
                    stale.set(0);
                    svc.health.set_ok();
                }
            },
            cmd = inbox.recv() => {
                if cmd_tx.try_send(cmd).is_err() {
                    tracing::error!("Too many commands waiting for the controller; one was not executed.");
                }
            }
            Some(done) = done_rx.recv() => {
                for step in &done.acked {
                    match step {
                        Step::LaserPowerZero => view.power_zeroed(),
                        Step::LaserOff => view.laser_switched_off(),
                        Step::StopMotion => view.motion_stopped(),
                    }
                }
                let label = format!("{:?}", done.command.command).to_lowercase();
                commands.with_label_values(&[label.as_str(), if done.ok { "ok" } else { "failed" }]).inc();
                command_time.observe(done.done_ns.saturating_sub(done.command.header.stamp_ns) as f64 * 1e-9);
                let reply = CommandReply {
                    header: replies.header(done.done_ns),
                    command_id: done.command.id,
                    requester: done.command.requester.clone(),
                    ok: done.ok,
                    detail: done.detail,
                };
                if done.ok {
                    tracing::warn!("{:?} (command {}) done: {}.", done.command.command, done.command.id, reply.detail);
                } else {
                    tracing::error!("{:?} (command {}) failed: {}.", done.command.command, done.command.id, reply.detail);
                }
                replies.put(&reply).await?;
            }
            Some((service, alive)) = liveliness.changes.recv() => watchdog.on_liveliness(&service, alive, now_ns()),
            _ = stale_tick.tick() => {
                if let Some(reason) = watchdog.check(now_ns(), view.laser_on()) {
                    failsafe_pauses.inc();
                    tracing::error!("Pausing the robot: {reason}.");
                    let now = now_ns();
                    let cmd = RobotCommand {
                        header: layerguard_wire::msg::Header { stamp_ns: now, seq: 0 },
                        id: now,
                        requester: format!("{NAME} fail-safe"),
                        command: SafeCommand::Pause,
                        reason,
                    };
                    failsafe_waiting = Some(cmd);
                }
                // Queued before anything else can take its place; retried every tick while
                // the command queue is full (the watchdog fires once per outage).
                if let Some(cmd) = failsafe_waiting.take() {
                    match cmd_tx.try_send(cmd) {
                        Ok(()) => failsafe_told = false,
                        Err(mpsc::error::TrySendError::Full(cmd)) => {
                            if !failsafe_told {
                                tracing::error!("The fail-safe pause waits: the command queue is full; retrying every tick.");
                                failsafe_told = true;
                            }
                            failsafe_waiting = Some(cmd);
                        }
                        Err(mpsc::error::TrySendError::Closed(_)) => {
                            tracing::error!("The fail-safe pause could not be queued: the command task has stopped.");
                        }
                    }
                }
                let silent = last_sample.is_none_or(|t| now_ns().saturating_sub(t) > stale_after.as_nanos() as u64);
                if silent && last_sample.is_some() {
                    stale.set(1);
                    svc.health.set_problem(format!("robot state stale: no sample for more than {} ms", stale_after.as_millis()));
                }
            }
        }
    }
    drop(cmd_tx);
    let _ = command_task.await;
    Ok(())
}

/// How long a done command's reply answers its retries, ns.
const DEDUP_TTL_NS: u64 = 10_000_000_000;

/// A command done recently, by its key.
struct Recent {
    id: u64,
    requester: String,
    command: SafeCommand,
    detail: String,
    done_ns: u64,
}

/// Executes commands in order, keeping the command channel alive in between.
async fn command_loop<S: CommandSink>(
    mut sink: S,
    mut rx: mpsc::Receiver<RobotCommand>,
    done: mpsc::UnboundedSender<Executed>,
    keep_alive: Duration,
    shutdown: layerguard_runtime::Shutdown,
) {
    // Replies of recent commands that succeeded: a retry of the same command (same id,
    // requester and kind, within DEDUP_TTL_NS) is answered from here. A command of another
    // kind never is: a spoofed stop with a pause's id cannot stand in for the pause.
    let mut recent: VecDeque<Recent> = VecDeque::new();
    if let Err(e) = sink.keep_alive().await {
        tracing::warn!("The controller's command server is not reachable yet: {e}.");
    }
    let mut tick = tokio::time::interval(keep_alive);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        let cmd = tokio::select! {
            _ = shutdown.wait() => return,
            c = rx.recv() => match c { Some(c) => c, None => return },
            _ = tick.tick() => {
                if let Err(e) = sink.keep_alive().await {
                    tracing::warn!("Command channel: {e}.");
                }
                continue;
            }
        };
        let now = now_ns();
        recent.retain(|r| now.saturating_sub(r.done_ns) < DEDUP_TTL_NS);
        if let Some(r) = recent
            .iter()
            .find(|r| r.id == cmd.id && r.requester == cmd.requester && r.command == cmd.command)
        {
            let detail = r.detail.clone();
            let _ = done.send(Executed {
                command: cmd,
                acked: Vec::new(),
                ok: true,
                detail,
                done_ns: now_ns(),
            });
            continue;
        }
        // Every step is tried even when one fails: each makes the cell safer on its own.
        let mut acked = Vec::new();
        let mut parts = Vec::new();
        for &step in steps(cmd.command) {
            match sink.execute(step).await {
                Ok(text) => {
                    acked.push(step);
                    parts.push(text);
                }
                Err(e) => parts.push(format!("{step:?}: {e}")),
            }
        }
        let ok = acked.len() == steps(cmd.command).len();
        let detail = parts.join("; ");
        if ok {
            recent.push_back(Recent {
                id: cmd.id,
                requester: cmd.requester.clone(),
                command: cmd.command,
                detail: detail.clone(),
                done_ns: now_ns(),
            });
            if recent.len() > 32 {
                recent.pop_front();
            }
        }
        let _ = done.send(Executed {
            command: cmd,
            acked,
            ok,
            detail,
            done_ns: now_ns(),
        });
    }
}

#[cfg(test)]
mod config_file_tests {
    use super::*;

    #[test]
    fn the_shipped_config_file_parses() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../deploy/config/robot-io.toml");
        let cfg: Config = layerguard_runtime::load_toml(Some(&path)).expect("deploy config parses");
        assert_eq!(cfg.runtime.cell, "cell-1");
        // It spells out the stock map, which is the default.
        assert_eq!(cfg.io_map, IoMapConfig::default());
        assert_eq!(cfg.io.group_outputs, Config::default().io.group_outputs);
        IoMap::new(&cfg.io_map, &cfg.io).expect("the shipped map is safe");
    }

    #[test]
    fn zero_durations_and_bad_tables_are_refused_with_the_field() {
        let bad = |f: fn(&mut Config), field: &str| {
            let mut c = Config::default();
            f(&mut c);
            let e = format!("{:#}", c.check().expect_err("refused"));
            assert!(e.contains(field), "{e}");
        };
        bad(
            |c| c.controller.keep_alive_ms = 0,
            "controller.keep_alive_ms",
        );
        bad(
            |c| c.controller.reply_timeout_ms = 0,
            "controller.reply_timeout_ms",
        );
        bad(
            |c| c.controller.connect_timeout_ms = 0,
            "controller.connect_timeout_ms",
        );
        bad(
            |c| c.controller.stale_after_ms = 0,
            "controller.stale_after_ms",
        );
        bad(
            |c| c.controller.backoff_initial_ms = 9000,
            "backoff_initial_ms",
        );
        bad(
            |c| c.controller.positioner_deg[1] = f64::NAN,
            "positioner_deg",
        );
        bad(
            |c| c.io.digital_outputs.push("TdoLaserOn".into()),
            "io.digital_outputs",
        );
        bad(|c| c.io.group_outputs.clear(), "io.group_outputs");
        bad(
            |c| c.io.nominal_laser_power = f32::NAN,
            "io.nominal_laser_power",
        );
        bad(|c| c.fail_safe.watch.clear(), "fail_safe.watch");
        bad(|c| c.io_map.stop.clear(), "io_map.stop");
        assert!(Config::default().check().is_ok());
    }

    #[test]
    fn the_commented_second_map_is_safe_for_its_tables() {
        // The example for a cell wired like the first emulator, uncommented.
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../deploy/config/robot-io.toml");
        let text = std::fs::read_to_string(path).expect("read");
        let start = text
            .find("# A cell wired like layerguard's first emulator")
            .expect("the second example");
        let example: String = text[start..]
            .lines()
            .skip(2)
            .take_while(|l| l.starts_with("# "))
            .map(|l| format!("{}\n", &l[2..]))
            .collect();
        let dir = tempfile::tempdir().expect("tempdir");
        let file = dir.path().join("second.toml");
        std::fs::write(&file, example).expect("write");
        let cfg: Config = layerguard_runtime::load_toml(Some(&file)).expect("the example parses");
        let map = IoMap::new(&cfg.io_map, &cfg.io).expect("safe");
        assert_eq!(map.laser_power_zero[0].target, "AoLaserPower");
    }
}
