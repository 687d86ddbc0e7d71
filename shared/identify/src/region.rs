//! Located regions: one DBSCAN cluster of one set, described in the workpiece frame.
//!
//! Definitions (all lengths mm, the plane's in-plane axes `(u, v)`, deviations `d` signed
//! distances to the reference plane, positive above):
//! - `centroid`, `bbox`: mean and axis-aligned box of the region's points, workpiece frame;
//! - `peak_deviation_mm`: the largest `d` of a bulge, the smallest (most negative) `d` of a dent
//!   or roll-off, the `d` of largest magnitude of a flat region;
//! - `mean_deviation_mm`, `std_deviation_mm`: mean and population standard deviation of `d`;
//! - `area_mm2`: in-plane area, the region's grid cells times the cell area (its *footprint*,
//!   see [`crate::surface`]);
//! - `length_mm`, `width_mm`: sides of the minimum-area rectangle enclosing the footprint's
//!   cells in the plane (a ridge along a track gets a long thin rectangle whatever the track
//!   direction; a one-point-wide ridge is one cell wide, not zero);
//! - `bounding_area_mm2 = length · width`, `aspect_ratio = length / width ≥ 1`;
//! - `major_axis`: unit vector along `length`, workpiece frame.

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::surface::Footprint;

/// Which set a region was clustered from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RegionKind {
    /// A cluster of `P_U`, points above `+t/2`.
    Bulge,
    /// A cluster of the points of `P_L` (below `−t/2`) outside the edge band.
    Dent,
    /// A cluster of the points of `P_L` inside the edge band: the top layer's border rolling
    /// off, not a dent. A dent reaching further into the layer than the band still shows as a
    /// `Dent` region (its inner part).
    RollOff,
    /// A cluster of `P_O`, points within `±t/2`.
    Flat,
}

/// Axis-aligned box in the workpiece frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Aabb {
    /// Lowest corner.
    pub min: Point3<f32>,
    /// Highest corner.
    pub max: Point3<f32>,
}

/// One located region (definitions in the module docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Region {
    /// The set it was clustered from.
    pub kind: RegionKind,
    /// A bulge or dent that is no defect candidate: smaller than `min_region_area_mm2`, or a
    /// *detached* bulge — no point of it comes within the DBSCAN radius of `+t/2`, so it does
    /// not rise from the surface as a bulge's flanks do but floats above it: a reflection or
    /// spatter patch — or a *spike*: a bulge rising past `t/2` more than [`MAX_BULGE_RISE`]
    /// times the radius of its footprint (steeper than 45° on average: a spatter ball or a
    /// reflection streak standing on the top, not deposited metal, whose melt flows out into
    /// a dome or a ridge). Kept for the record, left out of the features and of
    /// [`crate::Identification::defect_regions`].
    pub speck: bool,
    /// Number of points.
    pub points: usize,
    /// Mean of the points, workpiece frame.
    pub centroid: Point3<f64>,
    /// Box of the points, workpiece frame.
    pub bbox: Aabb,
    /// Signed peak deviation from the plane, mm.
    pub peak_deviation_mm: f64,
    /// Mean deviation from the plane, mm.
    pub mean_deviation_mm: f64,
    /// Population standard deviation of the deviations, mm.
    pub std_deviation_mm: f64,
    /// In-plane area, mm².
    pub area_mm2: f64,
    /// Long side of the bounding rectangle in the plane, mm.
    pub length_mm: f64,
    /// Short side of the bounding rectangle in the plane, mm.
    pub width_mm: f64,
    /// `length · width`, mm².
    pub bounding_area_mm2: f64,
    /// `length / width`, at least 1.
    pub aspect_ratio: f64,
    /// Direction of the long side, workpiece frame.
    pub major_axis: Vector3<f64>,
}

/// A bulge whose rise past `t/2` exceeds this many times the radius of a disc of its area is
/// a spike, not a bulge (see [`Region::speck`]). A deposit bulge is a dome, a ridge or a
/// flat-topped blob; its mean flank is far under 45°.
pub const MAX_BULGE_RISE: f64 = 1.0;

/// What makes a bulge or dent region a speck (see [`Region::speck`]).
#[derive(Clone, Copy, Debug)]
pub(crate) struct SpeckLimits {
    /// Smallest area of a defect candidate, mm².
    pub min_area_mm2: f64,
    /// `t/2`, mm.
    pub half_layer_mm: f64,
    /// Smallest |peak deviation| of a defect candidate, mm.
    pub min_peak_mm: f64,
    /// How near `±t/2` a region must come to be joined to the surface, mm (the DBSCAN
    /// radius: a flank is sampled more densely than that).
    pub attach_mm: f64,
}

/// The in-plane frame: unit axes `u`, `v` of the plane, workpiece frame.
#[derive(Clone, Copy, Debug)]
pub(crate) struct PlaneAxes {
    pub u: Vector3<f64>,
    pub v: Vector3<f64>,
}

/// Unit axes in the plane, chosen so that a plane facing `+z` gets `u = x`, `v = y`.
pub(crate) fn plane_axes(normal: &Vector3<f64>) -> PlaneAxes {
    let helper = if normal.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let u = (helper - normal * normal.dot(&helper)).normalize();
    PlaneAxes {
        u,
        v: normal.cross(&u),
    }
}

/// Describes the points `indices` of one cluster.
///
/// `points` are the workpiece-frame points, `local` the same points as `(u, v, d)`, `footprint`
/// what the surface grid measured of them, `limits` what makes a bulge or dent a speck.
pub(crate) fn describe(
    kind: RegionKind,
    indices: &[u32],
    points: &[Point3<f32>],
    local: &[Point3<f32>],
    axes: &PlaneAxes,
    footprint: &Footprint,
    limits: &SpeckLimits,
) -> Region {
    let n = indices.len() as f64;
    let mut sum_p = Vector3::zeros();
    let (mut min, mut max) = (points[indices[0] as usize], points[indices[0] as usize]);
    let (mut sd, mut sdd) = (0.0, 0.0);
    let (mut dmin, mut dmax) = (f64::INFINITY, f64::NEG_INFINITY);
    for &i in indices {
        let p = points[i as usize];
        sum_p += p.coords.cast::<f64>();
        min = min.inf(&p);
        max = max.sup(&p);
        let d = f64::from(local[i as usize].z);
        sd += d;
        sdd += d * d;
        dmin = dmin.min(d);
        dmax = dmax.max(d);
    }
    let mean_d = sd / n;
    let peak = match kind {
        RegionKind::Bulge => dmax,
        RegionKind::Dent | RegionKind::RollOff => dmin,
        RegionKind::Flat => {
            if dmax.abs() >= dmin.abs() {
                dmax
            } else {
                dmin
            }
        }
    };
    // Only bulges: a dent's shallow rim may lie in the edge band, in a roll-off region, while
    // its deep part is a dent region; what floats under the surface is under-surface already.
    let detached = kind == RegionKind::Bulge && dmin > limits.half_layer_mm + limits.attach_mm;
    let shallow = peak.abs() < limits.min_peak_mm;
    let f = footprint;
    let spike = kind == RegionKind::Bulge
        && peak - limits.half_layer_mm
            > MAX_BULGE_RISE * (f.area_mm2 / std::f64::consts::PI).sqrt();
    let defect_kind = matches!(kind, RegionKind::Bulge | RegionKind::Dent);
    Region {
        kind,
        speck: defect_kind && (f.area_mm2 < limits.min_area_mm2 || detached || shallow || spike),
        points: indices.len(),
        centroid: Point3::from(sum_p / n),
        bbox: Aabb { min, max },
        peak_deviation_mm: peak,
        mean_deviation_mm: mean_d,
        std_deviation_mm: (sdd / n - mean_d * mean_d).max(0.0).sqrt(),
        area_mm2: f.area_mm2,
        length_mm: f.length_mm,
        width_mm: f.width_mm,
        bounding_area_mm2: f.length_mm * f.width_mm,
        aspect_ratio: f.length_mm / f.width_mm,
        major_axis: axes.u * f.axis[0] + axes.v * f.axis[1],
    }
}
