//! Segmentation of one analysis window: the substrate out, the top surface in.
//!
//! The window is a workpiece-frame scan (mm, +z roughly up) of a printed part on its
//! substrate: the substrate plane, the part's top several mm higher (the layer just
//! printed, with bulges and dents of up to ~1.5 mm), walls and edge roll-off between
//! them, and a few outliers. The defect stage needs the *whole* top surface with its
//! defects, planar or curved (paper Figure 8a), and a reference plane of it. So the top
//! is not taken as "the inliers of a plane": that would cut bulges and dents off and
//! lose a curved top. Instead, what is *not* top is taken away:
//!
//! 1. **Planes.** RANSAC finds the dominant plane. The points farther than
//!    `min_height` from it are searched for a second, roughly parallel plane with enough
//!    support (`min_plane_fraction` of the points). With two planes, the lower one
//!    (along +z) is the substrate; with one, the window sees only the part and there is
//!    no substrate to remove.
//! 2. **Substrate out.** Points less than `min_height` above the substrate go: the
//!    substrate, its noise, anything below it, and the feet of the walls.
//! 3. **Reference plane.** RANSAC (with its least-squares refit) on what is left gives
//!    the top's plane, facing up: the reference surface of the defect stage.
//! 4. **Above the surface, as a height field.** Seen from above, the top surface is a
//!    height field. The points are binned in small columns (`column` mm wide, across the
//!    substrate's normal); a point more than `max_height` above the median of the
//!    highest points of the 5 x 5 columns around it is stray (spatter, reflections the
//!    outlier filter kept; bulges reach ~1.5 mm). The rule is local, so it holds on a
//!    curved top, where no single plane is a fair reference. A column with fewer than 5
//!    occupied columns around it is isolated, and stray too.
//! 5. **Walls out.** A point more than `column_depth` below the highest remaining point
//!    of its column lies under the surface: a wall or roll-off below the rim, or a stray
//!    point underneath. This keeps every surface whose slope stays below
//!    `atan(column_depth / column)` (~72° with the defaults) over a column, curved or
//!    not, and so keeps bulges, dents and curved tops, while vertical walls drop out.

use layerguard_geometry::Plane;
use nalgebra::{Point3, Vector3};

use crate::PointCloud;
use crate::ransac::{RansacError, RansacParams, RansacPlane};

/// Why a window could not be segmented.
#[derive(Debug, PartialEq, thiserror::Error)]
pub enum SegmentError {
    /// A length parameter is not a positive finite number.
    #[error("segmentation parameter {name} must be finite and > 0, got {value}")]
    BadLength {
        /// Which parameter.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// `min_plane_fraction` is not inside (0, 1].
    #[error("segmentation min_plane_fraction must be inside (0, 1], got {0}")]
    BadFraction(f64),
    /// RANSAC failed (too few points, bad parameters).
    #[error(transparent)]
    Ransac(#[from] RansacError),
    /// Nothing is left above the substrate.
    #[error("no point lies more than {0} mm above the substrate: no part top in this window")]
    NoTop(f64),
}

/// Parameters of [`Segmenter`]; see the module text for what each does.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SegmentParams {
    ransac: RansacParams,
    min_height: f64,
    max_height: f64,
    column: f64,
    column_depth: f64,
    min_plane_fraction: f64,
}

impl Default for SegmentParams {
    /// `min_height` 1.0 mm, `max_height` 2.5 mm, `column` 0.25 mm, `column_depth` 0.75 mm,
    /// `min_plane_fraction` 0.01 (a thin wall in a 50 mm line holds a few per cent), RANSAC defaults.
    fn default() -> Self {
        Self {
            ransac: RansacParams::default(),
            min_height: 1.0,
            max_height: 2.5,
            column: 0.25,
            column_depth: 0.75,
            min_plane_fraction: 0.01,
        }
    }
}

impl SegmentParams {
    /// RANSAC used for both planes.
    pub fn ransac(mut self, r: RansacParams) -> Self {
        self.ransac = r;
        self
    }

    /// Height above the substrate below which points are substrate (and the gap that
    /// separates two planes), mm.
    pub fn min_height(mut self, v: f64) -> Self {
        self.min_height = v;
        self
    }

    /// Height above the local surface (median of the neighbouring column tops) above
    /// which points are stray, mm.
    pub fn max_height(mut self, v: f64) -> Self {
        self.max_height = v;
        self
    }

    /// Width of a height-field column, mm.
    pub fn column(mut self, v: f64) -> Self {
        self.column = v;
        self
    }

    /// Depth below the highest point of its column past which a point is under the
    /// surface, mm.
    pub fn column_depth(mut self, v: f64) -> Self {
        self.column_depth = v;
        self
    }

    /// Share of the points a second plane needs to count as the substrate (or top).
    pub fn min_plane_fraction(mut self, v: f64) -> Self {
        self.min_plane_fraction = v;
        self
    }

    /// Validates the parameters.
    pub fn check(self) -> Result<Segmenter, SegmentError> {
        for (name, value) in [
            ("min_height", self.min_height),
            ("max_height", self.max_height),
            ("column", self.column),
            ("column_depth", self.column_depth),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(SegmentError::BadLength { name, value });
            }
        }
        if !(self.min_plane_fraction > 0.0 && self.min_plane_fraction <= 1.0) {
            return Err(SegmentError::BadFraction(self.min_plane_fraction));
        }
        let ransac = self.ransac.check()?;
        Ok(Segmenter {
            params: self,
            ransac,
        })
    }
}

/// The segmented window.
#[derive(Clone, Debug, PartialEq)]
pub struct Segmented {
    /// The top surface, defects included, in input order.
    pub cloud: PointCloud,
    /// `keep[i]`: input point `i` is in `cloud`.
    pub keep: Vec<bool>,
    /// Reference plane of the top (RANSAC + least-squares refit), normal facing up.
    pub top: Plane,
    /// The substrate plane, when the window sees one.
    pub substrate: Option<Plane>,
    /// Points removed as substrate (step 2).
    pub removed_substrate: usize,
    /// Points removed above the surface (step 4).
    pub removed_above: usize,
    /// Points removed under the surface (step 5).
    pub removed_under: usize,
}

/// Occupied columns (of the 5 x 5 around a column, itself included) below which a
/// column's points are isolated strays; a corner of the top has 9.
const MIN_NEIGHBOUR_COLUMNS: usize = 5;

/// Occupied column (along `e1`, `e2`) to its number. FxHash: integer keys, no hostile
/// input to fear (their count is bounded by the points').
type ColumnMap = rustc_hash::FxHashMap<(i64, i64), usize>;

/// A checked segmenter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segmenter {
    params: SegmentParams,
    ransac: RansacPlane,
}

fn pick(points: &[Point3<f32>], idx: &[usize]) -> Vec<Point3<f32>> {
    idx.iter().map(|&i| points[i]).collect()
}

impl Segmenter {
    /// Shorthand for `SegmentParams::default()`.
    pub fn params() -> SegmentParams {
        SegmentParams::default()
    }

    /// Segments one window.
    pub fn segment(&self, cloud: &PointCloud) -> Result<Segmented, SegmentError> {
        let p = &self.params;
        let pts = &cloud.points;
        let n = pts.len();
        let first = self.ransac.fit(pts)?.plane;
        let away: Vec<usize> = (0..n)
            .filter(|&i| first.signed_distance_f32(&pts[i]).abs() >= p.min_height)
            .collect();
        let min_support = (p.min_plane_fraction * n as f64).ceil() as usize;
        let mut substrate = None;
        if away.len() >= min_support.max(3)
            && let Ok(second) = self.ransac.fit(&pick(pts, &away))
            && second.inliers.len() >= min_support
            && second.plane.angle_to(&first) < 30f64.to_radians()
        {
            // Which one is lower: the side of `first` the second plane's inliers are on.
            let mean_side: f64 = second
                .inliers
                .iter()
                .map(|&j| first.signed_distance_f32(&pts[away[j]]))
                .sum::<f64>()
                / second.inliers.len() as f64;
            substrate = Some(if mean_side > 0.0 { first } else { second.plane });
        }
        let mut keep = vec![true; n];
        let mut removed_substrate = 0;
        if let Some(s) = substrate {
            for (i, k) in keep.iter_mut().enumerate() {
                if s.signed_distance_f32(&pts[i]) < p.min_height {
                    *k = false;
                    removed_substrate += 1;
                }
            }
        }
        let part: Vec<usize> = (0..n).filter(|&i| keep[i]).collect();
        if part.len() < 3 {
            return Err(SegmentError::NoTop(p.min_height));
        }
        let top = if substrate.is_some() {
            self.ransac.fit(&pick(pts, &part))?.plane
        } else {
            first
        };
        let (removed_above, removed_under) =
            self.height_field(pts, &mut keep, substrate.unwrap_or(top).normal());
        let points = (0..n).filter(|&i| keep[i]).map(|i| pts[i]).collect();
        Ok(Segmented {
            cloud: PointCloud::new(points),
            keep,
            top,
            substrate,
            removed_substrate,
            removed_above,
            removed_under,
        })
    }

    /// Steps 4 and 5 on the kept points, with columns across `up`. Returns how many
    /// points each step removed.
    fn height_field(
        &self,
        pts: &[Point3<f32>],
        keep: &mut [bool],
        up: Vector3<f64>,
    ) -> (usize, usize) {
        let p = &self.params;
        // Any two axes across `up` will do.
        let seed = if up.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        let e1 = (seed - up * up.dot(&seed)).normalize();
        let e2 = up.cross(&e1);
        let idx: Vec<usize> = (0..pts.len()).filter(|&i| keep[i]).collect();
        let coords: Vec<(f64, f64, f64)> = idx
            .iter()
            .map(|&i| {
                let v = pts[i].cast::<f64>().coords;
                (v.dot(&e1) / p.column, v.dot(&e2) / p.column, v.dot(&up))
            })
            .collect();
        // The occupied columns only, numbered in a map: the grid costs memory in the
        // points, not in the window's extent (two clusters a kilometre apart, or one point
        // at 1e30, are a few more columns, not a grid of 10^13 cells).
        let key = |c: f64| c.floor() as i64; // saturates: ±inf and 1e30 are edge columns
        let mut columns = ColumnMap::default();
        let mut keys: Vec<(i64, i64)> = Vec::new();
        let cell: Vec<usize> = coords
            .iter()
            .map(|&(a, b, _)| {
                let k = (key(a), key(b));
                *columns.entry(k).or_insert_with(|| {
                    keys.push(k);
                    keys.len() - 1
                })
            })
            .collect();
        let column_tops = |alive: &dyn Fn(usize) -> bool| {
            let mut top = vec![f64::NEG_INFINITY; keys.len()];
            for (j, &(_, _, h)) in coords.iter().enumerate() {
                if alive(j) {
                    top[cell[j]] = top[cell[j]].max(h);
                }
            }
            top
        };
        let top = column_tops(&|_| true);
        let mut local = vec![f64::NEG_INFINITY; keys.len()];
        let mut around = Vec::with_capacity(25);
        for (c, &(ka, kb)) in keys.iter().enumerate() {
            around.clear();
            for da in -2..=2i64 {
                for db in -2..=2i64 {
                    let near = (ka.saturating_add(da), kb.saturating_add(db));
                    // Saturated keys repeat at the ends of i64: count each column once.
                    if (da != 0 || db != 0) && near == (ka, kb) {
                        continue;
                    }
                    if let Some(&n) = columns.get(&near) {
                        around.push(top[n]);
                    }
                }
            }
            // A column with almost no occupied neighbour is no surface: all stray.
            if around.len() < MIN_NEIGHBOUR_COLUMNS {
                continue;
            }
            let mid = around.len() / 2;
            around.select_nth_unstable_by(mid, f64::total_cmp);
            local[c] = around[mid];
        }
        let stray: Vec<bool> = coords
            .iter()
            .enumerate()
            .map(|(j, c)| c.2 > local[cell[j]] + p.max_height)
            .collect();
        let top = column_tops(&|j| !stray[j]);
        let (mut above, mut under) = (0, 0);
        for (j, &i) in idx.iter().enumerate() {
            if stray[j] {
                keep[i] = false;
                above += 1;
            } else if coords[j].2 < top[cell[j]] - p.column_depth {
                keep[i] = false;
                under += 1;
            }
        }
        (above, under)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// What a point of a synthetic window is, for checking the segmentation.
    #[derive(Clone, Copy, PartialEq, Debug)]
    enum Truth {
        Substrate,
        Top,
        /// A wall point and the height of the rim above it.
        Wall(f64),
        Stray,
    }

    /// A window on a grid of `step` mm: substrate at z = 0, a block 4 mm high for
    /// |x| < 6 whose top is `top(x, y)`, vertical walls sampled at the block's edges, and
    /// stray points.
    fn window(seed: u64, top: impl Fn(f64, f64) -> f64) -> (PointCloud, Vec<Truth>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let step = 0.1;
        let (mut pts, mut truth) = (Vec::new(), Vec::new());
        let mut push = |p: Point3<f64>, t| {
            pts.push(p.cast::<f32>());
            truth.push(t);
        };
        for i in 0..=200 {
            for j in 0..=80 {
                let (x, y) = (i as f64 * step - 10.0, j as f64 * step);
                let noise = rng.gen_range(-0.01..0.01);
                if x.abs() < 6.0 {
                    push(Point3::new(x, y, top(x, y) + noise), Truth::Top);
                } else {
                    push(Point3::new(x, y, noise), Truth::Substrate);
                }
            }
        }
        for j in 0..=80 {
            for h in 1..36 {
                let (y, z) = (j as f64 * step, h as f64 * 0.1);
                for x in [-5.95, 5.95] {
                    let rim = top(x, y);
                    if z < rim - 0.05 {
                        push(Point3::new(x, y, z), Truth::Wall(rim));
                    }
                }
            }
        }
        for _ in 0..40 {
            let (x, y) = (rng.gen_range(-9.0..9.0), rng.gen_range(0.0..8.0));
            push(
                Point3::new(x, y, top(x.clamp(-5.9, 5.9), y) + rng.gen_range(3.0..6.0)),
                Truth::Stray,
            );
        }
        (PointCloud::new(pts), truth)
    }

    fn check(cloud: &PointCloud, truth: &[Truth], seg: &Segmented) {
        for (i, t) in truth.iter().enumerate() {
            match t {
                Truth::Top => assert!(seg.keep[i], "top point {i} {:?} lost", cloud.points[i]),
                Truth::Substrate | Truth::Stray => {
                    assert!(!seg.keep[i], "{t:?} point {i} {:?} kept", cloud.points[i])
                }
                // Of the walls only a fringe under the rim (column_depth) may stay.
                Truth::Wall(rim) => {
                    let z = f64::from(cloud.points[i].z);
                    assert!(
                        !seg.keep[i] || z > rim - 0.75 - 0.02,
                        "wall point {i} at {z} kept, rim at {rim}"
                    );
                }
            }
        }
        let walls = truth.iter().filter(|t| matches!(t, Truth::Wall(_))).count();
        let kept_walls = (0..truth.len())
            .filter(|&i| matches!(truth[i], Truth::Wall(_)) && seg.keep[i])
            .count();
        assert!(
            kept_walls * 2 < walls,
            "{kept_walls} of {walls} wall points kept"
        );
    }

    #[test]
    fn flat_top_with_a_bulge_and_a_dent_is_kept_whole() {
        let top = |x: f64, y: f64| {
            let bulge = 1.5 * (-((x - 2.0).powi(2) + (y - 4.0).powi(2)) / 0.5).exp();
            let dent = -1.5 * (-((x + 2.5).powi(2) + (y - 3.0).powi(2)) / 0.5).exp();
            4.0 + bulge + dent
        };
        let (cloud, truth) = window(1, top);
        let seg = Segmenter::params()
            .check()
            .expect("valid")
            .segment(&cloud)
            .expect("segment");
        check(&cloud, &truth, &seg);
        let s = seg.substrate.expect("substrate seen");
        assert!(s.signed_distance(&Point3::new(0.0, 0.0, 0.0)).abs() < 0.01);
        assert!((seg.top.signed_distance(&Point3::new(0.0, 0.0, 4.0))).abs() < 0.01);
        assert!(seg.top.normal().z > 0.999);
    }

    #[test]
    fn curved_top_is_kept_whole() {
        // A crowned top, 3 mm lower at the edges than in the middle (paper Figure 8a).
        let (cloud, truth) = window(2, |x: f64, _| 6.0 - 3.0 * (x / 6.0).powi(2));
        let seg = Segmenter::params()
            .check()
            .expect("valid")
            .segment(&cloud)
            .expect("segment");
        check(&cloud, &truth, &seg);
    }

    #[test]
    fn a_window_on_the_part_alone_has_no_substrate() {
        let (cloud, truth) = window(3, |_, _| 4.0);
        let only_top: Vec<usize> = (0..truth.len())
            .filter(|&i| truth[i] == Truth::Top)
            .collect();
        let top_cloud = PointCloud::new(only_top.iter().map(|&i| cloud.points[i]).collect());
        let seg = Segmenter::params()
            .check()
            .expect("valid")
            .segment(&top_cloud)
            .expect("segment");
        assert!(seg.substrate.is_none());
        assert_eq!(seg.cloud.len(), top_cloud.len());
    }

    #[test]
    fn points_a_kilometre_away_or_at_1e30_are_strays_not_a_huge_grid() {
        // Before the column map, the dense grid over this window's extent asked for
        // 10^13 cells (1 km) or overflowed (1e30): an abort, not an answer.
        let (cloud, truth) = window(4, |_, _| 4.0);
        let mut pts = cloud.points.clone();
        let mut far_truth = truth.clone();
        for p in [
            Point3::new(1.0e6, 3.0, 4.0),
            Point3::new(1.0e6 + 0.1, 3.0, 4.0),
            Point3::new(-2.0, 1.0e6, 4.5),
            Point3::new(1.0e30, -1.0e30, 4.0),
            Point3::new(f32::MAX, f32::MAX, 4.0),
        ] {
            pts.push(p);
            far_truth.push(Truth::Stray);
        }
        let far = PointCloud::new(pts);
        let seg = Segmenter::params()
            .check()
            .expect("valid")
            .segment(&far)
            .expect("segment");
        check(&far, &far_truth, &seg);
    }

    #[test]
    fn bad_parameters_are_refused() {
        assert!(matches!(
            Segmenter::params().column(0.0).check(),
            Err(SegmentError::BadLength { name: "column", .. })
        ));
        assert!(matches!(
            Segmenter::params().min_plane_fraction(0.0).check(),
            Err(SegmentError::BadFraction(_))
        ));
        assert!(
            Segmenter::params()
                .ransac(RansacPlane::params().max_iterations(0))
                .check()
                .is_err()
        );
    }
}
