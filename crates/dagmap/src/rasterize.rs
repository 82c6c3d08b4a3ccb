//! `dagmap rasterize`: a point cloud to the lowest-return BEV intensity image.

use anyhow::{Context, Result, bail};
use dagmap_cloud::{
    Av2Log, CloudError, GroundBand, GroundModel, LasSource, LowestReturnRaster, PointBatch,
    RasterizeConfig, Trajectory,
};
use dagmap_geom::{BevGrid, Point2, RasterSidecar};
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

impl Args {
    /// The defaults of the command line for `input` -> `output` at `res` m/px (what `dagmap map`
    /// runs on a point cloud).
    pub fn for_map(input: &std::path::Path, output: &std::path::Path, res: f64) -> Self {
        Self {
            input: input.to_path_buf(),
            output: output.to_path_buf(),
            res,
            percentile: 99.5,
            rescale: false,
            raw16: None,
            coverage: None,
            max_raster_bytes: dagmap_geom::DEFAULT_MAX_RASTER_BYTES,
            batch: 1 << 20,
            trajectory: None,
            ground_band: None,
            overlay: None,
            overlay_out: None,
        }
    }
}

/// Where the points come from.
enum Source {
    Las(LasSource),
    Av2 { log: Av2Log, next: usize },
}

impl Source {
    fn open(path: &std::path::Path) -> Result<Self> {
        if path.is_dir() {
            Ok(Source::Av2 {
                log: Av2Log::open(path)?,
                next: 0,
            })
        } else {
            Ok(Source::Las(LasSource::open(path)?))
        }
    }

    fn next_batch(&mut self, max: usize, batch: &mut PointBatch) -> Result<bool> {
        match self {
            Source::Las(s) => Ok(s.next_batch(max, batch)?),
            Source::Av2 { log, next } => {
                if *next >= log.sweeps.len() {
                    return Ok(false);
                }
                log.read_sweep(*next, batch)?;
                *next += 1;
                Ok(true)
            }
        }
    }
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
    let mut src = Source::open(&args.input)?;
    let trajectory = match &args.trajectory {
        Some(t) if matches!(src, Source::Las(_)) => Some(Trajectory::read_csv(t)?),
        Some(_) => {
            bail!("--trajectory applies to LAS/LAZ clouds; Argoverse 2 logs carry their own poses")
        }
        None => None,
    };
    // Bounds: the LAS header's, or for a sensor log the bounds of its points (read once).
    let (lo, hi, zmin, total, first) = match &mut src {
        Source::Las(s) if trajectory.is_none() => {
            let b = s.header().bounds();
            (
                Point2::new(b.min.x, b.min.y),
                Point2::new(b.max.x, b.max.y),
                b.min.z,
                s.total_points(),
                None,
            )
        }
        Source::Las(_) => {
            // Sensor-frame cloud: a first pass through the trajectory finds the world bounds.
            let traj = trajectory.as_ref().expect("checked above");
            let mut pass = LasSource::open(&args.input)?;
            let (mut lo, mut hi, mut zmin) = (
                Point2::new(f64::INFINITY, f64::INFINITY),
                Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY),
                f64::INFINITY,
            );
            let mut one = PointBatch::default();
            while pass.next_batch(args.batch, &mut one)? {
                let first = pass.points_read() - one.len() as u64;
                traj.apply(&mut one, &args.input, first)?;
                for k in 0..one.len() {
                    lo = Point2::new(lo.x.min(one.x[k]), lo.y.min(one.y[k]));
                    hi = Point2::new(hi.x.max(one.x[k]), hi.y.max(one.y[k]));
                    zmin = zmin.min(one.z[k]);
                }
            }
            (lo, hi, zmin, pass.total_points(), None)
        }
        Source::Av2 { log, .. } => {
            let mut all = PointBatch::default();
            let mut one = PointBatch::default();
            for k in 0..log.sweeps.len() {
                log.read_sweep(k, &mut one)?;
                all.append(&one);
            }
            let fold =
                |v: &[f64], f: fn(f64, f64) -> f64, init: f64| v.iter().copied().fold(init, f);
            let lo = Point2::new(
                fold(&all.x, f64::min, f64::INFINITY),
                fold(&all.y, f64::min, f64::INFINITY),
            );
            let hi = Point2::new(
                fold(&all.x, f64::max, f64::NEG_INFINITY),
                fold(&all.y, f64::max, f64::NEG_INFINITY),
            );
            let zmin = fold(&all.z, f64::min, f64::INFINITY);
            let n = all.len() as u64;
            (lo, hi, zmin, n, Some(all))
        }
    };
    if total == 0 {
        return Err(CloudError::Empty {
            path: args.input.clone(),
            reason: "the header announces 0 points".into(),
        }
        .into());
    }
    if !(lo.x.is_finite() && lo.y.is_finite() && hi.x.is_finite() && hi.y.is_finite())
        || lo.x > hi.x
        || lo.y > hi.y
    {
        bail!(
            "{}: the bounds ({}, {}) - ({}, {}) are not a finite box",
            args.input.display(),
            lo.x,
            lo.y,
            hi.x,
            hi.y
        );
    }
    let grid = BevGrid::covering_points(lo, hi, args.res)?;
    // The georeference: what the LAS declares, or the Argoverse 2 city frame.
    let crs = match &src {
        Source::Las(s) => s.crs(),
        Source::Av2 { .. } => Some(format!(
            "Argoverse 2 city frame of log {}",
            args.input
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default()
        )),
    };
    tracing::info!(
        points = total,
        width = grid.width,
        height = grid.height,
        "rasterizing"
    );
    let config = RasterizeConfig {
        max_raster_bytes: args.max_raster_bytes,
        z_floor_m: zmin - 1.0,
        ..RasterizeConfig::default()
    };
    let feed = |raster: &mut LowestReturnRaster, label: &str| -> Result<usize> {
        let bar = indicatif::ProgressBar::new(total);
        bar.set_style(
            indicatif::ProgressStyle::with_template(&format!(
                "{{spinner}} {label} {{bar:40}} {{pos}}/{{len}} points ({{per_sec}}, {{eta}})"
            ))
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        let mut inside = 0usize;
        if let Some(all) = &first {
            inside += raster.add(&all.x, &all.y, &all.z, &all.intensity);
            bar.set_position(total);
        } else {
            let mut src = Source::open(&args.input)?;
            let mut batch = PointBatch::default();
            let mut read = 0u64;
            while src.next_batch(args.batch, &mut batch)? {
                if let Some(t) = &trajectory {
                    t.apply(&mut batch, &args.input, read)?;
                }
                inside += raster.add(&batch.x, &batch.y, &batch.z, &batch.intensity);
                read += batch.len() as u64;
                bar.set_position(read);
            }
        }
        bar.finish_and_clear();
        if inside == 0 {
            return Err(CloudError::Empty {
                path: args.input.clone(),
                reason: "no point falls inside its own bounds".into(),
            }
            .into());
        }
        Ok(inside)
    };
    drop(src);
    let mut raster = LowestReturnRaster::new(grid, config)?;
    let mut inside = feed(&mut raster, "lowest return")?;
    if let Some(width) = args.ground_band {
        let band = GroundBand {
            below_m: width,
            above_m: width,
            ..GroundBand::default()
        };
        let model = GroundModel::from_image(&raster.finish()?, &band)?;
        raster = LowestReturnRaster::new(grid, config)?;
        raster.set_ground(model, band)?;
        inside = feed(&mut raster, "within the ground band")?;
    }
    let image = raster.finish()?;
    if image.intensity.data().iter().all(|&i| i == 0) {
        return Err(CloudError::NoIntensity {
            path: args.input.clone(),
        }
        .into());
    }
    let (u8img, scaled_by) = image.to_u8(args.percentile, args.rescale);
    // All outputs (image, sidecar, raw, coverage, overlay) land together or not at all.
    let stage = dagmap_geom::OutputStage::begin();
    u8img.write_png(&args.output)?;
    RasterSidecar {
        grid,
        crs: crs.clone(),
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
    let mut overlay_written = None;
    if let Some(graph) = &overlay_graph {
        let out = args.overlay_out.clone().unwrap_or_else(|| {
            let stem = args
                .output
                .file_stem()
                .and_then(|s| s.to_str())
                .unwrap_or("bev");
            args.output.with_file_name(format!("{stem}-overlay.png"))
        });
        let mut o = crate::overlay::Overlay::on_gray(&u8img);
        o.draw_graph(
            graph,
            crate::overlay::GraphStyle {
                colour: [40, 220, 90],
                radius_px: 0.5,
            },
        );
        o.write_png(&out)?;
        overlay_written = Some(out);
    }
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
