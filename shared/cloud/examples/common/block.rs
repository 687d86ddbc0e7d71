//! The surface the `scan` and `knn_speed` examples scan: a printed block on its
//! substrate. Included by both with `#[path = "common/block.rs"] mod block;`.

/// Height of the surface at (x, y), mm: a block |x| < 10 with its top at z = 5, rounded
/// edges (0.6 mm roll-off), a 1 mm bulge and a 0.8 mm dent on the top; the substrate at 0.
pub fn height(x: f64, y: f64) -> f64 {
    let half = 10.0;
    let roll = 0.6;
    let inside = half - x.abs();
    if inside <= 0.0 {
        return 0.0;
    }
    // Quarter-circle roll-off at the edges, falling to the substrate.
    let mut z = if inside < roll {
        5.0 - roll + (roll * roll - (roll - inside).powi(2)).sqrt()
    } else {
        5.0
    };
    if inside < roll * 0.05 {
        z *= inside / (roll * 0.05);
    }
    let bulge = 1.0 * (-((x - 3.0).powi(2) + (y - 8.0).powi(2)) / 0.8).exp();
    let dent = -0.8 * (-((x + 4.0).powi(2) + (y - 17.0).powi(2)) / 0.8).exp();
    z + bulge + dent
}
