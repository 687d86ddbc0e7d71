//! The controller driver behind two small traits — [`StateSource`] (the state stream) and
//! [`CommandSink`] (the command channel) — and their first implementation, the OpenLMD /
//! open_abb RAPID servers of an IRC5 ([`layerguard_abb`], whose docs hold the protocol).
//! A ROS-Industrial simple_message driver would implement the same two traits.

use std::future::Future;
use std::time::Duration;

use layerguard_abb::client::{Backoff, ClientOptions, LoggerEvent, ReconnectingLogger};
use layerguard_abb::{ClientError, CommandClient, LoggerFormat, LoggerFrame, ReplyError};
use nalgebra::Isometry3;

use crate::io_map::IoMap;

/// One safe step; a pause is the three in order. What each sends is the cell's IO map
/// ([`crate::io_map`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Step {
    /// Laser power output to 0.
    LaserPowerZero,
    /// Laser outputs off.
    LaserOff,
    /// Cancel motion.
    StopMotion,
}

/// What the state stream yields.
#[derive(Debug, Clone, PartialEq)]
pub enum StateEvent {
    /// One sample.
    Sample {
        /// Wall-clock arrival, ns (the RAPID logger sends no time of its own).
        received_ns: u64,
        /// Robot joints as the controller reports them, degrees.
        joints_deg: Option<[f64; 6]>,
        /// Positioner axes, degrees, when the frame has them.
        positioner_deg: Option<[f64; 2]>,
        /// TCP pose, when the frame carries it (the open_abb text logger).
        tcp: Option<Isometry3<f64>>,
    },
    /// Connected to the controller.
    Connected(String),
    /// The connection dropped or could not be made; it is retried with backoff.
    Disconnected(String),
    /// Bytes skipped to resynchronise (logged with the bytes).
    Skipped(String),
}

/// A source of robot state.
pub trait StateSource: Send {
    /// The next event. Must be cancel-safe.
    fn next(&mut self) -> impl Future<Output = StateEvent> + Send;
}

/// Why a step failed.
#[derive(Debug, thiserror::Error)]
pub enum DriverError {
    /// No connection to the controller.
    #[error("controller unreachable: {0}")]
    Unreachable(String),
    /// The controller answered, but not OK (or with something unexpected).
    #[error("controller refused: {0}")]
    Refused(String),
}

/// Where safe commands go.
pub trait CommandSink: Send {
    /// Executes `step`; `Ok` carries the controller's acknowledgement.
    fn execute(&mut self, step: Step) -> impl Future<Output = Result<String, DriverError>> + Send;
    /// Keeps the channel up: connects if needed, else checks it (ping).
    fn keep_alive(&mut self) -> impl Future<Output = Result<(), DriverError>> + Send;
}

/// The logger socket of the RAPID servers.
pub struct AbbState {
    logger: ReconnectingLogger,
}

impl AbbState {
    /// A reconnecting client of the logger at `addr`, which gives a connection up after
    /// `silence` without data.
    pub fn new(
        addr: String,
        format: LoggerFormat,
        backoff: Backoff,
        connect_timeout: Duration,
        silence: Duration,
    ) -> Self {
        Self {
            logger: ReconnectingLogger::new(addr, format, backoff, connect_timeout)
                .with_silence_timeout(silence),
        }
    }
}

impl StateSource for AbbState {
    async fn next(&mut self) -> StateEvent {
        match self.logger.next_event().await {
            LoggerEvent::Connected { peer } => StateEvent::Connected(peer.to_string()),
            LoggerEvent::Frame(f) => {
                let received_ns = f.received_ns;
                match f.frame {
                    LoggerFrame::Joints {
                        joints,
                        positioner_deg,
                    } => StateEvent::Sample {
                        received_ns,
                        joints_deg: Some(joints.0),
                        positioner_deg,
                        tcp: None,
                    },
                    LoggerFrame::TextCartesian { pose, .. } => StateEvent::Sample {
                        received_ns,
                        joints_deg: None,
                        positioner_deg: None,
                        tcp: Some(pose),
                    },
                    LoggerFrame::TextJoints { joints, .. } => StateEvent::Sample {
                        received_ns,
                        joints_deg: Some(joints.0),
                        positioner_deg: None,
                        tcp: None,
                    },
                }
            }
            LoggerEvent::Skipped(bytes) => StateEvent::Skipped(format!("{bytes:?}")),
            LoggerEvent::Disconnected { error } => StateEvent::Disconnected(error.to_string()),
            LoggerEvent::ConnectFailed { error, retry_in } => {
                StateEvent::Disconnected(format!("{error}; retrying in {retry_in:?}"))
            }
        }
    }
}

/// The command socket of the RAPID servers, with the cell's IO map.
pub struct AbbCommands {
    addr: String,
    options: ClientOptions,
    client: Option<CommandClient>,
    map: IoMap,
}

impl AbbCommands {
    /// A command channel to `addr`; connection happens in [`CommandSink::keep_alive`].
    pub fn new(addr: String, options: ClientOptions, map: IoMap) -> Self {
        Self {
            addr,
            options,
            client: None,
            map,
        }
    }

    async fn connected(&mut self) -> Result<&mut CommandClient, DriverError> {
        if self.client.is_none() {
            let c = CommandClient::connect(self.addr.as_str(), self.options)
                .await
                .map_err(|e| DriverError::Unreachable(e.to_string()))?;
            tracing::info!(
                "Connected to the controller's command server at {}.",
                self.addr
            );
            self.client = Some(c);
        }
        self.client
            .as_mut()
            .ok_or_else(|| DriverError::Unreachable("no connection".into()))
    }
}

impl CommandSink for AbbCommands {
    async fn execute(&mut self, step: Step) -> Result<String, DriverError> {
        let commands = match step {
            Step::LaserPowerZero => self.map.laser_power_zero.clone(),
            Step::LaserOff => self.map.laser_off.clone(),
            Step::StopMotion => self.map.stop.clone(),
        };
        let stop = self.map.stop.clone();
        let client = self.connected().await?;
        let mut done = Vec::with_capacity(commands.len());
        for c in &commands {
            let mut sent = client.acknowledged(&c.request).await;
            if matches!(sent, Err(ClientError::Reply(ReplyError::BufferFull { .. }))) {
                // A full motion ring refuses the forced outputs too (SERVER_command.mod
                // checks the ring before any output): a streamed job is running. The stop
                // commands empty the ring, then the output goes again.
                tracing::warn!(
                    "{}: the controller's motion ring is full; stopping the motion first.",
                    c.text
                );
                let mut stopped = Ok(());
                for s in &stop {
                    stopped = client.acknowledged(&s.request).await;
                    if stopped.is_err() {
                        break;
                    }
                    done.push(format!("{}: OK (the ring was full)", s.text));
                }
                sent = match stopped {
                    Ok(()) => client.acknowledged(&c.request).await,
                    Err(e) => Err(e),
                };
            }
            if let Err(e) = sent {
                // After any error the RAPID command stream may be out of step: start afresh.
                self.client = None;
                let before = if done.is_empty() {
                    String::new()
                } else {
                    format!(" (after {})", done.join("; "))
                };
                return Err(DriverError::Refused(format!("{}: {e}{before}", c.text)));
            }
            done.push(format!("{}: OK", c.text));
        }
        Ok(done.join("; "))
    }

    async fn keep_alive(&mut self) -> Result<(), DriverError> {
        let client = self.connected().await?;
        if let Err(e) = client.ping().await {
            self.client = None;
            return Err(DriverError::Unreachable(e.to_string()));
        }
        Ok(())
    }
}
