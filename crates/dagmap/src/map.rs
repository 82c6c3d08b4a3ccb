//! `dagmap map`: a BEV raster or a point cloud to a lane graph with a trained model (DAGMapper,
//! "Topology Extraction"), written as GeoJSON, optionally Lanelet2 and an overlay PNG.

use crate::bundled::Provenance;
use crate::models::{Model, load_chosen_model, map_raster, model_map_config, provenance};
use crate::outputs::{
    load_gt, read_bev, report_json, report_times, score_one, write_dt_overlay,
    write_events_overlay, write_graph, write_overlay, write_road_picture,
};
use anyhow::{Context, Result, bail};
use dagmap_geom::{BevGrid, Raster};
use dagmap_graph::{Evidence, EvidenceConfig, LaneGraph};
use dagmap_nn::{MapConfig, MapOutput};
use std::path::PathBuf;

// `--along`: a LAS/LAZ drive mapped crop by crop along its trajectory (part of this command).
pub mod drive;

/// Flags of `dagmap map`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// The model: a checkpoint directory (`weights.safetensors`, `config.toml`, ...), for
    /// example a run's `checkpoint/`. Default: `$DAGMAP_MODEL`, else the model embedded in the
    /// binary (`models/cpu-roi-events-ens`).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// A BEV intensity PNG with its `.json` sidecar (from `dagmap rasterize` or a synthetic
    /// crop), or a point cloud (LAS/LAZ, an Argoverse 2 sensor-log directory), rasterized first.
    pub input: PathBuf,
    /// The lane graph as GeoJSON (metres in the input's world frame; per-vertex `states` and
    /// `confidence` in the properties).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Also write Lanelet2 OSM here (origin: `--origin`, or a default when the input has no
    /// georeference).
    #[arg(long)]
    pub lanelet2: Option<PathBuf>,
    /// Lat,lon of the local frame's origin for `--lanelet2`.
    #[arg(long, value_delimiter = ',', num_args = 1)]
    pub origin: Option<Vec<f64>>,
    /// Write the input with the prediction (magenta; forks blue, merges orange) and, with
    /// `--gt`, the ground truth (green) here.
    #[arg(long)]
    pub overlay: Option<PathBuf>,
    /// Write D, the DT header's output (red; yellow above the threshold), with the initial
    /// vertices of the first pass (cyan) and of recovery (orange) and the prediction here.
    #[arg(long)]
    pub dt_overlay: Option<PathBuf>,
    /// With a model that has the event header (`[net] events`): write its fork map (blue) and
    /// merge map (orange) over the dimmed input, with the peaks the attachment used (rings)
    /// and the prediction, here.
    #[arg(long)]
    pub events_overlay: Option<PathBuf>,
    /// With an Argoverse 2 sensor log, or a LAS/LAZ cloud mapped `--along` its trajectory
    /// (then one picture per crop, `STEM_NN.png`): write the rasterized input with the road
    /// surface grown from the poses (returns on it cyan, off it red; docs/inference.md "Road
    /// surface") and the prediction, cut to it, here.
    #[arg(long)]
    pub road_overlay: Option<PathBuf>,
    /// A ground-truth lane map (any format `dagmap convert` reads) to score against and draw.
    #[arg(long)]
    pub gt: Option<PathBuf>,
    /// With `--gt`: write the scores as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Inference settings as JSON (`MapConfig`: thresholds, recovery, decoder limits).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Skip the recovery pass (the R of the ablation).
    #[arg(long)]
    pub no_recovery: bool,
    /// Metres per pixel when rasterizing a point cloud (then averaged to the model's resolution).
    #[arg(long, default_value_t = dagmap_geom::DEFAULT_METRES_PER_PIXEL)]
    pub res: f64,
    /// For a LAS/LAZ cloud in a world frame: the drive's trajectory (CSV `t,x,y,z,qw,qx,qy,qz`
    /// in the cloud's frame, as `dagmap rasterize --trajectory` reads). The cloud is cut into
    /// the paper's crops along it (`--crop-length` by `--crop-width`, oriented along the drive
    /// as in training), each mapped, and the pieces joined into one graph. Without it a cloud is
    /// rasterized north-up as one image.
    #[arg(long)]
    pub along: Option<PathBuf>,
    /// With `--along`: crop length along the drive, metres (the paper's 400).
    #[arg(long, default_value_t = 400.0)]
    pub crop_length: f64,
    /// With `--along`: crop width across the drive, metres (the paper's at most 60).
    #[arg(long, default_value_t = 60.0)]
    pub crop_width: f64,
    /// With `--along` and `--gt`: which ground truth counts as observed, as `dagmap eval
    /// --observed` (default `dense`). `sparse` is the rule an Argoverse 2 log is always scored
    /// with: use it for a cloud of a few sweeps.
    #[arg(long, value_enum)]
    pub observed: Option<crate::datasets::ObservedRule>,
    /// Where the network runs: `cpu`, `cuda` or `cuda:N` (CUDA needs a binary built with
    /// `--features cuda`).
    #[arg(long, default_value = "cpu")]
    pub device: String,
}

/// `--origin` as (lat, lon).
pub(crate) fn origin(args: &Args) -> Result<Option<(f64, f64)>> {
    Ok(match args.origin.as_deref() {
        Some([lat, lon]) => {
            dagmap_maps::check_origin(*lat, *lon).context("--origin")?;
            Some((*lat, *lon))
        }
        Some(other) => bail!("--origin takes lat,lon; got {other:?}"),
        None => None,
    })
}

/// `--along`'s request, from the flags.
fn drive_request<'a>(args: &'a Args, trajectory: &'a std::path::Path) -> Result<drive::Drive<'a>> {
    Ok(drive::Drive {
        cloud: &args.input,
        trajectory,
        output: &args.output,
        lanelet2: args.lanelet2.as_deref(),
        origin: origin(args)?,
        overlay: args.overlay.as_deref(),
        dt_overlay: args.dt_overlay.as_deref(),
        events_overlay: args.events_overlay.as_deref(),
        road_overlay: args.road_overlay.as_deref(),
        gt: args.gt.as_deref(),
        json: args.json.as_deref(),
        res: args.res,
        crop_length: args.crop_length,
        crop_width: args.crop_width,
        observed: args
            .observed
            .unwrap_or(crate::datasets::ObservedRule::Dense),
    })
}

/// Flags that contradict the model or each other, refused before any work.
fn check_flags(args: &Args, model: &Model, cfg: &MapConfig) -> Result<()> {
    if let Some(path) = &args.events_overlay
        && !model.config.net.events
    {
        bail!(
            "--events-overlay {}: the model has no event header ([net] events); models/README.md lists the ones that do",
            path.display()
        );
    }
    if args.json.is_some() && args.gt.is_none() {
        bail!("--json writes the scores against --gt: give --gt too");
    }
    if let Some(path) = &args.road_overlay {
        if !args.input.is_dir() && args.along.is_none() {
            bail!(
                "--road-overlay {}: the road surface is grown from the poses; give an Argoverse 2 log directory, or a LAS/LAZ cloud with --along TRAJECTORY",
                path.display()
            );
        }
        if cfg.road_surface.is_none() {
            bail!(
                "--road-overlay {}: the map settings turn the road surface off (\"road_surface\": null)",
                path.display()
            );
        }
    }
    if args.observed.is_some() && (args.along.is_none() || args.gt.is_none()) {
        bail!(
            "--observed chooses how a drive's ground truth is cut: it needs --along and --gt (an Argoverse 2 log is always scored with the sparse rule, a raster by its --gt as given)"
        );
    }
    Ok(())
}

/// Run `dagmap map`.
pub fn run(args: &Args) -> Result<()> {
    let dev = crate::device::open(&args.device)?;
    let model = load_chosen_model(args.model.as_deref(), &dev)?;
    let mut cfg = model_map_config(args.config.as_deref(), &model)?;
    if args.no_recovery {
        cfg.extract.recovery = false;
    }
    check_flags(args, &model, &cfg)?;
    // Every output must be writable, and --origin on the globe, before any work starts.
    origin(args)?;
    crate::check_outputs([
        Some(args.output.as_path()),
        args.lanelet2.as_deref(),
        args.json.as_deref(),
        args.overlay.as_deref(),
        args.dt_overlay.as_deref(),
        args.events_overlay.as_deref(),
        args.road_overlay.as_deref(),
    ])?;
    if args.input.is_dir() {
        if args.along.is_some() {
            bail!("--along applies to LAS/LAZ clouds; an Argoverse 2 log carries its own poses");
        }
        // A sensor log: the evidence rule and the road surface cut, not the observed-road
        // rule of aggregated scans (docs/inference.md, "Observed road").
        let cfg = MapConfig {
            observed_road: None,
            ..cfg
        };
        return run_av2(args, &model, &cfg);
    }
    if let Some(trajectory) = &args.along {
        return drive::run(&drive_request(args, trajectory)?, &model, &cfg);
    }
    let is_png = args
        .input
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("png"));
    let img = if is_png {
        read_bev(&args.input)?
    } else {
        // A LAS/LAZ cloud: rasterized in memory, north-up (so both ends of every skeleton path
        // may start a trace), its 0-255 intensity kept as the models were trained on.
        let mut src = dagmap_cloud::open_cloud(&args.input, None)?;
        let options = dagmap_cloud::RasterizeOptions {
            config: dagmap_cloud::RasterizeConfig::default(),
            batch: 1 << 20,
            ground_band: None,
        };
        let (image, _, _) =
            dagmap_cloud::rasterize_cloud(src.as_mut(), args.res, &options, &mut |_| {})?;
        if image.intensity.data().iter().all(|&i| i == 0) {
            return Err(dagmap_cloud::CloudError::NoIntensity {
                path: args.input.clone(),
            }
            .into());
        }
        cfg.extract.forward_only = false;
        image.to_u8(99.5, false).0
    };
    // The ground truth is read before mapping: a bad --gt fails before the work.
    let gt = match &args.gt {
        Some(p) => Some(load_gt(p, img.grid())?),
        None => None,
    };
    let out = map_raster(&model, &img, &cfg, &args.input)?;
    report_times(&args.input, &out);
    write_outputs(
        args,
        &img,
        &out,
        (cfg.extract.dt_threshold, &provenance(&model), cfg.evidence),
        gt,
        None,
    )
}

/// The outputs every input kind shares: GeoJSON, Lanelet2, the scores against `--gt` (read
/// already) and the overlays, all committed together.
pub(crate) fn write_outputs(
    args: &Args,
    img: &Raster<u8>,
    out: &MapOutput,
    (threshold, provenance, evidence): (f32, &Provenance, Option<EvidenceConfig>),
    gt: Option<LaneGraph>,
    road: Option<(&dagmap_cloud::RoadSurface, &[nalgebra::Point3<f64>])>,
) -> Result<()> {
    // Every boundary's evidence figures go into the GeoJSON, whether or not the rule cut.
    let ev = Evidence::from_intensity(img);
    let ec = evidence.unwrap_or_default();
    let report = match &gt {
        Some(gt) => Some(score_one(&out.graph, gt, img.grid().metres_per_pixel)?),
        None => None,
    };
    // Then every output together: one that fails leaves all the old ones as they were.
    let stage = dagmap_geom::OutputStage::begin();
    let lanelet2_note = write_graph(
        &out.graph,
        &args.output,
        args.lanelet2.as_deref(),
        origin(args)?,
        provenance,
        Some((&ev, &ec)),
    )?;
    if let (Some(r), Some(path)) = (&report, &args.json) {
        let json = report_json(r, provenance)?;
        dagmap_geom::write_atomically(path, |w| std::io::Write::write_all(w, &json))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(path) = &args.overlay {
        write_overlay(img, &out.graph, gt.as_ref(), path)?;
    }
    if let Some(path) = &args.dt_overlay {
        write_dt_overlay(img, out, path, threshold)?;
    }
    if let Some(path) = &args.events_overlay {
        write_events_overlay(img, out, path)?;
    }
    if let (Some(path), Some((road, poses))) = (&args.road_overlay, road) {
        write_road_picture(path, img, road, poses, &out.graph)?;
    }
    for path in stage.commit().context("committing the outputs")? {
        if Some(path.as_path()) != args.lanelet2.as_deref() {
            println!("wrote {}", path.display());
        }
    }
    if let Some(note) = lanelet2_note {
        println!("{note}");
    }
    let far = out
        .graph
        .vertices()
        .iter()
        .map(|v| ev.gap_at(v.position))
        .fold(0.0, f64::max);
    println!(
        "evidence: {} vertices, the farthest {far:.2} m from a LiDAR return (rule: {})",
        out.graph.num_vertices(),
        match evidence {
            Some(e) => format!("cut beyond {} m", e.max_gap_m),
            None => "off".into(),
        }
    );
    if let Some(r) = &report {
        println!("{}", r.to_markdown("dagmap map"));
    }
    Ok(())
}

/// Length (metres) of the crop cut around an Argoverse 2 log, along the vehicle's heading.
pub const AV2_CROP_LENGTH_M: f64 = 200.0;
/// Width (metres) of that crop.
pub const AV2_CROP_WIDTH_M: f64 = 60.0;

/// An Argoverse 2 sensor log: every sweep in the city frame, rasterized into one crop along
/// the vehicle's heading at the middle sweep (so +u is the direction of travel, as in the crops
/// the model was trained on), with the sensor's own 0-255 intensity (not rescaled, as in
/// training). The ground truth (`--gt`) is cut to the crop and to its scanned road.
fn run_av2(args: &Args, model: &Model, cfg: &MapConfig) -> Result<()> {
    use dagmap_cloud::{Av2Cloud, RasterizeConfig, RasterizeOptions};
    let mut src = Av2Cloud::open(&args.input)?;
    let log = src.log();
    if log.sweeps.is_empty() {
        bail!("{}: the log has no LiDAR sweeps", args.input.display());
    }
    let (t_mid, _) = log.sweeps[log.sweeps.len() / 2];
    let pose = log.pose_at(t_mid);
    let sweeps = log.sweeps.len();
    let poses_in_world: Vec<nalgebra::Point3<f64>> =
        log.poses.iter().map(|p| p.translation.into()).collect();
    let (_, _, yaw) = pose.rotation.euler_angles();
    let centre = dagmap_geom::Point2::new(pose.translation.x, pose.translation.y);
    let grid = BevGrid::oriented(centre, yaw, AV2_CROP_LENGTH_M, AV2_CROP_WIDTH_M, args.res)?;
    let bounds = dagmap_cloud::cloud_bounds(&mut src, 1 << 20)?;
    let options = RasterizeOptions {
        config: RasterizeConfig {
            z_floor_m: bounds.min_z - 1.0,
            ..RasterizeConfig::default()
        },
        batch: 1 << 20,
        ground_band: None,
    };
    let (image, _) = dagmap_cloud::rasterize(&mut src, &[grid], &options, &mut |_| {})?
        .pop()
        .expect("one grid, one image");
    let img = image.intensity.map(|&v| v.min(255) as u8);
    println!(
        "{}: {} sweeps, {} points into a {:.0} m x {:.0} m crop along the heading ({} x {} px)",
        args.input.display(),
        sweeps,
        bounds.points,
        AV2_CROP_LENGTH_M,
        AV2_CROP_WIDTH_M,
        grid.width,
        grid.height
    );
    let gt = match &args.gt {
        Some(p) => {
            let world = crate::outputs::load(p, None)?;
            let in_crop = world.clipped_to_grid(&grid)?;
            // One or two sweeps: a cell is seen with a single return, gaps up to 2 m bridged.
            Some(dagmap_graph::observed_gt_with(&in_crop, &img, 0.0, 2)?)
        }
        None => None,
    };
    let road = grow_road(&image, &poses_in_world, cfg)?;
    let mut out = map_raster(model, &img, cfg, &args.input)?;
    if let Some(road) = &road {
        // After the evidence rule: cut what the network drew off the road surface.
        out.graph = dagmap_nn::cut_to_road(&out.graph, road, cfg)?;
    }
    report_times(&args.input, &out);
    write_outputs(
        args,
        &img,
        &out,
        (cfg.extract.dt_threshold, &provenance(model), cfg.evidence),
        gt,
        road.as_ref().map(|r| (r, poses_in_world.as_slice())),
    )
}

/// The road surface grown over a sensor log's scan from its poses (`None` when the model's
/// `map.json` turns it off), with a line about how much of the scan it holds.
fn grow_road(
    image: &dagmap_cloud::BevImage,
    poses_in_world: &[nalgebra::Point3<f64>],
    cfg: &MapConfig,
) -> Result<Option<dagmap_cloud::RoadSurface>> {
    let Some(rc) = &cfg.road_surface else {
        return Ok(None);
    };
    let road = dagmap_cloud::RoadSurface::grow(image, poses_in_world, rc)
        .context("growing the road surface from the log's poses")?;
    println!(
        "road surface: {:.0}% of the cells with returns, grown from {} poses; lines off it are cut",
        100.0 * road.covered_share(),
        poses_in_world.len()
    );
    Ok(Some(road))
}
