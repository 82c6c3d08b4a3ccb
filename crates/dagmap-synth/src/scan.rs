//! The mapping drive: a vehicle with a spinning multi-beam LiDAR driving passes along lanes.
//!
//! Every firing is a ray from the sensor; it meets the road surface (grade, crossfall, bumps),
//! or first a barrier or a vehicle (an azimuth buffer of the nearest occluder per firing
//! direction, rebuilt every sweep). Occluders' returns stand above the road and are dropped by
//! the lowest-return rule later; behind them the road is in shadow. Off the pavement some returns
//! come from low vegetation. Intensity follows [`crate::IntensityModel`]. Each pass has its own
//! pose error (a constant offset and a slow drift), as passes of a real run disagree slightly.

use crate::config::SynthConfig;
use crate::error::Result;
use crate::rng::Rng;
use crate::{Surface, World};
use dagmap_cloud::{PointBatch, TimedPose};
use dagmap_geom::{Point2, Vector2, unit_from_heading};
use nalgebra::{UnitQuaternion, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// One pass of the mapping vehicle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pass {
    /// Index into [`World::lanes`].
    pub lane: usize,
    /// Speed (m/s).
    pub speed: f64,
    /// GPS time at the start of the pass (seconds).
    pub t0: f64,
    /// Constant pose error of the pass (metres: x, y, z).
    pub offset: [f64; 3],
}

/// Counts from [`scan_world`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ScanStats {
    /// Sweeps simulated.
    pub sweeps: u64,
    /// Rays fired.
    pub rays: u64,
    /// Returns from the ground (paved or not).
    pub ground: u64,
    /// Returns from vehicles and barriers.
    pub occluders: u64,
    /// Returns from vegetation.
    pub vegetation: u64,
}

/// A box-shaped vehicle moving along a lane.
struct Vehicle {
    lane: usize,
    s0: f64,
    speed: f64,
    length: f64,
    width: f64,
    height: f64,
}

/// Sweeps simulated together before their points go to the sink.
const SWEEPS_PER_CHUNK: usize = 8;
/// Occluders farther than this (metres) are not put in the azimuth buffer.
const OCCLUDER_RANGE_M: f64 = 70.0;
/// Vertical extent of barriers and moving vehicles below their top (metres): they reach the
/// ground.
const OCCLUDER_DEPTH_M: f64 = 4.5;

/// Choose the passes: 1-4 (as configured) along distinct lanes where there are enough.
pub fn plan_passes(world: &World, config: &SynthConfig, seed: u64) -> Vec<Pass> {
    let d = &config.drive;
    let mut rng = Rng::new(seed).derive(30, 0);
    let n = rng.int(d.min_passes, d.max_passes) as usize;
    // The first pass drives lane 0 (the crops follow it), the second the lane nearest the
    // ramps, the others the remaining lanes in random order.
    let mut order: Vec<usize> = vec![0];
    if world.rightmost_lane != 0 {
        order.push(world.rightmost_lane);
    }
    let mut rest: Vec<usize> = (1..world.lanes.len())
        .filter(|&l| l != world.rightmost_lane)
        .collect();
    for i in (1..rest.len()).rev() {
        let j = (rng.next_u64() as usize) % (i + 1);
        rest.swap(i, j);
    }
    order.extend(rest);
    (0..n)
        .map(|p| {
            let lane = order[p % order.len()];
            Pass {
                lane,
                speed: rng.range(d.min_speed, d.max_speed),
                t0: 1000.0 + 300.0 * p as f64,
                offset: [
                    rng.normal() * d.pass_offset_m,
                    rng.normal() * d.pass_offset_m,
                    rng.normal() * d.pass_offset_m * 0.7,
                ],
            }
        })
        .collect()
}

/// Drive `passes` through `world` and send the points (world frame, GPS time, intensity on
/// 0-255) to `sink`, one batch per group of sweeps, in time order. Returns the trajectory (the
/// sensor pose at the start of every sweep, as the pose system believes it: with the pass's
/// error) and counts.
pub fn scan_world(
    world: &World,
    surface: &Surface,
    passes: &[Pass],
    config: &SynthConfig,
    seed: u64,
    mut sink: impl FnMut(&PointBatch) -> Result<()>,
) -> Result<(Vec<TimedPose>, ScanStats)> {
    let sensor = &config.sensor;
    let rate = sensor.rate_hz;
    let mut trajectory = Vec::new();
    let mut stats = ScanStats::default();
    let elevations = sensor.elevations();
    let calibration = Calibration::draw(config, seed, elevations.len());
    for (pi, pass) in passes.iter().enumerate() {
        let lane = &world.lanes[pass.lane].centre;
        let prng = Rng::new(seed).derive(31, pi as u64);
        let vehicles = traffic(world, config, &prng.derive(1, 0), pass);
        let sweeps = (lane.length() * rate / pass.speed).floor() as usize;
        // Sparse scans keep one sweep in `stride` (its own random stream: a dense scan draws
        // nothing more).
        let (k0, k1) = config.drive.sweep_stride;
        let mut srng = Rng::new(seed).derive(32, pi as u64);
        let stride = srng.int(k0, k1) as usize;
        let phase = (srng.next_u64() as usize) % stride;
        let kept: Vec<usize> = (0..sweeps).filter(|j| j % stride == phase).collect();
        for chunk in kept.chunks(SWEEPS_PER_CHUNK) {
            let results: Vec<(PointBatch, ScanStats)> = chunk
                .par_iter()
                .map(|&j| {
                    let mut rng = prng.derive(2, j as u64);
                    sweep(
                        world,
                        surface,
                        config,
                        pass,
                        &vehicles,
                        &elevations,
                        &calibration,
                        j,
                        &mut rng,
                    )
                })
                .collect();
            let mut batch = PointBatch::default();
            for (b, s) in results {
                batch.append(&b);
                stats.sweeps += s.sweeps;
                stats.rays += s.rays;
                stats.ground += s.ground;
                stats.occluders += s.occluders;
                stats.vegetation += s.vegetation;
            }
            if !batch.is_empty() {
                sink(&batch)?;
            }
        }
        // The pose system logs every sweep, also those a sparse scan does not keep, as a
        // sensor log's does: the drive's trajectory stays continuous.
        trajectory
            .extend((0..sweeps).filter_map(|j| sweep_start_pose(world, surface, config, pass, j)));
    }
    Ok((trajectory, stats))
}

/// The head's intensity calibration for one area: a gain and a factor per beam (all 1 by
/// default, drawn from their own random stream otherwise).
struct Calibration {
    gain: f64,
    beams: Vec<f64>,
}

impl Calibration {
    fn draw(config: &SynthConfig, seed: u64, beams: usize) -> Self {
        let im = &config.intensity;
        let mut rng = Rng::new(seed).derive(33, 0);
        let gain = rng.range(im.gain.0, im.gain.1);
        let beams = (0..beams)
            .map(|_| {
                if im.beam_gain_sd > 0.0 {
                    (1.0 + im.beam_gain_sd * rng.normal()).max(0.2)
                } else {
                    1.0
                }
            })
            .collect();
        Self { gain, beams }
    }
}

fn traffic(world: &World, config: &SynthConfig, rng: &Rng, pass: &Pass) -> Vec<Vehicle> {
    let mut rng = rng.clone();
    let t = &config.traffic;
    let mut out = Vec::new();
    for (li, lane) in world.lanes.iter().enumerate() {
        let n = (t.vehicles_per_lane_km * lane.centre.length() / 1000.0).round() as usize;
        for _ in 0..n {
            let truck = rng.chance(t.truck_share);
            let (length, width, height) = if truck {
                (rng.range(10.0, 16.0), 2.5, rng.range(3.2, 4.0))
            } else {
                (
                    rng.range(4.2, 5.2),
                    rng.range(1.8, 2.0),
                    rng.range(1.4, 1.9),
                )
            };
            out.push(Vehicle {
                lane: li,
                s0: rng.range(0.0, lane.centre.length()),
                speed: pass.speed + rng.range(-6.0, 6.0),
                length,
                width,
                height,
            });
        }
    }
    out
}

/// One occluder seen in an azimuth bin: horizontal range, top height, depth below the top
/// (the bottom is `top - depth`), reflectivity.
#[derive(Clone, Copy)]
struct Occ {
    range: f32,
    top: f32,
    depth: f32,
    rho: f32,
}

const NO_OCC: Occ = Occ {
    range: f32::INFINITY,
    top: 0.0,
    depth: 0.0,
    rho: 0.0,
};

/// Nearest occluder per azimuth bin and, with `layers = 2` (roadside clutter), the nearest one
/// behind it that stands taller (a building behind a parked car), so a ray over the first can
/// still meet the second.
struct AzimuthBuffer {
    bins: Vec<[Occ; 2]>,
    layers: usize,
}

impl AzimuthBuffer {
    fn new(n: usize, layers: usize) -> Self {
        Self {
            bins: vec![[NO_OCC; 2]; n],
            layers,
        }
    }

    fn bin(&self, azimuth: f64) -> usize {
        let n = self.bins.len();
        ((azimuth.rem_euclid(std::f64::consts::TAU) / std::f64::consts::TAU * n as f64) as usize)
            .min(n - 1)
    }

    /// Put the segment `a -> b` (seen from `o`) with its top height, depth and reflectivity.
    fn segment(&mut self, o: Point2, a: Point2, b: Point2, top: f64, depth: f64, rho: f64) {
        let (da, db) = (a - o, b - o);
        let (ra, rb) = (da.norm(), db.norm());
        if ra.min(rb) > OCCLUDER_RANGE_M || ra < 0.5 || rb < 0.5 {
            return;
        }
        let (aa, ab) = (da.y.atan2(da.x), db.y.atan2(db.x));
        let mut span = (ab - aa).rem_euclid(std::f64::consts::TAU);
        let forward = span <= std::f64::consts::PI;
        if !forward {
            span = std::f64::consts::TAU - span;
        }
        let n = self.bins.len();
        let steps = ((span / std::f64::consts::TAU * n as f64).ceil() as usize).max(1);
        let start = if forward { aa } else { ab };
        let (r0, r1) = if forward { (ra, rb) } else { (rb, ra) };
        for k in 0..=steps {
            let f = k as f64 / steps as f64;
            let bin = self.bin(start + span * f);
            let new = Occ {
                range: (r0 + (r1 - r0) * f) as f32,
                top: top as f32,
                depth: depth as f32,
                rho: rho as f32,
            };
            let e = &mut self.bins[bin];
            if new.range < e[0].range {
                let old = e[0];
                e[0] = new;
                if self.layers > 1 && old.top > new.top && old.range < e[1].range {
                    e[1] = old;
                }
            } else if self.layers > 1 && new.range < e[1].range && new.top > e[0].top {
                e[1] = new;
            }
        }
    }
}

/// Pose error at time `t`: the pass's offset plus a slow drift.
fn pose_error(config: &SynthConfig, pass: &Pass, t: f64) -> Vector3<f64> {
    let dm = config.drive.drift_m;
    let phase = pass.t0 * 0.37;
    Vector3::new(
        pass.offset[0] + dm * (t / 37.0 + phase).sin(),
        pass.offset[1] + dm * (t / 53.0 + 2.0 * phase).cos(),
        pass.offset[2] + 0.5 * dm * (t / 41.0 + phase).sin(),
    )
}

/// The sensor pose, as the pose system believes it, at the start of sweep `j` of `pass`
/// (`None` where that sweep is not scanned: off the paved surface or past the lane's end).
fn sweep_start_pose(
    world: &World,
    surface: &Surface,
    config: &SynthConfig,
    pass: &Pass,
    j: usize,
) -> Option<TimedPose> {
    let lane = &world.lanes[pass.lane].centre;
    let period = 1.0 / config.sensor.rate_hz;
    let t = j as f64 * period;
    let s = pass.speed * t;
    let mid = lane.point_at(pass.speed * (t + period / 2.0));
    if surface.material_at(mid).is_none() || s > lane.length() {
        return None;
    }
    let pos = lane.point_at(s);
    let zs = surface.height_at(pos) + config.sensor.mount_height_m;
    let err = pose_error(config, pass, pass.t0 + t);
    Some(TimedPose {
        t: pass.t0 + t,
        translation: Vector3::new(pos.x + err.x, pos.y + err.y, zs + err.z),
        rotation: UnitQuaternion::from_axis_angle(&Vector3::z_axis(), lane.heading_at(s)),
    })
}

#[allow(clippy::too_many_arguments)]
fn sweep(
    world: &World,
    surface: &Surface,
    config: &SynthConfig,
    pass: &Pass,
    vehicles: &[Vehicle],
    elevations: &[f64],
    calibration: &Calibration,
    j: usize,
    rng: &mut Rng,
) -> (PointBatch, ScanStats) {
    let sensor = &config.sensor;
    let im = &config.intensity;
    let lane = &world.lanes[pass.lane].centre;
    let steps = sensor.azimuth_steps as usize;
    let period = 1.0 / sensor.rate_hz;
    let mut out = PointBatch {
        gps_time: Some(Vec::new()),
        ..PointBatch::default()
    };
    let mut stats = ScanStats {
        sweeps: 1,
        ..ScanStats::default()
    };
    let t_start = j as f64 * period;
    let s_mid = pass.speed * (t_start + period / 2.0);
    let mid = lane.point_at(s_mid);
    if surface.material_at(mid).is_none() {
        return (out, stats);
    }
    let error = |t: f64| pose_error(config, pass, t);
    // Occluders for this sweep, seen from its middle.
    let props = surface.props();
    let mut buffer = AzimuthBuffer::new(steps, if props.is_empty() { 1 } else { 2 });
    let t_mid = t_start + period / 2.0;
    for bar in &world.barriers {
        let top_of = |p: Point2| surface.height_at(p) + world.barrier_height_m;
        for (a, b) in bar.segments() {
            if (a - mid).norm() < OCCLUDER_RANGE_M {
                buffer.segment(mid, a, b, top_of(a), OCCLUDER_DEPTH_M, im.barrier);
            }
        }
    }
    for v in vehicles {
        let l = &world.lanes[v.lane].centre;
        let s = v.s0 + v.speed * t_mid;
        if s < 0.0 || s > l.length() {
            continue;
        }
        let c = l.point_at(s);
        let d = (c - mid).norm();
        if !(6.0..=OCCLUDER_RANGE_M).contains(&d) {
            continue;
        }
        let t = l.tangent_at(s);
        let n = Vector2::new(-t.y, t.x);
        let (hl, hw) = (v.length / 2.0, v.width / 2.0);
        let corners = [
            c + t * hl + n * hw,
            c - t * hl + n * hw,
            c - t * hl - n * hw,
            c + t * hl - n * hw,
        ];
        let top = surface.height_at(c) + v.height;
        for k in 0..4 {
            let (a, b) = (corners[k], corners[(k + 1) % 4]);
            buffer.segment(mid, a, b, top, OCCLUDER_DEPTH_M, im.vehicle);
        }
    }
    for prop in props {
        if (prop.anchor() - mid).norm() > OCCLUDER_RANGE_M + 100.0 {
            continue;
        }
        let ground = surface.height_at(prop.anchor());
        let depth = prop.top_m - prop.bottom_m;
        for (a, b) in prop.edges() {
            buffer.segment(mid, a, b, ground + prop.top_m, depth, prop.reflectivity);
        }
    }
    let tans: Vec<f64> = elevations.iter().map(|e| e.tan()).collect();
    let cosines: Vec<f64> = elevations.iter().map(|e| e.cos()).collect();
    let max_r = sensor.max_range_m;
    let intensity = |rho: f64, range: f64, cos_inc: f64, beam: usize, rng: &mut Rng| -> u16 {
        let fall = (im.reference_range_m / range.max(1e-3))
            .powf(im.range_exponent)
            .min(1.0);
        let v = 255.0
            * rho
            * fall
            * cos_inc.max(0.0).powf(im.incidence_exponent)
            * (1.0 + im.noise * rng.normal()).max(0.0)
            * calibration.gain
            * calibration.beams[beam];
        v.round().clamp(0.0, 255.0) as u16
    };
    for i in 0..steps {
        let t = t_start + (i as f64 / steps as f64) * period;
        let s = pass.speed * t;
        if s > lane.length() {
            break;
        }
        let pos = lane.point_at(s);
        let heading = lane.heading_at(s);
        let ground_here = surface.height_at(pos);
        let zs = ground_here + sensor.mount_height_m;
        let err = error(pass.t0 + t);
        let azimuth = heading + std::f64::consts::TAU * i as f64 / steps as f64;
        let dir = unit_from_heading(azimuth);
        let occ = buffer.bins[buffer.bin(azimuth)];
        for (b, &tan_e) in tans.iter().enumerate() {
            stats.rays += 1;
            let cos_e = cosines[b];
            // Ground hit: flat first, then one refinement on the height map.
            let mut rg = f64::INFINITY;
            if tan_e < -1e-4 {
                let r0 = sensor.mount_height_m / -tan_e;
                if r0 < max_r {
                    let z1 = surface.height_at(pos + dir * r0);
                    rg = (zs - z1) / -tan_e;
                }
            }
            let hit = |o: &Occ| -> Option<(f64, f64, f64)> {
                let (ro, top) = (f64::from(o.range), f64::from(o.top));
                let zo = zs + ro * tan_e;
                (ro < rg && ro < max_r && zo < top && zo > top - f64::from(o.depth))
                    .then(|| (ro, zo, f64::from(o.rho)))
            };
            let (range_h, z, rho, cos_inc, class) = {
                if let Some((ro, zo, orho)) =
                    hit(&occ[0]).or_else(|| (buffer.layers > 1).then(|| hit(&occ[1])).flatten())
                {
                    (ro, zo, orho, 0.9, 1u8)
                } else if rg < max_r * cos_e {
                    let p = pos + dir * rg;
                    let Some((rho, paved)) = surface.material_at(p) else {
                        continue;
                    };
                    if !paved && !surface.is_sidewalk(p) && rng.chance(0.35) {
                        let hv = rng.range(0.05, 0.6);
                        (rg, zs + rg * tan_e + hv, im.vegetation * 1.3, 0.7, 3u8)
                    } else {
                        (rg, zs + rg * tan_e, rho, -tan_e * cos_e, 2u8)
                    }
                } else {
                    continue;
                }
            };
            let range = range_h / cos_e;
            if range < sensor.min_range_m || range > max_r {
                continue;
            }
            let dr = sensor.range_noise_m * rng.normal();
            let p = pos + dir * (range_h + dr * cos_e);
            let zz = z + dr * tan_e * cos_e;
            out.x.push(p.x + err.x);
            out.y.push(p.y + err.y);
            out.z.push(zz + err.z);
            out.intensity.push(intensity(rho, range, cos_inc, b, rng));
            out.return_number.push(1);
            out.classification.push(class);
            if let Some(g) = out.gps_time.as_mut() {
                g.push(pass.t0 + t);
            }
            match class {
                1 => stats.occluders += 1,
                3 => stats.vegetation += 1,
                _ => stats.ground += 1,
            }
        }
    }
    (out, stats)
}
