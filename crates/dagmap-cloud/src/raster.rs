//! The lowest-return BEV raster (DAGMapper, section "Dataset").

use crate::error::{CloudError, Result};
use crate::{GroundBand, GroundModel};
use dagmap_geom::{BevGrid, DEFAULT_MAX_RASTER_BYTES, GeomError, Raster};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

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
}

impl Default for RasterizeConfig {
    fn default() -> Self {
        Self {
            max_raster_bytes: DEFAULT_MAX_RASTER_BYTES,
            z_floor_m: -1000.0,
            count_points: true,
        }
    }
}

/// Per pixel, the lowest return seen so far, as a packed key `(elevation in mm above the floor)
/// << 32 | intensity`: the smallest key is the lowest return (ties go to the lower intensity), so
/// the result does not depend on the order of the points.
///
/// [`LowestReturnRaster::add`] splits the grid into one band of rows per thread; every thread
/// reads all points and keeps those in its band, so no two threads touch one pixel and no
/// atomics are needed. Keys are stored complemented (`!key`, kept by maximum) so that an empty
/// pixel is 0 and the grid starts as zeroed memory.
pub struct LowestReturnRaster {
    grid: BevGrid,
    config: RasterizeConfig,
    keys: Vec<u64>,
    counts: Vec<u32>,
    ground: Option<(GroundModel, GroundBand)>,
    /// Scratch of [`LowestReturnRaster::add`]: cell index per point of a chunk.
    cells: Vec<u32>,
    /// Scratch: complemented key per point of a chunk.
    stored: Vec<u64>,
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

impl LowestReturnRaster {
    /// An empty raster on `grid`; refused when its buffers would exceed the configured limit.
    pub fn new(grid: BevGrid, config: RasterizeConfig) -> Result<Self> {
        let cells = grid.num_cells();
        let per_cell = 8 + if config.count_points { 4 } else { 0 };
        // Cells are indexed by u32 in `add`.
        if cells >= OUTSIDE as usize
            || cells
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
        let mut keys = vec![0u64; cells];
        let mut counts = if config.count_points {
            vec![0u32; cells]
        } else {
            Vec::new()
        };
        // Touch the (lazily zeroed) pages in order, in parallel: first touches in the scattered
        // order of points cost several times more (no huge pages, one fault per 4 KiB).
        keys.par_chunks_mut(1 << 16).for_each(|c| c.fill(0));
        counts.par_chunks_mut(1 << 16).for_each(|c| c.fill(0));
        Ok(Self {
            grid,
            config,
            keys,
            counts,
            ground: None,
            cells: Vec::new(),
            stored: Vec::new(),
        })
    }

    /// From now on keep only returns within `band` of the ground `model` (estimated on this
    /// raster's grid, usually from a first pass with [`GroundModel::from_image`]).
    pub fn set_ground(&mut self, model: GroundModel, band: GroundBand) -> Result<()> {
        if model.fine != self.grid {
            return Err(CloudError::Config {
                reason: "the ground model was estimated on another grid".into(),
            });
        }
        self.ground = Some((model, band));
        Ok(())
    }

    /// The grid.
    pub fn grid(&self) -> &BevGrid {
        &self.grid
    }

    /// Add points (world frame, metres); points outside the grid are skipped. Returns how many
    /// fell inside. Uses every thread of the current rayon pool.
    ///
    /// Points go through in chunks of 2^20 in two phases: first every thread turns its
    /// share of the chunk into (cell, key) pairs (a branch-light loop over the columns), then
    /// every thread applies the pairs that fall in its own band of rows. Splitting the pixel
    /// arithmetic from the scattered memory access is about 1.6x faster than one fused loop here
    /// (see docs/benchmarks.md), and each point's arithmetic is done once, not once per thread.
    pub fn add(&mut self, x: &[f64], y: &[f64], z: &[f64], intensity: &[u16]) -> usize {
        let n = x.len().min(y.len()).min(z.len()).min(intensity.len());
        let (w, h) = (self.grid.width, self.grid.height);
        if w == 0 || h == 0 || n == 0 {
            return 0;
        }
        let threads = rayon::current_num_threads().clamp(1, h);
        let band_cells = h.div_ceil(threads) * w;
        let (grid, config) = (self.grid, self.config);
        let ground = self.ground.as_ref();
        let count = config.count_points;
        let chunk = n.min(CHUNK);
        self.cells.resize(chunk, 0);
        self.stored.resize(chunk, 0);
        let mut inside = 0;
        for c0 in (0..n).step_by(CHUNK) {
            let m = (n - c0).min(CHUNK);
            let (cells, stored) = (&mut self.cells[..m], &mut self.stored[..m]);
            // Phase 1: pixel arithmetic, split evenly between threads.
            let per = m.div_ceil(threads).max(1024);
            cells
                .par_chunks_mut(per)
                .zip(stored.par_chunks_mut(per))
                .enumerate()
                .for_each(|(j, (cells, stored))| {
                    let s = c0 + j * per;
                    let e = s + cells.len();
                    cells_and_keys(
                        &grid,
                        &config,
                        ground,
                        &x[s..e],
                        &y[s..e],
                        &z[s..e],
                        &intensity[s..e],
                        cells,
                        stored,
                    );
                });
            // Phase 2: every thread applies the pairs of its band.
            let (cells, stored) = (&*cells, &*stored);
            let mut counts_band = self.counts.chunks_mut(band_cells);
            type Job<'a> = (usize, &'a mut [u64], Option<&'a mut [u32]>);
            let jobs: Vec<Job<'_>> = self
                .keys
                .chunks_mut(band_cells)
                .enumerate()
                .map(|(t, k)| {
                    (
                        t * band_cells,
                        k,
                        if count { counts_band.next() } else { None },
                    )
                })
                .collect();
            inside += jobs
                .into_par_iter()
                .map(|(first, keys, counts)| scatter(first, keys, counts, cells, stored))
                .sum::<usize>();
        }
        inside
    }

    /// The images: lowest-return intensity, its elevation, and point counts.
    pub fn finish(self) -> Result<BevImage> {
        let floor = self.config.z_floor_m;
        // One pass over the keys for both images.
        let (intensity, min_z): (Vec<u16>, Vec<f32>) = self
            .keys
            .par_iter()
            .map(|&s| {
                if s == 0 {
                    (0, f32::NAN)
                } else {
                    let k = !s;
                    (
                        (k & 0xffff) as u16,
                        ((k >> 32) as f64 / 1000.0 + floor) as f32,
                    )
                }
            })
            .unzip();
        let count = if self.counts.is_empty() {
            vec![0; self.keys.len()]
        } else {
            self.counts
        };
        Ok(BevImage {
            intensity: Raster::from_vec(self.grid, intensity)?,
            min_z: Raster::from_vec(self.grid, min_z)?,
            count: Raster::from_vec(self.grid, count)?,
        })
    }
}

/// Points per chunk of [`LowestReturnRaster::add`]: 12 bytes each of scratch.
const CHUNK: usize = 1 << 20;

/// A cell index that no grid has: the point is outside (or outside the ground band).
const OUTSIDE: u32 = u32::MAX;

/// Phase 1: the cell (row-major index, or [`OUTSIDE`]) and the complemented key of each point.
#[allow(clippy::too_many_arguments)]
fn cells_and_keys(
    grid: &BevGrid,
    config: &RasterizeConfig,
    ground: Option<&(GroundModel, GroundBand)>,
    x: &[f64],
    y: &[f64],
    z: &[f64],
    intensity: &[u16],
    cells: &mut [u32],
    stored: &mut [u64],
) {
    let (wf, hf) = (grid.width as f64, grid.height as f64);
    let w = grid.width as u32;
    let inv = 1.0 / grid.metres_per_pixel;
    // pixel = A (p - origin): rows of A are the u and v axes over the resolution.
    let (ua, va) = (grid.u_axis_in_world() * inv, grid.v_axis_in_world() * inv);
    let (ox, oy) = (grid.origin.x, grid.origin.y);
    let floor = config.z_floor_m;
    for k in 0..cells.len() {
        let (dx, dy) = (x[k] - ox, y[k] - oy);
        let u = dx * ua.x + dy * ua.y;
        let v = dx * va.x + dy * va.y;
        let ok = u >= 0.0 && u < wf && v >= 0.0 && v < hf;
        let cell = (v as u32).wrapping_mul(w).wrapping_add(u as u32);
        cells[k] = if ok { cell } else { OUTSIDE };
        let zq = ((z[k] - floor) * 1000.0).clamp(0.0, u32::MAX as f64) as u64;
        stored[k] = !((zq << 32) | u64::from(intensity[k]));
    }
    if let Some((model, band)) = ground {
        for k in 0..cells.len() {
            if cells[k] == OUTSIDE {
                continue;
            }
            let (col, row) = (cells[k] % w, cells[k] / w);
            let g = f64::from(model.at_pixel(col as usize, row as usize));
            if z[k] < g - band.below_m || z[k] > g + band.above_m {
                cells[k] = OUTSIDE;
            }
        }
    }
}

/// Phase 2: apply the pairs whose cell lies in `first .. first + keys.len()`.
fn scatter(
    first: usize,
    keys: &mut [u64],
    mut counts: Option<&mut [u32]>,
    cells: &[u32],
    stored: &[u64],
) -> usize {
    let len = keys.len();
    let mut inside = 0;
    for (&cell, &key) in cells.iter().zip(stored) {
        // OUTSIDE wraps to a huge offset and fails the test too.
        let i = (cell as usize).wrapping_sub(first);
        if cell == OUTSIDE || i >= len {
            continue;
        }
        if key > keys[i] {
            keys[i] = key;
        }
        if let Some(c) = counts.as_deref_mut() {
            c[i] = c[i].saturating_add(1);
        }
        inside += 1;
    }
    inside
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

    /// The 8-bit image the models take, and the intensity scaled to 255 (`None`: kept as
    /// recorded). Intensities all within 0-255 are the scale the models were trained on
    /// (Argoverse 2, our simulator) and are kept, unless `rescale`; others (16-bit LAS) are
    /// scaled so that the `percentile` of the covered pixels is 255 ([`intensity_u8`]).
    ///
    /// [`intensity_u8`]: Self::intensity_u8
    pub fn to_u8(&self, percentile: f64, rescale: bool) -> (Raster<u8>, Option<u16>) {
        if !rescale && self.intensity.data().iter().all(|&v| v <= 255) {
            (self.intensity.map(|&v| v as u8), None)
        } else {
            let (img, p) = self.intensity_u8(percentile);
            (img, Some(p))
        }
    }
}
