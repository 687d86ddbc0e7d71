//! Which surface of the window is the top: a second, lower surface left in the window by the
//! segmentation is found and taken out before the split.
//!
//! The cleaning stage removes the substrate when it finds two planes; it finds one only when
//! the second holds enough of the window's points and lies more than its `min_height` away.
//! So two kinds of window reach identification with the substrate still in them, and the
//! robust fit ([`crate::reference`]), which takes the surface holding most points, lands on
//! the substrate:
//! - a thin wall in a wide field of view: the wall's top is a few per cent of the points and
//!   lies its full height (several mm) above the plane;
//! - a part lower than `min_height` (four layers): its top lies about `4 t` above the plane.
//!
//! A bulge could look like either only in part, so the test is strict. The points more than
//! `t` above the fitted plane (at least [`MIN_UPPER_FRACTION`] of the window) are an upper
//! surface when their own robust plane is parallel to the first (within [`MAX_TILT_RAD`]) and
//! - lies more than `max_defect_mm` above it — no defect is that high (the cleaning stage's
//!   default removes points 2.5 mm above the top as stray); or
//! - lies at least `3 t` above it and is flat (its robust band, `3 σ̂`, is at most `t`) or
//!   stands on a height gap (fewer than 1 % of the points above `t` lie below `2 t`: the wall
//!   of a part is steep, and the cleaning stage drops what lies deep under its rim). A bulge's
//!   points above `t` are its flanks and summit: when it is `3 t` high or more, their heights
//!   spread over several `t` (measured on every bulge of the training and held-out sets), and
//!   its flanks rise through every height from `t` up.
//!
//! Then the lower surface (the points within the first plane's band, and anything under it)
//! is dropped, and the plane is fitted again to what is left.

use layerguard_geometry::{Plane, PlaneError};
use nalgebra::Point3;

use crate::reference::{FitReport, fit_reference_plane};

/// Fewest points above `t`, as a fraction of the window, that can be an upper surface.
pub const MIN_UPPER_FRACTION: f64 = 0.005;

/// Largest angle between the two planes, radians (5 degrees): the substrate and the top of a
/// part built on it are parallel.
pub const MAX_TILT_RAD: f64 = 0.087;

/// Fewest points the upper surface must hold in any case.
const MIN_UPPER_POINTS: usize = 100;

/// The top found above the fitted plane.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct UpperTop {
    /// The plane refitted to the window without its lower surface, facing up.
    pub plane: Plane,
    /// That fit.
    pub report: FitReport,
    /// Indices of the points kept (the lower surface left out), in input order.
    pub kept: Vec<u32>,
}

/// Looks for a top above `plane` (fitted to `points` with a band of `band_mm`); `None` when
/// the plane is the top.
///
/// A band wider than `t` means the plane is not on one flat surface: a wavy layer, or two
/// surfaces of about equal size with the plane between them. Then the upper surface is also
/// looked for above the plane of the points under the first one.
pub(crate) fn upper_top(
    points: &[Point3<f32>],
    plane: &Plane,
    band_mm: f64,
    layer_thickness_mm: f64,
    max_defect_mm: f64,
) -> Result<Option<UpperTop>, PlaneError> {
    let t = layer_thickness_mm;
    let mut found = above(points, plane, band_mm, t, max_defect_mm)?;
    if found.is_none() && band_mm > t {
        let below: Vec<Point3<f32>> = points
            .iter()
            .filter(|p| plane.signed_distance_f32(p) < 0.0)
            .copied()
            .collect();
        if below.len() >= MIN_UPPER_POINTS {
            let (lower, report) = fit_reference_plane(&below, Some(*plane))?;
            found = above(points, &lower, report.band_mm, t, max_defect_mm)?;
        }
    }
    let Some(kept) = found else {
        return Ok(None);
    };
    let rest: Vec<Point3<f32>> = kept.iter().map(|&i| points[i as usize]).collect();
    let (plane, report) = fit_reference_plane(&rest, None)?;
    Ok(Some(UpperTop {
        plane,
        report,
        kept,
    }))
}

/// The points kept when an upper surface lies above `plane` (band `band_mm`): those above its
/// band.
fn above(
    points: &[Point3<f32>],
    plane: &Plane,
    band_mm: f64,
    t: f64,
    max_defect_mm: f64,
) -> Result<Option<Vec<u32>>, PlaneError> {
    let d: Vec<f64> = points
        .iter()
        .map(|p| plane.signed_distance_f32(p))
        .collect();
    let mut upper_d: Vec<f64> = d.iter().copied().filter(|&d| d > t).collect();
    if upper_d.len() < MIN_UPPER_POINTS
        || (upper_d.len() as f64) < MIN_UPPER_FRACTION * d.len() as f64
    {
        return Ok(None);
    }
    let upper: Vec<Point3<f32>> = points
        .iter()
        .zip(&d)
        .filter(|(_, d)| **d > t)
        .map(|(p, _)| *p)
        .collect();
    // Seeded with the plane moved up to the candidates' median height: a least-squares start
    // would be tilted by the few far points among them.
    let mid = upper_d.len() / 2;
    let median = *upper_d.select_nth_unstable_by(mid, f64::total_cmp).1;
    let [a, b, c, d0] = plane.coefficients();
    let seed = Plane::from_coefficients(a, b, c, d0 - median)?;
    let (up, report) = fit_reference_plane(&upper, Some(seed))?;
    if up.angle_to(plane) > MAX_TILT_RAD {
        return Ok(None);
    }
    let mut heights: Vec<f64> = upper
        .iter()
        .filter(|p| up.signed_distance_f32(p).abs() <= report.band_mm)
        .map(|p| plane.signed_distance_f32(p))
        .collect();
    if heights.is_empty() {
        return Ok(None);
    }
    let mid = heights.len() / 2;
    let height = *heights.select_nth_unstable_by(mid, f64::total_cmp).1;
    // A bulge rises from the surface: its flanks put points at every height from `t` up.
    let gap = upper_d.iter().filter(|&&d| d < 2.0 * t).count() * 100 < upper_d.len();
    let flat = report.band_mm <= t;
    if height <= max_defect_mm && !(height >= 3.0 * t && (flat || gap)) {
        return Ok(None);
    }
    Ok(Some(
        (0..points.len() as u32)
            .filter(|&i| d[i as usize] > band_mm)
            .collect(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A substrate 40 x 30 mm at z = 0 and a part's top `w` mm wide at `z = height` on it,
    /// both with ±`noise` of roughness, at 0.1 mm spacing; `bump` adds to the part's top.
    fn scene(w: f32, height: f32, bump: impl Fn(f32, f32) -> f32) -> Vec<Point3<f32>> {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut pts = Vec::new();
        for i in 0..400 {
            for j in 0..300 {
                let (x, y) = (0.1 * i as f32, 0.1 * j as f32);
                let z = if (15.0..15.0 + w).contains(&y) {
                    height + bump(x, y)
                } else {
                    0.0
                };
                pts.push(Point3::new(x, y, z + rng.gen_range(-0.02..0.02)));
            }
        }
        pts
    }

    fn first_fit(pts: &[Point3<f32>]) -> (Plane, FitReport) {
        fit_reference_plane(pts, None).expect("fit")
    }

    #[test]
    fn a_thin_wall_over_its_substrate_gives_the_wall_top() {
        let pts = scene(4.0, 12.0, |_, _| 0.0);
        let (plane, report) = first_fit(&pts);
        assert!(
            plane.signed_distance(&Point3::origin()).abs() < 0.01,
            "on the substrate"
        );
        let top = upper_top(&pts, &plane, report.band_mm, 0.25, 2.5)
            .expect("fit")
            .expect("an upper top");
        assert!((top.plane.signed_distance(&Point3::new(0.0, 0.0, 12.0))).abs() < 0.01);
        assert_eq!(top.kept.len(), 400 * 40, "only the wall's top is kept");
        assert!(top.kept.iter().all(|&i| pts[i as usize].z > 11.0));
    }

    #[test]
    fn a_part_lower_than_the_segmenter_s_min_height_is_found_when_flat() {
        let pts = scene(12.0, 1.0, |_, _| 0.0);
        let (plane, report) = first_fit(&pts);
        let top = upper_top(&pts, &plane, report.band_mm, 0.25, 2.5)
            .expect("fit")
            .expect("an upper top");
        assert!((top.plane.signed_distance(&Point3::new(0.0, 0.0, 1.0))).abs() < 0.01);
    }

    #[test]
    fn bulges_are_not_a_second_surface() {
        // A part filling the window, with a ridge 1.2 mm high (4.8 t) and 4 mm wide along x
        // over most of it: a quarter of the points lie above t, none on a flat level.
        let ridge = |_: f32, y: f32| {
            let s = (y - 15.0) / 2.0;
            if s.abs() < 1.0 {
                1.2 * (1.0 - s * s).powi(2)
            } else {
                0.0
            }
        };
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let pts: Vec<Point3<f32>> = (0..400 * 300)
            .map(|k| {
                let (x, y) = (0.1 * (k / 300) as f32, 0.1 * (k % 300) as f32);
                Point3::new(x, y, 5.0 + ridge(x, y) + rng.gen_range(-0.02..0.02))
            })
            .collect();
        let (plane, report) = first_fit(&pts);
        assert_eq!(
            upper_top(&pts, &plane, report.band_mm, 0.25, 2.5).expect("fit"),
            None
        );
        // A low ridge (1.3 t) has a flat-looking summit, but it is not 3 t above the top.
        let low: Vec<Point3<f32>> = pts
            .iter()
            .map(|p| Point3::new(p.x, p.y, 5.0 + (p.z - 5.0) * 0.27))
            .collect();
        let (plane, report) = first_fit(&low);
        assert_eq!(
            upper_top(&low, &plane, report.band_mm, 0.25, 2.5).expect("fit"),
            None
        );
    }
}
