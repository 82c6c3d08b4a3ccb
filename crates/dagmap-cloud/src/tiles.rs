//! A point cloud cut into square LAS/LAZ tiles, as mobile-mapping surveys are delivered
//! (issue 21): each point goes to the tile `floor(x / size), floor(y / size)` of the plane,
//! every tile written atomically with the source's point attributes and the given CRS.

use crate::{CloudError, LasWriter, PointBatch, PointSource, Result};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The points of `src` with indices `keep` (in order).
fn subset(src: &PointBatch, keep: &[usize]) -> PointBatch {
    PointBatch {
        x: keep.iter().map(|&i| src.x[i]).collect(),
        y: keep.iter().map(|&i| src.y[i]).collect(),
        z: keep.iter().map(|&i| src.z[i]).collect(),
        intensity: keep.iter().map(|&i| src.intensity[i]).collect(),
        gps_time: src
            .gps_time
            .as_ref()
            .map(|t| keep.iter().map(|&i| t[i]).collect()),
        return_number: keep
            .iter()
            .map(|&i| src.return_number.get(i).copied().unwrap_or(1))
            .collect(),
        classification: keep
            .iter()
            .map(|&i| src.classification.get(i).copied().unwrap_or(0))
            .collect(),
    }
}

/// Cut `src` into `size_m` square tiles written to `out_dir` as `PREFIX_X_Y.laz` (X, Y: the
/// tile's lower-left corner in metres), declaring `crs_wkt`; returns the tiles written, sorted.
/// Nothing is left behind on an error: tiles are written through temporary files, and the
/// ones finished before it are removed.
pub fn write_tiles(
    src: &mut dyn PointSource,
    size_m: f64,
    out_dir: &Path,
    prefix: &str,
    crs_wkt: Option<&str>,
) -> Result<Vec<PathBuf>> {
    if !(size_m.is_finite() && size_m >= 1.0) {
        return Err(CloudError::Config {
            reason: format!("tile size {size_m} m: must be at least 1 m"),
        });
    }
    if !dagmap_geom::is_plain_file_name(prefix) {
        return Err(CloudError::Config {
            reason: format!("tile prefix {prefix:?}: must be a plain file name"),
        });
    }
    src.rewind()?;
    let mut writers: BTreeMap<(i64, i64), LasWriter> = BTreeMap::new();
    let mut batch = PointBatch::default();
    let name = |(ix, iy): (i64, i64)| {
        out_dir.join(format!(
            "{prefix}_{}_{}.laz",
            (ix as f64 * size_m) as i64,
            (iy as f64 * size_m) as i64
        ))
    };
    while src.next_batch(1 << 20, &mut batch)? {
        let mut by_tile: BTreeMap<(i64, i64), Vec<usize>> = BTreeMap::new();
        for i in 0..batch.len() {
            let key = (
                (batch.x[i] / size_m).floor() as i64,
                (batch.y[i] / size_m).floor() as i64,
            );
            by_tile.entry(key).or_default().push(i);
        }
        for (key, idx) in by_tile {
            let w = match writers.entry(key) {
                std::collections::btree_map::Entry::Occupied(e) => e.into_mut(),
                std::collections::btree_map::Entry::Vacant(e) => {
                    let origin = [key.0 as f64 * size_m, key.1 as f64 * size_m, 0.0];
                    e.insert(LasWriter::create_with_crs(
                        &name(key),
                        batch.gps_time.is_some(),
                        origin,
                        crs_wkt,
                    )?)
                }
            };
            w.write(&subset(&batch, &idx))?;
        }
    }
    let mut written = Vec::with_capacity(writers.len());
    for (key, w) in writers {
        if let Err(e) = w.finish() {
            for p in &written {
                let _ = std::fs::remove_file(p);
            }
            return Err(e);
        }
        written.push(name(key));
    }
    Ok(written)
}
