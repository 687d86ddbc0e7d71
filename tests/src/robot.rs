//! The robot side of a cell for tests and benchmarks: the robot emulator and robot-io on
//! free loopback ports.

use std::path::Path;
use std::time::Duration;

use layerguard_wire::msg::{CommandReply, Header, RobotCommand, SafeCommand};
use layerguard_wire::{CellId, encode, now_ns};

use crate::{Collected, Proc, Router, bin, emulator_io, emulator_state, free_port, wait_until};

/// The ports of one emulated controller and its robot-io.
#[derive(Clone, Copy, Debug)]
pub struct RobotPorts {
    /// Command server.
    pub command: u16,
    /// Logger.
    pub logger: u16,
    /// Sim link.
    pub sim_link: u16,
    /// robot-io's metrics.
    pub metrics: u16,
}

impl RobotPorts {
    /// Free ports on loopback.
    pub fn free() -> Self {
        Self {
            command: free_port(),
            logger: free_port(),
            sim_link: free_port(),
            metrics: free_port(),
        }
    }
}

/// The robot emulator on `p`, with `extra` arguments, once its sim link answers.
pub fn robot_emulator(p: &RobotPorts, dir: &Path, extra: &[&str]) -> anyhow::Result<Proc> {
    let mut args: Vec<String> = vec![
        "--command-port".to_string(),
        p.command.to_string(),
        "--logger-port".into(),
        p.logger.to_string(),
        "--sim-link-port".into(),
        p.sim_link.to_string(),
    ];
    args.extend(extra.iter().map(|a| a.to_string()));
    let mut e = Proc::start(
        "robot-emulator",
        &bin("layerguard-robot-emulator"),
        &args,
        dir,
    )?;
    e.wait_ready(Duration::from_secs(60), "the emulator's sim link", || {
        emulator_state(p.sim_link).is_ok()
    })?;
    Ok(e)
}

/// The robot emulator holding its built-in print (`--streamed`), with a planner's command
/// port beside robot-io's; returns it and that port.
pub fn streamed_emulator(p: &RobotPorts, dir: &Path) -> anyhow::Result<(Proc, u16)> {
    let planner = free_port();
    let emu = robot_emulator(
        p,
        dir,
        &["--planner-port", &planner.to_string(), "--streamed"],
    )?;
    Ok((emu, planner))
}

/// robot-io with `extra` appended to its config.
pub fn robot_io(
    p: &RobotPorts,
    router: &Router,
    cell: &str,
    extra: &str,
    dir: &Path,
) -> anyhow::Result<Proc> {
    let cfg = dir.join("robot-io.toml");
    std::fs::write(
        &cfg,
        format!(
            "[controller]\ncommand_port = {}\nlogger_port = {}\nbackoff_max_ms = 500\n\n[fail_safe]\nenabled = false\n{extra}",
            p.command, p.logger
        ),
    )?;
    crate::service("robot-io", router, cell, &cfg, p.metrics, dir)
}

/// `layerguard job send FILE` to the emulator's planner port, stopping at `cell`'s first
/// safe command, once the emulator's motion ring is full (48) and the beam on.
pub fn stream_job(
    file: &Path,
    planner: u16,
    cell: &str,
    router: &Router,
    sim_link: u16,
    dir: &Path,
) -> anyhow::Result<Proc> {
    let send = Proc::start(
        "job-send",
        &bin("layerguard"),
        &[
            "job",
            "send",
            &file.display().to_string(),
            "--controller",
            &format!("127.0.0.1:{planner}"),
            "--cell",
            cell,
            "--connect",
            &router.endpoint,
        ]
        .map(str::to_string),
        dir,
    )?;
    wait_until(
        Duration::from_secs(30),
        "the ring to fill and the robot to print",
        || {
            emulator_io(sim_link).is_ok_and(|io| io.get("ring") == Some(&48.0))
                && emulator_state(sim_link).is_ok_and(|e| e.moving && e.laser_on)
        },
    )?;
    Ok(send)
}

/// The laser outputs of the stock OpenLMD IO map, which a pause must leave at 0.
pub const LASER_OUTPUTS: [&str; 4] = [
    "GO_FL_PotenciaLaser1",
    "TdoLaserOn",
    "TdoPStartStat",
    "Do_FL_RayoLaserEnc",
];

/// The emulator's outputs `names` all read 0 in its IO table (read back on its sim link):
/// an error naming the first that does not, with the whole table.
pub fn outputs_read_zero(sim_link: u16, names: &[&str]) -> anyhow::Result<()> {
    let io = emulator_io(sim_link)?;
    for name in names {
        anyhow::ensure!(
            io.get(*name) == Some(&0.0),
            "{name} in the IO table: {io:?}"
        );
    }
    Ok(())
}

/// A pause from requester `test` with command id `id`.
pub fn pause(id: u64) -> RobotCommand {
    RobotCommand {
        header: Header {
            stamp_ns: now_ns(),
            seq: id,
        },
        id,
        requester: "test".into(),
        command: SafeCommand::Pause,
        reason: "test".into(),
    }
}

/// Sends `cmd` until a reply for it arrives (the subscription may still be propagating).
pub fn command(
    rt: &tokio::runtime::Runtime,
    session: &zenoh::Session,
    cell: &CellId,
    replies: &Collected<CommandReply>,
    cmd: &RobotCommand,
) -> anyhow::Result<CommandReply> {
    let key = cell.robot_command();
    let mut reply = None;
    wait_until(Duration::from_secs(30), "a reply to the command", || {
        if let Some(r) = replies.all().into_iter().find(|r| r.command_id == cmd.id) {
            reply = Some(r);
            return true;
        }
        let _ = rt.block_on(async { session.put(&key, encode(cmd)).await });
        std::thread::sleep(Duration::from_millis(200));
        false
    })?;
    reply.ok_or_else(|| anyhow::anyhow!("no reply"))
}

/// A router, free ports, a runtime and a client session for cell `name`: what every test
/// with the robot starts from.
pub struct Bus {
    /// Logs and configs.
    pub dir: tempfile::TempDir,
    /// The router.
    pub router: Router,
    /// The robot's ports.
    pub p: RobotPorts,
    /// A runtime for the client session.
    pub rt: tokio::runtime::Runtime,
    /// A client session of the router, as the observer.
    pub session: zenoh::Session,
    /// The cell.
    pub cell: CellId,
}

impl Bus {
    /// A plain router (no ACL) and the rest, for cell `name`.
    pub fn new(name: &str) -> anyhow::Result<Self> {
        let dir = tempfile::tempdir()?;
        let router = crate::Router::start(dir.path())?;
        let rt = tokio::runtime::Builder::new_multi_thread()
            .enable_all()
            .build()?;
        let session = rt.block_on(crate::client_session(&router))?;
        Ok(Self {
            dir,
            router,
            p: RobotPorts::free(),
            rt,
            session,
            cell: CellId::new(name)?,
        })
    }
}
