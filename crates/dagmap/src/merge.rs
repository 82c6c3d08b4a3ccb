//! `dagmap merge REGION -o region.geojson`: the mapped crops of a region joined into one lane
//! graph: their cores' graphs united, what two drives over the same road both mapped cut from
//! one of them (`without_duplicate_runs`), and boundaries stitched across the seams
//! (`stitched`), with global boundary ids. Written as GeoJSON (WGS84 when the plan's CRS is a
//! UTM system) and optionally Lanelet2.

use crate::region::Region;
use anyhow::{Context, Result, bail};
use dagmap_graph::{AttachOptions, DuplicateConfig, LaneGraph, StitchConfig};
use dagmap_maps::{GeoFrame, Lanelet2WriteOptions};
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
}

/// Every crop's graph united, each crop's boundaries renumbered after the ones before.
fn united(region: &Region, crops: usize) -> Result<(LaneGraph, String)> {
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
    let mut graph = LaneGraph::empty();
    let mut models = std::collections::BTreeSet::new();
    for k in 0..crops {
        let path = region.crop_graph(k);
        let g = LaneGraph::read_geojson(&path, &AttachOptions::default())
            .with_context(|| format!("reading {}", path.display()))?;
        graph = graph.union(&g)?;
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
    Ok((graph, models.into_iter().next().unwrap_or_default()))
}

/// Run `dagmap merge`.
pub fn run(args: &Args) -> Result<()> {
    crate::check_outputs([Some(args.output.as_path()), args.lanelet2.as_deref()])?;
    let region = Region::new(&args.region);
    let plan = region.plan()?;
    let (graph, model_sha256) = united(&region, plan.crops.len())?;
    let graph = graph
        .without_duplicate_runs(&DuplicateConfig::default())?
        .stitched(&StitchConfig::default())?;
    let frame = plan.crs.as_deref().and_then(GeoFrame::from_crs);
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
    if frame.is_none() && plan.crs.is_some() {
        eprintln!(
            "note: the plan's CRS {:?} is not a UTM system dagmap knows: the outputs stay in its metres",
            plan.crs.as_deref().unwrap_or_default()
        );
    }
    Ok(())
}
