//! The device registers a GigE Vision host writes to configure a scanCONTROL 29xx, and the
//! emulator answers: the interface specification's addresses ("Supplement B", register
//! map) and the two GigE Vision bootstrap registers the SDK touches itself. One list for
//! the profiler's driver and the emulated device.

/// GigE Vision bootstrap: heartbeat timeout, ms (the SDK writes 3000 for its "1000 ms").
pub const HEARTBEAT: u32 = 0x0938;
/// GigE Vision bootstrap: control channel privilege (0x2 control, 0x1 exclusive).
pub const CCP: u32 = 0x0A00;
/// Current transmission mode, bits 31-29: 2-5 the profile of 1280/640/320/160 points,
/// 7 the container (0 and 1 are video).
pub const TRANSMISSION_MODE: u32 = 0xf0f0_0604;
/// Transmission enable, bit 31 (AcquisitionStart / AcquisitionStop).
pub const TRANSMISSION_ENABLE: u32 = 0xf0f0_0614;
/// Idle time, steps of 10 µs in bits 11-0.
pub const IDLE: u32 = 0xf0f0_0800;
/// Rearrangement of the container rows (see [`crate::container`]).
pub const REARRANGEMENT: u32 = 0xf0f0_080c;
/// Shutter (exposure) time, steps of 10 µs in bits 11-0.
pub const SHUTTER: u32 = 0xf0f0_081c;
/// Measuring field, bits 10-0 (0-127).
pub const FIELD: u32 = 0xf0f0_0880;
/// Maintenance; the SDK sets bits 0xC0 at connect.
pub const MAINTENANCE: u32 = 0xf0f0_088c;
/// Base of the per-mode registers: mode `n` at `MODE_CSR + 0x100 n` (maximum image size,
/// unit size, image position `(x << 16) | y`, image size `(w << 16) | h`).
pub const MODE_CSR: u32 = 0xf0e0_0000;
/// The container's image size, `(width << 16) | profiles` (width 0: from the
/// rearrangement).
pub const CONTAINER_SIZE: u32 = MODE_CSR + 0x70C;

/// Points per profile of transmission mode `mode` (2-5); `None` for any other mode.
pub fn points_of_mode(mode: u32) -> Option<u16> {
    match mode {
        2 => Some(1280),
        3 => Some(640),
        4 => Some(320),
        5 => Some(160),
        _ => None,
    }
}

/// The transmission mode of `points` per profile; `None` unless one of the four
/// resolutions.
pub fn mode_of_points(points: u16) -> Option<u32> {
    (2..=5).find(|&m| points_of_mode(m) == Some(points))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn modes_and_resolutions_match() {
        for p in crate::layout::RESOLUTIONS {
            assert_eq!(mode_of_points(p).and_then(points_of_mode), Some(p));
        }
        assert_eq!(mode_of_points(1280), Some(2));
        assert_eq!(mode_of_points(480), None);
        assert_eq!(points_of_mode(7), None);
    }
}
