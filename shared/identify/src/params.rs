//! Validated parameters of [`identify`](crate::identify): [`IdentifyParams`] as written in a
//! config file (serde, `deny_unknown_fields`, every field defaulted) with builder setters, and
//! [`IdentifyValidParams`], the only form `identify` accepts, made by [`IdentifyParams::check`].

use layerguard_geometry::Plane;
use serde::{Deserialize, Serialize};

use crate::dbscan::{DbscanParams, DbscanValidParams, NeighbourSearch};

/// A parameter that [`IdentifyParams::check`] (or a sibling `check`) refused.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ParamError {
    /// DBSCAN radius not finite and positive.
    #[error("DBSCAN eps must be a positive number of millimetres, got {0}")]
    Eps(f32),
    /// DBSCAN `min_pts` of zero.
    #[error("DBSCAN min_pts must be at least 1 (the point itself counts)")]
    MinPts,
    /// Layer thickness not finite and positive.
    #[error("layer thickness must be a positive number of millimetres, got {0}")]
    LayerThickness(f64),
    /// Grid cell not finite and positive.
    #[error("cell_mm must be a positive number of millimetres, got {0}")]
    Cell(f64),
    /// Edge band negative or not finite.
    #[error("edge_band_mm must be zero or a positive number of millimetres, got {0}")]
    EdgeBand(f64),
    /// Minimum peak negative or not finite.
    #[error("min_peak_layers must be zero or a positive number of layers, got {0}")]
    MinPeak(f64),
    /// Under-surface step not finite and positive.
    #[error("under_surface_mm must be a positive number of millimetres, got {0}")]
    UnderSurface(f64),
    /// Largest defect height not finite and positive.
    #[error("max_defect_height_mm must be a positive number of millimetres, got {0}")]
    MaxDefectHeight(f64),
    /// Roll-off profile width negative or not finite.
    #[error("rolloff_profile_mm must be zero or a positive number of millimetres, got {0}")]
    RolloffProfile(f64),
    /// Minimum region area negative or not finite.
    #[error("min_region_area_mm2 must be zero or a positive number of square millimetres, got {0}")]
    MinRegionArea(f64),
    /// Correlation threshold outside `[0, 1]`.
    #[error("min_abs_r must lie in [0, 1], got {0}")]
    MinAbsR(f64),
    /// `max_features` of zero.
    #[error("max_features must be at least 1 when given")]
    MaxFeatures,
}

/// Where the reference plane comes from.
///
/// In a TOML config: `plane = "fit"`, `plane = "supplied"` or `plane = { given = [a, b, c, d] }`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlaneSource {
    /// Fit the plane robustly to the window (default; see [`crate::reference`]). A plane passed
    /// to `identify` (the cleaning stage's RANSAC top plane) seeds the fit instead of the
    /// least-squares start.
    #[default]
    Fit,
    /// Use the plane passed to `identify` as is (the CAD plane from a command-line flag, or the
    /// cleaning stage's RANSAC plane); `identify` fails with
    /// [`IdentifyError::NoPlane`](crate::IdentifyError::NoPlane) without one.
    Supplied,
    /// Use this plane, `a·x + b·y + c·z + d = 0` (the CAD model's layer top).
    Given(Plane),
}

/// Parameters of [`identify`](crate::identify), as written in a config file.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IdentifyParams {
    /// Nominal layer thickness `t`, mm (default 0.25, the middle of the paper's 0.2–0.3 mm).
    /// Points more than `t/2` above the plane are `P_U`, more than `t/2` below are `P_L`.
    pub layer_thickness_mm: f64,
    /// Reference plane source (default [`PlaneSource::Fit`]).
    pub plane: PlaneSource,
    /// DBSCAN on each set (default eps 0.3 mm, min_pts 10, grid search).
    pub dbscan: DbscanParams,
    /// Side of the in-plane grid cells used for areas and the surface outline, mm (default 0.2:
    /// twice the cleaning stage's voxel, so a dense top leaves no empty cell).
    pub cell_mm: f64,
    /// Width of the band along the outline of the top surface, mm (default 0.6; 0 turns the
    /// band off). A cluster of `P_L` (after the roll-off profile is taken off) that lies wholly
    /// in the band is the steep outer rim of the border, a roll-off region; one that reaches
    /// past it (a collapsed edge, a pit at the border) is a dent, its part in the band
    /// included. The band is as wide as the narrowest roll-offs and the mixed pixels of a rim,
    /// and narrower than any dent of 1 mm² or more.
    pub edge_band_mm: f64,
    /// How far in from the outline the window's edge roll-off is measured and taken off the
    /// heights, mm (default 4.0, past the widest roll-off; 0 turns it off; see
    /// [`crate::rolloff`]).
    pub rolloff_profile_mm: f64,
    /// Bulge and dent regions smaller than this are specks (roughness crests, spatter,
    /// leftover outliers) and stay out of the features, mm² (default 0.7, a quarter of the
    /// smallest defect worth a pause).
    pub min_region_area_mm2: f64,
    /// Bulge and dent regions whose peak lies less than this many layer thicknesses from the
    /// plane are specks too (default 0.5: the paper's split alone). Whatever the value, a
    /// region's peak must also pass `t/2` by three times the window's measured noise
    /// ([`crate::NOISE_PEAKS`]): the peak is the largest of many noisy heights, and a texture
    /// crest that noise lifts past `t/2` is no defect.
    pub min_peak_layers: f64,
    /// A point more than this below the highest point of its grid cell is not on the top
    /// surface and belongs to no set, mm (default 0.4). The top is a height field whose flanks
    /// rise at most about 1 in 1, 0.28 mm over a cell's diagonal, noise aside; what lies
    /// deeper in the same cell is a reflection streak (points displaced along the laser ray)
    /// or the rim of a wall seen from the side, which the cleaning stage's column filter keeps
    /// when less than its `column_depth` under the rim.
    pub under_surface_mm: f64,
    /// No defect rises this far above the top, mm (default 2.5, the cleaning stage's
    /// `max_height`): when a flat surface holding a few per cent of the window lies higher
    /// than that above the fitted plane, the plane is on a substrate the segmentation left in
    /// the window and the top is that surface (see [`crate::top`]).
    pub max_defect_height_mm: f64,
}

impl Default for IdentifyParams {
    fn default() -> Self {
        Self {
            layer_thickness_mm: 0.25,
            plane: PlaneSource::Fit,
            dbscan: DbscanParams::default(),
            cell_mm: 0.2,
            edge_band_mm: 0.6,
            rolloff_profile_mm: 4.0,
            min_region_area_mm2: 0.7,
            min_peak_layers: 0.5,
            under_surface_mm: 0.4,
            max_defect_height_mm: 2.5,
        }
    }
}

impl IdentifyParams {
    /// The defaults.
    pub fn new() -> Self {
        Self::default()
    }

    /// Sets the nominal layer thickness `t`, mm.
    pub fn layer_thickness(mut self, mm: f64) -> Self {
        self.layer_thickness_mm = mm;
        self
    }

    /// Sets the reference plane source.
    pub fn plane(mut self, source: PlaneSource) -> Self {
        self.plane = source;
        self
    }

    /// Sets the DBSCAN radius, mm.
    pub fn eps(mut self, mm: f32) -> Self {
        self.dbscan.eps_mm = mm;
        self
    }

    /// Sets the DBSCAN core size (the point itself counted).
    pub fn min_pts(mut self, n: usize) -> Self {
        self.dbscan.min_pts = n;
        self
    }

    /// Sets the DBSCAN neighbour search.
    pub fn neighbour_search(mut self, search: NeighbourSearch) -> Self {
        self.dbscan.search = search;
        self
    }

    /// Sets the in-plane grid cell, mm.
    pub fn cell(mut self, mm: f64) -> Self {
        self.cell_mm = mm;
        self
    }

    /// Sets the edge band width, mm (0 turns it off).
    pub fn edge_band(mut self, mm: f64) -> Self {
        self.edge_band_mm = mm;
        self
    }

    /// Sets how far in the roll-off profile is measured, mm (0 turns it off).
    pub fn rolloff_profile(mut self, mm: f64) -> Self {
        self.rolloff_profile_mm = mm;
        self
    }

    /// Sets the minimum area of a bulge or dent region, mm².
    pub fn min_region_area(mut self, mm2: f64) -> Self {
        self.min_region_area_mm2 = mm2;
        self
    }

    /// Sets the smallest peak of a defect candidate, in layer thicknesses.
    pub fn min_peak(mut self, layers: f64) -> Self {
        self.min_peak_layers = layers;
        self
    }

    /// Sets the under-surface step, mm.
    pub fn under_surface(mut self, mm: f64) -> Self {
        self.under_surface_mm = mm;
        self
    }

    /// Sets the largest defect height, mm.
    pub fn max_defect_height(mut self, mm: f64) -> Self {
        self.max_defect_height_mm = mm;
        self
    }

    /// Validates every field.
    pub fn check(self) -> Result<IdentifyValidParams, ParamError> {
        let positive = |v: f64| v.is_finite() && v > 0.0;
        let non_negative = |v: f64| v.is_finite() && v >= 0.0;
        if !positive(self.layer_thickness_mm) {
            return Err(ParamError::LayerThickness(self.layer_thickness_mm));
        }
        if !positive(self.cell_mm) {
            return Err(ParamError::Cell(self.cell_mm));
        }
        if !non_negative(self.edge_band_mm) {
            return Err(ParamError::EdgeBand(self.edge_band_mm));
        }
        if !non_negative(self.rolloff_profile_mm) {
            return Err(ParamError::RolloffProfile(self.rolloff_profile_mm));
        }
        if !non_negative(self.min_region_area_mm2) {
            return Err(ParamError::MinRegionArea(self.min_region_area_mm2));
        }
        if !non_negative(self.min_peak_layers) {
            return Err(ParamError::MinPeak(self.min_peak_layers));
        }
        if !positive(self.under_surface_mm) {
            return Err(ParamError::UnderSurface(self.under_surface_mm));
        }
        if !positive(self.max_defect_height_mm) {
            return Err(ParamError::MaxDefectHeight(self.max_defect_height_mm));
        }
        let dbscan = self.dbscan.check()?;
        Ok(IdentifyValidParams {
            params: self,
            dbscan,
        })
    }
}

/// Checked parameters; only [`IdentifyParams::check`] makes them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IdentifyValidParams {
    params: IdentifyParams,
    dbscan: DbscanValidParams,
}

impl IdentifyValidParams {
    /// The parameters as given.
    pub fn params(&self) -> &IdentifyParams {
        &self.params
    }

    /// Half the layer thickness, the split threshold `d⁺ = −d⁻`, mm.
    pub fn half_layer_mm(&self) -> f64 {
        self.params.layer_thickness_mm / 2.0
    }

    /// The checked DBSCAN parameters.
    pub fn dbscan(&self) -> &DbscanValidParams {
        &self.dbscan
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_documented_values() {
        let p = IdentifyParams::default().check().expect("valid");
        assert_eq!(p.half_layer_mm(), 0.125);
        assert_eq!(p.dbscan().eps_mm(), 0.3);
        assert_eq!(p.dbscan().min_pts(), 10);
        assert_eq!(p.params().plane, PlaneSource::Fit);
    }

    #[test]
    fn check_refuses_each_bad_field() {
        let d = IdentifyParams::new;
        assert_eq!(
            d().layer_thickness(0.0).check(),
            Err(ParamError::LayerThickness(0.0))
        );
        assert!(d().layer_thickness(f64::NAN).check().is_err());
        assert_eq!(d().cell(-1.0).check(), Err(ParamError::Cell(-1.0)));
        assert_eq!(d().edge_band(-0.5).check(), Err(ParamError::EdgeBand(-0.5)));
        assert!(d().edge_band(0.0).check().is_ok());
        assert_eq!(
            d().min_region_area(f64::INFINITY).check(),
            Err(ParamError::MinRegionArea(f64::INFINITY))
        );
        assert_eq!(d().eps(0.0).check(), Err(ParamError::Eps(0.0)));
        assert_eq!(d().min_pts(0).check(), Err(ParamError::MinPts));
    }

    #[test]
    fn config_parses_with_defaults_and_refuses_typos_and_degenerate_planes() {
        let p: IdentifyParams = toml::from_str(
            "layer_thickness_mm = 0.3\nplane = { given = [0.0, 0.0, 2.0, -10.0] }\n[dbscan]\neps_mm = 0.4\n",
        )
        .expect("parses");
        assert_eq!(p.layer_thickness_mm, 0.3);
        assert_eq!(p.dbscan.eps_mm, 0.4);
        assert_eq!(p.dbscan.min_pts, 10);
        assert_eq!(p.edge_band_mm, 0.6);
        match p.plane {
            PlaneSource::Given(plane) => assert_eq!(plane.coefficients(), [0.0, 0.0, 1.0, -5.0]),
            other => panic!("expected a given plane, got {other:?}"),
        }
        let fit: IdentifyParams = toml::from_str("plane = \"supplied\"").expect("parses");
        assert_eq!(fit.plane, PlaneSource::Supplied);
        assert!(toml::from_str::<IdentifyParams>("layer_thicknes_mm = 0.3").is_err());
        assert!(toml::from_str::<IdentifyParams>("[dbscan]\nepsilon = 0.3").is_err());
        assert!(
            toml::from_str::<IdentifyParams>("plane = { given = [0.0, 0.0, 0.0, 1.0] }").is_err()
        );
        let json = serde_json::to_string(&IdentifyParams::default()).expect("serialises");
        assert_eq!(
            serde_json::from_str::<IdentifyParams>(&json).expect("round trip"),
            IdentifyParams::default()
        );
    }
}
