//! What every service promises: a typo in its config stops it at start with a message that
//! names the key; undecodable bytes on its input are counted and dropped while it keeps
//! running; its /metrics is Prometheus text.

use std::time::Duration;

use layerguard_tests::{Proc, Router, bin, free_port, http_get, metric, wait_until};
use layerguard_wire::msg::{CloudChunk, Header, ProfileSpan};
use layerguard_wire::{CellId, encode, points};

#[test]
fn unknown_config_key_is_named_and_refused() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let cfg = dir.path().join("cleaning.toml");
    std::fs::write(
        &cfg,
        "[runtime]\ncell = \"t1\"\n\n[window]\nmode = \"timer\"\nperiod_s = 1.0\n\n[clean]\nvoxel_size = 0.2\n",
    )?;
    let mut p = Proc::start(
        "cleaning",
        &bin("layerguard-cleaning"),
        &["--config".into(), cfg.display().to_string()],
        dir.path(),
    )?;
    let status = p.wait_exit(Duration::from_secs(20))?;
    let log = p.log_text();
    assert!(
        !status.success(),
        "a config with an unknown key must not start: {log}"
    );
    assert_eq!(status.code(), Some(2), "{log}");
    assert!(
        log.contains("voxel_size"),
        "the message must name the key: {log}"
    );
    Ok(())
}

#[test]
fn undecodable_input_is_counted_and_the_service_keeps_running() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let router = Router::start(dir.path())?;
    let metrics_port = free_port();
    let args: Vec<String> = [
        "--cell",
        "t2",
        "--mode",
        "client",
        "--connect",
        &router.endpoint,
        "--metrics",
        &format!("127.0.0.1:{metrics_port}"),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let mut svc = Proc::start("cleaning", &bin("layerguard-cleaning"), &args, dir.path())?;
    svc.wait_ready(Duration::from_secs(20), "the metrics endpoint", || {
        http_get(metrics_port, "/metrics").is_ok()
    })?;

    let cell = CellId::new("t2")?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    let session = rt.block_on(layerguard_tests::client_session(&router))?;
    let key = cell.cloud_workpiece();
    let decode_errors = "layerguard_cleaning_decode_errors_total{topic=\"cloud_workpiece\"}";
    let received = "layerguard_cleaning_points_in_total";
    // Until the service's subscription has propagated, puts may be lost: repeat the garbage
    // until the counter moves, then send an exact number more.
    wait_until(
        Duration::from_secs(20),
        "the first garbage to be counted",
        || {
            rt.block_on(async { session.put(&key, vec![0xFFu8, 0x00, 0x13, 0x37]).await })
                .is_ok()
                && http_get(metrics_port, "/metrics")
                    .ok()
                    .and_then(|t| metric(&t, decode_errors))
                    .is_some_and(|v| v >= 1.0)
        },
    )?;
    // The repeated puts of that loop may still be arriving: count from when the counter
    // stands still (two reads 300 ms apart agree).
    let count = || {
        http_get(metrics_port, "/metrics")
            .ok()
            .and_then(|t| metric(&t, decode_errors))
    };
    let mut before = 0.0;
    wait_until(
        Duration::from_secs(20),
        "the decode errors to settle",
        || {
            let first = count();
            std::thread::sleep(Duration::from_millis(300));
            match (first, count()) {
                (Some(a), Some(b)) if a == b => {
                    before = a;
                    true
                }
                _ => false,
            }
        },
    )?;
    let garbage: [&[u8]; 4] = [b"", b"\x01", b"\x01\x00\x03truncated", &[0u8; 64]];
    for g in garbage {
        rt.block_on(async { session.put(&key, g.to_vec()).await })
            .map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    wait_until(Duration::from_secs(20), "four more decode errors", || {
        http_get(metrics_port, "/metrics")
            .ok()
            .and_then(|t| metric(&t, decode_errors))
            == Some(before + 4.0)
    })?;
    assert!(
        svc.try_status().is_none(),
        "the service died on bad input: {}",
        svc.log_text()
    );

    // And it still takes good data.
    let chunk = CloudChunk {
        header: Header {
            stamp_ns: layerguard_wire::now_ns(),
            seq: 0,
        },
        profiles: vec![ProfileSpan {
            offset: 0,
            stamp_ns: layerguard_wire::now_ns(),
            odometer_mm: 0.0,
        }],
        max_pose_gap_ns: 0,
        points: points::pack_xyz(&[nalgebra_point(1.0, 2.0, 3.0), nalgebra_point(1.0, 2.1, 3.0)]),
    };
    rt.block_on(async { session.put(&key, encode(&chunk)).await })
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    wait_until(
        Duration::from_secs(20),
        "the good chunk to be taken",
        || {
            http_get(metrics_port, "/metrics")
                .ok()
                .and_then(|t| metric(&t, received))
                == Some(2.0)
        },
    )?;
    let text = http_get(metrics_port, "/metrics")?;
    assert!(
        text.contains("# TYPE layerguard_cleaning_decode_errors_total counter"),
        "{text}"
    );
    assert!(text.contains("process_resident_memory_bytes"), "{text}");
    rt.block_on(async { session.close().await })
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let status = svc.terminate(Duration::from_secs(20))?;
    assert!(
        status.success(),
        "SIGTERM must stop it cleanly: {}",
        svc.log_text()
    );
    Ok(())
}

fn nalgebra_point(x: f32, y: f32, z: f32) -> layerguard_wire::nalgebra::Point3<f32> {
    layerguard_wire::nalgebra::Point3::new(x, y, z)
}
