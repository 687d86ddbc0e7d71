//! `layerguard clean IN.pcd -o OUT.pcd`: the cleaning of one window, offline.
//!
//! Reads a raw workpiece-frame PCD cloud, runs [`layerguard_cloud::clean`] (statistical
//! outlier removal, voxel grid, segmentation of the top surface) and writes the segmented
//! top as PCD (ascii as in the paper, or `--binary`). The profile path of the outlier
//! filter (the same result) is taken for an organised file (HEIGHT > 1, one profile per
//! row), for `--profile-width N`, and for a file whose point order shows it was written
//! profile by profile ([`detect_profiles`]). The filter runs on every core (`--threads`
//! to choose). `--json` prints the points after each stage, the planes found, the stage
//! timings and how the profile layout was found.

use std::io::Write;
use std::num::NonZeroUsize;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use layerguard_cloud::pcd::{self, Encoding};
use layerguard_cloud::pipeline::detect_profiles;
use layerguard_cloud::{CleanParams, Profiles};

/// Arguments of `layerguard clean`.
#[derive(clap::Args)]
pub struct Args {
    /// Raw workpiece-frame cloud (PCD v0.7: ascii, binary or binary_compressed).
    input: PathBuf,
    /// Where to write the segmented top surface.
    #[arg(short, long)]
    output: PathBuf,
    /// Neighbours of the statistical outlier filter (PCL mean_k).
    #[arg(long, default_value_t = CleanParams::default().sor_k)]
    sor_k: usize,
    /// Standard deviation multiplier of the statistical outlier filter.
    #[arg(long, default_value_t = CleanParams::default().sor_std)]
    sor_std: f64,
    /// Voxel leaf size, mm.
    #[arg(long, default_value_t = CleanParams::default().voxel)]
    voxel: f32,
    /// RANSAC inlier distance, mm.
    #[arg(long, default_value_t = CleanParams::default().ransac_threshold)]
    ransac_threshold: f64,
    /// RANSAC iteration cap.
    #[arg(long, default_value_t = CleanParams::default().ransac_iterations)]
    ransac_iterations: usize,
    /// RANSAC seed.
    #[arg(long, default_value_t = CleanParams::default().seed)]
    seed: u64,
    /// Points per profile of an unorganised file written profile by profile (found from
    /// the point order without it).
    #[arg(long)]
    profile_width: Option<usize>,
    /// Threads of the outlier filter (default: every core; the result is the same).
    #[arg(long)]
    threads: Option<NonZeroUsize>,
    /// Write the output as binary PCD instead of ascii.
    #[arg(long)]
    binary: bool,
    /// Print counts, planes and timings as JSON on stdout.
    #[arg(long)]
    json: bool,
}

/// Runs `layerguard clean`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let params = CleanParams {
        sor_k: args.sor_k,
        sor_std: args.sor_std,
        voxel: args.voxel,
        ransac_threshold: args.ransac_threshold,
        ransac_iterations: args.ransac_iterations,
        seed: args.seed,
        ..CleanParams::default()
    };
    let threads = args
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().unwrap_or(NonZeroUsize::MIN));
    let cleaner = params
        .check()
        .context("invalid cleaning parameters")?
        .with_threads(threads);
    let file =
        pcd::read(&args.input).with_context(|| format!("reading {}", args.input.display()))?;
    let cloud = &file.cloud;
    let (profiles, layout) = match (args.profile_width, file.rows) {
        (Some(w), _) => {
            anyhow::ensure!(
                w > 0 && file.skipped_non_finite == 0 && cloud.len() % w == 0,
                "--profile-width {w}: the {} points (and {} skipped as non-finite) are not whole profiles of {w}",
                cloud.len(),
                file.skipped_non_finite
            );
            (
                Some(Profiles::uniform(w, cloud.len() / w)),
                "--profile-width",
            )
        }
        (None, Some(rows)) => (Some(rows), "organised file"),
        (None, None) => match detect_profiles(&cloud.points) {
            Some(found) => (Some(found), "point order"),
            None => (None, "none"),
        },
    };
    let cleaned = match &profiles {
        Some(p) => cleaner.clean_profiles(cloud, p),
        None => cleaner.clean(cloud),
    }
    .with_context(|| format!("cleaning {}", args.input.display()))?;
    let encoding = if args.binary {
        Encoding::Binary
    } else {
        Encoding::Ascii
    };
    pcd::write(&args.output, &cleaned.cloud, encoding)
        .with_context(|| format!("writing {}", args.output.display()))?;
    if args.json {
        let c = cleaned.counts;
        let t = cleaned.timings;
        let report = serde_json::json!({
            "input": args.input,
            "output": args.output,
            "skipped_non_finite": file.skipped_non_finite,
            "profile_path": profiles.is_some(),
            "profile_layout": layout,
            "profiles": profiles.as_ref().map(Profiles::count),
            "threads": threads,
            "params": params,
            "stages": [
                { "stage": "statistical_outlier_removal", "points_in": c.input, "points_out": c.after_sor, "seconds": t.sor.as_secs_f64() },
                { "stage": "voxel_grid", "points_in": c.after_sor, "points_out": c.after_voxel, "seconds": t.voxel.as_secs_f64() },
                { "stage": "segmentation", "points_in": c.after_voxel, "points_out": c.segmented, "seconds": t.segment.as_secs_f64() },
            ],
            "plane": cleaned.plane.coefficients(),
            "substrate": cleaned.substrate.map(|s| s.coefficients()),
            "total_seconds": t.total().as_secs_f64(),
        });
        // A closed pipe (`| head`) is an error to report, not a panic.
        writeln!(
            std::io::stdout().lock(),
            "{}",
            serde_json::to_string_pretty(&report)?
        )
        .context("writing the JSON report")?;
    } else {
        eprintln!(
            "{} -> {} points ({} after outlier removal, {} after voxel grid) in {:.3} s; written to {}",
            cleaned.counts.input,
            cleaned.counts.segmented,
            cleaned.counts.after_sor,
            cleaned.counts.after_voxel,
            cleaned.timings.total().as_secs_f64(),
            args.output.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}
