//! A model file of any text: an error or a model, never a panic.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = layerguard_classify::ModelFile::from_json(text, "fuzz");
    }
});
