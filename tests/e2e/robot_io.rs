//! robot-io against the robot-controller emulator over real TCP on loopback, and against a
//! controller that answers garbage: state flows, a pause is executed and read back from
//! the emulator, the emulator killed and restarted mid-stream is survived without a bogus
//! pose and a pause is executed on it after, a garbage reply and a refused command are errors that are never acknowledged.

use std::io::{Read, Write};
use std::net::TcpListener;
use std::time::Duration;

use layerguard_tests::robot::{
    Bus, LASER_OUTPUTS, RobotPorts, command, outputs_read_zero, pause, robot_emulator, robot_io,
    stream_job, streamed_emulator,
};
use layerguard_tests::{
    Collected, Proc, Router, bin, emulator_io, emulator_state, http_get, metric, wait_until,
};
use layerguard_wire::msg::{CommandReply, Motion, RobotState, SafeCommand};
use layerguard_wire::{CellId, encode, now_ns};

#[test]
fn state_flows_and_a_pause_stops_the_robot_with_the_laser_outputs_off() -> anyhow::Result<()> {
    let Bus {
        dir,
        router,
        p,
        rt,
        session,
        cell,
    } = Bus::new("rio1")?;
    let _emu = robot_emulator(&p, dir.path(), &[])?;
    let states = rt.block_on(Collected::<RobotState>::on(&session, cell.robot_state()))?;
    let replies = rt.block_on(Collected::<CommandReply>::on(&session, cell.robot_reply()))?;
    let mut rio = robot_io(&p, &router, "rio1", "", dir.path())?;
    // The job starts when robot-io connects: the robot moves, the laser prints.
    wait_until(Duration::from_secs(30), "the robot to move", || {
        states.all().iter().any(|s| s.motion == Motion::Moving)
    })?;
    let e = emulator_state(p.sim_link)?;
    assert!(e.moving && e.laser_on && e.laser_power > 0.0, "{e:?}");
    let s = states.all().pop().expect("a state");
    let tcp = s.tcp.to_isometry().expect("a valid pose");
    assert!(tcp.translation.vector.iter().all(|v| v.is_finite()));
    assert!(s.header.stamp_ns <= now_ns());

    let reply = command(&rt, &session, &cell, &replies, &pause(42))?;
    assert!(reply.ok, "{reply:?}");
    // The stock OpenLMD map, in order.
    assert!(
        reply
            .detail
            .contains("85 1 0: OK; 87 14 0: OK; 87 18 0: OK; 100: OK"),
        "{reply:?}"
    );
    let e = emulator_state(p.sim_link)?;
    assert!(
        !e.moving && !e.laser_on && e.laser_power == 0.0,
        "read back from the emulator: {e:?}"
    );
    outputs_read_zero(p.sim_link, &LASER_OUTPUTS)?;
    wait_until(
        Duration::from_secs(10),
        "robot-io to report the stop",
        || {
            states
                .all()
                .last()
                .is_some_and(|s| s.motion == Motion::Stopped && !s.laser_on && s.laser_power == 0.0)
        },
    )?;
    let text = http_get(p.metrics, "/metrics")?;
    assert_eq!(
        metric(
            &text,
            "layerguard_robot_io_commands_total{command=\"pause\",result=\"ok\"}"
        ),
        Some(1.0),
        "{text}"
    );
    rt.block_on(async { session.close().await })
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    assert!(rio.terminate(Duration::from_secs(20))?.success());
    Ok(())
}

#[test]
fn the_emulator_killed_and_restarted_mid_stream_is_survived_without_a_bogus_pose()
-> anyhow::Result<()> {
    let Bus {
        dir,
        router,
        p,
        rt,
        session,
        cell,
    } = Bus::new("rio2")?;
    let mut emu = robot_emulator(&p, dir.path(), &[])?;
    let states = rt.block_on(Collected::<RobotState>::on(&session, cell.robot_state()))?;
    let replies = rt.block_on(Collected::<CommandReply>::on(&session, cell.robot_reply()))?;
    let mut rio = robot_io(&p, &router, "rio2", "", dir.path())?;
    wait_until(Duration::from_secs(30), "state samples", || {
        states.len() > 20
    })?;

    emu.kill()?;
    // robot-io notices: unhealthy, and no sample while the controller is gone.
    wait_until(
        Duration::from_secs(10),
        "robot-io to report stale state",
        || {
            http_get(p.metrics, "/health").is_err()
                && http_get(p.metrics, "/metrics")
                    .ok()
                    .and_then(|t| metric(&t, "layerguard_robot_io_state_stale"))
                    == Some(1.0)
        },
    )?;
    let during = states.len();
    let since = now_ns();
    wait_until(
        Duration::from_secs(5),
        "a second without the controller",
        || now_ns() - since > 1_000_000_000,
    )?;
    assert_eq!(
        states.len(),
        during,
        "a pose was published with no controller"
    );

    let _emu = robot_emulator(&p, dir.path(), &[])?;
    wait_until(
        Duration::from_secs(30),
        "samples again after the restart",
        || states.len() > during + 10,
    )?;
    wait_until(Duration::from_secs(10), "healthy again", || {
        http_get(p.metrics, "/health").is_ok()
    })?;
    let text = http_get(p.metrics, "/metrics")?;
    assert!(
        metric(&text, "layerguard_robot_io_logger_connections_total").unwrap_or(0.0) >= 2.0,
        "{text}"
    );
    assert!(
        metric(&text, "layerguard_robot_io_state_gap_seconds_count").unwrap_or(0.0) >= 1.0,
        "the gap is reported: {text}"
    );
    // Every pose published is a real one: finite, a unit quaternion, stamps increasing.
    let all = states.all();
    for w in all.windows(2) {
        assert!(w[1].header.stamp_ns > w[0].header.stamp_ns);
    }
    for s in &all {
        let q = s.tcp.rotation;
        assert!(
            ((q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt() - 1.0).abs() < 1e-6,
            "{s:?}"
        );
    }
    // The restarted controller prints again, and a pause from the bus is executed on it.
    wait_until(
        Duration::from_secs(30),
        "the restarted robot to print",
        || emulator_state(p.sim_link).is_ok_and(|e| e.moving && e.laser_on),
    )?;
    let reply = command(&rt, &session, &cell, &replies, &pause(9))?;
    assert!(reply.ok, "{reply:?}");
    let e = emulator_state(p.sim_link)?;
    assert!(!e.moving && !e.laser_on && e.laser_power == 0.0, "{e:?}");
    outputs_read_zero(p.sim_link, &LASER_OUTPUTS)?;
    assert!(
        rio.try_status().is_none(),
        "robot-io died: {}",
        rio.log_text()
    );
    rt.block_on(async { session.close().await })
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}

#[test]
fn a_garbage_reply_is_an_error_and_never_acknowledged() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let router = Router::start(dir.path())?;
    let p = RobotPorts::free();
    // A "controller" whose command server answers every request with garbage.
    let listener = TcpListener::bind(("127.0.0.1", p.command))?;
    std::thread::spawn(move || {
        for stream in listener.incoming().flatten() {
            std::thread::spawn(move || {
                let mut s = stream;
                let mut buf = [0u8; 256];
                while let Ok(n) = s.read(&mut buf) {
                    if n == 0 || s.write_all(b"\xff\x00zz garbage\x07").is_err() {
                        return;
                    }
                }
            });
        }
    });
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    let session = rt.block_on(layerguard_tests::client_session(&router))?;
    let cell = CellId::new("rio3")?;
    let replies = rt.block_on(Collected::<CommandReply>::on(&session, cell.robot_reply()))?;
    let mut rio = robot_io(&p, &router, "rio3", "", dir.path())?;
    let reply = command(&rt, &session, &cell, &replies, &pause(7))?;
    assert!(!reply.ok, "a garbage reply must not acknowledge: {reply:?}");
    assert!(
        reply.detail.to_lowercase().contains("malformed")
            || reply.detail.contains("garbage")
            || reply.detail.contains("\\xff"),
        "{reply:?}"
    );
    assert!(
        rio.try_status().is_none(),
        "robot-io died: {}",
        rio.log_text()
    );
    let log = rio.log_text();
    assert!(!log.contains("panicked"), "{log}");
    rt.block_on(async { session.close().await })
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}

#[test]
fn a_spoofed_stop_with_the_pause_id_does_not_stand_in_for_the_pause() -> anyhow::Result<()> {
    let Bus {
        dir,
        router,
        p,
        rt,
        session,
        cell,
    } = Bus::new("rio7")?;
    let _emu = robot_emulator(&p, dir.path(), &[])?;
    let replies = rt.block_on(Collected::<CommandReply>::on(&session, cell.robot_reply()))?;
    let _rio = robot_io(&p, &router, "rio7", "", dir.path())?;
    // A peer sends a stop with the id and requester the next pause will carry ...
    let mut stop = pause(42);
    stop.command = SafeCommand::StopMotion;
    let r = command(&rt, &session, &cell, &replies, &stop)?;
    assert!(r.ok && !r.detail.contains("85 1 0"), "{r:?}");
    // ... and the pause is still executed whole, not answered from the stop's reply.
    let reply = loop {
        let _ = rt.block_on(async { session.put(cell.robot_command(), encode(&pause(42))).await });
        std::thread::sleep(Duration::from_millis(300));
        if let Some(r) = replies
            .all()
            .into_iter()
            .find(|r| r.command_id == 42 && r.detail.contains("85 1 0"))
        {
            break r;
        }
        anyhow::ensure!(replies.len() < 200, "no pause reply: {:?}", replies.all());
    };
    assert!(reply.ok, "{reply:?}");
    let io = emulator_io(p.sim_link)?;
    assert_eq!(io.get("GO_FL_PotenciaLaser1"), Some(&0.0), "{io:?}");
    assert_eq!(io.get("TdoLaserOn"), Some(&0.0), "{io:?}");
    rt.block_on(async { session.close().await })
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}

#[test]
fn a_config_that_would_break_the_pause_refuses_the_start_with_the_reason() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    // The queued laser power (95) would wait behind the job; 87 14 1 switches the laser on;
    // a zero keep-alive stopped the command task while /health said ok; a NaN absence or an
    // empty watch list switched the fail-safe off without a word.
    for (section, why) in [
        ("[io_map]\nlaser_power_zero = [\"95 1 0\"]", "queued output"),
        (
            "[io_map]\nlaser_off = [\"87 14 1\"]",
            "can only set an output to 0",
        ),
        (
            "[controller]\nkeep_alive_ms = 0",
            "controller.keep_alive_ms",
        ),
        ("[fail_safe]\nabsent_s = nan", "fail_safe.absent_s"),
        ("[fail_safe]\nwatch = []", "fail_safe.watch"),
    ] {
        let cfg = dir.path().join("robot-io.toml");
        std::fs::write(&cfg, format!("{section}\n"))?;
        let args: Vec<String> = ["--config", &cfg.display().to_string(), "--cell", "rio6"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let mut r = Proc::start("robot-io", &bin("layerguard-robot-io"), &args, dir.path())?;
        let status = r.wait_exit(Duration::from_secs(20))?;
        let log = r.log_text();
        assert_eq!(status.code(), Some(2), "{log}");
        assert!(
            log.contains("Refusing to start") && log.contains(why),
            "{log}"
        );
    }
    Ok(())
}

#[test]
fn a_command_the_controller_refuses_is_not_acknowledged_and_the_other_steps_still_run()
-> anyhow::Result<()> {
    let Bus {
        dir,
        router,
        p,
        rt,
        session,
        cell,
    } = Bus::new("rio4")?;
    let _emu = robot_emulator(&p, dir.path(), &[])?;
    let replies = rt.block_on(Collected::<CommandReply>::on(&session, cell.robot_reply()))?;
    // A laser-off output at an index the controller's table does not have: code 87 is
    // refused ("87 0 BUFFER_OK").
    let table: Vec<String> = (0..30).map(|i| format!("\"Do{i}\"")).collect();
    let extra = format!(
        "\n[io]\ndigital_outputs = [{}]\n\n[io_map]\nlaser_off = [\"87 29 0\"]\n",
        table.join(", ")
    );
    let _rio = robot_io(&p, &router, "rio4", &extra, dir.path())?;
    let reply = command(&rt, &session, &cell, &replies, &pause(9))?;
    assert!(!reply.ok, "{reply:?}");
    assert!(
        reply.detail.contains("LaserOff"),
        "the refused step is named: {reply:?}"
    );
    let e = emulator_state(p.sim_link)?;
    assert!(
        !e.moving && e.laser_power == 0.0,
        "power zero and cancel still ran: {e:?}"
    );
    rt.block_on(async { session.close().await })
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}

/// A planner streams a 600-move layer through `layerguard job send`, keeping the 48-slot ring
/// full; the pause arrives mid-layer. With the ring full the stock server refuses the forced
/// outputs (`BUFFER_FULL`), so robot-io cancels the ring first and forces them again; the job
/// sender sees robot-io's reply on the bus and stops streaming, so nothing resumes the print.
/// Everything is read back from the emulator's IO table.
#[test]
fn a_pause_during_a_streamed_job_empties_the_ring_and_leaves_the_laser_off() -> anyhow::Result<()> {
    let Bus {
        dir,
        router,
        p,
        rt,
        session,
        cell,
    } = Bus::new("rio8")?;
    let (_emu, planner) = streamed_emulator(&p, dir.path())?;
    let replies = rt.block_on(Collected::<CommandReply>::on(&session, cell.robot_reply()))?;
    let mut rio = robot_io(&p, &router, "rio8", "", dir.path())?;

    let out = std::process::Command::new(bin("layerguard"))
        .args(["job", "raster"])
        .output()?;
    assert!(out.status.success(), "{out:?}");
    let job = String::from_utf8(out.stdout)?;
    let moves = job
        .lines()
        .filter(|l| l.starts_with("1 ") || l.starts_with("11 "))
        .count();
    assert!(moves >= 200, "{moves} moves");
    let file = dir.path().join("layer.job");
    std::fs::write(&file, &job)?;
    // The layer prints from the streamed job: beam on, ring full.
    let mut send = stream_job(&file, planner, "rio8", &router, p.sim_link, dir.path())?;
    std::thread::sleep(Duration::from_secs(2));
    let io = emulator_io(p.sim_link)?;
    assert!(io["ring"] >= 40.0, "the job keeps the ring full: {io:?}");
    assert_eq!(
        io["Do_FL_RayoLaserEnc"], 1.0,
        "the TriggL beam is on: {io:?}"
    );

    let reply = command(&rt, &session, &cell, &replies, &pause(7))?;
    assert!(reply.ok, "{reply:?}");
    let status = send.wait_exit(Duration::from_secs(20))?;
    assert_eq!(status.code(), Some(1), "job send stops at the pause");
    // And stays stopped: nothing refills the ring.
    std::thread::sleep(Duration::from_secs(1));
    outputs_read_zero(
        p.sim_link,
        &[
            "GO_FL_PotenciaLaser1",
            "TdoLaserOn",
            "TdoPStartStat",
            "Do_FL_RayoLaserEnc",
            "ring",
        ],
    )?;
    let e = emulator_state(p.sim_link)?;
    assert!(!e.moving && !e.laser_on && e.laser_power == 0.0, "{e:?}");
    let log = std::fs::read_to_string(dir.path().join("job-send.log"))?;
    assert!(log.contains("job stopped by the cell"), "{log}");
    rt.block_on(async { session.close().await })
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    assert!(rio.terminate(Duration::from_secs(20))?.success());
    Ok(())
}

/// The ring held full by a planner (48 waits of 10 s: nothing drains it): the pause's forced
/// output is refused `BUFFER_FULL`, robot-io cancels the ring and forces it again, in that
/// order, and every output is read back at 0.
#[test]
fn a_full_ring_refuses_the_forced_output_and_robot_io_cancels_it_first() -> anyhow::Result<()> {
    let Bus {
        dir,
        router,
        p,
        rt,
        session,
        cell,
    } = Bus::new("rio9")?;
    let (_emu, planner) = streamed_emulator(&p, dir.path())?;
    let replies = rt.block_on(Collected::<CommandReply>::on(&session, cell.robot_reply()))?;
    let _rio = robot_io(&p, &router, "rio9", "", dir.path())?;
    // The planner's session stays open to the end: closing it would run FullReset.
    let mut job = std::net::TcpStream::connect(("127.0.0.1", planner))?;
    job.set_read_timeout(Some(Duration::from_secs(5)))?;
    let mut ask = |text: &str| -> anyhow::Result<String> {
        job.write_all(text.as_bytes())?;
        let mut buf = [0u8; 80];
        let n = job.read(&mut buf)?;
        Ok(String::from_utf8_lossy(&buf[..n]).into_owned())
    };
    assert_eq!(ask("87 14 1 #")?, "87 1 BUFFER_OK");
    for _ in 0..48 {
        assert_eq!(ask("94 10 #")?, "94 1 BUFFER_OK");
    }
    assert_eq!(ask("94 10 #")?, "94 1 BUFFER_FULL");
    assert_eq!(emulator_io(p.sim_link)?.get("ring"), Some(&48.0));

    let reply = command(&rt, &session, &cell, &replies, &pause(11))?;
    assert!(reply.ok, "{reply:?}");
    assert!(
        reply
            .detail
            .starts_with("100: OK (the ring was full); 85 1 0: OK; 87 14 0: OK; 87 18 0: OK"),
        "{reply:?}"
    );
    outputs_read_zero(
        p.sim_link,
        &[
            "GO_FL_PotenciaLaser1",
            "TdoLaserOn",
            "TdoPStartStat",
            "ring",
        ],
    )?;
    assert_eq!(ask("0 #")?, "0 1 ", "the planner's session is still served");
    rt.block_on(async { session.close().await })
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}
