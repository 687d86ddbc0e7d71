//! layerguard-inspector: the paper's Subprocess 3 as a service. For each segmented window
//! it fits the reference plane, splits the points at ±t/2, clusters them with DBSCAN,
//! computes the features, classifies the window into none / bulge / dent / wavy and
//! publishes a defect report with the located regions.
//!
//! Layout:
//! - [`analysis`]: the synchronous core ([`analysis::Analyzer`]), also used by
//!   `layerguard analyze`.
//! - [`run`]: the service; analysis runs on a worker thread with `max_pending_windows`
//!   queued at most. When the queue is full the arriving window is dropped and counted
//!   (`windows_dropped_total{reason="behind"}`); the queued ones are judged in order, so
//!   what was accepted is never skipped, and the next hop's window, which overlaps the
//!   dropped one, is taken as soon as there is room.

pub mod analysis;

use std::path::PathBuf;
use std::sync::mpsc::{SyncSender, TrySendError, sync_channel};

use layerguard_geometry::Plane;
use layerguard_identify::IdentifyParams;
use layerguard_runtime::net::Flow;
use layerguard_runtime::{Deadline, HasRuntime, Inbox, Outbox, RuntimeConfig, Service};
use layerguard_wire::msg::{DefectReport, SegmentedWindow};
use layerguard_wire::{now_ns, points};
use serde::Deserialize;
use tokio::sync::mpsc;

use analysis::{Analyzer, Classifier, Verdict};

/// Service name.
pub const NAME: &str = "inspector";

/// A region within this distance of the window's newest laser line may be cut off by the
/// window, mm: DBSCAN's radius and a voxel, with room to spare.
pub const TRUNCATION_MARGIN_MM: f64 = 0.5;

/// Service config (`deploy/config/inspector.toml` documents every key).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Shared runtime section.
    pub runtime: RuntimeConfig,
    /// Identification parameters (layer thickness, plane source, DBSCAN).
    pub identify: IdentifyParams,
    /// Model file; `None` classifies by the located regions alone.
    pub model: Option<PathBuf>,
    /// Windows that may wait for the worker (default 2).
    pub max_pending_windows: usize,
    /// A window judged later than this after the worker took it is counted
    /// (`windows_over_deadline_total`) and named in `/health`, ms (default 1000).
    pub deadline_ms: u64,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            runtime: RuntimeConfig::default(),
            identify: IdentifyParams::default(),
            model: None,
            max_pending_windows: 2,
            deadline_ms: 1000,
        }
    }
}

impl HasRuntime for Config {
    fn runtime_mut(&mut self) -> &mut RuntimeConfig {
        &mut self.runtime
    }

    fn check(&self) -> anyhow::Result<()> {
        anyhow::ensure!(self.deadline_ms > 0, "deadline_ms must be above 0");
        Ok(())
    }
}

struct Judged {
    window: SegmentedWindow,
    /// `Ok(None)`: the window held no part top, nothing to judge.
    verdict: Result<Option<Verdict>, String>,
    elapsed_ms: f64,
}

/// Runs the service until shutdown.
pub async fn run(svc: Service, cfg: Config) -> anyhow::Result<()> {
    let params = cfg.identify.check()?;
    let classifier = match &cfg.model {
        Some(path) => Classifier::load(path)?,
        None => {
            tracing::warn!(
                "No model configured: windows are classified by their located regions alone."
            );
            Classifier::Rules
        }
    };
    let analyzer = Analyzer::new(params, classifier);
    let model_version = analyzer.model_version();
    tracing::info!("Classifying with model {model_version}.");

    let m = &svc.metrics;
    let reports = m.counter_vec(
        "reports_total",
        "Defect reports published, by class.",
        &["class"],
    )?;
    let dropped = m.counter_vec(
        "windows_dropped_total",
        "Windows not judged, by reason.",
        &["reason"],
    )?;
    let regions = m.counter_vec(
        "regions_total",
        "Defect regions located, by kind.",
        &["kind"],
    )?;
    let identify_time = m.histogram(
        "identify_seconds",
        "Time to identify and classify one window.",
        &[],
    )?;
    let latency = m.histogram(
        "latency_seconds",
        "End-to-end latency: from the window's newest profile to its defect report.",
        &[],
    )?;
    let layer = m.gauge("layer", "Layer of the last window judged.")?;
    let no_surface = m.counter(
        "windows_without_surface_total",
        "Windows with no part top in view, reported as such and not judged.",
    )?;
    for class in ["none", "bulge", "dent", "wavy"] {
        reports.with_label_values(&[class]);
    }
    for reason in ["behind", "failed"] {
        dropped.with_label_values(&[reason]);
    }

    let mut input = Inbox::<SegmentedWindow>::declare(
        &svc.session,
        svc.cell.cloud_segmented(),
        16,
        m,
        "cloud_segmented",
    )
    .await?;
    let mut out = Outbox::<DefectReport>::declare(
        &svc.session,
        svc.cell.defect_report(),
        Flow::Data,
        m,
        "defect_report",
    )
    .await?;
    let deadline = Deadline::new(
        m,
        &svc.health,
        "window",
        std::time::Duration::from_millis(cfg.deadline_ms),
    )?;
    let (done_tx, mut done_rx) = mpsc::unbounded_channel::<Judged>();
    let (work_tx, worker) = spawn_worker(analyzer, cfg.max_pending_windows, done_tx)?;
    let thickness = cfg.identify.layer_thickness_mm;

    loop {
        tokio::select! {
            _ = svc.shutdown.wait() => break,
            w = input.recv() => match work_tx.try_send(w) {
                Ok(()) => {}
                Err(TrySendError::Full(w)) => {
                    dropped.with_label_values(&["behind"]).inc();
                    tracing::warn!("The inspector is behind: window {} dropped.", w.window);
                }
                Err(TrySendError::Disconnected(_)) => {
                    svc.health.set_problem("the analysis worker stopped");
                    anyhow::bail!("the analysis worker stopped: no window can be judged");
                }
            },
            Some(j) = done_rx.recv() => {
                deadline.record(j.window.window, std::time::Duration::from_secs_f64(j.elapsed_ms * 1e-3));
                let verdict = match j.verdict {
                    Ok(Some(v)) => v,
                    Ok(None) => {
                        // Nothing in view (the line past the part): said so, so that
                        // alerting knows the pipeline is alive and what it saw.
                        let report = DefectReport {
                            header: out.header(j.window.header.stamp_ns),
                            window: j.window.window,
                            oldest_stamp_ns: j.window.oldest_stamp_ns,
                            class: layerguard_wire::msg::DefectClass::None,
                            regions: Vec::new(),
                            plane: [0.0; 4],
                            layer: 0,
                            model_version: model_version.clone(),
                            identify_ms: j.elapsed_ms as f32,
                            surface_points: 0,
                        };
                        out.put(&report).await?;
                        no_surface.inc();
                        continue;
                    }
                    Err(e) => {
                        dropped.with_label_values(&["failed"]).inc();
                        tracing::warn!("Window {} was not judged: {e}", j.window.window);
                        continue;
                    }
                };
                let mut verdict = verdict;
                if let Some(edge) = &j.window.leading_edge {
                    analysis::mark_truncated(&mut verdict.defects, edge, TRUNCATION_MARGIN_MM);
                }
                let plane = verdict.identification.plane;
                let layer_no = layer_number(&plane, j.window.substrate, thickness);
                layer.set(i64::from(layer_no));
                for d in &verdict.defects {
                    regions.with_label_values(&[if d.kind == layerguard_wire::msg::RegionKind::Bulge { "bulge" } else { "dent" }]).inc();
                }
                let report = DefectReport {
                    header: out.header(j.window.header.stamp_ns),
                    window: j.window.window,
                    oldest_stamp_ns: j.window.oldest_stamp_ns,
                    class: verdict.class,
                    regions: verdict.defects,
                    plane: plane.coefficients(),
                    layer: layer_no,
                    model_version: verdict.model_version,
                    identify_ms: j.elapsed_ms as f32,
                    surface_points: u32::try_from(j.window.counts.segmented).unwrap_or(u32::MAX),
                };
                out.put(&report).await?;
                reports.with_label_values(&[report.class.name()]).inc();
                identify_time.observe(j.elapsed_ms * 1e-3);
                latency.observe(now_ns().saturating_sub(report.header.stamp_ns) as f64 * 1e-9);
                if report.class != layerguard_wire::msg::DefectClass::None {
                    tracing::info!(
                        "Window {} is {} ({} regions, layer {}).",
                        report.window, report.class.name(), report.regions.len(), report.layer
                    );
                }
            }
        }
    }
    drop(work_tx);
    let _ = tokio::task::spawn_blocking(move || worker.join()).await;
    Ok(())
}

/// Layer number: the top plane's height over the substrate (the substrate plane when the
/// window saw it, else `z = 0`) in layers, at the plane's point nearest the origin.
fn layer_number(top: &Plane, substrate: Option<[f64; 4]>, thickness: f64) -> u32 {
    let origin_on_top = -top.coefficients()[3] * top.normal();
    let height = match substrate.and_then(|c| Plane::try_from(c).ok()) {
        Some(s) => s
            .facing_up()
            .signed_distance(&nalgebra::Point3::from(origin_on_top)),
        None => origin_on_top.z,
    };
    (height / thickness).round().clamp(0.0, f64::from(u32::MAX)) as u32
}

fn spawn_worker(
    analyzer: Analyzer,
    capacity: usize,
    done: mpsc::UnboundedSender<Judged>,
) -> std::io::Result<(SyncSender<SegmentedWindow>, std::thread::JoinHandle<()>)> {
    let (tx, rx) = sync_channel::<SegmentedWindow>(capacity.max(1));
    let handle = std::thread::Builder::new()
        .name("inspector-worker".into())
        .spawn(move || {
            for window in rx {
                let t = std::time::Instant::now();
                // A panic in the analysis (a bug some window finds) loses that window,
                // counted as failed, and not the worker.
                let verdict = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    if window.points.is_empty() {
                        return Ok(None);
                    }
                    points::unpack_xyz(&window.points)
                        .map_err(|e| e.to_string())
                        .and_then(|pts| {
                            let plane = Plane::try_from(window.plane).ok();
                            analyzer
                                .analyze(&pts, plane)
                                .map(Some)
                                .map_err(|e| e.to_string())
                        })
                }))
                .unwrap_or_else(|p| {
                    Err(format!(
                        "the analysis panicked: {}",
                        layerguard_runtime::service::panic_message(&*p)
                    ))
                });
                let judged = Judged {
                    window,
                    verdict,
                    elapsed_ms: t.elapsed().as_secs_f64() * 1e3,
                };
                if done.send(judged).is_err() {
                    return;
                }
            }
        })?;
    Ok((tx, handle))
}

#[cfg(test)]
mod config_file_tests {
    use super::*;

    #[test]
    fn the_shipped_config_file_parses() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../deploy/config/inspector.toml");
        let cfg: Config = layerguard_runtime::load_toml(Some(&path)).expect("deploy config parses");
        assert_eq!(cfg.runtime.cell, "cell-1");
    }
}
