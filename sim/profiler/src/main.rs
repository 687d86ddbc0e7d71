//! `layerguard-profiler-emulator`: parses flags, loads the emulator config and the scene,
//! and runs the emulator until SIGTERM or Ctrl-C.

use std::path::PathBuf;

use anyhow::Context;
use clap::Parser;
use layerguard_sim_profiler::{Emulator, EmulatorConfig};
use layerguard_synth::SceneConfig;
use tracing_subscriber::EnvFilter;

/// Emulated scanCONTROL 2950-50 laser line profiler over a synthetic build.
#[derive(Parser, Debug)]
#[command(version)]
struct Args {
    /// Emulator config file (TOML); without it, the documented defaults.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Scene file, instead of the config's `scene`.
    #[arg(long)]
    scene: Option<PathBuf>,
    /// Address to listen on, instead of the config's `listen`.
    #[arg(long)]
    listen: Option<std::net::SocketAddr>,
    /// Robot emulator sim link address, instead of the config's `robot.addr`.
    #[arg(long)]
    robot: Option<String>,
    /// Serve GigE Vision on this address (an IPv4 address, or a host name such as a compose
    /// service's own, resolved once at start), instead of the config's `[gige]`.
    #[arg(long)]
    gige: Option<String>,
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info")),
        )
        .init();
    let args = Args::parse();
    let mut config = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            let mut config = EmulatorConfig::from_toml_str(&text)
                .with_context(|| format!("in {}", path.display()))?;
            // As the robot emulator does: the scene is found next to the config file.
            if let Some(dir) = path.parent() {
                config.scene = dir.join(&config.scene);
            }
            config
        }
        None => EmulatorConfig::default(),
    };
    if let Some(scene) = args.scene {
        config.scene = scene;
    }
    if let Some(listen) = args.listen {
        config.listen = listen;
    }
    if let Some(robot) = args.robot {
        config.robot.addr = robot;
    }
    if let Some(host) = &args.gige {
        config.gige.enabled = true;
        config.gige.address = resolve_ipv4(host)?;
    }
    let scene = SceneConfig::load(&config.scene)
        .with_context(|| format!("loading the scene {}", config.scene.display()))?;
    let listen = config.listen;
    let emulator = Emulator::new(config, &scene).context("setting up the emulator")?;

    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    let stats = runtime.block_on(async move {
        let listener = tokio::net::TcpListener::bind(listen)
            .await
            .with_context(|| format!("listening on {listen}"))?;
        emulator
            .run(listener, shutdown_signal())
            .await
            .context("running the emulator")
    })?;
    let [acquired, sent, dropped, stale, late] = stats.snapshot();
    tracing::info!(
        "Stopped: {acquired} profiles acquired, {sent} sent, {dropped} dropped, {stale} skipped without a pose, {late} skipped behind schedule."
    );
    Ok(())
}

/// The IPv4 address of `host` (an address, or a name to look up).
fn resolve_ipv4(host: &str) -> anyhow::Result<std::net::Ipv4Addr> {
    use std::net::ToSocketAddrs;
    if let Ok(ip) = host.parse() {
        return Ok(ip);
    }
    (host, 0)
        .to_socket_addrs()
        .with_context(|| format!("--gige {host}: cannot resolve it"))?
        .find_map(|a| match a.ip() {
            std::net::IpAddr::V4(ip) => Some(ip),
            std::net::IpAddr::V6(_) => None,
        })
        .with_context(|| format!("--gige {host}: no IPv4 address"))
}

/// Completes on SIGTERM (containers) or Ctrl-C.
async fn shutdown_signal() {
    let ctrl_c = async {
        if tokio::signal::ctrl_c().await.is_err() {
            std::future::pending::<()>().await;
        }
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {}
        _ = term => {}
    }
}
