//! layerguard-inspector: the paper's Subprocess 3 as a service. For each segmented window
//! it fits the reference plane, splits the points at ±t/2, clusters them with DBSCAN,
//! computes the features, classifies the window into none / bulge / dent / wavy and
//! publishes a defect report with the located regions.
//!
//! The synchronous core is `layerguard-inspect` ([`Analyzer`]), which `layerguard analyze`
//! runs too. [`run`] is the service: analysis runs on a worker thread
//! ([`layerguard_runtime::Worker`]) with `max_pending_windows` queued at most. When the
//! queue is full, the oldest waiting window is dropped for the arriving one and counted
//! (`windows_dropped_total{reason="behind"}`): the newest window says what the head is over
//! now, and overlaps the dropped one.

use std::path::PathBuf;

use layerguard_geometry::Plane;
use layerguard_identify::IdentifyParams;
use layerguard_inspect::{Analyzer, Classifier, Verdict};
use layerguard_runtime::net::Flow;
use layerguard_runtime::{
    Deadline, Done, HasRuntime, Offered, QueueConfig, RuntimeConfig, Service, Worker,
};
use layerguard_wire::keys;
use layerguard_wire::msg::{DefectReport, SegmentedWindow};
use layerguard_wire::{now_ns, points};
use serde::Deserialize;
use tokio::sync::mpsc;

/// Service name.
pub const NAME: &str = "inspector";

/// A region within this distance of the window's newest laser line may be cut off by the
/// window, mm: DBSCAN's radius and a voxel, with room to spare.
pub const TRUNCATION_MARGIN_MM: f64 = 0.5;

/// Service config (`deploy/config/inspector.toml` documents every key).
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Shared runtime section.
    pub runtime: RuntimeConfig,
    /// Identification parameters (layer thickness, plane source, DBSCAN).
    pub identify: IdentifyParams,
    /// Model file; `None` classifies by the located regions alone.
    pub model: Option<PathBuf>,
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

/// A window and its verdict: `Ok(None)` when it held no part top, nothing to judge.
struct Judged {
    window: SegmentedWindow,
    verdict: Result<Option<Verdict>, String>,
}

/// Judges one window.
fn judge(analyzer: &Analyzer, window: SegmentedWindow) -> Judged {
    let verdict = if window.points.is_empty() {
        Ok(None)
    } else {
        points::unpack_xyz(&window.points)
            .map_err(|e| e.to_string())
            .and_then(|pts| {
                let plane = Plane::try_from(window.plane).ok();
                analyzer
                    .analyze(&pts, plane)
                    .map(Some)
                    .map_err(|e| e.to_string())
            })
    };
    Judged { window, verdict }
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

    let mut input = svc.inbox(keys::CLOUD_SEGMENTED, 16).await?;
    let mut out = svc.outbox(keys::DEFECT_REPORT, Flow::Data).await?;
    let deadline = Deadline::new(
        m,
        &svc.health,
        "window",
        std::time::Duration::from_millis(cfg.queue.deadline_ms),
    )?;
    let (done_tx, mut done_rx) = mpsc::unbounded_channel::<Done<Judged>>();
    let worker = Worker::spawn(
        "inspector-worker",
        cfg.queue.max_pending_windows,
        done_tx,
        |w: &SegmentedWindow| w.window,
        move |w| judge(&analyzer, w),
    )?;
    let thickness = cfg.identify.layer_thickness_mm;

    loop {
        tokio::select! {
            _ = svc.shutdown.wait() => break,
            w = input.recv() => match worker.offer(w) {
                Offered::Queued => {}
                Offered::Displaced(old) => {
                    dropped.with_label_values(&["behind"]).inc();
                    tracing::warn!("The inspector is behind: the older window {} dropped for a newer one.", old.window);
                }
                Offered::Gone(_) => {
                    svc.health.set_problem("the analysis worker stopped");
                    anyhow::bail!("the analysis worker stopped: no window can be judged");
                }
            },
            Some(d) = done_rx.recv() => {
                deadline.record(d.id, d.elapsed);
                let elapsed_ms = d.elapsed.as_secs_f64() * 1e3;
                let j = match d.result {
                    Ok(j) => j,
                    Err(panic) => {
                        dropped.with_label_values(&["failed"]).inc();
                        tracing::warn!("Window {} was not judged: the analysis panicked: {panic}", d.id);
                        continue;
                    }
                };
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
                            identify_ms: elapsed_ms as f32,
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
                    layerguard_inspect::mark_truncated(&mut verdict.defects, edge, TRUNCATION_MARGIN_MM);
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
                    identify_ms: elapsed_ms as f32,
                    surface_points: u32::try_from(j.window.counts.segmented).unwrap_or(u32::MAX),
                };
                out.put(&report).await?;
                reports.with_label_values(&[report.class.name()]).inc();
                identify_time.observe(elapsed_ms * 1e-3);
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
    worker.join().await;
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
