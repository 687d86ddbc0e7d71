//! layerguard-runtime: what every service needs around its core.
//!
//! A service's `main.rs` is one call to [`service_main`]: it parses the common flags
//! ([`CommonArgs`]), loads the service's TOML config (unknown keys are refused, naming the
//! key), starts logging and the `/metrics` endpoint, opens the Zenoh session, declares the
//! liveliness token `layerguard/<cell>/health/<service>`, and calls the service's
//! `run(service, config)` until SIGTERM or Ctrl-C.
//!
//! Layout:
//! - [`config`]: the `[runtime]` section every service config has, flags that override it,
//!   and TOML loading.
//! - [`net`]: opening Zenoh sessions (config file, `--connect`/`--listen`, no multicast
//!   scouting unless configured), counted inboxes and publishers.
//! - [`metrics`]: the Prometheus registry per service and its HTTP endpoint.
//! - [`http`]: the one small HTTP/1.x server of every endpoint (metrics, the alert inbox).
//! - [`shutdown`]: the stop signal passed to every task.
//! - [`service`]: [`service_main`] and the [`Service`] handle.
//! - [`worker`]: the worker thread of a heavy stage, with its drop-oldest queue.

pub mod config;
pub mod http;
pub mod metrics;
pub mod net;
pub mod service;
pub mod shutdown;
pub mod worker;

pub use config::{CommonArgs, HasRuntime, RuntimeConfig, ZenohConfig, load_toml};
pub use metrics::{Deadline, Health, Metrics};
pub use net::{Inbox, LivelinessWatch, Outbox, open_session};
pub use service::{Service, service_main};
pub use shutdown::Shutdown;
pub use worker::{Done, Offered, QueueConfig, Worker};
