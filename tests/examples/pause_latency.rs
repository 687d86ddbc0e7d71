//! Pause latency while a streamed job keeps the controller's motion ring full.
//!
//! Each run starts a router, the robot emulator (`--streamed`, with a planner port), robot-io
//! and `layerguard job send` of the demo's layer (`layerguard job raster`), waits until the
//! ring holds 48 instructions and the beam is on, lets the layer print for a random 0.5–2 s,
//! then puts a pause on the bus and measures, on the host clock:
//!
//! - **ack**: the pause put → robot-io's reply (every step acknowledged by the controller);
//! - **standing**: the pause put → the first logger frame (as robot-io stamps and publishes
//!   it) whose joints equal the frame before: the robot standing.
//!
//! and reads the IO table back (laser power 0, `TdoLaserOn` 0, `TdoPStartStat` 0, ring 0).
//!
//! `cargo build --workspace && cargo run -p layerguard-tests --example pause_latency -- 20`

use std::time::Duration;

use layerguard_tests::robot::{
    RobotPorts, outputs_read_zero, robot_io, stream_job, streamed_emulator,
};
use layerguard_tests::{Collected, Router, bin, client_session, wait_until};
use layerguard_wire::msg::{CommandReply, Header, Motion, RobotCommand, RobotState, SafeCommand};
use layerguard_wire::{CellId, encode, now_ns};

struct Run {
    ack_ms: f64,
    standing_ms: f64,
    ring_was_full: bool,
}

fn one(run: u64, job: &std::path::Path) -> anyhow::Result<Run> {
    let dir = tempfile::tempdir()?;
    let router = Router::start(dir.path())?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    let session = rt.block_on(client_session(&router))?;
    let cell = CellId::new("bench")?;
    let p = RobotPorts::free();
    let (_emu, planner) = streamed_emulator(&p, dir.path())?;
    let states = rt.block_on(Collected::<RobotState>::on(&session, cell.robot_state()))?;
    let replies = rt.block_on(Collected::<CommandReply>::on(&session, cell.robot_reply()))?;
    let _rio = robot_io(&p, &router, "bench", "", dir.path())?;
    let _send = stream_job(job, planner, "bench", &router, p.sim_link, dir.path())?;
    wait_until(
        Duration::from_secs(30),
        "robot-io to see the robot move",
        || {
            states
                .all()
                .last()
                .is_some_and(|s| s.motion == Motion::Moving)
        },
    )?;
    // Somewhere along the layer: 0.5 to 2 s in, by the run number.
    std::thread::sleep(Duration::from_millis(500 + (run * 379) % 1500));
    let id = 1000 + run;
    let cmd = RobotCommand {
        header: Header {
            stamp_ns: now_ns(),
            seq: id,
        },
        id,
        requester: "bench".into(),
        command: SafeCommand::Pause,
        reason: "bench".into(),
    };
    let sent = now_ns();
    rt.block_on(async { session.put(cell.robot_command(), encode(&cmd)).await })
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut reply = None;
    wait_until(Duration::from_secs(10), "the pause's reply", || {
        reply = replies.all().into_iter().find(|r| r.command_id == id);
        reply.is_some()
    })?;
    let reply = reply.ok_or_else(|| anyhow::anyhow!("no reply"))?;
    anyhow::ensure!(reply.ok, "pause refused: {reply:?}");
    let mut standing = None;
    wait_until(
        Duration::from_secs(5),
        "a frame of the robot standing",
        || {
            let all = states.all();
            standing = all
                .windows(2)
                .find(|w| w[1].header.stamp_ns > sent && w[0].joints == w[1].joints)
                .map(|w| w[1].header.stamp_ns);
            standing.is_some()
        },
    )?;
    if std::env::var_os("PAUSE_LATENCY_TRACE").is_some() {
        for w in states
            .all()
            .windows(2)
            .filter(|w| w[1].header.stamp_ns + 50_000_000 > sent)
            .take(10)
        {
            let d: f64 = w[0]
                .joints
                .iter()
                .zip(&w[1].joints)
                .map(|(a, b)| (a - b).abs())
                .sum();
            eprintln!(
                "{:8.1} ms  moved {d:.3e} rad  {:?}",
                (w[1].header.stamp_ns as f64 - sent as f64) / 1e6,
                w[1].motion
            );
        }
    }
    outputs_read_zero(
        p.sim_link,
        &[
            "GO_FL_PotenciaLaser1",
            "TdoLaserOn",
            "TdoPStartStat",
            "ring",
        ],
    )?;
    let ms = |ns: u64| ns.saturating_sub(sent) as f64 / 1e6;
    Ok(Run {
        ack_ms: ms(reply.header.stamp_ns),
        standing_ms: ms(standing.unwrap_or(sent)),
        ring_was_full: reply.detail.contains("ring was full"),
    })
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i]
}

fn main() -> anyhow::Result<()> {
    let runs: u64 = std::env::args()
        .nth(1)
        .map(|a| a.parse())
        .transpose()?
        .unwrap_or(20);
    let dir = tempfile::tempdir()?;
    let job = dir.path().join("layer.job");
    let out = std::process::Command::new(bin("layerguard"))
        .args(["job", "raster"])
        .output()?;
    anyhow::ensure!(out.status.success(), "job raster: {out:?}");
    std::fs::write(&job, &out.stdout)?;
    let mut all = Vec::new();
    for run in 0..runs {
        let r = one(run, &job)?;
        println!(
            "run {:2}: ack {:6.1} ms, standing {:6.1} ms, ring full at the pause: {}",
            run + 1,
            r.ack_ms,
            r.standing_ms,
            r.ring_was_full
        );
        all.push(r);
    }
    for (what, mut v) in [
        ("ack", all.iter().map(|r| r.ack_ms).collect::<Vec<_>>()),
        ("standing", all.iter().map(|r| r.standing_ms).collect()),
    ] {
        v.sort_by(f64::total_cmp);
        println!(
            "{what:>8}: p50 {:.1} ms, p90 {:.1} ms, max {:.1} ms over {} runs",
            quantile(&v, 0.5),
            quantile(&v, 0.9),
            v[v.len() - 1],
            v.len()
        );
    }
    println!(
        "ring full when the pause arrived: {} of {}",
        all.iter().filter(|r| r.ring_was_full).count(),
        all.len()
    );
    Ok(())
}
