//! `layerguard-robot-emulator`: the emulated IRC5 robot controller (see the library docs).

use std::io::Write;
use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;

use anyhow::Context;
use clap::Parser;
use layerguard_sim_robot::{Config, Emulator};
use tracing_subscriber::EnvFilter;

/// An emulated ABB IRC5 with the OpenLMD RAPID servers, printing a raster layer.
#[derive(Debug, Parser)]
#[command(version)]
struct Args {
    /// Configuration file (TOML); without it, every default.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Address all three servers listen on, overriding the file.
    #[arg(long)]
    bind: Option<IpAddr>,
    /// Command server port (0 picks a free one).
    #[arg(long)]
    command_port: Option<u16>,
    /// Logger port.
    #[arg(long)]
    logger_port: Option<u16>,
    /// Sim link port.
    #[arg(long)]
    sim_link_port: Option<u16>,
    /// Also serve a planner's command server on this port (0 picks a free one), for
    /// `layerguard job send` beside robot-io.
    #[arg(long)]
    planner_port: Option<u16>,
    /// Hold the built-in print (`job.start = "hold"`): the robot prints what is streamed.
    #[arg(long)]
    streamed: bool,
    /// Scene file whose part and path the robot prints, instead of the config's `job.scene`.
    #[arg(long)]
    scene: Option<PathBuf>,
}

fn apply(addr: &mut SocketAddr, ip: Option<IpAddr>, port: Option<u16>) {
    if let Some(ip) = ip {
        addr.set_ip(ip);
    }
    if let Some(port) = port {
        addr.set_port(port);
    }
}

async fn shutdown_signal() -> anyhow::Result<()> {
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        .context("cannot watch for SIGTERM")?;
    tokio::select! {
        r = tokio::signal::ctrl_c() => r.context("cannot watch for Ctrl-C")?,
        _ = term.recv() => {}
    }
    Ok(())
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let args = Args::parse();
    let mut config = match &args.config {
        Some(path) => {
            Config::load(path).with_context(|| format!("cannot use {}", path.display()))?
        }
        None => Config::default(),
    };
    apply(&mut config.command.bind, args.bind, args.command_port);
    apply(&mut config.logger.bind, args.bind, args.logger_port);
    apply(&mut config.sim_link.bind, args.bind, args.sim_link_port);
    if let Some(scene) = args.scene {
        config.job.scene = Some(scene);
    }
    if let Some(port) = args.planner_port {
        let mut addr = config.command.planner_bind.unwrap_or(config.command.bind);
        apply(&mut addr, args.bind, Some(port));
        config.command.planner_bind = Some(addr);
    }
    if args.streamed {
        config.job.start = layerguard_sim_robot::config::JobStart::Hold;
    }
    config.check()?;

    let emulator = Emulator::start(config)
        .await
        .context("the robot emulator cannot start")?;
    let mut out = std::io::stdout().lock();
    write!(
        out,
        "layerguard-robot-emulator listening: command={} logger={} sim_link={}",
        emulator.command_addr(),
        emulator.logger_addr(),
        emulator.sim_link_addr()
    )?;
    match emulator.planner_addr() {
        Some(addr) => writeln!(out, " planner={addr}")?,
        None => writeln!(out)?,
    }
    out.flush()?;
    drop(out);

    shutdown_signal().await?;
    tracing::info!("Stopping on request.");
    emulator.shutdown().await;
    Ok(())
}
