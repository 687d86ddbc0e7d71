//! layerguard-robot-io: the robot driver of the paper as a service. It is a TCP client of
//! the servers running inside the robot controller: it publishes the robot state
//! (`robot/state`: joints, positioner axes, TCP pose in the workpiece frame, motion and
//! laser state, acquisition time) and executes the safe commands of `robot/command` —
//! laser power to 0, laser off, stop motion — answering each on `robot/reply` only after the
//! controller replied OK to every step. No other command exists on the wire
//! (`layerguard_wire::msg::SafeCommand`): nothing on Zenoh can switch the laser on or resume.
//!
//! Layout:
//! - [`core`]: the synchronous core: logger samples, commands, their outcomes, liveliness
//!   and ticks in; states, replies, commands to queue and fail-safe pauses out.
//! - [`driver`]: the two driver traits and the OpenLMD/open_abb implementation.
//! - [`io_map`]: the commands each safe action sends, checked safe at start.
//! - [`state`]: motion and laser state derived from frames and acknowledged commands.
//! - [`run`]: the service's I/O around the core. The state stream reconnects with backoff; a gap is logged and
//!   measured (`state_gap_seconds`), and no pose is published while the stream is down, so
//!   nothing downstream ever sees a guessed pose. No sample for longer than
//!   `controller.stale_after_ms` turns `/health` unhealthy. Commands run on their own task
//!   so a slow controller never holds up the state stream.

pub mod core;
pub mod driver;
pub mod io_map;
pub mod state;
pub mod watchdog;

use std::time::Duration;

use anyhow::Context;
use layerguard_abb::LoggerFormat;
use layerguard_abb::client::{Backoff, ClientOptions};
use layerguard_abb::io::IoTables;
use layerguard_geometry::{CellModel, PositionerAxes};
use layerguard_runtime::net::Flow;
use layerguard_runtime::{
    HasRuntime, Health, LivelinessWatch, Metrics, Outbox, RuntimeConfig, Service,
};
use layerguard_wire::keys;
use layerguard_wire::msg::{CommandReply, Motion, RobotCommand, RobotState};
use layerguard_wire::now_ns;
use serde::Deserialize;
use tokio::sync::mpsc;

use driver::{AbbCommands, AbbState, CommandSink, StateEvent, StateSource};
use io_map::{IoMap, IoMapConfig};
use prometheus::{Histogram, IntCounter, IntCounterVec, IntGauge};
use watchdog::FailSafeConfig;

pub use crate::core::{Action, Commands, Core, CoreConfig, Executed, Sample, steps};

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
    /// The three tables (`group_outputs`, `analog_outputs`, `digital_outputs`).
    #[serde(flatten)]
    pub tables: IoTables,
    /// Laser power reported while printing before robot-io set it, 0..=1 (default 0.158:
    /// 950 W of a 6 kW source).
    pub nominal_laser_power: f32,
}

impl std::ops::Deref for IoConfig {
    type Target = IoTables;

    fn deref(&self) -> &IoTables {
        &self.tables
    }
}

impl IoConfig {
    /// The tables as [`IoTables::check`] checks them, and the nominal power within 0..=1.
    pub fn check(&self) -> anyhow::Result<()> {
        self.tables.check()?;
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
        Self {
            tables: IoTables::default(),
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
    /// Default [`CellModel::beam_down`], the simulated cell's.
    pub cell: CellModel,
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
            cell: CellModel::beam_down(),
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

/// The metrics of robot-io.
struct Meters {
    samples: IntCounter,
    dropped: IntCounterVec,
    reconnects: IntCounter,
    disconnects: IntCounter,
    gaps: Histogram,
    stale: IntGauge,
    commands: IntCounterVec,
    command_time: Histogram,
    moving: IntGauge,
    laser_on: IntGauge,
    fail_safe_pauses: IntCounter,
}

impl Meters {
    fn new(m: &Metrics) -> anyhow::Result<Self> {
        let dropped = m.counter_vec(
            "state_rejected_total",
            "State frames not published, by reason.",
            &["reason"],
        )?;
        for r in ["bad_joints", "no_pose"] {
            dropped.with_label_values(&[r]);
        }
        Ok(Self {
            samples: m.counter("state_samples_total", "State samples published.")?,
            dropped,
            reconnects: m.counter(
                "logger_connections_total",
                "Connections made to the controller's logger.",
            )?,
            disconnects: m.counter(
                "logger_disconnects_total",
                "Logger connections lost or refused.",
            )?,
            gaps: m.histogram(
                "state_gap_seconds",
                "Gaps in the state stream longer than two logger periods.",
                &[0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0],
            )?,
            stale: m.gauge(
                "state_stale",
                "1 while no state sample arrived within stale_after_ms.",
            )?,
            commands: m.counter_vec(
                "commands_total",
                "Commands executed, by command and result.",
                &["command", "result"],
            )?,
            command_time: m.histogram(
                "command_seconds",
                "From a command's arrival to its reply.",
                &[],
            )?,
            moving: m.gauge("moving", "1 while the robot moves.")?,
            laser_on: m.gauge("laser_on", "Laser-on output as robot-io knows it.")?,
            fail_safe_pauses: m.counter(
                "failsafe_pauses_total",
                "Pauses robot-io made on its own: the analysis side was gone.",
            )?,
        })
    }
}

/// The core's settings from the service config.
fn core_config(cfg: &Config) -> anyhow::Result<CoreConfig> {
    let c = &cfg.controller;
    Ok(CoreConfig {
        cell: cfg.cell.clone(),
        logger_format: c.logger_format,
        fixed_axes: PositionerAxes::from_degrees(c.positioner_deg[0], c.positioner_deg[1])?,
        stale_after_ns: c.stale_after_ms * 1_000_000,
        nominal_laser_power: cfg.io.nominal_laser_power,
        fail_safe: cfg.fail_safe.clone(),
    })
}

/// The controller's two connections from the service config.
fn controller(cfg: &Config) -> anyhow::Result<(AbbState, AbbCommands)> {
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
    let source = AbbState::new(
        format!("{}:{}", c.address, c.logger_port),
        c.logger_format,
        backoff,
        options.connect_timeout,
        Duration::from_millis(c.logger_silence_ms),
    );
    let sink = AbbCommands::new(format!("{}:{}", c.address, c.command_port), options, io_map);
    Ok((source, sink))
}

/// Where the core's actions go.
struct Io {
    states: Outbox<RobotState>,
    replies: Outbox<CommandReply>,
    commands: mpsc::Sender<RobotCommand>,
    meters: Meters,
    health: Health,
}

impl Io {
    /// Carries out one action of the core.
    async fn perform(&mut self, action: Action, core: &mut Core) -> anyhow::Result<()> {
        match action {
            Action::Publish(mut msg) => {
                msg.header = self.states.header(msg.header.stamp_ns);
                self.states.put(&msg).await?;
                self.meters.samples.inc();
                self.meters
                    .moving
                    .set(i64::from(msg.motion == Motion::Moving));
                self.meters.laser_on.set(i64::from(msg.laser_on));
                self.meters.stale.set(0);
                self.health.set_ok();
            }
            Action::Drop { reason, why } => {
                self.meters.dropped.with_label_values(&[reason]).inc();
                if let Some(why) = why {
                    tracing::warn!("Dropped a logger frame: {why}.");
                }
            }
            Action::Gap { seconds, stale } => {
                self.meters.gaps.observe(seconds);
                if stale {
                    tracing::warn!(
                        "Robot state resumed after a gap of {:.0} ms.",
                        seconds * 1e3
                    );
                }
            }
            Action::Execute(cmd) => {
                if self.commands.try_send(cmd).is_err() {
                    tracing::error!(
                        "Too many commands waiting for the controller; one was not executed."
                    );
                }
            }
            Action::FailSafe(cmd) => {
                self.meters.fail_safe_pauses.inc();
                tracing::error!("Pausing the robot: {}.", cmd.reason);
                match self.commands.try_send(cmd) {
                    Ok(()) => {}
                    Err(mpsc::error::TrySendError::Full(cmd)) => {
                        tracing::error!(
                            "The fail-safe pause waits: the command queue is full; retrying at the next tick."
                        );
                        core.fail_safe_not_queued(cmd);
                    }
                    Err(mpsc::error::TrySendError::Closed(_)) => {
                        tracing::error!(
                            "The fail-safe pause could not be queued: the command task has stopped."
                        );
                    }
                }
            }
            Action::Reply {
                mut reply,
                command,
                seconds,
            } => {
                let result = if reply.ok { "ok" } else { "failed" };
                self.meters
                    .commands
                    .with_label_values(&[command, result])
                    .inc();
                self.meters.command_time.observe(seconds);
                if reply.ok {
                    tracing::warn!(
                        "{command} (command {}) done: {}.",
                        reply.command_id,
                        reply.detail
                    );
                } else {
                    tracing::error!(
                        "{command} (command {}) failed: {}.",
                        reply.command_id,
                        reply.detail
                    );
                }
                reply.header = self.replies.header(reply.header.stamp_ns);
                self.replies.put(&reply).await?;
            }
            Action::Stale(problem) => {
                self.meters.stale.set(1);
                self.health.set_problem(problem);
            }
        }
        Ok(())
    }
}

/// Runs the service until shutdown: the I/O around [`Core`].
pub async fn run(svc: Service, cfg: Config) -> anyhow::Result<()> {
    let (mut source, sink) = controller(&cfg)?;
    let mut inbox = svc.inbox(keys::ROBOT_COMMAND, 64).await?;
    let mut liveliness = LivelinessWatch::declare(&svc.session, &svc.cell).await?;
    if !cfg.fail_safe.enabled {
        tracing::warn!(
            "The fail-safe is off ([fail_safe] enabled = false): a cut link to the analysis side does not pause the robot."
        );
    }
    let (cmd_tx, cmd_rx) = mpsc::channel::<RobotCommand>(64);
    let (done_tx, mut done_rx) = mpsc::unbounded_channel::<Executed>();
    let keep_alive = Duration::from_millis(cfg.controller.keep_alive_ms);
    let mut command_task = tokio::spawn(command_loop(
        sink,
        cmd_rx,
        done_tx,
        keep_alive,
        svc.shutdown.clone(),
    ));
    let mut io = Io {
        states: svc.outbox(keys::ROBOT_STATE, Flow::Data).await?,
        replies: svc.outbox(keys::ROBOT_REPLY, Flow::Control).await?,
        commands: cmd_tx,
        meters: Meters::new(&svc.metrics)?,
        health: svc.health.clone(),
    };
    let mut core = Core::new(core_config(&cfg)?, now_ns());
    let mut tick = tokio::time::interval(Duration::from_millis(20));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    svc.health.set_problem("no robot state yet");
    loop {
        let actions = tokio::select! {
            _ = svc.shutdown.wait() => break,
            // The command task ends only at shutdown. Before it, it died (a panic): no
            // pause can reach the controller any more, so robot-io must not go on looking
            // healthy. It exits; its token goes (alerting sees robot-io down) and the
            // supervisor restarts it.
            ended = &mut command_task => {
                if svc.shutdown.is_triggered() {
                    return Ok(());
                }
                let why = ended.map_or_else(|e| e.to_string(), |()| "it returned".to_owned());
                let problem = format!("the command task stopped ({why}): no pause can reach the controller");
                svc.health.set_problem(problem.clone());
                anyhow::bail!(problem);
            }
            ev = source.next() => match ev {
                StateEvent::Connected(peer) => {
                    io.meters.reconnects.inc();
                    tracing::info!("Connected to the controller's logger at {peer}.");
                    continue;
                }
                StateEvent::Disconnected(why) => {
                    io.meters.disconnects.inc();
                    tracing::warn!("Robot state stream down: {why}.");
                    continue;
                }
                StateEvent::Skipped(bytes) => {
                    tracing::warn!("Skipped logger bytes to resynchronise: {bytes}.");
                    continue;
                }
                StateEvent::Sample { received_ns, joints_deg, positioner_deg, tcp } => {
                    core.on_sample(&Sample { received_ns, joints_deg, positioner_deg, tcp })
                }
            },
            cmd = inbox.recv() => core.on_command(cmd),
            Some(done) = done_rx.recv() => core.on_executed(done),
            Some((service, alive)) = liveliness.changes.recv() => {
                core.on_liveliness(&service, alive, now_ns());
                continue;
            }
            _ = tick.tick() => core.tick(now_ns()),
        };
        for action in actions {
            io.perform(action, &mut core).await?;
        }
    }
    drop(io);
    let _ = command_task.await;
    Ok(())
}

/// Executes commands in order, keeping the command channel alive in between.
async fn command_loop<S: CommandSink>(
    mut sink: S,
    mut rx: mpsc::Receiver<RobotCommand>,
    done: mpsc::UnboundedSender<Executed>,
    keep_alive: Duration,
    shutdown: layerguard_runtime::Shutdown,
) {
    let mut book = Commands::default();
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
        let executed = match book.answered(&cmd, now_ns()) {
            Some(answer) => answer,
            None => {
                let mut results = Vec::new();
                for &step in steps(cmd.command) {
                    results.push((step, sink.execute(step).await.map_err(|e| e.to_string())));
                }
                book.outcome(cmd, results, now_ns())
            }
        };
        let _ = done.send(executed);
    }
}

#[cfg(test)]
mod config_tests {
    use super::*;

    #[test]
    fn the_io_section_reads_its_tables_and_refuses_an_unknown_key() {
        let cfg: Config = toml::from_str(
            "[io]\nnominal_laser_power = 0.2\nanalog_outputs = [\"AoLaserPower\"]\n",
        )
        .expect("parses");
        assert_eq!(cfg.io.analog_outputs, ["AoLaserPower"]);
        assert_eq!(cfg.io.nominal_laser_power, 0.2);
        assert_eq!(cfg.io.digital_outputs, IoTables::default().digital_outputs);
        let e = toml::from_str::<Config>("[io]\nanalog_output = [\"AoLaserPower\"]\n")
            .expect_err("a misspelt key");
        assert!(e.to_string().contains("analog_output"), "{e}");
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
            |c| c.io.tables.digital_outputs.push("TdoLaserOn".into()),
            "io.digital_outputs",
        );
        bad(|c| c.io.tables.group_outputs.clear(), "io.group_outputs");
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
