//! `dagmap merge REGION -o region.geojson`: the mapped crops of a region joined into one lane
//! graph by `dagmap_graph::CoreJoin`: their cores' graphs united, what two drives over the
//! same road both mapped cut from one of them, boundaries stitched across the seams and loose
//! ends given their forks and merges back, with global boundary ids. Written as GeoJSON (WGS84 when the plan's CRS is a
//! UTM system) and optionally Lanelet2.

use crate::region::Region;
use anyhow::{Context, Result, bail};
use dagmap_graph::{AttachOptions, CoreJoin, JoinConfig, LaneGraph};
use dagmap_maps::{GeoFrame, Lanelet2WriteOptions};
use dagmap_metrics::{Evaluator, MetricsConfig, Report, SeamConfig, SeamCounts, seam_counts};
use std::path::PathBuf;

/// Flags of `dagmap merge`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// The region folder, every crop mapped (`dagmap map-region`).
    pub region: PathBuf,
    /// The merged lane graph as GeoJSON: WGS84 (lon, lat) when the plan's CRS is UTM, else
    /// metres in the tiles' frame.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Also write Lanelet2 OSM here.
    #[arg(long)]
    pub lanelet2: Option<PathBuf>,
    /// A ground-truth map of the region (any format `dagmap convert` reads; a WGS84 GeoJSON
    /// such as `dagmap synth --survey` writes): score the merged graph against the crops'
    /// own graphs and count how boundaries come out across the seams (docs/survey.md).
    #[arg(long)]
    pub gt: Option<PathBuf>,
    /// With `--gt`: the scores as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write the crops' images mosaicked north-up (`--mosaic-res`), with the merged graph
    /// (magenta; forks blue, merges orange) and, with `--gt`, the ground truth (green) over it.
    /// The picture and a plain mosaic beside it (`STEM-mosaic.png`) carry their georeference
    /// (world file, and `.prj` / `.aux.xml` with a WKT CRS).
    #[arg(long)]
    pub overlay: Option<PathBuf>,
    /// Metres per pixel of `--overlay`.
    #[arg(long, default_value_t = 0.25)]
    pub mosaic_res: f64,
}

/// `--overlay`: the crops' images pasted into one north-up mosaic covering them all, the
/// graphs drawn over it, both georeferenced.
fn write_mosaic(
    region: &Region,
    plan: &dagmap_cloud::RegionPlan,
    graph: &LaneGraph,
    gt: Option<&LaneGraph>,
    path: &std::path::Path,
    res: f64,
) -> Result<()> {
    let mut lo = dagmap_geom::Point2::new(f64::MAX, f64::MAX);
    let mut hi = dagmap_geom::Point2::new(f64::MIN, f64::MIN);
    for c in &plan.crops {
        let (a, b) = c.grid.world_box();
        lo = dagmap_geom::Point2::new(lo.x.min(a.x), lo.y.min(a.y));
        hi = dagmap_geom::Point2::new(hi.x.max(b.x), hi.y.max(b.y));
    }
    let grid = dagmap_geom::BevGrid::covering_points(lo, hi, res)?;
    let mut mosaic = dagmap_geom::Raster::new(grid, 0u8)?;
    for c in &plan.crops {
        let img = dagmap_geom::Raster::<u8>::read_png(&region.crop_raster(c.index), c.grid)?;
        mosaic.paste_max(&img);
    }
    let stem = path
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("region");
    let plain = path.with_file_name(format!("{stem}-mosaic.png"));
    let sidecar = dagmap_geom::RasterSidecar {
        grid,
        crs: plan.crs.clone(),
        values: Some(
            "lowest-return intensity of the crops, the brightest where they overlap".into(),
        ),
    };
    mosaic.write_png(&plain)?;
    sidecar.write_for(&plain)?;
    sidecar.write_georeference(&plain)?;
    // Brightened for the eye (the plain mosaic keeps the intensities).
    crate::outputs::write_overlay(&mosaic.map(|v| v.saturating_mul(3)), graph, gt, path)?;
    sidecar.write_georeference(path)?;
    Ok(())
}

/// What `merge --gt` measures (docs/survey.md).
#[derive(Debug, serde::Serialize)]
struct Evaluation {
    /// Each crop's own graph against the ground truth in its core, pooled.
    crop_by_crop: Report,
    /// The merged graph cut to each core against the same, pooled.
    merged: Report,
    /// Seams between neighbouring cores: the crops' graphs united, before stitching.
    seams_united: SeamCounts,
    /// The same for the merged graph.
    seams_merged: SeamCounts,
    /// How many seams.
    seams: usize,
}

/// The ground truth in the plan's frame: a georeferenced map in the same UTM zone is moved by
/// the difference of the origins.
fn gt_in_plan_frame(path: &std::path::Path, frame: Option<GeoFrame>) -> Result<LaneGraph> {
    let map = crate::outputs::load_map(path, None)?;
    match (map.frame, frame) {
        (Some(g), Some(p)) if g.zone == p.zone && g.north == p.north => {
            let by = dagmap_geom::Vector2::new(
                g.origin_easting - p.origin_easting,
                g.origin_northing - p.origin_northing,
            );
            Ok(map.graph.translated(by)?)
        }
        (Some(_), Some(_)) => bail!("{}: in another UTM zone than the plan", path.display()),
        _ => Ok(map.graph),
    }
}

/// Score the merged graph and the crops' own against `gt`, and count the seams.
fn evaluate(
    region: &Region,
    plan: &dagmap_cloud::RegionPlan,
    united: &LaneGraph,
    merged: &LaneGraph,
    gt: &LaneGraph,
) -> Result<Evaluation> {
    let cfg = MetricsConfig {
        metres_per_pixel: plan.drive_config.metres_per_pixel,
        ..MetricsConfig::default()
    };
    let (mut own, mut all) = (Evaluator::new(cfg.clone())?, Evaluator::new(cfg)?);
    let mut images = Vec::with_capacity(plan.crops.len());
    for c in &plan.crops {
        let png = region.crop_raster(c.index);
        let img = dagmap_geom::Raster::<u8>::read_png(&png, c.grid)
            .with_context(|| format!("{}: map the crop again (--force)", png.display()))?;
        let gt_core = gt.clipped_in_world(&c.core)?.observed_only(
            dagmap_graph::observed_cells(&img, 0.1, 1),
            0.5,
            dagmap_graph::MIN_GT_PIECE_M,
        )?;
        let graph =
            LaneGraph::read_geojson(&region.crop_graph(c.index), &AttachOptions::default())?;
        own.add(&graph, &gt_core)?;
        all.add(&merged.clipped_in_world(&c.core)?, &gt_core)?;
        images.push(img);
    }
    let (mut seams_united, mut seams_merged, mut seams) =
        (SeamCounts::default(), SeamCounts::default(), 0);
    for k in 1..plan.crops.len() {
        let (a, b) = (&plan.crops[k - 1], &plan.crops[k]);
        // Neighbours: the same drive, the cores edge to edge.
        let east = a
            .core
            .world_from_pixel(dagmap_geom::Point2::new(a.core.width as f64, 0.0));
        let west = b.core.world_from_pixel(dagmap_geom::Point2::new(0.0, 0.0));
        if a.drive != b.drive || (east - west).norm() > 1.0 {
            continue;
        }
        seams += 1;
        let (ia, ib) = (&images[k - 1], &images[k]);
        let (oa, ob) = (
            dagmap_graph::observed_cells(ia, 0.1, 1),
            dagmap_graph::observed_cells(ib, 0.1, 1),
        );
        let observed = |p| oa(p) || ob(p);
        let sc = SeamConfig::default();
        seams_united.add(&seam_counts(gt, united, &a.core, &b.core, observed, &sc));
        seams_merged.add(&seam_counts(gt, merged, &a.core, &b.core, observed, &sc));
    }
    Ok(Evaluation {
        crop_by_crop: own.report(),
        merged: all.report(),
        seams_united,
        seams_merged,
        seams,
    })
}

/// Print the evaluation.
fn print_evaluation(e: &Evaluation) {
    let f1 = |r: &Report, px: f64| {
        r.at(px)
            .and_then(|t| t.f1)
            .map_or("-".to_string(), |v| format!("{:.1}", 100.0 * v))
    };
    let pct = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{:.1}%", 100.0 * v));
    println!(
        "F1 at 2 / 3 px: merged {} / {}, crop by crop {} / {} (synthetic ground truth on each core's observed road)",
        f1(&e.merged, 2.0),
        f1(&e.merged, 3.0),
        f1(&e.crop_by_crop, 2.0),
        f1(&e.crop_by_crop, 3.0)
    );
    for (name, s) in [
        ("merged", &e.seams_merged),
        ("united, not stitched", &e.seams_united),
    ] {
        println!(
            "seams ({name}): {} ground-truth crossings over {} seams, {} covered on both sides, {} carried by one boundary ({} of crossings, {} of covered)",
            s.crossings,
            e.seams,
            s.covered,
            s.one_boundary,
            pct(s.share_of_crossings()),
            pct(s.share_of_covered())
        );
    }
}

/// Every crop's graph in one join (`dagmap_graph::CoreJoin`), and the model that mapped them.
fn united(region: &Region, crops: usize) -> Result<(CoreJoin, String)> {
    let missing: Vec<usize> = (0..crops).filter(|&k| region.status(k).is_none()).collect();
    if !missing.is_empty() {
        let shown: Vec<String> = missing.iter().take(10).map(|k| k.to_string()).collect();
        bail!(
            "{}: {} of {crops} crops are not mapped yet ({}{}): run `dagmap map-region {}`",
            region.dir.display(),
            missing.len(),
            shown.join(", "),
            if missing.len() > 10 { ", ..." } else { "" },
            region.dir.display()
        );
    }
    let mut join = CoreJoin::new();
    let mut models = std::collections::BTreeSet::new();
    for k in 0..crops {
        let path = region.crop_graph(k);
        let g = LaneGraph::read_geojson(&path, &AttachOptions::default())
            .with_context(|| format!("reading {}", path.display()))?;
        join.add_clipped(&g)?;
        if let Some(s) = region.status(k) {
            models.insert(s.model_sha256);
        }
    }
    if models.len() > 1 {
        bail!(
            "{}: the crops were mapped by {} different models: map them again with one (`dagmap map-region --force`)",
            region.dir.display(),
            models.len()
        );
    }
    Ok((join, models.into_iter().next().unwrap_or_default()))
}

/// Run `dagmap merge`.
pub fn run(args: &Args) -> Result<()> {
    crate::check_outputs([
        Some(args.output.as_path()),
        args.lanelet2.as_deref(),
        args.json.as_deref(),
        args.overlay.as_deref(),
    ])?;
    if args.json.is_some() && args.gt.is_none() {
        bail!("--json writes the scores against --gt: give --gt too");
    }
    let region = Region::new(&args.region);
    let plan = region.plan()?;
    let frame = plan.crs.as_deref().and_then(GeoFrame::from_crs);
    let gt = match &args.gt {
        Some(p) => Some(gt_in_plan_frame(p, frame)?),
        None => None,
    };
    let (join, model_sha256) = united(&region, plan.crops.len())?;
    let all = join.united().clone();
    let graph = join.finish(&JoinConfig::default())?;
    let evaluation = match &gt {
        Some(gt) => Some(evaluate(&region, &plan, &all, &graph, gt)?),
        None => None,
    };
    let stage = dagmap_geom::OutputStage::begin();
    match &frame {
        Some(f) => dagmap_maps::write_wgs84_geojson(&graph, f, &args.output)?,
        None => {
            let mut extra = serde_json::Map::new();
            extra.insert("model_sha256".into(), model_sha256.clone().into());
            graph.write_geojson_with(&args.output, &extra)?
        }
    }
    let mut lanelet2_note = None;
    if let Some(path) = &args.lanelet2 {
        let (stats, at) = dagmap_maps::write_lanelet2_placed(
            &graph,
            frame,
            None,
            &Lanelet2WriteOptions::default(),
            path,
        )?;
        lanelet2_note = Some(crate::outputs::lanelet2_written(path, &stats, at));
    }
    if let Some(path) = &args.overlay {
        write_mosaic(&region, &plan, &graph, gt.as_ref(), path, args.mosaic_res)?;
    }
    if let (Some(path), Some(e)) = (&args.json, &evaluation) {
        let json = serde_json::to_vec_pretty(e)?;
        dagmap_geom::write_atomically(path, |w| std::io::Write::write_all(w, &json))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    stage.commit().context("committing the outputs")?;
    println!(
        "wrote {} ({}): {} boundaries, {} forks, {} merges from {} crops",
        args.output.display(),
        if frame.is_some() {
            "WGS84"
        } else {
            "the tiles' frame"
        },
        graph.boundary_metas().len(),
        graph.forks().count(),
        graph.merges().count(),
        plan.crops.len()
    );
    if let Some(note) = lanelet2_note {
        println!("{note}");
    }
    if let Some(e) = &evaluation {
        print_evaluation(e);
    }
    if frame.is_none() && plan.crs.is_some() {
        eprintln!(
            "note: the plan's CRS {:?} is not a UTM system dagmap knows: the outputs stay in its metres",
            plan.crs.as_deref().unwrap_or_default()
        );
    }
    Ok(())
}
