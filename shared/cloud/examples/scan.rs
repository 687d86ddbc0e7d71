//! Writes one synthetic scan window as PCD: 1 s of a 2000 profiles/s x 1280 points laser
//! line profiler moving at 25 mm/s over a printed block on its substrate.
//!
//! Usage: `cargo run --release -p layerguard-cloud --example scan -- OUT.pcd [--ascii] [--seed N] [--profiles N]`
//!
//! Workpiece frame, mm: track along +y, laser line along x (0.04 mm pitch, 51.2 mm wide),
//! substrate at z = 0, block |x| < 10 with its top at z = 5, rounded edges (0.6 mm
//! roll-off), a 1 mm bulge and a 0.8 mm dent on the top, N(0, 0.01 mm) noise, and 1 % of
//! the points thrown off in the laser plane (reflections, spatter). Points stay in
//! acquisition order, profile after profile, 1280 per profile.

use std::path::PathBuf;

use anyhow::Context;
use layerguard_cloud::PointCloud;
use layerguard_cloud::pcd::{self, Encoding};
use nalgebra::Point3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

const WIDTH: usize = 1280;

#[path = "common/block.rs"]
mod block;
use block::height;

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let mut out: Option<PathBuf> = None;
    let (mut encoding, mut seed, mut profiles) = (Encoding::Binary, 1u64, 2000usize);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--ascii" => encoding = Encoding::Ascii,
            "--seed" => seed = args.next().context("--seed needs a value")?.parse()?,
            "--profiles" => profiles = args.next().context("--profiles needs a value")?.parse()?,
            _ => out = Some(PathBuf::from(a)),
        }
    }
    let out = out.context("usage: scan OUT.pcd [--ascii] [--seed N] [--profiles N]")?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, 0.01)?;
    let mut points = Vec::with_capacity(profiles * WIDTH);
    for p in 0..profiles {
        let y = p as f64 * 0.0125;
        for i in 0..WIDTH {
            let x = i as f64 * 0.04 - 25.6;
            let mut z = height(x, y) + noise.sample(&mut rng);
            if rng.gen_bool(0.01) {
                z += rng.gen_range(-3.0..8.0);
            }
            points.push(Point3::new(x as f32, y as f32, z as f32));
        }
    }
    let cloud = PointCloud::new(points);
    pcd::write(&out, &cloud, encoding).with_context(|| format!("writing {}", out.display()))?;
    println!(
        "{} points, {profiles} profiles of {WIDTH}, written to {}",
        cloud.len(),
        out.display()
    );
    Ok(())
}
