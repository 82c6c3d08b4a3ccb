//! Synthetic datasets as the commands read them: which crops (`CropSet`), a crop's raster and
//! observed ground truth, a dataset's name. Shared by the subcommands.

use anyhow::{Context, Result, bail};
use dagmap_geom::Raster;
use dagmap_graph::LaneGraph;
use dagmap_synth::{Manifest, ManifestCrop};
use std::path::{Path, PathBuf};

/// Which crops of a synthetic dataset to score (`dagmap eval`, `dagmap ablation`).
#[derive(Debug, Clone, clap::Args)]
pub struct CropSet {
    /// A dataset written by `dagmap synth`.
    #[arg(long)]
    pub data: PathBuf,
    /// Which of the dataset's cross-validation splits.
    #[arg(long, default_value_t = 0)]
    pub split: usize,
    /// Which part of the split: `test`, `val`, `train`, or `all` (every crop, for a dataset
    /// the model never saw, such as worlds built from real maps).
    #[arg(long, default_value = "test")]
    pub part: String,
    /// At most this many crops (0: all).
    #[arg(long, default_value_t = 0)]
    pub limit: usize,
}

/// The crops of `part` (`test`, `val`, `train` of `split`, or `all`) of the dataset `data`, at
/// most `limit` (0: all); none is an error.
pub fn select_crops<'a>(
    manifest: &'a Manifest,
    data: &Path,
    split: usize,
    part: &str,
    limit: usize,
) -> Result<Vec<&'a ManifestCrop>> {
    let mut crops = match part {
        "all" => manifest.crops.iter().collect::<Vec<_>>(),
        "train" | "val" | "test" => manifest.crops_in(split, part),
        other => bail!("--part {other}: expected test, val, train or all"),
    };
    if crops.is_empty() {
        bail!(
            "{}: split {split} part {part} holds no crops",
            data.display()
        );
    }
    if limit > 0 {
        crops.truncate(limit);
    }
    Ok(crops)
}

/// One crop of the dataset `data`: its BEV image and its ground truth as evaluated
/// ([`dagmap_graph::observed_gt`]).
pub fn read_crop(data: &Path, c: &ManifestCrop) -> Result<(Raster<u8>, LaneGraph)> {
    let png = data.join(&c.raster);
    let img = Raster::<u8>::read_png(&png, c.grid)
        .with_context(|| format!("reading {}", png.display()))?;
    let gt_path = data.join(&c.ground_truth);
    let gt: LaneGraph = serde_json::from_str(
        &std::fs::read_to_string(&gt_path)
            .with_context(|| format!("reading {}", gt_path.display()))?,
    )
    .with_context(|| format!("parsing {}", gt_path.display()))?;
    let gt = dagmap_graph::observed_gt(&gt, &img)?;
    Ok((img, gt))
}

/// A dataset folder's name (`datasets/synth-r0` -> `synth-r0`).
pub fn dataset_name(dir: &std::path::Path) -> String {
    std::fs::canonicalize(dir)
        .ok()
        .and_then(|d| d.file_name().map(|n| n.to_string_lossy().into_owned()))
        .unwrap_or_else(|| dir.display().to_string())
}
