//! The footprint of a part's top in part coordinates `(u, v)`: a rectangle with square or
//! rounded corners (blocks and walls), a disk (cylinders) or an annulus (rings); and where a
//! line crosses it, for the ray caster.
//!
//! The rectangle, the disk and the outer disk of the annulus are convex, so a line crosses
//! them in one interval; the annulus's hole splits that interval in up to two
//! ([`Spans`]).

/// The footprint of the part's top, in part coordinates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Footprint {
    /// `|u| <= hu`, `|v| <= hv`, the corners rounded with radius `rc` in
    /// `[0, min(hu, hv)]`.
    Rect { hu: f64, hv: f64, rc: f64 },
    /// `u² + v² <= r²`.
    Disk { r: f64 },
    /// `r_in² <= u² + v² <= r_out²`.
    Annulus { r_in: f64, r_out: f64 },
}

/// Up to two μ-intervals of a line on a footprint, in increasing order.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct Spans {
    n: usize,
    spans: [(f64, f64); 2],
}

impl Spans {
    fn one(lo: f64, hi: f64) -> Self {
        Self {
            n: 1,
            spans: [(lo, hi), (0.0, 0.0)],
        }
    }

    fn push(&mut self, lo: f64, hi: f64) {
        if lo <= hi && self.n < 2 {
            self.spans[self.n] = (lo, hi);
            self.n += 1;
        }
    }

    /// The intervals.
    #[inline]
    pub(crate) fn as_slice(&self) -> &[(f64, f64)] {
        &self.spans[..self.n]
    }

    /// The first interval, if any.
    #[inline]
    pub(crate) fn first(&self) -> Option<(f64, f64)> {
        self.as_slice().first().copied()
    }
}

impl Footprint {
    /// Distance from `(u, v)` in to the border (negative outside; exact inside).
    #[inline]
    pub(crate) fn inward_distance(&self, u: f64, v: f64) -> f64 {
        match *self {
            Self::Rect { hu, hv, rc } => {
                if rc > 0.0 {
                    let (qu, qv) = (u.abs() - (hu - rc), v.abs() - (hv - rc));
                    if qu > 0.0 && qv > 0.0 {
                        return rc - qu.hypot(qv);
                    }
                }
                (hu - u.abs()).min(hv - v.abs())
            }
            Self::Disk { r } => r - (u * u + v * v).sqrt(),
            Self::Annulus { r_in, r_out } => {
                let rho = (u * u + v * v).sqrt();
                (r_out - rho).min(rho - r_in)
            }
        }
    }

    /// True when `(u, v)` is on the top.
    #[inline]
    pub(crate) fn contains(&self, u: f64, v: f64) -> bool {
        match *self {
            Self::Rect { hu, hv, rc } => {
                let (au, av) = (u.abs(), v.abs());
                if au > hu || av > hv {
                    return false;
                }
                let (qu, qv) = (au - (hu - rc), av - (hv - rc));
                qu <= 0.0 || qv <= 0.0 || qu * qu + qv * qv <= rc * rc
            }
            Self::Disk { r } => u * u + v * v <= r * r,
            Self::Annulus { r_in, r_out } => {
                let r2 = u * u + v * v;
                r2 >= r_in * r_in && r2 <= r_out * r_out
            }
        }
    }

    /// Half the length of the top along the tracks at `v` (of its outer outline: a ring's
    /// hole is inside it), if the line `v` crosses it.
    pub(crate) fn half_u_at(&self, v: f64) -> Option<f64> {
        match *self {
            Self::Rect { hu, hv, rc } => {
                let av = v.abs();
                (av <= hv).then(|| {
                    let q = av - (hv - rc);
                    if q <= 0.0 {
                        hu
                    } else {
                        hu - rc + (rc * rc - q * q).max(0.0).sqrt()
                    }
                })
            }
            Self::Disk { r } | Self::Annulus { r_out: r, .. } => {
                (v.abs() <= r).then(|| (r * r - v * v).sqrt())
            }
        }
    }

    /// Half-sizes of its bounding box along u and v.
    pub(crate) fn half_extents(&self) -> (f64, f64) {
        match *self {
            Self::Rect { hu, hv, .. } => (hu, hv),
            Self::Disk { r } | Self::Annulus { r_out: r, .. } => (r, r),
        }
    }

    /// Half the narrowest size of the top: what a roll-off band or a collapsed edge may reach
    /// in before it meets the other side.
    pub(crate) fn half_thickness(&self) -> f64 {
        match *self {
            Self::Rect { hu, hv, .. } => hu.min(hv),
            Self::Disk { r } => r,
            Self::Annulus { r_in, r_out } => (r_out - r_in) / 2.0,
        }
    }

    /// The μ-intervals where the 2-D line `(au, av) + μ (du, dv)` is on the footprint, within
    /// `[lo, hi]`.
    #[inline]
    pub(crate) fn spans(&self, au: f64, av: f64, du: f64, dv: f64, lo: f64, hi: f64) -> Spans {
        match *self {
            Self::Rect { hu, hv, rc } => {
                let Some((mut a, mut b)) =
                    slab(au, du, hu, lo, hi).and_then(|(l, h)| slab(av, dv, hv, l, h))
                else {
                    return Spans::default();
                };
                if rc > 0.0 {
                    // Entering or leaving through a corner's square: the true border there is
                    // the corner's arc. Inside that square the line can only reach the rest of
                    // the top through the arc's disk (the square's inner sides lie in it).
                    let (cu, cv) = (hu - rc, hv - rc);
                    let corner = |m: f64| {
                        let (pu, pv) = (au + m * du, av + m * dv);
                        (pu.abs() > cu && pv.abs() > cv)
                            .then(|| circle(au, av, du, dv, cu.copysign(pu), cv.copysign(pv), rc))
                    };
                    if let Some(hit) = corner(a) {
                        match hit {
                            Some((t0, t1)) if t1 >= a => a = a.max(t0),
                            _ => return Spans::default(),
                        }
                    }
                    if let Some(hit) = corner(b) {
                        match hit {
                            Some((t0, t1)) if t0 <= b => b = b.min(t1),
                            _ => return Spans::default(),
                        }
                    }
                    if a > b {
                        return Spans::default();
                    }
                }
                Spans::one(a, b)
            }
            Self::Disk { r } => match circle(au, av, du, dv, 0.0, 0.0, r) {
                Some((t0, t1)) if t0.max(lo) <= t1.min(hi) => Spans::one(t0.max(lo), t1.min(hi)),
                _ => Spans::default(),
            },
            Self::Annulus { r_in, r_out } => {
                let (a, b) = match circle(au, av, du, dv, 0.0, 0.0, r_out) {
                    Some((t0, t1)) if t0.max(lo) <= t1.min(hi) => (t0.max(lo), t1.min(hi)),
                    _ => return Spans::default(),
                };
                match circle(au, av, du, dv, 0.0, 0.0, r_in) {
                    Some((c, d)) if c < b && d > a => {
                        let mut out = Spans::default();
                        if c > a {
                            out.push(a, c);
                        }
                        if d < b {
                            out.push(d, b);
                        }
                        out
                    }
                    _ => Spans::one(a, b),
                }
            }
        }
    }
}

/// μ-interval where `a + μ d` lies in `[-h, h]`, clipped to `[lo, hi]`.
#[inline]
pub(crate) fn slab(a: f64, d: f64, h: f64, lo: f64, hi: f64) -> Option<(f64, f64)> {
    if d == 0.0 {
        return (a.abs() <= h).then_some((lo, hi));
    }
    let inv = 1.0 / d;
    let (t0, t1) = ((-h - a) * inv, (h - a) * inv);
    let (t0, t1) = if t0 < t1 { (t0, t1) } else { (t1, t0) };
    let (lo, hi) = (lo.max(t0), hi.min(t1));
    (lo <= hi).then_some((lo, hi))
}

/// The μ-interval (unclipped) where the line `(au, av) + μ (du, dv)` is inside the circle of
/// radius `r` about `(cu, cv)`.
#[inline]
fn circle(au: f64, av: f64, du: f64, dv: f64, cu: f64, cv: f64, r: f64) -> Option<(f64, f64)> {
    let (pu, pv) = (au - cu, av - cv);
    let qa = du * du + dv * dv;
    let qc = pu * pu + pv * pv - r * r;
    if qa == 0.0 {
        return (qc <= 0.0).then_some((f64::NEG_INFINITY, f64::INFINITY));
    }
    let qb = pu * du + pv * dv;
    let disc = qb * qb - qa * qc;
    if disc.is_nan() || disc < 0.0 {
        return None;
    }
    let root = disc.sqrt();
    Some(((-qb - root) / qa, (-qb + root) / qa))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn footprints() -> [Footprint; 5] {
        [
            Footprint::Rect {
                hu: 20.0,
                hv: 12.0,
                rc: 0.0,
            },
            Footprint::Rect {
                hu: 20.0,
                hv: 12.0,
                rc: 5.0,
            },
            Footprint::Rect {
                hu: 15.0,
                hv: 1.5,
                rc: 1.5,
            },
            Footprint::Disk { r: 14.0 },
            Footprint::Annulus {
                r_in: 9.0,
                r_out: 14.0,
            },
        ]
    }

    #[test]
    fn spans_agree_with_sampling_the_footprint() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        for fp in footprints() {
            for _ in 0..400 {
                let (au, av) = (rng.gen_range(-30.0..30.0), rng.gen_range(-30.0..30.0));
                let a: f64 = rng.gen_range(0.0..std::f64::consts::TAU);
                let (du, dv) = (a.cos(), a.sin());
                let spans = fp.spans(au, av, du, dv, 0.0, 60.0);
                let inside_spans = |m: f64| {
                    spans
                        .as_slice()
                        .iter()
                        .any(|&(l, h)| m >= l - 1e-9 && m <= h + 1e-9)
                };
                let mut m = 0.0;
                while m <= 60.0 {
                    let (u, v) = (au + m * du, av + m * dv);
                    // Away from the border by a hair, the two must agree.
                    if fp.inward_distance(u, v).abs() > 1e-6 {
                        assert_eq!(
                            fp.contains(u, v),
                            inside_spans(m),
                            "{fp:?} line ({au}, {av}) + m ({du}, {dv}) at m = {m}: {spans:?}"
                        );
                    }
                    m += 0.01;
                }
            }
        }
    }

    #[test]
    fn rounded_corners_cut_the_corner_and_keep_the_sides() {
        let fp = Footprint::Rect {
            hu: 20.0,
            hv: 12.0,
            rc: 5.0,
        };
        // The square corner is off the top; the arc's midpoint is on its border.
        assert!(!fp.contains(19.9, 11.9));
        let d = 5.0 / std::f64::consts::SQRT_2;
        assert!(fp.inward_distance(15.0 + d, 7.0 + d).abs() < 1e-12);
        assert!((fp.inward_distance(15.0 + 2.0 * d, 7.0 + 2.0 * d) + 5.0).abs() < 1e-12);
        // The straight sides are where they were.
        assert!((fp.inward_distance(0.0, 11.0) - 1.0).abs() < 1e-12);
        assert_eq!(fp.half_u_at(0.0), Some(20.0));
        assert_eq!(fp.half_u_at(7.0), Some(20.0));
        assert!((fp.half_u_at(12.0).expect("on the top") - 15.0).abs() < 1e-12);
        assert_eq!(fp.half_u_at(12.1), None);
        // A wall with fully round ends.
        let wall = Footprint::Rect {
            hu: 15.0,
            hv: 1.5,
            rc: 1.5,
        };
        assert!(wall.contains(15.0, 0.0) && !wall.contains(14.9, 1.4));
        assert!((wall.inward_distance(13.5, 0.0) - 1.5).abs() < 1e-12);
    }

    #[test]
    fn a_ring_has_a_hole() {
        let fp = Footprint::Annulus {
            r_in: 9.0,
            r_out: 14.0,
        };
        assert!(!fp.contains(0.0, 0.0) && !fp.contains(8.9, 0.0) && fp.contains(0.0, -9.1));
        assert!(!fp.contains(10.0, 10.0) && fp.contains(8.0, 8.0));
        assert!((fp.inward_distance(0.0, 11.5) - 2.5).abs() < 1e-12);
        assert!((fp.inward_distance(0.0, 0.0) + 9.0).abs() < 1e-12);
        assert_eq!(fp.half_thickness(), 2.5);
        // A line through the centre crosses the ring twice.
        let spans = fp.spans(-20.0, 0.0, 1.0, 0.0, 0.0, 40.0);
        assert_eq!(spans.as_slice(), &[(6.0, 11.0), (29.0, 34.0)]);
        // Starting inside the hole, one crossing.
        assert_eq!(
            fp.spans(0.0, 0.0, 1.0, 0.0, 0.0, 40.0).as_slice(),
            &[(9.0, 14.0)]
        );
    }
}
