//! A survey region planned into crops (issue 21): LAS/LAZ tiles indexed by their headers (no
//! point read), every drive cut into the paper's crops along it ([`plan_drive`]'s rules, passes
//! that repeat an earlier drive's dropped too), and for each crop the tiles it needs. A
//! [`RegionPlan`] is plain data (serde): a scheduler's workers read it and each maps one crop
//! from its tiles alone ([`TileSource`]).

use crate::drive::{drop_repeats, plan_passes, split_passes};
use crate::{
    CloudError, DriveConfig, LasCloud, LasSource, PointBatch, PointSource, Result, Trajectory,
};
use dagmap_geom::{BevGrid, Point2};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The version of the plan format [`RegionPlan::parse`] reads.
pub const PLAN_FORMAT: u32 = 1;

/// One LAS/LAZ tile of a survey, as its header describes it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CloudTile {
    /// The file (absolute, so workers in any folder find it).
    pub path: PathBuf,
    /// Lowest x, y, z of its points (header bounds).
    pub min: [f64; 3],
    /// Highest x, y, z.
    pub max: [f64; 3],
    /// Points the header announces.
    pub points: u64,
    /// The CRS it declares (WKT or `EPSG:<code>`), if any.
    pub crs: Option<String>,
}

impl CloudTile {
    /// Read a tile's header (no point is read). Errors name the file.
    pub fn from_header(path: &Path) -> Result<Self> {
        let src = LasSource::open(path)?;
        let b = src.header().bounds();
        let path = std::fs::canonicalize(path).map_err(|source| CloudError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(Self {
            path,
            min: [b.min.x, b.min.y, b.min.z],
            max: [b.max.x, b.max.y, b.max.z],
            points: src.total_points(),
            crs: src.crs(),
        })
    }

    /// Whether its xy bounds meet the axis-aligned box `lo..hi`.
    fn meets(&self, lo: Point2, hi: Point2) -> bool {
        self.min[0] <= hi.x && self.max[0] >= lo.x && self.min[1] <= hi.y && self.max[1] >= lo.y
    }
}

/// One crop of a region.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlannedCrop {
    /// Its index in [`RegionPlan::crops`] (a job array's task id).
    pub index: usize,
    /// The drive (trajectory) it was cut along, index into [`RegionPlan::drives`].
    pub drive: usize,
    /// The crop's oriented grid.
    pub grid: BevGrid,
    /// Its core: what of its mapping the region keeps.
    pub core: BevGrid,
    /// The tiles it needs (indices into [`RegionPlan::tiles`]), those whose bounds meet it.
    pub tiles: Vec<usize>,
}

/// A region planned into crops ([`plan_region`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RegionPlan {
    /// [`PLAN_FORMAT`].
    pub format: u32,
    /// The coordinate reference system of the tiles and every output (`--crs`, else the
    /// tiles' own); `None`: a local frame.
    pub crs: Option<String>,
    /// How the drives were cut.
    pub drive_config: DriveConfig,
    /// Elevation floor for rasterizing (the lowest tile's minimum less a metre).
    pub z_floor_m: f64,
    /// The tiles.
    pub tiles: Vec<CloudTile>,
    /// The trajectory files, one per drive.
    pub drives: Vec<PathBuf>,
    /// The crops, drive by drive, in driving order.
    pub crops: Vec<PlannedCrop>,
}

/// Plan a region: `tiles` (from [`CloudTile::from_header`]) and one trajectory per drive, in
/// `crs` (or the tiles' declared one; tiles declaring different ones are refused). A pass of
/// a later drive that repeats an earlier drive's road is dropped, as a repeated pass of one
/// drive is; crops that no tile meets are left out.
pub fn plan_region(
    tiles: Vec<CloudTile>,
    drives: &[Trajectory],
    crs: Option<String>,
    cfg: &DriveConfig,
) -> Result<RegionPlan> {
    if tiles.is_empty() {
        return Err(CloudError::Config {
            reason: "a region needs at least one LAS/LAZ tile".into(),
        });
    }
    let crs = match crs {
        Some(c) => Some(c),
        None => {
            let mut declared = tiles.iter().filter_map(|t| t.crs.clone());
            let first = declared.next();
            if let Some(other) = declared.find(|c| Some(c) != first.as_ref()) {
                return Err(CloudError::Config {
                    reason: format!(
                        "the tiles declare different CRSs ({:?} and {other:?}): give --crs to say which holds",
                        first.unwrap_or_default()
                    ),
                });
            }
            first
        }
    };
    // Every drive's passes, in order, then the repeats of earlier ones dropped.
    let mut passes = Vec::new();
    let mut pass_drive = Vec::new();
    for (d, traj) in drives.iter().enumerate() {
        for p in split_passes(traj, cfg)? {
            passes.push(p);
            pass_drive.push(d);
        }
    }
    let kept = drop_repeats(passes, cfg)?;
    if kept.is_empty() {
        return Err(CloudError::Config {
            reason: format!(
                "no drive moves more than {} m: nothing to cut crops along",
                cfg.min_pose_spacing_m
            ),
        });
    }
    let kept_drive: Vec<usize> = kept.iter().map(|(k, _)| pass_drive[*k]).collect();
    let plan = plan_passes(kept.into_iter().map(|k| k.1).collect(), cfg)?;
    let mut crops = Vec::new();
    for c in plan.crops {
        let (lo, hi) = c.grid.world_box();
        let needs: Vec<usize> = (0..tiles.len())
            .filter(|&t| tiles[t].meets(lo, hi))
            .collect();
        if needs.is_empty() {
            continue;
        }
        crops.push(PlannedCrop {
            index: crops.len(),
            drive: kept_drive[c.pass],
            grid: c.grid,
            core: c.core,
            tiles: needs,
        });
    }
    let z_floor_m = tiles.iter().map(|t| t.min[2]).fold(f64::INFINITY, f64::min) - 1.0;
    Ok(RegionPlan {
        format: PLAN_FORMAT,
        crs,
        drive_config: *cfg,
        z_floor_m,
        tiles,
        drives: drives.iter().map(|t| t.path.clone()).collect(),
        crops,
    })
}

impl RegionPlan {
    /// Parse a plan's JSON; `origin` names it in errors. Refuses other format versions, crop
    /// indices out of order and tile references out of range.
    pub fn parse(text: &str, origin: &Path) -> Result<Self> {
        let bad = |what: &'static str, reason: String| CloudError::Format {
            path: origin.to_path_buf(),
            what,
            reason,
        };
        let plan: RegionPlan = serde_json::from_str(text)
            .map_err(|e| bad("reading the region plan", e.to_string()))?;
        if plan.format != PLAN_FORMAT {
            return Err(bad(
                "reading the region plan",
                format!(
                    "format {} (this dagmap reads format {PLAN_FORMAT})",
                    plan.format
                ),
            ));
        }
        for (k, c) in plan.crops.iter().enumerate() {
            if c.index != k {
                return Err(bad("crop", format!("crop {k} says it is crop {}", c.index)));
            }
            if let Some(t) = c.tiles.iter().find(|&&t| t >= plan.tiles.len()) {
                return Err(bad(
                    "crop",
                    format!(
                        "crop {k} needs tile {t}, and the plan lists {}",
                        plan.tiles.len()
                    ),
                ));
            }
            if c.drive >= plan.drives.len().max(1) {
                return Err(bad("crop", format!("crop {k} names drive {}", c.drive)));
            }
        }
        Ok(plan)
    }

    /// Read a plan file.
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| CloudError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Write it atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        let json = serde_json::to_vec_pretty(self).map_err(|e| CloudError::Format {
            path: path.to_path_buf(),
            what: "writing the region plan",
            reason: e.to_string(),
        })?;
        dagmap_geom::write_atomically(path, |w| std::io::Write::write_all(w, &json)).map_err(
            |source| CloudError::Io {
                path: path.to_path_buf(),
                source,
            },
        )
    }

    /// The points of crop `index`'s tiles, read one tile after another.
    pub fn crop_source(&self, index: usize) -> Result<TileSource> {
        let crop = self.crops.get(index).ok_or_else(|| CloudError::Config {
            reason: format!(
                "crop {index}: the plan has {} crops (0 to {})",
                self.crops.len(),
                self.crops.len().saturating_sub(1)
            ),
        })?;
        TileSource::open(crop.tiles.iter().map(|&t| self.tiles[t].path.as_path()))
    }
}

/// Several LAS/LAZ tiles read as one point source, one after another. Errors name the tile.
pub struct TileSource {
    tiles: Vec<LasCloud>,
    current: usize,
}

impl TileSource {
    /// Open every tile (headers only until read).
    pub fn open<'a>(paths: impl IntoIterator<Item = &'a Path>) -> Result<Self> {
        let tiles = paths
            .into_iter()
            .map(LasCloud::open)
            .collect::<Result<Vec<_>>>()?;
        if tiles.is_empty() {
            return Err(CloudError::Config {
                reason: "a tile source needs at least one tile".into(),
            });
        }
        Ok(Self { tiles, current: 0 })
    }
}

impl PointSource for TileSource {
    fn path(&self) -> &Path {
        self.tiles[self.current.min(self.tiles.len() - 1)].path()
    }

    fn total_points(&self) -> Option<u64> {
        self.tiles.iter().map(|t| t.total_points()).sum()
    }

    fn declared_bounds(&self) -> Option<(Point2, Point2, f64)> {
        self.tiles
            .iter()
            .map(|t| t.declared_bounds())
            .try_fold(None, |acc: Option<(Point2, Point2, f64)>, b| {
                let (lo, hi, z) = b?;
                Some(Some(match acc {
                    None => (lo, hi, z),
                    Some((alo, ahi, az)) => (
                        Point2::new(alo.x.min(lo.x), alo.y.min(lo.y)),
                        Point2::new(ahi.x.max(hi.x), ahi.y.max(hi.y)),
                        az.min(z),
                    ),
                }))
            })
            .flatten()
    }

    fn crs(&self) -> Option<String> {
        self.tiles[0].crs()
    }

    fn next_batch(&mut self, max: usize, batch: &mut PointBatch) -> Result<bool> {
        while self.current < self.tiles.len() {
            if self.tiles[self.current].next_batch(max, batch)? {
                return Ok(true);
            }
            self.current += 1;
        }
        batch.clear();
        Ok(false)
    }

    fn rewind(&mut self) -> Result<()> {
        for t in &mut self.tiles {
            t.rewind()?;
        }
        self.current = 0;
        Ok(())
    }
}
