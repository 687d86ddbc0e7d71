//! layerguard-cleaning: the paper's Subprocess 1 as a service. It buffers the
//! workpiece-frame stream into analysis windows, runs statistical outlier removal, the voxel
//! grid and the substrate/top segmentation of `layerguard-cloud` on a worker thread,
//! publishes `cloud/segmented` with the top's reference plane and the per-stage counts, and
//! archives each window as PCD.
//!
//! Layout:
//! - [`window`]: the timer and track-length windows (synchronous core).
//! - [`archive`]: the PCD archive with its limits.
//! - [`run`]: the service: input never waits for the analysis. Closed windows queue for the
//!   worker ([`layerguard_runtime::Worker`]) in a bounded queue; when the worker is behind,
//!   the oldest waiting window is dropped whole for the newest and counted
//!   (`windows_dropped_total{reason="behind"}`), and a window that lost a chunk on
//!   the way in is dropped whole (`reason="incomplete"`) rather than reported short.

pub mod archive;
pub mod window;

use std::time::Duration;

use layerguard_cloud::pipeline::{CleanParams, Cleaner};
use layerguard_cloud::{PointCloud, Profiles};
use layerguard_runtime::net::Flow;
use layerguard_runtime::{
    Deadline, Done, HasRuntime, Offered, QueueConfig, RuntimeConfig, Service, Worker,
};
use layerguard_wire::keys;
use layerguard_wire::msg::{SegmentedWindow, StageCounts};
use layerguard_wire::{now_ns, points};
use serde::Deserialize;
use tokio::sync::mpsc;

use archive::{Archive, ArchiveConfig};
use window::{Window, WindowMode, Windower};

/// Service name.
pub const NAME: &str = "cleaning";

/// Service config (`deploy/config/cleaning.toml` documents every key).
#[derive(Debug, Clone, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Shared runtime section.
    pub runtime: RuntimeConfig,
    /// How windows are cut.
    pub window: WindowMode,
    /// Filter and segmentation parameters (the same defaults as `layerguard clean`).
    pub clean: CleanParams,
    /// PCD archive.
    pub archive: ArchiveConfig,
    /// Worker queue.
    pub queue: QueueConfig,
}

impl HasRuntime for Config {
    fn runtime_mut(&mut self) -> &mut RuntimeConfig {
        &mut self.runtime
    }

    fn check(&self) -> anyhow::Result<()> {
        self.queue.check()
    }
}

/// Runs the service until shutdown.
pub async fn run(svc: Service, cfg: Config) -> anyhow::Result<()> {
    let cleaner = cfg.clean.check()?;
    let mode = cfg.window.clone().check()?;
    let archive = Archive::open(&cfg.archive)?;

    let m = &svc.metrics;
    let windows_in = m.counter("windows_total", "Windows closed.")?;
    let windows_done = m.counter("windows_cleaned_total", "Windows cleaned and published.")?;
    let dropped = m.counter_vec(
        "windows_dropped_total",
        "Windows dropped whole, by reason.",
        &["reason"],
    )?;
    let points_in = m.counter("points_in_total", "Workpiece-frame points received.")?;
    let profiles_rejected = m.counter(
        "profiles_rejected_total",
        "Profiles refused for their odometer (not finite, or an impossible jump).",
    )?;
    let points_out = m.counter("points_segmented_total", "Top-surface points published.")?;
    let clean_time = m.histogram("clean_seconds", "Time to clean one window.", &[])?;
    let deadline = Deadline::new(
        m,
        &svc.health,
        "window",
        Duration::from_millis(cfg.queue.deadline_ms),
    )?;
    let latency = m.histogram(
        "latency_seconds",
        "From the window's newest profile to its publication.",
        &[],
    )?;
    let window_points = m.gauge("window_points", "Points in the last window closed.")?;
    let empty = m.counter(
        "windows_without_surface_total",
        "Windows with no part top in view (published empty, not a failure).",
    )?;
    let archive_failed = m.counter(
        "archive_failures_total",
        "Windows not archived: the write failed (disk full, no permission); each still went on.",
    )?;
    for reason in ["behind", "incomplete", "failed"] {
        dropped.with_label_values(&[reason]);
    }

    let mut input = svc.inbox(keys::CLOUD_WORKPIECE, 4096).await?;
    let mut out = svc.outbox(keys::CLOUD_SEGMENTED, Flow::Data).await?;

    let (done_tx, mut done_rx) = mpsc::unbounded_channel::<Done<Cleaned>>();
    let cell = svc.cell.to_string();
    let worker = Worker::spawn(
        "cleaning-worker",
        cfg.queue.max_pending_windows,
        done_tx,
        |w: &Window| w.id,
        move |w| clean_window(&cleaner, archive.as_ref(), &cell, w),
    )?;
    let mut windower = Windower::new(mode);
    let mut tick = tokio::time::interval(Duration::from_millis(20));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);

    // Whether the worker thread is gone: then no window is cleaned any more, and the
    // service exits rather than look healthy (its supervisor restarts it).
    let worker_gone = std::cell::Cell::new(false);
    let hand_over = |closed: Vec<Window>| {
        for w in closed {
            windows_in.inc();
            window_points.set(w.points.len() as i64);
            if w.incomplete {
                dropped.with_label_values(&["incomplete"]).inc();
                tracing::warn!("Window {} lost a chunk on the way in; dropped whole.", w.id);
                continue;
            }
            match worker.offer(w) {
                Offered::Queued => {}
                Offered::Displaced(old) => {
                    dropped.with_label_values(&["behind"]).inc();
                    tracing::warn!(
                        "Cleaning is behind: the older window {} ({} points) dropped whole for a newer one.",
                        old.id,
                        old.points.len()
                    );
                }
                Offered::Gone(_) => worker_gone.set(true),
            }
        }
    };

    loop {
        tokio::select! {
            _ = svc.shutdown.wait() => break,
            c = input.recv() => match points::unpack_xyz(&c.points) {
                Ok(pts) => {
                    points_in.inc_by(pts.len() as u64);
                    let before = windower.rejected_profiles;
                    hand_over(windower.push(c.header.seq, &c.profiles, &pts, now_ns()));
                    let rejected = windower.rejected_profiles - before;
                    if rejected > 0 {
                        profiles_rejected.inc_by(rejected);
                        tracing::warn!(
                            "Chunk {}: {rejected} profile(s) refused for an odometer that is not finite or jumps more than {} mm.",
                            c.header.seq,
                            window::MAX_ODOMETER_STEP_MM
                        );
                    }
                }
                Err(e) => tracing::warn!("Chunk {} has a bad point array: {e}.", c.header.seq),
            },
            _ = tick.tick() => hand_over(windower.tick(now_ns())),
            Some(d) = done_rx.recv() => {
                let (mut msg, archive_error) = match d.result.map_err(anyhow::Error::msg).and_then(|r| r) {
                    Ok(cleaned) => cleaned,
                    Err(e) => {
                        dropped.with_label_values(&["failed"]).inc();
                        tracing::warn!("Window {} could not be cleaned: {e:#}", d.id);
                        continue;
                    }
                };
                msg.header = out.header(msg.header.stamp_ns);
                out.put(&msg).await?;
                windows_done.inc();
                if msg.points.is_empty() {
                    empty.inc();
                }
                points_out.inc_by(msg.counts.segmented);
                clean_time.observe(d.elapsed.as_secs_f64());
                deadline.record(msg.window, d.elapsed);
                latency.observe(now_ns().saturating_sub(msg.header.stamp_ns) as f64 * 1e-9);
                if let Some(e) = archive_error {
                    archive_failed.inc();
                    svc.health.set_note(format!("window {} was not archived: {e}", msg.window));
                }
            }
        }
        if worker_gone.get() {
            svc.health.set_problem("the cleaning worker stopped");
            anyhow::bail!("the cleaning worker stopped: no window can be cleaned");
        }
    }
    worker.join().await;
    Ok(())
}

/// A cleaned window's message, and why it was not archived if the archive's write failed.
type Cleaned = anyhow::Result<(SegmentedWindow, Option<String>)>;

/// Cleans one window into its message (the header's `seq` is set by the publisher), with why
/// it was not archived if the archive's write failed.
fn clean_window(
    cleaner: &Cleaner,
    archive: Option<&Archive>,
    cell: &str,
    w: Window,
) -> anyhow::Result<(SegmentedWindow, Option<String>)> {
    let (oldest, newest) = w.stamps();
    let odometer = w.odometer();
    let edge = w
        .leading_edge()
        .map(|e| e.map(|p| [f64::from(p.x), f64::from(p.y), f64::from(p.z)]));
    let starts: Vec<usize> = w.profiles.iter().map(|p| p.offset as usize).collect();
    let n = w.points.len();
    let cloud = PointCloud::new(w.points);
    let header = layerguard_wire::msg::Header {
        stamp_ns: newest,
        seq: 0,
    };
    let cleaned = match Profiles::new(starts, n) {
        Ok(profiles) => cleaner.clean_profiles(&cloud, &profiles),
        Err(_) => cleaner.clean(&cloud),
    };
    // What a window says before its cleaning: all of it when no part top is in view.
    let empty = SegmentedWindow {
        header,
        window: w.id,
        oldest_stamp_ns: oldest,
        odometer_mm: odometer,
        leading_edge: edge,
        plane: [0.0; 4],
        substrate: None,
        counts: StageCounts {
            input: n as u64,
            ..StageCounts::default()
        },
        clean_ms: 0.0,
        archive: None,
        points: Vec::new(),
    };
    let cleaned = match cleaned {
        Ok(c) => c,
        // No part top in view (the line past the part, out of range, the bare substrate):
        // published empty, so that the inspector says so and nobody takes the silence for
        // a dead pipeline.
        Err(e) if e.nothing_in_view() => {
            tracing::debug!("Window {} ({n} points): nothing in view: {e}.", w.id);
            return Ok((empty, None));
        }
        Err(e) => anyhow::bail!("{n} points: {e}."),
    };
    let (archived, archive_error) =
        match archive.map(|a| a.write(cell, w.id, newest, &cleaned.cloud)) {
            None => (None, None),
            Some(Ok(p)) => (Some(p.display().to_string()), None),
            Some(Err(e)) => {
                tracing::warn!("Window {} was not archived: {e}.", w.id);
                (None, Some(e.to_string()))
            }
        };
    let c = cleaned.counts;
    let msg = SegmentedWindow {
        plane: cleaned.plane.coefficients(),
        substrate: cleaned.substrate.map(|p| p.coefficients()),
        counts: StageCounts {
            input: c.input as u64,
            after_outliers: c.after_sor as u64,
            after_voxel: c.after_voxel as u64,
            segmented: c.segmented as u64,
        },
        clean_ms: cleaned.timings.total().as_secs_f32() * 1e3,
        archive: archived,
        points: points::pack_xyz(&cleaned.cloud.points),
        ..empty
    };
    Ok((msg, archive_error))
}
