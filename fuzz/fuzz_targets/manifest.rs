//! Fuzz the dataset manifest reader: any text, a validated manifest (plain crop ids, paths
//! inside the dataset) or a typed error, no panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = dagmap_synth::Manifest::parse(text, std::path::Path::new("fuzz/manifest.json"));
    }
});
