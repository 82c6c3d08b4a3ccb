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
    /// Which ground truth counts as observed (docs/results.md, "How we evaluate"): `dense`, a
    /// 1 m cell with returns on a tenth of its pixels, one-cell gaps bridged (every table of
    /// dense synthetic scans); `sparse`, a cell with a single return, gaps of two cells bridged
    /// (the rule `dagmap map --gt` uses on a sensor log's one or two sweeps, for crops as sparse).
    /// With `dense`, every method's lines are cut by the same rule (`observed_road` in the map
    /// settings); with `sparse`, as on a sensor log, they are not.
    #[arg(long, value_enum, default_value_t = ObservedRule::Dense)]
    pub observed: ObservedRule,
}

/// The observed-road rule that cuts a crop's ground truth ([`CropSet::observed`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ObservedRule {
    /// A 1 m cell with returns on at least 10% of its pixels; gaps of one cell bridged.
    Dense,
    /// A 1 m cell with a single return; gaps of up to two cells bridged (sensor logs).
    Sparse,
}

impl ObservedRule {
    /// `(min_share, bridge)` of [`dagmap_graph::observed_gt_with`].
    pub fn thresholds(self) -> (f64, i64) {
        match self {
            ObservedRule::Dense => (0.1, 1),
            ObservedRule::Sparse => (0.0, 2),
        }
    }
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

/// One crop of the dataset `data`: its BEV image and its ground truth as evaluated, cut to
/// the road observed by `rule` ([`dagmap_graph::observed_gt_with`]).
pub fn read_crop(
    data: &Path,
    c: &ManifestCrop,
    rule: ObservedRule,
) -> Result<(Raster<u8>, LaneGraph)> {
    let png = data.join(&c.raster);
    let img = Raster::<u8>::read_png(&png, c.grid)
        .with_context(|| format!("reading {}", png.display()))?;
    let gt_path = data.join(&c.ground_truth);
    let gt: LaneGraph = serde_json::from_str(
        &std::fs::read_to_string(&gt_path)
            .with_context(|| format!("reading {}", gt_path.display()))?,
    )
    .with_context(|| format!("parsing {}", gt_path.display()))?;
    let (min_share, bridge) = rule.thresholds();
    let gt = dagmap_graph::observed_gt_with(&gt, &img, min_share, bridge)?;
    Ok((img, gt))
}

/// A dataset folder's name (`datasets/synth-r0` -> `synth-r0`).
pub fn dataset_name(dir: &std::path::Path) -> String {
    std::fs::canonicalize(dir)
        .ok()
        .and_then(|d| d.file_name().map(|n| n.to_string_lossy().into_owned()))
        .unwrap_or_else(|| dir.display().to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use dagmap_geom::{BevGrid, Point2};
    use dagmap_graph::{AttachOptions, LaneBoundary};

    /// Ground-truth metres kept by `rule` on a 40 m x 10 m crop at 5 cm/px whose returns lie
    /// on one column in 40 (a ring every 2 m, as a single sweep far from the sensor leaves).
    fn kept_m(rule: ObservedRule) -> f64 {
        let grid = BevGrid::new(Point2::new(0.0, 10.0), 0.05, 800, 200).expect("grid");
        let mut img = Raster::new(grid, 0u8).expect("raster");
        for row in 0..200 {
            for col in (0..800).step_by(40) {
                img.data_mut()[row * 800 + col] = 30;
            }
        }
        // A line across the crop at row 100, in pixels.
        let line = dagmap_geom::Polyline::from_xy(&[(0.0, 100.0), (800.0, 100.0)]).expect("line");
        let gt =
            LaneGraph::from_boundaries(&[LaneBoundary::new(0, line)], &AttachOptions::default())
                .expect("graph");
        let (min_share, bridge) = rule.thresholds();
        let observed = dagmap_graph::observed_gt_with(&gt, &img, min_share, bridge).expect("cut");
        observed
            .to_boundaries()
            .iter()
            .map(|b| b.polyline.length())
            .sum()
    }

    #[test]
    fn the_sparse_rule_keeps_a_line_between_rings_the_dense_rule_drops() {
        // 1 of the 20 columns of each 1 m cell holds returns: 5% of its pixels.
        assert!(kept_m(ObservedRule::Dense) < 1.0);
        assert!(
            kept_m(ObservedRule::Sparse) > 39.0,
            "{}",
            kept_m(ObservedRule::Sparse)
        );
    }
}
