//! Ground truth for a crop: lane boundaries clipped to an oriented grid and moved into its
//! pixel frame (DAGMapper trains on crops, section "Dataset").

use crate::{AttachOptions, BoundaryId, EventOrigin, LaneBoundary, LaneGraph, Marking, Result};
use dagmap_geom::{BevGrid, Point2, Polyline};
use std::collections::HashMap;

/// Pieces shorter than this (pixels) are dropped: a corner of a boundary grazing the crop.
pub const MIN_CLIPPED_LENGTH_PX: f64 = 2.0;

/// Clip `boundaries` (world frame) to `grid` and express them in its continuous pixel frame.
///
/// A boundary that leaves and re-enters the crop becomes several pieces. Pieces get new ids
/// `0..`, in input order. A piece keeps its `parent` (its `merges_into`) link only when it
/// still holds the boundary's original start (end) and the other boundary has a piece there;
/// otherwise that end is a plain start (end) at the crop's edge. Per-segment markings follow the
/// geometry. Pieces shorter than [`MIN_CLIPPED_LENGTH_PX`] are dropped.
pub fn clip_boundaries_to_grid(boundaries: &[LaneBoundary], grid: &BevGrid) -> Vec<LaneBoundary> {
    struct Piece {
        source: usize,
        points: Vec<Point2>,
        markings: Vec<Marking>,
        has_start: bool,
        has_end: bool,
    }
    let (w, h) = (grid.width as f64, grid.height as f64);
    let mut pieces: Vec<Piece> = Vec::new();
    for (bi, b) in boundaries.iter().enumerate() {
        let pts: Vec<Point2> = b
            .polyline
            .points()
            .iter()
            .map(|&p| grid.pixel_from_world(p))
            .collect();
        let last = pts.len() - 2;
        let mut open: Option<Piece> = None;
        for k in 0..pts.len() - 1 {
            let (p, q) = (pts[k], pts[k + 1]);
            let Some((t0, t1)) = clip_segment(p, q, w, h) else {
                if let Some(piece) = open.take() {
                    pieces.push(piece);
                }
                continue;
            };
            let (a, c) = (p + (q - p) * t0, p + (q - p) * t1);
            let m = b.segment_marking(k);
            let continues = t0 == 0.0 && open.is_some();
            if !continues && let Some(piece) = open.take() {
                pieces.push(piece);
            }
            let piece = open.get_or_insert_with(|| Piece {
                source: bi,
                points: vec![a],
                markings: Vec::new(),
                has_start: k == 0 && t0 == 0.0,
                has_end: false,
            });
            piece.points.push(c);
            piece.markings.push(m);
            if t1 < 1.0 {
                pieces.push(open.take().expect("open piece"));
            } else if k == last {
                piece.has_end = true;
            }
        }
        if let Some(piece) = open.take() {
            pieces.push(piece);
        }
    }
    // Build the pieces (dropping slivers), then re-attach the links.
    let mut out: Vec<(usize, bool, bool, LaneBoundary)> = Vec::new();
    for piece in pieces {
        let Ok(polyline) = Polyline::new(piece.points.clone()) else {
            continue;
        };
        if polyline.length() < MIN_CLIPPED_LENGTH_PX {
            continue;
        }
        let src = &boundaries[piece.source];
        let segment_markings = if polyline.num_points() == piece.points.len()
            && piece.markings.iter().any(|&m| m != src.marking)
        {
            piece.markings
        } else {
            Vec::new()
        };
        let id = out.len() as u32;
        out.push((
            piece.source,
            piece.has_start,
            piece.has_end,
            LaneBoundary {
                id: BoundaryId(id),
                polyline,
                marking: src.marking,
                parent: None,
                merges_into: None,
                segment_markings,
                fork_origin: src.fork_origin,
                merge_origin: src.merge_origin,
            },
        ));
    }
    relink(boundaries, out, 1.0)
}

/// Give clipped pieces `(source index, holds the source's start, holds its end, piece)` the
/// fork and merge links of their sources where both ends survive: the other boundary has a
/// piece passing within `tolerance` of the link point (strictly inside it for a fork).
fn relink(
    boundaries: &[LaneBoundary],
    out: Vec<(usize, bool, bool, LaneBoundary)>,
    tolerance: f64,
) -> Vec<LaneBoundary> {
    let by_source: HashMap<BoundaryId, Vec<usize>> =
        out.iter()
            .enumerate()
            .fold(HashMap::new(), |mut m, (i, (src, ..))| {
                m.entry(boundaries[*src].id).or_default().push(i);
                m
            });
    // The piece of `target` passing within a pixel of `p` (strictly inside it for a fork).
    let attach =
        |out: &[(usize, bool, bool, LaneBoundary)], target: BoundaryId, p: Point2, fork: bool| {
            by_source.get(&target)?.iter().find_map(|&i| {
                let line = &out[i].3.polyline;
                let n = line.nearest(p);
                let interior = !fork || n.arc < line.length() - 1e-3;
                (n.distance <= tolerance && interior).then_some(out[i].3.id)
            })
        };
    let links: Vec<(Option<BoundaryId>, Option<BoundaryId>)> = out
        .iter()
        .map(|(src, has_start, has_end, b)| {
            let s = &boundaries[*src];
            let parent = s
                .parent
                .filter(|_| *has_start)
                .and_then(|p| attach(&out, p, b.polyline.start(), true));
            let merge = s
                .merges_into
                .filter(|_| *has_end)
                .and_then(|t| attach(&out, t, b.polyline.end(), false));
            (parent, merge)
        })
        .collect();
    out.into_iter()
        .zip(links)
        .map(|((.., mut b), (parent, merge))| {
            b.parent = parent;
            b.merges_into = merge;
            if parent.is_none() {
                b.fork_origin = EventOrigin::Given;
            }
            if merge.is_none() {
                b.merge_origin = EventOrigin::Given;
            }
            b
        })
        .collect()
}

/// The parts of `boundaries` (world frame) where `observed(point)` holds, sampled every
/// `spacing_m`: the ground truth a sensor could see (a synthetic crop's GT also holds the lines
/// of road no pass scanned). Runs shorter than `min_length_m` are dropped; pieces get new ids
/// `0..` and keep fork/merge links as [`clip_boundaries_to_grid`] does. Per-segment markings
/// are dropped (each piece keeps its boundary's marking).
pub fn clip_boundaries_to_observed(
    boundaries: &[LaneBoundary],
    observed: impl Fn(Point2) -> bool,
    spacing_m: f64,
    min_length_m: f64,
) -> Vec<LaneBoundary> {
    let mut out: Vec<(usize, bool, bool, LaneBoundary)> = Vec::new();
    for (bi, b) in boundaries.iter().enumerate() {
        let Ok(dense) = b.polyline.densify(spacing_m.max(1e-3)) else {
            continue;
        };
        let pts = dense.points();
        let mut k = 0;
        while k < pts.len() {
            if !observed(pts[k]) {
                k += 1;
                continue;
            }
            let start = k;
            while k < pts.len() && observed(pts[k]) {
                k += 1;
            }
            let Ok(line) = Polyline::new(pts[start..k].to_vec()) else {
                continue;
            };
            if line.length() < min_length_m {
                continue;
            }
            let id = out.len() as u32;
            out.push((
                bi,
                start == 0,
                k == pts.len(),
                LaneBoundary {
                    id: BoundaryId(id),
                    polyline: line,
                    marking: b.marking,
                    parent: None,
                    merges_into: None,
                    segment_markings: Vec::new(),
                    fork_origin: b.fork_origin,
                    merge_origin: b.merge_origin,
                },
            ));
        }
    }
    relink(boundaries, out, spacing_m.max(1e-3))
}

/// Liang-Barsky: the parameter range `[t0, t1]` of segment `p -> q` inside `[0, w] x [0, h]`.
fn clip_segment(p: Point2, q: Point2, w: f64, h: f64) -> Option<(f64, f64)> {
    let d = q - p;
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (den, num) in [(-d.x, p.x), (d.x, w - p.x), (-d.y, p.y), (d.y, h - p.y)] {
        if den == 0.0 {
            if num < 0.0 {
                return None;
            }
            continue;
        }
        let t = num / den;
        if den < 0.0 {
            t0 = t0.max(t);
        } else {
            t1 = t1.min(t);
        }
    }
    (t0 < t1).then_some((t0, t1))
}

impl LaneGraph {
    /// This graph (world frame) clipped to `grid` and expressed in its continuous pixel frame:
    /// the ground truth of one crop. See [`clip_boundaries_to_grid`].
    pub fn clipped_to_grid(&self, grid: &BevGrid) -> Result<LaneGraph> {
        let pieces = clip_boundaries_to_grid(&self.to_boundaries(), grid);
        LaneGraph::from_boundaries(
            &pieces,
            &AttachOptions {
                tolerance_m: f64::MAX,
            },
        )
    }
}

impl LaneGraph {
    /// This graph restricted to where `observed` holds; see [`clip_boundaries_to_observed`].
    pub fn observed_only(
        &self,
        observed: impl Fn(Point2) -> bool,
        spacing_m: f64,
        min_length_m: f64,
    ) -> Result<LaneGraph> {
        let pieces =
            clip_boundaries_to_observed(&self.to_boundaries(), observed, spacing_m, min_length_m);
        LaneGraph::from_boundaries(
            &pieces,
            &AttachOptions {
                tolerance_m: f64::MAX,
            },
        )
    }
}

impl LaneGraph {
    /// A graph given in `grid`'s continuous pixel frame (a crop's ground truth or a prediction
    /// on it) moved back into the world frame (metres).
    pub fn world_from_grid_pixels(&self, grid: &BevGrid) -> Result<LaneGraph> {
        let moved: Vec<LaneBoundary> = self
            .to_boundaries()
            .into_iter()
            .filter_map(|mut b| {
                b.polyline = b.polyline.map_points(|p| grid.world_from_pixel(p)).ok()?;
                Some(b)
            })
            .collect();
        LaneGraph::from_boundaries(
            &moved,
            &AttachOptions {
                tolerance_m: f64::MAX,
            },
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segment_clipping() {
        let (w, h) = (10.0, 5.0);
        let c = |a: (f64, f64), b: (f64, f64)| {
            clip_segment(Point2::new(a.0, a.1), Point2::new(b.0, b.1), w, h)
        };
        assert_eq!(c((1.0, 1.0), (2.0, 2.0)), Some((0.0, 1.0)));
        assert_eq!(c((-10.0, 2.0), (10.0, 2.0)), Some((0.5, 1.0)));
        assert_eq!(c((-1.0, -1.0), (-2.0, 3.0)), None);
        assert_eq!(c((5.0, 10.0), (5.0, 6.0)), None);
        let (t0, t1) = c((5.0, -5.0), (5.0, 15.0)).unwrap();
        assert!((t0 - 0.25).abs() < 1e-12 && (t1 - 0.5).abs() < 1e-12);
    }
}
