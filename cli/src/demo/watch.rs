//! What the demo observes of the running cell, over Zenoh like any other client: robot
//! state, defect reports, alerts and command replies; and, from the scene's ground truth
//! and the true sensor mount, when the laser line covered each injected defect.

use std::sync::{Arc, Mutex};

use layerguard_synth::{DefectTruth, LineScannerParams};
use layerguard_wire::msg::{Alert, CommandReply, DefectReport, Motion, RobotState};
use layerguard_wire::now_ns;
use nalgebra::{Isometry3, Point2, Point3};
use serde::Serialize;

/// When the laser line lay across one ground-truth defect.
#[derive(Debug, Clone, Serialize)]
pub struct Coverage {
    /// Defect kind.
    pub kind: String,
    /// Centre, workpiece frame, mm.
    pub centre: [f64; 3],
    /// Peak deviation, mm.
    pub peak_deviation_mm: f64,
    /// First robot sample with the line across it, ns.
    pub first_covered_ns: Option<u64>,
    /// Last such sample, ns.
    pub last_covered_ns: Option<u64>,
}

/// Everything observed.
#[derive(Debug, Default)]
pub struct Observed {
    /// Robot samples received.
    pub states: u64,
    /// The last one.
    pub last_state: Option<RobotState>,
    /// First sample that showed motion, ns.
    pub first_moving_ns: Option<u64>,
    /// Last sample that showed motion, ns.
    pub last_moving_ns: Option<u64>,
    /// Defect reports, in arrival order.
    pub reports: Vec<DefectReport>,
    /// Alerts.
    pub alerts: Vec<Alert>,
    /// Command replies.
    pub replies: Vec<CommandReply>,
    /// Defects and their coverage.
    pub coverage: Vec<Coverage>,
    /// When each message arrived here (this process's clock, the cell's on one machine): what
    /// the latency budget of the pause is measured from.
    pub arrivals: Arrivals,
}

/// Arrival times, ns, on this observer's clock.
#[derive(Debug, Default)]
pub struct Arrivals {
    /// Segmented windows: `(window, newest profile's stamp, cleaning's own ms, arrived)`.
    pub segmented: Vec<(u64, u64, f32, u64)>,
    /// Of each report, aligned with [`Observed::reports`].
    pub reports: Vec<u64>,
    /// Commands on the bus: `(id, arrived)`, the first sending of each.
    pub commands: Vec<(u64, u64)>,
    /// Of each reply, aligned with [`Observed::replies`].
    pub replies: Vec<u64>,
    /// The first robot sample showing the robot standing after an OK reply: its stamp.
    pub standing_ns: Option<u64>,
}

/// The geometry needed to tell when the line is over a defect.
pub struct LineModel {
    /// `T_S^T`.
    pub mount: Isometry3<f64>,
    /// Line width at the near and far end of the range.
    pub scanner: LineScannerParams,
    /// Height of the top, mm.
    pub top_z: f64,
    /// Footprints of the defects.
    pub defects: Vec<DefectTruth>,
}

impl LineModel {
    /// Is the line, with the TCP at `tcp`, across the footprint of defect `i`?
    fn covers(&self, tcp: &Isometry3<f64>, i: usize) -> bool {
        let s = tcp * self.mount;
        let o = s.translation.vector;
        let r = s.rotation.to_rotation_matrix();
        let (ex, ez) = (
            r.matrix().column(0).into_owned(),
            r.matrix().column(2).into_owned(),
        );
        if ez.z > -0.2 {
            return false; // not looking down at the top
        }
        let depth = (self.top_z - o.z) / ez.z;
        let p = &self.scanner;
        if !(p.z_near..=p.z_far).contains(&depth) {
            return false;
        }
        let half = 0.5
            * (p.width_near
                + (p.width_far - p.width_near) * (depth - p.z_near) / (p.z_far - p.z_near));
        let c = o + ez * depth;
        let d = &self.defects[i];
        // Sample the line every 0.1 mm against the defect's footprint box.
        let steps = (2.0 * half / 0.1).ceil() as usize;
        (0..=steps).any(|k| {
            let a = -half + 2.0 * half * k as f64 / steps.max(1) as f64;
            let q = Point2::new(c.x + ex.x * a, c.y + ex.y * a);
            q.x >= d.bbox_min.x && q.x <= d.bbox_max.x && q.y >= d.bbox_min.y && q.y <= d.bbox_max.y
        })
    }
}

/// Shared between the Zenoh callbacks and the demo loop.
pub type Shared = Arc<Mutex<Observed>>;

/// Records a robot sample: motion and coverage.
pub fn on_state(obs: &Shared, model: &LineModel, s: RobotState) {
    let Ok(mut o) = obs.lock() else { return };
    o.states += 1;
    let t = s.header.stamp_ns;
    if s.motion == Motion::Moving {
        o.first_moving_ns.get_or_insert(t);
        o.last_moving_ns = Some(t);
    } else if o.arrivals.standing_ns.is_none() && o.replies.iter().any(|r| r.ok) {
        o.arrivals.standing_ns = Some(t);
    }
    // Coverage while scanning only: a robot stopped with the line on the defect scans
    // nothing new.
    if let Some(tcp) = s.tcp.to_isometry().filter(|_| s.motion == Motion::Moving) {
        for i in 0..model.defects.len() {
            if model.covers(&tcp, i) {
                let c = &mut o.coverage[i];
                c.first_covered_ns.get_or_insert(t);
                c.last_covered_ns = Some(t);
            }
        }
    }
    o.last_state = Some(s);
}

/// Records a defect report and its arrival.
pub fn on_report(obs: &Shared, r: DefectReport) {
    let arrived = now_ns();
    if let Ok(mut o) = obs.lock() {
        o.reports.push(r);
        o.arrivals.reports.push(arrived);
    }
}

/// Records a command reply and its arrival.
pub fn on_reply(obs: &Shared, r: CommandReply) {
    let arrived = now_ns();
    if let Ok(mut o) = obs.lock() {
        o.replies.push(r);
        o.arrivals.replies.push(arrived);
    }
}

/// Records a segmented window's arrival.
pub fn on_segmented(obs: &Shared, window: u64, newest_ns: u64, clean_ms: f32) {
    let arrived = now_ns();
    if let Ok(mut o) = obs.lock() {
        o.arrivals
            .segmented
            .push((window, newest_ns, clean_ms, arrived));
    }
}

/// Records a command's first arrival (a retry keeps its id).
pub fn on_command(obs: &Shared, id: u64) {
    let arrived = now_ns();
    if let Ok(mut o) = obs.lock()
        && !o.arrivals.commands.iter().any(|&(c, _)| c == id)
    {
        o.arrivals.commands.push((id, arrived));
    }
}

/// The coverage records for `model`'s defects.
pub fn coverage_of(model: &LineModel) -> Vec<Coverage> {
    model
        .defects
        .iter()
        .map(|d| Coverage {
            kind: d.kind.name().to_owned(),
            centre: [d.centre.x, d.centre.y, d.centre.z],
            peak_deviation_mm: d.peak_deviation,
            first_covered_ns: None,
            last_covered_ns: None,
        })
        .collect()
}

/// Distance in the plane from a report's region centroid to a defect's centre, mm.
pub fn planar_distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    (Point3::new(a[0], a[1], 0.0) - Point3::new(b[0], b[1], 0.0)).norm()
}
