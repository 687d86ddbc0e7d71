//! Drawing a window's defects: sizes and peaks from the [`Ranges`], placed on the top clear of
//! its border (a thin wall's or ring's whole top may carry one), oriented along thin parts,
//! and small enough along the travel for the window to sweep all of it. A proposal is
//! compiled and checked exactly as a scene would; one that does not fit is redrawn (with
//! area-drawn sizes, a little smaller each time).

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::config::{DefectConfig, PartShape, TopConfig};
use crate::defect::{Defect, DefectKind};
use crate::footprint::Footprint;
use crate::scene::PartGeometry;

use super::ranges::Ranges;
use super::{chance, log_uniform, uniform};

/// Proposals tried per defect.
const TRIES: usize = 24;

/// How a window travels over the top, in part coordinates.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Travel {
    /// Along the tracks (a raster).
    AlongU,
    /// Across the tracks (a raster over the turned part).
    AlongV,
    /// Round a circle about the centre.
    Arc,
}

impl Travel {
    /// Extent of a compiled defect along the travel (on a circle: its larger box side).
    pub(super) fn extent(self, d: &Defect) -> f64 {
        match self {
            Self::AlongU => d.umax - d.umin,
            Self::AlongV => d.vmax - d.vmin,
            Self::Arc => (d.umax - d.umin).max(d.vmax - d.vmin),
        }
    }
}

/// True for parts whose whole top may carry a defect: walls, rings, and blocks narrower
/// than 10 mm (their roll-off band is not kept clear).
pub(super) fn is_thin(g: &PartGeometry) -> bool {
    match g.shape {
        PartShape::Wall | PartShape::Ring => true,
        PartShape::Block => g.length.min(g.width) < 10.0,
        PartShape::Cylinder => false,
    }
}

/// The margin a non-edge defect keeps from the border: past the roll-off band, except on a
/// thin part.
pub(super) fn border_margin(g: &PartGeometry, rolloff_width: f64) -> f64 {
    if is_thin(g) { 0.1 } else { rolloff_width + 0.5 }
}

/// A uniformly random point of the top at least `margin` inside its border.
pub(super) fn point_on_top(
    rng: &mut ChaCha8Rng,
    fp: &Footprint,
    margin: f64,
) -> Option<(f64, f64)> {
    let (hu, hv) = fp.half_extents();
    for _ in 0..64 {
        let (u, v) = (uniform(rng, [-hu, hu]), uniform(rng, [-hv, hv]));
        if fp.inward_distance(u, v) >= margin {
            return Some((u, v));
        }
    }
    None
}

/// Draws a defect of `kind` on the top of `g`, or `None` if no proposal fits.
pub(super) fn draw_defect(
    rng: &mut ChaCha8Rng,
    ranges: &Ranges,
    g: &PartGeometry,
    top: &TopConfig,
    kind: DefectKind,
    travel: Travel,
    coverage: f64,
) -> Option<DefectConfig> {
    let fp = g.footprint();
    let margin = border_margin(g, top.rolloff_width);
    // The whole defect must be swept by the window: at most 60 % of its travel.
    let max_along = 0.6 * coverage - 2.0;
    if max_along <= 0.5 {
        return None;
    }
    let drawer = Drawer {
        ranges,
        g,
        fp,
        margin,
        max_along,
        legacy: ranges.defect_area.is_none(),
    };
    let mut shrink = 1.0;
    for _ in 0..TRIES {
        let proposal = drawer.propose(rng, kind, shrink);
        if !drawer.legacy {
            shrink *= 0.85;
        }
        let Some(config) = proposal else {
            continue;
        };
        let Ok(d) = Defect::new(0, &config, &fp) else {
            continue;
        };
        if (kind != DefectKind::CollapsedEdge && d.clearance(&fp) < margin)
            || travel.extent(&d) > max_along
        {
            continue;
        }
        return Some(config);
    }
    None
}

struct Drawer<'a> {
    ranges: &'a Ranges,
    g: &'a PartGeometry,
    fp: Footprint,
    margin: f64,
    max_along: f64,
    /// The first generator's sizes (no `defect_area`).
    legacy: bool,
}

impl Drawer<'_> {
    fn t(&self) -> f64 {
        self.g.layer_thickness
    }

    /// The widest a compact defect may be on a thin top.
    fn max_width(&self) -> f64 {
        if is_thin(self.g) {
            2.0 * (self.fp.half_thickness() - self.margin)
        } else {
            f64::INFINITY
        }
    }

    /// Length and width (length >= width) of an ellipse of peak `amp` whose flank takes
    /// `flank` of its semi-axes, no steeper than slope 0.9; `area_share` of the drawn area.
    fn ellipse_size(
        &self,
        rng: &mut ChaCha8Rng,
        amp: f64,
        flank: f64,
        shrink: f64,
        area_share: f64,
    ) -> Option<(f64, f64)> {
        let floor = if self.legacy { 2.0 } else { 1.0 };
        let min_d = (3.5 * amp / flank).max(floor);
        let (mut l, mut w) = match self.ranges.defect_area {
            None => (
                uniform(rng, [min_d, min_d + 5.0]),
                uniform(rng, [min_d, min_d + 5.0]),
            ),
            Some(area) => {
                let a = log_uniform(rng, area) * area_share * shrink * shrink;
                let aspect = uniform(rng, self.ranges.aspect);
                let w = (4.0 * a / (std::f64::consts::PI * aspect)).sqrt();
                (aspect * w, w)
            }
        };
        if !self.legacy {
            if w < min_d {
                l *= min_d / w;
                w = min_d;
            }
            let cap = self.max_width();
            if w > cap {
                if cap < min_d {
                    return None;
                }
                l *= cap / w;
                w = cap;
            }
        }
        Some((l, w))
    }

    /// The axis of a compact defect at `(u, v)`, degrees from u: along a thin rectangle's
    /// long side or round a ring (within 15°), anything elsewhere.
    fn orientation(&self, rng: &mut ChaCha8Rng, u: f64, v: f64) -> f64 {
        if self.legacy || !is_thin(self.g) {
            return rng.gen_range(0.0..180.0);
        }
        let wobble = uniform(rng, [-15.0, 15.0]);
        match self.g.shape {
            PartShape::Ring => v.atan2(u).to_degrees() + 90.0 + wobble,
            _ if self.g.length >= self.g.width => wobble,
            _ => 90.0 + wobble,
        }
    }

    fn propose(&self, rng: &mut ChaCha8Rng, kind: DefectKind, shrink: f64) -> Option<DefectConfig> {
        let t = self.t();
        let ranges = self.ranges;
        let ring = self.g.shape == PartShape::Ring;
        Some(match kind {
            DefectKind::Blob | DefectKind::FlatBlob | DefectKind::Pit => {
                let amp = t * uniform(rng, ranges.peak_layers);
                let flank = if kind == DefectKind::FlatBlob {
                    uniform(rng, ranges.flat_flank)
                } else {
                    1.0
                };
                let (length, width) = self.ellipse_size(rng, amp, flank, shrink, 1.0)?;
                let (u, v) = point_on_top(rng, &self.fp, self.margin)?;
                let angle_deg = wrap_deg(self.orientation(rng, u, v));
                match kind {
                    DefectKind::Blob => DefectConfig::Blob {
                        u,
                        v,
                        length,
                        width,
                        angle_deg,
                        height: amp,
                    },
                    DefectKind::FlatBlob => DefectConfig::FlatBlob {
                        u,
                        v,
                        length,
                        width,
                        angle_deg,
                        height: amp,
                        flank,
                    },
                    _ => DefectConfig::Pit {
                        u,
                        v,
                        length,
                        width,
                        angle_deg,
                        depth: amp,
                    },
                }
            }
            DefectKind::Ridge | DefectKind::Trench => {
                let amp = t * uniform(rng, ranges.peak_layers);
                let (floor, spread, longest, shortest) = if self.legacy {
                    (2.0, 2.0, 24.0, 6.0)
                } else {
                    (1.0, 2.5, 30.0, 4.0)
                };
                let min_w = (3.8 * amp).max(floor);
                let mut width = uniform(rng, [min_w, min_w + spread]);
                if !self.legacy {
                    width = (width * shrink).max(min_w).min(self.max_width());
                    if width < min_w {
                        return None;
                    }
                }
                let mut length = uniform(rng, [(2.0 * width).max(shortest), longest]);
                if !self.legacy {
                    length *= shrink;
                }
                let length = length.min(self.max_along);
                if length < width {
                    return None;
                }
                let (u, v, arc) = if ring {
                    // Along a circular track.
                    let radii = self.g.track_radii();
                    let rho = *radii.get(rng.gen_range(0..radii.len().max(1)))?;
                    let a = rng.gen_range(0.0..std::f64::consts::TAU);
                    (rho * a.cos(), rho * a.sin(), true)
                } else {
                    let (u, v) = point_on_top(rng, &self.fp, self.margin)?;
                    // Along a track: snap across to the nearest track line.
                    let v = self
                        .g
                        .track_centres()
                        .into_iter()
                        .min_by(|a, b| (a - v).abs().total_cmp(&(b - v).abs()))
                        .unwrap_or(v);
                    (u, v, false)
                };
                if kind == DefectKind::Ridge {
                    DefectConfig::Ridge {
                        u,
                        v,
                        length,
                        width,
                        height: amp,
                        arc,
                    }
                } else {
                    DefectConfig::Trench {
                        u,
                        v,
                        length,
                        width,
                        depth: amp,
                        arc,
                    }
                }
            }
            DefectKind::CollapsedEdge => {
                let amp = t * uniform(rng, ranges.peak_layers);
                let floor = if self.legacy { 2.5 } else { 0.8 };
                let min_w = (3.8 * amp).max(floor);
                let mut width = uniform(rng, [min_w, min_w + 2.0]);
                let length = if self.legacy {
                    uniform(rng, [6.0, 16.0])
                } else {
                    uniform(rng, [3.0, 16.0]) * shrink.sqrt()
                };
                if !self.legacy {
                    let cap = 0.95
                        * match self.fp {
                            Footprint::Disk { r } => r / 2.0,
                            _ => self.fp.half_thickness(),
                        };
                    if cap < min_w {
                        return None;
                    }
                    width = width.min(cap);
                }
                DefectConfig::CollapsedEdge {
                    angle_deg: rng.gen_range(0.0..360.0),
                    length: length.min(self.max_along),
                    width,
                    depth: amp,
                    inner: ring && rng.gen_bool(0.4),
                }
            }
            DefectKind::Ripple if ring => {
                // Round the ring's circular track, in the middle of its wall.
                let amp = t * uniform(rng, ranges.ripple_layers);
                let wavelength = uniform(rng, [(11.0 * amp).max(4.0), (11.0 * amp).max(4.0) + 4.0]);
                let Footprint::Annulus { r_in, r_out } = self.fp else {
                    return None;
                };
                let rho = (r_in + r_out) / 2.0;
                let length = uniform(rng, [2.0 * wavelength, 3.0 * wavelength])
                    .min(self.max_along)
                    .min(std::f64::consts::PI * rho);
                let width = uniform(rng, [1.5, 16.0]).min(self.max_width() - 0.1);
                if length < 2.0 * wavelength || width < 1.5 {
                    return None;
                }
                let a = rng.gen_range(0.0..std::f64::consts::TAU);
                DefectConfig::Ripple {
                    u: rho * a.cos(),
                    v: rho * a.sin(),
                    length,
                    width,
                    wavelength,
                    amplitude: amp,
                    phase_deg: rng.gen_range(0.0..360.0),
                    angle_deg: 0.0,
                    arc: true,
                }
            }
            DefectKind::Ripple => {
                let amp = t * uniform(rng, ranges.ripple_layers);
                let wavelength = uniform(rng, [(11.0 * amp).max(4.0), (11.0 * amp).max(4.0) + 4.0]);
                let across = !is_thin(self.g) && chance(rng, ranges.ripple_across);
                let (hu, hv) = self.fp.half_extents();
                let room_v = match self.fp {
                    Footprint::Disk { .. } => hv,
                    _ => hv - self.margin,
                };
                let room_u = hu - self.margin;
                // Along the waves' travel and across it.
                let (room_along, room_across) = if across {
                    (room_v, room_u)
                } else {
                    (room_u, room_v)
                };
                let mut length =
                    uniform(rng, [2.0 * wavelength, 3.0 * wavelength]).min(2.0 * room_along - 0.2);
                let mut width = uniform(rng, [6.0, 16.0]);
                if !self.legacy {
                    width *= shrink;
                }
                width = width.min(2.0 * room_across - 0.2);
                if across {
                    width = width.min(self.max_along);
                } else {
                    length = length.min(self.max_along);
                }
                if length < 2.0 * wavelength || width < 2.0 {
                    return None;
                }
                let (u, v) = point_on_top(rng, &self.fp, self.margin)?;
                let angle_deg = if across { 90.0 } else { 0.0 };
                DefectConfig::Ripple {
                    u,
                    v,
                    length,
                    width,
                    wavelength,
                    amplitude: amp,
                    phase_deg: rng.gen_range(0.0..360.0),
                    angle_deg,
                    arc: false,
                }
            }
            DefectKind::Mixed => {
                let height = t * uniform(rng, ranges.peak_layers);
                let depth = t * uniform(rng, ranges.peak_layers);
                let thin = is_thin(self.g) && !self.legacy;
                let (bl, bw) = self.ellipse_size(rng, height, 1.0, shrink, 0.5)?;
                // Elongated along the pair or across it (along it on a thin top).
                let (bulge_length, bulge_width) = if thin || rng.gen_bool(0.5) {
                    (bl, bw)
                } else {
                    (bw, bl)
                };
                let (mut dl, mut dw) = self.ellipse_size(rng, depth, 1.0, shrink, 0.5)?;
                // Half of them a trench-like dent: across the pair, or along it on a thin top.
                let dent_angle_deg: f64 = if rng.gen_bool(0.5) {
                    let stretch = uniform(rng, [2.0, 4.0]);
                    dl = (dw * stretch).max(dl);
                    dw = (dl / stretch).max((3.5 * depth).max(1.0));
                    if thin { 0.0 } else { 90.0 }
                } else if thin {
                    uniform(rng, [-15.0, 15.0])
                } else {
                    rng.gen_range(0.0..180.0)
                };
                let (sb, cb) = dent_angle_deg.to_radians().sin_cos();
                let dent_along = ((dl / 2.0 * cb).powi(2) + (dw / 2.0 * sb).powi(2)).sqrt();
                let separation = bulge_length / 2.0 + dent_along + uniform(rng, [0.0, 1.5]);
                let (u, v) = point_on_top(rng, &self.fp, self.margin)?;
                let flip = if rng.gen_bool(0.5) { 180.0 } else { 0.0 };
                let angle_deg = if self.legacy || !is_thin(self.g) {
                    rng.gen_range(0.0..360.0)
                } else {
                    self.orientation(rng, u, v) + flip
                };
                DefectConfig::Mixed {
                    u,
                    v,
                    angle_deg: wrap_deg(angle_deg),
                    separation,
                    bulge_length,
                    bulge_width,
                    height,
                    dent_length: dl,
                    dent_width: dw,
                    dent_angle_deg,
                    depth,
                }
            }
        })
    }
}

/// `a` in `[-180, 180)` degrees (a scene accepts `[-360, 360]`).
fn wrap_deg(a: f64) -> f64 {
    (a + 180.0).rem_euclid(360.0) - 180.0
}
