//! The cleaning pipeline of one window, in one place: statistical outlier removal, voxel
//! grid, segmentation (paper section 2.3, Subprocess 1). Used by `layerguard clean`,
//! `layerguard analyze` and the cleaning service. [`detect_profiles`] finds the profile
//! layout of a cloud written profile by profile without saying so (a PCD file with
//! HEIGHT 1), for the profile path of the outlier filter.
//!
//! Defaults, for our sensor (points ~0.04 mm apart across the laser line, ~0.0125 mm
//! along the track at 2000 profiles/s and 25 mm/s: ~2000 points/mm²) and our defects
//! (at least 0.15 mm high and ~1 mm wide):
//!
//! - `sor_k = 10`, `sor_std = 1.0`: ten neighbours span ~0.08 mm of surface, far below a
//!   defect's width, so a defect's own points vouch for each other; an isolated spatter
//!   point has a mean distance of tenths of mm and falls far above `μ + σ` (with 1 %
//!   outliers, σ is dominated by them and the threshold lands near 0.15 mm, the smallest
//!   defect height, while points on the edge of the laser line, ~1.3 μ, stay).
//! - `voxel = 0.1` mm: ~20 raw points per voxel (noise averaged down), ~10 voxels across
//!   the narrowest defect and ~100 points/mm² left for DBSCAN; the voxel height is the
//!   centroid, not quantised, so 0.15 mm defects keep their height.
//! - `ransac_threshold = 0.1` mm: below half the nominal layer thickness (0.2–0.3 mm),
//!   above the surface roughness; `ransac_iterations = 1000` with PCL's adaptive stop
//!   (two dominant planes stop it after a few dozen); `seed = 0`.
//! - segmentation: `min_height = 1.0` mm (below the part's several-mm height, above the
//!   substrate noise), `max_height = 2.5` mm (bulges reach 1.5 mm), `column = 0.25` mm
//!   and `column_depth = 0.75` mm (slopes up to ~72° count as surface), see
//!   [`crate::segment`].

use std::num::NonZeroUsize;
use std::time::{Duration, Instant};

use layerguard_geometry::Plane;
use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use crate::ransac::RansacPlane;
use crate::segment::{SegmentError, SegmentParams, Segmenter};
use crate::sor::{Sor, SorError};
use crate::voxel::{VoxelError, VoxelGrid};
use crate::{PointCloud, Profiles};

/// Why a window could not be cleaned.
#[derive(Debug, PartialEq, thiserror::Error)]
pub enum CleanError {
    /// Statistical outlier removal failed or its parameters are wrong.
    #[error("statistical outlier removal: {0}")]
    Sor(#[from] SorError),
    /// The voxel grid failed or its leaf size is wrong.
    #[error("voxel grid: {0}")]
    Voxel(#[from] VoxelError),
    /// Segmentation failed or its parameters are wrong.
    #[error("segmentation: {0}")]
    Segment(#[from] SegmentError),
}

impl CleanError {
    /// The window holds no part top to inspect: too few points to filter, no plane among
    /// them, or nothing above the substrate. What a laser line over empty space (past the
    /// substrate, out of the measuring range) or over the bare substrate gives: a fact
    /// about the scene, not a failure of the cleaning.
    pub fn nothing_in_view(&self) -> bool {
        matches!(
            self,
            Self::Sor(SorError::TooFewPoints { .. })
                | Self::Segment(SegmentError::NoTop(_))
                | Self::Segment(SegmentError::Ransac(crate::ransac::RansacError::NoPlane(_)))
        )
    }
}

/// Parameters of the whole cleaning; `Default` gives the documented defaults. Embeddable
/// in a service config: unknown keys are refused, missing keys take their default.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CleanParams {
    /// Neighbours of the statistical outlier filter (PCL mean_k).
    pub sor_k: usize,
    /// Standard deviation multiplier of the statistical outlier filter.
    pub sor_std: f64,
    /// Voxel leaf size, mm.
    pub voxel: f32,
    /// RANSAC inlier distance, mm.
    pub ransac_threshold: f64,
    /// RANSAC iteration cap.
    pub ransac_iterations: usize,
    /// RANSAC seed.
    pub seed: u64,
    /// Points less than this above the substrate are substrate, mm.
    pub min_height: f64,
    /// Points more than this above the top's plane are stray, mm.
    pub max_height: f64,
    /// Height-field column width, mm.
    pub column: f64,
    /// Depth under the top of its column past which a point is removed, mm.
    pub column_depth: f64,
}

impl Default for CleanParams {
    fn default() -> Self {
        Self {
            sor_k: 10,
            sor_std: 1.0,
            voxel: 0.1,
            ransac_threshold: 0.1,
            ransac_iterations: 1000,
            seed: 0,
            min_height: 1.0,
            max_height: 2.5,
            column: 0.25,
            column_depth: 0.75,
        }
    }
}

/// The three checked stages.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cleaner {
    sor: Sor,
    voxel: VoxelGrid,
    segmenter: Segmenter,
}

impl CleanParams {
    /// Validates every parameter (call once at start-up to refuse a bad config early).
    pub fn check(&self) -> Result<Cleaner, CleanError> {
        let sor = Sor::params().k(self.sor_k).std_mul(self.sor_std).check()?;
        let voxel = VoxelGrid::params().leaf(self.voxel).check()?;
        let ransac = RansacPlane::params()
            .distance_threshold(self.ransac_threshold)
            .max_iterations(self.ransac_iterations)
            .seed(self.seed);
        let segmenter = SegmentParams::default()
            .ransac(ransac)
            .min_height(self.min_height)
            .max_height(self.max_height)
            .column(self.column)
            .column_depth(self.column_depth)
            .check()?;
        Ok(Cleaner {
            sor,
            voxel,
            segmenter,
        })
    }
}

/// Points after each stage.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct StageCounts {
    /// Points in.
    pub input: usize,
    /// After statistical outlier removal.
    pub after_sor: usize,
    /// After the voxel grid.
    pub after_voxel: usize,
    /// In the segmented top surface.
    pub segmented: usize,
}

/// Wall-clock time of each stage.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StageTimings {
    /// Statistical outlier removal.
    pub sor: Duration,
    /// Voxel grid.
    pub voxel: Duration,
    /// Segmentation (RANSAC planes and cuts).
    pub segment: Duration,
}

impl StageTimings {
    /// All three stages.
    pub fn total(&self) -> Duration {
        self.sor + self.voxel + self.segment
    }
}

/// A cleaned window.
#[derive(Clone, Debug, PartialEq)]
pub struct Cleaned {
    /// The segmented top surface (defects included).
    pub cloud: PointCloud,
    /// Reference plane of the top, normal facing up (for the defect stage).
    pub plane: Plane,
    /// The substrate plane, when the window sees one.
    pub substrate: Option<Plane>,
    /// Points after each stage.
    pub counts: StageCounts,
    /// Time of each stage.
    pub timings: StageTimings,
}

impl Cleaner {
    /// The same cleaning with the outlier filter on `threads` threads (same result).
    pub fn with_threads(self, threads: NonZeroUsize) -> Self {
        Self {
            sor: self.sor.with_threads(threads),
            ..self
        }
    }

    /// Cleans any cloud.
    pub fn clean(&self, cloud: &PointCloud) -> Result<Cleaned, CleanError> {
        let t = Instant::now();
        let sor = self.sor.filter(cloud)?;
        self.finish(cloud.len(), sor.cloud, t.elapsed())
    }

    /// Cleans a cloud organised by `profiles` (the profile path of the outlier filter, the
    /// same result).
    pub fn clean_profiles(
        &self,
        cloud: &PointCloud,
        profiles: &Profiles,
    ) -> Result<Cleaned, CleanError> {
        let t = Instant::now();
        let sor = self.sor.filter_profiles(cloud, profiles)?;
        self.finish(cloud.len(), sor.cloud, t.elapsed())
    }

    fn finish(
        &self,
        input: usize,
        after_sor: PointCloud,
        sor_time: Duration,
    ) -> Result<Cleaned, CleanError> {
        let t = Instant::now();
        let voxel = self.voxel.filter(&after_sor)?;
        let voxel_time = t.elapsed();
        let t = Instant::now();
        let seg = self.segmenter.segment(&voxel)?;
        let segment_time = t.elapsed();
        Ok(Cleaned {
            counts: StageCounts {
                input,
                after_sor: after_sor.len(),
                after_voxel: voxel.len(),
                segmented: seg.cloud.len(),
            },
            timings: StageTimings {
                sor: sor_time,
                voxel: voxel_time,
                segment: segment_time,
            },
            cloud: seg.cloud,
            plane: seg.top,
            substrate: seg.substrate,
        })
    }
}

/// Cleans any cloud with `params`.
pub fn clean(cloud: &PointCloud, params: &CleanParams) -> Result<Cleaned, CleanError> {
    params.check()?.clean(cloud)
}

/// Cleans a cloud organised by `profiles` with `params`: same result as [`clean`].
pub fn clean_profiles(
    cloud: &PointCloud,
    profiles: &Profiles,
    params: &CleanParams,
) -> Result<Cleaned, CleanError> {
    params.check()?.clean_profiles(cloud, profiles)
}

/// Points below which no layout is looked for.
const MIN_DETECT: usize = 64;
/// A step back along the profile axis longer than this many typical steps may start a
/// profile; it does when it is also longer than half the typical profile's extent.
const RESET_STEPS: f32 = 16.0;
/// Steps that must go the scan's way along its profile axis, of all that move along it.
const FORWARD: f64 = 0.8;
/// Points a typical profile must have.
const MIN_PROFILE: usize = 8;

/// The profiles of a cloud written profile by profile, found from the point order: along
/// the laser line one coordinate moves a little at each point, the same way, and jumps
/// back at each profile start. Tries x, y and z; `None` when no axis shows that pattern
/// (the points are in some other order). A wrong layout would only make the outlier
/// filter slower, never change its result.
pub fn detect_profiles(points: &[Point3<f32>]) -> Option<Profiles> {
    let n = points.len();
    if n < MIN_DETECT {
        return None;
    }
    let mut best: Option<(f64, Vec<usize>)> = None;
    for a in 0..3 {
        let step = |i: usize| points[i + 1][a] - points[i][a];
        let mut sample: Vec<f32> = (0..n - 1)
            .step_by((n / 4096).max(1))
            .map(|i| step(i).abs())
            .collect();
        let mid = sample.len() / 2;
        let typical = *sample.select_nth_unstable_by(mid, f32::total_cmp).1;
        if !(typical > 0.0 && typical.is_finite()) {
            // Most points do not move along this axis.
            continue;
        }
        let (mut up, mut down) = (0usize, 0usize);
        let mut jumps = Vec::new();
        for i in 0..n - 1 {
            let d = step(i);
            up += usize::from(d > 0.0);
            down += usize::from(d < 0.0);
            if d.abs() > RESET_STEPS * typical {
                jumps.push((i + 1, d));
            }
        }
        let forward = up.max(down) as f64 / (up + down) as f64;
        if forward < FORWARD {
            continue;
        }
        let back = if up >= down { -1.0 } else { 1.0 };
        let starts: Vec<usize> = jumps
            .iter()
            .filter(|&&(_, d)| d * back > 0.0)
            .map(|&(i, _)| i)
            .collect();
        // The typical extent of the pieces between those jumps.
        let mut spans: Vec<f32> = std::iter::once(0)
            .chain(starts.iter().copied())
            .zip(starts.iter().copied().chain(std::iter::once(n)))
            .map(|(from, to)| {
                let (lo, hi) = points[from..to]
                    .iter()
                    .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), p| {
                        (lo.min(p[a]), hi.max(p[a]))
                    });
                hi - lo
            })
            .collect();
        let mid = spans.len() / 2;
        let extent = *spans.select_nth_unstable_by(mid, f32::total_cmp).1;
        let starts: Vec<usize> = std::iter::once(0)
            .chain(
                jumps
                    .iter()
                    .filter(|&&(_, d)| d * back > 0.5 * extent)
                    .map(|&(i, _)| i),
            )
            .collect();
        if starts.len() < 2 {
            continue;
        }
        let mut lengths: Vec<usize> = starts
            .windows(2)
            .map(|w| w[1] - w[0])
            .chain(std::iter::once(n - starts[starts.len() - 1]))
            .collect();
        let mid = lengths.len() / 2;
        if *lengths.select_nth_unstable(mid).1 < MIN_PROFILE {
            continue;
        }
        if best.as_ref().is_none_or(|(f, _)| forward > *f) {
            best = Some((forward, starts));
        }
    }
    best.and_then(|(_, starts)| Profiles::new(starts, n).ok())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `rows` profiles along y of up to `width` points along x (`dir` +1 or -1), with
    /// dropped points and height spatter, rotated by `angle` about z.
    fn scan(rows: usize, width: usize, dir: f32, angle: f32) -> (Vec<Point3<f32>>, Vec<usize>) {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(rows as u64);
        let (mut pts, mut starts) = (Vec::new(), Vec::new());
        let (c, s) = (angle.cos(), angle.sin());
        for r in 0..rows {
            starts.push(pts.len());
            for i in 0..width {
                if rng.gen_bool(0.1) {
                    continue;
                }
                let x = dir * i as f32 * 0.04;
                let y = r as f32 * 0.0125 + rng.gen_range(-0.001..0.001);
                let z = if rng.gen_bool(0.02) {
                    rng.gen_range(-3.0..8.0)
                } else {
                    0.0
                };
                pts.push(Point3::new(c * x - s * y, s * x + c * y, z));
            }
        }
        (pts, starts)
    }

    #[test]
    fn a_window_with_no_part_top_is_nothing_in_view_and_bad_input_is_not() {
        let params = CleanParams::default();
        let few = PointCloud::new(vec![Point3::new(0.0, 0.0, 0.0); params.sor_k]);
        let e = clean(&few, &params).expect_err("too few points");
        assert!(e.nothing_in_view(), "{e}");
        // A line (the laser's points along one edge): no plane among them.
        let line: Vec<Point3<f32>> = (0..200)
            .map(|i| Point3::new(i as f32 * 0.05, 0.0, 0.0))
            .collect();
        match clean(&PointCloud::new(line), &params) {
            Err(e) => assert!(e.nothing_in_view(), "{e}"),
            Ok(c) => panic!("a line cleaned into {} points", c.cloud.points.len()),
        }
        // A non-finite point is bad input, not an empty scene.
        let mut bad = vec![Point3::new(0.0, 0.0, 0.0); 50];
        bad[7].z = f32::NAN;
        let e = clean(&PointCloud::new(bad), &params).expect_err("NaN");
        assert!(!e.nothing_in_view(), "{e}");
    }

    #[test]
    fn a_scan_written_profile_by_profile_is_found() {
        for (dir, angle) in [
            (1.0, 0.0),
            (-1.0, 0.0),
            (1.0, 0.5),
            (-1.0, 1.2),
            (1.0, std::f32::consts::FRAC_PI_2),
        ] {
            let (pts, starts) = scan(60, 300, dir, angle);
            let found = detect_profiles(&pts).expect("a scan");
            assert_eq!(
                found.starts(),
                starts.as_slice(),
                "dir {dir}, angle {angle}"
            );
        }
    }

    #[test]
    fn other_orders_are_not_taken_for_a_scan() {
        use rand::SeedableRng;
        use rand::seq::SliceRandom;
        let (mut pts, _) = scan(60, 300, 1.0, 0.3);
        let one_profile = scan(1, 300, 1.0, 0.0).0;
        assert_eq!(detect_profiles(&one_profile), None);
        assert_eq!(detect_profiles(&pts[..40]), None);
        pts.shuffle(&mut rand_chacha::ChaCha8Rng::seed_from_u64(1));
        assert_eq!(detect_profiles(&pts), None);
        pts.sort_by(|a, b| a.x.total_cmp(&b.x));
        assert_eq!(detect_profiles(&pts), None);
        assert_eq!(
            detect_profiles(&vec![Point3::new(1.0, 2.0, 3.0); 500]),
            None
        );
        // Non-finite points (the filter refuses them later) are no reason to panic.
        let mut odd = scan(20, 100, 1.0, 0.0).0;
        odd[7].x = f32::NAN;
        odd[300].y = f32::INFINITY;
        let _ = detect_profiles(&odd);
        // Whatever is found, the outlier filter gives the general path's result.
        let (pts, _) = scan(40, 100, 1.0, 0.0);
        let mut cloud = PointCloud::new(pts);
        cloud.points.rotate_left(17);
        let cleaner = CleanParams::default().check().expect("valid").sor;
        if let Some(found) = detect_profiles(&cloud.points) {
            assert_eq!(
                cleaner.filter_profiles(&cloud, &found).expect("filter"),
                cleaner.filter(&cloud).expect("filter")
            );
        }
    }

    #[test]
    fn config_takes_defaults_and_refuses_unknown_keys() {
        let p: CleanParams = serde_json::from_str(r#"{"voxel": 0.2}"#).expect("valid");
        assert_eq!(
            p,
            CleanParams {
                voxel: 0.2,
                ..CleanParams::default()
            }
        );
        let e = serde_json::from_str::<CleanParams>(r#"{"voxle": 0.2}"#).expect_err("typo");
        assert!(e.to_string().contains("unknown field"), "{e}");
    }

    #[test]
    fn bad_parameters_are_refused_before_any_work() {
        for bad in [
            CleanParams {
                sor_k: 0,
                ..Default::default()
            },
            CleanParams {
                voxel: -1.0,
                ..Default::default()
            },
            CleanParams {
                ransac_threshold: 0.0,
                ..Default::default()
            },
            CleanParams {
                column_depth: f64::NAN,
                ..Default::default()
            },
        ] {
            assert!(bad.check().is_err(), "{bad:?}");
        }
        assert!(CleanParams::default().check().is_ok());
    }
}
