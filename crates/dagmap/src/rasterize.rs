//! `dagmap rasterize`: a point cloud to the lowest-return BEV intensity image.

use anyhow::{Context, Result, bail};
use dagmap_cloud::{
    BevImage, CloudError, GroundBand, RasterizeConfig, RasterizeOptions, Trajectory, open_cloud,
    rasterize_cloud,
};
use dagmap_geom::{Raster, RasterSidecar};
use dagmap_graph::LaneGraph;
use std::path::PathBuf;

/// Flags of `dagmap rasterize`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Point cloud: LAS or LAZ, or an Argoverse 2 sensor-log directory (all its sweeps, in the
    /// city frame).
    pub input: PathBuf,
    /// Output PNG (8-bit intensity); a `.json` sidecar with the grid is written beside it.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Metres per pixel (the paper: 0.05).
    #[arg(long, default_value_t = dagmap_geom::DEFAULT_METRES_PER_PIXEL)]
    pub res: f64,
    /// Percentile of the covered pixels' intensity mapped to 255 in the 8-bit image, when some
    /// intensity exceeds 255 (16-bit LAS); intensities all within 0-255 (Argoverse 2, our
    /// simulator: the scale the models were trained on) are written as they are.
    #[arg(long, default_value_t = 99.5)]
    pub percentile: f64,
    /// Scale by `--percentile` even when every intensity is within 0-255.
    #[arg(long)]
    pub rescale: bool,
    /// Also write the raw 16-bit intensity here.
    #[arg(long)]
    pub raw16: Option<PathBuf>,
    /// Also write the points per pixel here (16-bit, saturating).
    #[arg(long)]
    pub coverage: Option<PathBuf>,
    /// Largest raster, in bytes of working memory.
    #[arg(long, default_value_t = dagmap_geom::DEFAULT_MAX_RASTER_BYTES)]
    pub max_raster_bytes: usize,
    /// Points read per batch (1 to 2^26).
    #[arg(long, default_value_t = 1 << 20, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=1 << 26))]
    pub batch: usize,
    /// For a LAS/LAZ cloud recorded in the sensor frame: a CSV trajectory (`t,x,y,z,qw,qx,qy,qz`,
    /// time in the cloud's GPS time) that moves each point into the world at its time.
    #[arg(long)]
    pub trajectory: Option<PathBuf>,
    /// Keep only returns within this many metres of a local ground estimate (median lowest
    /// elevation per 2 m cell, from a first pass over the cloud): drops echoes below the road.
    #[arg(long)]
    pub ground_band: Option<f64>,
    /// Draw this lane map (any format `dagmap convert` reads) over the image into `--overlay-out`.
    #[arg(long)]
    pub overlay: Option<PathBuf>,
    /// Where the overlay PNG goes (default: the output name with `-overlay` added).
    #[arg(long)]
    pub overlay_out: Option<PathBuf>,
}

/// The rasterizer's settings from the flags.
fn options(args: &Args) -> RasterizeOptions {
    RasterizeOptions {
        config: RasterizeConfig {
            max_raster_bytes: args.max_raster_bytes,
            ..RasterizeConfig::default()
        },
        batch: args.batch,
        ground_band: args.ground_band.map(|width| GroundBand {
            below_m: width,
            above_m: width,
            ..GroundBand::default()
        }),
    }
}

/// The cloud rasterized north-up with a progress bar over its points: the image, the points
/// inside it, the points read, and the cloud's CRS.
fn rasterize_with_progress(args: &Args) -> Result<(BevImage, usize, u64, Option<String>)> {
    let trajectory = match &args.trajectory {
        Some(t) => Some(Trajectory::read_csv(t)?),
        None => None,
    };
    let mut src = open_cloud(&args.input, trajectory)?;
    let crs = src.crs();
    let bar = indicatif::ProgressBar::new(src.total_points().unwrap_or(0));
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} rasterizing {bar:40} {pos}/{len} points ({per_sec}, {eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let (image, inside, bounds) =
        rasterize_cloud(src.as_mut(), args.res, &options(args), &mut |n| {
            bar.set_position(n)
        })?;
    bar.finish_and_clear();
    if image.intensity.data().iter().all(|&i| i == 0) {
        return Err(CloudError::NoIntensity {
            path: args.input.clone(),
        }
        .into());
    }
    Ok((image, inside, bounds.points, crs))
}

/// `--overlay`: the map over the image, at `--overlay-out` or `STEM-overlay.png`; returns
/// where.
fn write_map_overlay(args: &Args, u8img: &Raster<u8>, graph: &LaneGraph) -> Result<PathBuf> {
    let out = args.overlay_out.clone().unwrap_or_else(|| {
        let stem = args
            .output
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("bev");
        args.output.with_file_name(format!("{stem}-overlay.png"))
    });
    let mut o = crate::overlay::Overlay::on_gray(u8img);
    o.draw_graph(
        graph,
        crate::overlay::GraphStyle {
            colour: [40, 220, 90],
            radius_px: 0.5,
        },
    );
    o.write_png(&out)?;
    Ok(out)
}

/// Rasterize a cloud.
pub fn run(args: &Args) -> Result<()> {
    if !(0.0..=100.0).contains(&args.percentile) {
        bail!("--percentile must be within 0..=100");
    }
    // Every output must be writable, and every input is read and checked, before any output
    // is written.
    let sidecar = PathBuf::from(format!("{}.json", args.output.display()));
    crate::check_outputs([
        Some(args.output.as_path()),
        Some(sidecar.as_path()),
        args.raw16.as_deref(),
        args.coverage.as_deref(),
        args.overlay_out.as_deref(),
    ])?;
    let overlay_graph = match &args.overlay {
        Some(map) => Some(crate::outputs::load(map, None)?),
        None => None,
    };
    let (image, inside, total, crs) = rasterize_with_progress(args)?;
    let grid = *image.intensity.grid();
    let (u8img, scaled_by) = image.to_u8(args.percentile, args.rescale);
    // All outputs (image, sidecar, raw, coverage, overlay) land together or not at all.
    let stage = dagmap_geom::OutputStage::begin();
    u8img.write_png(&args.output)?;
    RasterSidecar {
        grid,
        crs,
        values: Some(match scaled_by {
            Some(p) => format!(
                "intensity of the lowest return per pixel, linearly scaled so that {p} (the {} percentile) is 255",
                args.percentile
            ),
            None => "intensity of the lowest return per pixel, as recorded (0-255)".to_string(),
        }),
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
    let overlay_written = match &overlay_graph {
        Some(graph) => Some(write_map_overlay(args, &u8img, graph)?),
        None => None,
    };
    stage.commit().context("committing the outputs")?;
    if let Some(out) = overlay_written {
        println!("wrote {} (the map over the image)", out.display());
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
