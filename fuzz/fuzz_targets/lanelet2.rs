//! Fuzz the Lanelet2 reader and the boundary assembly: any bytes, no panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        if let Ok(map) = dagmap_maps::Lanelet2Map::parse(text, "fuzz.osm") {
            let _ = map.to_lane_graph(&dagmap_maps::AssembleOptions::default(), "fuzz.osm");
        }
    }
});
