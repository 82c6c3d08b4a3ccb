//! Fuzz the raster sidecar reader: any bytes, a checked grid or a typed error, no panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = dagmap_geom::RasterSidecar::parse(data, std::path::Path::new("fuzz.png.json"));
});
