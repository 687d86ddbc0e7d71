//! The offline jobs of the `layerguard` command, as a user runs them: a generated dataset
//! is analysed window by window into its own classes; a truncated file is a clear error
//! with exit code 2; `clean` keeps its JSON contract; `train` writes a model that
//! `analyze` then uses.

use std::path::Path;
use std::process::{Command, Output};

use layerguard_tests::{bin, workspace_root};
use serde_json::Value;

fn layerguard(args: &[&str]) -> anyhow::Result<Output> {
    Ok(Command::new(bin("layerguard"))
        .args(args)
        .current_dir(workspace_root())
        .output()?)
}

fn dataset(dir: &Path, n: usize, seed: u64) -> anyhow::Result<Vec<Value>> {
    let out = layerguard(&[
        "dataset",
        "--out",
        &dir.display().to_string(),
        "--n",
        &n.to_string(),
        "--seed",
        &seed.to_string(),
        // The ranges the shipped model was trained on (the default is now `broad`).
        "--ranges",
        "standard",
    ])?;
    anyhow::ensure!(
        out.status.success(),
        "dataset failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let labels = std::fs::read_to_string(dir.join("labels.jsonl"))?;
    Ok(labels
        .lines()
        .map(serde_json::from_str)
        .collect::<Result<_, _>>()?)
}

#[test]
fn analyze_gives_each_generated_window_its_class() -> anyhow::Result<()> {
    let tmp = tempfile::tempdir()?;
    let dir = tmp.path().join("ds");
    let labels = dataset(&dir, 8, 11)?;
    for l in &labels {
        let file = dir.join(l["file"].as_str().unwrap_or_default());
        let t = l["layer_thickness"].as_f64().unwrap_or(0.25).to_string();
        let out = layerguard(&[
            "analyze",
            &file.display().to_string(),
            "--layer-thickness",
            &t,
            "--json",
        ])?;
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: Value = serde_json::from_slice(&out.stdout)?;
        assert_eq!(
            v["class"],
            l["class"],
            "{} (label {}): {v}",
            file.display(),
            l["label"]
        );
        assert_eq!(v["label"], l["label"]);
        // Every true defect is matched by a found region of its kind within 2 mm.
        for truth in l["defects"].as_array().into_iter().flatten() {
            let (tx, ty) = (
                truth["centre"][0].as_f64().unwrap_or(f64::NAN),
                truth["centre"][1].as_f64().unwrap_or(f64::NAN),
            );
            let kind = if truth["peak_deviation"].as_f64().unwrap_or(0.0) > 0.0 {
                "bulge"
            } else {
                "dent"
            };
            let matched = v["defects"].as_array().into_iter().flatten().any(|d| {
                let (x, y) = (
                    d["centroid"][0].as_f64().unwrap_or(f64::NAN),
                    d["centroid"][1].as_f64().unwrap_or(f64::NAN),
                );
                d["kind"] == kind && (x - tx).hypot(y - ty) < 2.0
            });
            if l["class"] != "wavy" {
                assert!(
                    matched,
                    "no {kind} found within 2 mm of ({tx:.2}, {ty:.2}) in {}: {v}",
                    file.display()
                );
            }
        }
        for key in [
            "read_ms",
            "outliers_ms",
            "voxel_ms",
            "segment_ms",
            "identify_ms",
            "classify_ms",
            "total_ms",
        ] {
            assert!(
                v["timings"][key].as_f64().is_some(),
                "timing {key} missing: {v}"
            );
        }
    }
    Ok(())
}

#[test]
fn a_truncated_pcd_is_a_clear_error_with_exit_code_2() -> anyhow::Result<()> {
    let tmp = tempfile::tempdir()?;
    let dir = tmp.path().join("ds");
    dataset(&dir, 1, 3)?;
    let full = std::fs::read(dir.join("window_00000.pcd"))?;
    let cut = tmp.path().join("cut.pcd");
    std::fs::write(&cut, &full[..full.len() / 2])?;
    let out = layerguard(&[
        "analyze",
        &cut.display().to_string(),
        "--layer-thickness",
        "0.25",
        "--json",
    ])?;
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("truncated") && err.contains("cut.pcd"),
        "{err}"
    );
    assert!(out.stdout.is_empty());
    let out = layerguard(&["analyze", "/nonexistent.pcd", "--layer-thickness", "0.25"])?;
    assert_eq!(out.status.code(), Some(2));
    Ok(())
}

#[test]
fn analyze_takes_the_plane_as_four_comma_separated_numbers() -> anyhow::Result<()> {
    let tmp = tempfile::tempdir()?;
    let dir = tmp.path().join("ds");
    let labels = dataset(&dir, 1, 5)?;
    let file = dir.join("window_00000.pcd").display().to_string();
    let top = labels[0]["top_z"].as_f64().unwrap_or(10.0);
    // The documented form, and a small negative coefficient in exponent form.
    for plane in [format!("0,0,1,{}", -top), format!("-6e-05,0,1,{}", -top)] {
        let out = layerguard(&[
            "analyze",
            &file,
            "--layer-thickness",
            "0.25",
            "--plane",
            &plane,
            "--json",
        ])?;
        assert!(
            out.status.success(),
            "--plane {plane}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: Value = serde_json::from_slice(&out.stdout)?;
        let d = v["plane"][3].as_f64().unwrap_or(f64::NAN);
        assert!((d + top).abs() < 1e-6, "--plane {plane} not used: {v}");
    }
    for bad in ["0,0,1", "0,0,1,x", "0,0,1,inf"] {
        let out = layerguard(&[
            "analyze",
            &file,
            "--layer-thickness",
            "0.25",
            "--plane",
            bad,
        ])?;
        assert_eq!(out.status.code(), Some(2), "--plane {bad} must be refused");
    }
    Ok(())
}

#[test]
fn clean_writes_the_top_surface_and_reports_each_stage() -> anyhow::Result<()> {
    let tmp = tempfile::tempdir()?;
    let dir = tmp.path().join("ds");
    dataset(&dir, 2, 4)?;
    let out_pcd = tmp.path().join("top.pcd");
    let out = layerguard(&[
        "clean",
        &dir.join("window_00001.pcd").display().to_string(),
        "-o",
        &out_pcd.display().to_string(),
        "--sor-k",
        "12",
        "--sor-std",
        "1.5",
        "--voxel",
        "0.15",
        "--ransac-threshold",
        "0.1",
        "--ransac-iterations",
        "500",
        "--seed",
        "7",
        "--json",
    ])?;
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout)?;
    let text = v.to_string();
    let stages = v["stages"].as_array().cloned().unwrap_or_default();
    let names: Vec<&str> = stages.iter().filter_map(|s| s["stage"].as_str()).collect();
    assert_eq!(
        names,
        ["statistical_outlier_removal", "voxel_grid", "segmentation"],
        "{text}"
    );
    for pair in stages.windows(2) {
        assert_eq!(
            pair[0]["points_out"], pair[1]["points_in"],
            "stages chain: {text}"
        );
    }
    let (first_in, last_out) = (
        stages[0]["points_in"].as_u64().unwrap_or(0),
        stages[2]["points_out"].as_u64().unwrap_or(0),
    );
    assert!(first_in > last_out && last_out > 0, "{text}");
    assert_eq!(v["params"]["sor_k"], 12, "flags are used: {text}");
    assert!(
        v["plane"].as_array().is_some_and(|p| p.len() == 4),
        "{text}"
    );
    let pcd = std::fs::read_to_string(&out_pcd)?;
    assert!(
        pcd.contains("DATA ascii") && pcd.contains(&format!("POINTS {last_out}")),
        "{}",
        &pcd[..200.min(pcd.len())]
    );
    Ok(())
}

#[test]
fn train_writes_a_model_that_analyze_uses() -> anyhow::Result<()> {
    let tmp = tempfile::tempdir()?;
    let dir = tmp.path().join("ds");
    let labels = dataset(&dir, 24, 21)?;
    let model = tmp.path().join("model.json");
    let out = layerguard(&[
        "train",
        "--data",
        &dir.display().to_string(),
        "--out",
        &model.display().to_string(),
        "--seed",
        "3",
        "--folds",
        "3",
        "--only",
        "knn,dt,nb",
    ])?;
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("KNN") && stdout.contains("DT"),
        "the comparison table: {stdout}"
    );
    let m: Value = serde_json::from_str(&std::fs::read_to_string(&model)?)?;
    assert_eq!(m["format_version"], 1);
    assert!(m["features"].as_array().is_some_and(|f| !f.is_empty()));
    let first = &labels[1];
    let out = layerguard(&[
        "analyze",
        &dir.join(first["file"].as_str().unwrap_or_default())
            .display()
            .to_string(),
        "--layer-thickness",
        &first["layer_thickness"]
            .as_f64()
            .unwrap_or(0.25)
            .to_string(),
        "--model",
        &model.display().to_string(),
        "--json",
    ])?;
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout)?;
    assert_eq!(v["model_version"], m["model_version"]);
    Ok(())
}
