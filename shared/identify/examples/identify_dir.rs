//! Development tool (not a test): cleans and identifies every window of a dataset directory
//! (`labels.jsonl` with `file` and `layer_thickness`), printing one JSON line per window with
//! its regions, so identification can be scored against any generator's labels.
//!
//! `cargo run --release -p layerguard-identify --example identify_dir -- DIR [--cache DIR2]`
//!
//! With `--cache`, the cleaned top and its plane are kept in `DIR2` and reused on the next run
//! (identification changes can then be tried in seconds).

use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::{Context, Result};
use layerguard_cloud::pcd::{self, Encoding};
use layerguard_cloud::{CleanParams, PointCloud};
use layerguard_geometry::Plane;
use layerguard_identify::{IdentifyParams, RegionKind, identify};

fn cleaned(dir: &Path, cache: Option<&Path>, file: &str) -> Result<(PointCloud, Plane)> {
    let cached = cache.map(|c| {
        (
            c.join(format!("{file}.top.pcd")),
            c.join(format!("{file}.plane")),
        )
    });
    if let Some((top, plane)) = &cached
        && let (Ok(p), Ok(text)) = (pcd::read(top), std::fs::read_to_string(plane))
    {
        let c: Vec<f64> = text
            .split_whitespace()
            .filter_map(|s| s.parse().ok())
            .collect();
        if c.len() == 4 {
            return Ok((p.cloud, Plane::from_coefficients(c[0], c[1], c[2], c[3])?));
        }
    }
    let path = dir.join(file);
    let f = pcd::read(&path).with_context(|| format!("reading {}", path.display()))?;
    let cleaner = CleanParams::default().check()?;
    let c = match &f.rows {
        Some(rows) => cleaner.clean_profiles(&f.cloud, rows),
        None => cleaner.clean(&f.cloud),
    }?;
    if let Some((top, plane)) = &cached {
        pcd::write(top, &c.cloud, Encoding::Binary)?;
        let k = c.plane.coefficients();
        std::fs::write(plane, format!("{} {} {} {}", k[0], k[1], k[2], k[3]))?;
    }
    Ok((c.cloud, c.plane))
}

fn one(
    dir: &Path,
    cache: Option<&Path>,
    file: &str,
    t: f64,
    base: &IdentifyParams,
) -> Result<serde_json::Value> {
    let (top, plane) = cleaned(dir, cache, file)?;
    let params = base.layer_thickness(t).check()?;
    let id = identify(&top.points, Some(plane), &params)?;
    let regions: Vec<serde_json::Value> = id
        .regions
        .iter()
        .filter(|r| r.kind != RegionKind::Flat)
        .map(|r| {
            serde_json::json!({
                "kind": r.kind, "speck": r.speck, "points": r.points,
                "centroid": [r.centroid.x, r.centroid.y, r.centroid.z],
                "peak": r.peak_deviation_mm, "area": r.area_mm2,
            })
        })
        .collect();
    Ok(
        serde_json::json!({"file": file, "plane": id.plane.coefficients(), "split": id.split,
        "regions": regions, "features": id.features.values().to_vec()}),
    )
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let dir = PathBuf::from(
        args.first()
            .context("usage: identify_dir DIR [--cache DIR2]")?,
    );
    let cache = args
        .iter()
        .position(|a| a == "--cache")
        .and_then(|i| args.get(i + 1))
        .map(PathBuf::from);
    if let Some(c) = &cache {
        std::fs::create_dir_all(c)?;
    }
    // `--params 'min_peak_layers = 0.6'`: identification parameters as a TOML table.
    let base: IdentifyParams = match args.iter().position(|a| a == "--params") {
        Some(i) => toml::from_str(args.get(i + 1).context("--params TOML")?)?,
        None => IdentifyParams::default(),
    };
    let mut windows = Vec::new();
    for line in std::io::BufReader::new(std::fs::File::open(dir.join("labels.jsonl"))?).lines() {
        let v: serde_json::Value = serde_json::from_str(&line?)?;
        let file = v["file"].as_str().context("file")?.to_string();
        windows.push((
            file,
            v["layer_thickness"].as_f64().context("layer_thickness")?,
        ));
    }
    let next = AtomicUsize::new(0);
    let out: Mutex<Vec<Option<String>>> = Mutex::new(vec![None; windows.len()]);
    std::thread::scope(|s| {
        for _ in 0..2 {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some((file, t)) = windows.get(i) else {
                        break;
                    };
                    let line = match one(&dir, cache.as_deref(), file, *t, &base) {
                        Ok(v) => v.to_string(),
                        Err(e) => {
                            serde_json::json!({"file": file, "error": format!("{e:#}")}).to_string()
                        }
                    };
                    if let Ok(mut o) = out.lock() {
                        o[i] = Some(line);
                    }
                }
            });
        }
    });
    for line in out
        .into_inner()
        .map_err(|_| anyhow::anyhow!("poisoned"))?
        .into_iter()
        .flatten()
    {
        println!("{line}");
    }
    Ok(())
}
