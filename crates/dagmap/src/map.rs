//! `dagmap map`: a BEV raster or a point cloud to a lane graph with a trained model (DAGMapper,
//! "Topology Extraction"), written as GeoJSON, optionally Lanelet2 and an overlay PNG.

use crate::bundled::{ModelChoice, Provenance};
use crate::overlay::{FORK_COLOUR, GROUND_TRUTH, GraphStyle, MERGE_COLOUR, Overlay, PREDICTION};
use anyhow::{Context, Result, bail};
use dagmap_geom::{BevGrid, Raster, RasterSidecar};
use dagmap_graph::{Evidence, EvidenceConfig, LaneGraph};
use dagmap_maps::Lanelet2WriteOptions;
use dagmap_metrics::{Evaluator, MetricsConfig, Report};
use dagmap_nn::candle_core::Device;
pub use dagmap_nn::{DtModel, MODEL_MAP_CONFIG, Model, downsample};
use dagmap_nn::{MapConfig, MapOutput, ModelFiles};
use std::path::{Path, PathBuf};

/// Flags of `dagmap map`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// The model: a checkpoint directory (`weights.safetensors`, `config.toml`, ...), for
    /// example a run's `checkpoint/`. Default: `$DAGMAP_MODEL`, else the model embedded in the
    /// binary (`models/cpu-roi`).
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
    #[arg(long, value_delimiter = ',', num_args = 2)]
    pub origin: Option<Vec<f64>>,
    /// Write the input with the prediction (magenta; forks blue, merges orange) and, with
    /// `--gt`, the ground truth (green) here.
    #[arg(long)]
    pub overlay: Option<PathBuf>,
    /// Write D, the DT header's output (red; yellow above the threshold), with the initial
    /// vertices of the first pass (cyan) and of recovery (orange) and the prediction here.
    #[arg(long)]
    pub dt_overlay: Option<PathBuf>,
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
    /// Where the network runs: `cpu`, `cuda` or `cuda:N` (CUDA needs a binary built with
    /// `--features cuda`).
    #[arg(long, default_value = "cpu")]
    pub device: String,
}

/// What made outputs of a model (the tool's version, the model's name and hash).
pub fn provenance(model: &Model) -> Provenance {
    Provenance::of(&model.files)
}

/// Load a model folder for inference.
pub fn load_model(dir: &Path, dev: &Device) -> Result<Model> {
    Ok(Model::load(dir, dev)?)
}

/// Load the model `--model` names, else `$DAGMAP_MODEL`'s, else the embedded default.
pub fn load_chosen_model(flag: Option<&Path>, dev: &Device) -> Result<Model> {
    match ModelChoice::resolve(flag) {
        ModelChoice::Flag(dir) => load_model(&dir, dev),
        choice => load_model_files(choice.files()?, dev),
    }
}

/// Load a model's files (a folder read into memory, or the embedded model) for inference.
pub fn load_model_files(files: ModelFiles, dev: &Device) -> Result<Model> {
    Ok(Model::from_files(files, dev)?)
}

/// `--origin` as (lat, lon).
pub(crate) fn origin(args: &Args) -> Result<Option<(f64, f64)>> {
    Ok(match args.origin.as_deref() {
        Some([lat, lon]) => Some((*lat, *lon)),
        Some(other) => bail!("--origin takes lat,lon; got {other:?}"),
        None => None,
    })
}

/// Load a DT-baseline model folder.
pub fn load_dt_model(dir: &Path, dev: &Device) -> Result<DtModel> {
    Ok(DtModel::load(dir, dev)?)
}

/// Map an 8-bit BEV image with `model` ([`Model::map_raster`]); errors name `what`.
pub fn map_raster(
    model: &Model,
    img: &Raster<u8>,
    cfg: &MapConfig,
    what: &Path,
) -> Result<MapOutput> {
    Ok(model.map_raster(img, cfg, &what.display().to_string())?)
}

/// Read a BEV PNG with its sidecar.
pub fn read_bev(png: &Path) -> Result<Raster<u8>> {
    let side = RasterSidecar::read_for(png)
        .with_context(|| format!("{}: a BEV PNG needs its .json sidecar", png.display()))?;
    Ok(Raster::<u8>::read_png(png, side.grid)?)
}

/// Draw the input, the ground truth (if any) and the prediction with its forks and merges.
pub fn write_overlay(
    img: &Raster<u8>,
    pred: &LaneGraph,
    gt: Option<&LaneGraph>,
    path: &Path,
) -> Result<()> {
    let mut o = Overlay::on_gray(img);
    if let Some(gt) = gt {
        o.draw_graph(gt, GROUND_TRUTH);
    }
    o.draw_graph(
        pred,
        GraphStyle {
            radius_px: 1.5,
            ..PREDICTION
        },
    );
    for v in pred.forks() {
        o.draw_dot(pred.vertex(v).position, 6.0, FORK_COLOUR);
    }
    for v in pred.merges() {
        o.draw_dot(pred.vertex(v).position, 6.0, MERGE_COLOUR);
    }
    o.write_png(path)
}

/// Colour of the first pass's initial vertices in the DT overlay.
pub const INITIAL_COLOUR: [u8; 3] = [40, 230, 240];
/// Colour of the recovery pass's initial vertices in the DT overlay.
pub const RECOVERY_COLOUR: [u8; 3] = [255, 120, 20];

/// Draw D over the input with the binarized mask, the initial vertices of both passes and the
/// predicted boundaries (thin magenta): where the Topology Extraction started and why.
pub fn write_dt_overlay(
    img: &Raster<u8>,
    out: &MapOutput,
    path: &Path,
    threshold: f32,
) -> Result<()> {
    let dt = if out.dt.grid() == img.grid() {
        out.dt.clone()
    } else {
        out.dt.resample_to(img.grid())?
    };
    let mut o = Overlay::on_dt(img, &dt, threshold)?;
    for b in out.graph.to_boundaries() {
        o.draw_line(&b.polyline, PREDICTION);
    }
    for v in &out.initial {
        o.draw_vertex(v, INITIAL_COLOUR);
    }
    for v in &out.recovery_starts {
        o.draw_vertex(v, RECOVERY_COLOUR);
    }
    o.write_png(path)
}

/// A score report as JSON, with what made the prediction (`"provenance"`).
pub fn report_json(report: &Report, provenance: &Provenance) -> Result<Vec<u8>> {
    #[derive(serde::Serialize)]
    struct WithProvenance<'a> {
        #[serde(flatten)]
        report: &'a Report,
        provenance: &'a Provenance,
    }
    Ok(serde_json::to_vec_pretty(&WithProvenance {
        report,
        provenance,
    })?)
}

/// The paper's metrics of one prediction at the raster's resolution (the pixel thresholds are
/// pixels of `mpp`).
pub fn score_one(pred: &LaneGraph, gt: &LaneGraph, mpp: f64) -> Result<Report> {
    let mut ev = Evaluator::new(MetricsConfig {
        metres_per_pixel: mpp,
        ..MetricsConfig::default()
    })?;
    ev.add(pred, gt)?;
    Ok(ev.report())
}

/// Write GeoJSON and, when asked, Lanelet2, each naming what made it (`provenance`); returns
/// the Lanelet2 line to print once the outputs are committed.
pub fn write_graph(
    graph: &LaneGraph,
    geojson: &Path,
    lanelet2: Option<&Path>,
    origin: Option<(f64, f64)>,
    provenance: &Provenance,
    evidence: Option<(&Evidence, &EvidenceConfig)>,
) -> Result<Option<String>> {
    graph
        .write_geojson_annotated(geojson, &provenance.json(), evidence)
        .with_context(|| format!("writing {}", geojson.display()))?;
    let Some(path) = lanelet2 else {
        return Ok(None);
    };
    let (stats, at) = dagmap_maps::write_lanelet2_placed(
        graph,
        None,
        origin,
        &Lanelet2WriteOptions {
            generator: provenance.generator_attr(),
            ..Lanelet2WriteOptions::default()
        },
        path,
    )?;
    Ok(Some(crate::maps::lanelet2_written(path, &stats, at)))
}

/// The inference settings for `model`: `--config`'s file when given, else the model's
/// [`MODEL_MAP_CONFIG`] when it has one, else the defaults (said on stderr: an uncalibrated
/// model maps with the default ridge setting).
pub fn model_map_config(config: Option<&Path>, model: &Model) -> Result<MapConfig> {
    match (config, model.is_calibrated()) {
        (Some(p), _) => read_map_config(Some(p)),
        (None, true) => Ok(model.map_config()?),
        (None, false) => {
            eprintln!(
                "note: {} has no {MODEL_MAP_CONFIG} (not calibrated): mapping with the default inference settings",
                model.files.origin
            );
            Ok(MapConfig::default())
        }
    }
}

/// Inference settings from a JSON file (missing fields take their defaults), or the defaults.
pub fn read_map_config(path: Option<&Path>) -> Result<MapConfig> {
    match path {
        None => Ok(MapConfig::default()),
        Some(p) => Ok(dagmap_nn::read_map_config(p)?),
    }
}

/// A ground-truth map: a synthetic crop's `gt/*.json` (a lane graph in the crop's pixel frame,
/// placed with `grid`), or any map `dagmap convert` reads (world frame).
pub fn load_gt(path: &Path, grid: &BevGrid) -> Result<LaneGraph> {
    if path.extension().is_some_and(|e| e == "json")
        && let Ok(text) = std::fs::read_to_string(path)
        && let Ok(g) = serde_json::from_str::<LaneGraph>(&text)
    {
        return Ok(g.world_from_grid_pixels(grid)?);
    }
    crate::maps::load(path, None)
}

/// Run `dagmap map`.
pub fn run(args: &Args) -> Result<()> {
    let dev = crate::device::open(&args.device)?;
    let model = load_chosen_model(args.model.as_deref(), &dev)?;
    let mut cfg = model_map_config(args.config.as_deref(), &model)?;
    if args.no_recovery {
        cfg.recovery = false;
    }
    if args.json.is_some() && args.gt.is_none() {
        bail!("--json writes the scores against --gt: give --gt too");
    }
    // Every output must be writable before any work starts.
    crate::check_outputs([
        Some(args.output.as_path()),
        args.lanelet2.as_deref(),
        args.json.as_deref(),
        args.overlay.as_deref(),
        args.dt_overlay.as_deref(),
    ])?;
    if args.input.is_dir() {
        if args.along.is_some() {
            bail!("--along applies to LAS/LAZ clouds; an Argoverse 2 log carries its own poses");
        }
        return run_av2(args, &model, &cfg);
    }
    if let Some(traj) = &args.along {
        return crate::along::run(args, traj, &model, &cfg);
    }
    let is_png = args
        .input
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("png"));
    let tmp;
    let png = if is_png {
        args.input.clone()
    } else {
        // A LAS/LAZ cloud: rasterize it first (north-up, so both ends of every skeleton path
        // may start a trace).
        tmp = tempfile::tempdir()?;
        let png = tmp.path().join("bev.png");
        crate::rasterize::run(&crate::rasterize::Args::for_map(
            &args.input,
            &png,
            args.res,
        ))?;
        cfg.forward_only = false;
        png
    };
    let img = read_bev(&png)?;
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
        (cfg.dt_threshold, &provenance(&model), cfg.evidence),
        gt,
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
    use dagmap_cloud::{Av2Log, LowestReturnRaster, PointBatch, RasterizeConfig};
    let log = Av2Log::open(&args.input)?;
    if log.sweeps.is_empty() {
        bail!("{}: the log has no LiDAR sweeps", args.input.display());
    }
    let (t_mid, _) = log.sweeps[log.sweeps.len() / 2];
    let pose = log.pose_at(t_mid);
    let (_, _, yaw) = pose.rotation.euler_angles();
    let centre = dagmap_geom::Point2::new(pose.translation.x, pose.translation.y);
    let grid = BevGrid::oriented(centre, yaw, AV2_CROP_LENGTH_M, AV2_CROP_WIDTH_M, args.res)?;
    let mut all = PointBatch::default();
    let mut one = PointBatch::default();
    for k in 0..log.sweeps.len() {
        log.read_sweep(k, &mut one)?;
        all.append(&one);
    }
    let zmin = all.z.iter().copied().fold(f64::INFINITY, f64::min);
    if !zmin.is_finite() {
        bail!("{}: the sweeps hold no points", args.input.display());
    }
    let mut raster = LowestReturnRaster::new(
        grid,
        RasterizeConfig {
            z_floor_m: zmin - 1.0,
            ..RasterizeConfig::default()
        },
    )?;
    raster.add(&all.x, &all.y, &all.z, &all.intensity);
    let img = raster.finish()?.intensity.map(|&v| v.min(255) as u8);
    println!(
        "{}: {} sweeps, {} points into a {:.0} m x {:.0} m crop along the heading ({} x {} px)",
        args.input.display(),
        log.sweeps.len(),
        all.len(),
        AV2_CROP_LENGTH_M,
        AV2_CROP_WIDTH_M,
        grid.width,
        grid.height
    );
    let gt = match &args.gt {
        Some(p) => {
            let world = crate::maps::load(p, None)?;
            let in_crop = world.clipped_to_grid(&grid)?;
            // One or two sweeps: a cell is seen with a single return, gaps up to 2 m bridged.
            Some(crate::eval::observed_gt_with(&in_crop, &img, 0.0, 2)?)
        }
        None => None,
    };
    let out = map_raster(model, &img, cfg, &args.input)?;
    report_times(&args.input, &out);
    write_outputs(
        args,
        &img,
        &out,
        (cfg.dt_threshold, &provenance(model), cfg.evidence),
        gt,
    )
}

/// Print the counts and the time per stage.
pub(crate) fn report_times(input: &Path, out: &MapOutput) {
    let t = out.times;
    println!(
        "{}: {} boundaries, {} forks, {} merges in {:.2} s (features {:.2} s, initial vertices {:.2} s, decoding {:.2} s, recovery {:.2} s)",
        input.display(),
        out.graph.boundary_metas().len(),
        out.graph.forks().count(),
        out.graph.merges().count(),
        t.features_s + t.initial_s + t.decode_s + t.recovery_s,
        t.features_s,
        t.initial_s,
        t.decode_s,
        t.recovery_s
    );
    let passes = [
        ("first pass", out.initial.len()),
        ("recovery", out.recovery_starts.len()),
    ];
    for ((name, starts), st) in passes.iter().zip(&out.stats) {
        let mut ends: Vec<String> = st.ends.iter().map(|(k, n)| format!("{k:?} {n}")).collect();
        ends.sort();
        println!(
            "  {name}: {starts} initial vertices ({} skipped), traces ended by {}; {} dropped as too short",
            st.skipped_initial,
            if ends.is_empty() {
                "-".to_string()
            } else {
                ends.join(", ")
            },
            st.dropped_traces
        );
    }
}
