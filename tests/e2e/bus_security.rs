//! The authenticated bus, attacked from outside: the production router (deploy/zenoh/
//! router.json5: mutual TLS, default-deny ACL), the real robot emulator and robot-io, and
//! an outsider that is not our code (the Python `eclipse-zenoh` client, tests/e2e/
//! outsider.py). The spoofs of issue 11 are each tried without a certificate, with a
//! certificate of another CA, and with a valid certificate of the wrong service; each is
//! refused. The same attempt with the right certificate goes through, so each refusal
//! is the ACL's and not a broken test.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use layerguard_tests::robot::{RobotPorts, robot_emulator, robot_io};
use layerguard_tests::{
    Collected, Router, emulator_state, http_get, make_certs, metric, wait_until, workspace_root,
};
use layerguard_wire::msg::{
    CommandReply, Header, Motion, Pose, RobotCommand, RobotState, SafeCommand,
};
use layerguard_wire::{CellId, encode, now_ns};

const CELL: &str = "sec";

/// How the outsider presents itself.
#[derive(Clone, Copy)]
enum Credential<'a> {
    /// No certificate, but it trusts the cell's CA.
    None,
    /// Plain TCP to the TLS port.
    PlainTcp,
    /// `<name>.pem` of the directory `dir` (the cell's, or another CA's).
    Cert(&'a Path, &'a str),
}

/// The outsider's command line for `action` (`put KEY HEX` or `token KEY`).
fn outsider(
    router: &Router,
    ca: &Path,
    who: Credential<'_>,
    action: &[String],
    hold_s: f64,
) -> Command {
    let mut c = Command::new("python3");
    c.arg(workspace_root().join("tests/e2e/outsider.py"));
    let endpoint = match who {
        Credential::PlainTcp => router.endpoint.replacen("quic/", "tcp/", 1),
        _ => router.endpoint.clone(),
    };
    c.arg(endpoint).args(["--hold", &hold_s.to_string()]);
    if !matches!(who, Credential::PlainTcp) {
        c.arg("--ca").arg(ca.join("ca.pem"));
    }
    if let Credential::Cert(dir, name) = who {
        c.arg("--cert").arg(dir.join(format!("{name}.pem")));
        c.arg("--key").arg(dir.join(format!("{name}.key")));
    }
    c.args(action).stdout(Stdio::piped()).stderr(Stdio::piped());
    c
}

/// Starts the outsider and returns it with its first line (`opened` or `refused: ...`).
fn start(mut c: Command) -> anyhow::Result<(Child, String)> {
    let mut child = c.spawn()?;
    let mut line = String::new();
    if let Some(out) = child.stdout.take() {
        BufReader::new(out).read_line(&mut line)?;
    }
    Ok((child, line.trim().to_owned()))
}

/// Runs the outsider to its end: its first line.
fn run(c: Command) -> anyhow::Result<String> {
    let (mut child, line) = start(c)?;
    let status = child.wait()?;
    if line.is_empty() {
        let mut err = String::new();
        if let Some(e) = child.stderr.take() {
            std::io::Read::read_to_string(&mut BufReader::new(e), &mut err)?;
        }
        anyhow::bail!("the outsider printed nothing ({status}): {err}");
    }
    Ok(line)
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn pause(id: u64) -> RobotCommand {
    RobotCommand {
        header: Header {
            stamp_ns: now_ns(),
            seq: 1,
        },
        id,
        requester: "alerting".into(),
        command: SafeCommand::Pause,
        reason: "spoofed".into(),
    }
}

/// A state saying the laser is off, marked by its sequence number.
fn spoofed_state(seq: u64) -> RobotState {
    RobotState {
        header: Header {
            stamp_ns: now_ns(),
            seq,
        },
        joints: [0.0; 6],
        positioner: None,
        tcp: Pose {
            translation: [0.0; 3],
            rotation: [1.0, 0.0, 0.0, 0.0],
        },
        motion: Motion::Stopped,
        laser_on: false,
        laser_power: 0.0,
    }
}

/// The services whose liveliness tokens the observer sees now.
fn tokens(rt: &tokio::runtime::Runtime, session: &zenoh::Session, cell: &CellId) -> Vec<String> {
    rt.block_on(async {
        let Ok(replies) = session.liveliness().get(cell.health_all()).await else {
            return Vec::new();
        };
        let mut names = Vec::new();
        while let Ok(r) = replies.recv_async().await {
            if let Ok(s) = r.result()
                && let Some(name) = cell.service_of_health_key(s.key_expr().as_str())
            {
                names.push(name.to_owned());
            }
        }
        names
    })
}

/// The keys of every sample on `keys` whose payload starts with `spoofed `.
struct Seen {
    keys: std::sync::Arc<std::sync::Mutex<Vec<String>>>,
    _subscriber: zenoh::pubsub::Subscriber<()>,
}

impl Seen {
    fn on(
        rt: &tokio::runtime::Runtime,
        session: &zenoh::Session,
        keys: &str,
    ) -> anyhow::Result<Self> {
        let seen = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let s = seen.clone();
        let subscriber = rt
            .block_on(async {
                session
                    .declare_subscriber(keys)
                    .callback(move |sample| {
                        if sample.payload().to_bytes().starts_with(b"spoofed ")
                            && let Ok(mut v) = s.lock()
                        {
                            let key = sample.key_expr().as_str().to_owned();
                            if !v.contains(&key) {
                                v.push(key);
                            }
                        }
                    })
                    .await
            })
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        Ok(Self {
            keys: seen,
            _subscriber: subscriber,
        })
    }

    fn spoofed(&self) -> Vec<String> {
        self.keys.lock().map(|v| v.clone()).unwrap_or_default()
    }
}

struct Cellside {
    dir: tempfile::TempDir,
    certs: PathBuf,
    rogue: PathBuf,
    router: Router,
    p: RobotPorts,
    rt: tokio::runtime::Runtime,
    session: zenoh::Session,
    cell: CellId,
}

fn cellside() -> anyhow::Result<Cellside> {
    let dir = tempfile::tempdir()?;
    let certs = dir.path().join("certs");
    let rogue = dir.path().join("rogue");
    make_certs(&certs, CELL)?;
    // Another CA issuing the very same names: valid certificates, wrong issuer.
    make_certs(&rogue, CELL)?;
    let router = Router::start_secure(dir.path(), &certs)?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    let session = rt.block_on(layerguard_tests::client_session(&router))?;
    Ok(Cellside {
        dir,
        certs,
        rogue,
        router,
        p: RobotPorts::free(),
        rt,
        session,
        cell: CellId::new(CELL)?,
    })
}

#[test]
fn the_bus_refuses_outsiders_and_wrong_certificates_and_carries_the_real_pause()
-> anyhow::Result<()> {
    let Cellside {
        dir,
        certs,
        rogue,
        router,
        p,
        rt,
        session,
        cell,
    } = cellside()?;
    let _emu = robot_emulator(&p, dir.path(), &[])?;
    let states = rt.block_on(Collected::<RobotState>::on(&session, cell.robot_state()))?;
    let replies = rt.block_on(Collected::<CommandReply>::on(&session, cell.robot_reply()))?;
    let _rio = robot_io(&p, &router, CELL, "", dir.path())?;
    // robot-io joined over TLS, and the observer sees its state through the ACL.
    wait_until(Duration::from_secs(30), "the robot state to flow", || {
        states.all().iter().any(|s| s.motion == Motion::Moving)
    })?;
    wait_until(Duration::from_secs(10), "robot-io's token", || {
        tokens(&rt, &session, &cell).contains(&"robot-io".to_owned())
    })?;

    let command = |id: u64| vec!["put".into(), cell.robot_command(), hex(&encode(&pause(id)))];
    // 1. No way in without a certificate of the cell's CA.
    for (who, what) in [
        (Credential::None, "no client certificate"),
        (Credential::PlainTcp, "plain TCP"),
        (
            Credential::Cert(&rogue, "alerting"),
            "alerting's name from another CA",
        ),
    ] {
        let line = run(outsider(&router, &certs, who, &command(7), 1.0))?;
        assert!(line.starts_with("refused"), "{what}: {line}");
    }

    // 2. A valid certificate of the wrong service: a spoofed pause, a spoofed state saying
    //    the laser is off, a spoofed liveliness token. All refused by the ACL.
    let cleaning = Credential::Cert(&certs, "cleaning");
    assert_eq!(
        run(outsider(&router, &certs, cleaning, &command(42), 2.0))?,
        "opened"
    );
    let state = vec![
        "put".into(),
        cell.robot_state(),
        hex(&encode(&spoofed_state(4_242_424_242))),
    ];
    assert_eq!(
        run(outsider(&router, &certs, cleaning, &state, 2.0))?,
        "opened"
    );
    let token = vec!["token".into(), cell.health("inspector")];
    let (mut held, line) = start(outsider(&router, &certs, cleaning, &token, 3.0))?;
    assert_eq!(line, "opened");
    std::thread::sleep(Duration::from_millis(1500));
    let seen = tokens(&rt, &session, &cell);
    held.wait()?;
    assert!(
        !seen.contains(&"inspector".to_owned()),
        "cleaning's spoofed token: {seen:?}"
    );
    // Every other output of another service, from cleaning's certificate: a reply that
    // would stop alerting's retries, a report that would hide a silent inspector, an alert,
    // robot-io's outputs. None reaches a subscriber (the observer sees every key).
    let seen = Seen::on(&rt, &session, "layerguard/sec/**")?;
    for key in [
        cell.robot_reply(),
        cell.defect_report(),
        cell.alerts(),
        cell.robot_state(),
        cell.robot_command(),
        cell.profile(),
        cell.cloud_workpiece(),
    ] {
        let marker = hex(format!("spoofed {key}").as_bytes());
        let put = vec!["put".into(), key.clone(), marker];
        assert_eq!(
            run(outsider(&router, &certs, cleaning, &put, 1.0))?,
            "opened"
        );
    }
    // cleaning's own output does go through: the sweep above was heard.
    let own = cell.cloud_segmented();
    let put = vec![
        "put".into(),
        own.clone(),
        hex(format!("spoofed {own}").as_bytes()),
    ];
    assert_eq!(
        run(outsider(&router, &certs, cleaning, &put, 1.0))?,
        "opened"
    );
    wait_until(Duration::from_secs(5), "cleaning's own output", || {
        seen.spoofed().contains(&own)
    })?;
    assert_eq!(
        seen.spoofed(),
        vec![own],
        "only cleaning's own key got through"
    );
    let m = http_get(p.metrics, "/metrics")?;
    let received = metric(
        &m,
        "layerguard_robot_io_received_messages_total{topic=\"robot_command\"}",
    );
    assert!(
        received.unwrap_or(0.0) == 0.0,
        "robot-io received a spoofed command: {received:?}"
    );
    assert!(
        replies.all().iter().all(|r| r.command_id != 42),
        "{:?}",
        replies.all()
    );
    assert!(
        states.all().iter().all(|s| s.header.seq != 4_242_424_242),
        "a spoofed state"
    );
    let e = emulator_state(p.sim_link)?;
    assert!(
        e.moving && e.laser_on && e.laser_power > 0.0,
        "still printing: {e:?}"
    );

    // 3. The same attempts with the right certificates go through: the refusals above are
    //    the ACL's. The inspector's token is seen; robot-io's state is delivered; alerting's
    //    pause is executed.
    let inspector = Credential::Cert(&certs, "inspector");
    let (mut held, line) = start(outsider(&router, &certs, inspector, &token, 3.0))?;
    assert_eq!(line, "opened");
    wait_until(Duration::from_secs(3), "the inspector's token", || {
        tokens(&rt, &session, &cell).contains(&"inspector".to_owned())
    })?;
    held.wait()?;
    let robot = Credential::Cert(&certs, "robot-io");
    let state = vec![
        "put".into(),
        cell.robot_state(),
        hex(&encode(&spoofed_state(4_242_424_243))),
    ];
    assert_eq!(
        run(outsider(&router, &certs, robot, &state, 1.5))?,
        "opened"
    );
    assert!(
        states.all().iter().any(|s| s.header.seq == 4_242_424_243),
        "robot-io's certificate"
    );
    let alerting = Credential::Cert(&certs, "alerting");
    assert_eq!(
        run(outsider(&router, &certs, alerting, &command(43), 2.0))?,
        "opened"
    );
    wait_until(
        Duration::from_secs(10),
        "the reply to alerting's pause",
        || replies.all().iter().any(|r| r.command_id == 43 && r.ok),
    )?;
    let e = emulator_state(p.sim_link)?;
    assert!(
        !e.moving && !e.laser_on && e.laser_power == 0.0,
        "paused: {e:?}"
    );
    Ok(())
}

#[test]
fn a_service_with_certificates_refuses_a_plain_endpoint_and_a_missing_file() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let certs = dir.path().join("certs");
    make_certs(&certs, CELL)?;
    // cleaning with the certificates, connecting to `endpoint`: its error output, which it
    // must fail with.
    let refused = |endpoint: &str| -> anyhow::Result<String> {
        let out = Command::new(layerguard_tests::bin("layerguard-cleaning"))
            .args(["--cell", CELL, "--mode", "client", "--connect", endpoint])
            .arg("--certs")
            .arg(&certs)
            .output()?;
        anyhow::ensure!(!out.status.success(), "cleaning started with {endpoint}");
        Ok(String::from_utf8_lossy(&out.stderr).into_owned())
    };
    let err = refused("tcp/127.0.0.1:1")?;
    assert!(err.contains("must be quic/"), "{err}");
    std::fs::remove_file(certs.join("cleaning.key"))?;
    let err = refused("quic/127.0.0.1:1")?;
    assert!(err.contains("cleaning.key is missing"), "{err}");
    Ok(())
}
