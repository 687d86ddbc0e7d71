//! layerguard-wire: every message that crosses Zenoh, every key expression, and the only
//! `encode`/`decode`.
//!
//! Layout:
//! - [`keys`]: the key expressions `layerguard/<cell>/...`, built by functions only, and the
//!   typed [`Topic`]s of the data flow.
//! - [`msg`]: the message types of the data flow, each with a [`msg::Header`] (acquisition
//!   timestamp in wall-clock ns since the UNIX epoch, and a per-publisher sequence number).
//! - [`codec`]: [`encode`]/[`decode`]: a 3-byte envelope (protocol version, message kind) and
//!   a postcard body. Bad bytes give a [`DecodeError`], never a panic.
//! - [`time`]: the one clock ([`now_ns`]) and UTC civil dates.
//! - [`points`]: point arrays packed as little-endian `f32` inside `serde_bytes` buffers
//!   (about 4x faster to encode and decode than a serde `Vec<f32>`).
//!
//! postcard, not bincode: bincode is discontinued (its 3.0.0 is a compile error and every
//! version is flagged unmaintained, RUSTSEC-2025-0141); postcard's wire format is stable and
//! documented.

pub mod codec;
pub mod keys;
pub mod msg;
pub mod points;
pub mod time;

pub use codec::{DecodeError, Message, PROTOCOL_VERSION, decode, encode};
pub use keys::{CellError, CellId, Topic};
pub use nalgebra;
pub use time::now_ns;
