//! Configuration of synthetic worlds, scans and datasets: plain structs with public fields,
//! `Default` and serde, validated before use.

use crate::error::{Result, config_err};
use dagmap_geom::CropConfig;
use serde::{Deserialize, Serialize};

/// Road-marking conventions.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum MarkingStyle {
    /// US (MUTCD): dashes 3 m (10 ft), gaps 9 m (30 ft).
    #[default]
    Us,
    /// European (German RMS): dashes 6 m, gaps 12 m.
    European,
}

impl MarkingStyle {
    /// Dash and gap lengths (metres).
    pub fn dash_gap_m(self) -> (f64, f64) {
        match self {
            MarkingStyle::Us => (3.0, 9.0),
            MarkingStyle::European => (6.0, 12.0),
        }
    }
}

/// Procedural highways.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct HighwayConfig {
    /// Fewest lanes per direction (default 2).
    pub min_lanes: u32,
    /// Most lanes per direction (default 6).
    pub max_lanes: u32,
    /// Narrowest lane (metres, default 3.5).
    pub min_lane_width_m: f64,
    /// Widest lane (metres, default 3.75).
    pub max_lane_width_m: f64,
    /// Length of road generated (metres, default 520: a 400 m crop plus 60 m of lead on each
    /// side, so the sensor sees the whole crop).
    pub length_m: f64,
    /// Smallest radius of the circular pieces (metres, default 700).
    pub min_radius_m: f64,
    /// Paved shoulder outside the edge lines (metres, default 2.5).
    pub shoulder_m: f64,
    /// Median width between the carriageways (metres, default 6; the opposite carriageway is
    /// drawn with probability `opposite_carriageway`).
    pub median_m: f64,
    /// Probability that the opposite carriageway is present (default 0.5).
    pub opposite_carriageway: f64,
    /// Marking style; `None` picks US or European at random per area.
    pub style: Option<MarkingStyle>,
    /// Width of painted lines (metres): drawn uniformly in this range (default 0.10-0.15).
    pub line_width_m: (f64, f64),
    /// Share of the paint that is worn (default 0.3): worn strokes are dimmer and patchy.
    pub worn_share: f64,
    /// Share of boundaries with a stretch of old, ground-off paint beside them (default 0.15).
    pub repainted_share: f64,
    /// Events every this many metres of the crop window, forks and merges in turn (ours, for
    /// long surveys: `dagmap synth --survey`); `None` (default): one fork-type and one
    /// merge-type event per area, as the crops of a dataset have.
    pub event_spacing_m: Option<f64>,
    /// Share of the events drawn sharp (default 0, session 28): an 8-20 m taper that leaves its
    /// line at once (`t (2 - t)` instead of smoothstep) and a ramp that leaves at 1.7-4 degrees
    /// on a 60-120 m radius, so the lines part within a few metres of the event point, as on
    /// the real maps' exits (`tools/event_visibility.py`). The others keep the 40-60 m gore
    /// tapers whose lines part 8-10 m after it.
    pub sharp_events: f64,
}

impl Default for HighwayConfig {
    fn default() -> Self {
        Self {
            min_lanes: 2,
            max_lanes: 6,
            min_lane_width_m: 3.5,
            max_lane_width_m: 3.75,
            length_m: 520.0,
            min_radius_m: 700.0,
            shoulder_m: 2.5,
            median_m: 6.0,
            opposite_carriageway: 0.5,
            style: None,
            line_width_m: (0.10, 0.15),
            worn_share: 0.3,
            repainted_share: 0.15,
            event_spacing_m: None,
            sharp_events: 0.0,
        }
    }
}

impl HighwayConfig {
    /// Check ranges; errors name the field.
    pub fn validate(&self) -> Result<()> {
        if self.min_lanes == 0 {
            return Err(config_err(
                "highway.min_lanes",
                "a highway needs at least one lane per direction",
            ));
        }
        if self.min_lanes > self.max_lanes || self.max_lanes > 8 {
            return Err(config_err(
                "highway.max_lanes",
                format!(
                    "need min_lanes <= max_lanes <= 8, got {} and {}",
                    self.min_lanes, self.max_lanes
                ),
            ));
        }
        let w = (self.min_lane_width_m, self.max_lane_width_m);
        if !(w.0 > 2.0 && w.0 <= w.1 && w.1 < 6.0) {
            return Err(config_err(
                "highway.min_lane_width_m",
                format!("lane widths must satisfy 2 < min <= max < 6 m, got {w:?}"),
            ));
        }
        if let Some(d) = self.event_spacing_m
            && !(d.is_finite() && d >= 250.0)
        {
            return Err(config_err(
                "highway.event_spacing_m",
                format!("must be at least 250 m (an exit and its ramp need room), got {d}"),
            ));
        }
        if !(self.length_m >= 100.0 && self.length_m <= 20_000.0) {
            return Err(config_err(
                "highway.length_m",
                format!("must be within 100..=20000 m, got {}", self.length_m),
            ));
        }
        if self.min_radius_m.is_nan() || self.min_radius_m < 100.0 {
            return Err(config_err(
                "highway.min_radius_m",
                format!("must be at least 100 m, got {}", self.min_radius_m),
            ));
        }
        if !(self.shoulder_m >= 0.0 && self.median_m >= 1.0) {
            return Err(config_err(
                "highway.shoulder_m",
                "shoulder must be >= 0 m and median >= 1 m",
            ));
        }
        let lw = self.line_width_m;
        if !(lw.0 > 0.0 && lw.0 <= lw.1 && lw.1 <= 0.5) {
            return Err(config_err(
                "highway.line_width_m",
                format!("need 0 < min <= max <= 0.5 m, got {lw:?}"),
            ));
        }
        for (f, v) in [
            ("highway.opposite_carriageway", self.opposite_carriageway),
            ("highway.worn_share", self.worn_share),
            ("highway.repainted_share", self.repainted_share),
            ("highway.sharp_events", self.sharp_events),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(config_err(f, format!("a probability, got {v}")));
            }
        }
        Ok(())
    }
}

/// The spinning multi-beam LiDAR.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SensorConfig {
    /// Number of beams (32, 64 or 128; default 64).
    pub beams: u32,
    /// Highest beam elevation (degrees, default +2: an HDL-64-like head).
    pub max_elevation_deg: f64,
    /// Lowest beam elevation (degrees, default -24.8).
    pub min_elevation_deg: f64,
    /// Firings per revolution per beam (default 1800: 0.2 degrees at 10 Hz).
    pub azimuth_steps: u32,
    /// Revolutions per second (default 10).
    pub rate_hz: f64,
    /// Height of the sensor above the road (metres, default 2.0).
    pub mount_height_m: f64,
    /// Farthest return (metres, default 120).
    pub max_range_m: f64,
    /// Nearest return (metres, default 3: closer is the vehicle itself).
    pub min_range_m: f64,
    /// Range noise, one standard deviation (metres, default 0.02).
    pub range_noise_m: f64,
}

impl Default for SensorConfig {
    fn default() -> Self {
        Self {
            beams: 64,
            max_elevation_deg: 2.0,
            min_elevation_deg: -24.8,
            azimuth_steps: 1800,
            rate_hz: 10.0,
            mount_height_m: 2.0,
            max_range_m: 120.0,
            min_range_m: 3.0,
            range_noise_m: 0.02,
        }
    }
}

impl SensorConfig {
    /// A 32-beam head (VLP-32-like: +15 to -25 degrees).
    pub fn beams_32() -> Self {
        Self {
            beams: 32,
            max_elevation_deg: 15.0,
            min_elevation_deg: -25.0,
            ..Self::default()
        }
    }

    /// A 128-beam head (OS-128-like: +22.5 to -22.5 degrees, 2048 firings).
    pub fn beams_128() -> Self {
        Self {
            beams: 128,
            max_elevation_deg: 22.5,
            min_elevation_deg: -22.5,
            azimuth_steps: 2048,
            ..Self::default()
        }
    }

    /// Check ranges.
    pub fn validate(&self) -> Result<()> {
        if !(1..=256).contains(&self.beams) {
            return Err(config_err(
                "sensor.beams",
                format!("must be 1..=256, got {}", self.beams),
            ));
        }
        if !(self.min_elevation_deg < self.max_elevation_deg
            && self.min_elevation_deg > -89.0
            && self.max_elevation_deg < 89.0
            && self.min_elevation_deg < 0.0)
        {
            return Err(config_err(
                "sensor.min_elevation_deg",
                "need -89 < min < max < 89 degrees with min below the horizon",
            ));
        }
        if !(16..=8192).contains(&self.azimuth_steps) {
            return Err(config_err("sensor.azimuth_steps", "must be 16..=8192"));
        }
        if !(self.rate_hz > 0.0 && self.rate_hz <= 50.0) {
            return Err(config_err("sensor.rate_hz", "must be in (0, 50]"));
        }
        if !(self.mount_height_m > 0.2 && self.mount_height_m < 10.0) {
            return Err(config_err(
                "sensor.mount_height_m",
                "must be in (0.2, 10) m",
            ));
        }
        if !(self.min_range_m >= 0.0 && self.min_range_m < self.max_range_m) {
            return Err(config_err(
                "sensor.max_range_m",
                "need 0 <= min_range_m < max_range_m",
            ));
        }
        if !(self.range_noise_m >= 0.0 && self.range_noise_m < 1.0) {
            return Err(config_err("sensor.range_noise_m", "must be in [0, 1) m"));
        }
        Ok(())
    }

    /// Beam elevations (radians), evenly spaced.
    pub fn elevations(&self) -> Vec<f64> {
        let n = self.beams.max(1);
        (0..n)
            .map(|b| {
                let f = if n == 1 {
                    0.0
                } else {
                    f64::from(b) / f64::from(n - 1)
                };
                (self.min_elevation_deg + f * (self.max_elevation_deg - self.min_elevation_deg))
                    .to_radians()
            })
            .collect()
    }
}

/// The mapping drive: passes along lanes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DriveConfig {
    /// Fewest passes (default 1).
    pub min_passes: u32,
    /// Most passes (default 4).
    pub max_passes: u32,
    /// Slowest speed (m/s, default 20).
    pub min_speed: f64,
    /// Fastest speed (m/s, default 30).
    pub max_speed: f64,
    /// Pose error between passes: a constant offset per pass, one standard deviation
    /// (metres, default 0.03 horizontally; 0.02 vertically).
    pub pass_offset_m: f64,
    /// Drift along a pass: amplitude of a slow wander (metres, default 0.02).
    pub drift_m: f64,
    /// Keep one sweep in every `n`, `n` drawn per pass in this range (default `(1, 1)`: every
    /// sweep). Sparse scans as a sensor log or a fast single pass gives them (issue 24): at
    /// 25 m/s and `n = 10` the sweeps are 25 m apart, and the rings of each leave gaps.
    pub sweep_stride: (u32, u32),
}

impl Default for DriveConfig {
    fn default() -> Self {
        Self {
            min_passes: 1,
            max_passes: 4,
            min_speed: 20.0,
            max_speed: 30.0,
            pass_offset_m: 0.03,
            drift_m: 0.02,
            sweep_stride: (1, 1),
        }
    }
}

impl DriveConfig {
    /// Check ranges.
    pub fn validate(&self) -> Result<()> {
        if self.min_passes == 0 || self.min_passes > self.max_passes || self.max_passes > 16 {
            return Err(config_err(
                "drive.min_passes",
                format!(
                    "need 1 <= min_passes <= max_passes <= 16, got {} and {}",
                    self.min_passes, self.max_passes
                ),
            ));
        }
        if !(self.min_speed > 0.0 && self.min_speed <= self.max_speed && self.max_speed < 80.0) {
            return Err(config_err(
                "drive.min_speed",
                "need 0 < min_speed <= max_speed < 80 m/s",
            ));
        }
        if !(self.pass_offset_m >= 0.0 && self.drift_m >= 0.0) {
            return Err(config_err("drive.pass_offset_m", "must be >= 0"));
        }
        let (a, b) = self.sweep_stride;
        if !(1 <= a && a <= b && b <= 100) {
            return Err(config_err(
                "drive.sweep_stride",
                format!("need 1 <= min <= max <= 100, got ({a}, {b})"),
            ));
        }
        Ok(())
    }
}

/// How intensity is made (on Argoverse 2's 0-255 scale).
///
/// `intensity = 255 * reflectivity * min(1, (reference_range / range) ^ range_exponent)
/// * cos(incidence) ^ incidence_exponent * (1 + noise * N(0, 1))`, rounded and clamped. The
/// defaults are calibrated so that a synthetic crop matches the real Argoverse 2 figures
/// (asphalt about 6-7, paint median about 17; see `paint_statistics` and its test).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct IntensityModel {
    /// Reflectivity of average asphalt.
    pub asphalt: f64,
    /// Reflectivity of fresh paint.
    pub paint: f64,
    /// Reflectivity of grass and soil off the road.
    pub vegetation: f64,
    /// Reflectivity of vehicles.
    pub vehicle: f64,
    /// Reflectivity of concrete barriers.
    pub barrier: f64,
    /// Range up to which there is no range falloff (metres).
    pub reference_range_m: f64,
    /// Exponent of the range falloff beyond it.
    pub range_exponent: f64,
    /// Exponent of the cosine of the incidence angle.
    pub incidence_exponent: f64,
    /// Relative noise per return (one standard deviation).
    pub noise: f64,
    /// Sensor gain: every intensity is multiplied by a factor drawn per area in this range
    /// (default `(1, 1)`). Heads and their calibrations differ (issue 24).
    pub gain: (f64, f64),
    /// Per-beam calibration: each beam's intensity is multiplied by `1 + beam_gain_sd * N(0,
    /// 1)`, drawn per area (default 0; real heads show beam-to-beam stripes).
    pub beam_gain_sd: f64,
}

impl Default for IntensityModel {
    fn default() -> Self {
        Self {
            asphalt: 0.08,
            paint: 0.8,
            vegetation: 0.09,
            vehicle: 0.12,
            barrier: 0.15,
            reference_range_m: 6.0,
            range_exponent: 1.2,
            incidence_exponent: 0.6,
            noise: 0.25,
            gain: (1.0, 1.0),
            beam_gain_sd: 0.0,
        }
    }
}

/// Other traffic (occluders: their returns stand above the road, their shadows are gaps).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TrafficConfig {
    /// Vehicles per lane and kilometre (default 8).
    pub vehicles_per_lane_km: f64,
    /// Share of trucks (default 0.2).
    pub truck_share: f64,
}

impl Default for TrafficConfig {
    fn default() -> Self {
        Self {
            vehicles_per_lane_km: 8.0,
            truck_share: 0.2,
        }
    }
}

/// Roadside clutter (issue 24): what real scans hold beside the road and our highways did not.
/// Off by default (`share = 0`). Where an area has it, each side of the road gets, beyond the
/// outermost pavement: a curb (a brighter edge: the returns of its face) and a concrete
/// sidewalk with joints; parked vehicles on the shoulder; poles; trees and bushes; building
/// faces. None of it is a lane boundary; all of it is paint-free texture, edges and walls that
/// run along the road, the hard negatives of a real street.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RoadsideConfig {
    /// Share of areas that get roadside clutter (default 0).
    pub share: f64,
    /// Sidewalk width (metres), drawn per area and side (default 1.5-4).
    pub sidewalk_width_m: (f64, f64),
    /// Sidewalk reflectivity (concrete), drawn per area (default 0.12-0.3).
    pub sidewalk_reflectivity: (f64, f64),
    /// Parked vehicles per side and kilometre (default 40).
    pub parked_per_km: f64,
    /// Poles per side and kilometre (default 25).
    pub poles_per_km: f64,
    /// Trees and bushes per side and kilometre (default 30).
    pub trees_per_km: f64,
    /// Share of each side's length with a building face (default 0.5).
    pub building_share: f64,
    /// Distance of building faces beyond the sidewalk (metres, default 0.5-10).
    pub building_setback_m: (f64, f64),
    /// Reflectivity of building faces, drawn per building (default 0.15-0.5).
    pub building_reflectivity: (f64, f64),
}

impl Default for RoadsideConfig {
    fn default() -> Self {
        Self {
            share: 0.0,
            sidewalk_width_m: (1.5, 4.0),
            sidewalk_reflectivity: (0.12, 0.3),
            parked_per_km: 40.0,
            poles_per_km: 25.0,
            trees_per_km: 30.0,
            building_share: 0.5,
            building_setback_m: (0.5, 10.0),
            building_reflectivity: (0.15, 0.5),
        }
    }
}

impl RoadsideConfig {
    /// Check ranges; errors name the field.
    pub fn validate(&self) -> Result<()> {
        for (f, v) in [
            ("roadside.share", self.share),
            ("roadside.building_share", self.building_share),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(config_err(f, format!("a probability, got {v}")));
            }
        }
        for (f, (a, b), hi) in [
            ("roadside.sidewalk_width_m", self.sidewalk_width_m, 20.0),
            (
                "roadside.sidewalk_reflectivity",
                self.sidewalk_reflectivity,
                1.0,
            ),
            ("roadside.building_setback_m", self.building_setback_m, 60.0),
            (
                "roadside.building_reflectivity",
                self.building_reflectivity,
                1.0,
            ),
        ] {
            if !(a >= 0.0 && a <= b && b <= hi) {
                return Err(config_err(
                    f,
                    format!("need 0 <= min <= max <= {hi}, got ({a}, {b})"),
                ));
            }
        }
        for (f, v) in [
            ("roadside.parked_per_km", self.parked_per_km),
            ("roadside.poles_per_km", self.poles_per_km),
            ("roadside.trees_per_km", self.trees_per_km),
        ] {
            if !(0.0..=1000.0).contains(&v) {
                return Err(config_err(f, format!("must be in 0..=1000, got {v}")));
            }
        }
        Ok(())
    }
}

/// Everything about one synthetic area.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(default)]
pub struct SynthConfig {
    /// The procedural road.
    pub highway: HighwayConfig,
    /// The sensor.
    pub sensor: SensorConfig,
    /// The drive.
    pub drive: DriveConfig,
    /// Intensity.
    pub intensity: IntensityModel,
    /// Traffic.
    pub traffic: TrafficConfig,
    /// Roadside clutter (off by default).
    pub roadside: RoadsideConfig,
    /// Cut each crop's ground truth to observed road: the parts of boundaries within 2 m of a
    /// return (the evaluation's rule on real logs, `dagmap_graph::EvidenceConfig`). Off by
    /// default (dense scans see all their paint); on for sparse scans (`drive.sweep_stride`),
    /// so the network is not taught to draw across gaps.
    pub observed_ground_truth: bool,
    /// The crops (the paper's: 400 m by at most 60 m at 5 cm/px).
    pub crop: CropConfig,
    /// Cut one crop centred on every fork/merge area within 30 m of the drive instead of
    /// consecutive crops along it (test sets that hold every event, as the paper crops "at
    /// every fork/merge area"). Events within a quarter crop length share one crop, and no
    /// window is cut twice: a real map's drive, shorter than a crop, gives one crop per scan.
    pub event_crops: bool,
}

impl SynthConfig {
    /// Check every part.
    pub fn validate(&self) -> Result<()> {
        self.highway.validate()?;
        self.sensor.validate()?;
        self.drive.validate()?;
        self.roadside.validate()?;
        let im = &self.intensity;
        if !(im.gain.0 > 0.0 && im.gain.0 <= im.gain.1 && im.gain.1 <= 20.0) {
            return Err(config_err(
                "intensity.gain",
                format!("need 0 < min <= max <= 20, got {:?}", im.gain),
            ));
        }
        if !(0.0..1.0).contains(&im.beam_gain_sd) {
            return Err(config_err("intensity.beam_gain_sd", "must be in [0, 1)"));
        }
        let t = &self.traffic;
        if !(t.vehicles_per_lane_km >= 0.0 && (0.0..=1.0).contains(&t.truck_share)) {
            return Err(config_err(
                "traffic.vehicles_per_lane_km",
                "need a density >= 0 and a truck share in [0, 1]",
            ));
        }
        if !(self.crop.length_m > 0.0 && self.crop.length_m <= self.highway.length_m) {
            return Err(config_err(
                "crop.length_m",
                format!(
                    "must be positive and at most highway.length_m ({}), got {}",
                    self.highway.length_m, self.crop.length_m
                ),
            ));
        }
        Ok(())
    }
}
