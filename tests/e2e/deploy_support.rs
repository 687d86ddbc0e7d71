//! Helpers of the deployment tests (`deploy_compose`, `deploy_two_host`): the offline
//! images, a compose project that is always taken down, the robot emulator's sim link and
//! the services' metrics read from the host through the published ports.
//!
//! Included by each test binary with `#[path = "deploy_support.rs"] mod deploy_support;`;
//! each uses part of it.
#![allow(dead_code)]

use std::io::BufRead;
use std::path::PathBuf;
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use layerguard_tests::{bin_dir, http_get, workspace_root};

/// Runs `cmd`, its output captured; an error names the command and shows its stderr.
pub fn run(cmd: &mut Command) -> anyhow::Result<Output> {
    let what = format!("{cmd:?}");
    let out = cmd.output().with_context(|| format!("cannot run {what}"))?;
    if !out.status.success() {
        bail!(
            "{what} failed ({}):\n{}{}",
            out.status,
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    Ok(out)
}

/// Fails with what to install when the Docker engine or the compose tool is missing.
/// Returns the compose command: `docker compose` (v2) when it works, else `docker-compose`.
pub fn docker_and_compose() -> anyhow::Result<Vec<String>> {
    let docker_ok = Command::new("docker")
        .args(["info", "--format", "{{.ServerVersion}}"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !docker_ok {
        bail!(
            "the deployment tests need the Docker engine: `docker info` failed (install \
             docker.io and start dockerd; run as root or in the docker group)"
        );
    }
    let works = |program: &str, args: &[&str]| {
        Command::new(program)
            .args(args)
            .output()
            .is_ok_and(|o| o.status.success())
    };
    if works("docker", &["compose", "version"]) {
        Ok(vec!["docker".into(), "compose".into()])
    } else if works("docker-compose", &["version"]) {
        Ok(vec!["docker-compose".into()])
    } else {
        bail!(
            "the deployment tests need docker compose: neither `docker compose` nor \
             `docker-compose` works (apt-get install docker-compose)"
        )
    }
}

/// Builds (or finds current) the offline images from the binaries of this build, with
/// `deploy/docker/build-offline.sh` (which itself says what is missing: debootstrap, root).
pub fn build_offline_images() -> anyhow::Result<Duration> {
    let start = Instant::now();
    run(
        Command::new(workspace_root().join("deploy/docker/build-offline.sh"))
            .env("LAYERGUARD_BIN_DIR", bin_dir()),
    )
    .context("building the offline images")?;
    Ok(start.elapsed())
}

/// A compose project, taken down (containers, networks, volumes) when dropped, even when
/// the test fails.
pub struct Project {
    compose: Vec<String>,
    name: String,
    files: Vec<PathBuf>,
    env: Vec<(String, String)>,
}

impl Project {
    /// A project `name` over `files` (relative to the workspace root) with `env` for the
    /// compose variables. Leftovers of an earlier run of the same project are removed.
    pub fn new(
        compose: Vec<String>,
        name: &str,
        files: &[&str],
        env: &[(&str, &str)],
    ) -> anyhow::Result<Self> {
        let root = workspace_root();
        let p = Self {
            compose,
            name: name.into(),
            files: files.iter().map(|f| root.join(f)).collect(),
            env: env
                .iter()
                .map(|(k, v)| ((*k).to_owned(), (*v).to_owned()))
                .collect(),
        };
        p.down()?;
        Ok(p)
    }

    /// The compose command for `args`.
    pub fn command(&self, args: &[&str]) -> Command {
        let mut c = Command::new(&self.compose[0]);
        c.args(&self.compose[1..]).args(["-p", &self.name]);
        for f in &self.files {
            c.arg("-f").arg(f);
        }
        c.args(args).current_dir(workspace_root());
        // compose.yaml has no default Grafana password; the tests never start Grafana.
        c.env("GRAFANA_ADMIN_PASSWORD", "only-for-the-compose-tests");
        for (k, v) in &self.env {
            c.env(k, v);
        }
        c
    }

    /// `up -d` with the images as they are (never builds or pulls).
    pub fn up(&self) -> anyhow::Result<Duration> {
        let start = Instant::now();
        run(&mut self.command(&["up", "-d", "--no-build"]))?;
        Ok(start.elapsed())
    }

    /// Stops and removes everything of the project.
    pub fn down(&self) -> anyhow::Result<()> {
        run(&mut self.command(&["down", "-v", "--remove-orphans", "--timeout", "10"]))?;
        Ok(())
    }

    /// The container id of `service`.
    pub fn container(&self, service: &str) -> anyhow::Result<String> {
        let out = run(&mut self.command(&["ps", "-q", service]))?;
        let id = String::from_utf8_lossy(&out.stdout).trim().to_owned();
        if id.is_empty() {
            bail!("{service} has no container in project {}", self.name);
        }
        Ok(id)
    }

    /// The full name of the network `net` that the container `id` is on (compose prefixes
    /// network names with the project name, spelled differently by compose v1 and v2).
    pub fn network_of(&self, id: &str, net: &str) -> anyhow::Result<String> {
        let out = run(Command::new("docker").args([
            "inspect",
            "--format",
            "{{range $k, $v := .NetworkSettings.Networks}}{{$k}} {{end}}",
            id,
        ]))?;
        let text = String::from_utf8_lossy(&out.stdout).into_owned();
        text.split_whitespace()
            .find(|n| n.ends_with(&format!("_{net}")))
            .map(str::to_owned)
            .with_context(|| format!("container {id} is not on a network *_{net}: {text}"))
    }

    /// The container's address on its (first) network.
    pub fn address_of(&self, id: &str) -> anyhow::Result<String> {
        let out = run(Command::new("docker").args([
            "inspect",
            "--format",
            "{{range .NetworkSettings.Networks}}{{.IPAddress}} {{end}}",
            id,
        ]))?;
        String::from_utf8_lossy(&out.stdout)
            .split_whitespace()
            .next()
            .map(str::to_owned)
            .with_context(|| format!("container {id} has no address"))
    }

    /// The last lines of every container's log, for a failure message.
    pub fn logs(&self) -> String {
        self.command(&["logs", "--no-color", "--tail", "40"])
            .output()
            .map(|o| String::from_utf8_lossy(&o.stdout).into_owned())
            .unwrap_or_default()
    }

    /// (restart count, start time) of every container of the project.
    pub fn restarts(&self) -> anyhow::Result<Vec<(String, u64, String)>> {
        let out = run(&mut self.command(&["ps", "-q"]))?;
        let ids: Vec<String> = String::from_utf8_lossy(&out.stdout)
            .split_whitespace()
            .map(str::to_owned)
            .collect();
        let mut c = Command::new("docker");
        c.args([
            "inspect",
            "--format",
            "{{.Name}} {{.RestartCount}} {{.State.StartedAt}}",
        ])
        .args(&ids);
        let out = run(&mut c)?;
        String::from_utf8_lossy(&out.stdout)
            .lines()
            .map(|l| {
                let f: Vec<&str> = l.split_whitespace().collect();
                match f.as_slice() {
                    [name, count, started] => Ok((
                        (*name).to_owned(),
                        count.parse().context("restart count")?,
                        (*started).to_owned(),
                    )),
                    _ => bail!("unexpected docker inspect line {l:?}"),
                }
            })
            .collect()
    }
}

impl Drop for Project {
    fn drop(&mut self) {
        if let Err(e) = self.down() {
            eprintln!("could not take compose project {} down: {e:#}", self.name);
        }
    }
}

/// What the robot emulator's sim link says of the robot now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotNow {
    /// Motion.
    pub moving: bool,
    /// Laser-on output.
    pub laser_on: bool,
    /// Laser power output.
    pub laser_power: f64,
}

/// One `POSE <t> x y z qw qx qy qz <moving> <laser_on> <laser_power>` line from the sim
/// link at `127.0.0.1:port`.
pub fn robot_now(port: u16) -> anyhow::Result<RobotNow> {
    let stream = std::net::TcpStream::connect(("127.0.0.1", port))?;
    stream.set_read_timeout(Some(Duration::from_secs(2)))?;
    let mut reader = std::io::BufReader::new(stream);
    let mut line = String::new();
    reader.read_line(&mut line)?;
    let f: Vec<&str> = line.split_whitespace().collect();
    match f.as_slice() {
        ["POSE", _, _, _, _, _, _, _, _, moving, laser_on, power] => Ok(RobotNow {
            moving: *moving == "1",
            laser_on: *laser_on == "1",
            laser_power: power.parse().context("laser power")?,
        }),
        _ => bail!("not a POSE line from the sim link: {line:?}"),
    }
}

/// The value of `sample` on the service whose metrics are published on `port`.
pub fn metric_at(port: u16, sample: &str) -> Option<f64> {
    http_get(port, "/metrics")
        .ok()
        .and_then(|text| layerguard_tests::metric(&text, sample))
}

/// Polls `probe` every 250 ms until it gives `Some`, at most `timeout`; the error says
/// what was awaited and what `probe` last saw.
pub fn wait_for<T>(
    timeout: Duration,
    what: &str,
    mut probe: impl FnMut() -> Result<Option<T>, String>,
) -> anyhow::Result<(T, Duration)> {
    let start = Instant::now();
    let mut last = String::new();
    loop {
        match probe() {
            Ok(Some(v)) => return Ok((v, start.elapsed())),
            Ok(None) => {}
            Err(seen) => last = seen,
        }
        if start.elapsed() > timeout {
            bail!("timed out after {timeout:?} waiting for {what}; last seen: {last}");
        }
        std::thread::sleep(Duration::from_millis(250));
    }
}
