//! Recall on the ground truth that runs at a steep angle to the image's columns (ours,
//! session 32).
//!
//! Crops are cut along the drive, so almost every lane boundary runs within a few degrees of
//! the image's columns, and a network trained on such crops can miss the rest: ramps that
//! leave the road at a right angle, loops of an interchange. The pooled recall hides them
//! (they are a few percent of the length), so [`steep_counts`] scores them on their own.

use crate::{Counts, MetricsConfig, Result, score_polylines};
use dagmap_geom::{Point2, Polyline};
use dagmap_graph::LaneGraph;

/// The pieces of `lines` whose segments run more than `min_off_rad` off the undirected axis
/// of `columns_heading` (world radians): maximal runs of such segments, each a polyline.
pub fn steep_pieces(lines: &[&Polyline], columns_heading: f64, min_off_rad: f64) -> Vec<Polyline> {
    let axis = (columns_heading.cos(), columns_heading.sin());
    let max_cos = min_off_rad.cos();
    let mut out = Vec::new();
    for line in lines {
        let mut run: Vec<Point2> = Vec::new();
        for (a, b) in line.segments() {
            let d = b - a;
            let len = d.norm();
            let steep = len > 0.0 && ((d.x * axis.0 + d.y * axis.1) / len).abs() < max_cos;
            if steep {
                if run.is_empty() {
                    run.push(a);
                }
                run.push(b);
            } else if run.len() >= 2 {
                out.extend(Polyline::new(std::mem::take(&mut run)).ok());
            } else {
                run.clear();
            }
        }
        if run.len() >= 2 {
            out.extend(Polyline::new(run).ok());
        }
    }
    out
}

/// Each of `preds` scored against the steep part of `gt` ([`steep_pieces`], cut once for
/// all of them): the recall lengths of the returned counts (`gt_length_m`, each threshold's
/// `gt_matched_m`) are those of the ground truth running more than `min_off_deg` off the
/// image's columns (`columns_heading`, world radians: a grid's `yaw`). Precision and topology
/// in them mean nothing and are zeroed.
pub fn steep_counts(
    preds: &[LaneGraph],
    gt: &LaneGraph,
    columns_heading: f64,
    min_off_deg: f64,
    config: &MetricsConfig,
) -> Result<Vec<Counts>> {
    let gt_b = gt.to_boundaries();
    let gl: Vec<&Polyline> = gt_b.iter().map(|b| &b.polyline).collect();
    let steep = steep_pieces(&gl, columns_heading, min_off_deg.to_radians());
    let sl: Vec<&Polyline> = steep.iter().collect();
    preds
        .iter()
        .map(|pred| {
            let pred_b = pred.to_boundaries();
            let pl: Vec<&Polyline> = pred_b.iter().map(|b| &b.polyline).collect();
            let mut c = score_polylines(&pl, &sl, config)?;
            c.pred_length_m = 0.0;
            for t in &mut c.thresholds {
                t.pred_matched_m = 0.0;
            }
            c.gt_boundaries = 0;
            c.gt_topology_correct = 0;
            c.pred_unassigned = 0;
            Ok(c)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_graph as graph;

    /// (steep ground-truth length, its length matched at 10 px) for `pred` against `gt`,
    /// columns along +x, 30 degrees.
    fn check(pred: &[&[(f64, f64)]], gt: &[&[(f64, f64)]], expect: (f64, f64)) {
        let c = &steep_counts(
            &[graph(pred)],
            &graph(gt),
            0.0,
            30.0,
            &MetricsConfig::default(),
        )
        .unwrap()[0];
        let at10 = c
            .thresholds
            .iter()
            .find(|t| t.threshold_px == 10.0)
            .unwrap();
        assert!(
            (c.gt_length_m - expect.0).abs() < 1e-6 && (at10.gt_matched_m - expect.1).abs() < 1e-6,
            "got ({}, {}), expected {expect:?}",
            c.gt_length_m,
            at10.gt_matched_m
        );
    }

    #[test]
    fn only_the_steep_part_of_the_ground_truth_counts() {
        // A road along x and a ramp leaving it at a right angle after 50 m, 20 m long.
        let road: &[(f64, f64)] = &[(0.0, 0.0), (100.0, 0.0)];
        let ramp: &[(f64, f64)] = &[(40.0, 0.0), (50.0, 1.0), (50.0, 21.0)];
        // The road traced, the ramp not: none of the 20 m steep run is found.
        check(&[road], &[road, ramp], (20.0, 0.0));
        // The ramp's steep run traced 20 cm off: all of it.
        check(
            &[road, &[(50.2, 1.0), (50.2, 21.0)]],
            &[road, ramp],
            (20.0, 20.0),
        );
        // Half of it traced: its 10 m, and the 0.5 m (10 px at 5 cm) before the trace starts.
        check(
            &[&[(50.0, 11.0), (50.0, 21.0)]],
            &[road, ramp],
            (20.0, 10.5),
        );
        // Ground truth within 30 degrees of the columns has no steep part at all.
        check(&[road], &[road, &[(0.0, 5.0), (100.0, 40.0)]], (0.0, 0.0));
    }

    #[test]
    fn steep_runs_are_cut_where_the_line_turns_back_along_the_columns() {
        let line = Polyline::from_xy(&[
            (0.0, 0.0),
            (10.0, 0.0),
            (10.0, 10.0),
            (20.0, 10.0),
            (20.0, -5.0),
        ])
        .unwrap();
        let pieces = steep_pieces(&[&line], 0.0, 30f64.to_radians());
        let lengths: Vec<f64> = pieces.iter().map(Polyline::length).collect();
        assert_eq!(lengths, vec![10.0, 15.0]);
        // Along the columns of a grid turned by 90 degrees, the other two segments are steep.
        let pieces = steep_pieces(&[&line], std::f64::consts::FRAC_PI_2, 30f64.to_radians());
        let lengths: Vec<f64> = pieces.iter().map(Polyline::length).collect();
        assert_eq!(lengths, vec![10.0, 10.0]);
    }
}
