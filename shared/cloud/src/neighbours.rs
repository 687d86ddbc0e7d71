//! Mean distance of every point to its k nearest other points (the statistic of
//! statistical outlier removal): one exact engine with two ways in, and a kiddo k-d tree
//! as the reference. All give the same values, bit for bit.
//!
//! - [`mean_distances`]: any cloud, in any point order (the general path).
//! - [`mean_distances_profiles`]: a cloud that arrived profile by profile; the layout
//!   gives the typical neighbour distance and the strays more cheaply.
//! - [`mean_distances_threads`]: either of them on several threads, the same values.
//! - [`mean_distances_kdtree`]: kiddo's k-d tree, the oracle of the tests and benchmarks.
//!
//! The engine:
//! - The typical `k + 1`-th nearest squared distance `r²`: from the profile image (a
//!   sample of points and their neighbours in the profiles around them) or, for any
//!   cloud, from the density a point sees ([`typical_by_density`]). Only speed depends on
//!   it; everything after is exact for any cloud and any layout, including tracks that
//!   come back over themselves, a robot standing still and duplicates.
//! - [`Columns`]: every point counting-sorted into columns `r / 2` wide in rows `r` high,
//!   over the plane of the two axes the cloud spreads along (the third, across the
//!   surface, is the column axis: [`choose_roles`]), stored as separate x, y, z arrays,
//!   row after row, so that the neighbouring columns of a row are one contiguous run read
//!   four lanes at a time. Columns denser than a surface can be (a robot standing still, a
//!   wall) are sorted and searched along the column axis.
//! - The fast path, taken by almost every point: every point within squared distance `t`
//!   of the query (`t` from the previous query's k-th distance, a little widened) lies in
//!   the columns of the square of side `2 sqrt(t)` around it; those are scanned, the
//!   distances `<= t` kept, and when at least `k + 1` were kept (the point itself among
//!   them), their `k + 1` smallest are the cloud's. Otherwise `t` grows once, then the
//!   exact search.
//! - The exact search, for the rest (spatter, borders): a pyramid of bounding boxes over
//!   blocks of columns, walked nearest box first, skipping every box no nearer than the
//!   current k-th distance. Strays (points far from the points next to them along their
//!   profile, or along their row of columns: spatter, reflections) would stretch their
//!   block's box and every box above it, so the boxes leave them out and the search finds
//!   them in [`Strays`], a uniform 3-d grid of their own. A stray's own query goes
//!   straight to this search (its neighbours are far by definition).
//! - The `k + 1` smallest of the distances kept ([`mean_of_smallest`]): for small k, a
//!   lower threshold brings them down to 16 for [`sort16`], a branch-free sorting network;
//!   for any k, thresholds interpolated between two counts find the `k + 1`-th smallest
//!   ([`kth_smallest`]), and the roots below it are summed unsorted.
//! - Threads take bands of rows; each query's answer is exact whatever came before it, so
//!   the bands give the values one thread gives.
//!
//! Distances are computed by the same operations in the same order everywhere
//! ([`squared_distance`]). The mean sums the roots in `f64` in ascending order, as PCL
//! does; when every partial sum is exact in `f64` ([`order_free`]: the roots span few
//! enough binary orders of magnitude) the order cannot change the sum, and the roots are
//! summed unsorted; otherwise they are sorted first.

use std::collections::BinaryHeap;
use std::num::NonZeroUsize;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::Point3;
use wide::f32x4;

use crate::Profiles;

/// Squared Euclidean distance, in `f32`, summed x, y, z (the one every path uses).
#[inline]
pub fn squared_distance(a: &Point3<f32>, b: &Point3<f32>) -> f32 {
    let (dx, dy, dz) = (a.x - b.x, a.y - b.y, a.z - b.z);
    dx * dx + dy * dy + dz * dz
}

/// [`squared_distance`] on coordinate triples, same operations in the same order.
#[inline]
fn d2(q: &[f32; 3], x: f32, y: f32, z: f32) -> f32 {
    let (dx, dy, dz) = (q[0] - x, q[1] - y, q[2] - z);
    dx * dx + dy * dy + dz * dz
}

/// The mean distance to the `k` nearest other points from `d2`, the ascending squared
/// distances to the `k + 1` nearest points, the point itself (at 0) first: square roots
/// in `f32`, summed in `f64` in ascending order, as PCL does.
pub fn mean_of_others(d2: &[f32], k: usize) -> f32 {
    let s: f64 = d2
        .iter()
        .skip(1)
        .take(k)
        .map(|&d| f64::from(d.sqrt()))
        .sum();
    (s / k as f64) as f32
}

/// Binary exponent field of a non-negative `f32`, subnormals counted as 1 (they share the
/// quantum of the smallest normals).
#[inline]
fn exponent(x: f32) -> i32 {
    (((x.to_bits() >> 23) & 0xff) as i32).max(1)
}

/// True when the `f64` sum of `n` roots of squared distances, the smallest non-zero one
/// `lo` and the largest `hi`, is the same in every order. Every such root is a whole
/// multiple of the quantum of the smallest one (2^(e - 150) for an exponent field e), so
/// every partial sum, in any order, is too; while `n · hi` stays below 2^53 quanta, every
/// partial sum is exact in `f64`, and all orders give the exact sum.
fn order_free(lo: f32, hi: f32, n: usize) -> bool {
    let bits = (usize::BITS - (n.max(1) - 1).leading_zeros()) as i32;
    // Roots are monotone: the extreme roots are the roots of the extremes.
    exponent(hi.sqrt()) - exponent(lo.sqrt()) <= 29 - bits
}

/// Compare-exchange: the smaller value to `a[i]`, the larger to `a[j]`. Written so that
/// it compiles to one `min` and one `max` instruction, no branch.
#[inline(always)]
fn exchange(a: &mut [f32; 16], i: usize, j: usize) {
    let (x, y) = (a[i], a[j]);
    a[i] = if y < x { y } else { x };
    a[j] = if x > y { x } else { y };
}

macro_rules! network {
    ($a:ident: $(($i:literal, $j:literal)),* $(,)?) => { $( exchange($a, $i, $j); )* };
}

/// Sorts 16 values: Batcher's odd-even merge sort network, 63 compare-exchanges in 10
/// layers, unrolled. No branch at all: which values a query keeps is data, and branches on
/// data mispredict (measured: the network beats selecting with loops).
fn sort16(a: &mut [f32; 16]) {
    network!(a:
        (0, 1), (2, 3), (4, 5), (6, 7), (8, 9), (10, 11), (12, 13), (14, 15),
        (0, 2), (1, 3), (4, 6), (5, 7), (8, 10), (9, 11), (12, 14), (13, 15),
        (1, 2), (5, 6), (9, 10), (13, 14),
        (0, 4), (1, 5), (2, 6), (3, 7), (8, 12), (9, 13), (10, 14), (11, 15),
        (2, 4), (3, 5), (10, 12), (11, 13),
        (1, 2), (3, 4), (5, 6), (9, 10), (11, 12), (13, 14),
        (0, 8), (1, 9), (2, 10), (3, 11), (4, 12), (5, 13), (6, 14), (7, 15),
        (4, 8), (5, 9), (6, 10), (7, 11),
        (2, 4), (3, 5), (6, 8), (7, 9), (10, 12), (11, 13),
        (1, 2), (3, 4), (5, 6), (7, 8), (9, 10), (11, 12), (13, 14),
    );
}

/// Threshold rounds that look for a threshold with exactly `k + 1` values below it.
const ROUNDS: usize = 6;

/// [`mean_of_others`] of the `k + 1` smallest of `v` (unsorted, the point's own 0 among
/// them, every value `<= t`), and the `k + 1`-th smallest. `v` is reordered; `spare` is
/// scratch space.
fn mean_of_smallest(v: &mut [f32], k: usize, t: f32, spare: &mut Vec<f32>) -> (f32, f32) {
    let kk = k + 1;
    let mut c = v.len();
    if kk + 3 <= 16 {
        // Few enough for the network: those within a lower threshold, aimed (squared
        // distances over a surface are about uniform below t) at kk + 3, a few rounds.
        let (mut below, mut above) = (0.0f32, t);
        for _ in 0..3 {
            if c <= 16 {
                break;
            }
            let mut t2 = above * (kk + 3) as f32 / c as f32;
            if t2 <= below {
                t2 = 0.5 * (below + above);
            }
            let m = v[..c].iter().map(|&x| usize::from(x <= t2)).sum::<usize>();
            if m < kk {
                below = t2;
                continue;
            }
            let mut w = 0;
            for r in 0..c {
                let x = v[r];
                v[w] = x;
                w += usize::from(x <= t2);
            }
            (c, above) = (m, t2);
        }
    }
    let v = &v[..c];
    if c <= 16 {
        // The slots past the values sort last.
        let mut a: [f32; 16] = std::array::from_fn(|i| v.get(i).copied().unwrap_or(f32::INFINITY));
        sort16(&mut a);
        // [`mean_of_others`], with all the roots taken first over the fixed-size array (a
        // loop the compiler vectorises; the same correctly rounded roots), then summed as
        // there, in ascending order.
        let roots: [f32; 16] = std::array::from_fn(|i| a[i].sqrt());
        let sum: f64 = roots[1..kk].iter().map(|&r| f64::from(r)).sum();
        return ((sum / k as f64) as f32, a[kk - 1]);
    }
    let kth = kth_smallest(v, kk, t, spare);
    if kth == 0.0 {
        return (0.0, 0.0);
    }
    // The values below the kk-th and as many copies of the kk-th as make kk; the
    // smallest non-zero value of all (a lower bound for [`order_free`]).
    let (mut sums, mut less) = ([0.0f64; 4], 0usize);
    let (kv, zero, inf) = (f32x4::splat(kth), f32x4::ZERO, f32x4::splat(f32::INFINITY));
    let mut low = inf;
    let mut add = |b: &[f32; 4]| {
        let x = f32x4::new(*b);
        let under = x.simd_lt(kv);
        // Four sums, lane by lane: any order gives the same sum when it is used.
        for (acc, r) in sums.iter_mut().zip(under.select(x.sqrt(), zero).to_array()) {
            *acc += f64::from(r);
        }
        less += under.to_bitmask().count_ones() as usize;
        low = low.fast_min(x.simd_gt(zero).select(x, inf));
    };
    let (blocks, rest) = v.as_chunks::<4>();
    for b in blocks {
        add(b);
    }
    if !rest.is_empty() {
        let mut b = [f32::INFINITY; 4];
        b[..rest.len()].copy_from_slice(rest);
        add(&b);
    }
    let low = low
        .to_array()
        .into_iter()
        .fold(kth, |a, x| if x < a { x } else { a });
    if order_free(low, kth, kk) {
        // Every partial sum is exact: the same as the ascending sum.
        let sum =
            (sums[0] + sums[1]) + (sums[2] + sums[3]) + (kk - less) as f64 * f64::from(kth.sqrt());
        return ((sum / k as f64) as f32, kth);
    }
    spare.clear();
    spare.extend(v.iter().copied().filter(|&x| x <= kth));
    spare.sort_unstable_by(f32::total_cmp);
    (mean_of_others(&spare[..kk], k), kth)
}

/// The `kk`-th smallest of `v` (every value `<= t`, at least `kk` of them): thresholds
/// interpolated between a count below `kk` and one at or above it, until one has exactly
/// `kk` values below it, or few enough are left between them to select from.
fn kth_smallest(v: &[f32], kk: usize, t: f32, spare: &mut Vec<f32>) -> f32 {
    let (blocks, rest) = v.as_chunks::<4>();
    let count = |x: f32| {
        let xv = f32x4::splat(x);
        let c: u32 = blocks
            .iter()
            .map(|b| f32x4::new(*b).simd_le(xv).to_bitmask().count_ones())
            .sum();
        c as usize + rest.iter().filter(|&&y| y <= x).count()
    };
    // The largest value <= x.
    let largest = |x: f32| {
        let (xv, mut m) = (f32x4::splat(x), f32x4::ZERO);
        for b in blocks {
            let y = f32x4::new(*b);
            m = m.fast_max(y.simd_le(xv).select(y, f32x4::ZERO));
        }
        let m = m
            .to_array()
            .into_iter()
            .chain(rest.iter().copied().filter(|&y| y <= x));
        m.fold(0.0f32, |a, y| if y > a { y } else { a })
    };
    // Nothing is below `lo` at first (the values are >= 0); everything is <= t.
    let (mut lo, mut m_lo) = (-f32::MIN_POSITIVE, 0usize);
    let (mut hi, mut m_hi) = (t, v.len());
    for _ in 0..ROUNDS {
        if m_hi - m_lo <= 4 {
            break;
        }
        // Values about uniform between the two (squared distances over a surface).
        let f = (kk - m_lo) as f32 / (m_hi - m_lo + 1) as f32;
        let mut x = lo + (hi - lo) * f;
        if !(x > lo && x < hi) {
            x = 0.5 * (lo + hi);
            if !(x > lo && x < hi) {
                break;
            }
        }
        let m = count(x);
        if m == kk {
            return largest(x);
        }
        if m < kk {
            (lo, m_lo) = (x, m);
        } else {
            (hi, m_hi) = (x, m);
        }
    }
    // The few values between the two thresholds, compacted without a branch.
    spare.clear();
    spare.resize(v.len(), 0.0);
    let mut w = 0;
    for &y in v {
        spare[w] = y;
        w += usize::from((y > lo) & (y <= hi));
    }
    let few = &mut spare[..w];
    let at = kk - m_lo - 1;
    if few.len() <= 4 {
        let mut a = [f32::INFINITY; 4];
        a[..few.len()].copy_from_slice(few);
        for (i, j) in [(0, 1), (2, 3), (0, 2), (1, 3), (1, 2)] {
            let (x, y) = (a[i], a[j]);
            a[i] = if y < x { y } else { x };
            a[j] = if x > y { x } else { y };
        }
        return a[at];
    }
    *few.select_nth_unstable_by(at, f32::total_cmp).1
}

/// The mean distance of every point to its `k` nearest other points, with a kiddo k-d
/// tree: the reference the engine is tested and measured against (about ten times
/// slower). Points must be finite; `k` must be below the number of points (all zeros
/// otherwise).
pub fn mean_distances_kdtree(points: &[Point3<f32>], k: usize) -> Vec<f32> {
    kdtree_threads(points, k, NonZeroUsize::MIN)
}

/// [`mean_distances_kdtree`] on up to `threads` threads (the fallback of the engine for
/// clouds no uniform grid suits).
fn kdtree_threads(points: &[Point3<f32>], k: usize, threads: NonZeroUsize) -> Vec<f32> {
    let mut mean = vec![0.0f32; points.len()];
    if k >= points.len() {
        return mean;
    }
    let Some(kk) = NonZeroUsize::new(k + 1) else {
        return mean;
    };
    let coords: Vec<[f32; 3]> = points.iter().map(|p| [p.x, p.y, p.z]).collect();
    // kiddo refuses only inputs whose size does not fit its u32 item type.
    let Ok(tree) = ImmutableKdTree::<f32, 3>::new_from_slice(&coords) else {
        return mean;
    };
    let query = |from: usize, out: &mut [f32]| {
        let mut d2 = Vec::with_capacity(kk.get());
        for (i, m) in (from..).zip(out.iter_mut()) {
            let found = tree
                .query(&coords[i])
                .nearest_n::<SquaredEuclidean<f32>>(kk)
                .execute();
            d2.clear();
            // Recomputed here so that every path rounds identically.
            d2.extend(
                found
                    .iter()
                    .map(|r| squared_distance(&points[i], &points[r.item as usize])),
            );
            d2.sort_by(f32::total_cmp);
            *m = mean_of_others(&d2, k);
        }
    };
    let chunk = points.len().div_ceil(threads.get());
    if chunk == points.len() {
        query(0, &mut mean);
        return mean;
    }
    std::thread::scope(|s| {
        for (c, out) in mean.chunks_mut(chunk).enumerate() {
            let query = &query;
            s.spawn(move || query(c * chunk, out));
        }
    });
    mean
}

/// The mean distance of every point to its `k` nearest other points, for any cloud in
/// any order. `k` must be below the number of points, and the points at most
/// [`MAX_POINTS`] (all zeros otherwise); a cloud with a non-finite point gives NaN
/// throughout (the filter refuses both before).
pub fn mean_distances(points: &[Point3<f32>], k: usize) -> Vec<f32> {
    mean_distances_threads(points, None, k, NonZeroUsize::MIN)
}

/// [`mean_distances`] for a cloud organised by `profiles` (which must cover exactly the
/// points, else the general path is taken): the same values, bit for bit, the typical
/// distance and the strays found from the layout (about as fast: the general path
/// finds them about as well from the points alone).
pub fn mean_distances_profiles(points: &[Point3<f32>], profiles: &Profiles, k: usize) -> Vec<f32> {
    mean_distances_threads(points, Some(profiles), k, NonZeroUsize::MIN)
}

/// [`mean_distances`], or [`mean_distances_profiles`] when `profiles` is given, on up to
/// `threads` threads: the same values whatever the number.
pub fn mean_distances_threads(
    points: &[Point3<f32>],
    profiles: Option<&Profiles>,
    k: usize,
    threads: NonZeroUsize,
) -> Vec<f32> {
    mean_distances_bounded(points, profiles, k, threads, u64::MAX)
        .unwrap_or_else(|_| vec![f32::NAN; points.len()])
}

/// Distances the search of a scan may compute per point and per neighbour asked for
/// (`k + 1`), on average, before the outlier filter gives up ([`mean_distances_bounded`]).
/// On the benchmark scans (a 2.56 M-point block with spatter, a thin wall, two bead tracks
/// with the robot standing still; profile order and shuffled) at k = 10, 30 and 50, every
/// search finished within 5 per neighbour: 48 leaves them about ten times as much, and
/// gives up on 50 MB of random floats (1.3 M points within reach) in seconds.
pub const WORK_PER_NEIGHBOUR: u64 = 48;

/// Distances computed before a budget is judged at all, so that no small cloud is refused.
const WORK_FLOOR: u64 = 1 << 24;

/// Why the bounded search refused a cloud: no surface scan costs this much.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum NotAScan {
    /// The search computed more distances than its budget.
    #[error(
        "the neighbour search gave up after {work} distance computations over {points} \
         points (a scan needs a few hundred per point): these points are no surface scan \
         (random data, or coordinates spread over far more orders of magnitude than a sensor \
         measures)"
    )]
    Work {
        /// Distances computed when it gave up.
        work: u64,
        /// Points searched.
        points: usize,
    },
    /// Many points lie, apart from one another, within `2^-24` of the cloud's extent of
    /// its median point.
    #[error(
        "{share:.1} % of the points lie within {radius:.1e} mm of its median point, 2^-24 of the \
         cloud's extent of {extent:.1e} mm, and not on it: in f32 every farther point is \
         equally far from all of them, so no search can rank their neighbours (random bytes \
         read as floats do this; no sensor measures like that)"
    )]
    BelowResolution {
        /// Share of the points so close, %.
        share: f64,
        /// The radius, mm.
        radius: f64,
        /// The bulk's extent, mm.
        extent: f64,
    },
    /// A cloud no grid suits (clusters far apart) holds a crowd: more points than a query
    /// may scan in one cube of side `2^-23` of its extent, wherever that cube is.
    #[error(
        "{points} points lie in one cube of side {side:.1e} mm, 2^-23 of the cloud's extent: \
         in f32 every farther point is equally far from all of them, so no search can rank \
         their neighbours (no sensor measures like that)"
    )]
    Crowd {
        /// Points in the fullest cube.
        points: usize,
        /// The cube's side, mm.
        side: f64,
    },
}

/// Share of the points that may lie near the origin below the cloud's resolution before
/// [`mean_distances_bounded`] refuses it.
const MAX_BELOW_RESOLUTION: f64 = 0.01;

/// The cloud's extent without its few farthest points: the largest spread, over the three
/// axes, between the quantiles [`TAILS`]`[0]` from each end.
fn bulk_extent(points: &[Point3<f32>]) -> f64 {
    (0..3)
        .map(|a| {
            let (lo, hi) = axis_range(points.len(), TAILS[0], |i| f64::from(points[i][a]));
            hi - lo
        })
        .fold(0.0f64, f64::max)
}

/// Refuses a cloud whose points crowd one place (its median point) below the resolution of `f32` at the
/// cloud's extent (see [`NotAScan::BelowResolution`]): every query from farther out sees
/// them all at one distance and scans them all, a k-d tree's as much as the grid's.
/// Points exactly at the median are left alone (duplicates: the duplicate cut's work).
fn check_resolution(points: &[Point3<f32>]) -> Result<(), NotAScan> {
    let n = points.len();
    if n < MIN_FALLBACK {
        return Ok(());
    }
    let extent = bulk_extent(points);
    let radius = extent * f64::from(f32::EPSILON) * 0.5;
    let r2 = radius * radius;
    // The crowd gathers where floats are dense, about 0 on each axis; the median of each
    // axis finds it wherever the cloud was moved.
    let centre: [f64; 3] = std::array::from_fn(|a| {
        let mut s: Vec<f64> = sample(n, 4096).map(|i| f64::from(points[i][a])).collect();
        s.sort_unstable_by(f64::total_cmp);
        s[s.len() / 2]
    });
    let close = points
        .iter()
        .filter(|p| {
            let d2: f64 = (0..3).map(|a| (f64::from(p[a]) - centre[a]).powi(2)).sum();
            d2 > 0.0 && d2 < r2
        })
        .count();
    let share = close as f64 / n as f64;
    if share > MAX_BELOW_RESOLUTION {
        return Err(NotAScan::BelowResolution {
            share: 100.0 * share,
            radius,
            extent,
        });
    }
    Ok(())
}

/// Refuses, before the k-d tree takes a cloud no grid suits, one with a crowd anywhere
/// ([`NotAScan::Crowd`]): over `max(MIN_FALLBACK, 64 kk)` points in one cube of side
/// `2^-23` of the cloud's extent, the spacing of `f32` at that extent. A query from the far
/// side of the cloud whose neighbours reach the crowd sees it at one distance and scans it
/// whole, and the k-d tree has no work budget; with the crowds refused, a query scans at
/// most that many tied points. Piles of identical points are cut to `kk` copies before
/// this, so a cube over the limit holds distinct points closer together than any sensor
/// resolves at that extent.
fn check_crowds(points: &[Point3<f32>], kk: usize) -> Result<(), NotAScan> {
    let n = points.len();
    let limit = MIN_FALLBACK.max(64 * kk);
    if n <= limit {
        return Ok(());
    }
    let extent = bulk_extent(points);
    let side = extent * f64::from(f32::EPSILON);
    if side.is_nan() || side <= 0.0 {
        return Ok(());
    }
    // Saturating casts: a coordinate beyond i64's cubes shares the last one (no sensor).
    let cube = |p: &Point3<f32>| -> [i64; 3] {
        std::array::from_fn(|a| (f64::from(p[a]) / side).floor() as i64)
    };
    let mut counts: rustc_hash::FxHashMap<[i64; 3], u32> = rustc_hash::FxHashMap::default();
    let mut fullest = 0;
    for p in points {
        let c = counts.entry(cube(p)).or_insert(0);
        *c += 1;
        fullest = fullest.max(*c as usize);
    }
    if fullest > limit {
        return Err(NotAScan::Crowd {
            points: fullest,
            side,
        });
    }
    Ok(())
}

/// [`mean_distances_threads`] that gives up ([`NotAScan`]) once its search has computed
/// more than `per_point` distances per point on average (plus a floor): the same values
/// when it finishes, and an error in bounded time on a cloud no exact search can do
/// quickly. Such a cloud puts most of its points where, in `f32`, they are all equally far
/// from a query (random bytes read as floats: magnitudes from 1e-23 to 1e15 mm), so that
/// every search, a k-d tree's as well, scans them all.
pub fn mean_distances_bounded(
    points: &[Point3<f32>],
    profiles: Option<&Profiles>,
    k: usize,
    threads: NonZeroUsize,
    per_point: u64,
) -> Result<Vec<f32>, NotAScan> {
    let n = points.len();
    let kk = k + 1;
    if k >= n || n > MAX_POINTS {
        return Ok(vec![0.0; n]);
    }
    if points
        .iter()
        .any(|p| !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()))
    {
        return Ok(vec![f32::NAN; n]);
    }
    if points.iter().any(|p| !within_reach(p)) {
        // Points beyond REACH_MM: +inf, and no neighbour of anything; the rest searched
        // among themselves.
        // u32 indices (MAX_POINTS fits): half the memory of usize ones.
        let near: Vec<u32> = (0..n as u32)
            .filter(|&i| within_reach(&points[i as usize]))
            .collect();
        let mut mean = vec![f32::INFINITY; n];
        if near.len() > k {
            let kept: Vec<Point3<f32>> = near.iter().map(|&i| points[i as usize]).collect();
            let inner = mean_distances_bounded(&kept, None, k, threads, per_point)?;
            for (&i, m) in near.iter().zip(inner) {
                mean[i as usize] = m;
            }
        }
        return Ok(mean);
    }
    if points
        .iter()
        .any(|p| [p.x, p.y, p.z].iter().any(|c| is_tiny(*c)))
    {
        // Coordinates within TINY_MM of 0 are 0 for the search (see TINY_MM).
        let snap = |c: f32| if is_tiny(c) { 0.0 } else { c };
        let snapped: Vec<Point3<f32>> = points
            .iter()
            .map(|p| Point3::new(snap(p.x), snap(p.y), snap(p.z)))
            .collect();
        return mean_distances_bounded(&snapped, profiles, k, threads, per_point);
    }
    if per_point < u64::MAX {
        check_resolution(points)?;
    }
    let profiles = profiles.filter(|p| p.points() == n);
    let (roles, density) = choose_roles(points, kk);
    let (typical, stray) = match profiles.and_then(|p| typical_kth(points, p, kk).map(|t| (p, t))) {
        Some((p, t)) => (t, StrayRule::Given(strays(points, p, t))),
        None => (density, StrayRule::Neighbours),
    };
    // A pile of identical points lands in one column; every query in it would scan the
    // whole pile. Only when a column is that heavy is the cloud hashed for piles (a pass
    // the usual scan does not pay), and the piles cut to kk copies.
    let cut = |index_heaviest: Option<usize>| {
        index_heaviest
            .is_none_or(|h| h > PILE_CHECK)
            .then(|| Duplicates::beyond(points, kk))
            .flatten()
            .map(|d| {
                let inner = mean_distances_bounded(&d.kept, None, k, threads, per_point)?;
                Ok(d.of
                    .iter()
                    .map(|&j| inner[j as usize])
                    .collect::<Vec<f32>>())
            })
    };
    let Some(index) = Index::build(points, typical, roles, stray) else {
        return cut(None).unwrap_or_else(|| {
            if per_point < u64::MAX {
                check_crowds(points, kk)?;
            }
            Ok(kdtree_threads(points, k, threads))
        });
    };
    if let Some(mean) = cut(Some(index.heaviest)) {
        return mean;
    }
    let overrun = |work| NotAScan::Work { work, points: n };
    let budget = |points: usize| {
        per_point
            .saturating_mul(points as u64)
            .saturating_add(WORK_FLOOR)
    };
    let mut sorted = vec![0.0f32; index.cols.pts.len()];
    let bands = index.cols.bands(threads.get());
    if bands.len() == 1 {
        index
            .query(bands[0].clone(), k, typical, &mut sorted, budget(n))
            .map_err(overrun)?;
    } else {
        // Each band of rows is one contiguous range of the sorted points.
        std::thread::scope(|s| {
            let mut rest = sorted.as_mut_slice();
            let mut offset = 0;
            let mut handles = Vec::new();
            for rows in &bands {
                let end = index.cols.row_start(rows.end);
                let (mine, tail) = rest.split_at_mut(end - offset);
                (rest, offset) = (tail, end);
                let (index, rows) = (&index, rows.clone());
                let allowed = budget(mine.len());
                handles.push(s.spawn(move || index.query(rows, k, typical, mine, allowed)));
            }
            let mut work = Ok(());
            for h in handles {
                // A panic in a band is a bug; carry it on rather than return garbage.
                match h.join() {
                    Ok(done) => work = work.and(done),
                    Err(e) => std::panic::resume_unwind(e),
                }
            }
            work
        })
        .map_err(overrun)?;
    }
    let mut mean = vec![0.0f32; n];
    let pts = &index.cols.pts;
    for key in index.cols.keys() {
        for j in index.cols.start[key] as usize..index.cols.start[key + 2] as usize {
            mean[pts.orig[j] as usize] = sorted[j];
        }
    }
    Ok(mean)
}

/// Coordinates beyond this (mm: a million km) are no measurement: such a point's mean
/// distance is +inf, and it is no neighbour of any other point (the statistical filter
/// removes it). Within it, no squared distance overflows `f32`; beyond, distances are
/// infinite, no search can tell nearer from farther, and every query would scan the cloud
/// (a file of random bytes read as floats: hours).
pub const REACH_MM: f32 = 1.0e15;

fn within_reach(p: &Point3<f32>) -> bool {
    p.x.abs() <= REACH_MM && p.y.abs() <= REACH_MM && p.z.abs() <= REACH_MM
}

/// Coordinates closer to 0 than this (mm) are 0 to the neighbour search. Between such
/// points every squared difference underflows `f32` to exactly 0, so the points near the
/// origin are all at distance 0 of each other without being identical: a pile the
/// duplicate cut cannot see, each query scanning it (random bytes read as floats put a
/// few per cent of the points there). Measured coordinates never come this close to 0
/// unless they are 0; distances from points farther out change only if those lie within
/// about 1e-21 mm of 0 too.
const TINY_MM: f32 = 1.0e-23;

fn is_tiny(c: f32) -> bool {
    c != 0.0 && c.abs() < TINY_MM
}

/// A cloud with piles of more than `kk` identical points (a robot standing still under a
/// sensor whose coordinates are quantised; a file of one point repeated), cut to `kk`
/// copies per pile. No point's `k` nearest distances change: a point of a pile still has
/// `k` others at 0, and any other point can take at most `k` of a pile's copies, all at one
/// distance. Without the cut, every query in a pile scans the whole pile (all within any
/// threshold): quadratic.
struct Duplicates {
    /// The points kept, in input order.
    kept: Vec<Point3<f32>>,
    /// For each input point, the kept point with its coordinates.
    of: Vec<u32>,
}

impl Duplicates {
    /// `None` (after one hashing pass) when no pile exceeds `kk` copies.
    fn beyond(points: &[Point3<f32>], kk: usize) -> Option<Self> {
        // Bits, so that equal means identical (0.0 and -0.0 are two piles; either is cut
        // to kk, which is all the argument above needs).
        let key = |p: &Point3<f32>| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()];
        let mut piles: rustc_hash::FxHashMap<[u32; 3], u32> = rustc_hash::FxHashMap::default();
        piles.reserve(points.len());
        let mut over = false;
        for p in points {
            let c = piles.entry(key(p)).or_insert(0);
            *c += 1;
            over |= *c as usize > kk;
        }
        if !over {
            return None;
        }
        // Freed before the second map is built: the two at once doubled the peak memory
        // of a hostile cloud's search.
        drop(piles);
        // Pile -> (copies kept so far, the first copy's index in `kept`).
        let mut seen: rustc_hash::FxHashMap<[u32; 3], (u32, u32)> =
            rustc_hash::FxHashMap::default();
        let (mut kept, mut of) = (Vec::new(), Vec::with_capacity(points.len()));
        for p in points {
            let e = seen.entry(key(p)).or_insert((0, kept.len() as u32));
            if (e.0 as usize) < kk {
                of.push(kept.len() as u32);
                kept.push(*p);
                e.0 += 1;
            } else {
                of.push(e.1);
            }
        }
        Some(Self { kept, of })
    }
}

/// Points the engine indexes at most (u32 indices, with room for the padding).
pub const MAX_POINTS: usize = (u32::MAX / 2) as usize;

/// Column width along a row, and row height, in units of the typical k-th neighbour
/// distance (measured: narrower columns waste less of the rows' runs, at no cost; lower
/// rows waste less too, but make more runs per query).
const CELL_U: f64 = 0.5;
const CELL_V: f64 = 1.0;
/// Columns per block side; a block is a leaf of the pyramid.
const BLOCK: usize = 4;
/// A column with more core points than this has them sorted and searched along the
/// column axis.
const HEAVY: usize = 24;
/// A column with more points than this may hold a pile of identical points: the cloud is
/// then checked for piles ([`Duplicates`]). A pile of fewer costs at most this many
/// distances per query in it.
const PILE_CHECK: usize = 16 * HEAVY;
/// A run of neighbouring columns up to this long is scanned whole.
const RUN: usize = 96;
/// First threshold of a query: the previous query's k-th squared distance times
/// `1 + WIDEN / sqrt(k + 1)` (the k-th distance varies less from point to point as k
/// grows; measured).
const WIDEN: f32 = 0.7;
/// A fast-path threshold beyond this many typical k-th squared distances is left to the
/// exact search (the disc would hold too many points).
const MAX_T: f32 = 16.0;
/// Rows the fast path scans at most.
const FAST_ROWS: usize = 16;
/// Lanes the fast path scans at most (a power of two: its buffer is indexed by a mask).
const FAST: usize = 1024;
/// Lanes of the distance loop; coordinate arrays carry `LANES - 1` padding values after
/// each row so that every run can be read in whole blocks.
const LANES: usize = 4;

/// Radius whose disc holds every point at computed squared distance `<= t`: the
/// relative term covers the rounding of the `f32` distance, the absolute one its
/// underflow.
#[inline]
fn reach(t: f32) -> f64 {
    f64::from(t).sqrt() * (1.0 + 1e-6) + 1e-18
}

/// One axis of a uniform grid, in `f64` so that cell lookups are monotone and exact
/// enough; coordinates outside the grid fall into its border cells.
#[derive(Clone, Copy, Debug)]
struct Axis {
    origin: f64,
    cell: f64,
    inv: f64,
    n: usize,
    last: f64,
}

impl Axis {
    /// `n` stays below 2^31 (the grids are capped far below that).
    fn new(lo: f64, hi: f64, cell: f64) -> Self {
        let n = ((hi - lo) / cell) as usize + 1;
        Self {
            origin: lo,
            cell,
            inv: 1.0 / cell,
            n,
            last: (n - 1) as f64,
        }
    }

    #[inline]
    fn of(&self, v: f64) -> usize {
        // Selects rather than f64::max/min, and i32 rather than usize: no NaN or range
        // fix-ups in the code (a NaN lands on 0). Monotone in `v`.
        let c = (v - self.origin) * self.inv;
        let c = if c > 0.0 { c } else { 0.0 };
        let c = if c < self.last { c } else { self.last };
        c as i32 as usize
    }

    /// Rounding slack of face positions near `v`.
    #[inline]
    fn slack(&self, v: f64) -> f64 {
        1e-9 * (1.0 + v.abs() + self.origin.abs())
    }

    /// Distance from `v` to the faces of cells `lo..=hi` (infinite past the border
    /// cells, which reach to infinity), shrunk a little for rounding.
    fn inside(&self, v: f64, lo: isize, hi: isize) -> f64 {
        let below = if lo <= 0 {
            f64::INFINITY
        } else {
            v - (self.origin + lo as f64 * self.cell)
        };
        let above = if hi >= self.n as isize - 1 {
            f64::INFINITY
        } else {
            self.origin + (hi + 1) as f64 * self.cell - v
        };
        below.min(above) - self.slack(v)
    }
}

/// About `m` of the indices `0..n` (all when fewer), spread without a period a point
/// order could share (a fixed stride would see only one of two interleaved clusters).
fn sample(n: usize, m: usize) -> impl Iterator<Item = usize> {
    let all = n <= m;
    let take = if all { n } else { m };
    (0..take).map(move |j| {
        if all {
            j
        } else {
            // Fibonacci hashing: the golden ratio's multiples modulo n.
            ((j as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) % n as u64) as usize
        }
    })
}

/// Share of the strays at each end of an axis that may lie beyond the range of their grid
/// (strays are outliers by nature: some of them far away are common).
const STRAY_TAIL: f64 = 0.05;

/// The range of a grid along one axis over `n` values: their extremes, pulled in to the
/// `tail` quantiles (of a sample) widened by half their distance when a few values lie
/// farther (far outliers would spread the cells thin over empty space). The values
/// outside fall into the border cells, which every search treats as reaching to
/// infinity: only speed depends on this.
fn axis_range(n: usize, tail: f64, value: impl Fn(usize) -> f64) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for i in 0..n {
        let v = value(i);
        lo = if v < lo { v } else { lo };
        hi = if v > hi { v } else { hi };
    }
    if n < 1024 {
        return (lo, hi);
    }
    let mut sample: Vec<f64> = sample(n, 4096).map(&value).collect();
    sample.sort_unstable_by(f64::total_cmp);
    let tail = (sample.len() as f64 * tail) as usize;
    let (a, b) = (sample[tail], sample[sample.len() - 1 - tail]);
    let w = 0.5 * (b - a);
    (lo.max(a - w), hi.min(b + w))
}

/// [`axis_range`] of every axis of `points`.
fn grid_extent(points: &[[f32; 3]], tail: f64) -> ([f64; 3], [f64; 3]) {
    let (mut lo, mut hi) = ([0.0; 3], [0.0; 3]);
    for a in 0..3 {
        (lo[a], hi[a]) = axis_range(points.len(), tail, |i| f64::from(points[i][a]));
    }
    (lo, hi)
}

/// Points as separate coordinate arrays (what the distance loop reads), with `LANES - 1`
/// padding values at +inf at the end (and after each row of [`Columns`]).
struct Soa {
    xs: Vec<f32>,
    ys: Vec<f32>,
    zs: Vec<f32>,
    /// Index of each point in the input cloud.
    orig: Vec<u32>,
}

impl Soa {
    /// Counting sort of points `0..n` (coordinates and input index from `point`) into
    /// `cells` by `cell_of`, with `LANES - 1` padding slots (at +inf) in each of the cells
    /// `padded`; returns the points and where each cell starts (`cells + 1` entries).
    /// Within a cell, the points keep their order.
    fn sort(
        n: usize,
        cells: usize,
        point: impl Fn(usize) -> ([f32; 3], u32),
        cell_of: impl Fn(usize) -> usize,
        padded: impl Iterator<Item = usize>,
    ) -> (Self, Vec<u32>) {
        let mut start = vec![0u32; cells + 1];
        for i in 0..n {
            start[cell_of(i) + 1] += 1;
        }
        for c in padded {
            start[c + 1] += LANES as u32 - 1;
        }
        for c in 1..start.len() {
            start[c] += start[c - 1];
        }
        let mut fill = start.clone();
        let m = start[cells] as usize + LANES - 1;
        let pad = f32::INFINITY;
        let (mut xs, mut ys, mut zs) = (vec![pad; m], vec![pad; m], vec![pad; m]);
        let mut orig = vec![0u32; m];
        for i in 0..n {
            let k = cell_of(i);
            let at = fill[k] as usize;
            fill[k] += 1;
            let (p, o) = point(i);
            (xs[at], ys[at], zs[at], orig[at]) = (p[0], p[1], p[2], o);
        }
        (Self { xs, ys, zs, orig }, start)
    }

    fn len(&self) -> usize {
        self.orig.len()
    }

    #[inline]
    fn at(&self, j: usize) -> [f32; 3] {
        [self.xs[j], self.ys[j], self.zs[j]]
    }

    #[inline]
    fn set(&mut self, j: usize, (p, o): ([f32; 3], u32)) {
        (self.xs[j], self.ys[j], self.zs[j], self.orig[j]) = (p[0], p[1], p[2], o);
    }

    /// The coordinate array of axis `a`.
    #[inline]
    fn axis(&self, a: usize) -> &[f32] {
        match a {
            0 => &self.xs,
            1 => &self.ys,
            _ => &self.zs,
        }
    }

    /// Points `from..to` as coordinate slices.
    #[inline]
    fn slices(&self, from: usize, to: usize) -> (&[f32], &[f32], &[f32]) {
        (&self.xs[from..to], &self.ys[from..to], &self.zs[from..to])
    }

    /// Sorts points `from..to` by axis `a`.
    fn sort_along(&mut self, a: usize, from: usize, to: usize) {
        let mut v: Vec<([f32; 3], u32)> = (from..to).map(|j| (self.at(j), self.orig[j])).collect();
        v.sort_unstable_by(|x, y| x.0[a].total_cmp(&y.0[a]));
        for (j, p) in (from..to).zip(v) {
            self.set(j, p);
        }
    }
}

/// The `kk` smallest squared distances seen so far (the exact search): a max-heap of
/// their bit patterns (non-negative floats order as their bits do), sorted at the end.
struct Best {
    heap: BinaryHeap<u32>,
    kk: usize,
    /// The answer of the last search, ascending.
    d: Vec<f32>,
    /// Distances computed so far by this thread (exact search and scans): the measure of
    /// the work budget.
    work: u64,
}

impl Best {
    fn new(kk: usize) -> Self {
        Self {
            heap: BinaryHeap::with_capacity(kk + 1),
            kk,
            d: Vec::with_capacity(kk),
            work: 0,
        }
    }

    fn clear(&mut self) {
        self.heap.clear();
    }

    /// The largest of the `kk` kept, when `kk` are.
    #[inline]
    fn worst(&self) -> Option<f32> {
        if self.heap.len() == self.kk {
            self.heap.peek().map(|&b| f32::from_bits(b))
        } else {
            None
        }
    }

    /// True when nothing at squared distance `v` or farther can change the answer.
    #[inline]
    fn beyond(&self, v: f32) -> bool {
        self.worst().is_some_and(|w| v >= w)
    }

    #[inline]
    fn offer(&mut self, v: f32) {
        if self.heap.len() < self.kk {
            self.heap.push(v.to_bits());
        } else if let Some(mut top) = self.heap.peek_mut()
            && v < f32::from_bits(*top)
        {
            // Sifts down when dropped.
            *top = v.to_bits();
        }
    }

    /// Ends a search: the kept distances into `d`, ascending.
    fn finish(&mut self) {
        self.d.clear();
        self.d.extend(self.heap.drain().map(f32::from_bits));
        self.d.sort_unstable_by(f32::total_cmp);
    }

    fn offer_all(&mut self, q: &[f32; 3], (xs, ys, zs): (&[f32], &[f32], &[f32])) {
        self.work += xs.len() as u64;
        // Four at a time, lane by lane the operations of [`d2`]; a block none of whose
        // distances can enter is passed over whole.
        let (vx, vy, vz) = (f32x4::splat(q[0]), f32x4::splat(q[1]), f32x4::splat(q[2]));
        let (bx, rx) = xs.as_chunks::<LANES>();
        let (by, ry) = ys.as_chunks::<LANES>();
        let (bz, rz) = zs.as_chunks::<LANES>();
        for ((x, y), z) in bx.iter().zip(by).zip(bz) {
            let (dx, dy, dz) = (
                vx - f32x4::new(*x),
                vy - f32x4::new(*y),
                vz - f32x4::new(*z),
            );
            let d = dx * dx + dy * dy + dz * dz;
            let worst = self.worst().unwrap_or(f32::INFINITY);
            if d.simd_lt(f32x4::splat(worst)).to_bitmask() != 0 {
                for v in d.to_array() {
                    self.offer(v);
                }
            }
        }
        for ((&x, &y), &z) in rx.iter().zip(ry).zip(rz) {
            self.offer(d2(q, x, y, z));
        }
    }
}

#[derive(Clone, Copy)]
struct Aabb {
    min: [f32; 3],
    max: [f32; 3],
}

impl Aabb {
    const EMPTY: Aabb = Aabb {
        min: [f32::INFINITY; 3],
        max: [f32::NEG_INFINITY; 3],
    };

    fn grow(&mut self, p: [f32; 3]) {
        self.merge(&Aabb { min: p, max: p });
    }

    fn merge(&mut self, o: &Aabb) {
        for a in 0..3 {
            // Selects, not f32::min/max: no NaN here, and no NaN handling in the code.
            self.min[a] = if o.min[a] < self.min[a] {
                o.min[a]
            } else {
                self.min[a]
            };
            self.max[a] = if o.max[a] > self.max[a] {
                o.max[a]
            } else {
                self.max[a]
            };
        }
    }

    fn is_empty(&self) -> bool {
        self.min[0] > self.max[0]
    }

    /// Squared distance from `q` to the box. Summed like [`d2`] from per-axis gaps that
    /// are never larger than a point's: never larger than any inside point's distance.
    #[inline]
    fn d2(&self, q: &[f32; 3]) -> f32 {
        let g = |a: usize| (self.min[a] - q[a]).max(q[a] - self.max[a]).max(0.0);
        let (dx, dy, dz) = (g(0), g(1), g(2));
        dx * dx + dy * dy + dz * dz
    }
}

/// Every point counting-sorted into columns over the plane of axes `u` (along a row) and
/// `v` (across rows), the rows one after the other; within a column its core points
/// first, then its strays; after each row, `LANES - 1` padding points at +inf, so that a
/// block of lanes that runs past the end of a row's columns reads only padding.
struct Columns {
    u: Axis,
    v: Axis,
    /// The coordinates that play u, v and the column axis w.
    roles: [usize; 3],
    /// Column `(iv, iu)` holds points `start[k]..start[k + 2]`, its strays from
    /// `start[k + 1]`, with `k = iv * stride + 2 * iu`; `start[iv * stride + 2 * u.n]` is
    /// the row's padding.
    start: Vec<u32>,
    stride: usize,
    pts: Soa,
}

/// Where each stray comes from.
enum StrayRule {
    /// A flag per input point.
    Given(Vec<bool>),
    /// Far from both points next to it in its row of columns (in column order, and along
    /// the column axis within a heavy column).
    Neighbours,
}

/// The reusable buffers of one thread's queries.
struct Scratch {
    /// Distances kept by the fast path.
    fast: Box<[f32; FAST]>,
    /// Distances kept otherwise; a power of two long.
    buf: Vec<f32>,
    /// Scratch of the selection.
    spare: Vec<f32>,
    best: Best,
    stack: Vec<(f32, usize, usize)>,
}

impl Columns {
    #[inline]
    fn key(&self, iv: usize, iu: usize) -> usize {
        iv * self.stride + 2 * iu
    }

    /// The core points of the column at `key`, sorted along w when more than [`HEAVY`].
    #[inline]
    fn core(&self, key: usize) -> (usize, usize) {
        (self.start[key] as usize, self.start[key + 1] as usize)
    }

    /// The stray points of the column at `key`.
    #[inline]
    fn strays(&self, key: usize) -> (usize, usize) {
        (self.start[key + 1] as usize, self.start[key + 2] as usize)
    }

    /// First sorted point of row `iv` (the end of the points for `iv == v.n`).
    fn row_start(&self, iv: usize) -> usize {
        self.start[iv * self.stride] as usize
    }

    /// Up to `threads` bands of rows with about the same number of points each.
    fn bands(&self, threads: usize) -> Vec<std::ops::Range<usize>> {
        let total = self.row_start(self.v.n);
        let parts = threads.clamp(1, self.v.n);
        let mut bands = Vec::with_capacity(parts);
        let mut from = 0;
        for b in 1..parts {
            let goal = total / parts * b;
            let mut to = from;
            while to < self.v.n && self.row_start(to) < goal {
                to += 1;
            }
            if to > from {
                bands.push(from..to);
                from = to;
            }
        }
        bands.push(from..self.v.n);
        bands
    }

    /// Every point within squared distance `t` of `q` (and some farther ones): their
    /// squared distances `<= t` into `s.fast[..c]` (true) or `s.buf[..c]` (false), with
    /// `c`.
    fn within(&self, q: &[f32; 3], t: f32, s: &mut Scratch) -> (bool, usize) {
        let r = reach(t);
        let [ua, va, wa] = self.roles;
        let (qu, qv) = (f64::from(q[ua]), f64::from(q[va]));
        let (u0, u1) = (self.u.of(qu - r), self.u.of(qu + r));
        let (v0, v1) = (self.v.of(qv - r), self.v.of(qv + r));
        let run = |iv: usize| {
            (
                self.start[self.key(iv, u0)] as usize,
                self.start[self.key(iv, u1) + 2] as usize,
            )
        };
        if v1 - v0 < FAST_ROWS {
            // The common case: a few rows of light columns, each one contiguous run.
            let mut runs = [(0usize, 0usize); FAST_ROWS];
            let mut lanes = 0;
            let mut light = true;
            for (slot, iv) in runs.iter_mut().zip(v0..=v1) {
                *slot = run(iv);
                let n = slot.1 - slot.0;
                light &= n <= RUN;
                lanes += n.div_ceil(LANES) * LANES;
            }
            if light && lanes <= FAST {
                s.best.work += lanes as u64;
                return (true, self.scan_rows(q, t, &runs[..=v1 - v0], &mut s.fast));
            }
        }
        let mut c = 0;
        for iv in v0..=v1 {
            let (from, to) = run(iv);
            if to - from <= RUN {
                // Blocks may read past the run into the row's next columns, which lie
                // outside the box, or into its padding (at +inf).
                s.best.work += (to - from) as u64;
                c = self.scan::<false>(q, t, (from, to), &mut s.buf, c);
                continue;
            }
            for iu in u0..=u1 {
                let key = self.key(iv, iu);
                let (from, to) = self.core(key);
                let core = if to - from > HEAVY {
                    // A robot standing still or a wall piles points up in one column.
                    let ws = &self.pts.axis(wa)[from..to];
                    let w = f64::from(q[wa]);
                    let a = ws.partition_point(|&x| f64::from(x) < w - r);
                    let b = a + ws[a..].partition_point(|&x| f64::from(x) <= w + r);
                    (from + a, from + b)
                } else {
                    (from, to)
                };
                // Past these runs lie points of the same column that may be within t.
                let strays = self.strays(key);
                s.best.work += (core.1 - core.0 + strays.1 - strays.0) as u64;
                c = self.scan::<true>(q, t, core, &mut s.buf, c);
                c = self.scan::<true>(q, t, self.strays(key), &mut s.buf, c);
            }
        }
        (false, c)
    }

    /// The squared distances `<= t` from `q` to the points of `runs` (whole rows of
    /// columns, at most [`FAST`] lanes in all) into `buf`; returns how many.
    #[inline]
    fn scan_rows(
        &self,
        q: &[f32; 3],
        t: f32,
        runs: &[(usize, usize)],
        buf: &mut [f32; FAST],
    ) -> usize {
        // Blocks may read past a run into the row's next columns, which lie outside the
        // box (never within t), or into its padding (at +inf).
        let (vx, vy, vz) = (f32x4::splat(q[0]), f32x4::splat(q[1]), f32x4::splat(q[2]));
        let mut w = 0;
        for &(from, to) in runs {
            let m = (to - from).div_ceil(LANES) * LANES;
            let (xs, ys, zs) = self.pts.slices(from, from + m);
            for ((x, y), z) in xs
                .as_chunks::<LANES>()
                .0
                .iter()
                .zip(ys.as_chunks::<LANES>().0)
                .zip(zs.as_chunks::<LANES>().0)
            {
                // Lane by lane the operations of [`d2`], in its order.
                let (dx, dy, dz) = (
                    vx - f32x4::new(*x),
                    vy - f32x4::new(*y),
                    vz - f32x4::new(*z),
                );
                for v in (dx * dx + dy * dy + dz * dz).to_array() {
                    // Branch-free: every distance is written, the kept ones advance. `w`
                    // stays below the lanes (at most FAST), so the mask never wraps.
                    buf[w & (FAST - 1)] = v;
                    w += usize::from(v <= t);
                }
            }
        }
        w
    }

    /// Appends to `buf[..c]` the squared distances `<= t` from `q` to points `from..to`;
    /// returns the new count. `MASKED`: the lanes of the last block past `to` are
    /// ignored; otherwise they must be farther than `t`.
    #[inline]
    fn scan<const MASKED: bool>(
        &self,
        q: &[f32; 3],
        t: f32,
        (from, to): (usize, usize),
        buf: &mut Vec<f32>,
        c: usize,
    ) -> usize {
        let n = to - from;
        let m = n.div_ceil(LANES) * LANES;
        if buf.len() < c + m {
            // A power of two, so that a mask keeps every index in bounds.
            buf.resize((c + m).next_power_of_two(), 0.0);
        }
        let mask = buf.len() - 1;
        let (vx, vy, vz) = (f32x4::splat(q[0]), f32x4::splat(q[1]), f32x4::splat(q[2]));
        let (xs, ys, zs) = self.pts.slices(from, from + m);
        let mut w = c;
        for (b, ((x, y), z)) in xs
            .as_chunks::<LANES>()
            .0
            .iter()
            .zip(ys.as_chunks::<LANES>().0)
            .zip(zs.as_chunks::<LANES>().0)
            .enumerate()
        {
            // Lane by lane the operations of [`d2`], in its order.
            let (dx, dy, dz) = (
                vx - f32x4::new(*x),
                vy - f32x4::new(*y),
                vz - f32x4::new(*z),
            );
            let valid = n - b * LANES;
            for (l, v) in (dx * dx + dy * dy + dz * dz)
                .to_array()
                .into_iter()
                .enumerate()
            {
                // Branch-free: every distance is written, the kept ones advance. `w`
                // stays below `c + m`, so the mask never wraps.
                buf[w & mask] = v;
                w += usize::from((v <= t) & (!MASKED || l < valid));
            }
        }
        w
    }

    /// Calls `f(from, to)` for the core points of every column of block `b` (of `bu`
    /// blocks per row).
    fn block(&self, bu: usize, b: usize, mut f: impl FnMut(usize, usize)) {
        let (r, c) = (b / bu, b % bu);
        for iv in r * BLOCK..((r + 1) * BLOCK).min(self.v.n) {
            for iu in c * BLOCK..((c + 1) * BLOCK).min(self.u.n) {
                let (from, to) = self.core(self.key(iv, iu));
                f(from, to);
            }
        }
    }

    /// The key of every column, in storage order.
    fn keys(&self) -> impl Iterator<Item = usize> + '_ {
        (0..self.v.n).flat_map(move |iv| (0..self.u.n).map(move |iu| self.key(iv, iu)))
    }
}

/// The column table holds at most this many entries per point.
const BUDGET: usize = 2;
/// Columns may grow up to this factor wider than asked to fit the table in its budget.
const MAX_GROWTH: f64 = 2.0;
/// Shares of the points, at each end of each axis, that may be left out of the columns'
/// range, tried in turn (with the range widened by a quarter beyond those quantiles).
const TAILS: [f64; 4] = [0.001, 0.003, 0.01, 0.03];
/// Clouds from this size get no grid rather than one much coarser than asked.
const MIN_FALLBACK: usize = 4096;

/// The range of the columns along u and v (`coord(i, 0)` and `coord(i, 1)` of the `n`
/// points), and the neighbour distance `r` their width and height are set from (at
/// least `r0`). The range is the whole cloud's, or, when that would need columns more
/// than [`MAX_GROWTH`] times coarser, the range without the few points farthest out
/// ([`TAILS`]); those fall into the border columns, which every search treats as
/// reaching to infinity. `None` (for clouds of [`MIN_FALLBACK`] points or more) when even
/// that does not fit: clusters far apart, where a uniform grid would be mostly empty.
fn fit_columns(
    n: usize,
    coord: impl Fn(usize, usize) -> f64,
    r0: f64,
) -> Option<([f64; 2], [f64; 2], f64)> {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for i in 0..n {
        for a in 0..2 {
            let v = coord(i, a);
            lo[a] = if v < lo[a] { v } else { lo[a] };
            hi[a] = if v > hi[a] { v } else { hi[a] };
        }
    }
    let samples: [Vec<f64>; 2] = std::array::from_fn(|a| {
        let mut s: Vec<f64> = sample(n, 4096).map(|i| coord(i, a)).collect();
        s.sort_unstable_by(f64::total_cmp);
        s
    });
    // Not smaller than the rounding of the coordinates of the bulk of the points (of
    // all of them, one point at 1e9 would make the columns a metre wide: the whole window
    // in one column, every query a scan of it).
    let cut = (samples[0].len() as f64 * TAILS[0]) as usize;
    let (bulk_lo, bulk_hi) = (
        [samples[0][cut], samples[1][cut]],
        [
            samples[0][samples[0].len() - 1 - cut],
            samples[1][samples[1].len() - 1 - cut],
        ],
    );
    let span = (bulk_hi[0] - bulk_lo[0]).max(bulk_hi[1] - bulk_lo[1]);
    let r0 = r0
        .max(1e-6 * (span + bulk_lo[0].abs().max(bulk_lo[1].abs())))
        .max(1e-30);
    let budget = (BUDGET * n).clamp(1024, 1 << 30) as f64;
    let cells = |lo: &[f64; 2], hi: &[f64; 2], r: f64| {
        ((hi[0] - lo[0]) / (r * CELL_U) + 1.0) * ((hi[1] - lo[1]) / (r * CELL_V) + 1.0)
    };
    let fit = |lo: [f64; 2], hi: [f64; 2]| {
        let mut r = r0;
        while cells(&lo, &hi, r) > budget {
            r *= 1.25;
        }
        (lo, hi, r)
    };
    if cells(&lo, &hi, r0 * MAX_GROWTH) <= budget {
        return Some(fit(lo, hi));
    }
    for tail in TAILS {
        let (mut l, mut h) = (lo, hi);
        for a in 0..2 {
            let s = &samples[a];
            let cut = (s.len() as f64 * tail) as usize;
            let (x, y) = (s[cut], s[s.len() - 1 - cut]);
            let w = 0.25 * (y - x);
            (l[a], h[a]) = (lo[a].max(x - w), hi[a].min(y + w));
        }
        if cells(&l, &h, r0 * MAX_GROWTH) <= budget {
            return Some(fit(l, h));
        }
    }
    (n < MIN_FALLBACK).then(|| fit(lo, hi))
}

/// A pyramid level: one box per node, `rows x cols` nodes.
struct Level {
    rows: usize,
    cols: usize,
    boxes: Vec<Aabb>,
}

/// The columns, the pyramid of their blocks' core boxes, and the strays again.
struct Index {
    cols: Columns,
    /// Points in the fullest column.
    heaviest: usize,
    /// Blocks per row of blocks.
    bu: usize,
    /// Level 0: one box per block; the last level has one box.
    levels: Vec<Level>,
    strays: Strays,
}

impl Index {
    /// Indexes `points`, whose typical k-th nearest squared distance is about `typical`,
    /// in columns over the plane of `roles[0]` and `roles[1]`, with strays by `rule`.
    /// `None` when no uniform grid suits the cloud ([`fit_columns`]).
    fn build(
        points: &[Point3<f32>],
        typical: f32,
        roles: [usize; 3],
        rule: StrayRule,
    ) -> Option<Self> {
        let n = points.len();
        let [ua, va, wa] = roles;
        let (lo, hi, r) = fit_columns(
            n,
            |i, a| f64::from(points[i][roles[a]]),
            f64::from(typical).sqrt(),
        )?;
        let (au, av) = (
            Axis::new(lo[0], hi[0], r * CELL_U),
            Axis::new(lo[1], hi[1], r * CELL_V),
        );
        let stride = 2 * au.n + 1;
        let column =
            |p: &Point3<f32>| av.of(f64::from(p[va])) * stride + 2 * au.of(f64::from(p[ua]));
        let xyz = |i: usize| {
            let p = &points[i];
            ([p.x, p.y, p.z], i as u32)
        };
        let padding = (0..av.n).map(|iv| iv * stride + 2 * au.n);
        let given = match &rule {
            StrayRule::Given(s) => Some(s.as_slice()),
            StrayRule::Neighbours => None,
        };
        // Each point's slot computed once (the sort reads it twice).
        let slot: Vec<u32> = match given {
            Some(stray) => points
                .iter()
                .zip(stray)
                .map(|(p, &s)| (column(p) + usize::from(s)) as u32)
                .collect(),
            None => points.iter().map(|p| column(p) as u32).collect(),
        };
        let (mut pts, mut start) = Soa::sort(n, av.n * stride, xyz, |i| slot[i] as usize, padding);
        drop(slot);
        let keys = move |iv: usize| (0..au.n).map(move |iu| iv * stride + 2 * iu);
        let mut heaviest = 0;
        for key in (0..av.n).flat_map(keys) {
            let (from, to) = (start[key] as usize, start[key + 1] as usize);
            heaviest = heaviest.max(to - from);
            if to - from > HEAVY {
                pts.sort_along(wa, from, to);
            }
        }
        if given.is_none() {
            let gap = STRAY_GAP * STRAY_GAP * typical;
            let mut stray = vec![false; pts.len()];
            for iv in 0..av.n {
                let (from, to) = (
                    start[iv * stride] as usize,
                    start[iv * stride + 2 * au.n] as usize,
                );
                let near = |j: usize| {
                    let [x, y, z] = pts.at(j + 1);
                    d2(&pts.at(j), x, y, z) <= gap
                };
                let mut before = false;
                for (j, flag) in stray.iter_mut().enumerate().take(to).skip(from) {
                    let after = j + 1 < to && near(j);
                    *flag = !(before || after);
                    before = after;
                }
            }
            // Each column's strays after its core, both in their order.
            let mut moved = Vec::new();
            for key in (0..av.n).flat_map(keys) {
                let (from, to) = (start[key] as usize, start[key + 2] as usize);
                if !stray[from..to].contains(&true) {
                    // Its stray slot is empty already.
                    continue;
                }
                moved.clear();
                let mut w = from;
                for (j, &is_stray) in stray.iter().enumerate().take(to).skip(from) {
                    let p = (pts.at(j), pts.orig[j]);
                    if is_stray {
                        moved.push(p);
                    } else {
                        pts.set(w, p);
                        w += 1;
                    }
                }
                start[key + 1] = w as u32;
                for (j, &p) in (w..to).zip(&moved) {
                    pts.set(j, p);
                }
            }
        }
        let cols = Columns {
            u: au,
            v: av,
            roles,
            start,
            stride,
            pts,
        };
        let (bu, bv) = (au.n.div_ceil(BLOCK), av.n.div_ceil(BLOCK));
        let mut boxes = vec![Aabb::EMPTY; bu * bv];
        for (b, bb) in boxes.iter_mut().enumerate() {
            cols.block(bu, b, |from, to| {
                for j in from..to {
                    bb.grow(cols.pts.at(j));
                }
            });
        }
        let mut levels = vec![Level {
            rows: bv,
            cols: bu,
            boxes,
        }];
        while let Some(last) = levels.last()
            && (last.rows > 1 || last.cols > 1)
        {
            let (r2, c2) = (last.rows.div_ceil(2), last.cols.div_ceil(2));
            let mut boxes = vec![Aabb::EMPTY; r2 * c2];
            for r in 0..last.rows {
                for c in 0..last.cols {
                    boxes[(r / 2) * c2 + c / 2].merge(&last.boxes[r * last.cols + c]);
                }
            }
            levels.push(Level {
                rows: r2,
                cols: c2,
                boxes,
            });
        }
        let strays: Vec<usize> = cols
            .keys()
            .flat_map(|key| {
                let (from, to) = cols.strays(key);
                from..to
            })
            .collect();
        let strays = Strays::build(strays.len(), |s| {
            let j = strays[s];
            (cols.pts.at(j), cols.pts.orig[j])
        });
        Some(Self {
            cols,
            heaviest,
            bu,
            levels,
            strays,
        })
    }

    /// The mean distances of every point of rows `rows` into `out`, the sorted points of
    /// those rows from the first on; `Err(work)` once more than `budget` distances were
    /// computed.
    fn query(
        &self,
        rows: std::ops::Range<usize>,
        k: usize,
        typical: f32,
        out: &mut [f32],
        budget: u64,
    ) -> Result<(), u64> {
        let kk = k + 1;
        let base = self.cols.row_start(rows.start);
        let cols = &self.cols;
        let cell = cols.u.cell.max(cols.v.cell);
        let t_max = (MAX_T * typical.max((cell * cell) as f32)).min(f32::MAX);
        let mut s = Scratch {
            fast: Box::new([0.0; FAST]),
            buf: vec![0.0; 256],
            spare: Vec::with_capacity(64),
            best: Best::new(kk),
            stack: Vec::with_capacity(64),
        };
        let mut last = typical;
        let widen = 1.0 + WIDEN / (kk as f32).sqrt();
        let keys = rows.flat_map(|iv| (0..cols.u.n).map(move |iu| cols.key(iv, iu)));
        for key in keys {
            let (core, strays) = (cols.core(key), cols.strays(key));
            for j in core.0..core.1 {
                let q = cols.pts.at(j);
                let mut t = (last * widen).min(t_max);
                let (mut in_fast, mut c) = cols.within(&q, t, &mut s);
                if c < kk {
                    // Density is about uniform over the surface: aim at kk + 3 points.
                    t = (t * ((kk + 3) as f32 / c.max(1) as f32).clamp(1.5, 8.0)).max(typical);
                    (in_fast, c) = if t <= t_max {
                        cols.within(&q, t, &mut s)
                    } else {
                        (true, 0)
                    };
                }
                let (m, kth) = if c >= kk {
                    let kept = if in_fast {
                        &mut s.fast[..c]
                    } else {
                        &mut s.buf[..c]
                    };
                    mean_of_smallest(kept, k, t, &mut s.spare)
                } else {
                    self.search(&q, &mut s.best, &mut s.stack);
                    (mean_of_others(&s.best.d, k), s.best.d[kk - 1])
                };
                last = kth;
                out[j - base] = m;
                if s.best.work > budget {
                    return Err(s.best.work);
                }
            }
            // Strays: alone by definition, so straight to the exact search; their k-th
            // distance says nothing about the next column's points.
            for j in strays.0..strays.1 {
                self.search(&cols.pts.at(j), &mut s.best, &mut s.stack);
                out[j - base] = mean_of_others(&s.best.d, k);
                if s.best.work > budget {
                    return Err(s.best.work);
                }
            }
        }
        Ok(())
    }

    /// The exact search, for the points the fast path leaves: `best.d` ends with the `kk`
    /// smallest squared distances of the cloud, ascending.
    fn search(&self, q: &[f32; 3], best: &mut Best, stack: &mut Vec<(f32, usize, usize)>) {
        best.clear();
        // Near strays first (a stray query's neighbours are mostly strays), then the
        // pyramid, then the strays that may still be nearer.
        let next = self.strays.search(q, best, 0, 1);
        self.search_pyramid(q, best, stack);
        if let Some(ring) = next {
            self.strays.search(q, best, ring, usize::MAX);
        }
        best.finish();
    }

    fn search_pyramid(&self, q: &[f32; 3], best: &mut Best, stack: &mut Vec<(f32, usize, usize)>) {
        stack.clear();
        let top = self.levels.len() - 1;
        stack.push((self.levels[top].boxes[0].d2(q), top, 0));
        while let Some((d, level, node)) = stack.pop() {
            if best.beyond(d) {
                continue;
            }
            if level == 0 {
                self.cols.block(self.bu, node, |from, to| {
                    best.offer_all(q, self.cols.pts.slices(from, to));
                });
                continue;
            }
            let (lv, below) = (&self.levels[level], &self.levels[level - 1]);
            let (r, c) = (node / lv.cols, node % lv.cols);
            let mut children = [(0.0f32, 0usize); 4];
            let mut n = 0;
            for cr in 2 * r..(2 * r + 2).min(below.rows) {
                for cc in 2 * c..(2 * c + 2).min(below.cols) {
                    let child = cr * below.cols + cc;
                    let b = &below.boxes[child];
                    let cd = b.d2(q);
                    if !b.is_empty() && !best.beyond(cd) {
                        children[n] = (cd, child);
                        n += 1;
                    }
                }
            }
            // Farthest pushed first so the nearest is searched first.
            children[..n].sort_unstable_by(|a, b| b.0.total_cmp(&a.0));
            for &(cd, child) in &children[..n] {
                stack.push((cd, level - 1, child));
            }
        }
    }
}

/// The stray points again, in a dense uniform 3-d grid of cells, for the exact search.
struct Strays {
    axes: [Axis; 3],
    /// Cell `c` holds points `start[c]..start[c + 1]`, x fastest.
    start: Vec<u32>,
    pts: Soa,
}

impl Strays {
    fn build(n: usize, point: impl Fn(usize) -> ([f32; 3], u32)) -> Self {
        let all: Vec<[f32; 3]> = (0..n).map(|s| point(s).0).collect();
        let (lo, hi) = grid_extent(&all, STRAY_TAIL);
        let mut axes = [Axis::new(0.0, 0.0, 1.0); 3];
        if n > 0 {
            // About two points per cell (measured: fewer cells per ring searched); cells
            // grow until the grid is no larger than 8 cells per point.
            let ext: Vec<f64> = (0..3).map(|a| (hi[a] - lo[a]).max(1e-6)).collect();
            let mut cell = (ext.iter().product::<f64>() * 2.0 / n as f64)
                .cbrt()
                .max(1e-6);
            let target = (8 * n).clamp(64, 1 << 30) as f64;
            while ext.iter().map(|e| e / cell + 1.0).product::<f64>() > target {
                cell *= 1.5;
            }
            for a in 0..3 {
                axes[a] = Axis::new(lo[a], hi[a], cell);
            }
        }
        let cells = axes.iter().map(|a| a.n).product::<usize>();
        let cell_of = |s: usize| {
            let p = &all[s];
            (axes[2].of(f64::from(p[2])) * axes[1].n + axes[1].of(f64::from(p[1]))) * axes[0].n
                + axes[0].of(f64::from(p[0]))
        };
        let (pts, start) = Soa::sort(n, cells, point, cell_of, std::iter::empty());
        Self { axes, start, pts }
    }

    /// Offers the points of the cells in Chebyshev rings `first..=last` around `q`'s cell,
    /// ring after ring, until the rings left cannot hold a nearer point. Returns the next
    /// ring to search, or `None` when no ring is left to search.
    fn search(&self, q: &[f32; 3], best: &mut Best, first: usize, last: usize) -> Option<usize> {
        if self.pts.orig.is_empty() {
            return None;
        }
        let qv = [f64::from(q[0]), f64::from(q[1]), f64::from(q[2])];
        let at: [isize; 3] = std::array::from_fn(|a| self.axes[a].of(qv[a]) as isize);
        let n: [isize; 3] = std::array::from_fn(|a| self.axes[a].n as isize);
        for m in first..=last {
            let mi = m as isize;
            if m > 0 {
                // Everything outside rings < m is at least `face` away.
                let face = (0..3)
                    .map(|a| self.axes[a].inside(qv[a], at[a] - mi + 1, at[a] + mi - 1))
                    .fold(f64::INFINITY, f64::min);
                if face == f64::INFINITY {
                    return None;
                }
                if best
                    .worst()
                    .is_some_and(|w| f64::from(w) <= face * face * (1.0 - 1e-6))
                {
                    return None;
                }
            }
            let clip = |a: usize, v: isize| v.clamp(0, n[a] - 1) as usize;
            for z in (at[2] - mi).max(0)..=(at[2] + mi).min(n[2] - 1) {
                for y in (at[1] - mi).max(0)..=(at[1] + mi).min(n[1] - 1) {
                    let row = (z as usize * self.axes[1].n + y as usize) * self.axes[0].n;
                    let shell = (z - at[2]).abs() == mi || (y - at[1]).abs() == mi;
                    let mut run = |x0: isize, x1: isize| {
                        if x1 < 0 || x0 > n[0] - 1 {
                            return;
                        }
                        let (from, to) = (
                            self.start[row + clip(0, x0)] as usize,
                            self.start[row + clip(0, x1) + 1] as usize,
                        );
                        best.offer_all(q, self.pts.slices(from, to));
                    };
                    if shell {
                        run(at[0] - mi, at[0] + mi);
                    } else {
                        run(at[0] - mi, at[0] - mi);
                        if mi > 0 {
                            run(at[0] + mi, at[0] + mi);
                        }
                    }
                }
            }
        }
        Some(last + 1)
    }
}

/// Image neighbourhood (profiles x columns) of a point whose `kk`-th nearest distance
/// bounds the point's own.
const SEED_ROWS: usize = 9;
const SEED_COLS: usize = 3;

/// The median over a sample of points of the `kk`-th smallest squared distance to their
/// image neighbours: about the typical `kk`-th nearest squared distance of the cloud
/// (never below it point by point). `None` when the layout gives too few neighbours.
fn typical_kth(points: &[Point3<f32>], profiles: &Profiles, kk: usize) -> Option<f32> {
    let rows = profiles.count();
    let mut found = Vec::new();
    let mut seed = Vec::with_capacity(SEED_ROWS * SEED_COLS);
    for row in (0..rows).step_by(rows.div_ceil(64).max(1)) {
        let range = profiles.range(row);
        for col in (0..range.len()).step_by(range.len().div_ceil(64).max(1)) {
            let p = &points[range.start + col];
            seed.clear();
            for r in row.saturating_sub(SEED_ROWS / 2)..(row + SEED_ROWS / 2 + 1).min(rows) {
                let other = profiles.range(r);
                let cols =
                    col.saturating_sub(SEED_COLS / 2)..(col + SEED_COLS / 2 + 1).min(other.len());
                seed.extend(cols.map(|c| squared_distance(p, &points[other.start + c])));
            }
            if seed.len() >= kk {
                found.push(*seed.select_nth_unstable_by(kk - 1, f32::total_cmp).1);
            }
        }
    }
    if found.len() < 16 {
        return None;
    }
    let mid = found.len() / 2;
    Some(*found.select_nth_unstable_by(mid, f32::total_cmp).1)
}

/// Points the density estimate looks at at most (a regular sample beyond).
const DENSITY_SAMPLE: usize = 1 << 13;
/// Sampled points per cell the density estimate aims at: enough for a steady count.
const DENSITY_CELL: f64 = 12.0;

/// `x.floor()` as an integer, saturating, without the library call `f64::floor` is on
/// plain x86-64.
#[inline]
fn floor_i64(x: f64) -> i64 {
    let t = x as i64;
    // Saturating: below i64::MIN (a coordinate of -1e30 over a small cell) stays there.
    t.saturating_sub(i64::from(x < t as f64))
}

/// Share of the sampled points at each end of an axis the first density guess leaves out.
const GUESS_TAIL: f64 = 0.1;

/// About the typical `kk`-th nearest squared distance of any cloud, seen along axis
/// `roles[2]` onto the plane of the other two: from the median, over the points, of how
/// many other points share a point's cell of a grid in that plane (the density a point
/// sees, which a robot standing still, far outliers or empty parts of the bounding box do
/// not skew), a few rounds, each grid sized from the previous estimate. The cells are
/// counted by sorting their keys, so that no grid spans the cloud.
fn typical_by_density(points: &[Point3<f32>], roles: [usize; 3], kk: usize) -> f32 {
    let [ua, va, _] = roles;
    let step = points.len().div_ceil(DENSITY_SAMPLE).max(1);
    let sample: Vec<[f64; 2]> = sample(points.len(), points.len() / step)
        .map(|i| [f64::from(points[i][ua]), f64::from(points[i][va])])
        .collect();
    let m = sample.len();
    let (mut lo, mut hi) = ([0.0; 2], [0.0; 2]);
    for a in 0..2 {
        let mut s: Vec<f64> = sample.iter().map(|p| p[a]).collect();
        s.sort_unstable_by(f64::total_cmp);
        let cut = (m as f64 * GUESS_TAIL) as usize;
        (lo[a], hi[a]) = (s[cut], s[m - 1 - cut]);
    }
    let span = (hi[0] - lo[0]).max(hi[1] - lo[1]);
    let floor = (1e-6 * (span + lo[0].abs().max(lo[1].abs()))).max(1e-30);
    let pi = std::f64::consts::PI;
    // First guess: the middle of the points spread evenly over its rectangle.
    let inner = 1.0 - 2.0 * GUESS_TAIL;
    let area = ((hi[0] - lo[0]).max(floor) * (hi[1] - lo[1]).max(floor)).max(floor * floor);
    let mut r2 = area * kk as f64 / (pi * inner * inner * points.len() as f64);
    let mut keys = Vec::with_capacity(m);
    let mut sizes = Vec::new();
    for _ in 0..3 {
        // Cells holding DENSITY_CELL sampled points at the current estimate.
        let cell = (DENSITY_CELL * step as f64 * pi * r2 / kk as f64)
            .sqrt()
            .max(floor);
        keys.clear();
        // Saturating casts: a cloud beyond i64 cells wide only blurs the count.
        keys.extend(
            sample
                .iter()
                .map(|p| (floor_i64(p[0] / cell), floor_i64(p[1] / cell))),
        );
        keys.sort_unstable();
        // Points by the count of their cell; the median point's count.
        sizes.clear();
        sizes.extend(keys.chunk_by(|a, b| a == b).map(<[_]>::len));
        sizes.sort_unstable();
        let mut seen = 0;
        let median = sizes
            .iter()
            .find(|&&c| {
                seen += c;
                2 * seen >= m
            })
            .copied()
            .unwrap_or(0);
        let others = median.saturating_sub(1);
        if others == 0 {
            // Most points alone in their cell: the cells are far too small.
            r2 *= 16.0;
            continue;
        }
        r2 = kk as f64 * cell * cell / (pi * step as f64 * others as f64);
    }
    r2 as f32
}

/// The column axis and the density estimate along it: the axis across the surface
/// (points pile up least along it), z unless another is clearly better.
fn choose_roles(points: &[Point3<f32>], kk: usize) -> ([usize; 3], f32) {
    let up = [0, 1, 2];
    let best = typical_by_density(points, up, kk);
    let mut choice = (up, best);
    for roles in [[0, 2, 1], [1, 2, 0]] {
        let t = typical_by_density(points, roles, kk);
        // A larger typical distance: fewer points share a column.
        if t > 2.0 * choice.1 {
            choice = (roles, t);
        }
    }
    choice
}

/// Neighbours (the points before and after along the laser line, or along a row of
/// columns) farther than this many typical k-th distances make a point a stray.
const STRAY_GAP: f32 = 3.0;

/// Which points are strays: farther than [`STRAY_GAP`] typical k-th distances from both
/// their neighbours along their profile (spatter, reflections, a lone point between
/// missing ones). Only speed depends on this: strays are searched like the rest.
fn strays(points: &[Point3<f32>], profiles: &Profiles, typical: f32) -> Vec<bool> {
    let gap = STRAY_GAP * STRAY_GAP * typical;
    let mut stray = vec![true; points.len()];
    for r in 0..profiles.count() {
        let range = profiles.range(r);
        for i in range.start + 1..range.end {
            if squared_distance(&points[i - 1], &points[i]) <= gap {
                stray[i - 1] = false;
                stray[i] = false;
            }
        }
    }
    stray
}
#[cfg(test)]
mod tests {
    use super::*;
    use rand::seq::SliceRandom;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The definition: every distance, sorted, the k + 1 smallest.
    fn brute(points: &[Point3<f32>], k: usize) -> Vec<f32> {
        points
            .iter()
            .map(|p| {
                let mut d: Vec<f32> = points.iter().map(|q| squared_distance(p, q)).collect();
                d.sort_by(f32::total_cmp);
                mean_of_others(&d[..=k], k)
            })
            .collect()
    }

    /// A small scan: `rows` profiles of up to `width` points on a stepped surface, with
    /// dropped points, outliers, and a second pass coming back over the first.
    fn scan(seed: u64, rows: usize, width: usize) -> (Vec<Point3<f32>>, Profiles) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut pts = Vec::new();
        let mut starts = Vec::new();
        for r in 0..rows {
            starts.push(pts.len());
            // The second half of the profiles retraces the first, shifted across.
            let (y, shift) = if r < rows / 2 {
                (r as f32 * 0.0125, 0.0)
            } else {
                ((rows - r) as f32 * 0.0125, 0.3)
            };
            for c in 0..width {
                if rng.gen_bool(0.1) {
                    continue;
                }
                let x = c as f32 * 0.04 + shift;
                let mut z = if x > 0.5 { 3.0 } else { 0.0 } + rng.gen_range(-0.005..0.005);
                if rng.gen_bool(0.02) {
                    z += rng.gen_range(-2.0..2.0);
                }
                pts.push(Point3::new(x, y, z));
            }
        }
        let len = pts.len();
        (pts, Profiles::new(starts, len).expect("valid starts"))
    }

    #[test]
    fn both_paths_match_brute_force() {
        for (seed, rows, width, k) in [(1, 40, 30, 6), (2, 17, 9, 10), (3, 3, 50, 3), (4, 60, 5, 1)]
        {
            let (pts, prof) = scan(seed, rows, width);
            let oracle = brute(&pts, k);
            assert_eq!(mean_distances_kdtree(&pts, k), oracle, "kiddo, seed {seed}");
            assert_eq!(mean_distances(&pts, k), oracle, "general, seed {seed}");
            assert_eq!(
                mean_distances_profiles(&pts, &prof, k),
                oracle,
                "profiles, seed {seed}"
            );
        }
    }

    #[test]
    fn a_wrong_layout_is_only_slower_never_wrong() {
        // The same points cut into arbitrary "profiles", and with duplicates.
        let (mut pts, _) = scan(5, 30, 20);
        pts.extend_from_within(0..50);
        let len = pts.len();
        let starts: Vec<usize> = (0..len).step_by(37).collect();
        let prof = Profiles::new(starts, len).expect("valid");
        let oracle = brute(&pts, 8);
        assert_eq!(mean_distances_profiles(&pts, &prof, 8), oracle);
        let one = Profiles::new(vec![0], len).expect("valid");
        assert_eq!(mean_distances_profiles(&pts, &one, 8), oracle);
    }

    #[test]
    fn piles_of_identical_points_give_the_oracles_values_in_linear_time() {
        // A scan with piles of 3 to 400 copies of some of its points (fewer, as many and
        // more than k + 1), and a cloud of one point repeated.
        let (mut pts, _) = scan(6, 30, 20);
        let base = pts.len();
        for (i, copies) in [(0, 3), (17, 9), (40, 10), (41, 11), (300, 400)] {
            let p = pts[i];
            pts.extend(std::iter::repeat_n(p, copies));
        }
        pts.swap(5, base + 50);
        for k in [1, 8, 9, 10, 30] {
            let oracle = brute(&pts, k);
            assert_eq!(mean_distances(&pts, k), oracle, "k {k}");
            let threads = NonZeroUsize::new(3).expect("3 > 0");
            assert_eq!(
                mean_distances_threads(&pts, None, k, threads),
                oracle,
                "k {k}"
            );
        }
        let d = Duplicates::beyond(&pts, 11).expect("piles over 11");
        // Point 300 and its 400 copies, point 41 and its 11: cut to 11 each.
        assert_eq!(d.kept.len(), pts.len() - (401 - 11) - (12 - 11));
        assert!(Duplicates::beyond(&pts[..base], 11).is_none());
        // 200 000 copies of one point: before the cut, 200 000 queries over the whole
        // pile (minutes); now one pass and kk queries.
        let one = vec![Point3::new(1.0f32, 2.0, 3.0); 200_000];
        assert!(mean_distances(&one, 10).iter().all(|&m| m == 0.0));
    }

    #[test]
    fn one_point_a_kilometre_away_leaves_the_columns_fine() {
        // A 5000-point scan and one point 1e6 mm off: the columns' size floor once came
        // from the whole extent (then about 1 mm, the whole scan in a few columns, each
        // query a scan of them: a 90 000-point plate took 20 s instead of 0.05 s).
        let (mut pts, _) = scan(7, 100, 50);
        pts.push(Point3::new(1.0e6, 5.0e5, 2.0));
        let oracle = brute(&pts, 10);
        assert_eq!(mean_distances(&pts, 10), oracle);
        let (lo, hi, r) = fit_columns(pts.len(), |i, a| f64::from(pts[i][a]), 0.03)
            .expect("a grid suits the scan");
        assert!(r < 0.05, "columns {r} mm for a 0.03 mm neighbour distance");
        assert!(
            hi[0] - lo[0] < 100.0,
            "the range is the scan's: {lo:?} {hi:?}"
        );
    }

    #[test]
    fn points_beyond_reach_are_infinitely_far_and_near_zero_ones_are_zero() {
        let (mut pts, _) = scan(8, 40, 30);
        let base = pts.len();
        // Beyond REACH_MM: +inf, and no neighbour of the rest.
        pts.push(Point3::new(3.0e20, 1.0, 1.0));
        pts.push(Point3::new(0.5, -f32::MAX, 0.0));
        // 300 points within 1e-24 mm of the origin: every distance between them underflows
        // to 0, as in the oracle.
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for _ in 0..300 {
            pts.push(Point3::new(
                rng.gen_range(-1.0e-24..1.0e-24),
                rng.gen_range(-1.0e-24..1.0e-24),
                rng.gen_range(-1.0e-24..1.0e-24),
            ));
        }
        let m = mean_distances(&pts, 10);
        assert_eq!(m[base], f32::INFINITY);
        assert_eq!(m[base + 1], f32::INFINITY);
        let mut rest = pts.clone();
        rest.drain(base..base + 2);
        let mut m_rest = m.clone();
        m_rest.drain(base..base + 2);
        assert_eq!(m_rest, brute(&rest, 10));
        assert!(
            m_rest[base..].iter().all(|&d| d == 0.0),
            "a pile at distance 0"
        );
    }

    /// Windows of `rows` profiles of `width` points over a stepped surface, with noise,
    /// dropped points and spatter; profiles `still` have the robot standing still (all at
    /// the same place), and every profile in `repeat` is sent twice, identical.
    fn window(
        seed: u64,
        rows: usize,
        width: usize,
        still: std::ops::Range<usize>,
        repeat: std::ops::Range<usize>,
    ) -> (Vec<Point3<f32>>, Profiles) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (mut pts, mut starts) = (Vec::new(), Vec::new());
        for r in 0..rows {
            let y = r.clamp(still.start, still.end) as f32 * 0.0125;
            let mut profile = Vec::new();
            for c in 0..width {
                if rng.gen_bool(0.05) {
                    continue;
                }
                let x = c as f32 * 0.04;
                let mut z = if x > 0.6 { 2.0 } else { 0.0 } + rng.gen_range(-0.01..0.01);
                if rng.gen_bool(0.02) {
                    z += rng.gen_range(-3.0..8.0);
                }
                profile.push(Point3::new(x, y, z));
            }
            for _ in 0..if repeat.contains(&r) { 2 } else { 1 } {
                starts.push(pts.len());
                pts.extend_from_slice(&profile);
            }
        }
        let len = pts.len();
        (pts, Profiles::new(starts, len).expect("valid starts"))
    }

    #[test]
    fn profile_path_equals_the_kd_tree_on_every_layout() {
        let layouts = [
            ("moving", window(11, 120, 60, 0..0, 0..0)),
            ("standing still", window(12, 120, 60, 30..90, 0..0)),
            ("standing still throughout", window(13, 80, 50, 0..80, 0..0)),
            ("duplicated profiles", window(14, 100, 60, 0..0, 20..60)),
            ("still and duplicated", window(15, 90, 40, 10..50, 40..70)),
            ("raster coming back", scan(16, 160, 60)),
        ];
        for (name, (pts, prof)) in &layouts {
            for k in [1, 5, 10, 20] {
                assert_eq!(
                    mean_distances_profiles(pts, prof, k),
                    mean_distances_kdtree(pts, k),
                    "{name}, k {k}"
                );
            }
        }
        // And the smallest against the definition itself.
        let (pts, prof) = window(17, 40, 30, 10..30, 25..35);
        assert_eq!(mean_distances_profiles(&pts, &prof, 10), brute(&pts, 10));
    }

    #[test]
    fn a_cloud_of_k_plus_one_points_and_far_spatter() {
        // Every point's neighbours are all the others.
        let pts: Vec<Point3<f32>> = (0..6).map(|i| Point3::new(i as f32, 0.0, 0.0)).collect();
        let prof = Profiles::uniform(3, 2);
        assert_eq!(mean_distances_profiles(&pts, &prof, 5), brute(&pts, 5));
        // A scan with points metres away from it.
        let (mut pts, _) = scan(18, 30, 30);
        pts.push(Point3::new(5000.0, -3000.0, 700.0));
        pts.push(Point3::new(-4000.0, 0.0, -900.0));
        let len = pts.len();
        let prof = Profiles::new((0..len).step_by(30).collect(), len).expect("valid");
        assert_eq!(mean_distances_profiles(&pts, &prof, 4), brute(&pts, 4));
    }

    #[test]
    fn mean_of_the_smallest_equals_the_sorted_mean() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        // Values spread evenly, clustered, tied, and spanning every binary order of
        // magnitude (the unsorted sum must then give way to the sorted one).
        let kinds: [&dyn Fn(&mut ChaCha8Rng) -> f32; 5] = [
            &|r| r.gen_range(0.0..1.0),
            &|r| 0.5 + r.gen_range(0.0..1e-6),
            &|r| [0.0, 0.25, 0.25, 1.0][r.gen_range(0..4)],
            &|r| 2f32.powi(r.gen_range(-120..20)) * r.gen_range(1.0..2.0),
            &|r| {
                if r.gen_bool(0.5) {
                    0.0
                } else {
                    r.gen_range(1e-30..1e-29)
                }
            },
        ];
        for (kind, value) in kinds.iter().enumerate() {
            for k in [1, 4, 10, 12, 13, 15, 16, 20, 30, 50] {
                for extra in [0, 1, 3, 9, 40, 150] {
                    let mut v: Vec<f32> = (0..k + 1 + extra).map(|_| value(&mut rng)).collect();
                    v[0] = 0.0;
                    let mut sorted = v.clone();
                    sorted.sort_by(f32::total_cmp);
                    let t = sorted[sorted.len() - 1];
                    let (m, kth) = mean_of_smallest(&mut v, k, t, &mut Vec::new());
                    let what = format!("kind {kind}, k {k}, extra {extra}");
                    assert_eq!(
                        m.to_bits(),
                        mean_of_others(&sorted[..=k], k).to_bits(),
                        "{what}"
                    );
                    assert_eq!(kth, sorted[k], "{what}");
                }
            }
        }
    }

    #[test]
    fn the_unsorted_sum_is_used_only_when_every_order_gives_it() {
        let mut rng = ChaCha8Rng::seed_from_u64(10);
        let mut used = 0;
        for _ in 0..20_000 {
            let n = rng.gen_range(2..=64);
            let spread = rng.gen_range(0..60);
            let mut d: Vec<f32> = (0..n)
                .map(|_| 2f32.powi(rng.gen_range(-spread..=0) - 10) * rng.gen_range(1.0..2.0))
                .collect();
            let (lo, hi) = d
                .iter()
                .fold((f32::INFINITY, 0.0f32), |(a, b), &x| (a.min(x), b.max(x)));
            if !order_free(lo, hi, n) {
                continue;
            }
            used += 1;
            let forward: f64 = d.iter().map(|&x| f64::from(x.sqrt())).sum();
            d.sort_by(f32::total_cmp);
            let ascending: f64 = d.iter().map(|&x| f64::from(x.sqrt())).sum();
            let descending: f64 = d.iter().rev().map(|&x| f64::from(x.sqrt())).sum();
            assert_eq!(forward, ascending);
            assert_eq!(descending, ascending);
        }
        assert!(used > 5000, "{used}");
        // The largest spread it allows, summed in the worst order: exact still.
        let n = 64;
        let big = 2f32.powi(23) * 1.99;
        let mut d = vec![1.0f32; n - 1];
        d.push(big * big);
        assert!(order_free(1.0, big * big, n));
        let small_first: f64 = d.iter().map(|&x| f64::from(x.sqrt())).sum();
        let big_first: f64 = d.iter().rev().map(|&x| f64::from(x.sqrt())).sum();
        assert_eq!(small_first, big_first);
        assert!(!order_free(1.0, 4.0 * big * big, n));
    }

    #[test]
    fn the_network_sorts_every_binary_input() {
        // The 0-1 principle: a comparator network that sorts every sequence of 0s and 1s
        // sorts every sequence.
        for bits in 0u32..1 << 16 {
            let mut a: [f32; 16] = std::array::from_fn(|i| ((bits >> i) & 1) as f32);
            sort16(&mut a);
            assert!(a.windows(2).all(|w| w[0] <= w[1]), "{bits:016b}");
        }
    }

    /// Seeded clouds of every kind a user may bring, in random order.
    fn clouds(seed: u64) -> Vec<(&'static str, Vec<Point3<f32>>)> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut out: Vec<(&'static str, Vec<Point3<f32>>)> = Vec::new();
        let mut cloud = |name, n: usize, f: &mut dyn FnMut(&mut ChaCha8Rng) -> Point3<f32>| {
            let pts = (0..n).map(|_| f(&mut rng)).collect();
            out.push((name, pts));
        };
        cloud("volume", 1500, &mut |r| {
            Point3::new(
                r.gen_range(0.0..1.0),
                r.gen_range(0.0..1.0),
                r.gen_range(0.0..1.0),
            )
        });
        cloud("noisy plane with spatter", 2500, &mut |r| {
            let z = if r.gen_bool(0.02) {
                r.gen_range(-3.0..8.0)
            } else {
                r.gen_range(-0.01..0.01)
            };
            Point3::new(r.gen_range(-5.0..5.0), r.gen_range(0.0..2.0), z)
        });
        cloud("wall (surface across z)", 2000, &mut |r| {
            Point3::new(
                r.gen_range(0.0..4.0),
                r.gen_range(-0.005..0.005),
                r.gen_range(0.0..3.0),
            )
        });
        cloud("clusters", 2000, &mut |r| {
            let c = r.gen_range(0..5) as f32;
            Point3::new(c * 10.0 + r.gen_range(-0.1..0.1), r.gen_range(-0.1..0.1), c)
        });
        cloud("sparse, far outliers", 400, &mut |r| {
            if r.gen_bool(0.03) {
                Point3::new(
                    r.gen_range(-1e4..1e4),
                    r.gen_range(-1e4..1e4),
                    r.gen_range(-1e3..1e3),
                )
            } else {
                Point3::new(r.gen_range(0.0..50.0), r.gen_range(0.0..50.0), 0.0)
            }
        });
        cloud("dense, a few points metres away", 4000, &mut |r| {
            if r.gen_bool(0.001) {
                Point3::new(
                    r.gen_range(-9e3..9e3),
                    r.gen_range(-9e3..9e3),
                    r.gen_range(-9e3..9e3),
                )
            } else {
                Point3::new(
                    r.gen_range(0.0..3.0),
                    r.gen_range(0.0..1.0),
                    r.gen_range(0.0..0.01),
                )
            }
        });
        cloud("line", 800, &mut |r| {
            Point3::new(r.gen_range(0.0..10.0), 1.0, 2.0)
        });
        cloud("far from the origin", 1500, &mut |r| {
            Point3::new(
                1e5 + r.gen_range(0.0..2.0),
                -3e4 + r.gen_range(0.0..2.0),
                7e3 + r.gen_range(0.0..0.02),
            )
        });
        cloud("tiny", 1500, &mut |r| {
            Point3::new(
                r.gen_range(0.0..1e-12),
                r.gen_range(0.0..1e-12),
                r.gen_range(0.0..1e-15),
            )
        });
        cloud("on a lattice, many ties", 1200, &mut |r| {
            Point3::new(r.gen_range(0..30) as f32, r.gen_range(0..40) as f32, 0.0)
        });
        // A robot standing still: the same few positions over and over.
        let still: Vec<Point3<f32>> = (0..60)
            .map(|i| Point3::new(i as f32 * 0.04, 0.0, 0.0))
            .collect();
        let mut pts: Vec<Point3<f32>> = (0..40).flat_map(|_| still.iter().copied()).collect();
        pts.extend(
            (0..600).map(|_| Point3::new(rng.gen_range(0.0..2.4), rng.gen_range(0.0..1.0), 0.0)),
        );
        out.push(("standing still", pts));
        out.push(("all the same point", vec![Point3::new(1.0, 2.0, 3.0); 80]));
        for (_, pts) in &mut out {
            pts.shuffle(&mut rng);
        }
        out
    }

    #[test]
    fn general_path_equals_the_kd_tree_on_any_cloud() {
        for (name, pts) in clouds(31) {
            for k in [1, 2, 3, 5, 10, 13, 16, 20, 30, 50] {
                if k >= pts.len() {
                    continue;
                }
                assert_eq!(
                    mean_distances(&pts, k),
                    mean_distances_kdtree(&pts, k),
                    "{name}, k {k}"
                );
            }
        }
    }

    #[test]
    fn far_points_fall_out_of_the_grid_and_far_clusters_take_the_kd_tree() {
        let mut rng = ChaCha8Rng::seed_from_u64(36);
        // A dense patch with 2 % of its points anywhere within 10 m: the columns span the
        // patch alone, the far points fall into the border columns.
        let pts: Vec<Point3<f32>> = (0..8000)
            .map(|_| {
                if rng.gen_bool(0.02) {
                    let mut c = || rng.gen_range(-1e4f32..1e4);
                    Point3::new(c(), c(), c())
                } else {
                    Point3::new(rng.gen_range(0.0..4.0), rng.gen_range(0.0..2.0), 0.0)
                }
            })
            .collect();
        let (lo, hi, _) = fit_columns(pts.len(), |i, a| f64::from(pts[i][a]), 0.05)
            .expect("a grid over the patch");
        assert!(
            hi[0] - lo[0] < 10.0 && hi[1] - lo[1] < 10.0,
            "{lo:?} {hi:?}"
        );
        // Two patches a kilometre apart: no grid, the k-d tree.
        let two: Vec<Point3<f32>> = (0..6000)
            .map(|i| {
                let off = if i % 2 == 0 { 0.0 } else { 1e6 };
                Point3::new(off + rng.gen_range(0.0..5.0), rng.gen_range(0.0..5.0), 0.0)
            })
            .collect();
        assert!(fit_columns(two.len(), |i, a| f64::from(two[i][a]), 0.05).is_none());
        for k in [1, 10, 30] {
            assert_eq!(
                mean_distances(&pts, k),
                mean_distances_kdtree(&pts, k),
                "k {k}"
            );
            let t = NonZeroUsize::new(2).expect("2");
            assert_eq!(
                mean_distances_threads(&two, None, k, t),
                mean_distances_kdtree(&two, k),
                "k {k}"
            );
        }
    }

    #[test]
    fn a_crowd_off_the_median_of_a_cloud_no_grid_suits_is_refused_before_the_kd_tree() {
        let mut rng = ChaCha8Rng::seed_from_u64(37);
        let mut u = |hi: f32| rng.gen_range(0.0..hi);
        // Two patches a kilometre apart hold the median; 5000 points within 0.1 mm of the
        // origin, far closer together than f32 resolves at the cloud's 1 km extent.
        let mut pts: Vec<Point3<f32>> = Vec::new();
        for i in 0..12_000 {
            let (ox, oy) = if i % 2 == 0 { (1e6, 0.0) } else { (0.0, 1e6) };
            pts.push(Point3::new(ox + u(5.0), oy + u(5.0), 0.0));
        }
        let patches = pts.clone();
        pts.extend((0..5000).map(|_| Point3::new(u(0.1), u(0.1), u(0.1))));
        assert!(fit_columns(pts.len(), |i, a| f64::from(pts[i][a]), 0.05).is_none());
        assert_eq!(check_resolution(&pts), Ok(()), "not about the median");
        let t = NonZeroUsize::new(2).expect("2");
        for k in [10, 30] {
            match mean_distances_bounded(&pts, None, k, t, 48) {
                Err(NotAScan::Crowd { points, side }) => {
                    assert!(points >= 5000 && side < 1.0, "{points} {side}")
                }
                other => panic!("k {k}: {:?}", other.map(|m| m.len())),
            }
            // The patches alone take the k-d tree, with its values.
            assert_eq!(
                mean_distances_bounded(&patches, None, k, t, 48),
                Ok(mean_distances_kdtree(&patches, k)),
                "k {k}"
            );
        }
    }

    #[test]
    fn general_path_equals_the_definition_for_every_k_up_to_50() {
        let (mut pts, _) = scan(32, 24, 25);
        pts.shuffle(&mut ChaCha8Rng::seed_from_u64(33));
        for k in 1..=50 {
            assert_eq!(mean_distances(&pts, k), brute(&pts, k), "k {k}");
        }
    }

    #[test]
    fn profile_path_takes_any_k_up_to_50() {
        let (pts, prof) = window(34, 50, 40, 10..20, 30..35);
        let oracle: Vec<Vec<f32>> = (1..=50).map(|k| mean_distances_kdtree(&pts, k)).collect();
        for k in 1..=50 {
            assert_eq!(
                mean_distances_profiles(&pts, &prof, k),
                oracle[k - 1],
                "k {k}"
            );
        }
    }

    #[test]
    fn threads_give_the_same_values() {
        let (pts, prof) = window(35, 150, 60, 40..60, 80..90);
        for k in [1, 10, 30] {
            let one = mean_distances(&pts, k);
            for t in [2, 3, 7, 500] {
                let t = NonZeroUsize::new(t).expect("non-zero");
                assert_eq!(mean_distances_threads(&pts, None, k, t), one, "k {k}");
                assert_eq!(
                    mean_distances_threads(&pts, Some(&prof), k, t),
                    one,
                    "k {k}"
                );
            }
        }
    }

    #[test]
    fn bad_input_gives_no_panic() {
        assert!(mean_distances(&[], 3).is_empty());
        let pts = vec![Point3::new(0.0, 0.0, 0.0), Point3::new(1.0, 0.0, 0.0)];
        assert_eq!(mean_distances(&pts, 2), vec![0.0, 0.0]);
        assert_eq!(mean_distances_kdtree(&pts, 2), vec![0.0, 0.0]);
        let mut nan = pts.clone();
        nan.push(Point3::new(f32::NAN, 0.0, 0.0));
        assert!(mean_distances(&nan, 1).iter().all(|m| m.is_nan()));
        let inf = vec![Point3::new(f32::INFINITY, 0.0, 0.0); 3];
        assert!(mean_distances(&inf, 1).iter().all(|m| m.is_nan()));
        // A layout for another cloud is ignored.
        let prof = Profiles::uniform(2, 5);
        assert_eq!(
            mean_distances_profiles(&pts, &prof, 1),
            mean_distances(&pts, 1)
        );
    }
}
