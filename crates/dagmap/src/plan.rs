//! `dagmap plan`: a survey (LAS/LAZ tiles and one trajectory per drive) planned into the
//! paper's crops along the drives, written as `REGION/plan.json`
//! (`dagmap_cloud::plan_region`). Tiles are indexed by their headers: no point is read.

use crate::region::Region;
use anyhow::{Context, Result, bail};
use dagmap_cloud::{CloudTile, DriveConfig, Trajectory, plan_region};
use std::path::PathBuf;

/// Flags of `dagmap plan`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// The survey's LAS/LAZ tiles: files or glob patterns (`'survey/*.laz'`, quoted so the
    /// shell leaves it alone); repeat or list several.
    #[arg(long, required = true, num_args = 1..)]
    pub clouds: Vec<String>,
    /// One trajectory CSV per drive (`t,x,y,z,qw,qx,qy,qz` in the tiles' frame); repeat.
    #[arg(long, required = true)]
    pub trajectory: Vec<PathBuf>,
    /// The region folder to create (`plan.json`; the crops go to `crops/`).
    #[arg(long)]
    pub out: PathBuf,
    /// The tiles' coordinate reference system (`EPSG:25832`, a WKT), when their headers do not
    /// declare it or declare it wrongly. UTM systems make the merged outputs WGS84.
    #[arg(long)]
    pub crs: Option<String>,
    /// Crop length along the drive, metres (the paper's 400).
    #[arg(long, default_value_t = 400.0)]
    pub crop_length: f64,
    /// Crop width across the drive, metres (the paper's at most 60).
    #[arg(long, default_value_t = 60.0)]
    pub crop_width: f64,
    /// Overlap of consecutive crops, metres.
    #[arg(long, default_value_t = 50.0)]
    pub overlap: f64,
    /// Metres per pixel of the crops.
    #[arg(long, default_value_t = dagmap_geom::DEFAULT_METRES_PER_PIXEL)]
    pub res: f64,
    /// Replace an existing plan (its mapped crops are deleted: they belong to the old plan).
    #[arg(long)]
    pub force: bool,
}

/// Every file a pattern names, sorted; a pattern that names nothing is an error.
fn expand(patterns: &[String]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for p in patterns {
        let mut hits: Vec<PathBuf> = glob::glob(p)
            .with_context(|| format!("--clouds {p:?}: not a valid pattern"))?
            .collect::<std::result::Result<_, _>>()
            .with_context(|| format!("--clouds {p:?}"))?;
        if hits.is_empty() {
            bail!("--clouds {p:?}: no such file");
        }
        hits.sort();
        out.extend(hits);
    }
    out.dedup();
    Ok(out)
}

/// A CRS as people name it: a WKT's own name (`WGS 84 / UTM zone 32N`), else the text.
fn crs_name(crs: &str) -> &str {
    crs.split_once('"')
        .and_then(|(_, rest)| rest.split_once('"'))
        .map_or(crs, |(name, _)| name)
}

/// Run `dagmap plan`.
pub fn run(args: &Args) -> Result<()> {
    let region = Region::new(&args.out);
    if region.plan_path().exists() && !args.force {
        bail!(
            "{} already holds a plan: pass --force to replace it (its mapped crops go too)",
            args.out.display()
        );
    }
    if args.out.exists() && !args.out.is_dir() {
        bail!("{}: exists and is not a folder", args.out.display());
    }
    let paths = expand(&args.clouds)?;
    let tiles = paths
        .iter()
        .map(|p| CloudTile::from_header(p))
        .collect::<dagmap_cloud::Result<Vec<_>>>()?;
    let drives = args
        .trajectory
        .iter()
        .map(|t| Trajectory::read_csv(t))
        .collect::<dagmap_cloud::Result<Vec<_>>>()?;
    let cfg = DriveConfig {
        crop_length_m: args.crop_length,
        crop_width_m: args.crop_width,
        overlap_m: args.overlap,
        metres_per_pixel: args.res,
        ..DriveConfig::default()
    };
    let plan = plan_region(tiles, &drives, args.crs.clone(), &cfg)?;
    if plan.crops.is_empty() {
        bail!("no crop of the drives meets a tile: are the trajectories in the tiles' frame?");
    }
    std::fs::create_dir_all(region.crops_dir())
        .with_context(|| format!("creating {}", region.crops_dir().display()))?;
    if args.force {
        for entry in std::fs::read_dir(region.crops_dir())? {
            let p = entry?.path();
            if p.is_file() {
                std::fs::remove_file(&p).with_context(|| format!("removing {}", p.display()))?;
            }
        }
    }
    plan.write(&region.plan_path())?;
    let points: u64 = plan.tiles.iter().map(|t| t.points).sum();
    println!(
        "wrote {}: {} tiles ({points} points), {} drive(s), {} crops of {:.0} m x {:.0} m; CRS {}",
        region.plan_path().display(),
        plan.tiles.len(),
        plan.drives.len(),
        plan.crops.len(),
        args.crop_length,
        args.crop_width,
        plan.crs.as_deref().map_or("none (a local frame)", crs_name)
    );
    Ok(())
}
