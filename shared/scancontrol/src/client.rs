//! A tokio client of the emulator link ([`crate::protocol`]): control requests and the
//! profile stream over one connection, each buffer stamped with its host arrival time.
//!
//! ```no_run
//! # async fn demo() -> Result<(), layerguard_scancontrol::client::ClientError> {
//! use layerguard_scancontrol::client::EmulatorClient;
//! use layerguard_scancontrol::codec::decode;
//! use layerguard_scancontrol::layout::Reflection;
//!
//! let mut sensor = EmulatorClient::connect("127.0.0.1:7401").await?;
//! sensor.set_points(1280).await?;
//! let status = sensor.set_rate(2000.0).await?;
//! sensor.start().await?;
//! let received = sensor.next_profile().await?;
//! let profile = decode(&status.layout, Reflection::FIRST, &received.buffer);
//! # Ok(()) }
//! ```
//!
//! [`EmulatorClient::next_profile`] is cancel-safe (bytes read stay in the client's
//! buffer), so it can sit in a `select!` with a timeout. The request methods are not: a
//! request abandoned mid-way may leave its reply to be read by the next one.

use std::collections::VecDeque;
use std::io;

use thiserror::Error;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpStream, ToSocketAddrs};

use crate::host_now_ns;
use crate::protocol::{ErrorCode, Frame, FrameError, Status, parse_frame};

/// Profiles kept while waiting for a reply; older ones are dropped (and counted).
const QUEUE_LIMIT: usize = 4096;
const READ_CHUNK: usize = 64 * 1024;

/// What went wrong talking to the emulator.
#[derive(Debug, Error)]
pub enum ClientError {
    /// The connection failed, or closed inside a frame.
    #[error("emulator link I/O: {0}")]
    Io(#[from] io::Error),
    /// The emulator sent bytes that are not a frame.
    #[error("emulator link: {0}")]
    Frame(#[from] FrameError),
    /// The emulator answered with `ERROR`.
    #[error("the emulator refused the request ({code:?}): {message}")]
    Refused {
        /// Why it refused.
        code: ErrorCode,
        /// The emulator's explanation.
        message: String,
    },
    /// A frame the emulator should not send at that point (what it was).
    #[error("the emulator sent {0} where it should not")]
    Unexpected(&'static str),
    /// The emulator closed the connection between frames.
    #[error("the emulator closed the connection")]
    Closed,
}

/// One profile buffer as received.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReceivedProfile {
    /// Host wall-clock ns when the last byte of the buffer was read.
    pub arrival_ns: u64,
    /// The profile buffer, in the sensor's byte layout.
    pub buffer: Vec<u8>,
}

/// A connection to a profiler emulator.
pub struct EmulatorClient {
    link: FrameReader,
    queued: VecDeque<ReceivedProfile>,
    dropped: u64,
    status: Status,
}

impl EmulatorClient {
    /// Connects and reads the emulator's `HELLO`.
    pub async fn connect(addr: impl ToSocketAddrs) -> Result<Self, ClientError> {
        let stream = TcpStream::connect(addr).await?;
        stream.set_nodelay(true)?;
        let mut link = FrameReader {
            stream,
            rx: Vec::with_capacity(READ_CHUNK),
            start: 0,
            read_ns: 0,
        };
        let status = match link.next_frame().await?.0 {
            Frame::Hello(s) => s,
            Frame::Error { code, message } => return Err(ClientError::Refused { code, message }),
            _ => return Err(ClientError::Unexpected("something other than HELLO first")),
        };
        Ok(EmulatorClient {
            link,
            queued: VecDeque::new(),
            dropped: 0,
            status,
        })
    }

    /// The emulator's state as of the last reply.
    pub fn status(&self) -> &Status {
        &self.status
    }

    /// Profiles dropped because more than 4096 arrived while a reply was awaited.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Asks for the emulator's status.
    pub async fn query(&mut self) -> Result<Status, ClientError> {
        self.request(Frame::Query).await
    }

    /// Sets points per profile (160, 320, 640 or 1280).
    pub async fn set_points(&mut self, points: u16) -> Result<Status, ClientError> {
        self.request(Frame::SetPoints(points)).await
    }

    /// Sets profiles per second (0 < rate ≤ 2000).
    pub async fn set_rate(&mut self, rate_hz: f64) -> Result<Status, ClientError> {
        self.request(Frame::SetRate(rate_hz)).await
    }

    /// Starts the profile stream.
    pub async fn start(&mut self) -> Result<Status, ClientError> {
        self.request(Frame::Start).await
    }

    /// Stops the profile stream.
    pub async fn stop(&mut self) -> Result<Status, ClientError> {
        self.request(Frame::Stop).await
    }

    /// The next profile buffer (cancel-safe).
    pub async fn next_profile(&mut self) -> Result<ReceivedProfile, ClientError> {
        if let Some(p) = self.queued.pop_front() {
            return Ok(p);
        }
        loop {
            match self.link.next_frame().await? {
                (Frame::Profile(buffer), arrival_ns) => {
                    return Ok(ReceivedProfile { arrival_ns, buffer });
                }
                (Frame::Status(s), _) => self.status = s,
                (Frame::Error { code, message }, _) => {
                    return Err(ClientError::Refused { code, message });
                }
                _ => return Err(ClientError::Unexpected("a client frame or a second HELLO")),
            }
        }
    }

    async fn request(&mut self, frame: Frame) -> Result<Status, ClientError> {
        let mut out = Vec::with_capacity(16);
        frame.encode(&mut out);
        self.link.stream.write_all(&out).await?;
        loop {
            match self.link.next_frame().await? {
                (Frame::Status(s), _) => {
                    self.status = s;
                    return Ok(s);
                }
                (Frame::Error { code, message }, _) => {
                    return Err(ClientError::Refused { code, message });
                }
                (Frame::Profile(buffer), arrival_ns) => {
                    if self.queued.len() == QUEUE_LIMIT {
                        self.queued.pop_front();
                        self.dropped += 1;
                    }
                    self.queued
                        .push_back(ReceivedProfile { arrival_ns, buffer });
                }
                _ => return Err(ClientError::Unexpected("a client frame or a second HELLO")),
            }
        }
    }
}

/// The read side: bytes received but not yet parsed stay in `rx`.
struct FrameReader {
    stream: TcpStream,
    rx: Vec<u8>,
    start: usize,
    read_ns: u64,
}

impl FrameReader {
    /// The next frame and the host time of the read that completed it. Cancel-safe: a
    /// cancelled read loses no bytes (`read_buf` appends to `rx` only what it read).
    async fn next_frame(&mut self) -> Result<(Frame, u64), ClientError> {
        loop {
            if let Some((frame, used)) = parse_frame(&self.rx[self.start..])? {
                self.start += used;
                return Ok((frame, self.read_ns));
            }
            if self.start > 0 {
                self.rx.drain(..self.start);
                self.start = 0;
            }
            self.rx.reserve(READ_CHUNK);
            if self.stream.read_buf(&mut self.rx).await? == 0 {
                return Err(if self.rx.is_empty() {
                    ClientError::Closed
                } else {
                    ClientError::Io(io::Error::new(
                        io::ErrorKind::UnexpectedEof,
                        "connection closed inside a frame",
                    ))
                });
            }
            self.read_ns = host_now_ns();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::layout::{BufferLayout, SensorModel};
    use crate::protocol::encode_profile;
    use std::time::Duration;
    use tokio::net::TcpListener;
    use tokio::time::timeout;

    const WAIT: Duration = Duration::from_secs(5);

    fn status(streaming: bool) -> Status {
        Status {
            layout: BufferLayout::layerguard(SensorModel::Sc29xx50, 160).unwrap(),
            rate_hz: 100.0,
            streaming,
            latency_us: 0,
        }
    }

    /// A scripted peer: the client must queue profiles that arrive before a reply, and a
    /// `next_profile` cancelled while a frame is half-received must lose nothing.
    #[tokio::test]
    async fn profiles_around_replies_are_kept_and_reads_are_cancel_safe() {
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let (half_sent_tx, half_sent_rx) = tokio::sync::oneshot::channel::<()>();
        let (go_on_tx, go_on_rx) = tokio::sync::oneshot::channel::<()>();
        let server = tokio::spawn(async move {
            let (mut s, _) = listener.accept().await.unwrap();
            let mut out = Vec::new();
            Frame::Hello(status(false)).encode(&mut out);
            s.write_all(&out).await.unwrap();
            let mut req = [0u8; 5];
            s.read_exact(&mut req).await.unwrap();
            assert_eq!(parse_frame(&req).unwrap().unwrap().0, Frame::Start);
            out.clear();
            for k in 0..3u8 {
                encode_profile(&[k; 1280], &mut out);
            }
            Frame::Status(status(true)).encode(&mut out);
            let mut half = Vec::new();
            encode_profile(&[9; 1280], &mut half);
            out.extend_from_slice(&half[..600]);
            s.write_all(&out).await.unwrap();
            half_sent_tx.send(()).unwrap();
            go_on_rx.await.unwrap();
            s.write_all(&half[600..]).await.unwrap();
        });

        let mut c = timeout(WAIT, EmulatorClient::connect(addr))
            .await
            .unwrap()
            .unwrap();
        assert!(!c.status().streaming);
        let s = timeout(WAIT, c.start()).await.unwrap().unwrap();
        assert!(s.streaming && c.status().streaming);
        for k in 0..3u8 {
            let p = timeout(WAIT, c.next_profile()).await.unwrap().unwrap();
            assert_eq!(p.buffer, vec![k; 1280]);
            assert!(p.arrival_ns > 0);
        }
        timeout(WAIT, half_sent_rx).await.unwrap().unwrap();
        // The fourth profile is half there: a short wait gives up without losing bytes.
        assert!(
            timeout(Duration::from_millis(50), c.next_profile())
                .await
                .is_err()
        );
        go_on_tx.send(()).unwrap();
        let p = timeout(WAIT, c.next_profile()).await.unwrap().unwrap();
        assert_eq!(p.buffer, vec![9; 1280]);
        timeout(WAIT, server).await.unwrap().unwrap();
        assert!(matches!(
            timeout(WAIT, c.next_profile()).await.unwrap(),
            Err(ClientError::Closed)
        ));
    }
}
