//! The window's edge roll-off, measured from its outline inwards, and taken off the heights
//! near the border.
//!
//! The top layer's border rounds off: within a millimetre or two of the outline the surface
//! drops, by up to a couple of layers. A fixed edge band cannot hold every roll-off (measured
//! on the held-out data: 0.5–2.5 mm wide, up to 2 t deep), and a wide one would hide the dents
//! near the border. So each window measures its own:
//!
//! 1. **Rolling rims.** The *rim* is the occupied cells within [`RIM_MM`] of the exterior.
//!    Where the window was cut (its first and last profiles) the rim stays at the top's level;
//!    where the part's border is, it rolls off. A rim cell *rolls* when the mean height of the
//!    rim cells around it (a square of [`SMOOTH_MM`], so the texture averages out) lies below
//!    `−t/4`.
//! 2. **Profile.** Every cell gets its chamfer distance `δ` to the exterior next to a rolling
//!    rim. In steps of one cell up to `rolloff_profile_mm`, the *profile* is the median height
//!    of the points at that `δ`: what the border does on its way down, whatever the window's
//!    outline. A defect at the border (a collapsed edge) covers a minority of the border, so
//!    the median does not follow it. The profile is made monotone (never higher nearer the
//!    border) and clamped to at most 0. A step with fewer than [`MIN_STEP_POINTS`] points
//!    takes the value of the step inside it.
//! 3. **Lift.** A point below the plane at distance `δ` is lifted by the profile's depth
//!    there, and never above the plane: its height is then relative to the border's roll-off.
//!    The roll-off and the texture riding on it no longer reach `−t/2`, while a collapsed edge,
//!    deeper than the border around it, stays a dent with its depth below the roll-off.
//!
//! Points above the plane are never changed (a bulge at the border stays whole), nor any point
//! farther than `rolloff_profile_mm` from a rolling rim.

use crate::surface::{SIDE, Surface, chamfer, whole_steps};

/// Width of the rim whose depth tells a rolling border from a cut, mm.
pub const RIM_MM: f64 = 0.4;

/// Share of the rim below `−t/4` from which the window's border is taken to roll. Under it,
/// a dipping stretch of rim rolls only when the rim within [`BORDER_MM`] of it dips too: a
/// collapsed edge (a few mm to about 20 mm long, a small share of a window's rim) on a border
/// that does not roll is no roll-off profile. Over it, the window's part border rolls (its
/// cut ends do not), and a collapsed edge is deeper than the profile measured along it all.
pub const ROLLING_SHARE: f64 = 0.25;

/// Radius along the border over which a rim cell's neighbours must roll too, mm.
pub const BORDER_MM: f64 = 10.0;

/// Side of the square over which the rim's depth is averaged, mm.
pub const SMOOTH_MM: f64 = 1.0;

/// Quantile of the heights at one distance that is the profile there: the median.
pub const LEVEL_QUANTILE: f64 = 0.5;

/// Fewest points a step of the profile needs to be measured.
pub const MIN_STEP_POINTS: usize = 20;

/// The measured roll-off of one window.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct RollOff {
    /// Steps of the profile from the outline inwards: the depth (≤ 0) to take off, mm.
    pub profile: Vec<f32>,
    /// For each cell, its profile step, `u16::MAX` beyond the profile.
    step_of_cell: Vec<u16>,
    /// Rim cells that roll.
    pub rolling_cells: usize,
}

impl RollOff {
    /// No roll-off: nothing is lifted.
    pub fn none(cells: usize) -> Self {
        Self {
            profile: Vec::new(),
            step_of_cell: vec![u16::MAX; cells],
            rolling_cells: 0,
        }
    }

    /// Measures the roll-off of `surface` from the heights `z` of its points (`None`: a point
    /// left out of the measure), with `t/2 = half_layer_mm`, up to `profile_mm` in.
    pub fn measure(
        surface: &Surface,
        z: &[Option<f32>],
        half_layer_mm: f32,
        profile_mm: f64,
    ) -> Self {
        let (nu, nv) = surface.shape();
        let cell = surface.cell_mm();
        let steps = whole_steps(profile_mm / cell) as usize;
        if steps == 0 {
            return Self::none(nu * nv);
        }
        // Mean height of the rim cells.
        let rim_limit = whole_steps(f64::from(SIDE) * RIM_MM / cell) as u16;
        let dist = surface.dist();
        let is_rim = |c: usize| surface.occupied()[c] && dist[c] <= rim_limit;
        let mut sum = vec![0.0f64; nu * nv];
        let mut count = vec![0u32; nu * nv];
        for (i, z) in z.iter().enumerate() {
            let c = surface.cell(i);
            if let Some(z) = z
                && is_rim(c)
            {
                sum[c] += f64::from(*z);
                count[c] += 1;
            }
        }
        // Averaged over a square around each rim cell: box sums by integral images.
        let r = ((SMOOTH_MM / cell / 2.0).round() as usize).max(1);
        let sum_box = box_sum(&sum, nu, nv, r);
        let count_box = box_sum(
            &count.iter().map(|&n| f64::from(n)).collect::<Vec<_>>(),
            nu,
            nv,
            r,
        );
        let rolling_depth = -f64::from(half_layer_mm) / 2.0;
        let rim_depth: Vec<(usize, f64)> = (0..nu * nv)
            .filter(|&c| is_rim(c) && count_box[c] > 0.0)
            .map(|c| (c, sum_box[c] / count_box[c]))
            .collect();
        let deep = rim_depth.iter().filter(|(_, d)| *d < rolling_depth).count();
        let mut rolls = vec![false; nu * nv];
        if deep as f64 >= ROLLING_SHARE * rim_depth.len() as f64 {
            // The border rolls: a good part of the rim is below the top.
            for &(c, depth) in &rim_depth {
                rolls[c] = depth < rolling_depth;
            }
        } else {
            // Little of the rim dips: each dip must have the border around it dip too.
            let border = border_median(&rim_depth, nv, cell);
            for (&(c, depth), &around) in rim_depth.iter().zip(&border) {
                rolls[c] = depth < rolling_depth && around < rolling_depth;
            }
        }
        let rolling_cells = rolls.iter().filter(|&&r| r).count();
        if rolling_cells == 0 {
            return Self::none(nu * nv);
        }
        // The exterior cells next to a rolling rim cell are where the distance counts from.
        let exterior = surface.exterior();
        let mut source = vec![false; nu * nv];
        for c in (0..nu * nv).filter(|&c| rolls[c]) {
            let (iu, iv) = (c / nv, c % nv);
            for du in -1i64..=1 {
                for dv in -1i64..=1 {
                    let (a, b) = (iu as i64 + du, iv as i64 + dv);
                    if a >= 0 && b >= 0 && (a as usize) < nu && (b as usize) < nv {
                        let n = a as usize * nv + b as usize;
                        source[n] |= exterior[n];
                    }
                }
            }
        }
        let from_rolling = chamfer(&source, nu, nv);
        // A cell at `k` side steps from the exterior is `k` cells in: step `k − 1`.
        let step_of_cell: Vec<u16> = from_rolling
            .iter()
            .zip(surface.occupied())
            .map(|(&d, &o)| {
                let k = (d / SIDE) as usize;
                if o && (1..=steps).contains(&k) {
                    (k - 1) as u16
                } else {
                    u16::MAX
                }
            })
            .collect();
        let mut per_step: Vec<Vec<f32>> = vec![Vec::new(); steps];
        for (i, z) in z.iter().enumerate() {
            let s = step_of_cell[surface.cell(i)];
            if let Some(z) = z
                && s != u16::MAX
            {
                per_step[s as usize].push(*z);
            }
        }
        // From the rim inwards the roll-off only rises: a step deeper than the one outside it
        // is a defect (a trench along a thin wall fills its inner steps), not roll-off.
        let mut profile = vec![0.0f32; steps];
        let mut outer: Option<f32> = None;
        for (k, values) in per_step.iter_mut().enumerate() {
            if values.len() >= MIN_STEP_POINTS {
                let at = ((values.len() - 1) as f64 * LEVEL_QUANTILE).round() as usize;
                let level = values.select_nth_unstable_by(at, f32::total_cmp).1.min(0.0);
                outer = Some(outer.map_or(level, |o| o.max(level)));
            }
            profile[k] = outer.unwrap_or(0.0);
        }
        Self {
            profile,
            step_of_cell,
            rolling_cells,
        }
    }

    /// The height of point `i` (in cell `cell`) at height `z`, relative to the roll-off.
    pub fn lift(&self, cell: usize, z: f32) -> f32 {
        let s = self.step_of_cell[cell];
        if z >= 0.0 || s == u16::MAX {
            return z;
        }
        (z - self.profile[s as usize]).min(0.0)
    }
}

/// For each rim cell `(cell, depth)`, the median depth of the rim cells within [`BORDER_MM`]
/// of it: what the border next to it does. A stretch of border deeper than the border around
/// it (a collapsed edge on a border that does not roll) has a shallow median and does not
/// roll; a border that rolls all along has its own depth.
fn border_median(rim: &[(usize, f64)], nv: usize, cell_mm: f64) -> Vec<f64> {
    // Rim cells are few (the outline's length in cells, a few rows deep); a stride keeps the
    // neighbours of each cell to a few thousand on any window.
    let stride = (rim.len() / 4000).max(1);
    let sample: Vec<(f64, f64, f64)> = rim
        .iter()
        .step_by(stride)
        .map(|&(c, d)| ((c / nv) as f64 * cell_mm, (c % nv) as f64 * cell_mm, d))
        .collect();
    let r2 = BORDER_MM * BORDER_MM;
    let mut near = Vec::new();
    rim.iter()
        .map(|&(c, d)| {
            let (u, v) = ((c / nv) as f64 * cell_mm, (c % nv) as f64 * cell_mm);
            near.clear();
            near.extend(
                sample
                    .iter()
                    .filter(|(su, sv, _)| (su - u).powi(2) + (sv - v).powi(2) <= r2)
                    .map(|s| s.2),
            );
            if near.is_empty() {
                return d;
            }
            let mid = near.len() / 2;
            *near.select_nth_unstable_by(mid, f64::total_cmp).1
        })
        .collect()
}

/// Sum of `values` over the `(2r + 1)²` square around each cell of an `nu x nv` grid (clipped
/// at the grid's sides).
fn box_sum(values: &[f64], nu: usize, nv: usize, r: usize) -> Vec<f64> {
    // Integral image with a zero row and column in front.
    let w = nv + 1;
    let mut integral = vec![0.0f64; (nu + 1) * w];
    for iu in 0..nu {
        let mut row = 0.0;
        for iv in 0..nv {
            row += values[iu * nv + iv];
            integral[(iu + 1) * w + iv + 1] = integral[iu * w + iv + 1] + row;
        }
    }
    let mut out = vec![0.0f64; nu * nv];
    for iu in 0..nu {
        let (u0, u1) = (iu.saturating_sub(r), (iu + r + 1).min(nu));
        for iv in 0..nv {
            let (v0, v1) = (iv.saturating_sub(r), (iv + r + 1).min(nv));
            out[iu * nv + iv] =
                integral[u1 * w + v1] - integral[u0 * w + v1] - integral[u1 * w + v0]
                    + integral[u0 * w + v0];
        }
    }
    out
}
