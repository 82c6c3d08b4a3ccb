//! `dagmap map CLOUD --along TRAJECTORY`: a LAS/LAZ drive cut into the paper's crops along its
//! trajectory (400 m by 60 m at 5 cm/px, oriented along the drive, as the model was trained),
//! each crop rasterized and mapped, and the pieces joined into one lane graph.
//!
//! Consecutive crops overlap by [`ALONG_OVERLAP_M`]; each keeps what it maps between the
//! middles of its overlaps with its neighbours (its core), and the cores' pieces are stitched
//! where a boundary crosses from one into the next.

use super::Args;
use crate::models::{Model, map_raster, provenance};
use crate::outputs::{report_times, write_graph, write_overlay};
use anyhow::{Context, Result, bail};
use dagmap_cloud::{LasCloud, LasSource, RasterizeConfig, RasterizeOptions, Trajectory};
use dagmap_geom::{BevGrid, CropConfig, Point2, Polyline, Raster, crops_along};
use dagmap_graph::{AttachOptions, LaneGraph, StitchConfig};
use dagmap_metrics::{Evaluator, MetricsConfig};
use dagmap_nn::MapConfig;
use std::path::Path;

/// Overlap of consecutive crops along the drive (metres): a boundary near a crop's end is traced
/// from context on both sides in one of the two.
pub const ALONG_OVERLAP_M: f64 = 50.0;

/// Crops rasterized per pass over the cloud (each 400 m x 60 m crop at 5 cm/px holds 9.6 M
/// cells, about 80 MB): the cloud is read once per this many crops.
pub const CROPS_PER_PASS: usize = 4;

/// Pieces of a crop's prediction shorter than this (metres) after dropping what lies off the
/// scanned road are dropped too.
const MIN_PIECE_M: f64 = 5.0;

/// Trajectory poses closer than this (metres) to the previous kept one are skipped (a vehicle
/// standing still).
const MIN_POSE_SPACING_M: f64 = 0.5;

/// A jump of more than this (metres) between consecutive poses starts a new pass of the drive.
const PASS_JUMP_M: f64 = 20.0;

/// A pass whose poses lie within a third of the crop width of an earlier kept pass, for at
/// least this share of them, repeats it (another lane of the same road): the cloud aggregates
/// both, and the earlier pass's crops hold the road around the later one too, so it is mapped
/// once.
const REPEAT_SHARE: f64 = 0.9;

/// The drive's passes: the trajectory's positions in the plane, split where it jumps (a new
/// pass), without passes that repeat an earlier one.
fn drive_paths(traj: &Trajectory, crop_width_m: f64) -> Result<Vec<Polyline>> {
    let mut passes: Vec<Vec<Point2>> = vec![Vec::new()];
    for p in &traj.poses {
        let q = Point2::new(p.translation.x, p.translation.y);
        let cur = passes.last_mut().expect("never empty");
        match cur.last() {
            Some(l) if (q - l).norm() > PASS_JUMP_M => passes.push(vec![q]),
            Some(l) if (q - l).norm() < MIN_POSE_SPACING_M => {}
            _ => cur.push(q),
        }
    }
    let mut kept: Vec<Polyline> = Vec::new();
    for pts in passes.into_iter().filter(|p| p.len() >= 2) {
        let line = Polyline::new(pts)?;
        let near = line
            .points()
            .iter()
            .filter(|&&q| {
                kept.iter()
                    .any(|k| k.nearest(q).distance <= crop_width_m / 3.0)
            })
            .count();
        if (near as f64) < REPEAT_SHARE * line.num_points() as f64 {
            kept.push(line);
        }
    }
    if kept.is_empty() {
        bail!(
            "{}: the trajectory moves less than {MIN_POSE_SPACING_M} m: no drive to cut crops along",
            traj.path.display()
        );
    }
    Ok(kept)
}

/// Columns `[lo, hi)` of `grid` between the points of `path` at arc lengths `a` and `b`.
fn core_columns(grid: &BevGrid, path: &Polyline, a: f64, b: f64) -> (usize, usize) {
    let col = |s: f64| {
        grid.pixel_from_world(path.point_at(s))
            .x
            .round()
            .clamp(0.0, grid.width as f64) as usize
    };
    let (lo, hi) = (col(a), col(b));
    (lo.min(hi), lo.max(hi).max(lo.min(hi) + 1).min(grid.width))
}

/// `graph` (world frame) clipped to `grid`, still in the world frame.
fn in_world(graph: &LaneGraph, grid: &BevGrid) -> Result<LaneGraph> {
    Ok(graph.clipped_to_grid(grid)?.world_from_grid_pixels(grid)?)
}

/// Map a LAS/LAZ drive crop by crop along `traj_path`.
pub fn run(args: &Args, traj_path: &Path, model: &Model, cfg: &MapConfig) -> Result<()> {
    let traj = Trajectory::read_csv(traj_path)?;
    let paths = drive_paths(&traj, args.crop_width)?;
    // Every crop with its core: from the middle of its overlap with the previous crop of its
    // pass to the middle of its overlap with the next.
    let mut crops: Vec<(BevGrid, BevGrid)> = Vec::new();
    for path in &paths {
        let along = crops_along(
            path,
            &[],
            &CropConfig {
                length_m: args.crop_length,
                max_width_m: args.crop_width,
                min_width_m: args.crop_width,
                margin_m: 0.0,
                overlap_m: ALONG_OVERLAP_M.min(args.crop_length / 2.0),
                metres_per_pixel: args.res,
            },
        )?;
        for (k, crop) in along.iter().enumerate() {
            let a = match k {
                0 => crop.start_arc_m,
                _ => (along[k - 1].end_arc_m + crop.start_arc_m) / 2.0,
            };
            let b = match along.get(k + 1) {
                Some(next) => (crop.end_arc_m + next.start_arc_m) / 2.0,
                None => crop.end_arc_m,
            };
            let (lo, hi) = core_columns(&crop.grid, path, a, b);
            let (lo, hi) = (
                if k == 0 { 0 } else { lo },
                if k + 1 == along.len() {
                    crop.grid.width
                } else {
                    hi
                },
            );
            crops.push((
                crop.grid,
                crop.grid.sub_grid(lo, 0, hi - lo, crop.grid.height),
            ));
        }
    }
    let header = LasSource::open(&args.input)?;
    let total = header.total_points();
    let zmin = header.header().bounds().min.z;
    drop(header);
    if total == 0 {
        bail!("{}: the header announces 0 points", args.input.display());
    }
    println!(
        "{}: {total} points; {} ({} pass(es) kept, {:.0} m) in {} crops of {:.0} m x {:.0} m",
        args.input.display(),
        traj_path.display(),
        paths.len(),
        paths.iter().map(Polyline::length).sum::<f64>(),
        crops.len(),
        args.crop_length,
        args.crop_width
    );
    let gt_world = match &args.gt {
        Some(p) => Some(crate::outputs::load(p, None)?),
        None => None,
    };
    let config = RasterizeConfig {
        z_floor_m: zmin - 1.0,
        ..RasterizeConfig::default()
    };
    let bar = indicatif::ProgressBar::new(crops.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} {bar:40} {pos}/{len} crops ({eta}) {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut graph = LaneGraph::from_boundaries(&[], &AttachOptions::default())?;
    // Per crop: the image, its core grid, for the scores and overlays after joining.
    let mut kept: Vec<(Raster<u8>, BevGrid)> = Vec::new();
    for (g, group) in crops.chunks(CROPS_PER_PASS).enumerate() {
        bar.set_message("reading the cloud");
        let grids: Vec<BevGrid> = group.iter().map(|(grid, _)| *grid).collect();
        let images = dagmap_cloud::rasterize(
            &mut LasCloud::open(&args.input)?,
            &grids,
            &RasterizeOptions {
                config,
                batch: 1 << 20,
                ground_band: None,
            },
            &mut |_| {},
        )?;
        for (j, (image, _)) in images.into_iter().enumerate() {
            let k = g * CROPS_PER_PASS + j;
            let core = crops[k].1;
            bar.set_message(format!("mapping crop {}", k + 1));
            let (img, _) = image.to_u8(99.5, false);
            if img.data().iter().all(|&v| v == 0) {
                tracing::warn!(crop = k, "no return in this crop: nothing mapped");
            } else {
                let what = args.input.with_extension(format!("crop{k}"));
                let out = map_raster(model, &img, cfg, &what)?;
                report_times(&what, &out);
                // Boundaries drawn where the cloud has no return within 2 m are dropped: the
                // crop is centred on the drive, not on the road, and past the road's edge the
                // network sees only darkness.
                let seen = in_world(&out.graph, &core)?.observed_only(
                    dagmap_graph::observed_cells(&img, 0.0, 2),
                    0.5,
                    MIN_PIECE_M,
                )?;
                graph = graph.union(&seen)?;
            }
            kept.push((img, core));
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    let graph = graph.stitched(&StitchConfig::default())?;
    // Every output lands together at the end, or none does.
    let stage = dagmap_geom::OutputStage::begin();
    let lanelet2_note = write_graph(
        &graph,
        &args.output,
        args.lanelet2.as_deref(),
        super::origin(args)?,
        &provenance(model),
        None,
    )?;
    println!(
        "wrote {}: {} boundaries, {} forks, {} merges over the drive",
        args.output.display(),
        graph.boundary_metas().len(),
        graph.forks().count(),
        graph.merges().count()
    );
    if let Some(gt) = &gt_world {
        let mut ev = Evaluator::new(MetricsConfig {
            metres_per_pixel: args.res,
            ..MetricsConfig::default()
        })?;
        // Each crop's core scored on its own, pooled: the ground truth on the road its
        // returns cover, as `dagmap eval` restricts a synthetic crop's.
        for (img, core) in &kept {
            let gt_core = in_world(gt, core)?.observed_only(
                dagmap_graph::observed_cells(img, 0.1, 1),
                0.5,
                dagmap_graph::MIN_GT_PIECE_M,
            )?;
            ev.add(&in_world(&graph, core)?, &gt_core)?;
        }
        let r = ev.report();
        println!("{}", r.to_markdown("dagmap map --along"));
        if let Some(path) = &args.json {
            let json = serde_json::to_vec_pretty(&r)?;
            dagmap_geom::write_atomically(path, |w| std::io::Write::write_all(w, &json))
                .with_context(|| format!("writing {}", path.display()))?;
        }
    }
    if let Some(path) = &args.overlay {
        let stem = path
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("overlay");
        for (k, (img, core)) in kept.iter().enumerate() {
            let p = path.with_file_name(format!("{stem}_{k:02}.png"));
            let gt = match &gt_world {
                Some(g) => Some(in_world(g, core)?),
                None => None,
            };
            write_overlay(img, &graph, gt.as_ref(), &p)?;
        }
        println!(
            "wrote {} overlays {}_NN.png beside {}",
            kept.len(),
            stem,
            path.display()
        );
    }
    stage.commit().context("committing the outputs")?;
    if let Some(note) = lanelet2_note {
        println!("{note}");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn traj(xy: &[(f64, f64)]) -> Trajectory {
        let mut csv = String::from("t,x,y,z,qw,qx,qy,qz\n");
        for (k, (x, y)) in xy.iter().enumerate() {
            csv.push_str(&format!("{k},{x},{y},0,1,0,0,0\n"));
        }
        Trajectory::parse_csv(&csv, Path::new("t.csv")).unwrap()
    }

    #[test]
    fn passes_split_at_jumps_and_repeats_are_dropped() {
        // Pass 1 along y = 0; a jump back; pass 2 one lane over (3.5 m): a repeat. A jump to
        // another road (y = 100): kept. A standing vehicle adds nothing.
        let mut xy: Vec<(f64, f64)> = (0..=50).map(|k| (k as f64 * 4.0, 0.0)).collect();
        xy.push((200.0, 0.1));
        xy.extend((0..=50).map(|k| (k as f64 * 4.0, 3.5)));
        xy.extend((0..=20).map(|k| (k as f64 * 4.0, 100.0)));
        let paths = drive_paths(&traj(&xy), 60.0).unwrap();
        assert_eq!(paths.len(), 2);
        assert_eq!(paths[0].num_points(), 51);
        assert!((paths[0].length() - 200.0).abs() < 1e-9);
        assert!((paths[1].start().y - 100.0).abs() < 1e-9);
        // A narrow crop does not hold the lane over: then it is a pass of its own.
        assert_eq!(drive_paths(&traj(&xy), 6.0).unwrap().len(), 3);
        // Standing still is no drive.
        let e = drive_paths(&traj(&[(1.0, 1.0), (1.1, 1.0)]), 60.0).unwrap_err();
        assert!(e.to_string().contains("moves less than"), "{e}");
    }

    #[test]
    fn core_columns_follow_the_path() {
        let path = Polyline::from_xy(&[(0.0, 0.0), (100.0, 0.0)]).unwrap();
        let grid = BevGrid::oriented(Point2::new(50.0, 0.0), 0.0, 100.0, 20.0, 0.5).unwrap();
        assert_eq!(core_columns(&grid, &path, 25.0, 75.0), (50, 150));
        assert_eq!(core_columns(&grid, &path, 0.0, 100.0), (0, 200));
    }
}
