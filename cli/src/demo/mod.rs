//! `layerguard demo`: a whole simulated DED cell on this machine, no hardware, no docker.
//!
//! It starts the processes of the launch file (`deploy/demo/launch.toml`: a Zenoh router,
//! the robot-controller and profiler emulators, the six services), each its own OS process
//! with its log in `<out>/logs/`, watches the cell over Zenoh like any client, shows
//! progress, and prints a summary: profiles captured, points, windows analysed, defects
//! found with their workpiece-frame position, the pause and its latency. Exit code 0 only
//! when the robot ended paused (laser off) after the injected defect was scanned. Ctrl-C or
//! SIGTERM stops every child.

mod launch;
mod watch;

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use layerguard_runtime::config::ZenohMode;
use layerguard_runtime::{Shutdown, ZenohConfig, open_session};
use layerguard_wire::msg::{
    Alert, AlertKind, DefectClass, DefectReport, Motion, RobotCommand, RobotState, SegmentedWindow,
};
use layerguard_wire::{CellId, decode, now_ns};
use serde::Serialize;

use launch::{LaunchFile, Running};
use watch::{LineModel, Observed, Shared};

/// Arguments of `layerguard demo`.
#[derive(clap::Args)]
pub struct Args {
    /// The launch file.
    #[arg(long, default_value = "deploy/demo/launch.toml")]
    launch: PathBuf,
    /// Scene to scan instead of the launch file's (e.g. deploy/sim/clean.toml).
    #[arg(long)]
    scene: Option<PathBuf>,
    /// Where logs and the PCD archive go (relative to the project root).
    #[arg(long, default_value = "out/demo")]
    out: PathBuf,
    /// Give up after this long, s (default: the launch file's).
    #[arg(long)]
    timeout_s: Option<f64>,
    /// Print the summary as one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

/// How the run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
enum Outcome {
    /// Paused (laser off) after a defect was scanned: what the demo shows.
    PausedAfterDefect,
    /// Paused, but before any defect was under the line.
    PausedBeforeDefect,
    /// Paused for another reason than a defect (the fail-safe).
    PausedWithoutDefect,
    /// The layer was scanned to the end without a pause.
    CompletedWithoutPause,
    /// Neither within the time limit.
    Timeout,
    /// Stopped by the operator.
    Interrupted,
}

#[derive(Debug, Serialize)]
struct PauseSummary {
    command_id: u64,
    acknowledged_ns: u64,
    controller_reply: String,
    /// From the last robot sample with the line over the defect to the acknowledgement.
    latency_from_last_cover_ms: Option<f64>,
    /// From the newest profile of the window that triggered the pause to the acknowledgement.
    latency_from_window_ms: Option<f64>,
}

/// Where the time of the pause went, stage by stage, for the window whose report triggered
/// it: each figure from the arrival on the bus (at this observer) of one stage's output to the
/// next one's, the first from the last robot sample with the line over the defect.
#[derive(Debug, Serialize)]
struct Stages {
    /// The window whose report triggered the pause.
    window: u64,
    /// From the last sample over the defect to the newest profile of the window that holds it
    /// whole: the wait for the window to close (negative: the window closed after the defect).
    window_wait_ms: f64,
    /// From that newest profile to the segmented window on the bus: capture, pose fusion,
    /// the window closing and cleaning, with their hops.
    to_segmented_ms: f64,
    /// Of which cleaning itself (the cleaning service's own figure).
    clean_ms: f64,
    /// From the segmented window to its defect report on the bus: identification and
    /// classification.
    inspection_ms: f64,
    /// Of which identification (the inspector's own figure).
    identify_ms: f64,
    /// From the report to the pause command on the bus: the alert decision.
    alert_decision_ms: f64,
    /// From the command to robot-io's OK on the bus: robot-io and the controller's round
    /// trip.
    controller_ms: f64,
    /// From the OK to the first logger sample showing the robot standing.
    standing_ms: Option<f64>,
    /// From the last sample over the defect to the OK on the bus.
    end_to_end_ms: f64,
}

/// The robot emulator's own outputs and motion, read from its sim link: what the controller
/// really did, not what robot-io believes.
#[derive(Debug, Clone, Serialize)]
struct EmulatorState {
    moving: bool,
    laser_on: bool,
    laser_power: f64,
    /// The laser outputs of the emulator's IO table by name (its answer to `IO`).
    outputs: std::collections::BTreeMap<String, f64>,
}

/// The outputs of the IO table the summary shows: the laser power group output, the laser
/// on and program start outputs (the stock OpenLMD map's), and the instructions left in the
/// motion ring.
const SHOWN_OUTPUTS: [&str; 4] = [
    "GO_FL_PotenciaLaser1",
    "TdoLaserOn",
    "TdoPStartStat",
    "ring",
];

#[derive(Debug, Serialize)]
struct Summary {
    outcome: Outcome,
    /// What the scene should come to: a pause after its defect, or, for a scene without
    /// one, the layer printed to its end with no pause. The exit code says whether it did.
    expected_outcome: Outcome,
    cell: String,
    scene: String,
    duration_s: f64,
    profiles: u64,
    points: u64,
    windows: u64,
    reports: BTreeMap<&'static str, u64>,
    defects_found: Vec<DefectReport>,
    ground_truth: Vec<watch::Coverage>,
    pause: Option<PauseSummary>,
    /// The pause's latency budget, stage by stage.
    stages: Option<Stages>,
    robot_motion: Option<Motion>,
    laser_on: Option<bool>,
    laser_power: Option<f32>,
    emulator: Option<EmulatorState>,
    alerts: Vec<String>,
    logs: String,
}

/// Runs the demo.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let launch_path = std::fs::canonicalize(&args.launch).with_context(|| {
        format!(
            "no launch file {} (run from the project root)",
            args.launch.display()
        )
    })?;
    let launch = LaunchFile::load(&launch_path)?;
    // deploy/demo/launch.toml: the project root is two levels up.
    let root = launch_path
        .ancestors()
        .nth(3)
        .map(Path::to_path_buf)
        .context("launch file not under <root>/deploy/demo")?;
    let scene_path = root.join(args.scene.as_ref().unwrap_or(&launch.scene));
    let out = root.join(&args.out);
    let logs = out.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("cannot create {}", logs.display()))?;
    let model = line_model(&root, &launch, &scene_path)?;
    let expected = if model.defects.is_empty() {
        Outcome::CompletedWithoutPause
    } else {
        Outcome::PausedAfterDefect
    };
    let cell = CellId::new(&launch.cell)?;
    let timeout = Duration::from_secs_f64(args.timeout_s.unwrap_or(launch.timeout_s));
    // A fresh CA for every run: the demo's bus is authenticated like a production cell's.
    let certs = out.join("certs");
    if certs.exists() {
        std::fs::remove_dir_all(&certs)
            .with_context(|| format!("cannot remove the old {}", certs.display()))?;
    }
    crate::certs::write_all(
        &certs,
        &cell,
        &["localhost".into(), "127.0.0.1".into()],
        2,
        false,
    )?;
    let vars = BTreeMap::from([
        ("cell", launch.cell.clone()),
        ("router", launch.router.clone()),
        ("scene", scene_path.display().to_string()),
        ("out", out.display().to_string()),
        ("certs", certs.display().to_string()),
    ]);

    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let shutdown = Shutdown::new();
    rt.block_on(async { shutdown.trigger_on_signals() })?;
    let observed: Shared = Arc::new(Mutex::new(Observed {
        coverage: watch::coverage_of(&model),
        ..Observed::default()
    }));
    let model = Arc::new(model);
    let tty = std::io::stderr().is_terminal();
    let started = Instant::now();
    eprintln!(
        "Starting a simulated cell '{}' scanning {} (logs in {}).",
        launch.cell,
        rel(&root, &scene_path),
        rel(&root, &logs)
    );

    let mut children: Vec<Running> = Vec::new();
    let mut session = None;
    let result = (|| -> anyhow::Result<Outcome> {
        for spec in &launch.processes {
            if shutdown.is_triggered() {
                return Ok(Outcome::Interrupted);
            }
            let r = launch::start(spec, &vars, &root, &logs)?;
            let metrics = r
                .metrics
                .map(|p| format!(", metrics http://127.0.0.1:{p}/metrics"))
                .unwrap_or_default();
            eprintln!("  started {} (pid {}){metrics}", r.name, r.child.id());
            children.push(r);
            if session.is_none() && spec.name == "router" {
                session = Some(
                    rt.block_on(watch_cell(
                        &launch.router,
                        // A launch file may choose plain TCP (no ACL): then no certificate.
                        launch
                            .router
                            .starts_with("quic/")
                            .then_some(certs.as_path()),
                        &cell,
                        observed.clone(),
                        model.clone(),
                    ))?,
                );
            }
        }
        Ok(watch_until_done(
            &rt,
            &shutdown,
            &observed,
            &mut children,
            started,
            timeout,
            tty,
        ))
    })();
    let outcome = match result {
        Ok(o) => o,
        Err(e) => {
            launch::stop_all(&mut children, Duration::from_secs(5));
            return Err(e);
        }
    };
    // Let the last reports and alerts arrive, then stop everything.
    std::thread::sleep(Duration::from_millis(500));
    let counters = scrape_counters(&children);
    let emulator = read_emulator(&launch.sim_link);
    launch::stop_all(&mut children, Duration::from_secs(10));
    if let Some(s) = session {
        let _ = rt.block_on(async { s.close().await });
    }
    let mut summary = summarise(
        outcome,
        expected,
        &launch,
        &root,
        &scene_path,
        &logs,
        &observed,
        counters,
        started.elapsed(),
    );
    summary.emulator = emulator;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print_summary(&summary);
    }
    Ok(if summary.outcome == expected {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

fn line_model(root: &Path, launch: &LaunchFile, scene_path: &Path) -> anyhow::Result<LineModel> {
    let scene_cfg = layerguard_synth::SceneConfig::load(scene_path)
        .with_context(|| format!("scene {}", scene_path.display()))?;
    let scene = layerguard_synth::Scene::new(&scene_cfg)?;
    let emu_path = root.join(&launch.profiler_emulator);
    let emu_text = std::fs::read_to_string(&emu_path)
        .with_context(|| format!("cannot read {}", emu_path.display()))?;
    let emu = layerguard_sim_profiler::EmulatorConfig::from_toml_str(&emu_text)
        .map_err(|e| anyhow::anyhow!("{}: {e}", emu_path.display()))?;
    Ok(LineModel {
        mount: emu.mount,
        scanner: scene_cfg.scanner,
        top_z: scene.nominal_top_z(),
        defects: scene.ground_truth().to_vec(),
    })
}

/// Subscribes to what the summary needs.
async fn watch_cell(
    router: &str,
    certs: Option<&Path>,
    cell: &CellId,
    obs: Shared,
    model: Arc<LineModel>,
) -> anyhow::Result<zenoh::Session> {
    let cfg = ZenohConfig {
        mode: ZenohMode::Client,
        connect: vec![router.to_owned()],
        certs: certs.map(Path::to_path_buf),
        ..ZenohConfig::default()
    };
    let session = open_session(&cfg, "observer").await?;
    let (o, m) = (obs.clone(), model);
    observe(&session, cell.robot_state(), move |st: RobotState| {
        watch::on_state(&o, &m, st);
    })
    .await?;
    let o = obs.clone();
    observe(&session, cell.defect_report(), move |r| {
        watch::on_report(&o, r)
    })
    .await?;
    let o = obs.clone();
    observe(&session, cell.alerts(), move |a: Alert| {
        if let Ok(mut o) = o.lock() {
            o.alerts.push(a);
        }
    })
    .await?;
    let o = obs.clone();
    observe(&session, cell.robot_reply(), move |r| {
        watch::on_reply(&o, r)
    })
    .await?;
    // For the latency budget only: when the segmented windows and the commands pass.
    let o = obs.clone();
    observe(
        &session,
        cell.cloud_segmented(),
        move |w: SegmentedWindow| {
            watch::on_segmented(&o, w.window, w.header.stamp_ns, w.clean_ms);
        },
    )
    .await?;
    let o = obs;
    observe(&session, cell.robot_command(), move |c: RobotCommand| {
        watch::on_command(&o, c.id);
    })
    .await?;
    Ok(session)
}

/// Hands every message on `key` that decodes as a `T` to `f` (the services count the ones that
/// do not; the observer only watches).
async fn observe<T: layerguard_wire::Message>(
    session: &zenoh::Session,
    key: String,
    f: impl Fn(T) + Send + Sync + 'static,
) -> anyhow::Result<()> {
    session
        .declare_subscriber(key)
        .callback(move |s| {
            if let Ok(m) = decode::<T>(&s.payload().to_bytes()) {
                f(m);
            }
        })
        .background()
        .await
        .map_err(|e| anyhow::anyhow!("demo subscription: {e}"))
}

fn watch_until_done(
    rt: &tokio::runtime::Runtime,
    shutdown: &Shutdown,
    observed: &Shared,
    children: &mut [Running],
    started: Instant,
    timeout: Duration,
    tty: bool,
) -> Outcome {
    let bar = if tty {
        indicatif::ProgressBar::new_spinner()
    } else {
        indicatif::ProgressBar::hidden()
    };
    let mut last_line = Instant::now();
    let mut paused_since: Option<Instant> = None;
    let outcome = loop {
        if shutdown.is_triggered() {
            break Outcome::Interrupted;
        }
        if started.elapsed() > timeout {
            break Outcome::Timeout;
        }
        if let Some(dead) = children.iter_mut().filter(|c| !c.ends).find_map(|c| {
            c.child
                .try_wait()
                .ok()
                .flatten()
                .map(|s| (c.name.clone(), s, c.log.clone()))
        }) {
            bar.finish_and_clear();
            eprintln!(
                "{} exited ({}); its log ends with:\n{}",
                dead.0,
                dead.1,
                launch::tail(&dead.2, 15)
            );
            break Outcome::Interrupted;
        }
        let counters = scrape_counters(children);
        let (line, state) = {
            let o = match observed.lock() {
                Ok(o) => o,
                Err(_) => break Outcome::Interrupted,
            };
            let defects = o
                .reports
                .iter()
                .filter(|r| r.class != DefectClass::None)
                .count();
            let acked = o
                .alerts
                .iter()
                .any(|a| matches!(a.kind, AlertKind::Paused { .. }));
            let st = o.last_state.as_ref().map(|s| {
                (
                    s.motion,
                    s.laser_on,
                    now_ns().saturating_sub(s.header.stamp_ns),
                )
            });
            let motion = st.map_or("waiting".to_string(), |(m, on, _)| {
                format!("{m:?}, laser {}", if on { "on" } else { "off" }).to_lowercase()
            });
            let line = format!(
                "{:5.1} s | robot {motion} | profiles {} | points {} | windows {} | defect windows {defects}",
                started.elapsed().as_secs_f64(),
                counters.profiles,
                counters.points,
                o.reports.len(),
            );
            let finished = o
                .last_moving_ns
                .is_some_and(|t| now_ns().saturating_sub(t) > 2_000_000_000)
                && st.is_some_and(|(m, _, _)| m == Motion::Idle);
            (line, (st.map(|s| s.0), acked, finished))
        };
        bar.set_message(line.clone());
        bar.tick();
        if !tty && last_line.elapsed() > Duration::from_secs(2) {
            eprintln!("{line}");
            last_line = Instant::now();
        }
        let (motion, acked, finished) = state;
        if motion == Some(Motion::Stopped) && acked {
            // Keep watching a moment: the summary should hold the reports still in flight.
            if paused_since.get_or_insert_with(Instant::now).elapsed() > Duration::from_secs(1) {
                break Outcome::PausedAfterDefect;
            }
        } else if finished {
            break Outcome::CompletedWithoutPause;
        }
        rt.block_on(async {
            tokio::select! {
                _ = shutdown.wait() => {}
                _ = tokio::time::sleep(Duration::from_millis(200)) => {}
            }
        });
    };
    bar.finish_and_clear();
    outcome
}

#[derive(Debug, Default, Clone, Copy)]
struct Counters {
    profiles: u64,
    points: u64,
}

/// Reads the throughput counters from the services' own /metrics.
fn scrape_counters(children: &[Running]) -> Counters {
    let read = |name: &str, sample: &str| {
        children
            .iter()
            .find(|c| c.name == name)
            .and_then(|c| c.metrics)
            .and_then(|port| crate::http_get(&format!("127.0.0.1:{port}"), "/metrics").ok())
            .and_then(|text| metric(&text, sample))
            .unwrap_or(0.0) as u64
    };
    Counters {
        profiles: read("profiler", "layerguard_profiler_profiles_total"),
        points: read("pose-fusion", "layerguard_pose_fusion_points_total"),
    }
}

/// One `POSE` line of the robot emulator's sim link: `POSE <t> x y z qw qx qy qz <moving>
/// <laser_on> <laser_power>`.
fn read_emulator(addr: &str) -> Option<EmulatorState> {
    use std::io::{BufRead, Write};
    let mut stream = std::net::TcpStream::connect(addr).ok()?;
    stream.set_read_timeout(Some(Duration::from_secs(2))).ok()?;
    stream.write_all(b"IO\n").ok()?;
    let mut reader = std::io::BufReader::new(stream);
    let (mut pose, mut io) = (None, None);
    // The pose lines stream on; the IO answer comes between two of them.
    for _ in 0..10_000 {
        let mut line = String::new();
        if reader.read_line(&mut line).ok()? == 0 {
            break;
        }
        let f: Vec<&str> = line.split_whitespace().collect();
        match f.first() {
            Some(&"POSE") if f.len() == 12 && pose.is_none() => {
                pose = Some(f.iter().map(|s| s.to_string()).collect::<Vec<_>>())
            }
            Some(&"IO") => {
                io = Some(
                    f[1..]
                        .iter()
                        .filter_map(|kv| kv.split_once('='))
                        .filter(|(k, _)| SHOWN_OUTPUTS.contains(k))
                        .filter_map(|(k, v)| Some((k.to_string(), v.parse().ok()?)))
                        .collect(),
                )
            }
            _ => {}
        }
        if pose.is_some() && io.is_some() {
            break;
        }
    }
    let f = pose?;
    Some(EmulatorState {
        moving: f[9] == "1",
        laser_on: f[10] == "1",
        laser_power: f[11].parse().ok()?,
        outputs: io.unwrap_or_default(),
    })
}

fn metric(text: &str, sample: &str) -> Option<f64> {
    text.lines().find_map(|l| {
        l.strip_prefix(sample)?
            .strip_prefix(' ')?
            .trim()
            .parse()
            .ok()
    })
}

#[allow(clippy::too_many_arguments)]
fn summarise(
    outcome: Outcome,
    expected: Outcome,
    launch: &LaunchFile,
    root: &Path,
    scene: &Path,
    logs: &Path,
    observed: &Shared,
    counters: Counters,
    elapsed: Duration,
) -> Summary {
    let o = observed
        .lock()
        .map(|mut o| std::mem::take(&mut *o))
        .unwrap_or_default();
    let paused = o.alerts.iter().find_map(|a| match a.kind {
        AlertKind::Paused { command_id } => Some((command_id, a.header.stamp_ns)),
        _ => None,
    });
    let first_cover = o.coverage.iter().filter_map(|c| c.first_covered_ns).min();
    let defect_alert = o
        .alerts
        .iter()
        .find(|a| matches!(a.kind, AlertKind::Defect { .. }))
        .map(|a| a.header.stamp_ns);
    let outcome = match (outcome, paused, defect_alert, first_cover) {
        (Outcome::PausedAfterDefect, Some((_, p)), Some(d), Some(c)) if d <= p && p > c => {
            Outcome::PausedAfterDefect
        }
        (Outcome::PausedAfterDefect, Some((_, p)), Some(d), _) if d <= p => {
            Outcome::PausedBeforeDefect
        }
        (Outcome::PausedAfterDefect, _, _, _) => Outcome::PausedWithoutDefect,
        (other, _, _, _) => other,
    };
    let pause = paused.map(|(id, acked)| {
        let reply = o.replies.iter().find(|r| r.command_id == id);
        let last_cover = o
            .coverage
            .iter()
            .filter_map(|c| c.last_covered_ns)
            .filter(|&t| t <= acked)
            .max();
        let trigger = o
            .reports
            .iter()
            .find(|r| r.class != DefectClass::None)
            .map(|r| r.header.stamp_ns);
        let ms = |from: u64| (acked.saturating_sub(from)) as f64 * 1e-6;
        PauseSummary {
            command_id: id,
            acknowledged_ns: reply.map_or(acked, |r| r.header.stamp_ns),
            controller_reply: reply.map(|r| r.detail.clone()).unwrap_or_default(),
            latency_from_last_cover_ms: last_cover.map(ms),
            latency_from_window_ms: trigger.map(ms),
        }
    });
    let stages = paused.and_then(|(id, _)| stages(&o, id));
    let mut reports = BTreeMap::new();
    for r in &o.reports {
        let name = if r.surface_points == 0 {
            "no_surface"
        } else {
            r.class.name()
        };
        *reports.entry(name).or_insert(0) += 1;
    }
    let st = o.last_state.as_ref();
    Summary {
        outcome,
        expected_outcome: expected,
        cell: launch.cell.clone(),
        scene: rel(root, scene),
        duration_s: elapsed.as_secs_f64(),
        profiles: counters.profiles,
        points: counters.points,
        windows: o.reports.len() as u64,
        reports,
        defects_found: o
            .reports
            .iter()
            .filter(|r| r.class != DefectClass::None)
            .cloned()
            .collect(),
        ground_truth: o.coverage.clone(),
        pause,
        stages,
        robot_motion: st.map(|s| s.motion),
        laser_on: st.map(|s| s.laser_on),
        laser_power: st.map(|s| s.laser_power),
        emulator: None,
        alerts: o
            .alerts
            .iter()
            .map(|a| format!("{:?}: {}", a.severity, a.message))
            .collect(),
        logs: rel(root, logs),
    }
}

/// The budget of pause command `id`, stage by stage ([`Stages`]); `None` when a message of
/// the chain was not seen (a fail-safe pause has no report).
fn stages(o: &Observed, id: u64) -> Option<Stages> {
    let a = &o.arrivals;
    let &(_, command_at) = a.commands.iter().find(|&&(c, _)| c == id)?;
    // The report that triggered it: alerting acts on the last defect report with a whole
    // region before the command.
    let (report, &report_at) = o.reports.iter().zip(&a.reports).rev().find(|&(r, &t)| {
        t <= command_at && r.class != DefectClass::None && r.regions.iter().any(|g| !g.truncated)
    })?;
    let &(_, newest, clean_ms, segmented_at) = a.segmented.iter().find(|w| w.0 == report.window)?;
    let reply_at = o
        .replies
        .iter()
        .zip(&a.replies)
        .find(|(r, _)| r.command_id == id && r.ok)
        .map(|(_, &t)| t)?;
    let last_cover = o
        .coverage
        .iter()
        .filter_map(|c| c.last_covered_ns)
        .filter(|&t| t <= reply_at)
        .max()?;
    let ms = |from: u64, to: u64| (i128::from(to) - i128::from(from)) as f64 * 1e-6;
    Some(Stages {
        window: report.window,
        window_wait_ms: ms(last_cover, newest),
        to_segmented_ms: ms(newest, segmented_at),
        clean_ms: f64::from(clean_ms),
        inspection_ms: ms(segmented_at, report_at),
        identify_ms: f64::from(report.identify_ms),
        alert_decision_ms: ms(report_at, command_at),
        controller_ms: ms(command_at, reply_at),
        standing_ms: a.standing_ns.map(|t| ms(reply_at, t)),
        end_to_end_ms: ms(last_cover, reply_at),
    })
}

fn print_summary(s: &Summary) {
    println!(
        "layerguard demo: cell '{}', scene {}, {:.1} s",
        s.cell, s.scene, s.duration_s
    );
    println!("  profiles captured   {}", s.profiles);
    println!("  points fused        {}", s.points);
    println!(
        "  windows analysed    {} ({})",
        s.windows,
        s.reports
            .iter()
            .map(|(k, v)| format!("{k} {v}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    for t in &s.ground_truth {
        println!(
            "  injected {} at ({:.1}, {:.1}, {:.2}) mm, peak {:+.2} mm: {}",
            t.kind,
            t.centre[0],
            t.centre[1],
            t.centre[2],
            t.peak_deviation_mm,
            if t.first_covered_ns.is_some() {
                "scanned"
            } else {
                "never scanned"
            }
        );
    }
    // The window alerting acts on: the first with a region seen whole (a window whose every
    // region is cut by its leading edge is seen again, whole, in the next one).
    let whole = s
        .defects_found
        .iter()
        .find(|r| r.regions.iter().any(|g| !g.truncated));
    if let Some(first) = whole.or(s.defects_found.first()) {
        println!(
            "  first defect window {} (layer {}): {}",
            first.window,
            first.layer,
            first.class.name()
        );
        for r in &first.regions {
            let near = s
                .ground_truth
                .iter()
                .map(|t| watch::planar_distance(r.centroid, t.centre))
                .fold(f64::INFINITY, f64::min);
            println!(
                "    {:?} at ({:.2}, {:.2}, {:.2}) mm, {} points, {:+.2} mm, {:.1} mm² ({near:.2} mm from the injected defect{})",
                r.kind,
                r.centroid[0],
                r.centroid[1],
                r.centroid[2],
                r.points,
                r.max_deviation_mm,
                r.area_mm2,
                if r.truncated {
                    "; cut by the window's leading edge"
                } else {
                    ""
                }
            );
        }
    }
    match &s.pause {
        Some(p) => {
            println!(
                "  pause               command {} acknowledged, controller replied \"{}\"",
                p.command_id, p.controller_reply
            );
            if let Some(ms) = p.latency_from_last_cover_ms {
                println!(
                    "  latency             {ms:.0} ms from the last profile over the defect to the acknowledged pause"
                );
            }
            if let Some(ms) = p.latency_from_window_ms {
                println!(
                    "                      {ms:.0} ms from the newest profile of the detecting window"
                );
            }
            if let Some(b) = &s.stages {
                println!(
                    "  budget              window {}: wait for the window {:.0} ms, to segmented {:.0} ms \
                     (cleaning {:.0}), inspection {:.0} ms (identify {:.0}), decision {:.0} ms, \
                     controller {:.0} ms = {:.0} ms; standing {} after the OK",
                    b.window,
                    b.window_wait_ms,
                    b.to_segmented_ms,
                    b.clean_ms,
                    b.inspection_ms,
                    b.identify_ms,
                    b.alert_decision_ms,
                    b.controller_ms,
                    b.end_to_end_ms,
                    b.standing_ms
                        .map_or("unseen".to_owned(), |ms| format!("{ms:.0} ms"))
                );
            }
        }
        None => println!("  pause               none"),
    }
    if let (Some(m), Some(on), Some(p)) = (s.robot_motion, s.laser_on, s.laser_power) {
        println!(
            "  robot at the end    {m:?}, laser {}, power {p:.2} (robot-io's view)",
            if on { "on" } else { "off" }
        );
    }
    if let Some(e) = &s.emulator {
        println!(
            "  controller outputs  {}, laser-on output {}, laser power output {:.2} (read back from the emulator)",
            if e.moving { "moving" } else { "standing" },
            if e.laser_on { "on" } else { "off" },
            e.laser_power
        );
        if !e.outputs.is_empty() {
            let io: Vec<String> = e
                .outputs
                .iter()
                .map(|(k, v)| format!("{k} = {v}"))
                .collect();
            println!("  controller IO table {}", io.join(", "));
        }
    }
    for a in &s.alerts {
        println!("  alert               {a}");
    }
    println!(
        "  outcome             {:?}, as the scene expects: {} (logs in {})",
        s.outcome,
        if s.outcome == s.expected_outcome {
            "yes".to_string()
        } else {
            format!("no, it expects {:?}", s.expected_outcome)
        },
        s.logs
    );
}

fn rel(root: &Path, p: &Path) -> String {
    p.strip_prefix(root).unwrap_or(p).display().to_string()
}
