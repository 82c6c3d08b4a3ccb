//! Continuity across seams (ours, for regions mapped crop by crop, issue 21): where a
//! ground-truth boundary crosses the seam between two neighbouring crops' cores, does one
//! predicted boundary carry it across, or does the prediction break there?
//!
//! A crossing is counted where the ground truth is observed at the seam and `reach_m` before
//! and after it along the boundary. It is *covered* when predicted boundaries lie within
//! `tolerance_m` of both the point before and the point after, and *one boundary* when a single
//! predicted boundary lies within `tolerance_m` of the point before, the crossing itself and
//! the point after.

use dagmap_geom::{BevGrid, Point2};
use dagmap_graph::LaneGraph;
use serde::{Deserialize, Serialize};

/// Settings of [`seam_counts`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SeamConfig {
    /// How far before and after the seam the boundary is checked (metres).
    pub reach_m: f64,
    /// How close a predicted boundary must come (metres; 10 px at 5 cm).
    pub tolerance_m: f64,
    /// Sampling step along the ground truth (metres).
    pub step_m: f64,
}

impl Default for SeamConfig {
    fn default() -> Self {
        Self {
            reach_m: 10.0,
            tolerance_m: 0.5,
            step_m: 0.25,
        }
    }
}

/// Crossings of seams, summed over seams (additive).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SeamCounts {
    /// Ground-truth crossings counted.
    pub crossings: usize,
    /// Of those, the ones with a prediction on both sides.
    pub covered: usize,
    /// Of those, the ones one predicted boundary carries across.
    pub one_boundary: usize,
}

impl SeamCounts {
    /// Add another seam's counts.
    pub fn add(&mut self, o: &SeamCounts) {
        self.crossings += o.crossings;
        self.covered += o.covered;
        self.one_boundary += o.one_boundary;
    }

    /// `one_boundary / crossings`, `None` without crossings.
    pub fn share_of_crossings(&self) -> Option<f64> {
        (self.crossings > 0).then(|| self.one_boundary as f64 / self.crossings as f64)
    }

    /// `one_boundary / covered`: of the crossings the prediction found on both sides, the
    /// share it did not break; `None` without any.
    pub fn share_of_covered(&self) -> Option<f64> {
        (self.covered > 0).then(|| self.one_boundary as f64 / self.covered as f64)
    }
}

/// Count how `pred` carries the boundaries of `gt` across the seam between the neighbouring
/// cores `a` and `b` (world frame), where `observed` holds.
pub fn seam_counts(
    gt: &LaneGraph,
    pred: &LaneGraph,
    a: &BevGrid,
    b: &BevGrid,
    observed: impl Fn(Point2) -> bool,
    cfg: &SeamConfig,
) -> SeamCounts {
    let preds: Vec<_> = pred
        .to_boundaries()
        .into_iter()
        .map(|b| b.polyline)
        .collect();
    let near =
        |line: &dagmap_geom::Polyline, q: Point2| line.nearest(q).distance <= cfg.tolerance_m;
    let mut counts = SeamCounts::default();
    let step = cfg.step_m.max(1e-3);
    for g in gt.to_boundaries() {
        let line = &g.polyline;
        let len = line.length();
        let n = (len / step).floor() as usize;
        let side = |p: Point2| match (a.contains_world(p), b.contains_world(p)) {
            (true, _) => 1u8,
            (_, true) => 2,
            _ => 0,
        };
        let mut prev = side(line.point_at(0.0));
        for k in 1..=n {
            let s = k as f64 * step;
            let here = side(line.point_at(s));
            let crossed = prev != 0 && here != 0 && prev != here;
            prev = here;
            if !crossed || s < cfg.reach_m || s + cfg.reach_m > len {
                continue;
            }
            let (p0, c, p1) = (
                line.point_at(s - cfg.reach_m),
                line.point_at(s),
                line.point_at(s + cfg.reach_m),
            );
            if !(observed(p0) && observed(c) && observed(p1)) {
                continue;
            }
            counts.crossings += 1;
            if preds.iter().any(|l| near(l, p0)) && preds.iter().any(|l| near(l, p1)) {
                counts.covered += 1;
                if preds
                    .iter()
                    .any(|l| near(l, p0) && near(l, c) && near(l, p1))
                {
                    counts.one_boundary += 1;
                }
            }
        }
    }
    counts
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_graph as graph;

    fn check(pred: &[&[(f64, f64)]], expect: SeamCounts) {
        // Two cores side by side along x, the seam at x = 100; two GT lines crossing it.
        let a = BevGrid::new(Point2::new(0.0, 10.0), 0.5, 200, 40).unwrap();
        let b = BevGrid::new(Point2::new(100.0, 10.0), 0.5, 200, 40).unwrap();
        let gt = graph(&[&[(50.0, 2.0), (150.0, 2.0)], &[(50.0, -2.0), (150.0, -2.0)]]);
        let got = seam_counts(&gt, &graph(pred), &a, &b, |_| true, &SeamConfig::default());
        assert_eq!(got, expect, "{pred:?}");
    }

    #[test]
    fn seams_count_crossings_coverage_and_breaks() {
        let one = |c, v, o| SeamCounts {
            crossings: c,
            covered: v,
            one_boundary: o,
        };
        // Both lines carried across by one boundary each.
        check(
            &[&[(60.0, 2.0), (140.0, 2.0)], &[(60.0, -2.0), (140.0, -2.0)]],
            one(2, 2, 2),
        );
        // The upper line broken at the seam: two pieces meeting there.
        check(
            &[
                &[(60.0, 2.0), (100.0, 2.0)],
                &[(100.1, 2.0), (140.0, 2.0)],
                &[(60.0, -2.0), (140.0, -2.0)],
            ],
            one(2, 2, 1),
        );
        // The lower line missed altogether: not covered, not a break.
        check(&[&[(60.0, 2.0), (140.0, 2.0)]], one(2, 1, 1));
    }
}
