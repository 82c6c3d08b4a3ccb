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

/// Where [`LaneGraph::ridge_shifts`] would move one vertex: `shift` metres along `normal`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RidgeShift {
    /// Unit normal of the boundary at the vertex (left of its heading).
    pub normal: Vector2,
    /// Signed distance along `normal` to the band's middle.
    pub shift: f64,
}

/// The choice of [`RidgeConfig::weight`] from decoded graphs and their ground truth (ours):
/// for vertex `i` with ridge shift `s_i` and lateral ground-truth offset `e_i` (both along the
/// boundary's normal), moving `w` of the way leaves the error `|e_i - w s_i|`. The fit takes the
/// `w` on a grid of 0.05 in [0, 1] that puts the most vertices within the given tolerances (the
/// metric's thresholds): 0 when the field adds nothing, 1 when it alone is right.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RidgeFit {
    /// Lateral ground-truth offsets of the vertices used (metres, signed along the normal).
    pub offsets: Vec<f64>,
    /// Their ridge shifts, in the same order.
    pub shifts: Vec<f64>,
}

impl RidgeFit {
    /// Vertices further than this (metres) from the ground truth are not on a boundary the fit
    /// can use: a false trace, or one on a line the ground truth lacks.
    pub const MAX_OFFSET_M: f64 = 0.5;

    /// Add the vertices of `pred` that lie within [`RidgeFit::MAX_OFFSET_M`] of `gt` and have a
    /// ridge shift in `field`. Both graphs in the world frame of `field`'s grid.
    pub fn add(
        &mut self,
        pred: &LaneGraph,
        field: &Raster<f32>,
        gt: &LaneGraph,
        cfg: &RidgeConfig,
    ) {
        let lines: Vec<_> = gt.to_boundaries().into_iter().map(|b| b.polyline).collect();
        for (id, s) in pred.ridge_shifts(field, cfg).iter().enumerate() {
            let Some(s) = s else { continue };
            let p = pred.vertex(id).position;
            let Some(near) = lines
                .iter()
                .map(|l| l.nearest(p))
                .min_by(|a, b| a.distance.total_cmp(&b.distance))
            else {
                return;
            };
            if near.distance > Self::MAX_OFFSET_M {
                continue;
            }
            let e = (near.point - p).dot(&s.normal);
            self.offsets.push(e);
            self.shifts.push(s.shift);
        }
    }

    /// The weight in [0, 1] (steps of 0.05) that maximises the mean over `tols` of the share
    /// of vertices within that tolerance; the smallest of equals. `None` before any vertex.
    pub fn best_weight(&self, tols: &[f64]) -> Option<f64> {
        if self.offsets.is_empty() || tols.is_empty() {
            return None;
        }
        let score = |w: f64| -> f64 {
            tols.iter()
                .filter_map(|&t| self.share_within(w, t))
                .sum::<f64>()
        };
        let mut best = (0.0, score(0.0));
        for k in 1..=20 {
            let w = f64::from(k) * 0.05;
            let s = score(w);
            if s > best.1 + 1e-12 {
                best = (w, s);
            }
        }
        Some(best.0)
    }

    /// The median absolute lateral error of the used vertices had they moved `w` of the way.
    pub fn median_error(&self, w: f64) -> Option<f64> {
        let mut e: Vec<f64> = self
            .offsets
            .iter()
            .zip(&self.shifts)
            .map(|(e, s)| (e - w * s).abs())
            .collect();
        if e.is_empty() {
            return None;
        }
        e.sort_by(f64::total_cmp);
        Some(e[e.len() / 2])
    }

    /// The share of used vertices within `tol` metres of the ground truth had they moved `w` of
    /// the way.
    pub fn share_within(&self, w: f64, tol: f64) -> Option<f64> {
        let n = self.offsets.len();
        (n > 0).then(|| {
            let k = self
                .offsets
                .iter()
                .zip(&self.shifts)
                .filter(|(e, s)| (*e - w * *s).abs() <= tol)
                .count();
            k as f64 / n as f64
        })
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
    /// For every vertex, the unit normal of its boundary there and the signed distance along it
    /// to the middle of `field`'s band (see [`LaneGraph::snapped_to_ridge`]); `None` where
    /// there is no such band within `cfg.max_shift_m`. `cfg.weight` is not applied.
    pub fn ridge_shifts(&self, field: &Raster<f32>, cfg: &RidgeConfig) -> Vec<Option<RidgeShift>> {
        let grid = field.grid();
        let step = cfg.step_m.max(1e-3);
        let half = (cfg.search_m.max(step) / step).round() as usize;
        let t0 = -(half as f64) * step;
        let mut profile = vec![0f32; 2 * half + 1];
        (0..self.num_vertices())
            .map(|id| {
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
                band_middle(&profile, half, t0, step, cfg)
                    .filter(|t| t.abs() <= cfg.max_shift_m)
                    .map(|shift| RidgeShift { normal, shift })
            })
            .collect()
    }

    /// Every vertex moved across its boundary to the ridge of `field` (a raster on any grid,
    /// sampled bilinearly; D of the DT header on the input grid): the middle of the band where
    /// the field stays within `cfg.drop` of the peak nearest the vertex on a profile across the
    /// local tangent, or `cfg.weight` of the way there. Vertices without such a peak within
    /// `cfg.max_shift_m` stay. Topology, states and confidences are unchanged; directions are
    /// recomputed from the moved positions; a merge that the moves left off its target lands
    /// on it again ([`LaneGraph::with_merges_on_target`]).
    pub fn snapped_to_ridge(&self, field: &Raster<f32>, cfg: &RidgeConfig) -> Result<LaneGraph> {
        let moved: Vec<Point2> = self
            .ridge_shifts(field, cfg)
            .iter()
            .enumerate()
            .map(|(id, s)| {
                let p = self.vertex(id).position;
                s.map_or(p, |s| p + s.normal * (cfg.weight * s.shift))
            })
            .collect();
        self.with_positions(&moved)?.with_merges_on_target()
    }

    /// The same graph with vertex `i` at `positions[i]`; each vertex's direction becomes the
    /// heading from its parent (a root keeps its own).
    pub(crate) fn with_positions(&self, positions: &[Point2]) -> Result<LaneGraph> {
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

    fn check_fit(offsets: &[f64], shifts: &[f64], tols: &[f64], expect: Option<f64>) {
        let fit = RidgeFit {
            offsets: offsets.to_vec(),
            shifts: shifts.to_vec(),
        };
        let got = fit.best_weight(tols);
        match (got, expect) {
            (Some(g), Some(e)) => assert!((g - e).abs() < 1e-9, "{offsets:?}: {g} != {e}"),
            (g, e) => assert_eq!(g, e, "{offsets:?}"),
        }
    }

    #[test]
    fn the_fitted_weight_is_where_most_vertices_come_within_the_tolerance() {
        let shifts = [0.2, -0.3, 0.25, -0.15, 0.3];
        // Decoded positions already right: stay.
        check_fit(&[0.0; 5], &shifts, &[0.001], Some(0.0));
        // The ridge exactly right: move all the way.
        check_fit(&shifts, &shifts, &[0.001], Some(1.0));
        // Truth half way between (two estimates with equal errors of opposite sign).
        let half: Vec<f64> = shifts.iter().map(|s| 0.5 * s).collect();
        check_fit(&half, &shifts, &[0.01], Some(0.5));
        // One outlier far off does not pull the weight as a mean would.
        let mut off = half.clone();
        off[0] = 5.0;
        check_fit(&off, &shifts, &[0.01], Some(0.5));
        // Nothing to fit.
        check_fit(&[], &[], &[0.05], None);
        assert_eq!(
            RidgeFit::default().median_error(0.5),
            None,
            "no vertex, no error"
        );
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
        // Fitted against the ridge line as ground truth: all the way, from the line beside it
        // only (the far one is no boundary of the ground truth).
        let truth: Vec<Point2> = (0..61)
            .map(|x| Point2::new(x as f64, ridge_y(x as f64)))
            .collect();
        let gt = LaneGraph::from_boundaries(
            &[LaneBoundary::new(0, Polyline::new(truth).unwrap())],
            &AttachOptions::default(),
        )
        .unwrap();
        let mut fit = RidgeFit::default();
        fit.add(&g, &field, &gt, &cfg);
        assert_eq!(fit.offsets.len(), 51);
        // The smallest weight that brings every vertex within 2 cm: 0.25 m off, ~0.92.
        let w = fit.best_weight(&[0.02]).unwrap();
        assert!((0.9..=1.0).contains(&w), "{w}");
        assert!((fit.median_error(0.0).unwrap() - 0.25).abs() < 0.02);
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
