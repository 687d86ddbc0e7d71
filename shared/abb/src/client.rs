//! Tokio clients of the two sockets, thin loops around the sans-IO core.
//!
//! - [`CommandClient`]: one connection to the command server; one request at a time
//!   (the server reads one string per receive, so requests are never pipelined), each
//!   reply under a timeout. After an error that leaves the connection out of step (a
//!   timeout, a malformed or unexpected reply, a socket error) every later request fails
//!   with [`ClientError::OutOfStep`]: reconnect.
//! - [`LoggerClient`]: one connection to the logger; frames stamped with the wall clock
//!   when their bytes arrived (the raw logger sends no time of its own).
//! - [`ReconnectingLogger`]: a logger client that reconnects with exponential backoff and
//!   reports each drop and reconnection as an event, so a consumer sees the gap.

use std::fmt::Display;
use std::io;
use std::net::SocketAddr;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use nalgebra::Isometry3;
use thiserror::Error;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpStream, ToSocketAddrs};
use tokio::time::{Instant, sleep_until, timeout, timeout_at};

use crate::command::{
    EncodeError, JointsDeg, RawBytes, Reply, ReplyError, Request, Speed, parse_reply,
};
use crate::logger::{Decoded, DecoderStats, LoggerDecoder, LoggerFormat, LoggerFrame};

/// Nanoseconds since the UNIX epoch on the host's wall clock (`CLOCK_REALTIME`), the
/// time base of every layerguard timestamp; 0 if the clock is set before 1970.
pub fn wall_clock_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

/// Timeouts of a [`CommandClient`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClientOptions {
    /// TCP connect. Default 2.5 s (open_abb's `abb.py`).
    pub connect_timeout: Duration,
    /// From sending a request to its complete reply. Default 2 s: the server answers in
    /// milliseconds, but the first request after connecting waits out the module's
    /// `WaitTime 0.5` after `SocketAccept`.
    pub reply_timeout: Duration,
}

impl Default for ClientOptions {
    fn default() -> Self {
        ClientOptions {
            connect_timeout: Duration::from_millis(2500),
            reply_timeout: Duration::from_secs(2),
        }
    }
}

/// How long a reply that ends in a number (codes 3 and 4) must stay quiet to be whole: the
/// rest of one SocketSend arrives within microseconds on a LAN.
pub const REPLY_SETTLE: Duration = Duration::from_millis(20);

/// What can go wrong talking to the controller.
#[derive(Debug, Error)]
pub enum ClientError {
    /// The TCP connection could not be made.
    #[error("could not connect to {addr}: {source}")]
    Connect {
        /// Where to.
        addr: String,
        /// Why.
        source: io::Error,
    },
    /// The TCP connection was not made in time.
    #[error("no connection to {addr} within {timeout:?}")]
    ConnectTimeout {
        /// Where to.
        addr: String,
        /// The bound.
        timeout: Duration,
    },
    /// Reading or writing the socket failed.
    #[error("socket error: {0}")]
    Io(#[from] io::Error),
    /// The reply did not complete in time.
    #[error("no complete reply to request {code} within {timeout:?}; received {partial}")]
    Timeout {
        /// The request's code.
        code: u16,
        /// The bound.
        timeout: Duration,
        /// What had arrived.
        partial: RawBytes,
    },
    /// The logger stream sent nothing for this long: a half-open link (a controller that
    /// lost power sends no FIN), so the connection is given up and made again.
    #[error("the logger sent nothing for {0:?}")]
    Silent(Duration),
    /// The controller closed the connection.
    #[error("the controller closed the connection; unread bytes {partial}")]
    Closed {
        /// What had arrived of an incomplete reply or frame.
        partial: RawBytes,
    },
    /// The controller answered, but not with the success asked for.
    #[error(transparent)]
    Reply(#[from] ReplyError),
    /// The request could not be encoded; nothing was sent.
    #[error(transparent)]
    Encode(#[from] EncodeError),
    /// An earlier error left the connection out of step with the server.
    #[error("the connection is out of step after an earlier error; reconnect")]
    OutOfStep,
}

impl ClientError {
    /// Whether the connection can still be used after this error.
    fn keeps_sync(&self) -> bool {
        match self {
            ClientError::Reply(e) => e.keeps_sync(),
            ClientError::Encode(_) => true,
            _ => false,
        }
    }
}

async fn connect<A: ToSocketAddrs + Display>(
    addr: A,
    limit: Duration,
) -> Result<TcpStream, ClientError> {
    let name = addr.to_string();
    match timeout(limit, TcpStream::connect(addr)).await {
        Err(_) => Err(ClientError::ConnectTimeout {
            addr: name,
            timeout: limit,
        }),
        Ok(Err(source)) => Err(ClientError::Connect { addr: name, source }),
        Ok(Ok(stream)) => {
            // Requests are tiny and latency matters more than segments.
            stream.set_nodelay(true)?;
            Ok(stream)
        }
    }
}

/// A connection to the command server.
#[derive(Debug)]
pub struct CommandClient {
    stream: TcpStream,
    peer: SocketAddr,
    options: ClientOptions,
    out_of_step: bool,
    stale_bytes: u64,
}

impl CommandClient {
    /// Connects to the command server at `addr` (`"192.168.30.4:5000"`).
    pub async fn connect<A: ToSocketAddrs + Display>(
        addr: A,
        options: ClientOptions,
    ) -> Result<Self, ClientError> {
        let stream = connect(addr, options.connect_timeout).await?;
        let peer = stream.peer_addr()?;
        Ok(CommandClient {
            stream,
            peer,
            options,
            out_of_step: false,
            stale_bytes: 0,
        })
    }

    /// The server's address.
    pub fn peer(&self) -> SocketAddr {
        self.peer
    }

    /// Bytes that arrived outside any reply (late or unsolicited) and were dropped
    /// before sending a request.
    pub fn stale_bytes_discarded(&self) -> u64 {
        self.stale_bytes
    }

    /// Sends `request` and waits for its reply. For [`Request::Close`] it waits for the
    /// server to hang up instead, and the connection is over ([`CommandClient::close`]
    /// says so in its type).
    pub async fn request(&mut self, request: &Request) -> Result<Reply, ClientError> {
        if self.out_of_step {
            return Err(ClientError::OutOfStep);
        }
        if !request.expects_reply() {
            self.out_of_step = true;
            return self.hang_up().await.map(|()| Reply::Done);
        }
        let result = self.exchange(request).await;
        if let Err(e) = &result {
            self.out_of_step |= !e.keeps_sync();
        }
        result
    }

    async fn exchange(&mut self, request: &Request) -> Result<Reply, ClientError> {
        let bytes = request.encode()?;
        self.discard_stale()?;
        let limit = self.options.reply_timeout;
        let deadline = Instant::now() + limit;
        let code = request.code();
        let timed_out = |partial: &[u8]| ClientError::Timeout {
            code,
            timeout: limit,
            partial: RawBytes(partial.to_vec()),
        };
        // One write: the server parses whatever one receive returns as one message.
        timeout_at(deadline, self.stream.write_all(&bytes))
            .await
            .map_err(|_| timed_out(&[]))??;
        let mut reply = Vec::new();
        let mut chunk = [0u8; 256];
        loop {
            let n = timeout_at(deadline, self.stream.read(&mut chunk))
                .await
                .map_err(|_| timed_out(&reply))??;
            if n == 0 {
                return Err(ClientError::Closed {
                    partial: RawBytes(reply),
                });
            }
            reply.extend_from_slice(&chunk[..n]);
            // Parse; while a reply that ends in a number keeps growing, parse again.
            while let Some(result) = parse_reply(request, &reply) {
                if result.is_err() || !request.reply_ends_in_a_number() {
                    return result.map_err(ClientError::from);
                }
                // The server ends no reply: "4 1 … 6" may be all of "4 1 … 60.5" or its
                // first read. A reply is one SocketSend, so the rest, if any, follows at
                // once: it must stay quiet for REPLY_SETTLE to be whole.
                match timeout(REPLY_SETTLE, self.stream.read(&mut chunk)).await {
                    Err(_) | Ok(Ok(0)) => return result.map_err(ClientError::from),
                    Ok(Ok(n)) => reply.extend_from_slice(&chunk[..n]),
                    Ok(Err(e)) => return Err(e.into()),
                }
            }
        }
    }

    /// Drops bytes already waiting on the socket: nothing is due before a request.
    fn discard_stale(&mut self) -> Result<(), ClientError> {
        let mut chunk = [0u8; 256];
        loop {
            match self.stream.try_read(&mut chunk) {
                Ok(0) => {
                    return Err(ClientError::Closed {
                        partial: RawBytes::default(),
                    });
                }
                Ok(n) => {
                    self.stale_bytes += n as u64;
                    tracing::warn!(
                        bytes = %RawBytes(chunk[..n].to_vec()),
                        "Dropped bytes the controller sent outside any reply."
                    );
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => return Ok(()),
                Err(e) => return Err(e.into()),
            }
        }
    }

    /// Ping (code 0).
    pub async fn ping(&mut self) -> Result<(), ClientError> {
        self.done(&Request::Ping).await
    }

    /// The six robot joints (code 4), degrees.
    pub async fn get_joints(&mut self) -> Result<JointsDeg, ClientError> {
        match self.request(&Request::GetJoints).await? {
            Reply::Joints(j) => Ok(j),
            _ => Err(wrong_shape(&Request::GetJoints)),
        }
    }

    /// The TCP of the current tool in the current work object (code 3), mm.
    pub async fn get_cartesian(&mut self) -> Result<Isometry3<f64>, ClientError> {
        match self.request(&Request::GetCartesian).await? {
            Reply::Cartesian(pose) => Ok(pose),
            _ => Err(wrong_shape(&Request::GetCartesian)),
        }
    }

    /// Sets the tool frame relative to the flange (code 6), mm.
    pub async fn set_tool(&mut self, tool: &Isometry3<f64>) -> Result<(), ClientError> {
        self.done(&Request::SetTool(*tool)).await
    }

    /// Sets the work object's object frame (code 7), mm.
    pub async fn set_work_object(&mut self, wobj: &Isometry3<f64>) -> Result<(), ClientError> {
        self.done(&Request::SetWorkObject(*wobj)).await
    }

    /// Sets the speed of later moves (code 8).
    pub async fn set_speed(&mut self, speed: Speed) -> Result<(), ClientError> {
        self.done(&Request::SetSpeed(speed)).await
    }

    /// Forces group output `index` of the module's table to `value` (code 85).
    pub async fn force_group_output(&mut self, index: u8, value: u32) -> Result<(), ClientError> {
        self.done(&Request::ForceGroupOutput { index, value }).await
    }

    /// Sends any request answered by a plain acknowledgement (outputs, cancel motion).
    pub async fn acknowledged(&mut self, request: &Request) -> Result<(), ClientError> {
        self.done(request).await
    }

    /// Forces analog output `index` of the module's table to `value` (code 86).
    pub async fn force_analog_output(&mut self, index: u8, value: f64) -> Result<(), ClientError> {
        self.done(&Request::ForceAnalogOutput { index, value })
            .await
    }

    /// Forces digital output `index` of the module's table (code 87).
    pub async fn force_digital_output(&mut self, index: u8, on: bool) -> Result<(), ClientError> {
        self.done(&Request::ForceDigitalOutput { index, on }).await
    }

    /// Cancels motion (code 100).
    pub async fn cancel_motion(&mut self) -> Result<(), ClientError> {
        self.done(&Request::CancelMotion).await
    }

    async fn done(&mut self, request: &Request) -> Result<(), ClientError> {
        match self.request(request).await? {
            Reply::Done => Ok(()),
            _ => Err(wrong_shape(request)),
        }
    }

    /// Closes the session (code 99): the server resets its outputs and closes the socket
    /// without a reply. Returns once the server has closed, within the reply timeout.
    pub async fn close(mut self) -> Result<(), ClientError> {
        if self.out_of_step {
            return Err(ClientError::OutOfStep);
        }
        self.hang_up().await
    }

    async fn hang_up(&mut self) -> Result<(), ClientError> {
        let bytes = Request::Close.encode()?;
        let limit = self.options.reply_timeout;
        let deadline = Instant::now() + limit;
        let timed_out = || ClientError::Timeout {
            code: Request::Close.code(),
            timeout: limit,
            partial: RawBytes::default(),
        };
        timeout_at(deadline, self.stream.write_all(&bytes))
            .await
            .map_err(|_| timed_out())??;
        let mut chunk = [0u8; 256];
        loop {
            let read = timeout_at(deadline, self.stream.read(&mut chunk)).await;
            match read.map_err(|_| timed_out())? {
                Ok(0) => return Ok(()),
                Ok(n) => self.stale_bytes += n as u64,
                // A reset instead of an orderly close is still a closed session.
                Err(e) if e.kind() == io::ErrorKind::ConnectionReset => return Ok(()),
                Err(e) => return Err(e.into()),
            }
        }
    }
}

/// A reply of another request's shape; [`parse_reply`] never returns one, this keeps the
/// typed helpers total without a panic.
fn wrong_shape(request: &Request) -> ClientError {
    ClientError::Reply(ReplyError::Malformed {
        code: request.code(),
        reason: "a reply of another request's shape",
        raw: RawBytes::default(),
    })
}

/// A logger frame with the wall-clock time its last byte was read.
#[derive(Debug, Clone, PartialEq)]
pub struct StampedFrame {
    /// [`wall_clock_ns`] when the read that completed the frame returned.
    pub received_ns: u64,
    /// The frame.
    pub frame: LoggerFrame,
}

/// What a logger connection yields.
#[derive(Debug, Clone, PartialEq)]
pub enum LoggerItem {
    /// A frame.
    Frame(StampedFrame),
    /// Bytes skipped to line up with the next frame (counted in [`LoggerClient::stats`]).
    Skipped(RawBytes),
}

/// A connection to the logger.
#[derive(Debug)]
pub struct LoggerClient {
    stream: TcpStream,
    peer: SocketAddr,
    decoder: LoggerDecoder,
    last_read_ns: u64,
}

impl LoggerClient {
    /// Connects to the logger at `addr` (`"192.168.30.4:5001"`).
    pub async fn connect<A: ToSocketAddrs + Display>(
        addr: A,
        format: LoggerFormat,
        connect_timeout: Duration,
    ) -> Result<Self, ClientError> {
        let stream = connect(addr, connect_timeout).await?;
        let peer = stream.peer_addr()?;
        Ok(LoggerClient {
            stream,
            peer,
            decoder: LoggerDecoder::new(format),
            last_read_ns: 0,
        })
    }

    /// The server's address.
    pub fn peer(&self) -> SocketAddr {
        self.peer
    }

    /// Frames and skipped bytes so far.
    pub fn stats(&self) -> DecoderStats {
        self.decoder.stats()
    }

    /// The next frame or skipped run. Waits as long as the server is silent: bound it
    /// with a timeout to detect a stale stream. Cancel-safe (no data is lost if the
    /// future is dropped), so it can sit in a `select!`.
    pub async fn next(&mut self) -> Result<LoggerItem, ClientError> {
        let mut chunk = [0u8; 4096];
        loop {
            match self.decoder.next_decoded() {
                Some(Decoded::Frame(frame)) => {
                    return Ok(LoggerItem::Frame(StampedFrame {
                        received_ns: self.last_read_ns,
                        frame,
                    }));
                }
                Some(Decoded::Skipped(bytes)) => return Ok(LoggerItem::Skipped(bytes)),
                None => {}
            }
            let n = self.stream.read(&mut chunk).await?;
            if n == 0 {
                return Err(ClientError::Closed {
                    partial: RawBytes(self.decoder.take_pending()),
                });
            }
            self.last_read_ns = wall_clock_ns();
            self.decoder.push(&chunk[..n]);
        }
    }
}

/// Exponential backoff between reconnection attempts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Backoff {
    /// Wait after the first failed attempt. Default 100 ms.
    pub initial: Duration,
    /// The wait doubles up to this. Default 5 s.
    pub max: Duration,
}

impl Default for Backoff {
    fn default() -> Self {
        Backoff {
            initial: Duration::from_millis(100),
            max: Duration::from_secs(5),
        }
    }
}

/// What a [`ReconnectingLogger`] reports.
#[derive(Debug)]
pub enum LoggerEvent {
    /// A connection is up; frames follow.
    Connected {
        /// The server's address.
        peer: SocketAddr,
    },
    /// A frame.
    Frame(StampedFrame),
    /// Bytes skipped to line up with the next frame.
    Skipped(RawBytes),
    /// The connection dropped; reconnection starts right away.
    Disconnected {
        /// Why.
        error: ClientError,
    },
    /// A connection attempt failed; the next one comes after `retry_in`.
    ConnectFailed {
        /// Why.
        error: ClientError,
        /// The backoff before the next attempt.
        retry_in: Duration,
    },
}

/// A logger client that reconnects by itself.
#[derive(Debug)]
pub struct ReconnectingLogger {
    addr: String,
    format: LoggerFormat,
    backoff: Backoff,
    connect_timeout: Duration,
    client: Option<LoggerClient>,
    delay: Duration,
    retry_at: Option<Instant>,
    /// Give a connection up after this long without data (`None`: wait for ever).
    silence: Option<Duration>,
    /// When the current connection last delivered something.
    last_data: Instant,
}

impl ReconnectingLogger {
    /// A client of the logger at `addr`; the first call to
    /// [`ReconnectingLogger::next_event`] connects.
    pub fn new(
        addr: impl Into<String>,
        format: LoggerFormat,
        backoff: Backoff,
        connect_timeout: Duration,
    ) -> Self {
        ReconnectingLogger {
            addr: addr.into(),
            format,
            backoff,
            connect_timeout,
            client: None,
            delay: backoff.initial,
            retry_at: None,
            silence: None,
            last_data: Instant::now(),
        }
    }

    /// Drops and remakes a connection that delivers nothing for `silence` (the RAPID
    /// logger sends every 20 ms; a half-open TCP link never errors on its own). The
    /// deadline survives cancellation of [`ReconnectingLogger::next_event`].
    pub fn with_silence_timeout(mut self, silence: Duration) -> Self {
        self.silence = Some(silence);
        self
    }

    /// Decoder counters of the current connection, if any.
    pub fn stats(&self) -> Option<DecoderStats> {
        self.client.as_ref().map(LoggerClient::stats)
    }

    /// The next event. Cancel-safe.
    pub async fn next_event(&mut self) -> LoggerEvent {
        if let Some(client) = &mut self.client {
            let item = match self.silence {
                Some(silence) => timeout_at(self.last_data + silence, client.next())
                    .await
                    .unwrap_or(Err(ClientError::Silent(silence))),
                None => client.next().await,
            };
            if item.is_ok() {
                self.last_data = Instant::now();
            }
            return match item {
                Ok(LoggerItem::Frame(frame)) => LoggerEvent::Frame(frame),
                Ok(LoggerItem::Skipped(bytes)) => LoggerEvent::Skipped(bytes),
                Err(error) => {
                    self.client = None;
                    self.retry_at = None;
                    LoggerEvent::Disconnected { error }
                }
            };
        }
        if let Some(at) = self.retry_at {
            sleep_until(at).await;
        }
        match LoggerClient::connect(self.addr.as_str(), self.format, self.connect_timeout).await {
            Ok(client) => {
                let peer = client.peer();
                self.client = Some(client);
                self.last_data = Instant::now();
                self.delay = self.backoff.initial;
                self.retry_at = None;
                LoggerEvent::Connected { peer }
            }
            Err(error) => {
                let retry_in = self.delay;
                self.retry_at = Some(Instant::now() + retry_in);
                self.delay = (self.delay * 2).min(self.backoff.max);
                LoggerEvent::ConnectFailed { error, retry_in }
            }
        }
    }
}
