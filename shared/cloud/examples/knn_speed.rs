//! Times the mean-distance statistic of the outlier filter (the k nearest neighbours of
//! every point) on a synthetic scan or a PCD file: the general path, the profile path
//! when the point order shows a scan, and optionally the kiddo k-d tree and several
//! threads; checks that they all agree.
//!
//! Usage: `cargo run --release -p layerguard-cloud --example knn_speed -- [--profiles N]
//! [--k 10,20,30] [--shuffle] [--far N] [--kdtree] [--threads N] [--repeat N] [IN.pcd]`
//!
//! The synthetic scan is the `scan` example's (1280 points per profile, 0.04 mm across,
//! 0.0125 mm along, 1 % outliers; 235 profiles: 300 800 points); `--far N` adds N points
//! anywhere within 10 m, after the scan. Times are per point, the
//! CPU time of this thread (Linux schedstat), which a busy machine inflates far less than
//! the wall clock, the fastest of `--repeat` runs; `--threads` compares wall clocks
//! measured in the same run.

use std::num::NonZeroUsize;
use std::time::{Duration, Instant};

use anyhow::Context;
use layerguard_cloud::neighbours;
use layerguard_cloud::pcd;
use layerguard_cloud::pipeline::detect_profiles;
use nalgebra::Point3;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

fn cpu_time() -> Duration {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse().ok())
        .map(Duration::from_nanos)
        .unwrap_or_default()
}

#[path = "common/block.rs"]
mod block;
use block::height;

fn scan(profiles: usize) -> Vec<Point3<f32>> {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let noise = Normal::new(0.0, 0.01).expect("valid");
    let mut points = Vec::with_capacity(profiles * 1280);
    for p in 0..profiles {
        let y = p as f64 * 0.0125;
        for i in 0..1280 {
            let x = i as f64 * 0.04 - 25.6;
            let mut z = height(x, y) + noise.sample(&mut rng);
            if rng.gen_bool(0.01) {
                z += rng.gen_range(-3.0..8.0);
            }
            points.push(Point3::new(x as f32, y as f32, z as f32));
        }
    }
    points
}

/// The fastest of `repeat` runs of `f`: its result, thread CPU seconds, wall seconds.
fn time<T>(repeat: usize, mut f: impl FnMut() -> T) -> (T, f64, f64) {
    let mut best = None;
    for _ in 0..repeat.max(1) {
        let (c, w) = (cpu_time(), Instant::now());
        let out = f();
        let (c, w) = ((cpu_time() - c).as_secs_f64(), w.elapsed().as_secs_f64());
        best = match best {
            Some((o, bc, bw)) => Some((o, c.min(bc), w.min(bw))),
            None => Some((out, c, w)),
        };
    }
    best.expect("one run at least")
}

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let mut far = 0usize;
    let (mut profiles, mut ks, mut shuffle, mut kdtree, mut threads, mut repeat) = (
        235usize,
        vec![10usize, 20, 30],
        false,
        false,
        1usize,
        1usize,
    );
    let mut input = None;
    while let Some(a) = args.next() {
        match a.as_str() {
            "--profiles" => profiles = args.next().context("--profiles N")?.parse()?,
            "--k" => {
                ks = args
                    .next()
                    .context("--k K,K")?
                    .split(',')
                    .map(str::parse)
                    .collect::<Result<_, _>>()?
            }
            "--shuffle" => shuffle = true,
            "--kdtree" => kdtree = true,
            "--threads" => threads = args.next().context("--threads N")?.parse()?,
            "--repeat" => repeat = args.next().context("--repeat N")?.parse()?,
            "--far" => far = args.next().context("--far N")?.parse()?,
            _ => input = Some(a),
        }
    }
    let mut points = match &input {
        Some(path) => pcd::read(std::path::Path::new(path))?.cloud.points,
        None => scan(profiles),
    };
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for _ in 0..far {
        let mut c = || rng.gen_range(-1e4f32..1e4);
        points.push(Point3::new(c(), c(), c()));
    }
    if shuffle {
        points.shuffle(&mut rng);
    }
    let n = points.len();
    let layout = detect_profiles(&points);
    println!(
        "{n} points{}, {}",
        if shuffle { ", shuffled" } else { "" },
        layout
            .as_ref()
            .map_or("no profile layout found".to_string(), |p| format!(
                "{} profiles found",
                p.count()
            ))
    );
    let us = |s: f64| s * 1e6 / n as f64;
    for &k in &ks {
        let (general, c, w) = time(repeat, || neighbours::mean_distances(&points, k));
        println!("k {k:2}: general {:.3} us/point (wall {:.3})", us(c), us(w));
        if let Some(layout) = &layout {
            let (prof, c, w) = time(repeat, || {
                neighbours::mean_distances_profiles(&points, layout, k)
            });
            println!("k {k:2}: profile {:.3} us/point (wall {:.3})", us(c), us(w));
            anyhow::ensure!(prof == general, "the paths disagree at k {k}");
        }
        if threads > 1 {
            let t = NonZeroUsize::new(threads).context("--threads 1 or more")?;
            let (par, _, wt) = time(repeat, || {
                neighbours::mean_distances_threads(&points, layout.as_ref(), k, t)
            });
            let (_, _, w1) = time(repeat, || {
                neighbours::mean_distances_threads(&points, layout.as_ref(), k, NonZeroUsize::MIN)
            });
            println!(
                "k {k:2}: {threads} threads: wall {:.3} us/point, {:.2}x one thread's wall in the same run",
                us(wt),
                w1 / wt
            );
            anyhow::ensure!(par == general, "threads disagree at k {k}");
        }
        if kdtree {
            let (oracle, c, _) = time(1, || neighbours::mean_distances_kdtree(&points, k));
            println!("k {k:2}: kd-tree {:.3} us/point", us(c));
            anyhow::ensure!(
                oracle == general,
                "the general path and the k-d tree disagree at k {k}"
            );
        }
    }
    Ok(())
}
