//! layerguard-scancontrol: the Micro-Epsilon scanCONTROL 29xx profile buffer, bit for bit
//! as the sensor sends it and as the vendor SDK converts it, plus what a host needs around
//! it: host-clock stamps, gap counting, recordings for replay, and the TCP link of the
//! profiler emulator.
//!
//! # The sensor
//!
//! The cell's profiler is a scanCONTROL 2950-50: 160 to 1280 points per profile, up to
//! 2000 profiles/s on small measuring fields (about 190/s on the 50 mm sensor's full
//! field), GigE Vision transport. Per profile the SDK hands over one buffer: per point and
//! reflection (up to four) a 16-byte big-endian record with raw 16-bit X and Z words,
//! `x_mm = (raw − 32768)·0.002`, `z_mm = (raw − 32768)·0.002 + 95` for the 29xx-50
//! (raw Z 0: no reflection), and a 16-byte trailer (profile counter, shutter-open and
//! shutter-close timestamps) overwriting the last 16 bytes of the buffer.
//!
//! # Layout of the crate
//!
//! - [`layout`]: sensor models (scaling per measuring range), profile configurations
//!   (`PROFILE`, `PARTIAL_PROFILE`), [`BufferLayout`] and the one layerguard uses.
//! - [`codec`]: [`decode_into`] / [`decode`] to millimetres exactly as the SDK, and
//!   [`encode_into`] for the emulator; typed [`DecodeError`]s, never a panic.
//! - [`trailer`]: the 16-byte [`Trailer`] (24-bit counter, 1394 cycle-time stamps).
//! - [`clock`]: [`ClockMapper`], sensor clock → host wall clock (acquisition time, not
//!   arrival time).
//! - [`gaps`]: [`GapCounter`], lost profiles from the counter, wrap-around included.
//! - [`recording`]: the recording file format, [`RecordingWriter`] and [`RecordingReader`].
//! - [`protocol`]: the emulator's TCP framing (control channel and buffer stream).
//! - [`client`]: [`EmulatorClient`], a tokio client of that link.
//!
//! # Sources
//!
//! Checked against (none of their code is copied here):
//!
//! - *Interface Specification for scanCONTROL 29xx* ("Supplement B to the scanCONTROL
//!   2900 Manual", `documentation/OpManPartB_scanCONTROL-29xx.html`) and the *scanCONTROL
//!   2900 Quick Reference*, both in the scanCONTROL Linux SDK 1.0.0 as published at
//!   github.com/8F-Software/scanCONTROL-Linux-SDK: the record format (`00` · width ·
//!   intensity · threshold, X, Z, moments; big-endian), the scaling per model, raw 0 = no
//!   reflection, the trailer's word layout and its cycle-time format
//!   (`seconds + cycles/8000 + offset/(8000·3072)`, 128 s period), 2000 profiles/s for the
//!   2950/2960 with the table of rates per measuring field, GigE Vision.
//! - libmescan of the same SDK (`libmescan/src/mescan_basic.c`, LGPL, also at
//!   github.com/EjonesNI/libmescan): `convert_profile_2_values`,
//!   `convert_part_profile_2_values` (partial-profile windows, the `00` check, the
//!   trailer's overwrite), `timestamp_2_time_and_count` (counter from bytes 1–3, shutter
//!   open from bytes 4–7, close from 12–15), `get_scaling_and_offset_by_type`
//!   (29xx-50: 0.002 mm, 95 mm), `check_resolution` (29xx: 160–1280 in steps of 160),
//!   and `LLTDataTypes.h` (`TProfileConfig`, `TScannerType` codes).
//! - The ROS 2 driver github.com/sam-xl/scancontrol (`micro_epsilon_scancontrol_driver/
//!   src/driver.cpp`): runs `PARTIAL_PROFILE` with a data width of 8 from byte 0, and
//!   drops the last `ceil(16 / width)` points as overwritten by the timestamp.
//! - github.com/iirob/microepsilon_scancontrol (`libllt.h`, `libmescan.h`,
//!   `LLTDataTypes.h`): `Timestamp2TimeAndCount` on the last 16 bytes of a
//!   `resolution × 64` buffer. The Windows `LLT.dll` also offers
//!   `Timestamp2CmmTriggerAndInCounter` for bytes 8–11, which this crate exposes raw.
//!
//! Not taken over: the SDK's `PURE_PROFILE`/`QUARTER_PROFILE` (host-side repackings in
//! the Windows DLL; libmescan converts them from the full 64-byte layout) and the
//! container mode (rearranged fields, many profiles per frame).
//!
//! # Example: the emulator link
//!
//! ```no_run
//! # async fn demo() -> Result<(), Box<dyn std::error::Error>> {
//! use layerguard_scancontrol::{ClockMapper, ClockParams, EmulatorClient, GapCounter, Reflection, decode_into};
//! let mut sensor = EmulatorClient::connect(("127.0.0.1", layerguard_scancontrol::protocol::DEFAULT_PORT)).await?;
//! let status = sensor.set_points(1280).await?;
//! sensor.set_rate(2000.0).await?;
//! sensor.start().await?;
//! // The emulator says how long after the shutter closes a buffer leaves it.
//! let latency = std::time::Duration::from_micros(status.latency_us.into());
//! let mut clock = ClockMapper::new(ClockParams::default().sensor_latency(latency).check()?);
//! let (mut gaps, mut points) = (GapCounter::new(), Vec::new());
//! loop {
//!     let received = sensor.next_profile().await?;
//!     match decode_into(&status.layout, Reflection::FIRST, &received.buffer, &mut points) {
//!         Ok(trailer) => {
//!             gaps.observe(trailer.profile_counter());
//!             let stamp = clock.map(&trailer, received.arrival_ns);
//!             // publish `points` stamped `stamp.acquisition_ns`
//!         }
//!         Err(_garbled) => { /* drop and count */ }
//!     }
//! }
//! # }
//! ```

pub mod client;
pub mod clock;
pub mod codec;
pub mod container;
pub mod gaps;
pub mod layout;
pub mod protocol;
pub mod recording;
pub mod registers;
pub mod timing;
pub mod trailer;
pub mod transmission;

pub use client::{ClientError, EmulatorClient, ReceivedProfile};
pub use clock::{ClockMapper, ClockParams, Stamp, ValidClockParams};
pub use codec::{
    DecodeError, DecodedProfile, EncodeError, PointMm, RawRecord, decode, decode_into, encode_into,
};
pub use container::{ContainerError, ContainerLayout};
pub use gaps::{CounterStep, GapCounter};
pub use layout::{
    BufferLayout, LayoutError, PartialProfile, ProfileConfig, Reflection, SensorModel,
};
pub use recording::{Record, RecordingError, RecordingReader, RecordingWriter};
pub use timing::{RateError, Timing};
pub use trailer::{CycleTime, Trailer, TrailerError};
pub use transmission::Transmission;

/// Host wall-clock time, ns since the UNIX epoch (0 if the clock reads before 1970).
pub fn host_now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}
