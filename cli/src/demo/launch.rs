//! The launch file (`deploy/demo/launch.toml`) and the processes it starts: like a ROS
//! launch file, the list of programs and their arguments, in start order, each with a
//! check that says when it is ready.

use std::collections::BTreeMap;
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use serde::Deserialize;

/// The launch file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaunchFile {
    /// Cell id of the simulated cell.
    pub cell: String,
    /// Endpoint of the cell's Zenoh router.
    pub router: String,
    /// The scene the profiler emulator scans (for the ground truth of the summary).
    pub scene: PathBuf,
    /// The profiler emulator's config (for the true sensor mount).
    pub profiler_emulator: PathBuf,
    /// The robot emulator's sim link, where the emulator's own IO state is read back.
    pub sim_link: String,
    /// The demo gives up after this long, s.
    pub timeout_s: f64,
    /// The processes, in start order.
    #[serde(rename = "process")]
    pub processes: Vec<ProcessSpec>,
}

/// One process of the launch file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProcessSpec {
    /// Name, for logs and messages.
    pub name: String,
    /// Program: a workspace binary (found next to `layerguard`) or one on the PATH.
    pub program: String,
    /// Arguments; `{cell}`, `{router}`, `{scene}` and `{out}` are replaced.
    #[serde(default)]
    pub args: Vec<String>,
    /// When it is ready.
    pub ready: Option<Ready>,
    /// Port of its `/metrics`, if it has one.
    pub metrics: Option<u16>,
    /// It ends by itself (the planner streaming the job): its exit is logged, not a
    /// failure of the cell.
    #[serde(default)]
    pub ends: bool,
}

/// A readiness check.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "lowercase")]
pub enum Ready {
    /// A TCP connect to this address succeeds.
    Tcp(String),
    /// A UDP socket is bound to this port (a QUIC router).
    Udp(u16),
    /// `GET http://<this>` answers (any status).
    Http(String),
}

impl LaunchFile {
    /// Reads a launch file.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read the launch file {}", path.display()))?;
        let f: Self =
            toml::from_str(&text).with_context(|| format!("launch file {}", path.display()))?;
        if f.processes.is_empty() {
            bail!("launch file {} starts no process", path.display());
        }
        Ok(f)
    }
}

/// A started process: its output goes to `<out>/logs/<name>.log`.
pub struct Running {
    /// Name.
    pub name: String,
    /// The child.
    pub child: Child,
    /// Its log.
    pub log: PathBuf,
    /// Metrics port.
    pub metrics: Option<u16>,
    /// It ends by itself ([`ProcessSpec::ends`]).
    pub ends: bool,
}

/// Where a program is: next to the running `layerguard` binary (the workspace's target
/// directory), else on the PATH.
fn resolve(program: &str) -> PathBuf {
    let here = std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(|d| d.join(program)));
    match here {
        Some(p) if p.is_file() => p,
        _ => PathBuf::from(program),
    }
}

/// Starts `spec` in `root` (relative paths in the arguments are relative to it) and waits
/// for its ready check.
pub fn start(
    spec: &ProcessSpec,
    vars: &BTreeMap<&str, String>,
    root: &Path,
    logs: &Path,
) -> anyhow::Result<Running> {
    let args: Vec<String> = spec.args.iter().map(|a| substitute(a, vars)).collect();
    let log = logs.join(format!("{}.log", spec.name));
    let out =
        std::fs::File::create(&log).with_context(|| format!("cannot create {}", log.display()))?;
    let err = out.try_clone()?;
    let program = resolve(&spec.program);
    let mut cmd = Command::new(&program);
    cmd.args(&args)
        .current_dir(root)
        .stdin(Stdio::null())
        .stdout(out)
        .stderr(err);
    // Own process group: Ctrl-C in the terminal reaches only the demo, which then stops
    // every child in order (services before the router).
    std::os::unix::process::CommandExt::process_group(&mut cmd, 0);
    if std::env::var_os("RUST_LOG").is_none() {
        cmd.env("RUST_LOG", "info,zenoh=warn");
    }
    let child = cmd.spawn().with_context(|| {
        format!(
            "cannot start {} ({}); build the workspace first: cargo build --workspace",
            spec.name,
            program.display()
        )
    })?;
    let mut running = Running {
        name: spec.name.clone(),
        child,
        log,
        metrics: spec.metrics,
        ends: spec.ends,
    };
    if let Some(ready) = &spec.ready {
        wait_ready(&mut running, ready, Duration::from_secs(60))?;
    }
    Ok(running)
}

fn wait_ready(r: &mut Running, ready: &Ready, timeout: Duration) -> anyhow::Result<()> {
    let (addr, http) = match ready {
        Ready::Tcp(a) => (a.clone(), None),
        Ready::Udp(port) => (format!("udp port {port}"), None),
        Ready::Http(url) => {
            let (a, path) = url
                .split_once('/')
                .map_or((url.as_str(), "/"), |(a, p)| (a, p));
            (
                a.to_owned(),
                Some(format!("/{}", path.trim_start_matches('/'))),
            )
        }
    };
    let end = Instant::now() + timeout;
    loop {
        if let Some(status) = r.child.try_wait()? {
            let tail = tail(&r.log, 20);
            bail!(
                "{} exited with {status} before it was ready; its log ends with:\n{tail}",
                r.name
            );
        }
        let up = match (ready, &http) {
            (Ready::Udp(port), _) => layerguard_runtime::net::udp_port_bound(*port),
            (_, None) => TcpStream::connect(&addr).is_ok(),
            (_, Some(path)) => crate::http_get(&addr, path).is_ok(),
        };
        if up {
            return Ok(());
        }
        if Instant::now() > end {
            bail!(
                "{} was not ready within {timeout:?} ({} did not answer); see {}",
                r.name,
                addr,
                r.log.display()
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Stops the children, last started first: SIGTERM, then SIGKILL after `grace`.
pub fn stop_all(children: &mut Vec<Running>, grace: Duration) {
    while let Some(mut r) = children.pop() {
        if r.child.try_wait().ok().flatten().is_some() {
            continue;
        }
        if let Some(pid) = rustix::process::Pid::from_raw(r.child.id() as i32) {
            let _ = rustix::process::kill_process(pid, rustix::process::Signal::TERM);
        }
        let end = Instant::now() + grace;
        while r.child.try_wait().ok().flatten().is_none() && Instant::now() < end {
            std::thread::sleep(Duration::from_millis(20));
        }
        if r.child.try_wait().ok().flatten().is_none() {
            eprintln!(
                "{} did not stop on SIGTERM within {grace:?}; killing it.",
                r.name
            );
            let _ = r.child.kill();
            let _ = r.child.wait();
        }
    }
}

/// The last `n` lines of a log.
pub fn tail(path: &Path, n: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

fn substitute(arg: &str, vars: &BTreeMap<&str, String>) -> String {
    vars.iter().fold(arg.to_owned(), |a, (k, v)| {
        a.replace(&format!("{{{k}}}"), v)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn placeholders_are_replaced() {
        let vars = BTreeMap::from([
            ("cell", "demo".to_string()),
            ("router", "tcp/127.0.0.1:7447".to_string()),
        ]);
        assert_eq!(
            substitute("--connect={router}", &vars),
            "--connect=tcp/127.0.0.1:7447"
        );
        assert_eq!(substitute("{cell}/{cell}", &vars), "demo/demo");
    }

    #[test]
    fn the_shipped_launch_file_parses() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let f = LaunchFile::load(&root.join("deploy/demo/launch.toml")).expect("launch file");
        assert!(f.processes.iter().any(|p| p.name == "router"));
        assert_eq!(
            f.processes.len(),
            12,
            "router, recorder, two emulators, six services, viewer, the planner"
        );
        // Every process on the bus joins it over mutual TLS (the ACL refuses a plain one).
        assert!(f.router.starts_with("quic/"), "{}", f.router);
        for p in f
            .processes
            .iter()
            .filter(|p| p.args.iter().any(|a| a == "{router}"))
        {
            let certs = p
                .args
                .windows(2)
                .any(|w| w[0] == "--certs" && w[1] == "{certs}");
            assert!(certs, "{} joins the bus without --certs {{certs}}", p.name);
        }
        // Only the planner ends by itself.
        let ends: Vec<&str> = f
            .processes
            .iter()
            .filter(|p| p.ends)
            .map(|p| p.name.as_str())
            .collect();
        assert_eq!(ends, ["planner"]);
    }
}
