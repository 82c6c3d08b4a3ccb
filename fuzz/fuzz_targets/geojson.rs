//! Fuzz the GeoJSON lane-graph reader: any bytes, no panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = dagmap_graph::LaneGraph::from_geojson_str(text, "fuzz.geojson", &dagmap_graph::AttachOptions::default());
    }
});
