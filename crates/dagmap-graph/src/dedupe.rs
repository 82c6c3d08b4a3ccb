//! Removal of retraced stretches (ours, not the paper's): a recovery trace often starts on a
//! boundary an earlier pass already traced (at the end of D's skeleton the pass left uncovered
//! beside it) and follows it, sometimes to the image border, sometimes into a branch nobody
//! traced. The paper's topology metric counts such a duplicate as a second polyline on one
//! ground-truth boundary. [`LaneGraph::without_duplicate_runs`] cuts the leading and trailing
//! stretches of a boundary that run along another one, so what is left starts (or ends) beside
//! the other boundary, where [`LaneGraph::attached`] turns it into a fork (or a merge).

use crate::error::Result;
use crate::{BoundaryMeta, GraphBuilder, LaneGraph, VertexId, VertexState};
use dagmap_geom::{Point2, segment_distance};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// Settings of [`LaneGraph::without_duplicate_runs`]. Distances in metres.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DuplicateConfig {
    /// A vertex this close to another boundary runs along it (lane boundaries are about 3.5 m
    /// apart; a fork's taper stays within this for some metres, which
    /// [`crate::AttachLooseConfig::extend_m`] gives back).
    pub radius_m: f64,
    /// Leading or trailing runs shorter than this stay.
    pub min_run_m: f64,
    /// A run that reaches to within this of a boundary's start (end) counts as leading
    /// (trailing): two traces of one line rarely start or stop at the same vertex, so the
    /// longer one's last vertex or two lie past the other's end, more than `radius_m` from it.
    /// The stub goes with the run.
    pub end_slack_m: f64,
}

impl Default for DuplicateConfig {
    fn default() -> Self {
        Self {
            radius_m: 1.0,
            min_run_m: 8.0,
            end_slack_m: 4.0,
        }
    }
}

/// A segment of boundary `.0` from vertex `.1` to vertex `.2`.
type Segment = (usize, VertexId, VertexId);

/// The segments of all boundaries in a uniform grid of `cell` metres.
struct SegmentGrid {
    cell: f64,
    cells: HashMap<(i64, i64), Vec<Segment>>,
}

impl SegmentGrid {
    fn key(&self, p: Point2) -> (i64, i64) {
        (
            (p.x / self.cell).floor() as i64,
            (p.y / self.cell).floor() as i64,
        )
    }

    fn insert(&mut self, a: Point2, b: Point2, item: Segment) {
        let (ka, kb) = (self.key(a), self.key(b));
        for x in ka.0.min(kb.0)..=ka.0.max(kb.0) {
            for y in ka.1.min(kb.1)..=ka.1.max(kb.1) {
                self.cells.entry((x, y)).or_default().push(item);
            }
        }
    }
}

impl LaneGraph {
    /// The graph without the leading and trailing stretches of its boundaries that run along
    /// another boundary (every vertex within `cfg.radius_m` of it for at least
    /// `cfg.min_run_m`). Shorter boundaries are cut first, against what is left of the others,
    /// so of two boundaries tracing one line the shorter gives way. A root boundary that runs
    /// along others over its whole length is dropped unless something forks from or merges into
    /// it.
    /// A branch keeps its start (it leaves its parent there), a Fork vertex and the vertex
    /// after it always stay, and a boundary whose end is cut no longer merges.
    pub fn without_duplicate_runs(&self, cfg: &DuplicateConfig) -> Result<LaneGraph> {
        let metas = self.boundary_metas();
        let paths = self.boundary_paths();
        // Each boundary's own vertices (not the fork vertex it hangs off).
        let own: Vec<&[VertexId]> = paths
            .iter()
            .zip(metas)
            .map(|(p, m)| {
                let skip = usize::from(m.parent.is_some() && !p.is_empty());
                &p[skip.min(p.len())..]
            })
            .collect();
        let mut grid = SegmentGrid {
            cell: (4.0 * cfg.radius_m).max(1.0),
            cells: HashMap::new(),
        };
        for (b, p) in paths.iter().enumerate() {
            for w in p.windows(2) {
                let (a, c) = (self.vertex(w[0]).position, self.vertex(w[1]).position);
                grid.insert(a, c, (b, w[0], w[1]));
            }
        }
        let mut alive = vec![true; self.num_vertices()];
        let mut dropped = vec![false; metas.len()];
        let mut unmerged = vec![false; metas.len()];
        let referenced = |b: usize| {
            let id = metas[b].id;
            metas
                .iter()
                .any(|m| m.parent == Some(id) || m.merges_into == Some(id))
        };
        let length = |vs: &[VertexId]| -> f64 {
            vs.windows(2)
                .map(|w| (self.vertex(w[1]).position - self.vertex(w[0]).position).norm())
                .sum()
        };
        let own_length: Vec<f64> = own.iter().map(|vs| length(vs)).collect();
        let mut order: Vec<usize> = (0..metas.len()).collect();
        order.sort_by(|&a, &b| own_length[a].total_cmp(&own_length[b]));
        for b in order {
            let vs = own[b];
            if vs.len() < 2 {
                continue;
            }
            let beside = |v: VertexId| -> bool {
                let p = self.vertex(v).position;
                let (kx, ky) = grid.key(p);
                (-1..=1).any(|dx| {
                    (-1..=1).any(|dy| {
                        grid.cells.get(&(kx + dx, ky + dy)).is_some_and(|segs| {
                            segs.iter().any(|&(o, s, t)| {
                                o != b
                                    && !dropped[o]
                                    && alive[s]
                                    && alive[t]
                                    && segment_distance(
                                        p,
                                        self.vertex(s).position,
                                        self.vertex(t).position,
                                    )
                                    .0 < cfg.radius_m
                            })
                        })
                    })
                })
            };
            let dup: Vec<bool> = vs.iter().map(|&v| beside(v)).collect();
            let is_fork = |k: usize| self.vertex(vs[k]).state == VertexState::Fork;
            let first_fork = (0..vs.len()).find(|&k| is_fork(k));
            let last_fork = (0..vs.len()).rev().find(|&k| is_fork(k));
            // Leading run: roots only, and before the first Fork; a stub of `end_slack_m`
            // before it goes with it.
            let (mut lead, mut lead_stub) = (0, 0);
            if metas[b].parent.is_none() {
                let limit = first_fork.unwrap_or(vs.len());
                let mut stub = 0;
                // The stub's length counts the segment to the run's first vertex.
                while stub + 1 < limit && !dup[stub] && length(&vs[..=stub + 1]) <= cfg.end_slack_m
                {
                    stub += 1;
                }
                let mut run = stub;
                while run < limit && dup[run] {
                    run += 1;
                }
                if run > stub {
                    (lead, lead_stub) = (run, stub);
                }
            }
            // Trailing run: after the vertex that follows the last Fork; a stub of
            // `end_slack_m` after it goes with it.
            let floor = last_fork.map_or(0, |k| k + 2).max(lead);
            let mut stub = vs.len();
            while stub > floor + 1 && !dup[stub - 1] && length(&vs[stub - 2..]) <= cfg.end_slack_m {
                stub -= 1;
            }
            let mut tail = stub;
            while tail > floor && dup[tail - 1] {
                tail -= 1;
            }
            let tail_stub = if tail == stub { vs.len() } else { stub };
            if tail == stub {
                tail = vs.len();
            }
            // What would be left is too short to be a boundary of its own: the whole boundary
            // retraces others.
            let whole =
                lead == vs.len() || tail <= lead + 1 || length(&vs[lead..tail]) < cfg.min_run_m;
            if whole {
                if metas[b].parent.is_none()
                    && first_fork.is_none()
                    && !referenced(b)
                    && own_length[b] >= cfg.min_run_m
                {
                    dropped[b] = true;
                    for &v in vs {
                        alive[v] = false;
                    }
                }
                continue;
            }
            // Keep at least two vertices, and cut only runs of `min_run_m`.
            if lead > 0 && length(&vs[lead_stub..=lead.min(vs.len() - 1)]) >= cfg.min_run_m {
                for &v in &vs[..lead] {
                    alive[v] = false;
                }
            }
            if tail < vs.len() && tail >= 1 && length(&vs[tail - 1..tail_stub]) >= cfg.min_run_m {
                for &v in &vs[tail..] {
                    alive[v] = false;
                }
                unmerged[b] = true;
            }
            if vs.iter().filter(|&&v| alive[v]).count() < 2 {
                // Too little left: keep the boundary as it was.
                for &v in vs {
                    alive[v] = true;
                }
                unmerged[b] = false;
            }
        }
        let mut builder = GraphBuilder::new();
        let mut index = vec![usize::MAX; metas.len()];
        for (b, m) in metas.iter().enumerate() {
            if dropped[b] {
                continue;
            }
            index[b] = builder.add_boundary(BoundaryMeta {
                merges_into: if unmerged[b] { None } else { m.merges_into },
                ..*m
            });
        }
        let mut new_id = vec![usize::MAX; self.num_vertices()];
        for v in 0..self.num_vertices() {
            let b = self.boundary_index_of(v);
            if alive[v] && !dropped[b] {
                new_id[v] = builder.add_vertex(*self.vertex(v), index[b]);
            }
        }
        self.copy_kept_edges(&new_id, &mut builder);
        // A boundary whose end was cut ends on a Normal vertex.
        for v in 0..self.num_vertices() {
            if new_id[v] == usize::MAX {
                continue;
            }
            let kept_children = self
                .children(v)
                .iter()
                .filter(|&&c| new_id[c] != usize::MAX)
                .count();
            if kept_children < self.children(v).len()
                && let Some(x) = builder.vertex_mut(new_id[v])
            {
                x.state = VertexState::Normal;
            }
        }
        builder.build()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{AttachOptions, LaneBoundary};
    use dagmap_geom::Polyline;

    fn line(id: u32, pts: impl Iterator<Item = (f64, f64)>) -> LaneBoundary {
        LaneBoundary::new(
            id,
            Polyline::new(pts.map(|(x, y)| Point2::new(x, y)).collect()).unwrap(),
        )
    }

    #[test]
    fn retraced_stretches_are_cut_and_whole_duplicates_dropped() {
        // A: the traced line. B: a recovery trace that follows A 30 cm off from x = 10 to 40,
        // then leaves it (a branch nobody traced). C: A again, 20 cm off, x = 60 to 90.
        // D: a parallel neighbour 3.5 m away, which stays whole.
        let a = line(0, (0..=100).map(|x| (f64::from(x), 0.0)));
        let b = line(
            1,
            (10..=100).map(|x| {
                let x = f64::from(x);
                (
                    x,
                    if x <= 40.0 {
                        0.3
                    } else {
                        0.3 + 0.1 * (x - 40.0)
                    },
                )
            }),
        );
        let c = line(2, (60..=90).map(|x| (f64::from(x), -0.2)));
        let d = line(3, (0..=100).map(|x| (f64::from(x), 3.5)));
        let g = LaneGraph::from_boundaries(&[a, b, c, d], &AttachOptions::default()).unwrap();
        let out = g
            .without_duplicate_runs(&DuplicateConfig::default())
            .unwrap();
        let lines = out.to_boundaries();
        let ids: Vec<u32> = lines.iter().map(|l| l.id.0).collect();
        assert_eq!(ids, [0, 1, 3], "C is dropped");
        let len = |i: usize| lines[i].polyline.length();
        assert!((len(0) - 100.0).abs() < 1e-9 && (len(2) - 100.0).abs() < 1e-9);
        // B now starts where it is 1 m from A (x = 47), not at x = 10.
        let start = lines[1].polyline.start();
        assert!((46.0..=48.0).contains(&start.x), "{start:?}");
        // Nothing to cut: the same graph back.
        let again = out
            .without_duplicate_runs(&DuplicateConfig::default())
            .unwrap();
        assert_eq!(again, out);
    }

    /// A merging ramp line that ran on over its target to the crop's end (`synth-dev`
    /// `area0000_0`, session 22): two traces of the target and the ramp line on top of them.
    /// The traces start and stop a vertex apart, so each has an end vertex more than
    /// `radius_m` from the others.
    #[test]
    fn runs_reaching_a_stub_from_the_end_are_cut_and_near_whole_duplicates_dropped() {
        // A: the target, x = 0 to 200. B: the ramp line, converging onto A at x = 60, then on
        // it to x = 201.5, 1.5 m past A's end. C: a trace of B from its second vertex on, whose
        // first vertex lies 2 m off B's (it started beside it).
        let a = line(0, (0..=100).map(|k| (2.0 * f64::from(k), 0.0)));
        let ramp = |x: f64| {
            if x < 60.0 {
                0.002 * (60.0 - x).powi(2)
            } else {
                0.0
            }
        };
        let b = line(
            1,
            (0..=90)
                .map(|k| 20.0 + 2.0 * f64::from(k))
                .chain([201.5])
                .map(|x| (x, ramp(x))),
        );
        let c = line(
            2,
            std::iter::once((20.0, ramp(20.0) + 2.0)).chain(
                (1..=90)
                    .map(|k| 20.0 + 2.0 * f64::from(k))
                    .map(|x| (x, ramp(x))),
            ),
        );
        let g = LaneGraph::from_boundaries(&[a, b, c], &AttachOptions::default()).unwrap();
        let out = g
            .without_duplicate_runs(&DuplicateConfig::default())
            .unwrap();
        let lines = out.to_boundaries();
        let ids: Vec<u32> = lines.iter().map(|l| l.id.0).collect();
        assert_eq!(
            ids,
            [0, 1],
            "C retraces B all but its first vertex: dropped"
        );
        // B now ends where it comes within 1 m of A (x = 60 - sqrt(500) = 37.6), its stub
        // past A's end cut with the run.
        let end = lines[1].polyline.end();
        assert!((36.0..=40.0).contains(&end.x), "{end:?}");
        assert!((lines[0].polyline.length() - 200.0).abs() < 1e-9);
        // Without the slack, B's stub keeps its run on A (C still goes: what is left of it is
        // one vertex).
        let strict = DuplicateConfig {
            end_slack_m: 0.0,
            ..DuplicateConfig::default()
        };
        let old = g.without_duplicate_runs(&strict).unwrap().to_boundaries();
        assert_eq!(old.len(), 2);
        assert!(old[1].polyline.end().x > 200.0);
    }
}
