//! Recording and replay (`layerguard record`, `layerguard replay`), checked by readers we did
//! not write:
//! - the demo's recording is read by the Python `mcap` package, its ROS 2 channels decoded by
//!   `mcap-ros2-support` and again by `rosbags`' own Humble types (recording_check.py), and
//!   replayed through fresh cleaning and inspector services it gives the same defect
//!   reports, window for window;
//! - a recorder killed mid-recording leaves a file those readers read up to its last chunk,
//!   and replay publishes what it holds; on the production bus (mutual TLS and the ACL) as
//!   the `recorder` and `replay` parties.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

use layerguard_recording::Playback;
use layerguard_tests::{
    Collected, Proc, Router, bin, client_session, free_port, make_certs, service, session_as,
    wait_until, workspace_root,
};
use layerguard_wire::msg::{
    Alert, AlertKind, DefectClass, DefectReport, Header, SegmentedWindow, Severity, StageCounts,
};
use layerguard_wire::{CellId, decode, encode, points};
use serde_json::Value;

fn strings(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| s.to_string()).collect()
}

/// recording_check.py's JSON summary of `file`.
fn check(file: &Path, truncated: bool) -> anyhow::Result<Value> {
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

/// The defect reports of a recording: class and region count by window.
fn recorded_reports(file: &Path) -> anyhow::Result<BTreeMap<u64, (DefectClass, usize)>> {
    let mut p = Playback::open(file)?;
    let mut out = BTreeMap::new();
    while let Some(m) = p.next_message()? {
        if m.key.ends_with("/defects/report") {
            let r: DefectReport = decode(&m.payload)?;
            out.insert(r.window, (r.class, r.regions.len()));
        }
    }
    Ok(out)
}

fn replay(file: &Path, router: &Router, extra: &[&str], log: &Path) -> anyhow::Result<String> {
    let mut args = strings(&["replay"]);
    args.push(file.display().to_string());
    args.extend(strings(&[
        "--mode",
        "client",
        "--connect",
        &router.endpoint,
    ]));
    args.extend(router.cert_args());
    args.extend(strings(extra));
    let mut p = Proc::start("replay", &bin("layerguard"), &args, log)?;
    let status = p.wait_exit(Duration::from_secs(120))?;
    let text = p.log_text();
    anyhow::ensure!(status.success(), "replay failed ({status}):\n{text}");
    Ok(text)
}

#[test]
fn the_demo_recording_reads_in_outside_tools_and_replays_to_the_same_reports() -> anyhow::Result<()>
{
    let dir = tempfile::tempdir()?;
    let d = dir.path();
    let root = workspace_root();
    let out = d.join("out");
    let mut demo = Proc::start(
        "demo",
        &bin("layerguard"),
        &strings(&[
            "demo",
            "--launch",
            &root.join("deploy/demo/launch.toml").display().to_string(),
            "--scene",
            &root.join("deploy/sim/bulge.toml").display().to_string(),
            "--out",
            &out.display().to_string(),
        ]),
        d,
    )?;
    let status = demo.wait_exit(Duration::from_secs(240))?;
    anyhow::ensure!(status.success(), "demo: {status}\n{}", demo.log_text());
    let file = out.join("recording.mcap");

    // Outside readers.
    let seen = check(&file, false)?;
    eprintln!("recording_check.py: {seen}");
    let n = |k: &str| seen[k].as_u64().unwrap_or(0);
    let recorded = recorded_reports(&file)?;
    assert!(n("segmented_clouds") >= 10, "{seen}");
    assert_eq!(n("reports") as usize, recorded.len(), "{seen}");
    assert!(n("markers") >= 2 && n("poses") >= 10, "{seen}");
    let classes = seen["classes"].as_array().cloned().unwrap_or_default();
    assert!(classes.iter().any(|c| c == "Bulge"), "{seen}");

    // Replayed through fresh services on a bus of its own: the same windows, the same
    // verdicts.
    let router = Router::start(d)?;
    let cfg = d.join("inspector.toml");
    std::fs::write(
        &cfg,
        std::fs::read_to_string(root.join("deploy/config/inspector.toml"))?.replace(
            "\"deploy/models/",
            &format!("\"{}/deploy/models/", root.display()),
        ),
    )?;
    let cleaning_port = free_port();
    let _cleaning = service(
        "cleaning",
        &router,
        "demo",
        &root.join("deploy/config/cleaning.toml"),
        cleaning_port,
        d,
    )?;
    let _inspector = service("inspector", &router, "demo", &cfg, free_port(), d)?;
    let rt = tokio::runtime::Runtime::new()?;
    let session = rt.block_on(client_session(&router))?;
    let cell = CellId::new("demo")?;
    let reports = rt.block_on(Collected::<DefectReport>::on(
        &session,
        cell.defect_report(),
    ))?;
    let text = replay(&file, &router, &["--only", "cloud/workpiece"], d)?;
    eprintln!("{text}");
    wait_until(Duration::from_secs(60), "every window's report", || {
        reports.len() >= recorded.len()
    })?;
    let replayed: BTreeMap<u64, (DefectClass, usize)> = reports
        .all()
        .into_iter()
        .map(|r| (r.window, (r.class, r.regions.len())))
        .collect();
    assert_eq!(
        replayed, recorded,
        "replayed (left) and recorded (right) reports"
    );
    rt.block_on(async { session.close().await })
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}

fn window(n: u64) -> SegmentedWindow {
    let pts: Vec<_> = (0..500)
        .map(|i| {
            let i = i as f32;
            layerguard_wire::nalgebra::Point3::new(i * 0.1, n as f32, 10.0)
        })
        .collect();
    SegmentedWindow {
        header: Header {
            stamp_ns: layerguard_wire::now_ns(),
            seq: n,
        },
        window: n,
        oldest_stamp_ns: 0,
        odometer_mm: [0.0, 1.0],
        leading_edge: None,
        plane: [0.0, 0.0, 1.0, -10.0],
        substrate: None,
        counts: StageCounts::default(),
        clean_ms: 1.0,
        archive: None,
        points: points::pack_xyz(&pts),
    }
}

#[test]
fn a_killed_recorder_leaves_a_readable_file_that_replays_on_the_secure_bus() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let d = dir.path();
    let certs = d.join("certs");
    make_certs(&certs, "rec")?;
    let router = Router::start_secure(d, &certs)?;
    let file = d.join("killed.mcap");
    let metrics = free_port();
    let mut args = strings(&["record", "--cell", "rec", "--mode", "client", "--connect"]);
    args.push(router.endpoint.clone());
    args.extend(router.cert_args());
    args.extend(strings(&["--output", &file.display().to_string()]));
    args.extend(strings(&["--metrics", &format!("127.0.0.1:{metrics}")]));
    let mut recorder = Proc::start("recorder", &bin("layerguard"), &args, d)?;
    recorder.wait_ready(Duration::from_secs(30), "the recorder", || {
        layerguard_tests::http_get(metrics, "/metrics").is_ok()
    })?;
    let rt = tokio::runtime::Runtime::new()?;
    // The cleaning service's certificate: it may publish segmented windows; alerting's for
    // the alerts.
    let cleaning = rt.block_on(session_as(&router.endpoint, Some(&certs), "cleaning"))?;
    let alerting = rt.block_on(session_as(&router.endpoint, Some(&certs), "alerting"))?;
    let cell = CellId::new("rec")?;
    // The recorder's subscription reaches the router before the first put.
    std::thread::sleep(Duration::from_millis(500));
    let sent = 40u64;
    for i in 0..sent {
        rt.block_on(async {
            cleaning
                .put(cell.cloud_segmented(), encode(&window(i)))
                .await?;
            let alert = Alert {
                header: Header {
                    stamp_ns: i,
                    seq: i,
                },
                severity: Severity::Info,
                kind: AlertKind::PipelineUp,
                message: format!("alert {i}"),
            };
            alerting.put(cell.alerts(), encode(&alert)).await
        })
        .map_err(|e| anyhow::anyhow!("{e}"))?;
        std::thread::sleep(Duration::from_millis(50));
    }
    // Two seconds for the last chunk to close (a chunk closes at least every second), then a
    // crash: no summary, no footer.
    wait_until(
        Duration::from_secs(10),
        "the recorder to see every message",
        || {
            layerguard_tests::http_get(metrics, "/metrics")
                .ok()
                .and_then(|t| layerguard_tests::metric(&t, "layerguard_recorder_messages_total"))
                == Some((2 * sent) as f64)
        },
    )?;
    std::thread::sleep(Duration::from_millis(2500));
    recorder.kill()?;

    let seen = check(&file, true)?;
    eprintln!("recording_check.py --truncated: {seen}");
    assert_eq!(seen["own"].as_u64(), Some(2 * sent), "{seen}");
    assert_eq!(seen["segmented_clouds"].as_u64(), Some(sent), "{seen}");
    let mut p = Playback::open(&file)?;
    let mut read = 0;
    let end = loop {
        match p.next_message() {
            Ok(Some(_)) => read += 1,
            other => break other,
        }
    };
    assert_eq!(read, 2 * sent);
    assert!(
        matches!(end, Err(layerguard_recording::ReadError::Truncated { .. })),
        "{end:?}"
    );

    // Replayed as the `replay` party, ten times faster: the observer gets every window.
    let observer = rt.block_on(client_session(&router))?;
    let windows = rt.block_on(Collected::<SegmentedWindow>::on(
        &observer,
        cell.cloud_segmented(),
    ))?;
    let text = replay(&file, &router, &["--rate", "10"], d)?;
    assert!(text.contains("without the MCAP footer"), "{text}");
    wait_until(Duration::from_secs(20), "every replayed window", || {
        windows.len() as u64 >= sent
    })?;
    let got: Vec<u64> = windows.all().iter().map(|w| w.window).collect();
    assert_eq!(got, (0..sent).collect::<Vec<_>>());
    assert_eq!(windows.all()[7], {
        let mut w = window(7);
        w.header.stamp_ns = windows.all()[7].header.stamp_ns;
        w
    });
    Ok(())
}
