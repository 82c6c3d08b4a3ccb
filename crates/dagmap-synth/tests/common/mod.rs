//! Helpers shared by the synthetic-drive tests.

use dagmap_synth::{SensorConfig, SynthConfig};

/// A short area, one pass of the 32-beam head (a few seconds).
pub fn small() -> SynthConfig {
    let mut c = SynthConfig::default();
    c.highway.length_m = 180.0;
    c.crop.length_m = 100.0;
    c.drive.min_passes = 1;
    c.drive.max_passes = 1;
    c.sensor = SensorConfig::beams_32();
    c
}
