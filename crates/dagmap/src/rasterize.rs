//! `dagmap rasterize`: a point cloud to the lowest-return BEV intensity image.

use anyhow::{Context, Result, bail};
use dagmap_cloud::{CloudError, LasSource, LowestReturnRaster, PointBatch, RasterizeConfig};
use dagmap_geom::{BevGrid, Point2, RasterSidecar};
use std::path::PathBuf;

/// Flags of `dagmap rasterize`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Point cloud: LAS or LAZ.
    pub input: PathBuf,
    /// Output PNG (8-bit intensity); a `.json` sidecar with the grid is written beside it.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Metres per pixel (the paper: 0.05).
    #[arg(long, default_value_t = dagmap_geom::DEFAULT_METRES_PER_PIXEL)]
    pub res: f64,
    /// Percentile of the covered pixels' intensity mapped to 255 in the 8-bit image.
    #[arg(long, default_value_t = 99.5)]
    pub percentile: f64,
    /// Also write the raw 16-bit intensity here.
    #[arg(long)]
    pub raw16: Option<PathBuf>,
    /// Also write the points per pixel here (16-bit, saturating).
    #[arg(long)]
    pub coverage: Option<PathBuf>,
    /// Largest raster, in bytes of working memory.
    #[arg(long, default_value_t = dagmap_geom::DEFAULT_MAX_RASTER_BYTES)]
    pub max_raster_bytes: usize,
    /// Points read per batch.
    #[arg(long, default_value_t = 1 << 20)]
    pub batch: usize,
}

/// Rasterize a cloud.
pub fn run(args: &Args) -> Result<()> {
    if !(0.0..=100.0).contains(&args.percentile) {
        bail!("--percentile must be within 0..=100");
    }
    let mut src = LasSource::open(&args.input)?;
    let total = src.total_points();
    if total == 0 {
        return Err(CloudError::Empty {
            path: args.input.clone(),
            reason: "the header announces 0 points".into(),
        }
        .into());
    }
    let b = src.header().bounds();
    let grid = BevGrid::covering(
        Point2::new(b.min.x, b.min.y),
        Point2::new(b.max.x, b.max.y),
        args.res,
        0.0,
    )?;
    tracing::info!(
        points = total,
        width = grid.width,
        height = grid.height,
        "rasterizing"
    );
    let config = RasterizeConfig {
        max_raster_bytes: args.max_raster_bytes,
        z_floor_m: b.min.z - 1.0,
        ..RasterizeConfig::default()
    };
    let mut raster = LowestReturnRaster::new(grid, config)?;
    let bar = indicatif::ProgressBar::new(total);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} {bar:40} {pos}/{len} points ({per_sec}, {eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut batch = PointBatch::default();
    let mut inside = 0usize;
    while src.next_batch(args.batch, &mut batch)? {
        inside += raster.add(&batch.x, &batch.y, &batch.z, &batch.intensity);
        bar.set_position(src.points_read());
    }
    bar.finish_and_clear();
    if inside == 0 {
        return Err(CloudError::Empty {
            path: args.input.clone(),
            reason: "no point falls inside its own bounds".into(),
        }
        .into());
    }
    let image = raster.finish()?;
    if image.intensity.data().iter().all(|&i| i == 0) {
        return Err(CloudError::NoIntensity {
            path: args.input.clone(),
        }
        .into());
    }
    let (u8img, p) = image.intensity_u8(args.percentile);
    u8img.write_png(&args.output)?;
    RasterSidecar {
        grid,
        crs: None,
        values: Some(format!(
            "intensity of the lowest return per pixel, linearly scaled so that {p} (the {} percentile) is 255",
            args.percentile
        )),
    }
    .write_for(&args.output)?;
    if let Some(path) = &args.raw16 {
        image
            .intensity
            .write_png(path)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(path) = &args.coverage {
        image
            .count
            .map(|&c| c.min(u32::from(u16::MAX)) as u16)
            .write_png(path)?;
    }
    println!(
        "wrote {} ({} x {} px at {} m/px): {inside} of {total} points, {} pixels covered",
        args.output.display(),
        grid.width,
        grid.height,
        args.res,
        image.covered()
    );
    Ok(())
}
