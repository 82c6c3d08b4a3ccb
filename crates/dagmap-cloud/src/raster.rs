//! The lowest-return BEV raster (DAGMapper, section "Dataset").

use crate::error::{CloudError, Result};
use dagmap_geom::{BevGrid, DEFAULT_MAX_RASTER_BYTES, GeomError, Point2, Raster};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};

/// Settings of [`LowestReturnRaster`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RasterizeConfig {
    /// Refuse grids whose buffers would exceed this many bytes (default 2 GiB).
    pub max_raster_bytes: usize,
    /// Elevation (metres) below which nothing is expected; elevations are stored in millimetres
    /// relative to it, so the usable span is about 4 000 km above it.
    pub z_floor_m: f64,
    /// Count the points per pixel (the coverage channel).
    pub count_points: bool,
    /// Points per parallel task.
    pub chunk: usize,
}

impl Default for RasterizeConfig {
    fn default() -> Self {
        Self {
            max_raster_bytes: DEFAULT_MAX_RASTER_BYTES,
            z_floor_m: -1000.0,
            count_points: true,
            chunk: 1 << 16,
        }
    }
}

/// Per pixel, the lowest return seen so far: a packed key `(elevation in mm above the floor) <<
/// 32 | intensity`, updated with an atomic minimum, so any number of threads can add points
/// into one grid and the result does not depend on their order.
pub struct LowestReturnRaster {
    grid: BevGrid,
    config: RasterizeConfig,
    keys: Vec<AtomicU64>,
    counts: Vec<AtomicU32>,
}

/// What [`LowestReturnRaster::finish`] returns.
#[derive(Clone, Debug, PartialEq)]
pub struct BevImage {
    /// Intensity of the lowest return per pixel (0 where there is none).
    pub intensity: Raster<u16>,
    /// Elevation of the lowest return (NaN where there is none).
    pub min_z: Raster<f32>,
    /// Points that fell in each pixel (all zero when counting was off).
    pub count: Raster<u32>,
}

const EMPTY: u64 = u64::MAX;

impl LowestReturnRaster {
    /// An empty raster on `grid`; refused when its buffers would exceed the configured limit.
    pub fn new(grid: BevGrid, config: RasterizeConfig) -> Result<Self> {
        let cells = grid.num_cells();
        let per_cell = 8 + if config.count_points { 4 } else { 0 };
        if cells
            .checked_mul(per_cell)
            .is_none_or(|b| b > config.max_raster_bytes)
        {
            return Err(CloudError::Geom(GeomError::TooLarge {
                width: grid.width,
                height: grid.height,
                bytes_per_cell: per_cell,
                limit_bytes: config.max_raster_bytes,
            }));
        }
        let keys = (0..cells)
            .into_par_iter()
            .map(|_| AtomicU64::new(EMPTY))
            .collect();
        let counts = if config.count_points {
            (0..cells)
                .into_par_iter()
                .map(|_| AtomicU32::new(0))
                .collect()
        } else {
            Vec::new()
        };
        Ok(Self {
            grid,
            config,
            keys,
            counts,
        })
    }

    /// The grid.
    pub fn grid(&self) -> &BevGrid {
        &self.grid
    }

    /// Add points (world frame, metres); points outside the grid are skipped. Returns how many
    /// fell inside. Work is split across the rayon pool in chunks of `config.chunk`.
    pub fn add(&self, x: &[f64], y: &[f64], z: &[f64], intensity: &[u16]) -> usize {
        let n = x.len().min(y.len()).min(z.len()).min(intensity.len());
        let chunk = self.config.chunk.max(1024);
        (0..n.div_ceil(chunk))
            .into_par_iter()
            .map(|c| {
                let (a, b) = (c * chunk, ((c + 1) * chunk).min(n));
                self.add_serial(&x[a..b], &y[a..b], &z[a..b], &intensity[a..b])
            })
            .sum()
    }

    fn add_serial(&self, x: &[f64], y: &[f64], z: &[f64], intensity: &[u16]) -> usize {
        let g = &self.grid;
        let (w, h) = (g.width as f64, g.height as f64);
        let inv = 1.0 / g.metres_per_pixel;
        let north_up = g.yaw == 0.0;
        let mut inside = 0;
        for k in 0..x.len() {
            let (u, v) = if north_up {
                ((x[k] - g.origin.x) * inv, (g.origin.y - y[k]) * inv)
            } else {
                let p = g.pixel_from_world(Point2::new(x[k], y[k]));
                (p.x, p.y)
            };
            if !(u >= 0.0 && v >= 0.0 && u < w && v < h) {
                continue;
            }
            let cell = v as usize * g.width + u as usize;
            let zq = ((z[k] - self.config.z_floor_m) * 1000.0).clamp(0.0, u32::MAX as f64) as u64;
            let key = (zq << 32) | u64::from(intensity[k]);
            self.keys[cell].fetch_min(key, Ordering::Relaxed);
            if self.config.count_points {
                self.counts[cell].fetch_add(1, Ordering::Relaxed);
            }
            inside += 1;
        }
        inside
    }

    /// The images: lowest-return intensity, its elevation, and point counts.
    pub fn finish(self) -> Result<BevImage> {
        let floor = self.config.z_floor_m;
        let keys: Vec<u64> = self.keys.into_iter().map(AtomicU64::into_inner).collect();
        let intensity = keys
            .iter()
            .map(|&k| if k == EMPTY { 0 } else { (k & 0xffff) as u16 })
            .collect();
        let min_z = keys
            .iter()
            .map(|&k| {
                if k == EMPTY {
                    f32::NAN
                } else {
                    ((k >> 32) as f64 / 1000.0 + floor) as f32
                }
            })
            .collect();
        let count = if self.counts.is_empty() {
            vec![0; keys.len()]
        } else {
            self.counts.into_iter().map(AtomicU32::into_inner).collect()
        };
        Ok(BevImage {
            intensity: Raster::from_vec(self.grid, intensity)?,
            min_z: Raster::from_vec(self.grid, min_z)?,
            count: Raster::from_vec(self.grid, count)?,
        })
    }
}

impl BevImage {
    /// Pixels with at least one return.
    pub fn covered(&self) -> usize {
        self.min_z.data().iter().filter(|z| !z.is_nan()).count()
    }

    /// 8-bit intensity for PNGs and networks: a linear map of `[0, p]` to `[0, 255]`, `p` the
    /// `percentile` (0-100) of the intensity over covered pixels (values above saturate).
    /// Argoverse 2 intensities are already 0-255: with `percentile = 100` and a maximum of 255
    /// they pass through unchanged. Returns the image and `p`.
    pub fn intensity_u8(&self, percentile: f64) -> (Raster<u8>, u16) {
        let mut v: Vec<u16> = self
            .intensity
            .data()
            .iter()
            .zip(self.min_z.data())
            .filter(|(_, z)| !z.is_nan())
            .map(|(&i, _)| i)
            .collect();
        if v.is_empty() {
            return (self.intensity.map(|_| 0), 0);
        }
        let k = (((percentile.clamp(0.0, 100.0) / 100.0) * (v.len() - 1) as f64).round() as usize)
            .min(v.len() - 1);
        let (_, p, _) = v.select_nth_unstable(k);
        let p = (*p).max(1);
        let scale = 255.0 / f64::from(p);
        (
            self.intensity
                .map(|&i| (f64::from(i) * scale).round().min(255.0) as u8),
            p,
        )
    }
}
