//! Benchmark of the cell kinematics: `CellModel::tcp_in_workpiece` (robot-io runs it per robot
//! sample) and `CellModel::inverse` (the emulator runs it per motion step), on a layer raster
//! of the default cell.
//!
//! `cargo run --release -p layerguard-geometry --example bench_kinematics`

use std::hint::black_box;
use std::time::Instant;

use layerguard_geometry::{CellModel, Isometry3, Joints, PositionerAxes};

fn main() {
    let cell = CellModel::default();
    let axes = PositionerAxes::ZERO;
    let targets: Vec<Isometry3<f64>> = (0..10_000)
        .map(|k| {
            let k = f64::from(k);
            Isometry3::translation(
                60.0 * (k * 0.01).sin(),
                60.0 * (k * 0.0173).cos(),
                25.0 + 20.0 * (k * 0.001).sin(),
            )
        })
        .collect();

    let mut seed = Joints::ZERO;
    let mut joints = Vec::with_capacity(targets.len());
    let start = Instant::now();
    for t in &targets {
        match cell.inverse(black_box(t), &axes, &seed) {
            Ok(j) => {
                seed = j;
                joints.push(j);
            }
            Err(e) => panic!("the raster should be reachable: {e}"),
        }
    }
    let ik = start.elapsed();

    let rounds = 20;
    let start = Instant::now();
    let mut sum = 0.0;
    for _ in 0..rounds {
        for j in &joints {
            sum += cell.tcp_in_workpiece(black_box(j), &axes).translation.z;
        }
    }
    let fk = start.elapsed();
    black_box(sum);

    let n = targets.len() as f64;
    println!(
        "inverse:          {:.2} µs per pose ({} poses)",
        ik.as_secs_f64() * 1e6 / n,
        targets.len()
    );
    println!(
        "tcp_in_workpiece: {:.3} µs per pose ({} poses)",
        fk.as_secs_f64() * 1e6 / (n * f64::from(rounds)),
        joints.len() * rounds as usize
    );
}
