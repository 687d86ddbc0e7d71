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
/// a dipping stretch of rim rolls when the rim within [`BORDER_MM`] of it dips too, or when
/// it runs along its own side of the border up to a corner or cut end and rises inwards: a
/// collapsed edge (a few mm to about 20 mm long, a small share of a window's rim) on a border
/// that does not roll is no roll-off profile. Over it, the window's part border rolls (its
/// cut ends do not), and a collapsed edge is deeper than the profile measured along it all.
/// In both cases a dip that its own side of the border climbs out of, on one side of it at
/// least, is a collapsed edge: a border that rolls dips all along its side, while a collapse
/// is a stretch of it, even one that runs into the window's cut end (so a long collapse on a
/// thin wall does not become the roll-off profile that hides it).
pub const ROLLING_SHARE: f64 = 0.25;

/// Radius along the border over which a rim cell's neighbours must roll too, mm.
pub const BORDER_MM: f64 = 10.0;

/// Rim that does not dip, beside a dip along its border, that makes the dip a collapsed
/// edge, mm.
pub const BOUND_MM: f64 = 0.4;

/// Least cosine between the inward normals of two rim cells on one side of the border (25°:
/// a corner's diagonal cells, at 45°, count for neither side, and a cut end meets a border at
/// a right angle).
pub const SAME_SIDE_COS: f64 = 0.9;

/// How far the ring just inside a dip must stand above the dip, in layers, for the dip to
/// be a roll-off rising inwards rather than a trench or collapse reaching the border.
pub const RISE_LAYERS: f64 = 0.125;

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
        // The ring just inside the rim, as deep again: where a roll-off has risen.
        let is_inner =
            |c: usize| surface.occupied()[c] && dist[c] > rim_limit && dist[c] <= 2 * rim_limit;
        let (mut sum, mut count) = (vec![0.0f64; nu * nv], vec![0.0f64; nu * nv]);
        let (mut sum_in, mut count_in) = (vec![0.0f64; nu * nv], vec![0.0f64; nu * nv]);
        for (i, z) in z.iter().enumerate() {
            let c = surface.cell(i);
            if let Some(z) = z {
                if is_rim(c) {
                    sum[c] += f64::from(*z);
                    count[c] += 1.0;
                } else if is_inner(c) {
                    sum_in[c] += f64::from(*z);
                    count_in[c] += 1.0;
                }
            }
        }
        // Averaged over a square around each rim cell: box sums by integral images.
        let r = ((SMOOTH_MM / cell / 2.0).round() as usize).max(1);
        let (sum_box, count_box) = (box_sum(&sum, nu, nv, r), box_sum(&count, nu, nv, r));
        let (sum_in_box, count_in_box) =
            (box_sum(&sum_in, nu, nv, r), box_sum(&count_in, nu, nv, r));
        let rolling_depth = -f64::from(half_layer_mm) / 2.0;
        let rim_depth: Vec<(usize, f64)> = (0..nu * nv)
            .filter(|&c| is_rim(c) && count_box[c] > 0.0)
            .map(|c| (c, sum_box[c] / count_box[c]))
            .collect();
        let deep = rim_depth.iter().filter(|(_, d)| *d < rolling_depth).count();
        let mut rolls = vec![false; nu * nv];
        let normals: Vec<[f64; 2]> = rim_depth
            .iter()
            .map(|&(c, _)| inward_normal(dist, nu, nv, c))
            .collect();
        let dips: Vec<bool> = rim_depth.iter().map(|(_, d)| *d < rolling_depth).collect();
        let bounded = bounded_dips(&rim_depth, &normals, &dips, nv, cell);
        if deep as f64 >= ROLLING_SHARE * rim_depth.len() as f64 {
            // The border rolls: a good part of the rim is below the top. A dip that the rim
            // on its own side of the border climbs out of at both ends is a collapsed edge on
            // it, however long (a border that rolls dips all along).
            for (k, &(c, _)) in rim_depth.iter().enumerate() {
                rolls[c] = dips[k] && !bounded[k];
            }
        } else {
            // Little of the rim dips: a dip rolls when the rim around it dips too, or when it
            // runs up to a corner or a cut end along its own side of the border and rises
            // inwards (a short window's stretch of part border, between long cut ends).
            let border = border_median(&rim_depth, nv, cell);
            let rise = f64::from(half_layer_mm) * RISE_LAYERS * 2.0;
            for (k, &(c, depth)) in rim_depth.iter().enumerate() {
                let rises = count_in_box[c] > 0.0 && sum_in_box[c] / count_in_box[c] > depth + rise;
                rolls[c] = dips[k] && (border[k] < rolling_depth || (!bounded[k] && rises));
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

/// For each rim cell, whether the border it lies on comes back to the top's level beside it
/// within [`BORDER_MM`]: at least [`BOUND_MM`] of rim that faces the same way (inward normals
/// within [`SAME_SIDE_COS`]) and does not dip, ahead of it or behind it along the border. A
/// collapsed edge is such a bounded dip, even when it runs into the window's cut end; a side
/// of the border that dips from corner to corner or cut end to cut end is not. Cut ends and
/// the far side of a thin wall face another way and do not count.
fn bounded_dips(
    rim: &[(usize, f64)],
    normals: &[[f64; 2]],
    dips: &[bool],
    nv: usize,
    cell_mm: f64,
) -> Vec<bool> {
    // As in `border_median`: a stride keeps the neighbours of a cell to a few thousand.
    let stride = (rim.len() / 4000).max(1);
    let at = |c: usize| ((c / nv) as f64 * cell_mm, (c % nv) as f64 * cell_mm);
    let level: Vec<(f64, f64, [f64; 2])> = rim
        .iter()
        .zip(normals)
        .zip(dips)
        .step_by(stride)
        .filter(|(_, dip)| !**dip)
        .map(|((&(c, _), &n), _)| {
            let (u, v) = at(c);
            (u, v, n)
        })
        .collect();
    // The rim cells of BOUND_MM of border, the rim being RIM_MM deep.
    let needed = (whole_steps(BOUND_MM / cell_mm) * whole_steps(RIM_MM / cell_mm) / stride as f64)
        .ceil()
        .max(1.0) as usize;
    let r2 = BORDER_MM * BORDER_MM;
    rim.iter()
        .zip(normals)
        .zip(dips)
        .map(|((&(c, _), n), &dip)| {
            if !dip || (n[0] == 0.0 && n[1] == 0.0) {
                return true;
            }
            let (u, v) = at(c);
            let tangent = [-n[1], n[0]];
            let (mut ahead, mut behind) = (0usize, 0usize);
            for (su, sv, sn) in &level {
                let (du, dv) = (su - u, sv - v);
                if du * du + dv * dv <= r2 && sn[0] * n[0] + sn[1] * n[1] >= SAME_SIDE_COS {
                    if du * tangent[0] + dv * tangent[1] > 0.0 {
                        ahead += 1;
                    } else {
                        behind += 1;
                    }
                }
            }
            ahead >= needed || behind >= needed
        })
        .collect()
}

/// The unit normal of cell `c` pointing away from the exterior: the gradient of the
/// distance to the exterior over the cells beside it; `[0, 0]` where there is none (a sliver
/// one cell wide).
fn inward_normal(dist: &[u16], nu: usize, nv: usize, c: usize) -> [f64; 2] {
    let (iu, iv) = (c / nv, c % nv);
    let at = |u: usize, v: usize| f64::from(dist[u * nv + v]);
    let gu = at((iu + 1).min(nu - 1), iv) - at(iu.saturating_sub(1), iv);
    let gv = at(iu, (iv + 1).min(nv - 1)) - at(iu, iv.saturating_sub(1));
    let norm = gu.hypot(gv);
    if norm > 0.0 {
        [gu / norm, gv / norm]
    } else {
        [0.0, 0.0]
    }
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
