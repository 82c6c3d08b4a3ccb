//! `dagmap demo`: the whole pipeline on one synthetic highway crop with a fork and a merge,
//! mapped by the bundled model; every output lands in one folder.

use crate::bundled::{DEFAULT_MODEL, Provenance};
use crate::models::{load_chosen_model, map_raster, model_map_config};
use crate::outputs::{report_json, score_one, write_graph, write_overlay};
use anyhow::{Context, Result, bail};
use dagmap_geom::{Raster, RasterSidecar};
use dagmap_graph::observed_gt;
use dagmap_metrics::{EventsByOrigin, Report, events_by_origin};
use dagmap_nn::candle_core::Device;
use dagmap_synth::{CropSample, SynthConfig, World, make_area};
use std::path::{Path, PathBuf};

/// Flags of `dagmap demo`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Where the outputs go.
    #[arg(long, default_value = "dagmap-demo")]
    pub out: PathBuf,
    /// The model (a checkpoint directory). Default: `$DAGMAP_MODEL`, else the model embedded
    /// in the binary (`models/cpu-roi-events-ens`).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Seed of the synthetic highway (a dataset's areas get 64-bit seeds drawn from the
    /// dataset's seed, so the default world is none of the bundled models' training areas).
    #[arg(long, default_value_t = 2026)]
    pub seed: u64,
}

/// The first world from `seed` whose first crop's ground truth forks and merges (of 8 tried).
fn demo_crop(seed: u64) -> Result<(u64, CropSample)> {
    let mut config = SynthConfig::default();
    config.drive.min_passes = 2;
    config.drive.max_passes = 2;
    for k in 0..8u64 {
        let seed = seed.wrapping_add(k);
        let world = World::procedural(&config, seed)?;
        println!(
            "synthesizing a highway (seed {seed}): two LiDAR passes, rasterized at 5 cm/px ..."
        );
        let area = make_area(&world, &config, seed, None)?;
        if let Some(c) = area.crops.into_iter().next()
            && c.ground_truth.forks().count() > 0
            && c.ground_truth.merges().count() > 0
        {
            return Ok((seed, c));
        }
    }
    bail!("no world with a fork and a merge among 8 seeds from {seed}");
}

/// The scores as Markdown with what made them, in `scores.md`, and as JSON in `scores.json`;
/// `origins` says which events the network placed and which the attachment of loose ends
/// made.
fn write_scores(
    dir: &Path,
    report: &Report,
    origins: &EventsByOrigin,
    provenance: &Provenance,
) -> Result<String> {
    let md = format!(
        "{}\n{}\n\nMade by {}, model {} (sha256 {}).\n",
        report.to_markdown("dagmap (bundled model, synthetic crop)"),
        origins.to_line(),
        provenance.generator,
        provenance.model,
        provenance.model_sha256
    );
    let scores = dir.join("scores.md");
    dagmap_geom::write_atomically(&scores, |w| std::io::Write::write_all(w, md.as_bytes()))
        .with_context(|| format!("writing {}", scores.display()))?;
    let json = report_json(report, provenance)?;
    dagmap_geom::write_atomically(&dir.join("scores.json"), |w| {
        std::io::Write::write_all(w, &json)
    })?;
    Ok(md)
}

/// Run the demo.
pub fn run(args: &Args) -> Result<()> {
    let t0 = std::time::Instant::now();
    let dev = Device::Cpu;
    let model = load_chosen_model(args.model.as_deref(), &dev).with_context(|| {
        format!(
            "loading the model (without --model and ${}, the embedded {DEFAULT_MODEL})",
            crate::bundled::MODEL_ENV
        )
    })?;
    let (seed, crop) = demo_crop(args.seed)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let img: Raster<u8> = crop.image.intensity.map(|&v| v.min(255) as u8);
    let input = args.out.join("input.png");
    // The demo's files land together at the end, or none of them does.
    let stage = dagmap_geom::OutputStage::begin();
    img.write_png(&input)?;
    RasterSidecar {
        grid: crop.grid,
        crs: None,
        values: Some(format!(
            "synthetic (dagmap-synth seed {seed}): lowest-return intensity on 0-255"
        )),
    }
    .write_for(&input)?;
    let gt = observed_gt(&crop.ground_truth, &img)?;
    gt.write_geojson(&args.out.join("ground_truth.geojson"))?;
    println!(
        "mapping {} x {} px ({:.0} m x {:.0} m) with {} ...",
        img.width(),
        img.height(),
        img.width() as f64 * crop.grid.metres_per_pixel,
        img.height() as f64 * crop.grid.metres_per_pixel,
        model.origin()
    );
    let cfg = model_map_config(None, &model)?;
    let provenance = crate::models::provenance(&model);
    let out = map_raster(&model, &img, &cfg, &input)?;
    let evidence = dagmap_graph::Evidence::from_intensity(&img);
    let ec = cfg.evidence.unwrap_or_default();
    // (The closing line lists prediction.osm; the Lanelet2 counts are not repeated.)
    let _ = write_graph(
        &out.graph,
        &args.out.join("prediction.geojson"),
        Some(&args.out.join("prediction.osm")),
        None,
        &provenance,
        Some((&evidence, &ec)),
    )?;
    write_overlay(&img, &out.graph, Some(&gt), &args.out.join("overlay.png"))?;
    let report = score_one(&out.graph, &gt, crop.grid.metres_per_pixel)?;
    let origins = events_by_origin(&out.graph, &gt, EventsByOrigin::RADIUS_M);
    let md = write_scores(&args.out, &report, &origins, &provenance)?;
    stage.commit().context("committing the outputs")?;
    println!("{md}");
    let t = out.times;
    println!(
        "predicted {} boundaries ({} forks, {} merges; ground truth {} boundaries, {} forks, {} merges) in {:.1} s of mapping (features {:.1} s, decoding {:.1} s, recovery {:.1} s); {:.0} s in all",
        out.graph.boundary_metas().len(),
        out.graph.forks().count(),
        out.graph.merges().count(),
        gt.boundary_metas().len(),
        gt.forks().count(),
        gt.merges().count(),
        t.features_s + t.initial_s + t.decode_s + t.recovery_s,
        t.features_s,
        t.decode_s,
        t.recovery_s,
        t0.elapsed().as_secs_f64()
    );
    println!(
        "wrote to {}/: overlay.png (ground truth green, prediction magenta, forks blue, merges orange), prediction.geojson, prediction.osm (Lanelet2), ground_truth.geojson, input.png (+ .json), scores.md, scores.json",
        args.out.display()
    );
    Ok(())
}
