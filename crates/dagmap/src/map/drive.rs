//! `dagmap map CLOUD --along TRAJECTORY`: a LAS/LAZ drive cut into the paper's crops along its
//! trajectory (`dagmap_cloud::plan_drive`), mapped crop by crop and joined into one lane graph
//! (`dagmap_nn::Model::map_drive`). This file only turns the flags into those calls, shows
//! progress, scores and writes.

use crate::models::{Model, provenance};
use crate::outputs::{
    report_times, write_dt_overlay, write_events_overlay, write_graph, write_overlay,
};
use anyhow::{Context, Result, bail};
use dagmap_cloud::{DriveConfig, DrivePlan, LasCloud, LasSource, RasterizeConfig, Trajectory};
use dagmap_graph::LaneGraph;
use dagmap_metrics::{Evaluator, MetricsConfig};
use dagmap_nn::{DriveMap, DriveMapOptions, DriveProgress, MapConfig};
use std::path::Path;

/// What `dagmap map --along` was asked for (from `map`'s flags; this module does not know
/// them).
#[derive(Clone, Copy, Debug)]
pub struct Drive<'a> {
    /// The LAS/LAZ cloud.
    pub cloud: &'a Path,
    /// The drive's trajectory CSV.
    pub trajectory: &'a Path,
    /// The GeoJSON to write.
    pub output: &'a Path,
    /// Lanelet2 OSM to write too.
    pub lanelet2: Option<&'a Path>,
    /// Lat, lon of the local frame's origin for Lanelet2.
    pub origin: Option<(f64, f64)>,
    /// Per-crop overlays, `STEM_NN.png` beside this path.
    pub overlay: Option<&'a Path>,
    /// Per-crop pictures of D (`dagmap map --dt-overlay`), `STEM_NN.png` beside this path.
    pub dt_overlay: Option<&'a Path>,
    /// Per-crop pictures of the event maps (`--events-overlay`), `STEM_NN.png` beside it.
    pub events_overlay: Option<&'a Path>,
    /// Per-crop pictures of the road surface (`--road-overlay`), `STEM_NN.png` beside it.
    pub road_overlay: Option<&'a Path>,
    /// A ground-truth map to score against.
    pub gt: Option<&'a Path>,
    /// The scores as JSON.
    pub json: Option<&'a Path>,
    /// Metres per pixel of the crops.
    pub res: f64,
    /// Crop length along the drive (metres).
    pub crop_length: f64,
    /// Crop width across it (metres).
    pub crop_width: f64,
    /// Which ground truth counts as observed when scoring.
    pub observed: crate::datasets::ObservedRule,
}

/// Map a LAS/LAZ drive crop by crop along its trajectory.
pub fn run(args: &Drive<'_>, model: &Model, cfg: &MapConfig) -> Result<()> {
    let traj_path = args.trajectory;
    let trajectory = Trajectory::read_csv(traj_path)?;
    let plan = dagmap_cloud::plan_drive(
        &trajectory,
        &DriveConfig {
            crop_length_m: args.crop_length,
            crop_width_m: args.crop_width,
            metres_per_pixel: args.res,
            ..DriveConfig::default()
        },
    )?;
    let header = LasSource::open(args.cloud)?;
    let (total, zmin) = (header.total_points(), header.header().bounds().min.z);
    drop(header);
    if total == 0 {
        bail!("{}: the header announces 0 points", args.cloud.display());
    }
    println!(
        "{}: {total} points; {} ({} pass(es) kept, {:.0} m) in {} crops of {:.0} m x {:.0} m",
        args.cloud.display(),
        traj_path.display(),
        plan.passes.len(),
        plan.length_m(),
        plan.crops.len(),
        args.crop_length,
        args.crop_width
    );
    let gt_world = match &args.gt {
        Some(p) => Some(crate::outputs::load(p, None)?),
        None => None,
    };
    let mut options = DriveMapOptions {
        keep_images: args.gt.is_some() || args.overlay.is_some(),
        trajectory_in_world: trajectory
            .poses
            .iter()
            .map(|p| p.translation.into())
            .collect(),
        ..DriveMapOptions::default()
    };
    options.rasterize.config = RasterizeConfig {
        z_floor_m: zmin - 1.0,
        ..RasterizeConfig::default()
    };
    // Every output lands together at the end, or none does (the per-crop pictures are
    // written while mapping, into this stage).
    let stage = dagmap_geom::OutputStage::begin();
    let drive = map_with_progress(model, args, &plan, cfg, &options)?;
    let graph = &drive.graph;
    let lanelet2_note = write_graph(
        graph,
        args.output,
        args.lanelet2,
        args.origin,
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
        score_drive(args, &drive, gt)?;
    }
    if let Some(path) = args.overlay {
        write_drive_overlays(path, &drive, gt_world.as_ref())?;
    }
    stage.commit().context("committing the outputs")?;
    if let Some(note) = lanelet2_note {
        println!("{note}");
    }
    Ok(())
}

/// [`dagmap_nn::Model::map_drive`] with a progress bar and each crop's counts and times.
fn map_with_progress(
    model: &Model,
    args: &Drive<'_>,
    plan: &DrivePlan,
    cfg: &MapConfig,
    options: &DriveMapOptions,
) -> Result<DriveMap> {
    let bar = indicatif::ProgressBar::new(plan.crops.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} {bar:40} {pos}/{len} crops ({eta}) {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut cloud = LasCloud::open(args.cloud)?;
    // A picture that fails stops the drive (after the crop); its error is kept here, as the
    // progress callback cannot return one.
    let mut failed: Option<anyhow::Error> = None;
    let drive = model.map_drive(&mut cloud, plan, cfg, options, &mut |p| match p {
        DriveProgress::Reading { .. } => bar.set_message("reading the cloud"),
        DriveProgress::Mapping { crop } => bar.set_message(format!("mapping crop {}", crop + 1)),
        DriveProgress::Mapped {
            crop,
            output,
            image,
            road,
        } => {
            match output {
                Some(out) => {
                    report_times(&args.cloud.with_extension(format!("crop{crop}")), out);
                    if failed.is_none()
                        && let Err(e) =
                            write_crop_pictures(args, crop, (image, out, road), options, cfg)
                    {
                        failed = Some(e);
                    }
                }
                None => tracing::warn!(crop, "no return in this crop: nothing mapped"),
            }
            bar.inc(1);
        }
    })?;
    bar.finish_and_clear();
    if let Some(e) = failed {
        return Err(e);
    }
    Ok(drive)
}

/// `path`'s file stem (`overlay` when it has none).
fn picture_stem(path: &Path) -> &str {
    path.file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("overlay")
}

/// `path`'s `STEM_NN.png` for crop `k`.
fn crop_picture(path: &Path, k: usize) -> std::path::PathBuf {
    path.with_file_name(format!("{}_{k:02}.png", picture_stem(path)))
}

/// One mapped crop's `--dt-overlay`, `--events-overlay` and `--road-overlay` pictures (the
/// crop's own graph, before its core is cut out; a crop without a road surface, as one the
/// drive only grazes, gets no road picture).
fn write_crop_pictures(
    args: &Drive<'_>,
    k: usize,
    (img, out, road): (
        &dagmap_geom::Raster<u8>,
        &dagmap_nn::MapOutput,
        Option<&dagmap_cloud::RoadSurface>,
    ),
    options: &DriveMapOptions,
    cfg: &MapConfig,
) -> Result<()> {
    if let Some(path) = args.dt_overlay {
        write_dt_overlay(img, out, &crop_picture(path, k), cfg.extract.dt_threshold)?;
    }
    if let Some(path) = args.events_overlay {
        write_events_overlay(img, out, &crop_picture(path, k))?;
    }
    if let (Some(path), Some(road)) = (args.road_overlay, road) {
        crate::outputs::write_road_picture(
            &crop_picture(path, k),
            img,
            road,
            &options.trajectory_in_world,
            &out.graph,
        )?;
    }
    Ok(())
}

/// Each crop's core scored on its own, pooled: the ground truth on the road its returns
/// cover (by `args.observed`), as `dagmap eval` restricts a synthetic crop's.
fn score_drive(args: &Drive<'_>, drive: &DriveMap, gt: &LaneGraph) -> Result<()> {
    let (min_share, bridge) = args.observed.thresholds();
    let mut ev = Evaluator::new(MetricsConfig {
        metres_per_pixel: args.res,
        ..MetricsConfig::default()
    })?;
    for c in &drive.crops {
        let img = c
            .image
            .as_ref()
            .context("crop images are kept for scoring")?;
        let gt_core = gt.clipped_in_world(&c.core)?.observed_only(
            dagmap_graph::observed_cells(img, min_share, bridge),
            0.5,
            dagmap_graph::MIN_GT_PIECE_M,
        )?;
        ev.add(&drive.graph.clipped_in_world(&c.core)?, &gt_core)?;
    }
    let r = ev.report();
    println!("{}", r.to_markdown("dagmap map --along"));
    if let Some(path) = args.json {
        let json = serde_json::to_vec_pretty(&r)?;
        dagmap_geom::write_atomically(path, |w| std::io::Write::write_all(w, &json))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// One overlay per crop, `STEM_NN.png` beside `path`.
fn write_drive_overlays(path: &Path, drive: &DriveMap, gt: Option<&LaneGraph>) -> Result<()> {
    for (k, c) in drive.crops.iter().enumerate() {
        let img = c
            .image
            .as_ref()
            .context("crop images are kept for overlays")?;
        let p = crop_picture(path, k);
        let gt = match gt {
            Some(g) => Some(g.clipped_in_world(&c.core)?),
            None => None,
        };
        write_overlay(img, &drive.graph, gt.as_ref(), &p)?;
    }
    println!(
        "wrote {} overlays {}_NN.png beside {}",
        drive.crops.len(),
        picture_stem(path),
        path.display()
    );
    Ok(())
}
