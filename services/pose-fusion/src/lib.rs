//! layerguard-pose-fusion: pairs each profile with the robot pose at its acquisition time
//! and publishes the points in the workpiece frame (paper Eq. 1–2):
//! `p^W = T_T^W(t) · T_S^T · (x, 0, z)`.
//!
//! Layout:
//! - [`fuse`]: the synchronous core, [`fuse::Fuser`]: a buffer of robot samples, profiles
//!   waiting for the sample after them, interpolation (translation linear, rotation slerp),
//!   the transform, and the chunks it emits. It never touches Zenoh.
//! - [`Config`] and [`run`]: the service around it.
//!
//! A profile is transformed only with a pose interpolated between two robot samples that
//! bracket its acquisition time no further apart than `max_pose_gap_ms`; otherwise it is
//! dropped and counted by reason, never transformed with a guessed pose.

pub mod fuse;

use std::time::Duration;

use layerguard_runtime::net::Flow;
use layerguard_runtime::{HasRuntime, RuntimeConfig, Service};
use layerguard_wire::keys;
use layerguard_wire::msg::CloudChunk;
use layerguard_wire::{now_ns, points};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::Deserialize;

use fuse::{DropReason, FuseParams, Fuser};

/// Service name.
pub const NAME: &str = "pose-fusion";

/// Service config (`deploy/config/pose-fusion.toml` documents every key).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Shared runtime section.
    pub runtime: RuntimeConfig,
    /// The sensor mount `T_S^T` (sensor frame in the TCP frame), the result of
    /// `layerguard calibrate hand-eye`: `translation_mm` and `quaternion_wxyz`. Default: the
    /// simulated cell's mount, 30 mm behind the TCP, 85 mm above it, the laser line across the
    /// track.
    #[serde(with = "layerguard_geometry::pose::record")]
    pub mount: Isometry3<f64>,
    /// Fusion parameters.
    pub fusion: FuseParams,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            runtime: RuntimeConfig::default(),
            mount: default_mount(),
            fusion: FuseParams::default(),
        }
    }
}

/// The mount of the simulated cell (the profiler emulator's default): 30 mm behind the TCP
/// along tool −x, 85 mm above it, turned 90° about the tool axis.
pub fn default_mount() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(-30.0, 0.0, -85.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
    )
}

impl HasRuntime for Config {
    fn runtime_mut(&mut self) -> &mut RuntimeConfig {
        &mut self.runtime
    }
}

/// Runs the service until shutdown.
pub async fn run(svc: Service, cfg: Config) -> anyhow::Result<()> {
    let mount = cfg.mount;
    let params = cfg.fusion.check()?;
    let mut fuser = Fuser::new(params, mount);

    let m = &svc.metrics;
    let fused = m.counter(
        "profiles_fused_total",
        "Profiles transformed into the workpiece frame.",
    )?;
    let dropped = m.counter_vec(
        "profiles_dropped_total",
        "Profiles dropped, by reason.",
        &["reason"],
    )?;
    let points_out = m.counter("points_total", "Workpiece-frame points published.")?;
    let bad_points = m.counter("points_invalid_total", "Non-finite profile points skipped.")?;
    let gap_hist = m.histogram(
        "pose_gap_seconds",
        "Interval between the two robot samples a profile's pose was interpolated from.",
        &[0.001, 0.002, 0.004, 0.008, 0.012, 0.016, 0.024, 0.05, 0.1],
    )?;
    let latency = m.histogram(
        "latency_seconds",
        "From profile acquisition to chunk publication.",
        &[],
    )?;

    let mut states = svc.inbox(keys::ROBOT_STATE, 4096).await?;
    let mut profiles = svc.inbox(keys::PROFILE, 8192).await?;
    let mut out = svc.outbox(keys::CLOUD_WORKPIECE, Flow::Data).await?;
    let mut tick = tokio::time::interval(Duration::from_millis(5));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    svc.health.set_problem("no robot state yet");

    loop {
        tokio::select! {
            _ = svc.shutdown.wait() => break,
            s = states.recv() => {
                match s.tcp.to_isometry() {
                    Some(tcp) => {
                        if !fuser.push_arriving_state(s.header.stamp_ns, tcp, now_ns()) {
                            dropped.with_label_values(&["state_in_the_future"]).inc();
                        }
                    }
                    None => dropped.with_label_values(&["bad_robot_pose"]).inc(),
                }
                svc.health.set_ok();
            }
            p = profiles.recv() => match points::unpack_xz(&p.xz) {
                Ok(xz) => fuser.push_profile(p.header.stamp_ns, xz),
                Err(_) => dropped.with_label_values(&["bad_point_array"]).inc(),
            },
            _ = tick.tick() => {}
        }
        let out_now = fuser.poll(now_ns());
        for (reason, n) in out_now.dropped {
            dropped.with_label_values(&[reason.label()]).inc_by(n);
            if reason != DropReason::RobotLate {
                tracing::debug!("Dropped {n} profiles: {}.", reason.label());
            }
        }
        bad_points.inc_by(out_now.invalid_points);
        for chunk in out_now.chunks {
            fused.inc_by(chunk.profiles.len() as u64);
            points_out.inc_by(chunk.points.len() as u64);
            gap_hist.observe(chunk.max_pose_gap_ns as f64 * 1e-9);
            let newest = chunk.profiles.last().map_or(0, |p| p.stamp_ns);
            let msg = CloudChunk {
                header: out.header(newest),
                max_pose_gap_ns: chunk.max_pose_gap_ns,
                profiles: chunk.profiles,
                points: points::pack_xyz(&chunk.points),
            };
            out.put(&msg).await?;
            latency.observe(now_ns().saturating_sub(newest) as f64 * 1e-9);
        }
    }
    Ok(())
}
