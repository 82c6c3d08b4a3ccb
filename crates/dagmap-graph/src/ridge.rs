//! Lateral refinement of a decoded graph against a ridge field (ours, not the paper's): each
//! vertex moves across its boundary to the middle of the band where the field stays near its
//! local peak. With the DT header's D (`8 - d`, a cone along every lane boundary) the band's
//! middle is the boundary, found to a fraction of D's cell even though D is predicted at H/4:
//! the two crossings of a level set of a bilinearly sampled cone lie symmetrically about its
//! apex.

use crate::error::Result;
use crate::{GraphBuilder, LaneGraph, VertexId};
use dagmap_geom::{Point2, Raster, Vector2, heading_of};
use serde::{Deserialize, Serialize};

/// Settings of [`LaneGraph::snapped_to_ridge`]. Distances in metres.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RidgeConfig {
    /// The profile across a vertex reaches this far on either side.
    pub search_m: f64,
    /// Spacing of the profile's samples.
    pub step_m: f64,
    /// The band is where the field stays within `drop` of the peak nearest the vertex.
    pub drop: f32,
    /// A peak lower than this is not a boundary: the vertex stays.
    pub min_peak: f32,
    /// A vertex moves at most this far; a band whose middle is further stays unused.
    pub max_shift_m: f64,
    /// The share of the way to the band's middle a vertex moves: 1 trusts the field alone, 0.5
    /// averages it with the decoded position (two estimates with independent errors).
    pub weight: f64,
}

impl Default for RidgeConfig {
    fn default() -> Self {
        Self {
            search_m: 1.5,
            step_m: 0.05,
            drop: 0.7,
            min_peak: 6.0,
            max_shift_m: 0.6,
            weight: 0.5,
        }
    }
}

/// The signed offset along the profile `f` (samples at `t0 + k * step`) of the middle of the band
/// around the local peak nearest `t = 0` (the sample `k0`), or `None` when there is no peak of
/// at least `min_peak` or the band runs off the profile.
fn band_middle(f: &[f32], k0: usize, t0: f64, step: f64, cfg: &RidgeConfig) -> Option<f64> {
    let n = f.len();
    if n < 3 || k0 >= n {
        return None;
    }
    // Climb to the nearest local peak.
    let mut k = k0;
    loop {
        let left = if k > 0 { f[k - 1] } else { f32::MIN };
        let right = f.get(k + 1).copied().unwrap_or(f32::MIN);
        if right > f[k] && right >= left {
            k += 1;
        } else if left > f[k] {
            k -= 1;
        } else {
            break;
        }
    }
    let peak = f[k];
    if !peak.is_finite() || peak < cfg.min_peak {
        return None;
    }
    let level = peak - cfg.drop;
    // Where the profile first falls below `level` on either side of the peak, linearly
    // interpolated between samples.
    let crossing = |dir: isize| -> Option<f64> {
        let mut i = k as isize;
        loop {
            let j = i + dir;
            if j < 0 || j as usize >= n {
                return None;
            }
            let (a, b) = (f[i as usize], f[j as usize]);
            if b < level {
                let frac = f64::from((a - level) / (a - b));
                return Some(t0 + step * (i as f64 + dir as f64 * frac));
            }
            i = j;
        }
    };
    let (lo, hi) = (crossing(-1)?, crossing(1)?);
    Some(0.5 * (lo + hi))
}

impl LaneGraph {
    /// Every vertex moved across its boundary to the ridge of `field` (a raster on any grid,
    /// sampled bilinearly; D of the DT header on the input grid): the middle of the band where
    /// the field stays within `cfg.drop` of the peak nearest the vertex on a profile across the
    /// local tangent, or `cfg.weight` of the way there. Vertices without such a peak within `cfg.max_shift_m` stay. Topology,
    /// states and confidences are unchanged; directions are recomputed from the moved
    /// positions.
    pub fn snapped_to_ridge(&self, field: &Raster<f32>, cfg: &RidgeConfig) -> Result<LaneGraph> {
        let grid = field.grid();
        let step = cfg.step_m.max(1e-3);
        let half = (cfg.search_m.max(step) / step).round() as usize;
        let t0 = -(half as f64) * step;
        let mut profile = vec![0f32; 2 * half + 1];
        let n = self.num_vertices();
        let mut moved: Vec<Point2> = Vec::with_capacity(n);
        for id in 0..n {
            let v = self.vertex(id);
            let before = self.parent(id).map(|p| self.vertex(p).position);
            let after = self
                .children(id)
                .iter()
                .map(|&c| self.vertex(c).position)
                .next();
            let heading = match (before, after) {
                (Some(a), Some(b)) if (b - a).norm() > 1e-6 => heading_of(b - a),
                _ => v.direction,
            };
            let normal = Vector2::new(-heading.sin(), heading.cos());
            for (k, s) in profile.iter_mut().enumerate() {
                let t = t0 + k as f64 * step;
                *s = field.sample_bilinear(grid.pixel_from_world(v.position + normal * t));
            }
            let shift = band_middle(&profile, half, t0, step, cfg)
                .filter(|t| t.abs() <= cfg.max_shift_m)
                .unwrap_or(0.0);
            moved.push(v.position + normal * (cfg.weight * shift));
        }
        self.with_positions(&moved)
    }

    /// The same graph with vertex `i` at `positions[i]`; each vertex's direction becomes the
    /// heading from its parent (a root keeps its own).
    fn with_positions(&self, positions: &[Point2]) -> Result<LaneGraph> {
        let mut b = GraphBuilder::new();
        for m in self.boundary_metas() {
            b.add_boundary(*m);
        }
        for (id, &p) in positions.iter().enumerate() {
            let mut v = *self.vertex(id);
            v.position = p;
            if let Some(q) = self.parent(id).map(|q: VertexId| positions[q])
                && (p - q).norm() > 1e-9
            {
                v.direction = heading_of(p - q);
            }
            b.add_vertex(v, self.boundary_index_of(id));
        }
        let same: Vec<VertexId> = (0..self.num_vertices()).collect();
        self.copy_kept_edges(&same, &mut b);
        b.build()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> RidgeConfig {
        RidgeConfig::default()
    }

    #[test]
    fn the_band_middle_of_a_cone_is_its_apex() {
        // A cone 8 - |t - 0.23| / 0.4 sampled every 0.05 from -1.5.
        let step = 0.05;
        let f: Vec<f32> = (0..61)
            .map(|k| {
                let t = -1.5 + k as f64 * step;
                (8.0 - (t - 0.23).abs() / 0.4) as f32
            })
            .collect();
        let m = band_middle(&f, 30, -1.5, step, &cfg()).unwrap();
        assert!((m - 0.23).abs() < 0.01, "{m}");
    }

    #[test]
    fn a_low_peak_or_an_open_band_gives_nothing() {
        let low = vec![3f32; 61];
        assert_eq!(band_middle(&low, 30, -1.5, 0.05, &cfg()), None);
        // A plateau that never drops within the profile.
        let flat = vec![8f32; 61];
        assert_eq!(band_middle(&flat, 30, -1.5, 0.05, &cfg()), None);
    }

    #[test]
    fn vertices_beside_a_curved_ridge_move_onto_it_and_the_rest_stay() {
        use crate::{AttachOptions, LaneBoundary};
        use dagmap_geom::{BevGrid, Polyline};
        // A ridge y = 10 + 0.5 sin(x / 8) as D = 8 - d / 0.4 (d in metres), on a 10 cm grid.
        // Rows run south: the grid covers y from 0 to 20 m.
        let grid = BevGrid::new(Point2::new(0.0, 20.0), 0.1, 600, 200).unwrap();
        let ridge_y = |x: f64| 10.0 + 0.5 * (x / 8.0).sin();
        let field: Vec<f32> = (0..200 * 600)
            .map(|i| {
                let p = grid
                    .world_from_pixel(Point2::new((i % 600) as f64 + 0.5, (i / 600) as f64 + 0.5));
                // The vertical distance is within 1% of the normal one for this gentle curve.
                (8.0 - (p.y - ridge_y(p.x)).abs() / 0.4).max(0.0) as f32
            })
            .collect();
        let field = Raster::from_vec(grid, field).unwrap();
        // One line 25 cm beside the ridge, another 5 m from it (no peak nearby).
        let beside: Vec<Point2> = (5..56)
            .map(|x| Point2::new(x as f64, ridge_y(x as f64) + 0.25))
            .collect();
        let far: Vec<Point2> = (5..56).map(|x| Point2::new(x as f64, 4.0)).collect();
        let boundaries = [
            LaneBoundary::new(0, Polyline::new(beside).unwrap()),
            LaneBoundary::new(1, Polyline::new(far.clone()).unwrap()),
        ];
        let g = LaneGraph::from_boundaries(&boundaries, &AttachOptions::default()).unwrap();
        let cfg = RidgeConfig {
            weight: 1.0,
            ..RidgeConfig::default()
        };
        let snapped = g.snapped_to_ridge(&field, &cfg).unwrap();
        // Half way: 12.5 cm off.
        let half = g.snapped_to_ridge(&field, &RidgeConfig::default()).unwrap();
        let v = half.vertex(10).position;
        assert!((v.y - ridge_y(v.x) - 0.125).abs() < 0.02, "{v:?}");
        assert_eq!(snapped.num_vertices(), g.num_vertices());
        assert_eq!(snapped.num_edges(), g.num_edges());
        for id in 0..g.num_vertices() {
            let (a, b) = (g.vertex(id), snapped.vertex(id));
            assert_eq!((a.state, g.children(id)), (b.state, snapped.children(id)));
            if g.boundary_of(id).id.0 == 0 {
                let off = b.position.y - ridge_y(b.position.x);
                assert!(off.abs() < 0.02, "vertex {id}: {off} m off the ridge");
            } else {
                assert_eq!(
                    a.position, b.position,
                    "vertex {id} far from the ridge moved"
                );
            }
        }
    }
}
