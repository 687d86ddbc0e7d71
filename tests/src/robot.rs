//! The robot side of a cell for tests and benchmarks: the robot emulator and robot-io on
//! free loopback ports.

use std::path::Path;
use std::time::Duration;

use crate::{Proc, Router, bin, emulator_state, free_port, http_get, wait_until};

/// The ports of one emulated controller and its robot-io.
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
    let e = Proc::start(
        "robot-emulator",
        &bin("layerguard-robot-emulator"),
        &args,
        dir,
    )?;
    wait_until(Duration::from_secs(20), "the emulator's sim link", || {
        emulator_state(p.sim_link).is_ok()
    })?;
    Ok(e)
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
    let args: Vec<String> = [
        "--config",
        &cfg.display().to_string(),
        "--cell",
        cell,
        "--mode",
        "client",
        "--connect",
        &router.endpoint,
        "--metrics",
        &format!("127.0.0.1:{}", p.metrics),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let r = Proc::start("robot-io", &bin("layerguard-robot-io"), &args, dir)?;
    wait_until(Duration::from_secs(20), "robot-io's metrics", || {
        http_get(p.metrics, "/metrics").is_ok()
    })?;
    Ok(r)
}
