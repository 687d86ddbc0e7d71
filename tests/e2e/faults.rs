//! Faults survived, with the real binaries: the robot is paused when it must be (read back
//! from the emulator's outputs, off the bus), and the cell recovers with nothing restarted by
//! hand.
//!
//! - The router killed mid-print: robot-io sees the analysis side's tokens go and pauses the
//!   robot itself within its `absent_s`; the router restarted on the same endpoint, robot-io
//!   reconnects, its state flows and a pause from the bus is executed again.
//! - Each of the six services killed with SIGKILL mid-print, in turn, with a fresh print
//!   each time: the robot is paused. cleaning, inspector or alerting gone, robot-io's own
//!   fail-safe pauses within `absent_s`; the profiler or pose fusion gone, alerting's watch
//!   pauses through robot-io; robot-io gone, nothing reaches the controller until its
//!   supervisor starts it again, and the pause alerting keeps sending is executed then.
//!   Each service started again (what systemd's `Restart=on-failure` and compose's
//!   `restart: unless-stopped` do) holds its token again.
//! - The logger link blackholed (a proxy that keeps the connection open and forwards
//!   nothing, as a dead switch port does): robot-io turns unhealthy within
//!   `stale_after_ms`, gives the half-open link up after `logger_silence_ms` and keeps
//!   trying; a pause sent meanwhile is executed (the command link is apart); with the link
//!   back, the state flows and robot-io is healthy again.
//! - The archive disk full (a 192 KiB tmpfs; the test mounts it, as root): cleaning goes on
//!   publishing every window, counts each one it could not archive, names the failure in
//!   `/health`, and leaves no partial file: every file in the archive is a whole PCD.

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use layerguard_tests::robot::{
    Bus, LASER_OUTPUTS, RobotPorts, command, outputs_read_zero, pause, robot_emulator, robot_io,
};
use layerguard_tests::{
    BlockChunks, Collected, Router, client_session, emulator_state, free_port, http_get, metric,
    service, wait_until,
};
use layerguard_wire::encode;
use layerguard_wire::msg::{CommandReply, RobotState, SegmentedWindow};

/// robot-io for `cell` whose fail-safe watches `watch`, with a grace and an absence of 1 s.
fn robot_io_watching(
    p: &RobotPorts,
    router: &Router,
    cell: &str,
    dir: &std::path::Path,
    watch: &[&str],
) -> anyhow::Result<layerguard_tests::Proc> {
    let cfg = dir.join("robot-io.toml");
    std::fs::write(
        &cfg,
        format!(
            "[controller]\ncommand_port = {}\nlogger_port = {}\nbackoff_max_ms = 500\n\n\
             [fail_safe]\nenabled = true\nwatch = {watch:?}\ngrace_s = 1.0\nabsent_s = 1.0\n",
            p.command, p.logger
        ),
    )?;
    service("robot-io", router, cell, &cfg, p.metrics, dir)
}

/// Waits for a pause to reach the emulator: stopped, laser off, at zero power, the laser
/// outputs at 0. Returns how long it took.
fn wait_for_the_pause(p: &RobotPorts, since: Instant) -> anyhow::Result<Duration> {
    wait_until(
        Duration::from_secs(10),
        "the pause to reach the emulator",
        || emulator_state(p.sim_link).is_ok_and(|e| !e.moving && !e.laser_on),
    )?;
    let took = since.elapsed();
    let e = emulator_state(p.sim_link)?;
    assert_eq!(e.laser_power, 0.0, "{e:?}");
    outputs_read_zero(p.sim_link, &LASER_OUTPUTS)?;
    Ok(took)
}

/// robot-io's own fail-safe pauses so far.
fn fail_safe_pauses(p: &RobotPorts) -> anyhow::Result<f64> {
    let text = http_get(p.metrics, "/metrics")?;
    Ok(metric(&text, "layerguard_robot_io_failsafe_pauses_total").unwrap_or(0.0))
}

/// Waits for robot-io's own pause to reach the emulator ([`wait_for_the_pause`]) and checks
/// that robot-io counted it.
fn wait_for_the_fail_safe_pause(p: &RobotPorts, since: Instant) -> anyhow::Result<Duration> {
    let took = wait_for_the_pause(p, since)?;
    // absent_s 1 s, then the pause's four steps over loopback.
    assert!(took < Duration::from_secs(5), "paused after {took:?}");
    assert!(fail_safe_pauses(p)? >= 1.0);
    eprintln!(
        "fail-safe pause at the emulator {:.0} ms after the fault",
        took.as_secs_f64() * 1e3
    );
    Ok(took)
}

/// Waits for the robot to print, then 2.5 s more (past robot-io's 1 s grace): it must still
/// print, every watched service being up.
fn printing_past_the_grace(p: &RobotPorts) -> anyhow::Result<()> {
    wait_until(Duration::from_secs(30), "the robot to print", || {
        emulator_state(p.sim_link).is_ok_and(|e| e.moving && e.laser_on)
    })?;
    std::thread::sleep(Duration::from_millis(2500));
    let e = emulator_state(p.sim_link)?;
    anyhow::ensure!(
        e.moving && e.laser_on,
        "no pause while every service is up: {e:?}"
    );
    Ok(())
}

/// robot-io's fail-safe watches these (deploy/config/robot-io.toml); alerting watches the
/// rest and robot-io.
const ROBOT_IO_WATCHES: [&str; 3] = ["cleaning", "inspector", "alerting"];

#[test]
fn every_service_killed_mid_print_pauses_the_robot_and_comes_back_on_its_restart()
-> anyhow::Result<()> {
    let Bus {
        dir,
        router,
        p,
        rt,
        session,
        cell,
    } = Bus::new("fault2")?;
    let d = dir.path();
    // alerting watches the other five (its deploy config), from its start and on the
    // tokens alone (this cell carries no scan: the report watch is off).
    std::fs::write(
        d.join("alerting.toml"),
        "[rules.watch]\nservices = [\"robot-io\", \"profiler\", \"pose-fusion\", \"cleaning\", \"inspector\"]\n\
         startup_grace_s = 0.0\nmax_report_silence_s = 0.0\nmax_blind_s = 0.0\n",
    )?;
    // The profiler's sensor is away (it keeps reconnecting): its token is what is watched.
    std::fs::write(
        d.join("profiler.toml"),
        format!("[sensor]\naddress = \"127.0.0.1:{}\"\n", free_port()),
    )?;
    for name in ["pose-fusion", "cleaning", "inspector"] {
        std::fs::write(d.join(format!("{name}.toml")), "")?;
    }
    let start = |name: &'static str, port: u16| {
        if name == "robot-io" {
            robot_io_watching(&p, &router, "fault2", d, &ROBOT_IO_WATCHES)
        } else {
            service(
                name,
                &router,
                "fault2",
                &d.join(format!("{name}.toml")),
                port,
                d,
            )
        }
    };
    // Each service with its metrics port.
    let mut running: Vec<(&str, layerguard_tests::Proc, u16)> = Vec::new();
    for name in [
        "profiler",
        "pose-fusion",
        "cleaning",
        "inspector",
        "alerting",
    ] {
        let port = free_port();
        running.push((name, start(name, port)?, port));
    }
    running.push(("robot-io", start("robot-io", p.metrics)?, p.metrics));

    for victim in [
        "profiler",
        "pose-fusion",
        "cleaning",
        "inspector",
        "alerting",
        "robot-io",
    ] {
        let mut emu = robot_emulator(&p, d, &[])?;
        printing_past_the_grace(&p)?;
        let before = fail_safe_pauses(&p)?;
        let Some(slot) = running.iter_mut().find(|(n, ..)| *n == victim) else {
            anyhow::bail!("{victim} is not running");
        };
        let killed = Instant::now();
        slot.1.kill()?;
        let took = if victim == "robot-io" {
            // Nothing can reach the controller until robot-io is back, started again by its
            // supervisor a second later (systemd's RestartSec is 2 s). alerting saw its
            // token go (no pose, nothing fused: what is printed meanwhile goes uninspected)
            // and keeps sending its pause, which the new robot-io executes.
            std::thread::sleep(Duration::from_secs(1));
            slot.1 = start(victim, slot.2)?;
            wait_for_the_pause(&p, killed).inspect_err(|_| {
                for (name, proc, _) in &running {
                    eprintln!("--- {name}:\n{}", proc.log_text());
                }
            })?
        } else {
            let took = wait_for_the_pause(&p, killed)?;
            // Who paused: alerting's watch (through robot-io) for all but itself, at once;
            // robot-io's own fail-safe, after absent_s, for alerting (and it would for
            // cleaning and inspector, but alerting's pause is there first).
            let own = fail_safe_pauses(&p)? - before;
            match victim {
                "alerting" => assert_eq!(own, 1.0, "robot-io's own pause"),
                "profiler" | "pose-fusion" => assert_eq!(own, 0.0, "alerting's pause"),
                _ => {}
            }
            slot.1 = start(victim, slot.2)?;
            took
        };
        assert!(
            took < Duration::from_secs(8),
            "{victim}: paused after {took:?}"
        );
        eprintln!(
            "{victim} SIGKILLed: the pause at the emulator after {:.0} ms",
            took.as_secs_f64() * 1e3
        );
        wait_until(Duration::from_secs(20), "the service's token again", || {
            rt.block_on(async {
                let replies = session.liveliness().get(cell.health(victim)).await.ok()?;
                replies.recv_async().await.ok()
            })
            .is_some()
        })?;
        emu.kill()?;
    }
    rt.block_on(async { session.close().await })
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    for (name, mut proc, _) in running {
        assert!(
            proc.terminate(Duration::from_secs(20))?.success(),
            "{name} ends cleanly: {}",
            proc.log_text()
        );
    }
    Ok(())
}

#[test]
fn the_router_killed_mid_print_pauses_the_robot_and_the_cell_recovers_when_it_returns()
-> anyhow::Result<()> {
    let Bus {
        dir,
        mut router,
        p,
        rt,
        session,
        cell,
    } = Bus::new("fault1")?;
    let _emu = robot_emulator(&p, dir.path(), &[])?;
    // This test stands for the analysis side: it holds alerting's token.
    let token = rt
        .block_on(async {
            session
                .liveliness()
                .declare_token(cell.health("alerting"))
                .await
        })
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut rio = robot_io_watching(&p, &router, "fault1", dir.path(), &["alerting"])?;
    printing_past_the_grace(&p)?;

    let killed = Instant::now();
    router.proc.kill()?;
    wait_for_the_fail_safe_pause(&p, killed)?;

    // The router back on its endpoint: robot-io reconnects by itself.
    drop(token);
    router.restart(dir.path())?;
    let session = rt.block_on(client_session(&router))?;
    let states = rt.block_on(Collected::<RobotState>::on(&session, cell.robot_state()))?;
    let replies = rt.block_on(Collected::<CommandReply>::on(&session, cell.robot_reply()))?;
    wait_until(
        Duration::from_secs(30),
        "robot-io's state on the bus again",
        || !states.all().is_empty(),
    )?;
    let reply = command(&rt, &session, &cell, &replies, &pause(7))?;
    assert!(
        reply.ok,
        "a pause from the bus is executed again: {reply:?}"
    );
    http_get(p.metrics, "/health").map_err(|e| anyhow::anyhow!("robot-io unhealthy: {e}"))?;
    rt.block_on(async { session.close().await })
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    assert!(rio.terminate(Duration::from_secs(20))?.success());
    Ok(())
}

/// A TCP proxy on loopback to `upstream` that can be switched to a blackhole: connections
/// stay open (and new ones are accepted) but nothing is forwarded either way, what a link
/// whose packets are dropped looks like to both ends.
struct Blackhole {
    port: u16,
    dropping: Arc<AtomicBool>,
}

impl Blackhole {
    fn start(upstream: u16) -> anyhow::Result<Self> {
        let listener = TcpListener::bind(("127.0.0.1", 0))?;
        let port = listener.local_addr()?.port();
        let dropping = Arc::new(AtomicBool::new(false));
        let flag = dropping.clone();
        std::thread::spawn(move || {
            for client in listener.incoming().flatten() {
                let Ok(server) = TcpStream::connect(("127.0.0.1", upstream)) else {
                    continue;
                };
                for (from, to) in [(&client, &server), (&server, &client)] {
                    let (Ok(mut from), Ok(mut to)) = (from.try_clone(), to.try_clone()) else {
                        continue;
                    };
                    let flag = flag.clone();
                    std::thread::spawn(move || {
                        let mut buf = [0u8; 4096];
                        while let Ok(n @ 1..) = from.read(&mut buf) {
                            if !flag.load(Ordering::Relaxed) && to.write_all(&buf[..n]).is_err() {
                                break;
                            }
                        }
                    });
                }
            }
        });
        Ok(Self { port, dropping })
    }

    fn set_dropping(&self, on: bool) {
        self.dropping.store(on, Ordering::Relaxed);
    }
}

#[test]
fn a_blackholed_logger_link_is_seen_given_up_and_found_again_and_a_pause_still_runs()
-> anyhow::Result<()> {
    let Bus {
        dir,
        router,
        p,
        rt,
        session,
        cell,
    } = Bus::new("fault3")?;
    let _emu = robot_emulator(&p, dir.path(), &[])?;
    let link = Blackhole::start(p.logger)?;
    // robot-io reads the logger through the proxy.
    let through = RobotPorts {
        logger: link.port,
        ..p
    };
    let states = rt.block_on(Collected::<RobotState>::on(&session, cell.robot_state()))?;
    let replies = rt.block_on(Collected::<CommandReply>::on(&session, cell.robot_reply()))?;
    let mut rio = robot_io(&through, &router, "fault3", "", dir.path())?;
    wait_until(Duration::from_secs(30), "state on the bus", || {
        states.all().len() > 20
    })?;
    let connections = |text: &str| metric(text, "layerguard_robot_io_logger_connections_total");
    let before = connections(&http_get(p.metrics, "/metrics")?).unwrap_or(0.0);

    link.set_dropping(true);
    wait_until(Duration::from_secs(5), "robot-io to turn unhealthy", || {
        http_get(p.metrics, "/health").is_err()
    })?;
    let text = http_get(p.metrics, "/metrics")?;
    assert_eq!(
        metric(&text, "layerguard_robot_io_state_stale"),
        Some(1.0),
        "{text}"
    );
    // The command link is apart: a pause runs while the logger is dark.
    let reply = command(&rt, &session, &cell, &replies, &pause(11))?;
    assert!(reply.ok, "{reply:?}");
    let e = emulator_state(p.sim_link)?;
    assert!(!e.moving && !e.laser_on && e.laser_power == 0.0, "{e:?}");
    outputs_read_zero(p.sim_link, &LASER_OUTPUTS)?;
    // The half-open link is given up after logger_silence_ms (1 s) and tried again.
    wait_until(Duration::from_secs(10), "a new logger connection", || {
        http_get(p.metrics, "/metrics").is_ok_and(|t| connections(&t).is_some_and(|n| n > before))
    })?;

    link.set_dropping(false);
    let seen = states.all().len();
    wait_until(Duration::from_secs(15), "state on the bus again", || {
        states.all().len() > seen + 20
    })?;
    wait_until(Duration::from_secs(5), "robot-io healthy again", || {
        http_get(p.metrics, "/health").is_ok()
    })?;
    rt.block_on(async { session.close().await })
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    assert!(rio.terminate(Duration::from_secs(20))?.success());
    Ok(())
}

/// A tmpfs of `size` mounted on `dir` until dropped.
struct SmallDisk {
    dir: std::path::PathBuf,
}

impl SmallDisk {
    fn mount(dir: &std::path::Path, size: &str) -> anyhow::Result<Self> {
        std::fs::create_dir_all(dir)?;
        let out = std::process::Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(dir)
            .output()?;
        anyhow::ensure!(
            out.status.success(),
            "mounting a tmpfs needs root: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        Ok(Self {
            dir: dir.to_path_buf(),
        })
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount").arg(&self.dir).status();
    }
}

/// Whether `path` is a whole binary PCD of x y z floats: its size is its header plus
/// 12 bytes a point.
fn whole_binary_pcd(path: &std::path::Path) -> anyhow::Result<bool> {
    let bytes = std::fs::read(path)?;
    let text = String::from_utf8_lossy(&bytes);
    let Some(end) = text.find("DATA binary\n") else {
        return Ok(false);
    };
    let points: usize = text
        .lines()
        .find_map(|l| l.strip_prefix("POINTS "))
        .and_then(|n| n.trim().parse().ok())
        .unwrap_or(usize::MAX);
    Ok(bytes.len() == end + "DATA binary\n".len() + 12 * points)
}

#[test]
fn a_full_archive_disk_loses_no_window_counts_each_unarchived_one_and_leaves_no_partial_file()
-> anyhow::Result<()> {
    let Bus {
        dir,
        router,
        rt,
        session,
        cell,
        ..
    } = Bus::new("disk1")?;
    let d = dir.path();
    let disk = SmallDisk::mount(&d.join("archive"), "192k")?;
    std::fs::write(
        d.join("cleaning.toml"),
        format!(
            "[window]\nmode = \"timer\"\nperiod_s = 0.2\n\n[archive]\ndir = \"{}\"\nencoding = \"binary\"\n",
            disk.dir.display()
        ),
    )?;
    let m = free_port();
    let _svc = service("cleaning", &router, "disk1", &d.join("cleaning.toml"), m, d)?;
    let out = rt.block_on(Collected::<SegmentedWindow>::on(
        &session,
        cell.cloud_segmented(),
    ))?;
    // A block top 10 mm above a substrate, 10 profiles x 200 points a chunk, one chunk every
    // 40 ms: about 40 kB a window archived, so the disk fills after a few.
    let mut chunks = BlockChunks::new(10, 200);
    let key = cell.cloud_workpiece();
    let failures = |t: &str| metric(t, "layerguard_cleaning_archive_failures_total");
    wait_until(
        Duration::from_secs(60),
        "windows cleaned on a full archive disk",
        || {
            let chunk = chunks.next_chunk();
            let _ = rt.block_on(async { session.put(&key, encode(&chunk)).await });
            std::thread::sleep(Duration::from_millis(40));
            http_get(m, "/metrics")
                .ok()
                .and_then(|t| failures(&t))
                .is_some_and(|n| n >= 3.0)
        },
    )?;
    let text = http_get(m, "/metrics")?;
    let failed = failures(&text).unwrap_or(0.0);
    let windows = out.all();
    let archived = windows.iter().filter(|w| w.archive.is_some()).count();
    assert!(
        archived >= 1,
        "some windows were archived before the disk filled"
    );
    // Every window cleaned went on, archived or not: the unarchived ones are the failures.
    wait_until(
        Duration::from_secs(10),
        "the last windows published",
        || {
            http_get(m, "/metrics").is_ok_and(|t| {
                metric(&t, "layerguard_cleaning_windows_cleaned_total")
                    .is_some_and(|n| n as usize == out.len())
            })
        },
    )?;
    let windows = out.all();
    let unarchived = windows.iter().filter(|w| w.archive.is_none()).count();
    let failed_now = failures(&http_get(m, "/metrics")?).unwrap_or(0.0);
    assert!(
        failed_now >= failed && unarchived as f64 == failed_now,
        "{unarchived} unarchived windows, {failed_now} failures counted"
    );
    assert!(windows.iter().all(|w| w.counts.segmented > 0));
    assert_eq!(
        metric(
            &text,
            "layerguard_cleaning_windows_dropped_total{reason=\"failed\"}"
        ),
        Some(0.0),
        "{text}"
    );
    let health = http_get(m, "/health")?;
    assert!(health.contains("was not archived"), "{health}");
    // Only whole files: no partial write left behind, every PCD complete.
    let mut files = 0;
    for entry in std::fs::read_dir(&disk.dir)? {
        let path = entry?.path();
        assert_eq!(
            path.extension().and_then(|e| e.to_str()),
            Some("pcd"),
            "{path:?}"
        );
        assert!(whole_binary_pcd(&path)?, "{path:?} is cut short");
        files += 1;
    }
    assert_eq!(files, archived, "one file per window archived");
    rt.block_on(async { session.close().await })
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}
