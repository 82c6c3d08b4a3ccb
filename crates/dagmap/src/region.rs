//! The region folder the survey commands share (issue 21): `dagmap plan` writes
//! `REGION/plan.json` (a `dagmap_cloud::RegionPlan`); `dagmap map-crop` writes each crop's
//! lane graph `REGION/crops/NNNNN.geojson`, its BEV image `NNNNN.png` (sidecar `.png.json`,
//! world file `.pgw`, and with a WKT CRS `.prj` and `.png.aux.xml`: it opens in QGIS and GDAL
//! aligned with the GeoJSON) and then its status `REGION/crops/NNNNN.json`;
//! `dagmap map-region` runs the crops not done yet; `dagmap merge` joins them. A crop is done
//! when its status says so: every file is written atomically, the status last, so a crash
//! leaves either nothing or a crop to redo. Shared by those subcommands; it is no
//! subcommand's internals.

use anyhow::{Context, Result};
use dagmap_cloud::RegionPlan;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The plan's file name in a region folder.
pub const PLAN_FILE: &str = "plan.json";

/// Environment variables a scheduler sets to a job array task's index, in the order read:
/// Slurm's job arrays, Kubernetes' Indexed Jobs.
pub const INDEX_VARIABLES: [&str; 2] = ["SLURM_ARRAY_TASK_ID", "JOB_COMPLETION_INDEX"];

/// A region folder.
#[derive(Clone, Debug)]
pub struct Region {
    /// The folder.
    pub dir: PathBuf,
}

/// What a finished crop records.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CropStatus {
    /// The crop.
    pub index: usize,
    /// Boundaries, forks and merges kept in its core.
    pub boundaries: usize,
    /// Forks.
    pub forks: usize,
    /// Merges.
    pub merges: usize,
    /// Whether the crop held any return (one without has an empty graph).
    pub mapped: bool,
    /// Seconds it took.
    pub seconds: f64,
    /// The model that mapped it and its SHA-256.
    pub model: String,
    /// See `model`.
    pub model_sha256: String,
}

impl Region {
    /// The region at `dir`.
    pub fn new(dir: &Path) -> Self {
        Self {
            dir: dir.to_path_buf(),
        }
    }

    /// `plan.json`.
    pub fn plan_path(&self) -> PathBuf {
        self.dir.join(PLAN_FILE)
    }

    /// Read and check the plan.
    pub fn plan(&self) -> Result<RegionPlan> {
        let path = self.plan_path();
        if !path.exists() {
            anyhow::bail!(
                "{}: no region plan here (make one with `dagmap plan --out {}`)",
                path.display(),
                self.dir.display()
            );
        }
        Ok(RegionPlan::read(&path)?)
    }

    /// The crops folder.
    pub fn crops_dir(&self) -> PathBuf {
        self.dir.join("crops")
    }

    /// Crop `k`'s lane graph (world frame of the plan).
    pub fn crop_graph(&self, k: usize) -> PathBuf {
        self.crops_dir().join(format!("{k:05}.geojson"))
    }

    /// Crop `k`'s BEV image (8-bit, with its sidecar and georeference files beside it).
    pub fn crop_raster(&self, k: usize) -> PathBuf {
        self.crops_dir().join(format!("{k:05}.png"))
    }

    /// Crop `k`'s status.
    pub fn crop_status(&self, k: usize) -> PathBuf {
        self.crops_dir().join(format!("{k:05}.json"))
    }

    /// Crop `k`'s status when it is done (a status that does not parse is not done).
    pub fn status(&self, k: usize) -> Option<CropStatus> {
        let text = std::fs::read_to_string(self.crop_status(k)).ok()?;
        serde_json::from_str::<CropStatus>(&text)
            .ok()
            .filter(|s| s.index == k && self.crop_graph(k).is_file())
    }

    /// Record crop `k` as done.
    pub fn write_status(&self, status: &CropStatus) -> Result<()> {
        let path = self.crop_status(status.index);
        let json = serde_json::to_vec_pretty(status)?;
        dagmap_geom::write_atomically(&path, |w| std::io::Write::write_all(w, &json))
            .with_context(|| format!("writing {}", path.display()))
    }
}

/// The crop index: `--index`, else the first of [`INDEX_VARIABLES`] set.
pub fn task_index(flag: Option<usize>) -> Result<usize> {
    if let Some(k) = flag {
        return Ok(k);
    }
    for var in INDEX_VARIABLES {
        if let Ok(v) = std::env::var(var) {
            return v
                .trim()
                .parse()
                .with_context(|| format!("${var} = {v:?} is not a crop index"));
        }
    }
    anyhow::bail!(
        "no crop index: give --index, or run as a job array task (${} or ${})",
        INDEX_VARIABLES[0],
        INDEX_VARIABLES[1]
    )
}
