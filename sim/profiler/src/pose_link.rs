//! The robot emulator's sim link, and the short history of TCP poses it feeds.
//!
//! The robot emulator streams, over TCP (default `127.0.0.1:5999`), one line per
//! millisecond:
//!
//! ```text
//! POSE <t_ns> <x> <y> <z> <qw> <qx> <qy> <qz> <moving 0|1> <laser_on 0|1> <laser_power 0..1>
//! END <t_ns>
//! ```
//!
//! `t_ns`: host wall clock, ns since the UNIX epoch; the pose is the TCP's in the
//! workpiece frame (`T_T^W`, mm, unit quaternion w x y z); `END` when the path is done.
//! The process fields (moving, laser on, laser power) are checked but not used: the
//! profiler's own laser is always on.
//!
//! [`PoseTrack::pose_at`] interpolates the pose of any instant between two samples
//! (translation linear, rotation slerp) and refuses to guess otherwise:
//! - between two samples farther apart than `max_sample_gap` (samples lost, or the link was
//!   down): **stale**;
//! - after the newest sample: **not yet** while the link is up (the sample is on its way),
//!   **stale** once it is down — except after `END` on a live link, when the robot stands
//!   at its last pose and that pose holds;
//! - before the oldest kept sample (2 s of history): stale.
//!
//! A dropped link is retried every `reconnect` until shutdown.

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::Mutex;
use std::time::Duration;

use layerguard_geometry::pose::{interpolate, quaternion_from_wxyz};
use layerguard_geometry::{Isometry3, Translation3};
use thiserror::Error;
use tokio::io::{AsyncBufReadExt, AsyncReadExt, BufReader};
use tokio::net::TcpStream;
use tokio::sync::watch;
use tracing::{info, warn};

/// Longest line accepted from the robot emulator.
const MAX_LINE: usize = 512;
/// Pause after draining the link: at 1 kHz lines, 2 ms gathers two or three per read.
const READ_PACING: Duration = Duration::from_millis(2);
/// History kept, ns.
const HISTORY_NS: u64 = 2_000_000_000;

/// One timed TCP pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseSample {
    /// Host wall clock, ns since the UNIX epoch.
    pub t_ns: u64,
    /// `T_T^W`, mm.
    pub tcp: Isometry3<f64>,
}

/// One line of the sim link.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LinkLine {
    /// `POSE`: a timed TCP pose.
    Pose(PoseSample),
    /// `END`: the path is done, at this host time (ns since the UNIX epoch).
    End(u64),
}

/// A line that is not `POSE …` or `END …`.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("sim link line {line:?}: {reason}")]
pub struct LineError {
    /// The line (at most its first 80 characters).
    pub line: String,
    /// What is wrong with it.
    pub reason: String,
}

/// Parses one line (without or with its newline).
pub fn parse_line(line: &str) -> Result<LinkLine, LineError> {
    let bad = |reason: String| LineError {
        line: line.chars().take(80).collect(),
        reason,
    };
    let mut it = line.split_ascii_whitespace();
    let word = it.next().unwrap_or("");
    let fields: Vec<&str> = it.collect();
    let t_ns = |s: &str| {
        s.parse::<u64>()
            .map_err(|e| bad(format!("time {s:?}: {e}")))
    };
    let num = |s: &str| match s.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(bad(format!("{s:?} is not a finite number"))),
    };
    let flag = |s: &str| match s {
        "0" | "1" => Ok(()),
        _ => Err(bad(format!("flag {s:?} is not 0 or 1"))),
    };
    match (word, fields.len()) {
        ("POSE", 11) => {
            let t = t_ns(fields[0])?;
            let v: Vec<f64> = fields[1..8]
                .iter()
                .map(|s| num(s))
                .collect::<Result<_, _>>()?;
            flag(fields[8])?;
            flag(fields[9])?;
            let power = num(fields[10])?;
            if !(0.0..=1.0).contains(&power) {
                return Err(bad(format!("laser power {power} is outside [0, 1]")));
            }
            let rotation =
                quaternion_from_wxyz([v[3], v[4], v[5], v[6]]).map_err(|e| bad(e.to_string()))?;
            Ok(LinkLine::Pose(PoseSample {
                t_ns: t,
                tcp: Isometry3::from_parts(Translation3::new(v[0], v[1], v[2]), rotation),
            }))
        }
        ("END", 1) => Ok(LinkLine::End(t_ns(fields[0])?)),
        ("POSE", n) => Err(bad(format!("POSE with {n} fields (expected 11)"))),
        ("END", n) => Err(bad(format!("END with {n} fields (expected 1)"))),
        (w, _) => Err(bad(format!("unknown line type {w:?}"))),
    }
}

/// What the track knows about one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PoseAt {
    /// The TCP pose at that instant, `T_T^W`, mm.
    Pose(Isometry3<f64>),
    /// Newer than every sample while the link is up: wait for the next one.
    NotYet,
    /// No trustworthy pose for this instant: acquire nothing.
    Stale,
}

#[derive(Debug, Default)]
struct TrackState {
    samples: VecDeque<PoseSample>,
    ended: bool,
    connected: bool,
}

/// The recent TCP poses, shared between the link task and the acquisition loop.
#[derive(Debug)]
pub struct PoseTrack {
    state: Mutex<TrackState>,
    max_gap_ns: u64,
}

impl PoseTrack {
    /// An empty track; instants between samples farther apart than `max_sample_gap` are
    /// stale.
    pub fn new(max_sample_gap: Duration) -> Self {
        PoseTrack {
            state: Mutex::new(TrackState::default()),
            max_gap_ns: u64::try_from(max_sample_gap.as_nanos()).unwrap_or(u64::MAX),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, TrackState> {
        // A panic elsewhere while holding the lock leaves plain data behind: keep going.
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Adds a sample; `false` (and nothing added) unless it is newer than the last one.
    pub fn push(&self, sample: PoseSample) -> bool {
        let mut s = self.lock();
        if s.samples
            .back()
            .is_some_and(|last| sample.t_ns <= last.t_ns)
        {
            return false;
        }
        s.ended = false;
        s.samples.push_back(sample);
        while s
            .samples
            .front()
            .is_some_and(|f| f.t_ns + HISTORY_NS < sample.t_ns)
        {
            s.samples.pop_front();
        }
        true
    }

    /// The path is done: the robot holds its last pose.
    pub fn end(&self) {
        self.lock().ended = true;
    }

    /// Records whether the link is up; a drop also clears `END`.
    pub fn set_connected(&self, connected: bool) {
        let mut s = self.lock();
        s.connected = connected;
        if !connected {
            s.ended = false;
        }
    }

    /// The TCP pose at host time `t_ns` (see the module docs for the rules).
    pub fn pose_at(&self, t_ns: u64) -> PoseAt {
        let s = self.lock();
        let i = s.samples.partition_point(|p| p.t_ns <= t_ns);
        if i == 0 {
            return PoseAt::Stale;
        }
        let a = s.samples[i - 1];
        if a.t_ns == t_ns {
            return PoseAt::Pose(a.tcp);
        }
        match s.samples.get(i) {
            Some(b) if b.t_ns - a.t_ns > self.max_gap_ns => PoseAt::Stale,
            Some(b) => {
                let f = (t_ns - a.t_ns) as f64 / (b.t_ns - a.t_ns) as f64;
                PoseAt::Pose(interpolate(&a.tcp, &b.tcp, f))
            }
            None if s.connected && s.ended => PoseAt::Pose(a.tcp),
            None if s.connected => PoseAt::NotYet,
            None => PoseAt::Stale,
        }
    }
}

/// Keeps the link to the robot emulator up until `shutdown` turns true, feeding `track`.
pub async fn run_link(
    addr: String,
    reconnect: Duration,
    track: Arc<PoseTrack>,
    mut shutdown: watch::Receiver<bool>,
) {
    let mut warned_refused = false;
    loop {
        if *shutdown.borrow() {
            return;
        }
        let connected = tokio::select! {
            _ = shutdown.changed() => return,
            c = TcpStream::connect(&addr) => c,
        };
        match connected {
            Ok(stream) => {
                warned_refused = false;
                info!("Connected to the robot emulator's sim link at {addr}.");
                track.set_connected(true);
                let outcome = tokio::select! {
                    _ = shutdown.changed() => None,
                    r = read_lines(stream, &track) => Some(r),
                };
                track.set_connected(false);
                match outcome {
                    None => return,
                    Some(Ok(())) => warn!(
                        "The robot emulator closed the sim link; profiles pause until it is back."
                    ),
                    Some(Err(e)) => warn!(
                        "The sim link to the robot emulator failed ({e}); profiles pause until it is back."
                    ),
                }
            }
            Err(e) if !warned_refused => {
                warned_refused = true;
                warn!(
                    "Cannot reach the robot emulator at {addr} ({e}); retrying every {reconnect:?}."
                );
            }
            Err(_) => {}
        }
        tokio::select! {
            _ = shutdown.changed() => return,
            _ = tokio::time::sleep(reconnect) => {}
        }
    }
}

/// Reads lines until the peer closes; bad lines are skipped and counted in the log.
async fn read_lines(stream: TcpStream, track: &PoseTrack) -> std::io::Result<()> {
    let mut reader = BufReader::new(stream);
    let mut buf = Vec::with_capacity(MAX_LINE);
    let mut skipped = 0u64;
    loop {
        buf.clear();
        let n = (&mut reader)
            .take(MAX_LINE as u64)
            .read_until(b'\n', &mut buf)
            .await?;
        if n == 0 {
            return Ok(());
        }
        if buf.last() != Some(&b'\n') {
            if n == MAX_LINE {
                return Err(std::io::Error::new(
                    std::io::ErrorKind::InvalidData,
                    "line longer than 512 bytes",
                ));
            }
            return Ok(()); // closed in the middle of a line
        }
        let parsed = std::str::from_utf8(&buf)
            .map_err(|e| LineError {
                line: String::from_utf8_lossy(&buf).into_owned(),
                reason: e.to_string(),
            })
            .and_then(parse_line);
        if reader.buffer().is_empty() {
            // Everything received is parsed: let the next lines gather in the socket
            // rather than waking for each one (the acquisition looks poses up 6 ms late).
            tokio::time::sleep(READ_PACING).await;
        }
        let accepted = match parsed {
            Ok(LinkLine::Pose(p)) => track.push(p),
            Ok(LinkLine::End(_)) => {
                track.end();
                true
            }
            Err(e) => {
                if skipped.is_power_of_two() || skipped == 0 {
                    warn!(
                        "Skipping a sim link line ({e}); {} skipped so far.",
                        skipped + 1
                    );
                }
                false
            }
        };
        if !accepted {
            skipped += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use layerguard_geometry::{UnitQuaternion, Vector3};

    fn sample(t_ns: u64, x: f64) -> PoseSample {
        PoseSample {
            t_ns,
            tcp: Isometry3::translation(x, 0.0, 10.0),
        }
    }

    #[test]
    fn lines_parse_and_garbage_is_refused() {
        let l = parse_line("POSE 1780000000000000000 1.5 -2 10 0.7071067811865476 0 0 0.7071067811865476 1 0 0.25\n")
            .unwrap();
        match l {
            LinkLine::Pose(p) => {
                assert_eq!(p.t_ns, 1_780_000_000_000_000_000);
                assert_eq!(p.tcp.translation.vector, Vector3::new(1.5, -2.0, 10.0));
                let q = UnitQuaternion::from_axis_angle(
                    &Vector3::z_axis(),
                    std::f64::consts::FRAC_PI_2,
                );
                assert!(p.tcp.rotation.angle_to(&q) < 1e-9);
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(parse_line("END 42"), Ok(LinkLine::End(42)));
        for bad in [
            "",
            "POSE 1 2 3",
            "POSE -1 0 0 0 1 0 0 0 0 0 0",
            "POSE 1 0 0 0 2 0 0 0 0 0 0",
            "POSE 1 NaN 0 0 1 0 0 0 0 0 0",
            "POSE 1 0 0 0 1 0 0 0 2 0 0",
            "POSE 1 0 0 0 1 0 0 0 0 0 1.5",
            "END",
            "HELLO 1",
        ] {
            assert!(parse_line(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn poses_are_interpolated_and_never_guessed() {
        let track = PoseTrack::new(Duration::from_millis(5));
        track.set_connected(true);
        assert_eq!(track.pose_at(100), PoseAt::Stale, "no samples");
        for k in 0..10 {
            assert!(track.push(sample(1_000_000 * k, k as f64)));
        }
        assert!(!track.push(sample(5_000_000, 0.0)), "out of order");
        match track.pose_at(2_250_000) {
            PoseAt::Pose(p) => assert!((p.translation.x - 2.25).abs() < 1e-12),
            other => panic!("{other:?}"),
        }
        assert_eq!(track.pose_at(9_000_000), PoseAt::Pose(sample(0, 9.0).tcp));
        assert_eq!(track.pose_at(9_500_000), PoseAt::NotYet);
        // A gap of 10 ms between samples: the instants inside it are stale.
        track.push(sample(19_000_000, 19.0));
        assert_eq!(track.pose_at(12_000_000), PoseAt::Stale);
        // END on a live link holds the last pose; a dropped link makes it stale.
        track.end();
        assert_eq!(track.pose_at(30_000_000), PoseAt::Pose(sample(0, 19.0).tcp));
        track.set_connected(false);
        assert_eq!(track.pose_at(30_000_000), PoseAt::Stale);
        assert!(
            matches!(track.pose_at(3_500_000), PoseAt::Pose(_)),
            "old samples still serve old instants"
        );
    }
}
