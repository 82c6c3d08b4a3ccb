//! The paper's crops along a trajectory, and overlapping tiles of a large grid.
//!
//! DAGMapper trains and tests on "crops of 400 m by at most 60 m at 5 cm/px", oriented along
//! the drive (section "Dataset"). [`crops_along`] cuts a path into such crops; each crop is an
//! oriented [`BevGrid`] whose column axis follows the chord of its 400 m of path and whose height
//! follows the road: it spans the road points beside that stretch (plus a margin), up to the
//! maximum width. [`tiles`] covers one large grid with overlapping sub-grids for whole drives.

use crate::error::{GeomError, Result, positive};
use crate::{BevGrid, DEFAULT_METRES_PER_PIXEL, Point2, Polyline, Vector2, heading_of};
use serde::{Deserialize, Serialize};

/// Settings of [`crops_along`]; the defaults are the paper's.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CropConfig {
    /// Length along the path (default 400 m).
    pub length_m: f64,
    /// Largest width across the path (default 60 m).
    pub max_width_m: f64,
    /// Smallest width across the path (default 10 m), so a crop of a single lane still has room.
    pub min_width_m: f64,
    /// Road kept beyond the outermost road point on either side (default 3 m).
    pub margin_m: f64,
    /// Overlap of consecutive crops along the path (default 0 m: the paper's crops are disjoint).
    pub overlap_m: f64,
    /// Resolution (default 0.05 m/px).
    pub metres_per_pixel: f64,
}

impl Default for CropConfig {
    fn default() -> Self {
        Self {
            length_m: 400.0,
            max_width_m: 60.0,
            min_width_m: 10.0,
            margin_m: 3.0,
            overlap_m: 0.0,
            metres_per_pixel: DEFAULT_METRES_PER_PIXEL,
        }
    }
}

impl CropConfig {
    fn validate(&self) -> Result<()> {
        positive("length_m", self.length_m)?;
        positive("max_width_m", self.max_width_m)?;
        positive("min_width_m", self.min_width_m)?;
        positive("metres_per_pixel", self.metres_per_pixel)?;
        if !(self.margin_m >= 0.0 && self.margin_m.is_finite()) {
            return Err(GeomError::InvalidParameter {
                what: "margin_m",
                value: self.margin_m,
            });
        }
        if !(self.overlap_m >= 0.0 && self.overlap_m < self.length_m) {
            return Err(GeomError::InvalidParameter {
                what: "overlap_m (must be in [0, length_m))",
                value: self.overlap_m,
            });
        }
        if self.min_width_m > self.max_width_m {
            return Err(GeomError::InvalidParameter {
                what: "min_width_m (must not exceed max_width_m)",
                value: self.min_width_m,
            });
        }
        Ok(())
    }
}

/// One crop of [`crops_along`]: its grid and the stretch of path it was cut for.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Crop {
    /// The oriented grid (columns along the path).
    pub grid: BevGrid,
    /// Arc length (metres) of the path where the crop starts.
    pub start_arc_m: f64,
    /// Arc length where it ends.
    pub end_arc_m: f64,
}

/// Cut `path` (the trajectory, world frame) into the paper's crops.
///
/// Consecutive crops start `length_m - overlap_m` apart; when the path does not divide evenly
/// the last crop is moved back so that it ends at the path's end (it then overlaps its
/// predecessor), so every crop has the full length; a path shorter than `length_m` gives one
/// crop of the path's length. Across the path a crop spans the `road_in_world` points whose
/// projection falls within its length, and the path itself, plus `margin_m` on both sides,
/// clamped to `[min_width_m, max_width_m]`; when the road is wider than `max_width_m` the
/// window is centred on the path.
pub fn crops_along(
    path: &Polyline,
    road_in_world: &[Point2],
    config: &CropConfig,
) -> Result<Vec<Crop>> {
    config.validate()?;
    let total = path.length();
    let length = config.length_m.min(total);
    let stride = (config.length_m - config.overlap_m).max(config.metres_per_pixel);
    let mut starts = Vec::new();
    let mut s = 0.0;
    while s + length < total - 1e-9 {
        starts.push(s);
        s += stride;
    }
    starts.push((total - length).max(0.0));
    starts.dedup_by(|a, b| (*a - *b).abs() < 1e-6);
    starts
        .into_iter()
        .map(|s0| crop_for(path, road_in_world, config, s0, s0 + length))
        .collect()
}

/// Crops of `config.length_m` along `path` centred on each of `centres_m` (arc lengths along
/// `path`), shifted to stay on the path where a centre is nearer an end than half a length;
/// across the path as [`crops_along`]. The paper evaluates on crops cut at every fork and
/// merge area; this cuts them.
pub fn crops_centred_at(
    path: &Polyline,
    road_in_world: &[Point2],
    config: &CropConfig,
    centres_m: &[f64],
) -> Result<Vec<Crop>> {
    config.validate()?;
    let total = path.length();
    let length = config.length_m.min(total);
    centres_m
        .iter()
        .map(|&c| {
            let s0 = (c - length / 2.0).clamp(0.0, (total - length).max(0.0));
            crop_for(path, road_in_world, config, s0, s0 + length)
        })
        .collect()
}

fn crop_for(
    path: &Polyline,
    road_in_world: &[Point2],
    config: &CropConfig,
    s0: f64,
    s1: f64,
) -> Result<Crop> {
    let (a, b) = (path.point_at(s0), path.point_at(s1));
    let yaw = if (b - a).norm() > 1e-6 {
        heading_of(b - a)
    } else {
        path.heading_at(s0)
    };
    let along = crate::unit_from_heading(yaw);
    let left = Vector2::new(-along.y, along.x);
    let mid = a + (b - a) * 0.5;
    let half = (s1 - s0) / 2.0;
    // Lateral offsets (left positive) of the path and of the road within the crop's length.
    let piece = path.slice(s0, s1);
    let path_points: Vec<Point2> = match &piece {
        Some(p) => p.points().to_vec(),
        None => vec![a, b],
    };
    let offsets = |pts: &[Point2]| -> Vec<f64> {
        pts.iter()
            .filter(|p| (*p - mid).dot(&along).abs() <= half)
            .map(|p| (p - mid).dot(&left))
            .collect()
    };
    let path_off = offsets(&path_points);
    let road_off = offsets(road_in_world);
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for &t in path_off.iter().chain(&road_off) {
        lo = lo.min(t);
        hi = hi.max(t);
    }
    if !lo.is_finite() {
        (lo, hi) = (0.0, 0.0);
    }
    lo -= config.margin_m;
    hi += config.margin_m;
    let path_mid = if path_off.is_empty() {
        0.0
    } else {
        let (pl, ph) = path_off
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &t| {
                (l.min(t), h.max(t))
            });
        (pl + ph) / 2.0
    };
    let width = hi - lo;
    if width > config.max_width_m {
        let w = config.max_width_m;
        let c = path_mid.clamp(lo + w / 2.0, hi - w / 2.0);
        (lo, hi) = (c - w / 2.0, c + w / 2.0);
    } else if width < config.min_width_m {
        let c = (lo + hi) / 2.0;
        let w = config.min_width_m;
        (lo, hi) = (c - w / 2.0, c + w / 2.0);
    }
    let centre = mid + left * ((lo + hi) / 2.0);
    let grid = BevGrid::oriented(
        centre,
        yaw,
        (s1 - s0).max(config.metres_per_pixel),
        hi - lo,
        config.metres_per_pixel,
    )?;
    Ok(Crop {
        grid,
        start_arc_m: s0,
        end_arc_m: s1,
    })
}

/// One tile of [`tiles`]: its place in the large grid and its own grid.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Tile {
    /// Column of the tile's first pixel in the large grid.
    pub col: usize,
    /// Row of the tile's first pixel in the large grid.
    pub row: usize,
    /// The tile's grid (a sub-grid of the large one, same axes and resolution).
    pub grid: BevGrid,
}

/// Cover `grid` with tiles of at most `tile_width x tile_height` pixels that overlap their
/// neighbours by `overlap` pixels. The last tile of a row or column is moved back to end at the
/// grid's edge, so no tile is smaller than the grid allows and every pixel is covered.
pub fn tiles(
    grid: &BevGrid,
    tile_width: usize,
    tile_height: usize,
    overlap: usize,
) -> Result<Vec<Tile>> {
    if tile_width == 0 || tile_height == 0 {
        return Err(GeomError::InvalidParameter {
            what: "tile size",
            value: 0.0,
        });
    }
    if overlap >= tile_width.min(tile_height) {
        return Err(GeomError::InvalidParameter {
            what: "tile overlap (must be below the tile size)",
            value: overlap as f64,
        });
    }
    let starts = |size: usize, tile: usize| -> Vec<usize> {
        if size <= tile {
            return vec![0];
        }
        let stride = tile - overlap;
        let mut v: Vec<usize> = (0..)
            .map(|k| k * stride)
            .take_while(|&s| s + tile < size)
            .collect();
        v.push(size - tile);
        v.dedup();
        v
    };
    let mut out = Vec::new();
    for row in starts(grid.height, tile_height) {
        for col in starts(grid.width, tile_width) {
            let w = tile_width.min(grid.width - col);
            let h = tile_height.min(grid.height - row);
            out.push(Tile {
                col,
                row,
                grid: grid.sub_grid(col, row, w, h),
            });
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn straight(len: f64) -> Polyline {
        Polyline::from_xy(&[(0.0, 0.0), (len, 0.0)]).unwrap()
    }

    #[test]
    fn crops_cover_the_path_with_full_length() {
        let path = straight(1000.0);
        let crops = crops_along(&path, &[], &CropConfig::default()).unwrap();
        let starts: Vec<f64> = crops.iter().map(|c| c.start_arc_m).collect();
        assert_eq!(starts, vec![0.0, 400.0, 600.0]);
        for c in &crops {
            assert_eq!(c.grid.width, 8000);
            // No road given: the minimum width.
            assert_eq!(c.grid.height, 200);
            assert!(c.grid.contains_world(path.point_at(c.start_arc_m + 1.0)));
        }
    }

    #[test]
    fn height_follows_the_road_up_to_the_maximum() {
        let path = straight(400.0);
        // Road from 2 m right to 14 m left of the path.
        let road: Vec<Point2> = (0..=40)
            .flat_map(|k| {
                let x = k as f64 * 10.0;
                [Point2::new(x, -2.0), Point2::new(x, 14.0)]
            })
            .collect();
        let c = crops_along(&path, &road, &CropConfig::default()).unwrap()[0];
        // 16 m of road + 2 x 3 m margin = 22 m = 440 px.
        assert_eq!(c.grid.height, 440);
        let top = c.grid.world_from_pixel(Point2::new(0.0, 0.0));
        assert!((top.y - 17.0).abs() < 1e-9, "{top:?}");
        // A 200 m wide road: 60 m centred on the path.
        let wide: Vec<Point2> = (0..=40)
            .flat_map(|k| {
                let x = k as f64 * 10.0;
                [Point2::new(x, -100.0), Point2::new(x, 100.0)]
            })
            .collect();
        let c = crops_along(&path, &wide, &CropConfig::default()).unwrap()[0];
        assert_eq!(c.grid.height, 1200);
        assert!(c.grid.contains_world(Point2::new(200.0, 29.0)));
        assert!(!c.grid.contains_world(Point2::new(200.0, 31.0)));
    }

    #[test]
    fn crops_follow_a_turning_path() {
        // A quarter circle of radius 500 m (785 m long).
        let pts: Vec<(f64, f64)> = (0..=90)
            .map(|d| {
                let a = (d as f64).to_radians();
                (500.0 * a.sin(), 500.0 * (1.0 - a.cos()))
            })
            .collect();
        let path = Polyline::from_xy(&pts).unwrap();
        let crops = crops_along(&path, &[], &CropConfig::default()).unwrap();
        assert_eq!(crops.len(), 2);
        for c in &crops {
            // The sagitta of a 400 m chord on r = 500 m is 41.7 m: the path stays inside.
            for k in 0..=40 {
                let s = c.start_arc_m + (c.end_arc_m - c.start_arc_m) * k as f64 / 40.0;
                let p = c.grid.pixel_from_world(path.point_at(s));
                assert!(p.y >= 0.0 && p.y <= c.grid.height as f64, "{p:?}");
            }
            assert!(c.grid.height <= 1200);
        }
    }

    #[test]
    fn tiles_overlap_and_cover() {
        let grid = BevGrid::new(Point2::new(0.0, 100.0), 0.05, 2500, 700).unwrap();
        let t = tiles(&grid, 1000, 500, 100).unwrap();
        let cols: Vec<usize> = t.iter().filter(|t| t.row == 0).map(|t| t.col).collect();
        assert_eq!(cols, vec![0, 900, 1500]);
        let rows: Vec<usize> = t.iter().filter(|t| t.col == 0).map(|t| t.row).collect();
        assert_eq!(rows, vec![0, 200]);
        let mut covered = vec![false; grid.num_cells()];
        for tile in &t {
            for r in 0..tile.grid.height {
                for c in 0..tile.grid.width {
                    covered[(tile.row + r) * grid.width + tile.col + c] = true;
                }
            }
            let p = tile.grid.world_from_pixel(Point2::new(0.0, 0.0));
            let q = grid.world_from_pixel(Point2::new(tile.col as f64, tile.row as f64));
            assert!((p - q).norm() < 1e-9);
        }
        assert!(covered.iter().all(|&c| c));
        assert!(tiles(&grid, 100, 100, 100).is_err());
        assert_eq!(tiles(&grid, 5000, 5000, 0).unwrap().len(), 1);
    }

    #[test]
    fn bad_config_is_refused() {
        let path = straight(100.0);
        for cfg in [
            CropConfig {
                length_m: 0.0,
                ..CropConfig::default()
            },
            CropConfig {
                overlap_m: 400.0,
                ..CropConfig::default()
            },
            CropConfig {
                min_width_m: 100.0,
                ..CropConfig::default()
            },
        ] {
            assert!(crops_along(&path, &[], &cfg).is_err());
        }
    }
}
