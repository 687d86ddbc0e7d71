//! A PCD file of any bytes (ascii, binary, binary_compressed, whose LZF decoder this covers):
//! an error or a cloud, never a panic, and memory bounded by the input (a declared size is
//! not trusted).
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = layerguard_cloud::pcd::parse(data);
});
