//! `layerguard router`: a Zenoh router for a cell, the same role as `zenohd`.
//!
//! It reads the same JSON5 config as `zenohd` (`--zenoh-config`), listens on the endpoints
//! given, and routes for every service that connects to it. Edge box and analysis server
//! then only need to reach the router; nothing relies on multicast scouting.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use layerguard_runtime::config::ZenohMode;
use layerguard_runtime::{Shutdown, ZenohConfig, open_session};

/// Arguments of `layerguard router`.
#[derive(clap::Args)]
pub struct Args {
    /// Endpoint to listen on (repeatable).
    #[arg(long, value_name = "ENDPOINT", default_value = "tcp/0.0.0.0:7447")]
    listen: Vec<String>,
    /// Another router to connect to (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// A zenoh JSON5 config file, applied before the flags.
    #[arg(long, value_name = "FILE")]
    zenoh_config: Option<PathBuf>,
    /// Directory of `layerguard certs`: mutual TLS with the certificate `router`; every
    /// endpoint must then be quic/... (deploy/zenoh/router.json5 holds the ACL).
    #[arg(long, value_name = "DIR")]
    certs: Option<PathBuf>,
}

/// Runs the router until SIGTERM or Ctrl-C.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    layerguard_runtime::service::init_tracing();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    rt.block_on(async {
        let shutdown = Shutdown::new();
        shutdown.trigger_on_signals()?;
        let cfg = ZenohConfig {
            config: args.zenoh_config,
            mode: ZenohMode::Router,
            connect: args.connect,
            listen: args.listen.clone(),
            multicast_scouting: false,
            certs: args.certs,
        };
        let session = open_session(&cfg, "router")
            .await
            .context("cannot start the router")?;
        tracing::info!(
            "Zenoh router {} listening on {:?}.",
            session.zid(),
            args.listen
        );
        shutdown.wait().await;
        session.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
        Ok(ExitCode::SUCCESS)
    })
}
