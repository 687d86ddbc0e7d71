//! The whole simulated cell, run by the real `layerguard demo` (every emulator and service
//! its own process, Zenoh on loopback): a bulge pauses the robot after it was scanned, also
//! with the cleaning stage slowed to half speed, and the same scene without the bulge is
//! printed to the end with no pause. The bulge run's recording is read by outside readers and
//! replayed to the same reports.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use layerguard_recording::Playback;
use layerguard_tests::{
    Collected, Proc, Router, bin, client_session, free_port, recording_check, replay, service,
    wait_until, workspace_root,
};
use layerguard_wire::msg::{DefectClass, DefectReport};
use layerguard_wire::{CellId, decode};
use serde_json::Value;

/// The demo's JSON summary, its output, and the planner's log; the demo exited 0.
fn demo(scene: &str) -> anyhow::Result<(Value, String, String)> {
    let dir = tempfile::tempdir()?;
    demo_slowed(scene, None, dir.path()).map(|(v, text, planner, _)| (v, text, planner))
}

/// The pid of the running process whose program is `layerguard-<name>`, if any.
fn pid_of(name: &str) -> Option<i32> {
    let program = format!("layerguard-{name}");
    std::fs::read_dir("/proc").ok()?.flatten().find_map(|e| {
        let pid: i32 = e.file_name().to_str()?.parse().ok()?;
        let cmdline = std::fs::read(e.path().join("cmdline")).ok()?;
        let argv0 = cmdline.split(|b| *b == 0).next()?;
        std::path::Path::new(std::str::from_utf8(argv0).ok()?)
            .file_name()
            .is_some_and(|f| f == program.as_str())
            .then_some(pid)
    })
}

/// Halves the speed of service `name` of the running demo until `done`: stopped (SIGSTOP)
/// and continued (SIGCONT) every 25 ms. Returns the stop-and-go cycles done.
fn slow_down(name: String, done: Arc<AtomicBool>) -> Arc<AtomicU64> {
    let cycles = Arc::new(AtomicU64::new(0));
    let count = cycles.clone();
    std::thread::spawn(move || {
        use rustix::process::{Pid, Signal, kill_process};
        let mut pid = None;
        while !done.load(Ordering::Relaxed) {
            let Some(p) = pid.or_else(|| pid_of(&name).and_then(Pid::from_raw)) else {
                std::thread::sleep(Duration::from_millis(10));
                continue;
            };
            if kill_process(p, Signal::STOP).is_err() {
                pid = None;
                continue;
            }
            pid = Some(p);
            std::thread::sleep(Duration::from_millis(25));
            let _ = kill_process(p, Signal::CONT);
            count.fetch_add(1, Ordering::Relaxed);
            std::thread::sleep(Duration::from_millis(25));
        }
    });
    cycles
}

/// [`demo`], with service `slow` (if given) run at half speed; also returns the slow-down's
/// stop-and-go cycles.
fn demo_slowed(
    scene: &str,
    slow: Option<&str>,
    dir: &Path,
) -> anyhow::Result<(Value, String, String, u64)> {
    let out = dir.join("out");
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
    let log = dir.join("demo");
    std::fs::create_dir_all(&log)?;
    let mut p = Proc::start("demo", &bin("layerguard"), &args, &log)?;
    let done = Arc::new(AtomicBool::new(false));
    let cycles = slow.map(|name| slow_down(name.to_owned(), done.clone()));
    let status = p.wait_exit(Duration::from_secs(240));
    done.store(true, Ordering::Relaxed);
    let status = status?;
    let cycles = cycles.map_or(0, |c| c.load(Ordering::Relaxed));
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
                // The emulated sensor's GVCP port too.
                && std::net::UdpSocket::bind(("127.0.0.1", 3956)).is_ok()
        },
    )?;
    let planner = std::fs::read_to_string(out.join("logs/planner.log")).unwrap_or_default();
    Ok((v, text, planner, cycles))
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

/// The demo's recording (`<dir>/out/recording.mcap`): the Python `mcap` package reads it, its
/// ROS 2 channels decode by `mcap-ros2-support` and again by `rosbags`' own Humble types
/// (recording_check.py), and replayed through fresh cleaning and inspector services it gives
/// the same defect reports, window for window (on the windows both have: a service that falls
/// behind drops a window, counted).
fn the_recording_reads_in_outside_tools_and_replays_to_the_same_reports(
    dir: &Path,
) -> anyhow::Result<()> {
    let root = workspace_root();
    let file = dir.join("out/recording.mcap");
    let seen = recording_check(&file, false)?;
    eprintln!("recording_check.py: {seen}");
    let n = |k: &str| seen[k].as_u64().unwrap_or(0);
    let recorded = recorded_reports(&file)?;
    assert!(n("segmented_clouds") >= 10, "{seen}");
    assert_eq!(n("reports") as usize, recorded.len(), "{seen}");
    assert!(n("markers") >= 2 && n("poses") >= 10, "{seen}");
    let classes = seen["classes"].as_array().cloned().unwrap_or_default();
    assert!(classes.iter().any(|c| c == "Bulge"), "{seen}");

    // Replayed through fresh services on a bus of their own: the same windows, the same
    // verdicts.
    let router = Router::start(dir)?;
    let cfg = dir.join("inspector.toml");
    std::fs::write(
        &cfg,
        std::fs::read_to_string(root.join("deploy/config/inspector.toml"))?.replace(
            "\"deploy/models/",
            &format!("\"{}/deploy/models/", root.display()),
        ),
    )?;
    let _cleaning = service(
        "cleaning",
        &router,
        "demo",
        &root.join("deploy/config/cleaning.toml"),
        free_port(),
        dir,
    )?;
    let _inspector = service("inspector", &router, "demo", &cfg, free_port(), dir)?;
    let rt = tokio::runtime::Runtime::new()?;
    let session = rt.block_on(client_session(&router))?;
    let cell = CellId::new("demo")?;
    let reports = rt.block_on(Collected::<DefectReport>::on(
        &session,
        cell.defect_report(),
    ))?;
    let text = replay(
        &file,
        &router,
        &["--only", "cloud/workpiece", "--wait-subscribers", "10"],
        dir,
    )?;
    eprintln!("{text}");
    // The replay's services and the live ones may each drop a window when they fall behind
    // (the cleaning and inspector workers drop the oldest waiting window, counted): wait for
    // the replay's last window, then judge the windows both have.
    let last = recorded.keys().next_back().copied().unwrap_or(0);
    wait_until(Duration::from_secs(60), "the replay's last window", || {
        reports.all().iter().any(|r| r.window >= last)
    })?;
    let replayed: BTreeMap<u64, (DefectClass, usize)> = reports
        .all()
        .into_iter()
        .map(|r| (r.window, (r.class, r.regions.len())))
        .collect();
    let both: Vec<u64> = recorded
        .keys()
        .filter(|w| replayed.contains_key(w))
        .copied()
        .collect();
    for w in &both {
        assert_eq!(
            replayed[w], recorded[w],
            "window {w}: replayed (left), recorded (right)"
        );
    }
    assert!(
        both.len() * 5 >= recorded.len() * 4,
        "only {} of {} recorded windows replayed: {replayed:?} / {recorded:?}",
        both.len(),
        recorded.len()
    );
    assert!(
        both.iter().any(|w| recorded[w].0 == DefectClass::Bulge),
        "no bulge window in both: {replayed:?} / {recorded:?}"
    );
    eprintln!(
        "replay: {} windows, recording: {}, {} in both, each the same",
        replayed.len(),
        recorded.len(),
        both.len()
    );
    rt.block_on(async { session.close().await })
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}

#[test]
fn a_bulge_pauses_the_robot_after_it_was_scanned() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let (v, text, planner, _) = demo_slowed("deploy/sim/bulge.toml", None, dir.path())?;
    the_recording_reads_in_outside_tools_and_replays_to_the_same_reports(dir.path())?;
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
    // The pause's budget, stage by stage, from the messages' arrivals on the bus: every
    // stage after the window's close takes time, and they add up to the whole.
    let b = &v["stages"];
    let part = |k: &str| b[k].as_f64().unwrap_or(f64::NAN);
    for k in [
        "to_segmented_ms",
        "inspection_ms",
        "alert_decision_ms",
        "controller_ms",
    ] {
        assert!(part(k) >= 0.0, "{k}: {text}");
    }
    let sum = part("window_wait_ms")
        + part("to_segmented_ms")
        + part("inspection_ms")
        + part("alert_decision_ms")
        + part("controller_ms");
    assert!(
        (sum - part("end_to_end_ms")).abs() < 0.01 && part("end_to_end_ms") > 0.0,
        "{text}"
    );
    assert!(
        part("clean_ms") > 0.0 && part("clean_ms") <= part("to_segmented_ms"),
        "{text}"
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
fn a_bulge_still_pauses_the_robot_with_the_cleaning_stage_at_half_speed() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let (v, text, _, cycles) = demo_slowed("deploy/sim/bulge.toml", Some("cleaning"), dir.path())?;
    // Cleaning at half speed from its start to the pause: 20 stop-and-go cycles a second.
    assert!(cycles > 100, "cleaning was slowed {cycles} times");
    assert_eq!(v["outcome"], "paused_after_defect", "{text}");
    assert_eq!(v["defects_found"][0]["class"], "Bulge", "{text}");
    let emu = &v["emulator"];
    assert_eq!(emu["moving"], false, "{text}");
    assert_eq!(emu["laser_on"], false, "{text}");
    assert_eq!(emu["laser_power"].as_f64(), Some(0.0), "{text}");
    eprintln!(
        "half-speed cleaning: pause acknowledged {} ms after the bulge's last scan",
        v["pause"]["latency_from_last_cover_ms"]
    );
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
