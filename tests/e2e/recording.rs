//! The ROS-facing tools on free ports, checked by readers and clients we did not write (the
//! demo's own recording is checked by tests/e2e/demo.rs, which runs the demo):
//! - a recorder (`layerguard record`) killed mid-recording leaves a file that the Python
//!   `mcap`, `mcap-ros2-support` and `rosbags` readers (recording_check.py) read up to its last
//!   chunk, and `layerguard replay` publishes what it holds; on the production bus (mutual
//!   TLS and the ACL) as the `recorder` and `replay` parties;
//! - the viewer ([`viewer`]).

#[path = "viewer.rs"]
mod viewer;

use std::time::Duration;

use layerguard_recording::Playback;
use layerguard_tests::{
    Collected, Proc, Router, bin, client_session, free_port, make_certs, recording_check, replay,
    segmented_window, session_as, wait_until,
};
use layerguard_wire::msg::{Alert, AlertKind, Header, SegmentedWindow, Severity};
use layerguard_wire::{CellId, encode};

fn strings(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| s.to_string()).collect()
}

fn window(n: u64) -> SegmentedWindow {
    let pts: Vec<_> = (0..500)
        .map(|i| layerguard_wire::nalgebra::Point3::new(i as f32 * 0.1, n as f32, 10.0))
        .collect();
    segmented_window(n, &pts)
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

    let seen = recording_check(&file, true)?;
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
    let text = replay(
        &file,
        &router,
        &[
            "--rate",
            "10",
            "--only",
            "cloud/segmented",
            "--wait-subscribers",
            "10",
        ],
        d,
    )?;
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
