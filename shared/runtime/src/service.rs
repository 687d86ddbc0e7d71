//! [`service_main`]: everything a service's `main` does before and after its own `run`.

use std::future::Future;
use std::io::IsTerminal;
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::Context;
use clap::{Args, FromArgMatches};
use layerguard_wire::{CellId, Topic};
use serde::de::DeserializeOwned;
use zenoh::Session;

use crate::{CommonArgs, HasRuntime, Health, Metrics, Shutdown, load_toml, metrics, net};

/// What a running service gets: its identity, the Zenoh session, telemetry and the stop signal.
pub struct Service {
    /// Service name, e.g. `pose-fusion`.
    pub name: &'static str,
    /// The cell it serves.
    pub cell: CellId,
    /// The open Zenoh session.
    pub session: Session,
    /// Its metrics registry (served on `/metrics`).
    pub metrics: Arc<Metrics>,
    /// Its health (served on `/health`).
    pub health: Health,
    /// The stop signal.
    pub shutdown: Shutdown,
}

impl Service {
    /// Its counted inbox on `topic` of its cell: at most `capacity` messages wait.
    pub async fn inbox<M: layerguard_wire::Message>(
        &self,
        topic: Topic<M>,
        capacity: usize,
    ) -> anyhow::Result<net::Inbox<M>> {
        net::Inbox::declare(&self.session, &self.cell, topic, capacity, &self.metrics).await
    }

    /// Its numbered publisher on `topic` of its cell.
    pub async fn outbox<M: layerguard_wire::Message>(
        &self,
        topic: Topic<M>,
        flow: net::Flow,
    ) -> anyhow::Result<net::Outbox<M>> {
        net::Outbox::declare(&self.session, &self.cell, topic, flow, &self.metrics).await
    }
}

/// Starts logging with `RUST_LOG` (default `info,zenoh=warn`) on stderr.
pub fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn"));
    // A second init (tests) is harmless: keep the first.
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .try_init();
}

/// Runs a service: flags, config, telemetry, Zenoh, liveliness, then `run` until stopped.
///
/// Exit codes: 0 after a clean stop, 1 when the service failed, 2 for a bad command line or
/// config (the message names the problem, e.g. the unknown key).
pub fn service_main<C, F, Fut>(name: &'static str, about: &'static str, run: F) -> ExitCode
where
    C: DeserializeOwned + HasRuntime,
    F: FnOnce(Service, C) -> Fut,
    Fut: Future<Output = anyhow::Result<()>>,
{
    let command = CommonArgs::augment_args(
        clap::Command::new(name)
            .bin_name(format!("layerguard-{name}"))
            .about(about)
            .version(env!("CARGO_PKG_VERSION")),
    );
    let args = match CommonArgs::from_arg_matches(&command.get_matches()) {
        Ok(a) => a,
        Err(e) => e.exit(),
    };
    init_tracing();
    let mut config: C = match load_toml(args.config.as_deref()) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            tracing::error!("Refusing to start: {e}");
            return ExitCode::from(2);
        }
    };
    config.runtime_mut().apply(&args);
    if let Err(e) = config.check() {
        eprintln!("error: {}", error_chain(&e));
        tracing::error!("Refusing to start: {}", error_chain(&e));
        return ExitCode::from(2);
    }
    let cell = match CellId::new(&config.runtime_mut().cell) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let rt = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("error: cannot start the async runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    let result = rt.block_on(async move {
        let shutdown = Shutdown::new();
        shutdown
            .trigger_on_signals()
            .context("cannot install the signal handlers")?;
        let metrics = Arc::new(Metrics::new(name).context("cannot create the metrics registry")?);
        let rc = config.runtime_mut().clone();
        let (listener, addr) = metrics::bind(rc.metrics)
            .await
            .with_context(|| format!("cannot listen for /metrics on {}", rc.metrics))?;
        let health = Health::default();
        let server = tokio::spawn(metrics::serve(
            listener,
            metrics.clone(),
            health.clone(),
            shutdown.clone(),
        ));
        let session = net::open_session(&rc.zenoh, name).await?;
        let token = session
            .liveliness()
            .declare_token(cell.health(name))
            .await
            .map_err(|e| anyhow::anyhow!("cannot declare the liveliness token: {e}"))?;
        tracing::info!("{name} started for cell {cell}; metrics on http://{addr}/metrics.");
        let service = Service {
            name,
            cell,
            session: session.clone(),
            metrics,
            health,
            shutdown: shutdown.clone(),
        };
        let outcome = run(service, config).await;
        shutdown.trigger();
        drop(token);
        if let Err(e) = session.close().await {
            tracing::warn!("Closing the zenoh session failed: {e}.");
        }
        let _ = server.await;
        outcome
    });
    match result {
        Ok(()) => {
            tracing::info!("{name} stopped.");
            ExitCode::SUCCESS
        }
        Err(e) => {
            tracing::error!("{name} failed: {}", error_chain(&e));
            eprintln!("error: {}", error_chain(&e));
            ExitCode::FAILURE
        }
    }
}

/// The message of a caught panic (`catch_unwind`'s payload).
pub fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| (*s).to_owned())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "no message".into())
}

/// `e` and its causes in one line, `a: b: c`, each cause left out when the text so far
/// already ends with it (an error whose message quotes its source, as `#[error("x: {0}")]`
/// with `#[from]` does, would otherwise print its source twice).
pub fn error_chain(e: &anyhow::Error) -> String {
    let mut line = e.to_string();
    for cause in e.chain().skip(1) {
        let c = cause.to_string();
        if !line.ends_with(&c) {
            line.push_str(": ");
            line.push_str(&c);
        }
    }
    line
}

#[cfg(test)]
mod error_chain_tests {
    use super::error_chain;

    #[derive(Debug, thiserror::Error)]
    enum Inner {
        #[error("RANSAC found no plane")]
        NoPlane,
    }

    #[derive(Debug, thiserror::Error)]
    enum Outer {
        #[error("segmentation: {0}")]
        Segment(#[from] Inner),
    }

    #[test]
    fn a_cause_quoted_by_its_error_is_printed_once() {
        let e = anyhow::Error::new(Outer::from(Inner::NoPlane)).context("cleaning a.pcd");
        assert_eq!(
            format!("{e:#}"),
            "cleaning a.pcd: segmentation: RANSAC found no plane: RANSAC found no plane"
        );
        assert_eq!(
            error_chain(&e),
            "cleaning a.pcd: segmentation: RANSAC found no plane"
        );
        let io = anyhow::Error::new(std::io::Error::other("disk full")).context("writing b");
        assert_eq!(error_chain(&io), "writing b: disk full");
    }

    #[test]
    fn a_caught_panic_says_what_it_said() {
        let p = std::panic::catch_unwind(|| panic!("window {} is odd", 7)).expect_err("panics");
        assert_eq!(super::panic_message(&*p), "window 7 is odd");
        let p = std::panic::catch_unwind(|| panic!("plain")).expect_err("panics");
        assert_eq!(super::panic_message(&*p), "plain");
    }
}
