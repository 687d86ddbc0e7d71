//! Analysis windows: how the workpiece-frame stream is cut into clouds to analyse.
//!
//! Two modes:
//! - `timer` (the paper's subprocess handler): every `period_s`, what arrived since the last
//!   window becomes a window.
//! - `track`: windows by travelled track length, `length_mm` long, a new one every
//!   `length_mm - overlap_mm`; a profile belongs to every window its odometer falls in. A
//!   defect shorter than the overlap along the track is therefore whole in at least one
//!   window, wherever the boundaries fall.
//!
//! A window knows the profiles it holds (organised cloud) and whether a chunk was missing
//! while it was filling (sequence gap): an incomplete window is never reported as if it were
//! whole.

use layerguard_wire::msg::ProfileSpan;
use nalgebra::Point3;
use serde::Deserialize;

/// Window mode.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "lowercase", tag = "mode")]
pub enum WindowMode {
    /// The paper's timer.
    Timer {
        /// Period, s (the paper uses 1–3 s).
        period_s: f64,
    },
    /// By travelled track length, with overlap.
    Track {
        /// Window length along the track, mm.
        length_mm: f64,
        /// Overlap of consecutive windows, mm (must be less than the length).
        overlap_mm: f64,
        /// A window still open this long after its last profile is closed anyway, s (the
        /// robot stopped or the layer ended).
        idle_close_s: f64,
    },
}

impl Default for WindowMode {
    fn default() -> Self {
        Self::Timer { period_s: 1.0 }
    }
}

/// A window configuration that failed its check.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("invalid window setting: {0}")]
pub struct WindowError(String);

/// WindowMode that passed [`WindowMode::check`].
pub type ValidWindowMode = layerguard_params::Valid<WindowMode>;

impl WindowMode {
    /// Validates the mode.
    pub fn check(self) -> Result<ValidWindowMode, WindowError> {
        match &self {
            Self::Timer { period_s } if !(period_s.is_finite() && *period_s > 0.0) => {
                Err(WindowError(format!("period_s = {period_s} must be > 0")))
            }
            Self::Track {
                length_mm,
                overlap_mm,
                idle_close_s,
            } => {
                if !(length_mm.is_finite() && *length_mm > 0.0) {
                    Err(WindowError(format!("length_mm = {length_mm} must be > 0")))
                } else if !(overlap_mm.is_finite() && *overlap_mm >= 0.0 && overlap_mm < length_mm)
                {
                    Err(WindowError(format!(
                        "overlap_mm = {overlap_mm} must be in [0, length_mm)"
                    )))
                } else if !(idle_close_s.is_finite() && *idle_close_s > 0.0) {
                    Err(WindowError(format!(
                        "idle_close_s = {idle_close_s} must be > 0"
                    )))
                } else {
                    Ok(layerguard_params::Valid::checked(self))
                }
            }
            Self::Timer { .. } => Ok(layerguard_params::Valid::checked(self)),
        }
    }
}

/// One analysis window, organised by profile.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Window {
    /// Window number.
    pub id: u64,
    /// Points, profile after profile.
    pub points: Vec<Point3<f32>>,
    /// Where each profile starts in `points`, with its stamp and odometer.
    pub profiles: Vec<ProfileSpan>,
    /// True if a chunk was missing while the window filled.
    pub incomplete: bool,
}

impl Window {
    fn push_profile(&mut self, span: &ProfileSpan, pts: &[Point3<f32>]) {
        self.profiles.push(ProfileSpan {
            offset: self.points.len() as u32,
            ..*span
        });
        self.points.extend_from_slice(pts);
    }

    /// Acquisition time of the oldest and newest profile, ns.
    pub fn stamps(&self) -> (u64, u64) {
        (
            self.profiles.first().map_or(0, |p| p.stamp_ns),
            self.profiles.last().map_or(0, |p| p.stamp_ns),
        )
    }

    /// The first and last point of the newest profile that has at least two: where the
    /// laser line was when the window closed.
    pub fn leading_edge(&self) -> Option<[Point3<f32>; 2]> {
        let n = self.points.len();
        let mut end = n;
        for p in self.profiles.iter().rev() {
            let start = (p.offset as usize).min(end);
            if end - start >= 2 {
                return Some([self.points[start], self.points[end - 1]]);
            }
            end = start;
        }
        None
    }

    /// Odometer at the first and last profile, mm.
    pub fn odometer(&self) -> [f64; 2] {
        [
            self.profiles.first().map_or(0.0, |p| p.odometer_mm),
            self.profiles.last().map_or(0.0, |p| p.odometer_mm),
        ]
    }
}

struct Open {
    window: Window,
    /// Track mode: odometer range `[start, end)`.
    range: (f64, f64),
}

/// Cuts the stream into windows.
pub struct Windower {
    mode: ValidWindowMode,
    open: Vec<Open>,
    next_id: u64,
    /// Timer mode: when the current window started (host ns).
    timer_started: Option<u64>,
    /// Track mode: index of the next window to open.
    next_track_index: i64,
    last_seq: Option<u64>,
    last_arrival: u64,
    /// Track mode: the last accepted odometer.
    last_odometer: Option<f64>,
    /// Profiles refused for their odometer (not finite, or an impossible jump).
    pub rejected_profiles: u64,
}

/// The farthest an odometer may move between two profiles, mm: a TCP at 1 m/s for 10 s
/// (the profiler sends hundreds of profiles a second). A profile beyond it is refused: one
/// absurd value (`1e300`) would otherwise open windows for ever or leave every later one
/// behind.
pub const MAX_ODOMETER_STEP_MM: f64 = 10_000.0;

impl Windower {
    /// A windower in `mode` (checked).
    pub fn new(mode: ValidWindowMode) -> Self {
        Self {
            mode,
            open: Vec::new(),
            next_id: 0,
            timer_started: None,
            next_track_index: 0,
            last_seq: None,
            last_arrival: 0,
            last_odometer: None,
            rejected_profiles: 0,
        }
    }

    /// Adds one chunk (`seq` its sequence number, `now_ns` the arrival time); returns the
    /// windows this closes.
    pub fn push(
        &mut self,
        seq: u64,
        profiles: &[ProfileSpan],
        points: &[Point3<f32>],
        now_ns: u64,
    ) -> Vec<Window> {
        let gap = self
            .last_seq
            .is_some_and(|last| seq != last.wrapping_add(1));
        self.last_seq = Some(seq);
        self.last_arrival = now_ns;
        if gap {
            for o in &mut self.open {
                o.window.incomplete = true;
            }
        }
        let mut closed = Vec::new();
        let n = points.len() as u32;
        for (i, span) in profiles.iter().enumerate() {
            let end = profiles.get(i + 1).map_or(n, |s| s.offset).min(n);
            let start = span.offset.min(end);
            let pts = &points[start as usize..end as usize];
            match *self.mode {
                WindowMode::Timer { .. } => {
                    if self.open.is_empty() {
                        let window = self.fresh();
                        self.open.push(Open {
                            window,
                            range: (0.0, 0.0),
                        });
                        self.timer_started.get_or_insert(now_ns);
                    }
                    self.open[0].window.push_profile(span, pts);
                }
                WindowMode::Track {
                    length_mm,
                    overlap_mm,
                    ..
                } => {
                    let step = length_mm - overlap_mm;
                    let odo = span.odometer_mm;
                    let plausible = odo.is_finite()
                        && self
                            .last_odometer
                            .map_or(odo.abs() <= MAX_ODOMETER_STEP_MM * 1e3, |last| {
                                (odo - last).abs() <= MAX_ODOMETER_STEP_MM
                            });
                    if !plausible {
                        self.rejected_profiles += 1;
                        continue;
                    }
                    self.last_odometer = Some(odo);
                    // Close windows this profile has passed.
                    let (done, keep): (Vec<Open>, Vec<Open>) = std::mem::take(&mut self.open)
                        .into_iter()
                        .partition(|o| odo >= o.range.1);
                    self.open = keep;
                    closed.extend(done.into_iter().map(|o| o.window));
                    // Open every window whose range starts at or before this profile, from
                    // the first that still reaches it (a jump skips the windows in between).
                    let first = ((odo - length_mm) / step).floor() as i64 + 1;
                    self.next_track_index = self.next_track_index.max(first);
                    while (self.next_track_index as f64) * step <= odo {
                        let s = self.next_track_index as f64 * step;
                        self.next_track_index += 1;
                        if s + length_mm > odo {
                            let w = self.fresh();
                            self.open.push(Open {
                                window: w,
                                range: (s, s + length_mm),
                            });
                        }
                    }
                    for o in &mut self.open {
                        if odo >= o.range.0 && odo < o.range.1 {
                            o.window.push_profile(span, pts);
                        }
                    }
                }
            }
        }
        closed
    }

    /// Closes windows on time: the timer's period, or track windows idle too long.
    pub fn tick(&mut self, now_ns: u64) -> Vec<Window> {
        match *self.mode {
            WindowMode::Timer { period_s } => {
                let due = self
                    .timer_started
                    .is_some_and(|t0| now_ns.saturating_sub(t0) as f64 >= period_s * 1e9);
                if !due {
                    return Vec::new();
                }
                // The timer keeps its rhythm: the next period starts now, window or not.
                self.timer_started = Some(now_ns);
                self.open
                    .drain(..)
                    .map(|o| o.window)
                    .filter(|w| !w.profiles.is_empty())
                    .collect()
            }
            WindowMode::Track { idle_close_s, .. } => {
                if self.open.is_empty()
                    || (now_ns.saturating_sub(self.last_arrival) as f64) < idle_close_s * 1e9
                {
                    return Vec::new();
                }
                self.open
                    .drain(..)
                    .map(|o| o.window)
                    .filter(|w| !w.profiles.is_empty())
                    .collect()
            }
        }
    }

    fn fresh(&mut self) -> Window {
        let id = self.next_id;
        self.next_id += 1;
        Window {
            id,
            ..Window::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    /// A track-mode windower (`idle_close_s` 1 s).
    fn track(length_mm: f64, overlap_mm: f64) -> Windower {
        let mode = WindowMode::Track {
            length_mm,
            overlap_mm,
            idle_close_s: 1.0,
        }
        .check()
        .expect("valid");
        Windower::new(mode)
    }

    /// Each of the `n` points of [`chunk`]s from 0 mm (x = 0, 0.1, …) is in some window.
    fn assert_every_point_kept(closed: &[Window], n: usize) {
        for i in 0..n {
            let x = (i as f64 * 0.1) as f32;
            assert!(
                closed
                    .iter()
                    .any(|win| win.points.iter().any(|p| (p.x - x).abs() < 1e-4)),
                "lost {x}"
            );
        }
    }

    /// One profile per 0.1 mm of track, one point per profile at x = odometer.
    fn chunk(from_mm: f64, n: usize) -> (Vec<ProfileSpan>, Vec<Point3<f32>>) {
        let spans = (0..n)
            .map(|i| ProfileSpan {
                offset: i as u32,
                stamp_ns: i as u64,
                odometer_mm: from_mm + i as f64 * 0.1,
            })
            .collect();
        let pts = (0..n)
            .map(|i| Point3::new((from_mm + i as f64 * 0.1) as f32, 0.0, 0.0))
            .collect();
        (spans, pts)
    }

    #[test]
    fn timer_windows_take_what_arrived_in_the_period() {
        let mut w = Windower::new(WindowMode::Timer { period_s: 1.0 }.check().expect("valid"));
        let (s, p) = chunk(0.0, 10);
        assert!(w.push(0, &s, &p, 0).is_empty());
        assert!(w.tick(S / 2).is_empty());
        let (s2, p2) = chunk(1.0, 10);
        w.push(1, &s2, &p2, S / 2);
        let out = w.tick(S);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].points.len(), 20);
        assert!(!out[0].incomplete);
        assert_eq!(out[0].profiles[10].offset, 10);
    }

    #[test]
    fn a_defect_on_a_boundary_is_whole_in_one_window() {
        // Windows of 25 mm with 10 mm overlap: boundaries every 15 mm. A 6 mm defect
        // straddling the boundary at 25 mm (22..28 mm) must be whole in some window.
        let mut w = track(25.0, 10.0);
        let mut closed = Vec::new();
        for c in 0..10u64 {
            let (s, p) = chunk(c as f64 * 10.0, 100);
            closed.extend(w.push(c, &s, &p, c));
        }
        closed.extend(w.tick(10 * S));
        let whole = closed.iter().any(|win| {
            let xs: Vec<f32> = win.points.iter().map(|p| p.x).collect();
            xs.iter().any(|&x| x <= 22.0) && xs.iter().any(|&x| x >= 27.9)
        });
        assert!(whole, "no window holds 22..28 mm");
        // Every point is in at least one window, none is lost.
        assert_every_point_kept(&closed, 1000);
        // Windows are at most 25 mm long.
        for win in &closed {
            let [a, b] = win.odometer();
            assert!(b - a < 25.0 + 1e-9);
        }
    }

    #[test]
    fn an_absurd_odometer_is_refused_and_windowing_goes_on() {
        // One profile at 1e300 mm (or NaN) used to open windows for ever (a pegged worker).
        let mut w = track(25.0, 5.0);
        let mut closed = Vec::new();
        let (s, p) = chunk(0.0, 100);
        closed.extend(w.push(0, &s, &p, 0));
        for (seq, bad) in [(1, 1e300), (2, f64::NAN), (3, -1e300), (4, 1e6)] {
            let (mut s, p) = chunk(10.0, 1);
            s[0].odometer_mm = bad;
            closed.extend(w.push(seq, &s, &p, seq));
        }
        assert_eq!(w.rejected_profiles, 4);
        for c in 1..10u64 {
            let (s, p) = chunk(c as f64 * 10.0, 100);
            closed.extend(w.push(c + 4, &s, &p, c));
        }
        closed.extend(w.tick(10 * S));
        assert!(closed.len() >= 4, "{} windows", closed.len());
        // Every good point is in a window.
        assert_every_point_kept(&closed, 1000);
        assert!(closed.iter().all(|win| win.profiles.len() <= 250 + 1));
    }

    #[test]
    fn a_large_jump_skips_the_windows_in_between_at_once() {
        let mut w = track(12.0, 6.0);
        let (s, p) = chunk(0.0, 10);
        w.push(0, &s, &p, 0);
        // 9 m further on (a long travel move): the windows it opens are the two holding it.
        let (s, p) = chunk(9000.0, 10);
        let closed = w.push(1, &s, &p, 1);
        assert_eq!(closed.len(), 1, "the window at the start closes");
        let open = w.tick(10 * S);
        assert_eq!(open.len(), 2, "{open:?}");
        assert!(open.iter().all(|win| win.odometer()[0] >= 9000.0 - 1e-9));
        assert_eq!(w.rejected_profiles, 0);
    }

    #[test]
    fn a_sequence_gap_marks_the_open_window_incomplete() {
        let mut w = Windower::new(WindowMode::Timer { period_s: 1.0 }.check().expect("valid"));
        let (s, p) = chunk(0.0, 5);
        w.push(0, &s, &p, 0);
        w.push(2, &s, &p, 1); // chunk 1 never arrived
        let out = w.tick(2 * S);
        assert!(out[0].incomplete);
    }

    #[test]
    fn the_leading_edge_is_the_newest_profile_with_two_points() {
        let (spans, pts) = chunk(0.0, 3);
        let mut w = Windower::new(WindowMode::Timer { period_s: 1.0 }.check().expect("valid"));
        w.push(0, &spans, &pts, 0);
        // A last profile of one point only: the edge is the one before... which has one
        // point too in this chunk, so build one with two.
        let two = [ProfileSpan {
            offset: 0,
            stamp_ns: 9,
            odometer_mm: 1.0,
        }];
        w.push(
            1,
            &two,
            &[Point3::new(1.0, -5.0, 0.0), Point3::new(1.0, 5.0, 0.0)],
            0,
        );
        let win = w.tick(2 * S).pop().expect("window");
        let [a, b] = win.leading_edge().expect("edge");
        assert_eq!((a.y, b.y), (-5.0, 5.0));
    }

    #[test]
    fn bad_settings_are_refused() {
        assert!(WindowMode::Timer { period_s: 0.0 }.check().is_err());
        assert!(
            WindowMode::Track {
                length_mm: 10.0,
                overlap_mm: 10.0,
                idle_close_s: 1.0
            }
            .check()
            .is_err()
        );
    }
}
