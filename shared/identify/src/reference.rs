//! Robust reference-plane fit: the plane a defect-free layer top would have.
//!
//! The fitted plane is a fixed point: **the total-least-squares plane of the points whose
//! residual lies within `3 σ̂` of the median residual**, `σ̂ = 1.4826 · MAD` the robust scale of
//! all residuals (the median absolute deviation, scaled to a Gaussian's σ), never below 20 µm.
//! - A bulge or dent covers less than half the window, so neither the median nor the MAD sees
//!   it: `σ̂` is the roughness of the top, the band is a few times the roughness, and the
//!   defect — far outside it — can neither lift nor tilt the plane. Outliers likewise.
//! - A wavy layer covers the whole window: its ripple is the spread of the residuals, the band
//!   grows past the ripple's amplitude, and the plane is the least-squares plane of every point,
//!   the middle of the ripple. A fixed band (say `±t/2`) would instead let the plane drift from a
//!   trough at one end of the window to a crest at the other (a neutral fixed point), and
//!   RANSAC's "most inliers" would sit on a crest, since a sine dwells at its extremes.
//! - Beyond half the window covered by one defect, no fit can tell defect from layer: give the
//!   CAD plane ([`PlaneSource::Given`](crate::PlaneSource::Given)).
//!
//! It is reached by iterating from a start:
//! 1. the plane passed in (the cleaning stage's RANSAC plane), else the least-squares plane of
//!    every point; the band is centred on the median residual, so the start's offset is
//!    corrected in the first pass;
//! 2. refits on a strided sample of at most 20 000 points until the plane moves less than
//!    1 µm and turns less than 1 µrad (at most 30 passes);
//! 3. one last refit on every point of the band, so the plane uses all the data.

use std::cell::Cell;

use layerguard_geometry::{Plane, PlaneError};
use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

/// How the fit went.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FitReport {
    /// Refit passes done, on the sample and the final one on every point.
    pub iterations: usize,
    /// Half-width of the band of the final refit, `3 σ̂`, mm.
    pub band_mm: f64,
    /// Points in that band: the points the plane was fitted to.
    pub inliers: usize,
}

const SAMPLE: usize = 20_000;
const SAMPLE_PASSES: usize = 30;
const MOVE_MM: f64 = 1e-3;
const TURN_RAD: f64 = 1e-6;
/// `3 σ̂` never goes below this (a perfectly smooth synthetic top has `σ̂ = 0`), mm.
const MIN_BAND_MM: f64 = 0.02;

fn wide(p: &Point3<f32>) -> Point3<f64> {
    p.cast::<f64>()
}

fn median(values: &mut [f64]) -> f64 {
    let mid = values.len() / 2;
    *values.select_nth_unstable_by(mid, f64::total_cmp).1
}

/// The band `(centre, half-width)` of the residuals of `sample` to `plane`.
fn band(plane: &Plane, sample: &[Point3<f64>]) -> (f64, f64) {
    let mut r: Vec<f64> = sample.iter().map(|p| plane.signed_distance(p)).collect();
    let centre = median(&mut r);
    r.iter_mut().for_each(|v| *v = (*v - centre).abs());
    let sigma = 1.4826 * median(&mut r);
    (centre, (3.0 * sigma).max(MIN_BAND_MM))
}

/// Fits the reference plane to `points` (finite, non-empty), from `seed` if given. Fails when
/// fewer than three points not on one line are in the band.
pub fn fit_reference_plane(
    points: &[Point3<f32>],
    seed: Option<Plane>,
) -> Result<(Plane, FitReport), PlaneError> {
    let stride = points.len().div_ceil(SAMPLE).max(1);
    let sample: Vec<Point3<f64>> = points.iter().step_by(stride).map(wide).collect();
    let mut plane = match seed {
        Some(p) => p.facing_up(),
        None => Plane::fit(sample.iter().copied())?.facing_up(),
    };
    let centre = Point3::from(
        sample.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / sample.len() as f64,
    );
    let settled = |old: &Plane, new: &Plane| {
        (new.signed_distance(&centre) - old.signed_distance(&centre)).abs() < MOVE_MM
            && new.angle_to(old) < TURN_RAD
    };
    let mut iterations = 0;
    let mut limits = band(&plane, &sample);
    for _ in 0..SAMPLE_PASSES {
        iterations += 1;
        let (mid, half) = limits;
        let inside = |p: &Point3<f64>| (plane.signed_distance(p) - mid).abs() <= half;
        let next = Plane::fit(sample.iter().copied().filter(inside))?.facing_up();
        let done = settled(&plane, &next);
        plane = next;
        limits = band(&plane, &sample);
        if done {
            break;
        }
    }
    // The final refit on every point of the band.
    iterations += 1;
    let (mid, half) = limits;
    let inliers = Cell::new(0usize);
    let inside = |p: &Point3<f64>| {
        let keep = (plane.signed_distance(p) - mid).abs() <= half;
        inliers.set(inliers.get() + usize::from(keep));
        keep
    };
    let plane = Plane::fit(points.iter().map(wide).filter(inside))?.facing_up();
    let inliers = inliers.get();
    Ok((
        plane,
        FitReport {
            iterations,
            band_mm: half,
            inliers,
        },
    ))
}

/// Least share of the points a plateau must hold within `±t/4` to be the layer's top: a
/// sine ripple's crest holds under 30 %, a top with one large trench or bulge most of it.
pub const PLATEAU_SHARE: f64 = 0.4;

/// A second height holding this share of the plateau's points makes the window two-levelled
/// (a ripple's crests and troughs): the plane stays between them.
pub const RIVAL_SHARE: f64 = 0.8;

/// Random planes tried for the plateau.
const PLATEAU_TRIALS: usize = 200;

/// Moves a fitted `plane` onto the window's dominant plateau, when one large defect of one sign
/// pulled or tilted it off: a trench along a thin wall, a bulge over much of a narrow top, a
/// large pit on one side of a ring. Returns the plane refitted to the plateau, or `None` when
/// the plane stays.
///
/// The plateau is the plane through three of the points that holds the most points within
/// `±t/4` (RANSAC), refitted to those points. It replaces the fitted plane when it holds at
/// least [`PLATEAU_SHARE`] of the points and no other height `t/2` or more away from it holds
/// [`RIVAL_SHARE`] as many (a ripple has two such levels, its crests and troughs, and the
/// fitted plane, between them, is the right one). A defect's own points spread over its whole
/// depth while a layer's top does not, so a defect cannot outweigh the plateau unless it
/// covers most of the window.
pub fn settle_on_plateau(
    points: &[Point3<f32>],
    plane: &Plane,
    layer_thickness_mm: f64,
) -> Option<Plane> {
    let t = layer_thickness_mm;
    let stride = points.len().div_ceil(SAMPLE / 4).max(1);
    let sample: Vec<Point3<f64>> = points.iter().step_by(stride).map(wide).collect();
    if sample.len() < 30 {
        return None;
    }
    let keep = t / 4.0;
    let support = |q: &Plane| {
        sample
            .iter()
            .filter(|p| q.signed_distance(p).abs() <= keep)
            .count()
    };
    let mut best = (support(plane), *plane);
    let mut rng = 0x9E37_79B9_7F4A_7C15_u64;
    let mut next = |n: usize| {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        (rng % n as u64) as usize
    };
    for _ in 0..PLATEAU_TRIALS {
        let (a, b, c) = (
            sample[next(sample.len())],
            sample[next(sample.len())],
            sample[next(sample.len())],
        );
        let normal = (b - a).cross(&(c - a));
        // Only planes near the fitted one's attitude: the layer's top, not a flank.
        if normal.norm() < 1e-9 || normal.normalize().dot(&plane.normal()).abs() < 0.996 {
            continue;
        }
        let Ok(candidate) = Plane::from_point_normal(&a, &normal) else {
            continue;
        };
        let n = support(&candidate);
        if n > best.0 {
            best = (n, candidate);
        }
    }
    let (most, rough) = best;
    let refit = Plane::fit(
        sample
            .iter()
            .copied()
            .filter(|p| rough.signed_distance(p).abs() <= keep),
    )
    .ok()?
    .facing_up();
    let centre = Point3::from(
        sample.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / sample.len() as f64,
    );
    let moved = (refit.signed_distance(&centre) - plane.signed_distance(&centre)).abs();
    if moved <= t * SHIFT_LAYERS && refit.angle_to(plane) < TURN_PLATEAU_RAD {
        return None;
    }
    if (most as f64) < PLATEAU_SHARE * sample.len() as f64 {
        return None;
    }
    // The most populated height `t/2` or more from the plateau, in bins of `t/10`.
    let bin = t / 10.0;
    let reach = 4.0 * t;
    let bins = (2.0 * reach / bin).ceil() as usize;
    let mut hist = vec![0usize; bins];
    for p in &sample {
        let r = refit.signed_distance(p);
        if r.abs() < reach {
            hist[(((r + reach) / bin) as usize).min(bins - 1)] += 1;
        }
    }
    let half = (keep / bin).round() as usize;
    let height = |b: usize| (b as f64 + 0.5) * bin - reach;
    let rival = (0..bins)
        .filter(|&b| height(b).abs() >= t / 2.0)
        .map(|b| {
            hist[b.saturating_sub(half)..(b + half + 1).min(bins)]
                .iter()
                .sum::<usize>()
        })
        .max()
        .unwrap_or(0);
    ((rival as f64) < RIVAL_SHARE * most as f64).then_some(refit)
}

/// A plateau plane turned less than this from the fitted one (and moved less than
/// [`SHIFT_LAYERS`]) is the same plane, radians (0.05 degrees).
const TURN_PLATEAU_RAD: f64 = 8.7e-4;

/// A plateau this many layers or less from the plane is the plane's own (texture skews it).
const SHIFT_LAYERS: f64 = 0.2;

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A 30 x 30 mm top at 0.1 mm spacing on the tilted plane `truth`, with height `bump(x, y)`
    /// added along the normal-ish z and uniform noise of ±`noise` mm.
    fn window(truth: &Plane, noise: f32, bump: impl Fn(f32, f32) -> f32) -> Vec<Point3<f32>> {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let [a, b, c, d] = truth.coefficients();
        let mut pts = Vec::new();
        for i in 0..300 {
            for j in 0..300 {
                let (x, y) = (0.1 * i as f32, 0.1 * j as f32);
                let z = (-(a * f64::from(x) + b * f64::from(y) + d) / c) as f32;
                pts.push(Point3::new(
                    x,
                    y,
                    z + bump(x, y) + rng.gen_range(-noise..=noise),
                ));
            }
        }
        pts
    }

    fn truth() -> Plane {
        Plane::from_coefficients(0.01, -0.02, 1.0, -5.0).expect("plane")
    }

    #[test]
    fn a_large_bulge_near_a_corner_neither_lifts_nor_tilts_the_plane() {
        // 1.5 mm high, 10 mm wide bulge in one corner: about 9 % of the window.
        let bump = |x: f32, y: f32| {
            let r2 = (x - 5.0).powi(2) + (y - 5.0).powi(2);
            1.5 * (-r2 / (2.0 * 2.5f32.powi(2))).exp()
        };
        let pts = window(&truth(), 0.03, bump);
        let naive = Plane::fit(pts.iter().map(wide)).expect("fit").facing_up();
        let (fitted, report) = fit_reference_plane(&pts, None).expect("fit");
        let centre = Point3::new(15.0, 15.0, 5.0);
        // The plain least-squares plane is visibly off. The robust one keeps the skirt of the
        // Gaussian where it is lower than the band (a few times the noise): a tilt of a few
        // 1e-4 rad, about 15 µm across the window, a tenth of t/2.
        let tilt = fitted.angle_to(&truth());
        assert!(
            naive.angle_to(&truth()) > 2e-3,
            "naive tilt {}",
            naive.angle_to(&truth())
        );
        assert!(
            tilt < 7e-4 && tilt * 4.0 < naive.angle_to(&truth()),
            "tilt {tilt}"
        );
        assert!((fitted.signed_distance(&centre) - truth().signed_distance(&centre)).abs() < 0.01);
        // The band is a few times the noise (uniform ±0.03 mm: σ = 0.017 mm).
        assert!(report.band_mm > 0.03 && report.band_mm < 0.08, "{report:?}");
        assert!(
            report.inliers > 75_000 && report.inliers < 90_000,
            "{report:?}"
        );
    }

    #[test]
    fn a_wavy_layer_keeps_the_plane_in_the_middle_of_the_ripple() {
        // Five periods, symmetric about the window's centre: its least-squares plane is flat.
        let wave = |x: f32, _y: f32| 0.4 * (std::f32::consts::TAU * (x - 14.95) / 5.98).cos();
        let pts = window(&truth(), 0.02, wave);
        let (fitted, report) = fit_reference_plane(&pts, None).expect("fit");
        let centre = Point3::new(15.0, 15.0, 5.0);
        assert!((fitted.signed_distance(&centre) - truth().signed_distance(&centre)).abs() < 0.01);
        assert!(
            fitted.angle_to(&truth()) < 2e-4,
            "tilt {}",
            fitted.angle_to(&truth())
        );
        assert_eq!(
            report.inliers,
            pts.len(),
            "every point of the ripple is in the band"
        );
    }

    #[test]
    fn a_seed_is_refined_and_too_few_points_fail() {
        let pts = window(&truth(), 0.03, |_, _| 0.0);
        let off = Plane::from_coefficients(0.01, -0.02, 1.0, -5.05).expect("plane");
        let (fitted, _) = fit_reference_plane(&pts, Some(off)).expect("fit");
        assert!(fitted.angle_to(&truth()) < 1e-4);
        let line: Vec<Point3<f32>> = (0..10).map(|i| Point3::new(i as f32, 0.0, 0.0)).collect();
        assert_eq!(
            fit_reference_plane(&line, None),
            Err(PlaneError::TooFewPoints)
        );
        // A seed far above every point: the band follows the median residual down.
        let far = Plane::from_coefficients(0.0, 0.0, 1.0, -100.0).expect("plane");
        let (fitted, _) = fit_reference_plane(&pts, Some(far)).expect("fit");
        assert!(fitted.angle_to(&truth()) < 1e-4);
    }
}
