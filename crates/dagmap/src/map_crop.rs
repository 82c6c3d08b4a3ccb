//! `dagmap map-crop REGION --index N`: one crop of a planned region mapped from its own tiles
//! (`Model::map_drive` on a one-crop plan), its core's lane graph written to
//! `REGION/crops/NNNNN.geojson` and then its status. Idempotent: a crop already done is
//! skipped unless `--force`. The index comes from `--index`, Slurm's `SLURM_ARRAY_TASK_ID` or
//! Kubernetes' `JOB_COMPLETION_INDEX`.

use crate::models::{load_chosen_model, model_map_config, provenance};
use crate::region::{CropStatus, Region, task_index};
use anyhow::{Context, Result};
use dagmap_cloud::{DriveCrop, DrivePlan, RasterizeConfig};
use dagmap_nn::DriveMapOptions;
use std::path::PathBuf;

/// Flags of `dagmap map-crop`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// The region folder (`dagmap plan --out`).
    pub region: PathBuf,
    /// The crop; default `$SLURM_ARRAY_TASK_ID`, else `$JOB_COMPLETION_INDEX`.
    #[arg(long)]
    pub index: Option<usize>,
    /// Map it again even when it is done.
    #[arg(long)]
    pub force: bool,
    /// The model folder. Default: `$DAGMAP_MODEL`, else the embedded `models/cpu-roi-events-ens`.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Inference settings as JSON (`MapConfig`), replacing the model's `map.json`.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Where the network runs: `cpu`, `cuda` or `cuda:N`.
    #[arg(long, default_value = "cpu")]
    pub device: String,
}

/// Crop `k`'s graph and image (with its georeference), committed together.
fn write_crop(
    region: &Region,
    k: usize,
    grid: dagmap_geom::BevGrid,
    crs: Option<String>,
    mapped: &dagmap_nn::DriveMap,
    made_by: &crate::bundled::Provenance,
) -> Result<()> {
    std::fs::create_dir_all(region.crops_dir())
        .with_context(|| format!("creating {}", region.crops_dir().display()))?;
    let path = region.crop_graph(k);
    // The graph and the image land together; the status after them says the crop is done.
    let stage = dagmap_geom::OutputStage::begin();
    mapped
        .graph
        .write_geojson_with(&path, &made_by.json())
        .with_context(|| format!("writing {}", path.display()))?;
    if let Some(img) = mapped.crops.first().and_then(|c| c.image.as_ref()) {
        let png = region.crop_raster(k);
        img.write_png(&png)?;
        let sidecar = dagmap_geom::RasterSidecar {
            grid,
            crs,
            values: Some("intensity of the lowest return per pixel (0-255)".into()),
        };
        sidecar.write_for(&png)?;
        sidecar.write_georeference(&png)?;
    }
    stage.commit().context("committing the outputs")?;
    Ok(())
}

/// Run `dagmap map-crop`.
pub fn run(args: &Args) -> Result<()> {
    let t0 = std::time::Instant::now();
    let region = Region::new(&args.region);
    let plan = region.plan()?;
    let k = task_index(args.index)?;
    let crop = plan.crops.get(k).with_context(|| {
        format!(
            "crop {k}: {} has {} crops (0 to {})",
            region.plan_path().display(),
            plan.crops.len(),
            plan.crops.len().saturating_sub(1)
        )
    })?;
    if !args.force
        && let Some(s) = region.status(k)
    {
        println!(
            "crop {k}: done already ({} boundaries; --force maps it again)",
            s.boundaries
        );
        return Ok(());
    }
    let dev = crate::device::open(&args.device)?;
    let model = load_chosen_model(args.model.as_deref(), &dev)?;
    let cfg = model_map_config(args.config.as_deref(), &model)?;
    let mut source = plan.crop_source(k)?;
    let one = DrivePlan {
        passes: Vec::new(),
        crops: vec![DriveCrop {
            grid: crop.grid,
            core: crop.core,
            pass: 0,
        }],
    };
    let mut options = DriveMapOptions {
        keep_images: true,
        ..DriveMapOptions::default()
    };
    options.rasterize.config = RasterizeConfig {
        z_floor_m: plan.z_floor_m,
        ..RasterizeConfig::default()
    };
    let mapped = model.map_drive(&mut source, &one, &cfg, &options, &mut |_| {})?;
    let made_by = provenance(&model);
    write_crop(&region, k, crop.grid, plan.crs.clone(), &mapped, &made_by)?;
    let path = region.crop_graph(k);
    let g = &mapped.graph;
    let status = CropStatus {
        index: k,
        boundaries: g.boundary_metas().len(),
        forks: g.forks().count(),
        merges: g.merges().count(),
        mapped: mapped.crops.iter().any(|c| c.mapped),
        seconds: t0.elapsed().as_secs_f64(),
        model: made_by.model.clone(),
        model_sha256: made_by.model_sha256.clone(),
    };
    region.write_status(&status)?;
    println!(
        "crop {k}: {} boundaries, {} forks, {} merges in {:.1} s -> {}",
        status.boundaries,
        status.forks,
        status.merges,
        status.seconds,
        path.display()
    );
    Ok(())
}
