//! `layerguard record`: every message on the cell's bus (`layerguard/<cell>/**`) into MCAP
//! files, with ROS 2 channels beside the bus's own bytes (see `layerguard-recording`).
//!
//! The Zenoh callback only queues (a bounded queue: a disk slower than the bus drops the
//! newest messages and counts them, the bus is never held up); one thread writes the files.
//! SIGINT or SIGTERM ends the recording with its summary written; a killed recorder leaves
//! its file readable up to the last chunk, closed at most a second before.

use std::io::IsTerminal;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::mpsc::{RecvTimeoutError, TrySendError, sync_channel};
use std::time::{Duration, Instant};

use anyhow::Context;
use layerguard_recording::{RecordOptions, Recorder, Stats};
use layerguard_runtime::{Health, Metrics, Shutdown, metrics, open_session};
use layerguard_wire::{CellId, now_ns};

use crate::bus::BusArgs;

/// Arguments of `layerguard record`.
#[derive(clap::Args)]
pub struct Args {
    /// The MCAP file to write (after a split: `<stem>_1.mcap`, `<stem>_2.mcap`, ...).
    #[arg(short, long, value_name = "FILE.mcap")]
    output: PathBuf,
    /// The cell to record.
    #[arg(long, default_value = "cell-1")]
    cell: String,
    #[command(flatten)]
    bus: BusArgs,
    /// Start a new file after this many MB.
    #[arg(long, value_name = "MB")]
    split_size: Option<f64>,
    /// Start a new file after this many seconds.
    #[arg(long, value_name = "S")]
    split_duration: Option<f64>,
    /// Stop after this many seconds (default: until SIGINT or SIGTERM).
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// Only the bus's own bytes: no ROS 2 channels.
    #[arg(long)]
    no_ros: bool,
    /// Serve /metrics and /health here (the recorder's counts, for Prometheus).
    #[arg(long, value_name = "ADDR")]
    metrics: Option<SocketAddr>,
    /// Scheduling niceness (0-19): on a machine that also runs the services, the recorder
    /// yields the CPU to the pause's path (in 12 demo runs beside an un-niced recorder,
    /// cleaning took 5 ms longer at the median and one run's window waited 330 ms).
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(i32).range(0..=19))]
    nice: i32,
}

/// Messages waiting for the writer; at about 5 MB/s of bus traffic that is a few seconds.
const QUEUE: usize = 4096;

struct Counters {
    messages: prometheus::IntCounter,
    dropped: prometheus::IntCounter,
    bytes: prometheus::IntGauge,
}

/// Runs the recorder until stopped.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let cell = CellId::new(&args.cell)?;
    let for_positive = |v: Option<f64>, what: &str| -> anyhow::Result<Option<f64>> {
        match v {
            Some(x) if !(x.is_finite() && x > 0.0) => {
                anyhow::bail!("{what} must be a positive number, got {x}")
            }
            other => Ok(other),
        }
    };
    let mut opts = RecordOptions::new(&args.output);
    opts.split_bytes = for_positive(args.split_size, "--split-size")?.map(|mb| (mb * 1e6) as u64);
    opts.split_after =
        for_positive(args.split_duration, "--split-duration")?.map(Duration::from_secs_f64);
    let stop_after = for_positive(args.duration, "--duration")?.map(Duration::from_secs_f64);
    opts.ros = !args.no_ros;
    let mut recorder = Recorder::create(opts)?;
    // Before any thread starts: every thread of the process inherits it.
    if let Err(e) = rustix::process::setpriority_process(None, args.nice) {
        tracing::warn!(
            "Cannot lower the recorder's priority to nice {}: {e}.",
            args.nice
        );
    }

    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()?;
    let shutdown = Shutdown::new();
    let metrics = Arc::new(Metrics::new("recorder")?);
    let counters = Counters {
        messages: metrics.counter("messages_total", "Bus messages recorded.")?,
        dropped: metrics.counter(
            "dropped_total",
            "Bus messages dropped because the writer fell behind.",
        )?,
        bytes: metrics.gauge("written_bytes", "Bytes written to the recording's files.")?,
    };
    let (tx, rx) = sync_channel::<(String, u64, Vec<u8>)>(QUEUE);
    let dropped = counters.dropped.clone();
    let session = rt.block_on(async {
        shutdown.trigger_on_signals()?;
        if let Some(addr) = args.metrics {
            let (listener, _) = metrics::bind(addr)
                .await
                .with_context(|| format!("cannot listen for /metrics on {addr}"))?;
            tokio::spawn(metrics::serve(
                listener,
                metrics.clone(),
                Health::default(),
                shutdown.clone(),
            ));
        }
        let session = open_session(&args.bus.zenoh(), "recorder").await?;
        session
            .declare_subscriber(cell.all())
            .callback(move |s| {
                let item = (
                    s.key_expr().as_str().to_owned(),
                    now_ns(),
                    s.payload().to_bytes().into_owned(),
                );
                match tx.try_send(item) {
                    Ok(()) => {}
                    Err(TrySendError::Full(_)) => dropped.inc(),
                    Err(TrySendError::Disconnected(_)) => {}
                }
            })
            .background()
            .await
            .map_err(|e| anyhow::anyhow!("cannot subscribe to {}: {e}", cell.all()))?;
        anyhow::Ok(session)
    })?;
    eprintln!(
        "Recording {} into {} (Ctrl-C ends it).",
        cell.all(),
        args.output.display()
    );

    let started = Instant::now();
    let tty = std::io::stderr().is_terminal();
    let mut shown = (Instant::now(), 0u64);
    let mut updated = Instant::now();
    let outcome = loop {
        if shutdown.is_triggered() || stop_after.is_some_and(|d| started.elapsed() >= d) {
            break Ok(());
        }
        let step = match rx.recv_timeout(Duration::from_millis(200)) {
            Ok((key, at, payload)) => recorder.write(&key, at, &payload),
            Err(RecvTimeoutError::Timeout) => recorder.tick(),
            Err(RecvTimeoutError::Disconnected) => break Ok(()),
        };
        if let Err(e) = step {
            break Err(e);
        }
        // The counts twice a second, not per message.
        if updated.elapsed() < Duration::from_millis(500) {
            continue;
        }
        updated = Instant::now();
        let stats = recorder.stats();
        counters
            .messages
            .inc_by(stats.messages - counters.messages.get());
        counters
            .bytes
            .set(i64::try_from(stats.bytes).unwrap_or(i64::MAX));
        let every = if tty { 1.0 } else { 10.0 };
        if shown.0.elapsed().as_secs_f64() >= every {
            let rate = (stats.messages - shown.1) as f64 / shown.0.elapsed().as_secs_f64();
            progress(&stats, counters.dropped.get(), rate, tty);
            shown = (Instant::now(), stats.messages);
        }
    };
    rt.block_on(async {
        if let Err(e) = session.close().await {
            tracing::warn!("Closing the zenoh session failed: {e}.");
        }
    });
    shutdown.trigger();
    // What was queued before the session closed is recorded too.
    let drained: anyhow::Result<()> = (|| {
        outcome?;
        while let Ok((key, at, payload)) = rx.try_recv() {
            recorder.write(&key, at, &payload)?;
        }
        Ok(())
    })();
    let stats = recorder.finish()?;
    drained?;
    if tty {
        eprintln!();
    }
    eprintln!(
        "Recorded {} messages ({} ROS 2 messages beside them, {} without a ROS form, {} dropped) \
         in {:.1} s: {:.1} MB in {}.",
        stats.messages,
        stats.ros_messages,
        stats.ros_errors,
        counters.dropped.get(),
        started.elapsed().as_secs_f64(),
        stats.bytes as f64 / 1e6,
        stats
            .files
            .iter()
            .map(|f| f.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(ExitCode::SUCCESS)
}

fn progress(stats: &Stats, dropped: u64, rate: f64, tty: bool) {
    let line = format!(
        "  {} messages, {:.1} MB, {rate:.0} msg/s, {dropped} dropped, file {}",
        stats.messages,
        stats.bytes as f64 / 1e6,
        stats.files.len()
    );
    if tty {
        eprint!("\r{line}   ");
    } else {
        eprintln!("{line}");
    }
}
