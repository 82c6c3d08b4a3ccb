//! Fuzz the trajectory CSV reader: any text, a trajectory or a typed error, no panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        if let Ok(t) = dagmap_cloud::Trajectory::parse_csv(text, std::path::Path::new("fuzz.csv")) {
            // A parsed trajectory must answer pose queries without panicking.
            for p in t.poses.iter().take(4) {
                let _ = t.pose_at(p.t + 0.5);
            }
        }
    }
});
