//! Fuzz the CommonRoad reader and the boundary assembly: any bytes, no panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        if let Ok(map) = dagmap_maps::CommonRoadMap::parse(text, "fuzz.xml") {
            let _ = map.to_lane_graph(&dagmap_maps::CommonRoadOptions::default(), "fuzz.xml");
        }
    }
});
