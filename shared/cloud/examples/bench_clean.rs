//! Times the cleaning stages on one PCD file and prints one JSON object.
//!
//! Usage: `cargo run --release -p layerguard-cloud --example bench_clean -- IN.pcd
//! [--profile-width N] [--general] [--kdtree] [--threads N] [--sor-k K] [--sor-std S]
//! [--voxel L] [--ransac-threshold T] [--ransac-iterations N] [--seed N]`
//!
//! Stages, each timed alone on the previous stage's output: statistical outlier removal
//! (the profile path when `--profile-width` is given or the point order shows a scan,
//! `layout` says which, else the general path; with `--general` the general path too,
//! `sor_general`, and with `--kdtree` the kiddo k-d tree, `sor_kdtree`), voxel grid, one
//! RANSAC plane (what PCL's and Open3D's plane segmentation do), and our whole
//! segmentation. The outlier filter runs on `--threads` threads (default 1). File
//! reading is not timed. Each stage reports its wall-clock `seconds` and, on Linux,
//! `cpu_seconds`: the time this thread actually ran, which other processes on a shared
//! machine inflate far less (with several threads, only the calling thread's share).

use std::num::NonZeroUsize;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use layerguard_cloud::neighbours::mean_distances_kdtree;
use layerguard_cloud::pipeline::detect_profiles;
use layerguard_cloud::ransac::RansacPlane;
use layerguard_cloud::sor::Sor;
use layerguard_cloud::voxel::VoxelGrid;
use layerguard_cloud::{CleanParams, Profiles, pcd};

/// CPU time this thread has run so far, from Linux's schedstat (`None` elsewhere).
fn cpu_time() -> Option<Duration> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    Some(Duration::from_nanos(
        s.split_whitespace().next()?.parse().ok()?,
    ))
}

/// Wall clock and thread CPU time since a start.
struct Clock(Instant, Option<Duration>);

impl Clock {
    fn start() -> Self {
        Self(Instant::now(), cpu_time())
    }

    fn json(&self, points: usize) -> serde_json::Value {
        let cpu = self.1.zip(cpu_time()).map(|(a, b)| (b - a).as_secs_f64());
        serde_json::json!({
            "seconds": self.0.elapsed().as_secs_f64(),
            "cpu_seconds": cpu,
            "points": points,
        })
    }
}

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let mut input: Option<PathBuf> = None;
    let mut width: Option<usize> = None;
    let (mut general, mut kdtree) = (false, false);
    let mut threads = NonZeroUsize::MIN;
    let mut p = CleanParams::default();
    while let Some(a) = args.next() {
        let mut value = |name: &str| args.next().with_context(|| format!("{name} needs a value"));
        match a.as_str() {
            "--profile-width" => width = Some(value("--profile-width")?.parse()?),
            "--general" => general = true,
            "--kdtree" => kdtree = true,
            "--threads" => threads = value("--threads")?.parse()?,
            "--sor-k" => p.sor_k = value("--sor-k")?.parse()?,
            "--sor-std" => p.sor_std = value("--sor-std")?.parse()?,
            "--voxel" => p.voxel = value("--voxel")?.parse()?,
            "--ransac-threshold" => p.ransac_threshold = value("--ransac-threshold")?.parse()?,
            "--ransac-iterations" => p.ransac_iterations = value("--ransac-iterations")?.parse()?,
            "--seed" => p.seed = value("--seed")?.parse()?,
            _ => input = Some(PathBuf::from(a)),
        }
    }
    let input = input.context(
        "usage: bench_clean IN.pcd [--profile-width N] [--general] [--kdtree] [--threads N] [params]",
    )?;
    let cloud = pcd::read(&input)
        .with_context(|| format!("reading {}", input.display()))?
        .cloud;
    let cleaner = p.check()?.with_threads(threads);
    let sor = Sor::params()
        .k(p.sor_k)
        .std_mul(p.sor_std)
        .threads(threads)
        .check()?;
    let mut out = serde_json::Map::new();
    out.insert("input".into(), cloud.len().into());

    let (layout, how) = match width {
        Some(w) => {
            anyhow::ensure!(
                w > 0 && cloud.len() % w == 0,
                "{} points are not whole profiles of {w}",
                cloud.len()
            );
            (
                Some(Profiles::uniform(w, cloud.len() / w)),
                "--profile-width",
            )
        }
        None => {
            let t = Clock::start();
            let found = detect_profiles(&cloud.points);
            out.insert(
                "detect".into(),
                t.json(found.as_ref().map_or(0, Profiles::count)),
            );
            let how = if found.is_some() {
                "point order"
            } else {
                "none"
            };
            (found, how)
        }
    };
    out.insert("layout".into(), how.into());
    out.insert("threads".into(), threads.get().into());
    let mut stage = |name: &str, clock: Clock, kept: usize| {
        out.insert(name.into(), clock.json(kept));
    };
    let t = Clock::start();
    let filtered = match &layout {
        Some(rows) => sor.filter_profiles(&cloud, rows)?,
        None => sor.filter(&cloud)?,
    };
    stage("sor", t, filtered.cloud.len());
    if general {
        let t = Clock::start();
        let g = sor.filter(&cloud)?;
        stage("sor_general", t, g.cloud.len());
        anyhow::ensure!(
            g == filtered,
            "the profile path and the general path disagree"
        );
    }
    if kdtree {
        let t = Clock::start();
        let mean = mean_distances_kdtree(&cloud.points, p.sor_k);
        stage("sor_kdtree", t, cloud.len());
        anyhow::ensure!(
            mean == filtered.mean_distances,
            "the k-d tree and the engine disagree"
        );
    }
    let t = Clock::start();
    let voxel = VoxelGrid::params()
        .leaf(p.voxel)
        .check()?
        .filter(&filtered.cloud)?;
    stage("voxel", t, voxel.len());
    let ransac = RansacPlane::params()
        .distance_threshold(p.ransac_threshold)
        .max_iterations(p.ransac_iterations)
        .seed(p.seed)
        .check()?;
    let t = Clock::start();
    let plane = ransac.fit(&voxel.points)?;
    stage("ransac_plane", t, plane.inliers.len());
    let t = Clock::start();
    let whole = match &layout {
        Some(rows) => cleaner.clean_profiles(&cloud, rows)?,
        None => cleaner.clean(&cloud)?,
    };
    let pipeline = t.json(whole.counts.segmented);
    out.insert(
        "segment".into(),
        serde_json::json!({
            "seconds": whole.timings.segment.as_secs_f64(),
            "points": whole.counts.segmented,
        }),
    );
    out.insert(
        "pipeline_seconds".into(),
        whole.timings.total().as_secs_f64().into(),
    );
    out.insert(
        "pipeline_cpu_seconds".into(),
        pipeline["cpu_seconds"].clone(),
    );
    out.insert(
        "plane".into(),
        serde_json::json!(whole.plane.coefficients()),
    );
    println!("{}", serde_json::Value::Object(out));
    Ok(())
}
