//! Service configuration: the shared `[runtime]` section, its flags, and TOML loading.
//!
//! ```toml
//! [runtime]
//! cell = "cell-1"                # the cell id in every key
//! metrics = "127.0.0.1:9103"     # where /metrics and /health listen
//!
//! [runtime.zenoh]
//! config = "deploy/zenoh/edge.json5"   # optional zenoh JSON5 file, applied first
//! mode = "peer"                        # peer | client | router
//! connect = ["tcp/10.0.0.2:7447"]
//! listen = []
//! multicast_scouting = false
//! certs = "/etc/layerguard/certs"     # optional: mutual TLS with the certificates of
//!                                     # `layerguard certs` (endpoints then quic/...)
//! ```

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use serde::de::DeserializeOwned;

/// Flags every service accepts; each overrides its config counterpart.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct CommonArgs {
    /// Service config file (TOML). Without it, every setting has its documented default.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Cell id (overrides `runtime.cell`).
    #[arg(long)]
    pub cell: Option<String>,
    /// Zenoh endpoint to connect to, e.g. tcp/10.0.0.2:7447 (repeatable; replaces `runtime.zenoh.connect`).
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Zenoh endpoint to listen on (repeatable; replaces `runtime.zenoh.listen`).
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Zenoh JSON5 config file (overrides `runtime.zenoh.config`).
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// Directory of `layerguard certs`: mutual TLS with this service's certificate
    /// (overrides `runtime.zenoh.certs`; every endpoint must then be quic/...).
    #[arg(long, value_name = "DIR")]
    pub certs: Option<PathBuf>,
    /// Zenoh mode: peer, client or router (overrides `runtime.zenoh.mode`).
    #[arg(long)]
    pub mode: Option<ZenohMode>,
    /// Address of the /metrics endpoint (overrides `runtime.metrics`).
    #[arg(long, value_name = "ADDR")]
    pub metrics: Option<SocketAddr>,
}

/// Zenoh session mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum ZenohMode {
    /// Peer: connects to the endpoints given and to peers it learns of.
    Peer,
    /// Client: reaches everything through one router.
    Client,
    /// Router: routes for its clients and peers (what `zenohd` runs).
    Router,
}

impl ZenohMode {
    /// The name zenoh's config uses.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Peer => "peer",
            Self::Client => "client",
            Self::Router => "router",
        }
    }
}

/// How to reach the Zenoh network.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohConfig {
    /// A zenoh JSON5 config file applied first; the keys below then override it.
    pub config: Option<PathBuf>,
    /// Mode; default `peer`.
    pub mode: ZenohMode,
    /// Endpoints to connect to; default none.
    pub connect: Vec<String>,
    /// Endpoints to listen on; default none.
    pub listen: Vec<String>,
    /// Multicast scouting; default off (it does not cross Docker networks; be explicit).
    pub multicast_scouting: bool,
    /// Directory written by `layerguard certs`; default none. With it the session speaks
    /// mutual TLS: `ca.pem` is the only trusted root, `<identity>.pem` and `<identity>.key`
    /// are its own certificate (the router's ACL knows it by the certificate's common name),
    /// and a plain `tcp/` endpoint is refused. Without it, `tcp/` endpoints are used as given
    /// and a warning says the bus is unauthenticated.
    pub certs: Option<PathBuf>,
}

impl Default for ZenohConfig {
    fn default() -> Self {
        Self {
            config: None,
            mode: ZenohMode::Peer,
            connect: Vec::new(),
            listen: Vec::new(),
            multicast_scouting: false,
            certs: None,
        }
    }
}

/// The `[runtime]` section of every service config.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RuntimeConfig {
    /// Cell id; default `cell-1`.
    pub cell: String,
    /// Address of `/metrics` and `/health`; default `127.0.0.1:0` (any free port, logged).
    pub metrics: SocketAddr,
    /// Zenoh network.
    pub zenoh: ZenohConfig,
}

impl Default for RuntimeConfig {
    fn default() -> Self {
        Self {
            cell: "cell-1".into(),
            metrics: SocketAddr::from(([127, 0, 0, 1], 0)),
            zenoh: ZenohConfig::default(),
        }
    }
}

impl RuntimeConfig {
    /// Applies the flags that were given.
    pub fn apply(&mut self, args: &CommonArgs) {
        if let Some(cell) = &args.cell {
            self.cell.clone_from(cell);
        }
        if !args.connect.is_empty() {
            self.zenoh.connect.clone_from(&args.connect);
        }
        if !args.listen.is_empty() {
            self.zenoh.listen.clone_from(&args.listen);
        }
        if let Some(file) = &args.zenoh_config {
            self.zenoh.config = Some(file.clone());
        }
        if let Some(mode) = args.mode {
            self.zenoh.mode = mode;
        }
        if let Some(dir) = &args.certs {
            self.zenoh.certs = Some(dir.clone());
        }
        if let Some(addr) = args.metrics {
            self.metrics = addr;
        }
    }
}

/// A service config that embeds the `[runtime]` section.
pub trait HasRuntime {
    /// The section.
    fn runtime_mut(&mut self) -> &mut RuntimeConfig;

    /// Checks what the file's types cannot say (a service's own rules); an error refuses
    /// the start with exit code 2, before anything is opened.
    fn check(&self) -> anyhow::Result<()> {
        Ok(())
    }
}

/// Why a config file could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config file {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not valid TOML or does not match the config (unknown key, wrong type).
    #[error("config file {path}: {message}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// toml's message: names the key and the line.
        message: String,
    },
}

/// Loads a TOML config; `None` gives the defaults. Unknown keys are errors that name the key.
pub fn load_toml<T: DeserializeOwned>(path: Option<&Path>) -> Result<T, ConfigError> {
    let (text, path) = match path {
        Some(p) => (
            std::fs::read_to_string(p).map_err(|source| ConfigError::Read {
                path: p.to_owned(),
                source,
            })?,
            p.to_owned(),
        ),
        None => (String::new(), PathBuf::from("(defaults)")),
    };
    toml::from_str(&text).map_err(|e| ConfigError::Invalid {
        path,
        message: e.to_string().trim_end().to_owned(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Deserialize, Default)]
    #[serde(deny_unknown_fields, default)]
    struct Demo {
        runtime: RuntimeConfig,
        window_s: f64,
    }

    #[test]
    fn defaults_without_a_file() {
        let d: Demo = load_toml(None).expect("defaults");
        assert_eq!(d.runtime, RuntimeConfig::default());
    }

    #[test]
    fn unknown_key_is_named() {
        let dir = tempfile::tempdir().expect("tempdir");
        let p = dir.path().join("c.toml");
        std::fs::write(
            &p,
            "window_s = 1.0\n[runtime]\ncell = \"a\"\nmetrix = \"1.2.3.4:5\"\n",
        )
        .expect("write");
        let e = load_toml::<Demo>(Some(&p)).expect_err("unknown key");
        assert!(e.to_string().contains("metrix"), "{e}");
    }

    #[test]
    fn flags_override_the_file() {
        let mut r = RuntimeConfig::default();
        r.apply(&CommonArgs {
            cell: Some("c2".into()),
            connect: vec!["tcp/127.0.0.1:7447".into()],
            mode: Some(ZenohMode::Client),
            ..CommonArgs::default()
        });
        assert_eq!(r.cell, "c2");
        assert_eq!(r.zenoh.connect, vec!["tcp/127.0.0.1:7447".to_string()]);
        assert_eq!(r.zenoh.mode, ZenohMode::Client);
    }
}
