//! layerguard-inspect: one window's verdict, the composition of `layerguard-identify`
//! (reference plane, split, DBSCAN regions, features) and `layerguard-classify`. The
//! synchronous core of the inspector service and of `layerguard analyze`.

use std::path::Path;
use std::time::Instant;

use layerguard_classify::ModelFile;
use layerguard_geometry::Plane;
use layerguard_identify::{
    Identification, IdentifyError, IdentifyValidParams, NAMES, RegionKind, identify,
};
use layerguard_wire::msg::{DefectClass, DefectRegion, RegionKind as WireKind};
use nalgebra::Point3;
use serde::Serialize;

/// Why a window got no verdict.
#[derive(Debug, thiserror::Error)]
pub enum AnalysisError {
    /// Identification failed (empty window, NaN point, ...).
    #[error("identification failed: {0}")]
    Identify(#[from] IdentifyError),
    /// The classifier failed.
    #[error("classification failed: {0}")]
    Classify(String),
    /// The model file could not be loaded or does not fit the features.
    #[error("model {path}: {reason}")]
    Model {
        /// The file.
        path: String,
        /// What is wrong.
        reason: String,
    },
}

/// How a window's class is decided.
pub enum Classifier {
    /// A trained model (the normal case).
    Model(Box<ModelFile>),
    /// Without a model: bulge regions only → bulge, dent regions only → dent, both → wavy.
    Rules,
}

impl Classifier {
    /// Loads a model file and checks that it reads features we compute.
    pub fn load(path: &Path) -> Result<Self, AnalysisError> {
        let err = |reason: String| AnalysisError::Model {
            path: path.display().to_string(),
            reason,
        };
        let model = ModelFile::load(path).map_err(|e| err(e.to_string()))?;
        model.columns(&NAMES).map_err(|e| err(e.to_string()))?;
        Ok(Self::Model(Box::new(model)))
    }

    /// The version written in reports.
    pub fn version(&self) -> String {
        match self {
            Self::Model(m) => m.model_version.clone(),
            Self::Rules => "rules-1".into(),
        }
    }
}

/// The verdict on one window.
#[derive(Debug, Clone, Serialize)]
pub struct Verdict {
    /// The class.
    pub class: DefectClass,
    /// The located defects (bulge and dent regions that are not specks).
    pub defects: Vec<DefectRegion>,
    /// Everything identification found.
    pub identification: Identification,
    /// Model version.
    pub model_version: String,
    /// Time to classify, ms.
    pub classify_ms: f64,
}

/// Identifies and classifies one window.
pub struct Analyzer {
    params: IdentifyValidParams,
    classifier: Classifier,
}

impl Analyzer {
    /// An analyzer with checked parameters and a classifier.
    pub fn new(params: IdentifyValidParams, classifier: Classifier) -> Self {
        Self { params, classifier }
    }

    /// The classifier's version.
    pub fn model_version(&self) -> String {
        self.classifier.version()
    }

    /// The verdict on `points` (segmented top surface, workpiece frame); `plane` is the
    /// cleaning stage's top plane, if any.
    pub fn analyze(
        &self,
        points: &[Point3<f32>],
        plane: Option<Plane>,
    ) -> Result<Verdict, AnalysisError> {
        let identification = identify(points, plane, &self.params)?;
        let t = Instant::now();
        let defects: Vec<DefectRegion> = identification.defect_regions().map(to_wire).collect();
        let class = match &self.classifier {
            Classifier::Model(model) => {
                let row = ndarray::Array2::from_shape_vec(
                    (1, NAMES.len()),
                    identification.features.0.to_vec(),
                )
                .map_err(|e| AnalysisError::Classify(e.to_string()))?;
                let labels = model
                    .predict_named(&NAMES, row.view())
                    .map_err(|e| AnalysisError::Classify(e.to_string()))?;
                let label = labels.first().copied().unwrap_or(0);
                DefectClass::from_label(u8::try_from(label).unwrap_or(u8::MAX)).ok_or_else(
                    || AnalysisError::Classify(format!("the model gave label {label}")),
                )?
            }
            Classifier::Rules => rule_class(&defects),
        };
        Ok(Verdict {
            class,
            defects,
            identification,
            model_version: self.classifier.version(),
            classify_ms: t.elapsed().as_secs_f64() * 1e3,
        })
    }
}

/// Marks the regions that come within `margin_mm` (in the plane) of the window's newest
/// laser line, `edge`: they may go on past the window and are seen whole in a later one.
pub fn mark_truncated(defects: &mut [DefectRegion], edge: &[[f64; 3]; 2], margin_mm: f64) {
    let (a, b) = ((edge[0][0], edge[0][1]), (edge[1][0], edge[1][1]));
    for d in defects {
        d.truncated = segment_box_distance(
            a,
            b,
            (d.bbox_min[0], d.bbox_min[1]),
            (d.bbox_max[0], d.bbox_max[1]),
        ) <= margin_mm;
    }
}

/// Distance in the plane between segment `a`–`b` and the box `lo`–`hi` (0 when they meet).
fn segment_box_distance(a: (f64, f64), b: (f64, f64), lo: (f64, f64), hi: (f64, f64)) -> f64 {
    let inside = |p: (f64, f64)| p.0 >= lo.0 && p.0 <= hi.0 && p.1 >= lo.1 && p.1 <= hi.1;
    let corners = [lo, (hi.0, lo.1), hi, (lo.0, hi.1)];
    let edges: Vec<((f64, f64), (f64, f64))> =
        (0..4).map(|i| (corners[i], corners[(i + 1) % 4])).collect();
    if inside(a) || inside(b) || edges.iter().any(|&(c, d)| segments_cross(a, b, c, d)) {
        return 0.0;
    }
    let mut best = f64::INFINITY;
    for &(c, d) in &edges {
        best = best
            .min(point_segment(a, c, d))
            .min(point_segment(b, c, d))
            .min(point_segment(c, a, b));
    }
    best
}

fn point_segment(p: (f64, f64), a: (f64, f64), b: (f64, f64)) -> f64 {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((p.0 - a.0) * dx + (p.1 - a.1) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    ((p.0 - a.0 - t * dx).powi(2) + (p.1 - a.1 - t * dy).powi(2)).sqrt()
}

fn segments_cross(a: (f64, f64), b: (f64, f64), c: (f64, f64), d: (f64, f64)) -> bool {
    let orient = |p: (f64, f64), q: (f64, f64), r: (f64, f64)| {
        (q.0 - p.0) * (r.1 - p.1) - (q.1 - p.1) * (r.0 - p.0)
    };
    let (o1, o2, o3, o4) = (
        orient(a, b, c),
        orient(a, b, d),
        orient(c, d, a),
        orient(c, d, b),
    );
    o1 * o2 <= 0.0 && o3 * o4 <= 0.0
}

/// The class the located regions imply on their own.
pub fn rule_class(defects: &[DefectRegion]) -> DefectClass {
    let bulge = defects.iter().any(|d| d.kind == WireKind::Bulge);
    let dent = defects.iter().any(|d| d.kind == WireKind::Dent);
    match (bulge, dent) {
        (false, false) => DefectClass::None,
        (true, false) => DefectClass::Bulge,
        (false, true) => DefectClass::Dent,
        (true, true) => DefectClass::Wavy,
    }
}

fn to_wire(r: &layerguard_identify::Region) -> DefectRegion {
    let f = |p: &Point3<f32>| [f64::from(p.x), f64::from(p.y), f64::from(p.z)];
    DefectRegion {
        kind: if r.kind == RegionKind::Dent {
            WireKind::Dent
        } else {
            WireKind::Bulge
        },
        centroid: [r.centroid.x, r.centroid.y, r.centroid.z],
        bbox_min: f(&r.bbox.min),
        bbox_max: f(&r.bbox.max),
        points: u32::try_from(r.points).unwrap_or(u32::MAX),
        max_deviation_mm: r.peak_deviation_mm,
        area_mm2: r.area_mm2,
        truncated: false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use layerguard_identify::IdentifyParams;

    /// A 20 x 20 mm top at z = 5 sampled every 0.1 mm, with a 0.6 mm bump of radius 2 mm
    /// at (10, 10) when `bulge`.
    fn top(bulge: bool) -> Vec<Point3<f32>> {
        let mut pts = Vec::new();
        for i in 0..200 {
            for j in 0..200 {
                let (x, y) = (i as f32 * 0.1, j as f32 * 0.1);
                let r2 = (x - 10.0).powi(2) + (y - 10.0).powi(2);
                let z = 5.0
                    + if bulge && r2 < 4.0 {
                        0.6 * (1.0 - r2 / 4.0)
                    } else {
                        0.0
                    };
                pts.push(Point3::new(x, y, z));
            }
        }
        pts
    }

    #[test]
    fn rules_find_and_locate_a_bulge_and_pass_a_flat_top() {
        let a = Analyzer::new(
            IdentifyParams::default().check().expect("params"),
            Classifier::Rules,
        );
        let v = a.analyze(&top(true), None).expect("verdict");
        assert_eq!(v.class, DefectClass::Bulge);
        assert_eq!(v.defects.len(), 1);
        let c = v.defects[0].centroid;
        assert!(
            (c[0] - 10.0).abs() < 0.2 && (c[1] - 10.0).abs() < 0.2,
            "{c:?}"
        );
        assert!((v.defects[0].max_deviation_mm - 0.6).abs() < 0.05);
        let v = a.analyze(&top(false), None).expect("verdict");
        assert_eq!(v.class, DefectClass::None);
        assert!(v.defects.is_empty());
    }

    #[test]
    fn a_region_reaching_the_newest_line_is_truncated() {
        let a = Analyzer::new(
            IdentifyParams::default().check().expect("params"),
            Classifier::Rules,
        );
        let mut v = a.analyze(&top(true), None).expect("verdict");
        // A line across x = 11 mm cuts the bump (8..12 mm); one at x = 19 mm is far from it.
        mark_truncated(&mut v.defects, &[[11.0, -5.0, 5.0], [11.0, 25.0, 5.0]], 0.5);
        assert!(v.defects[0].truncated);
        mark_truncated(&mut v.defects, &[[19.0, -5.0, 5.0], [19.0, 25.0, 5.0]], 0.5);
        assert!(!v.defects[0].truncated);
        assert!(
            (segment_box_distance((0.0, 0.0), (0.0, 10.0), (1.0, 1.0), (2.0, 2.0)) - 1.0).abs()
                < 1e-12
        );
    }

    #[test]
    fn an_empty_window_is_an_error() {
        let a = Analyzer::new(
            IdentifyParams::default().check().expect("params"),
            Classifier::Rules,
        );
        assert!(matches!(
            a.analyze(&[], None),
            Err(AnalysisError::Identify(IdentifyError::Empty))
        ));
    }
}
