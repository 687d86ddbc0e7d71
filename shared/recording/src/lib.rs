//! layerguard-recording: MCAP recordings of a cell's bus, written by `layerguard record` and
//! read back by `layerguard replay`.
//!
//! Layout:
//! - [`writer`]: [`Recorder`], one message at a time into chunked, LZ4-compressed MCAP files,
//!   split by size or time; each chunk closed within a second, so a killed recorder leaves a
//!   file readable up to its last chunk.
//! - [`reader`]: [`Playback`], the recorded bus messages of a file in order, also from a file
//!   a killed recorder left.
//!
//! Every message gets two channels' worth of records:
//! - on the channel named by its Zenoh key (`layerguard/<cell>/cloud/segmented`), its bytes
//!   exactly as they crossed the bus (message encoding [`OWN_ENCODING`], no schema): what
//!   replay publishes again;
//! - where it has one, its ROS 2 form on `/layerguard/<cell>/...` (`cdr`, schema `ros2msg`):
//!   what Foxglove, Lichtblick and the Python `mcap-ros2-support` and `rosbags` readers show.

pub mod reader;
pub mod writer;

pub use reader::{Playback, ReadError, Recorded};
pub use writer::{RecordError, RecordOptions, Recorder, Stats};

/// The message encoding of the channels that hold the bus's own bytes: the
/// `layerguard-wire` envelope (protocol version, message kind) and a postcard body.
pub const OWN_ENCODING: &str = "layerguard-wire";
