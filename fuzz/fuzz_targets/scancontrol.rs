//! scanCONTROL bytes: the emulator link's frames, a profile buffer of each layout, and a
//! recording file.
#![no_main]
use layerguard_scancontrol::protocol::parse_frame;
use layerguard_scancontrol::{BufferLayout, RecordingReader, Reflection, SensorModel, decode};

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = parse_frame(data);
    for points in [160u16, 320, 640, 1280] {
        if let Ok(layout) = BufferLayout::layerguard(SensorModel::Sc29xx50, points) {
            let _ = decode(&layout, Reflection::FIRST, data);
        }
    }
    if let Ok(mut reader) = RecordingReader::new(data) {
        let mut buffer = Vec::new();
        while let Ok(Some(_)) = reader.read_into(&mut buffer) {}
    }
});
