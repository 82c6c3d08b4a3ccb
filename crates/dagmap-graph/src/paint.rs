//! Snapping vertices onto the paint they trace (ours, not the paper's): a lane boundary's ground
//! truth is the middle of its painted stripe, 10-15 cm wide, and the LiDAR intensity shows the
//! stripe at the input's full resolution (5 cm), finer than D's 40 cm cells. Each vertex moves
//! across its boundary to the centroid of the intensity above the local asphalt, where the
//! stripe stands out. In a dash gap or on a worn stretch it takes the move of the snapped
//! vertices around it on its line, when both are near ([`PaintSnapConfig::gap_fill_m`]);
//! beyond that, and off the road, it stays. The profile across the line is averaged over a
//! short window along it ([`PaintSnapConfig::along_m`]), so worn paint stands out of the
//! asphalt's noise.

use crate::error::Result;
use crate::{LaneGraph, VertexId};
use dagmap_geom::{Point2, Raster, Vector2, heading_of};
use serde::{Deserialize, Serialize};

/// Settings of [`LaneGraph::snapped_to_paint`]. Distances in metres, intensities on the
/// input's 0-255 scale.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PaintSnapConfig {
    /// The stripe is looked for within this distance across the line from the vertex.
    pub search_m: f64,
    /// The asphalt's intensity is the median of the profile between `search_m` and
    /// `background_to_m` on both sides (pixels with no return left out).
    pub background_to_m: f64,
    /// A vertex moves only where the profile rises at least this far above the asphalt.
    pub min_contrast: f32,
    /// The largest move.
    pub max_shift_m: f64,
    /// A vertex where no stripe stands out (a dash gap, a worn stretch) takes the move of the
    /// snapped vertices before and after it on its line, interpolated along the line, when
    /// both lie within this distance (ours, session 23): the network's offset from the paint
    /// changes slowly along a line, and on a dashed line a third of the vertices or more lie
    /// in gaps. 0: such vertices stay.
    pub gap_fill_m: f64,
    /// The profile at a vertex is the mean of the profiles across the line at every
    /// `along_step_m` within this distance before and after it along the line, each sample
    /// over those with a return (ours, session 30). Worn paint that is too faint in one
    /// profile stands out of the asphalt's noise in the mean, and a vertex near a dash's end
    /// still sees the dash. 0: one profile, at the vertex (sessions 22-29).
    pub along_m: f64,
    /// Spacing of the profiles averaged along the line.
    pub along_step_m: f64,
    /// How many times the whole step runs, each from the last one's vertices (ours, session
    /// 30). The stripe's middle is the centroid within `search_m` of the vertex, so a stripe
    /// near the window's edge is partly cut off and the first move falls short; the next
    /// pass, its window centred nearer the stripe and its normals from moved neighbours,
    /// finishes it. Each pass moves a vertex by at most `max_shift_m`. At least 1.
    pub passes: u32,
    /// Profile sample spacing.
    pub step_m: f64,
}

impl Default for PaintSnapConfig {
    fn default() -> Self {
        Self {
            search_m: 0.25,
            background_to_m: 0.8,
            min_contrast: 4.0,
            max_shift_m: 0.25,
            gap_fill_m: 6.0,
            along_m: 1.0,
            along_step_m: 0.2,
            passes: 2,
            step_m: 0.01,
        }
    }
}

impl PaintSnapConfig {
    /// Refuse settings that would sample nothing or move vertices off their line.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &'static str, reason: &str| crate::GraphError::Config {
            field,
            reason: reason.into(),
        };
        let pos = |x: f64| x.is_finite() && x > 0.0;
        if !pos(self.search_m) {
            return Err(bad("paint.search_m", "must be a finite number > 0"));
        }
        if !(pos(self.background_to_m) && self.background_to_m > self.search_m) {
            return Err(bad(
                "paint.background_to_m",
                "must be finite and > search_m",
            ));
        }
        if !(self.min_contrast.is_finite() && self.min_contrast > 0.0) {
            return Err(bad("paint.min_contrast", "must be a finite number > 0"));
        }
        if !(self.max_shift_m.is_finite() && self.max_shift_m >= 0.0) {
            return Err(bad("paint.max_shift_m", "must be a finite number >= 0"));
        }
        if !(self.gap_fill_m.is_finite() && self.gap_fill_m >= 0.0) {
            return Err(bad("paint.gap_fill_m", "must be a finite number >= 0"));
        }
        if !(self.along_m.is_finite() && self.along_m >= 0.0) {
            return Err(bad("paint.along_m", "must be a finite number >= 0"));
        }
        if !pos(self.along_step_m) {
            return Err(bad("paint.along_step_m", "must be a finite number > 0"));
        }
        if self.along_m / self.along_step_m > 1000.0 {
            return Err(bad(
                "paint.along_step_m",
                "must be at least along_m / 1000 (at most 2001 profiles a vertex)",
            ));
        }
        if !(1..=10).contains(&self.passes) {
            return Err(bad("paint.passes", "must be 1 to 10"));
        }
        if !(pos(self.step_m) && self.step_m <= self.search_m) {
            return Err(bad("paint.step_m", "must be finite, > 0 and <= search_m"));
        }
        Ok(())
    }
}

/// Bilinear sample of an 8-bit raster at continuous pixel coordinates (0 outside).
fn sample_u8(img: &Raster<u8>, p_in_pixel: Point2) -> f32 {
    let (x, y) = (p_in_pixel.x - 0.5, p_in_pixel.y - 0.5);
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = ((x - x0) as f32, (y - y0) as f32);
    let at = |c: f64, r: f64| -> f32 {
        if c < 0.0 || r < 0.0 {
            return 0.0;
        }
        img.get(c as usize, r as usize)
            .map_or(0.0, |&v| f32::from(v))
    };
    let top = at(x0, y0) * (1.0 - fx) + at(x0 + 1.0, y0) * fx;
    let bottom = at(x0, y0 + 1.0) * (1.0 - fx) + at(x0 + 1.0, y0 + 1.0) * fx;
    top * (1.0 - fy) + bottom * fy
}

/// The offset (metres along `+t`) of the stripe's middle on `profile`, sampled at
/// `t = (k - half) * step` for `k` in `0..=2 half`: the centroid of what lies above the
/// asphalt by at least half its peak, within `search_m`. `None` where fewer than half of the
/// background samples have a return or the peak is under `min_contrast`.
fn stripe_offset(profile: &[f32], step: f64, cfg: &PaintSnapConfig) -> Option<f64> {
    let half = profile.len() / 2;
    let t = |k: usize| (k as f64 - half as f64) * step;
    let mut background: Vec<f32> = Vec::new();
    let mut empty = 0usize;
    let mut ring = 0usize;
    for (k, &v) in profile.iter().enumerate() {
        if t(k).abs() > cfg.search_m {
            ring += 1;
            if v > 0.0 {
                background.push(v);
            } else {
                empty += 1;
            }
        }
    }
    if ring == 0 || 2 * empty > ring || background.is_empty() {
        return None;
    }
    background.sort_by(f32::total_cmp);
    let bg = background[background.len() / 2];
    let inner = |k: usize| t(k).abs() <= cfg.search_m;
    let peak = (0..profile.len())
        .filter(|&k| inner(k))
        .map(|k| profile[k] - bg)
        .fold(f32::MIN, f32::max);
    if peak < cfg.min_contrast {
        return None;
    }
    let (mut w, mut wt) = (0.0f64, 0.0f64);
    for k in (0..profile.len()).filter(|&k| inner(k)) {
        let s = profile[k] - bg;
        if s >= 0.5 * peak {
            w += f64::from(s);
            wt += f64::from(s) * t(k);
        }
    }
    (w > 0.0).then(|| wt / w)
}

impl LaneGraph {
    /// Every vertex moved across its boundary to the middle of the painted stripe under it
    /// on `img` (the input raster at its own resolution, 0 where no return landed): see
    /// [`PaintSnapConfig`]. Vertices where no stripe stands out within `search_m`, or whose
    /// move would exceed `max_shift_m`, stay (or take their neighbours' move, `gap_fill_m`).
    /// With `passes` above 1 the step runs again from its own result. Topology, states and
    /// confidences are unchanged; directions are recomputed; merges land on their targets
    /// again.
    pub fn snapped_to_paint(&self, img: &Raster<u8>, cfg: &PaintSnapConfig) -> Result<LaneGraph> {
        cfg.validate()?;
        let mut graph = self.snapped_once(img, cfg)?;
        for _ in 1..cfg.passes {
            graph = graph.snapped_once(img, cfg)?;
        }
        Ok(graph)
    }

    /// One pass of [`LaneGraph::snapped_to_paint`].
    fn snapped_once(&self, img: &Raster<u8>, cfg: &PaintSnapConfig) -> Result<LaneGraph> {
        let grid = img.grid();
        let step = cfg.step_m;
        let half = (cfg.background_to_m / step).round() as usize;
        let along = (cfg.along_m / cfg.along_step_m).floor() as i64;
        let profiles = (2 * along + 1) as u32;
        let mut profile = vec![0f32; 2 * half + 1];
        let mut returns = vec![0u32; 2 * half + 1];
        // Each vertex's normal and the stripe's offset along it, where one stands out.
        let found: Vec<(Vector2, Option<f64>)> = (0..self.num_vertices())
            .map(|id: VertexId| {
                let v = self.vertex(id);
                let before = self.parent(id).map(|p| self.vertex(p).position);
                let after = self.children(id).first().map(|&c| self.vertex(c).position);
                let heading = match (before, after) {
                    (Some(a), Some(b)) if (b - a).norm() > 1e-6 => heading_of(b - a),
                    (Some(a), None) if (v.position - a).norm() > 1e-6 => heading_of(v.position - a),
                    (None, Some(b)) if (b - v.position).norm() > 1e-6 => heading_of(b - v.position),
                    _ => v.direction,
                };
                let tangent = Vector2::new(heading.cos(), heading.sin());
                let normal = Vector2::new(-heading.sin(), heading.cos());
                profile.fill(0.0);
                returns.fill(0);
                for j in -along..=along {
                    // The pixel frame is affine in the world's: the profile's first sample
                    // and its step, once per profile.
                    let at = v.position + tangent * (j as f64 * cfg.along_step_m);
                    let first = grid.pixel_from_world(at - normal * (half as f64 * step));
                    let along_profile =
                        grid.pixel_from_world(at + normal * step) - grid.pixel_from_world(at);
                    for (k, (sum, n)) in profile.iter_mut().zip(returns.iter_mut()).enumerate() {
                        let s = sample_u8(img, first + along_profile * k as f64);
                        if s > 0.0 {
                            *sum += s;
                            *n += 1;
                        }
                    }
                }
                // The mean over the profiles with a return where at least half of them have
                // one; 0 (no return) elsewhere, so a sparse scan counts as sparse as before.
                for (s, &n) in profile.iter_mut().zip(&returns) {
                    *s = if 2 * n >= profiles {
                        *s / n as f32
                    } else {
                        0.0
                    };
                }
                let offset =
                    stripe_offset(&profile, step, cfg).filter(|s| s.abs() <= cfg.max_shift_m);
                (normal, offset)
            })
            .collect();
        let moved: Vec<Point2> = (0..self.num_vertices())
            .map(|id: VertexId| {
                let v = self.vertex(id);
                let (normal, offset) = found[id];
                let offset = offset.or_else(|| self.gap_filled(id, &found, cfg.gap_fill_m));
                v.position + normal * offset.unwrap_or(0.0)
            })
            .collect();
        self.with_positions(&moved)?.with_merges_on_target()
    }

    /// The offset of vertex `id` interpolated along its line between the nearest vertices
    /// before and after it with one in `found`, each within `reach_m` along the line (the
    /// parent chain back, the first child on); `None` when either is missing.
    fn gap_filled(
        &self,
        id: VertexId,
        found: &[(Vector2, Option<f64>)],
        reach_m: f64,
    ) -> Option<f64> {
        if reach_m <= 0.0 {
            return None;
        }
        let walk = |next: &dyn Fn(VertexId) -> Option<VertexId>| -> Option<(f64, f64)> {
            let (mut at, mut dist) = (id, 0.0);
            while let Some(n) = next(at) {
                dist += (self.vertex(n).position - self.vertex(at).position).norm();
                if dist > reach_m || n == id {
                    return None;
                }
                if let Some(o) = found[n].1 {
                    return Some((dist, o));
                }
                at = n;
            }
            None
        };
        let (d0, o0) = walk(&|v| self.parent(v))?;
        let (d1, o1) = walk(&|v| self.children(v).first().copied())?;
        let span = d0 + d1;
        Some(if span > 0.0 {
            o0 + (o1 - o0) * d0 / span
        } else {
            o0
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A profile every 1 cm over +-0.8 m: asphalt at 20, a 12 cm stripe of `paint` centred at
    /// `at` metres.
    fn profile(at: f64, paint: f32) -> Vec<f32> {
        (0..=160)
            .map(|k| {
                let t = (f64::from(k) - 80.0) * 0.01;
                if (t - at).abs() <= 0.06 { paint } else { 20.0 }
            })
            .collect()
    }

    fn check(profile: &[f32], expect: Option<f64>) {
        let got = stripe_offset(profile, 0.01, &PaintSnapConfig::default());
        match (got, expect) {
            (Some(g), Some(e)) => assert!((g - e).abs() < 0.006, "{g} vs {e}"),
            (None, None) => {}
            _ => panic!("{got:?} vs {expect:?}"),
        }
    }

    #[test]
    fn the_stripe_middle_is_found_only_where_paint_stands_out() {
        check(&profile(0.0, 200.0), Some(0.0));
        check(&profile(0.13, 200.0), Some(0.13));
        check(&profile(-0.2, 120.0), Some(-0.2));
        // Too faint (a dash gap, worn away): no move.
        check(&profile(0.1, 23.0), None);
        // Outside the search window: the asphalt's noise is all there is.
        check(&profile(0.5, 200.0), None);
        // No returns around (the profile's ring mostly empty): no move.
        let mut dark = profile(0.0, 200.0);
        for (k, v) in dark.iter_mut().enumerate() {
            if !(30..=130).contains(&k) {
                *v = 0.0;
            }
        }
        check(&dark, None);
    }
}
