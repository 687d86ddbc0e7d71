//! The viewer service (`layerguard-viewer`) as a process, checked by a Foxglove WebSocket
//! client we did not write (viewer_client.py: the `websockets` package, CDR decoded by
//! `mcap-ros2-support` and `rosbags`): it advertises the cell's channels with their ROS 2
//! schemas, sends what a late client needs at once (the layer so far), then every message
//! live; the layer cloud grows by window and holds each voxel once; a client that does not
//! ask for the Foxglove subprotocol is refused.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::process::{Command, Stdio};
use std::time::Duration;

use layerguard_tests::{
    Router, client_session, free_port, segmented_window, service, wait_until, workspace_root,
};
use layerguard_wire::msg::{
    Alert, AlertKind, DefectClass, DefectRegion, DefectReport, Header, Motion, Pose, RegionKind,
    RobotState, SegmentedWindow, Severity,
};
use layerguard_wire::nalgebra::Point3;
use layerguard_wire::{CellId, encode};
use serde_json::Value;

fn header(seq: u64) -> Header {
    Header {
        stamp_ns: layerguard_wire::now_ns(),
        seq,
    }
}

/// Window `n`: a 10 mm strip of the layer top at z = 10 mm, 5 mm further than the last.
fn window(n: u64) -> SegmentedWindow {
    let x0 = n as f32 * 5.0;
    let pts: Vec<_> = (0..100)
        .flat_map(|i| (0..20).map(move |j| Point3::new(x0 + i as f32 * 0.1, j as f32 * 0.1, 10.0)))
        .collect();
    segmented_window(n, &pts)
}

fn report(n: u64, bulge: bool) -> DefectReport {
    let x = n as f64 * 5.0 + 2.0;
    DefectReport {
        header: header(n),
        window: n,
        oldest_stamp_ns: 0,
        class: if bulge {
            DefectClass::Bulge
        } else {
            DefectClass::None
        },
        regions: if bulge {
            vec![DefectRegion {
                kind: RegionKind::Bulge,
                centroid: [x, 1.0, 10.4],
                bbox_min: [x - 0.5, 0.5, 10.0],
                bbox_max: [x + 0.5, 1.5, 10.6],
                points: 40,
                max_deviation_mm: 0.6,
                area_mm2: 1.0,
                truncated: false,
            }]
        } else {
            Vec::new()
        },
        plane: [0.0, 0.0, 1.0, -10.0],
        layer: 40,
        model_version: "test".into(),
        identify_ms: 1.0,
        surface_points: 2000,
    }
}

fn state(seq: u64) -> RobotState {
    RobotState {
        header: header(seq),
        joints: [0.0; 6],
        positioner: None,
        tcp: Pose {
            translation: [12.0, 3.0, 250.0],
            rotation: [1.0, 0.0, 0.0, 0.0],
        },
        motion: Motion::Moving,
        laser_on: true,
        laser_power: 0.5,
    }
}

#[test]
fn a_foxglove_client_sees_the_layer_grow_with_its_defects_and_the_tcp() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let d = dir.path();
    let router = Router::start(d)?;
    let ws_port = free_port();
    let cfg = d.join("viewer.toml");
    std::fs::write(
        &cfg,
        format!("[viewer]\nlisten = \"127.0.0.1:{ws_port}\"\n"),
    )?;
    let _viewer = service("viewer", &router, "vc", &cfg, free_port(), d)?;
    wait_until(Duration::from_secs(20), "the WebSocket port", || {
        TcpStream::connect(("127.0.0.1", ws_port)).is_ok()
    })?;

    // A plain WebSocket handshake without the Foxglove subprotocol is refused.
    let mut raw = TcpStream::connect(("127.0.0.1", ws_port))?;
    raw.set_read_timeout(Some(Duration::from_secs(5)))?;
    raw.write_all(
        b"GET / HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
          Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n",
    )?;
    let mut answer = String::new();
    let _ = raw.read_to_string(&mut answer);
    assert!(answer.starts_with("HTTP/1.1 400"), "{answer}");

    let rt = tokio::runtime::Runtime::new()?;
    let session = rt.block_on(client_session(&router))?;
    let cell = CellId::new("vc")?;
    let put = |key: String, bytes: Vec<u8>| {
        rt.block_on(async { session.put(key, bytes).await })
            .map_err(|e| anyhow::anyhow!("{e}"))
    };
    // Before the client: two windows of layer 40, one with a bulge.
    for n in 0..2 {
        put(cell.cloud_segmented(), encode(&window(n)))?;
        put(cell.defect_report(), encode(&report(n, n == 1)))?;
        std::thread::sleep(Duration::from_millis(100));
    }
    let client = Command::new("python3")
        .arg(workspace_root().join("tests/e2e/viewer_client.py"))
        .arg(format!("ws://127.0.0.1:{ws_port}"))
        .arg("4")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()?;
    std::thread::sleep(Duration::from_millis(1500));
    // Live: two more windows (the second with a bulge), robot samples, an alert.
    for n in 2..4 {
        put(cell.cloud_segmented(), encode(&window(n)))?;
        put(cell.defect_report(), encode(&report(n, n == 3)))?;
        put(cell.robot_state(), encode(&state(n)))?;
        std::thread::sleep(Duration::from_millis(100));
    }
    let alert = Alert {
        header: header(1),
        severity: Severity::Critical,
        kind: AlertKind::PipelineUp,
        message: "the viewer shows this".into(),
    };
    put(cell.alerts(), encode(&alert))?;
    let out = client.wait_with_output()?;
    anyhow::ensure!(
        out.status.success(),
        "viewer_client.py (needs pip websockets, mcap-ros2-support, rosbags; see .ci/run): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout)?;
    eprintln!("viewer_client.py: {v}");
    let got = &v["got"];
    let topic = |t: &str| &got[format!("/layerguard/vc/{t}")];
    // The layer: 4 windows of 10 x 2 mm, 5 mm apart: 25 x 2 mm, in 0.2 mm voxels 125 x 10.
    let layer = topic("cloud/layer");
    assert_eq!(layer["points"], 1250, "{v}");
    assert_eq!(layer["frame"], "workpiece", "{v}");
    assert!(
        layer["messages"].as_u64() >= Some(3),
        "the latched layer, then 2 live: {v}"
    );
    // Both bulges, box and label each, the first one sent before the client came.
    let markers = topic("defects/markers");
    assert_eq!(markers["markers"], 4, "{v}");
    let texts = markers["texts"].as_array().cloned().unwrap_or_default();
    assert!(
        texts
            .iter()
            .all(|t| t.as_str().is_some_and(|t| t.starts_with("bulge +0.60 mm")))
    );
    assert_eq!(topic("cloud/segmented")["points"], 2000, "{v}");
    let tcp = topic("robot/tcp");
    assert!(
        (tcp["z_m"].as_f64().unwrap_or(0.0) - 0.25).abs() < 1e-9,
        "mm to m: {v}"
    );
    assert_eq!(got["/tf"]["child"], "tcp", "{v}");
    assert_eq!(
        topic("alerts")["last"]["message"],
        "the viewer shows this",
        "{v}"
    );
    assert_eq!(topic("defects/report")["last"]["window"], 3, "{v}");
    // The op the server does not offer is answered, not ignored.
    let statuses = v["statuses"].to_string();
    assert!(statuses.contains("publish-nothing"), "{v}");
    rt.block_on(async { session.close().await })
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}
