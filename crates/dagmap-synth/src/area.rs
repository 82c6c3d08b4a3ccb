//! One synthetic area: a world scanned, rasterized into the paper's crops, with ground truth.

use crate::config::SynthConfig;
use crate::error::{Result, SynthError};
use crate::scan::{Pass, ScanStats, plan_passes, scan_world};
use crate::{Surface, World};
use dagmap_cloud::{BevImage, LasWriter, LowestReturnRaster, RasterizeConfig, TimedPose};
use dagmap_geom::{BevGrid, crops_along, crops_centred_at};
use dagmap_graph::{Evidence, EvidenceConfig, LaneGraph, VisibilityOptions};
use std::path::Path;

/// One crop of an area.
#[derive(Clone, Debug)]
pub struct CropSample {
    /// Its grid (oriented along the drive, 5 cm/px).
    pub grid: BevGrid,
    /// The lowest-return raster (intensity on 0-255).
    pub image: BevImage,
    /// Visible ground truth in the crop's pixel frame.
    pub ground_truth: LaneGraph,
}

/// What [`make_area`] returns.
#[derive(Clone, Debug)]
pub struct AreaOutput {
    /// The crops.
    pub crops: Vec<CropSample>,
    /// The passes driven.
    pub passes: Vec<Pass>,
    /// Sensor poses at every sweep start, as the pose system believes them.
    pub trajectory: Vec<TimedPose>,
    /// Scan counts.
    pub stats: ScanStats,
    /// Visible ground truth in the world frame.
    pub ground_truth_world: LaneGraph,
    /// Paint and asphalt intensity of each crop, from the simulator's paint mask.
    pub surface_stats: Vec<Option<crate::SurfaceStats>>,
}

/// Scan `world` and rasterize its crops. With `laz`, the aggregated cloud (world frame, GPS
/// time) is also written there, atomically.
pub fn make_area(
    world: &World,
    config: &SynthConfig,
    seed: u64,
    laz: Option<&Path>,
) -> Result<AreaOutput> {
    config.validate()?;
    let surface = Surface::build(world, config, seed)?;
    // The crop's height follows the road beside the drive: boundary points within 30 m of it
    // (ramps leaving farther do not widen it).
    let road: Vec<_> = world
        .boundary_points()
        .into_iter()
        .filter(|&p| world.crop_path.nearest(p).distance <= 30.0)
        .collect();
    let crops = if config.event_crops {
        let graph = world.graph()?;
        let arcs: Vec<f64> = graph
            .forks()
            .chain(graph.merges())
            .map(|v| world.crop_path.nearest(graph.vertex(v).position))
            .filter(|n| n.distance <= 30.0)
            .map(|n| n.arc)
            .collect();
        if arcs.is_empty() {
            return Err(SynthError::Config {
                field: "event_crops",
                reason: "the world has no fork or merge within 30 m of the drive".into(),
            });
        }
        let centres = event_area_centres(arcs, config.crop.length_m, world.crop_path.length());
        crops_centred_at(&world.crop_path, &road, &config.crop, &centres)?
    } else {
        crops_along(&world.crop_path, &road, &config.crop)?
    };
    let floor = world
        .crop_path
        .points()
        .iter()
        .map(|&p| surface.height_at(p))
        .fold(f64::INFINITY, f64::min)
        - 50.0;
    let rcfg = RasterizeConfig {
        z_floor_m: floor,
        ..RasterizeConfig::default()
    };
    let mut rasters = crops
        .iter()
        .map(|c| LowestReturnRaster::new(c.grid, rcfg))
        .collect::<std::result::Result<Vec<_>, _>>()?;
    let passes = plan_passes(world, config, seed);
    let mut writer = match laz {
        Some(p) => {
            let o = world.crop_path.start();
            Some(LasWriter::create(p, true, [o.x, o.y, 0.0])?)
        }
        None => None,
    };
    let (trajectory, stats) = scan_world(world, &surface, &passes, config, seed, |batch| {
        for r in &mut rasters {
            r.add(&batch.x, &batch.y, &batch.z, &batch.intensity);
        }
        if let Some(w) = writer.as_mut() {
            w.write(batch)?;
        }
        Ok(())
    })?;
    if let Some(w) = writer {
        w.finish()?;
    }
    let visible = world.graph()?.visible(&VisibilityOptions::default())?;
    let mut out = Vec::with_capacity(crops.len());
    let mut surface_stats = Vec::with_capacity(crops.len());
    for (c, r) in crops.iter().zip(rasters) {
        let image = r.finish()?;
        if image.covered() == 0 {
            return Err(SynthError::Config {
                field: "sensor",
                reason: "the scan left a crop without a single return".into(),
            });
        }
        surface_stats.push(crate::surface_statistics(&image, &surface));
        let ground_truth = if config.observed_ground_truth {
            // Observed road only: within 2 m of a return (the evidence rule of inference and
            // of the real-data evaluation), so sparse scans do not teach lines across gaps.
            let seen = image.count.map(|&n| u8::from(n > 0));
            let evidence = Evidence::from_intensity(&seen);
            visible
                .evidence_only(&evidence, &EvidenceConfig::default())?
                .clipped_to_grid(&c.grid)?
        } else {
            visible.clipped_to_grid(&c.grid)?
        };
        out.push(CropSample {
            grid: c.grid,
            image,
            ground_truth,
        });
    }
    Ok(AreaOutput {
        crops: out,
        passes,
        trajectory,
        stats,
        ground_truth_world: visible,
        surface_stats,
    })
}

/// Centres (arc lengths along the drive) of the crops of fork/merge areas: one per area, not
/// one per event. Events within a quarter crop length of the first event of their area share
/// its crop, centred on their mean, so each lies in the crop's middle half. A drive shorter than
/// a crop has one window only: every event is in it, and it is cut once. Before, every event
/// got its own crop, and on a real map's drive (one lane of at most a crop's length) all of
/// them were the same window scanned once: copies of one image, each counted again.
fn event_area_centres(mut arcs: Vec<f64>, crop_m: f64, drive_m: f64) -> Vec<f64> {
    arcs.sort_by(f64::total_cmp);
    let length = crop_m.min(drive_m);
    let mut centres: Vec<f64> = Vec::new();
    let mut group: Vec<f64> = Vec::new();
    let close = |group: &mut Vec<f64>, centres: &mut Vec<f64>| {
        if group.is_empty() {
            return;
        }
        let mean = group.iter().sum::<f64>() / group.len() as f64;
        group.clear();
        // The start of the window `crops_centred_at` cuts: windows that start at the same
        // place (a drive shorter than a crop, or both at one end) are one crop.
        let start = |c: f64| (c - length / 2.0).clamp(0.0, (drive_m - length).max(0.0));
        if centres
            .last()
            .is_none_or(|&c| (start(c) - start(mean)).abs() > 1e-6)
        {
            centres.push(mean);
        }
    };
    for a in arcs {
        if group.first().is_some_and(|&g| a - g > crop_m / 4.0) {
            close(&mut group, &mut centres);
        }
        group.push(a);
    }
    close(&mut group, &mut centres);
    centres
}

/// The trajectory as CSV (`t,x,y,z,qw,qx,qy,qz`), the format `dagmap-cloud` reads.
pub fn trajectory_csv(poses: &[TimedPose]) -> String {
    let mut s = String::from("t,x,y,z,qw,qx,qy,qz\n");
    for p in poses {
        let q = p.rotation.quaternion();
        s.push_str(&format!(
            "{:.6},{:.4},{:.4},{:.4},{:.9},{:.9},{:.9},{:.9}\n",
            p.t, p.translation.x, p.translation.y, p.translation.z, q.w, q.i, q.j, q.k
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::event_area_centres;

    #[test]
    fn events_close_together_share_one_crop_and_far_ones_get_their_own() {
        // A fork and its merge 60 m apart are one area; an event 300 m on is another.
        assert_eq!(
            event_area_centres(vec![560.0, 200.0, 260.0], 400.0, 1000.0),
            vec![230.0, 560.0]
        );
        // Every event of a drive shorter than a crop lies in its single window: one crop.
        assert_eq!(
            event_area_centres(vec![50.0, 300.0, 120.0], 400.0, 384.0).len(),
            1
        );
        // Two areas whose windows are both pushed to the drive's start are one crop too.
        assert_eq!(event_area_centres(vec![10.0, 150.0], 400.0, 600.0).len(), 1);
        assert!(event_area_centres(Vec::new(), 400.0, 600.0).is_empty());
    }
}
