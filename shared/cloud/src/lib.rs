//! layerguard-cloud: point clouds, PCD files and the cleaning filters.
//!
//! Layout:
//! - [`PointCloud`]: points in millimetres, `f32`, in the order they were acquired, and
//!   [`Profiles`]: where each sensor profile starts in such a cloud.
//! - [`pcd`]: PCD v0.7 files (read ascii, binary, binary_compressed; write ascii, binary).
//! - [`sor`]: statistical outlier removal (pcl::StatisticalOutlierRemoval), with a general
//!   path for any cloud and an exact path for clouds organised by profile, one or
//!   more threads, and a kiddo k-d tree as their reference ([`neighbours`]).
//! - [`voxel`]: voxel grid down-sampling (pcl::VoxelGrid).
//! - [`ransac`]: RANSAC plane segmentation (pcl::SACSegmentation, SACMODEL_PLANE).
//! - [`segment`]: our segmentation of a window: substrate out, top surface in.
//! - [`pipeline`]: [`clean`], the one entry point used by `layerguard clean`, `analyze`
//!   and the cleaning service, with [`CleanParams`]; [`pipeline::detect_profiles`] finds
//!   the profiles of a cloud from its point order.
//!
//! Every filter takes validated parameters (a `*Params` builder whose `check()` returns
//! the runnable filter), and refuses non-finite points rather than guessing.

mod lzf;
pub mod neighbours;
pub mod pcd;
pub mod pipeline;
pub mod ransac;
pub mod segment;
pub mod sor;
pub mod voxel;

use nalgebra::Point3;

pub use lzf::LzfError;
pub use pipeline::{
    CleanError, CleanParams, Cleaned, Cleaner, StageCounts, StageTimings, clean, clean_profiles,
};

/// A point cloud: the points, in acquisition order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointCloud {
    /// The points, millimetres.
    pub points: Vec<Point3<f32>>,
}

impl PointCloud {
    /// A cloud of these points.
    pub fn new(points: Vec<Point3<f32>>) -> Self {
        Self { points }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True when the cloud has no point.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Index of the first point with a non-finite coordinate, if any.
    pub fn first_non_finite(&self) -> Option<usize> {
        self.points
            .iter()
            .position(|p| !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()))
    }
}

/// Why a profile layout was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ProfilesError {
    /// The first profile does not start at point 0.
    #[error("the first profile must start at point 0, it starts at {0}")]
    FirstNotZero(usize),
    /// Starts go backwards or past the end of the cloud.
    #[error("profile {index} starts at {start}, outside {previous}..={len}")]
    OutOfOrder {
        /// Which profile.
        index: usize,
        /// Its start.
        start: usize,
        /// Start of the profile before it.
        previous: usize,
        /// Number of points in the cloud.
        len: usize,
    },
}

/// Where each profile starts in a cloud that arrived profile by profile.
///
/// Profile `i` is `points[starts[i]..starts[i + 1]]` (the last one runs to the end).
/// Empty profiles (a profile with no valid point) are allowed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Profiles {
    starts: Vec<usize>,
    len: usize,
}

impl Profiles {
    /// Profiles starting at `starts` in a cloud of `len` points.
    pub fn new(starts: Vec<usize>, len: usize) -> Result<Self, ProfilesError> {
        if let Some(&first) = starts.first()
            && first != 0
        {
            return Err(ProfilesError::FirstNotZero(first));
        }
        for (index, w) in starts.windows(2).enumerate() {
            if w[1] < w[0] || w[1] > len {
                return Err(ProfilesError::OutOfOrder {
                    index: index + 1,
                    start: w[1],
                    previous: w[0],
                    len,
                });
            }
        }
        Ok(Self { starts, len })
    }

    /// `count` profiles of `width` points each (a full-rate sensor with no invalid point).
    pub fn uniform(width: usize, count: usize) -> Self {
        Self {
            starts: (0..count).map(|i| i * width).collect(),
            len: width * count,
        }
    }

    /// Number of profiles.
    pub fn count(&self) -> usize {
        self.starts.len()
    }

    /// Number of points the layout covers.
    pub fn points(&self) -> usize {
        self.len
    }

    /// Start of every profile.
    pub fn starts(&self) -> &[usize] {
        &self.starts
    }

    /// Point range of profile `i`.
    pub fn range(&self, i: usize) -> std::ops::Range<usize> {
        let start = self.starts[i];
        let end = self.starts.get(i + 1).copied().unwrap_or(self.len);
        start..end
    }

    /// The layout of the points that `keep` selects, in order (profiles stay, shrunk).
    pub fn subset(&self, keep: &[bool]) -> Self {
        let mut starts = Vec::with_capacity(self.starts.len());
        let mut kept = 0;
        for i in 0..self.count() {
            starts.push(kept);
            kept += keep[self.range(i)].iter().filter(|&&k| k).count();
        }
        Self { starts, len: kept }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn profiles_are_validated() {
        assert!(Profiles::new(vec![0, 3, 3, 7], 7).is_ok());
        assert_eq!(
            Profiles::new(vec![1, 3], 7),
            Err(ProfilesError::FirstNotZero(1))
        );
        assert!(matches!(
            Profiles::new(vec![0, 4, 2], 7),
            Err(ProfilesError::OutOfOrder { index: 2, .. })
        ));
        assert!(matches!(
            Profiles::new(vec![0, 8], 7),
            Err(ProfilesError::OutOfOrder { index: 1, .. })
        ));
    }

    #[test]
    fn ranges_and_subsets_follow_the_starts() {
        let p = Profiles::new(vec![0, 2, 2, 5], 6).expect("valid");
        assert_eq!(p.range(0), 0..2);
        assert_eq!(p.range(1), 2..2);
        assert_eq!(p.range(3), 5..6);
        let s = p.subset(&[true, false, true, true, false, true]);
        assert_eq!(s.starts(), &[0, 1, 1, 3]);
        assert_eq!(s.points(), 4);
    }
}
