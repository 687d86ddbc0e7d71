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
use layerguard_wire::{Cell, encode};

fn args(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| s.to_string()).collect()
}

#[test]
fn a_recorded_capture_replays_the_same_profiles_and_a_silent_sensor_is_unhealthy()
-> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let d = dir.path();
    let router = Router::start(d)?;
    let (cmd, logger, sim, link) = (free_port(), free_port(), free_port(), free_port());
    let scene = workspace_root().join("deploy/sim/bulge.toml");
    std::fs::write(
        d.join("robot.toml"),
        format!(
            "[job]\nstart = \"immediately\"\nscene = {:?}\n",
            scene.display().to_string()
        ),
    )?;
    let _robot = Proc::start(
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
    wait_until(Duration::from_secs(20), "the robot emulator", || {
        emulator_state(sim).is_ok()
    })?;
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
    wait_until(Duration::from_secs(20), "the profiler emulator", || {
        std::net::TcpStream::connect(("127.0.0.1", link)).is_ok()
    })?;

    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    let session = rt.block_on(layerguard_tests::client_session(&router))?;
    let live = rt.block_on(Collected::<Profile>::on(
        &session,
        Cell::new("cap1")?.profile(),
    ))?;
    let replayed = rt.block_on(Collected::<Profile>::on(
        &session,
        Cell::new("rep1")?.profile(),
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
    let cell = Cell::new("ovl1")?;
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
