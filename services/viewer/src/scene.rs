//! The synchronous core: bus messages in, the viewer's ROS 2 messages out (no I/O).
//!
//! Each segmented window is shown as it is, and joins the cloud of its layer once its report
//! names the layer (windows overlap, so the layer cloud keeps one point per voxel). The layer's
//! defect boxes are sent whole after each report, so a client that connects late gets every
//! region of the layer from the newest message.

use std::collections::{BTreeMap, HashMap};

use layerguard_ros2::msgs::{self, Marker, RosType};
use layerguard_ros2::{from_wire, ros_topic};
use layerguard_wire::msg::{Alert, DefectReport, RobotState, SegmentedWindow};
use layerguard_wire::points;

/// The viewer's channels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Channel {
    /// The newest segmented window.
    Window,
    /// Every window of the current layer, one point per voxel.
    Layer,
    /// The current layer's defect regions.
    Markers,
    /// The newest report, JSON.
    Report,
    /// The TCP pose.
    Tcp,
    /// The TCP frame.
    Tf,
    /// Alerts, JSON.
    Alerts,
}

impl Channel {
    /// Every channel, in advertising order (its id is its index + 1).
    pub const ALL: [Channel; 7] = [
        Self::Window,
        Self::Layer,
        Self::Markers,
        Self::Report,
        Self::Tcp,
        Self::Tf,
        Self::Alerts,
    ];

    /// Its id on the WebSocket.
    pub fn id(self) -> u32 {
        Self::ALL
            .iter()
            .position(|c| *c == self)
            .map_or(0, |i| i as u32 + 1)
    }

    /// The channel of an id.
    pub fn of_id(id: u32) -> Option<Channel> {
        Self::ALL
            .get(usize::try_from(id).ok()?.checked_sub(1)?)
            .copied()
    }

    /// Its ROS 2 type.
    pub fn ty(self) -> RosType {
        match self {
            Self::Window | Self::Layer => RosType::PointCloud2,
            Self::Markers => RosType::MarkerArray,
            Self::Report | Self::Alerts => RosType::String,
            Self::Tcp => RosType::PoseStamped,
            Self::Tf => RosType::TfMessage,
        }
    }

    /// Its topic in `cell`.
    pub fn topic(self, cell: &str) -> String {
        match self {
            Self::Window => ros_topic(cell, "cloud/segmented"),
            Self::Layer => ros_topic(cell, "cloud/layer"),
            Self::Markers => ros_topic(cell, "defects/markers"),
            Self::Report => ros_topic(cell, "defects/report"),
            Self::Tcp => ros_topic(cell, "robot/tcp"),
            Self::Tf => "/tf".into(),
            Self::Alerts => ros_topic(cell, "alerts"),
        }
    }
}

/// One message for the clients.
#[derive(Clone, Debug, PartialEq)]
pub struct Out {
    /// Its channel.
    pub channel: Channel,
    /// Its log time, ns.
    pub stamp_ns: u64,
    /// CDR.
    pub cdr: Vec<u8>,
}

/// How the layer cloud is thinned.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SceneParams {
    /// Voxel edge of the layer cloud, mm.
    pub voxel_mm: f32,
    /// At most this many points in a layer cloud; later windows are shown but not added.
    pub max_layer_points: usize,
}

/// The viewer's state.
pub struct Scene {
    params: SceneParams,
    /// Windows waiting for their report (their layer), oldest first.
    pending: BTreeMap<u64, Vec<[f32; 3]>>,
    /// The layer of reports that came before their window.
    early: BTreeMap<u64, u32>,
    layer: Option<u32>,
    voxels: HashMap<[i32; 3], [f32; 3]>,
    markers: Vec<Marker>,
    /// Points left out of full layer clouds.
    pub points_left_out: u64,
}

/// Windows kept waiting for a report; an inspector that fell behind loses the oldest.
const PENDING: usize = 16;

impl Scene {
    /// An empty scene.
    pub fn new(params: SceneParams) -> Self {
        Self {
            params,
            pending: BTreeMap::new(),
            early: BTreeMap::new(),
            layer: None,
            voxels: HashMap::new(),
            markers: Vec::new(),
            points_left_out: 0,
        }
    }

    /// A segmented window: shown now, added to its layer when its report comes (or at once,
    /// if its report came first: the two arrive on different keys).
    pub fn on_window(&mut self, w: &SegmentedWindow) -> Vec<Out> {
        let pts: Vec<[f32; 3]> = points::unpack_xyz(&w.points)
            .unwrap_or_default()
            .iter()
            .map(|p| [p.x, p.y, p.z])
            .collect();
        // Bytes that came off the bus decoded, so their points unpack; a window without any
        // shows nothing.
        let mut out: Vec<Out> = from_wire::cloud(w.header.stamp_ns, &w.points)
            .map(|cdr| Out {
                channel: Channel::Window,
                stamp_ns: w.header.stamp_ns,
                cdr,
            })
            .into_iter()
            .collect();
        match self.early.remove(&w.window) {
            Some(layer) if Some(layer) == self.layer => {
                self.join(&pts);
                out.push(self.layer_cloud(w.header.stamp_ns));
            }
            // Its report named a layer that is over: not shown in the current one.
            Some(_) => {}
            None => {
                self.pending.insert(w.window, pts);
                while self.pending.len() > PENDING {
                    self.pending.pop_first();
                }
            }
        }
        out
    }

    /// A report: its window joins the layer cloud, the layer's markers grow.
    pub fn on_report(&mut self, r: &DefectReport) -> Vec<Out> {
        let stamp = r.header.stamp_ns;
        let mut out = vec![Out {
            channel: Channel::Report,
            stamp_ns: stamp,
            cdr: from_wire::json(r),
        }];
        if r.surface_points == 0 {
            self.pending.remove(&r.window);
            return out;
        }
        if self.layer != Some(r.layer) {
            self.layer = Some(r.layer);
            self.voxels.clear();
            self.markers.clear();
        }
        match self.pending.remove(&r.window) {
            Some(pts) => self.join(&pts),
            None => {
                self.early.insert(r.window, r.layer);
                while self.early.len() > PENDING {
                    self.early.pop_first();
                }
            }
        }
        out.push(self.layer_cloud(stamp));
        let new = from_wire::markers(r);
        if !new.is_empty() || self.markers.is_empty() {
            self.markers.extend(new);
            out.push(Out {
                channel: Channel::Markers,
                stamp_ns: stamp,
                cdr: msgs::marker_array(&self.markers),
            });
        }
        out
    }

    /// Adds a window's points to the layer, one per voxel.
    fn join(&mut self, pts: &[[f32; 3]]) {
        let v = self.params.voxel_mm;
        for p in pts {
            if !p.iter().all(|c| c.is_finite()) {
                continue;
            }
            let key = p.map(|c| (c / v).floor() as i32);
            if self.voxels.len() >= self.params.max_layer_points && !self.voxels.contains_key(&key)
            {
                self.points_left_out += 1;
                continue;
            }
            self.voxels.insert(key, *p);
        }
    }

    fn layer_cloud(&self, stamp_ns: u64) -> Out {
        let metres: Vec<[f32; 3]> = self
            .voxels
            .values()
            .map(|p| p.map(|c| c / 1000.0))
            .collect();
        Out {
            channel: Channel::Layer,
            stamp_ns,
            cdr: msgs::point_cloud_xyz(&from_wire::header(stamp_ns), &metres),
        }
    }

    /// A robot sample: the TCP pose and frame.
    pub fn on_state(&mut self, s: &RobotState) -> Vec<Out> {
        let stamp_ns = s.header.stamp_ns;
        let (pose, tf) = from_wire::tcp(s);
        vec![
            Out {
                channel: Channel::Tcp,
                stamp_ns,
                cdr: pose,
            },
            Out {
                channel: Channel::Tf,
                stamp_ns,
                cdr: tf,
            },
        ]
    }

    /// An alert.
    pub fn on_alert(&mut self, a: &Alert) -> Vec<Out> {
        vec![Out {
            channel: Channel::Alerts,
            stamp_ns: a.header.stamp_ns,
            cdr: from_wire::json(a),
        }]
    }

    /// Points in the current layer cloud.
    pub fn layer_points(&self) -> usize {
        self.voxels.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use layerguard_wire::msg::{
        DefectClass, DefectRegion, Header as WireHeader, RegionKind, StageCounts,
    };
    use layerguard_wire::nalgebra::Point3;

    fn window(n: u64, x0: f32) -> SegmentedWindow {
        let pts: Vec<_> = (0..100)
            .map(|i| Point3::new(x0 + i as f32 * 0.1, 0.0, 10.0))
            .collect();
        SegmentedWindow {
            header: WireHeader {
                stamp_ns: n,
                seq: n,
            },
            window: n,
            oldest_stamp_ns: 0,
            odometer_mm: [0.0, 1.0],
            leading_edge: None,
            plane: [0.0, 0.0, 1.0, -10.0],
            substrate: None,
            counts: StageCounts::default(),
            clean_ms: 1.0,
            archive: None,
            points: points::pack_xyz(&pts),
        }
    }

    fn report(n: u64, layer: u32, regions: usize) -> DefectReport {
        DefectReport {
            header: WireHeader {
                stamp_ns: n,
                seq: n,
            },
            window: n,
            oldest_stamp_ns: 0,
            class: DefectClass::Bulge,
            regions: (0..regions)
                .map(|_| DefectRegion {
                    kind: RegionKind::Bulge,
                    centroid: [1.0, 0.0, 10.5],
                    bbox_min: [0.5, -0.5, 10.0],
                    bbox_max: [1.5, 0.5, 10.6],
                    points: 50,
                    max_deviation_mm: 0.6,
                    area_mm2: 1.0,
                    truncated: false,
                })
                .collect(),
            plane: [0.0, 0.0, 1.0, -10.0],
            layer,
            model_version: "m".into(),
            identify_ms: 1.0,
            surface_points: 100,
        }
    }

    fn params() -> SceneParams {
        SceneParams {
            voxel_mm: 0.25,
            max_layer_points: 1000,
        }
    }

    #[test]
    fn overlapping_windows_join_their_layer_once_per_voxel_and_a_new_layer_starts_afresh() {
        let mut s = Scene::new(params());
        assert_eq!(s.on_window(&window(0, 0.0)).len(), 1);
        assert_eq!(s.layer_points(), 0, "no layer before the report");
        let out = s.on_report(&report(0, 4, 1));
        assert!(out.iter().any(|o| o.channel == Channel::Layer));
        let first = s.layer_points();
        // 0..10 mm at 0.1 mm in 0.25 mm voxels: 40 voxels.
        assert_eq!(first, 40);
        s.on_window(&window(1, 5.0));
        s.on_report(&report(1, 4, 1));
        assert_eq!(s.layer_points(), 60, "the 5 mm overlap adds nothing");
        assert_eq!(
            s.markers.len(),
            4,
            "a box and a label per region, both windows"
        );
        s.on_window(&window(2, 0.0));
        s.on_report(&report(2, 5, 0));
        assert_eq!(
            (s.layer_points(), s.markers.len()),
            (40, 0),
            "layer 5 afresh"
        );
    }

    #[test]
    fn a_report_that_comes_before_its_window_still_adds_the_window() {
        let mut s = Scene::new(params());
        s.on_report(&report(0, 4, 1));
        assert_eq!(s.layer_points(), 0);
        let out = s.on_window(&window(0, 0.0));
        assert_eq!(s.layer_points(), 40);
        assert!(out.iter().any(|o| o.channel == Channel::Layer));
        // A report of layer 4 for a window that arrives after layer 5 began: not in layer 5.
        s.on_report(&report(1, 4, 0));
        s.on_report(&report(2, 5, 0));
        s.on_window(&window(1, 20.0));
        assert_eq!(s.layer_points(), 0);
    }

    #[test]
    fn a_full_layer_counts_what_it_leaves_out_and_channels_round_trip_their_ids() {
        let mut s = Scene::new(SceneParams {
            voxel_mm: 0.25,
            max_layer_points: 10,
        });
        s.on_window(&window(0, 0.0));
        s.on_report(&report(0, 1, 0));
        assert_eq!(s.layer_points(), 10);
        assert!(s.points_left_out > 0);
        for c in Channel::ALL {
            assert_eq!(Channel::of_id(c.id()), Some(c));
        }
        assert_eq!(Channel::of_id(0), None);
    }
}
