//! The capture and cleaning services as processes: the profiler records what it captures
//! and a replay of the recording publishes the same profiles with the same stamps; a
//! silent sensor turns the profiler unhealthy; an overloaded cleaning service drops whole
//! windows and counts them, and never reports a window short of its points.

use std::time::Duration;

use layerguard_tests::{
    BlockChunks, Collected, Proc, Router, bin, emulator_state, free_port, http_get, metric,
    service, wait_until, workspace_root,
};
use layerguard_wire::msg::{Profile, SegmentedWindow};
use layerguard_wire::{CellId, encode};

fn args(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| s.to_string()).collect()
}

#[test]
fn a_recorded_capture_replays_the_same_profiles_and_a_silent_sensor_is_unhealthy()
-> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let d = dir.path();
    let router = Router::start(d)?;
    let link = free_port();
    let scene = workspace_root().join("deploy/sim/bulge.toml");
    std::fs::write(
        d.join("robot.toml"),
        format!(
            "[job]\nstart = \"immediately\"\nscene = {:?}\n",
            scene.display().to_string()
        ),
    )?;
    // The robot emulator on free ports, started again on others if it exits before it is
    // ready (a port another test process took between its choice and the bind); the wait
    // fails at once, with the log, on such an exit.
    let mut attempt = 0;
    let (_robot, sim) = loop {
        let (cmd, logger, sim) = (free_port(), free_port(), free_port());
        let mut robot = Proc::start(
            "robot-emulator",
            &bin("layerguard-robot-emulator"),
            &args(&[
                "--config",
                &d.join("robot.toml").display().to_string(),
                "--command-port",
                &cmd.to_string(),
                "--logger-port",
                &logger.to_string(),
                "--sim-link-port",
                &sim.to_string(),
            ]),
            d,
        )?;
        match robot.wait_ready(Duration::from_secs(60), "the robot emulator", || {
            emulator_state(sim).is_ok()
        }) {
            Ok(()) => break (robot, sim),
            Err(e) if attempt < 2 && robot.try_status().is_some() => {
                eprintln!("{e:#}\n(started again on other ports)");
                attempt += 1;
            }
            Err(e) => return Err(e),
        }
    };
    std::fs::write(
        d.join("emu.toml"),
        format!(
            "listen = \"127.0.0.1:{link}\"\nscene = {:?}\n[robot]\naddr = \"127.0.0.1:{sim}\"\n",
            scene.display().to_string()
        ),
    )?;
    let mut emu = Proc::start(
        "profiler-emulator",
        &bin("layerguard-profiler-emulator"),
        &args(&["--config", &d.join("emu.toml").display().to_string()]),
        d,
    )?;
    emu.wait_ready(Duration::from_secs(60), "the profiler emulator", || {
        std::net::TcpStream::connect(("127.0.0.1", link)).is_ok()
    })?;

    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    let session = rt.block_on(layerguard_tests::client_session(&router))?;
    let live = rt.block_on(Collected::<Profile>::on(
        &session,
        CellId::new("cap1")?.profile(),
    ))?;
    let replayed = rt.block_on(Collected::<Profile>::on(
        &session,
        CellId::new("rep1")?.profile(),
    ))?;

    let recording = d.join("capture.lgrec");
    std::fs::write(
        d.join("capture.toml"),
        format!(
            "record = {:?}\n[sensor]\naddress = \"127.0.0.1:{link}\"\npoints = 640\nrate_hz = 200.0\nsilent_after_ms = 300\n",
            recording.display().to_string()
        ),
    )?;
    let m1 = free_port();
    let mut capture = service("profiler", &router, "cap1", &d.join("capture.toml"), m1, d)?;
    wait_until(Duration::from_secs(30), "profiles to be captured", || {
        live.len() >= 200
    })?;
    let text = http_get(m1, "/metrics")?;
    assert_eq!(
        metric(&text, "layerguard_profiler_points_per_profile"),
        Some(640.0),
        "{text}"
    );
    assert_eq!(
        metric(&text, "layerguard_profiler_rate_hz"),
        Some(200.0),
        "{text}"
    );
    wait_until(Duration::from_secs(5), "healthy", || {
        http_get(m1, "/health").is_ok()
    })?;
    // The sensor falls silent: unhealthy.
    emu.kill()?;
    wait_until(
        Duration::from_secs(10),
        "the profiler to report the silent sensor",
        || http_get(m1, "/health").is_err(),
    )?;
    assert!(
        capture.terminate(Duration::from_secs(20))?.success(),
        "{}",
        capture.log_text()
    );
    let captured = live.all();
    assert!(captured.len() >= 200);
    // Acquisition stamps come from the sensor clock, 5 ms apart at 200 profiles/s, not
    // from the bursty arrival.
    let mut steps: Vec<u64> = captured
        .windows(2)
        .map(|w| w[1].header.stamp_ns.saturating_sub(w[0].header.stamp_ns))
        .collect();
    steps.sort_unstable();
    let median = steps[steps.len() / 2];
    assert!(
        median.abs_diff(5_000_000) < 100_000,
        "median step {median} ns"
    );

    std::fs::write(
        d.join("replay.toml"),
        format!(
            "[sensor]\nsource = \"replay\"\n[replay]\nfile = {:?}\nspeed = 0.0\n",
            recording.display().to_string()
        ),
    )?;
    let m2 = free_port();
    // At speed 0 the replay may be over before its metrics could be read: just run it.
    let mut replay = Proc::start(
        "profiler-replay",
        &bin("layerguard-profiler"),
        &args(&[
            "--config",
            &d.join("replay.toml").display().to_string(),
            "--cell",
            "rep1",
            "--mode",
            "client",
            "--connect",
            &router.endpoint,
            "--metrics",
            &format!("127.0.0.1:{m2}"),
        ]),
        d,
    )?;
    let status = replay.wait_exit(Duration::from_secs(30))?;
    assert!(
        status.success(),
        "the replay ends when the recording does: {}",
        replay.log_text()
    );
    wait_until(Duration::from_secs(10), "every replayed profile", || {
        replayed.len() >= captured.len()
    })?;
    let again = replayed.all();
    assert_eq!(again.len(), captured.len());
    for (a, b) in captured.iter().zip(&again) {
        assert_eq!(
            (a.counter, a.header.stamp_ns, &a.xz),
            (b.counter, b.header.stamp_ns, &b.xz),
            "replay differs at counter {}",
            a.counter
        );
    }
    rt.block_on(async { session.close().await })
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}

#[test]
fn an_overloaded_cleaning_service_drops_whole_windows_and_counts_them() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let d = dir.path();
    let router = Router::start(d)?;
    // Windows of 50 ms and a worker queue of one: a stream of large chunks overloads it.
    std::fs::write(
        d.join("cleaning.toml"),
        "[window]\nmode = \"timer\"\nperiod_s = 0.05\n\n[queue]\nmax_pending_windows = 1\ndeadline_ms = 1\n",
    )?;
    let m = free_port();
    let _svc = service("cleaning", &router, "ovl1", &d.join("cleaning.toml"), m, d)?;
    let cell = CellId::new("ovl1")?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    let session = rt.block_on(layerguard_tests::client_session(&router))?;
    let out = rt.block_on(Collected::<SegmentedWindow>::on(
        &session,
        cell.cloud_segmented(),
    ))?;

    // A block top 10 mm above a substrate, 100 profiles x 400 points per chunk.
    let mut chunks = BlockChunks::new(100, 400);
    let key = cell.cloud_workpiece();
    let dropped = "layerguard_cleaning_windows_dropped_total{reason=\"behind\"}";
    const BURST: usize = 8;
    wait_until(
        Duration::from_secs(60),
        "windows to be dropped for being behind",
        || {
            // A burst of chunks per poll: every 50 ms window gets far more points than the
            // worker cleans in 50 ms, however fast this machine is.
            for _ in 0..BURST {
                let chunk = chunks.next_chunk();
                let _ = rt.block_on(async { session.put(&key, encode(&chunk)).await });
            }
            http_get(m, "/metrics")
                .ok()
                .and_then(|t| metric(&t, dropped))
                .is_some_and(|v| v >= 3.0)
        },
    )?;
    wait_until(Duration::from_secs(30), "a window to be published", || {
        !out.is_empty()
    })?;
    // Every window published holds whole chunks: none lost points it did not report.
    for w in out.all() {
        assert_eq!(
            w.counts.input % chunks.points_per_chunk() as u64,
            0,
            "window {} has {} points",
            w.window,
            w.counts.input
        );
        assert!(w.counts.segmented > 0 && w.counts.segmented <= w.counts.after_voxel);
    }
    let text = http_get(m, "/metrics")?;
    assert!(
        metric(&text, "layerguard_cleaning_windows_total").unwrap_or(0.0)
            >= metric(&text, dropped).unwrap_or(0.0) + out.len() as f64 - 1.0,
        "{text}"
    );
    // A 1 ms deadline no window of 40 k points meets: counted, and named in /health,
    // which still answers 200 (the windows were cleaned, late).
    let over = metric(&text, "layerguard_cleaning_windows_over_deadline_total").unwrap_or(0.0);
    assert!(over >= 1.0, "{text}");
    let health = http_get(m, "/health")?;
    assert!(health.contains("over its 1 ms deadline"), "{health}");
    rt.block_on(async { session.close().await })
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}

/// The laser line past the part's end (over empty space, out of the measuring range) sees
/// no part top for seconds while the laser is on. Cleaning, inspector and alerting, as
/// processes: every such window is still reported (`surface_points` 0), so alerting takes
/// the pipeline for alive and does not pause; once the laser has been on for `max_blind_s`
/// with nothing in view it warns once (`NoSurface`); a part top in view again is judged as
/// usual. (A 140 mm-wide part printed to the edge of its substrate paused the whole
/// simulated cell with the fail-safe before: the windows past the edge were cleaning
/// failures, no report came for 5 s, and alerting took the silence for a dead pipeline.)
#[test]
fn windows_with_nothing_in_view_are_reported_and_warned_of_but_never_pause() -> anyhow::Result<()> {
    use layerguard_wire::msg::{
        Alert, AlertKind, CloudChunk, DefectReport, Header, Motion, Pose, ProfileSpan,
        RobotCommand, RobotState,
    };
    let dir = tempfile::tempdir()?;
    let d = dir.path();
    let router = Router::start(d)?;
    let cell_id = "blind1";
    std::fs::write(
        d.join("cleaning.toml"),
        "[window]\nmode = \"timer\"\nperiod_s = 0.25\n",
    )?;
    std::fs::write(d.join("inspector.toml"), "")?;
    std::fs::write(
        d.join("alerting.toml"),
        "[rules.watch]\nservices = [\"cleaning\", \"inspector\"]\nstartup_grace_s = 0.0\n\
         max_report_silence_s = 1.0\nmax_blind_s = 2.0\n",
    )?;
    let (mc, mi, ma) = (free_port(), free_port(), free_port());
    let _cleaning = service(
        "cleaning",
        &router,
        cell_id,
        &d.join("cleaning.toml"),
        mc,
        d,
    )?;
    let _inspector = service(
        "inspector",
        &router,
        cell_id,
        &d.join("inspector.toml"),
        mi,
        d,
    )?;
    let _alerting = service(
        "alerting",
        &router,
        cell_id,
        &d.join("alerting.toml"),
        ma,
        d,
    )?;
    let cell = CellId::new(cell_id)?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    let session = rt.block_on(layerguard_tests::client_session(&router))?;
    let reports = rt.block_on(Collected::<DefectReport>::on(
        &session,
        cell.defect_report(),
    ))?;
    let alerts = rt.block_on(Collected::<Alert>::on(&session, cell.alerts()))?;
    let commands = rt.block_on(Collected::<RobotCommand>::on(
        &session,
        cell.robot_command(),
    ))?;

    // Printing (the state robot-io would publish) while the line sees nothing: chunks of
    // 20 profiles with no valid point, every 10 ms, for 4 s.
    let put = |key: String, bytes: Vec<u8>| rt.block_on(async { session.put(&key, bytes).await });
    let state = |seq: u64| RobotState {
        header: Header {
            stamp_ns: layerguard_wire::now_ns(),
            seq,
        },
        joints: [0.0; 6],
        positioner: None,
        tcp: Pose::from(&layerguard_wire::nalgebra::Isometry3::identity()),
        motion: Motion::Moving,
        laser_on: true,
        laser_power: 0.8,
    };
    let start = std::time::Instant::now();
    let mut seq = 0;
    while start.elapsed() < Duration::from_secs(4) {
        let t = layerguard_wire::now_ns();
        let chunk = CloudChunk {
            header: Header { stamp_ns: t, seq },
            profiles: (0..20)
                .map(|p| ProfileSpan {
                    offset: 0,
                    stamp_ns: t,
                    odometer_mm: (seq * 20 + p) as f64 * 0.0125,
                })
                .collect(),
            max_pose_gap_ns: 0,
            points: Vec::new(),
        };
        put(cell.cloud_workpiece(), encode(&chunk)).map_err(|e| anyhow::anyhow!("{e}"))?;
        put(cell.robot_state(), encode(&state(seq))).map_err(|e| anyhow::anyhow!("{e}"))?;
        seq += 1;
        std::thread::sleep(Duration::from_millis(10));
    }
    let blind = reports.all();
    assert!(
        blind.len() >= 8,
        "{} reports in 4 s of 0.25 s windows",
        blind.len()
    );
    assert!(
        blind
            .iter()
            .all(|r| r.surface_points == 0 && r.regions.is_empty())
    );
    let warned: Vec<Alert> = alerts
        .all()
        .into_iter()
        .filter(|a| matches!(a.kind, AlertKind::NoSurface { .. }))
        .collect();
    assert_eq!(warned.len(), 1, "{:?}", alerts.all());
    assert!(
        !alerts
            .all()
            .iter()
            .any(|a| matches!(a.kind, AlertKind::PipelineDown { .. })),
        "{:?}",
        alerts.all()
    );
    assert!(
        commands.is_empty(),
        "a pause was sent: {:?}",
        commands.all()
    );
    let text = http_get(mc, "/metrics")?;
    assert!(
        metric(&text, "layerguard_cleaning_windows_without_surface_total").unwrap_or(0.0) >= 8.0
    );
    assert_eq!(
        metric(
            &text,
            "layerguard_cleaning_windows_dropped_total{reason=\"failed\"}"
        ),
        Some(0.0),
        "{text}"
    );

    // The part top in view again: judged as usual.
    let mut block = BlockChunks::new(20, 400);
    wait_until(
        Duration::from_secs(30),
        "a window with a part top judged",
        || {
            let _ = put(cell.cloud_workpiece(), encode(&block.next_chunk()));
            reports.all().iter().any(|r| r.surface_points > 0)
        },
    )?;
    rt.block_on(async { session.close().await })
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}
