//! The road surface the vehicle drove on, grown from its trajectory over the lowest-return
//! elevation (issue 24; docs/inference.md, "Road surface").
//!
//! Lane boundaries are painted on the carriageway. In an urban scan most returns are not on it:
//! sidewalks behind a curb, parked cars, walls, vegetation. All of these stand above the road
//! or behind a step in it. [`RoadSurface::grow`] starts at the cells the vehicle drove over and
//! spreads to neighbouring cells whose elevation differs by at most
//! [`RoadSurfaceConfig::max_step_m`]. That passes the road's own slope and crown, 1-5 cm per
//! 25 cm cell, and stops at a curb, which is 10-15 cm in one step, and at anything standing on
//! the road. Cells without returns are crossed for up to [`RoadSurfaceConfig::max_gap_m`]. The
//! rule needs elevation and a trajectory. A BEV PNG has neither, so PNG crops are never masked.

use crate::BevImage;
use crate::error::{CloudError, Result};
use dagmap_geom::{BevGrid, Point2, Raster, Vector2};
use nalgebra::Point3;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Settings of [`RoadSurface::grow`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RoadSurfaceConfig {
    /// Side of the cells the surface is grown over (metres). The elevation of a cell is the
    /// median of its pixels' lowest returns.
    pub cell_m: f64,
    /// Largest elevation step between neighbouring cells on the road (metres). A curb is
    /// 10-15 cm; a 5 % slope is 1.25 cm per 25 cm cell.
    pub max_step_m: f64,
    /// Elevation change allowed per metre of cells without returns crossed on the way
    /// (metres per metre), on top of `max_step_m`. The grade along the drive is already taken
    /// out, so this is the low end of a road's cross slope (1.5 %): 4 m of gap allow 11 cm, less
    /// than a curb.
    pub max_slope: f64,
    /// Steepest local slope on the road (metres per metre, after the grade along the drive is
    /// taken out): a plane is fitted to the cells within `slope_window_m` of each cell, and a
    /// cell steeper than this is not entered. A road's cross slope is 1.5-4 %; a curb ramp
    /// (at most 1:12, 8.3 %, and usually close to it) and a curb inside the window are
    /// steeper, so the growth does not climb onto a sidewalk at a crossing.
    pub max_local_slope: f64,
    /// Radius of that plane fit (metres).
    pub slope_window_m: f64,
    /// Longest run of cells without returns crossed (metres): the shadow of a passing car or
    /// the gap between two rings of a single sweep (1.5-4 m at 20-30 m from a 32-beam head).
    pub max_gap_m: f64,
    /// Seeds: cells within this distance of a trajectory position (metres). The vehicle hides
    /// the road under itself, so this reaches past its body.
    pub seed_radius_m: f64,
    /// A seed cell is kept only when its elevation is within this of the median of the seed
    /// cells around the same position (metres): a seed disk that reaches a curb or a car does
    /// not start the surface on top of it.
    pub seed_tolerance_m: f64,
    /// The surface is widened by this (metres) so the boundary painted at the road's edge, and
    /// the curb line itself, stay on it: the steepness test stops the growth up to
    /// `slope_window_m` short of a curb, and 0.5 m more keeps a line drawn along the curb.
    pub margin_m: f64,
}

impl Default for RoadSurfaceConfig {
    fn default() -> Self {
        Self {
            cell_m: 0.25,
            max_step_m: 0.05,
            max_slope: 0.015,
            max_local_slope: 0.08,
            slope_window_m: 0.5,
            max_gap_m: 4.0,
            seed_radius_m: 4.0,
            seed_tolerance_m: 0.05,
            margin_m: 1.0,
        }
    }
}

impl RoadSurfaceConfig {
    /// Refuse settings that are not finite, or not positive where a zero would grow nothing.
    pub fn validate(&self) -> Result<()> {
        let c = self;
        let fields = [
            c.cell_m,
            c.max_step_m,
            c.max_slope,
            c.max_gap_m,
            c.max_local_slope,
            c.slope_window_m,
            c.seed_radius_m,
            c.seed_tolerance_m,
            c.margin_m,
        ];
        if fields.iter().all(|v| v.is_finite() && *v >= 0.0)
            && c.cell_m > 0.0
            && c.seed_radius_m > 0.0
        {
            Ok(())
        } else {
            Err(CloudError::Config {
                reason: format!(
                    "road surface needs finite settings, cell_m and seed_radius_m > 0 and the rest >= 0, got {c:?}"
                ),
            })
        }
    }
}

/// Which pixels of a grid lie on the road surface grown from a trajectory.
#[derive(Clone, Debug, PartialEq)]
pub struct RoadSurface {
    /// The fine grid.
    grid: BevGrid,
    /// Fine pixels per cell along each axis.
    factor: usize,
    /// Cell columns.
    width: usize,
    /// Cell rows.
    height: usize,
    /// Per cell: on the road (margin included).
    on_road: Vec<bool>,
    /// Cells with returns reached by the growth (margin excluded), for the summary.
    grown: usize,
    /// Cells with returns.
    covered: usize,
}

impl RoadSurface {
    /// Grow the road surface over `image`'s lowest-return elevation from the trajectory
    /// `trajectory_in_world` (positions in the grid's world frame, with the vehicle's
    /// elevation, in driving order). Errors when the settings are not positive or no position
    /// lands near a covered cell of the grid.
    ///
    /// Elevations are first taken relative to the road's profile along the trajectory (the
    /// vehicle's own elevation at the nearest position, continued along its heading with the
    /// local grade): a street on a hill climbs 5-10 % along the drive, more than the step
    /// test could tell from a curb across the gaps between a single sweep's rings. What is
    /// left is the cross slope and what stands on or beside the road.
    pub fn grow(
        image: &BevImage,
        trajectory_in_world: &[Point3<f64>],
        config: &RoadSurfaceConfig,
    ) -> Result<Self> {
        let c = config;
        c.validate()?;
        let grid = *image.min_z.grid();
        let factor = ((c.cell_m / grid.metres_per_pixel).round() as usize).max(1);
        let cell_m = factor as f64 * grid.metres_per_pixel;
        let (width, height) = (grid.width.div_ceil(factor), grid.height.div_ceil(factor));
        let profile = RoadProfile::along(trajectory_in_world);
        let seeds_in_world: Vec<Point2> = profile.samples.iter().map(|s| s.at).collect();
        let mut z = cell_elevation(&image.min_z, factor, width, height);
        profile.detrend(&grid, factor, width, &mut z);
        let covered = z.iter().filter(|v| !v.is_nan()).count();
        let window = (c.slope_window_m / cell_m).round() as usize;
        let steep = steep_cells(&z, width, height, window, cell_m, c.max_local_slope);
        // A seed is held to the steepness test too: a road cell next to a curb lies at road
        // level, and starting there would let the margin reach over the curb.
        let mut seeds = seed_cells(&grid, &z, (factor, width, height), &seeds_in_world, c);
        seeds.retain(|&k| !steep[k]);
        if seeds.is_empty() {
            return Err(CloudError::NoRoadSeed {
                positions: trajectory_in_world.len(),
                radius_m: c.seed_radius_m,
            });
        }
        // Breadth-first growth. Per cell: the elevation carried in (NaN: not reached) and the
        // run of empty cells crossed to get there; an empty cell is entered again when a
        // shorter run reaches it.
        let max_gap = (c.max_gap_m / cell_m).floor() as u32;
        let mut carried = vec![f32::NAN; width * height];
        let mut gap = vec![u32::MAX; width * height];
        let mut queue = VecDeque::new();
        for &k in &seeds {
            carried[k] = z[k];
            gap[k] = 0;
            queue.push_back(k);
        }
        while let Some(k) = queue.pop_front() {
            let (col, row) = (k % width, k / width);
            let (z_from, gap_from) = (carried[k], gap[k]);
            let neighbours = [
                (col.wrapping_sub(1), row),
                (col + 1, row),
                (col, row.wrapping_sub(1)),
                (col, row + 1),
            ];
            for (nc, nr) in neighbours {
                if nc >= width || nr >= height {
                    continue;
                }
                let n = nr * width + nc;
                let zn = z[n];
                if zn.is_nan() {
                    if gap_from < max_gap && gap_from + 1 < gap[n] {
                        gap[n] = gap_from + 1;
                        carried[n] = z_from;
                        queue.push_back(n);
                    }
                    continue;
                }
                if gap[n] == 0 || steep[n] {
                    continue;
                }
                let run_m = f64::from(gap_from + 1) * cell_m;
                let allowed = c.max_step_m + c.max_slope * (run_m - cell_m);
                if f64::from((zn - z_from).abs()) <= allowed {
                    gap[n] = 0;
                    carried[n] = zn;
                    queue.push_back(n);
                }
            }
        }
        // On the road: the covered cells the growth accepted, widened by the margin, and the
        // empty cells it crossed (not widened: next to a gap may be a curb).
        let accepted: Vec<bool> = (0..width * height)
            .map(|k| gap[k] == 0 && !z[k].is_nan())
            .collect();
        let grown = accepted.iter().filter(|&&r| r).count();
        let mut on_road = dilate(
            &accepted,
            width,
            height,
            (c.margin_m / cell_m).ceil() as usize,
        );
        for (k, r) in on_road.iter_mut().enumerate() {
            *r |= gap[k] != u32::MAX;
        }
        Ok(Self {
            grid,
            factor,
            width,
            height,
            on_road,
            grown,
            covered,
        })
    }

    /// The fine grid the surface was grown on.
    pub fn grid(&self) -> &BevGrid {
        &self.grid
    }

    /// Whether fine pixel `(col, row)` is on the road (margin included).
    pub fn contains_pixel(&self, col: usize, row: usize) -> bool {
        let (c, r) = (col / self.factor, row / self.factor);
        c < self.width && r < self.height && self.on_road[r * self.width + c]
    }

    /// Whether the world point `p_in_world` is on the road (margin included); off the grid is
    /// off the road.
    pub fn contains_world(&self, p_in_world: Point2) -> bool {
        self.grid
            .cell_of_pixel(self.grid.pixel_from_world(p_in_world))
            .is_some_and(|(c, r)| self.contains_pixel(c, r))
    }

    /// Share of the cells with returns that the growth reached (margin excluded).
    pub fn covered_share(&self) -> f64 {
        if self.covered == 0 {
            0.0
        } else {
            self.grown as f64 / self.covered as f64
        }
    }

    /// The surface on the fine grid: 255 on the road, 0 off it.
    pub fn to_mask(&self) -> Raster<u8> {
        let (w, h) = (self.grid.width, self.grid.height);
        let data = (0..w * h)
            .map(|k| {
                if self.contains_pixel(k % w, k / w) {
                    255
                } else {
                    0
                }
            })
            .collect();
        Raster::from_vec(self.grid, data).expect("the grid's own size")
    }
}

/// One sample of the road's profile along the trajectory.
#[derive(Clone, Copy, Debug)]
struct ProfileSample {
    /// Position (world frame).
    at: Point2,
    /// The vehicle's elevation there (metres).
    z: f64,
    /// Unit heading of the drive there.
    heading: Vector2,
    /// Grade along the heading (metres per metre).
    grade: f64,
}

/// The trajectory thinned to a sample every [`PROFILE_SPACING_M`], with heading and grade.
struct RoadProfile {
    samples: Vec<ProfileSample>,
}

/// Spacing of the road profile's samples (metres).
const PROFILE_SPACING_M: f64 = 0.5;
/// Half the baseline over which heading and grade are measured (metres).
const PROFILE_BASELINE_M: f64 = 5.0;

impl RoadProfile {
    fn along(trajectory: &[Point3<f64>]) -> Self {
        let mut kept: Vec<Point3<f64>> = Vec::new();
        for &p in trajectory {
            if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) {
                continue;
            }
            if kept
                .last()
                .is_none_or(|q| (p.xy() - q.xy()).norm() >= PROFILE_SPACING_M)
            {
                kept.push(p);
            }
        }
        // Arc length of each kept position.
        let mut s = vec![0.0; kept.len()];
        for k in 1..kept.len() {
            s[k] = s[k - 1] + (kept[k].xy() - kept[k - 1].xy()).norm();
        }
        let samples = (0..kept.len())
            .map(|k| {
                let lo = s.partition_point(|&v| v < s[k] - PROFILE_BASELINE_M);
                let hi = s.partition_point(|&v| v <= s[k] + PROFILE_BASELINE_M) - 1;
                let (a, b) = (kept[lo], kept[hi]);
                let run = s[hi] - s[lo];
                let d = Vector2::new(b.x - a.x, b.y - a.y);
                let (heading, grade) = if run > 0.0 && d.norm() > 0.0 {
                    (d / d.norm(), (b.z - a.z) / run)
                } else {
                    (Vector2::new(1.0, 0.0), 0.0)
                };
                ProfileSample {
                    at: Point2::new(kept[k].x, kept[k].y),
                    z: kept[k].z,
                    heading,
                    grade,
                }
            })
            .collect();
        Self { samples }
    }

    /// Subtract from every covered cell the road's elevation estimated from the nearest sample.
    fn detrend(&self, grid: &BevGrid, factor: usize, width: usize, z: &mut [f32]) {
        if self.samples.is_empty() {
            return;
        }
        let f = factor as f64;
        let height = z.len() / width.max(1);
        let cell_m = f * grid.metres_per_pixel;
        // Blocks of BLOCK x BLOCK cells: a cell's nearest sample is among those within the
        // block centre's nearest distance plus the block's diagonal, so each cell searches a
        // short list instead of the whole trajectory.
        const BLOCK: usize = 16;
        let half_diag = BLOCK as f64 * cell_m * std::f64::consts::FRAC_1_SQRT_2;
        let mut candidates: Vec<usize> = Vec::new();
        for br in (0..height).step_by(BLOCK) {
            for bc in (0..width).step_by(BLOCK) {
                let centre = grid.world_from_pixel(Point2::new(
                    (bc as f64 + BLOCK as f64 / 2.0) * f,
                    (br as f64 + BLOCK as f64 / 2.0) * f,
                ));
                let d: Vec<f64> = self
                    .samples
                    .iter()
                    .map(|s| (s.at - centre).norm())
                    .collect();
                let nearest = d.iter().copied().fold(f64::INFINITY, f64::min);
                candidates.clear();
                candidates.extend((0..d.len()).filter(|&i| d[i] <= nearest + 2.0 * half_diag));
                for r in br..(br + BLOCK).min(height) {
                    for c in bc..(bc + BLOCK).min(width) {
                        let v = &mut z[r * width + c];
                        if v.is_nan() {
                            continue;
                        }
                        let p = grid.world_from_pixel(Point2::new(
                            (c as f64 + 0.5) * f,
                            (r as f64 + 0.5) * f,
                        ));
                        let near = candidates
                            .iter()
                            .map(|&i| &self.samples[i])
                            .min_by(|a, b| {
                                (a.at - p)
                                    .norm_squared()
                                    .total_cmp(&(b.at - p).norm_squared())
                            })
                            .expect("the block's nearest sample is a candidate");
                        let road = near.z + near.grade * (p - near.at).dot(&near.heading);
                        *v = (f64::from(*v) - road) as f32;
                    }
                }
            }
        }
    }
}

/// Per cell, the median of its pixels' lowest elevation (NaN without returns).
fn cell_elevation(min_z: &Raster<f32>, factor: usize, width: usize, height: usize) -> Vec<f32> {
    let (fine_w, fine_h) = (min_z.width(), min_z.height());
    let data = min_z.data();
    let mut pixels: Vec<f32> = Vec::with_capacity(factor * factor);
    let mut out = vec![f32::NAN; width * height];
    for r in 0..height {
        for c in 0..width {
            pixels.clear();
            for fr in r * factor..((r + 1) * factor).min(fine_h) {
                let row = &data[fr * fine_w..(fr + 1) * fine_w];
                pixels.extend(
                    row[c * factor..((c + 1) * factor).min(fine_w)]
                        .iter()
                        .filter(|v| !v.is_nan()),
                );
            }
            if !pixels.is_empty() {
                let k = pixels.len() / 2;
                out[r * width + c] = *pixels.select_nth_unstable_by(k, f32::total_cmp).1;
            }
        }
    }
    out
}

/// The covered cells within the seed radius of each trajectory position whose elevation is
/// within the tolerance of the median of that disk's covered cells.
fn seed_cells(
    grid: &BevGrid,
    z: &[f32],
    (factor, width, height): (usize, usize, usize),
    seeds_in_world: &[Point2],
    c: &RoadSurfaceConfig,
) -> Vec<usize> {
    let cell_m = factor as f64 * grid.metres_per_pixel;
    let r = (c.seed_radius_m / cell_m).ceil() as i64;
    let mut seeds = Vec::new();
    for &p in seeds_in_world {
        let px = grid.pixel_from_world(p);
        let (pc, pr) = (
            (px.x / factor as f64).floor() as i64,
            (px.y / factor as f64).floor() as i64,
        );
        let mut disk: Vec<(usize, f32)> = Vec::new();
        for dr in -r..=r {
            for dc in -r..=r {
                let (cc, rr) = (pc + dc, pr + dr);
                if cc < 0 || rr < 0 || cc as usize >= width || rr as usize >= height {
                    continue;
                }
                if ((dc * dc + dr * dr) as f64).sqrt() * cell_m > c.seed_radius_m {
                    continue;
                }
                let k = rr as usize * width + cc as usize;
                if !z[k].is_nan() {
                    disk.push((k, z[k]));
                }
            }
        }
        if disk.is_empty() {
            continue;
        }
        let mut zs: Vec<f32> = disk.iter().map(|d| d.1).collect();
        let m = zs.len() / 2;
        let median = *zs.select_nth_unstable_by(m, f32::total_cmp).1;
        seeds.extend(
            disk.iter()
                .filter(|d| f64::from((d.1 - median).abs()) <= c.seed_tolerance_m)
                .map(|d| d.0),
        );
    }
    seeds.sort_unstable();
    seeds.dedup();
    seeds
}

/// Per covered cell, whether the plane fitted to the covered cells within `window` cells is
/// steeper than `max_slope`. The fit is a least-squares plane with a small ridge on its
/// slope, so a window whose cells lie on one line (a single ring of a sweep) measures the
/// slope along the line and none across it. Cells with fewer than 3 covered neighbours in the
/// window are not steep (nothing to measure).
fn steep_cells(
    z: &[f32],
    width: usize,
    height: usize,
    window: usize,
    cell_m: f64,
    max_slope: f64,
) -> Vec<bool> {
    let w = window as i64;
    // Ridge, in square metres: one cell's offset squared.
    let ridge = cell_m * cell_m;
    (0..width * height)
        .map(|k| {
            let z0 = z[k];
            if z0.is_nan() || window == 0 {
                return false;
            }
            let (col, row) = ((k % width) as i64, (k / width) as i64);
            let (mut sxx, mut sxy, mut syy, mut sxz, mut syz) = (0.0, 0.0, 0.0, 0.0, 0.0);
            let (mut sx, mut sy, mut sz, mut n) = (0.0, 0.0, 0.0, 0.0);
            for dr in -w..=w {
                for dc in -w..=w {
                    let (cc, rr) = (col + dc, row + dr);
                    if cc < 0 || rr < 0 || cc as usize >= width || rr as usize >= height {
                        continue;
                    }
                    let v = z[rr as usize * width + cc as usize];
                    if v.is_nan() {
                        continue;
                    }
                    let (x, y, zz) = (dc as f64 * cell_m, dr as f64 * cell_m, f64::from(v - z0));
                    sx += x;
                    sy += y;
                    sz += zz;
                    sxx += x * x;
                    sxy += x * y;
                    syy += y * y;
                    sxz += x * zz;
                    syz += y * zz;
                    n += 1.0;
                }
            }
            if n < 4.0 {
                return false;
            }
            // Centre the sums (the plane's offset drops out), then solve the 2x2 system.
            let (mx, my, mz) = (sx / n, sy / n, sz / n);
            let a = sxx - n * mx * mx + ridge;
            let b = sxy - n * mx * my;
            let d = syy - n * my * my + ridge;
            let e = sxz - n * mx * mz;
            let f = syz - n * my * mz;
            let det = a * d - b * b;
            if det <= 0.0 {
                return false;
            }
            let gx = (d * e - b * f) / det;
            let gy = (a * f - b * e) / det;
            (gx * gx + gy * gy).sqrt() > max_slope
        })
        .collect()
}

/// Cells within `radius` cells (square) of a set cell.
fn dilate(cells: &[bool], width: usize, height: usize, radius: usize) -> Vec<bool> {
    if radius == 0 {
        return cells.to_vec();
    }
    // Separable: rows, then columns.
    let mut rows = vec![false; cells.len()];
    for r in 0..height {
        for c in 0..width {
            let (lo, hi) = (c.saturating_sub(radius), (c + radius).min(width - 1));
            rows[r * width + c] = (lo..=hi).any(|cc| cells[r * width + cc]);
        }
    }
    let mut out = vec![false; cells.len()];
    for r in 0..height {
        let (lo, hi) = (r.saturating_sub(radius), (r + radius).min(height - 1));
        for c in 0..width {
            out[r * width + c] = (lo..=hi).any(|rr| rows[rr * width + c]);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 20 m x 10 m crop at 5 cm/px: road at z = 0 with a 2 % cross slope for rows 40..160
    /// (rows 40-160), a 15 cm curb and a sidewalk above and below, and a parked car (1 m high)
    /// on the road.
    fn street() -> BevImage {
        // Row r is at world y = 10 - r / 20.
        let grid = BevGrid::new(Point2::new(0.0, 10.0), 0.05, 400, 200).unwrap();
        let mut min_z = Raster::new(grid, f32::NAN).unwrap();
        for r in 0..200 {
            for c in 0..400 {
                let y = r as f32 * 0.05;
                let mut z = if (40..160).contains(&r) {
                    0.02 * y
                } else {
                    0.02 * y + 0.15
                };
                if (200..280).contains(&c) && (130..160).contains(&r) {
                    z = 1.0;
                }
                // A gap of 0.5 m with no returns across the road.
                if (100..110).contains(&c) {
                    continue;
                }
                min_z[(c, r)] = z;
            }
        }
        let count = min_z.map(|v| u32::from(!v.is_nan()));
        let intensity = min_z.map(|v| if v.is_nan() { 0 } else { 10 });
        BevImage {
            intensity,
            min_z,
            count,
        }
    }

    #[test]
    fn grows_over_the_road_and_stops_at_curbs_and_cars() {
        let img = street();
        let config = RoadSurfaceConfig {
            margin_m: 0.0,
            seed_radius_m: 1.0,
            ..RoadSurfaceConfig::default()
        };
        let road = RoadSurface::grow(&img, &[Point3::new(1.0, 5.0, 0.0)], &config).unwrap();
        // On the road, across the gap, at the far end.
        assert!(road.contains_pixel(20, 100));
        assert!(road.contains_pixel(390, 60));
        // The sidewalks and the car's roof are off it.
        assert!(!road.contains_pixel(20, 20));
        assert!(!road.contains_pixel(20, 180));
        assert!(!road.contains_pixel(240, 145));
        let share = road.covered_share();
        // The road is 60 % of the covered cells, less the car and the cells next to the curbs
        // that the steepness test leaves out.
        assert!((0.42..0.55).contains(&share), "{share}");
    }

    #[test]
    fn the_margin_keeps_the_curb_line() {
        let img = street();
        let road = RoadSurface::grow(
            &img,
            &[Point3::new(1.0, 5.0, 0.0)],
            &RoadSurfaceConfig::default(),
        )
        .unwrap();
        // 0.45 m beyond the curb at row 40 is still on it, 1.25 m beyond is not.
        assert!(road.contains_pixel(20, 31));
        assert!(!road.contains_pixel(20, 15));
        let grid = *road.grid();
        let on = grid.world_from_pixel(Point2::new(20.5, 100.5));
        let off = grid.world_from_pixel(Point2::new(20.5, 15.5));
        assert!(road.contains_world(on) && !road.contains_world(off));
        assert!(!road.contains_world(Point2::new(-5.0, 5.0)));
        let mask = road.to_mask();
        assert_eq!((mask[(20, 100)], mask[(20, 15)]), (255, 0));
    }

    /// A street climbing 8 % along the drive, scanned as single-sweep rings 2 m apart (one
    /// column of returns every 40), with 15 cm curbs: taking the grade out of the elevations is
    /// what lets the growth cross from ring to ring (8 % over 2 m is 16 cm, a curb's step).
    #[test]
    fn a_street_on_a_hill_in_rings() {
        let grid = BevGrid::new(Point2::new(0.0, 10.0), 0.05, 1200, 200).unwrap();
        let mut min_z = Raster::new(grid, f32::NAN).unwrap();
        for r in 0..200 {
            for c in (0..1200).step_by(40) {
                let x = c as f32 * 0.05;
                let kerb = if (40..160).contains(&r) { 0.0 } else { 0.15 };
                min_z[(c, r)] = 0.08 * x + kerb;
            }
        }
        let img = BevImage {
            count: min_z.map(|v| u32::from(!v.is_nan())),
            intensity: min_z.map(|v| if v.is_nan() { 0 } else { 10 }),
            min_z,
        };
        // The vehicle drove the first 10 m, 1.5 m above the road.
        let drive: Vec<Point3<f64>> = (0..=20)
            .map(|k| {
                let x = 0.5 * f64::from(k);
                Point3::new(x, 5.0, 0.08 * x + 1.5)
            })
            .collect();
        let road = RoadSurface::grow(&img, &drive, &RoadSurfaceConfig::default()).unwrap();
        // The last ring, 48 m beyond the drive's end and 4 m higher, is on the road; the
        // sidewalks beside it are not.
        assert!(road.contains_pixel(1160, 100));
        assert!(!road.contains_pixel(1160, 10));
        assert!(!road.contains_pixel(1160, 190));
    }

    #[test]
    fn a_trajectory_off_the_grid_is_an_error() {
        let err = RoadSurface::grow(
            &street(),
            &[Point3::new(-100.0, 5.0, 0.0)],
            &RoadSurfaceConfig::default(),
        )
        .unwrap_err();
        assert!(err.to_string().contains("cannot be grown"), "{err}");
    }
}
