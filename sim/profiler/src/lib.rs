//! layerguard-sim-profiler: an emulated scanCONTROL 2950-50 laser line profiler.
//!
//! It ray-casts the laser line onto a synthetic build (`layerguard-synth` scene file) from
//! the sensor pose the emulated robot really has at each acquisition instant, and streams
//! each profile in the sensor's own buffer layout (`layerguard-scancontrol`): raw X/Z
//! words, the profile counter, and shutter timestamps from a sensor clock of its own that
//! counts from power-up and wraps every 128 s. Up to 1280 points at up to
//! 2000 profiles/s, in real time.
//!
//! Around it:
//! - the robot's pose comes from the robot emulator's sim link (`POSE … / END …` lines at
//!   1 kHz, [`pose_link`]); each profile uses the pose interpolated at its acquisition
//!   instant, and **no profile is acquired from a stale pose**: while the link is down,
//!   or between samples farther apart than `robot.max_sample_gap_ms`, the emulator
//!   acquires nothing (the counter does not advance, the sensor clock runs on); a dropped
//!   link is retried every `robot.reconnect_ms`;
//! - the host side is a GigE Vision device ([`gige`]: GVCP, a GenICam XML, GVSP, the
//!   scanCONTROL's registers and rules), as a real sensor is, and also speaks the
//!   emulator's own TCP link of [`layerguard_scancontrol::protocol`] (`HELLO`, `QUERY`,
//!   `SET_POINTS`, `SET_RATE`, `START`, `STOP`, `PROFILE` frames), kept for the tests that
//!   run without root; one controlling client at a time over both; a client that goes
//!   away stops the stream.
//!
//! Layout:
//! - [`config`]: [`EmulatorConfig`], the TOML file (`profiler-emulator.toml` is the
//!   commented example).
//! - [`gige`]: the GigE Vision device.
//! - [`pose_link`]: the sim link's lines, [`pose_link::PoseTrack`] and its reconnecting task.
//! - [`sensor`]: [`sensor::EmulatedSensor`], one profile from a pose (synchronous core).
//! - [`server`]: [`Emulator`], the link server and the paced acquisition thread.
//!
//! Timing: acquisition instants follow `t₀ + k / rate` on the host wall clock (the clock
//! of the whole pipeline); a profile leaves `latency` (default 6 ms) after its shutter
//! closed, which gives the 1 kHz pose stream time to deliver the samples around it, and
//! the status frame reports that latency so that the host's clock mapping takes it off.
//! At high rates the profiles due within 4 ms leave together, and the pose link is read
//! every 2 ms: fewer wake-ups keep the emulator under a quarter of a core at
//! 2000 × 1280 (see `examples/bench_stream.rs`).

pub mod config;
pub mod gige;
pub mod pose_link;
pub mod sensor;
pub mod server;

pub use config::EmulatorConfig;
pub use server::{Emulator, RunStats};

/// Why the emulator cannot start or run.
#[derive(Debug, thiserror::Error)]
pub enum EmulatorError {
    /// The configuration is invalid (what is wrong).
    #[error("emulator config: {0}")]
    Config(String),
    /// The scene or its scanner parameters are unusable.
    #[error("scene: {0}")]
    Scene(#[from] layerguard_synth::SynthError),
    /// The sensor's buffer layout is invalid.
    #[error("sensor layout: {0}")]
    Layout(#[from] layerguard_scancontrol::LayoutError),
    /// A socket or file operation failed.
    #[error("I/O: {0}")]
    Io(#[from] std::io::Error),
}
