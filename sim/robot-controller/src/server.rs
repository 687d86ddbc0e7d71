//! The sockets around the [`Controller`]: the command server, the logger, the sim link and
//! the job's start, each a tokio task; [`Emulator`] is the handle that starts and stops
//! them and reads the controller back.
//!
//! The controller sits behind one mutex, held only for a call into the synchronous core
//! (never across an await). Each server listens, serves one client at a time as the
//! RAPID task does (a second client waits in the listen queue, unserved), and when its
//! client goes it closes the listening socket too (resetting whoever waited) and listens
//! again on the same address.

use std::net::SocketAddr;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use layerguard_abb::command::MAX_MESSAGE_LEN;
use layerguard_abb::logger::{encode_raw_frame, encode_text_cartesian, encode_text_joints};
use layerguard_abb::{JointsDeg, LoggerFormat, wall_clock_ns};
use thiserror::Error;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpSocket, TcpStream};
use tokio::sync::{Notify, broadcast, watch};
use tokio::task::JoinHandle;
use tokio::time::{Instant, MissedTickBehavior, interval, sleep, timeout};
use tracing::{info, warn};

use crate::config::{CommandConfig, Config, ConfigError, JobStart, LoggerConfig};
use crate::controller::{Action, Controller, ControllerError, Phase, Sample, Snapshot};
use crate::path::{PathError, tool_path};

/// Why the emulator does not start.
#[derive(Debug, Error)]
pub enum StartError {
    /// A configuration value is out of range.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// There is no tool path.
    #[error(transparent)]
    Path(#[from] PathError),
    /// The controller cannot run the job.
    #[error(transparent)]
    Controller(#[from] ControllerError),
    /// A listen address is taken or invalid.
    #[error("cannot listen for the {what} on {addr}: {source}")]
    Bind {
        /// Which server.
        what: &'static str,
        /// Where.
        addr: SocketAddr,
        /// Why.
        source: std::io::Error,
    },
}

/// State shared by the tasks.
struct Shared {
    controller: Mutex<Controller>,
    changes: watch::Sender<u64>,
    /// The last pose line and the `END` line, once the path is done.
    end: Mutex<Option<(Arc<str>, Arc<str>)>>,
    first_command_client: Notify,
}

impl Shared {
    /// Runs `f` on the controller and wakes waiters if it changed something discrete.
    fn with<R>(&self, f: impl FnOnce(&mut Controller) -> R) -> R {
        let mut controller = self
            .controller
            .lock()
            .unwrap_or_else(PoisonError::into_inner);
        let before = controller.changes();
        let result = f(&mut controller);
        if controller.changes() != before {
            self.changes.send_replace(controller.changes());
        }
        result
    }

    fn end(&self) -> Option<(Arc<str>, Arc<str>)> {
        self.end
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }
}

/// A running emulator.
pub struct Emulator {
    command_addr: SocketAddr,
    planner_addr: Option<SocketAddr>,
    logger_addr: SocketAddr,
    sim_link_addr: SocketAddr,
    shared: Arc<Shared>,
    stop: watch::Sender<bool>,
    tasks: Vec<JoinHandle<()>>,
}

/// Binds `addr` without listening yet: the port is taken (and known) while a connect to
/// it is refused, as before a RAPID task's `SocketListen`.
fn reserve(what: &'static str, addr: SocketAddr) -> Result<(TcpSocket, SocketAddr), StartError> {
    let bind_error = |source| StartError::Bind { what, addr, source };
    let socket = if addr.is_ipv4() {
        TcpSocket::new_v4()
    } else {
        TcpSocket::new_v6()
    }
    .map_err(bind_error)?;
    socket.set_reuseaddr(true).map_err(bind_error)?;
    socket.bind(addr).map_err(bind_error)?;
    let local = socket.local_addr().map_err(bind_error)?;
    Ok((socket, local))
}

async fn bind(
    what: &'static str,
    addr: SocketAddr,
) -> Result<(TcpListener, SocketAddr), StartError> {
    let bind_error = |source| StartError::Bind { what, addr, source };
    let listener = TcpListener::bind(addr).await.map_err(bind_error)?;
    let local = listener.local_addr().map_err(bind_error)?;
    Ok((listener, local))
}

impl Emulator {
    /// Checks the configuration and the job, binds the three servers (port 0 picks free
    /// ports) and starts them. Dropping the handle stops them too.
    pub async fn start(config: Config) -> Result<Emulator, StartError> {
        config.check()?;
        let path = tool_path(config.job.scene.as_deref())?;
        let controller = Controller::new(&config, path, std::time::Instant::now())?;
        let (command, command_addr) = bind("command server", config.command.bind).await?;
        let planner = match config.command.planner_bind {
            Some(addr) => Some(bind("planner's command server", addr).await?),
            None => None,
        };
        let planner_addr = planner.as_ref().map(|(_, a)| *a);
        let (logger, logger_addr) = reserve("logger", config.logger.bind)?;
        let logger = if config.logger.start_delay_ms == 0 {
            let listen_error = |source| StartError::Bind {
                what: "logger",
                addr: logger_addr,
                source,
            };
            LoggerPort::Listening(logger.listen(1024).map_err(listen_error)?)
        } else {
            LoggerPort::Held(logger)
        };
        let (sim_link, sim_link_addr) = bind("sim link", config.sim_link.bind).await?;
        let shared = Arc::new(Shared {
            controller: Mutex::new(controller),
            changes: watch::Sender::new(0),
            end: Mutex::new(None),
            first_command_client: Notify::new(),
        });
        let (stop, _) = watch::channel(false);
        let (lines, _) = broadcast::channel(4096);
        let period = Duration::from_micros(config.sim_link.period_us);
        let mut tasks = vec![
            tokio::spawn(command_server(
                command,
                command_addr,
                config.command.clone(),
                shared.clone(),
                stop.subscribe(),
            )),
            tokio::spawn(logger_server(
                logger,
                logger_addr,
                config.logger.clone(),
                shared.clone(),
                stop.subscribe(),
            )),
            tokio::spawn(sim_link_sampler(
                shared.clone(),
                lines.clone(),
                period,
                stop.subscribe(),
            )),
            tokio::spawn(sim_link_server(
                sim_link,
                shared.clone(),
                lines,
                stop.subscribe(),
            )),
            tokio::spawn(job(
                shared.clone(),
                config.job.start,
                config.job.start_delay_ms,
                stop.subscribe(),
            )),
        ];
        if let Some((listener, addr)) = planner {
            tasks.push(tokio::spawn(command_server(
                listener,
                addr,
                config.command.clone(),
                shared.clone(),
                stop.subscribe(),
            )));
            info!("The planner's command server listens on {addr}.");
        }
        info!(
            "The robot emulator listens: command {command_addr}, logger {logger_addr}, sim link {sim_link_addr}."
        );
        Ok(Emulator {
            command_addr,
            planner_addr,
            logger_addr,
            sim_link_addr,
            shared,
            stop,
            tasks,
        })
    }

    /// The command server's address.
    pub fn command_addr(&self) -> SocketAddr {
        self.command_addr
    }

    /// The planner's command server's address, when configured.
    pub fn planner_addr(&self) -> Option<SocketAddr> {
        self.planner_addr
    }

    /// The logger's address.
    pub fn logger_addr(&self) -> SocketAddr {
        self.logger_addr
    }

    /// The sim link's address.
    pub fn sim_link_addr(&self) -> SocketAddr {
        self.sim_link_addr
    }

    /// The controller's state now.
    pub fn snapshot(&self) -> Snapshot {
        self.shared.with(|c| {
            c.sample(std::time::Instant::now());
            c.snapshot()
        })
    }

    /// Waits until `pred` holds for the controller's state, re-checking on every discrete
    /// change (IO, phase, request); `None` if it does not within `limit`.
    pub async fn wait_until(
        &self,
        limit: Duration,
        pred: impl Fn(&Snapshot) -> bool,
    ) -> Option<Snapshot> {
        let mut changes = self.shared.changes.subscribe();
        timeout(limit, async {
            loop {
                let snapshot = self.snapshot();
                if pred(&snapshot) {
                    return snapshot;
                }
                if changes.changed().await.is_err() {
                    std::future::pending::<()>().await;
                }
            }
        })
        .await
        .ok()
    }

    /// Stops every task and closes every socket.
    pub async fn shutdown(self) {
        self.stop.send_replace(true);
        for task in self.tasks {
            if let Err(e) = task.await {
                warn!("An emulator task ended badly: {e}.");
            }
        }
        info!("The robot emulator stopped.");
    }
}

/// Resolves when the emulator is told to stop (or its handle is gone).
async fn stopped(stop: &mut watch::Receiver<bool>) {
    let _ = stop.wait_for(|s| *s).await;
}

/// Waits `ms`; `false` if told to stop meanwhile.
async fn pause(ms: u64, stop: &mut watch::Receiver<bool>) -> bool {
    tokio::select! {
        () = sleep(Duration::from_millis(ms)) => true,
        () = stopped(stop) => false,
    }
}

/// Listens again on `addr` after the previous listener closed; retries while the port is
/// not free yet.
async fn relisten(
    what: &str,
    addr: SocketAddr,
    stop: &mut watch::Receiver<bool>,
) -> Option<TcpListener> {
    let mut warned = false;
    loop {
        match TcpListener::bind(addr).await {
            Ok(listener) => return Some(listener),
            Err(e) if !warned => {
                warn!("The {what} cannot listen on {addr} again yet ({e}); retrying.");
                warned = true;
            }
            Err(_) => {}
        }
        if !pause(100, stop).await {
            return None;
        }
    }
}

/// Accepts one client; `None` when told to stop.
async fn accept(
    what: &str,
    listener: &TcpListener,
    stop: &mut watch::Receiver<bool>,
) -> Option<TcpStream> {
    loop {
        let accepted = tokio::select! {
            r = listener.accept() => r,
            () = stopped(stop) => return None,
        };
        match accepted {
            Ok((stream, peer)) => {
                info!("The {what} serves {peer}.");
                return Some(stream);
            }
            Err(e) => {
                warn!("The {what} could not accept a client: {e}.");
                if !pause(100, stop).await {
                    return None;
                }
            }
        }
    }
}

async fn command_server(
    first: TcpListener,
    addr: SocketAddr,
    config: CommandConfig,
    shared: Arc<Shared>,
    mut stop: watch::Receiver<bool>,
) {
    let mut next = Some(first);
    loop {
        let listener = match next.take() {
            Some(l) => l,
            None => match relisten("command server", addr, &mut stop).await {
                Some(l) => l,
                None => return,
            },
        };
        let Some(mut stream) = accept("command server", &listener, &mut stop).await else {
            return;
        };
        shared.first_command_client.notify_one();
        if !pause(config.accept_delay_ms, &mut stop).await {
            return;
        }
        if !serve_commands(&mut stream, &config, &shared, &mut stop).await {
            return;
        }
        // Closing the listener with the client resets a second client waiting in its queue.
        drop(listener);
    }
}

/// Serves one command client until it goes; `false` when told to stop.
async fn serve_commands(
    stream: &mut TcpStream,
    config: &CommandConfig,
    shared: &Shared,
    stop: &mut watch::Receiver<bool>,
) -> bool {
    // One SocketReceive \Str: whatever has arrived, at most 80 characters.
    let mut buf = [0u8; MAX_MESSAGE_LEN];
    loop {
        let read = tokio::select! {
            r = stream.read(&mut buf) => r,
            () = stopped(stop) => return false,
        };
        let n = match read {
            Ok(n) if n > 0 => n,
            Ok(_) | Err(_) => {
                info!("The command client went away.");
                shared
                    .with(|c| c.client_lost(std::time::Instant::now(), config.reset_on_disconnect));
                return true;
            }
        };
        match shared.with(|c| c.handle(&buf[..n], std::time::Instant::now())) {
            Action::Reply(reply) => {
                // A client that never reads its replies must not hold up a shutdown.
                let sent = tokio::select! {
                    r = stream.write_all(&reply) => r,
                    () = stopped(stop) => return false,
                };
                if sent.is_err() {
                    info!("The command client went away.");
                    shared.with(|c| {
                        c.client_lost(std::time::Instant::now(), config.reset_on_disconnect)
                    });
                    return true;
                }
            }
            Action::Drop => {
                info!("The command server closes its client, as the module does.");
                return true;
            }
        }
    }
}

/// The logger's port at start: listening at once, or held until the task's start delay
/// has passed.
enum LoggerPort {
    Listening(TcpListener),
    Held(TcpSocket),
}

async fn logger_server(
    first: LoggerPort,
    addr: SocketAddr,
    config: LoggerConfig,
    shared: Arc<Shared>,
    mut stop: watch::Receiver<bool>,
) {
    let task_start = Instant::now();
    let started = rapid_date_time(wall_clock_ns() / 1_000_000_000);
    // LOGGER_raw.mod waits (`WaitTime 1`) before it creates its socket: until then a
    // client's connect is refused, not queued. The port is held, not listened on.
    if !pause(config.start_delay_ms, &mut stop).await {
        return;
    }
    let mut next = match first {
        LoggerPort::Listening(l) => Some(l),
        LoggerPort::Held(socket) => match socket.listen(1024) {
            Ok(l) => Some(l),
            Err(e) => {
                warn!("The logger cannot listen on {addr} ({e}); retrying.");
                None
            }
        },
    };
    let period = Duration::from_millis(config.period_ms());
    loop {
        let listener = match next.take() {
            Some(l) => l,
            None => match relisten("logger", addr, &mut stop).await {
                Some(l) => l,
                None => return,
            },
        };
        let Some(mut stream) = accept("logger", &listener, &mut stop).await else {
            return;
        };
        if !pause(config.accept_delay_ms, &mut stop).await {
            return;
        }
        let mut ticker = interval(period);
        // WaitTime after each send: a late frame pushes the next one back, no burst.
        ticker.set_missed_tick_behavior(MissedTickBehavior::Delay);
        let mut cartesian_next = true;
        loop {
            tokio::select! {
                _ = ticker.tick() => {}
                () = stopped(&mut stop) => return,
            }
            let frame = shared.with(|c| {
                let now = std::time::Instant::now();
                match config.format {
                    LoggerFormat::Raw => {
                        let s = c.sample(now);
                        let positioner = config.positioner_active.then(|| {
                            let (eax_b, eax_c) = s.axes.to_degrees();
                            [eax_b, eax_c]
                        });
                        encode_raw_frame(&JointsDeg(s.joints.to_degrees()), positioner)
                    }
                    LoggerFormat::Text => {
                        let clock_s = task_start.elapsed().as_secs_f64();
                        let cartesian = cartesian_next;
                        cartesian_next = !cartesian_next;
                        if cartesian {
                            encode_text_cartesian(&started, clock_s, &c.cartesian(now))
                        } else {
                            encode_text_joints(
                                &started,
                                clock_s,
                                &JointsDeg(c.sample(now).joints.to_degrees()),
                            )
                        }
                    }
                }
            });
            let sent = tokio::select! {
                r = stream.write_all(&frame) => r,
                () = stopped(&mut stop) => return,
            };
            if sent.is_err() {
                info!("The logger client went away.");
                break;
            }
        }
        drop(listener);
    }
}

/// `CDate() + " " + CTime()` of a UNIX time: `YYYY-MM-DD HH:MM:SS` (UTC).
fn rapid_date_time(unix_s: u64) -> String {
    layerguard_wire::time::date_time(unix_s, ' ')
}

/// One sim link line for a sample.
fn pose_line(t_ns: u64, s: &Sample) -> Arc<str> {
    let p = s.tcp_in_workpiece.translation.vector;
    let q = s.tcp_in_workpiece.rotation;
    // The quaternion and its negative are one rotation: print w >= 0.
    let sign = if q.w < 0.0 { -1.0 } else { 1.0 };
    format!(
        "POSE {t_ns} {:.4} {:.4} {:.4} {:.9} {:.9} {:.9} {:.9} {} {} {:.4}\n",
        p.x,
        p.y,
        p.z,
        sign * q.w,
        sign * q.i,
        sign * q.j,
        sign * q.k,
        u8::from(s.moving()),
        u8::from(s.laser_on),
        s.laser_power,
    )
    .into()
}

async fn sim_link_sampler(
    shared: Arc<Shared>,
    lines: broadcast::Sender<Arc<str>>,
    period: Duration,
    mut stop: watch::Receiver<bool>,
) {
    let mut ticker = interval(period);
    // A late tick is not made up for: the next line carries the time it is sampled at.
    ticker.set_missed_tick_behavior(MissedTickBehavior::Skip);
    loop {
        tokio::select! {
            _ = ticker.tick() => {}
            () = stopped(&mut stop) => return,
        }
        let (line, done) = shared.with(|c| {
            // The two clocks read together: the line's time is the pose's instant.
            let (now, t_ns) = (std::time::Instant::now(), wall_clock_ns());
            let sample = c.sample(now);
            (pose_line(t_ns, &sample), sample.phase == Phase::Done)
        });
        if done {
            let end: Arc<str> = format!("END {}\n", wall_clock_ns()).into();
            // Set before sending, so a client that subscribes in between still sees it.
            *shared.end.lock().unwrap_or_else(PoisonError::into_inner) =
                Some((line.clone(), end.clone()));
            let _ = lines.send(line);
            let _ = lines.send(end);
            info!("The path is done; the sim link sent END.");
            return;
        }
        // No receiver is not an error: the profiler may not be connected yet.
        let _ = lines.send(line);
    }
}

async fn sim_link_server(
    listener: TcpListener,
    shared: Arc<Shared>,
    lines: broadcast::Sender<Arc<str>>,
    mut stop: watch::Receiver<bool>,
) {
    let mut clients = tokio::task::JoinSet::new();
    loop {
        let Some(stream) = accept("sim link", &listener, &mut stop).await else {
            break;
        };
        // Subscribe before looking at the end, so no END falls between the two.
        let rx = lines.subscribe();
        clients.spawn(sim_link_client(
            stream,
            rx,
            shared.clone(),
            shared.end(),
            stop.clone(),
        ));
    }
    clients.shutdown().await;
}

/// The controller's IO table as one sim link line: `IO <name>=<value> …`, every group,
/// analog and digital output (digital as 0 or 1), the answer to a client's `IO` request.
fn io_line(shared: &Shared) -> String {
    let snap = shared.with(|c| c.snapshot());
    let mut line = String::from("IO");
    for (name, v) in snap.group.iter().chain(&snap.analog) {
        line.push_str(&format!(" {name}={v}"));
    }
    for (name, on) in &snap.digital {
        line.push_str(&format!(" {name}={}", u8::from(*on)));
    }
    line.push_str(&format!(" ring={}", snap.queued));
    line.push('\n');
    line
}

/// What a client sent: `false` when it closed. An `IO` request is answered on `stream`
/// between two whole lines.
async fn client_request(
    stream: &mut TcpStream,
    read: std::io::Result<usize>,
    buf: &[u8],
    shared: &Shared,
) -> bool {
    let Ok(n) = read else { return false };
    if n == 0 {
        return false;
    }
    if buf[..n].windows(2).any(|w| w == b"IO") {
        return stream.write_all(io_line(shared).as_bytes()).await.is_ok();
    }
    true
}

async fn sim_link_client(
    mut stream: TcpStream,
    mut rx: broadcast::Receiver<Arc<str>>,
    shared: Arc<Shared>,
    ended: Option<(Arc<str>, Arc<str>)>,
    mut stop: watch::Receiver<bool>,
) {
    let _ = stream.set_nodelay(true);
    if let Some((last, end)) = ended {
        // The robot stands at its last pose: that pose, then END.
        if stream.write_all(last.as_bytes()).await.is_ok()
            && stream.write_all(end.as_bytes()).await.is_ok()
        {
            hold_open(&mut stream, &shared, &mut stop).await;
        }
        return;
    }
    let mut buf = [0u8; 64];
    loop {
        let line = tokio::select! {
            r = rx.recv() => r,
            r = stream.read(&mut buf) => {
                if client_request(&mut stream, r, &buf, &shared).await {
                    continue;
                }
                return;
            }
            () = stopped(&mut stop) => return,
        };
        match line {
            Ok(line) => {
                if stream.write_all(line.as_bytes()).await.is_err() {
                    return;
                }
                if line.starts_with("END") {
                    hold_open(&mut stream, &shared, &mut stop).await;
                    return;
                }
            }
            Err(broadcast::error::RecvError::Lagged(n)) => {
                warn!("A sim link client is too slow: {n} pose lines were skipped for it.");
            }
            Err(broadcast::error::RecvError::Closed) => return,
        }
    }
}

/// After `END` the link stays up (the last pose holds) until the client closes it; `IO`
/// requests are still answered.
async fn hold_open(stream: &mut TcpStream, shared: &Shared, stop: &mut watch::Receiver<bool>) {
    let mut buf = [0u8; 64];
    loop {
        tokio::select! {
            r = stream.read(&mut buf) => if !client_request(stream, r, &buf, shared).await { return },
            () = stopped(stop) => return,
        }
    }
}

async fn job(shared: Arc<Shared>, start: JobStart, delay_ms: u64, mut stop: watch::Receiver<bool>) {
    match start {
        JobStart::Hold => return,
        JobStart::Immediately => {}
        JobStart::OnCommandClient => {
            tokio::select! {
                () = shared.first_command_client.notified() => {}
                () = stopped(&mut stop) => return,
            }
        }
    }
    if !pause(delay_ms, &mut stop).await {
        return;
    }
    shared.with(|c| c.start_job(std::time::Instant::now()));
    info!("The print job starts.");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rapid_date_time_is_utc_civil_time() {
        assert_eq!(rapid_date_time(0), "1970-01-01 00:00:00");
        assert_eq!(rapid_date_time(951_782_400), "2000-02-29 00:00:00");
        assert_eq!(rapid_date_time(1_709_633_700), "2024-03-05 10:15:00");
        assert_eq!(rapid_date_time(4_102_444_799), "2099-12-31 23:59:59");
    }
}
