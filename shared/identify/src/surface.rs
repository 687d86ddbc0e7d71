//! The window's footprint in the reference plane: a grid of square cells over the in-plane
//! coordinates `(u, v)`, used for three things:
//!
//! - **footprints**: a set of points covers the cells its points fall in, its footprint. Its
//!   area is the number of those cells times the cell area: projected (in-plane) area, so the
//!   steep flank of a bulge, which the voxel grid samples with several voxels per column, is not
//!   counted twice, and independent of the point density as long as the cell is wider than the
//!   point spacing. Its bounding rectangle is the minimum-area rectangle enclosing the cells
//!   (rotating calipers over the exact convex hull of the cell squares): stable for any shape,
//!   where a rectangle along the principal axes turns arbitrarily for a square or a disc;
//! - **the outline**: empty cells 4-connected to the outside of the grid are *exterior*, and
//!   so are enclosed empty areas wide enough to hold a disc of [`HOLE_RADIUS_MM`] (the
//!   middle of a ring); narrower enclosed empty cells (a shadowed pit, dropped points) are
//!   holes, not outline;
//! - **the edge band**: occupied cells within `edge_band_mm` of an exterior cell (3-4 chamfer
//!   distance between cell centres, within 8 % of Euclidean) are the band where the top layer
//!   rolls off.
//!
//! Cells are aligned on multiples of `cell_mm` in `(u, v)` so results do not depend on which
//! point happens to be the lowest. The grid is dense over the footprint's bounding box; a window
//! whose box would need more than [`MAX_CELLS`] cells is refused (a 1–3 s window spans at most
//! about 100 x 50 mm, 125 000 cells).

use nalgebra::Point3;

/// The whole number of steps in `ratio` (a length over a step), forgiving the rounding of
/// decimal lengths: 0.6 mm / 0.2 mm is 2.999… in binary and holds 3 cells, not 2.
pub(crate) fn whole_steps(ratio: f64) -> f64 {
    (ratio + 1e-9).floor()
}

/// Most cells a window's grid may have (about 820 x 820 mm at 0.2 mm).
pub const MAX_CELLS: usize = 1 << 24;

/// Radius of the largest disc an enclosed empty area must hold to be a hole in the part (its
/// rim a border), mm: a ring's middle holds one, a pit's shadow or a row of dropped points
/// does not.
pub const HOLE_RADIUS_MM: f64 = 1.0;

/// Chamfer steps: 3 to a side neighbour, 4 to a diagonal one.
pub(crate) const SIDE: u16 = 3;
const DIAGONAL: u16 = 4;

/// The grid, with the cell of every point.
pub(crate) struct Surface {
    cell_mm: f64,
    /// Cells along `u`.
    nu: usize,
    /// Cells along `v`: a cell's index is `iu * nv + iv`.
    nv: usize,
    /// Cell of each point.
    cell_of: Vec<u32>,
    /// Whether each cell holds a point.
    occupied: Vec<bool>,
    /// Whether each cell is exterior: empty and 4-connected to the outside of the grid.
    exterior: Vec<bool>,
    /// 3-4 chamfer distance of each cell to the nearest exterior cell, in [`SIDE`] units per
    /// cell (0 for an exterior cell).
    dist: Vec<u16>,
    /// The edge band: occupied cells with `dist` at most this.
    band_limit: u16,
    occupied_cells: usize,
    /// Last footprint that counted each cell, for [`Surface::footprint`].
    stamp: Vec<u32>,
    next_stamp: u32,
    /// The cells of the footprint being measured.
    cells: Vec<u32>,
}

/// Area and bounding rectangle of a set of points' cells.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Footprint {
    /// Occupied cells times the cell area, mm².
    pub area_mm2: f64,
    /// Long side of the minimum-area rectangle, mm.
    pub length_mm: f64,
    /// Short side, mm.
    pub width_mm: f64,
    /// Unit direction of the long side in `(u, v)`.
    pub axis: [f64; 2],
}

/// The grid would be too large.
#[derive(Debug)]
pub(crate) struct TooLarge {
    pub u_mm: f64,
    pub v_mm: f64,
}

impl Surface {
    /// The grid of in-plane coordinates `uv` (one per point, finite).
    pub fn new(uv: &[[f32; 2]], cell_mm: f64, edge_band_mm: f64) -> Result<Self, TooLarge> {
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in uv {
            for i in 0..2 {
                lo[i] = lo[i].min(f64::from(p[i]));
                hi[i] = hi[i].max(f64::from(p[i]));
            }
        }
        if uv.is_empty() {
            (lo, hi) = ([0.0; 2], [0.0; 2]);
        }
        // One empty ring of padding keeps the exterior connected around the footprint.
        let origin = [
            (lo[0] / cell_mm).floor() - 1.0,
            (lo[1] / cell_mm).floor() - 1.0,
        ];
        let span = |i: usize| (hi[i] / cell_mm).floor() - origin[i] + 2.0;
        let (su, sv) = (span(0), span(1));
        if su * sv > MAX_CELLS as f64 {
            return Err(TooLarge {
                u_mm: hi[0] - lo[0],
                v_mm: hi[1] - lo[1],
            });
        }
        let (nu, nv) = (su as usize, sv as usize);
        let cell_of: Vec<u32> = uv
            .iter()
            .map(|p| {
                let iu = ((f64::from(p[0]) / cell_mm).floor() - origin[0]) as usize;
                let iv = ((f64::from(p[1]) / cell_mm).floor() - origin[1]) as usize;
                (iu.min(nu - 2) * nv + iv.min(nv - 2)) as u32
            })
            .collect();
        let mut occupied = vec![false; nu * nv];
        for &c in &cell_of {
            occupied[c as usize] = true;
        }
        let occupied_cells = occupied.iter().filter(|&&o| o).count();
        let exterior = exterior(&occupied, nu, nv, cell_mm);
        let dist = chamfer(&exterior, nu, nv);
        // Occupied cells are at least one step from the exterior: a limit of 0 is no band.
        let band_limit =
            whole_steps(f64::from(SIDE) * edge_band_mm / cell_mm).min(f64::from(u16::MAX)) as u16;
        Ok(Self {
            cell_mm,
            nu,
            nv,
            cell_of,
            occupied,
            exterior,
            dist,
            band_limit,
            occupied_cells,
            stamp: vec![0; nu * nv],
            next_stamp: 0,
            cells: Vec::new(),
        })
    }

    /// Area of the whole footprint, mm².
    pub fn window_area_mm2(&self) -> f64 {
        self.occupied_cells as f64 * self.cell_mm * self.cell_mm
    }

    /// Whether point `i` lies in the edge band.
    pub fn in_band(&self, i: usize) -> bool {
        self.dist[self.cell_of[i] as usize] <= self.band_limit
    }

    /// Cell side, mm.
    pub fn cell_mm(&self) -> f64 {
        self.cell_mm
    }

    /// Grid size `(nu, nv)`; cell `iu * nv + iv`.
    pub fn shape(&self) -> (usize, usize) {
        (self.nu, self.nv)
    }

    /// Whether each cell holds a point.
    pub fn occupied(&self) -> &[bool] {
        &self.occupied
    }

    /// Whether each cell is exterior (empty and connected to the outside).
    pub fn exterior(&self) -> &[bool] {
        &self.exterior
    }

    /// Chamfer distance of each cell to the exterior, [`SIDE`] units per cell.
    pub fn dist(&self) -> &[u16] {
        &self.dist
    }

    /// The cell of point `i`, an index into [`Surface::cell_tops`].
    pub fn cell(&self, i: usize) -> usize {
        self.cell_of[i] as usize
    }

    /// The highest `z` of the points `local` (one per point, in-plane `x, y`, distance `z`) in
    /// each cell; `−∞` for an empty cell.
    pub fn cell_tops(&self, local: &[Point3<f32>]) -> Vec<f32> {
        let mut tops = vec![f32::NEG_INFINITY; self.stamp.len()];
        for (&c, l) in self.cell_of.iter().zip(local) {
            let top = &mut tops[c as usize];
            *top = top.max(l.z);
        }
        tops
    }

    /// The measurement noise of the surface, mm: `1.4826 · MAD` of the heights `z` of the
    /// points (`None`: a point left out) from the median height of their cell. A cell is
    /// narrower than any defect and texture, so within it the heights differ by the sensor's
    /// noise (and a little slope); the median absolute deviation ignores the few cells on a
    /// steep flank. 0 when no cell holds two points.
    pub fn noise(&self, z: &[Option<f32>]) -> f64 {
        let cells = self.stamp.len();
        // Points of each cell, gathered by a counting sort of the cell indices.
        let mut start = vec![0u32; cells + 1];
        for (c, z) in self.cell_of.iter().zip(z) {
            if z.is_some() {
                start[*c as usize + 1] += 1;
            }
        }
        for c in 0..cells {
            start[c + 1] += start[c];
        }
        let mut fill = start.clone();
        let mut values = vec![0.0f32; start[cells] as usize];
        for (c, z) in self.cell_of.iter().zip(z) {
            if let Some(z) = z {
                let at = &mut fill[*c as usize];
                values[*at as usize] = *z;
                *at += 1;
            }
        }
        let mut deviations = Vec::with_capacity(values.len());
        for c in 0..cells {
            let v = &mut values[start[c] as usize..start[c + 1] as usize];
            if v.len() < 2 {
                continue;
            }
            let mid = v.len() / 2;
            let m = *v.select_nth_unstable_by(mid, f32::total_cmp).1;
            deviations.extend(v.iter().map(|z| (z - m).abs()));
        }
        if deviations.is_empty() {
            return 0.0;
        }
        let mid = deviations.len() / 2;
        1.4826 * f64::from(*deviations.select_nth_unstable_by(mid, f32::total_cmp).1)
    }

    /// Area and bounding rectangle of the cells of the points `indices` (not empty).
    pub fn footprint(&mut self, indices: &[u32]) -> Footprint {
        self.next_stamp += 1;
        self.cells.clear();
        for &i in indices {
            let c = self.cell_of[i as usize];
            if self.stamp[c as usize] != self.next_stamp {
                self.stamp[c as usize] = self.next_stamp;
                self.cells.push(c);
            }
        }
        let nv = self.nv as u32;
        let (lo, hi) = self.cells.iter().fold((u32::MAX, 0), |(lo, hi), &c| {
            (lo.min(c / nv), hi.max(c / nv))
        });
        // Per row of cells the lowest and highest column: the four outer corners of those two
        // cells enclose the row, so their hull is the hull of every cell square.
        let mut rows = vec![(u32::MAX, 0u32); (hi - lo + 1) as usize];
        for &c in &self.cells {
            let row = &mut rows[(c / nv - lo) as usize];
            row.0 = row.0.min(c % nv);
            row.1 = row.1.max(c % nv);
        }
        let mut corners: Vec<[i64; 2]> = Vec::with_capacity(4 * rows.len());
        for (k, &(a, b)) in rows.iter().enumerate() {
            if a <= b {
                let iu = i64::from(lo) + k as i64;
                let (a, b) = (i64::from(a), i64::from(b) + 1);
                corners.extend([[iu, a], [iu + 1, a], [iu, b], [iu + 1, b]]);
            }
        }
        let (length, width, axis) = min_area_rectangle(&convex_hull(corners));
        let cell2 = self.cell_mm * self.cell_mm;
        Footprint {
            area_mm2: self.cells.len() as f64 * cell2,
            length_mm: length * self.cell_mm,
            width_mm: width * self.cell_mm,
            axis,
        }
    }
}

/// Empty cells 4-connected to the padding corner (the grid's outer ring is always empty).
fn exterior(occupied: &[bool], nu: usize, nv: usize, cell_mm: f64) -> Vec<bool> {
    let neighbours = |c: usize| {
        let (iu, iv) = (c / nv, c % nv);
        [
            (iu > 0).then(|| c - nv),
            (iu + 1 < nu).then(|| c + nv),
            (iv > 0).then(|| c - 1),
            (iv + 1 < nv).then(|| c + 1),
        ]
        .into_iter()
        .flatten()
    };
    let mut exterior = vec![false; nu * nv];
    let mut stack = vec![0usize];
    exterior[0] = true;
    while let Some(c) = stack.pop() {
        for n in neighbours(c) {
            if !occupied[n] && !exterior[n] {
                exterior[n] = true;
                stack.push(n);
            }
        }
    }
    // An enclosed empty area that holds a disc of HOLE_RADIUS_MM is a hole in the part (the
    // middle of a ring), whose rim is border like the outside's; a shadow in a pit or a
    // dropout is narrower.
    let clear = chamfer(occupied, nu, nv);
    let wide = (f64::from(SIDE) * HOLE_RADIUS_MM / cell_mm).ceil() as u16;
    let mut seen = exterior.clone();
    let mut hole = Vec::new();
    for start in 0..nu * nv {
        if occupied[start] || seen[start] {
            continue;
        }
        hole.clear();
        hole.push(start);
        seen[start] = true;
        let mut k = 0;
        while k < hole.len() {
            for n in neighbours(hole[k]) {
                if !occupied[n] && !seen[n] {
                    seen[n] = true;
                    hole.push(n);
                }
            }
            k += 1;
        }
        if hole.iter().any(|&c| clear[c] >= wide) {
            for &c in &hole {
                exterior[c] = true;
            }
        }
    }
    exterior
}

/// Two-pass 3-4 chamfer distance of every cell to the nearest `source` cell (saturating;
/// `u16::MAX` when there is none).
pub(crate) fn chamfer(source: &[bool], nu: usize, nv: usize) -> Vec<u16> {
    let mut dist: Vec<u16> = source
        .iter()
        .map(|&e| if e { 0 } else { u16::MAX })
        .collect();
    let relax = |dist: &mut [u16], c: usize, n: usize, step: u16| {
        let via = dist[n].saturating_add(step);
        if via < dist[c] {
            dist[c] = via;
        }
    };
    for iu in 0..nu {
        for iv in 0..nv {
            let c = iu * nv + iv;
            if iv > 0 {
                relax(&mut dist, c, c - 1, SIDE);
            }
            if iu > 0 {
                relax(&mut dist, c, c - nv, SIDE);
                if iv > 0 {
                    relax(&mut dist, c, c - nv - 1, DIAGONAL);
                }
                if iv + 1 < nv {
                    relax(&mut dist, c, c - nv + 1, DIAGONAL);
                }
            }
        }
    }
    for iu in (0..nu).rev() {
        for iv in (0..nv).rev() {
            let c = iu * nv + iv;
            if iv + 1 < nv {
                relax(&mut dist, c, c + 1, SIDE);
            }
            if iu + 1 < nu {
                relax(&mut dist, c, c + nv, SIDE);
                if iv + 1 < nv {
                    relax(&mut dist, c, c + nv + 1, DIAGONAL);
                }
                if iv > 0 {
                    relax(&mut dist, c, c + nv - 1, DIAGONAL);
                }
            }
        }
    }
    dist
}

/// Convex hull, counter-clockwise, of integer points (Andrew's monotone chain; exact).
fn convex_hull(mut pts: Vec<[i64; 2]>) -> Vec<[i64; 2]> {
    pts.sort_unstable();
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: [i64; 2], a: [i64; 2], b: [i64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut hull: Vec<[i64; 2]> = Vec::with_capacity(2 * pts.len());
    for pass in [false, true] {
        let start = hull.len();
        let ordered: Box<dyn Iterator<Item = &[i64; 2]>> = if pass {
            Box::new(pts.iter().rev())
        } else {
            Box::new(pts.iter())
        };
        for &p in ordered {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop(); // the last point starts the other chain
    }
    hull
}

/// Minimum-area enclosing rectangle of a convex polygon: `(long side, short side, unit
/// direction of the long side)`. One side of it lies along an edge of the polygon, so trying
/// each edge direction is exact; ties go to the first edge.
fn min_area_rectangle(hull: &[[i64; 2]]) -> (f64, f64, [f64; 2]) {
    let pts: Vec<[f64; 2]> = hull.iter().map(|p| [p[0] as f64, p[1] as f64]).collect();
    let mut best = (f64::INFINITY, 0.0, 0.0, [1.0, 0.0]);
    for k in 0..pts.len() {
        let (a, b) = (pts[k], pts[(k + 1) % pts.len()]);
        let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        if len == 0.0 {
            continue;
        }
        let e = [(b[0] - a[0]) / len, (b[1] - a[1]) / len];
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in &pts {
            let proj = [p[0] * e[0] + p[1] * e[1], -p[0] * e[1] + p[1] * e[0]];
            for i in 0..2 {
                lo[i] = lo[i].min(proj[i]);
                hi[i] = hi[i].max(proj[i]);
            }
        }
        let (along, across) = (hi[0] - lo[0], hi[1] - lo[1]);
        if along * across < best.0 {
            best = if along >= across {
                (along * across, along, across, e)
            } else {
                (along * across, across, along, [-e[1], e[0]])
            };
        }
    }
    (best.1, best.2, best.3)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A square of points at 0.1 mm spacing, centred in cells of 0.2 mm, with a hole.
    fn square_with_hole(n: usize) -> Vec<[f32; 2]> {
        let mut uv = Vec::new();
        for i in 0..n {
            for j in 0..n {
                let hole =
                    (n / 2 - 2..n / 2 + 2).contains(&i) && (n / 2 - 2..n / 2 + 2).contains(&j);
                if !hole {
                    uv.push([0.05 + 0.1 * i as f32, 0.05 + 0.1 * j as f32]);
                }
            }
        }
        uv
    }

    #[test]
    fn area_counts_occupied_cells_and_holes_are_not_outline() {
        // 40 x 40 points = 20 x 20 cells of 0.2 mm; the hole empties 2 x 2 cells.
        let uv = square_with_hole(40);
        let mut s = Surface::new(&uv, 0.2, 0.5).expect("grid");
        assert!((s.window_area_mm2() - (400.0 - 4.0) * 0.04).abs() < 1e-9);
        let all: Vec<u32> = (0..uv.len() as u32).collect();
        let whole = s.footprint(&all);
        assert!((whole.area_mm2 - s.window_area_mm2()).abs() < 1e-9);
        assert!((whole.length_mm - 4.0).abs() < 1e-9 && (whole.width_mm - 4.0).abs() < 1e-9);
        let pair = s.footprint(&all[..2]);
        assert!(
            (pair.area_mm2 - 0.04).abs() < 1e-9,
            "two points in one cell"
        );
        assert!((pair.length_mm - 0.2).abs() < 1e-9);
        // Band 0.5 mm = 7.5 chamfer units: cells at distance 1 and 2 (3, 6 units) are in it,
        // distance 3 (9 units) is not. The cells next to the hole are not in the band.
        let point_at = |x: f32, y: f32| {
            uv.iter()
                .position(|p| (p[0] - x).abs() < 1e-4 && (p[1] - y).abs() < 1e-4)
        };
        let probe = |x: f32, y: f32| s.in_band(point_at(x, y).expect("point exists"));
        assert!(probe(0.05, 2.05), "outermost cell");
        assert!(probe(0.35, 2.05), "second cell");
        assert!(!probe(0.45, 2.05), "third cell");
        assert!(!probe(1.55, 1.95), "beside the hole");
    }

    #[test]
    fn a_band_of_a_whole_number_of_cells_holds_them_all() {
        // 0.6 mm over 0.2 mm cells is 2.999… in binary: the band must still be three cells
        // (9 chamfer units), as the configured width says, not two.
        let uv = square_with_hole(40);
        let s = Surface::new(&uv, 0.2, 0.6).expect("grid");
        let at = |x: f32| {
            let i = uv
                .iter()
                .position(|p| (p[0] - x).abs() < 1e-4 && (p[1] - 2.05).abs() < 1e-4)
                .expect("point exists");
            s.in_band(i)
        };
        assert!(at(0.45), "third cell");
        assert!(!at(0.65), "fourth cell");
    }

    #[test]
    fn rectangle_of_a_tilted_bar_follows_the_bar() {
        // A bar 4 mm long and 0.4 mm wide at 30 degrees: the minimum-area rectangle turns with
        // it, an axis-aligned box would be 3.7 x 2.3 mm.
        let (c, s) = (30f32.to_radians().cos(), 30f32.to_radians().sin());
        let mut uv = Vec::new();
        for i in 0..400 {
            for j in 0..40 {
                let (a, b) = (0.01 * i as f32, 0.01 * j as f32);
                uv.push([10.0 + a * c - b * s, 10.0 + a * s + b * c]);
            }
        }
        let mut grid = Surface::new(&uv, 0.2, 0.0).expect("grid");
        let all: Vec<u32> = (0..uv.len() as u32).collect();
        let f = grid.footprint(&all);
        // The staircase of cells along a slanted edge adds up to a cell's diagonal per side.
        assert!(f.length_mm > 4.0 && f.length_mm < 4.6, "{f:?}");
        assert!(f.width_mm > 0.4 && f.width_mm < 1.0, "{f:?}");
        assert!((f.axis[0].abs() - f64::from(c)).abs() < 0.03, "{f:?}");
    }

    #[test]
    fn hull_and_rectangle_of_simple_shapes() {
        let square = convex_hull(vec![[0, 0], [2, 0], [2, 2], [0, 2], [1, 1], [1, 0]]);
        assert_eq!(square, vec![[0, 0], [2, 0], [2, 2], [0, 2]]);
        let (l, w, _) = min_area_rectangle(&square);
        assert_eq!((l, w), (2.0, 2.0));
        // A diamond's minimum rectangle is the diamond itself turned 45 degrees.
        let diamond = convex_hull(vec![[1, 0], [2, 1], [1, 2], [0, 1]]);
        let (l, w, axis) = min_area_rectangle(&diamond);
        assert!((l - 2f64.sqrt()).abs() < 1e-12 && (w - 2f64.sqrt()).abs() < 1e-12);
        assert!((axis[0].abs() - 0.5f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn band_off_marks_nothing_and_huge_windows_are_refused() {
        let uv = square_with_hole(20);
        let s = Surface::new(&uv, 0.2, 0.0).expect("grid");
        assert!((0..uv.len()).all(|i| !s.in_band(i)));
        assert!(Surface::new(&[[0.0, 0.0], [5000.0, 5000.0]], 0.2, 1.0).is_err());
    }
}
