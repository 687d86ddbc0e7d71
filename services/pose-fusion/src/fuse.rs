//! The fusion core: robot samples in, profiles in, workpiece-frame chunks out.
//!
//! Robot samples arrive at the controller's period (a few ms), profiles at up to 2 kHz and
//! usually *before* the robot sample that follows them; so a profile waits (at most
//! `max_wait_ms`) until a sample at or after its acquisition time is there, then its pose is
//! interpolated between the two bracketing samples.

use std::collections::VecDeque;

use layerguard_geometry::pose::interpolate;
use layerguard_wire::msg::ProfileSpan;
use nalgebra::{Isometry3, Matrix3, Point3, Vector3};
use serde::Deserialize;

/// Fusion parameters.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FuseParams {
    /// Largest interval between the two robot samples that bracket a profile, ms
    /// (default 50: two and a half periods of the OpenLMD logger's 20 ms).
    pub max_pose_gap_ms: f64,
    /// How long a profile may wait for the robot sample after it, ms (default 250).
    pub max_wait_ms: f64,
    /// Added to each profile's stamp to express it on the robot's clock, ns (default 0).
    pub clock_offset_ns: i64,
    /// Profiles per published chunk (default 20: 10 ms at 2 kHz).
    pub chunk_profiles: usize,
    /// A chunk is published at the latest this long after its first profile, ms (default 20).
    pub chunk_max_age_ms: f64,
    /// Robot samples kept, s (default 2).
    pub history_s: f64,
}

impl Default for FuseParams {
    fn default() -> Self {
        Self {
            max_pose_gap_ms: 50.0,
            max_wait_ms: 250.0,
            clock_offset_ns: 0,
            chunk_profiles: 20,
            chunk_max_age_ms: 20.0,
            history_s: 2.0,
        }
    }
}

/// Parameters that failed [`FuseParams::check`].
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("invalid fusion parameter {name} = {value}: {why}")]
pub struct ParamError {
    name: &'static str,
    value: f64,
    why: &'static str,
}

/// FuseParams that passed [`FuseParams::check`].
pub type ValidFuseParams = layerguard_params::Valid<FuseParams>;

impl FuseParams {
    /// Validates the parameters.
    pub fn check(self) -> Result<ValidFuseParams, ParamError> {
        let positive = |name, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(ParamError {
                    name,
                    value,
                    why: "must be > 0",
                })
            }
        };
        positive("max_pose_gap_ms", self.max_pose_gap_ms)?;
        positive("max_wait_ms", self.max_wait_ms)?;
        positive("chunk_max_age_ms", self.chunk_max_age_ms)?;
        positive("history_s", self.history_s)?;
        if self.chunk_profiles == 0 {
            return Err(ParamError {
                name: "chunk_profiles",
                value: 0.0,
                why: "must be at least 1",
            });
        }
        if self.history_s * 1e3 < self.max_wait_ms + self.max_pose_gap_ms {
            return Err(ParamError {
                name: "history_s",
                value: self.history_s,
                why: "must cover max_wait_ms + max_pose_gap_ms",
            });
        }
        Ok(layerguard_params::Valid::checked(self))
    }
}

/// Why a profile was not transformed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DropReason {
    /// The samples around it are further apart than `max_pose_gap_ms` (a link drop).
    PoseGap,
    /// No sample after it arrived within `max_wait_ms`.
    RobotLate,
    /// Older than the oldest sample kept.
    TooOld,
}

impl DropReason {
    /// Metric label.
    pub fn label(self) -> &'static str {
        match self {
            Self::PoseGap => "pose_gap",
            Self::RobotLate => "robot_late",
            Self::TooOld => "too_old",
        }
    }
}

/// A chunk ready to publish.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct Chunk {
    /// Where each profile starts.
    pub profiles: Vec<ProfileSpan>,
    /// Workpiece-frame points.
    pub points: Vec<Point3<f32>>,
    /// Largest bracketing interval of its profiles, ns.
    pub max_pose_gap_ns: u64,
}

/// What one [`Fuser::poll`] produced.
#[derive(Debug, Default)]
pub struct Output {
    /// Chunks to publish, oldest first.
    pub chunks: Vec<Chunk>,
    /// Profiles dropped, by reason.
    pub dropped: Vec<(DropReason, u64)>,
    /// Non-finite points skipped.
    pub invalid_points: u64,
}

struct Sample {
    t: u64,
    tcp: Isometry3<f64>,
    odometer: f64,
}

struct Pending {
    t: u64,
    xz: Vec<[f32; 2]>,
}

/// The fusion core.
pub struct Fuser {
    p: ValidFuseParams,
    mount: Isometry3<f64>,
    samples: VecDeque<Sample>,
    pending: VecDeque<Pending>,
    chunk: Chunk,
    chunk_started: Option<u64>,
}

/// How far ahead of this host's clock a robot state may be stamped, ns (the hosts are
/// NTP/PTP-synchronised to well under this).
pub const MAX_STATE_AHEAD_NS: u64 = 1_000_000_000;

impl Fuser {
    /// A fuser for a sensor mounted at `mount` (`T_S^T`).
    pub fn new(params: ValidFuseParams, mount: Isometry3<f64>) -> Self {
        Self {
            p: params,
            mount,
            samples: VecDeque::new(),
            pending: VecDeque::new(),
            chunk: Chunk::default(),
            chunk_started: None,
        }
    }

    /// Adds a robot sample (TCP in the workpiece frame at `t_ns`). Out-of-order samples are
    /// ignored: the stream of one controller is ordered.
    pub fn push_state(&mut self, t_ns: u64, tcp: Isometry3<f64>) {
        let odometer = match self.samples.back() {
            Some(last) if t_ns <= last.t => return,
            Some(last) => {
                last.odometer + (tcp.translation.vector - last.tcp.translation.vector).norm()
            }
            None => 0.0,
        };
        self.samples.push_back(Sample {
            t: t_ns,
            tcp,
            odometer,
        });
        let keep = (self.p.history_s * 1e9) as u64;
        while self.samples.front().is_some_and(|s| s.t + keep < t_ns) {
            self.samples.pop_front();
        }
    }

    /// [`Fuser::push_state`] for a sample as it arrives at `now_ns`: one stamped more than
    /// [`MAX_STATE_AHEAD_NS`] ahead of the host clock is refused (`false`). Kept, it would
    /// make every later sample look out of order and stall fusion for good.
    pub fn push_arriving_state(&mut self, t_ns: u64, tcp: Isometry3<f64>, now_ns: u64) -> bool {
        if t_ns > now_ns.saturating_add(MAX_STATE_AHEAD_NS) {
            return false;
        }
        self.push_state(t_ns, tcp);
        true
    }

    /// Adds a profile acquired at `t_ns` (sensor clock, mapped to the host clock).
    pub fn push_profile(&mut self, t_ns: u64, xz: Vec<[f32; 2]>) {
        let t = t_ns.saturating_add_signed(self.p.clock_offset_ns);
        self.pending.push_back(Pending { t, xz });
    }

    /// Fuses every profile that can be fused now, drops those that never can, and returns
    /// the chunks that are complete or old enough.
    pub fn poll(&mut self, now_ns: u64) -> Output {
        let mut out = Output::default();
        let count =
            |out: &mut Output, r: DropReason| match out.dropped.iter_mut().find(|(k, _)| *k == r) {
                Some((_, n)) => *n += 1,
                None => out.dropped.push((r, 1)),
            };
        let max_gap = (self.p.max_pose_gap_ms * 1e6) as u64;
        let max_wait = (self.p.max_wait_ms * 1e6) as u64;
        while let Some(front) = self.pending.front() {
            let t = front.t;
            let newest = self.samples.back().map_or(0, |s| s.t);
            if newest < t {
                if now_ns.saturating_sub(t) > max_wait {
                    self.pending.pop_front();
                    count(&mut out, DropReason::RobotLate);
                    continue;
                }
                break; // wait for the sample after it
            }
            let Some(pending) = self.pending.pop_front() else {
                break;
            };
            // First sample at or after t; newest >= t so it exists.
            let i = self.samples.partition_point(|s| s.t < t);
            if i == 0 && self.samples[0].t > t {
                count(&mut out, DropReason::TooOld);
                continue;
            }
            let (a, b) = if self.samples[i].t == t {
                (&self.samples[i], &self.samples[i])
            } else {
                (&self.samples[i - 1], &self.samples[i])
            };
            let gap = b.t - a.t;
            if gap > max_gap {
                count(&mut out, DropReason::PoseGap);
                continue;
            }
            let f = if gap == 0 {
                0.0
            } else {
                (t - a.t) as f64 / gap as f64
            };
            let tcp = interpolate(&a.tcp, &b.tcp, f);
            let odometer = a.odometer + f * (b.odometer - a.odometer);
            let sensor = tcp * self.mount;
            if self.chunk.profiles.is_empty() {
                self.chunk_started = Some(t);
            }
            self.chunk.profiles.push(ProfileSpan {
                offset: self.chunk.points.len() as u32,
                stamp_ns: t,
                odometer_mm: odometer,
            });
            self.chunk.max_pose_gap_ns = self.chunk.max_pose_gap_ns.max(gap);
            out.invalid_points += transform_profile(&sensor, &pending.xz, &mut self.chunk.points);
            if self.chunk.profiles.len() >= self.p.chunk_profiles {
                out.chunks.push(std::mem::take(&mut self.chunk));
                self.chunk_started = None;
            }
        }
        let max_age = (self.p.chunk_max_age_ms * 1e6) as u64;
        if self
            .chunk_started
            .is_some_and(|t0| now_ns.saturating_sub(t0) > max_age)
            && !self.chunk.profiles.is_empty()
        {
            out.chunks.push(std::mem::take(&mut self.chunk));
            self.chunk_started = None;
        }
        out
    }
}

/// Appends the profile's points in the workpiece frame; returns how many were skipped as
/// non-finite. The profile lies in the sensor plane y = 0, so only two columns of the
/// rotation are needed.
pub fn transform_profile(
    sensor_in_workpiece: &Isometry3<f64>,
    xz: &[[f32; 2]],
    out: &mut Vec<Point3<f32>>,
) -> u64 {
    let r: Matrix3<f32> = sensor_in_workpiece
        .rotation
        .to_rotation_matrix()
        .matrix()
        .cast();
    let t: Vector3<f32> = sensor_in_workpiece.translation.vector.cast();
    let (cx, cz) = (r.column(0).into_owned(), r.column(2).into_owned());
    let mut skipped = 0;
    out.reserve(xz.len());
    for &[x, z] in xz {
        if !(x.is_finite() && z.is_finite()) {
            skipped += 1;
            continue;
        }
        out.push(Point3::from(cx * x + cz * z + t));
    }
    skipped
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    const MS: u64 = 1_000_000;

    fn tcp_at(x: f64) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(x, 0.0, 10.0),
            UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0),
        )
    }

    fn fuser() -> Fuser {
        let params = FuseParams {
            chunk_profiles: 1,
            ..FuseParams::default()
        }
        .check()
        .expect("valid");
        Fuser::new(params, Isometry3::translation(0.0, 0.0, 5.0))
    }

    #[test]
    fn pose_is_interpolated_between_bracketing_samples_and_applied() {
        let mut f = fuser();
        f.push_state(0, tcp_at(0.0));
        f.push_state(4 * MS, tcp_at(0.1)); // 25 mm/s
        f.push_profile(MS, vec![[1.0, 2.0]]);
        let out = f.poll(5 * MS);
        assert_eq!(out.chunks.len(), 1);
        let p = out.chunks[0].points[0];
        // TCP at x = 0.025 looking down (rotated pi about x); sensor 5 mm along tool z, so
        // 5 mm below the TCP; point (1, 0, 2) in the sensor frame is 2 mm further down.
        let truth =
            tcp_at(0.025) * Isometry3::translation(0.0, 0.0, 5.0) * Point3::new(1.0, 0.0, 2.0);
        assert!((p.cast::<f64>() - truth).norm() < 1e-5, "{p} vs {truth}");
        assert!((out.chunks[0].profiles[0].odometer_mm - 0.025).abs() < 1e-9);
        assert_eq!(out.chunks[0].max_pose_gap_ns, 4 * MS);
    }

    #[test]
    fn a_state_from_the_future_is_refused_and_fusion_goes_on() {
        let mut f = fuser();
        let now = 1000 * MS;
        // A spoofed or broken sample stamped a year ahead.
        let year = 365 * 24 * 3600 * 1000 * MS;
        assert!(!f.push_arriving_state(now + year, tcp_at(5.0), now));
        assert!(f.push_arriving_state(now, tcp_at(0.0), now));
        assert!(f.push_arriving_state(now + 4 * MS, tcp_at(0.1), now + 4 * MS));
        f.push_profile(now + MS, vec![[0.0, 0.0]]);
        assert_eq!(f.poll(now + 5 * MS).chunks.len(), 1, "fused as usual");
        // Kept, the same sample would have stalled it: every later one is older.
        let mut stalled = fuser();
        stalled.push_state(now + year, tcp_at(5.0));
        stalled.push_state(now, tcp_at(0.0));
        stalled.push_state(now + 4 * MS, tcp_at(0.1));
        stalled.push_profile(now + MS, vec![[0.0, 0.0]]);
        assert!(stalled.poll(now + 5 * MS).chunks.is_empty());
    }

    #[test]
    fn profile_waits_for_the_sample_after_it() {
        let mut f = fuser();
        f.push_state(0, tcp_at(0.0));
        f.push_profile(2 * MS, vec![[0.0, 0.0]]);
        assert!(f.poll(3 * MS).chunks.is_empty());
        f.push_state(4 * MS, tcp_at(0.1));
        assert_eq!(f.poll(5 * MS).chunks.len(), 1);
    }

    #[test]
    fn no_guessed_pose_across_a_link_gap() {
        let mut f = fuser();
        f.push_state(0, tcp_at(0.0));
        f.push_state(500 * MS, tcp_at(10.0)); // the link was down for half a second
        f.push_profile(250 * MS, vec![[0.0, 0.0]]);
        let out = f.poll(501 * MS);
        assert!(out.chunks.is_empty());
        assert_eq!(out.dropped, vec![(DropReason::PoseGap, 1)]);
    }

    #[test]
    fn a_profile_without_a_later_sample_is_dropped_after_the_wait() {
        let mut f = fuser();
        f.push_state(0, tcp_at(0.0));
        f.push_profile(MS, vec![[0.0, 0.0]]);
        assert!(f.poll(100 * MS).dropped.is_empty());
        assert_eq!(f.poll(300 * MS).dropped, vec![(DropReason::RobotLate, 1)]);
    }

    #[test]
    fn old_profiles_are_dropped_late_stamps_fused_and_nan_points_skipped() {
        let mut f = fuser();
        f.push_state(10 * MS, tcp_at(0.0));
        f.push_state(14 * MS, tcp_at(0.1));
        f.push_profile(5 * MS, vec![[0.0, 0.0]]);
        f.push_profile(12 * MS, vec![[f32::NAN, 0.0], [1.0, 1.0]]);
        // Sensor stamps may step back a little while the clock mapping settles: still fused.
        f.push_profile(11 * MS, vec![[0.0, 0.0]]);
        let out = f.poll(15 * MS);
        assert_eq!(out.dropped, vec![(DropReason::TooOld, 1)]);
        assert_eq!(out.invalid_points, 1);
        assert_eq!(out.chunks.len(), 2);
        assert_eq!(out.chunks[0].points.len(), 1);
    }

    #[test]
    fn chunks_close_by_count_or_age() {
        let params = FuseParams {
            chunk_profiles: 3,
            ..FuseParams::default()
        }
        .check()
        .expect("valid");
        let mut f = Fuser::new(params, Isometry3::identity());
        f.push_state(0, tcp_at(0.0));
        f.push_state(10 * MS, tcp_at(1.0));
        for i in 0..4 {
            f.push_profile(i * MS, vec![[0.0, 0.0]]);
        }
        let out = f.poll(5 * MS);
        assert_eq!(out.chunks.len(), 1);
        assert_eq!(out.chunks[0].profiles.len(), 3);
        let out = f.poll(30 * MS);
        assert_eq!(out.chunks.len(), 1);
        assert_eq!(out.chunks[0].profiles.len(), 1);
    }

    #[test]
    fn invalid_parameters_are_refused() {
        assert!(
            FuseParams {
                max_pose_gap_ms: 0.0,
                ..FuseParams::default()
            }
            .check()
            .is_err()
        );
        assert!(
            FuseParams {
                chunk_profiles: 0,
                ..FuseParams::default()
            }
            .check()
            .is_err()
        );
        assert!(
            FuseParams {
                history_s: 0.1,
                ..FuseParams::default()
            }
            .check()
            .is_err()
        );
    }
}
