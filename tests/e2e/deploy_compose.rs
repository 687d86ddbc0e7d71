//! compose.yaml on the Docker engine with the offline images (deploy/docker/build-offline.sh,
//! deploy/compose/offline.yaml): every container starts, Prometheus in the stack scrapes
//! every service (asked through its HTTP API), the simulated bulge pauses the emulated
//! robot (read back from the robot emulator's sim link), Prometheus fires DefectFound, and
//! Alertmanager delivers it to the cell's alert inbox (a webhook listener, as a chat or
//! pager would be): firing with the defect's place, then resolved.
//!
//! Uses the stack's fixed ports on 127.0.0.1 (9090, 9095, 5999, 9101-9106, 9108, 8765): it runs in the
//! nextest group `cell`, one test at a time. The project is taken down at the end, also on
//! failure. The phases' durations go to stderr (`--no-capture` shows them).

#[path = "deploy_support.rs"]
mod deploy_support;

use std::collections::BTreeSet;
use std::io::{Read, Write};
use std::time::{Duration, Instant, SystemTime};

use anyhow::{Context, bail};
use deploy_support::{
    Project, RobotNow, build_offline_images, docker_and_compose, metric_at, robot_now, wait_for,
};
use layerguard_tests::http_get;
use serde_json::Value;

const PROMETHEUS: u16 = 9090;
const SIM_LINK: u16 = 5999;
const PROFILER: u16 = 9102;
const ALERTING: u16 = 9106;
const ALERT_INBOX: u16 = 9095;
/// Containers of the offline stack: compose.yaml's services without Grafana (the planner's
/// included: it has exited at the pause; and the certs job, done before the router started).
const CONTAINERS: usize = 15;
/// The services' metrics ports on the host, in [`SERVICES`]' order.
const METRICS_PORTS: [u16; 7] = [9101, PROFILER, 9103, 9104, 9105, ALERTING, 9108];
const SERVICES: [&str; 7] = [
    "robot-io",
    "profiler",
    "pose-fusion",
    "cleaning",
    "inspector",
    "alerting",
    "viewer",
];

/// `GET path` on Prometheus as HTTP/1.0 (no chunked body), parsed as its API's JSON.
fn prometheus(path: &str) -> anyhow::Result<Value> {
    let mut s = std::net::TcpStream::connect(("127.0.0.1", PROMETHEUS))?;
    s.set_read_timeout(Some(Duration::from_secs(5)))?;
    write!(s, "GET {path} HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n")?;
    let mut text = String::new();
    s.read_to_string(&mut text)?;
    let (head, body) = text.split_once("\r\n\r\n").context("no HTTP head")?;
    if !head.lines().next().is_some_and(|l| l.contains(" 200 ")) {
        bail!("GET {path}: {}", head.lines().next().unwrap_or_default());
    }
    let v: Value = serde_json::from_str(body).context("Prometheus answered no JSON")?;
    if v["status"] != "success" {
        bail!("GET {path}: {v}");
    }
    Ok(v)
}

/// Every active target is up and the layerguard job has exactly the six services.
fn targets_up() -> Result<Option<BTreeSet<String>>, String> {
    let v = prometheus("/api/v1/targets").map_err(|e| format!("{e:#}"))?;
    let targets = v["data"]["activeTargets"]
        .as_array()
        .cloned()
        .unwrap_or_default();
    let mut up = BTreeSet::new();
    let mut seen = Vec::new();
    for t in &targets {
        let service = t["labels"]["service"]
            .as_str()
            .or(t["labels"]["job"].as_str())
            .unwrap_or("?");
        let health = t["health"].as_str().unwrap_or("?");
        seen.push(format!("{service}: {health} {}", t["lastError"]));
        if health == "up" && t["labels"]["job"] == "layerguard" {
            up.insert(service.to_owned());
        }
    }
    let all_up = targets.iter().all(|t| t["health"] == "up");
    let wanted: BTreeSet<String> = SERVICES.iter().map(|s| s.to_string()).collect();
    if all_up && up == wanted {
        Ok(Some(up))
    } else {
        Err(seen.join("; "))
    }
}

/// The DefectFound alert of cell-1, when Prometheus has it firing.
fn defect_alert_firing() -> Result<Option<Value>, String> {
    let v = prometheus("/api/v1/alerts").map_err(|e| format!("{e:#}"))?;
    let alerts = v["data"]["alerts"].as_array().cloned().unwrap_or_default();
    let found = alerts.iter().find(|a| {
        a["labels"]["alertname"] == "DefectFound"
            && a["labels"]["cell"] == "cell-1"
            && a["state"] == "firing"
    });
    match found {
        Some(a) => Ok(Some(a.clone())),
        None => Err(serde_json::to_string(&alerts).unwrap_or_default()),
    }
}

/// The first DefectFound alert of cell-1 with `status` that Alertmanager posted to the alert
/// inbox, with the time the inbox received it (Unix ms).
fn delivered(status: &str) -> Result<Option<(Value, Value, u64)>, String> {
    let body = http_get(ALERT_INBOX, "/notifications").map_err(|e| format!("{e:#}"))?;
    let kept: Vec<Value> = serde_json::from_str(&body).map_err(|e| format!("{e}: {body}"))?;
    for n in &kept {
        let alerts = n["payload"]["alerts"]
            .as_array()
            .cloned()
            .unwrap_or_default();
        if let Some(a) = alerts.into_iter().find(|a| {
            a["labels"]["alertname"] == "DefectFound"
                && a["labels"]["cell"] == "cell-1"
                && a["status"] == status
        }) {
            let at = n["received_unix_ms"].as_u64().unwrap_or_default();
            return Ok(Some((n.clone(), a, at)));
        }
    }
    Err(format!("{} notifications: {body}", kept.len()))
}

fn unix_ms() -> u64 {
    SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .map(|d| d.as_millis() as u64)
        .unwrap_or_default()
}

fn scenario(project: &Project) -> anyhow::Result<()> {
    let t0 = Instant::now();
    let up = project.up()?;
    eprintln!("compose up -d: {:.1} s", up.as_secs_f64());

    let (_, targets) = wait_for(
        Duration::from_secs(90),
        "Prometheus to report every target up",
        targets_up,
    )?;
    eprintln!(
        "every Prometheus target up {:.1} s after up",
        targets.as_secs_f64()
    );

    // The pause: alerting counted robot-io's acknowledgement, and the emulated controller
    // itself says the robot stands with the laser off.
    let (robot, paused) = wait_for(
        Duration::from_secs(120),
        "the bulge to pause the robot",
        || {
            let acks = metric_at(ALERTING, "layerguard_alerting_pause_acknowledged_total");
            let robot = robot_now(SIM_LINK).map_err(|e| format!("sim link: {e:#}"))?;
            match acks {
                Some(n) if n >= 1.0 && !robot.moving => Ok(Some(robot)),
                _ => Err(format!("acknowledged pauses {acks:?}, robot {robot:?}")),
            }
        },
    )?;
    // Within 250 ms of the pause (the poll period above).
    let paused_at_ms = unix_ms();
    eprintln!(
        "robot paused {:.1} s after up",
        (paused + targets).as_secs_f64()
    );
    assert_eq!(
        robot,
        RobotNow {
            moving: false,
            laser_on: false,
            laser_power: 0.0
        },
        "the pause leaves the robot standing with the laser off and at zero power"
    );
    let defects = metric_at(
        ALERTING,
        "layerguard_alerting_alerts_total{kind=\"defect\",severity=\"critical\"}",
    );
    assert!(
        defects.is_some_and(|n| n >= 1.0),
        "alerting raised a defect alert: {defects:?}"
    );
    let profiles = metric_at(PROFILER, "layerguard_profiler_profiles_total").unwrap_or(0.0);
    assert!(profiles > 500.0, "the cell scanned: {profiles} profiles");
    // The layer was a streamed job, and the pause stopped its planner.
    let planner = wait_for(Duration::from_secs(20), "the planner to stop", || {
        let out = project
            .command(&["logs", "--no-color", "planner"])
            .output()
            .map_err(|e| e.to_string())?;
        let log = String::from_utf8_lossy(&out.stdout).into_owned()
            + &String::from_utf8_lossy(&out.stderr);
        if log.contains("job stopped by the cell") {
            Ok(Some(()))
        } else {
            Err(log)
        }
    });
    assert!(planner.is_ok(), "{planner:?}");

    let (alert, firing) = wait_for(
        Duration::from_secs(60),
        "Prometheus to fire DefectFound",
        defect_alert_firing,
    )?;
    eprintln!(
        "DefectFound firing {:.1} s after the pause: {alert}",
        firing.as_secs_f64()
    );
    assert_eq!(alert["labels"]["severity"], "critical");

    // Prometheus -> Alertmanager -> the pager receiver's webhook: the alert inbox has it,
    // with the cell, the severity and where the defect is.
    let ((notification, firing, received_ms), _) = wait_for(
        Duration::from_secs(60),
        "Alertmanager to deliver DefectFound to the alert inbox",
        || delivered("firing"),
    )?;
    let to_person = received_ms.saturating_sub(paused_at_ms);
    eprintln!(
        "DefectFound delivered to the inbox {:.1} s after the pause: {firing}",
        to_person as f64 / 1e3
    );
    assert_eq!(notification["path"], "/pager", "critical goes to the pager");
    assert_eq!(notification["payload"]["receiver"], "operator-pager");
    assert_eq!(
        notification["payload"]["version"], "4",
        "Alertmanager's webhook"
    );
    assert_eq!(firing["labels"]["severity"], "critical");
    let location = firing["annotations"]["location"]
        .as_str()
        .unwrap_or_default();
    assert!(
        location.starts_with("x ") && location.contains(" mm, y ") && location.contains("layer"),
        "the notification says where the defect is: {firing}"
    );
    // Scrape 5 s + evaluation 5 s + the pager route's group_wait 0 s, with margin.
    assert!(
        to_person < 30_000,
        "DefectFound reached the inbox {to_person} ms after the pause"
    );
    // The scene ends with the pause: no new defect, and 2 minutes after the last one the
    // alert resolves, and the inbox hears so.
    let ((_, resolved, resolved_ms), _) = wait_for(
        Duration::from_secs(240),
        "Alertmanager to deliver the resolved DefectFound",
        || delivered("resolved"),
    )?;
    eprintln!(
        "DefectFound resolved at the inbox {:.1} s after the pause",
        resolved_ms.saturating_sub(paused_at_ms) as f64 / 1e3
    );
    assert_eq!(resolved["labels"]["cell"], "cell-1");
    assert!(resolved_ms > received_ms);

    let restarts = project.restarts()?;
    assert!(
        restarts.iter().all(|(_, n, _)| *n == 0),
        "no container restarted: {restarts:?}"
    );
    assert_eq!(
        restarts.len(),
        CONTAINERS,
        "every container ran: {restarts:?}"
    );
    sigkill_every_service(project)?;
    eprintln!("scenario: {:.1} s", t0.elapsed().as_secs_f64());
    Ok(())
}

/// Each of the seven services (the viewer too) killed with SIGKILL from the host (a crash, not `docker kill`,
/// which compose counts as a stop by hand): compose's `restart: unless-stopped` starts every
/// one again, and each serves its metrics again on its port.
fn sigkill_every_service(project: &Project) -> anyhow::Result<()> {
    let t = Instant::now();
    for service in SERVICES {
        let id = project.container(service)?;
        let out = deploy_support::run(std::process::Command::new("docker").args([
            "inspect",
            "--format",
            "{{.State.Pid}}",
            &id,
        ]))?;
        let pid = String::from_utf8_lossy(&out.stdout).trim().to_owned();
        deploy_support::run(std::process::Command::new("kill").args(["-KILL", &pid]))?;
    }
    wait_for(
        Duration::from_secs(120),
        "compose to restart every killed service",
        || {
            let restarts = project.restarts().map_err(|e| format!("{e:#}"))?;
            let waiting: Vec<&str> = SERVICES
                .iter()
                .zip(METRICS_PORTS)
                .filter(|(service, port)| {
                    // Compose v2 names containers <project>-<service>-1, v1 <project>_<service>_1.
                    let restarted = restarts.iter().any(|(name, n, _)| {
                        *n >= 1
                            && (name.ends_with(&format!("-{service}-1"))
                                || name.ends_with(&format!("_{service}_1")))
                    });
                    !restarted || http_get(*port, "/metrics").is_err()
                })
                .map(|(service, _)| *service)
                .collect();
            if waiting.is_empty() {
                Ok(Some(()))
            } else {
                Err(format!("not back yet: {waiting:?}; {restarts:?}"))
            }
        },
    )?;
    eprintln!(
        "every service SIGKILLed and restarted by compose in {:.1} s",
        t.elapsed().as_secs_f64()
    );
    Ok(())
}

#[test]
fn the_compose_cell_pauses_on_the_bulge_and_alertmanager_tells_the_inbox() -> anyhow::Result<()> {
    let compose = docker_and_compose()?;
    let built = build_offline_images()?;
    eprintln!("offline images: {:.1} s", built.as_secs_f64());
    let project = Project::new(
        compose,
        "lge2ecompose",
        &["compose.yaml", "deploy/compose/offline.yaml"],
        &[
            ("LAYERGUARD_SCENE", "deploy/sim/bulge.toml"),
            ("LAYERGUARD_IMAGE", "layerguard:offline"),
            (
                "LAYERGUARD_PROMETHEUS_IMAGE",
                "layerguard-prometheus:offline",
            ),
            (
                "LAYERGUARD_ALERTMANAGER_IMAGE",
                "layerguard-alertmanager:offline",
            ),
        ],
    )?;
    let result = scenario(&project);
    if result.is_err() {
        eprintln!("container logs:\n{}", project.logs());
    }
    result
}
