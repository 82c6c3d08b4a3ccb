//! `dagmap tile CLOUD --size S --out DIR`: one point cloud (LAS/LAZ, an Argoverse 2 log) cut
//! into square LAZ tiles, the form mobile-mapping surveys arrive in (`dagmap_cloud::write_tiles`);
//! `dagmap plan` indexes them.

use anyhow::{Context, Result, bail};
use dagmap_cloud::{open_cloud, write_tiles};
use dagmap_maps::GeoFrame;
use std::path::PathBuf;

/// Flags of `dagmap tile`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// The cloud: LAS/LAZ, or an Argoverse 2 sensor-log folder.
    pub input: PathBuf,
    /// Tile edge, metres.
    #[arg(long, default_value_t = 500.0)]
    pub size: f64,
    /// The folder for the tiles (created; it must hold no tile of this prefix yet).
    #[arg(long)]
    pub out: PathBuf,
    /// Tile file names: `PREFIX_X_Y.laz`, X and Y the lower-left corner in metres.
    #[arg(long, default_value = "tile")]
    pub prefix: String,
    /// The CRS to declare in the tiles (`EPSG:25832`, `EPSG:326ZZ`, or a WKT); default: the
    /// input's. UTM codes are written as their WKT.
    #[arg(long)]
    pub crs: Option<String>,
}

/// Run `dagmap tile`.
pub fn run(args: &Args) -> Result<()> {
    if args.out.exists() && !args.out.is_dir() {
        bail!("{}: exists and is not a folder", args.out.display());
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let taken = std::fs::read_dir(&args.out)?
        .filter_map(|e| e.ok())
        .any(|e| {
            e.file_name()
                .to_string_lossy()
                .starts_with(&format!("{}_", args.prefix))
        });
    if taken {
        bail!(
            "{} already holds {}_* tiles: choose another --out or --prefix",
            args.out.display(),
            args.prefix
        );
    }
    let mut src = open_cloud(&args.input, None)?;
    let crs = args.crs.clone().or_else(|| src.crs());
    let wkt = crs
        .as_deref()
        .map(|c| GeoFrame::from_crs(c).map_or_else(|| c.to_string(), |f| f.utm_wkt()));
    let tiles = write_tiles(
        src.as_mut(),
        args.size,
        &args.out,
        &args.prefix,
        wkt.as_deref(),
    )?;
    println!(
        "wrote {} tiles of {} m to {} (CRS {})",
        tiles.len(),
        args.size,
        args.out.display(),
        crs.as_deref().unwrap_or("none")
    );
    Ok(())
}
