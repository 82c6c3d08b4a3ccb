//! `dagmap score`: the paper's metrics between a predicted and a ground-truth lane graph.

use crate::overlay::{GROUND_TRUTH, Overlay, PREDICTION};
use anyhow::{Context, Result};
use dagmap_geom::write_atomically;
use dagmap_graph::AttachOptions;
use dagmap_maps::read_geojson_any;
use dagmap_metrics::{Evaluator, EventsByOrigin, MetricsConfig, Report, events_by_origin};
use std::path::PathBuf;

/// Flags of `dagmap score`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Predicted lane graph (GeoJSON FeatureCollection of lane-boundary LineStrings).
    #[arg(long)]
    pub pred: PathBuf,
    /// Ground-truth lane graph (GeoJSON).
    #[arg(long)]
    pub gt: PathBuf,
    /// Metres per pixel of the evaluated raster: turns the pixel thresholds into metres.
    #[arg(long, default_value_t = dagmap_geom::DEFAULT_METRES_PER_PIXEL)]
    pub res: f64,
    /// Thresholds in pixels.
    #[arg(long, value_delimiter = ',', default_values_t = [2.0, 3.0, 5.0, 10.0])]
    pub thresholds: Vec<f64>,
    /// Tolerance (metres) for a fork start / merge end to lie on its parent / target.
    #[arg(long, default_value_t = 0.5)]
    pub attach_tolerance: f64,
    /// Write the report as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write a PNG of both graphs here (ground truth green, prediction magenta, forks blue,
    /// merges orange).
    #[arg(long)]
    pub overlay: Option<PathBuf>,
    /// Resolution of the overlay in metres per pixel.
    #[arg(long, default_value_t = 0.1)]
    pub overlay_res: f64,
}

/// Score and print; returns the report.
pub fn run(args: &Args) -> Result<Report> {
    crate::check_outputs([args.json.as_deref(), args.overlay.as_deref()])?;
    let attach = AttachOptions {
        tolerance_m: args.attach_tolerance,
    };
    // Either file may be local metres or WGS84; both are put in the ground truth's frame.
    let (gt, frame) =
        read_geojson_any(&args.gt, None, &attach).context("reading the ground truth")?;
    let (pred, _) =
        read_geojson_any(&args.pred, frame, &attach).context("reading the prediction")?;
    tracing::info!(
        pred_boundaries = pred.boundary_metas().len(),
        gt_boundaries = gt.boundary_metas().len(),
        "loaded"
    );
    let config = MetricsConfig {
        thresholds_px: args.thresholds.clone(),
        metres_per_pixel: args.res,
        ..MetricsConfig::default()
    };
    let mut ev = Evaluator::new(config)?;
    ev.add(&pred, &gt).with_context(|| {
        format!(
            "scoring {} (prediction) against {} (ground truth)",
            args.pred.display(),
            args.gt.display()
        )
    })?;
    let report = ev.report();
    // The report and the overlay land together, or neither does.
    let stage = dagmap_geom::OutputStage::begin();
    if let Some(path) = &args.json {
        let json = serde_json::to_vec_pretty(&report)?;
        write_atomically(path, |w| std::io::Write::write_all(w, &json))
            .with_context(|| format!("writing {}", path.display()))?;
        tracing::info!(path = %path.display(), "wrote report");
    }
    if let Some(path) = &args.overlay {
        let mut o = Overlay::covering(&[&pred, &gt], args.overlay_res, 5.0)?;
        o.draw_graph(&gt, GROUND_TRUTH);
        o.draw_graph(&pred, PREDICTION);
        o.write_png(path)?;
        tracing::info!(path = %path.display(), "wrote overlay");
    }
    stage.commit().context("committing the outputs")?;
    println!("{}", report.to_markdown(&args.pred.display().to_string()));
    // A prediction that says what placed its events (ours does, `EventOrigin`): which of
    // them match.
    if pred
        .forks()
        .chain(pred.merges())
        .any(|v| pred.vertex(v).origin != dagmap_graph::EventOrigin::Given)
    {
        let origins = events_by_origin(&pred, &gt, EventsByOrigin::RADIUS_M);
        println!("{}", origins.to_line());
    }
    Ok(report)
}
