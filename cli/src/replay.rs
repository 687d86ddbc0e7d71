//! `layerguard replay`: a recording published back onto the bus with its original timing
//! (or faster), so the services downstream run on it as on a live cell.
//!
//! Only the bus's own bytes are published (the ROS 2 channels of a recording are derived
//! from them). `robot/command` and `robot/reply` are left out unless `--only` names them: a
//! replayed command would reach a live robot-io.

use std::collections::HashMap;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Context;
use layerguard_recording::{Playback, ReadError, Recorded};
use layerguard_runtime::{Shutdown, open_session};
use layerguard_wire::{CellId, keys};
use zenoh::key_expr::KeyExpr;
use zenoh::qos::CongestionControl;

use crate::bus::BusArgs;

/// Arguments of `layerguard replay`.
#[derive(clap::Args)]
pub struct Args {
    /// The recording's files, in order (a split recording: every part).
    #[arg(required = true, value_name = "FILE.mcap")]
    files: Vec<PathBuf>,
    /// Publish into this cell (default: each message's recorded cell).
    #[arg(long)]
    cell: Option<String>,
    #[command(flatten)]
    bus: BusArgs,
    /// Speed: 1 is the recorded timing, 10 ten times faster.
    #[arg(long, default_value_t = 1.0)]
    rate: f64,
    /// Start this many seconds after the recording's first message.
    #[arg(long, value_name = "S")]
    from: Option<f64>,
    /// End this many seconds after the recording's first message.
    #[arg(long, value_name = "S")]
    to: Option<f64>,
    /// Only these keys, as paths under the cell (`cloud/workpiece`, `robot/*`; comma
    /// separated or repeated; Zenoh wildcards allowed).
    #[arg(long, value_name = "KEYS", value_delimiter = ',')]
    only: Vec<String>,
    /// Before the first message of a key, wait up to this many seconds for a subscriber to
    /// it (services still starting); the recorded timing resumes after the wait.
    #[arg(long, value_name = "S")]
    wait_subscribers: Option<f64>,
}

/// Left out of a replay when `--only` does not name it.
const COMMANDS: [&str; 2] = ["robot/command", "robot/reply"];

/// Runs a replay to the end of the recording.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(
        args.rate.is_finite() && args.rate > 0.0,
        "--rate must be a positive number, got {}",
        args.rate
    );
    let (from, to) = (args.from.unwrap_or(0.0), args.to.unwrap_or(f64::INFINITY));
    anyhow::ensure!(
        from >= 0.0 && to > from,
        "--from must be at least 0 and below --to"
    );
    // The cell replayed into: the one given, or each message's own.
    let into = args.cell.as_deref().map(CellId::new).transpose()?;
    let only: Vec<KeyExpr<'static>> = args
        .only
        .iter()
        .map(|p| {
            KeyExpr::try_from(format!("{}/*/{p}", keys::ROOT))
                .map_err(|e| anyhow::anyhow!("--only {p}: not a key expression: {e}"))
        })
        .collect::<anyhow::Result<_>>()?;
    let wanted = |path: &str, key: &str| -> bool {
        if only.is_empty() {
            return !COMMANDS.contains(&path);
        }
        KeyExpr::try_from(key).is_ok_and(|k| only.iter().any(|o| o.intersects(&k)))
    };

    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()?;
    let shutdown = Shutdown::new();
    let session = rt.block_on(async {
        shutdown.trigger_on_signals()?;
        open_session(&args.bus.zenoh(), "replay").await
    })?;
    let wait_subscribers = match args.wait_subscribers {
        Some(s) if !(s.is_finite() && s >= 0.0) => {
            anyhow::bail!("--wait-subscribers must be a number of seconds, got {s}")
        }
        other => other.map(Duration::from_secs_f64),
    };
    // Time spent waiting for subscribers: the recorded timing is kept after it.
    let mut waited = Duration::ZERO;
    let mut publishers = HashMap::new();
    let (mut sent, mut skipped) = (0u64, 0u64);
    let mut first: Option<u64> = None;
    let started = Instant::now();
    eprintln!(
        "Replaying {} into cell {} at {}x.",
        args.files
            .iter()
            .map(|f| f.display().to_string())
            .collect::<Vec<_>>()
            .join(", "),
        into.as_ref().map_or("(as recorded)", CellId::as_str),
        args.rate
    );
    let mut truncated = None;
    'files: for file in &args.files {
        let mut playback = Playback::open(file)?;
        loop {
            if shutdown.is_triggered() {
                break 'files;
            }
            let m: Recorded = match playback.next_message() {
                Ok(Some(m)) => m,
                Ok(None) => break,
                Err(e @ ReadError::Truncated { .. }) => {
                    truncated = Some(e.to_string());
                    break;
                }
                Err(e) => return Err(e.into()),
            };
            let t0 = *first.get_or_insert(m.log_time_ns);
            let at = m.log_time_ns.saturating_sub(t0) as f64 / 1e9;
            if at > to {
                break 'files;
            }
            let Some((_, path)) = keys::split(&m.key) else {
                skipped += 1;
                continue;
            };
            if at < from || !wanted(path, &m.key) {
                skipped += 1;
                continue;
            }
            let key = into.as_ref().map_or_else(|| m.key.clone(), |c| c.at(path));
            if !publishers.contains_key(&key) {
                let p = rt
                    .block_on(async {
                        session
                            .declare_publisher(key.clone())
                            // As the services publish clouds and profiles: never dropped.
                            .congestion_control(CongestionControl::Block)
                            .await
                    })
                    .map_err(|e| anyhow::anyhow!("cannot publish on {key}: {e}"))?;
                if let Some(wait) = wait_subscribers {
                    let t = Instant::now();
                    let matched = || {
                        rt.block_on(async { p.matching_status().await })
                            .is_ok_and(|m| m.matching())
                    };
                    while !matched() && t.elapsed() < wait {
                        std::thread::sleep(Duration::from_millis(20));
                    }
                    if !matched() {
                        eprintln!(
                            "warning: no subscriber to {key} after {wait:?}; publishing anyway"
                        );
                    }
                    waited += t.elapsed();
                }
                publishers.insert(key.clone(), p);
            }
            let due = Duration::from_secs_f64((at - from) / args.rate) + waited;
            if let Some(wait) = due.checked_sub(started.elapsed()) {
                std::thread::sleep(wait);
            }
            let p = &publishers[&key];
            rt.block_on(async { p.put(m.payload).await })
                .map_err(|e| anyhow::anyhow!("put on {key}: {e}"))
                .with_context(|| format!("replaying {}", file.display()))?;
            sent += 1;
        }
    }
    drop(publishers);
    rt.block_on(async {
        if let Err(e) = session.close().await {
            tracing::warn!("Closing the zenoh session failed: {e}.");
        }
    });
    if let Some(why) = truncated {
        eprintln!("warning: {why}");
    }
    eprintln!(
        "Replayed {sent} messages ({skipped} left out by --from, --to and --only) in {:.1} s.",
        started.elapsed().as_secs_f64()
    );
    Ok(ExitCode::SUCCESS)
}
