//! layerguard-tests: the harness of the end-to-end tests in `tests/e2e/`, which start the
//! real binaries of the workspace (built by `cargo nextest run --workspace` / `cargo test
//! --workspace` before the tests run) and talk to them over loopback Zenoh and HTTP.
//!
//! Every wait is bounded ([`wait_until`]); nothing sleeps a fixed time to "let things
//! settle". Child processes are stopped with SIGTERM (then SIGKILL) when dropped, so a
//! failing test leaves no orphan.

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};

pub mod robot;

/// The directory holding the workspace binaries (`target/<profile>`), found from the test
/// executable's own path (`target/<profile>/deps/<test>`).
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap_or_default();
    let deps = exe.parent().map(Path::to_path_buf).unwrap_or_default();
    deps.parent().map(Path::to_path_buf).unwrap_or(deps)
}

/// Path of a workspace binary.
pub fn bin(name: &str) -> PathBuf {
    bin_dir().join(name)
}

/// The workspace root (for `deploy/` files).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default()
}

/// A port free on loopback (TCP and UDP) right now, below the kernel's ephemeral range
/// (32768 and up): a port taken from that range by binding port 0 can be handed to another
/// test's outgoing connection before the service meant for it binds (CI once saw a robot
/// emulator's sim link never come up that way). Ports are tried from a per-process start
/// so that parallel test processes do not walk the same sequence.
pub fn free_port() -> u16 {
    use std::sync::atomic::{AtomicU32, Ordering};
    const LOW: u32 = 20_000;
    const SPAN: u32 = 12_000;
    static NEXT: AtomicU32 = AtomicU32::new(0);
    let seed = std::process::id().wrapping_mul(2_654_435_761)
        ^ std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.subsec_nanos())
            .unwrap_or(0);
    for _ in 0..SPAN {
        let step = NEXT.fetch_add(1, Ordering::Relaxed);
        let port = (LOW + seed.wrapping_add(step.wrapping_mul(7919)) % SPAN) as u16;
        let tcp = TcpListener::bind(("127.0.0.1", port)).is_ok();
        if tcp && std::net::UdpSocket::bind(("127.0.0.1", port)).is_ok() {
            return port;
        }
    }
    0
}

/// Polls `cond` every 20 ms until it holds or `timeout` passes.
pub fn wait_until(
    timeout: Duration,
    what: &str,
    mut cond: impl FnMut() -> bool,
) -> anyhow::Result<()> {
    let end = Instant::now() + timeout;
    loop {
        if cond() {
            return Ok(());
        }
        if Instant::now() > end {
            bail!("timed out after {timeout:?} waiting for {what}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A child process whose output goes to a log file; stopped when dropped.
pub struct Proc {
    /// Name in messages.
    pub name: String,
    child: Child,
    /// Where its stdout and stderr go.
    pub log: PathBuf,
}

impl Proc {
    /// Starts `program` with `args`, output to `<log_dir>/<name>.log`.
    pub fn start(
        name: &str,
        program: &Path,
        args: &[String],
        log_dir: &Path,
    ) -> anyhow::Result<Self> {
        let log = log_dir.join(format!("{name}.log"));
        let out = std::fs::File::create(&log)?;
        let err = out.try_clone()?;
        let child = Command::new(program)
            .args(args)
            .env(
                "RUST_LOG",
                std::env::var("RUST_LOG").unwrap_or_else(|_| "info,zenoh=warn".into()),
            )
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(err)
            .spawn()
            .with_context(|| {
                format!(
                    "cannot start {} (build the workspace first)",
                    program.display()
                )
            })?;
        Ok(Self {
            name: name.into(),
            child,
            log,
        })
    }

    /// Its process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// The log so far.
    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// Exit status if it has exited.
    pub fn try_status(&mut self) -> Option<ExitStatus> {
        self.child.try_wait().ok().flatten()
    }

    /// Waits until `cond` holds, at most `timeout`; fails at once, with the end of the log,
    /// if the process exits first (a port taken, a bad flag) instead of waiting it out.
    pub fn wait_ready(
        &mut self,
        timeout: Duration,
        what: &str,
        mut cond: impl FnMut() -> bool,
    ) -> anyhow::Result<()> {
        let mut exited = None;
        let waited = wait_until(timeout, what, || {
            exited = self.try_status();
            exited.is_some() || cond()
        });
        let tail = |log: String| {
            let lines: Vec<&str> = log.lines().collect();
            lines[lines.len().saturating_sub(20)..].join("\n")
        };
        match (exited, waited) {
            (Some(status), _) => bail!(
                "{} exited ({status}) before {what}; its log ends:\n{}",
                self.name,
                tail(self.log_text())
            ),
            (None, Err(e)) => Err(e.context(format!(
                "{}'s log ends:\n{}",
                self.name,
                tail(self.log_text())
            ))),
            (None, Ok(())) => Ok(()),
        }
    }

    /// Waits for it to exit, at most `timeout`.
    pub fn wait_exit(&mut self, timeout: Duration) -> anyhow::Result<ExitStatus> {
        let mut status = None;
        wait_until(timeout, &format!("{} to exit", self.name), || {
            status = self.child.try_wait().ok().flatten();
            status.is_some()
        })?;
        status.context("no status")
    }

    /// Kills it (SIGKILL) and reaps it: a crash, as opposed to a clean stop.
    pub fn kill(&mut self) -> anyhow::Result<()> {
        self.child.kill()?;
        self.child.wait()?;
        Ok(())
    }

    /// Sends SIGTERM and waits (at most `timeout`) for the exit.
    pub fn terminate(&mut self, timeout: Duration) -> anyhow::Result<ExitStatus> {
        if let Some(s) = self.try_status() {
            return Ok(s);
        }
        if let Some(pid) = rustix::process::Pid::from_raw(self.child.id() as i32) {
            let _ = rustix::process::kill_process(pid, rustix::process::Signal::TERM);
        }
        self.wait_exit(timeout)
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.terminate(Duration::from_secs(5)).is_err() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// `GET path` on `127.0.0.1:port`; the body if the status is 200.
pub fn http_get(port: u16, path: &str) -> anyhow::Result<String> {
    let mut s = TcpStream::connect(("127.0.0.1", port))?;
    s.set_read_timeout(Some(Duration::from_secs(5)))?;
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n"
    )?;
    let mut text = String::new();
    s.read_to_string(&mut text)?;
    let (head, body) = text.split_once("\r\n\r\n").context("no HTTP head")?;
    if !head.starts_with("HTTP/1.1 200") {
        bail!("GET {path}: {}", head.lines().next().unwrap_or_default());
    }
    Ok(body.to_owned())
}

/// The value of a metric sample (`name` with its labels exactly as exposed, e.g.
/// `layerguard_cleaning_decode_errors_total{topic="cloud_workpiece"}`) in Prometheus text.
pub fn metric(text: &str, sample: &str) -> Option<f64> {
    text.lines().filter(|l| !l.starts_with('#')).find_map(|l| {
        l.strip_prefix(sample)
            .and_then(|rest| rest.strip_prefix(' '))
            .and_then(|v| v.trim().parse().ok())
    })
}

/// The robot emulator's own state from one line of its sim link (`POSE <t> x y z qw qx qy
/// qz <moving> <laser_on> <laser_power>`): what the emulated controller really does.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EmulatorState {
    /// The TCP follows the path.
    pub moving: bool,
    /// The laser-on digital output.
    pub laser_on: bool,
    /// The laser power analog output, 0..=1 of full scale.
    pub laser_power: f64,
}

/// Reads one line of the robot emulator's sim link at `127.0.0.1:port`.
pub fn emulator_state(port: u16) -> anyhow::Result<EmulatorState> {
    use std::io::BufRead;
    let s = TcpStream::connect(("127.0.0.1", port))?;
    s.set_read_timeout(Some(Duration::from_secs(5)))?;
    let mut line = String::new();
    std::io::BufReader::new(s).read_line(&mut line)?;
    let f: Vec<&str> = line.split_whitespace().collect();
    if f.len() != 12 || f[0] != "POSE" {
        bail!("not a POSE line: {line:?}");
    }
    Ok(EmulatorState {
        moving: f[9] == "1",
        laser_on: f[10] == "1",
        laser_power: f[11].parse()?,
    })
}

/// The robot emulator's IO table by output name (digital outputs 0 or 1), asked on its sim
/// link with `IO`.
pub fn emulator_io(port: u16) -> anyhow::Result<std::collections::BTreeMap<String, f64>> {
    use std::io::{BufRead, Write};
    let mut s = TcpStream::connect(("127.0.0.1", port))?;
    s.set_read_timeout(Some(Duration::from_secs(5)))?;
    s.write_all(b"IO\n")?;
    let mut reader = std::io::BufReader::new(s);
    // Pose lines stream on; the answer comes between two of them.
    for _ in 0..100_000 {
        let mut line = String::new();
        if reader.read_line(&mut line)? == 0 {
            break;
        }
        if let Some(rest) = line.strip_prefix("IO ") {
            return rest
                .split_whitespace()
                .map(|kv| {
                    let (k, v) = kv
                        .split_once('=')
                        .ok_or_else(|| anyhow::anyhow!("{kv:?}"))?;
                    Ok((k.to_string(), v.parse()?))
                })
                .collect();
        }
    }
    bail!("no IO line from the sim link")
}

/// Messages of one type collected from a key by a callback subscriber.
pub struct Collected<M> {
    items: std::sync::Arc<std::sync::Mutex<Vec<M>>>,
    _sub: zenoh::pubsub::Subscriber<()>,
}

impl<M: layerguard_wire::Message + Clone + Send + 'static> Collected<M> {
    /// Subscribes to `key`, keeping every message that decodes.
    pub async fn on(session: &zenoh::Session, key: String) -> anyhow::Result<Self> {
        let items = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let sink = items.clone();
        let sub = session
            .declare_subscriber(key)
            .callback(move |s| {
                if let (Ok(m), Ok(mut v)) = (
                    layerguard_wire::decode::<M>(&s.payload().to_bytes()),
                    sink.lock(),
                ) {
                    v.push(m);
                }
            })
            .await
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        Ok(Self { items, _sub: sub })
    }

    /// A copy of what arrived so far.
    pub fn all(&self) -> Vec<M> {
        self.items.lock().map(|v| v.clone()).unwrap_or_default()
    }

    /// How many arrived so far.
    pub fn len(&self) -> usize {
        self.items.lock().map(|v| v.len()).unwrap_or(0)
    }

    /// True when none arrived yet.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A Zenoh router on a free loopback port, run by the real `layerguard router`.
pub struct Router {
    /// The process.
    pub proc: Proc,
    /// Its endpoint, `tcp/127.0.0.1:<port>` (or `quic/...` with certificates).
    pub endpoint: String,
    /// The `layerguard certs` directory of a secure router: its clients need one of them.
    pub certs: Option<PathBuf>,
}

impl Router {
    /// Starts a plain router (no ACL) and waits until it accepts TCP connections.
    pub fn start(log_dir: &Path) -> anyhow::Result<Self> {
        Self::launch(log_dir, None)
    }

    /// Starts the production router: deploy/zenoh/router.json5 (its ACL), mutual TLS with
    /// the certificates of `certs` (made by `layerguard certs`).
    pub fn start_secure(log_dir: &Path, certs: &Path) -> anyhow::Result<Self> {
        Self::launch(log_dir, Some(certs.to_path_buf()))
    }

    /// Kills the router (SIGKILL: a crash) and starts it again on the same endpoint, its log
    /// `router-restarted.log`.
    pub fn restart(&mut self, log_dir: &Path) -> anyhow::Result<()> {
        self.proc.kill()?;
        let port = self
            .endpoint
            .rsplit(':')
            .next()
            .and_then(|p| p.parse().ok())
            .context("the router's endpoint has no port")?;
        *self = Self::launch_on(log_dir, self.certs.take(), port, "router-restarted")?;
        Ok(())
    }

    fn launch(log_dir: &Path, certs: Option<PathBuf>) -> anyhow::Result<Self> {
        Self::launch_on(log_dir, certs, free_port(), "router")
    }

    fn launch_on(
        log_dir: &Path,
        certs: Option<PathBuf>,
        port: u16,
        name: &str,
    ) -> anyhow::Result<Self> {
        let scheme = if certs.is_some() { "quic" } else { "tcp" };
        let endpoint = format!("{scheme}/127.0.0.1:{port}");
        let mut args = vec!["router".to_string(), "--listen".into(), endpoint.clone()];
        if let Some(dir) = &certs {
            let config = workspace_root().join("deploy/zenoh/router.json5");
            args.extend(["--zenoh-config".into(), config.display().to_string()]);
            args.extend(["--certs".into(), dir.display().to_string()]);
        }
        let mut proc = Proc::start(name, &bin("layerguard"), &args, log_dir)?;
        proc.wait_ready(
            Duration::from_secs(20),
            "the router to listen",
            || match &certs {
                Some(_) => layerguard_runtime::net::udp_port_bound(port),
                None => TcpStream::connect(("127.0.0.1", port)).is_ok(),
            },
        )?;
        Ok(Self {
            proc,
            endpoint,
            certs,
        })
    }

    /// The flags a client of this router adds: `--certs DIR` for a secure one.
    pub fn cert_args(&self) -> Vec<String> {
        match &self.certs {
            Some(dir) => vec!["--certs".into(), dir.display().to_string()],
            None => Vec::new(),
        }
    }
}

/// `layerguard certs --out DIR --cell CELL`: a CA and every party's certificate.
pub fn make_certs(dir: &Path, cell: &str) -> anyhow::Result<()> {
    let out = std::process::Command::new(bin("layerguard"))
        .args(["certs", "--out", &dir.display().to_string(), "--cell", cell])
        .output()?;
    anyhow::ensure!(
        out.status.success(),
        "layerguard certs: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    Ok(())
}

/// A client Zenoh session to `router` for a test to publish and subscribe with: plain, or
/// as the `observer` (read-only) on a secure router.
pub async fn client_session(router: &Router) -> anyhow::Result<zenoh::Session> {
    session_as(&router.endpoint, router.certs.as_deref(), "observer").await
}

/// A client Zenoh session to `endpoint`, with the certificate `identity` of `certs` if given.
pub async fn session_as(
    endpoint: &str,
    certs: Option<&Path>,
    identity: &str,
) -> anyhow::Result<zenoh::Session> {
    let cfg = layerguard_runtime::ZenohConfig {
        mode: layerguard_runtime::config::ZenohMode::Client,
        connect: vec![endpoint.to_owned()],
        certs: certs.map(Path::to_path_buf),
        ..layerguard_runtime::ZenohConfig::default()
    };
    layerguard_runtime::open_session(&cfg, identity).await
}

/// Service `layerguard-<name>` for `cell` with `config`, a client of `router`, once its
/// metrics on `metrics` answer; its log is `<dir>/<name>-<metrics>.log`.
pub fn service(
    name: &str,
    router: &Router,
    cell: &str,
    config: &Path,
    metrics: u16,
    dir: &Path,
) -> anyhow::Result<Proc> {
    let mut p = Proc::start(
        &format!("{name}-{metrics}"),
        &bin(&format!("layerguard-{name}")),
        &[
            "--config",
            &config.display().to_string(),
            "--cell",
            cell,
            "--mode",
            "client",
            "--connect",
            &router.endpoint,
            "--metrics",
            &format!("127.0.0.1:{metrics}"),
        ]
        .map(str::to_string)
        .into_iter()
        .chain(router.cert_args())
        .collect::<Vec<_>>(),
        dir,
    )?;
    p.wait_ready(Duration::from_secs(20), "the service's metrics", || {
        http_get(metrics, "/metrics").is_ok()
    })?;
    Ok(p)
}

/// Workpiece-frame chunks over a block top 10 mm above a substrate, as pose fusion would
/// publish them: `profiles` profiles of `width` points 0.1 mm apart across (the middle 60 %
/// on the top, the rest on the substrate), profiles 0.05 mm apart along, numbered from 0.
pub struct BlockChunks {
    profiles: usize,
    width: usize,
    points: Vec<u8>,
    seq: u64,
}

impl BlockChunks {
    /// Chunks of `profiles` x `width` points.
    pub fn new(profiles: usize, width: usize) -> Self {
        let half = width as f32 * 0.05;
        let points: Vec<layerguard_wire::nalgebra::Point3<f32>> = (0..profiles * width)
            .map(|i| {
                let (u, v) = ((i / width) as f32 * 0.05, (i % width) as f32 * 0.1 - half);
                let z = if v.abs() < 0.6 * half { 10.0 } else { 0.0 };
                layerguard_wire::nalgebra::Point3::new(u, v, z)
            })
            .collect();
        Self {
            profiles,
            width,
            points: layerguard_wire::points::pack_xyz(&points),
            seq: 0,
        }
    }

    /// Points in one chunk.
    pub fn points_per_chunk(&self) -> usize {
        self.profiles * self.width
    }

    /// The next chunk, stamped now, its profiles' odometer going on from the last one's.
    pub fn next_chunk(&mut self) -> layerguard_wire::msg::CloudChunk {
        use layerguard_wire::msg::{CloudChunk, Header, ProfileSpan};
        let t = layerguard_wire::now_ns();
        let seq = self.seq;
        self.seq += 1;
        CloudChunk {
            header: Header { stamp_ns: t, seq },
            profiles: (0..self.profiles)
                .map(|p| ProfileSpan {
                    offset: (p * self.width) as u32,
                    stamp_ns: t,
                    odometer_mm: (seq as usize * self.profiles + p) as f64 * 0.05,
                })
                .collect(),
            max_pose_gap_ns: 0,
            points: self.points.clone(),
        }
    }
}

/// recording_check.py's JSON summary of the recording `file` (the Python `mcap`,
/// `mcap-ros2-support` and `rosbags` readers); `truncated`: a file a killed recorder left.
pub fn recording_check(file: &Path, truncated: bool) -> anyhow::Result<serde_json::Value> {
    let mut c = Command::new("python3");
    c.arg(workspace_root().join("tests/e2e/recording_check.py"))
        .arg(file);
    if truncated {
        c.arg("--truncated");
    }
    let out = c.output()?;
    anyhow::ensure!(
        out.status.success(),
        "recording_check.py (needs pip mcap, mcap-ros2-support, rosbags; see .ci/run): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    Ok(serde_json::from_slice(&out.stdout)?)
}

/// `layerguard replay FILE --connect <router> EXTRA...` to its end; its output.
pub fn replay(file: &Path, router: &Router, extra: &[&str], log: &Path) -> anyhow::Result<String> {
    let mut args = vec!["replay".to_string(), file.display().to_string()];
    for a in ["--mode", "client", "--connect", &router.endpoint] {
        args.push(a.to_string());
    }
    args.extend(router.cert_args());
    args.extend(extra.iter().map(|s| s.to_string()));
    let mut p = Proc::start("replay", &bin("layerguard"), &args, log)?;
    let status = p.wait_exit(Duration::from_secs(120))?;
    let text = p.log_text();
    anyhow::ensure!(status.success(), "replay failed ({status}):\n{text}");
    Ok(text)
}

/// Segmented window `n` of `points` (mm, workpiece frame) on the plane z = 10 mm, stamped
/// now: what the cleaning service would publish, for tests that play its part.
pub fn segmented_window(
    n: u64,
    points: &[layerguard_wire::nalgebra::Point3<f32>],
) -> layerguard_wire::msg::SegmentedWindow {
    layerguard_wire::msg::SegmentedWindow {
        header: layerguard_wire::msg::Header {
            stamp_ns: layerguard_wire::now_ns(),
            seq: n,
        },
        window: n,
        oldest_stamp_ns: 0,
        odometer_mm: [0.0, 1.0],
        leading_edge: None,
        plane: [0.0, 0.0, 1.0, -10.0],
        substrate: None,
        counts: layerguard_wire::msg::StageCounts::default(),
        clean_ms: 1.0,
        archive: None,
        points: layerguard_wire::points::pack_xyz(points),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metric_lines_are_found_by_sample_name() {
        let text = "# HELP x y\nlayerguard_a_total 3\nlayerguard_b{topic=\"t\"} 4.5\n";
        assert_eq!(metric(text, "layerguard_a_total"), Some(3.0));
        assert_eq!(metric(text, "layerguard_b{topic=\"t\"}"), Some(4.5));
        assert_eq!(metric(text, "layerguard_c"), None);
    }
}
