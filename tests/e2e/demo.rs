//! The whole simulated cell, run by the real `layerguard demo` (every emulator and service
//! its own process, Zenoh on loopback): a bulge pauses the robot after it was scanned, and
//! the same scene without the bulge is printed to the end with no pause.

use std::time::Duration;

use layerguard_tests::{Proc, bin, wait_until, workspace_root};
use serde_json::Value;

/// The demo's JSON summary, its output, and the planner's log; the demo exited 0.
fn demo(scene: &str) -> anyhow::Result<(Value, String, String)> {
    let dir = tempfile::tempdir()?;
    let out = dir.path().join("out");
    let root = workspace_root();
    let args: Vec<String> = [
        "demo",
        "--launch",
        &root.join("deploy/demo/launch.toml").display().to_string(),
        "--scene",
        scene,
        "--out",
        &out.display().to_string(),
        "--json",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let log = dir.path().join("demo");
    std::fs::create_dir_all(&log)?;
    let mut p = Proc::start("demo", &bin("layerguard"), &args, &log)?;
    let status = p.wait_exit(Duration::from_secs(240))?;
    let text = p.log_text();
    anyhow::ensure!(
        status.success(),
        "the demo ended as its scene does not expect ({status}):\n{text}"
    );
    // The JSON summary is the last thing printed: from the first line that is only "{".
    let start = text
        .find("\n{\n")
        .map(|i| i + 1)
        .or_else(|| text.starts_with("{\n").then_some(0));
    let json = start.map(|i| &text[i..]).unwrap_or_default();
    let v: Value = serde_json::from_str(json)
        .map_err(|e| anyhow::anyhow!("no JSON summary ({e}) in:\n{text}"))?;
    // Every child was stopped: nothing listens on the cell's ports any more.
    wait_until(
        Duration::from_secs(10),
        "the cell's ports to be free",
        || {
            [7447u16, 5000, 5001, 5002, 5999, 7401, 9101, 9106]
                .iter()
                .all(|p| std::net::TcpStream::connect(("127.0.0.1", *p)).is_err())
        },
    )?;
    let planner = std::fs::read_to_string(out.join("logs/planner.log")).unwrap_or_default();
    Ok((v, text, planner))
}

#[test]
fn a_bulge_pauses_the_robot_after_it_was_scanned() -> anyhow::Result<()> {
    let (v, text, planner) = demo("deploy/sim/bulge.toml")?;
    assert_eq!(v["outcome"], "paused_after_defect", "{text}");
    let truth = &v["ground_truth"][0];
    let first_cover = truth["first_covered_ns"]
        .as_u64()
        .expect("the bulge was scanned");
    let last_cover = truth["last_covered_ns"]
        .as_u64()
        .expect("the bulge was scanned");
    let paused = v["pause"]["acknowledged_ns"]
        .as_u64()
        .expect("a pause was acknowledged");
    assert!(
        paused > first_cover,
        "paused before the bulge was under the sensor: {text}"
    );
    assert!(
        paused >= last_cover,
        "paused while the bulge was still being scanned: {text}"
    );
    // Found from the points, where it is: the first region seen whole (a window's leading
    // edge may cut the bulge first; the next window sees it whole, and alerting acts on that).
    let found = &v["defects_found"][0];
    assert_eq!(found["class"], "Bulge", "{text}");
    let region = v["defects_found"]
        .as_array()
        .into_iter()
        .flatten()
        .flat_map(|r| r["regions"].as_array().into_iter().flatten())
        .find(|g| g["truncated"] == false)
        .unwrap_or(&serde_json::Value::Null);
    let (dx, dy) = (
        region["centroid"][0].as_f64().unwrap_or(f64::NAN)
            - truth["centre"][0].as_f64().unwrap_or(f64::NAN),
        region["centroid"][1].as_f64().unwrap_or(f64::NAN)
            - truth["centre"][1].as_f64().unwrap_or(f64::NAN),
    );
    assert!(
        dx.hypot(dy) < 2.0,
        "bulge located {dx:.2}, {dy:.2} mm off: {text}"
    );
    // Read back from the emulated controller: laser power output 0, laser-on output off,
    // motion stopped.
    let emu = &v["emulator"];
    assert_eq!(emu["moving"], false, "{text}");
    assert_eq!(emu["laser_on"], false, "{text}");
    assert_eq!(emu["laser_power"].as_f64(), Some(0.0), "{text}");
    // By name, from the IO table (the stock OpenLMD outputs the pause must clear), and the
    // streamed job's motion ring emptied.
    for name in [
        "GO_FL_PotenciaLaser1",
        "TdoLaserOn",
        "TdoPStartStat",
        "ring",
    ] {
        assert_eq!(emu["outputs"][name].as_f64(), Some(0.0), "{name}: {text}");
    }
    // The layer was printed by a streamed job, so the pause met the ring in use.
    assert!(
        planner.contains("job stopped by the cell"),
        "planner: {planner}"
    );
    assert!(v["profiles"].as_u64().unwrap_or(0) > 500, "{text}");
    Ok(())
}

#[test]
fn the_same_scene_without_the_bulge_ends_with_no_pause() -> anyhow::Result<()> {
    let (v, text, planner) = demo("deploy/sim/clean.toml")?;
    assert!(
        planner.contains("job sent"),
        "the planner streamed the whole layer: {planner}"
    );
    assert_eq!(v["outcome"], "completed_without_pause", "{text}");
    assert_eq!(v["expected_outcome"], "completed_without_pause", "{text}");
    assert!(v["pause"].is_null(), "{text}");
    assert!(
        v["defects_found"].as_array().is_some_and(Vec::is_empty),
        "{text}"
    );
    assert!(v["windows"].as_u64().unwrap_or(0) > 10, "{text}");
    let emu = &v["emulator"];
    assert_eq!(emu["moving"], false, "the path ended: {text}");
    Ok(())
}
