//! The bus flags of the tools that join a cell's bus (`record`, `replay`): the services'
//! Zenoh flags, with the same names and meanings.

use std::path::PathBuf;

use layerguard_runtime::ZenohConfig;
use layerguard_runtime::config::ZenohMode;

/// How a tool joins the cell's bus.
#[derive(clap::Args, Debug, Clone)]
pub struct BusArgs {
    /// Zenoh endpoint to connect to, e.g. quic/10.0.0.2:7447 (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Zenoh endpoint to listen on (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Zenoh mode: peer, client or router.
    #[arg(long, default_value = "client")]
    pub mode: ZenohMode,
    /// Zenoh JSON5 config file, applied before the flags.
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// Directory of `layerguard certs`: mutual TLS with this tool's certificate.
    #[arg(long, value_name = "DIR")]
    pub certs: Option<PathBuf>,
}

impl BusArgs {
    /// The session config.
    pub fn zenoh(&self) -> ZenohConfig {
        ZenohConfig {
            config: self.zenoh_config.clone(),
            mode: self.mode,
            connect: self.connect.clone(),
            listen: self.listen.clone(),
            multicast_scouting: false,
            certs: self.certs.clone(),
        }
    }
}
