//! The road surface as the sensor sees it: reflectivity, paved or not, and height.

use crate::World;
use crate::config::SynthConfig;
use crate::error::Result;
use crate::rng::{Rng, value_noise};
use crate::roadside::Prop;
use dagmap_geom::{BevGrid, Point2, Raster, distance_transform, draw_polyline};
use rayon::prelude::*;

/// Margin (metres) of the surface beyond the crop along the road: the sensor's useful range.
const LEAD_M: f64 = 70.0;
/// Width of the surface across the road (metres).
const WIDTH_M: f64 = 140.0;
/// Height-map cell (metres).
const HEIGHT_CELL_M: f64 = 1.0;

/// Reflectivity, pavement and height on a grid along the world's crop path.
pub struct Surface {
    /// The fine grid (5 cm, oriented along the crop path).
    pub grid: BevGrid,
    /// Reflectivity per cell, in 1/10000.
    reflect: Vec<u16>,
    /// Paved per cell.
    paved: Vec<bool>,
    /// Sidewalk per cell (empty without roadside clutter, [`crate::RoadsideConfig`]).
    sidewalk: Vec<bool>,
    /// Roadside props (vehicles parked, poles, trees, buildings); empty without clutter.
    props: Vec<Prop>,
    /// Paint coverage per cell (0-255), boundaries and chevrons.
    paint: Vec<u8>,
    /// The coarse height grid.
    hgrid: BevGrid,
    /// Height per coarse cell (metres).
    height: Vec<f32>,
    /// Cells and coverage of the last stroke drawn (scratch).
    last_stroke: Vec<(usize, f64)>,
}

impl Surface {
    /// Build the surface of `world`: asphalt with texture, patches, tar seams and cracks where
    /// the ground is within `paved_within_m` of a boundary; grass and soil elsewhere; then the
    /// paint, anti-aliased, dashed along its arc length, patchy where worn.
    pub fn build(world: &World, config: &SynthConfig, seed: u64) -> Result<Self> {
        let res = config.crop.metres_per_pixel;
        let path = &world.crop_path;
        let (a, b) = (path.start(), path.end());
        let yaw = dagmap_geom::heading_of(b - a);
        let centre = a + (b - a) * 0.5;
        let grid = BevGrid::oriented(centre, yaw, path.length() + 2.0 * LEAD_M, WIDTH_M, res)?;
        let (w, h) = (grid.width, grid.height);
        // Paved: within `paved_within_m` of any boundary.
        let mut lines = Raster::new(grid, false)?;
        for bd in &world.boundaries {
            draw_polyline(&mut lines, &bd.polyline, true);
        }
        let dist = distance_transform(&lines);
        drop(lines);
        let paved_px = (world.paved_within_m / res) as f32;
        let paved: Vec<bool> = dist.data().par_iter().map(|&d| d <= paved_px).collect();
        // Roadside clutter: a sidewalk band beyond the pavement, its inner edge a curb.
        let roadside = crate::roadside::draw(&config.roadside, seed);
        let (sidewalk, curb): (Vec<bool>, Vec<bool>) = match &roadside {
            Some(d) => {
                let outer = paved_px + (d.sidewalk_m / res) as f32;
                let curb_px = paved_px + (0.2 / res) as f32;
                dist.data()
                    .par_iter()
                    .map(|&v| (v > paved_px && v <= outer, v > paved_px && v <= curb_px))
                    .unzip()
            }
            None => (Vec::new(), Vec::new()),
        };
        drop(dist);
        let im = &config.intensity;
        let noise_seed = Rng::new(seed).derive(10, 0).next_u64();
        // Patches of newer (darker) or older (lighter) asphalt, in world coordinates.
        let mut prng = Rng::new(seed).derive(11, 0);
        let patches: Vec<(Point2, f64, f64, f64, f64)> = (0..prng.int(4, 10))
            .map(|_| {
                let s = prng.range(0.0, path.length());
                let lateral = prng.range(-15.0, 15.0);
                let t = path.tangent_at(s);
                let c = path.point_at(s) + dagmap_geom::Vector2::new(-t.y, t.x) * lateral;
                let factor = if prng.chance(0.5) { 0.65 } else { 1.35 };
                (c, prng.range(4.0, 25.0), prng.range(1.5, 4.0), yaw, factor)
            })
            .collect();
        let mut reflect: Vec<u16> = vec![0; w * h];
        reflect.par_chunks_mut(w).enumerate().for_each(|(r, row)| {
            for (c, v) in row.iter_mut().enumerate() {
                let p = grid.world_from_pixel_centre(c, r);
                let k = r * w + c;
                let fine = value_noise(noise_seed, p.x, p.y, 0.6);
                let coarse = value_noise(noise_seed ^ 1, p.x, p.y, 7.0);
                let rho = if paved[k] {
                    let mut f = (0.75 + 0.5 * fine) * (0.85 + 0.3 * coarse);
                    for &(pc, half_l, half_w, pyaw, factor) in &patches {
                        let d = p - pc;
                        let (u, v) = (
                            d.x * pyaw.cos() + d.y * pyaw.sin(),
                            -d.x * pyaw.sin() + d.y * pyaw.cos(),
                        );
                        if u.abs() < half_l && v.abs() < half_w {
                            f *= factor;
                        }
                    }
                    im.asphalt * f
                } else if let (Some(d), true) = (&roadside, sidewalk.get(k) == Some(&true)) {
                    // Concrete slabs with dark joints every `joint_m` along the grid's columns
                    // (the grid runs along the road); the curb's face returns brighter.
                    let joint_px = (d.joint_m / res).max(2.0) as usize;
                    let joint = if c % joint_px == 0 { 0.6 } else { 1.0 };
                    let curb_face = if curb[k] { 1.6 } else { 1.0 };
                    d.sidewalk_rho * (0.85 + 0.3 * fine) * (0.9 + 0.2 * coarse) * joint * curb_face
                } else {
                    im.vegetation * (0.5 + fine) * (0.7 + 0.6 * coarse)
                };
                *v = (rho * 10_000.0).round().clamp(0.0, 65_535.0) as u16;
            }
        });
        let mut surface = Surface {
            grid,
            reflect,
            paved,
            sidewalk,
            props: Vec::new(),
            paint: vec![0; w * h],
            hgrid: grid.downsampled((HEIGHT_CELL_M / res).round().max(1.0) as usize),
            height: Vec::new(),
            last_stroke: Vec::new(),
        };
        // Tar seams beside some boundaries and random cracks: darker thin lines.
        let mut crng = Rng::new(seed).derive(12, 0);
        for bd in &world.boundaries {
            if crng.chance(0.4) {
                let off = crng.range(0.3, 0.6) * if crng.chance(0.5) { 1.0 } else { -1.0 };
                {
                    let pts: Vec<Point2> = bd
                        .polyline
                        .points()
                        .windows(2)
                        .map(|s| {
                            let t = (s[1] - s[0]).normalize();
                            s[0] + dagmap_geom::Vector2::new(-t.y, t.x) * off
                        })
                        .collect();
                    if let Ok(seam) = dagmap_geom::Polyline::new(pts) {
                        surface.stroke(&seam, 0.05, None, |old, cov, _| old * (1.0 - 0.5 * cov));
                    }
                }
            }
        }
        for _ in 0..crng.int(10, 30) {
            let s = crng.range(0.0, path.length());
            let t = path.tangent_at(s);
            let mut p =
                path.point_at(s) + dagmap_geom::Vector2::new(-t.y, t.x) * crng.range(-12.0, 12.0);
            let mut heading = crng.range(0.0, std::f64::consts::TAU);
            let mut pts = vec![p];
            for _ in 0..crng.int(4, 20) {
                heading += crng.normal() * 0.5;
                p += dagmap_geom::unit_from_heading(heading) * 0.5;
                pts.push(p);
            }
            if let Ok(crack) = dagmap_geom::Polyline::new(pts) {
                surface.stroke(&crack, 0.03, None, |old, cov, _| old * (1.0 - 0.45 * cov));
            }
        }
        // Paint, remembering its coverage.
        let paint_rho = im.paint;
        let mut coverage = std::mem::take(&mut surface.paint);
        for (i, p) in world.paint.iter().enumerate() {
            let wear_seed = noise_seed ^ (i as u64 + 17);
            let (bright, wear) = (p.brightness, p.wear);
            surface.stroke(&p.line, p.width_m, p.dashes, |old, cov, q| {
                // Worn patches let the asphalt show; fresh paint varies a little.
                let n = value_noise(wear_seed, q.x, q.y, 0.12);
                let cov = if n < wear { cov * 0.15 } else { cov };
                let rho = paint_rho * bright * (0.85 + 0.3 * n);
                old + (rho - old).max(0.0) * cov
            });
            for (k, c) in surface.last_stroke.drain(..) {
                coverage[k] = coverage[k].max((c * 255.0).round() as u8);
            }
        }
        surface.paint = coverage;
        surface.height = surface.heights(world, seed);
        if roadside.is_some() {
            surface.props = surface.place_props(world, config, seed);
        }
        Ok(surface)
    }

    /// The roadside props beside the crop path and its lead (see [`crate::roadside`]).
    fn place_props(&self, world: &World, config: &SynthConfig, seed: u64) -> Vec<Prop> {
        let path = &world.crop_path;
        let (s0, s1) = (-LEAD_M + 5.0, path.length() + LEAD_M - 5.0);
        // The outermost pavement and sidewalk on each side, every metre along the path.
        let step = 0.25;
        let reach = WIDTH_M / 2.0 - 2.0;
        let samples: Vec<[Option<(f64, f64)>; 2]> = (0..=((s1 - s0).ceil() as usize))
            .map(|i| {
                let s = s0 + i as f64;
                let sc = s.clamp(0.0, path.length());
                let t = path.tangent_at(sc);
                let n = dagmap_geom::Vector2::new(-t.y, t.x);
                let base = path.point_at(sc) + t * (s - sc);
                [1.0, -1.0].map(|side| {
                    let (mut paved, mut outer) = (None, None);
                    for k in 0..((reach / step) as usize) {
                        let lat = k as f64 * step;
                        let p = base + n * (side * lat);
                        if let Some((c, r)) = self.grid.cell_of_pixel(self.grid.pixel_from_world(p))
                        {
                            let i = r * self.grid.width + c;
                            if self.paved[i] {
                                paved = Some(lat);
                                outer = Some(lat);
                            } else if self.sidewalk.get(i) == Some(&true) {
                                outer = Some(lat);
                            }
                        }
                    }
                    paved.zip(outer)
                })
            })
            .collect();
        let extent = |s: f64, side: f64| -> Option<(f64, f64)> {
            let i = ((s - s0).round().max(0.0) as usize).min(samples.len() - 1);
            samples[i][usize::from(side < 0.0)]
        };
        crate::roadside::place_props(config, seed, path, (s0, s1), extent)
    }

    /// The roadside props (empty without roadside clutter).
    pub fn props(&self) -> &[Prop] {
        &self.props
    }

    /// Whether `p_in_world` is on a sidewalk (never without roadside clutter).
    pub fn is_sidewalk(&self, p_in_world: Point2) -> bool {
        if self.sidewalk.is_empty() {
            return false;
        }
        self.grid
            .cell_of_pixel(self.grid.pixel_from_world(p_in_world))
            .is_some_and(|(c, r)| self.sidewalk[r * self.grid.width + c])
    }

    /// Apply `f(old reflectivity, coverage)` to the cells under a stroke of `width_m` along
    /// `line`, dashed when `dashes` is given; coverage is anti-aliased across and along.
    fn stroke(
        &mut self,
        line: &dagmap_geom::Polyline,
        width_m: f64,
        dashes: Option<(f64, f64, f64)>,
        f: impl Fn(f64, f64, Point2) -> f64,
    ) {
        let grid = self.grid;
        let res = grid.metres_per_pixel;
        let half = width_m / 2.0;
        let mut arc = 0.0;
        let mut best: std::collections::HashMap<usize, f64> = std::collections::HashMap::new();
        for (a, b) in line.segments() {
            let len = (b - a).norm();
            if len < 1e-9 {
                continue;
            }
            let (pa, pb) = (grid.pixel_from_world(a), grid.pixel_from_world(b));
            let m = half / res + 1.5;
            let (c0, c1) = (pa.x.min(pb.x) - m, pa.x.max(pb.x) + m);
            let (r0, r1) = (pa.y.min(pb.y) - m, pa.y.max(pb.y) + m);
            if c1 < 0.0 || r1 < 0.0 || c0 >= grid.width as f64 || r0 >= grid.height as f64 {
                arc += len;
                continue;
            }
            let (c0, r0) = (c0.max(0.0) as usize, r0.max(0.0) as usize);
            let (c1, r1) = (
                (c1 as usize).min(grid.width - 1),
                (r1 as usize).min(grid.height - 1),
            );
            let dir = (b - a) / len;
            for r in r0..=r1 {
                for c in c0..=c1 {
                    let p = grid.world_from_pixel_centre(c, r);
                    let t = (p - a).dot(&dir).clamp(0.0, len);
                    let d = (p - (a + dir * t)).norm();
                    let across = ((half - d) / res + 0.5).clamp(0.0, 1.0);
                    if across <= 0.0 {
                        continue;
                    }
                    let along = match dashes {
                        None => 1.0,
                        Some((dash, gap, phase)) => {
                            let pos = (arc + t + phase).rem_euclid(dash + gap);
                            ((pos.min(dash - pos)) / res + 0.5).clamp(0.0, 1.0)
                        }
                    };
                    let cov = across * along;
                    if cov > 0.0 {
                        let k = r * grid.width + c;
                        let e = best.entry(k).or_insert(0.0);
                        *e = e.max(cov);
                    }
                }
            }
            arc += len;
        }
        self.last_stroke.clear();
        for (k, cov) in best {
            self.last_stroke.push((k, cov));
            let old = f64::from(self.reflect[k]) / 10_000.0;
            let q = grid.world_from_pixel_centre(k % grid.width, k / grid.width);
            self.reflect[k] = (f(old, cov, q) * 10_000.0).round().clamp(0.0, 65_535.0) as u16;
        }
    }

    fn heights(&self, world: &World, seed: u64) -> Vec<f32> {
        let g = self.hgrid;
        let path = &world.crop_path;
        let bump_seed = Rng::new(seed).derive(13, 0).next_u64();
        (0..g.height)
            .into_par_iter()
            .flat_map_iter(|r| {
                (0..g.width).map(move |c| {
                    let p = g.world_from_pixel_centre(c, r);
                    let n = path.nearest(p);
                    let t = path.tangent_at(n.arc);
                    let lateral =
                        (p - path.point_at(n.arc)).dot(&dagmap_geom::Vector2::new(-t.y, t.x));
                    // Along-road position beyond the path's ends continues the grade.
                    let along = n.arc
                        + if n.arc <= 0.0 || n.arc >= path.length() {
                            (p - path.point_at(n.arc)).dot(&t)
                        } else {
                            0.0
                        };
                    let bumps = 0.04 * (value_noise(bump_seed, p.x, p.y, 9.0) - 0.5);
                    (world.grade * along + world.crossfall * lateral + bumps) as f32
                })
            })
            .collect()
    }

    /// Ground height (metres) at a world point (bilinear on the coarse height grid; clamped
    /// at the edges).
    pub fn height_at(&self, p_in_world: Point2) -> f64 {
        let g = &self.hgrid;
        let q = g.pixel_from_world(p_in_world);
        let x = (q.x - 0.5).clamp(0.0, (g.width - 1) as f64);
        let y = (q.y - 0.5).clamp(0.0, (g.height - 1) as f64);
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(g.width - 1), (y0 + 1).min(g.height - 1));
        let (fx, fy) = (x - x0 as f64, y - y0 as f64);
        let v = |c: usize, r: usize| f64::from(self.height[r * g.width + c]);
        (v(x0, y0) * (1.0 - fx) + v(x1, y0) * fx) * (1.0 - fy)
            + (v(x0, y1) * (1.0 - fx) + v(x1, y1) * fx) * fy
    }

    /// Reflectivity and pavement at a world point, if it is on the surface.
    pub fn material_at(&self, p_in_world: Point2) -> Option<(f64, bool)> {
        let (c, r) = self
            .grid
            .cell_of_pixel(self.grid.pixel_from_world(p_in_world))?;
        let k = r * self.grid.width + c;
        Some((f64::from(self.reflect[k]) / 10_000.0, self.paved[k]))
    }

    /// Paint coverage (0-1) at a world point, if it is on the surface.
    pub fn paint_at(&self, p_in_world: Point2) -> Option<f64> {
        let (c, r) = self
            .grid
            .cell_of_pixel(self.grid.pixel_from_world(p_in_world))?;
        Some(f64::from(self.paint[r * self.grid.width + c]) / 255.0)
    }

    /// The reflectivity as an 8-bit picture (255 = reflectivity 0.5), for looking at.
    pub fn reflectivity_u8(&self) -> Raster<u8> {
        let data = self
            .reflect
            .iter()
            .map(|&v| (f64::from(v) / 10_000.0 * 510.0).min(255.0) as u8)
            .collect();
        Raster::from_vec(self.grid, data).expect("grid-sized")
    }
}
