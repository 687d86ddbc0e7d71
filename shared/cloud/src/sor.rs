//! Statistical outlier removal, with the semantics of pcl::StatisticalOutlierRemoval
//! (PCL 1.8 and later, checked against PCL 1.13's `pcl_outlier_removal`):
//!
//! - for every point, `d̄` = the mean distance to its `k` nearest *other* points (PCL asks
//!   its search for `k + 1` and drops the first answer, the point itself);
//! - over all points, `μ` = mean of `d̄`, `σ` = sample standard deviation (n - 1), both
//!   from running sums in `f64` of the `f32` values, as PCL does;
//! - a point is kept when `d̄ ≤ μ + std_mul·σ`.
//!
//! One departure, where PCL's statistic breaks down: a point so far from the others that
//! its `d̄` (or `d̄²`, summed in `f32` as PCL does) is not finite (a coordinate near 1e20
//! or beyond) would make `σ` NaN or infinite, and PCL then keeps every point, the far one
//! too (a NaN threshold fails no comparison). Here such points are left out of `μ` and
//! `σ` and removed: the outliers they are.
//!
//! Open3D's `remove_statistical_outlier(nb_neighbors, std_ratio)` counts the point itself
//! among its neighbours: `nb_neighbors = k + 1` selects the same points (every `d̄` is
//! scaled by the same `k / (k + 1)`), except ties at the threshold.
//!
//! Two paths give bit-identical results ([`crate::neighbours`]): [`Sor::filter`] for any
//! cloud in any order, [`Sor::filter_profiles`] for a cloud that arrived profile by
//! profile (about as fast). Either runs on [`SorParams::threads`] threads, with the
//! same result.

use std::num::NonZeroUsize;

use crate::neighbours::{MAX_POINTS, NotAScan, WORK_PER_NEIGHBOUR, mean_distances_bounded};
use crate::{PointCloud, Profiles};

/// Why a statistical outlier filter could not be made or run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SorError {
    /// `k` is zero.
    #[error("statistical outlier removal needs k >= 1 neighbours")]
    ZeroK,
    /// `std_mul` is negative or not finite.
    #[error("statistical outlier removal std_mul must be finite and >= 0, got {0}")]
    BadStdMul(f64),
    /// The cloud has no more than `k` points.
    #[error("statistical outlier removal with k = {k} needs more than {k} points, got {got}")]
    TooFewPoints {
        /// Neighbours asked for.
        k: usize,
        /// Points in the cloud.
        got: usize,
    },
    /// The cloud has more points than the neighbour search indexes.
    #[error("statistical outlier removal takes at most {max} points, got {got}")]
    TooManyPoints {
        /// Points it takes.
        max: usize,
        /// Points in the cloud.
        got: usize,
    },
    /// A point has a non-finite coordinate.
    #[error("point {0} has a non-finite coordinate")]
    NonFinite(usize),
    /// The neighbour search gave up: no surface scan costs this much.
    #[error(transparent)]
    NotAScan(#[from] NotAScan),
    /// The profile layout does not cover the cloud.
    #[error("the profile layout covers {layout} points, the cloud has {cloud}")]
    LayoutMismatch {
        /// Points in the layout.
        layout: usize,
        /// Points in the cloud.
        cloud: usize,
    },
}

/// Parameters of [`Sor`]. Defaults: `k = 10`, `std_mul = 1.0` (see [`crate::pipeline`]),
/// one thread.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SorParams {
    k: usize,
    std_mul: f64,
    threads: NonZeroUsize,
}

impl Default for SorParams {
    fn default() -> Self {
        Self {
            k: 10,
            std_mul: 1.0,
            threads: NonZeroUsize::MIN,
        }
    }
}

impl SorParams {
    /// Number of neighbours (PCL `setMeanK`).
    pub fn k(mut self, k: usize) -> Self {
        self.k = k;
        self
    }

    /// Standard deviation multiplier (PCL `setStddevMulThresh`).
    pub fn std_mul(mut self, std_mul: f64) -> Self {
        self.std_mul = std_mul;
        self
    }

    /// Threads the neighbour search runs on (the result does not depend on it).
    pub fn threads(mut self, threads: NonZeroUsize) -> Self {
        self.threads = threads;
        self
    }

    /// Validates the parameters.
    pub fn check(self) -> Result<Sor, SorError> {
        if self.k == 0 {
            return Err(SorError::ZeroK);
        }
        if !(self.std_mul.is_finite() && self.std_mul >= 0.0) {
            return Err(SorError::BadStdMul(self.std_mul));
        }
        Ok(Sor { params: self })
    }
}

/// What the filter decided.
#[derive(Clone, Debug, PartialEq)]
pub struct SorOutcome {
    /// The kept points, in input order.
    pub cloud: PointCloud,
    /// `keep[i]`: point `i` of the input was kept.
    pub keep: Vec<bool>,
    /// Mean distance of each input point to its k nearest other points.
    pub mean_distances: Vec<f32>,
    /// `μ + std_mul·σ`.
    pub threshold: f64,
}

/// A checked statistical outlier filter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sor {
    params: SorParams,
}

impl Sor {
    /// Shorthand for `SorParams::default()`.
    pub fn params() -> SorParams {
        SorParams::default()
    }

    /// The validated parameters.
    pub fn parameters(&self) -> SorParams {
        self.params
    }

    /// The same filter on `threads` threads.
    pub fn with_threads(self, threads: NonZeroUsize) -> Self {
        Self {
            params: self.params.threads(threads),
        }
    }

    fn precheck(&self, cloud: &PointCloud) -> Result<(), SorError> {
        if let Some(i) = cloud.first_non_finite() {
            return Err(SorError::NonFinite(i));
        }
        if cloud.len() <= self.params.k {
            return Err(SorError::TooFewPoints {
                k: self.params.k,
                got: cloud.len(),
            });
        }
        if cloud.len() > MAX_POINTS {
            return Err(SorError::TooManyPoints {
                max: MAX_POINTS,
                got: cloud.len(),
            });
        }
        Ok(())
    }

    /// Filters any cloud, in any point order.
    pub fn filter(&self, cloud: &PointCloud) -> Result<SorOutcome, SorError> {
        self.precheck(cloud)?;
        let p = self.params;
        let budget = WORK_PER_NEIGHBOUR * (p.k as u64 + 1);
        let mean = mean_distances_bounded(&cloud.points, None, p.k, p.threads, budget)?;
        Ok(self.decide(cloud, mean))
    }

    /// Filters a cloud organised by `profiles`: same result as [`Sor::filter`].
    pub fn filter_profiles(
        &self,
        cloud: &PointCloud,
        profiles: &Profiles,
    ) -> Result<SorOutcome, SorError> {
        self.precheck(cloud)?;
        if profiles.points() != cloud.len() {
            return Err(SorError::LayoutMismatch {
                layout: profiles.points(),
                cloud: cloud.len(),
            });
        }
        let p = self.params;
        let budget = WORK_PER_NEIGHBOUR * (p.k as u64 + 1);
        let mean = mean_distances_bounded(&cloud.points, Some(profiles), p.k, p.threads, budget)?;
        Ok(self.decide(cloud, mean))
    }

    fn decide(&self, cloud: &PointCloud, mean_distances: Vec<f32>) -> SorOutcome {
        let (mut sum, mut sq, mut finite) = (0.0f64, 0.0f64, 0usize);
        for &d in &mean_distances {
            // Not finite: removed below, whatever the threshold (see the module text).
            if (d * d).is_finite() {
                sum += f64::from(d);
                sq += f64::from(d * d);
                finite += 1;
            }
        }
        let n = finite as f64;
        let var = (sq - sum * sum / n) / (n - 1.0);
        // Rounding can make a zero variance slightly negative.
        let threshold = sum / n + self.params.std_mul * var.max(0.0).sqrt();
        let keep: Vec<bool> = mean_distances
            .iter()
            .map(|&d| (d * d).is_finite() && f64::from(d) <= threshold)
            .collect();
        // Sized up front: a filtered collect would grow (and copy) the cloud as it goes.
        let mut points = Vec::with_capacity(keep.iter().filter(|&&k| k).count());
        points.extend(
            cloud
                .points
                .iter()
                .zip(&keep)
                .filter(|(_, k)| **k)
                .map(|(p, _)| *p),
        );
        SorOutcome {
            cloud: PointCloud::new(points),
            keep,
            mean_distances,
            threshold,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn noisy_plane(seed: u64) -> (PointCloud, Profiles) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut pts = Vec::new();
        for r in 0..30 {
            for c in 0..25 {
                let mut p = Point3::new(
                    c as f32 * 0.04,
                    r as f32 * 0.0125,
                    rng.gen_range(-0.003..0.003),
                );
                if rng.gen_bool(0.02) {
                    p.z += rng.gen_range(0.5..2.0);
                }
                pts.push(p);
            }
        }
        (PointCloud::new(pts), Profiles::uniform(25, 30))
    }

    #[test]
    fn random_floats_are_refused_as_no_scan_in_bounded_work() {
        // Random bit patterns read as floats, as a file of random bytes under a valid
        // header gives: magnitudes from 1e-38 to 1e38, most of the points where in f32
        // they are all equally far from a query. Unbounded, 200 k of them took minutes.
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let pts: Vec<Point3<f32>> = std::iter::repeat_with(|| {
            Point3::new(
                f32::from_bits(rng.r#gen()),
                f32::from_bits(rng.r#gen()),
                f32::from_bits(rng.r#gen()),
            )
        })
        .filter(|p| p.x.is_finite() && p.y.is_finite() && p.z.is_finite())
        .take(1_200_000)
        .collect();
        let sor = SorParams::default().check().expect("defaults");
        let cloud = PointCloud::new(pts);
        match sor.filter(&cloud) {
            Err(SorError::NotAScan(NotAScan::BelowResolution { share, .. })) => {
                assert!(share > 50.0, "{share}")
            }
            other => panic!("random floats: {:?}", other.map(|o| o.cloud.len())),
        }
        // The same crowd moved off the origin along x: found about its median.
        let moved = PointCloud::new(
            cloud
                .points
                .iter()
                .map(|p| Point3::new(p.x + 1.0e9, p.y, p.z))
                .collect(),
        );
        assert!(matches!(
            sor.filter(&moved),
            Err(SorError::NotAScan(NotAScan::BelowResolution { .. }))
        ));
        // A scan is not refused (the oracle tests check its values).
        let (plane, profiles) = noisy_plane(3);
        assert!(sor.filter(&plane).is_ok());
        assert!(sor.filter_profiles(&plane, &profiles).is_ok());
    }

    /// PCL's definition, written out with a brute-force neighbour search.
    fn oracle(cloud: &PointCloud, k: usize, std_mul: f64) -> Vec<bool> {
        let d: Vec<f32> = cloud
            .points
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let mut others: Vec<f32> = cloud
                    .points
                    .iter()
                    .enumerate()
                    .filter(|(j, _)| *j != i)
                    .map(|(_, q)| (p - q).norm_squared())
                    .collect();
                others.sort_by(f32::total_cmp);
                (others[..k]
                    .iter()
                    .map(|&x| f64::from(x.sqrt()))
                    .sum::<f64>()
                    / k as f64) as f32
            })
            .collect();
        let n = d.len() as f64;
        let mean = d.iter().map(|&x| f64::from(x)).sum::<f64>() / n;
        let var = d
            .iter()
            .map(|&x| (f64::from(x) - mean).powi(2))
            .sum::<f64>()
            / (n - 1.0);
        d.iter()
            .map(|&x| f64::from(x) <= mean + std_mul * var.sqrt())
            .collect()
    }

    #[test]
    fn matches_the_brute_force_definition_on_both_paths() {
        for (seed, k, std_mul) in [(1, 8, 1.0), (2, 3, 0.5), (3, 20, 2.0)] {
            let (cloud, prof) = noisy_plane(seed);
            let sor = Sor::params().k(k).std_mul(std_mul).check().expect("valid");
            let general = sor.filter(&cloud).expect("filter");
            let organised = sor.filter_profiles(&cloud, &prof).expect("filter");
            assert_eq!(general.keep, oracle(&cloud, k, std_mul), "seed {seed}");
            assert_eq!(organised, general, "seed {seed}");
            // The raised points are the ones removed.
            let removed: Vec<usize> = (0..cloud.len()).filter(|&i| !general.keep[i]).collect();
            assert!(!removed.is_empty());
            assert!(
                removed.iter().all(|&i| cloud.points[i].z > 0.1),
                "seed {seed}: {removed:?}"
            );
        }
    }

    #[test]
    fn a_point_too_far_for_the_statistic_is_removed_and_the_rest_judged_without_it() {
        let (cloud, _) = noisy_plane(4);
        let sor = Sor::params().k(8).check().expect("valid");
        let alone = sor.filter(&cloud).expect("filter");
        for far in [1.0e20f32, 1.0e30, f32::MAX] {
            let mut pts = cloud.points.clone();
            pts.insert(100, Point3::new(far, -far, 0.0));
            let with = sor.filter(&PointCloud::new(pts)).expect("filter");
            // PCL's statistic would be NaN or infinite here and keep every point.
            assert!(!with.keep[100], "the point at {far} is kept");
            assert!(
                with.threshold.is_finite(),
                "{far}: threshold {}",
                with.threshold
            );
            // Everything else is decided as if it were not there.
            let mut rest = with.keep.clone();
            rest.remove(100);
            assert_eq!(rest, alone.keep, "{far}");
        }
    }

    #[test]
    fn profile_path_equals_the_general_path_when_the_robot_stands_still() {
        // Profiles 10..40 all at one place, and profiles 25..35 sent twice.
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let (mut pts, mut starts) = (Vec::new(), Vec::new());
        for r in 0..60usize {
            let y = r.clamp(10, 40) as f32 * 0.0125;
            let profile: Vec<Point3<f32>> = (0..40)
                .map(|c| {
                    let z = rng.gen_range(-0.01..0.01) + if rng.gen_bool(0.02) { 1.5 } else { 0.0 };
                    Point3::new(c as f32 * 0.04, y, z)
                })
                .collect();
            for _ in 0..if (25..35).contains(&r) { 2 } else { 1 } {
                starts.push(pts.len());
                pts.extend_from_slice(&profile);
            }
        }
        let len = pts.len();
        let (cloud, prof) = (
            PointCloud::new(pts),
            Profiles::new(starts, len).expect("valid"),
        );
        for k in [3, 10, 30] {
            let sor = Sor::params().k(k).check().expect("valid");
            let general = sor.filter(&cloud).expect("filter");
            assert_eq!(
                sor.filter_profiles(&cloud, &prof).expect("filter"),
                general,
                "k {k}"
            );
            assert!(general.keep.iter().any(|&k| !k));
        }
    }

    #[test]
    fn point_order_and_threads_do_not_change_the_outcome() {
        use rand::seq::SliceRandom;
        let (cloud, prof) = noisy_plane(4);
        let mut shuffled = cloud.clone();
        shuffled.points.shuffle(&mut ChaCha8Rng::seed_from_u64(5));
        for k in [1, 10, 25, 50] {
            let sor = Sor::params().k(k).std_mul(0.5).check().expect("valid");
            let one = sor.filter(&cloud).expect("filter");
            assert_eq!(one.keep, oracle(&cloud, k, 0.5), "k {k}");
            let two = sor.with_threads(NonZeroUsize::new(2).expect("2"));
            assert_eq!(two.filter(&cloud).expect("filter"), one, "k {k}");
            assert_eq!(
                two.filter_profiles(&cloud, &prof).expect("filter"),
                one,
                "k {k}"
            );
            assert_eq!(
                sor.filter(&shuffled).expect("filter").keep,
                oracle(&shuffled, k, 0.5),
                "k {k}, shuffled"
            );
        }
    }

    #[test]
    fn bad_parameters_and_inputs_are_refused() {
        assert_eq!(Sor::params().k(0).check(), Err(SorError::ZeroK));
        assert_eq!(
            Sor::params().std_mul(-1.0).check(),
            Err(SorError::BadStdMul(-1.0))
        );
        assert!(Sor::params().std_mul(f64::NAN).check().is_err());
        let sor = Sor::params().k(3).check().expect("valid");
        let small = PointCloud::new(vec![Point3::origin(); 3]);
        assert_eq!(
            sor.filter(&small),
            Err(SorError::TooFewPoints { k: 3, got: 3 })
        );
        let mut nan = noisy_plane(1).0;
        nan.points[7].y = f32::NAN;
        assert_eq!(sor.filter(&nan), Err(SorError::NonFinite(7)));
        let (cloud, _) = noisy_plane(1);
        let wrong = Profiles::uniform(10, 3);
        assert!(matches!(
            sor.filter_profiles(&cloud, &wrong),
            Err(SorError::LayoutMismatch { .. })
        ));
    }

    #[test]
    fn identical_points_are_all_kept() {
        let sor = Sor::params().k(2).check().expect("valid");
        let same = PointCloud::new(vec![Point3::new(1.0, 2.0, 3.0); 5]);
        let out = sor.filter(&same).expect("filter");
        assert_eq!(out.cloud.len(), 5);
    }
}
