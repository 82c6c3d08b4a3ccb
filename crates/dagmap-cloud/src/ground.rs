//! A local ground estimate and the band around it that a return must fall in to be rasterized.
//!
//! The lowest-return rule of the paper (section "Dataset") removes what stands on the road, but
//! it picks up every return *below* the road: multipath echoes, points seen through drain
//! grates, range noise. A [`GroundModel`] is the median of the per-pixel lowest elevation over
//! cells of a few metres, which such outliers do not move; [`GroundBand`] keeps only returns
//! within a band around it (see [`crate::LowestReturnRaster::set_ground`]).

use crate::BevImage;
use crate::error::{CloudError, Result};
use dagmap_geom::{BevGrid, Point2};
use serde::{Deserialize, Serialize};

/// The band around the ground estimate in which returns are kept.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct GroundBand {
    /// Keep returns at most this far below the ground estimate (metres, default 0.3).
    pub below_m: f64,
    /// Keep returns at most this far above it (metres, default 0.3).
    pub above_m: f64,
    /// Side of the ground estimate's cells (metres, default 2).
    pub cell_m: f64,
}

impl Default for GroundBand {
    fn default() -> Self {
        Self {
            below_m: 0.3,
            above_m: 0.3,
            cell_m: 2.0,
        }
    }
}

/// Ground elevation on a coarse grid aligned with a raster's grid.
#[derive(Clone, Debug, PartialEq)]
pub struct GroundModel {
    /// The fine grid it was estimated for.
    pub fine: BevGrid,
    /// Fine pixels per coarse cell along each axis.
    pub factor: usize,
    /// Coarse columns.
    pub width: usize,
    /// Coarse rows.
    pub height: usize,
    /// Ground elevation per coarse cell (metres), row-major; cells without returns take the
    /// value of their nearest estimated neighbours.
    pub z: Vec<f32>,
}

impl GroundModel {
    /// Estimate the ground from a first lowest-return pass: per cell of `band.cell_m`, the median
    /// of the covered pixels' lowest elevation. Errors when nothing is covered.
    pub fn from_image(image: &BevImage, band: &GroundBand) -> Result<Self> {
        let fine = *image.min_z.grid();
        if !(band.cell_m > 0.0 && band.below_m >= 0.0 && band.above_m >= 0.0) {
            return Err(CloudError::Config {
                reason: format!(
                    "ground band needs cell_m > 0 and non-negative limits, got {band:?}"
                ),
            });
        }
        let factor = ((band.cell_m / fine.metres_per_pixel).round() as usize).max(1);
        let (width, height) = (fine.width.div_ceil(factor), fine.height.div_ceil(factor));
        let mut cells: Vec<Vec<f32>> = vec![Vec::new(); width * height];
        let zs = image.min_z.data();
        for r in 0..fine.height {
            for c in 0..fine.width {
                let z = zs[r * fine.width + c];
                if !z.is_nan() {
                    cells[(r / factor) * width + c / factor].push(z);
                }
            }
        }
        let mut z: Vec<f32> = cells
            .iter_mut()
            .map(|v| {
                if v.is_empty() {
                    f32::NAN
                } else {
                    let k = v.len() / 2;
                    *v.select_nth_unstable_by(k, f32::total_cmp).1
                }
            })
            .collect();
        if z.iter().all(|v| v.is_nan()) {
            return Err(CloudError::Config {
                reason: "no pixel is covered: nothing to estimate the ground from".into(),
            });
        }
        // Fill holes ring by ring with the mean of estimated 8-neighbours.
        loop {
            let prev = z.clone();
            let mut missing = 0;
            for r in 0..height {
                for c in 0..width {
                    if !prev[r * width + c].is_nan() {
                        continue;
                    }
                    let (mut s, mut n) = (0.0f32, 0);
                    for dr in -1i64..=1 {
                        for dc in -1i64..=1 {
                            let (rr, cc) = (r as i64 + dr, c as i64 + dc);
                            if rr >= 0 && cc >= 0 && (rr as usize) < height && (cc as usize) < width
                            {
                                let v = prev[rr as usize * width + cc as usize];
                                if !v.is_nan() {
                                    s += v;
                                    n += 1;
                                }
                            }
                        }
                    }
                    if n > 0 {
                        z[r * width + c] = s / n as f32;
                    } else {
                        missing += 1;
                    }
                }
            }
            if missing == 0 {
                break;
            }
        }
        Ok(Self {
            fine,
            factor,
            width,
            height,
            z,
        })
    }

    /// Ground elevation at fine pixel `(col, row)`.
    pub fn at_pixel(&self, col: usize, row: usize) -> f32 {
        self.z[(row / self.factor).min(self.height - 1) * self.width
            + (col / self.factor).min(self.width - 1)]
    }

    /// Ground elevation at a world point, if it falls on the grid.
    pub fn at_world(&self, p_in_world: Point2) -> Option<f32> {
        let (c, r) = self
            .fine
            .cell_of_pixel(self.fine.pixel_from_world(p_in_world))?;
        Some(self.at_pixel(c, r))
    }
}
