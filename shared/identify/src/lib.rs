//! layerguard-identify: from the segmented top of the layer just printed to located defect
//! regions and the feature vector a classifier reads (the paper's Subprocess 3, section 2.4).
//!
//! One entry point, [`identify`], does in order:
//! 1. **reference plane** — given (CAD coefficients in the config), supplied by the caller (a
//!    `--plane` flag, or the cleaning stage's RANSAC plane), or fitted robustly
//!    ([`reference`]: the least-squares plane of the points within three robust standard
//!    deviations of it, so a bulge can neither lift nor tilt it, while a wavy layer gets the
//!    middle of its ripple). The plane is turned to face `+z`: above the layer is positive.
//!    A fitted plane is checked against a substrate the segmentation left in the window
//!    ([`top`]): then the top is the surface above it, and the lower one is dropped. Then it is
//!    checked against the window's plateau ([`reference::settle_on_plateau`]): one large
//!    defect of one sign (a trench along a thin wall, a pit over a third of a ring's top) pulls
//!    and tilts a least-squares plane off the layer's top, and the plane holding the most
//!    points within `±t/4` replaces it when no second level rivals it (a ripple's crests and
//!    troughs do). Points more than `max_defect_height_mm` from the plane are not on the top;
//! 2. **distances and split** — signed distance `d` of every point (paper Eq. 3). A point far
//!    under the highest point of its grid cell is not on the surface (`under_surface_mm`:
//!    reflection streaks, the rim of a wall) and joins no set. Near the border the window's own
//!    roll-off, measured from the outline inwards, is taken off `d` ([`rolloff`]). Then the
//!    split of Eq. 4 at `t/2`: `P_U` (`d > t/2`), `P_L` (`d < −t/2`), `P_O` (the rest);
//! 3. **DBSCAN** ([`dbscan`], scikit-learn's semantics) on each set separately. A cluster of
//!    `P_L` that lies wholly inside the *edge band* along the outline of the top surface
//!    ([`surface`]) is the steep rim of the layer's border rolling off; one that reaches past
//!    the band is a dent, its part in the band included (a collapsed edge is deepest at the
//!    border);
//! 4. **regions** ([`region`]) — each cluster located in the workpiece frame: bulge, dent,
//!    roll-off or flat, with point count, centroid, box, peak deviation, area and in-plane
//!    bounding rectangle. Bulges and dents are marked specks (no defect candidate) when under
//!    `min_region_area_mm2`, when their peak stays within `min_peak_layers · t` of the plane
//!    or does not pass `t/2` by three times the window's measured noise ([`NOISE_PEAKS`]: the
//!    noise is the spread of the heights within a grid cell, so the threshold follows the
//!    sensor, not one generator), or, for a bulge, when it floats above the surface instead of
//!    rising from it;
//! 5. **features** ([`features`]) — the paper's 12 (Table 1) and 7 more, in a fixed order.
//!
//! [`spearman`] holds Eq. 5 and the feature selection the training command runs over a dataset.
//!
//! # How the nuisances are kept apart from defects
//!
//! - *Rough defect-free tops* (track scallops, roughness well under `t/2`): few points pass
//!   `±t/2`, and those that do are scattered. DBSCAN calls a point noise unless `min_pts`
//!   points lie within `eps`, and a cluster that forms anyway on a crest is a speck, too small
//!   or too shallow: neither enters the features. Rq measures the roughness itself.
//! - *Edge roll-off* (the rounded shoulder of the top layer's border drops below `−t/2`, from
//!   0.2 mm wide and a fraction of a layer deep to 2.5 mm and two layers): the window measures
//!   the profile of its rolling border and lifts the points near it by that much
//!   ([`rolloff`]), so neither the roll-off nor the texture riding on it reaches `−t/2`,
//!   however wide it is. Roll-off is judged along the edge: a stretch of border rolls only
//!   when the border within 10 mm of it rolls too, so a collapsed edge on a border that does
//!   not roll is no profile to lift it by, and on one that does it is deeper than the
//!   profile and stays below `−t/2`. What is left below `−t/2` wholly within `edge_band_mm`
//!   of the outline (the steep outer rim, mixed pixels) forms `RollOff` regions; a cluster
//!   reaching further in is a `Dent`. The outline is the boundary to the *outside* of the
//!   footprint: a shadowed hole inside a pit does not make an outline, and the band is a
//!   fraction of a millimetre, so a pit on a 2 mm wall keeps its whole top.
//! - *Leftover outliers and reflections*: isolated points are DBSCAN noise in whatever set they
//!   fall; a clump of spatter is a speck; a streak of points displaced behind the surface is
//!   under the surface; a patch floating above it is a detached speck. The robust plane fit
//!   ignores all of them.
//! - *A substrate in the window* (a thin wall seen with its substrate, a part lower than the
//!   cleaning stage's `min_height`): [`top`] finds the top above it. What the cleaning stage
//!   removed of such a part (the bottom of a dent closer to the substrate than `min_height`) is
//!   not in the window, and no identification can see it.
//!
//! # Performance
//!
//! `cargo run --release -p layerguard-identify --example bench_identify` identifies a
//! 202 500-point window and prints the stage timings; `bench/identify/` runs our DBSCAN, linfa's
//! and scikit-learn's on the same points. Measured there (2 shared cores): our DBSCAN with the
//! grid search took 22 ms of CPU, with kiddo's k-d tree 820 ms, scikit-learn 1.15 s and linfa
//! 2.4 s, with labels identical to scikit-learn's for every point; so the grid is the default
//! and linfa is only a dev-dependency, the peer of a test and of the benchmark. The whole of
//! `identify` on that window: 39 ms of CPU, 60 ms wall (median; the machine's load was 8).

pub mod dbscan;
pub mod features;
pub mod params;
pub mod reference;
pub mod region;
pub mod rolloff;
pub mod spearman;
pub mod surface;
pub mod top;

use std::borrow::Cow;
use std::time::Instant;

use layerguard_geometry::{Plane, PlaneError};
use nalgebra::Point3;
use serde::Serialize;

pub use dbscan::{
    Clustering, DbscanError, DbscanParams, DbscanValidParams, NeighbourSearch, dbscan,
};
pub use features::{FEATURE_COUNT, Features, NAMES, PAPER_FEATURE_COUNT};
pub use params::{IdentifyParams, IdentifyValidParams, ParamError, PlaneSource};
pub use reference::{FitReport, fit_reference_plane};
pub use region::{Aabb, Region, RegionKind};
pub use spearman::{
    ClassTarget, CorrelationError, Selection, SelectionParams, SelectionValidParams,
    select_features, spearman, spearman_matrix,
};

use region::plane_axes;
use rolloff::RollOff;
use surface::Surface;

/// Why a window could not be identified.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum IdentifyError {
    /// The window has no point.
    #[error("the window has no point")]
    Empty,
    /// A point has a NaN or infinite coordinate (the cleaning stage removes them, so one here
    /// means a broken upstream; nothing computed from the window would be trustworthy).
    #[error("point {index} of the window has a non-finite coordinate")]
    NonFinite {
        /// Index of the first such point.
        index: usize,
    },
    /// The plane source is `supplied` and no plane was passed.
    #[error("the plane source is `supplied` but no reference plane was passed")]
    NoPlane,
    /// The plane could not be fitted (fewer than three points not on one line near it).
    #[error("no reference plane could be fitted: {0}")]
    Plane(#[from] PlaneError),
    /// The window's footprint is too large for the in-plane grid.
    #[error(
        "the window spans {u_mm:.0} x {v_mm:.0} mm in the plane, more than {} cells of {cell_mm} mm",
        surface::MAX_CELLS
    )]
    WindowTooLarge {
        /// Extent along the plane's first axis, mm.
        u_mm: f64,
        /// Extent along the second axis, mm.
        v_mm: f64,
        /// Cell side, mm.
        cell_mm: f64,
    },
    /// DBSCAN failed.
    #[error("clustering failed: {0}")]
    Dbscan(#[from] DbscanError),
}

/// Where the plane used came from.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PlaneOrigin {
    /// The config's coefficients.
    Given,
    /// The plane passed to [`identify`].
    Supplied,
    /// Fitted to the window; `seeded` when a passed plane was the start.
    Fitted {
        /// The fit's passes and inliers.
        report: FitReport,
        /// Whether a passed plane seeded the fit.
        seeded: bool,
    },
}

/// Sizes of the sets of Eq. 4, and what DBSCAN left as noise.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct SplitCounts {
    /// Points in the window.
    pub points: usize,
    /// Points not on the top, in no set: a lower surface left out (see [`top`]) when the
    /// fitted plane first landed on a substrate the segmentation kept, and any point more than
    /// `max_defect_height_mm` from the plane (a patch of substrate or the foot of a wall seen
    /// past the part's border; no defect is that deep or high).
    pub off_top: usize,
    /// Points more than `under_surface_mm` below the highest point of their grid cell, in no
    /// set: not on the top surface (reflection streaks, the rim of a wall seen from the side).
    pub under_surface: usize,
    /// `P_U`: `d > t/2`.
    pub upper: usize,
    /// `P_L`: `d < −t/2`, edge band included.
    pub lower: usize,
    /// The part of `P_L` inside the edge band (roll-off candidates).
    pub lower_in_edge_band: usize,
    /// `P_O`: `|d| ≤ t/2`.
    pub inline: usize,
    /// Points DBSCAN left as noise, all sets together.
    pub noise: usize,
}

/// Wall-clock time of each stage, milliseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Timings {
    /// Reference plane (the fit, when fitted).
    pub plane_ms: f64,
    /// Distances, in-plane coordinates and the split.
    pub split_ms: f64,
    /// In-plane grid: footprint, outline, edge band.
    pub surface_ms: f64,
    /// DBSCAN on the four sets.
    pub dbscan_ms: f64,
    /// Regions and features.
    pub regions_ms: f64,
    /// Everything.
    pub total_ms: f64,
}

/// The result of [`identify`].
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Identification {
    /// The reference plane used, facing `+z`.
    pub plane: Plane,
    /// Where it came from.
    pub plane_origin: PlaneOrigin,
    /// Set sizes.
    pub split: SplitCounts,
    /// In-plane area of the window's footprint, mm².
    pub window_area_mm2: f64,
    /// Every region: bulges, dents, roll-offs, flats in that order, each kind largest first.
    pub regions: Vec<Region>,
    /// The feature vector.
    pub features: Features,
    /// For each input point, the index in `regions` of its region (`None`: DBSCAN noise).
    #[serde(skip)]
    pub point_regions: Vec<Option<u32>>,
    /// Stage timings.
    pub timings: Timings,
}

impl Identification {
    /// The bulge and dent regions that are not specks: the located defect candidates.
    pub fn defect_regions(&self) -> impl Iterator<Item = &Region> {
        self.regions
            .iter()
            .filter(|r| matches!(r.kind, RegionKind::Bulge | RegionKind::Dent) && !r.speck)
    }
}

fn ms(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}

/// How many noise standard deviations a region's peak must reach past `t/2`.
pub const NOISE_PEAKS: f64 = 3.0;

/// The four sets DBSCAN runs on, in region order.
const SETS: [RegionKind; 4] = [
    RegionKind::Bulge,
    RegionKind::Dent,
    RegionKind::RollOff,
    RegionKind::Flat,
];

/// Identifies one window: `points` the segmented top surface in the workpiece frame (mm),
/// `plane` a reference plane if the caller has one — used as is with
/// [`PlaneSource::Supplied`], as the start of the fit with [`PlaneSource::Fit`], ignored with
/// [`PlaneSource::Given`].
pub fn identify(
    points: &[Point3<f32>],
    plane: Option<Plane>,
    params: &IdentifyValidParams,
) -> Result<Identification, IdentifyError> {
    let start = Instant::now();
    if points.is_empty() {
        return Err(IdentifyError::Empty);
    }
    if let Some(index) = points.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
        return Err(IdentifyError::NonFinite { index });
    }
    let total = points.len();
    let p = params.params();
    let half = params.half_layer_mm();

    let (plane, plane_origin) = match p.plane {
        PlaneSource::Given(given) => (given.facing_up(), PlaneOrigin::Given),
        PlaneSource::Supplied => (
            plane.ok_or(IdentifyError::NoPlane)?.facing_up(),
            PlaneOrigin::Supplied,
        ),
        PlaneSource::Fit => {
            let (fitted, report) = fit_reference_plane(points, plane)?;
            (
                fitted,
                PlaneOrigin::Fitted {
                    report,
                    seeded: plane.is_some(),
                },
            )
        }
    };
    // A fitted plane may have landed on a substrate the segmentation left in the window.
    let (plane, plane_origin, kept) = match plane_origin {
        PlaneOrigin::Fitted { report, seeded } => match top::upper_top(
            points,
            &plane,
            report.band_mm,
            p.layer_thickness_mm,
            p.max_defect_height_mm,
        )? {
            Some(upper) => (
                upper.plane,
                PlaneOrigin::Fitted {
                    report: upper.report,
                    seeded,
                },
                Some(upper.kept),
            ),
            None => (plane, plane_origin, None),
        },
        other => (plane, other, None),
    };
    // A large defect of one sign may have pulled the fitted plane off the layer's plateau, or
    // one side of a thin wall may have tilted it across the wall.
    let plane = match plane_origin {
        PlaneOrigin::Fitted { .. } => {
            let on_top: Cow<'_, [Point3<f32>]> = match &kept {
                Some(k) => Cow::Owned(k.iter().map(|&i| points[i as usize]).collect()),
                None => Cow::Borrowed(points),
            };
            let plane = reference::settle_on_plateau(&on_top, &plane, p.layer_thickness_mm)
                .unwrap_or(plane);
            // Across a thin wall, the tilt is the wall's cross-sections' own, unless that
            // drops a good share of the top from the plateau: a trench or ridge along one side
            // over most of the wall tilts every cross-section (seen 6-7 degrees on walls
            // leaning under 1, their plateau holding 22-37 % less).
            let t = p.layer_thickness_mm;
            match reference::level_across_wall(&on_top, &plane) {
                Some(levelled)
                    if reference::plateau_hold(&on_top, &levelled, t) as f64
                        >= reference::LEVELLED_HOLD
                            * reference::plateau_hold(&on_top, &plane, t) as f64 =>
                {
                    levelled
                }
                _ => plane,
            }
        }
        _ => plane,
    };
    // Nothing this far from the top's plane is on the top (and it would widen the footprint).
    let on_top =
        |i: u32| plane.signed_distance_f32(&points[i as usize]).abs() <= p.max_defect_height_mm;
    let kept = match kept {
        Some(kept) => Some(
            kept.into_iter()
                .filter(|&i| on_top(i))
                .collect::<Vec<u32>>(),
        ),
        None if (0..total as u32).all(on_top) => None,
        None => Some((0..total as u32).filter(|&i| on_top(i)).collect()),
    };
    if kept.as_ref().is_some_and(Vec::is_empty) {
        return Err(IdentifyError::Empty);
    }
    let window: Cow<'_, [Point3<f32>]> = match &kept {
        Some(kept) => Cow::Owned(kept.iter().map(|&i| points[i as usize]).collect()),
        None => Cow::Borrowed(points),
    };
    let points = &window[..];
    let mut timings = Timings {
        plane_ms: ms(start),
        ..Timings::default()
    };

    let stage = Instant::now();
    let axes = plane_axes(&plane.normal());
    let mut local: Vec<Point3<f32>> = points
        .iter()
        .map(|q| {
            let w = q.coords.cast::<f64>();
            Point3::new(
                w.dot(&axes.u) as f32,
                w.dot(&axes.v) as f32,
                plane.signed_distance_f32(q) as f32,
            )
        })
        .collect();
    timings.split_ms = ms(stage);

    let stage = Instant::now();
    let uv: Vec<[f32; 2]> = local.iter().map(|l| [l.x, l.y]).collect();
    let mut surface = Surface::new(&uv, p.cell_mm, p.edge_band_mm).map_err(|e| {
        IdentifyError::WindowTooLarge {
            u_mm: e.u_mm,
            v_mm: e.v_mm,
            cell_mm: p.cell_mm,
        }
    })?;
    drop(uv);
    let half32 = half as f32;
    // A point deep under the highest point of its cell is not on the surface (`None`).
    let step = p.under_surface_mm as f32;
    let tops = surface.cell_tops(&local);
    let on_surface: Vec<Option<f32>> = local
        .iter()
        .enumerate()
        .map(|(i, l)| (tops[surface.cell(i)] - l.z <= step).then_some(l.z))
        .collect();
    drop(tops);
    let rolloff = RollOff::measure(&surface, &on_surface, half32, p.rolloff_profile_mm);
    for (i, l) in local.iter_mut().enumerate() {
        l.z = rolloff.lift(surface.cell(i), l.z);
    }
    let noise_mm = surface.noise(&on_surface);
    timings.surface_ms = ms(stage);

    let stage = Instant::now();
    let mut sets: [Vec<u32>; 4] = Default::default();
    let mut under = 0;
    let mut in_band = 0;
    let mut inline_d2 = 0.0f64;
    for (i, l) in local.iter().enumerate() {
        if on_surface[i].is_none() {
            under += 1;
            continue;
        }
        let set = if l.z > half32 {
            0
        } else if l.z < -half32 {
            in_band += usize::from(surface.in_band(i));
            1
        } else {
            inline_d2 += f64::from(l.z) * f64::from(l.z);
            3
        };
        sets[set].push(i as u32);
    }
    drop(on_surface);
    let inline_rq = if sets[3].is_empty() {
        0.0
    } else {
        (inline_d2 / sets[3].len() as f64).sqrt()
    };
    timings.split_ms += ms(stage);

    let stage = Instant::now();
    let mut clusters: Vec<(RegionKind, Vec<u32>)> = Vec::new();
    let mut noise = 0;
    for (kind, members) in SETS.iter().zip(&sets) {
        let coords: Vec<Point3<f32>> = members.iter().map(|&i| local[i as usize]).collect();
        let clustering = dbscan(&coords, params.dbscan())?;
        noise += clustering.noise();
        let mut groups: Vec<Vec<u32>> = vec![Vec::new(); clustering.clusters];
        for (&i, label) in members.iter().zip(&clustering.labels) {
            if let Some(c) = label {
                groups[*c as usize].push(i);
            }
        }
        // `P_L` is clustered whole: a cluster that lies wholly in the edge band is the rim of
        // the border rolling off; one that reaches past it (a collapsed edge, a pit at the
        // border) is a dent, rim included.
        clusters.extend(groups.into_iter().map(|g| {
            let kind = match kind {
                RegionKind::Dent if g.iter().all(|&i| surface.in_band(i as usize)) => {
                    RegionKind::RollOff
                }
                k => *k,
            };
            (kind, g)
        }));
    }
    timings.dbscan_ms = ms(stage);

    let stage = Instant::now();
    let limits = region::SpeckLimits {
        min_area_mm2: p.min_region_area_mm2,
        // A region must rise past `t/2` by more than the noise does: its peak is the largest
        // of many noisy heights.
        min_peak_mm: (p.min_peak_layers * p.layer_thickness_mm).max(half + NOISE_PEAKS * noise_mm),
        half_layer_mm: half,
        attach_mm: f64::from(params.dbscan().eps_mm()),
    };
    let mut regions: Vec<(Region, Vec<u32>)> = clusters
        .into_iter()
        .map(|(kind, members)| {
            let footprint = surface.footprint(&members);
            let region =
                region::describe(kind, &members, points, &local, &axes, &footprint, &limits);
            (region, members)
        })
        .collect();
    // Stable: kinds stay in set order, each kind largest first, ties in cluster order.
    regions.sort_by(|(a, _), (b, _)| {
        let rank = |k: RegionKind| SETS.iter().position(|s| *s == k);
        rank(a.kind)
            .cmp(&rank(b.kind))
            .then(b.area_mm2.total_cmp(&a.area_mm2))
    });
    let mut point_regions = vec![None; total];
    for (r, (_, members)) in regions.iter().enumerate() {
        for &i in members {
            let original = kept.as_ref().map_or(i, |k| k[i as usize]);
            point_regions[original as usize] = Some(r as u32);
        }
    }
    let regions: Vec<Region> = regions.into_iter().map(|(r, _)| r).collect();
    let window_area_mm2 = surface.window_area_mm2();
    let features = features::compute(&regions, window_area_mm2, inline_rq);
    timings.regions_ms = ms(stage);
    timings.total_ms = ms(start);

    let [upper, lower, _, inline] = sets.map(|s| s.len());
    Ok(Identification {
        plane,
        plane_origin,
        split: SplitCounts {
            points: total,
            off_top: total - points.len(),
            under_surface: under,
            upper,
            lower,
            lower_in_edge_band: in_band,
            inline,
            noise,
        },
        window_area_mm2,
        regions,
        features,
        point_regions,
        timings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    const FLAT: f32 = 0.01;

    fn xy(i: usize, j: usize) -> (f32, f32) {
        (0.05 + 0.1 * i as f32, 0.05 + 0.1 * j as f32)
    }

    /// An `nx` x `ny` grid of points 0.1 mm apart at `z(x, y)` plus a 0.01 mm texture.
    fn textured(nx: usize, ny: usize, z: impl Fn(f32, f32) -> f32) -> Vec<Point3<f32>> {
        let mut pts = Vec::with_capacity(nx * ny);
        for i in 0..nx {
            for j in 0..ny {
                let (x, y) = (0.05 + 0.1 * i as f32, 0.05 + 0.1 * j as f32);
                pts.push(Point3::new(x, y, z(x, y) + 0.01 * ((i + j) % 3) as f32));
            }
        }
        pts
    }

    /// A 10 x 10 mm top, one point per 0.1 mm at the centres of a 0.2 mm grid's quarter cells,
    /// at `z(i, j)`; `None` leaves the point out.
    fn top(z: impl Fn(usize, usize) -> Option<f32>) -> Vec<Point3<f32>> {
        let mut pts = Vec::new();
        for i in 0..100 {
            for j in 0..100 {
                if let Some(z) = z(i, j) {
                    let (x, y) = xy(i, j);
                    pts.push(Point3::new(x, y, z));
                }
            }
        }
        pts
    }

    /// The hand-built window: flat at ±0.01 (checkerboard); a two-level bulge of 10 x 6 points
    /// (0.3 and 0.5 mm); a two-level dent of 8 x 12 points (−0.3 and −0.5 mm); a 4 x 4 speck at
    /// 0.3 mm; three isolated outliers at 0.3 mm.
    fn hand_built() -> Vec<Point3<f32>> {
        top(|i, j| {
            Some(match (i, j) {
                (20..25, 20..26) => 0.3,
                (25..30, 20..26) => 0.5,
                (60..64, 60..72) => -0.3,
                (64..68, 60..72) => -0.5,
                (40..44, 40..44) => 0.3,
                (80, 10) | (10, 80) | (85, 85) => 0.3,
                _ if (i + j) % 2 == 0 => FLAT,
                _ => -FLAT,
            })
        })
    }

    fn z_plane() -> Plane {
        Plane::from_coefficients(0.0, 0.0, 1.0, 0.0).expect("plane")
    }

    /// The given z = 0 plane; regions of 0.2 mm² and more count (the hand-built ones are
    /// small).
    fn given(edge_band_mm: f64) -> IdentifyValidParams {
        IdentifyParams::new()
            .plane(PlaneSource::Given(z_plane()))
            .edge_band(edge_band_mm)
            .min_region_area(0.2)
            .check()
            .expect("params")
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-5
    }

    #[test]
    fn features_of_a_hand_built_cloud_equal_hand_computed_values() {
        let id = identify(&hand_built(), None, &given(0.0)).expect("identify");
        // Hand computation (cells of 0.2 mm, the window 50 x 50 cells = 100 mm²):
        // bulge 60 points, 30 at 0.3 and 30 at 0.5: max 0.5, mean 0.4, std 0.1; it covers
        // 5 x 3 cells = 0.6 mm², rectangle 1.0 x 0.6 mm.
        // dent 96 points, 48 at −0.3 and 48 at −0.5: depth max 0.5, mean 0.4, std 0.1; 4 x 6
        // cells = 0.96 mm², rectangle 1.2 x 0.8 mm.
        let expected = [
            ("MaxBH", 0.5),
            ("MeanBH", 0.4),
            ("StdBH", 0.1),
            ("MaxDD", 0.5),
            ("MeanDD", 0.4),
            ("StdDD", 0.1),
            ("%B", 0.6),
            ("%D", 0.96),
            ("SizeB", 1.0 * 0.6),
            ("SizeD", 1.2 * 0.8),
            ("ARB", 1.0 / 0.6),
            ("ARD", 1.2 / 0.8),
            ("NB", 1.0),
            ("ND", 1.0),
            ("VolB", 0.6 * 0.4),
            ("VolD", 0.96 * 0.4),
            ("%E", 0.0),
            ("MaxED", 0.0),
            ("Rq", f64::from(FLAT)),
        ];
        assert_eq!(expected.len(), FEATURE_COUNT);
        for (name, value) in expected {
            let got = id.features.get(name).expect("named");
            assert!(close(got, value), "{name}: {got} != {value}");
        }
        assert!(close(id.window_area_mm2, 100.0));
        assert_eq!(
            id.split,
            SplitCounts {
                points: 10_000,
                off_top: 0,
                under_surface: 0,
                upper: 79,
                lower: 96,
                lower_in_edge_band: 0,
                inline: 9825,
                noise: 3
            }
        );
        assert_eq!(id.plane_origin, PlaneOrigin::Given);
    }

    #[test]
    fn regions_are_located_in_the_workpiece_frame() {
        let pts = hand_built();
        let id = identify(&pts, None, &given(0.0)).expect("identify");
        let kinds: Vec<(RegionKind, bool, usize)> = id
            .regions
            .iter()
            .map(|r| (r.kind, r.speck, r.points))
            .collect();
        assert_eq!(
            kinds,
            vec![
                (RegionKind::Bulge, false, 60),
                (RegionKind::Bulge, true, 16),
                (RegionKind::Dent, false, 96),
                (RegionKind::Flat, false, 9825)
            ]
        );
        let bulge = &id.regions[0];
        assert!((bulge.centroid - Point3::new(2.5, 2.3, 0.4)).norm() < 1e-5);
        assert!((bulge.bbox.min - Point3::new(2.05, 2.05, 0.3)).norm() < 1e-5);
        assert!((bulge.bbox.max - Point3::new(2.95, 2.55, 0.5)).norm() < 1e-5);
        assert!(close(bulge.peak_deviation_mm, 0.5));
        assert!(close(bulge.major_axis.x.abs(), 1.0));
        let dent = &id.regions[2];
        assert!(close(dent.peak_deviation_mm, -0.5));
        assert!(close(dent.length_mm, 1.2) && close(dent.width_mm, 0.8));
        assert!(
            close(dent.major_axis.y.abs(), 1.0),
            "the dent is long along y"
        );
        assert!((dent.centroid - Point3::new(6.4, 6.6, -0.4)).norm() < 1e-5);
        assert_eq!(id.defect_regions().count(), 2);
        // Every point of the bulge maps to region 0; outliers map to none.
        for (p, r) in pts.iter().zip(&id.point_regions) {
            if (2.0..3.0).contains(&p.x) && (2.0..2.6).contains(&p.y) {
                assert_eq!(*r, Some(0));
            }
        }
        assert_eq!(id.point_regions.iter().filter(|r| r.is_none()).count(), 3);
    }

    #[test]
    fn a_spike_steeper_than_45_degrees_is_a_speck_and_a_dome_of_its_size_is_a_bulge() {
        // Two stepped humps of 8 x 8 points (0.64 mm² of 0.2 mm cells, radius 0.45 mm) on a
        // flat top, t = 0.25, in rings 0.1 mm apart that one DBSCAN cluster chains: a spike
        // rising to 0.95 mm (0.83 mm past t/2) and a dome rising to 0.35 mm (0.23 mm past
        // t/2). Both have flanks just past t/2.
        let hump = |i: usize, j: usize, x0: usize, step: f32| {
            let (a, b) = (i.checked_sub(x0)?, j.checked_sub(40)?);
            let ring = a
                .min(b)
                .min(7usize.checked_sub(a)?)
                .min(7usize.checked_sub(b)?);
            Some(0.2 + step * ring as f32)
        };
        let pts = top(|i, j| {
            Some(
                hump(i, j, 20, 0.25)
                    .or_else(|| hump(i, j, 60, 0.05))
                    .unwrap_or(if (i + j) % 2 == 0 { FLAT } else { -FLAT }),
            )
        });
        let id = identify(&pts, None, &given(0.0)).expect("identify");
        let bulges: Vec<(bool, f32)> = id
            .regions
            .iter()
            .filter(|r| r.kind == RegionKind::Bulge)
            .map(|r| (r.speck, r.centroid.x as f32))
            .collect();
        assert_eq!(bulges.len(), 2, "{bulges:?}");
        for (speck, x) in bulges {
            assert_eq!(
                speck,
                x < 4.0,
                "the spike (x 2.4) is a speck, the dome (x 6.4) is not"
            );
        }
        assert_eq!(id.defect_regions().count(), 1);
    }

    #[test]
    fn edge_roll_off_is_not_a_dent_but_an_inner_dent_with_a_shadow_is() {
        // Outer 0.3 mm of the border drops to −0.3 mm (roll-off); a pit in the middle with a
        // shadowed (missing) centre; a collapsed edge reaching 2.5 mm in from the border.
        let pts = top(|i, j| {
            let border = i.min(j).min(99 - i).min(99 - j);
            match (i, j) {
                (48..52, 48..52) => None,
                (44..56, 44..56) => Some(-0.4),
                (0..25, 70..80) => Some(-0.6),
                _ if border < 3 => Some(-0.3),
                _ => Some(0.0),
            }
        });
        // The fixed band alone: the measured roll-off profile off.
        let band_only = IdentifyParams::new()
            .plane(PlaneSource::Given(z_plane()))
            .edge_band(1.0)
            .rolloff_profile(0.0)
            .check()
            .expect("params");
        let id = identify(&pts, None, &band_only).expect("identify");
        let dents: Vec<&Region> = id
            .regions
            .iter()
            .filter(|r| r.kind == RegionKind::Dent)
            .collect();
        assert_eq!(dents.len(), 2, "{:?}", id.regions);
        // The pit: 12 x 12 points minus the 4 x 4 shadow, none of it in the band.
        assert!(
            dents
                .iter()
                .any(|r| r.points == 144 - 16 && close(r.peak_deviation_mm, -0.4))
        );
        // The collapsed edge reaches past the band (1.0 mm): a dent, its part in the band
        // included.
        let collapsed = dents
            .iter()
            .find(|r| close(r.peak_deviation_mm, -0.6))
            .expect("collapsed edge");
        assert!(
            collapsed.bbox.min.x < 0.1 && collapsed.bbox.max.x < 2.5,
            "{collapsed:?}"
        );
        // 25 x 10 points, less the inner column that shares its cells with the top beyond the
        // step (0.6 mm under its cell's highest point: not on the surface).
        assert_eq!(collapsed.points, 240, "{collapsed:?}");
        // The rim, wholly in the band, rolls off.
        assert!(id.regions.iter().any(|r| r.kind == RegionKind::RollOff));
        assert!(close(id.features.get("MaxED").expect("named"), 0.3));
        assert!(id.features.get("%E").expect("named") > 5.0);
        // The same window without its defects has no dent at all.
        let clean = top(|i, j| {
            Some(if i.min(j).min(99 - i).min(99 - j) < 3 {
                -0.3
            } else {
                0.0
            })
        });
        let id = identify(&clean, None, &band_only).expect("identify");
        assert_eq!(id.features.get("ND"), Some(0.0));
        assert_eq!(id.features.get("MaxDD"), Some(0.0));
        assert_eq!(id.split.lower, id.split.lower_in_edge_band);
        // With the profile the border's −0.3 mm is lifted: in the band only the collapsed edge
        // stays below −t/2, and the dents are the same two.
        let rolled_in_band = identify(&pts, None, &band_only)
            .expect("identify")
            .split
            .lower_in_edge_band;
        let id = identify(&pts, None, &given(1.0)).expect("identify");
        assert!(
            id.split.lower_in_edge_band * 4 < rolled_in_band,
            "{:?}",
            id.split
        );
        let depths: Vec<f64> = id.defect_regions().map(|r| r.peak_deviation_mm).collect();
        assert_eq!(depths.len(), 2, "{:?}", id.regions);
        assert!(depths.iter().any(|&d| close(d, -0.6)) && depths.iter().any(|&d| close(d, -0.4)));
    }

    /// A 10 x 10 mm top whose border rolls off over `width` mm to `depth` below the plane
    /// (quadratic, as a rounded shoulder), with a sine texture of ±`texture` mm; `extra(i, j)`
    /// adds to it.
    fn rolled(
        width: f32,
        depth: f32,
        texture: f32,
        extra: impl Fn(usize, usize) -> f32,
    ) -> Vec<Point3<f32>> {
        top(|i, j| {
            let (x, y) = xy(i, j);
            let inside = x.min(y).min(10.0 - x).min(10.0 - y);
            let q = (1.0 - inside / width).max(0.0);
            let tex = texture
                * (std::f32::consts::TAU * x / 0.7).sin()
                * (std::f32::consts::TAU * y / 0.9).cos();
            Some(-depth * q * q + tex + extra(i, j))
        })
    }

    #[test]
    fn a_roll_off_wider_than_the_band_is_measured_and_lifted() {
        // t = 0.25: a roll-off 2.5 mm wide and 0.5 mm deep reaches −t/2 1.25 mm in, and the
        // texture's valleys (±0.08 mm) take it past −t/2 up to 1.75 mm in: beyond the 1 mm band.
        // Every region counts (no peak threshold), so only the profile keeps them out.
        let clean = rolled(2.5, 0.5, 0.08, |_, _| 0.0);
        let params = |profile_mm: f64| {
            IdentifyParams::new()
                .plane(PlaneSource::Given(z_plane()))
                .rolloff_profile(profile_mm)
                .min_peak(0.5)
                .check()
                .expect("params")
        };
        let leaked = identify(&clean, None, &params(0.0)).expect("identify");
        assert!(
            leaked.defect_regions().any(|r| r.kind == RegionKind::Dent),
            "the fixed band alone lets the roll-off through: {:?}",
            leaked.regions
        );
        let id = identify(&clean, None, &params(4.0)).expect("identify");
        assert_eq!(id.defect_regions().count(), 0, "{:?}", id.regions);
        assert!(id.features.values()[..16].iter().all(|&v| v == 0.0));
        // A collapsed stretch of the border, 0.5 mm deeper than the roll-off over 3 mm in and
        // 4 mm along, is still a dent, located on it.
        let collapsed = rolled(2.5, 0.5, 0.08, |i, j| {
            if i < 30 && (30..70).contains(&j) {
                -0.5
            } else {
                0.0
            }
        });
        let id = identify(&collapsed, None, &params(4.0)).expect("identify");
        let dents: Vec<&Region> = id.defect_regions().collect();
        assert_eq!(dents.len(), 1, "{:?}", id.regions);
        assert_eq!(dents[0].kind, RegionKind::Dent);
        assert!((dents[0].centroid.y - 5.0).abs() < 0.5, "{:?}", dents[0]);
        assert!(
            dents[0].centroid.x > 1.0 && dents[0].centroid.x < 3.0,
            "{:?}",
            dents[0]
        );
        assert!(dents[0].peak_deviation_mm < -0.4, "{:?}", dents[0]);
    }

    #[test]
    fn a_collapsed_edge_on_a_border_that_does_not_roll_stays_a_dent() {
        // A flat top whose border does not roll, but for one collapsed stretch 7 mm along it,
        // 0.5 mm deep at the border and back to the top 2 mm in: the only rolling rim. Its own
        // depth is no roll-off profile to lift it by.
        let pts = top(|i, j| {
            let (x, y) = xy(i, j);
            Some(if (1.5..8.5).contains(&y) && x < 2.0 {
                -0.5 * (1.0 - x / 2.0)
            } else {
                0.0
            })
        });
        let id = identify(&pts, None, &given(0.6)).expect("identify");
        let dents: Vec<&Region> = id.defect_regions().collect();
        assert_eq!(dents.len(), 1, "{:?}", id.regions);
        assert!((dents[0].centroid.y - 5.0).abs() < 0.2, "{:?}", dents[0]);
        assert!(dents[0].centroid.x < 1.0, "{:?}", dents[0]);
        assert!(dents[0].peak_deviation_mm < -0.45, "{:?}", dents[0]);
    }

    #[test]
    fn a_short_window_whose_part_border_rolls_corner_to_corner_has_no_dent() {
        // A window 3 mm along the tracks cut from a top 20 mm wide: its cut ends (x = 0 and
        // x = 3, 20 mm each) stay at the top's level, its two stretches of part border (y = 0
        // and y = 20, 3 mm each) roll off 1 mm wide and 0.25 mm deep, below -t/2 for their
        // outer 0.5 mm. Too little of the rim rolls to measure a profile, so that rim is left
        // below -t/2, and it lies within the 0.6 mm edge band: roll-off, not a dent. (A band
        // rounded down to two cells made this a dent and paused the demo's clean block.)
        let pts = textured(30, 200, |_, y| {
            let d = y.min(20.0 - y);
            if d < 1.0 { -0.25 * (1.0 - d) } else { 0.0 }
        });
        let id = identify(&pts, None, &given(0.6)).expect("identify");
        let defects: Vec<&Region> = id.defect_regions().collect();
        assert!(defects.is_empty(), "{defects:?}");
    }

    #[test]
    fn a_wide_roll_off_on_one_side_between_cut_ends_is_lifted() {
        // A 12 mm window of a top 25 mm wide, one of whose part borders (y = 25) rolls off
        // 1.5 mm wide and 0.3 mm deep, below -t/2 for its outer 0.9 mm: wider than the edge
        // band. The other border (y = 0) does not roll (the sensor's far side), so the rolling
        // rim is a small share, and most of the rim within 10 mm of it is the cut ends. Along
        // its own side it dips corner to corner and rises inwards: roll-off, lifted.
        let pts = textured(120, 250, |_, y| {
            let d = 25.0 - y;
            if d < 1.5 { -0.3 * (1.0 - d / 1.5) } else { 0.0 }
        });
        let id = identify(&pts, None, &given(0.6)).expect("identify");
        let defects: Vec<&Region> = id.defect_regions().collect();
        assert!(defects.is_empty(), "{defects:?}");
    }

    #[test]
    fn a_trench_along_a_thin_wall_does_not_pull_the_plane_off_the_top() {
        // A wall top 3 mm wide and 30 mm long at z = 5 with a trench 1.6 mm wide along its
        // middle, 0.5 mm deep: half the top. The robust least-squares plane sits under the
        // top, and the shoulders would read as two bulges.
        let pts = textured(300, 30, |_, y| {
            let q = ((y - 1.5) / 0.8).abs();
            5.0 + if q < 1.0 { -0.5 * (1.0 - q * q) } else { 0.0 }
        });
        let params = IdentifyParams::new()
            .edge_band(0.0)
            .check()
            .expect("params");
        let id = identify(&pts, None, &params).expect("identify");
        assert!(
            (id.plane.signed_distance(&Point3::new(15.0, 0.5, 5.01)) as f32).abs() < 0.02,
            "{:?}",
            id.plane
        );
        let kinds: Vec<RegionKind> = id.defect_regions().map(|r| r.kind).collect();
        assert_eq!(kinds, vec![RegionKind::Dent], "{:?}", id.regions);
    }

    #[test]
    fn rough_top_with_scallops_and_outliers_raises_no_defect() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let noise = Normal::new(0.0f32, 0.04).expect("normal");
        let mut pts = top(|i, _| Some(0.05 * (std::f32::consts::TAU * 0.1 * i as f32).sin()));
        for p in &mut pts {
            p.z += noise.sample(&mut rng);
        }
        for _ in 0..30 {
            pts.push(Point3::new(
                rng.gen_range(0.0..10.0),
                rng.gen_range(0.0..10.0),
                rng.gen_range(-2.0..2.0),
            ));
        }
        let params = IdentifyParams::new().check().expect("params");
        let id = identify(&pts, None, &params).expect("identify");
        assert!(
            id.split.upper + id.split.lower > 30,
            "the test must produce points beyond ±t/2"
        );
        assert_eq!(
            id.defect_regions().count(),
            0,
            "{:?}",
            id.regions
                .iter()
                .filter(|r| r.kind != RegionKind::Flat)
                .collect::<Vec<_>>()
        );
        assert!(
            id.features.values()[..14].iter().all(|&v| v == 0.0),
            "{:?}",
            id.features
        );
        assert!(matches!(
            id.plane_origin,
            PlaneOrigin::Fitted { seeded: false, .. }
        ));
    }

    #[test]
    fn fitted_plane_of_a_tilted_window_finds_the_bulge() {
        let tilt = |x: f32, y: f32| 3.0 + 0.02 * x - 0.01 * y;
        let pts: Vec<Point3<f32>> = hand_built()
            .iter()
            .map(|p| Point3::new(p.x, p.y, p.z + tilt(p.x, p.y)))
            .collect();
        // The tilt moves the speck's points across cell borders: keep it a speck.
        let params = IdentifyParams::new()
            .edge_band(0.0)
            .min_region_area(0.3)
            .check()
            .expect("params");
        let id = identify(&pts, None, &params).expect("identify");
        let truth = Plane::from_coefficients(-0.02, 0.01, 1.0, -3.0).expect("plane");
        assert!(id.plane.angle_to(&truth) < 1e-4);
        assert!(
            close(id.features.get("NB").expect("named"), 1.0),
            "{:?} {:?}",
            id.features,
            id.regions
        );
        assert!(close(id.features.get("ND").expect("named"), 1.0));
        assert!((id.features.get("MaxBH").expect("named") - 0.5).abs() < 2e-3);
        // Supplying the plane gives the same regions.
        let supplied = IdentifyParams::new()
            .plane(PlaneSource::Supplied)
            .edge_band(0.0)
            .min_region_area(0.3)
            .check()
            .expect("p");
        let again = identify(&pts, Some(truth), &supplied).expect("identify");
        assert_eq!(again.regions.len(), id.regions.len());
        assert_eq!(again.plane_origin, PlaneOrigin::Supplied);
    }

    #[test]
    fn bad_windows_give_typed_errors() {
        let params = IdentifyParams::new().check().expect("params");
        assert_eq!(identify(&[], None, &params), Err(IdentifyError::Empty));
        let mut pts = hand_built();
        pts[7].y = f32::NAN;
        assert_eq!(
            identify(&pts, None, &params),
            Err(IdentifyError::NonFinite { index: 7 })
        );
        pts[7].y = 0.0;
        pts[9].z = f32::INFINITY;
        assert_eq!(
            identify(&pts, None, &params),
            Err(IdentifyError::NonFinite { index: 9 })
        );
        let supplied = IdentifyParams::new()
            .plane(PlaneSource::Supplied)
            .check()
            .expect("params");
        assert_eq!(
            identify(&hand_built(), None, &supplied),
            Err(IdentifyError::NoPlane)
        );
        // A degenerate plane: points on one line have no plane to fit.
        let line: Vec<Point3<f32>> = (0..50)
            .map(|i| Point3::new(0.1 * i as f32, 0.0, 0.0))
            .collect();
        assert_eq!(
            identify(&line, None, &params),
            Err(IdentifyError::Plane(PlaneError::TooFewPoints))
        );
        // A stray point a kilometre away would need a grid far too large.
        let mut far = hand_built();
        far.push(Point3::new(1.0e6, 0.0, 0.0));
        assert!(matches!(
            identify(&far, Some(z_plane()), &supplied),
            Err(IdentifyError::WindowTooLarge { .. })
        ));
    }
}
