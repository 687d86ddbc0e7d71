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

use crate::region::{PlaneAxes, plane_axes};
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

/// The mean of `points` (non-empty).
fn mean(points: &[Point3<f64>]) -> Point3<f64> {
    Point3::from(points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / points.len() as f64)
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

/// Least share of the points a plateau must hold within `±t/4` to be the layer's top: the
/// most common height of the top is the layer's, even when a defect (a trench along a wall,
/// a ripple over part of a disc, a wide blob) holds as many points as it over its whole depth.
pub const PLATEAU_SHARE: f64 = 0.2;

/// A second peak of the height distribution holding this share of the plateau's points, and
/// cut from it by a valley, makes the window two-levelled (a ripple over the whole window: its
/// crests and troughs): the plane stays between them.
pub const RIVAL_SHARE: f64 = 0.8;

/// A rival is a separate level when the distribution between it and the plateau dips under
/// this share of the rival's count (the shoulder of one broad plateau does not).
pub const VALLEY_SHARE: f64 = 0.85;

/// The plateau's own plane may turn this far from the fitted one, radians (4.5 degrees: the
/// steepest tilt of a layer in a window, 3 degrees, and what a large defect turns the fit
/// itself, seen to 1.5 degrees); more, and it keeps the fitted attitude at the plateau's
/// height.
const MAX_PLATEAU_TURN_RAD: f64 = 0.0785;

/// Refits of the plateau plane to its own points.
const PLATEAU_REFITS: usize = 3;

/// Moves a fitted `plane` onto the window's dominant plateau, when one large defect of one sign
/// pulled or tilted it off: a trench along a thin wall, a bulge over much of a narrow top, a
/// large pit on one side of a ring, a ripple over part of a disc. Returns the plane refitted
/// to the plateau, or `None` when the plane stays.
///
/// The plateau is the most common height of the top (the level whose `±t/4` holds the most
/// points), along the fitted plane's normal or along a tilt of it within 3° that holds a fifth
/// more ([`best_attitude`]: a defect at one end of a long top tilts the fit along it, and the
/// layer's own points then lie on a slant), refitted to its own points until it settles. It
/// replaces the fitted plane
/// when it holds at least [`PLATEAU_SHARE`] of the points and the height distribution around it
/// has no second peak holding [`RIVAL_SHARE`] as many points `t/2` or more away, with a valley
/// between them ([`VALLEY_SHARE`]): a ripple over the whole window has two such levels, its
/// crests and troughs, and the fitted plane, between them, is the right one. A defect's own
/// points spread over its whole depth while a layer's top does not, so a defect outweighs the
/// plateau only when it covers most of the window.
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
    let normal = plane.normal();
    let residuals: Vec<f64> = sample.iter().map(|p| plane.signed_distance(p)).collect();
    // The attitude and the level whose `±t/4` holds the most points: a large defect over one
    // end of a long top tilts a least-squares plane along it, and the layer's own points then
    // lie on a slant no level of the fitted attitude holds.
    let (start, level, most) = best_attitude(plane, &sample, &residuals, t);
    let on_level = |p: &Point3<f64>| (start.signed_distance(p) - level).abs() <= keep;
    let mut refit = Plane::fit(sample.iter().copied().filter(|p| on_level(p)))
        .ok()?
        .facing_up();
    // Settled on the plateau's own points: each refit takes the points within `±t/4` of the
    // last one.
    for _ in 0..PLATEAU_REFITS {
        let Ok(next) = Plane::fit(
            sample
                .iter()
                .copied()
                .filter(|p| refit.signed_distance(p).abs() <= keep),
        ) else {
            break;
        };
        refit = next.facing_up();
    }
    let refit = if refit.angle_to(plane) <= MAX_PLATEAU_TURN_RAD {
        refit
    } else {
        let (level, _) = most_common_level(residuals.iter().copied(), t);
        let mut along: Vec<f64> = residuals
            .iter()
            .copied()
            .filter(|r| (r - level).abs() <= keep)
            .collect();
        along.sort_by(f64::total_cmp);
        let median = along.get(along.len() / 2).copied().unwrap_or(level);
        let foot = sample[0] - normal * (plane.signed_distance(&sample[0]) - median);
        Plane::from_point_normal(&foot, &normal).ok()?.facing_up()
    };
    let centre = mean(&sample);
    let moved = (refit.signed_distance(&centre) - plane.signed_distance(&centre)).abs();
    if moved <= t * SHIFT_LAYERS && refit.angle_to(plane) < TURN_PLATEAU_RAD {
        return None;
    }
    if (most as f64) < PLATEAU_SHARE * sample.len() as f64 {
        return None;
    }
    // The height distribution around the plateau, in bins of `t/10`, each counting the points
    // within `±t/4` of its height (as the plateau's own count does).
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
    let window: Vec<usize> = (0..bins)
        .map(|b| {
            hist[b.saturating_sub(half)..(b + half + 1).min(bins)]
                .iter()
                .sum()
        })
        .collect();
    let height = |b: usize| (b as f64 + 0.5) * bin - reach;
    let zero = ((reach / bin) as usize).min(bins - 1);
    let own = window[zero].max(most);
    // A rival level: a peak `t/2` or more away, as populated as the plateau nearly, with the
    // distribution between them dipping well under it.
    let rival = (0..bins).any(|b| {
        if height(b).abs() < t / 2.0 || (window[b] as f64) < RIVAL_SHARE * own as f64 {
            return false;
        }
        let (lo, hi) = if b < zero { (b, zero) } else { (zero, b) };
        let valley = window[lo..=hi].iter().copied().min().unwrap_or(0);
        (valley as f64) < VALLEY_SHARE * window[b] as f64
    });
    (!rival).then_some(refit)
}

/// Tilts tried about the fitted attitude by [`best_attitude`], per tangent axis: a coarse pass
/// over `±3°` in steps of 0.5°, then a fine one over `±0.5°` about the best in steps of 0.1°.
const ATTITUDE_PASSES: [(f64, usize); 2] = [(0.0087, 6), (0.0017, 5)];

/// How many times the fitted attitude's count a tilted one must hold to be taken: seen
/// +1 to +10 % on ripples (a tilt along a crest), +22 to +120 % where one large bulge or pit
/// had tilted the fit.
const ATTITUDE_GAIN: f64 = 1.2;

/// The level (bins of `t/20`) whose `±t/4` holds the most of `residuals`, and that count.
fn most_common_level(residuals: impl Iterator<Item = f64>, t: f64) -> (f64, usize) {
    let keep = t / 4.0;
    let step = t / 20.0;
    let span = 4.0 * t;
    let cells = (2.0 * span / step).ceil() as usize;
    let mut counts = vec![0usize; cells];
    for r in residuals {
        if r.abs() < span {
            counts[(((r + span) / step) as usize).min(cells - 1)] += 1;
        }
    }
    let reach = (keep / step).round() as usize;
    let mut window: usize = counts[..reach.min(cells)].iter().sum();
    let mut best = (0.0, 0);
    for c in 0..cells {
        if c + reach < cells {
            window += counts[c + reach];
        }
        if c > reach {
            window -= counts[c - reach - 1];
        }
        if window > best.1 {
            best = ((c as f64 + 0.5) * step - span, window);
        }
    }
    best
}

/// The plane of the fitted one's attitude tilted by the slopes `(a, b)` along its tangent axes
/// `e1`, `e2` about `centre`, with the most common level of the points on it: `(plane, level,
/// count)`, searched over [`ATTITUDE_PASSES`]. The untilted attitude wins ties.
fn best_attitude(
    plane: &Plane,
    sample: &[Point3<f64>],
    residuals: &[f64],
    t: f64,
) -> (Plane, f64, usize) {
    let normal = plane.normal();
    let PlaneAxes { u: e1, v: e2 } = plane_axes(&normal);
    let centre = mean(sample);
    let uv: Vec<(f64, f64)> = sample
        .iter()
        .map(|p| ((p - centre).dot(&e1), (p - centre).dot(&e2)))
        .collect();
    let count = |a: f64, b: f64| {
        most_common_level(
            residuals
                .iter()
                .zip(&uv)
                .map(|(r, (u, v))| r - a * u - b * v),
            t,
        )
    };
    let untilted = count(0.0, 0.0);
    let mut best = (0.0, 0.0, untilted.0, untilted.1);
    for (step, reach) in ATTITUDE_PASSES {
        let (a0, b0) = (best.0, best.1);
        let reach = reach as i32;
        for i in -reach..=reach {
            for j in -reach..=reach {
                let (a, b) = (a0 + f64::from(i) * step, b0 + f64::from(j) * step);
                let (level, n) = count(a, b);
                if n > best.3 {
                    best = (a, b, level, n);
                }
            }
        }
    }
    let (a, b, level, most) = best;
    // A tilt must hold a good share more of the top than the fitted attitude does: on a
    // ripple a slight tilt gains a few per cent by running along a crest, and the fitted
    // attitude (a least-squares plane, the middle of the ripple) is the right one there.
    if (most as f64) < ATTITUDE_GAIN * untilted.1 as f64 {
        return (*plane, untilted.0, untilted.1);
    }
    let tilted = (normal - e1 * a - e2 * b).normalize();
    // The tilted plane through the fitted one's point over the centre; the level is measured
    // from it along the tilted normal (the slopes are small: the scale differs by under 0.2 %).
    let foot = centre - normal * plane.signed_distance(&centre);
    let start = Plane::from_point_normal(&foot, &tilted).unwrap_or(*plane);
    (start, level, most)
}

/// A wall levelled across by [`level_across_wall`] keeps its levelled plane when that plane's
/// plateau ([`plateau_hold`]) holds at least this share of the unlevelled one's: on ripples and
/// one-sided ridges the levelled plane is right while holding 1-11 % less, on trenches along
/// one side of the wall it is wrong and holds 22-37 % less.
pub const LEVELLED_HOLD: f64 = 0.85;

/// How many of `points` (a strided sample) the plane's most common level holds within `±t/4`:
/// how well a plane holds the layer's top, to choose between two.
pub fn plateau_hold(points: &[Point3<f32>], plane: &Plane, layer_thickness_mm: f64) -> usize {
    let stride = points.len().div_ceil(SAMPLE / 4).max(1);
    let residuals = points
        .iter()
        .step_by(stride)
        .map(|p| plane.signed_distance(&wide(p)));
    most_common_level(residuals, layer_thickness_mm).1
}

/// A top narrower than this across (the footprint's width along its minor axis, from the
/// spread of its points: `sqrt(12 λ_min)`) is a thin wall for [`level_across_wall`], mm.
pub const WALL_WIDTH_MM: f64 = 6.0;

/// Length of the cross-sections of a wall, mm.
const SLICE_MM: f64 = 1.0;

/// Fewest cross-sections a wall must have for its tilt across to be judged.
const MIN_SLICES: usize = 5;

/// Margin left out at each side of a cross-section wider than 1.5 mm (the rolling border),
/// mm.
const SLICE_MARGIN_MM: f64 = 0.4;

/// Turns `plane` about a thin wall's axis to the wall's own tilt across, when the top is a
/// wall ([`WALL_WIDTH_MM`]); `None` otherwise.
///
/// Across a 2–4 mm wall a least-squares plane is poorly held: a ridge or a pit on one side
/// of the wall, or one side's roll-off, mixed pixels and side-wall returns, tilt it by
/// several degrees (seen at 5–10° on walls whose top leans under 3°), and the other side then
/// reads as a dent or a bulge. A defect covers only the part of the wall it lies on, so the
/// tilt across is the **median over the wall's 1 mm cross-sections** of each one's
/// least-squares slope (its rolling borders left out): the sections free of defects outvote
/// the others. The plane keeps its tilt along the wall and its height at the points' centre.
pub fn level_across_wall(points: &[Point3<f32>], plane: &Plane) -> Option<Plane> {
    let stride = points.len().div_ceil(4 * SAMPLE).max(1);
    let sample: Vec<Point3<f64>> = points.iter().step_by(stride).map(wide).collect();
    if sample.len() < 30 * MIN_SLICES {
        return None;
    }
    let normal = plane.normal();
    let PlaneAxes { u: e1, v: e2 } = plane_axes(&normal);
    let n = sample.len() as f64;
    let centre = mean(&sample);
    let uv: Vec<(f64, f64)> = sample
        .iter()
        .map(|p| ((p - centre).dot(&e1), (p - centre).dot(&e2)))
        .collect();
    let (mut suu, mut suv, mut svv) = (0.0, 0.0, 0.0);
    for &(u, v) in &uv {
        suu += u * u;
        suv += u * v;
        svv += v * v;
    }
    let (suu, suv, svv) = (suu / n, suv / n, svv / n);
    // The covariance's eigenvalues and the major axis's angle.
    let mean = 0.5 * (suu + svv);
    let spread = (0.25 * (suu - svv).powi(2) + suv * suv).sqrt();
    let minor = mean - spread;
    let width = (12.0 * minor.max(0.0)).sqrt();
    if width >= WALL_WIDTH_MM {
        return None;
    }
    let angle = 0.5 * (2.0 * suv).atan2(suu - svv);
    let (along, across) = (
        e1 * angle.cos() + e2 * angle.sin(),
        e2 * angle.cos() - e1 * angle.sin(),
    );
    // Cross-sections along the wall: (across coordinate, residual) of their points.
    let mut slices: std::collections::BTreeMap<i64, Vec<(f64, f64)>> = Default::default();
    for p in &sample {
        let s = ((p - centre).dot(&along) / SLICE_MM).floor() as i64;
        let w = (p - centre).dot(&across);
        slices
            .entry(s)
            .or_default()
            .push((w, plane.signed_distance(p)));
    }
    let mut slopes: Vec<f64> = slices
        .into_values()
        .filter_map(|mut section| {
            if section.len() < 30 {
                return None;
            }
            section.sort_by(|a, b| a.0.total_cmp(&b.0));
            let lo = section[section.len() / 20].0;
            let hi = section[section.len() - 1 - section.len() / 20].0;
            if hi - lo < 0.6 * width {
                return None;
            }
            let margin = if hi - lo > 1.5 { SLICE_MARGIN_MM } else { 0.0 };
            let inner: Vec<(f64, f64)> = section
                .into_iter()
                .filter(|&(w, _)| w > lo + margin && w < hi - margin)
                .collect();
            line_slope(&inner)
        })
        .collect();
    if slopes.len() < MIN_SLICES {
        return None;
    }
    let slope = median(&mut slopes);
    // r' = r − slope · ((p − centre) · across): the plane turned about the wall's axis
    // through the centre's foot.
    let [a, b, c, d] = plane.coefficients();
    let tilted = Vector3::new(a, b, c) - across * slope;
    let offset = d + slope * centre.coords.dot(&across);
    Plane::from_coefficients(tilted.x, tilted.y, tilted.z, offset)
        .ok()
        .map(Plane::facing_up)
}

/// The least-squares slope of `y` over `x` (at least 20 points spread along `x`).
fn line_slope(points: &[(f64, f64)]) -> Option<f64> {
    if points.len() < 20 {
        return None;
    }
    let n = points.len() as f64;
    let (mx, my) = points
        .iter()
        .fold((0.0, 0.0), |(a, b), &(x, y)| (a + x / n, b + y / n));
    let (sxx, sxy) = points.iter().fold((0.0, 0.0), |(a, b), &(x, y)| {
        (a + (x - mx) * (x - mx), b + (x - mx) * (y - my))
    });
    (sxx > 1e-9).then(|| sxy / sxx)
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

    /// A 3 x 40 mm wall along a yawed axis at 0.05 mm spacing, its top on `truth`, plus
    /// `bump(s, w)` (`s` along the wall from its middle, `w` across from its axis) and noise.
    fn wall(truth: &Plane, bump: impl Fn(f32, f32) -> f32) -> Vec<Point3<f32>> {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let [a, b, c, d] = truth.coefficients();
        let (ax, ay) = (0.3f32.cos(), 0.3f32.sin());
        let mut pts = Vec::new();
        for i in 0..800 {
            for j in 0..60 {
                let (s, w) = (0.05 * i as f32 - 20.0, 0.05 * j as f32 - 1.5);
                let (x, y) = (10.0 + s * ax - w * ay, 5.0 + s * ay + w * ax);
                let z = (-(a * f64::from(x) + b * f64::from(y) + d) / c) as f32;
                pts.push(Point3::new(
                    x,
                    y,
                    z + bump(s, w) + rng.gen_range(-0.01..=0.01),
                ));
            }
        }
        pts
    }

    #[test]
    fn a_ridge_on_one_side_of_a_wall_does_not_tilt_the_plane_across_it() {
        let truth = truth();
        // A ridge on the wall's outer side along 15 of its 40 mm: its flank rises across the
        // whole top, to 0.3 mm at the outer edge.
        let ridge = |s: f32, w: f32| if s < -5.0 { 0.1 * (w + 1.5) } else { 0.0 };
        let pts = wall(&truth, ridge);
        let (fitted, _) = fit_reference_plane(&pts, None).expect("fit");
        let levelled = level_across_wall(&pts, &fitted).expect("a wall");
        assert!(
            fitted.angle_to(&truth) > 0.02,
            "the ridge tilts the least-squares plane: {} rad",
            fitted.angle_to(&truth)
        );
        assert!(
            levelled.angle_to(&truth) < 0.006,
            "levelled across the wall: {} rad off",
            levelled.angle_to(&truth)
        );
        assert!(
            plateau_hold(&pts, &levelled, 0.3) as f64
                >= LEVELLED_HOLD * plateau_hold(&pts, &fitted, 0.3) as f64,
            "the levelled plane is kept"
        );
        // A flat wall keeps its plane, and a wide top is no wall.
        let flat = wall(&truth, |_, _| 0.0);
        let (fitted, _) = fit_reference_plane(&flat, None).expect("fit");
        let levelled = level_across_wall(&flat, &fitted).expect("a wall");
        assert!(levelled.angle_to(&truth) < 0.002);
        let wide = window(&truth, 0.01, |_, _| 0.0);
        let (fitted, _) = fit_reference_plane(&wide, None).expect("fit");
        assert_eq!(level_across_wall(&wide, &fitted), None);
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

    /// A ripple over a third of the window (its crests and troughs ±0.4 mm, t = 0.3 mm) on a
    /// flat layer: the fit may land anywhere between, the plateau is the flat two thirds.
    #[test]
    fn a_ripple_over_part_of_the_window_settles_on_the_flat_layer() {
        let t = 0.3;
        let wave = |x: f32, _y: f32| {
            if x < 10.0 {
                0.4 * (std::f32::consts::TAU * x / 2.5).sin()
            } else {
                0.0
            }
        };
        let pts = window(&truth(), 0.02, wave);
        // A start pulled up by 0.15 mm and tilted: what a crest-heavy fit gives.
        let off = Plane::from_coefficients(0.013, -0.02, 1.0, -5.15).expect("plane");
        let settled = settle_on_plateau(&pts, &off, t).expect("moved");
        let centre = Point3::new(20.0, 15.0, 5.0);
        assert!(
            (settled.signed_distance(&centre) - truth().signed_distance(&centre)).abs() < 0.02,
            "{settled:?}"
        );
        assert!(settled.angle_to(&truth()) < 1e-3);
    }

    /// A ripple over the whole window has two levels, crests and troughs, with a valley
    /// between: no plateau, the fitted plane (between them) stays.
    #[test]
    fn a_ripple_over_the_whole_window_has_no_plateau() {
        let wave = |x: f32, _y: f32| 0.4 * (std::f32::consts::TAU * (x - 14.95) / 5.98).cos();
        let pts = window(&truth(), 0.02, wave);
        let (fitted, _) = fit_reference_plane(&pts, None).expect("fit");
        assert_eq!(settle_on_plateau(&pts, &fitted, 0.3), None);
    }

    /// A 3 mm wide strip (a thin wall's top) with a trench over its middle 40 %: the plateau
    /// is the untouched 60 %, and its plane does not tip about the strip's axis.
    #[test]
    fn a_trench_along_a_thin_wall_leaves_the_plateau_on_the_wall() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let [a, b, c, d] = truth().coefficients();
        let mut pts = Vec::new();
        for i in 0..300 {
            for j in 0..30 {
                let (x, y) = (0.1 * i as f32, 10.0 + 0.1 * j as f32);
                let z = (-(a * f64::from(x) + b * f64::from(y) + d) / c) as f32;
                let trench = if (9.0..21.0).contains(&x) { -0.3 } else { 0.0 };
                pts.push(Point3::new(x, y, z + trench + rng.gen_range(-0.02..=0.02)));
            }
        }
        let (fitted, _) = fit_reference_plane(&pts, None).expect("fit");
        let settled = settle_on_plateau(&pts, &fitted, 0.3).unwrap_or(fitted);
        let centre = Point3::new(20.0, 11.5, 5.0);
        assert!(
            (settled.signed_distance(&centre) - truth().signed_distance(&centre)).abs() < 0.02,
            "{settled:?}"
        );
        assert!(
            settled.angle_to(&truth()) < 2e-3,
            "{}",
            settled.angle_to(&truth())
        );
    }

    /// A bulge 1.2 mm high (4 t) over 14 of a wall's 40 mm tilts the fit along the wall, so
    /// the untouched part of the top lies on a slant of the fitted attitude: the attitude that
    /// holds the most of it is found, and the plane settles on the layer.
    #[test]
    fn a_long_bulge_on_one_end_of_a_wall_does_not_tilt_the_plane_along_it() {
        let t = 0.3;
        let truth = truth();
        let bulge = |s: f32, _w: f32| {
            let d = (s - 11.0) / 4.0;
            1.2 * (-0.5 * d * d).exp()
        };
        let pts = wall(&truth, bulge);
        let (fitted, _) = fit_reference_plane(&pts, None).expect("fit");
        assert!(
            fitted.angle_to(&truth) > 0.01,
            "the bulge tilts the fit: {} rad",
            fitted.angle_to(&truth)
        );
        let settled = settle_on_plateau(&pts, &fitted, t).expect("moved");
        // The bulge's skirt below t/4 stays in the plateau's band: a few mrad, 0.06 mm over
        // the 20 mm of the untouched end.
        assert!(
            settled.angle_to(&truth) < 4e-3
                && settled.angle_to(&truth) * 3.0 < fitted.angle_to(&truth),
            "settled {} rad off, the fit {}",
            settled.angle_to(&truth),
            fitted.angle_to(&truth)
        );
        // On the untouched end, the layer's height is the truth's.
        let far = Point3::new(10.0 - 15.0 * 0.3f64.cos(), 5.0 - 15.0 * 0.3f64.sin(), 5.0);
        assert!(
            (settled.signed_distance(&far) - truth.signed_distance(&far)).abs() < 0.03,
            "{settled:?}"
        );
    }

    /// A trench 0.4 mm deep along the outer half of a wall over 30 of its 40 mm tilts every
    /// cross-section: the levelled plane holds far less of the top than the layer's own, which
    /// is the one kept.
    #[test]
    fn a_trench_along_one_side_of_a_wall_is_no_tilt_across_it() {
        let t = 0.3;
        let truth = truth();
        let trench = |s: f32, w: f32| {
            if s > -15.0 && s < 15.0 && w > 0.2 {
                -0.4
            } else {
                0.0
            }
        };
        let pts = wall(&truth, trench);
        // Given the layer's own plane, the levelling tilts it off.
        let levelled = level_across_wall(&pts, &truth).expect("a wall");
        assert!(
            levelled.angle_to(&truth) > 0.05,
            "the cross-sections tilt with the trench: {} rad",
            levelled.angle_to(&truth)
        );
        let (kept, plain) = (
            plateau_hold(&pts, &levelled, t),
            plateau_hold(&pts, &truth, t),
        );
        assert!(
            (kept as f64) < LEVELLED_HOLD * plain as f64,
            "levelled holds {kept}, plain {plain}"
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
