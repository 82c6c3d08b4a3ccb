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

/// Points written into square LAS/LAZ tiles as they come ([`TileWriter::write`]), each tile
/// atomically; [`TileWriter::finish`] closes them.
pub struct TileWriter {
    size_m: f64,
    out_dir: PathBuf,
    prefix: String,
    crs_wkt: Option<String>,
    writers: BTreeMap<(i64, i64), LasWriter>,
}

impl TileWriter {
    /// Tiles of `size_m` metres in `out_dir`, named `PREFIX_X_Y.laz` (X, Y: the tile's
    /// lower-left corner in metres), declaring `crs_wkt`.
    pub fn new(size_m: f64, out_dir: &Path, prefix: &str, crs_wkt: Option<&str>) -> Result<Self> {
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
        Ok(Self {
            size_m,
            out_dir: out_dir.to_path_buf(),
            prefix: prefix.to_string(),
            crs_wkt: crs_wkt.map(str::to_string),
            writers: BTreeMap::new(),
        })
    }

    fn name(&self, (ix, iy): (i64, i64)) -> PathBuf {
        self.out_dir.join(format!(
            "{}_{}_{}.laz",
            self.prefix,
            (ix as f64 * self.size_m) as i64,
            (iy as f64 * self.size_m) as i64
        ))
    }

    /// Add a batch: each point to its tile.
    pub fn write(&mut self, batch: &PointBatch) -> Result<()> {
        let mut by_tile: BTreeMap<(i64, i64), Vec<usize>> = BTreeMap::new();
        for i in 0..batch.len() {
            let key = (
                (batch.x[i] / self.size_m).floor() as i64,
                (batch.y[i] / self.size_m).floor() as i64,
            );
            by_tile.entry(key).or_default().push(i);
        }
        for (key, idx) in by_tile {
            if !self.writers.contains_key(&key) {
                let origin = [key.0 as f64 * self.size_m, key.1 as f64 * self.size_m, 0.0];
                let w = LasWriter::create_with_crs(
                    &self.name(key),
                    batch.gps_time.is_some(),
                    origin,
                    self.crs_wkt.as_deref(),
                )?;
                self.writers.insert(key, w);
            }
            let w = self.writers.get_mut(&key).expect("inserted above");
            w.write(&subset(batch, &idx))?;
        }
        Ok(())
    }

    /// Close every tile; returns them, sorted. On an error the tiles closed before it are
    /// removed, so nothing is left behind.
    pub fn finish(mut self) -> Result<Vec<PathBuf>> {
        let writers = std::mem::take(&mut self.writers);
        let mut written = Vec::with_capacity(writers.len());
        for (key, w) in writers {
            if let Err(e) = w.finish() {
                for p in &written {
                    let _ = std::fs::remove_file(p);
                }
                return Err(e);
            }
            written.push(self.name(key));
        }
        Ok(written)
    }
}

/// Cut `src` into `size_m` square tiles written to `out_dir` as `PREFIX_X_Y.laz`
/// ([`TileWriter`]), declaring `crs_wkt`; returns the tiles written, sorted.
pub fn write_tiles(
    src: &mut dyn PointSource,
    size_m: f64,
    out_dir: &Path,
    prefix: &str,
    crs_wkt: Option<&str>,
) -> Result<Vec<PathBuf>> {
    let mut tiles = TileWriter::new(size_m, out_dir, prefix, crs_wkt)?;
    src.rewind()?;
    let mut batch = PointBatch::default();
    while src.next_batch(1 << 20, &mut batch)? {
        tiles.write(&batch)?;
    }
    tiles.finish()
}
