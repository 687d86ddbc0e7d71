//! scanCONTROL bytes: the emulator link's frames, a profile buffer of each layout, a
//! container row (GigE Vision container transmission), and a recording file.
#![no_main]
use layerguard_scancontrol::protocol::parse_frame;
use layerguard_scancontrol::{
    BufferLayout, ContainerLayout, RecordingReader, Reflection, SensorModel, decode,
};

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = parse_frame(data);
    for points in [160u16, 320, 640, 1280] {
        if let Ok(layout) = BufferLayout::layerguard(SensorModel::Sc29xx50, points) {
            let _ = decode(&layout, Reflection::FIRST, data);
        }
        if let Ok(c) = ContainerLayout::layerguard(SensorModel::Sc29xx50, points) {
            let mut out = Vec::new();
            let _ = c.decode_row_into(Reflection::FIRST, data, &mut out);
        }
    }
    // Any rearrangement register value the first four bytes name, on the rest.
    if let Some((head, rest)) = data.split_first_chunk::<4>()
        && let Ok(c) = ContainerLayout::new(SensorModel::Sc29xx50, u32::from_be_bytes(*head))
    {
        let mut out = Vec::new();
        let _ = c.decode_row_into(Reflection::FIRST, rest, &mut out);
    }
    if let Ok(mut reader) = RecordingReader::new(data) {
        let mut buffer = Vec::new();
        while let Ok(Some(_)) = reader.read_into(&mut buffer) {}
    }
});
