//! `layerguard analyze FILE.pcd --layer-thickness T [--plane a,b,c,d] [--model PATH] [--json]`:
//! the defect identification of one raw workpiece-frame cloud, offline.
//!
//! It cleans the cloud with the defaults of `layerguard clean` (statistical outliers, voxel
//! grid, substrate removal), identifies it with the inspector's core (reference plane —
//! `--plane`, the CAD plane, or fitted from the cleaning stage's plane —, split at ±t/2,
//! DBSCAN regions, features) and classifies it with the model (default the shipped
//! `deploy/models/default.json`). `--json` prints one object: `label` (0–3), `class`,
//! `defects` (kind, centroid, points, max_deviation_mm, bbox), the plane, the stage counts
//! and the stage timings in ms. A file that cannot be read is an error (exit code 2).

use std::num::NonZeroUsize;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use layerguard_cloud::CleanParams;
use layerguard_cloud::pcd;
use layerguard_cloud::pipeline::detect_profiles;
use layerguard_geometry::Plane;
use layerguard_identify::{IdentifyParams, PlaneSource};
use layerguard_inspect::{Analyzer, Classifier};
use serde::Serialize;

/// Arguments of `layerguard analyze`.
#[derive(clap::Args)]
pub struct Args {
    /// Raw workpiece-frame cloud (PCD v0.7: ascii, binary or binary_compressed).
    input: PathBuf,
    /// Nominal layer thickness t, mm (paper Table 2: 0.2–0.3).
    #[arg(long)]
    layer_thickness: f64,
    /// Reference plane a,b,c,d of a·x + b·y + c·z + d = 0 (e.g. from the CAD model), one
    /// argument of four comma-separated numbers (`--plane 0,0,1,-10.5`, `--plane=-6e-05,0,1,-3`);
    /// without it the plane is fitted to the cleaned top.
    #[arg(long, allow_hyphen_values = true, value_parser = parse_plane)]
    plane: Option<[f64; 4]>,
    /// Model file (default: deploy/models/default.json of the project).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Print the result as one JSON object.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct Defect {
    kind: &'static str,
    centroid: [f64; 3],
    points: u32,
    max_deviation_mm: f64,
    area_mm2: f64,
    bbox: [[f64; 3]; 2],
}

#[derive(Serialize)]
struct Timings {
    read_ms: f64,
    outliers_ms: f64,
    voxel_ms: f64,
    segment_ms: f64,
    identify_ms: f64,
    classify_ms: f64,
    total_ms: f64,
}

#[derive(Serialize)]
struct Output {
    file: String,
    label: u8,
    class: &'static str,
    defects: Vec<Defect>,
    plane: [f64; 4],
    layer_thickness_mm: f64,
    model_version: String,
    counts: layerguard_cloud::pipeline::StageCounts,
    features: Vec<(&'static str, f64)>,
    timings: Timings,
}

/// `a,b,c,d`: four finite numbers.
fn parse_plane(text: &str) -> Result<[f64; 4], String> {
    let values: Vec<f64> = text
        .split(',')
        .map(|v| {
            v.trim()
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| format!("{:?} is not a finite number", v.trim()))
        })
        .collect::<Result<_, _>>()?;
    <[f64; 4]>::try_from(values)
        .map_err(|v| format!("four numbers a,b,c,d are needed, got {}", v.len()))
}

/// Runs `layerguard analyze`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let t0 = Instant::now();
    let plane = match &args.plane {
        Some(c) => Some(Plane::from_coefficients(c[0], c[1], c[2], c[3]).context("--plane")?),
        None => None,
    };
    let params = IdentifyParams::default()
        .layer_thickness(args.layer_thickness)
        .plane(if plane.is_some() {
            PlaneSource::Supplied
        } else {
            PlaneSource::Fit
        })
        .check()
        .context("invalid identification parameters")?;
    let classifier = match args.model.clone().or_else(shipped_model) {
        Some(path) => Classifier::load(&path)?,
        None => {
            eprintln!(
                "note: no model found (give --model); classifying by the located regions alone."
            );
            Classifier::Rules
        }
    };
    let analyzer = Analyzer::new(params, classifier);

    let file =
        pcd::read(&args.input).with_context(|| format!("reading {}", args.input.display()))?;
    let read_ms = ms(t0);
    // Every core for the outlier filter (the same result), and its profile path when the
    // file is organised or its point order shows a scan.
    let cleaner = CleanParams::default()
        .check()
        .context("cleaning parameters")?
        .with_threads(std::thread::available_parallelism().unwrap_or(NonZeroUsize::MIN));
    let cleaned = match file.rows.or_else(|| detect_profiles(&file.cloud.points)) {
        Some(rows) => cleaner.clean_profiles(&file.cloud, &rows),
        None => cleaner.clean(&file.cloud),
    }
    .with_context(|| format!("cleaning {}", args.input.display()))?;
    let verdict = analyzer
        .analyze(&cleaned.cloud.points, plane.or(Some(cleaned.plane)))
        .with_context(|| format!("identifying {}", args.input.display()))?;

    let id = &verdict.identification;
    let t = cleaned.timings;
    let out = Output {
        file: args.input.display().to_string(),
        label: verdict.class.label(),
        class: verdict.class.name(),
        defects: verdict
            .defects
            .iter()
            .map(|d| Defect {
                kind: if d.kind == layerguard_wire::msg::RegionKind::Bulge {
                    "bulge"
                } else {
                    "dent"
                },
                centroid: d.centroid,
                points: d.points,
                max_deviation_mm: d.max_deviation_mm,
                area_mm2: d.area_mm2,
                bbox: [d.bbox_min, d.bbox_max],
            })
            .collect(),
        plane: id.plane.coefficients(),
        layer_thickness_mm: args.layer_thickness,
        model_version: verdict.model_version.clone(),
        counts: cleaned.counts,
        features: layerguard_identify::NAMES
            .iter()
            .copied()
            .zip(id.features.0)
            .collect(),
        timings: Timings {
            read_ms,
            outliers_ms: t.sor.as_secs_f64() * 1e3,
            voxel_ms: t.voxel.as_secs_f64() * 1e3,
            segment_ms: t.segment.as_secs_f64() * 1e3,
            identify_ms: id.timings.total_ms,
            classify_ms: verdict.classify_ms,
            total_ms: ms(t0),
        },
    };
    let text = if args.json {
        serde_json::to_string_pretty(&out)? + "\n"
    } else {
        human(&out)
    };
    crate::print_stdout(&text)?;
    Ok(ExitCode::SUCCESS)
}

fn human(out: &Output) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{}: {} (label {}), model {}",
        out.file, out.class, out.label, out.model_version
    );
    let c = &out.counts;
    let _ = writeln!(
        s,
        "  {} points -> {} after outliers -> {} after voxel grid -> {} on the top surface",
        c.input, c.after_sor, c.after_voxel, c.segmented
    );
    for d in &out.defects {
        let _ = writeln!(
            s,
            "  {} at ({:.2}, {:.2}, {:.2}) mm: {} points, {:+.3} mm, {:.1} mm²",
            d.kind,
            d.centroid[0],
            d.centroid[1],
            d.centroid[2],
            d.points,
            d.max_deviation_mm,
            d.area_mm2
        );
    }
    let _ = writeln!(s, "  {:.0} ms in all", out.timings.total_ms);
    s
}

/// The model shipped with the project: `deploy/models/default.json` from the working
/// directory, else from the project the binary was built in.
fn shipped_model() -> Option<PathBuf> {
    let rel = Path::new("deploy/models/default.json");
    let from_exe = std::env::current_exe()
        .ok()
        .and_then(|e| e.ancestors().nth(3).map(|root| root.join(rel)));
    [Some(rel.to_path_buf()), from_exe]
        .into_iter()
        .flatten()
        .find(|p| p.is_file())
}

fn ms(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}
